"""sweeps.spec: validation with keys, grids, seeded dispersions, physical inertia, run ids."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from attitude_lab.propagation.core.dynamics import principal_axes, validate_inertia
from attitude_lab.propagation.core.quaternion import rotation_angle_between
from attitude_lab.propagation.scenarios.scenario import load_scenario
from attitude_lab.sweeps.spec import (
    MAX_RUNS,
    SweepError,
    apply_parameters,
    build_plan,
    load_sweep,
    load_sweep_text,
)
from bounds import LARGE_SWEEP_PLAN_S, REFUSED_AT_ONCE_S


def plan_of(text: str):
    """The run plan of the sweep file ``text``."""
    return build_plan(load_sweep_text(text))


def problems_of(text: str) -> list[str]:
    with pytest.raises(SweepError) as info:
        load_sweep_text(text)
    return info.value.problems


def test_every_problem_reported_with_its_key():
    problems = problems_of(
        """
        base = "dzhanibekov"
        bsae = 1
        [sweep]
        samples = 0
        metrics = ["nutation_max", "family"]
        [vary.rate_yy]
        linspace = [0, 1, 3]
        [vary.rate_x]
        linspace = [0.0, 1.0, 2.5]
        [vary.rate_z]
        normal = {mean = 0.0}
        [vary.step]
        values = [0.1, -0.1]
        [vary.I1]
        uniform = {low = 1.0, high = 0.5}
        """
    )
    text = "\n".join(problems)
    assert any(p.startswith("bsae: unknown key (did you mean 'base'?)") for p in problems)
    assert any(p.startswith("sweep.samples: must be an integer >= 1") for p in problems)
    assert any(
        p.startswith("sweep.metrics:") and "did you mean 'nutation_max_deg'" in p for p in problems
    )
    assert any(
        p.startswith("vary.rate_yy: unknown parameter (did you mean 'vary.rate_y'?)")
        for p in problems
    )
    assert "vary.rate_x.linspace[2] (num): must be an integer >= 1, got 2.5" in text
    assert "vary.rate_z.normal.std: required" in text
    assert any(p.startswith("vary.step.values: step values must be > 0") for p in problems)
    assert any(p.startswith("vary.I1.uniform: low must be < high") for p in problems)


def test_random_without_seed_and_conflicts_and_unknown_sampler_key():
    problems = problems_of(
        """
        base = "dzhanibekov"
        [vary.I1]
        values = [1.0]
        [vary.I1_over_I3]
        values = [0.4]
        [vary.rate_y]
        normal = {std = 0.1}
        min = 0.0
        maximum = 3.0
        """
    )
    assert any(
        p.startswith("sweep.seed: required with random parameters (rate_y)") for p in problems
    )
    assert any(p.startswith("vary.I1_over_I3: conflicts with vary.I1") for p in problems)
    assert any(p.startswith("vary.rate_y.maximum: unknown key (did you mean 'vary.rate_y.max'?)")
               for p in problems)  # fmt: skip


def test_base_problems_keep_their_keys():
    assert problems_of("[sweep]\nsamples = 2\n")[0].startswith("base: required")
    problems = problems_of(
        """
        [base.body]
        principal_moments = [1.0, 1.0, 3.0]
        [base.initial]
        quaternion = [0, 0, 0, 1]
        rates = [0.1, 0.2]
        [base.propagation]
        duration = 10.0
        step = 0.1
        """
    )
    assert any(p.startswith("base.body.principal_moments:") and "triangle" in p for p in problems)
    assert any(p.startswith("base.initial.rates:") for p in problems)
    problems = problems_of('base = "no_such_preset"\n')
    assert problems[0].startswith("base (no_such_preset): preset: unknown preset")
    assert problems_of("base = [1")[0].startswith("toml: not valid TOML")


def test_base_file_relative_to_the_sweep_file(tmp_path):
    (tmp_path / "body.toml").write_text(
        "[body]\nprincipal_moments = [1.0, 2.0, 3.0]\n[initial]\nquaternion = [0, 0, 0, 1]\n"
        "rates = [0.0, 0.0, 1.0]\n[propagation]\nduration = 5.0\nstep = 0.5\n"
    )
    sub = tmp_path / "sweeps"
    sub.mkdir()
    (sub / "s.toml").write_text('base = "../body.toml"\n[vary.rate_z]\nvalues = [1.0, 2.0]\n')
    spec = load_sweep(sub / "s.toml")
    assert spec.base.duration == 5.0 and spec.name == "s"
    with pytest.raises(SweepError, match=r"file: cannot read"):
        load_sweep(tmp_path / "missing.toml")


def test_grids_are_a_cartesian_product_first_slowest():
    plan = plan_of(
        """
        base = "dzhanibekov"
        [vary.rate_y]
        linspace = [1.0, 2.0, 3]
        [vary.duration]
        logspace = [1.0, 100.0, 3]
        [vary.method]
        values = ["rk45", "exact"]
        """
    )
    assert plan.n_runs == 18
    assert np.array_equal(plan.columns["rate_y"], np.repeat(np.linspace(1, 2, 3), 6))
    assert np.allclose(plan.columns["duration"][:6], np.repeat([1.0, 10.0, 100.0], 2), rtol=1e-15)
    assert list(plan.columns["method"][:2]) == ["rk45", "exact"]
    runs = {(r["rate_y"], r["duration"], r["method"]) for r in map(plan.run_params, range(18))}
    assert len(runs) == 18


def test_dispersions_seeded_reproducible_and_distributed():
    text = """
        base = "seed_torque_free"
        [sweep]
        samples = 4000
        seed = {seed}
        [vary.rate_y]
        normal = {{std = 0.01}}
        [vary.torque_z]
        uniform = {{low = -0.1, high = 0.3}}
        [vary.attitude_x_deg]
        normal = {{mean = 0.0, std = 1.0}}
        min = -2.0
        max = 2.0
        """
    a = plan_of(text.format(seed=7))
    b = plan_of(text.format(seed=7))
    c = plan_of(text.format(seed=8))
    for k in a.columns:
        assert np.array_equal(a.columns[k], b.columns[k])
    assert list(a.run_ids) == list(b.run_ids)
    assert not np.array_equal(a.columns["rate_y"], c.columns["rate_y"])
    assert len(set(a.run_ids)) == a.n_runs == 4000
    y = a.columns["rate_y"]
    n = y.size
    # The mean defaults to the base scenario's rate (0.35 rad/s); 5-sigma statistical bounds.
    assert abs(y.mean() - 0.35) < 5 * 0.01 / math.sqrt(n)
    assert abs(y.std() / 0.01 - 1.0) < 5 / math.sqrt(2 * n)
    u = a.columns["torque_z"]
    assert u.min() >= -0.1 and u.max() <= 0.3 and abs(u.mean() - 0.1) < 5 * 0.4 / math.sqrt(12 * n)
    att = a.columns["attitude_x_deg"]
    assert att.min() >= -2.0 and att.max() <= 2.0  # bounds: out-of-range draws redrawn
    assert any("redrawn" in note for note in a.notes)


def test_inertia_dispersion_stays_physical():
    # Wide dispersions of I1 and I3: many raw draws break I1 + I2 >= I3; all runs must not.
    plan = plan_of(
        """
        base = "seed_torque_free"
        [sweep]
        samples = 500
        seed = 3
        [vary.I1]
        normal = {std = 250.0}
        [vary.I3]
        normal = {std = 400.0}
        """
    )
    assert any("redrawn" in note for note in plan.notes)
    base = load_scenario("seed_torque_free")
    axes = principal_axes(base.inertia_B)[1]
    for i in range(plan.n_runs):
        s = apply_parameters(base, plan.run_params(i))
        validate_inertia(s.inertia_B)  # raises if unphysical
        # The base's principal axes are kept, with the drawn moments on them.
        moments_on_axes = np.diag(axes.T @ s.inertia_B @ axes)
        assert moments_on_axes[0] == pytest.approx(plan.columns["I1"][i], rel=1e-12)
        assert moments_on_axes[2] == pytest.approx(plan.columns["I3"][i], rel=1e-12)


def test_hopeless_inertia_dispersion_refused_naming_keys():
    problems = problems_of(
        """
        base = "dzhanibekov"
        [sweep]
        samples = 10
        seed = 1
        [vary.I3]
        normal = {mean = 10.0, std = 0.01}
        """
    )
    assert problems[0].startswith("vary.I3: the dispersed moments keep violating the triangle")


def test_ratio_grid_drops_points_outside_the_triangle():
    plan = plan_of(
        """
        base = "dzhanibekov"
        [vary.I1_over_I3]
        linspace = [0.1, 1.0, 10]
        [vary.I2_over_I3]
        linspace = [0.1, 1.0, 10]
        """
    )
    k1, k2 = plan.columns["I1_over_I3"], plan.columns["I2_over_I3"]
    # Independent count: grid points with k1 + k2 >= 1 (I3 is the largest moment here).
    g1, g2 = np.meshgrid(np.linspace(0.1, 1, 10), np.linspace(0.1, 1, 10))
    assert plan.n_runs == int(np.count_nonzero(g1 + g2 >= 1.0 - 1e-12))
    assert np.all(k1 + k2 >= 1.0 - 1e-9)
    assert any("grid points dropped" in note for note in plan.notes)


def test_apply_parameters_rates_torque_attitude():
    base = load_scenario("dzhanibekov")
    s = apply_parameters(
        base,
        {"rate_x": 0.5, "rate_scale": 2.0, "torque_y": 0.1, "attitude_z_deg": 90.0, "step": 0.5},
    )
    assert np.allclose(s.omega0_B, [1.0, 4.0, 0.02])
    assert np.allclose(s.torque_B, [0.0, 0.1, 0.0])
    assert math.degrees(float(rotation_angle_between(s.q0, base.q0))) == pytest.approx(90.0)
    assert s.step == 0.5 and s.duration == base.duration


def test_digest_ignores_name_and_comments_but_not_the_plan():
    a = load_sweep_text('name = "a"\nbase = "dzhanibekov"\n[vary.rate_y]\nvalues = [1.0]\n')
    b = load_sweep_text('# hi\nname = "b"\nbase = "dzhanibekov"\n[vary.rate_y]\nvalues = [1.0]\n')
    c = load_sweep_text('base = "dzhanibekov"\n[vary.rate_y]\nvalues = [1.5]\n')
    d = load_sweep_text(
        'base = "dzhanibekov"\n[sweep]\nbatch_size = 3\n[vary.rate_y]\nvalues = [1.0]\n'
    )
    assert a.digest == b.digest
    assert len({a.digest, c.digest, d.digest}) == 3


# id -> (sweep file text, the one problem reported); a billion runs each (issue 19): the old
# plan tried to allocate 7-22 GiB before saying anything.
_BILLION = {
    "grid product": (
        """
        base = "dzhanibekov"
        [vary.rate_x]
        linspace = [0.1, 1.0, 1000]
        [vary.rate_y]
        logspace = [0.1, 1.0, 1000]
        [vary.duration]
        values = [10.0]
        [sweep]
        samples = 1000
        seed = 1
        [vary.rate_z]
        normal = {mean = 0.0, std = 0.1}
        """,
        "vary.rate_x.linspace, vary.rate_y.logspace, vary.duration.values, sweep.samples: the "
        "sweep would have 1000000000 runs (vary.rate_x.linspace 1000 x vary.rate_y.logspace "
        "1000 x vary.duration.values 1 x sweep.samples 1000); at most 10000000 are allowed: "
        "use fewer values or samples, or split the sweep into several files",
    ),
    "samples": (
        """
        base = "dzhanibekov"
        [sweep]
        samples = 1000000000
        seed = 1
        [vary.rate_z]
        normal = {mean = 0.0, std = 0.1}
        """,
        "sweep.samples: the sweep would have 1000000000 runs (sweep.samples 1000000000); at "
        "most 10000000 are allowed: use fewer values or samples, or split the sweep into "
        "several files",
    ),
    "linspace num": (
        """
        base = "dzhanibekov"
        [vary.rate_x]
        linspace = [0.1, 1.0, 1000000000]
        """,
        "vary.rate_x.linspace[2] (num): at most 10000000 values, got 1000000000",
    ),
}


@pytest.mark.parametrize("case", list(_BILLION))
def test_invariant_billion_run_sweep_refused_at_once_naming_its_keys(case):
    text, expected = _BILLION[case]
    start = time.monotonic()
    assert problems_of(text) == [expected]
    assert time.monotonic() - start < REFUSED_AT_ONCE_S


def test_invariant_largest_allowed_sweep_is_planned_without_enumerating_runs():
    # 10 million runs (the cap): the old plan hashed every run id before the dry run printed
    # anything (still running after 120 s); counting them takes a few vectorised passes.
    assert MAX_RUNS == 10_000_000
    text = """
        base = "dzhanibekov"
        [vary.rate_x]
        linspace = [0.1, 1.0, 10000]
        [vary.rate_y]
        values = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4]
        [vary.duration]
        logspace = [1.0, 100.0, 100]
        """
    start = time.monotonic()
    plan = plan_of(text)
    described = plan.describe()
    assert time.monotonic() - start < LARGE_SWEEP_PLAN_S
    assert described.startswith(
        f"sweep 'sweep': 10000000 runs in {plan.n_batches} batches of {plan.batch_size};"
    )
    assert plan.n_batches == -(-10_000_000 // plan.batch_size)
    # the Cartesian product, first slowest: the last run takes every last value
    assert plan.run_params(plan.n_runs - 1) == {"rate_x": 1.0, "rate_y": 1.4, "duration": 100.0}
    assert plan.run_params(999) == {"rate_x": 0.1, "rate_y": 1.4, "duration": 100.0}
    ids = [run_id for _, run_id, _ in plan.batch(plan.n_batches - 1)]
    assert len(ids) == len(set(ids)) == len(plan.batch_range(plan.n_batches - 1))
