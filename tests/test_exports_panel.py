"""viewer.panels.exports: the AEM, lesson page and video exports of the panel.

Oracles: the AEM reader (``propagation.io.read_aem``, written against the standard) reads the
exported bytes back to the trajectory (cross-implementation); the command's own writer call
(``attitude propagate --out run.aem``) gives the same lines (cross-implementation, the date
aside); a video decoder (imageio's ffmpeg and Pillow plugins) decodes the encoded frames;
invariants: cancelled or refused exports send nothing and leave no file.
"""

from __future__ import annotations

import tempfile
import threading
from pathlib import Path

import numpy as np
import pytest
import trimesh
from attitude_lab.propagation.core.limits import PropagationCancelled
from attitude_lab.propagation.io import read_aem
from attitude_lab.propagation.scenarios.scenario import load_scenario, propagate_scenario
from attitude_lab.viewer.compute.budget import MemoryLedger
from attitude_lab.viewer.compute.export import aem_bytes
from attitude_lab.viewer.offline.encode import VIDEO_FPS, video_bytes
from attitude_lab.viewer.offline.lesson_page import lesson_page_bytes
from attitude_lab.viewer.panels.exports import EXPORT_LABELS, VIDEO_DURATION_S
from attitude_lab.viewer.scene.views import SpacecraftModel
from attitude_lab.viewer.tab.session import Session
from fake_viser_client import FakeClient, wait_shown


@pytest.fixture(scope="module")
def short():
    scn = load_scenario("seed_torque_free").replace(duration=20.0, step=0.1)
    return scn, propagate_scenario(scn)


@pytest.fixture()
def private_tmp(tmp_path, monkeypatch):
    """Every temporary directory of the exports goes under ``tmp_path/t`` (checked empty)."""
    root = tmp_path / "t"
    root.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(root))
    return root


