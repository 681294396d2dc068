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
The package's wire conventions: topic names, message types and field layouts (no rclpy here).

Every control-path topic but ``joint_states`` carries a typed message of
``hasel_ssm_interfaces`` (the rosidl package built from ``msg_defs/``): ``reference``
``JointReference``, ``feedforward`` ``FeedforwardState``, ``feedback`` ``FeedbackState``,
``excitation`` ``Excitation``, the muscle topics ``MuscleCommand``; ``joint_states`` stays a
``sensor_msgs/JointState`` (what every joint-state consumer reads).  Every control-path message
has a ``header.stamp`` that is the stamp of the joint-state sample that caused it (carried
forward hop by hop, so end-to-end latency and stale data can be measured anywhere).  Names are
relative, so a namespace (``--ros-args -r __ns:=/elbow``) or a remapping moves a whole joint.
Layouts (``<j>`` is the joint name parameter, default ``elbow``; ``<u>`` the ``output_unit``,
rad or m):

=================  ============================  ==============================================
topic              names                         fields used
=================  ============================  ==============================================
joint_states       name [<j>]                    JointState: position [theta rad]
reference          joint_name <j>                JointReference: output_unit, position
                                                 (theta_d <u>), velocity (theta_d_dot <u>/s;
                                                 0 for a set point without a rate)
feedforward        joint_name <j>                FeedforwardState: output_unit, theta_d,
                                                 theta_d_dot, v_ff_v (V), model_type ('' =
                                                 no model, V_ff = 0)
feedback           joint_name <j>                FeedbackState: output_unit, theta_filtered
                                                 (theta~ <u>), error (theta_d - theta~ <u>),
                                                 v_fb_v (V_fb V)
excitation         joint_name <j>                Excitation: u_v (u V; signed: > 0 right,
                                                 < 0 left)
muscle_request     name [<j>_right, <j>_left]    MuscleCommand: voltage_v [V_R, V_L] (V),
                                                 clutch_engaged [bool, bool], ramp_gain
                                                 [gain_R, gain_L] (or empty)
muscle_command     name [<j>_right, <j>_left]    same type and layout; the safety supervisor's
                                                 output, the only topic the plant obeys
=================  ============================  ==============================================

With ``muscles: single`` (one muscle on a load, no clutch: :data:`MUSCLES`) the observable
is the muscle's stroke ``s`` in m (``output_unit: m``) or an angle in rad, and the two muscle
topics carry one entry: name ``[<j>]``, voltage_v ``[V]`` (V, in ``[V_min, V_max]``), no
clutch_engaged and no ramp_gain.  Decoded, a one-muscle message is the right side of the
antagonistic layout with its clutch engaged for good (a muscle fixed to its load) and a left
side that is never powered, so the supervisor, the PI's anti-windup and the plant interlock
apply unchanged.

Beside the control path, ``plant_fault`` (``hasel_ssm_interfaces/PlantFault``: ``faults`` the
fault names, for example ``['ESTOP', 'OVER_VOLTAGE']``, ``device_status`` the device's raw
status bits) is published by the ``hardware_bridge`` while the device reports a fault and by
``joint_sim`` when it refuses a command (:func:`encode_plant_fault`); the safety supervisor
trips on it (:func:`decode_plant_fault`).

A planner's input, ``trajectory`` (``trajectory_msgs/JointTrajectory``, subscribed by the
``reference`` node), is read by :func:`decode_trajectory`: the column of the joint among
``joint_names``, the other joints ignored.  A stack's set point, ``joint_command``
(``sensor_msgs/JointState``: the joint alone, one position, no velocity or one; what a
JointState-topic ros2_control hardware interface sends), is read by
:func:`decode_joint_command`.

The ``reference`` stamp is the reference's own sample time (it is a set-point stream, not
caused by a sensor sample); every other topic carries the joint-state stamp.

Each topic has one decoder here (``decode_<topic>``), used by every node that subscribes to
it: it checks the names (and, for the muscle topics, the array lengths) of the layout above,
the ``output_unit`` where the receiver has one, and (where the receiver needs it) that the
values are finite, and returns the values, or raises :class:`BadMessage` naming the field
that is wrong; the node ignores and counts such a message.  A ``header.stamp`` that is not a
ROS time (``sec`` negative, ``nanosec`` of a second or more) is refused the same way
(:func:`decode_stamp`, which every subscription of the package applies before the decoder;
the trajectory and set-point decoders apply it themselves).  Each typed topic has one encoder
(``encode_<topic>``; :func:`encode_muscles` for both muscle topics) returning the message's
fields.  The decoders read the fields by name, so any object with the fields of the topic's
message will do (no ROS import here).

