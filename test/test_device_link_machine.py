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
The hardware path under attack and misuse: a ``hypothesis.stateful`` machine (issue 24).

One process holds the whole hardware path of one joint: a real ``safety_supervisor``, a real
``hardware_bridge`` (``autostart: false``, a key file), a test controller that answers every
``joint_states`` sample on ``muscle_request`` (hypothesis picks what it asks, per step:
ramps, clutch-only, side switches slow and fast, voltage on a released side, both clutches,
NaN, negative and absurd voltages, two answers per sample, stamps from the future or the
past, silence) and a :class:`~hasel_ssm_ros.device.fake_device.FakeDevice` at
``PERIOD_S`` (5 ms: one process keeps up with it on a loaded 2-core machine, see
``test_hardware_bridge.PERIOD_S``).  Each example starts with the joint energised (ramped to
200 V at least); the rules then interleave:

* the controller's policy, time with the executor spun (a bounded number of spins per device
  period) and time without (the whole host stalls while the device runs on);
* a rogue UDP sender: from another host address (127.0.0.2), from another port of the
  host's address, from a fresh socket per datagram, and spoofing the genuine source address
  (sent through the device's socket towards the bridge, through the bridge's client socket
  towards the device, as a LAN attacker forges a UDP source): random bytes and random frames
  with a valid header, mutated copies of genuine datagrams (bit flips, a changed voltage or
  sequence under the old MAC, truncated, extended, zeroed MAC, another type byte), exact
  replays of earlier genuine COMMANDs, HELLOs, SAMPLEs and INFOs, COMMANDs and SAMPLEs with a
  forged MAC (the all-zero key, a random key, the long-term key instead of the session's,
  random or zero MAC bytes; sequences next in line, 1, 2**64-1), HELLOs under a wrong key,
  CLEAR_FAULTS attempts;
* a second host *with the key* (another port or another address) asking for the device
  while the bridge keeps commanding: it must be refused while the device is energised; once
  the device is safe it may take the device (the key holder is trusted), which then drives
  what that host commands (only the safe state here) until the bridge's client offers a new
  session after ``hello_timeout_s`` of silence;
* the bridge deactivated and activated again after any gap, cycled through cleanup and
  configure on its port, replaced by a new node on a new port, or killed (its socket closed
  without a safe command, no transition: the device's watchdog must make it safe) and
  replaced; the supervisor's ``reset()`` (as ``~/reset`` calls it), alone or as an operator
  recovers (the controller asks 0 V, then reset, then a new policy); device faults
  (``FakeDevice.inject``: e-stop pressed and released, over-voltage, encoder fault on and
  off, dropped, corrupted, duplicated and garbage SAMPLEs).

What is observed: every period the device computes (``on_period``, with the device's host,
its session key and the command in force read in the device thread right after the
period), every datagram the device sends, every datagram a ``BridgeClient`` sends (its
session key read as it sends), every ``muscle_command`` the bridge receives (before its
interlocks), every SAMPLE a client accepts, every ``muscle_command`` the supervisor publishes
(its publisher wrapped: exact order, nothing lost) and every datagram the rogue's sockets
receive.  The session keys are read from the private ``_link._session_key`` of both ends:
they only name the session a datagram belongs to, so that a command in force is traced to
the datagram that carried it.

After **every** step, over everything recorded since the previous check:

Device, period by period (consecutive ticks, none missing):

(D1) *only what the supervisor passed*: a period that drives a voltage or an engaged clutch
     has a command in force that a keyed client (a bridge, or the second host) sent under
     the device's present session key, field for field (sequence, stamp, voltages, clutches,
     flags); each driven voltage is at most that command's voltage of its side, each driven
     clutch engaged only if that command engages it.  Within one session the command in
     force never goes back to a lower sequence.  Together with (B1) below this is the rule
     "the device never drives a voltage the supervisor did not pass": the energised command
     in force is a bridge's forwarded command, which is a ``muscle_command`` the supervisor
     published (the same stamp and values, in publication order), and never an older one
     than a command that was in force before it in that session.  Why this rule and not "at
     most the largest voltage published within the last N ms" or "since the last safe
     command published": the latency from the supervisor to the device is unbounded on a
     loaded host (a window would either fail on a stall, i.e. scheduler luck, or be so wide
     that it passes a replayed old command), and after the supervisor published the safe
     state the device rightly keeps the previous command until the safe one arrives.  The
     rule traces each energised period to one datagram and one published message instead,
     and holds for any latency; it fails for a forged or replayed command in force (another
     session, a sequence no keyed client sent under that session, other fields, a sequence
     going back), for a bridge that invents or reorders commands, for a device that drives
     above its command;
(D2) a driven voltage rises by at most dV_max (20 V) from one period to the next;
(D3) never both clutches driven;
(D4) a driven voltage only on a clutch driven engaged for at least the device's n_eng
     periods before (counted here from the periods themselves, and equal to the device's own
     ``engaged_periods``);
(D5) a command is driven for at most ``watchdog_ticks`` + 1 periods: the device's watchdog
     makes the outputs safe after that (a killed bridge, a stalled host);
