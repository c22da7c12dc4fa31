"""Methods "rk45" (compiled Dormand-Prince) and "scipy-rk45" (scipy reference).

Oracles: the textbook closed form of torque-free axisymmetric motion (written here from the
formulas, with scipy's Rotation for the compositions, and itself checked against a tight
DOP853 solve); conservation laws and the momentum/energy balances under torque (Vincenzi
secs. 3-4); scipy's RK45 (same algorithm, same step control); scipy's Rotation for the
sensor-to-body initial attitude (Vincenzi sec. 3).
"""

from __future__ import annotations

import numpy as np
import pytest
from attitude_lab.propagation import propagate
from attitude_lab.propagation.core.dynamics import inertial_torque, state_rhs
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from attitude_lab.propagation.dispatch import run_problem
from attitude_lab.propagation.methods.base import Problem, time_grid
from attitude_lab.propagation.methods.rk45 import DEFAULT_ATOL, DEFAULT_RTOL, run, run_scipy
from oracles import SEED_INERTIA, SEED_OMEGA0, SEED_Q0
from scipy.integrate import simpson, solve_ivp
from scipy.spatial.transform import Rotation

# Vincenzi's torque-free scenario (Vincenzi sec. 3; the scenarios preset has the same values).
SEED_TORQUE = np.array([0.0, 0.5, 0.05])  # constant-torque case (Vincenzi sec. 4)
C_SENSOR_TO_BODY = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])

# Vincenzi sec. 3 figures [%] and our 10x-better targets.
SEED_PV_T = 1.72e-8
SEED_PV_H = 6.74e-9


def _seed_traj(duration=1000.0, step=0.1, **kwargs):
    return propagate(
        inertia_B=SEED_INERTIA,
        omega0_B=SEED_OMEGA0,
        q0=SEED_Q0,
        duration=duration,
        step=step,
        **kwargs,
    )


# --------------------------------------------------------------------------------------------
# Independent oracle: torque-free axisymmetric rigid body (textbook closed form)
# --------------------------------------------------------------------------------------------


def axisymmetric_exact(t, i_t, i_s, s_B, q0, omega0_B):
    """Exact torque-free motion of a body with transverse moment ``i_t`` and axial ``i_s``.

    Symmetry axis ``s_B`` (unit, body components); inertia ``I = i_t 1 + (i_s - i_t) s s^T``.
    Euler's equations give ``omega . s = const`` and the transverse rate rotating about ``s`` in
    the body at ``lam = (i_s - i_t) / i_t * (omega . s)``: with ``s = z``,
    ``w1' = -lam w2, w2' = +lam w1``, so ``omega_B(t) = Rot(s, lam t) omega_B(0)``.
    Attitude (active R(q): body -> inertial, scalar-last Hamilton): the body precesses about the
    fixed ``h_N`` at ``|h| / i_t`` while spinning relative to the precessing frame about ``s`` at
    ``-lam``: ``q(t) = q_prec(t) ⊗ q0 ⊗ q_spin(t)``. Check: ``omega_B = h_B / i_t - lam s``
    is the body rate of that composition and equals ``omega`` since ``h_B = i_t omega +
    (i_s - i_t)(omega . s) s``; ``R(q) h_B(t) = R_prec h_N = h_N`` is constant.
    """
    s = np.asarray(s_B, float) / np.linalg.norm(s_B)
    inertia = i_t * np.eye(3) + (i_s - i_t) * np.outer(s, s)
    r0 = Rotation.from_quat(q0)
    h_n = r0.apply(inertia @ omega0_B)
    h = np.linalg.norm(h_n)
    lam = (i_s - i_t) / i_t * float(omega0_B @ s)
    prec = Rotation.from_rotvec(np.outer(t * h / i_t, h_n / h))
    spin = Rotation.from_rotvec(np.outer(-lam * t, s))
    q = (prec * r0 * spin).as_quat()  # scipy: (a * b) applies b first, R(a) R(b)
    omega = Rotation.from_rotvec(np.outer(lam * t, s)).apply(omega0_B)
    return inertia, q, omega