Bags written before the typed messages hold these topics as ``JointState``: ``muscle_command``
with the voltages in effort, clutch 0 / 1 in position and ramp gains in velocity
(:func:`legacy_muscle_arrays`); ``reference`` position ``[theta_d]``, velocity
``[theta_d_dot]`` or empty; ``feedforward`` position ``[theta_d]``, effort ``[V_ff]``;
``feedback`` position ``[theta~]``, effort ``[V_fb]``; ``excitation`` effort ``[u]``
(:func:`legacy_fields` reads them as the typed fields).
"""

from __future__ import annotations

import math
import struct
from types import SimpleNamespace
from typing import NamedTuple, Optional, Tuple

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
"""ROS 2 type name of ``joint_states`` (rosbag2 / rosbags spelling), and of the other
control-path topics in bags written before the typed messages."""

TOPIC_JOINT_STATES = 'joint_states'
TOPIC_REFERENCE = 'reference'
TOPIC_FEEDFORWARD = 'feedforward'
TOPIC_FEEDBACK = 'feedback'
TOPIC_EXCITATION = 'excitation'
TOPIC_MUSCLE_REQUEST = 'muscle_request'
TOPIC_MUSCLE_COMMAND = 'muscle_command'
TOPIC_CONTROLLER_STATE = 'controller_state'
"""``ControllerState``: written into bags by the recorder (through rosbags' typestore) and
published live by ``pi_feedback`` on ``~/controller_state`` (:func:`encode_controller_state`)."""
TOPIC_PLANT_FAULT = 'plant_fault'
"""``PlantFault``: a fault the plant reports (hardware_bridge / joint_sim -> safety_supervisor)."""
TOPIC_TRAJECTORY = 'trajectory'
"""``trajectory_msgs/JointTrajectory``: a planner's points for the ``reference`` node."""
TOPIC_JOINT_COMMAND = 'joint_command'
"""``sensor_msgs/JointState``: a stack's position set point for the ``reference`` node (what a
JointState-topic ros2_control hardware interface such as topic_based_ros2_control sends)."""
TRAJECTORY_TYPE = 'trajectory_msgs/msg/JointTrajectory'
"""ROS 2 type name of :data:`TOPIC_TRAJECTORY`."""

INTERFACES_PACKAGE = 'hasel_ssm_interfaces'
"""The package's rosidl interfaces package (``msg_defs/``, built by ``make venv`` / colcon)."""
MESSAGE_NAMES = ('ControllerState', 'Excitation', 'FeedbackState', 'FeedforwardState',
                 'JointReference', 'MuscleCommand', 'PlantFault')
"""The messages of :data:`INTERFACES_PACKAGE` (``msg_defs/msg/<name>.msg``)."""


def interface_type(name: str) -> str:
    """Return the ROS 2 type name of message ``name`` of :data:`INTERFACES_PACKAGE`."""
    return f'{INTERFACES_PACKAGE}/msg/{name}'


MUSCLE_COMMAND_TYPE = interface_type('MuscleCommand')
"""Type of ``muscle_request`` and ``muscle_command``."""
CONTROLLER_STATE_TYPE = interface_type('ControllerState')
"""Type name of ``msg_defs/msg/ControllerState.msg`` (in bags and on the wire)."""
LEGACY_CONTROLLER_STATE_TYPE = 'hasel_ssm_ros/msg/ControllerState'
"""The same record's type name in bags written before the interfaces package (read only)."""

FEEDFORWARD_STATE_TYPE = interface_type('FeedforwardState')
"""Type of ``feedforward``."""

MUSCLE_TOPICS = (TOPIC_MUSCLE_REQUEST, TOPIC_MUSCLE_COMMAND)
"""The topics of type :data:`MUSCLE_COMMAND_TYPE`."""

JOINT_REFERENCE_TYPE = interface_type('JointReference')
"""Type of ``reference``."""
FEEDBACK_STATE_TYPE = interface_type('FeedbackState')
"""Type of ``feedback``."""
EXCITATION_TYPE = interface_type('Excitation')
"""Type of ``excitation``."""

_TOPIC_TYPES = {TOPIC_MUSCLE_REQUEST: MUSCLE_COMMAND_TYPE,
                TOPIC_MUSCLE_COMMAND: MUSCLE_COMMAND_TYPE,
                TOPIC_REFERENCE: JOINT_REFERENCE_TYPE,
                TOPIC_FEEDFORWARD: FEEDFORWARD_STATE_TYPE,
                TOPIC_FEEDBACK: FEEDBACK_STATE_TYPE,
                TOPIC_EXCITATION: EXCITATION_TYPE}


def topic_type(topic: str) -> str:
    """
    Return the message type of a control-path topic, by its last name component.

    Parameters
    ----------
    topic : str
        A topic name, relative or fully qualified (``/elbow/muscle_command``).

    Returns
    -------
    str
        :data:`MUSCLE_COMMAND_TYPE` for the muscle topics, :data:`JOINT_REFERENCE_TYPE`
        for ``reference``, :data:`FEEDFORWARD_STATE_TYPE` for ``feedforward``,
        :data:`FEEDBACK_STATE_TYPE` for ``feedback``, :data:`EXCITATION_TYPE` for
        ``excitation``, else :data:`JOINT_STATE_TYPE` (``joint_states``).

    """
    return _TOPIC_TYPES.get(topic.rsplit('/', 1)[-1], JOINT_STATE_TYPE)


DEFAULT_JOINT_NAME = 'elbow'
"""Default joint name (``name[0]`` of the single-joint messages)."""

ANTAGONISTIC = 'antagonistic'
"""Layout of the antagonistic HASEL-clutch joint (two muscles, two clutches; the default)."""
SINGLE = 'single'
"""Layout of one muscle on a load (no clutch): the first thing a lab characterises."""
MUSCLES = (ANTAGONISTIC, SINGLE)
"""Values of the shared ``muscles`` parameter."""
OUTPUT_UNITS = ('rad', 'm')
"""Values of the shared ``output_unit`` parameter: a joint angle in rad or a stroke in m."""


def check_layout(muscles: str, output_unit: str) -> None:
    """
    Refuse an unknown layout or unit, or a combination that cannot be (one line).

    Parameters
    ----------
    muscles : str
        One of :data:`MUSCLES`.
    output_unit : str
        One of :data:`OUTPUT_UNITS`; the antagonistic joint's observable is an angle
        (``rad``), a single muscle's its stroke (``m``) or, on a lever, an angle (``rad``).

    Raises
    ------
    ValueError
        Naming the parameter and the allowed values.

    """
    if muscles not in MUSCLES:
        raise ValueError(f'parameter muscles must be one of {list(MUSCLES)}, got {muscles!r}')
    if output_unit not in OUTPUT_UNITS:
        raise ValueError(f'parameter output_unit must be one of {list(OUTPUT_UNITS)}, got '
                         f'{output_unit!r}')
    if muscles == ANTAGONISTIC and output_unit != 'rad':
        raise ValueError(f'parameter output_unit is {output_unit!r}, but the antagonistic '
                         "joint's observable is its angle: output_unit must be 'rad' (or "
                         'set muscles: single)')


def muscle_names(joint_name: str, muscles: str = ANTAGONISTIC) -> tuple:
    """
    Return the ``name[]`` of the ``muscle_request`` / ``muscle_command`` messages.

    Parameters
    ----------
    joint_name : str
        The joint's (or the single muscle's) name.
    muscles : str, optional
        :data:`ANTAGONISTIC` (``(<j>_right, <j>_left)``, :func:`side_names`) or
        :data:`SINGLE` (``(<j>,)``).

    """
    if muscles == SINGLE:
        return (joint_name,)
    if muscles != ANTAGONISTIC:
        raise ValueError(f'muscles must be one of {list(MUSCLES)}, got {muscles!r}')
    return side_names(joint_name)


def side_names(joint_name: str) -> tuple[str, str]:
    """
    Return the ``name[]`` of the two-entry muscle messages for a joint.

    Parameters
    ----------
    joint_name : str
        The joint's name.

    Returns
    -------
    tuple of str
        ``(<joint>_right, <joint>_left)``.

    """
    return f'{joint_name}_right', f'{joint_name}_left'


def joint_state_fields(names, position=(), velocity=(), effort=()) -> dict:
    """
    Return the ``name[]`` and the arrays of a ``sensor_msgs/JointState`` as plain lists.

    The one place of the message's field layout: ``nodes.common.joint_state`` (an rclpy
    message) and ``io.bags.joint_state`` (a rosbags one, for bags) build from it.

    Parameters
    ----------
    names : sequence of str
        ``name[]``.
    position, velocity, effort : sequence of float, optional
        The arrays (each topic's use of them: the table of the module docstring); not
        checked against ``names`` here.

    Returns
    -------
    dict
        ``{'name': list, 'position': list of float, 'velocity': ..., 'effort': ...}``, the
        keyword arguments of the message's constructor.

    """
    return {'name': list(names), 'position': [float(v) for v in position],
            'velocity': [float(v) for v in velocity], 'effort': [float(v) for v in effort]}


def stamp_to_ns(sec: int, nanosec: int) -> int:
    """
    Convert a ``builtin_interfaces/Time`` to integer nanoseconds.

    Parameters
    ----------
    sec, nanosec : int
        The stamp's fields.

    """
    return int(sec) * 1_000_000_000 + int(nanosec)


def ns_to_stamp(ns: int) -> tuple[int, int]:
    """
    Convert integer nanoseconds to ``(sec, nanosec)`` of a ``builtin_interfaces/Time``.

    Parameters
    ----------
    ns : int
        Time in ns (>= 0).

    """
    ns = int(ns)
    if ns < 0:
        raise ValueError(f'a ROS time stamp cannot be negative, got {ns} ns')
    return ns // 1_000_000_000, ns % 1_000_000_000


class BadMessage(ValueError):
    """A control-path message that does not fit its topic's layout; the text says why."""


NS_PER_S = 1_000_000_000
"""Nanoseconds per second: ``nanosec`` of a ``builtin_interfaces/Time`` is below it."""


def decode_stamp(stamp) -> int:
    """
    Return a message's ``header.stamp`` in ns, or refuse one that is not a ROS time.

    ``builtin_interfaces/Time`` holds ``sec`` as an int32 and ``nanosec`` as a uint32, so a
    publisher can send ``sec = -1`` or ``nanosec = 4e9``: no clock gives them (ROS time starts
    at 0, ``nanosec`` counts the fraction of a second), and a stamp carried forward hop by hop
    must stay encodable (:func:`ns_to_stamp` refuses a negative one).

    Parameters
    ----------
    stamp : builtin_interfaces/Time
        Or any object with ``sec`` and ``nanosec``.

    Raises
    ------
    BadMessage
        ``sec`` negative or ``nanosec`` not below :data:`NS_PER_S` (one line naming it).

    """
    sec, nanosec = stamp.sec, stamp.nanosec
    if sec < 0:
        raise BadMessage(f'header.stamp.sec {sec} is negative (a ROS time is >= 0)')
    if not 0 <= nanosec < NS_PER_S:
        raise BadMessage(f'header.stamp.nanosec {nanosec} is not in [0, {NS_PER_S})')
    return stamp_to_ns(sec, nanosec)


class Muscles(NamedTuple):
    """
    The fields of a ``muscle_request`` or ``muscle_command`` message.

    Attributes
    ----------
    V_right_V, V_left_V : float
        Muscle voltages in V.
    clutch_right, clutch_left : float or int
        Clutch outputs (0 released, 1 engaged; an int after a strict decode).
    gain_right, gain_left : float or None
        Ramp gains of the clutch scheduler (``velocity``); None when the message does not
        carry two finite ones.

    """

    V_right_V: float
    V_left_V: float
    clutch_right: float
    clutch_left: float
    gain_right: Optional[float]
    gain_left: Optional[float]


def _names(names) -> str:
    """Return ``names`` for a reason: at most three, each cut to 40 characters."""
    shown = ', '.join(repr(str(n)[:40]) for n in list(names[:3]))
    return f'[{shown}{", ..." if len(names) > 3 else ""}] ({len(names)} names)'


def _one_entry(msg, joint_name: str, field: str, what: str):
    names = msg.name
    if len(names) != 1 or names[0] != joint_name:
        raise BadMessage(f'names {_names(names)} are not [{joint_name!r}]')
    values = getattr(msg, field)
    if len(values) != 1:
        raise BadMessage(f'{len(values)} {field} values, need 1 ({what})')
    return values[0]


def _finite(value: float, what: str) -> float:
    if not math.isfinite(value):
        raise BadMessage(f'non-finite {what} {value!r}')
    return value


def decode_joint_state(msg, joint_name: str, allow_non_finite: bool = False) -> float:
    """
    Return ``theta`` in rad of a ``joint_states`` message for ``joint_name``.

    Parameters
    ----------
    msg : sensor_msgs/JointState
        The message.
    joint_name : str
        The joint's name.
    allow_non_finite : bool, optional
        Return a NaN or infinite angle instead of refusing it (the safety supervisor, which
        trips on it).

    Raises
    ------
    BadMessage
        Other names, not exactly one position, or a non-finite one (unless allowed).

    """
    theta = _one_entry(msg, joint_name, 'position', 'theta in rad')
    return theta if allow_non_finite else _finite(theta, 'joint angle')


def decode_joint_command(msg, joint_name: str) -> Tuple[float, float]:
    """
    Return ``(theta_d, theta_d_dot)`` of a ``joint_command`` set point for ``joint_name``.

    Parameters
    ----------
    msg : sensor_msgs/JointState
        The command: the joint alone, one position (rad, or m for a stroke) and no velocity
        (a set point: rate 0) or one.
    joint_name : str
        The joint's name.

    Raises
    ------
    BadMessage
        A stamp that is not a ROS time (:func:`decode_stamp`), other names, not exactly one
        position, more than one velocity, or a non-finite value.

    """
    decode_stamp(msg.header.stamp)
    theta = _finite(_one_entry(msg, joint_name, 'position', 'the set point'),
                    'commanded position')
    velocity = msg.velocity
    if len(velocity) > 1:
        raise BadMessage(f'{len(velocity)} velocity values, need 0 or 1 (the set point rate)')
    rate = _finite(velocity[0], 'commanded velocity') if len(velocity) else 0.0
    return theta, rate


class Reference(NamedTuple):
    """
    The fields of a ``reference`` message (``JointReference``, :func:`decode_reference`).

    Attributes
    ----------
    theta_d : float
        Desired output in the message's ``output_unit`` (rad, or m for a stroke).
    theta_d_dot : float
        Its rate per s (rad/s or m/s); 0 for a set point (a sample without a rate).

    """

    theta_d: float
    theta_d_dot: float


def encode_reference(joint_name: str, output_unit: str, theta_d: float,
                     theta_d_dot: float = 0.0) -> dict:
    """
    Return the fields of a ``reference`` message (the header is the caller's).

    The one encoder of the topic (``JointReference``; the inverse of
    :func:`decode_reference`).

    Parameters
    ----------
    joint_name : str
        The joint (or the single muscle).
    output_unit : str
        ``'rad'`` or ``'m'``: the unit of ``theta_d``.
    theta_d : float
        Desired output, in ``position``.
    theta_d_dot : float, optional
        Its rate per s, in ``velocity``; 0 (the default) for a set point without a rate.

    """
    return {'joint_name': str(joint_name), 'output_unit': str(output_unit),
            'position': float(theta_d), 'velocity': float(theta_d_dot)}


def _check_joint_and_unit(msg, joint_name: str, output_unit: Optional[str]) -> None:
    """Refuse another ``joint_name`` or an ``output_unit`` other than the receiver's."""
    if msg.joint_name != joint_name:
        raise BadMessage(f'joint_name {str(msg.joint_name)[:40]!r} is not {joint_name!r}')
    unit = msg.output_unit
    if unit not in OUTPUT_UNITS or (output_unit is not None and unit != output_unit):
        want = list(OUTPUT_UNITS) if output_unit is None else repr(output_unit)
        raise BadMessage(f'output_unit {str(unit)[:40]!r} is not {want}')


def decode_reference(msg, joint_name: str, output_unit: Optional[str] = None) -> Reference:
    """
    Return ``(theta_d, theta_d_dot)`` of a ``reference`` message (``JointReference``).

    ``theta_d`` is the message's ``position``, ``theta_d_dot`` its ``velocity`` (0 for a
    set point: a rate-aware feedforward then uses ``theta_d`` alone).

    Parameters
    ----------
    msg : hasel_ssm_interfaces/JointReference
        The message (any object with its fields).
    joint_name : str
        The joint's name.
    output_unit : str, optional
        The receiver's ``output_unit``; None accepts either.

    Raises
    ------
    BadMessage
        Another ``joint_name``, another ``output_unit``, or a non-finite ``position`` or
        ``velocity``.

    """
    _check_joint_and_unit(msg, joint_name, output_unit)
    return Reference(_finite(msg.position, 'position'), _finite(msg.velocity, 'velocity'))


MAX_TRAJECTORY_POINTS = 10_000
"""Most points a ``trajectory`` message may have (10 s at 1 kHz); more are refused unread."""

MAX_TRAJECTORY_BYTES = 4 * 1024 * 1024
"""
Largest serialised ``trajectory`` message in bytes (4 MiB) :func:`decode_trajectory_cdr` reads:
:data:`MAX_TRAJECTORY_POINTS` points of a 12-joint arm with positions and velocities take
about 2.2 MB.  A larger one is refused by its length alone, before anything of it is read
(rclpy deserialising 100 000 points into Python objects took 1.3 s of the executor here).
"""

MAX_JOINT_COMMAND_BYTES = 64 * 1024
"""
Largest serialised ``joint_command`` message in bytes (64 KiB; a set point of one joint takes
under 100): a larger one is refused by its length before it is deserialised.
"""


class TrajectoryPoints(NamedTuple):
    """
    The points of one joint in a ``trajectory`` message (:func:`decode_trajectory`).

    Attributes
    ----------
    stamp_ns : int
        ``header.stamp`` in ns: the start time (0 = when it arrives).
    times_s : tuple of float
        ``time_from_start`` of each point in s.
    theta : tuple of float
        The joint's position at each point in rad (or m).
    theta_dot : tuple of float or None
        Its velocity at each point in rad/s (or m/s), None when no point gives velocities.

    """

    stamp_ns: int
    times_s: tuple
    theta: tuple
    theta_dot: Optional[tuple]


def decode_trajectory(msg, joint_name: str) -> TrajectoryPoints:
    """
    Return the points of ``joint_name`` in a ``trajectory_msgs/JointTrajectory`` message.

    Accelerations and efforts are not used.  The values are returned as they are: their
    checks (finite, increasing times, bounds) are the core's
    (:func:`hasel_ssm_ros.control.trajectory.check_points`).

    Parameters
    ----------
    msg : trajectory_msgs/JointTrajectory
        Or any object with its fields.
    joint_name : str
        The joint of this graph; other joints' columns are ignored.

    Raises
    ------
    BadMessage
        ``joint_names`` without the joint (or with it twice), no points or more than
        :data:`MAX_TRAJECTORY_POINTS`, a point whose
        positions are not one per joint, or whose velocities are neither none nor one per
        joint, or velocities on some points only.

    """
    names = list(msg.joint_names)
    if names.count(joint_name) != 1:
        what = 'do not include' if joint_name not in names else 'name twice'
        raise BadMessage(f'joint_names {_names(names)} {what} {joint_name!r}')
    if len(msg.points) == 0:
        raise BadMessage('the trajectory has no points')
    if len(msg.points) > MAX_TRAJECTORY_POINTS:
        raise BadMessage(f'the trajectory has {len(msg.points)} points, at most '
                         f'{MAX_TRAJECTORY_POINTS}')
    col = names.index(joint_name)
    times, theta, theta_dot = [], [], []
    for k, point in enumerate(msg.points):
        if len(point.positions) != len(names):
            raise BadMessage(f'point {k} has {len(point.positions)} positions for '
                             f'{len(names)} joint_names')
        if len(point.velocities) not in (0, len(names)):
            raise BadMessage(f'point {k} has {len(point.velocities)} velocities for '
                             f'{len(names)} joint_names (need none or one per joint)')
        d = point.time_from_start
        times.append(float(d.sec) + 1e-9 * float(d.nanosec))
        theta.append(float(point.positions[col]))
        if len(point.velocities):
            theta_dot.append(float(point.velocities[col]))
    if theta_dot and len(theta_dot) != len(theta):
        raise BadMessage(f'{len(theta_dot)} of {len(theta)} points give velocities (need '
                         'all or none)')
    return TrajectoryPoints(decode_stamp(msg.header.stamp), tuple(times), tuple(theta),
                            tuple(theta_dot) if theta_dot else None)


class _Cdr:
    """Read an XCDR1 stream (``CDR_LE`` / ``CDR_BE``, as rmw sends it) without rclpy."""

    def __init__(self, data, what: str):
        self.data = memoryview(data).cast('B')
        if len(self.data) < 8 or self.data[0] != 0 or self.data[1] > 1:
            raise BadMessage(f'not a serialised {what} (no XCDR1 encapsulation header)')
        self.end = '<' if self.data[1] else '>'
        self.size = len(self.data) - 4         # offsets count from after the header
        self.what = what
        self._u32 = struct.Struct(self.end + 'I')
        self._i32 = struct.Struct(self.end + 'i')

    def need(self, off: int, n: int) -> None:
        if off + n > self.size:
            raise BadMessage(f'the serialised {self.what} ends inside a field (truncated at '
                             f'byte {off + 4} of {self.size + 4})')

    def u32(self, off: int) -> int:
        self.need(off, 4)
        return self._u32.unpack_from(self.data, 4 + off)[0]

    def i32(self, off: int) -> int:
        self.need(off, 4)
        return self._i32.unpack_from(self.data, 4 + off)[0]

    def f64(self, off: int) -> float:
        self.need(off, 8)
        return struct.unpack_from(self.end + 'd', self.data, 4 + off)[0]

    def string(self, off: int) -> Tuple[str, int]:
        """Return the string at ``off`` (4-aligned) and the offset after it."""
        n = self.u32(off)
        self.need(off + 4, n)
        raw = bytes(self.data[4 + off + 4:4 + off + 4 + max(n - 1, 0)])     # no NUL
        return raw.decode('utf-8', 'replace'), off + 4 + n

    def strided(self, dtype: str, off: int, stride: int, count: int):
        """Return ``count`` values of ``dtype`` at ``off``, ``off + stride``, ... (numpy)."""
        import numpy as np        # lazy: only the trajectory decoder needs it
        dt = np.dtype(dtype).newbyteorder(self.end)
        if count:
            self.need(off + (count - 1) * stride, dt.itemsize)
        return np.ndarray((count,), dtype=dt, buffer=self.data, offset=4 + off,
                          strides=(stride,))


def _align(off: int, n: int) -> int:
    return (off + n - 1) & ~(n - 1)


def _point_layout(cdr: _Cdr, start: int, counts: Optional[tuple] = None):
    """
    Return ``(counts, count_offsets, data_offsets, time_offset, end)`` of a trajectory point.

    A ``JointTrajectoryPoint`` is four float64 sequences (positions, velocities,
    accelerations, effort) and a ``time_from_start`` (int32 sec, uint32 nanosec).  With
    ``counts`` given the layout is computed for them, nothing is read.
    """
    off = start
    read, count_offs, data_offs = [], [], []
    for k in range(4):
        off = _align(off, 4)
        count_offs.append(off)
        n = cdr.u32(off) if counts is None else counts[k]
        read.append(n)
        off += 4
        if n:
            off = _align(off, 8)
        data_offs.append(off)
        off += 8 * n
        if counts is None:
            cdr.need(off, 0)
    off = _align(off, 4)
    return tuple(read), count_offs, data_offs, off, off + 8


def _trajectory_columns_strided(cdr: _Cdr, start: int, n_points: int, n_names: int, col: int):
    """
    Return ``(times, theta, theta_dot or None)`` when every point has one layout, else None.

    The common case (a planner gives every point the same arrays): a point's size depends on
    its start modulo 8 only (the 8-byte alignment of its doubles; starts are 4-aligned), so
    after at most one point of another phase the points repeat with one stride, or with two
    alternating phases; each column is read as a strided numpy view per phase, without a
    Python loop over the points.  Every point's four lengths are checked the same way.
    """
    import numpy as np        # lazy: only this decoder needs it
    counts = _point_layout(cdr, start)[0]
    if counts[0] != n_names or counts[1] not in (0, n_names):
        return None

    def size(at):
        return _point_layout(cdr, at, counts)[4] - at

    s0 = size(start)
    if s0 % 8 == 0:                                  # every point in the first one's phase
        first, groups = 0, [(start, s0)]
    elif size(start + s0) % 8 == 0:                 # after the first, all in the other phase
        first, groups = 1, [(start + s0, size(start + s0))]
    else:                                            # the two phases alternate
        first, groups = 0, [(start, s0 + size(start + s0)),
                            (start + s0, s0 + size(start + s0))]
    times = np.empty(n_points)
    theta = np.empty(n_points)
    rates = np.empty(n_points) if counts[1] else None
    parts = [(slice(0, 1), start, 0)] if first else []
    parts += [(slice(first + j, n_points, len(groups)), at, stride)
              for j, (at, stride) in enumerate(groups)]
    for where, at, stride in parts:
        k = len(range(n_points)[where])
        if not k:
            continue
        _, count_offs, data_offs, time_off, end = _point_layout(cdr, at, counts)
        if at + (k - 1) * stride + (end - at) > cdr.size:
            return None                       # not all the points have this layout
        for field, want in zip(count_offs, counts):
            if not (cdr.strided('u4', field, stride, k) == want).all():
                return None                   # the points differ: read them one by one
        times[where] = (cdr.strided('i4', time_off, stride, k).astype(float)
                        + 1e-9 * cdr.strided('u4', time_off + 4, stride, k).astype(float))
        theta[where] = cdr.strided('f8', data_offs[0] + 8 * col, stride, k)
        if rates is not None:
            rates[where] = cdr.strided('f8', data_offs[1] + 8 * col, stride, k)
    return times.tolist(), theta.tolist(), None if rates is None else rates.tolist()


def _trajectory_columns_loop(cdr: _Cdr, start: int, n_points: int, n_names: int, col: int):
    """Return ``(times, theta, theta_dot or None)`` read point by point (any layouts)."""
    u32 = cdr._u32.unpack_from
    f64 = struct.Struct(cdr.end + 'd').unpack_from
    time_struct = struct.Struct(cdr.end + 'iI').unpack_from
    data, size = cdr.data, cdr.size
    times, theta, theta_dot = [], [], []
    off = start
    try:
        for k in range(n_points):
            lengths = []
            for field in range(4):
                off = (off + 3) & ~3
                n = u32(data, 4 + off)[0]
                off += 4
                if n:
                    off = (off + 7) & ~7
                    if field == 0:
                        value_at = off
                    elif field == 1:
                        rate_at = off
                    off += 8 * n
                    if off > size:
                        raise struct.error('past the end')
                lengths.append(n)
            if lengths[0] != n_names:
                raise BadMessage(f'point {k} has {lengths[0]} positions for {n_names} '
                                 'joint_names')
            if lengths[1] not in (0, n_names):
                raise BadMessage(f'point {k} has {lengths[1]} velocities for {n_names} '
                                 'joint_names (need none or one per joint)')
            off = (off + 3) & ~3
            sec, nanosec = time_struct(data, 4 + off)
            off += 8
            times.append(float(sec) + 1e-9 * float(nanosec))
            theta.append(f64(data, 4 + value_at + 8 * col)[0])
            if lengths[1]:
                theta_dot.append(f64(data, 4 + rate_at + 8 * col)[0])
    except struct.error:
        raise BadMessage(f'the serialised {cdr.what} ends inside point {k} (truncated at '
                         f'{size + 4} bytes)') from None
    if off > size:
        raise BadMessage(f'the serialised {cdr.what} ends inside point {n_points - 1}')
    if theta_dot and len(theta_dot) != len(theta):
        raise BadMessage(f'{len(theta_dot)} of {len(theta)} points give velocities (need '
                         'all or none)')
    return times, theta, theta_dot or None


def decode_trajectory_cdr(data, joint_name: str) -> TrajectoryPoints:
    """
    Return the points of ``joint_name`` in a serialised ``trajectory_msgs/JointTrajectory``.

    What :func:`decode_trajectory` returns for the message, read from its CDR bytes (what a
    raw subscription takes) without deserialising it: the length is checked first
    (:data:`MAX_TRAJECTORY_BYTES`), then the number of points
    (:data:`MAX_TRAJECTORY_POINTS`) before any point is read, and only the joint's column is
    read; when every point has the same arrays (the common case) the columns are read as
    strided views, without a Python loop over the points.  The same refusals as
    :func:`decode_trajectory`, with the same reasons, plus a truncated or oversized message.

    Parameters
    ----------
    data : bytes-like
        The serialised message, encapsulation header included (XCDR1, little or big endian).
    joint_name : str
        The joint of this graph.

    Raises
    ------
    BadMessage
        Too long, truncated, not XCDR1, a stamp that is no ROS time, or what
        :func:`decode_trajectory` refuses (one line).

    """
    if len(data) > MAX_TRAJECTORY_BYTES:
        raise BadMessage(f'the trajectory is {len(data)} bytes serialised, at most '
                         f'{MAX_TRAJECTORY_BYTES} (refused unread)')
    cdr = _Cdr(data, 'JointTrajectory')
    stamp = SimpleNamespace(sec=cdr.i32(0), nanosec=cdr.u32(4))
    _, off = cdr.string(8)                                  # header.frame_id
    off = _align(off, 4)
    n_names = cdr.u32(off)
    off += 4
    if n_names * 4 > cdr.size - off:
        raise BadMessage(f'the serialised JointTrajectory says {n_names} joint_names but has '
                         f'{cdr.size - off} bytes left')
    names = []
    for _ in range(n_names):
        name, off = cdr.string(_align(off, 4))
        names.append(name)
    if names.count(joint_name) != 1:
        what = 'do not include' if joint_name not in names else 'name twice'
        raise BadMessage(f'joint_names {_names(names)} {what} {joint_name!r}')
    off = _align(off, 4)
    n_points = cdr.u32(off)
    off += 4
    if n_points == 0:
        raise BadMessage('the trajectory has no points')
    if n_points > MAX_TRAJECTORY_POINTS:
        raise BadMessage(f'the trajectory has {n_points} points, at most '
                         f'{MAX_TRAJECTORY_POINTS}')
    if n_points * 24 > cdr.size - off:                  # 4 lengths and a time: 24 bytes each
        raise BadMessage(f'the serialised JointTrajectory says {n_points} points but has '
                         f'{cdr.size - off} bytes left')
    col = names.index(joint_name)
    columns = _trajectory_columns_strided(cdr, off, n_points, n_names, col)
    if columns is None:
        columns = _trajectory_columns_loop(cdr, off, n_points, n_names, col)
    times, theta, theta_dot = columns
    return TrajectoryPoints(decode_stamp(stamp), tuple(times), tuple(theta),
                            tuple(theta_dot) if theta_dot is not None else None)


def encode_excitation(joint_name: str, u_V: float) -> dict:
    """
    Return the fields of an ``excitation`` message (``Excitation``; the header is the caller's).

    Parameters
    ----------
    joint_name : str
        The joint (or the single muscle).
    u_V : float
        The input ``u`` in V (signed: > 0 right muscle, < 0 left), in ``u_v``.

    """
    return {'joint_name': str(joint_name), 'u_v': float(u_V)}


def decode_excitation(msg, joint_name: str) -> float:
    """
    Return the input ``u`` in V of an ``excitation`` message (``Excitation``), finite.

    Raises
    ------
    BadMessage
        Another ``joint_name``, or a non-finite ``u_v``.

    """
    if msg.joint_name != joint_name:
        raise BadMessage(f'joint_name {str(msg.joint_name)[:40]!r} is not {joint_name!r}')
    return _finite(msg.u_v, 'u_v')


class Feedforward(NamedTuple):
    """
    The fields of a ``feedforward`` message (``FeedforwardState``, :func:`decode_feedforward`).

    Attributes
    ----------
    theta_d : float
        Desired output in the message's ``output_unit`` (rad, or m for a stroke).
    V_ff_V : float
        Feedforward voltage ``V_ff = g^-1(theta_d)`` in V.
    theta_d_dot : float
        The rate of ``theta_d`` per s (0 for a static model).
    model_type : str
        The model in force; ``''`` means no model (``V_ff = 0``).

    """

    theta_d: float
    V_ff_V: float
    theta_d_dot: float
    model_type: str


def encode_feedforward(joint_name: str, output_unit: str, theta_d: float, theta_d_dot: float,
                       v_ff_V: float, model_type: str) -> dict:
    """
    Return the fields of a ``feedforward`` message (the header is the caller's).

    The one encoder of the topic (``FeedforwardState``; the inverse of
    :func:`decode_feedforward`).

    Parameters
    ----------
    joint_name : str
        The joint (or the single muscle).
    output_unit : str
        ``'rad'`` or ``'m'``: the unit of ``theta_d``.
    theta_d, theta_d_dot : float
        Desired output and its rate per s.
    v_ff_V : float
        Feedforward voltage ``V_ff`` in V.
    model_type : str
        The model in force, ``''`` without one.

    """
    return {'joint_name': str(joint_name), 'output_unit': str(output_unit),
            'theta_d': float(theta_d), 'theta_d_dot': float(theta_d_dot),
            'v_ff_v': float(v_ff_V), 'model_type': str(model_type)}


def decode_feedforward(msg, joint_name: str, output_unit: Optional[str] = None) -> Feedforward:
    """
    Return the fields of a ``feedforward`` message (``FeedforwardState``), all finite.

    Parameters
    ----------
    msg : hasel_ssm_interfaces/FeedforwardState
        The message (any object with its fields).
    joint_name : str
        The joint's name.
    output_unit : str, optional
        The receiver's ``output_unit``; None accepts either.

    Raises
    ------
    BadMessage
        Another ``joint_name``, another ``output_unit``, or a non-finite ``theta_d``,
        ``theta_d_dot`` or ``v_ff_v``.

    """
    _check_joint_and_unit(msg, joint_name, output_unit)
    return Feedforward(_finite(msg.theta_d, 'theta_d'), _finite(msg.v_ff_v, 'v_ff_v'),
                       _finite(msg.theta_d_dot, 'theta_d_dot'), str(msg.model_type))


class Feedback(NamedTuple):
    """
    The fields of a ``feedback`` message (``FeedbackState``, :func:`decode_feedback`).

    Attributes
    ----------
    theta_filtered : float
        EMA-filtered measurement ``theta~`` in the message's ``output_unit``.
    error : float
        Tracking error ``theta_d - theta~`` in the same unit.
    V_fb_V : float
        PI feedback voltage ``V_fb`` in V.

    """

    theta_filtered: float
    error: float
    V_fb_V: float


def encode_feedback(joint_name: str, output_unit: str, theta_filtered: float, error: float,
                    v_fb_V: float) -> dict:
    """
    Return the fields of a ``feedback`` message (``FeedbackState``; the header is the caller's).

    Parameters
    ----------
    joint_name : str
        The joint (or the single muscle).
    output_unit : str
        ``'rad'`` or ``'m'``: the unit of ``theta_filtered`` and ``error``.
    theta_filtered, error : float
        Filtered measurement ``theta~`` and tracking error ``theta_d - theta~``.
    v_fb_V : float
        Feedback voltage ``V_fb`` in V.

    """
    return {'joint_name': str(joint_name), 'output_unit': str(output_unit),
            'theta_filtered': float(theta_filtered), 'error': float(error),
            'v_fb_v': float(v_fb_V)}


def decode_feedback(msg, joint_name: str, output_unit: Optional[str] = None) -> Feedback:
    """
    Return the fields of a ``feedback`` message (``FeedbackState``), all finite.

    Parameters
    ----------
    msg : hasel_ssm_interfaces/FeedbackState
        The message (any object with its fields).
    joint_name : str
        The joint's name.
    output_unit : str, optional
        The receiver's ``output_unit``; None accepts either.

    Raises
    ------
    BadMessage
        Another ``joint_name``, another ``output_unit``, or a non-finite ``theta_filtered``,
        ``error`` or ``v_fb_v``.

    """
    _check_joint_and_unit(msg, joint_name, output_unit)
    return Feedback(_finite(msg.theta_filtered, 'theta_filtered'), _finite(msg.error, 'error'),
                    _finite(msg.v_fb_v, 'v_fb_v'))


def decode_muscles(msg, names: tuple, strict: bool = True) -> Muscles:
    """
    Return the fields of a ``muscle_request`` / ``muscle_command`` message.

    Parameters
    ----------
    msg : hasel_ssm_interfaces/MuscleCommand
        The message (any object with its fields: ``name``, ``voltage_v``,
        ``clutch_engaged``, ``ramp_gain``).
    names : tuple of str
        ``muscle_names(joint_name, muscles)``: two names (the antagonistic layout) or one
        (a single muscle: decoded as the right side, clutch engaged, the left side at 0 V
        and released, no ramp gains).
    strict : bool, optional
        Also refuse non-finite voltages (what a plant or an observer of the applied command
        needs); the safety supervisor decodes its requests with False and judges the values
        itself.

    Raises
    ------
    BadMessage
        Other names, not two voltages and two clutch states (one voltage and no clutch for
        a single muscle), ramp gains of another length than 0 or the number of names, or
        (strict) non-finite voltages.

    """
    if len(msg.name) != len(names) or tuple(msg.name) != tuple(names):
        raise BadMessage(f'names {_names(msg.name)} are not {list(names)}')
    return decode_muscle_arrays(len(names), msg.clutch_engaged, msg.ramp_gain, msg.voltage_v,
                                strict)


def decode_muscle_arrays(n_muscles: int, clutch_engaged, ramp_gain, voltage_v,
                         strict: bool = True) -> Muscles:
    """
    Return the fields of a muscle message from its arrays (the names checked elsewhere).

    The body of :func:`decode_muscles`, for a reader that has the arrays but not the names
    (the recorder parses the raw CDR and takes the number of names as the layout).

    Parameters
    ----------
    n_muscles : int
        Number of names: 2 (the antagonistic layout) or 1 (a single muscle).
    clutch_engaged : sequence of bool
        Clutch states (engaged = True); empty for a single muscle.
    ramp_gain : sequence of float
        Ramp gains of the clutch scheduler; empty or one per name.
    voltage_v : sequence of float
        Muscle voltages in V, one per name.
    strict : bool, optional
        As in :func:`decode_muscles`.

    Raises
    ------
    BadMessage
        Other array lengths, or (strict) non-finite voltages.

    """
    voltage_v = list(voltage_v)
    clutch_engaged = list(clutch_engaged)
    gains = list(ramp_gain)
    if n_muscles == 1:
        if len(voltage_v) != 1 or len(clutch_engaged) != 0 or len(gains) > 1:
            raise BadMessage(f'{len(voltage_v)} voltage_v and {len(clutch_engaged)} '
                             'clutch_engaged values, need 1 and 0 (one muscle, no clutch)')
        if strict and not math.isfinite(voltage_v[0]):
            raise BadMessage(f'non-finite voltage_v {voltage_v[0]!r} V')
        return Muscles(voltage_v[0], 0.0, 1, 0, None, None)
    if n_muscles != 2:
        raise BadMessage(f'{n_muscles} names, need 2 (or 1 for a single muscle)')
    if len(voltage_v) != 2 or len(clutch_engaged) != 2:
        raise BadMessage(f'{len(voltage_v)} voltage_v and {len(clutch_engaged)} clutch_engaged '
                         'values, need 2 and 2')
    if len(gains) not in (0, 2):
        raise BadMessage(f'{len(gains)} ramp_gain values, need 0 or 2')
    v_r, v_l = voltage_v
    c_r, c_l = (int(bool(c)) for c in clutch_engaged)
    if len(gains) == 2 and math.isfinite(gains[0]) and math.isfinite(gains[1]):
        g_r, g_l = gains
    else:
        g_r = g_l = None
    if strict and not (math.isfinite(v_r) and math.isfinite(v_l)):
        raise BadMessage(f'non-finite voltage_v ({v_r!r}, {v_l!r}) V')
    return Muscles(v_r, v_l, c_r, c_l, g_r, g_l)


def encode_muscles(names: tuple, command, gains=(0.0, 0.0)) -> dict:
    """
    Return the fields of a ``muscle_request`` / ``muscle_command`` (``MuscleCommand``).

    The one encoder of the muscle topics (the inverse of :func:`decode_muscles`).

    Parameters
    ----------
    names : tuple of str
        ``muscle_names(joint_name, muscles)``.
    command : sequence
        ``(V_right_V, V_left_V, clutch_right, clutch_left)`` (a ``SideCommand``); a single
        muscle sends ``V_right_V`` only (the right side is the muscle).
    gains : (float, float), optional
        Ramp gains ``(gain_R, gain_L)`` of the clutch scheduler (antagonistic only).

    Returns
    -------
    dict
        ``{'name', 'voltage_v', 'clutch_engaged', 'ramp_gain'}``: the keyword arguments of
        the message's constructor (the header is the caller's).

    """
    if len(names) == 1:
        return {'name': list(names), 'voltage_v': [float(command[0])], 'clutch_engaged': [],
                'ramp_gain': []}
    return {'name': list(names), 'voltage_v': [float(command[0]), float(command[1])],
            'clutch_engaged': [bool(command[2]), bool(command[3])],
            'ramp_gain': [float(gains[0]), float(gains[1])]}


def encode_controller_state(source_stamp_ns: int, theta_d: float, theta: float,
                            theta_filtered: float, v_ff_V: float, v_fb_V: float,
                            applied: Muscles, mode: str) -> dict:
    """
    Return the fields of a ``ControllerState`` (header and message objects are the caller's).

    Parameters
    ----------
    source_stamp_ns : int
        Stamp of the joint-state sample the record is about, in ns.
    theta_d, theta, theta_filtered : float
        Desired, measured and EMA-filtered output (rad, or m with ``output_unit: m``).
    v_ff_V, v_fb_V : float
        Feedforward and feedback voltages in V.
    applied : Muscles
        The muscle command in force (decoded ``muscle_command``).
    mode : str
        The controller's mode (``'fb'``, ``'ff+fb'``, ...).

    Returns
    -------
    dict
        ``source_stamp`` as ``(sec, nanosec)`` and the float / int / str fields by name.

    """
    return {'source_stamp': ns_to_stamp(source_stamp_ns), 'theta_d_rad': float(theta_d),
            'theta_rad': float(theta), 'theta_filtered_rad': float(theta_filtered),
            'v_ff_v': float(v_ff_V), 'v_fb_v': float(v_fb_V),
            'v_right_v': float(applied.V_right_V), 'v_left_v': float(applied.V_left_V),
            'clutch_right': int(applied.clutch_right), 'clutch_left': int(applied.clutch_left),
            'mode': str(mode)}


def encode_plant_fault(faults, device_status: int = 0) -> dict:
    """
    Return the fields of a ``plant_fault`` message (``PlantFault``; the header is the caller's).

    Parameters
    ----------
    faults : sequence of str
        The fault names (the device's status names, or ``joint_sim``'s ``NAME: detail``).
    device_status : int, optional
        The device's raw status bits (0 when there is no device).

    """
    return {'faults': [str(f) for f in faults], 'device_status': int(device_status)}


def decode_plant_fault(msg) -> str:
    """
    Return the faults of a ``plant_fault`` message as one text (names joined by commas).

    An empty text means no fault.

    Raises
    ------
    BadMessage
        A fault name that is empty.

    """
    faults = list(msg.faults)
    for i, name in enumerate(faults):
        if not name:
            raise BadMessage(f'faults[{i}] is empty')
    return ','.join(faults)


def legacy_muscle_arrays(position, velocity, effort) -> tuple:
    """
    Return ``(clutch_engaged, ramp_gain, voltage_v)`` of a muscle message of the old layout.

    Bags written before the typed messages carry ``muscle_command`` as a
    ``sensor_msgs/JointState``: ``effort`` the voltages in V, ``position`` the clutch
    outputs 0 / 1, ``velocity`` the ramp gains.  Read only (nothing sends that layout).

    Raises
    ------
    BadMessage
        Clutch outputs other than 0 or 1.

    """
    if any(c not in (0.0, 1.0) for c in position):
        raise BadMessage(f'clutch outputs {list(position)!r} are not 0 or 1')
    return [c == 1.0 for c in position], list(velocity), list(effort)


NUMERIC_FIELDS = {TOPIC_REFERENCE: ('position', 'velocity'),
                  TOPIC_FEEDFORWARD: ('theta_d', 'theta_d_dot', 'v_ff_v'),
                  TOPIC_FEEDBACK: ('theta_filtered', 'error', 'v_fb_v'),
                  TOPIC_EXCITATION: ('u_v',)}
"""The float64 fields of the typed single-joint topics' messages, in message order."""
LEGACY_TOPICS = tuple(NUMERIC_FIELDS)
"""The typed topics :func:`legacy_fields` reads from a ``JointState`` of an older bag."""


def legacy_fields(topic: str, position, velocity, effort) -> dict:
    """
    Return the typed message's numeric fields of a ``JointState`` of the old layout.

    Bags written before the typed messages carry :data:`LEGACY_TOPICS` as a
    ``sensor_msgs/JointState`` with one name: ``reference`` position ``[theta_d]`` and
    velocity ``[theta_d_dot]`` (or empty: a set point, rate 0); ``feedforward`` position
    ``[theta_d]``, effort ``[V_ff]`` (no rate: 0); ``feedback`` position ``[theta~]``,
    effort ``[V_fb]`` (no error was sent: NaN); ``excitation`` effort ``[u]``.  Read only
    (nothing sends that layout).

    Parameters
    ----------
    topic : str
        The topic, by its last name component.
    position, velocity, effort : sequence of float
        The message's arrays.

    Returns
    -------
    dict
        The numeric fields of the topic's typed message by name (``JointReference``:
        position, velocity; ``FeedforwardState``: theta_d, theta_d_dot, v_ff_v;
        ``FeedbackState``: theta_filtered, error, v_fb_v; ``Excitation``: u_v).

    Raises
    ------
    BadMessage
        Another topic, or arrays of other lengths than the layout's (one value, velocity
        of ``reference`` also none).

    """
    base = topic.rsplit('/', 1)[-1]

    def one(values, field):
        if len(values) != 1:
            raise BadMessage(f'{len(values)} {field} values in an old-layout {base} message, '
                             'need 1')
        return float(values[0])

    if base == TOPIC_REFERENCE:
        rate = 0.0 if len(velocity) == 0 else one(velocity, 'velocity')
        return {'position': one(position, 'position'), 'velocity': rate}
    if base == TOPIC_FEEDFORWARD:
        return {'theta_d': one(position, 'position'), 'theta_d_dot': 0.0,
                'v_ff_v': one(effort, 'effort')}
    if base == TOPIC_FEEDBACK:
        return {'theta_filtered': one(position, 'position'), 'error': math.nan,
                'v_fb_v': one(effort, 'effort')}
    if base == TOPIC_EXCITATION:
        return {'u_v': one(effort, 'effort')}
    raise BadMessage(f'topic {topic!r} has no old JointState layout to read (one of '
                     f'{list(LEGACY_TOPICS)})')


def stamp_of(msg) -> int:
    """Return the ``header.stamp`` of a message in integer ns."""
    stamp = msg.header.stamp
    return stamp_to_ns(stamp.sec, stamp.nanosec)
