"""Presenter setting and polhode trail (issue 9 sec. 6, issue 7 sec. 4):
viewer/panels/presentation.py.

Oracles: the definitions of the pure helpers checked against brute-force recounts
(cross-implementation), invariants of the chunking (the revealed chunks and the head are
exactly the segments up to t), the WCAG 2.1 non-text contrast threshold (3:1, success
criterion 1.4.11) for the lines of each theme against its canvas, and the messages a real
viser scene queues (the path is sent once; playback sends only visibility and a small head).
"""

from __future__ import annotations

import numpy as np
import pytest
from attitude_lab.propagation.scenarios.scenario import load_scenario, propagate_scenario
from attitude_lab.viewer.panels.presentation import (
    PRESENTATION_LABELS,
    THEMES,
    PresentationController,
    chunk_size,
    revealed_segments,
    split_chunks,
    style_for,
    time_colours,
    trail_layout,
    vertex_colours,
)

#: Canvas colours: light = white; dark = viser's dark canvas as Chromium draws it (measured
#: in a page screenshot: RGB (20, 20, 20)).
BACKGROUND = {"light": (255, 255, 255), "dark": (20, 20, 20)}


def _luminance(rgb) -> float:
    """WCAG 2.1 relative luminance of an sRGB colour (0-255)."""
    c = np.asarray(rgb, dtype=float) / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return float(lin @ [0.2126, 0.7152, 0.0722])


def _contrast(a, b) -> float:
    la, lb = sorted((_luminance(a), _luminance(b)), reverse=True)
    return (la + 0.05) / (lb + 0.05)


# ---- pure helpers -----------------------------------------------------------------------------


def test_cross_revealed_segments_matches_a_brute_force_count():
    rng = np.random.default_rng(7)
    path_t = np.cumsum(rng.uniform(0.01, 1.0, 200))
    for t in [path_t[0] - 1.0, *rng.uniform(path_t[0] - 1, path_t[-1] + 1, 300), *path_t]:
        expected = int(np.sum(path_t[1:] <= t))  # segments whose end time has passed
        assert revealed_segments(path_t, float(t)) == expected, t


def test_invariant_revealed_segments_at_the_ends_and_refusals():
    path_t = np.linspace(0.0, 10.0, 11)
    assert revealed_segments(path_t, 0.0) == 0
    assert revealed_segments(path_t, 10.0) == 10
    assert revealed_segments(path_t, 1e9) == 10
    with pytest.raises(ValueError, match="t must be a finite time"):
        revealed_segments(path_t, float("nan"))
    with pytest.raises(ValueError, match="path_t must be a 1-D array"):
        revealed_segments(np.zeros((2, 2)), 0.0)


