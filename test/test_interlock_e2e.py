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
The no-model interlock end to end: a real ff+fb graph started by bringup, in every layout.

Nothing tells the safety supervisor the mode but bringup (from the controllers' ``mode``).
While ``feedforward`` has no model every ``muscle_command`` is the safe state (0 V, clutches
released), the joint stays at rest, the supervisor's ``/diagnostics`` status is
``INTERLOCK`` naming the missing model and ``~/reset`` is refused naming it; a model pushed
to ``feedforward`` by SetParameters (as the trainer does) releases it: the joint moves under
control, no command before the push left the safe state, and the FeedforwardState names the
model.  One graph per layout; each prints what it measured (``-s`` shows it).
"""

import json
import math
import os
import time

from conftest import is_safe_command
from diagnostic_msgs.msg import DiagnosticArray
from hasel_ssm_interfaces.msg import FeedforwardState, MuscleCommand
from hasel_ssm_ros import bringup
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.model.slow_manifold import MODEL_TYPE
from hasel_ssm_ros.nodes.common import CONTROL_QOS, control_qos, make_executor
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

GRAPH = {'nodes': [
    {'executable': 'joint_sim', 'parameters': {'seed': 1}},
    {'executable': 'reference', 'parameters': {'kind': 'sine', 'amplitude_rad': 0.35,
                                               'frequency_hz': 0.5}},
    {'executable': 'feedforward'},                       # no model
    {'executable': 'pi_feedback', 'parameters': {'mode': 'ff+fb', 'kp': 25000.0,
                                                 'ki': 150000.0}},
    {'executable': 'clutch_scheduler', 'parameters': {'mode': 'ff+fb'}},
    # no mode here: bringup gives it the controllers'; watchdogs loose for a busy machine
    {'executable': 'safety_supervisor', 'parameters': {'joint_state_timeout_s': 0.5,
                                                       'command_timeout_s': 0.5}},
]}
MODEL_JSON = json.dumps({'coefficients': [0.0, 1.2e-4, 0.0, 1e-13], 'u_min': -8000.0,
                         'u_max': 8000.0, 'input_unit': 'V', 'output_unit': 'rad'})
"""A monotone joint model V -> rad (about 0.35 rad at 2.8 kV), as the trainer would push."""
SAFETY = '/safety_supervisor: safety'


def _stamp_ns(m):
    return itf.stamp_to_ns(m.header.stamp.sec, m.header.stamp.nanosec)


class _Probe(Node):
    """Watch muscle_command, feedforward, joint_states, /diagnostics; call the services."""

    def __init__(self, context):
        super().__init__('interlock_probe', context=context)
        self.cmds, self.ff, self.theta, self.status, self.requests = [], [], [], [], []
        self.create_subscription(
            MuscleCommand, itf.TOPIC_MUSCLE_REQUEST,
            lambda m: self.requests.append((_stamp_ns(m), is_safe_command(m))),
            control_qos(100000))
        self.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND,
                                 lambda m: self.cmds.append((_stamp_ns(m), is_safe_command(m))),
                                 control_qos(100000))
        self.create_subscription(FeedforwardState, itf.TOPIC_FEEDFORWARD,
                                 lambda m: self.ff.append((_stamp_ns(m), m.model_type)),
                                 control_qos(100000))
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES,
                                 lambda m: self.theta.append((_stamp_ns(m), m.position[0])),
                                 CONTROL_QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics', lambda d: self.status.extend(
            s for s in d.status if s.name == SAFETY), 100)
        self.reset = self.create_client(Trigger, '/safety_supervisor/reset')
        self.set_params = self.create_client(SetParameters, '/feedforward/set_parameters')

    def now_ns(self):
        return self.get_clock().now().nanoseconds


def _spin_until(ex, done, timeout_s, alive=lambda: True):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and not done():
        ex.spin_once(timeout_sec=0.01)
        assert alive(), 'a node of the graph died'
    return done()


def _call(ex, client, request, alive):
    assert _spin_until(ex, client.service_is_ready, 60.0, alive), client.srv_name
    future = client.call_async(request)
    assert _spin_until(ex, future.done, 30.0, alive), client.srv_name
    return future.result()


def _state(status):
    return {kv.key: kv.value for kv in status.values}.get('state')


SAFE_STATE_BOUND_NS = 20_000_000
"""The safety bound: the safe state within 20 ms of a fault (here: of the model's clearing)."""


def _check_the_interlock_end_to_end(ex, probe, layout, alive=lambda: True, slack_ns=0):
    # 1. no model: the plant gets nothing but the safe state, and is told why
    # and the probe has heard feedforward itself (its own discovery can lag the supervisor's
    # in the isolated layout: a CI run saw 300 commands and INTERLOCK before the first one)
    assert _spin_until(ex, lambda: sum(1 for s, _ in probe.cmds if s > 0) >= 300
                       and any(_state(s) == 'INTERLOCK' for s in probe.status)
                       and bool(probe.ff), 120.0, alive)
    reply = _call(ex, probe.reset, Trigger.Request(), alive)
    assert not reply.success and "the feedforward node has no model (model_type ''" in \
        reply.message, reply.message
    held = [s for s in probe.status if _state(s) == 'INTERLOCK'][-1]
    assert held.message.startswith('interlock: mode ff+fb: ') and 'model' in held.message
    assert {t for _, t in probe.ff} == {''}                # feedforward says it has none
    # 2. a model pushed as the trainer does: SetParameters on feedforward's `model`
    t_push = probe.now_ns()
    n_held = len(probe.cmds)
    request = SetParameters.Request(parameters=[ParameterMsg(name='model', value=ParameterValue(
        type=ParameterType.PARAMETER_STRING, string_value=MODEL_JSON))])
    result = _call(ex, probe.set_params, request, alive)
    assert result.results[0].successful, result.results[0].reason
    t_set = time.monotonic()

    def moved():
        return any(s > t_push and abs(th) > math.radians(5.0) for s, th in probe.theta[-200:])

    assert _spin_until(ex, moved, 60.0, alive), 'the joint did not move with the model'
    unsafe = [s for s, safe in probe.cmds if not safe]
    assert unsafe and min(unsafe) > t_push       # nothing left the safe state before the push
    assert all(safe for s, safe in probe.cmds if s <= t_push)
    first_unsafe = min(unsafe)
    assert {t for s, t in probe.ff if s >= first_unsafe} == {MODEL_TYPE}
    held_cmds = [c for c in probe.cmds[:n_held] if c[0] > 0]
    release_ms = (first_unsafe - t_push) * 1e-6
    print(f'\ninterlock e2e ({layout}): {len(held_cmds)} commands while held, all safe; '
          f'first command off the safe state {release_ms:.0f} ms after the push '
          f'(moved {time.monotonic() - t_set:.1f} s after the push was accepted)')
    reply = _call(ex, probe.reset, Trigger.Request(), alive)
    assert reply.success and 'nothing to reset' in reply.message, reply.message
    # 3. the model cleared while the joint runs: from the first FeedforwardState without a
    # model on (composed: that very sample; isolated: within the safety bound, since that
    # state reaches the supervisor over its own topic and may come a sample after the muscle
    # request of the same stamp), nothing but the safe state, although the controllers still
    # ask for voltage (the PI through the scheduler's cooldown)
    request.parameters[0].value.string_value = ''
    assert _call(ex, probe.set_params, request, alive).results[0].successful
    assert _spin_until(ex, lambda: any(t == '' for s, t in probe.ff if s > first_unsafe),
                       30.0, alive)
    t_clear = min(s for s, t in probe.ff if s > first_unsafe and t == '')
    n = len(probe.cmds)
    assert _spin_until(ex, lambda: len(probe.cmds) > n + 300, 60.0, alive)
    late = [s for s, safe in probe.cmds if s >= t_clear and not safe]
    after = [safe for s, safe in probe.cmds if s >= t_clear + slack_ns]
    asked = [safe for s, safe in probe.requests if s >= t_clear]
    assert after and all(after), (layout, [(s - t_clear) * 1e-6 for s in late][:20])
    print(f'  model cleared: {len(after)} commands after, all safe; {asked.count(False)} of '
          f'{len(asked)} requests after it were not the safe state; '
          f'{len(late)} commands off the safe state after it (the last '
          f'{max([(s - t_clear) * 1e-6 for s in late], default=0.0):.1f} ms after)')


@pytest.mark.parametrize('layout', ['composed', 'fused'])
def test_composed_ff_graph_holds_the_safe_state_without_a_model_until_one_is_pushed(
        fresh_domain, layout):
    _, specs = bringup.parse_graph(dict(GRAPH, layout=layout))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    try:
        graph = bringup.ComposedGraph(specs, context=context, fused=layout == 'fused')
        assert graph.node('safety_supervisor').interlock.mode == 'ff+fb'   # bringup told it
        probe = _Probe(context)
        graph.executor.add_node(probe)
        try:
            _check_the_interlock_end_to_end(graph.executor, probe, layout)
        finally:
            graph.executor.remove_node(probe)
            probe.destroy_node()
            graph.stop()
    finally:
        rclpy.try_shutdown(context=context)


def test_isolated_ff_graph_holds_the_safe_state_without_a_model_until_one_is_pushed(
        fresh_domain):
    _, specs = bringup.parse_graph(GRAPH)
    graph = bringup.IsolatedGraph(specs, env=dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain)))
    sup = next(s for s in graph.specs if s.executable == 'safety_supervisor')
    assert sup.parameters['mode'] == 'ff+fb'                 # bringup passes it on
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    probe = _Probe(context)
    ex = make_executor(context)
    ex.add_node(probe)
    graph.start()
    try:
        _check_the_interlock_end_to_end(ex, probe, 'isolated', alive=lambda: graph.poll() is None,
                                        slack_ns=SAFE_STATE_BOUND_NS)
    finally:
        statuses = graph.stop()
        ex.remove_node(probe)
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
    assert statuses == [0] * len(specs)
