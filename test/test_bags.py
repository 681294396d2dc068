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

"""Tests of hasel_ssm_ros.io.bags on bags of the real ros2 bag and on bags it writes."""

import os
from pathlib import Path
import shutil

from hasel_ssm_ros.interfaces import (CONTROLLER_STATE_TYPE, EXCITATION_TYPE,
                                      FEEDBACK_STATE_TYPE, FEEDFORWARD_STATE_TYPE,
                                      JOINT_REFERENCE_TYPE, JOINT_STATE_TYPE)
from hasel_ssm_ros.io import bags
from hasel_ssm_ros.io.bags import BagError, BagWriter
from hasel_ssm_ros.io.loss import encode_loss_record, LOSS_RECORD_KEY
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import get_typestore, Stores
import yaml

INTEROP = Path(os.environ.get('HASEL_INTEROP_BAGS', '/work/shared/interop_bags'))
TALKER = {s: INTEROP / f'rosbag2_py_test_resources_{s}_talker' for s in ('mcap', 'sqlite3')}
CDR_TEST = {s: INTEROP / f'rosbag2_tests_resources_{s}_cdr_test' for s in ('mcap', 'sqlite3')}
EMPTY = INTEROP / 'ros2bag_test_resources_empty_bag'
STORAGES = ('mcap', 'sqlite3')


def _refused(excinfo, *parts):
    """Check that a BagError is one line holding every part."""
    text = str(excinfo.value)
    assert '\n' not in text, text
    for part in parts:
        assert str(part) in text, (part, text)


def _copy(src: Path, dst: Path) -> Path:
    """Copy a read-only bag to a writable place."""
    shutil.copytree(src, dst)
    for f in dst.iterdir():
        f.chmod(0o644)
    return dst


def _storage_file(bag: Path) -> Path:
    return next(f for f in sorted(bag.iterdir()) if f.suffix in ('.mcap', '.db3'))


# ---------------------------------------------------------------------------- foreign bags
@pytest.mark.parametrize('storage', STORAGES)
def test_string_topic_of_talker_bag_is_refused_as_not_joint_state(storage):
    with pytest.raises(BagError) as exc:
        bags.read_joint_states(TALKER[storage], '/topic')
    _refused(exc, TALKER[storage], '/topic', 'std_msgs/msg/String',
             'not sensor_msgs/msg/JointState')


@pytest.mark.parametrize('storage', STORAGES)
def test_missing_topic_is_refused_listing_the_topics_present(storage):
    with pytest.raises(BagError) as exc:
        bags.read_joint_states(CDR_TEST[storage], 'joint_states')
    _refused(exc, CDR_TEST[storage], "'joint_states'", '/array_topic (test_msgs/msg/Arrays)',
             '/test_topic (test_msgs/msg/BasicTypes)')


def test_empty_bag_is_refused_as_empty():
    with pytest.raises(BagError) as exc:
        bags.read_joint_states(EMPTY, 'joint_states')
    _refused(exc, EMPTY, 'empty')
    with pytest.raises(BagError) as exc:
        bags.read_joint_states(EMPTY, '/rosout')
    _refused(exc, 'empty')
    assert bags.count_messages(EMPTY, '/rosout') == 0      # counting an empty topic is fine


def test_path_that_does_not_exist_is_refused(tmp_path):
    missing = tmp_path / 'no_such_bag'
    with pytest.raises(BagError) as exc:
        bags.read_joint_states(missing, 'joint_states')
    _refused(exc, missing, 'no such file')


def test_folder_that_is_not_a_bag_is_refused(tmp_path):
    (tmp_path / 'notes.txt').write_text('not a bag')
    with pytest.raises(BagError) as exc:
        bags.read_joint_states(tmp_path, 'joint_states')
    _refused(exc, tmp_path, 'not a rosbag2 bag', 'metadata.yaml')
    with pytest.raises(BagError) as exc:
        bags.read_joint_states(tmp_path / 'notes.txt', 'joint_states')
    _refused(exc, tmp_path / 'notes.txt', 'not a rosbag2 bag')


