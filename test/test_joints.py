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
Many joints (issue 13): one graph per joint under its namespace, each with its trainer YAML.

The graph comes up under a namespace, and two joints side by side, from the trainer's params
files; each ``feedforward`` is asked for its ``model`` parameter over the standard
``GetParameters`` service and answers a non-zero reference with the V_ff of its own model.
The launch file is run against stand-ins of ``launch`` / ``launch_ros`` (not installed here)
to check the nodes it would start.
"""

import json
import os
from pathlib import Path
import subprocess
import sys

from conftest import spin_until
from hasel_ssm_interfaces.msg import FeedforwardState
from hasel_ssm_ros import bringup
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.stages import FeedforwardStage
from hasel_ssm_ros.io.files import read_yaml
from hasel_ssm_ros.io.params import write_params_yaml
from hasel_ssm_ros.model.slow_manifold import MODEL_TYPE, SlowManifold
from hasel_ssm_ros.nodes.common import CONTROL_QOS, make_executor
import pytest
from rcl_interfaces.srv import GetParameters
import rclpy
from rclpy.node import Node

ROOT = Path(__file__).resolve().parents[1]
V_MAX = 8000.0
GRAPH = {'layout': 'composed', 'nodes': [
    {'executable': 'joint_sim', 'parameters': {'seed': 1}},
    {'executable': 'reference', 'parameters': {'kind': 'sine', 'amplitude_rad': 0.3,
                                               'frequency_hz': 0.5}},
    {'executable': 'feedforward'},
]}
"""One joint's open feedforward graph: the simulated joint, a sine reference, feedforward."""


def _model(gain):
    return SlowManifold.from_json(json.dumps({
        'coefficients': [0.0, gain, 0.0, 1e-13], 'u_min': -V_MAX, 'u_max': V_MAX,
        'input_unit': 'V', 'output_unit': 'rad'}))


MODELS = {'elbow': _model(1.2e-4), 'wrist': _model(2.4e-4)}


def _trainer_key():
    """Return the trainer's default params file key (config/nodes.yaml = its declaration)."""
    return read_yaml(str(ROOT / 'config' / 'nodes.yaml'), 'nodes')['trainer'][
        'ros__parameters']['params_node_name']


def _model_dir(tmp_path, joints):
    folder = tmp_path / 'models'
    folder.mkdir()
    for joint in joints:
        write_params_yaml(folder / f'{joint}.yaml', _trainer_key(), MODELS[joint])
    return folder


class _Probe(Node):
    """Ask each joint's feedforward for its model; record its V_ff and theta_d."""

    def __init__(self, context, joints):
        super().__init__('probe', context=context)
        self.out = {j: [] for j in joints}
        self.clients_ = {j: self.create_client(GetParameters, f'/{j}/feedforward/get_parameters')
                         for j in joints}
        for j in joints:
            self.create_subscription(FeedforwardState, f'/{j}/{itf.TOPIC_FEEDFORWARD}',
                                     lambda m, j=j: self.out[j].append(m), CONTROL_QOS)


def _check_each_feedforward_has_its_model(ex, probe, joints):
    for joint in joints:
        client = probe.clients_[joint]
        assert spin_until(ex, client.service_is_ready, 30.0), f'/{joint}/feedforward'
        future = client.call_async(GetParameters.Request(names=['model']))
        assert spin_until(ex, future.done, 30.0)
        text = future.result().values[0].string_value
        assert text and SlowManifold.from_json(text).coefficients.tolist() == \
            MODELS[joint].coefficients.tolist(), f'/{joint}/feedforward model: {text[:80]!r}'
    assert spin_until(ex, lambda: all(
        sum(abs(m.theta_d) > 0.05 for m in probe.out[j]) >= 20 for j in joints), 60.0)
    for joint in joints:
        stage = FeedforwardStage(MODELS[joint], V_MAX)
        moving = [m for m in probe.out[joint] if abs(m.theta_d) > 0.05]
        for m in moving:
            assert m.joint_name == joint                     # joint_name set per joint
            assert m.model_type == MODEL_TYPE and m.output_unit == 'rad'
            assert m.v_ff_v != 0.0
            assert m.v_ff_v == pytest.approx(stage.compute(m.theta_d), rel=1e-9)


