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
Bags record each type's RIHS01 hash as rosbag2 does, and the hash is the one rosidl computes.

For every message of ``hasel_ssm_interfaces`` the hash rosbags computes from the ``.msg``
files (the package's typestore) equals the one rosidl generated for the built package (its
type-description JSON in ``share/hasel_ssm_interfaces/msg/``) and the one rclpy reports for a
publisher of the type.  A bag of :class:`~hasel_ssm_ros.io.bags.BagWriter` carries it in each
mcap channel's metadata (``topic_type_hash``) and in ``metadata.yaml``
(``type_description_hash``), and says ``ros_distro: jazzy`` in both ``metadata.yaml`` and the
mcap file's ``rosbag2`` metadata record.
"""

import json
from pathlib import Path
import struct
import sys

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.io import bags
import pytest
import yaml


def _installed_hash(name):
    path = Path(sys.prefix) / 'share' / itf.INTERFACES_PACKAGE / 'msg' / f'{name}.json'
    hashes = json.loads(path.read_text(encoding='utf-8'))['type_hashes']
    return next(h['hash_string'] for h in hashes if h['type_name'] == itf.interface_type(name))


@pytest.mark.parametrize('name', itf.MESSAGE_NAMES)
def test_rosbags_hash_equals_the_one_rosidl_generated(name):
    ours = bags.typestore().hash_rihs01(itf.interface_type(name))
    assert ours.startswith('RIHS01_') and len(ours) == 7 + 64
    assert ours == _installed_hash(name)


def test_rclpy_reports_the_same_hash_for_a_publisher_of_each_type(fresh_domain):
    import importlib

    import rclpy

    msgs = importlib.import_module(itf.INTERFACES_PACKAGE + '.msg')
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    try:
        node = rclpy.create_node('hash_probe', context=context)
        for name in itf.MESSAGE_NAMES:
            node.create_publisher(getattr(msgs, name), f'hash_{name.lower()}', 1)
            info, = node.get_publishers_info_by_topic(f'/hash_{name.lower()}')
            assert str(info.topic_type_hash) == _installed_hash(name), name
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def _string(data, off):
    n, = struct.unpack_from('<I', data, off)
    return data[off + 4:off + 4 + n].decode(), off + 4 + n


def _string_map(data, off):
    size, = struct.unpack_from('<I', data, off)
    off, end, out = off + 4, off + 4 + size, {}
    while off < end:
        key, off = _string(data, off)
        out[key], off = _string(data, off)
    return out


def _mcap_summary(path):
    """Return the top-level channel metadata per topic and the metadata records of a file."""
    data = path.read_bytes()
    assert data[:8] == b'\x89MCAP0\r\n'
    channels, metadata, off = {}, {}, 8
    while off < len(data) - 8:
        op = data[off]
        length, = struct.unpack_from('<Q', data, off + 1)
        body = off + 9
        if op == 0x04:                                     # Channel
            topic, at = _string(data, body + 4)
            _, at = _string(data, at)                      # message encoding
            channels[topic] = _string_map(data, at)
        elif op == 0x0C:                                   # Metadata
            name, at = _string(data, body)
            metadata[name] = _string_map(data, at)
        off = body + length
    return channels, metadata


def test_a_bag_records_the_type_hashes_and_the_distro_as_rosbag2_does(tmp_path):
    topics = {'/joint_states': itf.JOINT_STATE_TYPE}
    topics.update({f'/{name.lower()}': itf.interface_type(name) for name in itf.MESSAGE_NAMES})
    with bags.BagWriter(tmp_path / 'bag') as bag:
        for topic, msgtype in topics.items():
            bag.add_topic(topic, msgtype)
        cmd = bags.muscle_command(10, ('elbow_right', 'elbow_left'), (100.0, 0.0, 1, 0))
        bag.write('/musclecommand', 10, cmd)
    store = bags.typestore()
    meta = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['ros_distro'] == 'jazzy'
    recorded = {t['topic_metadata']['name']: t['topic_metadata']['type_description_hash']
                for t in info['topics_with_message_count']}
    assert recorded == {t: store.hash_rihs01(m) for t, m in topics.items()}
    channels, metadata = _mcap_summary(next((tmp_path / 'bag').glob('*.mcap')))
    assert {t: c['topic_type_hash'] for t, c in channels.items()} == recorded
    assert all('offered_qos_profiles' in c for c in channels.values())
    embedded = yaml.safe_load(metadata['rosbag2']['serialized_metadata'])
    assert embedded['ros_distro'] == 'jazzy'
    # and the bag still reads (the message written round-trips)
    cmd = bags.read_muscle_commands(tmp_path / 'bag', 'musclecommand')
    assert cmd.effort.tolist() == [[100.0, 0.0]] and cmd.position.tolist() == [[1.0, 0.0]]


def test_the_recorders_bag_carries_the_typed_hash_of_every_control_path_topic(tmp_path):
    from hasel_ssm_ros.nodes.recorder import DEFAULT_TOPICS

    with bags.BagWriter(tmp_path / 'bag') as bag:        # what the recorder adds, by name
        for topic in DEFAULT_TOPICS:
            bag.add_topic('/elbow/' + topic, itf.topic_type(topic))
    info = yaml.safe_load((tmp_path / 'bag' / 'metadata.yaml').read_text())
    recorded = {t['topic_metadata']['name'].rsplit('/', 1)[-1]:
                (t['topic_metadata']['type'], t['topic_metadata']['type_description_hash'])
                for t in info['rosbag2_bagfile_information']['topics_with_message_count']}
    typed = {itf.TOPIC_REFERENCE: 'JointReference', itf.TOPIC_FEEDFORWARD: 'FeedforwardState',
             itf.TOPIC_FEEDBACK: 'FeedbackState', itf.TOPIC_EXCITATION: 'Excitation',
             itf.TOPIC_MUSCLE_REQUEST: 'MuscleCommand', itf.TOPIC_MUSCLE_COMMAND: 'MuscleCommand'}
    assert set(recorded) == set(typed) | {itf.TOPIC_JOINT_STATES}
    for topic, name in typed.items():
        assert recorded[topic] == (itf.interface_type(name), _installed_hash(name)), topic
    assert recorded[itf.TOPIC_JOINT_STATES] == (
        itf.JOINT_STATE_TYPE, bags.typestore().hash_rihs01(itf.JOINT_STATE_TYPE))
