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
The link's sessions (``device.session``) under a lossy network and an attacker.

The network loses, reorders and duplicates; the attacker records, replays, forges and spoofs.

A ``hypothesis.stateful`` machine connects a :class:`HostSession` (address H), a second
genuine host with the key (H2, a bridge started twice) and a :class:`DeviceSession` through
queues it delivers from in any order; the attacker (address A, or spoofing H, H2 or the
device) sends random bytes, bit-flipped and truncated copies, frames under the well-known
zero key and replays of anything it saw.  Either end may restart.  After every step:

* the device accepted only COMMANDs a genuine host built in the device's present session,
  each once, in increasing order; its host changed only while its outputs were safe;
* the host accepted only SAMPLEs the device built in the host's present session, each once,
  in increasing order; a session started only by an INFO answering one of its own HELLOs;
* nothing the attacker sent was ever accepted, and the next fresh genuine datagram of the
  present session is (the genuine order is never disturbed).
"""

import os

from hasel_ssm_ros.device import protocol as bp
from hasel_ssm_ros.device.session import DeviceSession, HostSession
from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import (initialize, invariant, precondition, rule,
                                 RuleBasedStateMachine)

KEY = os.urandom(32)
INFO = {'counts_per_rev': 4096, 'period_us': 1000, 'watchdog_us': 20000, 'V_max_V': 8000.0,
        'dV_max_V': 20.0, 'dV_trip_V': 200.0, 'tau_eng_us': 20000}
SAFE = (0.0, 0.0, 0, 0)
H, H2, A, DEV = ('10.0.0.1', 5000), ('10.0.0.2', 5000), ('10.0.0.66', 6666), ('10.0.0.9', 47800)
outputs = st.sampled_from([SAFE, SAFE, (0.0, 0.0, 1, 0), (20.0, 0.0, 1, 0), (0.0, 40.0, 0, 1)])


class LinkMachine(RuleBasedStateMachine):
    """Two genuine hosts, one device, a lossy network and an attacker."""

    def __init__(self):
        super().__init__()
        self.hosts = {H: HostSession(KEY), H2: HostSession(KEY)}
        self.device = DeviceSession(KEY, INFO)
        self.to_device = []          # (data, source address)
        self.to_host = {H: [], H2: []}
        self.seen = []               # every datagram on the wire (the attacker's recording)
        self.genuine_cmd = {}        # data -> (host address, session key, sequence, outputs)
        self.genuine_sample = {}     # data -> (session key, sequence)
        self.accepted_cmds = set()
        self.accepted_samples = {H: set(), H2: set()}
        self.last_cmd = 0
        self.last_sample = {H: 0, H2: 0}
        self.outputs = SAFE          # what the device drives (the command in force)
        self.tick = 0
        self.forged = set()
        self.device_key = None       # the device's present session key

    # ------------------------------------------------------------ genuine traffic
    @initialize()
    def connect(self):
        self.handshake(H, SAFE)

    @rule(who=st.sampled_from([H, H, H2]), out=outputs)
    def handshake(self, who, out):
        """HELLO, INFO and a first COMMAND, each delivered at once (the common case)."""
        self.hello(who)
        self._device_receives(*self.to_device.pop())
        if self.to_host[who]:
            self._host_receives(who, self.to_host[who].pop())
        self.command(who, out)
        if self.to_device and self.to_device[-1][1] == who:
            self._device_receives(*self.to_device.pop())

    @rule(who=st.sampled_from([H, H, H2]), out=outputs)
    def command_delivered(self, who, out):
        self.command(who, out)
        if self.to_device and self.to_device[-1][1] == who:
            self._device_receives(*self.to_device.pop())

    @rule()
    def period_delivered(self):
        self.device_period()
        host = self.device.host
        if host is not None and self.to_host[host]:
            self._host_receives(host, self.to_host[host].pop())

    @rule(who=st.sampled_from([H, H2]))
    def hello(self, who):
        _, data = self.hosts[who].hello()
        self.to_device.append((data, who))
        self.seen.append(data)

    @rule(who=st.sampled_from([H, H2]), out=outputs)
    def command(self, who, out):
        host = self.hosts[who]
        if not host.established:
            return
        seq, data = host.command(*out)
        self.genuine_cmd[data] = (who, host._session_key, seq, out)
        self.to_device.append((data, who))
        self.seen.append(data)

    @rule()
    def device_period(self):
        self.tick += 1
        data = self.device.sample(self.tick, self.tick * 1000, None, 0, self.outputs, 0)
        if data is None:
            return
        self.genuine_sample[data] = (self.device._session_key, self.tick)
        self.to_host[self.device.host].append(data)
        self.seen.append(data)

    @precondition(lambda self: self.to_device)
    @rule(data=st.data())
    def deliver_to_device(self, data):
        i = data.draw(st.integers(0, len(self.to_device) - 1))
        keep = data.draw(st.booleans())              # duplicated on the way
        frame, src = self.to_device[i] if keep else self.to_device.pop(i)
        self._device_receives(frame, src)

    @precondition(lambda self: self.to_host[H] or self.to_host[H2])
    @rule(data=st.data())
    def deliver_to_host(self, data):
        who = data.draw(st.sampled_from([w for w in (H, H2) if self.to_host[w]]))
        queue = self.to_host[who]
        i = data.draw(st.integers(0, len(queue) - 1))
        frame = queue[i] if data.draw(st.booleans()) else queue.pop(i)
        self._host_receives(who, frame)

    @precondition(lambda self: self.to_device or self.to_host[H])
    @rule(data=st.data())
    def lose(self, data):
        queue = self.to_device if self.to_device else self.to_host[H]
        queue.pop(data.draw(st.integers(0, len(queue) - 1)))

    @rule(who=st.sampled_from([H, H2]))
    def host_restarts(self, who):
        self.hosts[who] = HostSession(KEY)
        self.to_host[who] = []
        self.last_sample[who] = 0
        self.accepted_samples[who] = set()

    @rule()
    def device_restarts(self):
        self.device = DeviceSession(KEY, INFO)
        self.outputs, self.last_cmd, self.device_key = SAFE, 0, None

    # ------------------------------------------------------------ the attacker
    @precondition(lambda self: self.seen)
    @rule(data=st.data(), src=st.sampled_from([A, H, H2]), to_device=st.booleans())
    def replay(self, data, src, to_device):
        frame = data.draw(st.sampled_from(self.seen))
        self._attack(frame, src, to_device)

    @precondition(lambda self: self.seen)
    @rule(data=st.data(), src=st.sampled_from([A, H, H2]), to_device=st.booleans())
    def tamper(self, data, src, to_device):
        frame = bytearray(data.draw(st.sampled_from(self.seen)))
        how = data.draw(st.sampled_from(['flip', 'cut', 'extend', 'zero_key']))
        if how == 'flip':
            bit = data.draw(st.integers(0, len(frame) * 8 - 1))
            frame[bit // 8] ^= 1 << (bit % 8)
        elif how == 'cut':
            frame = frame[:data.draw(st.integers(0, len(frame) - 1))]
        elif how == 'extend':
            frame += data.draw(st.binary(min_size=1, max_size=8))
        else:                                    # the right body, sealed under the zero key
            frame = frame[:-16] + bp.mac(bp.UNAUTHENTICATED_KEY, bytes(frame[:-16]))
        self._attack(bytes(frame), src, to_device, forged=True)

    @rule(frame=st.binary(max_size=100), src=st.sampled_from([A, H]), to_device=st.booleans())
    def garbage(self, frame, src, to_device):
        self._attack(frame, src, to_device, forged=True)

    def _attack(self, frame, src, to_device, forged=False):
        if forged:
            self.forged.add(frame)
        if to_device:
            self._device_receives(frame, src)
        else:
            self._host_receives(H, frame)          # spoofing the device's address

    # ------------------------------------------------------------ the checks
    def _device_receives(self, frame, src):
        dev = self.device
        host_before, safe = dev.host, self.outputs == SAFE
        cmd, reply = dev.receive(frame, src, safe)
        if reply is not None:                    # an INFO to the HELLO's source address
            if src in self.to_host:
                self.to_host[src].append(reply)
            self.seen.append(reply)
        if dev.host != host_before:
            assert safe, 'the device moved its host while energised'
        if cmd is None:
            return
        assert frame not in self.forged and frame in self.genuine_cmd, 'a non-genuine COMMAND'
        who, key, seq, out = self.genuine_cmd[frame]
        assert who == dev.host == src and key == dev._session_key, 'a COMMAND of another session'
        if key != self.device_key:               # a new session: its order starts afresh
            self.device_key, self.last_cmd = key, 0
        assert seq > self.last_cmd and frame not in self.accepted_cmds, 'a replayed COMMAND'
        self.accepted_cmds.add(frame)
        self.last_cmd = seq
        self.outputs = out

    def _host_receives(self, who, frame):
        host = self.hosts[who]
        key_before = host._session_key
        msg = host.receive(frame)
        if msg is None:
            return
        assert frame not in self.forged, 'a forged datagram was accepted'
        if isinstance(msg, bp.Info):
            assert host._session_key != key_before      # only an INFO to a HELLO of its own
            self.last_sample[who] = 0
            return
        key, seq = self.genuine_sample[frame]
        assert key == host._session_key, 'a SAMPLE of another session'
        assert seq > self.last_sample[who] and frame not in self.accepted_samples[who]
        self.accepted_samples[who].add(frame)
        self.last_sample[who] = seq

    @invariant()
    def a_fresh_genuine_command_of_the_present_session_is_accepted(self):
        dev = self.device
        if dev.host is None:
            return
        host = self.hosts[dev.host]
        if host._session_key != dev._session_key:
            return
        # a probe on a copy of both ends: the next COMMAND the host builds goes through
        import copy
        h, d = copy.deepcopy(host), copy.deepcopy(dev)
        _, frame = h.command(*self.outputs)
        cmd, _ = d.receive(frame, dev.host, self.outputs == SAFE)
        assert cmd is not None, f'a fresh genuine COMMAND was refused: {d.last_error}'

    @invariant()
    def a_fresh_genuine_sample_of_the_present_session_is_accepted(self):
        dev = self.device
        if dev.host is None or self.hosts[dev.host]._session_key != dev._session_key:
            return
        import copy
        h, d = copy.deepcopy(self.hosts[dev.host]), copy.deepcopy(dev)
        seq = max(self.tick, self.last_sample[dev.host]) + 1
        assert h.receive(d.sample(seq, 0, None, 0, self.outputs, 0)) is not None, h.last_error


TestLink = LinkMachine.TestCase
TestLink.settings = settings(max_examples=150, stateful_step_count=60, deadline=None)


def test_a_session_is_taken_only_while_safe_and_recovers_after_a_device_restart():
    host, other = HostSession(KEY), HostSession(KEY)
    dev = DeviceSession(KEY, INFO)

    def handshake(h, addr, safe, first=(0.0, 0.0, 1, 0)):
        _, hello = h.hello()
        _, info = dev.receive(hello, addr, safe)
        assert isinstance(h.receive(info), bp.Info)
        _, frame = h.command(*first)
        return dev.receive(frame, addr, safe)[0]

    assert handshake(host, H, True) is not None and dev.host == H
    # energised: a second genuine host with the key gets an INFO (ENERGISED) but no session
    _, hello = other.hello()
    _, info = dev.receive(hello, H2, False)
    assert bp.decode(info, KEY).energised
    assert isinstance(other.receive(info), bp.Info)
    _, frame = other.command(0.0, 0.0, 0, 0)
    assert dev.receive(frame, H2, False) == (None, None)
    assert dev.host == H and dev.n_refused_energised == 1
    # once the device is safe, the same COMMAND of the new host would take it; a fresh one does
    _, frame = other.command(0.0, 0.0, 0, 0)
    assert dev.receive(frame, H2, True)[0] is not None and dev.host == H2
    # the old host's COMMANDs are now stale, not authentication failures
    _, frame = host.command(0.0, 0.0, 0, 0)
    assert dev.receive(frame, H, True) == (None, None) and dev.n_stale == 1
    # the device restarts: the host's session is gone, a new HELLO recovers
    dev = DeviceSession(KEY, INFO)
    _, frame = other.command(0.0, 0.0, 0, 0)
    assert dev.receive(frame, H2, True) == (None, None) and dev.n_auth_failed == 1
    assert handshake(other, H2, True, SAFE) is not None and dev.host == H2


def test_an_unauthenticated_end_does_not_talk_to_a_keyed_one():
    keyed, open_ = DeviceSession(KEY, INFO), DeviceSession(None, INFO)
    host = HostSession(None)
    _, hello = host.hello()
    assert keyed.receive(hello, H, True) == (None, None) and keyed.n_auth_failed == 1
    _, info = open_.receive(hello, H, True)
    assert isinstance(host.receive(info), bp.Info) and not host.authenticated
