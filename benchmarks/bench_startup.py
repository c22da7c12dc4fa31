"""Start-up cost: CPU time of fresh processes, with the numba cache warm.

Run: ``.venv/bin/python benchmarks/bench_startup.py [--repeats N]``.

Measured, each in a fresh subprocess (``resource.getrusage(RUSAGE_CHILDREN)`` user + system
CPU of the child, so other load on the machine counts only through cache effects):

* ``import attitude_lab.propagation`` (target <= 0.25 s);
* the whole command ``attitude propagate seed_torque_free --out x.csv`` (Vincenzi sec. 3,
  1000 s, 10 001 samples, CSV written; target <= 1.0 s).

One untimed run of the command first fills the numba cache (``propagation/__pycache__``) if it
is cold. Printed: best and median over the repeats, the ratio of the best to the target, and
the ratio of the best to the bare interpreter (``python -c pass``), the floor of both, measured
in the same run.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import print_load  # the checkout first on sys.path

ROOT = Path(__file__).resolve().parents[1]


def child_cpu(cmd: list[str]) -> float:
    """CPU seconds (user + system) of one run of ``cmd`` in a fresh process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    print_load()
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "x.csv")
        cli = [py, "-m", "attitude_lab", "propagate", "seed_torque_free", "--out", out]
        child_cpu(cli)  # warm the numba cache
        cases = {
            "python -c pass (floor)": ([py, "-c", "pass"], None),
            "import propagation": ([py, "-c", "import attitude_lab.propagation"], 0.25),
            "attitude propagate seed_torque_free --out x.csv": (cli, 1.0),
        }
        print(f"CPU time of fresh processes, best / median of {args.repeats} (numba cache warm)")
        floor = None
        for name, (cmd, target) in cases.items():
            times = [child_cpu(cmd) for _ in range(args.repeats)]
            best, median = min(times), statistics.median(times)
            line = f"  {name:<50s} {best:6.3f} s / {median:6.3f} s"
            if floor is None:
                floor = best
            else:
                line += f"   best / floor {best / floor:5.1f}x"
            if target is not None:
                line += f"   best / target {best / target:4.2f}x (target <= {target:g} s)"
            print(line)


if __name__ == "__main__":
    main()
