"""One browser tab's session: its scenario, its trajectory, its playback, its scene and panel.

Flow of a change (GUI callback or :meth:`Session.apply`): the callback reads the controls and
calls :meth:`Session._record`, which builds the candidate :class:`~propagation.scenarios.Scenario`
(cheap validation; an unphysical value is refused here with a message naming the field, and
the last valid state stays on screen) and hands it to the session's
:class:`~viewer.worker.LatestOnlyRunner`. A worker thread propagates it and prepares the
display data (:func:`prepare_display`); if newer settings arrived meanwhile the result is
dropped. The newest result is then pushed to the scene and plots, and
:attr:`Session.generation` increments. The app's loop thread calls :meth:`Session.tick` at
>= 30 Hz: it advances the playback clock (simulation time = wall time x speed factor) and sends
the interpolated pose (slerp of ``q_BN``).
"""

from __future__ import annotations

import io
import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
import viser.uplot
from numpy.typing import NDArray

from propagation.conversions import EULER_SEQUENCES, dcm_to_euler, quat_to_dcm
from propagation.propagate import METHODS, MethodNotApplicable
from propagation.scenarios import (
    InitialAttitude,
    Scenario,
    ScenarioError,
    list_presets,
    load_scenario,
    load_scenario_text,
    propagate_scenario,
)
from propagation.trajectory import Trajectory

from .gui import LABELS, GuiHandles, build_gui
from .inertia import inertia_from_principal, mesh_inertia, principal_from_inertia
from .playback import PlaybackClock, interpolate_linear, sample_position, slerp
from .plots import (
    COMPONENT_COLORS,
    CURSOR_COLOR,
    CURSOR_RANGE,
    CURSOR_SCALE,
    MAX_POINTS,
    PLOTS,
    PlotSpec,
    decimate_minmax,
    plot_series,
    with_cursor,
)
from .scene import (
    CAMERA_FRAMES,
    ELEMENTS,
    VIEWS,
    DisplayGeometry,
    SceneHandles,
    SpacecraftModel,
    camera_pose,
    prepare_geometry,
)
from .worker import ComputeOutcome, LatestOnlyRunner

__all__ = ["APPLY_KEYS", "Prepared", "Session", "prepare_display", "scenario_with"]

log = logging.getLogger(__name__)

#: Points per plot series sent to the browser (<= plots.MAX_POINTS).
PLOT_POINTS = 1000
#: Plot cursor refresh interval while playing [s] (each refresh re-sends the visible plots).
CURSOR_INTERVAL_S = 0.5
#: Time-slider refresh interval while playing [s].
SLIDER_INTERVAL_S = 0.1
#: A compute running longer than this shows the progress bar [s].
PROGRESS_AFTER_S = 0.15

#: Keyword names accepted by :meth:`Session.apply` (units in the names, degrees at the edge).
APPLY_KEYS = (
    "principal_moments",  # (3,) kg m^2, with principal_axes_euler_deg (3,) deg (optional)
    "principal_axes_euler_deg",
    "inertia_B",  # (3, 3) kg m^2
    "rates_deg_s",  # (3,) deg/s
    "omega0_B",  # (3,) rad/s
    "euler_deg",  # (3,) deg of euler_sequence (body attitude q_BN)
    "euler_sequence",
    "q0",  # (4,) [x, y, z, w]
    "torque_B",  # (3,) N m
    "method",
    "rtol",
    "atol",
    "duration",
    "step",
)


# --------------------------------------------------------------------------------------------
# Pure pieces (tested without a browser)
# --------------------------------------------------------------------------------------------


