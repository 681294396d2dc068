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
What every node of the package shares: parameters with descriptors, validation, QoS, spinning.

Parameters are declared with a descriptor (description with the unit, a range where one
applies).  rclpy itself refuses values outside a declared range; :class:`ParamGuard` adds the
node's own checks: a refused value gets ``SetParametersResult(successful=False, reason=...)``
and the old value stays in force.
"""

from __future__ import annotations

import math
import signal
import sys
from typing import Callable, Dict, Optional

from hasel_ssm_ros.interfaces import stamp_to_ns
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState


def control_qos(depth: int = 10) -> QoSProfile:
    """
    Return the control-path QoS (reliable, keep last, volatile) with a queue ``depth``.

    Parameters
    ----------
    depth : int
        Queue depth: 10 on the control path, deeper for observers that must not lose a
        message while they stall (the recorder, probes).

    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE)


CONTROL_QOS = control_qos(10)
"""QoS of every control-path subscription: reliable, keep last 10, volatile (fresh data)."""

CONTROL_PUBLISHER_QOS = control_qos(1000)
"""
QoS of every control-path publisher: reliable, keep last 1000 (1 s at 1 kHz), volatile.

A reliable publisher can resend a sample only while its own history holds it: with 10, a
subscriber whose process is starved for more than 10 samples (the recorder, a probe) loses
them whatever its own queue depth.  A deep publisher history costs memory only while a
subscriber lags; the controllers subscribe with :data:`CONTROL_QOS` (depth 10) and always act
on the newest samples.
"""


def declare(node: Node, name: str, default, description: str, lo=None, hi=None,
            read_only: bool = False):
    """
    Declare one parameter with a descriptor and return its current value.

    Parameters
    ----------
    node : Node
        The node.
    name : str
        Parameter name.
    default : bool, int, float, str or list
        Default value (fixes the type).
    description : str
        What it is, with its unit.
    lo, hi : float or int, optional
        Inclusive range (ints get an ``IntegerRange``, floats a ``FloatingPointRange``).
    read_only : bool, optional
        Refuse changes after start-up.

    """
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if lo is not None or hi is not None:
        if isinstance(default, bool):
            raise ValueError(f'{name}: a bool parameter has no range')
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(lo), to_value=float(hi), step=0.0)]
    return node.declare_parameter(name, default, desc).value


class ParamGuard:
    """
    Validate parameter changes as a whole and apply the accepted ones.

    Parameters
    ----------
    node : Node
        The node whose parameters are guarded.
    check : callable
        ``check(values: dict) -> None`` gets every declared parameter's value with the
        proposed changes merged in and raises ``ValueError`` (its message becomes the refusal
        reason) if the combination is not acceptable.
    apply : callable
        ``apply(values: dict, changed: set)`` puts an accepted change in force (called after
        the parameters are set).

    """

    def __init__(self, node: Node, check: Callable, apply: Callable):
        """Register the callbacks."""
        self._node = node
        self._check = check
        self._apply = apply
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_post_set)

    def values(self) -> Dict[str, object]:
        """Return every parameter's current value."""
        return {name: p.value for name, p in self._node._parameters.items()}

    def _on_set(self, params) -> SetParametersResult:
        values = self.values()
        for p in params:
            values[p.name] = p.value
        try:
            self._check(values)
        except ValueError as exc:
            reason = f'refused {", ".join(p.name for p in params)}: {exc}'
            self._node.get_logger().warning(reason)
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _on_post_set(self, params):
        self._apply(self.values(), {p.name for p in params})


def remember_by_stamp(store, stamp, value, limit: int):
    """
    Keep ``value`` in ``store`` (an OrderedDict) under ``stamp`` in ns; drop all but ``limit``.

    Parameters
    ----------
    store : collections.OrderedDict
        Stamp in ns -> value, oldest first.
    stamp : builtin_interfaces.msg.Time
        The joint-state stamp the value belongs to.
    value : object
        What to keep.
    limit : int
        How many of the newest entries stay.

    """
    store[stamp_to_ns(stamp.sec, stamp.nanosec)] = value
    while len(store) > limit:
        store.popitem(last=False)


def finite(*values) -> bool:
    """Return True if every value is a finite float."""
    try:
        return all(math.isfinite(v) for v in values)
    except TypeError:
        return False


