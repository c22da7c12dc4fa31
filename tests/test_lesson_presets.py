"""The lesson presets (issue 9 sec. 6) and the dissipation wired end to end (sec. 4).

Oracles, named in each test:
* ``published``: the physics each preset's comment states (closed forms of the linearised
  Euler equations, the axisymmetric nutation angle, the energy minimum on the momentum sphere
  ``|h|^2 / (2 I3)``: Explorer 1's flat spin), and the source documents' cases (Vincenzi
  sec. 4, Patera sec. 5) that two lesson presets restate.
* ``invariant``: ``h_N`` fixed and ``T`` non-increasing under dissipation; which rate keeps
  its sign on each side of the separatrix; round trips through TOML.
* ``cross-implementation``: ``propagation.analysis.stability`` classifies the separatrix presets;
the
  dissipative integrator at ``lambda = 0`` against the exact Jacobi solution.
"""

from __future__ import annotations

import math

import attitude_lab.propagation as pr
import numpy as np
import pytest
from attitude_lab.propagation.analysis.stability import (
    FAMILY_MAJOR,
    FAMILY_MINOR,
    stability_readout,
)
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from attitude_lab.propagation.methods.base import MethodNotApplicable
from attitude_lab.propagation.methods.dissipation import DissipatedTrajectory, run_dissipative
from attitude_lab.propagation.scenarios.scenario import (
    ScenarioError,
    list_presets,
    load_scenario,
    load_scenario_text,
    preset_text,
    propagate_scenario,
)

EPS = np.finfo(float).eps
LESSONS = [name for name, _ in list_presets() if name.startswith("lesson_")]
REQUIRED = {
    "lesson_major_axis",
    "lesson_intermediate_axis",
    "lesson_minor_axis",
    "lesson_separatrix_major_side",
    "lesson_separatrix_minor_side",
    "lesson_prolate",
    "lesson_oblate",
    "lesson_explorer1",
    "lesson_constant_torque",
    "lesson_coning",
}


def _principal(inertia):
    moments, axes = np.linalg.eigh(np.asarray(inertia))
    return moments, axes


# ------------------------------------------------------------------------------------------
# Every lesson preset loads, carries a lesson and round-trips
# ------------------------------------------------------------------------------------------


def test_invariant_every_required_lesson_preset_is_shipped():
    assert REQUIRED <= set(LESSONS)


@pytest.mark.parametrize("name", LESSONS)
def test_invariant_lesson_preset_loads_with_its_lesson_and_round_trips(name):
    s = load_scenario(name)
    assert s.lesson is not None and s.description.startswith("Lesson:")
    for part in (s.lesson.title, s.lesson.text, s.lesson.question, s.lesson.answer):
        assert part.strip() and part == part.strip()
    # Each preset is commented with its physics (the file, not only the lesson).
    comments = [ln for ln in preset_text(name).splitlines() if ln.startswith("#")]
    assert len(comments) >= 5
    back = load_scenario_text(s.to_toml(), source="roundtrip.toml")
    assert back == s and back.lesson == s.lesson and back.dissipation == s.dissipation


# ------------------------------------------------------------------------------------------
# Explorer 1: minor-axis spin ends about the major axis (issue 9 sec. 4)
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def explorer():
    s = load_scenario("lesson_explorer1")
    return s, propagate_scenario(s)


def test_published_explorer1_starts_about_the_minor_axis(explorer):
    s, _ = explorer
    moments, axes = _principal(s.inertia_B)
    w = np.asarray(s.omega0_B)
    assert s.dissipation > 0.0 and s.method == "dop853"
    assert abs(w @ axes[:, 0]) / np.linalg.norm(w) > math.cos(math.radians(1.0))


