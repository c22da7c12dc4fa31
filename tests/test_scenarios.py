"""Scenario files: presets, the TOML schema's validation rules, round trips, propagation.

Oracles: Vincenzi (section 3 quaternion and inertia, its conservation figures), Patera's Table 2
(Patera sec. 7), textbook rigid-body results (nutation angle, the Dzhanibekov flip interval from
Jacobi elliptic functions), scipy ``Rotation`` for the attitude conversions.
"""

from __future__ import annotations

import copy
import threading
import types

import attitude_lab.propagation.scenarios.scenario as scenario_module
import numpy as np
import pytest
import tomli_w
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from attitude_lab.propagation.scenarios import rate_profiles
from attitude_lab.propagation.scenarios.scenario import (
    DEFAULT_PRESET,
    InitialAttitude,
    ScenarioError,
    list_presets,
    load_scenario,
    load_scenario_text,
    propagate_scenario,
)
from oracles import SEED_INERTIA, SEED_OMEGA0, SEED_Q0
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation
from scipy.special import ellipk

C_SENSOR_TO_BODY = [[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]]  # Vincenzi sec. 3
PRESETS = [name for name, _ in list_presets()]

BASE = {
    "name": "base",
    "body": {"inertia": SEED_INERTIA.tolist()},
    "initial": {"quaternion": [0.0, 0.0, 0.0, 1.0], "rates": SEED_OMEGA0.tolist()},
    "propagation": {"method": "rk45", "duration": 10.0, "step": 0.1},
}


def _text(doc: dict) -> str:
    return tomli_w.dumps(doc)


def _doc(**tables) -> dict:
    """A deep copy of BASE with tables/keys replaced (value None deletes the key)."""
    doc = copy.deepcopy(BASE)
    for key, value in tables.items():
        if value is None:
            doc.pop(key, None)
        elif isinstance(value, dict) and isinstance(doc.get(key), dict):
            for k, v in value.items():
                if v is None:
                    doc[key].pop(k, None)
                else:
                    doc[key][k] = v
        else:
            doc[key] = value
    return doc


# ------------------------------------------------------------------------------------------
# Published values: the presets carry the numbers of their sources
# ------------------------------------------------------------------------------------------


def test_published_seed_torque_free_preset_is_vincenzi_section_3():
    s = load_scenario("seed_torque_free")
    assert DEFAULT_PRESET == "seed_torque_free" == PRESETS[0]
    np.testing.assert_array_equal(s.inertia_B, SEED_INERTIA)
    # Vincenzi's q_inertia->body, normalised (its 8 printed digits have norm 1 - 4e-9).
    np.testing.assert_allclose(s.q0, SEED_Q0, atol=1e-8)
    assert abs(np.linalg.norm(s.q0) - 1.0) < 1e-15
    np.testing.assert_array_equal(s.omega0_B, SEED_OMEGA0)
    assert np.argmax(np.abs(s.inertia_B @ s.omega0_B)) == 1  # "dominant ... y-axis"
    assert (s.method, s.duration, s.step, s.torque_B) == ("rk45", 1000.0, 0.1, None)
    assert s.source == "preset:seed_torque_free" and s.name == "seed_torque_free"


def test_published_seed_constant_torque_preset_matches_torque_free_plus_torque():
    free = load_scenario("seed_torque_free")
    torque = load_scenario("seed_constant_torque")
    np.testing.assert_array_equal(torque.torque_B, [0.0, 0.5, 0.05])
    assert torque.replace(torque_B=None, name=free.name, description=free.description) == free


def test_published_seed_torque_free_conservation_beats_seed_figures():
    # Vincenzi sec. 3: percent variation 1.72e-8 % (T) and 6.74e-9 % (|h|) over 1000 s.
    s = load_scenario("seed_torque_free")
    d = propagate_scenario(s).diagnostics
    assert d["n_samples"] == 10001
    assert d["percent_variation_T"] < 1.72e-8
    assert d["percent_variation_h"] < 6.74e-9


def test_published_patera_table2_case3_numbers():
    s = load_scenario("patera_table2_case3")
    # Table 2, case 3: theta 60 deg, w0 45, w1 2, w2 1, w3 25, I_T 20, I_S 10; 40 s (section 7).
    np.testing.assert_array_equal(np.diag(s.inertia_B), [20.0, 20.0, 10.0])
    assert s.kinematics == {
        "profile": "patera_axisymmetric",
        "theta_deg": 60.0,
        "w": [45.0, 2.0, 1.0, 25.0],
    }
    assert (s.method, s.duration) == ("slewing", 40.0)
    # The output step resolves the spin: at most ~0.1 rad of rotation per sample.
    w_max = 45.0 + 2.0 * 40.0 + 1.0
    assert w_max * s.step < 0.15


