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
``safety_supervisor``: the final clamps and the watchdogs; it alone publishes ``muscle_command``.

A thin adapter over :class:`~hasel_ssm_ros.control.supervisor.Supervisor` (which wraps
:class:`~hasel_ssm_ros.control.safety.SafetyStage`: saturation, slew, digital outputs in
{0, 1}, never both clutches, no voltage on a released side, joint-angle bounds).  It
publishes exactly the commands the core hands out, so the slew reference of each muscle is
the last command published:

* every ``muscle_request`` is clamped and republished with its stamp (a request older than the
  newest one, stamped in the future, or older than ``command_timeout_s``, is ignored and
  counted); ``muscle_command`` stamps never go back;
* until a joint state and a request have arrived it outputs the safe state (0 V, clutches
  released); the safe state carries the last request's stamp (0 before the first), so
  ``muscle_command`` stamps never go back;
* a joint state older than ``joint_state_timeout_s``, requests older than
  ``command_timeout_s`` (both on the node clock, so ``use_sim_time`` applies), a node clock
  that stands still for ``clock_timeout_s`` of steady time or goes back (a frozen or dead
  ``/clock``), a non-finite value, an angle outside the bounds, an angle jump no joint makes
  (``max_angle_step_rad``, ``max_speed_rad_per_s``), a request flood (``flood_window_s``,
  ``flood_margin``), a second publisher on ``muscle_command`` or on ``muscle_request`` (the
  graph is checked every ``graph_check_period_s``: one controller answers each sample) or a
  non-empty ``plant_fault`` (``PlantFault`` from the ``hardware_bridge`` or ``joint_sim``;
  ``LINK_RESTARTED`` or ``BRIDGE_INACTIVE`` alone, the device at the safe state whatever
  was published, trips only if the last command was not the safe state) **trips** it: the
  safe state goes out at once (in the callback that saw the fault, or on the next tick for
  a timeout) and is repeated every
  10 ms, the cause is logged and reported on ``/diagnostics``
  (``diagnostic_msgs/DiagnosticArray``, level ERROR, message = the cause), and it latches
  with its first cause (first out: a watchdog that tripped first stays the message); the
  diagnostics' ``second_publisher`` value names a second publisher the graph check sees
  (``none`` else), published as soon as one comes or goes, tripped or not;
* the watchdog tick (every ``tick_period_s``) runs on the steady clock, so it goes on when
  ``/clock`` stops; ``use_sim_time`` is fixed at start-up;
* the clutch sequence, whatever the scheduler asks (rule (g) of the safety stage, on the
  requests' stamps, with the shared ``tau_eng_s`` and ``tau_cool_s``; antagonistic joint
  only): no voltage on a clutch engaged for less than ``tau_eng`` (after a trip, a hold or
  a reset the clutches were released, so the joint waits the whole ``tau_eng`` again), and
  an engagement sooner than ``tau_eng + tau_cool`` after the other side's releases both;
  the clamps are counted on ``/diagnostics``;
