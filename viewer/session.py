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

import contextlib
import io
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
import viser.uplot
from numpy.typing import NDArray

from propagation.conversions import EULER_SEQUENCES, dcm_to_euler, quat_to_dcm
from propagation.limits import CancelToken, PropagationCancelled, check_cancel
from propagation.propagate import METHODS, MethodNotApplicable
from propagation.scenarios import (
    InitialAttitude,
    Scenario,
    ScenarioError,
    list_presets,
    load_scenario_text,
    preset_text,
    propagate_scenario,
)
from propagation.trajectory import Trajectory

from .budget import (
    COMPUTE_BYTES_PER_SAMPLE,
    HELD_BYTES_PER_SAMPLE,
    BudgetExceeded,
    MemoryLedger,
    admit_compute,
    compute_niceness,
    export_bytes,
)
from .export import csv_bytes
from .gui import LABELS, GuiHandles, build_gui
from .inertia import inertia_from_principal, mesh_inertia, principal_from_inertia
from .playback import PlaybackClock, state_at
from .plots import (
    COMPONENT_COLORS,
    CURSOR_COLOR,
    CURSOR_RANGE,
    CURSOR_SCALE,
    MAX_POINTS,
    PLOTS,
    PlotSpec,
    axis_size_px,
    axis_ticks,
    decimate_minmax,
    legend_label,
    log_magnitude,
    log_ticks,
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
    frame_view,
    prepare_geometry,
)
from .security import UPLOAD_MAX_BYTES, RateLimitedLog, bounded_problems
from .worker import ComputeOutcome, LatestOnlyRunner, SingleJob

__all__ = ["APPLY_KEYS", "Prepared", "Session", "prepare_display", "scenario_with"]

log = logging.getLogger(__name__)

#: Points per plot series sent to the browser (<= plots.MAX_POINTS).
PLOT_POINTS = 1000
#: Plot cursor refresh interval while playing [s] (each refresh re-sends the visible plots).
CURSOR_INTERVAL_S = 1.0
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


def _number(value: Any, label: str) -> float:
    """A GUI field's number: a float, or text such as ``12.5``, ``-3``, ``1e-3`` or ``2.5E+4``.

    ``ValueError`` naming the field when the text is not a number (viser's own number boxes
    blank such text silently, and drop the ``e`` of scientific notation).
    """
    if isinstance(value, str):
        text = value.strip().replace("\u2212", "-")  # a typographic minus sign
        try:
            out = float(text)
        except ValueError:
            raise ValueError(
                f"{label}: {value!r} is not a number (write e.g. 12.5, -3 or 1e-3)"
            ) from None
    else:
        out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{label} must be a finite number; got {value!r}")
    return out


def format_number(value: float) -> str:
    """Text shown in a GUI number field: short, exact enough to read back (``1e-12``, ``0.1``)."""
    short = f"{float(value):.10g}"
    return short if float(short) == float(value) else repr(float(value))


def nice_ceil(value: float) -> float:
    """The smallest of 1, 2, 2.5, 5 x 10^k that is >= ``value`` > 0 (a round slider limit)."""
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"value must be a positive finite number; got {value!r}")
    exp = math.floor(math.log10(value))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        limit = m * 10.0**exp
        if limit >= value * (1 - 1e-12):
            return float(f"{limit:.12g}")
    return 10.0 ** (exp + 1)


#: Most rotation [deg] per displayed frame before the animation aliases (spokes turn back).
MAX_DEG_PER_FRAME = 10.0
#: Frames per second the app sends (viewer.app.FRAME_RATE_HZ; not imported: app imports us).
DISPLAY_RATE_HZ = 40.0


def default_speed(omega_max_deg_s: float, *, frame_rate_hz: float = DISPLAY_RATE_HZ) -> float:
    """Playback speed factor so the body turns at most :data:`MAX_DEG_PER_FRAME` per frame.

    The largest round value (1, 2, 5 x 10^k, at most 1) with
    ``speed * omega_max / frame_rate <= MAX_DEG_PER_FRAME``; 1 for a body at rest.
    """
    if not (math.isfinite(omega_max_deg_s) and omega_max_deg_s > 0):
        return 1.0
    cap = MAX_DEG_PER_FRAME * frame_rate_hz / omega_max_deg_s
    if cap >= 1.0:
        return 1.0
    exp = math.floor(math.log10(cap))
    best = 10.0**exp
    for m in (2.0, 5.0):
        if m * 10.0**exp <= cap:
            best = m * 10.0**exp
    return float(f"{best:.12g}")


