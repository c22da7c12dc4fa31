"""Quaternion algebra in the project's convention (docs/conventions.md, Vincenzi sec. 1).

Convention, stated once for every function in this module:

* order ``q = [x, y, z, w]``, scalar last;
* Hamilton product, ``q ⊗ r = L(q) r`` with the 4x4 left-product matrix ``L(q)`` of Vincenzi sec. 1;
* a unit ``q_BN`` is the attitude of the body frame B relative to the inertial frame N; its
  active rotation ``R(q)`` maps body components to inertial ones, ``v_N = R(q) v_B``, and
  Vincenzi's direction cosine matrix is ``dcm_BN = C(q) = R(q)^T``;
* kinematics ``q_dot = 1/2 q ⊗ [omega_B, 0]``.

All functions are vectorised over leading dimensions: quaternions ``(..., 4)``, vectors
``(..., 3)``, angles ``(...)``. They are pure and never modify their inputs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "UNIT_NORM_TOL",
    "as_quat_array",
    "left_matrix",
    "quat_angle",
    "quat_conjugate",
    "quat_continuous",
    "quat_cumprod",
    "quat_from_axis_angle",
    "quat_from_rotvec",
    "quat_multiply",
    "quat_normalize",
    "quat_reduce",
    "quat_rotate",
    "quat_to_rotvec",
    "rotation_angle_between",
]

_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])

#: Smallest norm accepted before a quaternion is called "zero" rather than normalised.
_ZERO_NORM = 1e-12
#: A quaternion given as an initial attitude must have unit norm within this; within it, it is
#: normalised. Farther off is a typo or a scaled quaternion, refused rather than rescaled.
UNIT_NORM_TOL = 1e-2


def as_quat_array(q: ArrayLike, *, name: str = "q") -> NDArray[np.float64]:
    """Return ``q`` as a float array of shape ``(..., 4)``; raise ``ValueError`` otherwise.

    Refuses wrong shapes and NaN or infinite components, naming ``name`` in the message.
    """
    arr = np.asarray(q, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 4:
        raise ValueError(f"{name} must have shape (..., 4) as [x, y, z, w]; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got NaN or infinite components")
    return arr


def quat_normalize(q: ArrayLike, *, name: str = "q") -> NDArray[np.float64]:
    """Unit quaternion(s) ``q / |q|``, shape ``(..., 4)``.

    Raises ``ValueError`` for a zero (norm below 1e-12), NaN or infinite quaternion, since no
    attitude can be recovered from it.
    """
    arr = as_quat_array(q, name=name)
    norm = np.linalg.norm(arr, axis=-1, keepdims=True)
    if np.any(norm < _ZERO_NORM):
        raise ValueError(f"{name} has zero norm and does not describe an attitude")
    return arr / norm


def quat_conjugate(q: ArrayLike) -> NDArray[np.float64]:
    """Conjugate ``[-x, -y, -z, w]``, shape ``(..., 4)``; the inverse of a unit quaternion."""
    arr = np.asarray(q, dtype=float)
    out = -arr
    out[..., 3] = arr[..., 3]
    return out


def quat_multiply(q: ArrayLike, r: ArrayLike) -> NDArray[np.float64]:
    """Hamilton product ``q ⊗ r`` of scalar-last quaternions, shapes broadcast ``(..., 4)``.

    Equals ``L(q) @ r`` with ``L`` from :func:`left_matrix` (Vincenzi sec. 1). With the
    active convention, ``R(q ⊗ r) = R(q) R(r)``: ``r`` is applied first.
    """
    q = np.asarray(q, dtype=float)
    r = np.asarray(r, dtype=float)
    qv, qw = q[..., :3], q[..., 3:]
    rv, rw = r[..., :3], r[..., 3:]
    vec = qw * rv + rw * qv + np.cross(qv, rv)
    w = qw * rw - np.sum(qv * rv, axis=-1, keepdims=True)
    return np.concatenate([vec, w], axis=-1)


def left_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """Vincenzi's 4x4 left-product matrix ``L(q)`` with ``q ⊗ r = L(q) r``, shape ``(..., 4, 4)``.

    Vincenzi sec. 1::

        L(q) = [[ w, -z,  y,  x],
                [ z,  w, -x,  y],
                [-y,  x,  w,  z],
                [-x, -y, -z,  w]]
    """
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [w, -z, y, x],
        [z, w, -x, y],
        [-y, x, w, z],
        [-x, -y, -z, w],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def quat_rotate(q: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
    """Active rotation ``R(q) v`` (body to inertial for ``q_BN``), shapes broadcast to ``(..., 3)``.

    ``q`` must be unit norm; this is not checked (hot path).
    """
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    qv, qw = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(qv, v)
    return v + qw * t + np.cross(qv, t)


def quat_from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion of an active rotation by ``angle`` [rad] about ``axis``, shape ``(..., 4)``.

    ``axis`` ``(..., 3)`` is normalised here; ``angle`` ``(...)`` broadcasts against it. A
    positive angle turns vectors counter-clockwise about ``axis`` (right-hand rule).
    """
    axis = np.asarray(axis, dtype=float)
    angle = np.asarray(angle, dtype=float)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(norm < _ZERO_NORM):
        raise ValueError("rotation axis has zero length")
    half = 0.5 * angle[..., None]
    vec = np.sin(half) * axis / norm
    w = np.cos(half)
    vec, w = np.broadcast_arrays(vec, w)
    return np.concatenate([vec, w[..., :1]], axis=-1)


