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

"""The device link's key file (``device.keys``): format, refusals, never the key in a message."""

import os
import subprocess

from hasel_ssm_ros.device.keys import KeyFileError, load_key, write_key_file
import pytest

KEY = bytes(range(0x40, 0x60))


def _file(tmp_path, text, mode=0o600, name='device.key'):
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode('ascii'))
    os.chmod(path, mode)
    return path


def _refused(path, *problems):
    with pytest.raises(KeyFileError) as info:
        load_key(path)
    message = str(info.value)
    assert str(path) in message and '\n' not in message
    for problem in problems:
        assert problem in message, message
    assert KEY.hex() not in message and KEY.hex()[:16] not in message
    return message


@pytest.mark.parametrize('mode', [0o600, 0o400, 0o700])
def test_a_key_file_of_its_owner_only_is_read(tmp_path, mode):
    path = _file(tmp_path, f'  {KEY.hex()}\n', mode)
    assert load_key(path) == KEY
    assert load_key(str(path)) == KEY
    long_key = os.urandom(64)
    assert load_key(_file(tmp_path, long_key.hex().upper(), name='long.key')) == long_key


@pytest.mark.parametrize('mode', [0o644, 0o640, 0o604, 0o660, 0o602, 0o620, 0o666])
def test_a_key_file_group_or_others_may_read_or_write_is_refused_naming_its_mode(tmp_path, mode):
    path = _file(tmp_path, KEY.hex(), mode)
    _refused(path, f'has mode {mode:04o}', 'group or others may read or write it',
             f'chmod 600 {path}')


def test_missing_short_non_hex_zero_and_oversized_files_are_refused(tmp_path):
    _refused(tmp_path / 'missing.key', 'does not exist')
    _refused(_file(tmp_path, KEY[:31].hex(), name='short.key'), 'holds a 31-byte key',
             'at least 32 bytes (64 hex digits)')
    _refused(_file(tmp_path, KEY.hex() + 'x', name='nothex.key'), 'does not hold hexadecimal')
    _refused(_file(tmp_path, KEY.hex()[:-1], name='odd.key'), 'does not hold hexadecimal')
    _refused(_file(tmp_path, b'\xff' * 64, name='binary.key'), 'does not hold hexadecimal')
    _refused(_file(tmp_path, '00' * 32, name='zero.key'), 'the all-zero key')
    _refused(_file(tmp_path, 'a' * 5000, name='huge.key'), 'not a key file')
    os.mkdir(tmp_path / 'dir.key', 0o700)
    _refused(tmp_path / 'dir.key', 'is not a regular file')


def test_write_key_file_makes_a_0600_file_and_never_overwrites_one(tmp_path):
    path = tmp_path / 'new.key'
    key = write_key_file(path)
    assert len(key) == 32 and load_key(path) == key
    assert os.stat(path).st_mode & 0o777 == 0o600
    with pytest.raises(FileExistsError):
        write_key_file(path, KEY)
    assert load_key(path) == key


def test_the_documented_shell_command_makes_a_usable_key_file(tmp_path):
    path = tmp_path / 'sh.key'
    # doc/protocol.md#keys: (umask 077 && openssl rand -hex 32 > FILE); here with od when the
    # machine has no openssl, the same 32 random bytes as hex text
    cmd = (f'(umask 077 && (openssl rand -hex 32 2>/dev/null || head -c 32 /dev/urandom | '
           f"od -An -tx1 | tr -d ' \\n') > {path})")
    subprocess.run(['sh', '-c', cmd], check=True)
    assert len(load_key(path)) == 32
    assert os.stat(path).st_mode & 0o077 == 0
