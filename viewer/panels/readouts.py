"""The Physics and Conventions panels of a tab and the session's readout controller.

The figures and texts are :mod:`viewer.compute.readouts` (computed once per trajectory in the
tab's compute, formatted per shown sample); this module draws them.
:class:`ReadoutController` is the session's part: the session creates it, hands it each
prepared trajectory and each shown pose, and it rewrites a markdown only when its text changed
and at most every :data:`~viewer.compute.readouts.READOUT_INTERVAL_S` while playing, so the
loop stays light.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import viser.uplot
from attitude_lab.propagation.core.conversions import EULER_SEQUENCES
from attitude_lab.viewer.compute.plots import CURSOR_RANGE, CURSOR_SCALE
from attitude_lab.viewer.compute.readouts import (
    FLIP_MARKER_COLOR,
    GIMBAL_FILL,
    GIMBAL_WARN_DEG,
    READOUT_INTERVAL_S,
    PhysicsData,
    conventions_markdown,
    flip_marker_series,
    gimbal_zone_series,
    physics_markdown,
    shown_sample,
)
from attitude_lab.viewer.compute.text import md
from numpy.typing import NDArray

__all__ = ["ReadoutController", "add_readout_panels", "with_extra_series"]

#: Bottom of the cursor scale's visible range: the band's fill goes down to it.
_FILL_TO = CURSOR_RANGE[0]


def _extra_style(kind: str) -> Any:
    if kind == "flips":
        return viser.uplot.Series(
            label="predicted flips",
            stroke=FLIP_MARKER_COLOR,
            width=1.5,
            dash=(5.0, 4.0),
            scale=CURSOR_SCALE,
        )
    return viser.uplot.Series(
        label=f"near gimbal lock (< {GIMBAL_WARN_DEG:g}°)",
        stroke=GIMBAL_FILL,
        width=0.0,
        fill=GIMBAL_FILL,
        fillTo=_FILL_TO,
        scale=CURSOR_SCALE,
    )


def with_extra_series(styles: Sequence[Any], extra: Sequence[Any]) -> tuple[Any, ...]:
    """uPlot series styles with ``extra`` inserted before the last one (the cursor), matching
    :func:`viewer.compute.plots.with_cursor`'s data order ``(x, *ys, *extra, cursor)``."""
    styles = tuple(styles)
    return (*styles[:-1], *extra, styles[-1]) if extra else styles


# ---- the panel and the session's controller --------------------------------------------------


def add_readout_panels(gui: Any) -> dict[str, Any]:
    """Add the ``Physics`` and ``Conventions`` folders to ``gui`` (a client's ``GuiApi``).

    Returns ``{"physics": markdown, "conventions": markdown}`` (stored by
    :func:`viewer.panels.gui.build_gui` in ``GuiHandles.extra["readouts"]``).
    """
    with gui.add_folder("Physics"):
        physics = gui.add_markdown("**Physics**: computing…")
    with gui.add_folder("Conventions"):
        conventions = gui.add_markdown("**Conventions**: computing…")
    return {"physics": physics, "conventions": conventions}


class ReadoutController:
    """The session's readouts: markdown at the playback time and the plots' extra series.

    ``gui`` is the tab's :class:`~viewer.panels.gui.GuiHandles` (its ``extra["readouts"]`` handles
    and
    its Euler-sequence dropdown). Called with the tab's lock held, from result delivery and the
    loop's tick only (the two places that write to the page).
    """

    def __init__(self, gui: Any) -> None:
        self._gui = gui
        self._handles: dict[str, Any] = dict(gui.extra.get("readouts") or {})
        self._data: PhysicsData | None = None
        self._shown: dict[str, str] = {}
        self._last = -math.inf
        self._zones: tuple[Any, str, NDArray[np.float64]] | None = None
        self._physics_key: tuple[int, int] | None = None

    @property
    def sequence(self) -> str:
        seq = str(getattr(self._gui.euler_sequence, "value", "123"))
        return seq if seq in EULER_SEQUENCES else "123"

    def _set(self, key: str, text: str) -> None:
        handle = self._handles.get(key)
        if handle is not None and self._shown.get(key) != text:
            self._shown[key] = text
            handle.content = text

    def show_prepared(self, prepared: Any) -> None:
        """A new trajectory is on screen: its physics data (computed in the worker). ``None``
        (the tab closed) lets go of the last one."""
        data = getattr(prepared, "readouts", None)
        self._data = data if isinstance(data, PhysicsData) else None
        self._physics_key = None
        self._zones = None  # holds a Prepared: never the previous trajectory
        self._last = -math.inf

    def show_time(self, t: float, q: Sequence[float], *, force: bool) -> None:
        """Readouts of the pose ``q_BN`` shown at time ``t``; throttled unless ``force``."""
        now = time.monotonic()
        if not force and now - self._last < READOUT_INTERVAL_S:
            return
        self._last = now
        data = self._data
        shown = shown_sample(data, float(t))[0] if data is not None and data.t.size else -1
        key = (id(data), shown)
        if self._physics_key != key:  # the same sample: the same text
            self._physics_key = key
            self._set("physics", physics_markdown(data, t))
        try:
            text = conventions_markdown(np.asarray(q, dtype=float), self.sequence, t)
        except ValueError as exc:
            text = md("**Conventions**: no readout ({exc}).", exc=str(exc))
        self._set("conventions", text)

    def plot_extras(
        self, key: str, prepared: Any, x: NDArray[np.float64], ys: list[NDArray[np.float64]]
    ) -> tuple[NDArray[np.float64], list[NDArray[np.float64]], tuple[Any, ...]]:
        """``(x, ys, styles)`` of plot ``key`` with the readouts' extra series appended: the
        predicted flips on ``omega``, the gimbal-lock band on ``euler``; others unchanged."""
        if key == "omega":
            data = getattr(prepared, "readouts", None)
            flips = data.flip_times if isinstance(data, PhysicsData) else np.empty(0)
            x2, ys2 = flip_marker_series(x, ys, flips)
            return x2, ys2, (_extra_style("flips"),)
        if key == "euler":
            seq = self.sequence
            cached = self._zones
            if cached is None or cached[0] is not prepared or cached[1] != seq:
                traj = prepared.trajectory
                idx = np.clip(np.searchsorted(traj.t, x), 0, len(traj.t) - 1)
                cached = (prepared, seq, gimbal_zone_series(traj.q[idx], seq))
                self._zones = cached
            return x, [*ys, cached[2]], (_extra_style("gimbal"),)
        return x, ys, ()
