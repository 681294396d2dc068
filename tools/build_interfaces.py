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
Build and install the rosidl package ``msg_defs/`` (hasel_ssm_interfaces) into a venv.

Run by ``make venv`` with the venv's interpreter (``.venv/bin/python tools/build_interfaces.py``)
after the ROS wheels are installed.  Three steps, each idempotent:

1. Rewrite the Python and numpy include paths that the wheels' exported CMake files
   (``share/*/cmake/export_*__rosidl_generator_pyExport.cmake``) hard-code from the wheel
   build machine (``/opt/python/cp311-cp311/...``) to this interpreter's own.
2. Configure, build and install ``msg_defs/`` with CMake, the venv as the install prefix:
   the generated Python package lands in the venv's site-packages, the libraries in
   ``<venv>/lib`` (which the ROS wheels' bootstrapper puts on ``LD_LIBRARY_PATH``), and every
   installed library gets that directory as its RPATH, so ``import hasel_ssm_interfaces.msg``
   works in ``.venv/bin/python`` and every console script without sourcing anything.
3. Check the import in a fresh interpreter.
"""

import argparse
import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import sysconfig

import numpy

HERE = Path(__file__).resolve().parent
SOURCE = HERE.parent / 'msg_defs'
PACKAGE = 'hasel_ssm_interfaces'
PY_INCLUDE = re.compile(r'[^;"]*/include/python3\.[0-9]+')
NUMPY_INCLUDE = re.compile(r'[^;"]*/numpy/(?:_core|core)/include')


def fix_cmake_exports(prefix: Path) -> int:
    """
    Point the wheels' exported Python / numpy include directories at this interpreter's.

    Parameters
    ----------
    prefix : pathlib.Path
        The install prefix of the ROS wheels (the venv).

    Returns
    -------
    int
        Number of files rewritten (0 when all were already right).

    """
    py_include = sysconfig.get_paths()['include']
    np_include = numpy.get_include()
    changed = 0
    for path in sorted(prefix.glob('share/*/cmake/export_*__rosidl_generator_pyExport.cmake')):
        text = path.read_text(encoding='utf-8')
        new = PY_INCLUDE.sub(lambda _: py_include, text)
        new = NUMPY_INCLUDE.sub(lambda _: np_include, new)
        if new != text:
            path.write_text(new, encoding='utf-8')
            changed += 1
    return changed


def build(prefix: Path, build_dir: Path) -> None:
    """
    Configure, build and install ``msg_defs/`` into ``prefix`` (see the module docstring).

    Parameters
    ----------
    prefix : pathlib.Path
        Install prefix (the venv).
    build_dir : pathlib.Path
        CMake build directory (removed first: a clean build every time it runs).

    """
    if build_dir.exists():
        shutil.rmtree(build_dir)
    lib = prefix / 'lib'
    env = os.environ.copy()
    env['AMENT_PREFIX_PATH'] = str(prefix)
    configure = [
        'cmake', '-S', str(SOURCE), '-B', str(build_dir),
        f'-DCMAKE_INSTALL_PREFIX={prefix}',
        f'-DCMAKE_PREFIX_PATH={prefix}',
        f'-DCMAKE_INSTALL_RPATH={lib}',
        '-DCMAKE_BUILD_WITH_INSTALL_RPATH=ON',
        f'-DPython3_EXECUTABLE={sys.executable}',
        f'-DPYTHON_EXECUTABLE={sys.executable}',
        '-DBUILD_TESTING=OFF',
        '-DCMAKE_BUILD_TYPE=Release',
    ]
    for cmd in (configure,
                ['cmake', '--build', str(build_dir), '--parallel', '2'],
                ['cmake', '--install', str(build_dir)]):
        print('+', ' '.join(cmd), flush=True)
        subprocess.run(cmd, check=True, env=env, stdin=subprocess.DEVNULL)


def check_import() -> None:
    """Import the messages and round-trip one through CDR in a fresh interpreter."""
    code = ('from rclpy.serialization import deserialize_message, serialize_message; '
            f'from {PACKAGE}.msg import MuscleCommand; '
            "m = MuscleCommand(name=['a'], voltage_v=[1.5]); "
            'assert deserialize_message(serialize_message(m), MuscleCommand) == m')
    subprocess.run([sys.executable, '-c', code], check=True, stdin=subprocess.DEVNULL)


def main(argv=None) -> int:
    """Run the three steps; ``--prefix`` defaults to this interpreter's ``sys.prefix``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--prefix', default=sys.prefix, type=Path)
    parser.add_argument('--build-dir', type=Path, default=None,
                        help='CMake build directory (default <prefix>/build/' + PACKAGE + ')')
    args = parser.parse_args(argv)
    prefix = args.prefix.resolve()
    build_dir = args.build_dir or prefix / 'build' / PACKAGE
    changed = fix_cmake_exports(prefix)
    print(f'{changed} exported CMake file(s) pointed at {sysconfig.get_paths()["include"]}')
    build(prefix, build_dir)
    check_import()
    print(f'{PACKAGE} installed into {prefix}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
