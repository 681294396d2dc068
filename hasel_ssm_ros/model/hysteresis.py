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
A hysteresis-aware SM: ``g`` behind a Prandtl-Ishlinskii operator (our extension).

The paper's outlook (ii) names "hysteresis-aware or rate-dependent corrections"; this is the
hysteresis one.  The observable ``s`` (stroke in m, or joint angle in rad) is::

    s = H[ g( Gamma[u] ) ],      Gamma[u] = w_0 u + sum_i w_i P_{r_i}[u]

- ``P_r`` is the play (backlash) operator of half-width ``r`` in V: its output ``p`` stays
  while ``|u - p| <= r`` and follows ``u -+ r`` beyond (rate independent: a Prandtl-Ishlinskii
  operator of weights ``w_i >= 0``, ``w_0 = 1 - sum_i w_i >= MIN_DIRECT_WEIGHT``).  Physically
  it is the charge the film retains on a falling voltage (the forced condition's
  ``MuscleRig.retention_*``) or the joint's voltage play.
- ``g`` is a :class:`~hasel_ssm_ros.model.slow_manifold.SlowManifold` on the operator's output
  ``Gamma`` (V), monotone on its calibrated range ``[operator_min, operator_max]``.
- ``H`` (``model_type`` ``hysteresis_dynamic_second_order`` only) is the linear load dynamics
  of unit DC gain, ``omega_n^2 / (s^2 + 2 zeta omega_n s + omega_n^2)`` with a dead time
  ``delay_s``: the resonance of the muscle on its load.  ``H = 1`` is ``model_type``
  ``hysteresis_prandtl_ishlinskii``.

**Fit** (:meth:`HysteresisModel.fit`, the same forced-response samples as the SM, bounded least
squares throughout): the plays' half-widths are a fixed geometric grid over the input span;
alternately (1) ``g`` is the monotone (Bernstein) least-squares fit of ``H[g(Gamma)]`` to
``s`` -- linear in ``g``'s coefficients because ``H`` is linear, so the dynamics never bias the
static map, which settled data alone fix through ``H``'s unit DC gain; (2) the weights are a
Gauss-Newton step of the bounded least squares ``w_i in [0, 1 - MIN_DIRECT_WEIGHT]``,
``sum w_i <= 1 - MIN_DIRECT_WEIGHT`` (halved until the error falls); (3) ``omega_n``, ``zeta``
and the delay are the output-error least squares of ``s`` against ``H[g(Gamma)]``.

**Inverse** (:meth:`HysteresisModel.inverse`), exact and monotone: ``Gamma_d = g^{-1}(x_d)``
(clipped to the image of ``g``), ``x_d = s_d + (2 zeta / omega_n + delay) ds_d/dt`` with
dynamics (the first-order part of ``H^{-1}``; the reference's acceleration is not on the
graph), then the ``u`` for which ``Gamma[u] = Gamma_d`` from the operator's present state: a
piecewise-linear, strictly increasing function of ``u`` (slope >= ``w_0``), solved on its
breakpoints, and clipped to ``[u_min, u_max]``.

