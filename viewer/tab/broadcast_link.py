"""One tab's side of the lecturer's broadcast: its panel, the lecturer's toggle, follow state.

The hub that the tabs share (tokens, the lecturer's claim, the published frame) is
:mod:`viewer.server.broadcast`; this module is what one tab shows of it, created by its
:class:`~viewer.tab.session.Session` and talking to it through
:class:`~viewer.panels.tab_port.TabPort`.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from attitude_lab.viewer.compute.text import md
from attitude_lab.viewer.panels.controls import set_quiet
from attitude_lab.viewer.panels.tab_port import TabPort
from attitude_lab.viewer.server.broadcast import (
    HINTS,
    LABELS,
    READOUT_INTERVAL_S,
    BroadcastFrame,
    BroadcastHub,
    BroadcastRefused,
)

if TYPE_CHECKING:
    from attitude_lab.viewer.compute.display import Prepared

__all__ = ["BroadcastLink"]


class BroadcastLink:
    """One session's side of the broadcast: its panel, the lecturer's controls, follow state.

    Created by :class:`~viewer.tab.session.Session` (``hub`` None: the app has no lecturer mode,
    and this object does nothing). ``presented`` is the token the tab's URL presented (None:
    no lecturer link). Hooks, all called with the session's lock held:
    :meth:`hold` from result delivery, :meth:`publish` from ``_show_time``, :meth:`tick`
    from the loop's tick, :meth:`close` when the tab closes.
    """

    def __init__(self, session: TabPort, hub: BroadcastHub | None, presented: str | None) -> None:
        self.session = session
        self.hub = hub
        self.tab = int(getattr(session.client, "client_id", id(session)))
        self.is_lecturer = False
        self.following = False  # the loop shows the lecturer's frame (loop-thread state)
        self.refusal: str | None = None
        self._want_follow = False  # what the Follow toggle asks (callback state)
        self._offered = False  # the Follow toggle is shown (a broadcast is on)
        self._shown: Prepared | None = None  # the lecturer's Prepared on this tab's scene
        self._shown_view: tuple[str, str, float] | None = None
        self._held: Prepared | None = None  # own result delivered while following
        self._last_readout = -math.inf
        self._readout: tuple[str, float, str] | None = None  # what the follow readout says
        self._posed: BroadcastFrame | None = None  # the frame whose pose this scene shows
        self.follow: Any = None
        self.broadcast: Any = None
        self.note: Any = None
        self.folder: Any = None
        if hub is None:
            return
        if presented is not None:
            self.refusal = hub.claim(self.tab, presented)
            self.is_lecturer = self.refusal is None
        self._build(session.client)

    # ---- panel ---------------------------------------------------------------------------

    def _build(self, client: Any) -> None:
        gui = client.gui
        progress = self.session.gui.progress
        # Right below the status line and the progress bar (viser orders by this number).
        order = float(getattr(progress, "order", 0.0)) + 0.5
        visible = self.is_lecturer or self.refusal is not None
        self.folder = gui.add_folder(LABELS["folder"], order=order, visible=visible)
        with self.folder:
            if self.is_lecturer:
                self.broadcast = gui.add_checkbox(
                    LABELS["broadcast"], False, hint=HINTS[LABELS["broadcast"]]
                )
                self.broadcast.on_update(self._on_broadcast)
                text = (
                    "You are the lecturer. **Broadcast** shows your scenario, playback time "
                    "and view to every tab that follows you."
                )
            elif self.refusal is not None:
                text = md("⚠️ **Lecturer link refused**: {why}.", why=self.refusal)
            else:
                text = ""
            self.follow = None
            if not self.is_lecturer:
                self.follow = gui.add_checkbox(
                    LABELS["follow"], False, visible=False, hint=HINTS[LABELS["follow"]]
                )
                self.follow.visible = False  # shown while a broadcast is on
                self.follow.on_update(self._on_follow)
            self.note = gui.add_markdown(text)
        if self.refusal is not None:
            with contextlib.suppress(Exception):  # a closing tab must not break the session
                client.add_notification(
                    "Lecturer link refused", self.refusal, color="red", auto_close_seconds=8.0
                )

    def _on_broadcast(self, event: Any) -> None:
        if event.client is None or self.hub is None:
            return
        on = bool(self.broadcast.value)
        try:
            # The toggle exists on the lecturer's panel only; the hub checks the sender anyway.
            self.hub.set_broadcast(int(getattr(event, "client_id", self.tab)), on)
        except BroadcastRefused as exc:
            set_quiet(self.broadcast, False)
            self.session.refuse_input(str(exc))
            return
        self.session.playback.request_redraw()  # publish the current frame on the next tick

    def _on_follow(self, event: Any) -> None:
        if event.client is None:
            return
        with self.session.lock:
            self._want_follow = bool(self.follow.value)

    # ---- hooks ---------------------------------------------------------------------------

    def hold(self, prepared: Prepared) -> bool:
        """While following, keep the tab's own new result for the detach (True: held)."""
        if not self.following:
            return False
        self._held = prepared
        return True

    def publish(
        self, t: float, q: Sequence[float], omega_B: Sequence[float], h_B: Sequence[float]
    ) -> None:
        """The lecturer's tick showed time ``t`` with this pose: make it the followers' frame."""
        if not self.is_lecturer or self.hub is None:
            return
        s = self.session
        p = s.prepared
        if p is None:
            return
        self.hub.publish(
            self.tab,
            BroadcastFrame(
                prepared=p,
                t=float(t),
                q=q,
                omega_B=omega_B,
                h_B=h_B,
                view=s.view,
                camera_frame=s.camera_frame,
                label=s.scenario_label,
            ),
        )

    def tick(self, now: float) -> bool:
        """The loop's tick (lock held): True if it posed the lecturer's frame (skip own tick)."""
        hub = self.hub
        if hub is None or self.is_lecturer:
            return False
        frame = hub.frame()
        offered = frame is not None
        if offered != self._offered:
            self._offer(offered)
        want = self._want_follow and offered
        if want and not self.following:
            self.following = True
            self._shown = None
            self._shown_view = None
            self._readout = None
            hub.set_following(self.tab, True)
        elif not want and self.following:
            self._detach()
            return False
        if not self.following or frame is None:
            return False
        self._show_frame(frame, now)
        return True

    def close(self) -> None:
        if self.hub is not None:
            self.hub.release(self.tab)

    # ---- follower display (loop thread, lock held) ---------------------------------------

    def _offer(self, offered: bool) -> None:
        """A broadcast started or ended: show or hide the Follow toggle."""
        self._offered = offered
        if self.follow is None:
            return
        if not offered:
            self._want_follow = False
            set_quiet(self.follow, False)
        self.follow.visible = offered
        self.folder.visible = offered or self.refusal is not None
        if self.refusal is None:
            self.note.content = (
                "The lecturer is broadcasting: **Follow lecturer** shows their scenario, "
                "time and view; untick it to get your own session back."
                if offered
                else ""
            )

    def _detach(self) -> None:
        """Back to the tab's own session: its newest result, view, time and camera."""
        s = self.session
        self.following = False
        self._shown = None
        if self.hub is not None:
            self.hub.set_following(self.tab, False)
        own, self._held = (self._held or s.prepared), None
        if own is not None:
            s.show_prepared(own)  # own geometry, plots, time and status again
        s.playback.request_view()  # own view, titles and framing on this same tick
        if self.refusal is None and self._offered:
            self._offer(True)  # the readout of the broadcast instead of the follow one

    def _show_frame(self, frame: BroadcastFrame, now: float) -> None:
        s = self.session
        scene = s.scene
        p = frame.prepared
        try:
            aspect = round(float(s.client.camera.aspect), 3)
        except (AssertionError, ValueError, AttributeError):
            aspect = 0.0
        view = (frame.view, frame.camera_frame, aspect)
        with s.client.atomic():
            visible = s.playback.take_visibility_requests()
            for key, shown in visible.items():  # the follower's own display toggles
                scene.set_visible(key, shown)
            if self._shown is not p:
                scene.show_geometry(p.geometry)  # once per lecturer trajectory
                self._shown = p
                self._posed = None
            if view != self._shown_view:
                self._shown_view = view
                self._posed = None
                scene.set_view(frame.view)
                scene.set_titles(frame.camera_frame)
                s.framing.set_camera(frame.view, camera_frame=frame.camera_frame)
            readout = (frame.label, frame.t, frame.view)
            if readout != self._readout and now - self._last_readout >= READOUT_INTERVAL_S:
                self._last_readout, self._readout = now, readout
                # The on-canvas readout is the lecturer's too (its run, its time), at the
                # note's rate, as a tab's own is at its time slider's.
                scene.show_run_readout(p.trajectory, frame.t, frame.omega_B, frame.h_B)
                self.note.content = md(
                    "**Following the lecturer**: {label}, t = {t:.2f} s, view {view}. Untick "
                    "**Follow lecturer** to get your own session back.",
                    label=frame.label,
                    t=frame.t,
                    view=frame.view,
                )
            if frame is self._posed:
                return  # the lecturer is paused: nothing new (the page renders on demand)
            self._posed = frame
            scene.show_state(
                q=frame.q, omega_B=frame.omega_B, h_B=frame.h_B, camera_frame=frame.camera_frame
            )
        s.pose_updates += 1