# Two axisymmetric cases: symmetry axis along body z, and along a tilted body direction.
AXI_CASES = {
    "z-axis": dict(i_t=1200.0, i_s=1500.0, s_B=[0.0, 0.0, 1.0], omega0_B=[0.05, -0.03, 0.35]),
    "tilted": dict(i_t=900.0, i_s=600.0, s_B=[0.3, -0.5, 0.81], omega0_B=[0.2, 0.1, -0.25]),
}
AXI_Q0 = Rotation.from_rotvec([0.4, -1.1, 0.7]).as_quat()


@pytest.mark.parametrize("case", sorted(AXI_CASES))
def test_published_axisymmetric_oracle_matches_tight_dop853(case):
    # Guards the oracle itself: it agrees with DOP853 to ~2e-13 rad, while flipping the sign of
    # lam or swapping the composition order gives errors of 2-3 rad.
    c = AXI_CASES[case]
    t = np.linspace(0.0, 60.0, 61)
    inertia, q_ex, w_ex = axisymmetric_exact(
        t, c["i_t"], c["i_s"], c["s_B"], AXI_Q0, np.array(c["omega0_B"])
    )
    sol = solve_ivp(
        state_rhs,
        (0.0, 60.0),
        np.concatenate([AXI_Q0, c["omega0_B"]]),
        method="DOP853",
        t_eval=t,
        rtol=1e-13,
        atol=1e-14,
        args=(inertia,),
    )
    q_num = sol.y[:4].T / np.linalg.norm(sol.y[:4].T, axis=1, keepdims=True)
    assert np.max(rotation_angle_between(q_num, q_ex)) < 1e-10
    np.testing.assert_allclose(sol.y[4:].T, w_ex, atol=1e-12)


@pytest.mark.parametrize("case", sorted(AXI_CASES))
def test_published_axisymmetric_attitude_error_rk45(case):
    # 1000 s at the default tolerances: attitude error below 1e-9 rad (measured 4e-12 rad for
    # the z-axis case and 3e-11 rad for the tilted one; 1.5e-9 and 1.8e-9 rad at rtol=atol=1e-10).
    c = AXI_CASES[case]
    t = time_grid(duration=1000.0, step=0.1)
    inertia, q_ex, w_ex = axisymmetric_exact(
        t, c["i_t"], c["i_s"], c["s_B"], AXI_Q0, np.array(c["omega0_B"])
    )
    traj = propagate(inertia_B=inertia, omega0_B=c["omega0_B"], q0=AXI_Q0, t=t, method="rk45")
    assert np.max(rotation_angle_between(traj.q, q_ex)) < 1e-9
    assert np.max(np.abs(traj.omega_B - w_ex)) < 1e-11


# --------------------------------------------------------------------------------------------
# Invariants: conservation without torque, balance laws with torque
# --------------------------------------------------------------------------------------------


def test_invariant_torque_free_conservation_beats_seed_tenfold():
    traj = _seed_traj()
    d = traj.diagnostics
    # Vincenzi sec. 3: 1.72e-8 % (T), 6.74e-9 % (|h|). Ours must be 10x better.
    assert d["percent_variation_T"] <= SEED_PV_T / 10
    assert d["percent_variation_h"] <= SEED_PV_H / 10
    assert d["h_N_drift"] < 1e-11  # h_N constant in the inertial frame
    assert d["max_quat_norm_error"] < 1e-9  # not renormalised inside the integrator
    assert d["n_steps"] > 0 and d["n_fev"] == 2 + 6 * (d["n_steps"] + d["n_rejected"])


