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
and the old value stays in force; no exception of a check or of applying a value escapes, and
``use_sim_time`` cannot change after start-up.  At start-up, :func:`declare` turns a value of
the wrong type or out of range into one line naming the parameter, the value and what is
allowed, and :func:`run` prints that line (no traceback) and exits with status 2.

Parameters that were renamed (:data:`RENAMED_PARAMETERS`, e.g. ``V_max_V`` ->
``voltage_max_v``) are refused under their old name, at start-up (:class:`ParameterError`
naming the new one) and by ``SetParameters`` (the reason names the new one), never silently
ignored.
"""

from __future__ import annotations

import inspect
import math
import os
import sys
import tempfile
import threading
import time
import traceback
from typing import Callable, Dict, Optional

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from hasel_ssm_interfaces.msg import (Excitation, FeedbackState, FeedforwardState,
                                      JointReference, MuscleCommand)
from hasel_ssm_ros.interfaces import (BadMessage, decode_feedforward, decode_muscles,
                                      decode_stamp, encode_excitation, encode_feedback,
                                      encode_feedforward, encode_muscles, encode_reference,
                                      EXCITATION_TYPE,
                                      FEEDBACK_STATE_TYPE, FEEDFORWARD_STATE_TYPE,
                                      JOINT_REFERENCE_TYPE, joint_state_fields,
                                      MUSCLE_COMMAND_TYPE, stamp_to_ns, TOPIC_FEEDFORWARD,
                                      topic_type)
from hasel_ssm_ros.nodes import fused, programs
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
import rclpy
from rclpy.exceptions import (InvalidParameterTypeException, ParameterException,
                              ParameterNotDeclaredException)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

try:
    from rclpy.experimental import EventsExecutor
except ImportError:  # pragma: no cover - older rclpy
    EventsExecutor = None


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

USE_SIM_TIME = 'use_sim_time'
USE_SIM_TIME_REASON = ('use_sim_time cannot change while the node runs (its clock, and the '
                       'watchdogs on it, would switch under it); set it at start: '
                       '--ros-args -p use_sim_time:=true')


_TYPE_NAMES = {
    Parameter.Type.BOOL: 'a bool (true or false)',
    Parameter.Type.INTEGER: 'an integer',
    Parameter.Type.DOUBLE: 'a double (with a decimal point, e.g. 4000.0)',
    Parameter.Type.STRING: 'a string',
    Parameter.Type.BYTE_ARRAY: 'a byte array',
    Parameter.Type.BOOL_ARRAY: 'a list of bools',
    Parameter.Type.INTEGER_ARRAY: 'a list of integers',
    Parameter.Type.DOUBLE_ARRAY: 'a list of doubles',
    Parameter.Type.STRING_ARRAY: 'a list of strings',
}
REFUSAL_LOG_PERIOD_S = 1.0
"""ParamGuard logs at most one refusal line per this period in s (each reason is returned)."""
MAX_REASON_CHARS = 300
"""Longest refusal reason or start-up error line (a value is never echoed in full)."""


RENAMED_PARAMETERS: Dict[str, str] = {
    'T_s_s': 'sample_period_s',
    'V_max_V': 'voltage_max_v',
    'V_min_V': 'voltage_min_v',
    'dV_max_V': 'voltage_step_max_v',
    'amplitude_V': 'amplitude_v',
    'eps_V': 'dead_zone_v',
    'kp_V_per_rad': 'kp',
    'kp_V_per_m': 'kp',
    'ki_V_per_rad_s': 'ki',
    'ki_V_per_m_s': 'ki',
}
"""
Old ROS parameter name -> its new name.  A node that declares the new name refuses the old
one (the core's Python identifiers keep the paper's symbols: ``SafetyLimits.V_max_V``).
"""


class ParameterError(ValueError):
    """A start-up parameter is refused; the one-line message names it, its value and why."""


def renamed_text(old: str) -> str:
    """
    Return the one line that refuses the old parameter name ``old`` and names the new one.

    Parameters
    ----------
    old : str
        A key of :data:`RENAMED_PARAMETERS`.

    """
    new = RENAMED_PARAMETERS[old]
    unit = ' (in V per unit of output_unit)' if new in ('kp', 'ki') else ''
    return f'parameter {old} was renamed to {new}{unit}: set {new} instead'


class RenamedParameterRefused(ParameterNotDeclaredException):
    """An old parameter name was set at run time; ``str()`` names the new one."""

    def __init__(self, names):
        """Keep the refusal lines of the old ``names``."""
        super().__init__(list(names))
        self.text = '; '.join(renamed_text(n) for n in names)

    def __str__(self):
        """Return the refusal lines (``SetParametersResult.reason`` of the service)."""
        return self.text


def _refuse_renamed(params):
    """Pre-set callback: raise :class:`RenamedParameterRefused` for an old name."""
    old = [p.name for p in params if p.name in RENAMED_PARAMETERS]
    if old:
        raise RenamedParameterRefused(old)
    return params


def _guard_renamed(node: Node, name: str):
    """
    Refuse the old names of ``name``: given at start-up now, set at run time later.

    Parameters
    ----------
    node : Node
        The node that declares ``name``.
    name : str
        The parameter being declared.

    Raises
    ------
    ParameterError
        A start-up value (``-p``, ``--params-file``, ``parameter_overrides``) under an old name.

    """
    overrides = getattr(node, '_parameter_overrides', {})
    for old, new in RENAMED_PARAMETERS.items():
        if new == name and old in overrides:
            raise ParameterError(_one_line(
                f'{renamed_text(old)} (got {old}: {_short(overrides[old].value)})'))
    if any(new == name for new in RENAMED_PARAMETERS.values()) \
            and not getattr(node, '_hasel_renamed_guard', False):
        # rclpy calls the pre-set callbacks before it checks that the names are declared and
        # its parameter services turn this exception into a refusal with str() as reason
        node.add_pre_set_parameters_callback(_refuse_renamed)
        node._hasel_renamed_guard = True


def _short(value) -> str:
    text = repr(value) if not isinstance(value, str) else repr(value[:60])
    if isinstance(value, str) and len(value) > 60:
        text = text[:-1] + f"...' ({len(value)} characters)"
    return text if len(text) <= 80 else text[:77] + '...'


def _one_line(text: str, limit: int = MAX_REASON_CHARS) -> str:
    """Return ``text`` on one line, at most ``limit`` characters, encodable as UTF-8."""
    text = ' '.join(str(text).split())
    text = text if len(text) <= limit else text[:limit - 3] + '...'
    return text.encode('utf-8', 'backslashreplace').decode('utf-8')


def _range_text(lo, hi, default) -> str:
    if isinstance(default, int) and not isinstance(default, bool):
        return f'[{int(lo)}, {int(hi)}]'
    return f'[{float(lo)!r}, {float(hi)!r}]'


def declare(node: Node, name: str, default, description: str, lo=None, hi=None,
            read_only: bool = False):
    """
    Declare one parameter with a descriptor and return its current value.

    A start-up value (``--ros-args -p``, ``--params-file``, ``parameter_overrides``) of the
    wrong type or outside the range raises :class:`ParameterError` with one line naming the
    parameter, the value and the expected type or the allowed range (rclpy's own exceptions,
    which are not ``ValueError`` and print a traceback, do not escape).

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

    Raises
    ------
    ParameterError
        The start-up value is refused, or given under the parameter's old name
        (:data:`RENAMED_PARAMETERS`).

    """
    _guard_renamed(node, name)
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if lo is not None or hi is not None:
        if isinstance(default, bool):
            raise ValueError(f'{name}: a bool parameter has no range')
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(lo), to_value=float(hi), step=0.0)]
    try:
        return node.declare_parameter(name, default, desc).value
    except ParameterException as exc:
        override = getattr(node, '_parameter_overrides', {}).get(name)
        value = override.value if override is not None else None
        if isinstance(exc, InvalidParameterTypeException) or (
                override is not None
                and override.type_ != Parameter.Type.from_parameter_value(default)):
            got = _TYPE_NAMES.get(override.type_, 'another type') if override is not None \
                else 'another type'
            want = _TYPE_NAMES.get(Parameter.Type.from_parameter_value(default), 'its type')
            raise ParameterError(_one_line(
                f'parameter {name}: {_short(value)} is {got}, expected {want}')) from None
        if lo is not None or hi is not None:
            raise ParameterError(_one_line(
                f'parameter {name}: {_short(value)} is outside the allowed range '
                f'{_range_text(lo, hi, default)}')) from None
        raise ParameterError(_one_line(f'parameter {name}: {_short(value)} is refused: '
                                       f'{exc}')) from None


class ParamGuard:
    """
    Validate parameter changes as a whole and apply the accepted ones.

    Every exception of ``check`` becomes a refusal (``successful=False`` and a one-line
    reason, at most ``MAX_REASON_CHARS``), so no parameter value can kill the node; an
    exception of ``apply`` is logged and never propagates.  ``use_sim_time`` cannot change
    after start-up: the node's clock (its watchdogs, timers and stamps) would switch under it;
    the refusal tells how to set it at start.  rclpy's own ``use_sim_time`` callback (the
    TimeSource's, which switches the clock as a side effect) was registered when the node was
    made, and rclpy calls on-set callbacks newest first and stops at the first refusal, so on
    a refused change the clock stays as it is.

    Parameters
    ----------
    node : Node
        The node whose parameters are guarded.
    check : callable, optional
        ``check(values: dict) -> None`` gets every declared parameter's value with the
        proposed changes merged in and raises (``ValueError`` with a message that becomes the
        refusal reason) if the combination is not acceptable.
    apply : callable, optional
        ``apply(values: dict, changed: set)`` puts an accepted change in force (called after
        the parameters are set).

    """

    def __init__(self, node: Node, check: Optional[Callable] = None,
                 apply: Optional[Callable] = None):
        """Register the callbacks (create it after the node's last ``declare``)."""
        # rclpy's logger finds its caller with inspect.getframeinfo(), whose first call maps
        # every loaded module to its file (0.2 s with ~1000 modules loaded): do it now, at
        # start-up, not in the first refusal (or any first log line) on the control thread
        inspect.getframeinfo(inspect.currentframe())
        self._node = node
        self._check = check
        self._apply = apply
        self._last_log = -math.inf
        self._unlogged = 0
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_post_set)

    def values(self) -> Dict[str, object]:
        """Return every parameter's current value."""
        return {name: p.value for name, p in self._node._parameters.items()}

    def _refuse(self, params, why: str) -> SetParametersResult:
        names = ', '.join(p.name for p in params)
        reason = _one_line(f'refused {names}: {why}')
        # rclpy's logger costs about 0.6 ms a call (it inspects the caller's frame, even for a
        # throttled line): log at most one refusal per REFUSAL_LOG_PERIOD_S, with a count
        now = time.monotonic()
        if now - self._last_log >= REFUSAL_LOG_PERIOD_S:
            more = f' ({self._unlogged} more refused since the last line)' \
                if self._unlogged else ''
            self._node.get_logger().warning(reason + more)
            self._last_log, self._unlogged = now, 0
        else:
            self._unlogged += 1
        return SetParametersResult(successful=False, reason=reason)

    def _on_set(self, params) -> SetParametersResult:
        try:
            values = self.values()
            for p in params:
                if p.name == USE_SIM_TIME and p.value != values.get(USE_SIM_TIME):
                    return self._refuse(params, USE_SIM_TIME_REASON)
                values[p.name] = p.value
            if self._check is not None:
                self._check(values)
        except ValueError as exc:
            return self._refuse(params, str(exc))
        except Exception as exc:   # noqa: B902 - no parameter value may kill the node
            return self._refuse(params, f'{type(exc).__name__}: {exc}')
        return SetParametersResult(successful=True)

    def _on_post_set(self, params):
        if self._apply is None:
            return
        try:
            self._apply(self.values(), {p.name for p in params})
        except Exception as exc:   # noqa: B902 - the value is set; log, never propagate
            self._node.get_logger().error(_one_line(
                f'applying {", ".join(p.name for p in params)} failed: '
                f'{type(exc).__name__}: {exc}'))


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


