#!/usr/bin/env bash
# Set up (scripts/setup.sh, quick when nothing changed), then run the tests:
#   scripts/test.sh                      # every test under test/
#   scripts/test.sh -k squeeze -x        # extra pytest options, still on test/
#   scripts/test.sh test/test_node.py
# Paths may be given relative to the current directory or to the repo root.
# ROS discovery stays on loopback; ROS_DOMAIN_ID defaults to one derived from
# this script's PID (1..100), so parallel runs do not hear each other.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

bash "$ROOT/scripts/setup.sh"

# Path arguments (a file or directory, optionally with a ::node id) found
# relative to the caller's directory become absolute; others are taken
# relative to the repo root.  Without any path, pytest runs on test/.
args=()
has_path=0
for a in "$@"; do
    p="${a%%::*}"
    if [[ "$a" != -* && -e "$p" ]]; then
        a="$(cd "$(dirname "$p")" && pwd)/$(basename "$p")${a#"$p"}"
        has_path=1
    elif [[ "$a" != -* && -e "$ROOT/$p" ]]; then
        has_path=1
    fi
    args+=("$a")
done

cd "$ROOT"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 100 + 1 ))}"
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE

if (( has_path )); then
    exec .venv/bin/python -m pytest -q "${args[@]}"
else
    exec .venv/bin/python -m pytest -q test "${args[@]}"
fi
