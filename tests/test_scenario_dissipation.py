"""The ``[dissipation] rate`` and ``[lesson]`` scenario keys end to end: the Scenario field,
its TOML round trip, the work estimate, and ``attitude propagate``.

Oracles: ``invariant`` (round trips; the CSV's ``h``/``T`` columns are the run's momentum and
energy, ``h_N`` fixed), ``published`` (the model's energy law ``dT/dt = -lambda |h x w|^2``,
:mod:`propagation.methods.dissipation`), ``cross-implementation`` (the estimate against the steps
actually taken).
"""

from __future__ import annotations

import numpy as np
import pytest
from attitude_lab.propagation.core.quaternion import quat_rotate
from attitude_lab.propagation.methods.dissipation import (
    dissipative_rate,
    estimate_dissipative_work,
    momentum_for_rate,
)
from attitude_lab.propagation.scenarios.lessons import Lesson
from attitude_lab.propagation.scenarios.scenario import (
    ScenarioError,
    estimate_scenario_work,
    load_scenario,
    load_scenario_text,
    propagate_scenario,
)
from cli_helpers import read_csv, run_cli


def test_invariant_field_defaults_validation_and_toml_round_trip():
    s = load_scenario("lesson_minor_axis")
    assert s.dissipation == 0.0 and "[dissipation]" not in s.to_toml()
    d = s.replace(method="dop853", dissipation=2e-3)
    text = d.to_toml()
    assert "[dissipation]" in text and "rate = 0.002" in text and "[lesson]" in text
    back = load_scenario_text(text)
    assert back == d and back.dissipation == 2e-3 and back.lesson == s.lesson
    assert back != s  # the key takes part in equality
    for bad, rule in ((-1.0, "must be >= 0"), (float("inf"), "must be finite"), ("x", "number")):
        with pytest.raises(ScenarioError) as info:
            s.replace(method="dop853", dissipation=bad)
        assert info.value.problems[0].startswith("dissipation.rate:") and rule in str(info.value)
    with pytest.raises(ScenarioError, match=r"dissipation.rate: method 'exact'"):
        d.replace(method="exact")
    with pytest.raises(ScenarioError, match=r"lesson: must be a table"):
        s.replace(lesson="a string")
    lesson = Lesson(text="look", question="why?", answer="because")
    assert load_scenario_text(s.replace(lesson=lesson).to_toml()).lesson == lesson


def test_published_energy_law_of_a_scenario_run():
    """dT/dt = -lambda |h x w|^2 (module docstring), checked by finite differences."""
    s = load_scenario("lesson_explorer1").replace(duration=40.0, step=0.01)
    traj = propagate_scenario(s)
    w = traj.rigid_omega_B
    rate = -s.dissipation * np.sum(np.cross(traj.h_B, w) ** 2, axis=-1)
    dT = np.gradient(traj.T, traj.t)
    np.testing.assert_allclose(dT[1:-1], rate[1:-1], rtol=1e-3, atol=1e-6 * abs(rate).max())


def test_invariant_initial_rates_are_the_body_rate_at_time_0():
    """``initial.rates`` means the body's rate at t = 0 with or without dissipation: the run's
    omega_B[0] is them, and its momentum solves omega = I^-1 h + lambda h x I^-1 h."""
    for lam in (0.00425, 0.05):
        s = load_scenario("lesson_explorer1").replace(dissipation=lam, duration=1.0)
        traj = propagate_scenario(s)
        np.testing.assert_allclose(traj.omega_B[0], s.omega0_B, rtol=1e-13, atol=1e-15)
        h = momentum_for_rate(s.omega0_B, s.inertia_B, lam)
        np.testing.assert_allclose(traj.h_B[0], h, rtol=1e-13)
        np.testing.assert_allclose(dissipative_rate(h, s.inertia_B, lam), s.omega0_B, atol=1e-15)
        # Off the principal axes the momentum is not I omega (the dissipative term is not 0).
        assert np.linalg.norm(h - np.asarray(s.inertia_B) @ s.omega0_B) > 1e-6


def test_cross_estimate_bounds_the_steps_taken():
    cases = [
        ("lesson_explorer1", {}),
        ("lesson_explorer1", {"method": "rk45", "duration": 100.0}),
        ("lesson_minor_axis", {"method": "dop853", "dissipation": 0.01, "rtol": 1e-9}),
        ("lesson_oblate", {"method": "scipy-rk45", "dissipation": 0.003, "atol": 1e-10}),
    ]
    for name, changes in cases:
        s = load_scenario(name).replace(**changes)
        est = estimate_scenario_work(s)
        assert est.detail.startswith(f"{s.method} (dissipative model)")
        actual = propagate_scenario(s).diagnostics["n_steps"]
        assert actual <= est.steps <= 6.0 * actual, (name, changes, actual, est)
        assert 0.0 < est.seconds < 1.5  # within the viewer's per-compute budget
    huge = estimate_dissipative_work(omega0_B=[1e300, 0, 0], duration=1e10, step=1.0)
    assert huge.steps == float("inf") and huge.seconds == float("inf")


def test_invariant_cli_propagate_picks_up_the_dissipation(tmp_path, capsys):
    out = tmp_path / "explorer.csv"
    rc, stdout, err = run_cli(["propagate", "lesson_explorer1", "--out", out], capsys)
    assert rc == 0, err
    assert "dissipative quasi-rigid body, lambda = 0.00425" in stdout
    header, data = read_csv(out)
    col = {k: i for i, k in enumerate(header)}
    q = data[:, [col["qx"], col["qy"], col["qz"], col["qw"]]]
    h_B = data[:, [col["hx"], col["hy"], col["hz"]]]
    h_N = quat_rotate(q, h_B)
    # The CSV's h is the run's momentum (not I omega): its inertial form stays fixed ...
    assert np.max(np.linalg.norm(h_N - h_N[0], axis=-1)) < 1e-9 * np.linalg.norm(h_N[0])
    # ... while T falls from the minor-axis value to the major-axis minimum.
    T = data[:, col["T"]]
    assert T[0] > 3.0 * T[-1]
    rc, _, err = run_cli(
        ["propagate", "lesson_explorer1", "--method", "exact", "--out", out], capsys
    )
    assert rc == 2 and "dissipation.rate: method 'exact'" in err
