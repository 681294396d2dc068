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

from lifecycle_msgs.msg import Transition

CONFIG = {'mode': 'ff+fb', 'namespace': 'elbow', 'joints': '', 'model_params': '',
          'gains_params': '', 'params_file': ''}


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
