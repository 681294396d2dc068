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
A full disk never loses a bag (issue 24, finding 9), on a real 1 MiB tmpfs.

On f1df29d the recorder lost the bag: mcap, a traceback and no ``metadata.yaml`` (the
package's reader refused the bag); sqlite3, ``metadata.yaml`` counted what the database did
not hold (its one transaction was rolled back); inside a composed graph the error ended the
graph.  Now: the bag holds every message up to the failed commit, its metadata counts what
the file holds, the loss record says what was not written from when, the recorder process
exits with status 3 and one line, and a graph runs on.
"""

import os
import signal
import sqlite3
import struct
import subprocess
import sys
import time

from hasel_ssm_ros import bringup, interfaces as itf
from hasel_ssm_ros.bench import workflow
from hasel_ssm_ros.io import bags
from hasel_ssm_ros.io.bags import BagWriteError, BagWriter, JOINT_STATE_TYPE
import numpy as np
import pytest
import yaml

STORAGES = ('mcap', 'sqlite3')


@pytest.fixture
def full_disk(tmp_path):
    """Yield a folder on a fresh 1 MiB tmpfs (mounted for the test, unmounted after it)."""
    where = tmp_path / 'disk'
    where.mkdir()
    proc = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=1M', 'tmpfs', str(where)],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.skip('a 1 MiB tmpfs cannot be mounted here (needs root or CAP_SYS_ADMIN): '
                    f'{proc.stderr.strip() or proc.returncode}')
    try:
        yield where
    finally:
        subprocess.run(['umount', '-l', str(where)], capture_output=True)


def _metadata(bag):
    info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    return info, {t['topic_metadata']['name']: t['message_count']
                  for t in info['topics_with_message_count']}


def _storage_is_whole(bag, storage, counts):
    """Check the storage file as rosbag2's readers need it, beyond what rosbags checks."""
    if storage == 'mcap':
        data = next(bag.glob('*.mcap')).read_bytes()
        assert data[:8] == data[-8:] == b'\x89MCAP0\r\n'
        footer = data[-8 - 29:-8]                  # opcode, length, summary start/offset, crc
        assert footer[0] == 0x02
        summary_start = struct.unpack_from('<Q', footer, 9)[0]
        assert 0 < summary_start < len(data)        # a summary: indexed, not a scan
        return
    db = next(bag.glob('*.db3'))
    conn = sqlite3.connect(f'file:{db}?mode=ro', uri=True)
    try:
        assert conn.execute('PRAGMA integrity_check').fetchone() == ('ok',)
        rows = dict(conn.execute('SELECT topics.name, COUNT(messages.id) FROM topics LEFT '
                                 'JOIN messages ON messages.topic_id = topics.id GROUP BY '
                                 'topics.name'))
        assert rows == counts
        stored = conn.execute('SELECT metadata FROM metadata').fetchall()
        assert len(stored) == 1                      # rosbag2 reads the last row
        inner = yaml.safe_load(stored[0][0])
        assert {t['topic_metadata']['name']: t['message_count']
                for t in inner['topics_with_message_count']} == counts
    finally:
        conn.close()


# ---------------------------------------------------------------------------- BagWriter
@pytest.mark.parametrize('storage', STORAGES)
def test_a_bag_writer_on_a_full_disk_finishes_the_bag_with_every_commit_before_it(
        full_disk, storage):
    path = full_disk / 'bag'
    bag = BagWriter(path, storage)
    bag.__enter__()
    bag.add_topic('/joint_states', JOINT_STATE_TYPE)
    bag.add_topic('/other', JOINT_STATE_TYPE)
    sent = {'/joint_states': [], '/other': []}
    with pytest.raises(BagWriteError) as exc:
        for k in range(10 ** 6):
            t = 10 ** 9 + k * 10 ** 6
            topic = '/other' if k % 3 == 0 else '/joint_states'
            sent[topic].append(t)
            bag.write(topic, t, bags.joint_state(t, ['elbow'], [float(k)]))
    text = str(exc.value)
    assert '\n' not in text and ('No space left' in text or 'disk is full' in text), text
    assert bag.failure is not None and 'not written' in text
    # writing has stopped: a later write is refused and counted too
    t_late = 10 ** 12
    with pytest.raises(BagWriteError, match='writing stopped'):
        bag.write('/other', t_late, bags.joint_state(t_late, ['elbow'], [0.0]))
    sent['/other'].append(t_late)
    held = bag.counts
    unwritten = bag.unwritten
    bag.set_custom_data('note', 'x' * 500)           # within the room held for it
    bag.close()
    assert not (path / 'metadata.yaml.reserved').exists()
    info, counts = _metadata(path)
    assert counts == held and sum(held.values()) > 1000
    _storage_is_whole(path, storage, counts)
    for topic, stamps in sent.items():
        log = [t for t, _ in bags.read_messages(path, topic)]
        n = held[topic]
        assert log == stamps[:n]                              # a prefix, to its last message
        assert unwritten[topic] == (len(stamps) - n, stamps[n])   # the rest, from when
    span = info['duration']['nanoseconds']
    first = min(s[0] for s in sent.values())
    last = max(sent[t][held[t] - 1] for t in sent)
    assert (info['starting_time']['nanoseconds_since_epoch'], span) == (first, last - first)
    assert bags.read_custom_data(path)['note'] == 'x' * 500


@pytest.mark.parametrize('storage', STORAGES)
def test_a_write_error_inside_the_with_block_finishes_the_bag_instead_of_aborting_it(
        full_disk, storage):
    path = full_disk / 'bag'
    with pytest.raises(BagWriteError):
        with BagWriter(path, storage) as bag:
            bag.add_topic('/joint_states', JOINT_STATE_TYPE)
            for k in range(10 ** 6):
                t = 10 ** 9 + k * 10 ** 6
                bag.write('/joint_states', t, bags.joint_state(t, ['elbow'], [float(k)]))
    js = bags.read_joint_states(path, 'joint_states')
    assert len(js) == bag.counts['/joint_states'] > 1000
    np.testing.assert_array_equal(js.position[:, 0], np.arange(len(js)))


def test_a_bag_that_cannot_even_start_is_refused_in_one_line_and_leaves_no_metadata(
        full_disk):
    (full_disk / 'filler').write_bytes(b'\0' * (1024 * 1024 - 8192))
    with pytest.raises(bags.BagError) as exc:
        with BagWriter(full_disk / 'bag') as bag:
            bag.add_topic('/joint_states', JOINT_STATE_TYPE)
    assert 'No space left' in str(exc.value) and '\n' not in str(exc.value)
    assert not (full_disk / 'bag' / 'metadata.yaml').exists()


# ---------------------------------------------------------------------------- recorder
def _numbered_publisher(domain_id):
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from hasel_ssm_ros.nodes.common import CONTROL_PUBLISHER_QOS

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node('numbered_publisher', context=context)
    pub = node.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_PUBLISHER_QOS)
    return context, node, pub


