"""Tests of propagation.methods.dissipation: the quasi-rigid body with internal dissipation (issue
9 §4).

The model runs through the compiled kernels of the rigid body (``rk45``, ``dop853``:
:func:`propagation.methods.rk_driver.model_rhs`). Oracles, named in each test:

* ``invariant``: the model's conservation laws, derived in the module docstring: ``h_N = R h_B``
  constant, ``|h_B|`` constant, ``T`` non-increasing with ``dT/dt = -lambda |h x w|^2``; the
  work limit and cancellation of the kernels.
* ``closed form``: the energy minimum on the momentum sphere is ``|h|^2 / (2 I3)``, a spin
  about the major axis (Explorer 1's flat spin).
* ``cross-implementation``: scipy's ``solve_ivp(DOP853)`` on the model written in the momentum
  (state ``[q, h_B]``, independent of the kernels' ``[q, w]`` form); scipy's RK45 (the
  algorithm the ``rk45`` kernel copies) through ``scipy-rk45``; ``lambda = 0`` against
  ``propagate(method="exact")``; and the rigid kernels bit for bit against the kernels' own
  source run in Python with the previous rigid right-hand side (re-implemented here).
"""

from __future__ import annotations

import math

import attitude_lab.propagation as pr
import numpy as np
import pytest
from attitude_lab.propagation.core.limits import PropagationCancelled, WorkLimitExceeded
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from attitude_lab.propagation.methods import dop853 as dop853_module
from attitude_lab.propagation.methods import rk45 as rk45_module
from attitude_lab.propagation.methods import rk_driver
from attitude_lab.propagation.methods.base import MethodNotApplicable, Problem, time_grid
from attitude_lab.propagation.methods.dissipation import (
    DissipatedTrajectory,
    dissipative_rate,
    momentum_for_rate,
    run_dissipative,
)
from bounds import CANCEL_S
from cancel_cases import cancel_during
from oracles import SEED_INERTIA, SEED_OMEGA0, SEED_Q0
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

ROT = Rotation.from_euler("ZYX", [35.0, -20.0, 110.0], degrees=True).as_matrix()
DEFAULT_INERTIA = SEED_INERTIA
DEFAULT_Q0 = SEED_Q0
EPS = np.finfo(float).eps


def explorer(
    inertia: np.ndarray, rate: float = 0.05, duration: float = 400.0, method: str = "dop853"
):
    """A spin 2 rad/s about the minor axis, slightly perturbed, with lambda set so that the
    relaxation rate lambda |h|^2 (1/I1 - 1/I3) is ``rate`` [1/s]."""
    moments, axes = np.linalg.eigh(inertia)
    w0 = axes @ np.array([2.0, 0.01, 0.01])
    h = float(np.linalg.norm(inertia @ w0))
    lam = rate / (h * h * (1 / moments[0] - 1 / moments[2]))
    run = pr.propagate(
        inertia_B=inertia,
        omega0_B=w0,
        q0=DEFAULT_Q0,
        dissipation=lam,
        duration=duration,
        step=0.1,
        method=method,
    )
    assert isinstance(run, DissipatedTrajectory) and run.method == method
    return run, moments, axes, lam


