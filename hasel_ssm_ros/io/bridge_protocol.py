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

The host sends one COMMAND per control sample (1 kHz); the device drives the two HV
amplifiers and the two clutch outputs with the last valid command and answers every period
with a SAMPLE carrying the encoder reading.  A HELLO asks the device for an INFO (encoder
resolution, period, watchdog, voltage limit); the device also sends an INFO unasked on first
contact with a host, before its first SAMPLE.  Every datagram is one frame, little-endian,
packed (``struct`` formats below, no padding); the first four bytes (magic, version, type)
and the trailing CRC-32 keep their place in every protocol version.  The CRC is
``zlib.crc32`` (IEEE 802.3, reflected, init and xor-out ``0xFFFFFFFF``) of all bytes before
it.  Types with bit 7 set travel device -> host.

COMMAND (host -> device, type ``0x01``, 30 bytes, ``<2sBBIQffBBI``):

======  ====  ======  =================  ===================================================
offset  size  format  field              meaning
======  ====  ======  =================  ===================================================
0       2     2s      magic              ``b'HS'``
2       1     B       version            1
3       1     B       type               ``0x01``
4       4     I       sequence           command counter, 1 .. 2**32-1 (then 1 again); 0 is
                                         reserved for "no command"
8       8     Q       stamp_ns           stamp of the joint sample the command answers, ns
16      4     f       V_right_V          right muscle voltage, finite, 0 .. 8000 V
20      4     f       V_left_V           left muscle voltage, finite, 0 .. 8000 V
24      1     B       clutch             bit0 right, bit1 left engaged; 0b11 is refused
25      1     B       flags              bit0 CLEAR_FAULTS; bits 1-7 reserved, must be 0
26      4     I       crc32              ``zlib.crc32`` of bytes 0 .. 25
======  ====  ======  =================  ===================================================

SAMPLE (device -> host, type ``0x81``, 46 bytes, ``<2sBBIQIQiffBBI``):

======  ====  ======  =================  ===================================================
offset  size  format  field              meaning
======  ====  ======  =================  ===================================================
0       4     2sBB    magic, version,    ``b'HS'``, 1, ``0x81``
                      type
4       4     I       sequence           device period counter, +1 every period (a gap is
                                         a lost datagram or a device stall)
8       8     Q       device_time_us     device time of the encoder reading, us since boot
16      4     I       command_sequence   sequence of the last valid COMMAND received, 0: none
20      8     Q       command_stamp_ns   that command's ``stamp_ns`` echoed (0: none)
28      4     i       encoder_counts     joint angle in encoder counts (signed, multi-turn,
                                         0 at the calibrated zero):
                                         ``theta = 2 pi counts / counts_per_rev`` rad
32      4     f       V_right_V          right setpoint the device drives this period, V
36      4     f       V_left_V           left setpoint the device drives this period, V
40      1     B       clutch             clutch outputs driven this period (bit0 R, bit1 L)
41      1     B       status             fault / state bits, see below; bits 6-7 reserved
42      4     I       crc32              ``zlib.crc32`` of bytes 0 .. 41
======  ====  ======  =================  ===================================================

HELLO (host -> device, type ``0x02``, 12 bytes, ``<2sBBII``): magic, version, type,
``sequence`` (request id), crc32.

INFO (device -> host, type ``0x82``, 28 bytes, ``<2sBBIIIIfI``): magic, version, type,
``sequence`` (the HELLO's, 0 when unasked), ``counts_per_rev`` u32 (encoder counts per
revolution, 4096 for the rig's 12-bit encoder), ``period_us`` u32 (sample period),
``watchdog_us`` u32 (command watchdog), ``V_max_V`` float32 (highest voltage the device
drives), crc32.

Status bits of a SAMPLE:

====  =================  ==================================================================
bit   name               meaning
====  =================  ==================================================================
0     WATCHDOG           no valid COMMAND for ``watchdog_us`` (or none since boot): both
                         muscles at 0 V, both clutches released.  Not latched: the next
                         valid COMMAND is applied again.
1     ESTOP              e-stop pressed, or released but not yet cleared (CLEAR_FAULTS):
                         outputs off
2     OVER_VOLTAGE       an amplifier's monitor exceeded its limit (latched until
                         CLEAR_FAULTS): outputs off
3     ENCODER_FAULT      encoder read failed; ``encoder_counts`` repeats the last good value
4     OVERRUN            this period was computed more than one period late
5     RX_ERROR           a malformed or out-of-order datagram arrived since the last SAMPLE
====  =================  ==================================================================