@pytest.mark.parametrize("m", [0, 1, 7, 64, 1000, 2999, 3000])
def test_invariant_chunks_and_head_are_exactly_the_revealed_segments(m):
    size = chunk_size(m)
    assert 8 <= size <= 64
    chunks = split_chunks(m, size)
    covered = [i for a, b in chunks for i in range(a, b)]
    assert covered == list(range(m))
    for n in sorted({0, min(1, m), m // 3, m // 2, max(m - 1, 0), m}):
        full, (h0, h1) = trail_layout(n, chunks)
        shown = [i for a, b in chunks[:full] for i in range(a, b)] + list(range(h0, h1))
        assert shown == list(range(n)), (m, n)
        assert h1 - h0 <= size  # the head never re-sends more than one chunk


def test_invariant_split_chunks_refuses_a_bad_size():
    with pytest.raises(ValueError, match="chunk size must be >= 1"):
        split_chunks(10, 0)
    with pytest.raises(ValueError, match="n_segments must be >= 0"):
        chunk_size(-1)


def test_invariant_time_colours_follow_the_ramp_and_are_continuous():
    ramp = ((100, 0, 200), (200, 20, 20), (250, 150, 0))
    path_t = np.array([0.0, 1.0, 2.0, 5.0, 10.0])  # the middle time, 5, is a vertex
    cols = time_colours(path_t, ramp)
    assert cols.shape == (4, 2, 3) and cols.dtype == np.uint8
    assert tuple(cols[0, 0]) == ramp[0] and tuple(cols[-1, 1]) == ramp[2]
    assert tuple(cols[2, 1]) == ramp[1]  # vertex at t = 5, halfway
    assert np.array_equal(cols[:-1, 1], cols[1:, 0])  # segment ends meet
    # Linear in time between the stops: the vertex at t = 2 is 2/5 of the way to the middle.
    expected = np.rint(np.array(ramp[0]) + 0.4 * (np.array(ramp[1]) - np.array(ramp[0])))
    assert np.array_equal(cols[1, 1], expected)
    with pytest.raises(ValueError, match="at least 2 vertex times"):
        time_colours(np.array([1.0]), ramp)


def test_published_vertex_colours_are_the_srgb_decoding():
    """IEC 61966-2-1: sRGB 0.5 is linear 0.2140; encoding the sent value back (as three.js
    does on output) gives the colour asked for within the 8-bit rounding."""
    assert vertex_colours(np.array([128, 0, 255], np.uint8)).tolist() == [55, 0, 255]
    asked = np.arange(256, dtype=np.uint8)
    lin = vertex_colours(asked).astype(float) / 255.0
    shown = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055) * 255.0
    bright = asked >= 60  # the path's channels that carry its hue; darker ones read as dark
    assert np.max(np.abs(shown[bright] - asked[bright])) <= 3.0


@pytest.mark.parametrize("name", sorted(THEMES))
def test_published_every_line_colour_has_3_to_1_contrast_on_its_canvas(name):
    """WCAG 2.1 SC 1.4.11 (non-text contrast): graphical objects need 3:1 with their
    background; the separatrices, the inertial axes, the path and the ends of the time ramp."""
    theme, bg = THEMES[name], BACKGROUND[name]
    for what, rgb in [
        ("separatrices", theme.separatrices),
        ("inertial axes", theme.inertial_axes),
        ("path", theme.path),
        ("ramp start", theme.ramp[0]),
        ("ramp end", theme.ramp[2]),
    ]:
        assert _contrast(rgb, bg) >= 3.0, (name, what, rgb, _contrast(rgb, bg))


def test_invariant_light_theme_is_todays_scene_and_presenter_is_larger():
    from attitude_lab.viewer.scene.views import RED

    assert THEMES["light"].path == RED and not THEMES["light"].dark_mode
    assert THEMES["dark"].dark_mode
    normal, big = style_for(False), style_for(True)
    assert big.line_scale > normal.line_scale == 1.0
    assert big.label_scale > normal.label_scale == 1.0
    assert big.plot_line_width > normal.plot_line_width


# ---- the controller against a real viser scene ------------------------------------------------


class _Client:
    def __init__(self, gui) -> None:
        self.gui = gui
        self.themes: list[dict] = []


@pytest.fixture(scope="module")
def scene_setup():
    import viser
    from attitude_lab.viewer.compute.geometry import prepare_geometry
    from attitude_lab.viewer.scene.views import SceneHandles, load_spacecraft_model

    server = viser.ViserServer(port=0, verbose=False)
    try:
        scene = SceneHandles(server.scene, load_spacecraft_model())
        traj = propagate_scenario(load_scenario("seed_torque_free").replace(duration=300.0))
        geom = prepare_geometry(traj)
        scene.show_geometry(geom)
        yield server, scene, geom
    finally:
        server.stop()


def _controller(server, scene, path_on=lambda: True):
    client = _Client(server.gui)
    original = server.gui.configure_theme

    def record(**kwargs):
        client.themes.append(kwargs)
        original(**kwargs)

    client.gui = type("G", (), {"configure_theme": staticmethod(record)})()
    panel = {k: server.gui.add_checkbox(label, False) for k, label in PRESENTATION_LABELS.items()}
    ctl = PresentationController(client, scene, panel, redraw=lambda: None, path_visible=path_on)
    return ctl, client


def _record_messages(server):
    sent: list = []
    api = server.scene
    original = api._queue_scene_message

    def queue(message):
        sent.append(message)
        original(message)

    api._queue_scene_message = queue
    return sent, lambda: setattr(api, "_queue_scene_message", original)


def test_invariant_trail_reveals_the_path_up_to_t_sending_it_once(scene_setup):
    server, scene, geom = scene_setup
    ctl, _client = _controller(server, scene)
    ctl.on_geometry(geom)
    ctl.request(trail=True)
    sent, restore = _record_messages(server)
    try:
        ctl.show(0.0)
        created = [m for m in sent if type(m).__name__ == "LineSegmentsMessage"]
        trail = ctl._trail
        assert trail is not None and len(created) == len(trail.nodes) + 1  # chunks + head
        sent_path = np.concatenate([m.props.points for m in created[:-1]])
        assert np.array_equal(sent_path, geom.path)  # the whole path, once
        assert not scene.path.visible  # the full path node is hidden in trail mode
        assert not any(n.visible for n in trail.nodes) and not trail.head.visible
        sent.clear()
        times = np.linspace(0.0, float(geom.path_t[-1]), 400)
        size = chunk_size(geom.path.shape[0])
        for t in times:
            ctl.show(float(t))
            n = revealed_segments(geom.path_t, float(t))
            full, (h0, h1) = trail_layout(n, trail.chunks)
            shown = sum(len(node.points) for node in trail.nodes if node.visible)
            shown += (h1 - h0) if trail.head.visible else 0
            assert shown == n, (t, shown, n)
        assert not [m for m in sent if type(m).__name__ == "LineSegmentsMessage"]
        for m in sent:  # playback: visibility toggles and the head's few segments only
            if type(m).__name__ == "SceneNodeUpdateMessage" and "points" in m.updates:
                assert m.name == trail.head.name and len(m.updates["points"]) <= size
        assert all(n.visible for n in trail.nodes)  # at the end the whole path shows
        # Back to the full path: one node, visible; the trail hidden.
        ctl.request(trail=False)
        ctl.show(10.0)
        assert scene.path.visible and not any(n.visible for n in trail.nodes)
    finally:
        restore()


def test_invariant_trail_follows_the_path_toggle(scene_setup):
    server, scene, geom = scene_setup
    on = {"path": True}
    ctl, _client = _controller(server, scene, path_on=lambda: on["path"])
    ctl.on_geometry(geom)
    ctl.request(trail=True, time_colour=True)
    ctl.show(float(geom.path_t[-1]))
    assert all(n.visible for n in ctl._trail.nodes)
    colours = np.concatenate([n.colors for n in ctl._trail.nodes])
    expected = vertex_colours(time_colours(geom.path_t, THEMES["light"].ramp))
    assert np.array_equal(colours, expected)
    on["path"] = False
    ctl.path_redraw()
    ctl.show(float(geom.path_t[-1]))
    assert not any(n.visible for n in ctl._trail.nodes) and not scene.path.visible


def test_invariant_presenter_and_dark_theme_change_sizes_colours_and_theme(scene_setup):
    server, scene, geom = scene_setup
    ctl, client = _controller(server, scene)
    ctl.on_geometry(geom)
    sep0, shaft0 = float(scene.separatrices.thickness), float(scene.omega.shaft_radius)
    ctl.request(presenter=True, dark=True)
    ctl.show(0.0)
    assert client.themes[-1] == {"dark_mode": True, "control_width": "large"}
    assert scene.separatrices.thickness == pytest.approx(2.0 * sep0)
    assert scene.omega.shaft_radius == pytest.approx(2.0 * shaft0)
    assert all(lbl.font_screen_scale > 1.0 for lbl in scene.labels.values())
    assert tuple(np.asarray(scene.separatrices.colors).reshape(-1)[:3]) == (
        THEMES["dark"].separatrices
    )
    assert ctl.plot_line_width == style_for(True).plot_line_width
    ctl.request(presenter=False, dark=False)
    ctl.show(0.0)
    assert client.themes[-1] == {"dark_mode": False, "control_width": "medium"}
    assert scene.separatrices.thickness == pytest.approx(sep0)
    assert scene.omega.shaft_radius == pytest.approx(shaft0)
    assert tuple(np.asarray(scene.separatrices.colors).reshape(-1)[:3]) == (
        THEMES["light"].separatrices
    )


def test_invariant_request_refuses_an_unknown_setting(scene_setup):
    server, scene, _geom = scene_setup
    ctl, _client = _controller(server, scene)
    with pytest.raises(ValueError, match="unknown presentation setting.*sparkle"):
        ctl.request(sparkle=True)
