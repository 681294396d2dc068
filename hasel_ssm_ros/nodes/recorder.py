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
``recorder``: writes rosbag2 bags of chosen topics, for machines without ``ros2 bag``.

mcap (default) or sqlite3, metadata version 9 as Jazzy's ``ros2 bag record`` writes it.  The
control-path topics (``joint_states`` ``sensor_msgs/JointState``; ``reference``
``hasel_ssm_interfaces/JointReference``, ``feedforward`` ``FeedforwardState``, ``feedback``
``FeedbackState``, ``excitation`` ``Excitation``, ``muscle_request`` and ``muscle_command``
``MuscleCommand``; chosen by the topic's last name component:
:func:`~hasel_ssm_ros.interfaces.topic_type`) are taken as raw CDR and written unchanged,
stamped with their reception time on the bag's clock (below; strictly increasing per topic);
the message count per topic in ``metadata.yaml`` is exactly what was received.

**One clock per bag.**  Without ``use_sim_time`` a message's log time is the middleware's
reception time (the system clock).  With ``use_sim_time`` it is the node's clock at its
reception: the ``/clock`` reading received last before it (the recorder takes ``/clock`` on
its own, with the middleware's reception times, and maps each message's reception onto it),
so log times are spaced as the messages came, not as the recorder took them (every 5 ms), and
are on the clock of the graph's stamps.  Messages that come before the first ``/clock`` are
held (in memory, up to ``HOLD_MAX``) and written once it comes, stamped with its first
reading; when no ``/clock`` has come ``CLOCK_WAIT_S`` (5 s) after the first message, the
whole bag is on the system clock instead (a warning says so), and stays on it.  Either way
the bag's duration is the span of its messages on one clock: the 60 s of a 60 s simulated
record.  With ``controller_state`` (default on) it
also writes one ``hasel_ssm_interfaces/msg/ControllerState`` record (``msg_defs/msg/``)
per ``muscle_command``, joining the messages that carry the same joint-state stamp (the last
2000 stamps of each joined topic are kept, 2 s at 1 kHz; a command waits up to 1 s for them).
A one-muscle ``muscle_command`` (``muscles: single``: name ``[<j>]``, voltage_v ``[V]``) is
recorded as decoded (:func:`~hasel_ssm_ros.interfaces.decode_muscle_arrays`): ``v_right_v``
the muscle's voltage, ``v_left_v`` 0, ``clutch_right`` 1, ``clutch_left`` 0; the ``theta_*``
fields then carry the observable in its unit (the stroke ``s`` in m with ``output_unit: m``).
SIGINT closes the bag cleanly: what the subscriptions still hold is written first (up to
``queue_depth`` per topic), then ``metadata.yaml``; the bag opens and reads to its last
message.

