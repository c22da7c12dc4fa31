"""Time-series plots of a trajectory for viser's uPlot panels: decimation and playback cursor.

A 2000-second run at a 0.1 s step has 20 001 samples, far more than a 300-pixel-wide panel can
show, and every cursor move re-sends the plot. :func:`decimate_minmax` keeps, per time bucket,
the first, last, smallest and largest sample of every series, so peaks and the envelope of fast
oscillations survive. :func:`with_cursor` adds the vertical line at the playback time.

The y axes are labelled here, not by uPlot: its default formatter rounds to three decimals
("0, 0, -0" for values around 1e-10) and its default axis width cuts "-20000" to "0,000".
:func:`axis_ticks` picks round ticks for any magnitude with labels in plain or scientific
notation and :func:`axis_size_px` the width they need; the relative variation of T and |h|
is drawn as ``log10 |ΔX/X0|`` (:func:`log_magnitude`) with ticks at powers of ten. The
legend shows each series' value at the playback time in its label (:func:`legend_label`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "PLOT_POINTS",
    "MAX_POINTS",
    "PLOTS",
    "PlotSpec",
    "axis_size_px",
    "axis_ticks",
    "decimate_minmax",
    "format_value",
    "legend_label",
    "log_magnitude",
    "log_ticks",
    "plot_series",
    "with_cursor",
]

#: Upper bound on points per series sent to the browser (the brief's 2000).
MAX_POINTS = 2000
#: Points per plot series sent to the browser (<= MAX_POINTS).
PLOT_POINTS = 1000

#: Colours of the x, y, z (and w) components; also used for the scene arrows.
COMPONENT_COLORS = ("#d62728", "#2ca02c", "#1f77b4", "#7f7f7f")
CURSOR_COLOR = "#ff9900"
#: uPlot scale key of the cursor series, ranged so only its spike at t is visible.
CURSOR_SCALE = "cursor"
CURSOR_RANGE = (0.25, 1.0)
#: The y range extends past the outer ticks by this fraction of their span: uPlot centres a
#: tick's label on the tick, so a tick on the plot's edge had half its label cut off.
TICK_MARGIN = 0.06


def decimate_minmax(
    x: NDArray[np.float64], ys: Sequence[NDArray[np.float64]], max_points: int = MAX_POINTS
) -> NDArray[np.intp]:
    """Sorted sample indices ``(M,)``, ``M <= max(max_points, 2)``, keeping every series' extremes.

    ``x`` ``(N,)`` increasing; ``ys`` series of shape ``(N,)``. The samples are split into
    buckets of ``ceil(N / n_buckets)`` consecutive samples; each bucket contributes its first
    and last index and, for each series, the index of its minimum and of its maximum (so the
    global min and max of every series are always kept, and so are ``x[0]`` and ``x[-1]``).
    Non-finite values are ignored for the extremes. With ``N <= max_points`` all indices are
    returned. Vectorised: one reshape per series (it runs in a tab's compute, holding the GIL).
    """
    n = int(np.asarray(x).shape[0])
    if max_points < 2:
        raise ValueError(f"max_points must be at least 2; got {max_points}")
    if n <= max_points:
        return np.arange(n)
    n_buckets = max(1, max_points // (2 + 2 * len(ys)))
    size = -(-n // n_buckets)  # ceil
    n_buckets = -(-n // size)
    starts = np.arange(n_buckets) * size
    keep = [starts, np.minimum(starts + size, n) - 1]
    pad = n_buckets * size - n
    for y in ys:
        y = np.asarray(y, dtype=float)
        finite = np.isfinite(y)
        lo = np.concatenate([np.where(finite, y, np.inf), np.full(pad, np.inf)])
        hi = np.concatenate([np.where(finite, y, -np.inf), np.full(pad, -np.inf)])
        keep.append(starts + np.argmin(lo.reshape(n_buckets, size), axis=1))
        keep.append(starts + np.argmax(hi.reshape(n_buckets, size), axis=1))
    idx = np.unique(np.concatenate(keep))
    return idx[idx < n]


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
    log: bool = False  # drawn as log10 of the absolute value (see log_magnitude)


PLOTS: tuple[PlotSpec, ...] = (
    PlotSpec("omega", "Body rates ω_B", "rate [deg/s]", ("ωx", "ωy", "ωz")),
    PlotSpec("h", "Angular momentum h_B", "h [N m s]", ("hx", "hy", "hz")),
    PlotSpec("q", "Quaternion q_BN", "q [-]", ("qx", "qy", "qz", "qw")),
    PlotSpec("euler", "Euler angles", "angle [deg]", ("φ (1st)", "θ (2nd)", "ψ (3rd)")),
    PlotSpec(
        "conservation",
        "Relative variation",
        "|ΔX/X0| [-], log scale",
        ("T/T0 - 1", "|h|/|h0| - 1"),
        log=True,
    ),
)

#: Smallest |ΔX/X0| drawn on the log scale (below double precision's relative resolution).
LOG_FLOOR = 1e-17
#: Pixels per character of uPlot's axis font (12 px sans-serif; digits are ~6.7 px wide).
CHAR_PX = 7.0


def _nice_step(raw: float) -> float:
    exp = np.floor(np.log10(raw))
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if m * 10.0**exp >= raw * (1 - 1e-9):
            return float(m * 10.0**exp)
    return float(10.0 ** (exp + 1))


def format_ticks(ticks: NDArray[np.float64], step: float) -> tuple[str, ...]:
    """Labels of equally spaced ``ticks`` (spacing ``step``): as few digits as tell them apart.

    Plain notation for magnitudes in [1e-3, 1e5), scientific otherwise ("1.5e-10"); a tick
    within a millionth of a step of zero reads "0" (never "-0").
    """
    ticks = np.asarray(ticks, dtype=float)
    big = float(np.max(np.abs(ticks))) if ticks.size else 0.0
    step_exp = int(np.floor(np.log10(step)))
    mantissa_step = step / 10.0**step_exp
    extra = 1 if not np.isclose(mantissa_step, round(mantissa_step)) else 0  # 2.5 steps
    labels = []
    scientific = big >= 1e5 or big < 1e-3
    for v in ticks:
        if abs(v) < 1e-6 * step:
            labels.append("0")
        elif scientific:
            digits = max(0, int(np.floor(np.log10(abs(v)))) - step_exp + extra)
            text = f"{v:.{digits}e}"
            mant, exp = text.split("e")
            labels.append(f"{mant}e{int(exp)}")
        else:
            labels.append(f"{v:.{max(0, -step_exp + extra)}f}")
    return tuple(labels)


def axis_ticks(
    lo: float, hi: float, *, target: int = 5
) -> tuple[tuple[float, float], tuple[float, ...], tuple[str, ...]]:
    """``(range, ticks, labels)`` of a linear y axis spanning the data ``[lo, hi]``.

    About ``target`` ticks at a round step (1, 2, 2.5, 5 x 10^k); the range is the ticks'
    span widened by :data:`TICK_MARGIN` each side, so the data fill the plot and every label
    is whole. A constant series gets a range around its value.
    """
    if not (np.isfinite(lo) and np.isfinite(hi)):
        lo, hi = -1.0, 1.0
    lo, hi = float(min(lo, hi)), float(max(lo, hi))
    if hi - lo <= 1e-12 * max(abs(lo), abs(hi), 1e-300):
        pad = abs(lo) * 0.1 if lo != 0 else 1.0
        lo, hi = lo - pad, hi + pad
    step = _nice_step((hi - lo) / max(target, 1))
    first = np.floor(lo / step) * step
    last = np.ceil(hi / step) * step
    n = int(round((last - first) / step)) + 1
    ticks = first + step * np.arange(n)
    margin = TICK_MARGIN * float(ticks[-1] - ticks[0])
    return (
        (float(ticks[0]) - margin, float(ticks[-1]) + margin),
        tuple(float(t) for t in ticks),
        format_ticks(ticks, step),
    )


def log_magnitude(y: NDArray[np.float64], *, floor: float = LOG_FLOOR) -> NDArray[np.float64]:
    """``log10 max(|y|, floor)`` ``(N,)``: the relative variation on a log scale."""
    return np.log10(np.maximum(np.abs(np.asarray(y, dtype=float)), floor))


def log_ticks(
    lo_exp: float, hi_exp: float
) -> tuple[tuple[float, float], tuple[float, ...], tuple[str, ...]]:
    """``(range, ticks, labels)`` of a ``log10`` axis: ticks at powers of ten ("1e-12"), the
    range widened by :data:`TICK_MARGIN` of its span each side (whole labels)."""
    lo = int(np.floor(lo_exp)) if np.isfinite(lo_exp) else -17
    hi = int(np.ceil(hi_exp)) if np.isfinite(hi_exp) else 0
    if hi <= lo:
        hi = lo + 1
    every = max(1, int(np.ceil((hi - lo) / 6)))
    ticks = list(range(lo, hi + 1, every))
    labels = tuple("1" if k == 0 else f"1e{k}" for k in ticks)
    top = float(max(hi, ticks[-1]))
    margin = TICK_MARGIN * (top - lo)
    return (lo - margin, top + margin), tuple(float(k) for k in ticks), labels


def axis_size_px(labels: Sequence[str]) -> float:
    """Width [px] a y axis needs for ``labels`` (plus the tick and gap uPlot draws)."""
    longest = max((len(lbl) for lbl in labels), default=1)
    return float(np.ceil(14.0 + CHAR_PX * longest))


def format_value(v: float) -> str:
    """A legend value: 4 significant digits, scientific notation outside [1e-3, 1e5)."""
    v = float(v)
    if not np.isfinite(v):
        return str(v)
    if v == 0.0:
        return "0"
    if 1e-3 <= abs(v) < 1e5:
        return f"{v:.{max(0, 3 - int(np.floor(np.log10(abs(v)))))}f}"
    mant, exp = f"{v:.3e}".split("e")
    return f"{mant}e{int(exp)}"


def legend_label(name: str, value: float) -> str:
    """Series label with its value at the playback time, e.g. ``"ωx = 12.34"``."""
    return f"{name} = {format_value(value)}"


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
