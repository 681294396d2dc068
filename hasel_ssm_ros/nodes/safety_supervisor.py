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
``safety_supervisor``: the final clamps and the watchdogs; it alone publishes ``muscle_command``.

A thin adapter over :class:`~hasel_ssm_ros.control.supervisor.Supervisor` (which wraps
:class:`~hasel_ssm_ros.control.safety.SafetyStage`: saturation, slew, digital outputs in
{0, 1}, never both clutches, no voltage on a released side, joint-angle bounds):

* every ``muscle_request`` is clamped and republished with its stamp (a request older than the
  newest one, stamped in the future, or older than ``command_timeout_s``, is ignored and
  counted); ``muscle_command`` stamps never go back;
* until a joint state and a request have arrived it outputs the safe state (0 V, clutches
  released); the safe state sent on the tick carries the last request's stamp (0 before the
  first), so ``muscle_command`` stamps never go back;
* a joint state older than ``joint_state_timeout_s``, requests older than
  ``command_timeout_s`` (both on the node clock, so ``use_sim_time`` applies), a non-finite
  value, an angle outside the bounds, an angle jump no joint makes (``max_angle_step_rad``,
  ``max_speed_rad_per_s``) or a request flood (``flood_window_s``, ``flood_margin``)
  **trips** it: the safe state goes out on the next tick
  (every ``tick_period_s``) and on every request, the cause is logged and reported on
  ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``, level ERROR, message = the cause),
  and it latches;
* a non-empty ``plant_fault`` (``std_msgs/String`` from the ``hardware_bridge``) trips it
  at once, the message naming the fault;
* ``reset:=true`` (a SetParameters call) leaves the trip if the inputs are fresh and sane;
  otherwise the call is refused with the reason.
