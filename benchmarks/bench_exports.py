"""In-app export benchmark: a video from the requesting tab's own frames vs the headless renderer.

Run: ``.venv/bin/python benchmarks/bench_exports.py [--frames 10] [--width 640 --height 360]``.
Duration: start-up of the app and one Chromium (~10 s), then twice ``--frames`` frames.

(a) Video, the same ``--frames`` frames of the default scenario at ``--width`` x ``--height``:

* in-app (:func:`viewer.panels.exports.video_bytes` fed by the tab: ``session.set_time`` then
  ``client.get_render`` of the tab that asked), with the tab already open, as the button does;
* baseline: :func:`viewer.offline.video.render_video` (``attitude video``: its own app and headless
  Chromium, started for the video), in the same process right after.

Printed: wall time of each, seconds per frame, and the ratio baseline / in-app (> 1: the tab's
own frames are faster). The baseline includes starting its browser, which is what a video
costs that way; the per-frame figures are also printed without it.

(b) AEM and lesson page of the default scenario (10 001 samples), against the CSV export of
the same trajectory (:func:`viewer.compute.export.csv_bytes`, the panel's existing export): wall
time
of each and its ratio to the CSV's.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import print_load  # the checkout first on sys.path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests" / "browser"))


def _video(frames: int, width: int, height: int) -> None:
    from attitude_lab.viewer.app import ViewerApp
    from attitude_lab.viewer.offline.browser import launch_browser, start_playwright
    from attitude_lab.viewer.offline.encode import video_bytes
    from attitude_lab.viewer.offline.video import render_video
    from attitude_lab.viewer.server.security import render
    from browser_helpers import open_tab

    app = ViewerApp(port=0)
    app.start()
    pw = start_playwright()
    browser = launch_browser(pw)
    try:
        tab = open_tab(app, browser)
        s = tab.session
        s.wait_ready(60)
        times = np.linspace(0.0, float(s.trajectory.t[-1]), frames)
        s.frame_view(aspect=width / height)

        def frame_at(t: float) -> np.ndarray:
            s.set_time(t)
            return np.asarray(
                render(s.client, height=height, width=width, transport_format="jpeg", timeout=120)
            )

        frame_at(0.0)  # warm: shaders compiled, framing shown (the button does the same)
        t0 = time.perf_counter()
        data = video_bytes(frame_at, times, fmt="mp4", fps=15.0, width=width, height=height)
        in_app = time.perf_counter() - t0
        tab.page.close()
    finally:
        browser.close()
        pw.stop()
        app.stop()
    print(f"(a) video, {frames} frames at {width}x{height} (default scenario)")
    print(f"  in-app (tab's own frames): {in_app:7.2f} s  {in_app / frames:6.3f} s/frame  "
          f"{len(data) / 1e3:.0f} kB")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = render_video(
            None,
            out=os.path.join(tmp, "v.mp4"),
            fps=15.0,
            duration_s=frames / 15.0,
            width=width,
            height=height,
        )
        headless = time.perf_counter() - t0
    print(f"  headless (attitude video): {headless:7.2f} s  {headless / frames:6.3f} s/frame  "
          f"{res.size_bytes / 1e3:.0f} kB (start-up of app and browser included)")  # fmt: skip
    print(f"  ratio headless / in-app: {headless / in_app:.2f}x")


def _files() -> None:
    from attitude_lab.propagation.scenarios.scenario import load_scenario, propagate_scenario
    from attitude_lab.viewer.compute.export import aem_bytes, csv_bytes
    from attitude_lab.viewer.offline.lesson_page import lesson_page_bytes

    scn = load_scenario("seed_torque_free")
    traj = propagate_scenario(scn)

    def best(fn, n=3) -> float:
        out = []
        for _ in range(n):
            t0 = time.perf_counter()
            fn()
            out.append(time.perf_counter() - t0)
        return min(out)

    t_csv = best(lambda: csv_bytes(traj))
    t_aem = best(lambda: aem_bytes(scn, traj))
    t_html = best(lambda: lesson_page_bytes(scn, traj), n=1)
    print(f"(b) files of the default scenario ({len(traj)} samples), best of 3 (page: 1)")
    print(f"  CSV (baseline)  {t_csv * 1e3:8.0f} ms")
    print(f"  AEM             {t_aem * 1e3:8.0f} ms  {t_aem / t_csv:.2f}x CSV")
    print(f"  lesson page     {t_html * 1e3:8.0f} ms  {t_html / t_csv:.2f}x CSV")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=10)
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=360)
    p.add_argument("--part", choices=("a", "b", "both"), default="both")
    args = p.parse_args()
    print_load()
    print(f"load average at start: {os.getloadavg()[0]:.1f}")
    if args.part in ("b", "both"):
        _files()
    if args.part in ("a", "both"):
        _video(args.frames, args.width, args.height)


if __name__ == "__main__":
    main()
