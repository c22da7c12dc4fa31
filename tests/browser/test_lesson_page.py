"""``viewer.offline.lesson_page``: the standalone lesson page plays offline from ``file://``.

Oracles (invariants): the page opened in Chromium with every non-``file://`` request aborted
and the context offline makes no other request; hue classes (browser_helpers) show the
spacecraft (its gold bus), the energy ellipsoid (green), the momentum sphere (blue) and the
``h_B`` path (red: the red pixels of the momentum view drop by >= 250 when the same page is
exported with the path hidden); two screenshots a second apart differ (it plays). Bad options
are refused with a ValueError naming the field, before any file is written.
"""

from __future__ import annotations

import io
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from attitude_lab.propagation.scenarios.scenario import DEFAULT_PRESET, load_scenario
from attitude_lab.viewer.offline.lesson_page import export_lesson_page, playback_times
from attitude_lab.viewer.scene.views import camera_basis, frame_view
from browser_helpers import class_counts, hue_saturation_value, non_background_fraction, wait_until
from imageio.v3 import imread

VIEWPORT = {"width": 1280, "height": 720}
MAX_BYTES = 3_000_000  # the issue asks for a reasonable size; the default page is ~1.1 MB


@pytest.fixture(scope="module")
def short_scenario() -> Any:
    # The default scenario over 200 s: the same picture, a fifth of the compute.
    return load_scenario(DEFAULT_PRESET).replace(duration=200.0)


@pytest.fixture(scope="module")
def pages(short_scenario: Any, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("lesson")
    full = export_lesson_page(short_scenario, out=out / "lesson.html")
    no_path = export_lesson_page(short_scenario, out=out / "no_path.html", hidden=("path",))
    assert full.frames == 500 and full.size_bytes == full.path.stat().st_size
    assert not list(out.glob("*.part"))
    return {"full": full.path, "no_path": no_path.path}


def _gold_pixels(rgb: np.ndarray) -> int:
    hue, sat, val = hue_saturation_value(rgb)
    return int(np.sum((hue >= 30) & (hue < 65) & (sat > 0.25) & (val > 0.35)))


def _momentum_on_left() -> bool:
    f = frame_view("both", aspect=VIEWPORT["width"] / VIEWPORT["height"])
    _to_camera, right, _up = camera_basis()
    return float((f.mom_center - f.sc_center) @ right) < 0


def _open_offline(browser: Any, path: Path) -> tuple[Any, Any, list[str]]:
    context = browser.new_context(viewport=VIEWPORT, offline=True)
    requested: list[str] = []

    def route(r: Any) -> None:
        url = r.request.url
        requested.append(url)
        if url.startswith(("file:", "data:", "blob:")):
            r.continue_()
        else:
            r.abort()

    context.route("**/*", route)
    page = context.new_page()
    page.goto(path.resolve().as_uri(), timeout=60_000)
    return context, page, requested


def _shot(page: Any) -> np.ndarray:
    return imread(io.BytesIO(page.screenshot(timeout=60_000)))[..., :3]


def _rendered(page: Any) -> np.ndarray:
    frames: list[np.ndarray] = []

    def ready() -> bool:
        frames.append(_shot(page))
        return class_counts(frames[-1])["green"] > 5_000  # the ellipsoid has arrived

    wait_until(ready, timeout=60.0, what="the lesson page's scene")
    return frames[-1]


def test_invariant_lesson_page_plays_offline_and_shows_both_views(pages, chromium):
    context, page, requested = _open_offline(chromium, pages["full"])
    try:
        first = _rendered(page)
        time.sleep(1.0)
        second = _shot(page)
    finally:
        context.close()
    assert requested and all(u.startswith(("file:", "data:", "blob:")) for u in requested), (
        requested
    )
    assert pages["full"].stat().st_size < MAX_BYTES
    assert non_background_fraction(first) > 0.05
    half = first.shape[1] // 2
    mom, sc = (slice(0, half), slice(half, None))
    if not _momentum_on_left():
        mom, sc = sc, mom
    counts = class_counts(first[:, mom])
    assert counts["green"] > 10_000 and counts["blue"] > 1_000, counts  # ellipsoid, sphere
    assert _gold_pixels(first[:, sc]) > 300  # the spacecraft's bus
    # It plays: the spacecraft turns (and the caption's time changes) within a second.
    changed = np.abs(first.astype(np.int16) - second.astype(np.int16)).max(axis=-1) > 40
    assert int(changed[:, sc].sum()) > 500, int(changed[:, sc].sum())


def test_invariant_lesson_page_draws_the_h_path(pages, chromium):
    reds = {}
    for key in ("full", "no_path"):
        context, page, _ = _open_offline(chromium, pages[key])
        try:
            frame = _rendered(page)
        finally:
            context.close()
        half = frame.shape[1] // 2
        mom = slice(0, half) if _momentum_on_left() else slice(half, None)
        reds[key] = class_counts(frame[:, mom])["red"]
    # The path is a small loop here (~150 px around at 2.5 px): ~400 px measured.
    assert reds["full"] - reds["no_path"] >= 250, reds


def test_invariant_playback_times_span_the_run_at_the_display_rate():
    t = playback_times(1000.0, fps=25.0, playback_s=20.0)
    assert t.shape == (500,) and t[0] == 0.0 and t[-1] == 1000.0
    assert np.allclose(np.diff(t), 1000.0 / 499)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"fps": 0.0}, "fps"),
        ({"fps": 240.0}, "fps"),
        ({"playback_s": -1.0}, "playback_s"),
        ({"fps": 60.0, "playback_s": 600.0}, "fps x playback_s"),
        ({"view": "side"}, "view"),
        ({"hidden": ("wings",)}, "hidden"),
        ({"hidden": "path"}, "hidden"),
        ({"out": "lesson.txt"}, "out"),
        ({"out": "no/such/dir/lesson.html"}, "out"),
    ],
)
def test_invariant_export_lesson_page_refuses_bad_options(short_scenario, tmp_path, kwargs, field):
    args = {"out": tmp_path / "lesson.html", **kwargs}
    if isinstance(args["out"], str):
        args["out"] = tmp_path / args["out"]
    with pytest.raises(ValueError, match=field):
        export_lesson_page(short_scenario, **args)
    assert not any(tmp_path.iterdir())