CALLBACK_ERROR_LOG_PERIOD_S = 1.0
"""The exception barrier logs at most one line per callback per this period, in s (steady)."""


class CallbackBarrier:
    """
    A node's exception barrier: what one of its callbacks raises is caught, and the node lives.

    Each exception is counted under the callback's name (``on joint_states``, ``timer
    tick``: names from the code, never from a message, so the table stays small), logged
    (ERROR, one line naming the callback and the exception) at most once per
    :data:`CALLBACK_ERROR_LOG_PERIOD_S` per callback, and shown on the node's ``/diagnostics``
    (:class:`Diagnostics` adds ``callback_errors`` and ``last_callback_error``).  The package's
    subscriptions (:func:`subscribe`) and guarded timers (:func:`guarded_timer`) run behind it;
    the spin loops (:func:`spin_nodes`, the composed layout's) catch what leaves any other
    callback through the executor and count it here too.  One per node (:func:`barrier_of`).

    Parameters
    ----------
    node : Node
        For the logger.

    """

    def __init__(self, node: Node):
        """Start with nothing caught."""
        self._node = node
        self._logged: Dict[str, float] = {}
        self.counts: Dict[str, int] = {}
        """Exceptions caught per callback."""
        self.last = ''
        """``'<callback>: <exception>'`` of the last one ('' while none was)."""
        self.on_error: Optional[Callable[[str, BaseException], None]] = None
        """
        Called with ``(what, exc)`` after each exception caught (its own exceptions are
        dropped): a safety node goes to its safe state there (the supervisor trips, the
        hardware bridge commands the device safe), since a callback that failed half-way may
        have left its state inconsistent.
        """

    def caught(self, what: str, exc: BaseException) -> None:
        """
        Record one exception ``exc`` that callback ``what`` raised (count, throttled log).

        Parameters
        ----------
        what : str
            The callback, as the log line names it.
        exc : BaseException
            What it raised.

        """
        n = self.counts.get(what, 0) + 1
        self.counts[what] = n
        text = _one_line(f'{type(exc).__name__}: {exc}', 200)
        self.last = _one_line(f'{what}: {text}')
        now = time.monotonic()
        last = self._logged.get(what)
        if last is None or now - last >= CALLBACK_ERROR_LOG_PERIOD_S:
            self._logged[what] = now
            try:
                self._node.get_logger().error(_one_line(
                    f'callback {what} raised {text}; caught, the node goes on ({n} so far)'))
            except Exception:   # noqa: B902 - a logger on a dead context: counted anyway
                pass
        if self.on_error is not None:
            try:
                self.on_error(what, exc)
            except Exception:   # noqa: B902 - the hook must not take the barrier down
                pass

    def guard(self, what: str, fn: Callable) -> Callable:
        """
        Return ``fn`` behind the barrier: it returns None where ``fn`` raised.

        Parameters
        ----------
        what : str
            The callback's name for the count and the log line.
        fn : callable
            The callback.

        """
        def call(*args, **kwargs):
            try:
                return fn(*args, **kwargs)
            except Exception as exc:   # noqa: B902 - the barrier: no callback kills the node
                self.caught(what, exc)
                return None
        return call

    @property
    def total(self) -> int:
        """Return the number of exceptions caught."""
        return sum(self.counts.values())


