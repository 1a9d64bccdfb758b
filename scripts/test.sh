#!/usr/bin/env bash
# Quick start, step 2: set up what is missing, then run the test suite (all of it, slow tests
# included; pass -m "not slow" for the fast part). Extra arguments go to pytest.
# The tests run on one pytest-xdist worker per core (-n auto); tests that share a fixture built once
# (a workflow run, a rendered dictionary, the Slurm cluster) run on one worker (--dist loadgroup, the
# groups set in tests/conftest.py). -n 0 runs them in this process, as does -p no:xdist.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh --tests
parallel=(--numprocesses=auto --dist=loadgroup)
prev=
for arg in "$@" ${PYTEST_ADDOPTS:-}; do
  if [ "$arg" = -pno:xdist ] || { [ "$prev" = -p ] && [ "$arg" = no:xdist ]; }; then parallel=(); fi
  prev=$arg
done
exec .venv/bin/python -m pytest "${parallel[@]}" "$@"
