# Copyright 2026 hasel_ssm_ros contributors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
package.xml is a valid format-3 ament_python manifest with the declared dependencies.

Every third-party import of the package (``hasel_ssm_ros/`` and ``launch/``: run
dependencies) and of its tests (``test/``: test dependencies) has its rosdep key in
package.xml: the imports are read with ``ast`` (lazy ones inside functions too), the standard
library (``sys.stdlib_module_names``) and the package's own modules left out, and each
import name is mapped to its key by :data:`ROSDEP_KEYS`.
"""

import ast
import os
import re
import sys
import xml.etree.ElementTree as ET

import pytest

PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

REQUIRED_EXEC_DEPENDS = {
    'rclpy', 'std_msgs', 'sensor_msgs', 'trajectory_msgs', 'python3-numpy', 'python3-scipy',
    'python3-yaml', 'python3-matplotlib', 'python3-rosbags-pip',
}
# what `ros2 pkg create --build-type ament_python` writes, and hypothesis (property tests)
EXPECTED_TEST_DEPENDS = {'ament_copyright', 'ament_flake8', 'ament_pep257', 'python3-pytest',
                         'python3-hypothesis'}
URL_TYPES = {'website', 'repository', 'bugtracker'}

ROSDEP_KEYS = {
    # Python distributions: the keys of rosdistro's rosdep/python.yaml
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib', 'rosbags': 'python3-rosbags-pip',
    'ruamel': 'python3-ruamel.yaml',
    'pytest': 'python3-pytest', 'hypothesis': 'python3-hypothesis',
    # ROS packages: the key is the package name
    'rclpy': 'rclpy', 'std_msgs': 'std_msgs', 'sensor_msgs': 'sensor_msgs',
    'trajectory_msgs': 'trajectory_msgs', 'rcl_interfaces': 'rcl_interfaces',
    'builtin_interfaces': 'builtin_interfaces', 'rosgraph_msgs': 'rosgraph_msgs',
    'diagnostic_msgs': 'diagnostic_msgs', 'ament_index_python': 'ament_index_python',
    'launch': 'launch', 'launch_ros': 'launch_ros', 'ament_copyright': 'ament_copyright',
    'ament_flake8': 'ament_flake8', 'ament_pep257': 'ament_pep257', 'std_srvs': 'std_srvs',
    'lifecycle_msgs': 'lifecycle_msgs', 'hasel_ssm_interfaces': 'hasel_ssm_interfaces',
}
"""Import name -> rosdep key of every third-party module the package or its tests import."""
EMAIL = re.compile(r'^[A-Za-z0-9._%+-]+@[A-Za-z0-9-]+(?:\.[A-Za-z0-9-]+)*\.[A-Za-z]{2,}$')


@pytest.fixture(scope='module')
def manifest():
    return ET.parse(os.path.join(PACKAGE_ROOT, 'package.xml')).getroot()


def _texts(root, tag):
    return [(e.text or '').strip() for e in root.findall(tag)]


def test_format_name_version(manifest):
    assert manifest.tag == 'package'
    assert manifest.get('format') == '3'
    assert _texts(manifest, 'name') == ['hasel_ssm_ros']
    assert re.fullmatch(r'\d+\.\d+\.\d+', _texts(manifest, 'version')[0])
    assert _texts(manifest, 'description')[0]
    assert _texts(manifest, 'license') == ['Apache-2.0']


def test_version_matches_setup_py_and_module(manifest):
    version = _texts(manifest, 'version')[0]
    with open(os.path.join(PACKAGE_ROOT, 'setup.py'), encoding='utf-8') as f:
        assert "version='%s'" % version in f.read()
    with open(os.path.join(PACKAGE_ROOT, 'hasel_ssm_ros', '__init__.py'), encoding='utf-8') as f:
        assert "__version__ = '%s'" % version in f.read()


def test_build_type(manifest):
    assert _texts(manifest, 'export/build_type') == ['ament_python']


def test_maintainer(manifest):
    maintainers = manifest.findall('maintainer')
    assert maintainers
    for m in maintainers:
        assert (m.text or '').strip()
        assert EMAIL.match(m.get('email', '')), m.get('email')


def test_dependencies(manifest):
    exec_depends = set(_texts(manifest, 'exec_depend'))
    assert REQUIRED_EXEC_DEPENDS <= exec_depends, REQUIRED_EXEC_DEPENDS - exec_depends
    assert set(_texts(manifest, 'test_depend')) == EXPECTED_TEST_DEPENDS
    # rosbags has the rosdep key python3-rosbags-pip (installed with pip), and no other
    all_depends = {t for tag in ('depend', 'exec_depend', 'build_depend', 'test_depend')
                   for t in _texts(manifest, tag)}
    assert {d for d in all_depends if 'rosbags' in d} == {'python3-rosbags-pip'}


def test_urls(manifest):
    urls = {e.get('type'): (e.text or '').strip() for e in manifest.findall('url')}
    assert set(urls) == URL_TYPES, urls
    assert all(re.fullmatch(r'https://[^\s/]+\.[a-z]+/\S+', u) for u in urls.values()), urls


def _third_party_imports(*roots):
    """Return ``{top-level module: first file importing it}`` of the .py files under roots."""
    found = {}
    for root in roots:
        top = os.path.join(PACKAGE_ROOT, root)
        local = {f[:-3] for f in os.listdir(top) if f.endswith('.py')}  # e.g. conftest
        for folder, _, files in os.walk(top):
            for name in sorted(f for f in files if f.endswith('.py')):
                path = os.path.join(folder, name)
                with open(path, encoding='utf-8') as f:
                    tree = ast.parse(f.read(), path)
                for node in ast.walk(tree):
                    if isinstance(node, ast.Import):
                        modules = [a.name for a in node.names]
                    elif isinstance(node, ast.ImportFrom) and node.level == 0:
                        modules = [node.module]
                    else:
                        continue
                    for module in modules:
                        head = module.split('.')[0]
                        if head in sys.stdlib_module_names or head == 'hasel_ssm_ros' \
                                or head in local:
                            continue
                        found.setdefault(head, os.path.relpath(path, PACKAGE_ROOT))
    return found


def _keys(manifest, *tags):
    return {t for tag in tags for t in _texts(manifest, tag)}


@pytest.mark.parametrize('roots, tags, seen', [
    (('hasel_ssm_ros', 'launch'), ('depend', 'exec_depend'), {'matplotlib', 'launch_ros'}),
    (('test',), ('depend', 'exec_depend', 'test_depend'), {'hypothesis', 'ament_flake8'}),
], ids=['run', 'test'])
def test_every_third_party_import_has_its_rosdep_key(manifest, roots, tags, seen):
    imports = _third_party_imports(*roots)
    assert seen <= set(imports), imports         # the scan sees lazy and launch imports too
    unmapped = {m: f for m, f in imports.items() if m not in ROSDEP_KEYS}
    assert not unmapped, f'add the rosdep key of these imports to ROSDEP_KEYS: {unmapped}'
    declared = _keys(manifest, *tags)
    missing = {ROSDEP_KEYS[m]: f for m, f in imports.items() if ROSDEP_KEYS[m] not in declared}
    assert not missing, f'imported but not in package.xml ({"/".join(tags)}): {missing}'
