"""Every number a lesson states is computed, and every claim it makes is checked (issue 20 sec. 1).

Oracles, named in each test:
* ``cross``: each placeholder's value (propagation.scenarios.lessons) against a computation
  independent of it: the definitions written out here from the preset's own TOML values, and
  the propagated run's zero crossings, slopes and angles (the period of ω_B, the flip spacing,
  the separatrix crossing of an independent scipy integration of the dissipative model).
* ``invariant``: the digit scan (a lesson states no literal number outside a small allow-list,
  each entry tied to the test that covers it), the qualitative claims (which axis is stable,
  which rate keeps its sign, the cone geometry, the sense of precession, the end state) on the
  propagated run, and the refusal of bad placeholders naming the lesson field.
"""

from __future__ import annotations

import functools
import math
import re
import tomllib

import numpy as np
import pytest
from attitude_lab.propagation.analysis.lesson_values import COMPUTE, filled_lesson, lesson_values
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from attitude_lab.propagation.scenarios.lessons import (
    NOT_DEFINED,
    PENDING,
    QUANTITIES,
    placeholders,
)
from attitude_lab.propagation.scenarios.scenario import (
    ScenarioError,
    list_presets,
    load_scenario,
    load_scenario_text,
    preset_text,
    propagate_scenario,
)
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

WITH_LESSON = [n for n, _ in list_presets() if load_scenario(n).lesson is not None]
_RUNS: dict[str, object] = {}


def _run(name):
    if name not in _RUNS:
        _RUNS[name] = propagate_scenario(load_scenario(name))
    return _RUNS[name]


def _parts(lesson):
    return {
        "title": lesson.title,
        "text": lesson.text,
        "question": lesson.question,
        "answer": lesson.answer,
    }


def _crossings(t, x):
    """Zero crossings of the sampled ``x(t)``, linearly interpolated."""
    k = np.flatnonzero(np.sign(x[1:]) != np.sign(x[:-1]))
    return t[k] + (t[k + 1] - t[k]) * x[k] / (x[k] - x[k + 1])


def _toml(name):
    return tomllib.loads(preset_text(name))


# ------------------------------------------------------------------------------------------
# Independent oracles of every placeholder
# ------------------------------------------------------------------------------------------


def _moments(name):
    doc = _toml(name)["body"]
    if "principal_moments" in doc:
        return np.sort(np.asarray(doc["principal_moments"], float))
    return np.linalg.eigvalsh(np.asarray(doc["inertia"], float))


def _diag_state(name):
    """Moments in the preset's own axes (all shipped lessons with rates are diagonal)."""
    doc = _toml(name)
    inertia = np.asarray(doc["body"]["principal_moments"], float)
    w = np.asarray(doc["initial"]["rates"], float)
    return inertia, w


def _sym(name):
    """``(I_s, I_t, w_s, w_t)`` of an axisymmetric preset (symmetry axis z, as the file says)."""
    i, w = _diag_state(name)
    assert i[0] == i[1] != i[2]
    return i[2], i[0], w[2], math.hypot(w[0], w[1])