@pytest.fixture(
    scope="module",
    params=[("diag", "dop853"), ("rotated", "dop853"), ("diag", "rk45"), ("rotated", "rk45")],
    ids="-".join,
)
def explorer_run(request):
    body, method = request.param
    inertia = np.diag([10.0, 12.0, 15.0])
    if body == "rotated":
        inertia = ROT @ inertia @ ROT.T
    return explorer(inertia, method=method)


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
    np.testing.assert_allclose(w, run.rigid_omega_B, rtol=1e-12, atol=1e-15)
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
    """cross-implementation: the dissipative path at lambda = 0 is the rigid body: attitude
    within 1e-8 rad and rates within 1e-10 relative of propagate(method="exact") over 200 s
    on the default scenario's body (Vincenzi sec. 3), and bit for bit the rigid dop853 run."""
    w0 = SEED_OMEGA0
    t = time_grid(duration=200.0, step=0.5)
    q0 = np.asarray(DEFAULT_Q0) / np.linalg.norm(DEFAULT_Q0)
    problem = Problem(t, q0, np.array(w0), DEFAULT_INERTIA, None)
    run = run_dissipative(problem, dissipation=0.0, method="dop853", rtol=1e-12, atol=1e-12)
    common = dict(inertia_B=DEFAULT_INERTIA, omega0_B=w0, q0=DEFAULT_Q0, t=t)
    ref = pr.propagate(method="exact", **common)
    np.testing.assert_array_equal(run.t, ref.t)
    assert np.max(rotation_angle_between(run.q, ref.q)) < 1e-8
    np.testing.assert_allclose(run.omega_B, ref.omega_B, rtol=0, atol=1e-10 * 0.35)
    np.testing.assert_allclose(run.h_B, ref.h_B, rtol=0, atol=1e-10 * 525)
    np.testing.assert_allclose(run.T, ref.T, rtol=1e-10)
    rigid = pr.propagate(method="dop853", rtol=1e-12, atol=1e-12, **common)
    np.testing.assert_array_equal(run.q, rigid.q)
    np.testing.assert_array_equal(run.omega_B, rigid.omega_B)
    np.testing.assert_array_equal(run.rigid_omega_B, rigid.omega_B)


def _model_in_momentum(inertia: np.ndarray, lam: float):
    """The model as the module docstring writes it, state [q_BN, h_B] (not the kernels'
    [q, w]): omega = I^-1 h + lam h x I^-1 h, h_dot = h x omega, q_dot = 1/2 q ⊗ [omega, 0]."""
    inv = np.linalg.inv(inertia)

    def rhs(_t, x):
        v, s, h = x[:3], x[3], x[4:]
        w = inv @ h
        omega = w + lam * np.cross(h, w)
        q_dot = np.concatenate([0.5 * (s * omega + np.cross(v, omega)), [-0.5 * v @ omega]])
        return np.concatenate([q_dot, np.cross(h, omega)])

    return rhs


@pytest.mark.slow  # scipy's Python stepper as the oracle: seconds on its own
@pytest.mark.parametrize("method", ["dop853", "rk45"])
def test_cross_compiled_kernel_matches_scipy_dop853_on_the_momentum_form(method) -> None:
    """cross-implementation: the compiled run (default tolerances) against scipy's
    solve_ivp(DOP853) at rtol = atol = 1e-12 on the momentum form of the model, sampled by its
    dense output at the same times: Explorer 1's relaxation across the separatrix (200 s,
    ~400 rad). Both are within ~1e-9 rad of the truth; the bounds leave a 10x margin."""
    inertia = np.diag([4.0, 14.0, 15.0])
    w0, lam = np.array([2.0, 0.02, 0.02]), 0.00425
    q0 = np.array([0.1, -0.2, 0.3, 0.9]) / np.linalg.norm([0.1, -0.2, 0.3, 0.9])
    run = pr.propagate(
        inertia_B=inertia, omega0_B=w0, q0=q0, duration=200.0, step=0.1, method=method,
        dissipation=lam,
    )  # fmt: skip
    h0 = momentum_for_rate(w0, inertia, lam)
    sol = solve_ivp(
        _model_in_momentum(inertia, lam), (0.0, 200.0), np.concatenate([q0, h0]),
        method="DOP853", t_eval=run.t, rtol=1e-12, atol=1e-12,
    )  # fmt: skip
    assert sol.status == 0
    q_ref = sol.y[:4].T / np.linalg.norm(sol.y[:4].T, axis=-1, keepdims=True)
    h_ref = sol.y[4:].T
    assert run.T[-1] < 0.5 * run.T[0]  # it really relaxed across the separatrix
    assert np.max(rotation_angle_between(run.q, q_ref)) < 2e-8
    assert np.max(np.abs(run.h_B - h_ref)) < 2e-8 * np.linalg.norm(h0)
    omega_ref = dissipative_rate(h_ref, inertia, lam)
    assert np.max(np.abs(run.omega_B - omega_ref)) < 2e-8 * np.linalg.norm(w0)


