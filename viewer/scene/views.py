"""The 3D scene of one browser tab: spacecraft view and momentum-space view, side by side.

Layout (world = viser's scene, +z up, metres):

* ``/sc`` (placed by :func:`frame_view`): the inertial frame N of the spacecraft view. Its pose is
  the camera-frame rotation ``R_DN`` (identity for "inertial", ``R(q)^T`` for "body" so the body
  looks fixed, the rotation taking ``h_N`` to +z for "momentum"). Children: the inertial axes,
  ``/sc/body`` posed by ``q_BN`` (:func:`viewer.compute.frames.quat_xyzw_to_wxyz`) holding the mesh
  and
  the body axes, and the ``omega_N = R(q) omega_B`` and ``h_N`` arrows in N components.
* ``/mom`` (placed by :func:`frame_view`): momentum space of Vincenzi sec. 3 (Figs. 3 and 8),
  in body axes, scaled by :attr:`DisplayGeometry.scale` (``|h0|`` maps to
  :data:`MOMENTUM_RADIUS` or less, so the view fits beside the spacecraft). ``/mom/body`` holds
  the energy ellipsoid (green) and momentum sphere (blue) of the initial state, the separatrices,
  the ``h_B`` path (red) and the current ``h_B`` marker. In the "momentum" camera frame
  ``/mom/body`` turns with the body so ``h`` stays along +z; otherwise the body axes are the
  world axes, as in Vincenzi's figure.

Heavy geometry is sent when a trajectory arrives (:meth:`SceneHandles.show_geometry`); every
animation frame only sends poses and two small arrows (:meth:`SceneHandles.show_state`).

Framing (:func:`frame_view`): the GUI panel is docked on the right, so the canvas is the free
area; the camera looks from a fixed direction (azimuth 35 deg, elevation 22 deg: ``x_N`` points
to the lower left, ``y_N`` to the right, ``z_N`` up, never onto one another), the two views sit
side by side or stacked (whichever draws them larger in the canvas' aspect), and the distance
makes the objects fill :data:`FILL_HEIGHT` of the height (or :data:`FILL_WIDTH` of the width).
Captions are world-level labels above each object, so they never turn with the body.
"""

from __future__ import annotations

import io
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

import numpy as np
from attitude_lab.propagation.core.quaternion import (
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
)
from attitude_lab.viewer.compute.frames import wxyz_of
from attitude_lab.viewer.compute.geometry import (
    MARKER_RADIUS_RANGE,
    MOMENTUM_RADIUS,
    DisplayGeometry,
    point_beyond,
)
from attitude_lab.viewer.compute.playback import rotate_vector
from attitude_lab.viewer.compute.poinsot import hull_points
from attitude_lab.viewer.scene.poinsot_view import ELEMENTS as POINSOT_ELEMENTS
from attitude_lab.viewer.scene.poinsot_view import PoinsotView
from attitude_lab.viewer.server.fastpose import set_position, set_prop, set_wxyz
from numpy.typing import NDArray

__all__ = [
    "CAMERA_FRAMES",
    "Framing",
    "MOMENTUM_CENTER",
    "SPACECRAFT_CENTER",
    "VIEWS",
    "DisplayGeometry",
    "SceneHandles",
    "SpacecraftModel",
    "camera_pose",
    "display_rotation",
    "frame_view",
    "load_spacecraft_model",
    "mesh_resource",
]

log = logging.getLogger(__name__)

#: "poinsot": Poinsot's construction in the inertial frame (viewer.scene.poinsot_view), alone.
VIEWS = ("both", "spacecraft", "momentum", "poinsot")
CAMERA_FRAMES = ("inertial", "body", "momentum")

