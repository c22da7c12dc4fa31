"""Real-browser test of the Sweep results folder: upload a sweep's results, click a run's point.

The results file is made here by running a tiny sweep (``sweeps.runner.run_sweep`` on a local
Dask cluster of one thread, one batch: its one partition is the whole table). The test uploads
it through the folder's upload button (the file chooser the button opens), waits for the
browser to report its camera on the map, resizes the window, waits for the camera to be on the
map again (framed for the new aspect), projects one run's disc to the canvas with the camera
the browser reported, and clicks there with the mouse: viser's click on the batched discs
reports the instance, the run opens.

The resize is what made this test flaky on a loaded machine (CI): viser's adaptive pixel ratio
shrinks the drawing buffer when frames are slow (956 x 720 px at 0.875 is 836 x 630), the
browser reports the new aspect, the session took it for a resize and framed the views, so the
camera left the map and every click missed. A resized window does the same, every time.
It was also why this file once had to run before tests/browser/test_browser_presentation.py
(it was named ``test_browser_aa_results_map.py``): after that module's four slow screenshot
loops the frames were slow enough for the pixel ratio to drop, so the click missed only in
that order. Since the session keeps the map framed on an aspect change (commit f2b9dd4) the
order does not matter: it passes after the presentation module in one process.

Then the log colour scale is chosen and the map shown again in the page: the info text says
the scale and names the opened run, and a red ring is painted around its disc.

Oracles: the sweep's own scenario of that run (``apply_parameters`` on the sweep's base) for
what the session must now show, the page's rate slider for what the user sees, and the
canvas's pixels (the ring's red is in no viridis colour).
"""

from __future__ import annotations

import io
import math
import os
import time

import numpy as np
import pytest
from attitude_lab.sweeps.runner import run_sweep
from attitude_lab.sweeps.spec import apply_parameters, build_plan, load_sweep_text
from attitude_lab.viewer.panels.results_map import RESULTS_LABELS, map_camera
from browser_helpers import class_counts, control_input, wait_until

TINY = """
name = "tiny_map"
base = "dzhanibekov"
[sweep]
batch_size = 8
metrics = ["flip_period_predicted_s", "nutation_max_deg"]
[vary.rate_y]
linspace = [1.0, 3.0, 4]
[vary.I2]
values = [2.0, 2.5]
[vary.duration]
values = [15.0]
"""


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    plan = build_plan(load_sweep_text(TINY))
    assert plan.n_batches == 1
    out = tmp_path_factory.mktemp("sweep") / "map.parquet"
    run_sweep(plan, out, mode="threads", workers=1)
    return plan, (out / "part-000000.parquet").read_bytes()


def _reported_on_map(reports: list) -> bool:
    """The browser's last reported camera is the map's camera for the aspect it reported."""
    if not reports:
        return False
    pos, _look, aspect, fov = reports[-1]
    expected, _ = map_camera(aspect=aspect, fov_deg=math.degrees(fov))
    return bool(np.linalg.norm(pos - expected) < 1e-2)


def _diagnostics(page, session, reports: list, x: float, y: float) -> str:
    """Where the click went and what was there: for the failure message."""
    under = page.evaluate(
        """([x, y]) => {
            const e = Number.isFinite(x + y) ? document.elementFromPoint(x, y) : null;
            const buffers = Array.from(document.querySelectorAll('canvas'), (c) => [
                c.width,
                c.height,
            ]);
            return {
                under: e ? `${e.tagName}.${e.className}` : null,
                dpr: window.devicePixelRatio,
                buffer: buffers,
            };
        }""",
        [x, y],
    )
    cam = session.client.camera
    rmap = session.results_map
    last = reports[-1] if reports else None
    return (
        f"clicked at ({x:.0f}, {y:.0f}) px; element there: {under['under']}; "
        f"canvas box {page.locator('canvas').first.bounding_box()}, drawing buffers "
        f"{under['buffer']} at devicePixelRatio {under['dpr']}; server camera position "
        f"{np.round(cam.position, 3)} look_at {np.round(cam.look_at, 3)} aspect {cam.aspect:.4f}; "
        f"last reported camera {last and np.round(last[0], 3)} (aspect {last and last[2]}) of "
        f"{len(reports)} reports; map camera for that aspect "
        f"{last and np.round(map_camera(aspect=last[2])[0], 3)}; clicks on the discs received: "
        f"{getattr(rmap, 'clicks', 'not counted')}; status: {session.status_text!r}"
    )


def _canvas_point(page, camera: tuple, world: np.ndarray) -> tuple[float, float]:
    """Page pixel of scene point ``world`` (3,), with ``camera`` ``(position, look_at,
    aspect, fov)`` as the browser reported it (a vertical fov, over the canvas's box)."""
    pos, look, _aspect, fov = camera
    fwd = (look - pos) / np.linalg.norm(look - pos)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    d = world - pos
    z = float(d @ fwd)
    tan = math.tan(float(fov) / 2.0)
    box = page.locator("canvas").first.bounding_box()
    aspect = box["width"] / box["height"]
    nx = float(d @ right) / (z * tan * aspect)
    ny = float(d @ up) / (z * tan)
    return box["x"] + (nx + 1.0) / 2.0 * box["width"], box["y"] + (1.0 - ny) / 2.0 * box["height"]


