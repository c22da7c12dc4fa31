"""Method "dop853" (compiled DOP853) against scipy's DOP853, and its invariants.

Oracles: scipy's ``DOP853`` class (the algorithm the kernel transcribes: same steps, same
rejections, same function evaluations, states equal to rounding); the conservation laws of
torque-free motion (Vincenzi sec. 3) and the closed form ``"exact"``; the chunked kernel
against one uninterrupted chunk.
"""

from __future__ import annotations

import numpy as np
import pytest
from attitude_lab.propagation import propagate
from attitude_lab.propagation.core.dynamics import state_rhs
from attitude_lab.propagation.core.limits import PropagationCancelled, WorkLimitExceeded
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from attitude_lab.propagation.methods import dop853 as dop853_module
from attitude_lab.propagation.methods.base import Problem, time_grid
from attitude_lab.propagation.methods.registry import METHODS
from oracles import SEED_INERTIA, SEED_OMEGA0
from oracles import SEED_Q0 as SEED_Q0_PRINTED
from scipy.integrate import DOP853, solve_ivp

SEED_Q0 = SEED_Q0_PRINTED / np.linalg.norm(SEED_Q0_PRINTED)
SEED_TORQUE = np.array([0.0, 0.5, 0.05])  # Vincenzi sec. 4
SEED_PV_T = 1.72e-8  # Vincenzi sec. 3 figures [%]
SEED_PV_H = 6.74e-9


def _scipy_dop853(problem: Problem, rtol: float, atol: float, **options):
    """scipy's own DOP853: accepted steps (stepping the class) and the solve_ivp samples."""
    torque = problem.torque_B

    def fun(t, x):
        return state_rhs(t, x, problem.inertia_B, torque)

    y0 = np.concatenate([problem.q0, problem.omega0_B])
    t0, t1 = float(problem.t[0]), float(problem.t[-1])
    solver = DOP853(fun, t0, y0, t1, rtol=rtol, atol=atol, **options)
    steps = 0
    while solver.status == "running":
        solver.step()
        steps += 1
    # Stepping alone evaluates f0, the initial-step probe (unless first_step is given) and 12
    # stages per attempted step.
    rejected = (solver.nfev - (1 if "first_step" in options else 2)) // 12 - steps
    sol = solve_ivp(fun, (t0, t1), y0, method="DOP853", t_eval=problem.t, rtol=rtol, atol=atol,
                    **options)  # fmt: skip
    assert sol.status == 0
    return steps, rejected, sol


CASES = {
    "seed torque-free 1e-12": (None, 1e-12, 1e-12, {}),
    "seed torque-free defaults": (None, dop853_module.DEFAULT_RTOL, dop853_module.DEFAULT_ATOL, {}),
    "constant torque 1e-11": (SEED_TORQUE, 1e-11, 1e-12, {}),
    "rejections (too long a first step)": (None, 1e-8, 1e-8, {"first_step": 50.0}),
    "first and max step": (SEED_TORQUE, 1e-10, 1e-10, {"first_step": 0.05, "max_step": 3.0}),
}


@pytest.mark.slow  # scipy's Python stepper as the oracle: seconds on its own
@pytest.mark.parametrize("name", list(CASES))
def test_cross_scipy_dop853_step_for_step(name):
    torque, rtol, atol, options = CASES[name]
    t = time_grid(duration=300.0, step=0.1)
    problem = Problem(t, SEED_Q0, SEED_OMEGA0, SEED_INERTIA, torque)
    res = dop853_module.run(problem, rtol=rtol, atol=atol, **options)
    steps, rejected, sol = _scipy_dop853(problem, rtol, atol, **options)
    assert (res.n_steps, res.extra["n_rejected"]) == (steps, rejected)
    assert res.n_fev == sol.nfev  # same attempts (12 evaluations each) and dense outputs (3)
    # Same steps: the states differ only by the summation order of the stage sums.
    np.testing.assert_allclose(res.q, sol.y[:4].T, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.omega_B, sol.y[4:].T, rtol=0, atol=1e-13)


def test_cross_scipy_dop853_rejection_case_really_rejects():
    # The case above compares the rejection path with scipy only if it takes it.
    t = time_grid(duration=300.0, step=0.1)
    problem = Problem(t, SEED_Q0, SEED_OMEGA0, SEED_INERTIA, None)
    res = dop853_module.run(problem, rtol=1e-8, atol=1e-8, first_step=50.0)
    assert res.extra["n_rejected"] > 0


