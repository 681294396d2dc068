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
Datagram protocol between the ``hardware_bridge`` and the joint's DAQ (version 1, UDP).

Encoders and decoders of the four datagrams (COMMAND, HELLO host -> device; SAMPLE, INFO
device -> host), their field checks and the sequence arithmetic.  The wire format, the
status bits and the ordering rules are specified in ``doc/protocol.md``; the socket end is
:class:`hasel_ssm_ros.device.client.BridgeClient`.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import numbers
import struct
from typing import Iterable, Optional, Union
import zlib

from hasel_ssm_ros import limits

MAGIC = b'HS'
"""First two bytes of every datagram."""
VERSION = 1
"""Protocol version this module speaks."""

COMMAND = 0x01
"""Message type: host -> device muscle command."""
HELLO = 0x02
"""Message type: host -> device request for an INFO."""
SAMPLE = 0x81
"""Message type: device -> host encoder sample."""
INFO = 0x82
"""Message type: device -> host description of the device."""
TYPE_NAMES = {COMMAND: 'COMMAND', HELLO: 'HELLO', SAMPLE: 'SAMPLE', INFO: 'INFO'}
"""Name of each message type (for error messages and logs)."""

V_MAX_V = limits.V_MAX_V
"""Highest muscle voltage the protocol carries in V (the HV amplifiers' range, 8000 V: the
wire format's range in doc/protocol.md; :data:`hasel_ssm_ros.limits.V_MAX_V`)."""
DEFAULT_COUNTS_PER_REV = 4096
"""Encoder counts per revolution of the rig's 12-bit magnetic encoder."""
SEQUENCE_MAX = 0xFFFFFFFF
"""Largest sequence number (u32)."""
RESYNC_WINDOW = 1000
"""A sequence this far behind the last accepted one (or further) means a peer restart."""

CLUTCH_RIGHT = 0x01
"""Clutch bit of the right clutch."""
CLUTCH_LEFT = 0x02
"""Clutch bit of the left clutch."""

FLAG_CLEAR_FAULTS = 0x01
"""COMMAND flag: clear the device's latched faults (e-stop once released, over-voltage)."""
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
STATUS_DEFINED = 0x3F
"""Mask of the status bits defined in this version."""
STATUS_OUTPUTS_OFF = STATUS_WATCHDOG | STATUS_ESTOP | STATUS_OVER_VOLTAGE
"""Status bits under which the device drives 0 V and releases both clutches."""
STATUS_NAMES = {STATUS_WATCHDOG: 'WATCHDOG', STATUS_ESTOP: 'ESTOP',
                STATUS_OVER_VOLTAGE: 'OVER_VOLTAGE', STATUS_ENCODER_FAULT: 'ENCODER_FAULT',
                STATUS_OVERRUN: 'OVERRUN', STATUS_RX_ERROR: 'RX_ERROR'}
"""Name of each status bit."""

_COMMAND = struct.Struct('<2sBBIQffBB')
_SAMPLE = struct.Struct('<2sBBIQIQiffBB')
_HELLO = struct.Struct('<2sBBI')
_INFO = struct.Struct('<2sBBIIIIf')
_CRC = struct.Struct('<I')
_BODIES = {COMMAND: _COMMAND, HELLO: _HELLO, SAMPLE: _SAMPLE, INFO: _INFO}
MIN_DATAGRAM_BYTES = _HELLO.size + _CRC.size
"""Size of the shortest frame (a HELLO) in bytes."""
DATAGRAM_BYTES = {t: s.size + _CRC.size for t, s in _BODIES.items()}
"""Size in bytes of each message type's datagram."""
MAX_DATAGRAM_BYTES = max(DATAGRAM_BYTES.values())
"""Size of the longest frame in bytes."""


class ProtocolError(ValueError):
    """A datagram (or the fields of one to be built) violates the protocol; one-line message."""