# Default placements (the 16:9 side-by-side layout); frame_view moves them per window.
SPACECRAFT_CENTER = np.array([0.0, 4.2, 0.0])
MOMENTUM_CENTER = np.array([0.0, -4.2, 0.0])
#: An arrow tip moving less than this [scene m] is not re-sent (far below a pixel: the views
#: span about 6 scene m of a canvas of at most a few thousand pixels).
TIP_RESOLUTION = 1e-4
#: Length [scene m] of the momentum-space axes (a little beyond the surfaces).
MOMENTUM_AXIS_LENGTH = 2.95
INERTIAL_AXIS_LENGTH = 3.8
BODY_AXIS_LENGTH = 2.2
#: Radius [scene m] of a sphere holding the turning body: mesh (3.44 m) and body axes. The
#: arrows (geometry.ARROW_LENGTH, 3.9 m at their longest) may reach a little beyond it, as the
#: inertial axes' tips (framed as points) do: framed for them, the body would be drawn smaller.
SPACECRAFT_RADIUS = 3.5
#: Gap [scene m] between an arrow's tip and its label.
ARROW_LABEL_GAP = 0.2
#: Camera direction (from the target to the camera).
CAMERA_AZIMUTH_DEG = 35.0
CAMERA_ELEVATION_DEG = 22.0
#: Fraction of the canvas height (width) the framed objects fill, at most.
FILL_HEIGHT = 0.8
FILL_WIDTH = 0.92
#: Least fraction of the height the framed views must span (issue 7 asks >= 60 % measured;
#: the hull estimate is ~10 % above what the pixels show).
MIN_FILL_HEIGHT = 0.72
#: Gap [scene m] between the two views, and between an object and its caption.
VIEW_GAP = 0.6
CAPTION_GAP = 0.35
#: Height [scene m] reserved for a caption line in the layout, and the caption line's share
#: of the canvas height (a 14 px label in a 700-1000 px canvas) and its gap above the object.
CAPTION_HEIGHT = 0.5
CAPTION_FRACTION = 0.03
CAPTION_GAP_NDC = 0.03
#: Lines of a view's caption: its title and the on-canvas readout (SceneHandles.show_readout).
CAPTION_LINES = 2
#: h_B path line width [px]: constant on screen whatever the zoom (a line, not a tube).
PATH_WIDTH_PX = 2.5

GREEN = (40, 170, 70)
BLUE = (50, 110, 230)
RED = (220, 30, 30)
OMEGA_COLOR = (200, 0, 200)
H_COLOR = (255, 140, 0)
IDENTITY_WXYZ = np.array([1.0, 0.0, 0.0, 0.0])

#: The mesh ships as package data: the top-level ``assets/`` folder is installed as the
#: ``viewer.assets`` package (pyproject.toml), in a wheel as in an editable checkout.
MESH_PACKAGE = "attitude_lab.viewer.assets"
MESH_NAME = "spacecraft.glb"
FALLBACK_SOURCE = "box (fallback)"


@dataclass(frozen=True)
class SpacecraftModel:
    """The spacecraft shown: GLB bytes for the browser and the trimesh mesh (for its inertia).

    ``mesh`` and ``glb`` are a plain box, and ``source`` is :data:`FALLBACK_SOURCE`, when the
    mesh cannot be read.
    """

    glb: bytes
    mesh: Any
    source: str


def mesh_resource() -> Traversable:
    """The packaged mesh, ``viewer.assets/spacecraft.glb``, found with ``importlib.resources``.

    Raises ``ModuleNotFoundError`` when ``viewer.assets`` is not installed (an editable install
    made before the package existed: rerun ``pip install -e .``).
    """
    return resources.files(MESH_PACKAGE) / MESH_NAME


