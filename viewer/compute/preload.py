"""Imported by the compute processes' fork server (:mod:`viewer.compute.pool`) only.

It imports the compute modules and runs one small compute of the default scenario, with the
reference and the Poinsot data, so the compiled kernels are loaded once in the fork server and
every worker forked from it starts warm. A failure here only costs the workers that warm-up.
"""

from __future__ import annotations

import logging

from attitude_lab.propagation.scenarios.scenario import DEFAULT_PRESET, load_scenario
from attitude_lab.viewer.compute.pool import ComputeRequest, compute_prepared


def _warm_up() -> None:
    try:
        scenario = load_scenario(DEFAULT_PRESET)
        compute_prepared(ComputeRequest(scenario, poinsot=True, reference=True))
    except Exception:  # never take the fork server down over a warm-up
        logging.getLogger(__name__).debug("compute warm-up failed", exc_info=True)


_warm_up()
