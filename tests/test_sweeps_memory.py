"""sweeps.runner: what the submitting process keeps of the batches it sent is bounded.

Invariant: every Dask comm a sweep opens keeps at most ``MESSAGE_LOG_LENGTH`` sent messages
(Dask's debugging log; each message holds a batch's task: the base scenario and the batch's
parameters). With Dask's default (1000) a local cluster's in-process scheduler kept every
batch of a 10 000-run sweep (benchmarks/bench_sweeps.py measures the client's growth).
"""

from __future__ import annotations

from typing import Any

import attitude_lab.sweeps.runner as runner
import pytest
from attitude_lab.sweeps.spec import build_plan, load_sweep_text

MANY_BATCHES = """
name = "many_batches"
base = "dzhanibekov"
[sweep]
batch_size = 1
metrics = ["family"]
[vary.rate_x]
linspace = [0.01, 0.02, 40]
[vary.duration]
values = [1.0]
"""


@pytest.mark.slow  # a local Dask cluster: 1-3 s
def test_invariant_sent_message_logs_are_bounded(tmp_path, monkeypatch):
    plan = build_plan(load_sweep_text(MANY_BATCHES))
    assert plan.n_batches == 40 > 3 * runner.MESSAGE_LOG_LENGTH
    clusters: list[Any] = []
    make = runner.local_cluster

    def spy(*args: Any, **kwargs: Any) -> Any:
        cluster = make(*args, **kwargs)
        clusters.append(cluster)
        return cluster

    logs: list[int] = []

    def progress(done: int, total: int) -> None:
        if done == total and clusters:  # the last partition: every batch was sent
            streams = clusters[0].scheduler.stream_comms.values()
            logs.extend(len(bs.recent_message_log) for bs in streams)

    monkeypatch.setattr(runner, "local_cluster", spy)
    result = runner.run_sweep(plan, tmp_path / "r.parquet", mode="threads", progress=progress)
    assert result.n_runs == 40
    assert logs, "no scheduler stream to a worker seen"
    assert max(logs) <= runner.MESSAGE_LOG_LENGTH, logs