@dataclass(frozen=True)
class Command:
    """
    Decoded COMMAND (host -> device).

    Attributes
    ----------
    sequence : int
        Command counter, 1 .. 2**32-1.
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


@dataclass(frozen=True)
class Sample:
    """
    Decoded SAMPLE (device -> host).

    Attributes
    ----------
    sequence : int
        Device period counter.
    device_time_us : int
        Device time of the encoder reading in us since the device booted.
    command_sequence : int
        Sequence of the last valid command the device received (0: none yet).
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
        Request id, echoed by the INFO.

    """

    sequence: int


@dataclass(frozen=True)
class Info:
    """
    Decoded INFO (device -> host).

    Attributes
    ----------
    sequence : int
        The HELLO's sequence (0 when sent unasked).
    counts_per_rev : int
        Encoder counts per revolution.
    period_us : int
        Sample period in us.
    watchdog_us : int
        Command watchdog in us.
    V_max_V : float
        Highest voltage the device drives in V.

    """

    sequence: int
    counts_per_rev: int
    period_us: int
    watchdog_us: int
    V_max_V: float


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


def sequence_delta(new: int, old: int) -> int:
    """
    Return how far sequence ``new`` is ahead of ``old`` in serial-number arithmetic.

    Parameters
    ----------
    new, old : int
        Sequence numbers (u32).

    Returns
    -------
    int
        In ``[-2**31, 2**31)``: > 0 if ``new`` is newer, 0 if equal, < 0 if older.

    """
    d = (int(new) - int(old)) & 0xFFFFFFFF
    return d - 0x100000000 if d >= 0x80000000 else d


def next_sequence(sequence: int) -> int:
    """
    Return the sequence number after ``sequence``: 1 .. 2**32-1, skipping 0 on wrap-around.

    Parameters
    ----------
    sequence : int
        Present sequence number (0 before the first datagram).

    """
    return int(sequence) % SEQUENCE_MAX + 1


def status_names(status: int) -> tuple:
    """
    Return the names of the status bits set in ``status``, lowest bit first.

    Parameters
    ----------
    status : int
        Status byte of a SAMPLE.

    """
    return tuple(name for bit, name in sorted(STATUS_NAMES.items()) if status & bit)


def _uint(name: str, value, bits: int) -> int:
    """Return ``value`` as an int in ``[0, 2**bits)``; raise ProtocolError naming it."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ProtocolError(f'{name} must be an integer, got {value!r}')
    value = int(value)
    if not 0 <= value < (1 << bits):
        raise ProtocolError(f'{name}={value} outside the u{bits} range [0, {(1 << bits) - 1}]')
    return value


def _voltage(name: str, value) -> float:
    """Return ``value`` as a float in ``[0, V_MAX_V]``; raise ProtocolError naming it."""
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ProtocolError(f'voltage {name} must be a number, got {value!r}') from None
    _check_voltage_field(name, v)
    return v


def _check_clutch_bits(bits: int) -> None:
    """Raise ProtocolError unless ``bits`` is 0, 1 (right) or 2 (left)."""
    if bits & ~(CLUTCH_RIGHT | CLUTCH_LEFT):
        raise ProtocolError(f'invalid clutch bits 0x{bits:02x}: only bit0 (right) and bit1 '
                            f'(left) are defined')
    if bits == CLUTCH_RIGHT | CLUTCH_LEFT:
        raise ProtocolError('invalid clutch bits 0x03: both clutches engaged is never '
                            'commanded or driven')


def _clutch_bits(clutch_right, clutch_left) -> int:
    """Return the clutch byte of two 0/1 outputs; raise ProtocolError otherwise."""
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


def _check_command_sequence(sequence: int) -> None:
    """Raise ProtocolError for the reserved COMMAND sequence 0."""
    if sequence == 0:
        raise ProtocolError('COMMAND sequence 0 is reserved (it means "no command")')


def _check_v_max(v_max: float) -> None:
    """Raise ProtocolError unless ``V_max_V`` is a voltage > 0."""
    _check_voltage_field('V_max_V', v_max)
    if v_max == 0.0:
        raise ProtocolError('V_max_V must be > 0, got 0.0')


def _frame(body: bytes) -> bytes:
    """Append the CRC-32 of ``body``."""
    return body + _CRC.pack(zlib.crc32(body))