A SAMPLE's voltages and clutch bits are the setpoints after the device's own gating
(watchdog, e-stop, over-voltage), not measurements of the amplifier outputs.

Both clutches engaged (clutch bits ``0b11``) is a protocol error, not a safety decision
taken on the device: the host's safety stage never commands it (it releases both and
de-energises, :mod:`hasel_ssm_ros.control.safety` rule (c)) and the device never drives it,
so on the wire it can only mean a host bug.  :func:`encode_command` refuses to build such a
datagram and the device drops one like any other malformed datagram: the last valid command
stays in force until the watchdog expires.  The same holds for voltages that are not finite
or outside ``[0, 8000]`` V.

Sequence numbers compare in serial-number arithmetic (:func:`sequence_delta`): a datagram
is newer if it is ahead by less than 2**31.  A receiver drops datagrams that are not newer
than the last one accepted, unless they are behind by :data:`RESYNC_WINDOW` or more (the
peer restarted); :class:`BridgeClient` also restarts its ordering on every INFO.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import numbers
import select
import socket
import struct
from typing import Iterable, Optional, Union
import zlib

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

V_MAX_V = 8000.0
"""Highest muscle voltage the protocol carries in V (the HV amplifiers' range)."""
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
    if not math.isfinite(v):
        raise ProtocolError(f'non-finite voltage {name}={v!r}')
    if not 0.0 <= v <= V_MAX_V:
        raise ProtocolError(f'voltage {name}={v!r} outside [0, {V_MAX_V:g}] V')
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
    """Raise ProtocolError for a decoded voltage that is not finite or out of range."""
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
    if sequence == 0:
        raise ProtocolError('COMMAND sequence 0 is reserved (it means "no command")')
    stamp_ns = _uint('stamp_ns', stamp_ns, 64)
    vr = _voltage('V_right_V', V_right_V)
    vl = _voltage('V_left_V', V_left_V)
    bits = _clutch_bits(clutch_right, clutch_left)
    flags = _uint('flags', flags, 8)
    if flags & ~FLAGS_DEFINED:
        raise ProtocolError(f'reserved flag bits 0x{flags & ~FLAGS_DEFINED:02x} set')
    return _frame(_COMMAND.pack(MAGIC, VERSION, COMMAND, sequence, stamp_ns, vr, vl, bits,
                                flags))


def _decode_command(data: bytes) -> Command:
    _, _, _, seq, stamp, vr, vl, bits, flags = _COMMAND.unpack_from(data)
    if seq == 0:
        raise ProtocolError('COMMAND sequence 0 is reserved (it means "no command")')
    _check_voltage_field('V_right_V', vr)
    _check_voltage_field('V_left_V', vl)
    _check_clutch_bits(bits)
    if flags & ~FLAGS_DEFINED:
        raise ProtocolError(f'reserved flag bits 0x{flags & ~FLAGS_DEFINED:02x} set')
    return Command(seq, stamp, vr, vl, bits & CLUTCH_RIGHT, (bits & CLUTCH_LEFT) >> 1, flags)


def decode_command(data) -> Command:
    """
    Decode and validate a COMMAND datagram.

    Parameters
    ----------
    data : bytes-like
        The datagram.

    Returns
    -------
    Command
        Its fields.

    Raises
    ------
    ProtocolError
        If the datagram is malformed or not a COMMAND (the message says why).

    """
    _, data = _check_frame(data, (COMMAND,))
    return _decode_command(data)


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
    if status & ~STATUS_DEFINED:
        raise ProtocolError(f'reserved status bits 0x{status & ~STATUS_DEFINED:02x} set')
    return _frame(_SAMPLE.pack(MAGIC, VERSION, SAMPLE, sequence, device_time_us,
                               command_sequence, command_stamp_ns, encoder_counts, vr, vl,
                               bits, status))


def _decode_sample(data: bytes) -> Sample:
    (_, _, _, seq, t_us, cmd_seq, cmd_stamp, counts, vr, vl, bits,
     status) = _SAMPLE.unpack_from(data)
    _check_voltage_field('V_right_V', vr)
    _check_voltage_field('V_left_V', vl)
    _check_clutch_bits(bits)
    if status & ~STATUS_DEFINED:
        raise ProtocolError(f'reserved status bits 0x{status & ~STATUS_DEFINED:02x} set')
    return Sample(seq, t_us, cmd_seq, cmd_stamp, counts, vr, vl, bits & CLUTCH_RIGHT,
                  (bits & CLUTCH_LEFT) >> 1, status)


