"""Tests of viewer.panels.readouts: the Physics and Conventions readouts, flip markers, gimbal
shading.

Oracles, named in each test:
* ``independent``: the readout's numbers (parsed back from its markdown) against values the
  test computes itself from the trajectory (``T = 1/2 w . I w``, ``|h| = |I w|``, the moments
  from ``numpy.linalg.eigvalsh``) or from scipy's ``Rotation`` (DCM, Euler angles, attitudes
  at known singular points, the round-trip rotation angle).
* ``cross-implementation``: the flip period predicted by ``propagation.methods.exact.flip_period``
  against the one measured from the rk45 samples, both as the page shows them.
* ``invariant``: the extra plot series leave the plotted lines unchanged and mark exactly the
  flip times; the gimbal band is where scipy's middle angle is within the threshold.
"""

from __future__ import annotations

import math
import re

import attitude_lab.propagation as pr
import numpy as np
import pytest
from attitude_lab.propagation.analysis.stability import stability_readout
from attitude_lab.propagation.core.conversions import EULER_SEQUENCES, GIMBAL_LOCK_THRESHOLD
from attitude_lab.propagation.methods.exact import flip_period
from attitude_lab.viewer.compute.display import prepare_display, with_plots
from attitude_lab.viewer.compute.readouts import (
    GIMBAL_WARN_DEG,
    READOUT_SAMPLES,
    TUMBLE_DISTANCE,
    PhysicsData,
    compute_physics,
    conventions_markdown,
    conventions_values,
    flip_marker_series,
    gimbal_distance_deg,
    gimbal_zone_series,
    physics_markdown,
)
from attitude_lab.viewer.panels.readouts import ReadoutController, with_extra_series
from scipy.spatial.transform import Rotation

NUM = r"([-+]?\d+(?:\.\d*)?(?:e[-+]?\d+)?)"


def number_after(text: str, label: str) -> float:
    """The first number after ``label`` in ``text``."""
    m = re.search(re.escape(label) + r"\s*" + NUM, text)
    assert m is not None, f"{label!r} not in\n{text}"
    return float(m.group(1))


def vector_after(text: str, label: str, n: int) -> np.ndarray:
    m = re.search(re.escape(label) + r"\s*\[([^\]]*)\]", text)
    assert m is not None, f"{label!r} not in\n{text}"
    values = np.array([float(v) for v in m.group(1).split(",")])
    assert values.shape == (n,)
    return values


@pytest.fixture(scope="module")
def dzhanibekov():
    return prepare_display(pr.load_scenario("dzhanibekov"))


def scipy_seq(sequence: str) -> str:
    """Our "ijk" as scipy's intrinsic axis letters ("IJK" in upper case)."""
    return sequence.translate(str.maketrans("123", "XYZ"))


def scipy_quat(sequence: str, angles_deg) -> np.ndarray:
    """q_BN of Euler angles by scipy: our C = from_euler("IJK").as_matrix().T, so the same
    Rotation as from_quat(q_BN) (docs/conventions.md)."""
    return Rotation.from_euler(scipy_seq(sequence), angles_deg, degrees=True).as_quat()


# ---- physics ---------------------------------------------------------------------------------


@pytest.mark.parametrize("t", [0.0, 7.3, 33.33, 60.0])
def test_physics_T_h_D_family_independent(dzhanibekov, t) -> None:
    """independent: T, |h|, D and the moments in the text equal the test's own computation at
    the sample it names, which is within half a readout spacing of t (at most READOUT_SAMPLES
    evenly spaced samples have a readout); the family follows the sign of D - I2."""
    traj = dzhanibekov.trajectory
    text = physics_markdown(dzhanibekov.readouts, t)
    shown = number_after(text, "at t =")
    i = int(np.argmin(np.abs(traj.t - shown)))
    spacing = (traj.t[-1] - traj.t[0]) / (min(READOUT_SAMPLES, traj.t.size) - 1)
    assert abs(traj.t[i] - t) <= 0.5 * spacing + float(np.max(np.diff(traj.t)))
    w = traj.omega_B[i]
    inertia = np.asarray(traj.inertia_B)
    T = 0.5 * w @ inertia @ w
    h = float(np.linalg.norm(inertia @ w))
    moments = np.linalg.eigvalsh(inertia)
    assert number_after(text, "at t =") == pytest.approx(traj.t[i], abs=0.005)
    assert number_after(text, "T =") == pytest.approx(T, rel=1e-6)
    assert number_after(text, "|h| =") == pytest.approx(h, rel=1e-6)
    assert number_after(text, "D = h²/2T =") == pytest.approx(h * h / (2 * T), rel=1e-6)
    for k, name in enumerate(("I_min =", "I_mid =", "I_max =")):
        assert number_after(text, name) == pytest.approx(moments[k], rel=1e-5)
    family = "major" if h * h / (2 * T) > moments[1] else "minor"
    assert f"family: **{family}**" in text
    s = number_after(text, "separatrix distance s =")
    d = h * h / (2 * T)
    width = moments[2] - moments[1] if d > moments[1] else moments[1] - moments[0]
    expected = (d - moments[1]) / width  # the definition in propagation.analysis.stability
    assert s == pytest.approx(expected, rel=1e-3)
    assert "tumbling" in text  # |s| ~ 2.5e-5: the Dzhanibekov preset hugs the separatrix


