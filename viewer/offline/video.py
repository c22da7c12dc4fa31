"""Videos of a scenario (.mp4, .gif): frames rendered headless, as ``attitude screenshot`` does.

:func:`render_video` opens one :func:`viewer.offline.screenshot.rendering_session` (the app on a
free
127.0.0.1 port, one headless Chromium page of the video's size, the view framed for it) and asks
it for one frame per video frame, posing the scene at the frame's simulation time. Frames are
encoded as they arrive, never all held in memory for an MP4:

* ``.mp4``: H.264 (``libx264``, ``yuv420p``: what slides and browsers play) through
  ``imageio-ffmpeg``, which bundles its own ffmpeg binary (no system ffmpeg needed). 4:2:0
  chroma needs even sizes, so an odd width or height is refused rather than resized.
* ``.gif``: Pillow (imageio's image backend), each frame quantised to its own 256-colour palette.
  GIF delays are whole hundredths of a second (30 fps plays at 1/0.03 = 33.3 fps), identical
  consecutive frames are merged by Pillow into one longer frame, and the palette frames are held
  until the end, so a GIF is bounded by :data:`GIF_MAX_PIXEL_FRAMES`.

Timing: ``fps * duration_s`` frames (rounded, at least 2). Without ``speed`` they span the whole
run, ``t = 0 .. duration`` evenly, both ends included; with ``speed`` (simulated seconds per
video second) frame ``k`` shows ``t = k * speed / fps``, which must stay within the run. The
output is written atomically (:func:`propagation.io.atomic_path`): on any error, Ctrl-C or
SIGTERM, no file and no ``.part`` is left.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING

from attitude_lab.propagation.io import atomic_path
from attitude_lab.viewer.offline.browser import require_chromium
from attitude_lab.viewer.offline.encode import (
    FORMATS,
    GIF_MAX_PIXEL_FRAMES,
    MAX_FRAMES,
    GifWriter,
    Mp4Writer,
    check_size,
    frame_times,
    positive,
)
from attitude_lab.viewer.offline.frames import add_caption, flatten_rgba, resolve_scenario
from attitude_lab.viewer.offline.screenshot import VIEWS, _silenced, rendering_session

if TYPE_CHECKING:
    from attitude_lab.propagation.scenarios.scenario import Scenario

__all__ = [
    "FORMATS",
    "GIF_MAX_PIXEL_FRAMES",
    "MAX_FRAMES",
    "TextProgress",
    "VideoResult",
    "frame_times",
    "render_video",
]

#: Seconds allowed for the app and the browser to start, and for each frame.
START_TIMEOUT_S = 90.0
FRAME_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class VideoResult:
    """What :func:`render_video` wrote."""

    path: Path
    frames: int
    fps: float
    speed: float  # simulated seconds per video second
    width: int
    height: int
    size_bytes: int
    render_s: float  # wall time of the rendering and encoding [s]


def _check_out(out: str | os.PathLike[str]) -> tuple[Path, str]:
    path = Path(out)
    suffix = path.suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"out must be a {' or '.join(FORMATS)} file; got {str(path)!r}")
    if path.is_dir():
        raise ValueError(f"out: {str(path)!r} is a directory, not a file name")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"out: output directory does not exist: {str(parent)!r}")
    return path, suffix


class TextProgress:
    """A text progress bar: ``label [#####-----]  120/600 frames  3.1 frame/s  ETA 2:35``.

    On a terminal one line is redrawn in place (``\\r``); otherwise (a CI log) a line is printed
    at the first report and at every 10 % (11 lines for a whole run). Call it as
    ``progress(done, total)``; :meth:`close` ends the line.
    """

    def __init__(self, label: str = "rendering", *, stream: IO[str] | None = None) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._first: tuple[float, int] | None = None  # (time, done) of the first call
        self._last_decile = -1
        self._open = False

    def __call__(self, done: int, total: int) -> None:
        total = max(1, int(total))
        done = min(max(0, int(done)), total)
        frac = done / total
        now = _time.monotonic()
        if self._first is None:
            self._first = (now, done)
        # The rate from the first report on: the browser's start-up is not a frame's cost.
        elapsed, counted = now - self._first[0], done - self._first[1]
        rate = counted / elapsed if elapsed > 0 and counted > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else float("nan")
        width = 30
        fill = int(round(frac * width))
        eta_text = f"{int(eta // 60)}:{int(eta % 60):02d}" if math.isfinite(eta) else "--:--"
        line = (
            f"{self.label} [{'#' * fill}{'-' * (width - fill)}] {done:>{len(str(total))}}/"
            f"{total} frames  {rate:.1f} frame/s  ETA {eta_text}"
        )
        if self._tty:
            self.stream.write("\r" + line)
            self._open = True
        else:
            decile = int(frac * 10)
            if decile == self._last_decile:
                return
            self._last_decile = decile
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False


def render_video(
    scenario: Scenario | str | os.PathLike[str] | None,
    *,
    out: str | os.PathLike[str],
    fps: float = 30.0,
    duration_s: float = 20.0,
    speed: float | None = None,
    view: str = "both",
    width: int = 1280,
    height: int = 720,
    caption: bool = False,
    progress: Callable[[int, int], None] | None = None,
    verbose: bool = False,
) -> VideoResult:
    """Render ``scenario`` to a video ``out`` (.mp4 or .gif) in headless Chromium.

    ``scenario``: a :class:`~propagation.scenarios.scenario.Scenario`, a preset name or a TOML path
    (``None``: the default preset). ``fps`` x ``duration_s`` frames (see :func:`frame_times`
    for ``speed``) of ``width`` x ``height`` px showing ``view`` (``"both"``, ``"spacecraft"``,
    ``"momentum"``, ``"poinsot"``). ``caption``: each frame carries the screenshot caption
    (scenario, method, time, ``T``, ``|h|``). ``progress(done, total)`` is called after each
    frame (e.g. a :class:`TextProgress`). ``verbose``: let the viser server print its messages.

    Raises ``ValueError`` naming the field before anything starts (bad option, ``out`` not
    .mp4/.gif or in a missing directory, odd size for .mp4, too many frames);
    :class:`~viewer.offline.browser.BrowserNotFoundError` without Chromium or Playwright;
    ``TimeoutError`` if the browser stops answering (:data:`FRAME_TIMEOUT_S` per frame).
    """
    path, suffix = _check_out(out)
    if view not in VIEWS:
        raise ValueError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
    scn = resolve_scenario(scenario)
    fps_ = positive("fps", fps)
    times = frame_times(float(scn.duration), fps=fps_, duration_s=duration_s, speed=speed)
    check_size(width, height, suffix, len(times))
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401 - fail before starting the browser
        except ModuleNotFoundError as exc:
            raise RuntimeError(
                "writing .mp4 needs the imageio-ffmpeg package: `pip install imageio-ffmpeg`"
            ) from exc
    require_chromium()  # fail before starting a server when there is no browser
    speed_ = float(speed) if speed is not None else float(times[-1]) / max(len(times) - 1, 1) * fps_
    writer_cls = Mp4Writer if suffix == ".mp4" else GifWriter
    started = _time.monotonic()
    quiet = contextlib.nullcontext() if verbose else _silenced()
    with atomic_path(path) as tmp:
        writer = writer_cls(tmp, width=width, height=height, fps=fps_)
        try:
            with (
                quiet,
                rendering_session(
                    scn,
                    width=width,
                    height=height,
                    view=view,
                    deadline=_time.monotonic() + START_TIMEOUT_S,
                ) as renderer,
            ):
                for k, t in enumerate(times):
                    renderer.deadline = _time.monotonic() + FRAME_TIMEOUT_S
                    rgb = flatten_rgba(renderer.render(float(t)))
                    if caption:
                        rgb = add_caption(rgb, renderer.caption(scn.name, float(t)))
                    writer.add(rgb)
                    if progress is not None:
                        progress(k + 1, len(times))
        except BaseException:
            writer.abort()  # then atomic_path removes the .part file
            raise
        writer.close()
    return VideoResult(
        path=path,
        frames=len(times),
        fps=fps_,
        speed=speed_,
        width=int(width),
        height=int(height),
        size_bytes=path.stat().st_size,
        render_s=_time.monotonic() - started,
    )
