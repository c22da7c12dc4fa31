"""The Poinsot view: Poinsot's construction of the motion, in the inertial frame (issue 9, sec. 1).

The numerics are :mod:`propagation.analysis.poinsot` (Vincenzi sec. 3); this module scales them
into the
scene and draws them. Two halves:

* :func:`prepare_poinsot` (worker thread, numpy only): a :class:`PoinsotDisplay` of one
  trajectory, built from at most ``max_points`` samples so its cost does not grow with the
  run's length (``benchmarks/bench_poinsot_view.py`` times it against the propagation; figures
  in docs/benchmarks.md); :func:`poinsot_pose` (the per-frame
  arithmetic, plain floats) poses it at one instant.
* :class:`PoinsotView`: the scene nodes under ``/poinsot``. Meshes and curves are sent once
  per trajectory, and only while the view is shown (a tab that never opens the view pays
  nothing for it); each frame sends only ``wxyz`` / ``position`` (and, under a torque, a
  ``scale``) and the two arrows.

Layout (world = viser's scene, +z up): ``/poinsot`` sits where :func:`viewer.scene.views.frame_view`
puts the view; its child ``/poinsot/N`` is the inertial frame N turned by the fixed rotation
``R_DN`` taking ``-h_N(0)`` to +z, so the invariable plane is horizontal *below* the
ellipsoid, which rolls on it, and ``h`` points down through the plane. (With ``h`` up the plane
would be above the ellipsoid, at about the height of the app's close perspective camera, 22 deg
above the horizon: it would be seen edge-on.) The ellipsoid is drawn single-sided and fairly
transparent, so the polhode, the herpolhode and the contact point below it keep their
colours. Everything is in N components times :attr:`PoinsotDisplay.scale` (scene metres per
rad/s):

* ``/poinsot/N/body`` posed by ``q_BN``: the body cone, the ellipsoid (green, translucent)
  ``omega^T I omega = 2 T0`` and the polhode on it (red: ``omega_B / sqrt(T / T0)``), both
  drawn scaled by ``sqrt(T / T0)`` (1 torque-free), so under a torque the polhode stays on
  the ellipsoid as it grows.
* ``/poinsot/N/plane``: the frame ``(u, v, n)`` of the plane at its centre ``d n`` (``n =
  h_N / |h|``, ``d = 2 T / |h|``): the grey disc and its grid, and the herpolhode (red) in
  the plane's coordinates, so it stays on the plane when a torque moves it. Torque-free the
  plane never moves and the herpolhode is the inertial path of ``omega_N``.
* the space cone, the contact point ``omega_N`` (black), ``omega`` (magenta, centre to
  contact point) and ``h_N`` (orange, along the plane's normal, through its centre).

The contact point is the body's point on the instantaneous axis, so its velocity is zero: the
ellipsoid rolls on the plane without slipping (tests/test_poinsot_view.py checks it on the
drawn poses). ``omega`` drawn is the rigid rate ``I^-1 h_B``, whose ``T`` and ``h`` the plane
and the ellipsoid are (for a dissipative run it differs from the frame rate).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from attitude_lab.propagation.analysis.poinsot import poinsot_geometry
from attitude_lab.propagation.core.conversions import dcm_to_quat
from attitude_lab.propagation.core.limits import CancelToken, check_cancel
from attitude_lab.propagation.core.quaternion import quat_from_axis_angle
from attitude_lab.viewer.compute.frames import wxyz_of
from attitude_lab.viewer.compute.playback import rotate_vector
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "CAPTION",
    "ELEMENTS",
    "HULL_REACH",
    "POINSOT_RADIUS",
    "PoinsotDisplay",
    "PoinsotPose",
    "PoinsotView",
    "hull_points",
    "poinsot_pose",
    "prepare_poinsot",
]

#: Radius [scene m] the disc (torque-free) is drawn at; everything else is inside it.
POINSOT_RADIUS = 2.6
#: Reach [scene m] of the ellipsoid (and of the whole construction when the plane moves): the
#: disc is at least 1.2 times the largest semi-axis, so this is its radius / 1.2.
HULL_REACH = POINSOT_RADIUS / 1.2
#: The disc is at least this many times the largest semi-axis: a floor under the ellipsoid.
DISC_MIN_FRACTION = 1.2
#: h arrow length / distance of the plane: it pierces the plane at its centre.
H_ARROW_FACTOR = 1.45
#: Most samples the geometry is built from (the curves need no more to look smooth).
MAX_POINTS = 2000
#: Curves are drawn this far off their surface (fraction of POINSOT_RADIUS), towards the
#: camera, so the translucent surfaces they lie on do not hide them.
CURVE_LIFT = 0.006
#: Polhode: drawn this factor outside the ellipsoid for the same reason.
POLHODE_LIFT = 1.012
CURVE_WIDTH_PX = 2.5

log = logging.getLogger(__name__)
CONTACT_RADIUS = 0.09

GREEN = (40, 170, 70)
PLANE_GREY = (140, 140, 140)
GRID_GREY = (95, 95, 95)
RED = (220, 30, 30)
OMEGA_COLOR = (200, 0, 200)
H_COLOR = (255, 100, 0)  # lit, it renders about the app's h orange (255, 140, 0)
CONTACT_COLOR = (25, 25, 25)  # dark: apart from the lit orange arrow, which looks yellow
BODY_CONE_COLOR = (50, 110, 230)
SPACE_CONE_COLOR = (120, 60, 200)

CAPTION = "Poinsot construction - inertial frame N (turned so h_N(0) points down)"

#: Display toggles of this view: key -> label (merged into viewer.scene.views.ELEMENTS). The ω and
#: h arrows and the labels follow the app's "omega", "h" and "labels" toggles.
ELEMENTS = {
    "poinsot_ellipsoid": "Poinsot ellipsoid (green)",
    "invariable_plane": "Invariable plane (grey)",
    "polhode": "Polhode on the ellipsoid (red)",
    "herpolhode": "Herpolhode on the plane (red)",
    "contact": "Contact point ω_N (black)",
    "cones": "Body / space cones (blue / violet)",
}
_SHARED = ("omega", "h", "labels")


Vec = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def _floats3(v: Any) -> Vec:
    return (float(v[0]), float(v[1]), float(v[2]))


def _floats4(v: Any) -> Quat:
    return (float(v[0]), float(v[1]), float(v[2]), float(v[3]))


@dataclass(frozen=True, eq=False)
class PoinsotDisplay:
    """Poinsot's construction of one trajectory in scene units (see the module docstring).

    scale : scene metres per rad/s. display_xyzw : (4,) ``R_DN``, the turn of N shown.
    T0 : kinetic energy [J] of the drawn ellipsoid. inv_inertia : (3, 3) ``I^-1`` [1/(kg m^2)]
    (rows as tuples, like the other small items: the per-frame path is plain floats).
    ellipsoid : vertices (V, 3) float32 (body axes, scene m) and faces (F, 3) uint32.
    polhode : (K, 2, 3) float32 segments, body axes, on the T0 ellipsoid; herpolhode :
    (M, 2, 3) float32 segments, plane-local ``(u, v)`` (lifted towards the ellipsoid).
    disc, grid : the plane's disc (vertices, faces) and grid segments (L, 2, 3), plane-local.
    plane_xyzw0 : (4,) the plane frame ``(u, v, n)`` at t0 as a quaternion; normal0 : (3,)
    its normal ``n``; centre0 : (3,) its centre ``d n`` [scene m].
    plane_moves : the plane moves (a torque, or a prescribed rate history).
    body_cone, space_cone : (vertices, faces) of the cones (axisymmetric, torque-free) or None.
    shape : "prolate", "oblate" or "" (no cones). note : the caption's lines below its title.
    """

    scale: float
    display_xyzw: Quat
    T0: float
    inv_inertia: tuple[Vec, Vec, Vec]
    ellipsoid: tuple[NDArray[np.float32], NDArray[np.uint32]]
    polhode: NDArray[np.float32]
    herpolhode: NDArray[np.float32]
    disc: tuple[NDArray[np.float32], NDArray[np.uint32]]
    grid: NDArray[np.float32]
    plane_xyzw0: Quat
    normal0: Vec
    centre0: Vec
    plane_moves: bool
    body_cone: tuple[NDArray[np.float32], NDArray[np.uint32]] | None
    space_cone: tuple[NDArray[np.float32], NDArray[np.uint32]] | None
    shape: str
    note: str


def _segments(points: NDArray[np.float64]) -> NDArray[np.float32]:
    if points.shape[0] < 2:
        return np.zeros((1, 2, 3), np.float32)
    return np.stack([points[:-1], points[1:]], axis=1).astype(np.float32)


def _up_to(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """``[x, y, z, w]`` of the smallest rotation taking unit ``v (3,)`` to +z."""
    axis = np.cross(v, [0.0, 0.0, 1.0])
    s, c = float(np.linalg.norm(axis)), float(v[2])
    if s < 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0]) if c > 0 else np.array([1.0, 0.0, 0.0, 0.0])
    return quat_from_axis_angle(axis / s, math.atan2(s, c))


def _mesh32(mesh: tuple[NDArray, NDArray], k: float) -> tuple[NDArray[np.float32], NDArray]:
    return (mesh[0] * k).astype(np.float32), mesh[1].astype(np.uint32)


def prepare_poinsot(
    traj: Any,
    *,
    prescribed: bool = False,
    max_points: int = MAX_POINTS,
    cancel: CancelToken | None = None,
) -> PoinsotDisplay | None:
    """Poinsot's construction of ``traj`` scaled for the scene, or ``None`` (a body at rest).

    ``traj``: a :class:`~propagation.core.trajectory.Trajectory` (``t``, ``q``, ``omega_B``,
    ``h_B``, ``inertia_B``, ``torque_B``; a dissipative run's ``rigid_omega_B`` is used).
    ``prescribed``: a prescribed rate history (Patera's kinematics): the plane moves, no
    closed polhode, no cones. ``max_points`` (>= 2): samples the curves are built from.
    ``cancel`` is checked before and after the geometry. The scale puts the disc at
    :data:`POINSOT_RADIUS` torque-free and the whole construction within :data:`HULL_REACH`
    of the centre over the run when the plane moves (the camera is framed for that hull).
    """
    if isinstance(max_points, bool) or int(max_points) != max_points or max_points < 2:
        raise ValueError(f"max_points must be an integer >= 2; got {max_points!r}")
    check_cancel(cancel)
    n = len(traj.t)
    stride = max(1, int(math.ceil(n / int(max_points))))
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    omega = np.asarray(getattr(traj, "rigid_omega_B", traj.omega_B), dtype=float)[idx]
    torque = getattr(traj, "torque_B", None)
    inertia = np.asarray(traj.inertia_B, dtype=float)
    if not np.all(np.einsum("ni,ij,nj->n", omega, inertia, omega) > 0.0):
        return None  # at rest at some sample: no ellipsoid, no plane
    geom = poinsot_geometry(
        t=np.asarray(traj.t, float)[idx],
        q_BN=np.asarray(traj.q, float)[idx],
        omega_B=omega,
        inertia_B=inertia,
        torque_B=None if torque is None else np.asarray(torque, float)[idx],
        disc_min_fraction=DISC_MIN_FRACTION,
    )
    check_cancel(cancel)
    moves = bool(geom.plane_moves or prescribed)
    semi_max = float(np.max(geom.semi_axes))
    n0 = geom.plane_normal_N[0]
    if not moves:
        k = POINSOT_RADIUS / max(geom.disc_radius, DISC_MIN_FRACTION * semi_max)
    else:  # the plane swings and the ellipsoid grows: all of it within HULL_REACH
        s = geom.ellipsoid_scale
        d = geom.plane_distance
        reach = np.maximum(np.hypot(d, geom.disc_radius * s), H_ARROW_FACTOR * d)
        k = HULL_REACH / float(np.max(np.maximum(reach, semi_max * s)))
    inv = np.linalg.inv(inertia)
    lift = CURVE_LIFT * POINSOT_RADIUS
    if geom.polhode_loop_B is not None and not prescribed:
        loop = np.vstack([geom.polhode_loop_B, geom.polhode_loop_B[:1]])
    else:  # the run's rates, brought onto the T0 ellipsoid (drawn scaled like it)
        loop = geom.polhode_B / geom.ellipsoid_scale[:, None]
    # Plane-local z is n, down and away from the ellipsoid: -z is towards the camera.
    herpolhode = np.column_stack([geom.herpolhode_local * k, np.full(len(geom.t), -lift)])
    cones = None if prescribed else geom.cones
    if cones is None:
        shape, body_cone, space_cone = "", None, None
    else:
        shape = cones.shape
        body_cone = _mesh32((cones.body_vertices_B, cones.body_faces), k)
        space_cone = _mesh32((cones.space_vertices_N, cones.space_faces), k)
    return PoinsotDisplay(
        scale=float(k),
        display_xyzw=_floats4(_up_to(-n0)),
        T0=float(geom.T[0]),
        inv_inertia=(_floats3(inv[0]), _floats3(inv[1]), _floats3(inv[2])),
        ellipsoid=_mesh32((geom.ellipsoid_vertices_B, geom.ellipsoid_faces), k),
        polhode=_segments(loop * k * POLHODE_LIFT),
        herpolhode=_segments(herpolhode),
        disc=_mesh32((geom.disc_vertices_local, geom.disc_faces), k),
        grid=(geom.grid_local * k + [0.0, 0.0, -0.5 * lift]).astype(np.float32),
        plane_xyzw0=_floats4(dcm_to_quat(geom.plane_frame_N[0].T)),
        normal0=_floats3(n0),
        centre0=_floats3(geom.plane_centre_N[0] * k),
        plane_moves=moves,
        body_cone=body_cone,
        space_cone=space_cone,
        shape=shape,
        note=_note(moves=moves, prescribed=prescribed, shape=shape),
    )


def _note(*, moves: bool, prescribed: bool, shape: str) -> str:
    if prescribed:
        return (
            "Prescribed rate history (not torque-free): the plane follows h_N(t),\n"
            "the ellipsoid scales with T(t); it still touches the plane at ω_N."
        )
    if moves:
        return (
            "Torque: h_N turns and T changes, so the invariable plane moves with h_N\n"
            "and the ellipsoid grows with T; the red curves are the run's contact points."
        )
    line = "Torque-free: h_N is fixed; the ellipsoid rolls on the plane without slipping."
    if shape == "prolate":
        line += "\nProlate body: the body cone (blue) rolls on the outside of the space cone."
    elif shape == "oblate":
        line += "\nOblate body: the body cone (blue) rolls around the space cone inside it."
    return line


def hull_points() -> NDArray[np.float64]:
    """Points ``(k, 3)`` relative to ``/poinsot`` (world-aligned: the plane is horizontal)
    that hold the construction whatever the trajectory (:func:`prepare_poinsot`'s scale):
    the sphere of :data:`HULL_REACH`, the disc's rim :data:`POINSOT_RADIUS` at its lowest and
    the h arrow's tip. (Torque-free the disc is higher, at ``d <= HULL_REACH``: from the app's
    camera its projection stays within that of the rim, which is what the framing needs.)"""
    n = 256  # an inscribed polytope within 0.5 % of the sphere
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + 5.0**0.5) * k
    r = np.sqrt(1.0 - z * z)
    sphere = HULL_REACH * np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)
    ang = np.linspace(0.0, 2.0 * np.pi, 48, endpoint=False)
    rim = np.stack(
        [POINSOT_RADIUS * np.cos(ang), POINSOT_RADIUS * np.sin(ang), np.full(48, -HULL_REACH)],
        axis=-1,
    )
    tip = np.array([[0.0, 0.0, -H_ARROW_FACTOR * HULL_REACH]])
    return np.vstack([sphere, rim, tip])


# ---- the pose at one instant (plain floats: the per-frame path) -----------------------------


@dataclass(frozen=True)
class PoinsotPose:
    """The construction at one instant, in ``/poinsot/N`` coordinates (N axes, scene m).

    body_xyzw : ``q_BN``; ellipsoid_scale : ``sqrt(T / T0)``; contact : ``omega_N`` scaled;
    h_tip : the h arrow's tip (along ``n``, :data:`H_ARROW_FACTOR` times the plane's distance);
    plane_centre : ``d n`` scaled; plane_xyzw : the plane frame ``(u, v, n)``.
    """

    body_xyzw: tuple[float, float, float, float]
    ellipsoid_scale: float
    contact: tuple[float, float, float]
    h_tip: tuple[float, float, float]
    plane_centre: tuple[float, float, float]
    plane_xyzw: tuple[float, float, float, float]


def _qmul(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    """Hamilton product ``a ⊗ b`` of ``[x, y, z, w]`` quaternions (plain floats)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def poinsot_pose(display: PoinsotDisplay, q: Sequence[float], h_B: Sequence[float]) -> PoinsotPose:
    """The drawn construction at one instant: ``q_BN`` (4,) and ``h_B`` (3,) [N m s].

    The contact point is ``R(q) I^-1 h_B`` (the rigid rate), the plane ``x . n = d`` with
    ``n = h_N / |h|``, ``d = omega . n = 2 T / |h|``; so the drawn contact point lies on the
    drawn plane, and on the drawn ellipsoid (scaled by ``sqrt(T / T0)``), to rounding.
    Torque-free the plane and the ellipsoid are the run's first (they do not move; ``T`` and
    ``h_N`` are conserved to the integrator's tolerance) and the scale 1.
    """
    m0, m1, m2 = display.inv_inertia
    hx, hy, hz = float(h_B[0]), float(h_B[1]), float(h_B[2])
    w_B = (
        m0[0] * hx + m0[1] * hy + m0[2] * hz,
        m1[0] * hx + m1[1] * hy + m1[2] * hz,
        m2[0] * hx + m2[1] * hy + m2[2] * hz,
    )
    k = display.scale
    w_N = rotate_vector(q, w_B)
    contact = (w_N[0] * k, w_N[1] * k, w_N[2] * k)
    h_N = rotate_vector(q, (hx, hy, hz))
    hn = math.sqrt(h_N[0] ** 2 + h_N[1] ** 2 + h_N[2] ** 2)
    n = (h_N[0] / hn, h_N[1] / hn, h_N[2] / hn) if hn > 0 else display.normal0
    if not display.plane_moves:
        centre = display.centre0
    else:
        d = (w_N[0] * n[0] + w_N[1] * n[1] + w_N[2] * n[2]) * k  # 2T/|h|, scaled
        centre = (n[0] * d, n[1] * d, n[2] * d)
    tip = (centre[0] * H_ARROW_FACTOR, centre[1] * H_ARROW_FACTOR, centre[2] * H_ARROW_FACTOR)
    if not display.plane_moves:
        return PoinsotPose(
            _floats4(q),
            1.0,
            contact,
            tip,
            centre,
            display.plane_xyzw0,
        )
    T = 0.5 * (w_B[0] * hx + w_B[1] * hy + w_B[2] * hz)
    scale = math.sqrt(max(T, 0.0) / display.T0)
    # The plane frame is the first one carried by the smallest rotation n0 -> n (as
    # propagation.analysis.poinsot.plane_frames does): the grid does not spin about the normal.
    a = display.normal0
    cx, cy, cz = a[1] * n[2] - a[2] * n[1], a[2] * n[0] - a[0] * n[2], a[0] * n[1] - a[1] * n[0]
    cw = 1.0 + a[0] * n[0] + a[1] * n[1] + a[2] * n[2]
    norm = math.sqrt(cx * cx + cy * cy + cz * cz + cw * cw)
    if cw < 1e-9:  # n = -n0: a half turn about the frame's own u axis
        u0 = rotate_vector(display.plane_xyzw0, (1.0, 0.0, 0.0))
        qmin: tuple[float, float, float, float] = (*u0, 0.0)
    else:
        qmin = (cx / norm, cy / norm, cz / norm, cw / norm)
    plane_q = _qmul(qmin, display.plane_xyzw0)
    return PoinsotPose(
        _floats4(q),
        scale,
        contact,
        tip,
        centre,
        plane_q,
    )


# ---- scene nodes ---------------------------------------------------------------------------


class PoinsotView:
    """The Poinsot view's scene nodes of one client and their two update paths.

    Created by :class:`viewer.scene.views.SceneHandles` (which calls :meth:`set_active`,
    :meth:`set_visible`, :meth:`place` and :meth:`show_state`); the session hands each new
    trajectory's :class:`PoinsotDisplay` to :meth:`show_geometry`. Nothing is sent while the
    view is not shown, except that a new trajectory marks the geometry to be sent.
    """

    def __init__(self, scene: Any) -> None:
        s = scene
        self._scene = s
        self.root = s.add_frame("/poinsot", show_axes=False, visible=False)
        self.frame_n = s.add_frame("/poinsot/N", show_axes=False)
        self.body = s.add_frame("/poinsot/N/body", show_axes=False)
        self.plane = s.add_frame("/poinsot/N/plane", show_axes=False)
        empty = np.zeros((1, 2, 3), np.float32)
        tri = (np.zeros((3, 3), np.float32), np.array([[0, 1, 2]], np.uint32))

        def surface(name: str, color: tuple[int, int, int], opacity: float, side: str) -> Any:
            # A translucent surface without shadows; its geometry comes with a trajectory.
            return s.add_mesh_simple(
                name,
                *tri,
                color=color,
                opacity=opacity,
                side=side,
                cast_shadow=False,
                receive_shadow=False,
            )

        self.space_cone = surface("/poinsot/N/space_cone", SPACE_CONE_COLOR, 0.45, "double")
        self.body_cone = surface("/poinsot/N/body/body_cone", BODY_CONE_COLOR, 0.4, "double")
        # The ellipsoid's front side only: one layer over what lies below it, not two.
        self.ellipsoid = surface("/poinsot/N/body/ellipsoid", GREEN, 0.4, "front")
        self.disc = surface("/poinsot/N/plane/disc", PLANE_GREY, 0.35, "double")
        self.grid = s.add_line_segments(
            "/poinsot/N/plane/grid", empty, GRID_GREY, thickness=1.0, thickness_units="screen"
        )
        curve = {"thickness": CURVE_WIDTH_PX, "thickness_units": "screen"}
        self.polhode = s.add_line_segments("/poinsot/N/body/polhode", empty, RED, **curve)
        self.herpolhode = s.add_line_segments("/poinsot/N/plane/herpolhode", empty, RED, **curve)
        self.contact = s.add_icosphere(
            "/poinsot/N/contact", radius=CONTACT_RADIUS, color=CONTACT_COLOR
        )
        arrow = {"shaft_radius": 0.05, "head_radius": 0.12, "head_length": 0.28}
        self.omega = s.add_arrows("/poinsot/N/omega", empty, OMEGA_COLOR, **arrow)
        self.h = s.add_arrows("/poinsot/N/h", empty, H_COLOR, **arrow)
        self.caption = s.add_label(
            "/captions/poinsot", CAPTION, position=(0.0, 0.0, 0.0), anchor="bottom-center"
        )
        self.caption.visible = False
        self.display: PoinsotDisplay | None = None
        self.active = False
        self._sent: PoinsotDisplay | None = None  # the geometry the browser has
        self._pending = False  # a trajectory's construction waits to be sent
        self._source: Any = None  # what builds it when the compute did not
        self._visible: dict[str, bool] = {key: True for key in (*ELEMENTS, *_SHARED)}
        self._last: dict[str, tuple[float, ...]] = {}

    # ---- what SceneHandles calls --------------------------------------------------------

    def nodes(self) -> dict[str, list[Any]]:
        """Toggle key (:data:`ELEMENTS` and "omega", "h", "labels") -> its scene nodes."""
        return {
            "poinsot_ellipsoid": [self.ellipsoid],
            "invariable_plane": [self.disc, self.grid],
            "polhode": [self.polhode],
            "herpolhode": [self.herpolhode],
            "contact": [self.contact],
            "cones": [self.body_cone, self.space_cone],
            "omega": [self.omega],
            "h": [self.h],
            "labels": [self.caption],
        }

    def set_visible(self, key: str, visible: bool) -> None:
        """Follow a display toggle (keys this view does not draw are ignored)."""
        if key not in self._visible:
            return
        self._visible[key] = bool(visible)
        self._apply_visibility(key)

    def _apply_visibility(self, key: str) -> None:
        shown = self._visible[key]
        d = self._sent
        for node in self.nodes()[key]:
            on = shown
            if key == "cones":
                on = on and d is not None and d.body_cone is not None
            elif key == "labels":
                on = on and self.active
            else:
                on = on and d is not None
            node.visible = on

    def set_active(self, active: bool) -> None:
        """The view is shown (or hidden): send pending geometry first."""
        self.active = bool(active)
        if self.active and self._pending:
            self._send()
        self.root.visible = self.active
        self._apply_visibility("labels")

    def place(self, centre: ArrayLike, caption: ArrayLike) -> None:
        """Put the view at ``centre`` and its caption (anchored at its bottom) at ``caption``
        (world points, :func:`viewer.scene.views.frame_view`)."""
        self.root.position = _floats3(np.asarray(centre, dtype=float))
        self.caption.position = _floats3(np.asarray(caption, dtype=float))

    def show_geometry(self, display: PoinsotDisplay | None, *, source: Any = None) -> None:
        """A new trajectory's construction, sent now if the view is shown, else when it is.

        ``display`` ``None``: a body at rest, or not built by the compute (the tab did not
        show the view); then ``source`` (a :class:`viewer.compute.display.Prepared`: its
        ``trajectory`` and ``scenario``) builds it when the view is shown (a few ms, once).
        """
        self.display = display
        self._source = source if display is None else None
        self._pending = True
        if self.active:
            self._send()

    def _send(self) -> None:
        self._pending = False
        src, self._source = self._source, None
        if self.display is None and src is not None:
            try:
                self.display = prepare_poinsot(
                    src.trajectory, prescribed=src.scenario.kinematics is not None
                )
            except ValueError:  # never break the loop's tick over a drawing
                log.warning("Poinsot construction failed", exc_info=True)
        d = self.display
        self._sent = d
        self._last.clear()
        if d is None:
            self.caption.text = f"{CAPTION}\nThe body is at rest (T = 0): no construction."
        else:
            self.frame_n.wxyz = wxyz_of(d.display_xyzw)
            self.ellipsoid.vertices, self.ellipsoid.faces = d.ellipsoid
            self.disc.vertices, self.disc.faces = d.disc
            self.grid.points = d.grid
            self.polhode.points = d.polhode
            self.herpolhode.points = d.herpolhode
            if d.body_cone is not None and d.space_cone is not None:
                self.body_cone.vertices, self.body_cone.faces = d.body_cone
                self.space_cone.vertices, self.space_cone.faces = d.space_cone
            for node in (self.ellipsoid, self.polhode, self.disc, self.grid):
                node.scale = 1.0
            self.caption.text = f"{CAPTION}\n{d.note}"
        for key in self._visible:
            self._apply_visibility(key)

    def show_state(self, q: Sequence[float], h_B: Sequence[float]) -> None:
        """Pose the construction at one instant (the per-frame path; nothing when hidden)."""
        d = self._sent
        if not self.active or d is None:
            return
        pose = poinsot_pose(d, q, h_B)
        self._set("body", pose.body_xyzw, self.body, "wxyz")
        self._set("contact", pose.contact, self.contact, "position")
        self.omega.points = np.array([[[0.0, 0.0, 0.0], pose.contact]], np.float32)
        self.h.points = np.array([[[0.0, 0.0, 0.0], pose.h_tip]], np.float32)
        self._set("plane_at", pose.plane_centre, self.plane, "position")
        self._set("plane_q", pose.plane_xyzw, self.plane, "wxyz")
        if d.plane_moves:
            # The ellipsoid is omega^T I omega = 2T: it grows with T, and the disc with it.
            if self._last.get("scale") != (pose.ellipsoid_scale,):
                self._last["scale"] = (pose.ellipsoid_scale,)
                for node in (self.ellipsoid, self.polhode, self.disc, self.grid):
                    node.scale = pose.ellipsoid_scale

    def _set(self, key: str, value: tuple[float, ...], node: Any, attr: str) -> None:
        """Send ``node.attr`` only when it changed since the last frame."""
        if self._last.get(key) == value:
            return
        self._last[key] = value
        if attr == "wxyz":
            node.wxyz = wxyz_of(value)
        else:
            node.position = value
