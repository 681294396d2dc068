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

"""The reference's velocity and the rate-aware feedforward node, over the real rclpy."""

import json

from conftest import spin_until
from hasel_ssm_interfaces.msg import JointReference
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.model.rate_aware import RateAwareModel
from hasel_ssm_ros.model.slow_manifold import SlowManifold
from hasel_ssm_ros.nodes.common import (CONTROL_QOS, joint_reference, joint_state, make_executor,
                                        message_class, muscle_command)
from hasel_ssm_ros.nodes.feedforward import Feedforward
from hasel_ssm_ros.nodes.reference import Reference
from hasel_ssm_ros.nodes.trainer import Trainer
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState


class Player(Node):
    """Publish joint states and references; record feedforward and reference messages."""

    def __init__(self, context):
        super().__init__('player', context=context)
        self.js = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
        self.ref = self.create_publisher(JointReference, itf.TOPIC_REFERENCE, CONTROL_QOS)
        self.out = {itf.TOPIC_FEEDFORWARD: [], itf.TOPIC_REFERENCE: []}
        for topic in self.out:
            self.create_subscription(message_class(topic), topic,
                                     lambda m, t=topic: self.out[t].append(m), CONTROL_QOS)

    def stamp(self):
        return self.get_clock().now().to_msg()


def _linear_rate_aware():
    sm = SlowManifold(np.array([0.0, 1e-4]), -8000.0, 8000.0, 'V', 'rad')
    return RateAwareModel(sm, [0.2])


def test_reference_publishes_its_rate_equal_to_the_difference_of_its_positions(ros):
    rate_hz = 200.0
    ref = Reference(context=ros, parameter_overrides=[
        Parameter('rate_hz', value=rate_hz), Parameter('duration_s', value=1.0),
        Parameter('knot_spacing_s', value=0.3), Parameter('amplitude_rad', value=0.5),
        Parameter('seed', value=7)])
    player = Player(ros)
    ex = make_executor(ros)
    ex.add_node(ref)
    ex.add_node(player)
    msgs = player.out[itf.TOPIC_REFERENCE]
    assert spin_until(ex, lambda: ref.finished and len(msgs) > 40, 10.0), len(msgs)
    held = len(msgs)
    assert spin_until(ex, lambda: len(msgs) > held + 2)       # messages after the end
    theta = np.array(ref.theta_d)
    fd = np.gradient(theta, 1.0 / rate_hz)
    scale = np.max(np.abs(fd))
    checked = 0
    for m in msgs:
        assert m.joint_name == 'elbow' and m.output_unit == 'rad'
        k = int(np.flatnonzero(theta == m.position)[0])
        if 0 < k < theta.size - 1:
            assert abs(m.velocity - fd[k]) < 0.03 * scale, (k, m.velocity, fd[k])
            checked += 1
    assert checked > 20
    # once the last value is held, the rate is 0
    last = msgs[-1]
    assert last.position == theta[-1] and last.velocity == 0.0
    for n in (ref, player):
        ex.remove_node(n)
        n.destroy_node()


def test_feedforward_with_a_rate_aware_model_uses_the_reference_velocity(ros):
    model = _linear_rate_aware()
    ff = Feedforward(context=ros, parameter_overrides=[
        Parameter('model', value=model.to_json())])
    player = Player(ros)
    ex = make_executor(ros)
    ex.add_node(ff)
    ex.add_node(player)
    out = player.out[itf.TOPIC_FEEDFORWARD]
    spin_until(ex, lambda: player.js.get_subscription_count() >= 1
               and player.ref.get_subscription_count() >= 1, 2.0)

    def answer(position, velocity=0.0):
        player.ref.publish(joint_reference(player.stamp(), 'elbow', 'rad', position, velocity))
        spin_until(ex, lambda: ff._reference == (position, velocity))
        n = len(out)
        player.js.publish(joint_state(player.stamp(), ['elbow'], [0.0]))
        assert spin_until(ex, lambda: len(out) > n)
        return out[-1].v_ff_v

    assert answer(0.1, 0.5) == pytest.approx(2000.0)         # g^-1(0.1 + 0.2 * 0.5)
    assert answer(0.1, -0.5) == pytest.approx(0.0)
    assert answer(0.1) == pytest.approx(1000.0)              # a set point (rate 0): static
    # a non-finite velocity is refused and counted; the last good reference stays
    before = ff.reject.total
    player.ref.publish(joint_reference(player.stamp(), 'elbow', 'rad', 0.3, float('nan')))
    assert spin_until(ex, lambda: ff.reject.total > before)
    assert ff._reference == (0.1, 0.0)
    # a bad rate-aware model is refused as a whole: the one in force stays
    bad = dict(model.to_dict(), tau_coefficients=[-1.0])
    result = ff.set_parameters([Parameter('model', value=json.dumps(bad))])[0]
    assert not result.successful and 'tau' in result.reason
    assert ff.stage.model is not None and ff.stage.model.tau(0.0) == 0.2
    # a static SM put in force at run time ignores the rate
    result = ff.set_parameters([Parameter('model', value=model.slow_manifold.to_json())])[0]
    assert result.successful, result.reason
    assert ff.wait_for_model(5.0) and isinstance(ff.stage.model, SlowManifold)
    assert answer(0.1, 0.5) == pytest.approx(1000.0)
    for n in (ff, player):
        ex.remove_node(n)
        n.destroy_node()


