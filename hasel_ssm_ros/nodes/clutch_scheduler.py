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
``clutch_scheduler``: the clutch transition and muscle-mapping stage (paper Fig. control_arch).

Mode ``ff``: runs on ``feedforward`` (``V_tot = V_ff``); ``fb``: on ``feedback``
(``V_tot = V_fb``, side from the sign of the latest ``reference``); ``ff+fb``: on ``feedback``
with the ``V_ff`` of the same joint-state stamp (``V_tot = V_ff + V_fb``); ``open_loop``: on
``excitation`` (``V_tot = u``).  The state machine (trigger, engagement wait ``tau_eng``,
ramp ``tau_ramp``, cooldown ``tau_cool``) is
:class:`~hasel_ssm_ros.control.stages.SideMapper`; ``muscle_request`` carries effort
``[V_R, V_L]`` (V), position ``[clutch_R, clutch_L]`` (0/1) and velocity ``[gain_R, gain_L]``
(the ramp gain of the active side, 0 otherwise: 0 on the active side means "held"), stamped
with the joint-state stamp.

It also listens to ``muscle_command`` (what the safety supervisor let through): when a clutch
it asked to engage was released there (the supervisor's safe state), the state machine returns
to ``IDLE`` (:meth:`~hasel_ssm_ros.control.stages.SideMapper.observe_applied`), so after a
reset the joint re-engages through ``tau_eng`` and ``tau_ramp`` instead of jumping back to full
gain.
"""

from collections import OrderedDict
import math

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.safety import SideCommand
from hasel_ssm_ros.control.scheduler import SchedulerParams
from hasel_ssm_ros.control.stages import SideMapper
from hasel_ssm_ros.nodes.common import (CONTROL_PUBLISHER_QOS, CONTROL_QOS, declare, finite,
                                        joint_state, RejectCounter, remember_by_stamp, run)
from rclpy.node import Node
from sensor_msgs.msg import JointState

MODES = ('ff', 'fb', 'ff+fb', 'open_loop')


class ClutchSchedulerNode(Node):
    """The clutch scheduler node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters and subscribe for the mode."""
        super().__init__('clutch_scheduler', **kwargs)
        self.joint_name = declare(self, 'joint_name', itf.DEFAULT_JOINT_NAME,
                                  'joint name in the messages', read_only=True)
        self.mode = declare(self, 'mode', 'ff+fb', f'controller mode, one of {list(MODES)}',
                            read_only=True)
        if self.mode not in MODES:
            raise ValueError(f'parameter mode must be one of {MODES}, got {self.mode!r}')
        T_s = declare(self, 'T_s_s', 1e-3, 'sampling period T_s in s (the joint_states '
                      'period; the state machine counts samples)', 1e-5, 1.0, read_only=True)
        params = SchedulerParams(
            tau_eng_s=declare(self, 'tau_eng_s', 0.03, 'engagement wait tau_eng in s', 0.0,
                              10.0, read_only=True),
            tau_ramp_s=declare(self, 'tau_ramp_s', 0.05, 'voltage ramp tau_ramp in s', 0.0,
                               10.0, read_only=True),
            tau_cool_s=declare(self, 'tau_cool_s', 0.1, 'cooldown tau_cool in s', 0.0, 100.0,
                               read_only=True),
            T_s_s=T_s)
        eps_V = declare(self, 'eps_V', 300.0, 'dead zone on |V_ff| (or |u|) in V', 0.0, 1e5,
                        read_only=True)
        eps_theta = declare(self, 'eps_theta_rad', math.radians(0.5), 'dead zone on '
                            "|theta_d| in rad ('fb' mode; 0.5 deg)", 0.0, 1.0, read_only=True)
        self.mapper = SideMapper(params, eps_V, eps_theta)
        self._names = itf.side_names(self.joint_name)
        self._v_ff = OrderedDict()
        self._sent = OrderedDict()        # joint-state stamp in ns -> the request sent for it
        self._theta_d = 0.0
        self.overrides = 0
        self.reject = RejectCounter(self)
        self.pub = self.create_publisher(JointState, itf.TOPIC_MUSCLE_REQUEST,
                                         CONTROL_PUBLISHER_QOS)
        sub = self.create_subscription
        sub(JointState, itf.TOPIC_MUSCLE_COMMAND, self._on_applied, CONTROL_QOS)
        if self.mode in ('ff', 'ff+fb'):
            sub(JointState, itf.TOPIC_FEEDFORWARD, self._on_feedforward, CONTROL_QOS)
        if self.mode in ('fb', 'ff+fb'):
            sub(JointState, itf.TOPIC_FEEDBACK, self._on_feedback, CONTROL_QOS)
        if self.mode == 'fb':
            sub(JointState, itf.TOPIC_REFERENCE, self._on_reference, CONTROL_QOS)
        if self.mode == 'open_loop':
            sub(JointState, itf.TOPIC_EXCITATION, self._on_excitation, CONTROL_QOS)

    def _effort(self, msg, topic):
        if list(msg.name) != [self.joint_name] or len(msg.effort) != 1 \
                or not finite(msg.effort[0]):
            self.reject(topic, 'not one finite effort for this joint')
            return None
        return msg.effort[0]

    def _on_reference(self, msg):
        if list(msg.name) == [self.joint_name] and len(msg.position) == 1 \
                and finite(msg.position[0]):
            self._theta_d = msg.position[0]
        else:
            self.reject(itf.TOPIC_REFERENCE, 'not one finite position for this joint')

    def _on_feedforward(self, msg):
        v_ff = self._effort(msg, itf.TOPIC_FEEDFORWARD)
        if v_ff is None:
            return
        if self.mode == 'ff':
            self._emit(msg.header.stamp, self.mapper.request_from_voltage(v_ff), v_ff)
            return
        remember_by_stamp(self._v_ff, msg.header.stamp, v_ff, 50)

    def _on_feedback(self, msg):
        v_fb = self._effort(msg, itf.TOPIC_FEEDBACK)
        if v_fb is None:
            return
        if self.mode == 'fb':
            self._emit(msg.header.stamp, self.mapper.request_from_angle(self._theta_d), v_fb)
            return
        key = itf.stamp_to_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
        v_ff = self._v_ff.get(key)
        if v_ff is None:
            v_ff = next(reversed(self._v_ff.values()), 0.0)
        self._emit(msg.header.stamp, self.mapper.request_from_voltage(v_ff), v_ff + v_fb)

    def _on_excitation(self, msg):
        u = self._effort(msg, itf.TOPIC_EXCITATION)
        if u is not None:
            self._emit(msg.header.stamp, self.mapper.request_from_voltage(u), u)

    def _on_applied(self, msg):
        if list(msg.name) != list(self._names) or len(msg.effort) != 2 \
                or len(msg.position) != 2:
            self.reject(itf.TOPIC_MUSCLE_COMMAND, 'not a two-muscle command of this joint')
            return
        if not self._sent:
            return
        key = itf.stamp_to_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
        # a safe state repeated on the watchdog's tick may carry a stamp not answered yet
        requested = self._sent.get(key) or next(reversed(self._sent.values()))
        applied = SideCommand(msg.effort[0], msg.effort[1], msg.position[0], msg.position[1])
        if self.mapper.observe_applied(requested, applied):
            self.overrides += 1
            self.get_logger().warn('a clutch was released downstream (safe state): the '
                                   'clutch sequence restarts from IDLE',
                                   throttle_duration_sec=5.0)

    def _emit(self, stamp, request, v_tot):
        sched = self.mapper.step(request)
        cmd = self.mapper.command(v_tot, sched)
        remember_by_stamp(self._sent, stamp, cmd, 50)
        gains = (sched.gain if sched.active_side > 0 else 0.0,
                 sched.gain if sched.active_side < 0 else 0.0)
        self.pub.publish(joint_state(stamp, self._names, (cmd[2], cmd[3]), gains,
                                     (cmd[0], cmd[1])))


def main(args=None):
    """Run the ``clutch_scheduler`` node."""
    return run(ClutchSchedulerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
