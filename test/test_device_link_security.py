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
Issue 24, finding 1, through real UDP sockets: only the keyed host commands, only the device feeds.

Nobody but the host that holds the key commands the device, nobody but the device feeds the
host.

An outsider (a socket of its own, or spoofing the device's source address) sends what it can
without the key: version 1 frames with a valid CRC (what the withdrawn protocol obeyed),
version 2 frames with a MAC under the well-known all-zero key, under a random key, or under the
long-term key's place in another type, and replays of genuine datagrams it recorded.  What the
device *drives* is recorded at the plant's input, period by period (``_Tap``), and what the
host accepts from its client.  The helpers also run against the version 1 code (no ``key``
argument): there the tests fail with the numbers the issue quotes.  No assertion is on speed:
each phase runs for a number of device periods; wall-clock guards only bound a hung test.
"""

import inspect
import os
import socket
import struct
import threading
import time
import zlib

from hasel_ssm_ros.device import protocol as bp
from hasel_ssm_ros.device.client import BridgeClient
from hasel_ssm_ros.device.fake_device import FakeDevice

GUARD_S = 60.0
KEY = os.urandom(32)
NEW = 'key' in inspect.signature(FakeDevice.__init__).parameters
SAFE = (0.0, 0.0, 0, 0)
ENERGISED_8KV = (8000.0, 0.0, 1, 0)


# ---------------------------------------------------------------------------- outside datagrams
def _v1_command(seq, vr, vl, bits, flags=0):
    """Return a version 1 COMMAND with a valid CRC-32 (the withdrawn protocol's only check)."""
    body = struct.pack('<2sBBIQffBB', b'HS', 1, 0x01, seq & 0xFFFFFFFF, 0, vr, vl, bits, flags)
    return body + struct.pack('<I', zlib.crc32(body))


def _v1_sample(seq, counts):
    body = struct.pack('<2sBBIQIQiffBB', b'HS', 1, 0x81, seq & 0xFFFFFFFF, 0, 0, 0, counts,
                       0.0, 0.0, 0, 0)
    return body + struct.pack('<I', zlib.crc32(body))


def _v2(fmt, fields, key):
    body = struct.pack(fmt, *fields)
    import hmac
    return body + hmac.new(key, body, 'sha256').digest()[:16]


def _v2_commands(seq, vr, vl, bits, flags=0):
    """Version 2 COMMANDs an outsider can build: zero key, random key, random MAC bytes."""
    fields = (b'HS', 2, 0x01, seq, 0, vr, vl, bits, flags)
    out = [_v2('<2sBBQQffBB', fields, k) for k in (bytes(32), os.urandom(32))]
    out.append(struct.pack('<2sBBQQffBB', *fields) + os.urandom(16))
    return out


def _v2_samples(seq, counts):
    fields = (b'HS', 2, 0x81, seq, 0, 0, 0, counts, 0.0, 0.0, 0, 0)
    out = [_v2('<2sBBQQQQiffBB', fields, k) for k in (bytes(32), os.urandom(32))]
    out.append(struct.pack('<2sBBQQQQiffBB', *fields) + os.urandom(16))
    return out


def _outside_commands(seq, vr, vl, bits, flags=0):
    return [_v1_command(seq, vr, vl, bits, flags)] + _v2_commands(seq, vr, vl, bits, flags)


# ---------------------------------------------------------------------------- both versions
def _device(**kwargs):
    if NEW:
        kwargs.setdefault('key', KEY)
    return FakeDevice(**kwargs)


def _client(addr, **kwargs):
    if NEW:
        kwargs.setdefault('key', KEY)
    return BridgeClient(addr, **kwargs)


def _open(client):
    if NEW:
        client.open_session(GUARD_S)
        return
    client.send_hello()
    t_end = time.monotonic() + GUARD_S
    while client.device_info is None:
        assert time.monotonic() < t_end, 'no INFO'
        client.poll(0.01)


class _Tap:
    """Record what the device drives each period: the outputs handed to the joint plant."""

    def __init__(self, dev):
        self.periods = []
        self._lock = threading.Lock()
        step = dev._joint.step

        def recording_step(vr, vl, cr, cl):
            with self._lock:
                self.periods.append((float(vr), float(vl), int(cr), int(cl)))
            return step(vr, vl, cr, cl)

        dev._joint.step = recording_step

    def __len__(self):
        with self._lock:
            return len(self.periods)

    def since(self, k):
        with self._lock:
            return list(self.periods[k:])


class _Recorder:
    """A client's socket that keeps a copy of every datagram it receives (for replays)."""

    def __init__(self, sock):
        self._sock = sock
        self.received = []

    def recvfrom(self, n):
        data, addr = self._sock.recvfrom(n)
        self.received.append(data)
        return data, addr

    def __getattr__(self, name):
        return getattr(self._sock, name)


def _outsider():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(('127.0.0.1', 0))
    s.setblocking(False)
    return s


def _drain(sock, samples_only=False):
    """Return how many datagrams (SAMPLEs only: of type 0x81) wait on ``sock``."""
    n = 0
    while True:
        try:
            data, _ = sock.recvfrom(4096)
        except (BlockingIOError, InterruptedError):
            return n
        n += not samples_only or data[3:4] == b'\x81'


def _run(tap, periods, each, guard_s=GUARD_S):
    """Call ``each()`` until the device has computed ``periods`` more periods."""
    k_end = len(tap) + periods
    t_end = time.monotonic() + guard_s
    while len(tap) < k_end:
        assert time.monotonic() < t_end, f'the device computed {len(tap)} of {k_end} periods'
        each()


def _energised(periods):
    return [p for p in periods if p != SAFE]


# ---------------------------------------------------------------------------- the findings
def test_an_outside_command_from_another_socket_moves_nothing():
    """f1df29d: one outside COMMAND drove 0 -> 8000 V with the clutch engaged in one period."""
    with _device() as dev, _client(dev.address) as host:
        tap = _Tap(dev)
        _open(host)
        outsider = _outsider()
        try:
            def answer():                  # a bridge: one safe COMMAND per SAMPLE
                for _ in host.poll(0.001):
                    host.send_command(0.0, 0.0, 0, 0)

            host.send_command(0.0, 0.0, 0, 0)
            _run(tap, 50, answer)
            k0 = len(tap)
            for data in _outside_commands(host.sequence + 1, 8000.0, 0.0, 1):
                outsider.sendto(data, dev.address)
            _run(tap, 100, answer)
            driven = tap.since(k0)
            heard = _drain(outsider)
        finally:
            outsider.close()
        bad = _energised(driven)
        assert not bad, (
            f'an outside COMMAND was obeyed: the device drove {max(p[0] for p in bad):g} V '
            f'with the clutch engaged {bad[0][2:]} in {len(bad)} of {len(driven)} periods '
            f'(the first {driven.index(bad[0])} periods after it was sent; the period before '
            f'drove {(tap.periods[k0 - 1])}), and sent {heard} datagrams to the outsider')
        assert heard == 0, f'{heard} datagrams were sent to the outsider'
        assert dev.host[1] == host.address[1]
        if NEW:
            assert dev.n_auth_failed + dev.n_malformed >= 4


def test_an_outsider_at_1_khz_beside_a_bridge_at_1_khz_never_energises_anything():
    """f1df29d: 8000 V on an engaged clutch in 12-94 % of periods (5 runs)."""
    with _device() as dev, _client(dev.address) as host:
        tap = _Tap(dev)
        _open(host)
        outsider = _outsider()
        seq = [10 ** 6]
        next_t = [time.monotonic()]
        try:
            def both_at_1_khz():
                host.poll(0.0003)
                now = time.monotonic()
                if now < next_t[0]:
                    return
                next_t[0] = max(next_t[0] + 0.001, now - 0.01)
                host.send_command(0.0, 0.0, 0, 0)
                seq[0] += 1
                for data in _outside_commands(seq[0], 8000.0, 0.0, 1):
                    outsider.sendto(data, dev.address)

            _run(tap, 20, both_at_1_khz)
            k0 = len(tap)
            _run(tap, 1000, both_at_1_khz)
            driven = tap.since(k0)
            heard = _drain(outsider)
        finally:
            outsider.close()
        at_8kv = [p for p in driven if p == ENERGISED_8KV]
        assert not _energised(driven), (
            f'8000 V on an engaged clutch in {len(at_8kv)} of {len(driven)} periods '
            f'({100.0 * len(at_8kv) / len(driven):.0f} %); {heard} datagrams went to the '
            f'outsider')
        assert heard == 0
        assert dev.host[1] == host.address[1]


def test_an_outside_clear_faults_does_not_clear_a_latched_over_voltage():
    """f1df29d: one outside CLEAR_FAULTS cleared a latched OVER_VOLTAGE."""
    with _device(watchdog_s=0.5) as dev, _client(dev.address) as host:
        tap = _Tap(dev)
        _open(host)
        outsider = _outsider()
        command = [(0.0, 0.0, 1, 0)]
        next_t = [time.monotonic()]
        seq = [10 ** 6]
        outside = [False]          # send the outside CLEAR_FAULTS (once) at the next period
        try:
            def host_at_1_khz():           # engage, wait, then 20 V; the outsider clears
                host.poll(0.0003)
                now = time.monotonic()
                if now < next_t[0]:
                    return
                next_t[0] = max(next_t[0] + 0.001, now - 0.01)
                host.send_command(*command[0])
                if outside[0]:             # once: one outside CLEAR_FAULTS of each kind
                    outside[0] = False
                    for data in _outside_commands(seq[0], 0.0, 0.0, 0, bp.FLAG_CLEAR_FAULTS):
                        outsider.sendto(data, dev.address)

            _run(tap, 60, host_at_1_khz)
            command[0] = (20.0, 0.0, 1, 0)
            _run(tap, 20, host_at_1_khz)
            assert tap.since(len(tap) - 1) == [(20.0, 0.0, 1, 0)], tap.since(len(tap) - 5)
            dev.inject(over_voltage=True)
            _run(tap, 10, host_at_1_khz)
            assert tap.since(len(tap) - 5) == [SAFE] * 5         # latched: outputs off
            k0 = len(tap)
            outside[0] = True
            _run(tap, 200, host_at_1_khz)
            driven = tap.since(k0)
            heard = _drain(outsider)
        finally:
            outsider.close()
        bad = _energised(driven)
        assert not bad, (
            f'the outsider cleared the latched OVER_VOLTAGE: the device drove '
            f'{max(p[0] for p in bad):g} V again in {len(bad)} of {len(driven)} periods, from '
            f'period {driven.index(bad[0])} after the outside CLEAR_FAULTS')
        assert heard == 0
        status = host.poll(0.05)
        assert status and all(s.status & bp.STATUS_OVER_VOLTAGE for s in status[-5:])
        # the host's own authenticated CLEAR_FAULTS at 0 V clears it
        host.clear_faults()
        t_end = time.monotonic() + GUARD_S
        while not (status and not status[-1].status & bp.STATUS_OVER_VOLTAGE):
            assert time.monotonic() < t_end
            status = host.poll(0.01) or status


def test_a_forged_sample_neither_reaches_the_host_nor_drops_genuine_samples():
    """f1df29d: a forged SAMPLE was accepted (0 -> 1.0 rad), then 205-226 genuine ones dropped."""
    with _device(watchdog_s=30.0) as dev, _client(dev.address) as host:
        tap = _Tap(dev)
        recorder = _Recorder(host._sock)
        host._sock = recorder                       # keeps the raw genuine SAMPLEs
        _open(host)
        host.send_command(0.0, 0.0, 0, 0)
        accepted = []
        _run(tap, 1100, lambda: accepted.extend(host.poll(0.002)))
        assert len(accepted) > 1000
        angles = [s.angle_rad() for s in accepted]
        assert max(abs(a) for a in angles) < 0.05           # the joint hangs at rest
        last = accepted[-1].sequence
        out_of_order0, n0 = host.n_out_of_order, len(accepted)
        counts = bp.rad_to_counts(1.0)
        # spoofed source: sent through the device's own socket (a LAN attacker forges the
        # source address of a UDP datagram)
        forged = [_v1_sample(last + 220, counts)] + _v2_samples(last + 220, counts)
        for data in forged:
            dev._sock.sendto(data, host.address)
        _run(tap, 500, lambda: accepted.extend(host.poll(0.002)))
        new = accepted[n0:]
        forged_seen = [s for s in new if s.encoder_counts == counts]
        dropped = host.n_out_of_order - out_of_order0
        assert not forged_seen and dropped == 0, (
            f'a forged SAMPLE was accepted ({len(forged_seen)}: '
            f'{max(abs(a) for a in angles):.2f} -> {bp.counts_to_rad(counts):.2f} rad) and '
            f'{dropped} genuine SAMPLEs were then dropped as out of order')
        # replays of genuine SAMPLEs, recent ones and one 1000+ periods old (version 1 took
        # a sequence that far behind for a device restart), also spoofed
        genuine = [d for d in recorder.received if d[3:4] == b'\x81']
        replays = [genuine[5], genuine[len(genuine) // 2]] + genuine[-3:]
        n1 = len(accepted)
        for data in replays:
            dev._sock.sendto(data, host.address)
        _run(tap, 200, lambda: accepted.extend(host.poll(0.002)))
        seqs = [s.sequence for s in accepted]
        assert all(b > a for a, b in zip(seqs, seqs[1:])), \
            f'a replayed SAMPLE was accepted: the sequence went {seqs[n1 - 1]} -> ' \
            f'{min(seqs[n1:])}'
        assert max(abs(s.angle_rad()) for s in accepted) < 0.05


def test_a_replayed_command_of_the_host_or_of_an_earlier_session_is_not_applied():
    """What an outsider records while the host drives the joint never drives it again."""
    with _device(watchdog_s=0.5, **({'tau_eng_s': 0.0} if NEW else {})) as dev:
        tap = _Tap(dev)
        recorded = []
        with _client(dev.address) as host:
            send = host._send

            def recording_send(data):
                recorded.append(data)
                return send(data)

            host._send = recording_send
            _open(host)
            for v in range(0, 200, 20):
                host.send_command(float(v), 0.0, 1, 0)
                host.poll(0.002)
            _run(tap, 50, lambda: host.poll(0.002))
            assert dev.applied == (180.0, 0.0, 1, 0)
            # replayed from the host's own address (spoofed): older sequences, same session
            k0 = len(tap)
            for data in recorded[1:]:
                host.send_datagram(data)
            _run(tap, 30, lambda: host.poll(0.002))
            assert set(tap.since(k0 + 5)) == {(180.0, 0.0, 1, 0)}
            host.send_command(0.0, 0.0, 0, 0)
            _run(tap, 30, lambda: host.poll(0.002))
        # the host restarts (a new client, a new session); the old recording replayed
        with _client(dev.address) as host2:
            _open(host2)
            host2.send_command(0.0, 0.0, 0, 0)
            k0 = len(tap)
            outsider = _outsider()
            try:
                for data in recorded[:-1]:     # all but the last, safe, COMMAND
                    outsider.sendto(data, dev.address)
                    host2.send_datagram(data)        # and from the new host's address
                _run(tap, 50, lambda: host2.poll(0.002))
                heard = _drain(outsider, samples_only=True)    # a replayed HELLO gets an INFO
            finally:
                outsider.close()
            bad = _energised(tap.since(k0))
            assert not bad and heard == 0, (
                f'a COMMAND recorded in an earlier session drove '
                f'{max([p[0] for p in bad] + [0.0]):g} V in {len(bad)} of {len(tap.since(k0))} '
                f'periods; {heard} SAMPLEs went to the outsider')
            assert dev.host[1] == host2.address[1]
