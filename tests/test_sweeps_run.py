"""sweeps.runner / cli.sweep end to end: Parquet rows, resume after a kill, worker loss, errors."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from attitude_lab.propagation.methods import exact
from attitude_lab.sweeps.runner import read_results, run_sweep
from attitude_lab.sweeps.spec import apply_parameters, build_plan, load_sweep_text

from attitude_lab.cli.sweep import main_sweep, main_sweep_plot

ROOT = Path(__file__).resolve().parents[1]

SMALL = """
name = "small"
base = "dzhanibekov"
[sweep]
batch_size = 3
metrics = ["family", "flip_period_measured_s", "flip_period_predicted_s", "flip_count",
           "nutation_max_deg", "T_rel_error"]
[vary.rate_y]
linspace = [1.5, 2.5, 4]
[vary.rate_x]
values = [0.01, 0.02]
[vary.duration]
values = [60.0]
"""


def test_local_sweep_end_to_end_rows_are_runs(tmp_path):
    plan = build_plan(load_sweep_text(SMALL))
    seen = []
    result = run_sweep(
        plan,
        tmp_path / "r.parquet",
        mode="threads",
        workers=2,
        progress=lambda d, n: seen.append(d),
    )
    table = read_results(tmp_path / "r.parquet")
    assert table.num_rows == plan.n_runs == 8 and result.written == plan.n_batches == 3
    assert seen[0] == 0 and seen[-1] == 8
    assert {"rate_y", "rate_x", "duration", "status", "run_time_s", *plan.spec.metrics} <= set(
        table.column_names
    )
    rows = sorted(table.to_pylist(), key=lambda r: r["run"])
    assert [r["run"] for r in rows] == list(range(8))
    assert [r["run_id"] for r in rows] == list(plan.run_ids)
    for r in rows:
        assert r["status"] == "ok"
        s = apply_parameters(plan.spec.base, {k: r[k] for k in plan.columns})
        # Cross-check: crossings measured on the rk45 samples vs the closed-form flip period.
        assert r["flip_period_predicted_s"] == pytest.approx(
            exact.flip_period(s.inertia_B, s.omega0_B), rel=1e-12
        )
        assert r["flip_period_measured_s"] == pytest.approx(r["flip_period_predicted_s"], rel=1e-6)
        assert r["T_rel_error"] < 1e-10
    # Nothing left to do: a second call writes nothing and keeps every row once.
    again = run_sweep(plan, tmp_path / "r.parquet", mode="threads", workers=1)
    assert again.written == 0 and again.skipped == 3
    assert read_results(tmp_path / "r.parquet").num_rows == 8


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    return path


SLOW = """
name = "slow"
base = "seed_torque_free"
[sweep]
samples = 16
seed = 5
batch_size = 1
[vary.rate_y]
normal = {std = 0.01}
[vary.duration]
values = [3000.0]
"""


@pytest.mark.slow  # ~9 s alone
def test_resume_after_the_process_is_killed(tmp_path):
    sweep = _write(tmp_path, SLOW)
    out = tmp_path / "r.parquet"
    cmd = [sys.executable, "-m", "attitude_lab.cli.sweep", "sweep", str(sweep), "--out", str(out)]
    cmd += ["--threads", "--workers", "1"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(out.glob("part-*.parquet"))) < 3:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    partial = len(list(out.glob("part-*.parquet")))
    assert 3 <= partial < 16, "the sweep must be killed part-way"
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"resumed: {partial} of 16 partitions were already written" in done.stderr
    table = pq.read_table(out)
    plan = build_plan(load_sweep_text(SLOW))
    assert sorted(table.column("run_id").to_pylist()) == sorted(plan.run_ids)  # each run once
    assert "p50" in done.stdout and "flip_period_measured_s" in done.stdout


@pytest.mark.slow  # ~14 s alone
def test_worker_killed_mid_sweep_every_run_once(tmp_path):
    from dask.distributed import Client, LocalCluster

    text = SLOW.replace("samples = 16", "samples = 8").replace("[3000.0]", "[2000.0]")
    plan = build_plan(load_sweep_text(text))
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with Client(cluster) as client:
            pids = list(client.run(os.getpid).values())
        killed: list[int] = []

        def progress(done: int, total: int) -> None:
            if done >= 2 and not killed:  # both workers are busy with queued batches now
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])

        result = run_sweep(plan, tmp_path / "r.parquet", scheduler=cluster.scheduler_address,
                           progress=progress)  # fmt: skip
        with Client(cluster) as client:
            new_pids = list(client.run(os.getpid).values())
    assert killed and killed[0] not in new_pids  # the worker really died (the nanny restarted it)
    table = read_results(tmp_path / "r.parquet")
    assert sorted(table.column("run").to_pylist()) == list(range(plan.n_runs))
    assert len(set(table.column("run_id").to_pylist())) == plan.n_runs
    assert result.written == plan.n_batches and result.failed_runs == 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_one_clear_message(tmp_path, capsys):
    sweep = _write(tmp_path, SMALL)
    address = f"tcp://127.0.0.1:{_free_port()}"
    start = time.monotonic()
    code = main_sweep(
        [str(sweep), "--out", str(tmp_path / "r.parquet"), "--scheduler", address]
        + ["--connect-timeout", "1"]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert f"attitude: error: --scheduler: cannot reach the Dask scheduler at {address}" in err
    assert "dask scheduler" in err and "Traceback" not in err
    # The requirement: --connect-timeout (1 s here) bounds it, not dask's own 30 s default.
    assert time.monotonic() - start < 30


def test_bad_file_and_foreign_output_exit_2(tmp_path, capsys):
    bad = _write(tmp_path, 'base = "dzhanibekov"\n[vary.rate_q]\nvalues = [1.0]\n')
    assert main_sweep([str(bad), "--out", str(tmp_path / "x.parquet")]) == 2
    err = capsys.readouterr().err
    assert "vary.rate_q: unknown parameter" in err and "Traceback" not in err
    # An output directory holding another sweep is refused, not mixed.
    out = tmp_path / "r.parquet"
    plan = build_plan(load_sweep_text(SMALL))
    run_sweep(plan, out, mode="threads", workers=1)
    other = _write(tmp_path, SMALL.replace("[1.5, 2.5, 4]", "[1.5, 2.5, 5]"))
    assert main_sweep([str(other), "--out", str(out)]) == 2
    assert "holds the results of another sweep" in capsys.readouterr().err
    assert read_results(out).num_rows == plan.n_runs


@pytest.mark.slow  # ~4 s alone (matplotlib)
def test_sweep_plot_writes_png_and_refuses_unknown_column(tmp_path, capsys):
    text = """
    base = "dzhanibekov"
    [sweep]
    metrics = ["family", "nutation_max_deg", "flip_period_predicted_s"]
    [vary.I1_over_I3]
    linspace = [0.1, 1.0, 7]
    [vary.I2_over_I3]
    linspace = [0.1, 1.0, 7]
    [vary.duration]
    values = [5.0]
    """
    out = tmp_path / "r.parquet"
    run_sweep(build_plan(load_sweep_text(text)), out, mode="threads", workers=2)
    png = tmp_path / "map.png"
    args = [str(out), "--x", "I1_over_I3", "--y", "I2_over_I3", "--color", "nutation_max_deg"]
    assert main_sweep_plot([*args, "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    hist = tmp_path / "hist.png"
    assert main_sweep_plot([str(out), "--x", "nutation_max_deg", "--out", str(hist)]) == 0
    assert hist.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()
    bad = [str(out), "--x", "I1_over_I3", "--y", "nope", "--out", str(tmp_path / "b.png")]
    assert main_sweep_plot(bad) == 2
    err = capsys.readouterr().err
    assert "--y: no column 'nope'" in err and "Traceback" not in err
    assert not (tmp_path / "b.png").exists()
    # The family map is categorical: every family in the table gets drawn.
    families = set(read_results(out).column("family").to_pylist())
    assert families <= {"major", "minor", "separatrix", "none"} and np.size(list(families)) >= 2
