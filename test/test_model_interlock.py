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

"""The no-model interlock: in an ff mode the supervisor holds the safe state without a model."""

import time

from conftest import is_safe_command
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hasel_ssm_interfaces.msg import FeedforwardState, MuscleCommand
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.supervisor import CONTROLLER_MODES, FF_MODES, ModelInterlock
from hasel_ssm_ros.nodes.common import (CONTROL_QOS, control_qos, feedforward_state,
                                        joint_state, make_executor, muscle_command)
from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
from hypothesis import given, settings, strategies as st
import pytest
from rcl_interfaces.msg import Log
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(CONTROLLER_MODES),
       st.lists(st.sampled_from(['', 'slow_manifold', 'rate_aware_first_order_lag']),
                max_size=8))
def test_the_interlock_holds_in_ff_modes_until_the_last_feedforward_names_a_model(mode,
                                                                                  types):
    lock = ModelInterlock(mode)
    for model_type in types:
        was = lock.reason
        changed = lock.on_feedforward(model_type)
        assert changed == (was != lock.reason)
    want = mode in FF_MODES and (not types or types[-1] == '')
    assert lock.engaged == want
    assert (lock.reason is not None) == want
    if want:
        assert lock.reason.startswith(f'mode {mode}:') and 'model' in lock.reason


def test_an_unknown_mode_is_refused_naming_the_parameter():
    with pytest.raises(ValueError, match=r'parameter mode must be one of'):
        ModelInterlock('feedforward')


class _Bench(Node):
    """Play the plant, the controller and the feedforward node; record what comes back."""

    def __init__(self, context):
        super().__init__('bench', context=context)
        self.js = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
        self.req = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST, CONTROL_QOS)
        self.ff = self.create_publisher(FeedforwardState, itf.TOPIC_FEEDFORWARD, CONTROL_QOS)
        self.cmds, self.diag, self.log = [], [], []
        self.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, self.cmds.append,
                                 control_qos(10000))
        self.create_subscription(DiagnosticArray, '/diagnostics', self.diag.append, 100)
        self.create_subscription(Log, '/rosout', self.log.append, 100)
        self.names = list(itf.side_names('elbow'))
        self.model_type = None          # None: send no feedforward
        self.sent = []                  # (stamp in ns, model_type in force when sent)

    def sample(self):
        stamp = self.get_clock().now().to_msg()
        self.sent.append((itf.stamp_to_ns(stamp.sec, stamp.nanosec), self.model_type))
        self.js.publish(joint_state(stamp, ['elbow'], [0.1]))
        if self.model_type is not None:
            self.ff.publish(feedforward_state(stamp, 'elbow', 'rad', 0.1, 0.0, 3000.0,
                                              self.model_type))
        self.req.publish(muscle_command(stamp, self.names, (3000.0, 0.0, 1, 0), (1.0, 0.0)))


def _spin(ex, seconds, each=None, until=None):
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end and not (until is not None and until()):
        if each is not None:
            each()
        ex.spin_once(timeout_sec=0.001)


def _values(status):
    return {kv.key: kv.value for kv in status.values}


def _last_status(bench, name='/safety_supervisor: safety'):
    found = [s for d in bench.diag for s in d.status if s.name == name]
    return found[-1] if found else None


def _stamp_ns(m):
    return itf.stamp_to_ns(m.header.stamp.sec, m.header.stamp.nanosec)


@pytest.fixture()
def rig(fresh_domain):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    sup = SafetySupervisor(context=context, parameter_overrides=[
        Parameter('mode', value='ff+fb'), Parameter('limits_peer', value=''),
        Parameter('joint_state_timeout_s', value=0.5),
        Parameter('command_timeout_s', value=0.5), Parameter('voltage_step_max_v', value=1e4)])
    bench = _Bench(context)
    ex = make_executor(context)
    ex.add_node(sup)
    ex.add_node(bench)
    yield ex, sup, bench
    for n in (sup, bench):
        ex.remove_node(n)
        n.destroy_node()
    rclpy.try_shutdown(context=context)


