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

"""ament_flake8 over the package, its tests and setup.py (as `ros2 pkg create` sets it up)."""

import os

from ament_flake8.main import main_with_errors
import pytest

# Relative to the package root; .venv, build/, install/ etc. are never scanned.
LINT_PATHS = ['hasel_ssm_ros', 'test', 'tools', 'setup.py']
PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def ament_config():
    """Return the path of ament_flake8's own ament_flake8.ini (what it uses by default)."""
    import ament_flake8
    return os.path.join(os.path.dirname(ament_flake8.__file__), 'configuration',
                        'ament_flake8.ini')


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8(monkeypatch, tmp_path):
    monkeypatch.chdir(PACKAGE_ROOT)
    # ament's own configuration, in one process: flake8's default forks a worker pool, and a
    # fork of this process (whose earlier tests leave DDS threads running) hung once
    config = tmp_path / 'ament_flake8.ini'
    config.write_text(open(ament_config(), encoding='utf-8').read() + 'jobs = 1\n')
    rc, errors = main_with_errors(argv=['--config', str(config), *LINT_PATHS])
    assert rc == 0, \
        'Found %d code style errors / warnings:\n' % len(errors) + \
        '\n'.join(errors)