def test_invariant_constant_body_torque_balances():
    # With M_B constant: dT/dt = omega . M and dh_N/dt = R(q) M_B. Integrate the right sides
    # over the 0.1 s samples (Simpson) and compare with the propagated changes.
    traj = _seed_traj(duration=200.0, torque_B=SEED_TORQUE)
    d = traj.diagnostics
    assert d["percent_variation_T"] > 1.0 and d["percent_variation_h"] > 1.0
    assert d["h_N_drift"] > 1e-2
    t = traj.t
    dT = simpson(traj.omega_B @ SEED_TORQUE, x=t)
    np.testing.assert_allclose(traj.T[-1] - traj.T[0], dT, rtol=1e-7)
    m_n = Rotation.from_quat(traj.q).apply(SEED_TORQUE)
    dh = simpson(m_n, x=t, axis=0)
    np.testing.assert_allclose(traj.h_N[-1] - traj.h_N[0], dh, rtol=1e-7, atol=1e-6)
    # A torque along the momentum (the dominant y axis here): |h| grows.
    assert traj.h_norm[-1] > traj.h_norm[0] + 50.0
    assert np.all(np.diff(traj.h_norm) > 0.0)


@pytest.mark.slow  # 2-4 s each on their own
@pytest.mark.parametrize("method", ["rk45", "scipy-rk45"])
def test_invariant_inertial_torque_callable_hN_linear(method):
    # A torque fixed in the inertial frame: h_N(t) = h_N(0) + M_N t exactly (callable path).
    m_n = np.array([0.3, -0.2, 0.4])
    traj = _seed_traj(duration=100.0, step=1.0, torque_B=inertial_torque(m_n), method=method)
    expected = traj.h_N[0] + traj.t[:, None] * m_n
    np.testing.assert_allclose(traj.h_N, expected, rtol=0, atol=1e-9 * np.linalg.norm(expected[0]))
    assert traj.diagnostics["max_quat_norm_error"] < 1e-10
    if method == "rk45":
        assert any("callable torque" in n for n in traj.diagnostics["notes"])


# --------------------------------------------------------------------------------------------
# Cross: compiled kernel vs scipy's RK45 (same algorithm, same step control)
# --------------------------------------------------------------------------------------------


@pytest.mark.slow  # scipy's Python stepper as the oracle: seconds on its own
@pytest.mark.parametrize("torque", [None, SEED_TORQUE], ids=["torque-free", "constant-torque"])
def test_cross_rk45_matches_scipy_rk45(torque):
    kw = dict(duration=100.0, step=0.1, torque_B=torque)
    ours = _seed_traj(method="rk45", **kw)
    ref = _seed_traj(method="scipy-rk45", **kw)
    # Same steps and evaluations: the step control is identical, not merely similar.
    assert ours.diagnostics["n_steps"] == ref.diagnostics["n_steps"]
    assert ours.diagnostics["n_fev"] == ref.diagnostics["n_fev"]
    assert ours.diagnostics["n_rejected"] == ref.diagnostics["n_rejected"]
    # Rounding-level agreement (measured ~1e-13 over 100 s).
    assert np.max(rotation_angle_between(ours.q, ref.q)) < 1e-11
    assert np.max(np.abs(ours.omega_B - ref.omega_B)) < 1e-12


@pytest.mark.parametrize(
    "opts",
    [{"rtol": 1e-6, "atol": 1e-9}, {"max_step": 0.05}, {"rtol": 1e-8, "first_step": 1e-3}],
    ids=["loose", "max_step", "first_step"],
)
def test_cross_rk45_options_match_scipy_rk45(opts):
    # Loose tolerances make the controller reject steps; max_step/first_step are honoured.
    t = time_grid(duration=20.0, step=0.5)
    problem = Problem(t, SEED_Q0 / np.linalg.norm(SEED_Q0), SEED_OMEGA0, SEED_INERTIA, SEED_TORQUE)
    ours = run(problem, **opts)
    sol = solve_ivp(
        state_rhs,
        (0.0, 20.0),
        np.concatenate([problem.q0, SEED_OMEGA0]),
        method="RK45",
        t_eval=t,
        args=(SEED_INERTIA, SEED_TORQUE),
        **{"rtol": DEFAULT_RTOL, "atol": DEFAULT_ATOL, **opts},
    )
    assert ours.n_fev == sol.nfev
    np.testing.assert_allclose(ours.q, sol.y[:4].T, atol=1e-11)
    np.testing.assert_allclose(ours.omega_B, sol.y[4:].T, atol=1e-12)
    if "max_step" in opts:
        assert ours.n_steps >= 20.0 / opts["max_step"]
    if opts.get("rtol", 0.0) >= 1e-8:
        assert ours.extra["n_rejected"] > 0  # the rejection branch was exercised


