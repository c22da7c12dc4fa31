#!/usr/bin/env bash
# Set up (venv, package, test tools, chromium) and run the whole test suite: lint, format, type
# check (mypy, configured in pyproject.toml [tool.mypy]), pytest.
# Extra arguments go to pytest, e.g. `bash scripts/test.sh -k conversions`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh test
.venv/bin/ruff check .
.venv/bin/ruff format --check .
bash scripts/typecheck.sh
exec .venv/bin/python -m pytest "$@"
