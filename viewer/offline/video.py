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

import math
import os
import sys
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

import numpy as np
from attitude_lab.propagation.io import atomic_path
from attitude_lab.viewer.offline.screenshot import (
    MAX_SIDE,
    VIEWS,
    _resolve_scenario,
    _silenced,
    add_caption,
    flatten_rgba,
    rendering_session,
)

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

FORMATS = (".mp4", ".gif")
MAX_FPS = 120.0
#: At most this many frames (10 min at 30 fps): a bound on the render time (each frame is a
#: software-rendered WebGL frame; benchmarks/bench_exports.py times them, docs/benchmarks.md).
MAX_FRAMES = 18_000
#: A GIF keeps its palette frames (1 byte per pixel) until it is written: 250 MB at most.
GIF_MAX_PIXEL_FRAMES = 250_000_000
#: Seconds allowed for the app and the browser to start, and for each frame.
START_TIMEOUT_S = 90.0
FRAME_TIMEOUT_S = 30.0
#: H.264 quality on imageio-ffmpeg's 0-10 scale (10 best): sharp lines, files of a few MB.
MP4_QUALITY = 8.0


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


def frame_times(
    duration: float, *, fps: float, duration_s: float, speed: float | None = None
) -> np.ndarray:
    """``(n,)`` simulation times [s] of the video's frames, ``n = round(fps * duration_s)``.

    ``duration``: the run's length [s]. ``speed=None`` spans ``0 .. duration`` (both ends);
    otherwise frame ``k`` is at ``k * speed / fps`` and the last must be ``<= duration``.
    Raises ``ValueError`` naming the field for a value that is not a positive finite number,
    ``fps`` above :data:`MAX_FPS`, more than :data:`MAX_FRAMES` frames, or a ``speed`` that
    runs past the end.
    """
    for name, value in (("fps", fps), ("duration_s", duration_s), ("duration", duration)):
        _positive(name, value)
    if fps > MAX_FPS:
        raise ValueError(f"fps must be at most {MAX_FPS:g} frames per second; got {fps!r}")
    n = max(2, int(round(fps * duration_s)))
    if n > MAX_FRAMES:
        raise ValueError(
            f"fps x duration_s must be at most {MAX_FRAMES} frames; "
            f"got {fps:g} x {duration_s:g} = {n}"
        )
    if speed is None:
        return np.linspace(0.0, float(duration), n)
    _positive("speed", speed)
    last = (n - 1) * float(speed) / float(fps)
    if last > float(duration) * (1.0 + 1e-12):
        raise ValueError(
            f"speed {speed:g} x duration_s {duration_s:g} covers {last:g} s of simulated time, "
            f"more than the scenario's duration {duration:g} s: lower speed or duration_s "
            f"(or leave speed out to span the whole run)"
        )
    return np.minimum(np.arange(n) * (float(speed) / float(fps)), float(duration))


def _positive(name: str, value: Any) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a positive finite number; got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number; got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a positive finite number; got {value!r}")
    return x


def _check_size(width: Any, height: Any, suffix: str, frames: int) -> None:
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise ValueError(f"{name} must be an integer number of pixels; got {value!r}")
        if not 16 <= value <= MAX_SIDE:
            raise ValueError(f"{name} must be in 16..{MAX_SIDE} px; got {value}")
        if suffix == ".mp4" and value % 2:
            raise ValueError(
                f"{name} must be even for an .mp4 (H.264 with 4:2:0 chroma); got {value}"
            )
    if suffix == ".gif" and width * height * frames > GIF_MAX_PIXEL_FRAMES:
        raise ValueError(
            f"a .gif of {frames} frames at {width}x{height} holds "
            f"{width * height * frames / 1e6:.0f} MB of frames (at most "
            f"{GIF_MAX_PIXEL_FRAMES / 1e6:.0f} MB): use .mp4, fewer frames or a smaller size"
        )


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


class _Mp4Writer:
    def __init__(self, path: Path, *, width: int, height: int, fps: float) -> None:
        import imageio_ffmpeg

        self._gen = imageio_ffmpeg.write_frames(
            str(path),
            (width, height),
            fps=fps,
            codec="libx264",
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            quality=MP4_QUALITY,
            macro_block_size=1,  # sizes are checked even; never let it resize the frames
            ffmpeg_log_level="error",
            # The temporary name ends in .part: name the container, not the extension.
            output_params=["-f", "mp4"],
        )
        self._gen.send(None)

    def add(self, rgb: np.ndarray) -> None:
        self._gen.send(np.ascontiguousarray(rgb, dtype=np.uint8))

    def close(self) -> None:
        self._gen.close()  # closes ffmpeg's stdin and waits for it to finish the file

    abort = close  # the file is discarded by atomic_path; ffmpeg must exit all the same


class _GifWriter:
    def __init__(self, path: Path, *, width: int, height: int, fps: float) -> None:
        self._path = path
        self._fps = fps
        self._frames: list[Any] = []

    def add(self, rgb: np.ndarray) -> None:
        from PIL import Image

        image = Image.fromarray(np.ascontiguousarray(rgb, dtype=np.uint8))
        # Octree quantisation: fast, and good enough for flat-shaded scenes on white.
        self._frames.append(image.quantize(colors=256, method=Image.Quantize.FASTOCTREE))

    def abort(self) -> None:
        self._frames.clear()

    def close(self) -> None:
        first, *rest = self._frames
        first.save(
            self._path,
            format="GIF",
            save_all=True,
            append_images=rest,
            duration=1000.0 / self._fps,
            loop=0,
            disposal=1,
        )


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
    import contextlib

    from attitude_lab.viewer.offline.browser import require_chromium

    path, suffix = _check_out(out)
    if view not in VIEWS:
        raise ValueError(f"view must be one of {', '.join(VIEWS)}; got {view!r}")
    scn = _resolve_scenario(scenario)
    fps_ = _positive("fps", fps)
    times = frame_times(float(scn.duration), fps=fps_, duration_s=duration_s, speed=speed)
    _check_size(width, height, suffix, len(times))
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401 - fail before starting the browser
        except ModuleNotFoundError as exc:
            raise RuntimeError(
                "writing .mp4 needs the imageio-ffmpeg package: `pip install imageio-ffmpeg`"
            ) from exc
    require_chromium()  # fail before starting a server when there is no browser
    speed_ = float(speed) if speed is not None else float(times[-1]) / max(len(times) - 1, 1) * fps_
    writer_cls = _Mp4Writer if suffix == ".mp4" else _GifWriter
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
