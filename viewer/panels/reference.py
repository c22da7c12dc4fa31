"""Integrators against the truth, live: a reference solution, its ghost and the error plots.

Issue 9 section 3. With the panel's ``Reference solution`` toggle on, the tab's worker also
propagates a reference solution of the same scenario (:func:`reference_spec`):

* torque-free and not prescribed-rate: the closed form (method ``"exact"``, Jacobi elliptic
  functions and Carlson's R_J; Vincenzi sec. 3 gives the motion it reproduces);
* otherwise the compiled ``dop853`` (Dormand-Prince 8(5,3)) at ``rtol = 1e-13``,
  ``atol = 1e-14`` (:data:`REFERENCE_RTOL`, :data:`REFERENCE_ATOL`); a prescribed rate history
  (Patera's kinematics) integrates ``q_dot`` only, which the compiled kernel does not do, so
  there it is scipy's DOP853 at the same tolerances.

The reference counts against the tab's budgets (:mod:`viewer.compute.budget`): the method and its
reference together must fit the per-compute CPU budget and twice the samples the per-tab
memory budget, else the reference alone is refused with a message saying what to change
(:func:`admit_reference`); the change itself is still shown. It runs on a thread of its own
beside the display preparation of the method's run (:func:`start_reference`), and the
worker's cancel token stops it.

What is shown (:class:`ReferenceController`): a ghost of the spacecraft (a translucent cyan
copy of the mesh, sent once, a little larger so it never z-fights the body) posed by the
reference at the playback time in the same frame as the chosen method's spacecraft, so the
attitude error is the visible offset between the two; a log-scale plot of the attitude error
angle ``|rotvec(q ⊗ q_ref^-1)|`` [rad] over time; and a log-scale conservation plot of the
chosen method, ``|T - T0|/T0``, ``||h| - |h0||/|h0|`` and ``|h_N - h_N0|/|h0|``, with
Vincenzi's RK45 figures for the torque-free case (sec. 3: ``percent_variation(T) = 1.72e-8 %``
and ``percent_variation(|h|) = 6.74e-9 %``, drawn as fractions 1.72e-10 and 6.74e-11) as
reference lines. Every change of the method or tolerance recomputes both, so the error plot
shows RK45's error scale with ``rtol`` and the ``"standard"`` method's coning error shrink
with its integration frequency (Patera Fig. 6).

Below about 1e-12 rad over 1000 s the error shown is round-off of both runs, not the method's
truncation error; the readout says so when the chosen integrator is as tight as the reference.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import viser.uplot
from attitude_lab.propagation.core.limits import CancelToken, check_cancel
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.scenarios.scenario import (
    Scenario,
    estimate_scenario_work,
    propagate_scenario,
)
from attitude_lab.viewer.compute.budget import (
    COMPUTE_BUDGET_S,
    COMPUTE_BYTES_PER_SAMPLE,
    TAB_MEMORY_BUDGET,
    BudgetExceeded,
)
from attitude_lab.viewer.compute.frames import wxyz_of
from attitude_lab.viewer.compute.playback import sample_position, slerp_floats
from attitude_lab.viewer.compute.plots import (
    CURSOR_COLOR,
    CURSOR_SCALE,
    MAX_POINTS,
    PlotSpec,
    decimate_minmax,
    legend_label,
    log_magnitude,
    log_ticks,
    with_cursor,
)
from numpy.typing import NDArray

if TYPE_CHECKING:
    from attitude_lab.viewer.compute.display import Prepared

__all__ = [
    "CONSERVATION_PLOT",
    "ERROR_PLOT",
    "GHOST_COLOR",
    "REFERENCE_ATOL",
    "REFERENCE_LABELS",
    "REFERENCE_RTOL",
    "VINCENZI_H_FRACTION",
    "VINCENZI_T_FRACTION",
    "PendingReference",
    "ReferenceController",
    "ReferencePanel",
    "ReferenceResult",
    "ReferenceSpec",
    "add_reference_panel",
    "admit_reference",
    "attitude_error",
    "compute_reference",
    "conservation_series",
    "is_torque_free",
    "reference_scenario",
    "reference_spec",
    "same_as_reference",
    "start_reference",
]

#: Tolerances of the integrator reference (torqued or prescribed-rate scenarios). The rates are
#: ~0.1-1 rad/s and the quaternion components O(1), so ``atol = rtol / 10`` never loosens the
#: relative test.
REFERENCE_RTOL = 1e-13
REFERENCE_ATOL = 1e-14
#: Vincenzi sec. 3 (torque-free case, his RK45): percent variations 1.72e-8 % (T) and
#: 6.74e-9 % (|h|), as fractions for the ``|ΔX|/X0`` plot.
VINCENZI_T_FRACTION = 1.72e-8 / 100.0
VINCENZI_H_FRACTION = 6.74e-9 / 100.0

#: Ghost colour (cyan: no other scene element has this hue), opacity and scale about the body
#: origin (a little larger than the body, so the two surfaces never fight for the same depth).
GHOST_COLOR = (0, 200, 230)
GHOST_OPACITY = 1.0
GHOST_SCALE = 1.04
GHOST_WIREFRAME = True

#: Stable labels of the panel's controls (the browser tests' contract).
REFERENCE_LABELS = {
    "folder": "Reference (truth)",
    "toggle": "Reference solution",
    "frequency": "Standard frequency [Hz]",
}
#: Default integration frequency of method "standard" (propagation.methods.standard) [Hz].
STANDARD_FREQUENCY_HZ = 1000.0

ERROR_PLOT = PlotSpec(
    "reference_error",
    "Attitude error vs reference",
    "angle [rad], log scale",
    ("∠(q, q_ref)",),
    log=True,
)
CONSERVATION_PLOT = PlotSpec(
    "reference_conservation",
    "Conservation vs Vincenzi",
    "|ΔX|/X0 [-], log scale",
    ("|T-T0|/T0", "||h|-|h0||/|h0|", "|h_N-h_N0|/|h0|", "Vincenzi T", "Vincenzi |h|"),
    log=True,
)
#: Series colours of the two plots (the Vincenzi lines dashed, in the colour of their series).
_ERROR_COLORS = ("#d62728",)
_CONSERVATION_COLORS = ("#2ca02c", "#1f77b4", "#9467bd", "#2ca02c", "#1f77b4")
_CONSERVATION_DASH = (None, None, None, (6.0, 4.0), (6.0, 4.0))
#: Points per plot series sent to the browser (viewer.compute.display.PLOT_POINTS, not imported:
#: display imports this module's types).
_PLOT_POINTS = 1000


# ---- which reference -----------------------------------------------------------------------


@dataclass(frozen=True)
class ReferenceSpec:
    """How the reference of a scenario is computed: method, tolerances, options, a label."""

    method: str
    rtol: float | None
    atol: float | None
    options: dict[str, Any]
    label: str


def is_torque_free(scenario: Scenario) -> bool:
    """No torque (``torque_B`` absent or zero), no prescribed rates and no dissipation."""
    torque = scenario.torque_B
    no_torque = torque is None or not bool(np.any(np.asarray(torque)))
    dissipative = bool(getattr(scenario, "dissipation", None))  # a quasi-rigid body (issue 9 s. 4)
    return no_torque and scenario.kinematics is None and not dissipative


def reference_spec(scenario: Scenario, *, integrator: bool = False) -> ReferenceSpec:
    """The reference of ``scenario``: ``"exact"`` when torque-free (and ``integrator`` is
    False), else ``dop853`` at :data:`REFERENCE_RTOL` / :data:`REFERENCE_ATOL` (scipy's DOP853
    for a prescribed rate history). ``integrator=True`` asks for the integrator reference
    whatever the torque (the tests check it against ``"exact"``)."""
    tol = f"rtol {REFERENCE_RTOL:g}, atol {REFERENCE_ATOL:g}"
    if scenario.kinematics is not None:
        return ReferenceSpec(
            "rk45",
            REFERENCE_RTOL,
            REFERENCE_ATOL,
            {"integrator": "DOP853"},
            f"scipy DOP853 on the prescribed rates, {tol}",
        )
    if is_torque_free(scenario) and not integrator:
        return ReferenceSpec(
            "exact", None, None, {}, "exact (torque-free closed form, Jacobi elliptic functions)"
        )
    return ReferenceSpec("dop853", REFERENCE_RTOL, REFERENCE_ATOL, {}, f"dop853 (compiled), {tol}")


def reference_scenario(scenario: Scenario, spec: ReferenceSpec) -> Scenario:
    """``scenario`` with the reference's method, tolerances and options."""
    return scenario.replace(
        method=spec.method, rtol=spec.rtol, atol=spec.atol, options=dict(spec.options)
    )


