"""Rigid-body dynamics helpers: textbook identities and the validation rules."""

from __future__ import annotations

import numpy as np
import pytest
from attitude_lab.propagation.core import dynamics as dyn
from attitude_lab.propagation.core.quaternion import quat_multiply
from oracles import SEED_INERTIA, SEED_OMEGA0
from scipy.spatial.transform import Rotation


def test_published_euler_equations_axisymmetric_textbook():
    # Axisymmetric body (I1 = I2 = It, I3 = Is): omega1_dot = -(Is - It)/It * omega3 * omega2.
    it, is_ = 10.0, 15.0
    w = np.array([0.3, -0.2, 2.0])
    lam = (is_ - it) / it * w[2]
    expected = np.array([-lam * w[1], lam * w[0], 0.0])
    np.testing.assert_allclose(dyn.euler_rhs(w, np.diag([it, it, is_])), expected, atol=1e-15)


def test_invariant_euler_rhs_conserves_T_and_h_rates():
    w = SEED_OMEGA0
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


def _random_states(n: int = 64, seed: int = 11):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q, rng.normal(scale=0.5, size=(n, 3)), rng.normal(scale=0.2, size=(n, 3))


_FULL_INERTIA = SEED_INERTIA


def test_cross_euler_rhs_equals_solve_form_and_inverts_euler_torque():
    """cross-implementation: the component form equals I^-1 (M - w x I w) by np.linalg.solve
    and np.cross; euler_torque inverts it; scalar, (3,) and (N, 3) torques broadcast."""
    _, w, m = _random_states()
    ref = np.linalg.solve(_FULL_INERTIA, (m - np.cross(w, w @ _FULL_INERTIA.T)).T).T
    got = dyn.euler_rhs(w, _FULL_INERTIA, m)
    assert got.shape == (64, 3)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-15 * np.max(np.abs(ref)) * 10)
    scale = np.max(np.abs(np.cross(w, w @ _FULL_INERTIA.T)))  # the terms that cancel
    np.testing.assert_allclose(
        dyn.euler_torque(w, got, _FULL_INERTIA), m, rtol=0, atol=8 * np.finfo(float).eps * scale
    )
    one = dyn.euler_rhs(w[0], _FULL_INERTIA, m[0])
    assert one.shape == (3,)
    np.testing.assert_allclose(dyn.euler_rhs_function(_FULL_INERTIA, m[0])(0.0, w[0]), one, atol=0)
    free = dyn.euler_rhs(w, _FULL_INERTIA)  # scalar 0 torque
    np.testing.assert_allclose(free, dyn.euler_rhs(w, _FULL_INERTIA, np.zeros(3)), atol=0)


def test_cross_compiled_rhs_equals_dynamics():
    """cross-implementation: the compiled rk45 kernel's own scalar right-hand side agrees with
    dynamics.state_rhs (quat_rate_components + euler_rate_components) to round-off."""
    from attitude_lab.propagation.methods import rk45

    q, w, m = _random_states(seed=5)
    inv = np.linalg.inv(_FULL_INERTIA)
    out = np.empty(7)
    for qi, wi, mi in zip(q, w, m, strict=True):
        x = np.concatenate([qi, wi])
        rk45.rigid_rhs(x, _FULL_INERTIA, inv, mi, out)
        ref = dyn.state_rhs(0.0, x, _FULL_INERTIA, mi)
        np.testing.assert_allclose(out, ref, rtol=0, atol=1e-15)
