"""A standalone lesson page: one HTML file that plays a scenario's animation with no server.

:func:`export_lesson_page` builds the app's scene (:class:`viewer.scene.views.SceneHandles`: the
spacecraft view and the momentum view of Vincenzi sec. 3, the ``h_B`` path, their titles) on a
private viser server bound to 127.0.0.1 that no browser ever connects to, records it with viser's
scene serializer (``server.get_scene_serializer()``) and then every pose of the playback, one
``serializer.insert_sleep(1 / fps)`` apart, and writes ``serializer.as_html()``: viser's client
(about 0.8 MB of JavaScript) with the recording inlined as base64. The page plays the recording
in a loop from ``file://``, offline; a caption label below the views says the scenario, the
method, the simulation time, ``T`` and ``|h|``, and the page's title names the scenario
(HTML-escaped, :func:`viewer.compute.text.escape_html`; the caption is a scene label, which
viser's client shows as text, and the recording is inlined as base64).

Size: the poses are decimated to the display rate (``fps`` x ``playback_s`` frames, by default
25 x 20 = 500, whatever the trajectory's sample count); each frame sends the body orientation,
the two arrows, the ``h_B`` marker and the caption text, a few hundred bytes before zstd. The
geometry (mesh, surfaces, path) is sent once.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import viser
from attitude_lab.propagation.core.limits import CancelToken, check_cancel
from attitude_lab.propagation.io import atomic_write
from attitude_lab.propagation.scenarios.scenario import propagate_scenario
from attitude_lab.viewer.compute.geometry import prepare_geometry as _prepare_geometry
from attitude_lab.viewer.compute.playback import state_at
from attitude_lab.viewer.compute.poinsot import prepare_poinsot
from attitude_lab.viewer.compute.text import escape_html
from attitude_lab.viewer.offline.frames import resolve_scenario, trajectory_caption
from attitude_lab.viewer.scene.views import (
    ELEMENTS,
    VIEWS,
    SceneHandles,
    camera_basis,
    frame_view,
    load_spacecraft_model,
)

if TYPE_CHECKING:
    from attitude_lab.propagation.core.trajectory import Trajectory
    from attitude_lab.propagation.scenarios.scenario import Scenario

__all__ = [
    "DEFAULT_FPS",
    "DEFAULT_PLAYBACK_S",
    "LessonPage",
    "build_lesson_html",
    "export_lesson_page",
    "page_titled",
    "playback_times",
]

DEFAULT_FPS = 25.0  # frames per second of the recording: smooth, and half of 50 Hz displays
DEFAULT_PLAYBACK_S = 20.0  # wall-clock seconds one pass of the animation takes
MAX_FRAMES = 3000  # a bound on the file size (~2 min at 25 fps)
ASPECT = 16.0 / 9.0  # the layout is framed for a landscape window, as in the app
_FOV_DEG = 75.0  # viser's default vertical field of view
_HOST = "127.0.0.1"


@dataclass(frozen=True)
class LessonPage:
    """What :func:`export_lesson_page` wrote: the path, its size and the recording's frames."""

    path: Path
    size_bytes: int
    frames: int
    fps: float
    playback_s: float
    speed: float  # simulated seconds per wall-clock second


def playback_times(duration: float, *, fps: float, playback_s: float) -> np.ndarray:
    """``(n,)`` simulation times [s] of the frames: ``0 .. duration`` in ``fps * playback_s``
    frames (at least 2), evenly spaced, both ends included."""
    n = max(2, int(round(fps * playback_s)))
    return np.linspace(0.0, float(duration), n)


