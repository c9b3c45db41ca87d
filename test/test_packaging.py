"""Packaging checks: the core stays ROS-free, manifests are valid, entry points exist."""
import importlib.metadata
import subprocess
import sys
import textwrap
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_XML = ROOT / 'package.xml'
INTERFACES_XML = ROOT / 'srv_defs' / 'package.xml'

# Top-level modules whose presence in sys.modules means ROS was imported.
ROS_MODULES = (
    'rclpy', 'rosidl_runtime_py', 'rosidl_parser', 'std_msgs', 'geometry_msgs',
    'shape_msgs', 'visualization_msgs', 'builtin_interfaces',
    'cage_planner_interfaces',
)


def _run_python(code):
    """Run ``code`` in a fresh interpreter of this venv, from the repo root."""
    return subprocess.run(
        [sys.executable, '-c', textwrap.dedent(code)],
        cwd=ROOT, capture_output=True, text=True, timeout=120)


# --- (a) the core never imports ROS ---------------------------------------

def test_core_import_does_not_load_rclpy():
    proc = _run_python(f"""
        import sys
        import cage_planner.core
        ros = sorted(m for m in sys.modules
                     if m.split('.')[0] in {ROS_MODULES!r})
        print(repr(ros))
        """)
    assert proc.returncode == 0, proc.stderr
    loaded = proc.stdout.strip().splitlines()[-1]
    assert loaded == '[]', f'import cage_planner.core loaded ROS modules: {loaded}'


def test_every_module_below_the_ros_layer_is_ros_free():
    # DESIGN.md section 7: no ROS import anywhere in the core, not only in
    # its __init__; docs/architecture.md: nor in the objects and application
    # layers (the CLI's demo imports the ROS layer inside its command only).
    # Import every submodule and look again.
    proc = _run_python(f"""
        import importlib
        import pkgutil
        import sys
        import cage_planner.app as app
        import cage_planner.core as core
        import cage_planner.objects as objects
        names = [m.name for package in (core, objects, app)
                 for m in pkgutil.walk_packages(package.__path__, package.__name__ + '.')]
        for name in names:
            importlib.import_module(name)
        ros = sorted(m for m in sys.modules
                     if m.split('.')[0] in {ROS_MODULES!r})
        print(len(names), repr(ros))
        """)
    assert proc.returncode == 0, proc.stderr
    count, loaded = proc.stdout.strip().splitlines()[-1].split(' ', 1)
    assert loaded == '[]', (
        f'importing {count} modules of core, objects and app loaded ROS modules: {loaded}')


# --- (c) package.xml parses with catkin_pkg and lists the dependencies ----

def test_package_xml_parses_and_lists_dependencies():
    from catkin_pkg.package import parse_package

    pkg = parse_package(str(PACKAGE_XML))  # validates as well
    assert pkg.name == 'cage_planner'
    assert pkg.package_format == 3
    assert pkg.get_build_type() == 'ament_python'
    assert pkg.licenses == ['Apache-2.0']
    assert all(m.email and '@' in m.email for m in pkg.maintainers)
    exec_depends = {d.name for d in pkg.exec_depends}
    assert exec_depends >= {
        'rclpy', 'std_msgs', 'geometry_msgs', 'shape_msgs', 'visualization_msgs',
        'cage_planner_interfaces', 'python3-numpy', 'python3-trimesh',
        'python3-scipy', 'python3-matplotlib'}
    test_depends = {d.name for d in pkg.test_depends}
    assert test_depends >= {'python3-pytest', 'ament_flake8', 'ament_pep257', 'ament_xmllint'}


def test_interfaces_package_xml_parses_and_is_an_interface_package():
    from catkin_pkg.package import parse_package

    pkg = parse_package(str(INTERFACES_XML))
    assert pkg.name == 'cage_planner_interfaces'
    assert pkg.package_format == 3
    assert pkg.get_build_type() == 'ament_cmake'
    assert pkg.licenses == ['Apache-2.0']
    assert {d.name for d in pkg.buildtool_depends} >= {
        'ament_cmake', 'rosidl_default_generators'}
    assert {d.name for d in pkg.build_depends} >= {'std_msgs', 'geometry_msgs', 'shape_msgs'}
    assert {d.name for d in pkg.exec_depends} >= {'std_msgs', 'geometry_msgs', 'shape_msgs'}
    assert [g.name for g in pkg.member_of_groups] == ['rosidl_interface_packages']


# --- (d) both package.xml files are well-formed ---------------------------

@pytest.mark.parametrize('path', [PACKAGE_XML, INTERFACES_XML], ids=['cage_planner', 'interfaces'])
def test_package_xml_is_well_formed(path):
    root = ET.parse(path).getroot()  # raises ParseError when not well-formed
    assert root.tag == 'package'
    assert root.get('format') == '3'
    for tag in ('name', 'version', 'description', 'maintainer', 'license'):
        element = root.find(tag)
        assert element is not None and (element.text or '').strip(), f'<{tag}> missing or empty'


# --- installation and configuration ---------------------------------------

def test_console_scripts_are_registered():
    scripts = {ep.name: ep.value
               for ep in importlib.metadata.entry_points(group='console_scripts')
               if ep.name in ('cage-planner', 'cage_planner_node')}
    assert scripts == {
        'cage-planner': 'cage_planner.app.cli:main',
        'cage_planner_node': 'cage_planner.ros.node:main'}
    assert (Path(sys.prefix) / 'bin' / 'cage-planner').exists()


def test_parameter_file_declares_the_node_parameters():
    with open(ROOT / 'config' / 'cage_planner.yaml') as f:
        params = yaml.safe_load(f)['cage_planner']['ros__parameters']
    assert params == {
        'surface_tolerance': 1.0e-6, 'cache_size': 16, 'time_limit': 30.0,
        'marker_scale': 0.01, 'qos_depth': 10, 'default_frame': 'world',
        'all_tunnels': False, 'worker_processes': 2, 'min_cage_depth': 0.0}
    assert all(isinstance(params[k], float)
               for k in ('surface_tolerance', 'time_limit', 'marker_scale', 'min_cage_depth'))
    assert all(isinstance(params[k], int)
               for k in ('cache_size', 'qos_depth', 'worker_processes'))
