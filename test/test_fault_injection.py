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
Fault injection on the ff+fb graph, one OS process per node, on an isolated domain.

The graph: ``joint_sim`` (1 kHz, system time), ``reference`` (a sine), ``feedforward`` (an SM
fitted offline), ``pi_feedback``, ``clutch_scheduler``, ``safety_supervisor`` (its default
50 ms watchdogs) and ``recorder`` (a bag of joint_states, muscle_request, muscle_command).
This process is the fault injector and the probe: it kills or freezes node processes,
publishes bad joint states or floods the request topic, and watches ``muscle_command``, the
plant's command topic.  For each fault it asserts that the command reaches the safe state
(0 V on both muscles, both clutches released) within the bound and stays there until a reset,
and the last test checks that the recorded bag shows the same.

Bounds, in control cycles of the plant (the simulator steps 1 ms per sample, so the samples
it took between the fault and the first safe command are its time, and they slow down with
the rest of a loaded machine).  The target is ``REACT_S`` = 20 cycles after the fault is
detectable: at once for a fault seen on a message (NaN, angle jump), after the 50 ms timeout
for a fault seen as silence (a killed node, stale stamps only); asserted with ``MARGIN_S`` =
30 more cycles for a loaded 2-core machine (measured values are printed with ``-s``).  A
request flood (one process sending as fast as it can, at least 5x the joint rate), which
saturates the two cores, within the timeout plus ``FLOOD_S`` = 150
cycles.  On the wall clock the same bounds hold with
``WALL_MARGIN_S`` of slack (a frozen simulator has no cycles: wall clock only).  Faults seen
on a message are also checked sample by sample: no command answering the faulty sample or a
later one is anything but safe.
"""

import json
import os
import signal
import subprocess
import sys
import threading
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hasel_ssm_interfaces.msg import MuscleCommand, PlantFault
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.bench.control import record_forced
from hasel_ssm_ros.bringup import NODES, NodeSpec
from hasel_ssm_ros.io.bags import (parse_joint_state_cdr, parse_muscle_command_cdr,
                                   read_muscle_commands, require_no_loss)
from hasel_ssm_ros.io.params import write_params_yaml
from hasel_ssm_ros.model.slow_manifold import SlowManifold
from hasel_ssm_ros.nodes.common import CONTROL_QOS, control_qos, joint_state
from hasel_ssm_ros.plant.joint import JointParams
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

DOMAIN = 91
TIMEOUT_S = 0.05          # the safety_supervisor's default watchdog timeouts
REACT_S = 0.02            # the target beyond detection: 20 cycles (the README quotes it)
MARGIN_S = 0.03           # asserted on top of it, for a loaded 2-core machine
HOLD_S = 0.3              # how long the safe state is watched after it was reached
WALL_MARGIN_S = 0.1       # wall-clock slack for a loaded 2-core machine (7 processes here)
FLOOD_S = 0.15            # a flood saturates the machine: its own, wider reaction bound
ROGUE_GAIN = 0.77         # the ramp gain a rogue commander marks its commands with
DISCOVERY_S = 1.0         # a new publisher's samples reach a reader once it has matched it


def _stamp(ns):
    sec, nanosec = itf.ns_to_stamp(ns)
    return Time(sec=sec, nanosec=nanosec)


def _from_sim(joint):
    """
    Tell a simulator sample: stamped just before it was sent, with a finite angle.

    The probe's own injections are stamped 30 ms ahead of their sending, its replays 1 s
    behind.
    """
    sent_ns, stamp_ns, theta = joint
    return 0 <= sent_ns - stamp_ns < 50_000_000 and theta == theta


def _poll(attempt, timeout_s, period_s):
    """
    Call ``attempt()`` every ``period_s`` until it returns other than None; return that.

    Return None if ``timeout_s`` passed first (checked before each call).
    """
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        result = attempt()
        if result is not None:
            return result
        time.sleep(period_s)
    return None


def _is_safe(effort, position):
    return effort[0] == 0.0 and effort[1] == 0.0 and position[0] == 0.0 \
        and position[1] == 0.0


class Probe(Node):
    """
    Watch the plant's command, inject bad messages, reset the supervisor.

    Every time it keeps of a message is the publisher's send time (the middleware's source
    timestamp, on this machine's clock), not when this process got to it: a probe that lags
    on a loaded machine (it receives every sample in order, from the publishers' deep
    history) would otherwise measure its own lag.  The 1 kHz topics are taken in batches
    every 2 ms from subscriptions on a node no executor spins (raw CDR, parsed without
    rclpy), like the recorder's: an executor dispatch per message made the probe the
    slowest process of the graph, seconds behind it on a busy machine.
    """

    def __init__(self, context):
        super().__init__('fault_probe', context=context)
        self.lock = threading.Lock()
        self.cmds = []            # (sent_ns, stamp_ns, safe, (V_R, V_L), (clutch_R, clutch_L))
        self.joints = []          # (sent_ns, stamp_ns, theta)
        self.diag = []            # (stamp_ns, DiagnosticStatus)
        self.trips = []           # header stamps (ns) of ERROR diagnostics: when it tripped
        self.plant_faults = []    # (sent_ns, text) of plant_fault
        self.rogue = []           # sent_ns of the rogue commander's own muscle_command messages
        # deep queues: a probe starved by a loaded machine must not lose what it measures
        deep = control_qos(1000)
        self.tap = Node('fault_probe_tap', context=context, start_parameter_services=False,
                        enable_rosout=False)
        self.taps = [(self.tap.create_subscription(cls, topic, lambda m: None, deep,
                                                   raw=True), cls, parse, handle)
                     for topic, cls, parse, handle in (
                         (itf.TOPIC_MUSCLE_COMMAND, MuscleCommand, parse_muscle_command_cdr,
                          self._on_cmd),
                         (itf.TOPIC_JOINT_STATES, JointState, parse_joint_state_cdr,
                          self._on_joint))]
        self.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.create_subscription(PlantFault, itf.TOPIC_PLANT_FAULT, self._on_plant_fault, deep)
        # (no muscle_request publisher: beside the clutch_scheduler it is a second controller,
        # which trips the supervisor and blocks its reset)
        self.js_pub = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
        self.reset_client = self.create_client(Trigger, '/safety_supervisor/reset')

    def take(self):
        """Take everything the 1 kHz subscriptions hold (call it every few ms)."""
        for sub, cls, parse, handle in self.taps:
            with sub.handle:
                while True:
                    taken = sub.handle.take_message(cls, True)
                    if taken is None:
                        break
                    handle(parse(taken[0]), taken[1]['source_timestamp'])

    def _on_cmd(self, msg, sent):
        with self.lock:
            if len(msg.ramp_gain) == 2 and msg.ramp_gain[0] == ROGUE_GAIN:
                self.rogue.append(sent)           # not the supervisor's output
                return
            clutch = tuple(float(c) for c in msg.clutch_engaged)
            self.cmds.append((sent, msg.stamp_ns, _is_safe(msg.voltage_v, clutch),
                              tuple(msg.voltage_v), clutch))

    def _on_joint(self, msg, sent):
        with self.lock:
            self.joints.append((sent, msg.stamp_ns,
                                msg.position[0] if len(msg.position) else float('nan')))

    def supervisor_level(self, at_ns=None, timeout_s=5.0):
        """
        Return the level of the supervisor's diagnostics in force at ``at_ns`` (default: now).

        It sends them every second and at every trip and reset: with ``at_ns`` this waits
        (up to ``timeout_s``) for one stamped after it.  None if there is none before it.
        """
        t_end = time.monotonic() + timeout_s
        while True:
            with self.lock:
                ours = [(t, st.level) for t, st in self.diag if st.name.endswith(': safety')]
            if at_ns is None or (ours and ours[-1][0] > at_ns) or time.monotonic() > t_end:
                break
            time.sleep(0.02)
        levels = [level for t, level in ours if at_ns is None or t <= at_ns]
        return levels[-1] if levels else None

    def _on_diag(self, msg):
        with self.lock:
            stamp = itf.stamp_to_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
            self.diag.extend((stamp, st) for st in msg.status)
            self.trips.extend(stamp for st in msg.status if st.level == DiagnosticStatus.ERROR)

    def _on_plant_fault(self, msg, info):
        with self.lock:
            self.plant_faults.append((info['source_timestamp'], ','.join(msg.faults)))

    def newest_sent(self):
        """Return the send time (ns) of the newest muscle_command received (0 if none)."""
        with self.lock:
            return self.cmds[-1][0] if self.cmds else 0

    def wait_received(self, t_ns, joints=False, timeout_s=20.0):
        """
        Wait until a command (and, with ``joints``, a sim sample) sent after ``t_ns`` arrived.

        The supervisor sends a command at least every 10 ms, so this is how the probe knows
        it has caught up with everything sent before ``t_ns``; return True if it did.
        """
        def caught_up():
            with self.lock:
                done = bool(self.cmds) and self.cmds[-1][0] > t_ns and (
                    not joints or any(_from_sim(j) and j[0] > t_ns
                                      for j in self.joints[-50:]))
            return True if done else None

        return _poll(caught_up, timeout_s, 0.01) is not None

    def commands_since(self, t_ns):
        with self.lock:
            return [c for c in self.cmds if c[0] >= t_ns]

    def last_fresh_joint(self, before_ns):
        """Return (sent_ns, stamp_ns, theta) of the newest sim sample sent before a time."""
        with self.lock:
            for j in reversed(self.joints):
                if j[0] < before_ns and _from_sim(j):
                    return j
        raise AssertionError('no fresh joint state received')

    def last_sample_before_freeze(self):
        """
        Return the stamp (ns) of the frozen simulator's last sample.

        Called right after the SIGSTOP: once the probe has received what was sent up to 0.3 s
        after the call (it may lag), the newest stamp among the simulator's samples.
        """
        self.wait_received(time.time_ns() + 300_000_000)
        with self.lock:
            return max(j[1] for j in self.joints if _from_sim(j))

    def plant_cycles(self, t0_ns, t1_ns):
        """Return how many simulator samples were sent in ``(t0_ns, t1_ns]``."""
        with self.lock:
            return sum(1 for j in self.joints if t0_ns < j[0] <= t1_ns and _from_sim(j))

    def publish_joint(self, stamp_ns, theta):
        self.js_pub.publish(joint_state(_stamp(stamp_ns), [itf.DEFAULT_JOINT_NAME], [theta]))

    def inject_joint(self, theta, n=10, every_s=0.002):
        """
        Publish a bad sensor beside the simulator; return (t_publish_ns, stamp_ns) of its first.

        It sends ``n`` joint states of angle ``theta``, one every ``every_s``.

        Each is stamped 30 ms ahead (within the supervisor's 50 ms lead tolerance) so that it
        is newer than any simulator sample in flight, and taken rather than ignored as older
        than the newest.  It is a burst (a failed sensor goes on sending, 20 ms here) and the
        bounds are measured from its first sample: a single sample can be overtaken by a
        simulator sample when this process is descheduled for more than 30 ms, or dropped
        from the supervisor's keep-last-10 queue while it lags (it acts on the newest).
        """
        first = None
        for _ in range(n):
            t = time.time_ns()
            stamp = t + 30_000_000
            self.publish_joint(stamp, theta)
            first = first or (t, stamp)
            time.sleep(every_s)
        return first

    def reset_supervisor(self):
        """Ask for a reset through the ~/reset Trigger service; return (success, message)."""
        if not self.reset_client.wait_for_service(timeout_sec=1.0):
            return False, 'no service'
        future = self.reset_client.call_async(Trigger.Request())
        t_end = time.monotonic() + 2.0
        while not future.done() and time.monotonic() < t_end:
            time.sleep(0.01)
        if not future.done():
            return False, 'no answer'
        res = future.result()
        return res.success, res.message


class Rig:
    """The graph's processes, the probe and the record of the faults injected."""

    def __init__(self, tmp, env):
        self.tmp = tmp
        self.env = env
        self.specs = {}
        self.procs = {}
        self.started = {}
        self.events = []          # (name, t_fault_ns, t_safe_ns, t_reset_ns)
        self.bag = str(tmp / 'faults_bag')

    def start(self, name):
        spec = self.specs[name]
        module = NODES[spec.executable][0]
        self.procs[name] = subprocess.Popen([sys.executable, '-m', module] +
                                            spec.ros_args(), env=self.env)
        self.started[name] = time.monotonic()

    def signal(self, name, sig):
        self.procs[name].send_signal(sig)

    def restart_dead(self):
        for name, proc in self.procs.items():
            if proc.poll() is not None and name != 'recorder':
                self.start(name)

    def settled(self, s=2.0):
        """Return True if every node process has been up for ``s`` (imports are done)."""
        return time.monotonic() - max(self.started.values()) > s

    def running(self, within_s=0.3):
        """
        Return True if the supervisor passed a non-safe command lately and is RUNNING.

        Lately: within the last ``within_s`` (a running joint may idle: 0 V, clutches
        released).  RUNNING: its newest diagnostics is OK (it sends them at every trip and
        reset); a non-safe command alone was taken for a running graph before, and right after
        a trip the next fault went into a graph already in its safe state.
        """
        recent = self.probe.commands_since(time.time_ns() - int(within_s * 1e9))
        return any(not c[2] for c in recent) and \
            self.probe.supervisor_level() == DiagnosticStatus.OK

    def ensure_running(self, timeout_s=60.0):
        """Restart what is dead, resume what is stopped, reset the supervisor; wait."""
        self.signal('joint_sim', signal.SIGCONT)
        last_reason = None

        def attempt():
            nonlocal last_reason
            # on a loaded machine a SIGKILLed process may not be reaped yet at the first look
            self.restart_dead()
            if self.running() and self.settled():
                return time.time_ns()
            ok, last_reason = self.probe.reset_supervisor()
            return None

        t_running = _poll(attempt, timeout_s, 0.3)
        if t_running is not None:
            return t_running
        recent = self.probe.commands_since(time.time_ns() - 300_000_000)
        pytest.fail(f'the graph did not come back within {timeout_s} s (last reset answer: '
                    f'{last_reason}; supervisor diagnostics level '
                    f'{self.probe.supervisor_level()}; {len(recent)} commands in the last '
                    f'0.3 s, {sum(not c[2] for c in recent)} not safe)')

    def stop(self):
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
                proc.send_signal(signal.SIGINT)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.fixture(scope='module')
def rig(tmp_path_factory):
    """Start the graph and the probe; stop both after the module."""
    tmp = tmp_path_factory.mktemp('faults')
    data = [record_forced(JointParams(), 30.0, seed=s) for s in (1, 2)]
    sm = SlowManifold.fit(data, order=7, monotone=True, input_unit='V', output_unit='rad',
                          u_range=(-8000.0, 8000.0))
    params = write_params_yaml(tmp / 'model.yaml', 'feedforward', sm)
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), FASTDDS_BUILTIN_TRANSPORTS='UDPv4')
    r = Rig(tmp, env)
    r.specs = {
        'joint_sim': NodeSpec('joint_sim', parameters={'seed': 3}),
        'reference': NodeSpec('reference', parameters={
            'kind': 'sine', 'amplitude_rad': 0.3, 'frequency_hz': 0.1, 'duration_s': 1e4}),
        'feedforward': NodeSpec('feedforward', params_file=str(params)),
        'pi_feedback': NodeSpec('pi_feedback', parameters={
            'mode': 'ff+fb', 'kp': 15000.0, 'ki': 30000.0}),
        'clutch_scheduler': NodeSpec('clutch_scheduler', parameters={'mode': 'ff+fb'}),
        'safety_supervisor': NodeSpec('safety_supervisor'),
        'recorder': NodeSpec('recorder', parameters={
            'bag': r.bag, 'controller_state': False,
            'topics': [itf.TOPIC_JOINT_STATES, itf.TOPIC_MUSCLE_REQUEST,
                       itf.TOPIC_MUSCLE_COMMAND]}),
    }
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    r.probe = Probe(context)
    # its own thread spins the probe, so that this one can sleep, kill and publish
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(r.probe)
    spinning = threading.Event()
    spinning.set()

    def spin():
        while spinning.is_set() and context.ok():
            ex.spin_once(timeout_sec=0.002)
            r.probe.take()

    spinner = threading.Thread(target=spin, daemon=True)
    spinner.start()
    for name in r.specs:
        r.start(name)
    try:
        r.ensure_running(timeout_s=90.0)
        yield r
    finally:
        r.stop()
        spinning.clear()
        spinner.join(timeout=5.0)
        ex.remove_node(r.probe)
        r.probe.tap.destroy_node()
        r.probe.destroy_node()
        rclpy.try_shutdown(context=context)


