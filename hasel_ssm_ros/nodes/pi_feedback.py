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
one sample older than in the single-process pipeline.  Publishes ``feedback`` (position
``[theta~]``, effort ``[V_fb]``) with the joint-state stamp.
"""

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.stages import FeedbackStage
from hasel_ssm_ros.nodes.common import (CONTROL_PUBLISHER_QOS, CONTROL_QOS, declare, finite,
                                        joint_state, ParamGuard, RejectCounter, run)
from rclpy.node import Node
from sensor_msgs.msg import JointState


class PiFeedback(Node):
    """The PI feedback node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters and subscribe."""
        super().__init__('pi_feedback', **kwargs)
        self.joint_name = declare(self, 'joint_name', itf.DEFAULT_JOINT_NAME,
                                  'joint name in the messages', read_only=True)
        self.mode = declare(self, 'mode', 'ff+fb', "'fb' (runs on joint_states) or 'ff+fb' "
                            '(runs on feedforward)', read_only=True)
        if self.mode not in ('fb', 'ff+fb'):
            raise ValueError(f"parameter mode must be 'fb' or 'ff+fb', got {self.mode!r}")
        kp = declare(self, 'kp_V_per_rad', 0.0, 'proportional gain k_p in V/rad', 0.0, 1e8)
        ki = declare(self, 'ki_V_per_rad_s', 0.0, 'integral gain k_i in V/(rad s)', 0.0, 1e9)
        alpha = declare(self, 'ema_alpha', 0.05, 'EMA factor alpha of the measurement filter',
                        1e-6, 1.0)
        self.T_s = declare(self, 'T_s_s', 1e-3, 'sampling period T_s in s (the joint_states '
                           'period)', 1e-5, 1.0, read_only=True)
        v_max = declare(self, 'V_max_V', 8000.0, 'voltage bound V_max in V', 1.0, 1e5,
                        read_only=True)
        dv = declare(self, 'dV_max_V', 20.0, 'slew bound dV_max in V per sample (conditional '
                     'integration)', 1e-3, 1e5, read_only=True)
        self.stage = FeedbackStage(kp, ki, self.T_s, alpha, v_max, dv)
        self._names = itf.side_names(self.joint_name)
        self._theta = None
        self._theta_d = None
        self._sigma, self._hold, self._v_prev = 0, True, 0.0
        self.reject = RejectCounter(self)
        self.pub = self.create_publisher(JointState, itf.TOPIC_FEEDBACK, CONTROL_PUBLISHER_QOS)
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES, self._on_joint,
                                 CONTROL_QOS)
        self.create_subscription(JointState, itf.TOPIC_MUSCLE_COMMAND, self._on_command,
                                 CONTROL_QOS)
        if self.mode == 'fb':
            self.create_subscription(JointState, itf.TOPIC_REFERENCE, self._on_reference,
                                     CONTROL_QOS)
        else:
            self.create_subscription(JointState, itf.TOPIC_FEEDFORWARD, self._on_feedforward,
                                     CONTROL_QOS)
        ParamGuard(self, lambda values: None, self._apply)

    def _apply(self, values, changed):
        if changed & {'kp_V_per_rad', 'ki_V_per_rad_s', 'ema_alpha'}:
            self.stage.retune(values['kp_V_per_rad'], values['ki_V_per_rad_s'],
                              values['ema_alpha'])

    def _single(self, msg, topic):
        if list(msg.name) != [self.joint_name] or len(msg.position) < 1 \
                or not finite(msg.position[0]):
            self.reject(topic, 'not one finite position for this joint')
            return False
        return True

    def _on_reference(self, msg):
        if self._single(msg, itf.TOPIC_REFERENCE):
            self._theta_d = msg.position[0]

    def _on_command(self, msg):
        if list(msg.name) != list(self._names) or len(msg.effort) != 2 \
                or len(msg.position) != 2:
            self.reject(itf.TOPIC_MUSCLE_COMMAND, 'not a two-muscle command of this joint')
            return
        c_r, c_l = msg.position
        gain = list(msg.velocity)
        self._sigma = 1 if c_r >= 0.5 else (-1 if c_l >= 0.5 else 0)
        side = 0 if self._sigma >= 0 else 1
        self._hold = self._sigma == 0 or (len(gain) == 2 and gain[side] <= 0.0)
        self._v_prev = msg.effort[side]

    def _on_joint(self, msg):
        if not self._single(msg, itf.TOPIC_JOINT_STATES):
            return
        self._theta = self.stage.filter_measurement(msg.position[0])
        if self.mode == 'fb' and self._theta_d is not None:
            self._publish(msg.header.stamp, self._theta_d, 0.0)

    def _on_feedforward(self, msg):
        if not self._single(msg, itf.TOPIC_FEEDFORWARD) or len(msg.effort) != 1 \
                or not finite(msg.effort[0]):
            return
        if self._theta is not None:
            self._publish(msg.header.stamp, msg.position[0], msg.effort[0])

    def _publish(self, stamp, theta_d, v_ff):
        v_fb = self.stage.update(theta_d, self._theta, v_ff, self._sigma, self._hold,
                                 self._v_prev)
        self.pub.publish(joint_state(stamp, [self.joint_name], [self._theta], effort=[v_fb]))


def main(args=None):
    """Run the ``pi_feedback`` node."""
    return run(PiFeedback, args)


if __name__ == '__main__':
    raise SystemExit(main())
