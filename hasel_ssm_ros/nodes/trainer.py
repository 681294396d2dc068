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
``trainer``: fits the slow manifold from a recorded rosbag2 bag and hands it to ``feedforward``.

Reads a bag (mcap or sqlite3; topic names and the joint name as parameters), aligns input
``u`` (``muscle_command``: ``V_right - V_left`` on the antagonistic joint, the muscle's voltage
with ``muscles: single``) and output ``s`` (``joint_states``: rad, or a stroke in m with
``output_unit: m``) by stamp, fits the SM over the input span the recording excited (within
``[-V_max, V_max]``, or ``[V_min, V_max]`` for a single muscle; data beyond it are refused),
with the order chosen by cross-validation over contiguous blocks (``order: auto``, the
default; each order's CV error is logged) or fixed, monotone, reports the NMTE on the
held-out last part, declares
the model as its own ``model`` parameter (JSON, read-only from outside), writes a params YAML
that ``--params-file`` accepts (atomically: never a partial file) and pushes the model to the
running ``feedforward`` node through its standard SetParameters service.

``model_type`` chooses the model: ``slow_manifold`` (the default, the paper's static SM),
``rate_aware`` (our extension: the first-order lag ``s + tau(s) ds/dt = g(u)`` fitted from the
same recording, whose feedforward uses the reference's rate), ``hysteresis`` (the SM behind a
Prandtl-Ishlinskii operator, whose feedforward inverts from the operator's state),
``hysteresis_dynamic`` (that with second-order load dynamics) or ``auto`` (every type, the
best on the held-out part kept); the held-out NMTEs of each type fitted are logged, and a
model that does not beat the static SM there is not kept (a WARN line says so).  Every type
goes into the same ``model`` parameter, its ``model_type`` in the JSON telling which.

One-shot::

    trainer --ros-args -p bag:=PATH -p one_shot:=true -p output_yaml:=FILE

exits 0 after writing FILE (and prints one ``trained: ... nmte_holdout=...`` summary line on
stdout), non-zero with one line naming the problem on stderr otherwise (no traceback).
Long-running (the default): trains at start-up if ``bag`` is set, then again on every call
of its ``~/retrain`` service (``std_srvs/Trigger``: it trains in the call and answers
``success`` true with what it trained, or false with the reason, e.g. no ``bag``, a bag
without the topics) or a new ``bag``, pushing each accepted model.
"""

import sys

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.io.bags import BagError
from hasel_ssm_ros.io.params import write_params_yaml
from hasel_ssm_ros.limits import V_MIN_V
from hasel_ssm_ros.model.slow_manifold import DEFAULT_MAX_ORDER, ModelError
from hasel_ssm_ros.nodes.common import declare, guarded_timer, init_or_explain, ParamGuard, run
from hasel_ssm_ros.nodes.shared_limits import declare_layout, declare_shared_limits
from hasel_ssm_ros.training import MAX_ORDER, MODEL_TYPES, parse_model_type, parse_order, train
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.node import Node
from std_srvs.srv import Trigger


class Trainer(Node):
    """The trainer node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters; in long-running mode train once if a bag is given."""
        super().__init__('trainer', **kwargs)
        self.bag = declare(self, 'bag', '', 'rosbag2 bag folder or storage file to train from')
        self.one_shot = declare(self, 'one_shot', False, 'train once, write output_yaml, exit',
                                read_only=True)
        self.output_yaml = declare(self, 'output_yaml', '', 'params YAML to write (empty = '
                                   'none)')
        self.input_topic = declare(self, 'input_topic', itf.TOPIC_MUSCLE_COMMAND,
                                   'topic of the applied muscle command in the bag')
        self.output_topic = declare(self, 'output_topic', itf.TOPIC_JOINT_STATES,
                                    'topic of the joint states in the bag')
        shared = declare_shared_limits(self, 'joint_name', 'voltage_max_v')
        self.muscles, self.output_unit = declare_layout(self)
        self.joint_name = shared['joint_name']
        self.order = self._declare_order()
        self.model_type = declare(self, 'model_type', 'slow_manifold', 'model to fit: '
                                  'slow_manifold (the static SM, V_ff = g^-1(s_d)), '
                                  'rate_aware (s + tau(s) ds/dt = g(u), V_ff = g^-1(s_d + '
                                  'tau(s_d) ds_d/dt)), hysteresis (s = g(Gamma[u]), a '
                                  'Prandtl-Ishlinskii operator Gamma), hysteresis_dynamic '
                                  '(s = H[g(Gamma[u])], second-order load dynamics H) or '
                                  'auto (each, the best held-out kept)')
        try:
            parse_model_type(self.model_type)
        except ModelError:
            raise ValueError(f'parameter model_type: {self.model_type!r} is refused: one of '
                             f'{list(MODEL_TYPES)}') from None
        self.V_min = declare(self, 'voltage_min_v', V_MIN_V, 'lowest voltage V_min in V of the '
                             'range a single muscle was driven over (muscles: single; the '
                             'joint uses [-V_max, V_max])', 0.0, 1e5)
        self.holdout = declare(self, 'holdout_fraction', 0.25, 'held-out last fraction of the '
                               'recording for the NMTE', 0.05, 0.9)
        self.V_max = shared['voltage_max_v']
        self.target = declare(self, 'target_node', 'feedforward', 'node to push the model to '
                              '(SetParameters); empty = none')
        self.params_node = declare(self, 'params_node_name', '/**/feedforward', 'key of the '
                                   'params YAML: /**/feedforward applies to feedforward under '
                                   'any namespace, /ns/feedforward to one')
        self.push_timeout_s = declare(self, 'push_timeout_s', 5.0, 'wait for the target '
                                      'node this long, in s', 0.0, 600.0)
        declare(self, 'model', '', 'the last trained model (JSON of SlowManifold.to_json or '
                'RateAwareModel.to_json)')
        self.result = None
        self.push_result = None
        self._allow_model = False
        self._pending = False
        self._client = None
        self._client_name = None
        self._push_text = None
        self._push_deadline = 0
        ParamGuard(self, self._check, self._apply)
        if not self.one_shot and self.bag:
            self._pending = True
        guarded_timer(self, 0.1, self._work)
        self.create_service(Trigger, '~/retrain', self._on_retrain)

    def _on_retrain(self, request, response):
        response.success, response.message = self.retrain()
        return response

    def retrain(self):
        """
        Train again now (the ``~/retrain`` service); return ``(success, message)``.

        The message says what was trained (and written, pushed) or why nothing was.
        """
        if self.one_shot:
            return False, 'one_shot is true: this trainer trains once at start-up'
        self._pending = False
        try:
            res = self.train_once()
        except (BagError, ModelError, OSError) as exc:
            why = _one_line(exc)
            self.get_logger().error(f'training failed: {why}')
            return False, f'training failed: {why}'
        except Exception as exc:   # noqa: B902 - a service call must not kill the node
            why = f'{type(exc).__name__}: {_one_line(exc)}'
            self.get_logger().error(f'training failed: {why}')
            return False, f'training failed: {why}'
        return True, (f'trained {describe_model(res)} on {res.n_train} samples of {self.bag}; '
                      f'held-out NMTE {describe_nmte(res)}'
                      + (f'; wrote {self.output_yaml}' if self.output_yaml else '')
                      + (f'; pushing it to {self._client_name}' if self.target else ''))

    def _declare_order(self):
        """Declare ``order`` ('auto' or an integer, dynamically typed); return it checked."""
        desc = ParameterDescriptor(
            description=f"polynomial order of the SM: 'auto' (cross-validated over 1.."
                        f'{DEFAULT_MAX_ORDER} on contiguous blocks of the recording) or an '
                        f'integer in 1..{MAX_ORDER}', dynamic_typing=True)
        value = self.declare_parameter('order', 'auto', desc).value
        try:
            parse_order(value)
        except ModelError:
            raise ValueError(f"parameter order: {value!r} is refused: 'auto' or an integer in "
                             f'[1, {MAX_ORDER}]') from None
        return value

    def _check(self, values):
        if values['model'] != self.get_parameter('model').value and not self._allow_model:
            raise ValueError('model is set by the trainer itself (read-only from outside)')
        parse_order(values['order'])
        parse_model_type(values['model_type'])
        if values['voltage_min_v'] >= values['voltage_max_v']:
            raise ValueError(f"voltage_min_v ({values['voltage_min_v']}) must be below "
                             f"voltage_max_v ({values['voltage_max_v']})")

    def _apply(self, values, changed):
        for name in ('bag', 'output_yaml', 'input_topic', 'output_topic', 'joint_name',
                     'target_node', 'params_node_name'):
            setattr(self, {'bag': 'bag', 'output_yaml': 'output_yaml',
                           'input_topic': 'input_topic', 'output_topic': 'output_topic',
                           'joint_name': 'joint_name', 'target_node': 'target',
                           'params_node_name': 'params_node'}[name], values[name])
        self.order = values['order']
        self.model_type = values['model_type']
        self.holdout = values['holdout_fraction']
        self.V_max = values['voltage_max_v']
        self.V_min = values['voltage_min_v']
        self.push_timeout_s = values['push_timeout_s']
        if not self.one_shot and 'bag' in changed and values['bag']:
            self._pending = True

    def _work(self):
        self._try_push()
        if not self._pending:
            return
        self._pending = False
        try:
            self.train_once()
        except (BagError, ModelError, OSError) as exc:
            self.get_logger().error(f'training failed: {_one_line(exc)}')

    def train_once(self):
        """
        Train from ``bag``, write ``output_yaml``, set ``model``, push to ``target_node``.

        Returns
        -------
        TrainResult
            What :func:`~hasel_ssm_ros.training.train` returned.

        Raises
        ------
        BagError, ModelError, OSError
            With one-line messages; nothing is written then.

        """
        if not self.bag:
            raise BagError('parameter bag is empty: which bag should I train from?')
        res = train(self.bag, self.input_topic, self.output_topic, self.joint_name,
                    order=self.order, holdout_fraction=self.holdout, V_max_V=self.V_max,
                    V_min_V=self.V_min, muscles=self.muscles, output_unit=self.output_unit,
                    model_type=self.model_type)
        text = res.model.to_json()
        if self.output_yaml:
            write_params_yaml(self.output_yaml, self.params_node, res.model)
        self._allow_model = True
        try:
            self.set_parameters([rclpy.parameter.Parameter('model', value=text)])
        finally:
            self._allow_model = False
        self.result = res
        if res.note and res.requested_model_type != 'auto':
            self.get_logger().warning(res.note)
        elif res.note:
            self.get_logger().info(res.note)
        self.get_logger().info(
            f'trained {describe_model(res)} ({describe_order(res)}) on {res.n_train} '
            f'samples of {self.bag} over [{res.u_range[0]:.6g}, {res.u_range[1]:.6g}] V; '
            f'held-out NMTE {describe_nmte(res)} on {res.n_holdout} samples'
            + (f'; wrote {self.output_yaml}' if self.output_yaml else ''))
        if self.target and not self.one_shot:
            self.push(text)
        return res

    def push(self, text: str):
        """
        Queue a model JSON for ``target_node``; it is sent through SetParameters when ready.

        The call is asynchronous (the node keeps spinning): the answer lands in
        :attr:`push_result` (``(successful, reason)``) and the log.

        Parameters
        ----------
        text : str
            The model's JSON.

        """
        name = self.target if self.target.startswith('/') else \
            f'{self.get_namespace().rstrip("/")}/{self.target}'
        if self._client is None or self._client_name != name:
            if self._client is not None:
                self.destroy_client(self._client)
            self._client = self.create_client(SetParameters, f'{name}/set_parameters')
            self._client_name = name
        self._push_text = text
        self._push_deadline = self.get_clock().now().nanoseconds + int(
            self.push_timeout_s * 1e9)
        self.push_result = None

    def _try_push(self):
        if self._push_text is None:
            return
        if not self._client.service_is_ready():
            if self.get_clock().now().nanoseconds > self._push_deadline:
                self.get_logger().warning(f'{self._client_name} is not running: model not '
                                          'pushed')
                self.push_result = (False, 'target not running')
                self._push_text = None
            return
        req = SetParameters.Request()
        req.parameters = [ParameterMsg(name='model', value=ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value=self._push_text))]
        self._push_text = None
        self._client.call_async(req).add_done_callback(self._on_pushed)

    def _on_pushed(self, future):
        result = future.result().results[0]
        self.push_result = (bool(result.successful), result.reason)
        if result.successful:
            self.get_logger().info(f'model pushed to {self._client_name}')
        else:
            self.get_logger().error(f'{self._client_name} refused the model: {result.reason}')


def describe_model(res) -> str:
    """Return the model trained: 'order-n SM', 'rate-aware model (...)' or 'hysteresis ...'."""
    model = res.model
    if res.model_type in ('hysteresis', 'hysteresis_dynamic'):
        plays = ', '.join(f'{r:.4g} V x {w:.3g}'
                          for r, w in zip(model.play_half_widths, model.play_weights))
        text = f'hysteresis model (order-{model.order} SM behind plays [{plays}]'
        if model.dynamic:
            text += (f', load dynamics {model.natural_frequency_hz:.4g} Hz, zeta '
                     f'{model.damping_ratio:.3g}, delay {1e3 * model.delay_s:.3g} ms')
        return text + ')'
    if res.model_type != 'rate_aware':
        return f'order-{res.model.order} SM'
    tau = ', '.join(f'{c:.4g}' for c in res.model.tau_coefficients)
    return f'rate-aware model (order-{res.model.order} SM, tau coefficients [{tau}] s)'


def describe_nmte(res) -> str:
    """Return the held-out NMTE of each model fitted, in %."""
    if len(res.nmte_by_model) < 2:
        return f'{100.0 * res.nmte_holdout:.2f} %'
    return ', '.join(f'{name} {100.0 * e:.2f} %' for name, e in res.nmte_by_model.items())


def describe_order(res) -> str:
    """Return how the order was chosen: each order's CV NMTE in %, or 'fixed'."""
    if not res.cv_nmte_by_order:
        return 'fixed'
    table = ', '.join(f'{k}: {100.0 * e:.3g} %' for k, e in sorted(res.cv_nmte_by_order.items()))
    return f'auto, cross-validated NMTE by order {table}'


def _one_line(exc) -> str:
    return ' '.join(str(exc).split())


def main(args=None):
    """Run the ``trainer`` node (one-shot or long-running)."""
    if not init_or_explain('trainer', args):
        return 2
    try:
        node = Trainer()
    except ValueError as exc:          # a start-up parameter (declare: ParameterError)
        print(f'trainer: {_one_line(exc)}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    if not node.one_shot:
        node.destroy_node()
        rclpy.try_shutdown()
        return run(Trainer, args)
    try:
        res = node.train_once()
        extra = ''.join(f' nmte_holdout_{k}={e:.6f}' for k, e in res.nmte_by_model.items()
                        if k != res.model_type)
        print(f'trained: bag={node.bag} model_type={res.model_type} order={res.model.order} '
              f'n_train={res.n_train} n_holdout={res.n_holdout} '
              f'nmte_holdout={res.nmte_holdout:.6f}{extra} '
              f'u_min_V={res.u_range[0]:.6g} u_max_V={res.u_range[1]:.6g} '
              f'output_unit={res.model.output_unit} output_yaml={node.output_yaml or "-"}')
        if res.cv_nmte_by_order:
            print(f'order: {describe_order(res)}')
        if res.note:
            print(f'note: {res.note}')
        status = 0
    except (BagError, ModelError, OSError) as exc:
        print(f'trainer: {_one_line(exc)}', file=sys.stderr)
        status = 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return status


if __name__ == '__main__':
    raise SystemExit(main())
