"""Reference-solution benchmark: its cost per change and the slider -> frame latency with it on.

Run: ``.venv/bin/python benchmarks/bench_reference.py [--samples 7] [--no-browser]``
(~30 s; the browser part opens one headless Chromium tab).

(1) Cost per change, in this process, on the default scenario (Vincenzi's torque-free case,
reference ``"exact"``) and on the constant-torque preset (reference ``dop853`` at rtol 1e-13):
:func:`viewer.compute.reference.compute_reference` (the reference propagation, the error angle, the
conservation series and their decimation) against the baseline of the method's own
propagation (``propagate_scenario``) and of the whole display compute
(:func:`viewer.compute.display.prepare_display`). Best of ``--samples``; printed with both ratios.

In the tab the reference runs on a thread of its own beside the display preparation
(:func:`viewer.compute.reference.start_reference`), so the figure that matters is the tab's whole
compute with the reference against the compute without it (printed last).

(2) Slider -> frame latency with the reference on, default scenario, tab paused: a value
typed into the page's "I3 [kg m^2]" box (Playwright ``fill`` of the focused box, as
``bench_viewer.py``) until the session shows the new trajectory and its reference
(``session.generation`` increments), and the app's ``last_update_latency_s``; median of
``--samples``, with the reference off as the baseline measured in the same run. The issue's
bound: within ~50 ms on the default scenario.
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

from _common import best_of, print_load, wait_until  # the checkout first on sys.path
from attitude_lab.viewer.panels.gui import LABELS
from browser_helpers import control_input, open_tab

I3 = LABELS["moments"][2]


def bench_cost(samples: int) -> None:
    from attitude_lab.propagation.scenarios.scenario import (
        DEFAULT_PRESET,
        load_scenario,
        propagate_scenario,
    )
    from attitude_lab.viewer.compute.display import prepare_display
    from attitude_lab.viewer.compute.reference import compute_reference, start_reference

    print("(1) cost of the reference per change (best of", samples, "runs)")
    for name in (DEFAULT_PRESET, "seed_constant_torque"):
        s = load_scenario(name)
        traj = propagate_scenario(s)  # warm-up: numba caches
        compute_reference(s, traj)
        prepare_display(s)
        own = best_of(lambda s=s: propagate_scenario(s), samples)[0]
        display = best_of(lambda s=s: prepare_display(s), samples)[0]
        ref = best_of(lambda s=s, traj=traj: compute_reference(s, traj), samples)[0]
        spec = compute_reference(s, traj).spec

        def session_compute(s: Any = s) -> None:  # as Session._compute: the two overlapped
            pending = start_reference(s)
            p = prepare_display(s)
            compute_reference(s, p.trajectory, pending=pending)

        both = best_of(session_compute, samples)[0]
        print(
            f"    {name:22s} {s.method} ({len(traj)} samples), reference {spec.method}: "
            f"{ref * 1e3:6.2f} ms = {ref / own:4.2f}x the method's propagation "
            f"({own * 1e3:.2f} ms), {ref / display:4.2f}x the display compute "
            f"({display * 1e3:.2f} ms); the tab's compute with it (overlapped) "
            f"{both * 1e3:.2f} ms = {both / display:4.2f}x the compute without"
        )


def bench_latency(samples: int) -> None:
    from attitude_lab.viewer.app import ViewerApp
    from attitude_lab.viewer.offline.browser import launch_browser, start_playwright

    print("(2) value typed in the page -> new trajectory shown, default scenario, tab paused")
    app = ViewerApp(port=0)
    app.start()
    playwright = start_playwright()
    try:
        browser = launch_browser(playwright)
        try:
            tab = open_tab(app, browser)
            session, page = tab.session, tab.page
            i3 = float(session.gui.moments[2].value)
            rows = {}
            for on in (False, True, False, True):  # interleaved: load drifts on this machine
                session._reference.set_enabled(on)
                session.wait_ready(timeout=60)
                wall, latency = rows.setdefault(on, ([], []))
                for k in range(samples):
                    value = round(i3 * (0.97 - 0.004 * k - (0.002 if on else 0.0)), 3)
                    session.wait_ready(timeout=60)
                    gen = session.generation
                    box = control_input(page, I3)
                    box.click()  # focus: outside the timing
                    t0 = time.perf_counter()
                    box.fill(str(value))
                    t1 = wait_until(lambda gen=gen: session.generation > gen)
                    wall.append(t1 - t0)
                    latency.append(session.last_update_latency_s)
                    box.press("Enter")
                    assert (session.prepared.reference is not None) == on
            off_wall = statistics.median(rows[False][0])
            for on in (False, True):
                wall = statistics.median(rows[on][0])
                lat = statistics.median(rows[on][1])
                print(
                    f"    reference {'on ' if on else 'off'}: wall to generation+1 median "
                    f"{wall * 1e3:6.1f} ms ({wall / off_wall:4.2f}x reference off), "
                    f"last_update_latency_s median {lat * 1e3:6.1f} ms"
                    + ("  [bound ~50 ms]" if on else "")
                )
            page.close()
        finally:
            browser.close()
    finally:
        playwright.stop()
        deadline = time.monotonic() + 5.0
        while app.sessions and time.monotonic() < deadline:
            time.sleep(0.05)
        app.stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=7, help="runs per figure")
    parser.add_argument("--no-browser", action="store_true", help="skip part (2)")
    args = parser.parse_args(argv)
    print_load()
    if args.samples < 1:
        parser.error("--samples must be >= 1")
    bench_cost(args.samples)
    if not args.no_browser:
        bench_latency(max(3, args.samples // 2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
