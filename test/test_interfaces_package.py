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
The rosidl package ``hasel_ssm_interfaces`` (``msg_defs/``) as ``make venv`` installs it.

Its messages import in a fresh interpreter with nothing sourced (not even the bootstrapper's
``LD_LIBRARY_PATH``: the interpreter re-execs itself and the libraries carry an RPATH), round
trip through CDR, and travel between two processes over DDS.  The package's sources, its
CMake list and :data:`hasel_ssm_ros.interfaces.MESSAGE_NAMES` name the same messages.
"""

import os
from pathlib import Path
import re
import subprocess
import sys
import time

from hasel_ssm_ros import interfaces as itf
import pytest

ROOT = Path(__file__).resolve().parents[1]
MSG_DIR = ROOT / 'msg_defs' / 'msg'
# no sourcing at all: what a console script started from a plain shell gets
CLEAN_ENV = {k: v for k, v in os.environ.items()
             if k not in ('LD_LIBRARY_PATH', '_ROS_WHEELS_BOOTSTRAP_COMPLETE', 'PYTHONPATH',
                          'AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH')}


def test_sources_cmake_and_interfaces_name_the_same_messages():
    sources = sorted(p.stem for p in MSG_DIR.glob('*.msg'))
    cmake = (ROOT / 'msg_defs' / 'CMakeLists.txt').read_text(encoding='utf-8')
    assert sorted(re.findall(r'"msg/(\w+)\.msg"', cmake)) == sources
    assert sorted(itf.MESSAGE_NAMES) == sources
    assert 'hasel_ssm_interfaces' in (ROOT / 'package.xml').read_text(encoding='utf-8')


def test_every_message_imports_and_round_trips_without_sourcing():
    code = '\n'.join([
        'import importlib, sys',
        'from rclpy.serialization import deserialize_message, serialize_message',
        'mod = importlib.import_module("hasel_ssm_interfaces.msg")',
        'for name in sys.argv[1:]:',
        '    cls = getattr(mod, name)',
        '    msg = cls()',
        '    msg.header.stamp.sec = 12',
        '    back = deserialize_message(serialize_message(msg), cls)',
        '    assert back == msg and back.header.stamp.sec == 12, name',
        'print(mod.__file__)',
    ])
    proc = subprocess.run([sys.executable, '-c', code, *itf.MESSAGE_NAMES], env=CLEAN_ENV,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    where = os.path.realpath(proc.stdout.strip().splitlines()[-1])
    assert where.startswith(os.path.realpath(sys.prefix) + os.sep), where


PUBLISHER = """
import sys, time
import rclpy
from hasel_ssm_interfaces.msg import MuscleCommand
rclpy.init()
node = rclpy.create_node('typed_talker')
pub = node.create_publisher(MuscleCommand, 'typed_probe', 10)
deadline = time.monotonic() + float(sys.argv[1])
k = 0
while time.monotonic() < deadline:
    msg = MuscleCommand(name=['elbow_right', 'elbow_left'], voltage_v=[2500.0, float(k)],
                        clutch_engaged=[True, False], ramp_gain=[0.25, 0.0])
    msg.header.stamp.sec = k
    pub.publish(msg)
    k += 1
    time.sleep(0.05)
node.destroy_node()
rclpy.shutdown()
"""


def test_a_message_crosses_processes_over_dds(fresh_domain):
    import rclpy
    from hasel_ssm_interfaces.msg import MuscleCommand

    env = dict(CLEAN_ENV, ROS_DOMAIN_ID=str(fresh_domain))
    talker = subprocess.Popen([sys.executable, '-c', PUBLISHER, '30'], env=env,
                              stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True)
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    got = []
    try:
        node = rclpy.create_node('typed_listener', context=context)
        node.create_subscription(MuscleCommand, 'typed_probe', got.append, 10)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 30.0
        while len(got) < 3 and time.monotonic() < deadline and talker.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
        talker.terminate()
        out, err = talker.communicate(timeout=30)
    assert len(got) >= 3, f'received {len(got)} messages; talker: {out}{err}'
    for msg in got:
        assert list(msg.name) == ['elbow_right', 'elbow_left']
        assert list(msg.clutch_engaged) == [True, False]
        assert list(msg.ramp_gain) == [0.25, 0.0]
        assert msg.voltage_v[0] == 2500.0 and msg.voltage_v[1] == float(msg.header.stamp.sec)


@pytest.mark.parametrize('name', itf.MESSAGE_NAMES)
def test_every_message_has_a_header_and_units_in_its_comments(name):
    text = (MSG_DIR / f'{name}.msg').read_text(encoding='utf-8')
    fields = [line.split('#')[0].split() for line in text.splitlines()
              if line.split('#')[0].strip()]
    assert fields[0] == ['std_msgs/Header', 'header'], name
    for line in text.splitlines():
        if line.split('#')[0].strip():
            assert '#' in line, f'{name}: field without a comment: {line}'
