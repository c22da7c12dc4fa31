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
from collections.abc import Sequence
from typing import Any

import numpy as np
from attitude_lab.viewer.compute.frames import wxyz_of
from attitude_lab.viewer.compute.geometry import point_beyond
from attitude_lab.viewer.compute.poinsot import (
    PoinsotDisplay,
    floats3,
    poinsot_pose,
    prepare_poinsot,
)
from numpy.typing import ArrayLike

__all__ = [
    "CAPTION",
    "ELEMENTS",
    "PoinsotView",
]

CURVE_WIDTH_PX = 2.5

log = logging.getLogger(__name__)
CONTACT_RADIUS = 0.09
#: Gap [scene m] between an arrow's tip and its label.
LABEL_GAP = 0.25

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
        # One label per part, each a child of the frame its part moves with (issue 20.4): the
        # polhode's turns with the body, the plane's and the herpolhode's stay on the plane,
        # omega's and h's follow their arrows' tips.
        self.part_labels = {
            "invariable_plane": s.add_label("/poinsot/N/plane/label", "invariable plane"),
            "polhode": s.add_label("/poinsot/N/body/polhode_label", "polhode"),
            "herpolhode": s.add_label("/poinsot/N/plane/herpolhode_label", "herpolhode"),
            "omega": s.add_label("/poinsot/N/omega_label", "ω"),
            "h": s.add_label("/poinsot/N/h_label", "h"),
        }
        for label in self.part_labels.values():
            label.visible = False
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
        for part in (key,) if key != "labels" else tuple(self.part_labels):
            label = self.part_labels.get(part)
            if label is not None:
                on = self.active and d is not None and self._visible["labels"]
                label.visible = on and self._visible[part]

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
        self.root.position = floats3(np.asarray(centre, dtype=float))
        self.caption.position = floats3(np.asarray(caption, dtype=float))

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
            rim = float(np.linalg.norm(d.disc[0], axis=1).max())
            self.part_labels["invariable_plane"].position = (0.8 * rim, 0.0, 0.0)
            # Each curve's label where the curves lie apart: the polhode's at its vertex
            # farthest from where it starts (the contact point at t0), the herpolhode's at
            # its vertex farthest from the plane's centre.
            polhode = d.polhode.reshape(-1, 3).astype(float)
            far = int(np.argmax(np.linalg.norm(polhode - polhode[0], axis=1)))
            self.part_labels["polhode"].position = floats3(polhode[far])
            herpolhode = d.herpolhode.reshape(-1, 3).astype(float)
            out = int(np.argmax(np.linalg.norm(herpolhode[:, :2], axis=1)))
            self.part_labels["herpolhode"].position = floats3(herpolhode[out])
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
        self._set(
            "omega_label",
            point_beyond(pose.contact, LABEL_GAP),
            self.part_labels["omega"],
            "position",
        )
        self._set("h_label", point_beyond(pose.h_tip, LABEL_GAP), self.part_labels["h"], "position")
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