@pytest.mark.parametrize("name", ["seed_torque_free", "seed_constant_torque", "dzhanibekov"])
def test_physics_matches_the_vectorised_stability_readout_cross_implementation(name) -> None:
    """cross-implementation: the one-sample figures shown (family, s, nutation, periods) and
    the per-run ones (predicted flip times, measured period) equal the vectorised
    propagation.analysis.stability.stability_readout of the whole trajectory, torque-free and
    torqued. Flip times are marked only next to the separatrix (|s| < TUMBLE_DISTANCE): the
    seed (s ~ +0.96, a nutating major-axis spin) has none, the Dzhanibekov preset all of them."""
    p = prepare_display(pr.load_scenario(name))
    ref = stability_readout(p.trajectory)
    s0 = float(ref.separatrix_distance[0])
    if abs(s0) < TUMBLE_DISTANCE:
        assert ref.predicted_flip_times.size > 0
        np.testing.assert_array_equal(p.readouts.flip_times, ref.predicted_flip_times)
    else:
        assert p.readouts.flip_times.size == 0
    assert p.readouts.measured_flip_period_s == ref.measured.period_s
    assert p.readouts.conservative == ref.torque_free  # no dissipation in these presets
    for i in (0, 1234, len(p.trajectory) - 1):
        text = physics_markdown(p.readouts, float(p.trajectory.t[i]))
        at = ref.at(int(np.argmin(np.abs(p.trajectory.t - number_after(text, "at t =")))))
        assert f"family: **{at['family']}**" in text
        s = number_after(text, "separatrix distance s =")
        assert s == pytest.approx(at["separatrix_distance"], rel=1e-3)
        nutation = number_after(text, f"nutation (h from e{at['nutation_axis']}):")
        assert nutation == pytest.approx(at["nutation_deg"], abs=1e-3)
        assert number_after(text, "rate period:") == pytest.approx(at["omega_period_s"], rel=1e-6)
        if abs(s) >= TUMBLE_DISTANCE:
            axis = "major axis e3" if at["family"] == "major" else "minor axis e1"
            assert f"no flips: the motion circles the {axis}" in text
            assert "flip period" not in text and "next predicted flip" not in text
        else:
            assert "tumbling" in text and "no flips" not in text


def test_stable_spins_show_no_flip_but_say_why() -> None:
    """Issue 20.2: a stable major-axis spin (the lesson preset, ~1 deg of nutation) showed
    predicted-flip lines; a minor-axis spin likewise. Oracle: the separatrix distance of the
    initial state (stability_readout) is far from 0, so neither marks a flip."""
    for name, axis in (("lesson_major_axis", "major axis e3"), ("lesson_minor_axis", "minor")):
        p = prepare_display(pr.load_scenario(name))
        assert abs(stability_readout(p.trajectory).separatrix_distance[0]) > TUMBLE_DISTANCE
        assert p.readouts.flip_times.size == 0
        text = physics_markdown(p.readouts, 1.0)
        assert f"no flips: the motion circles the {axis}" in text, text
        assert "predicted flip" not in text