def _check_positive(name: str, value: float, rule: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number ({rule}); got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a positive finite number ({rule}); got {value!r}")
    return x


def _validate(
    fps: float, playback_s: float, view: str, hidden: Sequence[str] = ()
) -> tuple[float, float]:
    fps_ = _check_positive("fps", fps, "frames per second")
    play = _check_positive("playback_s", playback_s, "seconds one pass takes")
    if fps_ > 60:
        raise ValueError(f"fps must be at most 60 (a display's rate); got {fps!r}")
    if fps_ * play > MAX_FRAMES:
        raise ValueError(
            f"fps x playback_s must be at most {MAX_FRAMES} frames (file size); "
            f"got {fps_:g} x {play:g} = {fps_ * play:g}"
        )
    if view not in VIEWS:
        raise ValueError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
    if isinstance(hidden, str):
        raise ValueError(f"hidden must be a list of element names, not a string; got {hidden!r}")
    unknown = [key for key in hidden if key not in ELEMENTS]
    if unknown:
        raise ValueError(
            f"hidden: unknown scene element(s) {', '.join(map(repr, unknown))}; "
            f"valid: {', '.join(ELEMENTS)}"
        )
    return fps_, play


def _caption_position(framing: Any) -> np.ndarray:
    """World point (3,) near the bottom of the frame, centred, at the look-at point's depth."""
    _to_camera, _right, up = camera_basis()
    dist = float(np.linalg.norm(framing.position - framing.look_at))
    half_height = dist * math.tan(math.radians(_FOV_DEG) / 2.0)
    return framing.look_at - up * (0.9 * half_height)


def page_titled(html: str, title: str) -> str:
    """``html`` (viser's page) with its ``<title>`` set to ``title``, HTML-escaped: the
    scenario's name comes from a file (:mod:`viewer.compute.text`)."""
    start, end = html.find("<title>"), html.find("</title>")
    if start == -1 or end < start:
        return html
    return html[: start + len("<title>")] + escape_html(title) + html[end:]


def build_lesson_html(
    scenario: Scenario,
    trajectory: Trajectory,
    *,
    fps: float = DEFAULT_FPS,
    playback_s: float = DEFAULT_PLAYBACK_S,
    view: str = "both",
    hidden: Sequence[str] = (),
    progress: Callable[[int, int], None] | None = None,
) -> tuple[str, int]:
    """``(html, frames)``: the self-contained page of ``trajectory`` (``scenario`` names it).

    Starts a private viser server on a free 127.0.0.1 port (no browser connects), records the
    scene and ``fps * playback_s`` poses, stops the server again (also on error).
    ``hidden``: scene elements to leave out (keys of :data:`viewer.scene.views.ELEMENTS`, e.g.
    ``"separatrices"``), as the app's display toggles do. ``progress(done, total)`` is called
    after each recorded frame.
    """
    fps_, play = _validate(fps, playback_s, view, hidden)
    times = playback_times(float(trajectory.t[-1]), fps=fps_, playback_s=play)
    geom = _prepare_geometry(trajectory, prescribed=scenario.kinematics is not None)
    model = load_spacecraft_model()
    with contextlib.redirect_stdout(io.StringIO()):  # the server's banner is noise here
        server = viser.ViserServer(host=_HOST, port=0, verbose=False)
    try:
        server.scene.set_up_direction("+z")
        scene = SceneHandles(server.scene, model)
        scene.show_geometry(geom)
        if view == "poinsot":  # Poinsot's construction (viewer.scene.poinsot_view)
            prescribed = scenario.kinematics is not None
            scene.poinsot.show_geometry(prepare_poinsot(trajectory, prescribed=prescribed))
        for key in hidden:
            scene.set_visible(key, False)
        scene.set_view(view)
        scene.set_titles("inertial")
        framing = frame_view(view, aspect=ASPECT, fov_deg=_FOV_DEG)
        scene.apply_framing(framing)
        cam = server.initial_camera
        cam.up = (0.0, 0.0, 1.0)
        cam.position = framing.position
        cam.look_at = framing.look_at
        caption = server.scene.add_label(
            "/captions/lesson",
            "",
            position=_caption_position(framing),
            anchor="bottom-center",
        )
        tr = trajectory

        def pose(t: float) -> None:
            q, omega, h = state_at(tr.t, tr.q, tr.omega_B, tr.h_B, t)
            scene.show_state(q=q, omega_B=omega, h_B=h, camera_frame="inertial")
            # The same line as `attitude screenshot --caption`
            # (viewer.offline.frames.caption_text).
            caption.text = trajectory_caption(scenario.name, tr, t)

        pose(float(times[0]))  # the first frame is part of the snapshot
        serializer = server.get_scene_serializer()
        dt = 1.0 / fps_
        for k, t in enumerate(times[1:], start=1):
            serializer.insert_sleep(dt)
            pose(float(t))
            if progress is not None:
                progress(k + 1, len(times))
        serializer.insert_sleep(dt)  # hold the last frame one frame before looping
        html = page_titled(serializer.as_html(), f"{scenario.name}: Attitude Lab lesson")
    finally:
        with contextlib.redirect_stdout(io.StringIO()):  # "(viser) Server stopped"
            server.stop()
    return html, len(times)


def export_lesson_page(
    scenario: Scenario | str | os.PathLike[str] | None,
    *,
    out: str | os.PathLike[str],
    fps: float = DEFAULT_FPS,
    playback_s: float = DEFAULT_PLAYBACK_S,
    view: str = "both",
    hidden: Sequence[str] = (),
    progress: Callable[[int, int], None] | None = None,
) -> LessonPage:
    """Propagate ``scenario`` and write its lesson page to ``out`` (.html), atomically.

    ``scenario``: a :class:`~propagation.scenarios.scenario.Scenario`, a preset name or a TOML path
    (``None``: the default preset). One pass of the animation takes ``playback_s`` wall-clock
    seconds at ``fps`` frames per second (so ``speed = duration / playback_s``). ``view``:
    ``"both"``, ``"spacecraft"`` or ``"momentum"``; ``hidden`` as in :func:`build_lesson_html`.
    Raises ``ValueError`` naming the field for
    a bad option or an ``out`` that is not ``.html`` in an existing directory, before any work.
    """
    fps_, play = _validate(fps, playback_s, view, hidden)
    path = Path(out)
    if path.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"out must be an .html file; got {str(path)!r}")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"out: output directory does not exist: {str(parent)!r}")
    scn = resolve_scenario(scenario)
    traj = propagate_scenario(scn)
    html, frames = build_lesson_html(
        scn, traj, fps=fps_, playback_s=play, view=view, hidden=hidden, progress=progress
    )
    atomic_write(path, lambda fh: fh.write(html))
    return LessonPage(
        path=path,
        size_bytes=path.stat().st_size,
        frames=frames,
        fps=fps_,
        playback_s=play,
        speed=float(traj.t[-1]) / play,
    )


def lesson_page_bytes(
    scenario: Scenario,
    trajectory: Trajectory,
    *,
    view: str = "both",
    hidden: Sequence[str] = (),
    cancel: CancelToken | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> bytes:
    """The lesson page of ``attitude export-html`` for ``trajectory`` as UTF-8 bytes.

    ``view`` and ``hidden`` as in :func:`build_lesson_html` (the tab's
    view
    and the elements its display toggles hide). ``cancel`` is checked after every recorded
    pose; ``progress(done, total)`` reports them.
    """

    def step(done: int, total: int) -> None:
        check_cancel(cancel)  # raising here stops the private server (build's finally)
        if progress is not None:
            progress(done, total)

    check_cancel(cancel)
    html, _frames = build_lesson_html(
        scenario, trajectory, view=view, hidden=tuple(hidden), progress=step
    )
    check_cancel(cancel)
    return html.encode("utf-8")
