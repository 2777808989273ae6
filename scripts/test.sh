#!/usr/bin/env bash
# Set up (idempotent) and run the whole test suite: lint, unit tests, graph-in-the-loop tests.
#   scripts/test.sh [pytest args...]
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$root/scripts/setup.sh"
cd "$root"
# shellcheck disable=SC1091
. ./env.sh
# Every test run gets its own DDS domain (tests/conftest.py picks one per run) and stays on localhost.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unset ROS_DOMAIN_ID
echo "[test] ruff"
ruff check .
ruff format --check .
echo "[test] pytest"
python -m pytest "$@"