def test_unreadable_metadata_is_refused(tmp_path):
    bag = _copy(CDR_TEST['mcap'], tmp_path / 'bag')
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n  - x: :\n')
    with pytest.raises(BagError) as exc:
        bags.read_joint_states(bag, '/test_topic')
    _refused(exc, bag, 'metadata.yaml is unreadable or malformed')
    (bag / 'metadata.yaml').write_text('some_other_tool: {}\n')
    with pytest.raises(BagError) as exc:
        bags.count_messages(bag, '/test_topic')
    _refused(exc, bag, 'metadata.yaml', 'rosbag2_bagfile_information')


@pytest.mark.parametrize('source', ['cdr_test', 'talker'])
@pytest.mark.parametrize('storage', STORAGES)
def test_truncated_storage_file_is_refused(tmp_path, storage, source):
    src = CDR_TEST[storage] if source == 'cdr_test' else TALKER[storage]
    topic = '/test_topic' if source == 'cdr_test' else '/topic'
    bag = _copy(src, tmp_path / 'bag')
    data = _storage_file(bag).read_bytes()
    for fraction in (0.9, 0.5):
        _storage_file(bag).write_bytes(data[:int(fraction * len(data))])
        for path in (bag, _storage_file(bag)):
            with pytest.raises(BagError) as exc:
                bags.count_messages(path, topic)
            _refused(exc, bag)
            assert 'truncated' in str(exc.value) or 'corrupt' in str(exc.value)


@pytest.mark.parametrize('storage', STORAGES)
def test_metadata_count_that_disagrees_with_the_storage_is_refused(tmp_path, storage):
    bag = _copy(CDR_TEST[storage], tmp_path / 'bag')
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    entry = next(t for t in info['topics_with_message_count']
                 if t['topic_metadata']['name'] == '/test_topic')
    assert entry['message_count'] == 3
    entry['message_count'] = 5
    info['message_count'] += 2
    (bag / 'metadata.yaml').write_text(yaml.safe_dump(meta))
    with pytest.raises(BagError) as exc:
        bags.count_messages(bag, '/test_topic')
    _refused(exc, bag, '/test_topic', 'read 3', 'records 5')
    assert bags.count_messages(bag, '/array_topic') == 4      # the other topic still agrees


@pytest.mark.parametrize('storage', STORAGES)
def test_qos_trap_is_recovered_through_the_storage_file(storage):
    bag = TALKER[storage]
    # The trap itself: rosbags on the folder silently yields nothing.
    with Reader(bag) as reader:
        assert reader.message_count == 20
        assert sum(1 for _ in reader.messages()) == 0
    # count_messages compares with metadata.yaml and reads the storage file instead.
    assert bags.count_messages(bag, '/topic') == 10
    assert bags.count_messages(bag, 'topic') == 10          # relative name matches /topic
    assert bags.count_messages(bag, '/rosout') == 10
    assert bags.count_messages(bag, '/parameter_events') == 0
    assert bags.count_messages(_storage_file(bag), '/topic') == 10
    strings = [m.data for _, m in bags.read_messages(bag, '/topic', 'std_msgs/msg/String')]
    assert strings == [f'Hello, world! {i}' for i in range(10)]
    logs = bags.read_messages(bag, '/rosout', 'rcl_interfaces/msg/Log')
    assert [m.msg for _, m in logs] == [f"Publishing: '{s}'" for s in strings]


@pytest.mark.parametrize('storage', STORAGES)
def test_foreign_bag_of_metadata_version_7_is_counted(storage):
    assert bags.count_messages(CDR_TEST[storage], '/test_topic') == 3
    assert bags.count_messages(CDR_TEST[storage], '/array_topic') == 4
    assert bags.count_messages(_storage_file(CDR_TEST[storage]), '/array_topic') == 4


# ---------------------------------------------------------------------------- own bags
def _write_joint_bag(path, storage, n=25):
    rng = np.random.default_rng(7)
    t0 = 1_765_000_000_123_456_789
    stamps = t0 + 1_000_000 * np.arange(n, dtype=np.int64) + rng.integers(0, 999, n)
    pos = rng.normal(size=(n, 2))
    vel = rng.normal(size=(n, 2))
    eff = rng.normal(size=(n, 2)) * 1e3
    with BagWriter(path, storage=storage) as bag:
        bag.add_topic('/muscle_command', JOINT_STATE_TYPE)
        bag.add_topic('/joint_states', JOINT_STATE_TYPE)
        for k in range(n):
            recv = int(stamps[k]) + 20_000
            bag.write('/muscle_command', recv, bags.joint_state(
                int(stamps[k]), ['elbow_right', 'elbow_left'], pos[k], vel[k], eff[k]))
            bag.write('/joint_states', recv + 1, bags.joint_state(
                int(stamps[k]), ['elbow'], [pos[k, 0]]))
        counts = bag.counts
    return stamps, pos, vel, eff, counts