def _held_safe(cmds, hold_ns, received_to_ns):
    """
    Return the first safe command that the next ``hold_ns`` of commands all stay with.

    Only a command whose hold window the probe has received in full (up to
    ``received_to_ns``) is judged.  An all-zero command of the running controller (the
    clutch scheduler idle between sides) is not the safe state unless it is held.
    """
    for i, c in enumerate(cmds):
        if not c[2]:
            continue
        if c[0] + hold_ns > received_to_ns:
            return None
        if all(d[2] for d in cmds[i:] if d[0] <= c[0] + hold_ns):
            return c
    return None


def _assert_safe_within(rig, name, t_ref_ns, bound_s, stamp_from_ns=None,
                        probe_clock=True):
    """
    Find the safe state held for HOLD_S after ``t_ref_ns``; assert the bounds.

    Times are the supervisor's send times (the probe may lag).  With ``probe_clock`` False
    the wall-clock bound is taken on the supervisor's own clock (the stamp of its ERROR
    diagnostics, sent when it tripped) instead: a flood starves the whole machine, and
    the supervisor may send its first safe command later than it decided to trip.
    """
    hold_ns = int(HOLD_S * 1e9)
    first = _poll(lambda: _held_safe(rig.probe.commands_since(t_ref_ns), hold_ns,
                                     rig.probe.newest_sent()), bound_s + HOLD_S + 20.0, 0.02)
    assert first is not None, f'{name}: no safe state held for {HOLD_S} s after the fault'
    delay_s = (first[0] - t_ref_ns) * 1e-9
    after = [c for c in rig.probe.commands_since(first[0]) if c[0] <= first[0] + hold_ns]
    rig.probe.wait_received(first[0], joints=True, timeout_s=2.0)   # a frozen sim sends none
    cycles = rig.probe.plant_cycles(t_ref_ns, first[0])
    print(f'{name}: safe {1e3 * delay_s:.1f} ms after the reference time (bound '
          f'{1e3 * bound_s:.0f} ms), {cycles} plant cycles (bound {round(bound_s * 1e3)}), '
          f'held over the next {len(after)} commands ({HOLD_S} s)')
    # control cycles: the simulated plant steps 1 ms per sample, so the samples it took between
    # the fault and the safe command are its time; on a loaded machine it slows with the rest
    assert cycles <= round(bound_s * 1e3), f'{name}: {cycles} plant cycles'
    if probe_clock:
        assert delay_s <= bound_s + WALL_MARGIN_S, \
            f'{name}: safe state after {1e3 * delay_s:.1f} ms'
    else:
        with rig.probe.lock:
            trip = min((t for t in rig.probe.trips if t >= t_ref_ns), default=None)
        assert trip is not None, f'{name}: no ERROR diagnostics after the fault'
        print(f'{name}: tripped {(trip - t_ref_ns) * 1e-6:.1f} ms after the fault '
              '(supervisor clock)')
        assert trip - t_ref_ns <= (bound_s + WALL_MARGIN_S) * 1e9, \
            f'{name}: tripped after {(trip - t_ref_ns) * 1e-6:.1f} ms'
    if stamp_from_ns is not None:             # control cycles: nothing answers it but safe
        late = [c for c in rig.probe.commands_since(t_ref_ns) if c[1] >= stamp_from_ns]
        unsafe = [(round((c[0] - t_ref_ns) * 1e-6, 1), round((c[1] - stamp_from_ns) * 1e-6, 1),
                   c[3], c[4]) for c in late if not c[2]]
        assert not unsafe, (f'{name}: commands answering the fault or a later sample were not '
                            'safe (ms sent after the fault, ms stamped after the faulty sample, '
                            f'volts, clutches): {unsafe[:5]}')
    rig.events.append((name, t_ref_ns, first[0], time.time_ns(), first[1]))
    return delay_s


