"""The wall-clock bounds the tests assert, one place for all of them.

A test asserts a wall-clock bound only where the bound is the requirement: a cancel that
takes effect, a tab that is served while others compute, a server that stops. Each bound is
the requirement with a margin for a loaded machine (two cores, the suite running in parallel
under pytest-xdist, other jobs beside it), still far below what the failure it guards against
would take. The measured figures are printed by the benchmarks, never asserted there: the
cancel latencies by benchmarks/bench_limits.py and bench_slewing.py, a new tab's ready time
and the shutdown time by bench_bounds.py.
"""

from __future__ import annotations

#: Issue 7.1: a cancel stops a running compute within 100 ms. Asserted with a 5x margin; a
#: compute that missed the cancel would run on for its remaining second or more (the heavy
#: cases are sized to the compute budget or beyond), so the bound still tells them apart.
CANCEL_S = 0.5

#: The same cancel, seen by a job in the heavy lane while the suite loads both cores: that lane
#: runs at a raised niceness (budget.HEAVY_NICENESS), so it gets a few percent of a core until
#: the load drops, and the time to its next cancel check stretches by as much. The export it
#: is asserted on runs for many seconds when not cancelled, so the bound still tells them apart.
HEAVY_CANCEL_S = 2.0

#: Issue 19.1: a TOML bomb is refused by the screen before the parser runs (tomllib took 6.4 s
#: on the dotted-key bomb). The traced-memory bound beside it is the sharper oracle.
SCREEN_REFUSED_S = 2.0

#: Issue 7.1: a new tab is ready within 2 s while two other tabs run the heaviest computes
#: allowed. Asserted with a 2x margin for the parallel suite; without the fairness (one compute
#: per tab, the light lane) the newcomer waits behind the other tabs' queued computes.
NEW_TAB_READY_S = 4.0

#: Issue 7.2: SIGINT or SIGTERM with a compute running: the server is gone within 3 s.
#: Asserted with a 2x margin for the parallel suite; a server that waited for its compute or
#: hung on a worker would exceed it by far (the test's own timeouts are tens of seconds).
SHUTDOWN_S = 6.0

#: A hopeless run (~1e12 steps, hours) is refused from the work estimate before it steps.
#: The bound only has to separate "at once" from "hours".
REFUSED_AT_ONCE_S = 5.0

#: Issue 19.2: a results-file bomb (20 000 rows of a repeated 40 KB text, 1 500 columns) is
#: refused at once, from the schema or after a batch or two of rows. Measured well under 0.5 s;
#: asserted with a margin for the loaded parallel suite. Before the fix reading them took 8 s
#: of CPU and ~2 GB, so the bound still tells them apart.
RESULTS_BOMB_REFUSED_S = 3.0
#: Issue 19: a sweep of 10 million runs (the most allowed) is planned and described (what
#: ``attitude sweep --dry-run`` prints) by counting its runs, not hashing each one; it takes a
#: few seconds here. The old plan was still running after 120 s, so the bound tells them apart.
LARGE_SWEEP_PLAN_S = 30.0
#: Issue 19.4: other tabs keep their poses while one tab sends 5 000 messages/s. The app sends
#: 40 poses/s; the issue's bar for the benchmark (benchmarks/bench_flood.py) is 25. The test
#: asserts a floor of 10 for the parallel suite on two cores (the flooding client runs on the
#: same machine); without the rate limit the other tab fell to 1-2 poses/s.
FLOOD_OTHER_TAB_POSES_PER_S = 10.0

#: Issue 19.4: a tab that keeps flooding is closed after viewer.server.ratelimit's
#: FLOOD_DISCONNECT_S (5 s) over its budget; asserted with a margin for a loaded machine
#: (never closed without the limit).
FLOOD_CLOSED_S = 15.0