def same_as_reference(scenario: Scenario, spec: ReferenceSpec) -> bool:
    """The chosen method already is the reference at the reference's tolerances."""
    if scenario.method != spec.method:
        return False
    if spec.method == "exact":  # a closed form: tolerances do not apply
        return not scenario.options
    return (
        scenario.rtol == spec.rtol
        and scenario.atol == spec.atol
        and dict(scenario.options) == dict(spec.options)
    )


def _as_tight(scenario: Scenario, spec: ReferenceSpec) -> bool:
    """The chosen integrator is at least as tight as the integrator reference."""
    if spec.rtol is None or scenario.method not in ("rk45", "dop853", "scipy-rk45"):
        return False
    rtol = 3e-14 if scenario.rtol is None else scenario.rtol  # the compiled kernels' default
    return scenario.kinematics is None and rtol <= spec.rtol


def _samples(scenario: Scenario) -> int:
    return int(math.floor(float(scenario.duration) / float(scenario.step) + 1e-9)) + 1


def _reference_seconds(ref: Scenario) -> float:
    """Estimated CPU seconds of the reference run ``ref``.

    ``propagation.core.limits.estimate_work`` has no model of the compiled ``dop853`` yet; it is
    priced as ``rk45`` at the same tolerances, an over-estimate (dop853 takes fewer, costlier
    steps and less time than rk45 on Vincenzi's cases: ``benchmarks/bench_propagators.py``,
    figures in docs/benchmarks.md).
    """
    try:
        return estimate_scenario_work(ref).seconds
    except ValueError:
        if ref.method != "dop853":
            raise
        return estimate_scenario_work(ref.replace(method="rk45")).seconds


