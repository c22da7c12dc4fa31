"""propagation.analysis.fused_metrics.array_metrics against metrics.trajectory_metrics.

Oracle: :func:`propagation.analysis.metrics.trajectory_metrics` (the per-run reduction through
the whole stability readout and the trajectory's derived series), on the same propagated
runs: the seed body (tests/oracles.py) perturbed, torque-free and under a constant torque,
with the per-run reference of :func:`~propagation.analysis.metrics.reference_trajectory`.
Columns computed by the same operations are compared for equality; the ones computed in a
different order (the nutation: per-sample principal components as a dot product instead of a
BLAS product) to 1e-12 relative.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from attitude_lab.propagation.analysis.fused_metrics import array_metrics
from attitude_lab.propagation.analysis.metrics import METRIC_COLUMNS, trajectory_metrics
from attitude_lab.propagation.dispatch import propagate

from tests.oracles import SEED_INERTIA, SEED_OMEGA0, SEED_Q0

#: Columns whose fused computation takes other floating-point steps than the oracle's.
_CLOSE = {"nutation_max_deg"}


def _runs():
    rng = np.random.default_rng(11)
    for k in range(4):
        inertia = SEED_INERTIA * (1.0 + 0.03 * rng.standard_normal())
        inertia = inertia + np.diag(30.0 * rng.standard_normal(3))
        omega = SEED_OMEGA0 * (1.0 + 0.05 * rng.standard_normal(3))
        torque = None if k % 2 == 0 else rng.uniform(-0.01, 0.01, 3)
        kw = {"inertia_B": inertia, "omega0_B": omega, "q0": SEED_Q0, "torque_B": torque}
        traj = propagate(**kw, duration=200.0, step=0.25)
        ref = propagate(**kw, duration=200.0, step=0.25, method="dop853", rtol=1e-12, atol=1e-12)
        yield traj, ref


def _check(fused: dict, oracle: dict) -> None:
    assert list(fused) == list(oracle)
    for name, want in oracle.items():
        got = fused[name]
        if isinstance(want, str) or isinstance(want, int):
            assert got == want, name
        elif math.isnan(want):
            assert math.isnan(got), name
        elif name in _CLOSE:
            assert got == pytest.approx(want, rel=1e-12, abs=0.0), name
        else:
            assert got == want, (name, got, want)


def test_cross_array_metrics_equal_trajectory_metrics() -> None:
    for traj, ref in _runs():
        oracle = trajectory_metrics(traj, reference=ref)
        fused = array_metrics(
            traj.t,
            traj.q,
            traj.omega_B,
            traj.inertia_B,
            torque_B=None if traj.torque_B is None else np.asarray(traj.torque_B)[0],
            reference_q=ref.q,
            diagnostics=traj.diagnostics,
        )
        _check(fused, oracle)
        # without a reference, and a subset of the columns
        names = ["flip_count", "T_rel_error", "attitude_error_max_deg"]
        _check(
            array_metrics(traj.t, traj.q, traj.omega_B, traj.inertia_B, names=names),
            trajectory_metrics(traj, names=names),
        )
    assert set(oracle) == set(METRIC_COLUMNS)


def test_cross_array_metrics_axisymmetric_body() -> None:
    traj = propagate(inertia_B=[1.0, 1.0, 2.0], omega0_B=[0.1, 0.0, 0.5], duration=20.0, step=0.1)
    _check(
        array_metrics(traj.t, traj.q, traj.omega_B, traj.inertia_B, diagnostics=traj.diagnostics),
        trajectory_metrics(traj),
    )


def test_cross_array_metrics_body_at_rest_refused_alike() -> None:
    traj = propagate(inertia_B=SEED_INERTIA, omega0_B=[0.0, 0.0, 0.0], duration=2.0, step=0.5)
    with pytest.raises(ValueError, match="T = 0") as oracle:
        trajectory_metrics(traj)
    with pytest.raises(ValueError, match="T = 0") as fused:
        array_metrics(traj.t, traj.q, traj.omega_B, traj.inertia_B)
    assert str(fused.value) == str(oracle.value)


def test_cross_array_metrics_minor_axis_spin() -> None:
    # a spin near the minor axis (x of the seed body's 893.6 kg m^2 principal axis)
    traj = propagate(inertia_B=SEED_INERTIA, omega0_B=[0.02, 0.01, 0.3], duration=300.0, step=0.2)
    fused = array_metrics(
        traj.t, traj.q, traj.omega_B, traj.inertia_B, diagnostics=traj.diagnostics
    )
    oracle = trajectory_metrics(traj)
    assert oracle["family"] == "minor"
    _check(fused, oracle)
