"""The presenter setting of one tab: larger labels and lines, light/dark theme, the polhode trail.

The panel folder ``Presentation`` (:func:`add_presentation_panel`) holds four checkboxes
(:data:`PRESENTATION_LABELS`). Their callbacks only record the choice and ask the session for
a redraw; :meth:`PresentationController.show`, called from the session's ``_show_time`` (the
app's loop thread, inside ``client.atomic()``), writes it to the scene:

* Presenter mode multiplies the scene's line widths, arrow sizes and label sizes by
  :data:`PRESENTER_SCALE` (and the plot lines by :data:`PRESENTER_PLOT_SCALE`), and widens the
  panel (viser's ``control_width="large"``).
* Dark theme switches viser's theme (``configure_theme(dark_mode=True)``: panel and canvas
  background) and the scene colours that were chosen for a white background
  (:data:`THEMES`): the separatrices, the inertial axes and the path are lightened so they
  stay readable on the dark canvas; the surfaces keep their hues.
* The polhode trail shows the ``h_B`` path only up to the playback time; "colour by time"
  draws the path (trail or full) with a colour ramp from its start to its end
  (:func:`time_colours`). The path is sent once per trajectory, pre-split into chunks of
  :func:`chunk_size` segments (:func:`split_chunks`): playback only changes which chunks are
  visible, plus one small "head" node holding the segments of the chunk being revealed
  (re-sent only when the revealed sample changes, at most :func:`chunk_size` segments).
  With both off (the default) the scene's own full path node is shown, as before.

The pure helpers (:func:`revealed_segments`, :func:`trail_layout`, :func:`time_colours`,
:func:`style_for`) are tested in ``tests/test_presentation.py``.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "PRESENTATION_LABELS",
    "PRESENTER_PLOT_SCALE",
    "PRESENTER_SCALE",
    "THEMES",
    "PresentationController",
    "Style",
    "Theme",
    "add_presentation_panel",
    "chunk_size",
    "revealed_segments",
    "split_chunks",
    "style_for",
    "time_colours",
    "trail_layout",
    "vertex_colours",
]

RGB = tuple[int, int, int]

#: Stable labels of the folder's controls (the browser tests find them by these texts).
PRESENTATION_LABELS = {
    "presenter": "Presenter mode (large labels, lines)",
    "dark": "Dark theme",
    "trail": "Polhode trail up to t",
    "time_colour": "Colour path by time",
}

#: Tooltips of the folder's controls (viser ``hint``), by label (merged into viewer.panels.hints).
PRESENTATION_HINTS: dict[str, str] = {
    PRESENTATION_LABELS["presenter"]: (
        "For a projector: thicker scene lines, larger arrows and labels, thicker plot lines "
        "and a wider panel."
    ),
    PRESENTATION_LABELS["dark"]: (
        "Dark panel and canvas; separatrices, axes and path switch to lighter colours so they "
        "stay readable."
    ),
    PRESENTATION_LABELS["trail"]: (
        "Draw the h_B path (polhode) only up to the playback time t [s]; off: the whole run."
    ),
    PRESENTATION_LABELS["time_colour"]: (
        "Colour the h_B path from its start (purple) through red to its end (orange) in time."
    ),
}

#: Factor on the scene's line widths, arrow sizes and label sizes in presenter mode.
PRESENTER_SCALE = 2.0
#: Factor on the plots' line widths in presenter mode.
PRESENTER_PLOT_SCALE = 2.0
#: Plot line width [px] of the normal setting (viewer.panels.plots.plot_series_styles' default).
PLOT_LINE_WIDTH = 1.5
#: Label size factor in presenter mode (viser's ``font_screen_scale``; 1 = 14 px text).
PRESENTER_LABEL_SCALE = 1.5


@dataclass(frozen=True)
class Theme:
    """Scene colours of one theme (RGB 0-255) and viser's ``dark_mode``."""

    name: str
    dark_mode: bool
    separatrices: RGB
    inertial_axes: RGB
    path: RGB
    #: Colour ramp of "colour by time": start, middle, end of the run.
    ramp: tuple[RGB, RGB, RGB]


