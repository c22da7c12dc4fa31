"""A tab's export runner: one export at a time on its own thread, its memory reserved.

The CSV and TOML downloads, the screenshot and the exports panel's jobs
(:class:`viewer.panels.exports.ExportsPanel`) all run here: a job reserves its memory in the
server's ledger before it starts and gives it back when it returns, a click while one runs is
merged into it, and the CSV/AEM text is built in a worker process of the app's pool when there
is one (pure-Python formatting, seconds for the largest runs, would hold the server's GIL).
"""

from __future__ import annotations

import io
from collections.abc import Callable
from typing import Any

from attitude_lab.propagation.core.limits import CancelToken, PropagationCancelled
from attitude_lab.viewer.compute.budget import BudgetExceeded, MemoryLedger, export_bytes
from attitude_lab.viewer.compute.export import AemExport, CsvExport
from attitude_lab.viewer.compute.pool import ComputePool, ComputeProcessError
from attitude_lab.viewer.compute.worker import SingleJob
from attitude_lab.viewer.server.security import render

__all__ = ["SCREENSHOT_BYTES", "TabExports"]

#: Memory a screenshot export is priced at [bytes] (a 1280 x 720 RGB frame and its PNG).
SCREENSHOT_BYTES = 8 * 2**20


class TabExports:
    """The export thread of one tab (created by :class:`viewer.tab.session.Session`).

    ``tab``: the session (its ``client``, ``lock``, ``closed``, ``refuse_input``, ``trajectory``,
    ``scenario`` and ``gui``); ``ledger`` / ``tab_id``: the server's memory account;
    ``pool``: the app's worker processes, or None to build the bytes on the export thread.
    """

    def __init__(
        self, tab: Any, ledger: MemoryLedger, tab_id: int, pool: ComputePool | None
    ) -> None:
        self._tab = tab
        self._ledger = ledger
        self._tab_id = tab_id
        self._pool = pool
        self._job = SingleJob(name=f"export-{tab_id}")

    def start(self, job: Callable[[CancelToken], None], nbytes: int, what: str) -> None:
        """Run ``job`` as the tab's one export; a click while one runs is merged into it.

        ``nbytes`` is reserved before it starts (over the budget: refused, naming ``what``)
        and released when it returns, whatever it raised.
        """
        with self._tab.lock:
            if self._job.busy:
                self._job.merged += 1  # a repeated click: the running export answers it
                return
            try:
                self._ledger.reserve(self._tab_id, "export", nbytes, what=what)
            except BudgetExceeded as exc:
                self._tab.refuse_input(str(exc))
                return

            def reserved(cancel: CancelToken) -> None:
                try:
                    job(cancel)
                finally:
                    self._ledger.release(self._tab_id, "export")

            if not self._job.start(reserved):
                self._ledger.release(self._tab_id, "export")

    def run(self, job: CsvExport | AemExport, cancel: CancelToken) -> bytes:
        """Build an export's bytes (export thread): in a worker process when there is a pool."""
        if self._pool is None:
            return job(cancel)
        return self._pool.run(job, cancel, heavy=job.heavy)

    @property
    def busy(self) -> bool:
        """An export is running."""
        return self._job.busy

    def close(self) -> None:
        self._job.close()

    def wait_idle(self, timeout: float) -> bool:
        return self._job.wait_idle(timeout)

    # ---- the tab's own downloads (the Export folder's first buttons) -----------------------

    def download_toml(self) -> None:
        s = self._tab.scenario
        self._tab.client.send_file_download(
            f"{s.name}.toml", s.to_toml().encode("utf-8"), save_immediately=True
        )

    def download_csv(self) -> None:
        """Export the trajectory CSV on the export thread (one at a time, cancellable)."""
        tab = self._tab
        with tab.lock:
            traj = tab.trajectory
            if traj is None or tab.closed:
                return
            name = f"{tab.scenario.name}_trajectory.csv"
            job = CsvExport(
                traj, sequence=tab.gui.euler_sequence.value, unwrap=bool(tab.gui.unwrap.value)
            )

        def build(cancel: CancelToken) -> None:
            try:
                data = self.run(job, cancel)
                if not cancel.is_set():
                    tab.client.send_file_download(name, data, save_immediately=True)
            except PropagationCancelled:
                pass  # the tab closed
            except ComputeProcessError as exc:
                tab.refuse_input(f"the CSV export failed: {exc}")

        self.start(build, export_bytes(len(traj)), "this CSV export")

    def screenshot_png(self, height: int = 720, width: int = 1280) -> bytes:
        """A PNG of the tab's 3D view (rendered by the browser), as bytes."""
        # imageio (the PNG writer) is imported by a screenshot only: an optional heavy library.
        import imageio.v3 as iio

        # the reply's declared size is checked before it is decoded (security.render)
        image = render(
            self._tab.client, height=height, width=width, transport_format="png", timeout=30.0
        )
        buf = io.BytesIO()
        iio.imwrite(buf, image, extension=".png")
        return buf.getvalue()

    def screenshot(self) -> None:
        """Render and send a PNG on the export thread (never blocks a callback thread)."""
        tab = self._tab

        def job(cancel: CancelToken) -> None:
            try:
                png = self.screenshot_png()
            except (RuntimeError, TimeoutError) as exc:
                tab.refuse_input(f"screenshot failed: {exc}")
                return
            if not cancel.is_set():
                tab.client.send_file_download(
                    f"{tab.scenario.name}.png", png, save_immediately=True
                )

        self.start(job, SCREENSHOT_BYTES, "this screenshot")
