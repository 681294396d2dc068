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
``hardware_bridge``: the ``joint_sim`` topic interface for a real rig, over UDP.

Speaks the datagram protocol of :mod:`hasel_ssm_ros.device.protocol` with the DAQ /
microcontroller that reads the encoder and drives the HV amplifiers and clutches: every
``muscle_command`` becomes a COMMAND datagram (voltages in V, clutch bits, the stamp of the
joint sample it answers); every SAMPLE the device sends becomes a ``joint_states`` message
(angle in rad from the encoder counts and the device's ``counts_per_rev``), stamped with the
node clock when it was received.  Every datagram is authenticated (HMAC-SHA256 under the key
of ``device_key_file``, bound to a session; ``doc/protocol.md``): forged, replayed, malformed
or out-of-order datagrams are counted and dropped by the client; a malformed
``muscle_command`` is ignored and counted.  A sample whose status says the device's outputs
are off (watchdog, e-stop, over-voltage, its own limits) is logged; the device itself
de-energises on a command timeout and refuses commands that break its own limits (LIMIT).

A fault the device reports (ESTOP, OVER_VOLTAGE, ENCODER_FAULT, LIMIT, and WATCHDOG once the
device had been commanded) goes out on ``plant_fault`` (``hasel_ssm_interfaces/PlantFault``: the
status names and the raw status bits) on the first faulty sample and every 100 ms while it
lasts; the safety supervisor trips on it.

The device protocol is the antagonistic joint's (two muscle channels, two clutch bits, an
encoder angle in rad): with ``muscles: single`` the node refuses to start (one line, status
2).  Mapping the muscle onto the right channel would send a clutch bit to a rig that has no
clutch and publish an encoder angle where the graph expects a stroke in m; a single-muscle
rig needs its own protocol fields (a displacement sensor, one channel).

It is a managed node (:class:`~hasel_ssm_ros.nodes.lifecycle.ManagedNode`): *configure* reads
the key from ``device_key_file`` (refused, naming the file and its mode, if others may read or
write it, if it is short or missing; no key file: refused unless
``allow_unauthenticated_link``), opens the socket and sets up a session: HELLO, the device's
INFO within ``hello_timeout_s``, then a safe COMMAND with CLEAR_FAULTS (the device clears its
latched faults at 0 V) that the device acknowledges; it refuses a device whose own limits
(INFO) are looser than ``voltage_max_v`` / ``voltage_step_max_v``.  Any of these failing is a
FAILURE naming the address and the cause: the node stays unconfigured and *configure* can be
asked again.  Once configured its SAMPLEs are read and published (after
``hello_timeout_s`` of silence the client offers the device a new session: a device restart
recovers); *activate* forwards ``muscle_command`` to the device; *deactivate* sends one safe
COMMAND (0 V, clutches released) at once and forwards nothing more (dropped commands are
counted); *cleanup* and *shutdown* send the safe COMMAND (when active) and close the socket.
With ``autostart`` (default true) it configures and activates itself at start.

Every ``diagnostics_period_s`` it publishes ``/diagnostics`` (``<node>: device``): link up (a
SAMPLE within ``link_timeout_s``), the round-trip latency (a COMMAND sent until the first
SAMPLE that echoes its sequence: the last and the largest since the previous status), the
loss (sequence numbers skipped over those expected), the device status bits and the lifecycle
state; OK when active with the link up and no status bit, WARN while unconfigured or inactive
(or with WATCHDOG, OVERRUN, RX_ERROR), ERROR for a link down once configured, a failed
configure (its cause), or a fault bit (and never better than WARN on an unauthenticated link,
below).

Its own interlocks (defence in depth: it does not trust the graph, nor the supervisor alone),
checked on every ``muscle_command`` while active; a command refused is replaced by the safe
COMMAND (the device de-energises at once):

* one commander: while ``muscle_command`` has more than one publisher in the graph, every
  command is refused, and ``plant_fault`` says ``SECOND_PUBLISHER`` while it lasts;
* the plant's command interlock (``plant.joint.command_interlock``, as ``joint_sim``'s): both
  clutches, a voltage outside ``[0, voltage_max_v]``, voltage on a released side;
* its own slew memory: a rise of more than ``voltage_step_max_v`` over the last command it
  took is refused (``SLEW: ...`` on ``plant_fault``, once);