def test_cross_rk45_scipy_rk45_same_defaults():
    p = Problem(
        time_grid(duration=2.0, step=1.0),
        SEED_Q0 / np.linalg.norm(SEED_Q0),
        SEED_OMEGA0,
        SEED_INERTIA,
    )
    assert run(p).extra["rtol"] == run_scipy(p).extra["rtol"] == DEFAULT_RTOL
    assert run(p).extra["atol"] == run_scipy(p).extra["atol"] == DEFAULT_ATOL


# --------------------------------------------------------------------------------------------
# Cross: the sensor-frame initial attitude (Vincenzi sec. 3)
# --------------------------------------------------------------------------------------------


def test_cross_sensor_frame_initial_attitude_propagation():
    from attitude_lab.propagation.core.conversions import quat_to_dcm

    q_s = Rotation.from_rotvec([0.2, -0.9, 1.3]).as_quat()
    kw = dict(inertia_B=SEED_INERTIA, omega0_B=SEED_OMEGA0, duration=20.0, step=0.5)
    via_sensor = propagate(q0=q_s, sensor_to_body=C_SENSOR_TO_BODY, **kw)
    via_dcm = propagate(dcm0=C_SENSOR_TO_BODY @ quat_to_dcm(q_s), **kw)
    assert np.max(rotation_angle_between(via_sensor.q, via_dcm.q)) < 1e-12
    # Independent check of the initial body attitude with scipy: dcm_BN = C_BS dcm_SN.
    dcm_bn = C_SENSOR_TO_BODY @ Rotation.from_quat(q_s).as_matrix().T
    q_b = Rotation.from_matrix(dcm_bn.T).as_quat()
    assert rotation_angle_between(via_sensor.q[0], q_b) < 1e-12


# --------------------------------------------------------------------------------------------
# Bad input
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "opts, msg",
    [
        ({"rtol": 1e-17}, "rtol must be"),
        ({"rtol": np.nan}, "rtol must be"),
        ({"atol": 0.0}, "atol must be"),
        ({"max_step": 0.0}, "max_step must be"),
        ({"first_step": 5.0}, "first_step must be"),
        ({"first_step": -1.0}, "first_step must be"),
        ({"first_step": "soon"}, "^first_step must be a number; got 'soon'"),
        ({"rtol": "tight"}, "^rtol must be a number; got 'tight'"),
        ({"max_step": None}, "^max_step must be a number; got None"),
    ],
)
def test_invalid_options_messages(opts, msg):
    p = Problem(
        time_grid(duration=2.0, step=1.0), np.array([0.0, 0.0, 0.0, 1.0]), SEED_OMEGA0, SEED_INERTIA
    )
    with pytest.raises(ValueError, match=msg):
        run(p, **opts)
    if "first_step" not in opts:
        with pytest.raises(ValueError, match=msg):
            run_scipy(p, **opts)


def test_invalid_option_name_via_dispatcher():
    p = Problem(
        time_grid(duration=2.0, step=1.0), np.array([0.0, 0.0, 0.0, 1.0]), SEED_OMEGA0, SEED_INERTIA
    )
    with pytest.raises(ValueError, match="does not accept"):
        run_problem(p, method="scipy-rk45", options={"first_step": 0.1})