def degrees_per_frame(
    speed: float, omega_max_deg_s: float, *, frame_rate_hz: float = DISPLAY_RATE_HZ
) -> float:
    """Rotation [deg] of the body between two displayed frames at playback ``speed``."""
    return abs(float(speed)) * float(omega_max_deg_s) / frame_rate_hz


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
    scenario: Scenario,
    *,
    euler_sequence: str = "123",
    unwrap: bool = True,
    cancel: CancelToken | None = None,
) -> Prepared:
    """Propagate ``scenario`` and build the display data (runs in a worker thread).

    ``cancel`` (a token with ``is_set()``) stops the propagation within ~0.1 s and is checked
    between the display stages; a cancelled call raises
    :class:`~propagation.limits.PropagationCancelled`.
    """
    start = time.perf_counter()
    traj = propagate_scenario(scenario, cancel=cancel)
    elapsed = time.perf_counter() - start
    check_cancel(cancel)
    geom = prepare_geometry(traj, prescribed=scenario.kinematics is not None)
    check_cancel(cancel)
    x, ys = plot_data(traj, euler_sequence=euler_sequence, unwrap=unwrap)
    check_cancel(cancel)
    return Prepared(scenario, traj, geom, x, ys, elapsed, euler_sequence, unwrap)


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


def _file_name(scenario: Scenario) -> str:
    """The name a loaded scenario is shown under: its file's name, else its own name."""
    source = getattr(scenario, "source", None)
    if source:
        name = str(source).replace("\\", "/").rsplit("/", 1)[-1]
        if name and not name.startswith("<"):
            return name
    return scenario.name


def format_diagnostics(traj: Trajectory, compute_s: float) -> str:
    """Markdown readout of Vincenzi's conservation figures and the run's counters."""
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
    # live=False: the legend shows no "--" hover column; each label carries its value at the
    # playback time instead (_push_plots).
    return gui.add_uplot(
        data=data,
        series=series,
        title=f"{spec.title} — {spec.y_label}",
        scales=_plot_scales((-1.0, 1.0)),
        axes=_plot_axes((-1.0, 0.0, 1.0), ("-1", "0", "1")),
        legend=viser.uplot.Legend(show=True, live=False),
        aspect=1.6,
    )


def _plot_scales(y_range: tuple[float, float]) -> dict[str, Any]:
    return {
        "x": viser.uplot.Scale(time=False, auto=True),
        "y": viser.uplot.Scale(auto=False, range=y_range),
        CURSOR_SCALE: viser.uplot.Scale(auto=False, range=CURSOR_RANGE),
    }


def _plot_axes(ticks: tuple[float, ...], labels: tuple[str, ...]) -> tuple[Any, ...]:
    """x axis as uPlot draws it; y axis with our ticks, labels and width (viewer.plots)."""
    return (
        viser.uplot.Axis(),
        viser.uplot.Axis(splits=ticks, values=labels, size=axis_size_px(labels)),
    )


def plot_frame(
    spec: PlotSpec, ys: list[NDArray[np.float64]]
) -> tuple[list[NDArray[np.float64]], tuple[float, float], tuple[float, ...], tuple[str, ...]]:
    """The time-independent part of one plot: the series as drawn (log10 of the magnitude for
    a log plot), y range, ticks and tick labels. Computed once per trajectory."""
    shown = [log_magnitude(y) for y in ys] if spec.log else list(ys)
    finite = np.concatenate([y[np.isfinite(y)] for y in shown]) if shown else np.zeros(0)
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (-1.0, 1.0)
    y_range, ticks, labels = log_ticks(lo, hi) if spec.log else axis_ticks(lo, hi)
    return shown, y_range, ticks, labels


def plot_legend(
    spec: PlotSpec, x: NDArray[np.float64], ys: list[NDArray[np.float64]], t: float
) -> tuple[str, ...]:
    """Legend labels: each series' value at playback time ``t`` (clamped to the run)."""
    tc = float(min(max(t, x[0]), x[-1]))
    return tuple(
        legend_label(name, float(np.interp(tc, x, y)))
        for name, y in zip(spec.labels, ys, strict=True)
    )


