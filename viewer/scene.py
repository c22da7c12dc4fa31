"""The 3D scene of one browser tab: spacecraft view and momentum-space view, side by side.

Layout (world = viser's scene, +z up, metres):

* ``/sc`` at :data:`SPACECRAFT_CENTER`: the inertial frame N of the spacecraft view. Its pose is
  the camera-frame rotation ``R_DN`` (identity for "inertial", ``R(q)^T`` for "body" so the body
  looks fixed, the rotation taking ``h_N`` to +z for "momentum"). Children: the inertial axes,
  ``/sc/body`` posed by ``q_BN`` (:func:`viewer.frames.quat_xyzw_to_wxyz`) holding the mesh and
  the body axes, and the ``omega_N = R(q) omega_B`` and ``h_N`` arrows in N components.
* ``/mom`` at :data:`MOMENTUM_CENTER`: momentum space of seed 000 section 3 (Figs. 3 and 8),
  in body axes, scaled by :attr:`DisplayGeometry.scale` (``|h0|`` maps to
  :data:`MOMENTUM_RADIUS` or less, so the view fits beside the spacecraft). ``/mom/body`` holds
  the energy ellipsoid (green) and momentum sphere (blue) of the initial state, the separatrices,
  the ``h_B`` path (red) and the current ``h_B`` marker. In the "momentum" camera frame
  ``/mom/body`` turns with the body so ``h`` stays along +z; otherwise the body axes are the
  world axes, as in the seed's figure.

Heavy geometry is sent when a trajectory arrives (:meth:`SceneHandles.show_geometry`); every
animation frame only sends poses and two small arrows (:meth:`SceneHandles.show_state`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from propagation.polhode import energy_ellipsoid_mesh, momentum_sphere_mesh, separatrices
from propagation.quaternion import quat_conjugate, quat_from_axis_angle, quat_multiply, quat_rotate
from propagation.trajectory import Trajectory

from .frames import quat_xyzw_to_wxyz

__all__ = [
    "CAMERA_FRAMES",
    "MOMENTUM_CENTER",
    "SPACECRAFT_CENTER",
    "VIEWS",
    "DisplayGeometry",
    "SceneHandles",
    "SpacecraftModel",
    "camera_pose",
    "display_rotation",
    "load_spacecraft_model",
    "prepare_geometry",
]

log = logging.getLogger(__name__)

VIEWS = ("both", "spacecraft", "momentum")
CAMERA_FRAMES = ("inertial", "body", "momentum")

# The momentum view sits on the -y side so the default cameras see it from +y: the presets spin
# mostly about body +y, and a polhode on the far side of two translucent surfaces reads as grey.
SPACECRAFT_CENTER = np.array([0.0, 4.2, 0.0])
MOMENTUM_CENTER = np.array([0.0, -4.2, 0.0])
#: Radius [scene m] that the largest of |h0| and the ellipsoid's semi-axes is drawn at.
MOMENTUM_RADIUS = 2.6
#: Length [scene m] of the omega and h arrows at their largest magnitude over the run.
ARROW_LENGTH = 3.0
INERTIAL_AXIS_LENGTH = 3.9
BODY_AXIS_LENGTH = 2.2
#: Most points of the h_B path line (a 3D line needs no more to look smooth).
PATH_POINTS = 3000
#: The path is drawn 1.5 % outside its true radius so the translucent surfaces it lies on
#: (it is their intersection) do not hide or tint it.
PATH_LIFT = 1.015

GREEN = (40, 170, 70)
BLUE = (50, 110, 230)
RED = (220, 30, 30)
OMEGA_COLOR = (200, 0, 200)
H_COLOR = (255, 140, 0)
IDENTITY_WXYZ = np.array([1.0, 0.0, 0.0, 0.0])

ASSETS = Path(__file__).resolve().parents[1] / "assets"
MESH_PATH = ASSETS / "spacecraft.glb"


@dataclass(frozen=True)
class SpacecraftModel:
    """The spacecraft shown: GLB bytes for the browser and the trimesh mesh (for its inertia).

    ``mesh`` is ``None`` (and ``glb`` a plain box) when ``assets/spacecraft.glb`` is missing.
    """

    glb: bytes
    mesh: Any
    source: str


def load_spacecraft_model(path: Path = MESH_PATH) -> SpacecraftModel:
    """Load ``assets/spacecraft.glb`` (trimesh); a box and a logged warning if it is missing."""
    import trimesh

    try:
        glb = path.read_bytes()
        mesh = trimesh.load(path, force="mesh")
        return SpacecraftModel(glb=glb, mesh=mesh, source=str(path))
    except (OSError, ValueError) as exc:
        log.warning("spacecraft mesh %s unavailable (%s); showing a box instead", path, exc)
    box = trimesh.creation.box(extents=(1.2, 1.0, 1.4))
    box.visual.face_colors = (200, 170, 60, 255)
    return SpacecraftModel(glb=box.export(file_type="glb"), mesh=box, source="box (fallback)")


@dataclass(frozen=True)
class DisplayGeometry:
    """Everything the scene needs from one trajectory, computed off the GUI path (worker thread).

    Arrays in scene units (momentum space already multiplied by ``scale``), float32 where they
    go to the browser as they are.
    """

    scale: float  # scene metres per N m s in the momentum view
    ellipsoid: tuple[NDArray[np.float32], NDArray[np.uint32]]
    sphere: tuple[NDArray[np.float32], NDArray[np.uint32]]
    separatrices: NDArray[np.float32]  # (K, 2, 3) segments
    path: NDArray[np.float32]  # (M, 2, 3) segments of the h_B path
    omega_scale: float  # arrow metres per rad/s
    h_scale: float  # arrow metres per N m s


def _segments(points: NDArray[np.float64]) -> NDArray[np.float32]:
    return np.stack([points[:-1], points[1:]], axis=1).astype(np.float32)


def prepare_geometry(
    traj: Trajectory, *, mesh_resolution: tuple[int, int] = (40, 80)
) -> DisplayGeometry:
    """Momentum-space geometry of ``traj`` (seed 000 section 3): surfaces of the initial state.

    The ellipsoid ``h^T I^-1 h = 2 T0`` and sphere ``|h| = |h0|`` are built by
    :mod:`propagation.polhode` in principal axes and returned in body axes; under torque they
    remain those of the initial state and the path leaves them (seed 000 Fig. 8).
    """
    h_B = traj.h_B
    T0 = float(traj.T[0])
    h0 = float(traj.h_norm[0])
    inertia = traj.inertia_B
    moments = np.linalg.eigvalsh(inertia)
    semi_max = float(np.sqrt(2.0 * T0 * moments[-1])) if T0 > 0 else h0
    reach = max(h0, semi_max, min(float(np.max(traj.h_norm)), 1.6 * h0))
    scale = MOMENTUM_RADIUS / reach if reach > 0 else 1.0
    n_lat, n_lon = mesh_resolution
    if T0 > 0 and h0 > 0:
        ev, ef = energy_ellipsoid_mesh(inertia, T0, n_lat=n_lat, n_lon=n_lon)
        sv, sf = momentum_sphere_mesh(h0, n_lat=n_lat, n_lon=n_lon)
        seps = separatrices(inertia, T0)
    else:  # a body at rest: nothing to draw in momentum space
        ev, ef = np.zeros((3, 3)), np.array([[0, 1, 2]])
        sv, sf = ev, ef
        seps = []
    sep_segments = (
        np.concatenate([_segments(c * scale) for c in seps])
        if seps
        else np.zeros((1, 2, 3), np.float32)
    )
    stride = max(1, int(np.ceil(h_B.shape[0] / PATH_POINTS)))
    path_pts = h_B[::stride]
    if (h_B.shape[0] - 1) % stride:
        path_pts = np.vstack([path_pts, h_B[-1:]])
    w_max = float(np.max(np.linalg.norm(traj.omega_B, axis=-1)))
    h_max = float(np.max(traj.h_norm))
    return DisplayGeometry(
        scale=scale,
        ellipsoid=((ev * scale).astype(np.float32), ef.astype(np.uint32)),
        sphere=((sv * scale).astype(np.float32), sf.astype(np.uint32)),
        separatrices=sep_segments,
        path=_segments(path_pts * scale * PATH_LIFT)
        if path_pts.shape[0] > 1
        else np.zeros((1, 2, 3), np.float32),
        omega_scale=ARROW_LENGTH / w_max if w_max > 0 else 0.0,
        h_scale=ARROW_LENGTH / h_max if h_max > 0 else 0.0,
    )


def _align_to_z(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quaternion ``[x, y, z, w]`` of the smallest rotation taking direction ``v`` to +z."""
    n = float(np.linalg.norm(v))
    if n == 0.0:
        return np.array([0.0, 0.0, 0.0, 1.0])
    u = v / n
    axis = np.cross(u, [0.0, 0.0, 1.0])
    s = float(np.linalg.norm(axis))
    c = float(u[2])
    if s < 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0]) if c > 0 else np.array([1.0, 0.0, 0.0, 0.0])
    return quat_from_axis_angle(axis / s, np.arctan2(s, c))


