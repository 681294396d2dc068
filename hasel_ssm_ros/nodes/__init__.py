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
Thin rclpy adapters over the core (the only package layer that imports rclpy).

Each module holds one node class and a ``main()`` (a console script, so ``ros2 run
hasel_ssm_ros <name>`` works after ``colcon build``).  The wire conventions are in
:mod:`hasel_ssm_ros.interfaces`.
"""

from typing import Dict

NODES: Dict[str, tuple] = {
    'joint_sim': ('hasel_ssm_ros.nodes.joint_sim', 'JointSim'),
    'reference': ('hasel_ssm_ros.nodes.reference', 'Reference'),
    'excitation': ('hasel_ssm_ros.nodes.excitation', 'Excitation'),
    'feedforward': ('hasel_ssm_ros.nodes.feedforward', 'Feedforward'),
    'pi_feedback': ('hasel_ssm_ros.nodes.pi_feedback', 'PiFeedback'),
    'clutch_scheduler': ('hasel_ssm_ros.nodes.clutch_scheduler', 'ClutchSchedulerNode'),
    'safety_supervisor': ('hasel_ssm_ros.nodes.safety_supervisor', 'SafetySupervisor'),
    'hardware_bridge': ('hasel_ssm_ros.nodes.hardware_bridge', 'HardwareBridge'),
    'recorder': ('hasel_ssm_ros.nodes.recorder', 'Recorder'),
    'trainer': ('hasel_ssm_ros.nodes.trainer', 'Trainer'),
}
"""
The package's executables: name -> (module, Node class).

:mod:`hasel_ssm_ros.bringup` starts them, :mod:`hasel_ssm_ros.nodes.params_doc` documents
their parameters; a registry of module paths, so importing it imports no node (nor rclpy).
"""
