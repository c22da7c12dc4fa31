#!/usr/bin/env bash
# Set up and start the app on its built-in default scenario (prints the address to open).
# Extra arguments go to `attitude view`, e.g. `bash scripts/run.sh dzhanibekov --port 8081`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/attitude view "$@"
