"""Tests of viewer.scene.poinsot_view: the Poinsot view's scene data and per-frame poses (no
browser).

Oracles, named in each test:
* ``invariant``: what is drawn satisfies the construction's equations, evaluated on the drawn
  poses with ``inertia_B`` itself: the drawn contact point lies on the drawn plane and on the
  drawn (posed, scaled) ellipsoid, the ellipsoid's normal there is the drawn plane's normal,
  the body point at the contact point does not move (rolling without slipping), everything
  stays inside the hull the camera is framed for.
* ``published``: the axisymmetric top's herpolhode is a circle of radius ``|omega| sin gamma``
  with ``tan beta = |w_t| / |w_s|``, ``tan theta = I_t |w_t| / (I_s |w_s|)``,
  ``gamma = |beta - theta|`` (Vincenzi sec. 3; Landau & Lifshitz, Mechanics, §37).
* ``cross``: the per-frame plain-float plane frame against
``propagation.analysis.poinsot.plane_frames``
  (numpy), and rotations against ``scipy.spatial.transform.Rotation``.
"""

from __future__ import annotations

import math

import attitude_lab.propagation as pr
import numpy as np
import pytest
from attitude_lab.propagation.analysis.poinsot import plane_frames
from attitude_lab.propagation.scenarios.scenario import load_scenario, propagate_scenario
from attitude_lab.viewer.compute.poinsot import (
    H_ARROW_FACTOR,
    POINSOT_RADIUS,
    hull_points,
    poinsot_pose,
    prepare_poinsot,
)
from attitude_lab.viewer.scene.poinsot_view import ELEMENTS
from oracles import SEED_INERTIA, SEED_OMEGA0, SEED_Q0
from scipy.spatial.transform import Rotation

DEFAULT_INERTIA, DEFAULT_Q0 = SEED_INERTIA, SEED_Q0


def _rot(q) -> np.ndarray:
    """``R(q)`` (body to inertial) of a scalar-last quaternion, by scipy."""
    return Rotation.from_quat(np.asarray(q, float)).as_matrix()


#: The propagated cases: Vincenzi's torque-free seed (200 s), a Dzhanibekov flip, and the
#: seed body under a constant torque.
_RUNS = {
    "default": {"omega0_B": SEED_OMEGA0, "q0": DEFAULT_Q0, "duration": 200.0, "step": 0.1},
    "dzhanibekov": {
        "inertia_B": np.diag([1.0, 2.0, 3.0]),
        "omega0_B": [0.01, 2.0, 0.01],
        "q0": [0, 0, 0, 1.0],
        "duration": 30.0,
        "step": 0.01,
    },
    "torque": {
        "omega0_B": SEED_OMEGA0,
        "q0": DEFAULT_Q0,
        "duration": 300.0,
        "step": 0.1,
        "torque_B": [0.3, -0.2, 0.5],
    },
}


def _traj(name: str) -> pr.Trajectory:
    return pr.propagate(**{"inertia_B": DEFAULT_INERTIA, **_RUNS[name]})


CASES = ("default", "dzhanibekov", "torque")


@pytest.fixture(scope="module", params=CASES)
def case(request):
    traj = _traj(request.param)
    return request.param, traj, prepare_poinsot(traj)


def _drawn_plane(pose) -> tuple[np.ndarray, np.ndarray]:
    """(point, unit normal) of the drawn plane: the disc is plane-local ``z = 0``."""
    return np.asarray(pose.plane_centre), _rot(pose.plane_xyzw)[:, 2]


def _samples(n: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, 40).astype(int))


def test_invariant_drawn_contact_point_on_drawn_plane_and_ellipsoid(case) -> None:
    name, traj, disp = case
    k = disp.scale
    for i in _samples(len(traj)):
        pose = poinsot_pose(disp, traj.q[i], traj.h_B[i])
        c = np.asarray(pose.contact)
        point, normal = _drawn_plane(pose)
        # Torque-free the plane is the first sample's: T and h_N drift at the integrator's
        # tolerance only. Under a torque it is the instant's own: rounding.
        tol = 1e-12 if name == "torque" else 1e-9
        assert abs((c - point) @ normal) <= tol * np.linalg.norm(c), (name, i)
        # On the drawn ellipsoid x^T I x = 2 T0 (body axes, divided by the drawn scale).
        x_B = _rot(traj.q[i]).T @ c / (k * pose.ellipsoid_scale)
        assert x_B @ traj.inertia_B @ x_B == pytest.approx(2.0 * disp.T0, rel=tol), (name, i)
        # Tangency: the ellipsoid's outward normal I x is the plane's normal.
        grad_N = _rot(traj.q[i]) @ (traj.inertia_B @ x_B)
        cos = grad_N @ normal / np.linalg.norm(grad_N)
        assert cos == pytest.approx(1.0, abs=1e-9), (name, i)
        # The plane lies on the far side from the centre: n points from the centre to it.
        assert point @ normal > 0.0
        # The h arrow runs along the plane's normal, through its centre.
        assert np.allclose(np.asarray(pose.h_tip), H_ARROW_FACTOR * point, atol=1e-12)