def _diag_names(rig, *texts, key=None, key_since_ns=None):
    """
    Return True if the trip of the last fault checked names one of ``texts``.

    Its cause is the message of the first ERROR diagnostics stamped after that fault.  With
    ``key``, a later ERROR diagnostics (within 5 s) whose value ``key`` names one of ``texts``
    counts too: the trip keeps its first cause, which on a loaded host can be a watchdog that
    tripped just before the graph check saw the fault (ci30, under two busy loops: "controller
    commands stale (50.3 ms > 50.0 ms)" 3.8 ms before the second publisher's first command).
    The value counts from ``key_since_ns`` on (default the fault's time): a publisher is in the
    graph, and the supervisor names it, from before its first message.
    """
    t_fault = rig.events[-1][1]
    since = t_fault if key_since_ns is None else key_since_ns

    def first_cause():
        with rig.probe.lock:
            return next((st.message for t, st in rig.probe.diag
                         if t >= t_fault and st.level == DiagnosticStatus.ERROR), None)

    def named_by_key():
        with rig.probe.lock:
            return any(t >= since and st.level == DiagnosticStatus.ERROR and any(
                kv.key == key and any(text in kv.value for text in texts) for kv in st.values)
                for t, st in rig.probe.diag) or None

    cause = _poll(first_cause, 5.0, 0.05)
    if cause is None:
        raise AssertionError('no ERROR diagnostics after the fault')
    if any(text in cause for text in texts):
        return True
    return key is not None and _poll(named_by_key, 5.0, 0.05) is not None


