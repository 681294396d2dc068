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
The ``safety_supervisor`` node under random interleavings, over the real rclpy.

``test_supervisor_races.py`` searches the core; this machine searches the node around it,
where the parameter service (a reset, a clock switch) runs between the executor's other
callbacks: samples (sane, non-finite, out of bounds, of another joint, of another length),
requests (sane, non-finite, both clutches, malformed), answers that come before the sample
they answer (a lagging supervisor), resets and waits.  After every step, over every
``muscle_command`` received so far: 0 <= V <= V_max; no rise above dV_max over the previous
command of that muscle; never both clutches; no voltage on a released side; while it is
tripped, the last command out is the safe state; nothing but the safe state stamped with a
bad sample's stamp; an energised command carries its request's ramp gains; no callback
raised.
"""

import math
import time

from hasel_ssm_interfaces.msg import MuscleCommand
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.nodes.common import CONTROL_QOS, control_qos, joint_state, make_executor
from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
from hypothesis import settings, strategies as st
from hypothesis.stateful import initialize, rule, RuleBasedStateMachine
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

V_MAX_V = 8000.0
DV_MAX_V = 20.0
NAMES = list(itf.side_names('elbow'))


class _Bench(Node):
    def __init__(self, context):
        super().__init__('bench', context=context)
        self.js = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
        self.req = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST, CONTROL_QOS)
        self.cmds = []
        self.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, self.cmds.append,
                                 control_qos(1000))


class SupervisorNodeMachine(RuleBasedStateMachine):
    """Random interleavings of messages, parameter calls and time, on the node."""

    @initialize()
    def start(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=87)
        # 0.5 s timeouts: the steps here take milliseconds each, and a reset needs fresh
        # inputs (the watchdogs themselves are searched in the core's machine)
        self.sup = SafetySupervisor(context=self.context, parameter_overrides=[
            Parameter('voltage_step_max_v', value=DV_MAX_V),
            Parameter('joint_state_timeout_s', value=0.5),
            Parameter('command_timeout_s', value=0.5)])
        self.bench = _Bench(self.context)
        self.ex = make_executor(self.context)
        self.ex.add_node(self.sup)
        self.ex.add_node(self.bench)
        self.sent = 0                   # muscle_command messages the supervisor published
        publish = self.sup.pub.publish

        def counted(msg):
            self.sent += 1
            publish(msg)

        self.sup.pub.publish = counted
        self.stamp = None
        self.bad = set()                # stamps (ns) of the non-finite and out-of-bounds samples
        self.checked = 0
        self.last = (0.0, 0.0, 0.0, 0.0)
        self.log = []
        t_end = time.monotonic() + 5.0
        while self.bench.js.get_subscription_count() < 1 and time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=0.01)

    def teardown(self):
        """Destroy the nodes and the context of this example."""
        if getattr(self, 'ex', None) is None:
            return
        for n in (self.sup, self.bench):
            self.ex.remove_node(n)
            n.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def _progress(self):
        sup = self.sup
        return (sup.sup._joint_stamp_s, sup.sup._request_stamp_s,
                sum(sup.sup.ignored.values()), sup.reject.total)

    def _deliver(self, publish):
        """Publish, then spin until the supervisor has taken or refused it (0.5 s at most)."""
        before = self._progress()
        publish()
        t_end = time.monotonic() + 0.5
        while self._progress() == before and time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=0.001)
        self._check()

    def _sample(self, kind):
        self._sample_at(self.sup.get_clock().now().to_msg(), kind)

    def _sample_at(self, stamp, kind):
        names, pos = {'sane': (['elbow'], [0.1]), 'nan': (['elbow'], [math.nan]),
                      'out': (['elbow'], [1.5]), 'other': (['knee'], [0.1]),
                      'short': (['elbow'], [])}[kind]
        if kind in ('sane', 'nan', 'out'):
            self.stamp = stamp
        if kind in ('nan', 'out'):
            self.bad.add(itf.stamp_to_ns(stamp.sec, stamp.nanosec))
        self.log.append(f'sample {kind}')
        self._deliver(lambda: self.bench.js.publish(joint_state(stamp, names, pos)))

    def _request(self, v, side, kind):
        stamp = self.stamp or self.sup.get_clock().now().to_msg()
        clutch = {0: (1.0, 0.0), 1: (0.0, 1.0)}[side]
        volts = (v, 0.0) if side == 0 else (0.0, v)
        names = NAMES
        if kind == 'nan':
            volts = (math.nan, 0.0)
        elif kind == 'both':
            clutch = (1.0, 1.0)
        elif kind == 'short':
            volts = (v,)
        elif kind == 'names':
            names = NAMES[::-1]
        self.log.append(f'request {kind} {v:.0f} V side {side}')
        msg = MuscleCommand(name=list(names), voltage_v=list(volts),
                            clutch_engaged=[c == 1.0 for c in clutch], ramp_gain=[1.0, 0.0])
        msg.header.stamp = stamp
        self._deliver(lambda: self.bench.req.publish(msg))

    @rule(kind=st.sampled_from(['sane', 'sane', 'sane', 'nan', 'out']),
          reset_after_sample=st.booleans(), v=st.floats(0.0, V_MAX_V),
          side=st.sampled_from([0, 1]))
    def control_cycle(self, kind, reset_after_sample, v, side):
        """Deliver a sample and the controller's answer, maybe with a reset between them."""
        self._sample(kind)
        if reset_after_sample:
            self.reset()
        self._request(v, side, 'sane')

    @rule(kind=st.sampled_from(['sane', 'nan', 'out', 'other', 'short']))
    def sample(self, kind):
        self._sample(kind)

    @rule(kind=st.sampled_from(['sane', 'sane', 'nan', 'out']), v=st.floats(0.0, V_MAX_V),
          side=st.sampled_from([0, 1]))
    def answer_first(self, kind, v, side):
        """Deliver the controller's answer to a sample before the sample itself."""
        self.stamp = self.sup.get_clock().now().to_msg()
        if kind in ('nan', 'out'):                    # judged from the answer on
            self.bad.add(itf.stamp_to_ns(self.stamp.sec, self.stamp.nanosec))
        self.log.append('answer first:')
        self._request(v, side, 'sane')
        self._sample_at(self.stamp, kind)

    @rule(v=st.floats(0.0, V_MAX_V), side=st.sampled_from([0, 1]),
          kind=st.sampled_from(['sane', 'nan', 'both', 'short', 'names']))
    def request(self, v, side, kind):
        self._request(v, side, kind)

    @rule()
    def reset(self):
        ok, why = self.sup.reset()
        self.log.append(f'reset -> {ok} {why}')
        self._check()

    @rule()
    def switch_to_sim_time(self):
        res = self.sup.set_parameters([Parameter('use_sim_time', value=True)])[0]
        self.log.append(f'use_sim_time -> {res.successful}')
        assert not res.successful, 'use_sim_time switched at run time'
        assert not self.sup.get_clock().ros_time_is_active

    @rule(dt=st.sampled_from([0.002, 0.02, 0.08]))
    def wait(self, dt):
        t_end = time.monotonic() + dt
        while time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=0.001)
        self.log.append(f'wait {dt}')
        self._check()

    def _check(self):
        cmds = self.bench.cmds
        t_end = time.monotonic() + 1.0              # everything published has arrived
        while len(cmds) < self.sent and time.monotonic() < t_end:
            self.ex.spin_once(timeout_sec=0.001)
        for m in cmds[self.checked:]:
            v_r, v_l = m.voltage_v
            c_r, c_l = (float(c) for c in m.clutch_engaged)
            out = (v_r, v_l, c_r, c_l)
            if out != (0.0, 0.0, 0.0, 0.0):
                assert itf.stamp_of(m) not in self.bad, \
                    f'{out} answered a bad sample: {self.log[-10:]}'
                assert list(m.ramp_gain) == [1.0, 0.0], (list(m.ramp_gain), self.log[-10:])
            for v, prev in ((v_r, self.last[0]), (v_l, self.last[1])):
                assert 0.0 <= v <= V_MAX_V, (out, self.log[-10:])
                assert v - prev <= DV_MAX_V + 1e-9, f'{prev} V -> {v} V: {self.log[-10:]}'
            assert c_r in (0.0, 1.0) and c_l in (0.0, 1.0), out
            assert not (c_r and c_l), (out, self.log[-10:])
            assert c_r or v_r == 0.0, out
            assert c_l or v_l == 0.0, out
            self.last = out
        self.checked = len(cmds)
        if self.sup.sup.state == 'TRIPPED':
            t_end = time.monotonic() + 0.5          # the safe state is on its way out
            while self.last != (0.0, 0.0, 0.0, 0.0) and time.monotonic() < t_end:
                self.ex.spin_once(timeout_sec=0.001)
                if len(cmds) > self.checked:
                    self._check()
                    return
            assert self.last == (0.0, 0.0, 0.0, 0.0), f'tripped, not safe: {self.log[-10:]}'


# On 47ebd96 this machine found the reset race (issue 9 finding 1: 0 V -> 40 V right after a
# reset) after 58 examples in one run of 300; the core's machine finds it more surely.
SupervisorNodeMachine.TestCase.settings = settings(max_examples=40, stateful_step_count=25,
                                                   deadline=None)
TestSupervisorNodeMachine = SupervisorNodeMachine.TestCase
