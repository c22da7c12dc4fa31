"""The reference solution of the viewer (viewer/panels/reference.py; issue 9 section 3).

Oracles: scipy's Rotation for the attitude error angle (cross-implementation); the torque-free
closed form ``"exact"`` and a tighter dop853 run as the truth the reference must beat
(cross-implementation); Vincenzi sec. 3's conservation figures (published values); budget,
refusal and toggle behaviour (invariants), through a whole Session on the in-process client.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from attitude_lab.propagation.scenarios.scenario import load_scenario, propagate_scenario
from attitude_lab.viewer.compute.budget import COMPUTE_BYTES_PER_SAMPLE
from attitude_lab.viewer.compute.reference import (
    REFERENCE_ATOL,
    REFERENCE_RTOL,
    VINCENZI_H_FRACTION,
    VINCENZI_T_FRACTION,
    compute_reference,
    conservation_series,
    reference_scenario,
    reference_spec,
)
from attitude_lab.viewer.panels.gui import LABELS
from attitude_lab.viewer.panels.reference import REFERENCE_LABELS
from attitude_lab.viewer.scene.views import SpacecraftModel
from attitude_lab.viewer.tab.session import Session
from fake_viser_client import FakeClient, wait_shown
from scipy.spatial.transform import Rotation


def _scipy_angle(q1: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Angle [rad] of the rotation between two attitude series, by scipy (xyzw, as ours)."""
    return (Rotation.from_quat(q1) * Rotation.from_quat(q2).inv()).magnitude()


def _run(scenario, **overrides):
    s = scenario.replace(**overrides) if overrides else scenario
    return s, propagate_scenario(s)


# ---- which reference ------------------------------------------------------------------------


def test_invariant_reference_choice_follows_the_scenario():
    free = load_scenario("seed_torque_free")
    assert reference_spec(free).method == "exact"
    torqued = load_scenario("seed_constant_torque")
    spec = reference_spec(torqued)
    assert (spec.method, spec.rtol, spec.atol) == ("dop853", REFERENCE_RTOL, REFERENCE_ATOL)
    assert REFERENCE_RTOL == 1e-13
    # A zero torque is torque-free.
    assert reference_spec(torqued.replace(torque_B=np.zeros(3))).method == "exact"
    # Prescribed rates: the compiled kernel integrates Euler's equations only, so scipy's
    # DOP853 at the same tolerances.
    coning = load_scenario("pure_coning")
    spec = reference_spec(coning)
    assert spec.method == "rk45" and spec.options == {"integrator": "DOP853"}
    assert spec.rtol == REFERENCE_RTOL
    s, traj = _run(coning, duration=5.0, method="standard")
    result = compute_reference(s, traj)
    assert not result.refused, result.refused
    assert result.error is not None and np.all(np.isfinite(result.error))


# ---- the plotted error ----------------------------------------------------------------------


def test_cross_scipy_error_equals_rotation_angle_of_the_two_runs():
    s, traj = _run(load_scenario("seed_torque_free"), duration=200.0, rtol=1e-7, atol=1e-7)
    result = compute_reference(s, traj)
    exact = propagate_scenario(s, method="exact", rtol=None, atol=None)
    expected = _scipy_angle(traj.q, exact.q)
    assert result.error is not None
    np.testing.assert_allclose(result.error, expected, rtol=1e-7, atol=1e-15)
    assert expected.max() > 1e-8  # a visible error, not round-off
    # The plotted samples are the error at the plotted times.
    idx = np.searchsorted(traj.t, result.plot_x)
    np.testing.assert_array_equal(traj.t[idx], result.plot_x)
    np.testing.assert_allclose(result.error_ys[0], expected[idx], rtol=1e-7, atol=1e-15)
    # The global maximum survives the decimation.
    assert result.error_ys[0].max() == pytest.approx(expected.max(), rel=1e-7)