def display_rotation(
    camera_frame: str, q: NDArray[np.float64], h_N: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``R_DN`` as ``[x, y, z, w]``: world (display) orientation of the inertial frame N.

    "inertial": identity; "body": ``R(q)^T`` (the body then looks fixed, aligned with the world
    axes); "momentum": the rotation taking ``h_N`` to +z.
    """
    if camera_frame == "inertial":
        return np.array([0.0, 0.0, 0.0, 1.0])
    if camera_frame == "body":
        return quat_conjugate(q)
    if camera_frame == "momentum":
        return _align_to_z(h_N)
    raise ValueError(
        f"camera frame must be one of {', '.join(CAMERA_FRAMES)}; got {camera_frame!r}"
    )


def camera_pose(view: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Camera ``(position, look_at)`` [scene m] framing ``view`` (one of :data:`VIEWS`)."""
    if view == "both":
        return np.array([9.8, 3.6, 4.4]), np.array([0.0, -0.4, -0.3])
    if view == "spacecraft":
        return SPACECRAFT_CENTER + np.array([6.5, -3.0, 3.0]), SPACECRAFT_CENTER.copy()
    if view == "momentum":
        return MOMENTUM_CENTER + np.array([3.6, 5.2, 2.6]), MOMENTUM_CENTER.copy()
    raise ValueError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")


#: Scene elements the GUI can toggle: key -> label.
ELEMENTS = {
    "mesh": "Spacecraft mesh",
    "body_axes": "Body axes",
    "inertial_axes": "Inertial axes",
    "omega": "ω vector (magenta)",
    "h": "h vector (orange)",
    "ellipsoid": "Energy ellipsoid (green)",
    "sphere": "Momentum sphere (blue)",
    "path": "h_B path (red)",
    "separatrices": "Separatrices",
    "marker": "Current h_B marker",
    "labels": "Labels",
}


class SceneHandles:
    """The scene nodes of one client (``client.scene``) and the two update paths."""

    def __init__(self, scene: Any, model: SpacecraftModel) -> None:
        self._scene = scene
        s = scene
        self.sc = s.add_frame("/sc", show_axes=False, position=SPACECRAFT_CENTER)
        self.body = s.add_frame("/sc/body", show_axes=False)
        self.mesh = s.add_glb("/sc/body/mesh", model.glb)
        self.body_axes = s.add_frame(
            "/sc/body/axes", axes_length=BODY_AXIS_LENGTH, axes_radius=0.035
        )
        L = INERTIAL_AXIS_LENGTH
        axes_pts = np.array(
            [[[0, 0, 0], [L, 0, 0]], [[0, 0, 0], [0, L, 0]], [[0, 0, 0], [0, 0, L]]]
        )
        self.inertial_axes = s.add_line_segments(
            "/sc/inertial_axes", axes_pts.astype(np.float32), (90, 90, 90), thickness=0.02
        )
        self.omega = s.add_arrows(
            "/sc/omega",
            np.zeros((1, 2, 3), np.float32),
            OMEGA_COLOR,
            shaft_radius=0.04,
            head_radius=0.1,
            head_length=0.25,
        )
        self.h = s.add_arrows(
            "/sc/h",
            np.zeros((1, 2, 3), np.float32),
            H_COLOR,
            shaft_radius=0.04,
            head_radius=0.1,
            head_length=0.25,
        )
        self.mom = s.add_frame("/mom", show_axes=False, position=MOMENTUM_CENTER)
        self.mom_body = s.add_frame("/mom/body", show_axes=False)
        tri = (np.zeros((3, 3), np.float32), np.array([[0, 1, 2]], np.uint32))
        self.ellipsoid = s.add_mesh_simple(
            "/mom/body/ellipsoid",
            *tri,
            color=GREEN,
            opacity=0.38,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )
        self.sphere = s.add_mesh_simple(
            "/mom/body/sphere",
            *tri,
            color=BLUE,
            opacity=0.22,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )
        empty = np.zeros((1, 2, 3), np.float32)
        self.separatrices = s.add_line_segments(
            "/mom/body/separatrices", empty, (20, 80, 20), thickness=0.012
        )
        self.path = s.add_line_segments("/mom/body/path", empty, RED, thickness=0.045)
        self.marker = s.add_icosphere("/mom/body/marker", radius=0.12, color=(255, 220, 0))
        self.h_body = s.add_arrows(
            "/mom/body/h_vec", empty, RED, shaft_radius=0.025, head_radius=0.07, head_length=0.18
        )
        self.mom_axes = s.add_frame("/mom/body/axes", axes_length=3.0, axes_radius=0.015)
        self.labels = {
            "sc_title": s.add_label(
                "/sc/title", "Spacecraft", position=(0.0, 0.0, -3.6), anchor="center-center"
            ),
            "mom_title": s.add_label(
                "/mom/title",
                "Momentum space h_B / |h0| (body axes)",
                position=(0.0, 0.0, -3.6),
                anchor="center-center",
            ),
            "xN": s.add_label("/sc/xN", "x_N", position=(L + 0.2, 0, 0)),
            "yN": s.add_label("/sc/yN", "y_N", position=(0, L + 0.2, 0)),
            "zN": s.add_label("/sc/zN", "z_N", position=(0, 0, L + 0.2)),
            "xB": s.add_label("/sc/body/xB", "x_B", position=(BODY_AXIS_LENGTH + 0.15, 0, 0)),
            "yB": s.add_label("/sc/body/yB", "y_B", position=(0, BODY_AXIS_LENGTH + 0.15, 0)),
            "zB": s.add_label("/sc/body/zB", "z_B", position=(0, 0, BODY_AXIS_LENGTH + 0.15)),
            "hx": s.add_label("/mom/body/hx", "h_x", position=(3.15, 0, 0)),
            "hy": s.add_label("/mom/body/hy", "h_y", position=(0, 3.15, 0)),
            "hz": s.add_label("/mom/body/hz", "h_z", position=(0, 0, 3.15)),
        }
        self.geometry: DisplayGeometry | None = None

    def elements(self) -> dict[str, list[Any]]:
        """Toggle key (see :data:`ELEMENTS`) -> its scene nodes."""
        return {
            "mesh": [self.mesh],
            "body_axes": [self.body_axes],
            "inertial_axes": [self.inertial_axes],
            "omega": [self.omega],
            "h": [self.h],
            "ellipsoid": [self.ellipsoid],
            "sphere": [self.sphere],
            "path": [self.path],
            "separatrices": [self.separatrices],
            "marker": [self.marker, self.h_body],
            "labels": list(self.labels.values()),
        }

    def set_visible(self, key: str, visible: bool) -> None:
        for node in self.elements()[key]:
            node.visible = visible

    def set_view(self, view: str) -> None:
        if view not in VIEWS:
            raise ValueError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
        self.sc.visible = view in ("both", "spacecraft")
        self.mom.visible = view in ("both", "momentum")

    def set_titles(self, camera_frame: str) -> None:
        text = {
            "inertial": "Spacecraft (inertial frame N)",
            "body": "Spacecraft (body frame: body fixed)",
            "momentum": "Spacecraft (h_N along +z)",
        }[camera_frame]
        self.labels["sc_title"].text = text
        self.labels["mom_title"].text = (
            "Momentum space h_B / |h0| (body axes)"
            if camera_frame != "momentum"
            else "Momentum space (h along +z, body axes turning)"
        )

    def show_geometry(self, geom: DisplayGeometry) -> None:
        """Send a new trajectory's momentum-space geometry (once per trajectory)."""
        self.ellipsoid.vertices, self.ellipsoid.faces = geom.ellipsoid
        self.sphere.vertices, self.sphere.faces = geom.sphere
        self.separatrices.points = geom.separatrices
        self.path.points = geom.path
        self.geometry = geom

    def show_state(
        self,
        *,
        q: NDArray[np.float64],
        omega_B: NDArray[np.float64],
        h_B: NDArray[np.float64],
        camera_frame: str,
    ) -> None:
        """Pose the scene at one instant: ``q_BN`` (4,), ``omega_B`` [rad/s], ``h_B`` [N m s]."""
        geom = self.geometry
        if geom is None:
            return
        omega_N = quat_rotate(q, omega_B)
        h_N = quat_rotate(q, h_B)
        r_dn = display_rotation(camera_frame, q, h_N)
        self.sc.wxyz = quat_xyzw_to_wxyz(r_dn)
        self.body.wxyz = quat_xyzw_to_wxyz(q)
        self.omega.points = np.array([[[0, 0, 0], omega_N * geom.omega_scale]], np.float32)
        self.h.points = np.array([[[0, 0, 0], h_N * geom.h_scale]], np.float32)
        if camera_frame == "momentum":
            self.mom_body.wxyz = quat_xyzw_to_wxyz(quat_multiply(r_dn, q))
        else:
            self.mom_body.wxyz = IDENTITY_WXYZ
        h_scene = h_B * geom.scale
        self.marker.position = h_scene
        self.h_body.points = np.array([[[0, 0, 0], h_scene]], np.float32)
