"""Momentum and energy series of a trajectory, in one compiled pass (numba).

Kept apart from :mod:`propagation.core.finish` (which builds a
:class:`~propagation.core.trajectory.Trajectory`) so that the trajectory can compute its
derived series without importing the module that builds it. Conventions: docs/conventions.md
(``q_BN = [x, y, z, w]`` scalar last, ``R(q)`` body to inertial; SI units).
"""

from __future__ import annotations

import math

import numpy as np
from attitude_lab.propagation.core.jit import njit
from numpy.typing import NDArray

__all__ = ["derived_series"]


@njit(cache=True, nogil=True)
def _derived(q, omega, inertia, h_b, h_n, h_norm, energy):  # pragma: no cover - compiled
    for i in range(q.shape[0]):
        x, y, z, w = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        wx, wy, wz = omega[i, 0], omega[i, 1], omega[i, 2]
        hx = inertia[0, 0] * wx + inertia[0, 1] * wy + inertia[0, 2] * wz
        hy = inertia[1, 0] * wx + inertia[1, 1] * wy + inertia[1, 2] * wz
        hz = inertia[2, 0] * wx + inertia[2, 1] * wy + inertia[2, 2] * wz
        h_b[i, 0], h_b[i, 1], h_b[i, 2] = hx, hy, hz
        energy[i] = 0.5 * (wx * hx + wy * hy + wz * hz)
        h_norm[i] = math.sqrt(hx * hx + hy * hy + hz * hz)
        # h_N = R(q) h_B = h + 2 w (v x h) + 2 v x (v x h), v = (x, y, z); q is unit.
        cx = y * hz - z * hy
        cy = z * hx - x * hz
        cz = x * hy - y * hx
        h_n[i, 0] = hx + 2.0 * (w * cx + (y * cz - z * cy))
        h_n[i, 1] = hy + 2.0 * (w * cy + (z * cx - x * cz))
        h_n[i, 2] = hz + 2.0 * (w * cz + (x * cy - y * cx))


def derived_series(
    q: NDArray[np.float64], omega_B: NDArray[np.float64], inertia_B: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(h_B (N, 3), h_N (N, 3), |h| (N,), T (N,))`` of unit ``q`` (N, 4), ``omega_B`` (N, 3).

    One compiled pass (no (N, 3) @ (3, 3) products, which go multi-threaded in BLAS from
    ~1e5 samples and cost more per sample there): ``h_B = I omega_B`` [N m s],
    ``h_N = R(q) h_B``, ``T = 1/2 omega . h_B`` [J].
    """
    q = np.ascontiguousarray(q, dtype=np.float64)
    omega = np.ascontiguousarray(omega_B, dtype=np.float64)
    n = q.shape[0]
    h_b = np.empty((n, 3))
    h_n = np.empty((n, 3))
    h_norm = np.empty(n)
    energy = np.empty(n)
    _derived(q, omega, np.ascontiguousarray(inertia_B, dtype=np.float64), h_b, h_n, h_norm, energy)
    return h_b, h_n, h_norm, energy
