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
The recorder loses nothing at 1 kHz, also under load and a request flood; any loss is counted.

A SIGINT mid-recording leaves a readable bag.  Losses are made on purpose (a recorder frozen
while a shallow publisher bursts, or a recorder queue too short for a burst): the bag's loss
record must then account for every missing message.
"""

import json
import os
import signal
import subprocess
import sys
import time

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.bench import recorder
from hasel_ssm_ros.io.bags import read_joint_states, read_loss_record, read_muscle_commands
import numpy as np
import pytest

# bench_recorder runs the same check for 10 minutes (README); here 20 s, on other domain ids
# than the bench's, so both can run at once.


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_every_message_published_at_1_khz_is_in_the_bag(tmp_path, storage):
    row = recorder.run(str(tmp_path), 20.0, domain_id=94 if storage == 'mcap' else 95,
                       storage=storage)
    assert row['recorder_status'] == 0
    # 20 s from a 1 kHz wall timer: ~20000 on a quiet machine, 13669 at load average 20;
    # what is checked is that every one is in the bag, not the rate
    assert row['published'] > 2000
    assert row['in_bag'] == row['published'] == row['in_metadata']
    assert row['lost'] == 0 and row['duplicates'] == 0 and row['gap_free']
    assert (row['first_seq'], row['last_seq']) == (0, row['published'] - 1)


def test_sigint_mid_recording_leaves_a_bag_that_reads_to_its_last_message(tmp_path):
    row = recorder.run(str(tmp_path), 5.0, interrupt_after_s=3.0, domain_id=96)
    assert row['recorder_status'] == 0                    # a clean exit on SIGINT
    assert 0 < row['in_bag'] < row['published']           # it stopped while messages came
    assert row['in_bag'] == row['in_metadata']            # metadata written, and it agrees
    assert row['gap_free'] and row['first_seq'] == 0      # one run up to the last message


LOSS_TOPICS = (itf.TOPIC_JOINT_STATES, itf.TOPIC_MUSCLE_COMMAND)


def _record_with_losses(tmp_path, domain_id, publisher_depth, queue_depth, script):
    """
    Record LOSS_TOPICS from numbered publishers driven by ``script``; return what happened.

    ``script(publish, recorder_process)`` publishes with ``publish(n, pause_s)`` (n numbered
    messages on each topic, ``pause_s`` apart, 0: back to back).  Returns the bag, the number
    published per topic, the bag's loss record and the recorder's output.
    """
    import rclpy
    from rclpy.node import Node
    from hasel_ssm_interfaces.msg import MuscleCommand
    from sensor_msgs.msg import JointState

    from hasel_ssm_ros.nodes.common import control_qos, joint_state, muscle_command

    bag = str(tmp_path / 'bag')
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    topics = '[' + ','.join(LOSS_TOPICS) + ']'
    rec = subprocess.Popen([sys.executable, '-m', 'hasel_ssm_ros.nodes.recorder', '--ros-args',
                            '-p', f'bag:={bag}', '-p', f'topics:={topics}',
                            '-p', 'controller_state:=false', '-p', f'queue_depth:={queue_depth}'],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node('numbered_publisher', context=context)
    pubs = [node.create_publisher(MuscleCommand if t in itf.MUSCLE_TOPICS else JointState, t,
                                  control_qos(publisher_depth))
            for t in LOSS_TOPICS]
    count = [0]

    def publish(n, pause_s):
        for _ in range(n):
            stamp, k = node.get_clock().now().to_msg(), float(count[0])
            names = ('elbow_right', 'elbow_left')
            msgs = {itf.TOPIC_JOINT_STATES: joint_state(stamp, names, (0.0, 0.0), (k, k),
                                                        (0.0, 0.0)),
                    itf.TOPIC_MUSCLE_COMMAND: muscle_command(stamp, names, (0.0, 0.0, 0, 0),
                                                             (k, k))}
            for topic, pub in zip(LOSS_TOPICS, pubs):
                pub.publish(msgs[topic])
            count[0] += 1
            if pause_s:
                time.sleep(pause_s)

    try:
        t_end = time.monotonic() + 60.0
        while min(p.get_subscription_count() for p in pubs) < 1 and time.monotonic() < t_end:
            time.sleep(0.05)
        assert min(p.get_subscription_count() for p in pubs) == 1, 'the recorder is not up'
        time.sleep(1.0)
        script(publish, rec)
        time.sleep(2.0)                                   # it catches up, then the SIGINT
    finally:
        rec.send_signal(signal.SIGCONT)
        rec.send_signal(signal.SIGINT)
        out, _ = rec.communicate(timeout=60.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert rec.returncode == 0, out
    return bag, count[0], read_loss_record(bag), out


def _numbers(bag, topic):
    read = read_muscle_commands if topic in itf.MUSCLE_TOPICS else read_joint_states
    return np.rint(read(bag, topic).velocity[:, 0]).astype(np.int64)


def test_a_recorder_frozen_while_a_shallow_publisher_bursts_counts_what_it_lost(tmp_path):
    # a publisher that keeps 10 samples (rclpy's default depth) sends 2 s at 1 kHz while the
    # recorder process is stopped: the writer drops what it cannot hold and tells the reader
    # (GAP): message-lost events and sequence gaps, and every loss is in the record
    # (the first sample must arrive: nothing before the first one received can be counted)
    def script(publish, rec):
        publish(20, 0.02)
        publish(180, 0.001)
        rec.send_signal(signal.SIGSTOP)
        publish(2000, 0.001)
        rec.send_signal(signal.SIGCONT)
        publish(200, 0.001)

    bag, published, record, out = _record_with_losses(tmp_path, 98, 10, 10000, script)
    for topic in LOSS_TOPICS:
        rec = record['/' + topic]
        seq = _numbers(bag, topic)
        assert rec['lost'] > 100, rec                          # the stop did lose samples
        assert len(seq) + rec['lost'] == published == 2400      # and every one is counted
        assert rec['received'] == len(seq) and rec['exact']
        assert rec['message_lost'] > 0 and rec['sequence_gaps'] == rec['lost']
        assert seq[0] == 0 and seq[-1] == published - 1 and np.all(np.diff(seq) > 0)
        assert f'LOST {rec["lost"]} samples of /{topic}' in out
    assert 'lost so far' in out                                 # warned as it happened


def test_a_storm_of_lost_samples_neither_holds_the_recorder_nor_hides_from_its_count(tmp_path):
    # a frozen recorder misses a back-to-back burst of a keep-last-10 publisher (20000
    # samples per topic): every loss is counted, and after SIGCONT the SIGINT closes the bag
    # (a full-suite run under load once saw a recorder deaf to SIGINT for over 300 s inside
    # the EventsExecutor's dispatch of its event waitables; this does not reproduce that,
    # with the old dispatch or with the polling that replaced it)
    def script(publish, rec):
        publish(20, 0.02)
        rec.send_signal(signal.SIGSTOP)
        publish(20000, 0)
        rec.send_signal(signal.SIGCONT)
        publish(20, 0.001)

    t0 = time.monotonic()
    bag, published, record, out = _record_with_losses(tmp_path, 98, 10, 10000, script)
    print(f'published {published} per topic, closed {time.monotonic() - t0:.1f} s after the '
          'start; lost ' + ', '.join(f'{t}: {r["lost"]}' for t, r in record.items()))
    for topic in LOSS_TOPICS:
        rec = record['/' + topic]
        assert rec['lost'] > 1000, rec
        assert len(_numbers(bag, topic)) + rec['lost'] == published


def test_a_recorder_queue_too_short_for_a_burst_counts_what_its_own_queue_dropped(tmp_path):
    # a deep publisher (the package's 1000) but a recorder queue of 5: bursts of 300 back to
    # back overflow the reader's own queue before the recorder takes them; the middleware
    # reports none of that (the writer got every acknowledgement), the sequence gaps do
    # (the first sample must arrive: nothing before the first one received can be counted)
    def script(publish, rec):
        publish(20, 0.02)
        for _ in range(5):
            publish(300, 0.0)
            time.sleep(0.1)

    bag, published, record, out = _record_with_losses(tmp_path, 98, 1000, 5, script)
    for topic in LOSS_TOPICS:
        rec = record['/' + topic]
        seq = _numbers(bag, topic)
        assert rec['lost'] > 100, rec
        assert seq[0] == 0 and len(seq) + rec['lost'] == published == 1520
        assert rec['sequence_gaps'] == rec['lost'] >= rec['message_lost']
        assert f'LOST {rec["lost"]} samples of /{topic}' in out


def test_two_publishers_on_a_topic_without_loss_count_none_and_say_it_is_an_estimate(tmp_path):
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from hasel_ssm_ros.nodes.common import CONTROL_PUBLISHER_QOS, joint_state

    def script(publish, rec):
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=98)
        node = Node('second_publisher', context=context)
        pub = node.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_PUBLISHER_QOS)
        t_end = time.monotonic() + 30.0
        while pub.get_subscription_count() < 1 and time.monotonic() < t_end:
            time.sleep(0.05)
        time.sleep(0.5)
        for k in range(600):                              # interleaved with the first one
            publish(1, 0.0)
            pub.publish(joint_state(node.get_clock().now().to_msg(),
                                    ['elbow_right', 'elbow_left'], (0.0, 0.0), (-1.0 - k,) * 2,
                                    (0.0, 0.0)))
            time.sleep(0.001)
        node.destroy_node()
        rclpy.try_shutdown(context=context)

    bag, published, record, out = _record_with_losses(tmp_path, 98, 1000, 10000, script)
    rec = record['/' + itf.TOPIC_JOINT_STATES]
    assert rec['lost'] == 0 and rec['received'] == 1200 == len(_numbers(bag, 'joint_states'))
    assert rec['publishers_max'] == 2 and not rec['exact']
    assert record['/' + itf.TOPIC_MUSCLE_COMMAND]['exact']
    assert 'no sample lost on 2 topics' in out


def test_under_two_busy_loops_and_a_request_flood_the_recorder_loses_nothing(tmp_path, capfd):
    # bench_recorder's loaded run: every control-path topic at 1 kHz (the package's
    # publisher QoS), two busy loops on the two cores, a rogue muscle_request publisher at
    # 10 per ms in 0.5 s bursts; it prints the table and writes the JSON and the PNG
    out = tmp_path / 'out'
    status = recorder.main(['--load', '2', '--flood', '--duration', '15', '--flood-every',
                            '3', '--domain-id', '92', '--out', str(out)])
    printed = capfd.readouterr().out
    assert 'published   in bag  metadata  counted lost  missing  gap-free' in printed
    row = json.loads((out / 'recorder.json').read_text())[0]
    assert (out / 'recorder.png').stat().st_size > 10_000
    assert row['load'] == 2 and row['flood'] and row['recorder_status'] == 0
    assert len(row['flood_bursts']) == 5          # the traffic: > 2000 per topic, below
    topics = {r['topic']: r for r in row['topics']}
    flooded = topics.pop('muscle_request')
    states = topics.pop('controller_state')
    for r in topics.values():                 # one publisher each, the package's QoS
        assert r['counted_lost'] == 0 and r['missing'] == 0 and r['gap_free'], r
        assert r['in_bag'] == r['in_metadata'] == r['published'] > 2000 and r['exact']
    # the package's own muscle_request samples all there; the rogue's (keep last 10, and no
    # claim made for it) may be lost, but not silently
    assert flooded['gap_free'] and flooded['rogue_published'] > 1000 and not flooded['exact']
    rogue_missing = flooded['rogue_published'] - flooded['rogue_in_bag']
    assert (rogue_missing == 0) == (flooded['counted_lost'] == 0), flooded
    assert states['in_bag'] == topics['muscle_command']['in_bag']    # one per command
    assert status == 0
    assert not [p for p in os.listdir('/proc') if p.isdigit() and _is_our_child(int(p))]


def _is_our_child(pid):
    try:
        with open(f'/proc/{pid}/stat') as f:
            return int(f.read().rsplit(')', 1)[1].split()[1]) == os.getpid()
    except (OSError, ValueError, IndexError):
        return False
