"""A tab's changes: validated on the newest settings, admitted against the budgets, queued.

A change (a control, :meth:`viewer.tab.session.Session.apply`, a preset, an upload, a run of
the results map) becomes a candidate :class:`~propagation.scenarios.scenario.Scenario`
(:func:`viewer.compute.settings.scenario_with`: an unphysical value is refused with a message
naming the field), is priced once (:func:`viewer.compute.budget.admit_compute`: its one
:class:`~propagation.core.limits.WorkEstimate`, carried by the
:class:`~viewer.compute.budget.AdmittedChange` to every consumer) and its memory reserved,
then queued on the tab's compute; a refusal leaves the last valid state on screen.
"""

from __future__ import annotations

import logging
from typing import Any

from attitude_lab.propagation.scenarios.scenario import Scenario, ScenarioError
from attitude_lab.viewer.compute.budget import (
    COMPUTE_BYTES_PER_SAMPLE,
    AdmittedChange,
    MemoryLedger,
    admit_compute,
    estimate_change,
)
from attitude_lab.viewer.compute.settings import file_label, scenario_with
from attitude_lab.viewer.panels import controls

__all__ = ["TabChanges"]

log = logging.getLogger(__name__)


class TabChanges:
    """The settings of one tab: the newest valid scenario asked for and where it came from.

    ``tab``: the session (its ``lock``, ``gui``, ``refuse``, ``playback``, ``lessons``);
    ``submit``: queues an admitted change on the tab's compute; ``extra_bytes(scenario)``:
    memory the reference adds to a compute.
    """

    def __init__(
        self,
        tab: Any,
        scenario: Scenario,
        *,
        preset: str | None,
        presets: list[str],
        ledger: MemoryLedger,
        tab_id: int,
    ) -> None:
        self._tab, self._ledger, self._tab_id = tab, ledger, tab_id
        self.draft = scenario  # newest valid settings requested
        self.presets = presets
        self._preset = preset
        # What the status calls the scenario: a preset, a file, "edited from ..." after edits.
        self._origin = preset if preset is not None else file_label(scenario)
        self._edited = False

    @property
    def label(self) -> str:
        """ "dzhanibekov", "my_case.toml" or "edited from dzhanibekov"."""
        return f"edited from {self._origin}" if self._edited else self._origin

    def admit(self, scenario: Scenario) -> AdmittedChange:
        """Price a compute of ``scenario`` (CPU and memory), reserve its memory and return it
        with its work estimate; :class:`~viewer.compute.budget.BudgetExceeded` (a
        ``ValueError`` naming what to change) if it is over a budget."""
        est = admit_compute(scenario, tab_budget=self._ledger.tab_budget)
        extra = self._tab.reference_bytes(scenario)
        nbytes = est.samples * COMPUTE_BYTES_PER_SAMPLE + extra
        self._ledger.reserve(self._tab_id, "compute", nbytes, what="this change")
        return AdmittedChange(scenario, est)

    def record(self, changes: dict[str, Any]) -> int | None:
        """Validate ``changes`` on the newest settings and queue a compute; None if refused."""
        tab = self._tab
        with tab.lock:
            if tab.closed:
                return None
            try:
                candidate = scenario_with(self.draft, changes)
                admitted = self.admit(candidate)  # over budget: refused like a bad value
            except ValueError as exc:
                msg = exc.problems if isinstance(exc, ScenarioError) else [str(exc)]
                tab.refuse_input([str(m) for m in msg])
                self.revert_controls()
                return None
            self.draft, self._edited = candidate, True
            controls.show_tensor(tab.gui, candidate.inertia_B)
            return int(tab.submit(admitted))

    def recompute(self) -> bool:
        """Admit and compute the newest settings again; False if refused."""
        with self._tab.lock:
            try:
                admitted = self.admit(self.draft)
            except ValueError as exc:
                self._tab.refuse_input(str(exc))
                return False
            self._tab.submit(admitted)
            return True

    def load(
        self, scenario: Scenario, *, preset: str | None, admitted: AdmittedChange | None
    ) -> None:
        """Replace the whole scenario and recompute; ``admitted``: the change as the caller
        admitted it (else it is estimated, unbudgeted, here)."""
        with self._tab.lock:
            self.draft, self._preset, self._edited = scenario, preset, False
            self._origin = preset if preset is not None else file_label(scenario)
            self._tab.playback.auto_speed = True
            self.show(scenario)
            self._tab.submit(admitted if admitted is not None else estimate_change(scenario))

    def show(self, s: Scenario, changes: dict[str, Any] | None = None) -> None:
        """Show scenario ``s`` in the controls (programmatic sets: callbacks ignore them)."""
        controls.show_scenario(self._tab.gui, s, changes)
        self.show_label()

    def show_label(self) -> None:
        """The preset dropdown shows the preset only while the scenario is that preset."""
        preset = self._preset if not self._edited else None
        controls.show_preset_choice(self._tab.gui, self.label, self.presets, preset)
        tab = self._tab
        # The run fills the lesson's run quantities once it is the draft's own run.
        shown = getattr(tab, "trajectory", None) is not None and tab.scenario == self.draft
        tab.lessons.show(
            self.draft,
            origin=self._origin,
            edited=self._edited,
            trajectory=tab.trajectory if shown else None,
        )

    def revert_controls(self) -> None:
        """After a refusal: every control shows the last valid settings again (the message
        stays in the status line until the next valid change)."""
        try:
            self.show(self.draft)
        except Exception:  # a closing tab must not break the callback
            log.debug("reverting the controls failed", exc_info=True)
