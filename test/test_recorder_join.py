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

"""The recorder joins the typed reference and feedback into its ControllerState records."""

import time

from conftest import spin_until
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.io.bags import read_messages, read_topic_series
from hasel_ssm_ros.nodes.common import (CONTROL_QOS, feedback_state, joint_reference,
                                        joint_state, make_executor, message_class,
                                        muscle_command)
from hasel_ssm_ros.nodes.recorder import Recorder
from rclpy.node import Node
from rclpy.parameter import Parameter

TOPICS = (itf.TOPIC_JOINT_STATES, itf.TOPIC_REFERENCE, itf.TOPIC_FEEDBACK,
          itf.TOPIC_MUSCLE_COMMAND)


def test_controller_state_records_take_theta_d_from_the_reference_and_v_fb_from_feedback(
        ros, tmp_path):
    bag = tmp_path / 'bag'
    rec = Recorder(context=ros, parameter_overrides=[
        Parameter('bag', value=str(bag)), Parameter('mode', value='fb'),
        Parameter('topics', value=list(TOPICS))])
    bench = Node('bench', context=ros)
    pubs = {t: bench.create_publisher(message_class(t), t, CONTROL_QOS) for t in TOPICS}
    ex = make_executor(ros)
    for n in (rec, bench):
        ex.add_node(n)
    assert spin_until(ex, lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()))
    names = itf.side_names('elbow')
    n = 5
    for k in range(n):
        stamp = bench.get_clock().now().to_msg()
        pubs[itf.TOPIC_REFERENCE].publish(joint_reference(stamp, 'elbow', 'rad', 0.1 + k,
                                                          0.5))
        pubs[itf.TOPIC_JOINT_STATES].publish(joint_state(stamp, ['elbow'], [0.01 * k]))
        pubs[itf.TOPIC_FEEDBACK].publish(feedback_state(stamp, 'elbow', 'rad', 0.02 * k,
                                                        0.1 + k - 0.02 * k, 10.0 * k))
        pubs[itf.TOPIC_MUSCLE_COMMAND].publish(muscle_command(stamp, names,
                                                              (100.0 + k, 0.0, 1, 0)))
        time.sleep(0.002)
    assert spin_until(ex, lambda: rec.received['/controller_state'] >= n)
    ex.remove_node(rec)
    rec.destroy_node()                                       # closes the bag
    states = [m for _, m in read_messages(bag, '/controller_state')]
    assert len(states) == n and rec.undecodable == 0
    for k, state in enumerate(sorted(states, key=lambda m: m.v_right_v)):
        assert state.theta_d_rad == 0.1 + k                  # the reference's position
        assert (state.theta_rad, state.theta_filtered_rad) == (0.01 * k, 0.02 * k)
        assert (state.v_ff_v, state.v_fb_v, state.v_right_v) == (0.0, 10.0 * k, 100.0 + k)
        assert state.mode == 'fb'
    # the typed topics are in the bag as sent
    ref = read_topic_series(bag, itf.TOPIC_REFERENCE)
    assert ref.msgtype == itf.JOINT_REFERENCE_TYPE and ref.joint_name == 'elbow'
    assert ref.fields['position'].tolist() == [0.1 + k for k in range(n)]
    fb = read_topic_series(bag, itf.TOPIC_FEEDBACK)
    assert fb.msgtype == itf.FEEDBACK_STATE_TYPE
    assert fb.fields['v_fb_v'].tolist() == [10.0 * k for k in range(n)]
    ex.remove_node(bench)
    bench.destroy_node()