def _h0(name):
    """The initial momentum: I w0, or under dissipation the h whose dissipative rate
    I^-1 h + lambda h x I^-1 h is the file's rate (scipy's root finder)."""
    doc = _toml(name)
    body = doc["body"]
    inertia = (
        np.diag(body["principal_moments"]) if "principal_moments" in body else
        np.asarray(body["inertia"], float)
    )  # fmt: skip
    w0 = np.asarray(doc["initial"]["rates"], float)
    lam = float(doc.get("dissipation", {}).get("rate", 0.0))
    if lam == 0.0:
        return inertia, inertia @ w0

    def residual(h):
        w = np.linalg.solve(inertia, h)
        return w + lam * np.cross(h, w) - w0

    h = least_squares(residual, inertia @ w0, xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    assert np.linalg.norm(residual(h)) < 1e-13
    return inertia, h


def _T_h(name):
    inertia, h = _h0(name)
    return 0.5 * float(h @ np.linalg.solve(inertia, h)), float(np.linalg.norm(h))


def _rate_period(name):
    """The period of ω_B from the run: every other zero crossing of a rate that changes sign."""
    traj = _run(name)
    i, w0 = _diag_state(name)
    k = 1 if len(set(i)) == 3 else 0  # the intermediate rate, or a transverse one
    z = _crossings(traj.t, traj.omega_B[:, k])
    assert z.size >= 3, name
    return float(np.mean(z[2:] - z[:-2]))


def _flip_period(name):
    traj = _run(name)
    z = _crossings(traj.t, traj.omega_B[:, 1])
    assert z.size >= 2, name
    return float(np.mean(np.diff(z)))


def _first_flip(name):
    traj = _run(name)
    return float(_crossings(traj.t, traj.omega_B[:, 1])[0])


def _growth(name):
    i, w = _diag_state(name)
    return abs(w[1]) * math.sqrt((i[1] - i[0]) * (i[2] - i[1]) / (i[0] * i[2]))


def _D(name):
    T, h = _T_h(name)
    return h * h / (2.0 * T)


def _s(name):
    m, d = _moments(name), _D(name)
    return (d - m[1]) / ((m[2] - m[1]) if d >= m[1] else (m[1] - m[0]))


def _nutation(name):
    i, w = _diag_state(name)
    if len(set(i)) == 3:  # triaxial: h from the axis circled (z if D > I2, else x)
        h = i * w
        k = 2 if _D(name) > i[1] else 0
        return math.degrees(math.atan2(np.linalg.norm(np.delete(h, k)), abs(h[k])))
    i_s, i_t, w_s, w_t = _sym(name)
    return math.degrees(math.atan2(i_t * w_t, i_s * w_s))  # tan θ = I_T w_T / (I_S w_S)


def _omega_axis(name):
    i_s, i_t, w_s, w_t = _sym(name)
    return math.degrees(math.atan2(w_t, w_s))


@functools.cache
def _dissipative_reference(name):
    """An independent integration of the double-bracket model (scipy DOP853, tight):
    h_B' = h_B x omega, omega = I^-1 h + lambda h x I^-1 h; dense output of h_B."""
    s = load_scenario(name)
    inertia = np.asarray(s.inertia_B)
    lam = float(_toml(name)["dissipation"]["rate"])

    def rhs(_t, h):
        w = np.linalg.solve(inertia, h)
        return np.cross(h, w + lam * np.cross(h, w))

    _, h0 = _h0(name)
    sol = solve_ivp(
        rhs, (0.0, s.duration), h0, method="DOP853", rtol=1e-10, atol=1e-12, dense_output=True
    )
    assert sol.success
    return s, inertia, sol


def _separatrix_crossing(name):
    s, inertia, sol = _dissipative_reference(name)
    t = np.linspace(0.0, s.duration, 40001)
    h = sol.sol(t).T
    T = 0.5 * np.sum(h * np.linalg.solve(inertia, h.T).T, -1)
    d = np.sum(h * h, -1) / (2.0 * T) - _moments(name)[1]
    return float(_crossings(t, d)[0])


def _settled(name):
    s, _, sol = _dissipative_reference(name)
    t = np.asarray(_run(name).t)  # the same sample times: "the first sample after which"
    h = sol.sol(t).T
    ang = np.degrees(np.arctan2(np.hypot(h[:, 0], h[:, 1]), np.abs(h[:, 2])))
    return float(t[np.flatnonzero(ang >= 1.0)[-1] + 1])


def _T_end(name):
    traj = _run(name)
    w = getattr(traj, "rigid_omega_B", traj.omega_B)[-1]
    return 0.5 * float(w @ np.asarray(load_scenario(name).inertia_B) @ w)


ORACLES = {
    "I1_kgm2": lambda n: _moments(n)[0],
    "I2_kgm2": lambda n: _moments(n)[1],
    "I3_kgm2": lambda n: _moments(n)[2],
    "inertia_ratio": lambda n: _moments(n)[2] / _moments(n)[0],
    "spin_rate_rad_s": lambda n: float(np.max(np.abs(_diag_state(n)[1]))),
    "nudge_rad_s": lambda n: float(np.linalg.norm(np.sort(np.abs(_diag_state(n)[1]))[:2])),
    "omega0_norm_rad_s": lambda n: float(np.linalg.norm(_diag_state(n)[1])),
    "rate_period_s": _rate_period,
    "flip_period_s": _flip_period,
    "first_flip_s": _first_flip,
    "growth_rate_per_s": _growth,
    "effective_inertia_kgm2": _D,
    "separatrix_distance": _s,
    "nutation_angle_deg": _nutation,
    "omega_axis_angle_deg": _omega_axis,
    "omega_h_angle_deg": lambda n: abs(_omega_axis(n) - _nutation(n)),
    "body_precession_rate_rad_s": lambda n: _sym(n)[2] * (_sym(n)[0] - _sym(n)[1]) / _sym(n)[1],
    "space_precession_rate_rad_s": lambda n: _T_h(n)[1] / _sym(n)[1],
    "relative_spin_rate_rad_s": lambda n: _sym(n)[2] * (_sym(n)[1] - _sym(n)[0]) / _sym(n)[1],
    "T0_J": lambda n: _T_h(n)[0],
    "h_Nms": lambda n: _T_h(n)[1],
    "T_major_J": lambda n: _T_h(n)[1] ** 2 / (2.0 * _moments(n)[2]),
    "dissipation_lambda": lambda n: float(_toml(n).get("dissipation", {}).get("rate", 0.0)),
    "duration_s": lambda n: float(_toml(n)["propagation"]["duration"]),
    "step_rate_Hz": lambda n: 1.0 / float(_toml(n)["propagation"]["step"]),
    "torque_x_Nm": lambda n: float(_toml(n)["torque"]["body"][0]),
    "torque_y_Nm": lambda n: float(_toml(n)["torque"]["body"][1]),
    "torque_z_Nm": lambda n: float(_toml(n)["torque"]["body"][2]),
    "cone_half_angle_deg": lambda n: float(_toml(n)["kinematics"]["epsilon_deg"]),
    "separatrix_crossing_s": _separatrix_crossing,
    "settled_time_s": _settled,
    "T_end_J": _T_end,
}


#: Relative tolerance of each oracle (closed forms: rounding; run measurements: their sampling).
TOLERANCE = {
    "rate_period_s": 1e-4,  # linear interpolation of crossings on a 0.02-0.05 s grid
    "flip_period_s": 1e-4,
    "first_flip_s": 1e-3,
    "separatrix_crossing_s": 2e-4,  # the app's 0.1 s samples, linearly interpolated
    "settled_time_s": 0.0,  # the same sample
}

USED = sorted(
    {(n, name) for n in WITH_LESSON for p in _parts(load_scenario(n).lesson).values()
     for name, _ in placeholders(p)}
)  # fmt: skip


def test_invariant_every_quantity_has_an_oracle_and_is_documented():
    assert set(ORACLES) == set(QUANTITIES) == set(COMPUTE)
    docs = open("docs/scenarios.md", encoding="utf-8").read()
    for name, q in QUANTITIES.items():
        assert f"`{name}`" in docs, name
        assert q.unit and q.definition


@pytest.mark.parametrize(("preset", "name"), USED, ids=[f"{p}-{n}" for p, n in USED])
def test_cross_placeholder_value_against_an_independent_computation(preset, name):
    s = load_scenario(preset)
    traj = _run(preset) if QUANTITIES[name].run else None
    value = lesson_values(s, traj)[name]
    expected = ORACLES[name](preset)
    assert math.isfinite(value), (preset, name)
    rel = TOLERANCE.get(name, 1e-9)
    assert value == pytest.approx(expected, rel=rel, abs=1e-12), (preset, name)


def test_cross_lesson_numbers_are_not_the_old_wrong_ones():
    """The values the issue measured: the rate periods 17.77 s and 26.66 s (not 8.9 / 13.3),
    the separatrix crossed at 103.6-103.7 s (not about 60 s), and the panel text says so."""
    major = filled_lesson(load_scenario("lesson_major_axis"))
    minor = filled_lesson(load_scenario("lesson_minor_axis"))
    assert "17.77 s" in major.answer and "26.66 s" in minor.answer
    s = load_scenario("lesson_explorer1")
    text = filled_lesson(s, _run("lesson_explorer1")).text
    assert re.search(r"separatrix at t = 103\.[67] s", text), text


# ------------------------------------------------------------------------------------------
# The digit scan
# ------------------------------------------------------------------------------------------

#: Literal text with digits a lesson may contain, each with the test that covers it.
ALLOWED = {
    r"kg m\^2": "a unit (kg m^2)",
    r"(?<![\w.])1/s\b": "a unit (1/s)",
    r"1/\(N m s\)": "a unit (λ's, 1/(N m s))",
    r"[<>] 0\b": (
        "the sign of the linearised restoring factor: test_lesson_presets.py::"
        "test_published_axis_spins_stable_unless_intermediate"
    ),
    r"\|h\|\^2/\(2T\)": "D's definition: test_cross_placeholder_value_..-effective_inertia_kgm2",
    r"\|h\|\^2/\(2D\)": "T at fixed |h|: test_invariant_explorer1_ends_at_the_energy_minimum",
    r"\|h\|\^2/\(2 I3\)": "T_major_J's definition: test_cross_placeholder_value_...-T_major_J",
    r"\|h × I⁻¹h\|\^2": "dT/dt: test_lesson_presets.py::test_invariant_explorer1_h_N_...",
    r"Explorer 1\b": "a satellite's name, not a quantity",
    r"in 1958\b": "Explorer 1's launch year, a date",
    r"Ratiu \(1996\)": "the citation of the double-bracket model",
    r"(?:sec|eq)\. \d+": "a section or equation of a cited paper",
    r"0\.09 deg from the exact motion at 1 kHz and 0\.011 deg at\s+10 kHz": (
        "test_cross_coning_drift_of_the_standard_method"
    ),
}
_NUMBER = re.compile(r"(?<![A-Za-z_\d])\d+(?:\.\d+)?")


def _literal_numbers(template):
    stripped = re.sub(r"\{[^{}]*\}", "", template.replace("{{", "").replace("}}", ""))
    for pattern in ALLOWED:
        stripped = re.sub(pattern, "", stripped)
    return _NUMBER.findall(stripped)


@pytest.mark.parametrize("preset", WITH_LESSON)
def test_invariant_lesson_states_no_literal_number(preset):
    lesson = load_scenario(preset).lesson
    for key, part in _parts(lesson).items():
        assert _literal_numbers(part) == [], f"{preset} lesson.{key}"


def test_invariant_digit_scan_catches_a_typed_number():
    assert _literal_numbers("the wobble period is about 8.9 s") == ["8.9"]
    assert _literal_numbers("crossed at about 60 s; I2 and h_N are names") == ["60"]
    assert _literal_numbers("period {rate_period_s:.1f} s") == []


@pytest.mark.parametrize("preset", WITH_LESSON)
def test_invariant_filled_lesson_shows_every_value(preset):
    s = load_scenario(preset)
    filled = filled_lesson(s, _run(preset))
    for key, part in _parts(filled).items():
        assert "{" not in part and "}" not in part, (preset, key)
        assert NOT_DEFINED not in part and PENDING not in part, (preset, key)
    values = lesson_values(s, _run(preset))
    assert any(placeholders(p) for p in _parts(s.lesson).values()), preset
    for key, part in _parts(s.lesson).items():
        for name, spec in placeholders(part):
            assert format(values[name], spec or ".4g") in _parts(filled)[key], (preset, name)


def test_invariant_run_quantity_before_the_run_is_pending():
    s = load_scenario("lesson_explorer1")
    assert PENDING in filled_lesson(s, None).text
    edited = s.replace(dissipation=0.0)  # no crossing: not defined, not a made-up number
    assert f"t = {NOT_DEFINED} s" in filled_lesson(edited, propagate_scenario(
        edited.replace(duration=20.0))).text  # fmt: skip


# ------------------------------------------------------------------------------------------
# Bad placeholders are refused when the file loads, naming the lesson field
# ------------------------------------------------------------------------------------------

BASE = """
[body]
principal_moments = [10.0, 12.0, 15.0]
[initial]
quaternion = [0.0, 0.0, 0.0, 1.0]
rates = [0.02, 0.02, 1.0]
[propagation]
method = "rk45"
duration = 10.0
step = 0.1
[lesson]
question = "q"
answer = "a"
"""


@pytest.mark.parametrize(
    ("text", "rule"),
    [
        ("{wobble_period_s:.1f}", "unknown placeholder {wobble_period_s:.1f}"),
        ("{rate_period_s.__class__}", "unknown placeholder"),
        ("{rate_period_s[0]}", "unknown placeholder"),
        ("{rate_period_s:>20}", "format must be"),
        ("{rate_period_s:.1f:x}", "format must be"),
        ("{rate_period_s!r}", "no conversion"),
        ("period {rate_period_s", "literal brace"),
        ("period }", "literal brace"),
        ("{}", "unknown placeholder {}"),
    ],
)
def test_invariant_bad_placeholder_refused_naming_the_field(text, rule):
    with pytest.raises(ScenarioError) as info:
        load_scenario_text(BASE + f"text = {text!r}\n".replace("'", '"'))
    hits = [p for p in info.value.problems if p.startswith("lesson.text:")]
    assert hits and rule in hits[0], info.value.problems


def test_invariant_user_scenario_uses_the_placeholders_and_literal_braces():
    s = load_scenario_text(
        BASE + 'text = "T = {rate_period_s:.2f} s, sigma {growth_rate_per_s:.1e} {{set}}"\n'
    )
    filled = filled_lesson(s)
    assert filled.text == "T = 17.77 s, sigma 4.0e-03 {set}"
    assert s.to_toml().count("{rate_period_s:.2f}") == 1  # the file keeps the template


# ------------------------------------------------------------------------------------------
# The qualitative claims, on the propagated runs
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("preset", "kept", "changing", "claim"),
    [
        ("lesson_major_axis", 2, (0, 1), "ωz never changes sign"),
        ("lesson_minor_axis", 0, (1, 2), "ωx never changes sign"),
        ("dzhanibekov", 2, (0, 1), "ωz never\nchanges sign"),
        ("lesson_separatrix_major_side", 2, (0, 1), "ωz never changes sign"),
        ("lesson_separatrix_minor_side", 0, (1, 2), "ωx keeps its sign"),
    ],
)
def test_invariant_which_rate_keeps_its_sign(preset, kept, changing, claim):
    answer = load_scenario(preset).lesson.answer
    assert claim in answer.replace("**", ""), preset  # the lesson says it ...
    w = _run(preset).omega_B  # ... and the run does it
    assert np.all(np.sign(w[:, kept]) == np.sign(w[0, kept])), preset
    for k in changing:
        assert np.any(np.sign(w[:, k]) != np.sign(w[0, k])), (preset, k)


