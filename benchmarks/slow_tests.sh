#!/usr/bin/env bash
# Runs the tests marked `slow`, which the default suite leaves out (pyproject.toml's addopts:
# -m 'not slow'): the kill-and-rerun fault injection of every resumable command, the demo run
# from the wheel alone, and the wheel installed with its dependencies into an empty environment. Prints the tests it runs, the
# pytest command, and a summary of each test's outcome (with the reason of each skip).
#
#   benchmarks/slow_tests.sh                 # every slow test
#   benchmarks/slow_tests.sh -k wheel -x     # further arguments go to pytest
#
# Works from any folder: it runs in the repository root, with .venv/bin/python (or $PYTHON).
set -euo pipefail

cd "$(dirname "${BASH_SOURCE[0]}")/.."
python=${PYTHON:-.venv/bin/python}
pytest=("$python" -m pytest -m slow)

echo "slow_tests.sh: the tests marked slow, in $(pwd):"
"${pytest[@]}" --collect-only -q "$@" | sed -n 's/^\(tests\/.*::.*\)/  \1/p' || true

echo "slow_tests.sh: running ${pytest[*]} -rfEsxXp $*"
status=0
"${pytest[@]}" -rfEsxXp "$@" || status=$?

if [[ $status -eq 0 ]]; then
    echo "slow_tests.sh: every slow test passed or was skipped (see the summary above)"
else
    echo "slow_tests.sh: pytest exited with status $status (see the summary above)" >&2
fi
exit "$status"
