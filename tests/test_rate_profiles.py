"""Tests of propagation.scenarios.rate_profiles: Patera's prescribed rate histories (Tables 1-2,
Section 5).

Oracles: the classical torque-free axisymmetric solution and DOP853 at rtol 1e-13 on
``q_dot = 1/2 q ⊗ omega(t)`` (cross); numerical quadrature and finite differences of the
closed-form rates (cross); the paper's Table 2 claims (published); the forms of eqs. 37/38/47
agreeing (invariant).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from attitude_lab.propagation.core.quaternion import (
    quat_multiply,
    quat_normalize,
    rotation_angle_between,
)
from attitude_lab.propagation.scenarios import rate_profiles as rp
from oracles import PATERA_TABLE1, PATERA_TABLE2, classical_axisymmetric, patera_table2_rhs
from scipy.integrate import quad, solve_ivp

EPS = np.finfo(float).eps

# The paper's tables, typed in independently of the module's copy (tests/oracles.py).
TABLE1, TABLE2 = PATERA_TABLE1, PATERA_TABLE2


def roundoff(angle_max: float) -> float:
    return 64.0 * EPS * (1.0 + angle_max)


def test_published_module_tables_match_the_paper():
    for case, row in TABLE1.items():
        assert rp.PATERA_TABLE1[case] == pytest.approx(row, abs=0)
        duration, prof = rp.table1_profile(case)
        assert duration == row[0] and prof.theta == pytest.approx(math.radians(row[1]))
    for case, row in TABLE2.items():
        assert rp.PATERA_TABLE2[case] == pytest.approx(row, abs=0)
    assert rp.TABLE2_DURATION == 40.0


@pytest.mark.parametrize("case", [1, 2])
def test_published_table2_constant_rate_cases_match_classical_solution(case):
    # With w1 = w2 = 0 the profile is the torque-free motion of diag(I_T, I_T, I_S); the
    # classical solution (tests/oracles.py): the body precesses about h_N at |h|/I_T and spins
    # about its axis k at (I_T - I_S)/I_T * omega_3.
    theta, w0, _, _, _, i_t, i_s = TABLE2[case]
    prof = rp.table2_profile(case)
    t = np.linspace(0.0, 40.0, 401)
    q0 = quat_normalize([0.2, -0.1, 0.3, 0.9])
    omega0 = prof.omega_B(0.0)[0]
    classical, _ = classical_axisymmetric(np.diag([i_t, i_t, i_s]), omega0, q0, t)
    q = prof.exact_quaternion(t, q0)
    assert np.max(rotation_angle_between(q, classical)) < 1e-12
    th = math.radians(theta)
    assert np.allclose(omega0, w0 * np.array([math.sin(th), 0.0, math.cos(th)]))  # eq. 27


@pytest.mark.parametrize("case", [3, 4, 5])
def test_published_table2_time_varying_cases_match_dop853(case):
    # Time-dependent magnitude: exact because alpha stays proportional to omega (eq. 30).
    # First 4 s of the 40 s (DOP853 at rtol 1e-13 over 40 s takes tens of seconds; the
    # benchmark does all of it with --verify).
    theta, w0, w1, w2, w3, i_t, i_s = TABLE2[case]
    prof = rp.table2_profile(case)
    t = np.linspace(0.0, 4.0, 41)
    sol = solve_ivp(
        patera_table2_rhs(math.radians(theta), (w0, w1, w2, w3), i_t, i_s),
        (0.0, 4.0),
        [0.0, 0.0, 0.0, 1.0],
        method="DOP853",
        rtol=1e-13,
        atol=1e-14,
        t_eval=t,
    )
    assert np.max(rotation_angle_between(prof.exact_quaternion(t), sol.y.T)) < 1e-10
    assert np.max(np.abs(np.linalg.norm(prof.exact_quaternion(t), axis=-1) - 1.0)) < 4 * EPS


@pytest.mark.parametrize("case", sorted(TABLE2))
def test_invariant_table2_eq37_eq38_pivot_agree_over_40s(case):
    prof = rp.table2_profile(case)
    t = np.linspace(0.0, 40.0, 801)
    q37 = prof.exact_quaternion(t, form="37")
    tol = roundoff(float(np.max(np.abs(prof.Delta(t))) + np.max(np.abs(prof.Omega(t)))))
    for form in ("38", "pivot", "47"):
        assert np.max(rotation_angle_between(q37, prof.exact_quaternion(t, form=form))) < tol


@pytest.mark.parametrize(
    "prof",
    [
        rp.ConingProfile(math.radians(10.0), (10.0, 0.5, 1.0, 5.0)),
        rp.ConingProfile(math.radians(130.0), (-3.0, 0.2, 0.0, 0.0)),
        rp.table2_profile(3),
        rp.AxisymmetricProfile(math.radians(50.0), (2.5, 0.4, 0.5, 6.0), 30.0, 10.0, (1, 1, 0)),
        rp.FixedAxisSlewProfile(math.radians(60.0), (3.0, 0.5)),
    ],
    ids=["coning", "coning-obtuse", "table2-3", "axisym-tilted-axis", "fixed-axis"],
)
def test_cross_profiles_exact_quaternion_against_dop853(prof):
    # Starting at t = 0.5 s with an arbitrary q0 also checks q(t) = q0 ⊗ U(t0)^-1 ⊗ U(t).
    t = np.linspace(0.5, 2.5, 9)
    q0 = quat_normalize([0.3, 0.1, -0.2, 0.9])
    sol = solve_ivp(
        lambda tt, q: 0.5 * quat_multiply(q, np.append(prof.omega_B(tt)[0], 0.0)),
        (t[0], t[-1]),
        q0,
        method="DOP853",
        rtol=1e-13,
        atol=1e-14,
        t_eval=t,
    )
    assert np.max(rotation_angle_between(prof.exact_quaternion(t, q0), sol.y.T)) < 1e-11


@pytest.mark.parametrize(
    "prof",
    [
        rp.ConingProfile(0.4, (2.0, 0.3, 0.5, 3.0)),
        rp.AxisymmetricProfile(1.0, (2.0, 0.3, 0.5, 3.0), 20.0, 10.0),
        rp.FixedAxisSlewProfile(0.7, (2.0, 0.3, 0.5, 3.0)),
    ],
    ids=["coning", "axisymmetric", "fixed-axis"],
)
def test_cross_integrals_and_derivatives_against_quadrature(prof):
    t_end = 2.7
    speed = quad(lambda s: np.linalg.norm(prof.omega_B(s)[0]), 0.0, t_end, epsabs=1e-13)[0]
    if hasattr(prof, "lam"):
        assert abs(prof.lam(t_end)[0] - speed) < 1e-11  # lambda = ∫|omega| (w stays > 0)
    if hasattr(prof, "alpha_B"):
        slew = quad(lambda s: np.linalg.norm(prof.alpha_B(s)[0]), 0.0, t_end, epsabs=1e-13)[0]
        assert abs(abs(prof.Omega(t_end)[0]) - slew) < 1e-11  # Omega = ∫alpha (eqs. 19, 34)
        psi = quad(
            lambda s: np.linalg.norm(prof.alpha_B(s)[0] + prof.omega_B(s)[0]),
            0.0,
            t_end,
            epsabs=1e-13,
        )[0]
        assert abs(prof.Delta(t_end)[0] - psi) < 1e-11  # Delta = ∫|alpha + omega| (24, 36)
    ts = np.array([0.3, 1.1, 2.2])
    h = 1e-5
    fd = (prof.omega_B(ts + h) - prof.omega_B(ts - h)) / (2 * h)
    assert np.max(np.abs(fd - prof.omega_dot_B(ts))) < 1e-7


def test_invariant_coning_geometry_eqs_51_53_54():
    eps = 0.6
    prof = rp.ConingProfile(eps, (3.0, 0.2, 0.4, 2.0))
    t = np.linspace(0.0, 3.0, 7)
    omega = prof.omega_B(t)
    alpha = prof.slew_rate(t)
    tight = {"rtol": 1e-14, "atol": 1e-14}
    np.testing.assert_allclose(
        np.linalg.norm(omega, axis=-1), 2 * alpha * math.sin(eps / 2), **tight
    )  # eq. 51
    cos_theta = omega[:, 2] / np.linalg.norm(omega, axis=-1)
    np.testing.assert_allclose(np.arccos(cos_theta), math.pi / 2 - eps / 2, **tight)  # eq. 53
    a_dir = (prof.alpha_B(t) + omega) / alpha[:, None]  # eq. 54: alpha A(t), |A| = 1, eps to -z
    np.testing.assert_allclose(np.linalg.norm(a_dir, axis=-1), 1.0, **tight)
    np.testing.assert_allclose(a_dir[:, 2], -math.cos(eps), **tight)


def test_cross_axisymmetric_profile_from_body_moments_about_x():
    prof = rp.AxisymmetricProfile(math.radians(40.0), (3.0, 0.1, 0.0, 0.0)).with_inertia(
        [15.0, 10.0, 10.0]
    )
    assert (prof.I_T, prof.I_S) == (10.0, 15.0)
    assert prof.axis_B == (1.0, 0.0, 0.0)
    omega0 = prof.omega_B(0.0)[0]
    assert math.degrees(math.acos(omega0[0] / np.linalg.norm(omega0))) == pytest.approx(40.0)
    with pytest.raises(ValueError, match="not axisymmetric"):
        rp.AxisymmetricProfile(0.5, (1.0,)).with_inertia([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="with_inertia"):
        rp.AxisymmetricProfile(0.5, (1.0,)).omega_B(0.0)


# --------------------------------------------------------------------------------------------
# profile_from_mapping
# --------------------------------------------------------------------------------------------


def test_invariant_profile_from_mapping_valid():
    prof = rp.profile_from_mapping(
        {"profile": "coning", "epsilon_deg": 10.0, "w": [10.0, 0.5, 1.0, 5.0]}
    )
    assert isinstance(prof, rp.ConingProfile)
    assert prof.epsilon == pytest.approx(math.radians(10.0)) and prof.w == (10.0, 0.5, 1.0, 5.0)
    prof = rp.profile_from_mapping(
        {
            "profile": "patera_axisymmetric",
            "theta_deg": 60,
            "w": [45, 2, 1, 25],
            "I_T": 20,
            "I_S": 10,
        }
    )
    assert (prof.I_T, prof.I_S) == (20.0, 10.0) and prof.complete
    prof = rp.profile_from_mapping(
        {"profile": "patera_axisymmetric", "theta_deg": 60, "w": [45]},
        principal_moments=[20.0, 20.0, 10.0],
    )
    assert (prof.I_T, prof.I_S, prof.axis_B, prof.w) == (20.0, 10.0, (0, 0, 1), (45, 0, 0, 0))
    prof = rp.profile_from_mapping({"profile": "patera_axisymmetric", "theta_deg": 60, "w": [4]})
    assert not prof.complete  # completed from the body by propagate_prescribed


@pytest.mark.parametrize(
    ("mapping", "kwargs", "message"),
    [
        ({}, {}, "kinematics.profile: required"),
        ({"profile": "spin"}, {}, "kinematics.profile: must be one of"),
        ({"profile": "coning", "w": [1]}, {}, "kinematics.epsilon_deg: required"),
        ({"profile": "coning", "epsilon_deg": 180, "w": [1]}, {}, r"epsilon_deg: must be in \(0"),
        ({"profile": "coning", "epsilon_deg": "10", "w": [1]}, {}, "epsilon_deg: must be a num"),
        ({"profile": "coning", "epsilon_deg": 10}, {}, "kinematics.w: required"),
        ({"profile": "coning", "epsilon_deg": 10, "w": []}, {}, "kinematics.w: must be a list"),
        ({"profile": "coning", "epsilon_deg": 10, "w": [1, 2, 3, 4, 5]}, {}, "kinematics.w:"),
        ({"profile": "coning", "epsilon_deg": 10, "w": [1, True]}, {}, "kinematics.w:"),
        ({"profile": "coning", "epsilon_deg": 10, "w": [1], "I_T": 3}, {}, "kinematics.I_T: unk"),
        (
            {"profile": "patera_axisymmetric", "theta_deg": 0.0, "w": [1]},
            {},
            r"kinematics.theta_deg: must be in \(0, 180\)",
        ),
        (
            {"profile": "patera_axisymmetric", "theta_deg": 30, "w": [1], "I_T": 2},
            {},
            "kinematics.I_S: required together",
        ),
        (
            {"profile": "patera_axisymmetric", "theta_deg": 30, "w": [1], "I_T": 2, "I_S": -1},
            {},
            "kinematics.I_S: must be a positive",
        ),
        (
            {"profile": "patera_axisymmetric", "theta_deg": 30, "w": [1]},
            {"principal_moments": [1.0, 2.0, 3.0]},
            "kinematics.I_T: required",
        ),
    ],
)
def test_invariant_profile_from_mapping_errors_name_the_key(mapping, kwargs, message):
    with pytest.raises(ValueError, match=message):
        rp.profile_from_mapping(mapping, **kwargs)


def test_invariant_profile_from_mapping_custom_where():
    with pytest.raises(ValueError, match=r"^scenario\.kin\.theta_deg: must be in \(0, 180\)"):
        rp.profile_from_mapping(
            {"profile": "patera_axisymmetric", "theta_deg": 200, "w": [1]},
            where="scenario.kin",
        )


# --------------------------------------------------------------------------------------------
# propagate_prescribed
# --------------------------------------------------------------------------------------------


@pytest.mark.slow  # every method: ~2 s on its own
def test_cross_propagate_prescribed_all_methods():
    # Oracle: DOP853 at rtol 1e-13 on Table 2 case 3's rates written out in tests/oracles.py, not
    # the profile's own closed form (which the "slewing"/"exact" paths evaluate).
    theta, w0, w1, w2, w3, i_t, i_s = TABLE2[3]
    prof = rp.table2_profile(3)
    t = np.linspace(0.0, 1.0, 101)
    q0 = quat_normalize([0.1, 0.0, 0.2, 1.0])
    inertia = np.diag([20.0, 20.0, 10.0])
    sol = solve_ivp(
        patera_table2_rhs(math.radians(theta), (w0, w1, w2, w3), i_t, i_s),
        (0.0, 1.0),
        q0,
        method="DOP853",
        rtol=1e-13,
        atol=1e-14,
        t_eval=t,
    )
    exact = sol.y.T
    trajs = {
        m: rp.propagate_prescribed(prof, t=t, q0=q0, inertia_B=inertia, method=m)
        for m in ("slewing", "exact", "rk45", "scipy-rk45")
    }
    for m, traj in trajs.items():
        assert traj.method == m and len(traj) == 101
        assert traj.diagnostics["prescribed_profile"] == "patera_axisymmetric"
        assert "not meaningful" in traj.diagnostics["notes"][1]
        assert np.allclose(np.linalg.norm(traj.q, axis=-1), 1.0, atol=1e-15)
        assert np.all(np.sum(traj.q[1:] * traj.q[:-1], axis=-1) >= 0.0)
        assert np.allclose(traj.omega_B, prof.omega_B(t), atol=1e-15)
    assert np.max(rotation_angle_between(trajs["slewing"].q, exact)) < 1e-11
    assert np.max(rotation_angle_between(trajs["exact"].q, exact)) < 1e-11
    assert np.max(rotation_angle_between(trajs["rk45"].q, exact)) < 1e-9
    assert np.max(rotation_angle_between(trajs["scipy-rk45"].q, exact)) < 1e-7
    errors = []
    for f in (2e3, 8e3):
        traj = rp.propagate_prescribed(
            prof, t=t, q0=q0, inertia_B=inertia, method="standard", options={"frequency_hz": f}
        )
        errors.append(np.max(rotation_angle_between(traj.q, exact)))
    assert errors[1] < errors[0] / 3.0


def test_invariant_implied_torque_vanishes_for_torque_free_profile():
    # Table 2 case 1 with the body it describes is torque-free: I omega_dot + omega x I omega = 0.
    prof = rp.table2_profile(1)
    t = np.linspace(0.0, 2.0, 21)
    traj = rp.propagate_prescribed(prof, t=t, inertia_B=[10.0, 10.0, 15.0], method="slewing")
    assert np.max(np.abs(traj.torque_B)) < 1e-10 * 10.0 * 60.0**2
    assert traj.diagnostics["h_N_drift"] < 1e-13
    traj = rp.propagate_prescribed(rp.table2_profile(3), t=t, inertia_B=[20, 20, 10])
    assert np.max(np.abs(traj.torque_B)) > 1.0  # a time-varying |omega| needs a torque


def test_invariant_propagate_prescribed_completes_profile_from_body():
    prof = rp.profile_from_mapping({"profile": "patera_axisymmetric", "theta_deg": 60, "w": [45]})
    t = np.linspace(0.0, 1.0, 11)
    traj = rp.propagate_prescribed(prof, t=t, inertia_B=np.diag([20.0, 20.0, 10.0]))
    full = rp.AxisymmetricProfile(math.radians(60), (45.0,), 20.0, 10.0)
    assert np.max(rotation_angle_between(traj.q, full.exact_quaternion(t))) < 1e-14
    with pytest.raises(ValueError, match="not axisymmetric"):
        rp.propagate_prescribed(prof, t=t, inertia_B=np.diag([1.0, 2.0, 3.0]))


@pytest.mark.parametrize(
    ("method", "options", "message"),
    [
        ("euler", None, "unknown method 'euler'"),
        ("slewing", {"frequency_hz": 10.0}, "options.frequency_hz: not an option"),
        ("standard", {"frequency_hz": -1.0}, "options.frequency_hz: must be a positive"),
        ("standard", {"sample": "end"}, "sample"),
        ("rk45", {"integrator": "LSODA"}, "options.integrator"),
        ("rk45", {"rtol": 0.0}, "options.rtol"),
        # Below 100 eps scipy would only warn and clip: refused instead.
        ("scipy-rk45", {"rtol": 1e-20}, r"^options\.rtol: must be >= 2\.22e-14 \(100 eps\)"),
    ],
)
def test_invariant_propagate_prescribed_bad_input(method, options, message):
    prof = rp.ConingProfile(0.2, (1.0,))
    with pytest.raises(ValueError, match=message):
        rp.propagate_prescribed(
            prof, t=[0.0, 1.0], inertia_B=np.eye(3), method=method, options=options
        )
