"""Tests of propagation.methods.slewing (Patera): frames and signs, Sections 2-5 and 7.

Oracles: the classical torque-free axisymmetric solution (tests/oracles.py) and scipy's DOP853 at
rtol 1e-13 on ``q_dot = 1/2 q ⊗ omega`` (cross); identities the paper states (invariants);
the paper's own equations, with its errata settled numerically (published).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from attitude_lab.propagation import propagate
from attitude_lab.propagation.core.dynamics import (
    euler_rhs,
    euler_rhs_function,
    quat_rate,
    state_rhs,
)
from attitude_lab.propagation.core.limits import PropagationCancelled, WorkLimitExceeded
from attitude_lab.propagation.core.quaternion import (
    quat_angle,
    quat_conjugate,
    quat_cumprod,
    quat_from_axis_angle,
    quat_from_rotvec,
    quat_multiply,
    quat_normalize,
    quat_reduce,
    quat_rotate,
    rotation_angle_between,
)
from attitude_lab.propagation.methods import slewing as sl
from attitude_lab.propagation.methods.base import Problem
from attitude_lab.propagation.methods.exact import torque_free_state as exact_state
from attitude_lab.propagation.methods.rate_history import dense_rates
from bounds import CANCEL_S
from oracles import classical_axisymmetric
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

EPS = np.finfo(float).eps
Z = np.array([0.0, 0.0, 1.0])


def roundoff(*angles: np.ndarray) -> float:
    """Round-off allowance for quaternions built from angles up to max|angle| [rad]."""
    biggest = max(float(np.max(np.abs(a))) for a in angles)
    return 64.0 * EPS * (1.0 + biggest)


def dop853_kinematics(omega_fn, t, q0, *, rtol=1e-13, atol=1e-14):
    """Independent oracle: ``q_dot = 1/2 q ⊗ [omega(t), 0]`` by DOP853, at the times ``t``."""
    sol = solve_ivp(
        lambda tt, q: quat_rate(q, omega_fn(tt)),
        (float(t[0]), float(t[-1])),
        q0,
        method="DOP853",
        rtol=rtol,
        atol=atol,
        t_eval=t,
    )
    assert sol.success
    return sol.y.T


def dop853_dynamics(inertia, omega0, q0, t, torque=None):
    sol = solve_ivp(
        lambda tt, x: state_rhs(tt, x, inertia, torque),
        (float(t[0]), float(t[-1])),
        np.concatenate([q0, omega0]),
        method="DOP853",
        rtol=1e-13,
        atol=1e-14,
        t_eval=t,
    )
    assert sol.success
    return sol.y[:4].T, sol.y[4:].T


def random_inertia(moments, seed):
    rot = Rotation.random(random_state=seed).as_matrix()
    return rot @ np.diag(moments) @ rot.T


# --------------------------------------------------------------------------------------------
# Frames and signs
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("moments", "omega0", "seed"),
    [
        ((10.0, 10.0, 15.0), (0.5, 0.0, np.sqrt(3) * 0.5), None),  # oblate, diagonal
        ((10.0, 10.0, 5.0), (0.3, -0.4, 1.1), 3),  # prolate, rotated tensor
        ((4.0, 7.0, 7.0), (0.9, 0.2, -0.6), 5),  # unique axis = smallest moment, rotated
        ((3.0, 3.0, 5.0), (0.2, 0.1, -1.5), 7),  # theta > 90 deg
    ],
)
def test_cross_frames_axisymmetric_classical_solution(moments, omega0, seed):
    inertia = np.diag(moments) if seed is None else random_inertia(moments, seed)
    omega0 = np.array(omega0)
    q0 = quat_normalize([0.1, -0.3, 0.2, 0.9])
    t = np.linspace(0.0, 40.0, 81)
    q_ref, w_ref = classical_axisymmetric(inertia, omega0, q0, t)
    # The oracle itself against DOP853 on Euler's equations + our quaternion algebra.
    q_dop, w_dop = dop853_dynamics(inertia, omega0, q0, t)
    assert np.max(rotation_angle_between(q_ref, q_dop)) < 1e-10
    assert np.max(np.abs(w_ref - w_dop)) < 1e-10
    traj = propagate(inertia_B=inertia, omega0_B=omega0, q0=q0, t=t, method="slewing")
    assert "closed form (Patera eqs. 27-48)" in traj.diagnostics["notes"][0]
    assert np.max(rotation_angle_between(traj.q, q_ref)) < 1e-12
    assert np.max(np.abs(traj.omega_B - w_ref)) < 1e-12
    # A sign error anywhere (U vs U^T, the sign of Omega) is an O(1) error, not a small one.
    q_wrong = quat_multiply(q0, quat_conjugate(quat_multiply(quat_conjugate(q0), traj.q)))
    assert np.max(rotation_angle_between(q_wrong, q_ref)) > 0.1


def test_cross_frames_eq25_is_the_body_increment():
    # A general cone (Section 3): omega(t) = m(t) R(k, kappa lambda) u0, k not along z.
    k = quat_normalize([0.2, -0.1, 1.0, 0.0])[:3]
    u0 = np.array([0.6, 0.3, -0.2])
    u0 /= np.linalg.norm(u0)
    kappa = -0.37

    def lam(t):
        return 3.0 * t + 0.25 * t**2 + 0.15 * (1.0 - np.cos(2.0 * t))

    def omega(t):
        m = 3.0 + 0.5 * t + 0.3 * np.sin(2.0 * t)
        return m * quat_rotate(quat_from_axis_angle(k, kappa * lam(t)), u0)

    t = np.linspace(0.0, 5.0, 11)
    q0 = quat_normalize([0.3, 0.1, -0.2, 0.9])
    q_dop = dop853_kinematics(omega, t, q0)
    u = sl.cone_transformation(u0, k, kappa, lam(t), form="25")
    assert np.max(rotation_angle_between(quat_multiply(q0, u), q_dop)) < 1e-11
    # U is dq (q(T) = q0 ⊗ U), not U^T:
    assert np.max(rotation_angle_between(quat_multiply(q0, quat_conjugate(u)), q_dop)) > 0.1


def test_cross_scipy_paper_rotation_mapping():
    # Oracle: scipy's active rotation by 0.3 rad about the unit axis (scalar-last quaternion).
    axis = np.array([1.0, 2.0, -2.0])
    active = Rotation.from_rotvec(0.3 * axis / 3.0)
    body = sl.paper_rotation(axis, 0.3)
    frame = sl.paper_rotation(axis, 0.3, reference=sl.INERTIAL_TO_BODY)
    np.testing.assert_allclose(body, active.as_quat(), rtol=0, atol=1e-16)
    # Frame (passive) reading: the matrix of R(n, a) is the active R(n, -a).
    np.testing.assert_allclose(
        Rotation.from_quat(frame).as_matrix(), active.inv().as_matrix(), rtol=0, atol=1e-15
    )
    # Rotation-vector form (eqs. 75, 81), zero vector -> identity.
    rv = np.array([[0.1, -0.2, 0.3], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(
        sl.paper_rotation(rv), Rotation.from_rotvec(rv).as_quat(), rtol=0, atol=1e-16
    )
    np.testing.assert_allclose(
        sl.paper_rotation(rv, reference=sl.INERTIAL_TO_BODY),
        Rotation.from_rotvec(-rv).as_quat(),
        rtol=0,
        atol=1e-16,
    )
    with pytest.raises(ValueError, match="reference"):
        sl.paper_rotation(axis, 0.3, reference="passive")


# --------------------------------------------------------------------------------------------
# Section 2 (eqs. 1-11)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("theta", [0.3, 1.0, 2.2])
def test_invariant_eq8_equals_eq9_and_carries_A_to_B(theta):
    a = np.array([np.sin(theta), 0.0, np.cos(theta)])
    lam = np.linspace(-7.0, 50.0, 13)
    q8 = sl.fixed_axis_slewing(a, Z, lam, form="8")
    q9 = sl.fixed_axis_slewing(a, Z, lam, form="9")
    assert np.max(rotation_angle_between(q8, q9)) < roundoff(lam)
    # Eq. 2: the active slew (conjugate of the inertial-to-body U_S) carries A to B = R(z, lam) A.
    b = quat_rotate(quat_from_axis_angle(Z, lam), a)
    assert np.max(np.abs(quat_rotate(quat_conjugate(q9), a) - b)) < roundoff(lam)
    # The reading matters: eqs. 8 and 9 read actively disagree for this B.
    active8 = quat_multiply(quat_from_axis_angle(Z, lam), quat_from_axis_angle(b, -lam * a[2]))
    active9 = quat_multiply(quat_from_axis_angle(a, -lam * a[2]), quat_from_axis_angle(Z, lam))
    assert np.max(rotation_angle_between(active8, active9)) > 0.1


@pytest.mark.parametrize("theta", [0.2, np.pi / 3, 1.4, 2.5])
def test_invariant_ishlinskii_full_revolution(theta):
    # Eqs. 10-11: after lambda = 2 pi the slew is a rotation by 2 pi (1 - cos Theta) about A.
    a = np.array([np.sin(theta), 0.0, np.cos(theta)])
    q = sl.fixed_axis_slewing(a, Z, 2.0 * np.pi, form="9")
    expected = sl.paper_rotation(a, sl.ishlinskii_angle(theta), reference=sl.INERTIAL_TO_BODY)
    assert rotation_angle_between(q, expected) < 1e-14
    angle = float(np.mod(sl.ishlinskii_angle(theta), 2.0 * np.pi))
    assert abs(quat_angle(q) - min(angle, 2.0 * np.pi - angle)) < 1e-14
    assert np.allclose(np.cross(q[:3], a), 0.0, atol=1e-15)  # the axis is A


# --------------------------------------------------------------------------------------------
# Section 3 (eqs. 12-26)
# --------------------------------------------------------------------------------------------


def test_published_erratum_eq14_second_component_is_sine():
    theta, eps, phi, w = 0.9, 0.4, 0.7, 2.5
    a = np.array([np.sin(eps) * np.cos(phi), np.sin(eps) * np.sin(phi), np.cos(eps)])
    om = w * np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    cross = np.cross(a, om)
    corrected = [-w * np.sin(phi) * np.sin(theta - eps), w * np.cos(phi) * np.sin(theta - eps), 0]
    printed = [-w * np.sin(phi) * np.sin(theta - eps), w * np.cos(phi) * np.cos(theta - eps), 0]
    assert np.allclose(cross, corrected, atol=1e-15)
    assert not np.allclose(cross, printed, atol=1e-3)


@pytest.mark.parametrize(("theta", "kappa"), [(0.5, 0.3), (1.2, -0.6), (0.4, -1.5), (2.0, 0.8)])
def test_invariant_eq16_eq17_axis_parallel_to_alpha_plus_omega(theta, kappa):
    eps = sl.cone_epsilon(theta, kappa)
    s = np.array([np.sin(theta), 0.0, kappa + np.cos(theta)])  # (alpha + omega)/omega
    assert np.allclose([np.sin(eps), 0.0, np.cos(eps)], s / np.linalg.norm(s), atol=1e-15)
    rho = sl.cone_rate_ratio(theta, kappa)
    assert abs(rho - np.linalg.norm(s)) < 1e-15
    assert abs(sl.cone_rate_ratio(theta, kappa, form="17") - rho) < 1e-15
    if kappa + np.cos(theta) < 0:  # the paper's tan^-1 would put A on the wrong side
        assert eps > np.pi / 2
        assert abs(np.arctan(np.sin(theta) / (kappa + np.cos(theta))) - eps) > 1.0


def test_invariant_eq25_eq26_eq21_and_eq18_forms_agree():
    u0 = np.array([0.3, -0.5, 0.8])
    k = np.array([0.1, 0.2, 1.0])
    lam = np.linspace(-20.0, 3000.0, 17)
    for kappa in (-0.37, 0.0, 0.8, -1.4):
        q25 = sl.cone_transformation(u0, k, kappa, lam, form="25")
        tol = roundoff(lam * (1.0 + abs(kappa)))
        for form in ("26", "21"):
            q = sl.cone_transformation(u0, k, kappa, lam, form=form)
            assert np.max(rotation_angle_between(q25, q)) < tol
        qb = sl.slewing_transformation(u0, k, kappa, lam, form="b")
        qc = sl.slewing_transformation(u0, k, kappa, lam, form="c")
        assert np.max(rotation_angle_between(qb, qc)) < tol
        assert np.allclose(np.linalg.norm(q25, axis=-1), 1.0, atol=4 * EPS)
    omega_slew, rot, delta = sl.cone_angles(lam, 0.7, 0.4)
    eps = sl.cone_epsilon(0.7, 0.4)
    assert np.allclose(delta, omega_slew * np.cos(eps) + rot, rtol=1e-15)  # eq. 24
    assert np.allclose(delta, sl.cone_rate_ratio(0.7, 0.4) * lam, rtol=1e-14)


# --------------------------------------------------------------------------------------------
# Section 4 (eqs. 27-48)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("theta", "i_t", "i_s"), [(0.5, 10.0, 15.0), (1.3, 20.0, 10.0)])
def test_invariant_axisymmetric_eq37_eq38_pivot_agree(theta, i_t, i_s):
    lam = np.linspace(0.0, 2400.0, 25)
    q37 = sl.axisymmetric_transformation(lam, theta, i_t, i_s, form="37")
    p = sl.axisymmetric_angles(lam, theta, i_t, i_s)
    tol = roundoff(p["Delta"], p["Omega"])
    for form in ("38", "pivot", "47"):
        q = sl.axisymmetric_transformation(lam, theta, i_t, i_s, form=form)
        assert np.max(rotation_angle_between(q37, q)) < tol
    # Eqs. 41-42: the Pivot Vector factorisations of the two rotations.
    v1, v2, v3 = sl.axisymmetric_pivot_vectors(p["epsilon"], p["Delta"], p["Omega"])
    rb = sl.paper_rotation(p["b"], p["Delta"])
    rk = sl.paper_rotation(Z, -p["Omega"])
    assert np.max(rotation_angle_between(sl.pivot_quaternion(v1, v3), rb)) < tol
    assert np.max(rotation_angle_between(sl.pivot_quaternion(v3, v2), rk)) < tol
    # Eq. 28 equals eq. 16 with the slew ratio of eq. 30.
    assert abs(p["epsilon"] - sl.cone_epsilon(theta, p["kappa"])) < 1e-15


def test_published_erratum_eqs45_47_48_half_angle_is_Omega_not_alpha():
    theta, i_t, i_s, w = np.radians(30.0), 10.0, 15.0, 60.0
    t = np.linspace(0.1, 4.0, 40)
    lam = w * t
    p = sl.axisymmetric_angles(lam, theta, i_t, i_s)
    q37 = sl.axisymmetric_transformation(lam, theta, i_t, i_s, form="37")
    with_omega = sl.axisymmetric_quaternion_eq47(p["epsilon"], p["Delta"], p["Omega"])
    alpha = w * np.cos(theta) * (i_s / i_t - 1.0)  # eq. 30, the rate the paper writes
    as_printed = sl.axisymmetric_quaternion_eq47(p["epsilon"], p["Delta"], alpha)
    assert np.max(rotation_angle_between(with_omega, q37)) < roundoff(p["Delta"])
    err = rotation_angle_between(as_printed, q37)
    # With constant omega, Omega = alpha * (1 s): the printed form is right only at t = 1 s.
    away = np.abs(t - 1.0) > 0.05
    assert np.min(err[away]) > 1e-3 and np.max(err) > 1.0
    assert np.min(err[~away]) < roundoff(p["Delta"])


def test_invariant_axisymmetry_detection_and_tolerance():
    w0 = np.array([0.3, 0.2, 1.0])
    t = np.linspace(0.0, 5.0, 6)
    near = np.diag([10.0, 10.0 * (1.0 + 1e-13), 15.0])
    traj = propagate(inertia_B=near, omega0_B=w0, t=t, method="slewing")
    assert traj.diagnostics["slewing_mode"] == "closed_form"
    off = np.diag([10.0, 10.001, 15.0])
    traj = propagate(inertia_B=off, omega0_B=w0, t=t, method="slewing")
    assert traj.diagnostics["slewing_mode"] == "subinterval_recipe"
    traj = propagate(
        inertia_B=off, omega0_B=w0, t=t, method="slewing", options={"axisym_rtol": 1e-3}
    )
    assert traj.diagnostics["slewing_mode"] == "closed_form"
    i_t, i_s, k = sl.detect_axisymmetry(random_inertia((7.0, 4.0, 7.0), 11))
    assert (i_t, i_s) == pytest.approx((7.0, 4.0), rel=1e-13)
    with pytest.raises(ValueError, match="axisym_rtol"):
        sl.detect_axisymmetry(near, rtol=-1.0)


def test_cross_sphere_and_pure_spin_closed_form():
    t = np.linspace(0.0, 10.0, 11)
    w0 = np.array([0.3, -0.2, 0.5])
    traj = propagate(inertia_B=np.eye(3) * 2.0, omega0_B=w0, t=t, method="slewing")
    expected = quat_from_rotvec(w0[None, :] * t[:, None])
    assert np.max(rotation_angle_between(traj.q, expected)) < 1e-14
    spin = np.array([0.0, 0.0, 2.0])  # omega along the symmetry axis: theta = 0
    traj = propagate(inertia_B=np.diag([3.0, 3.0, 5.0]), omega0_B=spin, t=t, method="slewing")
    assert np.max(rotation_angle_between(traj.q, quat_from_rotvec(spin * t[:, None]))) < 1e-14


# --------------------------------------------------------------------------------------------
# Section 5 (eqs. 49-70)
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("eps", [0.1, 0.8, 2.0])
def test_invariant_coning_forms_agree(eps):
    d = np.linspace(-3.0, 500.0, 31)
    tol = roundoff(d)
    q58 = sl.coning_transformation(eps, d, form="58")
    for form in ("59", "61", "63"):
        assert (
            np.max(rotation_angle_between(q58, sl.coning_transformation(eps, d, form=form))) < tol
        )
    q69 = sl.coning_tilted_transformation(eps, d, form="69")
    for form in ("64", "65", "68"):
        q = sl.coning_tilted_transformation(eps, d, form=form)
        assert np.max(rotation_angle_between(q69, q)) < tol
    assert (
        np.max(rotation_angle_between(quat_from_rotvec(sl.coning_euler_vector(eps, d)), q69)) < tol
    )
    b, c = sl.coning_axes(eps, d)
    assert np.allclose(quat_rotate(sl.paper_rotation(Z, -d), b), c, atol=tol)  # eq. 60


def test_published_erratum_eq66_tilt_is_epsilon():
    eps, d = 0.6, 1.7
    v3 = sl.coning_pivot_vectors(eps, np.array([d]))["V3"][0]
    q = sl.pivot_quaternion(Z, v3)  # R(V5, 180) R(V3, 180)
    j = np.array([0.0, 1.0, 0.0])
    assert rotation_angle_between(q, sl.paper_rotation(j, eps)) < 1e-15
    assert rotation_angle_between(q, sl.paper_rotation(j, d)) > 1.0  # as printed: R(j, Delta)


def test_cross_coning_eq69_against_dop853():
    eps = np.radians(10.0)
    w = (10.0, 0.5, 1.0, 5.0)

    def alpha(t):
        return w[0] + w[1] * t + w[2] * np.sin(w[3] * t)

    def phi(t):
        return w[0] * t + 0.5 * w[1] * t**2 + w[2] / w[3] * (1.0 - np.cos(w[3] * t))

    def omega(t):  # eq. 49
        a, p = alpha(t), phi(t)
        return a * np.array([np.sin(eps) * np.cos(p), -np.sin(eps) * np.sin(p), 1 - np.cos(eps)])

    t = np.linspace(0.0, 4.0, 9)
    q_tilt = sl.paper_rotation(np.array([0.0, 1.0, 0.0]), eps)  # U_T = R(j, eps) U (eq. 64)
    q_dop = dop853_kinematics(omega, t, q_tilt)
    q69 = sl.coning_tilted_transformation(eps, phi(t), form="69")
    assert np.max(rotation_angle_between(q69, q_dop)) < 1e-11


# --------------------------------------------------------------------------------------------
# Section 6: eq. 76 read inertial-to-body converges to eq. 77
# --------------------------------------------------------------------------------------------


def test_cross_eq76_inertial_to_body_reading_converges_to_eq77():
    theta, w0, w1, T = np.radians(60.0), 3.0, 0.5, 2.0

    def omega_n(t):  # eq. 72
        w = w0 + w1 * t
        p = w0 * t + 0.5 * w1 * t**2
        ct, st = np.cos(theta), np.sin(theta)
        return np.stack([-w * ct * st * np.cos(p), -w * ct * st * np.sin(p), w * st**2], -1)

    phi_t = w0 * T + 0.5 * w1 * T**2
    b = np.array([np.sin(theta), 0.0, np.cos(theta)])
    q77 = sl.fixed_axis_slewing(b, Z, phi_t, form="8")
    errors = {}
    for ref in (sl.INERTIAL_TO_BODY, sl.BODY_TO_INERTIAL):
        n = 20000
        ti = (np.arange(n) + 0.5) * (T / n)
        dq = sl.paper_rotation(omega_n(ti) * (T / n), reference=ref)
        errors[ref] = rotation_angle_between(quat_reduce(dq), q77)
    assert errors[sl.INERTIAL_TO_BODY] < 1e-6
    assert errors[sl.BODY_TO_INERTIAL] > 0.1


# --------------------------------------------------------------------------------------------
# Section 7: the sub-interval recipe
# --------------------------------------------------------------------------------------------


def test_invariant_fit_cone_exact_on_a_cone_and_flags_straight_lines():
    k = np.array([0.3, -0.2, 0.9])
    k /= np.linalg.norm(k)
    u0 = np.array([0.8, 0.1, 0.2])
    u0 /= np.linalg.norm(u0)
    angles = np.array([0.0, 0.07, 0.2])
    u1, u2, u3 = (quat_rotate(quat_from_axis_angle(k, a), u0) for a in angles)
    kk, om, ok = sl.fit_cone(u1[None], u2[None], u3[None])
    assert ok[0] and np.allclose(kk[0], k, atol=1e-12) and abs(om[0] - 0.2) < 1e-13
    kk, om, ok = sl.fit_cone(u3[None], u2[None], u1[None])  # reversed: axis flips
    assert np.allclose(kk[0], -k, atol=1e-12) and abs(om[0] - 0.2) < 1e-13
    _, _, ok = sl.fit_cone(u0[None], u0[None], u0[None])
    assert not ok[0]


def test_cross_recipe_exact_on_a_true_cone_with_varying_magnitude():
    # Rates on a cone with slew rate proportional to |omega| (eq. 30, Table 2 case 3 shape):
    # the fitted cone is the true one, so the recipe is exact up to round-off.
    theta, i_t, i_s = np.radians(60.0), 20.0, 10.0
    kappa = np.cos(theta) * (i_s / i_t - 1.0)
    w = (4.5, 0.2, 0.1, 2.5)

    def lam(t):
        return w[0] * t + 0.5 * w[1] * t**2 + w[2] / w[3] * (1.0 - np.cos(w[3] * t))

    def omega(t):
        t = np.asarray(t, dtype=float)
        m = w[0] + w[1] * t + w[2] * np.sin(w[3] * t)
        p = kappa * lam(t)
        st, ct = np.sin(theta), np.cos(theta)
        return m[..., None] * np.stack([st * np.cos(p), st * np.sin(p), ct + 0 * p], -1)

    t = np.linspace(0.0, 20.0, 41)
    exact = sl.axisymmetric_transformation(lam(t), theta, i_t, i_s)
    err = {}
    for substeps in (4, 8):
        q = sl.propagate_rates(omega, t=t, substeps_per_sample=substeps)
        err[substeps] = np.max(rotation_angle_between(q, exact))
    # The cone fit is exact; what is left is the 3-point Gauss-Legendre quadrature of
    # lambda = ∫|omega| dt (local error O(h^7)), far below the recipe's O(h^2) in general.
    assert err[4] < 1e-10 and err[8] < err[4] / 8.0
    # Constant magnitude (the torque-free axisymmetric body): exact to round-off.
    w = (4.5, 0.0, 0.0, 2.5)  # closures above read w at call time
    q = sl.propagate_rates(omega, t=t, substeps_per_sample=4)
    exact = sl.axisymmetric_transformation(lam(t), theta, i_t, i_s)
    assert np.max(rotation_angle_between(q, exact)) < roundoff(lam(t))


def test_cross_recipe_second_order_convergence_triaxial():
    inertia = np.diag([2.0, 3.0, 4.0])
    w0 = np.array([0.6, 1.0, 0.4])
    q0 = quat_normalize([0.1, 0.2, 0.3, 0.9])
    t = np.linspace(0.0, 20.0, 21)
    q_ref, _ = dop853_dynamics(inertia, w0, q0, t)
    problem = Problem(t, q0, w0, inertia)
    h, err = [], []
    for substeps in (2, 4, 8):
        res = sl.run(problem, substeps_per_sample=substeps)
        assert f"with {20 * substeps} sub-intervals" in res.notes[0]
        h.append(1.0 / substeps)
        err.append(np.max(rotation_angle_between(res.q, q_ref)))
    slope = np.polyfit(np.log(h), np.log(err), 1)[0]
    assert abs(slope - 2.0) < 0.3, (slope, err)
    assert err[-1] < 1e-3


#: A triaxial body (off-diagonal inertia) with a constant torque, over 10 s.
TORQUED_INERTIA = np.array([[3.0, 0.1, 0.0], [0.1, 4.0, -0.2], [0.0, -0.2, 5.0]])
TORQUED_W0 = np.array([0.4, -0.3, 0.8])
TORQUED_Q0 = quat_normalize([0.0, 0.3, 0.0, 0.95])
TORQUE = np.array([0.05, -0.02, 0.03])
RECIPE_NOTE = "torqued body: Section 7 sub-interval recipe"


def _torqued_slewing(samples: int, torque=TORQUE):
    """``"slewing"`` on the torqued body at ``samples`` times over 10 s, and DOP853's
    ``(q, omega)`` at the same times (the oracle)."""
    body = {"inertia_B": TORQUED_INERTIA, "omega0_B": TORQUED_W0, "q0": TORQUED_Q0}
    t = np.linspace(0.0, 10.0, samples)
    q_ref, w_ref = dop853_dynamics(TORQUED_INERTIA, TORQUED_W0, TORQUED_Q0, t, torque)
    traj = propagate(**body, torque_B=torque, t=t, method="slewing")
    return traj, q_ref, w_ref


def test_cross_recipe_with_torques_against_dop853():
    traj, q_ref, w_ref = _torqued_slewing(101)
    assert traj.diagnostics["notes"][0].startswith(RECIPE_NOTE)
    assert np.max(rotation_angle_between(traj.q, q_ref)) < 1e-9  # Richardson error control
    assert np.max(np.abs(traj.omega_B - w_ref)) < 1e-9

    def torque(tt, q, w):  # attitude-dependent: the rate history needs the 7-state
        return quat_rotate(quat_conjugate(q), np.array([0.0, 0.0, 0.05]))

    traj, q_ref, _ = _torqued_slewing(101, torque)
    assert "7-state" in traj.diagnostics["notes"][1]
    assert np.max(rotation_angle_between(traj.q, q_ref)) < 1e-6


def test_invariant_products_and_fast_rhs():
    rng = np.random.default_rng(4)
    dq = quat_normalize(rng.normal(size=(37, 4)))
    seq = [dq[0]]
    for x in dq[1:]:
        seq.append(quat_multiply(seq[-1], x))
    seq = np.array(seq)
    assert np.allclose(quat_cumprod(dq), seq, atol=1e-14)
    assert np.allclose(quat_reduce(dq), seq[-1], atol=1e-14)
    inertia = np.array([[3.0, 0.1, 0.0], [0.1, 4.0, -0.2], [0.0, -0.2, 5.0]])
    m = np.array([0.3, -0.1, 0.2])
    w = np.array([0.4, -1.3, 0.8])
    assert np.allclose(euler_rhs_function(inertia, m)(0.0, w), euler_rhs(w, inertia, m), atol=1e-15)


def test_invariant_bad_options_raise_valueerror():
    t = np.linspace(0.0, 1.0, 3)
    inertia = np.diag([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="substeps_per_sample"):
        propagate(
            inertia_B=inertia,
            omega0_B=[1, 0, 0],
            t=t,
            method="slewing",
            options={"substeps_per_sample": 0},
        )
    with pytest.raises(ValueError, match="form"):
        sl.cone_transformation([1, 0, 0], Z, 0.1, [1.0], form="27")
    with pytest.raises(ValueError, match="axis_k"):
        sl.cone_transformation([1, 0, 0], [0, 0, 0], 0.1, [1.0])
    with pytest.raises(ValueError, match="rates"):
        sl.propagate_rates(42, t=t)
    # An rtol scipy cannot honour is refused, not silently clipped with a warning.
    for method in ("slewing", "standard"):
        with pytest.raises(ValueError, match=r"^rtol must be a finite number >= 2\.22e-14"):
            propagate(inertia_B=inertia, omega0_B=[1, 0.1, 0], t=t, method=method, rtol=1e-20)


# --------------------------------------------------------------------------------------------
# Section 7 recipe with Richardson error control (the default of "slewing")
# --------------------------------------------------------------------------------------------

TRIAXIAL_CASES = [
    # (principal moments, omega0 rad/s): benign and fast triaxial bodies, 1 s output samples.
    ((10.0, 20.0, 30.0), (0.3, 0.2, 0.4)),
    ((10.0, 20.0, 30.0), (1.0, 0.3, -0.5)),
    ((2.0, 3.0, 4.0), (0.6, 1.0, 0.4)),
    ((5.0, 8.0, 11.0), (0.05, 0.1, -0.02)),
]


def _exact_rates(inertia, w0, q0):
    """omega_B(t) of the torque-free closed form (tests/test_exact.py), an independent oracle."""

    def omega_fn(times):
        return exact_state(np.asarray(times, dtype=float), q0, w0, inertia)[1]

    return omega_fn


def test_invariant_richardson_estimate_second_order_and_extrapolation_fourth_order():
    # With exact rates the only error is the recipe's. Per output interval the Richardson
    # estimate |log(U_2n^-1 U_n)| / 3 must equal the true error of U_2n (second order), and the
    # extrapolated value must converge at fourth order: the recipe's error expansion has even
    # powers only, which is what the sixth-order Romberg step of the adaptive recipe relies on.
    inertia = np.diag([10.0, 20.0, 30.0])
    w0 = np.array([0.3, 0.2, 0.4])
    q0 = quat_normalize([0.1, 0.2, 0.3, 0.9])
    t = np.arange(0.0, 41.0, 1.0)
    q_ex, _ = exact_state(t, q0, w0, inertia)
    u_true = quat_multiply(quat_conjugate(q_ex[:-1]), q_ex[1:])
    omega_fn = _exact_rates(inertia, w0, q0)
    blocks = {n: sl._sample_blocks(omega_fn, t[:-1], t[1:], n) for n in (4, 8, 16, 32)}
    extrap_err = []
    for n in (4, 8, 16):
        x, est = sl._richardson(blocks[n], blocks[2 * n], 2)
        true = rotation_angle_between(blocks[2 * n], u_true)
        assert np.allclose(est, true, rtol=0.05), (n, np.max(np.abs(est / true - 1)))
        extrap_err.append(np.max(rotation_angle_between(x, u_true)))
    slope = np.polyfit(np.log([1 / 8, 1 / 16, 1 / 32]), np.log(extrap_err), 1)[0]
    assert abs(slope - 4.0) < 0.3, (slope, extrap_err)


@pytest.mark.parametrize(("moments", "w0"), TRIAXIAL_CASES)
def test_cross_adaptive_recipe_1e9_over_200s_against_exact(moments, w0):
    q0 = quat_normalize([0.1, 0.2, 0.3, 0.9])
    kw = {"inertia_B": np.diag(moments), "omega0_B": w0, "q0": q0, "duration": 200.0, "step": 1.0}
    traj = propagate(method="slewing", **kw)  # default rtol/atol
    ref = propagate(method="exact", **kw)
    assert np.max(rotation_angle_between(traj.q, ref.q)) <= 1e-9
    d = traj.diagnostics
    lo, hi, total = (
        d["subintervals_per_sample_min"],
        d["subintervals_per_sample_max"],
        d["n_subintervals"],
    )
    assert 4 <= lo <= hi and 200 * lo <= total
    assert d["notes"][0].startswith("triaxial body: Section 7 sub-interval recipe with Richardson")
    assert f"{total} sub-intervals in total, {lo} to {hi} per output interval" in d["notes"][0]
    # The fixed count of 8 (the old default) is far from the bar on the same body.
    fixed = propagate(method="slewing", options={"substeps_per_sample": 8}, **kw)
    assert np.max(rotation_angle_between(fixed.q, ref.q)) > 1e-7


def test_invariant_adaptive_error_scales_with_rtol():
    q0 = quat_normalize([0.1, 0.2, 0.3, 0.9])
    kw = {
        "inertia_B": np.diag([10.0, 20.0, 30.0]),
        "omega0_B": [0.3, 0.2, 0.4],
        "q0": q0,
        "duration": 200.0,
        "step": 1.0,
    }
    ref = propagate(method="exact", **kw)
    rtols = [1e-8, 1e-10, 1e-12]
    err, work = [], []
    for rtol in rtols:
        traj = propagate(method="slewing", rtol=rtol, **kw)
        err.append(np.max(rotation_angle_between(traj.q, ref.q)))
        work.append(traj.diagnostics["n_subintervals"])
    slope = np.polyfit(np.log(rtols), np.log(err), 1)[0]
    assert 0.8 < slope < 1.3, (slope, err)  # tolerance-proportional
    assert work[0] < work[1] < work[2]
    # The documented bound rtol * (∫|omega| dt + |omega0| * duration), with a factor 3 margin.
    angle = 200.0 * np.linalg.norm(kw["omega0_B"])  # |omega| is nearly constant here
    for rtol, e in zip(rtols, err, strict=True):
        assert e < 3.0 * rtol * 2.0 * angle


def test_invariant_adaptive_recipe_torqued_body():
    traj, q_ref, _ = _torqued_slewing(11)
    assert traj.diagnostics["notes"][0].startswith(RECIPE_NOTE)
    assert np.max(rotation_angle_between(traj.q, q_ref)) < 1e-10


def test_invariant_slewing_work_limit_names_the_limit():
    q0 = quat_normalize([0.1, 0.2, 0.3, 0.9])
    kw = {"inertia_B": np.diag([10.0, 20.0, 30.0]), "omega0_B": [0.3, 0.2, 0.4], "q0": q0}
    # Sub-intervals of the recipe (levels 1, 2, 4 alone need 7 per output interval).
    with pytest.raises(
        WorkLimitExceeded, match=r"max_steps = 1000 .*sub-intervals.*raise max_steps"
    ):
        propagate(method="slewing", duration=200.0, step=1.0, max_steps=1000, **kw)
    # A fixed count is refused before any work.
    with pytest.raises(WorkLimitExceeded, match=r"max_steps = 1000 \(1600 sub-intervals"):
        propagate(
            method="slewing",
            duration=200.0,
            step=1.0,
            max_steps=1000,
            options={"substeps_per_sample": 8},
            **kw,
        )
    # DOP853 steps of the rate history.
    with pytest.raises(WorkLimitExceeded, match=r"rate history.*max_steps = 50 \(50 steps"):
        propagate(method="slewing", duration=2000.0, step=100.0, max_steps=50, **kw)
    # A work limit is a ValueError (what the CLI and viewer already report).
    assert issubclass(WorkLimitExceeded, ValueError)


def test_invariant_slewing_cancel_stops_quickly():
    q0 = quat_normalize([0.1, 0.2, 0.3, 0.9])
    kw = {"inertia_B": np.diag([10.0, 20.0, 30.0]), "omega0_B": [1.0, 0.3, -0.5], "q0": q0}
    already = threading.Event()
    already.set()
    with pytest.raises(PropagationCancelled):
        propagate(method="slewing", duration=10.0, step=1.0, cancel=already, **kw)
    # A long run (several seconds) cancelled while in the rate history or the recipe.
    for delay in (0.05, 0.6):
        token = threading.Event()
        timer = threading.Timer(delay, token.set)
        timer.start()
        start = time.perf_counter()
        with pytest.raises(PropagationCancelled):
            propagate(method="slewing", duration=20000.0, step=1.0, cancel=token, **kw)
        stopped = time.perf_counter() - start
        timer.join()
        assert stopped - delay < CANCEL_S, stopped  # 0.1 s target, measured in benchmarks/
    # Cancelled inside the recipe itself (exact rates: no rate history to integrate).
    t = np.arange(0.0, 20001.0, 1.0)
    omega_fn = _exact_rates(kw["inertia_B"], np.array(kw["omega0_B"]), q0)
    token = threading.Event()
    timer = threading.Timer(0.1, token.set)
    timer.start()
    start = time.perf_counter()
    with pytest.raises(PropagationCancelled):
        sl._adaptive_recipe(
            omega_fn, t, q0, rtol=1e-12, atol=1e-12, max_subintervals=10**9, cancel=token
        )
    timer.join()
    assert time.perf_counter() - start - 0.1 < CANCEL_S  # the cancel's bound (tests/bounds.py)


def test_cross_dense_rates_equal_scipy_ode_solution():
    from scipy.integrate import DOP853, OdeSolution

    inertia = np.diag([10.0, 20.0, 30.0])
    w0 = np.array([0.3, 0.2, 0.4])
    fun = euler_rhs_function(inertia, np.zeros(3))
    solver = DOP853(fun, 0.0, w0, 30.0, rtol=1e-10, atol=1e-12)
    times, interps = [0.0], []
    while solver.status == "running":
        solver.step()
        times.append(solver.t)
        interps.append(solver.dense_output())
    tt = np.concatenate([np.linspace(0.0, 30.0, 777), np.array(times)])
    ours = dense_rates(np.array(times), interps, slice(0, 3))(tt)
    np.testing.assert_array_equal(ours, OdeSolution(times, interps)(tt).T)
