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
The launch file's lifecycle wiring, with ``launch`` / ``launch_ros`` stand-ins.

``launch`` is not installed here: these stand-ins record what the launch file builds (the
classes it calls, with their arguments), so the test checks that ``safety_supervisor`` is a
``LifecycleNode`` with ``autostart: false`` whose *configure* is emitted at start and whose
*activate* is emitted when it reaches *inactive* (the real API's names and arguments, as
launch_ros documents them; a real ``ros2 launch`` is the colcon route's).
"""

from hasel_ssm_ros.bringup import GraphError
from lifecycle_msgs.msg import Transition
import pytest

CONFIG = {'mode': 'ff+fb', 'namespace': 'elbow', 'joints': '', 'model_params': '',
          'gains_params': '', 'params_file': '', 'plant': 'sim', 'hardware_params': '',
          'realtime_priority': '', 'lock_memory': ''}


def test_the_supervisor_is_a_lifecycle_node_the_launch_configures_then_activates(
        launch_module):
    module = launch_module(CONFIG)
    actions = module._nodes(None)
    kinds = [type(a).__name__ for a in actions]
    nodes = [a for a in actions if type(a).__name__ == 'LifecycleNode']
    assert len(nodes) == 1
    sup = nodes[0]
    assert sup.kwargs['executable'] == 'safety_supervisor'
    assert sup.kwargs['name'] == 'safety_supervisor' and sup.kwargs['namespace'] == 'elbow'
    params = {k: v for d in sup.kwargs['parameters'] if isinstance(d, dict) for k, v in d.items()}
    assert params['autostart'] is False and params['limits_peer'] == 'pi_feedback'
    # the handler is registered before the node starts, the configure event after it
    i_handler, i_node = kinds.index('RegisterEventHandler'), actions.index(sup)
    emits = [a for a in actions if type(a).__name__ == 'EmitEvent']
    assert i_handler < i_node < actions.index(emits[0])
    configure = emits[0].kwargs['event']
    assert configure.kwargs['transition_id'] == Transition.TRANSITION_CONFIGURE
    assert configure.kwargs['lifecycle_node_matcher'] == ('matches', sup)
    handler = actions[i_handler].args[0]
    assert handler.kwargs['target_lifecycle_node'] is sup
    assert handler.kwargs['goal_state'] == 'inactive'
    activate = handler.kwargs['entities'][0].kwargs['event']
    assert activate.kwargs['transition_id'] == Transition.TRANSITION_ACTIVATE
    assert activate.kwargs['lifecycle_node_matcher'] == ('matches', sup)
    # the other nodes stay plain nodes
    plain = {a.kwargs['executable'] for a in actions if type(a).__name__ == 'Node'}
    assert plain == {'joint_sim', 'clutch_scheduler', 'reference', 'feedforward',
                     'pi_feedback'}


def test_open_loop_has_the_managed_supervisor_too_without_a_peer(launch_module):
    module = launch_module({**CONFIG, 'mode': 'open_loop'})
    actions = module._nodes(None)
    sup = [a for a in actions if type(a).__name__ == 'LifecycleNode'][0]
    params = {k: v for d in sup.kwargs['parameters'] if isinstance(d, dict) for k, v in d.items()}
    assert params['limits_peer'] == '' and params['autostart'] is False
    assert 'excitation' in {a.kwargs['executable'] for a in actions
                            if type(a).__name__ == 'Node'}


def _managed_steps(actions, node):
    """Return (configure, activate) transition ids the launch emits for the managed ``node``."""
    emits = [a.kwargs['event'] for a in actions if type(a).__name__ == 'EmitEvent'
             and a.kwargs['event'].kwargs['lifecycle_node_matcher'] == ('matches', node)]
    handlers = [a.args[0] for a in actions if type(a).__name__ == 'RegisterEventHandler'
                and a.args[0].kwargs['target_lifecycle_node'] is node]
    return ([e.kwargs['transition_id'] for e in emits],
            [h.kwargs['entities'][0].kwargs['event'].kwargs['transition_id'] for h in handlers])


def test_plant_hardware_starts_the_managed_bridge_with_its_params_instead_of_joint_sim(
        launch_module, tmp_path):
    device = tmp_path / 'rig.yaml'
    device.write_text('/**/hardware_bridge:\n  ros__parameters: {device_host: 10.0.0.7}\n')
    module = launch_module({**CONFIG, 'plant': 'hardware', 'hardware_params': str(device)})
    actions = module._nodes(None)
    managed = {a.kwargs['executable']: a for a in actions
               if type(a).__name__ == 'LifecycleNode'}
    assert set(managed) == {'hardware_bridge', 'safety_supervisor'}
    bridge = managed['hardware_bridge']
    assert bridge.kwargs['namespace'] == 'elbow'
    assert str(device) in bridge.kwargs['parameters']
    assert {'autostart': False} in bridge.kwargs['parameters']
    assert _managed_steps(actions, bridge) == ([Transition.TRANSITION_CONFIGURE],
                                               [Transition.TRANSITION_ACTIVATE])
    plain = {a.kwargs['executable'] for a in actions if type(a).__name__ == 'Node'}
    assert 'joint_sim' not in plain and 'clutch_scheduler' in plain


def test_many_joints_on_hardware_get_one_device_file_each_and_a_wrong_count_is_refused(
        launch_module, tmp_path):
    for joint in ('elbow', 'wrist'):
        (tmp_path / f'{joint}.yaml').write_text('{}\n')
    config = {**CONFIG, 'namespace': '', 'joints': '[elbow, wrist]', 'plant': 'hardware',
              'hardware_params': str(tmp_path)}
    actions = launch_module(config)._nodes(None)
    bridges = [a for a in actions if type(a).__name__ == 'LifecycleNode'
               and a.kwargs['executable'] == 'hardware_bridge']
    assert {b.kwargs['namespace']: str(tmp_path / f"{b.kwargs['namespace']}.yaml") in
            b.kwargs['parameters'] for b in bridges} == {'elbow': True, 'wrist': True}
    config['hardware_params'] = str(tmp_path / 'elbow.yaml')
    with pytest.raises(GraphError, match=r'^1 hardware params files for 2 joints'):
        launch_module(config)._nodes(None)


def test_an_unknown_plant_is_refused_naming_the_argument(launch_module):
    with pytest.raises(ValueError, match=r"^plant:='rig': expected one of sim, hardware$"):
        launch_module({**CONFIG, 'plant': 'rig'})._nodes(None)


def test_realtime_arguments_reach_every_node_and_bad_ones_are_refused(launch_module):
    actions = launch_module({**CONFIG, 'realtime_priority': '50', 'lock_memory': 'true'})._nodes(
        None)
    nodes = [a for a in actions if type(a).__name__ in ('Node', 'LifecycleNode')]
    assert len(nodes) == 6
    for node in nodes:
        assert {'realtime_priority': 50, 'lock_memory': True} in node.kwargs['parameters']
    unset = launch_module(CONFIG)._nodes(None)
    assert not any('realtime_priority' in d for a in unset if hasattr(a, 'kwargs')
                   for d in a.kwargs.get('parameters', []) if isinstance(d, dict))
    for bad in ('100', 'high', '-1'):
        with pytest.raises(ValueError, match=rf"^realtime_priority:='{bad}': expected an int"):
            launch_module({**CONFIG, 'realtime_priority': bad})._nodes(None)
    with pytest.raises(ValueError, match=r"^lock_memory:='yes': expected 'true' or 'false'"):
        launch_module({**CONFIG, 'lock_memory': 'yes'})._nodes(None)
