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
``joint_sim``: the simulated antagonistic HASEL-clutch joint at 1 kHz.

Subscribes ``muscle_command`` (the safety supervisor's output), steps
:class:`~hasel_ssm_ros.plant.joint.AntagonisticJoint` once per timer tick with the latest
valid command (zero-order hold; a released-and-unpowered command until one arrives) and
publishes the encoder reading on ``joint_states`` (rad, REP 103), stamped with the node clock
(``use_sim_time`` respected).  With ``publish_clock`` it is the graph's time source instead:
it ticks on a steady wall-clock timer, publishes ``/clock`` (``rosgraph_msgs/Clock``) with
the simulated time ``k T_s`` of every tick and stamps ``joint_states`` with it, so nodes
started with ``use_sim_time:=true`` (timers included, e.g. ``reference``) follow the
simulation even when it runs slower or faster than real time.  A malformed command (wrong
names, wrong lengths, non-finite values) is ignored and counted; the last good one stays in
force.  Like the hardware's command watchdog, when no valid command came for
``command_timeout_samples`` ticks (100 ms at 1 kHz by default; 0 turns it off) the plant gets
the safe state (0 V, both clutches released) until the next command: a dead supervisor does
not leave the muscles energised.

With ``muscles: single`` the plant is one Peano-HASEL muscle on a hanging load,
``hasel_ssm_ros.plant.muscle.SingleMuscle`` (its :class:`~hasel_ssm_ros.plant.hasel.HaselParams`
and rig from ``hasel_params_file``, '' = the package defaults; the real muscle's forced
condition is ``config/peano_hasel_14_forced.yaml``), built by :func:`_make_plant`: the
node obeys ``muscle_command`` name ``[<j>]``, effort ``[V]`` (its interlock: ``V`` within
``[0, V_max]``), steps the muscle with ``V`` and publishes the measured stroke on
``joint_states`` (name ``[<j>]``, position ``[s m]``); ``output_unit`` must be ``m``.
``joint_params_file`` and ``variant`` are the antagonistic joint's and not used.
"""

from dataclasses import replace

from builtin_interfaces.msg import Time as TimeMsg
from hasel_ssm_interfaces.msg import PlantFault
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.safety import SAFE_COMMAND
from hasel_ssm_ros.io.files import read_yaml
from hasel_ssm_ros.io.plant_files import load_muscle_condition
from hasel_ssm_ros.limits import RATE_HZ
from hasel_ssm_ros.nodes.common import (control_publisher, declare, guarded_timer,
                                        joint_state, ParamGuard, publishers_of, RejectCounter,
                                        run, subscribe_muscles)
from hasel_ssm_ros.nodes.realtime import declare_realtime
from hasel_ssm_ros.nodes.shared_limits import declare_layout, declare_shared_limits
from hasel_ssm_ros.plant.joint import AntagonisticJoint, command_interlock, JointParams
from hasel_ssm_ros.plant.muscle import SingleMuscle
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState


def load_joint_params(path: str, variant: int) -> JointParams:
    """
    Return the joint parameters: defaults or a YAML file, then a variant.

    Parameters
    ----------
    path : str
        YAML mapping of :class:`JointParams` fields ('' for the defaults).
    variant : int
        :meth:`JointParams.variant` index (0 = as given).

    """
    params = JointParams()
    if path:
        params = JointParams.from_dict(read_yaml(path, 'joint_params_file') or {})
    return params.variant(int(variant))


def _make_plant(muscles: str, T_s_s: float, seed: int, variant: int = 0,
                joint_params_file: str = '', hasel_params_file: str = ''):
    """
    Build the simulated plant of a layout; return ``(plant, V_max_V)``.

    Parameters
    ----------
    muscles : str
        :data:`~hasel_ssm_ros.interfaces.ANTAGONISTIC`: an
        :class:`~hasel_ssm_ros.plant.joint.AntagonisticJoint` (``step(V_R, V_L, c_R, c_L)``
        -> angle in rad); :data:`~hasel_ssm_ros.interfaces.SINGLE`: a
        :class:`~hasel_ssm_ros.plant.muscle.SingleMuscle` (``step(V)`` -> stroke in m).
    T_s_s : float
        Sampling period in s.
    seed : int
        Sensor-noise seed.
    variant : int, optional
        :meth:`JointParams.variant` index (antagonistic only).
    joint_params_file, hasel_params_file : str, optional
        YAML of :class:`JointParams` (antagonistic) or :class:`HaselParams` (single) fields.

    Raises
    ------
    ValueError
        A bad parameter file (one line).

    """
    if muscles != itf.SINGLE:
        params = replace(load_joint_params(joint_params_file, variant), T_s_s=T_s_s)
        return AntagonisticJoint(params, seed=seed), params.V_max_V
    hasel, rig = load_muscle_condition(hasel_params_file, 'parameter hasel_params_file:')
    return SingleMuscle(hasel, T_s_s=T_s_s, seed=seed, rig=rig), hasel.V_max_V


class JointSim(Node):
    """The simulated joint (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters, build the plant, start the 1 kHz timer."""
        super().__init__('joint_sim', **kwargs)
        declare_realtime(self)   # realtime_priority, lock_memory
        self.joint_name = declare_shared_limits(self, 'joint_name')['joint_name']
        self.muscles, self.output_unit = declare_layout(self)
        rate = declare(self, 'rate_hz', RATE_HZ, 'simulation and publishing rate in Hz '
                       '(each tick advances the plant by T_s = 1/rate_hz s)', 10.0, 5000.0,
                       read_only=True)
        seed = declare(self, 'seed', 0, 'encoder-noise seed', 0, 2 ** 31 - 1, read_only=True)
        variant = declare(self, 'variant', 0, 'plant variant (JointParams.variant); 0 = '
                          'nominal', 0, 1000, read_only=True)
        path = declare(self, 'joint_params_file', '', 'YAML of JointParams fields (see '
                       'config/antagonistic_joint.yaml); empty = package defaults',
                       read_only=True)
        hasel_path = declare(self, 'hasel_params_file', '', 'YAML of HaselParams fields of the '
                             'single muscle (muscles: single; e.g. config/hasel_actuator.yaml) '
                             'and, optionally, a rig: mapping of MuscleRig fields (e.g. '
                             "config/peano_hasel_14_forced.yaml, the real muscle's forced "
                             'condition); empty = package defaults', read_only=True)
        self.publish_clock = declare(self, 'publish_clock', False, 'publish /clock with the '
                                     'simulated time and stamp joint_states with it',
                                     read_only=True)
        self.timeout_ticks = declare(
            self, 'command_timeout_samples', 100, 'ticks without a valid muscle_command '
            'after which the plant gets 0 V and released clutches (0 = never)', 0, 10 ** 6,
            read_only=True)
        self.single = self.muscles == itf.SINGLE
        if self.single and self.output_unit != 'm':
            raise ValueError(f"parameter output_unit is {self.output_unit!r}, but joint_sim's "
                             "single muscle measures its stroke: output_unit must be 'm'")
        self.plant, self._V_max = _make_plant(self.muscles, 1.0 / rate, seed, variant, path,
                                              hasel_path)
        self._names = itf.muscle_names(self.joint_name, self.muscles)
        self._command = tuple(SAFE_COMMAND)
        self.reject = RejectCounter(self)
        self.n_commands = 0
        self.n_watchdog = 0            # ticks run on the safe state for want of commands
        self._since_command = 0
        self.n_interlock = 0           # commands refused by the plant's interlocks
        self._fault_sent_ns = None
        self._theta = self.plant.measure()
        self.pub = control_publisher(self, JointState, itf.TOPIC_JOINT_STATES)
        self.fault_pub = control_publisher(self, PlantFault, itf.TOPIC_PLANT_FAULT)
        self.cmd_sub = subscribe_muscles(self, itf.TOPIC_MUSCLE_COMMAND, self._names,
                                         self._on_command, self.reject)
        self._ticks = 0
        self._T_s_ns = int(round(1e9 / rate))
        if self.publish_clock:
            self.clock_pub = self.create_publisher(Clock, '/clock', 10)
            self.timer = guarded_timer(self, 1.0 / rate, self.tick,
                                       clock=RosClock(clock_type=ClockType.STEADY_TIME))
        else:
            self.timer = guarded_timer(self, 1.0 / rate, self.tick)
        ParamGuard(self, lambda values: None, lambda values, changed: None)

    def _on_command(self, cmd, stamp):
        n_pub = self.cmd_sub.get_publisher_count()
        if n_pub > 1:
            fault = (f'SECOND_PUBLISHER: {n_pub} publishers on muscle_command '
                     f'({", ".join(publishers_of(self, itf.TOPIC_MUSCLE_COMMAND))})')
        else:
            # a single muscle decodes as the right side engaged: V within [0, V_max]
            fault = command_interlock(cmd.V_right_V, cmd.V_left_V, cmd.clutch_right,
                                      cmd.clutch_left, self._V_max)
        if fault is not None:
            self._command = tuple(SAFE_COMMAND)
            self.n_interlock += 1
            self._report(fault)
            return
        self._since_command = 0
        if self._fault_sent_ns is not None:      # all clear: the supervisor's reset need not wait
            self._fault_sent_ns = None
            self._publish_fault(())
        self._command = (cmd.V_right_V, cmd.V_left_V, cmd.clutch_right, cmd.clutch_left)
        self.n_commands += 1

    def _report(self, fault: str):
        now_ns = self.get_clock().now().nanoseconds
        if self._fault_sent_ns is not None and 0 <= now_ns - self._fault_sent_ns < 100_000_000:
            return
        self._fault_sent_ns = now_ns
        self._publish_fault([fault])
        self.get_logger().error(f'command refused, safe state: {fault}',
                                throttle_duration_sec=2.0)

    def _publish_fault(self, faults):
        """Publish ``plant_fault`` with ``faults`` (empty: the faults reported are gone)."""
        msg = PlantFault(**itf.encode_plant_fault(faults))
        msg.header.stamp = self.get_clock().now().to_msg()
        self.fault_pub.publish(msg)

    @property
    def sim_time_s(self) -> float:
        """Return the simulated time in s: the ticks run so far times ``T_s``."""
        return self._ticks * self._T_s_ns * 1e-9

    def tick(self):
        """Advance the plant one sample with the latest command; publish the encoder."""
        self._since_command += 1
        if self.timeout_ticks and self._since_command > self.timeout_ticks \
                and self._command != SAFE_COMMAND:
            self._command = tuple(SAFE_COMMAND)
            self.n_watchdog += 1
            self.get_logger().warn(f'no muscle_command for {self.timeout_ticks} samples: '
                                   '0 V, clutches released', throttle_duration_sec=5.0)
        if self.single:
            self._theta = self.plant.step(self._command[0])
        else:
            self._theta = self.plant.step(*self._command)
        self._ticks += 1
        if self.publish_clock:
            sec, nsec = itf.ns_to_stamp(self._ticks * self._T_s_ns)
            stamp = TimeMsg(sec=sec, nanosec=nsec)
            self.clock_pub.publish(Clock(clock=stamp))
        else:
            stamp = self.get_clock().now().to_msg()
        self.pub.publish(joint_state(stamp, [self.joint_name], [self._theta]))


def main(args=None):
    """Run the ``joint_sim`` node."""
    return run(JointSim, args)


if __name__ == '__main__':
    raise SystemExit(main())
