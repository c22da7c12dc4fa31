"""Patera's slewing and rotational transformations of a single axis: ``"slewing"``.

R. P. Patera, "Attitude Propagation Using Slewing and Rotational Transformations of a Single
Axis" (docs/references.md). Every public function below cites the paper's equation
numbers. The sections of this module follow the paper's:

* Section 2 (eqs. 1-11): slewing of a single axis about a fixed axis,
  :func:`fixed_axis_slewing` (eqs. 8 and 9) and :func:`ishlinskii_angle` (eqs. 10-11);
* Section 3 (eqs. 12-26): the general algorithm for a rate vector slewing about a fixed
  slew-rate vector, :func:`cone_epsilon` (eq. 16), :func:`cone_rate_ratio` (eq. 17),
  :func:`cone_angles` (eqs. 19, 20, 24), :func:`slewing_transformation` (eq. 18) and
  :func:`cone_transformation` (eqs. 21, 25, 26);
* Section 4 (eqs. 27-48): the torque-free axisymmetric body, :func:`axisymmetric_angles`
  (eqs. 28, 30, 34, 36), :func:`axisymmetric_transformation` (eqs. 37, 38 and the Pivot
  quaternion 41-48), :func:`axisymmetric_closed_form` (any axisymmetric inertia tensor);
* Section 5 (eqs. 49-70): pure coning, :func:`coning_transformation` (eqs. 58, 59, 61, 63),
  :func:`coning_tilted_transformation` (eqs. 64, 65, 68, 69), :func:`coning_euler_vector`
  (eq. 70);
* Section 7: the sub-interval recipe for any rate history, :func:`fit_cone`,
  :func:`subinterval_increments`, :func:`propagate_rates`, and the method's :func:`run`.

Frames and signs
----------------
Our convention (docs/conventions.md): ``q = q_BN = [x, y, z, w]``; its active rotation ``R(q)`` maps
body components to inertial components, ``v_N = R(q) v_B``; ``dcm_BN = R(q)^T``; kinematics
``q_dot = 1/2 q ⊗ [omega_B, 0]``, i.e. ``R_dot = R [omega_B x]``.

The paper writes transformations ``R(axis, angle)`` and products of them. The single function
:func:`~propagation.core.patera_frames.paper_rotation` turns one of them into our quaternion;
everything else in the project goes through it. The mapping, derived here and checked by the tests
(``tests/test_slewing.py::test_cross_frames_*``):

1. **Sections 3-7 ("body to inertial", said with eq. 18).** ``R(n, a)`` is the *active*
   right-handed rotation by ``a`` about the unit vector ``n`` given in body components, i.e.
   ``quat_from_axis_angle(n, a)``. A product is read in the order written, each rotation about
   the body's current axes (an intrinsic sequence), which for active matrices is the ordinary
   matrix product in written order: ``U = X Y`` is ``q_U = q_X ⊗ q_Y``.
2. **U is the body-frame increment.** For a motion from ``t = 0`` to ``T``,
   ``q_BN(T) = q_BN(0) ⊗ q_U``, i.e. ``R(q(T)) = R(q(0)) U`` and ``U = R(q(0))^T R(q(T))``
   maps body components at ``T`` to body components at ``0`` (with ``q(0)`` the identity it is
   the body-to-inertial matrix, the paper's wording). Proof for the cone of Section 3: let the
   rates be ``omega(t) = R(k, Omega(t)) omega_0(t)`` with ``omega_0(t)`` along a fixed
   direction and ``Omega_dot = alpha`` (eq. 12). Write ``dR = R(q0)^T R(q(t)) = M R(k, Omega)^T``.
   Then ``M_dot = dR_dot R(k, Omega) + dR R(k, Omega) [alpha k x]
   = M [(omega_0 + alpha k) x]``, and ``omega_0 + alpha k = psi b`` has the fixed direction
   ``b`` (eqs. 16-17), so ``M = R(b, Delta)`` with ``Delta = ∫ psi dt`` and
   ``dR = R(b, Delta) R(k, -Omega)``: eq. 25 exactly, read as in 1. Eq. 26 follows from
   ``R(b, D) R(k, -W) = R(k, -W) R(R(k, W) b, D)`` with ``c = R(k, Omega) b`` (eq. 40).
3. **Section 2 (eqs. 1-11) and the increments of Section 6 (eqs. 75-76) reference inertial to
   body** (said with eq. 18). There ``R(n, a)`` is the *frame* (passive) rotation, whose
   matrix is ``R_active(n, -a)``: ``quat_from_axis_angle(n, -a)``, products again in written
   order. Section 2's setting is the dual of Section 3's: an axis ``A`` fixed in the body
   sweeps a cone about the inertially fixed rate direction ``z``, reaching
   ``B = R_active(z, lambda) A``. Only with this reading do eqs. 8 and 9 agree for that ``B``
   (the active reading would need ``B = R_active(z, -lambda) A``, the opposite sweep), and the
   slew that carries ``A`` to ``B`` (eq. 2) is the active rotation ``U_S^T``, the conjugate of
   the quaternion returned here. Eq. 9 read this way is, as a matrix, exactly eq. 18 (and
   eq. 77) read as in 1, which is what the paper's remark under eq. 18 ("the associated angles
   change sign, since they reference body to inertial rather than inertial to body") says. The
   product of eq. 76, read this way, ``Π R_active(-omega_N,i dt)``, converges to eq. 77; read
   actively it converges to a different rotation (the test settles it).

Section 7 recipe: order of accuracy
-----------------------------------
On a sub-interval of length ``h`` the recipe fits the cone through the rate directions at the
start, middle and end (:func:`fit_cone`; exact when the motion is a cone) and assumes the slew
angle grows in proportion to ``∫|omega| dt`` (the condition of Section 3). For a general
motion the true slew angle matches the fitted one at both ends but differs by ``O(h^2)`` in
between, so the fitted rate direction is off by ``O(h^2)`` over a time ``h``: a local attitude
error ``O(h^3)`` and a global error **second order** in ``h``, plus the rate history's error.
Measured: slope 2.00 on a triaxial torque-free body against DOP853 at rtol 1e-13
(``tests/test_slewing.py::test_cross_recipe_second_order_convergence_triaxial``). A fitted
sub-interval must be short enough that the rate direction turns by less than pi per half
sub-interval.

The recipe is symmetric in time (the cone is fitted through the start, middle and end
directions; ``lambda`` by a symmetric Gauss-Legendre rule), so its error expansion in ``h``
has even powers only: one Richardson step on ``n`` and ``2n`` sub-intervals gives a fourth-order
value, a second one a sixth-order value (measured: the Richardson estimate equals the true
error of the ``2n`` result within 5 %, and the extrapolated value converges at slope 4.0;
``tests/test_slewing.py::test_invariant_richardson_estimate_second_order_and_extrapolation_fourth_order``).
:func:`run` uses this by default to choose the sub-intervals of each output interval from
``rtol``/``atol`` (:func:`_adaptive_recipe`): at its defaults the attitude stays within 1e-9 rad
of ``"exact"`` over 200 s on triaxial bodies sampled every 1 s, where the old fixed 8
sub-intervals per output interval were 1e-5 to 4e-3 rad off (benchmarks/bench_slewing.py).

Errata found in the paper (each with the test that settles it in docs/references.md)
------------------------------------------------------------------------------------
* Eq. 14: the second component of ``A x omega`` is ``omega cos(phi) sin(Theta - epsilon)``,
  not ``cos(Theta - epsilon)``; eq. 16 follows only from the sine form.
* Eqs. 45, 47, 48: ``alpha/2`` must be ``Omega/2`` (``alpha`` is a rate in rad/s; the Pivot
  Vector ``V2`` of ``R(k, -Omega)``, eq. 42, has half-angle ``Omega/2``). With ``Omega`` the
  quaternion of eqs. 47-48 equals eq. 37 to round-off; with ``alpha`` it does not.
* Eq. 66: ``R(j, Delta)`` must be ``R(j, epsilon)`` (it is the initial tilt of eq. 64).
* Eq. 16 is written with ``tan^-1``; ``atan2(omega sin(Theta), alpha + omega cos(Theta))`` is
  needed when ``alpha + omega cos(Theta) < 0`` (``epsilon > 90 deg``).
* Eq. 57: ``k`` is the unit vector of ``alpha`` (nomenclature); with ``alpha`` along ``-z``
  (eq. 50), ``R(k_alpha, -Omega) = R(z, Omega) = R(z, Delta)``, so the ``k`` of eqs. 57-65 is
  ``+z``. Eq. 32 carries a stray ``= I/I_T``; the end of Section 3 says "Eq. (6) is a new
  result" where eq. (26) is meant.
* Table 2, case 4 (``I_T = 10``, ``I_S = 30``) violates the triangle inequality
  ``I_S <= 2 I_T`` of a rigid body; as a prescribed rate history it is still well defined.

All functions are pure and vectorised: angles ``(N,)`` (or scalars) give quaternions
``(N, 4)``; vectors are ``(..., 3)``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from attitude_lab.propagation.core.dynamics import principal_axes
from attitude_lab.propagation.core.limits import (
    DEFAULT_MAX_STEPS,
    CancelToken,
    Cost,
    WorkInputs,
    WorkLimitExceeded,
    check_cancel,
    float_option,
    limit_message,
    product,
    resolve_max_steps,
)
from attitude_lab.propagation.core.patera_frames import (
    BODY_TO_INERTIAL,
    INERTIAL_TO_BODY,
    paper_product,
    paper_rotation,
)
from attitude_lab.propagation.core.quaternion import (
    quat_angle,
    quat_conjugate,
    quat_cumprod,
    quat_from_rotvec,
    quat_multiply,
    quat_normalize,
    quat_reduce,
    quat_to_rotvec,
)
from attitude_lab.propagation.methods.base import MethodResult, Problem
from attitude_lab.propagation.methods.rate_history import (
    RATE_RTOL,
    SECONDS_PER_STEP,
    history_steps,
    rate_history,
)
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BODY_TO_INERTIAL",
    "INERTIAL_TO_BODY",
    "axisymmetric_angles",
    "axisymmetric_closed_form",
    "axisymmetric_pivot_vectors",
    "axisymmetric_quaternion_eq47",
    "axisymmetric_transformation",
    "cone_angles",
    "cone_epsilon",
    "cone_rate_ratio",
    "cone_transformation",
    "coning_axes",
    "coning_euler_vector",
    "coning_pivot_vectors",
    "coning_tilted_transformation",
    "coning_transformation",
    "detect_axisymmetry",
    "fit_cone",
    "fixed_axis_slewing",
    "ishlinskii_angle",
    "paper_product",
    "paper_rotation",
    "pivot_quaternion",
    "propagate_rates",
    "run",
    "slewing_transformation",
    "subinterval_increments",
    "to_frame",
]
# BODY_TO_INERTIAL / INERTIAL_TO_BODY live in propagation.core.patera_frames (shared with the
# standard method) and are re-exported here, where the paper's readings are derived.

#: Default relative tolerance for "two principal moments are equal" (see detect_axisymmetry).
AXISYM_RTOL = 1e-12
#: Section 7 sub-intervals per output interval when a fixed count is asked for (``run`` and
#: :func:`propagate_rates` default to Richardson error control instead).
SUBSTEPS_PER_SAMPLE = 8
#: Finest Richardson level: at most ``2**MAX_LEVEL`` sub-intervals per output interval.
MAX_LEVEL = 16
#: Round-off floor [rad] of the per-interval error test (times sqrt(sub-intervals)).
_ROUNDOFF = 32.0 * np.finfo(float).eps
#: Sub-intervals per vectorised batch (tens of ms: the cancel token is checked between).
_BATCH = 8192

_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
_Z = np.array([0.0, 0.0, 1.0])
# Gauss-Legendre 3-point nodes on [-1, 1] and weights: lambda = ∫|omega| dt per sub-interval.
_GL_NODES = np.array([-np.sqrt(0.6), 0.0, np.sqrt(0.6)])
_GL_WEIGHTS = np.array([5.0, 8.0, 5.0]) / 9.0


# --------------------------------------------------------------------------------------------
# Small vector helpers
# --------------------------------------------------------------------------------------------


def _unit(v: ArrayLike, *, name: str) -> NDArray[np.float64]:
    arr = np.asarray(v, dtype=float)
    norm = np.linalg.norm(arr, axis=-1, keepdims=True)
    if np.any(norm == 0.0) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite non-zero vector")
    return arr / norm


def _angle_between(u: NDArray, v: NDArray) -> NDArray[np.float64]:
    """Angle in [0, pi] between vectors ``(..., 3)`` (atan2 form, accurate near 0 and pi)."""
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.sum(u * v, axis=-1))


# --------------------------------------------------------------------------------------------
# Section 2: slewing of a single axis about a fixed axis (eqs. 1-11)
# --------------------------------------------------------------------------------------------


def fixed_axis_slewing(
    axis_A: ArrayLike, axis_z: ArrayLike, lam: ArrayLike, *, form: str = "9"
) -> NDArray[np.float64]:
    """Slewing transformation ``U_S`` of an axis ``A`` about a fixed rate axis ``z``, ``(N, 4)``.

    Section 2: the rate vector has the fixed direction ``z`` and turns the body by
    ``lambda = ∫ omega dt`` (eq. 1, ``U = R(z, lambda)``); the axis ``A`` at angle ``Theta``
    to ``z`` sweeps a cone to ``B = R_active(z, lambda) A``. The rotational part about the axis
    is ``lambda cos(Theta)`` (eq. 3), and

    * eq. 8: ``U_S = R(z, lambda) R[B, -lambda cos(Theta)]``,
    * eq. 9: ``U_S = R[A, -lambda cos(Theta)] R(z, lambda)``,

    read in Section 2's inertial-to-body reference (module docstring, "Frames and signs"). The
    returned quaternion ``q_S`` has ``R(q_S)`` equal to the paper's matrix ``U_S``; the active
    slew carrying ``A`` to ``B`` (eq. 2, ``B = U_S A`` as an active map) is ``conj(q_S)``.
    Numerically this is also eq. 77 (Section 6) with ``phi = lambda``.

    axis_A, axis_z : (3,) vectors (normalised here); lam : (N,) or scalar [rad].
    """
    a = _unit(axis_A, name="axis_A")
    z = _unit(axis_z, name="axis_z")
    lam = np.asarray(lam, dtype=float)
    cos_theta = float(np.dot(a, z))
    ref = INERTIAL_TO_BODY
    if form == "9":
        return paper_product(
            paper_rotation(a, -lam * cos_theta, reference=ref),
            paper_rotation(z, lam, reference=ref),
        )
    if form == "8":
        # B = R_active(z, lambda) A: the body-fixed axis after the sweep (inertial components).
        b = _rotate_about(a, z, lam)
        return paper_product(
            paper_rotation(z, lam, reference=ref),
            paper_rotation(b, -lam * cos_theta, reference=ref),
        )
    raise ValueError(f"form must be '8' or '9'; got {form!r}")


def ishlinskii_angle(theta: ArrayLike) -> NDArray[np.float64]:
    """Eq. 11: ``2 pi (1 - cos(Theta))`` [rad], the solid angle of a cone of half-angle Theta.

    By eq. 10, one full revolution (``lambda = 2 pi``) of :func:`fixed_axis_slewing` is a
    rotation by this angle about ``A`` (Ishlinskii's theorem).
    """
    return 2.0 * np.pi * (1.0 - np.cos(np.asarray(theta, dtype=float)))


def _rotate_about(v: NDArray, axis: NDArray, angle: ArrayLike) -> NDArray[np.float64]:
    """``R_active(axis, angle) v`` by Rodrigues' formula, angle ``(N,)`` -> ``(N, 3)``."""
    angle = np.asarray(angle, dtype=float)[..., None]
    return (
        v * np.cos(angle)
        + np.cross(axis, v) * np.sin(angle)
        + axis * np.dot(axis, v) * (1.0 - np.cos(angle))
    )


# --------------------------------------------------------------------------------------------
# Section 3: omega slewing about a fixed slew-rate vector alpha (eqs. 12-26)
# --------------------------------------------------------------------------------------------


def cone_epsilon(theta: ArrayLike, kappa: ArrayLike) -> NDArray[np.float64]:
    """Eq. 16: angle ``epsilon`` [rad] between the slew axis ``k`` and the axis ``A`` (or ``b``).

    ``theta`` is the angle between ``omega`` and ``k`` (eq. 12) and ``kappa = alpha / omega``
    the constant ratio of slew rate to rate magnitude (signed: ``alpha`` along ``+k`` for
    ``kappa > 0``). ``epsilon = atan2(omega sin(theta), alpha + omega cos(theta))``, in
    ``[0, pi]`` (the paper's ``tan^-1`` fails when ``alpha + omega cos(theta) < 0``). It stays
    constant while ``alpha`` is proportional to ``omega``, the condition of exactness.
    ``theta`` [rad] and ``kappa`` [-] are scalars or arrays (broadcast); same shape returned.
    """
    theta = np.asarray(theta, dtype=float)
    return np.arctan2(np.sin(theta), np.asarray(kappa, dtype=float) + np.cos(theta))


def cone_rate_ratio(theta: ArrayLike, kappa: ArrayLike, *, form: str = "norm") -> NDArray:
    """Eq. 17: ``psi / omega`` with ``psi = |alpha + omega|``, the rate about the axis ``A``.

    ``form="norm"``: ``|kappa k + omega_hat| = sqrt(sin^2 theta + (kappa + cos theta)^2)``;
    ``form="17"``: the paper's ``kappa cos(epsilon) + cos(theta - epsilon)`` (equal to the
    first; tested). ``theta`` [rad], ``kappa`` [-]: scalars or arrays (broadcast).
    """
    theta = np.asarray(theta, dtype=float)
    kappa = np.asarray(kappa, dtype=float)
    if form == "norm":
        return np.hypot(np.sin(theta), kappa + np.cos(theta))
    if form == "17":
        eps = cone_epsilon(theta, kappa)
        return kappa * np.cos(eps) + np.cos(theta - eps)
    raise ValueError(f"form must be 'norm' or '17'; got {form!r}")


def cone_angles(
    lam: ArrayLike, theta: float, kappa: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The three angles of Section 3 from ``lambda = ∫ omega dt`` ``(N,)`` [rad].

    Returns ``(Omega, rot, Delta)``:
    ``Omega = ∫ alpha dt = kappa lambda`` (eq. 19, the slew angle, with ``alpha = kappa omega``);
    ``rot = lambda cos(theta - epsilon)`` (eq. 20, rotation of the body about the axis);
    ``Delta = ∫ psi dt = Omega cos(epsilon) + lambda cos(theta - epsilon)`` (eq. 24).
    """
    lam = np.asarray(lam, dtype=float)
    eps = cone_epsilon(theta, kappa)
    omega_slew = kappa * lam
    rot = lam * np.cos(theta - eps)
    return omega_slew, rot, omega_slew * np.cos(eps) + rot


def _cone_axes(
    omega_dir0: ArrayLike, axis_k: ArrayLike, kappa: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, float]:
    """``(k, b, theta, rho)``: unit slew axis, unit ``b ∥ alpha + omega`` at t0, eq. 12, eq. 17."""
    k = _unit(axis_k, name="axis_k")
    u = _unit(omega_dir0, name="omega_dir0")
    theta = float(_angle_between(u, k))
    s = u + kappa * k  # alpha + omega over omega (Fig. 2): parallel to A
    rho = float(np.linalg.norm(s))
    # rho = 0 only for omega = -alpha; then Delta = 0 and b is irrelevant.
    b = s / rho if rho > 0.0 else k
    return k, b, theta, rho


def slewing_transformation(
    omega_dir0: ArrayLike, axis_k: ArrayLike, kappa: float, lam: ArrayLike, *, form: str = "c"
) -> NDArray[np.float64]:
    """Eq. 18: the slewing transformation ``U_S`` ``(N, 4)`` (body to inertial).

    ``form="c"``: ``U_S = R(k, -Omega) R[c, Omega cos(epsilon)]``;
    ``form="b"``: ``U_S = R[b, Omega cos(epsilon)] R(k, -Omega)``;
    with ``b`` the axis at t0, ``c = R_active(k, Omega) b`` at T (eq. 40), ``Omega`` eq. 19.
    Arguments as :func:`cone_transformation`.
    """
    k, b, theta, _ = _cone_axes(omega_dir0, axis_k, kappa)
    eps = cone_epsilon(theta, kappa)
    omega_slew, _, _ = cone_angles(lam, theta, kappa)
    twist = omega_slew * np.cos(eps)
    if form == "b":
        return paper_product(paper_rotation(b, twist), paper_rotation(k, -omega_slew))
    if form == "c":
        c = _rotate_about(b, k, omega_slew)
        return paper_product(paper_rotation(k, -omega_slew), paper_rotation(c, twist))
    raise ValueError(f"form must be 'b' or 'c'; got {form!r}")


def cone_transformation(
    omega_dir0: ArrayLike, axis_k: ArrayLike, kappa: float, lam: ArrayLike, *, form: str = "25"
) -> NDArray[np.float64]:
    """Section 3's total transformation ``U`` ``(N, 4)``: ``q(T) = q(0) ⊗ U``, exact.

    The rates ``omega(t) = omega(t) R_active(k, Omega(t)) omega_dir0`` slew about the fixed
    body axis ``k`` at ``alpha = kappa omega`` (eq. 12, any time dependence of the magnitude
    ``omega(t)``, any sign), so that ``epsilon`` (eq. 16) is constant. ``lam`` ``(N,)`` is
    ``lambda = ∫ omega dt`` [rad] from t0.

    * ``form="25"``: ``U = R(b, Delta) R(k, -Omega)``;
    * ``form="26"``: ``U = R(k, -Omega) R(c, Delta)``, ``c = R_active(k, Omega) b``;
    * ``form="21"``: ``U = R[b, lambda cos(theta - epsilon)] U_S`` with ``U_S`` of eq. 18
      (the rotational and slewing parts separately; eq. 22 combines them into eq. 25).

    omega_dir0 : (3,) direction of ``omega`` at t0; axis_k : (3,) slew axis; kappa : float.
    """
    k, b, theta, _ = _cone_axes(omega_dir0, axis_k, kappa)
    omega_slew, rot, delta = cone_angles(lam, theta, kappa)
    if form == "25":
        return paper_product(paper_rotation(b, delta), paper_rotation(k, -omega_slew))
    if form == "26":
        c = _rotate_about(b, k, omega_slew)
        return paper_product(paper_rotation(k, -omega_slew), paper_rotation(c, delta))
    if form == "21":
        u_s = slewing_transformation(omega_dir0, axis_k, kappa, lam, form="b")
        return paper_product(paper_rotation(b, rot), u_s)
    raise ValueError(f"form must be '25', '26' or '21'; got {form!r}")


# --------------------------------------------------------------------------------------------
# Section 4: axisymmetric torque-free body (eqs. 27-48)
# --------------------------------------------------------------------------------------------


def axisymmetric_angles(lam: ArrayLike, theta: float, I_T: float, I_S: float) -> dict[str, Any]:
    """Section 4's parameters for ``lambda = ∫ omega dt`` ``(N,)`` [rad].

    Returns a dict with ``kappa = alpha/omega = cos(theta) (I_S/I_T - 1)`` (eq. 30),
    ``epsilon = atan2(I_T sin(theta), I_S cos(theta))`` (eq. 28), ``Omega = kappa lambda``
    (eq. 34), ``Delta = lambda sqrt(sin^2 theta + (I_S/I_T)^2 cos^2 theta)`` (eq. 36), and the
    unit vector ``b`` (eq. 40) in the paper's frame (symmetry axis ``z``, ``omega(0)`` in the
    x-z plane).
    """
    lam = np.asarray(lam, dtype=float)
    ratio = I_S / I_T
    kappa = np.cos(theta) * (ratio - 1.0)
    eps = float(np.arctan2(I_T * np.sin(theta), I_S * np.cos(theta)))
    delta = lam * np.sqrt(np.sin(theta) ** 2 + (ratio * np.cos(theta)) ** 2)
    return {
        "kappa": float(kappa),
        "epsilon": eps,
        "Omega": kappa * lam,
        "Delta": delta,
        "b": np.array([np.sin(eps), 0.0, np.cos(eps)]),
    }


def pivot_quaternion(V1: ArrayLike, V2: ArrayLike) -> NDArray[np.float64]:
    """Quaternion ``(..., 4)`` of ``R(V1, 180) R(V2, 180)`` (Pivot Vectors, Patera 2017).

    Eqs. 47-48: vector part ``V2 x V1``, scalar ``V1 · V2``. (Hamilton check:
    ``[V1, 0] ⊗ [V2, 0] = [V1 x V2, -V1 · V2]``, the same rotation with the opposite sign.)
    """
    v1 = np.asarray(V1, dtype=float)
    v2 = np.asarray(V2, dtype=float)
    v1, v2 = np.broadcast_arrays(v1, v2)
    return np.concatenate([np.cross(v2, v1), np.sum(v1 * v2, axis=-1, keepdims=True)], axis=-1)


def axisymmetric_pivot_vectors(
    epsilon: float,
    Delta: ArrayLike,
    Omega: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Eqs. 44-46: Pivot Vectors ``V1, V2, V3`` ``(N, 3)`` of eqs. 41-43 (erratum: ``Omega``).

    ``R(b, Delta) = R(V1, 180) R(V3, 180)`` (eq. 41) and ``R(k, -Omega) = R(V3, 180)
    R(V2, 180)`` (eq. 42), so ``U = R(V1, 180) R(V2, 180)`` (eq. 43). The paper's eq. 45
    writes ``alpha/2`` in ``V2``; the half-angle of ``R(k, -Omega)`` is ``Omega/2``.
    """
    d = np.asarray(Delta, dtype=float) / 2.0
    o = np.asarray(Omega, dtype=float) / 2.0
    d, o = np.broadcast_arrays(d, o)
    v1 = np.stack([np.sin(d) * np.cos(epsilon), -np.cos(d), -np.sin(d) * np.sin(epsilon)], -1)
    v2 = np.stack([np.sin(o), -np.cos(o), np.zeros_like(o)], -1)
    v3 = np.broadcast_to(np.array([0.0, -1.0, 0.0]), v1.shape).copy()
    return v1, v2, v3


def axisymmetric_quaternion_eq47(
    epsilon: float,
    Delta: ArrayLike,
    half_angle_arg: ArrayLike,
) -> NDArray[np.float64]:
    """Eqs. 47-48 as printed, ``(N, 4)``, with the paper's ``alpha`` slot as an argument.

    ``q = [cos(a/2) sin(D/2) sin(eps), sin(a/2) sin(D/2) sin(eps),
    cos(a/2) sin(D/2) cos(eps) - sin(a/2) cos(D/2)]``,
    ``q0 = cos(D/2) cos(a/2) + sin(a/2) sin(D/2) cos(eps)``. The paper writes ``a = alpha``;
    the correct argument is ``a = Omega`` (erratum; with ``Omega`` this equals eq. 37, tested).
    """
    d = np.asarray(Delta, dtype=float) / 2.0
    a = np.asarray(half_angle_arg, dtype=float) / 2.0
    d, a = np.broadcast_arrays(d, a)
    se, ce = np.sin(epsilon), np.cos(epsilon)
    return np.stack(
        [
            np.cos(a) * np.sin(d) * se,
            np.sin(a) * np.sin(d) * se,
            np.cos(a) * np.sin(d) * ce - np.sin(a) * np.cos(d),
            np.cos(d) * np.cos(a) + np.sin(a) * np.sin(d) * ce,
        ],
        axis=-1,
    )


def axisymmetric_transformation(
    lam: ArrayLike,
    theta: float,
    I_T: float,
    I_S: float,
    *,
    form: str = "37",
) -> NDArray[np.float64]:
    """Section 4's exact transformation ``U`` ``(N, 4)`` in the paper's frame.

    Frame: symmetry (spin) axis ``z``, ``omega(0) = omega [sin(theta), 0, cos(theta)]``
    (eq. 27 with ``phi = 0``), ``lam = ∫ omega dt`` ``(N,)``. ``q(T) = q(0) ⊗ U``.

    * ``form="37"``: ``U = R(b, Delta) R(k, -Omega)``;
    * ``form="38"``: ``U = R(k, -Omega) R(c, Delta)`` with ``c`` of eq. 40;
    * ``form="pivot"``: ``U = R(V1, 180) R(V2, 180)`` (eq. 43) through eqs. 44-46;
    * ``form="47"``: the quaternion of eqs. 47-48 with ``Omega`` in place of ``alpha``.
    """
    p = axisymmetric_angles(lam, theta, I_T, I_S)
    eps, omega_slew, delta, b = p["epsilon"], p["Omega"], p["Delta"], p["b"]
    if form == "37":
        return paper_product(paper_rotation(b, delta), paper_rotation(_Z, -omega_slew))
    if form == "38":
        c = np.stack(
            [
                np.sin(eps) * np.cos(omega_slew),
                np.sin(eps) * np.sin(omega_slew),
                np.full_like(omega_slew, np.cos(eps)),
            ],
            axis=-1,
        )
        return paper_product(paper_rotation(_Z, -omega_slew), paper_rotation(c, delta))
    if form == "pivot":
        v1, v2, _ = axisymmetric_pivot_vectors(eps, delta, omega_slew)
        return pivot_quaternion(v1, v2)
    if form == "47":
        return axisymmetric_quaternion_eq47(eps, delta, omega_slew)
    raise ValueError(f"form must be '37', '38', 'pivot' or '47'; got {form!r}")


def detect_axisymmetry(
    inertia_B: ArrayLike, *, rtol: float = AXISYM_RTOL
) -> tuple[float, float, NDArray[np.float64]] | None:
    """``(I_T, I_S, k_B)`` if two principal moments agree within ``rtol``, else ``None``.

    Two moments are equal when ``|I_a - I_b| <= rtol * max(I)``. ``I_S`` is the unique moment
    and ``k_B`` (3,) its principal axis in body components (from
    :func:`~propagation.core.dynamics.principal_axes`); ``I_T`` is the mean of the pair. A sphere
    (all three equal) returns ``I_T = I_S`` and ``k_B = z`` (any axis is a symmetry axis).
    """
    if not np.isfinite(rtol) or rtol < 0.0:
        raise ValueError(f"axisym_rtol must be a non-negative number; got {rtol}")
    moments, axes = principal_axes(inertia_B)
    tol = rtol * float(np.max(moments))
    low = moments[1] - moments[0] <= tol
    high = moments[2] - moments[1] <= tol
    if low and high:
        mean = float(np.mean(moments))
        return mean, mean, _Z.copy()
    if low:
        return float(0.5 * (moments[0] + moments[1])), float(moments[2]), axes[:, 2].copy()
    if high:
        return float(0.5 * (moments[1] + moments[2])), float(moments[0]), axes[:, 0].copy()
    return None


def to_frame(matrix: NDArray, v: NDArray) -> NDArray[np.float64]:
    """``v @ matrix.T`` for ``v`` ``(..., 3)`` and ``matrix`` ``(3, 3)`` (e.g. a frame ``M_BF``
    taking paper-frame components to body components), written as three column products.

    (numpy's matmul with an inner dimension of 3 is ~30x slower than this on millions of rows.)
    """
    return v[..., 0:1] * matrix[:, 0] + v[..., 1:2] * matrix[:, 1] + v[..., 2:3] * matrix[:, 2]


def _paper_frame(k_B: NDArray, omega0_B: NDArray) -> NDArray[np.float64]:
    """``M_BF`` (3, 3): columns ``e1, e2, e3 = k`` with ``omega0`` in the e1-e3 plane (eq. 27)."""
    k = k_B / np.linalg.norm(k_B)
    perp = omega0_B - np.dot(omega0_B, k) * k
    if np.linalg.norm(perp) <= 1e-15 * max(float(np.linalg.norm(omega0_B)), 1e-300):
        # omega along the axis (or zero): any e1 perpendicular to k.
        trial = np.eye(3)[int(np.argmin(np.abs(k)))]
        perp = trial - np.dot(trial, k) * k
    e1 = perp / np.linalg.norm(perp)
    return np.column_stack([e1, np.cross(k, e1), k])


def axisymmetric_closed_form(
    inertia_B: ArrayLike,
    omega0_B: ArrayLike,
    t: ArrayLike,
    q0: ArrayLike | None = None,
    *,
    axisym_rtol: float = AXISYM_RTOL,
    form: str = "37",
) -> tuple[NDArray[np.float64], NDArray[np.float64], dict[str, Any]]:
    """Exact torque-free attitude of an axisymmetric body, one evaluation per time (Section 4).

    The inertia tensor ``(3, 3)`` may have products of inertia: the symmetry axis ``k`` comes
    from :func:`detect_axisymmetry`; the paper's frame F (``e3 = k``, ``omega(0)`` in the
    e1-e3 plane, eq. 27) is built, eqs. 28, 30, 34, 36 give ``epsilon, kappa, Omega, Delta``
    with ``lambda = |omega0| (t - t0)``, and eq. 37 (or ``form``) is evaluated with ``b``,
    ``k`` rotated back to body components (``R(M n, a) = M R(n, a) M^T``). Returns
    ``(q (N, 4), omega_B (N, 3), info)``; ``q = q0 ⊗ U``; raises ``ValueError`` if the body
    is not axisymmetric within ``axisym_rtol``.
    """
    inertia = np.asarray(inertia_B, dtype=float)
    omega0 = np.asarray(omega0_B, dtype=float)
    t = np.asarray(t, dtype=float)
    q0 = _IDENTITY if q0 is None else quat_normalize(q0, name="q0")
    sym = detect_axisymmetry(inertia, rtol=axisym_rtol)
    if sym is None:
        raise ValueError(
            "inertia_B is not axisymmetric within axisym_rtol: the closed form of Patera's "
            "Section 4 needs two equal principal moments"
        )
    i_t, i_s, k_b = sym
    frame = _paper_frame(k_b, omega0)
    w_f = frame.T @ omega0  # [omega sin(theta), 0, omega cos(theta)] (eq. 27, phi = 0)
    w = float(np.linalg.norm(omega0))
    theta = float(np.arctan2(w_f[0], w_f[2])) if w > 0.0 else 0.0
    lam = w * (t - t[0])
    p = axisymmetric_angles(lam, theta, i_t, i_s)
    if form in ("37", "38"):
        b_b = frame @ p["b"]
        if form == "37":
            dq = paper_product(paper_rotation(b_b, p["Delta"]), paper_rotation(k_b, -p["Omega"]))
        else:
            c_b = _rotate_about(b_b, k_b, p["Omega"])
            dq = paper_product(paper_rotation(k_b, -p["Omega"]), paper_rotation(c_b, p["Delta"]))
    elif form in ("pivot", "47"):
        # Pivot quaternion in F, rotated to B: q_B = q_BF ⊗ q_F ⊗ q_BF^-1 (vector part M q_vec).
        dq_f = axisymmetric_transformation(lam, theta, i_t, i_s, form=form)
        dq = np.concatenate([to_frame(frame, dq_f[:, :3]), dq_f[:, 3:]], axis=-1)
    else:
        raise ValueError(f"form must be '37', '38', 'pivot' or '47'; got {form!r}")
    q = quat_multiply(q0, dq)
    # omega_F(t) = omega [sin(theta) cos(Omega), sin(theta) sin(Omega), cos(theta)] (eq. 27).
    om = p["Omega"]
    w_t = w * np.stack(
        [np.sin(theta) * np.cos(om), np.sin(theta) * np.sin(om), np.full_like(om, np.cos(theta))],
        axis=-1,
    )
    info = {
        "I_T": i_t,
        "I_S": i_s,
        "symmetry_axis_B": k_b,
        "theta": theta,
        "epsilon": p["epsilon"],
        "kappa": p["kappa"],
    }
    return q, to_frame(frame, w_t), info


# --------------------------------------------------------------------------------------------
# Section 5: pure coning (eqs. 49-70)
# --------------------------------------------------------------------------------------------


def coning_axes(epsilon: float, Delta: ArrayLike) -> tuple[NDArray[np.float64], NDArray]:
    """Eqs. 55 and 60: ``b = A(0) = [sin eps, 0, -cos eps]`` (3,), ``c = A(T)`` ``(N, 3)``."""
    d = np.asarray(Delta, dtype=float)
    b = np.array([np.sin(epsilon), 0.0, -np.cos(epsilon)])
    c = np.stack(
        [
            np.sin(epsilon) * np.cos(d),
            -np.sin(epsilon) * np.sin(d),
            np.full_like(d, -np.cos(epsilon)),
        ],
        axis=-1,
    )
    return b, c


def coning_pivot_vectors(epsilon: float, Delta: ArrayLike) -> dict[str, NDArray[np.float64]]:
    """Eqs. 62-63: Pivot Vectors ``V1, V2`` (eq. 61) and ``V3, V4`` of pure coning, ``(N, 3)``."""
    d = np.asarray(Delta, dtype=float)
    h = d / 2.0
    zeros = np.zeros_like(d)
    se2, ce2 = np.sin(epsilon / 2.0), np.cos(epsilon / 2.0)
    return {
        "V1": np.stack([np.sin(h) * np.cos(epsilon), np.cos(h), np.sin(h) * np.sin(epsilon)], -1),
        "V2": np.stack([np.sin(h), np.cos(h), zeros], -1),
        "V3": np.stack([np.full_like(d, -se2), zeros, np.full_like(d, ce2)], -1),
        "V4": np.stack([-se2 * np.cos(d), se2 * np.sin(d), np.full_like(d, ce2)], -1),
    }


def coning_transformation(epsilon: float, Delta: ArrayLike, *, form: str = "58") -> NDArray:
    """Pure coning transformation ``U`` ``(N, 4)`` from t0 (Section 5), ``q(T) = q(0) ⊗ U``.

    Rates eq. 49 slew about ``-z`` (eq. 50) with ``alpha + omega = alpha A(t)`` (eq. 54), so
    ``psi = alpha`` and ``Delta = Omega = ∫ alpha dt`` (eqs. 55, 57); ``Delta`` ``(N,)``.

    * ``"58"``: ``R(b, Delta) R(z, Delta)``;  ``"59"``: ``R(z, Delta) R(c, Delta)``;
    * ``"61"``: ``R(V1, 180) R(V2, 180)`` (eq. 62);  ``"63"``: ``R(V3, 180) R(V4, 180)``.
    """
    d = np.asarray(Delta, dtype=float)
    b, c = coning_axes(epsilon, d)
    if form == "58":
        return paper_product(paper_rotation(b, d), paper_rotation(_Z, d))
    if form == "59":
        return paper_product(paper_rotation(_Z, d), paper_rotation(c, d))
    pv = coning_pivot_vectors(epsilon, d)
    if form == "61":
        return pivot_quaternion(pv["V1"], pv["V2"])
    if form == "63":
        return pivot_quaternion(pv["V3"], pv["V4"])
    raise ValueError(f"form must be '58', '59', '61' or '63'; got {form!r}")


def coning_tilted_transformation(
    epsilon: float,
    Delta: ArrayLike,
    *,
    form: str = "69",
) -> NDArray[np.float64]:
    """The tilted total transformation ``U_T = R(j, epsilon) U`` ``(N, 4)`` (eqs. 64-69).

    * ``"64"``: ``R(j, eps) R(b, Delta) R(z, Delta)``; ``"65"``: ``R(j, eps) R(z, Delta)
      R(c, Delta)``;
    * ``"68"``: ``R(V5, 180) R(V4, 180)``, ``V5 = z`` (eq. 66 with the erratum
      ``R(j, epsilon) = R(V5, 180) R(V3, 180)``);
    * ``"69"``: ``q = [sin(eps/2) sin(Delta), sin(eps/2) cos(Delta), 0]``,
      ``q0 = cos(eps/2)``.

    This is the classical coning attitude (Bortz 1971): ``U_T`` is the attitude of a body
    started at ``q(0) = R(j, epsilon)``.
    """
    d = np.asarray(Delta, dtype=float)
    if form in ("64", "65"):
        tilt = paper_rotation(np.array([0.0, 1.0, 0.0]), epsilon)
        return quat_multiply(
            tilt, coning_transformation(epsilon, d, form="58" if form == "64" else "59")
        )
    if form == "68":
        v4 = coning_pivot_vectors(epsilon, d)["V4"]
        return pivot_quaternion(np.broadcast_to(_Z, v4.shape), v4)
    if form == "69":
        se2 = np.sin(epsilon / 2.0)
        return np.stack(
            [
                se2 * np.sin(d),
                se2 * np.cos(d),
                np.zeros_like(d),
                np.full_like(d, np.cos(epsilon / 2.0)),
            ],
            axis=-1,
        )
    raise ValueError(f"form must be '64', '65', '68' or '69'; got {form!r}")


def coning_euler_vector(epsilon: float, Delta: ArrayLike) -> NDArray[np.float64]:
    """Eq. 70: Euler rotation vector of ``U_T``: ``epsilon [sin(Delta), cos(Delta), 0]``, (N, 3)."""
    d = np.asarray(Delta, dtype=float)
    return epsilon * np.stack([np.sin(d), np.cos(d), np.zeros_like(d)], axis=-1)


# --------------------------------------------------------------------------------------------
# Section 7: the sub-interval recipe for any rate history
# --------------------------------------------------------------------------------------------


def fit_cone(
    u1: ArrayLike, u2: ArrayLike, u3: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """The cone through three unit rate directions ``(M, 3)`` each: axis ``k`` and slew angle.

    Three points on the unit sphere lie on one circle; its plane's normal
    ``n = (u2 - u1) x (u3 - u2)`` is the cone axis, oriented so the motion ``u1 -> u2 -> u3``
    is counter-clockwise about ``k = n/|n|`` (``alpha`` along ``+k``). The slew angle from
    ``u1`` to ``u3`` is the sum of the signed angles ``u1 -> u2`` and ``u2 -> u3`` of the
    projections on the plane normal to ``k``. Returns ``(k (M, 3), Omega (M,), ok (M,))``;
    ``ok`` is False where the three directions are (numerically) not distinct or collinear,
    i.e. the rate direction does not turn measurably (then ``k`` is meaningless).
    """
    u1, u2, u3 = (np.asarray(u, dtype=float) for u in (u1, u2, u3))
    d1 = u2 - u1
    d2 = u3 - u2
    n = np.cross(d1, d2)
    n_norm = np.linalg.norm(n, axis=-1)
    # Round-off in n is ~eps (|d1| + |d2|); below ~1e3 times that its direction is noise.
    scale = np.linalg.norm(d1, axis=-1) + np.linalg.norm(d2, axis=-1)
    ok = n_norm > 1e3 * np.finfo(float).eps * np.maximum(scale, np.finfo(float).tiny)
    k = n / np.where(ok, n_norm, 1.0)[..., None]
    k = np.where(ok[..., None], k, 0.0)

    def signed(a: NDArray, b: NDArray) -> NDArray:
        pa = a - np.sum(a * k, -1, keepdims=True) * k
        pb = b - np.sum(b * k, -1, keepdims=True) * k
        return np.arctan2(np.sum(k * np.cross(pa, pb), -1), np.sum(pa * pb, -1))

    omega_slew = np.where(ok, signed(u1, u2) + signed(u2, u3), 0.0)
    return k, omega_slew, ok


def subinterval_increments(
    omega_fn: Callable[[NDArray[np.float64]], ArrayLike], tau: ArrayLike
) -> NDArray[np.float64]:
    """Section 7 increments ``dq_j`` ``(M, 4)`` on the sub-intervals ``[tau_j, tau_j+1]``.

    On each sub-interval the rate direction is taken to slew on the cone through its directions
    at the start, middle and end (:func:`fit_cone`, exact for a true cone), with the slew rate
    proportional to ``|omega|`` (the condition under which Section 3 is exact):
    ``lambda = ∫ |omega| dt`` by 3-point Gauss-Legendre, ``kappa = Omega / lambda``, and the
    increment is eq. 25 with ``b ∥ u_start + kappa k`` (:func:`cone_transformation`, written
    out vectorised). Where the direction does not turn measurably (or ``omega`` vanishes),
    the increment is the rotation vector ``∫ omega dt`` (Gauss-Legendre). ``omega_fn`` maps
    times ``(K,)`` to ``(K, 3)``.
    """
    tau = np.asarray(tau, dtype=float)
    return _block_increments(omega_fn, tau[None, :])[0]


def _block_increments(
    omega_fn: Callable[[NDArray[np.float64]], ArrayLike], tau: NDArray[np.float64]
) -> NDArray[np.float64]:
    """:func:`subinterval_increments` on ``K`` grids at once: ``tau`` (K, n+1) -> (K, n, 4).

    The rates are evaluated in one call: the ``n + 1`` edges of each grid (shared by
    neighbouring sub-intervals) and the three Gauss-Legendre nodes of each sub-interval.
    """
    n_blk, n_edge = tau.shape
    n = n_edge - 1
    h = np.diff(tau, axis=1).ravel()  # (K n,)
    mid = 0.5 * (tau[:, :-1] + tau[:, 1:]).ravel()
    nodes = mid[:, None] + 0.5 * h[:, None] * _GL_NODES[None, :]  # (K n, 3), middle = mid
    samples = np.asarray(omega_fn(np.concatenate([tau.ravel(), nodes.ravel()])), dtype=float)
    w_edge = samples[: n_blk * n_edge].reshape(n_blk, n_edge, 3)
    w_start = w_edge[:, :-1].reshape(-1, 3)
    w_end = w_edge[:, 1:].reshape(-1, 3)
    w_nodes = samples[n_blk * n_edge :].reshape(n_blk * n, 3, 3)
    mag_start = np.linalg.norm(w_start, axis=-1)
    mag_end = np.linalg.norm(w_end, axis=-1)
    mag_nodes = np.linalg.norm(w_nodes, axis=-1)
    lam = 0.5 * h * (mag_nodes @ _GL_WEIGHTS)  # ∫|omega| dt
    integral = 0.5 * h[:, None] * np.einsum("k,mkc->mc", _GL_WEIGHTS, w_nodes)  # ∫omega dt
    tiny = np.finfo(float).tiny
    nonzero = (mag_start > 0) & (mag_end > 0) & (mag_nodes[:, 1] > 0) & (lam > 0)
    u1 = w_start / np.maximum(mag_start, tiny)[:, None]
    u3 = w_end / np.maximum(mag_end, tiny)[:, None]
    u2 = w_nodes[:, 1] / np.maximum(mag_nodes[:, 1], tiny)[:, None]
    k, omega_slew, ok = fit_cone(u1, u2, u3)
    ok &= nonzero
    kappa = np.where(ok, omega_slew / np.where(ok, lam, 1.0), 0.0)
    s = u1 + kappa[:, None] * k  # alpha + omega over omega at the start (Fig. 2)
    rho = np.linalg.norm(s, axis=-1)
    b = np.where((rho > 0)[:, None], s / np.where(rho > 0, rho, 1.0)[:, None], k)
    # eq. 25: U = R(b, Delta) R(k, -Omega), Delta = rho lambda (eq. 24), Omega = kappa lambda.
    k_safe = np.where(ok[:, None], k, _Z)
    b_safe = np.where(ok[:, None], b, _Z)
    dq_cone = paper_product(paper_rotation(b_safe, rho * lam), paper_rotation(k_safe, -kappa * lam))
    dq_plain = paper_rotation(integral)  # rotation vector ∫omega dt
    return np.where(ok[:, None], dq_cone, dq_plain).reshape(n_blk, n, 4)


def _check_substeps(substeps_per_sample: Any) -> int:
    if isinstance(substeps_per_sample, bool) or not isinstance(
        substeps_per_sample, int | np.integer
    ):
        raise ValueError(
            f"substeps_per_sample must be an integer >= 1; got {substeps_per_sample!r}"
        )
    if substeps_per_sample < 1:
        raise ValueError(f"substeps_per_sample must be >= 1; got {substeps_per_sample}")
    return int(substeps_per_sample)


def _sample_blocks(
    omega_fn: Callable[[NDArray[np.float64]], ArrayLike],
    a: NDArray[np.float64],
    b: NDArray[np.float64],
    n: int,
    *,
    cancel: CancelToken | None = None,
    batch: int = _BATCH,
) -> NDArray[np.float64]:
    """Increment ``(K, 4)`` of each interval ``[a_i, b_i]`` ``(K,)`` with ``n`` sub-intervals.

    Vectorised over batches of about ``batch`` sub-intervals; ``cancel`` is checked between
    batches (each takes some tens of milliseconds).
    """
    frac = np.arange(n + 1) / n
    out = np.empty((a.shape[0], 4))
    per = max(1, batch // n)
    for start in range(0, a.shape[0], per):
        check_cancel(cancel)
        stop = min(a.shape[0], start + per)
        aa, bb = a[start:stop], b[start:stop]
        tau = aa[:, None] + (bb - aa)[:, None] * frac[None, :]  # (k, n+1), ends exact
        tau[:, -1] = bb
        out[start:stop] = quat_reduce(_block_increments(omega_fn, tau))
    return out


def _recipe(
    omega_fn: Callable[[NDArray[np.float64]], ArrayLike],
    t: NDArray[np.float64],
    q0: NDArray[np.float64],
    substeps: int,
    *,
    cancel: CancelToken | None = None,
) -> NDArray[np.float64]:
    """Section 7 recipe on the output grid ``t`` ``(N,)``: ``(N, 4)`` quaternions from ``q0``."""
    blocks = _sample_blocks(omega_fn, t[:-1], t[1:], substeps, cancel=cancel)
    return _chain(q0, blocks)


def _chain(q0: NDArray[np.float64], blocks: NDArray[np.float64]) -> NDArray[np.float64]:
    """``q_0 = q0``, ``q_{i+1} = q_i ⊗ blocks_i``: ``(M, 4)`` increments -> ``(M + 1, 4)``."""
    q = np.empty((blocks.shape[0] + 1, 4))
    q[0] = q0
    q[1:] = quat_multiply(q0, quat_cumprod(blocks))
    return q


def _richardson(
    coarse: NDArray[np.float64], fine: NDArray[np.float64], order: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Richardson step for a result of even ``order`` on n and 2n sub-intervals, ``(K, 4)`` each.

    With the errors written in the end body frame, ``U_n = U ⊗ exp(e_n)`` and
    ``e_n = 2^order e_2n`` (the error expansion of the recipe has even powers only, since it is
    symmetric in time: tested). Then ``log(U_2n^-1 ⊗ U_n) = (2^order - 1) e_2n``, which gives
    the estimate ``|e_2n|`` ``(K,)`` [rad] and the extrapolated ``U_2n ⊗ exp(-e_2n)`` ``(K, 4)``,
    of order ``order + 2``.
    """
    diff = quat_to_rotvec(quat_multiply(quat_conjugate(fine), coarse))
    err = diff / float(2**order - 1)
    return quat_multiply(fine, quat_from_rotvec(-err)), np.linalg.norm(err, axis=-1)


def _adaptive_recipe(
    omega_fn: Callable[[NDArray[np.float64]], ArrayLike],
    t: NDArray[np.float64],
    q0: NDArray[np.float64],
    *,
    rtol: float,
    atol: float,
    max_subintervals: int,
    cancel: CancelToken | None = None,
) -> tuple[NDArray[np.float64], dict[str, Any]]:
    """Section 7 recipe with Richardson error control per output interval (``run``'s default).

    Each output interval ``[t_i, t_i+1]`` is done with ``2^k`` sub-intervals for
    ``k = 0, 1, 2, ...``: two Richardson steps on the last three levels (second order ->
    fourth -> sixth, :func:`_richardson`) give the estimate ``est`` of the fourth-order value;
    the interval is accepted when ``est <= rtol * angle + atol * (t_i+1 - t_i)`` (``angle``: the
    rotation angle of the increment [rad]; ``atol`` in rad/s, so the product is an angle; never
    below a round-off floor) and the second-order differences shrink as that order predicts,
    and the sixth-order value is kept. Otherwise the next level is added. Returns ``(q (N, 4),
    info)`` with ``info = {"total", "per_sample" (N-1,), "levels"}``: sub-intervals computed
    in total over all levels, and the finest level's count per interval.
    """
    a_all, b_all = t[:-1], t[1:]
    m = a_all.shape[0]
    blocks = np.empty((m, 4))
    per_sample = np.zeros(m, dtype=np.int64)
    pending = np.arange(m)
    used = 0

    def level(idx: NDArray[np.int64], k: int) -> NDArray[np.float64]:
        nonlocal used
        n = 2**k
        if used + idx.shape[0] * n > max_subintervals:
            raise WorkLimitExceeded(
                limit_message(
                    "slewing",
                    max_subintervals,
                    f"{used + idx.shape[0] * n} sub-intervals needed at {idx.shape[0]} of {m} "
                    f"output intervals still refining at {n} sub-intervals each",
                )
            )
        used += idx.shape[0] * n
        return _sample_blocks(omega_fn, a_all[idx], b_all[idx], n, cancel=cancel)

    r_prev2 = level(pending, 0)
    r_prev1 = level(pending, 1)
    k = 2
    while pending.size:
        if k > MAX_LEVEL:
            worst = float(t[pending[0]])
            raise ValueError(
                f"slewing: the sub-interval recipe did not meet rtol = {rtol:.3g}, atol = "
                f"{atol:.3g} rad/s with {2**MAX_LEVEL} sub-intervals per output interval "
                f"(first failing interval at t = {worst:.6g} s); loosen rtol/atol or shorten "
                "the output step"
            )
        r_k = level(pending, k)
        x1, e1 = _richardson(r_prev2, r_prev1, 2)
        x2, e2 = _richardson(r_prev1, r_k, 2)
        best, est = _richardson(x1, x2, 4)
        dt = b_all[pending] - a_all[pending]
        tol = rtol * quat_angle(r_k) + atol * dt
        tol = np.maximum(tol, _ROUNDOFF * np.sqrt(2.0**k))
        # The estimate is trusted only in the asymptotic regime (differences shrinking ~4x).
        ok = (est <= tol) & ((e2 <= 0.5 * e1) | (e2 <= tol))
        blocks[pending[ok]] = best[ok]
        per_sample[pending[ok]] = 2**k
        keep = ~ok
        pending, r_prev2, r_prev1 = pending[keep], r_prev1[keep], r_k[keep]
        k += 1
    info = {"total": used, "per_sample": per_sample, "levels": k - 1}
    return _chain(q0, blocks), info


def propagate_rates(
    rates: Any,
    *,
    t: ArrayLike,
    q0: ArrayLike | None = None,
    substeps_per_sample: int = SUBSTEPS_PER_SAMPLE,
) -> NDArray[np.float64]:
    """Attitude ``q_BN`` ``(N, 4)`` at the times ``t`` ``(N,)`` driven by prescribed body rates.

    ``rates`` is either

    * a profile of :mod:`propagation.scenarios.rate_profiles` (any object with
      ``exact_quaternion(t, q0)``): its closed form (Sections 4-5), exact to round-off; or
    * a vectorised callable ``omega_B(times (M,)) -> (M, 3)`` [rad/s]: the Section 7
      sub-interval recipe with ``substeps_per_sample`` sub-intervals per output interval
      (second order in the sub-interval length, exact when the rate direction moves on a cone
      with slew rate proportional to ``|omega|``).

    ``q0`` (4,) is the attitude at ``t[0]`` (identity if omitted); ``q(t) = q0 ⊗ U(t0, t)``.
    """
    grid = np.asarray(t, dtype=float)
    if grid.ndim != 1 or grid.shape[0] < 1 or not np.all(np.isfinite(grid)):
        raise ValueError("t must be a 1-D array of finite output times")
    if grid.shape[0] > 1 and np.any(np.diff(grid) <= 0.0):
        raise ValueError("t must be strictly increasing")
    q_init = _IDENTITY if q0 is None else quat_normalize(q0, name="q0")
    if hasattr(rates, "exact_quaternion"):
        return np.asarray(rates.exact_quaternion(grid, q_init), dtype=float)
    if not callable(rates):
        raise ValueError("rates must be a rate profile or a callable omega_B(t) -> (N, 3)")
    substeps = _check_substeps(substeps_per_sample)
    if grid.shape[0] == 1:
        return q_init[None, :].copy()
    return _recipe(rates, grid, q_init, substeps)


# --------------------------------------------------------------------------------------------
# The method "slewing" of propagation.dispatch.propagate
# --------------------------------------------------------------------------------------------


def run(
    problem: Problem,
    *,
    substeps_per_sample: int | None = None,
    axisym_rtol: float = AXISYM_RTOL,
    form: str = "37",
    rtol: float = RATE_RTOL,
    atol: float | None = None,
    max_steps: int | None = None,
    cancel: CancelToken | None = None,
) -> MethodResult:
    """Method ``"slewing"`` (Patera) for :func:`propagation.dispatch.propagate`.

    * Torque-free and axisymmetric (two principal moments equal within ``axisym_rtol``,
      relative to the largest): the closed form of Section 4, one evaluation per output time
      (:func:`axisymmetric_closed_form`, ``form`` ``"37"``, ``"38"``, ``"pivot"`` or ``"47"``),
      exact to round-off; ``rtol``/``atol`` are not used.
    * Otherwise (triaxial body, or any torque): Section 7's recipe. The rate history
      ``omega_B(t)`` comes from DOP853 on Euler's equations at ``rtol`` (default 1e-12) and
      ``atol`` [rad/s] (default ``rtol * max(|omega0|, 1e-12)``; :func:`rate_history`). On each
      sub-interval the rate direction is fitted by a cone with a fixed slew-rate vector
      (:func:`fit_cone`) and the exact increment of that cone (eq. 25) is applied; the
      increments are multiplied. The recipe is second order in the sub-interval length
      (``tests/test_slewing.py``). By default (``substeps_per_sample=None``) the number of
      sub-intervals of each output interval is chosen by Richardson error control at the same
      ``rtol``/``atol`` (:func:`_adaptive_recipe`: per output interval, estimated error
      ``<= rtol * angle + atol * dt``), so the attitude error stays below about
      ``rtol * ∫|omega| dt + atol * duration`` plus the rate history's; the notes and
      ``extra`` report the sub-intervals used (total, and min/max per output interval). An
      integer ``substeps_per_sample`` uses that fixed count instead, without error control.

    ``max_steps`` bounds the DOP853 steps of the rate history (``None``:
    :data:`~propagation.core.limits.DEFAULT_MAX_STEPS_PYTHON`) and, separately, the sub-intervals
    of the recipe (``None``: :data:`~propagation.core.limits.DEFAULT_MAX_STEPS`); either one raises
    :class:`~propagation.core.limits.WorkLimitExceeded`. ``cancel`` is checked before each DOP853
    step and between batches of sub-intervals (tens of milliseconds each).
    """
    t = problem.t
    start = time.perf_counter()
    check_cancel(cancel)
    if problem.torque_free and detect_axisymmetry(problem.inertia_B, rtol=axisym_rtol) is not None:
        resolve_max_steps(max_steps)
        q, omega, info = axisymmetric_closed_form(
            problem.inertia_B, problem.omega0_B, t, problem.q0, axisym_rtol=axisym_rtol, form=form
        )
        return MethodResult(
            q=q,
            omega_B=omega,
            n_steps=int(t.shape[0]),
            n_fev=0,
            notes=["axisymmetric torque-free: closed form (Patera eqs. 27-48)"],
            extra={
                "slewing_mode": "closed_form",
                "slewing_form": form,
                "I_T": info["I_T"],
                "I_S": info["I_S"],
                "epsilon_rad": info["epsilon"],
                "theta_rad": info["theta"],
                "closed_form_time_s": time.perf_counter() - start,
            },
        )
    substeps = None if substeps_per_sample is None else _check_substeps(substeps_per_sample)
    limit = resolve_max_steps(max_steps, default=DEFAULT_MAX_STEPS)
    n_int = t.shape[0] - 1
    if substeps is not None and n_int * substeps > limit:
        raise WorkLimitExceeded(
            limit_message("slewing", limit, f"{n_int * substeps} sub-intervals requested")
        )
    omega_fn, hist = rate_history(problem, rtol=rtol, atol=atol, max_steps=max_steps, cancel=cancel)
    rtol, atol = hist["rtol"], hist["atol"]  # validated, atol defaulted
    kind = "triaxial" if problem.torque_free else "torqued"
    extra: dict[str, Any] = {
        "slewing_mode": "subinterval_recipe",
        "rate_history_steps": hist["n_steps"],
    }
    if substeps is not None:
        q = _recipe(omega_fn, t, problem.q0, substeps, cancel=cancel)
        n_sub = n_int * substeps
        note = (
            f"{kind} body: Section 7 sub-interval recipe with {n_sub} sub-intervals "
            f"({substeps} per output interval; second order, no error control)"
        )
        lo = hi = substeps
    else:
        q, info = _adaptive_recipe(
            omega_fn, t, problem.q0, rtol=rtol, atol=atol, max_subintervals=limit, cancel=cancel
        )
        n_sub = int(info["total"])
        lo, hi = int(info["per_sample"].min()), int(info["per_sample"].max())
        note = (
            f"{kind} body: Section 7 sub-interval recipe with Richardson error control "
            f"(rtol {rtol:.3g}, atol {atol:.3g} rad/s): {n_sub} sub-intervals in total, "
            f"{lo} to {hi} per output interval at the finest level (levels n, 2n, 4n "
            "extrapolated to sixth order)"
        )
        extra["slewing_rtol"] = rtol
        extra["slewing_atol"] = atol
    extra.update(
        {
            "n_subintervals": n_sub,
            "subintervals_per_sample_min": lo,
            "subintervals_per_sample_max": hi,
        }
    )
    return MethodResult(
        q=q,
        omega_B=omega_fn(t),
        n_steps=n_sub,
        n_fev=hist["n_fev"],
        notes=[note, hist["note"]],
        extra=extra,
    )


#: CPU seconds per sample of the closed forms (axisymmetric, prescribed) and of the Section 7
#: recipe at 8 sub-intervals per sample (bench_limits.py).
CLOSED_FORM_SECONDS_PER_SAMPLE = 0.5e-6
_RECIPE_SECONDS_PER_SAMPLE = 35e-6


def closed_form_cost(inputs: WorkInputs, *, what: str) -> Cost:
    """One closed-form evaluation per output sample; ``what`` heads the detail line."""
    return Cost(
        inputs.n_float,
        inputs.n_float * CLOSED_FORM_SECONDS_PER_SAMPLE,
        f"{what}, {inputs.samples} evaluations",
    )


def cost(inputs: WorkInputs) -> Cost:
    """Cost model of ``"slewing"``: the closed form for a torque-free axisymmetric body (the
    test of :func:`detect_axisymmetry` at its default ``AXISYM_RTOL``), otherwise the Section 7
    recipe's sub-intervals plus the DOP853 rate history."""
    i1, i2, i3 = inputs.moments
    axisym = abs(i2 - i1) <= AXISYM_RTOL * abs(i3) or abs(i3 - i2) <= AXISYM_RTOL * abs(i3)
    if inputs.torque == 0.0 and not inputs.callable_torque and axisym:
        return closed_form_cost(inputs, what="slewing: axisymmetric torque-free closed form")
    substeps = float_option(inputs.options, "substeps_per_sample", 8.0)
    hist = history_steps(inputs)
    steps = product(inputs.n_float, substeps) + hist
    seconds = product(inputs.n_float, substeps / 8.0) * _RECIPE_SECONDS_PER_SAMPLE + (
        hist * SECONDS_PER_STEP
    )
    detail = (
        f"slewing: {inputs.samples} samples x {substeps:g} sub-intervals and ~{hist:.3g} "
        f"DOP853 rate-history steps{inputs.torque_note}"
    )
    return Cost(steps, seconds, detail)
