"""What the panel shows and what it reads: a scenario into the controls, the controls into changes.

Pure functions of a :class:`~viewer.panels.gui.GuiHandles` (no session state, no scene): the session
calls :func:`show_scenario` after a change or a refusal and :func:`read_changes` from a GUI
callback. Values are set programmatically, which the session's callbacks ignore (their event
has no client), so showing a scenario never records a change.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from attitude_lab.propagation.core.conversions import dcm_to_euler, quat_to_dcm
from attitude_lab.propagation.scenarios.scenario import Scenario
from attitude_lab.viewer.compute.inertia import principal_from_inertia
from attitude_lab.viewer.compute.settings import (
    format_number,
    nice_ceil,
    parse_number,
    parse_tolerance,
)
from attitude_lab.viewer.compute.text import Markdown, md
from attitude_lab.viewer.panels.gui import LABELS, GuiHandles
from numpy.typing import ArrayLike

__all__ = [
    "read_changes",
    "set_quiet",
    "show_attitude",
    "show_attitude_input",
    "show_play_button",
    "show_preset_choice",
    "show_scenario",
    "show_tensor",
]

#: Control groups :func:`read_changes` reads.
GROUPS = ("inertia", "rates", "attitude", "torque", "integrator")


def set_quiet(handle: Any, value: Any) -> None:
    """Set a control's value without it counting as a user change (callbacks ignore it)."""
    handle.value = value


def show_tensor(gui: GuiHandles, inertia_B: ArrayLike) -> None:
    """The inertia readout shows the ``(3, 3)`` tensor [kg m^2]."""
    rows = "\n".join(
        f"    [{r[0]:10.4g} {r[1]:10.4g} {r[2]:10.4g}]" for r in np.asarray(inertia_B, dtype=float)
    )
    # Numbers only (formatted here), in an indented code block, where escapes would show.
    gui.tensor_readout.content = md("Inertia tensor [kg m^2]:\n\n{rows}", rows=Markdown(rows))


def show_attitude(gui: GuiHandles, q0: ArrayLike, seq: str | None = None) -> None:
    """Both attitude inputs (Euler sliders in ``seq``, quaternion fields) show ``q0`` ``(4,)``.

    Each representation is read back whole by :func:`read_changes`, so the hidden one must
    never keep stale values (editing it would silently undo the other's changes).
    """
    seq = gui.euler_sequence.value if seq is None else seq
    q = np.asarray(q0, dtype=float)
    euler = dcm_to_euler(quat_to_dcm(q), sequence=seq, degrees=True)
    for h, v in zip(gui.euler, euler, strict=True):
        set_quiet(h, float(v))
    for h, v in zip(gui.quat, q, strict=True):
        set_quiet(h, format_number(v))


def show_attitude_input(gui: GuiHandles, *, quaternion: bool) -> None:
    """Show the quaternion fields or the Euler sliders (with their sequence), not both."""
    for h in gui.quat:
        h.visible = quaternion
    for h in (*gui.euler, gui.euler_sequence):
        h.visible = not quaternion