def test_dissipative_run_predicts_no_flip_times() -> None:
    """Energy dissipation without torque (Explorer 1, propagation.methods.dissipation): T decays, so
    the closed form from t = 0 does not hold; no flip times are marked and the flip period is
    called osculating; T shown is the run's (the rigid rate's, not the frame rate's)."""
    inertia = np.diag([10.0, 12.0, 15.0])
    w0 = np.array([2.0, 0.01, 0.01])
    h0 = float(np.linalg.norm(inertia @ w0))
    traj = pr.propagate(
        inertia_B=inertia,
        omega0_B=w0,
        dissipation=0.05 / (h0 * h0 * (1 / 10 - 1 / 15)),
        duration=60.0,
        step=0.1,
        method="dop853",
    )
    data = compute_physics(traj)
    assert not data.conservative and data.flip_times.size == 0
    text = physics_markdown(data, 50.0)
    assert "next predicted flip" not in text and "flip period predicted" not in text
    assert number_after(text, "T =") == pytest.approx(traj.T[500], rel=1e-6)
    assert traj.T[500] < (1.0 - 1e-5) * traj.T[0]  # energy left: not conservative


def test_dissipative_run_near_the_separatrix_calls_the_closed_form_osculating() -> None:
    """Issue 20.2: under dissipation the readout printed "relative difference 2.4e+00" between
    the osculating closed form and the measured flips, which reads as a failure. Oracle: the
    Explorer 1 lesson's own run, at the sample where its separatrix distance is smallest (it
    crosses from minor- to major-axis spin): tumbling, the closed form called osculating, no
    comparison printed."""
    p = prepare_display(pr.load_scenario("lesson_explorer1"))
    ref = stability_readout(p.trajectory)
    k = int(np.argmin(np.abs(ref.separatrix_distance)))
    assert abs(ref.separatrix_distance[k]) < TUMBLE_DISTANCE and not p.readouts.conservative
    text = physics_markdown(p.readouts, float(p.trajectory.t[k]))
    assert "tumbling" in text and "osculating flip period at t:" in text, text
    assert "predicts nothing" in text
    assert "relative difference" not in text and "flip period predicted" not in text


def test_physics_flip_periods_cross_implementation(dzhanibekov) -> None:
    """cross-implementation: the predicted flip period shown is exact.flip_period of the
    initial state; the measured one (rk45 samples) agrees with it to 1e-6 relative."""
    s = dzhanibekov.scenario
    predicted = flip_period(s.inertia_B, s.omega0_B)
    text = physics_markdown(dzhanibekov.readouts, 10.0)
    shown_pred = number_after(text, "flip period predicted:")
    shown_meas = number_after(text, "flip period measured:")
    assert shown_pred == pytest.approx(predicted, rel=1e-6)
    assert abs(shown_meas / predicted - 1.0) < 1e-6
    assert "(torque-free from t = 0)" in text
    assert number_after(text, "next predicted flip: t =") == pytest.approx(17.04, abs=0.01)


def test_physics_nutation_of_axisymmetric_preset_closed_form() -> None:
    """independent: the axisymmetric preset's nutation is tan th = I_t |w_t| / (I_s |w_s|)."""
    p = prepare_display(pr.load_scenario("axisymmetric_spinner"))
    w = p.trajectory.omega_B[0]
    moments = np.linalg.eigvalsh(np.asarray(p.trajectory.inertia_B))
    theta = math.degrees(math.atan2(moments[0] * math.hypot(w[0], w[1]), moments[2] * abs(w[2])))
    text = physics_markdown(p.readouts, 3.0)
    assert number_after(text, "nutation (h from e3):") == pytest.approx(theta, abs=2e-3)
    assert "oblate body" in text and "flip period" not in text


def test_physics_body_at_rest_is_a_message_not_an_error() -> None:
    traj = pr.propagate(inertia_B=[1.0, 2.0, 3.0], omega0_B=[0.0, 0.0, 0.0], duration=1.0, step=0.1)
    data = compute_physics(traj)
    assert isinstance(data, PhysicsData) and "T = 0" in data.error
    assert "no readout" in physics_markdown(data, 0.5)
    assert "computing" in physics_markdown(None, 0.0)


def test_prepared_carries_the_physics_through_with_plots(dzhanibekov) -> None:
    again = with_plots(dzhanibekov, euler_sequence="313", unwrap=False)
    assert again.readouts is dzhanibekov.readouts and again.euler_sequence == "313"


# ---- conventions -----------------------------------------------------------------------------