class _SetAfter:
    """A cancel token that becomes set after ``n`` checks (a tab closing mid-export)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.checks = 0

    def is_set(self) -> bool:
        self.checks += 1
        return self.checks > self.n


def _read_back(data: bytes, tmp_path: Path):
    path = tmp_path / "back.aem"
    path.write_bytes(data)
    return read_aem(path, epoch="2000-01-01T12:00:00")


def test_cross_aem_bytes_read_back_equal_the_trajectory(short, tmp_path, private_tmp):
    scn, traj = short
    aem = _read_back(aem_bytes(scn, traj), tmp_path)
    # write_aem's time tags: 14 decimals, so t to 1e-14 s (propagation.io.aem.write_aem)
    np.testing.assert_allclose(aem.t, traj.t, rtol=0, atol=1e-14)
    np.testing.assert_allclose(aem.q_BN, traj.q, rtol=0, atol=1e-15)
    seg = aem.segments[0]
    assert seg.inertial_frame == "EME2000" and seg.body_frame == "SC_BODY_1"
    assert aem.segments[0].metadata["OBJECT_NAME"] == scn.name.upper()
    assert list(private_tmp.iterdir()) == []  # the temporary file is gone


def test_cross_aem_bytes_are_the_commands_file(short, tmp_path):
    from attitude_lab.cli.main import _write_aem

    scn, traj = short
    out = tmp_path / "cli.aem"
    _write_aem(out, traj, scn, ref_frame_a="EME2000")
    strip = [ln for ln in out.read_text().splitlines() if not ln.startswith("CREATION_DATE")]
    ours = aem_bytes(scn, traj).decode()
    assert [ln for ln in ours.splitlines() if not ln.startswith("CREATION_DATE")] == strip


def test_invariant_cancelled_aem_raises_and_leaves_nothing(short, private_tmp):
    scn, long_traj = short
    big = load_scenario("seed_torque_free").replace(duration=2000.0, step=0.1)
    traj = propagate_scenario(big)  # 20 001 samples: several cancel checks
    with pytest.raises(PropagationCancelled):
        aem_bytes(big, traj, cancel=_SetAfter(2))
    ev = threading.Event()
    ev.set()
    with pytest.raises(PropagationCancelled):
        aem_bytes(scn, long_traj, cancel=ev)
    assert list(private_tmp.iterdir()) == []


@pytest.mark.server  # the page is recorded from an in-process viser server
def test_invariant_lesson_page_holds_the_scene_and_cancels(short, private_tmp):
    scn, traj = short
    calls = []
    html = lesson_page_bytes(
        scn, traj, view="momentum", hidden=["separatrices"], progress=lambda d, n: calls.append(n)
    ).decode()
    assert html.lstrip().lower().startswith("<!doctype html") or "<html" in html[:2000].lower()
    assert "viser" in html.lower() and len(html) > 200_000  # the client and the recording
    assert calls and calls[-1] == 500  # 25 fps x 20 s poses recorded
    with pytest.raises(PropagationCancelled):
        lesson_page_bytes(scn, traj, cancel=_SetAfter(5))


def _frames(width: int, height: int):
    def frame_at(t: float) -> np.ndarray:
        img = np.full((height, width, 3), 255, np.uint8)
        x = int(t * 10) % (width - 20)
        img[height // 3 : height // 3 + 20, x : x + 20] = (220, 30, 30)  # a moving red square
        return img

    return frame_at


@pytest.mark.parametrize("fmt", [pytest.param("mp4", marks=pytest.mark.subprocess), "gif"])
def test_cross_video_bytes_decode_with_the_frame_count(fmt, tmp_path, private_tmp):
    import imageio.v3 as iio

    times = np.linspace(0.0, 40.0, 12)
    seen = []
    data = video_bytes(
        _frames(160, 96),
        times,
        fmt=fmt,
        fps=12.0,
        width=160,
        height=96,
        progress=lambda d, n: seen.append(d),
    )
    path = tmp_path / f"v.{fmt}"
    path.write_bytes(data)
    frames = iio.imread(path, index=None)
    assert frames.shape[0] == len(times) and frames.shape[1:3] == (96, 160)
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).max() > 100  # it moves
    assert seen == list(range(1, len(times) + 1))
    assert list(private_tmp.iterdir()) == []


@pytest.mark.subprocess  # ffmpeg (imageio) encodes the .mp4
def test_invariant_video_refusals_and_cancel(private_tmp):
    with pytest.raises(ValueError, match="width must be even for an .mp4"):
        video_bytes(_frames(161, 96), [0.0, 1.0], fmt="mp4", width=161, height=96)
    with pytest.raises(ValueError, match="video format must be one of mp4, gif; got 'avi'"):
        video_bytes(_frames(160, 96), [0.0, 1.0], fmt="avi", width=160, height=96)
    with pytest.raises(ValueError, match=r"frame 0 has shape \(96, 160, 3\); expected \(90"):
        video_bytes(_frames(160, 96), [0.0, 1.0], fmt="gif", width=160, height=90)
    with pytest.raises(PropagationCancelled):
        video_bytes(_frames(160, 96), np.arange(10.0), width=160, height=96, cancel=_SetAfter(3))
    assert list(private_tmp.iterdir()) == []


def _session(ledger: MemoryLedger | None = None) -> tuple[Session, FakeClient]:
    scn = load_scenario("seed_torque_free").replace(duration=20.0, step=0.1)
    client = FakeClient()
    s = Session(
        client, scn, model=SpacecraftModel(b"", trimesh.creation.box(), "box"), ledger=ledger
    )
    wait_shown(s)
    return s, client


def _click(client: FakeClient, label: str) -> None:
    client.gui.by_label[label].user_sets(True)


def test_cross_session_aem_button_downloads_the_trajectory(tmp_path):
    s, client = _session()
    try:
        _click(client, EXPORT_LABELS["aem"])
        assert s.exports.wait_idle(30.0)
        ((name, data),) = client.downloads
        assert name == "seed_torque_free.aem"
        aem = _read_back(data, tmp_path)
        assert s.trajectory is not None
        np.testing.assert_allclose(aem.t, s.trajectory.t, rtol=0, atol=1e-14)
        np.testing.assert_allclose(aem.q_BN, s.trajectory.q, rtol=0, atol=1e-15)
        assert s._ledger.tab_total(s._tab) == s._ledger.total  # the export slot is released
    finally:
        s.close()


def test_invariant_over_budget_export_is_refused_with_a_message():
    # A tab budget that holds this 201-sample compute but not a lesson page (64 MiB).
    s, client = _session(MemoryLedger(server_budget=2**30, tab_budget=32 * 2**20))
    try:
        _click(client, EXPORT_LABELS["html"])
        assert s.exports.wait_idle(10.0)
        assert client.downloads == []
        assert "this lesson page export needs ~64 MiB" in s.status_text
        assert "32 MiB per tab" in s.status_text
    finally:
        s.close()


def test_invariant_default_video_spans_the_run():
    s, _client = _session()
    try:
        times = s.exports_panel.video_times(20.0)
        assert len(times) == round(VIDEO_FPS * VIDEO_DURATION_S)
        assert times[0] == 0.0 and times[-1] == 20.0
    finally:
        s.close()
