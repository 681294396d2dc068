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
Desired joint-angle trajectories ``theta_d(t)`` in rad.

Plain Python: the ``reference`` node plays them and the offline benchmark uses the same
functions.
"""

from __future__ import annotations

import math

from hasel_ssm_ros.model.excitation import random_excitation
import numpy as np
from scipy.interpolate import PchipInterpolator

KINDS = ('random', 'calibration', 'sine', 'steps', 'csv', 'hold')
"""Reference families: randomized PCHIP (the paper's), alternating-sign calibration, sine,
random steps, a CSV file, and hold (0: the offset, until a planner's trajectory comes)."""


def reference_signal(kind: str, duration_s: float, T_s_s: float = 1e-3,
                     amplitude_rad: float = math.radians(30.0), seed: int = 0,
                     knot_spacing_s: float = 2.5, frequency_hz: float = 0.2,
                     step_period_s: float = 3.0, csv_path: str = '') -> np.ndarray:
    """
    Sample a reference ``theta_d`` (rad) every ``T_s`` on ``[0, duration_s]``.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.  'random': PCHIP through uniform random knots in
        ``[-A, A]`` every ``knot_spacing_s`` starting at 0; 'calibration': the same with
        alternating knot signs and magnitudes in ``[0.3 A, A]`` (covers both sides and the
        side switches in a short record); 'sine': ``A sin(2 pi f t)``; 'steps': random levels
        in ``[-A, A]`` held for ``step_period_s``; 'csv': two columns ``t_s, theta_rad``
        (header line allowed), linearly interpolated and held after the last row; 'hold':
        0 throughout (the ``reference`` node adds its offset and waits for a trajectory).
    duration_s : float
        Length in s (> 0).
    T_s_s : float, optional
        Sample period in s.
    amplitude_rad : float, optional
        Amplitude ``A`` in rad.
    seed : int, optional
        Seed of the random families.
    knot_spacing_s : float, optional
        Knot spacing of 'random' / 'calibration' in s.
    frequency_hz : float, optional
        Frequency of 'sine' in Hz.
    step_period_s : float, optional
        Level duration of 'steps' in s.
    csv_path : str, optional
        File of 'csv'.

    Returns
    -------
    ndarray
        ``theta_d`` at ``t = k T_s``, ``k = 0 .. round(duration_s / T_s)``.

    Raises
    ------
    ValueError
        Naming the bad argument or the bad CSV row.

    """
    if kind not in KINDS:
        raise ValueError(f'reference kind must be one of {KINDS}, got {kind!r}')
    for name, value in (('duration_s', duration_s), ('T_s_s', T_s_s),
                        ('knot_spacing_s', knot_spacing_s), ('frequency_hz', frequency_hz),
                        ('step_period_s', step_period_s)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ValueError(f'{name} must be a finite number > 0, got {value!r}')
    if not (math.isfinite(amplitude_rad) and amplitude_rad >= 0.0):
        raise ValueError(f'amplitude_rad must be finite and >= 0, got {amplitude_rad!r}')
    n = int(round(duration_s / T_s_s)) + 1
    t = T_s_s * np.arange(n)
    a = float(amplitude_rad)
    if kind == 'random':
        if a == 0.0:
            return np.zeros(n)
        return random_excitation(duration_s, T_s_s, -a, a, knot_spacing_s, seed=seed,
                                 u_start=0.0)[1]
    if kind == 'calibration':
        n_knots = int(math.ceil(duration_s / knot_spacing_s)) + 2
        rng = np.random.default_rng(seed)
        mags = rng.uniform(0.3, 1.0, n_knots) * a
        sign0 = 1.0 if rng.random() < 0.5 else -1.0
        values = mags * sign0 * np.where(np.arange(n_knots) % 2 == 0, 1.0, -1.0)
        values[0] = 0.0
        return PchipInterpolator(knot_spacing_s * np.arange(n_knots), values)(t)
    if kind == 'sine':
        return a * np.sin(2.0 * math.pi * frequency_hz * t)
    if kind == 'hold':
        return np.zeros(n)
    if kind == 'steps':
        n_levels = int(math.ceil(duration_s / step_period_s)) + 1
        levels = np.random.default_rng(seed).uniform(-a, a, n_levels)
        levels[0] = 0.0
        return levels[np.minimum((t / step_period_s).astype(int), n_levels - 1)]
    return _from_csv(csv_path, t)


def _from_csv(path: str, t: np.ndarray) -> np.ndarray:
    try:
        with open(path) as f:
            lines = f.read().splitlines()
    except OSError as exc:
        raise ValueError(f'cannot read reference CSV {path!r}: {exc.strerror}') from None
    rows = []
    for i, line in enumerate(lines, start=1):
        text = line.strip()
        if not text or text.startswith('#'):
            continue
        parts = text.split(',')
        try:
            rows.append((float(parts[0]), float(parts[1])))
        except (ValueError, IndexError):
            if not rows and i == 1:
                continue  # a header line
            raise ValueError(f'reference CSV {path!r} line {i}: need two numbers '
                             f'"t_s, theta_rad", got {text!r}') from None
    if len(rows) < 2:
        raise ValueError(f'reference CSV {path!r} needs at least two rows, got {len(rows)}')
    data = np.array(rows)
    if not np.all(np.isfinite(data)):
        raise ValueError(f'reference CSV {path!r} has non-finite values')
    if np.any(np.diff(data[:, 0]) <= 0.0):
        raise ValueError(f'reference CSV {path!r}: times must be strictly increasing')
    return np.interp(t + data[0, 0], data[:, 0], data[:, 1])


def reference_velocity(kind: str, duration_s: float, T_s_s: float = 1e-3,
                       amplitude_rad: float = math.radians(30.0), seed: int = 0,
                       knot_spacing_s: float = 2.5, frequency_hz: float = 0.2,
                       step_period_s: float = 3.0, csv_path: str = '') -> np.ndarray:
    """
    Sample the analytic time derivative of :func:`reference_signal`, in rad/s.

    Same arguments and samples as :func:`reference_signal`: 'random' and 'calibration'
    differentiate the same PCHIP (C1, so the rate is continuous), 'sine' is
    ``2 pi f A cos(2 pi f t)``, 'steps' and 'hold' are 0 (a step has no finite rate; a
    feedforward sees the jump only through ``theta_d``) and 'csv' the slope of each linear
    segment (0 after the last row).

    Returns
    -------
    ndarray
        ``d theta_d / dt`` at ``t = k T_s`` in rad/s (the unit of ``amplitude_rad`` per s).

    Raises
    ------
    ValueError
        What :func:`reference_signal` refuses.

    """
    theta = reference_signal(kind, duration_s, T_s_s, amplitude_rad, seed, knot_spacing_s,
                             frequency_hz, step_period_s, csv_path)
    n = theta.size
    t = T_s_s * np.arange(n)
    a = float(amplitude_rad)
    if kind in ('random', 'calibration'):
        if a == 0.0:
            return np.zeros(n)
        n_knots = int(math.ceil(duration_s / knot_spacing_s)) + 2
        rng = np.random.default_rng(seed)
        if kind == 'random':       # the knots of model.excitation.random_excitation
            values = rng.uniform(-a, a, size=n_knots)
        else:
            mags = rng.uniform(0.3, 1.0, n_knots) * a
            sign0 = 1.0 if rng.random() < 0.5 else -1.0
            values = mags * sign0 * np.where(np.arange(n_knots) % 2 == 0, 1.0, -1.0)
        values[0] = 0.0
        return PchipInterpolator(knot_spacing_s * np.arange(n_knots), values).derivative()(t)
    if kind == 'sine':
        w = 2.0 * math.pi * frequency_hz
        return a * w * np.cos(w * t)
    if kind in ('steps', 'hold'):
        return np.zeros(n)
    slope = np.zeros(n)
    slope[:-1] = np.diff(theta) / T_s_s
    slope[-1] = slope[-2] if n > 1 else 0.0
    return slope
