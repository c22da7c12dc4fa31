"""A tab's playback: the clock, the pose sent per tick, and the display requests it applies.

The app's loop thread calls :meth:`TabPlayback.tick` at >= 30 Hz (through the session, which
holds the tab's lock): it advances the clock (simulation time = wall time x the speed factor),
sends the interpolated pose (slerp of ``q_BN``), refreshes the time slider and the plots at
their own rates, and applies the display changes requested since the last tick (view, camera
frame, visibility, scrubbing). Callbacks and setters only record those requests here; a tab
no loop ticks (driven by hand, as in the unit tests) applies them at once.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any, Protocol

import numpy as np
from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.viewer.compute.display import Prepared, alias_warning, default_speed, with_plots
from attitude_lab.viewer.compute.playback import PlaybackClock, state_at
from attitude_lab.viewer.compute.text import Markdown, md
from attitude_lab.viewer.panels import controls
from attitude_lab.viewer.panels.plots import PlotView
from attitude_lab.viewer.panels.presentation import PresentationController
from attitude_lab.viewer.panels.readouts import ReadoutController
from attitude_lab.viewer.panels.reference import ReferenceController
from attitude_lab.viewer.panels.tab_port import TabPort
from attitude_lab.viewer.server.fastpose import frame_pending
from attitude_lab.viewer.tab.broadcast_link import BroadcastLink

__all__ = [
    "CURSOR_INTERVAL_S",
    "LOOP_IDLE_S",
    "SCENE_WAIT_S",
    "SLIDER_INTERVAL_S",
    "TabPlayback",
]

#: Plot cursor refresh interval while playing [s] (each refresh re-sends the visible plots).
CURSOR_INTERVAL_S = 1.0
#: Time-slider refresh interval while playing [s].
SLIDER_INTERVAL_S = 0.1
#: A tab not ticked for this long has no loop: display requests are applied at once [s].
LOOP_IDLE_S = 0.5
#: Longest a public setter waits for the loop to show its request [s] (it ticks at 40 Hz).
SCENE_WAIT_S = 2.0


class PlaybackTab(TabPort, Protocol):
    """What the playback reads and counts on its tab, beyond :class:`TabPort`."""

    held_frames: int
    results_map: Any
    framing: Any

    @property
    def ready(self) -> threading.Condition: ...


class TabPlayback:
    """The playback of one tab and the display requests waiting for its tick (lock held);
    its ``request_*`` methods are :class:`~viewer.panels.tab_port.DisplayRequests`.

    ``tab``: the session; ``readouts``, ``reference``, ``presentation``, ``broadcast``: its
    panels' controllers, shown at the playback time by :meth:`show_time`.
    """

    def __init__(
        self,
        tab: PlaybackTab,
        clock: PlaybackClock,
        *,
        readouts: ReadoutController,
        reference: ReferenceController,
        presentation: PresentationController,
        broadcast: BroadcastLink,
    ) -> None:
        self._tab = tab
        self.clock = clock
        self._readouts, self._reference = readouts, reference
        self._presentation, self._broadcast = presentation, broadcast
        self._plots = PlotView()
        self.prepared: Prepared | None = None  # on screen (its plot series may be rebuilt)
        self.plots_dirty = False
        self._last_cursor = self._last_slider = 0.0
        self.last_tick = time.perf_counter()
        self._ticked_at = -math.inf  # time.monotonic() of the last tick
        # Display changes requested since the last tick (applied by apply_requests).
        self.want_visible: dict[str, bool] = {}  # scene element -> visible
        self.want_view = False  # view or camera frame changed: titles, framing, pose
        self.want_time: bool | None = None  # show the pose: None no, False pose, True all
        self.auto_speed = True  # choose the playback speed when the next trajectory arrives
        self._omega_max_deg_s = 0.0  # largest |omega| of the trajectory shown [deg/s]

    def show_prepared(self, p: Prepared, *, scene: Any) -> None:
        """A new trajectory on screen (client atomic, lock held): its geometry, the clock's
        span, the readouts, the reference, the plots and the pose at the clock's time."""
        self.prepared = p
        scene.show_geometry(p.geometry)
        # Sent only while the view is shown (built then, if this compute did not).
        scene.poinsot.show_geometry(p.poinsot, source=p)
        self._presentation.on_geometry(p.geometry)
        self.show_span(p.trajectory)
        controls.show_tensor(self._tab.gui, p.scenario.inertia_B)
        self._readouts.show_prepared(p)
        self._reference.show_prepared(p)
        self.push_plots()
        self.show_time(force=True)

    def show_span(self, traj: Trajectory) -> None:
        """A new trajectory: the clock's span, the time slider and (for a new scenario) a
        playback speed that does not alias."""
        g = self._tab.gui
        t0, t1 = float(traj.t[0]), float(traj.t[-1])
        self.clock.set_span(t0, t1)
        if g.time.max != t1 or g.time.min != t0:
            g.time.min, g.time.max = t0, t1
            g.time.step = max((t1 - t0) / 2000.0, 1e-6)
        self._omega_max_deg_s = float(np.degrees(np.max(np.linalg.norm(traj.omega_B, axis=-1))))
        if self.auto_speed:
            self.auto_speed = False
            self.clock.speed = speed = default_speed(self._omega_max_deg_s)
            if g.speed.min > speed:
                g.speed.min = speed
            controls.set_quiet(g.speed, speed)

    # ---- requests (callbacks and setters; the tick applies them) ---------------------------

    def request_redraw(self) -> None:
        with self._tab.lock:
            self.want_time = True

    def request_view(self) -> None:
        self.want_view = True

    def request_time(self, t: float) -> None:
        with self._tab.lock:
            self._tab.set_playing(False)
            self.clock.seek(t)
            self.want_time = True

    def request_visible(self, key: str, visible: bool) -> None:
        with self._tab.lock:
            self.want_visible[key] = bool(visible)

    def request_replot(self) -> None:
        with self._tab.lock:
            self.plots_dirty = True

    def take_visibility_requests(self) -> dict[str, bool]:
        visible, self.want_visible = self.want_visible, {}
        return visible

    # ---- the tick --------------------------------------------------------------------------

    def start_tick(self, now: float) -> float:
        """A loop tick began at ``now``: the wall time [s] since the last one."""
        dt, self.last_tick = now - self.last_tick, now
        self._ticked_at = time.monotonic()
        return dt

    def tick(self, dt: float) -> None:
        """Advance the clock by ``dt`` (:meth:`start_tick`) and send the pose."""
        tab = self._tab
        if self.plots_dirty:
            self._replot()
        tab.framing.reframe_if_resized(tab.view)
        self.apply_requests()
        tab.results_map.tick()  # draws the map and moves the camera as its folder asked
        if tab.trajectory is None or not self.clock.playing:
            return
        self.clock.advance(dt)
        if not self.clock.playing:  # reached the end without loop
            tab.set_playing(False)
        elif frame_pending(tab.client):  # the clock runs on; the next tick catches up
            tab.held_frames += 1
            return
        self.show_time(force=False)

    def show_time(self, *, force: bool) -> None:
        """Send the pose at the clock's time; the slider and plots at their rates (``force``:
        everything now)."""
        tab = self._tab
        traj = tab.trajectory
        if traj is None or self._broadcast.following:
            return
        t = self.clock.t
        q, omega, h = state_at(traj.t, traj.q, traj.omega_B, traj.h_B, t)
        now = time.perf_counter()
        with tab.client.atomic():
            tab.scene.show_state(q=q, omega_B=omega, h_B=h, camera_frame=tab.camera_frame)
            self._presentation.show(t)  # theme, sizes, trail up to t (visibility changes)
            self._readouts.show_time(t, q, force=force)  # throttled, only changed text
            self._reference.show_time(t)  # the ghost's wxyz
            if force or now - self._last_slider >= SLIDER_INTERVAL_S:
                self._last_slider = now
                controls.set_quiet(tab.gui.time, float(t))
                omega_deg_s = float(np.degrees(np.linalg.norm(omega)))
                tab.gui.time_readout.content = md(
                    "t = {t:.2f} s  |ω| = {w:.2f} deg/s{warning}",
                    t=t,
                    w=omega_deg_s,
                    warning=Markdown(alias_warning(self.clock.speed, self._omega_max_deg_s)),
                )
                tab.scene.show_run_readout(traj, t, omega, h)
            if force or now - self._last_cursor >= CURSOR_INTERVAL_S:
                self._last_cursor = now
                self.push_plots()
        tab.pose_updates += 1
        self._broadcast.publish(t, q, omega, h)  # the lecturer's frame for its followers

    def push_plots(self) -> None:
        """Send the visible plots with the cursor at the clock's time."""
        if self.prepared is not None:
            width = self._presentation.plot_line_width
            t, plots = self.clock.t, self._tab.gui.plots
            self._plots.push(self.prepared, t, plots, self._readouts, line_width=width)
            self._reference.push_plots(t)

    def _replot(self) -> None:
        """Rebuild plot data after the Euler sequence or unwrap toggle changed."""
        self.plots_dirty = False
        p, tab = self.prepared, self._tab
        if p is None or tab.trajectory is None:
            return
        g = tab.gui
        self.prepared = with_plots(
            p, euler_sequence=g.euler_sequence.value, unwrap=bool(g.unwrap.value)
        )
        self.push_plots()
        traj = tab.trajectory
        q = state_at(traj.t, traj.q, traj.omega_B, traj.h_B, self.clock.t)[0]
        self._readouts.show_time(self.clock.t, q, force=True)
        tab.ready.notify_all()

    def requested(self) -> bool:
        """Display changes are waiting for the loop's tick."""
        return bool(self.want_visible) or self.want_view or self.want_time is not None

    def apply_requests(self) -> None:
        """Write the requested display changes to the scene (from the tick, lock held)."""
        if not self.requested():
            return
        tab = self._tab
        visible, self.want_visible = self.want_visible, {}
        view, self.want_view = self.want_view, False
        force, self.want_time = self.want_time, None
        for key, shown in visible.items():
            tab.scene.set_visible(key, shown)
        if "path" in visible:
            self._presentation.show(self.clock.t)  # the trail nodes follow the path toggle
        if view:
            tab.scene.set_view(tab.view)
            tab.scene.set_titles(tab.camera_frame)
            tab.framing.set_camera(tab.view)
        if view or force is not None:
            self.show_time(force=bool(force))
        tab.ready.notify_all()

    def await_scene(self) -> None:
        """A public setter's request is shown when this returns (lock held by the caller):
        with a loop ticking the tab, at its next tick (at most :data:`SCENE_WAIT_S`); a tab no
        loop ticks applies the request here."""
        deadline = time.monotonic() + SCENE_WAIT_S
        while self.requested() and not self._tab.closed:
            now = time.monotonic()
            if now - self._ticked_at > LOOP_IDLE_S or now >= deadline:
                self.apply_requests()  # no loop (or a stalled one): show it now
                return
            self._tab.ready.wait(min(deadline - now, 0.05))
