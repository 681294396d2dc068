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
Random, slowly varying, bounded input signals: the paper's "randomly forced trajectories".

A signal is a shape-preserving (PCHIP) interpolant through random knots drawn uniformly in
``[u_min, u_max]`` and spaced ``knot_spacing_s`` apart. PCHIP never overshoots its knots, so the
signal stays inside the bounds, and it is C1, so its derivative exists everywhere. The same seed
always gives the same knot sequence: changing the spacing stretches the same random shape in
time, which is how a requested slowness is met.
"""

from __future__ import annotations

import math
from typing import Optional

from hasel_ssm_ros.model.metrics import rate_ratio
import numpy as np
from scipy.interpolate import PchipInterpolator


def random_excitation(duration_s: float, dt_s: float, u_min: float, u_max: float,
                      knot_spacing_s: float, seed: int,
                      u_start: Optional[float] = None) -> tuple[np.ndarray, np.ndarray]:
    """
    Random PCHIP signal sampled every ``dt_s`` on ``[0, duration_s]``.

    Parameters
    ----------
    duration_s, dt_s : float
        Length and sample period of the signal (s).
    u_min, u_max : float
        Bounds of the signal, in the input's units (V for a HASEL, signed for the joint).
    knot_spacing_s : float
        Time between random knots (s); the signal's bandwidth is roughly ``1 / knot_spacing_s``.
    seed : int
        Seed of the knot values: equal seeds give equal signals.
    u_start : float, optional
        If given, the first knot is pinned to this value (for example 0 V, to start from rest).

    Returns
    -------
    t_s, u : ndarray
        Sample times (s) and the signal.

    """
    if not (duration_s > 0 and dt_s > 0 and knot_spacing_s > 0):
        raise ValueError('duration_s, dt_s and knot_spacing_s must be positive, got '
                         f'{duration_s}, {dt_s}, {knot_spacing_s}')
    if not u_max > u_min:
        raise ValueError(f'need u_max > u_min, got [{u_min}, {u_max}]')
    if u_start is not None and not (u_min <= u_start <= u_max):
        raise ValueError(f'u_start={u_start} lies outside [{u_min}, {u_max}]')
    n_knots = int(math.ceil(duration_s / knot_spacing_s)) + 2
    values = np.random.default_rng(seed).uniform(u_min, u_max, size=n_knots)
    if u_start is not None:
        values[0] = u_start
    t_knots = np.arange(n_knots) * knot_spacing_s
    n = int(round(duration_s / dt_s)) + 1
    t = np.arange(n) * dt_s
    u = PchipInterpolator(t_knots, values)(t)
    return t, np.clip(u, u_min, u_max)


def excitation_for_rate(duration_s: float, dt_s: float, u_min: float, u_max: float,
                        rate_per_s: float, seed: int, u_start: Optional[float] = None,
                        response=None, tol: float = 0.01, max_iter: int = 30,
                        remove_mean: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """
    Random excitation whose (response) rate ratio ``||d/dt gamma~||`` equals ``rate_per_s``.

    For a plant whose slowest autonomous decay rate is ``|Re lambda_1|`` (1/s), asking for
    ``rate_per_s = rho * |Re lambda_1|`` gives a signal of slowness ``rho`` in the
    linear-decay sense (paper, closed form of rho; :func:`slowness_rho_linear`). By default the
    rate is measured on the input itself; pass ``response(t_s, u) -> gamma`` (for example a
    static map, or a simulation) to measure it on the forced response instead, as the paper's
    rho is defined.

    Parameters
    ----------
    duration_s, dt_s, u_min, u_max, seed, u_start
        As for :func:`random_excitation`.
    rate_per_s : float
        Target ``||d/dt gamma~||_L2`` in 1/s.
    response : callable, optional
        ``response(t_s, u) -> gamma``; default the input itself.
    tol : float
        Relative tolerance on the rate.
    max_iter : int
        Iterations of the knot-spacing search.
    remove_mean : bool
        Normalise ``gamma`` with its time mean removed (default; the definition of
        :func:`slowness_rho`), or keep it (the paper's literal reading).

    Returns
    -------
    t_s, u, knot_spacing_s : ndarray, ndarray, float

    """
    if not rate_per_s > 0:
        raise ValueError(f'rate_per_s must be positive, got {rate_per_s}')

    def measured(spacing):
        t, u = random_excitation(duration_s, dt_s, u_min, u_max, spacing, seed, u_start)
        sig = u if response is None else response(t, u)
        return t, u, rate_ratio(t, sig, remove_mean=remove_mean)

    # The rate scales roughly like 1/spacing (exactly, but for the knot count changing with
    # the spacing): fixed-point steps on that law, then bisection in log(spacing) on the
    # bracket they found.
    spacing = 1.0 / rate_per_s
    min_spacing = 4 * dt_s
    best = None
    lo = hi = None
    for _ in range(max_iter):
        t, u, r = measured(spacing)
        err = abs(r - rate_per_s) / rate_per_s
        if best is None or err < best[0]:
            best = (err, t, u, spacing)
        if err <= tol:
            return t, u, spacing
        if r > rate_per_s:
            lo = spacing if lo is None else max(lo, spacing)  # too fast: spacing must grow
        else:
            hi = spacing if hi is None else min(hi, spacing)
        if lo is not None and hi is not None and lo < hi:
            spacing = math.sqrt(lo * hi)
        else:
            spacing = min(spacing * r / rate_per_s, duration_s)
        if spacing < min_spacing:
            break  # the rate is out of reach: the knots would be closer than 4 samples
    if best[0] <= 5 * tol:
        return best[1], best[2], best[3]
    raise ValueError(f'could not reach rate {rate_per_s:.4g} 1/s (best off by '
                     f'{100 * best[0]:.1f} %): the response cannot vary that fast, or the '
                     'signal is too short')


HOLD_FRACTIONS = (0.0625, 0.125, 0.1875, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0)
"""Hold levels of :func:`recording_protocol` as fractions of the range's end: two below the
zipping threshold of a Peano-HASEL (0.5 and 1 kV of 8 kV), where the static map is most wrong
when only a random forcing trained it."""
CYCLE_LOW_FRACTION = 0.125
"""The cycles' lower end as a fraction of the range's end (1 kV of 8 kV)."""
CYCLE_HIGH_FRACTIONS = (0.25, 0.5, 0.875)
"""The cycles' upper ends (2, 4 and 7 kV of 8 kV): the loops' width grows with amplitude."""
CYCLES_PER_AMPLITUDE = 2
PROTOCOL_SHARES = (0.3, 0.25)
"""Shares of the duration given to the holds and to the cycles; the random forcing has the
rest (the trainer's held-out end falls in it)."""
REST_S = 0.5
"""Rest at 0 V at the start (the hysteresis models start from rest)."""
MIN_PROTOCOL_S = 2.0
"""Shortest protocol in s (the recipe asks for minutes)."""


def recording_protocol(duration_s: float, dt_s: float, u_min: float, u_max: float,
                       knot_spacing_s: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Return a forced-response recording that makes every model type learnable.

    From rest at 0: (1) a rising staircase of slow holds at :data:`HOLD_FRACTIONS` of the
    range (the settled static map, creep, and the threshold region), (2) cosine cycles from
    :data:`CYCLE_LOW_FRACTION` to each of :data:`CYCLE_HIGH_FRACTIONS` (the hysteresis loops,
    whose width depends on amplitude), (3) the random PCHIP forcing of
    :func:`random_excitation` for the rest (the dynamics, and the trainer's held-out end).  On
    a signed range (the antagonistic joint, ``u_min < 0``) the holds and the cycles run on the
    positive side, then on the negative one, each in half the time.  Holds and cycles are
    joined by ramps of a tenth of a hold.

    Parameters
    ----------
    duration_s, dt_s : float
        Length and sample period (s): at least ``MIN_PROTOCOL_S`` (the recipe,
        doc/recording.md, asks for several minutes) and at most 10 ms.
    u_min, u_max : float
        The range (V): ``[0, V_max]`` for a single muscle, ``[-V_max, V_max]`` for the joint.
    knot_spacing_s : float
        Knot spacing of the random part (s).
    seed : int
        Seed of the random part.

    Returns
    -------
    t_s, u : ndarray
        Sample times and the signal, within ``[u_min, u_max]``.

    """
    values = (duration_s, dt_s, u_min, u_max, knot_spacing_s)
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
        raise ValueError(f'recording_protocol needs finite numbers, got duration_s, dt_s, '
                         f'u_min, u_max, knot_spacing_s = {values}')
    if not (duration_s >= MIN_PROTOCOL_S and 0 < dt_s <= 0.01 and knot_spacing_s > 0):
        raise ValueError(f'recording_protocol needs duration_s >= {MIN_PROTOCOL_S:g}, dt_s in '
                         '(0, 0.01] and a positive knot_spacing_s, got '
                         f'{duration_s}, {dt_s}, {knot_spacing_s}')
    if not (u_max > 0.0 and u_min <= 0.0):
        raise ValueError(f'recording_protocol needs u_min <= 0 < u_max, got [{u_min}, {u_max}]')
    sides = [u_max] + ([u_min] if u_min < 0.0 else [])
    holds_s, cycles_s = (share * duration_s for share in PROTOCOL_SHARES)
    pieces = [np.zeros(int(round(REST_S / dt_s)))]

    def ramp_to(target, n):
        start = pieces[-1][-1] if pieces[-1].size else 0.0
        pieces.append(np.linspace(start, target, n + 1)[1:])

    for end in sides:
        hold_n = max(2, int(round(holds_s / len(sides) / len(HOLD_FRACTIONS) / dt_s)))
        for frac in HOLD_FRACTIONS:
            ramp_to(frac * end, max(1, hold_n // 10))
            pieces.append(np.full(hold_n, frac * end))
        n_cycles = len(CYCLE_HIGH_FRACTIONS) * CYCLES_PER_AMPLITUDE
        period_n = max(4, int(round(cycles_s / len(sides) / n_cycles / dt_s)))
        low = CYCLE_LOW_FRACTION * end
        ramp_to(low, max(1, hold_n // 10))
        phase = np.arange(period_n) / period_n
        for frac in CYCLE_HIGH_FRACTIONS:
            wave = low + (frac * end - low) * 0.5 * (1.0 - np.cos(2.0 * np.pi * phase))
            pieces.extend([wave] * CYCLES_PER_AMPLITUDE)
    head = np.concatenate(pieces)
    n_total = int(round(duration_s / dt_s)) + 1
    n_random = n_total - head.size
    if n_random < 2:
        raise ValueError(f'duration_s={duration_s:g} s is too short for the protocol at dt_s='
                         f'{dt_s:g} s (its holds and cycles take {head.size * dt_s:.3g} s of '
                         'it): record longer')
    start = float(np.clip(head[-1], u_min, u_max))
    _, tail = random_excitation((n_random - 1) * dt_s, dt_s, u_min, u_max, knot_spacing_s,
                                seed, u_start=start)
    u = np.clip(np.concatenate([head, tail[1:], tail[-1:]])[:n_total], u_min, u_max)
    return np.arange(u.size) * dt_s, u
