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
Copyright / license headers of the package, its tests and setup.py.

With a ROS 2 install this is the ``ros2 pkg create`` test (``ament_copyright``).  The
``ament_copyright`` package is not published as a PyPI wheel, so in the pip venv the same
rule is checked by a small stand-in: every non-empty ``.py`` file starts (after an optional
shebang / coding line and blank lines) with a ``#`` comment block holding a line
``Copyright <year>[-<year>][, <year>...] <holder>`` followed by the Apache-2.0 notice.
"""

import os
import re

import pytest

try:
    from ament_copyright.main import main as ament_copyright_main
except ImportError:  # pip venv: no ament_copyright wheel on PyPI
    ament_copyright_main = None

LINT_PATHS = ['hasel_ssm_ros', 'test', 'setup.py']
PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

APACHE2_NOTICE = (
    'Licensed under the Apache License, Version 2.0 (the "License"); '
    'you may not use this file except in compliance with the License. '
    'You may obtain a copy of the License at '
    'http://www.apache.org/licenses/LICENSE-2.0 '
    'Unless required by applicable law or agreed to in writing, software '
    'distributed under the License is distributed on an "AS IS" BASIS, '
    'WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied. '
    'See the License for the specific language governing permissions and '
    'limitations under the License.'
)
_YEARS = r'\d{4}(?:-\d{4})?(?:,\s*\d{4}(?:-\d{4})?)*'
COPYRIGHT_LINE = re.compile(r'^copyright(?:\s+\(c\))?\s+%s,?\s+\S.*$' % _YEARS, re.IGNORECASE)


def _python_files():
    for path in LINT_PATHS:
        full = os.path.join(PACKAGE_ROOT, path)
        if os.path.isfile(full):
            yield full
            continue
        for dirpath, dirnames, filenames in os.walk(full):
            dirnames[:] = sorted(d for d in dirnames if d[0] not in '._')
            for name in sorted(filenames):
                if name.endswith('.py'):
                    yield os.path.join(dirpath, name)


def _header_problem(text):
    """Return why ``text`` lacks the header, or None if it has it."""
    lines = text.lstrip('\ufeff').splitlines()
    i = 0
    while i < len(lines) and (lines[i].startswith('#!') or (
            lines[i].startswith('#') and ('coding:' in lines[i] or 'coding=' in lines[i]))):
        i += 1
    while i < len(lines) and not lines[i].strip():
        i += 1
    block = []
    while i < len(lines) and lines[i].startswith('#'):
        block.append(lines[i][1:].strip())
        i += 1
    if not block:
        return 'no leading comment block'
    for k, line in enumerate(block):
        if COPYRIGHT_LINE.match(line):
            rest = ' '.join(' '.join(block[k + 1:]).split())
            if APACHE2_NOTICE not in rest:
                return 'copyright line not followed by the Apache-2.0 notice'
            return None
    return 'no "Copyright <year> <holder>" line in the leading comment block'


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright(monkeypatch):
    monkeypatch.chdir(PACKAGE_ROOT)
    if ament_copyright_main is not None:
        rc = ament_copyright_main(argv=LINT_PATHS)
        assert rc == 0, 'Found errors'
        return
    problems = []
    for path in _python_files():
        with open(path, encoding='utf-8') as f:
            text = f.read()
        if not text.strip():
            continue  # ament_copyright does not flag empty files either
        why = _header_problem(text)
        if why:
            problems.append('%s: %s' % (os.path.relpath(path, PACKAGE_ROOT), why))
    assert not problems, 'Missing copyright / license headers:\n' + '\n'.join(problems)


def test_stand_in_header_rule():
    """The stand-in accepts the ament Apache-2.0 header and rejects an SPDX-only one."""
    with open(os.path.join(PACKAGE_ROOT, 'setup.py'), encoding='utf-8') as f:
        assert _header_problem(f.read()) is None
    assert _header_problem('#!/usr/bin/env python3\n\n' + ''.join(
        '# ' + line + '\n' if line else '#\n' for line in [
            'Copyright 2025-2026 Someone Else', '',
            'Licensed under the Apache License, Version 2.0 (the "License");',
            'you may not use this file except in compliance with the License.',
            'You may obtain a copy of the License at', '',
            '    http://www.apache.org/licenses/LICENSE-2.0', '',
            'Unless required by applicable law or agreed to in writing, software',
            'distributed under the License is distributed on an "AS IS" BASIS,',
            'WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.',
            'See the License for the specific language governing permissions and',
            'limitations under the License.'])) is None
    spdx_only = ('# Copyright 2026 hasel_ssm_ros contributors\n'
                 '# SPDX-License-Identifier: Apache-2.0\n"""Doc."""\n')
    assert _header_problem(spdx_only) is not None
    assert _header_problem('"""Doc."""\n') is not None
