"""Where a tab's camera looks: the views framed for the canvas, re-framed when it changes shape.

The geometry of a framing is :func:`viewer.scene.views.frame_view`; this module holds what the
camera frames now (the views or the results map, for which aspect) and moves viser's camera.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np
from attitude_lab.viewer.scene.views import SceneHandles, frame_view

__all__ = ["REFRAME_ASPECT_RTOL", "CameraFraming"]

log = logging.getLogger(__name__)

#: Relative change of the canvas aspect that re-frames the views (a resized window, a docked
#: panel); smaller ones come from viser's adaptive pixel ratio, not from the window.
REFRAME_ASPECT_RTOL = 0.01


class CameraFraming:
    """The camera of one tab (called with the tab's lock held).

    ``client``: the viser client; ``scene``: its :class:`SceneHandles`; ``results_map``: the
    tab's results map (``put_away``, ``frame_map``); ``camera_frame``: the tab's camera frame.
    """

    def __init__(
        self,
        client: Any,
        scene: SceneHandles,
        results_map: Callable[[], Any],
        camera_frame: Callable[[], str],
    ) -> None:
        self._client = client
        self._scene = scene
        self._results_map = results_map
        self._camera_frame = camera_frame
        # What the camera frames: (view or "map", camera frame, aspect) of the last framing.
        self._framed: tuple[str, str, float] | None = None
        self.pinned_aspect: float | None = None  # frame for this aspect, not the canvas

    @property
    def framed(self) -> tuple[str, str, float] | None:
        """What the camera frames: (view or "map", camera frame, aspect), None before the first."""
        return self._framed

    def set_camera(
        self, view: str, *, aspect: float | None = None, camera_frame: str | None = None
    ) -> None:
        """Frame ``view`` for the canvas (the area the docked panel leaves free).

        ``aspect`` (width / height) defaults to the pinned aspect, else the browser's canvas.
        """
        if aspect is None:
            aspect = self.pinned_aspect
        try:
            cam = self._client.camera
            fov_deg = float(np.degrees(cam.fov))
            aspect = float(cam.aspect) if aspect is None else float(aspect)
        except (AssertionError, ValueError, AttributeError):  # browser not reported yet
            log.debug("camera not ready", exc_info=True)
            fov_deg, aspect = 75.0, 16.0 / 9.0 if aspect is None else float(aspect)
            cam = None
        frame = self._camera_frame() if camera_frame is None else camera_frame
        framing = frame_view(view, aspect=aspect, fov_deg=fov_deg, camera_frame=frame)
        if self._framed is not None and self._framed[0] == "map":
            self._results_map().put_away()  # the views are asked for: the map goes
        self._framed = (view, frame, round(aspect, 3))
        self._scene.apply_framing(framing)
        if cam is None:
            return
        try:
            cam.up_direction = (0.0, 0.0, 1.0)
            cam.position = framing.position
            cam.look_at = framing.look_at
        except (AssertionError, ValueError):  # camera state not yet reported by the browser
            log.debug("camera not ready", exc_info=True)

    def framed_map(self, aspect: float) -> None:
        """The results map turned the camera to itself for ``aspect`` (its tick)."""
        self._framed = ("map", self._camera_frame(), round(aspect, 3))

    def reframe_if_resized(self, view: str) -> None:
        """The browser's canvas changed shape (window resized, panel docked): frame what the
        camera shows (``view``, or the results map) again.

        Changes below :data:`REFRAME_ASPECT_RTOL` are ignored: viser's adaptive pixel ratio
        resizes the drawing buffer of a slow renderer (e.g. 956 x 720 to 836 x 630 px), which
        moves the reported aspect by a fraction of a percent, and re-framing then would undo
        the user's own camera moves for nothing visible."""
        try:
            aspect = round(float(self._client.camera.aspect), 3)
        except (AssertionError, ValueError, AttributeError):
            return
        if self.pinned_aspect is not None:
            return
        framed = self._framed
        if framed is not None and abs(aspect - framed[2]) <= REFRAME_ASPECT_RTOL * framed[2]:
            return
        if framed is not None and framed[0] == "map":
            self._results_map().frame_map()
        else:
            self.set_camera(view)
