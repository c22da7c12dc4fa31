"""Tests of propagation.dissipation: the quasi-rigid body with internal dissipation (issue 9 §4).

Oracles, named in each test:
* ``invariant``: the model's conservation laws, derived in the module docstring: ``h_N = R h_B``
  constant, ``|h_B|`` constant, ``T`` non-increasing with ``dT/dt = -lambda |h x w|^2``.
* ``closed form``: the energy minimum on the momentum sphere is ``|h|^2 / (2 I3)``, a spin
  about the major axis (Explorer 1's flat spin).
* ``cross-implementation``: ``lambda = 0`` against ``propagate(method="exact")`` (Jacobi
  elliptic closed form).
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import propagation as pr
from propagation.dissipation import dissipative_rate, propagate_dissipative
from propagation.limits import PropagationCancelled, WorkLimitExceeded
from propagation.quaternion import rotation_angle_between

ROT = Rotation.from_euler("ZYX", [35.0, -20.0, 110.0], degrees=True).as_matrix()
DEFAULT_INERTIA = np.array([[1200.0, -25.0, -40.0], [-25.0, 1500.0, 30.0], [-40.0, 30.0, 900.0]])
DEFAULT_Q0 = [-0.02085965, -0.75043611, 0.32660553, 0.57422935]
EPS = np.finfo(float).eps


def explorer(inertia: np.ndarray, rate: float = 0.05, duration: float = 400.0):
    """A spin 2 rad/s about the minor axis, slightly perturbed, with lambda set so that the
    relaxation rate lambda |h|^2 (1/I1 - 1/I3) is ``rate`` [1/s]."""
    moments, axes = np.linalg.eigh(inertia)
    w0 = axes @ np.array([2.0, 0.01, 0.01])
    h = float(np.linalg.norm(inertia @ w0))
    lam = rate / (h * h * (1 / moments[0] - 1 / moments[2]))
    run = propagate_dissipative(
        inertia_B=inertia, omega0_B=w0, q0=DEFAULT_Q0, dissipation=lam, duration=duration, step=0.1
    )
    return run, moments, axes, lam


@pytest.fixture(scope="module", params=["diag", "rotated"])
def explorer_run(request):
    inertia = np.diag([10.0, 12.0, 15.0])
    if request.param == "rotated":
        inertia = ROT @ inertia @ ROT.T
    return explorer(inertia)


def test_h_N_constant_invariant(explorer_run) -> None:
    """invariant: h_N = R(q) h_B stays fixed to the integrator's tolerance while h_B moves
    across the body by ~90 degrees; |h_B| constant too."""
    run, *_ = explorer_run
    drift = np.linalg.norm(run.h_N - run.h_N[0], axis=-1) / np.linalg.norm(run.h_N[0])
    assert np.max(drift) < 1e-9 and run.diagnostics["h_N_drift"] == pytest.approx(drift.max())
    h = np.linalg.norm(run.h_B, axis=-1)
    np.testing.assert_allclose(h, h[0], rtol=1e-9)
    turned = np.arccos(np.clip(run.h_B[0] @ run.h_B[-1] / h[0] ** 2, -1, 1))
    assert turned > math.radians(80.0)


def test_T_non_increasing_at_every_sample_invariant(explorer_run) -> None:
    """invariant: T never increases from one sample to the next (beyond the rounding of T
    itself, 4 eps T0, reached only once the spin has settled), and falls from the minor-axis
    value I1 w^2/2 to the closed-form minimum |h|^2 / (2 I3)."""
    run, moments, *_ = explorer_run
    dT = np.diff(run.T)
    assert np.all(dT <= 4 * EPS * run.T[0])
    h2 = float(np.sum(run.h_B[0] ** 2))
    assert run.T[-1] == pytest.approx(h2 / (2 * moments[2]), rel=1e-5)
    assert run.T[0] > 1.4 * run.T[-1]
    # where the model's decrease per sample is well above rounding, T strictly decreases
    w = np.linalg.solve(run.inertia_B, run.h_B.T).T
    rate = run.dissipation * np.sum(np.cross(run.h_B, w) ** 2, -1)
    big = rate[:-1] * 0.1 > 1e-10 * run.T[0]
    assert big.sum() > 1000 and np.all(dT[big] < 0.0)


def test_dT_dt_closed_form_invariant(explorer_run) -> None:
    """invariant: dT/dt from the samples (central differences) equals -lambda |h x w|^2, the
    derived rate (module docstring), to the O(dt^2) of the differences."""
    run, *_ = explorer_run
    dTdt = np.gradient(run.T, run.t)[1:-1]
    w = np.linalg.solve(run.inertia_B, run.h_B.T).T
    model = -run.dissipation * np.sum(np.cross(run.h_B, w) ** 2, -1)[1:-1]
    assert np.max(np.abs(dTdt - model)) < 1e-3 * np.max(np.abs(model))


def test_minor_axis_spin_ends_about_major_axis_explorer1(explorer_run) -> None:
    """closed form: a spin about the minor axis ends within 1 degree of the major axis (h_B and
    the body rate both), Explorer 1's flat spin."""
    run, moments, axes, _ = explorer_run
    e3 = axes[:, 2]
    start = math.degrees(math.acos(abs(run.h_B[0] @ axes[:, 0]) / np.linalg.norm(run.h_B[0])))
    assert start < 1.0  # started about the minor axis
    for vec in (run.h_B[-1], run.omega_B[-1]):
        angle = math.degrees(math.acos(min(1.0, abs(vec @ e3) / np.linalg.norm(vec))))
        assert angle < 1.0