def barrier_of(node: Node) -> CallbackBarrier:
    """Return the :class:`CallbackBarrier` of ``node`` (made on the first call)."""
    barrier = getattr(node, '_hasel_barrier', None)
    if barrier is None:
        barrier = node._hasel_barrier = CallbackBarrier(node)
    return barrier


def guarded_timer(node: Node, period_s: float, callback: Callable, what: str = '',
                  clock=None):
    """
    Create a timer of ``node`` whose ``callback`` runs behind the node's exception barrier.

    Parameters
    ----------
    node : Node
        The node.
    period_s : float
        Period in s.
    callback : callable
        ``callback()``.
    what : str, optional
        Its name for the count and the log line (default ``timer <callback name>``).
    clock : rclpy.clock.Clock, optional
        The timer's clock (default the node's).

    """
    what = what or f'timer {getattr(callback, "__name__", "callback")}'
    return node.create_timer(period_s, barrier_of(node).guard(what, callback), clock=clock)


def survive(nodes, exc: BaseException) -> None:
    """
    Count and log an exception that left a callback of one of ``nodes`` through the executor.

    The spin loops' barrier, for callbacks the package does not wrap: the node whose method
    raised (found in the traceback, else the first of ``nodes``) counts it under the method's
    name in its :class:`CallbackBarrier`.
    """
    nodes = list(nodes)
    owner, what = (nodes[0] if nodes else None), 'a callback'
    tb = exc.__traceback__
    while tb is not None:
        this = tb.tb_frame.f_locals.get('self')
        if any(this is n for n in nodes):
            owner, what = this, tb.tb_frame.f_code.co_name
        tb = tb.tb_next
    if owner is not None:
        barrier_of(owner).caught(what, exc)