@pytest.mark.parametrize('storage', STORAGES)
def test_joint_states_written_by_bag_writer_read_back_exactly(tmp_path, storage):
    path = tmp_path / 'bag'
    stamps, pos, vel, eff, counts = _write_joint_bag(path, storage)
    assert counts == {'/muscle_command': 25, '/joint_states': 25}
    for source in (path, _storage_file(path), path / 'metadata.yaml'):
        cmd = bags.read_joint_states(source, 'muscle_command')
        assert cmd.topic == '/muscle_command' and len(cmd) == 25
        assert cmd.name == ['elbow_right', 'elbow_left']
        assert cmd.stamp_ns.dtype == np.int64
        np.testing.assert_array_equal(cmd.stamp_ns, stamps)
        np.testing.assert_array_equal(cmd.recv_ns, stamps + 20_000)
        np.testing.assert_array_equal(cmd.position, pos)
        np.testing.assert_array_equal(cmd.velocity, vel)
        np.testing.assert_array_equal(cmd.effort, eff)
        js = bags.read_joint_states(source, '/joint_states')
        assert js.name == ['elbow']
        np.testing.assert_array_equal(js.position, pos[:, :1])
        assert js.velocity.shape == js.effort.shape == (25, 0)     # empty columns
    left = bags.read_joint_states(path, 'muscle_command', joint_name='elbow_left')
    assert left.name == ['elbow_left']
    np.testing.assert_array_equal(left.effort, eff[:, 1:])
    with pytest.raises(BagError) as exc:
        bags.read_joint_states(path, 'muscle_command', joint_name='knee')
    _refused(exc, "'knee'", 'elbow_right')


@pytest.mark.parametrize('storage', STORAGES)
def test_bag_writer_metadata_is_version_9_with_the_written_counts(tmp_path, storage):
    path = tmp_path / 'bag'
    _, _, _, _, counts = _write_joint_bag(path, storage, n=13)
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == storage
    assert info['message_count'] == 26
    recorded = {t['topic_metadata']['name']: t['message_count']
                for t in info['topics_with_message_count']}
    assert recorded == counts == {'/muscle_command': 13, '/joint_states': 13}
    assert {t['topic_metadata']['type'] for t in info['topics_with_message_count']} == {
        JOINT_STATE_TYPE}


@pytest.mark.parametrize('storage', STORAGES)
def test_controller_state_records_read_back(tmp_path, storage):
    path = tmp_path / 'bag'
    with BagWriter(path, storage=storage) as bag:
        bag.add_topic('/controller_state', CONTROLLER_STATE_TYPE)
        for k in range(4):
            bag.write('/controller_state', 5_000_000 + k, bags.controller_state(
                3_000_000_000 + k, 2_999_000_000 + k, theta_d_rad=0.1 * k, theta_rad=-0.2 * k,
                theta_filtered_rad=0.3, v_ff_v=1000.0 + k, v_fb_v=-50.5, v_right_v=950.5,
                v_left_v=0.0, clutch_right=1, clutch_left=0, mode='ff+fb'))
        assert bag.counts == {'/controller_state': 4}
    records = bags.read_messages(path, 'controller_state', CONTROLLER_STATE_TYPE)
    assert [t for t, _ in records] == [5_000_000 + k for k in range(4)]
    for k, (_, m) in enumerate(records):
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (3, k)
        assert (m.source_stamp.sec, m.source_stamp.nanosec) == (2, 999_000_000 + k)
        assert (m.theta_d_rad, m.theta_rad, m.theta_filtered_rad) == (0.1 * k, -0.2 * k, 0.3)
        assert (m.v_ff_v, m.v_fb_v, m.v_right_v, m.v_left_v) == (1000.0 + k, -50.5, 950.5, 0.0)
        assert (m.clutch_right, m.clutch_left, m.mode) == (1, 0, 'ff+fb')
    with pytest.raises(BagError) as exc:
        bags.read_joint_states(path, 'controller_state')
    _refused(exc, CONTROLLER_STATE_TYPE, 'not sensor_msgs/msg/JointState')


