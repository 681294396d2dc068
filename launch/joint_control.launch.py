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
Launch the simulated joint and its controller on a real ROS 2 Jazzy install.

    ros2 launch hasel_ssm_ros joint_control.launch.py mode:=ff+fb \
        model_params:=/path/feedforward_model.yaml namespace:=elbow

``mode`` is ff, fb, ff+fb or open_loop (open_loop starts ``excitation`` instead of the
controllers, for forced-response recordings); ``model_params`` is the params YAML the trainer
writes (needed for ff and ff+fb); ``gains_params`` an optional params YAML for pi_feedback;
``params_file`` (optional) is given to every node first: a ``/**:`` section there (the shared
limits, see config/nodes.yaml) is the same in all of them.  Keep node-name sections out of it:
they would beat the launch's own parameter dicts (rcl precedence).
``safety_supervisor`` is a managed node (``launch_ros`` ``LifecycleNode``, ``autostart:
false``): the launch emits *configure* when it starts and *activate* when it reaches
*inactive*; until then it sends the plant the safe state.
The same graph can be started without ``launch`` by ``bringup`` (see config/sim_graph.yaml).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition


def _managed(name, **kwargs):
    """Return a LifecycleNode of ``name`` and the actions that configure and activate it."""
    node = LifecycleNode(executable=name, name=name, **kwargs)
    activate = RegisterEventHandler(OnStateTransition(
        target_lifecycle_node=node, start_state='configuring', goal_state='inactive',
        entities=[EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                              transition_id=Transition.TRANSITION_ACTIVATE))]))
    configure = EmitEvent(event=ChangeState(lifecycle_node_matcher=matches_action(node),
                                            transition_id=Transition.TRANSITION_CONFIGURE))
    return [activate, node, configure]


def _nodes(context):
    mode = LaunchConfiguration('mode').perform(context)
    ns = LaunchConfiguration('namespace').perform(context)
    model = LaunchConfiguration('model_params').perform(context)
    gains = LaunchConfiguration('gains_params').perform(context)
    shared = LaunchConfiguration('params_file').perform(context)
    first = [shared] if shared else []
    common = {'package': 'hasel_ssm_ros', 'namespace': ns, 'output': 'screen'}
    nodes = [Node(executable='joint_sim', parameters=first, **common),
             Node(executable='clutch_scheduler', parameters=first + [{'mode': mode}],
                  **common),
             # the supervisor checks pi_feedback's limits when there is one; the launch drives
             # its lifecycle (configure, then activate once inactive)
             *_managed('safety_supervisor', parameters=first + [
                 {'limits_peer': 'pi_feedback' if mode in ('fb', 'ff+fb') else '',
                  'autostart': False}], **common)]
    if mode == 'open_loop':
        nodes.append(Node(executable='excitation', parameters=first, **common))
        return nodes
    nodes.append(Node(executable='reference', parameters=first, **common))
    if mode in ('ff', 'ff+fb'):
        nodes.append(Node(executable='feedforward', parameters=first + ([model] if model
                                                                        else []), **common))
    if mode in ('fb', 'ff+fb'):
        params = first + [{'mode': mode}] + ([gains] if gains else [])
        nodes.append(Node(executable='pi_feedback', parameters=params, **common))
    return nodes


def generate_launch_description():
    """Return the launch description (arguments: mode, namespace, model/gains params)."""
    return LaunchDescription([
        DeclareLaunchArgument('mode', default_value='ff+fb',
                              description='ff, fb, ff+fb or open_loop'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the whole joint'),
        DeclareLaunchArgument('model_params', default_value='',
                              description='trainer params YAML for feedforward'),
        DeclareLaunchArgument('gains_params', default_value='',
                              description='params YAML for pi_feedback (gains)'),
        DeclareLaunchArgument('params_file', default_value='',
                              description='params YAML given to every node first (a /**: '
                              'section: the shared limits); empty = the nodes defaults'),
        OpaqueFunction(function=_nodes),
    ])
