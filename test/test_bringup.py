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

"""bringup: graph files, the composed layout in-process, the isolated layout over DDS."""

import math
import os
from pathlib import Path
import time

from hasel_ssm_ros import bringup
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.nodes.common import CONTROL_QOS, make_executor
import pytest
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

GRAPH = Path(__file__).resolve().parents[1] / 'config' / 'sim_graph.yaml'


@pytest.mark.parametrize('data, why', [
    ({'nodes': [{'executable': 'nope'}]}, "executable 'nope' is not one of"),
    ({'nodes': []}, 'non-empty list "nodes"'),
    ({'layout': 'mixed', 'nodes': [{'executable': 'joint_sim'}]}, 'layout must be'),
    ({'nodes': [{'executable': 'joint_sim', 'params_file': 'missing.yaml'}]},
     'does not exist'),
    ({'nodes': [{'executable': 'joint_sim', 'parameter': {}}]}, "unknown keys ['parameter']"),
    ({'nodes': [{'executable': 'joint_sim', 'remappings': ['a']}]}, 'must be a mapping'),
])
def test_bad_graph_descriptions_are_refused_naming_the_problem(data, why):
    with pytest.raises(bringup.GraphError, match=None) as info:
        bringup.parse_graph(data, '.', 'g.yaml')
    assert why in str(info.value) and str(info.value).startswith('g.yaml')


def test_bringup_cli_refuses_a_bad_file_with_one_line(tmp_path, capsys):
    bad = tmp_path / 'g.yaml'
    bad.write_text('nodes: [{executable: warp_drive}]\n')
    assert bringup.main([str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'warp_drive' in err


def test_ros_args_of_a_node_spec():
    spec = bringup.NodeSpec('reference', name='ref2', namespace='/elbow',
                            parameters={'kind': 'sine', 'amplitude_rad': 0.2, 'loop': True},
                            remappings={'reference': 'target'})
    args = spec.ros_args()
    assert args[:5] == ['--ros-args', '-r', '__node:=ref2', '-r', '__ns:=/elbow']
    assert '-r' in args and 'reference:=target' in args
    assert "kind:='sine'" in args and 'amplitude_rad:=0.2' in args and 'loop:=true' in args


def test_a_composed_graph_whose_context_was_shut_down_neither_spins_nor_fails_to_stop(
        fresh_domain):
    # a SIGINT before the spin (rclpy's handler shuts the context down) must end it cleanly:
    # the shutdown is checked before the first spin_once, which no executor promises to take,
    # and stop() no longer tries lifecycle transitions it cannot publish (it raised RCLError)
    layout, specs = bringup.load_graph(str(GRAPH))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    graph = bringup.ComposedGraph(specs, context=context)
    sim = graph.node('joint_sim')
    steps = sim.plant.state.time_s
    rclpy.try_shutdown(context=context)
    graph.spin(duration_s=30.0)
    assert sim.plant.state.time_s == steps         # not one timer event ran
    graph.stop()


@pytest.mark.parametrize('fused', [False, True], ids=['composed', 'fused'])
def test_composed_layout_runs_the_shipped_graph(tmp_path, fresh_domain, fused):
    layout, specs = bringup.load_graph(str(GRAPH))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    try:
        graph = bringup.ComposedGraph(specs, context=context, fused=fused)
        sim = graph.node('joint_sim')
        peak = [0.0]

        def done():
            peak[0] = max(peak[0], abs(sim.plant.theta_rad))
            return sim.plant.state.time_s > 2.5

        graph.spin(until=done, duration_s=60.0)
        assert peak[0] > math.radians(8.0)     # the PI moved the joint towards the sine
        graph.stop()
    finally:
        rclpy.try_shutdown(context=context)


SINGLE_GRAPH = GRAPH.parent / 'single_muscle_graph.yaml'


def test_the_single_muscle_graph_tracks_a_stroke_with_the_trainers_params_file(tmp_path):
    import numpy as np
    from hasel_ssm_ros.io.params import write_params_yaml
    from hasel_ssm_ros.model.slow_manifold import SlowManifold
    from hasel_ssm_ros.plant.muscle import SingleMuscle

    # the static map of the simulated muscle, as the trainer would have fitted it
    muscle = SingleMuscle()
    u = np.linspace(0.0, 8000.0, 81)
    s = np.asarray(muscle.actuator.static_stroke_m(u), dtype=float)
    model = SlowManifold.fit([(u, s)], order=7, monotone=True, output_unit='m')
    ff_yaml = write_params_yaml(tmp_path / 'feedforward.yaml', 'feedforward', model)
    args = [str(SINGLE_GRAPH), '--params-file', str(tmp_path / 'missing.yaml')]
    assert bringup.main(args) == 2                      # refused before anything starts
    layout, specs = bringup.load_graph(str(SINGLE_GRAPH))
    for spec in specs:
        spec.extra_params_files = [str(ff_yaml)]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=78)
    try:
        graph = bringup.ComposedGraph(specs, context=context)
        sim, ff = graph.node('joint_sim'), graph.node('feedforward')
        ref = graph.node('reference')
        assert ff.stage.model is not None and ff.stage.model.output_unit == 'm'
        errors = []

        def done():
            if sim.sim_time_s > 2.0:
                k = min(int(round(sim.sim_time_s * 1e3)), len(ref.theta_d) - 1)
                errors.append(abs(ref.theta_d[k] - sim.plant.stroke_m))
            return sim.sim_time_s > 6.0

        graph.spin(until=done, duration_s=120.0)
        graph.stop()
    finally:
        rclpy.try_shutdown(context=context)
    # the stroke follows the 1..5 mm reference: within a millimetre after the first 2 s
    assert len(errors) > 100 and float(np.median(errors)) < 1e-3, np.median(errors)


class _Listener(Node):
    def __init__(self, context):
        super().__init__('listener', context=context)
        self.theta = []
        self.peak_rad = 0.0
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES, self._on_joint, CONTROL_QOS)

    def _on_joint(self, msg):
        self.theta.append(msg.position[0])
        self.peak_rad = max(self.peak_rad, abs(msg.position[0]))


