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
Issue 13, findings 3, 4 and 6: managed nodes, Trigger services, device diagnostics.

In-process node tests over rclpy: every lifecycle transition of ``safety_supervisor`` and
``hardware_bridge`` (what the plant gets in each state; deactivate -> safe state within the
package's 20 ms bound, asserted on message stamps), a failing *configure* reported and
retried, a transition the state has not refused without killing the node, the ``~/reset``
and ``~/retrain`` services, the bridge's device diagnostics and composed bringup driving the
transitions.
"""

import gc
import socket
import time

from conftest import is_safe_command, spin_for, spin_until
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hasel_ssm_interfaces.msg import MuscleCommand
from hasel_ssm_ros import bringup
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.device.fake_device import FakeDevice
from hasel_ssm_ros.nodes.common import (CONTROL_QOS, control_qos, joint_state, make_executor,
                                        muscle_command)
from hasel_ssm_ros.nodes.hardware_bridge import HardwareBridge
from hasel_ssm_ros.nodes.lifecycle import FAILURE, SUCCESS
from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
from hasel_ssm_ros.nodes.trainer import Trainer
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

SAFE_BOUND_S = 0.02
"""The package's bound from a fault (here: a deactivate) to the safe state at the plant."""


class _Bench(Node):
    """Play the plant and the controller; record what the supervisor sends; call services."""

    def __init__(self, context, ns=''):
        super().__init__('bench', context=context, namespace=ns)
        self.js = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
        self.req = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST, CONTROL_QOS)
        self.cmds, self.diag = [], []
        self.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND,
                                 lambda m: self.cmds.append((time.monotonic(), m)),
                                 control_qos(1000))
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.diag.extend(m.status), 100)
        self.names = list(itf.side_names('elbow'))
        self.last_stamp = None

    def sample(self, theta=0.1, volts=3000.0):
        stamp = self.last_stamp = self.get_clock().now().to_msg()
        self.js.publish(joint_state(stamp, ['elbow'], [theta]))
        self.req.publish(muscle_command(stamp, self.names, (volts, 0.0, 1, 0), (1.0, 0.0)))


def _stamp_ns(msg):
    return itf.stamp_to_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)


def _call(ex, client, request, timeout_s=10.0):
    assert client.wait_for_service(timeout_sec=timeout_s), f'no {client.srv_name}'
    future = client.call_async(request)
    assert spin_until(ex, future.done, timeout_s), f'no answer from {client.srv_name}'
    return future.result()


@pytest.fixture(autouse=True)
def _heap_frozen():
    """Collect and freeze the heap (as test_safety_supervisor_node: short watchdogs here)."""
    gc.collect()
    gc.freeze()
    yield
    gc.unfreeze()


def _supervisor_rig(context, made, autostart=False, timeout_s=0.5):
    # 0.5 s watchdogs: these tests check the transitions, not the watchdogs (a loaded 2-core
    # machine stalls this one process for 100 ms at times)
    sup = SafetySupervisor(context=context, parameter_overrides=[
        Parameter('joint_state_timeout_s', value=timeout_s),
        Parameter('command_timeout_s', value=timeout_s),
        Parameter('voltage_step_max_v', value=1e4), Parameter('limits_peer', value=''),
        Parameter('autostart', value=autostart)])
    bench = _Bench(context)
    made += [sup, bench]
    ex = make_executor(context)
    ex.add_node(sup)
    ex.add_node(bench)
    return ex, sup, bench


def _since(bench, t):
    return [m for tr, m in bench.cmds if tr >= t]


def _mark(ex, bench):
    """Return how many commands the bench has once it got all that were sent before."""
    if bench.last_stamp is not None:          # the answer to its last sample has come
        spin_until(ex, lambda: any(m.header.stamp == bench.last_stamp
                                   for _, m in bench.cmds[-5:]), 2.0)
    spin_for(ex, 0.02)                         # and a tick's safe-state repeat, if any
    return len(bench.cmds)


def _after(bench, n):
    return [m for _, m in bench.cmds[n:]]


