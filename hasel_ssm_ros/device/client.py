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
import os
import select
import socket
import time
from typing import Callable, Optional

from hasel_ssm_ros.device.protocol import (FLAG_CLEAR_FAULTS, Info, MAX_DATAGRAM_BYTES,
                                           ProtocolError, Sample)
from hasel_ssm_ros.device.session import HostSession


class LinkError(RuntimeError):
    """
    The device link could not be set up; the one-line message says why (never the key).

    Attributes
    ----------
    kind : str
        ``'silent'`` (no INFO, nothing authentic from the device), ``'auth'`` (datagrams
        from the device failed authentication: another key) or ``'pinned'`` (the device
        answered but took no COMMAND of the new session: energised, pinned to another host).

    """

    def __init__(self, message: str, kind: str):
        super().__init__(message)
        self.kind = kind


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

    Not thread-safe: use one client from one thread (the bridge node's timer).  The session
    is set up by :meth:`open_session` (HELLO, the device's INFO, a first safe COMMAND the
    device acknowledges).  Afterwards :meth:`poll` starts a new session by itself when the
    device has been silent for ``rehello_s`` (a device restart, a link that was down): a new
    HELLO every ``rehello_s`` until an INFO answers, then one safe COMMAND that makes the
    device take the new session (it does once its outputs are safe).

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
    key : bytes or None
        The long-term link key (>= 32 bytes, :func:`hasel_ssm_ros.device.keys.load_key`),
        or None for an unauthenticated link (the well-known all-zero key); required, so that
        an unauthenticated link is always asked for explicitly.
    rehello_s : float, optional
        Silence of the device in s after which :meth:`poll` starts a new session (default
        1 s; 0: never).
    nonce : callable, optional
        Random source of the session nonces (default ``os.urandom``).

    Attributes
    ----------
    n_sent : int
        COMMAND and HELLO datagrams handed to the kernel.
    n_send_failed : int
        Datagrams the kernel refused for lack of buffer space (dropped).
    n_received : int
        SAMPLEs accepted (returned by :meth:`poll`).
    n_malformed : int
        Datagrams from the device that failed to decode (or of a host -> device type).
    n_auth_failed : int
        Datagrams from the device's address whose MAC did not verify (forged, corrupted,
        another key).
    n_out_of_order : int
        Authentic SAMPLEs dropped as duplicate, replayed or older than the last accepted one.
    n_stale : int
        Authentic datagrams of no present exchange (the previous session's SAMPLEs, INFOs
        answering no recent HELLO).
    n_lost : int
        Sequence numbers skipped between accepted SAMPLEs (lost datagrams, device stalls).
    n_sessions : int
        Sessions started (1 after :meth:`open_session`; more after a device restart).
    n_foreign : int
        Datagrams from other addresses than the device (dropped undecoded).
    last_error : str or None
        Why the last datagram was refused.
    last_sample : Sample or None
        Last accepted SAMPLE.
    device_info : Info or None
        The INFO of the present session.

    """

    def __init__(self, device_addr, bind_addr=('0.0.0.0', 0), timeout_s: float = 0.0,
                 rcvbuf_bytes: int = 1 << 20, *, key: Optional[bytes],
                 rehello_s: float = 1.0, nonce: Callable[[int], bytes] = os.urandom):
        for name, value in (('timeout_s', timeout_s), ('rehello_s', rehello_s)):
            value = float(value)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {value!r}')
        self._link = HostSession(key, nonce)
        self._device = resolve_address(device_addr)
        self.timeout_s = float(timeout_s)
        self.rehello_s = float(rehello_s)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if rcvbuf_bytes:
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(rcvbuf_bytes))
            self._sock.bind(bind_addr)
            self._sock.setblocking(False)
        except Exception:
            self._sock.close()
            raise
        self._last_rx: Optional[float] = None       # monotonic time of the last SAMPLE/INFO
        self._last_hello: Optional[float] = None
        self._confirm_flags = 0                     # flags of the COMMAND that confirms a session
        self.n_sent = 0
        self.n_send_failed = 0
        self.n_foreign = 0
        self.last_sample: Optional[Sample] = None

    # ------------------------------------------------------------------ state
    @property
    def address(self) -> tuple:
        """Return the local ``(ip, port)`` the client is bound to."""
        return self._sock.getsockname()[:2]

    @property
    def device_addr(self) -> tuple:
        """Return the device's resolved ``(ip, port)``."""
        return self._device

    @property
    def authenticated(self) -> bool:
        """Return False on an unauthenticated link (the well-known key)."""
        return self._link.authenticated

    @property
    def established(self) -> bool:
        """Return True once a session exists (COMMANDs can be sent)."""
        return self._link.established

    @property
    def sequence(self) -> int:
        """Return the sequence number of the last COMMAND sent (0 before the first)."""
        return self._link.sequence

    @property
    def device_info(self) -> Optional[Info]:
        """Return the INFO of the present session (None before the first)."""
        return self._link.device_info

    @property
    def closed(self) -> bool:
        """Return True once :meth:`close` has been called."""
        return self._sock.fileno() < 0

    def __getattr__(self, name):
        """Forward the session's counters (``n_received``, ``n_auth_failed``, ...)."""
        link = self.__dict__.get('_link')
        if link is not None and (name.startswith('n_') or name == 'last_error'):
            return getattr(link, name)
        raise AttributeError(f'{type(self).__name__!r} object has no attribute {name!r}')

    # ------------------------------------------------------------------ sending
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

        Returns
        -------
        bool
            False if the kernel refused it for lack of buffer space.

        """
        return self._send(bytes(data))

    def send_command(self, V_right_V: float, V_left_V: float, clutch_right: int,
                     clutch_left: int, stamp_ns: int = 0, flags: int = 0) -> int:
        """
        Send one COMMAND of the present session with the next sequence number.

        Parameters
        ----------
        V_right_V, V_left_V : float
            Muscle voltages in V, finite and in ``[0, 8000]``.
        clutch_right, clutch_left : int
            Clutch outputs, 0 or 1 each, not both 1.
        stamp_ns : int, optional
            Stamp of the joint sample the command answers, in ns (default 0).
        flags : int, optional
            Flag bits (:data:`FLAG_CLEAR_FAULTS`, with 0 V and both clutches released only).

        Returns
        -------
        int
            The command's sequence number.  A datagram the kernel refused (full buffer) is
            counted in ``n_send_failed``; the sequence is used up all the same.

        Raises
        ------
        ProtocolError
            Without a session, or if a field is invalid; nothing is sent then.

        """
        seq, data = self._link.command(V_right_V, V_left_V, clutch_right, clutch_left,
                                       stamp_ns, flags)
        self._send(data)
        return seq

    def clear_faults(self, stamp_ns: int = 0) -> int:
        """Send the safe COMMAND with CLEAR_FAULTS (0 V, released); return its sequence."""
        return self.send_command(0.0, 0.0, 0, 0, stamp_ns, FLAG_CLEAR_FAULTS)

    def send_hello(self) -> int:
        """
        Offer the device a new session (its INFO arrives through :meth:`poll`).

        Returns
        -------
        int
            The HELLO's sequence (the number of HELLOs this client has sent).

        """
        self._last_hello = time.monotonic()
        seq, data = self._link.hello()
        self._send(data)
        return seq

    def open_session(self, timeout_s: float, clear_faults: bool = False) -> Info:
        """
        Set up a session: HELLO, the INFO, a safe COMMAND that the device acknowledges.

        Parameters
        ----------
        timeout_s : float
            How long to wait for the INFO, and then for a SAMPLE acknowledging the safe
            COMMAND, in s each.
        clear_faults : bool, optional
            Send the safe COMMAND with CLEAR_FAULTS (the device clears its latched faults
            at 0 V; an e-stop still pressed stays).

        Returns
        -------
        Info
            The device's INFO of the new session.

        Raises
        ------
        LinkError
            No INFO (naming why: silence, or datagrams that failed authentication), or the
            device did not take the session (energised: pinned to another host).

        """
        auth0, sessions0 = self._link.n_auth_failed, self._link.n_sessions
        self._confirm_flags = FLAG_CLEAR_FAULTS if clear_faults else 0
        self.send_hello()
        t_end = time.monotonic() + timeout_s
        while self._link.n_sessions == sessions0:
            left = t_end - time.monotonic()
            if left <= 0.0:
                failed = self._link.n_auth_failed - auth0
                if failed:
                    raise LinkError(f'{failed} datagrams from the device failed authentication '
                                    f'and no INFO answered HELLO within {timeout_s} s: does '
                                    f"the key file hold the device's key?", 'auth')
                raise LinkError(f'no INFO answered HELLO within {timeout_s} s (is it powered '
                                f'and connected?)', 'silent')
            self._poll(min(0.01, left), rehello=False)
        info = self._link.device_info
        received0 = self._link.n_received      # the session's SAMPLEs come once it is taken
        t_end = time.monotonic() + timeout_s
        next_send = time.monotonic() + 0.02
        while self._link.n_received == received0:
            now = time.monotonic()
            if now >= t_end:
                why = ('it is energised, pinned to another host' if info.energised else
                       'another host may be commanding it')
                raise LinkError(f'the device answered HELLO but took no COMMAND of the new '
                                f'session within {timeout_s} s: {why}', 'pinned')
            if now >= next_send:            # a device that is still energised takes a later one
                self._confirm()
                next_send = now + 0.02
            self._poll(min(0.01, max(t_end - now, 0.0)), rehello=False)
        self._confirm_flags = 0
        return info

    def _confirm(self):
        """Send the COMMAND that makes the device take the new session (the safe state)."""
        self.send_command(0.0, 0.0, 0, 0, 0, self._confirm_flags)

    # ------------------------------------------------------------------ receiving
    def poll(self, timeout_s: Optional[float] = None, max_datagrams: int = 100000) -> list:
        """
        Drain the socket: authenticate, check the order and return the new SAMPLEs.

        Also starts a new session when the device has been silent for ``rehello_s``.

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
        return self._poll(self.timeout_s if timeout_s is None else float(timeout_s),
                          max_datagrams=max_datagrams)

    def _poll(self, wait: float, rehello: bool = True, max_datagrams: int = 100000) -> list:
        sock = self._sock
        if wait > 0.0:
            select.select([sock], [], [], wait)
        out = []
        link = self._link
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
            msg = link.receive(data)
            if msg is None:
                continue
            self._last_rx = time.monotonic()
            if isinstance(msg, Info):
                self._confirm()
                continue
            self.last_sample = msg
            out.append(msg)
        if rehello and self.rehello_s > 0.0 and link.established:
            now = time.monotonic()
            quiet = self._last_rx is None or now - self._last_rx > self.rehello_s
            if quiet and (self._last_hello is None or now - self._last_hello > self.rehello_s):
                self.send_hello()
        return out

    def stats(self) -> dict:
        """Return the counters as a dict (for diagnostics)."""
        return {name: getattr(self, name) for name in (
            'n_sent', 'n_send_failed', 'n_received', 'n_malformed', 'n_auth_failed',
            'n_out_of_order', 'n_stale', 'n_lost', 'n_sessions', 'n_foreign')}

    def close(self):
        """Close the socket (idempotent)."""
        self._sock.close()

    def __enter__(self):
        """Return the client itself."""
        return self

    def __exit__(self, exc_type, exc, tb):
        """Close the socket."""
        self.close()


__all__ = ['BridgeClient', 'LinkError', 'ProtocolError', 'resolve_address']