#: Light: the colours of viewer/scene/views.py (chosen on white). Dark: the same hues, lighter, so
#: the lines keep their contrast on viser's dark canvas (about #1a1b1e).
THEMES: dict[str, Theme] = {
    "light": Theme(
        "light",
        False,
        separatrices=(20, 80, 20),
        inertial_axes=(90, 90, 90),
        path=(220, 30, 30),
        ramp=((140, 40, 180), (220, 30, 30), (215, 95, 0)),
    ),
    "dark": Theme(
        "dark",
        True,
        separatrices=(140, 235, 140),
        inertial_axes=(175, 175, 175),
        path=(255, 70, 70),
        ramp=((200, 110, 255), (255, 70, 70), (255, 160, 40)),
    ),
}


@dataclass(frozen=True)
class Style:
    """Size factors of one setting: scene lines, arrows and labels, plot lines, panel width."""

    line_scale: float
    label_scale: float
    plot_line_width: float
    control_width: str


def style_for(presenter: bool) -> Style:
    """The sizes of the normal setting (``presenter=False``) or of presenter mode."""
    if presenter:
        return Style(
            line_scale=PRESENTER_SCALE,
            label_scale=PRESENTER_LABEL_SCALE,
            plot_line_width=PLOT_LINE_WIDTH * PRESENTER_PLOT_SCALE,
            control_width="large",
        )
    return Style(
        line_scale=1.0, label_scale=1.0, plot_line_width=PLOT_LINE_WIDTH, control_width="medium"
    )


# ---- the trail: pure helpers ------------------------------------------------------------------


def chunk_size(n_segments: int) -> int:
    """Segments per pre-split chunk of a path of ``n_segments``: about sqrt(n), in [8, 64].

    sqrt balances the two costs: the number of chunk nodes (sent once) and the most segments
    the head node re-sends while a chunk is being revealed.
    """
    if n_segments < 0:
        raise ValueError(f"n_segments must be >= 0; got {n_segments}")
    return int(min(64, max(8, math.ceil(math.sqrt(max(n_segments, 1))))))


