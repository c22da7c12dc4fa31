"""Rigid-body dynamics helpers: textbook identities and the validation rules."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from propagation import dynamics as dyn
from propagation.quaternion import quat_multiply

SEED_INERTIA = np.array([[1200.0, -25.0, -40.0], [-25.0, 1500.0, 30.0], [-40.0, 30.0, 900.0]])


def test_published_euler_equations_axisymmetric_textbook():
    # Axisymmetric body (I1 = I2 = It, I3 = Is): omega1_dot = -(Is - It)/It * omega3 * omega2.
    it, is_ = 10.0, 15.0
    w = np.array([0.3, -0.2, 2.0])
    lam = (is_ - it) / it * w[2]
    expected = np.array([-lam * w[1], lam * w[0], 0.0])
    np.testing.assert_allclose(dyn.euler_rhs(w, np.diag([it, it, is_])), expected, atol=1e-15)


def test_invariant_euler_rhs_conserves_T_and_h_rates():
    w = np.array([0.02, 0.35, -0.03])
    wdot = dyn.euler_rhs(w, SEED_INERTIA)
    h = SEED_INERTIA @ w
    # dT/dt = omega . I omega_dot = 0 and d|h|^2/dt = 2 h . I omega_dot = 0 without torque.
    assert abs(w @ SEED_INERTIA @ wdot) < 1e-15
    assert abs(h @ SEED_INERTIA @ wdot) < 1e-12


def test_invariant_quat_rate_matches_seed_component_form():
    # Vincenzi sec. 1: v_dot = 1/2 (w omega + v x omega), w_dot = -1/2 v . omega.
    q = Rotation.random(random_state=1).as_quat()
    om = np.array([0.1, -0.4, 0.25])
    v, w = q[:3], q[3]
    expected = np.concatenate([0.5 * (w * om + np.cross(v, om)), [-0.5 * v @ om]])
    np.testing.assert_allclose(dyn.quat_rate(q, om), expected, atol=1e-16)
    np.testing.assert_allclose(
        dyn.quat_rate(q, om), 0.5 * quat_multiply(q, np.append(om, 0.0)), atol=1e-16
    )


def test_invariant_principal_axes_right_handed_and_diagonalise():
    moments, axes = dyn.principal_axes(SEED_INERTIA)
    assert np.all(np.diff(moments) > 0)
    assert np.isclose(np.linalg.det(axes), 1.0)
    np.testing.assert_allclose(axes.T @ SEED_INERTIA @ axes, np.diag(moments), atol=1e-10)


def test_cross_inertial_torque_body_components():
    q = Rotation.random(random_state=2).as_quat()
    m_n = np.array([1.0, -2.0, 0.5])
    got = dyn.inertial_torque(m_n)(0.0, q, np.zeros(3))
    np.testing.assert_allclose(got, Rotation.from_quat(q).inv().apply(m_n), atol=1e-14)


def test_published_seed_percent_variation_definition():
    assert dyn.percent_variation([2.0, 1.0, 1.5]) == pytest.approx(50.0)


@pytest.mark.parametrize(
    "inertia, msg",
    [
        ([[1, 0.5, 0], [0, 1, 0], [0, 0, 1]], "symmetric"),
        ([1.0, 2.0, -3.0], "positive definite"),
        ([1.0, 1.0, 3.0], "triangle inequality"),
        ([[1, 0, 0], [0, 1, 0]], "3x3"),
        ([np.nan, 1.0, 1.0], "finite"),
        ([0.0, 0.0, 0.0], "zero"),
        ("abc", "numbers"),
    ],
)
def test_invalid_inertia_messages(inertia, msg):
    with pytest.raises(ValueError, match=msg):
        dyn.validate_inertia(inertia)


def test_flat_plate_inertia_accepted():
    dyn.validate_inertia([1.0, 2.0, 3.0])  # I1 + I2 = I3 exactly: a thin plate is physical


@pytest.mark.parametrize("torque", [None, [0.3, -0.1, 0.2], "callable"])
def test_cross_fast_state_rhs_equals_state_rhs(torque):
    if torque == "callable":
        torque = dyn.inertial_torque([0.5, 0.0, -0.2])
    rng = np.random.default_rng(7)
    f = dyn.fast_state_rhs(SEED_INERTIA, torque)
    m = torque if torque is None or callable(torque) else np.array(torque)
    for _ in range(20):
        x = np.concatenate([Rotation.random(random_state=rng).as_quat(), rng.normal(size=3)])
        np.testing.assert_allclose(
            f(1.5, x), dyn.state_rhs(1.5, x, SEED_INERTIA, m), rtol=1e-13, atol=1e-15
        )
