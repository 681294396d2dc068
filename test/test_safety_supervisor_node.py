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

"""The safety_supervisor node: watchdog trip, /diagnostics, latch and reset over rclpy."""

import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.nodes.common import CONTROL_QOS, joint_state, make_executor
from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState


class _Bench(Node):
    """Play the plant and the controller; record what the supervisor sends."""

    def __init__(self, context):
        super().__init__('bench', context=context)
        self.js = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
        self.req = self.create_publisher(JointState, itf.TOPIC_MUSCLE_REQUEST, CONTROL_QOS)
        self.cmds, self.diag = [], []
        self.create_subscription(JointState, itf.TOPIC_MUSCLE_COMMAND,
                                 lambda m: self.cmds.append((time.monotonic(), m)),
                                 CONTROL_QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.diag.append(m), 10)
        self.names = list(itf.side_names('elbow'))

    def sample(self, theta=0.1, volts=3000.0):
        stamp = self.get_clock().now().to_msg()
        self.js.publish(joint_state(stamp, ['elbow'], [theta]))
        self.req.publish(joint_state(stamp, self.names, (1.0, 0.0), (1.0, 0.0),
                                     (volts, 0.0)))


@pytest.fixture()
def rig():
    """
    Return (executor, supervisor, bench) on an isolated domain.

    The watchdog timeouts are 0.1 s: the tests here check what a trip does, not how fast
    (the bound is asserted in the fault-injection tests). A 20 ms timeout made these tests
    trip or refuse a reset on scheduling gaps of a loaded 2-core machine (seen in CI).
    """
    timeout_s = 0.1
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=89)
    sup = SafetySupervisor(context=context, parameter_overrides=[
        Parameter('joint_state_timeout_s', value=timeout_s),
        Parameter('command_timeout_s', value=timeout_s), Parameter('dV_max_V', value=1e4)])
    bench = _Bench(context)
    ex = make_executor(context)
    ex.add_node(sup)
    ex.add_node(bench)
    yield ex, sup, bench
    for n in (sup, bench):
        ex.remove_node(n)
        n.destroy_node()
    rclpy.try_shutdown(context=context)


def _spin(ex, seconds, each=None):
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        if each is not None:
            each()
        ex.spin_once(timeout_sec=0.001)


def test_silence_trips_to_the_safe_state_reports_it_and_latches(rig):
    ex, sup, bench = rig
    _spin(ex, 0.5, bench.sample)
    assert sup.sup.state == 'RUNNING'
    assert any(m.effort[0] > 0.0 for _, m in bench.cmds)          # commands passed
    t_stop = time.monotonic()
    _spin(ex, 0.5)                                                   # the controller dies
    assert sup.sup.state == 'TRIPPED' and 'stale' in sup.sup.trip_reason
    safe = [(t, m) for t, m in bench.cmds if t > t_stop and m.effort[0] == 0.0
            and m.position[0] == 0.0]
    assert safe and safe[0][0] - t_stop < 0.5                       # the safe state went out
    errors = [s for d in bench.diag for s in d.status if s.level == DiagnosticStatus.ERROR]
    assert errors and 'stale' in errors[-1].message                  # and was reported
    _spin(ex, 0.2, bench.sample)                                     # fresh inputs again ...
    assert all(m.effort[0] == 0.0 for t, m in bench.cmds[-20:])      # ... but it stays latched


def test_reset_is_refused_without_fresh_inputs_and_works_with_them(rig):
    ex, sup, bench = rig
    _spin(ex, 0.3, bench.sample)
    _spin(ex, 0.5)
    assert sup.sup.state == 'TRIPPED'
    res = sup.set_parameters([Parameter('reset', value=True)])[0]
    assert not res.successful and 'no fresh joint state' in res.reason
    _spin(ex, 0.2, bench.sample)
    assert sup.set_parameters([Parameter('reset', value=True)])[0].successful
    n = len(bench.cmds)
    _spin(ex, 0.3, bench.sample)
    assert sup.sup.state == 'RUNNING'
    assert any(m.effort[0] > 0.0 for _, m in bench.cmds[n:])        # commands pass again


def test_an_angle_out_of_bounds_trips_at_once(rig):
    ex, sup, bench = rig
    _spin(ex, 0.2, bench.sample)
    bench.sample(theta=1.4)
    _spin(ex, 0.1)
    assert sup.sup.state == 'TRIPPED' and 'outside' in sup.sup.trip_reason
