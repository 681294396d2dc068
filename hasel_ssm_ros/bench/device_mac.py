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
What authenticating the device link costs per datagram: encode + decode with the MAC, in us.

The device protocol (``doc/protocol.md``, version 2) seals every datagram with HMAC-SHA256
truncated to 16 bytes; at 1 kHz the host builds one COMMAND and checks one SAMPLE per sample.
Operations (:data:`OPERATIONS`), each timed in this process on its own:

* ``crc32_frame``: the withdrawn version 1 framing of a COMMAND (``struct`` + CRC-32, encode
  and check), for scale;
* ``hmac``: HMAC-SHA256 of a 30-byte body alone (``hmac.digest``);
* ``command_encode``, ``command_decode``, ``command_roundtrip``: a COMMAND built
  (:func:`~hasel_ssm_ros.device.protocol.encode_command`: field checks, pack, MAC), authenticated
  and decoded (:func:`~hasel_ssm_ros.device.protocol.decode`), and both;
* ``sample_encode``, ``sample_decode``, ``sample_roundtrip``: the same for a SAMPLE;
* ``host_period``: the host's share of one period through its session
  (:class:`~hasel_ssm_ros.device.session.HostSession`: build a COMMAND, accept a SAMPLE);
* ``device_period``: the device's share (:class:`~hasel_ssm_ros.device.session.DeviceSession`:
  accept a COMMAND, build a SAMPLE);
* ``forged_command``: a forged COMMAND refused by the device (its MAC checked against the
  session, its offers and the previous session): the price of one datagram of a flood.

Each operation runs ``--repeats`` blocks of ``--calls`` calls; per block the mean, and over
single calls (``time.perf_counter_ns`` around each) the median, 99th percentile and maximum.
The table gives the median and the range of the block means and the single-call percentiles;
the target is ``TARGET_US`` (20 us) for a round trip.  ``--load N`` runs N busy loops
(:func:`~hasel_ssm_ros.bench.common.busy_loops`) during the measurement.  Writes
``OUT/device_mac.json`` (one row per operation, with the machine, the load average and the
commit) and ``OUT/device_mac.png``.  Run: ``python -m hasel_ssm_ros.bench.device_mac --out
results``; ``--quick``: fewer calls.
"""

from __future__ import annotations

import hmac
import os
import platform
import statistics
import struct
import subprocess
import sys
import time
import zlib

from hasel_ssm_ros.bench import common
from hasel_ssm_ros.device import protocol as bp
from hasel_ssm_ros.device.session import DeviceSession, HostSession

TARGET_US = 20.0
"""Target for one datagram's encode + decode with the MAC, in us (issue 24)."""

INFO_FIELDS = {'counts_per_rev': 4096, 'period_us': 1000, 'watchdog_us': 20000,
               'V_max_V': 8000.0, 'dV_max_V': 20.0, 'dV_trip_V': 200.0, 'tau_eng_us': 20000}
"""The INFO fields of the device the sessions are set up with."""

OPERATIONS = ('crc32_frame', 'hmac', 'command_encode', 'command_decode', 'command_roundtrip',
              'sample_encode', 'sample_decode', 'sample_roundtrip', 'host_period',
              'device_period', 'forged_command')
"""The timed operations, in table order (see the module docstring)."""

_V1 = struct.Struct('<2sBBIQffBB')
_CRC = struct.Struct('<I')


def _v1_frame():
    body = _V1.pack(b'HS', 1, 0x01, 7, 10 ** 9, 1000.0, 0.0, 1, 0)
    data = body + _CRC.pack(zlib.crc32(body))
    fields = _V1.unpack_from(data)
    if _CRC.unpack_from(data, _V1.size)[0] != zlib.crc32(data[:_V1.size]):
        raise AssertionError('CRC')
    return fields


def _linked():
    """Return a host and a device session that have shaken hands (``H`` the host's address)."""
    key = os.urandom(32)
    host, device = HostSession(key), DeviceSession(key, INFO_FIELDS)
    _, hello = host.hello()
    _, info = device.receive(hello, 'H', True)
    host.receive(info)
    _, first = host.command(0.0, 0.0, 0, 0)
    device.receive(first, 'H', True)
    return host, device


