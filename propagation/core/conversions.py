"""Attitude conversions between quaternions, direction cosine matrices and Euler angles.

Vincenzi sec. 2 ("Attitude conversion tool"); conventions fixed in docs/conventions.md:

* quaternion ``q_BN = [x, y, z, w]``, scalar last, Hamilton product (see
  :mod:`propagation.core.quaternion`); its active rotation ``R(q)`` maps body components to
  inertial components, ``v_N = R(q) v_B``;
* direction cosine matrix ``C = dcm_BN = R(q)^T`` maps inertial to body components,
  ``v_B = C v_N``; a proper rotation (``C C^T = I``, ``det C = +1``);
* Euler sequence ``"ijk"`` with angles ``(a1, a2, a3)`` means ``C = Rk(a3) Rj(a2) Ri(a1)``,
  ``R1, R2, R3`` the elementary frame (passive) rotations::

      R1(a) = [[1, 0, 0], [0, c, s], [0, -s, c]]
      R2(a) = [[c, 0, -s], [0, 1, 0], [s, 0, c]]
      R3(a) = [[c, s, 0], [-s, c, 0], [0, 0, 1]]

  This is scipy's intrinsic ``Rotation.from_euler("IJK", angles).as_matrix().T``. For
  ``"123"`` the angles are ``(phi, theta, psi)`` (roll, pitch, yaw) and ``C`` is the matrix
  printed in Vincenzi sec. 2, "Euler Angles to Direction Cosine Matrix".

All functions are pure numpy, vectorised over leading dimensions (quaternions ``(..., 4)``,
matrices ``(..., 3, 3)``, angle triples ``(..., 3)``) and never modify their inputs. Invalid
input raises ``ValueError`` with a message naming the problem; no function emits warnings.
"""

from __future__ import annotations

import numpy as np
from attitude_lab.propagation.core.quaternion import quat_continuous, quat_normalize
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "EULER_SEQUENCES",
    "GIMBAL_LOCK_THRESHOLD",
    "dcm_to_euler",
    "dcm_to_quat",
    "euler_to_dcm",
    "euler_to_quat",
    "quat_to_dcm",
    "quat_to_euler",
    "unwrap_euler",
    "validate_dcm",
]

#: The twelve Euler sequences: six Tait-Bryan (three distinct axes), six proper Euler.
EULER_SEQUENCES: tuple[str, ...] = (
    "123",
    "231",
    "312",
    "132",
    "213",
    "321",
    "121",
    "131",
    "212",
    "232",
    "313",
    "323",
)

#: Gimbal lock is declared when the middle angle is within this distance [rad] of its
#: singular value (Tait-Bryan: cos(a2) below it; proper Euler: sin(a2) below it). The DCM
#: elements that separate a1 from a3 have magnitude ``delta`` (the distance to lock), so
#: setting ``a3 = 0`` changes the reconstructed DCM by up to ``2 delta``: the threshold keeps
#: that at ~1e-12 while staying well above the ~1e-16..1e-15 rounding noise of a DCM built
#: exactly at lock (from angles or from a quaternion), so such matrices are recognised.
GIMBAL_LOCK_THRESHOLD = 1e-12

_DEFAULT_TOL = 1e-6


# --------------------------------------------------------------------------------------------
# Quaternion <-> DCM
# --------------------------------------------------------------------------------------------


