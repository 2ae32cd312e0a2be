"""Packaging scaffold checks: package.xml, setup.py, CI entry point, README."""

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

EXEC_DEPENDS = {
    'rclpy', 'geometry_msgs', 'visualization_msgs', 'std_msgs', 'std_srvs',
    'diagnostic_msgs', 'rosgraph_msgs', 'python3-numpy', 'python3-yaml',
    'python3-matplotlib', 'python3-scipy',
}


def _setup_text():
    return (ROOT / 'setup.py').read_text()


def test_package_xml_format3_ament_python():
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == 'corneal_cut_sim'
    assert root.findtext('export/build_type') == 'ament_python'
    exec_deps = {e.text.strip() for e in root.findall('exec_depend')}
    assert EXEC_DEPENDS <= exec_deps, EXEC_DEPENDS - exec_deps
    assert 'python3-pytest' in {e.text.strip() for e in root.findall('test_depend')}


def test_console_script_declared():
    assert re.search(
        r"['\"]corneal-cut-sim\s*=\s*corneal_cut_sim\.cli:main['\"]", _setup_text()
    )


def test_install_requires_have_lower_bounds():
    m = re.search(r'install_requires\s*=\s*\[(.*?)\]', _setup_text(), re.S)
    assert m, 'install_requires not found in setup.py'
    reqs = re.findall(r"['\"]([^'\"]+)['\"]", m.group(1))
    assert reqs
    missing = [r for r in reqs if '>=' not in r]
    assert not missing, missing


def test_ament_resource_marker_exists():
    assert (ROOT / 'resource' / 'corneal_cut_sim').is_file()


def test_ci_runs_make_test():
    assert 'make test' in (ROOT / '.ci' / 'run').read_text()


@pytest.mark.skipif(not (ROOT / 'README.md').exists(), reason='README.md not written yet')
def test_readme_first_commands_are_demo_and_test():
    text = (ROOT / 'README.md').read_text()
    m = re.search(r'^```[^\n]*\n(.*?)^```', text, re.S | re.M)
    assert m, 'no fenced code block in README.md'
    lines = [ln.strip() for ln in m.group(1).splitlines() if ln.strip()]
    assert lines == ['make demo', 'make test'], lines
