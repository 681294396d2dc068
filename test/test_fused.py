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
The fused layout: in-process delivery of the control path (``hasel_ssm_ros.nodes.fused``).

First the bus alone, with stand-in nodes (no rclpy): breadth-first order over random
publish-from-callback graphs, the DDS-or-local decision, unsubscribing mid-delivery, a
failing callback.  Then a real fused graph over rclpy: it controls the joint with every
command answering the newest sample, its topics stay observable from another node, an
outside publisher on a fused topic is not heard while one on a topic with no publisher in the
process is, and a second ``muscle_command`` publisher still trips the supervisor.
"""

import math
import os
import socket
import subprocess
import sys

from conftest import is_safe_command, spin_for, spin_until
from hasel_ssm_interfaces.msg import MuscleCommand
from hasel_ssm_ros import bringup
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.safety import SAFE_COMMAND
from hasel_ssm_ros.device.fake_device import FakeDevice
from hasel_ssm_ros.nodes import fused
from hasel_ssm_ros.nodes.common import CONTROL_QOS, joint_state, muscle_command
from hasel_ssm_ros.nodes.lifecycle import SUCCESS
from hypothesis import given, settings, strategies as st
import pytest
from rclpy.node import Node
from sensor_msgs.msg import JointState


class _Pub:
    """Stand-in rclpy publisher: counts DDS writes; ``listeners`` outside the bus."""

    def __init__(self, topic, listeners=0, msg_type=None):
        self.topic_name, self.listeners, self.written = topic, listeners, []
        self.msg_type = msg_type

    def get_subscription_count(self):
        return self.listeners

    def publish(self, msg):
        self.written.append(msg)


class _Node:
    """Stand-in node: resolves names under ``/ns``, records DDS subscriptions."""

    def __init__(self, ns='/ns'):
        self.ns, self.context, self.dds = ns, object(), []

    def resolve_topic_name(self, name):
        return name if name.startswith('/') else f'{self.ns}/{name}'

    def create_subscription(self, msg_type, name, callback, qos):
        sub = ('dds', name, callback)
        self.dds.append(sub)
        return sub

    def destroy_subscription(self, sub):
        self.dds.remove(sub)


TOPICS = ('a', 'b', 'c', 'd')


@st.composite
def _graphs(draw):
    """Draw subscribers per topic, each with the topics it publishes on receipt (a DAG)."""
    subs = []
    for i, topic in enumerate(TOPICS):
        for _ in range(draw(st.integers(1, 3))):
            later = TOPICS[i + 1:]
            outs = draw(st.lists(st.sampled_from(later), max_size=2)) if later else []
            subs.append((topic, outs))
    return subs


@settings(max_examples=200, deadline=None)
@given(_graphs(), st.lists(st.sampled_from(TOPICS), min_size=1, max_size=4))
def test_deliveries_are_breadth_first_so_a_message_reaches_every_subscriber_before_its_offspring(
        graph, roots):
    bus, node = fused.LocalBus(), _Node()
    pubs = {t: bus.publisher(_Pub(f'/ns/{t}')) for t in TOPICS}
    log = []            # (subscriber index, message id) in call order
    parent = {}         # message id -> the id of the message whose callback published it
    ids = iter(range(10 ** 6))

    def make(index, outs):
        def callback(msg):
            log.append((index, msg))
            for topic in outs:
                child = next(ids)
                parent[child] = msg
                pubs[topic].publish(child)
        return callback

    for index, (topic, outs) in enumerate(graph):
        bus.subscribe(node, topic, None, make(index, outs), None)
    bus.seal()
    for topic in roots:
        pubs[topic].publish(next(ids))
    position = {}
    for k, (index, msg) in enumerate(log):
        position.setdefault(msg, []).append(k)
    subscribers_of = {t: sum(1 for s, _ in graph if s == t) for t in TOPICS}
    for msg, seen in position.items():
        if msg in parent:       # every subscriber had the parent before anyone had the child
            assert max(position[parent[msg]]) < min(seen), (msg, parent[msg], log)
    assert sum(len(v) for v in position.values()) == len(log) == bus.delivered
    for topic in roots:
        assert subscribers_of[topic] >= 1
    assert not node.dds                          # every topic has a publisher here


def test_a_topic_without_a_publisher_in_the_process_goes_to_dds_and_one_with_does_not():
    bus, node = fused.LocalBus(), _Node()
    got = []
    early = bus.subscribe(node, 'joint_states', None, got.append, None)   # before the seal
    pub = bus.publisher(_Pub('/ns/muscle_command'))
    cmd = bus.subscribe(node, 'muscle_command', None, got.append, None)
    bus.seal()
    assert early.dds is not None and cmd.dds is None
    assert [name for _, name, _ in node.dds] == ['joint_states']
    assert bus.routes() == {'local': ['/ns/muscle_command'], 'dds': ['/ns/joint_states']}
    late = bus.subscribe(node, '/ns/joint_states', None, got.append, None)   # after it
    assert late.dds is not None and len(node.dds) == 2
    assert cmd.get_publisher_count() == 1
    pub.publish('c1')
    assert got == ['c1']
    # a publisher of joint_states in the process after all: its subscriptions come home
    js = bus.publisher(_Pub('/ns/joint_states'))
    assert early.dds is None and late.dds is None and not node.dds
    js.publish('s1')
    assert got == ['c1', 's1', 's1']
    late.destroy()
    js.publish('s2')
    assert got == ['c1', 's1', 's1', 's2']
    assert bus.routes()['local'] == ['/ns/joint_states', '/ns/muscle_command']


def test_the_fused_publisher_writes_to_dds_only_while_somebody_listens():
    bus = fused.LocalBus()
    raw = _Pub('/ns/feedback')
    pub = bus.publisher(raw)
    bus.seal()
    pub.publish(1)
    raw.listeners = 1                    # a recorder or a probe in another process
    pub.publish(2)
    assert raw.written == [2]
    assert pub.topic_name == '/ns/feedback'      # the rest is the rclpy publisher's


def test_a_subscription_dropped_during_a_delivery_gets_nothing_more():
    bus, node = fused.LocalBus(), _Node()
    pub = bus.publisher(_Pub('/ns/a'))
    got = []
    second = []

    def first(msg):
        got.append(msg)
        other.destroy()                  # say a managed node's cleanup, from a callback

    bus.subscribe(node, 'a', None, first, None)
    other = bus.subscribe(node, 'a', None, second.append, None)
    bus.seal()
    pub.publish(1)
    pub.publish(2)
    assert got == [1, 2] and second == []


def test_a_failing_callback_propagates_and_leaves_nothing_queued_for_the_next_publish():
    bus, node = fused.LocalBus(), _Node()
    a, b = bus.publisher(_Pub('/ns/a')), bus.publisher(_Pub('/ns/b'))
    got = []

    def boom(msg):
        b.publish(('from', msg))
        if msg == 'bad':
            raise RuntimeError('callback failed')

    bus.subscribe(node, 'a', None, boom, None)
    bus.subscribe(node, 'b', None, got.append, None)
    bus.seal()
    with pytest.raises(RuntimeError, match='callback failed'):
        a.publish('bad')
    assert got == []                     # the queued child of the failed delivery is dropped
    a.publish('good')
    assert got == [('from', 'good')]


def test_a_remapping_that_closes_a_loop_is_cut_named_and_the_next_sample_goes_through():
    # say muscle_command remapped onto muscle_request: every answer asks again, forever
    bus, node = fused.LocalBus(), _Node()
    a, b = bus.publisher(_Pub('/ns/a')), bus.publisher(_Pub('/ns/b'))
    cut = []
    bus.on_cut = lambda topics, n: cut.append((topics, n))
    n_a = []
    bus.subscribe(node, 'a', None, lambda m: (n_a.append(m), b.publish(m)), None)
    bus.subscribe(node, 'b', None, a.publish, None)
    bus.seal()
    a.publish(1)                                 # returns: the loop is cut
    assert len(n_a) <= fused.MAX_CHAIN and bus.n_cut == 1
    assert cut and set(cut[0][0]) == {'/ns/a', '/ns/b'} and cut[0][1] == fused.MAX_CHAIN
    n_a.clear()
    a.publish(2)                                 # the bus still works (and cuts again)
    assert n_a and bus.n_cut == 2


def test_a_subscription_hears_only_publishers_of_its_own_type_as_over_dds():
    # (one Fast DDS participant refuses two types on one topic; the bus keeps to DDS's rule
    # so that a wrong message never reaches a decoder)
    bus, node = fused.LocalBus(), _Node()
    pub = bus.publisher(_Pub('/ns/t', msg_type=int))
    ints, strs = [], []
    bus.subscribe(node, 't', int, ints.append, None)
    other = bus.subscribe(node, 't', str, strs.append, None)
    bus.seal()
    pub.publish(7)
    assert ints == [7] and strs == [] and other.dds is not None   # left to DDS
    assert bus.routes() == {'local': ['/ns/t'], 'dds': ['/ns/t']}


def test_buses_are_per_context_one_each_and_gone_once_detached():
    node = _Node()
    bus = fused.LocalBus()
    fused.attach(bus, node.context)
    try:
        assert fused.bus_of(node) is bus
        assert fused.bus_of(_Node()) is None             # another context
        with pytest.raises(RuntimeError, match='one per context'):
            fused.attach(fused.LocalBus(), node.context)
        assert fused.bus_of(node) is bus                 # the refusal changed nothing
    finally:
        fused.detach(bus)
    assert fused.bus_of(node) is None
    fused.attach(bus, node.context)                      # free again
    fused.detach(bus)


def test_bringup_runs_the_shipped_graph_fused_from_the_command_line_and_stops_cleanly(
        fresh_domain):
    graph = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                         'config', 'sim_graph.yaml')
    proc = subprocess.run([sys.executable, '-m', 'hasel_ssm_ros.bringup', graph, '--layout',
                           'fused', '--duration', '3'], capture_output=True, text=True,
                          timeout=120, env=dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain)))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert 'Traceback' not in proc.stderr and 'shutdown: done' in proc.stderr


# ---------------------------------------------------------------------- over rclpy
GRAPH = {'layout': 'fused', 'nodes': [
    {'executable': 'joint_sim', 'parameters': {'seed': 1}},
    {'executable': 'reference', 'parameters': {'kind': 'sine', 'amplitude_rad': 0.3,
                                               'frequency_hz': 0.5}},
    {'executable': 'pi_feedback', 'parameters': {'mode': 'fb', 'kp': 25000.0,
                                                 'ki': 150000.0}},
    {'executable': 'clutch_scheduler', 'parameters': {'mode': 'fb'}},
    # watchdogs loose for a busy machine: these tests are about the fused routes, the
    # watchdogs have their own (a 523 ms host stall tripped 0.5 s under two busy loops)
    {'executable': 'safety_supervisor', 'parameters': {'joint_state_timeout_s': 5.0,
                                                       'command_timeout_s': 5.0}},
]}


class _Listener(Node):
    """Another node of the test: subscribes on DDS (its subscriptions are not fused)."""

    def __init__(self, context):
        super().__init__('listener', context=context)
        self.js, self.cmds, self.fb = [], [], []
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES, self.js.append,
                                 CONTROL_QOS)
        self.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, self.cmds.append,
                                 CONTROL_QOS)
        from hasel_ssm_interfaces.msg import FeedbackState
        self.create_subscription(FeedbackState, itf.TOPIC_FEEDBACK, self.fb.append,
                                 CONTROL_QOS)


def _graph(ros, nodes=None):
    _, specs = bringup.parse_graph(dict(GRAPH, nodes=nodes or GRAPH['nodes']))
    return bringup.ComposedGraph(specs, context=ros, fused=True)


def test_a_fused_graph_controls_the_joint_each_command_answering_the_newest_sample(ros):
    graph = _graph(ros)
    listener = _Listener(ros)
    graph.executor.add_node(listener)
    try:
        routes = graph.routes()
        assert routes['dds'] == []
        assert {'/joint_states', '/feedback', '/muscle_request', '/muscle_command',
                '/reference'} <= set(routes['local'])
        sim, sup = graph.node('joint_sim'), graph.node('safety_supervisor')
        # as many samples as it takes, not as many as 3 s give on a busy machine
        graph.spin(until=lambda: graph.bus.delivered > 1000 and min(
            len(listener.js), len(listener.fb), len(listener.cmds)) > 500, duration_s=120.0)
        assert sup.sup.trip_reason is None
        assert graph.bus.delivered > 1000
        # the graph stays observable: another node hears its inner topics on DDS
        assert len(listener.js) > 500 and len(listener.fb) > 500 and len(listener.cmds) > 500
        energised = [m for m in listener.cmds if m.header.stamp.sec or m.header.stamp.nanosec]
        stamps = {itf.stamp_of(m) for m in listener.js}
        answered = [itf.stamp_of(m) for m in energised if max(m.voltage_v) > 0.0]
        assert answered and set(answered) <= stamps
        # each command goes out inside the tick of its sample: the plant holds it at the next
        assert sim.n_commands >= 0.95 * len(listener.js)
        theta = [m.position[0] for m in listener.js]
        assert max(theta) - min(theta) > 0.1          # it moves under control
        assert all(math.isfinite(x) for x in theta)
    finally:
        graph.executor.remove_node(listener)
        listener.destroy_node()
        graph.stop()


def test_outside_publishers_are_heard_only_on_topics_with_no_publisher_in_the_process(ros):
    # no plant in the process: joint_states stays on DDS; muscle_request is fused
    graph = _graph(ros, GRAPH['nodes'][1:])
    outside = Node('outside', context=ros)
    js_pub = outside.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
    req_pub = outside.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST, CONTROL_QOS)
    graph.executor.add_node(outside)
    try:
        assert graph.routes()['dds'] == ['/joint_states', '/plant_fault']
        assert '/muscle_request' in graph.routes()['local']
        sup, pi = graph.node('safety_supervisor'), graph.node('pi_feedback')
        names = sup._names
        sent = []

        def publish():
            now = outside.get_clock().now().to_msg()
            sent.append(now)
            js_pub.publish(joint_state(now, ['elbow'], [0.05]))
            req_pub.publish(muscle_command(now, names, (3000.0, 0.0, 1.0, 0.0)))

        assert spin_until(graph.executor, lambda: pi._theta is not None, 10.0, publish)
        spin_for(graph.executor, 0.5, publish)
        assert pi._theta == pytest.approx(0.05)     # the outside joint state was heard
        # ... and matched on DDS, where the outside request found nobody to hear it
        assert js_pub.get_subscription_count() >= 1
        assert req_pub.get_subscription_count() == 0
        assert not [s.topic_name for n in graph.nodes for s in n.subscriptions
                    if s.topic_name == '/muscle_request']
        assert len(sent) > 10
    finally:
        graph.executor.remove_node(outside)
        outside.destroy_node()
        graph.stop()


def test_a_second_muscle_command_publisher_still_trips_the_fused_supervisor(ros):
    graph = _graph(ros)
    rogue = Node('rogue', context=ros)
    rogue.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, CONTROL_QOS)
    graph.executor.add_node(rogue)
    try:
        sup = graph.node('safety_supervisor')
        assert spin_until(graph.executor, lambda: sup.sup.trip_reason is not None, 10.0)
        assert 'second publisher on muscle_command' in sup.sup.trip_reason
    finally:
        graph.executor.remove_node(rogue)
        rogue.destroy_node()
        graph.stop()


SAFE = tuple(SAFE_COMMAND)


def test_a_deactivated_fused_supervisor_has_the_plant_safe_before_the_transition_returns(ros):
    graph = _graph(ros)
    listener = _Listener(ros)
    graph.executor.add_node(listener)
    try:
        sim, sup = graph.node('joint_sim'), graph.node('safety_supervisor')
        assert spin_until(graph.executor, lambda: any(
            not is_safe_command(m) for m in listener.cmds[-20:]) and sim._command != SAFE, 10.0)
        t_d_ns = sup.get_clock().now().nanoseconds
        n_before = len(listener.cmds)
        assert sup.trigger_deactivate() == SUCCESS and sup.lifecycle_state == 'inactive'
        # the safe state reached the plant by a direct call, inside the transition
        assert sim._command == SAFE
        assert spin_until(graph.executor, lambda: len(listener.cmds) > n_before + 30, 5.0)
        later = [m for m in listener.cmds[n_before:] if itf.stamp_of(m) * 1e9 > t_d_ns + 2e7]
        assert later and all(is_safe_command(m) for m in later)      # and it holds (bound 20 ms)
        assert is_safe_command(listener.cmds[n_before])               # the first one already
        assert sim._command == SAFE
    finally:
        graph.executor.remove_node(listener)
        listener.destroy_node()
        graph.stop()


def test_a_fused_hardware_bridge_is_commanded_by_a_direct_call_and_reads_its_device(
        ros, device_key):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    key_file, key = device_key
    nodes = [{'executable': 'hardware_bridge', 'parameters': {'device_port': port,
                                                              'device_key_file': key_file}}] \
        + GRAPH['nodes'][1:]
    # the device's tau_eng the default: the bridge holds the voltage of a clutch it sent
    # engaged too recently, so a stall of this process at the engagement does not bunch the
    # engaging and the energising commands into one device period (LIMIT)
    with FakeDevice(bind_addr=('127.0.0.1', port), watchdog_s=0.5, key=key) as device:
        graph = _graph(ros, nodes)
        try:
            assert '/joint_states' in graph.routes()['local']
            assert '/muscle_command' in graph.routes()['local']
            bridge, sup = graph.node('hardware_bridge'), graph.node('safety_supervisor')
            graph.spin(until=lambda: device.applied != SAFE and sup.sup.state == 'RUNNING',
                       duration_s=10.0)
            assert bridge.lifecycle_state == 'active' and sup.sup.trip_reason is None
            assert device.applied != SAFE            # a command of the fused chain drove it
        finally:
            graph.stop()
