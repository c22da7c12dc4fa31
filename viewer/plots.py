"""Time-series plots of a trajectory for viser's uPlot panels: decimation and playback cursor.

A 2000-second run at a 0.1 s step has 20 001 samples, far more than a 300-pixel-wide panel can
show, and every cursor move re-sends the plot. :func:`decimate_minmax` keeps, per time bucket,
the first, last, smallest and largest sample of every series, so peaks and the envelope of fast
oscillations survive. :func:`with_cursor` adds the vertical line at the playback time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "MAX_POINTS",
    "PLOTS",
    "PlotSpec",
    "decimate_minmax",
    "plot_series",
    "with_cursor",
]

#: Upper bound on points per series sent to the browser (the brief's 2000).
MAX_POINTS = 2000

#: Colours of the x, y, z (and w) components; also used for the scene arrows.
COMPONENT_COLORS = ("#d62728", "#2ca02c", "#1f77b4", "#7f7f7f")
CURSOR_COLOR = "#ff9900"
#: uPlot scale key of the cursor series, ranged so only its spike at t is visible.
CURSOR_SCALE = "cursor"
CURSOR_RANGE = (0.25, 1.0)


def decimate_minmax(
    x: NDArray[np.float64], ys: Sequence[NDArray[np.float64]], max_points: int = MAX_POINTS
) -> NDArray[np.intp]:
    """Sorted sample indices ``(M,)``, ``M <= max(max_points, 2)``, keeping every series' extremes.

    ``x`` ``(N,)`` increasing; ``ys`` series of shape ``(N,)``. The samples are split into
    equal-count buckets; each bucket contributes its first and last index and, for each series,
    the index of its minimum and of its maximum (so the global min and max of every series are
    always kept, and so are ``x[0]`` and ``x[-1]``). Non-finite values are ignored for the
    extremes. With ``N <= max_points`` all indices are returned.
    """
    n = int(np.asarray(x).shape[0])
    if max_points < 2:
        raise ValueError(f"max_points must be at least 2; got {max_points}")
    if n <= max_points:
        return np.arange(n)
    per_bucket = 2 + 2 * len(ys)
    n_buckets = max(1, max_points // per_bucket)
    edges = np.linspace(0, n, n_buckets + 1).astype(np.intp)
    starts, stops = edges[:-1], edges[1:]
    keep = [starts, stops - 1]
    for y in ys:
        y = np.asarray(y, dtype=float)
        lo = np.where(np.isfinite(y), y, np.inf)
        hi = np.where(np.isfinite(y), y, -np.inf)
        keep.append(np.array([s + np.argmin(lo[s:e]) for s, e in zip(starts, stops, strict=True)]))
        keep.append(np.array([s + np.argmax(hi[s:e]) for s, e in zip(starts, stops, strict=True)]))
    return np.unique(np.concatenate(keep))


def with_cursor(
    x: NDArray[np.float64], ys: Sequence[NDArray[np.float64]], t: float
) -> tuple[NDArray[np.float64], ...]:
    """uPlot data ``(x', *ys', cursor)`` with a vertical line at ``x = t``.

    Three samples at ``x = t`` are inserted (uPlot allows repeated x in aligned mode); the
    series take their linearly interpolated value there, so their lines are unchanged. The
    extra ``cursor`` series (on its own scale, :data:`CURSOR_SCALE`, shown over ``[0.25, 1]``)
    is 0 everywhere, below the visible range, and 1 at the middle inserted sample: drawn, it is
    a vertical spike spanning the plot at ``t``. (Float arrays carry no ``null`` gaps, and NaN
    breaks uPlot's path building, hence this shape.) ``t`` outside ``[x[0], x[-1]]`` is clamped.
    """
    x = np.asarray(x, dtype=float)
    t = float(min(max(t, x[0]), x[-1]))
    k = int(np.searchsorted(x, t, side="left"))
    x_new = np.concatenate([x[:k], [t, t, t], x[k:]])
    out = [x_new]
    for y in ys:
        y = np.asarray(y, dtype=float)
        v = float(np.interp(t, x, y))
        out.append(np.concatenate([y[:k], [v, v, v], y[k:]]))
    cursor = np.zeros(x_new.shape[0])
    cursor[k + 1] = 1.0
    out.append(cursor)
    return tuple(out)


@dataclass(frozen=True)
class PlotSpec:
    """One plot panel: its key, title, y-axis label and legend labels of its series."""

    key: str
    title: str
    y_label: str
    labels: tuple[str, ...]


PLOTS: tuple[PlotSpec, ...] = (
    PlotSpec("omega", "Body rates ω_B", "rate [deg/s]", ("ωx", "ωy", "ωz")),
    PlotSpec("h", "Angular momentum h_B", "h [N m s]", ("hx", "hy", "hz")),
    PlotSpec("q", "Quaternion q_BN", "q [-]", ("qx", "qy", "qz", "qw")),
    PlotSpec("euler", "Euler angles", "angle [deg]", ("φ (1st)", "θ (2nd)", "ψ (3rd)")),
    PlotSpec("conservation", "Relative variation", "ΔX/X0 [-]", ("T/T0 - 1", "|h|/|h0| - 1")),
)


def plot_series(
    key: str,
    *,
    t: NDArray[np.float64],
    omega_B: NDArray[np.float64],
    h_B: NDArray[np.float64],
    q: NDArray[np.float64],
    euler_deg: NDArray[np.float64],
    rel_T: NDArray[np.float64],
    rel_h: NDArray[np.float64],
) -> list[NDArray[np.float64]]:
    """The y series of plot ``key`` (see :data:`PLOTS`), each ``(N,)``; rates in deg/s."""
    if key == "omega":
        return list(np.degrees(omega_B).T)
    if key == "h":
        return list(h_B.T)
    if key == "q":
        return list(q.T)
    if key == "euler":
        return list(euler_deg.T)
    if key == "conservation":
        return [rel_T, rel_h]
    raise ValueError(f"unknown plot '{key}'; choose one of: {', '.join(p.key for p in PLOTS)}")
