"""Playback of a propagated trajectory: the clock and the pose between samples.

The animation keeps ``simulation time = wall time x speed factor``; poses between output samples
are interpolated (slerp of ``q_BN``, linear in ``omega_B``), so the spacecraft turns smoothly
whatever the output step. Quaternions are ``q_BN = [x, y, z, w]`` (docs/conventions.md).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "PlaybackClock",
    "interpolate_linear",
    "rotate_vector",
    "sample_position",
    "slerp",
    "slerp_floats",
    "state_at",
]

Vec = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def sample_position(t_grid: NDArray[np.float64], t: float) -> tuple[int, float]:
    """Index ``i`` and fraction ``s`` in [0, 1]: ``t = t_grid[i] + s (t_grid[i+1] - t_grid[i])``.

    ``t_grid`` ``(N,)`` strictly increasing, ``N >= 2``; ``t`` is clamped to the grid's span.
    """
    n = len(t_grid)
    if t <= t_grid[0]:
        return 0, 0.0
    if t >= t_grid[-1]:
        return n - 2, 1.0
    i = bisect.bisect_right(t_grid, t) - 1  # O(log N) item reads: cheaper than a numpy call
    i = min(max(i, 0), n - 2)
    span = t_grid[i + 1] - t_grid[i]
    return i, float((t - t_grid[i]) / span)


def slerp(q0: ArrayLike, q1: ArrayLike, s: float) -> NDArray[np.float64]:
    """Spherical linear interpolation between unit quaternions ``(4,)``, ``s`` in [0, 1].

    Scalar-last ``[x, y, z, w]``. Takes the short arc (``q1`` is flipped if ``q0 . q1 < 0``),
    so the result is the attitude a fraction ``s`` of the way along the smallest rotation from
    ``q0`` to ``q1``; falls back to a normalised linear blend when they nearly coincide.
    """
    a = np.asarray(q0, dtype=float)
    b = np.asarray(q1, dtype=float)
    dot = float(np.dot(a, b))
    if dot < 0.0:
        b, dot = -b, -dot
    if dot > 0.9995:
        out = a + s * (b - a)
        return out / np.linalg.norm(out)
    theta = np.arccos(min(dot, 1.0))
    sin_theta = np.sin(theta)
    return (np.sin((1.0 - s) * theta) * a + np.sin(s * theta) * b) / sin_theta


def interpolate_linear(values: NDArray[np.float64], i: int, s: float) -> NDArray[np.float64]:
    """Linear blend ``(1 - s) values[i] + s values[i + 1]`` of a series ``(N, k)``."""
    return (1.0 - s) * values[i] + s * values[i + 1]


@dataclass
class PlaybackClock:
    """Simulation-time clock of one session's animation (all times in seconds).

    ``advance(dt_wall)`` moves ``t`` by ``dt_wall * speed`` while playing; at the end it wraps to
    ``t_start`` when ``loop`` is on, else it stops at ``t_end`` and pauses.
    """

    t_start: float = 0.0
    t_end: float = 1.0
    t: float = 0.0
    speed: float = 1.0
    playing: bool = True
    loop: bool = True

    def set_span(self, t_start: float, t_end: float) -> None:
        """New trajectory span; keeps ``t`` if it is still inside, else restarts."""
        self.t_start, self.t_end = float(t_start), float(t_end)
        if not (self.t_start <= self.t <= self.t_end):
            self.t = self.t_start

    def seek(self, t: float) -> None:
        """Jump to ``t`` (clamped to the span)."""
        self.t = float(min(max(t, self.t_start), self.t_end))

    def advance(self, dt_wall: float) -> float:
        """Advance by ``dt_wall`` seconds of wall time; return the new simulation time."""
        if not self.playing or dt_wall <= 0.0:
            return self.t
        span = self.t_end - self.t_start
        t = self.t + dt_wall * self.speed
        if t > self.t_end:
            if self.loop and span > 0.0:
                t = self.t_start + (t - self.t_start) % span
            else:
                t = self.t_end
                self.playing = False
        elif t < self.t_start:  # negative speed plays backwards
            if self.loop and span > 0.0:
                t = self.t_end - (self.t_start - t) % span
            else:
                t = self.t_start
                self.playing = False
        self.t = t
        return t


def slerp_floats(a: Sequence[float], b: Sequence[float], s: float) -> Quat:
    """:func:`slerp` on plain floats (the per-frame path of every tab; numpy's per-call overhead
    dominates on 4-vectors)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    dot = ax * bx + ay * by + az * bz + aw * bw
    if dot < 0.0:
        bx, by, bz, bw, dot = -bx, -by, -bz, -bw, -dot
    if dot > 0.9995:
        ka, kb = 1.0 - s, s
    else:
        theta = math.acos(min(dot, 1.0))
        sin_theta = math.sin(theta)
        ka, kb = math.sin((1.0 - s) * theta) / sin_theta, math.sin(s * theta) / sin_theta
    x, y, z, w = ka * ax + kb * bx, ka * ay + kb * by, ka * az + kb * bz, ka * aw + kb * bw
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    return (x / norm, y / norm, z / norm, w / norm)


def state_at(
    t_grid: NDArray[np.float64],
    q: NDArray[np.float64],
    omega_B: NDArray[np.float64],
    h_B: NDArray[np.float64],
    t: float,
) -> tuple[Quat, Vec, Vec]:
    """``(q_BN, omega_B, h_B)`` at time ``t`` as plain floats: slerp of ``q`` (N, 4), linear in
    ``omega_B`` and ``h_B`` (N, 3); ``t`` clamped to the span of ``t_grid`` (N,)."""
    i, s = sample_position(t_grid, t)
    qa, qb = q[i].tolist(), q[i + 1].tolist()
    wa, wb = omega_B[i].tolist(), omega_B[i + 1].tolist()
    ha, hb = h_B[i].tolist(), h_B[i + 1].tolist()
    r = 1.0 - s
    omega = (r * wa[0] + s * wb[0], r * wa[1] + s * wb[1], r * wa[2] + s * wb[2])
    h = (r * ha[0] + s * hb[0], r * ha[1] + s * hb[1], r * ha[2] + s * hb[2])
    return slerp_floats(qa, qb, s), omega, h


def rotate_vector(q: Sequence[float], v: Sequence[float]) -> Vec:
    """``R(q) v`` for one ``q_BN = [x, y, z, w]`` (unit) and one 3-vector, in plain floats.

    The same map as :func:`propagation.core.quaternion.quat_rotate` (body to inertial components),
    ``v' = v + 2 w (u x v) + 2 u x (u x v)`` with ``u = (x, y, z)``.
    """
    x, y, z, w = q
    vx, vy, vz = v
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
    return (
        vx + 2.0 * (w * cx + y * cz - z * cy),
        vy + 2.0 * (w * cy + z * cx - x * cz),
        vz + 2.0 * (w * cz + x * cy - y * cx),
    )
