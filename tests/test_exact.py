"""Tests of propagation/methods/exact.py, the closed-form torque-free method ``"exact"``.

Oracles: ``cross`` = scipy ``solve_ivp(method="DOP853", rtol=1e-13, atol=1e-15)`` on the 7-state
ODE of Vincenzi sec. 1 (``dynamics.state_rhs``; the long runs use a scalar transcription of it
that is checked equal to ``state_rhs`` first, for speed); ``published`` = textbook formulas
written here (Landau & Lifshitz, Mechanics §37; the axisymmetric top of every spacecraft-dynamics
text); ``invariant`` = conservation laws and symmetries of the torque-free motion.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from attitude_lab.propagation import MethodNotApplicable, Problem, propagate
from attitude_lab.propagation.core.dynamics import angular_momentum_B, kinetic_energy, state_rhs
from attitude_lab.propagation.core.quaternion import (
    quat_multiply,
    quat_normalize,
    quat_rotate,
    rotation_angle_between,
)
from attitude_lab.propagation.methods.exact import (
    classify_motion,
    flip_period,
    omega_period,
    run,
    torque_free_state,
)
from oracles import SEED_INERTIA, SEED_OMEGA0, SEED_Q0, dop853_reference
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation
from scipy.special import ellipk, ellipkm1

Q0 = np.array([0.1, -0.2, 0.3, 0.9]) / np.linalg.norm([0.1, -0.2, 0.3, 0.9])
I123 = np.diag([1.0, 2.0, 3.0])


def _scalar_rhs(inertia: np.ndarray):
    """``dynamics.state_rhs`` (torque-free) transcribed to scalar float arithmetic (~5x faster)."""
    (a, b, c), (d, e, f), (g, h, i) = np.linalg.inv(inertia).tolist()
    (j11, j12, j13), (j21, j22, j23), (j31, j32, j33) = np.asarray(inertia, float).tolist()

    def rhs(t: float, y: np.ndarray) -> np.ndarray:
        x, yy, z, w, p, q, r = y.tolist()
        h1, h2, h3 = (
            j11 * p + j12 * q + j13 * r,
            j21 * p + j22 * q + j23 * r,
            j31 * p + j32 * q + j33 * r,
        )
        m1, m2, m3 = r * h2 - q * h3, p * h3 - r * h1, q * h1 - p * h2
        return np.array(
            [
                0.5 * (w * p + yy * r - z * q),
                0.5 * (w * q + z * p - x * r),
                0.5 * (w * r + x * q - yy * p),
                -0.5 * (x * p + yy * q + z * r),
                a * m1 + b * m2 + c * m3,
                d * m1 + e * m2 + f * m3,
                g * m1 + h * m2 + i * m3,
            ]
        )

    return rhs


def _dop853(t, q0, omega0, inertia, *, use_state_rhs=False, dense=False):
    """DOP853 reference at rtol 1e-13, atol 1e-15: (q (N,4) unit, omega (N,3), solution)."""
    inertia = np.asarray(inertia, float)
    if use_state_rhs:
        fun, args = state_rhs, (inertia,)
    else:
        fun, args = _scalar_rhs(inertia), ()
    return dop853_reference(t, q0, omega0, fun, args=args, dense=dense)


def _near_separatrix_major(one_minus_m: float) -> np.ndarray:
    """Rates for diag(1, 2, 3) in the major-axis family with the given textbook ``1 - k^2``.

    Landau & Lifshitz §37: ``k^2 = (I2-I1)(2EI3-M^2)/((I3-I2)(M^2-2EI1))``; with w1, w2 fixed,
    ``1-k^2 = 2 (3 w3^2 - w1^2)/(2 w2^2 + 6 w3^2)``, solved for w3.
    """
    w1, w2 = 0.3, 0.4
    w3 = math.sqrt((w1**2 + one_minus_m * w2**2) / (3.0 * (1.0 - one_minus_m)))
    return np.array([w1, w2, w3])


# ----------------------------------------------------------------------------------------------
# cross: exact vs DOP853
# ----------------------------------------------------------------------------------------------


def test_cross_scalar_rhs_is_state_rhs():
    rng = np.random.default_rng(1)
    for inertia in (SEED_INERTIA, I123, np.diag([3.0, 1.0, 2.0])):
        f = _scalar_rhs(inertia)
        for _ in range(20):
            x = rng.normal(size=7)
            np.testing.assert_allclose(
                f(0.0, x), state_rhs(0.0, x, inertia), rtol=1e-14, atol=1e-14
            )


# name, inertia, omega0, duration [s], attitude bound [rad], omega bound (relative to |omega0|)
CROSS_CASES = [
    ("major-axis", I123, [0.1, 0.2, 0.5], 100.0, 1e-11, 1e-12),
    ("minor-axis", I123, [0.5, 0.2, 0.1], 100.0, 1e-11, 1e-12),
    ("negative-rotation-major", I123, [0.1, -0.2, -0.5], 100.0, 1e-11, 1e-12),
    ("negative-rotation-minor", I123, [-0.5, -0.2, 0.1], 100.0, 1e-11, 1e-12),
    ("permuted-moments-312", np.diag([3.0, 1.0, 2.0]), [0.1, 0.5, 0.2], 100.0, 1e-11, 1e-12),
    ("axisymmetric-oblate", np.diag([1.0, 1.0, 2.0]), [0.3, 0.1, 0.5], 100.0, 1e-11, 1e-12),
    ("axisymmetric-prolate", np.diag([1.0, 2.0, 2.0]), [0.3, 0.1, 0.5], 100.0, 1e-11, 1e-12),
    ("spherical", np.diag([2.0, 2.0, 2.0]), [0.3, 0.1, 0.5], 100.0, 1e-11, 1e-12),
    ("pure-spin-intermediate", I123, [0.0, 0.3, 0.0], 100.0, 1e-11, 1e-12),
    # DOP853's own error is amplified by ~1/sqrt(1-m) per pass near the intermediate axis
    # (measured 5e-11 here; a 32-digit Taylor integration agreed with exact to 1e-14).
    ("near-separatrix-1e-6", I123, _near_separatrix_major(1e-6), 70.0, 5e-10, 5e-10),
    # On the separatrix the reference's error grows as exp(lambda t), lambda = 0.2145/s
    # (measured 5e-13 at 40 s, 1e-6 at 100 s), so the window is 40 s.
    ("separatrix-exact", np.diag([1.0, 2.0, 2.25]), [0.375, 0.25, 0.5], 40.0, 1e-11, 1e-11),
    (
        "separatrix-exact-negative",
        np.diag([1.0, 2.0, 2.25]),
        [-0.375, 0.25, 0.5],
        40.0,
        1e-11,
        1e-11,
    ),
]


@pytest.mark.parametrize("name, inertia, omega0, duration, att_tol, w_tol", CROSS_CASES)
def test_cross_dop853(name, inertia, omega0, duration, att_tol, w_tol):
    omega0 = np.asarray(omega0, float)
    t = np.linspace(0.0, duration, 41)
    q, w = torque_free_state(t, Q0, omega0, inertia)
    q_ref, w_ref, _ = _dop853(t, Q0, omega0, inertia)
    assert rotation_angle_between(q, q_ref).max() < att_tol
    assert np.abs(w - w_ref).max() / np.linalg.norm(omega0) < w_tol


def test_cross_dop853_full_inertia_tensor_state_rhs():
    """Products of inertia: the principal-frame composition order, against state_rhs itself."""
    t = np.linspace(0.0, 100.0, 21)
    q, w = torque_free_state(t, SEED_Q0, SEED_OMEGA0, SEED_INERTIA)
    q_ref, w_ref, _ = _dop853(
        t, quat_normalize(SEED_Q0), SEED_OMEGA0, SEED_INERTIA, use_state_rhs=True
    )
    assert rotation_angle_between(q, q_ref).max() < 1e-11
    assert np.abs(w - w_ref).max() / np.linalg.norm(SEED_OMEGA0) < 1e-12


@pytest.fixture(scope="module")
def seed_1000s():
    t = np.linspace(0.0, 1000.0, 101)
    q_ref, w_ref, _ = _dop853(t, quat_normalize(SEED_Q0), SEED_OMEGA0, SEED_INERTIA)
    return t, q_ref, w_ref


def test_cross_dop853_seed_1000s(seed_1000s):
    """Vincenzi's torque-free scenario over 1000 s (about 55 turns).

    Measured: attitude 3.5e-13 rad, omega 2.7e-14 relative. DOP853 at rtol 1e-13 is itself
    uncertain at that level (it differs from its rtol 1e-12 run by 5e-12 rad), so the bounds
    are set at 3e-12 rad and 3e-13.
    """
    t, q_ref, w_ref = seed_1000s
    q, w = torque_free_state(t, SEED_Q0, SEED_OMEGA0, SEED_INERTIA)
    assert rotation_angle_between(q, q_ref).max() < 3e-12
    assert np.abs(w - w_ref).max() / np.linalg.norm(SEED_OMEGA0) < 3e-13
    # omega at t = 1000 s alone (the elliptic argument reduction at large arguments)
    q_end, w_end = torque_free_state([1000.0], SEED_Q0, SEED_OMEGA0, SEED_INERTIA)
    np.testing.assert_allclose(w_end[0], w_ref[-1], rtol=0, atol=3e-13 * 0.35)


def test_cross_dop853_near_separatrix_1e10():
    """1-m = 1e-10: agreement within the first dwell, where DOP853 is still reliable.

    Near the separatrix DOP853 loses ~1/sqrt(1-m) = 1e5 in each pass by the intermediate axis; a
    32-digit Taylor integration (mpmath, offline) agreed with the closed form to 5e-15 rad over
    80 s here. Before the flip (40 s) the reference is good enough for 1e-10.
    """
    omega0 = _near_separatrix_major(1e-10)
    info = classify_motion(I123, omega0)
    assert info["regime"] == "major-axis"
    assert info["one_minus_m"] == pytest.approx(1e-10, rel=1e-5)
    t = np.linspace(0.0, 40.0, 21)
    q, w = torque_free_state(t, Q0, omega0, I123)
    q_ref, w_ref, _ = _dop853(t, Q0, omega0, I123)
    assert rotation_angle_between(q, q_ref).max() < 1e-10
    assert np.abs(w - w_ref).max() < 1e-10


# ----------------------------------------------------------------------------------------------
# published: textbook closed forms
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "moments, sym_axis",
    [((1200.0, 1200.0, 1500.0), 2), ((1500.0, 900.0, 900.0), 0)],
    ids=["oblate", "prolate"],
)
def test_published_axisymmetric_top(moments, sym_axis):
    """Axisymmetric torque-free top (e.g. Wie, Space Vehicle Dynamics and Control §6.4).

    With symmetry axis s, transverse moment I_T and axial I_S: w_s is constant; the transverse
    rates turn in the body at lambda = (I_S - I_T) w_s / I_T; the symmetry axis precesses about
    the fixed h at |h| / I_T with the constant nutation angle cos(theta) = I_S w_s / |h|; and the
    body spins relative to the precessing frame at (I_T - I_S) w_s / I_T (3-1-3 Euler angles of
    the body relative to a frame whose z is h).
    """
    inertia = np.diag(moments)
    i_s = moments[sym_axis]
    i_t = moments[(sym_axis + 1) % 3]
    omega0 = np.array([0.05, -0.03, 0.35]) if sym_axis == 2 else np.array([0.3, 0.05, -0.04])
    w_s = omega0[sym_axis]
    t = np.linspace(0.0, 200.0, 2001)
    q, w = torque_free_state(t, SEED_Q0, omega0, inertia)

    # rates: w_s constant, transverse part rotates by lambda t about the symmetry axis
    lam = (i_s - i_t) * w_s / i_t
    e_s = np.eye(3)[sym_axis]
    w_expected = Rotation.from_rotvec(np.outer(lam * t, e_s)).apply(omega0)
    np.testing.assert_allclose(w, w_expected, rtol=0, atol=1e-14)

    # precession and nutation of the symmetry axis about h_N
    h_n = Rotation.from_quat(quat_normalize(SEED_Q0)).apply(inertia @ omega0)
    h = np.linalg.norm(h_n)
    z = h_n / h
    x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r_np_n = np.array([x, y, z])  # N' (z along h) from N components
    r_n_b = Rotation.from_quat(q).as_matrix()
    # body frame relabelled so that its third axis is the symmetry axis (cyclic: proper)
    relabel = np.eye(3)[:, [(sym_axis + 1) % 3, (sym_axis + 2) % 3, sym_axis]]
    euler = Rotation.from_matrix(r_np_n @ r_n_b @ relabel).as_euler("ZXZ")  # intrinsic 3-1-3
    prec, nut, spin = np.unwrap(euler[:, 0]), euler[:, 1], np.unwrap(euler[:, 2])
    np.testing.assert_allclose(np.cos(nut), i_s * w_s / h, atol=1e-13)
    np.testing.assert_allclose(prec - prec[0], h / i_t * t, atol=1e-11)
    np.testing.assert_allclose(spin - spin[0], (i_t - i_s) * w_s / i_t * t, atol=1e-11)
    # omega period of the body cone
    assert omega_period(inertia, omega0) == pytest.approx(2.0 * math.pi / abs(lam), rel=1e-14)
    assert flip_period(inertia, omega0) == math.inf


def _landau_period(moments, omega):
    """Landau & Lifshitz §37: period of omega, written from the textbook (I1 < I2 < I3).

    M^2 > 2 E I2: T = 4 K(k) sqrt(I1 I2 I3 / ((I3 - I2)(M^2 - 2 E I1))),
    k^2 = (I2 - I1)(2 E I3 - M^2) / ((I3 - I2)(M^2 - 2 E I1));
    M^2 < 2 E I2: the same with I1 and I3 interchanged. (The combinations M^2 - 2 E I_k are
    evaluated in exact rational arithmetic from the float data, since near the separatrix their
    float rounding alone moves K by 1e-11 (1-m = 1e-6) to 1e-7 (1-m = 1e-10); and
    1 - k^2 = (I3 - I1)(M^2 - 2 E I2) / ((I3 - I2)(M^2 - 2 E I1)) is passed to ellipkm1.)
    """
    i1, i2, i3 = moments

    def m2_minus_2e(ik):
        w2 = [Fraction(float(x)) ** 2 for x in omega]
        big_m2 = sum(Fraction(i) ** 2 * x for i, x in zip(moments, w2, strict=True))
        two_e = sum(Fraction(i) * x for i, x in zip(moments, w2, strict=True))
        return float(big_m2 - two_e * Fraction(ik))

    if m2_minus_2e(i2) < 0.0:
        i1, i3 = i3, i1
    k2 = (i2 - i1) * (-m2_minus_2e(i3)) / ((i3 - i2) * m2_minus_2e(i1))
    kc2 = (i3 - i1) * m2_minus_2e(i2) / ((i3 - i2) * m2_minus_2e(i1))
    big_k = ellipk(k2) if kc2 > 0.5 else ellipkm1(kc2)
    return 4.0 * big_k * math.sqrt(i1 * i2 * i3 / ((i3 - i2) * m2_minus_2e(i1)))


@pytest.mark.parametrize(
    "omega0",
    [
        [0.1, 0.2, 0.5],
        [0.5, 0.2, 0.1],
        [-0.5, 0.2, -0.1],
        _near_separatrix_major(1e-6),
        _near_separatrix_major(1e-10),
    ],
    ids=["major", "minor", "minor-negative", "sep-1e-6", "sep-1e-10"],
)
def test_published_omega_period_landau(omega0):
    p = _landau_period((1.0, 2.0, 3.0), omega0)
    assert omega_period(I123, omega0) == pytest.approx(p, rel=1e-13)
    assert flip_period(I123, omega0) == pytest.approx(p / 2.0, rel=1e-13)


def _zero_crossings(sol, t_end, component, n_grid=20001):
    grid = np.linspace(0.0, t_end, n_grid)
    values = sol.sol(grid)[4 + component]
    idx = np.nonzero(np.sign(values[1:]) != np.sign(values[:-1]))[0]
    return np.array(
        [brentq(lambda s: sol.sol(s)[4 + component], grid[i], grid[i + 1], xtol=1e-14) for i in idx]
    )


@pytest.mark.parametrize(
    "inertia, omega0, rtol",
    [
        (I123, [0.1, 0.2, 0.5], 1e-10),
        # Dzhanibekov: spin near the intermediate axis, 1 - m = 8e-6
        (I123, [1e-3, 0.5, 1e-3], 1e-8),
        (SEED_INERTIA, SEED_OMEGA0, 1e-10),
    ],
    ids=["major", "dzhanibekov", "seed"],
)
def test_published_flip_period_dop853_zero_crossings(inertia, omega0, rtol):
    """Flip period = time between successive zero crossings of the intermediate-axis rate;
    omega period = time between crossings in the same direction (two flips)."""
    omega0 = np.asarray(omega0, float)
    p = omega_period(inertia, omega0)
    t_end = 2.6 * p
    _, _, sol = _dop853(np.array([0.0, t_end]), Q0, omega0, inertia, dense=True)
    moments, axes = np.linalg.eigh(inertia)
    # intermediate-axis rate, in body components (a component of the body rates when diagonal)
    if np.count_nonzero(inertia - np.diag(np.diag(inertia))) == 0:
        comp = int(np.argsort(np.diag(inertia))[1])
        crossings = _zero_crossings(sol, t_end, comp)
    else:
        e2 = axes[:, 1]
        grid = np.linspace(0.0, t_end, 20001)
        vals = e2 @ sol.sol(grid)[4:]
        idx = np.nonzero(np.sign(vals[1:]) != np.sign(vals[:-1]))[0]
        crossings = np.array(
            [brentq(lambda s: e2 @ sol.sol(s)[4:], grid[i], grid[i + 1], xtol=1e-14) for i in idx]
        )
    assert len(crossings) >= 5
    np.testing.assert_allclose(np.diff(crossings), flip_period(inertia, omega0), rtol=rtol)
    np.testing.assert_allclose(crossings[2:] - crossings[:-2], p, rtol=rtol)


def test_published_periods_undefined_are_inf():
    sep = ([1.0, 2.0, 2.25], [0.375, 0.25, 0.5])
    spins = [(I123, [0.4, 0.0, 0.0]), (I123, [0.0, 0.4, 0.0]), (I123, [0.0, 0.0, -0.4])]
    for inertia, omega0 in [sep, *spins, (np.diag([2.0, 2.0, 2.0]), [0.1, 0.2, 0.3])]:
        assert omega_period(inertia, omega0) == math.inf
        assert flip_period(inertia, omega0) == math.inf
    assert classify_motion(*sep)["regime"] == "separatrix"
    # transverse pure spin of an axisymmetric body: omega constant
    assert omega_period(np.diag([1.0, 1.0, 2.0]), [0.3, 0.4, 0.0]) == math.inf


# ----------------------------------------------------------------------------------------------
# invariants
# ----------------------------------------------------------------------------------------------


INVARIANT_CASES = [
    ("seed", SEED_INERTIA, SEED_OMEGA0),
    ("minor-axis", I123, np.array([0.5, 0.2, 0.1])),
    ("near-separatrix-1e-10", I123, _near_separatrix_major(1e-10)),
    ("separatrix", np.diag([1.0, 2.0, 2.25]), np.array([0.375, 0.25, 0.5])),
    ("oblate", np.diag([1200.0, 1200.0, 1500.0]), np.array([0.05, -0.03, 0.35])),
]


@pytest.mark.parametrize("name, inertia, omega0", INVARIANT_CASES)
def test_invariant_conservation_1000s(name, inertia, omega0):
    """T, |h| and h_N constant to 1e-13 relative, |q| = 1, over 1000 s sampled every 0.1 s."""
    t = np.arange(10001) * 0.1
    q, w = torque_free_state(t, SEED_Q0, omega0, inertia)
    energy = kinetic_energy(w, inertia)
    h_b = angular_momentum_B(w, inertia)
    h_n = quat_rotate(q, h_b)
    h0 = np.linalg.norm(inertia @ omega0)
    assert np.ptp(energy) / energy[0] < 1e-13
    assert np.ptp(np.linalg.norm(h_b, axis=1)) / h0 < 1e-13
    assert np.abs(h_n - h_n[0]).max() / h0 < 1e-13
    assert np.abs(np.linalg.norm(q, axis=1) - 1.0).max() < 1e-15
    np.testing.assert_allclose(q[0], quat_normalize(SEED_Q0), atol=1e-15)
    np.testing.assert_allclose(w[0], omega0, atol=1e-16 * np.linalg.norm(omega0) * 10)


@pytest.mark.parametrize("name, inertia, omega0", INVARIANT_CASES)
def test_invariant_q_continuous_and_pointwise(name, inertia, omega0):
    """q(t) is a continuous function of t: no sign jumps on a dense grid, and any sampling
    (sparse, reversed) gives the same values, sign included."""
    t = np.linspace(0.0, 300.0, 30001)
    q, w = torque_free_state(t, SEED_Q0, omega0, inertia)
    step = np.linalg.norm(np.diff(q, axis=0), axis=1)
    rate = np.linalg.norm(w, axis=1).max()
    assert step.max() < 0.5 * rate * (t[1] - t[0]) * 1.01
    sparse = t[::997][::-1]
    q_s, w_s = torque_free_state(sparse, SEED_Q0, omega0, inertia)
    np.testing.assert_allclose(q_s, q[::997][::-1], rtol=0, atol=1e-14)
    np.testing.assert_allclose(w_s, w[::997][::-1], rtol=0, atol=1e-16)


def test_invariant_body_frame_change():
    """The same motion described in a rotated body frame B' (R_BB' = S): q_B'N = q_BN ⊗ q_S,
    inertia_B' = S^T I S, omega_B' = S^T omega_B. Checks the principal-frame composition order."""
    s_rot = Rotation.from_rotvec([0.4, -1.1, 0.7])
    s = s_rot.as_matrix()
    t = np.linspace(-50.0, 300.0, 351)
    q, w = torque_free_state(t, SEED_Q0, SEED_OMEGA0, SEED_INERTIA)
    q2, w2 = torque_free_state(
        t,
        quat_multiply(quat_normalize(SEED_Q0), s_rot.as_quat()),
        s.T @ SEED_OMEGA0,
        s.T @ SEED_INERTIA @ s,
    )
    assert rotation_angle_between(q2, quat_multiply(q, s_rot.as_quat())).max() < 1e-12
    np.testing.assert_allclose(w2, w @ s, atol=1e-14)


@pytest.mark.parametrize("name, inertia, omega0", INVARIANT_CASES)
def test_invariant_time_translation(name, inertia, omega0):
    """Restarting from the state at t1 reproduces the motion (forwards and backwards in time).

    On the separatrix the restart state, rounded to floats, lies off the separatrix by ~1e-16,
    and that offset grows as exp(lambda |t - t1|) (lambda = 0.2145/s): the window is kept short.
    """
    t1, t = 123.4, np.linspace(-200.0, 400.0, 61)
    if name == "separatrix":
        t1, t = 5.0, np.linspace(-20.0, 30.0, 51)
    q, w = torque_free_state(t, SEED_Q0, omega0, inertia)
    q1, w1 = torque_free_state([t1], SEED_Q0, omega0, inertia)
    q_r, w_r = torque_free_state(t, q1[0], w1[0], inertia, t0=t1)
    assert rotation_angle_between(q_r, q).max() < 1e-12
    np.testing.assert_allclose(w_r, w, atol=1e-13 * np.linalg.norm(omega0))


# ----------------------------------------------------------------------------------------------
# dispatcher, errors
# ----------------------------------------------------------------------------------------------


def test_cross_dispatcher_propagate_exact():
    """``propagate(method="exact")`` end to end against DOP853 (not against torque_free_state,
    which would compare the closed form with itself)."""
    traj = propagate(
        inertia_B=SEED_INERTIA,
        omega0_B=SEED_OMEGA0,
        q0=SEED_Q0,
        duration=100.0,
        step=0.5,
        method="exact",
    )
    np.testing.assert_allclose(traj.t, np.arange(201) * 0.5, rtol=0, atol=1e-12)
    q_ref, w_ref, _ = _dop853(traj.t, quat_normalize(SEED_Q0), SEED_OMEGA0, SEED_INERTIA)
    assert traj.method == "exact"
    assert rotation_angle_between(traj.q, q_ref).max() < 1e-11
    assert np.abs(traj.omega_B - w_ref).max() / np.linalg.norm(SEED_OMEGA0) < 1e-12
    np.testing.assert_allclose(traj.q[0], quat_normalize(SEED_Q0), rtol=0, atol=1e-15)
    assert traj.diagnostics["percent_variation_T"] < 1e-11
    assert traj.diagnostics["h_N_drift"] < 1e-13
    assert traj.diagnostics["n_fev"] == 0
    assert traj.diagnostics["exact_regime"] == "major-axis"
    assert any("regime major-axis" in note for note in traj.diagnostics["notes"])


def test_method_not_applicable_with_torque():
    message = (
        "method 'exact' is the torque-free closed form; this scenario has a torque: "
        "use 'rk45' or 'slewing'"
    )
    for torque in ([0.0, 0.5, 0.05], lambda t, q, w: np.zeros(3)):
        with pytest.raises(MethodNotApplicable) as info:
            propagate(
                inertia_B=SEED_INERTIA,
                omega0_B=SEED_OMEGA0,
                torque_B=torque,
                duration=10.0,
                step=1.0,
                method="exact",
            )
        assert str(info.value) == message
    # an all-zero constant torque is torque-free
    traj = propagate(
        inertia_B=SEED_INERTIA,
        omega0_B=SEED_OMEGA0,
        torque_B=[0, 0, 0],
        duration=10.0,
        step=1.0,
        method="exact",
    )
    assert len(traj) == 11


def test_run_contract_and_ignored_tolerances():
    problem = Problem(
        np.linspace(5.0, 15.0, 11), quat_normalize(SEED_Q0), SEED_OMEGA0, SEED_INERTIA
    )
    result = run(problem, rtol=1e-9)
    assert result.q.shape == (11, 4) and result.omega_B.shape == (11, 3)
    np.testing.assert_allclose(result.q[0], problem.q0, atol=1e-15)  # initial state at t[0]
    assert any("ignored" in note for note in result.notes)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        # Anchored patterns naming the field and the rule (a bare "t" would match any message).
        (dict(axisym_rtol=-1.0), r"^axisym_rtol must be a number in \[0, 0\.1\]"),
        (dict(axisym_rtol=float("nan")), r"^axisym_rtol must be a number in \[0, 0\.1\]"),
        (dict(t=np.zeros((2, 2))), r"^t must be a 1-D array of times"),
        (dict(t=[0.0, float("inf")]), r"^t must be finite"),
        (dict(omega0_B=[0.1, 0.2]), r"^omega0_B must have 3 components"),
        (dict(q0=[0.0, 0.0, 0.0, 0.0]), r"^q0 has zero norm"),
        (dict(inertia_B=[1.0, 1.0, 3.0]), r"^inertia_B violates the triangle inequality"),
    ],
)
def test_rejects_invalid_input(kwargs, field):
    args = dict(t=[0.0, 1.0], q0=SEED_Q0, omega0_B=SEED_OMEGA0, inertia_B=SEED_INERTIA)
    args.update(kwargs)
    rtol = args.pop("axisym_rtol", 1e-12)
    with pytest.raises(ValueError, match=field):
        torque_free_state(
            args["t"], args["q0"], args["omega0_B"], args["inertia_B"], axisym_rtol=rtol
        )