def test_invariant_rolling_without_slipping_on_drawn_poses() -> None:
    # The body's point at the contact point does not move (it lies on the instantaneous
    # axis), while the contact point runs along the herpolhode: finite differences.
    traj = pr.propagate(
        inertia_B=np.diag([10.0, 10.0, 15.0]),
        omega0_B=[math.sqrt(3) / 2, 0.0, 1.0],
        q0=[0.0, 0.0, 0.0, 1.0],
        duration=2.0,
        step=1e-3,
    )
    disp = prepare_poinsot(traj)
    for i in (100, 700, 1500):
        a = poinsot_pose(disp, traj.q[i], traj.h_B[i])
        b = poinsot_pose(disp, traj.q[i + 1], traj.h_B[i + 1])
        material_B = _rot(a.body_xyzw).T @ np.asarray(a.contact)
        moved = np.linalg.norm(_rot(b.body_xyzw) @ material_B - np.asarray(a.contact))
        contact_moved = np.linalg.norm(np.asarray(b.contact) - np.asarray(a.contact))
        assert contact_moved > 0.0
        # Second order in the step (the velocity is zero) against first order: a slipping
        # construction would move its material point about as far as the contact point.
        assert moved < 0.01 * contact_moved, (i, moved, contact_moved)


def test_published_axisymmetric_herpolhode_is_a_circle_of_closed_form_radius() -> None:
    i_t, i_s = 10.0, 15.0
    w0 = np.array([math.sqrt(3) / 2, 0.0, 1.0])  # the axisymmetric_spinner preset
    traj = pr.propagate(
        inertia_B=np.diag([i_t, i_t, i_s]),
        omega0_B=w0,
        q0=[0.0, 0.0, 0.0, 1.0],
        duration=30.0,
        step=0.01,
        method="exact",
    )
    disp = prepare_poinsot(traj)
    w_t, w_s = math.hypot(w0[0], w0[1]), abs(w0[2])
    beta = math.atan2(w_t, w_s)
    theta = math.atan2(i_t * w_t, i_s * w_s)
    radius = np.linalg.norm(w0) * math.sin(abs(beta - theta)) * disp.scale
    pts = disp.herpolhode.reshape(-1, 3).astype(float)  # float32, as sent to the browser
    r = np.linalg.norm(pts[:, :2], axis=-1)  # plane-local (u, v) about the plane's centre
    assert np.allclose(r, radius, rtol=1e-6), (r.min(), r.max(), radius)
    assert disp.shape == "oblate" and disp.body_cone is not None
    assert "inside" in disp.note


def _ndc(points: np.ndarray, framing, aspect: float) -> tuple[np.ndarray, np.ndarray]:
    """NDC x, y of world points seen by the camera of ``framing`` (fov 75 deg, as the app)."""
    from attitude_lab.viewer.scene.views import camera_basis

    to_camera, right, up = camera_basis()
    tan_half = math.tan(math.radians(75.0) / 2)
    rel = points - framing.look_at
    depth = np.linalg.norm(framing.position - framing.look_at) - rel @ to_camera
    return (rel @ right) / (depth * tan_half * aspect), (rel @ up) / (depth * tan_half)


ASPECTS = (1276 / 1000, 956 / 720, 700 / 768, 16 / 9)


