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

"""recorder -> bag -> trainer (one-shot CLI and long-running with a push to feedforward)."""

import json
import os
import subprocess
import sys
import time

from hasel_ssm_ros import bringup
from hasel_ssm_ros.io.bags import count_messages, read_joint_states, read_messages
from hasel_ssm_ros.io.params import read_params_yaml
from hasel_ssm_ros.nodes.common import make_executor
from hasel_ssm_ros.nodes.feedforward import Feedforward
from hasel_ssm_ros.nodes.trainer import Trainer
import pytest
import rclpy
from rclpy.parameter import Parameter
import yaml


@pytest.fixture(scope='module')
def forced_bag(tmp_path_factory):
    """Record ~14 s of forced response through the real nodes; return (bag path, counts)."""
    bag = tmp_path_factory.mktemp('rec') / 'forced'
    specs = bringup.parse_graph({'nodes': [
        {'executable': 'joint_sim', 'parameters': {'seed': 5}},
        {'executable': 'excitation', 'parameters': {'seed': 4, 'knot_spacing_s': 0.8,
                                                    'duration_s': 60.0}},
        {'executable': 'clutch_scheduler', 'parameters': {'mode': 'open_loop'}},
        # one process runs the whole graph here: on a loaded machine its executor can stall
        # past the 50 ms watchdogs, and a trip would leave the bag without forcing (safe
        # state only); the fault tests check the default timeouts, this one records data
        {'executable': 'safety_supervisor', 'parameters': {'joint_state_timeout_s': 0.5,
                                                           'command_timeout_s': 0.5}},
        {'executable': 'recorder', 'parameters': {'bag': str(bag), 'mode': 'open_loop'}},
    ]})[1]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=85)
    try:
        graph = bringup.ComposedGraph(specs, context=context)
        sim = graph.node('joint_sim')
        graph.spin(until=lambda: sim.plant.state.time_s >= 14.0, duration_s=120.0)
        recorder = graph.node('recorder')
        tripped = graph.node('safety_supervisor').sup.trip_reason
        assert tripped is None, f'the supervisor tripped while recording: {tripped}'
        graph.stop()                                  # destroys the recorder: bag closed
        received = dict(recorder.received)            # final: it writes what it still held
    finally:
        rclpy.try_shutdown(context=context)
    return bag, received


def test_recorder_counts_match_the_bag_and_records_controller_state(forced_bag):
    bag, received = forced_bag
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['storage_identifier'] == 'mcap'
    in_meta = {t['topic_metadata']['name']: t['message_count']
               for t in meta['topics_with_message_count']}
    assert in_meta == received                        # exactly what arrived, per topic
    assert received['/joint_states'] > 10000 and received['/muscle_command'] > 10000
    for topic, n in received.items():
        assert count_messages(bag, topic) == n
    js = read_joint_states(bag, '/joint_states', 'elbow')
    assert len(js) == received['/joint_states']
    states = read_messages(bag, '/controller_state')
    assert len(states) == received['/controller_state'] > 0.9 * received['/muscle_command']
    assert {s.clutch_right + s.clutch_left for _, s in states} <= {0, 1}


def _env():
    return dict(os.environ, ROS_DOMAIN_ID='86')


