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

"""The hardware_bridge node against the fake device on loopback."""

from dataclasses import replace
import time

from hasel_ssm_interfaces.msg import MuscleCommand
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.device.fake_device import FakeDevice
from hasel_ssm_ros.nodes.common import CONTROL_QOS, make_executor, muscle_command
from hasel_ssm_ros.nodes.hardware_bridge import HardwareBridge
from hasel_ssm_ros.plant.joint import JointParams
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState


#: Device period in s of these tests (the product's default is 1 ms): the device thread, the
#: bridge, the supervisor and the test's controller share one process and one GIL here, and
#: with two extra busy loops on this 2-core machine that process answered only about 500 of
#: the 1000 samples a second; the samples queued up (up to 93 per poll) and a fault reached the
#: safe state after 38-107 ms of wall time.  At 5 ms it keeps up under the same load (204
#: commands a second, at most 2 samples per poll; the safe state 4-22 ms after the fault).
PERIOD_S = 0.005


class _Rig(Node):
    def __init__(self, context):
        super().__init__('rig_test', context=context)
        self.theta = []
        self.pub = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, CONTROL_QOS)
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES,
                                 self._on_joint, CONTROL_QOS)
        self.command = ([0.0, 0.0], [0.0, 0.0])
        self.names = list(itf.side_names('elbow'))

    def _on_joint(self, msg):
        self.theta.append(msg.position[0])
        clutch, volts = self.command
        self.pub.publish(muscle_command(msg.header.stamp, self.names, (*volts, *clutch)))


def _device(**kwargs):
    """Return the fake device at PERIOD_S, integrating in the default steps (0.5 ms)."""
    default = JointParams()
    step_s = default.T_s_s / default.substeps
    params = replace(default, T_s_s=PERIOD_S, substeps=round(PERIOD_S / step_s))
    return FakeDevice(seed=2, period_s=PERIOD_S, params=params, **kwargs)


def test_bridge_closes_the_loop_with_the_fake_device(ros):
    # the device's command watchdog at 0.5 s: this test checks the loop, not the watchdog
    with _device(watchdog_s=0.5) as dev:
        host, port = dev.address
        bridge = HardwareBridge(context=ros, parameter_overrides=[
            Parameter('device_host', value=host), Parameter('device_port', value=port)])
        rig = _Rig(ros)
        ex = make_executor(ros)
        ex.add_node(bridge)
        ex.add_node(rig)

        def spin_for(seconds, limit_s=60.0):
            n = len(rig.theta) + round(seconds / PERIOD_S)
            t0 = time.monotonic()
            while len(rig.theta) < n and time.monotonic() - t0 < limit_s:
                ex.spin_once(timeout_sec=0.01)

        spin_for(0.2)                                    # idle: released, 0 V
        assert max(abs(t) for t in rig.theta) < 0.01
        rig.command = ([1.0, 0.0], [0.0, 0.0])          # engage at rest ...
        spin_for(0.1)
        rig.command = ([1.0, 0.0], [6000.0, 0.0])       # ... then energise the right muscle
        spin_for(1.5)
        assert rig.theta[-1] > 0.25                      # the joint rose (static ~0.48 rad)
        n_answered = len(rig.theta)
        rig.names = ['wrong', 'names']                   # malformed commands: ignored, counted
        spin_for(0.1)
        assert bridge.reject.total > 0
        assert bridge.client.n_received >= n_answered and bridge.client.n_malformed == 0
        for n in (bridge, rig):
            ex.remove_node(n)
            n.destroy_node()


class _Controller(Node):
    """Answer every joint sample with a request to energise the right muscle; watch the plant."""

    def __init__(self, context):
        super().__init__('controller_test', context=context)
        self.names = list(itf.side_names('elbow'))
        self.req = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST, CONTROL_QOS)
        self.cmds = []
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES, self._on_joint,
                                 CONTROL_QOS)
        self.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND,
                                 lambda m: self.cmds.append((time.monotonic(), m)),
                                 CONTROL_QOS)

    def _on_joint(self, msg):
        self.req.publish(muscle_command(msg.header.stamp, self.names, (3000.0, 0.0, 1.0, 0.0),
                                        (1.0, 0.0)))


@pytest.mark.parametrize('fault, name', [({'estop': True}, 'ESTOP'),
                                         ({'over_voltage': True}, 'OVER_VOLTAGE'),
                                         ({'encoder_fault': True}, 'ENCODER_FAULT')])
def test_a_fault_the_device_reports_trips_the_supervisor(ros, fault, name):
    from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
    # the device's own command watchdog at 0.5 s like the supervisor's timeouts here: at its
    # 20 ms default a scheduling gap of this one-process test on a loaded machine trips the
    # device (WATCHDOG, a plant fault too) before the fault under test is injected
    with _device(watchdog_s=0.5) as dev:
        host, port = dev.address
        nodes = [HardwareBridge(context=ros, parameter_overrides=[
                     Parameter('device_host', value=host), Parameter('device_port', value=port)]),
                 SafetySupervisor(context=ros, parameter_overrides=[
                     Parameter('joint_state_timeout_s', value=0.5),
                     Parameter('command_timeout_s', value=0.5)]),
                 _Controller(ros)]
        bridge, sup, ctl = nodes
        ex = make_executor(ros)
        for n in nodes:
            ex.add_node(n)

        def spin(seconds):
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                ex.spin_once(timeout_sec=0.01)

        spin(1.5)
        assert sup.sup.state == 'RUNNING'
        assert any(m.voltage_v[0] > 0.0 for _, m in ctl.cmds[-20:])     # energised
        t_fault = time.monotonic()
        dev.inject(**fault)
        spin(0.5)
        assert sup.sup.state == 'TRIPPED' and name in sup.sup.trip_reason
        safe = [t for t, m in ctl.cmds if t > t_fault and m.voltage_v[0] == 0.0
                and not m.clutch_engaged[0]]
        assert safe, 'no safe command after the device fault'
        print(f'{name}: safe {1e3 * (safe[0] - t_fault):.1f} ms after the injection')
        # one device period for the device to report it, then the 20 ms target and the 30 ms
        # margin for a loaded 2-core machine that test_fault_injection asserts too: on wall
        # time here, the device being a thread that catches up its periods (measured 3-22 ms
        # with two extra busy loops, 3-11 ms quiet)
        assert safe[0] - t_fault < PERIOD_S + 0.02 + 0.03
        late = [m for t, m in ctl.cmds if t > safe[0]]
        assert late and all(m.voltage_v[0] == 0.0 and not m.clutch_engaged[0] for m in late)
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()
