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

r"""
The commands the README shows still work, and every relative link of the docs resolves.

The README's shell commands are the lines of its fenced ``bash`` blocks (a trailing ``\``
joins lines, ``&&`` separates commands, ``#`` starts a comment).  Each command is checked by
its first word:

* ``make T``: ``T`` is a target of the Makefile;
* ``.venv/bin/python -m M ...``: ``M`` is a module of the package; if it has an argparse
  command line, ``M --help`` exits 0 and names every ``--option`` the README passes; a
  command with ``--quick`` is run for real (``--out`` into a temporary folder) and must exit 0;
* ``ros2 run hasel_ssm_ros S ...``: ``S`` is a console script of ``setup.py``, checked as its
  module above but not run (``--help`` only); ``--params-file`` files exist in the package;
* ``ros2 launch hasel_ssm_ros F ...``: ``launch/F`` exists and declares every ``name:=``
  argument passed;
* the set-up commands of a ROS install (``mkdir``, ``cd``, ``git``, ``rosdep``, ``pip``,
  ``colcon``, ``source``, ``export``) are not checked; any other first word fails the test,
  so a new kind of command needs a rule here.

The Makefile's ``run`` and ``test`` recipes, with ``$(VPY)`` read as ``.venv/bin/python``,
must appear verbatim in the README (what it says the two commands run).  Every relative link
and image in ``README.md`` and ``doc/*.md`` must point to a file that exists and, for a
``#anchor`` into a Markdown file, to one of its headings (GitHub's anchor rule).
"""

import ast
import glob
import importlib.util
import os
import re
import shlex
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(ROOT, 'README.md')
PACKAGE = 'hasel_ssm_ros'
SETUP_COMMANDS = {'mkdir', 'cd', 'git', 'rosdep', 'pip', 'colcon', 'source', 'export'}
SHARE_PREFIX = '$(ros2 pkg prefix hasel_ssm_ros)/share/hasel_ssm_ros/'
RUN_TIMEOUT_S = 240


def _read(path):
    with open(path, encoding='utf-8') as f:
        return f.read()


def readme_commands():
    """Return the commands of the README's fenced bash blocks, as token lists."""
    blocks = re.findall(r'^```bash\n(.*?)^```', _read(README), re.S | re.M)
    commands = []
    for block in blocks:
        text = block.replace('\\\n', ' ')
        for line in text.splitlines():
            tokens = shlex.split(line, comments=True)
            while tokens:
                cut = tokens.index('&&') if '&&' in tokens else len(tokens)
                if tokens[:cut]:
                    commands.append(tokens[:cut])
                tokens = tokens[cut + 1:]
    return commands


def console_scripts():
    """Return ``{script: module}`` from the CONSOLE_SCRIPTS literal of setup.py."""
    tree = ast.parse(_read(os.path.join(ROOT, 'setup.py')))
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == 'CONSOLE_SCRIPTS' for t in node.targets):
            entries = ast.literal_eval(node.value)
            return {e.split('=')[0].strip(): e.split('=')[1].split(':')[0].strip()
                    for e in entries}
    raise AssertionError('setup.py has no CONSOLE_SCRIPTS list')


def make_targets():
    """Return the targets the Makefile defines."""
    return set(re.findall(r'^([A-Za-z0-9_.-]+):', _read(os.path.join(ROOT, 'Makefile')),
                          re.M))


def make_recipe(target):
    """Return the recipe lines of ``target`` with ``$(VPY)`` read as ``.venv/bin/python``."""
    found = re.search(rf'^{re.escape(target)}:.*\n((?:\t.*\n)+)',
                      _read(os.path.join(ROOT, 'Makefile')), re.M)
    assert found, f'Makefile has no recipe for {target}'
    return [line.strip().replace('$(VPY)', '.venv/bin/python')
            for line in found.group(1).splitlines()]


def _module_file(module):
    spec = importlib.util.find_spec(module)
    assert spec is not None and spec.origin, f'no module {module}'
    assert os.path.realpath(spec.origin).startswith(os.path.realpath(ROOT)), \
        f"{module} is not this package's ({spec.origin})"
    return spec.origin


