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
import math
from typing import Optional

from hasel_ssm_ros.limits import T_S_S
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

    """

    def __init__(self, params: Optional[HaselParams] = None, T_s_s: float = T_S_S,
                 seed: int = 0, amplifier_time_constant_s: float = AMPLIFIER_TIME_CONSTANT_S,
                 command_delay_samples: int = COMMAND_DELAY_SAMPLES,
                 sensor_noise_m: float = SENSOR_NOISE_M):
        """Build the actuator and start at rest (see :meth:`reset`)."""
        params = HaselParams() if params is None else params
        if not isinstance(params, HaselParams):
            raise ValueError(f'params must be a HaselParams, got {type(params).__name__}')
        if params.pouch_spread != 0.0:
            raise ValueError(f'pouch_spread must be 0 (identical pouches), got '
                             f'{params.pouch_spread}')
        for name, value, low_ok in (('T_s_s', T_s_s, False),
                                    ('amplifier_time_constant_s', amplifier_time_constant_s,
                                     True),
                                    ('sensor_noise_m', sensor_noise_m, True)):
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) \
                    or not math.isfinite(value) or value < 0.0 or (value == 0.0 and not low_ok):
                raise ValueError(f'{name} must be a finite number '
                                 f'{">= 0" if low_ok else "> 0"}, got {value!r}')
        if isinstance(command_delay_samples, bool) \
                or not isinstance(command_delay_samples, (int, np.integer)) \
                or command_delay_samples < 0:
            raise ValueError(f'command_delay_samples must be an integer >= 0, got '
                             f'{command_delay_samples!r}')
        self.params = params
        self.actuator = HaselActuator(params)
        self.T_s_s = float(T_s_s)
        self.amplifier_time_constant_s = float(amplifier_time_constant_s)
        self.command_delay_samples = int(command_delay_samples)
        self.sensor_noise_m = float(sensor_noise_m)
        self._n = float(params.n_pouches)
        self._nsub = self.actuator.substeps_per_sample(self.T_s_s)
        self._h = self.T_s_s / self._nsub
        self._a_amp = (math.exp(-self.T_s_s / self.amplifier_time_constant_s)
                       if self.amplifier_time_constant_s > 0.0 else 0.0)
        self._advance = self.actuator.advance_pouch
        self._seed = seed
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, seed: Optional[int] = None) -> float:
        """
        Put the muscle at rest: discharged, on the ``x = 0`` stop, amplifier at 0 V.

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
        return self.measure()

    @property
    def V_max_V(self) -> float:
        """Return the largest voltage in V the amplifier applies (inputs are clipped to it)."""
        return float(self.params.V_max_V)

    @property
    def stroke_m(self) -> float:
        """Return the true total stroke ``N x`` in m."""
        return self._n * self._x

    @property
    def voltage_V(self) -> float:
        """Return the amplifier output in V held over the last sample."""
        return self._V_amp

    @property
    def time_s(self) -> float:
        """Return the simulated time in s since the last reset."""
        return self._time

    def measure(self) -> float:
        """Return a laser-sensor reading of the present stroke in m (true stroke plus noise)."""
        return self._n * self._x + self.sensor_noise_m * self._noise.draw()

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
        self._V_amp = v + (self._V_amp - v) * self._a_amp
        self._x, self._v, self._Q = self._advance(self._x, self._v, self._Q, self._V_amp,
                                                  self._h, self._nsub)
        self._time += self.T_s_s
        return self.measure()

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