def _fault_while_running(rig, name, inject, attempts=3):
    """
    Inject a fault into the running graph; return what ``inject`` returned.

    ``inject()`` injects it and returns its reference time in ns (or a tuple that starts
    with it).  The graph trips on its own now and then (its 50 ms watchdogs: seen even on a
    quiet machine, 90 ms after a reset); when the supervisor was not RUNNING at the fault
    (the level of its diagnostics in force then) there is nothing to measure (the NaN test
    once found that trip's safe state and cause), and the graph is brought back and the
    fault injected again.
    """
    for attempt in range(attempts):
        rig.ensure_running()
        out = inject()
        t_ns = out[0] if isinstance(out, tuple) else out
        if rig.probe.supervisor_level(at_ns=t_ns) == DiagnosticStatus.OK:
            return out
        print(f'{name} {attempt + 1}: the graph was in its safe state when the fault came; '
              'again')
    pytest.fail(f'{name}: the graph was in its safe state at each of {attempts} faults')


@pytest.mark.parametrize('node', ['pi_feedback', 'feedforward', 'clutch_scheduler'])
def test_killing_a_controller_node_drives_the_safe_state(rig, node):
    def kill():
        t_kill = time.time_ns()
        rig.signal(node, signal.SIGKILL)
        rig.procs[node].wait(timeout=20.0)
        return t_kill

    t_kill = _fault_while_running(rig, f'kill {node}', kill)
    _assert_safe_within(rig, f'kill {node}', t_kill, TIMEOUT_S + REACT_S + MARGIN_S)
    assert _diag_names(rig, 'controller commands stale')


