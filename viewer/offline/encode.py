"""Video frame times and encoders (MP4 through imageio-ffmpeg, GIF through Pillow).

Shared by ``attitude video`` (:mod:`viewer.offline.video`, frames from a headless browser) and
the tab's video export (:mod:`viewer.panels.exports`, frames from the tab's own browser): both
encode frames as they arrive, never all held in memory for an MP4. The encoders' libraries are
imported when a video is written (optional heavy dependencies).
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from attitude_lab.propagation.core.limits import CancelToken, check_cancel
from attitude_lab.viewer.offline.frames import flatten_rgba

__all__ = [
    "VIDEO_FORMATS",
    "VIDEO_FPS",
    "VIDEO_HEIGHT",
    "VIDEO_WIDTH",
    "FORMATS",
    "GIF_MAX_PIXEL_FRAMES",
    "MAX_FRAMES",
    "MAX_SIDE",
    "GifWriter",
    "Mp4Writer",
    "check_size",
    "frame_times",
    "video_bytes",
]

#: The tab's video export (viewer.panels.exports): formats, and a default video small enough
#: to render in seconds on a shared server (one render per frame).
VIDEO_FORMATS = ("mp4", "gif")
VIDEO_WIDTH = 640
VIDEO_HEIGHT = 360
VIDEO_FPS = 15.0
MAX_SIDE = 4096  # px; Chromium's headless canvas and SwiftShader get slow/unstable beyond this
FORMATS = (".mp4", ".gif")
MAX_FPS = 120.0
#: At most this many frames (10 min at 30 fps): a bound on the render time (each frame is a
#: software-rendered WebGL frame; benchmarks/bench_exports.py times them, docs/benchmarks.md).
MAX_FRAMES = 18_000
#: A GIF keeps its palette frames (1 byte per pixel) until it is written: 250 MB at most.
GIF_MAX_PIXEL_FRAMES = 250_000_000
#: H.264 quality on imageio-ffmpeg's 0-10 scale (10 best): sharp lines, files of a few MB.
MP4_QUALITY = 8.0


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
        positive(name, value)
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
    positive("speed", speed)
    last = (n - 1) * float(speed) / float(fps)
    if last > float(duration) * (1.0 + 1e-12):
        raise ValueError(
            f"speed {speed:g} x duration_s {duration_s:g} covers {last:g} s of simulated time, "
            f"more than the scenario's duration {duration:g} s: lower speed or duration_s "
            f"(or leave speed out to span the whole run)"
        )
    return np.minimum(np.arange(n) * (float(speed) / float(fps)), float(duration))


def positive(name: str, value: Any) -> float:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be a positive finite number; got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number; got {value!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a positive finite number; got {value!r}")
    return x


def check_size(width: Any, height: Any, suffix: str, frames: int) -> None:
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


class Mp4Writer:
    def __init__(self, path: Path, *, width: int, height: int, fps: float) -> None:
        import imageio_ffmpeg  # optional heavy (bundled ffmpeg): imported by an MP4 only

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


class GifWriter:
    def __init__(self, path: Path, *, width: int, height: int, fps: float) -> None:
        self._path = path
        self._fps = fps
        self._frames: list[Any] = []

    def add(self, rgb: np.ndarray) -> None:
        from PIL import Image  # optional heavy (imageio's image backend): a GIF only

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


def video_bytes(
    frame_at: Callable[[float], np.ndarray],
    times: Sequence[float] | np.ndarray,
    *,
    fmt: str = "mp4",
    fps: float = VIDEO_FPS,
    width: int = VIDEO_WIDTH,
    height: int = VIDEO_HEIGHT,
    cancel: CancelToken | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> bytes:
    """Encode ``frame_at(t)`` for each of ``times`` [s] as an MP4 (H.264, ``yuv420p``) or GIF.

    ``frame_at`` returns an ``(height, width, 3|4)`` uint8 frame (RGBA is composited over
    white). The encoders are those of ``attitude video`` (:mod:`viewer.offline.video`); the
    file is written in a temporary directory, removed on any exit. ``cancel`` is checked
    before every frame, ``progress(done, total)`` called after each. Raises ``ValueError``
    naming the field for an unknown format, an odd MP4 size or a frame of the wrong shape.
    """
    if fmt not in VIDEO_FORMATS:
        raise ValueError(f"video format must be one of {', '.join(VIDEO_FORMATS)}; got {fmt!r}")
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive finite number; got {fps!r}")
    n = len(times)
    if n < 1:
        raise ValueError("times must hold at least one frame time")
    check_size(width, height, "." + fmt, n)
    writer_cls = Mp4Writer if fmt == "mp4" else GifWriter
    with tempfile.TemporaryDirectory(prefix="attitude-video-") as tmp:
        path = Path(tmp) / f"video.{fmt}"
        writer = writer_cls(path, width=width, height=height, fps=float(fps))
        try:
            for k, t in enumerate(times):
                check_cancel(cancel)
                rgb = flatten_rgba(np.asarray(frame_at(float(t))))
                if rgb.shape != (height, width, 3):
                    raise ValueError(
                        f"frame {k} has shape {rgb.shape}; expected ({height}, {width}, 3)"
                    )
                writer.add(rgb)
                if progress is not None:
                    progress(k + 1, n)
            check_cancel(cancel)
        except BaseException:
            writer.abort()
            raise
        writer.close()
        return path.read_bytes()