def test_supervisor_transitions_and_the_plant_gets_the_safe_state_unless_active(ros_nodes):
    context, made = ros_nodes
    ex, sup, bench = _supervisor_rig(context, made)
    assert sup.lifecycle_state == 'unconfigured' and sup.sup.state == 'INACTIVE'
    # unconfigured: no input is taken, and the plant gets the safe state every 10 ms
    t0 = time.monotonic()
    spin_for(ex, 0.3, bench.sample)
    unconfigured = _since(bench, t0)
    assert len(unconfigured) >= 5 and all(is_safe_command(m) for m in unconfigured)
    assert sup.sup._joint_rx_s is None                     # not subscribed yet
    assert spin_until(ex, lambda: any(s.name.endswith(': safety') for s in bench.diag), 5.0)
    warn = [s for s in bench.diag if s.name.endswith(': safety')]
    assert warn[-1].level == DiagnosticStatus.WARN and 'unconfigured' in warn[-1].message
    # configure: subscribed, still the safe state (inactive), answering each request safely
    assert sup.trigger_configure() == SUCCESS and sup.lifecycle_state == 'inactive'
    t1 = time.monotonic()
    n1 = _mark(ex, bench)
    spin_for(ex, 0.3, bench.sample)
    inactive = _after(bench, n1)
    assert len(inactive) >= 20 and all(is_safe_command(m) for m in inactive)
    # activate: commands pass
    assert sup.trigger_activate() == SUCCESS and sup.lifecycle_state == 'active'
    assert spin_until(ex, lambda: any(m.voltage_v[0] == 3000.0 for m in _since(bench, t1)),
                      5.0, bench.sample), 'no command passed once active'
    assert sup.sup.state == 'RUNNING'
    # deactivate: the safe state goes out in the transition, then for every later sample
    spin_for(ex, 0.1, bench.sample)
    # the bench has every command sent so far once it has the answer to its last sample
    assert spin_until(ex, lambda: any(m.header.stamp == bench.last_stamp
                                      for _, m in bench.cmds[-5:]), 5.0)
    t_d_ns = sup.get_clock().now().nanoseconds
    n_before = len(bench.cmds)
    last_stamp = _stamp_ns(bench.cmds[-1][1])
    t_call = time.monotonic()
    assert sup.trigger_deactivate() == SUCCESS and sup.lifecycle_state == 'inactive'
    assert spin_until(ex, lambda: len(bench.cmds) > n_before, 5.0)
    first = bench.cmds[n_before][1]
    print(f'\ndeactivate -> safe state: first command received '
          f'{1e3 * (bench.cmds[n_before][0] - t_call):.1f} ms after the call, stamped '
          f'{1e-6 * (_stamp_ns(first) - t_d_ns):+.1f} ms from it (bound '
          f'{1e3 * SAFE_BOUND_S:.0f} ms on stamps)')
    assert is_safe_command(first), 'the first command after deactivate is not the safe state'
    assert last_stamp <= _stamp_ns(first) <= t_d_ns + int(SAFE_BOUND_S * 1e9)
    spin_for(ex, 0.3, bench.sample)
    after = [m for _, m in bench.cmds[n_before:]]
    late = [m for m in after if _stamp_ns(m) > t_d_ns + int(SAFE_BOUND_S * 1e9)]
    assert len(late) >= 20 and all(is_safe_command(m) for m in late)
    stamps = [_stamp_ns(m) for _, m in bench.cmds]
    assert stamps == sorted(stamps), 'muscle_command stamps went back'
    assert sup.sup.trip_reason is None                     # a deactivate is no fault
    # activate again: it waits for fresh inputs, then commands pass again
    t2 = time.monotonic()
    assert sup.trigger_activate() == SUCCESS
    assert spin_until(ex, lambda: any(m.voltage_v[0] == 3000.0 for m in _since(bench, t2)),
                      5.0, bench.sample), 'no command passed after activating again'
    # cleanup: unsubscribed, safe state; configure + activate again works
    assert sup.trigger_deactivate() == SUCCESS and sup.trigger_cleanup() == SUCCESS
    assert sup.lifecycle_state == 'unconfigured'
    n3 = _mark(ex, bench)
    spin_for(ex, 0.2, bench.sample)
    assert _after(bench, n3) and all(is_safe_command(m) for m in _after(bench, n3))
    assert sup.trigger_configure() == SUCCESS and sup.trigger_activate() == SUCCESS
    t4 = time.monotonic()
    assert spin_until(ex, lambda: any(m.voltage_v[0] == 3000.0 for m in _since(bench, t4)),
                      5.0, bench.sample)
    # shutdown from active: the safe state at once, and it stays
    spin_for(ex, 0.05, bench.sample)
    n_before = _mark(ex, bench)
    assert sup.trigger_shutdown() == SUCCESS and sup.lifecycle_state == 'finalized'
    spin_for(ex, 0.2, bench.sample)
    assert bench.cmds[n_before:] and all(is_safe_command(m) for _, m in bench.cmds[n_before:])


