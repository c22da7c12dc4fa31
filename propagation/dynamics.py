"""Rigid-body dynamics: Euler's equations, quaternion kinematics and the conserved quantities.

Vincenzi sec. 1 ("Rotational dynamics", "Quaternion kinematics"); conventions in
docs/conventions.md ("Rigid body"). Everything is in SI units and in body components unless a
``_N`` suffix says inertial. Quaternions are ``q_BN = [x, y, z, w]`` (scalar last).

Shapes: ``inertia_B`` is ``(3, 3)``; states broadcast over leading dimensions, ``omega_B``
``(..., 3)``, ``q`` ``(..., 4)``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .quaternion import quat_conjugate, quat_multiply, quat_rotate

__all__ = [
    "TorqueFunction",
    "TorqueFunctionError",
    "call_torque",
    "angular_momentum_B",
    "angular_momentum_N",
    "euler_rhs",
    "fast_state_rhs",
    "inertial_torque",
    "kinetic_energy",
    "percent_variation",
    "principal_axes",
    "quat_rate",
    "state_rhs",
    "validate_inertia",
    "validate_vector",
]

#: A torque model: ``torque(t, q_BN (4,), omega_B (3,)) -> torque_B (3,)`` [N m].
TorqueFunction = Callable[[float, NDArray[np.float64], NDArray[np.float64]], ArrayLike]


class TorqueFunctionError(ValueError):
    """A user torque callable raised, or returned something other than 3 finite numbers.

    The message says so and at which time; the callable's own exception is ``__cause__``.
    """


def call_torque(
    torque: TorqueFunction, t: float, q: NDArray[np.float64], omega_B: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``torque(t, q, omega_B)`` as a (3,) float array; :class:`TorqueFunctionError` if it
    raises (the original exception chained as the cause) or returns a wrong shape."""
    try:
        m = np.asarray(torque(t, q, omega_B), dtype=float)
    except Exception as exc:  # any error of user code: name it and keep it as the cause
        raise TorqueFunctionError(
            f"the torque callable raised at t = {float(t):.6g} s: {type(exc).__name__}: {exc}"
        ) from exc
    if m.shape != (3,):
        raise TorqueFunctionError(
            f"the torque callable returned shape {m.shape} at t = {float(t):.6g} s; "
            "it must return 3 numbers (N m, body frame)"
        )
    return m


