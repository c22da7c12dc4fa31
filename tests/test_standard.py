"""Tests of propagation.methods.standard: Patera's product of Euler-vector increments (eqs. 75-76,
81-82).

Oracles: the slewing closed forms of Tables 1-2 (cross; they are checked against DOP853 and the
classical solution in test_slewing.py / test_rate_profiles.py), the derived order of accuracy
and its leading error term (published: the paper's claim that the error falls with frequency),
and exactness for a rate of fixed direction (invariant).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from attitude_lab.propagation import propagate
from attitude_lab.propagation.core.quaternion import (
    quat_conjugate,
    quat_from_rotvec,
    quat_multiply,
    quat_rotate,
    quat_to_rotvec,
    rotation_angle_between,
)
from attitude_lab.propagation.methods import slewing as sl
from attitude_lab.propagation.methods import standard as st
from attitude_lab.propagation.scenarios import rate_profiles as rp
from oracles import PATERA_TABLE1, PATERA_TABLE2

TABLE1, TABLE2 = PATERA_TABLE1, PATERA_TABLE2  # typed in from the paper (tests/oracles.py)


def table2_profile(case: int) -> rp.AxisymmetricProfile:
    th, w0, w1, w2, w3, i_t, i_s = TABLE2[case]
    return rp.AxisymmetricProfile(math.radians(th), (w0, w1, w2, w3), i_t, i_s)


def slope(freqs, errors) -> float:
    """Order of accuracy: minus the log-log slope of error vs frequency (= vs step)."""
    return -float(np.polyfit(np.log(freqs), np.log(errors), 1)[0])


@pytest.mark.parametrize("case", sorted(TABLE1))
def test_published_table1_eq76_error_falls_with_frequency(case):
    # Fig. 5: the product of increments (eq. 76, inertial-to-body reading) approaches the exact
    # slewing transformation (eq. 77) as the frequency grows. First second of each case.
    _, theta, w0, w1 = TABLE1[case]
    prof = rp.FixedAxisSlewProfile(math.radians(theta), (w0, w1))
    t = np.array([0.0, 0.5, 1.0])
    exact = prof.exact_quaternion(t)
    errors = []
    for f in (1e4, 2e4, 4e4):
        q = st.increment_product(prof.omega_N, t=t, frequency_hz=f, reference=sl.INERTIAL_TO_BODY)
        errors.append(rotation_angle_between(q, exact)[-1])
    assert errors[0] < 0.05
    assert errors[1] < errors[0] / 1.8 and errors[2] < errors[1] / 1.8, errors


@pytest.mark.parametrize("case", [1, 3, 5])
def test_published_table2_standard_orders_start_1_midpoint_2(case):
    # Derived in propagation.methods.standard: start-sampled = first order, midpoint = second order.
    prof = table2_profile(case)
    t = np.array([0.0, 0.5, 1.0])
    exact = prof.exact_quaternion(t)
    freqs = (1e3, 2e3, 4e3)
    orders = {}
    for sample in ("start", "midpoint"):
        errors = [
            rotation_angle_between(
                st.increment_product(prof.omega_B, t=t, frequency_hz=f, sample=sample), exact
            )[-1]
            for f in freqs
        ]
        orders[sample] = slope(freqs, errors)
    assert abs(orders["start"] - 1.0) < 0.3, orders
    assert abs(orders["midpoint"] - 2.0) < 0.3, orders


def test_cross_start_sampling_error_is_the_half_step_time_shift():
    # Leading error of the start-sampled product: rotation vector (dt/2) (w(0) - w(T)) in
    # inertial components, w = R(q) omega_B (module docstring of propagation.methods.standard).
    prof = table2_profile(3)
    t = np.array([0.0, 0.3])
    q_exact = prof.exact_quaternion(t)
    omega = prof.omega_B(t)
    w_n = quat_rotate(q_exact, omega)
    for f in (2e4, 8e4):
        q = st.increment_product(prof.omega_B, t=t, frequency_hz=f)
        err = quat_to_rotvec(quat_multiply(q[-1], quat_conjugate(q_exact[-1])))
        predicted = 0.5 / f * (w_n[0] - w_n[-1])
        assert np.linalg.norm(err - predicted) < 0.03 * np.linalg.norm(predicted)


def test_invariant_fixed_direction_rate_is_exact_on_any_grid():
    # No coning: every increment commutes, so the product is exact for any step and sampling.
    axis = np.array([0.2, -0.4, 0.9]) / np.linalg.norm([0.2, -0.4, 0.9])

    def omega(t):
        return (2.0 + np.sin(3.0 * t))[:, None] * axis

    t = np.array([0.0, 0.1, 0.25, 1.0, 1.05])
    assert st.increments_per_interval(t, 10.0).tolist() == [1, 2, 8, 1]
    angle = 2.0 * t + (1.0 - np.cos(3.0 * t)) / 3.0
    for sample in ("start", "midpoint"):
        q = st.increment_product(omega, t=t, frequency_hz=10.0, sample=sample)
        assert np.allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-15)
        # the product of rotations about one axis is the rotation by the (Riemann) sum
        n = st.increments_per_interval(t, 10.0)
        total = [0.0]
        for k in range(t.shape[0] - 1):
            dt = (t[k + 1] - t[k]) / n[k]
            ti = t[k] + dt * (np.arange(n[k]) + (0.0 if sample == "start" else 0.5))
            total.append(total[-1] + float(np.sum(2.0 + np.sin(3.0 * ti)) * dt))
        expected = quat_from_rotvec(np.array(total)[:, None] * axis)
        assert np.max(rotation_angle_between(q, expected)) < 1e-14
        assert np.max(np.abs(np.array(total) - angle)) < 0.2  # and it is near the integral


def test_invariant_long_intervals_in_pieces_match(monkeypatch):
    prof = table2_profile(4)
    t = np.array([0.0, 0.2, 0.3])
    direct = st.increment_product(prof.omega_B, t=t, frequency_hz=5e3)
    monkeypatch.setattr(st, "_CHUNK", 64)  # forces batching and the piecewise path
    pieces = st.increment_product(prof.omega_B, t=t, frequency_hz=5e3)
    assert np.max(rotation_angle_between(direct, pieces)) < 1e-13


def test_cross_run_standard_through_propagate_axisymmetric():
    inertia = np.diag([10.0, 10.0, 15.0])
    w0 = np.array([0.5, 0.0, 0.9])
    t = np.linspace(0.0, 20.0, 41)
    exact = propagate(inertia_B=inertia, omega0_B=w0, t=t, method="slewing")
    errors = []
    for f in (100.0, 400.0):
        traj = propagate(
            inertia_B=inertia, omega0_B=w0, t=t, method="standard", options={"frequency_hz": f}
        )
        assert traj.diagnostics["notes"][0].startswith(
            f"standard: product of {int(20 * f)} Euler-vector increments at {f:g} Hz"
        )
        assert np.max(np.abs(traj.omega_B - exact.omega_B)) < 1e-9
        errors.append(np.max(rotation_angle_between(traj.q, exact.q)))
    assert 3.0 < errors[0] / errors[1] < 5.0  # first order: x4 frequency, /4 error
    traj = propagate(inertia_B=inertia, omega0_B=w0, t=t, method="standard")
    assert traj.diagnostics["frequency_hz"] == st.DEFAULT_FREQUENCY_HZ


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"frequency_hz": 0.0}, "frequency_hz"),
        ({"frequency_hz": "fast"}, "frequency_hz"),
        ({"frequency_hz": float("nan")}, "frequency_hz"),
        ({"sample": "end"}, "sample"),
        ({"reference": "passive"}, "reference"),
        ({"frequency_hz": 1e12}, "increments"),
    ],
)
def test_invariant_bad_input_raises_valueerror(kwargs, match):
    with pytest.raises(ValueError, match=match):
        st.increment_product(lambda tt: np.zeros((tt.shape[0], 3)), t=[0.0, 1.0], **kwargs)