def test_cross_scipy_plot_in_the_panel_shows_the_angle(session):
    sess, gui = session
    gui["rtol"].user_sets("1e-7")
    gui["atol"].user_sets("1e-7")
    wait_shown(sess)
    gui[REFERENCE_LABELS["toggle"]].user_sets(True)
    wait_shown(sess)
    sess.set_time(0.0)  # the cursor samples then repeat the first one
    traj = sess.trajectory
    exact = propagate_scenario(sess.scenario, method="exact", rtol=None, atol=None)
    panel = sess.gui.extra["reference"]
    assert panel.error_plot.visible and panel.conservation_plot.visible
    x, log_err = panel.error_plot.data[0], panel.error_plot.data[1]
    idx = np.searchsorted(traj.t, x)
    expected = _scipy_angle(traj.q[idx], exact.q[idx])
    # Drawn as log10 of the angle (t = 0: both at round-off, ~1e-16 rad).
    np.testing.assert_allclose(10.0**log_err, expected, rtol=1e-7, atol=1e-15)
    assert "attitude error: max" in panel.readout.content


# ---- the reference is the more accurate one -------------------------------------------------


@pytest.mark.parametrize(
    ("preset", "bound"),
    [("seed_torque_free", 1e-11), ("dzhanibekov", 1e-9), ("axisymmetric_spinner", 1e-11)],
)
def test_cross_exact_integrator_reference_beats_the_methods(preset, bound):
    """On torque-free cases the integrator reference (the one torqued cases get) is checked
    against the closed form: its own error is small and below every method it judges."""
    base = load_scenario(preset).replace(duration=100.0)
    exact = propagate_scenario(base, method="exact", rtol=None, atol=None)
    ref = propagate_scenario(reference_scenario(base, reference_spec(base, integrator=True)))
    ref_error = float(np.max(_scipy_angle(ref.q, exact.q)))
    assert ref_error < bound
    for overrides in (
        {"method": "rk45", "rtol": 1e-6, "atol": 1e-6},
        {"method": "rk45", "rtol": 1e-9, "atol": 1e-9},
        {"method": "dop853", "rtol": 1e-10, "atol": 1e-10},
        {"method": "standard", "options": {"frequency_hz": 1000.0}},
    ):
        run = propagate_scenario(base.replace(**overrides))
        method_error = float(np.max(_scipy_angle(run.q, exact.q)))
        assert method_error > 3.0 * ref_error, (overrides, method_error, ref_error)


def test_cross_torqued_reference_beats_the_methods_against_a_tighter_run():
    base = load_scenario("seed_constant_torque").replace(duration=200.0)
    tight = propagate_scenario(base, method="dop853", rtol=2.5e-14, atol=1e-17)
    for overrides in (
        {"method": "rk45", "rtol": 1e-8, "atol": 1e-8},
        {"method": "rk45", "rtol": 1e-10, "atol": 1e-10},
        {"method": "standard", "options": {"frequency_hz": 1000.0}},
    ):
        s, traj = _run(base, **overrides)
        result = compute_reference(s, traj)
        assert result.spec.method == "dop853" and result.error is not None
        ref = propagate_scenario(reference_scenario(s, result.spec))
        ref_error = float(np.max(_scipy_angle(ref.q, tight.q)))
        true_error = _scipy_angle(traj.q, tight.q)
        assert ref_error < 1e-11
        assert float(np.max(true_error)) > 10.0 * ref_error, (overrides, ref_error)
        # What the plot shows is the method's true error, to within the reference's own.
        np.testing.assert_allclose(result.error, true_error, rtol=0, atol=2.0 * ref_error)


def test_invariant_standard_coning_error_shrinks_with_frequency():
    """Patera Fig. 6, live: the product of increments' error falls ~10x per decade of
    integration frequency on an axisymmetric body (first order in the increment)."""
    base = load_scenario("axisymmetric_spinner").replace(duration=60.0)
    peaks = []
    for f in (100.0, 1000.0, 10000.0):
        s, traj = _run(base, method="standard", options={"frequency_hz": f})
        result = compute_reference(s, traj)
        assert result.spec.method == "exact" and result.error is not None
        peaks.append(float(np.max(result.error)))
    assert 5.0 < peaks[0] / peaks[1] < 20.0, peaks
    assert 5.0 < peaks[1] / peaks[2] < 20.0, peaks