def test_invariant_everything_drawn_stays_inside_the_frame() -> None:
    # The camera is framed once for hull_points(), whatever the trajectory: every drawn point
    # of every pose must then be on the canvas (torque-free, torque, prescribed rates).
    from attitude_lab.viewer.scene.views import frame_view

    scenarios = [load_scenario(n) for n in ("seed_constant_torque", "pure_coning")]
    scenarios = [s.replace(duration=min(float(s.duration), 200.0)) for s in scenarios]
    trajs = [
        (_traj("default"), False),
        (_traj("dzhanibekov"), False),
        *[(propagate_scenario(s), s.kinematics is not None) for s in scenarios],
    ]
    framings = [(a, frame_view("poinsot", aspect=a)) for a in ASPECTS]
    for traj, prescribed in trajs:
        disp = prepare_poinsot(traj, prescribed=prescribed)
        R_DN = _rot(disp.display_xyzw)
        for i in _samples(len(traj)):
            pose = poinsot_pose(disp, traj.q[i], traj.h_B[i])
            s = pose.ellipsoid_scale
            ellipsoid = disp.ellipsoid[0] * s @ _rot(pose.body_xyzw).T
            frame = _rot(pose.plane_xyzw)
            disc = disp.disc[0] * s @ frame.T + np.asarray(pose.plane_centre)
            pts = np.vstack([ellipsoid, disc, [pose.contact, pose.h_tip]]) @ R_DN.T
            for aspect, f in framings:
                x, y = _ndc(pts + f.mom_center, f, aspect)
                assert np.all(np.abs(x) <= 1.0) and np.all(np.abs(y) <= 1.0), (
                    traj.method,
                    prescribed,
                    i,
                    aspect,
                    float(np.abs(x).max()),
                    float(np.abs(y).max()),
                )


def test_cross_display_rotation_puts_the_plane_below_and_frames_match() -> None:
    traj = _traj("torque")
    disp = prepare_poinsot(traj)
    # -h_N(0) is world +z: the plane is horizontal below the ellipsoid.
    assert np.allclose(_rot(disp.display_xyzw) @ disp.normal0, [0, 0, -1], atol=1e-12)
    assert disp.plane_moves and "Torque" in disp.note
    normals = traj.h_N / traj.h_norm[:, None]
    frames = plane_frames(normals)
    for i in _samples(len(traj)):
        pose = poinsot_pose(disp, traj.q[i], traj.h_B[i])
        assert np.allclose(_rot(pose.plane_xyzw), frames[i], atol=1e-9), i
        assert pose.ellipsoid_scale == pytest.approx(math.sqrt(traj.T[i] / traj.T[0]), rel=1e-12)


def test_invariant_torque_free_disc_covers_ellipsoid_and_radius_is_the_scale() -> None:
    disp = prepare_poinsot(_traj("default"))
    assert not disp.plane_moves and "Torque-free" in disp.note
    rim = np.linalg.norm(disp.disc[0][1:, :2], axis=-1)
    assert np.ptp(rim) <= 1e-5 * rim[0] and rim[0] >= POINSOT_RADIUS * (1 - 1e-6)
    reach = np.max(np.linalg.norm(disp.ellipsoid[0], axis=-1))
    assert reach <= rim[0] / 1.2 * (1 + 1e-6)  # a floor wider than the ellipsoid
    # The polhode lies (lifted by a hair) on the drawn ellipsoid, in body axes.
    x = disp.polhode.reshape(-1, 3).astype(float) / disp.scale
    lhs = np.einsum("ni,ij,nj->n", x, DEFAULT_INERTIA, x)
    assert np.allclose(lhs, 2.0 * disp.T0 * 1.012**2, rtol=1e-5)


def test_invariant_decimation_bounds_the_curves() -> None:
    traj = _traj("default")  # 2001 samples
    disp = prepare_poinsot(traj, max_points=500)
    assert disp.herpolhode.shape[0] <= 501
    with pytest.raises(ValueError, match="max_points"):
        prepare_poinsot(traj, max_points=1)


def test_invariant_body_at_rest_has_no_construction() -> None:
    traj = pr.propagate(
        inertia_B=np.diag([1.0, 2.0, 3.0]), omega0_B=[0.0, 0.0, 0.0], duration=1.0, step=0.1
    )
    assert prepare_poinsot(traj) is None


def test_invariant_elements_and_views_registered() -> None:
    from attitude_lab.viewer.offline.screenshot import VIEWS as SHOT_VIEWS
    from attitude_lab.viewer.scene.views import ELEMENTS as SCENE_ELEMENTS
    from attitude_lab.viewer.scene.views import VIEWS

    assert "poinsot" in VIEWS and "poinsot" in SHOT_VIEWS
    for key, label in ELEMENTS.items():
        assert SCENE_ELEMENTS[key] == label