def subscribe(node: Node, topic: str, decode: Callable, callback: Callable,
              reject: 'RejectCounter', qos: QoSProfile = CONTROL_QOS, msg_type=None):
    """
    Subscribe a control-path topic through its decoder; bad messages are ignored and counted.

    A message whose ``header.stamp`` is not a ROS time (:func:`decode_stamp`: ``sec < 0``,
    ``nanosec >= 1e9``) is refused like one its decoder refuses.  ``callback`` runs behind the
    node's exception barrier (:class:`CallbackBarrier`): what it raises is counted, logged at
    most once a second and the node goes on.

    Parameters
    ----------
    node : Node
        The subscribing node.
    topic : str
        Topic name (relative names resolve in the node's namespace).
    decode : callable
        ``decode(msg)`` returns the values (one of the ``decode_*`` functions of
        :mod:`hasel_ssm_ros.interfaces`, bound to the joint name) or raises ``BadMessage``.
    callback : callable
        ``callback(values, stamp)`` with the decoded values and the message's
        ``header.stamp``.
    reject : RejectCounter
        Counts and logs the messages ``decode`` refused, with its reason.
    qos : QoSProfile, optional
        Default: the control-path QoS.
    msg_type : type, optional
        The topic's message type; default :func:`message_class` of ``topic`` (by its last
        name component: ``joint_states`` ``sensor_msgs/JointState``, the others their
        ``hasel_ssm_interfaces`` message).

    """
    guarded = barrier_of(node).guard(f'on {topic}', callback)

    def on_message(msg):
        try:
            decode_stamp(msg.header.stamp)      # a negative or absurd stamp is bad input
            values = decode(msg)
        except BadMessage as exc:
            reject(topic, str(exc))
            return
        except Exception as exc:   # noqa: B902 - a decoder's slip must not kill the node
            barrier_of(node).caught(f'decoding {topic}', exc)
            return
        guarded(values, msg.header.stamp)

    bus = fused.bus_of(node)
    if bus is not None:                 # the fused layout: in process if published here
        return bus.subscribe(node, topic, msg_type or message_class(topic), on_message, qos)
    return node.create_subscription(msg_type or message_class(topic), topic, on_message, qos)