def test_published_explorer1_final_spin_within_1_degree_of_the_major_axis(explorer):
    s, traj = explorer
    assert isinstance(traj, DissipatedTrajectory)
    moments, axes = _principal(s.inertia_B)
    w_end = traj.omega_B[-1]
    angle = math.degrees(math.acos(min(1.0, abs(w_end @ axes[:, 2]) / np.linalg.norm(w_end))))
    assert angle < 1.0
    # The energy minimum on the momentum sphere: T = |h|^2 / (2 I3) (module docstring).
    h2 = float(np.sum(traj.h_B[0] ** 2))
    assert traj.T[-1] == pytest.approx(h2 / (2.0 * moments[2]), rel=1e-4)


def test_invariant_explorer1_h_N_constant_and_T_non_increasing(explorer):
    _, traj = explorer
    drift = np.linalg.norm(traj.h_N - traj.h_N[0], axis=-1) / np.linalg.norm(traj.h_N[0])
    assert drift.max() < 1e-9  # the integrator's tolerance (method defaults: rtol 3e-14)
    assert traj.diagnostics["h_N_drift"] == pytest.approx(drift.max(), rel=1e-6, abs=1e-15)
    assert np.all(np.diff(traj.T) <= 4.0 * EPS * traj.T[0])
    assert traj.T[0] > 3.0 * traj.T[-1]  # it really dissipated (8.0 J -> 2.14 J)
    # Vincenzi's percent variation of |h| stays at the integrator's level while T's is large.
    assert traj.diagnostics["percent_variation_h"] < 1e-7
    assert traj.diagnostics["percent_variation_T"] > 60.0


def test_invariant_explorer1_rigid_rate_is_the_one_T_and_h_belong_to(explorer):
    s, traj = explorer
    w = traj.rigid_omega_B
    np.testing.assert_allclose(np.asarray(s.inertia_B) @ w.T, traj.h_B.T, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(0.5 * np.sum(w * traj.h_B, -1), traj.T, rtol=1e-12)


def test_cross_dissipation_zero_is_the_rigid_body():
    """lambda = 0: the scenario runs its method unchanged (same arrays as without the key),
    and the dissipative integrator itself at lambda = 0 agrees with the exact solution."""
    s = load_scenario("lesson_explorer1").replace(dissipation=0.0, duration=60.0)
    assert "[dissipation]" not in s.to_toml()
    rigid = propagate_scenario(s)
    plain = pr.propagate(
        inertia_B=s.inertia_B, omega0_B=s.omega0_B, q0=s.q0, duration=60.0, step=s.step,
        method="dop853",
    )  # fmt: skip
    assert not isinstance(rigid, DissipatedTrajectory)
    np.testing.assert_array_equal(rigid.q, plain.q)
    np.testing.assert_array_equal(rigid.omega_B, plain.omega_B)
    exact = pr.propagate(
        inertia_B=s.inertia_B, omega0_B=s.omega0_B, q0=s.q0, duration=60.0, step=s.step,
        method="exact",
    )  # fmt: skip
    zero = run_dissipative(s.to_problem(), dissipation=0.0, method="dop853")
    assert np.max(rotation_angle_between(zero.q, exact.q)) < 1e-8
    np.testing.assert_allclose(zero.omega_B, exact.omega_B, atol=1e-9)
    # Still about the minor axis at the end: no dissipation, no flat spin.
    moments, axes = _principal(s.inertia_B)
    w_end = rigid.omega_B[-1]
    assert abs(w_end @ axes[:, 0]) / np.linalg.norm(w_end) > 0.999


# ------------------------------------------------------------------------------------------
# The separatrix presets are on the side their names say
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "family", "kept"),
    [
        ("lesson_separatrix_major_side", FAMILY_MAJOR, 2),
        ("lesson_separatrix_minor_side", FAMILY_MINOR, 0),
    ],
)
def test_cross_separatrix_presets_are_on_their_side(name, family, kept):
    s = load_scenario(name)
    r = stability_readout(omega_B=np.asarray(s.omega0_B), inertia_B=s.inertia_B)
    assert int(r.family[0]) == family
    assert 0.0 < abs(float(r.separatrix_distance[0])) < 0.01  # "just" across
    # Invariant of the family: the rate about the axis circled keeps its sign (the body's
    # principal axes are the body axes here), while the intermediate rate flips.
    traj = propagate_scenario(s)
    moments, _ = _principal(s.inertia_B)
    np.testing.assert_array_equal(np.diag(s.inertia_B), moments)
    w = traj.omega_B
    assert np.all(np.sign(w[:, kept]) == np.sign(w[0, kept]))
    assert np.any(np.sign(w[:, 1]) != np.sign(w[0, 1]))