def test_trainer_model_type_is_checked_at_start_up_and_when_set(ros):
    with pytest.raises(ValueError, match='model_type'):
        Trainer(context=ros, parameter_overrides=[Parameter('model_type', value='lag')])
    node = Trainer(context=ros, parameter_overrides=[Parameter('model_type',
                                                               value='rate_aware')])
    assert node.model_type == 'rate_aware'
    result = node.set_parameters([Parameter('model_type', value='bogus')])[0]
    assert not result.successful and 'model_type' in result.reason
    assert node.get_parameter('model_type').value == 'rate_aware'
    node.destroy_node()


def test_feedforward_with_a_hysteresis_model_inverts_from_the_applied_commands(ros):
    """The operator follows muscle_command (the applied voltages), not the node's own V_ff."""
    from hasel_ssm_ros.model.hysteresis import HysteresisModel
    sm = SlowManifold(np.array([0.0, 1e-4]), -8000.0, 8000.0, 'V', 'rad')
    model = HysteresisModel(sm, [500.0], [0.5], -8000.0, 8000.0)
    ff = Feedforward(context=ros, parameter_overrides=[
        Parameter('model', value=model.to_json())])
    player = Player(ros)
    cmd_pub = player.create_publisher(message_class(itf.TOPIC_MUSCLE_COMMAND),
                                      itf.TOPIC_MUSCLE_COMMAND, CONTROL_QOS)
    ex = make_executor(ros)
    ex.add_node(ff)
    ex.add_node(player)
    out = player.out[itf.TOPIC_FEEDFORWARD]
    assert spin_until(ex, lambda: cmd_pub.get_subscription_count() >= 1
                      and player.js.get_subscription_count() >= 1
                      and player.ref.get_subscription_count() >= 1, 5.0)
    names = itf.muscle_names('elbow', itf.ANTAGONISTIC)
    seen = []
    for v in (4000.0, 6000.0, 3000.0):       # right side up to 6 kV, then back to 3 kV
        n = len(ff.stage._memory.points)
        cmd_pub.publish(muscle_command(player.stamp(), names, (v, 0.0, 1, 0)))
        assert spin_until(ex, lambda: ff.stage._memory.points[-1] == v or
                          len(ff.stage._memory.points) != n)
        seen.append(v)
    state = model.initial_state()
    for v in seen:
        state = model.advance(state, v)
    assert ff.stage.operator_state() == pytest.approx(state)       # (3500,): the falling band
    player.ref.publish(joint_reference(player.stamp(), 'elbow', 'rad', 0.4, 0.0))
    assert spin_until(ex, lambda: ff._reference == (0.4, 0.0))
    player.js.publish(joint_state(player.stamp(), ['elbow'], [0.0]))
    assert spin_until(ex, lambda: len(out) > 0)
    assert out[-1].model_type == 'hysteresis_prandtl_ishlinskii'
    # Gamma_d = 4000 V from p = 3500 V: the play must be pushed up, u - 250 V = 4000 V, so
    # u = 4250 V, where the static inverse of the centre line would say 4000 V
    assert out[-1].v_ff_v == pytest.approx(4250.0)
    assert out[-1].v_ff_v == pytest.approx(model.inverse(0.4, 0.0, state))
    for n in (ff, player):
        ex.remove_node(n)
        n.destroy_node()
