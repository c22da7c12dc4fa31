"""propagation.analysis.metrics: per-run reductions against textbook values and independent
formulas."""

from __future__ import annotations

import math

import numpy as np
import pytest
from attitude_lab.propagation.analysis.metrics import (
    METRIC_COLUMNS,
    check_metric_names,
    reference_trajectory,
    scenario_metrics,
    trajectory_metrics,
)
from attitude_lab.propagation.dispatch import propagate
from attitude_lab.propagation.methods import exact
from attitude_lab.propagation.scenarios.scenario import load_scenario
from scipy.special import ellipk


def textbook_flip_period(moments, omega_P) -> float:
    """Landau & Lifshitz §37, major-axis family: ``2 K(m) / lambda`` (scipy's ``ellipk``)."""
    i1, i2, i3 = moments
    w = np.asarray(omega_P, dtype=float)
    h2 = float(np.sum((np.array(moments) * w) ** 2))
    two_t = float(np.sum(np.array(moments) * w**2))
    assert h2 > two_t * i2, "major-axis family expected"
    lam = math.sqrt((i3 - i2) * (h2 - two_t * i1) / (i1 * i2 * i3))
    m = (i2 - i1) * (two_t * i3 - h2) / ((i3 - i2) * (h2 - two_t * i1))
    return 2.0 * float(ellipk(m)) / lam


def test_published_major_axis_spin_has_no_nutation():
    # A pure spin about the major principal axis: h stays on e3 (Landau & Lifshitz §37).
    traj = propagate(
        inertia_B=[1.0, 2.0, 3.0], omega0_B=[0.0, 0.0, 1.5], q0=[0, 0, 0, 1], duration=20, step=0.1
    )
    m = trajectory_metrics(traj)
    assert m["family"] == "major" and m["family_final"] == "major"
    assert m["nutation_max_deg"] == pytest.approx(0.0, abs=1e-9)
    assert m["separatrix_distance"] == pytest.approx(1.0, abs=1e-12)
    assert m["flip_count"] == 0 and math.isnan(m["flip_period_measured_s"])
    assert m["flip_period_predicted_s"] == math.inf


def test_published_axisymmetric_nutation_is_30_deg():
    # Preset: tan(theta) = I_T w_T / (I_S w_S) = 10 (sqrt(3)/2) / 15 = 1/sqrt(3) -> 30 deg.
    m = scenario_metrics(load_scenario("axisymmetric_spinner"), names=["nutation_max_deg"])
    assert m["nutation_max_deg"] == pytest.approx(30.0, abs=1e-8)


def test_cross_flip_period_measured_predicted_and_textbook():
    s = load_scenario("dzhanibekov")
    m = scenario_metrics(s)
    book = textbook_flip_period([1.0, 2.0, 3.0], s.omega0_B)
    assert m["flip_period_predicted_s"] == pytest.approx(book, rel=1e-9)
    assert m["flip_period_predicted_s"] == pytest.approx(
        exact.flip_period(s.inertia_B, s.omega0_B), rel=1e-14
    )
    # Measured from the rk45 samples (Hermite-located zero crossings) vs the closed form.
    assert m["flip_count"] >= 3
    assert m["flip_period_measured_s"] == pytest.approx(book, rel=1e-7)
    assert m["family"] == "major"  # w1 = w3 perturbation with I3(I3-I2) > I1(I2-I1)


def test_invariant_minor_axis_family_and_conservation():
    traj = propagate(
        inertia_B=[1.0, 2.0, 3.0],
        omega0_B=[1.0, 0.02, 0.01],
        q0=[0, 0, 0, 1],
        duration=30.0,
        step=0.05,
    )
    m = trajectory_metrics(traj)
    assert m["family"] == "minor" and m["family_final"] == "minor"
    assert -1.0 <= m["separatrix_distance"] < -0.99
    # Torque-free: T and |h| conserved to the integrator's tolerance.
    assert m["T_rel_error"] < 1e-10 and m["h_rel_error"] < 1e-10
    assert m["omega_final_rad_s"] == pytest.approx(np.linalg.norm(traj.omega_B[-1]), rel=1e-15)


def test_cross_final_rate_and_attitude_error_against_closed_form():
    s = load_scenario("seed_torque_free").replace(duration=200.0)
    m = scenario_metrics(s)
    q_ex, w_ex = exact.torque_free_state([200.0], s.q0, s.omega0_B, s.inertia_B)
    assert m["omega_final_rad_s"] == pytest.approx(float(np.linalg.norm(w_ex[0])), rel=1e-10)
    assert m["attitude_error_max_deg"] < 1e-6
    # A loose tolerance must show a larger attitude error against the same reference.
    loose = scenario_metrics(s.replace(rtol=1e-5, atol=1e-7), names=["attitude_error_max_deg"])
    assert loose["attitude_error_max_deg"] > 100 * m["attitude_error_max_deg"]
    assert m["wall_time_s"] > 0 and m["n_steps"] > 0 and m["run_time_s"] >= m["wall_time_s"]


def test_invariant_torqued_reference_is_dop853_and_energy_grows():
    s = load_scenario("seed_constant_torque").replace(duration=100.0)
    ref = reference_trajectory(s)
    # the app's reference (viewer.compute.reference): DOP853 at rtol 1e-13, atol 1e-14
    assert ref.method == "dop853"
    assert (ref.diagnostics["rtol"], ref.diagnostics["atol"]) == (1e-13, 1e-14)
    m = scenario_metrics(s, names=["T_rel_error", "attitude_error_max_deg"])
    traj_T = ref.T
    assert m["T_rel_error"] == pytest.approx(
        float(np.max(np.abs(traj_T / traj_T[0] - 1))), rel=1e-6
    )
    assert m["attitude_error_max_deg"] < 1e-5


def test_unknown_metric_named_with_suggestion():
    with pytest.raises(ValueError, match=r"'nutation_max'.*did you mean 'nutation_max_deg'"):
        check_metric_names(["nutation_max"])
    assert check_metric_names(None) == list(METRIC_COLUMNS)
    # Order is the table's, whatever the order asked.
    assert check_metric_names(["n_steps", "family"]) == ["family", "n_steps"]