def test_ff_mode_without_a_model_never_leaves_the_safe_state_and_says_why(rig):
    ex, sup, bench = rig
    _spin(ex, 5.0, until=lambda: bench.count_subscribers(itf.TOPIC_FEEDFORWARD) >= 1
          and bench.count_publishers(itf.TOPIC_MUSCLE_COMMAND) >= 1)
    _spin(ex, 0.3, bench.sample)                      # no feedforward at all yet
    bench.model_type = ''
    _spin(ex, 0.7, bench.sample)                      # a feedforward node without a model
    _spin(ex, 0.2)
    # the reason travels on /rosout and /diagnostics (a status every second): wait for both
    # (a busy host delays them; ci17 under two busy loops had the log line but no status
    # yet), sending nothing

    def told():
        status = [s for d in bench.diag for s in d.status
                  if s.name == '/safety_supervisor: safety' and 'has no model' in s.message]
        return status and any("the feedforward node has no model (model_type ''" in r.msg
                              for r in bench.log)

    _spin(ex, 5.0, until=told)
    assert sup.sup.state == 'INACTIVE' and sup.interlock.engaged
    answers = [m for m in bench.cmds if _stamp_ns(m) > 0]
    assert len(answers) > 20 and all(is_safe_command(m) for m in bench.cmds)  # nothing but safe
    # it says why: the log line, its /diagnostics status and the ~/reset refusal
    assert any("the feedforward node has no model (model_type ''" in r.msg for r in bench.log)
    status = [s for d in bench.diag for s in d.status if s.name == '/safety_supervisor: safety']
    assert status and status[-1].level == DiagnosticStatus.WARN
    assert 'has no model' in status[-1].message and 'mode ff+fb' in status[-1].message
    # the state names the interlock, not the lifecycle's INACTIVE (issue 13: tell them apart)
    assert _values(status[-1])['state'] == 'INTERLOCK'
    assert status[-1].message.startswith('interlock: mode ff+fb')
    assert 'has no model' in _values(status[-1])['interlock']
    ok, why = sup.reset()
    assert not ok and why.startswith('cannot reset: mode ff+fb: the feedforward node has no '
                                     'model')
    # a model comes in force: the supervisor leaves the safe state as usual (fresh inputs)
    bench.model_type = 'slow_manifold'
    n_before = len(bench.cmds)
    _spin(ex, 3.0, bench.sample, until=lambda: any(
        m.voltage_v[0] > 0.0 for m in bench.cmds[n_before:]))
    assert sup.sup.state == 'RUNNING' and not sup.interlock.engaged
    running = [m for m in bench.cmds[n_before:] if not is_safe_command(m)]
    # the clutch engages first and gets no voltage for tau_eng (issue 24 finding 5), then it does
    assert running and running[0].voltage_v[0] == 0.0 and running[0].clutch_engaged[0]
    assert any(m.voltage_v[0] > 0.0 for m in running)
    with_model = {s for s, t in bench.sent if t == 'slow_manifold'}
    assert all(_stamp_ns(m) in with_model for m in bench.cmds if not is_safe_command(m))
    # the release is said on /rosout and /diagnostics: wait for both, still sampling
    _spin(ex, 5.0, bench.sample, until=lambda: any(
        'the no-model interlock lets go' in r.msg for r in bench.log) and _last_status(bench)
        is not None and _values(_last_status(bench))['interlock'] == 'released')
    assert any('the no-model interlock lets go' in r.msg for r in bench.log)
    last = _last_status(bench)        # the status of the release: no longer INTERLOCK
    assert _values(last)['state'] in ('WAITING', 'RUNNING')
    assert _values(last)['interlock'] == 'released'
    # the model is cleared again: back to the safe state within a few samples
    bench.model_type = ''
    t0 = time.monotonic()
    _spin(ex, 3.0, bench.sample, until=lambda: sup.interlock.engaged)
    assert sup.interlock.engaged
    t_clear = bench.sent[-1][0]
    print(f'\nmodel cleared -> interlock engaged {1e3 * (time.monotonic() - t0):.1f} ms after '
          'the first feedforward without a model was sent')
    # the commands answering samples after the clear: wait until some came (ci23 under two
    # busy loops had none within a fixed 0.4 s), then every one is safe
    _spin(ex, 0.3, bench.sample)
    _spin(ex, 5.0, bench.sample, until=lambda: sum(
        _stamp_ns(m) > t_clear for m in bench.cmds) >= 20)
    after = [m for m in bench.cmds if _stamp_ns(m) > t_clear]
    assert after and all(is_safe_command(m) for m in after)
    assert sup.sup.state == 'INACTIVE'


