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

"""The device-link MAC benchmark: every operation does its work, and a short run's files."""

import json

from hasel_ssm_ros.bench import device_mac
from hasel_ssm_ros.device import protocol as bp


def test_every_workload_does_what_its_name_says():
    work = device_mac.workloads()
    assert set(work) == set(device_mac.OPERATIONS)
    assert len(work['command_encode']()) == bp.DATAGRAM_BYTES[bp.COMMAND]
    assert isinstance(work['command_decode'](), bp.Command)
    assert isinstance(work['command_roundtrip'](), bp.Command)
    assert isinstance(work['sample_roundtrip'](), bp.Sample)
    assert isinstance(work['host_period'](), bp.Sample)           # the SAMPLE was accepted
    (cmd, reply), sample = work['device_period']()
    assert isinstance(cmd, bp.Command) and reply is None                # accepted
    assert len(sample) == bp.DATAGRAM_BYTES[bp.SAMPLE]
    assert work['forged_command']() == (None, None)                # refused
    assert len(work['hmac']()) == bp.MAC_BYTES


def test_a_short_run_prints_the_table_and_writes_its_files(tmp_path, capfd):
    out = tmp_path / 'out'
    assert device_mac.main(['--calls', '50', '--repeats', '2', '--out', str(out)]) == 0
    printed = capfd.readouterr().out
    data = json.loads((out / 'device_mac.json').read_text())
    assert [r['operation'] for r in data['rows']] == list(device_mac.OPERATIONS)
    for r in data['rows']:
        assert 0.0 < r['mean_min_us'] <= r['mean_us'] <= r['mean_max_us']
        assert 0.0 < r['p50_us'] <= r['p99_us'] <= r['max_us']
        assert r['calls'] == 50 and r['repeats'] == 2
        assert r['operation'] in printed
    assert data['target_us'] == 20.0 and data['machine']['cores'] >= 1
    assert 'round trip (encode + decode) of one datagram' in printed
    assert (out / 'device_mac.png').stat().st_size > 10_000
