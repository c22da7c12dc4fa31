"""Display preparation: a trajectory turned into what the scene, the plots and the readouts show.

:func:`prepare_display` runs in a tab's compute (a worker process of
:class:`viewer.compute.pool.ComputePool`, or the tab's compute thread without one: propagation,
scene geometry, decimated plot series) and returns a :class:`Prepared` (picklable); the
functions below it build the uPlot objects and the readout texts from it. Nothing here holds
session state: :mod:`viewer.tab.session` calls these from its result delivery and the app's loop,
the only places that write to the scene.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
from attitude_lab.propagation.core.limits import CancelToken, WorkEstimate, check_cancel
from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.scenarios.scenario import Scenario, propagate_scenario
from attitude_lab.viewer.compute.geometry import DisplayGeometry, prepare_geometry
from attitude_lab.viewer.compute.plots import (
    MAX_POINTS,
    PLOT_POINTS,
    PLOTS,
    PlotSpec,
    axis_ticks,
    decimate_minmax,
    legend_label,
    log_magnitude,
    log_ticks,
    plot_series,
    with_cursor,
)
from attitude_lab.viewer.compute.poinsot import PoinsotDisplay, prepare_poinsot
from attitude_lab.viewer.compute.readouts import PhysicsData, compute_physics
from attitude_lab.viewer.compute.reference import ReferenceResult
from attitude_lab.viewer.compute.text import Markdown, md
from numpy.typing import NDArray

__all__ = [
    "DISPLAY_RATE_HZ",
    "MAX_DEG_PER_FRAME",
    "PlotFrame",
    "Prepared",
    "alias_warning",
    "default_speed",
    "degrees_per_frame",
    "format_diagnostics",
    "plot_data",
    "plot_frame",
    "plot_legend",
    "plot_view",
    "prepare_display",
    "with_plots",
]

#: Most rotation [deg] per displayed frame before the animation aliases (spokes turn back).
MAX_DEG_PER_FRAME = 10.0
#: Frames per second the app sends (viewer.app.FRAME_RATE_HZ; not imported: app imports us).
DISPLAY_RATE_HZ = 40.0

#: One plot's time-independent part: series as drawn, y range, ticks, tick labels.
PlotFrame = tuple[
    list[NDArray[np.float64]], tuple[float, float], tuple[float, ...], tuple[str, ...]
]


@dataclass(frozen=True)
class Prepared:
    """A trajectory plus everything the display needs, built in the tab's compute."""

    scenario: Scenario
    trajectory: Trajectory
    geometry: DisplayGeometry
    plot_x: NDArray[np.float64]
    plot_ys: dict[str, list[NDArray[np.float64]]]
    compute_s: float
    euler_sequence: str
    unwrap: bool
    #: Physics readout figures (viewer.compute.readouts), computed once per trajectory here.
    readouts: PhysicsData | None = None
    #: Reference solution and error/conservation series (viewer.compute.reference), when on.
    reference: ReferenceResult | None = None
    #: Poinsot's construction scaled for the scene (viewer.compute.poinsot; None: body at rest,
    #: or not built because the tab does not show the view).
    poinsot: PoinsotDisplay | None = None


def plot_data(
    traj: Trajectory,
    *,
    euler_sequence: str = "123",
    unwrap: bool = True,
    max_points: int = PLOT_POINTS,
) -> tuple[NDArray[np.float64], dict[str, list[NDArray[np.float64]]]]:
    """Decimated time axis ``(M,)`` and the ``(M,)`` y series of every plot of
    :data:`viewer.compute.plots.PLOTS`."""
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
    poinsot: bool = True,
    estimate: WorkEstimate | None = None,
) -> Prepared:
    """Propagate ``scenario`` and build the display data (runs in the tab's compute).

    ``cancel`` (a token with ``is_set()``) stops the propagation within ~0.1 s and is checked
    between the display stages; a cancelled call raises
    :class:`~propagation.core.limits.PropagationCancelled`. ``poinsot``: also build the Poinsot
    view's data (:attr:`Prepared.poinsot`; a tab not showing that view passes False and the
    view builds it when it is picked). ``estimate``: the work estimate computed where the
    change was admitted, handed to the propagation.
    """
    start = time.perf_counter()
    traj = propagate_scenario(scenario, cancel=cancel, estimate=estimate)
    elapsed = time.perf_counter() - start
    check_cancel(cancel)
    geom = prepare_geometry(traj, prescribed=scenario.kinematics is not None)
    check_cancel(cancel)
    x, ys = plot_data(traj, euler_sequence=euler_sequence, unwrap=unwrap)
    check_cancel(cancel)
    physics = compute_physics(traj, cancel=cancel)
    # From <= 2000 samples, a fraction of the propagation (bench_poinsot_view.py,
    # docs/benchmarks.md): only when the view is shown.
    construction = (
        prepare_poinsot(traj, prescribed=scenario.kinematics is not None, cancel=cancel)
        if poinsot
        else None
    )
    return Prepared(
        scenario,
        traj,
        geom,
        x,
        ys,
        elapsed,
        euler_sequence,
        unwrap,
        readouts=physics,
        poinsot=construction,
    )


def with_plots(p: Prepared, *, euler_sequence: str, unwrap: bool) -> Prepared:
    """``p`` with its plot series rebuilt for another Euler sequence or unwrap choice."""
    x, ys = plot_data(p.trajectory, euler_sequence=euler_sequence, unwrap=unwrap)
    # replace() keeps every other field (the readouts and any later optional ones).
    return dataclasses.replace(
        p, plot_x=x, plot_ys=ys, euler_sequence=euler_sequence, unwrap=unwrap
    )


def format_diagnostics(traj: Trajectory, compute_s: float) -> Markdown:
    """Markdown readout of Vincenzi's conservation figures and the run's counters."""
    d = traj.diagnostics
    notes = d.get("notes") or []
    lines = [
        md("**Method** {method}, {n} samples", method=traj.method, n=len(traj)),
        f"- percent variation T: {d.get('percent_variation_T', float('nan')):.3e} %",
        f"- percent variation |h|: {d.get('percent_variation_h', float('nan')):.3e} %",
        f"- max | ‖q‖ − 1 |: {d.get('max_quat_norm_error', float('nan')):.2e}",
        f"- h_N drift: {d.get('h_N_drift', float('nan')):.2e}",
        f"- compute time: {compute_s * 1e3:.1f} ms "
        f"(method {d.get('wall_time_s', 0.0) * 1e3:.1f} ms)",
        f"- steps: {d.get('n_steps', 0)}, RHS evaluations: {d.get('n_fev', 0)}",
    ]
    # A note can quote the scenario (a rate profile's description): escaped.
    lines += [md("- note: {note}", note=n) for n in notes]
    return Markdown("\n".join(lines))


# ---- playback speed ----------------------------------------------------------------------------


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


def alias_warning(speed: float, omega_max_deg_s: float) -> str:
    """A warning paragraph when ``speed`` turns the body more than ~10 deg per frame, else ""."""
    per_frame = degrees_per_frame(speed, omega_max_deg_s)
    if per_frame <= MAX_DEG_PER_FRAME * 1.0001:
        return ""
    safe = default_speed(omega_max_deg_s)
    return (
        f"\n\n⚠️ Speed {speed:g}x turns the body up to {per_frame:.0f} deg per "
        f"frame: the motion you see aliases (it can look slower or reversed). "
        f"Use {safe:g}x or less."
    )


# ---- plot frames ------------------------------------------------------------------------------


def plot_frame(spec: PlotSpec, ys: list[NDArray[np.float64]]) -> PlotFrame:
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