@pytest.mark.parametrize("sequence", EULER_SEQUENCES)
def test_conventions_values_independent(sequence) -> None:
    """independent: dcm_BN = scipy's from_quat(q).as_matrix().T, the Euler angles are scipy's
    intrinsic ones (same ranges away from lock), xyzw / wxyz the same quaternion; the
    round-trip error is at rounding level and equals scipy's angle between q and the
    rotation of the shown angles."""
    rng = np.random.default_rng(int(sequence))
    for q in Rotation.random(20, random_state=rng).as_quat():
        text = conventions_markdown(q, sequence, 1.0)
        v = conventions_values(q, sequence)
        np.testing.assert_allclose(vector_after(text, "q_BN (xyzw) =", 4), q, atol=1e-6)
        np.testing.assert_allclose(
            vector_after(text, "wxyz (viser) =", 4), [q[3], q[0], q[1], q[2]], atol=1e-6
        )
        dcm = Rotation.from_quat(q).as_matrix().T
        np.testing.assert_allclose(v["dcm_BN"], dcm, atol=1e-14)
        block = text.split("```")[1].strip().splitlines()
        shown = np.array([[float(x) for x in row.strip().strip("[]").split(",")] for row in block])
        np.testing.assert_allclose(shown, dcm, atol=1e-6)
        ref = Rotation.from_quat(q).as_euler(scipy_seq(sequence), degrees=True)
        if float(gimbal_distance_deg(ref[1], sequence)) > 1.0:
            angles = [number_after(text, f"{a} =") for a in ("a1", "a2", "a3")]
            np.testing.assert_allclose(angles, ref, atol=1e-4)
        rt = (
            Rotation.from_euler(scipy_seq(sequence), v["euler_deg"], degrees=True).inv()
            * Rotation.from_quat(q)
        ).magnitude()
        assert v["roundtrip_rad"] < 1e-14 and rt < 1e-14
        assert number_after(text, "round trip q → DCM → Euler → q:") < 1e-14


@pytest.mark.parametrize("sequence", ["321", "123", "132", "313", "121"])
def test_roundtrip_error_at_the_lock_threshold_independent(sequence) -> None:
    """independent: a hair inside the lock threshold the lock rule (a3 = 0) changes the
    attitude by an amount far above rounding; the readout's round-trip angle equals scipy's
    angle between q and the rotation of the returned angles."""
    proper = sequence[0] == sequence[2]
    delta = 0.5 * GIMBAL_LOCK_THRESHOLD  # rad from the singular value: lock is declared
    a2 = math.degrees(delta) if proper else 90.0 - math.degrees(delta)
    q = scipy_quat(sequence, [25.0, a2, 40.0])
    v = conventions_values(q, sequence)
    assert v["locked"] and v["euler_deg"][2] == 0.0
    rt = (
        Rotation.from_euler(scipy_seq(sequence), v["euler_deg"], degrees=True).inv()
        * Rotation.from_quat(q)
    ).magnitude()
    assert rt > 1e-14  # a real error, not rounding
    assert v["roundtrip_rad"] == pytest.approx(rt, rel=1e-3)
    assert "**Gimbal lock**" in conventions_markdown(q, sequence, 0.0)


@pytest.mark.parametrize("sequence", EULER_SEQUENCES)
def test_gimbal_distance_at_known_singular_attitudes_independent(sequence) -> None:
    """independent: attitudes built by scipy at the singular middle angle (Tait-Bryan ±90,
    proper 0 and 180) have distance 0; at 3 deg from it 3 deg and a warning in words; at
    45 deg from it none."""
    proper = sequence[0] == sequence[2]
    singular = (0.0, 180.0) if proper else (90.0, -90.0)
    for a2 in singular:
        v = conventions_values(scipy_quat(sequence, [30.0, a2, -20.0]), sequence)
        assert v["gimbal_deg"] < 1e-6 and v["locked"]
        inward = a2 + 3.0 if a2 in (0.0, -90.0) else a2 - 3.0
        q = scipy_quat(sequence, [30.0, inward, -20.0])
        assert conventions_values(q, sequence)["gimbal_deg"] == pytest.approx(3.0, abs=1e-9)
        text = conventions_markdown(q, sequence, 0.0)
        assert "Near gimbal lock" in text and "3.000° from its singular value" in text
    far = 45.0 if not proper else 135.0
    text = conventions_markdown(scipy_quat(sequence, [30.0, far, -20.0]), sequence, 0.0)
    assert "far from lock" in text and "⚠️" not in text
    assert gimbal_distance_deg([0.0, 90.0, 180.0], sequence).tolist() == (
        [0.0, 90.0, 0.0] if proper else [90.0, 0.0, -90.0]
    )