def test_registered_and_invariants_through_propagate():
    assert METHODS["dop853"].run is dop853_module.run and METHODS["dop853"].name == "dop853"
    traj = propagate(
        inertia_B=SEED_INERTIA,
        omega0_B=SEED_OMEGA0,
        q0=SEED_Q0,
        duration=1000.0,
        step=0.1,
        method="dop853",
    )
    d = traj.diagnostics
    assert traj.method == "dop853" and d["backend"] == "numba"
    np.testing.assert_allclose(np.linalg.norm(traj.q, axis=1), 1.0, rtol=0, atol=1e-15)
    assert np.all(np.sum(traj.q[1:] * traj.q[:-1], axis=1) >= 0.0)  # sign continuity
    # Vincenzi sec. 3 conservation figures, beaten by at least 10x.
    assert d["percent_variation_T"] < SEED_PV_T / 10
    assert d["percent_variation_h"] < SEED_PV_H / 10
    exact = propagate(
        inertia_B=SEED_INERTIA,
        omega0_B=SEED_OMEGA0,
        q0=SEED_Q0,
        duration=1000.0,
        step=0.1,
        method="exact",
    )
    assert np.max(rotation_angle_between(traj.q, exact.q)) < 1e-9


def test_invariant_chunked_kernel_bit_identical(monkeypatch):
    t = time_grid(duration=200.0, step=0.05)
    problem = Problem(t, SEED_Q0, SEED_OMEGA0, SEED_INERTIA, SEED_TORQUE)
    whole = dop853_module.run(problem)
    monkeypatch.setattr(dop853_module, "CHUNK_WORK", 7)  # resume inside steps and samples
    chunked = dop853_module.run(problem)
    assert (chunked.n_steps, chunked.n_fev) == (whole.n_steps, whole.n_fev)
    np.testing.assert_array_equal(chunked.q, whole.q)
    np.testing.assert_array_equal(chunked.omega_B, whole.omega_B)


def test_work_limit_and_cancel(monkeypatch):
    t = time_grid(duration=1000.0, step=0.1)
    problem = Problem(t, SEED_Q0, SEED_OMEGA0, SEED_INERTIA, None)
    with pytest.raises(WorkLimitExceeded, match="dop853.*max_steps = 100"):
        dop853_module.run(problem, max_steps=100)

    class AfterFirstCheck:
        calls = 0

        def is_set(self) -> bool:
            self.calls += 1
            return self.calls > 1

    monkeypatch.setattr(dop853_module, "CHUNK_WORK", 50)
    token = AfterFirstCheck()
    with pytest.raises(PropagationCancelled):
        dop853_module.run(problem, cancel=token)
    assert token.calls == 2  # stopped at the first check between chunks


def test_cross_callable_torque_runs_scipy_dop853_with_the_same_steps():
    t = time_grid(duration=100.0, step=0.5)
    constant = Problem(t, SEED_Q0, SEED_OMEGA0, SEED_INERTIA, SEED_TORQUE)
    callable_ = Problem(t, SEED_Q0, SEED_OMEGA0, SEED_INERTIA, lambda t, q, w: SEED_TORQUE)
    kernel = dop853_module.run(constant, rtol=1e-10, atol=1e-11)
    python = dop853_module.run(callable_, rtol=1e-10, atol=1e-11)
    assert python.extra["backend"] == "scipy-python" and "callable torque" in python.notes[0]
    assert (python.n_steps, python.n_fev) == (kernel.n_steps, kernel.n_fev)
    np.testing.assert_allclose(python.q, kernel.q, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("rtol", 1e-17, "rtol must be"),
        ("atol", 0.0, "atol must be"),
        ("max_step", -1.0, "max_step must be"),
        ("first_step", 1e9, "first_step must be"),
    ],
)
def test_bad_options_name_the_option(option, value, message):
    t = time_grid(duration=10.0, step=1.0)
    problem = Problem(t, SEED_Q0, SEED_OMEGA0, SEED_INERTIA, None)
    with pytest.raises(ValueError, match=message):
        dop853_module.run(problem, **{option: value})
