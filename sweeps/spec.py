"""Sweep files: a base scenario, the parameters to vary and the metrics to record (TOML).

A sweep file is validated like a scenario (:mod:`propagation.scenarios.scenario`): every problem is
reported at once in one :class:`SweepError`, each naming its key, unknown keys with a
"did you mean". Schema (every key; anything else is an unknown key)::

    name = "inertia_map"          # optional (default: the file stem)
    description = "..."           # optional
    base = "dzhanibekov"          # a preset name, or a scenario .toml path (relative to
                                  #   this file); or instead an inline [base] table in the
                                  #   scenario format ([base.body], [base.initial], ...)
    [sweep]
    samples = 100                 # random draws per grid point (default 1); needs a seed
    seed = 2024                   # integer, required when a parameter is random
    batch_size = 20               # runs per task and per Parquet partition (default below)
    metrics = ["family", ...]     # columns of propagation.analysis.metrics.METRIC_COLUMNS (default
    all)
    [vary.NAME]                   # one table per parameter (names in PARAMETERS), with one of
    linspace = [start, stop, num] #   numpy.linspace
    logspace = [start, stop, num] #   geometric spacing of the *values* (numpy.geomspace)
    values = [v1, v2, ...]        #   a list (strings for "method")
    normal = {mean = m, std = s}  #   random; mean defaults to the base scenario's value
    uniform = {low = a, high = b} #   random
    min = a                       # optional bounds of a random parameter: draws outside
    max = b                       #   are redrawn (a truncated distribution)

Grid parameters form a Cartesian product (the first declared varies slowest); each grid
point gets ``samples`` random draws. The plan (:func:`build_plan`) is a pure function of the
file: the same file gives the same runs, in the same order, with the same run ids, so a
resumed sweep never duplicates a run.

Inertia stays physical. ``I1, I2, I3`` are the moments about the base body's principal axes
``e1, e2, e3`` (ascending in the base; the axes are kept, so varying the moments may reorder
them: a spin about ``e2`` is then about the minor or major axis); ``I1_over_I3`` and
``I2_over_I3`` set ``I1`` and ``I2`` as ratios of ``I3``. Every run's moments must be
positive and satisfy the triangle inequality ``Ia + Ib >= Ic``
(:func:`propagation.core.dynamics.validate_inertia`): a *grid* point outside is dropped (and the
number dropped is reported, e.g. the corner of a ratio grid outside the inertia triangle);
a *random* draw outside is redrawn, at most :data:`MAX_REDRAWS` times, else the file is
refused naming the dispersed keys.

A sweep has at most :data:`MAX_RUNS` runs (the product of the grid sizes and ``samples``):
the count is taken from the file before anything is materialised, and a larger sweep is
refused naming the keys that make it. Run ids are computed per batch, when a batch is
submitted or checked on resume, so a dry run of a large sweep counts its runs without
enumerating them.

Default ``batch_size``: ``ceil(runs / 100)`` clamped to ``[10, 100]`` (all the runs when fewer
than 10): some 100 tasks, enough to keep a cluster busy and balanced, and at least 10 runs per
task so that dask's per-task overhead (a few ms of CPU, about half a seed run) stays a few
percent of a task (benchmarks/bench_sweeps.py); a task's runs go through the batch kernel
together (:func:`propagation.batch.propagate_problems`).
"""

from __future__ import annotations

import difflib
import functools
import hashlib
import json
import math
import os
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w
from attitude_lab.propagation.analysis.metrics import METRIC_COLUMNS, check_metric_names
from attitude_lab.propagation.core.dynamics import principal_axes
from attitude_lab.propagation.core.quaternion import quat_from_rotvec, quat_multiply
from attitude_lab.propagation.io import toml_guard
from attitude_lab.propagation.methods.registry import METHODS
from attitude_lab.propagation.scenarios.scenario import (
    Scenario,
    ScenarioError,
    check_number,
    load_scenario,
    load_scenario_text,
    type_name,
    unknown_keys,
)
from numpy.typing import NDArray

__all__ = [
    "MAX_REDRAWS",
    "MAX_RUNS",
    "PARAMETERS",
    "Parameter",
    "SweepError",
    "SweepPlan",
    "SweepSpec",
    "apply_parameters",
    "build_plan",
    "count_runs",
    "load_sweep",
    "load_sweep_text",
]