def test_cross_rk45_kernel_takes_scipy_rk45_steps_on_the_dissipative_model() -> None:
    """cross-implementation: the compiled rk45 kernel and ``scipy-rk45`` (scipy's RK45 on
    :func:`propagation.methods.dissipation.state_rhs`) take the same steps and agree to rounding."""
    inertia = ROT @ np.diag([10.0, 12.0, 15.0]) @ ROT.T
    kwargs = dict(
        inertia_B=inertia, omega0_B=[0.3, -1.2, 0.8], q0=DEFAULT_Q0, duration=20.0, step=0.1,
        dissipation=2e-4, rtol=1e-10, atol=1e-11,
    )  # fmt: skip
    compiled = pr.propagate(method="rk45", **kwargs)
    scipy_run = pr.propagate(method="scipy-rk45", **kwargs)
    d_c, d_s = compiled.diagnostics, scipy_run.diagnostics
    assert d_c["backend"] == "numba" and d_s["backend"] == "scipy"
    assert d_c["n_steps"] == d_s["n_steps"] and d_c["n_rejected"] == d_s["n_rejected"]
    assert np.max(rotation_angle_between(compiled.q, scipy_run.q)) < 1e-12
    np.testing.assert_allclose(compiled.rigid_omega_B, scipy_run.rigid_omega_B, atol=1e-12)
    assert compiled.T[-1] < compiled.T[0] * (1 - 1e-4)  # the run dissipates


def _previous_rigid_rhs(y, inertia, inv_inertia, torque, *lam_and_out):
    """The rigid right-hand side as the kernels computed it before the dissipative switch
    (Vincenzi sec. 1: q_dot = 1/2 q ⊗ [w, 0], w_dot = I^-1 (M - w x I w)), re-implemented
    here in plain Python with the same operations in the same order; ignores ``lam``."""
    out = lam_and_out[-1]
    qx, qy, qz, qw = y[0], y[1], y[2], y[3]
    wx, wy, wz = y[4], y[5], y[6]
    out[0] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[1] = 0.5 * (qw * wy + qz * wx - qx * wz)
    out[2] = 0.5 * (qw * wz + qx * wy - qy * wx)
    out[3] = -0.5 * (qx * wx + qy * wy + qz * wz)
    hx = inertia[0, 0] * wx + inertia[0, 1] * wy + inertia[0, 2] * wz
    hy = inertia[1, 0] * wx + inertia[1, 1] * wy + inertia[1, 2] * wz
    hz = inertia[2, 0] * wx + inertia[2, 1] * wy + inertia[2, 2] * wz
    rx = torque[0] - (wy * hz - wz * hy)
    ry = torque[1] - (wz * hx - wx * hz)
    rz = torque[2] - (wx * hy - wy * hx)
    out[4] = inv_inertia[0, 0] * rx + inv_inertia[0, 1] * ry + inv_inertia[0, 2] * rz
    out[5] = inv_inertia[1, 0] * rx + inv_inertia[1, 1] * ry + inv_inertia[1, 2] * rz
    out[6] = inv_inertia[2, 0] * rx + inv_inertia[2, 1] * ry + inv_inertia[2, 2] * rz


def test_cross_lambda_zero_right_hand_side_is_the_previous_rigid_one_bit_for_bit() -> None:
    """cross-implementation: model_rhs at lambda = 0 (the start-up's right-hand side) equals
    the previous rigid formula bit for bit on random states (full inertia, torque), and
    differs from it at lambda != 0, where it is dissipative_rhs."""
    rng = np.random.default_rng(9)
    inv = np.linalg.inv(DEFAULT_INERTIA)
    for _ in range(500):
        y = rng.normal(size=7) * np.array([1, 1, 1, 1, 0.5, 0.5, 0.5])
        torque = rng.normal(size=3)
        new, old = np.empty(7), np.empty(7)
        rk_driver.model_rhs(y, DEFAULT_INERTIA, inv, torque, 0.0, new)
        _previous_rigid_rhs(y, DEFAULT_INERTIA, inv, torque, old)
        np.testing.assert_array_equal(new, old)
    rk_driver.model_rhs(y, DEFAULT_INERTIA, inv, torque, 1e-3, new)
    assert not np.array_equal(new, old)
    direct = np.empty(7)
    rk_driver.dissipative_rhs(y, DEFAULT_INERTIA, inv, torque, 1e-3, direct)
    np.testing.assert_array_equal(new, direct)


