"""Stability maps and histograms of sweep results (matplotlib, Agg backend: no display).

``plot_results(table, x=..., y=..., color=..., out=...)``:

* ``x`` and ``y``: a map. Results on a regular grid of ``(x, y)`` (a grid sweep) are drawn as
  cells (``pcolormesh``, missing cells blank, e.g. the half of a ratio grid outside the
  inertia triangle); scattered results (a Monte Carlo) as points. ``color`` is a numeric
  column (colour bar; ``inf`` values, e.g. no flip period, drawn grey) or a string column
  such as ``family`` (one colour per value, with a legend). When the axes are
  ``I1_over_I3`` and ``I2_over_I3`` the inertia triangle's edges are drawn
  (``I1 + I2 = I3``, ``I1 = I3``, ``I2 = I3``).
* ``x`` only: a histogram of ``x`` (``bins``); with a string ``x`` a bar chart of counts.

Only runs with ``status == "ok"`` are drawn.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
from attitude_lab.propagation.core.atomic import atomic_path

__all__ = ["plot_results"]

_FAMILY_COLOURS = {
    "major": "#1f77b4",
    "minor": "#2ca02c",
    "separatrix": "#d62728",
    "none": "#7f7f7f",
}


def _column(table: Any, name: str, what: str) -> list:
    if name not in table.column_names:
        raise ValueError(
            f"{what}: no column {name!r} in the results; columns: {', '.join(table.column_names)}"
        )
    return table.column(name).to_pylist()


def _numeric(values: list, name: str, what: str) -> np.ndarray:
    if any(isinstance(v, str) for v in values):
        raise ValueError(f"{what}: column {name!r} holds text, a numeric column is needed here")
    return np.array([np.nan if v is None else float(v) for v in values], dtype=float)


def _grid_cells(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Unique sorted ``x`` and ``y`` if the points lie on their product grid, else None."""
    ux, uy = np.unique(x), np.unique(y)
    if ux.size < 2 or uy.size < 2 or ux.size * uy.size > 4 * x.size:
        return None
    return ux, uy


def _edges(u: np.ndarray) -> np.ndarray:
    mid = 0.5 * (u[1:] + u[:-1])
    return np.concatenate([[u[0] - (mid[0] - u[0])], mid, [u[-1] + (u[-1] - mid[-1])]])


