"""One browser tab's session: its state and the wiring of its panels, scene and compute.

The logic lives in modules named after it: :mod:`viewer.compute.settings` (GUI values parsed
into a scenario), :mod:`viewer.panels.controls` (a scenario shown in the controls, read back),
:mod:`viewer.tab.compute` (requests and answers), :mod:`viewer.tab.display` (the setters
and the loop's tick), :mod:`viewer.tab.playback` (the clock, the pose, display requests),
:mod:`viewer.tab.wiring` (the controls' callbacks), :mod:`viewer.tab.exports` (the export
runner), :mod:`viewer.tab.framing` (the camera), :mod:`viewer.tab.loading` (presets, uploads),
:mod:`viewer.tab.refusals` and the panels' controllers, which see the tab through
:class:`~viewer.panels.tab_port.TabPort` (the public methods below).

Flow of a change (GUI callback or :meth:`Session.apply`): :meth:`Session.record` builds the
candidate :class:`~propagation.scenarios.scenario.Scenario` (an unphysical value is refused
with a message naming the field, the last valid state stays on screen), admits it against the
budgets (its one :class:`~propagation.core.limits.WorkEstimate`, carried by an
:class:`~viewer.compute.budget.AdmittedChange` to every consumer) and hands it to the tab's
:class:`~viewer.compute.worker.LatestOnlyRunner`, which computes only the newest one. The
result is pushed to the scene and plots and :attr:`Session.generation` increments. The app's
loop calls :meth:`Session.tick` at >= 30 Hz: it advances the playback clock, sends the pose
and applies the display changes requested since the last tick.

Only result delivery and the loop's tick write to the scene. A callback or a public setter
(:meth:`Session.set_view`, ...) records the request; the setters then wait for the loop to show
it. A session no loop ticks (driven by hand, as in the unit tests) applies it at once.
"""

from __future__ import annotations

import logging
import threading
import time
from concurrent.futures import Executor
from typing import Any

from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.methods.registry import METHODS
from attitude_lab.propagation.scenarios.scenario import Scenario, list_presets
from attitude_lab.viewer.compute.budget import AdmittedChange, BudgetExceeded, MemoryLedger
from attitude_lab.viewer.compute.display import Prepared, format_diagnostics
from attitude_lab.viewer.compute.playback import PlaybackClock
from attitude_lab.viewer.compute.pool import ComputePool
from attitude_lab.viewer.compute.text import escape_markdown
from attitude_lab.viewer.panels.exports import ExportsPanel
from attitude_lab.viewer.panels.gui import GuiHandles, build_gui
from attitude_lab.viewer.panels.lessons import LessonController
from attitude_lab.viewer.panels.plots import add_plot
from attitude_lab.viewer.panels.presentation import PresentationController
from attitude_lab.viewer.panels.readouts import ReadoutController
from attitude_lab.viewer.panels.reference import ReferenceController
from attitude_lab.viewer.panels.results_map import ResultsMap
from attitude_lab.viewer.scene.views import (
    SceneHandles,
    SpacecraftModel,
)
from attitude_lab.viewer.server.broadcast import BroadcastHub
from attitude_lab.viewer.tab.broadcast_link import BroadcastLink
from attitude_lab.viewer.tab.changes import TabChanges
from attitude_lab.viewer.tab.compute import TabCompute
from attitude_lab.viewer.tab.display import TabDisplay
from attitude_lab.viewer.tab.exports import TabExports
from attitude_lab.viewer.tab.framing import CameraFraming
from attitude_lab.viewer.tab.loading import load_preset
from attitude_lab.viewer.tab.playback import TabPlayback
from attitude_lab.viewer.tab.refusals import Refusals
from attitude_lab.viewer.tab.wiring import wire_controls

__all__ = ["Session"]

log = logging.getLogger(__name__)


