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
Simulated DAQ of the joint on a UDP socket: the device end of ``doc/protocol.md``.

A background thread runs the device's period loop.  Every period ``k`` (deadline
``t0 + k period_s`` on the monotonic clock) it

1. drains its socket through a :class:`~hasel_ssm_ros.device.session.DeviceSession`:
   authentic COMMANDs of the present session, newer than the last one, replace it (and feed
   the watchdog); an authentic HELLO is answered with an INFO (a session offer, taken by
   the first COMMAND of that session while the outputs are safe); anything forged,
   replayed, of another session or malformed is counted and dropped;
2. gates the outputs: with no valid command for more than ``watchdog_ticks`` periods (or
   none since start), an e-stop or an over-voltage latch, both muscles get 0 V and both
   clutches are released;
3. applies the device's own limits (:class:`~hasel_ssm_ros.device.guard.OutputGuard`: the
   driven voltage rises by at most ``dV_max_V`` a period, no voltage on a released clutch or
   on one engaged for less than ``tau_eng_s``, a command more than ``dV_trip_V`` above what
   is driven latches ``LIMIT``);
4. steps an :class:`~hasel_ssm_ros.plant.joint.AntagonisticJoint` one period with the driven
   outputs held, and converts its encoder reading to counts;
5. sends a SAMPLE (sequence ``k``, device time ``k period`` in us) to the host of the
   present session.  No SAMPLE goes out before a session has been taken.

A command received before period ``k`` is computed is applied in period ``k``; the last
valid one received in period ``c`` stays in force up to period ``c + watchdog_ticks``, and
period ``c + watchdog_ticks + 1`` reports
:data:`~hasel_ssm_ros.device.protocol.STATUS_WATCHDOG` with 0 V and both clutches released.
The watchdog is not latched, but the next command is checked against what is driven then
(0 V, released clutches): a host that resumes where it stopped breaks the limits.

The device's clock is its period counter.  A period computed more than one period late
sets :data:`~hasel_ssm_ros.device.protocol.STATUS_OVERRUN` (late periods are caught up, one SAMPLE
each); when the thread falls behind by more than ``max_backlog_s`` (CPU starvation) the
missed time is dropped: physics and device clock pause, as if the device had been
suspended.  The joint model's own command delay (``command_delay_samples``, 2 periods by
default) comes on top of the real socket latency.

:meth:`FakeDevice.inject` provides faults for tests: dropped, corrupted, duplicated or
garbage datagrams, a frozen firmware, e-stop, over-voltage and encoder faults.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
import os
import random
import select
import socket
import threading
import time
from typing import Callable, Optional

from hasel_ssm_ros import limits as lim
from hasel_ssm_ros.device import protocol as bp
from hasel_ssm_ros.device.guard import DeviceLimits, OutputGuard, SAFE_OUTPUTS
from hasel_ssm_ros.device.session import DeviceSession
from hasel_ssm_ros.plant.joint import AntagonisticJoint, JointParams

_SAFE = SAFE_OUTPUTS

DEFAULT_TAU_ENG_S = 0.02
"""The device's clutch engagement time ``tau_eng`` in s: 10 ms shorter than the clutch
scheduler's 30 ms, a margin for the arrival jitter and losses of the host's commands."""


@dataclass(frozen=True)
class Period:
    """
    What the device drove in one period (handed to ``on_period``).

    Attributes
    ----------
    tick : int
        The period counter (the SAMPLE's sequence).
    V_right_V, V_left_V : float
        Driven voltages in V.
    clutch_right, clutch_left : int
        Driven clutch outputs.
    status : int
        The period's status bits.
    engaged_periods : tuple of int
        Periods each clutch (R, L) had been driven engaged before this one.
    command_sequence : int
        Sequence of the command in force (0: none).

    """

    tick: int
    V_right_V: float
    V_left_V: float
    clutch_right: int
    clutch_left: int
    status: int
    engaged_periods: tuple
    command_sequence: int


