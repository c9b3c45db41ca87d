#!/usr/bin/env bash
# Mutation score of one module against the tests that should guard it
# (issue 7: "tests that can fail"). Not part of CI: it takes minutes.
#
#   scripts/mutation.sh cage_planner/core/analysis.py test/test_analysis.py test/test_planner.py
#
# Copies the working tree (tracked and untracked, not ignored) to a temporary
# folder, configures mutmut (requirements-mutation.txt, installed into .venv
# here on first use) to mutate only MODULE, runs it with the given tests, and
# prints the score: killed / (killed + survived + timed out). Surviving
# mutants are listed; `cd <printed folder> && $VENV/bin/mutmut show NAME`
# shows one.
#
# mutmut runs, for each mutant, only the tests that called the mutated
# function in its stats run. A module-scoped fixture is computed in the first
# test that asks for it, so the other tests reading it are not run for that
# function's mutants: a listed survivor may be one such a test would kill.
# Tests meant to guard a module compute their own results.
#
# CAGE_VENV=/path/to/.venv uses that venv (a git worktree sharing the main
# tree's venv) instead of this tree's .venv, and skips scripts/setup.sh; the
# copied tree's own package is still what is tested (the tests run from it).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
(( $# >= 2 )) || { echo "usage: $0 MODULE.py TEST [TEST ...]" >&2; exit 2; }
module="$1"; shift

VENV="${CAGE_VENV:-$ROOT/.venv}"
if [[ -z "${CAGE_VENV:-}" ]]; then
    bash "$ROOT/scripts/setup.sh"
fi
"$VENV/bin/python" -m pip install -q --disable-pip-version-check \
    -r "$ROOT/requirements-mutation.txt"

work="$(mktemp -d /tmp/cage-mutation.XXXXXX)"
cd "$ROOT"
git ls-files -co --exclude-standard -z | xargs -0 cp --parents -t "$work"
cd "$work"
"$VENV/bin/python" - "$module" "$@" << 'EOF'
import glob
import sys

module, tests = sys.argv[1], sys.argv[2:]
others = sorted(p for p in glob.glob('cage_planner/**/*.py', recursive=True) if p != module)
with open('setup.cfg', 'a') as cfg:
    cfg.write('\n[mutmut]\nsource_paths = cage_planner\ndo_not_mutate =\n')
    cfg.write(''.join(f'    {p}\n' for p in others))
    cfg.write('pytest_add_cli_args_test_selection =\n')
    cfg.write(''.join(f'    {t}\n' for t in tests))
    cfg.write('also_copy =\n' + ''.join(f'    {p}\n' for p in (
        'conftest.py', 'docs', 'config', 'bench', 'resource', 'package.xml', 'setup.py')))
EOF
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 100 + 1 ))}"
"$VENV/bin/mutmut" run --max-children "$(nproc)" > mutmut.log 2>&1 || true
"$VENV/bin/mutmut" results --all true > results.txt 2>/dev/null || true
"$VENV/bin/python" - "$module" << 'EOF'
import collections
import sys

counts = collections.Counter()
survivors = []
for line in open('results.txt'):
    if ':' not in line:
        continue
    name, status = (s.strip() for s in line.rsplit(':', 1))
    counts[status] += 1
    if status in ('survived', 'timeout'):
        survivors.append(name)
killed = counts['killed']
total = killed + counts['survived'] + counts['timeout']
score = 100.0 * killed / total if total else float('nan')
print(f'{sys.argv[1]}: {killed} of {total} mutants killed ({score:.1f} %); '
      f'{dict(counts)}')
for name in survivors:
    print(f'  survived: {name}')
EOF
echo "mutants and logs: $work"
