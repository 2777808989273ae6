#!/usr/bin/env bash
# Set up (idempotent) and run the whole test suite: lint, unit tests, graph-in-the-loop tests.
#   scripts/test.sh [pytest args...]
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$root/scripts/setup.sh"
cd "$root"
# The console's browser tests drive Debian's Chromium (Playwright cannot download browsers here);
# CI runs as root on Debian. Elsewhere the tests fail, naming what is missing.
if [ ! -x /usr/lib/chromium/chromium ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  echo "[test] installing Debian's chromium for the browser tests"
  apt-get update -qq && apt-get install -y -qq --no-install-recommends chromium fonts-liberation >/dev/null
fi
# shellcheck disable=SC1091
. ./env.sh
# Every test run gets its own DDS domain (the root conftest.py picks one per run) and stays on localhost.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unset ROS_DOMAIN_ID
echo "[test] ruff"
ruff check .
ruff format --check .
echo "[test] pytest"
python -m pytest "$@"