def _check_frame(data, types: Optional[Iterable[int]] = None) -> tuple:
    """Check length, magic, version, type and CRC; return ``(type, bytes)``."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ProtocolError(f'a datagram must be bytes, got {type(data).__name__}')
    data = bytes(data)
    n = len(data)
    if n < MIN_DATAGRAM_BYTES:
        raise ProtocolError(f'short datagram: {n} bytes, a frame has at least '
                            f'{MIN_DATAGRAM_BYTES}')
    if data[:2] != MAGIC:
        raise ProtocolError(f'bad magic {data[:2]!r}, expected {MAGIC!r}')
    if data[2] != VERSION:
        raise ProtocolError(f'unsupported protocol version {data[2]}, this end speaks '
                            f'{VERSION}')
    msg_type = data[3]
    if msg_type not in TYPE_NAMES:
        raise ProtocolError(f'unknown message type 0x{msg_type:02x}')
    name = TYPE_NAMES[msg_type]
    if types is not None:
        types = tuple(types)
        if msg_type not in types:
            expected = ', '.join(TYPE_NAMES[t] for t in types)
            raise ProtocolError(f'unexpected message type {name} (0x{msg_type:02x}), '
                                f'expected {expected}')
    size = DATAGRAM_BYTES[msg_type]
    if n != size:
        kind = 'short' if n < size else 'long'
        raise ProtocolError(f'{kind} {name} datagram: {n} bytes, expected {size}')
    (crc,) = _CRC.unpack_from(data, size - _CRC.size)
    computed = zlib.crc32(data[:size - _CRC.size])
    if crc != computed:
        raise ProtocolError(f'CRC mismatch in {name} datagram: got 0x{crc:08x}, computed '
                            f'0x{computed:08x}')
    return msg_type, data


def _check_voltage_field(name: str, v: float) -> None:
    """Raise ProtocolError for a voltage that is not finite or out of range."""
    if not math.isfinite(v):
        raise ProtocolError(f'non-finite voltage {name}={v!r}')
    if not 0.0 <= v <= V_MAX_V:
        raise ProtocolError(f'voltage {name}={v!r} outside [0, {V_MAX_V:g}] V')


# ---------------------------------------------------------------------------- COMMAND
def encode_command(sequence: int, stamp_ns: int, V_right_V: float, V_left_V: float,
                   clutch_right: int, clutch_left: int, flags: int = 0) -> bytes:
    """
    Build a COMMAND datagram.

    Parameters
    ----------
    sequence : int
        Command counter, 1 .. 2**32-1 (see :func:`next_sequence`).
    stamp_ns : int
        Stamp of the joint sample the command answers, in ns (u64).
    V_right_V, V_left_V : float
        Muscle voltages in V, finite and in ``[0, 8000]`` (sent as float32).
    clutch_right, clutch_left : int
        Clutch outputs, 0 or 1 each, not both 1.
    flags : int, optional
        Flag bits (:data:`FLAG_CLEAR_FAULTS`); reserved bits must be 0.

    Returns
    -------
    bytes
        The 30-byte datagram.

    Raises
    ------
    ProtocolError
        If a field is invalid (the message names it).

    """
    sequence = _uint('sequence', sequence, 32)
    _check_command_sequence(sequence)
    stamp_ns = _uint('stamp_ns', stamp_ns, 64)
    vr = _voltage('V_right_V', V_right_V)
    vl = _voltage('V_left_V', V_left_V)
    bits = _clutch_bits(clutch_right, clutch_left)
    flags = _uint('flags', flags, 8)
    _check_reserved(flags, FLAGS_DEFINED, 'flag')
    return _frame(_COMMAND.pack(MAGIC, VERSION, COMMAND, sequence, stamp_ns, vr, vl, bits,
                                flags))


def _decode_command(data: bytes) -> Command:
    _, _, _, seq, stamp, vr, vl, bits, flags = _COMMAND.unpack_from(data)
    _check_command_sequence(seq)
    _check_voltage_field('V_right_V', vr)
    _check_voltage_field('V_left_V', vl)
    _check_clutch_bits(bits)
    _check_reserved(flags, FLAGS_DEFINED, 'flag')
    return Command(seq, stamp, vr, vl, *_clutches(bits), flags)


def decode_command(data) -> Command:
    """Decode and validate a COMMAND datagram: :func:`decode` accepting COMMAND only."""
    return decode(data, (COMMAND,))


# ---------------------------------------------------------------------------- SAMPLE
def encode_sample(sequence: int, device_time_us: int, command_sequence: int,
                  command_stamp_ns: int, encoder_counts: int, V_right_V: float,
                  V_left_V: float, clutch_right: int, clutch_left: int,
                  status: int = 0) -> bytes:
    """
    Build a SAMPLE datagram.

    Parameters
    ----------
    sequence : int
        Device period counter (u32).
    device_time_us : int
        Device time of the encoder reading in us (u64).
    command_sequence : int
        Sequence of the last valid command received, 0 if none (u32).
    command_stamp_ns : int
        That command's stamp in ns, 0 if none (u64).
    encoder_counts : int
        Joint angle in encoder counts (i32).
    V_right_V, V_left_V : float
        Voltage setpoints driven this period in V, finite and in ``[0, 8000]``.
    clutch_right, clutch_left : int
        Clutch outputs driven this period, 0 or 1 each, not both 1.
    status : int, optional
        Status bits (``STATUS_*``); reserved bits must be 0.

    Returns
    -------
    bytes
        The 46-byte datagram.

    Raises
    ------
    ProtocolError
        If a field is invalid (the message names it).

    """
    sequence = _uint('sequence', sequence, 32)
    device_time_us = _uint('device_time_us', device_time_us, 64)
    command_sequence = _uint('command_sequence', command_sequence, 32)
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
    _check_reserved(status, STATUS_DEFINED, 'status')
    return _frame(_SAMPLE.pack(MAGIC, VERSION, SAMPLE, sequence, device_time_us,
                               command_sequence, command_stamp_ns, encoder_counts, vr, vl,
                               bits, status))


def _decode_sample(data: bytes) -> Sample:
    (_, _, _, seq, t_us, cmd_seq, cmd_stamp, counts, vr, vl, bits,
     status) = _SAMPLE.unpack_from(data)
    _check_voltage_field('V_right_V', vr)
    _check_voltage_field('V_left_V', vl)
    _check_clutch_bits(bits)
    _check_reserved(status, STATUS_DEFINED, 'status')
    return Sample(seq, t_us, cmd_seq, cmd_stamp, counts, vr, vl, *_clutches(bits), status)


def decode_sample(data) -> Sample:
    """Decode and validate a SAMPLE datagram: :func:`decode` accepting SAMPLE only."""
    return decode(data, (SAMPLE,))


# ---------------------------------------------------------------------------- HELLO / INFO
def encode_hello(sequence: int) -> bytes:
    """
    Build a HELLO datagram.

    Parameters
    ----------
    sequence : int
        Request id (u32), echoed by the INFO.

    Returns
    -------
    bytes
        The 12-byte datagram.

    """
    return _frame(_HELLO.pack(MAGIC, VERSION, HELLO, _uint('sequence', sequence, 32)))


def _decode_hello(data: bytes) -> Hello:
    return Hello(_HELLO.unpack_from(data)[3])


def encode_info(sequence: int, counts_per_rev: int, period_us: int, watchdog_us: int,
                V_max_V: float) -> bytes:
    """
    Build an INFO datagram.

    Parameters
    ----------
    sequence : int
        The answered HELLO's sequence, 0 when sent unasked (u32).
    counts_per_rev : int
        Encoder counts per revolution, > 0 (u32).
    period_us : int
        Sample period in us, > 0 (u32).
    watchdog_us : int
        Command watchdog in us, > 0 (u32).
    V_max_V : float
        Highest voltage the device drives in V, in ``(0, 8000]``.

    Returns
    -------
    bytes
        The 28-byte datagram.

    Raises
    ------
    ProtocolError
        If a field is invalid (the message names it).

    """
    sequence = _uint('sequence', sequence, 32)
    values = [_uint(name, value, 32) for name, value in (
        ('counts_per_rev', counts_per_rev), ('period_us', period_us),
        ('watchdog_us', watchdog_us))]
    _check_info(*values)
    v_max = _voltage('V_max_V', V_max_V)
    _check_v_max(v_max)
    return _frame(_INFO.pack(MAGIC, VERSION, INFO, sequence, *values, v_max))


def _check_info(counts_per_rev: int, period_us: int, watchdog_us: int) -> None:
    for name, value in (('counts_per_rev', counts_per_rev), ('period_us', period_us),
                        ('watchdog_us', watchdog_us)):
        if value == 0:
            raise ProtocolError(f'INFO {name} must be > 0, got 0')


def _decode_info(data: bytes) -> Info:
    _, _, _, seq, cpr, period_us, watchdog_us, v_max = _INFO.unpack_from(data)
    _check_info(cpr, period_us, watchdog_us)
    _check_v_max(v_max)
    return Info(seq, cpr, period_us, watchdog_us, v_max)


_DECODERS = {COMMAND: _decode_command, HELLO: _decode_hello, SAMPLE: _decode_sample,
             INFO: _decode_info}


def decode(data, types: Optional[Iterable[int]] = None) -> Message:
    """
    Decode and validate any datagram of this protocol.

    Parameters
    ----------
    data : bytes-like
        The datagram.
    types : iterable of int, optional
        Message types the caller accepts (e.g. ``(COMMAND, HELLO)`` on a device); any other
        valid type is refused.  Default: all.

    Returns
    -------
    Command, Sample, Hello or Info
        The decoded message.

    Raises
    ------
    ProtocolError
        If the datagram is malformed or of a refused type (the message says why).

    """
    msg_type, data = _check_frame(data, types)
    return _DECODERS[msg_type](data)