@pytest.mark.parametrize('storage', STORAGES)
def test_bag_written_by_rosbags_writer_directly_is_read(tmp_path, storage):
    store = get_typestore(Stores.ROS2_JAZZY)
    js_type = store.types[JOINT_STATE_TYPE]
    header_type = store.types['std_msgs/msg/Header']
    time_type = store.types['builtin_interfaces/msg/Time']
    path = tmp_path / 'foreign'
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as writer:
        conn = writer.add_connection('/elbow/joint_states', JOINT_STATE_TYPE, typestore=store)
        for k in range(6):
            msg = js_type(header=header_type(stamp=time_type(sec=10, nanosec=k), frame_id='base'),
                          name=['elbow'], position=np.array([0.5 * k]),
                          velocity=np.array([-k * 1.0]), effort=np.array([], dtype=float))
            writer.write(conn, 100 + k, store.serialize_cdr(msg, JOINT_STATE_TYPE))
    js = bags.read_joint_states(path, '/elbow/joint_states', joint_name='elbow')
    np.testing.assert_array_equal(js.stamp_ns, 10_000_000_000 + np.arange(6))
    np.testing.assert_array_equal(js.recv_ns, 100 + np.arange(6))
    np.testing.assert_array_equal(js.position[:, 0], 0.5 * np.arange(6))
    np.testing.assert_array_equal(js.velocity[:, 0], -np.arange(6.0))
    assert js.effort.shape == (6, 0)


def test_messages_naming_different_joints_need_a_joint_name(tmp_path):
    path = tmp_path / 'bag'
    with BagWriter(path) as bag:
        bag.add_topic('/joint_states', JOINT_STATE_TYPE)
        bag.write('/joint_states', 1, bags.joint_state(1, ['elbow'], [0.1]))
        bag.write('/joint_states', 2, bags.joint_state(2, ['wrist', 'elbow'], [0.0, 0.2]))
        bag.write('/joint_states', 3, bags.joint_state(3, ['elbow', 'wrist'], [0.3, 9.0], [1.0]
                                                       * 2))
    with pytest.raises(BagError) as exc:
        bags.read_joint_states(path, 'joint_states')
    _refused(exc, 'message 1', "['wrist', 'elbow']")
    with pytest.raises(BagError) as exc:       # velocity only in the last message: ragged
        bags.read_joint_states(path, 'joint_states', joint_name='elbow')
    _refused(exc, 'message 0', 'velocity')


def test_bag_writer_refusals(tmp_path):
    existing = tmp_path / 'exists'
    existing.mkdir()
    with pytest.raises(BagError) as exc:
        BagWriter(existing)
    _refused(exc, existing, 'exists')
    with pytest.raises(BagError) as exc:
        BagWriter(tmp_path / 'x', storage='rosbag1')
    _refused(exc, "'rosbag1'")
    with BagWriter(tmp_path / 'bag', storage='sqlite3') as bag:
        bag.add_topic('/joint_states', JOINT_STATE_TYPE)
        with pytest.raises(BagError) as exc:
            bag.add_topic('/joint_states', JOINT_STATE_TYPE)
        _refused(exc, 'added already')
        with pytest.raises(BagError) as exc:
            bag.add_topic('/x', 'no_pkg/msg/Nothing')
        _refused(exc, 'no_pkg/msg/Nothing')
        with pytest.raises(BagError) as exc:
            bag.write('/feedback', 1, bags.joint_state(1, ['elbow'], [0.0]))
        _refused(exc, '/feedback', 'not added')
        with pytest.raises(BagError) as exc:
            bag.write('/joint_states', 1, bags.controller_state(1, 1))
        _refused(exc, CONTROLLER_STATE_TYPE)
        with pytest.raises(BagError) as exc:
            bag.write('/joint_states', -1, bags.joint_state(1, ['elbow'], [0.0]))
        _refused(exc, 'timestamp_ns')
        bag.write('/joint_states', 1, bags.joint_state(1, ['elbow'], [0.0]))
    assert bags.count_messages(tmp_path / 'bag', 'joint_states') == 1
    with pytest.raises(BagError) as exc:
        bags.joint_state(1, ['a', 'b'], position=[1.0])
    _refused(exc, 'position', '1 entries for 2 names')
    with pytest.raises(BagError):
        bags.controller_state(1, 1, clutch_left=2)


