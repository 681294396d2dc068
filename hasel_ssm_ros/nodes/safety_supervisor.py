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
``safety_supervisor``: the final clamps; it alone publishes the plant's ``muscle_command``.

Every ``muscle_request`` goes through :class:`~hasel_ssm_ros.control.safety.SafetyStage`
(saturation, slew, digital outputs in {0, 1}, never both clutches, no voltage on a released
side, joint-angle bounds on the latest ``joint_states``, latching on a bound violation) and is
republished with the same stamp.  Until both a joint state and a request have arrived, and
whenever no request has come for ``command_timeout_s``, it publishes the safe state (0 V,
clutches released) on its watchdog timer, stamped with the latest joint-state stamp (or 0
before the first one).  Stamps on ``muscle_command`` never go back: a request older than the
last command sent is stale and is ignored and counted.
"""

import math

from builtin_interfaces.msg import Time
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.safety import SAFE_COMMAND, SafetyLimits, SafetyStage, SideCommand
from hasel_ssm_ros.nodes.common import (CONTROL_QOS, declare, finite, joint_state,
                                        RejectCounter, run)
from rclpy.node import Node
from sensor_msgs.msg import JointState


class SafetySupervisor(Node):
    """The safety supervisor node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the limits and subscribe."""
        super().__init__('safety_supervisor', **kwargs)
        self.joint_name = declare(self, 'joint_name', itf.DEFAULT_JOINT_NAME,
                                  'joint name in the messages', read_only=True)
        limits = SafetyLimits(
            V_min_V=declare(self, 'V_min_V', 0.0, 'lowest muscle voltage in V', 0.0, 1e5,
                            read_only=True),
            V_max_V=declare(self, 'V_max_V', 8000.0, 'highest muscle voltage in V', 1.0, 1e5,
                            read_only=True),
            dV_max_V=declare(self, 'dV_max_V', 20.0, 'slew bound dV_max in V per command',
                             1e-3, 1e5, read_only=True),
            theta_min_rad=declare(self, 'theta_min_rad', -1.2, 'lower joint bound in rad',
                                  -math.pi, math.pi, read_only=True),
            theta_max_rad=declare(self, 'theta_max_rad', 1.2, 'upper joint bound in rad',
                                  -math.pi, math.pi, read_only=True))
        self.timeout_s = declare(self, 'command_timeout_s', 0.05, 'publish the safe state '
                                 'when no muscle_request came for this long, in s', 1e-3, 10.0,
                                 read_only=True)
        self.stage = SafetyStage(limits)
        self._names = itf.side_names(self.joint_name)
        self._theta = None
        self._last_request = None
        self._stamp = None
        self._last_stamp_ns = 0
        self.reject = RejectCounter(self)
        self.pub = self.create_publisher(JointState, itf.TOPIC_MUSCLE_COMMAND, CONTROL_QOS)
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES, self._on_joint,
                                 CONTROL_QOS)
        self.create_subscription(JointState, itf.TOPIC_MUSCLE_REQUEST, self._on_request,
                                 CONTROL_QOS)
        self.watchdog = self.create_timer(min(self.timeout_s, 0.01), self._on_watchdog)

    def _on_joint(self, msg):
        if list(msg.name) != [self.joint_name] or len(msg.position) != 1:
            self.reject(itf.TOPIC_JOINT_STATES, 'not one position for this joint')
            return
        self._theta = msg.position[0]
        self._stamp = msg.header.stamp

    def _on_request(self, msg):
        if list(msg.name) != list(self._names) or len(msg.effort) != 2 \
                or len(msg.position) != 2:
            self.reject(itf.TOPIC_MUSCLE_REQUEST, 'not a two-muscle request of this joint')
            return
        key = itf.stamp_to_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
        if key < self._last_stamp_ns:
            self.reject(itf.TOPIC_MUSCLE_REQUEST, 'stale: older than the last command sent')
            return
        self._last_request = self.get_clock().now()
        theta = self._theta if self._theta is not None else math.nan
        cmd = SideCommand(msg.effort[0], msg.effort[1], _digital(msg.position[0]),
                          _digital(msg.position[1]))
        res = self.stage.apply(cmd, theta) if self._theta is not None else None
        applied = res.command if res is not None else SAFE_COMMAND
        gains = list(msg.velocity) if len(msg.velocity) == 2 and finite(*msg.velocity) \
            else [0.0, 0.0]
        if applied == SAFE_COMMAND:
            gains = [0.0, 0.0]
        self._publish(msg.header.stamp, applied, gains)

    def _on_watchdog(self):
        now = self.get_clock().now()
        stale = self._last_request is None or \
            (now - self._last_request).nanoseconds * 1e-9 > self.timeout_s
        if stale:
            stamp = self._stamp if self._stamp is not None else Time()
            if self._theta is not None:
                self.stage.apply(SAFE_COMMAND, self._theta)   # the stage's slew memory is 0 V
            self._publish(stamp, SAFE_COMMAND, [0.0, 0.0])

    def _publish(self, stamp, cmd, gains):
        self._last_stamp_ns = max(self._last_stamp_ns,
                                  itf.stamp_to_ns(stamp.sec, stamp.nanosec))
        self.pub.publish(joint_state(stamp, self._names, (cmd[2], cmd[3]), gains,
                                     (cmd[0], cmd[1])))


def _digital(value):
    """Pass 0.0/1.0 through as ints; anything else unchanged (the stage refuses it)."""
    return int(value) if value in (0.0, 1.0) else value


def main(args=None):
    """Run the ``safety_supervisor`` node."""
    return run(SafetySupervisor, args)


if __name__ == '__main__':
    raise SystemExit(main())
