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
:class:`~hasel_ssm_ros.control.stages.SideMapper`; ``muscle_request`` (``MuscleCommand``)
carries voltage_v ``[V_R, V_L]`` (V), clutch_engaged ``[clutch_R, clutch_L]`` and ramp_gain
``[gain_R, gain_L]`` (the ramp gain of the active side, 0 otherwise: 0 on the active side
means "held"), stamped with the joint-state stamp.  ``reference`` and ``feedback`` of another
``output_unit`` than the node's are ignored and counted.

It also listens to ``muscle_command`` (what the safety supervisor let through): when a clutch
it asked to engage was released there (the supervisor's safe state), the state machine returns
to ``IDLE`` (:meth:`~hasel_ssm_ros.control.stages.SideMapper.observe_applied`), so after a
reset the joint re-engages through ``tau_eng`` and ``tau_ramp`` instead of jumping back to full
gain.

With ``muscles: single`` (one muscle on a load, no clutch) there is no state machine: the node
is the summing junction and the muscle mapping only.  ``V_tot`` is formed as above (``fb``:
``V_tot = V_fb``, no ``reference`` needed; ``ff+fb``: the ``V_ff`` of the same stamp, else the
latest) and sent as the one muscle's voltage, ``muscle_request`` name ``[<j>]``, voltage_v
``[max(0, V_tot)]`` (a muscle only pulls; a non-finite ``V_tot`` passes, for the supervisor to
trip on).  No upper clip here: the safety supervisor saturates to ``[V_min, V_max]`` and
slews.  ``tau_eng_s``, ``tau_ramp_s``, ``tau_cool_s``, ``dead_zone_v`` and ``eps_theta_rad`` are
not used, and ``muscle_command`` is not listened to (no clutch to restart).
"""

from collections import OrderedDict
import math

from hasel_ssm_interfaces.msg import MuscleCommand
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.safety import SideCommand
from hasel_ssm_ros.control.scheduler import SchedulerParams
from hasel_ssm_ros.control.stages import SideMapper
from hasel_ssm_ros.control.supervisor import DEFAULT_CONTROLLER_MODE
from hasel_ssm_ros.nodes.common import (control_publisher, declare, muscle_command, ParamGuard,
                                        RejectCounter, remember_by_stamp, run, subscribe,
                                        subscribe_feedforward, subscribe_muscles)
from hasel_ssm_ros.nodes.realtime import declare_realtime
from hasel_ssm_ros.nodes.shared_limits import declare_layout, declare_shared_limits
from rclpy.node import Node

MODES = ('ff', 'fb', 'ff+fb', 'open_loop')


class ClutchSchedulerNode(Node):
    """The clutch scheduler node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters and subscribe for the mode."""
        super().__init__('clutch_scheduler', **kwargs)
        declare_realtime(self)   # realtime_priority, lock_memory
        shared = declare_shared_limits(self, 'joint_name', 'sample_period_s', 'tau_eng_s',
                                       'tau_cool_s')
        self.muscles, self.output_unit = declare_layout(self)
        self.joint_name = shared['joint_name']
        self.mode = declare(self, 'mode', DEFAULT_CONTROLLER_MODE,
                            f'controller mode, one of {list(MODES)}', read_only=True)
        if self.mode not in MODES:
            raise ValueError(f'parameter mode must be one of {MODES}, got {self.mode!r}')
        T_s = shared['sample_period_s']
        params = SchedulerParams(
            tau_eng_s=shared['tau_eng_s'],
            tau_ramp_s=declare(self, 'tau_ramp_s', 0.05, 'voltage ramp tau_ramp in s', 0.0,
                               10.0, read_only=True),
            tau_cool_s=shared['tau_cool_s'],
            T_s_s=T_s)
        eps_V = declare(self, 'dead_zone_v', 300.0, 'dead zone eps in V on |V_ff| (or |u| in '
                        'open_loop): below it no side is requested', 0.0, 1e5,
                        read_only=True)
        eps_theta = declare(self, 'eps_theta_rad', math.radians(0.5), 'dead zone on '
                            "|theta_d| in rad ('fb' mode; 0.5 deg)", 0.0, 1.0, read_only=True)
        ParamGuard(self)                  # every parameter is read-only; use_sim_time too
        self.single = self.muscles == itf.SINGLE
        self.mapper = SideMapper(params, eps_V, eps_theta)
        self._names = itf.muscle_names(self.joint_name, self.muscles)
        self._v_ff = OrderedDict()
        self._sent = OrderedDict()        # joint-state stamp in ns -> the request sent for it
        self._theta_d = 0.0
        self.overrides = 0
        self.reject = RejectCounter(self)
        self.pub = control_publisher(self, MuscleCommand, itf.TOPIC_MUSCLE_REQUEST)
        name = self.joint_name

        def sub(topic, decode, callback):
            subscribe(self, topic, decode, callback, self.reject)

        if not self.single:
            subscribe_muscles(self, itf.TOPIC_MUSCLE_COMMAND, self._names, self._on_applied,
                              self.reject)
        if self.mode in ('ff', 'ff+fb'):
            subscribe_feedforward(self, name, self.output_unit, self._on_feedforward,
                                  self.reject)
        if self.mode in ('fb', 'ff+fb'):
            sub(itf.TOPIC_FEEDBACK,
                lambda m: itf.decode_feedback(m, name, self.output_unit).V_fb_V,
                self._on_feedback)
        if self.mode == 'fb' and not self.single:
            sub(itf.TOPIC_REFERENCE,
                lambda m: itf.decode_reference(m, name, self.output_unit).theta_d,
                self._on_reference)
        if self.mode == 'open_loop':
            sub(itf.TOPIC_EXCITATION, lambda m: itf.decode_excitation(m, name),
                self._on_excitation)

    def _on_reference(self, theta_d, stamp):
        self._theta_d = theta_d

    def _on_feedforward(self, ff, stamp):
        v_ff = ff.V_ff_V
        if self.mode == 'ff':
            self._emit(stamp, self.mapper.request_from_voltage(v_ff), v_ff)
            return
        remember_by_stamp(self._v_ff, stamp, v_ff, 50)

    def _on_feedback(self, v_fb, stamp):
        if self.mode == 'fb':
            self._emit(stamp, self.mapper.request_from_angle(self._theta_d), v_fb)
            return
        v_ff = self._v_ff.get(itf.stamp_to_ns(stamp.sec, stamp.nanosec))
        if v_ff is None:
            v_ff = next(reversed(self._v_ff.values()), 0.0)
        self._emit(stamp, self.mapper.request_from_voltage(v_ff), v_ff + v_fb)

    def _on_excitation(self, u, stamp):
        self._emit(stamp, self.mapper.request_from_voltage(u), u)

    def _on_applied(self, cmd, stamp):
        if not self._sent:
            return
        key = itf.stamp_to_ns(stamp.sec, stamp.nanosec)
        # a safe state repeated on the watchdog's tick may carry a stamp not answered yet
        requested = self._sent.get(key) or next(reversed(self._sent.values()))
        applied = SideCommand(cmd.V_right_V, cmd.V_left_V, cmd.clutch_right, cmd.clutch_left)
        if self.mapper.observe_applied(requested, applied):
            self.overrides += 1
            self.get_logger().warn('a clutch was released downstream (safe state): the '
                                   'clutch sequence restarts from IDLE',
                                   throttle_duration_sec=5.0)

    def _emit(self, stamp, request, v_tot):
        if self.single:         # no clutch: the one muscle gets V_tot (it only pulls)
            cmd = SideCommand(0.0 if v_tot < 0.0 else v_tot, 0.0, 1, 0)
            self.pub.publish(muscle_command(stamp, self._names, cmd))
            return
        sched = self.mapper.step(request)
        cmd = self.mapper.command(v_tot, sched)
        remember_by_stamp(self._sent, stamp, cmd, 50)
        gains = (sched.gain if sched.active_side > 0 else 0.0,
                 sched.gain if sched.active_side < 0 else 0.0)
        self.pub.publish(muscle_command(stamp, self._names, cmd, gains))


def main(args=None):
    """Run the ``clutch_scheduler`` node."""
    return run(ClutchSchedulerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