#: A random draw outside its bounds or giving an unphysical inertia is redrawn at most this
#: many times; then the file is refused (the dispersion is too wide for its bounds).
MAX_REDRAWS = 100

#: Most runs a sweep may have: the plan holds a float column per parameter (80 MB per
#: parameter at this count) and the results one Parquet row per run. Larger studies are split
#: into several sweep files.
MAX_RUNS = 10_000_000

#: Plan version: part of the digest, so a resumed sweep never mixes two plan layouts.
_PLAN_VERSION = "sweeps-plan-1"

#: parameter -> (unit, meaning).
PARAMETERS: Mapping[str, tuple[str, str]] = {
    "I1": ("kg m^2", "moment about the base's principal axis e1 (smallest in the base)"),
    "I2": ("kg m^2", "moment about the base's principal axis e2"),
    "I3": ("kg m^2", "moment about the base's principal axis e3 (largest in the base)"),
    "I1_over_I3": ("-", "I1 / I3 (I1 set from I3)"),
    "I2_over_I3": ("-", "I2 / I3 (I2 set from I3)"),
    "rate_x": ("rad/s", "initial body rate, body x"),
    "rate_y": ("rad/s", "initial body rate, body y"),
    "rate_z": ("rad/s", "initial body rate, body z"),
    "rate_scale": ("-", "factor on the initial body rates (after rate_x/y/z)"),
    "torque_x": ("N m", "constant body torque, body x"),
    "torque_y": ("N m", "constant body torque, body y"),
    "torque_z": ("N m", "constant body torque, body z"),
    "attitude_x_deg": ("deg", "initial attitude turned about body x (rotation vector)"),
    "attitude_y_deg": ("deg", "initial attitude turned about body y (rotation vector)"),
    "attitude_z_deg": ("deg", "initial attitude turned about body z (rotation vector)"),
    "duration": ("s", "propagation duration"),
    "step": ("s", "output interval"),
    "rtol": ("-", "relative tolerance"),
    "atol": ("-", "absolute tolerance"),
    "method": ("-", "propagation method (values only)"),
}

_INERTIA = ("I1", "I2", "I3", "I1_over_I3", "I2_over_I3")
_POSITIVE = {"I1", "I2", "I3", "I1_over_I3", "I2_over_I3", "duration", "step", "rtol", "atol"}
_CONFLICTS = (("I1", "I1_over_I3"), ("I2", "I2_over_I3"))
_SAMPLERS = ("linspace", "logspace", "values", "normal", "uniform")
_TOP_KEYS = {"name", "description", "base", "sweep", "vary"}
_SWEEP_KEYS = {"samples", "seed", "batch_size", "metrics"}
_VARY_KEYS = {*_SAMPLERS, "min", "max"}
#: Tolerance of the triangle inequality, as in propagation.core.dynamics.validate_inertia.
_TRIANGLE_RTOL = 1e-9


class SweepError(ValueError):
    """A sweep file that cannot be used, with every problem found (``problems``, each keyed)."""

    def __init__(self, problems: list[str], source: str | None = None) -> None:
        self.problems = list(problems)
        self.source = source
        where = f" {source}" if source else ""
        n = len(self.problems)
        head = f"invalid sweep{where} ({n} problem{'s' if n != 1 else ''}):"
        super().__init__("\n  ".join([head, *self.problems]))


@dataclass(frozen=True, eq=False)
class Parameter:
    """One varied parameter.

    name : a key of :data:`PARAMETERS`.
    sampler : ``"linspace"``, ``"logspace"``, ``"values"`` (grids) or ``"normal"``,
        ``"uniform"`` (random).
    values : ``(K,)`` grid values (floats, or strings for ``method``); empty when random.
    args : ``{"mean", "std"}`` or ``{"low", "high"}`` of a random parameter.
    bounds : ``(min, max)`` of a random parameter (``-inf``/``inf`` when not given).
    """

    name: str
    sampler: str
    values: tuple = ()
    args: Mapping[str, float] = field(default_factory=dict)
    bounds: tuple[float, float] = (-math.inf, math.inf)

    @property
    def random(self) -> bool:
        return self.sampler in ("normal", "uniform")


