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

Only ``std_msgs`` and ``sensor_msgs`` travel on the control path.  Every control-path message
is a ``sensor_msgs/JointState`` whose ``header.stamp`` is the stamp of the joint-state sample
that caused it (carried forward hop by hop, so end-to-end latency and stale data can be
measured anywhere).  Names are relative, so a namespace (``--ros-args -r __ns:=/elbow``) or a
remapping moves a whole joint.  Layouts (``<j>`` is the joint name parameter, default
``elbow``):

=================  =========================  ==============================================
topic              name[]                      fields used
=================  =========================  ==============================================
joint_states       [<j>]                       position [theta rad], velocity [rad/s]
reference          [<j>]                       position [theta_d rad]
feedforward        [<j>]                       position [theta_d rad], effort [V_ff V]
feedback           [<j>]                       position [theta~ rad], effort [V_fb V]
excitation         [<j>]                       effort [u V] (signed: > 0 right, < 0 left)
muscle_request     [<j>_right, <j>_left]       effort [V_R, V_L] (V), position [clutch 0/1]
muscle_command     [<j>_right, <j>_left]       same layout; the safety supervisor's output,
                                               the only topic the plant obeys
=================  =========================  ==============================================

Beside the control path, ``plant_fault`` (``std_msgs/String``, the fault names, for example
``ESTOP,OVER_VOLTAGE``) is published by the ``hardware_bridge`` while the device reports a
fault; the safety supervisor trips on it.

The ``reference`` stamp is the reference's own sample time (it is a set-point stream, not
caused by a sensor sample); every other topic carries the joint-state stamp.
"""

from __future__ import annotations

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
"""ROS 2 type name of every control-path message (rosbag2 / rosbags spelling)."""

TOPIC_JOINT_STATES = 'joint_states'
TOPIC_REFERENCE = 'reference'
TOPIC_FEEDFORWARD = 'feedforward'
TOPIC_FEEDBACK = 'feedback'
TOPIC_EXCITATION = 'excitation'
TOPIC_MUSCLE_REQUEST = 'muscle_request'
TOPIC_MUSCLE_COMMAND = 'muscle_command'
TOPIC_CONTROLLER_STATE = 'controller_state'
TOPIC_PLANT_FAULT = 'plant_fault'
"""``std_msgs/String``: a fault the plant reports (hardware_bridge -> safety_supervisor)."""
"""Recorded only (``msg_defs/ControllerState.msg``, written through rosbags' typestore)."""

CONTROLLER_STATE_TYPE = 'hasel_ssm_ros/msg/ControllerState'
"""Type name under which ``msg_defs/ControllerState.msg`` is registered in bags."""

DEFAULT_JOINT_NAME = 'elbow'
"""Default joint name (``name[0]`` of the single-joint messages)."""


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
