"""Run every benchmark and write their output to ``docs/benchmarks.md``, with machine, load, date.

Run: ``.venv/bin/python benchmarks/run_all.py [--quick] [--only NAME ...] [--out PATH]``.

Each benchmark script prints its figures with their ratio to a baseline measured in the same
process, and the load average of the machine when it starts; this script runs them one after
the other in fresh interpreters (this one's ``sys.executable``, from the checkout's root),
collects what they print and writes one Markdown page: the machine (CPU model, cores), the load
average before and after each script, the date, the versions of Python, numpy, scipy and numba,
the commit, the mode, and each script's command, wall time, exit status, its ratio lines and
its whole output. The page is generated: edit this script or the benchmarks, never the page.

``--quick`` runs each script with fewer repetitions, shorter runs and fewer clients
(:data:`BENCHMARKS` lists both argument sets); the page says which mode produced it. ``--only
NAME`` (repeatable; ``bench_c_limit``, ``c_limit`` and ``bench_c_limit.py`` all name the same
script) runs a subset; such a partial page is written only to an explicit ``--out``, otherwise
printed, so ``docs/benchmarks.md`` always holds a whole run.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "docs" / "benchmarks.md"
OUT_DIR = "benchmarks/out"  # ignored by git; where the scripts that write files write them


@dataclass(frozen=True)
class Benchmark:
    """One script, its arguments in each mode, and what it measures (one line for the page)."""

    script: str
    about: str
    full: tuple[str, ...] = ()
    quick: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return self.script.removesuffix(".py")


#: Every benchmark, in the order they run (the cheap, in-process numerics first).
BENCHMARKS: tuple[Benchmark, ...] = (
    Benchmark(
        "bench_propagators.py",
        "all methods on Vincenzi's scenarios against scipy's solve_ivp (RK45)",
        quick=("--quick", "--no-compile"),
    ),
    Benchmark(
        "bench_c_limit.py",
        "the rk45 kernel and propagate() against a C Dormand-Prince built -O3 -march=native",
        quick=("--repeats", "10"),
    ),
    Benchmark(
        "bench_exact.py", "the exact torque-free solution against DOP853", quick=("--quick",)
    ),
    Benchmark("bench_slewing.py", "Patera's slewing method against rk45", quick=("--quick",)),
    Benchmark("bench_limits.py", "cancel latency; rk45 seconds per million steps"),
    Benchmark(
        "bench_startup.py",
        "CPU time of a fresh import and a fresh `attitude propagate`",
        quick=("--repeats", "3"),
    ),
    Benchmark(
        "bench_dissipation.py",
        "a dissipation change (lesson_explorer1) against solve_ivp(DOP853)",
        quick=("--repeat", "2"),
    ),
    Benchmark(
        "bench_teaching.py",
        "Poinsot geometry and stability readout against the propagation",
        quick=("--repeat", "3"),
    ),
    Benchmark(
        "bench_readouts.py",
        "the Physics and Conventions readouts against the display compute",
        quick=("--repeat", "3"),
    ),
    Benchmark(
        "bench_poinsot_view.py",
        "the Poinsot view's data against the propagation",
        quick=("--repeat", "3"),
    ),
    Benchmark(
        "patera_experiments.py",
        "Patera's Tables 1-2 and Figs. 5-6; slewing against rk45",
        full=("--outdir", OUT_DIR),
        quick=("--quick", "--outdir", OUT_DIR),
    ),
    Benchmark(
        "bench_reference.py",
        "the reference solution's cost per change (and, full mode, in the browser)",
        quick=("--samples", "3", "--no-browser"),
    ),
    Benchmark(
        "bench_upload_bombs.py",
        "time and peak memory to refuse the results-file bombs, against a real file's load",
        quick=("--repeat", "1"),
    ),
    Benchmark(
        "bench_sweeps.py",
        "sweeps: seed dispersion batch vs a serial loop, metric costs, Dask; throughput; memory",
        quick=("--quick", "--skip-memory"),
    ),
    Benchmark(
        "bench_viewer.py",
        "GUI change -> scene update; pose rate with 1 and N Chromium tabs",
        quick=("--samples", "3", "--part", "a"),
    ),
    Benchmark(
        "bench_tick.py",
        "loop-thread CPU per tab frame: fastpose against viser's setters",
        quick=("--clients", "10", "--seconds", "5"),
    ),
    Benchmark(
        "bench_exports.py",
        "in-app exports (video, AEM, lesson page) against the CSV / headless renderer",
        quick=("--part", "b"),
    ),
    Benchmark(
        "bench_broadcast.py",
        "lecturer broadcast: followers against independent sessions",
        quick=("--seconds", "10", "--clients", "10"),
    ),
    Benchmark(
        "bench_classroom.py",
        "30 raw clients + 3 abusive ones on one `attitude view`",
        quick=("--seconds", "20", "--clients", "10", "--abusers", "1"),
    ),
    Benchmark(
        "bench_flood.py",
        "other tabs' poses/s while one tab sends 5 000 messages/s, against no flood",
        quick=("--seconds", "8", "--watchers", "2"),
    ),
)

TABLE_HEADER = re.compile(r"(?:^|\s)x [A-Za-z]")
RATIO_LINE = re.compile(r"ratio|\bx\s*\d|\d\s*x\b|/ (?:C|target|floor|base)", re.IGNORECASE)


def find(name: str) -> Benchmark:
    """The benchmark named ``name`` (with or without ``bench_`` and ``.py``)."""
    stem = name.removesuffix(".py")
    for bench in BENCHMARKS:
        if stem in (bench.name, bench.name.removeprefix("bench_")):
            return bench
    known = ", ".join(b.name for b in BENCHMARKS)
    raise SystemExit(f"run_all: no benchmark {name!r} (known: {known})")


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def versions() -> dict[str, str]:
    """Versions of the interpreter and the numerical libraries, as the benchmarks import them."""
    code = (
        "import sys, numpy, scipy, numba; "
        "print(sys.version.split()[0], numpy.__version__, scipy.__version__, numba.__version__)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=False
    ).stdout.split()
    names = ("Python", "numpy", "scipy", "numba")
    return dict(zip(names, out, strict=False)) if len(out) == 4 else {"Python": sys.version}


def commit() -> str:
    res = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    )
    dirty = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=no"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    ).stdout.strip()
    return (res.stdout.strip() or "unknown") + (" (with uncommitted changes)" if dirty else "")


@dataclass
class Result:
    bench: Benchmark
    args: tuple[str, ...]
    status: str
    seconds: float
    load_before: str
    load_after: str
    output: str


def run(bench: Benchmark, quick: bool, timeout: float) -> Result:
    """Run one script in a fresh interpreter, in its own process group (killed on time-out)."""
    args = bench.quick if quick else bench.full
    cmd = [sys.executable, str(ROOT / "benchmarks" / bench.script), *args]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    before, start = load(), time.perf_counter()
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # its own group: a time-out also ends its browsers and servers
    )
    try:
        output, _ = proc.communicate(timeout=timeout)
        status = "ok" if proc.returncode == 0 else f"failed (exit status {proc.returncode})"
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        output, _ = proc.communicate()
        status = f"stopped after the {timeout:.0f} s time-out"
    return Result(
        bench, args, status, time.perf_counter() - start, before, load(), sanitize(output).rstrip()
    )


def sanitize(output: str) -> str:
    """The output without this machine's paths: the checkout as ``.``, temporary files as
    ``<tmp>``, the home directory as ``~`` (the page is committed; see tests/test_repository.py)."""
    output = output.replace(str(ROOT), ".")
    tmp = re.escape(tempfile.gettempdir().rstrip("/") + "/")
    output = re.sub(r"(?<![\w.~-])" + tmp + r"[^\s'\"]*", "<tmp>", output)
    return output.replace(str(Path.home()), "~")


def ratio_lines(output: str) -> list[str]:
    """The lines of ``output`` that carry a ratio, and whole tables with a ratio column
    (a header such as ``x scipy`` or ``x propagation``, up to the next blank line)."""
    found: list[str] = []
    in_table = False
    for line in output.splitlines():
        text = line.rstrip()
        if in_table:
            if text.strip() and not text.lstrip().startswith("#"):
                found.append(text)
                continue
            in_table = False
        if TABLE_HEADER.search(text) and not re.search(r"\d\.\d", text):
            in_table = True
            found.append(text)
        elif RATIO_LINE.search(text):
            found.append(text.strip())
    return found


def page(results: list[Result], quick: bool, started: dt.datetime, total_s: float) -> str:
    v = versions()
    mode = (
        "quick (`--quick`: fewer repetitions, shorter runs, fewer clients; the browser parts of "
        "`bench_reference.py`, part (b) of `bench_viewer.py` and the video part of "
        "`bench_exports.py` are left out)"
        if quick
        else "full (each script's default arguments)"
    )
    lines = [
        "# Benchmarks",
        "",
        "<!-- Generated by benchmarks/run_all.py; do not edit by hand: rerun the script. -->",
        "",
        "Generated by `benchmarks/run_all.py` from the output of the scripts in `benchmarks/`.",
        "Every script prints its figures with their ratio to a baseline measured in the same",
        "process, because the machine is shared: absolute times move with the load printed",
        "beside them, the ratios much less. Rerun the script to get your machine's figures:",
        "",
        "```bash",
        ".venv/bin/python benchmarks/run_all.py --quick   # a few minutes on 2 cores",
        ".venv/bin/python benchmarks/run_all.py           # every script at its defaults",
        "```",
        "",
        "## This run",
        "",
        "| | |",
        "|---|---|",
        f"| date (UTC) | {started:%Y-%m-%d %H:%M} |",
        f"| mode | {mode} |",
        f"| machine | {cpu_model()}, {os.cpu_count()} cores ({platform.system()} "
        f"{platform.release()}) |",
        f"| load average at start (1/5/15 min) | {results[0].load_before if results else load()} |",
        f"| load average at end (1/5/15 min) | {load()} |",
        "| versions | " + ", ".join(f"{k} {val}" for k, val in v.items()) + " |",
        f"| commit | {commit()} |",
        f"| wall time of the whole run | {total_s / 60:.1f} min |",
        "",
        "| script | what it measures | status | wall s | load before | load after |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| [`{r.bench.script}`](#{r.bench.name}) | {r.bench.about} | "
            f"{r.status} | {r.seconds:.0f} | {r.load_before} | {r.load_after} |"
        )
    for r in results:
        cmd = " ".join([".venv/bin/python", f"benchmarks/{r.bench.script}", *r.args])
        lines += [
            "",
            f"## {r.bench.name}",
            "",
            f"{r.bench.about}. Command: `{cmd}`; {r.status}, {r.seconds:.0f} s; load average",
            f"{r.load_before} before, {r.load_after} after.",
            "",
        ]
        ratios = ratio_lines(r.output)
        if ratios:
            lines += ["Its ratio lines:", "", "```text", *ratios, "```", ""]
        lines += ["Its whole output:", "", "```text", r.output or "(no output)", "```"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions, smaller runs")
    parser.add_argument(
        "--only", action="append", metavar="NAME", help="run only this benchmark (repeatable)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"page to write (default {DEFAULT_OUT.name} in docs/)",
    )
    parser.add_argument(
        "--timeout", type=float, default=None, help="seconds per script (600 quick, 3600 full)"
    )
    parser.add_argument("--list", action="store_true", help="list the benchmarks and exit")
    args = parser.parse_args(argv)
    if args.list:
        for b in BENCHMARKS:
            print(f"{b.name:24s} {b.about}")
        return 0
    chosen = [find(n) for n in args.only] if args.only else list(BENCHMARKS)
    timeout = args.timeout or (600.0 if args.quick else 3600.0)
    started = dt.datetime.now(dt.UTC)
    t0 = time.perf_counter()
    results = []
    for bench in chosen:
        print(f"run_all: {bench.script} (load {load()}) ...", flush=True)
        res = run(bench, args.quick, timeout)
        print(f"run_all: {bench.script}: {res.status}, {res.seconds:.0f} s", flush=True)
        results.append(res)
    text = page(results, args.quick, started, time.perf_counter() - t0)
    out = args.out if args.out is not None else (None if args.only else DEFAULT_OUT)
    if out is None:
        print(text)
    else:
        tmp = out.with_name(out.name + ".part")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(out)  # never a half-written page
        print(f"run_all: wrote {out}")
    return 0 if all(r.status == "ok" for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
