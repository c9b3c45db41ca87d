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

from pathlib import Path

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
    'test/test_caging_sets.py',
]


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    pytest.importorskip(
        'flake8', reason='flake8 is not installed in the venv (ament_flake8 needs it)')
    from ament_flake8.main import main_with_errors
    rc, errors = main_with_errors(argv=[str(ROOT / p) for p in AMENT_STYLE])
    assert rc == 0, f'found {len(errors)} code style errors / warnings:\n' + '\n'.join(
        map(str, errors))


@pytest.mark.linter
def test_pyflakes_everywhere():
    # The whole tree (core, CLI, bench, tests): no unused imports or names, no
    # undefined names, no syntax errors; the package and bench also within 100
    # columns. (The ament style above covers the package, not all tests and
    # benches.)
    pytest.importorskip('flake8', reason='flake8 is not installed in the venv')
    from flake8.api import legacy
    everything = legacy.get_style_guide(select=['F', 'E9'])
    report = everything.check_files([str(ROOT / p) for p in
                                     ('cage_planner', 'bench', 'test', 'conftest.py')])
    assert report.total_errors == 0
    columns = legacy.get_style_guide(select=['E501'], max_line_length=100)
    assert columns.check_files([str(ROOT / 'cage_planner'), str(ROOT / 'bench')]).total_errors == 0