def test_an_aborted_bag_is_not_read_as_a_bag(tmp_path):
    path = tmp_path / 'bag'
    with pytest.raises(RuntimeError):
        with BagWriter(path) as bag:
            bag.add_topic('/joint_states', JOINT_STATE_TYPE)
            bag.write('/joint_states', 1, bags.joint_state(1, ['elbow'], [0.0]))
            raise RuntimeError('recorder died')
    assert not (path / 'metadata.yaml').exists()
    with pytest.raises(BagError) as exc:
        bags.read_joint_states(path, 'joint_states')
    _refused(exc, 'no metadata.yaml')


def test_typestore_has_the_package_record_type():
    store = bags.typestore()
    assert store is bags.typestore()
    assert CONTROLLER_STATE_TYPE in store.types
    assert bags.controller_state_msg_path().read_text().startswith('#')
    fields = [f for f in store.types[CONTROLLER_STATE_TYPE].__dataclass_fields__
              if not f.startswith('__')]
    assert fields == ['header', 'source_stamp', 'theta_d_rad', 'theta_rad',
                      'theta_filtered_rad', 'v_ff_v', 'v_fb_v', 'v_right_v', 'v_left_v',
                      'clutch_right', 'clutch_left', 'mode']


# ---------------------------------------------------------------------------- loss records
def _loss(received=10, lost=0, exact=True):
    return {'received': received, 'lost': lost, 'message_lost': lost, 'sequence_gaps': lost,
            'publishers_max': 1, 'publication_runs': 1, 'unnumbered': 0, 'exact': exact,
            'not_written': 0, 'first_not_written_ns': None}


def _bag_with_record(path, record, storage='mcap', custom=None):
    with BagWriter(path, storage=storage) as bag:
        for topic in record:
            bag.add_topic(topic, JOINT_STATE_TYPE)
            bag.write(topic, 5, bags.joint_state(5, ['elbow'], [0.0]))
        bag.set_custom_data(LOSS_RECORD_KEY, encode_loss_record(record))
        for key, value in (custom or {}).items():
            bag.set_custom_data(key, value)
    return path


@pytest.mark.parametrize('storage', STORAGES)
def test_the_loss_record_round_trips_through_metadata_custom_data(tmp_path, storage):
    record = {'/joint_states': _loss(), '/muscle_command': _loss(lost=3, exact=False)}
    path = _bag_with_record(tmp_path / 'bag', record, storage, {'operator': 'lab 2'})
    assert bags.read_loss_record(path) == bags.read_loss_record(path / 'metadata.yaml') \
        == record
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    # rosbag2 (metadata version >= 6) reads custom_data as a map of strings: nothing else
    custom = info['custom_data']
    assert isinstance(custom, dict) and custom['operator'] == 'lab 2'
    assert all(isinstance(k, str) and isinstance(v, str) for k, v in custom.items())
    with Reader(path) as reader:                              # and rosbags still reads it
        assert reader.message_count == 2
    assert bags.count_messages(path, 'joint_states') == 1
    assert bags.read_custom_data(_storage_file(path)) == {}   # a bare storage file: none
    assert bags.read_loss_record(_storage_file(path)) is None


@pytest.mark.parametrize('bag', [CDR_TEST['mcap'], CDR_TEST['sqlite3'], TALKER['mcap'], EMPTY])
def test_bags_of_other_recorders_have_no_loss_record_and_are_not_taken_as_gap_free(bag):
    assert bags.read_loss_record(bag) is None                 # custom_data: ~, or none at all
    with pytest.raises(BagError) as exc:
        bags.require_no_loss(bag, ['/topic'])
    _refused(exc, bag, 'no loss record')


