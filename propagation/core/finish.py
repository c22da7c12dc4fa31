"""The one finishing pass every propagation goes through: raw samples -> :class:`Trajectory`.

A method returns raw quaternions (not necessarily unit norm or sign-continuous) and body rates
at the output times. :func:`finish_trajectory` turns them into a
:class:`~propagation.core.trajectory.Trajectory` with, in ONE compiled pass over the samples
(:func:`fused_finish`):

* the deviation of the raw quaternion from unit norm, ``max | |q| - 1 |``;
* normalisation and sign continuity (``q[i] . q[i-1] >= 0``, the first sample on the side of
  the initial attitude; Vincenzi sec. 2), written in place;
* Vincenzi's conservation figures (sec. 3): percent variations of ``T = 1/2 omega^T I omega``
  and of ``|h| = |I omega|``, ``(max - min) / max * 100``;
* the drift of the inertial angular momentum ``max |h_N - h_N[0]| / |h_N[0]|`` with
  ``h_N = R(q) h_B``.

Derived series (``h_B``, ``T``, ``dcm_BN``, Euler angles, ...) are not stored here: the
trajectory computes them lazily on first use (:func:`propagation.core.derived.derived_series`,
re-exported here).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from attitude_lab.propagation.core.derived import derived_series
from attitude_lab.propagation.core.dynamics import TorqueFunction, call_torque
from attitude_lab.propagation.core.jit import njit
from attitude_lab.propagation.core.trajectory import Trajectory
from numpy.typing import ArrayLike, NDArray

__all__ = ["FinishFigures", "derived_series", "finish_trajectory", "fused_finish"]

FinishFigures = dict[str, float]


@njit(cache=True, nogil=True)
def _fused(q, omega, inertia, q_ref):  # pragma: no cover - compiled
    n = q.shape[0]
    max_norm_err = 0.0
    t_min = math.inf
    t_max = -math.inf
    h_min = math.inf
    h_max = -math.inf
    drift2 = 0.0
    h0x = 0.0
    h0y = 0.0
    h0z = 0.0
    px, py, pz, pw = q_ref[0], q_ref[1], q_ref[2], q_ref[3]
    finite = True
    for i in range(n):
        x, y, z, w = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        norm = math.sqrt(x * x + y * y + z * z + w * w)
        if not (math.isfinite(norm) and norm > 1e-300):
            finite = False
            break
        err = abs(norm - 1.0)
        if err > max_norm_err:
            max_norm_err = err
        x /= norm
        y /= norm
        z /= norm
        w /= norm
        if x * px + y * py + z * pz + w * pw < 0.0:
            x, y, z, w = -x, -y, -z, -w
        q[i, 0], q[i, 1], q[i, 2], q[i, 3] = x, y, z, w
        px, py, pz, pw = x, y, z, w

        wx, wy, wz = omega[i, 0], omega[i, 1], omega[i, 2]
        hx = inertia[0, 0] * wx + inertia[0, 1] * wy + inertia[0, 2] * wz
        hy = inertia[1, 0] * wx + inertia[1, 1] * wy + inertia[1, 2] * wz
        hz = inertia[2, 0] * wx + inertia[2, 1] * wy + inertia[2, 2] * wz
        energy = 0.5 * (wx * hx + wy * hy + wz * hz)
        hn = math.sqrt(hx * hx + hy * hy + hz * hz)
        if not (math.isfinite(energy) and math.isfinite(hn)):
            finite = False
            break
        t_min = min(t_min, energy)
        t_max = max(t_max, energy)
        h_min = min(h_min, hn)
        h_max = max(h_max, hn)
        # h_N = R(q) h_B = h + 2 w (v x h) + 2 v x (v x h), v = (x, y, z).
        cx = y * hz - z * hy
        cy = z * hx - x * hz
        cz = x * hy - y * hx
        nx = hx + 2.0 * (w * cx + (y * cz - z * cy))
        ny = hy + 2.0 * (w * cy + (z * cx - x * cz))
        nz = hz + 2.0 * (w * cz + (x * cy - y * cx))
        if i == 0:
            h0x, h0y, h0z = nx, ny, nz
        else:
            d2 = (nx - h0x) ** 2 + (ny - h0y) ** 2 + (nz - h0z) ** 2
            if d2 > drift2:
                drift2 = d2
    h0 = math.sqrt(h0x * h0x + h0y * h0y + h0z * h0z)
    return finite, max_norm_err, t_min, t_max, h_min, h_max, math.sqrt(drift2), h0


def _percent(lo: float, hi: float) -> float:
    return 0.0 if hi == 0.0 else (hi - lo) / hi * 100.0


def fused_finish(
    q: NDArray[np.float64],
    omega_B: NDArray[np.float64],
    inertia_B: NDArray[np.float64],
    q_ref: NDArray[np.float64],
    *,
    method: str = "the propagation",
) -> FinishFigures:
    """Normalise and sign-align ``q`` (N, 4) IN PLACE and return the figures of the run.

    ``omega_B`` (N, 3) [rad/s], ``inertia_B`` (3, 3) [kg m^2], ``q_ref`` (4,) the attitude the
    first sample must agree in sign with. Returns ``max_quat_norm_error``,
    ``percent_variation_T``, ``percent_variation_h`` and ``h_N_drift`` (module docstring).
    ``ValueError`` naming ``method`` if any sample is non-finite or ``q`` is zero (the motion
    diverged).
    """
    finite, norm_err, t_lo, t_hi, h_lo, h_hi, drift, h0 = _fused(
        q, omega_B, np.ascontiguousarray(inertia_B, dtype=np.float64), q_ref
    )
    if not finite:
        who = method if method == "the propagation" else f"method '{method}'"
        raise ValueError(
            f"{who} produced non-finite values (the motion diverged); "
            "check the torque, rates and tolerances"
        )
    return {
        "max_quat_norm_error": float(norm_err),
        "percent_variation_T": _percent(t_lo, t_hi),
        "percent_variation_h": _percent(h_lo, h_hi),
        "h_N_drift": float(drift / h0) if h0 > 0.0 else 0.0,
    }


def finish_trajectory(
    *,
    t: NDArray[np.float64],
    q_raw: ArrayLike,
    omega_B: ArrayLike,
    inertia_B: NDArray[np.float64],
    q_ref: ArrayLike,
    method: str,
    extra: Mapping[str, Any],
    torque_B: ArrayLike | TorqueFunction | None = None,
    copy: bool = True,
) -> Trajectory:
    """The :class:`Trajectory` of raw samples ``q_raw`` (N, 4), ``omega_B`` (N, 3) at ``t`` (N,).

    ``copy=False`` lets the pass normalise ``q_raw`` in place when it is a writeable float64
    C-ordered array (the caller owns it and gives it up; otherwise a copy is made anyway).
    ``extra`` (counters, notes, method figures) is merged into the diagnostics. ``torque_B``:
    ``None`` (torque-free), a constant (3,) body torque [N m] (kept as one vector; the
    trajectory expands it on access without copying), an (N, 3) series, or a callable
    ``torque(t, q, omega_B)`` evaluated at the finished samples.
    """
    n = t.shape[0]
    q = np.asarray(q_raw, dtype=np.float64)
    if copy or not (q.flags.c_contiguous and q.flags.writeable):
        q = np.array(q, dtype=np.float64, order="C", copy=True)
    omega = np.ascontiguousarray(omega_B, dtype=np.float64)
    if q.shape != (n, 4) or omega.shape != (n, 3):
        raise RuntimeError(f"method '{method}' returned shapes {q.shape}, {omega.shape}")
    figures = fused_finish(q, omega, inertia_B, np.asarray(q_ref, dtype=np.float64), method=method)
    diag: dict[str, Any] = {**figures, "n_samples": int(n)}
    diag.update(extra)
    torque: NDArray[np.float64] | None
    if callable(torque_B):
        torque = np.array(
            [call_torque(torque_B, ti, qi, wi) for ti, qi, wi in zip(t, q, omega, strict=True)]
        ).reshape(n, 3)
    else:
        torque = None if torque_B is None else np.asarray(torque_B, dtype=np.float64)
    return Trajectory(
        t=t,
        q=q,
        omega_B=omega,
        inertia_B=inertia_B,
        method=method,
        diagnostics=diag,
        torque_B=torque,
    )
