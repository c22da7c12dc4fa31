#!/usr/bin/env bash
# The tests, in two tiers (the markers are described in tests/conftest.py).
#
#   bash scripts/test.sh          The full suite: CI and the README's test command. Sets up
#                                 (venv, package, test tools, chromium), then ruff check, ruff
#                                 format --check, mypy (scripts/typecheck.sh) and every test,
#                                 browser tests included, in parallel (pytest-xdist).
#   bash scripts/test.sh --fast   The developer loop, about a minute: ruff check, then the unit
#                                 tiers (not browser, server, subprocess or slow), in parallel.
#                                 No set-up (run `bash scripts/setup.sh test` once, and again
#                                 after a dependency changes), no format check and no mypy (the
#                                 full suite runs both).
#
# Extra arguments go to pytest, e.g. `bash scripts/test.sh --fast -k conversions`; `-n 0` runs
# in one process. ATTITUDE_TEST_WORKERS sets the number of workers (default: the cores, <= 4).
set -euo pipefail
cd "$(dirname "$0")/.."

fast=0
if [ "${1:-}" = "--fast" ]; then
  fast=1
  shift
fi

cores=$(python3 -c 'import os; print(len(os.sched_getaffinity(0)))' 2>/dev/null || echo 2)
workers="${ATTITUDE_TEST_WORKERS:-$((cores < 4 ? cores : 4))}"
# Tests sharing a module-scoped server or Chromium stay in one worker (tests/conftest.py
# groups them by file); the others are spread one by one.
parallel=(-n "$workers" --dist loadgroup)

if [ "$fast" = 1 ]; then
  if ! .venv/bin/python -c 'import xdist' 2>/dev/null; then
    bash scripts/setup.sh test
  fi
  .venv/bin/ruff check .
  exec .venv/bin/python -m pytest "${parallel[@]}" -q \
    -m "not browser and not server and not subprocess and not slow" "$@"
fi

bash scripts/setup.sh test
.venv/bin/ruff check .
.venv/bin/ruff format --check .
bash scripts/typecheck.sh
exec .venv/bin/python -m pytest "${parallel[@]}" "$@"