def admit_reference(
    scenario: Scenario,
    spec: ReferenceSpec,
    *,
    budget_s: float = COMPUTE_BUDGET_S,
    tab_budget: int = TAB_MEMORY_BUDGET,
) -> float:
    """Estimated CPU seconds of the reference, or :class:`~viewer.compute.budget.BudgetExceeded`.

    The reference counts against the tab's budget: the method's estimate plus the reference's
    must be within ``budget_s``, and the two runs' samples (each priced at
    :data:`~viewer.compute.budget.COMPUTE_BYTES_PER_SAMPLE`) within ``tab_budget`` bytes.
    """
    try:
        own = estimate_scenario_work(scenario).seconds
        ref = _reference_seconds(reference_scenario(scenario, spec))
    except (ValueError, OverflowError, ZeroDivisionError) as exc:
        raise BudgetExceeded(f"reference solution: cannot estimate its work: {exc}") from None
    total = own + ref
    if not total <= budget_s:  # also NaN
        raise BudgetExceeded(
            f"reference solution refused: this scenario and its reference ({spec.label}) "
            f"would take ~{total:.3g} s of computing together (method ~{own:.3g} s, "
            f"reference ~{ref:.3g} s), above this server's limit of {budget_s:g} s per "
            f"compute; shorten the duration (now {scenario.duration:g} s) or lower the rates, "
            "or switch the reference off"
        )
    needed = 2 * _samples(scenario) * COMPUTE_BYTES_PER_SAMPLE
    if needed > tab_budget:
        raise BudgetExceeded(
            f"reference solution refused: the run and its reference need ~{needed / 2**20:.0f}"
            f" MiB, above this server's limit of {tab_budget / 2**20:.0f} MiB per tab; "
            f"lengthen the output step (now {scenario.step:g} s) or shorten the duration "
            f"(now {scenario.duration:g} s), or switch the reference off"
        )
    return ref


# ---- the series ----------------------------------------------------------------------------


def attitude_error(q: NDArray[np.float64], q_ref: NDArray[np.float64]) -> NDArray[np.float64]:
    """Attitude error angle [rad] ``(...)`` in [0, pi] between ``q`` and ``q_ref`` ``(..., 4)``
    (``q_BN``, scalar last): ``|rotvec(q ⊗ q_ref^-1)|``, insensitive to either sign."""
    return rotation_angle_between(q, q_ref)


