"""The scenario key ``[propagation] epoch``: time 0 of a run, an ISO 8601 UTC time tag.

Oracles: the CCSDS time-tag rules of ``propagation.io.aem.parse_epoch`` (504.0-B-2 6.8.9: the
canonical text names the same instant as the text given), Python's ``datetime`` for the
calendar, the IERS leap-second list (2016-12-31 had one, 2017-12-31 did not) and the TOML
datetime forms (naive = local, with ``Z`` or an offset).
"""

from __future__ import annotations

import datetime as dt

import pytest
from attitude_lab.propagation.io.aem import DEFAULT_EPOCH, parse_epoch
from attitude_lab.propagation.scenarios.scenario import (
    ScenarioError,
    load_scenario,
    load_scenario_text,
    preset_text,
)

BASE = preset_text("seed_torque_free")


def _with_epoch(value: str) -> str:
    """The seed scenario's TOML with ``epoch = VALUE`` (VALUE is raw TOML) in [propagation]."""
    assert BASE.count("[propagation]\n") == 1
    return BASE.replace("[propagation]\n", f"[propagation]\nepoch = {value}\n")


def test_invariant_default_epoch_and_toml_round_trip():
    s = load_scenario("seed_torque_free")
    assert s.epoch == DEFAULT_EPOCH == "2000-01-01T12:00:00"
    assert "epoch" not in s.to_toml()  # the default stays implicit
    assert load_scenario_text(s.to_toml()) == s


@pytest.mark.parametrize(
    ("toml_value", "canonical"),
    [
        ('"2024-03-01T10:20:30"', "2024-03-01T10:20:30"),
        ('"2024-03-01T10:20:30.125Z"', "2024-03-01T10:20:30.125"),
        ('"2024-061T10:20:30"', "2024-03-01T10:20:30"),  # day of year 61 of a leap year
        ('"2023-061T10:20:30"', "2023-03-02T10:20:30"),
        ('"2024-03-01T10:20:30.123456789012"', "2024-03-01T10:20:30.123456789012"),
        ("2024-03-01T10:20:30.5", "2024-03-01T10:20:30.5"),  # TOML local datetime = UTC
        ("2024-03-01T10:20:30Z", "2024-03-01T10:20:30"),  # TOML offset datetime in UTC
        ("2024-03-01T10:20:30+00:00", "2024-03-01T10:20:30"),
        ('"2016-12-31T23:59:60"', "2016-12-31T23:59:60"),  # a leap second (IERS)
    ],
)
def test_invariant_epoch_forms_give_the_same_instant_and_round_trip(toml_value, canonical):
    s = load_scenario_text(_with_epoch(toml_value))
    assert s.epoch == canonical
    given = toml_value.strip('"').removesuffix("+00:00")
    assert parse_epoch(s.epoch) == parse_epoch(given)  # the same instant, exactly
    again = load_scenario_text(s.to_toml())
    assert again == s and again.epoch == canonical


def test_invariant_replace_takes_a_datetime_and_validates():
    s = load_scenario("seed_torque_free")
    aware = dt.datetime(2024, 3, 1, 10, 20, 30, 250000, tzinfo=dt.UTC)
    assert s.replace(epoch=aware).epoch == "2024-03-01T10:20:30.25"
    assert s.replace(epoch=aware.replace(tzinfo=None)).epoch == "2024-03-01T10:20:30.25"
    assert s.replace(epoch="2024-03-01T10:20:30") != s
    with pytest.raises(ScenarioError) as err:
        s.replace(epoch="yesterday")
    assert err.value.problems[0].startswith("propagation.epoch: time 'yesterday'")


@pytest.mark.parametrize(
    ("toml_value", "message"),
    [
        ('"2024-02-30T00:00:00"', "propagation.epoch: time '2024-02-30T00:00:00': day is out"),
        ('"2024-03-01 10:20:30"', "propagation.epoch: time '2024-03-01 10:20:30' is not"),
        ('"2024-3-1T10:20:30"', "propagation.epoch: time '2024-3-1T10:20:30' is not"),
        ('"2024-03-01T24:00:00"', "propagation.epoch: time '2024-03-01T24:00:00': hour 24"),
        ('"2017-12-31T23:59:60"', "second 60 exists only at 23:59 of a UTC leap-second day"),
        ("2024-03-01T10:20:30+02:00", "propagation.epoch: must be in UTC (no offset, or Z)"),
        ("2024-03-01", "propagation.epoch: must be a date and a time of day in UTC"),
        ("10:20:30", "propagation.epoch: must be a date and a time of day in UTC"),
        ("12", "propagation.epoch: must be a UTC time YYYY-MM-DDThh:mm:ss[.d...], got int"),
    ],
)
def test_invalid_epoch_is_reported_with_its_key(toml_value, message):
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(_with_epoch(toml_value))
    problems = err.value.problems
    assert len(problems) == 1 and message in problems[0], problems
    assert problems[0].startswith("propagation.epoch: ")


def test_invalid_epoch_reported_together_with_the_other_problems():
    text = _with_epoch('"noon"').replace("duration = 1000.0", "duration = -1.0")
    assert text != _with_epoch('"noon"')
    with pytest.raises(ScenarioError) as err:
        load_scenario_text(text)
    keys = sorted(p.split(":")[0] for p in err.value.problems)
    assert keys == ["propagation.duration", "propagation.epoch"], err.value.problems