@pytest.mark.parametrize("module", [rk45_module, dop853_module], ids=["rk45", "dop853"])
def test_cross_rigid_kernels_bit_identical_to_the_previous_rhs(monkeypatch, module) -> None:
    """cross-implementation: the compiled rigid run (the kernel with its lambda = 0 branches)
    equals, bit for bit, the same kernel source executed by the Python interpreter with the
    previous rigid right-hand side (:func:`_previous_rigid_rhs`) in the place of the kernel's
    rigid_rhs and of the start-up's model_rhs: Vincenzi's torqued case (constant torque, full
    inertia), 40 s."""
    t = time_grid(duration=40.0, step=0.5)
    torque = np.array([0.0, 0.5, 0.05])  # Vincenzi sec. 4
    problem = Problem(t, np.array([0.0, 0.0, 0.0, 1.0]), SEED_OMEGA0,
                      DEFAULT_INERTIA, torque)  # fmt: skip
    compiled = module.run(problem)
    kernel = module.KERNEL
    inertia, inv, torque_arr, y0 = rk_driver.kernel_arrays(problem)
    # The interpreted run: the kernel's and the start-up's Python source, the old rhs.
    monkeypatch.setattr(module, "rigid_rhs", _previous_rigid_rhs)
    monkeypatch.setattr(rk_driver, "model_rhs", _previous_rigid_rhs)
    monkeypatch.setattr(rk_driver, "select_initial_step", rk_driver.select_initial_step.py_func)
    monkeypatch.setattr(module, "begin_integration", rk_driver.begin_integration.py_func)
    q_out, w_out = np.empty((t.shape[0], 4)), np.empty((t.shape[0], 3))
    y, y_new, f, k, dense, fstate, istate = rk_driver.kernel_state(
        y0, kernel.n_stages, kernel.dense_shape
    )
    big = 10**15
    status = kernel.chunk.py_func(
        t, inertia, inv, torque_arr, 0.0, compiled.extra["rtol"], compiled.extra["atol"],
        np.inf, 0.0, y, y_new, f, k, dense, fstate, istate, big, big, q_out, w_out,
    )  # fmt: skip
    assert status == rk_driver.STATUS_OK
    assert int(istate[rk_driver.I_STEPS]) == compiled.n_steps > 50
    assert int(istate[rk_driver.I_FEV]) == compiled.n_fev
    np.testing.assert_array_equal(compiled.q, q_out)
    np.testing.assert_array_equal(compiled.omega_B, w_out)


def test_rate_has_the_dissipative_term() -> None:
    """The body rate is I^-1 h + lambda h x I^-1 h (closed form of the model)."""
    inertia = np.diag([1.0, 2.0, 4.0])
    h = np.array([1.0, 2.0, 4.0])
    # w = I^-1 h = (1, 1, 1); h x w = (2 - 4, 4 - 1, 1 - 2) = (-2, 3, -1)
    expected = [1 - 0.5 * 2, 1 + 0.5 * 3, 1 - 0.5 * 1]
    np.testing.assert_allclose(dissipative_rate(h, inertia, 0.5), expected, rtol=1e-15)


@pytest.mark.parametrize("method", ["dop853", "rk45", "scipy-rk45"])
def test_invariant_work_limit_names_method_and_steps(method) -> None:
    """invariant: max_steps bounds the attempted steps of a dissipative run, in the kernels'
    (and scipy's) words; nothing partial comes back."""
    with pytest.raises(WorkLimitExceeded) as err:
        pr.propagate(
            inertia_B=[1.0, 2.0, 3.0], omega0_B=[1.0, 2.0, 3.0], dissipation=0.01,
            duration=100.0, step=0.1, max_steps=10, method=method,
        )  # fmt: skip
    msg = str(err.value)
    assert msg.startswith(f"{method}") and "max_steps = 10" in msg and "10 steps reached" in msg


