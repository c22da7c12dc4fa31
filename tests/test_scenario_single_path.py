"""Scenario values are validated once, at the boundary (issue 8): invariants of the one path.

The loader (``propagation.scenarios.scenario._parse``) checks only a file's structure and hands
every
value to ``_validate_fields``, the validator the public ``Scenario`` constructor runs; it then
builds the Scenario from the checked values without checking them again. These tests count
the checks while a file loads and check that each bad value is reported exactly once.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Callable
from typing import Any

import pytest
from attitude_lab.propagation.scenarios import scenario as scenarios
from attitude_lab.propagation.scenarios.scenario import (
    InitialAttitude,
    Scenario,
    ScenarioError,
    list_presets,
    load_scenario,
    load_scenario_text,
    preset_text,
)

SEED = preset_text("seed_torque_free")

# A file that exercises the converting keys: principal moments with principal axes, an Euler
# attitude with a sensor frame, rates in deg/s, a torque.
CONVERTING = """
name = "converting"
[body]
principal_moments = [100.0, 150.0, 200.0]
principal_axes_euler_deg = [10.0, 20.0, 30.0]
principal_axes_sequence = "321"
[initial]
euler_deg = [5.0, -80.0, 170.0]
euler_sequence = "321"
sensor_to_body = [[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]]
rates_deg_s = [1.0, 2.0, -3.0]
[torque]
body = [0.0, 0.01, 0.0]
[propagation]
method = "rk45"
duration = 10.0
step = 0.5
rtol = 1e-10
atol = 1e-10
"""


def _count(monkeypatch: pytest.MonkeyPatch, owner: Any, name: str, calls: Counter) -> None:
    original: Callable[..., Any] = getattr(owner, name)

    def counted(*args: Any, **kwargs: Any) -> Any:
        calls[name] += 1
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, counted)


@pytest.mark.parametrize("text", [SEED, CONVERTING], ids=["seed", "converting keys"])
def test_invariant_loading_a_file_runs_each_check_once(monkeypatch, text):
    calls: Counter = Counter()
    _count(monkeypatch, scenarios, "_validate_fields", calls)  # the whole validator
    _count(monkeypatch, scenarios, "validate_inertia", calls)  # the inertia's rules
    _count(monkeypatch, InitialAttitude, "check", calls)  # the attitude's rules
    _count(monkeypatch, scenarios, "_check_run", calls)  # the [propagation] values
    _count(monkeypatch, scenarios, "_check_epoch", calls)
    _count(monkeypatch, scenarios, "magnitude_problems", calls)
    s = load_scenario_text(text)
    assert isinstance(s, Scenario)
    assert dict(calls) == {
        "_validate_fields": 1,
        "validate_inertia": 1,
        "check": 1,
        "_check_run": 1,
        "_check_epoch": 1,
        "magnitude_problems": 1,
    }


def test_invariant_public_constructor_runs_the_validator_once(monkeypatch):
    s = load_scenario("seed_torque_free")
    calls: Counter = Counter()
    _count(monkeypatch, scenarios, "_validate_fields", calls)
    Scenario(**{f.name: getattr(s, f.name) for f in dataclasses.fields(s)})
    assert calls["_validate_fields"] == 1


@pytest.mark.parametrize("name", [n for n, _ in list_presets()])
def test_invariant_loaded_scenario_equals_the_constructors(name):
    # The loader's construction path (no second check) builds what the public constructor
    # builds from the same fields.
    s = load_scenario(name)
    again = Scenario(**{f.name: getattr(s, f.name) for f in dataclasses.fields(s)})
    assert again == s
    for f in dataclasses.fields(s):
        assert type(getattr(again, f.name)) is type(getattr(s, f.name)), f.name


def _replace(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new, 1)


# (case, file text, the key and rule of the one expected problem)
ONCE = [
    (
        "triangle inequality, principal axes",
        _replace(CONVERTING, "[100.0, 150.0, 200.0]", "[10.0, 15.0, 200.0]"),
        "body.principal_moments: violates the triangle inequality",
    ),
    (
        "negative moment",
        _replace(CONVERTING, "[100.0, 150.0, 200.0]", "[100.0, -150.0, 200.0]"),
        "body.principal_moments: must be positive definite",
    ),
    (
        "moments not numbers",
        _replace(CONVERTING, "[100.0, 150.0, 200.0]", '"big"'),
        "body.principal_moments: must be a list of 3 numbers",
    ),
    (
        "moments of two",
        _replace(CONVERTING, "[100.0, 150.0, 200.0]", "[100.0, 150.0]"),
        "body.principal_moments: must be a list of 3 numbers, got shape (2,)",
    ),
    (
        "inertia asymmetric",
        _replace(SEED, "[1200.0, -25.0, -40.0]", "[1200.0, -20.0, -40.0]"),
        "body.inertia: must be symmetric",
    ),
    (
        "sensor frame not a rotation",
        _replace(CONVERTING, "[[0.0, 0.0, -1.0],", "[[0.0, 0.0, -2.0],"),
        "initial.sensor_to_body: is not orthonormal",
    ),
    (
        "sensor frame of strings",
        _replace(CONVERTING, "[[0.0, 0.0, -1.0],", '[["a", 0.0, -1.0],'),
        "initial.sensor_to_body: must be a 3x3 matrix",
    ),
    (
        "euler angles with a boolean",
        _replace(CONVERTING, "[5.0, -80.0, 170.0]", "[true, -80.0, 170.0]"),
        "initial.euler_deg: must be a list of 3 numbers",
    ),
    (
        "euler sequence",
        _replace(CONVERTING, 'euler_sequence = "321"', 'euler_sequence = "322"'),
        "initial.euler_sequence: unknown Euler sequence '322'",
    ),
    (
        "rates in deg/s not finite",
        _replace(CONVERTING, "[1.0, 2.0, -3.0]", "[1.0, inf, -3.0]"),
        "initial.rates_deg_s: must be finite numbers, got [1.0, inf, -3.0]",
    ),
    (
        "rates in deg/s of two",
        _replace(CONVERTING, "[1.0, 2.0, -3.0]", "[1.0, 2.0]"),
        "initial.rates_deg_s: must be a list of 3 numbers, got shape (2,): [1.0, 2.0]",
    ),
    ("torque string", _replace(CONVERTING, "[0.0, 0.01, 0.0]", '"none"'), "torque.body: must be"),
    (
        "quaternion norm",
        _replace(SEED, "quaternion = [-0.02085965,", "quaternion = [-0.5,"),
        "initial.quaternion: must be a unit quaternion",
    ),
    (
        "zero duration",
        _replace(CONVERTING, "duration = 10.0", "duration = 0.0"),
        "propagation.duration: must be > 0",
    ),
    (
        "negative dissipation",
        CONVERTING.replace('method = "rk45"', 'method = "dop853"') + "[dissipation]\nrate = -1.0\n",
        "dissipation.rate: must be >= 0",
    ),
]


@pytest.mark.parametrize("text, expected", [c[1:] for c in ONCE], ids=[c[0] for c in ONCE])
def test_invariant_bad_value_reported_exactly_once(text, expected):
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(text)
    problems = err.value.problems
    assert len(problems) == len(set(problems)), problems
    key = expected.split(":")[0]
    mine = [p for p in problems if p.startswith(key + ":")]
    assert len(mine) == 1, problems
    assert mine[0].startswith(expected), problems


def test_invariant_structural_problem_is_not_reported_again_as_a_value():
    # Both rates keys: the loader says so once, and the validator neither checks the rates
    # nor calls them missing.
    text = _replace(
        CONVERTING,
        "rates_deg_s = [1.0, 2.0, -3.0]",
        "rates_deg_s = [1.0, 2.0, -3.0]\nrates = [0.1, 0.2, 0.3]",
    )
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(text)
    assert err.value.problems == [
        "initial: give initial.rates (rad/s) or initial.rates_deg_s, not both"
    ]


def test_invariant_initial_attitude_refuses_non_numbers_naming_the_key():
    with pytest.raises(ScenarioError) as err:
        InitialAttitude("quaternion", ["a", 0.0, 0.0, 1.0])  # a list, as TOML gives it
    assert err.value.problems == [
        "initial.quaternion: must be a list of 4 numbers, got a list ['a', 0.0, 0.0, 1.0]"
    ]
    with pytest.raises(ScenarioError, match=r"initial\.sensor_to_body: must be a 3x3 matrix"):
        InitialAttitude("quaternion", (0.0, 0.0, 0.0, 1.0), sensor_to_body=5.0)