def load_spacecraft_model(path: str | os.PathLike[str] | None = None) -> SpacecraftModel:
    """Load the spacecraft mesh (trimesh): ``path``, or by default :func:`mesh_resource`.

    A box and a logged warning (naming the reason) if the mesh cannot be found or read.
    """
    import trimesh  # heavy (scipy, networkx...): imported when the mesh is loaded, once

    where = str(path) if path is not None else f"{MESH_PACKAGE}/{MESH_NAME}"
    try:
        # Bytes, not a path: a resource need not be a file on disk (e.g. a zipped install).
        glb = Path(path).read_bytes() if path is not None else mesh_resource().read_bytes()
        mesh = trimesh.load(io.BytesIO(glb), file_type="glb", force="mesh")
        return SpacecraftModel(glb=glb, mesh=mesh, source=where)
    except (OSError, ValueError, ImportError) as exc:
        log.warning("spacecraft mesh %s unavailable (%s); showing a box instead", where, exc)
    box = trimesh.creation.box(extents=(1.2, 1.0, 1.4))
    box.visual.face_colors = (200, 170, 60, 255)
    return SpacecraftModel(glb=box.export(file_type="glb"), mesh=box, source=FALLBACK_SOURCE)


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


def camera_basis() -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(to_camera, right, up)`` unit vectors (3,) of the fixed camera direction."""
    az, el = np.radians(CAMERA_AZIMUTH_DEG), np.radians(CAMERA_ELEVATION_DEG)
    to_camera = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    forward = -to_camera
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return to_camera, right, up


@dataclass(frozen=True)
class Framing:
    """Camera and object placement of one view for one canvas aspect (scene metres)."""

    position: NDArray[np.float64]  # camera (3,)
    look_at: NDArray[np.float64]  # (3,)
    sc_center: NDArray[np.float64]  # /sc origin (3,)
    mom_center: NDArray[np.float64]  # /mom origin (3,)
    sc_caption: NDArray[np.float64]  # caption anchor (bottom-centre of the text) (3,)
    mom_caption: NDArray[np.float64]
    layout: str  # "single", "side" or "stacked"
    fill_height: float  # fraction of the canvas height the framed box spans (orthographic)


def _sphere_points(radius: float, n: int = 64) -> NDArray[np.float64]:
    """``(n, 3)`` points spread over a sphere (Fibonacci lattice): a turning body's hull."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + 5.0**0.5) * k
    r = np.sqrt(1.0 - z * z)
    return radius * np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def _object_points(kind: str, camera_frame: str) -> NDArray[np.float64]:
    """Points ``(k, 3)`` (relative to the object's origin) that must be inside the frame."""
    tip = INERTIAL_AXIS_LENGTH + 0.3  # axis and its label
    if kind == "poinsot":  # inertial whatever the camera frame; scaled to a fixed hull
        return hull_points()
    if kind == "momentum":  # surfaces within MOMENTUM_RADIUS, axes (+x, +y, +z) beyond
        axes = np.eye(3) * (MOMENTUM_AXIS_LENGTH + 0.3)
        if camera_frame == "momentum":  # the body axes turn
            return _sphere_points(MOMENTUM_AXIS_LENGTH + 0.3)
        return np.vstack([_sphere_points(MOMENTUM_RADIUS), axes])
    if camera_frame == "inertial":
        return np.vstack([_sphere_points(SPACECRAFT_RADIUS), np.eye(3) * tip])
    return _sphere_points(tip)


