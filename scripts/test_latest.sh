#!/usr/bin/env bash
# Test against the newest releases that pyproject.toml allows, in .venv-latest, so that drift
# in a dependency shows before a user meets it. Prints which versions differ from
# constraints.txt, then runs the README's test command in that environment.
#   ./scripts/test_latest.sh [pytest args]      (default: -q -n 2)
set -euo pipefail
cd "$(dirname "$0")/.."
CDPR_DEPS=latest CDPR_VENV=.venv-latest ./scripts/setup.sh
echo "test_latest: versions that differ from constraints.txt (tested -> newest):"
.venv-latest/bin/python scripts/version_drift.py constraints.txt
if [ $# -eq 0 ]; then set -- -q -n 2; fi
# numba's cache beside the sources belongs to the tested numba: compile the newest one's apart
export NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-$PWD/.venv-latest/numba-cache}
.venv-latest/bin/pytest "$@"
