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

"""The layering rule: the core (model, plant, control, io, interfaces) never imports rclpy."""

import os
import pkgutil
import subprocess
import sys

import hasel_ssm_ros
import pytest

CORE = ['model', 'plant', 'control', 'io']


def _core_modules():
    root = os.path.dirname(hasel_ssm_ros.__file__)
    names = ['hasel_ssm_ros.interfaces']
    for pkg in CORE:
        names.append(f'hasel_ssm_ros.{pkg}')
        for info in pkgutil.iter_modules([os.path.join(root, pkg)]):
            names.append(f'hasel_ssm_ros.{pkg}.{info.name}')
    return names


@pytest.mark.parametrize('module', _core_modules())
def test_core_module_imports_without_rclpy(module):
    # rclpy made unimportable: any import of it from the core fails loudly
    code = ("import sys; sys.modules['rclpy'] = None; import importlib; "
            f"importlib.import_module('{module}'); "
            "sys.exit(1 if any(m.startswith('rclpy') and sys.modules[m] is not None "
            'for m in sys.modules) else 0)')
    proc = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
