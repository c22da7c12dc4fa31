"""``viewer.offline.screenshot.take_screenshot``: a PNG per view from headless Chromium, and its
refusals.

Oracles: the PNG decodes to the requested size and is not blank; the hue classes of each view
(browser_helpers) say what is in it (the spacecraft's gold bus and blue panels vs the momentum
view's green ellipsoid); bad arguments are refused with a ValueError naming the field before
anything starts.
"""

from __future__ import annotations

import numpy as np
import pytest
from attitude_lab.propagation.scenarios.scenario import DEFAULT_PRESET, load_scenario
from attitude_lab.viewer.offline.screenshot import VIEWS, take_screenshot
from browser_helpers import class_counts, hue_saturation_value, non_background_fraction
from imageio.v3 import imread

WIDTH, HEIGHT = 800, 450


@pytest.fixture(scope="module")
def short_scenario():
    # The default scenario over 100 s instead of 1000 s: same picture, a tenth of the compute.
    return load_scenario(DEFAULT_PRESET).replace(duration=100.0)


def _gold_pixels(rgb: np.ndarray) -> int:
    hue, sat, val = hue_saturation_value(rgb)
    return int(np.sum((hue >= 30) & (hue < 65) & (sat > 0.25) & (val > 0.35)))


@pytest.mark.parametrize("view", VIEWS)
def test_invariant_take_screenshot_writes_a_non_blank_png_per_view(short_scenario, tmp_path, view):
    out = tmp_path / f"shot_{view}.png"
    path = take_screenshot(
        short_scenario, time=25.0, out=out, width=WIDTH, height=HEIGHT, view=view, timeout=120.0
    )
    assert path == out and out.is_file()
    assert not list(tmp_path.glob("*.part"))  # written atomically, no temporary left
    rgb = imread(out)
    assert rgb.shape[:2] == (HEIGHT, WIDTH)
    assert non_background_fraction(rgb) > 0.02, "blank frame"
    counts = class_counts(rgb)
    gold = _gold_pixels(rgb[..., :3])
    if view == "spacecraft":
        assert gold > 500 and counts["blue"] > 500, (gold, counts)  # bus and panels
        assert counts["green"] < 0.2 * counts["blue"], counts  # no ellipsoid
    elif view == "momentum":
        assert counts["green"] > 5_000, counts  # the ellipsoid fills the view
        assert gold < 0.1 * counts["green"], (gold, counts)  # no spacecraft bus
    elif view == "poinsot":  # tests/browser/test_browser_poinsot_view.py looks at it in detail
        assert counts["green"] > 5_000, counts  # the Poinsot ellipsoid
        assert gold < 0.1 * counts["green"], (gold, counts)  # no spacecraft bus
    else:
        assert counts["green"] > 2_000 and gold > 200, (gold, counts)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"time": -1.0}, "time"),
        ({"time": 1e6}, "time"),
        ({"time": float("nan")}, "time"),
        ({"width": 0}, "width"),
        ({"height": -5}, "height"),
        ({"width": 12.5}, "width"),
        ({"view": "side"}, "view"),
        ({"out": "shot.jpg"}, "out"),
        ({"out": "no/such/dir/shot.png"}, "out"),
        ({"timeout": 0.0}, "timeout"),
    ],
)
def test_invariant_take_screenshot_refuses_bad_arguments(short_scenario, tmp_path, kwargs, field):
    args = {"time": 1.0, "out": tmp_path / "x.png", **kwargs}
    if isinstance(args["out"], str):
        args["out"] = tmp_path / args["out"]
    with pytest.raises(ValueError, match=field):
        take_screenshot(short_scenario, **args)
    assert not any(tmp_path.iterdir())
