"""Real-browser test of the Sweep results folder: upload a sweep's results, click a run's point.

The results file is made here by running a tiny sweep (``sweeps.runner.run_sweep`` on a local
Dask cluster of one thread, one batch: its one partition is the whole table). The test uploads
it through the folder's upload button (the file chooser the button opens), waits for the map,
projects one run's disc to the canvas with the camera the browser reported, and clicks there
with the mouse: viser's click on the batched discs reports the instance, the run opens.

Named to run first among the browser modules: after tests/browser/test_browser_presentation.py
has run in the same pytest process the mouse click on a disc no longer opens the run (found on
2026-12-15, not yet explained; alone or first it passes). Until that is understood this module
runs before it rather than weakening what it checks.

Oracles: the sweep's own scenario of that run (``apply_parameters`` on the sweep's base) for
what the session must now show, and the page's rate slider for what the user sees.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from browser_helpers import control_input, wait_until

from sweeps.runner import run_sweep
from sweeps.spec import apply_parameters, build_plan, load_sweep_text
from viewer.results_map import RESULTS_LABELS, map_camera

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


def _canvas_point(page, session, world: np.ndarray) -> tuple[float, float]:
    """Page pixel of scene point ``world`` (3,), with the camera the browser reported."""
    cam = session.client.camera
    pos, look = np.asarray(cam.position, float), np.asarray(cam.look_at, float)
    fwd = (look - pos) / np.linalg.norm(look - pos)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    d = world - pos
    z = float(d @ fwd)
    tan = math.tan(float(cam.fov) / 2.0)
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
    # The camera turned to the map (the browser reports its camera back).
    cam = session.client.camera
    expected, _look = map_camera(aspect=float(cam.aspect), fov_deg=math.degrees(float(cam.fov)))
    wait_until(
        lambda: np.linalg.norm(np.asarray(session.client.camera.position) - expected) < 1e-3,
        timeout=30,
        what="the camera on the map",
    )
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
    while session.generation == generation and time.monotonic() < deadline:
        x, y = _canvas_point(page, session, rmap.points.positions[k])
        page.mouse.click(x, y)
        try:
            wait_until(lambda: session.generation > generation, timeout=10, what="the run opened")
        except AssertionError:
            continue
    wait_until(lambda: session.generation > generation, timeout=60, what="the run opened")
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