def test_freezing_the_simulator_drives_the_safe_state(rig):
    def freeze():
        t_stop = time.time_ns()
        rig.signal('joint_sim', signal.SIGSTOP)
        return t_stop, rig.probe.last_sample_before_freeze()

    t_stop, last_stamp = _fault_while_running(rig, 'SIGSTOP joint_sim', freeze)
    assert last_stamp < t_stop + 20_000_000
    _assert_safe_within(rig, 'SIGSTOP joint_sim', last_stamp, TIMEOUT_S + REACT_S + MARGIN_S)
    # the controllers answer joint states: a frozen plant silences them as well, and on a
    # loaded machine, where their answers lag the plant by up to 40 ms, their watchdog may
    # be the first to see it
    assert _diag_names(rig, 'joint state stale', 'controller commands stale')
    rig.signal('joint_sim', signal.SIGCONT)


def test_a_nan_joint_angle_drives_the_safe_state_at_once(rig):
    t, stamp = _fault_while_running(rig, 'NaN joint angle',
                                    lambda: rig.probe.inject_joint(float('nan')))
    _assert_safe_within(rig, 'NaN joint angle', t, REACT_S + MARGIN_S, stamp_from_ns=stamp)
    assert _diag_names(rig, 'non-finite joint angle')


def test_an_angle_jump_drives_the_safe_state_at_once(rig):
    def jump():
        now = time.time_ns()
        rig.probe.wait_received(now, joints=True)     # the angle of now, not of the probe's lag
        theta = rig.probe.last_fresh_joint(time.time_ns())[2]
        # 0.6 rad within the bounds, beyond the 0.02 + 10 rad/s x 30 ms the check allows a
        # sample stamped 30 ms after the last one
        theta += 0.6 if theta < 0.0 else -0.6
        return rig.probe.inject_joint(theta)

    t, stamp = _fault_while_running(rig, 'angle jump', jump)
    _assert_safe_within(rig, 'angle jump 0.6 rad', t, REACT_S + MARGIN_S, stamp_from_ns=stamp)
    assert _diag_names(rig, 'jumped')


