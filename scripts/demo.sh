#!/usr/bin/env bash
# Set up (idempotent), bring up the simulated cell and run one scripted oracle
# pick-and-place of block-insertion through the cell's topics and services.
#   scripts/demo.sh [--seed N] [--distribution in-distribution|out-of-distribution] [--task NAME]
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$root/scripts/setup.sh"
cd "$root"
# shellcheck disable=SC1091
. ./env.sh
exec python -m mira_bringup.demo "$@"
