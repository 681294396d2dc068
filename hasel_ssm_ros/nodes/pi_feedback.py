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
``pi_feedback``: the EMA-filtered PI feedback ``V_fb`` with conditional-integration anti-windup.

In ``fb`` mode it runs on every ``joint_states`` sample with the latest ``reference``; in
``ff+fb`` mode on every ``feedforward`` message (which carries ``theta_d``, ``V_ff`` and the
joint-state stamp) with the latest ``joint_states``, so that the conditional integration sees
the total ``V_ff + V_fb``.  The active side, the scheduler's hold (ramp gain 0) and the voltage
applied at the previous sample come from ``muscle_command`` (the safety supervisor's output):
one sample older than in the single-process pipeline.  In ``fb`` mode a ``reference`` of
another ``output_unit`` is refused (ignored and counted), as a ``feedforward`` of another is in
``ff+fb``.  Publishes ``feedback`` (``hasel_ssm_interfaces/FeedbackState``: ``output_unit``,
``theta_filtered`` ``theta~``, ``error`` ``theta_d - theta~``, ``v_fb_v`` ``V_fb``) with the
joint-state stamp, and with it one
``hasel_ssm_interfaces/ControllerState`` on ``~/controller_state`` (header stamp: the node's
clock; ``source_stamp``: the joint-state sample's; ``theta_d``, the last measured ``theta``,
``theta~``, ``V_ff``, ``V_fb``, and the voltages and clutches of the last ``muscle_command``,
one sample older; ``mode``).

With ``muscles: single`` the muscle is the right side for good: ``sigma = +1`` always, never
held, and the voltage applied at the previous sample is the one muscle's (``muscle_command``
effort ``[V]``), so the conditional integration runs against ``[0, V_max]`` (a muscle only
pulls).  The gains ``kp`` and ``ki`` are in V per unit of the observable: V/rad and V/(rad s)
for ``output_unit: rad``, V/m and V/(m s) for ``output_unit: m`` (a stroke), each with the
range of its unit (:data:`GAIN_RANGES`).
"""

from hasel_ssm_interfaces.msg import ControllerState, FeedbackState
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.stages import FeedbackStage
from hasel_ssm_ros.control.supervisor import DEFAULT_CONTROLLER_MODE
from hasel_ssm_ros.nodes.common import (control_publisher, CONTROL_PUBLISHER_QOS, declare,
                                        feedback_state, ParamGuard, RejectCounter, run, subscribe,
                                        subscribe_feedforward, subscribe_muscles)
from hasel_ssm_ros.nodes.realtime import declare_realtime
from hasel_ssm_ros.nodes.shared_limits import declare_layout, declare_shared_limits
from rclpy.node import Node

GAIN_RANGES = {'rad': (1e8, 1e9), 'm': (1e10, 1e11)}
"""Upper bound of ``kp`` and ``ki`` per ``output_unit`` (V/rad, V/(rad s); V/m, V/(m s))."""


class PiFeedback(Node):
    """The PI feedback node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters and subscribe."""
        super().__init__('pi_feedback', **kwargs)
        declare_realtime(self)   # realtime_priority, lock_memory
        shared = declare_shared_limits(self, 'joint_name', 'sample_period_s', 'voltage_max_v',
                                       'voltage_step_max_v')
        self.muscles, self.output_unit = declare_layout(self)
        self.joint_name = shared['joint_name']
        self.mode = declare(self, 'mode', DEFAULT_CONTROLLER_MODE,
                            "'fb' (runs on joint_states) or 'ff+fb' (runs on feedforward)",
                            read_only=True)
        if self.mode not in ('fb', 'ff+fb'):
            raise ValueError(f"parameter mode must be 'fb' or 'ff+fb', got {self.mode!r}")
        kp_max, ki_max = GAIN_RANGES[self.output_unit]
        kp = declare(self, 'kp', 0.0, 'proportional gain k_p in V per unit of output_unit: V/rad '
                     f"(output_unit 'rad', range [0, {GAIN_RANGES['rad'][0]:g}]) or V/m "
                     f"(output_unit 'm', a stroke, range [0, {GAIN_RANGES['m'][0]:g}])",
                     0.0, kp_max)
        ki = declare(self, 'ki', 0.0, 'integral gain k_i in V per unit of output_unit and s: '
                     f"V/(rad s) (output_unit 'rad', range [0, {GAIN_RANGES['rad'][1]:g}]) "
                     f"or V/(m s) (output_unit 'm', range [0, {GAIN_RANGES['m'][1]:g}])",
                     0.0, ki_max)
        alpha = declare(self, 'ema_alpha', 0.05, 'EMA factor alpha of the measurement filter',
                        1e-6, 1.0)
        self.T_s = shared['sample_period_s']
        self.stage = FeedbackStage(kp, ki, self.T_s, alpha, shared['voltage_max_v'],
                                   shared['voltage_step_max_v'])
        self._names = itf.muscle_names(self.joint_name, self.muscles)
        self._theta = None
        self._theta_d = None
        # a single muscle: the right side, engaged for good, never held
        self._sigma, self._hold, self._v_prev = ((1, False, 0.0) if self.muscles == itf.SINGLE
                                                 else (0, True, 0.0))
        self.reject = RejectCounter(self)
        self.pub = control_publisher(self, FeedbackState, itf.TOPIC_FEEDBACK)
        self.state_pub = self.create_publisher(ControllerState, '~/' + itf.TOPIC_CONTROLLER_STATE,
                                               CONTROL_PUBLISHER_QOS)
        self._raw_theta = float('nan')
        self._applied = itf.Muscles(0.0, 0.0, int(self.muscles == itf.SINGLE), 0, None, None)
        name = self.joint_name
        subscribe(self, itf.TOPIC_JOINT_STATES, lambda m: itf.decode_joint_state(m, name),
                  self._on_joint, self.reject)
        subscribe_muscles(self, itf.TOPIC_MUSCLE_COMMAND, self._names, self._on_command,
                          self.reject)
        if self.mode == 'fb':
            subscribe(self, itf.TOPIC_REFERENCE,
                      lambda m: itf.decode_reference(m, name, self.output_unit).theta_d,
                      self._on_reference, self.reject)
        else:
            subscribe_feedforward(self, name, self.output_unit, self._on_feedforward,
                                  self.reject)
        ParamGuard(self, apply=self._apply)

    def _apply(self, values, changed):
        if changed & {'kp', 'ki', 'ema_alpha'}:
            self.stage.retune(values['kp'], values['ki'], values['ema_alpha'])

    def _on_reference(self, theta_d, stamp):
        self._theta_d = theta_d

    def _on_command(self, cmd, stamp):
        self._applied = cmd
        self._sigma = 1 if cmd.clutch_right else (-1 if cmd.clutch_left else 0)
        side = 0 if self._sigma >= 0 else 1
        gain = (cmd.gain_right, cmd.gain_left)[side]
        self._hold = self._sigma == 0 or (gain is not None and gain <= 0.0)
        self._v_prev = (cmd.V_right_V, cmd.V_left_V)[side]

    def _on_joint(self, theta, stamp):
        self._raw_theta = theta
        self._theta = self.stage.filter_measurement(theta)
        if self.mode == 'fb' and self._theta_d is not None:
            self._publish(stamp, self._theta_d, 0.0)

    def _on_feedforward(self, ff, stamp):
        if self._theta is not None:
            self._publish(stamp, ff.theta_d, ff.V_ff_V)

    def _publish(self, stamp, theta_d, v_ff):
        v_fb = self.stage.update(theta_d, self._theta, v_ff, self._sigma, self._hold,
                                 self._v_prev)
        self.pub.publish(feedback_state(stamp, self.joint_name, self.output_unit, self._theta,
                                        theta_d - self._theta, v_fb))
        if not self.state_pub.get_subscription_count():
            return                 # nobody listens: not built (one of seven publishes a sample)
        fields = itf.encode_controller_state(
            itf.stamp_to_ns(stamp.sec, stamp.nanosec), theta_d, self._raw_theta, self._theta,
            v_ff, v_fb, self._applied, self.mode)
        sec, nanosec = fields.pop('source_stamp')
        state = ControllerState(**fields)
        state.header.stamp = self.get_clock().now().to_msg()
        state.source_stamp.sec, state.source_stamp.nanosec = sec, nanosec
        self.state_pub.publish(state)


def main(args=None):
    """Run the ``pi_feedback`` node."""
    return run(PiFeedback, args)


if __name__ == '__main__':
    raise SystemExit(main())