def show_scenario(gui: GuiHandles, s: Scenario, changes: dict[str, Any] | None = None) -> None:
    """Show scenario ``s`` in the controls (all but the preset dropdown).

    ``changes`` (the keys just applied) keep the principal moments and axes as typed: the
    decomposition of the tensor may order or sign them differently.
    """
    moments, angles = principal_from_inertia(s.inertia_B)
    if changes and "principal_moments" in changes:
        moments = np.asarray(changes["principal_moments"], dtype=float)
        angles = np.asarray(changes.get("principal_axes_euler_deg", angles), dtype=float)
    top = float(np.max(moments))
    hi = float(10 ** np.ceil(np.log10(3.0 * top)))
    for h, v in zip(gui.moments, moments, strict=True):
        if h.max < v or h.max > 20 * top:
            h.max = hi
            h.step = hi / 10000.0
        set_quiet(h, float(v))
    for h, v in zip(gui.axes, angles, strict=True):
        set_quiet(h, float(np.clip(v, -180.0, 180.0)))
    show_tensor(gui, s.inertia_B)
    rates = np.degrees(np.asarray(s.omega0_B))
    lim = nice_ceil(float(max(30.0, 2.0 * np.max(np.abs(rates)))))
    for h, v in zip(gui.rates, rates, strict=True):
        if h.max < abs(v) or h.max != lim:
            h.min, h.max = -lim, lim
        set_quiet(h, float(v))
    seq = gui.euler_sequence.value
    att = s.initial_attitude
    if att is not None and att.kind == "euler" and att.sensor_to_body is None:
        seq = att.euler_sequence
        set_quiet(gui.euler_sequence, seq)
    show_attitude(gui, np.asarray(s.q0), seq)
    note = ""
    if att is not None and att.sensor_to_body is not None:
        note = (
            "The file gives the attitude of a sensor frame; shown here is the body attitude q_BN."
        )
    gui.attitude_note.content = note
    torque = np.zeros(3) if s.torque_B is None else np.asarray(s.torque_B)
    for h, v in zip(gui.torque, torque, strict=True):
        set_quiet(h, format_number(v))
    set_quiet(gui.method, s.method)
    set_quiet(gui.rtol, "" if s.rtol is None else f"{s.rtol:g}")
    set_quiet(gui.atol, "" if s.atol is None else f"{s.atol:g}")
    set_quiet(gui.duration, format_number(s.duration))
    set_quiet(gui.step, format_number(s.step))


def show_preset_choice(
    gui: GuiHandles, label: str, presets: Sequence[str], preset: str | None
) -> None:
    """The preset dropdown shows ``preset`` while the scenario is that preset, else ``label``
    (e.g. "edited from dzhanibekov" or a file's name) above the presets."""
    if preset is not None:
        options = list(presets)
        value = preset
    else:
        options = [label, *presets]
        value = label
    if tuple(gui.preset.options) != tuple(options):
        gui.preset.options = options
    set_quiet(gui.preset, value)


def show_play_button(gui: GuiHandles, *, playing: bool) -> None:
    """The Play/Pause button offers what a click does next."""
    gui.play.label = LABELS["pause"] if playing else LABELS["play"]
    gui.play.icon = "player-pause" if playing else "player-play"


def read_changes(gui: GuiHandles, groups: Sequence[str]) -> dict[str, Any]:
    """The settings the controls of ``groups`` (of :data:`GROUPS`) hold, as
    :func:`viewer.compute.settings.scenario_with` changes; ``ValueError`` naming a field that is
    not a
    number."""
    changes: dict[str, Any] = {}
    if "inertia" in groups:
        changes["principal_moments"] = tuple(float(h.value) for h in gui.moments)
        changes["principal_axes_euler_deg"] = tuple(float(h.value) for h in gui.axes)
    if "rates" in groups:
        changes["rates_deg_s"] = tuple(float(h.value) for h in gui.rates)
    if "attitude" in groups:
        if gui.attitude_input.value == "Quaternion":
            changes["q0"] = tuple(
                parse_number(h.value, lbl) for h, lbl in zip(gui.quat, LABELS["quat"], strict=True)
            )
        else:
            changes["euler_deg"] = tuple(float(h.value) for h in gui.euler)
            changes["euler_sequence"] = gui.euler_sequence.value
    if "torque" in groups:
        changes["torque_B"] = tuple(
            parse_number(h.value, lbl) for h, lbl in zip(gui.torque, LABELS["torque"], strict=True)
        )
    if "integrator" in groups:
        changes["method"] = gui.method.value
        changes["rtol"] = parse_tolerance(gui.rtol.value, LABELS["rtol"])
        changes["atol"] = parse_tolerance(gui.atol.value, LABELS["atol"])
        changes["duration"] = parse_number(gui.duration.value, LABELS["duration"])
        changes["step"] = parse_number(gui.step.value, LABELS["step"])
    return changes
