"""What a panel may ask of its tab: the small public interface the panels talk to.

A panel controller (reference, exports, results map, broadcast link) is created by the tab's
:class:`viewer.tab.session.Session` and handed the session itself, typed as :class:`TabPort`:
it sees these methods and attributes only, never the session's private state. The session
implements them; the lock is the session's (re-entrant), held by the session around every
write to the page.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Protocol

from attitude_lab.propagation.core.limits import CancelToken
from attitude_lab.propagation.core.trajectory import Trajectory
from attitude_lab.propagation.scenarios.scenario import Scenario
from attitude_lab.viewer.compute.budget import AdmittedChange
from attitude_lab.viewer.compute.export import AemExport, CsvExport

__all__ = ["Camera", "DisplayRequests", "ExportRunner", "TabPort"]


class Camera(Protocol):
    """Where the tab's camera looks (implemented by :class:`viewer.tab.framing.CameraFraming`)."""

    def set_camera(
        self, view: str, *, aspect: float | None = None, camera_frame: str | None = None
    ) -> None:
        """Frame ``view`` for the canvas (lock held)."""
        ...

    def framed_map(self, aspect: float) -> None:
        """The results map turned the camera to itself for ``aspect``."""
        ...


class ExportRunner(Protocol):
    """The tab's one export at a time (implemented by :class:`viewer.tab.exports.TabExports`)."""

    def start(self, job: Callable[[CancelToken], None], nbytes: int, what: str) -> None:
        """Run ``job`` as the tab's one export, its ``nbytes`` reserved until it returns."""
        ...

    def run(self, job: CsvExport | AemExport, cancel: CancelToken) -> bytes:
        """Build an export's bytes, in a worker process when the app has a pool."""
        ...


class DisplayRequests(Protocol):
    """The display changes a tab's loop applies on its next tick (recorded, never drawn, here:
    implemented by :class:`viewer.tab.playback.TabPlayback`)."""

    def request_redraw(self) -> None:
        """The next tick shows the pose, the plots and the readouts again."""
        ...

    def request_view(self) -> None:
        """The next tick shows the view, its titles and its framing again (lock held)."""
        ...

    def request_time(self, t: float) -> None:
        """Pause at simulation time ``t`` [s]; the pose, slider and plots follow on the tick."""
        ...

    def request_visible(self, key: str, visible: bool) -> None:
        """Show or hide scene element ``key`` on the next tick."""
        ...

    def request_replot(self) -> None:
        """The Euler sequence or the unwrap choice changed: the next tick rebuilds the plots."""
        ...

    def take_visibility_requests(self) -> dict[str, bool]:
        """The display toggles asked for since the last tick (and forget them; lock held)."""
        ...


class TabPort(Protocol):
    """A browser tab as its panels see it (implemented by :class:`viewer.tab.session.Session`)."""

    client: Any
    gui: Any
    scene: Any
    scenario: Scenario
    trajectory: Trajectory | None
    view: str
    camera_frame: str
    clock: Any
    pose_updates: int

    @property
    def playback(self) -> DisplayRequests:
        """The display changes the tab's next tick applies."""
        ...

    @property
    def framing(self) -> Camera:
        """The tab's camera."""
        ...

    @property
    def exports(self) -> ExportRunner:
        """The tab's export runner."""
        ...

    @property
    def scenario_label(self) -> str:
        """What the scenario on screen is called ("dzhanibekov", "edited from ...")."""
        ...

    @property
    def lock(self) -> threading.RLock:
        """The tab's lock: held around every read of the tab's state and write to its page."""
        ...

    @property
    def closed(self) -> bool:
        """The browser tab has gone (:meth:`viewer.tab.session.Session.close`)."""
        ...

    @property
    def draft(self) -> Scenario:
        """The newest valid settings asked for (computed or being computed)."""
        ...

    @property
    def prepared(self) -> Any:
        """The :class:`~viewer.compute.display.Prepared` on screen, or None."""
        ...

    @property
    def tab_budget(self) -> int:
        """Memory one tab may hold [bytes] (the server's ledger)."""
        ...

    def refuse_input(self, message: str | list[str]) -> None:
        """Show a refusal in the status line (and a pop-up at most once a second)."""
        ...

    def hold_results(self, nbytes: int, *, what: str) -> None:
        """Count a loaded results table of ``nbytes`` against the tab's and the server's memory
        budgets (replacing the one held before); ``BudgetExceeded`` if it does not fit."""
        ...

    def record(self, changes: dict[str, Any]) -> int | None:
        """Validate ``changes`` on the newest settings and queue a compute; None if refused."""
        ...

    def apply(self, **changes: Any) -> None:
        """A setting change, the same path as a GUI callback (controls updated)."""
        ...

    def revert_controls(self) -> None:
        """Every control shows the newest valid settings again (after a refusal)."""
        ...

    def recompute(self) -> bool:
        """Admit and compute the newest settings again (e.g. with the reference switched on);
        False if refused (the status line says why)."""
        ...

    def admit(self, scenario: Scenario) -> AdmittedChange:
        """Price a compute of ``scenario`` and reserve its memory (``BudgetExceeded``)."""
        ...

    def load_scenario(
        self,
        scenario: Scenario,
        *,
        preset: str | None = None,
        admitted: AdmittedChange | None = None,
    ) -> None:
        """Replace the whole scenario and recompute."""
        ...

    def show_prepared(self, prepared: Any) -> None:
        """Put ``prepared`` on the scene, plots and readouts (lock held)."""
        ...

    def frame_view(self, *, aspect: float | None = None) -> None:
        """Frame the views for renders of ``aspect`` from now on (None: the canvas again)."""
        ...

    def set_time(self, t: float) -> None:
        """Pause playback and show simulation time ``t`` [s]."""
        ...

    def set_playing(self, playing: bool) -> None:
        """Start or pause the animation."""
        ...
