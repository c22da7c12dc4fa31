"""Tests of propagation.analysis.stability: axis family, separatrix distance, nutation, flips
(issue 9 §2).

Oracles, named in each test:
* ``cross-implementation``: the flip period predicted by ``propagation.methods.exact.flip_period``
  (Jacobi closed form) against the one measured from ``rk45`` samples at default tolerances
  (sign changes of the intermediate-axis rate, Hermite-interpolated with Euler's equations);
  the readout's own closed-form osculating periods and ``1 - m`` against
  ``propagation.methods.exact``.
* ``closed form``: textbook cases (Vincenzi sec. 3; Landau & Lifshitz §37): a principal-axis
  spin has nutation 0; an axisymmetric body nutates at the constant ``tan theta = I_t |w_t| /
  (I_s |w_s|)``; the defining values of the separatrix distance (0, +1, -1).
* ``invariant``: the family agrees with the sign of ``h^2 - 2 T I2`` computed from
  ``numpy.linalg.eigvalsh``, independently of the code's principal frame.
"""

from __future__ import annotations

import math

import attitude_lab.propagation as pr
import numpy as np
import pytest
from attitude_lab.propagation.analysis.stability import (
    FAMILY_MAJOR,
    FAMILY_MINOR,
    FAMILY_NONE,
    FAMILY_SEPARATRIX,
    measure_flips,
    predicted_flip_times,
    stability_readout,
)
from attitude_lab.propagation.methods.exact import (
    classify_motion,
    flip_period,
    omega_period,
    torque_free_state,
)
from oracles import SEED_INERTIA
from scipy.spatial.transform import Rotation

DEFAULT_INERTIA = SEED_INERTIA
ROT = Rotation.from_euler("ZYX", [35.0, -20.0, 110.0], degrees=True).as_matrix()
ROT_INERTIA = ROT @ np.diag([2.0, 3.0, 4.5]) @ ROT.T


