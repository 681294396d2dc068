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

"""``pi_feedback`` publishes a live ``ControllerState`` on ``~/controller_state``."""


from conftest import spin_until
from hasel_ssm_interfaces.msg import (ControllerState, FeedbackState, FeedforwardState,
                                      MuscleCommand)
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.nodes.common import (CONTROL_QOS, feedforward_state, joint_state,
                                        make_executor, muscle_command)
from hasel_ssm_ros.nodes.pi_feedback import PiFeedback
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState


class Bench(Node):
    """Play plant, feedforward and supervisor for one pi_feedback; record what it sends."""

    def __init__(self, context):
        super().__init__('bench', context=context)
        self.js = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
        self.ff = self.create_publisher(FeedforwardState, itf.TOPIC_FEEDFORWARD, CONTROL_QOS)
        self.cmd = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, CONTROL_QOS)
        self.feedback, self.states = [], []
        self.create_subscription(FeedbackState, itf.TOPIC_FEEDBACK, self.feedback.append,
                                 CONTROL_QOS)
        self.create_subscription(ControllerState, '/pi_feedback/controller_state',
                                 self.states.append, CONTROL_QOS)


def test_each_feedback_comes_with_a_controller_state_of_the_same_sample(ros):
    pi = PiFeedback(context=ros, parameter_overrides=[
        Parameter('mode', value='ff+fb'), Parameter('kp', value=1000.0)])
    bench = Bench(ros)
    ex = make_executor(ros)
    for n in (pi, bench):
        ex.add_node(n)
    names = itf.side_names('elbow')
    assert spin_until(ex, lambda: bench.ff.get_subscription_count() >= 1
                      and bench.count_publishers('/pi_feedback/controller_state') >= 1)
    stamps = []

    def each():
        if len(stamps) >= 3:
            return
        stamp = bench.get_clock().now().to_msg()
        bench.cmd.publish(muscle_command(stamp, names, (2500.0, 0.0, 1, 0), (1.0, 0.0)))
        bench.js.publish(joint_state(stamp, ['elbow'], [0.1]))
        spin_until(ex, lambda: pi._raw_theta == 0.1 and pi._applied.V_right_V == 2500.0, 1.0)
        bench.ff.publish(feedforward_state(stamp, 'elbow', 'rad', 0.3, 0.0, 1000.0,
                                           'slow_manifold'))
        stamps.append(stamp)

    assert spin_until(ex, lambda: len(bench.states) >= 3 and len(bench.feedback) >= 3,
                      each=each)
    for fb, state in zip(bench.feedback, bench.states):
        assert state.source_stamp == fb.header.stamp and state.source_stamp in stamps
        assert (state.theta_d_rad, state.theta_rad, state.v_ff_v) == (0.3, 0.1, 1000.0)
        assert state.theta_filtered_rad == fb.theta_filtered and state.v_fb_v == fb.v_fb_v
        assert fb.error == pytest.approx(0.3 - fb.theta_filtered) and fb.output_unit == 'rad'
        assert state.v_fb_v > 0.0                                # theta_d > theta: it pushes
        assert (state.v_right_v, state.v_left_v) == (2500.0, 0.0)
        assert (state.clutch_right, state.clutch_left, state.mode) == (1, 0, 'ff+fb')
    for n in (pi, bench):
        ex.remove_node(n)
        n.destroy_node()