def conservation_series(traj: Trajectory) -> list[NDArray[np.float64]]:
    """``[|T - T0|/T0, ||h| - |h0||/|h0|, |h_N - h_N0|/|h0|]``, each ``(N,)`` [-].

    ``T0`` or ``|h0|`` zero (a body at rest): that series is 0. Under a torque the three
    measure the torque's work and impulse, not a conservation error.
    """
    T = np.asarray(traj.T, dtype=float)
    h = np.asarray(traj.h_norm, dtype=float)
    h_N = np.asarray(traj.h_N, dtype=float)
    T0, h0 = float(T[0]), float(h[0])
    rel_T = np.abs(T - T0) / T0 if T0 > 0 else np.zeros_like(T)
    rel_h = np.abs(h - h0) / h0 if h0 > 0 else np.zeros_like(h)
    drift = np.linalg.norm(h_N - h_N[0], axis=-1) / h0 if h0 > 0 else np.zeros_like(h)
    return [rel_T, rel_h, drift]


@dataclass(frozen=True)
class ReferenceResult:
    """The reference of one trajectory (built in the worker thread, never modified after).

    ``t`` (N,) and ``q_ref`` (N, 4) the reference on the run's output times (``None`` when
    refused); ``error`` (N,) the attitude error [rad]; ``plot_x`` (M,) the decimated times of
    both plots, ``error_ys`` / ``conservation_ys`` their series (the raw values; the plots
    draw their log10); ``refused`` the refusal message or ""; ``note`` what the readout says.
    """

    spec: ReferenceSpec
    t: NDArray[np.float64]
    q_ref: NDArray[np.float64] | None
    error: NDArray[np.float64] | None
    plot_x: NDArray[np.float64]
    error_ys: list[NDArray[np.float64]]
    conservation_ys: list[NDArray[np.float64]]
    compute_s: float
    method_s: float
    refused: str = ""
    note: str = ""
    torque_free: bool = True


class _EitherSet:
    """A cancel token set when either of two is (the tab's, or our own abort)."""

    def __init__(self, a: CancelToken | None, b: threading.Event) -> None:
        self._a, self._b = a, b

    def is_set(self) -> bool:
        return self._b.is_set() or (self._a is not None and self._a.is_set())


