"""sweeps.runner.run_batch through the batch kernel equals the per-run path, run by run.

Oracle: :func:`propagation.analysis.metrics.scenario_metrics` on each run's scenario
(:func:`sweeps.spec.apply_parameters`), the per-run path the runner took before batches. The
sweep is the seed dispersion of examples/sweeps (inertia, rate, attitude and a residual
torque dispersed), shortened; one run's parameters are made invalid and one run's rates so
large that its work estimate refuses it, to see both reported on their own rows with the
per-run path's message while the others finish.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from attitude_lab.propagation.analysis.metrics import scenario_metrics
from attitude_lab.sweeps import runner
from attitude_lab.sweeps.runner import run_batch
from attitude_lab.sweeps.spec import apply_parameters, build_plan, load_sweep_text

ROOT = Path(__file__).resolve().parents[1]
#: Columns the batch computes in another floating-point order (tests/test_fused_metrics.py).
_CLOSE = {"nutation_max_deg"}
#: Timings: measured, not reproducible.
_TIMES = {"wall_time_s", "run_time_s"}


def _plan(samples: int):
    text = (ROOT / "examples/sweeps/seed_dispersion.toml").read_text(encoding="utf-8")
    text = text.replace("samples = 500", f"samples = {samples}\nbatch_size = {samples}")
    text = text.replace('base = "seed_torque_free"', 'base = "seed_torque_free"\n')
    spec = load_sweep_text(text, base_dir=ROOT / "examples/sweeps")
    return spec, build_plan(spec)


def test_cross_batched_run_batch_equals_scenario_metrics(monkeypatch: pytest.MonkeyPatch) -> None:
    spec, plan = _plan(6)
    base = spec.base.replace(duration=60.0)
    rows = plan.batch(0)
    rows[2][2]["I1"] = -5.0  # a negative moment: an invalid scenario on row 2 only
    rows[4][2]["rate_scale"] = 1e5  # refused by its work estimate, on row 4 only

    def per_run(*args: object, **kwargs: object) -> dict:
        raise AssertionError("an rk45 run went through the per-run path, not the batch")

    with monkeypatch.context() as patch:
        patch.setattr(runner, "scenario_metrics", per_run)
        cols = run_batch(base, rows, spec.metrics, 0)
    assert cols["run"] == [r[0] for r in rows]
    for k, (_index, _run_id, params) in enumerate(rows):
        if k == 2:
            assert cols["status"][k].startswith("error: ")
            assert all(cols[m][k] is None for m in spec.metrics)
            continue
        if k == 4:
            with pytest.raises(ValueError, match="work limit exceeded") as refused:
                scenario_metrics(apply_parameters(base, params), names=spec.metrics)
            assert cols["status"][k] == "error: " + " ".join(str(refused.value).split())
            assert all(cols[m][k] is None for m in spec.metrics)
            continue
        assert cols["status"][k] == "ok"
        want = scenario_metrics(apply_parameters(base, params), names=spec.metrics)
        for m in spec.metrics:
            got = cols[m][k]
            if m in _TIMES:
                assert got > 0.0
            elif m in _CLOSE:
                assert got == pytest.approx(want[m], rel=1e-12, abs=0.0), m
            elif isinstance(want[m], float) and math.isnan(want[m]):
                assert math.isnan(got), m
            else:
                assert got == want[m], (m, got, want[m])
