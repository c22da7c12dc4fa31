"""The fused finishing pass against the straightforward numpy formulas (cross-implementation)."""

from __future__ import annotations

import numpy as np
import pytest
from attitude_lab.propagation.core.dynamics import (
    angular_momentum_B,
    kinetic_energy,
    percent_variation,
)
from attitude_lab.propagation.core.finish import finish_trajectory, fused_finish
from attitude_lab.propagation.core.quaternion import quat_continuous, quat_normalize, quat_rotate


def _raw_series(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q *= rng.uniform(0.9, 1.1, size=(n, 1)) / np.linalg.norm(q, axis=1, keepdims=True)
    q[rng.uniform(size=n) < 0.5] *= -1.0  # random covers: continuity must undo them
    omega = rng.normal(scale=0.3, size=(n, 3))
    a = rng.normal(size=(3, 3))
    inertia = a @ a.T + 3.0 * np.eye(3)
    return q, omega, inertia, rng.normal(size=4)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fused_pass_equals_numpy_formulas(seed: int) -> None:
    q_raw, omega, inertia, q_ref = _raw_series(500, seed)
    q_ref = q_ref / np.linalg.norm(q_ref)
    expected_q = quat_continuous(quat_normalize(q_raw), q_ref)
    h_B = angular_momentum_B(omega, inertia)
    h_N = quat_rotate(expected_q, h_B)
    q = q_raw.copy()
    figures = fused_finish(q, omega, inertia, q_ref)
    np.testing.assert_allclose(q, expected_q, rtol=0, atol=1e-15)
    norm_err = np.max(np.abs(np.linalg.norm(q_raw, axis=1) - 1.0))
    assert figures["max_quat_norm_error"] == pytest.approx(norm_err, rel=1e-12)
    pv_T = percent_variation(kinetic_energy(omega, inertia))
    pv_h = percent_variation(np.linalg.norm(h_B, axis=1))
    assert figures["percent_variation_T"] == pytest.approx(pv_T, rel=1e-12)
    assert figures["percent_variation_h"] == pytest.approx(pv_h, rel=1e-12)
    drift = np.max(np.linalg.norm(h_N - h_N[0], axis=1)) / np.linalg.norm(h_N[0])
    assert figures["h_N_drift"] == pytest.approx(drift, rel=1e-12)


@pytest.mark.parametrize("bad", [np.nan, np.inf, 0.0])
def test_non_finite_or_zero_sample_is_refused(bad: float) -> None:
    q_raw, omega, inertia, q_ref = _raw_series(10, 3)
    q_raw[4] = bad
    with pytest.raises(ValueError, match="non-finite values"):
        fused_finish(q_raw, omega, inertia, q_ref)


def test_finish_trajectory_keeps_the_callers_array_unless_told() -> None:
    q_raw, omega, inertia, q_ref = _raw_series(20, 4)
    before = q_raw.copy()
    traj = finish_trajectory(
        t=np.arange(20.0),
        q_raw=q_raw,
        omega_B=omega,
        inertia_B=inertia,
        q_ref=q_ref,
        method="test",
        extra={"n_steps": 3},
    )
    np.testing.assert_array_equal(q_raw, before)
    np.testing.assert_allclose(np.linalg.norm(traj.q, axis=1), 1.0, atol=1e-15)
    assert traj.diagnostics["n_steps"] == 3 and traj.diagnostics["n_samples"] == 20


def test_derived_series_equals_numpy_formulas():
    from attitude_lab.propagation.core.finish import derived_series

    q_raw, omega, inertia, _ = _raw_series(300, 5)
    q = quat_normalize(q_raw)
    h_b, h_n, h_norm, energy = derived_series(q, omega, inertia)
    np.testing.assert_allclose(h_b, angular_momentum_B(omega, inertia), rtol=0, atol=1e-14)
    np.testing.assert_allclose(h_n, quat_rotate(q, h_b), rtol=0, atol=1e-14)
    np.testing.assert_allclose(h_norm, np.linalg.norm(h_b, axis=1), rtol=1e-14)
    np.testing.assert_allclose(energy, kinetic_energy(omega, inertia), rtol=1e-14)


def test_callable_torque_is_evaluated_at_the_finished_samples():
    q_raw, omega, inertia, q_ref = _raw_series(10, 6)
    seen = []

    def torque(t, q, w):
        seen.append(np.linalg.norm(q))
        return np.array([t, 0.0, 0.0])

    traj = finish_trajectory(
        t=np.arange(10.0),
        q_raw=q_raw,
        omega_B=omega,
        inertia_B=inertia,
        q_ref=q_ref,
        method="test",
        extra={},
        torque_B=torque,
    )
    np.testing.assert_allclose(seen, 1.0, atol=1e-15)  # unit quaternions, after the pass
    np.testing.assert_array_equal(traj.torque_B[:, 0], np.arange(10.0))
