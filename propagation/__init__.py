"""Attitude Lab's numerical core: pure numpy/scipy/numba, no viewer dependencies.

Conventions (docs/conventions.md): quaternions ``q_BN = [x, y, z, w]`` (scalar last, Hamilton
product), ``R(q)`` maps body to inertial components, ``dcm_BN = C(q) = R(q)^T`` maps inertial to
body components; SI units inside, degrees only where a name says ``_deg``.

Stable API::

    load_scenario(path_or_preset_name) -> Scenario
    propagate_scenario(scenario) -> Trajectory
    propagate(inertia_B=..., omega0_B=..., q0=..., duration=..., step=..., method="rk45")
    METHODS                      # name -> Method (run, cost model), the static registry

The keyword-form propagator is :func:`propagation.dispatch.propagate` (module
``propagation.dispatch``); ``propagation.propagate`` is that function, not a module.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.methods.base import MethodNotApplicable, Problem

if TYPE_CHECKING:
    from attitude_lab.propagation.dispatch import propagate, run_problem
    from attitude_lab.propagation.methods.registry import METHODS
    from attitude_lab.propagation.scenarios.scenario import (
        Scenario,
        ScenarioError,
        list_presets,
        load_scenario,
        load_scenario_text,
        propagate_scenario,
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

_DISPATCH_NAMES = {"propagate", "run_problem"}
_SCENARIO_NAMES = {
    "Scenario",
    "ScenarioError",
    "list_presets",
    "load_scenario",
    "load_scenario_text",
    "propagate_scenario",
}


def __getattr__(name: str) -> Any:
    # PEP 562: the registry imports every method (numba, scipy.special) and the scenarios TOML
    # parsing; both load on first use, so that import attitude_lab.propagation stays light
    # (benchmarks/bench_startup.py).
    if name == "METHODS":
        # the static method registry (imports every method, numba): on first use, start-up speed
        from attitude_lab.propagation.methods import registry

        return registry.METHODS
    if name in _DISPATCH_NAMES:
        # the dispatcher and its method registry (numba): on first use, start-up speed
        from attitude_lab.propagation import dispatch

        return getattr(dispatch, name)
    if name in _SCENARIO_NAMES:
        # scenario loading (TOML, rate profiles): on first use, start-up speed
        from attitude_lab.propagation.scenarios import scenario

        return getattr(scenario, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
