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
``feedforward``: ``V_ff = g^-1(theta_d)`` from the slow-manifold model held in its parameter.

The model is ONE string parameter, ``model``: the JSON of
:meth:`~hasel_ssm_ros.model.slow_manifold.SlowManifold.to_dict` (what the trainer writes into
its params YAML and pushes with SetParameters).  One parameter, so a new model is taken or
refused as a whole: a malformed one (bad JSON, wrong lengths or types, non-finite
coefficients, an empty or reversed range, a map that is not monotone on its range, units other
than V -> rad) is refused with the reason and the model in force stays.  Empty = no model
(``V_ff = 0``).

On every ``joint_states`` sample it publishes ``feedforward`` (position ``[theta_d]``, effort
``[V_ff]``) stamped with that sample's stamp, from the latest ``reference``.
"""

import json

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.stages import check_joint_model, FeedforwardStage
from hasel_ssm_ros.model.slow_manifold import ModelError, SlowManifold
from hasel_ssm_ros.nodes.common import (CONTROL_PUBLISHER_QOS, CONTROL_QOS, declare, finite,
                                        joint_state, ParamGuard, RejectCounter, run)
from rclpy.node import Node
from sensor_msgs.msg import JointState


def model_from_json(text: str):
    """
    Parse the ``model`` parameter; return a SlowManifold or None for ''.

    Parameters
    ----------
    text : str
        JSON object of :meth:`SlowManifold.to_dict`.

    Raises
    ------
    ValueError
        Naming what is wrong.

    """
    if not text.strip():
        return None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f'model is not valid JSON ({exc.msg} at char {exc.pos})') from None
    try:
        return SlowManifold.from_dict(data)
    except ModelError as exc:
        raise ValueError(str(exc)) from None


class Feedforward(Node):
    """The feedforward node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters and load the model given at start-up."""
        super().__init__('feedforward', **kwargs)
        self.joint_name = declare(self, 'joint_name', itf.DEFAULT_JOINT_NAME,
                                  'joint name in the messages', read_only=True)
        v_max = declare(self, 'V_max_V', 8000.0, 'V_ff is clipped to [-V_max, V_max] V',
                        1.0, 1e5, read_only=True)
        text = declare(self, 'model', '', 'slow-manifold model theta = g(V) (V -> rad) as the '
                       'JSON of SlowManifold.to_dict(); empty = none (V_ff = 0)')
        self.stage = FeedforwardStage(None, v_max)
        try:
            model = model_from_json(text)
        except ValueError as exc:
            raise ValueError(f'parameter model: {exc}') from None
        if model is not None:
            self.stage.set_model(model)
        self.n_model_updates = 0
        self.reject = RejectCounter(self)
        self._theta_d = None
        self.pub = self.create_publisher(JointState, itf.TOPIC_FEEDFORWARD, CONTROL_PUBLISHER_QOS)
        self.create_subscription(JointState, itf.TOPIC_REFERENCE, self._on_reference,
                                 CONTROL_QOS)
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES, self._on_joint,
                                 CONTROL_QOS)
        self._candidate = None
        ParamGuard(self, self._check, self._apply)

    def _check(self, values):
        model = model_from_json(values['model'])
        if model is not None:
            check_joint_model(model)
        self._candidate = model

    def _apply(self, values, changed):
        if 'model' in changed:
            model = self._candidate
            if model is None:
                self.stage.clear_model()
            else:
                self.stage.set_model(model)
            self.n_model_updates += 1
            self.get_logger().info('new slow-manifold model in force' if model is not None
                                   else 'model cleared: V_ff = 0')

    def _on_reference(self, msg: JointState):
        if list(msg.name) != [self.joint_name] or len(msg.position) != 1 \
                or not finite(msg.position[0]):
            self.reject(itf.TOPIC_REFERENCE, 'not one finite position for this joint')
            return
        self._theta_d = msg.position[0]

    def _on_joint(self, msg: JointState):
        if self._theta_d is None:
            return
        v_ff = self.stage.compute(self._theta_d)
        self.pub.publish(joint_state(msg.header.stamp, [self.joint_name], [self._theta_d],
                                     effort=[v_ff]))


def main(args=None):
    """Run the ``feedforward`` node."""
    return run(Feedforward, args)


if __name__ == '__main__':
    raise SystemExit(main())