@pytest.mark.parametrize('joints', [['elbow'], ['elbow', 'wrist']], ids=['one', 'two'])
def test_the_graph_comes_up_per_joint_with_each_feedforward_holding_its_model(
        tmp_path, fresh_domain, joints):
    _, specs = bringup.parse_graph(GRAPH, str(tmp_path))
    specs = bringup.for_joints(specs, joints,
                               bringup.joint_model_files(joints, [str(_model_dir(tmp_path,
                                                                                 joints))]))
    assert sorted({s.namespace for s in specs}) == [f'/{j}' for j in joints]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    try:
        graph = bringup.ComposedGraph(specs, context=context)
        probe = _Probe(context, joints)
        graph.executor.add_node(probe)
        try:
            _check_each_feedforward_has_its_model(graph.executor, probe, joints)
        finally:
            graph.executor.remove_node(probe)
            probe.destroy_node()
            graph.stop()
    finally:
        rclpy.try_shutdown(context=context)


def test_bringup_joints_starts_one_process_per_node_and_joint_from_the_trainers_files(
        tmp_path, fresh_domain):
    joints = ['elbow', 'wrist']
    folder = _model_dir(tmp_path, joints)
    graph_file = tmp_path / 'graph.yaml'
    graph_file.write_text(json.dumps({**GRAPH, 'layout': 'isolated'}))
    files = [str(folder / f'{j}.yaml') for j in joints]       # the list form, in order
    env = dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain))
    proc = subprocess.Popen([sys.executable, '-m', 'hasel_ssm_ros.bringup', str(graph_file),
                             '--joints', 'elbow,wrist', '--model-params', files[0],
                             '--model-params', files[1]], env=env)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    probe = _Probe(context, joints)
    ex = make_executor(context)
    ex.add_node(probe)
    try:
        _check_each_feedforward_has_its_model(ex, probe, joints)
        assert proc.poll() is None
    finally:
        proc.send_signal(2)
        status = proc.wait(30)
        ex.remove_node(probe)
        probe.destroy_node()
        rclpy.try_shutdown(context=context)
    assert status == 0


@pytest.mark.parametrize('text, want', [
    ('[elbow, wrist]', ['elbow', 'wrist']), ('elbow,wrist', ['elbow', 'wrist']),
    (' elbow ', ['elbow']), ('', []), ('[]', []), (['a_1'], ['a_1']),
])
def test_parse_joints(text, want):
    assert bringup.parse_joints(text) == want


@pytest.mark.parametrize('text, why', [
    ('[elbow, elbow]', 'twice'), ('elbow,', "''"), ('[el bow]', 'ROS name token'),
    ('[1st]', 'ROS name token'), ('{a: 1}', 'ROS name token'), ('[a, [b]', 'not a list'),
])
def test_bad_joint_lists_are_refused_naming_the_problem(text, why):
    with pytest.raises(bringup.GraphError, match=None) as info:
        bringup.parse_joints(text)
    assert why in str(info.value)


def test_joint_model_files_a_directory_a_list_or_nothing(tmp_path):
    folder = _model_dir(tmp_path, ['elbow', 'wrist'])
    e, w = str(folder / 'elbow.yaml'), str(folder / 'wrist.yaml')
    assert bringup.joint_model_files(['elbow', 'wrist'], str(folder)) == {'elbow': e, 'wrist': w}
    listed = bringup.joint_model_files(['wrist', 'elbow'], f'[{e}, {w}]')
    assert listed == {'wrist': e, 'elbow': w}                  # in the joints' order
    assert bringup.joint_model_files(['elbow'], e) == {'elbow': e}
    assert bringup.joint_model_files(['elbow', 'wrist'], '') == {'elbow': None, 'wrist': None}
    for joints, paths, why in (
            (['elbow', 'wrist'], e, '1 model params files for 2 joints'),
            (['elbow', 'knee'], str(folder), "joint 'knee'"),
            (['elbow'], str(tmp_path / 'nope.yaml'), 'does not exist')):
        with pytest.raises(bringup.GraphError, match=why):
            bringup.joint_model_files(joints, paths)