@pytest.mark.parametrize("aspect", ASPECTS)
def test_invariant_poinsot_framing_fits_and_fills(aspect) -> None:
    from attitude_lab.viewer.scene.views import frame_view

    f = frame_view("poinsot", aspect=aspect)
    assert f.layout == "single" and f.fill_height >= 0.6
    x, y = _ndc(hull_points() + f.mom_center, f, aspect)
    assert np.all(np.abs(x) <= 1.0) and np.all(np.abs(y) <= 1.0)
    _, cy = _ndc(f.mom_caption[None, :], f, aspect)
    assert y.max() < cy[0] < 1.0  # the caption sits above the construction


def test_invariant_session_builds_and_sends_the_view_only_when_shown() -> None:
    # A tab on another view computes no Poinsot data and sends no Poinsot mesh; picking the
    # view builds and sends it once; while the view is shown every compute builds it.
    import trimesh
    from attitude_lab.viewer.scene.views import SpacecraftModel
    from attitude_lab.viewer.tab.session import Session
    from fake_viser_client import FakeClient, wait_shown

    box = trimesh.creation.box(extents=(1.2, 1.0, 1.4))
    scenario = load_scenario("dzhanibekov").replace(duration=10.0)
    sess = Session(FakeClient(), scenario, model=SpacecraftModel(b"", box, "box"))
    try:
        wait_shown(sess)
        view = sess.scene.poinsot
        assert sess.prepared.poinsot is None and view._sent is None
        sess.set_view("poinsot")
        assert view.active and view._sent is not None
        assert view.ellipsoid.vertices.shape[0] > 100  # the mesh went to the scene
        sess.apply(rates_deg_s=(1.0, 90.0, 1.0))
        wait_shown(sess)
        assert sess.prepared.poinsot is not None and view._sent is sess.prepared.poinsot
        sess.set_view("momentum")
        assert not view.active and view.root.visible is False
    finally:
        sess.close()


def test_invariant_each_part_is_labelled_where_it_is_drawn() -> None:
    # Issue 20.4: labels on the Poinsot view (invariable plane, polhode, herpolhode, omega, h).
    # Oracle: the drawn geometry itself: each label sits on its part, in the frame the part
    # moves with, and follows the part's and the labels' toggles.
    import trimesh
    from attitude_lab.viewer.scene.views import SpacecraftModel
    from attitude_lab.viewer.tab.session import Session
    from fake_viser_client import FakeClient, wait_shown

    box = trimesh.creation.box(extents=(1.2, 1.0, 1.4))
    sess = Session(
        FakeClient(),
        load_scenario("dzhanibekov").replace(duration=10.0),
        model=SpacecraftModel(b"", box, "box"),
    )
    try:
        wait_shown(sess)
        sess.set_view("poinsot")
        sess.set_time(2.0)
        view = sess.scene.poinsot
        d = view._sent
        labels = view.part_labels
        assert all(label.visible for label in labels.values())
        assert {k: v.args[1] for k, v in labels.items()} == {
            "invariable_plane": "invariable plane",
            "polhode": "polhode",
            "herpolhode": "herpolhode",
            "omega": "ω",
            "h": "h",
        }
        polhode = d.polhode.reshape(-1, 3).astype(float)
        assert np.min(np.linalg.norm(polhode - labels["polhode"].position, axis=1)) < 1e-6
        herpolhode = d.herpolhode.reshape(-1, 3).astype(float)
        assert np.min(np.linalg.norm(herpolhode - labels["herpolhode"].position, axis=1)) < 1e-6
        plane_at = np.asarray(labels["invariable_plane"].position)
        assert plane_at[2] == 0.0  # plane-local: on the disc
        assert np.linalg.norm(plane_at) < np.linalg.norm(d.disc[0], axis=1).max()
        contact = np.asarray(view.omega.points, dtype=float)[0, 1]
        w_at = np.asarray(labels["omega"].position)
        assert np.linalg.norm(np.cross(w_at, contact)) < 1e-4 * np.linalg.norm(contact) ** 2
        assert np.linalg.norm(w_at) > np.linalg.norm(contact)
        sess.set_visible("polhode", False)
        assert not labels["polhode"].visible and labels["herpolhode"].visible
        sess.set_visible("labels", False)
        assert not any(label.visible for label in labels.values())
        sess.set_visible("labels", True)
        sess.set_view("momentum")
        assert not any(label.visible for label in labels.values())
    finally:
        sess.close()