def test_after_a_reset_the_joint_re_engages_and_ramps_without_a_jump(rig):
    # while tripped the controllers hold (pi_feedback sees the clutches released, the
    # clutch_scheduler returns to IDLE); after the reset the plant sees the whole sequence:
    # a clutch engaged at 0 V for tau_eng, then voltages rising at most dV_max per sample
    tries = []
    for attempt in range(3):
        rig.ensure_running()
        rig.probe.inject_joint(float('nan'))
        time.sleep(1.0)                              # held in the safe state for 1 s
        t_reset = time.time_ns()
        ok, why = rig.probe.reset_supervisor()
        time.sleep(1.0)
        # a graph on a loaded machine can trip on its own (its 50 ms watchdogs; seen when
        # this test ran first, the graph just started, and then a reset can also be refused
        # for want of fresh inputs): if that came before the ramp began, look again
        cmds = rig.probe.commands_since(t_reset)
        passed = next((k for k, c in enumerate(cmds) if not c[2]), None)
        ramp = None if passed is None else \
            next((k for k in range(passed, len(cmds)) if cmds[k][3] != (0.0, 0.0)), None)
        if ok and ramp is not None and not any(c[2] for c in cmds[passed:ramp]):
            break
        tries.append(why if not ok else 'nothing passed' if passed is None else
                     'no ramp' if ramp is None else 'tripped again before the ramp')
        print(f'attempt {attempt + 1}: {tries[-1]}')
    assert len(tries) < 3, f'no undisturbed reset in 3 attempts: {tries}'
    after = [c for c in cmds if not c[2]]
    assert after, 'nothing passed after the reset'
    assert after[0][3] == (0.0, 0.0)                 # engaged first, no voltage yet
    engaged_at_zero = 0
    for c in after:
        if c[3] != (0.0, 0.0):
            break
        engaged_at_zero += 1
    first = next(c for c in after if c[3] != (0.0, 0.0))
    first_volts = max(first[3])
    assert 0.0 < first_volts <= 20.0 + 1e-6          # the ramp starts from 0 V
    # tau_eng = 30 samples of the plant: between the joint samples the first engaged command
    # and the first energised one answer, the simulator sent at least 30 (the commands
    # themselves can be fewer: a lagging scheduler or supervisor acts on its newest samples)
    with rig.probe.lock:
        waited = sum(1 for j in rig.probe.joints
                     if after[0][1] <= j[1] < first[1] and _from_sim(j))
    assert waited >= 30, f'{waited} plant samples engaged at 0 V after the reset'
    # (every rise on muscle_command is checked against dV_max in the recorder's bag below)
    print(f'after the reset: {engaged_at_zero} commands engaged at 0 V over {waited} plant '
          f'samples, then {first_volts:.1f} V, up to {max(max(c[3]) for c in after):.0f} V')


def test_stale_stamps_alone_starve_the_watchdog(rig):
    # the simulator freezes and a replay of 1 s old joint states takes its place: the
    # controllers answer them, the supervisor takes neither and trips on the silence
    def replay():
        t_stop = time.time_ns()
        rig.signal('joint_sim', signal.SIGSTOP)
        last = rig.probe.last_fresh_joint(t_stop)
        for k in range(300):
            rig.probe.publish_joint(time.time_ns() - 1_000_000_000, last[2])
            time.sleep(0.001)
        return t_stop, rig.probe.last_sample_before_freeze()

    _, last_stamp = _fault_while_running(rig, 'stale stamps only', replay)
    _assert_safe_within(rig, 'stale stamps only', last_stamp, TIMEOUT_S + REACT_S + MARGIN_S)
    # the answers to the replay carry its stale stamps: either watchdog may see it first
    assert _diag_names(rig, 'joint state stale', 'controller commands stale')
    rig.signal('joint_sim', signal.SIGCONT)


FLOOD = """
import sys, time
import rclpy
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.nodes.common import CONTROL_QOS, control_qos, muscle_command
from builtin_interfaces.msg import Time
from rclpy.serialization import serialize_message
from hasel_ssm_interfaces.msg import MuscleCommand, PlantFault
rclpy.init()
node = rclpy.create_node('runaway_controller')
print('ready', flush=True)
sys.stdin.readline()                                  # go: the graph runs again
t_pub = time.time_ns()                                # a second controller appears
pub = node.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST, control_qos(1000))
t_end = time.monotonic() + 20.0
while pub.get_subscription_count() < 2 and time.monotonic() < t_end:   # supervisor, recorder
    time.sleep(0.005)
sec, nsec = itf.ns_to_stamp(time.time_ns())
msg = muscle_command(Time(sec=sec, nanosec=nsec), itf.side_names(itf.DEFAULT_JOINT_NAME),
                     (8000.0, 0.0, 1, 0), (1.0, 0.0))
stamp = msg.header.stamp
t0 = time.time_ns()
n = 0
while time.time_ns() - t0 < float(sys.argv[1]) * 1e9:
    stamp.sec, stamp.nanosec = itf.ns_to_stamp(time.time_ns())   # fresh every 10
    data = serialize_message(msg)                                # published as is: faster
    for _ in range(10):
        pub.publish(data)
    n += 10
print(t_pub, t0, n, time.time_ns() - t0)
node.destroy_node()
rclpy.shutdown()
"""