def test_require_no_loss_refuses_a_bag_that_lost_samples_naming_topic_and_counts(tmp_path):
    record = {'/joint_states': _loss(received=990, lost=7), '/muscle_command': _loss()}
    path = _bag_with_record(tmp_path / 'bag', record)
    assert bags.require_no_loss(path, ['muscle_command']) == {'/muscle_command': _loss()}
    with pytest.raises(BagError) as exc:
        bags.require_no_loss(path, ['muscle_command', 'joint_states'])
    _refused(exc, path, 'lost 7 samples of /joint_states', '990 received')
    with pytest.raises(BagError) as exc:
        bags.require_no_loss(path, ['feedback'])
    _refused(exc, "no topic 'feedback'", '/joint_states, /muscle_command')


def test_malformed_custom_data_and_loss_records_are_refused_with_one_line(tmp_path):
    path = _bag_with_record(tmp_path / 'bag', {'/joint_states': _loss()})
    meta = path / 'metadata.yaml'
    text = meta.read_text()
    for bad, why in [(encode_loss_record({'/joint_states': _loss()})[:-5], 'not JSON'),
                     ('{"/joint_states": {"lost": -1}}', 'lacks')]:
        info = yaml.safe_load(text)
        info['rosbag2_bagfile_information']['custom_data'][LOSS_RECORD_KEY] = bad
        meta.write_text(yaml.safe_dump(info))
        with pytest.raises(BagError) as exc:
            bags.read_loss_record(path)
        _refused(exc, path, why)
    info = yaml.safe_load(text)
    info['rosbag2_bagfile_information']['custom_data'] = {'nested': {'a': 1}}
    meta.write_text(yaml.safe_dump(info))
    with pytest.raises(BagError) as exc:
        bags.read_loss_record(path)
    _refused(exc, 'custom_data', 'not a map of strings')
    with BagWriter(tmp_path / 'other') as bag:
        for key, value in [('', 'x'), ('k', 3), (None, 'x')]:
            with pytest.raises(BagError) as exc:
                bag.set_custom_data(key, value)
            _refused(exc, 'custom_data needs a non-empty str key and a str value')


# ---------------------------------------------------------------------------- raw JointState
_finite = st.floats(allow_nan=False, width=64)


@settings(max_examples=200, deadline=None)
@given(stamp=st.integers(0, 2 ** 31 * 10 ** 9 - 1), frame=st.text(max_size=9),
       names=st.lists(st.text(max_size=7), max_size=4),
       fields=st.tuples(*[st.lists(_finite, max_size=3)] * 3), little=st.booleans())
