"""A whole new scenario for a tab: a preset, an uploaded file, the mesh's inertia.

Each is admitted against the budgets before it replaces the tab's scenario; a refusal names
what was wrong and the last valid state stays on screen. The tab is seen through
:class:`~viewer.panels.tab_port.TabPort`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from attitude_lab.propagation.scenarios.scenario import (
    ScenarioError,
    load_scenario_text,
    preset_text,
)
from attitude_lab.viewer.compute.inertia import mesh_inertia
from attitude_lab.viewer.compute.labels import LABELS
from attitude_lab.viewer.compute.settings import parse_number
from attitude_lab.viewer.panels.tab_port import TabPort
from attitude_lab.viewer.server.security import UPLOAD_MAX_BYTES, bounded_problems

__all__ = ["inertia_from_mesh", "load_preset", "load_upload"]


def _problems(exc: ValueError) -> list[str]:
    return [str(m) for m in exc.problems] if isinstance(exc, ScenarioError) else [str(exc)]


def load_preset(tab: TabPort, name: Any, presets: Sequence[str]) -> None:
    """Load preset ``name``: a name this tab was offered, never a path (no file opened)."""
    if not isinstance(name, str) or name not in presets:
        # The message guard already refuses values outside the dropdown's options; this is
        # the dropdown's own entry for the current state ("edited from ...", a file).
        return
    try:
        scenario = load_scenario_text(preset_text(name), source=f"preset:{name}", name=name)
        with tab.lock:
            admitted = tab.admit(scenario)
    except ValueError as exc:
        with tab.lock:
            tab.refuse_input([f"preset {name}: {m}" for m in _problems(exc)])
            tab.revert_controls()
        return
    tab.load_scenario(scenario, preset=name, admitted=admitted)


def load_upload(tab: TabPort, event: Any) -> None:
    """Load an uploaded scenario file: at most :data:`UPLOAD_MAX_BYTES` (checked first)."""
    f = event.target.value
    shown = str(f.name or "the upload")[:100]
    try:
        if len(f.content) > UPLOAD_MAX_BYTES:
            raise ValueError(
                f"the file is {len(f.content)} bytes; at most {UPLOAD_MAX_BYTES} bytes "
                f"({UPLOAD_MAX_BYTES / 1e6:g} MB) can be uploaded"
            )
        scenario = load_scenario_text(f.content.decode("utf-8"), source=shown)
        with tab.lock:
            admitted = tab.admit(scenario)
    except (UnicodeDecodeError, ValueError) as exc:
        msg = _problems(exc) if isinstance(exc, ValueError) else [str(exc)]
        tab.refuse_input([f"cannot load {shown}: {m}" for m in bounded_problems(msg)])
        return
    tab.load_scenario(scenario, admitted=admitted)


def inertia_from_mesh(tab: TabPort, mesh: Any, mass_text: Any) -> None:
    """The inertia tensor of the spacecraft mesh at the mass typed in ``mass_text`` [kg]."""
    try:
        if mesh is None:
            raise ValueError("no spacecraft mesh is loaded")
        mass = parse_number(mass_text, LABELS["mesh_mass"])
        tensor, _mass = mesh_inertia(mesh, mass=mass)
    except ValueError as exc:
        tab.refuse_input(str(exc))
        return
    tab.apply(inertia_B=tensor)
