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
``hardware_bridge``: the ``joint_sim`` topic interface for a real rig, over UDP.

Speaks the datagram protocol of :mod:`hasel_ssm_ros.device.protocol` with the DAQ /
microcontroller that reads the encoder and drives the HV amplifiers and clutches: every
``muscle_command`` becomes a COMMAND datagram (voltages in V, clutch bits, the stamp of the
joint sample it answers); every SAMPLE the device sends becomes a ``joint_states`` message
(angle in rad from the encoder counts and the device's ``counts_per_rev``), stamped with the
node clock when it was received.  Malformed or out-of-order datagrams are counted and dropped
by the client; a malformed ``muscle_command`` is ignored and counted.  A sample whose status
says the device's outputs are off (watchdog, e-stop, over-voltage) is logged; the device
itself de-energises on a command timeout.

A fault the device reports (ESTOP, OVER_VOLTAGE, ENCODER_FAULT, and WATCHDOG once the device
had been commanded) goes out on ``plant_fault`` (``hasel_ssm_interfaces/PlantFault``: the
status names and the raw status bits) on the first faulty sample and every 100 ms while it
lasts; the safety supervisor trips on it.

The device protocol is the antagonistic joint's (two muscle channels, two clutch bits, an
encoder angle in rad): with ``muscles: single`` the node refuses to start (one line, status
2).  Mapping the muscle onto the right channel would send a clutch bit to a rig that has no
clutch and publish an encoder angle where the graph expects a stroke in m; a single-muscle
rig needs its own protocol fields (a displacement sensor, one channel).
"""

from hasel_ssm_interfaces.msg import PlantFault
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.device.client import BridgeClient
from hasel_ssm_ros.device.protocol import (DEFAULT_COUNTS_PER_REV, ProtocolError,
                                           STATUS_ENCODER_FAULT, STATUS_ESTOP, status_names,
                                           STATUS_OVER_VOLTAGE, STATUS_WATCHDOG)
from hasel_ssm_ros.nodes.common import (CONTROL_PUBLISHER_QOS, declare, joint_state, ParamGuard,
                                        RejectCounter, run, subscribe_muscles)
from hasel_ssm_ros.nodes.shared_limits import declare_layout, declare_shared_limits
from rclpy.node import Node
from sensor_msgs.msg import JointState

#: Status bits reported on ``plant_fault`` (WATCHDOG only after a sample without it).
FAULT_BITS = STATUS_ESTOP | STATUS_OVER_VOLTAGE | STATUS_ENCODER_FAULT


class HardwareBridge(Node):
    """The hardware bridge node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters, open the socket, greet the device."""
        super().__init__('hardware_bridge', **kwargs)
        self.joint_name = declare_shared_limits(self, 'joint_name')['joint_name']
        self.muscles, self.output_unit = declare_layout(self)
        if self.muscles != itf.ANTAGONISTIC:
            raise ValueError(f'parameter muscles is {self.muscles!r}, but the device protocol '
                             '(doc/protocol.md) drives an antagonistic joint (two muscles, two '
                             'clutches, an encoder angle): hardware_bridge needs muscles: '
                             'antagonistic')
        host = declare(self, 'device_host', '127.0.0.1', 'IPv4 address of the DAQ',
                       read_only=True)
        port = declare(self, 'device_port', 47800, 'UDP port of the DAQ', 1, 65535,
                       read_only=True)
        bind_port = declare(self, 'bind_port', 0, 'local UDP port (0 = any)', 0, 65535,
                            read_only=True)
        poll = declare(self, 'poll_period_s', 0.0005, 'socket polling period in s', 1e-5, 0.1,
                       read_only=True)
        ParamGuard(self)                  # every parameter is read-only; use_sim_time too
        self.counts_per_rev = DEFAULT_COUNTS_PER_REV
        self.client = BridgeClient((host, port), ('0.0.0.0', bind_port))
        self._names = itf.muscle_names(self.joint_name, self.muscles)
        self.reject = RejectCounter(self)
        self.n_outputs_off = 0
        self._commanded = False        # a sample without WATCHDOG was seen
        self._fault_sent_ns = None
        self.pub = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_PUBLISHER_QOS)
        self.fault_pub = self.create_publisher(PlantFault, itf.TOPIC_PLANT_FAULT,
                                               CONTROL_PUBLISHER_QOS)
        subscribe_muscles(self, itf.TOPIC_MUSCLE_COMMAND, self._names, self._on_command,
                          self.reject)
        self.client.send_hello()
        self.timer = self.create_timer(poll, self._poll)

    def _on_command(self, cmd, stamp):
        try:
            self.client.send_command(cmd.V_right_V, cmd.V_left_V, cmd.clutch_right,
                                     cmd.clutch_left,
                                     stamp_ns=itf.stamp_to_ns(stamp.sec, stamp.nanosec))
        except ProtocolError as exc:
            self.reject(itf.TOPIC_MUSCLE_COMMAND, str(exc))

    def _poll(self):
        samples = self.client.poll()
        info = self.client.device_info
        if info is not None:
            self.counts_per_rev = info.counts_per_rev
        for s in samples:
            if s.outputs_off:
                self.n_outputs_off += 1
                self.get_logger().warning(f'device outputs off: {", ".join(s.status_names)}',
                                          throttle_duration_sec=2.0)
            self._report_fault(s.status)
            theta = s.angle_rad(self.counts_per_rev)
            self.pub.publish(joint_state(self.get_clock().now().to_msg(), [self.joint_name],
                                         [theta]))

    def _report_fault(self, status: int):
        bits = status & FAULT_BITS
        if status & STATUS_WATCHDOG:
            if self._commanded:
                bits |= STATUS_WATCHDOG
        else:
            self._commanded = True
        if not bits:
            self._fault_sent_ns = None
            return
        now_ns = self.get_clock().now().nanoseconds
        if self._fault_sent_ns is None or now_ns - self._fault_sent_ns >= 100_000_000:
            self._fault_sent_ns = now_ns
            msg = PlantFault(**itf.encode_plant_fault(status_names(bits), status))
            msg.header.stamp = self.get_clock().now().to_msg()
            self.fault_pub.publish(msg)

    def destroy_node(self):
        """Close the socket, then destroy the node."""
        self.client.close()
        return super().destroy_node()


def main(args=None):
    """Run the ``hardware_bridge`` node."""
    return run(HardwareBridge, args)


if __name__ == '__main__':
    raise SystemExit(main())
