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
The device link's long-term key ``K`` in a file (``hardware_bridge``'s ``device_key_file``).

Format: the key's bytes as hexadecimal text, at least 64 hex digits (32 bytes, 256 bits),
on one line; surrounding white space is ignored.  The file must be readable and writable by
its owner only (``mode & 0o077 == 0``, e.g. 0600 or 0400).  Make one with

    (umask 077 && openssl rand -hex 32 > ~/.config/hasel/device.key)

and put the same key into the device's firmware.  :func:`load_key` refuses a file that
others may read or write, a short or non-hex key and the well-known unauthenticated key,
naming the file (and its mode); no message ever contains the key.
"""

from __future__ import annotations

import binascii
import os
import stat

from hasel_ssm_ros.device.protocol import KEY_MIN_BYTES

KEY_FILE_MAX_BYTES = 4096
"""A key file longer than this is refused unread (it is not a key file)."""


class KeyFileError(ValueError):
    """A key file cannot be used; the one-line message names the file, never the key."""


def load_key(path) -> bytes:
    """
    Read the long-term key from ``path`` (format in the module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        The key file.

    Returns
    -------
    bytes
        The key (at least :data:`~hasel_ssm_ros.device.protocol.KEY_MIN_BYTES` bytes).

    Raises
    ------
    KeyFileError
        Missing or unreadable, not a regular file, readable or writable by group or others,
        too long, not hex, shorter than 32 bytes, or the all-zero unauthenticated key.

    """
    path = os.fspath(path)
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        raise KeyFileError(f'device key file {path} does not exist') from None
    except OSError as exc:
        raise KeyFileError(f'device key file {path} cannot be opened: {exc.strerror}') from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise KeyFileError(f'device key file {path} is not a regular file')
        mode = stat.S_IMODE(st.st_mode)
        if mode & 0o077:
            raise KeyFileError(f'device key file {path} has mode {mode:04o}: group or others '
                               f'may read or write it (chmod 600 {path})')
        if st.st_size > KEY_FILE_MAX_BYTES:
            raise KeyFileError(f'device key file {path} has {st.st_size} bytes: not a key file '
                               f'(64 or more hex digits)')
        raw = os.read(fd, KEY_FILE_MAX_BYTES + 1)
    finally:
        os.close(fd)
    try:
        text = raw.decode('ascii').strip()
        key = binascii.unhexlify(text)
    except (UnicodeDecodeError, binascii.Error, ValueError):
        raise KeyFileError(f'device key file {path} does not hold hexadecimal text (one line '
                           f'of 64 or more hex digits)') from None
    if len(key) < KEY_MIN_BYTES:
        raise KeyFileError(f'device key file {path} holds a {len(key)}-byte key, at least '
                           f'{KEY_MIN_BYTES} bytes ({2 * KEY_MIN_BYTES} hex digits) are needed')
    if not any(key):
        raise KeyFileError(f'device key file {path} holds the all-zero key of an '
                           f'unauthenticated link: make a random one')
    return key


def write_key_file(path, key: bytes = None) -> bytes:
    """
    Write a key file readable by its owner only (mode 0600) and return the key.

    Parameters
    ----------
    path : str or os.PathLike
        The file to create (it must not exist).
    key : bytes, optional
        The key; default 32 random bytes (``os.urandom``).

    Raises
    ------
    FileExistsError
        If ``path`` exists (a key is never overwritten).

    """
    key = os.urandom(KEY_MIN_BYTES) if key is None else bytes(key)
    fd = os.open(os.fspath(path), os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.fchmod(fd, 0o600)
        os.write(fd, key.hex().encode('ascii') + b'\n')
    finally:
        os.close(fd)
    return key
