#!/usr/bin/env bash
# mypy over the one import namespace. The source folders (propagation/, viewer/, sweeps/) are
# installed as attitude_lab.* by setuptools' package-dir mapping, which mypy cannot follow; a
# tree of symlinks (.typecheck/, git-ignored) shows it the installed layout instead.
set -euo pipefail
cd "$(dirname "$0")/.."
rm -rf .typecheck
mkdir -p .typecheck/attitude_lab
for f in attitude_lab/*; do ln -s "../../$f" ".typecheck/attitude_lab/$(basename "$f")"; done
ln -s ../../propagation .typecheck/attitude_lab/propagation
ln -s ../../sweeps .typecheck/attitude_lab/sweeps
ln -s ../../viewer .typecheck/attitude_lab/viewer
cd .typecheck
exec ../.venv/bin/mypy --config-file ../pyproject.toml -p attitude_lab "$@"
