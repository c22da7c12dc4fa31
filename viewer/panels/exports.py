"""The panel's extra exports: CCSDS AEM, the lesson page (HTML) and a video of the playback.

Three buttons in the panel's Export folder (:func:`add_exports_panel`), each a one-click
download built on the tab's export thread (``TabExports.start``: one export per tab, a
repeated click merged into the running one, its memory reserved in the server's
:class:`~viewer.compute.budget.MemoryLedger` first and refused with a message when over budget):

* ``Download AEM``: the trajectory on screen as a CCSDS AEM, the writer of ``attitude propagate
  --out run.aem`` (:func:`propagation.io.aem.write_aem`, same arguments as the command).
* ``Download lesson page (HTML)``: the page of ``attitude export-html``
  (:func:`viewer.offline.lesson_page.build_lesson_html`), with the tab's view and display toggles.
* ``Download video``: MP4 (H.264) or GIF of the playback, :data:`VIDEO_FPS` frames per second
  for the panel's ``Video length [s]`` (default :data:`VIDEO_DURATION_S`), :data:`VIDEO_WIDTH`
  x :data:`VIDEO_HEIGHT` px, spanning the whole run. The frames are the requesting tab's
  own: the export poses the tab's scene at each frame's time and asks that browser for a
  render (``client.get_render``), so no second browser starts (``benchmarks/bench_exports.py``
  measures it against the headless renderer of ``attitude video``). The tab shows the frames
  as they are taken; its time and playback state come back afterwards.

Each export is built in a temporary directory that is removed on any exit, so nothing
half-written is ever sent or left behind; the ``Cancel export`` button (shown while one runs)
and a closing tab stop it within one chunk (:data:`propagation.io.aem.CANCEL_EVERY` samples, one
recorded pose or one video frame).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from attitude_lab.propagation.core.limits import CancelToken, PropagationCancelled
from attitude_lab.viewer.compute.budget import EXPORT_BYTES_PER_SAMPLE
from attitude_lab.viewer.compute.export import AemExport
from attitude_lab.viewer.compute.text import md
from attitude_lab.viewer.offline.encode import (
    VIDEO_FORMATS,
    VIDEO_FPS,
    VIDEO_HEIGHT,
    VIDEO_WIDTH,
    frame_times,
    video_bytes,
)
from attitude_lab.viewer.offline.lesson_page import lesson_page_bytes
from attitude_lab.viewer.panels.tab_port import TabPort
from attitude_lab.viewer.server.security import render

if TYPE_CHECKING:
    from attitude_lab.propagation.core.trajectory import Trajectory
    from attitude_lab.propagation.scenarios.scenario import Scenario

__all__ = [
    "AEM_BYTES_PER_SAMPLE",
    "EXPORT_LABELS",
    "LESSON_PAGE_BYTES",
    "VIDEO_DURATION_S",
    "VIDEO_FORMATS",
    "VIDEO_FPS",
    "VIDEO_HEIGHT",
    "VIDEO_WIDTH",
    "AnyOf",
    "ExportsPanel",
    "add_exports_panel",
    "video_export_bytes",
]

log = logging.getLogger(__name__)

#: Stable labels of the export controls (the browser tests' contract).
EXPORT_LABELS = {
    "aem": "Download AEM",
    "html": "Download lesson page (HTML)",
    "video": "Download video",
    "video_format": "Video format",
    "video_length": "Video length [s]",
    "cancel": "Cancel export",
}
VIDEO_DURATION_S = 8.0
#: Range of the panel's video length [s] (at VIDEO_FPS: 15 .. 900 frames).
VIDEO_LENGTH_RANGE = (1.0, 60.0)
#: Seconds one frame of the tab's browser may take (a hidden tab does not render; a loaded
#: machine renders a software-WebGL frame in seconds).
FRAME_TIMEOUT_S = 60.0
#: Peak bytes per sample of an AEM export: tracemalloc peak of ``write_aem`` is ~580 B
#: per sample (tag arithmetic, lines, text), plus the bytes read back; the CSV price covers it.
AEM_BYTES_PER_SAMPLE = EXPORT_BYTES_PER_SAMPLE
#: Memory a lesson page export is priced at: a private viser server recording ~500 poses
#: (tracemalloc peak 37 MiB for the default scenario) and the ~1 MB page, with a margin.
LESSON_PAGE_BYTES = 64 * 2**20
#: Memory of an MP4 export besides its frames: one frame, ffmpeg's pipe, the encoded file.
_VIDEO_BASE_BYTES = 32 * 2**20
#: A progress update at most this often [s] (each one is a GUI message to the tab).
_PROGRESS_INTERVAL_S = 0.2


class AnyOf:
    """A cancel token that is set when any of ``tokens`` is (the tab closing, the button)."""

    def __init__(self, *tokens: CancelToken) -> None:
        self._tokens = tokens

    def is_set(self) -> bool:
        return any(t.is_set() for t in self._tokens)


# --------------------------------------------------------------------------------------------
# The exports (pure: a trajectory or a frame source in, bytes out)
# --------------------------------------------------------------------------------------------


def video_export_bytes(fmt: str, *, width: int, height: int, frames: int) -> int:
    """Memory a video export is priced at [bytes]: a GIF holds one palette byte per pixel of
    every frame until it is written (Pillow), an MP4 streams its frames to ffmpeg."""
    base = _VIDEO_BASE_BYTES + 4 * width * height
    if fmt == "gif":
        return base + int(1.25 * width * height * frames)
    return base


# --------------------------------------------------------------------------------------------
# The panel and its controller
# --------------------------------------------------------------------------------------------


#: Tooltips of the export controls (viser ``hint``), by label (merged into viewer.panels.hints).
EXPORT_HINTS: dict[str, str] = {
    EXPORT_LABELS["aem"]: (
        "Download the trajectory on screen as a CCSDS AEM (KVN, ADM 2.0): q_BN as Q1 Q2 Q3 QC "
        "from EME2000 to SC_BODY_1, as `attitude propagate --out run.aem`."
    ),
    EXPORT_LABELS["html"]: (
        "Download one self-contained HTML page that plays this animation offline (as "
        "`attitude export-html`), with this tab's view and display toggles."
    ),
    EXPORT_LABELS["video_format"]: (
        "File type of Download video: mp4 (H.264, small) or gif (plays anywhere, large; long "
        "GIFs are refused)."
    ),
    EXPORT_LABELS["video_length"]: (
        f"Length of the video [s] at {VIDEO_FPS:g} frames per second; it always spans the "
        "whole run. Each frame is rendered by this tab."
    ),
    EXPORT_LABELS["video"]: (
        f"Render the playback in this tab ({VIDEO_WIDTH} x {VIDEO_HEIGHT} px) and download it; "
        "the tab shows the frames while it records."
    ),
    EXPORT_LABELS["cancel"]: "Stop the running export; nothing is downloaded.",
}


def add_exports_panel(gui: Any) -> dict[str, Any]:
    """Add the export buttons (inside the caller's Export folder); returns their handles:
    ``aem``, ``html``, ``video_format``, ``video_length``, ``video``, ``progress``,
    ``cancel``."""
    L, H = EXPORT_LABELS, EXPORT_HINTS
    return {
        "aem": gui.add_button(L["aem"], icon="file-export", hint=H[L["aem"]]),
        "html": gui.add_button(L["html"], icon="world", hint=H[L["html"]]),
        "video_format": gui.add_dropdown(
            L["video_format"],
            VIDEO_FORMATS,
            initial_value=VIDEO_FORMATS[0],
            hint=H[L["video_format"]],
        ),
        "video_length": gui.add_slider(
            L["video_length"],
            min=VIDEO_LENGTH_RANGE[0],
            max=VIDEO_LENGTH_RANGE[1],
            step=1.0,
            initial_value=VIDEO_DURATION_S,
            hint=H[L["video_length"]],
        ),
        "video": gui.add_button(L["video"], icon="movie", hint=H[L["video"]]),
        "progress": gui.add_progress_bar(0.0, visible=False, animated=False),
        "cancel": gui.add_button(L["cancel"], icon="x", visible=False, hint=H[L["cancel"]]),
    }


class ExportsPanel:
    """Wires the export buttons of one :class:`~viewer.tab.session.Session` (created by it).

    A click reads what the tab shows (trajectory, scenario, view, toggles) under the session's
    lock and hands a job to the session's export thread; the job builds the bytes, reports
    progress on the panel's bar and sends the download (``save_immediately``, as the CSV).
    """

    def __init__(self, session: TabPort) -> None:
        self._session = session
        self.handles: dict[str, Any] = session.gui.extra.get("exports", {})
        self._stop = threading.Event()  # the Cancel button's token for the running export
        self.last_error: str | None = None
        self.last_video_s = float("nan")  # wall time of the last finished video [s]
        h = self.handles
        if not h:
            return  # a panel without the buttons (an older build_gui): nothing to wire
        h["aem"].on_click(lambda _e: self.download_aem())
        h["html"].on_click(lambda _e: self.download_lesson_page())
        h["video"].on_click(lambda _e: self.download_video())
        h["cancel"].on_click(lambda _e: self._stop.set())

    # ---- progress on the panel (export thread) ---------------------------------------------

    def _progress(self, label: str) -> Callable[[int, int], None]:
        last = [-math.inf]

        def report(done: int, total: int) -> None:
            now = time.monotonic()
            if done < total and now - last[0] < _PROGRESS_INTERVAL_S:
                return
            last[0] = now
            bar = self.handles.get("progress")
            if bar is not None:
                bar.value = 100.0 * done / max(total, 1)
            self._session.gui.status.content = md(
                "{label}: {done}/{total}", label=label, done=done, total=total
            )

        return report

    def _begin(self) -> None:
        self._stop.clear()
        for key, shown in (("progress", True), ("cancel", True)):
            if key in self.handles:
                self.handles[key].visible = shown
        if "progress" in self.handles:
            self.handles["progress"].value = 0.0

    def _end(self) -> None:
        for key in ("progress", "cancel"):
            if key in self.handles:
                self.handles[key].visible = False

    def _run(
        self,
        build: Callable[[CancelToken], bytes],
        *,
        name: str,
        nbytes: int,
        what: str,
    ) -> None:
        """Start ``build`` as the tab's export; send its bytes as ``name`` when it finishes."""
        s = self._session

        def job(cancel: CancelToken) -> None:
            token = AnyOf(cancel, self._stop)
            try:
                self._begin()
                data = build(token)
                if not token.is_set():
                    s.client.send_file_download(name, data, save_immediately=True)
                    s.gui.status.content = md(
                        "Exported {name} ({mb:.2f} MB)", name=name, mb=len(data) / 1e6
                    )
            except PropagationCancelled:
                if not cancel.is_set():  # the button, not a closing tab
                    s.gui.status.content = md(
                        "{what} was cancelled", what=f"{what[0].upper()}{what[1:]}"
                    )
            except (ValueError, RuntimeError, TimeoutError, OSError) as exc:
                self.last_error = f"{what} failed: {exc}"
                s.refuse_input(self.last_error)
            finally:
                self._end()

        s.exports.start(job, nbytes, what)  # its memory reserved until the job returns

    # ---- the three exports -----------------------------------------------------------------

    def _shown(self) -> tuple[Scenario, Trajectory] | None:
        s = self._session
        with s.lock:
            if s.trajectory is None or s.closed:
                return None
            return s.scenario, s.trajectory

    def download_aem(self) -> None:
        """The trajectory on screen as ``NAME.aem``."""
        shown = self._shown()
        if shown is None:
            return
        scn, traj = shown
        s = self._session
        self._run(
            lambda cancel: s.exports.run(AemExport(scn, traj), cancel),
            name=f"{scn.name}.aem",
            nbytes=len(traj) * AEM_BYTES_PER_SAMPLE,
            what="this AEM export",
        )

    def download_lesson_page(self) -> None:
        """The lesson page of the trajectory on screen, with the tab's view and toggles."""
        shown = self._shown()
        if shown is None:
            return
        scn, traj = shown
        s = self._session
        with s.lock:
            view = s.view
            hidden = [k for k, box in s.gui.display.items() if not bool(box.value)]
        report = self._progress("Recording the lesson page")
        self._run(
            lambda cancel: lesson_page_bytes(
                scn, traj, view=view, hidden=hidden, cancel=cancel, progress=report
            ),
            name=f"{scn.name}_lesson.html",
            nbytes=LESSON_PAGE_BYTES,
            what="this lesson page export",
        )

    def video_length_s(self) -> float:
        """The panel's video length [s] (:data:`VIDEO_DURATION_S` without the slider)."""
        box = self.handles.get("video_length")
        try:
            length = float(box.value) if box is not None else VIDEO_DURATION_S
        except (TypeError, ValueError):
            length = VIDEO_DURATION_S
        lo, hi = VIDEO_LENGTH_RANGE
        return min(max(length, lo), hi) if math.isfinite(length) else VIDEO_DURATION_S

    def video_times(self, duration: float) -> np.ndarray:
        """``(n,)`` frame times [s]: the whole run ``0 .. duration`` in the panel's video
        length at :data:`VIDEO_FPS`."""
        return frame_times(duration, fps=VIDEO_FPS, duration_s=self.video_length_s())

    def download_video(self) -> None:
        """A video of the playback, rendered by this tab's browser, as ``NAME.mp4``/``.gif``."""
        shown = self._shown()
        if shown is None:
            return
        scn, traj = shown
        fmt = str(self.handles["video_format"].value) if self.handles else "mp4"
        if fmt not in VIDEO_FORMATS:
            fmt = "mp4"
        times = self.video_times(float(traj.t[-1]))
        width, height = VIDEO_WIDTH, VIDEO_HEIGHT
        s = self._session
        nbytes = video_export_bytes(fmt, width=width, height=height, frames=len(times))
        if nbytes > s.tab_budget:  # the ledger's own hint is about the trajectory
            s.refuse_input(
                f"a {fmt.upper()} of {len(times)} frames at {width}x{height} needs "
                f"~{nbytes / 2**20:.0f} MiB, above this server's limit of "
                f"{s.tab_budget / 2**20:.0f} MiB per tab: choose mp4 or a shorter "
                f"{EXPORT_LABELS['video_length']}"
            )
            return
        report = self._progress("Rendering the video")

        def build(cancel: CancelToken) -> bytes:
            started = time.monotonic()
            with s.lock:
                t_before, playing_before = s.clock.t, s.clock.playing
            s.frame_view(aspect=width / height)  # framed for the video, as `attitude video`
            warm = [False]

            def frame_at(t: float) -> np.ndarray:
                s.set_time(t)  # pauses; returns once the loop has sent the pose
                if not warm[0]:  # shaders compiled and the framing shown before the first
                    render(s.client, height=height, width=width, timeout=FRAME_TIMEOUT_S)
                    warm[0] = True
                return np.asarray(
                    render(
                        s.client,
                        height=height,
                        width=width,
                        transport_format="jpeg",
                        timeout=FRAME_TIMEOUT_S,
                    )
                )

            try:
                data = video_bytes(
                    frame_at,
                    times,
                    fmt=fmt,
                    fps=VIDEO_FPS,
                    width=width,
                    height=height,
                    cancel=cancel,
                    progress=report,
                )
            finally:
                if not s.closed:
                    s.frame_view(aspect=None)
                    s.set_time(t_before)
                    if playing_before:
                        s.set_playing(True)
            self.last_video_s = time.monotonic() - started
            return data

        self._run(
            build,
            name=f"{scn.name}.{fmt}",
            nbytes=nbytes,
            what="this video export",
        )
