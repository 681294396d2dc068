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
A single HASEL muscle lifting a hanging load, stepped sample by sample (1 kHz simulator).

The isolated actuator of the paper (section ``model_literature``): an N-pouch HASEL
(:class:`~hasel_ssm_ros.plant.hasel.HaselActuator`, default the calibrated 14-pouch
Peano-HASEL of ``config/peano_hasel_14.yaml``) with the payload hanging from its end, driven
through a high-voltage amplifier and watched by a laser displacement sensor::

    u_k       = clip(V_k, 0, V_max)                                 (amplifier range)
    V_a[k]    = u_{k-d} + (V_a[k-1] - u_{k-d}) exp(-T_s / tau_a)   (delay d, first-order lag)
    x_i, Q_i  : the pouch equations of HaselActuator over T_s with V_a[k] held
    y_k       = sum_i x_i + sigma_y n_k,  n_k ~ N(0, 1)             (measured stroke)

The pouches are identical (``pouch_spread`` must be 0), so one pouch is integrated and the
stroke is ``N x``; the integrator is :meth:`HaselActuator.advance_pouch`, the one of
:meth:`HaselActuator.simulate` (with its substeps and the pouch inertia), so both agree on the
same (amplified, delayed) voltage sequence.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, fields
import math
from typing import Optional, Tuple

from hasel_ssm_ros.limits import T_S_S
from hasel_ssm_ros.plant.amplifier import charge_limit_C, play_V
from hasel_ssm_ros.plant.base import GaussianNoise
from hasel_ssm_ros.plant.hasel import HaselActuator, HaselParams
import numpy as np

SENSOR_NOISE_M = 1e-6
"""
Standard deviation in m of the laser displacement sensor's noise (1 µm).  Basis: the published
step record of the actuator (the open PH-HASEL model's ``Data/Step_Ref_Short.txt``, metres)
scatters by well under 1 µm from sample to sample around its slow trend at rest; laser
triangulation sensors of a few-cm range resolve 0.1-1 µm, so 1 µm is a conservative figure.
"""

AMPLIFIER_TIME_CONSTANT_S = 0.01
"""First-order time constant in s of the HV amplifier (10 ms, as the joint's amplifiers)."""

COMMAND_DELAY_SAMPLES = 1
"""Transport delay of the voltage command in samples (1: the DAQ link of one sample)."""


