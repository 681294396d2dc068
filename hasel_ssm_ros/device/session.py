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
Sessions of the device link, both ends, without sockets (``doc/protocol.md``, "Sessions").

The handshake binds every COMMAND and SAMPLE to one session:

1. the host sends a HELLO with a fresh nonce ``N_h`` under the long-term key ``K``;
2. the device answers every authentic HELLO with an INFO carrying a fresh nonce ``N_d``
   (and ``N_h`` echoed) under ``K``, and keeps the offer ``(address, K_s)`` pending, with
   ``K_s = session_key(K, N_h, N_d)``; a HELLO alone moves nothing (it may be a replay);
3. the host accepts only an INFO that echoes the ``N_h`` of one of its own recent HELLOs,
   once, and from then on MACs its COMMANDs with ``K_s``;
4. the device takes the offer when a COMMAND from the offer's address verifies under its
   ``K_s`` *and its outputs are safe* (0 V, both clutches released): that address becomes
   the host, SAMPLEs go there under ``K_s``.  While the device is energised it stays pinned
   to its host: an offer's COMMANDs are counted and dropped.

Within a session each end accepts a datagram only if its sequence is above the last one it
accepted (the replay window: nothing older or equal, no resynchronisation; sequences are u64
and never wrap).  A datagram that fails its MAC (forged, corrupted, another key) is counted and
dropped; one of the previous session (authentic, in flight while the session changed) is
counted as stale.  None of them changes any state.  A restart of either end recovers through
a new handshake.