def joint_state(stamp, names, position=(), velocity=(), effort=()) -> JointState:
    """
    Build a ``sensor_msgs/JointState``.

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
        Header stamp (the joint-state sample that caused this message).
    names : sequence of str
        Entry names.
    position, velocity, effort : sequence of float, optional
        Fields (see :mod:`hasel_ssm_ros.interfaces` for each topic's layout).

    """
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    msg.effort = [float(v) for v in effort]
    return msg


class RejectCounter:
    """
    Count ignored messages per reason and log each reason at most once per period.

    Parameters
    ----------
    node : Node
        For the logger and clock.
    period_s : float, optional
        Minimum time between two log lines of the same reason.

    """

    def __init__(self, node: Node, period_s: float = 5.0):
        """Start with no rejections."""
        self._node = node
        self._period_s = period_s
        self.counts: Dict[str, int] = {}

    def __call__(self, topic: str, reason: str):
        """
        Record one ignored message.

        Parameters
        ----------
        topic : str
            Where it came from.
        reason : str
            Why it was ignored.

        """
        key = f'{topic}: {reason}'
        n = self.counts.get(key, 0) + 1
        self.counts[key] = n
        self._node.get_logger().warning(
            f'ignored a message on {topic} ({reason}); {n} so far',
            throttle_duration_sec=self._period_s)

    @property
    def total(self) -> int:
        """Return the number of ignored messages."""
        return sum(self.counts.values())


def spin_nodes(nodes, executor=None, stop: Optional[Callable[[], bool]] = None,
               timeout_s: float = 0.1):
    """
    Spin nodes until shutdown (SIGINT / SIGTERM) or until ``stop()`` returns True.

    ``spin_once`` is looped instead of ``spin()``: the EventsExecutor of these rclpy wheels
    can hang in ``spin()``.

    Parameters
    ----------
    nodes : sequence of Node
        The nodes (added to the executor).
    executor : Executor, optional
        Default: ``rclpy.experimental.EventsExecutor`` if available, else
        SingleThreadedExecutor.
    stop : callable, optional
        Checked after every ``spin_once``.
    timeout_s : float, optional
        ``spin_once`` timeout.

    """
    if executor is None:
        executor = make_executor()
    for n in nodes:
        executor.add_node(n)
    try:
        while rclpy.ok() and not (stop is not None and stop()):
            executor.spin_once(timeout_sec=timeout_s)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for n in nodes:
            executor.remove_node(n)


def make_executor(context=None):
    """
    Return an EventsExecutor (if this rclpy has one) or a SingleThreadedExecutor.

    Parameters
    ----------
    context : rclpy.Context, optional
        Default: the global context.

    """
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:  # pragma: no cover - older rclpy
        return SingleThreadedExecutor(context=context)
    # EventsExecutor calls faulthandler.enable(), which needs a real stderr file descriptor;
    # under a captured or redirected sys.stderr (pytest, notebooks) give it the process's own.
    saved = sys.stderr
    try:
        if sys.__stderr__ is not None:
            sys.stderr = sys.__stderr__
        return EventsExecutor(context=context)
    finally:
        sys.stderr = saved


def run(node_class, args=None) -> int:
    """
    Run one node as a program: ``main()`` of every console script.

    SIGINT and SIGTERM stop the spin loop; the node is then destroyed and rclpy shut down
    outside any callback (so no callback publishes on a dead context), exit status 0.  A
    node that refuses its start-up parameters (``ValueError``) prints one line, status 2.

    Parameters
    ----------
    node_class : type
        A Node subclass taking no positional arguments.
    args : list of str, optional
        Command-line arguments (``--ros-args ...``).

    """
    rclpy.init(args=args, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = []

    def _stop(signum, frame):
        stop.append(signum)

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    node = None
    try:
        node = node_class()
        spin_nodes([node], stop=lambda: bool(stop), timeout_s=0.05)
    except ValueError as exc:
        print(f'{node_class.__name__}: {exc}')
        return 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


__all__ = ['CONTROL_PUBLISHER_QOS', 'CONTROL_QOS', 'control_qos', 'declare', 'finite',
           'joint_state', 'make_executor', 'Parameter', 'ParamGuard', 'RejectCounter',
           'remember_by_stamp', 'run', 'spin_nodes']
