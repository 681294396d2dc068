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
No message kills a node (issue 24, finding 7).

``joint_states`` stamped ``sec = -1`` (a legal int32) while something subscribed
``/pi_feedback/controller_state`` made ``ns_to_stamp`` raise in ``pi_feedback``'s callback:
the process exited with status 2 (logged as a start-up refusal) and the composed bringup
ended with it.  Now such a stamp is refused as bad input before any callback (counted, one
line), every callback runs behind an exception barrier (counted, logged once a second, on
``/diagnostics``), and the spin loops catch what leaves a callback they do not wrap.
"""

import os
import subprocess
import sys
import time

from builtin_interfaces.msg import Time
from conftest import spin_for, spin_until
from diagnostic_msgs.msg import DiagnosticArray
from hasel_ssm_interfaces.msg import ControllerState, JointReference
from hasel_ssm_ros import bringup
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.nodes import common
from hasel_ssm_ros.nodes.common import (control_qos, Diagnostics, joint_reference, joint_state,
                                        make_executor, RejectCounter, spin_nodes, subscribe)
from hypothesis import given, HealthCheck, settings, strategies as st
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

BAD_STAMPS = [(-1, 0), (-2 ** 31, 999_999_999), (0, 1_000_000_000), (5, 2 ** 32 - 1)]
"""``(sec, nanosec)`` a publisher can send that are no ROS time."""


class _Feeder(Node):
    """Publish a reference and joint states for a pi_feedback; record its controller_state."""

    def __init__(self, context, ns=''):
        super().__init__('barrier_feeder', context=context, namespace=ns)
        self.js = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, control_qos(10))
        self.ref = self.create_publisher(JointReference, itf.TOPIC_REFERENCE, control_qos(10))
        self.states = []
        self.create_subscription(ControllerState, '/pi_feedback/' + itf.TOPIC_CONTROLLER_STATE,
                                 self.states.append, control_qos(1000))

    def sample(self, stamp=None):
        now = self.get_clock().now().to_msg()
        self.ref.publish(joint_reference(now, 'elbow', 'rad', 0.1))
        self.js.publish(joint_state(now if stamp is None else stamp, ['elbow'], [0.05]))


def _n_after(states, stamp_ns):
    return sum(itf.stamp_to_ns(s.source_stamp.sec, s.source_stamp.nanosec) > stamp_ns
               for s in states)


def test_pi_feedback_lives_through_stamps_that_are_no_ros_time_and_refuses_them(ros,
                                                                                fresh_domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain), PYTHONUNBUFFERED='1')
    proc = subprocess.Popen([sys.executable, '-m', 'hasel_ssm_ros.nodes.pi_feedback',
                             '--ros-args', '-p', 'mode:=fb', '-p', 'kp:=1000.0'], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    feeder = _Feeder(ros)
    ex = make_executor(ros)
    ex.add_node(feeder)
    try:
        assert spin_until(ex, lambda: len(feeder.states) >= 20, 60.0, feeder.sample, 0.002), \
            'pi_feedback never published its controller_state'
        for sec, nanosec in BAD_STAMPS:
            feeder.sample(Time(sec=sec, nanosec=nanosec))
            spin_for(ex, 0.05, None, 0.005)
        t_bad = feeder.get_clock().now().nanoseconds
        alive = spin_until(ex, lambda: _n_after(feeder.states, t_bad) >= 50 or
                           proc.poll() is not None, 60.0, feeder.sample, 0.002)
        status = proc.poll()
        assert alive and status is None, f'pi_feedback exited with status {status}'
    finally:
        ex.remove_node(feeder)
        feeder.destroy_node()
        proc.terminate()
        out, _ = proc.communicate(timeout=30)
    print(f'pi_feedback after {len(BAD_STAMPS)} bad stamps: alive, '
          f'{_n_after(feeder.states, t_bad)} controller_state after them; exit {proc.returncode}')
    assert 'ignored a message on joint_states (header.stamp.sec -1 is negative' in out, out
    assert 'header.stamp.nanosec 1000000000 is not in [0, 1000000000)' in out, out
    assert 'Traceback' not in out and proc.returncode == 0, out


def test_a_composed_graph_lives_through_a_stamp_before_zero(ros):
    specs = [bringup.NodeSpec('pi_feedback', parameters={'mode': 'fb', 'kp': 1000.0})]
    graph = bringup.ComposedGraph(specs, context=ros)
    feeder = _Feeder(ros)
    graph.executor.add_node(feeder)
    try:
        def fed(n):
            return lambda: len(feeder.states) >= n

        for _ in range(50):
            feeder.sample()
            graph.spin(until=fed(1), duration_s=0.1)
        assert feeder.states, 'pi_feedback never published its controller_state'
        feeder.sample(Time(sec=-1, nanosec=0))
        graph.spin(duration_s=0.2)
        n = len(feeder.states)
        for _ in range(200):
            feeder.sample()
            graph.spin(until=fed(n + 20), duration_s=0.05)
        assert len(feeder.states) >= n + 20, 'the composed graph stopped answering'
        pi = graph.node('pi_feedback')
        assert any('header.stamp.sec -1' in k for k in pi.reject.counts), pi.reject.counts
        assert common.barrier_of(pi).total == 0, common.barrier_of(pi).counts
    finally:
        graph.executor.remove_node(feeder)
        feeder.destroy_node()
        graph.stop()


def test_a_raising_subscription_callback_is_caught_counted_and_the_node_lives(ros):
    node = Node('barrier_sub', context=ros)
    pub_node = Node('barrier_pub', context=ros)
    seen = []

    def callback(theta, stamp):
        seen.append(theta)
        raise RuntimeError(f'callback failed on {theta}')

    subscribe(node, itf.TOPIC_JOINT_STATES, lambda m: itf.decode_joint_state(m, 'elbow'),
              callback, RejectCounter(node))
    pub = pub_node.create_publisher(JointState, itf.TOPIC_JOINT_STATES, control_qos(10))
    ex = make_executor(ros)
    ex.add_node(node)
    ex.add_node(pub_node)
    try:
        def send():
            pub.publish(joint_state(pub_node.get_clock().now().to_msg(), ['elbow'], [0.1]))
        assert spin_until(ex, lambda: len(seen) >= 30, 30.0, send, 0.002)
    finally:
        for n in (node, pub_node):
            ex.remove_node(n)
            n.destroy_node()
    barrier = common.barrier_of(node)
    assert barrier.counts == {'on joint_states': len(seen)}
    assert barrier.last == 'on joint_states: RuntimeError: callback failed on 0.1'


class _Logger:
    def __init__(self):
        self.lines = []

    def error(self, text):
        self.lines.append(text)


class _StubNode:
    def __init__(self):
        self.logger = _Logger()

    def get_logger(self):
        return self.logger


def test_the_barrier_logs_one_line_per_callback_at_most_once_a_period():
    node = _StubNode()
    barrier = common.CallbackBarrier(node)
    t0 = time.monotonic()
    for k in range(2000):
        barrier.caught('on joint_states', ValueError(f'bad\nvalue {k}'))
        barrier.caught('timer tick', KeyError(k))
    elapsed = time.monotonic() - t0
    assert barrier.counts == {'on joint_states': 2000, 'timer tick': 2000}
    assert barrier.total == 4000
    per_callback = int(elapsed / common.CALLBACK_ERROR_LOG_PERIOD_S) + 1
    assert 2 <= len(node.logger.lines) <= 2 * per_callback, node.logger.lines
    assert all('\n' not in line for line in node.logger.lines)
    assert node.logger.lines[0] == ('callback on joint_states raised ValueError: bad value 0; '
                                    'caught, the node goes on (1 so far)')


def test_a_raising_timer_and_an_unwrapped_callback_do_not_end_the_spin(ros):
    class Ticking(Node):
        def __init__(self):
            super().__init__('barrier_timers', context=ros)
            self.n_guarded = self.n_plain = 0
            common.guarded_timer(self, 0.001, self.guarded)
            self.create_timer(0.001, self.plain)      # not wrapped: the spin loop catches it

        def guarded(self):
            self.n_guarded += 1
            raise ZeroDivisionError('guarded')

        def plain(self):
            self.n_plain += 1
            raise ValueError('plain')

    node = Ticking()
    try:
        spin_nodes([node], executor=make_executor(ros),
                   stop=lambda: node.n_guarded >= 20 and node.n_plain >= 20, timeout_s=0.01)
    finally:
        node.destroy_node()
    counts = common.barrier_of(node).counts
    assert counts['timer guarded'] == node.n_guarded
    assert counts['plain'] == node.n_plain


def test_diagnostics_show_the_barrier_count_and_the_last_error(ros):
    node = Node('barrier_diag', context=ros)
    listener = Node('barrier_diag_listener', context=ros)
    got = []
    listener.create_subscription(DiagnosticArray, '/diagnostics', lambda m: got.extend(
        s for s in m.status if s.name.endswith('barrier_diag: test')), 10)
    diag = Diagnostics(node, 'test', 'elbow')
    common.barrier_of(node).caught('on joint_states', ValueError('a slip'))
    ex = make_executor(ros)
    ex.add_node(node)
    ex.add_node(listener)
    try:
        assert spin_until(ex, lambda: bool(got), 10.0,
                          lambda: diag.publish(0, 'running', [('state', 'RUNNING')]), 0.01)
    finally:
        for n in (node, listener):
            ex.remove_node(n)
            n.destroy_node()
    values = {kv.key: kv.value for kv in got[-1].values}
    assert values['state'] == 'RUNNING' and values['callback_errors'] == '1'
    assert values['last_callback_error'] == 'on joint_states: ValueError: a slip'


def test_decode_stamp_takes_ros_times_and_refuses_the_others():
    assert itf.decode_stamp(Time(sec=3, nanosec=5)) == 3_000_000_005
    assert itf.decode_stamp(Time(sec=2 ** 31 - 1, nanosec=999_999_999)) == \
        (2 ** 31 - 1) * 10 ** 9 + 999_999_999
    for sec, nanosec in BAD_STAMPS:
        with pytest.raises(itf.BadMessage) as err:
            itf.decode_stamp(Time(sec=sec, nanosec=nanosec))
        assert '\n' not in str(err.value) and 'header.stamp' in str(err.value)


# --------------------------------------------------------------------------- every subscription
NAME_LISTS = [['elbow'], ['elbow_right', 'elbow_left'], ['elbow_left', 'elbow_right'],
              ['wrist'], [], ['elbow', 'elbow']]
WORDS = ['elbow', 'rad', 'm', 'slow_manifold', 'rate_aware', '', 'ESTOP', 'x' * 300]
INT_RANGES = {'int8': (-2 ** 7, 2 ** 7 - 1), 'uint8': (0, 2 ** 8 - 1),
              'int16': (-2 ** 15, 2 ** 15 - 1), 'uint16': (0, 2 ** 16 - 1),
              'int32': (-2 ** 31, 2 ** 31 - 1), 'uint32': (0, 2 ** 32 - 1),
              'int64': (-2 ** 63, 2 ** 63 - 1), 'uint64': (0, 2 ** 64 - 1)}
FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([0.0, 0.05, -0.05, 1.0, 1e300, -1e300, 8000.0, 1.5]))
STRINGS = st.one_of(st.sampled_from(WORDS), st.text(max_size=20))


def _values(kind):
    """Return a strategy for one field of a rosidl type name (``double``, ``sequence<...>``)."""
    if kind.startswith('sequence<'):
        inner = kind[len('sequence<'):-1].split(',')[0]
        if inner == 'string':
            return st.one_of(st.sampled_from(NAME_LISTS[:2]), st.sampled_from(NAME_LISTS),
                             st.lists(STRINGS, max_size=3))
        # mostly the lengths the layouts use (0, 1, 2), sometimes any
        return st.one_of(st.integers(0, 2).flatmap(
            lambda n: st.lists(_values(inner), min_size=n, max_size=n)),
            st.lists(_values(inner), max_size=4))
    if kind in ('double', 'float'):
        return FLOATS
    if kind == 'boolean':
        return st.booleans()
    if kind == 'string':
        return STRINGS
    if kind in INT_RANGES:
        return st.integers(*INT_RANGES[kind])
    if kind == 'std_msgs/Header':
        return st.builds(lambda sec, nanosec: Header(stamp=Time(sec=sec, nanosec=nanosec)),
                         st.one_of(st.integers(-2, 5), st.integers(*INT_RANGES['int32'])),
                         st.one_of(st.integers(0, 999_999_999),
                                   st.integers(*INT_RANGES['uint32'])))
    raise AssertionError(f'no strategy for a field of type {kind}')


def _fixed(n, values):
    return st.lists(values, min_size=n, max_size=n)


_SMALL = st.floats(-2.0, 2.0)
_VOLTS = st.floats(0.0, 9000.0)
_SEQ = 'sequence<double>'
#: Values that fit the package's layouts, per field name and type (and message type where the
#: layouts differ): most fields of a drawn message come from here (so that a message often
#: gets past its decoder), the others from _values (any value of the field's type).
FITTING = {
    ('header', 'std_msgs/Header'): st.builds(
        lambda sec, nanosec: Header(stamp=Time(sec=sec, nanosec=nanosec)),
        st.integers(0, 10), st.integers(0, 999_999_999)),
    ('name', 'sequence<string>', 'JointState'): st.just(['elbow']),
    ('name', 'sequence<string>', 'MuscleCommand'): st.just(['elbow_right', 'elbow_left']),
    ('joint_name', 'string'): st.just('elbow'), ('output_unit', 'string'): st.just('rad'),
    ('model_type', 'string'): st.sampled_from(['slow_manifold', '']),
    ('position', _SEQ): _fixed(1, _SMALL), ('velocity', _SEQ): _fixed(0, _SMALL),
    ('effort', _SEQ): _fixed(0, _SMALL), ('voltage_v', _SEQ): _fixed(2, _VOLTS),
    ('clutch_engaged', 'sequence<boolean>'): _fixed(2, st.booleans()),
    ('ramp_gain', _SEQ): _fixed(2, st.floats(0.0, 1.0)),
    ('faults', 'sequence<string>'): st.sampled_from([[], ['ESTOP']]),
    ('device_status', 'uint32'): st.just(0),
    ('v_fb_v', 'double'): st.floats(-9000.0, 9000.0),
    ('u_v', 'double'): st.floats(-9000.0, 9000.0), ('v_ff_v', 'double'): _VOLTS,
}
"""Other ``double`` fields fit with _SMALL."""


def messages(cls):
    """
    Return a strategy for messages of ``cls``: every field fitting, all but one, or none.

    A field that does not fit takes any value of its type (:func:`_values`).
    """
    kinds = cls.get_fields_and_field_types()
    anything = {name: _values(kind) for name, kind in kinds.items()}
    fitting = {name: FITTING.get((name, kind, cls.__name__), FITTING.get(
        (name, kind), _SMALL if kind == 'double' else anything[name]))
        for name, kind in kinds.items()}

    def all_but(off):
        return st.fixed_dictionaries({n: anything[n] if n == off else fitting[n]
                                      for n in kinds})

    return st.one_of(st.fixed_dictionaries(fitting), st.sampled_from(sorted(kinds)).flatmap(
        all_but), st.fixed_dictionaries(anything)).map(lambda values: cls(**values))


#: Every node that subscribes control-path topics through the package's helpers, with the
#: parameters that make it subscribe all of them.
NODE_SETUPS = [
    ('pi_feedback', {'mode': 'fb', 'kp': 1000.0}),
    ('pi_feedback', {'mode': 'ff+fb', 'kp': 1000.0, 'ki': 100.0}),
    ('feedforward', {}),
    ('clutch_scheduler', {'mode': 'fb'}),
    ('clutch_scheduler', {'mode': 'ff+fb'}),
    ('excitation', {}),
    ('joint_sim', {}),
    ('safety_supervisor', {'mode': 'ff+fb', 'limits_peer': ''}),
]


@pytest.fixture()
def subscribed(ros, monkeypatch):
    """Make every node of NODE_SETUPS; return ``(nodes, [(node, topic, type, callback)])``."""
    import importlib
    from hasel_ssm_ros.nodes import NODES
    made, subs, called = [], [], set()
    original = Node.create_subscription
    barrier = getattr(common, 'CallbackBarrier', None)      # None on f1df29d: no barrier

    def record(self, msg_type, topic, callback, qos, **kwargs):
        subs.append((self, topic, msg_type, callback))
        return original(self, msg_type, topic, callback, qos, **kwargs)

    def guard(self, what, fn):          # note which callbacks a message got through to
        def counted(*args, **kwargs):
            called.add((self._node, what))
            return fn(*args, **kwargs)
        return original_guard(self, what, counted)

    monkeypatch.setattr(Node, 'create_subscription', record)
    if barrier is not None:
        original_guard = barrier.guard
        monkeypatch.setattr(barrier, 'guard', guard)
    for k, (exe, params) in enumerate(NODE_SETUPS):
        module, cls_name = NODES[exe]
        cls = getattr(importlib.import_module(module), cls_name)
        made.append(cls(context=ros, namespace=f'/barrier{k}', parameter_overrides=[
            Parameter(key, value=value) for key, value in params.items()]))
    monkeypatch.undo()
    # the finding's condition: somebody listens to pi_feedback's controller_state
    listener = Node('barrier_listener', context=ros)
    for node in made:
        if hasattr(node, 'state_pub'):
            listener.create_subscription(ControllerState, node.state_pub.topic_name,
                                         lambda m: None, 10)
    t_end = time.monotonic() + 10.0
    while time.monotonic() < t_end and not all(
            n.state_pub.get_subscription_count() for n in made if hasattr(n, 'state_pub')):
        time.sleep(0.01)
    yield made, [s for s in subs if not s[1].startswith('/parameter_events')], called
    for node in made + [listener]:
        node.destroy_node()


def test_every_subscription_of_every_node_takes_any_message_without_raising(subscribed):
    nodes, subs, called = subscribed
    topics = {(type(n).__name__, topic) for n, topic, _, _ in subs}
    assert {('PiFeedback', itf.TOPIC_JOINT_STATES), ('SafetySupervisor', itf.TOPIC_MUSCLE_REQUEST),
            ('SafetySupervisor', itf.TOPIC_PLANT_FAULT), ('JointSim', itf.TOPIC_MUSCLE_COMMAND),
            ('ClutchSchedulerNode', itf.TOPIC_FEEDFORWARD)} <= topics, topics
    by_type = {}
    for node, topic, msg_type, callback in subs:
        by_type.setdefault(msg_type, []).append((node, topic, callback))
    strategy = st.lists(st.one_of(*[st.tuples(st.just(t), st.integers(0, len(v) - 1),
                                              messages(t)) for t, v in by_type.items()]),
                        min_size=1, max_size=40)

    refused = set()

    @settings(max_examples=800, deadline=None, suppress_health_check=list(HealthCheck))
    @given(strategy)
    def deliver(batch):
        for msg_type, k, msg in batch:
            node, topic, callback = by_type[msg_type][k]
            before = node.reject.total
            callback(msg)            # raises only if nothing stood between it and the node
            if node.reject.total > before:
                refused.add((node, topic))
            if hasattr(common, 'barrier_of'):              # (f1df29d has none)
                barrier = common.barrier_of(node)
                assert not barrier.counts, (f'{node.get_name()} on {topic}: a callback raised '
                                            f'on {msg!r}: {barrier.last}')

    deliver()
    # the strategy reached both sides of every subscription's decoder
    everywhere = {(n, topic) for n, topic, _, _ in subs}
    taken = {(n, what[len('on '):]) for n, what in called}
    assert taken == everywhere, [f'{n.get_name()} {t}' for n, t in everywhere - taken]
    assert refused == everywhere, [f'{n.get_name()} {t}' for n, t in everywhere - refused]
