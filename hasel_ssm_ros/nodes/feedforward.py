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
:meth:`~hasel_ssm_ros.model.slow_manifold.SlowManifold.to_json` (what the trainer writes into
its params YAML and pushes with SetParameters), or of a rate-aware model
(:class:`~hasel_ssm_ros.model.rate_aware.RateAwareModel`, ``model_type:
rate_aware_first_order_lag``; our extension), which gives ``V_ff = g^-1(theta_d +
tau(theta_d) * theta_d_dot)`` with the rate ``theta_d_dot`` read from the reference's
``velocity`` (a ``JointReference``; 0 for a set point), or of a hysteresis model
(:class:`~hasel_ssm_ros.model.hysteresis.HysteresisModel`, ``model_type:
hysteresis_prandtl_ishlinskii`` or ``hysteresis_dynamic_second_order``), inverted from its
Prandtl-Ishlinskii operator's state, which the node rebuilds from the *applied* commands it
reads on ``muscle_command`` (``V_right - V_left`` on the joint; the supervisor's safe 0 V
included), never from its own output.  The node logs which ``model_type`` is in force.
One parameter, so a new model is taken or refused as a whole: a
malformed one (longer than ``MAX_JSON_CHARS``, nested, bad JSON, wrong keys, lengths or
types, a ``tau`` negative or above 60 s on the image of ``g``, a dict mixing the two model
types, more than ``MAX_COEFFICIENTS`` coefficients, non-finite or huge numbers, ``n_grid`` outside
``[MIN_N_GRID, MAX_N_GRID]``, an empty or reversed range, a map that is not monotone on its
range, units other than V -> ``output_unit``) is refused with the reason and the model in
force stays.  Empty = no model (``V_ff = 0``, at once).

No silent zero: without a model the node logs one WARN line (at start-up, and again each time
a model is cleared) and its status on ``/diagnostics`` (``<node>: model``, every second and
at every change) is WARN, ``V_ff = 0: no model (parameter model is empty)``; it is OK, naming
the ``model_type`` and order, once a model is in force.

The checks run in the parameter callback, on the control thread, and are bounded: the length
first, in O(1) (an oversized value is refused in about 0.05 ms), then at most
``MAX_JSON_CHARS`` characters parsed and a fixed 2001-point monotonicity check (under 1 ms
for the largest valid model; rclpy's log line of a refusal adds about 0.6 ms, at most once a
second).  An accepted model's dense inverse table is built in a worker thread
(:class:`~hasel_ssm_ros.control.stages.ModelLoader`) and swapped into the stage in one
assignment (one immutable :class:`~hasel_ssm_ros.control.stages.ModelInForce`, read once
per sample, so a ``FeedforwardState``'s ``model_type``, ``theta_d_dot`` and ``v_ff_v`` always
come from the same model); until then the old model answers.  The node logs and counts each
model when it comes in force (``n_model_updates``; a build that fails, which the checks
exclude, would be logged and counted in ``n_model_failures`` with the old model kept).  What
the node cannot bound is rclpy's own work on a request before any callback: taking and
converting a 10 MB ``SetParameters`` request (rclpy deserialising it) costs the executor
about 7 ms (``bench_model_update``).

On every ``joint_states`` sample of its joint (a sample with other names, other lengths or a
non-finite angle is ignored and counted) it publishes ``feedforward``
(``hasel_ssm_interfaces/FeedforwardState``: ``theta_d`` in ``output_unit``, ``theta_d_dot``
the rate a rate-aware model used (0 for a static one), ``v_ff_v``, and ``model_type``, ``''``
without a model) stamped with that sample's stamp, from the latest ``reference`` (one of
another ``joint_name`` or ``output_unit``, or with a non-finite value, is ignored and
counted).