def frame_view(
    view: str, *, aspect: float = 16.0 / 9.0, fov_deg: float = 75.0, camera_frame: str = "inertial"
) -> Framing:
    """Camera pose and placement framing ``view`` in a canvas of ``aspect`` (width / height).

    ``fov_deg`` is the camera's vertical field of view. The objects (each with its caption
    above it) fill :data:`FILL_HEIGHT` of the canvas height unless the width limits them
    (:data:`FILL_WIDTH`), in perspective; for "both" the layout (side by side or stacked)
    that draws them larger is chosen among those spanning at least :data:`MIN_FILL_HEIGHT`.
    ``camera_frame`` other than "inertial" turns the inertial axes, so their tips are framed
    as a sphere.
    """
    if view not in VIEWS:
        raise ValueError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
    if camera_frame not in CAMERA_FRAMES:
        raise ValueError(
            f"camera frame must be one of {', '.join(CAMERA_FRAMES)}; got {camera_frame!r}"
        )
    if not (np.isfinite(aspect) and aspect > 0):
        raise ValueError(f"aspect must be a positive number; got {aspect!r}")
    if not (np.isfinite(fov_deg) and 1.0 <= fov_deg <= 170.0):
        raise ValueError(f"fov_deg must be within [1, 170] deg; got {fov_deg!r}")
    to_camera, right, up = camera_basis()
    tan_half = float(np.tan(np.radians(fov_deg) / 2.0))
    sc_pts = _object_points("spacecraft", camera_frame)
    # The Poinsot view takes the momentum view's slot (mom_center, mom_caption).
    mom_pts = _object_points("poinsot" if view == "poinsot" else "momentum", camera_frame)

    def ortho_box(pts: NDArray) -> NDArray:
        x, y = pts @ right, pts @ up
        top = y.max() + CAPTION_GAP + CAPTION_HEIGHT * CAPTION_LINES
        return np.array([x.min(), x.max(), y.min(), top])

    sc_box, mom_box = ortho_box(sc_pts), ortho_box(mom_pts)
    zero = np.zeros(2)
    # (name, shift of the spacecraft, shift of the momentum view); None: that view is hidden.
    layouts: list[tuple[str, NDArray | None, NDArray | None]]
    if view == "spacecraft":
        layouts = [("single", zero, None)]
    elif view in ("momentum", "poinsot"):
        layouts = [("single", None, zero)]
    else:
        layouts = [
            ("side", np.array([mom_box[1] - sc_box[0] + VIEW_GAP, 0.0]), zero),
            ("stacked", np.array([0.0, mom_box[3] - sc_box[2] + VIEW_GAP]), zero),
        ]
    # the captions' height in NDC units (2 = full height)
    cap_ndc = 2.0 * CAPTION_FRACTION * CAPTION_LINES

    def project(pts: NDArray, shift: NDArray, dist: float) -> tuple[NDArray, NDArray]:
        """NDC x, y of world points (relative to the look-at point ``shift`` away)."""
        rel = pts - shift
        depth = dist - rel @ to_camera
        return (rel @ right) / (depth * tan_half * aspect), (rel @ up) / (depth * tan_half)

    def evaluate(layout: tuple, dist: float, look: NDArray) -> tuple[NDArray, dict]:
        """NDC box [x0, x1, y0, y1] of the objects and their captions; caption NDC y."""
        boxes, captions = [], {}
        for key, off, pts in (("sc", layout[1], sc_pts), ("mom", layout[2], mom_pts)):
            if off is None:
                continue
            centre = off[0] * right + off[1] * up
            x, y = project(pts + centre, look, dist)
            cx, cy = project(centre[None, :], look, dist)
            bottom = float(y.max()) + CAPTION_GAP_NDC
            captions[key] = (centre, float(cy[0]), bottom)
            boxes.append([x.min(), x.max(), y.min(), bottom + cap_ndc])
        arr = np.array(boxes)
        return np.array([arr[:, 0].min(), arr[:, 1].max(), arr[:, 2].min(), arr[:, 3].max()]), (
            captions
        )

    def solve(layout: tuple) -> tuple[float, NDArray, NDArray, dict]:
        """Distance and look-at point centring the layout at the wanted fill."""
        offs = [o for o in (layout[1], layout[2]) if o is not None]
        look = np.zeros(3)
        for o in offs:
            look = look + (o[0] * right + o[1] * up) / len(offs)
        lo, hi = 0.5, 500.0
        for _ in range(3):  # re-centre, then re-solve the distance
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                box, _caps = evaluate(layout, mid, look)
                fits = (box[3] - box[2]) / 2 <= FILL_HEIGHT and (box[1] - box[0]) / 2 <= FILL_WIDTH
                if fits and not rel_depth_ok(layout, mid, look):
                    hi = mid
                else:
                    lo = mid
            dist = hi
            box, caps = evaluate(layout, dist, look)
            cx, cy = (box[0] + box[1]) / 2, (box[2] + box[3]) / 2
            look = look + cx * tan_half * aspect * dist * right + cy * tan_half * dist * up
            lo, hi = 0.5 * dist, 2.0 * dist
        box, caps = evaluate(layout, dist, look)
        return dist, look, box, caps

    def rel_depth_ok(layout: tuple, dist: float, look: NDArray) -> bool:
        """Negated: every point in front of the camera (with margin)."""
        for o, pts in ((layout[1], sc_pts), (layout[2], mom_pts)):
            if o is None:
                continue
            centre = o[0] * right + o[1] * up
            if np.min(dist - (pts + centre - look) @ to_camera) < 0.5:
                return True
        return False

    results = [(layout, *solve(layout)) for layout in layouts]
    tall = [r for r in results if (r[3][3] - r[3][2]) / 2 >= MIN_FILL_HEIGHT]
    layout, dist, look, box, caps = min(tall or results, key=lambda r: r[1])

    def caption_point(key: str) -> NDArray[np.float64]:
        if key not in caps:
            return np.zeros(3)
        centre, cy, bottom = caps[key]
        # A point at the centre's depth whose NDC y is ``bottom``: text grows upward from it.
        depth = dist - (centre - look) @ to_camera
        return centre + up * ((bottom - cy) * depth * tan_half)

    sc_center = layout[1][0] * right + layout[1][1] * up if layout[1] is not None else np.zeros(3)
    mom_center = layout[2][0] * right + layout[2][1] * up if layout[2] is not None else np.zeros(3)
    return Framing(
        position=look + to_camera * dist,
        look_at=look,
        sc_center=sc_center,
        mom_center=mom_center,
        sc_caption=caption_point("sc"),
        mom_caption=caption_point("mom"),
        layout=layout[0],
        fill_height=float((box[3] - box[2]) / 2),
    )