def test_invariant_rk45_error_scales_with_rtol():
    base = load_scenario("seed_torque_free").replace(duration=200.0)
    peaks = []
    for rtol in (1e-5, 1e-8, 1e-11):
        s, traj = _run(base, method="rk45", rtol=rtol, atol=rtol)
        result = compute_reference(s, traj)
        assert result.error is not None
        peaks.append(float(np.max(result.error)))
    # Two decades at least per three decades of rtol (a 5th-order method's error ~ rtol^(5/6)).
    assert peaks[0] > 100.0 * peaks[1] > 1e4 * peaks[2], peaks


# ---- saying so, refusing, the conservation plot ---------------------------------------------


def test_invariant_the_reference_itself_says_so():
    s, traj = _run(load_scenario("seed_torque_free"), duration=50.0, method="exact")
    result = compute_reference(s, traj)
    assert "is the reference" in result.note
    assert result.error is not None and not np.any(result.error)
    s, traj = _run(
        load_scenario("seed_constant_torque"),
        duration=50.0,
        method="dop853",
        rtol=REFERENCE_RTOL,
        atol=REFERENCE_ATOL,
    )
    assert "is the reference" in compute_reference(s, traj).note
    # As tight as the reference: the readout says the error is round-off.
    s, traj = _run(load_scenario("seed_constant_torque"), duration=50.0, method="rk45")
    assert "round-off" in compute_reference(s, traj).note


def test_invariant_reference_over_the_budget_is_refused_with_a_message():
    s, traj = _run(load_scenario("seed_torque_free"), duration=100.0)
    result = compute_reference(s, traj, budget_s=1e-9)
    assert result.refused.startswith("reference solution refused")
    assert "limit of 1e-09 s per compute" in result.refused
    assert "switch the reference off" in result.refused
    assert result.error is None and result.q_ref is None and not result.error_ys
    assert len(result.conservation_ys) == 5  # the conservation plot needs no reference
    result = compute_reference(s, traj, tab_budget=len(traj) * COMPUTE_BYTES_PER_SAMPLE)
    assert "MiB per tab" in result.refused


def test_published_vincenzi_conservation_lines():
    """Vincenzi sec. 3: percent variations 1.72e-8 % (T) and 6.74e-9 % (|h|), drawn as the
    fractions |ΔX|/X0 of the plot."""
    assert VINCENZI_T_FRACTION == pytest.approx(1.72e-10, rel=1e-12)
    assert VINCENZI_H_FRACTION == pytest.approx(6.74e-11, rel=1e-12)
    s, traj = _run(load_scenario("seed_torque_free"), duration=100.0)
    result = compute_reference(s, traj)
    np.testing.assert_allclose(result.conservation_ys[3], 1.72e-10)
    np.testing.assert_allclose(result.conservation_ys[4], 6.74e-11)


def test_invariant_conservation_series():
    s, traj = _run(load_scenario("seed_torque_free"), duration=100.0, method="exact")
    rel_T, rel_h, drift = conservation_series(traj)
    assert rel_T[0] == rel_h[0] == drift[0] == 0.0
    assert max(rel_T.max(), rel_h.max(), drift.max()) < 1e-12  # the closed form conserves
    # Independent: h_N = R(q) h_B with scipy.
    h_N = Rotation.from_quat(traj.q).apply(traj.h_B)
    h0 = np.linalg.norm(traj.h_B[0])
    np.testing.assert_allclose(
        drift, np.linalg.norm(h_N - h_N[0], axis=-1) / h0, rtol=0, atol=1e-14
    )
    s, traj = _run(load_scenario("seed_constant_torque"), duration=100.0)
    rel_T, rel_h, drift = conservation_series(traj)
    T = traj.T
    np.testing.assert_allclose(rel_T, np.abs(T / T[0] - 1.0), rtol=1e-12, atol=1e-15)
    assert rel_T.max() > 1e-3  # the torque does work


# ---- the toggle in a whole Session ----------------------------------------------------------


@pytest.fixture
def session():
    box = trimesh.creation.box(extents=(1.2, 1.0, 1.4))
    client = FakeClient()
    scenario = load_scenario("seed_torque_free").replace(duration=100.0)
    sess = Session(client, scenario, model=SpacecraftModel(b"", box, "box"))
    wait_shown(sess)
    yield sess, client.gui.by_label
    sess.close()