class FakeDevice:
    """
    Simulated DAQ + antagonistic joint answering a :class:`~.client.BridgeClient`.

    Parameters
    ----------
    bind_addr : tuple of (str, int), optional
        Address to bind (default: loopback, an ephemeral port; see :attr:`address`).
    params : JointParams, optional
        Joint parameters (default ``JointParams(T_s_s=period_s)``); ``params.T_s_s`` must
        equal ``period_s``.
    seed : int, optional
        Encoder-noise seed of the joint and seed of the garbage generator.
    period_s : float, optional
        Device period in s (default 1 ms).
    watchdog_s : float, optional
        Command watchdog in s (default 20 ms), rounded to whole periods (at least one).
    max_backlog_s : float, optional
        Largest lag behind the schedule that is caught up (default 0.1 s).
    key : bytes or None
        The link's long-term key (>= 32 bytes), or None for an unauthenticated link (the
        well-known all-zero key); required, so that an unauthenticated device is always
        asked for explicitly.
    V_max_V : float, optional
        Highest voltage the device drives in V (default: the joint's, at most 8000 V).
    dV_max_V : float, optional
        Largest rise of a driven voltage per period in V (default 20 V, the supervisor's
        ``voltage_step_max_v``).
    dV_trip_V : float, optional
        A command more than this above the driven voltage latches LIMIT, in V (default
        ``50 dV_max_V``; :mod:`~hasel_ssm_ros.device.guard` says why).
    tau_eng_s : float, optional
        A clutch must have been driven engaged this long (rounded to whole periods) before its
        muscle may get a voltage, in s (default 20 ms; 0: no wait).
    on_period : callable, optional
        ``on_period(Period)``, called in the device thread after every computed period (tests:
        what was driven, period by period).
    nonce : callable, optional
        Random source of the session nonces (default ``os.urandom``).

    Attributes
    ----------
    n_received : int
        Valid COMMANDs accepted and HELLOs answered.
    n_malformed : int
        Datagrams refused by the decoder (or of a device -> host type).
    n_auth_failed : int
        Datagrams that failed authentication (forged, another key or session, another host).
    n_out_of_order : int
        Authentic COMMANDs dropped as replayed, duplicate or older than the last one.
    n_stale : int
        Authentic COMMANDs of the previous session.
    n_refused_energised : int
        COMMANDs of a new session refused while the outputs were not safe (host pinned).
    n_sessions : int
        Sessions taken.
    n_limit_violations : int
        COMMANDs that broke the device's limits (each latched LIMIT).
    last_violation : str or None
        Why the last one did.
    n_sent : int
        SAMPLE and INFO datagrams sent (injected garbage included).
    n_send_errors : int
        Datagrams the kernel refused.
    n_overruns : int
        Periods computed more than one period late.
    n_skips : int
        Times the backlog exceeded ``max_backlog_s`` and time was dropped.
    last_error : str or None
        Why the last datagram was refused.

    """

    def __init__(self, bind_addr=('127.0.0.1', 0), params: Optional[JointParams] = None,
                 seed: int = 0, period_s: float = 0.001, watchdog_s: float = 0.02,
                 max_backlog_s: float = 0.1, *, key: Optional[bytes],
                 V_max_V: Optional[float] = None, dV_max_V: float = lim.DV_MAX_V,
                 dV_trip_V: Optional[float] = None, tau_eng_s: float = DEFAULT_TAU_ENG_S,
                 on_period: Optional[Callable[[Period], None]] = None,
                 nonce: Callable[[int], bytes] = os.urandom):
        for name, value in (('period_s', period_s), ('watchdog_s', watchdog_s),
                            ('max_backlog_s', max_backlog_s)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a finite number > 0, got {value!r}')
        if not (isinstance(tau_eng_s, (int, float)) and math.isfinite(tau_eng_s)
                and tau_eng_s >= 0):
            raise ValueError(f'tau_eng_s must be a finite number >= 0, got {tau_eng_s!r}')
        if params is None:
            params = replace(JointParams(), T_s_s=float(period_s))
        if not isinstance(params, JointParams):
            raise ValueError(f'params must be a JointParams, got {type(params).__name__}')
        if abs(params.T_s_s - period_s) > 1e-12:
            raise ValueError(f'params.T_s_s ({params.T_s_s!r}) must equal period_s '
                             f'({period_s!r})')
        self._period_s = float(period_s)
        self._period_us = int(round(period_s * 1e6))
        if self._period_us < 1:
            raise ValueError(f'period_s must be at least 1 us, got {period_s!r}')
        self._watchdog_ticks = max(1, int(round(watchdog_s / period_s)))
        self._max_backlog_s = float(max_backlog_s)
        self._joint = AntagonisticJoint(params, seed=seed)
        self._counts_per_rev = int(params.encoder_counts_per_rev)
        self._quantum = 2.0 * math.pi / self._counts_per_rev
        if V_max_V is None:
            V_max_V = min(float(params.V_max_V), bp.V_MAX_V)
        self.limits = DeviceLimits(
            V_max_V=bp.float32(V_max_V), dV_max_V=bp.float32(dV_max_V),
            dV_trip_V=None if dV_trip_V is None else bp.float32(dV_trip_V),
            tau_eng_periods=int(round(tau_eng_s / period_s)))
        self._guard = OutputGuard(self.limits)
        self._link = DeviceSession(key, {
            'counts_per_rev': self._counts_per_rev, 'period_us': self._period_us,
            'watchdog_us': self._watchdog_ticks * self._period_us,
            'V_max_V': self.limits.V_max_V, 'dV_max_V': self.limits.dV_max_V,
            'dV_trip_V': self.limits.dV_trip_V,
            'tau_eng_us': self.limits.tau_eng_periods * self._period_us}, nonce)
        self._on_period = on_period
        self._rng = random.Random(seed)

        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind(bind_addr)
            self._sock.setblocking(False)
        except Exception:
            self._sock.close()
            raise
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._error: Optional[BaseException] = None

        self._cmd: Optional[bp.Command] = None
        self._cmd_tick = 0
        self._tick = 0
        self._applied = _SAFE
        self._status = 0
        self._counts = 0
        # faults (guarded by _lock)
        self._drop_n = 0
        self._corrupt_n = 0
        self._duplicate_n = 0
        self._garbage_n = 0
        self._frozen = False
        self._estop_pressed = False
        self._estop_latched = False
        self._over_voltage = False
        self._encoder_fault = False
        self._limit_injected = None

        self.n_sent = 0
        self.n_send_errors = 0
        self.n_overruns = 0
        self.n_skips = 0

    def __getattr__(self, name):
        """Forward the link's counters (``n_received``, ``n_auth_failed``, ``last_error``...)."""
        link = self.__dict__.get('_link')
        if link is not None and (name.startswith('n_') or name == 'last_error'):
            return getattr(link, name)
        raise AttributeError(f'{type(self).__name__!r} object has no attribute {name!r}')

    # ------------------------------------------------------------------ properties
    @property
    def address(self) -> tuple:
        """Return the ``(ip, port)`` the device listens on."""
        return self._sock.getsockname()[:2]

    @property
    def period_s(self) -> float:
        """Return the device period in s."""
        return self._period_s

    @property
    def watchdog_ticks(self) -> int:
        """Return the watchdog in periods."""
        return self._watchdog_ticks

    @property
    def tick(self) -> int:
        """Return the number of periods computed (the last SAMPLE's sequence)."""
        return self._tick

    @property
    def applied(self) -> tuple:
        """Return the outputs of the last period: ``(V_right_V, V_left_V, c_right, c_left)``."""
        return self._applied

    @property
    def status(self) -> int:
        """Return the status bits of the last period."""
        return self._status

    @property
    def theta_rad(self) -> float:
        """Return the joint's true angle in rad after the last period."""
        return self._joint.theta_rad

    @property
    def host(self) -> Optional[tuple]:
        """Return the present session's host address, where SAMPLEs go (None before one)."""
        return self._link.host

    @property
    def n_limit_violations(self) -> int:
        """Return how many COMMANDs broke the device's limits."""
        return self._guard.n_violations

    @property
    def last_violation(self) -> Optional[str]:
        """Return why the latched (or last) LIMIT was raised, or None."""
        return self._last_violation

    _last_violation: Optional[str] = None

    @property
    def running(self) -> bool:
        """Return True while the period loop runs."""
        return self._thread is not None and self._thread.is_alive()

    # ------------------------------------------------------------------ life cycle
    def start(self):
        """
        Start the period loop in a daemon thread.

        Returns
        -------
        FakeDevice
            The device itself.

        Raises
        ------
        RuntimeError
            If the device was started before (a stopped device cannot be restarted).

        """
        if self._thread is not None:
            raise RuntimeError('FakeDevice.start() called twice')
        self._thread = threading.Thread(target=self._run, name='FakeDevice', daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0):
        """
        Stop the period loop and close the socket (idempotent).

        Parameters
        ----------
        timeout_s : float, optional
            How long to wait for the thread.

        Raises
        ------
        RuntimeError
            If the period loop died of an exception (chained), or did not stop in time.

        """
        self._stop.set()
        thread = self._thread
        if thread is not None:
            thread.join(timeout_s)
            if thread.is_alive():
                raise RuntimeError(f'FakeDevice thread did not stop within {timeout_s} s')
        self._sock.close()
        if self._error is not None:
            err, self._error = self._error, None
            raise RuntimeError(f'FakeDevice period loop failed: {err!r}') from err

    def __enter__(self):
        """Start the device (unless started already) and return it."""
        if self._thread is None:
            self.start()
        return self

    def __exit__(self, exc_type, exc, tb):
        """Stop the device."""
        self.stop()

    # ------------------------------------------------------------------ faults
    def inject(self, *, drop_next_n: int = 0, corrupt_next_n: int = 0,
               duplicate_next_n: int = 0, garbage_n: int = 0, freeze: Optional[bool] = None,
               estop: Optional[bool] = None, over_voltage: Optional[bool] = None,
               encoder_fault: Optional[bool] = None, limit: Optional[bool] = None):
        """
        Inject faults (thread-safe; counts add to those still pending).

        Parameters
        ----------
        drop_next_n : int, optional
            Do not send the next ``n`` SAMPLEs (the periods still run: sequence gap).
        corrupt_next_n : int, optional
            Send the next ``n`` SAMPLEs with one MAC bit flipped (they fail authentication).
        duplicate_next_n : int, optional
            Send each of the next ``n`` SAMPLEs twice.  Pending drops come first, then
            corruptions, then duplicates (one fault per SAMPLE).
        garbage_n : int, optional
            Send ``n`` datagrams of random bytes (never valid) before the next SAMPLE.
        freeze : bool, optional
            True: the firmware hangs; nothing is received or sent, the outputs stay latched
            at their last values and the physics goes on (no watchdog runs).  False: resume.
        estop : bool, optional
            True presses the e-stop (outputs off, ESTOP); False releases it, but ESTOP stays
            until an authenticated COMMAND with ``FLAG_CLEAR_FAULTS`` (at 0 V) arrives.
        over_voltage : bool, optional
            True latches an over-voltage fault (outputs off, OVER_VOLTAGE) until an
            authenticated COMMAND with ``FLAG_CLEAR_FAULTS``; False clears it directly.
        encoder_fault : bool, optional
            True: encoder reads fail (ENCODER_FAULT, counts frozen); False: they work again.
        limit : bool, optional
            True latches the device's LIMIT fault as a violating COMMAND would (outputs off)
            until an authenticated CLEAR_FAULTS; False clears it directly.

        """
        counts = {'drop_next_n': drop_next_n, 'corrupt_next_n': corrupt_next_n,
                  'duplicate_next_n': duplicate_next_n, 'garbage_n': garbage_n}
        for name, value in counts.items():
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f'{name} must be an int >= 0, got {value!r}')
        with self._lock:
            self._drop_n += drop_next_n
            self._corrupt_n += corrupt_next_n
            self._duplicate_n += duplicate_next_n
            self._garbage_n += garbage_n
            if freeze is not None:
                self._frozen = bool(freeze)
            if estop is not None:
                self._estop_pressed = bool(estop)
                if estop:
                    self._estop_latched = True
            if over_voltage is not None:
                self._over_voltage = bool(over_voltage)
            if encoder_fault is not None:
                self._encoder_fault = bool(encoder_fault)
            if limit is not None:
                self._limit_injected = bool(limit)

    # ------------------------------------------------------------------ period loop
    def _run(self):
        try:
            period = self._period_s
            next_t = time.monotonic() + period
            while not self._stop.is_set():
                now = time.monotonic()
                wait = next_t - now
                if wait > 0.0:
                    wait = min(wait, 0.05)
                    if self._frozen:
                        self._stop.wait(wait)
                    elif select.select([self._sock], [], [], wait)[0]:
                        self._drain()
                    continue
                late = -wait
                if late > self._max_backlog_s:
                    self.n_skips += 1
                    next_t = now
                    late = 0.0
                self._period(overrun=late > period)
                next_t += period
        except Exception as err:  # reported by stop()
            self._error = err

    def _drain(self):
        sock = self._sock
        while True:
            try:
                data, addr = sock.recvfrom(bp.MAX_DATAGRAM_BYTES + 64)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionError:
                continue
            self._handle(data, addr[:2])

    def _handle(self, data: bytes, addr: tuple):
        guard = self._guard
        cmd, reply = self._link.receive(data, addr, guard.safe,
                                        self._status & bp.STATUS_LATCHED)
        if reply is not None:
            self._send(reply, addr)
        if cmd is None:
            return
        self._cmd = cmd
        self._cmd_tick = self._tick + 1
        if cmd.flags & bp.FLAG_CLEAR_FAULTS and guard.safe:
            # authenticated (the session's MAC), at 0 V (the decoder refuses CLEAR_FAULTS in
            # any other command) and with the outputs safe
            with self._lock:
                if not self._estop_pressed:
                    self._estop_latched = False
                self._over_voltage = False
            guard.clear()

    def _send(self, data: bytes, addr: tuple):
        try:
            self._sock.sendto(data, addr)
        except OSError:
            self.n_send_errors += 1
            return
        self.n_sent += 1

    def _garbage(self) -> bytes:
        rng = self._rng
        while True:
            data = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 96)))
            try:
                bp.frame_type(data)
            except bp.ProtocolError:
                return data

    def _period(self, overrun: bool):
        with self._lock:
            frozen = self._frozen
            estop = self._estop_latched or self._estop_pressed
            over_voltage = self._over_voltage
            encoder_fault = self._encoder_fault
            limit, self._limit_injected = self._limit_injected, None
        if limit is not None:            # injected: the guard latches (or clears) as it would
            if limit:
                self._guard.violation = 'injected LIMIT fault (FakeDevice.inject)'
                self._guard.n_violations += 1
            else:
                self._guard.clear()
        if not frozen:
            self._drain()
        k = self._tick + 1
        status = 0
        cmd = self._cmd
        if cmd is None or k - self._cmd_tick > self._watchdog_ticks:
            status |= bp.STATUS_WATCHDOG
        if estop:
            status |= bp.STATUS_ESTOP
        if over_voltage:
            status |= bp.STATUS_OVER_VOLTAGE
        guard = self._guard
        engaged = guard.engaged_periods
        if frozen:
            applied = self._applied
        else:
            applied = guard.step(None if status & bp.STATUS_OUTPUTS_OFF else cmd.outputs)
        if guard.violation is not None:
            status |= bp.STATUS_LIMIT
            self._last_violation = guard.violation
        theta_meas = self._joint.step(*applied)
        if encoder_fault:
            status |= bp.STATUS_ENCODER_FAULT
        else:
            self._counts = int(round(theta_meas / self._quantum))
        if overrun:
            status |= bp.STATUS_OVERRUN
            self.n_overruns += 1
        self._tick = k
        self._applied = applied
        self._status = status
        if self._on_period is not None:
            self._on_period(Period(k, applied[0], applied[1], applied[2], applied[3], status,
                                   engaged, cmd.sequence if cmd else 0))
        if frozen:
            return
        host = self._link.host
        data = self._link.sample(k, k * self._period_us, cmd, self._counts, applied, status)
        if data is None:
            return
        with self._lock:
            garbage, self._garbage_n = self._garbage_n, 0
            drop = self._drop_n > 0
            self._drop_n -= drop
            corrupt = not drop and self._corrupt_n > 0
            self._corrupt_n -= corrupt
            duplicate = not drop and not corrupt and self._duplicate_n > 0
            self._duplicate_n -= duplicate
        for _ in range(garbage):
            self._send(self._garbage(), host)
        if drop:
            return
        if corrupt:
            data = data[:-1] + bytes([data[-1] ^ 0x01])
        self._send(data, host)
        if duplicate:
            self._send(data, host)