def test_published_pure_coning_profile_keys():
    s = load_scenario("pure_coning")
    assert s.kinematics["profile"] == "coning"
    assert s.kinematics["epsilon_deg"] == 10.0 and len(s.kinematics["w"]) == 4
    assert (s.method, s.duration) == ("slewing", 20.0)


# ------------------------------------------------------------------------------------------
# Every preset: loads, round-trips, propagates
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", PRESETS)
def test_invariant_preset_loads_and_round_trips_through_toml(name):
    s = load_scenario(name)
    assert s.description, "every preset describes itself"
    back = load_scenario_text(s.to_toml(), source="roundtrip.toml")
    assert back == s
    for f in ("inertia_B", "q0", "omega0_B"):
        np.testing.assert_array_equal(getattr(back, f), getattr(s, f))
    assert back.initial_attitude == s.initial_attitude
    assert (back.kinematics, back.options, back.torque_B is None) == (
        s.kinematics,
        s.options,
        s.torque_B is None,
    )


@pytest.mark.parametrize("name", PRESETS)
def test_invariant_preset_propagates_a_short_time(name):
    s = load_scenario(name)
    duration = 0.5
    step = min(s.step, duration / 10)
    traj = propagate_scenario(s, duration=duration, step=step)
    assert len(traj) == round(duration / step) + 1
    assert traj.t[-1] == pytest.approx(duration)
    np.testing.assert_allclose(np.linalg.norm(traj.q, axis=1), 1.0, atol=1e-12)
    assert abs(abs(traj.q[0] @ s.q0) - 1.0) < 1e-12
    np.testing.assert_allclose(traj.omega_B[0], s.omega0_B, rtol=1e-12, atol=1e-12)
    if s.kinematics is None:
        if s.torque_B is None and not s.dissipation:  # dissipation: T falls by design
            assert traj.diagnostics["percent_variation_T"] < 1e-8
            assert traj.diagnostics["percent_variation_h"] < 1e-8


def test_invariant_axisymmetric_spinner_keeps_30_deg_nutation():
    s = load_scenario("axisymmetric_spinner")
    inertia = np.diag(s.inertia_B)
    assert inertia[0] == inertia[1] == 10.0 and inertia[2] == 15.0
    h = s.inertia_B @ s.omega0_B
    assert np.degrees(np.arccos(h[2] / np.linalg.norm(h))) == pytest.approx(30.0, abs=1e-12)
    traj = propagate_scenario(s, duration=20.0)
    nutation = np.degrees(np.arccos(traj.h_B[:, 2] / traj.h_norm))
    np.testing.assert_allclose(nutation, 30.0, atol=1e-7)


def test_cross_dzhanibekov_flip_interval_matches_elliptic_period():
    """Flips of w_y (intermediate axis) recur every 2 K(m) / nu (Landau & Lifshitz, sec. 37)."""
    s = load_scenario("dzhanibekov")
    i1, i2, i3 = np.diag(s.inertia_B)
    w = s.omega0_B
    two_e = float(w @ s.inertia_B @ w)
    m2 = float(np.sum((s.inertia_B @ w) ** 2))
    ia, ic = (i1, i3) if m2 > two_e * i2 else (i3, i1)
    nu = np.sqrt((ic - i2) * (m2 - two_e * ia) / (i1 * i2 * i3))
    m = (i2 - ia) * (two_e * ic - m2) / ((ic - i2) * (m2 - two_e * ia))
    expected = 2.0 * ellipk(m) / nu

    traj = propagate_scenario(s)
    wy = traj.omega_B[:, 1]
    k = np.nonzero(np.sign(wy[1:]) != np.sign(wy[:-1]))[0]
    crossings = traj.t[k] - wy[k] * (traj.t[k + 1] - traj.t[k]) / (wy[k + 1] - wy[k])
    assert len(crossings) >= 4, "the preset should show several flips"
    np.testing.assert_allclose(np.diff(crossings), expected, rtol=1e-4)


