"""The viewer's budgets: CPU per compute, memory per tab and for the whole server.

One server serves a class, so every request a tab makes is priced before it starts and refused
(with a message naming what to change; the last valid state stays on screen) when it is over
budget:

* **CPU**: a compute whose estimated work
  (:func:`propagation.scenarios.scenario.estimate_scenario_work`, "CPU seconds on a laptop") exceeds
  :data:`COMPUTE_BUDGET_S` (1.5 estimated CPU seconds) is refused before it starts; the
  library's own ``max_steps`` limits stay as a backstop.
* **Memory per tab**: :data:`TAB_MEMORY_BUDGET` (256 MiB) for one request: a compute is priced
  at :data:`COMPUTE_BYTES_PER_SAMPLE` per output sample (peak while propagating and preparing
  the display), a CSV export at :data:`EXPORT_BYTES_PER_SAMPLE` (CSV text, its bytes and the
  columns). Both allow about 290 000 samples
  (:func:`max_samples`), so the largest computable case can always be exported.
* **Memory server-wide**: :data:`SERVER_MEMORY_BUDGET` (1.5 GiB) for everything held at once:
  each tab's shown trajectory (:data:`HELD_BYTES_PER_SAMPLE`),
  its running compute, its running export and its loaded sweep results (their decoded bytes,
  :data:`viewer.panels.results_map.MAX_TABLE_BYTES` at most) (:class:`MemoryLedger`).

The prices per sample are tracemalloc peaks of ``prepare_display``, the shown trajectory and
the CSV export, with a margin; ``tests/test_memory.py`` checks that a server at these
budgets gives its memory back.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

from attitude_lab.propagation.core.limits import WorkEstimate
from attitude_lab.propagation.scenarios.scenario import Scenario, estimate_scenario_work

__all__ = [
    "COMPUTE_BUDGET_S",
    "COMPUTE_BYTES_PER_SAMPLE",
    "EXPORT_BYTES_PER_SAMPLE",
    "HELD_BYTES_PER_SAMPLE",
    "LIGHT_COMPUTE_S",
    "SERVER_MEMORY_BUDGET",
    "TAB_MEMORY_BUDGET",
    "BudgetExceeded",
    "MemoryLedger",
    "AdmittedChange",
    "admit_compute",
    "estimate_change",
    "compute_niceness",
    "export_bytes",
    "max_samples",
]

#: Estimated CPU seconds one compute may cost (``estimate_scenario_work``).
COMPUTE_BUDGET_S = 1.5
#: Computes estimated below this run at normal priority; heavier ones are niced (Linux).
LIGHT_COMPUTE_S = 0.2
#: Nice value added to the thread of a heavy compute (yields to light ones and the animation).
HEAVY_NICENESS = 10
#: Memory one request of one tab may take [bytes].
TAB_MEMORY_BUDGET = 256 * 2**20
#: Memory all tabs together may hold [bytes].
SERVER_MEMORY_BUDGET = 1536 * 2**20
#: Peak bytes per output sample of a compute (propagation + display data, with a margin).
COMPUTE_BYTES_PER_SAMPLE = 900
#: Bytes per sample a shown trajectory keeps (trajectory + display data, with a margin).
HELD_BYTES_PER_SAMPLE = 250
#: Peak bytes per sample of a CSV export (text, bytes, columns, with a margin).
EXPORT_BYTES_PER_SAMPLE = 900

_MIB = 2**20


class BudgetExceeded(ValueError):
    """A request is over one of the viewer's budgets; the message says which and what to do."""


def max_samples(*, tab_budget: int = TAB_MEMORY_BUDGET) -> int:
    """The largest number of output samples one tab may compute and export."""
    return tab_budget // max(COMPUTE_BYTES_PER_SAMPLE, EXPORT_BYTES_PER_SAMPLE)


def _what_to_change(s: Scenario) -> str:
    return (
        f"shorten the duration (now {s.duration:g} s), lengthen the output step "
        f"(now {s.step:g} s), lower the rates or the torque, or loosen rtol/atol"
    )


def admit_compute(
    scenario: Scenario,
    *,
    budget_s: float = COMPUTE_BUDGET_S,
    tab_budget: int = TAB_MEMORY_BUDGET,
) -> WorkEstimate:
    """The work estimate of ``scenario``, or :class:`BudgetExceeded` if it is over a budget.

    Refused: estimated CPU above ``budget_s`` (inf for absurd rates or torques), or more output
    samples than ``tab_budget`` allows (:data:`COMPUTE_BYTES_PER_SAMPLE` each).
    """
    try:
        est = estimate_scenario_work(scenario)
    except (ValueError, OverflowError, ZeroDivisionError) as exc:
        raise BudgetExceeded(f"cannot estimate the work of this change: {exc}") from None
    if not est.seconds <= budget_s:  # also NaN
        shown = "an unbounded time" if not math.isfinite(est.seconds) else f"~{est.seconds:.3g} s"
        raise BudgetExceeded(
            f"this change would take {shown} of computing, above this server's limit of "
            f"{budget_s:g} s per compute ({est.detail}); {_what_to_change(scenario)}"
        )
    needed = est.samples * COMPUTE_BYTES_PER_SAMPLE
    if needed > tab_budget:
        raise BudgetExceeded(
            f"this change gives {est.samples} output samples (~{needed / _MIB:.0f} MiB), above "
            f"this server's limit of {max_samples(tab_budget=tab_budget)} samples "
            f"({tab_budget / _MIB:.0f} MiB) per tab; lengthen the output step "
            f"(now {scenario.step:g} s) or shorten the duration (now {scenario.duration:g} s)"
        )
    return est


