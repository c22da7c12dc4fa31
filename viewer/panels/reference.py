"""The reference panel of a tab: its toggle, readout, ghost and the two error plots.

The reference itself (which one, its admission against the budgets, its propagation and the
error and conservation series) is :mod:`viewer.compute.reference`, computed in the tab's
compute; this module draws it and records the toggle (Issue 9 section 3).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import viser.uplot
from attitude_lab.propagation.scenarios.scenario import Scenario
from attitude_lab.viewer.compute.budget import COMPUTE_BYTES_PER_SAMPLE
from attitude_lab.viewer.compute.frames import wxyz_of
from attitude_lab.viewer.compute.playback import sample_position, slerp_floats
from attitude_lab.viewer.compute.plots import (
    CURSOR_COLOR,
    CURSOR_SCALE,
    PlotSpec,
    legend_label,
    log_magnitude,
    log_ticks,
    with_cursor,
)
from attitude_lab.viewer.compute.reference import (
    CONSERVATION_PLOT,
    ERROR_PLOT,
    ReferenceResult,
    readout,
    scenario_samples,
)
from attitude_lab.viewer.compute.settings import parse_number
from attitude_lab.viewer.panels.plots import plot_axes, plot_scales
from attitude_lab.viewer.panels.tab_port import TabPort
from numpy.typing import NDArray

if TYPE_CHECKING:
    from attitude_lab.viewer.compute.display import Prepared

__all__ = [
    "GHOST_COLOR",
    "REFERENCE_LABELS",
    "ReferenceController",
    "ReferencePanel",
    "add_reference_panel",
]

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

#: Series colours of the two plots (the Vincenzi lines dashed, in the colour of their series).
_ERROR_COLORS = ("#d62728",)
_CONSERVATION_COLORS = ("#2ca02c", "#1f77b4", "#9467bd", "#2ca02c", "#1f77b4")
_CONSERVATION_DASH = (None, None, None, (6.0, 4.0), (6.0, 4.0))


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


#: Tooltips of the reference controls (viser ``hint``), by label (merged into
#: viewer.panels.hints).
REFERENCE_HINTS: dict[str, str] = {
    REFERENCE_LABELS["toggle"]: (
        "Also compute a reference solution of this scenario (exact when torque-free, else "
        "dop853 at rtol 1e-13) and show its ghost (cyan wireframe), the attitude error [rad] "
        "and the conservation plots (log scale)."
    ),
    REFERENCE_LABELS["frequency"]: (
        "Integration frequency [Hz] of the method 'standard' (options.frequency_hz, default "
        "1000): its coning error falls about tenfold per tenfold frequency (Patera Fig. 6)."
    ),
}


def add_reference_panel(gui: Any) -> ReferencePanel:
    """Add the ``Reference (truth)`` folder to ``gui`` (a client's ``GuiApi``); default off."""
    with gui.add_folder(REFERENCE_LABELS["folder"]):
        toggle = gui.add_checkbox(
            REFERENCE_LABELS["toggle"], False, hint=REFERENCE_HINTS[REFERENCE_LABELS["toggle"]]
        )
        # Patera Fig. 6 live: the "standard" method's coning error against its frequency.
        frequency = gui.add_text(
            REFERENCE_LABELS["frequency"],
            f"{STANDARD_FREQUENCY_HZ:g}",
            hint=REFERENCE_HINTS[REFERENCE_LABELS["frequency"]],
        )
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

    def __init__(
        self, session: TabPort, panel: ReferencePanel | None, scene: Any, model: Any
    ) -> None:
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
        label = REFERENCE_LABELS["frequency"]
        s = self._session
        try:
            f = parse_number(value, label)
            if not (math.isfinite(f) and 0.0 < f <= 1e7):
                raise ValueError(f"{label}: must be > 0 and at most 1e7 Hz; got {f:g}")
            if s.draft.method != "standard":
                raise ValueError(
                    f"{label}: applies to the method 'standard' only (now "
                    f"'{s.draft.method}'); choose Method = standard first"
                )
        except ValueError as exc:
            with s.lock:
                s.refuse_input(str(exc))
                self._show_frequency(s.draft)
            return
        s.record({"frequency_hz": f})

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
        with s.lock:
            self.enabled = bool(on)
            if self.panel is not None and bool(self.panel.toggle.value) != self.enabled:
                self.panel.toggle.value = self.enabled
            p = self._prepared
            if self.enabled and (p is None or getattr(p, "reference", None) is None):
                self._waiting = True
                self._request_compute()
            s.playback.request_redraw()  # the tick shows the ghost, the plots and the readout

    def _request_compute(self) -> None:
        """Recompute the newest settings with the reference (session lock held)."""
        if not self._session.recompute():  # refused: the status line says why
            self._waiting = False

    def extra_bytes(self, scenario: Scenario) -> int:
        """Memory the reference adds to a compute of ``scenario`` [bytes] (0 when off)."""
        return scenario_samples(scenario) * COMPUTE_BYTES_PER_SAMPLE if self.enabled else 0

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
            x_range = (float(r.plot_x[0]), float(r.plot_x[-1]))
            axes = (y_range, ticks, labels, x_range)
            if self._axes_shown.get(spec.key) != axes:
                self._axes_shown[spec.key] = axes
                handle.scales = plot_scales(y_range, x_range)
                handle.axes = plot_axes(ticks, labels)
            legend = _legend(spec, r.plot_x, ys, t, names)
            handle.series = _series_styles(spec, legend, f"now: t = {t:.2f} s")
            handle.data = with_cursor(r.plot_x, shown, t)
