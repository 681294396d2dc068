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
from hasel_ssm_ros.io.training import read_params_yaml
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
        {'executable': 'safety_supervisor'},
        {'executable': 'recorder', 'parameters': {'bag': str(bag), 'mode': 'open_loop'}},
    ]})[1]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=85)
    try:
        graph = bringup.ComposedGraph(specs, context=context)
        sim = graph.node('joint_sim')
        graph.spin(until=lambda: sim.plant.state.time_s >= 14.0, duration_s=120.0)
        received = dict(graph.node('recorder').received)
        graph.stop()                                  # destroys the recorder: bag closed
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
    assert model.input_unit == 'V' and model.output_unit == 'rad' and model.order == 7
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
    rclpy.init(context=context, domain_id=87)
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
        assert ff.stage.model.to_dict() == json.loads(trainer.get_parameter('model').value)
        refused = trainer.set_parameters([Parameter('model', value='{}')])[0]
        assert not refused.successful and 'read-only' in refused.reason
        for n in (ff, trainer):
            ex.remove_node(n)
            n.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
