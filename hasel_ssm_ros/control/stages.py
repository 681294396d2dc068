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
The controller's stages, one class per ROS node of the control graph.

:class:`~hasel_ssm_ros.control.pipeline.ControlPipeline` calls them in order within one sample
(the offline benchmark); the ``feedforward``, ``pi_feedback`` and ``clutch_scheduler`` nodes
each own one of them and exchange their inputs and outputs on topics.  Same code, so the two
can be compared.  The fourth stage, the safety supervisor, is
:class:`~hasel_ssm_ros.control.safety.SafetyStage`.
"""

from __future__ import annotations

from dataclasses import dataclass
import threading
import time
from typing import Callable

from hasel_ssm_ros.control.ema import EmaFilter
from hasel_ssm_ros.control.pi import PiController
from hasel_ssm_ros.control.safety import SideCommand
from hasel_ssm_ros.control.scheduler import ClutchScheduler, SchedulerOutput, SchedulerParams
from hasel_ssm_ros.model.codec import model_type_of
from hasel_ssm_ros.model.hysteresis import TurningPoints


def check_joint_model(model, output_unit: str = 'rad', V_range_V=None) -> None:
    """
    Refuse a model that cannot serve as the feedforward ``V_ff = g^-1(s_d)``.

    Parameters
    ----------
    model : SlowManifold-like
        Needs an ``inverse`` method and units V -> ``output_unit``.
    output_unit : str, optional
        Unit of the observable ``s`` the graph runs on: 'rad' (a joint angle, the
        antagonistic joint's) or 'm' (a single muscle's stroke).
    V_range_V : (float, float), optional
        Voltages the actuator takes, in V: the model's calibrated range ``[u_min, u_max]``
        must lie inside (a single muscle: ``(0, V_max)``, a muscle only pulls).  None (the
        antagonistic joint, whose signed model spans both sides) checks no range.

    Raises
    ------
    ValueError
        Naming what is wrong (one line).

    """
    if not callable(getattr(model, 'inverse', None)):
        raise ValueError(f'model must have an inverse(theta_d) method, got '
                         f'{type(model).__name__}')
    units = (getattr(model, 'input_unit', 'V'), getattr(model, 'output_unit', 'rad'))
    if units[0] != 'V' or units[1] != output_unit:
        if output_unit == 'rad':
            raise ValueError(f'the joint model must map V to rad, got {units[0]} -> '
                             f'{units[1]}')
        raise ValueError(f'the model maps {units[0]} -> {units[1]}, but parameter '
                         f'output_unit is {output_unit!r}: it must map V -> {output_unit}')
    if V_range_V is not None:
        lo, hi = (float(v) for v in V_range_V)
        u_min, u_max = float(model.u_min), float(model.u_max)
        if not lo <= u_min < u_max <= hi:
            raise ValueError(f'the model is calibrated on [{u_min:g}, {u_max:g}] V, outside '
                             f'the voltages the muscle takes [{lo:g}, {hi:g}] V')


@dataclass(frozen=True)
class ModelInForce:
    """
    One feedforward model as the stage uses it, swapped in as a whole (never mutated).

    Attributes
    ----------
    model : SlowManifold or RateAwareModel
        The model ``s = g(V)`` (its dense inverse table built).
    inverse : callable
        Its ``inverse``: ``g^-1(s_d)``, or ``g^-1(s_d + tau(s_d) * s_d_dot)`` when
        ``rate_aware``.
    rate_aware : bool
        Whether ``inverse`` takes the reference's rate ``theta_d_dot``.
    model_type : str
        Its ``model_type`` (:data:`~hasel_ssm_ros.model.codec.MODEL_TYPES`).
    hysteretic : bool
        Whether ``inverse`` takes the operator's state (a
        :class:`~hasel_ssm_ros.model.hysteresis.HysteresisModel`).

    """

    model: object
    inverse: Callable
    rate_aware: bool
    model_type: str
    hysteretic: bool = False


@dataclass(frozen=True)
class FeedforwardSample:
    """
    The feedforward of one sample, every field from the same model.

    Attributes
    ----------
    V_ff_V : float
        ``V_ff`` in V (0 without a model).
    theta_d_dot : float
        The rate the model used, in output_unit/s (0 for a static model or none).
    model_type : str
        ``model_type`` of the model that gave ``V_ff`` (``''``: none).
    model : object
        That model (None: none).

    """

    V_ff_V: float
    theta_d_dot: float
    model_type: str
    model: object = None


class FeedforwardStage:
    """
    Inverse slow-manifold feedforward ``V_ff = g^-1(theta_d)`` with range protection.

    ``theta_d`` is clipped to the model's calibrated image by the model's dense inverse, and
    ``V_ff`` to ``[V_lo, V_max]`` (``V_lo = -V_max`` by default: the signed antagonistic
    joint).  Without a model ``V_ff = 0``.

    A hysteresis model inverts from its operator's state, which the stage rebuilds from the
    *applied* input (:meth:`observe_applied`: ``muscle_command``, ``V_right - V_left`` on the
    joint), never from its own ``V_ff``; the applied history's turning points
    (:class:`~hasel_ssm_ros.model.hysteresis.TurningPoints`) give a model put in force later
    its exact state.

    Parameters
    ----------
    model : SlowManifold or None
        Signed joint model ``theta = g(V)`` (V -> rad), or a single muscle's ``s = g(V)``
        (V -> ``output_unit``).
    V_max_V : float
        Voltage bound in V.
    output_unit : str, optional
        Unit of the observable the model must map to (see :func:`check_joint_model`).
    V_lo_V : float, optional
        Lowest ``V_ff`` in V (default ``-V_max``; 0 for a single muscle, which only pulls:
        its models are then also refused unless calibrated within ``[0, V_max]``).

    """

    __slots__ = ('_in_force', '_V_max', '_V_lo', '_unit', '_range', '_memory', '_op')

    def __init__(self, model, V_max_V: float, output_unit: str = 'rad',
                 V_lo_V: float = None):
        self._V_max = float(V_max_V)
        self._V_lo = -self._V_max if V_lo_V is None else float(V_lo_V)
        self._unit = output_unit
        self._range = None if V_lo_V is None else (self._V_lo, self._V_max)
        # the model in force (ModelInForce) or None: ONE reference, replaced in one
        # assignment, read once per sample (so V_ff and model_type never mix two models)
        self._in_force = None
        # the applied input's memory, and (entry, operator state) for a hysteresis model:
        # one tuple, replaced in one assignment
        self._memory = TurningPoints()
        self._op = (None, ())
        if model is not None:
            self.set_model(model)

    @property
    def model(self):
        """Return the model in force (None if none)."""
        entry = self._in_force
        return None if entry is None else entry.model

    @property
    def in_force(self):
        """Return the :class:`ModelInForce` (None without a model): read it once per use."""
        return self._in_force

    def set_model(self, model):
        """
        Put a new model in force; on a bad one raise ``ValueError`` and keep the old one.

        A model whose dense inverse table is not built yet (``build_inverse``) is built
        first, in the caller's thread; :class:`ModelLoader` does that off the control path.

        Parameters
        ----------
        model : SlowManifold
            The new joint model.

        """
        self.check(model)
        build = getattr(model, 'build_inverse', None)
        if build is not None:
            build()            # never leave the table to the first compute() (control path)
        # compute() and sample() read only this: one atomic swap of the model, its inverse,
        # whether it takes the reference's rate (a RateAwareModel) or not, and its type
        self._in_force = ModelInForce(model, model.inverse,
                                      bool(getattr(model, 'rate_aware', False)),
                                      model_type_of(model),
                                      bool(getattr(model, 'hysteretic', False)))

    def check(self, model) -> None:
        """
        Refuse (``ValueError``, one line) a model this stage cannot use; see ``set_model``.

        Parameters
        ----------
        model : SlowManifold
            The candidate: units V -> the stage's ``output_unit``, and (single muscle) a
            calibrated range within ``[0, V_max]``.

        """
        check_joint_model(model, self._unit, self._range)

    def clear_model(self):
        """Drop the model: ``V_ff = 0`` from now on."""
        self._in_force = None

    def observe_applied(self, u_V: float) -> None:
        """
        Record the input the muscle was driven with (after the PI and the safety stage).

        Parameters
        ----------
        u_V : float
            The applied input in V (``V_right - V_left`` on the joint); a non-finite one is
            ignored.

        """
        u = float(u_V)
        if u != u or u in (float('inf'), float('-inf')):
            return
        self._memory.add(u)
        entry, state = self._op
        current = self._in_force
        if current is not None and current.hysteretic:
            if entry is current:
                self._op = (entry, current.model.advance(state, u))
            else:
                self._op = (current, self._memory.play_state(current.model.play_half_widths))

    def reset_memory(self) -> None:
        """Forget the applied history: the muscle has rested at 0 V (a restart)."""
        self._memory.reset()
        self._op = (None, ())

    def operator_state(self, entry=None) -> tuple:
        """Return the hysteresis operator's state for ``entry`` (default the model in force)."""
        entry = self._in_force if entry is None else entry
        if entry is None or not entry.hysteretic:
            return ()
        held, state = self._op
        if held is entry:
            return state
        state = self._memory.play_state(entry.model.play_half_widths)
        self._op = (entry, state)
        return state

    def compute(self, theta_d_rad: float, theta_d_dot_rad_per_s: float = 0.0) -> float:
        """
        Return ``V_ff`` in V for a desired angle ``theta_d`` in rad and its rate.

        The static SM gives ``g^-1(theta_d)`` and ignores the rate; a rate-aware model
        (:class:`~hasel_ssm_ros.model.rate_aware.RateAwareModel`) gives
        ``g^-1(theta_d + tau(theta_d) * theta_d_dot)``.  Either is then clipped to
        ``[V_lo, V_max]``.

        Parameters
        ----------
        theta_d_rad : float
            Desired joint angle in rad (finite; the caller checks), or stroke in m.
        theta_d_dot_rad_per_s : float, optional
            Its time derivative in rad/s (m/s for a stroke); a non-finite one counts as 0.

        """
        return self._compute(self._in_force, theta_d_rad, theta_d_dot_rad_per_s)

    def sample(self, theta_d_rad: float, theta_d_dot_rad_per_s: float = 0.0) -> \
            FeedforwardSample:
        """
        Return ``V_ff``, the rate used and the ``model_type``, all from one model.

        The model in force is read once (another thread may swap it meanwhile: this
        sample is then wholly the old model's).

        Parameters
        ----------
        theta_d_rad : float
            Desired joint angle in rad (finite; the caller checks), or stroke in m.
        theta_d_dot_rad_per_s : float, optional
            Its time derivative in rad/s (m/s for a stroke); a non-finite one counts as 0.

        """
        entry = self._in_force             # read once: another thread may swap it
        v = self._compute(entry, theta_d_rad, theta_d_dot_rad_per_s)
        if entry is None:
            return FeedforwardSample(v, 0.0, '')
        return FeedforwardSample(v, float(theta_d_dot_rad_per_s) if entry.rate_aware else 0.0,
                                 entry.model_type, entry.model)

    def _compute(self, entry, theta_d_rad, theta_d_dot_rad_per_s) -> float:
        if entry is None:
            return 0.0
        if entry.hysteretic:
            v = entry.inverse(float(theta_d_rad), float(theta_d_dot_rad_per_s),
                              self.operator_state(entry))
        elif entry.rate_aware:
            v = entry.inverse(float(theta_d_rad), float(theta_d_dot_rad_per_s))
        else:
            v = entry.inverse(float(theta_d_rad))
        vmax, vlo = self._V_max, self._V_lo
        return vmax if v > vmax else (vlo if v < vlo else v)


