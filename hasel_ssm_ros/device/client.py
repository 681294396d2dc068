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


"""Host end of the device link: :class:`BridgeClient`, a UDP socket (``doc/protocol.md``)."""

from __future__ import annotations

import math
import select
import socket
from typing import Optional

from hasel_ssm_ros.device.protocol import (decode, encode_command, encode_hello, INFO, Info,
                                           MAX_DATAGRAM_BYTES, next_sequence, ProtocolError,
                                           RESYNC_WINDOW, SAMPLE, Sample, sequence_delta)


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