def camera_pose(
    view: str, *, aspect: float = 16.0 / 9.0, fov_deg: float = 75.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Camera ``(position, look_at)`` [scene m] framing ``view`` (see :func:`frame_view`)."""
    f = frame_view(view, aspect=aspect, fov_deg=fov_deg)
    return f.position, f.look_at


SPACECRAFT_CAPTIONS = {
    "inertial": "Spacecraft - inertial frame N",
    "body": "Spacecraft - body frame B (body held fixed)",
    "momentum": "Spacecraft - momentum frame (h_N up)",
}
MOMENTUM_CAPTION = "Momentum space h_B / |h0| - body frame B"
#: Elements that only mean something for torque-free dynamics (hidden for a prescribed rate).
MOMENTUM_ONLY = ("ellipsoid", "sphere", "path", "separatrices", "marker")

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
    **POINSOT_ELEMENTS,
}


class SceneHandles:
    """The scene nodes of one client (``client.scene``) and the two update paths."""

    def __init__(self, scene: Any, model: SpacecraftModel) -> None:
        self._scene = scene
        #: The client's scene API (viser's ``SceneApi``): for nodes a panel adds of its own.
        self.api = scene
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
        # Labelled at their tips (moved with them), so "watch h_N not move" can be seen.
        self.omega_label = s.add_label("/sc/omega_label", "ω", position=(0.0, 0.0, 0.0))
        self.h_label = s.add_label("/sc/h_label", "h", position=(0.0, 0.0, 0.0))
        self.mom = s.add_frame("/mom", show_axes=False, position=MOMENTUM_CENTER)
        self.mom_body = s.add_frame("/mom/body", show_axes=False)
        self._visible: dict[str, bool] = {key: True for key in ELEMENTS}
        self._last_pose: dict[str, tuple[float, ...]] = {}
        self._sphere_first = False
        self.ellipsoid = self._add_surface("ellipsoid")
        self.sphere = self._add_surface("sphere")
        empty = np.zeros((1, 2, 3), np.float32)
        self.separatrices = s.add_line_segments(
            "/mom/body/separatrices", empty, (20, 80, 20), thickness=1.5, thickness_units="screen"
        )
        self.path = s.add_line_segments(
            "/mom/body/path", empty, RED, thickness=PATH_WIDTH_PX, thickness_units="screen"
        )
        self.marker = s.add_icosphere(
            "/mom/body/marker", radius=MARKER_RADIUS_RANGE[1], color=(255, 220, 0)
        )
        self.h_body = s.add_arrows(
            "/mom/body/h_vec", empty, RED, shaft_radius=0.025, head_radius=0.07, head_length=0.18
        )
        self.mom_axes = s.add_frame(
            "/mom/body/axes", axes_length=MOMENTUM_AXIS_LENGTH, axes_radius=0.015
        )
        self.mom_note = s.add_label(
            "/mom/note",
            "Prescribed rate history: the energy ellipsoid and momentum sphere\n"
            "(torque-free dynamics) do not apply to this scenario.",
            position=(0.0, 0.0, 0.0),
            anchor="center-center",
            visible=False,
        )
        hl = MOMENTUM_AXIS_LENGTH + 0.15
        # Captions live at the world level: they never turn with the body or the frame.
        self.labels = {
            "sc_title": s.add_label(
                "/captions/sc",
                SPACECRAFT_CAPTIONS["inertial"],
                position=(0.0, 0.0, 0.0),
                anchor="bottom-center",
            ),
            "mom_title": s.add_label(
                "/captions/mom",
                MOMENTUM_CAPTION,
                position=(0.0, 0.0, 0.0),
                anchor="bottom-center",
            ),
            "xN": s.add_label("/sc/xN", "x_N", position=(L + 0.2, 0, 0)),
            "yN": s.add_label("/sc/yN", "y_N", position=(0, L + 0.2, 0)),
            "zN": s.add_label("/sc/zN", "z_N", position=(0, 0, L + 0.2)),
            "xB": s.add_label("/sc/body/xB", "x_B", position=(BODY_AXIS_LENGTH + 0.15, 0, 0)),
            "yB": s.add_label("/sc/body/yB", "y_B", position=(0, BODY_AXIS_LENGTH + 0.15, 0)),
            "zB": s.add_label("/sc/body/zB", "z_B", position=(0, 0, BODY_AXIS_LENGTH + 0.15)),
            "hx": s.add_label("/mom/body/hx", "h_x", position=(hl, 0, 0)),
            "hy": s.add_label("/mom/body/hy", "h_y", position=(0, hl, 0)),
            "hz": s.add_label("/mom/body/hz", "h_z", position=(0, 0, hl)),
        }
        self._caption_text: dict[str, str] = {}  # the captions' text as last sent
        self._titles = (SPACECRAFT_CAPTIONS["inertial"], MOMENTUM_CAPTION)
        self._readout = ("", "")  # the on-canvas readout lines under them (show_readout)
        self.geometry: DisplayGeometry | None = None
        self.view = "both"
        self.framing: Framing | None = None
        self.poinsot = PoinsotView(s)  # the "poinsot" view's nodes (viewer.scene.poinsot_view)
        self.apply_framing(frame_view("both"))

    def _add_surface(self, key: str) -> Any:
        """(Re-)create the ellipsoid or sphere node; a new node is drawn after the older ones."""
        color, opacity = (GREEN, 0.38) if key == "ellipsoid" else (BLUE, 0.3)
        geom = self.geometry if hasattr(self, "geometry") else None
        verts, faces = (
            (geom.ellipsoid if key == "ellipsoid" else geom.sphere)
            if geom is not None
            else (np.zeros((3, 3), np.float32), np.array([[0, 1, 2]], np.uint32))
        )
        # A fresh name each time: the browser then builds a new three.js object (a higher id,
        # drawn later among equally distant transparent objects) instead of reusing the old one.
        self._surface_count = getattr(self, "_surface_count", 0) + 1
        return self._scene.add_mesh_simple(
            f"/mom/body/{key}_{self._surface_count}",
            verts,
            faces,
            color=color,
            opacity=opacity,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
            visible=self._visible[key] and not (geom is not None and geom.prescribed),
        )

    def apply_framing(self, framing: Framing) -> None:
        """Place the two views and their captions (the camera is the session's)."""
        self.framing = framing
        self.sc.position = framing.sc_center
        self.mom.position = framing.mom_center
        self.labels["sc_title"].position = framing.sc_caption
        self.labels["mom_title"].position = framing.mom_caption
        self.poinsot.place(framing.mom_center, framing.mom_caption)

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
            **{key: self.poinsot.nodes()[key] for key in POINSOT_ELEMENTS},
        }

    def set_visible(self, key: str, visible: bool) -> None:
        self._visible[key] = bool(visible)
        self.poinsot.set_visible(key, visible)  # its own parts, and its omega, h and labels
        if key in POINSOT_ELEMENTS:
            return
        hidden_by_note = self.geometry is not None and self.geometry.prescribed
        for node in self.elements()[key]:
            node.visible = visible and not (hidden_by_note and key in MOMENTUM_ONLY)
        if key in ("omega", "h", "labels"):  # an arrow's label needs its arrow and the labels
            on = self._visible["labels"]
            self.omega_label.visible = on and self._visible["omega"]
            self.h_label.visible = on and self._visible["h"]
        if key == "labels":
            self._show_captions()

    def set_view(self, view: str) -> None:
        if view not in VIEWS:
            raise ValueError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
        self.view = view
        self.sc.visible = view in ("both", "spacecraft")
        self.mom.visible = view in ("both", "momentum")
        self.poinsot.set_active(view == "poinsot")
        self._show_captions()

    def _show_captions(self) -> None:
        on = self._visible["labels"]
        self.labels["sc_title"].visible = on and self.view in ("both", "spacecraft")
        self.labels["mom_title"].visible = on and self.view in ("both", "momentum")

    def set_titles(self, camera_frame: str) -> None:
        self._titles = (
            SPACECRAFT_CAPTIONS[camera_frame],
            MOMENTUM_CAPTION
            if camera_frame != "momentum"
            else "Momentum space h_B / |h0| - body frame B, turned so h is up",
        )
        self._write_captions()

    def show_run_readout(
        self, traj: Any, t: float, omega_B: Sequence[float], h_B: Sequence[float]
    ) -> None:
        """:meth:`show_readout` of ``traj`` (a Trajectory) at ``t`` [s], the pose's ``omega_B``
        [rad/s] and ``h_B`` [N m s]: ``T`` is the run's own (a dissipative run's is its rigid
        rate's), interpolated at ``t``."""
        self.show_readout(
            t=float(t),
            T=float(np.interp(t, traj.t, traj.T)),
            h_norm=math.sqrt(sum(float(c) * float(c) for c in h_B)),
            omega_deg_s=math.degrees(math.sqrt(sum(float(c) * float(c) for c in omega_B))),
        )

    def show_readout(self, *, t: float, T: float, h_norm: float, omega_deg_s: float) -> None:  # noqa: N803
        """The on-canvas readout under each view's title (issue 20.4: readable on a projector
        without the panel): ``t`` [s] and ``|ω|`` [deg/s] under the spacecraft's, ``T`` [J]
        and ``|h|`` [N m s] under momentum space's. Sent only when the text changed."""
        self._readout = (
            f"t = {t:.2f} s   |ω| = {omega_deg_s:.4g} deg/s",
            f"t = {t:.2f} s   T = {T:.6g} J   |h| = {h_norm:.6g} N m s",
        )
        self._write_captions()

    def _write_captions(self) -> None:
        keys = ("sc_title", "mom_title")
        for key, title, line in zip(keys, self._titles, self._readout, strict=True):
            text = f"{title}\n{line}" if line else title
            if self._caption_text.get(key) != text:
                self._caption_text[key] = text
                self.labels[key].text = text

    def show_geometry(self, geom: DisplayGeometry) -> None:
        """Send a new trajectory's momentum-space geometry (once per trajectory)."""
        self.geometry = geom
        if geom.sphere_first != self._sphere_first:
            # Draw order is creation order: re-create both, the inner surface first.
            self.ellipsoid.remove()
            self.sphere.remove()
            order = ("sphere", "ellipsoid") if geom.sphere_first else ("ellipsoid", "sphere")
            for key in order:
                setattr(self, key, self._add_surface(key))
            self._sphere_first = geom.sphere_first
        else:
            self.ellipsoid.vertices, self.ellipsoid.faces = geom.ellipsoid
            self.sphere.vertices, self.sphere.faces = geom.sphere
        self.separatrices.points = geom.separatrices
        self.path.points = geom.path
        self.marker.radius = geom.marker_radius
        for key in MOMENTUM_ONLY:
            self.set_visible(key, self._visible[key])
        self.mom_note.visible = geom.prescribed
        self.mom_axes.visible = not geom.prescribed

    def show_state(
        self,
        *,
        q: Sequence[float],
        omega_B: Sequence[float],
        h_B: Sequence[float],
        camera_frame: str,
    ) -> None:
        """Pose the scene at one instant: ``q_BN`` (4,), ``omega_B`` [rad/s], ``h_B`` [N m s].

        The per-frame path of every tab: plain float arithmetic (numpy's per-call overhead
        dominates on 3-vectors), and a frame orientation is re-sent only when it changed.
        """
        geom = self.geometry
        if geom is None:
            return
        omega_N = rotate_vector(q, omega_B)
        h_N = rotate_vector(q, h_B)
        if camera_frame == "inertial":
            r_dn: Sequence[float] = (0.0, 0.0, 0.0, 1.0)
        else:
            r_dn = display_rotation(camera_frame, np.asarray(q), np.asarray(h_N)).tolist()
        self._set_wxyz(self.sc, "sc", r_dn)
        set_wxyz(self.body, wxyz_of(q))
        ws, hs = geom.omega_scale, geom.h_scale
        w_tip = (omega_N[0] * ws, omega_N[1] * ws, omega_N[2] * ws)
        if self._set_tip(self.omega, "omega", w_tip):
            set_position(self.omega_label, point_beyond(w_tip, ARROW_LABEL_GAP))
        h_tip = (h_N[0] * hs, h_N[1] * hs, h_N[2] * hs)
        if self._set_tip(self.h, "h", h_tip):
            set_position(self.h_label, point_beyond(h_tip, ARROW_LABEL_GAP))
        if camera_frame == "momentum":
            self._set_wxyz(self.mom_body, "mom_body", quat_multiply(r_dn, q).tolist())
        else:
            self._set_wxyz(self.mom_body, "mom_body", (0.0, 0.0, 0.0, 1.0))
        k = geom.scale
        h_scene = (h_B[0] * k, h_B[1] * k, h_B[2] * k)
        if self._set_tip(self.h_body, "h_body", h_scene):
            set_position(self.marker, h_scene)
        self.poinsot.show_state(q, h_B)  # nothing unless the Poinsot view is shown

    def _set_tip(self, node: Any, key: str, tip: Sequence[float]) -> bool:
        """``node.points`` = the segment origin -> ``tip`` [scene m], sent only when ``tip``
        moved by more than :data:`TIP_RESOLUTION` since it was last sent (torque-free, ``h_N``
        is constant: its arrow is then sent once, not every frame of every tab). True if sent."""
        value = tuple(round(float(c) / TIP_RESOLUTION) for c in tip)
        if self._last_pose.get(key) == value:
            return False
        self._last_pose[key] = value
        set_prop(node, "points", np.array([[[0.0, 0.0, 0.0], tip]], np.float32))
        return True

    def _set_wxyz(self, node: Any, key: str, q: Sequence[float]) -> None:
        """``node.wxyz`` from ``q = [x, y, z, w]``, skipped when it is what was last sent."""
        value = tuple(float(c) for c in q)
        if self._last_pose.get(key) != value:
            self._last_pose[key] = value
            set_wxyz(node, wxyz_of(value))