def unsubscribe(node: Node, subscription) -> None:
    """Destroy a subscription made by :func:`subscribe` (DDS or fused)."""
    if isinstance(subscription, fused.LocalSubscription):
        subscription.destroy()
    else:
        node.destroy_subscription(subscription)


def control_publisher(node: Node, msg_type: type, topic: str,
                      qos: QoSProfile = CONTROL_PUBLISHER_QOS):
    """
    Create the publisher of a control-path topic.

    In the ``fused`` layout (:mod:`hasel_ssm_ros.nodes.fused`) it also delivers to the
    process's own subscriptions of the topic by a direct call, and to DDS only while somebody
    else listens; otherwise it is the node's plain rclpy publisher.

    Parameters
    ----------
    node : Node
        The publishing node.
    msg_type : type
        The topic's message class.
    topic : str
        Topic name (relative names resolve in the node's namespace).
    qos : QoSProfile, optional
        Default: the control-path publisher QoS.

    """
    pub = node.create_publisher(msg_type, topic, qos)
    bus = fused.bus_of(node)
    return pub if bus is None else bus.publisher(pub)


TOPIC_DIAGNOSTICS = '/diagnostics'
"""Where every node's ``diagnostic_msgs/DiagnosticArray`` goes (the ROS convention)."""

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR


class Diagnostics:
    """
    Publish one status of a node on ``/diagnostics``.

    The status is named ``<fully qualified node name>: <what>``, so a monitor (and the tests)
    tells the nodes and their concerns apart; the header stamp is the node clock's.

    Parameters
    ----------
    node : Node
        The publishing node.
    what : str
        The concern (``safety``, ``device``, ``model``).
    hardware_id : str
        The joint (or device) the status is about.

    """

    def __init__(self, node: Node, what: str, hardware_id: str):
        """Create the ``/diagnostics`` publisher (depth 10)."""
        self._node = node
        self.name = f'{node.get_fully_qualified_name()}: {what}'
        self.hardware_id = hardware_id
        self.pub = node.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, 10)

    def publish(self, level: int, message: str, values=()):
        """
        Publish one status.

        Parameters
        ----------
        level : int
            ``DiagnosticStatus.OK``, ``WARN`` or ``ERROR``.
        message : str
            What holds (one line).
        values : iterable of (str, object), optional
            Key/value pairs (values are sent as ``str``); ``callback_errors`` (the count of
            the node's :class:`CallbackBarrier`) and, once one was caught,
            ``last_callback_error`` follow them.

        """
        values = list(values)
        barrier = barrier_of(self._node)
        values.append(('callback_errors', barrier.total))
        if barrier.last:
            values.append(('last_callback_error', barrier.last))
        status = DiagnosticStatus(level=level, name=self.name, hardware_id=self.hardware_id,
                                  message=message,
                                  values=[KeyValue(key=str(k), value=str(v)) for k, v in values])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self.pub.publish(msg)


def publishers_of(node: Node, topic: str) -> list:
    """
    Return the fully qualified names of the nodes publishing on ``topic`` (graph API).

    Parameters
    ----------
    node : Node
        Whose graph view to ask.
    topic : str
        Topic name (relative names resolve in the node's namespace).

    """
    infos = node.get_publishers_info_by_topic(node.resolve_topic_name(topic))
    # an endpoint discovered before its node's name is: rmw says _NODE_NAME_UNKNOWN_
    return sorted('(a node not yet named)' if i.node_name == '_NODE_NAME_UNKNOWN_' else
                  f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in infos)


def muscle_command(stamp, names, command, gains=(0.0, 0.0)) -> MuscleCommand:
    """
    Build a ``hasel_ssm_interfaces/MuscleCommand`` (``muscle_request`` / ``muscle_command``).

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
        Header stamp (the joint-state sample that caused this command).
    names : tuple of str
        ``muscle_names(joint_name, muscles)``.
    command : sequence
        ``(V_right_V, V_left_V, clutch_right, clutch_left)``.
    gains : (float, float), optional
        Ramp gains of the clutch scheduler.

    """
    msg = MuscleCommand(**encode_muscles(names, command, gains))
    msg.header.stamp = stamp
    return msg