def test_isolated_layout_runs_one_process_per_node_over_dds_and_stops_cleanly():
    _, specs = bringup.load_graph(str(GRAPH))
    env = dict(os.environ, ROS_DOMAIN_ID='81')
    graph = bringup.IsolatedGraph(specs, env=env)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=81)
    listener = _Listener(context)
    ex = make_executor(context)
    ex.add_node(listener)
    graph.start()
    try:
        t0 = time.monotonic()
        # until the loop has closed: on a loaded machine the processes come up seconds apart,
        # so a fixed sample count can end before the last of them joined (CI run of stop 21)
        while time.monotonic() - t0 < 90.0 and not (
                len(listener.theta) >= 4000 and listener.peak_rad > math.radians(3.0)):
            ex.spin_once(timeout_sec=0.05)
            assert graph.poll() is None
    finally:
        statuses = graph.stop()
        ex.remove_node(listener)
        listener.destroy_node()
        rclpy.try_shutdown(context=context)
    assert len(listener.theta) >= 4000                    # joint_sim published over DDS
    assert listener.peak_rad > math.radians(3.0)           # and the loop closed
    assert statuses == [0] * len(specs)                   # SIGINT: every node exits cleanly


def test_read_yaml_names_the_file_in_one_line(tmp_path):
    from hasel_ssm_ros.io.files import read_yaml
    with pytest.raises(ValueError, match=r'^graph file /nonexistent\.yaml: cannot read'):
        read_yaml('/nonexistent.yaml', 'graph file')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('nodes: [\n')
    with pytest.raises(ValueError, match='not valid YAML') as info:
        read_yaml(str(bad), 'graph file')
    assert '\n' not in str(info.value)
    with pytest.raises(bringup.GraphError, match='cannot read'):
        bringup.load_graph(str(tmp_path / 'missing.yaml'))


class _Exited:
    """A child process stand-in: ``poll()`` gives its exit status (None while it runs)."""

    def __init__(self, returncode):
        self.returncode = returncode

    def poll(self):
        return self.returncode


def test_an_isolated_graph_goes_on_when_its_recorder_finished_its_bag_on_a_full_disk(capsys):
    from types import SimpleNamespace

    from hasel_ssm_ros.nodes.recorder import WRITE_ERROR_STATUS
    assert bringup.NONFATAL_EXITS['recorder'] == WRITE_ERROR_STATUS
    graph = bringup.IsolatedGraph.__new__(bringup.IsolatedGraph)      # no processes started
    graph.specs = [SimpleNamespace(executable='recorder'),
                   SimpleNamespace(executable='joint_sim')]
    graph.procs = [_Exited(WRITE_ERROR_STATUS), _Exited(None)]
    graph._said = set()
    assert graph.poll() is None and graph.poll() is None
    assert capsys.readouterr().err.count('recorder exited with status 3') == 1   # said once
    graph.procs[1].returncode = 1
    assert graph.poll() == 'joint_sim exited with status 1'
    graph.procs[0].returncode = 2                      # any other exit of a recorder stops it
    assert graph.poll() == 'recorder exited with status 2'