# ------------------------------------------------------------------------------------------
# Spins about the three axes
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "axis", "flips"),
    [
        ("lesson_major_axis", 2, False),
        ("lesson_intermediate_axis", 1, True),
        ("lesson_minor_axis", 0, False),
    ],
)
def test_published_axis_spins_stable_unless_intermediate(name, axis, flips):
    s = load_scenario(name)
    moments, axes = _principal(s.inertia_B)
    w0 = np.asarray(s.omega0_B)
    # A small perturbation of a spin about the named principal axis.
    assert abs(w0 @ axes[:, axis]) / np.linalg.norm(w0) > math.cos(math.radians(2.0))
    traj = propagate_scenario(s)
    spin = traj.omega_B @ axes[:, axis]
    assert bool(np.any(np.sign(spin) != np.sign(spin[0]))) == flips
    if not flips:  # bounded wobble: the linearised amplitude, never more than a few times it
        off = np.linalg.norm(traj.omega_B - np.outer(spin, axes[:, axis]), axis=-1)
        assert off.max() < 3.0 * np.linalg.norm(w0 - (w0 @ axes[:, axis]) * axes[:, axis])


# ------------------------------------------------------------------------------------------
# Prolate and oblate axisymmetric bodies
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "kind", "theta_deg"),
    [("lesson_prolate", "prolate", 36.87), ("lesson_oblate", "oblate", 15.52)],
)
def test_published_prolate_and_oblate_inertia_ordering_and_nutation(name, kind, theta_deg):
    s = load_scenario(name)
    i_t1, i_t2, i_s = np.diag(s.inertia_B)  # symmetry axis z
    assert i_t1 == i_t2
    assert (i_s < i_t1) if kind == "prolate" else (i_s > i_t1)
    r = stability_readout(omega_B=np.asarray(s.omega0_B), inertia_B=s.inertia_B)
    assert r.body == kind
    # tan(theta) = I_T w_T / (I_S w_S), the angle of h from the symmetry axis (comment).
    w = np.asarray(s.omega0_B)
    theta = math.degrees(math.atan2(i_t1 * math.hypot(w[0], w[1]), i_s * w[2]))
    assert theta == pytest.approx(theta_deg, abs=0.01)
    h = np.asarray(s.inertia_B) @ w
    # Prolate: omega between z and h (cones outside); oblate: h between z and omega.
    ang_w = math.atan2(math.hypot(w[0], w[1]), w[2])
    ang_h = math.atan2(math.hypot(h[0], h[1]), h[2])
    assert (ang_w < ang_h) if kind == "prolate" else (ang_h < ang_w)


# ------------------------------------------------------------------------------------------
# The source documents' cases, restated with a lesson
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "source"),
    [("lesson_constant_torque", "seed_constant_torque"), ("lesson_coning", "pure_coning")],
)
def test_published_source_cases_are_the_seed_presets_with_a_lesson(name, source):
    s, ref = load_scenario(name), load_scenario(source)
    assert s.replace(name=ref.name, description=ref.description, lesson=None) == ref


# ------------------------------------------------------------------------------------------
# Bad [dissipation] / [lesson] values are reported with their key
# ------------------------------------------------------------------------------------------

BASE = """
[body]
principal_moments = [10.0, 12.0, 15.0]
[initial]
quaternion = [0.0, 0.0, 0.0, 1.0]
rates = [1.0, 0.02, 0.02]
[propagation]
method = "dop853"
duration = 10.0
step = 0.1
"""
LESSON_OK = '[lesson]\ntext = "t"\nquestion = "q"\nanswer = "a"\n'


