#!/usr/bin/env bash
# Create .venv and install Attitude Lab into it (editable), with the test extras if asked.
#   scripts/setup.sh          # the app
#   scripts/setup.sh test     # the app + test tools, and Debian's chromium for browser tests
#   scripts/setup.sh tools    # only the venv, with pip and the build tools pyproject.toml asks for
# Needs only Python >= 3.11 and, for the browser tests, the system package manager (apt-get).
set -euo pipefail
cd "$(dirname "$0")/.."

PY="${PYTHON:-python3}"
if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
  echo "setup: Python >= 3.11 is required (found: $("$PY" --version 2>&1 || echo none))" >&2
  exit 2
fi

as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }

if [ ! -x .venv/bin/python ]; then
  if ! "$PY" -m venv .venv 2>/dev/null; then
    # Debian/Ubuntu ship venv separately.
    if command -v apt-get >/dev/null; then
      as_root apt-get update -qq
      as_root apt-get install -y -qq python3-venv
      rm -rf .venv
      "$PY" -m venv .venv
    else
      echo "setup: '$PY -m venv' failed; install your system's python venv package" >&2
      exit 2
    fi
  fi
fi

# A fresh venv holds the setuptools its Python bundled (65.5 for 3.11): bring it, with pip, to
# what pyproject.toml declares (the build system's requires, the test extras' setuptools), so the
# environment the tests run in is the one the project declares, wheel build included.
mapfile -t build_tools < <(.venv/bin/python - <<'PY'
import re, tomllib
with open("pyproject.toml", "rb") as fh:
    project = tomllib.load(fh)
wanted = list(project["build-system"]["requires"])
extras = project["project"].get("optional-dependencies", {}).get("test", [])
wanted += [r for r in extras if re.match(r"setuptools\b", r)]
print("\n".join(wanted))
PY
)
.venv/bin/python -m pip install -q --upgrade pip "${build_tools[@]}"
if [ "${1:-}" = "tools" ]; then
  exit 0
elif [ "${1:-}" = "test" ]; then
  .venv/bin/python -m pip install -q -e ".[test]"
  if ! command -v chromium >/dev/null && [ ! -x /usr/bin/chromium ] && [ -z "${ATTITUDE_CHROMIUM:-}" ]; then
    if command -v apt-get >/dev/null; then
      echo "setup: installing Debian's chromium for the browser tests"
      as_root apt-get update -qq
      as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium
    else
      echo "setup: no chromium found and no apt-get; set ATTITUDE_CHROMIUM=/path/to/chromium" >&2
    fi
  fi
else
  .venv/bin/python -m pip install -q -e .
fi
