"""One browser tab's session: its scenario, its trajectory, its playback, its scene and panel.

The class holds the tab's state and wires the panel's callbacks; the pure parts live in
modules of their own: :mod:`viewer.compute.settings` (GUI values parsed and validated into a
scenario), :mod:`viewer.panels.controls` (a scenario shown in the controls, the controls read back),
:mod:`viewer.compute.display` (a trajectory turned into scene geometry, plot series and readouts).

Flow of a change (GUI callback or :meth:`Session.apply`): the callback reads the controls and
calls :meth:`Session._record`, which builds the candidate
:class:`~propagation.scenarios.scenario.Scenario`
(cheap validation; an unphysical value is refused here with a message naming the field, and
the last valid state stays on screen) and hands it to the session's
:class:`~viewer.compute.worker.LatestOnlyRunner`. Its worker thread propagates it and prepares the
display data (:func:`~viewer.compute.pool.compute_prepared`), in a worker process of the app's
:class:`~viewer.compute.pool.ComputePool` when there is one; if newer settings arrived
meanwhile the compute is cancelled. The newest result is then pushed to the scene and plots, and
:attr:`Session.generation` increments. The app's loop thread calls :meth:`Session.tick` at
>= 30 Hz: it advances the playback clock (simulation time = wall time x speed factor), sends
the interpolated pose (slerp of ``q_BN``) and applies the display changes requested since the
last tick (view, camera frame, visibility, scrubbing).

Only two places write to the scene: result delivery and the loop's tick. A GUI callback or a
public setter (:meth:`Session.set_view`, ...) records the request; the public setters then
wait for the loop to show it, so they return with the scene updated as before. A session that
no loop ticks (driven by hand, as in the unit tests) applies the request at once.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from typing import Any

import numpy as np
from attitude_lab.propagation.core.limits import CancelToken, PropagationCancelled
from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.dispatch import METHODS, MethodNotApplicable
from attitude_lab.propagation.scenarios.scenario import (
    Scenario,
    ScenarioError,
    list_presets,
    load_scenario_text,
    preset_text,
)
from attitude_lab.viewer.compute.budget import (
    COMPUTE_BYTES_PER_SAMPLE,
    HELD_BYTES_PER_SAMPLE,
    BudgetExceeded,
    MemoryLedger,
    admit_compute,
    compute_niceness,
    export_bytes,
)
from attitude_lab.viewer.compute.display import (
    PlotFrame,
    Prepared,
    add_plot,
    alias_warning,
    default_speed,
    format_diagnostics,
    plot_axes,
    plot_frame,
    plot_legend,
    plot_scales,
    plot_series_styles,
    with_plots,
)
from attitude_lab.viewer.compute.inertia import mesh_inertia
from attitude_lab.viewer.compute.playback import PlaybackClock, state_at
from attitude_lab.viewer.compute.plots import PLOTS, with_cursor
from attitude_lab.viewer.compute.pool import (
    LIGHT_EXPORT_SAMPLES,
    AemExport,
    ComputePool,
    ComputeProcessError,
    ComputeRequest,
    CsvExport,
    compute_prepared,
)
from attitude_lab.viewer.compute.settings import file_label, parse_number, scenario_with
from attitude_lab.viewer.compute.worker import ComputeOutcome, LatestOnlyRunner, SingleJob
from attitude_lab.viewer.panels import controls
from attitude_lab.viewer.panels.exports import ExportsPanel
from attitude_lab.viewer.panels.gui import LABELS, GuiHandles, build_gui
from attitude_lab.viewer.panels.lessons import LessonController
from attitude_lab.viewer.panels.presentation import PresentationController
from attitude_lab.viewer.panels.readouts import ReadoutController, with_extra_series
from attitude_lab.viewer.panels.reference import ReferenceController
from attitude_lab.viewer.panels.results_map import ResultsMap
from attitude_lab.viewer.scene.views import (
    CAMERA_FRAMES,
    ELEMENTS,
    VIEWS,
    SceneHandles,
    SpacecraftModel,
    frame_view,
)
from attitude_lab.viewer.server.broadcast import BroadcastHub, BroadcastLink
from attitude_lab.viewer.server.fastpose import connection_closed, frame_pending, set_prop
from attitude_lab.viewer.server.security import UPLOAD_MAX_BYTES, RateLimitedLog, bounded_problems

__all__ = ["Session"]

log = logging.getLogger(__name__)

#: Plot cursor refresh interval while playing [s] (each refresh re-sends the visible plots).
CURSOR_INTERVAL_S = 1.0
#: Time-slider refresh interval while playing [s].
SLIDER_INTERVAL_S = 0.1
#: Relative change of the canvas aspect that re-frames the views (a resized window, a docked
#: panel); smaller ones come from viser's adaptive pixel ratio, not from the window.
REFRAME_ASPECT_RTOL = 0.01
#: A compute running longer than this shows the progress bar [s].
PROGRESS_AFTER_S = 0.15
#: A session not ticked for this long has no loop: display requests are applied at once [s].
LOOP_IDLE_S = 0.5
#: Longest a public setter waits for the loop to show its request [s] (it ticks at 40 Hz).
SCENE_WAIT_S = 2.0

#: Longest refusal shown in the status line and the pop-up [characters].
_MAX_REFUSAL_CHARS = 2000
#: Pop-ups for refusals at most this often [s] (the status line always shows the newest).
_NOTICE_INTERVAL_S = 1.0
#: Memory a screenshot export is priced at [bytes] (a 1280 x 720 RGB frame and its PNG).
_SCREENSHOT_BYTES = 8 * 2**20


def _niceness(scenario: Scenario) -> int:
    """OS priority penalty for computing ``scenario``: heavy computes yield to light ones."""
    try:
        return compute_niceness(admit_compute(scenario, budget_s=math.inf, tab_budget=2**62))
    except ValueError:
        return 0


class Session:
    """One browser tab (see the module docstring and :mod:`viewer.app` for the public API).

    Attributes: ``client`` (viser ``ClientHandle``), ``scenario`` (current valid Scenario),
    ``trajectory`` (its Trajectory, or None before the first), ``generation`` (increments each
    time a new trajectory is shown), ``last_update_latency_s`` (change recorded -> scene update
    sent), ``gui`` (:class:`~viewer.panels.gui.GuiHandles`), ``status_text`` (the current message).
    """

    def __init__(
        self,
        client: Any,
        scenario: Scenario,
        *,
        model: SpacecraftModel,
        executor: Executor | None = None,
        preset: str | None = None,
        ledger: MemoryLedger | None = None,
        broadcast: BroadcastHub | None = None,
        lecturer_token: str | None = None,
        pool: ComputePool | None = None,
    ) -> None:
        # executor: accepted for compatibility and ignored: each tab computes on its own thread
        # (worker.LatestOnlyRunner), so one tab's computes never wait behind another's.
        # pool: that thread hands the compute to a worker process (viewer.compute.pool);
        # without one it computes itself.
        del executor
        self._pool = pool
        self.client = client
        self._ledger = ledger if ledger is not None else MemoryLedger()
        self._tab = int(getattr(client, "client_id", id(self)))
        self._exports = SingleJob(name=f"export-{self._tab}")
        self._refusal_log = RateLimitedLog(log)
        self._last_notice = -math.inf
        self.scenario: Scenario = scenario
        self.trajectory: Trajectory | None = None
        self.generation = 0
        self.last_update_latency_s = float("nan")
        self.status_text = ""
        self.view = "both"
        self.camera_frame = "inertial"
        self.clock = PlaybackClock(t_start=0.0, t_end=float(scenario.duration), speed=1.0)
        self._model = model
        self._lock = threading.RLock()
        self._ready = threading.Condition(self._lock)
        self._draft: Scenario = scenario  # newest valid settings requested
        self._shown_seq = 0  # newest request whose outcome (result or error) is on screen
        self._compute_started: float | None = None
        self._prepared: Prepared | None = None
        self._plots_dirty = False
        self._last_cursor = 0.0
        self._last_slider = 0.0
        self._last_tick = time.perf_counter()
        # What the camera frames: (view or "map", camera frame, aspect) of the last framing.
        self._framed: tuple[str, str, float] | None = None
        self._pinned_aspect: float | None = None  # frame for this aspect, not the canvas
        # plot key -> y range, ticks, labels last sent; (Prepared, its plot_frame) computed
        self._plot_axes_shown: dict[str, tuple[Any, ...]] = {}
        self._plot_frames: dict[str, tuple[Prepared, PlotFrame]] = {}
        # Display changes requested since the loop's last tick (applied by _apply_requests).
        self._want_visible: dict[str, bool] = {}  # scene element -> visible
        self._want_view = False  # view or camera frame changed: titles, framing, pose
        self._want_time: bool | None = None  # show the pose: None no, False pose, True all
        self._ticked_at = -math.inf  # time.monotonic() of the last tick
        self._closed = False
        self.pose_updates = 0  # animation frames sent (for the benchmark's rate figure)
        self.skipped_ticks = 0  # loop ticks skipped while this tab's lock was busy
        self.held_frames = 0  # playing frames skipped: the last one was not sent yet
        presets = [name for name, _ in list_presets()]
        self._presets = presets
        self._preset = preset
        # What the status calls the scenario: a preset, a file, "edited from ..." after edits.
        self._origin = preset if preset is not None else file_label(scenario)
        self._edited = False
        self._auto_speed = True  # choose the playback speed when the next trajectory arrives
        self._omega_max_deg_s = 0.0  # largest |omega| of the trajectory shown [deg/s]
        with client.atomic():
            self.gui: GuiHandles = build_gui(
                client.gui,
                presets=presets,
                methods=list(METHODS),
                preset=preset,
                uplot=add_plot,
            )
            self.scene = SceneHandles(client.scene, model)
            # Reference solution: ghost (sent once), error and conservation plots.
            self._reference = ReferenceController(
                self, self.gui.extra.get("reference"), client.scene, model
            )
            # Lecturer's broadcast (viewer.server.broadcast): panel, claim of a lecturer link,
            # follow.
            self._broadcast = BroadcastLink(self, broadcast, lecturer_token)
        self._readouts = ReadoutController(self.gui)  # Physics and Conventions readouts
        # Presenter sizes, light/dark theme, polhode trail (viewer.panels.presentation).
        self.presentation = PresentationController(
            client,
            self.scene,
            self.gui.extra["presentation"],
            redraw=self._request_redraw,
            path_visible=lambda: bool(self.gui.display["path"].value),
        )
        # Lesson panel and dissipation field (viewer.panels.lessons): edits recorded like any
        # control.
        self._lessons = LessonController(
            self.gui.extra.get("lessons"), record=self._record, refuse=self.refuse_input
        )
        self._show_scenario(scenario)
        self._wire()
        self.exports_panel = ExportsPanel(self)  # AEM, lesson page and video buttons
        self.results_map = ResultsMap(self)  # Sweep results folder: map, click opens a run
        self._apply_plot_visibility()
        self._set_camera(self.view)  # construction builds the scene: no loop ticks it yet
        self._runner: LatestOnlyRunner[Scenario, Prepared] = LatestOnlyRunner(
            self._compute,
            self._on_result,
            on_start=self._on_start,
            cancellable=True,
            niceness=_niceness,
            name=f"compute-{self._tab}",
        )
        with self._lock:
            try:
                self._admit(scenario)
            except BudgetExceeded as exc:
                self._refuse(str(exc))
            else:
                self._runner.submit(scenario)

    # ---- public API ------------------------------------------------------------------------

    def apply(self, **changes: Any) -> None:
        """Programmatic setting change, the same path as a GUI callback (keys: :data:`APPLY_KEYS`).

        Unphysical values are refused: :attr:`status_text` says why, nothing is recomputed and
        the last valid state stays on screen. The GUI controls are updated to the new values.
        """
        if self._record(changes) is not None:
            with self._lock:
                self._show_scenario(self._draft, changes=changes)

    def set_time(self, t: float) -> None:
        """Pause playback and show simulation time ``t`` [s] (clamped to the run)."""
        with self._lock:
            self._request_time(t)
            self._await_scene()

    def set_view(self, view: str) -> None:
        """Show "spacecraft", "momentum", "both" or "poinsot"; move the camera to frame it."""
        if view not in VIEWS:
            raise ValueError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
        with self._lock:
            self.view = view
            self.gui.view.value = view
            self._want_view = True
            self._await_scene()

    def set_camera_frame(self, frame: str) -> None:
        """Camera frame "inertial", "body" (body looks fixed) or "momentum" (h_N along +z)."""
        if frame not in CAMERA_FRAMES:
            raise ValueError(
                f"camera frame must be one of {', '.join(CAMERA_FRAMES)}; got {frame!r}"
            )
        with self._lock:
            self.camera_frame = frame
            self.gui.camera_frame.value = frame
            self._want_view = True
            self._await_scene()

    def wait_ready(self, timeout: float = 30.0) -> None:
        """Return once the newest settings are computed and the scene and plots show them.

        ``TimeoutError`` after ``timeout`` seconds.
        """
        deadline = time.monotonic() + timeout
        with self._ready:
            while (
                self._shown_seq < self._runner.latest_seq or self._plots_dirty or self._requested()
            ):
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    raise TimeoutError(
                        f"session {self.client.client_id} not ready after {timeout} s"
                    )
                self._ready.wait(min(remaining, 0.05))

    @property
    def playing(self) -> bool:
        """True while the animation runs (real time x the speed factor)."""
        return self.clock.playing

    @property
    def dropped_results(self) -> int:
        """How many computed results were discarded because newer settings had arrived."""
        return self._runner.dropped

    def set_playing(self, playing: bool) -> None:
        """Start or pause the animation, as the Play/Pause button does."""
        with self._lock:
            self._set_playing(bool(playing))

    def set_visible(self, key: str, visible: bool) -> None:
        """Show or hide a scene element (a key of ``views.ELEMENTS``) and its checkbox."""
        if key not in ELEMENTS:
            raise ValueError(f"scene element must be one of {', '.join(ELEMENTS)}; got {key!r}")
        with self._lock:
            controls.set_quiet(self.gui.display[key], bool(visible))
            self._want_visible[key] = bool(visible)
            self._await_scene()

    def close(self) -> None:
        """Stop this tab's work (called when the browser disconnects).

        Cancels the running compute and export (their tokens are set: they stop within
        ~0.1 s), returns the tab's memory to the server's budget and lets go of the
        trajectory, so the memory is freed as soon as those threads return.
        """
        self._closed = True
        self._runner.close()
        self._exports.close()
        self._broadcast.close()  # a lecturer's tab ends the broadcast
        self._ledger.drop(self._tab)
        with self._ready:
            self._prepared = None
            self.trajectory = None
            self._readouts.show_prepared(None)  # its data refers to the trajectory's arrays
            self._ready.notify_all()

    def wait_stopped(self, timeout: float = 5.0) -> bool:
        """After :meth:`close`: wait until the compute and export threads returned."""
        deadline = time.monotonic() + timeout
        ok = self._runner.wait_idle(timeout)
        return self._exports.wait_idle(max(0.0, deadline - time.monotonic())) and ok

    def refuse_input(self, message: str) -> None:
        """Show the refusal of a client value the server's message guard dropped."""
        with self._lock:
            if not self._closed:
                self._refuse(message)

    # ---- recording changes -----------------------------------------------------------------

    def _refuse(self, message: str | list[str]) -> None:
        """Show a refusal (at most ~20 problems listed); notify and log at most once a second."""
        if not isinstance(message, str):
            message = "; ".join(bounded_problems(message))
        elif len(message) > _MAX_REFUSAL_CHARS:
            message = message[:_MAX_REFUSAL_CHARS] + "…"
        self.status_text = f"Refused: {message}. The last valid state stays on screen."
        self.gui.status.content = f"⚠️ **{self.status_text}**"
        self._refusal_log.log(logging.INFO, "refused", f"client {self._tab}: refused: {message}")
        now = time.monotonic()
        if now - self._last_notice < _NOTICE_INTERVAL_S:
            return  # a flood of bad values: the status line says it, one pop-up is enough
        self._last_notice = now
        try:
            self.client.add_notification(
                "Input refused", message, color="red", auto_close_seconds=6.0
            )
        except Exception:  # a closing tab must not break the callback
            log.debug("notification failed", exc_info=True)

    def _admit(self, scenario: Scenario) -> None:
        """Price a compute of ``scenario`` (CPU and memory) and reserve its memory.

        :class:`~viewer.compute.budget.BudgetExceeded` (a ``ValueError`` naming what to change) if
        it
        is over the per-compute CPU budget, the per-tab or the server-wide memory budget.
        """
        est = admit_compute(scenario, tab_budget=self._ledger.tab_budget)
        self._ledger.reserve(
            self._tab,
            "compute",
            est.samples * COMPUTE_BYTES_PER_SAMPLE + self._reference.extra_bytes(scenario),
            what="this change",
        )

    def _record(self, changes: dict[str, Any]) -> int | None:
        """Validate ``changes`` on the newest settings and queue a compute; None if refused."""
        with self._lock:
            if self._closed:
                return None
            try:
                candidate = scenario_with(self._draft, changes)
                self._admit(candidate)  # over budget: refused like an unphysical value
            except ValueError as exc:
                msg = exc.problems if isinstance(exc, ScenarioError) else [str(exc)]
                self._refuse([str(m) for m in msg])
                self._revert_controls()
                return None
            self._draft = candidate
            self._edited = True
            controls.show_tensor(self.gui, candidate.inertia_B)
            return self._runner.submit(candidate)

    def _revert_controls(self) -> None:
        """After a refusal: every control shows the last valid settings again (the message,
        set by ``_refuse``, stays in the status line until the next valid change)."""
        try:
            self._show_scenario(self._draft)
        except Exception:  # a closing tab must not break the callback
            log.debug("reverting the controls failed", exc_info=True)

    def _record_gui(self, *groups: str) -> None:
        """Read the controls of ``groups`` and record them (a GUI callback's whole job)."""
        try:
            changes = controls.read_changes(self.gui, groups)
        except ValueError as exc:
            with self._lock:
                self._refuse(str(exc))
                self._revert_controls()
            return
        self._record(changes)

    def load_scenario(self, scenario: Scenario, *, preset: str | None = None) -> None:
        """Replace the whole scenario (preset or uploaded file) and recompute."""
        with self._lock:
            self._draft = scenario
            self._preset = preset
            self._origin = preset if preset is not None else file_label(scenario)
            self._edited = False
            self._auto_speed = True
            self._show_scenario(scenario)
            self._runner.submit(scenario)

    # ---- computing -------------------------------------------------------------------------

    def _compute(self, scenario: Scenario, cancel: CancelToken) -> Prepared:
        request = ComputeRequest(
            scenario,
            euler_sequence=self.gui.euler_sequence.value,
            unwrap=bool(self.gui.unwrap.value),
            poinsot=self.view == "poinsot",  # else built when the view is picked
            reference=self._reference.enabled,
        )
        if self._pool is None:
            return compute_prepared(request, cancel)
        # This thread waits without the GIL; the worker process computes.
        return self._pool.run(request, cancel, heavy=_niceness(scenario) > 0)

    def _on_start(self, seq: int) -> None:
        # From the first of a chain of superseding computes until a result is shown: changes
        # every 0.1 s would otherwise restart the clock and never show "Computing…".
        if self._compute_started is None:
            self._compute_started = time.perf_counter()

    def _on_result(self, outcome: ComputeOutcome[Scenario, Prepared]) -> None:
        with self._ready:
            self._compute_started = None
            if self._closed:
                return
            try:
                if isinstance(outcome.error, PropagationCancelled):
                    pass  # superseded at the last moment: the newer request follows
                elif outcome.error is not None:
                    self._ledger.release(self._tab, "compute")
                    self._show_error(outcome)
                else:
                    assert outcome.result is not None
                    n = len(outcome.result.trajectory)
                    # The shown trajectory replaces the old one in the server's account.
                    self._ledger.release(self._tab, "compute")
                    with contextlib.suppress(BudgetExceeded):
                        self._ledger.reserve(self._tab, "held", n * HELD_BYTES_PER_SAMPLE)
                    delivered = time.perf_counter()
                    self._show_prepared(outcome.result)
                    shown = time.perf_counter()
                    self.last_update_latency_s = shown - outcome.requested_at
                    # Where a change's latency goes (benchmarks/bench_classroom.py reads it).
                    log.debug(
                        "change shown: waited %.1f ms, computed %.1f ms (method %.1f ms), "
                        "shown in %.1f ms",
                        (delivered - outcome.requested_at - outcome.compute_s) * 1e3,
                        outcome.compute_s * 1e3,
                        outcome.result.compute_s * 1e3,
                        (shown - delivered) * 1e3,
                    )
            except Exception:  # never leave wait_ready hanging on a display error
                log.exception("display update failed")
            finally:
                self._shown_seq = max(self._shown_seq, outcome.seq)
                self._ready.notify_all()

    def _show_error(self, outcome: ComputeOutcome[Scenario, Prepared]) -> None:
        err = outcome.error
        if isinstance(err, MethodNotApplicable):
            msg = f"method '{outcome.settings.method}' cannot run this scenario: {err}"
        elif isinstance(err, ValueError):
            msg = str(err)
        else:
            log.error("propagation failed", exc_info=err)
            msg = f"propagation failed ({type(err).__name__}: {err})"
        self.gui.progress.visible = False
        self._refuse(msg)
        if outcome.seq >= self._runner.latest_seq and self.trajectory is not None:
            # Nothing newer is queued: the controls go back to what is on screen.
            self._draft = self.scenario
            self._revert_controls()

    def _show_prepared(self, p: Prepared) -> None:
        if self._broadcast.hold(p):  # following the lecturer: shown when the tab detaches
            return
        traj = p.trajectory
        with self.client.atomic():
            self.scenario = p.scenario
            self.trajectory = traj
            self._prepared = p
            self.scene.show_geometry(p.geometry)
            # Sent only while the view is shown (built then, if this compute did not).
            self.scene.poinsot.show_geometry(p.poinsot, source=p)
            self.presentation.on_geometry(p.geometry)
            t0, t1 = float(traj.t[0]), float(traj.t[-1])
            self.clock.set_span(t0, t1)
            g = self.gui
            if g.time.max != t1 or g.time.min != t0:
                g.time.min, g.time.max = t0, t1
                g.time.step = max((t1 - t0) / 2000.0, 1e-6)
            self._omega_max_deg_s = float(np.degrees(np.max(np.linalg.norm(traj.omega_B, axis=-1))))
            if self._auto_speed:  # a new scenario: a speed that does not alias
                self._auto_speed = False
                speed = default_speed(self._omega_max_deg_s)
                self.clock.speed = speed
                if g.speed.min > speed:
                    g.speed.min = speed
                controls.set_quiet(g.speed, speed)
            controls.show_tensor(g, p.scenario.inertia_B)
            self._readouts.show_prepared(p)
            self._reference.show_prepared(p)
            self._push_plots()
            self._show_time(force=True)
            g.diagnostics.content = format_diagnostics(traj, p.compute_s)
            g.progress.visible = False
            self.status_text = (
                f"Ready: {self.scenario_label}, {traj.method}, {len(traj)} samples, "
                f"computed in {p.compute_s * 1e3:.0f} ms"
            )
            g.status.content = self.status_text
            self._show_scenario_label()
            self.generation += 1
        self.client.flush()

    # ---- per-frame work (loop thread) ------------------------------------------------------

    def tick(self, now: float) -> None:
        """Advance playback by the wall time since the last tick and send the pose.

        Never waits: when this tab's lock is held (its result or a GUI change being applied),
        the tick is skipped, so one tab's work never stalls the animation of the others (the
        loop ticks every tab in turn); the clock catches up on the next tick.
        """
        if not self._lock.acquire(blocking=False):
            self.skipped_ticks += 1
            return
        try:
            self._tick_locked(now)
        finally:
            self._lock.release()

    def _tick_locked(self, now: float) -> None:
        dt = now - self._last_tick
        self._last_tick = now
        self._ticked_at = time.monotonic()
        if self._closed or connection_closed(self.client):
            return
        if self._broadcast.tick(now):  # following: posed from the lecturer's frame
            return
        started = self._compute_started
        if started is not None and now - started > PROGRESS_AFTER_S:
            if not self.gui.progress.visible:
                self.gui.progress.visible = True
                self.gui.status.content = "Computing…"
        if self._plots_dirty:
            self._replot()
        self._reframe_if_resized()
        self._apply_requests()
        self.results_map.tick()  # draws the map and moves the camera as its folder asked
        if self.trajectory is None:
            return
        if self.clock.playing:
            self.clock.advance(dt)
            if not self.clock.playing:  # reached the end without loop
                self._set_playing(False)
            elif frame_pending(self.client):  # the clock runs on; the next tick catches up
                self.held_frames += 1
                return
            self._show_time(force=False)

    def _state_at(self, t: float) -> tuple[Sequence[float], Sequence[float], Sequence[float]]:
        traj = self.trajectory
        assert traj is not None
        return state_at(traj.t, traj.q, traj.omega_B, traj.h_B, t)

    def _show_time(self, *, force: bool) -> None:
        if self.trajectory is None or self._broadcast.following:
            return
        t = self.clock.t
        q, omega, h = self._state_at(t)
        now = time.perf_counter()
        with self.client.atomic():
            self.scene.show_state(q=q, omega_B=omega, h_B=h, camera_frame=self.camera_frame)
            self.presentation.show(t)  # theme, sizes, trail up to t (visibility changes only)
            self._readouts.show_time(t, q, force=force)  # throttled, only changed text
            self._reference.show_time(t)  # the ghost's wxyz
            if force or now - self._last_slider >= SLIDER_INTERVAL_S:
                self._last_slider = now
                controls.set_quiet(self.gui.time, float(t))
                self.gui.time_readout.content = (
                    f"t = {t:.2f} s  |ω| = {np.degrees(np.linalg.norm(omega)):.2f} deg/s"
                    + alias_warning(self.clock.speed, self._omega_max_deg_s)
                )
            if force or now - self._last_cursor >= CURSOR_INTERVAL_S:
                self._last_cursor = now
                self._push_plots()
        self.pose_updates += 1
        self._broadcast.publish(t, q, omega, h)  # the lecturer's frame for its followers

    def _on_speed(self) -> None:
        with self._lock:
            self.clock.speed = float(self.gui.speed.value)
            self._want_time = True

    def _push_plots(self) -> None:
        p = self._prepared
        if p is None:
            return
        t = self.clock.t
        specs = {spec.key: spec for spec in PLOTS}
        for key, handle in self.gui.plots.items():
            if not handle.visible:
                continue
            spec = specs[key]
            cached = self._plot_frames.get(key)
            if cached is None or cached[0] is not p:  # once per trajectory, not per refresh
                cached = (p, plot_frame(spec, p.plot_ys[key]))
                self._plot_frames[key] = cached
            shown, y_range, ticks, labels = cached[1]
            x, shown, extra = self._readouts.plot_extras(key, p, p.plot_x, list(shown))
            data = with_cursor(x, shown, t)
            legend = plot_legend(spec, p.plot_x, p.plot_ys[key], t)
            axes = (y_range, ticks, labels)
            if self._plot_axes_shown.get(key) != axes:  # re-sent only when they change
                self._plot_axes_shown[key] = axes
                handle.scales = plot_scales(y_range)
                handle.axes = plot_axes(ticks, labels)
            styles = plot_series_styles(
                legend, f"now: t = {t:.2f} s", width=self.presentation.plot_line_width
            )
            # Fresh values every refresh: sent as they are (viewer.server.fastpose), not re-cast.
            set_prop(handle, "series", with_extra_series(styles, extra))  # flips, gimbal band
            set_prop(handle, "data", data)
        self._reference.push_plots(t)

    def _replot(self) -> None:
        """Rebuild plot data after the Euler sequence or unwrap toggle changed."""
        self._plots_dirty = False
        p = self._prepared
        if p is None:
            return
        self._prepared = with_plots(
            p, euler_sequence=self.gui.euler_sequence.value, unwrap=bool(self.gui.unwrap.value)
        )
        self._push_plots()
        self._readouts.show_time(self.clock.t, self._state_at(self.clock.t)[0], force=True)
        self._ready.notify_all()

    # ---- GUI plumbing ----------------------------------------------------------------------

    def _set_playing(self, playing: bool) -> None:
        self.clock.playing = playing
        controls.show_play_button(self.gui, playing=playing)

    # ---- display requests (applied by the loop's tick) -------------------------------------

    def _request_redraw(self) -> None:
        """A display setting changed (viewer.panels.presentation): the next tick shows all."""
        with self._lock:
            self._want_time = True

    def _request_time(self, t: float) -> None:
        """Pause at simulation time ``t`` [s]; the pose, slider and plots follow on the tick."""
        self._set_playing(False)
        self.clock.seek(t)
        self._want_time = True

    def _requested(self) -> bool:
        """Display changes are waiting for the loop's tick."""
        return bool(self._want_visible) or self._want_view or self._want_time is not None

    def _apply_requests(self) -> None:
        """Write the requested display changes to the scene (from the tick, lock held)."""
        if not self._requested():
            return
        visible, self._want_visible = self._want_visible, {}
        view, self._want_view = self._want_view, False
        force, self._want_time = self._want_time, None
        for key, shown in visible.items():
            self.scene.set_visible(key, shown)
        if "path" in visible:
            self.presentation.show(self.clock.t)  # the trail nodes follow the path toggle
        if view:
            self.scene.set_view(self.view)
            self.scene.set_titles(self.camera_frame)
            self._set_camera(self.view)
        if view or force is not None:
            self._show_time(force=bool(force))
        self._ready.notify_all()

    def _await_scene(self) -> None:
        """A public setter's request is shown when this returns (lock held by the caller).

        With a loop ticking this session, wait for its next tick (at most
        :data:`SCENE_WAIT_S`); a session no loop ticks applies the request here.
        """
        deadline = time.monotonic() + SCENE_WAIT_S
        while self._requested() and not self._closed:
            now = time.monotonic()
            if now - self._ticked_at > LOOP_IDLE_S or now >= deadline:
                self._apply_requests()  # no loop (or a stalled one): show it now
                return
            self._ready.wait(min(deadline - now, 0.05))

    def _set_camera(
        self, view: str, *, aspect: float | None = None, camera_frame: str | None = None
    ) -> None:
        """Frame ``view`` for the canvas (the area the docked panel leaves free).

        ``aspect`` (width / height) defaults to the browser's canvas; a screenshot passes the
        size it renders at.
        """
        if aspect is None:
            aspect = self._pinned_aspect
        try:
            cam = self.client.camera
            fov_deg = float(np.degrees(cam.fov))
            aspect = float(cam.aspect) if aspect is None else float(aspect)
        except (AssertionError, ValueError, AttributeError):  # browser not reported yet
            log.debug("camera not ready", exc_info=True)
            fov_deg, aspect = 75.0, 16.0 / 9.0 if aspect is None else float(aspect)
            cam = None
        frame = self.camera_frame if camera_frame is None else camera_frame
        framing = frame_view(view, aspect=aspect, fov_deg=fov_deg, camera_frame=frame)
        if self._framed is not None and self._framed[0] == "map":
            self.results_map.put_away()  # the views are asked for: the map goes
        self._framed = (view, frame, round(aspect, 3))
        self.scene.apply_framing(framing)
        if cam is None:
            return
        try:
            cam.up_direction = (0.0, 0.0, 1.0)
            cam.position = framing.position
            cam.look_at = framing.look_at
        except (AssertionError, ValueError):  # camera state not yet reported by the browser
            log.debug("camera not ready", exc_info=True)

    def frame_view(self, *, aspect: float | None = None) -> None:
        """Frame the views for renders of ``aspect`` (width / height) from now on, e.g. a
        screenshot without the panel; ``None``: follow the browser's canvas again."""
        if aspect is not None and not (math.isfinite(aspect) and aspect > 0):
            raise ValueError(f"aspect must be a positive number; got {aspect!r}")
        with self._lock:
            self._pinned_aspect = None if aspect is None else float(aspect)
            self._want_view = True
            self._await_scene()

    def framed_map(self, aspect: float) -> None:
        """The results map turned the camera to itself for ``aspect`` (its tick)."""
        self._framed = ("map", self.camera_frame, round(aspect, 3))

    def _reframe_if_resized(self) -> None:
        """The browser's canvas changed shape (window resized, panel docked): frame what the
        camera shows (the views, or the results map) again.

        Changes below :data:`REFRAME_ASPECT_RTOL` are ignored: viser's adaptive pixel ratio
        resizes the drawing buffer of a slow renderer (e.g. 956 x 720 to 836 x 630 px), which
        moves the reported aspect by a fraction of a percent, and re-framing then would undo
        the user's own camera moves for nothing visible."""
        try:
            aspect = round(float(self.client.camera.aspect), 3)
        except (AssertionError, ValueError, AttributeError):
            return
        if self._pinned_aspect is not None:
            return
        framed = self._framed
        if framed is not None and abs(aspect - framed[2]) <= REFRAME_ASPECT_RTOL * framed[2]:
            return
        if framed is not None and framed[0] == "map":
            self.results_map.frame_map()
        else:
            self._set_camera(self.view)

    def _apply_plot_visibility(self) -> None:
        for key, box in self.gui.plot_toggles.items():
            self.gui.plots[key].visible = bool(box.value)

    @property
    def scenario_label(self) -> str:
        """What the scenario on screen is called: "dzhanibekov", "my_case.toml" or
        "edited from dzhanibekov"."""
        return f"edited from {self._origin}" if self._edited else self._origin

    def _show_scenario_label(self) -> None:
        """The preset dropdown shows the preset only while the scenario is that preset."""
        preset = self._preset if not self._edited else None
        controls.show_preset_choice(self.gui, self.scenario_label, self._presets, preset)
        self._lessons.show(self._draft, origin=self._origin, edited=self._edited)

    def _show_scenario(self, s: Scenario, changes: dict[str, Any] | None = None) -> None:
        """Show scenario ``s`` in the controls (programmatic sets: callbacks ignore them)."""
        controls.show_scenario(self.gui, s, changes)
        self._show_scenario_label()

    def _wire(self) -> None:
        """Attach callbacks: each only records the change (or flips a flag)."""
        g = self.gui

        def user(fn: Callable[[], None]) -> Callable[[Any], None]:
            def cb(event: Any) -> None:
                if event.client is None:  # our own programmatic set: not a user change
                    return
                fn()

            return cb

        for h in (*g.moments, *g.axes):
            h.on_update(user(lambda: self._record_gui("inertia")))
        for h in g.rates:
            h.on_update(user(lambda: self._record_gui("rates")))
        # Not the sequence dropdown: its change re-expresses the attitude (_on_sequence); read
        # with the Euler sliders it would reinterpret their old angles in the new sequence.
        for h in (*g.euler, *g.quat):
            h.on_update(user(lambda: self._record_gui("attitude")))
        g.euler_sequence.on_update(user(self._on_sequence))
        g.attitude_input.on_update(user(self._on_attitude_input))
        for h in g.torque:
            h.on_update(user(lambda: self._record_gui("torque")))
        for h in (g.method, g.rtol, g.atol, g.duration, g.step):
            h.on_update(user(lambda: self._record_gui("integrator")))
        g.preset.on_update(user(self._on_preset_choice))
        g.upload.on_upload(self._on_upload)
        g.toml.on_click(lambda _e: self._download_toml())
        g.csv.on_click(lambda _e: self._download_csv())
        g.screenshot.on_click(lambda _e: self._screenshot())
        g.mesh_inertia.on_click(lambda _e: self._inertia_from_mesh())
        g.play.on_click(lambda _e: self._toggle_play())
        g.speed.on_update(user(self._on_speed))
        g.loop.on_update(user(lambda: setattr(self.clock, "loop", bool(g.loop.value))))
        g.time.on_update(user(lambda: self._on_time(float(g.time.value))))
        g.view.on_update(user(lambda: self._on_view(g.view.value)))
        g.camera_frame.on_update(user(lambda: self._on_camera_frame(g.camera_frame.value)))
        for key, box in g.display.items():
            box.on_update(user(self._on_visible_for(key, box)))
        for box in g.plot_toggles.values():
            box.on_update(user(self._on_plot_toggle))
        g.unwrap.on_update(user(self._mark_plots_dirty))
        self.presentation.wire()
        self._reference.wire()
        self._lessons.wire()

    # A callback only records its display request; the loop's next tick shows it.

    def _on_time(self, t: float) -> None:
        with self._lock:
            self._request_time(t)

    def _on_view(self, view: str) -> None:
        if view in VIEWS:  # the message guard already refuses other values
            with self._lock:
                self.view = view
                self._want_view = True

    def _on_camera_frame(self, frame: str) -> None:
        if frame in CAMERA_FRAMES:
            with self._lock:
                self.camera_frame = frame
                self._want_view = True

    def _on_visible_for(self, key: str, box: Any) -> Callable[[], None]:
        def on_visible() -> None:
            with self._lock:
                self._want_visible[key] = bool(box.value)

        return on_visible

    def _mark_plots_dirty(self) -> None:
        with self._lock:
            self._plots_dirty = True

    def _on_plot_toggle(self) -> None:
        with self._lock:
            self._apply_plot_visibility()
            self._push_plots()

    def _on_sequence(self) -> None:
        """New Euler sequence: same attitude, its angles in that sequence (sliders and plots)."""
        self._mark_plots_dirty()
        if self.gui.attitude_input.value != "Quaternion":
            self.apply(euler_sequence=self.gui.euler_sequence.value)
        else:
            with self._lock:
                controls.show_attitude(self.gui, np.asarray(self._draft.q0))

    def _on_attitude_input(self) -> None:
        quat = self.gui.attitude_input.value == "Quaternion"
        with self._lock:
            # The input shown must hold the newest q0.
            controls.show_attitude(self.gui, np.asarray(self._draft.q0))
            controls.show_attitude_input(self.gui, quaternion=quat)

    def _toggle_play(self) -> None:
        with self._lock:
            if not self.clock.playing and self.clock.t >= self.clock.t_end:
                self.clock.seek(self.clock.t_start)
            self._set_playing(not self.clock.playing)
            self._last_tick = time.perf_counter()

    def _on_preset_choice(self) -> None:
        """The dropdown's first entry may be "edited from ..." (not a preset): ignore it."""
        if self.gui.preset.value in self._presets:
            self._on_preset()

    def _on_preset(self) -> None:
        """Load the chosen preset: a name this tab was offered, never a path (no file opened)."""
        name = self.gui.preset.value
        if not isinstance(name, str) or name not in self._presets:
            # The message guard already refuses values outside the dropdown's options; this
            # is the dropdown's own entry for the current state ("edited from ...", a file).
            return
        try:
            scenario = load_scenario_text(preset_text(name), source=f"preset:{name}", name=name)
            with self._lock:
                self._admit(scenario)
        except ValueError as exc:
            msg = exc.problems if isinstance(exc, ScenarioError) else [str(exc)]
            with self._lock:
                self._refuse([f"preset {name}: {m}" for m in msg])
                self._revert_controls()
            return
        self.load_scenario(scenario, preset=name)

    def _on_upload(self, event: Any) -> None:
        """Load an uploaded scenario file: at most 1 MB (checked before parsing)."""
        f = event.target.value
        shown = str(f.name or "the upload")[:100]
        try:
            if len(f.content) > UPLOAD_MAX_BYTES:
                raise ValueError(
                    f"the file is {len(f.content)} bytes; at most {UPLOAD_MAX_BYTES} bytes "
                    f"({UPLOAD_MAX_BYTES / 1e6:g} MB) can be uploaded"
                )
            text = f.content.decode("utf-8")
            scenario = load_scenario_text(text, source=shown)
            with self._lock:
                self._admit(scenario)
        except (UnicodeDecodeError, ValueError) as exc:
            msg = exc.problems if isinstance(exc, ScenarioError) else [str(exc)]
            with self._lock:
                self._refuse([f"cannot load {shown}: {m}" for m in bounded_problems(msg)])
            return
        self.load_scenario(scenario)

    def _inertia_from_mesh(self) -> None:
        mesh = self._model.mesh
        try:
            if mesh is None:
                raise ValueError("no spacecraft mesh is loaded")
            mass = parse_number(self.gui.mesh_mass.value, LABELS["mesh_mass"])
            tensor, _mass = mesh_inertia(mesh, mass=mass)
        except ValueError as exc:
            with self._lock:
                self._refuse(str(exc))
            return
        self.apply(inertia_B=tensor)

    def _download_toml(self) -> None:
        s = self.scenario
        self.client.send_file_download(
            f"{s.name}.toml", s.to_toml().encode("utf-8"), save_immediately=True
        )

    def _download_csv(self) -> None:
        """Export the trajectory CSV on the tab's export thread (one at a time, cancellable)."""
        with self._lock:
            traj = self.trajectory
            if traj is None or self._closed:
                return
            name = f"{self.scenario.name}_trajectory.csv"
            seq = self.gui.euler_sequence.value
            unwrap = bool(self.gui.unwrap.value)

        def job(cancel: CancelToken) -> None:
            try:
                data = self.run_export(CsvExport(traj, sequence=seq, unwrap=unwrap), cancel)
                if not cancel.is_set():
                    self.client.send_file_download(name, data, save_immediately=True)
            except PropagationCancelled:
                pass  # the tab closed
            except ComputeProcessError as exc:
                with self._lock:
                    if not self._closed:
                        self._refuse(f"the CSV export failed: {exc}")
            finally:
                self._ledger.release(self._tab, "export")

        self._start_export(job, export_bytes(len(traj)), "this CSV export")

    def run_export(self, job: CsvExport | AemExport, cancel: CancelToken) -> bytes:
        """Build an export's bytes (export thread): in a worker process of the app's pool when
        there is one (their text is formatted in pure Python, seconds for the largest runs,
        which would hold this process's GIL), else here."""
        if self._pool is None:
            return job(cancel)
        heavy = len(job.trajectory) > LIGHT_EXPORT_SAMPLES
        return self._pool.run(job, cancel, heavy=heavy)

    def _start_export(self, job: Callable[[CancelToken], None], nbytes: int, what: str) -> None:
        """Run ``job`` as the tab's one export; a click while one runs is merged into it."""
        with self._lock:
            if self._exports.busy:
                self._exports.merged += 1  # a repeated click: the running export answers it
                return
            try:
                self._ledger.reserve(self._tab, "export", nbytes, what=what)
            except BudgetExceeded as exc:
                self._refuse(str(exc))
                return
            if not self._exports.start(job):
                self._ledger.release(self._tab, "export")

    def screenshot_png(self, height: int = 720, width: int = 1280) -> bytes:
        """A PNG of this tab's 3D view (rendered by the browser), as bytes."""
        import imageio.v3 as iio

        image = self.client.get_render(
            height=height, width=width, transport_format="png", timeout=30.0
        )
        buf = io.BytesIO()
        iio.imwrite(buf, image, extension=".png")
        return buf.getvalue()

    def _screenshot(self) -> None:
        """Render and send a PNG on the tab's export thread (never blocks a callback thread)."""

        def job(cancel: CancelToken) -> None:
            try:
                png = self.screenshot_png()
            except (RuntimeError, TimeoutError) as exc:
                with self._lock:
                    if not self._closed:
                        self._refuse(f"screenshot failed: {exc}")
                return
            finally:
                self._ledger.release(self._tab, "export")
            if not cancel.is_set():
                self.client.send_file_download(
                    f"{self.scenario.name}.png", png, save_immediately=True
                )

        self._start_export(job, _SCREENSHOT_BYTES, "this screenshot")
