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
The layering rules: the core never imports rclpy, imports point down, no cycles.

The core is limits, interfaces, model, plant, control, io, device and training.
"""

import ast
import os
import pkgutil
import subprocess
import sys

import hasel_ssm_ros
import pytest

CORE = ['model', 'plant', 'control', 'io', 'device']


def _core_modules():
    root = os.path.dirname(hasel_ssm_ros.__file__)
    names = ['hasel_ssm_ros.interfaces', 'hasel_ssm_ros.limits', 'hasel_ssm_ros.training']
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


#: The layers, lowest first: a module imports only from its own layer and the ones below.
LAYERS = [
    {'limits'},
    {'interfaces', 'model', 'plant'},
    {'io', 'control', 'device'},
    {'training'},
    {'nodes'},
    {'bringup'},
    {'bench'},
]


def _package_imports():
    """Map every module of the package to the package modules it imports (anywhere in it)."""
    root = os.path.dirname(hasel_ssm_ros.__file__)
    known = {}
    for dirpath, _, files in os.walk(root):
        for name in files:
            if name.endswith('.py'):
                path = os.path.join(dirpath, name)
                rel = os.path.relpath(path, os.path.dirname(root))[:-3].replace(os.sep, '.')
                known[rel[:-len('.__init__')] if rel.endswith('.__init__') else rel] = path
    imports = {}
    for module, path in known.items():
        with open(path, encoding='utf-8') as f:
            tree = ast.parse(f.read(), path)
        found = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                assert node.level == 0, f'{module}: relative import (use absolute imports)'
                found.add(node.module)
                found.update(f'{node.module}.{a.name}' for a in node.names)
        imports[module] = {m for m in found if m in known and m != module}
    return imports


def _layer(module):
    parts = module.split('.')
    unit = parts[1] if len(parts) > 1 else None
    for level, units in enumerate(LAYERS):
        if unit in units:
            return level
    raise AssertionError(f'{module} belongs to no layer of test_layering.LAYERS')


def test_no_module_imports_from_a_layer_above_its_own():
    upward = [f'{m} -> {d}' for m, deps in _package_imports().items() if m != 'hasel_ssm_ros'
              for d in deps if d != 'hasel_ssm_ros' and _layer(d) > _layer(m)]
    assert not upward, upward


def test_the_package_has_no_import_cycles():
    imports = _package_imports()
    # parents import their submodules' names (control/__init__), so a package's own
    # submodules are not edges back into it
    graph = {m: {d for d in deps if not m.startswith(d + '.') and not d.startswith(m + '.')}
             for m, deps in imports.items()}
    state, cycles = {}, []

    def visit(module, path):
        state[module] = 'open'
        for dep in sorted(graph[module]):
            if state.get(dep) == 'open':
                cycles.append(' -> '.join(path[path.index(dep):] + [dep]))
            elif dep not in state:
                visit(dep, path + [dep])
        state[module] = 'done'

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert not cycles, cycles
