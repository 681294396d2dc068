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
Datagram protocol (version 2: authenticated), BridgeClient and FakeDevice of the hardware bridge.

The loopback tests assert on sequence numbers, counters and reported fields, never on
wall-clock speed; their wall-clock guards only bound a hung test.
"""

import hmac
import math
import os
import re
import socket
import struct
import time

from hasel_ssm_ros.device import protocol as bp
from hasel_ssm_ros.device.client import BridgeClient, LinkError
from hasel_ssm_ros.device.fake_device import FakeDevice
from hasel_ssm_ros.plant.joint import JointParams
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

GUARD_S = 60.0          # wall-clock bound of a loopback test phase (a hung test, not speed)
COMMAND_FMT = '<2sBBQQffBB'      # the documented layouts (doc/protocol.md)
SAMPLE_FMT = '<2sBBQQQQiffBB'
HELLO_FMT = '<2sBBQ16s'
INFO_FMT = '<2sBBQ16s16sIIIfffIBB'
DOC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'doc',
                   'protocol.md')

KEY = bytes(range(32))
KS = bp.session_key(KEY, bytes(range(0xa0, 0xb0)), bytes(range(0xb0, 0xc0)))
OTHER = bytes(range(1, 33))

u64 = st.integers(0, 2 ** 64 - 1)
seqs = st.integers(1, 2 ** 64 - 1)
volts = st.floats(0.0, 8000.0, width=32)
clutches = st.sampled_from([(0, 0), (1, 0), (0, 1)])
keys = st.binary(min_size=32, max_size=64)


def _sealed(key: bytes, body: bytes) -> bytes:
    """``body`` + its MAC as doc/protocol.md defines it (HMAC-SHA256, first 16 bytes)."""
    return body + hmac.new(key, body, 'sha256').digest()[:16]


def _forge_command(seq=7, stamp=123, vr=100.0, vl=0.0, bits=1, flags=0, magic=b'HS',
                   version=2, msg_type=0x01, key=KS):
    """Return a COMMAND datagram with arbitrary field values, sealed under ``key``."""
    return _sealed(key, struct.pack(COMMAND_FMT, magic, version, msg_type, seq, stamp, vr, vl,
                                    bits, flags))


def _forge_sample(vr=0.0, vl=0.0, bits=0, status=0, key=KS, seq=5):
    """Return a SAMPLE datagram with arbitrary field values, sealed under ``key``."""
    return _sealed(key, struct.pack(SAMPLE_FMT, b'HS', 2, 0x81, seq, 5000, 3, 99, -12, vr, vl,
                                    bits, status))


def _authentic():
    """One authentic datagram of each type (the test vectors' fields)."""
    nh, nd = bytes(range(0xa0, 0xb0)), bytes(range(0xb0, 0xc0))
    return [
        bp.encode_command(KS, 9, 10 ** 12, 6000.0, 0.0, 1, 0),
        bp.encode_sample(KS, 9, 9000, 8, 10 ** 12, 341, 6000.0, 0.0, 1, 0, 0),
        bp.encode_hello(KEY, 3, nh),
        bp.encode_info(KEY, 3, nh, nd, 4096, 1000, 20000, 8000.0, 20.0, 200.0, 20000),
    ]


def _decodes(data, key) -> bool:
    try:
        bp.decode(data, key)
    except bp.ProtocolError:
        return False
    return True


# ---------------------------------------------------------------------------- encoding
@settings(deadline=None)
@given(seq=seqs, stamp=u64, vr=volts, vl=volts, clutch=clutches, key=keys)
def test_command_round_trip_under_its_session_key(seq, stamp, vr, vl, clutch, key):
    cmd = bp.Command(seq, stamp, vr, vl, clutch[0], clutch[1], 0)
    data = bp.encode_command(key, seq, stamp, vr, vl, clutch[0], clutch[1])
    assert len(data) == bp.DATAGRAM_BYTES[bp.COMMAND] == 46
    assert bp.decode_command(data, key) == cmd == bp.decode(data, key)
    assert data == _forge_command(seq, stamp, vr, vl, clutch[0] | clutch[1] << 1, key=key)


@settings(deadline=None)
@given(seq=u64, t_us=u64, cmd_seq=u64, stamp=u64, counts=st.integers(-2 ** 31, 2 ** 31 - 1),
       vr=volts, vl=volts, clutch=clutches, status=st.integers(0, 255))
def test_sample_round_trip(seq, t_us, cmd_seq, stamp, counts, vr, vl, clutch, status):
    sample = bp.Sample(seq, t_us, cmd_seq, stamp, counts, vr, vl, clutch[0], clutch[1], status)
    data = bp.encode_sample(KS, seq, t_us, cmd_seq, stamp, counts, vr, vl, clutch[0],
                            clutch[1], status)
    assert len(data) == bp.DATAGRAM_BYTES[bp.SAMPLE] == 66
    assert bp.decode_sample(data, KS) == sample == bp.decode(data, KS)
    assert data == _sealed(KS, struct.pack(SAMPLE_FMT, b'HS', 2, 0x81, seq, t_us, cmd_seq,
                                           stamp, counts, vr, vl,
                                           clutch[0] | clutch[1] << 1, status))
    assert sample.outputs_off == bool(status & bp.STATUS_OUTPUTS_OFF)
    assert len(sample.status_names) == bin(status).count('1')


@settings(deadline=None)
@given(v=st.floats(0.0, 8000.0))
def test_voltage_is_sent_as_nearest_float32(v):
    data = bp.encode_command(KS, 1, 0, v, 8000.0 - v, 1, 0)
    cmd = bp.decode_command(data, KS)
    assert cmd.V_right_V == struct.unpack('<f', struct.pack('<f', v))[0] == bp.float32(v)
    assert abs(cmd.V_right_V - v) <= 8000.0 * 2.0 ** -23
    assert bp.encode_command(KS, 1, 0, cmd.V_right_V, cmd.V_left_V, 1, 0) == data


def test_hello_and_info_round_trip_under_the_long_term_key():
    nh, nd = os.urandom(16), os.urandom(16)
    hello = bp.encode_hello(KEY, 42, nh)
    assert len(hello) == 44 and bp.decode(hello, KEY) == bp.Hello(42, nh)
    assert hello == _sealed(KEY, struct.pack(HELLO_FMT, b'HS', 2, 0x02, 42, nh))
    data = bp.encode_info(KEY, 42, nh, nd, 4096, 1000, 20000, 8000.0, 20.0, 200.0, 20000,
                          bp.STATUS_LIMIT, bp.INFO_FLAG_ENERGISED)
    assert len(data) == 90
    info = bp.decode(data, KEY)
    assert info == bp.Info(42, nh, nd, 4096, 1000, 20000, 8000.0, 20.0, 200.0, 20000,
                           bp.STATUS_LIMIT, bp.INFO_FLAG_ENERGISED)
    assert info.energised
    assert data == _sealed(KEY, struct.pack(INFO_FMT, b'HS', 2, 0x82, 42, nh, nd, 4096, 1000,
                                            20000, 8000.0, 20.0, 200.0, 20000, 0x40, 1))
    for kwargs, problem in (({'counts_per_rev': 0}, 'counts_per_rev must be > 0'),
                            ({'dV_trip_V': 10.0}, 'dV_trip_V=10.0 below dV_max_V=20.0'),
                            ({'flags': 2}, 'reserved INFO flag bits 0x02')):
        fields = {'counts_per_rev': 4096, 'period_us': 1000, 'watchdog_us': 20000,
                  'V_max_V': 8000.0, 'dV_max_V': 20.0, 'dV_trip_V': 200.0, 'tau_eng_us': 20000}
        fields.update(kwargs)
        with pytest.raises(bp.ProtocolError, match=problem):
            bp.encode_info(KEY, 1, nh, nd, **fields)


def _doc_vectors():
    text = open(DOC, encoding='utf-8').read()
    block = text.split('<!-- test vectors: checked by test/test_device_protocol.py -->')[1]
    block = block.split('```')[1]
    return {name: bytes.fromhex(value) for name, value in re.findall(r'^(\S+)\s+([0-9a-f]+)$',
                                                                     block, re.M)}


def test_the_test_vectors_in_doc_protocol_md_are_what_the_code_sends():
    v = _doc_vectors()
    assert set(v) == {'K', 'N_h', 'N_d', 'K_s', 'HELLO', 'INFO', 'COMMAND', 'COMMAND_CLEAR',
                      'SAMPLE', 'HELLO_UNAUTH'}
    K, nh, nd = v['K'], v['N_h'], v['N_d']
    assert K == bytes(range(32)) and nh == bytes(range(0xa0, 0xb0))
    assert bp.session_key(K, nh, nd) == v['K_s']
    # K_s as the doc says: HMAC-SHA256(K, label || N_h || N_d), computed here independently
    assert v['K_s'] == hmac.new(K, b'hasel_ssm link v2 session' + nh + nd, 'sha256').digest()
    ks = v['K_s']
    assert bp.encode_hello(K, 1, nh) == v['HELLO']
    assert bp.encode_info(K, 1, nh, nd, 4096, 1000, 20000, 8000.0, 20.0, 200.0,
                          20000) == v['INFO']
    assert bp.encode_command(ks, 1, 10 ** 9, 1000.0, 0.0, 1, 0) == v['COMMAND']
    assert bp.encode_command(ks, 2, 10 ** 9, 0.0, 0.0, 0, 0,
                             bp.FLAG_CLEAR_FAULTS) == v['COMMAND_CLEAR']
    assert bp.encode_sample(ks, 42, 42000, 1, 10 ** 9, -341, 1000.0, 0.0, 1, 0,
                            0) == v['SAMPLE']
    assert bp.encode_hello(bp.UNAUTHENTICATED_KEY, 1, nh) == v['HELLO_UNAUTH']
    for name in ('HELLO', 'INFO', 'COMMAND', 'COMMAND_CLEAR', 'SAMPLE', 'HELLO_UNAUTH'):
        data = v[name]      # every MAC is the documented HMAC, whatever the encoder does
        key = bp.UNAUTHENTICATED_KEY if name == 'HELLO_UNAUTH' else (
            ks if name.startswith(('COMMAND', 'SAMPLE')) else K)
        assert data[-16:] == hmac.new(key, data[:-16], 'sha256').digest()[:16], name


# ---------------------------------------------------------------------------- authentication
@settings(deadline=None, max_examples=300)
@given(data=st.binary(max_size=120), key=keys)
def test_random_bytes_never_decode(data, key):
    for candidate in (data, b'HS\x02' + data, b'HS\x02\x01' + data, b'HS\x02\x81' + data):
        assert not _decodes(candidate, key)
        assert not _decodes(candidate, bp.UNAUTHENTICATED_KEY)


@settings(deadline=None, max_examples=400)
@given(which=st.integers(0, 3), bit=st.integers(0, 90 * 8 - 1))
def test_any_single_bit_change_of_an_authentic_datagram_is_refused(which, bit):
    data = bytearray(_authentic()[which])
    key = KS if which < 2 else KEY
    assert _decodes(bytes(data), key)
    bit %= len(data) * 8
    data[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(bp.ProtocolError):
        bp.decode(bytes(data), key)


@settings(deadline=None)
@given(which=st.integers(0, 3), cut=st.integers(0, 89),
       extra=st.binary(min_size=1, max_size=16))
def test_truncated_or_extended_datagrams_are_refused(which, cut, extra):
    data = _authentic()[which]
    key = KS if which < 2 else KEY
    with pytest.raises(bp.ProtocolError):
        bp.decode(data[:cut % len(data)], key)
    with pytest.raises(bp.ProtocolError):
        bp.decode(data + extra, key)


@settings(deadline=None)
@given(which=st.integers(0, 3), key=keys)
def test_an_authentic_datagram_does_not_verify_under_another_key_or_session(which, key):
    data = _authentic()[which]
    right = KS if which < 2 else KEY
    if key == right:
        return
    with pytest.raises(bp.AuthenticationError, match='failed authentication'):
        bp.decode(data, key)
    # another session of the same key: other nonces, another K_s
    other_session = bp.session_key(KEY, bytes(16), bytes(range(16)))
    assert not _decodes(data, other_session if which < 2 else bp.UNAUTHENTICATED_KEY)


def test_the_mac_is_checked_before_the_fields():
    # a frame with invalid fields and a wrong MAC is an authentication failure, not a field
    # error: nothing about its content is reported or acted on
    forged = _forge_command(vr=math.nan, key=OTHER)
    with pytest.raises(bp.AuthenticationError):
        bp.decode(forged, KS)


def _flip_mac(data):
    return data[:-1] + bytes([data[-1] ^ 0x80])


MALFORMED_COMMANDS = [
    (b'', 'short datagram: 0 bytes'),
    (_forge_command()[:3], 'short datagram: 3 bytes'),
    (_forge_command()[:-1], 'short COMMAND datagram: 45 bytes, expected 46'),
    (_forge_command() + b'\x00', 'long COMMAND datagram: 47 bytes, expected 46'),
    (_forge_command(magic=b'SH'), "bad magic b'SH'"),
    (_forge_command(version=1), 'unsupported protocol version 1'),
    (_forge_command(version=3), 'unsupported protocol version 3'),
    (_forge_command(msg_type=0x07), 'unknown message type 0x07'),
    (_forge_command(msg_type=0x81), 'unexpected message type SAMPLE'),
    (_flip_mac(_forge_command()), 'COMMAND datagram failed authentication'),
    (_forge_command(key=OTHER), 'COMMAND datagram failed authentication'),
    (_forge_command(vr=math.nan), 'non-finite voltage V_right_V=nan'),
    (_forge_command(vl=math.inf), 'non-finite voltage V_left_V=inf'),
    (_forge_command(vr=8000.5), 'voltage V_right_V=8000.5 outside [0, 8000] V'),
    (_forge_command(vl=-1.0), 'voltage V_left_V=-1.0 outside [0, 8000] V'),
    (_forge_command(bits=3), 'invalid clutch bits 0x03: both clutches engaged'),
    (_forge_command(bits=4), 'invalid clutch bits 0x04'),
    (_forge_command(flags=0x80), 'reserved flag bits 0x80 set'),
    (_forge_command(seq=0), 'COMMAND sequence 0 is reserved'),
    (_forge_command(flags=1), 'CLEAR_FAULTS only in a COMMAND of the safe state'),
    (_forge_command(vr=0.0, bits=1, flags=1), 'CLEAR_FAULTS only in a COMMAND of the safe'),
]


@pytest.mark.parametrize('data, problem', MALFORMED_COMMANDS,
                         ids=[problem for _, problem in MALFORMED_COMMANDS])
def test_malformed_command_is_refused_naming_the_problem(data, problem):
    _refused_naming(lambda d: bp.decode_command(d, KS), data, problem)


def _refused_naming(decode, data, problem):
    """Assert that ``decode(data)`` raises a one-line ProtocolError (a ValueError) naming it."""
    with pytest.raises(bp.ProtocolError) as info:
        decode(data)
    assert problem in str(info.value)
    assert '\n' not in str(info.value)
    assert isinstance(info.value, ValueError)
    assert KS.hex() not in str(info.value) and KEY.hex() not in str(info.value)


MALFORMED_SAMPLES = [
    (_forge_sample(vr=math.nan), 'non-finite voltage V_right_V'),
    (_forge_sample(vl=8001.0), 'voltage V_left_V=8001.0 outside'),
    (_forge_sample(bits=3), 'both clutches engaged'),
    (_flip_mac(_forge_sample()), 'SAMPLE datagram failed authentication'),
    (_forge_command(), 'unexpected message type COMMAND'),
]


@pytest.mark.parametrize('data, problem', MALFORMED_SAMPLES,
                         ids=[problem for _, problem in MALFORMED_SAMPLES])
def test_malformed_sample_is_refused_naming_the_problem(data, problem):
    _refused_naming(lambda d: bp.decode_sample(d, KS), data, problem)


@pytest.mark.parametrize('kwargs, problem', [
    ({'V_right_V': math.nan}, 'non-finite voltage V_right_V'),
    ({'V_left_V': 8000.001}, 'voltage V_left_V=8000.001 outside'),
    ({'V_right_V': -0.5}, 'voltage V_right_V=-0.5 outside'),
    ({'V_right_V': 'high'}, 'voltage V_right_V must be a number'),
    ({'clutch_left': 1}, 'both clutches engaged'),
    ({'clutch_right': 2}, 'clutch_right must be 0 or 1'),
    ({'clutch_left': math.nan}, 'clutch_left must be 0 or 1'),
    ({'sequence': 0}, 'sequence 0 is reserved'),
    ({'sequence': 2 ** 64}, 'outside the u64 range'),
    ({'stamp_ns': -1}, 'stamp_ns=-1 outside the u64 range'),
    ({'sequence': 1.5}, 'sequence must be an integer'),
    ({'flags': 0x02}, 'reserved flag bits 0x02 set'),
    ({'flags': bp.FLAG_CLEAR_FAULTS}, 'CLEAR_FAULTS only in a COMMAND of the safe state'),
])
def test_encode_command_refuses_invalid_fields(kwargs, problem):
    fields = {'sequence': 1, 'stamp_ns': 0, 'V_right_V': 6000.0, 'V_left_V': 0.0,
              'clutch_right': 1, 'clutch_left': 0}
    fields.update(kwargs)
    with pytest.raises(bp.ProtocolError) as info:
        bp.encode_command(KS, **fields)
    assert problem in str(info.value)


def test_keys_shorter_than_32_bytes_are_refused_without_showing_them():
    from hasel_ssm_ros.device.session import HostSession
    short = b'\x42' * 31
    with pytest.raises(bp.ProtocolError, match='31 bytes, at least 32') as info:
        HostSession(short)
    assert short.hex() not in str(info.value) and '42424242' not in str(info.value)
    with pytest.raises(bp.ProtocolError, match='must be bytes'):
        HostSession('0' * 64)


def test_sequence_arithmetic_never_wraps():
    assert bp.next_sequence(0) == 1
    assert bp.next_sequence(2 ** 32 - 1) == 2 ** 32        # u64: the u32 wrap of v1 is gone
    with pytest.raises(bp.ProtocolError, match='exhausted'):
        bp.next_sequence(bp.SEQUENCE_MAX)
    assert bp.sequence_delta(5, 3) == 2 and bp.sequence_delta(3, 5) == -2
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
    seqs_ = [s.sequence for s in samples]
    return all(b > a for a, b in zip(seqs_, seqs_[1:]))


def _open(client, timeout_s=GUARD_S, **kwargs):
    return client.open_session(timeout_s, **kwargs)


class _Ramp:
    """A host as the supervisor behaves: engage, wait, ramp at dV_max per answered SAMPLE."""

    def __init__(self, client, target_V, wait_samples=40, dV=20.0):
        self.client, self.target, self.wait, self.dV = client, target_V, wait_samples, dV
        self.n = 0
        self.stamps = {}

    def answer(self, samples):
        for s in samples:
            self.n += 1
            v = 0.0 if self.n <= self.wait else min(self.target, s.V_right_V + self.dV)
            stamp = 10 ** 9 + self.n
            seq = self.client.send_command(v, 0.0, 1, 0, stamp_ns=stamp)
            self.stamps[seq] = stamp


def test_fake_device_validates_arguments():
    with pytest.raises(ValueError, match='must equal period_s'):
        FakeDevice(params=JointParams(), period_s=0.002, key=KEY)
    with pytest.raises(ValueError, match='watchdog_s'):
        FakeDevice(watchdog_s=0.0, key=KEY)
    with pytest.raises(ValueError, match='tau_eng_s'):
        FakeDevice(tau_eng_s=-1.0, key=KEY)
    with pytest.raises(TypeError, match='key'):
        FakeDevice()                    # an unauthenticated device must be asked for
    with pytest.raises(TypeError, match='key'):
        BridgeClient(('127.0.0.1', 9))


def test_no_samples_before_a_session_then_info_and_samples():
    with FakeDevice(key=KEY) as dev, BridgeClient(dev.address, timeout_s=0.002,
                                                  key=KEY) as client:
        assert client.poll(0.05) == [] and dev.host is None
        info = _open(client)
        assert (info.counts_per_rev, info.period_us, info.watchdog_us, info.V_max_V,
                info.dV_max_V, info.dV_trip_V, info.tau_eng_us) == (
                    4096, 1000, 20000, 8000.0, 20.0, 1000.0, 20000)
        assert not info.energised and client.n_sessions == 1 == dev.n_sessions
        samples = _collect(client, lambda s: len(s) >= 20)
        assert dev.host[1] == client.address[1]
        assert _increasing(samples)
        # the safe command that took the session is in force, then the watchdog expires
        assert all((s.V_right_V, s.V_left_V, s.clutch_right, s.clutch_left) == (0, 0, 0, 0)
                   for s in samples)
        assert all(s.device_time_us == 1000 * s.sequence for s in samples)


def test_loopback_right_muscle_raises_the_joint():
    # a generous watchdog: a stalled test thread must not interrupt the 1 s of drive
    with FakeDevice(watchdog_s=0.5, key=KEY) as dev, BridgeClient(dev.address,
                                                                  key=KEY) as client:
        _open(client)
        n0 = client.n_received                  # the SAMPLEs that acknowledged the session
        host = _Ramp(client, 6000.0)

        def driven(samples):
            on = [s for s in samples if s.V_right_V == 6000.0]
            return bool(on) and on[-1].sequence - on[0].sequence >= 700

        samples = []
        t_end = time.monotonic() + GUARD_S
        while not driven(samples):
            assert time.monotonic() < t_end, client.stats()
            new = client.poll(0.002)
            host.answer(new)
            samples.extend(new)
        assert _increasing(samples)
        on = [s for s in samples if s.command_sequence in host.stamps]
        assert all(s.command_stamp_ns == host.stamps[s.command_sequence] for s in on)
        # what is driven never rose by more than dV_max per period and reached 6 kV
        driven_v = [s.V_right_V for s in samples]
        assert max(b - a for a, b in zip(driven_v, driven_v[1:])) <= 20.0
        assert dev.n_limit_violations == 0 and not any(s.outputs_off for s in samples[-700:])
        # ~0.7 s at 6 kV: close to the static angle (0.48 rad), well clear of the noise
        assert 0.3 < samples[-1].angle_rad() < 0.7
        assert abs(samples[-1].angle_rad() - dev.theta_rad) < 0.1
        assert client.n_malformed == client.n_out_of_order == client.n_auth_failed == 0
        assert dev.n_malformed == dev.n_out_of_order == dev.n_auth_failed == 0
        assert client.n_received - n0 == len(samples)


def test_watchdog_releases_everything_and_what_follows_is_checked_against_0_V():
    with FakeDevice(watchdog_s=0.02, tau_eng_s=0.0, key=KEY) as dev, \
            BridgeClient(dev.address, key=KEY) as client:
        _open(client)
        wd = dev.watchdog_ticks
        assert wd == 20

        def send():
            client.send_command(10.0, 0.0, 1, 0)

        _collect(client, lambda s: sum(not x.watchdog for x in s) >= 200, send)
        last = client.sequence

        def tripped_enough(samples):
            ack = [s for s in samples if s.command_sequence == last]
            return bool(ack) and samples[-1].sequence > ack[0].sequence + 3 * wd + 50

        samples = _collect(client, tripped_enough)
        ack = [s for s in samples if s.command_sequence == last]
        late = [s for s in samples if s.sequence >= ack[0].sequence + wd + 1 + 5]
        assert len(late) >= 2 * wd
        for s in late:
            assert s.watchdog and s.outputs_off
            assert (s.V_right_V, s.V_left_V, s.clutch_right, s.clutch_left) == (0, 0, 0, 0)
        # not latched: a fresh command within dV_trip of 0 V is applied again ...
        resumed = _collect(client, lambda s: any(x.command_sequence > last and not x.watchdog
                                                 for x in s), send)
        fresh = [s for s in resumed if s.command_sequence > last and not s.watchdog]
        assert (fresh[-1].V_right_V, fresh[-1].clutch_right) == (10.0, 1)
        assert dev.n_limit_violations == 0
        # ... but a host that resumes at 6 kV after a watchdog gap breaks the device's limits
        samples = _collect(client, lambda s: sum(bool(x.status & bp.STATUS_WATCHDOG)
                                                 for x in s) >= 3 * wd)
        big = client.send_command(6000.0, 0.0, 1, 0)
        samples = _collect(client, lambda s: any(x.command_sequence >= big for x in s))
        after = [s for s in samples if s.command_sequence >= big]
        assert all(s.status & bp.STATUS_LIMIT and s.outputs_off and s.V_right_V == 0.0
                   for s in after)
        assert dev.n_limit_violations == 1 and 'above the driven 0 V' in dev.last_violation


def test_malformed_and_forged_datagrams_to_device_are_counted_and_ignored():
    with FakeDevice(watchdog_s=30.0, tau_eng_s=0.0, key=KEY) as dev, \
            BridgeClient(dev.address, key=KEY) as client:
        _open(client)
        good = client.send_command(20.0, 0.0, 1, 0, stamp_ns=77)
        _collect(client, lambda s: any(x.command_sequence == good for x in s))
        malformed = [b'HS', _forge_command(magic=b'XX'), _forge_command(version=9),
                     _forge_command(msg_type=0x33), _forge_sample(), _forge_command()[:-3]]
        forged = [_forge_command(seq=good + 1, vr=40.0), _forge_command(seq=good + 1, key=KEY),
                  _forge_command(seq=good + 1, key=bp.UNAUTHENTICATED_KEY),
                  _flip_mac(bp.encode_command(KS, good + 1, 0, 0, 0, 0, 0))]
        intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            intruder.bind(('127.0.0.1', 0))
            for data in malformed + forged:
                client.send_datagram(data)
                intruder.sendto(data, dev.address)
            intruder.settimeout(0.2)
            with pytest.raises(socket.timeout):
                intruder.recvfrom(4096)          # nothing is answered to the intruder
        finally:
            intruder.close()
        samples = _collect(client, lambda s: dev.n_malformed >= 2 * len(malformed)
                           and dev.n_auth_failed >= 2 * len(forged) and len(s) >= 50)
        assert dev.n_malformed == 2 * len(malformed)
        assert dev.n_auth_failed == 2 * len(forged)
        assert dev.host[1] == client.address[1]     # the intruder did not take over
        assert any(s.status & bp.STATUS_RX_ERROR for s in samples)
        assert any(s.status & bp.STATUS_AUTH_ERROR for s in samples)
        for s in samples:
            assert s.command_sequence == good and s.command_stamp_ns == 77
            assert (s.V_right_V, s.V_left_V, s.clutch_right, s.clutch_left) == (20, 0, 1, 0)
        assert dev.applied == (20.0, 0.0, 1, 0)
        assert dev.last_error


def test_forged_datagrams_do_not_feed_the_watchdog():
    with FakeDevice(watchdog_s=0.02, tau_eng_s=0.0, key=KEY) as dev, \
            BridgeClient(dev.address, key=KEY) as client:
        _open(client)
        good = client.send_command(20.0, 0.0, 1, 0)
        forged = _forge_command(seq=good + 1, vr=20.0)
        # forgeries keep arriving all along, yet the watchdog expires and stays expired
        samples = _collect(client, lambda s: len(s) >= 100 and all(x.watchdog for x in s[-100:]),
                           lambda: client.send_datagram(forged))
        # the forged sequence is never taken; samples the device sent before it took the
        # genuine command still name the session's opening one (seen on a loaded machine)
        seqs = sorted({s.command_sequence for s in samples})
        assert seqs[-1] == good and samples[-1].command_sequence == good, (good, seqs)
        assert samples[-1].outputs_off and samples[-1].V_right_V == 0.0
        assert dev.n_auth_failed >= 1


def test_client_counts_and_drops_bad_samples():
    with FakeDevice(watchdog_s=30.0, key=KEY) as dev, BridgeClient(dev.address,
                                                                   key=KEY) as client:
        _open(client)
        _collect(client, lambda s: len(s) >= 10)
        auth0 = client.n_auth_failed
        dev.inject(corrupt_next_n=3, garbage_n=2, duplicate_next_n=4, drop_next_n=5)
        samples = _collect(client, lambda s: client.n_auth_failed - auth0 >= 3
                           and client.n_malformed >= 2 and client.n_out_of_order >= 4
                           and len(s) >= 50)
        assert _increasing(samples)
        assert client.n_auth_failed - auth0 == 3 and client.n_out_of_order == 4
        assert client.n_malformed == 2
        assert client.n_lost >= 5 + 3                  # dropped and corrupted sequences
        assert client.last_error
        # a datagram from a stranger is not even decoded
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            stranger.sendto(bp.encode_sample(KS, 10 ** 6, 0, 0, 0, 0, 0.0, 0.0, 0, 0),
                            ('127.0.0.1', client.address[1]))
        finally:
            stranger.close()
        _collect(client, lambda s: client.n_foreign == 1 and len(s) >= 5)
        assert client.last_sample.sequence < 10 ** 6


def test_client_refuses_an_invalid_command_before_sending():
    with FakeDevice(key=KEY) as dev, BridgeClient(dev.address, key=KEY) as client:
        with pytest.raises(bp.ProtocolError, match='no session'):
            client.send_command(0.0, 0.0, 0, 0)
        _open(client)
        n_sent, seq = client.n_sent, client.sequence
        with pytest.raises(bp.ProtocolError, match='both clutches'):
            client.send_command(100.0, 0.0, 1, 1)
        with pytest.raises(bp.ProtocolError, match='outside'):
            client.send_command(8500.0, 0.0, 1, 0)
        assert client.n_sent == n_sent and client.sequence == seq
    assert client.closed


def test_a_host_with_another_key_gets_no_session_and_is_told_why():
    with FakeDevice(key=KEY) as dev, BridgeClient(dev.address, key=OTHER) as client:
        with pytest.raises(LinkError, match='no INFO answered HELLO within 0.3 s') as info:
            client.open_session(0.3)
        assert info.value.kind == 'silent'        # the device does not answer a forged HELLO
        assert dev.n_auth_failed >= 1 and dev.host is None
        assert OTHER.hex() not in str(info.value)
    # a device with another key: its INFO fails here, and the message says so
    with FakeDevice(key=OTHER) as dev, BridgeClient(dev.address, key=None) as client:
        with pytest.raises(LinkError, match='no INFO'):
            client.open_session(0.3)
    with FakeDevice(key=None) as dev, BridgeClient(dev.address, key=KEY) as client:
        with pytest.raises(LinkError):
            client.open_session(0.3)


def test_an_unauthenticated_link_works_only_on_both_ends_explicitly():
    with FakeDevice(key=None) as dev, BridgeClient(dev.address, key=None) as client:
        info = _open(client)
        assert not client.authenticated and not dev._link.authenticated
        assert info.counts_per_rev == 4096
        assert len(_collect(client, lambda s: len(s) >= 5)) >= 5


def test_injected_estop_and_over_voltage_hold_outputs_off_until_an_authenticated_clear():
    with FakeDevice(watchdog_s=30.0, tau_eng_s=0.0, key=KEY) as dev, \
            BridgeClient(dev.address, key=KEY) as client:
        _open(client)

        def send(v=20.0):
            return lambda: client.send_command(v, 0.0, 1, 0)

        _collect(client, lambda s: any(x.V_right_V == 20.0 for x in s), send())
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
            client.clear_faults()
            _collect(client, lambda s: any(x.V_right_V == 20.0 for x in s), send())
        dev.inject(encoder_fault=True)
        samples = _collect(client, lambda s: sum(bool(x.status & bp.STATUS_ENCODER_FAULT)
                                                 for x in s) >= 50, send())
        frozen = [s.encoder_counts for s in samples if s.status & bp.STATUS_ENCODER_FAULT]
        assert len(set(frozen)) == 1
        dev.inject(encoder_fault=False)


def test_frozen_device_sends_nothing_then_resumes_with_a_gap():
    with FakeDevice(watchdog_s=30.0, key=KEY) as dev, BridgeClient(dev.address, key=KEY,
                                                                   rehello_s=0.0) as client:
        _open(client)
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


def test_a_device_restart_recovers_through_a_new_session_and_a_host_restart_too():
    dev = FakeDevice(key=KEY).start()
    port = dev.address[1]
    try:
        with BridgeClient(('127.0.0.1', port), key=KEY, rehello_s=0.1) as client:
            _open(client)
            _collect(client, lambda s: len(s) >= 20)
            dev.stop()                                    # the device reboots ...
            dev = FakeDevice(bind_addr=('127.0.0.1', port), key=KEY).start()
            # ... its old session is gone: the client's COMMANDs fail there, no SAMPLE comes,
            # and after rehello_s of silence the client offers a new session by itself
            samples = _collect(client, lambda s: len(s) >= 20,
                               lambda: client.send_command(0.0, 0.0, 0, 0))
            assert client.n_sessions == 2 and dev.n_sessions == 1
            assert dev.host[1] == client.address[1] and _increasing(samples)
            assert samples[0].sequence < 1000          # the new device's period counter
        # the host restarts (a new socket, a new session): once the old host's watchdog has
        # made the outputs safe the device takes it
        with BridgeClient(('127.0.0.1', port), key=KEY) as client2:
            _open(client2)
            assert dev.host[1] == client2.address[1] and dev.n_sessions == 2
            assert len(_collect(client2, lambda s: len(s) >= 5)) >= 5
    finally:
        dev.stop()


def test_a_second_host_with_the_key_cannot_take_over_an_energised_device():
    with FakeDevice(key=KEY, watchdog_s=30.0, tau_eng_s=0.0) as dev, \
            BridgeClient(dev.address, key=KEY) as first, \
            BridgeClient(dev.address, key=KEY) as second:
        _open(first)
        _collect(first, lambda s: any(x.V_right_V == 20.0 for x in s),
                 lambda: first.send_command(20.0, 0.0, 1, 0))
        with pytest.raises(LinkError, match='energised, pinned to another host') as info:
            second.open_session(0.5)
        assert info.value.kind == 'pinned'
        assert dev.n_refused_energised >= 1 and dev.host[1] == first.address[1]
        assert dev.applied == (20.0, 0.0, 1, 0)
        # the first host goes safe: now the second one may take the device
        first.send_command(0.0, 0.0, 0, 0)
        _collect(first, lambda s: any(x.outputs == (0.0, 0.0, 0, 0) for x in s))
        _open(second)
        assert dev.host[1] == second.address[1]