The model must carry the node's ``output_unit`` (V -> rad for the antagonistic joint's angle,
V -> m for a single muscle's stroke ``s``): a model of another unit is refused, at start-up
and when set, with one line naming both.  With ``muscles: single`` a model must also be
calibrated within ``[0, V_max]`` (a muscle only pulls) and ``V_ff`` is clipped to
``[0, V_max]`` (the inverse already stays in the calibrated ``[u_min, u_max]``); the
antagonistic joint's signed ``V_ff`` is clipped to ``[-V_max, V_max]``.
"""

import threading

from hasel_ssm_interfaces.msg import FeedforwardState
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.stages import FeedforwardStage, ModelLoader
from hasel_ssm_ros.model.codec import model_from_parameter, model_type_of
from hasel_ssm_ros.nodes.common import (control_publisher, declare, Diagnostics, feedforward_state,
                                        guarded_timer, OK, ParamGuard, RejectCounter, run,
                                        subscribe, subscribe_muscles, WARN)
from hasel_ssm_ros.nodes.realtime import declare_realtime
from hasel_ssm_ros.nodes.shared_limits import declare_layout, declare_shared_limits
from rclpy.node import Node

_UNCHANGED = object()

NO_MODEL_TEXT = 'V_ff = 0: no model (parameter model is empty)'
"""The WARN line and diagnostics message of a feedforward node without a model."""


class Feedforward(Node):
    """The feedforward node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters and load the model given at start-up."""
        super().__init__('feedforward', **kwargs)
        declare_realtime(self)   # realtime_priority, lock_memory
        shared = declare_shared_limits(self, 'joint_name', 'voltage_max_v')
        self.muscles, self.output_unit = declare_layout(self)
        self.joint_name = shared['joint_name']
        v_max = shared['voltage_max_v']
        text = declare(self, 'model', '', 'slow-manifold model s = g(V) (V -> output_unit: '
                       'rad, or m for a stroke) as the JSON of SlowManifold.to_json(), or a '
                       'rate-aware model (RateAwareModel.to_json(), model_type '
                       'rate_aware_first_order_lag; uses the reference velocity); empty = '
                       'none (V_ff = 0)')
        self.stage = FeedforwardStage(None, v_max, self.output_unit,
                                      0.0 if self.muscles == itf.SINGLE else None)
        try:
            model = model_from_parameter(text)
            if model is not None:
                self.stage.set_model(model)
        except ValueError as exc:
            raise ValueError(f'parameter model: {exc}') from None
        if model is None:
            self.get_logger().warning(f'{NO_MODEL_TEXT} until one is set')
        else:
            lo, hi = sorted((model.predict(model.u_min), model.predict(model.u_max)))
            self.get_logger().info(
                f'model in force: model_type {model_type_of(model)}{_tau_text(model)}, order '
                f'{model.order}, u in [{model.u_min:.6g}, {model.u_max:.6g}] '
                f'{model.input_unit} -> s in [{lo:.6g}, {hi:.6g}] {model.output_unit}')
        self.n_model_updates = 0
        self.n_model_failures = 0
        self.reject = RejectCounter(self)
        self._reference = None             # (theta_d, theta_d_dot): one atomic swap
        self.pub = control_publisher(self, FeedforwardState, itf.TOPIC_FEEDFORWARD)
        subscribe(self, itf.TOPIC_REFERENCE,
                  lambda m: itf.decode_reference(m, self.joint_name, self.output_unit),
                  self._on_reference,
                  self.reject)
        subscribe(self, itf.TOPIC_JOINT_STATES,
                  lambda m: itf.decode_joint_state(m, self.joint_name), self._on_joint,
                  self.reject)
        # what the muscles were driven with: a hysteresis model's operator follows it
        subscribe_muscles(self, itf.TOPIC_MUSCLE_COMMAND,
                          itf.muscle_names(self.joint_name, self.muscles), self._on_applied,
                          self.reject)
        self._candidate = _UNCHANGED
        self._count_lock = threading.Lock()
        self._loader = ModelLoader(self.stage, self._on_model_swapped)
        self.diag = Diagnostics(self, 'model', self.joint_name)
        guarded_timer(self, 1.0, self.publish_diagnostics)
        ParamGuard(self, self._check, self._apply)
        self.publish_diagnostics()

    def publish_diagnostics(self):
        """Publish the model status: WARN without a model (V_ff = 0), OK with one."""
        model = self.stage.model
        if model is None:
            self.diag.publish(WARN, NO_MODEL_TEXT, (('model_type', ''),
                                                    ('n_model_updates', self.n_model_updates)))
        else:
            self.diag.publish(OK, f'model in force: model_type {model_type_of(model)}, order '
                              f'{model.order}', (('model_type', model_type_of(model)),
                                                 ('order', model.order),
                                                 ('n_model_updates', self.n_model_updates)))

    def _check(self, values):
        model = model_from_parameter(values['model'], build=False)
        if model is not None:
            self.stage.check(model)
        self._candidate = model

    def _apply(self, values, changed):
        if 'model' not in changed:
            return
        model, self._candidate = self._candidate, _UNCHANGED
        if model is _UNCHANGED:
            return
        self._loader.submit(model)
        if model is None:
            self._count_update()
            self.get_logger().warning(f'model cleared: {NO_MODEL_TEXT}')
            self.publish_diagnostics()

    def _count_update(self):
        with self._count_lock:
            self.n_model_updates += 1

    def _on_model_swapped(self, model, detail):
        # in the loader's worker thread
        if model is None:
            self.n_model_failures += 1
            self.get_logger().error(f'the accepted model could not be built, the old one stays: '
                                    f'{detail}')
            return
        self._count_update()
        self.get_logger().info(f'new model in force (model_type {model_type_of(model)}'
                               f'{_tau_text(model)}, order {model.order}, n_grid '
                               f'{model.n_grid}; inverse table built in '
                               f'{1e3 * detail:.1f} ms off the control path)')
        self.publish_diagnostics()

    def wait_for_model(self, timeout_s: float = 5.0) -> bool:
        """
        Wait until the last accepted model is in force (or cleared); tell if it is.

        Parameters
        ----------
        timeout_s : float, optional
            Longest wait in s.

        """
        return self._loader.wait_idle(timeout_s)

    def destroy_node(self):
        """Stop the model loader, then destroy the node."""
        self._loader.close()
        return super().destroy_node()

    def _on_reference(self, sample, stamp):
        self._reference = sample

    def _on_applied(self, cmd, stamp):
        self.stage.observe_applied(cmd.V_right_V - cmd.V_left_V)

    def _on_joint(self, theta, stamp):
        reference = self._reference
        if reference is None:
            return
        theta_d, theta_d_dot = reference
        # one read of the model in force: V_ff, the rate and model_type from the same model
        # even if the loader swaps it meanwhile
        out = self.stage.sample(theta_d, theta_d_dot)
        self.pub.publish(feedforward_state(stamp, self.joint_name, self.output_unit, theta_d,
                                           out.theta_d_dot, out.V_ff_V, out.model_type))


def _tau_text(model) -> str:
    """Return what a rate-aware or hysteresis model adds to ``g`` (else '')."""
    radii = getattr(model, 'play_half_widths', None)
    if radii is not None:
        text = (" (V_ff from the Prandtl-Ishlinskii operator's state, plays " +
                ', '.join(f'{r:.4g} V x {w:.3g}' for r, w in zip(radii, model.play_weights)))
        if model.dynamic:
            text += (f'; load dynamics {model.natural_frequency_hz:.4g} Hz, zeta '
                     f'{model.damping_ratio:.3g}, delay {1e3 * model.delay_s:.3g} ms')
        return text + ')'
    coef = getattr(model, 'tau_coefficients', None)
    if coef is None:
        return ''
    return ' (V_ff = g^-1(theta_d + tau theta_d_dot), tau coefficients [' + \
        ', '.join(f'{c:.4g}' for c in coef) + '] s)'


def main(args=None):
    """Run the ``feedforward`` node."""
    return run(Feedforward, args)


if __name__ == '__main__':
    raise SystemExit(main())