**State**: the operator's memory is the plays' outputs ``p_i``.  The feedforward rebuilds it
from the *applied* commands (``muscle_command``), not from its own output;
:class:`TurningPoints` keeps the applied input's dominant extrema (the wiping-out property of
play operators), so a model put in force later starts from the exact state.  What the safe
state does to it: 0 V leaves ``p_i = min(p_i, r_i)`` (a symmetric play is not wiped at 0 V;
its state is then known exactly from the applied history, and bounded by ``r_i`` without it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
import math
from typing import Optional, Sequence

from hasel_ssm_ros.model.slow_manifold import (_describe, _finite_number, _monotone_fit,
                                               _scale_of, _stack, AroundSlowManifold,
                                               MODEL_TYPE as SM_MODEL_TYPE, ModelError,
                                               SlowManifold)
import numpy as np
from scipy.optimize import least_squares, nnls
from scipy.signal import cont2discrete, lfilter, lfilter_zi

MODEL_TYPE = 'hysteresis_prandtl_ishlinskii'
"""``model_type`` of a static :class:`HysteresisModel` (``H = 1``) in its dict / JSON."""
DYNAMIC_MODEL_TYPE = 'hysteresis_dynamic_second_order'
"""``model_type`` of a :class:`HysteresisModel` with second-order load dynamics ``H``."""
MODEL_TYPES = (MODEL_TYPE, DYNAMIC_MODEL_TYPE)
MAX_PLAYS = 8
"""Most play operators in a model."""
MIN_DIRECT_WEIGHT = 0.05
"""Least weight ``w_0`` of the direct path: ``Gamma`` rises at least this fast with ``u``, so its
inverse is unique and its slope bounded by ``1 / w_0``."""
DEFAULT_PLAY_FRACTIONS = tuple(0.01 * 2.0 ** (5.0 * k / 7.0) for k in range(8))
"""Half-widths of the fitted plays as fractions of the input span (a geometric grid)."""
FIT_ITERATIONS = 8
"""Alternations of :meth:`HysteresisModel.fit`."""
MAX_NATURAL_FREQUENCY_HZ = 1.0e4
MIN_NATURAL_FREQUENCY_HZ = 0.01
"""Lowest natural frequency of ``H`` in Hz (0 is no dynamics)."""
MAX_DAMPING_RATIO = 100.0
MIN_DAMPING_RATIO = 0.01
MAX_DELAY_S = 1.0
MAX_FIT_DELAY_SAMPLES = 5
"""Longest dead time the fit tries, in samples of the recording."""
MIN_WEIGHT = 1e-4
"""Plays whose fitted weight is below this are dropped."""
TURNING_POINTS_MAX = 512
"""Most turning points :class:`TurningPoints` keeps (beyond: the innermost pair is merged)."""
_KEYS_REQUIRED = ('model_type', 'coefficients', 'u_min', 'u_max', 'operator_min',
                  'operator_max', 'play_half_widths', 'play_weights')
_KEYS_DYNAMIC = ('natural_frequency_hz', 'damping_ratio', 'delay_s')
_KEYS = _KEYS_REQUIRED + ('input_unit', 'output_unit', 'n_grid') + _KEYS_DYNAMIC


# ---------------------------------------------------------------------- the operator
def play_outputs(u, half_widths, state0=None) -> np.ndarray:
    """
    Return the outputs ``p_i[k]`` of play operators of half-widths ``r_i`` under ``u``.

    Parameters
    ----------
    u : array_like
        The input (V), one sample per step.
    half_widths : sequence of float
        ``r_i`` in V (>= 0).
    state0 : sequence of float, optional
        The plays' outputs before the first sample (default 0: at rest at 0 V).

    Returns
    -------
    ndarray
        Shape ``(len(u), len(half_widths))``.

    """
    u = np.asarray(u, dtype=float).ravel()
    radii = [float(r) for r in half_widths]
    out = np.empty((u.size, len(radii)))
    for i, r in enumerate(radii):
        p = 0.0 if state0 is None else float(state0[i])
        col = out[:, i]
        for k, v in enumerate(u.tolist()):
            if v - r > p:
                p = v - r
            elif v + r < p:
                p = v + r
            col[k] = p
    return out


def advance_plays(state, u: float, half_widths):
    """Return the plays' outputs after the input ``u`` (one step; a tuple)."""
    out = []
    for p, r in zip(state, half_widths):
        lo, hi = u - r, u + r
        out.append(lo if p < lo else (hi if p > hi else p))
    return tuple(out)


def _gamma(u: float, state, plays, w0: float) -> float:
    g = w0 * u
    for p, (r, w) in zip(state, plays):
        lo, hi = u - r, u + r
        g += w * (lo if p < lo else (hi if p > hi else p))
    return g


def operator_inverse(gamma_d: float, state, half_widths, weights) -> float:
    """
    Return the input ``u`` that takes the operator from ``state`` to the output ``gamma_d``.

    ``Gamma(u) = w_0 u + sum_i w_i clip(p_i, u - r_i, u + r_i)`` is continuous, piecewise
    linear and strictly increasing (slope between ``w_0 > 0`` and 1); it is solved exactly on
    its breakpoints ``p_i -+ r_i``.

    Parameters
    ----------
    gamma_d : float
        Desired operator output in V.
    state : sequence of float
        The plays' present outputs ``p_i`` in V.
    half_widths, weights : sequence of float
        ``r_i`` in V and ``w_i`` (``w_0 = 1 - sum w_i``).

    """
    plays = list(zip(half_widths, weights))
    w0 = 1.0 - sum(weights)
    points = sorted(b for p, r in zip(state, half_widths) for b in (p - r, p + r))
    if not points:
        return gamma_d / w0
    u0 = points[0]
    f0 = _gamma(u0, state, plays, w0)
    if gamma_d <= f0:
        return u0 + (gamma_d - f0)          # below every breakpoint: every play moves
    for b in points[1:]:
        fb = _gamma(b, state, plays, w0)
        if gamma_d <= fb and fb > f0:
            return u0 + (b - u0) * ((gamma_d - f0) / (fb - f0))
        u0, f0 = b, fb
    return u0 + (gamma_d - f0)              # above every breakpoint


class TurningPoints:
    """
    The dominant alternating extrema of an applied input: the memory of every play operator.

    Replaying ``points`` through play operators from rest gives the same outputs as the whole
    history (wiping-out: an input beyond an earlier extremum erases it and the reversal after
    it).  The history starts at rest at ``start`` (0 V).  Moves back smaller than
    ``resolution`` are merged (the state is then within ``resolution`` of the exact one) and at
    most ``TURNING_POINTS_MAX`` points are kept.

    Parameters
    ----------
    start : float, optional
        The input at rest before the first sample (V).
    resolution : float, optional
        Smallest reversal kept, in V.

    """

    __slots__ = ('_points', '_resolution')

    def __init__(self, start: float = 0.0, resolution: float = 1e-3):
        start, resolution = float(start), float(resolution)
        if not (math.isfinite(start) and math.isfinite(resolution) and resolution >= 0.0):
            raise ValueError(f'TurningPoints needs a finite start and a finite resolution >= 0, '
                             f'got {start!r}, {resolution!r}')
        self._points = [start]
        self._resolution = resolution

    @property
    def points(self) -> tuple:
        """Return the anchor, the dominant extrema and the present input, oldest first."""
        return tuple(self._points)

    def reset(self, start: float = 0.0) -> None:
        """Forget the history (the input has rested at ``start``)."""
        self._points = [float(start)]

    def add(self, u: float) -> None:
        """Add one applied input sample (a non-finite one is ignored)."""
        u = float(u)
        if not math.isfinite(u):
            return
        pts = self._points
        if len(pts) >= 2:
            last, prev = pts[-1], pts[-2]
            rising = last >= prev
            if (u >= last) == rising or abs(u - last) <= self._resolution:
                # the same direction (or a reversal too small to keep)
                if (u >= last) == rising:
                    pts[-1] = u
            else:
                pts.append(u)
        elif u != pts[-1]:
            pts.append(u)
        # wiping-out: the present input beyond the extremum two back erases it and the
        # reversal after it (never the anchor); and, the rest being symmetric, a first
        # excursion is erased by one at least as far on the other side of the anchor
        while True:
            if len(pts) >= 4 and ((pts[-1] >= pts[-3]) if pts[-1] >= pts[-2]
                                  else (pts[-1] <= pts[-3])):
                del pts[-3:-1]
            elif len(pts) == 3 and (pts[1] - pts[0]) * (pts[2] - pts[0]) <= 0.0 \
                    and abs(pts[2] - pts[0]) >= abs(pts[1] - pts[0]):
                del pts[1]
            else:
                break
        if len(pts) > TURNING_POINTS_MAX:
            del pts[-3:-1]

    def play_state(self, half_widths) -> tuple:
        """Return the plays' outputs after the history (replayed from rest)."""
        state = tuple(0.0 for _ in half_widths)
        pts = self._points
        state = advance_plays(state, pts[0], half_widths)
        for u in pts[1:]:
            state = advance_plays(state, u, half_widths)
        return state


# ---------------------------------------------------------------------- the dynamics
def _discrete(natural_frequency_hz: float, damping_ratio: float, T_s_s: float):
    """Return ``(b, a)`` of ``H`` sampled with the recording convention (see simulate)."""
    wn = 2.0 * math.pi * natural_frequency_hz
    num, den, _ = cont2discrete(([wn * wn], [1.0, 2.0 * damping_ratio * wn, wn * wn]),
                                T_s_s, method='zoh')
    b = np.asarray(num, dtype=float).ravel()[1:]   # b_0 = 0 (strictly proper): shift by one
    return b, np.asarray(den, dtype=float).ravel()


def apply_dynamics(x, T_s_s: float, natural_frequency_hz: float, damping_ratio: float,
                   delay_s: float = 0.0, x0=None):
    """
    Return ``H[x]`` for columns of samples (at rest at ``x0``, default the first sample).

    Sample ``k`` is the output after ``x[k]`` was held for ``T_s`` (the forced responses'
    recording convention); the dead time is rounded to whole samples.

    Parameters
    ----------
    x : array_like
        Shape ``(n,)`` or ``(n, k)``.
    T_s_s : float
        Sample period in s.
    natural_frequency_hz, damping_ratio, delay_s : float
        ``omega_n / 2 pi`` in Hz (0: ``H = 1``), ``zeta`` and the dead time in s.
    x0 : float or array_like, optional
        The input at rest before the first sample.

    """
    x = np.asarray(x, dtype=float)
    if natural_frequency_hz <= 0.0 or x.shape[0] == 0:
        return x.copy()
    flat = x.ndim == 1
    X = x[:, None] if flat else x
    first = X[0] if x0 is None else np.broadcast_to(np.asarray(x0, dtype=float), X[0].shape)
    d = int(round(delay_s / T_s_s))
    if d > 0:
        X = np.vstack([np.broadcast_to(first, (min(d, X.shape[0]), X.shape[1])), X[:-d]]) \
            if d < X.shape[0] else np.broadcast_to(first, X.shape).copy()
    b, a = _discrete(natural_frequency_hz, damping_ratio, T_s_s)
    zi = lfilter_zi(b, a)[:, None] * first[None, :]
    y, _ = lfilter(b, a, X, axis=0, zi=zi)
    return y[:, 0] if flat else y


# ---------------------------------------------------------------------- the model
def _number_list(key: str, value, most: int) -> list:
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple, np.ndarray)) \
            or (isinstance(value, np.ndarray) and value.ndim != 1):
        raise ModelError(f'{key} must be a list of numbers, got {_describe(value)}')
    if len(value) > most:
        raise ModelError(f'{key} holds {len(value)} values; at most {most} are accepted')
    return [_finite_number(f'{key}[{i}]', v) for i, v in enumerate(value)]


