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
``reference``: plays a desired joint-angle trajectory ``theta_d`` (rad) on ``reference``.

The trajectory (randomized as in the paper, calibration, sine, steps, or a CSV file; see
:func:`~hasel_ssm_ros.control.references.reference_signal`) is precomputed at start-up and
played against the node clock (``use_sim_time`` respected) from the first tick; after
``duration_s`` the last value is held (or the trajectory repeats with ``loop``).

The trajectory is in the observable's unit: ``offset_rad + `` the family of amplitude
``amplitude_rad`` for ``output_unit: rad`` (``offset_rad`` 0 by default: the antagonistic
joint's families are signed around its rest), ``offset_m + `` the family of amplitude
``amplitude_m`` for ``output_unit: m`` (a single muscle's stroke ``s``, which only grows from
its rest at 0 m: the defaults 2.5 mm +- 2 mm stay inside the stroke a model is calibrated on).
A ``csv`` file is played as given, in the observable's unit, without the offset.

Each sample is a ``hasel_ssm_interfaces/JointReference`` (``joint_name``, ``output_unit``,
``position`` = ``theta_d``) and carries the trajectory's rate in ``velocity`` (rad/s, or m/s
for a stroke): the analytic derivative of the family
(:func:`~hasel_ssm_ros.control.references.reference_velocity`; 0 for steps and once the last
value is held: a set point), which a rate-aware ``feedforward`` model uses.