def quat_from_rotvec(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion of a rotation (Euler) vector ``phi * axis`` [rad], ``(..., 3) -> (..., 4)``.

    Uses a series for small angles, so ``rotvec = 0`` gives the identity without dividing by zero.
    """
    rv = np.asarray(rotvec, dtype=float)
    angle = np.linalg.norm(rv, axis=-1, keepdims=True)
    half = 0.5 * angle
    small = angle < 1e-6
    # sin(a/2)/a, with its Taylor series where a -> 0.
    safe = np.where(small, 1.0, angle)
    scale = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / safe)
    return np.concatenate([scale * rv, np.cos(half)], axis=-1)


def quat_to_rotvec(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector ``phi * axis`` of unit ``q``, ``(..., 4) -> (..., 3)``, ``|phi| <= pi``.

    The sign of ``q`` is chosen with ``w >= 0`` first, so ``q`` and ``-q`` give the same vector.
    Computed with ``atan2`` so it stays accurate for angles near 0 and near pi.
    """
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., 3:] < 0.0, -q, q)
    vec = q[..., :3]
    s = np.linalg.norm(vec, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:])
    small = s < 1e-12
    scale = np.where(small, 2.0 / np.where(small, q[..., 3:], 1.0), angle / np.where(small, 1.0, s))
    return scale * vec


def quat_angle(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation angle in [0, pi] [rad] of unit quaternion(s) ``(..., 4) -> (...)``."""
    q = np.asarray(q, dtype=float)
    s = np.linalg.norm(q[..., :3], axis=-1)
    return 2.0 * np.arctan2(s, np.abs(q[..., 3]))


def rotation_angle_between(q1: ArrayLike, q2: ArrayLike) -> NDArray[np.float64]:
    """Angle [rad] of the rotation that takes attitude ``q2`` to ``q1``: ``|rotvec(q1 ⊗ q2^-1)|``.

    Shapes broadcast ``(..., 4)``; result ``(...)`` in [0, pi]. Insensitive to the sign of either
    quaternion. This is the attitude-error measure of the tests and of Patera's Figs. 5 and 6.
    """
    return quat_angle(quat_multiply(q1, quat_conjugate(q2)))


def quat_continuous(q: ArrayLike, q_prev: ArrayLike | None = None) -> NDArray[np.float64]:
    """Sign-continuous copy of a series ``(N, 4)`` (or a single ``(4,)``), Vincenzi sec. 2.

    Flips ``q[i]`` when ``q[i] · q[i-1] < 0`` along axis 0, so consecutive samples of a
    trajectory never jump between the two covers. ``q_prev`` (shape ``(4,)``), if given, is the
    reference for the first sample.
    """
    arr = np.array(q, dtype=float, copy=True)
    single = arr.ndim == 1
    series = arr[None, :] if single else arr
    if series.shape[0] == 0:
        return arr
    if q_prev is not None:
        prev = np.asarray(q_prev, dtype=float)
        if np.dot(series[0], prev) < 0.0:
            series[0] = -series[0]
    if series.shape[0] > 1:
        dots = np.sum(series[1:] * series[:-1], axis=-1)
        # A flip at i flips every later sample relative to the original: cumulative parity.
        flips = np.cumsum(dots < 0.0) % 2
        series[1:] *= np.where(flips[:, None] == 1, -1.0, 1.0)
    return series[0] if single else series


def quat_reduce(dq: ArrayLike) -> NDArray[np.float64]:
    """Product ``dq[..., 0, :] ⊗ dq[..., 1, :] ⊗ ...`` along axis -2, ``(..., M, 4) -> (..., 4)``.

    Pairwise (tree) reduction: vectorised, ``log2(M)`` passes, and its round-off grows like
    ``log M`` instead of ``M``. The Hamilton product is written out on separate component
    arrays (the formula of :func:`quat_multiply`, tested equal): about 2.5x faster on millions
    of increments, which is the ``"standard"`` method's hot loop. ``M = 0`` gives the identity.
    """
    x = np.asarray(dq, dtype=float)
    if x.shape[-2] == 0:
        return np.broadcast_to(_IDENTITY, x.shape[:-2] + (4,)).copy()
    c = [np.ascontiguousarray(x[..., i]) for i in range(4)]
    while c[0].shape[-1] > 1:
        if c[0].shape[-1] % 2:
            c = [
                np.concatenate([ci, np.full(ci.shape[:-1] + (1,), _IDENTITY[i])], axis=-1)
                for i, ci in enumerate(c)
            ]
        ax, ay, az, aw = (ci[..., 0::2] for ci in c)
        bx, by, bz, bw = (ci[..., 1::2] for ci in c)
        c = [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    return np.stack([ci[..., 0] for ci in c], axis=-1)


def quat_cumprod(dq: ArrayLike) -> NDArray[np.float64]:
    """Prefix products ``P_i = dq_0 ⊗ dq_1 ⊗ ... ⊗ dq_i`` along axis 0, ``(M, 4) -> (M, 4)``.

    Hillis-Steele scan: ``log2(M)`` vectorised passes of ``P_i <- P_{i-s} ⊗ P_i``.
    """
    p = np.array(dq, dtype=float, copy=True)
    shift = 1
    while shift < p.shape[0]:
        p[shift:] = quat_multiply(p[:-shift], p[shift:])
        shift *= 2
    return p