def workloads() -> dict:
    """Return operation name -> a zero-argument callable doing it once."""
    ks = os.urandom(32)
    body = os.urandom(30)
    counter = [1]

    def command_encode():
        counter[0] += 1
        return bp.encode_command(ks, counter[0], 10 ** 9, 1000.0, 0.0, 1, 0)

    command = command_encode()
    sample = bp.encode_sample(ks, 42, 42000, 7, 10 ** 9, -341, 1000.0, 0.0, 1, 0, 0)

    def sample_encode():
        counter[0] += 1
        return bp.encode_sample(ks, counter[0], 42000, 7, 10 ** 9, -341, 1000.0, 0.0, 1, 0, 0)

    host, device = _linked()
    tick = [10]
    outputs = (1000.0, 0.0, 1, 0)

    def host_period():
        tick[0] += 1
        host.command(1000.0, 0.0, 1, 0, 10 ** 9)
        return host.receive(device.sample(tick[0], tick[0] * 1000, None, -341, outputs, 0))

    host2, device2 = _linked()

    def device_period():
        tick[0] += 1
        _, data = host2.command(1000.0, 0.0, 1, 0, 10 ** 9)
        accepted = device2.receive(data, 'H', False)
        return accepted, device2.sample(tick[0], 0, None, 0, outputs, 0)

    forged = bp.encode_command(os.urandom(32), 10 ** 9, 0, 8000.0, 0.0, 1, 0)
    return {
        'crc32_frame': _v1_frame,
        'hmac': lambda: hmac.digest(ks, body, 'sha256')[:16],
        'command_encode': command_encode,
        'command_decode': lambda: bp.decode(command, ks, (bp.COMMAND,)),
        'command_roundtrip': lambda: bp.decode(command_encode(), ks, (bp.COMMAND,)),
        'sample_encode': sample_encode,
        'sample_decode': lambda: bp.decode(sample, ks, (bp.SAMPLE,)),
        'sample_roundtrip': lambda: bp.decode(sample_encode(), ks, (bp.SAMPLE,)),
        'host_period': host_period,
        'device_period': device_period,
        'forged_command': lambda: device.receive(forged, 'H', True),
    }


def _percentile(sorted_values, q: float) -> float:
    return sorted_values[min(len(sorted_values) - 1, int(q * len(sorted_values)))]


def measure(name: str, fn, calls: int, repeats: int) -> dict:
    """
    Time ``fn`` (operation ``name``): ``repeats`` blocks of ``calls`` calls; return its row.

    Block means come from one ``perf_counter_ns`` pair per block; single-call percentiles from
    a pair around each call (they include about 0.1 us of timer overhead).
    """
    for _ in range(min(calls, 1000)):       # warm-up
        fn()
    means, singles = [], []
    clock = time.perf_counter_ns
    for _ in range(repeats):
        t0 = clock()
        for _ in range(calls):
            fn()
        means.append((clock() - t0) / calls / 1e3)
        for _ in range(calls // 10):
            t0 = clock()
            fn()
            singles.append((clock() - t0) / 1e3)
    singles.sort()
    return {'operation': name, 'calls': calls, 'repeats': repeats,
            'mean_us': statistics.median(means), 'mean_min_us': min(means),
            'mean_max_us': max(means), 'p50_us': _percentile(singles, 0.5),
            'p99_us': _percentile(singles, 0.99), 'max_us': singles[-1]}


def machine() -> dict:
    """Return what the numbers were measured on: CPU, cores, Python, load, commit."""
    cpu = platform.processor() or platform.machine()
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as f:
            cpu = next(ln.split(':', 1)[1].strip() for ln in f if ln.startswith('model name'))
    except (OSError, StopIteration):
        pass
    try:
        commit = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], capture_output=True,
                                text=True, timeout=5, cwd=os.path.dirname(__file__)
                                ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ''
    return {'cpu': cpu, 'cores': os.cpu_count(), 'python': sys.version.split()[0],
            'openssl': __import__('ssl').OPENSSL_VERSION, 'commit': commit or 'unknown'}