def quat_to_dcm(q: ArrayLike) -> NDArray[np.float64]:
    """DCM ``C(q) = dcm_BN`` of quaternion(s) ``q_BN``, ``(..., 4) -> (..., 3, 3)``.

    Vincenzi sec. 2, "Quaternion to Direction Cosine Matrix", with ``q = [q1, q2, q3, q4]``
    = ``[x, y, z, w]``::

        C = [[q1²-q2²-q3²+q4²,  2(q1q2+q3q4),      2(q1q3-q2q4)    ],
             [2(q1q2-q3q4),     -q1²+q2²-q3²+q4²,  2(q2q3+q1q4)    ],
             [2(q1q3+q2q4),     2(q2q3-q1q4),      -q1²-q2²+q3²+q4²]]

    ``C`` maps inertial to body components (``v_B = C v_N``) and equals ``R(q)^T``, i.e.
    ``Rotation.from_quat(q).as_matrix().T`` in scipy. ``q`` and ``-q`` give the same ``C``.

    The input is normalised first, so any non-zero scale is accepted. Raises ``ValueError``
    for a wrong shape (last axis not 4) and for zero, NaN or infinite quaternions.
    """
    q = quat_normalize(q, name="q")
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz, ww = x * x, y * y, z * z, w * w
    xy, xz, yz = x * y, x * z, y * z
    xw, yw, zw = x * w, y * w, z * w
    rows = [
        [xx - yy - zz + ww, 2.0 * (xy + zw), 2.0 * (xz - yw)],
        [2.0 * (xy - zw), -xx + yy - zz + ww, 2.0 * (yz + xw)],
        [2.0 * (xz + yw), 2.0 * (yz - xw), -xx - yy + zz + ww],
    ]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def validate_dcm(
    C: ArrayLike,
    *,
    tol: float = _DEFAULT_TOL,
    orthonormalize: bool = False,
    name: str = "dcm",
) -> NDArray[np.float64]:
    """Check that ``C`` ``(..., 3, 3)`` holds proper rotation matrices and return it as floats.

    Refuses, with a ``ValueError`` naming ``name`` and the problem:

    * a shape whose last two axes are not ``(3, 3)``;
    * NaN or infinite elements;
    * ``det C < 0``: an improper rotation (a reflection), which no attitude represents;
    * ``det C == 0`` (singular), when ``orthonormalize`` is asked for;
    * ``max |C C^T - I| > tol`` (not orthonormal), reporting the measured value.

    With ``orthonormalize=True`` a matrix with ``det C > 0`` is not refused for being
    non-orthonormal: every matrix is replaced by its nearest rotation in the Frobenius norm,
    ``U V^T`` from the SVD ``C = U S V^T``. Without it the input values are returned unchanged
    (as a new float array).
    """
    arr = np.array(C, dtype=float, copy=True)
    if arr.ndim < 2 or arr.shape[-2:] != (3, 3):
        raise ValueError(f"{name} must have shape (..., 3, 3); got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got NaN or infinite elements")
    det = np.linalg.det(arr)
    if np.any(det < 0.0):
        idx = _first_index(det < 0.0)
        raise ValueError(
            f"{_label(name, idx)} is an improper rotation (det = {float(det[idx]):+.6g}): "
            "a reflection, not an attitude"
        )
    if orthonormalize:
        if np.any(det == 0.0):
            raise ValueError(f"{_label(name, _first_index(det == 0.0))} is singular (det = 0)")
        u, _, vt = np.linalg.svd(arr)
        # det(U V^T) = sign(det C) = +1 here, so U V^T is already proper.
        return u @ vt
    err = np.max(np.abs(arr @ np.swapaxes(arr, -1, -2) - np.eye(3)), axis=(-2, -1))
    if np.any(err > tol):
        idx = _first_index(err == np.max(err))
        raise ValueError(
            f"{_label(name, idx)} is not orthonormal within tol={tol:g}: "
            f"max |C C^T - I| = {float(err[idx]):.3g}"
        )
    return arr


def _first_index(mask: NDArray[np.bool_]) -> tuple[int, ...]:
    """Index tuple of the first True of ``mask`` (``()`` for a 0-d mask), for error messages."""
    if mask.ndim == 0:
        return ()
    return tuple(int(i) for i in np.argwhere(mask)[0])


def _label(name: str, idx: tuple[int, ...]) -> str:
    """``name`` for a single matrix, ``name[i, j]`` for one element of a batch."""
    return f"{name}[{', '.join(map(str, idx))}]" if idx else name