def subscribe_muscles(node: Node, topic: str, names: tuple, callback: Callable,
                      reject: 'RejectCounter', strict: bool = True):
    """Subscribe a muscle topic (``MuscleCommand``) through :func:`decode_muscles`."""
    return subscribe(node, topic, lambda m: decode_muscles(m, names, strict=strict), callback,
                     reject, msg_type=MuscleCommand)


def message_class(topic: str) -> type:
    """Return the rclpy message class of a control-path topic (:func:`topic_type`)."""
    return _MESSAGE_CLASSES.get(topic_type(topic), JointState)


_MESSAGE_CLASSES = {MUSCLE_COMMAND_TYPE: MuscleCommand, JOINT_REFERENCE_TYPE: JointReference,
                    FEEDFORWARD_STATE_TYPE: FeedforwardState,
                    FEEDBACK_STATE_TYPE: FeedbackState, EXCITATION_TYPE: Excitation}


def _stamped(msg, stamp):
    msg.header.stamp = stamp
    return msg


def joint_reference(stamp, joint_name: str, output_unit: str, theta_d: float,
                    theta_d_dot: float = 0.0) -> JointReference:
    """
    Build a ``hasel_ssm_interfaces/JointReference`` (the ``reference`` topic).

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
        Header stamp (the reference's own sample time).
    joint_name, output_unit, theta_d, theta_d_dot
        As :func:`hasel_ssm_ros.interfaces.encode_reference` (``theta_d_dot`` 0: a set point).

    """
    return _stamped(JointReference(**encode_reference(joint_name, output_unit, theta_d,
                                                      theta_d_dot)), stamp)


def feedback_state(stamp, joint_name: str, output_unit: str, theta_filtered: float,
                   error: float, v_fb_V: float) -> FeedbackState:
    """
    Build a ``hasel_ssm_interfaces/FeedbackState`` (the ``feedback`` topic).

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
        Header stamp (the joint-state sample that caused it).
    joint_name, output_unit, theta_filtered, error, v_fb_V
        As :func:`hasel_ssm_ros.interfaces.encode_feedback`.

    """
    return _stamped(FeedbackState(**encode_feedback(joint_name, output_unit, theta_filtered,
                                                    error, v_fb_V)), stamp)


def excitation(stamp, joint_name: str, u_V: float) -> Excitation:
    """
    Build a ``hasel_ssm_interfaces/Excitation`` (the ``excitation`` topic).

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
        Header stamp (the joint-state sample that caused it).
    joint_name, u_V
        As :func:`hasel_ssm_ros.interfaces.encode_excitation`.

    """
    return _stamped(Excitation(**encode_excitation(joint_name, u_V)), stamp)


def feedforward_state(stamp, joint_name: str, output_unit: str, theta_d: float,
                      theta_d_dot: float, v_ff_V: float, model_type: str) -> FeedforwardState:
    """
    Build a ``hasel_ssm_interfaces/FeedforwardState`` (the ``feedforward`` topic).

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
        Header stamp (the joint-state sample that caused it).
    joint_name, output_unit, theta_d, theta_d_dot, v_ff_V, model_type
        As :func:`hasel_ssm_ros.interfaces.encode_feedforward`.

    """
    msg = FeedforwardState(**encode_feedforward(joint_name, output_unit, theta_d, theta_d_dot,
                                                v_ff_V, model_type))
    msg.header.stamp = stamp
    return msg


def subscribe_feedforward(node: Node, joint_name: str, output_unit: Optional[str],
                          callback: Callable, reject: 'RejectCounter'):
    """Subscribe ``feedforward`` (``FeedforwardState``) through :func:`decode_feedforward`."""
    return subscribe(node, TOPIC_FEEDFORWARD,
                     lambda m: decode_feedforward(m, joint_name, output_unit), callback,
                     reject, msg_type=FeedforwardState)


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
    msg = JointState(**joint_state_fields(names, position, velocity, effort))
    msg.header.stamp = stamp
    return msg


