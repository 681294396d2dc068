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
`colcon build` of a workspace holding this package installs everything both packages declare.

A copy of the repository (without .venv, .git, results and build artefacts) is put in
``<tmp>/src/hasel_ssm_ros`` and built, from ``<tmp>``, with the README's own ``colcon build``
line (its real-Jazzy route, which names both packages with ``--base-paths``: the root
``hasel_ssm_ros`` and the rosidl package ``hasel_ssm_interfaces`` in ``msg_defs/``), run by the
colcon of the running interpreter, once as it is and once with ``--symlink-install`` added.
As the README says for the wheels, ``AMENT_PREFIX_PATH`` names the venv (where ament_cmake
is).  After sourcing the install, a message of the built interfaces package imports from the
install and round-trips through rclpy's CDR serialization.
"""

import ast
import glob
import os
import re
import shlex
import shutil
import subprocess
import sys

import pytest

PACKAGE = 'hasel_ssm_ros'
INTERFACES = 'hasel_ssm_interfaces'
PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# never copied into the workspace (top level of the package only)
TOP_LEVEL_SKIP = {'.venv', '.git', 'results', 'build', 'install', 'log'}
# never copied at any depth
ANY_LEVEL_SKIP = shutil.ignore_patterns(
    '__pycache__', '*.pyc', '*.egg-info', '.pytest_cache', '.hypothesis', '.ruff_cache',
    '.mypy_cache')


def declared_console_scripts():
    """Return the CONSOLE_SCRIPTS literal of setup.py (the single list of scripts)."""
    with open(os.path.join(PACKAGE_ROOT, 'setup.py'), encoding='utf-8') as f:
        tree = ast.parse(f.read())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == 'CONSOLE_SCRIPTS' for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError('setup.py has no CONSOLE_SCRIPTS = [...] assignment')


def script_names():
    return [entry.split('=', 1)[0].strip() for entry in declared_console_scripts()]


def _ignore(directory, names):
    skipped = set(ANY_LEVEL_SKIP(directory, names))
    if os.path.samefile(directory, PACKAGE_ROOT):
        skipped |= TOP_LEVEL_SKIP & set(names)
    return skipped


def readme_colcon_build():
    """Return the arguments after ``colcon`` of the README's ``colcon build`` command."""
    with open(os.path.join(PACKAGE_ROOT, 'README.md'), encoding='utf-8') as f:
        text = f.read()
    found = []
    for block in re.findall(r'^```bash\n(.*?)^```', text, re.S | re.M):
        for line in block.splitlines():
            for part in line.split('&&'):
                if not part.strip().startswith('colcon build'):
                    continue
                words = shlex.split(part, comments=True)
                if words[:2] == ['colcon', 'build']:
                    found.append(words[1:])
    assert len(found) == 1, f'the README shows {len(found)} colcon build commands: {found}'
    return found[0]


def test_the_readme_builds_both_packages():
    """The README's colcon line names the root package and msg_defs/ as base paths."""
    args = readme_colcon_build()
    assert '--base-paths' in args, args
    paths = args[args.index('--base-paths') + 1:]
    paths = paths[:next((i for i, a in enumerate(paths) if a.startswith('-')), len(paths))]
    assert sorted(paths) == ['src/hasel_ssm_ros', 'src/hasel_ssm_ros/msg_defs'], paths


def _colcon_command():
    colcon = os.path.join(os.path.dirname(sys.executable), 'colcon')
    if os.access(colcon, os.X_OK):
        return [colcon]
    # colcon_core has no __main__; call its entry point with this interpreter
    return [sys.executable, '-c', 'import sys; from colcon_core.command import main; '
                                  'sys.exit(main())']


def test_console_scripts_come_from_the_single_list():
    """setup() takes its console_scripts from CONSOLE_SCRIPTS, nothing else."""
    with open(os.path.join(PACKAGE_ROOT, 'setup.py'), encoding='utf-8') as f:
        tree = ast.parse(f.read())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
             and getattr(n.func, 'id', None) == 'setup']
    assert len(calls) == 1
    entry_points = next(k.value for k in calls[0].keywords if k.arg == 'entry_points')
    assert isinstance(entry_points, ast.Dict)
    values = {ast.literal_eval(k): v for k, v in zip(entry_points.keys, entry_points.values)}
    assert isinstance(values['console_scripts'], ast.Name)
    assert values['console_scripts'].id == 'CONSOLE_SCRIPTS'
    names = script_names()
    assert names and len(names) == len(set(names))
    for entry in declared_console_scripts():
        name, target = (s.strip() for s in entry.split('=', 1))
        module, _, func = target.partition(':')
        assert name and module.startswith(PACKAGE + '.') and func, entry