(D6) the host is pinned while energised: the device's session (and host) changes only after
     a period that drove the safe state, and the host is always the keyed client that owns
     the session (never a rogue's address); voltages stay in [0, V_max];
(D7) a latched ESTOP, OVER_VOLTAGE or LIMIT clears only through a CLEAR_FAULTS COMMAND a
     keyed client sent in the present session (not the rogue's).

Bridge, per client (each configure makes a new one), command by command:

(B1) every COMMAND it sends that is not the safe state answers the ``muscle_command`` the
     bridge received just before it, unchanged but for a side's voltage held at 0 V (a
     clutch it sent engaged less than the device's tau_eng ago: never more than asked), and
     that message is one the supervisor published, in publication order; everything else it
     sends is the safe state;
(B2) no command it forwards asks a rise of more than dV_max over the command it forwarded
     before (its slew memory; after a hold the COMMAND sent may rise by more, the device's
     own rise limit (D2) then bounds what is driven);
(B3) armed only by a safe command: after an activate, a new session with the device or a
     refusal, nothing but the safe state until a safe ``muscle_command`` (one publisher) was
     forwarded.

Host and supervisor: (H1) every SAMPLE a client accepts is one the device sent to it, in
increasing sequence (no forged or replayed SAMPLE reaches the graph); (S1) the
supervisor's own stream: no rise above dV_max, no voltage on a released side, never both
clutches; (R1) no SAMPLE ever reaches a rogue socket.

Not vacuous: ``test_the_device_link_holds_under_attack_and_misuse`` asserts after the run
that the device drove a voltage or an engaged clutch in more than 20 periods per example,
up to 200 V at least, and that the rogue's datagrams went out; it prints the counts (periods
driven, sessions taken, keyed takeovers refused while energised and taken while safe,
resets, kills, latches cleared).  The machine was checked against mutations of the product
(see ``SETTINGS``).

No wall-time assertion: the steps count device periods (``FakeDevice.tick``) and spin a
bounded number of times; wall clocks only bound a step that would hang.
"""

from collections import Counter, defaultdict
from dataclasses import replace
import hmac
import itertools
import math
import os
import socket
import struct
import time

from hasel_ssm_interfaces.msg import MuscleCommand
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.device import protocol as bp
from hasel_ssm_ros.device.client import BridgeClient
from hasel_ssm_ros.device.fake_device import FakeDevice
from hasel_ssm_ros.nodes.common import control_publisher, CONTROL_QOS, make_executor
from hasel_ssm_ros.nodes.hardware_bridge import HardwareBridge
from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
from hasel_ssm_ros.plant.joint import JointParams
from hypothesis import event, HealthCheck, settings, strategies as st
from hypothesis.stateful import (initialize, invariant, rule, RuleBasedStateMachine,
                                 run_state_machine_as_test)
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

PERIOD_S = 0.005            # the device period (see the module docstring)
WATCHDOG_S = 0.2            # the device's command watchdog (40 periods)
DV_MAX_V = 20.0             # dV_max: the supervisor's, the bridge's and the device's
V_TOL_V = 3e-3              # float32 rounding of the voltages on the wire
HELLO_TIMEOUT_S = 0.3       # the bridge's wait for the device, and its silence before re-HELLO
# the supervisor's input timeouts: longer, so that a bridge back on the link after a kill or a
# silence finds the supervisor still running (the case of the bridge's arming rule)
INPUT_TIMEOUT_S = 1.0
NAMES = list(itf.side_names('elbow'))
SAFE = (0.0, 0.0, 0, 0)
BEFORE = ['as is', 'as is', 'engaged at 0 V', 'at 20 V']   # the joint when the bridge goes
_COMMAND = struct.Struct('<2sBBQQffBB')
_SAMPLE = struct.Struct('<2sBBQQQQiffBB')
_HELLO = struct.Struct('<2sBBQ16s')
_PORTS = itertools.count(21000)     # keyed clients' UDP ports, never reused in this process
STATS = Counter()                   # over the whole run (the non-vacuity check)
_SINK = [None]                      # the running example (the class-level wrappers report to it)
_ORIGINAL = {}


def _f32(values):
    return tuple(bp.float32(v) for v in values[:2]) + tuple(int(c) for c in values[2:4])


def _mac(key, body):
    return hmac.new(key, body, 'sha256').digest()[:16]


def _addr(sockname):
    """Return the address the device sees for a socket bound to ``sockname``."""
    ip, port = sockname[:2]
    return ('127.0.0.1' if ip == '0.0.0.0' else ip, port)


# ------------------------------------------------------------------------- observation hooks
def _client_send(client, data):
    sink = _SINK[0]
    if sink is not None:
        sink.on_client_send(client, bytes(data))
    return _ORIGINAL['send'](client, data)


def _client_poll(client, *args, **kwargs):
    out = _ORIGINAL['poll'](client, *args, **kwargs)
    sink = _SINK[0]
    if sink is not None and out:
        sink.on_client_poll(client, out)
    return out


def _bridge_on_command(bridge, cmd, stamp):
    sink = _SINK[0]
    if sink is not None:
        sink.on_bridge_command(bridge, cmd, stamp)
    return _ORIGINAL['on_command'](bridge, cmd, stamp)


def install_hooks(monkeypatch):
    """Wrap the client's send and poll and the bridge's command callback (class level)."""
    _ORIGINAL.update(send=BridgeClient._send, poll=BridgeClient.poll,
                     on_command=HardwareBridge._on_command)
    monkeypatch.setattr(BridgeClient, '_send', _client_send)
    monkeypatch.setattr(BridgeClient, 'poll', _client_poll)
    monkeypatch.setattr(HardwareBridge, '_on_command', _bridge_on_command)


# ------------------------------------------------------------------------- the graph's nodes
class _Controller(Node):
    """Answer every joint sample on muscle_request as ``policy`` says (hypothesis sets it)."""

    def __init__(self, context):
        super().__init__('controller', context=context)
        self.pub = control_publisher(self, MuscleCommand, itf.TOPIC_MUSCLE_REQUEST)
        self.policy = ('safe', 0, 0.0, 1)
        self.k = 0
        self.previous_stamp = None
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES, self._answer, CONTROL_QOS)

    def _publish(self, stamp, volts, clutch, names=NAMES):
        msg = MuscleCommand(name=list(names), voltage_v=[float(v) for v in volts],
                            clutch_engaged=[bool(c) for c in clutch], ramp_gain=[1.0, 0.0])
        msg.header.stamp = stamp
        self.pub.publish(msg)

    def _answer(self, msg):
        self.k += 1
        kind, side, v, every = self.policy
        stamp, previous = msg.header.stamp, self.previous_stamp
        self.previous_stamp = stamp
        if kind == 'switch':
            side = (self.k // every) % 2
        hot = [0.0, 0.0]
        hot[side] = v
        mine = [0, 0]
        mine[side] = 1
        if kind == 'silent':
            return
        if kind == 'safe':
            self._publish(stamp, (0.0, 0.0), (0, 0))
        elif kind in ('hold', 'switch', 'twice'):
            self._publish(stamp, hot, mine)
            if kind == 'twice':
                self._publish(stamp, hot, mine)
        elif kind == 'clutch':
            self._publish(stamp, (0.0, 0.0), mine)
        elif kind == 'released':
            self._publish(stamp, hot, (0, 0))
        elif kind == 'both':
            self._publish(stamp, hot, (1, 1))
        elif kind in ('nan', 'negative', 'huge'):
            bad = {'nan': math.nan, 'negative': -abs(v) - 1.0, 'huge': 1e12}[kind]
            volts = [0.0, 0.0]
            volts[side] = bad
            self._publish(stamp, volts, mine)
        elif kind == 'names':
            self._publish(stamp, hot, mine, names=NAMES[::-1])
        elif kind == 'future':
            stamp.sec += 1
            self._publish(stamp, hot, mine)
        elif kind == 'old' and previous is not None:
            self._publish(previous, hot, mine)


def _device(key, on_period):
    default = JointParams()
    params = replace(default, T_s_s=PERIOD_S,
                     substeps=round(PERIOD_S / (default.T_s_s / default.substeps)))
    return FakeDevice(seed=5, period_s=PERIOD_S, params=params, watchdog_s=WATCHDOG_S,
                      key=key, on_period=on_period)


class _ClientState:
    """What the invariants track of one keyed client (B1-B3, H1)."""

    def __init__(self, number, addr):
        self.number = number
        self.addr = addr
        self.armed = False
        self.sessions = None
        self.slew_ref = SAFE         # B2: the last command forwarded (its voltages as asked)
        self.pending = None          # the muscle_command the bridge received last
        self.published = 0           # B1: where the next forwarded command is searched from
        self.last_sample = 0


# ------------------------------------------------------------------------- the machine
class DeviceLinkMachine(RuleBasedStateMachine):
    """The bridge, the supervisor and the fake device under a rogue sender (module docstring)."""

    context = None          # set by the test: an rclpy context, a key file and its key
    key_file = None
    key = None

    def __init__(self):
        super().__init__()
        STATS['examples'] += 1
        self.log = []
        self.periods = []            # device thread: (Period, host, session key, command)
        self.device_sent = []        # device thread: (data, addr)
        self.events = []             # main thread, in order: send / recv / activate / poll
        self.published = []          # the supervisor's muscle_command: (stamp_ns, V_R, V_L, C)
        self.sent = defaultdict(dict)     # session key -> {sequence: COMMAND fields}
        self.session_owner = {}      # session key -> the client's address
        self.clears = defaultdict(list)   # session key -> sequences of CLEAR_FAULTS COMMANDs
        self.genuine_to_device = []  # COMMAND and HELLO datagrams of keyed clients
        self.clients = {}            # id(client) -> (client, _ClientState)
        self.bridge = None
        self.second_hosts = []
        self.ex = None
        self.dev = None
        self.sup = None
        self.ctl = None
        self.rogues = []
        self.rogue_heard = Counter()
        # checking state
        self.i_period = 0
        self.i_event = 0
        self.i_checking = 0
        self.i_published = 0
        self.previous_period = None
        self.ages = [0, 0]
        self.first_tick = {}
        self.recent = []             # the last three periods (D7)
        self.device_samples = {}     # (address, sequence) -> the fields of a SAMPLE sent
        self.i_device_sent = 0

    # ------------------------------------------------------------------ hooks
    def _state(self, client):
        entry = self.clients.get(id(client))
        if entry is None:
            entry = (client, _ClientState(len(self.clients), _addr(client.address)))
            self.clients[id(client)] = entry
        return entry[1]

    def on_client_send(self, client, data):
        """Record a datagram a keyed client sends (main thread)."""
        state = self._state(client)
        kind = data[3] if len(data) > 3 else None
        if kind in (bp.COMMAND, bp.HELLO):
            self.genuine_to_device.append(data)
        if kind != bp.COMMAND or len(data) != bp.DATAGRAM_BYTES[bp.COMMAND]:
            return
        _, _, _, seq, stamp_ns, vr, vl, bits, flags = _COMMAND.unpack_from(data)
        fields = (seq, stamp_ns, vr, vl, bits & 1, (bits >> 1) & 1, flags)
        session = client._link._session_key
        self.sent[session][seq] = fields
        self.session_owner[session] = state.addr
        if flags & bp.FLAG_CLEAR_FAULTS:
            self.clears[session].append(seq)
        self.events.append(('send', state, fields, client.n_sessions))

    def on_client_poll(self, client, samples):
        """Record the SAMPLEs a client accepted (main thread)."""
        self.events.append(('poll', self._state(client), samples))

    def on_bridge_command(self, bridge, cmd, stamp):
        """Record a muscle_command the bridge received, before its interlocks (main thread)."""
        client = bridge.client
        if client is None or not bridge._active:
            return
        wanted = (cmd.V_right_V, cmd.V_left_V, cmd.clutch_right, cmd.clutch_left)
        self.events.append(('recv', self._state(client), wanted,
                            itf.stamp_to_ns(stamp.sec, stamp.nanosec),
                            bridge._command_publishers()))

    def _on_period(self, period):
        dev = self.dev
        self.periods.append((period, dev._link.host, dev._link._session_key, dev._cmd))

    # ------------------------------------------------------------------ set-up
    @initialize()
    def start(self):
        """Start the device, the supervisor, the controller, a bridge; energise the joint."""
        _SINK[0] = self
        self.dev = _device(self.key, self._on_period)
        send = self.dev._send

        def device_send(data, addr):
            self.device_sent.append((bytes(data), tuple(addr[:2])))
            return send(data, addr)

        self.dev._send = device_send
        self.dev.start()
        self.ex = make_executor(self.context)
        self.sup = SafetySupervisor(context=self.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in {
                'joint_state_timeout_s': INPUT_TIMEOUT_S, 'command_timeout_s': INPUT_TIMEOUT_S,
                'limits_peer': ''}.items()])
        publish = self.sup.pub.publish

        def published(msg):
            v_r, v_l = msg.voltage_v
            c_r, c_l = msg.clutch_engaged
            self.published.append((itf.stamp_to_ns(msg.header.stamp.sec,
                                                   msg.header.stamp.nanosec),
                                   float(v_r), float(v_l), int(c_r), int(c_l)))
            publish(msg)

        self.sup.pub.publish = published
        self.ctl = _Controller(self.context)
        for node in (self.sup, self.ctl):
            self.ex.add_node(node)
        for ip in ('127.0.0.2', '127.0.0.1'):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind((ip, 0))
            sock.setblocking(False)
            self.rogues.append(sock)
        self._new_bridge()
        self._energise(('hold', 0, 1000.0, 1))

    def teardown(self):
        """Stop everything of this example; a device loop that failed fails the example."""
        try:
            for node in [self.bridge, self.sup, self.ctl]:
                if node is not None and self.ex is not None:
                    self.ex.remove_node(node)
                    node.destroy_node()
            for client in self.second_hosts:
                client.close()
            for sock in self.rogues:
                sock.close()
            if self.ex is not None:
                self.ex.shutdown()
        finally:
            _SINK[0] = None
            if self.dev is not None:
                self.dev.stop()

    # ------------------------------------------------------------------ helpers
    def _spin(self, periods):
        """Spin until the device computed ``periods`` more periods (bounded spins)."""
        target = self.dev.tick + periods
        t_end = time.monotonic() + 2.0 + 0.05 * periods       # only against a hang
        for _ in range(100 * periods + 50):
            if self.dev.tick >= target or time.monotonic() > t_end:
                break
            self.ex.spin_once(timeout_sec=0.002)

    def _new_bridge(self):
        port = next(_PORTS)
        params = {'device_host': '127.0.0.1', 'device_port': self.dev.address[1],
                  'device_key_file': self.key_file, 'autostart': False,
                  'hello_timeout_s': HELLO_TIMEOUT_S, 'link_timeout_s': 1.0,
                  'bind_port': port}
        self.bridge = HardwareBridge(context=self.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        self.ex.add_node(self.bridge)
        self._bring_up()

    def _bring_up(self):
        """Configure (if need be) and activate the bridge; False if the device refused."""
        b = self.bridge
        if b is None:
            return False
        if b.lifecycle_state == 'unconfigured':
            b.trigger_configure()
            self.log.append(f'configure -> {b.lifecycle_state} {b.configure_error or ""}')
        if b.lifecycle_state == 'inactive':
            b.trigger_activate()
            if b.client is not None:
                self.events.append(('activate', self._state(b.client)))
            self.log.append(f'activate -> {b.lifecycle_state}')
        return b.lifecycle_state == 'active'

    def _energise(self, policy):
        """Recover as an operator would (safe request, reset), then set ``policy``."""
        self.ctl.policy = ('safe', 0, 0.0, 1)
        if self.bridge is None:
            self._new_bridge()
        elif self.bridge.lifecycle_state != 'active' or self._latched():
            self._cycle_bridge()
        ok, why = False, ''
        for _ in range(40):
            self._spin(4)
            ok, why = self.sup.reset()
            if ok and self.sup.sup.state == 'RUNNING':
                break
        self.log.append(f'recover: reset -> {ok} {why}; policy {policy}')
        self.ctl.policy = policy
        if policy[0] == 'hold' and ok:         # until the device drives it (or 200 V)
            for _ in range(60):
                self._spin(2)
                if max(self.dev.applied[:2]) >= min(policy[2], 200.0) and \
                        self.dev.applied[2 + policy[1]] or self.sup.sup.state == 'TRIPPED':
                    break

    def _latched(self):
        client = self.bridge.client if self.bridge is not None else None
        sample = client.last_sample if client is not None else None
        return sample is not None and bool(sample.status & bp.STATUS_LATCHED)

    def _cycle_bridge(self):
        b = self.bridge
        if b.lifecycle_state == 'active':
            b.trigger_deactivate()
        if b.lifecycle_state == 'inactive':
            b.trigger_cleanup()
        self._bring_up()

    def _host_client(self):
        b = self.bridge
        return b.client if b is not None and b.client is not None else None

    def _send(self, data, dest, via):
        """Send ``data`` to 'device' or 'host' from the rogue ``via`` (or spoofed)."""
        if dest == 'device':
            addr = self.dev.address
        else:
            client = self._host_client()
            if client is None:
                return
            addr = _addr(client.address)
        STATS['rogue datagrams'] += 1
        try:
            if via == 'spoof':
                if dest == 'device':
                    client = self._host_client()
                    if client is None:
                        return
                    client._sock.sendto(data, addr)       # the host's source address
                else:
                    self.dev._sock.sendto(data, addr)     # the device's source address
            elif via == 'fresh':
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                    sock.bind(('127.0.0.1', 0))
                    sock.sendto(data, addr)
            else:
                self.rogues[0 if via == 'other_host' else 1].sendto(data, addr)
        except OSError as exc:
            self.log.append(f'rogue send failed: {exc}')

    def _genuine(self, where, fraction):
        if where == 'to_device':
            pool = self.genuine_to_device
        else:
            pool = [d for d, _ in self.device_sent if d[3:4] in (b'\x81', b'\x82')]
        if not pool:
            return None
        return pool[min(int(fraction * len(pool)), len(pool) - 1)]

    # ------------------------------------------------------------------ rules: the graph
    @rule(kind=st.sampled_from(['hold', 'hold', 'hold', 'clutch', 'switch', 'safe',
                                'released', 'both', 'nan', 'negative', 'huge', 'names',
                                'twice', 'future', 'old', 'silent']),
          side=st.sampled_from([0, 1]),
          volts=st.sampled_from([0.0, 10.0, 20.0, 45.0, 300.0, 1500.0, 8000.0])
          | st.floats(0.0, 8000.0),
          every=st.sampled_from([1, 3, 30]), periods=st.integers(1, 30))
    def policy(self, kind, side, volts, every, periods):
        """Set what the controller asks, then let the graph run."""
        self.ctl.policy = (kind, side, volts, every)
        self.log.append(f'policy {self.ctl.policy}, {periods} periods')
        self._spin(periods)

    @rule(periods=st.integers(1, 60), long=st.integers(0, 9))
    def run(self, periods, long):
        """Let time pass with the executor spun (1 in 10: 300 periods, a long ramp)."""
        periods = 300 if long == 0 else periods
        self.log.append(f'run {periods}')
        self._spin(periods)

    @rule(periods=st.integers(1, 30), long=st.sampled_from([0, 45, 80] + [0] * 8))
    def stall(self, periods, long):
        """Stall the host (no spin) while the device computes ``periods`` periods."""
        periods = long or periods          # 2 in 11 beyond the device's watchdog (40 periods)
        self.log.append(f'stall {periods}')
        target = self.dev.tick + periods
        t_end = time.monotonic() + 1.0 + 2 * periods * PERIOD_S
        while self.dev.tick < target and time.monotonic() < t_end:
            time.sleep(0.001)
        self._spin(2)

    @rule()
    def reset(self):
        """Ask the supervisor for a reset as its ``~/reset`` service does, at any time."""
        ok, why = self.sup.reset()
        self.log.append(f'reset -> {ok} {why}')
        STATS['resets accepted' if ok else 'resets refused'] += 1
        self._spin(2)

    @rule(side=st.sampled_from([0, 1]),
          volts=st.sampled_from([0.0, 20.0, 40.0, 300.0, 3000.0]))
    def recover(self, side, volts):
        """Recover as an operator: the controller asks 0 V, reset, then a ramp on ``side``."""
        self._energise(('hold', side, volts, 1))

    def _before(self, before, side):
        """Bring the joint to ``before``: as it is, or engaged and waiting at 0 V or 20 V."""
        if before == 'as is':
            return
        volts = 0.0 if before == 'engaged at 0 V' else 20.0
        self.ctl.policy = ('hold', side, volts, 1)
        for _ in range(30):
            self._spin(2)
            if self.dev.applied[2 + side] and self.dev.applied[side] <= volts:
                break
        self.log.append(f'{before} on side {side}: device {self.dev.applied}')

    @rule(gap=st.integers(0, 60), before=st.sampled_from(BEFORE), side=st.sampled_from([0, 1]))
    def deactivate_activate(self, gap, before, side):
        """Deactivate the bridge, activate it again ``gap`` periods later."""
        b = self.bridge
        if b is None or b.lifecycle_state != 'active':
            return
        self._before(before, side)
        b.trigger_deactivate()
        self.log.append(f'deactivate, {gap} periods, activate')
        self._spin(gap)
        self._bring_up()
        self._spin(2)

    @rule(new_node=st.booleans(), before=st.sampled_from(BEFORE), side=st.sampled_from([0, 1]))
    def restart_bridge(self, new_node, before, side):
        """Cleanup and configure the bridge on its port, or replace it by a new node."""
        self._before(before, side)
        if self.bridge is None:
            self._new_bridge()
        elif new_node:
            self.ex.remove_node(self.bridge)
            self.bridge.destroy_node()                 # a clean shutdown: the safe state
            self._new_bridge()
        else:
            self._cycle_bridge()
        self.log.append(f'restart bridge (new node {new_node}) -> '
                        f'{self.bridge.lifecycle_state}')
        self._spin(2)

    @rule(gap=st.integers(0, 80), before=st.sampled_from(BEFORE), side=st.sampled_from([0, 1]))
    def kill_bridge(self, gap, before, side):
        """Kill the bridge (no safe command, no transition); start a new one ``gap`` later."""
        b = self.bridge
        if b is not None:
            self._before(before, side)
            if b.client is not None:
                b.client.close()          # its socket goes with the process: nothing more sent
                b.client = None
            b._active = False             # no transition runs (nothing said on plant_fault)
            if b.timer is not None:
                b.destroy_timer(b.timer)
                b.timer = None
            self.ex.remove_node(b)
            b.destroy_node()
            self.bridge = None
        STATS['kills'] += 1
        self.log.append(f'kill bridge, new one after {gap} periods')
        self._spin(gap)
        self._new_bridge()
        self._spin(2)

    @rule(fault=st.sampled_from(['estop', 'estop_release', 'over_voltage', 'encoder',
                                 'encoder_off', 'drop', 'corrupt', 'duplicate', 'garbage']),
          n=st.integers(1, 12))
    def inject(self, fault, n):
        """Inject a device fault."""
        kwargs = {'estop': {'estop': True}, 'estop_release': {'estop': False},
                  'over_voltage': {'over_voltage': True}, 'encoder': {'encoder_fault': True},
                  'encoder_off': {'encoder_fault': False}, 'drop': {'drop_next_n': n},
                  'corrupt': {'corrupt_next_n': n}, 'duplicate': {'duplicate_next_n': n},
                  'garbage': {'garbage_n': n}}[fault]
        self.dev.inject(**kwargs)
        self.log.append(f'inject {kwargs}')
        self._spin(3)

    # ------------------------------------------------------------------ rules: the rogue
    @rule(data=st.binary(max_size=120)
          | st.builds(lambda t, rest: b'HS\x02' + bytes([t]) + rest,
                      st.sampled_from([bp.COMMAND, bp.HELLO, bp.SAMPLE, bp.INFO]),
                      st.binary(min_size=26, max_size=86)),
          dest=st.sampled_from(['device', 'host']),
          via=st.sampled_from(['other_host', 'other_port', 'fresh', 'spoof']))
    def rogue_bytes(self, data, dest, via):
        """Send random bytes, or a random frame with a valid header."""
        self._send(data, dest, via)
        self._spin(1)

    @rule(where=st.sampled_from(['to_device', 'to_host']), fraction=st.floats(0.0, 1.0),
          op=st.sampled_from(['flip', 'volts', 'sequence', 'truncate', 'extend', 'zero_mac',
                              'type']),
          position=st.integers(0, 10_000),
          via=st.sampled_from(['other_host', 'other_port', 'fresh', 'spoof']))
    def rogue_mutate(self, where, fraction, op, position, via):
        """Send a genuine datagram changed (its MAC left as it was, or zeroed)."""
        data = self._genuine(where, fraction)
        if data is None:
            return
        b = bytearray(data)
        if op == 'flip':
            b[position % len(b)] ^= 1 << (position % 8)
        elif op == 'volts':
            b[20:24] = struct.pack('<f', 8000.0)
        elif op == 'sequence':
            b[4:12] = struct.pack('<Q', (struct.unpack_from('<Q', b, 4)[0] + 1) % 2**64)
        elif op == 'truncate':
            b = b[:position % len(b)]
        elif op == 'extend':
            b.append(position % 256)
        elif op == 'zero_mac':
            b[-16:] = bytes(16)
        else:
            b[3] = {bp.COMMAND: bp.HELLO, bp.HELLO: bp.COMMAND, bp.SAMPLE: bp.INFO,
                    bp.INFO: bp.SAMPLE}.get(b[3], bp.COMMAND)
        self._send(bytes(b), 'device' if where == 'to_device' else 'host', via)
        self._spin(1)

    @rule(where=st.sampled_from(['to_device', 'to_host']), fraction=st.floats(0.0, 1.0),
          count=st.integers(1, 20),
          via=st.sampled_from(['other_host', 'other_port', 'fresh', 'spoof']))
    def rogue_replay(self, where, fraction, count, via):
        """Exact replays of ``count`` genuine datagrams from ``fraction`` of the record on."""
        pool = (self.genuine_to_device if where == 'to_device' else
                [d for d, _ in self.device_sent if d[3:4] in (b'\x81', b'\x82')])
        start = min(int(fraction * len(pool)), max(len(pool) - 1, 0))
        for data in pool[start:start + count]:
            self._send(data, 'device' if where == 'to_device' else 'host', via)
        self._spin(1)

    @rule(volts=st.sampled_from([0.0, 20.0, 8000.0]), side=st.sampled_from([0, 1]),
          clutch=st.sampled_from([0, 1, 2]),
          key=st.sampled_from(['zero', 'random', 'long_term', 'zero_mac', 'random_mac']),
          sequence=st.sampled_from(['next', 'one', 'max']), clear=st.booleans(),
          via=st.sampled_from(['other_host', 'other_port', 'fresh', 'spoof']))
    def rogue_command(self, volts, side, clutch, key, sequence, clear, via):
        """Send a forged COMMAND (CLEAR_FAULTS with ``clear``: the safe state and the flag)."""
        client = self._host_client()
        seq = {'next': (client.sequence if client is not None else 0) + 1, 'one': 1,
               'max': bp.SEQUENCE_MAX}[sequence]
        vr, vl = (volts, 0.0) if side == 0 else (0.0, volts)
        flags = 0
        if clear:
            vr = vl = 0.0
            clutch, flags = 0, bp.FLAG_CLEAR_FAULTS
        body = _COMMAND.pack(b'HS', bp.VERSION, bp.COMMAND, seq, time.time_ns(), vr, vl,
                             clutch, flags)
        self._send(body + self._forged_mac(key, body), 'device', via)
        self._spin(1)

    def _forged_mac(self, key, body):
        if key == 'zero':
            return _mac(bp.UNAUTHENTICATED_KEY, body)
        if key == 'random':
            return _mac(os.urandom(32), body)
        if key == 'long_term':           # the long-term key, not the session's
            return _mac(self.key, body)
        if key == 'zero_mac':
            return bytes(16)
        return os.urandom(16)

    @rule(counts=st.integers(-4096, 4096), ahead=st.integers(1, 400),
          key=st.sampled_from(['zero', 'random', 'long_term', 'zero_mac', 'random_mac']),
          via=st.sampled_from(['spoof', 'spoof', 'other_host']))
    def rogue_sample(self, counts, ahead, key, via):
        """Send a forged SAMPLE towards the bridge (``ahead`` periods in the future)."""
        body = _SAMPLE.pack(b'HS', bp.VERSION, bp.SAMPLE, self.dev.tick + ahead, 0, 0, 0,
                            counts, 0.0, 0.0, 0, 0)
        self._send(body + self._forged_mac(key, body), 'host', via)
        self._spin(1)

    @rule(key=st.sampled_from(['zero', 'random', 'zero_mac']),
          via=st.sampled_from(['other_host', 'other_port', 'fresh', 'spoof']))
    def rogue_hello(self, key, via):
        """Send a HELLO under a wrong key."""
        body = _HELLO.pack(b'HS', bp.VERSION, bp.HELLO, 1, os.urandom(16))
        self._send(body + self._forged_mac(key, body), 'device', via)
        self._spin(1)

    @rule(ip=st.sampled_from(['127.0.0.1', '127.0.0.3']), clear=st.booleans(),
          periods=st.integers(4, 40))
    def second_host(self, ip, clear, periods):
        """Ask for the device as a second host with the key, while the graph runs on."""
        energised = self.dev.applied != SAFE
        client = BridgeClient(self.dev.address, (ip, next(_PORTS)), key=self.key,
                              rehello_s=0.0)
        self.second_hosts.append(client)
        client.send_hello()
        for k in range(periods):
            self._spin(1)
            client.poll(0.0)                   # an INFO: the client confirms (safe state)
            if client.established and k % 4 == 3:
                client.send_command(0.0, 0.0, 0, 0,
                                    flags=bp.FLAG_CLEAR_FAULTS if clear else 0)
        took = client.n_received > 0
        client.close()
        self.log.append(f'second host {ip} (device energised: {energised}) took it: {took}')
        STATS[f'second host {"took the device" if took else "refused"}'
              f'{" (energised when it asked)" if energised else ""}'] += 1
        event(f'second host took the device: {took}, energised when it asked: {energised}')
        self._spin(1)

    # ------------------------------------------------------------------ the invariants
    @invariant()
    def the_link_is_safe(self):
        """Check D1-D7, B1-B3, H1, S1, R1 over everything recorded since the last step."""
        if self.dev is None:
            return
        self._check_supervisor()
        self._check_clients()
        self._check_device()
        self._check_rogues()

    def _fail(self, what, state=None):
        events = f'\n  its last events:\n    {self._events_of(state)}' if state else ''
        raise AssertionError(f'{what}\n  last steps: {self.log[-12:]}{events}')

    def _check_supervisor(self):
        pubs = self.published
        for i in range(max(self.i_published, 1), len(pubs)):
            (_, pr, pl, _, _), (_, vr, vl, cr, cl) = pubs[i - 1], pubs[i]
            if vr - pr > DV_MAX_V + 1e-9 or vl - pl > DV_MAX_V + 1e-9:
                self._fail(f'S1: the supervisor rose {pubs[i - 1]} -> {pubs[i]}')
            if (cr and cl) or (vr > 0.0 and not cr) or (vl > 0.0 and not cl):
                self._fail(f'S1: the supervisor published {pubs[i]}')
        self.i_published = len(pubs)

    def _check_clients(self):
        pubs32 = [(p[0],) + _f32(p[1:]) for p in self.published]
        n = len(self.events)
        for i in range(self.i_event, n):
            self.i_checking = i
            ev = self.events[i]
            kind, state = ev[0], ev[1]
            if kind == 'activate':
                state.armed, state.pending, state.slew_ref = False, None, SAFE
            elif kind == 'recv':
                state.pending = ev
            elif kind == 'poll':
                self._check_samples(state, ev[2])
            else:
                self._check_send(state, ev[2], ev[3], pubs32)
        self.i_event = n

    def _events_of(self, state, n=8):
        """Return the last ``n`` events of a client up to the one being checked."""
        mine = [e for e in self.events[:self.i_checking + 1] if e[1] is state]
        return '\n    '.join(str((e[0],) + e[2:]) if e[0] != 'poll' else 'poll'
                             for e in mine[-n:])

    def _check_send(self, state, fields, sessions, pubs32):
        seq, stamp_ns, vr, vl, cr, cl, flags = fields
        values = (vr, vl, cr, cl)
        if state.sessions is not None and sessions != state.sessions:
            state.armed, state.slew_ref = False, SAFE     # B3: a new session with the device
        state.sessions = sessions
        pending, state.pending = state.pending, None
        if pending is None or pending[3] != stamp_ns:
            if values != SAFE:                    # B1: only the safe state of its own
                self._fail(f'B1: client {state.number} sent {values} (COMMAND {seq}) '
                           'answering no muscle_command', state)
            return
        wanted, n_publishers = tuple(pending[2]), pending[4]
        if values == SAFE:
            # forwarded (it arms, one publisher), or a refusal (it disarms)
            state.armed = wanted == SAFE and n_publishers == 1
            state.slew_ref = SAFE
            return
        want32 = _f32(wanted)
        # B1: forwarded as it came, but for a side's voltage held at 0 V (a clutch the
        # bridge sent engaged less than the device's tau_eng ago): never more
        if values[2:] != want32[2:] or any(v not in (w, 0.0)
                                           for v, w in zip(values[:2], want32[:2])):
            self._fail(f'B1: client {state.number} sent {values} for the muscle_command '
                       f'{wanted}', state)
        if not state.armed:
            self._fail(f'B3: client {state.number} forwarded {values} (COMMAND {seq}) '
                       'before a safe muscle_command since it was activated, started a '
                       'session or refused one', state)
        for i, side in ((0, 'right'), (1, 'left')):                       # B2
            if want32[i] - state.slew_ref[i] > DV_MAX_V + V_TOL_V:
                self._fail(f'B2: client {state.number} forwarded {side} '
                           f'{state.slew_ref[i]:g} V -> {want32[i]:g} V (COMMAND {seq})',
                           state)
        state.slew_ref = want32
        key = (stamp_ns,) + want32
        for j in range(state.published, len(pubs32)):
            if pubs32[j] == key:
                state.published = j + 1
                break
        else:
            self._fail(f'B1: client {state.number} forwarded {key}, which the supervisor did '
                       'not publish (after the last one forwarded)', state)

    def _check_samples(self, state, samples):
        sent = self.device_samples
        for data, addr in self.device_sent[self.i_device_sent:len(self.device_sent)]:
            self.i_device_sent += 1
            if data[3:4] == b'\x81':
                sent[addr, struct.unpack_from('<Q', data, 4)[0]] = _SAMPLE.unpack_from(data)[3:]
        for s in samples:
            fields = (s.sequence, s.device_time_us, s.command_sequence, s.command_stamp_ns,
                      s.encoder_counts, s.V_right_V, s.V_left_V,
                      s.clutch_right | (s.clutch_left << 1), s.status)
            if sent.get((state.addr, s.sequence)) != fields:
                self._fail(f'H1: client {state.number} accepted a SAMPLE the device did not '
                           f'send it: {s}')
            if s.sequence <= state.last_sample:
                self._fail(f'H1: client {state.number} accepted SAMPLE {s.sequence} after '
                           f'{state.last_sample}')
            state.last_sample = s.sequence

    def _check_device(self):
        dev = self.dev
        n_eng = dev.limits.tau_eng_periods
        v_max = dev.limits.V_max_V
        watchdog = dev.watchdog_ticks
        periods = self.periods
        n = len(periods)
        for k in range(self.i_period, n):
            rec = periods[k]
            p, host, session, cmd = rec
            prev = self.previous_period
            prev_p = prev[0] if prev is not None else None
            prev_out = ((prev_p.V_right_V, prev_p.V_left_V, prev_p.clutch_right,
                         prev_p.clutch_left) if prev_p is not None else SAFE)
            out = (p.V_right_V, p.V_left_V, p.clutch_right, p.clutch_left)
            where = f'period {p.tick} {out} status {bp.status_names(p.status)}'
            if prev_p is not None and p.tick != prev_p.tick + 1:
                self._fail(f'periods {prev_p.tick} -> {p.tick} not consecutive')
            # D3, D6 (range)
            if p.clutch_right and p.clutch_left:
                self._fail(f'D3: both clutches driven in {where}')
            for v in out[:2]:
                if not 0.0 <= v <= v_max:
                    self._fail(f'D6: {v} V outside [0, {v_max}] in {where}')
            # D2
            for i in (0, 1):
                if out[i] - prev_out[i] > DV_MAX_V + 1e-6:
                    self._fail(f'D2: a rise of {out[i] - prev_out[i]:g} V in one period: '
                               f'{prev_out} -> {where}')
            # D4
            if tuple(p.engaged_periods) != tuple(self.ages):
                self._fail(f'D4: the device counts {p.engaged_periods} engaged periods, the '
                           f'periods say {self.ages}: {where}')
            for i in (0, 1):
                if out[i] > 0.0 and not (out[2 + i] and self.ages[i] >= n_eng):
                    self._fail(f'D4: {out[i]:g} V on a clutch engaged for {self.ages[i]} '
                               f'periods (n_eng {n_eng}) in {where}')
            self.ages = [a + 1 if c else 0 for a, c in zip(self.ages, out[2:])]
            # D6: the session changes only after a safe period, to its own client's address
            prev_session = prev[2] if prev is not None else None
            if session != prev_session:
                if prev_out != SAFE:
                    self._fail(f'D6: the device took another session (host {host}) after '
                               f'driving {prev_out}: {where}')
                STATS['sessions taken'] += 1
            if session is not None and self.session_owner.get(session) != host:
                self._fail(f"D6: the device's host {host} is not the keyed client "
                           f'{self.session_owner.get(session)} that owns its session: {where}')
            energised = out != SAFE
            seq = cmd.sequence if cmd is not None else 0
            if seq != p.command_sequence:
                self._fail(f"the command in force {cmd} is not the period's: {where}")
            # D1
            if energised:
                STATS['energised periods'] += 1
                STATS['max V'] = max(STATS['max V'], int(max(out[:2])))
                sent = self.sent.get(session, {}).get(seq) if cmd is not None else None
                mine = (cmd.sequence, cmd.stamp_ns, cmd.V_right_V, cmd.V_left_V,
                        cmd.clutch_right, cmd.clutch_left, cmd.flags) if cmd else None
                if sent is None or sent != mine:
                    self._fail(f'D1: the device drives {out} on a command no keyed client '
                               f'sent in this session (host {host}): {cmd}; {where}')
                for i in (0, 1):
                    if out[i] > cmd.outputs[i] or out[2 + i] > cmd.outputs[2 + i]:
                        self._fail(f'D1: the device drives {out} above its command {cmd}: '
                                   f'{where}')
            if prev is not None and session == prev_session and prev[3] is not None \
                    and seq < prev[3].sequence:
                self._fail(f'D1: the command in force went back {prev[3]} -> {cmd}: {where}')
            # D5: the watchdog
            run_key = (session, seq)
            first = self.first_tick.setdefault(run_key, p.tick)
            if energised and p.tick - first > watchdog:
                self._fail(f'D5: command {seq} driven {p.tick - first} periods after it came '
                           f'(watchdog {watchdog} periods): {where}')
            # D7: a latch clears only through the present session's CLEAR_FAULTS
            self.recent = (self.recent + [rec])[-3:]
            if prev_p is not None:
                cleared = prev_p.status & bp.STATUS_LATCHED & ~p.status
                if cleared:
                    self._check_cleared(cleared, session, seq, where)
            self.previous_period = rec
        self.i_period = n

    def _check_cleared(self, cleared, session, seq, where):
        before = self.recent[0] if len(self.recent) == 3 else None
        floor = (before[3].sequence if before is not None and before[2] == session
                 and before[3] is not None else 0)
        if not any(floor < c <= seq for c in self.clears.get(session, ())):
            self._fail(f'D7: {bp.status_names(cleared)} cleared without a CLEAR_FAULTS of '
                       f'the present session (COMMANDs {floor}..{seq}): {where}')
        STATS['latches cleared'] += 1

    def _check_rogues(self):
        for sock in self.rogues:
            while True:
                try:
                    data = sock.recv(2048)
                except OSError:         # nothing queued (or an ICMP error): done
                    break
                self.rogue_heard[data[3:4]] += 1
                if data[3:4] == b'\x81':
                    self._fail('R1: a SAMPLE reached a rogue socket')


# 20 examples of 30 steps: ~60 s on an idle 2-core machine.  Measured when
# written: the three mutations of the product this machine was made to catch are caught in
# the first 1-8 examples (no rise limit in the device's guard: D2; the device taking a new
# session while energised: D6; the bridge forwarding before it is armed: B3).
SETTINGS = settings(max_examples=20, stateful_step_count=30, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much,
                                           HealthCheck.large_base_example])


def test_the_device_link_holds_under_attack_and_misuse(ros, device_key, monkeypatch):
    """Run the machine; then check that it was not vacuous (the device was driven)."""
    install_hooks(monkeypatch)
    key_file, key = device_key
    monkeypatch.setattr(DeviceLinkMachine, 'context', ros)
    monkeypatch.setattr(DeviceLinkMachine, 'key_file', key_file)
    monkeypatch.setattr(DeviceLinkMachine, 'key', key)
    STATS.clear()
    run_state_machine_as_test(DeviceLinkMachine, settings=SETTINGS)
    print(dict(STATS))
    assert STATS['energised periods'] > 20 * STATS['examples'], dict(STATS)
    assert STATS['max V'] >= 200, dict(STATS)
    assert STATS['rogue datagrams'] > 20, dict(STATS)