def _gui_vector(
    value: Any, labels: tuple[str, ...] | list[str], *, finite: bool = True
) -> NDArray[np.float64]:
    """``value`` as ``len(labels)`` (finite) floats; else a ``ValueError`` naming the fields.

    ``finite=False`` leaves NaN/inf to a caller that names the one offending field.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = np.full(0, np.nan)  # e.g. a string: refused below with the fields' names
    if arr.shape != (len(labels),) or (finite and not np.all(np.isfinite(arr))):
        raise ValueError(f"{', '.join(labels)} must be {len(labels)} finite numbers")
    return arr


def scenario_with(base: Scenario, changes: dict[str, Any]) -> Scenario:
    """``base`` with the viewer's ``changes`` (keys of :data:`APPLY_KEYS`), validated.

    Raises ``ValueError`` (``ScenarioError`` or a refusal from
    :func:`viewer.inertia.inertia_from_principal`) whose message names the field and the rule.
    An attitude edited in the GUI is the body attitude ``q_BN`` (any ``sensor_to_body`` of the
    file was already applied to ``base.q0``). Changing the method drops method-specific options.
    """
    unknown = sorted(set(changes) - set(APPLY_KEYS))
    if unknown:
        raise ValueError(f"unknown setting(s) {', '.join(unknown)}; known: {', '.join(APPLY_KEYS)}")
    fields: dict[str, Any] = {}
    if "principal_moments" in changes or "principal_axes_euler_deg" in changes:
        moments, angles = principal_from_inertia(base.inertia_B)
        if "principal_moments" in changes:
            moments = _gui_vector(changes["principal_moments"], LABELS["moments"], finite=False)
        if "principal_axes_euler_deg" in changes:
            angles = _gui_vector(changes["principal_axes_euler_deg"], LABELS["axes"])
        fields["inertia_B"] = inertia_from_principal(moments, angles)
    if "inertia_B" in changes:
        fields["inertia_B"] = np.asarray(changes["inertia_B"], dtype=float)
    if "rates_deg_s" in changes:
        fields["omega0_B"] = np.radians(_gui_vector(changes["rates_deg_s"], LABELS["rates"]))
    if "omega0_B" in changes:
        fields["omega0_B"] = np.asarray(changes["omega0_B"], dtype=float)
    if "euler_deg" in changes or "euler_sequence" in changes:
        seq = changes.get("euler_sequence", "123")
        if seq not in EULER_SEQUENCES:
            raise ValueError(
                f"{LABELS['euler_sequence']}: unknown Euler sequence {seq!r}; "
                f"valid: {', '.join(EULER_SEQUENCES)}"
            )
        if "euler_deg" in changes:
            angles = _gui_vector(changes["euler_deg"], LABELS["euler"])
        else:  # only the sequence changes: the same attitude, re-expressed
            angles = dcm_to_euler(quat_to_dcm(base.q0), sequence=seq, degrees=True)
        fields["initial_attitude"] = InitialAttitude("euler", tuple(angles), euler_sequence=seq)
    if "q0" in changes:
        q = _gui_vector(changes["q0"], LABELS["quat"])
        norm = float(np.linalg.norm(q))
        if norm < 1e-9:
            raise ValueError("qx, qy, qz, qw: the quaternion is zero and gives no attitude")
        fields["q0"] = q / norm
    if "torque_B" in changes:
        m = _gui_vector(changes["torque_B"], LABELS["torque"])
        fields["torque_B"] = m if np.any(m) else None
    for name in ("method", "duration", "step", "rtol", "atol"):
        if name in changes:
            fields[name] = changes[name]
    if "method" in changes and changes["method"] != base.method and base.options:
        fields["options"] = {}
    return base.replace(**fields) if fields else base


def _tolerance(text: str, label: str) -> float | None:
    """A GUI tolerance text: empty (the method's default) or a positive number."""
    text = text.strip()
    if not text or text.lower() == "default":
        return None
    try:
        value = float(text)
    except ValueError:
        raise ValueError(
            f"{label} must be a number such as 1e-12, or empty for the default"
        ) from None
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{label} must be > 0 (or empty for the method's default); got {text}")
    return value


@dataclass(frozen=True)
class Prepared:
    """A trajectory plus everything the display needs, built in the worker thread."""

    scenario: Scenario
    trajectory: Trajectory
    geometry: DisplayGeometry
    plot_x: NDArray[np.float64]
    plot_ys: dict[str, list[NDArray[np.float64]]]
    compute_s: float
    euler_sequence: str
    unwrap: bool


def plot_data(
    traj: Trajectory,
    *,
    euler_sequence: str = "123",
    unwrap: bool = True,
    max_points: int = PLOT_POINTS,
) -> tuple[NDArray[np.float64], dict[str, list[NDArray[np.float64]]]]:
    """Decimated time axis and y series of every plot of :data:`viewer.plots.PLOTS`."""
    rel = traj.relative_variation()
    full = {
        spec.key: plot_series(
            spec.key,
            t=traj.t,
            omega_B=traj.omega_B,
            h_B=traj.h_B,
            q=traj.q,
            euler_deg=traj.euler(euler_sequence, degrees=True, unwrap=unwrap)
            if spec.key == "euler"
            else traj.q[:, :3],
            rel_T=rel["T"],
            rel_h=rel["h"],
        )
        for spec in PLOTS
    }
    # One shared index set (uPlot aligned mode): per-series budgets keep everyone's extremes.
    all_series = [y for ys in full.values() for y in ys]
    budget = max(2, min(MAX_POINTS, max_points * 4))
    idx = decimate_minmax(traj.t, all_series, max_points=budget)
    if idx.shape[0] > MAX_POINTS:
        idx = idx[np.linspace(0, idx.shape[0] - 1, MAX_POINTS).astype(np.intp)]
    return traj.t[idx], {k: [y[idx] for y in ys] for k, ys in full.items()}


def prepare_display(
    scenario: Scenario, *, euler_sequence: str = "123", unwrap: bool = True
) -> Prepared:
    """Propagate ``scenario`` and build the display data (runs in a worker thread)."""
    start = time.perf_counter()
    traj = propagate_scenario(scenario)
    elapsed = time.perf_counter() - start
    geom = prepare_geometry(traj)
    x, ys = plot_data(traj, euler_sequence=euler_sequence, unwrap=unwrap)
    return Prepared(scenario, traj, geom, x, ys, elapsed, euler_sequence, unwrap)


def format_diagnostics(traj: Trajectory, compute_s: float) -> str:
    """Markdown readout of seed 000's conservation figures and the run's counters."""
    d = traj.diagnostics
    notes = d.get("notes") or []
    lines = [
        f"**Method** {traj.method}, {len(traj)} samples",
        f"- percent variation T: {d.get('percent_variation_T', float('nan')):.3e} %",
        f"- percent variation |h|: {d.get('percent_variation_h', float('nan')):.3e} %",
        f"- max | ‖q‖ − 1 |: {d.get('max_quat_norm_error', float('nan')):.2e}",
        f"- h_N drift: {d.get('h_N_drift', float('nan')):.2e}",
        f"- compute time: {compute_s * 1e3:.1f} ms "
        f"(method {d.get('wall_time_s', 0.0) * 1e3:.1f} ms)",
        f"- steps: {d.get('n_steps', 0)}, RHS evaluations: {d.get('n_fev', 0)}",
    ]
    lines += [f"- note: {n}" for n in notes]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# The session
# --------------------------------------------------------------------------------------------


def _add_plot(gui: Any, spec: PlotSpec) -> Any:
    n = len(spec.labels)
    x = np.array([0.0, 1.0])
    data = (x, *[np.zeros(2) for _ in range(n)], np.zeros(2))
    series = (
        viser.uplot.Series(label="t [s]"),
        *[
            viser.uplot.Series(label=lbl, stroke=COMPONENT_COLORS[i], width=1.5)
            for i, lbl in enumerate(spec.labels)
        ],
        viser.uplot.Series(label="now", stroke=CURSOR_COLOR, width=2, scale=CURSOR_SCALE),
    )
    return gui.add_uplot(
        data=data,
        series=series,
        title=f"{spec.title} — {spec.y_label}",
        scales={
            "x": viser.uplot.Scale(time=False, auto=True),
            "y": viser.uplot.Scale(auto=True),
            CURSOR_SCALE: viser.uplot.Scale(auto=False, range=CURSOR_RANGE),
        },
        legend=viser.uplot.Legend(show=True),
        aspect=1.6,
    )


class Session:
    """One browser tab (see the module docstring and :mod:`viewer.app` for the public API).

    Attributes: ``client`` (viser ``ClientHandle``), ``scenario`` (current valid Scenario),
    ``trajectory`` (its Trajectory, or None before the first), ``generation`` (increments each
    time a new trajectory is shown), ``last_update_latency_s`` (change recorded -> scene update
    sent), ``gui`` (:class:`~viewer.gui.GuiHandles`), ``status_text`` (the current message).
    """

    def __init__(
        self,
        client: Any,
        scenario: Scenario,
        *,
        model: SpacecraftModel,
        executor: Executor | None = None,
        preset: str | None = None,
    ) -> None:
        self.client = client
        self.scenario: Scenario = scenario
        self.trajectory: Trajectory | None = None
        self.generation = 0
        self.last_update_latency_s = float("nan")
        self.status_text = ""
        self.view = "both"
        self.camera_frame = "inertial"
        self.clock = PlaybackClock(t_start=0.0, t_end=float(scenario.duration), speed=5.0)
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
        self._closed = False
        self.pose_updates = 0  # animation frames sent (for the benchmark's rate figure)
        presets = [name for name, _ in list_presets()]
        self._preset = preset
        with client.atomic():
            self.gui: GuiHandles = build_gui(
                client.gui,
                presets=presets,
                methods=list(METHODS),
                preset=preset,
                uplot=_add_plot,
            )
            self.scene = SceneHandles(client.scene, model)
        self._sync_gui_from_scenario(scenario)
        self._wire()
        self._apply_plot_visibility()
        self._set_camera(self.view)
        self._runner: LatestOnlyRunner[Scenario, Prepared] = LatestOnlyRunner(
            self._compute, self._on_result, executor=executor, on_start=self._on_start
        )
        self._runner.submit(scenario)

    # ---- public API ------------------------------------------------------------------------

    def apply(self, **changes: Any) -> None:
        """Programmatic setting change, the same path as a GUI callback (keys: :data:`APPLY_KEYS`).

        Unphysical values are refused: :attr:`status_text` says why, nothing is recomputed and
        the last valid state stays on screen. The GUI controls are updated to the new values.
        """
        if self._record(changes) is not None:
            with self._lock:
                self._sync_gui_from_scenario(self._draft, changes=changes)

    def set_time(self, t: float) -> None:
        """Pause playback and show simulation time ``t`` [s] (clamped to the run)."""
        with self._lock:
            self._set_playing(False)
            self.clock.seek(t)
            self._show_time(force=True)

    def set_view(self, view: str) -> None:
        """Show "spacecraft", "momentum" or "both" and move the camera to frame it."""
        if view not in VIEWS:
            raise ValueError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
        with self._lock:
            self.view = view
            self.gui.view.value = view
            self.scene.set_view(view)
            self._set_camera(view)

    def set_camera_frame(self, frame: str) -> None:
        """Camera frame "inertial", "body" (body looks fixed) or "momentum" (h_N along +z)."""
        if frame not in CAMERA_FRAMES:
            raise ValueError(
                f"camera frame must be one of {', '.join(CAMERA_FRAMES)}; got {frame!r}"
            )
        with self._lock:
            self.camera_frame = frame
            self.gui.camera_frame.value = frame
            self.scene.set_titles(frame)
            self._show_time(force=False)

    def wait_ready(self, timeout: float = 30.0) -> None:
        """Return once the newest settings are computed and the scene and plots show them.

        ``TimeoutError`` after ``timeout`` seconds.
        """
        deadline = time.monotonic() + timeout
        with self._ready:
            while self._shown_seq < self._runner.latest_seq or self._plots_dirty:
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
        """Show or hide one scene element (a key of ``viewer.scene.ELEMENTS``) and its checkbox."""
        if key not in ELEMENTS:
            raise ValueError(f"scene element must be one of {', '.join(ELEMENTS)}; got {key!r}")
        with self._lock:
            self.scene.set_visible(key, bool(visible))
            self._set_quiet(self.gui.display[key], bool(visible))

    def close(self) -> None:
        """Stop computing for this tab (called when the browser disconnects)."""
        self._closed = True
        self._runner.close()
        with self._ready:
            self._ready.notify_all()

    # ---- recording changes -----------------------------------------------------------------

    def _refuse(self, message: str) -> None:
        self.status_text = f"Refused: {message}. The last valid state stays on screen."
        self.gui.status.content = f"⚠️ **{self.status_text}**"
        try:
            self.client.add_notification(
                "Input refused", message, color="red", auto_close_seconds=6.0
            )
        except Exception:  # a closing tab must not break the callback
            log.debug("notification failed", exc_info=True)

    def _record(self, changes: dict[str, Any]) -> int | None:
        """Validate ``changes`` on the newest settings and queue a compute; None if refused."""
        with self._lock:
            if self._closed:
                return None
            try:
                candidate = scenario_with(self._draft, changes)
            except ValueError as exc:
                msg = exc.problems if isinstance(exc, ScenarioError) else [str(exc)]
                self._refuse("; ".join(str(m) for m in msg))
                return None
            self._draft = candidate
            return self._runner.submit(candidate)

    def _record_gui(self, *keys: str) -> None:
        """Read the controls named by ``keys`` and record them (a GUI callback's whole job)."""
        g = self.gui
        changes: dict[str, Any] = {}
        try:
            if "inertia" in keys:
                changes["principal_moments"] = tuple(float(h.value) for h in g.moments)
                changes["principal_axes_euler_deg"] = tuple(float(h.value) for h in g.axes)
            if "rates" in keys:
                changes["rates_deg_s"] = tuple(float(h.value) for h in g.rates)
            if "attitude" in keys:
                if g.attitude_input.value == "Quaternion":
                    changes["q0"] = tuple(float(h.value) for h in g.quat)
                else:
                    changes["euler_deg"] = tuple(float(h.value) for h in g.euler)
                    changes["euler_sequence"] = g.euler_sequence.value
            if "torque" in keys:
                changes["torque_B"] = tuple(float(h.value) for h in g.torque)
            if "integrator" in keys:
                changes["method"] = g.method.value
                changes["rtol"] = _tolerance(g.rtol.value, LABELS["rtol"])
                changes["atol"] = _tolerance(g.atol.value, LABELS["atol"])
                changes["duration"] = float(g.duration.value)
                changes["step"] = float(g.step.value)
        except ValueError as exc:
            with self._lock:
                self._refuse(str(exc))
            return
        self._record(changes)

    def load_scenario(self, scenario: Scenario, *, preset: str | None = None) -> None:
        """Replace the whole scenario (preset or uploaded file) and recompute."""
        with self._lock:
            self._draft = scenario
            self._preset = preset
            self._sync_gui_from_scenario(scenario)
            self._runner.submit(scenario)

    # ---- computing -------------------------------------------------------------------------

    def _compute(self, scenario: Scenario) -> Prepared:
        return prepare_display(
            scenario,
            euler_sequence=self.gui.euler_sequence.value,
            unwrap=bool(self.gui.unwrap.value),
        )

    def _on_start(self, seq: int) -> None:
        self._compute_started = time.perf_counter()

    def _on_result(self, outcome: ComputeOutcome[Scenario, Prepared]) -> None:
        with self._ready:
            self._compute_started = None
            if self._closed:
                return
            try:
                if outcome.error is not None:
                    self._show_error(outcome)
                else:
                    assert outcome.result is not None
                    self._show_prepared(outcome.result)
                    self.last_update_latency_s = time.perf_counter() - outcome.requested_at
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

    def _show_prepared(self, p: Prepared) -> None:
        traj = p.trajectory
        with self.client.atomic():
            self.scenario = p.scenario
            self.trajectory = traj
            self._prepared = p
            self.scene.show_geometry(p.geometry)
            t0, t1 = float(traj.t[0]), float(traj.t[-1])
            self.clock.set_span(t0, t1)
            g = self.gui
            if g.time.max != t1 or g.time.min != t0:
                g.time.min, g.time.max = t0, t1
                g.time.step = max((t1 - t0) / 2000.0, 1e-6)
            self._push_plots()
            self._show_time(force=True)
            g.diagnostics.content = format_diagnostics(traj, p.compute_s)
            g.progress.visible = False
            self.status_text = (
                f"Ready: {p.scenario.name}, {traj.method}, {len(traj)} samples, "
                f"computed in {p.compute_s * 1e3:.0f} ms"
            )
            g.status.content = self.status_text
            self.generation += 1
        self.client.flush()

    # ---- per-frame work (loop thread) ------------------------------------------------------

    def tick(self, now: float) -> None:
        """Advance playback by the wall time since the last tick and send the pose."""
        with self._lock:
            dt = now - self._last_tick
            self._last_tick = now
            if self._closed:
                return
            started = self._compute_started
            if started is not None and now - started > PROGRESS_AFTER_S:
                if not self.gui.progress.visible:
                    self.gui.progress.visible = True
                    self.gui.status.content = "Computing…"
            if self._plots_dirty:
                self._replot()
            if self.trajectory is None:
                return
            if self.clock.playing:
                self.clock.advance(dt)
                if not self.clock.playing:  # reached the end without loop
                    self._set_playing(False)
                self._show_time(force=False)

    def _state_at(self, t: float) -> tuple[NDArray, NDArray, NDArray]:
        traj = self.trajectory
        assert traj is not None
        i, s = sample_position(traj.t, t)
        q = slerp(traj.q[i], traj.q[i + 1], s)
        omega = interpolate_linear(traj.omega_B, i, s)
        h = interpolate_linear(traj.h_B, i, s)
        return q, omega, h

    def _show_time(self, *, force: bool) -> None:
        if self.trajectory is None:
            return
        t = self.clock.t
        q, omega, h = self._state_at(t)
        now = time.perf_counter()
        with self.client.atomic():
            self.scene.show_state(q=q, omega_B=omega, h_B=h, camera_frame=self.camera_frame)
            if force or now - self._last_slider >= SLIDER_INTERVAL_S:
                self._last_slider = now
                self._set_quiet(self.gui.time, float(t))
                self.gui.time_readout.content = (
                    f"t = {t:.2f} s  |ω| = {np.degrees(np.linalg.norm(omega)):.2f} deg/s"
                )
            if force or now - self._last_cursor >= CURSOR_INTERVAL_S:
                self._last_cursor = now
                self._push_plots()
        self.pose_updates += 1

    def _push_plots(self) -> None:
        p = self._prepared
        if p is None:
            return
        t = self.clock.t
        for key, handle in self.gui.plots.items():
            if not handle.visible:
                continue
            handle.data = with_cursor(p.plot_x, p.plot_ys[key], t)

    def _replot(self) -> None:
        """Rebuild plot data after the Euler sequence or unwrap toggle changed."""
        self._plots_dirty = False
        p = self._prepared
        if p is None:
            return
        seq = self.gui.euler_sequence.value
        unwrap = bool(self.gui.unwrap.value)
        x, ys = plot_data(p.trajectory, euler_sequence=seq, unwrap=unwrap)
        self._prepared = Prepared(
            p.scenario, p.trajectory, p.geometry, x, ys, p.compute_s, seq, unwrap
        )
        self._push_plots()
        self._ready.notify_all()

    # ---- GUI plumbing ----------------------------------------------------------------------

    def _set_quiet(self, handle: Any, value: Any) -> None:
        """Set a control's value without it counting as a user change (callbacks ignore it)."""
        handle.value = value

    def _set_playing(self, playing: bool) -> None:
        self.clock.playing = playing
        self.gui.play.label = LABELS["pause"] if playing else LABELS["play"]
        self.gui.play.icon = "player-pause" if playing else "player-play"

    def _set_camera(self, view: str) -> None:
        position, look_at = camera_pose(view)
        try:
            cam = self.client.camera
            cam.up_direction = (0.0, 0.0, 1.0)
            cam.position = position
            cam.look_at = look_at
        except (AssertionError, ValueError):  # camera state not yet reported by the browser
            log.debug("camera not ready", exc_info=True)

    def _apply_plot_visibility(self) -> None:
        for key, box in self.gui.plot_toggles.items():
            self.gui.plots[key].visible = bool(box.value)

    def _sync_gui_from_scenario(self, s: Scenario, changes: dict[str, Any] | None = None) -> None:
        """Show scenario ``s`` in the controls (programmatic sets: callbacks ignore them)."""
        g = self.gui
        moments, angles = principal_from_inertia(s.inertia_B)
        if changes and "principal_moments" in changes:
            moments = np.asarray(changes["principal_moments"], dtype=float)
            angles = np.asarray(changes.get("principal_axes_euler_deg", angles), dtype=float)
        top = float(np.max(moments))
        hi = float(10 ** np.ceil(np.log10(3.0 * top)))
        for h, v in zip(g.moments, moments, strict=True):
            if h.max < v or h.max > 20 * top:
                h.max = hi
                h.step = hi / 10000.0
            self._set_quiet(h, float(v))
        for h, v in zip(g.axes, angles, strict=True):
            self._set_quiet(h, float(np.clip(v, -180.0, 180.0)))
        tensor = np.asarray(s.inertia_B)
        g.tensor_readout.content = "Inertia tensor [kg m^2]:\n\n" + "\n".join(
            f"    [{r[0]:10.4g} {r[1]:10.4g} {r[2]:10.4g}]" for r in tensor
        )
        rates = np.degrees(np.asarray(s.omega0_B))
        lim = float(max(30.0, 2.0 * np.max(np.abs(rates))))
        for h, v in zip(g.rates, rates, strict=True):
            if h.max < abs(v) or h.max != lim:
                h.min, h.max = -lim, lim
            self._set_quiet(h, float(v))
        seq = g.euler_sequence.value
        if (
            s.initial_attitude is not None
            and s.initial_attitude.kind == "euler"
            and (s.initial_attitude.sensor_to_body is None)
        ):
            seq = s.initial_attitude.euler_sequence
            self._set_quiet(g.euler_sequence, seq)
        self._sync_attitude_controls(s, seq)
        note = ""
        if s.initial_attitude is not None and s.initial_attitude.sensor_to_body is not None:
            note = (
                "The file gives the attitude of a sensor frame; "
                "shown here is the body attitude q_BN."
            )
        g.attitude_note.content = note
        torque = np.zeros(3) if s.torque_B is None else np.asarray(s.torque_B)
        for h, v in zip(g.torque, torque, strict=True):
            self._set_quiet(h, float(v))
        self._set_quiet(g.method, s.method)
        self._set_quiet(g.rtol, "" if s.rtol is None else f"{s.rtol:g}")
        self._set_quiet(g.atol, "" if s.atol is None else f"{s.atol:g}")
        self._set_quiet(g.duration, float(s.duration))
        self._set_quiet(g.step, float(s.step))
        if self._preset is not None and self._preset in g.preset.options:
            self._set_quiet(g.preset, self._preset)

    def _sync_attitude_controls(self, s: Scenario, seq: str | None = None) -> None:
        """Both attitude inputs (Euler sliders in ``seq``, quaternion fields) show ``s.q0``.

        Each representation is read back whole by :meth:`_record_gui`, so the hidden one must
        never keep stale values (editing it would silently undo the other's changes).
        """
        g = self.gui
        seq = g.euler_sequence.value if seq is None else seq
        euler = dcm_to_euler(quat_to_dcm(np.asarray(s.q0)), sequence=seq, degrees=True)
        for h, v in zip(g.euler, euler, strict=True):
            self._set_quiet(h, float(v))
        for h, v in zip(g.quat, s.q0, strict=True):
            self._set_quiet(h, float(v))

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
        g.preset.on_update(user(self._on_preset))
        g.upload.on_upload(self._on_upload)
        g.save.on_click(lambda _e: self._download_toml())
        g.toml.on_click(lambda _e: self._download_toml())
        g.csv.on_click(lambda _e: self._download_csv())
        g.screenshot.on_click(lambda _e: self._screenshot())
        g.mesh_inertia.on_click(lambda _e: self._inertia_from_mesh())
        g.play.on_click(lambda _e: self._toggle_play())
        g.speed.on_update(user(lambda: setattr(self.clock, "speed", float(g.speed.value))))
        g.loop.on_update(user(lambda: setattr(self.clock, "loop", bool(g.loop.value))))
        g.time.on_update(user(lambda: self.set_time(float(g.time.value))))
        g.view.on_update(user(lambda: self.set_view(g.view.value)))
        g.camera_frame.on_update(user(lambda: self.set_camera_frame(g.camera_frame.value)))
        for key, box in g.display.items():
            box.on_update(
                user(lambda key=key, box=box: self.scene.set_visible(key, bool(box.value)))
            )
        for box in g.plot_toggles.values():
            box.on_update(user(self._on_plot_toggle))
        g.unwrap.on_update(user(self._mark_plots_dirty))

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
                self._sync_attitude_controls(self._draft)

    def _on_attitude_input(self) -> None:
        quat = self.gui.attitude_input.value == "Quaternion"
        with self._lock:
            self._sync_attitude_controls(self._draft)  # the input shown must hold the newest q0
            for h in self.gui.quat:
                h.visible = quat
            for h in (*self.gui.euler, self.gui.euler_sequence):
                h.visible = not quat

    def _toggle_play(self) -> None:
        with self._lock:
            if not self.clock.playing and self.clock.t >= self.clock.t_end:
                self.clock.seek(self.clock.t_start)
            self._set_playing(not self.clock.playing)
            self._last_tick = time.perf_counter()

    def _on_preset(self) -> None:
        name = self.gui.preset.value
        try:
            scenario = load_scenario(name)
        except ValueError as exc:
            with self._lock:
                self._refuse(str(exc))
            return
        self.load_scenario(scenario, preset=name)

    def _on_upload(self, event: Any) -> None:
        f = event.target.value
        try:
            text = f.content.decode("utf-8")
            scenario = load_scenario_text(text, source=f.name or "<upload>")
        except (UnicodeDecodeError, ValueError) as exc:
            msg = exc.problems if isinstance(exc, ScenarioError) else [str(exc)]
            with self._lock:
                self._refuse(f"cannot load {f.name}: " + "; ".join(msg))
            return
        self.load_scenario(scenario)

    def _inertia_from_mesh(self) -> None:
        mesh = self._model.mesh
        try:
            if mesh is None:
                raise ValueError("no spacecraft mesh is loaded")
            tensor, _mass = mesh_inertia(mesh, mass=float(self.gui.mesh_mass.value))
        except ValueError as exc:
            with self._lock:
                self._refuse(str(exc))
            return
        self.apply(inertia_B=tensor)

    def _download_toml(self) -> None:
        s = self.scenario
        self.client.send_file_download(f"{s.name}.toml", s.to_toml().encode("utf-8"))

    def _download_csv(self) -> None:
        traj = self.trajectory
        if traj is None:
            return
        seq = self.gui.euler_sequence.value
        text = traj.to_csv_text(sequence=seq, unwrap=bool(self.gui.unwrap.value))
        self.client.send_file_download(f"{self.scenario.name}_trajectory.csv", text.encode())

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
        try:
            png = self.screenshot_png()
        except (RuntimeError, TimeoutError) as exc:
            with self._lock:
                self._refuse(f"screenshot failed: {exc}")
            return
        self.client.send_file_download(f"{self.scenario.name}.png", png)