class Session:
    """One browser tab (see the module docstring and :mod:`viewer.app` for the public API).

    Attributes: ``client`` (viser ``ClientHandle``), ``scenario`` (current valid Scenario),
    ``trajectory`` (its Trajectory, or None before the first), ``generation`` (increments each
    time a new trajectory is shown), ``last_update_latency_s`` (change recorded -> scene update
    sent), ``gui`` (:class:`~viewer.panels.gui.GuiHandles`), ``status_text`` (the message).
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
        # (worker.LatestOnlyRunner); pool: that thread hands the compute to a worker process.
        del executor
        self.client = client
        self._ledger = ledger if ledger is not None else MemoryLedger()
        self._tab = int(getattr(client, "client_id", id(self)))
        self.exports = TabExports(self, self._ledger, self._tab, pool)
        self.scenario: Scenario = scenario
        self.trajectory: Trajectory | None = None
        self.generation = 0
        self.last_update_latency_s = float("nan")
        self.status_text = ""
        self.view = "both"
        self.camera_frame = "inertial"
        self.clock = PlaybackClock(t_start=0.0, t_end=float(scenario.duration), speed=1.0)
        self._lock = threading.RLock()
        self._ready = threading.Condition(self._lock)
        self._closed = False
        self.pose_updates = 0  # animation frames sent (for the benchmark's rate figure)
        self.skipped_ticks = 0  # loop ticks skipped while this tab's lock was busy
        self.held_frames = 0  # playing frames skipped: the last one was not sent yet
        self.presets = [name for name, _ in list_presets()]
        self.mesh = model.mesh  # the spacecraft mesh (its inertia button)
        # The newest valid settings asked for and where they came from (viewer.tab.changes).
        self._changes = TabChanges(
            self, scenario, preset=preset, presets=self.presets, ledger=self._ledger,
            tab_id=self._tab,
        )  # fmt: skip
        with client.atomic():
            self.gui: GuiHandles = build_gui(
                client.gui, presets=self.presets, methods=list(METHODS), preset=preset,
                uplot=add_plot,
            )  # fmt: skip
            self.scene = SceneHandles(client.scene, model)
            # Reference solution: ghost (sent once), error and conservation plots.
            self._reference = ReferenceController(
                self, self.gui.extra.get("reference"), client.scene, model
            )
            # Lecturer's broadcast: panel, claim of a lecturer link, follow.
            self.broadcast_link = BroadcastLink(self, broadcast, lecturer_token)
        self._readouts = ReadoutController(self.gui)  # Physics and Conventions readouts
        self._refusals = Refusals(client, self.gui.status, self._tab)
        # Presenter sizes, light/dark theme, polhode trail (viewer.panels.presentation).
        self.presentation = PresentationController(
            client, self.scene, self.gui.extra["presentation"],
            redraw=self._redraw,
            path_visible=lambda: bool(self.gui.display["path"].value),
        )  # fmt: skip
        # Lesson panel and dissipation field: edits recorded like any control.
        self.lessons = LessonController(
            self.gui.extra.get("lessons"), record=self.record, refuse=self.refuse_input
        )
        self.playback = TabPlayback(
            self, self.clock, readouts=self._readouts, reference=self._reference,
            presentation=self.presentation, broadcast=self.broadcast_link,
        )  # fmt: skip
        self.display = TabDisplay(self, self.playback)  # the setters and the loop's tick
        self._changes.show(scenario)
        self._wire()
        self.exports_panel = ExportsPanel(self)  # AEM, lesson page and video buttons
        self.results_map = ResultsMap(self)  # Sweep results folder: map, click opens a run
        self.framing = CameraFraming(
            client, self.scene, lambda: self.results_map, lambda: self.camera_frame
        )
        self._apply_plot_visibility()
        self.framing.set_camera(self.view)  # construction builds the scene: no loop ticks it yet
        self.compute = TabCompute(
            self, reference=self._reference, ledger=self._ledger, tab_id=self._tab, pool=pool
        )
        self._runner = self.compute.runner
        with self._lock:
            try:
                self._runner.submit(self.admit(scenario))
            except BudgetExceeded as exc:
                self._refuse(str(exc))

    # ---- public API (also the panels' TabPort) ---------------------------------------------

    @property
    def lock(self) -> threading.RLock:
        """The tab's lock (re-entrant): held around every write to the page."""
        return self._lock

    @property
    def closed(self) -> bool:
        """The browser tab has gone (:meth:`close`)."""
        return self._closed

    @property
    def draft(self) -> Scenario:
        """The newest valid settings asked for (computed or being computed)."""
        return self._changes.draft

    @property
    def prepared(self) -> Prepared | None:
        """The :class:`~viewer.compute.display.Prepared` on screen, or None."""
        return self.playback.prepared

    @property
    def tab_budget(self) -> int:
        """Memory one tab may hold [bytes]."""
        return self._ledger.tab_budget

    @property
    def playing(self) -> bool:
        """True while the animation runs (real time x the speed factor)."""
        return self.clock.playing

    @property
    def dropped_results(self) -> int:
        """How many computed results were discarded because newer settings had arrived."""
        return self._runner.dropped

    def apply(self, **changes: Any) -> None:
        """Programmatic setting change, the same path as a GUI callback (keys: :data:`APPLY_KEYS`).

        Unphysical values are refused: :attr:`status_text` says why, nothing is recomputed and
        the last valid state stays on screen. The GUI controls are updated to the new values.
        """
        if self.record(changes) is not None:
            with self._lock:
                self._changes.show(self._changes.draft, changes=changes)

    # Display setters (viewer.tab.display): validated, recorded, shown by the loop's tick.

    def set_time(self, t: float) -> None:
        """Pause playback and show simulation time ``t`` [s] (clamped to the run)."""
        self.display.set_time(t)

    def set_view(self, view: str) -> None:
        """Show "spacecraft", "momentum", "both" or "poinsot"; move the camera to frame it."""
        self.display.set_view(view)

    def set_camera_frame(self, frame: str) -> None:
        """Camera frame "inertial", "body" (body looks fixed) or "momentum" (h_N along +z)."""
        self.display.set_camera_frame(frame)

    def frame_view(self, *, aspect: float | None = None) -> None:
        """Frame the views for renders of ``aspect`` (width / height); ``None``: the canvas's."""
        self.display.frame_view(aspect=aspect)

    def set_playing(self, playing: bool) -> None:
        """Start or pause the animation, as the Play/Pause button does."""
        self.display.set_playing(playing)

    def toggle_play(self) -> None:
        """The Play/Pause button: from the start again once the end was reached."""
        self.display.toggle_play()

    def set_visible(self, key: str, visible: bool) -> None:
        """Show or hide a scene element (a key of ``views.ELEMENTS``) and its checkbox."""
        self.display.set_visible(key, visible)

    def tick(self, now: float) -> None:
        """The loop's tick (:meth:`viewer.tab.display.TabDisplay.tick`): never waits."""
        self.display.tick(now)

    def wait_ready(self, timeout: float = 30.0) -> None:
        """Return once the newest settings are computed and the scene and plots show them
        (``TimeoutError`` after ``timeout`` seconds)."""
        deadline = time.monotonic() + timeout
        with self._ready:
            while (
                self.compute.shown_seq < self._runner.latest_seq
                or self.playback.plots_dirty
                or self.playback.requested()
            ):
                remaining = deadline - time.monotonic()
                if remaining <= 0.0:
                    raise TimeoutError(
                        f"session {self.client.client_id} not ready after {timeout} s"
                    )
                self._ready.wait(min(remaining, 0.05))

    def close(self) -> None:
        """Stop this tab's work (the browser disconnected): cancel the running compute and
        export (they stop within ~0.1 s), return the tab's memory to the server's budget and
        let go of the trajectory, freed as soon as those threads return."""
        self._closed = True
        self._runner.close()
        self.exports.close()
        self.broadcast_link.close()  # a lecturer's tab ends the broadcast
        with self._lock:  # a results upload still loading sees the tab closed (hold_results)
            self.results_map.close()  # the sweep results go with the tab
        self._ledger.drop(self._tab)
        with self._ready:
            self.playback.prepared = self.trajectory = None
            self._readouts.show_prepared(None)  # its data refers to the trajectory's arrays
            self._ready.notify_all()

    def wait_stopped(self, timeout: float = 5.0) -> bool:
        """After :meth:`close`: wait until the compute and export threads returned."""
        deadline = time.monotonic() + timeout
        ok = self._runner.wait_idle(timeout)
        return self.exports.wait_idle(max(0.0, deadline - time.monotonic())) and ok

    def refuse_input(self, message: str | list[str]) -> None:
        """Show a refusal (e.g. of a client value the server's message guard dropped)."""
        with self._lock:
            if not self._closed:
                self._refuse(message)

    def hold_results(self, nbytes: int, *, what: str) -> None:
        if self._closed:
            raise BudgetExceeded(f"{what}: the tab has closed")
        self._ledger.reserve(
            self._tab,
            "results",
            nbytes,
            what=what,
            advice="load a smaller results file (fewer runs or columns), or close other tabs",
        )

    # The settings (viewer.tab.changes): what TabPort's methods do is documented there.

    def admit(self, scenario: Scenario) -> AdmittedChange:
        return self._changes.admit(scenario)

    def record(self, changes: dict[str, Any]) -> int | None:
        return self._changes.record(changes)

    def recompute(self) -> bool:
        return self._changes.recompute()

    def load_scenario(
        self,
        scenario: Scenario,
        *,
        preset: str | None = None,
        admitted: AdmittedChange | None = None,
    ) -> None:
        """Replace the whole scenario (preset or uploaded file) and recompute."""
        self._changes.load(scenario, preset=preset, admitted=admitted)

    def revert_controls(self) -> None:
        self._changes.revert_controls()

    def submit(self, change: AdmittedChange) -> int:
        """Queue ``change`` on the tab's compute (the newest one wins)."""
        return self._runner.submit(change)

    def reference_bytes(self, scenario: Scenario) -> int:
        """Memory the reference adds to a compute of ``scenario`` [bytes]."""
        return int(self._reference.extra_bytes(scenario))

    def show_plot_toggles(self) -> None:
        """Show the plots whose toggles are on (their callback)."""
        with self._lock:
            self._apply_plot_visibility()
            self.playback.push_plots()

    def screenshot_png(self, height: int = 720, width: int = 1280) -> bytes:
        """A PNG of this tab's 3D view (rendered by the browser), as bytes."""
        return self.exports.screenshot_png(height, width)

    @property
    def scenario_label(self) -> str:
        """What the scenario on screen is called: "dzhanibekov", "my_case.toml" or
        "edited from dzhanibekov"."""
        return self._changes.label

    def revert_to_shown(self) -> None:
        """A failed compute with nothing newer queued: the controls show what is on screen."""
        self._changes.draft = self.scenario
        self.revert_controls()

    # ---- delivery and the loop's tick (the tab's lock held) --------------------------------

    def show_prepared(self, p: Prepared) -> None:
        """Put ``p`` on the scene, plots, readouts and status line (lock held)."""
        if self.broadcast_link.hold(p):  # following the lecturer: shown when the tab detaches
            return
        traj, g = p.trajectory, self.gui
        with self.client.atomic():
            self.scenario, self.trajectory = p.scenario, traj
            self.playback.show_prepared(p, scene=self.scene)
            g.diagnostics.content = format_diagnostics(traj, p.compute_s)
            g.progress.visible = False
            # Plain text (the scenario's label is a file's or a client's name), escaped whole.
            self.status_text = (
                f"Ready: {self.scenario_label}, {traj.method}, {len(traj)} samples, "
                f"computed in {p.compute_s * 1e3:.0f} ms"
            )
            g.status.content = escape_markdown(self.status_text)
            self._changes.show_label()
            self.generation += 1
        self.client.flush()

    # ---- the panel's state and wiring ------------------------------------------------------

    def _refuse(self, message: str | list[str]) -> None:
        self.status_text = self._refusals.show(message)

    @property
    def ready(self) -> threading.Condition:
        """Notified when a request's outcome or a display change is on screen."""
        return self._ready

    def _requested(self) -> bool:
        """Display changes are waiting for the loop's tick."""
        return self.playback.requested()

    def _apply_plot_visibility(self) -> None:
        for key, box in self.gui.plot_toggles.items():
            self.gui.plots[key].visible = bool(box.value)

    def _redraw(self) -> None:
        self.playback.request_redraw()

    def _wire(self) -> None:
        """Attach callbacks: each only records the change (or flips a flag)."""
        wire_controls(self)
        self.presentation.wire()
        self._reference.wire()
        self.lessons.wire()

    def _on_preset(self) -> None:
        """Load the preset the dropdown shows (its "edited from ..." entry is ignored)."""
        load_preset(self, self.gui.preset.value, self.presets)
