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
A fused ff+fb graph driven through random orderings (``hypothesis.stateful``).

The machine spins the real fused graph (simulator, reference, feedforward without a model,
PI, scheduler, supervisor) for random stretches and, in between, deactivates, activates,
pushes or clears the feedforward's model and resets the supervisor, in any order.  Because
the fused layout delivers the safe state to the plant by a direct call, the invariant is
strict: after every step, whenever the supervisor is not passing commands (not active, held
by the no-model interlock, tripped), the plant's command IS the safe state, not "soon".
And on DDS, where another node listens, ``muscle_command`` stamps never go back.
"""

import json

from conftest import next_fresh_domain
from hasel_ssm_interfaces.msg import MuscleCommand
from hasel_ssm_ros import bringup
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.safety import SAFE_COMMAND
from hasel_ssm_ros.control.supervisor import RUNNING
from hasel_ssm_ros.nodes.common import control_qos
from hasel_ssm_ros.nodes.lifecycle import SUCCESS
from hypothesis import event, settings, strategies as st
from hypothesis.stateful import initialize, invariant, rule, RuleBasedStateMachine
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

SAFE = tuple(SAFE_COMMAND)
MODEL_JSON = json.dumps({'coefficients': [0.0, 1.2e-4, 0.0, 1e-13], 'u_min': -8000.0,
                         'u_max': 8000.0, 'input_unit': 'V', 'output_unit': 'rad'})
GRAPH = {'layout': 'fused', 'nodes': [
    {'executable': 'joint_sim', 'parameters': {'seed': 1}},
    {'executable': 'reference', 'parameters': {'kind': 'sine', 'amplitude_rad': 0.3,
                                               'frequency_hz': 0.5}},
    {'executable': 'feedforward'},
    {'executable': 'pi_feedback', 'parameters': {'mode': 'ff+fb', 'kp': 25000.0,
                                                 'ki': 150000.0}},
    {'executable': 'clutch_scheduler', 'parameters': {'mode': 'ff+fb'}},
    {'executable': 'safety_supervisor', 'parameters': {'joint_state_timeout_s': 0.5,
                                                       'command_timeout_s': 0.5}},
]}


class FusedGraphMachine(RuleBasedStateMachine):
    """Random transitions, model pushes and resets on a running fused graph."""

    def __init__(self):
        super().__init__()
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=next_fresh_domain())
        _, specs = bringup.parse_graph(GRAPH)
        self.graph = bringup.ComposedGraph(specs, context=self.context, fused=True)
        self.sim = self.graph.node('joint_sim')
        self.ff = self.graph.node('feedforward')
        self.sup = self.graph.node('safety_supervisor')
        self.listener = Node('listener', context=self.context)
        self.cmds = []        # muscle_command stamps (ns) as the listener got them
        self.listener.create_subscription(
            MuscleCommand, itf.TOPIC_MUSCLE_COMMAND,
            lambda m: self.cmds.append(itf.stamp_to_ns(m.header.stamp.sec,
                                                       m.header.stamp.nanosec)),
            control_qos(100000))
        self.graph.executor.add_node(self.listener)

    def _holding(self):
        return self.sup.lifecycle_state != 'active' or self.sup.sup.state != RUNNING

    @initialize()
    def bring_the_model(self):
        self.set_model(True)
        self.graph.spin(until=lambda: self.sim._command != SAFE, duration_s=5.0)

    @rule(ms=st.integers(1, 150))
    def spin(self, ms):
        self.graph.spin(duration_s=ms / 1000.0)

    @rule()
    def toggle_active(self):
        if self.sup.lifecycle_state == 'active':
            assert self.sup.trigger_deactivate() == SUCCESS
            assert self.sim._command == SAFE      # delivered inside the transition
        else:
            assert self.sup.trigger_activate() == SUCCESS

    @rule(model=st.booleans())
    def set_model(self, model):
        result = self.ff.set_parameters([Parameter('model', value=MODEL_JSON if model
                                                   else '')])[0]
        assert result.successful, result.reason

    @rule()
    def reset(self):
        self.sup._on_reset_service(Trigger.Request(), Trigger.Response())

    @invariant()
    def the_plant_is_safe_whenever_the_supervisor_holds(self):
        event('plant energised' if self.sim._command != SAFE else 'plant safe')
        if self._holding():
            assert self.sim._command == SAFE, (self.sup.lifecycle_state, self.sup.sup.state,
                                               self.sim._command)

    @invariant()
    def commands_on_dds_never_go_back(self):
        assert self.cmds == sorted(self.cmds), 'muscle_command stamps went back'

    def teardown(self):
        self.graph.executor.remove_node(self.listener)
        self.listener.destroy_node()
        self.graph.stop()
        rclpy.try_shutdown(context=self.context)


FusedGraphMachine.TestCase.settings = settings(max_examples=12, stateful_step_count=16,
                                               deadline=None)
test_fused_graph_orderings = FusedGraphMachine.TestCase