def decode_sample(data) -> Sample:
    """
    Decode and validate a SAMPLE datagram.

    Parameters
    ----------
    data : bytes-like
        The datagram.

    Returns
    -------
    Sample
        Its fields.

    Raises
    ------
    ProtocolError
        If the datagram is malformed or not a SAMPLE (the message says why).

    """
    _, data = _check_frame(data, (SAMPLE,))
    return _decode_sample(data)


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
    if v_max == 0.0:
        raise ProtocolError('V_max_V must be > 0, got 0.0')
    return _frame(_INFO.pack(MAGIC, VERSION, INFO, sequence, *values, v_max))


def _check_info(counts_per_rev: int, period_us: int, watchdog_us: int) -> None:
    for name, value in (('counts_per_rev', counts_per_rev), ('period_us', period_us),
                        ('watchdog_us', watchdog_us)):
        if value == 0:
            raise ProtocolError(f'INFO {name} must be > 0, got 0')


def _decode_info(data: bytes) -> Info:
    _, _, _, seq, cpr, period_us, watchdog_us, v_max = _INFO.unpack_from(data)
    _check_info(cpr, period_us, watchdog_us)
    _check_voltage_field('V_max_V', v_max)
    if v_max == 0.0:
        raise ProtocolError('V_max_V must be > 0, got 0.0')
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


# ---------------------------------------------------------------------------- client
def resolve_address(addr) -> tuple:
    """
    Resolve an IPv4 ``(host, port)`` to ``(ip, port)`` as ``recvfrom`` reports it.

    Parameters
    ----------
    addr : tuple of (str, int)
        Host name or IPv4 address, and UDP port.

    """
    host, port = addr
    info = socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_DGRAM)
    return info[0][4][:2]


