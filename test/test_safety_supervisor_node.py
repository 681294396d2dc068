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

"""The safety_supervisor node: watchdog trip, /diagnostics, latch and reset over rclpy."""

import gc
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hasel_ssm_interfaces.msg import MuscleCommand
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.nodes.common import (CONTROL_QOS, control_qos, joint_state, make_executor,
                                        muscle_command)
from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState


class _Bench(Node):
    """Play the plant and the controller; record what the supervisor sends."""

    def __init__(self, context):
        super().__init__('bench', context=context)
        self.js = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
        self.req = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST, CONTROL_QOS)
        self.cmds, self.diag = [], []
        self.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND,
                                 lambda m: self.cmds.append((time.monotonic(), m)),
                                 control_qos(1000))      # it must see every command
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.diag.append(m), 10)
        self.names = list(itf.side_names('elbow'))
        self.last_stamp = None

    def sample(self, theta=0.1, volts=3000.0):
        stamp = self.last_stamp = self.get_clock().now().to_msg()
        self.js.publish(joint_state(stamp, ['elbow'], [theta]))
        self.req.publish(muscle_command(stamp, self.names, (volts, 0.0, 1.0, 0.0),
                                        (1.0, 0.0)))


@pytest.fixture(autouse=True)
def _heap_frozen():
    """
    Collect and freeze the heap for the test, so the collector has little to scan in it.

    These one-process loops run 0.1 s watchdogs; in three fresh-clone runs of the whole suite
    (never when this file ran alone) a test saw a 100-120 ms stall, which a full collection
    of the suite's large heap is suspected of.
    """
    gc.collect()
    gc.freeze()
    yield
    gc.unfreeze()


@pytest.fixture()
def rig(fresh_domain):
    """
    Return (executor, supervisor, bench) on an isolated domain.

    The watchdog timeouts are 0.1 s: the tests here check what a trip does, not how fast
    (the bound is asserted in the fault-injection tests). A 20 ms timeout made these tests
    trip or refuse a reset on scheduling gaps of a loaded 2-core machine (seen in CI).
    """
    timeout_s = 0.1
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    sup = SafetySupervisor(context=context, parameter_overrides=[
        Parameter('joint_state_timeout_s', value=timeout_s),
        Parameter('command_timeout_s', value=timeout_s),
        Parameter('voltage_step_max_v', value=1e4)])
    bench = _Bench(context)
    ex = make_executor(context)
    ex.add_node(sup)
    ex.add_node(bench)
    yield ex, sup, bench
    for n in (sup, bench):
        ex.remove_node(n)
        n.destroy_node()
    rclpy.try_shutdown(context=context)


def _spin(ex, seconds, each=None):
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        if each is not None:
            each()
        ex.spin_once(timeout_sec=0.001)


def _drain(ex, bench, timeout_s=10.0):
    """
    Spin without publishing until the bench has the answer to its last sample.

    The bench keeps 1000 commands and gets each in order, one executor event at a time,
    while every loop of ``_spin`` publishes two messages: it can lag the supervisor by
    hundreds of commands (all of them safe answers before a reset, in one failed run).  The
    supervisor answers each request it takes with a command of the same stamp.
    """
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end and not any(m.header.stamp == bench.last_stamp
                                               for _, m in bench.cmds[-5:]):
        ex.spin_once(timeout_sec=0.001)


def test_silence_trips_to_the_safe_state_reports_it_and_latches(rig):
    ex, sup, bench = rig
    _spin(ex, 0.5, bench.sample)
    assert sup.sup.state == 'RUNNING'
    assert any(m.voltage_v[0] > 0.0 for _, m in bench.cmds)          # commands passed
    t_stop = time.monotonic()
    _spin(ex, 0.5)                                                   # the controller dies
    assert sup.sup.state == 'TRIPPED' and 'stale' in sup.sup.trip_reason
    safe = [(t, m) for t, m in bench.cmds if t > t_stop and m.voltage_v[0] == 0.0
            and not m.clutch_engaged[0]]
    assert safe and safe[0][0] - t_stop < 0.5                       # the safe state went out
    errors = [s for d in bench.diag for s in d.status if s.level == DiagnosticStatus.ERROR]
    assert errors and 'stale' in errors[-1].message                  # and was reported
    _spin(ex, 0.2, bench.sample)                                     # fresh inputs again ...
    assert all(m.voltage_v[0] == 0.0 for t, m in bench.cmds[-20:])   # ... but it stays latched


