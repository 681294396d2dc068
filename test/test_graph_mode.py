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

"""bringup tells the safety supervisor the graph's controller mode (the no-model interlock)."""

from pathlib import Path

from hasel_ssm_ros import bringup
from hypothesis import given, settings, strategies as st
import pytest
import rclpy
from rclpy.node import Node
import yaml

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def _supervisor_modes(specs):
    return {bringup.node_fqn(s): s.parameters.get('mode') for s in specs
            if s.executable == 'safety_supervisor'}


def _graph(*nodes, **extra):
    return {'nodes': [dict(n) for n in nodes], **extra}


SUP = {'executable': 'safety_supervisor'}


@pytest.mark.parametrize('nodes, want', [
    ([{'executable': 'pi_feedback', 'parameters': {'mode': 'fb'}},
      {'executable': 'clutch_scheduler', 'parameters': {'mode': 'fb'}}, SUP], 'fb'),
    ([{'executable': 'clutch_scheduler', 'parameters': {'mode': 'ff'}}, SUP], 'ff'),
    ([{'executable': 'clutch_scheduler', 'parameters': {'mode': 'open_loop'}}, SUP],
     'open_loop'),
    # nothing sets it: the controllers' declared default, ff+fb
    ([{'executable': 'clutch_scheduler'}, {'executable': 'pi_feedback'}, SUP], 'ff+fb'),
    # no controller in the graph: the supervisor is not told (no interlock)
    ([{'executable': 'joint_sim'}, SUP], None),
])
def test_the_supervisor_gets_the_controllers_mode(nodes, want):
    _, specs = bringup.parse_graph(_graph(*nodes))
    assert _supervisor_modes(bringup.with_graph_mode(specs)) == {'/safety_supervisor': want}


def test_a_mode_the_graph_sets_for_the_supervisor_wins(tmp_path):
    ctl = {'executable': 'clutch_scheduler', 'parameters': {'mode': 'ff'}}
    _, specs = bringup.parse_graph(_graph(ctl, {'executable': 'safety_supervisor',
                                                'parameters': {'mode': ''}}))
    assert _supervisor_modes(bringup.with_graph_mode(specs)) == {'/safety_supervisor': ''}
    pfile = tmp_path / 'sup.yaml'
    pfile.write_text(yaml.safe_dump({'/**/safety_supervisor': {'ros__parameters': {
        'mode': 'fb'}}}))
    _, specs = bringup.parse_graph(_graph(ctl, {'executable': 'safety_supervisor',
                                                'params_file': 'sup.yaml'}), str(tmp_path))
    out = bringup.with_graph_mode(specs)
    assert 'mode' not in out[1].parameters and bringup.parameter_value(out[1], 'mode') == 'fb'


def test_conflicting_modes_are_refused_naming_the_nodes(tmp_path, capsys):
    graph = _graph({'executable': 'pi_feedback', 'parameters': {'mode': 'fb'}},
                   {'executable': 'clutch_scheduler', 'parameters': {'mode': 'ff+fb'}}, SUP)
    _, specs = bringup.parse_graph(graph)
    with pytest.raises(bringup.GraphError) as info:
        bringup.with_graph_mode(specs)
    msg = str(info.value)
    assert "/pi_feedback 'fb'" in msg and "/clutch_scheduler 'ff+fb'" in msg
    assert 'disagree on mode' in msg
    path = tmp_path / 'g.yaml'
    path.write_text(yaml.safe_dump(graph))
    for layout in bringup.LAYOUTS:                    # refused before anything starts
        assert bringup.main([str(path), '--layout', layout]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and 'disagree on mode' in err


def test_each_joint_gets_its_own_namespace_mode(tmp_path):
    pfile = tmp_path / 'wrist.yaml'      # the wrist's controllers run fb, the elbow's ff+fb
    pfile.write_text(yaml.safe_dump({'/wrist/clutch_scheduler': {'ros__parameters': {
        'mode': 'fb'}}, '/wrist/pi_feedback': {'ros__parameters': {'mode': 'fb'}}}))
    _, specs = bringup.parse_graph(_graph({'executable': 'clutch_scheduler'},
                                          {'executable': 'pi_feedback'}, SUP,
                                          params_file='wrist.yaml'), str(tmp_path))
    specs = bringup.for_joints(specs, ['elbow', 'wrist'])
    assert _supervisor_modes(bringup.with_graph_mode(specs)) == {
        '/elbow/safety_supervisor': 'ff+fb', '/wrist/safety_supervisor': 'fb'}


@pytest.mark.parametrize('name, want', [('sim_graph.yaml', 'fb'),
                                        ('single_muscle_graph.yaml', 'ff+fb')])
def test_the_shipped_graphs_tell_the_supervisor_their_mode(name, want):
    _, specs = bringup.load_graph(str(CONFIG / name))
    assert set(_supervisor_modes(bringup.with_graph_mode(specs)).values()) == {want}
    _, specs = bringup.load_graph(str(CONFIG / name))
    specs = bringup.for_joints(specs, ['elbow', 'wrist'])
    assert set(_supervisor_modes(bringup.with_graph_mode(specs)).values()) == {want}


_KEYS = ['/**', '**', 'probe', '/probe', '/**/probe', '/elbow/probe', '/elbow/*', '/wrist/**',
         'other']


@settings(max_examples=100, deadline=None)
@given(files=st.lists(st.lists(st.tuples(st.sampled_from(_KEYS),
                                         st.sampled_from(['a', 'b', 'c'])),
                               max_size=4), max_size=3),
       minus_p=st.one_of(st.none(), st.sampled_from(['p1', 'p2'])),
       namespace=st.sampled_from([None, '/elbow', '/wrist/inner']))
def test_parameter_value_resolves_as_rcl_does(tmp_path_factory, files, minus_p, namespace):
    folder = tmp_path_factory.mktemp('p')
    paths = []
    for i, sections in enumerate(files):
        data = {}
        for key, value in sections:
            data.setdefault(key, {'ros__parameters': {}})['ros__parameters']['mode'] = value
        path = folder / f'{i}.yaml'
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        paths.append(str(path))
    spec = bringup.NodeSpec('reference', name='probe', namespace=namespace,
                            parameters={} if minus_p is None else {'mode': minus_p},
                            graph_params_file=paths[0] if paths else None,
                            extra_params_files=paths[1:])
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=0)
    try:
        node = Node('reference', cli_args=spec.ros_args(), context=context)
        node.declare_parameter('mode', 'unset')
        real = node.get_parameter('mode').value
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    assert bringup.parameter_value(spec, 'mode', 'unset') == real