def principal(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.linalg.eigh(inertia)


def body_rate(inertia: np.ndarray, w_P) -> np.ndarray:
    """Body rates from principal-frame rates (eigh's axes, any sign)."""
    return principal(inertia)[1] @ np.asarray(w_P, float)


#: (id, inertia_B, principal-frame rates): several bodies, near and far from the separatrix.
FLIP_CASES = [
    ("123-near-major", np.diag([1.0, 2.0, 3.0]), [0.01, 2.0, 0.01]),
    ("123-near-minor", np.diag([1.0, 2.0, 3.0]), [0.02, 2.0, 0.005]),
    ("123-far-minor", np.diag([1.0, 2.0, 3.0]), [1.0, 0.5, 0.2]),
    ("123-far-major", np.diag([1.0, 2.0, 3.0]), [0.2, 0.5, 1.0]),
    ("default-near-major", DEFAULT_INERTIA, [0.002, 0.3, 0.006]),
    ("default-near-minor", DEFAULT_INERTIA, [0.006, 0.3, 0.002]),
    ("default-mid-minor", DEFAULT_INERTIA, [0.15, 0.2, 0.05]),
    ("rotated-tumble", ROT_INERTIA, [0.6, -0.4, 0.9]),
    ("rotated-very-near", ROT_INERTIA, [1e-4, 1.5, -3e-4]),
]


def d_minus_i2(inertia: np.ndarray, omega_B: np.ndarray) -> float:
    """Independent sign oracle: h^2 / (2T) - I2 with I2 from eigvalsh."""
    h = inertia @ omega_B
    return float(h @ h / (omega_B @ h) - np.linalg.eigvalsh(inertia)[1])


def test_flip_cases_cover_both_sides() -> None:
    signs = {np.sign(d_minus_i2(inertia, body_rate(inertia, w))) for _, inertia, w in FLIP_CASES}
    assert signs == {-1.0, 1.0}


@pytest.mark.parametrize(
    ("inertia", "w_P"), [c[1:] for c in FLIP_CASES], ids=[c[0] for c in FLIP_CASES]
)
def test_predicted_vs_measured_flip_period_cross_implementation(inertia, w_P) -> None:
    """cross-implementation: exact.flip_period (closed form) against the mean spacing of the
    interpolated sign changes of w2 in an rk45 trajectory at default tolerances, 1e-6
    relative; the predicted flip times match the measured crossings to 1e-6 periods."""
    w0 = body_rate(inertia, w_P)
    predicted = flip_period(inertia, w0)
    traj = pr.propagate(
        inertia_B=inertia,
        omega0_B=w0,
        duration=4.5 * predicted,
        step=predicted / 400.0,
        method="rk45",
    )
    readout = stability_readout(traj)
    fam = FAMILY_MAJOR if d_minus_i2(inertia, w0) > 0 else FAMILY_MINOR
    assert np.all(readout.family == fam)
    measured = readout.measured
    assert measured.ok and measured.status == "ok" and measured.n_crossings >= 4
    assert readout.predicted_flip_period_s == predicted
    assert abs(measured.period_s / predicted - 1.0) < 1e-6
    times = readout.predicted_flip_times
    assert times.shape == measured.crossing_times.shape
    np.testing.assert_allclose(measured.crossing_times, times, rtol=0, atol=1e-6 * predicted)
    # the osculating closed form of the readout agrees with exact's periods
    np.testing.assert_allclose(readout.flip_period_s, predicted, rtol=1e-8)
    np.testing.assert_allclose(readout.omega_period_s, omega_period(inertia, w0), rtol=1e-8)
    assert readout.predicted_omega_period_s == omega_period(inertia, w0)


def test_predicted_flip_times_before_and_after_epoch_closed_form() -> None:
    """closed form: predicted zeros are spaced by the flip period, also for a window before
    t0 and with t0 inside it; w2 of the exact solution vanishes there."""
    inertia, w0 = np.diag([1.0, 2.0, 3.0]), np.array([0.3, 1.0, 0.4])
    p = flip_period(inertia, w0)
    times = predicted_flip_times(inertia, w0, -30.0, 30.0, t0=0.0)
    np.testing.assert_allclose(np.diff(times), p, rtol=1e-12)
    assert times[0] - p < -30.0 <= times[0] and times[-1] <= 30.0 < times[-1] + p
    _, omega = torque_free_state(times, [0, 0, 0, 1.0], w0, inertia)
    assert np.max(np.abs(omega[:, 1])) < 1e-12 * np.max(np.abs(w0))


def test_not_enough_crossings() -> None:
    """Fewer than 3 sign changes: a clear 'not enough crossings' result, period nan."""
    inertia, w0 = np.diag([1.0, 2.0, 3.0]), np.array([0.01, 2.0, 0.01])
    traj = pr.propagate(inertia_B=inertia, omega0_B=w0, duration=15.0, step=0.01)
    m = stability_readout(traj).measured
    assert not m.ok and m.status == "not enough crossings" and math.isnan(m.period_s)
    assert 1 <= m.n_crossings < 3 and "not enough crossings" in m.message
    assert "3 are needed" in m.message


def test_axisymmetric_body_has_no_flips() -> None:
    traj = pr.propagate_scenario(pr.load_scenario("axisymmetric_spinner"))
    r = stability_readout(traj)
    assert r.body == "oblate" and r.measured.status == "no intermediate axis"
    assert math.isinf(r.predicted_flip_period_s) and r.predicted_flip_times.size == 0


@pytest.mark.parametrize(
    ("inertia", "k", "family", "s"),
    [
        (np.diag([1.0, 2.0, 3.0]), 2, FAMILY_MAJOR, 1.0),
        (np.diag([1.0, 2.0, 3.0]), 0, FAMILY_MINOR, -1.0),
        (DEFAULT_INERTIA, 2, FAMILY_MAJOR, 1.0),
        (ROT_INERTIA, 0, FAMILY_MINOR, -1.0),
    ],
)
def test_principal_axis_spin_has_zero_nutation_closed_form(inertia, k, family, s) -> None:
    """closed form: a spin about the major (minor) axis has nutation 0 and s = +1 (-1); the
    nutation stays 0 along an rk45 run of it."""
    axis = principal(inertia)[1][:, k]
    traj = pr.propagate(inertia_B=inertia, omega0_B=0.7 * axis, duration=20.0, step=0.1)
    r = stability_readout(traj)
    assert np.all(r.family == family) and np.all(r.nutation_axis == k)
    assert np.max(r.nutation) < 1e-9
    np.testing.assert_allclose(r.separatrix_distance, s, atol=1e-9)


@pytest.mark.parametrize(
    ("moments", "w0", "body"),
    [
        ([10.0, 10.0, 15.0], [math.sqrt(3) / 2, 0.0, 1.0], "oblate"),
        ([4.0, 9.0, 9.0], [1.2, 0.3, -0.5], "prolate"),
    ],
)
def test_axisymmetric_constant_nutation_closed_form(moments, w0, body) -> None:
    """closed form: tan theta = I_t |w_t| / (I_s |w_s|), constant along an rk45 run, about
    the symmetry axis (e3 oblate / major family, e1 prolate / minor family); the preset's
    theta is 30 deg."""
    traj = pr.propagate(inertia_B=moments, omega0_B=w0, duration=60.0, step=0.05)
    r = stability_readout(traj)
    k_s = 2 if body == "oblate" else 0
    i_s, i_t = moments[k_s], moments[1]
    w_s = abs(w0[k_s])
    w_t = math.hypot(*[w for j, w in enumerate(w0) if j != k_s])
    theta = math.atan2(i_t * w_t, i_s * w_s)
    assert r.body == body and np.all(r.nutation_axis == k_s)
    assert np.all(r.family == (FAMILY_MAJOR if body == "oblate" else FAMILY_MINOR))
    np.testing.assert_allclose(r.nutation, theta, rtol=1e-10)
    if body == "oblate":
        assert math.isclose(math.degrees(theta), 30.0, rel_tol=1e-12)
    # the osculating rate period is the body-cone period 2 pi I_t / |(I_s - I_t) w_s|
    np.testing.assert_allclose(
        r.omega_period_s, 2 * math.pi * i_t / abs((i_s - i_t) * w_s), rtol=1e-9
    )


def test_separatrix_distance_definition_and_one_minus_m_cross_implementation() -> None:
    """closed form: s = 0 on the separatrix (h1^2 (1/I1 - 1/I2) = h3^2 (1/I2 - 1/I3), here
    h3 = sqrt(3) h1 for moments 1, 2, 3), |s| <= 1 everywhere with the sign of D - I2;
    cross-implementation: 1 - m equals exact.classify_motion's."""
    inertia = np.diag([1.0, 2.0, 3.0])
    on_sep = stability_readout(omega_B=[1.0, 0.7, 1.0 / math.sqrt(3.0)], inertia_B=inertia)
    assert on_sep.family[()] == FAMILY_SEPARATRIX and on_sep.separatrix_distance[()] == 0.0
    rng = np.random.default_rng(9)
    for inertia in (np.diag([1.0, 2.0, 3.0]), DEFAULT_INERTIA, ROT_INERTIA):
        rates = rng.normal(size=(200, 3))
        r = stability_readout(omega_B=rates, inertia_B=inertia)
        assert np.all(np.abs(r.separatrix_distance) <= 1.0)
        signs = np.sign([d_minus_i2(inertia, w) for w in rates])
        np.testing.assert_array_equal(np.sign(r.separatrix_distance), signs)
        i1, i2, i3 = np.linalg.eigvalsh(inertia)
        d = r.D
        expected = np.where(d > i2, (d - i2) / (i3 - i2), (d - i2) / (i2 - i1))
        np.testing.assert_allclose(r.separatrix_distance, expected, rtol=1e-10, atol=1e-14)
        for w, m1 in zip(rates[:20], r.one_minus_m[:20], strict=True):
            assert math.isclose(m1, classify_motion(inertia, w)["one_minus_m"], rel_tol=1e-9)


def test_state_readout_and_at() -> None:
    r = stability_readout(omega_B=[0.01, 2.0, 0.01], inertia_B=[1.0, 2.0, 3.0])
    assert r.measured is None and r.T.shape == (1,)
    info = r.at(0)
    assert info["family"] == "major" and info["nutation_axis"] == 3
    assert info["flip_period_s"] == pytest.approx(r.predicted_flip_period_s, rel=1e-9)
    assert info["D_kgm2"] > 2.0


def test_torqued_trajectory_osculating_readout() -> None:
    """Under the seed_constant_torque preset's torque the readout is osculating: no flip times
    are predicted, and D, T change; the family of each sample agrees with the sign of D - I2
    (invariant)."""
    traj = pr.propagate_scenario(pr.load_scenario("seed_constant_torque"))
    r = stability_readout(traj)
    assert not r.torque_free and r.predicted_flip_times.size == 0
    assert np.ptp(r.T) > 0.1 * r.T[0]
    idx = np.arange(0, len(traj), 500)
    signs = np.sign([d_minus_i2(traj.inertia_B, traj.omega_B[i]) for i in idx])
    np.testing.assert_array_equal(np.where(r.family[idx] == FAMILY_MAJOR, 1.0, -1.0), signs)


def test_spherical_body_has_no_family() -> None:
    r = stability_readout(omega_B=[[0.1, 0.2, 0.3]], inertia_B=[2.0, 2.0, 2.0])
    assert r.body == "spherical" and r.family[0] == FAMILY_NONE and r.nutation[0] == 0.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(omega_B=[1.0, 2.0], inertia_B=[1.0, 2.0, 3.0]), r"omega_B must have shape"),
        (dict(omega_B=[0.0, 0.0, 0.0], inertia_B=[1.0, 2.0, 3.0]), r"T = 0"),
        (dict(omega_B=[[1.0, 2.0, 3.0]] * 3, inertia_B=[1.0, 2.0, 3.0], t=[0, 1]), r"t must have"),
        (dict(omega_B=[[1.0, 2.0, 3.0]] * 3, inertia_B=[1.0, 2.0, 3.0], t=[0, 2, 1]), "increasing"),
        (
            dict(omega_B=[1.0, 2.0, 3.0], inertia_B=[1.0, 2.0, 3.0], separatrix_rtol=-1),
            "separatrix",
        ),
        (dict(omega_B=[1.0, 2.0, np.inf], inertia_B=[1.0, 2.0, 3.0]), "finite"),
        (dict(omega_B=[1.0, 2.0, 3.0], inertia_B=[1.0, 2.0, 4.0]), "triangle"),
    ],
)
def test_bad_inputs_refused(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        stability_readout(**kwargs)


def test_measure_flips_bad_inputs_refused() -> None:
    with pytest.raises(ValueError, match=r"omega_B must have shape \(N, 3\)"):
        measure_flips([0.0], [1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="min_crossings"):
        measure_flips([0.0, 1.0], [[1.0, 2, 3]] * 2, [1.0, 2.0, 3.0], min_crossings=1)
    with pytest.raises(ValueError, match="torque_B"):
        measure_flips([0.0, 1.0], [[1.0, 2, 3]] * 2, [1.0, 2.0, 3.0], torque_B=[1.0, 2.0])


def test_invariant_predict_false_keeps_every_per_sample_figure() -> None:
    """predict=False skips only the first sample's exact analysis (the predictions): every
    per-sample array equals, bit for bit, that of the full readout of the same samples."""
    rng = np.random.default_rng(11)
    inertia = np.diag([2.0, 3.0, 4.5])
    w = rng.normal(size=(200, 3))
    full = stability_readout(omega_B=w, inertia_B=inertia, measure=False)
    fast = stability_readout(omega_B=w, inertia_B=inertia, measure=False, predict=False)
    for name in ("T", "h_norm", "D", "family", "separatrix_distance", "one_minus_m",
                 "nutation", "nutation_axis", "omega_period_s", "flip_period_s"):  # fmt: skip
        np.testing.assert_array_equal(getattr(fast, name), getattr(full, name), err_msg=name)
    assert math.isnan(fast.predicted_flip_period_s) and fast.predicted_flip_times.size == 0
    assert math.isfinite(full.predicted_omega_period_s)