def plot_results(
    table: Any,
    *,
    x: str,
    y: str | None = None,
    color: str | None = None,
    out: str | os.PathLike[str],
    bins: int = 30,
    log_color: bool = False,
    title: str | None = None,
) -> Path:
    """Draw a map (``x``, ``y``, coloured by ``color``) or a histogram (``x`` only) to ``out``.

    ``table``: a ``pyarrow.Table`` of sweep results (:func:`sweeps.runner.read_results`).
    ``out``: a ``.png`` (or any format matplotlib writes) path, written atomically.
    ``ValueError`` naming the option for an unknown column or one of the wrong kind.
    """
    # matplotlib: optional and heavy (the "plot" extra), only for a plot
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # matplotlib, as above
    from matplotlib.colors import LogNorm  # matplotlib, as above

    status = table.column("status").to_pylist() if "status" in table.column_names else None
    ok = np.array([s == "ok" for s in status], dtype=bool) if status else None
    xs = _column(table, x, "--x")
    fig, ax = plt.subplots(figsize=(7.0, 5.6), dpi=110)
    if y is None:
        if color is not None:
            raise ValueError("--color: a histogram takes only --x (give --y for a map)")
        keep = ok if ok is not None else np.ones(len(xs), dtype=bool)
        vals = [v for v, k in zip(xs, keep, strict=True) if k and v is not None]
        if vals and isinstance(vals[0], str):
            names, counts = np.unique(np.array(vals), return_counts=True)
            colours = [_FAMILY_COLOURS.get(n, "#9467bd") for n in names]
            ax.bar(names, counts, color=colours)
            ax.set_ylabel("runs")
        else:
            arr = np.array(vals, dtype=float)
            finite = arr[np.isfinite(arr)]
            if finite.size == 0:
                raise ValueError(f"--x: column {x!r} has no finite values to histogram")
            ax.hist(finite, bins=int(bins), color="#1f77b4", edgecolor="white")
            ax.set_ylabel("runs")
            n_inf = arr.size - finite.size
            if n_inf:
                ax.text(0.98, 0.95, f"{n_inf} runs not finite", ha="right", va="top",
                        transform=ax.transAxes)  # fmt: skip
        ax.set_xlabel(x)
    else:
        xv = _numeric(xs, x, "--x")
        yv = _numeric(_column(table, y, "--y"), y, "--y")
        keep = np.isfinite(xv) & np.isfinite(yv)
        if ok is not None:
            keep &= ok
        if not keep.any():
            raise ValueError("--x/--y: no successful run with finite values to draw")
        cv_raw = _column(table, color, "--color") if color else None
        categorical = cv_raw is not None and any(isinstance(v, str) for v in cv_raw)
        xk, yk = xv[keep], yv[keep]
        cells = _grid_cells(xk, yk)
        if cv_raw is None:
            ax.scatter(xk, yk, s=12, color="#1f77b4")
        elif categorical:
            labels = [str(v) for v in np.array(["null" if v is None else v for v in cv_raw],
                                               dtype=object)[keep]]  # fmt: skip
            cat_names: list[str] = sorted(set(labels))
            code = np.array([float(cat_names.index(v)) for v in labels])
            cat_colours: list[Any] = [
                _FAMILY_COLOURS.get(n) or plt.cm.tab10(k % 10) for k, n in enumerate(cat_names)
            ]
            from matplotlib.colors import ListedColormap  # matplotlib: optional, see plot_results
            from matplotlib.patches import Patch  # matplotlib: optional, see plot_results

            cmap = ListedColormap(cat_colours)
            _draw(ax, xk, yk, code, cells, cmap=cmap, vmin=-0.5, vmax=len(cat_names) - 0.5)
            ax.legend(
                handles=[
                    Patch(color=c, label=n) for c, n in zip(cat_colours, cat_names, strict=True)
                ],
                title=color,
                loc="best",
                fontsize=8,
            )
        else:
            cv = _numeric(cv_raw, color, "--color")[keep]  # type: ignore[arg-type]
            finite = np.isfinite(cv)
            norm = None
            if log_color:
                pos = cv[finite & (cv > 0)]
                if pos.size == 0:
                    raise ValueError(f"--log-color: column {color!r} has no positive values")
                norm = LogNorm(vmin=float(pos.min()), vmax=float(pos.max()))
                finite &= cv > 0
            masked = np.where(finite, cv, np.nan)
            if (~finite).any():  # inf (no flip) or nan (not measured): grey, under the data
                _draw(ax, xk[~finite], yk[~finite], np.zeros((~finite).sum()), cells,
                      cmap=None, grey=True)  # fmt: skip
            mappable = _draw(ax, xk, yk, masked, cells, cmap="viridis", norm=norm)
            bar = fig.colorbar(mappable, ax=ax)
            bar.set_label(str(color))
            if (~finite).any():
                ax.text(0.02, 0.02, f"grey: {int((~finite).sum())} runs with {color} not finite",
                        transform=ax.transAxes, fontsize=8)  # fmt: skip
        if {x, y} == {"I1_over_I3", "I2_over_I3"}:
            t = np.linspace(0.0, 1.0, 2)
            ax.plot(t, 1.0 - t, color="k", lw=0.8, ls="--")  # I1 + I2 = I3
            ax.plot([0.0, 1.0], [1.0, 1.0], color="k", lw=0.8, ls="--")  # the other moment = I3
            ax.plot([1.0, 1.0], [0.0, 1.0], color="k", lw=0.8, ls="--")
            ax.plot([0.0, 1.0], [0.0, 1.0], color="k", lw=0.6, ls=":")  # I1 = I2
            ax.set_aspect("equal")
        ax.set_xlabel(x)
        ax.set_ylabel(y)
    n = int(np.count_nonzero(ok)) if ok is not None else len(xs)
    ax.set_title(title or f"{color or x} ({n} runs)")
    fig.tight_layout()
    dest = Path(out)
    fmt = dest.suffix.lstrip(".").lower() or "png"
    with atomic_path(dest) as tmp:
        fig.savefig(tmp, format=fmt)
    plt.close(fig)
    return dest


def _draw(
    ax: Any,
    x: np.ndarray,
    y: np.ndarray,
    c: np.ndarray,
    cells: tuple[np.ndarray, np.ndarray] | None,
    *,
    cmap: Any,
    norm: Any = None,
    vmin: float | None = None,
    vmax: float | None = None,
    grey: bool = False,
) -> Any:
    """Cells on a regular grid (``pcolormesh``) or points (``scatter``)."""
    if grey and cells is None:
        return ax.scatter(x, y, s=14, color="#bbbbbb", marker="s", zorder=1)
    if grey:
        from matplotlib.colors import ListedColormap  # matplotlib: optional, see plot_results

        cmap, vmin, vmax = ListedColormap(["#bbbbbb"]), -1.0, 1.0
    if cells is not None:
        ux, uy = cells
        grid = np.full((uy.size, ux.size), np.nan)
        grid[np.searchsorted(uy, y), np.searchsorted(ux, x)] = c
        kw = {"norm": norm} if norm is not None else {"vmin": vmin, "vmax": vmax}
        return ax.pcolormesh(_edges(ux), _edges(uy), np.ma.masked_invalid(grid), cmap=cmap, **kw)
    kw = {"norm": norm} if norm is not None else {"vmin": vmin, "vmax": vmax}
    size = max(4.0, min(40.0, 4000.0 / max(1, x.size)))
    return ax.scatter(x, y, c=c, s=size, cmap=cmap, zorder=2, **kw)
