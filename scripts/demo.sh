#!/usr/bin/env bash
# Set up (scripts/setup.sh), then run the cage-planner command line tool:
#   scripts/demo.sh                 # cage-planner demo
#   scripts/demo.sh solve ...       # cage-planner solve ...
# File arguments are taken relative to the current directory.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

bash "$ROOT/scripts/setup.sh"

export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 100 + 1 ))}"
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE

if (( $# == 0 )); then
    exec "$ROOT/.venv/bin/cage-planner" demo
fi
exec "$ROOT/.venv/bin/cage-planner" "$@"