@dataclass(eq=False)
class HysteresisModel(AroundSlowManifold):
    """
    ``s = H[g(Gamma[u])]``: the slow manifold behind a Prandtl-Ishlinskii operator.

    Parameters
    ----------
    slow_manifold : SlowManifold
        ``g`` on the operator output ``Gamma`` in V; its calibrated range is
        ``[operator_min, operator_max]``.
    play_half_widths : sequence of float
        ``r_i`` in V (> 0, at most ``MAX_PLAYS``).
    play_weights : sequence of float
        ``w_i >= 0`` with ``sum w_i <= 1 - MIN_DIRECT_WEIGHT``.
    u_min, u_max : float
        The calibrated input range in V (the inverse's output stays in it).
    natural_frequency_hz : float, optional
        ``omega_n / 2 pi`` of ``H`` in Hz; 0 (the default) is no dynamics.
    damping_ratio : float, optional
        ``zeta`` of ``H``.
    delay_s : float, optional
        Dead time of ``H`` in s.
    fit_info : dict, optional
        What :meth:`fit` found (not serialised).

    """

    slow_manifold: SlowManifold
    play_half_widths: tuple
    play_weights: tuple
    u_min: float
    u_max: float
    natural_frequency_hz: float = 0.0
    damping_ratio: float = 1.0
    delay_s: float = 0.0
    fit_info: dict = field(default_factory=dict, compare=False, repr=False)

    hysteretic = True
    """The feedforward stage keeps the operator's state from the applied commands."""

    def __post_init__(self):
        """Validate the operator, the range and the dynamics (one-line errors)."""
        if not isinstance(self.slow_manifold, SlowManifold):
            raise ModelError('slow_manifold must be a SlowManifold, got '
                             f'{type(self.slow_manifold).__name__}')
        radii = _number_list('play_half_widths', self.play_half_widths, MAX_PLAYS)
        weights = _number_list('play_weights', self.play_weights, MAX_PLAYS)
        if len(radii) != len(weights):
            raise ModelError(f'play_half_widths and play_weights must have the same length, '
                             f'got {len(radii)} and {len(weights)}')
        if any(not r > 0.0 for r in radii):
            raise ModelError(f'play_half_widths must all be > 0 V, got {radii}')
        if any(w < 0.0 for w in weights):
            raise ModelError(f'play_weights must all be >= 0, got {weights}')
        if not sum(weights) <= 1.0 - MIN_DIRECT_WEIGHT + 1e-12:
            raise ModelError(f'play_weights sum to {sum(weights):.6g}; at most '
                             f'{1.0 - MIN_DIRECT_WEIGHT:g} (the direct path keeps '
                             f'w_0 >= {MIN_DIRECT_WEIGHT:g}, so the inverse is unique)')
        u_min = _finite_number('u_min', self.u_min)
        u_max = _finite_number('u_max', self.u_max)
        sm = self.slow_manifold
        if not u_max > u_min:
            raise ModelError(f'the calibrated input range is empty or reversed: '
                             f'u_min={u_min} >= u_max={u_max}')
        if not (u_min <= sm.u_min < sm.u_max <= u_max):
            raise ModelError(f'the operator range [{sm.u_min:g}, {sm.u_max:g}] V must lie '
                             f'within the input range [{u_min:g}, {u_max:g}] V')
        if max(radii, default=0.0) > u_max - u_min:
            raise ModelError(f'play_half_widths up to {max(radii):g} V exceed the input '
                             f"range's width {u_max - u_min:g} V")
        fn = _finite_number('natural_frequency_hz', self.natural_frequency_hz)
        zeta = _finite_number('damping_ratio', self.damping_ratio)
        delay = _finite_number('delay_s', self.delay_s)
        if not (fn == 0.0 or MIN_NATURAL_FREQUENCY_HZ <= fn <= MAX_NATURAL_FREQUENCY_HZ):
            raise ModelError(f'natural_frequency_hz must be 0 (no dynamics) or in '
                             f'[{MIN_NATURAL_FREQUENCY_HZ:g}, {MAX_NATURAL_FREQUENCY_HZ:g}] Hz, '
                             f'got {fn:g}')
        if not MIN_DAMPING_RATIO <= zeta <= MAX_DAMPING_RATIO:
            raise ModelError(f'damping_ratio must be in [{MIN_DAMPING_RATIO:g}, '
                             f'{MAX_DAMPING_RATIO:g}], got {zeta:g}')
        if not 0.0 <= delay <= MAX_DELAY_S:
            raise ModelError(f'delay_s must be in [0, {MAX_DELAY_S:g}] s, got {delay:g}')
        self.play_half_widths = tuple(radii)
        self.play_weights = tuple(weights)
        self.u_min, self.u_max = u_min, u_max
        self.natural_frequency_hz, self.damping_ratio, self.delay_s = fn, zeta, delay
        self._w0 = 1.0 - sum(weights)
        self._lead_s = (zeta / (math.pi * fn) + delay) if fn > 0.0 else 0.0

    # ------------------------------------------------------------------ the SM's interface
    @property
    def dynamic(self) -> bool:
        """Tell whether the model has load dynamics ``H``."""
        return self.natural_frequency_hz > 0.0

    @property
    def rate_aware(self) -> bool:
        """Tell whether the inverse takes the reference's rate (with dynamics)."""
        return self.dynamic

    @property
    def model_type(self) -> str:
        """Return the ``model_type`` string."""
        return DYNAMIC_MODEL_TYPE if self.dynamic else MODEL_TYPE

    @property
    def direct_weight(self) -> float:
        """Return ``w_0 = 1 - sum w_i``."""
        return self._w0

    def predict(self, u):
        """Evaluate ``g`` at ``Gamma = u`` (the plays centred on the input), vectorised."""
        sm = self.slow_manifold
        return sm.predict(np.clip(u, sm.u_min, sm.u_max))

    def initial_state(self) -> tuple:
        """Return the operator's state at rest at 0 V (every play output 0)."""
        return tuple(0.0 for _ in self.play_half_widths)

    def advance(self, state, u: float) -> tuple:
        """Return the operator's state after the applied input ``u`` in V."""
        return advance_plays(state, float(u), self.play_half_widths)

    def operator(self, u, state=None) -> np.ndarray:
        """Return ``Gamma[u]`` in V along a sampled input (from ``state``, default rest)."""
        u = np.asarray(u, dtype=float).ravel()
        if not self.play_half_widths:
            return u.copy()
        p = play_outputs(u, self.play_half_widths, state)
        return self._w0 * u + p @ np.asarray(self.play_weights)

    # ------------------------------------------------------------------ inverse
    def inverse(self, s_d, s_d_dot=0.0, state=None):
        """
        Return the input in V that takes the model to ``s_d`` from the operator ``state``.

        ``x_d = s_d + (2 zeta / omega_n + delay) s_d_dot`` (with dynamics; a non-finite rate
        counts as 0), ``Gamma_d = g^{-1}(x_d)`` clipped to ``g``'s image, then the exact
        operator inverse (:func:`operator_inverse`), clipped to ``[u_min, u_max]``.  A
        non-finite ``s_d`` maps to a range end like the SM's.  Arrays: elementwise, each from
        the same ``state``.

        Parameters
        ----------
        s_d : float or array_like
            Desired observable in ``output_unit``.
        s_d_dot : float or array_like, optional
            Its rate in ``output_unit`` per s (used with dynamics only).
        state : sequence of float, optional
            The plays' outputs ``p_i`` in V (default: rest at 0 V).

        """
        if not isinstance(s_d, (float, int)) or not isinstance(s_d_dot, (float, int)):
            s_arr, r_arr = np.broadcast_arrays(np.asarray(s_d, dtype=float),
                                               np.asarray(s_d_dot, dtype=float))
            out = np.array([self.inverse(float(a), float(b), state)
                            for a, b in zip(s_arr.ravel(), r_arr.ravel())])
            return out.reshape(s_arr.shape)
        x = float(s_d)
        rate = float(s_d_dot)
        if self._lead_s > 0.0 and math.isfinite(rate) and math.isfinite(x):
            x += self._lead_s * rate
        gamma = self.slow_manifold._inverse_scalar(x)
        if state is None:
            state = self.initial_state()
        elif len(state) != len(self.play_half_widths):
            raise ValueError(f'the operator state has {len(state)} values; the model has '
                             f'{len(self.play_half_widths)} plays')
        u = operator_inverse(gamma, state, self.play_half_widths, self.play_weights)
        lo, hi = self.u_min, self.u_max
        return lo if not u > lo else (hi if u > hi else u)

    # ------------------------------------------------------------------ simulation
    def simulate(self, u, T_s_s: float = 0.0, state=None, s0: Optional[float] = None):
        """
        Return ``H[g(Gamma[u])]`` along a sampled input (``Gamma`` clipped to ``g``'s range).

        Parameters
        ----------
        u : array_like
            Input in V, one sample per ``T_s``.
        T_s_s : float
            Sample period in s (needed with dynamics).
        state : sequence of float, optional
            The operator's state before the first sample (default rest at 0 V).
        s0 : float, optional
            With dynamics: the observable at rest before the first sample (default
            ``g(Gamma[u][0])``).

        """
        sm = self.slow_manifold
        x = sm.predict(np.clip(self.operator(u, state), sm.u_min, sm.u_max))
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if not self.dynamic:
            return x
        if not (isinstance(T_s_s, (int, float)) and math.isfinite(T_s_s) and T_s_s > 0):
            raise ModelError(f'T_s_s must be a finite number > 0 with dynamics, got {T_s_s!r}')
        return apply_dynamics(x, T_s_s, self.natural_frequency_hz, self.damping_ratio,
                              self.delay_s, x0=s0)

    # ------------------------------------------------------------------ fitting
    @classmethod
    def fit(cls, trajectories: Sequence, T_s_s: Optional[float] = None, dynamic: bool = False,
            order: int = 3, play_half_widths=None, iterations: int = FIT_ITERATIONS,
            monotone: bool = True, input_unit: str = 'V', output_unit: str = 'm',
            u_range: Optional[tuple] = None,
            n_grid: Optional[int] = None) -> 'HysteresisModel':
        """
        Fit ``g``, the play weights and (``dynamic``) ``H`` to forced responses.

        Parameters
        ----------
        trajectories : sequence
            ``(u, s)`` pairs (or objects with ``.u`` / ``.y``), each starting at rest at 0 V
            (the operator starts at rest per trajectory), uniformly sampled every ``T_s_s``.
        T_s_s : float, optional
            Sample period in s (required with ``dynamic``).
        dynamic : bool, optional
            Fit the second-order load dynamics ``H`` too.
        order : int, optional
            Polynomial order of ``g``.
        play_half_widths : sequence of float, optional
            The plays' ``r_i`` in V (default ``DEFAULT_PLAY_FRACTIONS`` of the input span).
        iterations : int, optional
            Alternations (>= 1).
        monotone : bool, optional
            Kept for the SM's keywords; ``g`` is always fitted monotone here.
        input_unit, output_unit : str, optional
            Units carried by the model.
        u_range : (float, float), optional
            Calibrated input range in V (default: the data's).
        n_grid : int, optional
            Points of ``g``'s dense inverse table.

        Raises
        ------
        ModelError
            Bad arguments, too little data, or a fit that cannot be made valid.

        """
        if dynamic and not (isinstance(T_s_s, (int, float)) and math.isfinite(T_s_s)
                            and T_s_s > 0):
            raise ModelError(f'T_s_s must be a finite number > 0 for the dynamics, got '
                             f'{T_s_s!r}')
        if isinstance(order, bool) or not isinstance(order, int) or order < 1:
            raise ModelError(f'order must be an integer >= 1, got {order!r}')
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
            raise ModelError(f'iterations must be an integer >= 1, got {iterations!r}')
        u_all, s_all, groups = _stack(trajectories)
        pieces = [(u_all[groups == i], s_all[groups == i]) for i in np.unique(groups)]
        if u_range is None:
            lo, hi = float(u_all.min()), float(u_all.max())
        else:
            try:
                lo, hi = (float(v) for v in u_range)
            except (TypeError, ValueError):
                raise ModelError(f'u_range must be two numbers, got {_describe(u_range)}') \
                    from None
        if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
            raise ModelError(f'the input range must be finite and not empty, got [{lo}, {hi}] '
                             'V: excite the plant over a range of inputs')
        # data beyond the declared range (the trainer allows 1 % of it) are held at its ends,
        # as the SM's inverse is; the operator starts at rest at 0 V, so the input range
        # takes in 0 (its output stays within the hull of 0 and the input)
        u_all = np.clip(u_all, lo, hi)
        pieces = [(np.clip(u_p, lo, hi), s_p) for u_p, s_p in pieces]
        lo, hi = min(lo, 0.0), max(hi, 0.0)
        if play_half_widths is None:
            radii = [f * (hi - lo) for f in DEFAULT_PLAY_FRACTIONS]
        else:
            radii = _number_list('play_half_widths', play_half_widths, MAX_PLAYS)
            if any(not r > 0.0 for r in radii):
                raise ModelError(f'play_half_widths must all be > 0 V, got {radii}')
        m = len(radii)
        P = np.vstack([play_outputs(u_p, radii) for u_p, _ in pieces])   # (n, m)
        D = P - u_all[:, None]                                          # dGamma / dw_i
        cap = 1.0 - MIN_DIRECT_WEIGHT
        starts = np.r_[0, np.cumsum([p[0].size for p in pieces])[:-1]]
        T = float(T_s_s) if T_s_s else 1.0
        dyn = [0.0, 1.0, 0.0]   # natural frequency (0: none), damping, delay

        def filt(X):
            if not dyn[0] > 0.0:
                return X
            return np.vstack([apply_dynamics(X[a:a + n], T, *dyn) for a, n in
                              zip(starts, [p[0].size for p in pieces])])

        def fit_g(gamma):
            g_lo, g_hi = float(gamma.min()), float(gamma.max())
            if not g_hi > g_lo:
                raise ModelError('the operator output spans no range: excite the plant')
            scale = _scale_of(g_lo, g_hi)
            z = gamma / scale
            direction = 1.0 if np.polyfit(z, s_all, 1)[0] >= 0 else -1.0
            scaled = _monotone_fit(z, s_all, order, g_lo / scale, g_hi / scale, direction,
                                   transform=filt)
            coef = scaled / scale ** np.arange(order + 1)
            kw = {} if n_grid is None else {'n_grid': n_grid}
            return SlowManifold(coef, g_lo, g_hi, input_unit=input_unit,
                                output_unit=output_unit, build=False, **kw)

        def predict(sm, w):
            gamma = u_all + D @ w
            return filt(np.asarray(sm.predict(gamma), dtype=float)[:, None])[:, 0], gamma

        def cost(sm, w):
            return float(np.mean((s_all - predict(sm, w)[0]) ** 2))

        w = np.zeros(m)
        sm = fit_g(u_all)
        history = []
        for _ in range(iterations):
            # (2) the weights: a bounded Gauss-Newton step, halved until the error falls
            if m:
                pred, gamma = predict(sm, w)
                J = filt(np.asarray(sm.derivative(gamma), dtype=float)[:, None] * D)
                step = _simplex_step(J, s_all - pred, w, cap)
                c0 = cost(sm, w)
                for _half in range(12):
                    w_try = np.clip(w + step, 0.0, cap)
                    if cost(sm, w_try) <= c0:
                        w = w_try
                        break
                    step *= 0.5
            # (3) the dynamics: output-error least squares on omega_n, zeta (each delay)
            if dynamic:
                x = np.asarray(sm.predict(u_all + D @ w), dtype=float)
                dyn[:] = _fit_dynamics(x, s_all, T, pieces, starts, dyn)
            # (1) g through H
            sm = fit_g(u_all + D @ w)
            history.append({'weights': [float(v) for v in w], 'dynamics': list(dyn),
                            'rms': math.sqrt(cost(sm, w))})
        keep = [i for i in range(m) if w[i] >= MIN_WEIGHT]
        radii_kept = [float(radii[i]) for i in keep]
        weights_kept = [float(w[i]) for i in keep]
        gamma = u_all + D[:, keep] @ np.asarray(weights_kept) if keep else u_all
        sm = fit_g(gamma)
        u_lo, u_hi = lo, hi
        info = {'history': history, 'order': order, 'candidate_half_widths_V': radii,
                'train_rms': math.sqrt(float(np.mean(
                    (s_all - filt(np.asarray(sm.predict(gamma))[:, None])[:, 0]) ** 2)))}
        model = cls(sm, radii_kept, weights_kept, u_lo, u_hi,
                    natural_frequency_hz=dyn[0] if dynamic else 0.0,
                    damping_ratio=dyn[1] if dynamic else 1.0,
                    delay_s=dyn[2] if dynamic else 0.0, fit_info=info)
        return model

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict:
        """Return the flat dict of plain types; :meth:`from_dict` inverts it."""
        sm = self.slow_manifold
        out = {'model_type': self.model_type,
               'coefficients': [float(c) for c in sm.coefficients],
               'u_min': self.u_min, 'u_max': self.u_max,
               'operator_min': sm.u_min, 'operator_max': sm.u_max,
               'play_half_widths': list(self.play_half_widths),
               'play_weights': list(self.play_weights),
               'input_unit': sm.input_unit, 'output_unit': sm.output_unit,
               'n_grid': int(sm.n_grid)}
        if self.dynamic:
            out.update(natural_frequency_hz=self.natural_frequency_hz,
                       damping_ratio=self.damping_ratio, delay_s=self.delay_s)
        return out

    def to_json(self) -> str:
        """Return the model as one JSON object (the ``model`` ROS parameter)."""
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, d, build: bool = True) -> 'HysteresisModel':
        """
        Build a model from :meth:`to_dict` output, refusing anything malformed as a whole.

        Parameters
        ----------
        d : dict
            ``model_type`` (one of :data:`MODEL_TYPES`), ``coefficients``, ``u_min`` <
            ``u_max`` (the input range, V), ``operator_min`` < ``operator_max`` (``g``'s range
            on ``Gamma``, within it), ``play_half_widths`` and ``play_weights`` (equal-length
            lists), ``input_unit`` / ``output_unit`` / ``n_grid`` (optional) and, for the
            dynamic type only, ``natural_frequency_hz`` (> 0), ``damping_ratio`` and
            ``delay_s``.
        build : bool, optional
            Build ``g``'s dense inverse table now.

        Raises
        ------
        ModelError
            One line naming the field.

        """
        if not isinstance(d, dict):
            raise ModelError(f'a hysteresis model must be a dict, got {type(d).__name__}')
        kind = d.get('model_type')
        if not isinstance(kind, str) or kind not in MODEL_TYPES:
            raise ModelError(f'model_type must be one of {list(MODEL_TYPES)}, got '
                             f'{_describe(kind)}')
        missing = [k for k in _KEYS_REQUIRED if k not in d]
        if kind == DYNAMIC_MODEL_TYPE:
            missing += [k for k in _KEYS_DYNAMIC if k not in d]
        if missing:
            raise ModelError(f"model_type '{kind}' is missing {missing}")
        unknown = [k for k in d if k not in _KEYS]
        if unknown:
            raise ModelError(f'model has unknown keys {_describe(unknown)}')
        if kind == MODEL_TYPE:
            mixed = [k for k in _KEYS_DYNAMIC if k in d]
            if mixed:
                raise ModelError(f"model has {mixed} but model_type is '{MODEL_TYPE}' (no "
                                 f"dynamics); set model_type '{DYNAMIC_MODEL_TYPE}'")
        op_lo = _finite_number('operator_min', d['operator_min'])
        op_hi = _finite_number('operator_max', d['operator_max'])
        if not op_hi > op_lo:
            raise ModelError(f'operator_min {op_lo:g} must be below operator_max {op_hi:g} (the '
                             'range of g on the operator output, V)')
        sm = SlowManifold.from_dict({'model_type': SM_MODEL_TYPE,
                                     'coefficients': d['coefficients'],
                                     'u_min': d['operator_min'], 'u_max': d['operator_max'],
                                     **{k: d[k] for k in ('input_unit', 'output_unit',
                                                          'n_grid') if k in d}},
                                    build=False)
        dyn = {}
        if kind == DYNAMIC_MODEL_TYPE:
            dyn = {k: d[k] for k in _KEYS_DYNAMIC}
            if not _finite_number('natural_frequency_hz', dyn['natural_frequency_hz']) > 0:
                raise ModelError(f"model_type '{DYNAMIC_MODEL_TYPE}' needs "
                                 'natural_frequency_hz > 0')
        model = cls(sm, d['play_half_widths'], d['play_weights'], d['u_min'], d['u_max'],
                    **dyn)
        if build:
            model.build_inverse()
        return model