def print_table(rows, info: dict) -> None:
    """Print one line per operation (us per call) and the verdict against TARGET_US."""
    print(f'device link MAC cost per datagram, us per call ({info["cpu"]}, {info["cores"]} '
          f'cores, Python {info["python"]}, {info["openssl"]}, commit {info["commit"]}, '
          f'load average {info["loadavg_start"]:.2f} -> {info["loadavg_end"]:.2f}, '
          f'{info["busy_loops"]} busy loops)')
    print(f'{"operation":18s} {"mean":>7s} {"range":>15s} {"p50":>7s} {"p99":>7s} '
          f'{"max":>8s}')
    for r in rows:
        print(f'{r["operation"]:18s} {r["mean_us"]:7.2f} {r["mean_min_us"]:7.2f}-'
              f'{r["mean_max_us"]:<7.2f} {r["p50_us"]:7.2f} {r["p99_us"]:7.2f} '
              f'{r["max_us"]:8.1f}')
    worst = max(r['mean_us'] for r in rows if r['operation'].endswith('roundtrip'))
    print(f'round trip (encode + decode) of one datagram: at most {worst:.2f} us on the mean, '
          f'target {TARGET_US:g} us: {"met" if worst <= TARGET_US else "NOT met"}')


def plot(rows, info: dict, png: str) -> None:
    """Bar chart of the mean per operation, the p99 as a whisker, the target as a line."""
    plt = common.pyplot()
    fig, ax = plt.subplots(figsize=(8.0, 4.2))
    names = [r['operation'] for r in rows]
    means = [r['mean_us'] for r in rows]
    p99 = [max(r['p99_us'] - r['mean_us'], 0.0) for r in rows]
    colors = ['0.6' if n in ('crc32_frame', 'hmac') else 'C0' for n in names]
    ax.barh(names, means, xerr=[[0.0] * len(rows), p99], color=colors, capsize=3)
    ax.axvline(TARGET_US, color='C3', ls='--', label=f'target {TARGET_US:g} us per datagram')
    ax.invert_yaxis()
    ax.set_xlabel('us per call (bar: mean of the blocks; whisker: 99th percentile of calls)')
    ax.set_title(f'device link v2: HMAC-SHA256/128 per datagram ({info["cores"]} cores, '
                 f'load {info["loadavg_start"]:.1f}, {info["busy_loops"]} busy loops)',
                 fontsize=9)
    ax.legend(loc='lower right', fontsize=8)
    common.save_figure(fig, png, 120)


def main(argv=None):
    """Run the benchmark from the command line (``argv``: default ``sys.argv[1:]``)."""
    parser = common.parser(__doc__, None, 'write device_mac.json and device_mac.png into this '
                           'directory', '2000 calls x 5 blocks instead of 20000 x 15')
    parser.add_argument('--calls', type=int, default=None, help='calls per block')
    parser.add_argument('--repeats', type=int, default=None, help='blocks per operation')
    parser.add_argument('--load', type=int, default=0, metavar='N',
                        help='run N busy loops during the measurement (default 0)')
    args = parser.parse_args(argv)
    calls = args.calls if args.calls is not None else (2000 if args.quick else 20000)
    repeats = args.repeats if args.repeats is not None else (5 if args.quick else 15)
    if calls < 10 or repeats < 1 or args.load < 0:
        parser.exit(2, 'device_mac: --calls must be >= 10, --repeats >= 1, --load >= 0\n')
    t0 = time.perf_counter()
    info = {**machine(), 'busy_loops': args.load, 'loadavg_start': os.getloadavg()[0]}
    with common.busy_loops(args.load):
        if args.load:
            time.sleep(1.0)                 # let the loops start
        work = workloads()
        rows = [measure(name, work[name], calls, repeats) for name in OPERATIONS]
    info['loadavg_end'] = os.getloadavg()[0]
    print_table(rows, info)
    if args.out:
        common.write_results(args.out, 'device_mac', {'machine': info, 'target_us': TARGET_US,
                                                      'rows': rows},
                             lambda png: plot(rows, info, png), t0)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