:class:`HostSession` is used by :class:`~hasel_ssm_ros.device.client.BridgeClient`,
:class:`DeviceSession` by :class:`~hasel_ssm_ros.device.fake_device.FakeDevice`.
"""

from __future__ import annotations

from collections import deque
import os
from typing import Callable, Optional, Tuple

from hasel_ssm_ros.device import protocol as bp

PENDING_HELLOS = 4
"""Host: INFOs answering any of its last this many HELLOs are accepted (retries in flight)."""
PENDING_OFFERS = 4
"""Device: session offers (answered HELLOs) kept until one is taken; the oldest is dropped."""


def _link_key(key) -> bytes:
    """Return the long-term key, the well-known one for ``None`` (unauthenticated link)."""
    if key is None:
        return bp.UNAUTHENTICATED_KEY
    return bp.check_key(key, 'the device link key')


class HostSession:
    """
    Host end of the link's sessions (no socket: bytes in, bytes out).

    Parameters
    ----------
    key : bytes or None
        The long-term key ``K`` (>= 32 bytes), or None for an unauthenticated link (the
        well-known all-zero key; only when explicitly configured so).
    nonce : callable, optional
        ``nonce(n) -> bytes``, the random source of ``N_h`` (default ``os.urandom``).

    Attributes
    ----------
    device_info : Info or None
        The INFO of the present session.
    n_received : int
        SAMPLEs accepted.
    n_malformed : int
        Datagrams with a bad header or (authentic but) invalid fields.
    n_auth_failed : int
        Datagrams whose MAC did not verify (forged, corrupted, another key, or a SAMPLE
        before any session).
    n_out_of_order : int
        Authentic SAMPLEs of this session not above the last accepted one (duplicates,
        replays, reordering).
    n_stale : int
        Authentic datagrams of no present exchange: SAMPLEs of the previous session, INFOs
        that answer no recent HELLO of this host (or a second time).
    n_lost : int
        Sequence numbers skipped between accepted SAMPLEs.
    n_sessions : int
        Sessions started (INFOs accepted).
    last_error : str or None
        Why the last datagram was refused.

    """

    def __init__(self, key: Optional[bytes], nonce: Callable[[int], bytes] = os.urandom):
        self.authenticated = key is not None
        self._key = _link_key(key)
        self._nonce = nonce
        self._hello_sequence = 0
        self._hellos = deque(maxlen=PENDING_HELLOS)      # N_h of the recent HELLOs
        self._session_key: Optional[bytes] = None
        self._previous_key: Optional[bytes] = None
        self._sequence = 0
        self._last_sample: Optional[int] = None
        self.device_info: Optional[bp.Info] = None
        self.n_received = 0
        self.n_malformed = 0
        self.n_auth_failed = 0
        self.n_out_of_order = 0
        self.n_stale = 0
        self.n_lost = 0
        self.n_sessions = 0
        self.last_error: Optional[str] = None

    @property
    def established(self) -> bool:
        """Return True once an INFO has been accepted (COMMANDs can be built)."""
        return self._session_key is not None

    @property
    def sequence(self) -> int:
        """Return the sequence number of the last COMMAND built (0 before the first)."""
        return self._sequence

    def hello(self) -> Tuple[int, bytes]:
        """Return ``(sequence, datagram)`` of a HELLO with a fresh nonce (a session offer)."""
        self._hello_sequence = bp.next_sequence(self._hello_sequence)
        nonce = bytes(self._nonce(bp.NONCE_BYTES))
        self._hellos.append(nonce)
        return self._hello_sequence, bp.encode_hello(self._key, self._hello_sequence, nonce)

    def command(self, V_right_V: float, V_left_V: float, clutch_right: int,
                clutch_left: int, stamp_ns: int = 0, flags: int = 0) -> Tuple[int, bytes]:
        """
        Return ``(sequence, datagram)`` of the next COMMAND of this session.

        Raises
        ------
        ProtocolError
            Without a session, or if a field is invalid (no sequence number is used then).

        """
        if self._session_key is None:
            raise bp.ProtocolError('no session with the device yet (HELLO not answered)')
        seq = bp.next_sequence(self._sequence)
        data = bp.encode_command(self._session_key, seq, stamp_ns, V_right_V, V_left_V,
                                 clutch_right, clutch_left, flags)
        self._sequence = seq
        return seq, data

    def _refuse(self, counter: str, why: str) -> None:
        setattr(self, counter, getattr(self, counter) + 1)
        self.last_error = why

    def receive(self, data) -> Optional[bp.Message]:
        """
        Take one datagram from the device; return the accepted SAMPLE or INFO, else None.

        An accepted INFO starts a new session (the sample order restarts).  Anything refused
        is counted (see the attributes) and changes nothing else.
        """
        try:
            msg_type = bp.frame_type(data, (bp.SAMPLE, bp.INFO))
        except bp.ProtocolError as err:
            self._refuse('n_malformed', str(err))
            return None
        if msg_type == bp.INFO:
            return self._receive_info(data)
        if self._session_key is None:
            self._refuse('n_auth_failed', 'SAMPLE before any session')
            return None
        try:
            sample = bp.decode(data, self._session_key, (bp.SAMPLE,))
        except bp.AuthenticationError as err:
            if self._previous_key is not None and _authentic(data, self._previous_key):
                self._refuse('n_stale', 'SAMPLE of the previous session')
            else:
                self._refuse('n_auth_failed', str(err))
            return None
        except bp.ProtocolError as err:
            self._refuse('n_malformed', str(err))
            return None
        last = self._last_sample
        if last is not None:
            if sample.sequence <= last:
                self._refuse('n_out_of_order', f'SAMPLE {sample.sequence} not above the last '
                             f'accepted {last}')
                return None
            self.n_lost += sample.sequence - last - 1
        self._last_sample = sample.sequence
        self.n_received += 1
        return sample

    def _receive_info(self, data) -> Optional[bp.Info]:
        try:
            info = bp.decode(data, self._key, (bp.INFO,))
        except bp.AuthenticationError as err:
            self._refuse('n_auth_failed', str(err))
            return None
        except bp.ProtocolError as err:
            self._refuse('n_malformed', str(err))
            return None
        if info.host_nonce not in self._hellos:
            self._refuse('n_stale', 'INFO answering no recent HELLO of this host')
            return None
        self._hellos.clear()
        self._previous_key = self._session_key
        self._session_key = bp.session_key(self._key, info.host_nonce, info.device_nonce)
        self._last_sample = None
        self.device_info = info
        self.n_sessions += 1
        return info


def _authentic(data, key: bytes) -> bool:
    try:
        bp.decode(data, key)
    except bp.ProtocolError:
        return False
    return True


class DeviceSession:
    """
    Device end of the link's sessions (no socket: bytes and addresses in, bytes out).

    Parameters
    ----------
    key : bytes or None
        The long-term key ``K``, or None: the well-known unauthenticated key (a device
        uses it only when told so explicitly).
    info : dict
        The INFO fields that describe the device: ``counts_per_rev``, ``period_us``,
        ``watchdog_us``, ``V_max_V``, ``dV_max_V``, ``dV_trip_V``, ``tau_eng_us``.
    nonce : callable, optional
        ``nonce(n) -> bytes``, the random source of ``N_d`` (default ``os.urandom``).

    Attributes
    ----------
    host : tuple or None
        Address of the present session's host (SAMPLEs go there only).
    n_received : int
        COMMANDs accepted and HELLOs answered.
    n_malformed : int
        Datagrams with a bad header or (authentic but) invalid fields.
    n_auth_failed : int
        Datagrams that failed authentication (forged, corrupted, another key, another
        host's session, or a COMMAND of no session).
    n_out_of_order : int
        Authentic COMMANDs of this session not above the last accepted one (replays,
        duplicates, reordering).
    n_stale : int
        Authentic COMMANDs of the previous session.
    n_refused_energised : int
        Authentic COMMANDs of a session offer refused because the outputs were not safe
        (the device stays pinned to its host).
    n_sessions : int
        Sessions taken.
    last_error : str or None
        Why the last datagram was refused.

    """

    def __init__(self, key: Optional[bytes], info: dict,
                 nonce: Callable[[int], bytes] = os.urandom):
        self.authenticated = key is not None
        self._key = _link_key(key)
        self._info = dict(info)
        bp.encode_info(self._key, 1, bytes(16), bytes(16), **self._info)   # checks the fields
        self._nonce = nonce
        self._offers = deque(maxlen=PENDING_OFFERS)    # (address, K_s)
        self.host: Optional[tuple] = None
        self._session_key: Optional[bytes] = None
        self._previous: Optional[tuple] = None         # (address, K_s) of the last session
        self._last_command = 0
        self.rx_error = False
        self.auth_error = False
        self.n_received = 0
        self.n_malformed = 0
        self.n_auth_failed = 0
        self.n_out_of_order = 0
        self.n_stale = 0
        self.n_refused_energised = 0
        self.n_sessions = 0
        self.last_error: Optional[str] = None

    def _refuse(self, counter: str, why: str, auth: bool = False) -> None:
        setattr(self, counter, getattr(self, counter) + 1)
        self.last_error = why
        if auth:
            self.auth_error = True
        else:
            self.rx_error = True

    def receive(self, data, addr: tuple, safe: bool,
                status: int = 0) -> Tuple[Optional[bp.Command], Optional[bytes]]:
        """
        Take one datagram from ``addr``; return ``(command, reply)``.

        Parameters
        ----------
        data : bytes
            The datagram.
        addr : tuple
            Its source address.
        safe : bool
            Whether the device's outputs are in the safe state now (a session offer is taken
            only then).
        status : int, optional
            The device's status bits (reported in an INFO).

        Returns
        -------
        (Command or None, bytes or None)
            The accepted COMMAND (to be put in force), and the INFO to send back to ``addr``
            (an answered HELLO).

        """
        try:
            msg_type = bp.frame_type(data, (bp.COMMAND, bp.HELLO))
        except bp.ProtocolError as err:
            self._refuse('n_malformed', str(err))
            return None, None
        if msg_type == bp.HELLO:
            return None, self._answer(data, addr, safe, status)
        return self._command(bytes(data), addr, safe), None

    def _answer(self, data, addr, safe, status) -> Optional[bytes]:
        try:
            hello = bp.decode(data, self._key, (bp.HELLO,))
        except bp.AuthenticationError as err:
            self._refuse('n_auth_failed', str(err), auth=True)
            return None
        except bp.ProtocolError as err:
            self._refuse('n_malformed', str(err))
            return None
        device_nonce = bytes(self._nonce(bp.NONCE_BYTES))
        self._offers.append((addr, bp.session_key(self._key, hello.host_nonce, device_nonce)))
        self.n_received += 1
        return bp.encode_info(self._key, hello.sequence, hello.host_nonce, device_nonce,
                              status=status, flags=0 if safe else bp.INFO_FLAG_ENERGISED,
                              **self._info)

    def _command(self, data: bytes, addr, safe) -> Optional[bp.Command]:
        if addr == self.host:
            verified = self._verify(data, self._session_key)
            if verified is not None:
                cmd, err = verified
                if cmd is None:
                    self._refuse('n_malformed', err)
                    return None
                if cmd.sequence <= self._last_command:
                    self._refuse('n_out_of_order', f'COMMAND {cmd.sequence} not above the last '
                                 f'accepted {self._last_command}')
                    return None
                self._last_command = cmd.sequence
                self.n_received += 1
                return cmd
        for offer in reversed(self._offers):
            if offer[0] != addr:
                continue
            verified = self._verify(data, offer[1])
            if verified is None:
                continue
            cmd, err = verified
            if cmd is None:
                self._refuse('n_malformed', err)
                return None
            if not safe:
                self._refuse('n_refused_energised', 'COMMAND of a new session while energised '
                             '(pinned to the present host)')
                return None
            if self.host is not None:
                self._previous = (self.host, self._session_key)
            self.host, self._session_key = addr, offer[1]
            self._offers.clear()
            self._last_command = cmd.sequence
            self.n_sessions += 1
            self.n_received += 1
            return cmd
        prev = self._previous
        if prev is not None and prev[0] == addr and self._verify(data, prev[1]) is not None:
            self._refuse('n_stale', 'COMMAND of the previous session')
            return None
        self._refuse('n_auth_failed', 'COMMAND failed authentication (forged, corrupted, '
                     'another key, or of no session of this device)', auth=True)
        return None

    @staticmethod
    def _verify(data: bytes, key: Optional[bytes]) -> Optional[tuple]:
        """
        Return None if ``data`` does not verify under ``key``, else ``(command, error)``.

        ``command`` is the decoded COMMAND, or None with ``error`` the reason for an
        authentic datagram with invalid fields.
        """
        if key is None:
            return None
        try:
            return bp.decode(data, key, (bp.COMMAND,)), None
        except bp.AuthenticationError:
            return None
        except bp.ProtocolError as err:
            return None, str(err)

    def sample(self, sequence: int, device_time_us: int, command: Optional[bp.Command],
               encoder_counts: int, outputs: tuple, status: int) -> Optional[bytes]:
        """
        Return the SAMPLE of this period for the host, or None without a session.

        The RX_ERROR and AUTH_ERROR bits of what arrived since the last SAMPLE are added to
        ``status`` (and reset).

        Parameters
        ----------
        sequence : int
            The period counter.
        device_time_us : int
            The device time in us.
        command : Command or None
            The command in force (its sequence and stamp are echoed).
        encoder_counts : int
            The encoder reading.
        outputs : tuple
            The driven ``(V_right_V, V_left_V, clutch_right, clutch_left)``.
        status : int
            The period's status bits.

        """
        if self._session_key is None:
            return None
        if self.rx_error:
            status |= bp.STATUS_RX_ERROR
        if self.auth_error:
            status |= bp.STATUS_AUTH_ERROR
        self.rx_error = self.auth_error = False
        return bp.encode_sample(self._session_key, sequence, device_time_us,
                                command.sequence if command else 0,
                                command.stamp_ns if command else 0, encoder_counts,
                                *outputs, status)