class RejectCounter:
    """
    Count ignored messages per reason and log each reason at most once per period.

    Cheap on the control path: the throttle is checked here before the logger is called
    (an rclpy log call costs about 0.6 ms even when it throttles), and at most ``max_reasons``
    reasons are kept apart (a message's fields are in its reason; a rogue publisher must not
    grow the table): later ones are counted under ``'<topic>: other reasons'``.

    Parameters
    ----------
    node : Node
        For the logger.
    period_s : float, optional
        Minimum time in s between two log lines of the same reason (steady clock).
    max_reasons : int, optional
        Distinct reasons counted apart.

    """

    def __init__(self, node: Node, period_s: float = 5.0, max_reasons: int = 32):
        """Start with no rejections."""
        self._node = node
        self._period_s = period_s
        self._max = max_reasons
        self._logged: Dict[str, float] = {}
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
        if key not in self.counts and len(self.counts) >= self._max:
            key = f'{topic}: other reasons'
        n = self.counts.get(key, 0) + 1
        self.counts[key] = n
        now = time.monotonic()
        last = self._logged.get(key)
        if last is None or now - last >= self._period_s:
            self._logged[key] = now
            self._node.get_logger().warning(f'ignored a message on {topic} ({reason}); '
                                            f'{n} so far')

    @property
    def total(self) -> int:
        """Return the number of ignored messages."""
        return sum(self.counts.values())


def spin_nodes(nodes, executor=None, stop: Optional[Callable[[], bool]] = None,
               timeout_s: float = 0.1):
    """
    Spin nodes until shutdown (SIGINT / SIGTERM) or until ``stop()`` returns True.

    ``spin_once`` is looped instead of ``spin()``: the EventsExecutor of these rclpy wheels
    can hang in ``spin()``.  An exception a callback lets through the executor is caught
    (:func:`survive`: counted in the node's :class:`CallbackBarrier`, logged once a second)
    and the spin goes on.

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
        while executor.context.ok() and not (stop is not None and stop()):
            try:
                executor.spin_once(timeout_sec=timeout_s)
            except (KeyboardInterrupt, ExternalShutdownException):
                raise
            except Exception as exc:   # noqa: B902 - the barrier: no callback ends the spin
                survive(nodes, exc)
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
    if EventsExecutor is None:  # pragma: no cover - older rclpy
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


def init_or_explain(prog: str, args=None, **kwargs) -> bool:
    """
    Call ``rclpy.init``; on a malformed command line print one line to stderr, return False.

    Parameters
    ----------
    prog : str
        Program name for the message.
    args : list of str, optional
        Command-line arguments.
    **kwargs
        Passed to ``rclpy.init``.

    """
    # rcl logs its own "Failed to parse global arguments" line on the process's stderr (fd 2)
    # before it raises; hold fd 2 while it parses and pass on what it wrote only on success
    with tempfile.TemporaryFile() as held:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(held.fileno(), 2)
        try:
            rclpy.init(args=args, **kwargs)
            error = None
        except RuntimeError as exc:        # rclpy's RCLError: rcl refused the arguments
            error = exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        if error is None:
            held.seek(0)
            text = held.read()
            if text:
                sys.stderr.write(text.decode(errors='replace'))
            return True
    detail = str(error).split(', at ')[0]          # drop rcl's source locations
    print(_one_line(f'{prog}: bad command line: {detail}'), file=sys.stderr)
    rclpy.try_shutdown()
    return False


TEARDOWN_TIMEOUT_S = 10.0
"""How long a refused start's teardown (the node, rclpy, the middleware) may take, in s."""


def _exit_if_teardown_hangs(prog: str, status: int, timeout_s: float = TEARDOWN_TIMEOUT_S,
                            after: str = 'the refusal'):
    """
    Exit with ``status`` if this process has not ended ``timeout_s`` s from now.

    Armed once a start is refused (``after`` 'the refusal': it is already printed) or a stop
    signal came (``after`` 'the stop signal': the safe state is on its way, and a second
    signal does not interrupt the teardown): a teardown that hangs in the middleware (seen
    once in a CI run: a refused ``feedforward`` still running 120 s later) must not keep the
    process alive.  On expiry it prints a line naming where the main thread was, then
    ``os._exit(status)``.
    """
    main = threading.main_thread().ident

    def expire():
        frame = sys._current_frames().get(main)
        where = ' < '.join(f'{os.path.basename(f.filename)}:{f.lineno} {f.name}' for f in
                           reversed(traceback.extract_stack(frame)[-4:])) if frame else \
            'after the interpreter'
        print(_one_line(f'{prog}: the teardown after {after} did not end in '
                        f'{timeout_s:g} s (at {where}): exiting'), file=sys.stderr, flush=True)
        os._exit(status)

    timer = threading.Timer(timeout_s, expire)
    timer.daemon = True
    timer.start()
    return timer


SHUTDOWN_FLUSH_S = 1.0
"""
How long in s a stopping node waits, at most, for the subscribers of its publishers to
acknowledge what it published last (the safe state of its shutdown transition), before its
participant goes away.
"""


