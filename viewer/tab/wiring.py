"""The callbacks of a tab's controls: each only records a change or a display request.

A callback runs on viser's thread: it reads its control, records the change through the
tab's public interface (:class:`WiredTab`, implemented by :class:`viewer.tab.session.Session`)
and returns; the compute thread and the loop's tick do the work. Programmatic sets (the event
has no client) are ignored: they are the tab showing its own state.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from attitude_lab.viewer.panels import controls
from attitude_lab.viewer.panels.tab_port import TabPort
from attitude_lab.viewer.scene.views import CAMERA_FRAMES, VIEWS
from attitude_lab.viewer.tab.exports import TabExports
from attitude_lab.viewer.tab.loading import inertia_from_mesh, load_preset, load_upload

__all__ = ["WiredTab", "wire_controls"]


class WiredTab(TabPort, Protocol):
    """What the controls' callbacks ask of the tab, beyond :class:`TabPort`."""

    exports: TabExports
    presets: list[str]
    mesh: Any

    def show_plot_toggles(self) -> None: ...

    def toggle_play(self) -> None: ...


def _user(fn: Callable[[], None]) -> Callable[[Any], None]:
    """A callback running ``fn`` for a user's change only (not our own programmatic set)."""

    def cb(event: Any) -> None:
        if event.client is not None:
            fn()

    return cb


def record_controls(tab: WiredTab, *groups: str) -> None:
    """Read the controls of ``groups`` and record them (a GUI callback's whole job)."""
    try:
        changes = controls.read_changes(tab.gui, groups)
    except ValueError as exc:
        with tab.lock:
            tab.refuse_input(str(exc))
            tab.revert_controls()
        return
    tab.record(changes)


def _on_sequence(tab: WiredTab) -> None:
    """New Euler sequence: same attitude, its angles in that sequence (sliders and plots)."""
    tab.playback.request_replot()
    if tab.gui.attitude_input.value != "Quaternion":
        tab.apply(euler_sequence=tab.gui.euler_sequence.value)
    else:
        with tab.lock:
            controls.show_attitude(tab.gui, np.asarray(tab.draft.q0))


def _on_attitude_input(tab: WiredTab) -> None:
    with tab.lock:  # the input shown must hold the newest q0
        controls.show_attitude(tab.gui, np.asarray(tab.draft.q0))
        quaternion = tab.gui.attitude_input.value == "Quaternion"
        controls.show_attitude_input(tab.gui, quaternion=quaternion)


def _on_view(tab: WiredTab, view: Any, frame: Any) -> None:
    with tab.lock:  # the message guard already refuses other values
        if view in VIEWS:
            tab.view = view
            tab.playback.request_view()
        if frame in CAMERA_FRAMES:
            tab.camera_frame = frame
            tab.playback.request_view()


def _on_visible(tab: WiredTab, key: str, box: Any) -> None:
    tab.playback.request_visible(key, bool(box.value))


def _on_speed(tab: WiredTab, speed: float) -> None:
    with tab.lock:
        tab.clock.speed = speed
    tab.playback.request_redraw()


def wire_controls(tab: WiredTab) -> None:
    """Attach the callbacks of the tab's own controls (the panels wire theirs)."""
    g, user = tab.gui, _user
    for group, handles in (
        ("inertia", (*g.moments, *g.axes)),
        ("rates", g.rates),
        # Not the sequence dropdown: its change re-expresses the attitude (_on_sequence); read
        # with the Euler sliders it would reinterpret their old angles in the new sequence.
        ("attitude", (*g.euler, *g.quat)),
        ("torque", g.torque),
        ("integrator", (g.method, g.rtol, g.atol, g.duration, g.step)),
    ):
        for h in handles:
            h.on_update(user(functools.partial(record_controls, tab, group)))
    g.euler_sequence.on_update(user(functools.partial(_on_sequence, tab)))
    g.attitude_input.on_update(user(functools.partial(_on_attitude_input, tab)))
    g.preset.on_update(user(lambda: load_preset(tab, g.preset.value, tab.presets)))
    g.upload.on_upload(lambda event: load_upload(tab, event))
    g.toml.on_click(lambda _e: tab.exports.download_toml())
    g.csv.on_click(lambda _e: tab.exports.download_csv())
    g.screenshot.on_click(lambda _e: tab.exports.screenshot())
    g.mesh_inertia.on_click(lambda _e: inertia_from_mesh(tab, tab.mesh, g.mesh_mass.value))
    g.play.on_click(lambda _e: tab.toggle_play())
    g.speed.on_update(user(lambda: _on_speed(tab, float(g.speed.value))))
    g.loop.on_update(user(lambda: setattr(tab.clock, "loop", bool(g.loop.value))))
    g.time.on_update(user(lambda: tab.playback.request_time(float(g.time.value))))
    g.view.on_update(user(lambda: _on_view(tab, g.view.value, None)))
    g.camera_frame.on_update(user(lambda: _on_view(tab, None, g.camera_frame.value)))
    for key, box in g.display.items():
        box.on_update(user(functools.partial(_on_visible, tab, key, box)))
    for box in g.plot_toggles.values():
        box.on_update(user(tab.show_plot_toggles))
    g.unwrap.on_update(user(tab.playback.request_replot))