@pytest.mark.colcon
@pytest.mark.parametrize('symlink_install', [False, True], ids=['install', 'symlink-install'])
def test_colcon_build_installs_everything(tmp_path, symlink_install):
    src = tmp_path / 'src' / PACKAGE
    shutil.copytree(PACKAGE_ROOT, src, ignore=_ignore, symlinks=True)
    install_base = tmp_path / 'install'  # colcon's default, relative to the workspace

    # the README's command, with only the console output options of this test added
    cmd = _colcon_command() + readme_colcon_build() + [
        '--executor', 'sequential',
        '--event-handlers', 'console_direct+', 'desktop_notification-',
    ]
    env = os.environ.copy()  # the ROS wheels' bootstrapper needs the whole environment
    env['COLCON_HOME'] = str(tmp_path / 'colcon_home')  # ignore a user's ~/.colcon defaults
    env.pop('COLCON_DEFAULTS_FILE', None)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(  # the README's wheel route: ament_cmake there
        p for p in (sys.prefix, env.get('AMENT_PREFIX_PATH', '')) if p)
    proc = subprocess.run(cmd, cwd=str(tmp_path), env=env, stdin=subprocess.DEVNULL,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          timeout=900)
    output = 'command: %s\n--- stdout ---\n%s\n--- stderr ---\n%s' % (
        ' '.join(cmd), proc.stdout, proc.stderr)
    assert proc.returncode == 0, output
    assert "doesn't explicitly install" not in output, output  # colcon-ros fallbacks
    assert 'Summary: 2 packages finished' in proc.stdout, output

    prefix = install_base / PACKAGE
    for name in script_names():
        script = prefix / 'lib' / PACKAGE / name
        assert script.is_file(), '%s not installed\n%s' % (script, output)
        assert os.access(script, os.X_OK), '%s not executable' % script
        assert script.read_text(encoding='utf-8').startswith('#!'), script

    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    share = prefix / 'share' / PACKAGE
    assert (share / 'package.xml').is_file()
    for pattern, subdir in (('config/*.yaml', 'config'), ('config/sros2/*.xml', 'config/sros2'),
                            ('msg_defs/msg/*.msg', 'msg_defs/msg'),
                            ('launch/*.launch.py', 'launch')):
        for source in sorted(glob.glob(os.path.join(PACKAGE_ROOT, pattern))):
            installed = share / subdir / os.path.basename(source)
            assert installed.is_file(), '%s not installed\n%s' % (installed, output)

    # after sourcing the install space, the package and its share directory are found there
    interfaces_share = install_base / INTERFACES / 'share' / INTERFACES
    assert (interfaces_share / 'package.xml').is_file(), output
    for source in sorted(glob.glob(os.path.join(PACKAGE_ROOT, 'msg_defs', 'msg', '*.msg'))):
        name = os.path.splitext(os.path.basename(source))[0]
        assert (interfaces_share / 'msg' / (name + '.msg')).is_file(), name
        assert (interfaces_share / 'msg' / (name + '.json')).is_file(), name  # type description

    # after sourcing the install space, the packages and the share directory are found there,
    # and a message of the interfaces package round-trips through CDR
    probe_code = (
        'import hasel_ssm_ros, hasel_ssm_interfaces.msg as m; '
        'from ament_index_python.packages import get_package_share_directory; '
        'from rclpy.serialization import deserialize_message, serialize_message; '
        "c = m.MuscleCommand(name=['elbow_right', 'elbow_left'], voltage_v=[2500.0, 0.0], "
        'clutch_engaged=[True, False], ramp_gain=[0.5, 0.0]); '
        'c.header.stamp.sec = 7; '
        'back = deserialize_message(serialize_message(c), m.MuscleCommand); '
        'assert back == c and back.header.stamp.sec == 7, back; '
        'assert list(back.clutch_engaged) == [True, False], back; '
        'print(m.__file__); '
        'print(hasel_ssm_ros.__file__); '
        'print(get_package_share_directory(%r))' % PACKAGE)
    probe = subprocess.run(
        ['bash', '-c', 'source "$1/local_setup.bash" && exec "$2" -c "$3"', 'probe',
         str(install_base), sys.executable, probe_code],
        cwd=str(tmp_path), env=env, stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, timeout=120)
    assert probe.returncode == 0, probe.stdout + probe.stderr
    msg_file, module_file, share_dir = probe.stdout.strip().splitlines()[-3:]
    tmp_root = os.path.realpath(str(tmp_path)) + os.sep
    assert os.path.realpath(module_file).startswith(tmp_root), module_file
    assert os.path.realpath(msg_file).startswith(tmp_root), msg_file
    assert os.path.realpath(share_dir) == os.path.realpath(str(share)), share_dir
