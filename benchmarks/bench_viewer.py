"""Viewer benchmark: GUI-change latency and pose-update rate, with real headless Chromium tabs.

Run: ``.venv/bin/python benchmarks/bench_viewer.py [--samples 5] [--tabs 10] [--seconds 4]
[--part a|b|both]``. Everything is measured in this one process, against baselines measured in
the same run. Duration: (a) ~20 s; (b) is dominated by loading 10 app pages in software-rendered
Chromium (~5 s of CPU each), 1-2 minutes on the shared 2-core machine (``--tabs 4`` is quicker).

(a) Change latency on the default scenario, tab paused (playback would add its own load):

* ``session.apply(principal_moments=...)`` (the GUI callback's path without the browser), and
* typing the value into the "I3 [kg m^2]" number box of the page (Playwright ``fill`` of the
  focused box, timed from the fill), so the change travels browser -> websocket -> server like
  a user's.

For each: the wall time from the change to ``session.generation`` incrementing (polled every
millisecond) and the app's own ``session.last_update_latency_s`` (change recorded -> scene
update sent). Median of ``--samples``. Baseline: the compute alone
(:func:`viewer.compute.display.prepare_display` of the same scenario, in this process); printed
ratio =
latency / compute.

(b) Pose-update rate with 1 and with ``--tabs`` connected tabs, all playing, 320 x 180
viewports (software WebGL on 2 shared cores: the pages' rendering competes with the server).
Tabs are opened paused (``session.set_time``) and then all started with their "Play" button,
clicked through the browser, so loading tabs doesn't disturb the ones being measured:

* client side, in each page: an init script wraps ``window.Worker`` (viser decodes the
  websocket in a worker and posts each frame's messages to the page as a "message_batch") and
  counts the batches and the ``SetOrientationMessage`` s for the body node ``/sc/body`` the
  page's main thread receives, timed with the page's clock (``performance.now``); read with
  ``page.evaluate`` at the start and end of the window, all pages concurrently (Playwright's
  async API), so a slow read does not bias the rate;
* server side: ``session.pose_updates`` (animation frames the app sent) per second.

Printed per tab (median and minimum over tabs) with two ratios: to the 30 Hz target, and
``--tabs`` tabs to 1 tab (the 1-tab rate measured in the same run).
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import numpy as np
from _common import print_load, wait_until  # the checkout first on sys.path
from attitude_lab.viewer.panels.gui import LABELS
from browser_helpers import control_input, open_tab

TARGET_HZ = 30.0
BODY_NODE = "/sc/body"
I3 = LABELS["moments"][2]
SMALL_VIEWPORT = {"width": 320, "height": 180}
SETTLE_S = 2.0  # after "Play", before counting: first frames, shader compiles

# In-page counter (see the module docstring, (b)).
POSE_COUNTER_JS = """
(() => {
  const NativeWorker = window.Worker;
  const counts = { batches: 0, poses: 0 };
  window.__attitude = counts;
  class CountingWorker extends NativeWorker {
    constructor(...args) {
      super(...args);
      this.addEventListener("message", (event) => {
        const data = event.data;
        if (!data || data.type !== "message_batch") return;
        counts.batches += 1;
        for (const m of data.messages) {
          const pose = m.type === "SetOrientationMessage" && m.name === "BODY_NODE";
          if (pose) counts.poses += 1;
        }
      });
    }
  }
  window.Worker = CountingWorker;
})();
""".replace("BODY_NODE", BODY_NODE)
READ_COUNTS_JS = "() => [window.__attitude.batches, window.__attitude.poses, performance.now()]"


def bench_latency(app: Any, browser: Any, samples: int) -> None:
    from attitude_lab.propagation.scenarios.scenario import DEFAULT_PRESET, load_scenario
    from attitude_lab.viewer.compute.display import prepare_display

    print(f"(a) change -> new trajectory shown, default scenario ({DEFAULT_PRESET}), tab paused")
    scenario = load_scenario(DEFAULT_PRESET)
    prepare_display(scenario)  # warm-up (numba compile, caches)
    compute = []
    for _ in range(samples):
        t0 = time.perf_counter()
        prepare_display(scenario)
        compute.append(time.perf_counter() - t0)
    base = statistics.median(compute)
    print(f"    baseline compute (prepare_display in-process): median {base * 1e3:.1f} ms")

    tab = open_tab(app, browser)
    session, page = tab.session, tab.page
    i3 = float(session.gui.moments[2].value)
    moments = [float(h.value) for h in session.gui.moments]
    rows = []
    for path in ("session.apply", "browser input"):
        wall, latency = [], []
        for k in range(samples):
            value = (
                round(i3 * (1.02 + 0.01 * k), 3)
                if path == "session.apply"
                else round(i3 * (0.98 - 0.01 * k), 3)
            )
            session.wait_ready(timeout=60)
            gen = session.generation
            if path == "session.apply":
                t0 = time.perf_counter()
                session.apply(principal_moments=(moments[0], moments[1], value))
            else:
                box = control_input(page, I3)
                box.click()  # focus the number box: outside the timing
                t0 = time.perf_counter()
                box.fill(str(value))  # one input event with the whole value, as a paste
            t1 = wait_until(lambda gen=gen: session.generation > gen)
            wall.append(t1 - t0)
            latency.append(session.last_update_latency_s)
            if path != "session.apply":
                box.press("Enter")
        rows.append((path, statistics.median(wall), statistics.median(latency)))
    for path, wall, latency in rows:
        print(
            f"    {path:14s}: wall to generation+1 median {wall * 1e3:7.1f} ms "
            f"({wall / base:5.1f} x compute), last_update_latency_s median {latency * 1e3:7.1f} ms"
        )
    print(
        "    (browser input: from Playwright's fill() of the focused number box, so it includes "
        "the page's input handling and the websocket; "
        f"ratio browser/apply = {rows[1][1] / rows[0][1]:.1f})"
    )
    page.close()
    wait_until(lambda: tab.client_id not in app.sessions, timeout=10)


async def _open_paused_tabs(app: Any, context: Any, n: int) -> tuple[list[Any], list[Any]]:
    """Open ``n`` tabs concurrently in ``context``, each paused as soon as its session exists.

    Paused tabs are idle (viser renders on demand), so opening many tabs doesn't compete with
    tabs already playing. Returns their sessions and pages once all are computed.
    """
    import asyncio

    seen = frozenset(app.sessions)

    async def one() -> Any:
        page = await context.new_page()
        await page.goto(app.url, timeout=120_000, wait_until="commit")
        return page

    pages = list(await asyncio.gather(*(one() for _ in range(n))))

    def sessions_up() -> list[Any]:
        found, excluded = [], set(seen)
        for _ in range(n):
            s = app.wait_for_session(timeout=120, exclude=frozenset(excluded))
            s.set_time(0.0)  # pause (public API); the browser's Play button resumes it
            excluded.add(s.client.client_id)
            found.append(s)
        for s in found:
            s.wait_ready(timeout=120)
        return found

    sessions = await asyncio.to_thread(sessions_up)
    play = LABELS["play"]
    await asyncio.gather(
        *(p.get_by_role("button", name=play, exact=True).wait_for(timeout=120_000) for p in pages)
    )
    return sessions, pages


async def _play_all(sessions: list[Any], pages: list[Any], settle: float) -> None:
    """Click "Play" in every page (through the browser), wait until all play, let them settle."""
    import asyncio

    play = LABELS["play"]
    await asyncio.gather(
        *(p.get_by_role("button", name=play, exact=True).click(timeout=120_000) for p in pages)
    )
    deadline = time.monotonic() + 60.0
    while not all(s.playing for s in sessions):
        if time.monotonic() > deadline:
            raise TimeoutError("tabs did not start playing")
        await asyncio.sleep(0.05)
    await asyncio.sleep(settle)


async def _rates(sessions: list[Any], pages: list[Any], seconds: float) -> dict[str, list]:
    """Per-tab rates [Hz] over about ``seconds``: in-page batches and poses, server sends."""
    import asyncio

    srv0 = [(s.pose_updates, time.perf_counter()) for s in sessions]
    page0 = await asyncio.gather(*(p.evaluate(READ_COUNTS_JS) for p in pages))
    await asyncio.sleep(seconds)
    srv1 = [(s.pose_updates, time.perf_counter()) for s in sessions]
    page1 = await asyncio.gather(*(p.evaluate(READ_COUNTS_JS) for p in pages))
    pairs = list(zip(page0, page1, strict=True))
    return {
        "page_poses": [(b[1] - a[1]) / ((b[2] - a[2]) / 1e3) for a, b in pairs],
        "page_batches": [(b[0] - a[0]) / ((b[2] - a[2]) / 1e3) for a, b in pairs],
        "server": [(b[0] - a[0]) / (b[1] - a[1]) for a, b in zip(srv0, srv1, strict=True)],
    }


def _summary(values: list[float]) -> str:
    return f"median {statistics.median(values):5.1f} (min {min(values):5.1f})"


async def _bench_rate(app: Any, n_tabs: int, seconds: float) -> None:
    from attitude_lab.viewer.offline.browser import launch_browser
    from playwright.async_api import async_playwright

    print(
        f"(b) pose updates per tab per second, all tabs playing, {SMALL_VIEWPORT['width']}x"
        f"{SMALL_VIEWPORT['height']} viewports (target {TARGET_HZ:.0f} Hz)"
    )
    async with async_playwright() as playwright:
        # launch_browser returns what playwright.chromium.launch returns: here a coroutine.
        browser = await launch_browser(playwright)
        try:
            # One context for all tabs: they share the HTTP cache (the client bundle loads once).
            context = await browser.new_context(viewport=SMALL_VIEWPORT)
            await context.add_init_script(POSE_COUNTER_JS)
            results = {}
            sessions, pages = await _open_paused_tabs(app, context, 1)
            await _play_all(sessions, pages, SETTLE_S)
            results[1] = await _rates(sessions, pages, seconds)
            if n_tabs > 1:
                t0 = time.perf_counter()
                for s in sessions:
                    s.set_time(0.0)  # pause the first tab while the others load
                more_sessions, more_pages = await _open_paused_tabs(app, context, n_tabs - 1)
                sessions += more_sessions
                pages += more_pages
                print(f"    ({n_tabs - 1} more tabs opened in {time.perf_counter() - t0:.0f} s)")
                await _play_all(sessions, pages, SETTLE_S)
                results[n_tabs] = await _rates(sessions, pages, seconds)
        finally:
            await browser.close()
    base = {k: statistics.median(v) for k, v in results[1].items()}
    for n, r in results.items():
        lines = []
        for key, what in (
            ("page_poses", "/sc/body poses reaching the page"),
            ("page_batches", "message batches reaching the page"),
            ("server", "poses sent by the server"),
        ):
            hz = statistics.median(r[key])
            ratio = hz / base[key] if base[key] else float("nan")
            lines.append(
                f"{what:34s} {_summary(r[key])} Hz = {hz / TARGET_HZ:4.2f} x target, "
                f"{ratio:4.2f} x 1 tab"
            )
        print(f"    {n:2d} tab(s): " + "\n              ".join(lines))


def bench_rate(app: Any, n_tabs: int, seconds: float) -> None:
    import asyncio

    asyncio.run(_bench_rate(app, n_tabs, seconds))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=5, help="changes per path in (a)")
    parser.add_argument("--tabs", type=int, default=10, help="tabs in the second run of (b)")
    parser.add_argument("--seconds", type=float, default=4.0, help="counting window in (b) [s]")
    parser.add_argument("--part", choices=("a", "b", "both"), default="both", help="what to run")
    args = parser.parse_args(argv)
    print_load()
    if args.samples < 1 or args.tabs < 1 or args.seconds <= 0:
        parser.error("--samples and --tabs must be >= 1 and --seconds > 0")

    from attitude_lab.viewer.app import FRAME_RATE_HZ, ViewerApp
    from attitude_lab.viewer.offline.browser import launch_browser, start_playwright

    t_start = time.perf_counter()
    app = ViewerApp(port=0)
    app.start()
    try:
        print(f"Attitude Lab viewer benchmark (app loop {FRAME_RATE_HZ:g} Hz, {app.url})")
        if args.part in ("a", "both"):
            playwright = start_playwright()
            try:
                browser = launch_browser(playwright)
                try:
                    bench_latency(app, browser, args.samples)
                finally:
                    browser.close()
            finally:
                playwright.stop()
        if args.part in ("b", "both"):
            bench_rate(app, args.tabs, args.seconds)
    finally:
        deadline = time.monotonic() + 5.0
        while app.sessions and time.monotonic() < deadline:
            time.sleep(0.05)
        app.stop()
    print(f"total {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    raise SystemExit(main())
