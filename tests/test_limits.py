"""Work limits, cancellation and the work estimate (issue 7, section 1, library side).

Oracles: the integrators' own step counters (the estimate is checked against real runs); an
uninterrupted kernel run (the chunked kernel must reproduce it bit for bit); threads and a
wall-clock bound the issue demands (cancel within 100 ms, asserted with margin: tests/bounds.py).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
from attitude_lab.propagation import dispatch, propagate
from attitude_lab.propagation.core.limits import (
    ADVICE,
    DEFAULT_MAX_STEPS,
    DEFAULT_MAX_STEPS_PYTHON,
    PropagationCancelled,
    WorkEstimate,
    WorkLimitExceeded,
)
from attitude_lab.propagation.dispatch import estimate_work, run_problem
from attitude_lab.propagation.methods import rk45 as rk45_module
from attitude_lab.propagation.methods.base import Problem, time_grid
from attitude_lab.propagation.scenarios.rate_profiles import ConingProfile, propagate_prescribed
from attitude_lab.propagation.scenarios.scenario import (
    estimate_scenario_work,
    list_presets,
    load_scenario,
    propagate_scenario,
)
from bounds import CANCEL_S, REFUSED_AT_ONCE_S
from cancel_cases import cancel_during, heavy_calls
from oracles import SEED_INERTIA, SEED_OMEGA0

INERTIA = SEED_INERTIA
OMEGA0 = SEED_OMEGA0
DEG = math.pi / 180.0


def _seed(**kwargs):
    args = dict(inertia_B=INERTIA, omega0_B=OMEGA0, duration=1000.0, step=0.1)
    args.update(kwargs)
    return propagate(**args)


# --------------------------------------------------------------------------------------------
# Work limits
# --------------------------------------------------------------------------------------------


def test_limit_rates_1e9_deg_s_refused_with_message():
    with pytest.raises(WorkLimitExceeded) as err:
        _seed(omega0_B=[0.0, 1e9 * DEG, 0.0], max_steps=100_000)
    msg = str(err.value)
    assert msg.startswith("rk45: work limit exceeded: max_steps = 100000 (")
    assert msg.endswith(ADVICE)
    assert isinstance(err.value, ValueError)


def test_limit_torque_1e12_refused_with_message():
    with pytest.raises(WorkLimitExceeded) as err:
        _seed(torque_B=[0.0, 1e12, 0.0], max_steps=100_000)
    assert "max_steps = 100000" in str(err.value) and ADVICE in str(err.value)


def test_default_limit_refuses_hopeless_run_at_once():
    # 1e9 deg/s for 1000 s: ~1e12 steps; refused from the estimate, before any stepping.
    start = time.perf_counter()
    with pytest.raises(WorkLimitExceeded) as err:
        _seed(omega0_B=[0.0, 1e9 * DEG, 0.0])
    assert f"max_steps = {DEFAULT_MAX_STEPS}" in str(err.value)
    assert "estimated" in str(err.value)
    assert time.perf_counter() - start < REFUSED_AT_ONCE_S  # it did not run the 1e12 steps


def test_kernel_limit_names_steps_and_time():
    # Seed case: ~25 000 steps; the estimate (within 50x) lets it start, the kernel stops it.
    with pytest.raises(WorkLimitExceeded) as err:
        _seed(max_steps=1000)
    msg = str(err.value)
    assert msg.startswith("rk45: work limit exceeded: max_steps = 1000 (1000 steps reached at t = ")
    assert msg.endswith(ADVICE)


@pytest.mark.parametrize(
    ("kwargs", "prefix"),
    [
        (dict(method="scipy-rk45", duration=100.0), "scipy-rk45: work limit exceeded"),
        (
            dict(torque_B=lambda t, q, w: np.array([0.0, 0.5, 0.05]), duration=100.0),
            "rk45 (callable torque): work limit exceeded",
        ),
        (dict(method="exact"), "exact: work limit exceeded"),
        (dict(method="standard"), "standard: work limit exceeded"),
    ],
)
def test_limit_every_method(kwargs, prefix):
    # 500: below the run's real work, but not so far below that the estimate refuses it first.
    with pytest.raises(WorkLimitExceeded) as err:
        _seed(max_steps=500, **kwargs)
    assert str(err.value).startswith(prefix + ": max_steps = 500 (")
    assert str(err.value).endswith(ADVICE)


def test_limit_prescribed_kinematics():
    profile = ConingProfile(epsilon=0.3, w=(2.0, 0.0, 0.0, 0.0))
    with pytest.raises(WorkLimitExceeded) as err:
        propagate_prescribed(
            profile, t=time_grid(duration=100.0, step=0.1), inertia_B=[1, 1, 1], method="rk45",
            max_steps=20,
        )  # fmt: skip
    assert str(err.value).startswith("rk45: work limit exceeded: max_steps = 20 (")


@pytest.mark.parametrize("bad", [0, -3, 1.5, "10", True, float("inf")])
def test_max_steps_validated(bad):
    with pytest.raises(ValueError, match="max_steps must be a positive whole number"):
        _seed(duration=1.0, max_steps=bad)


# --------------------------------------------------------------------------------------------
# Cancellation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(heavy_calls()))
def test_cancel_from_another_thread_stops_quickly(name):
    run = cancel_during(heavy_calls()[name], delay=0.3)
    assert run.alive_when_set, f"{name}: the compute is not heavy enough for this test"
    assert run.finished
    assert isinstance(run.error, PropagationCancelled)
    assert run.result is None  # nothing partial comes back
    assert run.latency_s is not None
    assert run.latency_s < CANCEL_S  # issue 7: within 100 ms (benchmarks measure it)


def test_cancel_before_start_and_through_scenario():
    token = threading.Event()
    token.set()
    with pytest.raises(PropagationCancelled):
        propagate_scenario(load_scenario("seed_torque_free"), cancel=token)
    with pytest.raises(PropagationCancelled):
        propagate_scenario(load_scenario("pure_coning"), cancel=token)


# --------------------------------------------------------------------------------------------
# The chunked kernel is the same computation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("omega", "torque", "step"),
    [(OMEGA0, None, 0.1), (OMEGA0, [0.0, 0.5, 0.05], 0.1), ([0.0, 0.0, 0.0], None, 0.001)],
)
def test_chunked_kernel_bit_identical_to_one_pass(monkeypatch, omega, torque, step):
    t = time_grid(duration=200.0, step=step)
    problem = Problem(t, np.array([0.0, 0.0, 0.0, 1.0]), np.array(omega, float), INERTIA, None)
    if torque is not None:
        problem = Problem(t, problem.q0, problem.omega0_B, INERTIA, np.array(torque))
    monkeypatch.setattr(rk45_module, "CHUNK_WORK", 7)  # resume inside steps and samples
    chunked = rk45_module.run(problem)
    out = np.empty((t.shape[0], 7))
    inv = np.linalg.inv(INERTIA)
    m = np.zeros(3) if torque is None else np.array(torque, float)
    y0 = np.concatenate([problem.q0, problem.omega0_B])
    status, n_steps, _, n_fev = rk45_module._dopri45(
        t, y0, INERTIA, inv, m, chunked.extra["rtol"], chunked.extra["atol"], np.inf, 0.0, out
    )
    assert status == 0 and n_steps == chunked.n_steps and n_fev == chunked.n_fev
    np.testing.assert_array_equal(chunked.q, out[:, :4])
    np.testing.assert_array_equal(chunked.omega_B, out[:, 4:])


# --------------------------------------------------------------------------------------------
# Estimate against real step counts
# --------------------------------------------------------------------------------------------

_WILD = {
    "seed": dict(omega=OMEGA0, torque=None, duration=1000.0, tol=None),
    "seed torque": dict(omega=OMEGA0, torque=[0.0, 0.5, 0.05], duration=1000.0, tol=None),
    "loose": dict(omega=OMEGA0, torque=None, duration=1000.0, tol=1e-6),
    "fast 1e3 rad/s": dict(omega=[300.0, 1000.0, -200.0], torque=None, duration=10.0, tol=1e-10),
    "torque 1e4": dict(omega=OMEGA0, torque=[1e3, 1e4, 3e3], duration=100.0, tol=1e-10),
    "at rest": dict(omega=[0.0, 0.0, 0.0], torque=None, duration=1000.0, tol=None),
    "spin-up": dict(omega=[0.0, 0.0, 0.0], torque=[1.0, 0.0, 0.0], duration=1000.0, tol=None),
}


@pytest.mark.parametrize("name", list(_WILD))
def test_estimate_within_factor_of_actual_steps(name):
    c = _WILD[name]
    t = time_grid(duration=c["duration"], step=c["duration"] / 1000.0)
    torque = None if c["torque"] is None else np.array(c["torque"], float)
    problem = Problem(
        t, np.array([0.0, 0.0, 0.0, 1.0]), np.array(c["omega"], float), INERTIA, torque
    )
    tol = {} if c["tol"] is None else dict(rtol=c["tol"], atol=c["tol"])
    result = rk45_module.run(problem, max_steps=10**9, **tol)
    actual = result.n_steps + result.extra["n_rejected"]
    est = estimate_work(
        inertia_B=INERTIA, omega0_B=c["omega"], torque_B=c["torque"], duration=c["duration"],
        step=c["duration"] / 1000.0, rtol=c["tol"], atol=c["tol"],
    )  # fmt: skip
    assert isinstance(est, WorkEstimate)
    assert est.steps >= actual / 3.0  # never under-estimates by more than 3x
    assert est.steps <= 40.0 * max(actual, 10)  # and stays useful
    assert est.samples == 1002


@pytest.mark.parametrize("name", [n for n, _ in list_presets()])
def test_estimate_presets(name):
    scenario = load_scenario(name)
    est = estimate_scenario_work(scenario)
    traj = propagate_scenario(scenario)
    actual = traj.diagnostics["n_steps"]  # accepted steps (rk45 presets: no rejections)
    assert actual / 3.0 <= est.steps <= 40.0 * actual
    assert 0.0 < est.seconds < 5.0 and est.detail


def test_estimate_wild_inputs_never_raise():
    for kwargs in (
        dict(omega0_B=[1e300, 1e300, 1e300]),
        dict(omega0_B=[0.0, 0.0, 0.0], torque_B=[1e300, 0.0, 0.0]),
        dict(omega0_B=[float("nan"), 0.0, 0.0]),
        dict(omega0_B=OMEGA0, duration=1e308, step=5e-324),
    ):
        args = dict(inertia_B=INERTIA, duration=1000.0, step=0.1)
        args.update(kwargs)
        for method in ("rk45", "scipy-rk45", "exact", "standard", "slewing"):
            est = estimate_work(method=method, **args)
            assert est.steps >= 0.0 and est.seconds >= 0.0
    huge = estimate_work(inertia_B=INERTIA, omega0_B=[1e300] * 3, duration=1e10, step=1e9)
    assert math.isinf(huge.steps) and math.isinf(huge.seconds)


# --------------------------------------------------------------------------------------------
# An estimate computed once is passed along (issue 18, section 3)
# --------------------------------------------------------------------------------------------


def _counting_estimator(monkeypatch):
    calls = []
    real = dispatch.estimate_work

    def counted(**kwargs):
        calls.append(kwargs["method"])
        return real(**kwargs)

    monkeypatch.setattr(dispatch, "estimate_work", counted)
    return calls


def test_invariant_given_estimate_is_used_not_recomputed(monkeypatch):
    calls = _counting_estimator(monkeypatch)
    args = dict(inertia_B=INERTIA, omega0_B=OMEGA0, duration=10.0, step=0.1)
    propagate(**args)
    assert calls == ["rk45"]  # computed once by the dispatcher's refusal check
    est = estimate_work(**args)  # the caller's own (not counted: the unpatched name)
    traj = propagate(**args, estimate=est)
    assert calls == ["rk45"] and traj.t.shape == (101,)
    problem = Problem(time_grid(duration=10.0, step=0.1), np.array([0.0, 0, 0, 1]), OMEGA0, INERTIA)
    run_problem(problem, method="scipy-rk45", estimate=est)
    assert calls == ["rk45"]


def test_invariant_given_estimate_over_budget_is_refused_before_starting(monkeypatch):
    calls = _counting_estimator(monkeypatch)
    args = dict(inertia_B=INERTIA, omega0_B=OMEGA0, duration=10.0, step=0.1)
    # Oracle: the estimate handed in itself; the run it describes would be a trivial one.
    hopeless = WorkEstimate(steps=1e12, samples=101, seconds=1e6, detail="given")
    with pytest.raises(WorkLimitExceeded, match=r"estimated ~1e\+12 steps before starting"):
        propagate(**args, estimate=hopeless)
    limited = WorkEstimate(
        steps=1e8, samples=101, seconds=1.0, detail="given",
        default_max_steps=DEFAULT_MAX_STEPS_PYTHON,
    )  # fmt: skip
    with pytest.raises(WorkLimitExceeded, match="max_steps = 200000 "):
        propagate(**args, method="scipy-rk45", estimate=limited)
    # 1e8 steps are within 50x of the compiled default limit: rk45 starts (and finishes).
    assert propagate(**args, estimate=WorkEstimate(1e8, 101, 1.0, "given")).t[-1] == 10.0
    assert calls == []


def test_invariant_scenario_passes_its_estimate_along(monkeypatch):
    calls = _counting_estimator(monkeypatch)
    scenario = load_scenario("seed_torque_free").replace(duration=10.0)
    est = estimate_scenario_work(scenario)
    propagate_scenario(scenario, estimate=est)
    assert calls == []
    propagate_scenario(scenario)
    assert calls == ["rk45"]
    hopeless = WorkEstimate(steps=1e12, samples=101, seconds=1e6, detail="given")
    with pytest.raises(WorkLimitExceeded, match="before starting"):
        propagate_scenario(scenario, estimate=hopeless)


def test_invariant_refusal_prices_the_tolerances_the_run_gets():
    # Oracle: estimate_work at the run's own tolerances. Given as keywords, loose tolerances
    # make this run cheap; the refusal before starting must not price it at the defaults.
    args = dict(inertia_B=INERTIA, omega0_B=OMEGA0, duration=1000.0, step=1.0)
    loose = estimate_work(**args, rtol=1e-3, atol=1e-3)
    default = estimate_work(**args)
    assert loose.steps < 50 * 400 < default.steps
    traj = propagate(**args, rtol=1e-3, atol=1e-3, max_steps=400)
    assert traj.diagnostics["n_steps"] <= 400
    with pytest.raises(WorkLimitExceeded, match="before starting"):
        propagate(**args, max_steps=400)