"""

import math

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.safety import SAFE_COMMAND, SafetyLimits, SideCommand
from hasel_ssm_ros.control.supervisor import RUNNING, Supervisor, TRIPPED, WatchdogLimits
from hasel_ssm_ros.nodes.common import (CONTROL_PUBLISHER_QOS, CONTROL_QOS, declare, finite,
                                        joint_state, ParamGuard, RejectCounter, run)
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String


class SafetySupervisor(Node):
    """The safety supervisor node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the limits and timeouts, subscribe, start the watchdog tick."""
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
        watchdog = WatchdogLimits(
            joint_state_timeout_s=declare(
                self, 'joint_state_timeout_s', 0.05, 'trip when no joint state came for this '
                'long, in s (node clock)', 1e-3, 10.0, read_only=True),
            command_timeout_s=declare(
                self, 'command_timeout_s', 0.05, 'trip when no muscle_request came for this '
                'long, in s (node clock)', 1e-3, 10.0, read_only=True),
            max_stamp_lead_s=declare(
                self, 'max_stamp_lead_s', 0.05, 'ignore messages stamped further in the '
                'future than this, in s', 1e-3, 10.0, read_only=True),
            max_angle_step_rad=declare(
                self, 'max_angle_step_rad', 0.02, 'angle jump in rad between two joint '
                'samples (plus max_speed_rad_per_s times their spacing) that trips',
                1e-4, 10.0, read_only=True),
            max_speed_rad_per_s=declare(
                self, 'max_speed_rad_per_s', 10.0, 'fastest joint motion in rad/s (the '
                'angle-jump check)', 1e-3, 1e4, read_only=True),
            flood_window_s=declare(
                self, 'flood_window_s', 0.02, 'window in s of the request-flood check', 1e-3,
                10.0, read_only=True),
            flood_margin=declare(
                self, 'flood_margin', 15, 'requests tolerated beyond twice the joint samples '
                'within flood_window_s', 1, 100000, read_only=True))
        tick = declare(self, 'tick_period_s', 0.001, 'watchdog period in s', 1e-4, 1.0,
                       read_only=True)
        declare(self, 'reset', False, 'set true to leave a trip (refused, with the reason, '
                'unless the inputs are fresh and sane)')
        self.sup = Supervisor(limits, watchdog)
        self._names = itf.side_names(self.joint_name)
        # stamp of the safe state sent on the tick: the last request's (0 before the first),
        # so that muscle_command stamps never go back (a bag of it trains the SM)
        self._stamp = Time()
        self._reported = None
        self._safe_sent_ns = None
        self.reject = RejectCounter(self)
        self.pub = self.create_publisher(JointState, itf.TOPIC_MUSCLE_COMMAND,
                                         CONTROL_PUBLISHER_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES, self._on_joint,
                                 CONTROL_QOS)
        self.create_subscription(JointState, itf.TOPIC_MUSCLE_REQUEST, self._on_request,
                                 CONTROL_QOS)
        self.create_subscription(String, itf.TOPIC_PLANT_FAULT, self._on_plant_fault,
                                 CONTROL_QOS)
        self.watchdog = self.create_timer(tick, self._on_tick)
        self.create_timer(1.0, self._publish_diagnostics)
        ParamGuard(self, self._check, lambda values, changed: None)

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _check(self, values):
        if values.get('reset'):
            done, why = self.sup.reset(self._now())
            if not done:
                raise ValueError(f'cannot reset: {why}')
            self.get_logger().info('reset: commands pass again')
            self._reported = None
            self._publish_diagnostics()

    def _on_joint(self, msg):
        if list(msg.name) != [self.joint_name] or len(msg.position) != 1:
            self.reject(itf.TOPIC_JOINT_STATES, 'not one position for this joint')
            return
        stamp = itf.stamp_to_ns(msg.header.stamp.sec, msg.header.stamp.nanosec) * 1e-9
        self.sup.on_joint_state(msg.position[0], stamp, self._now())
        self._report()

    def _on_request(self, msg):
        if list(msg.name) != list(self._names) or len(msg.effort) != 2 \
                or len(msg.position) != 2:
            self.reject(itf.TOPIC_MUSCLE_REQUEST, 'not a two-muscle request of this joint')
            return
        stamp = itf.stamp_to_ns(msg.header.stamp.sec, msg.header.stamp.nanosec) * 1e-9
        n_ignored = sum(self.sup.ignored.values())
        cmd = SideCommand(msg.effort[0], msg.effort[1], _digital(msg.position[0]),
                          _digital(msg.position[1]))
        applied = self.sup.on_request(cmd, stamp, self._now())
        if sum(self.sup.ignored.values()) != n_ignored:
            self.reject(itf.TOPIC_MUSCLE_REQUEST, 'stale or future stamp')
            return
        gains = list(msg.velocity) if len(msg.velocity) == 2 and finite(*msg.velocity) \
            else [0.0, 0.0]
        if applied == SAFE_COMMAND:
            gains = [0.0, 0.0]
        self._stamp = msg.header.stamp
        self._publish(msg.header.stamp, applied, gains)
        self._report()

    def _on_plant_fault(self, msg):
        if msg.data:
            self.sup.report_fault(msg.data, self._now())
            self._on_tick()

    def _on_tick(self):
        safe = self.sup.tick(self._now())
        self._report()
        if safe is not None:
            now_ns = self.get_clock().now().nanoseconds
            # the plant holds the last command: while safe, repeat it every 10 ms, no faster
            if self._safe_sent_ns is None or now_ns - self._safe_sent_ns >= 10_000_000:
                self._safe_sent_ns = now_ns
                self._publish(self._stamp, SAFE_COMMAND, [0.0, 0.0])
        else:
            self._safe_sent_ns = None

    def _report(self):
        reason = self.sup.trip_reason
        if reason is not None and reason != self._reported:
            self._reported = reason
            self.get_logger().error(f'safe state: {reason}')
            self._publish_diagnostics()

    def _publish_diagnostics(self):
        state = self.sup.state
        level = {RUNNING: DiagnosticStatus.OK, TRIPPED: DiagnosticStatus.ERROR}.get(
            state, DiagnosticStatus.WARN)
        status = DiagnosticStatus(
            level=level, name=f'{self.get_fully_qualified_name()}: safety',
            hardware_id=self.joint_name,
            message=self.sup.trip_reason or ('running' if state == RUNNING
                                             else 'waiting for inputs (safe state)'),
            values=[KeyValue(key=k, value=str(v)) for k, v in
                    (('state', state), *self.sup.ignored.items(),
                     ('rejected', self.reject.total))])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    def _publish(self, stamp, cmd, gains):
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