def _run_injector(rig, script, args, running=True):
    """
    Run an injecting process; return its stdout after ``ready``.

    It starts, matches the graph and prints ``ready``; a process starting on a busy 2-core
    machine stalls the graph for tens of ms, so the graph is brought back to running (with
    ``running``) before the process is told to go.
    """
    proc = subprocess.Popen([sys.executable, '-c', script] + [str(a) for a in args],
                            env=rig.env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == 'ready', proc.stderr.read()
        if running:
            rig.ensure_running()
        out, err = proc.communicate('go\n', timeout=60.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    return out


def test_a_request_flood_drives_the_safe_state(rig):
    # a runaway second controller in its own process: 8 kV on the right, clutch engaged,
    # freshly stamped, as fast as it can send it, for 0.5 s.  Its publisher appearing beside
    # the clutch_scheduler's is the fault (issue 24, finding 5): the supervisor's graph check
    # trips on it before the flood begins, and the flood meets the safe state; the flood
    # check itself (one controller running away) is the core's (test_supervisor.py).  The
    # graph must be running when it appears: a loaded machine's own watchdog trip just before
    # it (seen once) leaves nothing to measure
    t_pub, t0, n, dt_ns = _fault_while_running(
        rig, 'second controller flooding', lambda: tuple(
            int(x) for x in _run_injector(rig, FLOOD, [0.5]).split()))
    rig.probe.wait_received(t0, joints=True)          # the probe may lag the graph
    rate = n / (dt_ns * 1e-9)
    # far beyond the 2x + 15 per 20 ms the flood check allows: at least 5x the rate of the
    # joint samples before the flood (one Python process sending pre-serialised messages
    # to three reliable readers reaches 5-10 kHz on these 2-core machines, with the plant at
    # 0.6-1 kHz; 10x was the design figure on a faster machine)
    joint_hz = rig.probe.plant_cycles(t0 - 1_000_000_000, t0)
    print(f'flood: {n} requests in {dt_ns * 1e-9:.2f} s ({rate:.0f} Hz, '
          f'{rate / max(joint_hz, 1):.1f}x the joint samples at {joint_hz} Hz)')
    assert rate >= 5 * joint_hz
    # the graph check (every 10 ms) trips once the middleware has discovered the new
    # publisher (0.3-1 s after the process made it, here: 7 processes on 2 cores), mostly
    # before its flood begins; should the flood come first, the flood check trips (or, when
    # the flood starves the joint states first, the joint-state watchdog): within the timeout
    # plus FLOOD_S of the flood's start either way (measured 16-113 plant cycles here)
    with rig.probe.lock:
        trip = min((t for t in rig.probe.trips if t >= t_pub), default=None)
    assert trip is not None, 'no ERROR diagnostics after the second controller came'
    print(f'second controller: tripped {(trip - t_pub) * 1e-6:.0f} ms after its publisher '
          f'was made, {(trip - t0) * 1e-6:.0f} ms after its flood began (supervisor clock)')
    assert trip - t0 <= (TIMEOUT_S + FLOOD_S + WALL_MARGIN_S) * 1e9
    _assert_safe_within(rig, 'second controller flooding', t0, TIMEOUT_S + FLOOD_S)
    assert _diag_names(rig, 'second publisher on muscle_request', 'request flood', 'stale')


def test_the_bag_of_the_run_shows_every_safe_state(rig):
    assert len(rig.events) == 8, [e[0] for e in rig.events]
    rig.ensure_running()
    t_int = time.monotonic()
    rig.signal('recorder', signal.SIGINT)
    # it writes its whole queue first (a recorder that lagged the flood by seconds catches up)
    try:
        assert rig.procs['recorder'].wait(timeout=180.0) == 0
    except subprocess.TimeoutExpired:
        rig.signal('recorder', signal.SIGUSR1)     # its threads' tracebacks, on stderr
        time.sleep(2.0)
        raise
    print(f'the recorder closed the bag {time.monotonic() - t_int:.1f} s after SIGINT')
    # differences over the bag need every sample: its loss record must show none lost
    require_no_loss(rig.bag, [itf.TOPIC_MUSCLE_COMMAND, itf.TOPIC_JOINT_STATES])
    cmd = read_muscle_commands(rig.bag, itf.TOPIC_MUSCLE_COMMAND)
    log = cmd.recv_ns
    safe = (cmd.effort[:, 0] == 0.0) & (cmd.effort[:, 1] == 0.0) & \
        (cmd.position[:, 0] == 0.0) & (cmd.position[:, 1] == 0.0)
    for name, t_fault, t_safe, t_reset, stamp in rig.events:
        # the safe command the probe found held, in the bag: the first safe one with its
        # stamp received after the fault (the recorder gets the supervisor's commands in order)
        first = next((i for i in range(len(log)) if t_fault <= log[i] and safe[i]
                      and cmd.stamp_ns[i] == stamp), None)
        assert first is not None, f'{name}: the bag does not hold the safe state the probe saw'
        held = (log >= log[first]) & (log <= log[first] + HOLD_S * 1e9)
        assert safe[held].all(), f'{name}: the bag shows a non-safe command in the hold'
    # no jump, ever: on each muscle a command rises by at most dV_max (20 V) over the one
    # before, after every reset included (drops to the safe state are immediate)
    rises = np.diff(cmd.effort, axis=0)
    assert rises.max() <= 20.0 + 1e-6, f'a rise of {rises.max():.1f} V in one command'
    print(json.dumps([[e[0], round((e[2] - e[1]) * 1e-6, 1)] for e in rig.events]))


ROGUE = """
import sys, time
import rclpy
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.nodes.common import CONTROL_QOS, muscle_command
from builtin_interfaces.msg import Time
from hasel_ssm_interfaces.msg import MuscleCommand, PlantFault
rclpy.init()
node = rclpy.create_node('rogue_commander')
pub = node.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, CONTROL_QOS)
v_r, v_l, c_r, c_l, seconds, gain = (float(a) for a in sys.argv[1:7])
until = sys.argv[7] if len(sys.argv) > 7 else ''    # stop once a plant_fault names it
seen = []
if until:
    node.create_subscription(PlantFault, itf.TOPIC_PLANT_FAULT,
                             lambda m: seen.append(until in ','.join(m.faults)), CONTROL_QOS)
t_end = time.monotonic() + 20.0
while pub.get_subscription_count() < 4 and time.monotonic() < t_end:   # sim, pi, sched, probe
    time.sleep(0.01)
print('ready', flush=True)
sys.stdin.readline()                                  # go: the graph runs again
names = list(itf.side_names(itf.DEFAULT_JOINT_NAME))
t0 = time.time_ns()
n = 0
while time.time_ns() - t0 < seconds * 1e9 and not any(seen):
    sec, nsec = itf.ns_to_stamp(time.time_ns())
    pub.publish(muscle_command(Time(sec=sec, nanosec=nsec), names, (v_r, v_l, c_r, c_l),
                               (gain, 0.0)))
    n += 1
    time.sleep(0.001)
    if until:
        rclpy.spin_once(node, timeout_sec=0.0)
print(t0, n)
node.destroy_node()
rclpy.shutdown()
"""


def _rogue(rig, v_r, v_l, c_r, c_l, seconds=0.5, until=''):
    # not brought back to running once the rogue is in the graph: its publisher trips the
    # supervisor, which refuses every reset while it is there (issue 24, finding 4); the
    # caller has the graph running before the rogue starts.  With ``until`` the rogue stops
    # early once a plant_fault names it
    args = [v_r, v_l, c_r, c_l, seconds, ROGUE_GAIN] + ([until] if until else [])
    out = _run_injector(rig, ROGUE, args, running=False)
    t0, n = (int(x) for x in out.split())
    return t0, n


def _first_plant_fault(rig, t0, text, wait_s=5.0):
    """
    Return when the probe received the first ``plant_fault`` naming ``text`` after ``t0``.

    Waits up to ``wait_s`` for it: the probe spins its subscriptions in its own executor,
    which can lag the supervisor's trip (once in a full-suite run it had not yet taken the
    report when the supervisor's safe state was already seen).
    """
    t_end = time.monotonic() + wait_s
    while True:
        with rig.probe.lock:
            rx = next((rx for rx, data in rig.probe.plant_faults if rx >= t0 and text in data),
                      None)
        if rx is not None or time.monotonic() >= t_end:
            return rx
        time.sleep(0.02)


def test_a_second_publisher_on_muscle_command_drives_the_safe_state(rig):
    # issue 9 finding 6: a rogue commander beside the supervisor with plausible commands
    # (2 kV on the right, clutch engaged): the plant refuses every command while muscle_command
    # has two publishers and reports it; the supervisor trips on that report or on its own
    # graph check, naming the rogue
    # the fault begins when the rogue's publisher joins the graph: the supervisor's graph
    # check may trip before the rogue's first command (so not _fault_while_running); the
    # bound is taken from that first command
    rig.ensure_running()
    t_start = time.time_ns()
    t0, n = _rogue(rig, 2000.0, 0.0, 1.0, 0.0)
    _assert_safe_within(rig, 'second publisher', t0, REACT_S + MARGIN_S)
    fault = _first_plant_fault(rig, t0, 'SECOND_PUBLISHER')
    assert fault is not None, 'the plant did not report the second publisher'
    print(f'second publisher: plant_fault {(fault - t0) * 1e-6:.1f} ms after the first '
          f'command of the rogue ({n} sent)')
    assert _diag_names(rig, 'SECOND_PUBLISHER', 'second publisher', key='second_publisher',
                       key_since_ns=t_start)


def test_a_command_no_supervisor_sends_is_refused_by_the_plant(rig):
    # the supervisor stops (cleanly: no ghost publisher is left in the graph) and a rogue takes
    # its place as the only publisher: both clutches, 8 kV on both sides; the plant's
    # interlock refuses it and reports it, the restarted supervisor stays in the safe state
    rig.ensure_running()
    rig.signal('safety_supervisor', signal.SIGINT)
    assert rig.procs['safety_supervisor'].wait(timeout=20.0) == 0
    t_end = time.monotonic() + 10.0
    while rig.probe.count_publishers('/' + itf.TOPIC_MUSCLE_COMMAND) and \
            time.monotonic() < t_end:
        time.sleep(0.05)
    # the rogue's writer has matched the plant's reader when it starts, but the plant's
    # reader takes a reliable writer's samples only once it has matched the writer in turn:
    # under load that came 185 ms after the first command (two busy loops), and once (ci34)
    # not within a 0.3 s burst at all.  So the rogue commands until the plant says it
    # refused (at most 5 s), and the reaction is bounded from the first command the plant
    # can have taken: within DISCOVERY_S of the rogue's first
    t0, n = _rogue(rig, 8000.0, 8000.0, 1.0, 1.0, seconds=5.0, until='BOTH_CLUTCHES')
    fault = _first_plant_fault(rig, t0, 'BOTH_CLUTCHES')
    assert fault is not None, f'the plant did not refuse both clutches ({n} commands sent)'
    delay_ms = (fault - t0) * 1e-6
    print(f'interlock: plant_fault BOTH_CLUTCHES {delay_ms:.1f} ms after the first command '
          f'of the rogue ({n} sent)')
    assert delay_ms <= (DISCOVERY_S + REACT_S + MARGIN_S + WALL_MARGIN_S) * 1e3
    rig.start('safety_supervisor')
    rig.ensure_running()