@dataclass(frozen=True)
class MuscleRig:
    """
    The rig around one muscle and the film effects the pouch equations lack (SI units).

    The defaults are the ideal rig of the step condition (``config/peano_hasel_14.yaml``): an
    amplifier with a 10 ms lag and one sample of delay, a 1 µm sensor, nothing else.  The
    forced condition (``config/peano_hasel_14_forced.yaml``) sets the rest; the reasoning is in
    ``doc/hasel_model.md``.

    Attributes
    ----------
    amplifier_time_constant_s : float
        First-order lag ``tau_a`` of the HV amplifier in s (0: none).
    command_delay_samples : int
        Transport delay ``d`` of the command in samples.
    sensor_noise_m : float
        Standard deviation of the stroke sensor's noise in m.
    amplifier_slew_V_per_s : float
        Largest rate of the amplifier output in V/s (0: no slew limit).
    amplifier_current_limit_A : float
        Output current limit ``I_max`` in A (0: none); the muscle's ``N`` pouches charge in
        parallel (:func:`~hasel_ssm_ros.plant.amplifier.charge_limit_C`).
    amplifier_bleed_resistance_ohm : float
        Bleed resistor of a source-only amplifier in ohm (0: the amplifier sinks current);
        a falling command discharges the pouches only through it.
    friction_forces_N, friction_stiffnesses_N_per_m : tuple of float
        A Maxwell-slip friction: elasto-slip elements ``j`` in parallel with the pouches'
        springs, each sticking with stiffness ``k_j`` until its force reaches ``+-f_j``, then
        slipping (whole-actuator values; the tension is the same in every pouch, so each pouch
        sees ``f_j`` and ``N k_j``).  Rate-independent, amplitude-dependent hysteresis: the
        friction of the zipping front and of the liquid it pushes.  A pouch on its ``x = 0``
        stop is flat, without a zipping front: the elements' forces are wiped there.
    retention_half_widths_V, retention_weights : tuple of float
        Charge retention in the film, a Prandtl-Ishlinskii operator on the voltage that
        charges the pouches: ``V_eff = (1 - sum w_j) V + sum w_j play_{r_j}(V)`` with play
        operators of half-widths ``r_j`` in V (:func:`~hasel_ssm_ros.plant.amplifier.play_V`)
        and weights ``w_j`` (``sum w_j <= 1``).  Charge injected into the film at a high field
        stays there when the field falls (and is missing while it rises): rate-independent,
        and wider the larger the cycle.
    creep_fractions, creep_time_constants_s : tuple of float
        A Prony series of the film's creep, in series with the pouches: element ``i`` adds
        ``z_i`` to the stroke, ``z_i' = (beta_i N x - z_i) / tau_i`` (``tau_i`` in s), so a
        held voltage keeps contracting and a release keeps relaxing (``sum beta_i < 1``).
        In series, the zipping front's friction does not hold it.
    drift_gain, drift_offset_m : float
        Recording-to-recording drift of the stroke: the load moves by
        ``gain(t) N x + offset(t)`` (a change of the film and of the muscle's rest length
        between recordings; 1 and 0 for none).
    drift_gain_per_s, drift_offset_m_per_s : float
        Their rates of change within a run, in 1/s and m/s (from the last reset); a gain that
        drifts down stops at 0.

    """

    amplifier_time_constant_s: float = AMPLIFIER_TIME_CONSTANT_S
    command_delay_samples: int = COMMAND_DELAY_SAMPLES
    sensor_noise_m: float = SENSOR_NOISE_M
    amplifier_slew_V_per_s: float = 0.0
    amplifier_current_limit_A: float = 0.0
    amplifier_bleed_resistance_ohm: float = 0.0
    friction_forces_N: Tuple[float, ...] = ()
    friction_stiffnesses_N_per_m: Tuple[float, ...] = ()
    retention_half_widths_V: Tuple[float, ...] = ()
    retention_weights: Tuple[float, ...] = ()
    creep_fractions: Tuple[float, ...] = ()
    creep_time_constants_s: Tuple[float, ...] = ()
    drift_gain: float = 1.0
    drift_offset_m: float = 0.0
    drift_gain_per_s: float = 0.0
    drift_offset_m_per_s: float = 0.0

    def __post_init__(self):
        """Validate the fields; raise ``ValueError`` naming the offending one."""
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == 'command_delay_samples':
                if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
                        or not 0 <= value <= MAX_COMMAND_DELAY_SAMPLES:
                    raise ValueError(f'command_delay_samples must be an integer in [0, '
                                     f'{MAX_COMMAND_DELAY_SAMPLES}], got {value!r}')
                object.__setattr__(self, f.name, int(value))
                continue
            if f.name in _LISTS:
                items = [_finite_float(v) for v in value] \
                    if isinstance(value, (tuple, list)) else [None]
                if not all(v is not None and v > 0.0 for v in items):
                    raise ValueError(f'{f.name} must be a list of finite numbers > 0, '
                                     f'got {value!r}')
                object.__setattr__(self, f.name, tuple(items))
                continue
            number = _finite_float(value)
            if number is None:
                raise ValueError(f'{f.name} must be a finite number, got {value!r}')
            if f.name in _NON_NEGATIVE and number < 0.0:
                raise ValueError(f'{f.name} must be >= 0, got {value!r}')
            object.__setattr__(self, f.name, number)
        if len(self.friction_forces_N) != len(self.friction_stiffnesses_N_per_m):
            raise ValueError(f'friction_forces_N and friction_stiffnesses_N_per_m must have '
                             f'the same length, got {len(self.friction_forces_N)} and '
                             f'{len(self.friction_stiffnesses_N_per_m)}')
        if len(self.retention_half_widths_V) != len(self.retention_weights):
            raise ValueError(f'retention_half_widths_V and retention_weights must have the '
                             f'same length, got {len(self.retention_half_widths_V)} and '
                             f'{len(self.retention_weights)}')
        if sum(self.retention_weights) > 1.0:
            raise ValueError(f'retention_weights must sum to at most 1, got '
                             f'{sum(self.retention_weights)!r}')
        if len(self.creep_fractions) != len(self.creep_time_constants_s):
            raise ValueError(f'creep_fractions and creep_time_constants_s must have the same '
                             f'length, got {len(self.creep_fractions)} and '
                             f'{len(self.creep_time_constants_s)}')
        if sum(self.creep_fractions) >= 1.0:
            raise ValueError(f'creep_fractions must sum to less than 1, got '
                             f'{sum(self.creep_fractions)!r}')
        if self.drift_gain <= 0.0:
            raise ValueError(f'drift_gain must be > 0, got {self.drift_gain!r}')

    def to_dict(self) -> dict:
        """Return the fields as plain types (tuples as lists), for YAML and JSON."""
        return {f.name: (list(getattr(self, f.name)) if f.name in _LISTS
                         else getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_dict(cls, data) -> 'MuscleRig':
        """
        Build a rig from a (partial) mapping; missing keys keep the defaults.

        Raises
        ------
        ValueError
            For a non-mapping, an unknown key (named) or a value the validation refuses.

        """
        if not isinstance(data, dict):
            raise ValueError(f'MuscleRig: expected a mapping, got {type(data).__name__}')
        names = {f.name for f in fields(cls)}
        for key in data:
            if key not in names:
                raise ValueError(f'unknown MuscleRig key {key!r}')
        return cls(**data)


_LISTS = ('friction_forces_N', 'friction_stiffnesses_N_per_m', 'retention_half_widths_V',
          'retention_weights', 'creep_fractions', 'creep_time_constants_s')
_NON_NEGATIVE = ('amplifier_time_constant_s', 'sensor_noise_m', 'amplifier_slew_V_per_s',
                 'amplifier_current_limit_A', 'amplifier_bleed_resistance_ohm')


MAX_COMMAND_DELAY_SAMPLES = 1000
"""Longest transport delay a rig may have, in samples (1 s at 1 kHz)."""


def _finite_float(value) -> Optional[float]:
    """Return ``value`` as a finite float, or None for a non-number, a bool or a non-finite."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
        return None
    try:
        number = float(value)
    except (OverflowError, ValueError):
        return None
    return number if math.isfinite(number) else None


def muscle_condition_from_dict(data) -> Tuple[HaselParams, MuscleRig]:
    """
    Split a condition mapping into the actuator and its rig.

    The mapping holds :class:`~hasel_ssm_ros.plant.hasel.HaselParams` fields (and
    ``fill_ratio``) and, optionally, a ``rig:`` mapping of :class:`MuscleRig` fields, as
    ``config/peano_hasel_14_forced.yaml``; without ``rig`` the rig is the ideal one.

    Raises
    ------
    ValueError
        One line naming the bad key or value.

    """
    if not isinstance(data, dict):
        raise ValueError(f'expected a mapping of HaselParams fields, got {type(data).__name__}')
    rest = {k: v for k, v in data.items() if k != 'rig'}
    rig = MuscleRig.from_dict(data.get('rig') or {})   # a bare 'rig:' is the ideal rig
    return HaselParams.from_dict(rest), rig


class SingleMuscle:
    """
    Simulated single HASEL muscle on a hanging load; one :meth:`step` per sample ``T_s``.

    Parameters
    ----------
    params : HaselParams, optional
        The actuator (default ``HaselParams()``, the calibrated 14-pouch Peano-HASEL);
        ``pouch_spread`` must be 0.
    T_s_s : float, optional
        Sample period in s (default :data:`hasel_ssm_ros.limits.T_S_S`, 1 ms).
    seed : int, optional
        Seed of the sensor noise (runs are reproducible).
    amplifier_time_constant_s : float, optional
        HV amplifier time constant ``tau_a`` in s (default 10 ms); 0 disables the lag.
    command_delay_samples : int, optional
        Transport delay ``d`` in samples (default 1); 0 disables it.
    sensor_noise_m : float, optional
        Standard deviation ``sigma_y`` of the measured stroke in m (default 1 µm); 0 gives
        noise-free readings.
    rig : MuscleRig, optional
        The whole rig (amplifier, friction, creep, drift); it replaces the three keywords
        above, which must then be left at their defaults.

    """

    def __init__(self, params: Optional[HaselParams] = None, T_s_s: float = T_S_S,
                 seed: int = 0, amplifier_time_constant_s: float = AMPLIFIER_TIME_CONSTANT_S,
                 command_delay_samples: int = COMMAND_DELAY_SAMPLES,
                 sensor_noise_m: float = SENSOR_NOISE_M, rig: Optional[MuscleRig] = None):
        """Build the actuator and start at rest (see :meth:`reset`)."""
        params = HaselParams() if params is None else params
        if not isinstance(params, HaselParams):
            raise ValueError(f'params must be a HaselParams, got {type(params).__name__}')
        if params.pouch_spread != 0.0:
            raise ValueError(f'pouch_spread must be 0 (identical pouches), got '
                             f'{params.pouch_spread}')
        if isinstance(T_s_s, bool) or not isinstance(T_s_s, (int, float, np.number)) \
                or not math.isfinite(T_s_s) or T_s_s <= 0.0:
            raise ValueError(f'T_s_s must be a finite number > 0, got {T_s_s!r}')
        keywords = MuscleRig(amplifier_time_constant_s=amplifier_time_constant_s,
                             command_delay_samples=command_delay_samples,
                             sensor_noise_m=sensor_noise_m)
        if rig is None:
            rig = keywords
        elif not isinstance(rig, MuscleRig):
            raise ValueError(f'rig must be a MuscleRig, got {type(rig).__name__}')
        elif keywords != MuscleRig():
            raise ValueError('give amplifier_time_constant_s, command_delay_samples and '
                             'sensor_noise_m in rig, not beside it')
        self.params = params
        self.rig = rig
        self.actuator = HaselActuator(params)
        self.T_s_s = float(T_s_s)
        self.amplifier_time_constant_s = float(rig.amplifier_time_constant_s)
        self.command_delay_samples = int(rig.command_delay_samples)
        self.sensor_noise_m = float(rig.sensor_noise_m)
        self._n = float(params.n_pouches)
        self._nsub = self.actuator.substeps_per_sample(self.T_s_s)
        self._h = self.T_s_s / self._nsub
        self._a_amp = (math.exp(-self.T_s_s / self.amplifier_time_constant_s)
                       if self.amplifier_time_constant_s > 0.0 else 0.0)
        self._advance = self.actuator.advance_pouch
        self._slew = rig.amplifier_slew_V_per_s * self.T_s_s
        self._fric = list(zip(rig.friction_forces_N,
                              (self._n * k for k in rig.friction_stiffnesses_N_per_m)))
        self._creep = [(beta * self._n, math.exp(-self.T_s_s / tau))
                       for beta, tau in zip(rig.creep_fractions, rig.creep_time_constants_s)]
        self._r_bleed = self._n * rig.amplifier_bleed_resistance_ohm
        self._plays = list(zip(rig.retention_half_widths_V, rig.retention_weights))
        self._w_direct = 1.0 - sum(rig.retention_weights)
        self._ideal = (self._slew == 0.0 and not self._fric and not self._creep
                       and not self._plays
                       and rig.amplifier_current_limit_A == 0.0 and self._r_bleed == 0.0)
        self._seed = seed
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, seed: Optional[int] = None) -> float:
        """
        Put the muscle at rest: discharged, on the ``x = 0`` stop, amplifier at 0 V.

        The friction and creep states are zero and the drift starts again from
        ``drift_gain`` and ``drift_offset_m``.

        Parameters
        ----------
        seed : int, optional
            New sensor-noise seed (default: the constructor's).

        Returns
        -------
        float
            A measurement of the stroke at rest in m (:meth:`measure`).

        """
        self._noise = GaussianNoise(self._seed if seed is None else seed)
        self._x = self._v = self._Q = 0.0
        self._V_amp = 0.0
        self._time = 0.0
        self._queue = collections.deque([0.0] * self.command_delay_samples)
        self._F_fric = [0.0] * len(self._fric)
        self._z_creep = [0.0] * len(self._creep)
        self._V_play = [0.0] * len(self._plays)
        return self.measure()

    @property
    def V_max_V(self) -> float:
        """Return the largest voltage in V the amplifier applies (inputs are clipped to it)."""
        return float(self.params.V_max_V)

    @property
    def stroke_m(self) -> float:
        """Return the true stroke of the load in m: ``N x`` and the creep, with the drift."""
        rig = self.rig
        stroke = self._n * self._x
        if self._creep:
            stroke += sum(self._z_creep)
        gain = rig.drift_gain + rig.drift_gain_per_s * self._time
        return (gain if gain > 0.0 else 0.0) * stroke \
            + rig.drift_offset_m + rig.drift_offset_m_per_s * self._time

    @property
    def voltage_V(self) -> float:
        """Return the amplifier output in V held over the last sample."""
        return self._V_amp

    @property
    def friction_force_N(self) -> float:
        """Return the Maxwell-slip friction force in N (positive: it holds the stroke up)."""
        return float(sum(self._F_fric))

    @property
    def time_s(self) -> float:
        """Return the simulated time in s since the last reset."""
        return self._time

    def measure(self) -> float:
        """Return a laser-sensor reading of the present stroke in m (true stroke plus noise)."""
        return self.stroke_m + self.sensor_noise_m * self._noise.draw()

    # ------------------------------------------------------------------ dynamics
    def step(self, V_V: float) -> float:
        """
        Advance one sample ``T_s`` with the voltage command held; return the measured stroke.

        Parameters
        ----------
        V_V : float
            Commanded voltage in V, clipped to ``[0, V_max]`` (the amplifier's range).

        Returns
        -------
        float
            Measured stroke in m after the sample.

        Raises
        ------
        ValueError
            If ``V_V`` is not a finite number.

        """
        v = float(V_V)
        if not math.isfinite(v):
            raise ValueError(f'V_V must be finite, got {V_V!r}')
        vmax = self.params.V_max_V
        v = 0.0 if v < 0.0 else (vmax if v > vmax else v)
        queue = self._queue
        if queue:
            queue.append(v)
            v = queue.popleft()
        lagged = v + (self._V_amp - v) * self._a_amp
        if self._ideal:
            self._V_amp = lagged
            self._x, self._v, self._Q = self._advance(self._x, self._v, self._Q, lagged,
                                                      self._h, self._nsub)
        else:
            self._step_rig(lagged)
        self._time += self.T_s_s
        return self.measure()

    def _step_rig(self, lagged: float):
        """Advance one sample through the real rig's amplifier, friction and creep."""
        slew = self._slew
        prev = self._V_amp
        if slew > 0.0:
            lagged = min(max(lagged, prev - slew), prev + slew)
        self._V_amp = V = lagged
        rig = self.rig
        dq_max = charge_limit_C(rig.amplifier_current_limit_A, V,
                                rig.amplifier_bleed_resistance_ohm, self._n, self._h)
        if self._plays:
            self._V_play = [play_V(V, p, r) for p, (r, _) in zip(self._V_play, self._plays)]
            V = self._w_direct * V + sum(w * p for p, (_, w) in zip(self._V_play, self._plays))
        x, v, Q = self._x, self._v, self._Q
        advance, h, r_bleed = self._advance, self._h, self._r_bleed
        if not self._fric:
            x, v, Q = advance(x, v, Q, V, h, self._nsub, 0, 0.0, dq_max, r_bleed)
        else:
            fric, F_fric = self._fric, self._F_fric
            for _ in range(self._nsub):   # the elements stick stiffly: update every substep
                x0 = x
                x, v, Q = advance(x, v, Q, V, h, 1, 0, sum(F_fric), dq_max, r_bleed)
                if x <= 0.0:   # flat on the stop: no zipping front, nothing sticks
                    F_fric = [0.0] * len(fric)
                else:
                    dx = x - x0
                    # an element resists the motion: contraction (dx > 0) loads it negatively
                    F_fric = [min(max(F - k * dx, -f), f) for F, (f, k) in zip(F_fric, fric)]
            self._F_fric = F_fric
        self._x, self._v, self._Q = x, v, Q
        if self._creep:
            self._z_creep = [nb * x + (z - nb * x) * a
                             for z, (nb, a) in zip(self._z_creep, self._creep)]

    def simulate(self, u_V) -> np.ndarray:
        """
        Run a voltage sequence from the present state; return the measured strokes.

        Parameters
        ----------
        u_V : array_like, shape (K,)
            Commanded voltages in V, one per sample.

        Returns
        -------
        ndarray, shape (K,)
            Measured stroke in m after each sample (:meth:`step`).

        """
        u = np.asarray(u_V, dtype=float).reshape(-1)
        if not np.all(np.isfinite(u)):
            raise ValueError('u_V must be finite')
        step = self.step
        return np.array([step(v) for v in u.tolist()])