def test_for_joints_gives_each_joint_its_namespace_name_and_model_only(tmp_path):
    specs = [bringup.NodeSpec('feedforward'), bringup.NodeSpec('joint_sim', namespace='sim',
                                                               parameters={'joint_name': 'x'})]
    out = bringup.for_joints(specs, ['elbow', 'wrist'], {'elbow': '/m/e.yaml', 'wrist': None})
    assert [(s.executable, s.namespace) for s in out] == [
        ('feedforward', '/elbow'), ('joint_sim', '/elbow/sim'),
        ('feedforward', '/wrist'), ('joint_sim', '/wrist/sim')]
    assert [s.parameters['joint_name'] for s in out] == ['elbow', 'x', 'wrist', 'x']
    args = [s.ros_args() for s in out]
    assert all('/m/e.yaml' in a for a in args[:2]) and not any('/m/e.yaml' in a
                                                               for a in args[2:])
    assert specs[0].namespace is None and specs[0].parameters == {}    # the input unchanged


def test_bringup_cli_refuses_model_params_without_joints_in_one_line(tmp_path, capsys):
    graph_file = tmp_path / 'graph.yaml'
    graph_file.write_text(json.dumps(GRAPH))
    folder = _model_dir(tmp_path, ['elbow'])
    assert bringup.main([str(graph_file), '--model-params', str(folder)]) == 2
    assert bringup.main([str(graph_file), '--joints', 'elbow,wrist', '--model-params',
                         str(folder)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and 'needs --joints' in lines[0] and "'wrist'" in lines[1]


# --------------------------------------------------- the launch file, against stand-ins
def _launched(load, **args):
    """Run the launch file's OpaqueFunction with its defaults and ``args``; the node kwargs."""
    config = {}
    module = load(config)
    description = module.generate_launch_description().args[0]
    config.update({a.args[0]: a.kwargs['default_value'] for a in description
                   if type(a).__name__ == 'DeclareLaunchArgument'})
    assert set(args) <= set(config), set(args) - set(config)
    config.update(args)
    opaque = [a for a in description if type(a).__name__ == 'OpaqueFunction']
    return [a.kwargs for a in opaque[0].kwargs['function'](None)
            if type(a).__name__ in ('Node', 'LifecycleNode')]


def test_the_launch_file_starts_one_graph_per_joint_each_with_its_trainer_yaml(
        tmp_path, launch_module):
    folder = _model_dir(tmp_path, ['elbow', 'wrist'])
    nodes = _launched(launch_module, mode='ff', joints='[elbow, wrist]', model_params=str(folder))
    assert sorted({n['namespace'] for n in nodes}) == ['elbow', 'wrist']
    for joint in ('elbow', 'wrist'):
        mine = [n for n in nodes if n['namespace'] == joint]
        assert {n['executable'] for n in mine} == {'joint_sim', 'clutch_scheduler',
                                                   'safety_supervisor', 'reference',
                                                   'feedforward'}
        assert all({'joint_name': joint} in n['parameters'] for n in mine)
        ff = next(n for n in mine if n['executable'] == 'feedforward')
        assert str(folder / f'{joint}.yaml') in ff['parameters']
        assert not any(str(folder / f'{other}.yaml') in n['parameters'] for n in mine
                       for other in ('elbow', 'wrist') if other != joint)
    # under a namespace, with the list form
    files = f'[{folder / "wrist.yaml"}, {folder / "elbow.yaml"}]'
    nodes = _launched(launch_module, mode='ff', joints='[wrist, elbow]', model_params=files,
                      namespace='arm')
    ff = {n['namespace']: n['parameters'] for n in nodes if n['executable'] == 'feedforward'}
    assert str(folder / 'wrist.yaml') in ff['arm/wrist']
    assert str(folder / 'elbow.yaml') in ff['arm/elbow']
    # no joints: the one-joint graph as before
    nodes = _launched(launch_module, mode='ff+fb', namespace='elbow',
                      model_params=str(folder / 'elbow.yaml'))
    assert {n['namespace'] for n in nodes} == {'elbow'} and len(nodes) == 6
    with pytest.raises(bringup.GraphError, match='1 model params files for 2 joints'):
        _launched(launch_module, mode='ff', joints='[elbow, wrist]',
                  model_params=str(folder / 'elbow.yaml'))