def dcm_to_quat(
    C: ArrayLike,
    q_prev: ArrayLike | None = None,
    *,
    tol: float = _DEFAULT_TOL,
    orthonormalize: bool = False,
) -> NDArray[np.float64]:
    """Quaternion(s) ``q_BN = [x, y, z, w]`` of DCM(s) ``C = dcm_BN``, ``(..., 3, 3) -> (..., 4)``.

    Vincenzi sec. 2, "Direction Cosine Matrix (DCM) to Quaternion": if ``trace C > 0``,
    ``q4 = 1/2 sqrt(1 + trace C)`` and ``q1 = (C23 - C32) / (4 q4)``,
    ``q2 = (C31 - C13) / (4 q4)``, ``q3 = (C12 - C21) / (4 q4)``; otherwise the component of
    the largest diagonal element ``Cii`` is computed first (e.g. ``q1 = 1/2 sqrt(1 + C11 - C22
    - C33)``) and the others from the symmetric and antisymmetric parts of ``C``. The pivot is
    never smaller than 1/2, so no branch divides by a small number. The result is normalised
    and is the inverse of :func:`quat_to_dcm`.

    Sign (double cover): each branch returns its pivot component positive. Then, as in the
    seed, ``q`` is flipped when ``q · q_prev < 0``. For a single matrix ``(3, 3)`` or a series
    ``(N, 3, 3)``, ``q_prev`` (shape ``(4,)``) is the reference of the first sample and the
    series is made sign-continuous along axis 0
    (:func:`propagation.core.quaternion.quat_continuous`).
    Inputs with more leading dimensions are converted element-wise, without continuity; passing
    ``q_prev`` with them raises ``ValueError``.

    ``C`` is checked by :func:`validate_dcm` with ``tol`` and ``orthonormalize``.
    """
    C = validate_dcm(C, tol=tol, orthonormalize=orthonormalize, name="dcm")
    c11, c12, c13 = C[..., 0, 0], C[..., 0, 1], C[..., 0, 2]
    c21, c22, c23 = C[..., 1, 0], C[..., 1, 1], C[..., 1, 2]
    c31, c32, c33 = C[..., 2, 0], C[..., 2, 1], C[..., 2, 2]
    trace = c11 + c22 + c33

    # Branch per matrix: 3 -> scalar (trace > 0), else 0/1/2 -> largest diagonal element.
    branch = np.where(trace > 0.0, 3, np.argmax(np.stack([c11, c22, c33], axis=-1), axis=-1))

    # 4 * (pivot component)^2 of each branch; the chosen one is >= 1, so sqrt is safe.
    four_sq = np.stack(
        [1.0 + c11 - c22 - c33, 1.0 - c11 + c22 - c33, 1.0 - c11 - c22 + c33, 1.0 + trace], axis=-1
    )
    pivot = 0.5 * np.sqrt(np.take_along_axis(four_sq, branch[..., None], -1)[..., 0])
    denom = 4.0 * pivot

    # Products 4 qa qb from C (Vincenzi's formulas), then divide by 4 q_pivot.
    xy, xz, yz = c12 + c21, c13 + c31, c23 + c32
    xw, yw, zw = c23 - c32, c31 - c13, c12 - c21
    candidates = {
        0: (pivot, xy / denom, xz / denom, xw / denom),
        1: (xy / denom, pivot, yz / denom, yw / denom),
        2: (xz / denom, yz / denom, pivot, zw / denom),
        3: (xw / denom, yw / denom, zw / denom, pivot),
    }
    q = np.zeros(C.shape[:-2] + (4,))
    for b, comps in candidates.items():
        mask = branch == b
        q[mask] = np.stack(comps, axis=-1)[mask]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)

    if q.ndim <= 2:
        prev = None
        if q_prev is not None:
            prev = np.asarray(q_prev, dtype=float)
            if prev.shape != (4,) or not np.all(np.isfinite(prev)):
                raise ValueError(f"q_prev must be a finite quaternion of shape (4,); got {prev}")
        q = quat_continuous(q, prev)
    elif q_prev is not None:
        raise ValueError(
            "q_prev is only supported for a single DCM (3, 3) or a series (N, 3, 3); "
            f"got DCMs of shape {C.shape}"
        )
    return q