@pytest.mark.parametrize('storage', STORAGES)
def test_the_recorder_process_on_a_full_disk_exits_3_in_one_line_and_leaves_a_whole_bag(
        full_disk, storage):
    from hasel_ssm_ros.nodes.common import joint_state

    import rclpy
    bag = full_disk / 'bag'
    domain_id = 88 if storage == 'mcap' else 89
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    rec = subprocess.Popen([sys.executable, '-m', 'hasel_ssm_ros.nodes.recorder',
                            '--ros-args', '-p', f'bag:={bag}', '-p', f'storage:={storage}',
                            '-p', 'controller_state:=false',
                            '-p', f'topics:=[{itf.TOPIC_JOINT_STATES}]'],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    context, node, pub = _numbered_publisher(domain_id)
    name = 'elbow_' + 'x' * 1000                 # ~1 kB per message: the disk fills in ~1 s
    published = 0
    try:
        t_end = time.monotonic() + 60.0
        while pub.get_subscription_count() < 1 and time.monotonic() < t_end:
            time.sleep(0.05)
        assert pub.get_subscription_count() == 1, 'the recorder is not up'
        time.sleep(0.5)
        t_end = time.monotonic() + 120.0
        while rec.poll() is None and time.monotonic() < t_end:
            pub.publish(joint_state(node.get_clock().now().to_msg(), [name],
                                    [float(published)]))
            published += 1
            time.sleep(0.001)
    finally:
        if rec.poll() is None:
            rec.send_signal(signal.SIGINT)
        out, err = rec.communicate(timeout=60.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    print(f'published {published}; recorder status {rec.returncode}; last line: '
          f'{err.strip().splitlines()[-1] if err.strip() else ""}')
    assert rec.returncode == 3, err
    assert 'Traceback' not in err + out, err
    last = err.strip().splitlines()[-1]
    assert last.startswith('recorder: bag ') and 'cannot write' in last, last
    assert 'No space left on device' in last or 'disk is full' in last, last
    # the bag opens and reads to its last message: 0, 1, ... with no gap
    info, counts = _metadata(bag)
    topic = '/' + itf.TOPIC_JOINT_STATES
    js = bags.read_joint_states(bag, topic)
    seq = np.rint(js.position[:, 0]).astype(np.int64)
    assert len(seq) == counts[topic] > 100
    np.testing.assert_array_equal(seq, np.arange(len(seq)))
    _storage_is_whole(bag, storage, counts)
    # the loss record: what was received and not written, from when (log time)
    rec_ = bags.read_loss_record(bag)[topic]
    print(f'in the bag {len(seq)}, not written {rec_["not_written"]} from '
          f'{rec_["first_not_written_ns"]} ns, received {rec_["received"]}')
    assert rec_['not_written'] > 0 and rec_['lost'] == 0
    assert rec_['received'] == len(seq) + rec_['not_written']
    assert rec_['first_not_written_ns'] > int(js.recv_ns[-1])
    assert 'No space left' in bags.read_write_failure(bag) \
        or 'disk is full' in bags.read_write_failure(bag)


def test_a_recorder_whose_disk_fills_inside_a_composed_graph_does_not_end_the_graph(
        full_disk):
    import rclpy
    from rclpy.node import Node
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    bag = full_disk / 'forced'
    nodes = [
        {'executable': 'joint_sim', 'parameters': {'seed': 3, 'publish_clock': True}},
        {'executable': 'excitation', 'parameters': {'seed': 3, 'duration_s': 600.0,
                                                    'use_sim_time': True}},
        {'executable': 'clutch_scheduler', 'parameters': {'mode': 'open_loop',
                                                          'use_sim_time': True}},
        {'executable': 'safety_supervisor', 'parameters': dict(workflow.WATCHDOG,
                                                               use_sim_time=True)},
        {'executable': 'recorder', 'parameters': {'bag': str(bag), 'mode': 'open_loop',
                                                  'use_sim_time': True}},
    ]
    _, specs = bringup.parse_graph({'nodes': nodes})
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=87)
    statuses = []
    try:
        graph = bringup.ComposedGraph(specs, context=context)
        listener = Node('diagnostics_listener', context=context)
        listener.create_subscription(
            DiagnosticArray, '/diagnostics',
            lambda m: statuses.extend(s for s in m.status if s.name == '/recorder: bag'),
            100)
        graph.executor.add_node(listener)
        sim, recorder = graph.node('joint_sim'), graph.node('recorder')
        seen = []                            # (sim time, joint states received) per check

        def done():
            seen.append((sim.sim_time_s, recorder.received['/joint_states']))
            return sim.sim_time_s >= 5.0 and any(s.level == DiagnosticStatus.ERROR
                                                 for s in statuses)

        # the disk fills after ~1.5 s of simulated time (~0.7 MB/s of messages); the graph
        # must run on to 5 s, its nodes publishing and the recorder counting what it drops
        graph.spin(until=done, duration_s=180.0)
        assert rclpy.ok(context=context)
        assert sim.sim_time_s >= 5.0
        failed_at = [t for t, n in seen if n > recorder.bag.counts['/joint_states']]
        assert recorder.failure is not None and failed_at and failed_at[0] < 3.0
        t_fail = failed_at[0]
        assert recorder.received['/joint_states'] > recorder.bag.counts['/joint_states'] + 1000
        assert statuses[0].level == DiagnosticStatus.OK    # while it recorded
        errors = [s for s in statuses if s.level == DiagnosticStatus.ERROR]
        assert errors and 'stopped writing' in errors[-1].message
        assert 'No space left' in errors[-1].message
        values = {kv.key: kv.value for kv in errors[-1].values}
        assert int(values['not_written']) > 1000        # still counting what it drops
        graph.executor.remove_node(listener)
        listener.destroy_node()
        graph.stop()
    finally:
        rclpy.try_shutdown(context=context)
    print(f'failed at sim time {t_fail:.3f} s: {recorder.failure}')
    info, counts = _metadata(bag)
    assert info['message_count'] > 1000
    for topic, n in counts.items():
        assert bags.count_messages(bag, topic) == n
    record = bags.read_loss_record(bag)
    assert sum(r['not_written'] for r in record.values()) > 0
    for name, r in record.items():
        if r['not_written']:
            assert r['first_not_written_ns'] >= 0
            assert r['received'] == counts[name] + r['not_written']