def test_invariant_seed_constant_torque_spins_up():
    # Vincenzi sec. 4: under the constant torque |w| grows and T, |h| are not conserved.
    s = load_scenario("seed_constant_torque")
    traj = propagate_scenario(s, duration=200.0, step=1.0)
    w = np.linalg.norm(traj.omega_B, axis=1)
    assert w[-1] > 1.1 * w[0]
    assert traj.diagnostics["percent_variation_T"] > 1.0
    # dh_B/dt = M - w x h, so h . dh/dt = h . M: |h| grows at the rate h_hat . M.
    h_dot = np.gradient(traj.h_norm, traj.t)
    expected = np.sum(traj.h_B * s.torque_B, axis=1) / traj.h_norm
    np.testing.assert_allclose(h_dot[1:-1], expected[1:-1], atol=2e-3)


def test_cross_dop853_propagate_scenario_carries_every_value():
    """The preset's numbers reach the integrator: against scipy's DOP853 on Vincenzi's equations.

    The oracle is written from the values typed in here (not from the loaded scenario), so a
    value lost or changed on the way (inertia, torque, rates, attitude, grid) shows.
    """
    s = load_scenario("seed_constant_torque").replace(duration=5.0)
    traj = propagate_scenario(s)
    inertia = np.array(SEED_INERTIA)
    torque = np.array([0.0, 0.5, 0.05])
    q0 = np.array(SEED_Q0) / np.linalg.norm(SEED_Q0)

    def rhs(t, x):  # Vincenzi sec. 1: q_dot = 1/2 q ⊗ [w, 0], I w_dot = M - w x I w
        v, w4, om = x[:3], x[3], x[4:]
        q_dot = np.concatenate([0.5 * (w4 * om + np.cross(v, om)), [-0.5 * v @ om]])
        return np.concatenate(
            [q_dot, np.linalg.solve(inertia, torque - np.cross(om, inertia @ om))]
        )

    t = np.linspace(0.0, 5.0, 51)
    sol = solve_ivp(
        rhs,
        (0.0, 5.0),
        np.concatenate([q0, SEED_OMEGA0]),
        method="DOP853",
        t_eval=t,
        rtol=1e-13,
        atol=1e-14,
    )
    np.testing.assert_allclose(traj.t, t, rtol=0, atol=1e-12)
    q_ref = sol.y[:4].T / np.linalg.norm(sol.y[:4].T, axis=1, keepdims=True)
    assert np.max(rotation_angle_between(traj.q, q_ref)) < 1e-10
    np.testing.assert_allclose(traj.omega_B, sol.y[4:].T, rtol=0, atol=1e-11)
    np.testing.assert_allclose(traj.torque_B, np.tile(torque, (51, 1)), rtol=0, atol=0)


