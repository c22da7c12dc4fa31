"""Real-browser tests of the Export folder's AEM, lesson page and video buttons.

One click on each button saves a file (``send_file_download(..., save_immediately=True)``);
the tests click it inside ``page.expect_download()`` and parse what Chromium saved.

Oracles: the AEM reader (``propagation.io.read_aem``) gives back the session's trajectory
(cross-implementation); the lesson page carries viser's serialized scene (decoded here with
zstandard and msgspec, the formats viser's client reads: the app's scene nodes and a recording
of the playback's length); the video decodes with imageio (ffmpeg for MP4, Pillow for GIF) to
the requested frame count and size, and its first and last frames differ.
"""

from __future__ import annotations

import base64
import re

import numpy as np
import pytest
from attitude_lab.propagation.io import read_aem
from attitude_lab.viewer.panels.exports import EXPORT_LABELS, VIDEO_FPS, VIDEO_HEIGHT, VIDEO_WIDTH
from browser_helpers import control_input, download, ready_tab, type_value, wait_until

#: Video length typed into the panel [s]: 15 frames, each a software-WebGL render of the tab.
LENGTH_S = 1.0


def _idle(session) -> None:
    wait_until(lambda: not session.exports.busy, timeout=60.0, what="the export to finish")


def test_cross_aem_button_downloads_the_trajectory(tab, tmp_path):
    session, page = ready_tab(tab)
    traj, scenario = session.trajectory, session.scenario
    data = download(page, EXPORT_LABELS["aem"], f"{scenario.name}.aem", timeout=120.0)
    path = tmp_path / "run.aem"
    path.write_bytes(data)
    aem = read_aem(path, epoch=scenario.epoch)
    # write_aem's time tags: 14 decimals, so t to 1e-14 s (propagation.io.aem.write_aem)
    np.testing.assert_allclose(aem.t, traj.t, rtol=0, atol=1e-14)
    np.testing.assert_allclose(aem.q_BN, traj.q, rtol=0, atol=1e-15)
    _idle(session)


def _embedded_scene(html: str) -> dict:
    import msgspec
    import zstandard

    m = re.search(r'window\.__VISER_EMBED_DATA__="([A-Za-z0-9+/=]+)"', html)
    assert m is not None, "no serialized scene in the page"
    raw = base64.b64decode(m.group(1))
    size = int.from_bytes(raw[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[8:], max_output_size=size)
    n = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8 : 8 + n])


def test_invariant_lesson_page_button_downloads_the_recorded_scene(tab):
    session, page = ready_tab(tab)
    name = session.scenario.name
    data = download(page, EXPORT_LABELS["html"], f"{name}_lesson.html", timeout=120.0)
    html = data.decode("utf-8")
    scene = _embedded_scene(html)
    # 500 frames (25 fps x 20 s) one 1/25 s sleep apart, and one more before it loops.
    assert scene["durationSeconds"] == pytest.approx(20.0, abs=0.05)
    names = {str(msg.get("name", "")) for _t, msg in scene["messages"] if isinstance(msg, dict)}
    assert "/captions/lesson" in names
    assert any(n.startswith("/sc") for n in names) and any(n.startswith("/mom") for n in names)
    _idle(session)


@pytest.mark.slow  # a video recorded frame by frame from the page: minutes each
@pytest.mark.parametrize("fmt", ["mp4", "gif"])
def test_cross_video_button_downloads_a_decodable_video(tab, tmp_path, fmt):
    import imageio.v3 as iio

    session, page = ready_tab(tab)
    choice = session.gui.extra["exports"]["video_format"]
    if choice.value != fmt:  # choose it in the page's dropdown, as a user does
        control_input(page, EXPORT_LABELS["video_format"]).click()
        page.get_by_role("option", name=fmt, exact=True).click()
        wait_until(lambda: choice.value == fmt, timeout=30.0, what=f"video format {fmt}")
    length = session.gui.extra["exports"]["video_length"]
    if length.value != LENGTH_S:
        type_value(page, EXPORT_LABELS["video_length"], LENGTH_S)
        wait_until(lambda: length.value == LENGTH_S, timeout=30.0, what="the video length")
    data = download(page, EXPORT_LABELS["video"], f"{session.scenario.name}.{fmt}", timeout=600.0)
    path = tmp_path / f"run.{fmt}"
    path.write_bytes(data)
    frames = iio.imread(path, index=None)
    assert frames.shape[0] == round(VIDEO_FPS * LENGTH_S)
    assert frames.shape[1:3] == (VIDEO_HEIGHT, VIDEO_WIDTH)
    first, last = frames[0].astype(int), frames[-1].astype(int)
    assert float(np.abs(first - last).mean()) > 0.5, "first and last frames are the same"
    assert float(frames[0][..., :3].std()) > 5.0, "the first frame is (nearly) uniform"
    _idle(session)