@dataclass(frozen=True, eq=False)
class SweepSpec:
    """A validated sweep file (:func:`load_sweep`).

    base : the base :class:`~propagation.scenarios.scenario.Scenario`; parameters : the varied ones
    in
    file order; samples, seed : random draws per grid point and the generator seed;
    batch_size : runs per task (``None``: the default of the module docstring); metrics :
    metric columns; digest : hash of everything that determines the runs (not the name,
    description or comments).
    """

    name: str
    description: str
    base: Scenario
    parameters: tuple[Parameter, ...]
    samples: int
    seed: int | None
    batch_size: int | None
    metrics: tuple[str, ...]
    digest: str
    source: str = "<string>"


@dataclass(frozen=True, eq=False)
class SweepPlan:
    """The runs of a sweep, in order (:func:`build_plan`).

    columns : parameter name -> ``(n_runs,)`` values (float, or str for ``method``).
    n_runs : the number of runs; notes : what the plan did (grid points dropped, draws
    redrawn). A run's deterministic id (hex string) is :meth:`run_id`, computed when asked
    (per batch); :attr:`run_ids` computes them all.
    """

    spec: SweepSpec
    columns: Mapping[str, NDArray]
    n_runs: int
    batch_size: int
    notes: tuple[str, ...] = ()

    def run_id(self, i: int) -> str:
        """The deterministic id of run ``i``: a hash of the digest, the index and its values."""
        row = {
            k: (v[i] if isinstance(v[i], str) else float(v[i]).hex())
            for k, v in self.columns.items()
        }
        text = json.dumps([self.spec.digest, i, row], sort_keys=True)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]

    @functools.cached_property
    def run_ids(self) -> NDArray:
        """``(n_runs,)`` every run id, computed on first use (one hash per run)."""
        ids = np.empty(self.n_runs, dtype=object)
        for i in range(self.n_runs):
            ids[i] = self.run_id(i)
        return ids

    @property
    def n_batches(self) -> int:
        return -(-self.n_runs // self.batch_size)

    def batch_range(self, b: int) -> range:
        """Run indices of batch ``b``."""
        return range(b * self.batch_size, min((b + 1) * self.batch_size, self.n_runs))

    def run_params(self, i: int) -> dict[str, Any]:
        """``{parameter: value}`` of run ``i`` (Python floats / strings)."""
        return {k: v[i].item() if hasattr(v[i], "item") else v[i] for k, v in self.columns.items()}

    def batch(self, b: int) -> list[tuple[int, str, dict[str, Any]]]:
        """``[(run index, run id, params), ...]`` of batch ``b`` (what one task receives)."""
        return [(i, self.run_id(i), self.run_params(i)) for i in self.batch_range(b)]

    def describe(self) -> str:
        """A few lines for the terminal: runs, batches, parameters, notes."""
        lines = [
            f"sweep {self.spec.name!r}: {self.n_runs} runs in {self.n_batches} batches of "
            f"{self.batch_size}; base {self.spec.base.name!r} ({self.spec.base.method}, "
            f"{self.spec.base.duration:g} s)"
        ]
        for p in self.spec.parameters:
            unit = PARAMETERS[p.name][0]
            if p.random:
                args = ", ".join(f"{k}={v:g}" for k, v in p.args.items())
                lines.append(f"  {p.name} [{unit}]: {p.sampler}({args})")
            else:
                shown = ", ".join(str(v) if isinstance(v, str) else f"{v:g}" for v in p.values[:4])
                more = ", ..." if len(p.values) > 4 else ""
                lines.append(f"  {p.name} [{unit}]: {len(p.values)} values [{shown}{more}]")
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Loading and validation
# --------------------------------------------------------------------------------------------


def _int(value: Any, key: str, problems: list[str], *, low: int) -> int | None:
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        problems.append(f"{key}: must be an integer >= {low}, got {value!r}")
        return None
    return int(value)


def _grid(sampler: str, value: Any, key: str, name: str, problems: list[str]) -> tuple | None:
    if name == "method":
        if sampler != "values":
            problems.append(f"{key}: 'method' takes only a values list of method names")
            return None
        if not isinstance(value, list) or not value:
            problems.append(f"{key}: must be a non-empty list of method names, got {value!r}")
            return None
        bad = [v for v in value if not isinstance(v, str) or v not in METHODS]
        if bad:
            problems.append(
                f"{key}: unknown method {', '.join(map(repr, bad))}; choose from "
                f"{', '.join(METHODS)}"
            )
            return None
        return tuple(value)
    if sampler == "values":
        if not isinstance(value, list) or not value:
            problems.append(f"{key}: must be a non-empty list of numbers, got {value!r}")
            return None
        n_before = len(problems)
        out = [check_number(v, f"{key}[{i}]", problems) for i, v in enumerate(value)]
        return None if len(problems) > n_before else tuple(out)
    if not (isinstance(value, list) and len(value) == 3):
        problems.append(f"{key}: must be [start, stop, num], got {value!r}")
        return None
    n_before = len(problems)
    start = check_number(value[0], f"{key}[0] (start)", problems)
    stop = check_number(value[1], f"{key}[1] (stop)", problems)
    num = _int(value[2], f"{key}[2] (num)", problems, low=1)
    if num is not None and num > MAX_RUNS:  # refused before numpy allocates it
        problems.append(f"{key}[2] (num): at most {MAX_RUNS} values, got {num}")
    if len(problems) > n_before:
        return None
    if sampler == "logspace":
        if start <= 0.0 or stop <= 0.0:  # type: ignore[operator]
            problems.append(
                f"{key}: start and stop must be > 0 (geometric spacing of the values), "
                f"got {start!r}, {stop!r}"
            )
            return None
        return tuple(float(x) for x in np.geomspace(start, stop, num))  # type: ignore[arg-type]
    return tuple(float(x) for x in np.linspace(start, stop, num))  # type: ignore[arg-type]


def _random(
    sampler: str, value: Any, key: str, base_value: float | None, problems: list[str]
) -> dict[str, float] | None:
    names = ("mean", "std") if sampler == "normal" else ("low", "high")
    if not isinstance(value, Mapping):
        problems.append(
            f"{key}: must be a table {{{names[0]} = ..., {names[1]} = ...}}, got "
            f"{type_name(value)} {value!r}"
        )
        return None
    n_before = len(problems)
    problems.extend(unknown_keys(value, set(names), f"{key}."))
    args: dict[str, float] = {}
    for n in names:
        if n in value:
            x = check_number(value[n], f"{key}.{n}", problems, positive=(n == "std"))
            if x is not None:
                args[n] = x
        elif n == "mean" and base_value is not None:
            args[n] = base_value  # the base scenario's value
        else:
            problems.append(f"{key}.{n}: required")
    if len(problems) > n_before:
        return None
    if sampler == "uniform" and not args["low"] < args["high"]:
        problems.append(f"{key}: low must be < high, got {args['low']!r}, {args['high']!r}")
        return None
    return {n: args[n] for n in names}


def base_value(base: Scenario, name: str) -> float | None:
    """The value parameter ``name`` has in the base scenario (``None`` for ``method``)."""
    moments = principal_axes(base.inertia_B)[0]
    rates = np.asarray(base.omega0_B)
    torque = np.zeros(3) if base.torque_B is None else np.asarray(base.torque_B)
    table: dict[str, float | None] = {
        "I1": moments[0],
        "I2": moments[1],
        "I3": moments[2],
        "I1_over_I3": moments[0] / moments[2],
        "I2_over_I3": moments[1] / moments[2],
        "rate_x": rates[0],
        "rate_y": rates[1],
        "rate_z": rates[2],
        "rate_scale": 1.0,
        "torque_x": torque[0],
        "torque_y": torque[1],
        "torque_z": torque[2],
        "attitude_x_deg": 0.0,
        "attitude_y_deg": 0.0,
        "attitude_z_deg": 0.0,
        "duration": base.duration,
        "step": base.step,
        "rtol": base.rtol,
        "atol": base.atol,
        "method": None,
    }
    v = table[name]
    return None if v is None else float(v)


def _load_base(value: Any, base_dir: Path | None, problems: list[str]) -> Scenario | None:
    if isinstance(value, Mapping):
        try:
            text = tomli_w.dumps(dict(value))
            return load_scenario_text(text, source="[base]", name="base")
        except ScenarioError as exc:
            problems.extend(f"base.{p}" for p in exc.problems)
        except (TypeError, ValueError) as exc:
            problems.append(f"base: cannot read the inline scenario: {exc}")
        return None
    if not isinstance(value, str) or not value.strip():
        problems.append(
            f"base: must be a preset name, a scenario file or an inline [base] table, got "
            f"{type_name(value)} {value!r}"
        )
        return None
    ref = value
    looks_like_path = ref.lower().endswith(".toml") or "/" in ref or os.sep in ref
    if looks_like_path and base_dir is not None and not Path(ref).is_absolute():
        ref = str(base_dir / ref)
    try:
        return load_scenario(ref)
    except ScenarioError as exc:
        problems.extend(f"base ({value}): {p}" for p in exc.problems)
        return None


def _digest(base: Scenario, doc: Mapping[str, Any], spec_fields: Mapping[str, Any]) -> str:
    """Hash of what determines the runs: the base's content, [vary] and [sweep]."""
    body = base.to_toml().split("\n", 1)[1]  # without the header comment
    lines = [ln for ln in body.splitlines() if not ln.startswith(("name =", "description ="))]
    payload = {
        "version": _PLAN_VERSION,
        "base": "\n".join(lines),
        "vary": doc.get("vary", {}),
        "sweep": dict(spec_fields),
    }
    text = json.dumps(payload, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def load_sweep_text(
    text: str, *, source: str = "<string>", base_dir: str | os.PathLike[str] | None = None
) -> SweepSpec:
    """Parse and validate sweep TOML ``text``; ``base_dir`` resolves a relative ``base`` path.

    Raises :class:`SweepError` listing every problem, each with its key.
    """
    try:
        doc = toml_guard.loads(text, what="sweep file")
    except tomllib.TOMLDecodeError as exc:
        raise SweepError([f"toml: not valid TOML: {exc}"], source) from None
    except toml_guard.TomlRefused as exc:  # before parsing: tomllib is quadratic in depth
        raise SweepError([str(exc)], source) from None
    problems: list[str] = []
    problems.extend(unknown_keys(doc, _TOP_KEYS, ""))
    stem = Path(source).stem if not source.startswith("<") else "sweep"
    name = doc.get("name", stem)
    if not isinstance(name, str) or not name.strip():
        problems.append(f"name: must be a non-empty string, got {name!r}")
    description = doc.get("description", "")
    if not isinstance(description, str):
        problems.append(f"description: must be a string, got {type_name(description)}")

    base = None
    if "base" not in doc:
        problems.append(
            "base: required (a preset name such as 'dzhanibekov', a scenario .toml path, or "
            "an inline [base] table)"
        )
    else:
        base = _load_base(doc["base"], None if base_dir is None else Path(base_dir), problems)

    sweep = doc.get("sweep", {})
    if not isinstance(sweep, Mapping):
        problems.append(f"sweep: must be a table ([sweep]), got {type_name(sweep)}")
        sweep = {}
    problems.extend(unknown_keys(sweep, _SWEEP_KEYS, "sweep."))
    samples = _int(sweep.get("samples", 1), "sweep.samples", problems, low=1) or 1
    seed = None
    if "seed" in sweep:
        seed = _int(sweep["seed"], "sweep.seed", problems, low=0)
    batch_size = None
    if "batch_size" in sweep:
        batch_size = _int(sweep["batch_size"], "sweep.batch_size", problems, low=1)
    metrics: list[str] = list(METRIC_COLUMNS)
    if "metrics" in sweep:
        raw = sweep["metrics"]
        if not isinstance(raw, list) or not raw or not all(isinstance(m, str) for m in raw):
            problems.append(f"sweep.metrics: must be a non-empty list of metric names, got {raw!r}")
        else:
            try:
                metrics = check_metric_names(raw)
            except ValueError as exc:
                problems.append(f"sweep.metrics: {exc}")

    vary = doc.get("vary", {})
    if not isinstance(vary, Mapping):
        problems.append(f"vary: must be a table of [vary.NAME] tables, got {type_name(vary)}")
        vary = {}
    params: list[Parameter] = []
    for pname, table in vary.items():
        key = f"vary.{pname}"
        if pname not in PARAMETERS:
            close = difflib.get_close_matches(pname, list(PARAMETERS), n=1)
            hint = f" (did you mean 'vary.{close[0]}'?)" if close else ""
            problems.append(f"{key}: unknown parameter{hint}; parameters: {', '.join(PARAMETERS)}")
            continue
        if not isinstance(table, Mapping):
            problems.append(
                f"{key}: must be a table with one of {', '.join(_SAMPLERS)}, e.g. "
                f"[vary.{pname}] linspace = [0.5, 1.0, 11]; got {type_name(table)} {table!r}"
            )
            continue
        problems.extend(unknown_keys(table, _VARY_KEYS, f"{key}."))
        given = [s for s in _SAMPLERS if s in table]
        if len(given) != 1:
            problems.append(
                f"{key}: give exactly one of {', '.join(_SAMPLERS)}, got "
                f"{', '.join(given) if given else 'none'}"
            )
            continue
        sampler = given[0]
        skey = f"{key}.{sampler}"
        if sampler in ("normal", "uniform"):
            if pname == "method":
                problems.append(f"{skey}: 'method' takes only a values list of method names")
                continue
            bv = None if base is None else base_value(base, pname)
            args = _random(sampler, table[sampler], skey, bv, problems)
            lo = check_number(table["min"], f"{key}.min", problems) if "min" in table else -math.inf
            hi = check_number(table["max"], f"{key}.max", problems) if "max" in table else math.inf
            if lo is not None and hi is not None and not lo < hi:
                problems.append(f"{key}: min must be < max, got {lo!r}, {hi!r}")
            elif args is not None and lo is not None and hi is not None:
                if sampler == "uniform" and (args["high"] <= lo or args["low"] >= hi):
                    problems.append(f"{key}: the uniform range lies outside [min, max]")
                else:
                    params.append(Parameter(pname, sampler, (), args, (lo, hi)))
        else:
            for bound in ("min", "max"):
                if bound in table:
                    problems.append(f"{key}.{bound}: only used with a random parameter")
            values = _grid(sampler, table[sampler], skey, pname, problems)
            if values is not None:
                if pname in _POSITIVE and any(v <= 0.0 for v in values):
                    problems.append(f"{skey}: {pname} values must be > 0, got {list(values)}")
                else:
                    params.append(Parameter(pname, sampler, values))
    names = {p.name for p in params}
    for a, b in _CONFLICTS:
        if a in names and b in names:
            problems.append(f"vary.{b}: conflicts with vary.{a} (both set {a}); vary only one")
    random = [p.name for p in params if p.random]
    if random and seed is None:
        problems.append(
            f"sweep.seed: required with random parameters ({', '.join(random)}), so the "
            "runs are reproducible and a resumed sweep draws the same samples"
        )
    if base is not None and base.kinematics is not None:
        for p in params:
            if p.name.startswith(("rate_", "torque_")):
                problems.append(
                    f"vary.{p.name}: the base scenario prescribes its rates ([kinematics]); "
                    "its rates and torque cannot be varied"
                )
    problems.extend(_count_problems(params, samples))
    if problems:
        raise SweepError(problems, source)
    assert base is not None
    fields = {"samples": samples, "seed": seed, "batch_size": batch_size, "metrics": metrics}
    spec = SweepSpec(
        name=str(name),
        description=str(description),
        base=base,
        parameters=tuple(params),
        samples=samples,
        seed=seed,
        batch_size=batch_size,
        metrics=tuple(metrics),
        digest=_digest(base, doc, fields),
        source=source,
    )
    build_plan(spec)  # refuses unphysical dispersions and an invalid first run, with keys
    return spec


def count_runs(parameters: tuple[Parameter, ...] | list[Parameter], samples: int) -> int:
    """Runs before dropped grid points: the product of the grid sizes times ``samples``.

    Python integers, so a product beyond ``int64`` is counted, not wrapped.
    """
    return math.prod(len(p.values) for p in parameters if not p.random) * int(samples)


def _count_problems(params: list[Parameter], samples: int) -> list[str]:
    """The run-count problem, naming the keys that multiply to it (empty when within)."""
    n = count_runs(params, samples)
    if n <= MAX_RUNS:
        return []
    factors = [(f"vary.{p.name}.{p.sampler}", len(p.values)) for p in params if not p.random]
    if samples > 1:
        factors.append(("sweep.samples", samples))
    keys = ", ".join(k for k, _ in factors)
    product = " x ".join(f"{k} {v}" for k, v in factors)
    return [
        f"{keys}: the sweep would have {n} runs ({product}); at most {MAX_RUNS} are "
        "allowed: use fewer values or samples, or split the sweep into several files"
    ]


def load_sweep(path: str | os.PathLike[str]) -> SweepSpec:
    """Load and validate a sweep file (:class:`SweepError` listing every problem)."""
    p = Path(path)
    try:
        text = toml_guard.read_text(p, what="sweep file")
    except toml_guard.TomlRefused as exc:
        raise SweepError([str(exc)], str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise SweepError([f"file: cannot read {os.fspath(path)}: {reason}"], str(path)) from None
    return load_sweep_text(text, source=str(path), base_dir=p.parent)


# --------------------------------------------------------------------------------------------
# Expanding a spec into runs
# --------------------------------------------------------------------------------------------


def _moments(base: Scenario, cols: Mapping[str, NDArray], n: int) -> NDArray[np.float64]:
    """``(n, 3)`` moments about the base's principal axes after the inertia parameters."""
    m = np.tile(principal_axes(base.inertia_B)[0], (n, 1))
    for k, name in enumerate(("I1", "I2", "I3")):
        if name in cols:
            m[:, k] = cols[name]
    for k, name in ((0, "I1_over_I3"), (1, "I2_over_I3")):
        if name in cols:
            m[:, k] = cols[name] * m[:, 2]
    return m


def _physical(m: NDArray[np.float64]) -> NDArray[np.bool_]:
    """``(n,)`` positive moments obeying the triangle inequality (validate_inertia's rule)."""
    s = np.sort(m, axis=-1)
    return (s[:, 0] > 0.0) & (s[:, 0] + s[:, 1] >= s[:, 2] * (1.0 - _TRIANGLE_RTOL))


def _draw(p: Parameter, rng: np.random.Generator, n: int, source: str) -> tuple[NDArray, int]:
    """``n`` draws of ``p`` inside its bounds (and > 0 where required), and how many redrawn."""
    lo, hi = p.bounds
    positive = p.name in _POSITIVE

    def once(k: int) -> NDArray[np.float64]:
        if p.sampler == "normal":
            return rng.normal(p.args["mean"], p.args["std"], k)
        return rng.uniform(p.args["low"], p.args["high"], k)

    x = once(n)
    redrawn = 0
    for _ in range(MAX_REDRAWS):
        bad = ~((x >= lo) & (x <= hi) & ((x > 0.0) if positive else True))
        if not bad.any():
            return x, redrawn
        k = int(np.count_nonzero(bad))
        redrawn += k
        x[bad] = once(k)
    rule = "> 0 and " if positive else ""
    raise SweepError(
        [
            f"vary.{p.name}: draws must be {rule}within [min, max]; after {MAX_REDRAWS} "
            "redraws some are still outside: narrow the dispersion or widen the bounds"
        ],
        source,
    )


def build_plan(spec: SweepSpec) -> SweepPlan:
    """The runs of ``spec``, deterministic (module docstring); :class:`SweepError` if unusable."""
    grid = [p for p in spec.parameters if not p.random]
    rand = [p for p in spec.parameters if p.random]
    notes: list[str] = []
    sizes = [len(p.values) for p in grid]
    n_grid = math.prod(sizes)
    n = n_grid * spec.samples
    if n > MAX_RUNS:  # a spec built by hand; load_sweep_text refuses it naming the keys
        raise SweepError(_count_problems(list(spec.parameters), spec.samples), spec.source)
    cols: dict[str, NDArray] = {}
    for j, p in enumerate(grid):  # the first parameter varies slowest, no index arrays
        vals = np.array(p.values, dtype=object if p.name == "method" else float)
        inner = math.prod(sizes[j + 1 :]) * spec.samples
        cols[p.name] = np.tile(np.repeat(vals, inner), math.prod(sizes[:j]))
    keep = np.ones(n, dtype=bool)
    grid_inertia = [p.name for p in grid if p.name in _INERTIA]
    if grid_inertia:
        ok = _physical(_moments(spec.base, cols, n))
        if not ok.any():
            raise SweepError(
                [
                    f"vary.{grid_inertia[0]}: no grid point gives a physical inertia "
                    "(positive moments with Ia + Ib >= Ic)"
                ],
                spec.source,
            )
        if not ok.all():
            dropped = int(np.count_nonzero(~ok)) // spec.samples
            notes.append(
                f"{dropped} of {n_grid} grid points dropped: their moments "
                f"({', '.join(grid_inertia)}) violate the triangle inequality Ia + Ib >= Ic"
            )
        keep &= ok
    cols = {k: v[keep] for k, v in cols.items()}
    n = int(np.count_nonzero(keep))
    if rand:
        rng = np.random.default_rng(spec.seed)
        redrawn = 0
        for p in rand:
            cols[p.name], k = _draw(p, rng, n, spec.source)
            redrawn += k
        rand_inertia = [p for p in rand if p.name in _INERTIA]
        if rand_inertia:
            for _ in range(MAX_REDRAWS):
                bad = ~_physical(_moments(spec.base, cols, n))
                if not bad.any():
                    break
                k = int(np.count_nonzero(bad))
                redrawn += k
                for p in rand_inertia:
                    cols[p.name][bad], extra = _draw(p, rng, k, spec.source)
                    redrawn += extra
            else:
                keys = ", ".join(f"vary.{p.name}" for p in rand_inertia)
                raise SweepError(
                    [
                        f"{keys}: the dispersed moments keep violating the triangle "
                        f"inequality Ia + Ib >= Ic (or are not positive) after {MAX_REDRAWS} "
                        "redraws: narrow the dispersion"
                    ],
                    spec.source,
                )
        if redrawn:
            notes.append(f"{redrawn} random draws redrawn (outside bounds or unphysical inertia)")
    if n == 0:
        raise SweepError(["vary: the sweep has no runs"], spec.source)
    names = [p.name for p in spec.parameters]
    cols = {k: cols[k] for k in names}
    batch = spec.batch_size or int(min(100, max(min(10, n), math.ceil(n / 100))))
    plan = SweepPlan(spec, cols, n, batch, tuple(notes))
    try:  # the first run's scenario, so a structural mistake shows before any work
        apply_parameters(spec.base, plan.run_params(0))
    except ScenarioError as exc:
        raise SweepError(
            [f"vary: the first run is not a valid scenario: {p}" for p in exc.problems],
            spec.source,
        ) from None
    return plan


def apply_parameters(base: Scenario, params: Mapping[str, Any]) -> Scenario:
    """The scenario of one run: ``base`` with ``params`` (names of :data:`PARAMETERS`) applied.

    Moments replace the base's along its principal axes (``inertia_B = A diag(I) A^T``);
    rates and torque components replace the base's (body frame), then ``rate_scale``
    multiplies the rates; ``attitude_*_deg`` turn the initial attitude about body axes,
    ``q0' = q0 ⊗ q(rotvec)``; the rest replace the scenario field. Raises
    :class:`~propagation.scenarios.scenario.ScenarioError` for an invalid result.
    """
    changes: dict[str, Any] = {}
    if any(k in params for k in _INERTIA):
        moments, axes = principal_axes(base.inertia_B)
        m = _moments(base, {k: np.array([params[k]]) for k in _INERTIA if k in params}, 1)[0]
        inertia = axes @ np.diag(m) @ axes.T
        changes["inertia_B"] = 0.5 * (inertia + inertia.T)
    rate_keys = ("rate_x", "rate_y", "rate_z")
    if any(k in params for k in (*rate_keys, "rate_scale")):
        w = np.array(base.omega0_B, dtype=float)
        for k, key in enumerate(rate_keys):
            if key in params:
                w[k] = float(params[key])
        changes["omega0_B"] = w * float(params.get("rate_scale", 1.0))
    torque_keys = ("torque_x", "torque_y", "torque_z")
    if any(k in params for k in torque_keys):
        m_b = np.zeros(3) if base.torque_B is None else np.array(base.torque_B, dtype=float)
        for k, key in enumerate(torque_keys):
            if key in params:
                m_b[k] = float(params[key])
        changes["torque_B"] = m_b
    att_keys = ("attitude_x_deg", "attitude_y_deg", "attitude_z_deg")
    if any(k in params for k in att_keys):
        rv = np.radians([float(params.get(k, 0.0)) for k in att_keys])
        changes["q0"] = quat_multiply(np.asarray(base.q0), quat_from_rotvec(rv))
    for key in ("duration", "step", "rtol", "atol"):
        if key in params:
            changes[key] = float(params[key])
    if "method" in params:
        changes["method"] = str(params["method"])
    return base.replace(**changes) if changes else base