def test_parse_joint_state_cdr_reads_what_the_serialiser_wrote(stamp, frame, names, fields,
                                                               little):
    position, velocity, effort = fields
    msg = bags.joint_state(stamp, ['j'] * len(names), position if len(position) == len(names)
                           else (), velocity if len(velocity) == len(names) else (),
                           effort if len(effort) == len(names) else (), frame_id=frame)
    msg.name[:] = names                           # any names, any (even non-ASCII) text
    data = bytes(bags.typestore().serialize_cdr(msg, JOINT_STATE_TYPE, little_endian=little))
    got = bags.parse_joint_state_cdr(data)
    sec, nanosec = msg.header.stamp.sec, msg.header.stamp.nanosec
    assert got.stamp_ns == sec * 1_000_000_000 + nanosec and got.n_names == len(names)
    assert got.position == tuple(msg.position) and got.velocity == tuple(msg.velocity)
    assert got.effort == tuple(msg.effort)
    for cut in range(0, len(data), max(1, len(data) // 7)):      # truncated: refused
        if cut < len(data) - 3:
            with pytest.raises(ValueError, match='not a serialised JointState'):
                bags.parse_joint_state_cdr(data[:cut])


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_parse_joint_state_cdr_of_garbage_returns_or_refuses_never_crashes(data):
    try:
        got = bags.parse_joint_state_cdr(data)
    except ValueError as err:
        assert 'not a serialised JointState' in str(err) and '\n' not in str(err)
    else:
        assert len(got.position) * 8 <= len(data)


# ---------------------------------------------------------------------------- raw FeedforwardState
@settings(max_examples=200, deadline=None)
@given(stamp=st.integers(0, 2 ** 31 * 10 ** 9 - 1), frame=st.text(max_size=9),
       joint=st.text(max_size=9), unit=st.sampled_from(['rad', 'm', '']),
       values=st.tuples(_finite, _finite, _finite), model=st.text(max_size=30),
       little=st.booleans())
def test_parse_feedforward_cdr_reads_what_the_serialiser_wrote(stamp, frame, joint, unit,
                                                               values, model, little):
    store = bags.typestore()
    types = store.types
    sec, nanosec = divmod(stamp, 1_000_000_000)
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=frame)
    msg = types[FEEDFORWARD_STATE_TYPE](header=header, joint_name=joint, output_unit=unit,
                                        theta_d=values[0], theta_d_dot=values[1],
                                        v_ff_v=values[2], model_type=model)
    data = bytes(store.serialize_cdr(msg, FEEDFORWARD_STATE_TYPE, little_endian=little))
    got = bags.parse_feedforward_cdr(data)
    assert got == bags.FeedforwardCdr(stamp, *values)
    for cut in range(0, len(data), max(1, len(data) // 7)):      # truncated: refused
        if cut < len(data) - 4 - len(model.encode()) - 4:          # the numbers cut off
            with pytest.raises(ValueError, match='not a serialised FeedforwardState'):
                bags.parse_feedforward_cdr(data[:cut])


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_parse_feedforward_cdr_of_garbage_returns_or_refuses_never_crashes(data):
    try:
        bags.parse_feedforward_cdr(data)
    except ValueError as err:
        assert 'not a serialised FeedforwardState' in str(err) and '\n' not in str(err)


# ----------------------------------------------------------- raw JointReference, FeedbackState
def _typed(msgtype, stamp_ns, frame='', **fields):
    """Return a typestore message of ``msgtype`` with a header and these fields."""
    types = bags.typestore().types
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id=frame)
    return types[msgtype](header=header, **fields)


_SINGLE_JOINT = {  # parser, type, its float64 fields, the Cdr tuple
    'reference': (bags.parse_reference_cdr, JOINT_REFERENCE_TYPE, ('position', 'velocity'),
                  bags.ReferenceCdr, 'JointReference'),
    'feedback': (bags.parse_feedback_cdr, FEEDBACK_STATE_TYPE,
                 ('theta_filtered', 'error', 'v_fb_v'), bags.FeedbackCdr, 'FeedbackState'),
}


@settings(max_examples=200, deadline=None)
@given(topic=st.sampled_from(sorted(_SINGLE_JOINT)),
       stamp=st.integers(0, 2 ** 31 * 10 ** 9 - 1), frame=st.text(max_size=9),
       joint=st.text(max_size=9), unit=st.sampled_from(['rad', 'm', '']),
       values=st.lists(_finite, min_size=3, max_size=3), little=st.booleans())
def test_parse_reference_and_feedback_cdr_read_what_the_serialiser_wrote(
        topic, stamp, frame, joint, unit, values, little):
    parse, msgtype, fields, cdr, what = _SINGLE_JOINT[topic]
    values = values[:len(fields)]
    msg = _typed(msgtype, stamp, frame, joint_name=joint, output_unit=unit,
                 **dict(zip(fields, values)))
    data = bytes(bags.typestore().serialize_cdr(msg, msgtype, little_endian=little))
    assert parse(data) == cdr(stamp, *values)
    for cut in range(0, len(data), max(1, len(data) // 7)):      # truncated: refused
        with pytest.raises(ValueError, match=f'not a serialised {what}'):
            parse(data[:cut])


@settings(max_examples=300, deadline=None)
@given(topic=st.sampled_from(sorted(_SINGLE_JOINT)), data=st.binary(max_size=200))
def test_parse_reference_and_feedback_cdr_of_garbage_returns_or_refuses_never_crashes(topic,
                                                                                      data):
    parse, _, _, _, what = _SINGLE_JOINT[topic]
    try:
        parse(data)
    except ValueError as err:
        assert f'not a serialised {what}' in str(err) and '\n' not in str(err)


# ---------------------------------------------------------------------- typed single-joint topics
_TYPED_SAMPLES = {  # topic: (type, typed fields of sample k, old JointState arrays of sample k)
    'reference': (JOINT_REFERENCE_TYPE,
                  lambda k: {'output_unit': 'rad', 'position': 0.01 * k, 'velocity': 0.5},
                  lambda k: ([0.01 * k], [0.5], [])),
    'feedforward': (FEEDFORWARD_STATE_TYPE,
                    lambda k: {'output_unit': 'rad', 'theta_d': 0.01 * k, 'theta_d_dot': 0.0,
                               'v_ff_v': 100.0 * k, 'model_type': 'slow_manifold'},
                    lambda k: ([0.01 * k], [], [100.0 * k])),
    'feedback': (FEEDBACK_STATE_TYPE,
                 lambda k: {'output_unit': 'rad', 'theta_filtered': 0.01 * k,
                            'error': float('nan'), 'v_fb_v': -3.0 * k},
                 lambda k: ([0.01 * k], [], [-3.0 * k])),
    'excitation': (EXCITATION_TYPE, lambda k: {'u_v': 250.0 * k},
                   lambda k: ([], [], [250.0 * k])),
}


def _write_single_joint_bag(path, storage, legacy, n=12):
    with BagWriter(path, storage) as bag:
        for topic, (msgtype, typed, old) in _TYPED_SAMPLES.items():
            bag.add_topic('/' + topic, JOINT_STATE_TYPE if legacy else msgtype)
            for k in range(n):
                stamp = 1_000_000_000 + k * 1_000_000
                msg = bags.joint_state(stamp, ['elbow'], *old(k)) if legacy else \
                    _typed(msgtype, stamp, joint_name='elbow', **typed(k))
                bag.write('/' + topic, stamp + 7, msg)


@pytest.mark.parametrize('storage', STORAGES)
def test_typed_single_joint_topics_and_their_old_joint_state_layout_read_the_same(tmp_path,
                                                                                  storage):
    _write_single_joint_bag(tmp_path / 'typed', storage, legacy=False)
    _write_single_joint_bag(tmp_path / 'old', storage, legacy=True)
    for topic, (msgtype, typed, _) in _TYPED_SAMPLES.items():
        new = bags.read_topic_series(tmp_path / 'typed', topic)
        old = bags.read_topic_series(tmp_path / 'old', '/' + topic)
        assert (new.msgtype, old.msgtype) == (msgtype, JOINT_STATE_TYPE)
        assert new.joint_name == old.joint_name == 'elbow' and len(new) == len(old) == 12
        np.testing.assert_array_equal(new.stamp_ns, 1_000_000_000 + np.arange(12) * 1_000_000)
        np.testing.assert_array_equal(new.stamp_ns, old.stamp_ns)
        np.testing.assert_array_equal(new.recv_ns, new.stamp_ns + 7)
        assert tuple(new.fields) == tuple(old.fields)
        for field, values in new.fields.items():
            want = [typed(k)[field] for k in range(12)]
            np.testing.assert_array_equal(values, want)            # NaN error as written
            np.testing.assert_array_equal(old.fields[field], want)  # old: no rate, no error


def test_typed_single_joint_series_refusals(tmp_path):
    path = tmp_path / 'bag'
    with BagWriter(path) as bag:
        bag.add_topic('/reference', JOINT_REFERENCE_TYPE)
        bag.add_topic('/feedback', JOINT_STATE_TYPE)
        bag.add_topic('/excitation', CONTROLLER_STATE_TYPE)
        for k, joint in enumerate(('elbow', 'knee')):
            bag.write('/reference', k + 1, _typed(JOINT_REFERENCE_TYPE, k + 1, joint_name=joint,
                                                  output_unit='rad', position=0.0,
                                                  velocity=0.0))
        bag.write('/feedback', 1, bags.joint_state(1, ['elbow'], [0.1]))     # no effort
        bag.write('/excitation', 1, bags.controller_state(1, 1))
    with pytest.raises(BagError) as exc:
        bags.read_topic_series(path, 'reference')
    _refused(exc, "message 1 names 'knee'", "message 0 names 'elbow'")
    with pytest.raises(BagError) as exc:
        bags.read_topic_series(path, 'feedback')
    _refused(exc, 'message 0', '0 effort values in an old-layout feedback message')
    with pytest.raises(BagError) as exc:
        bags.read_topic_series(path, 'excitation')
    _refused(exc, CONTROLLER_STATE_TYPE, f'not {EXCITATION_TYPE}')
    with pytest.raises(BagError) as exc:
        bags.read_topic_series(path, 'joint_states')
    _refused(exc, 'topic joint_states is not one of')