def _heavy_dissipative(method: str):
    """A dissipative run of tens of seconds (~8e6 rad of rotation, 100x what a quiet machine
    does in the test's 0.3 s), work limit lifted."""
    return lambda token: pr.propagate(
        inertia_B=[4.0, 14.0, 15.0], omega0_B=[300.0, 3.0, 3.0], dissipation=1e-7,
        duration=1.0e5, step=100.0, method=method, max_steps=10**12, cancel=token,
    )  # fmt: skip


@pytest.mark.parametrize("method", ["dop853", "rk45"])
def test_invariant_cancel_from_another_thread_stops_a_dissipative_run(method) -> None:
    """invariant: a cancel set while the kernel runs stops it between chunks (issue 7: within
    100 ms; asserted with margin, tests/bounds.py), raising PropagationCancelled, nothing
    partial."""
    run = cancel_during(_heavy_dissipative(method), delay=0.3)
    assert run.alive_when_set, f"{method}: the compute is not heavy enough for this test"
    assert run.finished and isinstance(run.error, PropagationCancelled)
    assert run.result is None
    assert run.latency_s is not None and run.latency_s < CANCEL_S


def test_invariant_cancel_before_start() -> None:
    import threading

    token = threading.Event()
    token.set()
    with pytest.raises(PropagationCancelled):
        _heavy_dissipative("dop853")(token)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        (dict(dissipation=-1e-3), ValueError, r"dissipation: must be >= 0"),
        (dict(dissipation=math.nan), ValueError, r"dissipation: must be finite"),
        (dict(method="exact"), MethodNotApplicable, r"method 'exact' describes a rigid body"),
        (dict(torque_B=[0.0, 0.1, 0.0]), MethodNotApplicable, r"torque-free"),
        (dict(options={"max_step": 0.1}), MethodNotApplicable, r"method options \(max_step\)"),
        (dict(rtol=1e-20), ValueError, r"rtol must be a finite number >= "),
        (dict(atol=-1.0), ValueError, r"atol must be a positive"),
        (dict(duration=-1.0), ValueError, "duration must be a positive"),
        (dict(omega0_B=[1.0, 2.0]), ValueError, "omega0_B must have 3 components"),
        (dict(inertia_B=[1.0, 1.0, 3.0]), ValueError, "triangle"),
        (dict(q0=[0.0, 0.0, 0.0, 0.0]), ValueError, "q0"),
    ],
)
def test_bad_inputs_refused(kwargs, error, match) -> None:
    base = dict(
        inertia_B=[1.0, 2.0, 3.0],
        omega0_B=[1.0, 2.0, 3.0],
        dissipation=0.01,
        duration=10.0,
        step=0.1,
        method="dop853",
    )
    with pytest.raises(error, match=match):
        pr.propagate(**{**base, **kwargs})


def test_run_chunked_refuses_a_non_finite_dissipation() -> None:
    t = time_grid(duration=1.0, step=0.1)
    problem = Problem(t, np.array([0.0, 0.0, 0.0, 1.0]), np.ones(3), np.diag([1.0, 2.0, 3.0]))
    with pytest.raises(ValueError, match=r"dissipation must be a finite number"):
        rk_driver.run_chunked(
            dop853_module.KERNEL, problem, rtol=1e-10, atol=1e-10, max_step=np.inf,
            first_step=None, max_steps=None, cancel=None, chunk_work=100,
            dissipation=math.inf,
        )  # fmt: skip


def test_readout_and_poinsot_follow_the_relaxation_invariant(explorer_run) -> None:
    """invariant: the stability readout of the run goes from the minor-axis family (s near -1)
    across the separatrix to the major-axis family (s near +1) with T falling monotonically;
    Poinsot's plane keeps its normal (h_N fixed) and closes in on the centre (d = 2T/|h|)."""
    from attitude_lab.propagation.analysis.poinsot import poinsot_geometry
    from attitude_lab.propagation.analysis.stability import (
        FAMILY_MAJOR,
        FAMILY_MINOR,
        stability_readout,
    )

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
