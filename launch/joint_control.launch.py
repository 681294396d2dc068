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
``plant`` is sim (``joint_sim``, the default) or hardware (``hardware_bridge`` to the rig's DAQ
instead; ``hardware_params`` is a params YAML for it: ``device_host``, ``device_port``, ...).
``safety_supervisor`` and ``hardware_bridge`` are managed nodes (``launch_ros``
``LifecycleNode``, ``autostart: false``): the launch emits *configure* when each starts and
*activate* when it reaches *inactive*; until then the supervisor sends the plant the safe
state, and the bridge (configure opens the socket and waits for the device's hello) sends the
device nothing.
The same graph can be started without ``launch`` by ``bringup`` (see config/sim_graph.yaml).

Many joints: ``joints:=[elbow, wrist]`` starts the graph once per joint, under the namespace
``<joint>`` (inside ``namespace`` when that is set), with ``joint_name`` set to the joint;
``model_params`` is then a directory holding the trainer's ``<joint>.yaml`` for every joint or
a list ``[elbow.yaml, wrist.yaml]`` in the joints' order (the trainer writes
``/**/feedforward:``, which applies under any namespace); with ``plant:=hardware``,
``hardware_params`` is likewise a directory of ``<joint>.yaml`` or a list, one device per joint.
``bringup --joints`` does the same for the simulated joint.

Real time: ``realtime_priority:=50 lock_memory:=true`` gives every node those parameters
(SCHED_FIFO on all the threads of each node's process, locked memory; see
``hasel_ssm_ros.nodes.realtime``; without the privilege each node warns and runs normally).
"""

from hasel_ssm_ros.bringup import joint_model_files, parse_joints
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
    plant = LaunchConfiguration('plant').perform(context)
    if plant not in PLANTS:
        raise ValueError(f'plant:={plant!r}: expected one of {", ".join(PLANTS)}')
    hardware = LaunchConfiguration('hardware_params').perform(context)
    first = ([shared] if shared else []) + _realtime(
        LaunchConfiguration('realtime_priority').perform(context),
        LaunchConfiguration('lock_memory').perform(context))
    joints = parse_joints(LaunchConfiguration('joints').perform(context))
    if not joints:
        return _joint_nodes(mode, ns, model, gains, first, _plant(plant, hardware))
    models = joint_model_files(joints, model)
    devices = joint_model_files(joints, hardware, what='hardware params')
    nodes = []
    for joint in joints:
        nodes += _joint_nodes(mode, f'{ns.rstrip("/")}/{joint}' if ns else joint,
                              models[joint] or '', gains, first + [{'joint_name': joint}],
                              _plant(plant, devices[joint] or ''))
    return nodes


PLANTS = ('sim', 'hardware')


def _realtime(priority, lock):
    """Return the parameter dicts of ``realtime_priority:=P lock_memory:=true`` (none if unset)."""
    params = {}
    if priority != '':
        try:
            params['realtime_priority'] = int(priority)
        except ValueError:
            params['realtime_priority'] = -1
        if not 0 <= params['realtime_priority'] <= 99:
            raise ValueError(f'realtime_priority:={priority!r}: expected an int in 0..99 '
                             '(0 = normal scheduling)')
    if lock not in ('', 'true', 'false'):
        raise ValueError(f"lock_memory:={lock!r}: expected 'true' or 'false'")
    if lock:
        params['lock_memory'] = lock == 'true'
    return [params] if params else []


def _plant(plant, hardware):
    """Return ``make(common, first) -> actions``: joint_sim, or the managed hardware_bridge."""
    def make(common, first):
        if plant == 'hardware':
            return _managed('hardware_bridge', parameters=first + ([hardware] if hardware else [])
                            + [{'autostart': False}], **common)
        return [Node(executable='joint_sim', parameters=first, **common)]
    return make


def _joint_nodes(mode, ns, model, gains, first, plant_nodes):
    common = {'package': 'hasel_ssm_ros', 'namespace': ns, 'output': 'screen'}
    nodes = [*plant_nodes(common, first),
             Node(executable='clutch_scheduler', parameters=first + [{'mode': mode}],
                  **common),
             # the supervisor checks pi_feedback's limits when there is one, and in ff modes
             # holds the safe state while feedforward has no model; the launch drives its
             # lifecycle (configure, then activate once inactive)
             *_managed('safety_supervisor', parameters=first + [
                 {'limits_peer': 'pi_feedback' if mode in ('fb', 'ff+fb') else '',
                  'mode': mode, 'autostart': False}], **common)]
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
    """Return the launch description (arguments: mode, namespace, joints, params files)."""
    return LaunchDescription([
        DeclareLaunchArgument('mode', default_value='ff+fb',
                              description='ff, fb, ff+fb or open_loop'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the whole joint'),
        DeclareLaunchArgument('joints', default_value='',
                              description='joints, one graph and namespace each: [elbow, '
                              'wrist]; empty = one joint under namespace'),
        DeclareLaunchArgument('model_params', default_value='',
                              description='trainer params YAML for feedforward; with joints: '
                              'a directory of <joint>.yaml or a list, one per joint'),
        DeclareLaunchArgument('gains_params', default_value='',
                              description='params YAML for pi_feedback (gains)'),
        DeclareLaunchArgument('plant', default_value='sim',
                              description='sim (joint_sim) or hardware (hardware_bridge)'),
        DeclareLaunchArgument('hardware_params', default_value='',
                              description='params YAML for hardware_bridge (device_host, '
                              'device_port, ...)'),
        DeclareLaunchArgument('realtime_priority', default_value='',
                              description='SCHED_FIFO priority 1..99 of every node (0 = '
                              "normal; empty = the nodes' own realtime_priority)"),
        DeclareLaunchArgument('lock_memory', default_value='',
                              description="true: every node locks its memory (empty = the "
                              "nodes' own lock_memory)"),
        DeclareLaunchArgument('params_file', default_value='',
                              description='params YAML given to every node first (a /**: '
                              'section: the shared limits); empty = the nodes defaults'),
        OpaqueFunction(function=_nodes),
    ])