def test_reset_is_refused_without_fresh_inputs_and_works_with_them(rig):
    ex, sup, bench = rig
    _spin(ex, 0.3, bench.sample)
    _spin(ex, 0.5)
    assert sup.sup.state == 'TRIPPED'
    ok, why = sup.reset()
    assert not ok and 'no fresh joint state' in why
    # fresh inputs whose request still asks for voltage (made before the controller saw the
    # safe state, issue 24 finding 5): refused, naming it
    for _ in range(20):
        _spin(ex, 0.05, bench.sample)
        ok, why = sup.reset()
        if 'no fresh' not in why:
            break
    assert not ok and 'still ask for voltage' in why, why
    # with fresh inputs asking 0 V it works: each try right after the bench's samples reached
    # the node (one fresh-clone run: a stall of the process between the last sample and the
    # call made that sample older than the 0.1 s timeout, and the reset was rightly refused)
    for _ in range(20):
        _spin(ex, 0.05, lambda: bench.sample(volts=0.0))
        ok, why = sup.reset()
        if ok:
            break
    assert ok, why
    n = len(bench.cmds)
    _spin(ex, 0.3, bench.sample)
    assert sup.sup.state == 'RUNNING'
    _drain(ex, bench)
    assert any(m.voltage_v[0] > 0.0 for _, m in bench.cmds[n:])        # commands pass again


def test_an_angle_out_of_bounds_trips_at_once(rig):
    ex, sup, bench = rig
    _spin(ex, 0.2, bench.sample)
    bench.sample(theta=1.4)
    _spin(ex, 0.1)
    assert sup.sup.state == 'TRIPPED' and 'outside' in sup.sup.trip_reason


