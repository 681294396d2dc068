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
One sample of the whole joint controller (paper, Methods "Control design and implementation").

``ControlPipeline.step`` runs, at ``T_s`` (1 ms in the paper):

1. the EMA ``theta~ = EMA(theta_meas)``;
2. the feedforward ``V_ff = g^{-1}(theta_d)`` from the slow-manifold model (the model clips
   ``theta_d`` to its calibrated image), or ``g^{-1}(theta_d + tau(theta_d) theta_d_dot)``
   from a rate-aware model (our extension; ``theta_d_dot`` in rad/s is ``step``'s optional
   argument), clipped to ``[-V_max, V_max]``; zero in the 'fb' and 'open_loop' modes;
3. the requested side: ``sign(V_ff)`` if ``|V_ff| >= eps_V`` (the ff modes), ``sign(theta_d)``
   if ``|theta_d| >= eps_theta`` ('fb'), ``sign(u_open)`` if ``|u_open| >= eps_V``
   ('open_loop'), else 0; the clutch scheduler turns it into the active side ``sigma``, the
   ramp gain and the hold flag;
4. the PI ('fb', 'ff+fb') on ``e = theta_d - theta~`` with conditional integration against the
   signed-frame bounds of the active side (``[0, V_max]`` right, ``[-V_max, 0]`` left), the
   previously applied voltage of that side and ``dV_max``; held while ``sigma = 0`` or the
   scheduler holds, and reset whenever ``sigma`` changes (see below);
5. ``V_tot = V_ff + V_fb`` (``u_open`` in 'open_loop'); the magnitude
   ``m = gain max(0, sigma V_tot)`` goes to the active side, 0 to the other (muscles only pull);
6. the safety stage, on the measured (unfiltered) angle.

Signed convention: ``V > 0`` is the right muscle, ``V < 0`` the left one; ``theta`` (rad) grows
when the right muscle pulls.

The PI integrator is reset on every side switch: the integral of one muscle's correction says
nothing about the other muscle, and under conditional integration a carried-over integral of
the wrong sign can keep the tentative command outside the new side's bounds for good (the
integrator frozen, the output at 0 V, the joint at rest and the error constant).