Its subscriptions are reliable, keep last ``queue_depth`` (10000 by default: 10 s at 1 kHz,
shared by all publishers of a topic, so that a request flood does not push out the real
controller's samples).  That alone does not make a stall harmless: a reliable publisher can
only resend what its own history still holds, so the package's control-path publishers keep
1000 samples (``CONTROL_PUBLISHER_QOS``).  The subscriptions are taken every 5 ms by a timer
(they live on a second node, ``<name>_tap``, that no executor spins), not one executor
dispatch per message: that costs a third less CPU at 7 kHz, and the recorder's CPU is what
decides whether it keeps up on a loaded machine (``bench_recorder --load 2 --flood``).  A
tick takes the topics round robin and stops after 4 ms of CPU, so that an executor shared
with other nodes (a composed graph) is never held longer, whatever the backlog.

**A write error never loses the bag.**  On ENOSPC or any other write error
(:class:`~hasel_ssm_ros.io.bags.BagWriteError`) the recorder stops writing and finishes the
bag at once with what it holds (:class:`~hasel_ssm_ros.io.bags.BagWriter` keeps the room its
end needs): the storage file closed as readers expect, ``metadata.yaml`` with the counts of
what is in the file, the loss record with, per topic, ``not_written`` and
``first_not_written_ns`` (log time) of what was received and is not in the bag, and the
error itself (``custom_data`` ``hasel_ssm_ros.write_failure``,
:func:`hasel_ssm_ros.io.bags.read_write_failure`).  The bag then opens and reads to its last
message.  The error is logged once (one line) and reported on ``/diagnostics`` (ERROR, every
second: what is not written since when; OK while recording).  The node never raises it: in
a composed graph the other nodes run on, and the recorder only counts what it no longer
writes.  As its own process (``main``) it then exits with status 3 and the error as its last
line on stderr (``exit_on_write_error``; false keeps the process running, failed, for a
graph of processes that must not end with it).

**Loss accounting.**  Every topic's loss is counted (:mod:`hasel_ssm_ros.io.loss`) from the
middleware's message-lost events and from gaps in the publishers' sequence numbers (exact with
one publisher on a topic, an estimate with several, flagged ``exact: false``).  A loss is
logged as it is seen (a warning, at most every 5 s) and at close (one line per topic that lost
samples, else one line saying nothing was lost); the per-topic record is written into the bag
(``custom_data`` key ``hasel_ssm_ros.loss_record`` of ``metadata.yaml``, read with
:func:`hasel_ssm_ros.io.bags.read_loss_record`).  Not counted: samples published before the
recorder matched the publisher, and samples still in flight at the SIGINT.
"""

from bisect import bisect_right
from collections import deque, OrderedDict
import faulthandler
import signal
import struct
import sys
import time

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.io.bags import (BagError, BagWriteError, BagWriter, controller_state,
                                   parse_feedback_cdr, parse_feedforward_cdr,
                                   parse_joint_state_cdr, parse_muscle_command_cdr,
                                   parse_reference_cdr, seconds_text)
from hasel_ssm_ros.io.loss import (encode_loss_record, LOSS_RECORD_KEY, TopicLoss,
                                   WRITE_FAILURE_KEY)
from hasel_ssm_ros.nodes.common import (control_qos, declare, Diagnostics, ERROR,
                                        message_class, OK, ParamGuard, run)
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import QoSSubscriptionEventType, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

DEFAULT_TOPICS = [itf.TOPIC_JOINT_STATES, itf.TOPIC_REFERENCE, itf.TOPIC_FEEDFORWARD,
                  itf.TOPIC_FEEDBACK, itf.TOPIC_EXCITATION, itf.TOPIC_MUSCLE_REQUEST,
                  itf.TOPIC_MUSCLE_COMMAND]
"""Recorded by default: every control-path topic."""

_JOIN = (itf.TOPIC_JOINT_STATES, itf.TOPIC_FEEDFORWARD, itf.TOPIC_FEEDBACK,
         itf.TOPIC_REFERENCE)
_PARSERS = {itf.TOPIC_JOINT_STATES: parse_joint_state_cdr,
            itf.TOPIC_FEEDFORWARD: parse_feedforward_cdr,
            itf.TOPIC_FEEDBACK: parse_feedback_cdr, itf.TOPIC_REFERENCE: parse_reference_cdr,
            itf.TOPIC_MUSCLE_COMMAND: parse_muscle_command_cdr}
"""The raw-CDR reader of each topic the ControllerState records join."""
JOIN_DEPTH = 2000
"""Stamps kept per joined topic for the ControllerState records (2 s at 1 kHz)."""
JOIN_WAIT_S = 1.0
"""How long a command waits for the samples it answers (its ControllerState record), in s."""
POLL_PERIOD_S = 0.005
"""Period of the steady-clock timer that takes the queued messages, in s."""
TICK_BUDGET_S = 0.004
"""CPU time one tick may take, in s (a composed graph's executor is held no longer)."""
TAKE_BATCH = 20
"""Messages taken from one topic before the next topic's turn (and a look at the budget)."""
COLD_EVENT_TICKS = 200
"""The incompatible QoS and type events are polled every this many ticks (1 s)."""
WARN_PERIOD_S = 5.0
"""At most one loss warning per this period, in s (the count goes on)."""
CLOCK_KEEP = 20000
"""``/clock`` readings kept to map receptions onto the sim clock (20 s at 1 kHz), at least."""
CLOCK_WAIT_S = 5.0
"""With ``use_sim_time``: how long (wall clock, in s) messages wait for the first ``/clock``
before the bag goes on the system clock."""
HOLD_MAX = 100000
"""With ``use_sim_time``: messages held at most while waiting for the first ``/clock``."""
DIAGNOSTICS_TICKS = 200
"""The bag's status goes to ``/diagnostics`` every this many ticks (1 s)."""
WRITE_ERROR_STATUS = 3
"""Exit status of the ``recorder`` process after a write error finished its bag."""


def _noop(_msg):
    """Stand in for a subscription callback the executor never calls (the tap is not spun)."""


def parse_clock_cdr(data) -> int:
    """
    Return the time of a CDR-serialised ``rosgraph_msgs/Clock`` in ns.

    Raises
    ------
    ValueError
        If the data is not one (truncated, not XCDR1).

    """
    if len(data) < 12 or data[0] != 0 or data[1] > 1:
        raise ValueError('not a serialised rosgraph_msgs/Clock')
    sec, nanosec = struct.unpack_from('<iI' if data[1] else '>iI', data, 4)
    return sec * 1_000_000_000 + nanosec


class Recorder(Node):
    """The recorder node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters, open the bag and subscribe."""
        super().__init__('recorder', **kwargs)
        path = declare(self, 'bag', '', 'output bag folder (must not exist)', read_only=True)
        storage = declare(self, 'storage', 'mcap', "'mcap' or 'sqlite3'", read_only=True)
        topics = declare(self, 'topics', list(DEFAULT_TOPICS), 'topics to record (*reference: '
                         'JointReference, *feedforward: FeedforwardState, *feedback: '
                         'FeedbackState, *excitation: Excitation, *muscle_request and '
                         '*muscle_command: MuscleCommand, others: JointState), relative '
                         'names resolve in the namespace', read_only=True)
        self.with_state = declare(self, 'controller_state', True, 'also write one '
                                  'ControllerState record per muscle_command', read_only=True)
        self.mode = declare(self, 'mode', '', 'mode string stored in the ControllerState '
                            'records', read_only=True)
        self.depth = declare(self, 'queue_depth', 10000, 'subscription queue depth (reliable, '
                             'keep last): messages buffered while the recorder lags, 10 s at '
                             '1 kHz', 1, 1000000, read_only=True)
        self.exit_on_write_error = declare(
            self, 'exit_on_write_error', True, 'as its own process, exit (status 3) once a '
            'write error (a full disk) has finished the bag; false: keep running, failed, '
            'reporting on /diagnostics (a composed graph never ends either way)',
            read_only=True)
        ParamGuard(self)                  # every parameter is read-only; use_sim_time too
        if not path:
            raise ValueError('parameter bag (the output folder) is required')
        names = [self.resolve_topic_name(t) for t in topics]
        self.bag = BagWriter(path, storage)
        self.bag.__enter__()
        self.received = {}
        self.loss = {}
        self.undecodable = 0
        self.failure = None
        """None, or the write error (one line) that stopped the recording."""
        self.timeline = None
        """The bag's clock: 'system', 'sim' (the /clock), None while waiting for /clock."""
        self._clock = self.get_clock()
        self._latest = {t: OrderedDict() for t in _JOIN}
        self._last_log = {}
        self._next_warning = 0.0
        self._pending = deque()
        self._closed = False
        self._finished = False
        self._dropped = {}                # after a failure: name -> [count, first log time]
        self._held = []                   # before the first /clock: (topic, name, data, info)
        self._held_since = None
        self._clock_recv = []             # /clock: reception (system clock) and reading, ns
        self._clock_sim = []
        self._diag = Diagnostics(self, 'bag', str(self.bag.path))
        # The subscriptions live on a second node that no executor spins: a timer takes
        # everything queued every POLL_PERIOD_S, instead of one executor dispatch per message
        # (a third of the recorder's CPU at 7 kHz); their events are polled by the same timer.
        self._tap = Node(f'{self.get_name()}_tap', namespace=self.get_namespace(),
                         context=self.context, use_global_arguments=False,
                         enable_rosout=False, start_parameter_services=False)
        qos = control_qos(self.depth)
        taps = []
        for topic, name in zip(topics, names):
            msgtype = itf.topic_type(name)
            cls = message_class(name)
            self.bag.add_topic(name, msgtype)
            self.received[name] = 0
            self._last_log[name] = -1
            loss = self.loss[name] = TopicLoss()
            events = SubscriptionEventCallbacks(
                message_lost=lambda e, n=name: self._on_lost(n, e.total_count_change),
                matched=lambda e, c=loss: c.on_matched(e.current_count,
                                                       e.current_count_change))
            # the events stay on the tap too, polled by the timer (see _poll_events)
            sub = self._tap.create_subscription(cls, name, _noop, qos, raw=True,
                                                event_callbacks=events)
            taps.append((topic, name, sub, cls))
        # muscle_command first: the samples its commands answer are taken after them
        self._subs = sorted(taps, key=lambda x: x[0] != itf.TOPIC_MUSCLE_COMMAND)
        hot = (QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST,
               QoSSubscriptionEventType.RCL_SUBSCRIPTION_MATCHED)
        self._events_all = [h for _, _, sub, _ in self._subs for h in sub.event_handlers]
        self._events = [h for h in self._events_all if h.event_type in hot]
        self._ticks = 0
        self._state_topic = None
        if self.with_state:
            self._state_topic = self.resolve_topic_name(itf.TOPIC_CONTROLLER_STATE)
            self.bag.add_topic(self._state_topic, itf.CONTROLLER_STATE_TYPE)
            self.received[self._state_topic] = 0
        self._clock_sub = None
        if self.get_parameter('use_sim_time').value:
            # the /clock with its reception times (the node's own /clock subscription gives
            # the reading only, when the executor gets to it); best effort matches any clock
            self._clock_sub = self._tap.create_subscription(
                ClockMsg, '/clock', _noop,
                QoSProfile(depth=self.depth, reliability=ReliabilityPolicy.BEST_EFFORT),
                raw=True)
        else:
            self.timeline = 'system'
        self.create_timer(POLL_PERIOD_S, self._tick,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _poll_events(self):
        """
        Take each subscription's events (message lost, matched, incompatible QoS or type).

        Polled every tick rather than dispatched by the executor: the EventsExecutor of these
        rclpy wheels runs an event waitable once per event it is told of, each in a new
        asyncio loop, inside one ``spin_once``, and a full-suite run under two busy loops
        and a request flood once found a recorder inside that dispatch, deaf to SIGINT, after
        300 s (not reproduced since; the cause is not proven).  Polling keeps every event off
        the executor.  A take returns the status and its change since the last take (it
        sets ``_ready_to_take_data`` as a wait set's ``is_ready`` would); a callback runs
        only on a change.  Message lost and matched are taken every tick (3.7 us each), the
        incompatible QoS and type events every ``COLD_EVENT_TICKS`` ticks.
        """
        self._ticks += 1
        handlers = self._events if self._ticks % COLD_EVENT_TICKS else self._events_all
        for handler in handlers:
            handler._ready_to_take_data = True     # what a wait set's is_ready would set
            info = handler.take_data()
            if info is not None and (getattr(info, 'total_count_change', 0)
                                     or getattr(info, 'current_count_change', 0)):
                handler.callback(info)

    def _tick(self):
        """
        Take and write what is queued, report on ``/diagnostics``; never raise (the timer).

        A write error is handled where it happens (:meth:`_on_write_error`); anything else
        that escapes (a defect) ends the recording the same way, so that the executor this
        node shares with others (a composed graph) never sees it.
        """
        try:
            self._take_all()
            if self._ticks % DIAGNOSTICS_TICKS == 0:
                self._report()
        except Exception as exc:  # noqa: B902  (the barrier: the graph must not end here)
            self._stop_recording(f'bag {self.bag.path}: recorder error: '
                                 f'{type(exc).__name__}: {" ".join(str(exc).split())}')

    def _take_clock(self):
        """Take the queued ``/clock`` messages: (reception, reading) pairs, in ns."""
        sub = self._clock_sub
        if sub is None:
            return
        recv, sim = self._clock_recv, self._clock_sim
        handle = sub.handle
        with handle:
            while True:
                taken = handle.take_message(ClockMsg, True)
                if taken is None:
                    break
                data, info = taken
                try:
                    t = parse_clock_cdr(data)
                except ValueError:
                    continue
                if t < 0:
                    continue                     # no log time before the epoch
                r = info.get('received_timestamp') or time.time_ns()
                if recv and r < recv[-1]:
                    r = recv[-1]                 # kept sorted for the search
                recv.append(r)
                sim.append(t)
        if len(recv) > 2 * CLOCK_KEEP:
            del recv[:CLOCK_KEEP]
            del sim[:CLOCK_KEEP]
        if self.timeline is None and recv:
            self.timeline = 'sim'
            self.get_logger().info('the bag is on /clock (use_sim_time): log times are the '
                                   'sim time at reception')

    def _release_held(self, commands):
        """Decide the clock if /clock is late; write the held messages once it is decided."""
        if not self._held:
            return
        if self.timeline is None and (time.monotonic() - self._held_since > CLOCK_WAIT_S
                                      or len(self._held) > HOLD_MAX or self._closed):
            self.timeline = 'system'
            self.get_logger().warning(
                f'use_sim_time is set but no /clock came within {CLOCK_WAIT_S:g} s of the '
                f'first message: the bag is on the system clock (reception times)')
        if self.timeline is None:
            return
        held, self._held = self._held, []
        for topic, name, data, info in held:
            cmd = self._on_raw(topic, name, data, info)
            if cmd is not None:
                commands.append(cmd)

    def _take_all(self, budget_s=TICK_BUDGET_S):
        """
        Take and write the queued messages, round robin in batches, for at most ``budget_s``.

        The budget is the thread's CPU time: an executor this node shares with others (a
        composed graph) is never held for longer, whatever the backlog.  None (the final
        drain at close): everything queued, at most ``queue_depth`` per topic.  Under sim
        time the ``/clock`` is taken before each batch is written, so that every message's
        reception is mapped onto the readings received before it.
        """
        self._poll_events()
        commands = []
        self._take_clock()
        self._release_held(commands)
        stop = None if budget_s is None else time.thread_time() + budget_s
        rounds = -(-self.depth // TAKE_BATCH)
        active = self._subs
        spent = False
        clocked = self._clock_sub is not None
        while active and rounds > 0 and not spent:
            rounds -= 1
            still = []
            for entry in active:
                if spent:
                    break
                topic, name, sub, cls = entry
                handle = sub.handle
                batch = []
                with handle:
                    while len(batch) < TAKE_BATCH:
                        taken = handle.take_message(cls, True)
                        if taken is None:
                            break
                        batch.append(taken)
                if batch and clocked:
                    self._take_clock()
                for data, info in batch:
                    cmd = self._on_raw(topic, name, data, info)
                    if cmd is not None:
                        commands.append(cmd)
                if len(batch) == TAKE_BATCH:
                    still.append(entry)
                spent = stop is not None and time.thread_time() > stop
            active = still
        if self.failure is not None:
            self._pending.clear()
            return
        # after the other topics were taken, the samples a command answers are in, or they
        # come a little later (a repair under load): a command waits up to JOIN_WAIT_S for
        # them, and the records are written in the commands' order
        t = time.monotonic()
        self._pending.extend((t, now, cmd) for now, cmd in commands)
        pending = self._pending
        while pending and self.failure is None:
            t_taken, now, cmd = pending[0]
            if not self._write_state(now, cmd, final=t - t_taken >= JOIN_WAIT_S):
                break
            pending.popleft()

    def _log_time(self, name, info) -> int:
        """
        Return the log time of a message in ns: its reception on the bag's clock.

        The middleware's reception time (system clock), or under sim time the ``/clock``
        reading received last before it (the first reading for a message that came before
        it); never earlier than the previous message's, so that readers that sort by log
        time keep every topic in its received order.
        """
        recv = info.get('received_timestamp') or time.time_ns()
        if self.timeline == 'sim':
            i = bisect_right(self._clock_recv, recv) - 1
            t = self._clock_sim[i if i >= 0 else 0]
        else:
            t = recv
        last = self._last_log[name]
        if t <= last:
            t = last + 1
        self._last_log[name] = t
        return t

    def _on_raw(self, topic, name, data, info):
        """Write one message and account it; return ``(log time, command)`` to join, or None."""
        if self.timeline is None:                       # waiting for the first /clock
            if not self._held:
                self._held_since = time.monotonic()
            self._held.append((topic, name, data, info))
            return None
        now = self._log_time(name, info)
        self.received[name] += 1
        if self.received[name] == 1:                   # as ros2 bag says it subscribed
            self.get_logger().info(f'recording {name}: first message received')
        gap = self.loss[name].on_sample(info.get('publication_sequence_number'))
        if gap:
            self._warn_loss(name, gap, 'a sequence gap')
        if self.failure is not None:
            self._drop(name, now)
            return None
        try:
            self.bag.write_raw(name, now, data)
        except BagWriteError as exc:
            self._on_write_error(exc)
            return None
        if self._state_topic is None or not (topic in _JOIN
                                             or topic == itf.TOPIC_MUSCLE_COMMAND):
            return None
        try:
            msg = _PARSERS[topic](data)
        except ValueError:
            self.undecodable += 1
            return None
        if topic == itf.TOPIC_MUSCLE_COMMAND:
            return now, msg
        store = self._latest[topic]
        store[msg.stamp_ns] = msg
        if len(store) > JOIN_DEPTH:
            store.popitem(last=False)
        return None

    def _drop(self, name, now):
        """Count one message received after writing stopped."""
        entry = self._dropped.setdefault(name, [0, now])
        entry[0] += 1

    def not_written(self) -> dict:
        """
        Return, per topic, what was received and is not in the bag after a write error.

        Topic -> ``(count, first log time in ns or None)``: the messages of the commit the
        error lost, and those received after it (empty while writing works).
        """
        out = {}
        for name, (n, first) in self.bag.unwritten.items():
            out[name] = (n, first)
        for name, (n, first) in self._dropped.items():
            m, f = out.get(name, (0, None))
            out[name] = (m + n, first if f is None else min(f, first))
        return out

    def _on_write_error(self, exc):
        """Stop writing after a write error: log it once, finish the bag, report it."""
        self._stop_recording(str(exc))

    def _stop_recording(self, reason):
        if self.failure is not None:
            return
        self.failure = ' '.join(str(reason).split())
        self.get_logger().error(f'{self.failure}; the bag is finished with what it holds')
        self._pending.clear()
        self._finish()
        self._report()
        self._after_write_error()

    def _after_write_error(self):
        """Act once the bag is finished after a write error (the program ends itself)."""

    def _report(self):
        """Publish the bag's status on /diagnostics (ERROR after a write error)."""
        in_bag = sum(self.bag.counts.values())
        if self.failure is None:
            self._diag.publish(OK, f'recording: {in_bag} messages', (
                ('messages', in_bag), ('clock', self.timeline or 'waiting for /clock')))
            return
        lost = self.not_written()
        first = min((f for _, f in lost.values() if f is not None), default=None)
        values = [('messages', in_bag), ('clock', self.timeline or 'none'),
                  ('not_written', sum(n for n, _ in lost.values()))]
        if first is not None:
            values.append(('first_not_written_s', seconds_text(first)))
        values.extend((f'not_written {name}', n) for name, (n, _) in sorted(lost.items()))
        self._diag.publish(ERROR, f'stopped writing: {self.failure}', values)

    def _on_lost(self, name, count_change):
        self.loss[name].on_message_lost(count_change)
        if count_change > 0:
            self._warn_loss(name, count_change, 'message-lost events')

    def _warn_loss(self, name, n, how):
        # throttled here: rclpy's own throttle inspects the caller's frame on every call
        # (milliseconds), which a starved recorder losing samples cannot afford
        t = time.monotonic()
        if t < self._next_warning:
            return
        self._next_warning = t + WARN_PERIOD_S
        self.get_logger().warning(
            f'lost {n} samples of {name} ({how}); {self.loss[name].lost} lost so far')

    def _write_state(self, now, cmd, final=True) -> bool:
        """
        Write the ControllerState record of one command; return False to try it again later.

        Not final, a command whose joint state (or feedforward / feedback, once that topic
        has been seen) is not in yet is left for a later tick; final, it is written with what
        is there (the joint state is required) or dropped.  The reference is the newest one
        stamped no later than the command's joint-state sample (its own clock's stamp; among
        the last 64, else the newest).
        """
        key = cmd.stamp_ns
        latest = self._latest
        js = latest[itf.TOPIC_JOINT_STATES].get(key)
        ff = latest[itf.TOPIC_FEEDFORWARD].get(key)
        fb = latest[itf.TOPIC_FEEDBACK].get(key)
        if not final and (js is None or (ff is None and latest[itf.TOPIC_FEEDFORWARD])
                          or (fb is None and latest[itf.TOPIC_FEEDBACK])):
            return False
        if js is None or not js.position:
            return True
        try:      # one muscle (one name): the right side, engaged; the left at 0 V, released
            muscles = itf.decode_muscle_arrays(cmd.n_names, cmd.clutch_engaged, cmd.ramp_gain,
                                               cmd.voltage_v, strict=False)
        except itf.BadMessage:
            return True
        ref = None
        for i, (stamp, msg) in enumerate(reversed(latest[itf.TOPIC_REFERENCE].items())):
            if ref is None:
                ref = msg                   # the newest, if none of the last few is older
            if stamp <= key:
                ref = msg
                break
            if i == 64:
                break
        if ff is not None:
            theta_d = ff.theta_d
        elif ref is not None:
            theta_d = ref.position
        else:
            theta_d = float('nan')
        clutches = tuple(int(c) if c in (0.0, 1.0) else -1
                         for c in (muscles.clutch_right, muscles.clutch_left))
        if -1 in clutches:
            return True
        rec = controller_state(
            now, key, theta_d_rad=theta_d, theta_rad=js.position[0],
            theta_filtered_rad=fb.theta_filtered if fb is not None else float('nan'),
            v_ff_v=ff.v_ff_v if ff is not None else 0.0,
            v_fb_v=fb.v_fb_v if fb is not None else 0.0,
            v_right_v=muscles.V_right_V, v_left_v=muscles.V_left_V,
            clutch_right=clutches[0], clutch_left=clutches[1], mode=self.mode)
        self.received[self._state_topic] += 1
        try:
            self.bag.write(self._state_topic, now, rec)
        except BagWriteError as exc:
            self._on_write_error(exc)
        return True

    def loss_records(self) -> dict:
        """
        Return the loss record per recorded topic (see :mod:`hasel_ssm_ros.io.loss`).

        With ``not_written`` and ``first_not_written_ns`` of :meth:`not_written` (0 and None
        while writing works).
        """
        lost = self.not_written()
        out = {}
        for name, loss in self.loss.items():
            rec = loss.record()
            rec['not_written'], rec['first_not_written_ns'] = lost.get(name, (0, None))
            out[name] = rec
        return out

    def _finish(self):
        """Commit what is pending, write the loss record and finish the bag; idempotent."""
        if self._finished:
            return
        self._finished = True
        if self.failure is None:
            try:
                self.bag.flush()
            except BagWriteError as exc:
                self.failure = ' '.join(str(exc).split())
                self.get_logger().error(f'{self.failure}; the bag is finished with what it '
                                        'holds')
        held = self._held
        self._held = []
        for _, name, _, _ in held:        # never released (no clock decided): not written
            self.received[name] += 1
            self._dropped.setdefault(name, [0, None])[0] += 1
        try:
            self.bag.set_custom_data(LOSS_RECORD_KEY, encode_loss_record(self.loss_records()))
            if self.failure is not None:
                self.bag.set_custom_data(WRITE_FAILURE_KEY, self.failure)
            self.bag.close()
        except BagError as exc:
            text = ' '.join(str(exc).split())
            self.failure = self.failure or text
            self.get_logger().error(text)
        if self.bag.finish_note:
            self.get_logger().warning(f'{self.bag.path}: {self.bag.finish_note}')

    def close(self):
        """Write what is still queued, the loss record and metadata.yaml; idempotent."""
        if self._closed:
            return
        self._closed = True
        if self.failure is None:
            try:
                self._take_all(budget_s=None)
            except Exception:  # noqa: B902  (the context is gone: nothing more to take)
                pass
        if self.failure is None:
            try:
                self._release_held([])
            except Exception:  # noqa: B902  (as above)
                pass
            for _, now, cmd in self._pending:
                if self.failure is not None:
                    break
                self._write_state(now, cmd, final=True)
        self._finish()
        records = self.loss_records()
        lost = {n: r for n, r in records.items() if r['lost']}
        log = self.get_logger()
        in_bag = sum(self.bag.counts.values())
        if self.failure is not None:
            gone = self.not_written()
            first = min((f for _, f in gone.values() if f is not None), default=None)
            since = '' if first is None else f' from log time {seconds_text(first)} s'
            log.error(f'closed {self.bag.path} after a write error: {in_bag} messages in the '
                      f'bag, {sum(n for n, _ in gone.values())} received and not '
                      f'written{since} ({self.failure})')
        elif not lost:
            log.info(f'closed {self.bag.path}: {in_bag} messages, no sample lost on '
                     f'{len(records)} topics')
        for name, rec in lost.items():
            log.warning(f'closed {self.bag.path}: LOST {rec["lost"]} samples of {name} '
                        f'({rec["received"]} received; {rec["message_lost"]} message-lost '
                        f'events, {rec["sequence_gaps"]} in sequence gaps'
                        f'{"" if rec["exact"] else ", several publishers: an estimate"})')

    def destroy_node(self):
        """Close the bag, then destroy the node and its tap."""
        self.close()
        self._tap.destroy_node()
        return super().destroy_node()


def main(args=None):
    """
    Run the ``recorder`` node (SIGUSR1 prints every thread's traceback to stderr).

    Returns 0 after SIGINT / SIGTERM, 2 if the start is refused, and
    :data:`WRITE_ERROR_STATUS` (3) after a write error finished the bag (the error is the last
    line on stderr); with ``exit_on_write_error`` (default) the process ends itself then.
    """
    try:
        faulthandler.register(signal.SIGUSR1, file=sys.__stderr__, all_threads=True)
    except (AttributeError, OSError, RuntimeError, ValueError):   # no real stderr: no dump
        pass
    started = []

    class Program(Recorder):
        """The recorder as its own process: a write error ends the process."""

        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            started.append(self)

        def _after_write_error(self):
            if self.exit_on_write_error:
                signal.raise_signal(signal.SIGTERM)      # run()'s handler ends the spin

    Program.__name__ = Program.__qualname__ = 'Recorder'    # run() names refusals by it
    try:
        status = run(Program, args)
    except BagError as exc:
        print(' '.join(f'recorder: {exc}'.split()), file=sys.stderr)
        return 2
    if status == 0 and started and started[0].failure is not None:
        print(' '.join(f'recorder: {started[0].failure}'.split()), file=sys.stderr,
              flush=True)
        return WRITE_ERROR_STATUS
    return status


if __name__ == '__main__':
    raise SystemExit(main())
