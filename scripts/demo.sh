#!/usr/bin/env bash
# Set up (idempotent), bring up the whole simulated cell and run one kit cycle (kit_once) of
# block-insertion with the shipped checkpoint: capture, NeRF fit, pick, place, execute.
#   scripts/demo.sh [--seed N] [--distribution in-distribution|out-of-distribution] [--task NAME]
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
"$root/scripts/setup.sh"
cd "$root"
# shellcheck disable=SC1091
. ./env.sh
exec python -m mira_bringup.demo "$@"
