"""Long fuzz run of the core's contract (test/test_fuzz_core.py) with figures.

Draws cases from the test's hypothesis strategies for a number of cases or
seconds and prints cases per second, outcomes by kind (result caged / free,
or the error class and message prefix; ``BREACH`` for a contract breach,
which the CI test would fail on) and the slowest case.

Usage::

    .venv/bin/python bench/fuzz_core.py --seconds 300
    .venv/bin/python bench/fuzz_core.py --cases 2000 --seed 3
    .venv/bin/python bench/fuzz_core.py --seconds 180 --seed 1 --dump out/breaches.pkl

``--dump`` writes every breaching case as JSON (``encode_case`` of
test/test_fuzz_core.py: bit-exact, with its seed, batch and index), the
form of the test's regression cases (test/support/fuzz_regressions.json);
``--replay FILE`` checks such cases again.
"""

from __future__ import annotations

import argparse
from collections import Counter
import importlib.util
from pathlib import Path
import json
import re
import sys
import time
import traceback

from hypothesis import given, HealthCheck, seed, settings

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
# cases per hypothesis run (each run a fresh seed), and message prefix kept per kind
BATCH = 25
PREFIX = 30


def _fuzz_module():
    spec = importlib.util.spec_from_file_location('test_fuzz_core',
                                                  ROOT / 'test' / 'test_fuzz_core.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--cases', type=int, default=1_000_000, help='stop after this many')
    parser.add_argument('--seconds', type=float, default=120.0, help='stop after this long')
    parser.add_argument('--seed', type=int, default=0, help='hypothesis seed')
    parser.add_argument('--dump', type=Path, help='write the breaching cases here (JSON)')
    parser.add_argument('--replay', type=Path, help='check the cases of such a file instead')
    args = parser.parse_args(argv)
    fuzz = _fuzz_module()
    if args.replay is not None:
        return _replay(fuzz, args.replay)
    tally: Counter = Counter()
    slowest = (0.0, None)
    breaches = []
    t0 = time.perf_counter()
    where = {'batch': 0, 'index': 0}

    def one(case):
        nonlocal slowest
        where['index'] += 1
        start = time.perf_counter()
        try:
            label = fuzz.check_case(*case)
        except Exception as exc:   # a breach: record it and go on
            label = f'BREACH {type(exc).__name__}: {str(exc)[:60]}'
            breaches.append((case, traceback.format_exc(), dict(where)))
        seconds = time.perf_counter() - start
        if not label.startswith(('result', 'BREACH')):
            error, message = label.split(': ', 1)
            message = re.sub(r'\[[^\]]*\]', '[..]', message)
            label = f'{error}: {re.sub(r"[-+]?[0-9][0-9.e+-]*", "#", message)[:PREFIX]}'
        tally[label] += 1
        if seconds > slowest[0]:
            slowest = (seconds, (case[0][0], len(case[0][2]), case[2][0], case[3][0], label))

    # batches of fresh seeds, so the run stops on time without a failing example
    batch = 0
    while sum(tally.values()) < args.cases and time.perf_counter() - t0 < args.seconds:
        where.update(batch=batch, index=0)
        run = settings(max_examples=BATCH, deadline=None, database=None,
                       suppress_health_check=list(HealthCheck))(given(fuzz.cases())(one))
        seed(args.seed * 1_000_003 + batch)(run)()
        batch += 1
    elapsed = time.perf_counter() - t0
    total = sum(tally.values())
    print(f'{total} cases in {elapsed:.1f} s: {total / elapsed:.1f} cases/s')
    for label, count in tally.most_common():
        print(f'  {count:6d}  {label}')
    print(f'slowest case: {slowest[0]:.3f} s: mesh {slowest[1][0]} ({slowest[1][1]} faces), '
          f'requests {slowest[1][2]} / {slowest[1][3]} -> {slowest[1][4]}')
    for case, trace, at in breaches[:3]:
        print('BREACH case:', case[0][0], case[1][0], case[2][0], case[3][0], at)
        print(trace)
    if args.dump is not None:
        args.dump.parent.mkdir(parents=True, exist_ok=True)
        notes = [f"seed {args.seed} batch {at['batch']} case {at['index']}: "
                 + trace.strip().splitlines()[-1][:200] for _, trace, at in breaches]
        args.dump.write_text(json.dumps([fuzz.encode_case(case, note) for (case, _, _), note
                                         in zip(breaches, notes)], indent=1) + '\n')
        print(f'{len(breaches)} breaching cases written to {args.dump}')
    return 1 if breaches else 0


def _replay(fuzz, path) -> int:
    failed = 0
    for data in json.loads(path.read_text()):
        try:
            label = fuzz.check_case(*fuzz.decode_case(data))
        except Exception as exc:   # a breach
            failed += 1
            label = f'BREACH {type(exc).__name__}: {str(exc)[:100]}'
        print(f"{data['note'][:60]} -> {label[:80]}")
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