def test_a_trip_latches_through_deactivate_and_activate_and_the_reset_service_leaves_it(ros_nodes):
    context, made = ros_nodes
    ex, sup, bench = _supervisor_rig(context, made, autostart=True)
    assert sup.lifecycle_state == 'active'
    reset = bench.create_client(Trigger, '/safety_supervisor/reset')
    res = _call(ex, reset, Trigger.Request())
    assert res.success and 'nothing to reset' in res.message
    spin_for(ex, 0.3, bench.sample)
    spin_for(ex, 0.8)                                         # silence: it trips
    assert sup.sup.state == 'TRIPPED'
    res = _call(ex, reset, Trigger.Request())
    assert not res.success and 'no fresh joint state' in res.message
    assert sup.trigger_deactivate() == SUCCESS and sup.trigger_activate() == SUCCESS
    assert sup.sup.state == 'TRIPPED'                      # a transition does not clear it
    n0 = _mark(ex, bench)
    spin_for(ex, 0.2, bench.sample)
    assert _after(bench, n0) and all(is_safe_command(m) for m in _after(bench, n0))
    for _ in range(20):                  # fresh inputs, still asking 3000 V: refused, saying so
        spin_for(ex, 0.05, bench.sample)
        res = _call(ex, reset, Trigger.Request())
        if 'no fresh' not in res.message:
            break
    assert not res.success and 'still ask for voltage' in res.message, res.message
    for _ in range(20):            # fresh inputs asking 0 V (the controller saw it): it works
        spin_for(ex, 0.05, lambda: bench.sample(volts=0.0))
        res = _call(ex, reset, Trigger.Request())
        if res.success:
            break
    assert res.success and 'commands pass again' in res.message, res.message
    t1 = time.monotonic()
    assert spin_until(ex, lambda: any(m.voltage_v[0] == 3000.0 for m in _since(bench, t1)),
                      5.0, bench.sample)


def test_change_state_over_the_service_and_an_impossible_transition_does_not_kill_it(ros_nodes):
    context, made = ros_nodes
    ex, sup, bench = _supervisor_rig(context, made)
    change = bench.create_client(ChangeState, '/safety_supervisor/change_state')
    get = bench.create_client(GetState, '/safety_supervisor/get_state')
    # activate while unconfigured: rcl has no such transition; refused, the node lives
    res = _call(ex, change, ChangeState.Request(
        transition=Transition(id=Transition.TRANSITION_ACTIVATE)))
    assert not res.success
    assert _call(ex, get, GetState.Request()).current_state.label == 'unconfigured'
    for tid, label in ((Transition.TRANSITION_CONFIGURE, 'inactive'),
                       (Transition.TRANSITION_ACTIVATE, 'active'),
                       (Transition.TRANSITION_DEACTIVATE, 'inactive')):
        assert _call(ex, change, ChangeState.Request(transition=Transition(id=tid))).success
        assert _call(ex, get, GetState.Request()).current_state.label == label


def _free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _bridge(context, made, port, **params):
    overrides = {'device_host': '127.0.0.1', 'device_port': port, 'autostart': False,
                 'hello_timeout_s': 0.3, 'diagnostics_period_s': 0.1, **params}
    bridge = HardwareBridge(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in overrides.items()])
    made.append(bridge)
    return bridge


class _Commander(Node):
    """Send muscle_command (as the supervisor would); record joint states and diagnostics."""

    def __init__(self, context):
        super().__init__('commander', context=context)
        self.pub = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, CONTROL_QOS)
        self.theta, self.diag = [], []
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES,
                                 lambda m: self.theta.append(m.position[0]), CONTROL_QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.diag.extend(
                                     s for s in m.status if s.name.endswith(': device')), 100)

    def command(self, volts=2000.0, clutch=1.0):
        self.pub.publish(muscle_command(self.get_clock().now().to_msg(),
                                        list(itf.side_names('elbow')),
                                        (volts, 0.0, int(clutch), 0), (0.0, 0.0)))


