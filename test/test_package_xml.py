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

"""package.xml is a valid format-3 ament_python manifest with the declared dependencies."""

import os
import re
import xml.etree.ElementTree as ET

import pytest

PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

REQUIRED_EXEC_DEPENDS = {
    'rclpy', 'std_msgs', 'sensor_msgs', 'python3-numpy', 'python3-scipy', 'python3-yaml',
}
# exactly what `ros2 pkg create --build-type ament_python` writes
EXPECTED_TEST_DEPENDS = {'ament_copyright', 'ament_flake8', 'ament_pep257', 'python3-pytest'}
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
    # rosbags has no rosdep key: it must not be declared as one
    all_depends = {t for tag in ('depend', 'exec_depend', 'build_depend', 'test_depend')
                   for t in _texts(manifest, tag)}
    assert not any('rosbags' in d for d in all_depends)