def test_invariant_kinematics_scenario_calls_rate_profiles(monkeypatch):
    """The [kinematics] path hands the table, grid, q0 and inertia to rate_profiles."""
    calls = {}
    fake = types.ModuleType("attitude_lab.propagation.scenarios.rate_profiles")

    def profile_from_mapping(mapping, *, where):
        calls["mapping"] = (dict(mapping), where)
        if mapping.get("profile") == "broken":
            raise ValueError(f"{where}.profile: unknown profile 'broken'")
        return ("profile", mapping["profile"])

    def propagate_prescribed(profile, *, t, q0, inertia_B, method, options, max_steps, cancel):
        calls["run"] = (profile, t, q0, inertia_B, method, options)
        calls["limits"] = (max_steps, cancel)
        return "trajectory"

    fake.profile_from_mapping = profile_from_mapping
    fake.propagate_prescribed = propagate_prescribed
    fake.PRESCRIBED_METHODS = rate_profiles.PRESCRIBED_METHODS
    # the scenario module's static import of rate_profiles, replaced for this test
    monkeypatch.setattr(scenario_module, "rate_profiles", fake)

    s = load_scenario("patera_table2_case3")
    assert calls["mapping"][1] == "kinematics"
    assert propagate_scenario(s, duration=1.0, rtol=1e-10) == "trajectory"
    profile, t, q0, inertia, method, options = calls["run"]
    assert profile == ("profile", "patera_axisymmetric")
    assert t.shape == (1001,) and t[-1] == 1.0
    np.testing.assert_array_equal(q0, [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_array_equal(inertia, np.diag([20.0, 20.0, 10.0]))
    assert method == "slewing" and options == {"rtol": 1e-10}
    assert calls["limits"] == (None, None)
    token = threading.Event()
    propagate_scenario(s, duration=1.0, max_steps=123, cancel=token)
    assert calls["limits"] == (123, token)

    doc = _doc(initial={"rates": None}, kinematics={"profile": "broken"})
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(_text(doc))
    assert err.value.problems == ["kinematics.profile: unknown profile 'broken'"]


def _patera_doc(**kinematics) -> dict:
    return _doc(
        body={"inertia": None, "principal_moments": [10.0, 10.0, 15.0]},
        initial={"rates": None},
        propagation={"method": "slewing", "duration": 2.0, "step": 0.001},
        kinematics={"profile": "patera_axisymmetric", "theta_deg": 30.0, "w": [60.0], **kinematics},
    )


def test_published_kinematics_rates_come_from_the_profile():
    # Table 2 case 3: omega(0) = w0 at theta = 60 deg to the symmetry axis z (eq. 27, phi = 0).
    s = load_scenario("patera_table2_case3")
    np.testing.assert_allclose(s.omega0_B, 45.0 * np.array([np.sin(np.pi / 3), 0.0, 0.5]))
    # Pure coning, eq. 49 at t = 0: alpha(0) [sin eps, 0, 1 - cos eps], alpha(0) = a0.
    c = load_scenario("pure_coning")
    eps = np.radians(10.0)
    np.testing.assert_allclose(c.omega0_B, 10.0 * np.array([np.sin(eps), 0.0, 1 - np.cos(eps)]))
    # Rates given in the file must agree with the profile; changes re-derive them.
    doc = _patera_doc()
    doc["initial"]["rates"] = s.omega0_B.tolist()
    with pytest.raises(ScenarioError, match=r"initial.rates: must match the \[kinematics\]"):
        load_scenario_text(_text(doc))
    good = _patera_doc()
    good["initial"]["rates"] = load_scenario_text(_text(_patera_doc())).omega0_B.tolist()
    assert load_scenario_text(_text(good)) == load_scenario_text(_text(_patera_doc()))
    moved = s.replace(kinematics={**s.kinematics, "theta_deg": 30.0})
    np.testing.assert_allclose(moved.omega0_B, 45.0 * np.array([0.5, 0.0, np.sin(np.pi / 3)]))


def test_invalid_kinematics_against_body_and_method():
    doc = _patera_doc()
    doc["body"]["principal_moments"] = [10.0, 12.0, 15.0]
    with pytest.raises(ScenarioError, match="kinematics: I_T, I_S: not given and the body is not"):
        load_scenario_text(_text(doc))
    doc = _patera_doc()
    doc["propagation"]["options"] = {"frequency_hz": 100.0}
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(_text(doc))
    assert err.value.problems[0].startswith(
        "propagation.options.frequency_hz: not an option of method 'slewing'"
    )
    doc["propagation"]["method"] = "standard"  # the standard method does take it
    assert load_scenario_text(_text(doc)).options == {"frequency_hz": 100.0}
    with pytest.raises(ScenarioError, match="kinematics.theta_deg: must be in"):
        load_scenario_text(_text(_patera_doc(theta_deg=190.0)))
    with pytest.raises(ScenarioError, match="kinematics.spin: unknown key"):
        load_scenario_text(_text(_patera_doc(spin=1.0)))


def test_cross_prescribed_torque_free_history_equals_euler_dynamics():
    """Table 2 case 1's law with w1 = w2 = 0 is the torque-free motion of its body (sec. 4)."""
    doc = _patera_doc()
    doc["initial"]["quaternion"] = Rotation.random(random_state=8).as_quat().tolist()
    prescribed = load_scenario_text(_text(doc))
    dynamics = prescribed.replace(kinematics=None, omega0_B=prescribed.omega0_B, method="rk45")
    a = propagate_scenario(prescribed)
    b = propagate_scenario(dynamics)
    assert np.max(rotation_angle_between(a.q, b.q)) < 1e-9
    np.testing.assert_allclose(a.omega_B, b.omega_B, atol=1e-8)


# ------------------------------------------------------------------------------------------
# Validation: every rule, named by its key
# ------------------------------------------------------------------------------------------

CONING = {"profile": "coning", "epsilon_deg": 10.0, "w": [10.0]}

BAD_CASES = [
    ("unknown top-level key", _doc(colour="red"), "colour: unknown key"),
    ("typo in body", _doc(body={"inertai": SEED_INERTIA.tolist()}), "body.inertai: unknown key"),
    (
        "typo in propagation",
        _doc(propagation={"duraton": 5.0}),
        "propagation.duraton: unknown key (did you mean 'propagation.duration'?)",
    ),
    ("body not a table", _doc(body=5), "body: must be a table"),
    ("missing body", _doc(body=None), "body: missing table"),
    ("missing propagation", _doc(propagation=None), "propagation: missing table"),
    (
        "inertia and moments",
        _doc(body={"principal_moments": [1.0, 2.0, 2.5]}),
        "body: give exactly one",
    ),
    ("no inertia", _doc(body={"inertia": None}), "body: give exactly one"),
    (
        "asymmetric inertia",
        _doc(body={"inertia": [[10.0, 1.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]]}),
        "body.inertia: must be symmetric",
    ),
    (
        "indefinite inertia",
        _doc(body={"inertia": [[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, -1.0]]}),
        "body.inertia: must be positive definite",
    ),
    (
        "triangle inequality",
        _doc(body={"inertia": None, "principal_moments": [1.0, 1.0, 5.0]}),
        "body.principal_moments: violates the triangle inequality",
    ),
    (
        "negative moment",
        _doc(body={"inertia": None, "principal_moments": [1.0, -2.0, 2.0]}),
        "body.principal_moments: must be positive definite",
    ),
    (
        "inertia shape",
        _doc(body={"inertia": [[1.0, 0.0], [0.0, 1.0]]}),
        "body.inertia: must be a 3x3 matrix",
    ),
    ("inertia string", _doc(body={"inertia": "big"}), "body.inertia: must be a 3x3 matrix"),
    (
        "axes without moments",
        _doc(body={"principal_axes_euler_deg": [0.0, 0.0, 10.0]}),
        "body.principal_axes_euler_deg: only used with body.principal_moments",
    ),
    (
        "two attitudes",
        _doc(initial={"euler_deg": [1.0, 2.0, 3.0]}),
        "initial: give exactly one of",
    ),
    ("no attitude", _doc(initial={"quaternion": None}), "initial: give exactly one of"),
    (
        "zero quaternion",
        _doc(initial={"quaternion": [0.0, 0.0, 0.0, 0.0]}),
        "initial.quaternion: must be a unit quaternion",
    ),
    (
        "quaternion norm 2",
        _doc(initial={"quaternion": [0.0, 0.0, 0.0, 2.0]}),
        "initial.quaternion: must be a unit quaternion",
    ),
    (
        "quaternion of 3",
        _doc(initial={"quaternion": [0.0, 0.0, 1.0]}),
        "initial.quaternion: must be a list of 4 numbers",
    ),
    (
        "dcm not orthonormal",
        _doc(
            initial={"quaternion": None, "dcm": [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}
        ),
        "initial.dcm: is not orthonormal",
    ),
    (
        "dcm reflection",
        _doc(
            initial={
                "quaternion": None,
                "dcm": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
            }
        ),
        "initial.dcm: is an improper rotation",
    ),
    (
        "bad euler sequence",
        _doc(initial={"quaternion": None, "euler_deg": [1.0, 2.0, 3.0], "euler_sequence": "124"}),
        "initial.euler_sequence: unknown Euler sequence '124'",
    ),
    (
        "euler sequence as integer",
        _doc(initial={"quaternion": None, "euler_deg": [1.0, 2.0, 3.0], "euler_sequence": 321}),
        "initial.euler_sequence: must be a string",
    ),
    (
        "sequence without euler",
        _doc(initial={"euler_sequence": "321"}),
        "initial.euler_sequence: only used with initial.euler_deg",
    ),
    (
        "sensor_to_body not a rotation",
        _doc(initial={"sensor_to_body": [[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}),
        "initial.sensor_to_body: is not orthonormal",
    ),
    ("rates missing", _doc(initial={"rates": None}), "initial.rates: required"),
    (
        "rates twice",
        _doc(initial={"rates_deg_s": [1.0, 2.0, 3.0]}),
        "initial: give initial.rates (rad/s) or initial.rates_deg_s, not both",
    ),
    ("rates of 2", _doc(initial={"rates": [0.1, 0.2]}), "initial.rates: must be a list of 3"),
    (
        "rates nan",
        _doc(initial={"rates": [0.1, float("nan"), 0.2]}),
        "initial.rates: must be finite",
    ),
    (
        "rates_deg_s inf",
        _doc(initial={"rates": None, "rates_deg_s": [0.1, float("inf"), 0.2]}),
        "initial.rates_deg_s: must be finite",
    ),
    (
        "rates with a string",
        _doc(initial={"rates": [0.1, "fast", 0.2]}),
        "initial.rates: must be a list of 3 numbers",
    ),
    (
        "rates with a boolean",
        _doc(initial={"rates": [True, 0.0, 0.0]}),
        "initial.rates: must be a list of 3 numbers",
    ),
    ("torque string", _doc(torque={"body": "none"}), "torque.body: must be a list of 3"),
    ("torque nan", _doc(torque={"body": [0.0, float("nan"), 0.0]}), "torque.body: must be finite"),
    ("typo in torque", _doc(torque={"bdy": [0.0, 0.0, 0.0]}), "torque.bdy: unknown key"),
    (
        "unknown method",
        _doc(propagation={"method": "rk4"}),
        "propagation.method: unknown method 'rk4'",
    ),
    ("method number", _doc(propagation={"method": 45}), "propagation.method: must be a string"),
    (
        "zero duration",
        _doc(propagation={"duration": 0.0}),
        "propagation.duration: must be > 0, got 0.0",
    ),
    (
        "negative step",
        _doc(propagation={"step": -1}),
        "propagation.step: must be > 0, got -1",
    ),
    ("missing duration", _doc(propagation={"duration": None}), "propagation.duration: required"),
    ("missing step", _doc(propagation={"step": None}), "propagation.step: required"),
    (
        "duration string",
        _doc(propagation={"duration": "10"}),
        "propagation.duration: must be a number, got a string '10'",
    ),
    (
        "duration inf",
        _doc(propagation={"duration": float("inf")}),
        "propagation.duration: must be finite",
    ),
    (
        "step above duration",
        _doc(propagation={"step": 20.0}),
        "propagation.step: must be <= duration",
    ),
    (
        "too many samples",
        _doc(propagation={"duration": 1e7, "step": 1e-3}),
        "propagation.step: duration/step gives",
    ),
    ("zero rtol", _doc(propagation={"rtol": 0.0}), "propagation.rtol: must be > 0"),
    ("negative atol", _doc(propagation={"atol": -1e-9}), "propagation.atol: must be > 0"),
    ("nan rtol", _doc(propagation={"rtol": float("nan")}), "propagation.rtol: must be finite"),
    (
        "options not a table",
        _doc(propagation={"options": 5}),
        "propagation.options: must be a table",
    ),
    (
        "options nan",
        _doc(propagation={"options": {"max_step": float("nan")}}),
        "propagation.options.max_step: must be finite",
    ),
    ("name not a string", _doc(name=5), "name: must be a string"),
    ("kinematics not a table", _doc(kinematics=3), "kinematics: must be a table"),
    (
        "kinematics without profile",
        _doc(initial={"rates": None}, kinematics={"theta_deg": 60.0}),
        "kinematics.profile: required",
    ),
    (
        "kinematics profile not a string",
        _doc(initial={"rates": None}, kinematics={"profile": 3}),
        "kinematics.profile: must be a string",
    ),
    (
        "kinematics nan",
        _doc(initial={"rates": None}, kinematics={"profile": "coning", "w": [float("nan")]}),
        "kinematics.w[0]: must be finite",
    ),
    (
        "kinematics with torque",
        _doc(torque={"body": [0.0, 1.0, 0.0]}, kinematics=CONING),
        "torque.body: not used with [kinematics]",
    ),
]


@pytest.mark.parametrize("doc, expected", [c[1:] for c in BAD_CASES], ids=[c[0] for c in BAD_CASES])
def test_invalid_scenario_names_key_and_rule(doc, expected):
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(_text(doc), source="case.toml")
    assert isinstance(err.value, ValueError)
    problems = err.value.problems
    assert any(p.startswith(expected) for p in problems), problems
    assert "case.toml" in str(err.value) and expected in str(err.value)


def test_invalid_reports_every_problem_at_once():
    doc = _doc(
        colour="red",
        body={"inertia": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 5.0]]},
        initial={"quaternion": [0.0, 0.0, 0.0, 2.0], "rates": [0.1, "x", 0.3]},
        torque={"body": [float("nan"), 0.0, 0.0]},
        propagation={"method": "rk4", "duration": 0.0, "step": -1.0, "rtol": float("inf")},
    )
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(_text(doc))
    keys = [p.split(":")[0] for p in err.value.problems]
    assert keys == [
        "colour",
        "body.inertia",
        "initial.quaternion",
        "initial.rates",
        "torque.body",
        "propagation.method",
        "propagation.duration",
        "propagation.step",
        "propagation.rtol",
    ]
    assert len(str(err.value).splitlines()) == len(keys) + 1


def test_invalid_toml_syntax_and_files(tmp_path):
    with pytest.raises(ScenarioError, match=r"toml: not valid TOML"):
        load_scenario_text("[body\n")
    with pytest.raises(ScenarioError, match=r"file: cannot read .*missing\.toml"):
        load_scenario(tmp_path / "missing.toml")
    with pytest.raises(ScenarioError, match=r"file: cannot read"):
        load_scenario(str(tmp_path / "missing.toml"))
    with pytest.raises(ScenarioError, match=r"preset: unknown preset 'no_such'.*seed_torque_free"):
        load_scenario("no_such")
    # an existing directory is named as one, not as an unknown preset (issue 19)
    with pytest.raises(ScenarioError, match=r"scenario file: is a directory, not a file"):
        load_scenario("..")


# ------------------------------------------------------------------------------------------
# Initial attitude forms, sensor frame, units, principal axes (scipy as the oracle)
# ------------------------------------------------------------------------------------------


def test_cross_scipy_initial_dcm_and_euler_forms():
    rot = Rotation.random(random_state=11)
    q = rot.as_quat()
    for initial in (
        {"quaternion": q.tolist()},
        {"dcm": rot.as_matrix().T.tolist()},  # docs/conventions.md: dcm_BN = R(q)^T
        {"euler_deg": rot.as_euler("XYZ", degrees=True).tolist()},  # "123" = intrinsic XYZ
        {"euler_deg": rot.as_euler("ZXZ", degrees=True).tolist(), "euler_sequence": "313"},
    ):
        doc = _doc(initial={"quaternion": None, **initial})
        s = load_scenario_text(_text(doc))
        assert abs(abs(s.q0 @ q) - 1.0) < 1e-12, initial
        assert load_scenario_text(s.to_toml()) == s


def test_cross_scipy_sensor_to_body_initial_attitude():
    # Vincenzi sec. 3: the attitude given is the sensor's; dcm_BN = C_sensor->body @ dcm_SN.
    q_sensor = Rotation.random(random_state=5).as_quat()
    doc = _doc(initial={"quaternion": q_sensor.tolist(), "sensor_to_body": C_SENSOR_TO_BODY})
    s = load_scenario_text(_text(doc))
    expected_dcm = np.array(C_SENSOR_TO_BODY) @ Rotation.from_quat(q_sensor).as_matrix().T
    np.testing.assert_allclose(Rotation.from_quat(s.q0).as_matrix().T, expected_dcm, atol=1e-12)
    assert s.initial_attitude.kind == "quaternion"
    assert s.initial_attitude.sensor_to_body == tuple(tuple(r) for r in C_SENSOR_TO_BODY)
    back = load_scenario_text(s.to_toml())
    assert back == s and back.initial_attitude == s.initial_attitude

    # Vincenzi's body quaternion, expressed back in the sensor frame, loads to itself.
    dcm_bn = Rotation.from_quat(SEED_Q0).as_matrix().T
    dcm_sn = np.array(C_SENSOR_TO_BODY).T @ dcm_bn
    doc = _doc(
        initial={"quaternion": None, "dcm": dcm_sn.tolist(), "sensor_to_body": C_SENSOR_TO_BODY}
    )
    s2 = load_scenario_text(_text(doc))
    assert abs(abs(s2.q0 @ load_scenario("seed_torque_free").q0) - 1.0) < 1e-12


def test_invariant_rates_in_degrees_per_second():
    doc = _doc(initial={"rates": None, "rates_deg_s": [10.0, -20.0, 30.0]})
    s = load_scenario_text(_text(doc))
    np.testing.assert_allclose(s.omega0_B, np.radians([10.0, -20.0, 30.0]), rtol=1e-15)
    assert load_scenario_text(s.to_toml()) == s


def test_cross_scipy_principal_axes_rotate_the_moments():
    angles = [10.0, -25.0, 40.0]
    doc = _doc(
        body={
            "inertia": None,
            "principal_moments": [100.0, 150.0, 200.0],
            "principal_axes_euler_deg": angles,
        }
    )
    s = load_scenario_text(_text(doc))
    dcm_pb = Rotation.from_euler("XYZ", angles, degrees=True).as_matrix().T  # v_P = dcm_PB v_B
    expected = dcm_pb.T @ np.diag([100.0, 150.0, 200.0]) @ dcm_pb
    np.testing.assert_allclose(s.inertia_B, expected, atol=1e-12)
    for k, moment in enumerate([100.0, 150.0, 200.0]):  # P-axis k in body components: row k
        np.testing.assert_allclose(s.inertia_B @ dcm_pb[k], moment * dcm_pb[k], atol=1e-10)
    back = load_scenario_text(s.to_toml())  # written as the full tensor
    np.testing.assert_array_equal(back.inertia_B, s.inertia_B)


# ------------------------------------------------------------------------------------------
# The Scenario object: replace, equality, defaults, TOML round trip of every field
# ------------------------------------------------------------------------------------------


def test_invariant_replace_revalidates_and_keeps_attitude_consistent():
    s = load_scenario("seed_torque_free")
    with pytest.raises(ScenarioError) as err:
        s.replace(duration=-1.0, step=0.0)
    assert [p.split(":")[0] for p in err.value.problems] == [
        "propagation.duration",
        "propagation.step",
    ]
    with pytest.raises(ScenarioError, match="body.inertia: violates the triangle inequality"):
        s.replace(inertia_B=np.diag([1.0, 1.0, 3.0]))
    with pytest.raises(ScenarioError, match="durration: not a scenario field"):
        s.replace(durration=5.0)

    q_new = Rotation.random(random_state=2).as_quat()
    s2 = s.replace(q0=q_new)
    assert s2.initial_attitude == InitialAttitude.from_quaternion(q_new)
    euler = InitialAttitude("euler", (0.0, 0.0, 90.0), euler_sequence="123")
    s3 = s.replace(initial_attitude=euler)
    expected = Rotation.from_euler("XYZ", [0.0, 0.0, 90.0], degrees=True).as_quat()
    assert abs(abs(s3.q0 @ expected) - 1.0) < 1e-12
    with pytest.raises(ScenarioError, match="initial: q0 does not match"):
        s.replace(q0=q_new, initial_attitude=euler)
    assert s.replace(step=0.2) != s and s.replace(step=0.2).replace(step=0.1) == s
    assert not s.q0.flags.writeable and not s.inertia_B.flags.writeable


def test_invariant_full_round_trip_of_every_optional_field():
    doc = _doc(
        description="all the optional keys",
        initial={"quaternion": None, "euler_deg": [5.0, -80.0, 170.0], "euler_sequence": "321"},
        torque={"body": [0.1, 0.0, -0.2]},
        propagation={
            "method": "scipy-rk45",
            "rtol": 1e-10,
            "atol": 1e-13,
            "options": {"max_step": 0.5},
        },
    )
    s = load_scenario_text(_text(doc), source="/some/where/full.toml")
    assert s.name == "base" and s.source == "/some/where/full.toml"
    assert (s.rtol, s.atol, s.options) == (1e-10, 1e-13, {"max_step": 0.5})
    back = load_scenario_text(s.to_toml(), source="other")
    assert back == s
    for f in ("name", "description", "method", "duration", "step", "rtol", "atol", "options"):
        assert getattr(back, f) == getattr(s, f), f
    np.testing.assert_array_equal(back.torque_B, s.torque_B)
    assert back.initial_attitude == s.initial_attitude


def test_invariant_name_defaults_to_file_stem(tmp_path):
    doc = _doc(name=None)
    path = tmp_path / "my_case.toml"
    path.write_text(_text(doc), encoding="utf-8")
    assert load_scenario(path).name == "my_case"
    assert load_scenario(str(path)).source == str(path)
    assert load_scenario_text(_text(doc)).name == "scenario"
    assert load_scenario_text(_text(doc), source="upload.toml").name == "upload"


def test_invariant_problem_and_time_grid():
    s = load_scenario("seed_constant_torque").replace(duration=2.0)
    p = s.to_problem()
    assert p.t.shape == (21,) and p.t[-1] == 2.0
    np.testing.assert_array_equal(p.torque_B, [0.0, 0.5, 0.05])
    assert load_scenario("seed_torque_free").to_problem().torque_free


def test_invalid_method_option_named_at_load_time():
    text = """
[body]
principal_moments = [1.0, 2.0, 2.5]
[initial]
quaternion = [0.0, 0.0, 0.0, 1.0]
rates = [0.1, 0.2, 0.3]
[propagation]
method = "standard"
duration = 1.0
step = 0.1
[propagation.options]
frequency_hz = 500.0
substeps = 3
rtol = 1e-9
"""
    with pytest.raises(ScenarioError) as info:
        load_scenario_text(text)
    msg = str(info.value)
    assert "propagation.options.substeps: not an option of method 'standard'" in msg
    assert "propagation.options.rtol: not an option" in msg and "[propagation] itself" in msg
    assert "frequency_hz" not in [p.split(":")[0].rsplit(".", 1)[-1] for p in info.value.problems]