def validate_vector(v: ArrayLike, *, name: str, size: int = 3) -> NDArray[np.float64]:
    """Return ``v`` as a finite float vector ``(size,)``; ``ValueError`` naming ``name``."""
    try:
        arr = np.asarray(v, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a list of {size} numbers") from exc
    if arr.shape != (size,):
        raise ValueError(f"{name} must have {size} components; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got {arr.tolist()}")
    return arr


def validate_inertia(
    inertia: ArrayLike, *, name: str = "inertia_B", rtol: float = 1e-9
) -> NDArray[np.float64]:
    """Check and return a physical inertia tensor ``(3, 3)`` [kg m^2] about the centre of mass.

    Accepts a full symmetric 3x3 tensor (products of inertia allowed) or, for convenience, the
    three principal moments ``(3,)`` (returned as a diagonal tensor). Rules, each with its own
    ``ValueError`` naming ``name``: finite numbers; symmetric within ``rtol`` of its scale;
    positive definite; principal moments obey the triangle inequalities ``I1 + I2 >= I3`` (and
    cyclic), allowing ``rtol`` relative slack so a flat plate (``I1 + I2 = I3``) is accepted.
    """
    try:
        arr = np.asarray(inertia, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a 3x3 matrix or 3 principal moments of numbers") from exc
    if arr.shape == (3,):
        arr = np.diag(arr)
    if arr.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 matrix or 3 principal moments; got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    scale = float(np.max(np.abs(arr)))
    if scale == 0.0:
        raise ValueError(f"{name} is zero; moments of inertia must be positive")
    asym = float(np.max(np.abs(arr - arr.T)))
    if asym > rtol * scale:
        raise ValueError(
            f"{name} must be symmetric (I12 = I21, ...); largest asymmetry is {asym:.3g} kg m^2"
        )
    arr = 0.5 * (arr + arr.T)
    moments = np.linalg.eigvalsh(arr)
    if moments[0] <= 0.0:
        raise ValueError(
            f"{name} must be positive definite; its principal moments are "
            f"{np.array2string(moments, precision=6)} kg m^2"
        )
    i1, i2, i3 = moments  # ascending, so I1 + I2 >= I3 is the only binding inequality
    if i1 + i2 < i3 * (1.0 - rtol):
        raise ValueError(
            f"{name} violates the triangle inequality I1 + I2 >= I3 of a physical body: "
            f"principal moments {i1:.6g} + {i2:.6g} < {i3:.6g} kg m^2"
        )
    return arr


def principal_axes(inertia_B: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Principal moments ``(3,)`` ascending and axes ``(3, 3)`` of a symmetric inertia tensor.

    ``axes[:, k]`` is the k-th principal axis in body components and ``axes`` is a proper
    rotation (det +1), so ``inertia_B = axes @ diag(moments) @ axes.T`` and principal-frame
    components are ``v_P = axes.T @ v_B``.
    """
    moments, axes = np.linalg.eigh(np.asarray(inertia_B, dtype=float))
    if np.linalg.det(axes) < 0.0:
        axes = axes.copy()
        axes[:, 2] = -axes[:, 2]
    return moments, axes


def euler_rhs(
    omega_B: ArrayLike, inertia_B: ArrayLike, torque_B: ArrayLike = 0.0
) -> NDArray[np.float64]:
    """Euler's equations ``omega_dot = I^-1 (M - omega x (I omega))``, ``(..., 3)`` [rad/s^2].

    Vincenzi sec. 1 "Rotational dynamics"; ``inertia_B`` ``(3, 3)`` may be a full tensor.
    """
    omega = np.asarray(omega_B, dtype=float)
    inertia = np.asarray(inertia_B, dtype=float)
    h = omega @ inertia.T
    rhs = np.asarray(torque_B, dtype=float) - np.cross(omega, h)
    return np.linalg.solve(inertia, rhs[..., None])[..., 0]


def quat_rate(q: ArrayLike, omega_B: ArrayLike) -> NDArray[np.float64]:
    """Quaternion kinematics ``q_dot = 1/2 q ⊗ [omega_B, 0] = 1/2 L(q) [omega_B, 0]``, ``(..., 4)``.

    Vincenzi sec. 1 "Quaternion kinematics".
    """
    omega = np.asarray(omega_B, dtype=float)
    pure = np.concatenate([omega, np.zeros(omega.shape[:-1] + (1,))], axis=-1)
    return 0.5 * quat_multiply(q, pure)


def state_rhs(
    t: float,
    x: NDArray[np.float64],
    inertia_B: NDArray[np.float64],
    torque: TorqueFunction | NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Right-hand side of the 7-state ``x = [q (4), omega_B (3)]`` (Vincenzi sec. 1).

    ``torque`` is ``None`` (torque-free), a constant body vector ``(3,)`` or a
    :data:`TorqueFunction`. This straightforward numpy form is the reference right-hand side of
    the ``"scipy-rk45"`` method and of the benchmark baseline.
    """
    q = x[:4]
    omega = x[4:]
    if torque is None:
        m = 0.0
    elif callable(torque):
        m = call_torque(torque, t, q, omega)
    else:
        m = torque
    return np.concatenate([quat_rate(q, omega), euler_rhs(omega, inertia_B, m)])


def fast_state_rhs(
    inertia_B: ArrayLike, torque_B: TorqueFunction | ArrayLike | None = None
) -> Callable[[float, NDArray[np.float64]], NDArray[np.float64]]:
    """``f(t, x)`` equal to :func:`state_rhs` for one 7-state ``x = [q (4), omega_B (3)]``.

    The same equations (Vincenzi sec. 1) in scalar float arithmetic with ``I^-1`` computed
    once: several times less overhead per call than the broadcasting form, which dominates a
    tight-tolerance ``solve_ivp``. ``torque_B`` as in :func:`state_rhs`.
    """
    inertia = np.asarray(inertia_B, dtype=float)
    (a, b, c), (d, e, f), (g, h, i) = np.linalg.inv(inertia).tolist()
    (j11, j12, j13), (j21, j22, j23), (j31, j32, j33) = inertia.tolist()
    torque_fn = torque_B if callable(torque_B) else None
    m_const = (
        (0.0, 0.0, 0.0) if torque_B is None or torque_fn else tuple(np.asarray(torque_B, float))
    )

    def rhs(t: float, x: NDArray[np.float64]) -> NDArray[np.float64]:
        qx, qy, qz, qw, p, q, r = x.tolist()
        if torque_fn is None:
            m1, m2, m3 = m_const
        else:
            m1, m2, m3 = call_torque(torque_fn, t, x[:4], x[4:]).tolist()
        h1 = j11 * p + j12 * q + j13 * r
        h2 = j21 * p + j22 * q + j23 * r
        h3 = j31 * p + j32 * q + j33 * r
        # M - omega x h
        r1, r2, r3 = m1 - (q * h3 - r * h2), m2 - (r * h1 - p * h3), m3 - (p * h2 - q * h1)
        return np.array(
            [
                0.5 * (qw * p + qy * r - qz * q),
                0.5 * (qw * q + qz * p - qx * r),
                0.5 * (qw * r + qx * q - qy * p),
                -0.5 * (qx * p + qy * q + qz * r),
                a * r1 + b * r2 + c * r3,
                d * r1 + e * r2 + f * r3,
                g * r1 + h * r2 + i * r3,
            ]
        )

    return rhs


def inertial_torque(torque_N: ArrayLike) -> TorqueFunction:
    """A torque fixed in the inertial frame, as a :data:`TorqueFunction` returning body components.

    ``torque_B = C(q) torque_N = R(q)^T torque_N`` with ``q = q_BN``.
    """
    m_N = validate_vector(torque_N, name="torque_N")

    def torque(t: float, q: NDArray[np.float64], omega_B: NDArray[np.float64]) -> NDArray:
        return quat_rotate(quat_conjugate(q), m_N)

    return torque


def angular_momentum_B(omega_B: ArrayLike, inertia_B: ArrayLike) -> NDArray[np.float64]:
    """Body-frame angular momentum ``h_B = I omega_B`` [N m s], ``(..., 3)``."""
    return np.asarray(omega_B, dtype=float) @ np.asarray(inertia_B, dtype=float).T


def angular_momentum_N(q: ArrayLike, omega_B: ArrayLike, inertia_B: ArrayLike) -> NDArray:
    """Inertial angular momentum ``h_N = R(q) I omega_B`` [N m s], ``(..., 3)``."""
    return quat_rotate(q, angular_momentum_B(omega_B, inertia_B))


def kinetic_energy(omega_B: ArrayLike, inertia_B: ArrayLike) -> NDArray[np.float64]:
    """Rotational kinetic energy ``T = 1/2 omega^T I omega`` [J], ``(...)``."""
    omega = np.asarray(omega_B, dtype=float)
    return 0.5 * np.sum(omega * angular_momentum_B(omega, inertia_B), axis=-1)


def percent_variation(x: ArrayLike) -> float:
    """Vincenzi's conservation figure ``(max x - min x) / max x * 100`` [%] of a series ``(N,)``."""
    arr = np.asarray(x, dtype=float)
    top = float(np.max(arr))
    if top == 0.0:
        return 0.0
    return float((top - np.min(arr)) / top * 100.0)