def test_invariant_toggle_shows_ghost_and_plots_and_rtol_changes_the_error(session):
    sess, gui = session
    ref = sess._reference
    panel = sess.gui.extra["reference"]
    assert not panel.toggle.value and ref.ghost is not None
    assert not ref.ghost.visible and not panel.error_plot.visible  # default off
    assert sess.prepared.reference is None  # nothing computed while off
    gui[REFERENCE_LABELS["toggle"]].user_sets(True)
    wait_shown(sess)
    assert sess.prepared.reference is not None
    assert ref.ghost.visible and panel.error_plot.visible
    # The ghost is posed by the reference at the playback time.
    sess.set_time(37.0)
    exact = propagate_scenario(sess.scenario, method="exact", rtol=None, atol=None)
    i = int(np.searchsorted(exact.t, 37.0))
    w, x, y, z = ref.ghost.wxyz
    assert rotation_angle_between(np.array([x, y, z, w]), exact.q[i]) < 1e-9
    level_tight = float(np.max(panel.error_plot.data[1]))
    gui["rtol"].user_sets("1e-6")
    gui["atol"].user_sets("1e-6")
    wait_shown(sess)
    level_loose = float(np.max(panel.error_plot.data[1]))
    assert level_loose > level_tight + 3.0, (level_tight, level_loose)  # decades
    # The reference counts against the tab's memory budget while on.
    assert ref.extra_bytes(sess.scenario) == len(sess.trajectory) * COMPUTE_BYTES_PER_SAMPLE
    gui[REFERENCE_LABELS["toggle"]].user_sets(False)
    wait_shown(sess)
    assert not ref.ghost.visible and not panel.error_plot.visible
    assert ref.extra_bytes(sess.scenario) == 0
    assert "Off." in panel.readout.content


def test_invariant_standard_frequency_in_the_panel_moves_the_error(session):
    """Patera Fig. 6 through the panel: the "standard" method's error falls ~10x when its
    frequency rises 10x; the field is refused (naming it) for another method."""
    sess, gui = session
    field = gui[REFERENCE_LABELS["frequency"]]
    field.user_sets("100")
    wait_shown(sess)
    assert "Standard frequency [Hz]: applies to the method 'standard' only" in sess.status_text
    assert sess.scenario.options == {}
    sess.load_scenario(load_scenario("axisymmetric_spinner").replace(duration=30.0))
    wait_shown(sess)
    gui[REFERENCE_LABELS["toggle"]].user_sets(True)
    gui[LABELS["method"]].user_sets("standard")
    wait_shown(sess)
    levels = {}
    for f in ("100", "1000"):
        field.user_sets(f)
        wait_shown(sess)
        assert sess.scenario.options == {"frequency_hz": float(f)}
        levels[f] = float(np.max(sess.gui.extra["reference"].error_plot.data[1]))
    assert 0.7 < levels["100"] - levels["1000"] < 1.3, levels  # one decade
    field.user_sets("-5")
    wait_shown(sess)
    assert "must be > 0" in sess.status_text and field.value == "1000"


def test_invariant_reference_on_its_own_thread_is_the_same_and_cancels():
    import threading

    from attitude_lab.propagation.core.limits import PropagationCancelled
    from attitude_lab.viewer.compute.reference import start_reference

    s, traj = _run(load_scenario("seed_constant_torque"), duration=100.0, rtol=1e-9, atol=1e-9)
    pending = start_reference(s)
    assert pending is not None
    beside = compute_reference(s, traj, pending=pending)
    inline = compute_reference(s, traj)
    np.testing.assert_array_equal(beside.error, inline.error)
    stop = threading.Event()
    stop.set()
    pending = start_reference(s, cancel=stop)
    assert pending is not None
    with pytest.raises(PropagationCancelled):
        compute_reference(s, traj, pending=pending, cancel=stop)
    # Nothing to start: the method is the reference, or the reference is over the budget.
    assert start_reference(s.replace(method="dop853", rtol=1e-13, atol=1e-14)) is None
    assert start_reference(s, budget_s=1e-9) is None