def test_conventions_bad_inputs_refused() -> None:
    with pytest.raises(ValueError, match="euler_sequence must be one of"):
        conventions_values([0, 0, 0, 1.0], "xyz")
    with pytest.raises(ValueError, match="q must be a finite non-zero quaternion"):
        conventions_values([0, 0, 0, 0.0], "123")
    with pytest.raises(ValueError, match="threshold_deg"):
        gimbal_zone_series(np.array([[0, 0, 0, 1.0]]), "123", threshold_deg=0.0)


# ---- plot series -----------------------------------------------------------------------------


def test_flip_markers_invariant(dzhanibekov) -> None:
    """invariant: the lines are unchanged (the new series at the old x are the old values,
    between them linear), one spike of height 1 at each predicted flip time, 0 elsewhere."""
    x = dzhanibekov.plot_x
    ys = dzhanibekov.plot_ys["omega"]
    flips = dzhanibekov.readouts.flip_times
    assert flips.size == 5
    x2, ys2 = flip_marker_series(x, ys, np.concatenate([flips, [-5.0, 1e6]]))
    assert np.all(np.diff(x2) >= 0.0) and x2.shape[0] == x.shape[0] + 3 * flips.size
    marker = ys2[-1]
    np.testing.assert_array_equal(np.sort(x2[marker == 1.0]), flips)
    assert set(np.unique(marker)) == {0.0, 1.0}
    for y, y2 in zip(ys, ys2[:-1], strict=True):
        np.testing.assert_allclose(np.interp(x, x2, y2), y, rtol=0, atol=1e-12)
        np.testing.assert_allclose(y2[marker == 1.0], np.interp(flips, x, y), atol=1e-12)


@pytest.mark.filterwarnings("ignore:Gimbal lock detected:UserWarning")
def test_gimbal_zone_matches_scipy_invariant() -> None:
    """invariant: the band is 1 exactly where scipy's middle angle of the attitude is within
    GIMBAL_WARN_DEG of its singular value (a run that sweeps through 321's lock)."""
    traj = pr.propagate(
        inertia_B=[1.0, 2.0, 3.0], omega0_B=[0.0, 0.3, 0.0], duration=20.0, step=0.05
    )
    for seq in ("321", "313"):
        zone = gimbal_zone_series(traj.q, seq)
        a2 = Rotation.from_quat(traj.q).as_euler(scipy_seq(seq), degrees=True)[:, 1]
        dist = np.minimum(np.abs(a2), 180 - np.abs(a2)) if seq[0] == seq[2] else 90 - np.abs(a2)
        clear = np.abs(dist - GIMBAL_WARN_DEG) > 1e-6
        np.testing.assert_array_equal(zone[clear], (dist <= GIMBAL_WARN_DEG)[clear].astype(float))
        assert 0 < zone.sum() < zone.size  # the run enters and leaves the zone


def test_controller_sends_only_changed_text(dzhanibekov) -> None:
    """The markdown is re-sent only when its text changed; the plots get their extra series."""

    class Handle:
        def __init__(self) -> None:
            self.sets = 0
            self._content = ""

        @property
        def content(self) -> str:
            return self._content

        @content.setter
        def content(self, value: str) -> None:
            self.sets += 1
            self._content = value

    class Value:
        value = "321"

    class Gui:
        euler_sequence = Value()
        extra = {"readouts": {"physics": Handle(), "conventions": Handle()}}

    gui = Gui()
    ctl = ReadoutController(gui)
    ctl.show_prepared(dzhanibekov)
    q = dzhanibekov.trajectory.q[0]
    ctl.show_time(0.0, q, force=True)
    ctl.show_time(0.0, q, force=True)
    handles = gui.extra["readouts"]
    assert handles["physics"].sets == 1 and handles["conventions"].sets == 1
    assert "Euler 321" in handles["conventions"].content
    Value.value = "313"
    ctl.show_time(0.0, q, force=True)
    assert handles["conventions"].sets == 2 and "Euler 313" in handles["conventions"].content
    assert handles["physics"].sets == 1
    x, ys, extra = ctl.plot_extras(
        "euler", dzhanibekov, dzhanibekov.plot_x, list(dzhanibekov.plot_ys["euler"])
    )
    assert len(ys) == 4 and len(extra) == 1 and ys[-1].shape == x.shape
    styles = with_extra_series(("t", "a", "b", "c", "cursor"), extra)
    assert styles[-1] == "cursor" and styles[-2] is extra[0]
