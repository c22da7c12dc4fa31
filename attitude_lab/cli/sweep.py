"""Command line of the sweeps: ``sweep`` and ``sweep-plot`` (meant for ``attitude sweep ...``).

::

    attitude sweep SWEEP.toml --out results.parquet [--scheduler ADDRESS]
                               [--workers N] [--threads | --processes] [--dry-run]
    attitude sweep-plot results.parquet --x PARAM [--y PARAM] [--color METRIC]
                               --out map.png [--bins N] [--log-color]

:func:`main_sweep` and :func:`main_sweep_plot` take the arguments after the subcommand name
and return the exit status: 0 done, 2 a user error (a bad sweep file, an unreachable
scheduler, an output directory holding another sweep, an unknown column: one
``attitude: error: ...`` line, no traceback), 1 a sweep that stopped part-way (a batch that
kept killing its workers; the partitions written are kept and the same command resumes).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from typing import TextIO

from attitude_lab.cli.args import (
    CommandParser,
    dangling_symlink,
    parse_or_status,
    positive_float,
    positive_int,
    usage_error,
)

__all__ = ["main", "main_sweep", "main_sweep_plot"]

EXIT_FAILED = 1


def sweep_parser() -> argparse.ArgumentParser:
    """The parser of ``attitude sweep``."""
    p = CommandParser(
        prog="attitude sweep",
        description="Run a parameter sweep / Monte Carlo dispersion on a Dask cluster (a "
        "local one by default) and write one Parquet row per run.",
    )
    p.add_argument("sweep", help="sweep file (TOML; schema in docs/sweeps.md)")
    p.add_argument(
        "--out", required=True, help="results directory (a Parquet dataset), e.g. results.parquet"
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: a local cluster)",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        help="local cluster size: worker threads (or processes); default the cores available",
    )
    kind = p.add_mutually_exclusive_group()
    kind.add_argument(
        "--threads",
        dest="mode",
        action="store_const",
        const="threads",
        help="local worker threads in one process (the default: faster on the measured machine)",
    )
    kind.add_argument(
        "--processes",
        dest="mode",
        action="store_const",
        const="processes",
        help="local worker processes, one per core (isolates a run that crashes)",
    )
    p.add_argument(
        "--connect-timeout",
        type=positive_float,
        default=10.0,
        metavar="S",
        help="seconds to reach --scheduler (default 10)",
    )
    p.add_argument("--dry-run", action="store_true", help="print the plan and exit")
    return p


def plot_parser() -> argparse.ArgumentParser:
    """The parser of ``attitude sweep-plot``."""
    p = CommandParser(
        prog="attitude sweep-plot",
        description="Draw a stability map (--x, --y, --color) or a histogram (--x only) of "
        "sweep results.",
    )
    p.add_argument("results", help="results directory (or a single .parquet file)")
    p.add_argument("--x", required=True, metavar="PARAM", help="column on the x axis")
    p.add_argument("--y", metavar="PARAM", help="column on the y axis (omit for a histogram)")
    p.add_argument("--color", metavar="METRIC", help="column that colours the map")
    p.add_argument("--out", required=True, help="image file, e.g. map.png")
    p.add_argument("--bins", type=positive_int, default=30, help="histogram bins (default 30)")
    p.add_argument("--log-color", action="store_true", help="logarithmic colour scale")
    p.add_argument("--title", help="figure title")
    return p


class _Progress:
    """A one-line progress bar on a terminal (``\\r``); a line per 10 % otherwise."""

    def __init__(self, stream: TextIO, width: int = 30) -> None:
        self.stream = stream
        self.width = width
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.start = time.perf_counter()
        self.first: int | None = None
        self.last_decile = -1

    def __call__(self, done: int, total: int) -> None:
        if self.first is None:
            self.first = done
            self.start = time.perf_counter()
        frac = done / total if total else 1.0
        elapsed = time.perf_counter() - self.start
        rate = (done - self.first) / elapsed if elapsed > 0 else 0.0
        eta = (total - done) / rate if rate > 0 else float("nan")
        filled = int(round(frac * self.width))
        bar = "#" * filled + "." * (self.width - filled)
        eta_text = f"{eta:.0f} s" if eta == eta else "?"
        text = f"[{bar}] {done}/{total} runs  {rate:.1f} runs/s  eta {eta_text}"
        if self.tty:
            self.stream.write("\r" + text)
            if done >= total:
                self.stream.write("\n")
        elif int(frac * 10) != self.last_decile or done >= total:
            self.last_decile = int(frac * 10)
            self.stream.write(text + "\n")
        self.stream.flush()


def main_sweep(argv: Sequence[str] | None = None) -> int:
    """``attitude sweep ...`` with ``argv`` (the arguments after ``sweep``); the exit status."""
    args = parse_or_status(sweep_parser(), argv)
    if isinstance(args, int):
        return args
    # lazy: Dask, pyarrow and matplotlib load only when a sweep command runs
    from attitude_lab.sweeps.runner import (
        SweepConnectError,
        SweepOutputError,
        SweepRunError,
        read_results,
        run_sweep,
        summary_table,
    )
    from attitude_lab.sweeps.spec import SweepError, build_plan, load_sweep

    try:
        plan = build_plan(load_sweep(args.sweep))
    except SweepError as exc:
        return usage_error(str(exc))
    print(plan.describe(), file=sys.stderr)
    if args.dry_run:
        return 0
    # Dask logs every lost worker and closed comm with a traceback; the outcome is reported here.
    logging.getLogger("distributed").setLevel(logging.CRITICAL)
    try:
        result = run_sweep(
            plan,
            args.out,
            scheduler=args.scheduler,
            workers=args.workers,
            mode=args.mode,
            connect_timeout=args.connect_timeout,
            progress=_Progress(sys.stderr),
        )
    except (SweepOutputError, SweepConnectError) as exc:
        return usage_error(str(exc))
    except SweepRunError as exc:
        print(f"attitude: sweep stopped: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print(
            "\nattitude: interrupted; the partitions written are kept and the same command resumes",
            file=sys.stderr,
        )
        return 130
    if result.skipped:
        print(
            f"resumed: {result.skipped} of {result.n_batches} partitions were already written",
            file=sys.stderr,
        )
    table = read_results(result.out)
    print(
        f"{table.num_rows} runs in {result.out} ({result.written} partitions written now, "
        f"{result.elapsed_s:.1f} s, {result.mode}); failed runs: {result.failed_runs}"
    )
    print(summary_table(table, [*plan.columns, *plan.spec.metrics, "run_time_s", "status"]))
    return 0


def main_sweep_plot(argv: Sequence[str] | None = None) -> int:
    """``attitude sweep-plot ...`` with ``argv`` (after ``sweep-plot``); the exit status."""
    args = parse_or_status(plot_parser(), argv)
    if isinstance(args, int):
        return args
    dangling = dangling_symlink(args.out, "--out")
    if dangling is not None:
        return usage_error(dangling)
    # lazy: Dask, pyarrow and matplotlib load only when a sweep command runs
    import pyarrow as pa

    # lazy: Dask, pyarrow and matplotlib load only when a sweep command runs
    from attitude_lab.sweeps.plot import plot_results
    from attitude_lab.sweeps.runner import read_results

    try:
        table = read_results(args.results)
    except (OSError, pa.ArrowException) as exc:
        return usage_error(f"cannot read the results {args.results}: {' '.join(str(exc).split())}")
    try:
        out = plot_results(
            table,
            x=args.x,
            y=args.y,
            color=args.color,
            out=args.out,
            bins=args.bins,
            log_color=args.log_color,
            title=args.title,
        )
    except (ValueError, FileNotFoundError) as exc:
        return usage_error(str(exc))
    print(f"wrote {out}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``attitude sweep ...`` or ``... sweep-plot ...``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {"sweep": main_sweep, "sweep-plot": main_sweep_plot}
    if not argv or argv[0] not in commands:
        return usage_error(f"give a command: {' or '.join(commands)} (then --help)")
    return commands[argv[0]](argv[1:])


if __name__ == "__main__":
    raise SystemExit(main())