def plot_view(
    spec: PlotSpec, x: NDArray[np.float64], ys: list[NDArray[np.float64]], t: float
) -> tuple[
    tuple[NDArray[np.float64], ...],
    tuple[float, float],
    tuple[float, ...],
    tuple[str, ...],
    tuple[str, ...],
]:
    """What one plot shows at playback time ``t``: uPlot data (with the cursor), y range, ticks,
    tick labels and legend labels (each series' value at ``t``)."""
    shown, y_range, ticks, labels = plot_frame(spec, ys)
    return with_cursor(x, shown, t), y_range, ticks, labels, plot_legend(spec, x, ys, t)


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
        ledger: MemoryLedger | None = None,
    ) -> None:
        # executor: accepted for compatibility and ignored: each tab computes on its own thread
        # (worker.LatestOnlyRunner), so one tab's computes never wait behind another's.
        del executor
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
        self._framed: tuple[str, str, float] | None = None  # (view, camera frame, aspect)
        self._pinned_aspect: float | None = None  # frame for this aspect, not the canvas
        self._plot_axes_shown: dict[str, tuple] = {}  # plot key -> y range, ticks, labels
        self._plot_frames: dict[str, tuple[Any, Any]] = {}  # plot key -> (Prepared, plot_frame)
        self._closed = False
        self.pose_updates = 0  # animation frames sent (for the benchmark's rate figure)
        self.skipped_ticks = 0  # loop ticks skipped while this tab's lock was busy
        presets = [name for name, _ in list_presets()]
        self._presets = presets
        self._preset = preset
        # What the status calls the scenario: a preset, a file, "edited from ..." after edits.
        self._origin = preset if preset is not None else _file_name(scenario)
        self._edited = False
        self._auto_speed = True  # choose the playback speed when the next trajectory arrives
        self._omega_max_deg_s = 0.0  # largest |omega| of the trajectory shown [deg/s]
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
            self._set_camera(self.view)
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
        """Stop this tab's work (called when the browser disconnects).

        Cancels the running compute and export (their tokens are set: they stop within
        ~0.1 s), returns the tab's memory to the server's budget and lets go of the
        trajectory, so the memory is freed as soon as those threads return.
        """
        self._closed = True
        self._runner.close()
        self._exports.close()
        self._ledger.drop(self._tab)
        with self._ready:
            self._prepared = None
            self.trajectory = None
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

        :class:`~viewer.budget.BudgetExceeded` (a ``ValueError`` naming what to change) if it
        is over the per-compute CPU budget, the per-tab or the server-wide memory budget.
        """
        est = admit_compute(scenario, tab_budget=self._ledger.tab_budget)
        self._ledger.reserve(
            self._tab, "compute", est.samples * COMPUTE_BYTES_PER_SAMPLE, what="this change"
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
            self._show_tensor(candidate)
            return self._runner.submit(candidate)

    def _revert_controls(self) -> None:
        """After a refusal: every control shows the last valid settings again (the message,
        set by ``_refuse``, stays in the status line until the next valid change)."""
        try:
            self._sync_gui_from_scenario(self._draft)
        except Exception:  # a closing tab must not break the callback
            log.debug("reverting the controls failed", exc_info=True)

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
                    changes["q0"] = tuple(
                        _number(h.value, lbl) for h, lbl in zip(g.quat, LABELS["quat"], strict=True)
                    )
                else:
                    changes["euler_deg"] = tuple(float(h.value) for h in g.euler)
                    changes["euler_sequence"] = g.euler_sequence.value
            if "torque" in keys:
                changes["torque_B"] = tuple(
                    _number(h.value, lbl) for h, lbl in zip(g.torque, LABELS["torque"], strict=True)
                )
            if "integrator" in keys:
                changes["method"] = g.method.value
                changes["rtol"] = _tolerance(g.rtol.value, LABELS["rtol"])
                changes["atol"] = _tolerance(g.atol.value, LABELS["atol"])
                changes["duration"] = _number(g.duration.value, LABELS["duration"])
                changes["step"] = _number(g.step.value, LABELS["step"])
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
            self._origin = preset if preset is not None else _file_name(scenario)
            self._edited = False
            self._auto_speed = True
            self._sync_gui_from_scenario(scenario)
            self._runner.submit(scenario)

    # ---- computing -------------------------------------------------------------------------

    def _compute(self, scenario: Scenario, cancel: CancelToken) -> Prepared:
        return prepare_display(
            scenario,
            euler_sequence=self.gui.euler_sequence.value,
            unwrap=bool(self.gui.unwrap.value),
            cancel=cancel,
        )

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
        if outcome.seq >= self._runner.latest_seq and self.trajectory is not None:
            # Nothing newer is queued: the controls go back to what is on screen.
            self._draft = self.scenario
            self._revert_controls()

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
            self._omega_max_deg_s = float(np.degrees(np.max(np.linalg.norm(traj.omega_B, axis=-1))))
            if self._auto_speed:  # a new scenario: a speed that does not alias
                self._auto_speed = False
                speed = default_speed(self._omega_max_deg_s)
                self.clock.speed = speed
                if g.speed.min > speed:
                    g.speed.min = speed
                self._set_quiet(g.speed, speed)
            self._show_tensor(p.scenario)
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
        if self._closed:
            return
        started = self._compute_started
        if started is not None and now - started > PROGRESS_AFTER_S:
            if not self.gui.progress.visible:
                self.gui.progress.visible = True
                self.gui.status.content = "Computing…"
        if self._plots_dirty:
            self._replot()
        self._reframe_if_resized()
        if self.trajectory is None:
            return
        if self.clock.playing:
            self.clock.advance(dt)
            if not self.clock.playing:  # reached the end without loop
                self._set_playing(False)
            self._show_time(force=False)

    def _state_at(self, t: float) -> tuple[Sequence[float], Sequence[float], Sequence[float]]:
        traj = self.trajectory
        assert traj is not None
        return state_at(traj.t, traj.q, traj.omega_B, traj.h_B, t)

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
                    + self._alias_warning()
                )
            if force or now - self._last_cursor >= CURSOR_INTERVAL_S:
                self._last_cursor = now
                self._push_plots()
        self.pose_updates += 1

    def _alias_warning(self) -> str:
        """A warning line when the speed turns the body more than ~10 deg per frame."""
        per_frame = degrees_per_frame(self.clock.speed, self._omega_max_deg_s)
        if per_frame <= MAX_DEG_PER_FRAME * 1.0001:
            return ""
        safe = default_speed(self._omega_max_deg_s)
        return (
            f"\n\n⚠️ Speed {self.clock.speed:g}x turns the body up to {per_frame:.0f} deg per "
            f"frame: the motion you see aliases (it can look slower or reversed). "
            f"Use {safe:g}x or less."
        )

    def _on_speed(self) -> None:
        with self._lock:
            self.clock.speed = float(self.gui.speed.value)
            self._show_time(force=True)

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
            data = with_cursor(p.plot_x, shown, t)
            legend = plot_legend(spec, p.plot_x, p.plot_ys[key], t)
            axes = (y_range, ticks, labels)
            if self._plot_axes_shown.get(key) != axes:  # re-sent only when they change
                self._plot_axes_shown[key] = axes
                handle.scales = _plot_scales(y_range)
                handle.axes = _plot_axes(ticks, labels)
            handle.series = (
                viser.uplot.Series(label="t [s]"),
                *[
                    viser.uplot.Series(label=lbl, stroke=COMPONENT_COLORS[i], width=1.5)
                    for i, lbl in enumerate(legend)
                ],
                viser.uplot.Series(
                    label=f"now: t = {t:.2f} s", stroke=CURSOR_COLOR, width=2, scale=CURSOR_SCALE
                ),
            )
            handle.data = data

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

    def _set_camera(self, view: str, *, aspect: float | None = None) -> None:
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
        framing = frame_view(view, aspect=aspect, fov_deg=fov_deg, camera_frame=self.camera_frame)
        self._framed = (view, self.camera_frame, round(aspect, 3))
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
            self._set_camera(self.view)

    def _reframe_if_resized(self) -> None:
        """The browser's canvas changed shape (window resized, panel docked): frame again."""
        try:
            aspect = round(float(self.client.camera.aspect), 3)
        except (AssertionError, ValueError, AttributeError):
            return
        if self._pinned_aspect is None and (self._framed is None or self._framed[2] != aspect):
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
        g = self.gui
        label = self.scenario_label
        if self._preset is not None and not self._edited:
            options = list(self._presets)
            value = self._preset
        else:
            options = [label, *self._presets]
            value = label
        if tuple(g.preset.options) != tuple(options):
            g.preset.options = options
        self._set_quiet(g.preset, value)

    def _show_tensor(self, s: Scenario) -> None:
        self.gui.tensor_readout.content = "Inertia tensor [kg m^2]:\n\n" + "\n".join(
            f"    [{r[0]:10.4g} {r[1]:10.4g} {r[2]:10.4g}]" for r in np.asarray(s.inertia_B)
        )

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
        self._show_tensor(s)
        rates = np.degrees(np.asarray(s.omega0_B))
        lim = nice_ceil(float(max(30.0, 2.0 * np.max(np.abs(rates)))))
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
            self._set_quiet(h, format_number(v))
        self._set_quiet(g.method, s.method)
        self._set_quiet(g.rtol, "" if s.rtol is None else f"{s.rtol:g}")
        self._set_quiet(g.atol, "" if s.atol is None else f"{s.atol:g}")
        self._set_quiet(g.duration, format_number(s.duration))
        self._set_quiet(g.step, format_number(s.step))
        self._show_scenario_label()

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
            self._set_quiet(h, format_number(v))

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
            mass = _number(self.gui.mesh_mass.value, LABELS["mesh_mass"])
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
                data = csv_bytes(traj, sequence=seq, unwrap=unwrap, cancel=cancel)
                if not cancel.is_set():
                    self.client.send_file_download(name, data, save_immediately=True)
            except PropagationCancelled:
                pass  # the tab closed
            finally:
                self._ledger.release(self._tab, "export")

        self._start_export(job, export_bytes(len(traj)), "this CSV export")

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
