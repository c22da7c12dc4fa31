"""The uPlot objects of a tab's plots: scales, axes, series styles and an empty panel.

The plot data (decimated series, ticks, legend values) are :mod:`viewer.compute.plots` and
:mod:`viewer.compute.display`; this module turns them into viser's uPlot types.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import viser.uplot
from attitude_lab.viewer.compute.display import PlotFrame, Prepared, plot_frame, plot_legend
from attitude_lab.viewer.compute.plots import (
    COMPONENT_COLORS,
    CURSOR_COLOR,
    CURSOR_RANGE,
    CURSOR_SCALE,
    PLOTS,
    PlotSpec,
    axis_size_px,
    with_cursor,
)
from attitude_lab.viewer.panels.readouts import ReadoutController, with_extra_series
from attitude_lab.viewer.server.fastpose import set_prop

__all__ = ["PlotView", "add_plot", "plot_axes", "plot_scales", "plot_series_styles"]


def plot_scales(
    y_range: tuple[float, float], x_range: tuple[float, float] = (0.0, 1.0)
) -> dict[str, viser.uplot.Scale]:
    """uPlot scales: x fixed to the run's ``x_range`` [s], y to ``y_range``, the cursor on its
    own scale.

    The x range is sent, not left to uPlot's auto-ranging: viser's client keeps an automatic x
    scale's bounds relative to the previous data, so a plot that first showed the empty 0-1 s
    placeholder kept that span for a new run until double-clicked. A fixed range still lets the
    user zoom (viser restores the range on a double-click).
    """
    return {
        "x": viser.uplot.Scale(time=False, auto=False, range=x_range),
        "y": viser.uplot.Scale(auto=False, range=y_range),
        CURSOR_SCALE: viser.uplot.Scale(auto=False, range=CURSOR_RANGE),
    }


def plot_axes(ticks: tuple[float, ...], labels: tuple[str, ...]) -> tuple[viser.uplot.Axis, ...]:
    """x axis as uPlot draws it; y axis with our ticks, labels and width (viewer.compute.plots)."""
    return (
        viser.uplot.Axis(),
        viser.uplot.Axis(splits=ticks, values=labels, size=axis_size_px(labels)),
    )


def plot_series_styles(
    legend: Sequence[str], cursor_label: str = "now", *, width: float = 1.5
) -> tuple[viser.uplot.Series, ...]:
    """uPlot series: the time axis, one coloured line per legend label, then the cursor.

    ``width`` [px]: the series' line width (the presenter setting doubles it).
    """
    return (
        viser.uplot.Series(label="t [s]"),
        *[
            viser.uplot.Series(label=lbl, stroke=COMPONENT_COLORS[i], width=width)
            for i, lbl in enumerate(legend)
        ],
        viser.uplot.Series(
            label=cursor_label, stroke=CURSOR_COLOR, width=width + 0.5, scale=CURSOR_SCALE
        ),
    )


def add_plot(gui: Any, spec: PlotSpec) -> Any:
    """Add an empty uPlot panel for ``spec`` to ``gui`` (the ``uplot`` of :func:`build_gui`)."""
    n = len(spec.labels)
    x = np.array([0.0, 1.0])
    data = (x, *[np.zeros(2) for _ in range(n)], np.zeros(2))
    # live=False: the legend shows no "--" hover column; each label carries its value at the
    # playback time instead (plot_legend).
    return gui.add_uplot(
        data=data,
        series=plot_series_styles(spec.labels),
        title=f"{spec.title} — {spec.y_label}",
        scales=plot_scales((-1.0, 1.0)),
        axes=plot_axes((-1.0, 0.0, 1.0), ("-1", "0", "1")),
        legend=viser.uplot.Legend(show=True, live=False),
        aspect=1.6,
    )


class PlotView:
    """The tab's plots as last sent: refreshed with the cursor at the playback time.

    The time-independent part of each plot (:func:`viewer.compute.display.plot_frame`) is
    computed once per trajectory, the axes re-sent only when they change; each refresh sends
    the series styles (their legend carries the values at ``t``) and the data with the cursor.
    """

    def __init__(self) -> None:
        # plot key -> y range, ticks, labels last sent; (Prepared, its plot_frame) computed
        self._axes_shown: dict[str, tuple[Any, ...]] = {}
        self._frames: dict[str, tuple[Prepared, PlotFrame]] = {}

    def push(
        self,
        p: Prepared,
        t: float,
        handles: dict[str, Any],
        readouts: ReadoutController,
        *,
        line_width: float,
    ) -> None:
        """Send every visible plot of ``handles`` (key -> uPlot handle) with the cursor at ``t``."""
        specs = {spec.key: spec for spec in PLOTS}
        for key, handle in handles.items():
            if not handle.visible:
                continue
            spec = specs[key]
            cached = self._frames.get(key)
            if cached is None or cached[0] is not p:  # once per trajectory, not per refresh
                cached = (p, plot_frame(spec, p.plot_ys[key]))
                self._frames[key] = cached
            shown, y_range, ticks, labels = cached[1]
            x, shown, extra = readouts.plot_extras(key, p, p.plot_x, list(shown))
            data = with_cursor(x, shown, t)
            legend = plot_legend(spec, p.plot_x, p.plot_ys[key], t)
            x_range = (float(p.plot_x[0]), float(p.plot_x[-1]))
            axes = (y_range, ticks, labels, x_range)
            if self._axes_shown.get(key) != axes:  # re-sent only when they change
                self._axes_shown[key] = axes
                handle.scales = plot_scales(y_range, x_range)
                handle.axes = plot_axes(ticks, labels)
            styles = plot_series_styles(legend, f"now: t = {t:.2f} s", width=line_width)
            # Fresh values every refresh: sent as they are (viewer.server.fastpose), not re-cast.
            set_prop(handle, "series", with_extra_series(styles, extra))  # flips, gimbal band
            set_prop(handle, "data", data)