def split_chunks(n_segments: int, size: int) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` segment ranges of consecutive chunks of ``size`` covering
    ``range(n_segments)`` (the last may be shorter)."""
    if size < 1:
        raise ValueError(f"chunk size must be >= 1; got {size}")
    return [(s, min(s + size, n_segments)) for s in range(0, n_segments, size)]


def revealed_segments(path_t: NDArray[np.float64], t: float) -> int:
    """How many segments of a path with vertex times ``path_t`` ``(M + 1,)`` (increasing) end
    at or before ``t``: 0 before the second vertex, ``M`` at and after the last one."""
    path_t = np.asarray(path_t, dtype=float)
    if path_t.ndim != 1 or path_t.shape[0] < 1:
        raise ValueError(f"path_t must be a 1-D array of vertex times; got shape {path_t.shape}")
    if not math.isfinite(t):
        raise ValueError(f"t must be a finite time [s]; got {t!r}")
    m = path_t.shape[0] - 1
    return int(min(max(int(np.searchsorted(path_t, t, side="right")) - 1, 0), m))


def trail_layout(n_revealed: int, chunks: list[tuple[int, int]]) -> tuple[int, tuple[int, int]]:
    """``(full, (head_start, head_stop))``: the first ``full`` chunks are wholly revealed and
    the head node holds segments ``head_start:head_stop`` (empty when ``start == stop``)."""
    full = 0
    for start, stop in chunks:
        if stop <= n_revealed:
            full += 1
        else:
            return full, (start, max(start, min(n_revealed, stop)))
    end = chunks[-1][1] if chunks else 0
    return full, (end, end)


def time_colours(path_t: NDArray[np.float64], ramp: tuple[RGB, RGB, RGB]) -> NDArray[np.uint8]:
    """Per-vertex colours ``(M, 2, 3)`` uint8 of the ``M`` segments of a path with vertex times
    ``path_t`` ``(M + 1,)``: ``ramp`` start at the first time, middle halfway, end at the last
    (piecewise linear in time)."""
    path_t = np.asarray(path_t, dtype=float)
    if path_t.ndim != 1 or path_t.shape[0] < 2:
        raise ValueError(f"path_t must hold at least 2 vertex times; got shape {path_t.shape}")
    span = float(path_t[-1] - path_t[0])
    u = (path_t - path_t[0]) / span if span > 0 else np.zeros_like(path_t)
    stops = np.array([0.0, 0.5, 1.0])
    cols = np.asarray(ramp, dtype=float)  # (3, 3)
    per_vertex = np.stack([np.interp(u, stops, cols[:, c]) for c in range(3)], axis=-1)
    seg = np.stack([per_vertex[:-1], per_vertex[1:]], axis=1)
    return np.clip(np.rint(seg), 0, 255).astype(np.uint8)


def vertex_colours(colours: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """sRGB colours ``(..., 3)`` uint8 as viser's per-vertex line colours must be sent.

    three.js takes vertex colours as linear values and encodes the output to sRGB, while a
    node's single colour is taken as sRGB: sent as they are, per-vertex reds come out pink
    (observed: (220, 30, 30) drawn as (236, 113, 107)). Decoding sRGB to linear first (IEC
    61966-2-1) makes them draw as the single-colour path does.
    """
    c = np.asarray(colours, dtype=np.float64) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return np.clip(np.rint(lin * 255.0), 0, 255).astype(np.uint8)


# ---- the panel ----------------------------------------------------------------------------------


def add_presentation_panel(gui: Any) -> dict[str, Any]:
    """Add the ``Presentation`` folder to ``gui`` (a client's ``GuiApi``): key -> checkbox."""
    with gui.add_folder("Presentation", expand_by_default=False):
        return {
            key: gui.add_checkbox(label, False, hint=PRESENTATION_HINTS[label])
            for key, label in PRESENTATION_LABELS.items()
        }


def _uniform(color: RGB) -> NDArray[np.uint8]:
    return np.asarray(color, dtype=np.uint8)


@dataclass
class _Trail:
    """The pre-split path of one trajectory, as sent to the browser."""

    geometry: Any  # the DisplayGeometry it was built from
    path: NDArray[np.float32]  # (M, 2, 3) segments
    path_t: NDArray[np.float64]  # (M + 1,) vertex times [s]
    colours: NDArray[np.uint8]  # (M, 2, 3) as sent
    chunks: list[tuple[int, int]]
    nodes: list[Any]
    head: Any
    coloured: bool  # chunk colours are the time ramp (else the theme's path colour)
    theme: str
    head_range: tuple[int, int] = (-1, -1)


class PresentationController:
    """Applies one tab's presentation choices to its scene (see the module docstring).

    ``scene`` is the tab's :class:`viewer.scene.views.SceneHandles`, ``panel`` the dict of
    :func:`add_presentation_panel`, ``redraw`` a callable asking the session's loop to show the
    pose again (so :meth:`show` runs on the next tick), ``path_visible`` a callable saying
    whether the "h_B path" display toggle is on.
    """

    def __init__(
        self,
        client: Any,
        scene: Any,
        panel: dict[str, Any],
        *,
        redraw: Callable[[], None],
        path_visible: Callable[[], bool],
    ) -> None:
        self._client = client
        self._scene = scene
        self.panel = panel
        self._redraw = redraw
        self._path_visible = path_visible
        self._lock = threading.Lock()
        self._want: dict[str, bool] = {key: False for key in PRESENTATION_LABELS}
        self._shown: dict[str, bool] = dict(self._want)
        self._dirty = False
        self._trail: _Trail | None = None
        self._geometry: Any = None
        self._base = self._base_sizes()

    # ---- state, set by callbacks ----------------------------------------------------------

    @property
    def presenter(self) -> bool:
        return self._shown["presenter"]

    @property
    def dark(self) -> bool:
        return self._shown["dark"]

    @property
    def theme(self) -> Theme:
        return THEMES["dark" if self._shown["dark"] else "light"]

    @property
    def plot_line_width(self) -> float:
        """Plot line width [px] of the setting shown."""
        return style_for(self._shown["presenter"]).plot_line_width

    def wire(self) -> None:
        """Attach the checkboxes' callbacks (each records its value and asks for a redraw)."""
        for key, box in self.panel.items():
            box.on_update(self._on_box(key, box))

    def _on_box(self, key: str, box: Any) -> Callable[[Any], None]:
        def cb(event: Any) -> None:
            if getattr(event, "client", None) is None:
                return  # a programmatic set: not a user change
            self.request(**{key: bool(box.value)})

        return cb

    def request(self, **choices: bool) -> None:
        """Record choices (keys of :data:`PRESENTATION_LABELS`); the next tick shows them."""
        unknown = sorted(set(choices) - set(PRESENTATION_LABELS))
        if unknown:
            raise ValueError(
                f"unknown presentation setting(s) {', '.join(unknown)}; "
                f"known: {', '.join(PRESENTATION_LABELS)}"
            )
        with self._lock:
            self._want.update({k: bool(v) for k, v in choices.items()})
            self._dirty = True
        self._redraw()

    def path_redraw(self) -> None:
        """The "h_B path" toggle changed: the trail nodes follow it on the next tick."""
        with self._lock:
            self._dirty = True
        self._redraw()

    # ---- scene writes (session's result delivery and the loop's tick) ---------------------

    def on_geometry(self, geometry: Any) -> None:
        """A new trajectory's geometry was sent: the trail is rebuilt when next shown."""
        self._geometry = geometry
        with self._lock:
            self._dirty = True

    def show(self, t: float) -> None:
        """Show the recorded choices and the trail at playback time ``t`` [s] (loop thread)."""
        with self._lock:
            want, dirty = dict(self._want), self._dirty
            self._dirty = False
        theme_changed = want["dark"] != self._shown["dark"]
        style_changed = want["presenter"] != self._shown["presenter"]
        self._shown = want
        if theme_changed or style_changed:
            self._configure_theme()
        if theme_changed or style_changed or dirty:
            self._apply_style()
        self._show_path(t)

    # ---- internals ------------------------------------------------------------------------

    def _base_sizes(self) -> dict[str, dict[str, float]]:
        """The scene's sizes as built (the normal setting), read once from its nodes.

        A node or property the scene does not have (a test double) is left alone.
        """
        wanted = {
            "omega": ("shaft_radius", "head_radius", "head_length"),
            "h": ("shaft_radius", "head_radius", "head_length"),
            "h_body": ("shaft_radius", "head_radius", "head_length"),
            "separatrices": ("thickness",),
            "path": ("thickness",),
            "inertial_axes": ("thickness",),
            "body_axes": ("axes_radius",),
            "mom_axes": ("axes_radius",),
        }
        base: dict[str, dict[str, float]] = {}
        for key, props in wanted.items():
            node = getattr(self._scene, key, None)
            values = {p: getattr(node, p, None) for p in props}
            base[key] = {p: float(v) for p, v in values.items() if isinstance(v, (int, float))}
        return base

    def _path_thickness(self) -> float:
        """Path line width [px] of the setting shown."""
        return self._base["path"].get("thickness", 2.5) * style_for(self.presenter).line_scale

    def _configure_theme(self) -> None:
        style = style_for(self._shown["presenter"])
        self._client.gui.configure_theme(
            dark_mode=self.theme.dark_mode, control_width=style.control_width
        )

    def _apply_style(self) -> None:
        s, theme = self._scene, self.theme
        style = style_for(self._shown["presenter"])
        k = style.line_scale
        for key, props in self._base.items():
            node = getattr(s, key)
            for prop, value in props.items():
                _set(node, prop, value * k)
        for label in s.labels.values():
            _set(label, "font_screen_scale", style.label_scale)
        _set(s.separatrices, "colors", _uniform(theme.separatrices))
        _set(s.inertial_axes, "colors", _uniform(theme.inertial_axes))
        _set(s.path, "colors", _uniform(theme.path))

    def _trail_wanted(self) -> bool:
        return self._shown["trail"] or self._shown["time_colour"]

    def _show_path(self, t: float) -> None:
        s, geom = self._scene, self._geometry
        enabled = bool(self._path_visible()) and not (
            geom is not None and getattr(geom, "prescribed", False)
        )
        if not self._trail_wanted() or geom is None:
            if self._trail is not None:
                for node in (*self._trail.nodes, self._trail.head):
                    _set(node, "visible", False)
            if geom is not None:
                _set(s.path, "visible", enabled)
            return
        trail = self._ensure_trail(geom)
        _set(s.path, "visible", False)
        thickness = self._path_thickness()
        for node in (*trail.nodes, trail.head):
            _set(node, "thickness", thickness)
        m = trail.path_t.shape[0] - 1
        n = revealed_segments(trail.path_t, t) if self._shown["trail"] else m
        full, head = trail_layout(n, trail.chunks)
        for i, node in enumerate(trail.nodes):
            _set(node, "visible", enabled and i < full)
        if head != trail.head_range:
            trail.head_range = head
            start, stop = head
            if stop > start:
                trail.head.points = trail.path[start:stop]
                trail.head.colors = trail.colours[start:stop]
        _set(trail.head, "visible", enabled and head[1] > head[0])

    def _ensure_trail(self, geom: Any) -> _Trail:
        """The trail of ``geom`` in the wanted colouring: built (sent) at most once per
        trajectory and colouring."""
        coloured, theme = self._shown["time_colour"], self.theme.name
        trail = self._trail
        if trail is not None and trail.geometry is geom:
            if trail.coloured != coloured or trail.theme != theme:
                self._recolour(trail, coloured)
            return trail
        if trail is not None:
            for node in (*trail.nodes, trail.head):
                node.remove()
        path = np.asarray(geom.path, dtype=np.float32)  # (M, 2, 3)
        path_t = _vertex_times(geom, path.shape[0])
        chunks = split_chunks(path.shape[0], chunk_size(path.shape[0]))
        colours = self._path_colours(path_t, coloured)
        scene = self._scene.api
        base = "/mom/body/trail"
        nodes = [
            scene.add_line_segments(
                f"{base}/chunk_{i}",
                path[a:b],
                colours[a:b],
                thickness=self._path_thickness(),
                thickness_units="screen",
                visible=False,
            )
            for i, (a, b) in enumerate(chunks)
        ]
        head = scene.add_line_segments(
            f"{base}/head",
            np.zeros((1, 2, 3), np.float32),
            _uniform(self.theme.path),
            thickness=self._path_thickness(),
            thickness_units="screen",
            visible=False,
        )
        self._trail = _Trail(geom, path, path_t, colours, chunks, nodes, head, coloured, theme)
        return self._trail

    def _path_colours(self, path_t: NDArray[np.float64], coloured: bool) -> NDArray[np.uint8]:
        """Per-vertex colours ``(M, 2, 3)`` of the trail, as sent (:func:`vertex_colours`)."""
        m = path_t.shape[0] - 1
        if coloured and m >= 1:
            return vertex_colours(time_colours(path_t, self.theme.ramp))
        return vertex_colours(np.broadcast_to(_uniform(self.theme.path), (m, 2, 3)))

    def _recolour(self, trail: _Trail, coloured: bool) -> None:
        """Re-send the chunks' colours (a toggle or theme change, never per frame)."""
        colours = self._path_colours(trail.path_t, coloured)
        for (a, b), node in zip(trail.chunks, trail.nodes, strict=True):
            node.colors = colours[a:b]
        trail.colours = colours
        trail.coloured, trail.theme = coloured, self.theme.name
        trail.head_range = (-1, -1)  # re-send the head in the new colours


def _vertex_times(geom: Any, m: int) -> NDArray[np.float64]:
    """Times ``(m + 1,)`` of the path's vertices: ``geom.path_t`` when the geometry has it."""
    path_t = getattr(geom, "path_t", None)
    if path_t is not None and np.asarray(path_t).shape == (m + 1,):
        return np.asarray(path_t, dtype=float)
    return np.linspace(0.0, 1.0, m + 1)


def _set(node: Any, prop: str, value: Any) -> None:
    """``node.prop = value`` unless it already holds it (each set is a websocket message)."""
    current = getattr(node, prop, None)
    if isinstance(value, np.ndarray) or isinstance(current, np.ndarray):
        if (
            current is not None
            and np.shape(current) == np.shape(value)
            and np.array_equal(current, value)
        ):
            return
    elif current == value:
        return
    setattr(node, prop, value)