def compute_niceness(est: WorkEstimate | None) -> int:
    """Nice value to add for a compute of estimate ``est`` (0 for light ones)."""
    if est is None or est.seconds < LIGHT_COMPUTE_S:
        return 0
    return HEAVY_NICENESS


@dataclass(frozen=True)
class AdmittedChange:
    """A change admitted against the budgets: its scenario and its one work estimate.

    The estimate is computed once, where the change is admitted (:func:`admit_compute`), and
    this object carries it to every consumer: the compute thread's niceness, the pool's lane,
    the reference's pricing and the propagation itself.
    """

    scenario: Scenario
    estimate: WorkEstimate | None

    @property
    def niceness(self) -> int:
        """:func:`compute_niceness` of the estimate (heavy computes yield to light ones)."""
        return compute_niceness(self.estimate)


def estimate_change(scenario: Scenario) -> AdmittedChange:
    """``scenario`` with its estimate, pricing it against no budget (a change the caller has
    already admitted, or one that is refused later by the compute itself); an estimate that
    fails leaves ``estimate`` None (a light compute)."""
    try:
        est: WorkEstimate | None = admit_compute(scenario, budget_s=math.inf, tab_budget=2**62)
    except ValueError:
        est = None
    return AdmittedChange(scenario, est)


def export_bytes(samples: int) -> int:
    """Bytes a CSV export of ``samples`` samples is priced at."""
    return int(samples) * EXPORT_BYTES_PER_SAMPLE


@dataclass
class _Tab:
    held: int = 0  # the shown trajectory
    compute: int = 0  # the running compute (one per tab)
    export: int = 0  # the running export (one per tab)
    results: int = 0  # the loaded sweep results (viewer.panels.results_map)

    @property
    def total(self) -> int:
        return self.held + self.compute + self.export + self.results


class MemoryLedger:
    """Server-wide account of the memory the tabs hold or are about to use [bytes].

    ``reserve(tab, slot, nbytes)`` sets the tab's ``slot`` ("held", "compute", "export" or
    "results") to
    ``nbytes`` if the server total stays within ``server_budget`` (the slot's old value is
    replaced, not added: a tab has one compute, one export and one results table at a time) and
    the request alone within ``tab_budget``; else :class:`BudgetExceeded` (``advice``: what to
    change, in its message). ``release`` zeroes a slot, ``drop``
    forgets a closed tab. Thread-safe.
    """

    SLOTS = ("held", "compute", "export", "results")

    def __init__(
        self, *, server_budget: int = SERVER_MEMORY_BUDGET, tab_budget: int = TAB_MEMORY_BUDGET
    ) -> None:
        if server_budget <= 0 or tab_budget <= 0:
            raise ValueError("memory budgets must be > 0 bytes")
        self.server_budget = int(server_budget)
        self.tab_budget = int(tab_budget)
        self._tabs: dict[int, _Tab] = {}
        self._lock = threading.Lock()

    @property
    def total(self) -> int:
        with self._lock:
            return sum(t.total for t in self._tabs.values())

    def tab_total(self, tab: int) -> int:
        with self._lock:
            t = self._tabs.get(tab)
            return 0 if t is None else t.total

    def reserve(
        self,
        tab: int,
        slot: str,
        nbytes: int,
        *,
        what: str = "this request",
        advice: str | None = None,
    ) -> None:
        if slot not in self.SLOTS:
            raise ValueError(f"slot must be one of {', '.join(self.SLOTS)}; got {slot!r}")
        nbytes = int(nbytes)
        if slot != "held" and nbytes > self.tab_budget:
            raise BudgetExceeded(
                f"{what} needs ~{nbytes / _MIB:.0f} MiB, above this server's limit of "
                f"{self.tab_budget / _MIB:.0f} MiB per tab; "
                f"{advice or 'lengthen the output step or shorten the duration'}"
            )
        with self._lock:
            t = self._tabs.setdefault(tab, _Tab())
            others = sum(x.total for x in self._tabs.values()) - getattr(t, slot)
            if others + nbytes > self.server_budget:
                raise BudgetExceeded(
                    f"the server's memory budget ({self.server_budget / _MIB:.0f} MiB for all "
                    f"tabs) is taken ({others / _MIB:.0f} MiB in use by {len(self._tabs)} tab(s)) "
                    f"and {what} needs ~{nbytes / _MIB:.0f} MiB; "
                    f"{advice or 'try a shorter duration or a longer output step'}, or again later"
                )
            setattr(t, slot, nbytes)

    def release(self, tab: int, slot: str) -> None:
        with self._lock:
            t = self._tabs.get(tab)
            if t is not None:
                setattr(t, slot, 0)

    def drop(self, tab: int) -> None:
        with self._lock:
            self._tabs.pop(tab, None)
