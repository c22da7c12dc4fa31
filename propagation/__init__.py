"""Attitude Lab's numerical core: pure numpy/scipy, no viewer dependencies.

Conventions (docs/conventions.md): quaternions ``q_BN = [x, y, z, w]`` (scalar last, Hamilton
product), ``R(q)`` maps body to inertial components, ``dcm_BN = C(q) = R(q)^T`` maps inertial to
body components; SI units inside, degrees only where a name says ``_deg``.

Stable API::

    load_scenario(path_or_preset_name) -> Scenario
    propagate_scenario(scenario) -> Trajectory
    propagate(inertia_B=..., omega0_B=..., q0=..., duration=..., step=..., method="rk45")
"""

from __future__ import annotations

from typing import Any

from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.dispatch import (
    METHODS,
    MethodNotApplicable,
    Problem,
    propagate,
    run_problem,
)

__all__ = [
    "METHODS",
    "MethodNotApplicable",
    "Problem",
    "Scenario",
    "ScenarioError",
    "Trajectory",
    "list_presets",
    "load_scenario",
    "load_scenario_text",
    "propagate",
    "propagate_scenario",
    "run_problem",
]

_SCENARIO_NAMES = {
    "Scenario",
    "ScenarioError",
    "list_presets",
    "load_scenario",
    "load_scenario_text",
    "propagate_scenario",
}


def __getattr__(name: str) -> Any:
    # Scenario loading pulls in TOML parsing; import it on first use only.
    if name in _SCENARIO_NAMES:
        from attitude_lab.propagation.scenarios import scenario as scenarios

        return getattr(scenarios, name)
    raise AttributeError(f"module 'propagation' has no attribute {name!r}")
