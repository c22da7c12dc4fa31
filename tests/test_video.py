"""``viewer.offline.video.render_video``: videos rendered in headless Chromium decode as asked.

Oracles (invariants): the file decodes with imageio (ffmpeg for .mp4, Pillow for .gif) into the
requested number of frames of the requested size, and its first and last frames differ (the
spacecraft turned); bad options are refused with a ValueError naming the field before the
browser starts and before any file exists. The frame times are checked against their
definition (``k * speed / fps``, or ``0 .. duration`` evenly). The caption of a frame (the
screenshot's) carries the scenario, the method, the time and, at a sample time, the sample's
``T = omega . I omega / 2`` and ``|I omega|`` computed here from the rates.
"""

from __future__ import annotations

import io
import re

import numpy as np
import pytest
from attitude_lab.propagation.scenarios.scenario import DEFAULT_PRESET, load_scenario
from attitude_lab.viewer.offline.encode import frame_times
from attitude_lab.viewer.offline.frames import trajectory_caption
from attitude_lab.viewer.offline.video import TextProgress, render_video


@pytest.fixture(scope="module")
def short_scenario():
    return load_scenario(DEFAULT_PRESET).replace(duration=100.0)


def _differ(a: np.ndarray, b: np.ndarray) -> int:
    return int((np.abs(a.astype(np.int16) - b.astype(np.int16)).max(axis=-1) > 40).sum())


@pytest.mark.browser  # drives headless Chromium
@pytest.mark.slow  # ~15-40 s
def test_invariant_mp4_has_the_requested_frames_and_size(short_scenario, tmp_path):
    import imageio.v2 as iio

    out = tmp_path / "run.mp4"
    calls: list[tuple[int, int]] = []
    result = render_video(
        short_scenario,
        out=out,
        fps=10.0,
        duration_s=1.0,
        width=320,
        height=240,
        caption=True,
        progress=lambda done, total: calls.append((done, total)),
    )
    assert result.path == out and result.frames == 10 and out.stat().st_size == result.size_bytes
    assert not list(tmp_path.glob("*.part"))
    assert calls[-1] == (10, 10) and len(calls) == 10
    with iio.get_reader(out, format="FFMPEG") as reader:
        assert reader.get_meta_data()["fps"] == pytest.approx(10.0)
        frames = [np.asarray(f) for f in reader]
    assert len(frames) == 10
    assert all(f.shape == (240, 320, 3) for f in frames)
    assert _differ(frames[0], frames[-1]) > 300


@pytest.mark.browser
@pytest.mark.slow
def test_invariant_gif_has_the_requested_frames_and_size(short_scenario, tmp_path):
    from PIL import Image, ImageSequence

    out = tmp_path / "run.gif"
    render_video(
        short_scenario, out=out, fps=5.0, duration_s=1.0, width=160, height=120, view="spacecraft"
    )
    with Image.open(out) as im:
        frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]
    assert len(frames) == 5
    assert all(f.shape == (120, 160, 3) for f in frames)
    assert _differ(frames[0], frames[-1]) > 50


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"fps": 0.0}, "fps"),
        ({"fps": 500.0}, "fps"),
        ({"duration_s": -1.0}, "duration_s"),
        ({"speed": 0.0}, "speed"),
        ({"speed": 50.0, "duration_s": 20.0}, "speed"),  # 1000 s of a 100 s run
        ({"width": 321}, "width"),  # odd: H.264 4:2:0 needs even sizes
        ({"height": 8}, "height"),
        ({"view": "side"}, "view"),
        ({"out": "run.avi"}, "out"),
        ({"out": "no/such/dir/run.mp4"}, "out"),
        ({"out": "big.gif", "width": 4096, "height": 4096}, "gif"),
    ],
)
def test_invariant_render_video_refuses_bad_options(short_scenario, tmp_path, kwargs, field):
    args = {"out": tmp_path / "run.mp4", "width": 320, "height": 240, **kwargs}
    if isinstance(args["out"], str):
        args["out"] = tmp_path / args["out"]
    with pytest.raises(ValueError, match=field):
        render_video(short_scenario, **args)
    assert not any(tmp_path.iterdir())


def test_invariant_frame_times_follow_their_definition():
    t = frame_times(100.0, fps=30.0, duration_s=2.0)
    assert t.shape == (60,) and t[0] == 0.0 and t[-1] == 100.0
    t = frame_times(100.0, fps=30.0, duration_s=2.0, speed=3.0)
    np.testing.assert_allclose(t, np.arange(60) * 0.1, rtol=0, atol=1e-12)


def test_invariant_progress_bar_in_a_log_prints_every_tenth():
    stream = io.StringIO()  # not a terminal: the first report, then one line per 10 %
    bar = TextProgress("video", stream=stream)
    for k in range(1, 101):
        bar(k, 100)
    bar.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 11 and lines[-1].startswith("video [" + "#" * 30 + "] 100/100")


def test_invariant_caption_names_scenario_method_time_energy_and_momentum(short_scenario):
    from attitude_lab.propagation.scenarios.scenario import propagate_scenario

    traj = propagate_scenario(short_scenario.replace(duration=10.0))
    k = 37
    w = traj.omega_B[k]
    h = traj.inertia_B @ w
    text = trajectory_caption("my_case", traj, float(traj.t[k]))
    assert text.startswith("my_case") and f"method {traj.method}" in text
    assert f"t = {traj.t[k]:.2f} s" in text
    T_shown = float(re.search(r"T = (\S+) J", text).group(1))
    h_shown = float(re.search(r"\|h\| = (\S+) N m s", text).group(1))
    assert T_shown == pytest.approx(0.5 * w @ h, rel=1e-5)  # shown to 6 significant digits
    assert h_shown == pytest.approx(np.linalg.norm(h), rel=1e-5)


@pytest.mark.parametrize(
    "argv",
    [
        ["screenshot", "seed_torque_free", "--time", "10", "--out", "{d}/shot.png"],
        ["video", "seed_torque_free", "--out", "{d}/run.mp4", "--width", "320", "--height", "240"],
    ],
)
def test_invariant_cli_exits_2_without_a_browser(argv, tmp_path, monkeypatch, capsys):
    # The README's CI example: a pipeline step fails when rendering cannot happen.
    from attitude_lab.cli.main import main

    monkeypatch.setenv("ATTITUDE_CHROMIUM", str(tmp_path / "nonexistent"))
    assert main([a.format(d=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("attitude: error:") and "ATTITUDE_CHROMIUM" in err
    assert not any(tmp_path.iterdir())  # no output, no .part


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["video", "seed_torque_free", "--out", "{d}/run.mp4", "--width", "321"], "--width 321"),
        (["video", "seed_torque_free", "--out", "{d}/run.avi"], "--out"),
        (["video", "seed_torque_free", "--out", "{d}/run.mp4", "--speed", "100"], "speed"),
        (["export-html", "seed_torque_free", "--out", "{d}/x.html", "--hide", "wings"], "hidden"),
        (["export-html", "seed_torque_free", "--out", "{d}/x.txt"], "--out"),
    ],
)
def test_invariant_cli_refuses_bad_video_and_page_options(argv, needle, tmp_path, capsys):
    from attitude_lab.cli.main import main

    assert main([a.format(d=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("attitude: error:") and needle in err, err
    assert not any(tmp_path.iterdir())
