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
import marshal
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


def test_each_joint_is_analysed_under_its_namespace_and_a_row_shows_the_worst_joint():
    t0 = 1_000_000_000_000
    stamps = [t0 + k * 1_000_000 for k in range(100)]
    log = {}
    for joint, e2e_us in (('joint1', 400), ('joint2', 1500)):      # joint2 late throughout
        for topic in ros_graph.TOPICS:
            log[f'/{joint}/{topic}'] = []
        for s in stamps:
            log[f'/{joint}/{itf.TOPIC_JOINT_STATES}'].append((s + 50_000, _cdr(s)))
            for i, topic in enumerate(ros_graph.HOPS):
                log[f'/{joint}/{topic}'].append((s + e2e_us * 1000 * (i + 1) // 4, _cdr(s)))
    del log[f'/joint1/{itf.TOPIC_MUSCLE_COMMAND}'][5:15]                  # joint1 loses 10
    one = {j: ros_graph.analyse(log, t0, t0 + 99_999_999, joint=j)[0]
           for j in ('joint1', 'joint2')}
    assert one['joint1']['n_missing'] == 10 and abs(one['joint1']['e2e_p50_ms'] - 0.4) < 1e-9
    assert one['joint2']['n_missing'] == 0 and one['joint2']['late_fraction'] == 1.0
    with pytest.raises(KeyError):
        ros_graph.analyse(log, t0, t0 + 99_999_999)                     # no joint '' here
    worst = ros_graph.worst_joint(one)
    assert worst['n_missing'] == 10 and worst['n_cycles'] == 200
    assert worst['late_fraction'] == 1.0 and abs(worst['e2e_p99_ms'] - 1.5) < 1e-9
    assert worst['rate_hz'] == min(one['joint1']['rate_hz'], one['joint2']['rate_hz'])
    assert ros_graph.worst_joint({'': one['joint1']}) == one['joint1']
    # a saturated graph: the same CPU at half the rate is twice the cost of a joint at 1 kHz
    assert ros_graph.cpu_at_1khz(100.0, 2, [500.0, 500.0]) == 100.0
    assert ros_graph.cpu_at_1khz(100.0, 1, []) is None
    assert ros_graph.joint_names(1) == [''] and ros_graph.joint_names(3) == [
        'joint1', 'joint2', 'joint3']
    with pytest.raises(ValueError, match='>= 1'):
        ros_graph.joint_names(0)


def test_the_cycle_counter_counts_each_joints_cycles_and_answers_since_t0():
    t0 = 1_000_000_000_000
    log = {f'/{j}/{topic}': [] for j in ('joint1', 'joint2') for topic in ros_graph.TOPICS}
    js1, cmd1, js2, cmd2 = (log[f'/{j}/{topic}'] for j in ('joint1', 'joint2')
                            for topic in (itf.TOPIC_JOINT_STATES, itf.TOPIC_MUSCLE_COMMAND))
    js1.append((t0, _cdr(t0 - 1_000_000)))                # before the window: not a cycle
    cmd1.append((t0, _cdr(t0 - 1_000_000)))
    counter = ros_graph.CycleCounter(log, ['joint1', 'joint2'], t0)
    assert counter.counts() == [(0, 0), (0, 0)] and not counter.reached(0)
    for k in range(5):
        js1.append((t0 + k, _cdr(t0 + k * 1_000_000)))
        js2.append((t0 + k, _cdr(t0 + k * 1_000_000)))
    js2.append((t0 + 5, _cdr(t0 + 4 * 1_000_000)))        # a repeated sample: one cycle
    cmd1.extend((t0 + 9, _cdr(t0 + k * 1_000_000)) for k in (0, 1, 1, 2))   # a repeat
    assert counter.counts() == [(5, 3), (5, 0)]            # joint2: no command yet
    assert not counter.reached(5)
    cmd2.extend((t0 + 9, _cdr(t0 + k * 1_000_000)) for k in (4, 3, 7))      # 7: no cycle yet
    assert counter.counts() == [(5, 3), (5, 2)] and counter.reached(5)
    assert not counter.reached(6)
    js2.append((t0 + 9, _cdr(t0 + 7_000_000)))            # the cycle after its answer
    cmd1.append((t0 + 9, _cdr(t0 + 4_000_000)))
    assert counter.counts() == [(5, 4), (6, 3)]
    assert ros_graph.CycleCounter(log, ['joint1', 'joint2'], t0).counts() == \
        [(5, 4), (6, 3)]                                   # incremental = from scratch


PROFILE_CYCLES = 600
"""Cycles the profiled window holds (f1df29d asserted > 500 ticks of a 2 s window: 184 once,
under load 23)."""
MIN_CYCLES = 100
"""Cycles (one answered at least) each joint's window is kept open for: a loaded machine ran
the isolated 2-joint graph at 11-17 Hz, 34-52 cycles in the 3 s window that f1df29d asserted
> 100 of, and at load 37 answered 27-48 of 13000 cycles in 300 s."""


def test_two_joints_in_both_layouts_each_measured_with_cpu_per_joint(
        tmp_path, capfd, living_children, fresh_domain):
    # the window is kept open until each joint has MIN_CYCLES cycles, one answered at least
    # (at most ros_graph.MIN_CYCLES_TIMEOUT_S more), so the assertions are on what was
    # measured, not on how fast the machine ran the graph
    out = tmp_path / 'out'
    assert ros_graph.main(['--duration', '3', '--warmup', '0.5', '--joints', '2',
                           '--layout', 'composed', '--layout', 'isolated',
                           '--min-cycles', str(MIN_CYCLES), '--startup-timeout', '300',
                           '--domain-id', str(fresh_domain), '--out', str(out)]) == 0
    printed = capfd.readouterr().out
    rows = json.loads((out / 'ros_graph.json').read_text())
    assert [(r['layout'], r['n_joints']) for r in rows] == [('composed', 2), ('isolated', 2)]
    for r in rows:
        assert r['min_cycles'] == MIN_CYCLES and r['min_cycles_reached'], (
            r['layout'], r['window_s'], r['loadavg_1min_end'],
            {j: (st['n_cycles'], st['n_missing']) for j, st in r['joints'].items()})
        assert r['window_s'] >= 3.0
        assert f'{r["layout"]} x2: window {r["window_s"]:.2f} s, kept open' in printed
        assert set(r['joints']) == {'joint1', 'joint2'}
        for joint, st in r['joints'].items():
            assert st['n_cycles'] >= MIN_CYCLES and st['n_missing'] < st['n_cycles'], st
            assert st['e2e_p50_ms'] > 0.0, (joint, st)
            assert st['rate_hz'] == st['n_cycles'] / st['window_s']
            assert f'  {joint}' in printed
        assert r['rate_hz'] == min(st['rate_hz'] for st in r['joints'].values())
        assert r['cpu_per_joint_percent'] > 0.0
        mean_rate = sum(st['rate_hz'] for st in r['joints'].values()) / 2
        assert abs(r['cpu_per_joint_at_1khz_percent']
                   - r['cpu_per_joint_percent'] * 1000.0 / mean_rate) < 1e-6
    assert len(rows[1]['cpu_percent']) == 13                # 2 x 6 node processes + the probe
    assert {'joint1/feedforward', 'joint2/safety_supervisor'} <= set(rows[1]['cpu_percent'])
    assert (out / 'ros_graph.png').stat().st_size > 10_000
    assert not living_children()


def test_quick_run_of_every_layout_writes_rows_and_figure(tmp_path, capfd, living_children):
    out = tmp_path / 'out'
    assert ros_graph.main(['--duration', '5', '--warmup', '1', '--domain-id', '97',
                           '--min-cycles', str(MIN_CYCLES), '--startup-timeout', '300',
                           '--out', str(out)]) == 0
    printed = capfd.readouterr().out
    assert 'e2e p50/p99/max ms' in printed and 'target' in printed
    rows = json.loads((out / 'ros_graph.json').read_text())
    assert [r['layout'] for r in rows] == ['composed', 'isolated', 'fused']
    for r in rows:
        assert {'rate_hz', 'e2e_p50_ms', 'e2e_p99_ms', 'e2e_max_ms', 'late_fraction'} <= set(r)
        assert r['min_cycles_reached'] and r['n_cycles'] >= MIN_CYCLES, r    # measured
        assert r['rate_hz'] == r['n_cycles'] / r['window_s']
        assert 0.0 <= r['late_fraction'] <= 1.0
        assert 0.0 < r['e2e_p50_ms'] <= r['e2e_p99_ms'] <= r['e2e_max_ms']
        assert r['period_p50_ms'] <= r['period_p99_ms'] <= r['period_max_ms']
        for topic in ros_graph.HOPS:      # the fused probe hears the ends alone
            if r['layout'] == 'fused' and topic != itf.TOPIC_MUSCLE_COMMAND:
                assert r[f'hop_{topic}_p50_ms'] is None
            else:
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
                           '--min-cycles', str(MIN_CYCLES), '--startup-timeout', '300',
                           '--out', str(out)], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    assert '1 extra busy loops; graph and probe SCHED_FIFO priority 20' in proc.stdout
    row, = json.loads((out / 'ros_graph.json').read_text())
    assert row['load_busy_loops'] == 1 and row['realtime_priority'] == 20
    assert row['busy_loops_normal_scheduling']     # the load itself is not made real-time
    n_rt, n_all = row['fifo_threads']['graph']
    assert n_all >= 3 and n_rt == n_all, row['fifo_threads']
    assert row['min_cycles_reached'] and row['n_cycles'] >= MIN_CYCLES, row     # measured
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


def test_profile_tells_where_the_composed_graphs_time_goes_per_sample(tmp_path, capfd,
                                                                      fresh_domain):
    out = tmp_path / 'out'
    assert ros_graph.main(['--duration', '2', '--warmup', '0.5', '--layout', 'composed',
                           '--min-cycles', str(PROFILE_CYCLES), '--startup-timeout', '300',
                           '--profile', '--domain-id', str(fresh_domain), '--out',
                           str(out)]) == 0
    printed = capfd.readouterr().out
    assert 'where the composed graph spends its CPU' in printed
    row, = json.loads((out / 'ros_graph.json').read_text())
    prof = row['profile']
    assert row['min_cycles_reached'], row['window_s']
    # joint_sim ticks, startup included: at least the window's cycles (each tick is one
    # joint_states sample the probe saw), however fast a loaded machine ran them
    assert prof['samples'] >= row['n_cycles'] >= PROFILE_CYCLES
    assert abs(sum(prof['percent'].values()) - 100.0) < 1e-6
    assert prof['us_per_sample']['the package (hasel_ssm_ros: nodes, core, decoders)'] > 0.0
    # each sample publishes its joint_states at least; how many more publishes a sample
    # costs depends on the machine (a healthy graph: 6, the chain below; a loaded one adds
    # the supervisor's timed safe-state repeats: 6.7 and 8.0 under three busy loops), so
    # the exact count is checked on a synthetic profile below
    assert prof['calls_per_sample']['publish()'] >= 1.0, prof['calls_per_sample']
    assert (out / 'ros_graph_profile_1joints.pstats').stat().st_size > 1000


def test_the_profile_breakdown_counts_calls_per_joint_sample(tmp_path):
    # a pstats file as cProfile writes it (marshal of {(file, line, function): (primitive
    # calls, calls, self time, cumulative time, callers)}): 400 ticks of each of 2 joints,
    # each sample with the chain's six publishes (joint_states, reference, feedforward,
    # feedback, muscle_request, muscle_command), a Header and two Times
    ticks = 800
    stats = {
        ('/pkg/hasel_ssm_ros/nodes/joint_sim.py', 10, 'tick'): (ticks, ticks, 0.2, 1.0, {}),
        ('/venv/rclpy/publisher.py', 60, 'publish'): (6 * ticks, 6 * ticks, 0.3, 0.5, {}),
        ('/venv/std_msgs/msg/_header.py', 5, '__init__'): (ticks, ticks, 0.1, 0.1, {}),
        ('/venv/builtin_interfaces/msg/_time.py', 5, '__init__'): (2 * ticks, 2 * ticks,
                                                                   0.1, 0.1, {}),
        ('/venv/numpy/core/fromnumeric.py', 3, 'clip'): (10, 10, 0.1, 0.1, {}),
        ('~', 0, '<built-in method time.sleep>'): (5, 5, 0.2, 0.2, {}),
    }
    path = tmp_path / 'p.pstats'
    path.write_bytes(marshal.dumps(stats))
    prof = ros_graph.profile_breakdown(str(path), n_joints=2)
    assert prof['samples'] == ticks and prof['samples_per_joint'] == ticks / 2
    assert prof['calls_per_sample'] == {'Header()': 1.0, 'Time()': 2.0, 'publish()': 6.0}
    assert abs(prof['profiled_s'] - 1.0) < 1e-12
    us = prof['us_per_sample']
    assert abs(us['the package (hasel_ssm_ros: nodes, core, decoders)'] - 0.2e6 / ticks) < 1e-9
    assert abs(us['publish (serialise, DDS write)'] - 0.3e6 / ticks) < 1e-9
    assert abs(us['message objects (constructors, field setters)'] - 0.2e6 / ticks) < 1e-9
    assert abs(us['numpy'] - 0.1e6 / ticks) < 1e-9
    assert abs(us['other (Python, stdlib)'] - 0.2e6 / ticks) < 1e-9
    assert abs(sum(prof['percent'].values()) - 100.0) < 1e-9


def test_bringup_profiles_the_composed_and_fused_layouts_only(tmp_path):
    graph = tmp_path / 'g.yaml'
    graph.write_text('layout: isolated\nnodes:\n  - executable: joint_sim\n')
    proc = subprocess.run([sys.executable, '-m', 'hasel_ssm_ros.bringup', str(graph),
                           '--profile', str(tmp_path / 'p.pstats')], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    assert 'bringup: --profile profiles the composed or fused layout only' in proc.stderr
    assert not (tmp_path / 'p.pstats').exists()