def _simplex_step(J, resid, w, cap: float):
    """
    Return the Gauss-Newton step ``v - w`` of the bounded weights.

    ``v`` minimises ``|J (v - w) - resid|`` with ``v >= 0``, ``sum v <= cap``: a non-negative
    least squares with a slack ``v_0 = cap - sum v >= 0``, the equality ``sum v + v_0 = cap``
    held by a heavily weighted row.
    """
    col = np.maximum(np.sqrt(np.mean(J ** 2, axis=0)), 1e-300)
    A = J / col                                   # in scaled variables x = v * col
    target = resid + A @ (w * col)
    big = 1e3 * math.sqrt(float(np.mean(A ** 2)) * A.shape[0])
    m = A.shape[1]
    design = np.zeros((A.shape[0] + 1, m + 1))
    design[:-1, :m] = A
    design[-1, :m] = big / col
    design[-1, m] = big
    rhs = np.r_[target, big * cap]
    x, _ = nnls(design, rhs, maxiter=50 * (m + 1))
    v = np.clip(x[:m] / col, 0.0, cap)
    total = float(np.sum(v))
    if total > cap:
        v *= cap / total
    return v - w


def _fit_dynamics(x, s, T_s_s: float, pieces, starts, previous) -> list:
    """
    Return ``[f_n Hz, zeta, delay s]`` minimising ``|s - H[x]|`` (output error).

    Without a previous fit every dead time ``0..MAX_FIT_DELAY_SAMPLES`` samples is tried from
    5 Hz and ``zeta = 0.7``; with one, its dead time is kept and ``f_n``, ``zeta`` refined.
    """
    f_hi = 0.45 / T_s_s
    sizes = [p[0].size for p in pieces]

    def simulate(params, d):
        return np.concatenate([apply_dynamics(x[a:a + n], T_s_s, params[0], params[1],
                                              d * T_s_s) for a, n in zip(starts, sizes)])

    if f_hi <= 0.05:
        raise ModelError(f'a sample period of {T_s_s:g} s is too long to fit load dynamics '
                         '(Nyquist below 0.1 Hz)')
    if previous[0] > 0:
        guesses = [(previous[0], previous[1], int(round(previous[2] / T_s_s)))]
    else:
        guesses = [(min(5.0, 0.2 * f_hi), 0.7, d) for d in range(MAX_FIT_DELAY_SAMPLES + 1)]
    guesses = [(min(max(f0, 0.06), 0.99 * f_hi), min(max(z0, 0.02), 9.9), d)
               for f0, z0, d in guesses]
    best = None
    for f0, z0, d in guesses:
        res = least_squares(lambda p: simulate(p, d) - s, x0=[f0, z0],
                            bounds=([0.05, MIN_DAMPING_RATIO], [f_hi, 10.0]),
                            x_scale=[f0, z0], max_nfev=40)
        if best is None or res.cost < best[0]:
            best = (res.cost, float(res.x[0]), float(res.x[1]), d * T_s_s)
    return [best[1], best[2], best[3]]


__all__ = ['DYNAMIC_MODEL_TYPE', 'HysteresisModel', 'MODEL_TYPE', 'MODEL_TYPES',
           'TurningPoints', 'apply_dynamics', 'operator_inverse', 'play_outputs']