# --------------------------------------------------------------------------------------------
# Euler angles <-> DCM
# --------------------------------------------------------------------------------------------


def _parse_sequence(sequence: str) -> tuple[int, int, int]:
    """0-based axes ``(i, j, k)`` of a sequence string; ``ValueError`` listing the valid ones."""
    if not isinstance(sequence, str) or sequence not in EULER_SEQUENCES:
        raise ValueError(
            f"unknown Euler sequence {sequence!r}; "
            f"valid sequences are: {', '.join(EULER_SEQUENCES)}"
        )
    i, j, k = (int(ch) - 1 for ch in sequence)
    return i, j, k


def _elementary(axis: int, angle: NDArray[np.float64]) -> NDArray[np.float64]:
    """Elementary frame (passive) rotation ``R_axis(angle)`` [rad], ``(...) -> (..., 3, 3)``."""
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    a, b = (axis + 1) % 3, (axis + 2) % 3
    out[..., axis, axis] = 1.0
    out[..., a, a] = c
    out[..., b, b] = c
    out[..., a, b] = s
    out[..., b, a] = -s
    return out


def _angles_array(angles: ArrayLike, degrees: bool) -> NDArray[np.float64]:
    arr = np.asarray(angles, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"Euler angles must have shape (..., 3); got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("Euler angles must be finite; got NaN or infinite values")
    return np.deg2rad(arr) if degrees else arr


def euler_to_dcm(
    angles: ArrayLike, sequence: str = "123", *, degrees: bool = True
) -> NDArray[np.float64]:
    """DCM ``C = dcm_BN`` of Euler angles of ``sequence``, ``(..., 3) -> (..., 3, 3)``.

    Sequence ``"ijk"`` means ``C = Rk(a3) Rj(a2) Ri(a1)`` with ``R1, R2, R3`` the elementary
    frame rotations (module docstring): first about body axis ``i`` by ``a1``, then about the
    new ``j`` by ``a2``, then about the new ``k`` by ``a3``. Equals scipy's
    ``Rotation.from_euler("IJK", angles).as_matrix().T`` (intrinsic, uppercase). For ``"123"``
    this is the matrix of Vincenzi sec. 2, "Euler Angles to Direction Cosine Matrix", with
    ``(phi, theta, psi) = (a1, a2, a3)``.

    ``angles`` are in degrees unless ``degrees=False``; any value is accepted (no range
    restriction). Raises ``ValueError`` for an unknown sequence (listing the 12 valid ones:
    :data:`EULER_SEQUENCES`), a last axis that is not 3, or non-finite angles.
    """
    i, j, k = _parse_sequence(sequence)
    a = _angles_array(angles, degrees)
    return _elementary(k, a[..., 2]) @ _elementary(j, a[..., 1]) @ _elementary(i, a[..., 0])


def _wrap_pi(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap angles [rad] into (-pi, pi]; -pi (e.g. from atan2(-0.0, -1)) becomes +pi."""
    return x - 2.0 * np.pi * np.ceil((x - np.pi) / (2.0 * np.pi))


def dcm_to_euler(
    C: ArrayLike,
    sequence: str = "123",
    *,
    degrees: bool = True,
    tol: float = _DEFAULT_TOL,
    check: bool = True,
) -> NDArray[np.float64]:
    """Euler angles ``(a1, a2, a3)`` of ``sequence`` for DCM(s), ``(..., 3, 3) -> (..., 3)``.

    Inverse of :func:`euler_to_dcm` (same convention, ``C = Rk(a3) Rj(a2) Ri(a1)``); ``C`` is
    checked by :func:`validate_dcm` with ``tol``, unless ``check=False`` (for matrices the
    caller built from unit quaternions, e.g. :meth:`~propagation.core.trajectory.Trajectory.euler`:
    the check would cost most of the conversion). Returned in degrees unless ``degrees=False``.

    Output ranges (each attitude has exactly one representation in them, except at gimbal lock):

    * Tait-Bryan (``"123"``, ``"231"``, ``"312"``, ``"132"``, ``"213"``, ``"321"``):
      ``a1, a3`` in (-180, 180], ``a2`` in [-90, 90];
    * proper Euler (``"121"``, ``"131"``, ``"212"``, ``"232"``, ``"313"``, ``"323"``):
      ``a1, a3`` in (-180, 180], ``a2`` in [0, 180].

    For ``"123"`` this is Vincenzi sec. 2, "DCM to Euler Angles", with docs/conventions.md errata:
    ``theta = asin(C31)``, ``phi = atan2(-C32, C33)``, ``psi = atan2(-C21, C11)``. For accuracy
    the implementation uses ``a2 = atan2(C31, hypot(C32, C33))`` (exact near ±90 deg where
    ``asin`` loses half the digits) and takes ``a3`` from the combination ``a1 ± a3``, which
    ``C`` always determines to rounding, so that DCM -> Euler -> DCM reproduces ``C`` to
    ~1e-15 even a hair away from gimbal lock.

    Gimbal lock (Tait-Bryan ``a2 = ±90``, proper Euler ``a2 = 0`` or ``180``) is declared when
    the middle angle is within :data:`GIMBAL_LOCK_THRESHOLD` (1e-12 rad) of the singular value,
    i.e. when ``C`` no longer separates ``a1`` from ``a3`` beyond rounding. There only
    ``a1 + a3`` or ``a1 - a3`` is defined; as in Vincenzi, ``a3 = 0`` and ``a1`` takes the whole
    rotation. For ``"123"`` that is the errata-corrected ``phi = atan2(C12, -C13)`` at
    ``theta = +90`` and ``phi = atan2(-C12, C13)`` at ``theta = -90`` (computed as
    ``atan2(C12 + C23, C22 - C13)`` and ``atan2(C23 - C12, C22 + C13)``, which equal them at
    lock and average out rounding). ``a2`` keeps its computed value (it is not snapped) and no
    warning is emitted. Just outside the threshold ``a1`` and ``a3`` are individually
    ill-conditioned (error ~1e-16 / distance-to-lock rad, e.g. ~1e-7 rad at 1e-9 rad from lock)
    but together still reproduce ``C`` to rounding. A noisy input matrix (within ``tol`` but
    far from rounding level) near lock therefore gets some ``a3 != 0`` that matches its noise.
    """
    i, j, k = _parse_sequence(sequence)
    C = validate_dcm(C, tol=tol, name="dcm") if check else np.asarray(C, dtype=float)
    proper = i == k
    if proper:
        k = 3 - i - j  # the third axis, not used in the sequence itself
    # Parity of (i, j, k): +1 for cyclic orders (123, 231, 312), -1 otherwise.
    eps = 1.0 if (j - i) % 3 == 1 else -1.0
    # Relabel axes so that (i, j, k) -> (1, 2, 3): Cp = P C P^T. For an odd permutation P has
    # det -1, which turns every elementary rotation angle into its negative; hence the eps
    # factors below. This reduces all 12 sequences to "123" or "121".
    perm = [i, j, k]
    Cp = C[..., perm, :][..., :, perm]
    c = {(r + 1, s + 1): Cp[..., r, s] for r in range(3) for s in range(3)}

    if proper:
        # "121": C11 = cos a2, (C12, C13) = sin a2 (sin a1, -cos a1),
        # (C21, C31) = sin a2 (sin a3, cos a3),
        # C23 - C32 = (1 + cos a2) sin(a1 + a3), C22 + C33 = (1 + cos a2) cos(a1 + a3),
        # C23 + C32 = (1 - cos a2) sin(a1 - a3), C22 - C33 = (1 - cos a2) cos(a1 - a3).
        sin_a2 = np.hypot(c[1, 2], c[1, 3])
        a2 = np.arctan2(sin_a2, c[1, 1])
        a1 = np.arctan2(c[1, 2], -eps * c[1, 3])
        plus = np.arctan2(eps * (c[2, 3] - c[3, 2]), c[2, 2] + c[3, 3])
        minus = np.arctan2(eps * (c[2, 3] + c[3, 2]), c[2, 2] - c[3, 3])
        distance = sin_a2
        upper = c[1, 1] >= 0.0  # a2 near 0: a1 + a3 is the well-defined combination
    else:
        # "123": C31 = sin a2, (C32, C33) = cos a2 (-sin a1, cos a1),
        # (C21, C11) = cos a2 (-sin a3, cos a3),
        # C12 + C23 = (1 + sin a2) sin(a1 + a3), C22 - C13 = (1 + sin a2) cos(a1 + a3),
        # C23 - C12 = (1 - sin a2) sin(a1 - a3), C22 + C13 = (1 - sin a2) cos(a1 - a3).
        cos_a2 = np.hypot(c[3, 2], c[3, 3])
        a2 = eps * np.arctan2(c[3, 1], cos_a2)
        a1 = np.arctan2(-eps * c[3, 2], c[3, 3])
        plus = np.arctan2(eps * (c[1, 2] + c[2, 3]), c[2, 2] - c[1, 3])
        minus = np.arctan2(eps * (c[2, 3] - c[1, 2]), c[2, 2] + c[1, 3])
        distance = cos_a2
        upper = c[3, 1] >= 0.0  # eps * a2 >= 0: a1 + a3 is the well-defined combination

    # The chosen combination has a factor (1 + |.|) >= 1 in C, so it is exact to rounding;
    # a3 inherits a1's error and the pair reproduces C.
    a3 = np.where(upper, plus - a1, a1 - minus)
    locked = distance < GIMBAL_LOCK_THRESHOLD
    a1 = np.where(locked, np.where(upper, plus, minus), a1)
    a3 = np.where(locked, 0.0, a3)

    out = np.stack([_wrap_pi(a1), a2, _wrap_pi(a3)], axis=-1)
    return np.rad2deg(out) if degrees else out


# --------------------------------------------------------------------------------------------
# Composites and time series
# --------------------------------------------------------------------------------------------


def euler_to_quat(
    angles: ArrayLike, sequence: str = "123", *, degrees: bool = True
) -> NDArray[np.float64]:
    """Quaternion(s) ``q_BN`` of Euler angles, ``(..., 3) -> (..., 4)``: Euler -> DCM -> quaternion.

    Vincenzi sec. 2, "Composite Conversions": :func:`euler_to_dcm` then
    :func:`dcm_to_quat`, so a series ``(N, 3)`` comes back sign-continuous along axis 0.
    """
    return dcm_to_quat(euler_to_dcm(angles, sequence=sequence, degrees=degrees))


def quat_to_euler(
    q: ArrayLike, sequence: str = "123", *, degrees: bool = True
) -> NDArray[np.float64]:
    """Euler angles of quaternion(s) ``q_BN``, ``(..., 4) -> (..., 3)``: quaternion -> DCM -> Euler.

    Vincenzi sec. 2, "Composite Conversions": :func:`quat_to_dcm` (which normalises ``q``
    and refuses zero or non-finite ones) then :func:`dcm_to_euler`, with its ranges and
    gimbal-lock rule.
    """
    return dcm_to_euler(quat_to_dcm(q), sequence=sequence, degrees=degrees)


def unwrap_euler(angles: ArrayLike, *, degrees: bool = True, axis: int = 0) -> NDArray[np.float64]:
    """Unwrap a time series of Euler angles ``(N, 3)`` so each angle is continuous in time.

    Removes the full-turn jumps (360 deg, or 2 pi rad with ``degrees=False``) that the wrapped
    ranges of :func:`dcm_to_euler` introduce, along ``axis`` (time, default 0): a steadily
    turning angle then grows without bound, as in Vincenzi Fig. 5. Jumps are detected when
    consecutive samples differ by more than half a turn, so the series must be sampled finer
    than that. It cannot remove the half-turn jumps a trajectory makes through gimbal lock
    (where the wrapped representation itself changes branch).
    """
    arr = np.asarray(angles, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ValueError(f"Euler angles must have shape (..., 3); got shape {arr.shape}")
    return np.unwrap(arr, axis=axis, period=360.0 if degrees else 2.0 * np.pi)