@pytest.mark.parametrize("preset", ["lesson_major_axis", "lesson_minor_axis"])
def test_invariant_sign_changes_are_twice_per_rate_period(preset):
    """The lessons' point: the spacing of sign changes is half the period of ω_B."""
    answer = load_scenario(preset).lesson.answer
    assert "{rate_period_s" in answer and "{flip_period_s" in answer and "half" in answer
    traj = _run(preset)
    period = lesson_values(load_scenario(preset))["rate_period_s"]
    np.testing.assert_allclose(
        traj.omega_B[traj.t + period <= traj.t[-1]][::1][:1],
        traj.omega_B[np.searchsorted(traj.t, period) : np.searchsorted(traj.t, period) + 1],
        atol=2e-4,
    )
    for k in range(3):
        z = _crossings(traj.t, traj.omega_B[:, k])
        if z.size >= 3:
            assert np.mean(np.diff(z)) == pytest.approx(period / 2.0, rel=1e-3)


def test_invariant_major_axis_h_stays_near_z():
    assert "{nutation_angle_deg" in load_scenario("lesson_major_axis").lesson.answer
    traj = _run("lesson_major_axis")
    h = traj.h_B
    ang = np.degrees(np.arctan2(np.hypot(h[:, 0], h[:, 1]), h[:, 2]))
    start = lesson_values(load_scenario("lesson_major_axis"))["nutation_angle_deg"]
    assert ang[0] == pytest.approx(start, rel=1e-9) and ang.max() < 2.0 * start


