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
Datagram protocol, BridgeClient and FakeDevice of the hardware bridge.

The loopback tests assert on sequence numbers, counters and reported fields, never on
wall-clock speed; their wall-clock guards only bound a hung test.
"""

import math
import socket
import struct
import time
import zlib

from hasel_ssm_ros.device import protocol as bp
from hasel_ssm_ros.device.client import BridgeClient
from hasel_ssm_ros.device.fake_device import FakeDevice
from hasel_ssm_ros.plant.joint import JointParams
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

GUARD_S = 60.0          # wall-clock bound of a loopback test phase (a hung test, not speed)
COMMAND_FMT = '<2sBBIQffBB'      # the documented layouts (module docstring table)
SAMPLE_FMT = '<2sBBIQIQiffBB'

u32 = st.integers(1, 2 ** 32 - 1)
u64 = st.integers(0, 2 ** 64 - 1)
volts = st.floats(0.0, 8000.0, width=32)
clutches = st.sampled_from([(0, 0), (1, 0), (0, 1)])


def _framed(body: bytes) -> bytes:
    return body + struct.pack('<I', zlib.crc32(body))


def _forge_command(seq=7, stamp=123, vr=100.0, vl=0.0, bits=1, flags=0, magic=b'HS',
                   version=1, msg_type=0x01):
    """Return a COMMAND datagram with arbitrary field values and a valid CRC."""
    return _framed(struct.pack(COMMAND_FMT, magic, version, msg_type, seq, stamp, vr, vl,
                               bits, flags))


def _forge_sample(vr=0.0, vl=0.0, bits=0, status=0):
    """Return a SAMPLE datagram with arbitrary field values and a valid CRC."""
    return _framed(struct.pack(SAMPLE_FMT, b'HS', 1, 0x81, 5, 5000, 3, 99, -12, vr, vl, bits,
                               status))


# ---------------------------------------------------------------------------- encoding
@settings(deadline=None)
@given(seq=u32, stamp=u64, vr=volts, vl=volts, clutch=clutches, flags=st.sampled_from([0, 1]))
def test_command_round_trip(seq, stamp, vr, vl, clutch, flags):
    cmd = bp.Command(seq, stamp, vr, vl, clutch[0], clutch[1], flags)
    data = bp.encode_command(seq, stamp, vr, vl, clutch[0], clutch[1], flags)
    assert len(data) == bp.DATAGRAM_BYTES[bp.COMMAND] == 30
    assert bp.decode_command(data) == cmd
    assert bp.decode(data) == cmd
    assert data == _forge_command(seq, stamp, vr, vl, clutch[0] | clutch[1] << 1, flags)


@settings(deadline=None)
@given(seq=st.integers(0, 2 ** 32 - 1), t_us=u64, cmd_seq=st.integers(0, 2 ** 32 - 1),
       stamp=u64, counts=st.integers(-2 ** 31, 2 ** 31 - 1), vr=volts, vl=volts,
       clutch=clutches, status=st.integers(0, bp.STATUS_DEFINED))
def test_sample_round_trip(seq, t_us, cmd_seq, stamp, counts, vr, vl, clutch, status):
    sample = bp.Sample(seq, t_us, cmd_seq, stamp, counts, vr, vl, clutch[0], clutch[1], status)
    data = bp.encode_sample(seq, t_us, cmd_seq, stamp, counts, vr, vl, clutch[0], clutch[1],
                            status)
    assert len(data) == bp.DATAGRAM_BYTES[bp.SAMPLE] == 46
    assert bp.decode_sample(data) == sample
    assert bp.decode(data) == sample
    assert sample.outputs_off == bool(status & bp.STATUS_OUTPUTS_OFF)
    assert len(sample.status_names) == bin(status).count('1')


@settings(deadline=None)
@given(v=st.floats(0.0, 8000.0))
def test_voltage_is_sent_as_nearest_float32(v):
    data = bp.encode_command(1, 0, v, 8000.0 - v, 1, 0)
    cmd = bp.decode_command(data)
    assert cmd.V_right_V == struct.unpack('<f', struct.pack('<f', v))[0]
    assert abs(cmd.V_right_V - v) <= 8000.0 * 2.0 ** -23
    assert bp.encode_command(1, 0, cmd.V_right_V, cmd.V_left_V, 1, 0) == data


def test_hello_and_info_round_trip():
    assert bp.decode(bp.encode_hello(42)) == bp.Hello(42)
    assert len(bp.encode_hello(42)) == bp.MIN_DATAGRAM_BYTES == 12
    data = bp.encode_info(42, 4096, 1000, 20000, 8000.0)
    assert len(data) == 28
    assert bp.decode(data) == bp.Info(42, 4096, 1000, 20000, 8000.0)
    with pytest.raises(bp.ProtocolError, match='counts_per_rev must be > 0'):
        bp.encode_info(1, 0, 1000, 20000, 8000.0)


@settings(deadline=None)
@given(bit=st.integers(0, 46 * 8 - 1), which=st.sampled_from(['command', 'sample']))
def test_every_single_bit_flip_is_refused(bit, which):
    if which == 'command':
        data = bytearray(bp.encode_command(9, 10 ** 12, 6000.0, 0.0, 1, 0))
    else:
        data = bytearray(bp.encode_sample(9, 9000, 8, 10 ** 12, 341, 6000.0, 0.0, 1, 0, 0))
    bit %= len(data) * 8
    data[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(bp.ProtocolError):
        bp.decode(bytes(data))


@settings(deadline=None)
@given(data=st.binary(max_size=80))
def test_random_bytes_raise_only_protocol_errors(data):
    with pytest.raises(bp.ProtocolError):
        bp.decode(b'HS\x01' + data)
    with pytest.raises(bp.ProtocolError):
        bp.decode(data[:11])


def _flip_crc(data):
    return data[:-1] + bytes([data[-1] ^ 0x80])


MALFORMED_COMMANDS = [
    (b'', 'short datagram: 0 bytes'),
    (_forge_command()[:11], 'short datagram: 11 bytes'),
    (_forge_command()[:-1], 'short COMMAND datagram: 29 bytes, expected 30'),
    (_forge_command() + b'\x00', 'long COMMAND datagram: 31 bytes, expected 30'),
    (_forge_command(magic=b'SH'), "bad magic b'SH'"),
    (_forge_command(version=2), 'unsupported protocol version 2'),
    (_forge_command(version=0), 'unsupported protocol version 0'),
    (_forge_command(msg_type=0x07), 'unknown message type 0x07'),
    (_forge_command(msg_type=0x81), 'unexpected message type SAMPLE'),
    (_flip_crc(_forge_command()), 'CRC mismatch in COMMAND datagram'),
    (_forge_command(vr=math.nan), 'non-finite voltage V_right_V=nan'),
    (_forge_command(vl=math.inf), 'non-finite voltage V_left_V=inf'),
    (_forge_command(vr=8000.5), 'voltage V_right_V=8000.5 outside [0, 8000] V'),
    (_forge_command(vl=-1.0), 'voltage V_left_V=-1.0 outside [0, 8000] V'),
    (_forge_command(bits=3), 'invalid clutch bits 0x03: both clutches engaged'),
    (_forge_command(bits=4), 'invalid clutch bits 0x04'),
    (_forge_command(flags=0x80), 'reserved flag bits 0x80 set'),
    (_forge_command(seq=0), 'COMMAND sequence 0 is reserved'),
]


@pytest.mark.parametrize('data, problem', MALFORMED_COMMANDS,
                         ids=[problem for _, problem in MALFORMED_COMMANDS])
def test_malformed_command_is_refused_naming_the_problem(data, problem):
    _refused_naming(bp.decode_command, data, problem)


def _refused_naming(decode, data, problem):
    """Assert that ``decode(data)`` raises a one-line ProtocolError (a ValueError) naming it."""
    with pytest.raises(bp.ProtocolError) as info:
        decode(data)
    assert problem in str(info.value)
    assert '\n' not in str(info.value)
    assert isinstance(info.value, ValueError)


MALFORMED_SAMPLES = [
    (_forge_sample(vr=math.nan), 'non-finite voltage V_right_V'),
    (_forge_sample(vl=8001.0), 'voltage V_left_V=8001.0 outside'),
    (_forge_sample(bits=3), 'both clutches engaged'),
    (_forge_sample(status=0x40), 'reserved status bits 0x40 set'),
    (_flip_crc(_forge_sample()), 'CRC mismatch in SAMPLE datagram'),
    (_forge_command(), 'unexpected message type COMMAND'),
]


@pytest.mark.parametrize('data, problem', MALFORMED_SAMPLES,
                         ids=[problem for _, problem in MALFORMED_SAMPLES])
def test_malformed_sample_is_refused_naming_the_problem(data, problem):
    _refused_naming(bp.decode_sample, data, problem)


@pytest.mark.parametrize('kwargs, problem', [
    ({'V_right_V': math.nan}, 'non-finite voltage V_right_V'),
    ({'V_left_V': 8000.001}, 'voltage V_left_V=8000.001 outside'),
    ({'V_right_V': -0.5}, 'voltage V_right_V=-0.5 outside'),
    ({'V_right_V': 'high'}, 'voltage V_right_V must be a number'),
    ({'clutch_left': 1}, 'both clutches engaged'),
    ({'clutch_right': 2}, 'clutch_right must be 0 or 1'),
    ({'clutch_left': math.nan}, 'clutch_left must be 0 or 1'),
    ({'sequence': 0}, 'sequence 0 is reserved'),
    ({'sequence': 2 ** 32}, 'sequence=4294967296 outside the u32 range'),
    ({'stamp_ns': -1}, 'stamp_ns=-1 outside the u64 range'),
    ({'sequence': 1.5}, 'sequence must be an integer'),
    ({'flags': 0x02}, 'reserved flag bits 0x02 set'),
])
def test_encode_command_refuses_invalid_fields(kwargs, problem):
    fields = {'sequence': 1, 'stamp_ns': 0, 'V_right_V': 6000.0, 'V_left_V': 0.0,
              'clutch_right': 1, 'clutch_left': 0}
    fields.update(kwargs)
    with pytest.raises(bp.ProtocolError) as info:
        bp.encode_command(**fields)
    assert problem in str(info.value)


def test_sequence_arithmetic_wraps():
    assert bp.next_sequence(0) == 1
    assert bp.next_sequence(bp.SEQUENCE_MAX) == 1
    assert bp.sequence_delta(5, 3) == 2
    assert bp.sequence_delta(3, 5) == -2
    assert bp.sequence_delta(1, bp.SEQUENCE_MAX) == 2
    assert bp.sequence_delta(bp.SEQUENCE_MAX, 1) == -2
    assert bp.rad_to_counts(bp.counts_to_rad(-341)) == -341
    assert bp.counts_to_rad(1024) == pytest.approx(math.pi / 2)


# ---------------------------------------------------------------------------- loopback
def _collect(client, done, send=None, guard_s=GUARD_S):
    """Poll (and optionally send) until ``done(samples)``; return all samples received."""
    samples = []
    t_end = time.monotonic() + guard_s
    while not done(samples):
        if time.monotonic() > t_end:
            raise AssertionError(f'not done within {guard_s} s: {len(samples)} samples, '
                                 f'client {client.stats()}')
        if send is not None:
            send()
        samples.extend(client.poll(0.002))
    return samples


def _increasing(samples):
    seqs = [s.sequence for s in samples]
    return all(b > a for a, b in zip(seqs, seqs[1:]))


def test_fake_device_validates_arguments():
    with pytest.raises(ValueError, match='must equal period_s'):
        FakeDevice(params=JointParams(), period_s=0.002)
    with pytest.raises(ValueError, match='watchdog_s'):
        FakeDevice(watchdog_s=0.0)


def test_no_samples_before_a_host_is_heard_then_info_and_samples():
    with FakeDevice() as dev, BridgeClient(dev.address, timeout_s=0.002) as client:
        assert client.poll(0.05) == [] and dev.host is None
        hello = client.send_hello()
        samples = _collect(client, lambda s: len(s) >= 20)
        assert client.device_info == bp.Info(hello, 4096, 1000, 20000, 8000.0)
        assert dev.host[1] == client.address[1]
        assert _increasing(samples)
        # no command yet: the watchdog holds the outputs off
        assert all(s.watchdog and s.command_sequence == 0 for s in samples)
        assert all((s.V_right_V, s.V_left_V, s.clutch_right, s.clutch_left) == (0, 0, 0, 0)
                   for s in samples)
        assert all(s.device_time_us == 1000 * s.sequence for s in samples)


def test_loopback_right_muscle_raises_the_joint():
    # a generous watchdog: a stalled test thread must not interrupt the 1 s of drive
    with FakeDevice(watchdog_s=0.5) as dev, BridgeClient(dev.address) as client:
        stamps = {}

        def send():
            seq = bp.next_sequence(client.sequence)
            assert client.send_command(6000.0, 0.0, 1, 0, stamp_ns=10 ** 9 + seq) == seq
            stamps[seq] = 10 ** 9 + seq

        def driven(samples):
            on = [s for s in samples if s.command_sequence]
            return bool(on) and on[-1].sequence - on[0].sequence >= 1000

        samples = _collect(client, driven, send)
        assert _increasing(samples)
        assert client.device_info is not None and client.device_info.counts_per_rev == 4096
        on = [s for s in samples if s.command_sequence]
        assert on[0].angle_rad() == pytest.approx(0.0, abs=0.02)
        assert all(s.command_stamp_ns == stamps[s.command_sequence] for s in on)
        applied = [s for s in on if not s.watchdog]
        assert len(applied) >= 0.9 * len(on)
        assert all((s.V_right_V, s.V_left_V, s.clutch_right, s.clutch_left)
                   == (6000.0, 0.0, 1, 0) for s in applied)
        # ~1 s at 6 kV: close to the static angle (0.48 rad), well clear of the noise
        assert 0.3 < on[-1].angle_rad() < 0.7
        assert abs(on[-1].angle_rad() - dev.theta_rad) < 0.1
        angles = [s.angle_rad() for s in on]
        assert max(angles[-100:]) > max(angles[:50]) + 0.25
        assert client.n_malformed == client.n_out_of_order == 0
        assert dev.n_malformed == dev.n_out_of_order == 0
        assert client.n_received == len(samples)
        assert client.n_sent == len(stamps) and dev.n_received <= client.n_sent


def test_watchdog_releases_everything_then_recovers():
    with FakeDevice(watchdog_s=0.02) as dev, BridgeClient(dev.address) as client:
        wd = dev.watchdog_ticks
        assert wd == 20

        def send():
            client.send_command(6000.0, 0.0, 1, 0)

        _collect(client, lambda s: sum(not x.watchdog for x in s) >= 200, send)
        last = client.sequence
        margin = 5
        # commands stop: collect until well past the watchdog of the last command

        def tripped_enough(samples):
            ack = [s for s in samples if s.command_sequence == last]
            return bool(ack) and samples[-1].sequence > ack[0].sequence + 3 * wd + 50

        samples = _collect(client, tripped_enough)
        ack = [s for s in samples if s.command_sequence == last]
        bound = ack[0].sequence + wd + 1 + margin
        late = [s for s in samples if s.sequence >= bound]
        assert len(late) >= 2 * wd
        for s in late:
            assert s.command_sequence == last
            assert s.watchdog and s.outputs_off
            assert (s.V_right_V, s.V_left_V, s.clutch_right, s.clutch_left) == (0, 0, 0, 0)
        # whatever was reported before the trip still carried the command
        for s in ack:
            if not s.watchdog:
                assert (s.V_right_V, s.clutch_right) == (6000.0, 1)
                assert s.sequence <= ack[0].sequence + wd
        # not latched: a fresh command is applied again
        resumed = _collect(client, lambda s: any(x.command_sequence > last and not x.watchdog
                                                 for x in s), send)
        fresh = [s for s in resumed if s.command_sequence > last and not s.watchdog]
        assert (fresh[-1].V_right_V, fresh[-1].clutch_right) == (6000.0, 1)


def test_malformed_datagrams_to_device_are_counted_and_ignored():
    with FakeDevice(watchdog_s=30.0) as dev, BridgeClient(dev.address) as client:
        good = client.send_command(6000.0, 0.0, 1, 0, stamp_ns=77)
        _collect(client, lambda s: any(x.command_sequence == good for x in s))
        bad = [
            b'HS', _forge_command(magic=b'XX'), _forge_command(version=9),
            _forge_command(msg_type=0x33), _flip_crc(bp.encode_command(good + 1, 0, 0, 0, 0, 0)),
            _forge_command(seq=good + 1, vr=math.nan), _forge_command(seq=good + 1, vl=9000.0),
            _forge_command(seq=good + 1, vr=-5.0), _forge_command(seq=good + 1, bits=3),
            _forge_command(seq=good + 1, flags=0x10), _forge_sample(),
        ]
        intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            intruder.bind(('127.0.0.1', 0))
            for data in bad:
                client.send_datagram(data)
                intruder.sendto(data, dev.address)
        finally:
            intruder.close()
        # a valid but stale command (the sequence of the one in force) from the host
        client.send_datagram(bp.encode_command(good, 0, 0.0, 0.0, 0, 0))
        samples = _collect(client, lambda s: dev.n_malformed >= 2 * len(bad)
                           and dev.n_out_of_order >= 1 and len(s) >= 50)
        assert dev.n_malformed == 2 * len(bad)
        assert dev.n_out_of_order == 1
        assert dev.host[1] == client.address[1]     # the intruder did not take over
        assert any(s.status & bp.STATUS_RX_ERROR for s in samples)
        for s in samples:
            assert s.command_sequence == good and s.command_stamp_ns == 77
            assert not s.watchdog
            assert (s.V_right_V, s.V_left_V, s.clutch_right, s.clutch_left) == (6000, 0, 1, 0)
        assert dev.applied == (6000.0, 0.0, 1, 0)
        assert dev.last_error


def test_malformed_datagrams_do_not_feed_the_watchdog():
    with FakeDevice(watchdog_s=0.02) as dev, BridgeClient(dev.address) as client:
        good = client.send_command(6000.0, 0.0, 1, 0)
        garbage = _flip_crc(bp.encode_command(good + 1, 0, 6000.0, 0.0, 1, 0))
        # garbage keeps arriving all along, yet the watchdog expires and stays expired
        samples = _collect(client, lambda s: len(s) >= 100 and all(x.watchdog for x in s[-100:]),
                           lambda: client.send_datagram(garbage))
        assert all(s.command_sequence == good for s in samples)
        assert samples[-1].outputs_off and samples[-1].V_right_V == 0.0
        assert dev.n_malformed >= 1 and dev.n_received == 1


def test_client_counts_and_drops_bad_samples():
    with FakeDevice(watchdog_s=30.0) as dev, BridgeClient(dev.address) as client:
        client.send_command(0.0, 0.0, 0, 0)
        _collect(client, lambda s: len(s) >= 10)
        dev.inject(corrupt_next_n=3, garbage_n=2, duplicate_next_n=4, drop_next_n=5)
        samples = _collect(client, lambda s: client.n_malformed >= 5
                           and client.n_out_of_order >= 4 and len(s) >= 50)
        assert _increasing(samples)
        assert client.n_malformed == 5 and client.n_out_of_order == 4
        assert client.n_lost >= 5 + 3                  # dropped and corrupted sequences
        assert client.last_error
        # a datagram from a stranger is not even decoded
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            stranger.sendto(bp.encode_sample(10 ** 6, 0, 0, 0, 0, 0.0, 0.0, 0, 0),
                            ('127.0.0.1', client.address[1]))
        finally:
            stranger.close()
        _collect(client, lambda s: client.n_foreign == 1 and len(s) >= 5)
        assert client.last_sample.sequence < 10 ** 6


def test_client_refuses_an_invalid_command_before_sending():
    with FakeDevice() as dev, BridgeClient(dev.address) as client:
        with pytest.raises(bp.ProtocolError, match='both clutches'):
            client.send_command(100.0, 0.0, 1, 1)
        with pytest.raises(bp.ProtocolError, match='outside'):
            client.send_command(8500.0, 0.0, 1, 0)
        assert client.n_sent == 0 and client.sequence == 0
    assert client.closed


def test_injected_estop_and_over_voltage_hold_outputs_off_until_cleared():
    with FakeDevice(watchdog_s=30.0) as dev, BridgeClient(dev.address) as client:
        def send(flags=0):
            return lambda: client.send_command(3000.0, 0.0, 1, 0, flags=flags)

        _collect(client, lambda s: any(x.V_right_V == 3000.0 for x in s), send())
        for fault, bit in (('estop', bp.STATUS_ESTOP),
                           ('over_voltage', bp.STATUS_OVER_VOLTAGE)):
            dev.inject(**{fault: True})
            samples = _collect(client, lambda s: sum(bool(x.status & bit) for x in s) >= 20,
                               send())
            off = [s for s in samples if s.status & bit]
            assert all(s.outputs_off and s.V_right_V == 0.0 and s.clutch_right == 0
                       for s in off)
            if fault == 'estop':
                # released, but latched until a command clears it
                dev.inject(estop=False)
                _collect(client, lambda s: len(s) >= 20, send())
                samples = _collect(client, lambda s: len(s) >= 20, send())
                assert all(s.status & bit for s in samples)
            _collect(client, lambda s: any(x.V_right_V == 3000.0 for x in s),
                     send(bp.FLAG_CLEAR_FAULTS))
        dev.inject(encoder_fault=True)
        samples = _collect(client, lambda s: sum(bool(x.status & bp.STATUS_ENCODER_FAULT)
                                                 for x in s) >= 50, send())
        frozen = [s.encoder_counts for s in samples if s.status & bp.STATUS_ENCODER_FAULT]
        assert len(set(frozen)) == 1
        dev.inject(encoder_fault=False)


def test_frozen_device_sends_nothing_then_resumes_with_a_gap():
    with FakeDevice(watchdog_s=30.0) as dev, BridgeClient(dev.address) as client:
        client.send_command(0.0, 0.0, 0, 0)
        before = _collect(client, lambda s: len(s) >= 10)
        tick = dev.tick
        dev.inject(freeze=True)
        # two periods later the last unfrozen period has sent its sample
        _collect(client, lambda s: dev.tick >= tick + 2)
        tick = dev.tick
        _collect(client, lambda s: dev.tick >= tick + 20)      # the physics goes on
        assert client.poll() == []
        dev.inject(freeze=False)
        after = _collect(client, lambda s: len(s) >= 10)
        assert after[0].sequence > before[-1].sequence + 1
        assert client.n_lost >= after[0].sequence - before[-1].sequence - 1
