"""A tab's display setters and its loop tick: what is shown, and when the loop shows it.

The public setters of :class:`~viewer.tab.session.Session` (:meth:`TabDisplay.set_view`,
:meth:`~TabDisplay.set_time`, ...) land here: each validates its argument, records the request
on the tab's :class:`~viewer.tab.playback.TabPlayback` (under the tab's lock) and waits for the
loop's tick to show it (:meth:`TabPlayback.await_scene`; a tab no loop ticks applies it at
once). :meth:`TabDisplay.tick` is what the app's loop thread calls per tab at >= 30 Hz.
"""

from __future__ import annotations

import math
import time
from typing import Any, Protocol

from attitude_lab.viewer.panels import controls
from attitude_lab.viewer.panels.tab_port import TabPort
from attitude_lab.viewer.scene.views import CAMERA_FRAMES, ELEMENTS, VIEWS
from attitude_lab.viewer.server.fastpose import connection_closed
from attitude_lab.viewer.tab.playback import TabPlayback

__all__ = ["PROGRESS_AFTER_S", "TabDisplay"]

#: A compute running longer than this shows the progress bar [s].
PROGRESS_AFTER_S = 0.15


class DisplayedTab(TabPort, Protocol):
    """What the setters and the tick read and set on their tab, beyond :class:`TabPort`."""

    view: str
    camera_frame: str
    clock: Any
    compute: Any
    skipped_ticks: int
    broadcast_link: Any


class TabDisplay:
    """The display setters and the loop tick of one tab (see the module docstring)."""

    def __init__(self, tab: DisplayedTab, playback: TabPlayback) -> None:
        self._tab, self._playback = tab, playback

    def set_time(self, t: float) -> None:
        """Pause playback and show simulation time ``t`` [s] (clamped to the run)."""
        tab = self._tab
        with tab.lock:
            self._playback.request_time(t)
            self._playback.await_scene()

    def set_view(self, view: str) -> None:
        """Show "spacecraft", "momentum", "both" or "poinsot"; move the camera to frame it."""
        if view not in VIEWS:
            raise ValueError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
        tab = self._tab
        with tab.lock:
            tab.view = tab.gui.view.value = view
            self._show_view()

    def set_camera_frame(self, frame: str) -> None:
        """Camera frame "inertial", "body" (body looks fixed) or "momentum" (h_N along +z)."""
        if frame not in CAMERA_FRAMES:
            raise ValueError(
                f"camera frame must be one of {', '.join(CAMERA_FRAMES)}; got {frame!r}"
            )
        tab = self._tab
        with tab.lock:
            tab.camera_frame = tab.gui.camera_frame.value = frame
            self._show_view()

    def frame_view(self, *, aspect: float | None = None) -> None:
        """Frame the views for renders of ``aspect`` (width / height) from now on, e.g. a
        screenshot without the panel; ``None``: follow the browser's canvas again."""
        if aspect is not None and not (math.isfinite(aspect) and aspect > 0):
            raise ValueError(f"aspect must be a positive number; got {aspect!r}")
        tab = self._tab
        framing: Any = tab.framing  # a CameraFraming (viewer.tab.framing)
        with tab.lock:
            framing.pinned_aspect = None if aspect is None else float(aspect)
            self._show_view()

    def _show_view(self) -> None:
        self._playback.want_view = True
        self._playback.await_scene()

    def set_playing(self, playing: bool) -> None:
        """Start or pause the animation, as the Play/Pause button does."""
        tab = self._tab
        with tab.lock:
            tab.clock.playing = bool(playing)
            controls.show_play_button(tab.gui, playing=bool(playing))

    def toggle_play(self) -> None:
        """The Play/Pause button: from the start again once the end was reached."""
        tab = self._tab
        with tab.lock:
            clock = tab.clock
            if not clock.playing and clock.t >= clock.t_end:
                clock.seek(clock.t_start)
            self.set_playing(not clock.playing)
            self._playback.last_tick = time.perf_counter()

    def set_visible(self, key: str, visible: bool) -> None:
        """Show or hide a scene element (a key of ``views.ELEMENTS``) and its checkbox."""
        if key not in ELEMENTS:
            raise ValueError(f"scene element must be one of {', '.join(ELEMENTS)}; got {key!r}")
        tab = self._tab
        with tab.lock:
            controls.set_quiet(tab.gui.display[key], bool(visible))
            self._playback.request_visible(key, bool(visible))
            self._playback.await_scene()

    def tick(self, now: float) -> None:
        """Advance playback by the wall time since the last tick and send the pose.

        Never waits: when the tab's lock is held (its result or a GUI change being applied),
        the tick is skipped, so one tab's work never stalls the animation of the others; the
        clock catches up on the next tick.
        """
        tab = self._tab
        if not tab.lock.acquire(blocking=False):
            tab.skipped_ticks += 1
            return
        try:
            playback = self._playback
            dt = playback.start_tick(now)
            if tab.closed or connection_closed(tab.client):
                return
            if tab.broadcast_link.tick(now):  # following: posed from the lecturer's frame
                return
            started = tab.compute.started
            if started is not None and now - started > PROGRESS_AFTER_S:
                if not tab.gui.progress.visible:
                    tab.gui.progress.visible = True
                    tab.gui.status.content = "Computing…"
            playback.tick(dt)
        finally:
            tab.lock.release()
