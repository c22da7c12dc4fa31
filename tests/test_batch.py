"""propagation.batch.propagate_many: many bodies per call, equal to propagate() body by body.

Oracle: :func:`propagation.dispatch.propagate` itself, run on each body alone (the batch runs
the same compiled kernel through the same driver and finishing pass, so the samples must be
the same floats, compared with ``array_equal``, not a tolerance). The bodies are the seed body
(tests/oracles.py) perturbed by a seeded generator, torque-free and under constant torques.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
from attitude_lab.propagation.batch import (
    STATUS_INVALID,
    STATUS_LIMIT,
    STATUS_OK,
    propagate_many,
    propagate_problems,
)
from attitude_lab.propagation.core.limits import PropagationCancelled
from attitude_lab.propagation.dispatch import propagate
from attitude_lab.propagation.methods import rk45
from attitude_lab.propagation.scenarios.scenario import load_scenario, propagate_scenario

from tests.oracles import SEED_INERTIA, SEED_OMEGA0, SEED_Q0

DURATION, STEP = 40.0, 0.5


def _bodies(n: int, seed: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    inertia = np.repeat(SEED_INERTIA[None], n, axis=0) * (
        1.0 + 0.03 * rng.standard_normal((n, 1, 1))
    )
    inertia[:, 0, 0] *= 1.0 + 0.02 * rng.standard_normal(n)
    omega = SEED_OMEGA0 * (1.0 + 0.05 * rng.standard_normal((n, 3)))
    q = SEED_Q0 + 0.05 * rng.standard_normal((n, 4))
    # Norms within the 1e-2 that propagate accepts, not exactly 1: normalised as it does.
    q *= ((1.0 + 0.004 * rng.uniform(-1.0, 1.0, n)) / np.linalg.norm(q, axis=1))[:, None]
    return inertia, omega, q


def _assert_same(batch, i: int, traj) -> None:
    one = batch.trajectory(i)
    assert np.array_equal(one.q, traj.q)
    assert np.array_equal(one.omega_B, traj.omega_B)
    for name in ("max_quat_norm_error", "percent_variation_T", "percent_variation_h", "h_N_drift"):
        assert one.diagnostics[name] == traj.diagnostics[name], name
    assert int(batch.n_steps[i]) == traj.diagnostics["n_steps"]
    assert int(batch.n_fev[i]) == traj.diagnostics["n_fev"]
    assert np.array_equal(batch.q_final[i], traj.q[-1])


@pytest.mark.parametrize("method", ["rk45", "dop853"])
@pytest.mark.parametrize("torqued", [False, True])
def test_cross_batch_equals_propagate_bit_for_bit(method: str, torqued: bool) -> None:
    inertia, omega, q = _bodies(5)
    torque = None
    if torqued:
        torque = np.random.default_rng(3).uniform(-0.5, 0.5, (5, 3))
        torque[2] = 0.0  # a torque-free row in a torqued batch
    batch = propagate_many(
        inertia_B=inertia,
        omega0_B=omega,
        q0=q,
        torque_B=torque,
        duration=DURATION,
        step=STEP,
        method=method,
        rtol=1e-10 if method == "dop853" else None,
        workers=2,
    )
    assert batch.status.tolist() == [STATUS_OK] * 5
    for i in range(5):
        traj = propagate(
            inertia_B=inertia[i],
            omega0_B=omega[i],
            q0=q[i],
            torque_B=None if torque is None else torque[i],
            duration=DURATION,
            step=STEP,
            method=method,
            rtol=1e-10 if method == "dop853" else None,
        )
        _assert_same(batch, i, traj)


def test_invariant_bad_bodies_reported_by_index_others_finish() -> None:
    inertia, omega, q = _bodies(6)
    inertia[1] = 0.0  # zero inertia
    omega[3, 1] = np.nan  # NaN rate
    inertia[4] = np.diag([1.0, 1.0, 5.0])  # breaks the triangle inequality
    batch = propagate_many(
        inertia_B=inertia, omega0_B=omega, q0=q, duration=DURATION, step=STEP, workers=2
    )
    assert batch.status.tolist() == [
        STATUS_OK,
        STATUS_INVALID,
        STATUS_OK,
        STATUS_INVALID,
        STATUS_INVALID,
        STATUS_OK,
    ]
    assert batch.messages[1].startswith("inertia_B[1]")
    assert "omega0_B[3]" in batch.messages[3] and "finite" in batch.messages[3]
    assert "inertia_B[4]" in batch.messages[4]
    assert np.all(np.isnan(batch.q_final[[1, 3, 4]]))
    with pytest.raises(ValueError, match="body 3 did not run"):
        batch.trajectory(3)
    for i in (0, 2, 5):
        traj = propagate(
            inertia_B=inertia[i], omega0_B=omega[i], q0=q[i], duration=DURATION, step=STEP
        )
        _assert_same(batch, i, traj)


def test_invariant_work_limit_per_body() -> None:
    inertia, omega, q = _bodies(3)
    omega[1] *= 50.0  # 50x the rate: far more steps than the others
    batch = propagate_many(
        inertia_B=inertia, omega0_B=omega, q0=q, duration=DURATION, step=STEP, max_steps=3000
    )
    assert batch.status.tolist() == [STATUS_OK, STATUS_LIMIT, STATUS_OK]
    assert "max_steps = 3000" in batch.messages[1]
    assert batch.n_steps[1] == -1 and batch.n_steps[0] > 0


class _CancelAfter:
    """A cancel token set after its ``after``-th check (counting checks, not time)."""

    def __init__(self, after: int) -> None:
        self.after = after
        self.calls = 0
        self.lock = threading.Lock()

    def is_set(self) -> bool:
        with self.lock:
            self.calls += 1
            return self.calls > self.after


@pytest.mark.parametrize("workers", [1, 2])
def test_invariant_cancel_stops_the_batch(workers: int, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(rk45, "CHUNK_WORK", 64)  # many chunks per body: many checks
    inertia, omega, q = _bodies(8)
    token = _CancelAfter(after=20)
    with pytest.raises(PropagationCancelled):
        propagate_many(
            inertia_B=inertia,
            omega0_B=omega,
            q0=q,
            duration=DURATION,
            step=STEP,
            cancel=token,
            workers=workers,
        )
    checks = token.calls
    assert checks < 8 * 20  # stopped long before every body had run


def test_invariant_malformed_batch_names_the_argument() -> None:
    inertia, omega, q = _bodies(2)
    cases = [
        ({"omega0_B": omega[:1]}, "omega0_B must have shape"),
        ({"q0": q[:, :3]}, "q0 must have shape"),
        ({"method": "exact"}, "method: a batch runs a compiled kernel"),
        ({"torque_B": lambda t, q, w: np.zeros(3)}, "callable torque"),
        ({"rtol": -1.0}, "rtol must be a positive number"),
        ({"workers": 0}, "workers must be"),
    ]
    for extra, message in cases:
        kwargs = {"inertia_B": inertia, "omega0_B": omega, "q0": q, "duration": 1.0, "step": 0.5}
        kwargs.update(extra)
        with pytest.raises(ValueError, match=message):
            propagate_many(**kwargs)


def test_cross_propagate_problems_equals_propagate_scenario() -> None:
    scenarios = [
        load_scenario("seed_torque_free").replace(duration=30.0),
        load_scenario("seed_constant_torque").replace(duration=30.0),
    ]
    batch = propagate_problems([s.to_problem() for s in scenarios])
    for i, s in enumerate(scenarios):
        _assert_same(batch, i, propagate_scenario(s))
    with pytest.raises(ValueError, match=r"problems\[1\]: every problem of a batch must share"):
        propagate_problems([scenarios[0].to_problem(), scenarios[1].replace(step=0.5).to_problem()])


def test_cross_per_body_tolerances_and_a_bad_one_fails_its_body_only() -> None:
    inertia, omega, q = _bodies(3)
    rtol = np.array([1e-9, -1.0, 1e-11])  # body 1's is not a tolerance
    atol = np.array([1e-10, 1e-10, 1e-12])
    batch = propagate_many(
        inertia_B=inertia,
        omega0_B=omega,
        q0=q,
        duration=DURATION,
        step=STEP,
        method="dop853",
        rtol=rtol,
        atol=atol,
    )
    assert batch.status.tolist() == [STATUS_OK, STATUS_INVALID, STATUS_OK]
    assert batch.messages[1].startswith("rtol[1] must be a positive number")
    for i in (0, 2):
        traj = propagate(
            inertia_B=inertia[i],
            omega0_B=omega[i],
            q0=q[i],
            duration=DURATION,
            step=STEP,
            method="dop853",
            rtol=rtol[i],
            atol=atol[i],
        )
        _assert_same(batch, i, traj)
        assert batch.trajectory(i).diagnostics["rtol"] == traj.diagnostics["rtol"]
    with pytest.raises(ValueError, match=r"rtol must be a number or have shape \(3,\)"):
        propagate_many(inertia_B=inertia, omega0_B=omega, duration=1.0, step=0.5, rtol=[1e-9])