def _check_module_command(module, args):
    """Check ``python -m module args`` as the module docstring says."""
    _module_file(module)
    own = args[:args.index('--ros-args')] if '--ros-args' in args else args
    options = [a.split('=')[0] for a in own if a.startswith('--')]
    if not options:
        return
    helped = subprocess.run([sys.executable, '-m', module, '--help'], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert helped.returncode == 0, f'{module} --help: {helped.stderr[-2000:]}'
    for option in options:
        assert option in helped.stdout, f'{module} has no option {option} (README)'


def _package_file(token):
    if token.startswith(SHARE_PREFIX):
        token = token[len(SHARE_PREFIX):]
    return os.path.join(ROOT, token)


def _check_ros_args(args):
    for i, token in enumerate(args):
        if token == '--params-file':
            path = _package_file(args[i + 1])
            assert '/tmp/' in args[i + 1] or os.path.isfile(path), \
                f'--params-file {args[i + 1]}: no such file in the package'


def _quick_runs():
    """Return the README commands to run for real, as ``(module, args)``."""
    runs = []
    for cmd in readme_commands():
        if cmd[0].endswith('python') and cmd[1] == '-m' and '--quick' in cmd:
            runs.append((cmd[2], cmd[3:]))
    return runs


def test_the_readme_shows_commands():
    commands = readme_commands()
    assert [c for c in commands if c[0] == 'make'], 'the README shows no make command'
    assert _quick_runs(), 'the README shows no --quick command a test can run'


@pytest.mark.parametrize('command', readme_commands(), ids=lambda c: ' '.join(c)[:60])
def test_every_readme_command_names_what_exists(command):
    word = command[0]
    if word == 'make':
        for target in command[1:]:
            assert target in make_targets(), f'make {target}: no such Makefile target'
    elif word.endswith('python') or word.endswith('python3'):
        assert command[1] == '-m', f'{command}: only python -m MODULE is checked'
        _check_module_command(command[2], command[3:])
    elif word == 'ros2':
        assert command[2] == PACKAGE, f'{command}: not this package'
        if command[1] == 'run':
            scripts = console_scripts()
            assert command[3] in scripts, f'ros2 run: no console script {command[3]}'
            _check_module_command(scripts[command[3]], command[4:])
            _check_ros_args(command[4:])
        elif command[1] == 'launch':
            path = os.path.join(ROOT, 'launch', command[3])
            assert os.path.isfile(path), f'ros2 launch: no launch/{command[3]}'
            declared = re.findall(r"DeclareLaunchArgument\('([^']+)'", _read(path))
            for arg in command[4:]:
                assert arg.split(':=')[0] in declared, f'{command[3]}: no argument {arg}'
        else:
            pytest.fail(f'ros2 {command[1]}: no rule for it in this test')
    else:
        assert word in SETUP_COMMANDS, f'{word}: no rule for this command in this test'


@pytest.mark.parametrize('target', ['run', 'test'])
def test_the_readme_says_what_make_runs(target):
    text = _read(README)
    for line in make_recipe(target):
        assert line in text, f'README does not say that make {target} runs: {line}'


@pytest.mark.parametrize('module,args', _quick_runs(),
                         ids=lambda x: x if isinstance(x, str) else ' '.join(x))
def test_the_readme_quick_commands_run(module, args, tmp_path):
    args = list(args)
    if '--out' in args:
        args[args.index('--out') + 1] = str(tmp_path / 'out')
    env = dict(os.environ, MPLBACKEND='Agg')
    proc = subprocess.run([sys.executable, '-m', module] + args, cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip(), f'{module} printed nothing'


def _strip_code(text):
    text = re.sub(r'^```.*?^```', '', text, flags=re.S | re.M)
    return re.sub(r'`[^`\n]*`', '', text)


def _anchors(path):
    """Return the GitHub anchors of the headings of a Markdown file."""
    seen, out = {}, set()
    for line in re.sub(r'^```.*?^```', '', _read(path), flags=re.S | re.M).splitlines():
        found = re.match(r'#{1,6}\s+(.*?)\s*#*\s*$', line)
        if not found:
            continue
        title = re.sub(r'\[([^\]]*)\]\([^)]*\)', r'\1', found.group(1)).replace('`', '')
        slug = re.sub(r'[^\w\- ]', '', title.lower()).replace(' ', '-')
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f'{slug}-{n}')
    return out


def doc_files():
    return [README] + sorted(glob.glob(os.path.join(ROOT, 'doc', '*.md')))


@pytest.mark.parametrize('path', doc_files(), ids=lambda p: os.path.relpath(p, ROOT))
def test_every_relative_link_resolves(path):
    links = re.findall(r'\]\(([^)\s]+)\)', _strip_code(_read(path)))
    bad = []
    for link in links:
        if re.match(r'[a-z]+:', link):
            continue
        target, _, anchor = link.partition('#')
        full = os.path.normpath(os.path.join(os.path.dirname(path), target)) if target \
            else path
        if not os.path.exists(full):
            bad.append(f'{link}: no such file')
        elif anchor and full.endswith('.md') and anchor not in _anchors(full):
            bad.append(f'{link}: no heading with that anchor')
    assert not bad, f'{os.path.relpath(path, ROOT)}: ' + '; '.join(bad)
