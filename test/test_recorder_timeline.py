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
One clock per bag (issue 24, finding 10).

On f1df29d the main job's forced bag had a duration of 1.798e18 ns: the messages that came
before the recorder's first ``/clock`` were stamped with the wall clock, and every later one
of the same topic 1 ns after the previous (its sim time was "earlier"); and with sim time the
log time was the clock when the recorder *took* a message (every 5 ms), not when it came.
Now a bag recorded under ``use_sim_time`` is on the sim clock from its first message to its
last, each message at the ``/clock`` reading it came after.
"""

import os
import time

from conftest import spin_for, spin_until
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.bench import workflow
from hasel_ssm_ros.io import bags
from hasel_ssm_ros.nodes import recorder as recorder_module
from hasel_ssm_ros.nodes.common import CONTROL_QOS, joint_state, make_executor
from hasel_ssm_ros.nodes.recorder import Recorder
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
import yaml

PERIODIC = ('/joint_states', '/excitation', '/muscle_request', '/muscle_command',
            '/controller_state')
"""The topics of the forced record that come once per 1 kHz sample."""


def _log_times(bag, topic):
    return np.array([t for t, _ in bags.read_messages(bag, topic)], dtype=np.int64)


def test_a_record_under_sim_time_is_one_timeline_spanning_the_run(tmp_path):
    # the main job's record step (workflow.run_graph: joint_sim the time source, the other
    # nodes on use_sim_time), 4 s of simulated time in the composed layout
    bag = str(tmp_path / 'forced')
    workflow.run_graph([
        {'executable': 'joint_sim', 'parameters': {'seed': workflow.RECORD_SEED}},
        {'executable': 'excitation', 'parameters': {'seed': workflow.RECORD_SEED,
                                                    'duration_s': 20.0}},
        {'executable': 'clutch_scheduler', 'parameters': {'mode': 'open_loop'}},
        {'executable': 'safety_supervisor', 'parameters': dict(workflow.WATCHDOG)},
        {'executable': 'recorder', 'parameters': {'bag': bag, 'mode': 'open_loop'}},
    ], 'composed', 4.0, 81)
    info = yaml.safe_load(open(os.path.join(bag, 'metadata.yaml')))[
        'rosbag2_bagfile_information']
    js = bags.read_joint_states(bag, itf.TOPIC_JOINT_STATES)
    run_ns = int(js.stamp_ns[-1] - js.stamp_ns[0])          # the run, on the sim clock
    duration_ns = info['duration']['nanoseconds']
    start_ns = info['starting_time']['nanoseconds_since_epoch']
    print(f'run {run_ns * 1e-9:.4f} s (stamps), bag duration {duration_ns * 1e-9:.4f} s from '
          f'{start_ns * 1e-9:.4f} s')
    assert 3.9e9 < run_ns < 4.2e9
    assert abs(duration_ns - run_ns) <= 20_000_000           # a few samples
    assert abs(start_ns - int(js.stamp_ns[0])) <= 20_000_000  # it starts with the run
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    for topic in PERIODIC:
        log = _log_times(bag, topic)
        step = np.diff(log)
        tiny = float(np.mean(step < 10_000))
        print(f'{topic}: {len(log)} messages, {log[0] * 1e-9:.4f} .. {log[-1] * 1e-9:.4f} s, '
              f'median step {np.median(step) * 1e-6:.3f} ms, {tiny:.1%} under 10 us, '
              f'largest {step.max() * 1e-6:.1f} ms')
        assert len(log) == counts[topic] > 3500                # ~1 kHz for 4 s
        assert np.all(step > 0)                                  # monotonic per topic
        # spread over the run: it starts and ends with it, no 1 ns runs, no holes
        assert abs(int(log[0]) - int(js.stamp_ns[0])) <= 50_000_000
        assert abs(int(log[-1]) - int(js.stamp_ns[-1])) <= 50_000_000
        assert 0.5e6 <= np.median(step) <= 2e6
        assert tiny < 0.5
        assert step.max() < 500_000_000
    # and on the clock of the stamps: a joint state is logged at the sample it carries
    lag = np.abs(js.recv_ns - js.stamp_ns)
    print(f'|log - stamp| of joint_states: median {np.median(lag) * 1e-6:.3f} ms, 99th '
          f'percentile {np.percentile(lag, 99) * 1e-6:.3f} ms')
    assert np.percentile(lag, 99) <= 50_000_000


def _sim_recorder(ros, bag, topics=(itf.TOPIC_JOINT_STATES,)):
    return Recorder(context=ros, parameter_overrides=[
        Parameter('bag', value=str(bag)), Parameter('use_sim_time', value=True),
        Parameter('controller_state', value=False), Parameter('topics', value=list(topics))])


def test_messages_before_the_first_clock_are_held_and_logged_at_its_first_reading(
        ros, tmp_path):
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    bag = tmp_path / 'bag'
    rec = _sim_recorder(ros, bag)
    bench = Node('bench', context=ros)
    pub = bench.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
    clock = bench.create_publisher(Clock, '/clock', 10)
    ex = make_executor(ros)
    for n in (rec, bench):
        ex.add_node(n)
    assert spin_until(ex, lambda: pub.get_subscription_count() >= 1
                      and clock.get_subscription_count() >= 1)
    for k in range(30):                                  # before any /clock
        pub.publish(joint_state(Time(sec=0, nanosec=k), ['elbow'], [float(k)]))
        time.sleep(0.001)
    spin_for(ex, 1.0)
    assert rec.received['/joint_states'] == 0           # held: no time to log them at yet
    readings = []
    for k in range(30, 60):                              # the clock starts at 2 s, 1 ms steps
        t_ns = 2_000_000_000 + (k - 30) * 1_000_000
        readings.append(t_ns)
        clock.publish(Clock(clock=Time(sec=t_ns // 10 ** 9, nanosec=t_ns % 10 ** 9)))
        time.sleep(0.002)
        pub.publish(joint_state(Time(sec=0, nanosec=k), ['elbow'], [float(k)]))
        time.sleep(0.002)
    assert spin_until(ex, lambda: rec.received['/joint_states'] == 60, timeout_s=10.0)
    ex.remove_node(rec)
    rec.destroy_node()
    log = _log_times(bag, itf.TOPIC_JOINT_STATES)
    print('held:', log[:3], '... after:', log[30:33])
    assert np.all(np.diff(log) > 0)
    # the held ones at the first reading (+1 ns each, to keep the order) ...
    np.testing.assert_array_equal(log[:30], readings[0] + np.arange(30))
    # ... then each at the reading it came after (its clock message 2 ms before it)
    assert np.mean(log[30:] == np.array(readings)) > 0.8
    assert rec.timeline == 'sim'
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['duration']['nanoseconds'] == log[-1] - log[0] < 100_000_000
    ex.remove_node(bench)
    bench.destroy_node()


def test_without_any_clock_a_sim_time_bag_is_wholly_on_the_system_clock(
        ros, tmp_path, monkeypatch):
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import JointState

    monkeypatch.setattr(recorder_module, 'CLOCK_WAIT_S', 0.5)
    bag = tmp_path / 'bag'
    rec = _sim_recorder(ros, bag)
    bench = Node('bench', context=ros)
    pub = bench.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
    ex = make_executor(ros)
    for n in (rec, bench):
        ex.add_node(n)
    assert spin_until(ex, lambda: pub.get_subscription_count() >= 1)
    t0 = time.time_ns()
    for k in range(40):
        pub.publish(joint_state(Time(sec=0, nanosec=k), ['elbow'], [float(k)]))
        time.sleep(0.05)                                # 2 s: past the wait for /clock
        ex.spin_once(timeout_sec=0.0)
    assert spin_until(ex, lambda: rec.received['/joint_states'] == 40, timeout_s=10.0)
    t1 = time.time_ns()
    ex.remove_node(rec)
    rec.destroy_node()
    log = _log_times(bag, itf.TOPIC_JOINT_STATES)
    assert rec.timeline == 'system'
    assert np.all(np.diff(log) > 0) and t0 <= log[0] and log[-1] <= t1
    assert np.median(np.diff(log)) > 30_000_000              # as they came, 50 ms apart
    ex.remove_node(bench)
    bench.destroy_node()


@pytest.mark.parametrize('data, expected', [
    (bytes([0, 1, 0, 0]) + (7).to_bytes(4, 'little', signed=True)
     + (5).to_bytes(4, 'little'), 7_000_000_005),
    (bytes([0, 0, 0, 0]) + (3).to_bytes(4, 'big', signed=True)
     + (9).to_bytes(4, 'big'), 3_000_000_009),
])
def test_a_serialised_clock_reads_as_its_time(data, expected):
    assert recorder_module.parse_clock_cdr(data) == expected
    with pytest.raises(ValueError):
        recorder_module.parse_clock_cdr(data[:8])