A planner's ``trajectory`` (``trajectory_msgs/JointTrajectory``; the points of ``joint_name``,
other joints ignored) takes over from the family (``kind: hold`` plays only the offset until
one comes): it is interpolated at ``rate_hz`` by
:class:`~hasel_ssm_ros.control.trajectory.TrajectoryFollower` (cubic Hermite through the
points, with their velocities when given, else shape-preserving PCHIP rates), published with
its rate, and its last point held.  ``header.stamp`` 0 starts it on arrival, a later stamp
then (node clock); a new trajectory replaces the running one at its start, from the state the
reference is in.  A trajectory without the joint, with non-finite values, times not strictly
increasing, lengths that do not match, or points or a path beyond ``[theta_min_rad,
theta_max_rad]`` (``[s_min_m, s_max_m]`` for a stroke; keep them equal to the supervisor's) is
refused as a whole with a WARN naming the problem; the running motion continues.  So is one
the joint cannot follow (:mod:`~hasel_ssm_ros.control.trajectory`): a point's velocity, two
points' spacing (a step to ``theta_max`` in 1 ns) or the interpolated path's rate beyond
``max_speed_rad_per_s`` (``max_speed_m_per_s`` for a stroke; keep it equal to the
supervisor's, whose angle-jump check uses the same name).

A stack's set point on ``joint_command`` (``sensor_msgs/JointState``: the joint alone, its
position, optionally its velocity; what a JointState-topic ros2_control hardware interface
such as topic_based_ros2_control sends) takes over too: the newest command is published at
``rate_hz`` (held between commands, with its velocity as the rate, 0 without one) until a
trajectory comes, and a trajectory runs until the next command.  A command for other joints,
with a non-finite value, beyond the bounds or with a velocity beyond the speed limit is
refused (WARN at most once a second, counted); the last good one stays in force.

Both inputs are taken serialised (raw subscriptions) and bounded before anything of them is
read: a ``trajectory`` of more than :data:`~hasel_ssm_ros.interfaces.MAX_TRAJECTORY_BYTES`
or :data:`~hasel_ssm_ros.interfaces.MAX_TRAJECTORY_POINTS` points, a ``joint_command`` of
more than :data:`~hasel_ssm_ros.interfaces.MAX_JOINT_COMMAND_BYTES`, is refused unread; a
trajectory is read from its bytes (:func:`~hasel_ssm_ros.interfaces.decode_trajectory_cdr`,
only the joint's column, without Python objects per point), never deserialised whole, so that
no trajectory holds the executor the control path shares in the composed and fused layouts
(rclpy deserialising 100 000 points held it 1.3 to 2.8 s, 1 000 000 points 27.7 s).
"""

import math

from hasel_ssm_interfaces.msg import JointReference
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros import limits as lim
from hasel_ssm_ros.control.references import KINDS, reference_signal, reference_velocity
from hasel_ssm_ros.control.trajectory import TrajectoryError, TrajectoryFollower
from hasel_ssm_ros.limits import RATE_HZ
from hasel_ssm_ros.nodes.common import (barrier_of, control_publisher, CONTROL_QOS, control_qos,
                                        declare, guarded_timer, joint_reference, ParamGuard,
                                        run)
from hasel_ssm_ros.nodes.realtime import declare_realtime
# the supervisor's stroke bounds and speed limit are the defaults of a trajectory's
from hasel_ssm_ros.nodes.safety_supervisor import MAX_SPEED_M_PER_S, S_MAX_M, S_MIN_M
from hasel_ssm_ros.nodes.shared_limits import declare_layout, declare_shared_limits
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

OFFSET_M = 0.0025
"""
Default ``offset_m`` in m: the middle of a single muscle's useful stroke (the package's
14-pouch actuator model gives about 8 mm at 6 kV and 13 mm at 8 kV, with nothing below its
~3.3 kV threshold; 0.5 to 4.5 mm is well inside what it reaches and a model is fitted on).
"""
AMPLITUDE_M = 0.002
"""Default ``amplitude_m`` in m: 2 mm, so ``offset_m +- amplitude_m`` = 0.5 to 4.5 mm."""

MAX_SPEED_RAD_PER_S = lim.MAX_SPEED_RAD_PER_S
"""
Default ``max_speed_rad_per_s`` in rad/s (:data:`hasel_ssm_ros.limits.MAX_SPEED_RAD_PER_S`,
the safety supervisor's default of the same parameter: the fastest joint motion its angle-jump
check allows); a trajectory or set point asking for more is refused (with a rate-aware model,
a hold asked at 1e300 rad/s was +-8 kV).
"""


class Reference(Node):
    """The reference player (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters, build the trajectory, start the timer."""
        super().__init__('reference', **kwargs)
        declare_realtime(self)   # realtime_priority, lock_memory
        self.joint_name = declare_shared_limits(self, 'joint_name')['joint_name']
        self.muscles, self.output_unit = declare_layout(self)
        self.rate_hz = declare(self, 'rate_hz', RATE_HZ, 'publishing rate in Hz', 1.0, 5000.0,
                               read_only=True)
        kind = declare(self, 'kind', 'random', f'trajectory family, one of {list(KINDS)}',
                       read_only=True)
        duration = declare(self, 'duration_s', 60.0, 'trajectory length in s', 0.01, 1e5,
                           read_only=True)
        amplitude = declare(self, 'amplitude_rad', math.radians(30.0),
                            "amplitude in rad (output_unit 'rad')", 0.0, 1.5, read_only=True)
        offset = declare(self, 'offset_rad', 0.0, 'offset in rad added to the '
                         "trajectory (output_unit 'rad'; not to a csv)", -1.5, 1.5, read_only=True)
        amplitude_m = declare(self, 'amplitude_m', AMPLITUDE_M, 'amplitude in m (output_unit '
                              "'m', a stroke)", 0.0, 0.05, read_only=True)
        offset_m = declare(self, 'offset_m', OFFSET_M, 'offset in m added to the '
                           "trajectory (output_unit 'm'; not to a csv)", -0.05, 0.05,
                           read_only=True)
        if self.output_unit == 'm':
            amplitude, offset = amplitude_m, offset_m
        seed = declare(self, 'seed', 0, 'seed of the random families', 0, 2 ** 31 - 1,
                       read_only=True)
        knots = declare(self, 'knot_spacing_s', 2.5, 'knot spacing of random/calibration in s',
                        0.01, 1e4, read_only=True)
        freq = declare(self, 'frequency_hz', 0.2, 'sine frequency in Hz', 1e-4, 100.0,
                       read_only=True)
        step = declare(self, 'step_period_s', 3.0, 'level duration of steps in s', 0.01, 1e4,
                       read_only=True)
        csv = declare(self, 'csv_file', '', 'CSV of "t_s, theta_rad" rows for kind=csv',
                      read_only=True)
        self.loop = declare(self, 'loop', False, 'repeat the trajectory instead of holding '
                            'its last value')
        bounds = (
            declare(self, 'theta_min_rad', lim.THETA_MIN_RAD, 'lower joint bound theta_min in '
                    "rad a trajectory must respect (the supervisor's)", -math.pi, math.pi,
                    read_only=True),
            declare(self, 'theta_max_rad', lim.THETA_MAX_RAD, 'upper joint bound theta_max in '
                    "rad a trajectory must respect (the supervisor's)", -math.pi, math.pi,
                    read_only=True))
        bounds_m = (
            declare(self, 's_min_m', S_MIN_M, 'lower stroke bound s_min in m a trajectory must '
                    "respect (output_unit 'm' only; the supervisor's)", -0.1, 0.1,
                    read_only=True),
            declare(self, 's_max_m', S_MAX_M, 'upper stroke bound s_max in m a trajectory must '
                    "respect (output_unit 'm' only; the supervisor's)", -0.1, 0.5,
                    read_only=True))
        speed = declare(self, 'max_speed_rad_per_s', MAX_SPEED_RAD_PER_S, 'fastest joint '
                        'motion in rad/s a trajectory or set point may ask for (its velocities, '
                        "the rate between its points; the supervisor's max_speed_rad_per_s)",
                        1e-3, 1e4, read_only=True)
        speed_m = declare(self, 'max_speed_m_per_s', MAX_SPEED_M_PER_S, 'fastest stroke '
                          "motion in m/s a trajectory or set point may ask for (output_unit 'm' "
                          "only; the supervisor's max_speed_m_per_s)", 1e-4, 100.0,
                          read_only=True)
        lo, hi = bounds_m if self.output_unit == 'm' else bounds
        self.max_speed = speed_m if self.output_unit == 'm' else speed
        """The speed limit in force, in rad/s (m/s for a stroke)."""
        self.follower = TrajectoryFollower(lo, hi, self.max_speed, self.output_unit)
        self.n_trajectories = 0
        """Trajectories accepted on arrival."""
        self.n_refused = 0
        """Trajectories refused."""
        self.last_refusal = ''
        """The reason of the last refusal ('' while none was)."""
        args = (kind, duration, 1.0 / self.rate_hz, amplitude, seed, knots, freq, step, csv)
        signal = reference_signal(*args)
        if kind != 'csv' and offset != 0.0:
            signal = signal + offset
        self.theta_d = signal.tolist()
        self.theta_d_dot = reference_velocity(*args).tolist()
        self.pub = control_publisher(self, JointReference, itf.TOPIC_REFERENCE)
        self._t0 = None
        self.finished = False
        barrier = barrier_of(self)
        # raw: a message's length is checked before anything of it is read; keep-last 1: the
        # newest trajectory replaces any other, so a flood of big ones holds one in the queue
        # (keep-last 10 of 48 MB messages was about 480 MB)
        self.create_subscription(JointTrajectory, itf.TOPIC_TRAJECTORY,
                                 barrier.guard(f'on {itf.TOPIC_TRAJECTORY}', self.on_trajectory),
                                 control_qos(1), raw=True)
        self._command = None
        self.n_commands = 0
        """Set points accepted on ``joint_command``."""
        self.n_refused_commands = 0
        """Set points refused."""
        self.create_subscription(JointState, itf.TOPIC_JOINT_COMMAND,
                                 barrier.guard(f'on {itf.TOPIC_JOINT_COMMAND}', self.on_command),
                                 CONTROL_QOS, raw=True)
        self.timer = guarded_timer(self, 1.0 / self.rate_hz, self.tick)
        ParamGuard(self, lambda values: None, self._apply)

    def _apply(self, values, changed):
        self.loop = bool(values['loop'])

    def _family(self, now):
        """Return ``(t, theta_d, theta_d_dot)`` of the precomputed family at ``now``."""
        if self._t0 is None:
            self._t0 = now
        t = (now - self._t0).nanoseconds * 1e-9
        k = int(round(t * self.rate_hz))
        n = len(self.theta_d)
        if k >= n:
            self.finished = True
            if not self.loop:
                return t, self.theta_d[-1], 0.0      # the last value is held: no rate
            k = k % n
        return t, self.theta_d[k], self.theta_d_dot[k]

    def _underlying(self, now):
        """
        Return ``(t, theta_d, theta_d_dot)`` of what plays under a trajectory at ``now``.

        The family, or the stack's last set point while one holds (until the next one or a
        trajectory takes over: a trajectory starts from it).
        """
        t, theta_d, rate = self._family(now)
        if self._command is not None:
            theta_d, rate = self._command
        return t, theta_d, rate

    def on_trajectory(self, msg):
        """
        Take a planner's trajectory, or refuse it whole (WARN with the reason, once a second).

        ``msg`` is the serialised message (the subscription's), or a ``JointTrajectory``.
        """
        now = self.get_clock().now()
        t, theta, rate = self._underlying(now)
        try:
            points = (itf.decode_trajectory_cdr(msg, self.joint_name)
                      if isinstance(msg, (bytes, bytearray, memoryview))
                      else itf.decode_trajectory(msg, self.joint_name))
            start = None if points.stamp_ns == 0 else \
                t + (points.stamp_ns - now.nanoseconds) * 1e-9
            self.follower.submit(t, start, points.times_s, points.theta, points.theta_dot,
                                 theta, rate)
        except (itf.BadMessage, TrajectoryError) as exc:
            self.n_refused += 1
            self.last_refusal = str(exc)
            self.get_logger().warning(f'trajectory refused: {exc}; the running motion '
                                      'continues', throttle_duration_sec=1.0)
            return
        self.n_trajectories += 1

    def on_command(self, msg):
        """
        Take a stack's set point (held until the next one or a trajectory), or refuse it.

        ``msg`` is the serialised message (the subscription's), or a ``JointState``.
        """
        lo, hi = self.follower.theta_min, self.follower.theta_max
        try:
            theta, rate = itf.decode_joint_command(_joint_state(msg), self.joint_name)
            if not lo <= theta <= hi:
                raise itf.BadMessage(f'position {theta!r} outside [{lo!r}, {hi!r}]')
            if abs(rate) > self.max_speed:
                unit = self.output_unit
                raise itf.BadMessage(f'velocity {rate!r} {unit}/s is beyond the speed limit '
                                     f'{self.max_speed!r} {unit}/s')
        except itf.BadMessage as exc:
            self.n_refused_commands += 1
            self.last_refusal = f'joint_command: {exc}'
            self.get_logger().warning(f'joint_command refused: {exc}; the last set point '
                                      'stays', throttle_duration_sec=1.0)
            return
        self.follower.cancel()
        self._command = (theta, rate)
        self.n_commands += 1

    def tick(self):
        """Publish the reference sample for the present time."""
        now = self.get_clock().now()
        t, theta_d, rate = self._underlying(now)
        n_refused = self.follower.n_refused
        theta_d, rate = self.follower.sample(t, theta_d, rate)
        if self.follower.n_refused != n_refused:          # refused at its (later) start
            self.n_refused += 1
            self.last_refusal = self.follower.last_refusal
            self.get_logger().warning(f'trajectory refused {self.last_refusal}; the running '
                                      'motion continues')
        self.pub.publish(joint_reference(now.to_msg(), self.joint_name, self.output_unit,
                                         theta_d, rate))


def _joint_state(msg):
    """Return a ``joint_command`` message: deserialised if bounded, or as it came."""
    if not isinstance(msg, (bytes, bytearray, memoryview)):
        return msg
    if len(msg) > itf.MAX_JOINT_COMMAND_BYTES:
        raise itf.BadMessage(f'the message is {len(msg)} bytes serialised, at most '
                             f'{itf.MAX_JOINT_COMMAND_BYTES} (refused unread)')
    try:
        return deserialize_message(bytes(msg), JointState)
    except Exception as exc:   # noqa: B902 - rclpy's error for bytes that are no JointState
        raise itf.BadMessage(f'not a serialised JointState ({type(exc).__name__})') from None


def main(args=None):
    """Run the ``reference`` node."""
    return run(Reference, args)


if __name__ == '__main__':
    raise SystemExit(main())