def test_bridge_configure_fails_without_a_device_says_why_and_works_when_retried(
        ros_nodes, device_key):
    context, made = ros_nodes
    port = _free_udp_port()
    key_file, key = device_key
    # the device without its own sequencing checks (the probe steps to 2000 V with the clutch):
    # this test checks the transitions, test_device_guard the device's limits
    relaxed = {'key': key, 'tau_eng_s': 0.0, 'dV_trip_V': 8000.0}
    # a loaded 2-core machine stalls this one process (bridge, fake device, probe) for a few
    # 100 ms at times: the link and the device's watchdog get the slack (two busy loops failed
    # it 4 times in 10 with the defaults' 0.1 s and 0.5 s); what is asserted is the messages
    # (and the bridge's own slew check off: it checks what the commander sends, below)
    bridge = _bridge(context, made, port, hello_timeout_s=2.0, link_timeout_s=1.0,
                     device_key_file=key_file, voltage_step_max_v=8000.0)
    probe = _Commander(context)
    made.append(probe)
    ex = make_executor(context)
    ex.add_node(bridge)
    ex.add_node(probe)
    assert bridge.trigger_configure() == FAILURE
    assert bridge.lifecycle_state == 'unconfigured' and bridge.client is None
    assert f'no device at 127.0.0.1:{port}' in bridge.configure_error
    assert spin_until(ex, lambda: any(s.level == DiagnosticStatus.ERROR and 'no device'
                                      in s.message for s in probe.diag), 5.0)
    with FakeDevice(bind_addr=('127.0.0.1', port), watchdog_s=2.0, **relaxed) as dev:
        assert dev.address[1] == port
        assert bridge.trigger_configure() == SUCCESS          # retried: the device answers
        assert bridge.lifecycle_state == 'inactive' and bridge.configure_error is None
        # inactive: samples are published, commands are not forwarded
        n = len(probe.theta)
        assert spin_until(ex, lambda: len(probe.theta) > n + 50, 30.0, probe.command)
        assert bridge.n_dropped_inactive > 0 and dev.applied[0] == 0.0
        probe.diag.clear()
        assert spin_until(ex, lambda: any(s.level == DiagnosticStatus.WARN and 'inactive'
                                          in s.message for s in probe.diag), 5.0)
        # active: forwarded once a safe command came (the device applies the voltage),
        # diagnostics OK with the latency
        assert bridge.trigger_activate() == SUCCESS
        # safe commands until the bridge is armed, as a supervisor does once it is told
        # LINK_RESTARTED (one safe command among a stream of energised ones can be pushed
        # out of the bridge's keep-last-10 queue before it is taken)
        assert spin_until(ex, lambda: bridge._armed, 10.0,
                          lambda: probe.command(volts=0.0, clutch=0.0))
        assert spin_until(ex, lambda: dev.applied[0] == 2000.0, 10.0, probe.command), \
            (f'the device did not apply the command: {dev.applied}, status {dev.status}; the '
             f'bridge armed {bridge._armed}, refused {bridge.n_refused}, held {bridge.n_held}, '
             f'faults {bridge._faults}')
        probe.diag.clear()
        assert spin_until(ex, lambda: any(s.level == DiagnosticStatus.OK
                                          for s in probe.diag), 5.0, probe.command)
        ok = [s for s in probe.diag if s.level == DiagnosticStatus.OK][-1]
        values = {kv.key: kv.value for kv in ok.values}
        assert values['link'] == 'up' and values['lifecycle_state'] == 'active'
        assert 0.0 < float(values['round_trip_latency_s']) < 5.0
        assert float(values['loss']) >= 0.0 and values['status'] == ''
        # deactivate: one safe COMMAND at once; later commands are dropped
        assert bridge.trigger_deactivate() == SUCCESS
        assert spin_until(ex, lambda: dev.applied[0] == 0.0, 5.0, probe.command), \
            f'the device still applies {dev.applied} after deactivate'
        spin_for(ex, 0.1, probe.command)
        assert dev.applied[0] == 0.0
        assert bridge.trigger_cleanup() == SUCCESS and bridge.client is None
    # a link that goes down while configured is an ERROR on /diagnostics
    with FakeDevice(bind_addr=('127.0.0.1', port), watchdog_s=0.5, **relaxed) as dev:
        assert bridge.trigger_configure() == SUCCESS
    probe.diag.clear()
    assert spin_until(ex, lambda: any(s.level == DiagnosticStatus.ERROR and 'link down'
                                      in s.message for s in probe.diag), 5.0)
    for n in (bridge, probe):
        ex.remove_node(n)