class ModelLoader:
    """
    Put new models in force in a :class:`FeedforwardStage` from a worker thread.

    The caller (a parameter callback on the control thread) validates a model cheaply and
    :meth:`submit` s it; the worker builds its dense inverse table (``build_inverse``, a few
    ms at most, paused every chunk so that the control thread gets the GIL) and swaps it into
    the stage in one assignment.  The latest submission wins: a model submitted while an
    older one is being built replaces it, and :meth:`submit` of None clears the stage at once
    (so no older build can come in force after it).

    Parameters
    ----------
    stage : FeedforwardStage
        Where the models go.
    on_swap : callable, optional
        ``on_swap(model, build_s)`` after a model came in force, ``on_swap(None, exc)`` if its
        build failed (the old model stays); called in the worker thread.
    pause_s : float, optional
        Pause between chunks of the table build in s (see ``SlowManifold.build_inverse``).

    """

    def __init__(self, stage: FeedforwardStage, on_swap=None, pause_s: float = 5e-5):
        self._stage = stage
        self._on_swap = on_swap
        self._pause_s = float(pause_s)
        self._cv = threading.Condition()
        self._generation = 0
        self._pending = None
        self._busy = False
        self._closed = False
        self._thread = threading.Thread(target=self._run, name='feedforward-model-loader',
                                        daemon=True)
        self._thread.start()

    def submit(self, model) -> None:
        """
        Queue ``model`` for the stage (built in the worker), or clear the stage now (None).

        Parameters
        ----------
        model : SlowManifold or None
            An already validated joint model (``check_joint_model``), its table built or not.

        """
        with self._cv:
            self._generation += 1
            if model is None:
                self._pending = None
                self._stage.clear_model()
            else:
                self._pending = (self._generation, model)
            self._cv.notify_all()

    def wait_idle(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` s until no model is waiting or being built; tell if so."""
        with self._cv:
            return self._cv.wait_for(lambda: self._pending is None and not self._busy,
                                     timeout_s)

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the worker (a build in progress is finished, not swapped in)."""
        with self._cv:
            self._closed = True
            self._pending = None
            self._cv.notify_all()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

    def _run(self):
        while True:
            with self._cv:
                while self._pending is None and not self._closed:
                    self._cv.wait()
                if self._closed:
                    return
                generation, model = self._pending
                self._pending = None
                self._busy = True
            t0 = time.monotonic()
            error = None
            try:
                model.build_inverse(pause_s=self._pause_s)
            except Exception as exc:   # noqa: B902 - a worker must not die; reported below
                error = exc
            with self._cv:
                current = generation == self._generation and not self._closed
                if current and error is None:
                    try:
                        self._stage.set_model(model)
                    except Exception as exc:   # noqa: B902 - as above
                        error = exc
                self._busy = False
                self._cv.notify_all()
            if current and self._on_swap is not None:
                try:
                    if error is None:
                        self._on_swap(model, time.monotonic() - t0)
                    else:
                        self._on_swap(None, error)
                except Exception:   # noqa: B902 - a failing report must not stop the worker
                    pass


class FeedbackStage:
    """
    EMA-filtered PI feedback ``V_fb`` for the antagonistic joint or a single muscle.

    Parameters
    ----------
    kp_V_per_rad, ki_V_per_rad_s : float
        PI gains in V per unit of the observable (V/rad and V/(rad s) for a joint angle;
        V/m and V/(m s) for a single muscle's stroke, whose error is in m).
    T_s_s : float
        Sampling period in s.
    ema_alpha : float
        EMA factor of the measurement filter.
    V_max_V : float
        Voltage bound in V (the active side's signed-frame bounds are ``[0, V_max]`` right
        and ``[-V_max, 0]`` left).
    dV_max_V : float
        Slew bound per sample in V (for the conditional integration).

    Notes
    -----
    The PI integrator is reset whenever the active side ``sigma`` changes and held while no
    side is active or the scheduler holds (see :mod:`hasel_ssm_ros.control.pipeline`).
    A single muscle is the right side for good (``sigma = +1``, never held): its total
    ``V_ff + V_fb`` is unipolar, and the conditional integration runs against ``[0, V_max]``
    (integration that would push a total below 0 V, or above ``V_max``, is frozen).

    """

    __slots__ = ('ema', 'pi', '_V_max', '_dV_max', '_sigma')

    def __init__(self, kp_V_per_rad: float, ki_V_per_rad_s: float, T_s_s: float,
                 ema_alpha: float, V_max_V: float, dV_max_V: float):
        self.ema = EmaFilter(ema_alpha)
        self.pi = PiController(kp_V_per_rad, ki_V_per_rad_s, T_s_s)
        self._V_max = float(V_max_V)
        self._dV_max = float(dV_max_V)
        self._sigma = 0

    def filter_measurement(self, theta_meas_rad: float) -> float:
        """
        Feed one measurement to the EMA and return ``theta~`` in rad.

        Parameters
        ----------
        theta_meas_rad : float
            Measured angle in rad (finite).

        """
        return self.ema.update(theta_meas_rad)

    def update(self, theta_d_rad: float, theta_f_rad: float, V_ff_V: float, sigma: int,
               hold: bool, V_prev_side_V: float) -> float:
        """
        Return ``V_fb`` in V (signed) for one sample.

        Parameters
        ----------
        theta_d_rad : float
            Desired angle in rad.
        theta_f_rad : float
            Filtered angle ``theta~`` in rad (from :meth:`filter_measurement`).
        V_ff_V : float
            Feedforward in V that the feedback is added to (0 in 'fb').
        sigma : int
            Active side: +1 right, -1 left, 0 none.
        hold : bool
            The scheduler forces both voltages to zero (freeze the integrator).
        V_prev_side_V : float
            Voltage applied to the active side at the previous sample in V (>= 0).

        """
        if sigma != self._sigma:
            self._sigma = sigma
            self.pi.reset()
        e = theta_d_rad - theta_f_rad
        if sigma > 0:
            return self.pi.update(e, V_ff_V, 0.0, self._V_max, V_prev_side_V, self._dV_max,
                                  hold)
        if sigma < 0:
            return self.pi.update(e, V_ff_V, -self._V_max, 0.0, -V_prev_side_V, self._dV_max,
                                  hold)
        return self.pi.update(e, V_ff_V, 0.0, 0.0, None, self._dV_max, True)

    def retune(self, kp_V_per_rad: float, ki_V_per_rad_s: float, ema_alpha: float):
        """
        Change gains and filter factor at run time, keeping the integral and the filter state.

        Parameters
        ----------
        kp_V_per_rad, ki_V_per_rad_s : float
            New PI gains.
        ema_alpha : float
            New EMA factor.

        """
        pi = PiController(kp_V_per_rad, ki_V_per_rad_s, self.pi.T_s_s)
        ema = EmaFilter(ema_alpha)
        pi.reset(self.pi.integral_rad_s)
        if self.ema.value is not None:
            ema.reset(self.ema.value)
        self.pi, self.ema = pi, ema

    def reset_pi(self):
        """Reset the PI and forget the active side (the filter keeps its state)."""
        self.pi.reset()
        self._sigma = 0

    def reset(self):
        """Reset the filter and the PI (no side active)."""
        self.ema.reset()
        self.pi.reset()
        self._sigma = 0


class SideMapper:
    """
    The clutch transition and muscle-mapping stage: side request, state machine, side voltages.

    Parameters
    ----------
    scheduler : SchedulerParams
        ``tau_eng``, ``tau_ramp``, ``tau_cool`` and ``T_s``.
    eps_V : float
        Dead zone in V on ``|V_ff|`` (ff modes) or ``|u|`` (open loop).
    eps_theta_rad : float
        Dead zone in rad on ``|theta_d|`` ('fb' mode).

    """

    __slots__ = ('scheduler', '_eps_V', '_eps_theta')

    def __init__(self, scheduler: SchedulerParams, eps_V: float, eps_theta_rad: float):
        self.scheduler = ClutchScheduler(scheduler)
        self._eps_V = float(eps_V)
        self._eps_theta = float(eps_theta_rad)

    def request_from_voltage(self, V_V: float) -> int:
        """
        Return the side requested by a signed voltage (``V_ff`` or open-loop ``u``).

        Parameters
        ----------
        V_V : float
            Signed voltage in V.

        """
        eps = self._eps_V
        return 1 if V_V > 0.0 and V_V >= eps else (-1 if V_V < 0.0 and -V_V >= eps else 0)

    def request_from_angle(self, theta_d_rad: float) -> int:
        """
        Return the side requested by the sign of ``theta_d`` ('fb' mode).

        Parameters
        ----------
        theta_d_rad : float
            Desired angle in rad.

        """
        eps = self._eps_theta
        return (1 if theta_d_rad > 0.0 and theta_d_rad >= eps
                else (-1 if theta_d_rad < 0.0 and -theta_d_rad >= eps else 0))

    def step(self, request: int) -> SchedulerOutput:
        """
        Advance the clutch state machine one sample.

        Parameters
        ----------
        request : int
            Requested side (+1, -1, or 0 for "keep").

        """
        return self.scheduler.step(request)

    @staticmethod
    def command(V_tot_V: float, sched: SchedulerOutput) -> SideCommand:
        """
        Map the signed total ``V_tot`` onto the active side (muscles only pull).

        Parameters
        ----------
        V_tot_V : float
            Signed total command in V.
        sched : SchedulerOutput
            This sample's scheduler output.

        Returns
        -------
        SideCommand
            ``gain * max(0, sigma V_tot)`` on the active side, 0 on the other, and the
            scheduler's clutch outputs.

        """
        sigma = sched.active_side
        if sigma > 0:
            m = sched.gain * V_tot_V if V_tot_V > 0.0 else 0.0
            return SideCommand(m, 0.0, sched.clutch_right, sched.clutch_left)
        if sigma < 0:
            m = -sched.gain * V_tot_V if V_tot_V < 0.0 else 0.0
            return SideCommand(0.0, m, sched.clutch_right, sched.clutch_left)
        return SideCommand(0.0, 0.0, sched.clutch_right, sched.clutch_left)

    def reset(self):
        """Return the scheduler to ``IDLE``."""
        self.scheduler.reset()

    def observe_applied(self, requested: SideCommand, applied: SideCommand) -> bool:
        """
        Compare what the plant got with what this stage asked for; restart if overridden.

        When a clutch this stage asked to engage was released downstream (the safety
        supervisor's safe state), the joint is no longer where the state machine thinks it
        is: the scheduler returns to ``IDLE``, so that the next switch runs the whole
        sequence again (``tau_eng`` with both voltages at zero, then the ``tau_ramp`` ramp)
        instead of resuming at full gain.

        Parameters
        ----------
        requested : SideCommand
            The command this stage sent for a sample.
        applied : SideCommand
            The command the plant was given for the same sample.

        Returns
        -------
        bool
            True if the scheduler was restarted.

        """
        if (requested[2] >= 0.5 and applied[2] < 0.5) or \
                (requested[3] >= 0.5 and applied[3] < 0.5):
            self.scheduler.reset()
            return True
        return False