* no voltage on a clutch it sent engaged less than the device's ``tau_eng`` and two device
  periods ago (bridge clock; a host stall would deliver the engaging and the first energised
  command together, which the device refuses and latches as LIMIT); the voltage follows once
  that time has passed, slewed up from 0 V by the device;
* armed only by a safe command: after *activate*, a new session (a device restart), a refusal,
  outputs the device switched off after it was armed, or a gap between two commands longer
  than the device's command watchdog (a host stall), nothing energised is forwarded until
  the commander sends the safe state (0 V, clutches released); energised commands before
  that are replaced and ``plant_fault`` says ``LINK_RESTARTED`` while they last (the device is
  at the safe state, not at those commands: the supervisor trips, sends the safe state, and
  ramps from 0 V after a reset).

*deactivate* (and cleanup, shutdown, error) says ``BRIDGE_INACTIVE`` on ``plant_fault``: the
commands are no longer forwarded.  When the lasting faults are gone an empty ``plant_fault``
says so, so that the supervisor's reset need not wait for them to age.

With ``allow_unauthenticated_link`` (no key file) the status is never better than WARN and a
WARN goes to the log every 10 s: anyone who can send to the device can command it then.
"""

import math
import time

from hasel_ssm_interfaces.msg import PlantFault
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.device.client import BridgeClient, LinkError
from hasel_ssm_ros.device.keys import KeyFileError, load_key
from hasel_ssm_ros.device.protocol import (DEFAULT_COUNTS_PER_REV, float32, ProtocolError,
                                           sequence_delta,
                                           STATUS_ENCODER_FAULT, STATUS_ESTOP, STATUS_LATCHED,
                                           STATUS_LIMIT, status_names, STATUS_OVER_VOLTAGE,
                                           STATUS_WATCHDOG)
from hasel_ssm_ros.nodes.common import (barrier_of, control_publisher, declare, Diagnostics,
                                        ERROR, guarded_timer, joint_state, OK, ParamGuard,
                                        publishers_of, RejectCounter, run, subscribe_muscles,
                                        WARN)
from hasel_ssm_ros.nodes.lifecycle import ManagedNode
from hasel_ssm_ros.nodes.realtime import declare_realtime
from hasel_ssm_ros.nodes.shared_limits import declare_layout, declare_shared_limits
from hasel_ssm_ros.plant.joint import command_interlock
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState

#: Status bits reported on ``plant_fault`` (WATCHDOG only after a sample without it).
FAULT_BITS = STATUS_ESTOP | STATUS_OVER_VOLTAGE | STATUS_ENCODER_FAULT | STATUS_LIMIT

#: Period in s of the WARN (log and /diagnostics) while the device link is unauthenticated.
UNAUTHENTICATED_WARNING_PERIOD_S = 10.0

#: Sent COMMAND sequences remembered for the round-trip latency.
MAX_PENDING_COMMANDS = 1000

#: The device's safe command: 0 V on both muscles, both clutches released.
SAFE = (0.0, 0.0, 0, 0)

#: plant_fault names of the bridge's own (the others are the device's status names).
LINK_RESTARTED = 'LINK_RESTARTED'    # the device is at the safe state, not at the commands
BRIDGE_INACTIVE = 'BRIDGE_INACTIVE'  # deactivated (or closed): commands are not forwarded
SECOND_PUBLISHER = 'SECOND_PUBLISHER'
NOT_ARMED = 'NOT_ARMED'              # energised before a safe command (replaced, not reported)

#: Float32 rounding of the voltages on the wire, in V, allowed in the slew check.
SLEW_TOLERANCE_V = 1e-3


class HardwareBridge(ManagedNode):
    """The hardware bridge node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters; autostart (configure: open the socket, greet the device)."""
        super().__init__('hardware_bridge', **kwargs)
        declare_realtime(self)   # realtime_priority, lock_memory
        shared = declare_shared_limits(self, 'joint_name', 'voltage_max_v', 'voltage_step_max_v')
        self.joint_name = shared['joint_name']
        self.V_max_V = shared['voltage_max_v']
        self.dV_max_V = shared['voltage_step_max_v']
        self.muscles, self.output_unit = declare_layout(self)
        if self.muscles != itf.ANTAGONISTIC:
            raise ValueError(f'parameter muscles is {self.muscles!r}, but the device protocol '
                             '(doc/protocol.md) drives an antagonistic joint (two muscles, two '
                             'clutches, an encoder angle): hardware_bridge needs muscles: '
                             'antagonistic')
        self.host = declare(self, 'device_host', '127.0.0.1', 'IPv4 address of the DAQ',
                            read_only=True)
        self.port = declare(self, 'device_port', 47800, 'UDP port of the DAQ', 1, 65535,
                            read_only=True)
        self.bind_port = declare(self, 'bind_port', 0, 'local UDP port (0 = any)', 0, 65535,
                                 read_only=True)
        self.poll_s = declare(self, 'poll_period_s', 0.0005, 'socket polling period in s',
                              1e-5, 0.1, read_only=True)
        self.hello_timeout_s = declare(
            self, 'hello_timeout_s', 1.0, 'configure waits this long in s for the device to '
            'answer HELLO (no answer: configure fails)', 0.01, 60.0, read_only=True)
        self.link_timeout_s = declare(
            self, 'link_timeout_s', 0.1, 'link down (diagnostics ERROR) after this long in s '
            'without a SAMPLE', 1e-3, 60.0, read_only=True)
        diag_s = declare(self, 'diagnostics_period_s', 1.0, 'period in s of the device status '
                         'on /diagnostics', 0.05, 60.0, read_only=True)
        self.key_file = declare(
            self, 'device_key_file', '', 'file holding the device link key K (hex text, >= 32 '
            'bytes, readable by its owner only; doc/protocol.md#keys), read at every configure; '
            "'' = none: configure refuses unless allow_unauthenticated_link", read_only=True)
        self.allow_unauthenticated = declare(
            self, 'allow_unauthenticated_link', False, 'without a device_key_file, talk to the '
            'device with the well-known all-zero key (anyone on the link can command it: a bench '
            'on a private cable only); WARN every 10 s on the log and /diagnostics',
            read_only=True)
        self.declare_autostart()
        ParamGuard(self)                  # every parameter is read-only; use_sim_time too
        self.counts_per_rev = DEFAULT_COUNTS_PER_REV
        self.client = None
        self._names = itf.muscle_names(self.joint_name, self.muscles)
        self.reject = RejectCounter(self)
        self.n_outputs_off = 0
        self.n_dropped_inactive = 0
        self._active = False
        self._armed = False            # a safe command came since the device went safe
        self._armed_seq = None         # the sequence of the COMMAND sent when it armed
        self._unarmed = False          # energised commands came while not armed
        self._sessions = 0             # the client's sessions when last looked at
        self._n_publishers = 0         # publishers on muscle_command at the last command
        self._sent_cmd = SAFE          # the last command sent to the device
        self._sent_s = None            # monotonic s it was sent
        self._slew_ref = SAFE          # the last command taken from the commander (slew memory)
        self._engaged_s = [-math.inf, -math.inf]   # monotonic s each clutch was sent engaged
        self.n_held = 0                # commands whose voltage waited for a young clutch
        self._refusal = None           # the bridge's own refusal to report (one-shot)
        self._faults = ()              # the lasting faults last reported
        self._commanded = False        # a sample without WATCHDOG was seen while active
        self.n_refused = 0             # commands the bridge's own interlocks replaced
        self._fault_sent_ns = None
        self._device_bits = 0
        self._device_status = 0
        self._last_stamp_ns = 0
        self._sent = {}                 # COMMAND sequence -> monotonic send time
        self._latency = (None, None)    # (last, largest since the last status) in s
        self._last_rx = None            # monotonic time of the last SAMPLE
        self._loss0 = (0, 0)            # (received, lost) at the last status
        self.configure_error = None
        self.timer = None
        self.pub = control_publisher(self, JointState, itf.TOPIC_JOINT_STATES)
        self.fault_pub = control_publisher(self, PlantFault, itf.TOPIC_PLANT_FAULT)
        self.diag = Diagnostics(self, 'device', self.joint_name)
        self._command_topic = self.resolve_topic_name(itf.TOPIC_MUSCLE_COMMAND)
        self._command_sub = subscribe_muscles(self, itf.TOPIC_MUSCLE_COMMAND, self._names,
                                              self._on_command, self.reject)
        guarded_timer(self, diag_s, self.publish_diagnostics,
                      clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.n_unauthenticated_warnings = 0
        if self.unauthenticated:
            guarded_timer(self, UNAUTHENTICATED_WARNING_PERIOD_S, self._warn_unauthenticated,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        barrier_of(self).on_error = self._on_callback_error
        self.start_up()

    @property
    def unauthenticated(self) -> bool:
        """Return whether the device link is unauthenticated: no key file, and allowed."""
        return not self.key_file and self.allow_unauthenticated

    def _warn_unauthenticated(self):
        """WARN on the log and /diagnostics that anyone on the link can command the device."""
        self.n_unauthenticated_warnings += 1
        self.get_logger().warning(
            f'UNAUTHENTICATED device link to {self.host}:{self.port} '
            '(allow_unauthenticated_link: true, no device_key_file): anyone who can send to it '
            'can command the muscles; for a bench on a private cable only')
        self.publish_diagnostics()

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state):
        """Open the socket, send HELLO, wait for the device's INFO; start reading SAMPLEs."""
        ret = self.transition('configure', self._configure)
        self.publish_diagnostics()
        return ret

    def _configure(self):
        self._close()
        where = f'{self.host}:{self.port}'
        try:
            key = self._link_key()
        except KeyFileError as exc:
            self.configure_error = str(exc)
            return self.configure_error
        try:
            client = BridgeClient((self.host, self.port), ('0.0.0.0', self.bind_port), key=key,
                                  rehello_s=self.hello_timeout_s)
        except (OSError, ValueError) as exc:
            self.configure_error = f'cannot open the UDP socket for the device at {where}: {exc}'
            return self.configure_error
        del key
        try:
            # HELLO, the device's INFO, a safe COMMAND with CLEAR_FAULTS that it acknowledges
            info = client.open_session(self.hello_timeout_s, clear_faults=True)
        except LinkError as exc:
            client.close()
            self.configure_error = (f'{"no device" if exc.kind == "silent" else "device"} at '
                                    f'{where}: {exc}')
            return self.configure_error
        mismatch = self._limits_mismatch(info)
        if mismatch is not None:
            client.close()
            self.configure_error = f'device at {where}: {mismatch}'
            return self.configure_error
        if info.status & STATUS_LATCHED:
            self.get_logger().warning(
                f'configure cleared the latched device faults '
                f'{",".join(status_names(info.status & STATUS_LATCHED))} (CLEAR_FAULTS at 0 V)')
        if self.unauthenticated:
            self._warn_unauthenticated()
        self.client = client
        self._sessions = client.n_sessions
        self.counts_per_rev = info.counts_per_rev
        self.configure_error = None
        self._commanded = False
        self._last_rx = None
        self._loss0 = (0, 0)
        self.timer = guarded_timer(self, self.poll_s, self._poll)
        return None

    def _link_key(self):
        """Return the link key from ``device_key_file`` (None: unauthenticated, if allowed)."""
        if self.key_file:
            return load_key(self.key_file)
        if self.allow_unauthenticated:
            return None
        raise KeyFileError('no device key: set device_key_file to the key file shared with the '
                           'device (doc/protocol.md#keys), or allow_unauthenticated_link: true '
                           'for a bench on a private cable')

    def _limits_mismatch(self, info):
        """
        Return why the device's own limits (its INFO) are looser than this graph's, or None.

        ``V_max_V`` must not be above ``voltage_max_v``, ``dV_max_V`` (per period) not above
        ``voltage_step_max_v`` (per sample, one SAMPLE a period).  Tighter limits are logged
        (WARN): the device latches LIMIT when a command goes beyond them.
        """
        for name, device, mine, param in (
                ('V_max_V', info.V_max_V, self.V_max_V, 'voltage_max_v'),
                ('dV_max_V', info.dV_max_V, self.dV_max_V, 'voltage_step_max_v')):
            if device > float32(mine):
                return (f"the device's {name} {device:g} V is above this bridge's {param} "
                        f"{mine:g} V: the device's own limits must not be looser than the "
                        f"graph's (set {param} to {device:g} or configure the device)")
            if device < float32(mine):
                self.get_logger().warning(
                    f"the device's {name} {device:g} V is below {param} {mine:g} V: a command "
                    f"beyond it latches the device's LIMIT fault")
        return None

    def on_activate(self, state):
        """Forward muscle_command to the device from now on, once a safe command has come."""
        def step():
            self._active = True
            self._disarm()
        ret = self.transition('activate', step)
        self.publish_diagnostics()
        return ret

    def on_deactivate(self, state):
        """Send the safe COMMAND now; forward nothing more."""
        ret = self.transition('deactivate', self._stop_commanding)
        self.publish_diagnostics()
        return ret

    def on_cleanup(self, state):
        """Close the socket."""
        ret = self.transition('cleanup', self._close)
        self.publish_diagnostics()
        return ret

    def on_shutdown(self, state):
        """Send the safe COMMAND (if active), close the socket."""
        return self.transition('shutdown', self._close)

    def on_error(self, state):
        """Send the safe COMMAND (if active), close the socket (the node ends unconfigured)."""
        return self.transition('error processing', self._close)

    def _stop_commanding(self):
        """Send one safe COMMAND (0 V, clutches released) if active; stop forwarding."""
        was_active = self._active
        self._n_publishers = 0
        if self._active and self.client is not None:
            self._active = False
            self._send(*SAFE, self._last_stamp_ns)
        self._active = False
        self._disarm()
        self._commanded = False     # the device's watchdog is expected now, not a fault
        if was_active:              # the plant no longer follows muscle_command
            self._publish_fault((BRIDGE_INACTIVE,), 0)

    def _on_callback_error(self, what, exc):
        """Command the device safe and disarm: a callback failed half-way (the barrier saw it)."""
        self._disarm()
        if self._active and self.client is not None:
            self._send(*SAFE, self._last_stamp_ns)

    def _disarm(self):
        """Forget the slew memory (the device is safe): nothing energised before a safe command."""
        self._armed = False
        self._armed_seq = None
        self._slew_ref = SAFE

    def _close(self):
        self._stop_commanding()
        if self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = None
        if self.client is not None:
            self.client.close()
            self.client = None

    # ------------------------------------------------------------------ data
    def _send(self, V_right_V, V_left_V, clutch_right, clutch_left, stamp_ns):
        seq = self.client.send_command(V_right_V, V_left_V, clutch_right, clutch_left,
                                       stamp_ns=stamp_ns)
        self._sent_cmd = (V_right_V, V_left_V, clutch_right, clutch_left)
        self._sent_s = time.monotonic()
        self._sent[seq] = time.monotonic()
        while len(self._sent) > MAX_PENDING_COMMANDS:
            del self._sent[next(iter(self._sent))]

    def _command_publishers(self) -> int:
        """Return the number of publishers on muscle_command in the graph (DDS, any QoS)."""
        return self.count_publishers(self._command_topic)

    def _on_command(self, cmd, stamp):
        if not self._active or self.client is None:
            self.n_dropped_inactive += 1
            return
        stamp_ns = itf.stamp_to_ns(stamp.sec, stamp.nanosec)
        wanted = (cmd.V_right_V, cmd.V_left_V, cmd.clutch_right, cmd.clutch_left)
        if self._armed and self._watchdog_may_have_expired():
            self._disarm()             # the device is safe by now: ramp from 0 V again
        refusal = self._interlock(wanted)
        if refusal is None:
            if wanted == SAFE and not self._armed:     # the commander knows the device is safe
                self._armed = True
                self._unarmed = False
            self._slew_ref = wanted
            wanted = self._hold_young_clutches(wanted)
        else:
            self.n_refused += 1
            self._disarm()
            if refusal == NOT_ARMED:       # reported as LINK_RESTARTED while it lasts
                self._unarmed = True
            else:
                if not refusal.startswith(SECOND_PUBLISHER):   # that one is a lasting fault
                    self._refusal = refusal
                self.get_logger().error(f'command refused, device safe state: {refusal}',
                                        throttle_duration_sec=2.0)
            wanted = SAFE
        try:
            self._send(*wanted, stamp_ns)
        except ProtocolError as exc:
            self.reject(itf.TOPIC_MUSCLE_COMMAND, str(exc))
            return
        if self._armed and self._armed_seq is None:
            self._armed_seq = self.client.sequence
        self._last_stamp_ns = max(self._last_stamp_ns, stamp_ns)
        self._update_faults()

    def _interlock(self, cmd):
        """
        Return why the bridge does not forward ``cmd`` (it sends the safe state), or None.

        Its own limits, whoever sent the command: one publisher on muscle_command, the
        plant's command interlock (``plant.joint.command_interlock``: both clutches, a voltage
        outside [0, V_max], voltage on a released side), no energised command before a safe
        one since the device went safe (``NOT_ARMED``: after activate, a device fault or a
        refusal), and no rise of more than ``voltage_step_max_v`` over the commander's last
        command taken (what the device gets is at most that: :meth:`_hold_young_clutches`).
        """
        n_pub = self._n_publishers = self._command_publishers()
        if n_pub > 1:
            return (f'{SECOND_PUBLISHER}: {n_pub} publishers on muscle_command '
                    f'({", ".join(publishers_of(self, self._command_topic))})')
        if cmd == SAFE:
            return None
        fault = command_interlock(*cmd, self.V_max_V)
        if fault is not None:
            return fault
        if not self._armed:
            return NOT_ARMED
        for side, v, v_ref in (('right', cmd[0], self._slew_ref[0]),
                               ('left', cmd[1], self._slew_ref[1])):
            if v - v_ref > self.dV_max_V + SLEW_TOLERANCE_V:
                return (f'SLEW: {side} muscle {v_ref:.1f} V -> {v:.1f} V in one command '
                        f'(> voltage_step_max_v {self.dV_max_V:g} V)')
        return None

    def _watchdog_may_have_expired(self) -> bool:
        """
        Tell whether the device's command watchdog may have expired since the last COMMAND.

        After a host stall longer than the watchdog the device drives the safe state, yet the
        commands queued during the stall may reach the bridge before the samples that say
        so: forwarded, the first energised one would be a voltage on a released clutch, which
        the device refuses and latches (LIMIT).  So a gap since the last COMMAND of more than
        the device's watchdog less one of its periods disarms the bridge first.
        """
        info = self.client.device_info
        if info is None or self._sent_s is None:
            return False
        return time.monotonic() - self._sent_s > (info.watchdog_us - info.period_us) * 1e-6

    def _hold_young_clutches(self, cmd):
        """
        Return ``cmd`` with no voltage on a clutch the bridge sent engaged too recently.

        The device gives no voltage to a clutch it has driven engaged for less than its
        ``tau_eng`` and latches LIMIT if asked to.  The supervisor waits ``tau_eng`` on the
        joint samples' stamps, but a host that stalls after a sample and before its engaging
        command delivers that command and the first energised one together.  So the bridge
        holds the voltage of a side (0 V, the safe direction) until the device's ``tau_eng``
        and two of its periods have passed on the bridge's clock since it sent the engaging
        command; the device's slew limit then brings the voltage up from 0 V.
        """
        now_s = time.monotonic()
        volts = [cmd[0], cmd[1]]
        info = self.client.device_info
        hold_s = (info.tau_eng_us + 2 * info.period_us) * 1e-6 if info is not None else 0.0
        for i in (0, 1):
            if cmd[2 + i] and not self._sent_cmd[2 + i]:
                self._engaged_s[i] = now_s
            if cmd[2 + i] and volts[i] > 0.0 and now_s - self._engaged_s[i] < hold_s:
                volts[i] = 0.0
        if volts[0] != cmd[0] or volts[1] != cmd[1]:
            self.n_held += 1
        return (volts[0], volts[1], cmd[2], cmd[3])

    def _poll(self):
        if self.client is None:
            return
        samples = self.client.poll()
        if self.client.n_sessions != self._sessions:     # a new session: the device restarted
            self._sessions = self.client.n_sessions      # (or was silent), it is at 0 V
            self._disarm()
        info = self.client.device_info
        if info is not None:
            self.counts_per_rev = info.counts_per_rev
        now = time.monotonic()
        for s in samples:
            self._last_rx = now
            sent = self._sent.pop(s.command_sequence, None)
            if sent is not None:
                last, largest = now - sent, self._latency[1]
                self._latency = (last, last if largest is None else max(largest, last))
            if s.outputs_off:
                self.n_outputs_off += 1
                if self._armed and sequence_delta(s.command_sequence, self._armed_seq) >= 0:
                    self._disarm()      # it went safe after it was armed: ramp from 0 V again
                self.get_logger().warning(f'device outputs off: {", ".join(s.status_names)}',
                                          throttle_duration_sec=2.0)
            self._report_fault(s.status)
            theta = s.angle_rad(self.counts_per_rev)
            self.pub.publish(joint_state(self.get_clock().now().to_msg(), [self.joint_name],
                                         [theta]))

    def _report_fault(self, status: int):
        bits = status & FAULT_BITS
        if status & STATUS_WATCHDOG:
            if self._commanded and self._active:
                bits |= STATUS_WATCHDOG
        elif self._active:
            self._commanded = True
        self._device_bits = bits
        self._device_status = status
        self._update_faults()

    def _update_faults(self):
        """
        Publish the lasting faults: at once when they change, every 100 ms while they last.

        Lasting: the device's fault bits (and WATCHDOG once commanded while active), a
        second publisher on muscle_command, and ``LINK_RESTARTED`` while energised commands
        come before a safe one since the device went safe (after activate, a device fault,
        a refusal); the bridge's other refusals are reported once each.
        When the last fault is gone an empty ``plant_fault`` says so (the supervisor's reset
        need not wait).
        """
        faults = list(status_names(self._device_bits))
        if self._active and self._n_publishers > 1:    # as the last command found it
            faults.append(SECOND_PUBLISHER)
        if self._active and self._unarmed:
            faults.append(LINK_RESTARTED)
        refusal, self._refusal = self._refusal, None
        faults = tuple(faults)
        now_ns = self.get_clock().now().nanoseconds
        if faults:
            due = (faults != self._faults or self._fault_sent_ns is None
                   or not 0 <= now_ns - self._fault_sent_ns < 100_000_000)
            if due or refusal is not None:
                self._fault_sent_ns = now_ns
                self._publish_fault(faults + ((refusal,) if refusal else ()),
                                    self._device_status)
        elif refusal is not None:
            self._publish_fault((refusal,), self._device_status)
        elif self._faults:                    # all clear
            self._fault_sent_ns = None
            self._publish_fault((), self._device_status)
        self._faults = faults

    def _publish_fault(self, faults, status: int):
        msg = PlantFault(**itf.encode_plant_fault(faults, status))
        msg.header.stamp = self.get_clock().now().to_msg()
        self.fault_pub.publish(msg)

    def device_status(self):
        """
        Return ``(level, message, values)`` of the device status (see the module docstring).

        The largest latency and the loss are over the time since the previous call.
        """
        state = self.lifecycle_state
        client = self.client
        values = [('lifecycle_state', state), ('device', f'{self.host}:{self.port}')]
        if client is None:
            if self.configure_error:
                return ERROR, f'configure failed: {self.configure_error}', values
            return WARN, f'{state}: no link to the device (not configured)', values
        now = time.monotonic()
        up = self._last_rx is not None and now - self._last_rx <= self.link_timeout_s
        received, lost = client.n_received, client.n_lost
        d_rx, d_lost = received - self._loss0[0], lost - self._loss0[1]
        self._loss0 = (received, lost)
        loss = d_lost / (d_rx + d_lost) if d_rx + d_lost else 0.0
        last, largest = self._latency
        self._latency = (last, None)
        sample = client.last_sample
        status = sample.status if sample is not None else 0
        names = status_names(status)
        values += [('link', 'up' if up else 'down'),
                   ('round_trip_latency_s', '' if last is None else f'{last:.6f}'),
                   ('round_trip_latency_max_s', '' if largest is None else f'{largest:.6f}'),
                   ('loss', f'{loss:.6f}'), ('samples', received), ('lost', lost),
                   ('malformed', client.n_malformed), ('out_of_order', client.n_out_of_order),
                   ('auth_failed', client.n_auth_failed), ('stale', client.n_stale),
                   ('sessions', client.n_sessions),
                   ('status', ','.join(names)), ('status_bits', status),
                   ('commands_dropped_inactive', self.n_dropped_inactive)]
        if not up:
            return ERROR, (f'link down: no SAMPLE from {self.host}:{self.port} for more than '
                           f'{self.link_timeout_s} s'), values
        if status & FAULT_BITS:
            return ERROR, f'device fault: {",".join(status_names(status & FAULT_BITS))}', values
        if state != 'active':
            return WARN, f'{state}: link up, commands not forwarded', values
        if names:
            return WARN, f'link up; device status {",".join(names)}', values
        return OK, 'link up, commanding', values

    def publish_diagnostics(self):
        """Publish :meth:`device_status` on ``/diagnostics`` (at least WARN if unauthenticated)."""
        level, message, values = self.device_status()
        values.append(('authenticated', 'no' if self.unauthenticated else 'yes'))
        if self.unauthenticated:
            if level == OK:
                level = WARN
            message = f'{message}; UNAUTHENTICATED device link (allow_unauthenticated_link)'
        self.diag.publish(level, message, values)

    def destroy_node(self):
        """Close the socket, then destroy the node."""
        self._close()
        return super().destroy_node()


def main(args=None):
    """Run the ``hardware_bridge`` node."""
    return run(HardwareBridge, args)


if __name__ == '__main__':
    raise SystemExit(main())