@pytest.mark.parametrize("preset", ["lesson_intermediate_axis", "dzhanibekov"])
def test_invariant_intermediate_spin_grows_at_sigma_and_swings_to_minus(preset):
    assert "{growth_rate_per_s" in load_scenario(preset).lesson.answer
    traj = _run(preset)
    v = lesson_values(load_scenario(preset))
    sigma, spin = v["growth_rate_per_s"], v["spin_rate_rad_s"]
    w = traj.omega_B
    off = np.hypot(w[:, 0], w[:, 2])
    # Early growth while the perturbation is small: from 2/σ to 3/σ (e^{-σt} has died out).
    sel = (traj.t >= 2.0 / sigma) & (traj.t <= 3.0 / sigma)
    slope = np.polyfit(traj.t[sel], np.log(off[sel]), 1)[0]
    assert slope == pytest.approx(sigma, rel=0.05)
    assert w[:, 1].min() < -0.9 * spin and w[0, 1] > 0.9 * spin
    drift = np.linalg.norm(traj.h_N - traj.h_N[0], axis=-1).max() / np.linalg.norm(traj.h_N[0])
    assert drift < 1e-6  # h_N does not move
    assert np.ptp(traj.T) < 1e-6 * traj.T[0]


def test_invariant_dzhanibekov_smaller_nudge_delays_the_flip_logarithmically():
    s = load_scenario("dzhanibekov")
    assert "logarithmically" in s.lesson.answer and "{first_flip_s" in s.lesson.answer
    v = lesson_values(s)
    w = np.asarray(s.omega0_B)
    half = s.replace(omega0_B=np.array([w[0] / 2.0, w[1], w[2] / 2.0]))
    delay = lesson_values(half)["first_flip_s"] - v["first_flip_s"]
    assert delay == pytest.approx(math.log(2.0) / v["growth_rate_per_s"], rel=0.02)
    run = propagate_scenario(half)
    assert _crossings(run.t, run.omega_B[:, 1])[0] == pytest.approx(
        lesson_values(half)["first_flip_s"], rel=1e-3
    )