* the ``~/reset`` service (``std_srvs/Trigger``) leaves the trip if the inputs are fresh and
  sane, the node clock runs, the safe state went out, no second publisher is on
  ``muscle_command`` or ``muscle_request``, no ``plant_fault`` came within ``fault_hold_s``
  unless an empty ``plant_fault`` (the plant's all clear) followed it, and the controllers'
  request asks no voltage (they have seen the safe state) (``success`` true, ``message``
  what was done); otherwise ``success`` is false and ``message`` the reason, naming the
  condition that persists;
* it is a managed node (:class:`~hasel_ssm_ros.nodes.lifecycle.ManagedNode`): *configure*
  subscribes its inputs, *activate* lets commands pass (after a fresh joint state and request,
  as at start), *deactivate* sends the safe state at once (in the transition) and holds it,
  *cleanup* unsubscribes, *shutdown* sends the safe state; while it is unconfigured or
  inactive the plant gets the safe state every 10 ms (stamped as above, so never a stale
  command), its diagnostics say so at WARN, and a trip latches through any transition (only
  ``~/reset`` leaves it); with ``autostart`` (default true) it configures and activates
  itself at start;
* the no-model interlock (:class:`~hasel_ssm_ros.control.supervisor.ModelInterlock`): with
  ``mode`` ``ff`` or ``ff+fb`` (the graph's controller mode; bringup and the launch file
  set it, the default ``''`` means not told and no check) it subscribes ``feedforward``
  (``FeedforwardState``) and holds the safe state until a message names a model
  (``model_type`` not empty), and again whenever one says there is none: the reason is
  logged (WARN), is its ``/diagnostics`` message (WARN, ``interlock: <reason>``, state
  ``INTERLOCK``, told apart from a lifecycle hold's ``INACTIVE``; the key ``interlock``
  carries the reason, ``released`` or ``off`` in every status) and is the ``~/reset``
  refusal; a model arriving releases the hold, after which commands pass once fresh inputs
  came;
* with ``muscles: single`` the one muscle's ``muscle_request`` / ``muscle_command`` are name
  ``[<j>]``, effort ``[V]`` (decoded as the right side with its clutch engaged): the voltage
  is saturated to ``[V_min, V_max]`` and slewed as an engaged side's, the safe state is
  effort ``[0]``; with ``output_unit: m`` the observable is the stroke ``s`` in m and its
  bounds are ``s_min_m``, ``s_max_m``, ``max_step_m``, ``max_speed_m_per_s`` instead of the
  ``*_rad`` ones (which stay for ``output_unit: rad``);
* the shared limits (``voltage_max_v``, ``voltage_step_max_v``, ``joint_name``, from the
  ``/**:`` section of the params file) are compared with those of ``limits_peer``
  (``pi_feedback`` in this namespace, whose anti-windup assumes them) through its
  GetParameters service, off the control path: a mismatch trips with one line naming both
  values and no reset is accepted while it lasts; a peer that is not there is reported once
  at WARN.
"""

import math

from builtin_interfaces.msg import Time
from hasel_ssm_interfaces.msg import MuscleCommand, PlantFault
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros import limits as lim
from hasel_ssm_ros.control.safety import SAFE_COMMAND, SafetyLimits, SideCommand
from hasel_ssm_ros.control.supervisor import (CONTROLLER_MODES, FF_MODES, INACTIVE,
                                              INTERLOCK, ModelInterlock, RUNNING, Supervisor,
                                              TRIPPED, WatchdogLimits)
from hasel_ssm_ros.nodes.common import (barrier_of, control_publisher, declare, Diagnostics,
                                        ERROR, guarded_timer, muscle_command, OK, ParamGuard,
                                        publishers_of,
                                        RejectCounter, run, subscribe, subscribe_feedforward,
                                        subscribe_muscles, unsubscribe, WARN)
from hasel_ssm_ros.nodes.lifecycle import ManagedNode
from hasel_ssm_ros.nodes.realtime import declare_realtime
from hasel_ssm_ros.nodes.shared_limits import (declare_layout, declare_shared_limits,
                                               PeerLimitsCheck)
from rclpy.clock import Clock, ClockType
from std_srvs.srv import Trigger

SAFE_STATE_FAULTS = ('LINK_RESTARTED', 'BRIDGE_INACTIVE')
"""``plant_fault`` names, each alone, of a plant that drives the safe state whatever was
published (the hardware bridge inactive, or energised commands before a safe one since it
went safe): a trip only if the supervisor's last command was not the safe state."""

S_MIN_M = -0.002
"""
Default lowest stroke ``s_min`` in m (``output_unit: m``): 2 mm below the unpowered rest
(0 m), room for the load sagging a little and for sensor noise; lower means a broken sensor
or a detached load.
"""
S_MAX_M = 0.03
"""
Default highest stroke ``s_max`` in m: the geometric limit of a 14-pouch Peano-HASEL in the
package's actuator model (``HaselParams(n_pouches=14)``: ``x_max`` = 2.14 mm per pouch, 30 mm
in all, approached only asymptotically; about 12.8 mm static stroke at 8 kV, doc/hasel_model.md).
A stroke beyond it is a wrong sensor or a load that came off.
"""
MAX_STEP_M = 0.002
"""
Default stroke jump ``max_step_m`` in m between two samples at ``dt -> 0``: 2 mm, far above
the noise of a displacement sensor (tens of um) and far below a jump of a faulty one.
"""
MAX_SPEED_M_PER_S = 0.5
"""
Default fastest stroke speed in m/s: the package's actuator model is overdamped with a pouch
time constant ``c / k`` = 60 / 458 = 0.13 s, so its ~13 mm full stroke moves at ~0.1 m/s; 0.5
m/s is five times that (a lighter load, a faster rig) and trips on a sensor jumping.
"""


class SafetySupervisor(ManagedNode):
    """The safety supervisor node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the limits and timeouts, start the tick (safe state); autostart."""
        super().__init__('safety_supervisor', **kwargs)
        declare_realtime(self)   # realtime_priority, lock_memory
        shared = declare_shared_limits(self, 'joint_name', 'voltage_max_v',
                                       'voltage_step_max_v', 'tau_eng_s', 'tau_cool_s')
        self.muscles, self.output_unit = declare_layout(self)
        self.joint_name = shared['joint_name']
        v_min = declare(self, 'voltage_min_v', lim.V_MIN_V, 'lowest muscle voltage V_min in V',
                        0.0, 1e5, read_only=True)
        bounds = (
            declare(self, 'theta_min_rad', lim.THETA_MIN_RAD, 'lower joint bound theta_min in '
                    'rad', -math.pi, math.pi, read_only=True),
            declare(self, 'theta_max_rad', lim.THETA_MAX_RAD, 'upper joint bound theta_max in '
                    'rad', -math.pi, math.pi, read_only=True),
            declare(self, 'max_angle_step_rad', 0.02, 'angle jump in rad between two joint '
                    'samples (plus max_speed_rad_per_s times their spacing) that trips', 1e-4,
                    10.0, read_only=True),
            declare(self, 'max_speed_rad_per_s', lim.MAX_SPEED_RAD_PER_S, 'fastest joint '
                    'motion in rad/s (the angle-jump check)', 1e-3, 1e4, read_only=True))
        bounds_m = (
            declare(self, 's_min_m', S_MIN_M, "lower stroke bound s_min in m (output_unit 'm' "
                    'only; a little below 0 for the load sagging and encoder noise)', -0.1, 0.1,
                    read_only=True),
            declare(self, 's_max_m', S_MAX_M, "upper stroke bound s_max in m (output_unit 'm' "
                    'only; above a 14-pouch Peano-HASEL full stroke of about 1 cm)', -0.1, 0.5,
                    read_only=True),
            declare(self, 'max_step_m', MAX_STEP_M, 'stroke jump in m between two samples (plus '
                    "max_speed_m_per_s times their spacing) that trips (output_unit 'm' only)",
                    1e-6, 0.1, read_only=True),
            declare(self, 'max_speed_m_per_s', MAX_SPEED_M_PER_S, 'fastest stroke motion in m/s '
                    "(the jump check; output_unit 'm' only)", 1e-4, 100.0, read_only=True))
        s_min, s_max, max_step, max_speed = bounds_m if self.output_unit == 'm' else bounds
        # the clutch sequence (rule (g) of the safety stage) on the antagonistic joint only: a
        # single muscle has no clutch
        timed = self.muscles == itf.ANTAGONISTIC
        limits = SafetyLimits(V_min_V=v_min, V_max_V=shared['voltage_max_v'],
                              dV_max_V=shared['voltage_step_max_v'], theta_min_rad=s_min,
                              theta_max_rad=s_max, observable_unit=self.output_unit,
                              tau_eng_s=shared['tau_eng_s'] if timed else 0.0,
                              tau_cool_s=shared['tau_cool_s'] if timed else 0.0)
        watchdog = WatchdogLimits(
            joint_state_timeout_s=declare(
                self, 'joint_state_timeout_s', 0.05, 'trip when no joint state came for this '
                'long, in s (node clock)', 1e-3, 10.0, read_only=True),
            command_timeout_s=declare(
                self, 'command_timeout_s', 0.05, 'trip when no muscle_request came for this '
                'long, in s (node clock)', 1e-3, 10.0, read_only=True),
            max_stamp_lead_s=declare(
                self, 'max_stamp_lead_s', 0.05, 'ignore messages stamped further in the '
                'future than this, in s', 1e-3, 10.0, read_only=True),
            max_angle_step_rad=max_step, max_speed_rad_per_s=max_speed,
            flood_window_s=declare(
                self, 'flood_window_s', 0.02, 'window in s of the request-flood check', 1e-3,
                10.0, read_only=True),
            flood_margin=declare(
                self, 'flood_margin', 15, 'requests tolerated beyond twice the joint samples '
                'within flood_window_s', 1, 100000, read_only=True),
            clock_timeout_s=declare(
                self, 'clock_timeout_s', 0.05, 'trip when the node clock stands still for '
                'this long in s of steady time (a frozen or dead /clock)', 1e-3, 10.0,
                read_only=True),
            fault_hold_s=declare(
                self, 'fault_hold_s', 0.25, 'a plant_fault counts as lasting for this long in '
                's (node clock) unless an empty plant_fault clears it: ~/reset is refused '
                'meanwhile (the plants repeat a lasting fault every 100 ms)', 0.11, 10.0,
                read_only=True))
        tick = declare(self, 'tick_period_s', 0.001, 'watchdog period in s (steady clock)',
                       1e-4, 1.0, read_only=True)
        graph = declare(self, 'graph_check_period_s', 0.01, 'period in s of the check for a '
                        'second publisher on muscle_command or muscle_request (steady clock)',
                        1e-3, 10.0, read_only=True)
        peer = declare(self, 'limits_peer', 'pi_feedback', 'node (name in this namespace, or '
                       '/ns/name) whose shared limits voltage_max_v, voltage_step_max_v, '
                       'joint_name must equal these (its anti-windup assumes them): a '
                       'mismatch trips; empty = no check', read_only=True)
        mode = declare(self, 'mode', '', 'controller mode of the graph (the clutch_scheduler / '
                       f'pi_feedback mode, one of {list(CONTROLLER_MODES)}): in ff or ff+fb the '
                       'safe state holds while feedforward has no model (model_type empty); '
                       "'' = not told, no such check", read_only=True)
        self.interlock = ModelInterlock(mode)
        self.declare_autostart()
        self.sup = Supervisor(limits, watchdog)
        self._lifecycle_hold = 'unconfigured (lifecycle): safe state until configured and ' \
            'activated'
        self.sup.hold(self._lifecycle_hold)
        if self.interlock.engaged:
            self.get_logger().warning(f'safe state: {self.interlock.reason}')
        self._names = itf.muscle_names(self.joint_name, self.muscles)
        # stamp of the safe state sent on the tick: the last request's (0 before the first),
        # so that muscle_command stamps never go back (a bag of it trains the SM)
        self._stamp = Time()
        self._reported = None
        self._second_reason = None      # the graph check's last finding (diagnostics)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.reject = RejectCounter(self)
        self.pub = control_publisher(self, MuscleCommand, itf.TOPIC_MUSCLE_COMMAND)
        self.diag = Diagnostics(self, 'safety', self.joint_name)
        self._subscriptions_made = []
        self.create_service(Trigger, '~/reset', self._on_reset_service)
        self._command_topic = self.resolve_topic_name(itf.TOPIC_MUSCLE_COMMAND)
        self._request_topic = self.resolve_topic_name(itf.TOPIC_MUSCLE_REQUEST)
        self.watchdog = guarded_timer(self, tick, self._on_tick, clock=self._steady)
        guarded_timer(self, graph, self._check_graph, clock=self._steady)
        guarded_timer(self, 1.0, self._publish_diagnostics, clock=self._steady)
        barrier_of(self).on_error = self._on_callback_error
        ParamGuard(self)                  # every parameter is read-only; use_sim_time too
        self._limits_mismatch = None
        self.peer_check = PeerLimitsCheck(self, peer, self._on_peer_limits) if peer else None
        self.start_up()

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state):
        """Subscribe the inputs (joint states, requests, plant faults); the safe state holds."""
        return self.transition('configure', self._configure)

    def _configure(self):
        self._unsubscribe()
        self._subscriptions_made = [
            subscribe(self, itf.TOPIC_JOINT_STATES,
                      lambda m: itf.decode_joint_state(m, self.joint_name,
                                                       allow_non_finite=True),
                      self._on_joint, self.reject),
            subscribe_muscles(self, itf.TOPIC_MUSCLE_REQUEST, self._names, self._on_request,
                              self.reject, strict=False),
            subscribe(self, itf.TOPIC_PLANT_FAULT, itf.decode_plant_fault, self._on_plant_fault,
                      self.reject, msg_type=PlantFault)]
        if self.interlock.mode in FF_MODES:
            self._subscriptions_made.append(subscribe_feedforward(
                self, self.joint_name, self.output_unit, self._on_feedforward, self.reject))
        self._hold('inactive (lifecycle): safe state until activated')

    def on_activate(self, state):
        """Let commands pass (after a fresh joint state and request)."""
        return self.transition('activate', self._activate)

    def _activate(self):
        self._lifecycle_hold = None
        self._apply_hold()

    def on_deactivate(self, state):
        """Send the safe state now and hold it."""
        return self.transition('deactivate', lambda: self._hold(
            'inactive (lifecycle): safe state until activated'))

    def on_cleanup(self, state):
        """Unsubscribe the inputs; the safe state holds."""
        return self.transition('cleanup', self._cleanup)

    def _cleanup(self):
        self._unsubscribe()
        self._hold('unconfigured (lifecycle): safe state until configured and activated')

    def on_shutdown(self, state):
        """Send the safe state, unsubscribe."""
        return self.transition('shutdown', self._cleanup_for('finalized (lifecycle): shut down, '
                                                             'safe state'))

    def on_error(self, state):
        """Send the safe state, unsubscribe (the node ends unconfigured)."""
        return self.transition('error processing', self._cleanup_for(
            'unconfigured (lifecycle, after an error): safe state until configured and '
            'activated'))

    def _cleanup_for(self, reason):
        def step():
            self._hold(reason)
            self._unsubscribe()
        return step

    def _hold(self, reason):
        """Hold the safe state: it goes out in this call, then every 10 ms on the tick."""
        self._lifecycle_hold = reason
        self._apply_hold()

    def _apply_hold(self):
        """Hold for the lifecycle or the no-model interlock, else release; publish, report."""
        reason = self._lifecycle_hold or self.interlock.reason
        if reason is not None:
            self.sup.hold(reason)
        elif self.sup.hold_reason is not None:
            self.sup.release()
        self._on_tick()
        self._publish_diagnostics()

    def _on_feedforward(self, ff, stamp):
        if not self.interlock.on_feedforward(ff.model_type):
            return
        if self.interlock.engaged:
            self.get_logger().warning(f'safe state: {self.interlock.reason}')
        else:
            self.get_logger().info(f'feedforward model in force (model_type {ff.model_type}): '
                                   'the no-model interlock lets go')
        self._apply_hold()

    def _unsubscribe(self):
        for sub in self._subscriptions_made:
            unsubscribe(self, sub)
        self._subscriptions_made = []

    # ------------------------------------------------------------------ reset
    def _on_reset_service(self, request, response):
        try:
            response.success, response.message = self.reset()
        except Exception as exc:   # noqa: B902 - a service call must not kill the node
            response.success, response.message = False, f'{type(exc).__name__}: {exc}'
        return response

    def reset(self):
        """
        Leave a trip if the inputs are fresh and sane; return ``(success, message)``.

        The message is the refusal reason, or what was done.
        """
        if self._limits_mismatch is not None:
            return False, f'cannot reset: {self._limits_mismatch}'
        if self.interlock.engaged:
            return False, f'cannot reset: {self.interlock.reason}'
        if self.sup.trip_reason is None:
            return True, f'not tripped: nothing to reset (state {self.sup.state})'
        second = self._second_publisher()
        if second != self._second_reason:    # the diagnostics name what reset saw
            self._second_reason = second
            self._publish_diagnostics()
        if second is not None:
            self.get_logger().warning(f'reset refused: {second}', throttle_duration_sec=1.0)
            return False, f'cannot reset: {second}'
        if self.sup.trip_reason is None:
            return True, f'not tripped: nothing to reset (state {self.sup.state})'
        done, why = self.sup.reset(self._now(), self._steady_s())
        if not done:
            self.get_logger().warning(f'reset refused: {why}', throttle_duration_sec=1.0)
            return False, f'cannot reset: {why}'
        self.get_logger().info('reset: commands pass again')
        self._reported = None
        self._publish_diagnostics()
        held = self.sup.hold_reason
        return True, ('reset: commands pass again' if held is None
                      else f'reset: the trip is cleared; {held}')

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _steady_s(self) -> float:
        return self._steady.now().nanoseconds * 1e-9

    def _on_peer_limits(self, mismatch):
        """Trip on a mismatch with the peer's shared limits (a reset is refused while it lasts)."""
        self._limits_mismatch = mismatch
        if mismatch is not None:
            self.sup.trip(mismatch, self._now())
            self._on_tick()
            if self.sup.trip_reason != mismatch:      # tripped before: say it anyway
                self.get_logger().error(mismatch)

    def _on_joint(self, theta, stamp):
        now_s = self._now()
        ignored = dict(self.sup.ignored)
        self.sup.on_joint_state(theta, itf.stamp_to_ns(stamp.sec, stamp.nanosec) * 1e-9, now_s)
        # the requests that came before this sample (held until it was checked) go out now
        for applied, _, (req_stamp, gains) in self.sup.pass_held(now_s):
            self._send(req_stamp, applied, gains)
        self._reject_ignored(ignored, itf.TOPIC_MUSCLE_REQUEST,
                             ('request stamped too far in the past',))
        self._on_tick()

    def _on_request(self, req, stamp):
        stamp_s = itf.stamp_to_ns(stamp.sec, stamp.nanosec) * 1e-9
        ignored = dict(self.sup.ignored)
        cmd = SideCommand(req.V_right_V, req.V_left_V, _digital(req.clutch_right),
                          _digital(req.clutch_left))
        gains = None if req.gain_right is None else (req.gain_right, req.gain_left)
        applied = self.sup.on_request(cmd, stamp_s, self._now(), tag=(stamp, gains))
        self._reject_ignored(ignored, itf.TOPIC_MUSCLE_REQUEST)
        if applied is not None:
            self._send(stamp, applied, gains)
        self._on_tick()

    def _reject_ignored(self, before, topic, reasons=None):
        """Count a message the core ignored since ``before`` as rejected, naming why."""
        grown = [why for why, n in self.sup.ignored.items() if n > before.get(why, 0)
                 and (reasons is None or why in reasons)]
        if grown:
            self.reject(topic, ', '.join(grown))

    def _send(self, stamp, applied, gains):
        """Publish a command the core handed out for a request (no ramp gain when safe)."""
        if applied == SAFE_COMMAND or gains is None:
            gains = (0.0, 0.0)
        self._stamp = stamp
        self._publish(stamp, applied, gains)

    def _on_plant_fault(self, faults, stamp):
        if not faults:                       # the plant says all its faults are gone
            self.sup.clear_fault()
        elif faults in SAFE_STATE_FAULTS:    # the plant is at the safe state, not at ours
            if not self.sup.on_link_restart(faults, self._now()):
                self.get_logger().info('plant link restarted while the safe state was out: '
                                       'the slew starts from 0 V anyway')
            self._on_tick()
        else:
            self.sup.report_fault(faults, self._now())
            self._on_tick()

    def _on_callback_error(self, what, exc):
        """Trip (the safe state goes out): a callback failed half-way (the barrier caught it)."""
        self.sup.trip(f'internal error in {what}: {type(exc).__name__}: {exc}', self._now())
        self._on_tick()

    def _second_publisher(self):
        """Return the trip reason for a second publisher on muscle_command or muscle_request."""
        for topic, name, rule in (
                (self._command_topic, 'muscle_command', 'only the safety supervisor may '
                 'command the plant'),
                (self._request_topic, 'muscle_request', 'one controller (the clutch scheduler) '
                 'answers each joint sample')):
            if self.count_publishers(topic) > 1:
                return (f'second publisher on {name} ({", ".join(publishers_of(self, topic))}): '
                        f'{rule}')
        return None

    def _check_graph(self):
        reason = self._second_publisher()
        changed, self._second_reason = reason != self._second_reason, reason
        if reason is not None:
            self.sup.trip(reason, self._now())     # the first reason of a trip is kept
            self._on_tick()
        if changed:
            # a trip's first reason stays its message (first out: a watchdog may have tripped
            # first); the diagnostics name a second publisher that came or went at once
            self._publish_diagnostics()

    def _on_tick(self):
        out = self.sup.tick(self._now(), self._steady_s())
        if out is not None:          # the safe state goes out before the log and diagnostics
            self._publish(self._stamp, out, (0.0, 0.0))
        self._report()

    def _report(self):
        reason = self.sup.trip_reason
        if reason is not None and reason != self._reported:
            self._reported = reason
            self.get_logger().error(f'safe state: {reason}')
            self._publish_diagnostics()

    def _publish_diagnostics(self):
        state = self.sup.state
        level = {RUNNING: OK, TRIPPED: ERROR}.get(state, WARN)
        message = self.sup.trip_reason or (
            'running' if state == RUNNING else self.sup.hold_reason if state == INACTIVE
            else 'waiting for inputs (safe state)')
        if state == INACTIVE and self._lifecycle_hold is None and self.interlock.engaged:
            # held by the no-model interlock alone: say so, apart from a lifecycle INACTIVE
            state, message = INTERLOCK, f'interlock: {self.interlock.reason}'
        self.diag.publish(level, message, (
            ('state', state), ('interlock', self.interlock.reason or (
                'released' if self.interlock.mode in FF_MODES else 'off')),
            ('second_publisher', self._second_reason or 'none'),
            *self.sup.ignored.items(), *self.sup.enforced.items(),
            ('rejected', self.reject.total)))

    def _publish(self, stamp, cmd, gains):
        self.pub.publish(muscle_command(stamp, self._names, cmd, gains))


def _digital(value):
    """Pass 0.0/1.0 through as ints; anything else unchanged (the stage refuses it)."""
    return int(value) if value in (0.0, 1.0) else value


def main(args=None):
    """Run the ``safety_supervisor`` node."""
    return run(SafetySupervisor, args)


if __name__ == '__main__':
    raise SystemExit(main())