def flush_publishers(node: Node, timeout_s: float = SHUTDOWN_FLUSH_S) -> bool:
    """
    Wait until every reliable subscriber acknowledged what ``node`` published, or ``timeout_s``.

    Returns True if all did.  Best effort: a subscriber that has gone costs the wait.

    Parameters
    ----------
    node : Node
        The node about to be destroyed.
    timeout_s : float, optional
        The whole wait in s, over all its publishers.

    """
    from rclpy.duration import Duration   # lazy: only a stopping node needs it
    deadline = time.monotonic() + timeout_s
    done = True
    for pub in list(node.publishers):
        left = deadline - time.monotonic()
        if left <= 0.0:
            return False
        try:
            done = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and done
        except Exception:   # noqa: B902 - a publisher already gone: nothing to wait for
            pass
    return done


def stop_node(node: Node, flush_s: float = SHUTDOWN_FLUSH_S) -> None:
    """
    Stop ``node`` cleanly: its lifecycle shutdown, the acknowledgements, then destroy it.

    A managed node (:class:`~hasel_ssm_ros.nodes.lifecycle.ManagedNode`) first runs its
    *shutdown* transition (:meth:`~hasel_ssm_ros.nodes.lifecycle.ManagedNode.shut_down`:
    the supervisor publishes the safe state, the bridge commands the device safe and closes
    the link), then :func:`flush_publishers` waits up to ``flush_s`` for the subscribers.

    Parameters
    ----------
    node : Node
        The node (its context still alive for the transition to publish).
    flush_s : float, optional
        Longest wait in s for the acknowledgements.

    """
    shut_down = getattr(node, 'shut_down', None)
    if shut_down is not None:
        shut_down()
        flush_publishers(node, flush_s)
    node.destroy_node()


def run(node_class, args=None) -> int:
    """
    Run one node as a program: ``main()`` of every console script.

    SIGINT and SIGTERM stop the spin loop; a managed node then goes through its *shutdown*
    transition while the context lives (the safety supervisor publishes the safe state, the
    hardware bridge commands the device safe and closes the link) and waits up to
    :data:`SHUTDOWN_FLUSH_S` for its subscribers to acknowledge it (:func:`stop_node`); the
    node is then destroyed and rclpy shut down outside any callback (so no callback publishes
    on a dead context), exit status 0.  The handlers are installed before rclpy starts, so a
    signal at any moment ends the same way (before the node exists: it is not made); a second
    signal during the teardown changes nothing, and a teardown that hangs ends the process
    with status 1 :data:`TEARDOWN_TIMEOUT_S` after the signal.  A callback's exception is
    caught (:class:`CallbackBarrier`), so the node lives.  A node that refuses its start-up
    parameters (``ValueError``, including the :class:`ParameterError` of :func:`declare` for a
    wrong type or a value out of range) or a malformed ``--ros-args`` line prints one line on
    stderr (no traceback), status 2; should the teardown after a refusal hang, a second line
    says where and the process exits with status 2 :data:`TEARDOWN_TIMEOUT_S` later.

    Parameters
    ----------
    node_class : type
        A Node subclass taking no positional arguments.
    args : list of str, optional
        Command-line arguments (``--ros-args ...``).

    """
    prog = node_class.__name__
    stop = programs.catch()       # already catching when run as a program (before the imports)
    if not init_or_explain(prog, args,
                           signal_handler_options=rclpy.signals.SignalHandlerOptions.NO):
        return 2
    node = None
    try:
        if not stop:
            node = node_class()
            spin_nodes([node], stop=lambda: bool(stop), timeout_s=0.05)
    except (ValueError, ParameterException) as exc:
        print(_one_line(f'{prog}: {exc}'), file=sys.stderr, flush=True)
        _exit_if_teardown_hangs(prog, 2)
        return 2
    finally:
        if stop:
            _exit_if_teardown_hangs(prog, 1, after='the stop signal')
        if node is not None:
            stop_node(node)
        rclpy.try_shutdown()
        stop.clear()              # this run took them: a later run() in the process starts anew
    return 0


__all__ = ['CONTROL_PUBLISHER_QOS', 'CONTROL_QOS', 'control_qos', 'declare', 'Diagnostics',
           'ERROR', 'init_or_explain', 'OK', 'TOPIC_DIAGNOSTICS', 'WARN',
           'joint_state', 'make_executor', 'Parameter', 'ParameterError', 'ParamGuard',
           'publishers_of', 'RejectCounter', 'remember_by_stamp', 'run', 'spin_nodes',
           'subscribe', 'TEARDOWN_TIMEOUT_S', 'USE_SIM_TIME', 'CallbackBarrier', 'barrier_of',
           'guarded_timer', 'survive', 'flush_publishers', 'stop_node', 'SHUTDOWN_FLUSH_S']