def test_composed_bringup_drives_the_transitions_and_retries_a_failed_configure(
        ros_nodes, device_key):
    context, made = ros_nodes
    port = _free_udp_port()
    key_file, key = device_key
    specs = bringup.parse_graph({'nodes': [
        {'executable': 'hardware_bridge', 'parameters': {'device_port': port,
                                                         'hello_timeout_s': 0.2,
                                                         'device_key_file': key_file}},
        {'executable': 'safety_supervisor', 'parameters': {'limits_peer': ''}},
        {'executable': 'safety_supervisor', 'name': 'manual',
         'parameters': {'limits_peer': '', 'autostart': False}}]})[1]
    graph = bringup.ComposedGraph(specs, context=context)
    try:
        bridge, sup = graph.nodes[0], graph.nodes[1]
        assert sup.lifecycle_state == 'active'
        assert graph.nodes[2].lifecycle_state == 'unconfigured'   # its own autostart: false
        assert bridge.lifecycle_state == 'unconfigured'           # no device: reported
        assert 'no device' in bridge.configure_error
        with FakeDevice(bind_addr=('127.0.0.1', port), watchdog_s=0.5, key=key):
            graph.spin(until=lambda: bridge.lifecycle_state == 'active', duration_s=10.0)
            assert bridge.lifecycle_state == 'active'          # bringup asked again
    finally:
        graph.stop()
    assert sup.lifecycle_state == 'finalized'


def test_a_stopped_graph_leaves_the_dds_graph_while_its_process_lives(fresh_domain):
    # a composed graph that was spun, stopped and its context shut down must leave the DDS
    # graph at once: the executor's wait generator and rclpy's lifecycle state machine kept
    # its nodes' handles, and a whole fused graph (its supervisor a muscle_command publisher)
    # stayed discoverable for the rest of a test process; later tests on a domain of the
    # same id tripped their second-publisher checks on it (a full-suite run, 7 tests)
    import rclpy
    from rclpy.context import Context
    graph_ctx = Context()
    rclpy.init(context=graph_ctx, domain_id=fresh_domain)
    specs = bringup.parse_graph({'nodes': [
        {'executable': 'joint_sim'},
        {'executable': 'safety_supervisor', 'parameters': {'limits_peer': ''}}]})[1]
    graph = bringup.ComposedGraph(specs, context=graph_ctx, fused=True)
    sup = graph.node('safety_supervisor')
    graph.spin(duration_s=0.5)
    graph.stop()
    rclpy.try_shutdown(context=graph_ctx)
    assert sup.lifecycle_state == 'finalized'        # still readable after destroy
    probe_ctx = Context()
    rclpy.init(context=probe_ctx, domain_id=fresh_domain)
    probe = Node('leftover_probe', context=probe_ctx)
    try:
        # what discovery finds in 3 s (a leftover is found in well under 1 s here; a slower
        # discovery on a loaded machine can only hide one, never invent one)
        t_end = time.monotonic() + 3.0
        found = []
        while time.monotonic() < t_end and not found:
            found = [n for n in probe.get_node_names() if n != 'leftover_probe']
            time.sleep(0.1)
        assert not found, f'nodes of the stopped graph are still in the DDS graph: {found}'
    finally:
        probe.destroy_node()
        rclpy.try_shutdown(context=probe_ctx)


def test_trainer_retrain_service_answers_the_refusal_reason(ros_nodes):
    context, made = ros_nodes
    trainer = Trainer(context=context, parameter_overrides=[
        Parameter('target_node', value='')])
    client = Node('client', context=context)
    made += [trainer, client]
    ex = make_executor(context)
    ex.add_node(trainer)
    ex.add_node(client)
    retrain = client.create_client(Trigger, '/trainer/retrain')
    res = _call(ex, retrain, Trigger.Request())
    assert not res.success and 'parameter bag is empty' in res.message
    trainer.set_parameters([Parameter('bag', value='/nonexistent/bag')])
    res = _call(ex, retrain, Trigger.Request())
    assert not res.success and 'training failed' in res.message and 'nonexistent' in res.message
    assert 'retrain' not in trainer._parameters               # a service, not a parameter
    for n in (trainer, client):
        ex.remove_node(n)