class PendingReference:
    """A reference propagation running on a thread of its own (:func:`start_reference`), so it
    overlaps the display preparation of the method's run (scene geometry, plot series) instead
    of adding to it. :meth:`join` waits for it; :meth:`abort` stops it (within ~0.1 s)."""

    def __init__(self, scenario: Scenario, spec: ReferenceSpec, cancel: CancelToken | None) -> None:
        self.spec = spec
        self.trajectory: Trajectory | None = None
        self.error: BaseException | None = None
        self.seconds = 0.0
        self._abort = threading.Event()
        self._token = _EitherSet(cancel, self._abort)
        self._scenario = reference_scenario(scenario, spec)
        self._thread = threading.Thread(target=self._run, name="reference", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        start = time.perf_counter()
        try:
            self.trajectory = propagate_scenario(self._scenario, cancel=self._token)
        except BaseException as exc:  # handed to the joining thread
            self.error = exc
        self.seconds = time.perf_counter() - start

    def abort(self) -> None:
        self._abort.set()

    def join(self) -> Trajectory:
        """The reference trajectory, or what its propagation raised."""
        self._thread.join()
        if self.error is not None:
            raise self.error
        assert self.trajectory is not None
        return self.trajectory


def start_reference(
    scenario: Scenario,
    *,
    cancel: CancelToken | None = None,
    budget_s: float = COMPUTE_BUDGET_S,
    tab_budget: int = TAB_MEMORY_BUDGET,
) -> PendingReference | None:
    """Start the reference of ``scenario`` on its own thread; ``None`` when there is nothing
    to run (the method is the reference) or it is over the budgets (:func:`compute_reference`
    then says why)."""
    spec = reference_spec(scenario)
    if same_as_reference(scenario, spec):
        return None
    try:
        admit_reference(scenario, spec, budget_s=budget_s, tab_budget=tab_budget)
    except ValueError:
        return None
    return PendingReference(scenario, spec, cancel)


def compute_reference(
    scenario: Scenario,
    traj: Trajectory,
    *,
    pending: PendingReference | None = None,
    cancel: CancelToken | None = None,
    budget_s: float = COMPUTE_BUDGET_S,
    tab_budget: int = TAB_MEMORY_BUDGET,
    max_points: int = _PLOT_POINTS,
    method_s: float = float("nan"),
) -> ReferenceResult:
    """The reference of ``traj`` (the run of ``scenario``) and the plot series (worker thread).

    A reference over the budgets (:func:`admit_reference`) or one that fails (a work limit, a
    method that cannot do the scenario) gives a result with ``refused`` set and no error
    series; a set ``cancel`` raises :class:`~propagation.core.limits.PropagationCancelled`.
    ``pending``: the reference :func:`start_reference` already started for this scenario.
    """
    spec = reference_spec(scenario)
    torque_free = is_torque_free(scenario)
    conservation = conservation_series(traj)
    n = len(traj)
    refused, note = "", ""
    q_ref: NDArray[np.float64] | None = None
    error: NDArray[np.float64] | None = None
    start = time.perf_counter()
    if same_as_reference(scenario, spec):
        q_ref = np.asarray(traj.q)
        error = np.zeros(n)
        note = (
            f"The chosen method is the reference ({spec.label}): the error is 0 by "
            "construction. Pick another method or tolerance to compare it with the truth."
        )
    else:
        try:
            if pending is not None:
                ref = pending.join()
                start -= pending.seconds  # its time, not only the wait for it
            else:
                admit_reference(scenario, spec, budget_s=budget_s, tab_budget=tab_budget)
                ref = propagate_scenario(reference_scenario(scenario, spec), cancel=cancel)
        except ValueError as exc:  # BudgetExceeded, a work limit, a method that cannot run it
            refused = str(exc)
            if not refused.startswith("reference solution"):
                refused = f"reference solution ({spec.label}) failed: {refused}"
        else:
            check_cancel(cancel)
            q_ref = np.asarray(ref.q)
            error = attitude_error(np.asarray(traj.q), q_ref)
            if _as_tight(scenario, spec):
                note = (
                    "The chosen tolerance is as tight as the reference's: the error shown is "
                    "round-off of both runs (~1e-12 rad over 1000 s), not the method's own."
                )
            elif scenario.kinematics is not None and scenario.method in ("slewing", "exact"):
                note = (
                    "On prescribed rates the chosen method is a closed form, exact to "
                    "round-off: the error shown is the reference integrator's own."
                )
    compute_s = time.perf_counter() - start
    check_cancel(cancel)
    drawn = conservation if error is None else [error, *conservation]
    idx = decimate_minmax(drawn[0], drawn, max_points=max(2, min(MAX_POINTS, max_points * 4)))
    if idx.shape[0] > MAX_POINTS:
        idx = idx[np.linspace(0, idx.shape[0] - 1, MAX_POINTS).astype(np.intp)]
    ones = np.ones(idx.shape[0])
    return ReferenceResult(
        spec=spec,
        t=np.asarray(traj.t),
        q_ref=q_ref,
        error=error,
        plot_x=np.asarray(traj.t)[idx],
        error_ys=[] if error is None else [error[idx]],
        conservation_ys=[
            *(y[idx] for y in conservation),
            VINCENZI_T_FRACTION * ones,
            VINCENZI_H_FRACTION * ones,
        ],
        compute_s=compute_s,
        method_s=method_s,
        refused=refused,
        note=note,
        torque_free=torque_free,
    )


def readout(result: ReferenceResult | None, *, enabled: bool, computing: bool = False) -> str:
    """Markdown of the reference readout."""
    if not enabled:
        return (
            "Off. Switch on to compare the chosen method with a reference solution of the "
            "same scenario: the exact solution when torque-free, else dop853 at rtol 1e-13."
        )
    if result is None or computing:
        return "Computing the reference solution…"
    if result.refused:
        return f"⚠️ **{result.refused}**"
    lines = [f"**Reference**: {result.spec.label}"]
    if result.error is not None and result.error.size:
        k = int(np.argmax(result.error))
        lines.append(
            f"- attitude error: max {result.error[k]:.2e} rad at t = {result.t[k]:.1f} s, "
            f"final {result.error[-1]:.2e} rad"
        )
    if math.isfinite(result.method_s) and result.method_s > 0:
        lines.append(
            f"- reference {result.compute_s * 1e3:.1f} ms, "
            f"{result.compute_s / result.method_s:.2g}x the method's {result.method_s * 1e3:.1f} ms"
        )
    else:
        lines.append(f"- reference {result.compute_s * 1e3:.1f} ms")
    lines.append("- ghost (cyan): the spacecraft posed by the reference")
    if not result.torque_free:
        lines.append("- torqued: T, |h| and h_N change by the torque, not by error")
    if result.note:
        lines.append(f"- {result.note}")
    return "\n".join(lines)


# ---- the panel -----------------------------------------------------------------------------


@dataclass
class ReferencePanel:
    """Handles of the reference folder: toggle, readout and the two plots."""

    toggle: Any
    frequency: Any
    readout: Any
    error_plot: Any
    conservation_plot: Any


def _series_styles(
    spec: PlotSpec, legend: Sequence[str], cursor_label: str
) -> tuple[viser.uplot.Series, ...]:
    colors = _ERROR_COLORS if spec is ERROR_PLOT else _CONSERVATION_COLORS
    dashes: Sequence[tuple[float, ...] | None] = (
        (None,) if spec is ERROR_PLOT else _CONSERVATION_DASH
    )
    styles = [viser.uplot.Series(label="t [s]")]
    for i, lbl in enumerate(legend):
        dash = dashes[i]
        if dash is None:
            styles.append(viser.uplot.Series(label=lbl, stroke=colors[i], width=1.5))
        else:
            styles.append(viser.uplot.Series(label=lbl, stroke=colors[i], width=1.0, dash=dash))
    styles.append(
        viser.uplot.Series(label=cursor_label, stroke=CURSOR_COLOR, width=2, scale=CURSOR_SCALE)
    )
    return tuple(styles)


def _add_plot(gui: Any, spec: PlotSpec) -> Any:
    from attitude_lab.viewer.compute.display import plot_axes, plot_scales

    n = len(spec.labels)
    x = np.array([0.0, 1.0])
    return gui.add_uplot(
        data=(x, *[np.zeros(2) for _ in range(n)], np.zeros(2)),
        series=_series_styles(spec, spec.labels, "now"),
        title=f"{spec.title} — {spec.y_label}",
        scales=plot_scales((-1.0, 1.0)),
        axes=plot_axes((-1.0, 0.0, 1.0), ("-1", "0", "1")),
        legend=viser.uplot.Legend(show=True, live=False),
        aspect=1.6,
        visible=False,
    )


def add_reference_panel(gui: Any) -> ReferencePanel:
    """Add the ``Reference (truth)`` folder to ``gui`` (a client's ``GuiApi``); default off."""
    from attitude_lab.viewer.panels.hints import (
        register_hints,  # here: viewer.panels.hints imports viewer.panels.gui, which imports us
    )

    register_hints(
        {
            REFERENCE_LABELS["toggle"]: "Also compute a reference solution of this scenario "
            "(exact when torque-free, else dop853 at rtol 1e-13) and show its ghost (cyan "
            "wireframe), the attitude error [rad] and the conservation plots (log scale).",
            REFERENCE_LABELS["frequency"]: "Integration frequency [Hz] of the method "
            "'standard' (options.frequency_hz, default 1000): its coning error falls about "
            "tenfold per tenfold frequency (Patera Fig. 6).",
        }
    )
    with gui.add_folder(REFERENCE_LABELS["folder"]):
        toggle = gui.add_checkbox(REFERENCE_LABELS["toggle"], False)
        # Patera Fig. 6 live: the "standard" method's coning error against its frequency.
        frequency = gui.add_text(REFERENCE_LABELS["frequency"], f"{STANDARD_FREQUENCY_HZ:g}")
        text = gui.add_markdown(readout(None, enabled=False))
        error_plot = _add_plot(gui, ERROR_PLOT)
        conservation_plot = _add_plot(gui, CONSERVATION_PLOT)
    return ReferencePanel(toggle, frequency, text, error_plot, conservation_plot)


# ---- the session's part --------------------------------------------------------------------


def _legend(
    spec: PlotSpec,
    x: NDArray[np.float64],
    ys: list[NDArray[np.float64]],
    t: float,
    labels: Sequence[str],
) -> tuple[str, ...]:
    tc = float(min(max(t, x[0]), x[-1]))
    return tuple(
        legend_label(name, float(np.interp(tc, x, y))) for name, y in zip(labels, ys, strict=True)
    )


class ReferenceController:
    """The reference of one tab: created by the :class:`~viewer.tab.session.Session`, which calls
    :meth:`extend` from its worker, :meth:`show_prepared` on delivery, :meth:`show_time` per
    frame and :meth:`push_plots` with its plots (all with the session's lock held, except
    :meth:`extend`). Callbacks only record the toggle; the loop's tick shows it."""

    def __init__(self, session: Any, panel: ReferencePanel | None, scene: Any, model: Any) -> None:
        self._session = session
        self.panel = panel
        self.enabled = False
        self._prepared: Prepared | None = None
        self._waiting = False  # toggled on, the reference not yet computed
        self._shown_visible: tuple[bool, bool] | None = None  # (ghost, plots) last sent
        self._last_wxyz: tuple[float, float, float, float] | None = None
        self._frames: dict[str, tuple[ReferenceResult, Any]] = {}
        self._axes_shown: dict[str, tuple[Any, ...]] = {}
        mesh = getattr(model, "mesh", None)
        self.ghost: Any = None
        if mesh is not None and scene is not None:
            # Heavy geometry once: afterwards only wxyz and visibility travel.
            self.ghost = scene.add_mesh_simple(
                "/sc/ghost",
                np.asarray(mesh.vertices, dtype=np.float32),
                np.asarray(mesh.faces, dtype=np.uint32),
                color=GHOST_COLOR,
                opacity=GHOST_OPACITY,
                wireframe=GHOST_WIREFRAME,
                scale=GHOST_SCALE,
                side="double",
                cast_shadow=False,
                receive_shadow=False,
                visible=False,
            )

    # -- callbacks (record only) --

    def wire(self) -> None:
        if self.panel is None:
            return
        toggle = self.panel.toggle

        def on_toggle(event: Any) -> None:
            if event.client is None:  # our own programmatic set
                return
            self.set_enabled(bool(toggle.value))

        toggle.on_update(on_toggle)
        frequency = self.panel.frequency

        def on_frequency(event: Any) -> None:
            if event.client is None:
                return
            self.set_frequency(frequency.value)

        frequency.on_update(on_frequency)

    def set_frequency(self, value: Any) -> None:
        """Record a new integration frequency of method ``"standard"`` (the field's callback).

        Refused with a message naming the field: not a number, not in (0, 1e7] Hz, or another
        method chosen (the option belongs to ``"standard"``).
        """
        from attitude_lab.viewer.compute.settings import parse_number

        label = REFERENCE_LABELS["frequency"]
        s = self._session
        try:
            f = parse_number(value, label)
            if not (math.isfinite(f) and 0.0 < f <= 1e7):
                raise ValueError(f"{label}: must be > 0 and at most 1e7 Hz; got {f:g}")
            if s._draft.method != "standard":
                raise ValueError(
                    f"{label}: applies to the method 'standard' only (now "
                    f"'{s._draft.method}'); choose Method = standard first"
                )
        except ValueError as exc:
            with s._lock:
                s._refuse(str(exc))
                self._show_frequency(s._draft)
            return
        s._record({"frequency_hz": f})

    def _show_frequency(self, scenario: Scenario) -> None:
        if self.panel is None:
            return
        f = scenario.options.get("frequency_hz", STANDARD_FREQUENCY_HZ)
        shown = f"{float(f):g}"
        if self.panel.frequency.value != shown:
            self.panel.frequency.value = shown

    def set_enabled(self, on: bool) -> None:
        """Switch the reference on or off (the toggle's callback; also for scripts)."""
        s = self._session
        with s._lock:
            self.enabled = bool(on)
            if self.panel is not None and bool(self.panel.toggle.value) != self.enabled:
                self.panel.toggle.value = self.enabled
            p = self._prepared
            if self.enabled and (p is None or getattr(p, "reference", None) is None):
                self._waiting = True
                self._request_compute()
            s._want_time = True  # the tick shows the ghost, the plots and the readout

    def _request_compute(self) -> None:
        """Recompute the newest settings with the reference (session lock held)."""
        s = self._session
        draft = s._draft
        try:
            s._admit(draft)
        except ValueError as exc:
            self._waiting = False
            s._refuse(str(exc))
            return
        s._runner.submit(draft)

    def extra_bytes(self, scenario: Scenario) -> int:
        """Memory the reference adds to a compute of ``scenario`` [bytes] (0 when off)."""
        return _samples(scenario) * COMPUTE_BYTES_PER_SAMPLE if self.enabled else 0

    # -- loop thread (session lock held) --

    def show_prepared(self, p: Prepared) -> None:
        self._prepared = p
        self._show_frequency(p.scenario)
        self._waiting = self.enabled and getattr(p, "reference", None) is None
        if self._waiting:  # switched on while this compute ran without it
            self._request_compute()
        self._shown_visible = None
        self._last_wxyz = None
        self._show_readout()

    def _result(self) -> ReferenceResult | None:
        p = self._prepared
        return None if p is None else getattr(p, "reference", None)

    def _show_readout(self) -> None:
        if self.panel is not None:
            self.panel.readout.content = readout(
                self._result(), enabled=self.enabled, computing=self._waiting
            )

    def show_time(self, t: float) -> None:
        """Pose the ghost at simulation time ``t`` (only ``wxyz`` per frame) and show or hide
        the ghost and the plots when the toggle changed."""
        r = self._result()
        ghost_on = self.enabled and r is not None and r.q_ref is not None
        plots_on = self.enabled
        if self._shown_visible != (ghost_on, plots_on):
            self._shown_visible = (ghost_on, plots_on)
            if self.ghost is not None:
                self.ghost.visible = ghost_on
            if self.panel is not None:
                self.panel.error_plot.visible = plots_on and r is not None and bool(r.error_ys)
                self.panel.conservation_plot.visible = plots_on and r is not None
            self._show_readout()
            self._axes_shown.clear()
            self.push_plots(t)
        if not ghost_on or self.ghost is None or r is None or r.q_ref is None:
            return
        i, s = sample_position(r.t, t)
        wxyz = wxyz_of(slerp_floats(r.q_ref[i].tolist(), r.q_ref[i + 1].tolist(), s))
        if wxyz != self._last_wxyz:
            self._last_wxyz = wxyz
            self.ghost.wxyz = wxyz

    def push_plots(self, t: float) -> None:
        """Send the two plots with the cursor at ``t`` (the session's plot refresh)."""
        from attitude_lab.viewer.compute.display import plot_axes, plot_scales

        r = self._result()
        if not self.enabled or r is None or self.panel is None:
            return
        torque_note = "" if r.torque_free else " (torque)"
        for spec, handle, ys in (
            (ERROR_PLOT, self.panel.error_plot, r.error_ys),
            (CONSERVATION_PLOT, self.panel.conservation_plot, r.conservation_ys),
        ):
            if not ys or not handle.visible:
                continue
            cached = self._frames.get(spec.key)
            if cached is None or cached[0] is not r:  # once per result, not per refresh
                shown = [log_magnitude(y) for y in ys]
                # The axis spans the data (the Vincenzi lines included) to whole decades.
                finite = np.concatenate([y[np.isfinite(y)] for y in shown])
                cached = (r, (shown, *log_ticks(float(finite.min()), float(finite.max()))))
                self._frames[spec.key] = cached
            shown, y_range, ticks, labels = cached[1]
            names = list(spec.labels)
            if spec is CONSERVATION_PLOT and not r.torque_free:
                names = [n + torque_note if i < 3 else n for i, n in enumerate(names)]
            axes = (y_range, ticks, labels)
            if self._axes_shown.get(spec.key) != axes:
                self._axes_shown[spec.key] = axes
                handle.scales = plot_scales(y_range)
                handle.axes = plot_axes(ticks, labels)
            legend = _legend(spec, r.plot_x, ys, t, names)
            handle.series = _series_styles(spec, legend, f"now: t = {t:.2f} s")
            handle.data = with_cursor(r.plot_x, shown, t)
