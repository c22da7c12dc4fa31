"""viewer.tab.session and its pure parts (viewer.compute.settings, viewer.compute.display): the
settings a GUI
change makes, and their refusals."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from attitude_lab.propagation.core.conversions import quat_to_dcm
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from attitude_lab.propagation.scenarios.scenario import load_scenario
from attitude_lab.viewer.app import PortInUseError, check_port_free
from attitude_lab.viewer.compute.display import plot_data, prepare_display
from attitude_lab.viewer.compute.settings import parse_tolerance, scenario_with
from attitude_lab.viewer.panels.gui import LABELS
from attitude_lab.viewer.scene.views import SpacecraftModel
from attitude_lab.viewer.tab.session import Session
from fake_viser_client import FakeClient, wait_shown
from scipy.spatial.transform import Rotation


@pytest.fixture(scope="module")
def seed():
    return load_scenario("seed_torque_free")


def test_invariant_rates_in_deg_s_become_rad_s(seed):
    s = scenario_with(seed, {"rates_deg_s": (1.0, 20.0, -2.0)})
    np.testing.assert_allclose(s.omega0_B, np.radians([1.0, 20.0, -2.0]))
    assert seed.omega0_B[1] == 0.35  # the base is not modified


def test_invariant_principal_moments_and_refusal(seed):
    s = scenario_with(
        seed,
        {"principal_moments": (100.0, 200.0, 250.0), "principal_axes_euler_deg": (0.0, 0.0, 0.0)},
    )
    np.testing.assert_allclose(s.inertia_B, np.diag([100.0, 200.0, 250.0]))
    with pytest.raises(ValueError, match=r"I1 \+ I2 >= I3"):
        scenario_with(seed, {"principal_moments": (100.0, 100.0, 500.0)})


def test_invariant_euler_attitude_is_body_attitude(seed):
    s = scenario_with(seed, {"euler_deg": (10.0, 20.0, 30.0), "euler_sequence": "123"})
    # docs/conventions.md: C = Rotation.from_euler("XYZ", angles).as_matrix().T
    expected = Rotation.from_euler("XYZ", [10.0, 20.0, 30.0], degrees=True).as_matrix().T
    np.testing.assert_allclose(quat_to_dcm(s.q0), expected, atol=1e-12)


def test_invariant_bad_values_refused(seed):
    with pytest.raises(ValueError, match="^qx, qy, qz, qw: the quaternion is zero"):
        scenario_with(seed, {"q0": (0.0, 0.0, 0.0, 0.0)})
    with pytest.raises(ValueError, match=r"propagation\.step: must be > 0, got -1\.0"):
        scenario_with(seed, {"step": -1.0})
    with pytest.raises(ValueError, match="^unknown setting"):
        scenario_with(seed, {"colour": 1})
    with pytest.raises(ValueError, match=r"^rtol must be > 0 \(or empty"):
        parse_tolerance("-1", "rtol")
    with pytest.raises(ValueError, match="^rtol must be a number such as 1e-12"):
        parse_tolerance("tight", "rtol")
    assert parse_tolerance("", "rtol") is None and parse_tolerance("1e-9", "rtol") == 1e-9


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        # Non-numbers name the GUI fields (not "could not convert string to float").
        ({"rates_deg_s": ("x", 1.0, 2.0)}, r"^ωx \[deg/s\], ωy \[deg/s\], ωz \[deg/s\] must be 3"),
        ({"rates_deg_s": (1.0, 2.0)}, r"^ωx \[deg/s\], .* must be 3 finite numbers"),
        ({"principal_moments": ("a", 1.0, 1.0)}, r"^I1 \[kg m\^2\], .* must be 3 finite"),
        ({"principal_moments": (1.0, np.nan, 1.0)}, r"^I2 \[kg m\^2\] must be a finite number"),
        ({"principal_axes_euler_deg": (np.inf, 0, 0)}, r"^Axes a1 \[deg\], .* must be 3 finite"),
        ({"euler_deg": (1.0, None, 3.0)}, r"^Euler a1 \[deg\], .* must be 3 finite numbers"),
        ({"euler_sequence": "999"}, r"^Euler sequence: unknown Euler sequence '999'; valid: 123"),
        ({"q0": ("1", "0", "zero", "0")}, r"^qx, qy, qz, qw must be 4 finite numbers"),
        ({"torque_B": [0.0, np.nan, 0.0]}, r"^Mx \[N m\], My \[N m\], Mz \[N m\] must be 3"),
        ({"omega0_B": (1.0, np.inf, 2.0)}, r"initial\.rates: must be finite numbers"),
        ({"duration": "long"}, r"propagation\.duration: must be a number, got a string"),
        ({"method": "rk99"}, r"propagation\.method: unknown method 'rk99'; choose one of: rk45"),
    ],
)
def test_invariant_gui_values_refused_naming_field_and_rule(seed, changes, message):
    with pytest.raises(ValueError, match=message):
        scenario_with(seed, changes)


def test_cross_scipy_sequence_only_change_keeps_the_attitude(seed):
    # Only the sequence changes: the same q_BN, expressed in the new sequence (scipy oracle:
    # our "321" is intrinsic "ZYX" of R(q) = Rotation.from_quat(q)).
    s = scenario_with(seed, {"euler_sequence": "321"})
    assert rotation_angle_between(s.q0, seed.q0) < 1e-14
    assert (s.initial_attitude.kind, s.initial_attitude.euler_sequence) == ("euler", "321")
    expected = Rotation.from_quat(seed.q0).as_euler("ZYX", degrees=True)
    np.testing.assert_allclose(s.initial_attitude.values, expected, rtol=0, atol=1e-9)


def test_invariant_torque_zero_is_torque_free(seed):
    assert scenario_with(seed, {"torque_B": (0.0, 0.0, 0.0)}).torque_B is None
    np.testing.assert_array_equal(
        scenario_with(seed, {"torque_B": (0.0, 0.5, 0.0)}).torque_B, [0.0, 0.5, 0.0]
    )


def test_invariant_prepared_display_geometry_on_surfaces(seed):
    p = prepare_display(seed.replace(duration=50.0, step=0.1))
    traj, g = p.trajectory, p.geometry
    # The drawn h_B path lies on both surfaces (scaled): |h| = |h0| and h^T I^-1 h = 2 T0.
    pts = g.path.reshape(-1, 3).astype(float) / (g.scale * 1.015)
    h0 = traj.h_norm[0]
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), h0, rtol=1e-5)
    inv = np.linalg.inv(traj.inertia_B)
    np.testing.assert_allclose(np.einsum("ij,jk,ik->i", pts, inv, pts), 2 * traj.T[0], rtol=1e-5)
    assert np.max(np.linalg.norm(g.sphere[0], axis=1)) <= 2.61
    x, ys = plot_data(traj)
    assert x.size <= 2000 and all(len(y) == x.size for v in ys.values() for y in v)


def test_invariant_coarse_surfaces_leave_the_lifted_path_outside(seed):
    """The meshes are coarse (issue 21: a software-rendered frame pays for every triangle) yet
    inscribed, so no part of the path drawn on both surfaces is hidden inside a mesh: each
    path vertex is outside each convex mesh, i.e. beyond the plane of at least one face."""
    p = prepare_display(seed.replace(duration=400.0, step=0.1))
    pts = p.geometry.path.reshape(-1, 3).astype(float)
    for verts, faces in (p.geometry.ellipsoid, p.geometry.sphere):
        assert 200 <= len(faces) <= 4000  # screen-sized: 6 240 before issue 21
        tri = verts.astype(float)[faces.astype(int)]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        offset = np.einsum("fi,fi->f", normal, tri[:, 0])
        assert np.all(offset > 0)  # outward-wound, origin inside
        beyond = (pts @ normal.T - offset).max(axis=1)  # > 0: outside that face's plane
        assert beyond.min() > 0.0


def test_invariant_busy_port_raises_port_in_use():
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen(1)
        port = sock.getsockname()[1]
        with pytest.raises(PortInUseError, match=f"port {port} on 127.0.0.1 is already in use"):
            check_port_free("127.0.0.1", port)
    assert issubclass(PortInUseError, OSError)


# ---- a whole Session on an in-process fake client (tests/fake_viser_client.py) ----------------


@pytest.fixture
def session(seed):
    box = trimesh.creation.box(extents=(1.2, 1.0, 1.4))
    client = FakeClient()
    sess = Session(client, seed.replace(duration=20.0), model=SpacecraftModel(b"", box, "box"))
    wait_shown(sess)
    yield sess, client.gui.by_label
    sess.close()


def _euler_sliders(gui):
    return [gui[label] for label in LABELS["euler"]]


@pytest.mark.parametrize("sequence", ["321", "313"])
def test_cross_scipy_gui_sequence_change_keeps_the_attitude(session, sequence):
    # Regression: the sequence dropdown used to re-read the Euler sliders (angles of the old
    # sequence) as angles of the new one, turning the initial attitude by ~2.5 rad.
    sess, gui = session
    q_before = np.array(sess.scenario.q0)
    gui[LABELS["euler_sequence"]].user_sets(sequence)
    wait_shown(sess)
    assert rotation_angle_between(sess.scenario.q0, q_before) < 1e-12, sess.status_text
    # The sliders now show the same attitude in the new sequence (scipy: intrinsic, R(q)).
    expected = Rotation.from_quat(q_before).as_euler(
        sequence.translate(str.maketrans("123", "XYZ")), degrees=True
    )
    shown = [h.value for h in _euler_sliders(gui)]
    np.testing.assert_allclose(shown, expected, rtol=0, atol=1e-9)
    # ... and moving one of them by 0 deg leaves the attitude alone.
    _euler_sliders(gui)[1].user_sets(shown[1])
    wait_shown(sess)
    assert rotation_angle_between(sess.scenario.q0, q_before) < 1e-12


def test_cross_scipy_gui_hidden_attitude_input_is_kept_current(session):
    # Regression: after an Euler edit the hidden quaternion fields kept the old q0, so the next
    # quaternion edit silently undid the Euler one (and vice versa).
    sess, gui = session
    sliders = _euler_sliders(gui)
    angles = [h.value for h in sliders]
    angles[0] += 10.0
    sliders[0].user_sets(angles[0])
    wait_shown(sess)
    expected = Rotation.from_euler("XYZ", angles, degrees=True).as_quat()  # "123" = intrinsic XYZ
    assert rotation_angle_between(sess.scenario.q0, expected) < 1e-12
    gui[LABELS["attitude_input"]].user_sets("Quaternion")
    quat = [gui[label] for label in LABELS["quat"]]
    assert abs(abs(np.dot([float(h.value) for h in quat], expected)) - 1.0) < 1e-12
    quat[3].user_sets(quat[3].value)  # retype qw unchanged
    wait_shown(sess)
    assert rotation_angle_between(sess.scenario.q0, expected) < 1e-12
    # Quaternion mode: a sequence change re-expresses the (hidden) Euler sliders too.
    gui[LABELS["euler_sequence"]].user_sets("231")
    wait_shown(sess)
    gui[LABELS["attitude_input"]].user_sets("Euler angles")
    shown = [h.value for h in sliders]
    np.testing.assert_allclose(
        shown, Rotation.from_quat(expected).as_euler("YZX", degrees=True), rtol=0, atol=1e-9
    )


def test_invariant_gui_unphysical_inertia_refused_state_kept(session):
    sess, gui = session
    before = sess.scenario
    generation = sess.generation
    gui[LABELS["moments"][2]].user_sets(5000.0)  # I1 + I2 < I3 with Vincenzi's ~1200, 1500
    wait_shown(sess)
    assert sess.status_text.startswith("Refused: I1 + I2 >= I3 is required for a physical body")
    assert sess.scenario is before and sess.generation == generation


def test_invariant_play_pause_and_visibility_api(session):
    session, _ = session
    session.set_playing(True)
    assert session.playing and session.gui.play.label == LABELS["pause"]
    session.set_time(3.0)  # scrubbing pauses
    assert not session.playing and session.gui.play.label == LABELS["play"]
    session.set_visible("sphere", False)
    assert session.gui.display["sphere"].value is False
    assert session.scene.sphere.visible is False
    session.set_visible("sphere", True)
    assert session.scene.sphere.visible is True
    with pytest.raises(ValueError, match="scene element must be one of"):
        session.set_visible("teapot", True)


def test_invariant_a_change_is_estimated_once_in_the_viewer(session, monkeypatch):
    # Oracle: the calls of the work estimate the viewer's modules make (the budget's admission
    # and the reference's pricing), counted per scenario: one per change, wherever it is used
    # (admission, compute niceness, pool lane, the reference's budget).
    import attitude_lab.viewer.compute.budget as budget
    import attitude_lab.viewer.compute.reference as reference

    calls: list[str] = []

    def counting(real):
        def estimate(scenario):
            calls.append(scenario.method)
            return real(scenario)

        return estimate

    monkeypatch.setattr(budget, "estimate_scenario_work", counting(budget.estimate_scenario_work))
    monkeypatch.setattr(
        reference, "estimate_scenario_work", counting(reference.estimate_scenario_work)
    )
    sess, _gui = session
    method = sess.scenario.method
    sess.apply(rates_deg_s=[1.0, 2.0, 3.0])
    wait_shown(sess, timeout=60)
    assert calls == [method]
    calls.clear()
    sess._reference.set_enabled(True)  # the reference prices itself with the same estimate
    wait_shown(sess, timeout=60)
    assert sess.prepared is not None and sess.prepared.reference is not None
    assert calls.count(method) == 1
    assert len(calls) == 2  # and its own scenario ("exact" torque-free), once


def test_invariant_plots_span_the_run_shown_after_a_preset_change_while_paused(session):
    # Issue 20.2: after a preset change in a paused tab the omega_B plot spanned 0-1 s (the
    # empty placeholder's range: viser's client keeps an automatic x scale relative to the
    # old data) until double-clicked. The x range is now sent with each run.
    sess, _ = session
    sess.set_playing(False)
    sess.load_scenario(load_scenario("lesson_major_axis"), preset="lesson_major_axis")
    wait_shown(sess)
    t = sess.trajectory.t
    shown = [h for h in sess.gui.plots.values() if h.visible]
    assert shown
    for handle in shown:
        x = handle.scales["x"]
        assert x["auto"] is False
        assert x["range"] == (float(t[0]), float(t[-1])) != (0.0, 1.0)


def test_invariant_every_tick_label_lies_inside_its_plot():
    # Issue 20.2: the top y tick sat on the plot's edge, half its label cut off.
    from attitude_lab.viewer.compute.plots import axis_ticks, log_ticks

    for (r0, r1), ticks, _ in (axis_ticks(-3.2, 17.0), axis_ticks(0.0, 1.0), log_ticks(-13, -2)):
        margin = 0.05 * (r1 - r0)
        assert r0 + margin < min(ticks) and max(ticks) < r1 - margin


def test_invariant_arrows_stand_out_of_the_body_with_labels_at_their_tips(seed):
    # Issue 20.4: along the solar wings (the Dzhanibekov and intermediate-axis presets) the
    # omega and h arrows lay inside the body and carried no label. Oracle: the shipped mesh's
    # radius (its farthest vertex from the centre of mass frame's origin, any orientation).
    from attitude_lab.viewer.compute.geometry import ARROW_LENGTH
    from attitude_lab.viewer.scene.views import ARROW_LABEL_GAP, load_spacecraft_model

    model = load_spacecraft_model()
    radius = float(np.linalg.norm(np.asarray(model.mesh.vertices), axis=1).max())
    assert ARROW_LENGTH > 1.1 * radius
    sess = Session(FakeClient(), load_scenario("dzhanibekov"), model=model)
    try:
        wait_shown(sess)
        sess.set_time(3.0)
        scene = sess.scene
        for arrow, label, text in (
            (scene.h, scene.h_label, "h"),
            (scene.omega, scene.omega_label, "ω"),
        ):
            tip = np.asarray(arrow.points, dtype=float)[0, 1]
            assert np.linalg.norm(tip) > 0.5 * ARROW_LENGTH
            at = np.asarray(label.position, dtype=float)
            np.testing.assert_allclose(
                at, tip * (1 + ARROW_LABEL_GAP / np.linalg.norm(tip)), atol=1e-4
            )
            assert label.args[1] == text
        # |h| is constant: its arrow has the full length, beyond the body's radius.
        assert np.linalg.norm(np.asarray(scene.h.points, dtype=float)[0, 1]) > radius
        sess.set_visible("labels", False)
        assert not scene.h_label.visible and not scene.omega_label.visible
        sess.set_visible("labels", True)
        sess.set_visible("omega", False)
        assert scene.h_label.visible and not scene.omega_label.visible
    finally:
        sess.close()


def test_invariant_the_canvas_shows_t_T_h_and_omega_of_the_run(session):
    # Issue 20.4: an on-canvas readout (t, T, |h|, omega) under the views' titles, so a
    # projector shows them without the panel. Oracle: the run's sample at that time, T from
    # the inertia (1/2 w.I w) and |h| = |I w|, not the trajectory's own derived columns.
    sess, _ = session
    traj = sess.trajectory
    k = len(traj) // 3
    t = float(traj.t[k])
    sess.set_time(t)
    w = traj.omega_B[k]
    inertia = np.asarray(sess.scenario.inertia_B)
    sc = sess.scene.labels["sc_title"].text.splitlines()
    mom = sess.scene.labels["mom_title"].text.splitlines()
    assert len(sc) == 2 and len(mom) == 2
    assert sc[1].startswith(f"t = {t:.2f} s") and mom[1].startswith(f"t = {t:.2f} s")
    omega = float(sc[1].split("|ω| = ")[1].split()[0])
    assert omega == pytest.approx(np.degrees(np.linalg.norm(w)), rel=1e-3)
    T = float(mom[1].split("T = ")[1].split()[0])  # noqa: N806
    h = float(mom[1].split("|h| = ")[1].split()[0])
    assert T == pytest.approx(0.5 * w @ inertia @ w, rel=1e-5)
    assert h == pytest.approx(np.linalg.norm(inertia @ w), rel=1e-5)