def test_lambda_zero_reproduces_rigid_body_cross_implementation() -> None:
    """cross-implementation: lambda = 0 is the rigid body: attitude within 1e-8 rad and rates
    within 1e-10 relative of propagate(method="exact") over 200 s on the default scenario's
    body (Vincenzi sec. 3)."""
    w0 = [0.02, 0.35, -0.03]
    run = propagate_dissipative(
        inertia_B=DEFAULT_INERTIA,
        omega0_B=w0,
        q0=DEFAULT_Q0,
        dissipation=0.0,
        duration=200.0,
        step=0.5,
        rtol=1e-12,
        atol=1e-12,
    )
    ref = pr.propagate(
        inertia_B=DEFAULT_INERTIA,
        omega0_B=w0,
        q0=DEFAULT_Q0,
        duration=200.0,
        step=0.5,
        method="exact",
    )
    np.testing.assert_array_equal(run.t, ref.t)
    assert np.max(rotation_angle_between(run.q, ref.q)) < 1e-8
    np.testing.assert_allclose(run.omega_B, ref.omega_B, rtol=0, atol=1e-10 * 0.35)
    np.testing.assert_allclose(run.h_B, ref.h_B, rtol=0, atol=1e-10 * 525)
    np.testing.assert_allclose(run.T, ref.T, rtol=1e-10)


def test_rate_has_the_dissipative_term() -> None:
    """The body rate is I^-1 h + lambda h x I^-1 h (closed form of the model)."""
    inertia = np.diag([1.0, 2.0, 4.0])
    h = np.array([1.0, 2.0, 4.0])
    # w = I^-1 h = (1, 1, 1); h x w = (2 - 4, 4 - 1, 1 - 2) = (-2, 3, -1)
    expected = [1 - 0.5 * 2, 1 + 0.5 * 3, 1 - 0.5 * 1]
    np.testing.assert_allclose(dissipative_rate(h, inertia, 0.5), expected, rtol=1e-15)


def test_work_limit_and_cancel() -> None:
    with pytest.raises(WorkLimitExceeded, match="max_steps = 10"):
        propagate_dissipative(
            inertia_B=[1.0, 2.0, 3.0],
            omega0_B=[1.0, 2.0, 3.0],
            dissipation=0.01,
            duration=100.0,
            step=0.1,
            max_steps=10,
        )
    cancel = threading.Event()
    cancel.set()
    with pytest.raises(PropagationCancelled):
        propagate_dissipative(
            inertia_B=[1.0, 2.0, 3.0],
            omega0_B=[1.0, 2.0, 3.0],
            dissipation=0.01,
            duration=100.0,
            step=0.1,
            cancel=cancel,
        )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(dissipation=-1e-3), r"dissipation must be a finite number >= 0"),
        (dict(dissipation=math.nan), r"dissipation must be a finite number"),
        (dict(rtol=0.0), r"rtol must be a number in \(0, 1\)"),
        (dict(atol=2.0), r"atol must be a number in \(0, 1\)"),
        (dict(duration=-1.0), "duration must be a positive"),
        (dict(step=20.0), "step must be a positive number of seconds <= duration"),
        (dict(omega0_B=[1.0, 2.0]), "omega0_B must have 3 components"),
        (dict(inertia_B=[1.0, 1.0, 3.0]), "triangle"),
        (dict(q0=[0.0, 0.0, 0.0, 0.0]), "q0"),
    ],
)
def test_bad_inputs_refused(kwargs, match) -> None:
    base = dict(
        inertia_B=[1.0, 2.0, 3.0],
        omega0_B=[1.0, 2.0, 3.0],
        dissipation=0.01,
        duration=10.0,
        step=0.1,
    )
    with pytest.raises(ValueError, match=match):
        propagate_dissipative(**{**base, **kwargs})


def test_readout_and_poinsot_follow_the_relaxation_invariant(explorer_run) -> None:
    """invariant: the stability readout of the run goes from the minor-axis family (s near -1)
    across the separatrix to the major-axis family (s near +1) with T falling monotonically;
    Poinsot's plane keeps its normal (h_N fixed) and closes in on the centre (d = 2T/|h|)."""
    from propagation.poinsot import poinsot_geometry
    from propagation.stability import FAMILY_MAJOR, FAMILY_MINOR, stability_readout

    run, *_ = explorer_run
    r = stability_readout(run)
    assert r.family[0] == FAMILY_MINOR and r.family[-1] == FAMILY_MAJOR
    assert r.separatrix_distance[0] < -0.99 and r.separatrix_distance[-1] > 0.99
    np.testing.assert_allclose(r.T, run.T, rtol=1e-14)
    flips = np.flatnonzero(np.diff(np.sign(r.separatrix_distance)))
    assert flips.size == 1  # crosses the separatrix once
    g = poinsot_geometry(run)
    assert g.plane_tilt < 1e-9 and g.plane_moves
    np.testing.assert_allclose(g.plane_distance, 2 * run.T / np.linalg.norm(run.h_B, axis=-1))
    assert g.plane_distance[-1] < 0.8 * g.plane_distance[0]