class BridgeClient:
    """
    Host end of the link: a non-blocking UDP socket speaking this protocol to one device.

    Not thread-safe: use one client from one thread (the bridge node's timer).

    Parameters
    ----------
    device_addr : tuple of (str, int)
        The device's IPv4 address (or host name) and UDP port.
    bind_addr : tuple of (str, int), optional
        Local address to bind (default: any interface, an ephemeral port).
    timeout_s : float, optional
        Default of :meth:`poll`'s wait for the first datagram (default 0: never block).
    rcvbuf_bytes : int, optional
        Requested socket receive buffer (default 1 MiB; the kernel may cap it), so samples
        survive a host stall of a fraction of a second.

    Attributes
    ----------
    n_sent : int
        COMMAND and HELLO datagrams handed to the kernel.
    n_send_failed : int
        Datagrams the kernel refused for lack of buffer space (dropped).
    n_received : int
        SAMPLEs accepted (returned by :meth:`poll`).
    n_malformed : int
        Datagrams from the device that failed to decode (or were of a host -> device type).
    n_out_of_order : int
        Valid SAMPLEs dropped as duplicate or older than the last accepted one.
    n_lost : int
        Sequence numbers skipped between accepted SAMPLEs (lost datagrams, device stalls).
    n_resync : int
        Times the sample ordering restarted (INFO received, or a jump back of at least
        :data:`RESYNC_WINDOW`: device restart).
    n_foreign : int
        Datagrams from other addresses than the device (dropped undecoded).
    last_error : str or None
        Message of the last malformed datagram.
    last_sample : Sample or None
        Last accepted SAMPLE.
    device_info : Info or None
        Last INFO received.

    """

    def __init__(self, device_addr, bind_addr=('0.0.0.0', 0), timeout_s: float = 0.0,
                 rcvbuf_bytes: int = 1 << 20):
        timeout_s = float(timeout_s)
        if not (math.isfinite(timeout_s) and timeout_s >= 0.0):
            raise ValueError(f'timeout_s must be finite and >= 0, got {timeout_s!r}')
        self._device = resolve_address(device_addr)
        self.timeout_s = timeout_s
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if rcvbuf_bytes:
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(rcvbuf_bytes))
            self._sock.bind(bind_addr)
            self._sock.setblocking(False)
        except Exception:
            self._sock.close()
            raise
        self._sequence = 0
        self._hello_sequence = 0
        self._last_seq: Optional[int] = None
        self.n_sent = 0
        self.n_send_failed = 0
        self.n_received = 0
        self.n_malformed = 0
        self.n_out_of_order = 0
        self.n_lost = 0
        self.n_resync = 0
        self.n_foreign = 0
        self.last_error: Optional[str] = None
        self.last_sample: Optional[Sample] = None
        self.device_info: Optional[Info] = None

    @property
    def address(self) -> tuple:
        """Return the local ``(ip, port)`` the client is bound to."""
        return self._sock.getsockname()[:2]

    @property
    def device_addr(self) -> tuple:
        """Return the device's resolved ``(ip, port)``."""
        return self._device

    @property
    def sequence(self) -> int:
        """Return the sequence number of the last COMMAND sent (0 before the first)."""
        return self._sequence

    @property
    def closed(self) -> bool:
        """Return True once :meth:`close` has been called."""
        return self._sock.fileno() < 0

    def _send(self, data: bytes) -> bool:
        try:
            self._sock.sendto(data, self._device)
        except (BlockingIOError, InterruptedError):
            self.n_send_failed += 1
            return False
        self.n_sent += 1
        return True

    def send_datagram(self, data: bytes) -> bool:
        """
        Send pre-built bytes to the device as they are (tools and fault tests; unchecked).

        Parameters
        ----------
        data : bytes
            The datagram.

        Returns
        -------
        bool
            False if the kernel refused it for lack of buffer space.

        """
        return self._send(bytes(data))

    def send_command(self, V_right_V: float, V_left_V: float, clutch_right: int,
                     clutch_left: int, stamp_ns: int = 0, flags: int = 0) -> int:
        """
        Send one COMMAND with the next sequence number.

        Parameters
        ----------
        V_right_V, V_left_V : float
            Muscle voltages in V, finite and in ``[0, 8000]``.
        clutch_right, clutch_left : int
            Clutch outputs, 0 or 1 each, not both 1.
        stamp_ns : int, optional
            Stamp of the joint sample the command answers, in ns (default 0).
        flags : int, optional
            Flag bits (:data:`FLAG_CLEAR_FAULTS`).

        Returns
        -------
        int
            The command's sequence number.  A datagram the kernel refused (full buffer) is
            counted in ``n_send_failed``; the sequence is used up all the same.

        Raises
        ------
        ProtocolError
            If a field is invalid; nothing is sent and no sequence number is used.

        """
        seq = next_sequence(self._sequence)
        data = encode_command(seq, stamp_ns, V_right_V, V_left_V, clutch_right, clutch_left,
                              flags)
        self._sequence = seq
        self._send(data)
        return seq

    def send_hello(self) -> int:
        """
        Ask the device for an INFO (it arrives through :meth:`poll` in ``device_info``).

        Returns
        -------
        int
            The HELLO's sequence number.

        """
        self._hello_sequence = next_sequence(self._hello_sequence)
        self._send(encode_hello(self._hello_sequence))
        return self._hello_sequence

    def poll(self, timeout_s: Optional[float] = None, max_datagrams: int = 100000) -> list:
        """
        Drain the socket: decode, check the order and return the new SAMPLEs.

        Parameters
        ----------
        timeout_s : float, optional
            Wait up to this long for a first datagram if none is queued (default: the
            constructor's ``timeout_s``).
        max_datagrams : int, optional
            Read at most this many datagrams per call (a bound under flooding).

        Returns
        -------
        list of Sample
            The accepted SAMPLEs in arrival order, sequence numbers increasing.

        """
        wait = self.timeout_s if timeout_s is None else float(timeout_s)
        sock = self._sock
        if wait > 0.0:
            select.select([sock], [], [], wait)
        out = []
        for _ in range(int(max_datagrams)):
            try:
                data, addr = sock.recvfrom(MAX_DATAGRAM_BYTES + 64)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                continue
            if addr[:2] != self._device:
                self.n_foreign += 1
                continue
            try:
                msg = decode(data, (SAMPLE, INFO))
            except ProtocolError as err:
                self.n_malformed += 1
                self.last_error = str(err)
                continue
            if isinstance(msg, Info):
                self.device_info = msg
                self._restart_order()
                continue
            if self._last_seq is not None:
                delta = sequence_delta(msg.sequence, self._last_seq)
                if delta <= 0:
                    if delta > -RESYNC_WINDOW:
                        self.n_out_of_order += 1
                        continue
                    self.n_resync += 1
                else:
                    self.n_lost += delta - 1
            self._last_seq = msg.sequence
            self.n_received += 1
            self.last_sample = msg
            out.append(msg)
        return out

    def _restart_order(self):
        if self._last_seq is not None:
            self.n_resync += 1
        self._last_seq = None

    def stats(self) -> dict:
        """Return the counters as a dict (for diagnostics)."""
        return {name: getattr(self, name) for name in (
            'n_sent', 'n_send_failed', 'n_received', 'n_malformed', 'n_out_of_order',
            'n_lost', 'n_resync', 'n_foreign')}

    def close(self):
        """Close the socket (idempotent)."""
        self._sock.close()

    def __enter__(self):
        """Return the client itself."""
        return self

    def __exit__(self, exc_type, exc, tb):
        """Close the socket."""
        self.close()
