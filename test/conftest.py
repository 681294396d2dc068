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

"""Fixtures shared by the test files."""

import gc
import importlib.util
import itertools
import os
import signal
import sys
import time
import types

import pytest

# A shell that starts a job in the background without job control (a CI runner, `make test &`)
# starts it with SIGINT ignored, and every process a test starts inherits that: the SIGINT a
# test sends a node program was discarded until the program installed its own handler
# (test_a_signal_before_the_node_exists_exits_cleanly_with_nothing_energised hung so, 1 run in 3
# of the suite: the child still ignored SIGINT when it came).  The tests play a user at a
# terminal or a launch system, whose children take SIGINT as it is by default.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

_DOMAINS = itertools.count()
FRESH_DOMAIN_FIRST = 100
"""Ids 100 and up are used by no fixed-id test or bench."""
FRESH_DOMAIN_LAST = 232
"""The highest id Fast DDS takes (its ports overflow above it)."""


def next_fresh_domain():
    """
    Return a ROS domain id that no recent test of the session took (100, 101, ... 232, 100).

    For tests that start nodes which look at the graph (the supervisor's and the plant's
    second-publisher checks): on the domain of the test before, that test's publisher can
    still be in the graph (a participant shut down before the new one discovered it stays
    until its lease ends, about 20 s), and the check rightly trips (seen in a full-suite run).
    After 133 tests the ids come round again, far more than a lease later (the suite had
    118 such tests when this wrapped; 233 would have made Fast DDS refuse the domain).
    """
    span = FRESH_DOMAIN_LAST - FRESH_DOMAIN_FIRST + 1
    return FRESH_DOMAIN_FIRST + next(_DOMAINS) % span


@pytest.fixture()
def fresh_domain():
    """Return :func:`next_fresh_domain` (a domain of the test's own)."""
    return next_fresh_domain()


@pytest.fixture()
def ros(fresh_domain):
    """Yield an rclpy context initialised on a domain of its own; shut it down after the test."""
    import rclpy
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    yield context
    rclpy.try_shutdown(context=context)
    # an executor's wait generator keeps the handles of its nodes in use, and rclpy destroys a
    # destroyed node only once none is: collected now, the test's nodes leave the DDS graph
    # now, not when the collector next runs (a later test on a domain of the same id could
    # see their publishers)
    gc.collect()


@pytest.fixture()
def ros_nodes(ros):
    """Yield ``(context, made)``: the nodes a test appends to ``made`` are destroyed after it."""
    made = []
    yield ros, made
    for node in made:
        node.destroy_node()


def spin_until(ex, done, timeout_s=10.0, each=None, period_s=0.001):
    """
    Spin ``ex`` until ``done()`` or ``timeout_s`` (wall time in s); return ``done()``.

    ``each`` is called before every spin (a test's publisher); ``period_s`` is the longest a
    single spin waits for work, in s.
    """
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and not done():
        if each is not None:
            each()
        ex.spin_once(timeout_sec=period_s)
    return done()


def spin_for(ex, seconds, each=None, period_s=0.001):
    """Spin ``ex`` for ``seconds`` of wall time, calling ``each`` before every spin."""
    spin_until(ex, lambda: False, seconds, each, period_s)


def _is_our_child(pid):
    """Return True if ``pid`` is a living child of this process."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
    except OSError:
        return False
    return int(fields[1]) == os.getpid() and fields[0] != 'Z'


@pytest.fixture()
def living_children():
    """Return a function that lists the pids of this process's living (not zombie) children."""
    return lambda: [p for p in os.listdir('/proc') if p.isdigit() and _is_our_child(int(p))]


def is_safe_command(msg):
    """Return True if a ``MuscleCommand`` is the safe state: 0 V on every muscle, no clutch."""
    return all(v == 0.0 for v in msg.voltage_v) and not any(msg.clutch_engaged)


def tracking_errors(reference_msgs, joint_msgs):
    """
    Return ``(s_d - s, s)`` of received joint states against the latest reference before each.

    ``reference_msgs`` are received ``JointReference`` messages (``position`` = s_d),
    ``joint_msgs`` received ``sensor_msgs/JointState`` (``position[0]`` = s); joint states
    before the first reference are left out.  Units are those of the messages (rad or m).
    """
    import numpy as np
    from hasel_ssm_ros import interfaces as itf

    t_ref, v_ref = np.array([(itf.stamp_of(m), m.position) for m in reference_msgs]).T
    t_js, v_js = np.array([(itf.stamp_of(m), m.position[0]) for m in joint_msgs]).T
    idx = np.searchsorted(t_ref, t_js, side='right') - 1
    ok = idx >= 0
    return v_ref[idx[ok]] - v_js[ok], v_js


LAUNCH_FILE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                           'launch', 'joint_control.launch.py')


class _Rec:
    """Record the positional and keyword arguments of a constructor call."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _stand_ins(config):
    made = {}

    def cls(name):
        return type(name, (_Rec,), {})

    class LaunchConfiguration(_Rec):
        def perform(self, context):
            return config[self.args[0]]

    modules = {
        'launch': {'LaunchDescription': cls('LaunchDescription')},
        'launch.actions': {n: cls(n) for n in ('DeclareLaunchArgument', 'EmitEvent',
                                               'OpaqueFunction', 'RegisterEventHandler')},
        'launch.events': {'matches_action': lambda action: ('matches', action)},
        'launch.substitutions': {'LaunchConfiguration': LaunchConfiguration},
        'launch_ros': {},
        'launch_ros.actions': {'LifecycleNode': cls('LifecycleNode'), 'Node': cls('Node')},
        'launch_ros.event_handlers': {'OnStateTransition': cls('OnStateTransition')},
        'launch_ros.events': {},
        'launch_ros.events.lifecycle': {'ChangeState': cls('ChangeState')},
    }
    for name, attrs in modules.items():
        mod = types.ModuleType(name)
        for key, value in attrs.items():
            setattr(mod, key, value)
        made[name] = mod
    return made


@pytest.fixture()
def launch_module(monkeypatch):
    """
    Load launch/joint_control.launch.py against stand-ins of launch / launch_ros; return a loader.

    ``launch`` is not installed here: the stand-ins record each constructor call, and
    ``LaunchConfiguration.perform`` reads the dict given to the loader (it may be changed
    after loading).
    """
    def load(config):
        for name, mod in _stand_ins(config).items():
            monkeypatch.setitem(sys.modules, name, mod)
        spec = importlib.util.spec_from_file_location('joint_control_launch', LAUNCH_FILE)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    return load


@pytest.fixture()
def device_key(tmp_path):
    """
    Return ``(path, key)``: a fresh device link key in a key file of mode 0600 in ``tmp_path``.

    ``path`` (str) is what ``hardware_bridge``'s ``device_key_file`` takes, ``key`` (bytes)
    what ``FakeDevice(key=...)`` and ``BridgeClient(key=...)`` take.
    """
    from hasel_ssm_ros.device.keys import write_key_file
    path = tmp_path / 'device.key'
    return str(path), write_key_file(path)