@pytest.fixture()
def ros(fresh_domain):
    """Return ``make(**params) -> (executor, supervisor, bench)`` on an isolated domain."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    made = []

    def make(**params):
        sup = SafetySupervisor(context=context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        bench = _Bench(context)
        ex = make_executor(context)
        for n in (sup, bench):
            ex.add_node(n)
            made.append((ex, n))
        return ex, sup, bench

    make.context = context
    make.made = made
    yield make
    for ex, n in made:
        ex.remove_node(n)
        n.destroy_node()
    rclpy.try_shutdown(context=context)


def test_a_reset_right_after_the_first_sane_sample_does_not_jump(ros):
    # issue 9 finding 1 on the node: a NaN angle trips; the reset is handled after the next
    # sane sample and before the next tick; the first command after it must rise from the
    # published 0 V by dV_max (20 V), not from the pre-trip voltage (0.5 s timeouts: the
    # reset needs the request of the NaN sample still fresh, and waiting for the trip, the
    # safe state and the sane sample took over 0.1 s once in a full-suite run)
    ex, sup, bench = ros(joint_state_timeout_s=0.5, command_timeout_s=0.5)
    _spin(ex, 0.4, bench.sample)                                    # ramps up to 3 kV
    assert max(m.voltage_v[0] for _, m in bench.cmds) > 1000.0
    bench.sample(theta=float('nan'))
    t_end = time.monotonic() + 2.0
    while sup.sup.state != 'TRIPPED' and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.001)
    assert 'non-finite' in sup.sup.trip_reason, sup.sup.trip_reason
    while bench.cmds[-1][1].voltage_v[0] != 0.0 and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.001)                             # the safe state goes out
    assert bench.cmds[-1][1].voltage_v[0] == 0.0
    bench.sample(volts=0.0)             # the controller has seen the safe state: it asks 0 V
    while not (sup.sup._theta == 0.1 and sup.sup._request_cmd.V_right_V == 0.0) \
            and time.monotonic() < t_end:                           # that sample, no more
        ex.spin_once(timeout_sec=0.001)
    assert sup.reset()[0]
    n = len(bench.cmds)
    _spin(ex, 0.2, bench.sample)
    _drain(ex, bench)
    after = [m.voltage_v[0] for _, m in bench.cmds[n:]]
    assert after and max(after) > 0.0
    rises = [b - a for a, b in zip([0.0] + after, after)]
    assert max(rises) <= 20.0 + 1e-6, f'rose {max(rises):.0f} V in one command: {after[:8]}'


class _SimClock(Node):
    """Publish /clock, and the plant's and the controller's samples stamped with it."""

    def __init__(self, context):
        super().__init__('sim_clock', context=context)
        self.pub = self.create_publisher(Clock, '/clock', 10)
        self.t_ns = 1_000_000_000

    def advance(self, bench, requests=True):
        self.t_ns += 1_000_000
        sec, nsec = itf.ns_to_stamp(self.t_ns)
        stamp = Time(sec=sec, nanosec=nsec)
        self.pub.publish(Clock(clock=stamp))
        bench.js.publish(joint_state(stamp, ['elbow'], [0.1]))
        if requests:
            bench.req.publish(muscle_command(stamp, bench.names, (3000.0, 0.0, 1.0, 0.0),
                                             (1.0, 0.0)))


def test_a_frozen_clock_trips_it_when_a_controller_dies(ros):
    # issue 9 finding 2: with use_sim_time and /clock frozen, a killed controller did not trip
    # it (its timer and watchdogs ran on the frozen node clock)
    ex, sup, bench = ros(use_sim_time=True)
    clock = _SimClock(ros.context)
    ex.add_node(clock)
    ros.made.append((ex, clock))
    _spin(ex, 0.5, lambda: clock.advance(bench))
    assert sup.sup.state == 'RUNNING', sup.sup.trip_reason
    t_freeze = time.monotonic()             # /clock frozen, the controller dead: silence
    while sup.sup.state != 'TRIPPED' and time.monotonic() - t_freeze < 0.5:
        ex.spin_once(timeout_sec=0.001)
    print(f'frozen /clock: tripped {1e3 * (time.monotonic() - t_freeze):.1f} ms after the '
          'last /clock message (clock_timeout_s 50 ms of steady time)')
    assert sup.sup.state == 'TRIPPED' and 'node clock stopped' in sup.sup.trip_reason
    _spin(ex, 0.05)                         # the safe state and its diagnostics go out
    assert bench.cmds[-1][1].voltage_v[0] == 0.0 and not bench.cmds[-1][1].clutch_engaged[0]
    errors = [s for d in bench.diag for s in d.status if s.level == DiagnosticStatus.ERROR]
    assert errors and 'node clock stopped' in errors[-1].message
    ok, why = sup.reset()
    assert not ok and 'not advancing' in why


def test_a_second_publisher_on_muscle_command_trips_it_and_is_named(ros):
    # issue 9 finding 6 (b): a rogue publisher beside the supervisor went unnoticed.  The
    # watchdogs are loose: this checks the graph check, and one fresh-clone run saw a
    # 108 ms gap between two of the bench's samples in the first 0.3 s (a quiet machine)
    ex, sup, bench = ros(joint_state_timeout_s=0.5, command_timeout_s=0.5)
    _spin(ex, 0.3, bench.sample)
    assert sup.sup.state == 'RUNNING', sup.sup.trip_reason
    rogue = Node('rogue', context=ros.context)
    rogue.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, CONTROL_QOS)
    ex.add_node(rogue)
    ros.made.append((ex, rogue))
    t_end = time.monotonic() + 5.0
    while sup.sup.state == 'RUNNING' and time.monotonic() < t_end:
        bench.sample()
        ex.spin_once(timeout_sec=0.001)
    assert sup.sup.state == 'TRIPPED', 'a second publisher went unnoticed'
    assert 'second publisher on muscle_command' in sup.sup.trip_reason
    assert '/rogue' in sup.sup.trip_reason


def test_a_second_publisher_after_another_trip_is_named_on_the_diagnostics(ros):
    # ci30 (two busy loops): a watchdog tripped 4 ms before the rogue's first command, the
    # trip kept that first cause and nothing said the rogue was there.  First out stays the
    # message; the second_publisher value names the rogue as soon as the graph check sees it,
    # not only in the 1 Hz status (stopped here, so that only the check's publish can say it)
    ex, sup, bench = ros(joint_state_timeout_s=0.5, command_timeout_s=0.5)
    _spin(ex, 0.3, bench.sample)
    assert sup.sup.state == 'RUNNING', sup.sup.trip_reason
    t_end = time.monotonic() + 5.0
    while sup.sup.state == 'RUNNING' and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)          # silence: the watchdog trips first
    assert sup.sup.state == 'TRIPPED' and 'stale' in sup.sup.trip_reason, sup.sup.trip_reason
    first = sup.sup.trip_reason
    # the 1 Hz status stops: what names the rogue from here on is the graph check's own publish
    periodic = [t for t in sup.timers if t.timer_period_ns == 1_000_000_000]
    assert len(periodic) == 1
    periodic[0].cancel()
    rogue = Node('rogue', context=ros.context)
    rogue.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, CONTROL_QOS)
    ex.add_node(rogue)
    ros.made.append((ex, rogue))

    def named():
        return [s for d in bench.diag for s in d.status if s.level == DiagnosticStatus.ERROR
                and any(kv.key == 'second_publisher' and '/rogue' in kv.value
                        for kv in s.values)]

    t_end = time.monotonic() + 10.0
    while not named() and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)
    assert named(), 'the diagnostics never named the second publisher'
    assert all(s.message == first for s in named())     # the first cause stays the message
    assert sup.sup.trip_reason == first
    ok, why = sup.reset()
    assert not ok and 'second publisher on muscle_command' in why
    ex.remove_node(rogue)
    rogue.destroy_node()
    ros.made.remove((ex, rogue))

    def cleared():
        last = [s for d in bench.diag for s in d.status
                if any(kv.key == 'second_publisher' for kv in s.values)]
        return last and {kv.key: kv.value for kv in last[-1].values}[
            'second_publisher'] == 'none'

    t_end = time.monotonic() + 10.0
    while not cleared() and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.01)
    assert cleared(), 'the diagnostics still name a second publisher that left'