def test_trainer_one_shot_writes_a_params_file_feedforward_accepts(forced_bag, tmp_path):
    bag, _ = forced_bag
    out = tmp_path / 'ff.yaml'
    proc = subprocess.run(
        [sys.executable, '-m', 'hasel_ssm_ros.nodes.trainer', '--ros-args', '-p',
         f'bag:={bag}', '-p', 'one_shot:=true', '-p', f'output_yaml:={out}'],
        env=_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    model = read_params_yaml(out, 'feedforward')
    assert model.input_unit == 'V' and model.output_unit == 'rad'
    # order: auto (the default) prints the chosen order and every order's CV error
    assert f'order={model.order} ' in proc.stdout, proc.stdout
    assert 'order: auto, cross-validated NMTE by order 1: ' in proc.stdout, proc.stdout
    assert ', 7: ' in proc.stdout and 1 <= model.order <= 7
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=86)
    try:
        node = Feedforward(context=context, cli_args=['--ros-args', '--params-file', str(out)])
        assert node.stage.model.to_dict() == model.to_dict()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.parametrize('bag_arg, why', [
    ('/nonexistent/bag', 'no such file or folder'),
    ('/work/shared/interop_bags/rosbag2_py_test_resources_mcap_talker', 'muscle_command'),
    ('/work/shared/interop_bags/ros2bag_test_resources_empty_bag', 'empty'),
])
def test_trainer_one_shot_refuses_bad_bags_with_one_line_and_no_file(bag_arg, why, tmp_path):
    out = tmp_path / 'ff.yaml'
    proc = subprocess.run(
        [sys.executable, '-m', 'hasel_ssm_ros.nodes.trainer', '--ros-args', '-p',
         f'bag:={bag_arg}', '-p', 'one_shot:=true', '-p', f'output_yaml:={out}'],
        env=_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and why in lines[0] and 'Traceback' not in proc.stderr, proc.stderr
    assert not out.exists()


def test_long_running_trainer_pushes_the_model_to_a_running_feedforward(forced_bag):
    bag, _ = forced_bag
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=84)
    try:
        ff = Feedforward(context=context)
        trainer = Trainer(context=context)
        ex = make_executor(context)
        ex.add_node(ff)
        ex.add_node(trainer)
        assert ff.stage.model is None
        res = trainer.set_parameters([Parameter('bag', value=str(bag))])[0]
        assert res.successful
        t0 = time.monotonic()
        while trainer.push_result is None and time.monotonic() - t0 < 60.0:
            ex.spin_once(timeout_sec=0.05)
        assert trainer.push_result == (True, '')
        assert ff.wait_for_model(10.0)    # accepted; in force once its table is built
        assert ff.stage.model.to_dict() == json.loads(trainer.get_parameter('model').value)
        refused = trainer.set_parameters([Parameter('model', value='{}')])[0]
        assert not refused.successful and 'read-only' in refused.reason
        for n in (ff, trainer):
            ex.remove_node(n)
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def _trainer_cli(bag, out, *extra):
    return subprocess.run(
        [sys.executable, '-m', 'hasel_ssm_ros.nodes.trainer', '--ros-args', '-p',
         f'bag:={bag}', '-p', 'one_shot:=true', '-p', f'output_yaml:={out}', *extra],
        env=_env(), capture_output=True, text=True, timeout=120)


def _damaged_copies(src, tmp_path):
    """Yield (bag path, expected words) for bags damaged in the ways issue 5 lists."""
    import shutil
    not_a_bag = tmp_path / 'not_a_bag'
    not_a_bag.mkdir()
    (not_a_bag / 'notes.txt').write_text('hello')
    yield not_a_bag, 'metadata'
    truncated = tmp_path / 'truncated'
    shutil.copytree(src, truncated)
    mcap = next(truncated.glob('*.mcap'))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    yield truncated, 'truncated'
    lying = tmp_path / 'lying'
    shutil.copytree(src, lying)
    meta = lying / 'metadata.yaml'
    text = meta.read_text()
    doc = yaml.safe_load(text)
    for t in doc['rosbag2_bagfile_information']['topics_with_message_count']:
        if t['topic_metadata']['name'] == '/joint_states':
            t['message_count'] += 7
    meta.write_text(yaml.safe_dump(doc))
    yield lying, 'but the bag records'


def test_trainer_cli_refuses_damaged_bags_with_one_line_and_no_file(forced_bag, tmp_path):
    bag, _ = forced_bag
    for i, (path, why) in enumerate(_damaged_copies(bag, tmp_path)):
        out = tmp_path / f'ff{i}.yaml'
        proc = _trainer_cli(path, out)
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        assert proc.returncode != 0 and len(lines) == 1, proc.stderr
        assert 'Traceback' not in proc.stderr and not out.exists()
        assert why in lines[0], lines[0]


def test_trainer_cli_refuses_wrong_types_and_too_few_samples(tmp_path):
    from hasel_ssm_ros.interfaces import JOINT_STATE_TYPE
    from hasel_ssm_ros.io.bags import BagWriter, joint_state as bag_joint_state

    talker = '/work/shared/interop_bags/rosbag2_py_test_resources_sqlite3_talker'
    out = tmp_path / 'ff.yaml'
    proc = _trainer_cli(talker, out, '-p', 'input_topic:=/topic', '-p',
                        'output_topic:=/topic')
    assert proc.returncode != 0 and 'sensor_msgs/msg/JointState' in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not out.exists()
    small = tmp_path / 'small'
    with BagWriter(small, storage='sqlite3') as w:
        w.add_topic('/joint_states', JOINT_STATE_TYPE)
        w.add_topic('/muscle_command', JOINT_STATE_TYPE)
        for k in range(30):
            t = 10 ** 9 + k * 10 ** 6
            w.write('/joint_states', t, bag_joint_state(t, ['elbow'], [0.001 * k]))
            w.write('/muscle_command', t + 1, bag_joint_state(
                t, ['elbow_right', 'elbow_left'], [1.0, 0.0], effort=[100.0 * k, 0.0]))
    proc = _trainer_cli(small, out)
    assert proc.returncode != 0 and 'samples' in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not out.exists()