@pytest.mark.parametrize(
    ("extra", "key", "rule"),
    [
        ("[dissipation]\nrate = -0.1\n", "dissipation.rate", "must be >= 0"),
        ("[dissipation]\nrate = nan\n", "dissipation.rate", "must be finite"),
        ("[dissipation]\nrate = inf\n", "dissipation.rate", "must be finite"),
        ('[dissipation]\nrate = "0.1"\n', "dissipation.rate", "must be a number"),
        ("[dissipation]\nrate = true\n", "dissipation.rate", "must be a number"),
        ("[dissipation]\n", "dissipation.rate", "required"),
        ("[dissipation]\nrate = 0.1\nlambda = 2\n", "dissipation.lambda", "unknown key"),
        ("dissipation = 0.1\n", "dissipation", "must be a table"),
        (
            "[dissipation]\nrate = 0.1\n[torque]\nbody = [0.0, 0.1, 0.0]\n",
            "dissipation.rate",
            "torque-free",
        ),
        ('[lesson]\ntext = "t"\nquestion = "q"\n', "lesson.answer", "required"),
        ('[lesson]\ntext = ""\nquestion = "q"\nanswer = "a"\n', "lesson.text", "must not be empty"),
        ('[lesson]\ntext = 3\nquestion = "q"\nanswer = "a"\n', "lesson.text", "must be a string"),
        (
            '[lesson]\ntitle = "a\\nb"\ntext = "t"\nquestion = "q"\nanswer = "a"\n',
            "lesson.title",
            "one line",
        ),
        (LESSON_OK + "hint = 'x'\n", "lesson.hint", "unknown key"),
        ('lesson = "read the README"\n', "lesson", "must be a table"),
    ],
)
def test_invariant_bad_dissipation_and_lesson_values_name_their_key(extra, key, rule):
    text = (extra + BASE) if not extra.startswith("[") else (BASE + extra)
    with pytest.raises(ScenarioError) as info:
        load_scenario_text(text)
    hits = [p for p in info.value.problems if p.startswith(f"{key}:")]
    assert hits and rule in hits[0], info.value.problems


@pytest.mark.parametrize("method", ["exact", "slewing", "standard"])
def test_invariant_rigid_only_methods_refuse_dissipation_naming_method_and_rule(method):
    with pytest.raises(ScenarioError) as info:
        load_scenario_text(BASE.replace('"dop853"', f'"{method}"') + "[dissipation]\nrate = 0.1\n")
    (problem,) = info.value.problems
    assert problem.startswith("dissipation.rate:") and f"'{method}'" in problem
    assert "rigid body" in problem and "dop853" in problem
    kwargs = dict(inertia_B=[10.0, 12.0, 15.0], omega0_B=[1.0, 0.02, 0.02], duration=1.0, step=0.1)
    with pytest.raises(MethodNotApplicable, match=f"method '{method}'"):
        pr.propagate(method=method, dissipation=0.1, **kwargs)


def test_invariant_propagate_keyword_rules():
    kwargs = dict(inertia_B=[10.0, 12.0, 15.0], omega0_B=[1.0, 0.02, 0.02], duration=1.0, step=0.1)
    with pytest.raises(ValueError, match=r"dissipation: must be >= 0"):
        pr.propagate(dissipation=-1e-3, **kwargs)
    with pytest.raises(ValueError, match=r"dissipation: must be finite"):
        pr.propagate(dissipation=float("nan"), **kwargs)
    with pytest.raises(MethodNotApplicable, match="torque-free"):
        pr.propagate(dissipation=1e-3, torque_B=[0.0, 0.1, 0.0], **kwargs)
    with pytest.raises(MethodNotApplicable, match="max_step"):
        pr.propagate(dissipation=1e-3, options={"max_step": 0.1}, **kwargs)
    for method in ("rk45", "scipy-rk45", "dop853"):
        traj = pr.propagate(method=method, dissipation=1e-3, **kwargs)
        assert isinstance(traj, DissipatedTrajectory) and traj.method == method
        assert traj.diagnostics["h_N_drift"] < 1e-9
