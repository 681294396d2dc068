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

"""Tests of the ROS 2 graph timing benchmark: a short run of both layouts, and its analysis."""

import json
import os
import struct
import subprocess
import sys

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.bench import common, ros_graph
import pytest


def _cdr(stamp_ns):
    """Return a fake serialised JointState: CDR little-endian header, then the stamp."""
    sec, nanosec = itf.ns_to_stamp(stamp_ns)
    return b'\x00\x01\x00\x00' + struct.pack('<iI', sec, nanosec) + b'\x00' * 16


def test_analysis_of_a_synthetic_log_counts_late_and_missing_cycles():
    t0 = 1_000_000_000_000
    stamps = [t0 + k * 1_000_000 for k in range(100)]          # 1 kHz, 100 ms
    log = {topic: [] for topic in ros_graph.TOPICS}
    for k, s in enumerate(stamps):
        log[itf.TOPIC_JOINT_STATES].append((s + 50_000, _cdr(s)))
        for i, topic in enumerate(ros_graph.HOPS):
            log[topic].append((s + 100_000 * (i + 1), _cdr(s)))
    log[itf.TOPIC_MUSCLE_COMMAND][10] = (stamps[10] + 2_500_000, _cdr(stamps[10]))   # late
    del log[itf.TOPIC_MUSCLE_COMMAND][20]                                             # lost
    stats, e2e = ros_graph.analyse(log, t0, t0 + 99_999_999)
    assert stats['n_cycles'] == 100 and stats['n_missing'] == 1 and e2e.size == 99
    assert abs(stats['rate_hz'] - 1000.0) < 1e-3
    assert stats['period_p50_ms'] == stats['period_max_ms'] == 1.0
    assert abs(stats['e2e_p50_ms'] - 0.4) < 1e-9 and abs(stats['e2e_max_ms'] - 2.5) < 1e-9
    assert stats['late_fraction'] == 0.02
    assert abs(stats['hop_feedforward_p50_ms'] - 0.1) < 1e-9
    assert stats['probe_missed_js'] == 0


def test_quick_run_of_both_layouts_writes_rows_and_figure(tmp_path, capfd, living_children):
    out = tmp_path / 'out'
    assert ros_graph.main(['--duration', '5', '--warmup', '1', '--domain-id', '97',
                           '--out', str(out)]) == 0
    printed = capfd.readouterr().out
    assert 'e2e p50/p99/max ms' in printed and 'target' in printed
    rows = json.loads((out / 'ros_graph.json').read_text())
    assert [r['layout'] for r in rows] == ['composed', 'isolated']
    for r in rows:
        assert {'rate_hz', 'e2e_p50_ms', 'e2e_p99_ms', 'e2e_max_ms', 'late_fraction'} <= set(r)
        assert r['rate_hz'] > 100.0
        assert 0.0 <= r['late_fraction'] <= 1.0
        assert 0.0 < r['e2e_p50_ms'] <= r['e2e_p99_ms'] <= r['e2e_max_ms']
        assert r['period_p50_ms'] <= r['period_p99_ms'] <= r['period_max_ms']
        for topic in ros_graph.HOPS:
            assert 0.0 < r[f'hop_{topic}_p50_ms'] <= r[f'hop_{topic}_p99_ms']
        assert r['cpu_percent']['probe'] >= 0.0 and len(r['cpu_percent']) >= 2
    assert len(rows[1]['cpu_percent']) == 7                  # six node processes + the probe
    assert (out / 'ros_graph.png').stat().st_size > 10_000
    # every node process is gone
    assert not living_children()


def test_a_node_that_dies_stops_the_run_and_every_process(tmp_path, living_children):
    graph = tmp_path / 'bad.yaml'
    graph.write_text('nodes:\n  - executable: joint_sim\n  - executable: pi_feedback\n'
                     '    parameters: {mode: bogus}\n')
    with pytest.raises(RuntimeError, match='pi_feedback exited with status 2'):
        ros_graph.measure_layout('isolated', str(graph), 1.0, 0.0, domain_id=97,
                                 startup_timeout_s=60.0)
    assert not living_children()


def test_load_and_realtime_options_start_the_loops_and_put_every_graph_thread_at_the_priority(
        tmp_path, fresh_domain):
    # a child process: the option makes the bench process itself SCHED_FIFO
    out = tmp_path / 'out'
    proc = subprocess.run([sys.executable, '-m', 'hasel_ssm_ros.bench.ros_graph', '--duration',
                           '2', '--warmup', '0.5', '--layout', 'composed', '--load', '1',
                           '--realtime-priority', '20', '--domain-id', str(fresh_domain),
                           '--out', str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert '1 extra busy loops; graph and probe SCHED_FIFO priority 20' in proc.stdout
    row, = json.loads((out / 'ros_graph.json').read_text())
    assert row['load_busy_loops'] == 1 and row['realtime_priority'] == 20
    assert row['busy_loops_normal_scheduling']     # the load itself is not made real-time
    n_rt, n_all = row['fifo_threads']['graph']
    assert n_all >= 3 and n_rt == n_all, row['fifo_threads']
    assert row['rate_hz'] > 100.0
    assert not _busy_loops()                       # the busy loop is gone with the bench


def _busy_loops():
    loops = []
    for pid in filter(str.isdigit, os.listdir('/proc')):
        try:
            with open(f'/proc/{pid}/cmdline', 'rb') as f:
                if common.BUSY_LOOP_MARK.encode() in f.read():
                    loops.append(int(pid))
        except OSError:
            pass
    return loops
