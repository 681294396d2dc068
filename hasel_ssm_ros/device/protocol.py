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
Datagram protocol between the ``hardware_bridge`` and the joint's DAQ (version 2, UDP).

Encoders and decoders of the four datagrams (COMMAND, HELLO host -> device; SAMPLE, INFO
device -> host), their field checks and their message authentication code (MAC).  Every
datagram ends in ``MAC_BYTES`` (16) bytes of HMAC-SHA256 over all bytes before them: HELLO
and INFO under the long-term key ``K`` shared by host and device, COMMAND and SAMPLE under
the session key ``K_s = HMAC-SHA256(K, SESSION_LABEL || N_h || N_d)`` of the nonces the
HELLO (host nonce ``N_h``) and its INFO (device nonce ``N_d``) exchanged
(:func:`session_key`).  The wire format, the status bits, the session and ordering rules and
test vectors are in ``doc/protocol.md``; the session logic of both ends is
:mod:`hasel_ssm_ros.device.session`, the socket ends
:class:`~hasel_ssm_ros.device.client.BridgeClient` and
:class:`~hasel_ssm_ros.device.fake_device.FakeDevice`.

A decoder checks, in this order: the length and the header (magic, version, type; nothing
keyed), the MAC (constant time), then the fields.  A MAC that does not verify raises
:class:`AuthenticationError` (a :class:`ProtocolError`) before any field is looked at.
"""

from __future__ import annotations

from dataclasses import dataclass
import hashlib
import hmac
import math
import numbers
import struct
from typing import Iterable, Optional, Union

from hasel_ssm_ros import limits

MAGIC = b'HS'
"""First two bytes of every datagram."""
VERSION = 2
"""Protocol version this module speaks (1: the unauthenticated CRC-32 frames, withdrawn)."""

COMMAND = 0x01
"""Message type: host -> device muscle command."""
HELLO = 0x02
"""Message type: host -> device request for a session (answered by an INFO)."""
SAMPLE = 0x81
"""Message type: device -> host encoder sample."""
INFO = 0x82
"""Message type: device -> host description of the device and its half of the session."""
TYPE_NAMES = {COMMAND: 'COMMAND', HELLO: 'HELLO', SAMPLE: 'SAMPLE', INFO: 'INFO'}
"""Name of each message type (for error messages and logs)."""

V_MAX_V = limits.V_MAX_V
"""Highest muscle voltage the protocol carries in V (the HV amplifiers' range, 8000 V: the
wire format's range in doc/protocol.md; :data:`hasel_ssm_ros.limits.V_MAX_V`)."""
DEFAULT_COUNTS_PER_REV = 4096
"""Encoder counts per revolution of the rig's 12-bit magnetic encoder."""
SEQUENCE_MAX = 0xFFFFFFFFFFFFFFFF
"""Largest sequence number (u64: at 1 kHz it does not wrap in 5e8 years)."""

MAC_BYTES = 16
"""Length of the MAC in bytes: HMAC-SHA256 truncated to its first 128 bits."""
NONCE_BYTES = 16
"""Length of the host's and the device's session nonces in bytes."""
KEY_MIN_BYTES = 32
"""Shortest long-term key in bytes (256 bits)."""
UNAUTHENTICATED_KEY = bytes(32)
"""The well-known all-zero key of an unauthenticated link (doc/protocol.md): the same frames,
MACs that only catch accidents.  A device uses it only when told to explicitly."""
SESSION_LABEL = b'hasel_ssm link v2 session'
"""Domain-separation label of :func:`session_key`."""

CLUTCH_RIGHT = 0x01
"""Clutch bit of the right clutch."""
CLUTCH_LEFT = 0x02
"""Clutch bit of the left clutch."""

FLAG_CLEAR_FAULTS = 0x01
"""COMMAND flag: clear the device's latched faults (e-stop once released, over-voltage,
limit).  Only in a COMMAND of the safe state (0 V, both clutches released)."""
FLAGS_DEFINED = FLAG_CLEAR_FAULTS
"""Mask of the COMMAND flags defined in this version."""

STATUS_WATCHDOG = 0x01
"""SAMPLE status: the command watchdog expired, outputs off."""
STATUS_ESTOP = 0x02
"""SAMPLE status: e-stop pressed or not yet cleared, outputs off."""
STATUS_OVER_VOLTAGE = 0x04
"""SAMPLE status: latched amplifier over-voltage, outputs off."""
STATUS_ENCODER_FAULT = 0x08
"""SAMPLE status: encoder read failed, counts repeat the last good value."""
STATUS_OVERRUN = 0x10
"""SAMPLE status: the period was computed more than one period late."""
STATUS_RX_ERROR = 0x20
"""SAMPLE status: a malformed or out-of-order datagram arrived since the last SAMPLE."""
STATUS_LIMIT = 0x40
"""SAMPLE status: a COMMAND broke the device's own limits (latched until CLEAR_FAULTS at
0 V): outputs off."""
STATUS_AUTH_ERROR = 0x80
"""SAMPLE status: a datagram that failed authentication (forged, of another session, from
another host) arrived since the last SAMPLE."""
STATUS_DEFINED = 0xFF
"""Mask of the status bits defined in this version."""
STATUS_OUTPUTS_OFF = STATUS_WATCHDOG | STATUS_ESTOP | STATUS_OVER_VOLTAGE | STATUS_LIMIT
"""Status bits under which the device drives 0 V and releases both clutches."""
STATUS_LATCHED = STATUS_ESTOP | STATUS_OVER_VOLTAGE | STATUS_LIMIT
"""Status bits that stay until a CLEAR_FAULTS (an e-stop also until it is released)."""
STATUS_NAMES = {STATUS_WATCHDOG: 'WATCHDOG', STATUS_ESTOP: 'ESTOP',
                STATUS_OVER_VOLTAGE: 'OVER_VOLTAGE', STATUS_ENCODER_FAULT: 'ENCODER_FAULT',
                STATUS_OVERRUN: 'OVERRUN', STATUS_RX_ERROR: 'RX_ERROR',
                STATUS_LIMIT: 'LIMIT', STATUS_AUTH_ERROR: 'AUTH_ERROR'}
"""Name of each status bit."""

INFO_FLAG_ENERGISED = 0x01
"""INFO flag: the device drives a voltage or an engaged clutch, so it accepts no new session
(it stays pinned to its host until its outputs are safe)."""
INFO_FLAGS_DEFINED = INFO_FLAG_ENERGISED
"""Mask of the INFO flags defined in this version."""

_HEADER = struct.Struct('<2sBB')
_COMMAND = struct.Struct('<2sBBQQffBB')
_SAMPLE = struct.Struct('<2sBBQQQQiffBB')
_HELLO = struct.Struct(f'<2sBBQ{NONCE_BYTES}s')
_INFO = struct.Struct(f'<2sBBQ{NONCE_BYTES}s{NONCE_BYTES}sIIIfffIBB')
_F32 = struct.Struct('<f')
_BODIES = {COMMAND: _COMMAND, HELLO: _HELLO, SAMPLE: _SAMPLE, INFO: _INFO}
DATAGRAM_BYTES = {t: s.size + MAC_BYTES for t, s in _BODIES.items()}
"""Size in bytes of each message type's datagram (body + MAC)."""
MIN_DATAGRAM_BYTES = min(DATAGRAM_BYTES.values())
"""Size of the shortest frame in bytes."""
MAX_DATAGRAM_BYTES = max(DATAGRAM_BYTES.values())
"""Size of the longest frame in bytes."""
SESSION_TYPES = (COMMAND, SAMPLE)
"""Message types authenticated under the session key (HELLO and INFO: the long-term key)."""


class ProtocolError(ValueError):
    """A datagram (or the fields of one to be built) violates the protocol; one-line message."""


class AuthenticationError(ProtocolError):
    """A datagram's MAC does not verify: forged, corrupted, another key's or session's."""


@dataclass(frozen=True)
class Command:
    """
    Decoded COMMAND (host -> device).

    Attributes
    ----------
    sequence : int
        Command counter, 1 .. 2**64-1, increasing within a session.
    stamp_ns : int
        Stamp of the joint sample the command answers, in ns.
    V_right_V, V_left_V : float
        Muscle voltages in V (float32 precision), 0 .. 8000.
    clutch_right, clutch_left : int
        Clutch outputs, 0 released / 1 engaged (never both 1).
    flags : int
        Flag bits (:data:`FLAG_CLEAR_FAULTS`).

    """

    sequence: int
    stamp_ns: int
    V_right_V: float
    V_left_V: float
    clutch_right: int
    clutch_left: int
    flags: int = 0

    @property
    def outputs(self) -> tuple:
        """Return ``(V_right_V, V_left_V, clutch_right, clutch_left)``."""
        return (self.V_right_V, self.V_left_V, self.clutch_right, self.clutch_left)


@dataclass(frozen=True)
class Sample:
    """
    Decoded SAMPLE (device -> host).

    Attributes
    ----------
    sequence : int
        Device period counter since boot.
    device_time_us : int
        Device time of the encoder reading in us since the device booted.
    command_sequence : int
        Sequence of the last valid command of this session (0: none yet).
    command_stamp_ns : int
        That command's ``stamp_ns`` (0: none yet).
    encoder_counts : int
        Joint angle in encoder counts (see :meth:`angle_rad`).
    V_right_V, V_left_V : float
        Voltage setpoints the device drives this period in V.
    clutch_right, clutch_left : int
        Clutch outputs the device drives this period (0/1).
    status : int
        Status bits (``STATUS_*``).

    """

    sequence: int
    device_time_us: int
    command_sequence: int
    command_stamp_ns: int
    encoder_counts: int
    V_right_V: float
    V_left_V: float
    clutch_right: int
    clutch_left: int
    status: int = 0

    def angle_rad(self, counts_per_rev: int = DEFAULT_COUNTS_PER_REV) -> float:
        """
        Return the joint angle in rad.

        Parameters
        ----------
        counts_per_rev : int, optional
            Encoder resolution (from the device's INFO; default 4096).

        """
        return counts_to_rad(self.encoder_counts, counts_per_rev)

    @property
    def outputs(self) -> tuple:
        """Return the driven ``(V_right_V, V_left_V, clutch_right, clutch_left)``."""
        return (self.V_right_V, self.V_left_V, self.clutch_right, self.clutch_left)

    @property
    def outputs_off(self) -> bool:
        """Return True if the device forced both muscles to 0 V and released both clutches."""
        return bool(self.status & STATUS_OUTPUTS_OFF)

    @property
    def watchdog(self) -> bool:
        """Return True if the command watchdog has expired."""
        return bool(self.status & STATUS_WATCHDOG)

    @property
    def status_names(self) -> tuple:
        """Return the names of the set status bits, lowest bit first."""
        return status_names(self.status)


@dataclass(frozen=True)
class Hello:
    """
    Decoded HELLO (host -> device).

    Attributes
    ----------
    sequence : int
        Request id (u64), echoed by the INFO.
    host_nonce : bytes
        The host's fresh random session nonce ``N_h`` (16 bytes).

    """

    sequence: int
    host_nonce: bytes


@dataclass(frozen=True)
class Info:
    """
    Decoded INFO (device -> host), the answer to a HELLO.

    Attributes
    ----------
    sequence : int
        The HELLO's sequence.
    host_nonce : bytes
        The HELLO's ``N_h``, echoed.
    device_nonce : bytes
        The device's fresh random nonce ``N_d`` of this session offer.
    counts_per_rev : int
        Encoder counts per revolution.
    period_us : int
        Sample period in us.
    watchdog_us : int
        Command watchdog in us.
    V_max_V : float
        Highest voltage the device drives in V (a COMMAND above it breaks the device's limits).
    dV_max_V : float
        Largest rise of a driven voltage per period in V (the device's slew limiter).
    dV_trip_V : float
        A COMMAND more than this above the voltage the device drives breaks its limits, in V.
    tau_eng_us : int
        A clutch must have been driven engaged this long before its muscle gets a voltage, us.
    status : int
        The device's status bits when it answered (latched faults show here).
    flags : int
        :data:`INFO_FLAG_ENERGISED`: no new session is accepted now.

    """

    sequence: int
    host_nonce: bytes
    device_nonce: bytes
    counts_per_rev: int
    period_us: int
    watchdog_us: int
    V_max_V: float
    dV_max_V: float
    dV_trip_V: float
    tau_eng_us: int
    status: int = 0
    flags: int = 0

    @property
    def energised(self) -> bool:
        """Return whether the device was energised, pinned to its host, when it answered."""
        return bool(self.flags & INFO_FLAG_ENERGISED)


Message = Union[Command, Sample, Hello, Info]
"""Any decoded datagram."""


# ---------------------------------------------------------------------------- helpers
def counts_to_rad(counts: int, counts_per_rev: int = DEFAULT_COUNTS_PER_REV) -> float:
    """
    Convert encoder counts to an angle in rad.

    Parameters
    ----------
    counts : int
        Encoder counts.
    counts_per_rev : int, optional
        Encoder resolution (default 4096).

    """
    return 2.0 * math.pi * counts / counts_per_rev


def rad_to_counts(angle_rad: float, counts_per_rev: int = DEFAULT_COUNTS_PER_REV) -> int:
    """
    Convert an angle in rad to the nearest encoder count.

    Parameters
    ----------
    angle_rad : float
        Angle in rad (finite).
    counts_per_rev : int, optional
        Encoder resolution (default 4096).

    """
    return int(round(angle_rad * counts_per_rev / (2.0 * math.pi)))


def next_sequence(sequence: int) -> int:
    """
    Return the sequence number after ``sequence`` (1 after 0).

    Parameters
    ----------
    sequence : int
        Present sequence number (0 before the first datagram).

    Raises
    ------
    ProtocolError
        At :data:`SEQUENCE_MAX` (never reached in practice; a session must then end).

    """
    if sequence >= SEQUENCE_MAX:
        raise ProtocolError('sequence exhausted (2**64-1): start a new session')
    return int(sequence) + 1


def sequence_delta(new: int, old: int) -> int:
    """
    Return how far sequence ``new`` is ahead of ``old``: ``new - old``.

    Version 2 sequences are u64 and never wrap (version 1 compared u32 sequences in
    serial-number arithmetic), so this is the plain difference: > 0 if ``new`` is newer.

    Parameters
    ----------
    new, old : int
        Sequence numbers (u64).

    """
    return int(new) - int(old)


def status_names(status: int) -> tuple:
    """
    Return the names of the status bits set in ``status``, lowest bit first.

    Parameters
    ----------
    status : int
        Status byte of a SAMPLE.

    """
    return tuple(name for bit, name in sorted(STATUS_NAMES.items()) if status & bit)


def float32(value: float) -> float:
    """Round ``value`` to the nearest float32, as the wire carries it."""
    return _F32.unpack(_F32.pack(value))[0]


def check_key(key, what: str = 'key') -> bytes:
    """
    Return ``key`` as bytes if it is a usable long-term key; raise ProtocolError otherwise.

    Parameters
    ----------
    key : bytes-like
        At least :data:`KEY_MIN_BYTES` bytes.
    what : str, optional
        How the key is named in the message (the message never shows its bytes).

    """
    if not isinstance(key, (bytes, bytearray, memoryview)):
        raise ProtocolError(f'{what} must be bytes, got {type(key).__name__}')
    key = bytes(key)
    if len(key) < KEY_MIN_BYTES:
        raise ProtocolError(f'{what} has {len(key)} bytes, at least {KEY_MIN_BYTES} are needed')
    return key


_MAC_STATES: dict = {}
"""Key -> HMAC-SHA256 object keyed with it (copied per MAC: the key's pads are hashed once)."""
_MAC_STATES_MAX = 16


def mac(key: bytes, body: bytes) -> bytes:
    """
    Return the MAC of ``body``: HMAC-SHA256 under ``key``, its first :data:`MAC_BYTES` bytes.

    Parameters
    ----------
    key : bytes
        The long-term key (HELLO, INFO) or the session key (COMMAND, SAMPLE).
    body : bytes
        All bytes of the datagram before the MAC.

    """
    state = _MAC_STATES.get(key)
    if state is None:
        if len(_MAC_STATES) >= _MAC_STATES_MAX:
            _MAC_STATES.clear()
        state = _MAC_STATES[key] = hmac.new(key, digestmod=hashlib.sha256)
    h = state.copy()
    h.update(body)
    return h.digest()[:MAC_BYTES]


def session_key(key: bytes, host_nonce: bytes, device_nonce: bytes) -> bytes:
    """
    Return the session key ``K_s = HMAC-SHA256(K, SESSION_LABEL || N_h || N_d)`` (32 bytes).

    Parameters
    ----------
    key : bytes
        The long-term key ``K``.
    host_nonce, device_nonce : bytes
        ``N_h`` of the HELLO and ``N_d`` of the INFO that answered it (16 bytes each).

    """
    _nonce('host_nonce', host_nonce)
    _nonce('device_nonce', device_nonce)
    return hmac.digest(key, SESSION_LABEL + bytes(host_nonce) + bytes(device_nonce), 'sha256')


def _uint(name: str, value, bits: int) -> int:
    """Return ``value`` as an int in ``[0, 2**bits)``; raise ProtocolError naming it."""
    if type(value) is int and 0 <= value < (1 << bits):      # the common case, quickly
        return value
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ProtocolError(f'{name} must be an integer, got {value!r}')
    value = int(value)
    if not 0 <= value < (1 << bits):
        raise ProtocolError(f'{name}={value} outside the u{bits} range [0, {(1 << bits) - 1}]')
    return value


def _nonce(name: str, value) -> bytes:
    if not isinstance(value, (bytes, bytearray)) or len(value) != NONCE_BYTES:
        raise ProtocolError(f'{name} must be {NONCE_BYTES} bytes')
    return bytes(value)


def _voltage(name: str, value) -> float:
    """Return ``value`` as a float in ``[0, V_MAX_V]``; raise ProtocolError naming it."""
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ProtocolError(f'voltage {name} must be a number, got {value!r}') from None
    _check_voltage_field(name, v)
    return v


def _check_voltage_field(name: str, v: float) -> None:
    """Raise ProtocolError for a voltage that is not finite or out of range."""
    if not math.isfinite(v):
        raise ProtocolError(f'non-finite voltage {name}={v!r}')
    if not 0.0 <= v <= V_MAX_V:
        raise ProtocolError(f'voltage {name}={v!r} outside [0, {V_MAX_V:g}] V')


def _check_clutch_bits(bits: int) -> None:
    """Raise ProtocolError unless ``bits`` is 0, 1 (right) or 2 (left)."""
    if bits & ~(CLUTCH_RIGHT | CLUTCH_LEFT):
        raise ProtocolError(f'invalid clutch bits 0x{bits:02x}: only bit0 (right) and bit1 '
                            f'(left) are defined')
    if bits == CLUTCH_RIGHT | CLUTCH_LEFT:
        raise ProtocolError('invalid clutch bits 0x03: both clutches engaged is never '
                            'commanded or driven')


_CLUTCH_BITS = {(0, 0): 0, (1, 0): CLUTCH_RIGHT, (0, 1): CLUTCH_LEFT}


def _clutch_bits(clutch_right, clutch_left) -> int:
    """Return the clutch byte of two 0/1 outputs; raise ProtocolError otherwise."""
    try:
        bits = _CLUTCH_BITS.get((clutch_right, clutch_left))
    except TypeError:                 # unhashable: the checks below name it
        bits = None
    if bits is not None and not isinstance(clutch_right, (str, bytes)):
        return bits
    bits = 0
    for name, value, bit in (('clutch_right', clutch_right, CLUTCH_RIGHT),
                             ('clutch_left', clutch_left, CLUTCH_LEFT)):
        try:
            ok = value in (0, 1) and not isinstance(value, (str, bytes))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ProtocolError(f'{name} must be 0 or 1, got {value!r}')
        if value:
            bits |= bit
    _check_clutch_bits(bits)
    return bits


def _clutches(bits: int) -> tuple:
    """Return ``(clutch_right, clutch_left)``, 0 or 1 each, of a checked clutch byte."""
    return bits & CLUTCH_RIGHT, (bits & CLUTCH_LEFT) >> 1


def _check_reserved(value: int, defined: int, what: str) -> None:
    """Raise ProtocolError if ``value`` sets a bit outside ``defined`` (``what``: the byte)."""
    if value & ~defined:
        raise ProtocolError(f'reserved {what} bits 0x{value & ~defined:02x} set')


def _check_command(seq: int, vr: float, vl: float, bits: int, flags: int) -> None:
    if seq == 0:
        raise ProtocolError('COMMAND sequence 0 is reserved (it means "no command")')
    _check_voltage_field('V_right_V', vr)
    _check_voltage_field('V_left_V', vl)
    _check_clutch_bits(bits)
    _check_reserved(flags, FLAGS_DEFINED, 'flag')
    if flags & FLAG_CLEAR_FAULTS and (vr != 0.0 or vl != 0.0 or bits):
        raise ProtocolError('CLEAR_FAULTS only in a COMMAND of the safe state (0 V, both '
                            'clutches released)')


def _check_info(counts_per_rev: int, period_us: int, watchdog_us: int, v_max: float,
                dv_max: float, dv_trip: float, flags: int) -> None:
    for name, value in (('counts_per_rev', counts_per_rev), ('period_us', period_us),
                        ('watchdog_us', watchdog_us)):
        if value == 0:
            raise ProtocolError(f'INFO {name} must be > 0, got 0')
    for name, value in (('V_max_V', v_max), ('dV_max_V', dv_max), ('dV_trip_V', dv_trip)):
        _check_voltage_field(name, value)
        if value == 0.0:
            raise ProtocolError(f'INFO {name} must be > 0, got 0.0')
    if dv_trip < dv_max:
        raise ProtocolError(f'INFO dV_trip_V={dv_trip!r} below dV_max_V={dv_max!r}')
    _check_reserved(flags, INFO_FLAGS_DEFINED, 'INFO flag')


def _seal(key: bytes, body: bytes) -> bytes:
    """Append the MAC of ``body`` under ``key``."""
    return body + mac(key, body)


def frame_type(data, types: Optional[Iterable[int]] = None) -> int:
    """
    Check a datagram's length and header (nothing keyed) and return its message type.

    Parameters
    ----------
    data : bytes-like
        The datagram.
    types : iterable of int, optional
        Message types the caller accepts; any other valid type is refused.  Default: all.

    Raises
    ------
    ProtocolError
        Short, long, bad magic, another version, an unknown or refused type (one line).

    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ProtocolError(f'a datagram must be bytes, got {type(data).__name__}')
    n = len(data)
    if n < _HEADER.size:
        raise ProtocolError(f'short datagram: {n} bytes, a frame has at least '
                            f'{MIN_DATAGRAM_BYTES}')
    magic, version, msg_type = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError(f'bad magic {magic!r}, expected {MAGIC!r}')
    if version != VERSION:
        raise ProtocolError(f'unsupported protocol version {version}, this end speaks '
                            f'{VERSION}')
    if msg_type not in TYPE_NAMES:
        raise ProtocolError(f'unknown message type 0x{msg_type:02x}')
    name = TYPE_NAMES[msg_type]
    if types is not None and msg_type not in types:
        expected = ', '.join(TYPE_NAMES[t] for t in types)
        raise ProtocolError(f'unexpected message type {name} (0x{msg_type:02x}), expected '
                            f'{expected}')
    size = DATAGRAM_BYTES[msg_type]
    if n != size:
        kind = 'short' if n < size else 'long'
        raise ProtocolError(f'{kind} {name} datagram: {n} bytes, expected {size}')
    return msg_type


def _verify(data: bytes, key: bytes, msg_type: int) -> None:
    body = data[:-MAC_BYTES]
    if not hmac.compare_digest(mac(key, body), data[-MAC_BYTES:]):
        raise AuthenticationError(f'{TYPE_NAMES[msg_type]} datagram failed authentication '
                                  f'(MAC mismatch: forged, corrupted, or another key or session)')


# ---------------------------------------------------------------------------- COMMAND
def encode_command(session_key: bytes, sequence: int, stamp_ns: int, V_right_V: float,
                   V_left_V: float, clutch_right: int, clutch_left: int,
                   flags: int = 0) -> bytes:
    """
    Build a COMMAND datagram.

    Parameters
    ----------
    session_key : bytes
        The session key ``K_s`` (:func:`session_key`).
    sequence : int
        Command counter, 1 .. 2**64-1 (see :func:`next_sequence`).
    stamp_ns : int
        Stamp of the joint sample the command answers, in ns (u64).
    V_right_V, V_left_V : float
        Muscle voltages in V, finite and in ``[0, 8000]`` (sent as float32).
    clutch_right, clutch_left : int
        Clutch outputs, 0 or 1 each, not both 1.
    flags : int, optional
        Flag bits (:data:`FLAG_CLEAR_FAULTS`, only with 0 V and both clutches released);
        reserved bits must be 0.

    Returns
    -------
    bytes
        The 46-byte datagram.

    Raises
    ------
    ProtocolError
        If a field is invalid (the message names it).

    """
    sequence = _uint('sequence', sequence, 64)
    stamp_ns = _uint('stamp_ns', stamp_ns, 64)
    vr = _voltage('V_right_V', V_right_V)
    vl = _voltage('V_left_V', V_left_V)
    bits = _clutch_bits(clutch_right, clutch_left)
    flags = _uint('flags', flags, 8)
    _check_command(sequence, vr, vl, bits, flags)
    return _seal(session_key, _COMMAND.pack(MAGIC, VERSION, COMMAND, sequence, stamp_ns, vr, vl,
                                            bits, flags))


def _decode_command(data: bytes) -> Command:
    _, _, _, seq, stamp, vr, vl, bits, flags = _COMMAND.unpack_from(data)
    _check_command(seq, vr, vl, bits, flags)
    return Command(seq, stamp, vr, vl, *_clutches(bits), flags)


def decode_command(data, session_key: bytes) -> Command:
    """Decode and validate a COMMAND datagram: :func:`decode` accepting COMMAND only."""
    return decode(data, session_key, (COMMAND,))


# ---------------------------------------------------------------------------- SAMPLE
def encode_sample(session_key: bytes, sequence: int, device_time_us: int,
                  command_sequence: int, command_stamp_ns: int, encoder_counts: int,
                  V_right_V: float, V_left_V: float, clutch_right: int, clutch_left: int,
                  status: int = 0) -> bytes:
    """
    Build a SAMPLE datagram.

    Parameters
    ----------
    session_key : bytes
        The session key ``K_s``.
    sequence : int
        Device period counter (u64).
    device_time_us : int
        Device time of the encoder reading in us (u64).
    command_sequence : int
        Sequence of the last valid command of this session, 0 if none (u64).
    command_stamp_ns : int
        That command's stamp in ns, 0 if none (u64).
    encoder_counts : int
        Joint angle in encoder counts (i32).
    V_right_V, V_left_V : float
        Voltage setpoints driven this period in V, finite and in ``[0, 8000]``.
    clutch_right, clutch_left : int
        Clutch outputs driven this period, 0 or 1 each, not both 1.
    status : int, optional
        Status bits (``STATUS_*``).

    Returns
    -------
    bytes
        The 66-byte datagram.

    Raises
    ------
    ProtocolError
        If a field is invalid (the message names it).

    """
    sequence = _uint('sequence', sequence, 64)
    device_time_us = _uint('device_time_us', device_time_us, 64)
    command_sequence = _uint('command_sequence', command_sequence, 64)
    command_stamp_ns = _uint('command_stamp_ns', command_stamp_ns, 64)
    if isinstance(encoder_counts, bool) or not isinstance(encoder_counts, numbers.Integral):
        raise ProtocolError(f'encoder_counts must be an integer, got {encoder_counts!r}')
    encoder_counts = int(encoder_counts)
    if not -0x80000000 <= encoder_counts <= 0x7FFFFFFF:
        raise ProtocolError(f'encoder_counts={encoder_counts} outside the i32 range')
    vr = _voltage('V_right_V', V_right_V)
    vl = _voltage('V_left_V', V_left_V)
    bits = _clutch_bits(clutch_right, clutch_left)
    status = _uint('status', status, 8)
    return _seal(session_key, _SAMPLE.pack(MAGIC, VERSION, SAMPLE, sequence, device_time_us,
                                           command_sequence, command_stamp_ns, encoder_counts,
                                           vr, vl, bits, status))


def _decode_sample(data: bytes) -> Sample:
    (_, _, _, seq, t_us, cmd_seq, cmd_stamp, counts, vr, vl, bits,
     status) = _SAMPLE.unpack_from(data)
    _check_voltage_field('V_right_V', vr)
    _check_voltage_field('V_left_V', vl)
    _check_clutch_bits(bits)
    return Sample(seq, t_us, cmd_seq, cmd_stamp, counts, vr, vl, *_clutches(bits), status)


def decode_sample(data, session_key: bytes) -> Sample:
    """Decode and validate a SAMPLE datagram: :func:`decode` accepting SAMPLE only."""
    return decode(data, session_key, (SAMPLE,))


# ---------------------------------------------------------------------------- HELLO / INFO
def encode_hello(key: bytes, sequence: int, host_nonce: bytes) -> bytes:
    """
    Build a HELLO datagram.

    Parameters
    ----------
    key : bytes
        The long-term key ``K``.
    sequence : int
        Request id (u64), echoed by the INFO.
    host_nonce : bytes
        ``N_h``: 16 fresh random bytes (``os.urandom``), never used twice.

    Returns
    -------
    bytes
        The 44-byte datagram.

    """
    return _seal(key, _HELLO.pack(MAGIC, VERSION, HELLO, _uint('sequence', sequence, 64),
                                  _nonce('host_nonce', host_nonce)))


def _decode_hello(data: bytes) -> Hello:
    _, _, _, seq, nonce = _HELLO.unpack_from(data)
    return Hello(seq, nonce)


def encode_info(key: bytes, sequence: int, host_nonce: bytes, device_nonce: bytes,
                counts_per_rev: int, period_us: int, watchdog_us: int, V_max_V: float,
                dV_max_V: float, dV_trip_V: float, tau_eng_us: int, status: int = 0,
                flags: int = 0) -> bytes:
    """
    Build an INFO datagram.

    Parameters
    ----------
    key : bytes
        The long-term key ``K``.
    sequence : int
        The answered HELLO's sequence (u64).
    host_nonce : bytes
        The answered HELLO's ``N_h`` (16 bytes).
    device_nonce : bytes
        ``N_d``: 16 fresh random bytes of this answer.
    counts_per_rev : int
        Encoder counts per revolution, > 0 (u32).
    period_us : int
        Sample period in us, > 0 (u32).
    watchdog_us : int
        Command watchdog in us, > 0 (u32).
    V_max_V, dV_max_V, dV_trip_V : float
        The device's limits in V (see :class:`Info`), each in ``(0, 8000]``,
        ``dV_trip_V >= dV_max_V``.
    tau_eng_us : int
        The device's clutch engagement time in us (u32).
    status : int, optional
        The device's status bits.
    flags : int, optional
        :data:`INFO_FLAG_ENERGISED`.

    Returns
    -------
    bytes
        The 90-byte datagram.

    Raises
    ------
    ProtocolError
        If a field is invalid (the message names it).

    """
    sequence = _uint('sequence', sequence, 64)
    values = [_uint(name, value, 32) for name, value in (
        ('counts_per_rev', counts_per_rev), ('period_us', period_us),
        ('watchdog_us', watchdog_us))]
    volts = [float32(_voltage(name, value)) for name, value in (
        ('V_max_V', V_max_V), ('dV_max_V', dV_max_V), ('dV_trip_V', dV_trip_V))]
    tau = _uint('tau_eng_us', tau_eng_us, 32)
    status = _uint('status', status, 8)
    flags = _uint('flags', flags, 8)
    _check_info(*values, *volts, flags)
    return _seal(key, _INFO.pack(MAGIC, VERSION, INFO, sequence,
                                 _nonce('host_nonce', host_nonce),
                                 _nonce('device_nonce', device_nonce), *values, *volts, tau,
                                 status, flags))


def _decode_info(data: bytes) -> Info:
    (_, _, _, seq, nh, nd, cpr, period_us, watchdog_us, v_max, dv_max, dv_trip, tau, status,
     flags) = _INFO.unpack_from(data)
    _check_info(cpr, period_us, watchdog_us, v_max, dv_max, dv_trip, flags)
    return Info(seq, nh, nd, cpr, period_us, watchdog_us, v_max, dv_max, dv_trip, tau, status,
                flags)


_DECODERS = {COMMAND: _decode_command, HELLO: _decode_hello, SAMPLE: _decode_sample,
             INFO: _decode_info}


def decode(data, key: bytes, types: Optional[Iterable[int]] = None) -> Message:
    """
    Authenticate, decode and validate any datagram of this protocol.

    Parameters
    ----------
    data : bytes-like
        The datagram.
    key : bytes
        The key its MAC must verify under: the long-term key for HELLO and INFO, the session
        key for COMMAND and SAMPLE (:data:`SESSION_TYPES`); see :func:`frame_type` to learn
        the type first.
    types : iterable of int, optional
        Message types the caller accepts (e.g. ``(COMMAND,)``); any other valid type is
        refused.  Default: all.

    Returns
    -------
    Command, Sample, Hello or Info
        The decoded message.

    Raises
    ------
    AuthenticationError
        If the MAC does not verify (checked before any field).
    ProtocolError
        If the datagram is malformed or of a refused type (the message says why).

    """
    if types is not None and type(types) is not tuple:
        types = tuple(types)
    msg_type = frame_type(data, types)
    if type(data) is not bytes:
        data = bytes(data)
    _verify(data, key, msg_type)
    return _DECODERS[msg_type](data)
