"""
flake8 with the ROS 2 (ament_flake8) configuration, on the whole package.

The package (the ROS layer: node, conversions, markers, parameters, demo,
compute pool; the caging core, every module of cage_planner/core; the CLI
and the package __init__), the ROS layer's tests, the latency bench and the
docs example follow the ament style: single quotes, Google import order,
99 columns, docstrings with the summary on the second line.

ament_flake8 imports flake8, which the ros-jazzy-ament-flake8 wheel does not
require: without flake8 (and its plugins flake8-quotes, flake8-import-order,
flake8-docstrings, flake8-builtins, flake8-comprehensions) in the venv this
test is skipped, saying so.
"""

import json
from pathlib import Path
import subprocess
import sys
import textwrap

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Files and directories in the ament style (a directory: every .py file in it).
AMENT_STYLE = [
    'cage_planner/__init__.py', 'cage_planner/app/cli.py', 'cage_planner/app/report.py',
    'cage_planner/core',
    'cage_planner/ros/node.py', 'cage_planner/ros/conversions.py', 'cage_planner/ros/markers.py',
    'cage_planner/ros/parameters.py', 'cage_planner/ros/demo.py',
    'cage_planner/app/compute_pool.py', 'cage_planner/app/batch.py', 'test/test_batch.py',
    'docs/examples/client_example.py', 'bench/bench_node_latency.py',
    'test/test_node.py', 'test/test_compute_pool.py', 'test/test_conversions.py',
    'test/test_markers.py', 'test/test_cli_objects.py', 'cage_planner/app/loading.py',
    'test/test_node_faults.py', 'bench/node_faults.py',
    'test/test_flake8.py', 'test/test_pep257.py', 'test/test_xmllint.py',
    'test/test_action.py', 'test/test_escape_path.py', 'test/support/node_harness.py',
    'cage_planner/app/plotting.py',
    'test/test_caging_sets.py',
]


def _in_fresh_process(code):
    """
    Run linter ``code`` in a new interpreter; return the JSON pair it prints last.

    flake8 checks files in a multiprocessing pool that forks; forked from this
    test process, which by now holds threads of other tests (ROS executors,
    dask, tqdm), a child can inherit a held lock and the pool hang for good
    (seen: test_flake8 hung after test_batch). A fresh process has no threads.
    """
    proc = subprocess.run([sys.executable, '-c', 'import json\n' + textwrap.dedent(code)],
                          capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    pytest.importorskip(
        'flake8', reason='flake8 is not installed in the venv (ament_flake8 needs it)')
    rc, errors = _in_fresh_process(f"""
        from ament_flake8.main import main_with_errors
        rc, errors = main_with_errors(argv={[str(ROOT / p) for p in AMENT_STYLE]!r})
        print(json.dumps([rc, [str(e) for e in errors]]))
        """)
    assert rc == 0, f'found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)


@pytest.mark.linter
def test_pyflakes_everywhere():
    # The whole tree (core, CLI, bench, tests): no unused imports or names, no
    # undefined names, no syntax errors; the package and bench also within 100
    # columns. (The ament style above covers the package, not all tests and
    # benches.)
    pytest.importorskip('flake8', reason='flake8 is not installed in the venv')
    paths = [str(ROOT / p) for p in ('cage_planner', 'bench', 'test', 'conftest.py')]
    wide = [str(ROOT / 'cage_planner'), str(ROOT / 'bench')]
    flakes, columns = _in_fresh_process(f"""
        from flake8.api import legacy
        flakes = legacy.get_style_guide(select=['F', 'E9']).check_files({paths!r})
        columns = legacy.get_style_guide(select=['E501'], max_line_length=100)
        print(json.dumps([flakes.total_errors, columns.check_files({wide!r}).total_errors]))
        """)
    assert flakes == 0
    assert columns == 0