@pytest.mark.parametrize('mode', ['fb', ''])
def test_without_an_ff_mode_no_feedforward_is_needed(fresh_domain, mode):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    sup = SafetySupervisor(context=context, parameter_overrides=[
        Parameter('mode', value=mode), Parameter('limits_peer', value=''),
        Parameter('joint_state_timeout_s', value=0.5),
        Parameter('command_timeout_s', value=0.5), Parameter('voltage_step_max_v', value=1e4)])
    bench = _Bench(context)
    ex = make_executor(context)
    ex.add_node(sup)
    ex.add_node(bench)
    try:
        _spin(ex, 5.0, until=lambda: bench.count_publishers(itf.TOPIC_MUSCLE_COMMAND) >= 1
              and bench.count_subscribers(itf.TOPIC_MUSCLE_REQUEST) >= 1)
        _spin(ex, 3.0, bench.sample, until=lambda: any(not is_safe_command(m) for m in bench.cmds))
        assert sup.sup.state == 'RUNNING' and not sup.interlock.engaged
        assert bench.count_subscribers(itf.TOPIC_FEEDFORWARD) == 0       # not even asked
    finally:
        for n in (sup, bench):
            ex.remove_node(n)
            n.destroy_node()
        rclpy.try_shutdown(context=context)


def test_the_diagnostics_tell_the_lifecycle_hold_from_the_interlock(fresh_domain):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    sup = SafetySupervisor(context=context, parameter_overrides=[
        Parameter('mode', value='ff'), Parameter('limits_peer', value=''),
        Parameter('autostart', value=False)])
    bench = _Bench(context)
    ex = make_executor(context)
    ex.add_node(sup)
    ex.add_node(bench)
    try:
        _spin(ex, 5.0, until=lambda: bench.count_subscribers('/diagnostics') >= 1
              and bench.count_publishers('/diagnostics') >= 1)
        # unconfigured AND no model: the lifecycle state leads, the interlock is named too
        _spin(ex, 3.0, until=lambda: _last_status(bench) is not None)
        first = _last_status(bench)
        assert _values(first)['state'] == 'INACTIVE'
        assert first.message.startswith('unconfigured (lifecycle)')
        assert _values(first)['interlock'].startswith('mode ff: no feedforward with a model')
        # active, the interlock alone holds: the state says INTERLOCK, the message why
        assert sup.trigger_configure() is not None and sup.lifecycle_state == 'inactive'
        assert sup.trigger_activate() is not None and sup.lifecycle_state == 'active'
        _spin(ex, 3.0, until=lambda: _values(_last_status(bench))['state'] == 'INTERLOCK')
        now = _last_status(bench)
        assert _values(now)['state'] == 'INTERLOCK' and now.level == DiagnosticStatus.WARN
        assert now.message == f'interlock: {sup.interlock.reason}'
        assert sup.sup.state == 'INACTIVE'      # the core holds, as for the lifecycle
        # deactivated again: the lifecycle leads again
        sup.trigger_deactivate()
        _spin(ex, 0.5)
        assert _values(_last_status(bench))['state'] == 'INACTIVE'
    finally:
        for n in (sup, bench):
            ex.remove_node(n)
            n.destroy_node()
        rclpy.try_shutdown(context=context)