A non-finite input the mode uses (``theta_meas``; ``theta_d`` in the ff/fb modes; ``u_open`` in
'open_loop') trips the safety stage instead of entering the filter or the integrator. While the
safety stage is tripped the scheduler is held in ``IDLE`` and the PI is reset, so after
:meth:`SafetyStage.reset` a side is engaged again with the full ``tau_eng`` / ``tau_ramp``
sequence.
"""

from collections import deque
from dataclasses import dataclass, field
import math
import numbers
from typing import Optional

from hasel_ssm_ros.control.ema import EmaFilter
from hasel_ssm_ros.control.pi import PiController
from hasel_ssm_ros.control.safety import SafetyLimits, SafetyStage, SideCommand
from hasel_ssm_ros.control.scheduler import ClutchScheduler, Phase, SchedulerParams
from hasel_ssm_ros.control.stages import (check_joint_model, FeedbackStage, FeedforwardStage,
                                          SideMapper)
from hasel_ssm_ros.limits import T_S_S

#: Controller modes: feedforward only, feedback only, combined, and open loop (excitation).
MODES = ('ff', 'fb', 'ff+fb', 'open_loop')

_isfinite = math.isfinite


def _finite_arg(name: str, value) -> bool:
    try:
        return _isfinite(value)
    except TypeError:
        raise ValueError(f'{name} must be a real number, got {value!r}') from None


def _real(name: str, value, lo: float = 0.0, lo_open: bool = False,
          hi: Optional[float] = None) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f'{name} must be a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value!r}')
    if value < lo or (lo_open and value == lo):
        raise ValueError(f"{name} must be {'>' if lo_open else '>='} {lo}, got {value!r}")
    if hi is not None and value > hi:
        raise ValueError(f'{name} must be <= {hi}, got {value!r}')
    return value


@dataclass(frozen=True)
class ControllerConfig:
    """
    Configuration of :class:`ControlPipeline`.

    Parameters
    ----------
    mode : str
        'ff' (feedforward ``V_ff`` only), 'fb' (PI ``V_fb`` only), 'ff+fb' (both) or
        'open_loop' (the caller's ``u_open`` in V, for excitation); required.
    kp_V_per_rad : float
        PI proportional gain ``k_p`` in V/rad, >= 0.
    ki_V_per_rad_s : float
        PI integral gain ``k_i`` in V/(rad s), >= 0.
    ema_alpha : float
        EMA smoothing factor ``alpha`` in (0, 1].
    T_s_s : float
        Sampling period ``T_s`` in s, > 0; must equal ``scheduler.T_s_s``.
    eps_V : float
        Dead zone in V on ``|V_ff|`` (ff modes) or ``|u_open|`` (open loop) below which no
        side is requested, >= 0.
    eps_theta_rad : float
        Dead zone in rad on ``|theta_d|`` in 'fb' mode, >= 0.
    scheduler : SchedulerParams
        Clutch timing ``tau_eng``, ``tau_ramp``, ``tau_cool``.
    limits : SafetyLimits
        Saturation, slew and joint-angle limits; ``V_max`` also bounds ``V_ff`` and the PI.
    schedule_lag_samples : int
        Samples by which the PI learns the active side, the scheduler's hold and the applied
        voltage, >= 0.  0 (default) is the one-process order of the paper: the scheduler steps
        first and the PI sees this sample's side and hold.  In the node graph
        ``pi_feedback`` learns them from ``muscle_command``, the previous sample's output:
        1 mirrors that data flow, so the offline loop can be compared with the graph's.

    Raises
    ------
    ValueError
        Naming the offending field.

    """

    mode: str
    kp_V_per_rad: float = 0.0
    ki_V_per_rad_s: float = 0.0
    ema_alpha: float = 0.2
    T_s_s: float = T_S_S
    eps_V: float = 300.0
    eps_theta_rad: float = 0.01
    scheduler: SchedulerParams = field(default_factory=SchedulerParams)
    limits: SafetyLimits = field(default_factory=SafetyLimits)
    schedule_lag_samples: int = 0

    def __post_init__(self):
        """Validate the fields."""
        if self.mode not in MODES or not isinstance(self.mode, str):
            raise ValueError(f'mode must be one of {MODES}, got {self.mode!r}')
        put = object.__setattr__
        put(self, 'kp_V_per_rad', _real('kp_V_per_rad', self.kp_V_per_rad))
        put(self, 'ki_V_per_rad_s', _real('ki_V_per_rad_s', self.ki_V_per_rad_s))
        put(self, 'ema_alpha', _real('ema_alpha', self.ema_alpha, lo_open=True, hi=1.0))
        put(self, 'T_s_s', _real('T_s_s', self.T_s_s, lo_open=True))
        put(self, 'eps_V', _real('eps_V', self.eps_V))
        put(self, 'eps_theta_rad', _real('eps_theta_rad', self.eps_theta_rad))
        if not isinstance(self.scheduler, SchedulerParams):
            raise ValueError(f'scheduler must be a SchedulerParams, got '
                             f'{type(self.scheduler).__name__}')
        if not isinstance(self.limits, SafetyLimits):
            raise ValueError(f'limits must be a SafetyLimits, got {type(self.limits).__name__}')
        lag = self.schedule_lag_samples
        if isinstance(lag, bool) or not isinstance(lag, int) or lag < 0:
            raise ValueError(f'schedule_lag_samples must be an int >= 0, got {lag!r}')
        if not math.isclose(self.scheduler.T_s_s, self.T_s_s, rel_tol=1e-9):
            raise ValueError(f'scheduler.T_s_s ({self.scheduler.T_s_s!r} s) must equal T_s_s '
                             f'({self.T_s_s!r} s): the scheduler counts samples of T_s')


@dataclass(frozen=True)
class StepResult:
    """
    Everything one :meth:`ControlPipeline.step` computed.

    Attributes
    ----------
    theta_d_rad : float
        Reference ``theta_d`` in rad, as given.
    theta_filt_rad : float
        EMA-filtered angle ``theta~`` in rad (NaN before the first finite measurement).
    V_ff_V : float
        Feedforward ``V_ff`` in V (signed; 0 in 'fb' and 'open_loop').
    V_fb_V : float
        PI feedback ``V_fb`` in V (signed; 0 in 'ff' and 'open_loop').
    V_tot_V : float
        Signed total ``V_tot = V_ff + V_fb`` in V (``u_open`` in 'open_loop').
    V_right_V : float
        Voltage applied to the right muscle in V, after the safety stage.
    V_left_V : float
        Voltage applied to the left muscle in V, after the safety stage.
    clutch_right : int
        Applied right clutch output (0/1).
    clutch_left : int
        Applied left clutch output (0/1).
    phase : Phase
        Scheduler phase of this sample.
    active_side : int
        Scheduler side ``sigma``: +1 right, -1 left, 0 none.
    fault : str or None
        Safety fault of this sample (the latched reason while tripped), or None.

    """

    theta_d_rad: float
    theta_filt_rad: float
    V_ff_V: float
    V_fb_V: float
    V_tot_V: float
    V_right_V: float
    V_left_V: float
    clutch_right: int
    clutch_left: int
    phase: Phase
    active_side: int
    fault: Optional[str]


_SAFE_REQUEST = SideCommand(0.0, 0.0, 0, 0)


class ControlPipeline:
    """
    The joint controller, one sample per :meth:`step` call.

    Parameters
    ----------
    config : ControllerConfig
        Mode, gains, filter, dead zones, clutch timing and safety limits.
    model : SlowManifold, optional
        Signed joint slow manifold ``theta = g(V)`` (input in V, output in rad) whose
        ``inverse`` gives ``V_ff``; required in the 'ff' and 'ff+fb' modes, ignored otherwise.

    Raises
    ------
    ValueError
        If ``config`` is not a :class:`ControllerConfig`, or the mode needs a model and none
        (or one without ``inverse``, or with other units than V -> rad) is given.

    """

    def __init__(self, config: ControllerConfig, model=None):
        if not isinstance(config, ControllerConfig):
            raise ValueError(f'config must be a ControllerConfig, got {type(config).__name__}')
        ff = config.mode in ('ff', 'ff+fb')
        if ff:
            if model is None:
                raise ValueError(f"mode '{config.mode}' needs a slow-manifold model for the "
                                 'feedforward V_ff = g^-1(theta_d); got model=None')
            check_joint_model(model)
        self._config = config
        self._model = model
        self._ff = ff
        self._fb = config.mode in ('fb', 'ff+fb')
        self._open = config.mode == 'open_loop'
        lim = config.limits
        self._feedforward = FeedforwardStage(model if ff else None, lim.V_max_V)
        self._feedback = FeedbackStage(config.kp_V_per_rad, config.ki_V_per_rad_s,
                                       config.T_s_s, config.ema_alpha, lim.V_max_V,
                                       lim.dV_max_V)
        self._mapper = SideMapper(config.scheduler, config.eps_V, config.eps_theta_rad)
        self._scheduler = self._mapper.scheduler
        self._pi = self._feedback.pi
        self._ema = self._feedback.ema
        self._safety = SafetyStage(config.limits)
        # (side, hold, applied voltage of that side) of the last schedule_lag_samples samples,
        # oldest first; the graph's pi_feedback starts held on no side at 0 V
        lag = config.schedule_lag_samples
        self._lagged = deque([(0, True, 0.0)] * lag, maxlen=lag) if lag else None

    @property
    def config(self) -> ControllerConfig:
        """Return the configuration."""
        return self._config

    @property
    def model(self):
        """Return the slow-manifold joint model, or None if none was given."""
        return self._model

    @property
    def safety(self) -> SafetyStage:
        """Return the safety stage (``tripped`` reason, ``previous`` command, ``reset``)."""
        return self._safety

    @property
    def scheduler(self) -> ClutchScheduler:
        """Return the clutch scheduler."""
        return self._scheduler

    @property
    def pi(self) -> PiController:
        """Return the PI controller."""
        return self._pi

    @property
    def ema(self) -> EmaFilter:
        """Return the EMA filter of the measured angle."""
        return self._ema

    def reset(self):
        """Reset filter, PI, scheduler (to ``IDLE``) and the safety latch."""
        self._feedback.reset()
        self._mapper.reset()
        self._safety.reset()
        if self._lagged is not None:
            self._lagged.extend([(0, True, 0.0)] * self._lagged.maxlen)

    def _tripped_step(self, theta_d_rad, theta_meas_rad, reason=None) -> StepResult:
        safety = self._safety
        if reason is not None:
            safety.trip(reason)
        self._mapper.reset()
        self._feedback.reset_pi()
        if self._lagged is not None:            # the safe state: no side, held, 0 V
            self._lagged.append((0, True, 0.0))
        if _isfinite(theta_meas_rad):
            self._ema.update(theta_meas_rad)
        res = safety.apply(_SAFE_REQUEST, theta_meas_rad)
        cmd = res.command
        if self._ff:
            self._feedforward.observe_applied(cmd.V_right_V - cmd.V_left_V)
        theta_f = self._ema.value
        return StepResult(theta_d_rad, math.nan if theta_f is None else theta_f, 0.0, 0.0, 0.0,
                          cmd.V_right_V, cmd.V_left_V, cmd.clutch_right, cmd.clutch_left,
                          self._scheduler.phase, 0, res.fault)

    def step(self, theta_d_rad: float, theta_meas_rad: float,
             u_open_V: float = 0.0, theta_d_dot_rad_per_s: float = 0.0) -> StepResult:
        """
        Run one controller sample.

        Parameters
        ----------
        theta_d_rad : float
            Desired joint angle ``theta_d`` in rad (unused in 'open_loop').
        theta_meas_rad : float
            Measured joint angle ``theta`` in rad.
        u_open_V : float
            Signed open-loop command in V ('open_loop' mode only; > 0 right, < 0 left).
        theta_d_dot_rad_per_s : float, optional
            Rate of the reference in rad/s, used by a rate-aware feedforward model only
            (default 0: the static inverse).

        Returns
        -------
        StepResult
            The intermediate signals and the applied command.

        Raises
        ------
        ValueError
            If an input the mode uses is not a real number (a non-finite one trips the safety
            stage instead).

        """
        safety = self._safety
        try:
            meas_ok = _isfinite(theta_meas_rad)
        except TypeError:
            raise ValueError(f'theta_meas_rad must be a real number, got {theta_meas_rad!r}') \
                from None
        if safety._tripped is not None:
            return self._tripped_step(theta_d_rad, theta_meas_rad)
        if not meas_ok:
            return self._tripped_step(theta_d_rad, theta_meas_rad,
                                      f'non-finite joint angle theta_meas_rad={theta_meas_rad!r}')
        theta_f = self._feedback.filter_measurement(theta_meas_rad)
        mapper = self._mapper
        # (2) feedforward and (3) side request
        if self._open:
            if not _finite_arg('u_open_V', u_open_V):
                return self._tripped_step(theta_d_rad, theta_meas_rad,
                                          f'non-finite open-loop command u_open_V={u_open_V!r}')
            V_ff = 0.0
            request = mapper.request_from_voltage(u_open_V)
        else:
            if not _finite_arg('theta_d_rad', theta_d_rad):
                return self._tripped_step(theta_d_rad, theta_meas_rad,
                                          f'non-finite reference theta_d_rad={theta_d_rad!r}')
            if self._ff:
                V_ff = self._feedforward.compute(theta_d_rad, theta_d_dot_rad_per_s)
                request = mapper.request_from_voltage(V_ff)
            else:
                V_ff = 0.0
                request = mapper.request_from_angle(theta_d_rad)
        sched = mapper.step(request)
        sigma = sched.active_side
        # (4) PI on the filtered angle, (5) side mapping
        lagged = self._lagged
        if self._fb:
            if lagged is None:
                prev = safety._previous
                V_fb = self._feedback.update(theta_d_rad, theta_f, V_ff, sigma, sched.hold,
                                             prev[0] if sigma > 0 else prev[1])
            else:
                V_fb = self._feedback.update(theta_d_rad, theta_f, V_ff, *lagged[0])
            V_tot = V_ff + V_fb
        else:
            V_fb = 0.0
            V_tot = u_open_V if self._open else V_ff
        cmd = mapper.command(V_tot, sched)
        # (6) safety on the raw measurement
        res = safety.apply(cmd, theta_meas_rad)
        applied = res.command
        if self._ff:
            # a hysteresis model's operator follows what the muscles were driven with
            self._feedforward.observe_applied(applied[0] - applied[1])
        if lagged is not None:
            lagged.append((sigma, sched.hold, applied[0] if sigma > 0 else applied[1]))
        if safety._tripped is not None:
            self._mapper.reset()
            self._feedback.pi.reset()
            self._feedback._sigma = 0
        return StepResult(theta_d_rad, theta_f, V_ff, V_fb, V_tot, applied[0], applied[1],
                          applied[2], applied[3], sched.phase, sigma, res.fault)