def _symmetric_geometry(preset):
    """Per sample: angle(ω, e_s), angle(ω, h), angle(h, e_s) [deg], and the Euler rates
    dψ/dt (symmetry axis about h_N) and dφ/dt (body about its axis relative to the node
    line), measured from the run's attitude."""
    traj = _run(preset)
    C = traj.dcm_BN  # v_B = C v_N: body axis k in inertial components is C[:, k, :]
    np.testing.assert_allclose(np.einsum("nij,ni->nj", C, traj.h_B), traj.h_N, atol=1e-9)
    w, h = traj.omega_B, traj.h_B

    def ang(a, b):
        return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, -1)))

    e_s = np.array([0.0, 0.0, 1.0])
    geometry = ang(w, e_s[None]), ang(w, h), ang(h, e_s[None])
    n = traj.h_N[0] / np.linalg.norm(traj.h_N[0])
    axis_N, x_N = C[:, 2, :], C[:, 0, :]
    ref = np.cross(n, [1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.cross(n, [0.0, 1.0, 0.0])
    ref /= np.linalg.norm(ref)
    psi = np.unwrap(np.arctan2(np.cross(ref, axis_N) @ n, axis_N @ ref))
    node = np.cross(n, axis_N)
    node /= np.linalg.norm(node, axis=-1, keepdims=True)
    phi = np.unwrap(np.arctan2(np.sum(np.cross(node, x_N) * axis_N, -1), np.sum(node * x_N, -1)))
    # In the body: the turn of ω_B about +z.
    big_omega = np.unwrap(np.arctan2(w[:, 1], w[:, 0]))
    slope = [np.polyfit(traj.t, x, 1)[0] for x in (psi, phi, big_omega)]
    return geometry, slope


@pytest.mark.parametrize("preset", ["lesson_prolate", "lesson_oblate"])
def test_invariant_cones_and_sense_of_precession_from_the_run(preset):
    (body, space, nut), (psi_dot, phi_dot, omega_dot) = _symmetric_geometry(preset)
    h_N = _run(preset).h_N  # the space cone's axis is fixed in space
    assert np.linalg.norm(h_N - h_N[0], axis=-1).max() < 1e-9 * np.linalg.norm(h_N[0])
    v = lesson_values(load_scenario(preset))
    # Both cones keep their half-angles: the body cone about z, the space cone about h_N.
    for series, name in ((body, "omega_axis_angle_deg"), (space, "omega_h_angle_deg")):
        assert np.ptp(series) < 1e-6 and series[0] == pytest.approx(v[name], rel=1e-9)
    if preset == "lesson_prolate":  # ω between z and h: the cones touch outside
        np.testing.assert_allclose(body + space, nut, atol=1e-9)
        assert psi_dot * phi_dot > 0.0 and omega_dot < 0.0  # direct; Ω against the spin
    else:  # h between z and ω: the body cone surrounds the space cone
        np.testing.assert_allclose(body - space, nut, atol=1e-9)
        assert psi_dot * phi_dot < 0.0 and omega_dot > 0.0  # retrograde; Ω with the spin
    assert psi_dot == pytest.approx(v["space_precession_rate_rad_s"], rel=1e-6)
    assert phi_dot == pytest.approx(v["relative_spin_rate_rad_s"], rel=1e-6)
    assert omega_dot == pytest.approx(v["body_precession_rate_rad_s"], rel=1e-6)
    lesson = load_scenario(preset).lesson
    word = "outside" if preset == "lesson_prolate" else "surrounds"
    sense = "direct" if preset == "lesson_prolate" else "retrograde"
    assert word in lesson.answer and sense in lesson.answer
    assert "space cone rolls" not in lesson.answer + lesson.text  # the space cone is fixed


def test_invariant_explorer1_ends_at_the_energy_minimum():
    s = load_scenario("lesson_explorer1")
    traj = _run("lesson_explorer1")
    v = lesson_values(s, traj)
    assert v["T_end_J"] == pytest.approx(v["T_major_J"], rel=1e-4)  # |h|^2/(2 I3)
    D = traj.h_norm**2 / (2.0 * traj.T)  # T = |h|^2/(2D): D rises to I3 as T falls
    assert D[-1] == pytest.approx(v["I3_kgm2"], rel=1e-4) and D[0] < v["I2_kgm2"]
    lesson = s.lesson
    text = lesson.text + lesson.answer
    assert "Vincenzi" not in text and "Bloch, Krishnaprasad, Marsden and Ratiu" in text
    assert "phenomenological" in text and "{inertia_ratio" in lesson.text


def test_invariant_lambda_names_only_the_dissipation():
    for name in WITH_LESSON:
        s = load_scenario(name)
        text = "".join(_parts(s.lesson).values())
        if "λ" in text:
            assert s.dissipation > 0.0, f"{name}: λ is the dissipation coefficient only"


def test_invariant_constant_torque_claims():
    lesson = load_scenario("lesson_constant_torque").lesson
    assert "{torque_y_Nm" in lesson.text and "{T_end_J" in lesson.answer
    traj = _run("lesson_constant_torque")
    assert traj.T[-1] > traj.T[0] and traj.h_norm[-1] > traj.h_norm[0]
    assert np.linalg.norm(traj.h_N[-1] - traj.h_N[0]) > 0.1 * np.linalg.norm(traj.h_N[0])
    dh = np.abs(traj.h_B[-1] - traj.h_B[0])
    assert dh[1] > dh[0] and dh[1] > dh[2]  # h_B grows mostly along y


@pytest.mark.slow  # a 200 000-step run at 10 kHz
def test_cross_coning_drift_of_the_standard_method():
    """The two figures the coning answer quotes, from the runs they describe."""
    s = load_scenario("lesson_coning")
    quoted_text = r"0\.09 deg from the exact motion at 1 kHz and 0\.011 deg at\s+10 kHz"
    assert quoted_text in ALLOWED and re.search(quoted_text, s.lesson.answer)
    for step, quoted in ((1e-3, 0.09), (1e-4, 0.011)):
        std = propagate_scenario(s.replace(method="standard", step=step))
        ref = propagate_scenario(s.replace(step=step))
        drift = math.degrees(float(rotation_angle_between(std.q[-1], ref.q[-1])))
        assert drift == pytest.approx(quoted, rel=0.05), step


@pytest.mark.parametrize(
    ("preset", "k"), [("lesson_separatrix_major_side", 2), ("lesson_separatrix_minor_side", 0)]
)
def test_invariant_period_grows_logarithmically_towards_the_separatrix(preset, k):
    """The separatrix answers' claim: shrinking the nudge tenfold, again and again, adds the
    same time to the flip period each time (the period grows like ln(1/|s|)), measured on
    propagated runs (the spacing of ω2's zero crossings)."""
    assert "logarithmically" in load_scenario("lesson_separatrix_major_side").lesson.answer
    s = load_scenario(preset)
    w = np.asarray(s.omega0_B)
    periods, distances = [], []
    for scale in (1.0, 0.1, 0.01):
        nudged = w.copy()
        nudged[k] *= scale
        run_s = s.replace(omega0_B=nudged, duration=400.0)
        run = propagate_scenario(run_s)
        z = _crossings(run.t, run.omega_B[:, 1])
        periods.append(float(np.mean(np.diff(z))))
        distances.append(abs(lesson_values(run_s, names=["separatrix_distance"])[
            "separatrix_distance"]))  # fmt: skip
    step1, step2 = periods[1] - periods[0], periods[2] - periods[1]
    assert distances[1] == pytest.approx(distances[0] / 100.0, rel=0.02)  # s ~ nudge^2
    assert step1 > 0.0 and step2 == pytest.approx(step1, rel=0.05)
