"""
The XML files of the project: well-formed, package.xml in format 3.

``ament_xmllint`` (xmllint against the schema named in each package.xml) is
not on PyPI, and the schema cannot be downloaded here, so this checks what
it would without them: every XML file parses, each package.xml names the
format-3 schema, has the format-3 root and required elements, and passes
catkin_pkg's own validation (the parser colcon and rosdep use).
"""

from pathlib import Path
import xml.etree.ElementTree as ET

from catkin_pkg.package import parse_package
import pytest

ROOT = Path(__file__).resolve().parents[1]
SKIP_DIRS = {'.venv', 'build', 'install', 'log', '.git', '.pytest_cache', 'out'}
PACKAGE_XMLS = [ROOT / 'package.xml', ROOT / 'srv_defs' / 'package.xml']
SCHEMA = 'http://download.ros.org/schema/package_format3.xsd'


def _xml_files():
    for path in sorted(ROOT.rglob('*.xml')):
        if not SKIP_DIRS & set(path.relative_to(ROOT).parts):
            yield path


@pytest.mark.linter
@pytest.mark.parametrize('path', list(_xml_files()), ids=lambda p: str(p.relative_to(ROOT)))
def test_xml_is_well_formed(path):
    ET.parse(path)  # raises ParseError with line and column


@pytest.mark.linter
@pytest.mark.parametrize('path', PACKAGE_XMLS, ids=['cage_planner', 'cage_planner_interfaces'])
def test_package_xml_is_format_3(path):
    text = path.read_text(encoding='utf-8')
    assert text.startswith('<?xml version="1.0"?>')
    assert f'<?xml-model href="{SCHEMA}"' in text, 'the format-3 schema is not referenced'
    root = ET.fromstring(text)
    assert root.tag == 'package' and root.get('format') == '3'
    for tag in ('name', 'version', 'description', 'maintainer', 'license'):
        assert (root.findtext(tag) or '').strip(), f'<{tag}> missing or empty'
    assert root.find('export/build_type') is not None, '<export><build_type> missing'
    package = parse_package(str(path))  # validates names, versions, e-mails
    assert package.package_format == 3