def test_cross_click_on_the_map_opens_that_run(tab_factory, results):
    plan, data = results
    tab = tab_factory()
    session, page = tab.session, tab.page
    session.wait_ready(timeout=60)
    reports: list = []  # (position, look_at, aspect, fov) of each camera the browser reports
    session.client.camera.on_update(
        lambda cam: reports.append(
            (np.array(cam.position), np.array(cam.look_at), float(cam.aspect), float(cam.fov))
        )
    )
    page.get_by_text(RESULTS_LABELS["folder"], exact=True).first.click()  # open the folder
    with page.expect_file_chooser(timeout=30_000) as chooser:
        page.get_by_role("button", name=RESULTS_LABELS["upload"], exact=True).click()
    chooser.value.set_files(
        files=[{"name": "map.parquet", "mimeType": "application/octet-stream", "buffer": data}]
    )
    rmap = session.results_map
    wait_until(lambda: rmap.points is not None, timeout=60, what="the map drawn")
    assert rmap.table.n_rows == plan.n_runs == 8
    assert len(rmap.points.rows) == 8
    # The camera turned to the map, as the browser reports it (the server's own camera state
    # is set when it sends a camera, so only the browser's reports say where it is).
    wait_until(lambda: _reported_on_map(reports), timeout=60, what="the camera on the map")
    # The window resized while the map is shown (as the adaptive pixel ratio does on a slow
    # renderer): the map stays, framed for the new canvas. Portrait, so the map's camera
    # differs from the one before (it frames the map's width): a report from before the
    # server's answer cannot pass for it.
    before = reports[-1][2]
    page.set_viewport_size({"width": 820, "height": 1000})
    wait_until(
        lambda: abs(reports[-1][2] - before) > 0.3,  # 956 x 720 -> 496 x 1000 px
        timeout=60,
        what="the browser reporting its new canvas",
    )
    try:
        wait_until(lambda: _reported_on_map(reports), timeout=60, what="the camera on the map")
    except AssertionError as exc:
        raise AssertionError(
            f"{exc} after the resize; {_diagnostics(page, session, reports, math.nan, math.nan)}"
        ) from None
    page.wait_for_timeout(500)  # the map's first frame drawn
    # Click the run with the largest rate_y and I2 = 2.5: nothing like the default scenario.
    rows = rmap.points.rows
    rate = rmap.table.numeric["rate_y"][rows]
    i2 = rmap.table.numeric["I2"][rows]
    k = int(np.flatnonzero((rate == rate.max()) & (i2 == 2.5))[0])
    row = int(rows[k])
    run = rmap.table.run[row]
    expected_scn = apply_parameters(plan.spec.base, plan.run_params(run))
    generation = session.generation
    # A loaded machine can take seconds to draw the map's first frame; a click on a canvas
    # where the disc is not drawn yet does nothing, so click again until the run opens.
    deadline = time.monotonic() + 90.0
    x = y = math.nan
    while session.generation == generation and time.monotonic() < deadline:
        x, y = _canvas_point(page, reports[-1], rmap.points.positions[k])
        page.mouse.click(x, y)
        try:
            wait_until(lambda: session.generation > generation, timeout=10, what="the run opened")
        except AssertionError:
            continue
    try:
        wait_until(lambda: session.generation > generation, timeout=60, what="the run opened")
    except AssertionError as exc:
        raise AssertionError(f"{exc}; {_diagnostics(page, session, reports, x, y)}") from None
    session.wait_ready(timeout=60)
    assert rmap.opened == [run]
    assert session.scenario == expected_scn
    # What the user sees: the rate slider's box shows the run's y rate [deg/s].
    want = np.degrees(expected_scn.omega0_B[1])
    box = control_input(page, "ωy [deg/s]")
    wait_until(
        lambda: abs(float(box.input_value()) - want) < 0.01,
        timeout=30,
        what=f"ωy = {want:.2f} deg/s in the page",
    )
    assert session.gui.extra["results_map"]["show"].value is False  # back to the views

    # Log colour scale chosen in the page, the map shown again by ticking its box: the info
    # text says the scale and names the opened run, and a red ring (no viridis colour is red)
    # is drawn around its disc.
    control_input(page, RESULTS_LABELS["scale"]).click()
    page.get_by_role("option", name="log", exact=True).click()
    wait_until(lambda: rmap.points.color_scale == "log", timeout=60, what="the log scale drawn")
    _checkbox(page, RESULTS_LABELS["show"]).click(force=True)
    wait_until(lambda: _reported_on_map(reports), timeout=60, what="the camera on the map")
    info = page.get_by_text(f"The red ring marks run {run}, opened last.", exact=False).first
    info.wait_for(state="visible", timeout=60_000)
    assert "(log scale)" in info.inner_text()
    x, y = _canvas_point(page, reports[-1], rmap.points.positions[k])
    shot = _shot_until(page, x, y, lambda f: class_counts(f)["red"] >= 60)
    _keep(shot, "results_map_ring")
    assert class_counts(shot)["red"] >= 60, class_counts(shot)


def _checkbox(page, label: str):
    row = page.get_by_text(label, exact=True).first.locator(
        "xpath=ancestor::div[.//input[@type='checkbox']][1]"
    )
    return row.locator("input[type='checkbox']").first


def _shot_until(page, x: float, y: float, condition, *, timeout: float = 180.0) -> np.ndarray:
    """Screenshots of the 80 x 80 px square around page point (x, y) until ``condition``
    holds (software WebGL on a loaded machine draws slowly); the last one after ``timeout``."""
    from imageio.v3 import imread

    clip = {"x": max(x - 40.0, 0.0), "y": max(y - 40.0, 0.0), "width": 80.0, "height": 80.0}
    deadline = time.monotonic() + timeout
    while True:
        frame = imread(io.BytesIO(page.screenshot(clip=clip, timeout=180_000)))[..., :3]
        if condition(frame) or time.monotonic() > deadline:
            return frame
        page.wait_for_timeout(500)


def _keep(frame: np.ndarray, name: str) -> None:
    out = os.environ.get("ATTITUDE_KEEP_FRAMES")
    if out:
        from imageio.v3 import imwrite

        imwrite(os.path.join(out, f"{name}.png"), frame)
