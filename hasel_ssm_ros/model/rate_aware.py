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
A rate-aware model: the slow manifold with a first-order lag, and its inverse (our extension).

The paper's feedforward inverts the static slow manifold, ``V_ff = g^{-1}(theta_d)``; its
outlook names "rate-dependent corrections for faster inputs" as future work.  This module is
such a correction, not part of the paper.  The observable ``s`` (the joint angle ``theta`` in
rad, or a stroke in m) is modelled as lagging behind the slow manifold ``g(u)`` with a
time constant ``tau(s) >= 0`` in s::

    s + tau(s) * ds/dt = g(u),        tau(s) = sum_j c_j s^j

(``c_j`` in ``s / output_unit^j``).  For ``tau = 0`` it is the SM; along a slow input it is
the SM's first-order correction.  Its exact inverse along a known reference ``s_d(t)`` is
the feedforward::

    V_ff = g^{-1}(s_d + tau(s_d) * ds_d/dt)

with the argument clipped to the calibrated image of ``g`` (so the inverse never
extrapolates), and then ``V_ff`` through the controller's voltage and slew limits like the
static feedforward.

Fit (:meth:`RateAwareModel.fit`), from the same forced-response samples as the SM (no decay
experiment): ``s`` is smoothed and differentiated with a Savitzky-Golay filter (cubic, a
window of about 0.1 s), then, alternately, ``c`` is the non-negative least-squares fit of
``g(u) - s = tau(s) ds/dt`` and ``g`` the SM fitted to the lag-corrected target
``s + tau(s) ds/dt`` (the static map without the lag bias).  The model's prediction
(:meth:`RateAwareModel.simulate`) integrates the lag from the first sample, so its NMTE is
that of a simulated trajectory, comparable with the SM's ``g(u)``.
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
from scipy.optimize import lsq_linear, minimize_scalar
from scipy.signal import lfilter, savgol_filter

MODEL_TYPE = 'rate_aware_first_order_lag'
"""``model_type`` of a :class:`RateAwareModel` in its dict / JSON."""
MAX_TAU_COEFFICIENTS = 4
"""Most coefficients ``c_0 .. c_3`` of ``tau(s)`` (order 3)."""
MAX_TAU_S = 60.0
"""Largest time constant ``tau`` in s accepted anywhere on the image of ``g``."""
SMOOTHING_WINDOW_S = 0.101
"""Savitzky-Golay window of the fit's smoothed derivative, in s (cubic fit)."""
FIT_ITERATIONS = 4
"""Alternations between ``tau`` and ``g`` in :meth:`RateAwareModel.fit`."""
_TAU_KEYS = ('tau_coefficients',)
_SM_KEYS = ('coefficients', 'u_min', 'u_max', 'input_unit', 'output_unit', 'n_grid')


def _tau_poly(coef: np.ndarray, s):
    return np.polynomial.polynomial.polyval(s, coef)


def smoothed_derivative(s, T_s_s: float, window_s: float = SMOOTHING_WINDOW_S):
    """
    Return the Savitzky-Golay smoothed ``s`` and its derivative ``ds/dt`` (per s).

    Parameters
    ----------
    s : array_like
        Uniformly sampled observable (rad or m).
    T_s_s : float
        Sample period in s.
    window_s : float, optional
        Window length in s (cubic fit; shortened to the record if it is shorter).

    """
    s = np.asarray(s, dtype=float)
    n = int(round(window_s / T_s_s)) | 1
    n = min(n, s.size if s.size % 2 else s.size - 1)
    if n < 5:
        raise ModelError(f'a trajectory of {s.size} samples is too short to differentiate')
    return (savgol_filter(s, n, 3, mode='interp'),
            savgol_filter(s, n, 3, deriv=1, delta=T_s_s, mode='interp'))


@dataclass(eq=False)
class RateAwareModel(AroundSlowManifold):
    """
    The first-order lag model ``s + tau(s) ds/dt = g(u)`` around a :class:`SlowManifold`.

    Parameters
    ----------
    slow_manifold : SlowManifold
        The static map ``g`` (V -> rad or m) and its dense inverse.
    tau_coefficients : sequence of float
        ``c_j`` of ``tau(s) = sum_j c_j s^j`` in ``s / output_unit^j``; ``tau`` must be
        within ``[0, MAX_TAU_S]`` s on the calibrated image of ``g``.
    fit_info : dict, optional
        What :meth:`fit` found (not serialised).

    """

    slow_manifold: SlowManifold
    tau_coefficients: np.ndarray
    fit_info: dict = field(default_factory=dict, compare=False, repr=False)

    rate_aware = True
    """The feedforward stage passes the reference's rate to :meth:`inverse`."""

    def __post_init__(self):
        """Validate ``tau`` (finite, at most ``MAX_TAU_COEFFICIENTS``, in range)."""
        if not isinstance(self.slow_manifold, SlowManifold):
            raise ModelError('slow_manifold must be a SlowManifold, got '
                             f'{type(self.slow_manifold).__name__}')
        coef = self.tau_coefficients
        if isinstance(coef, (str, bytes)) or not hasattr(coef, '__len__'):
            raise ModelError(f'tau_coefficients must be a list of numbers, got '
                             f'{_describe(coef)}')
        if not 1 <= len(coef) <= MAX_TAU_COEFFICIENTS:
            raise ModelError(f'tau_coefficients must hold 1 to {MAX_TAU_COEFFICIENTS} values, '
                             f'got {len(coef)}')
        coef = np.array([_finite_number(f'tau_coefficients[{i}]', c)
                         for i, c in enumerate(coef)], dtype=float)
        sm = self.slow_manifold
        lo, hi = (float(v) for v in sm.predict(np.array([sm.u_min, sm.u_max])))
        grid = np.linspace(min(lo, hi), max(lo, hi), 257)
        with np.errstate(all='ignore'):
            tau = _tau_poly(coef, grid)
        if not (np.all(np.isfinite(tau)) and np.min(tau) >= 0.0 and np.max(tau) <= MAX_TAU_S):
            raise ModelError(
                f'tau_coefficients give tau(s) in [{np.min(tau):.3g}, {np.max(tau):.3g}] s on '
                f'the image [{grid[0]:.6g}, {grid[-1]:.6g}] {sm.output_unit} of g; it must '
                f'stay within [0, {MAX_TAU_S:g}] s')
        self.tau_coefficients = coef
        self._tau = tuple(coef.tolist())

    # ------------------------------------------------------------------ the SM's interface
    @property
    def u_min(self) -> float:
        """Return the lower end of the calibrated input range in ``input_unit``."""
        return self.slow_manifold.u_min

    @property
    def u_max(self) -> float:
        """Return the upper end of the calibrated input range in ``input_unit``."""
        return self.slow_manifold.u_max

    def predict(self, u):
        """Evaluate the static map ``g(u)`` (the model's steady state), vectorised."""
        return self.slow_manifold.predict(u)

    def tau(self, s):
        """Evaluate the time constant in s at ``s`` (vectorised; ``s`` in output_unit)."""
        out = _tau_poly(self.tau_coefficients, np.asarray(s, dtype=float))
        return float(out) if np.ndim(out) == 0 else out

    # ------------------------------------------------------------------ inverse
    def inverse(self, s_d, s_d_dot=0.0):
        """
        Return ``V_ff = g^{-1}(s_d + tau(s_d) ds_d/dt)`` in ``input_unit``.

        ``s_d`` is clipped to the image of ``g`` before ``tau`` is evaluated, and the argument
        of ``g^{-1}`` is clipped to it by the SM's inverse.  A non-finite rate counts as 0
        (the static inverse); a non-finite ``s_d`` maps to a range end like the SM's.

        Parameters
        ----------
        s_d : float or array_like
            Desired observable in ``output_unit`` (rad or m).
        s_d_dot : float or array_like, optional
            Its time derivative in ``output_unit`` per s.

        """
        sm = self.slow_manifold
        if isinstance(s_d, (float, int)) and isinstance(s_d_dot, (float, int)):
            s_d, rate = float(s_d), float(s_d_dot)
            if rate == 0.0 or not math.isfinite(rate) or not math.isfinite(s_d):
                return sm._inverse_scalar(s_d)
            lo, hi = sm.s_min, sm.s_max
            x = lo if s_d < lo else (hi if s_d > hi else s_d)
            tau = 0.0
            for c in reversed(self._tau):
                tau = tau * x + c
            return sm._inverse_scalar(s_d + tau * rate)
        s_d = np.asarray(s_d, dtype=float)
        rate = np.asarray(s_d_dot, dtype=float)
        rate = np.where(np.isfinite(rate), rate, 0.0)
        x = np.clip(s_d, sm.s_min, sm.s_max)
        return sm.inverse(s_d + _tau_poly(self.tau_coefficients, x) * rate)

    # ------------------------------------------------------------------ simulation
    def simulate(self, u, T_s_s: float, s0: Optional[float] = None) -> np.ndarray:
        """
        Integrate ``s + tau(s) ds/dt = g(u)`` under a sampled input.

        Sample ``k`` is the observable after ``u[k]`` was held for ``T_s`` (the recording
        convention of the forced responses): ``s_k = g_k + (s_{k-1} - g_k) exp(-T_s /
        tau(s_{k-1}))``, ``g_k = g(u_k)``.

        Parameters
        ----------
        u : array_like
            Input in ``input_unit``, one sample per ``T_s``.
        T_s_s : float
            Sample period in s.
        s0 : float, optional
            Observable before the first sample (default ``g(u[0])``).

        Returns
        -------
        ndarray
            The simulated observable, one sample per input sample.

        """
        g = np.asarray(self.slow_manifold.predict(np.asarray(u, dtype=float)), dtype=float)
        out = np.empty(g.size)
        s = float(g[0]) if s0 is None else float(s0)
        coef = self._tau
        for k, gk in enumerate(g.tolist()):
            tau = 0.0
            for c in reversed(coef):
                tau = tau * s + c
            s = gk if tau <= 0.0 else gk + (s - gk) * math.exp(-T_s_s / tau)
            out[k] = s
        return out

    # ------------------------------------------------------------------ fitting
    @classmethod
    def fit(cls, trajectories: Sequence, T_s_s: float, tau_order: int = 0,
            smoothing_window_s: float = SMOOTHING_WINDOW_S,
            iterations: int = FIT_ITERATIONS, **sm_kwargs) -> 'RateAwareModel':
        """
        Fit ``g`` and ``tau`` to forced-response samples (see the module docstring).

        Parameters
        ----------
        trajectories : sequence
            ``(u, s)`` pairs (or objects with ``.u`` / ``.y``), as for
            :meth:`SlowManifold.fit`, uniformly sampled every ``T_s_s``.
        T_s_s : float
            Sample period in s.
        tau_order : int, optional
            Polynomial order of ``tau(s)``, 0 (a constant, the default) to
            ``MAX_TAU_COEFFICIENTS - 1``.
        smoothing_window_s : float, optional
            Savitzky-Golay window in s of the smoothed derivative.
        iterations : int, optional
            Alternations between ``tau`` and ``g`` (>= 1).
        **sm_kwargs
            Passed to :meth:`SlowManifold.fit` (order, monotone, units, u_range, ...).

        Raises
        ------
        ModelError
            What :meth:`SlowManifold.fit` refuses; bad arguments; a ``tau`` out of range.

        """
        if not (isinstance(T_s_s, (int, float)) and math.isfinite(T_s_s) and T_s_s > 0):
            raise ModelError(f'T_s_s must be a finite number > 0, got {T_s_s!r}')
        if isinstance(tau_order, bool) or not isinstance(tau_order, int) \
                or not 0 <= tau_order < MAX_TAU_COEFFICIENTS:
            raise ModelError(f'tau_order must be an integer in 0..{MAX_TAU_COEFFICIENTS - 1}, '
                             f'got {tau_order!r}')
        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
            raise ModelError(f'iterations must be an integer >= 1, got {iterations!r}')
        u_all, s_all, groups = _stack(trajectories)
        pieces = [(u_all[groups == i], s_all[groups == i]) for i in np.unique(groups)]
        smooth = [smoothed_derivative(s, T_s_s, smoothing_window_s) for _, s in pieces]
        u = np.concatenate([p[0] for p in pieces])
        s_f = np.concatenate([sm[0] for sm in smooth])
        ds = np.concatenate([sm[1] for sm in smooth])
        # the SM alone first (its order choice, if any, is kept for the refits)
        sm = SlowManifold.fit(pieces, **sm_kwargs)
        kwargs = dict(sm_kwargs, order=sm.order)
        design = np.stack([ds * s_f ** j for j in range(tau_order + 1)], axis=1)
        # scale the columns so that the bounded least squares is well conditioned
        col = np.maximum(np.sqrt(np.mean(design ** 2, axis=0)), 1e-300)
        history = []
        for _ in range(iterations):
            resid = sm.predict(u) - s_f
            if tau_order == 0:
                res = lsq_linear(design / col, resid, bounds=(0.0, np.inf))
            else:
                res = lsq_linear(design / col, resid)
            coef = res.x / col
            history.append([float(c) for c in coef])
            target = s_f + design @ coef
            pieces_lag = [(u_p, t_p) for (u_p, _), t_p in
                          zip(pieces, np.split(target, np.cumsum([p[0].size for p in pieces])
                                               [:-1]))]
            sm = SlowManifold.fit(pieces_lag, **kwargs)
        lag = s_f + design @ coef
        info = {'tau_history': history, 'tau_order': tau_order, 'T_s_s': float(T_s_s),
                'smoothing_window_s': float(smoothing_window_s), 'sm_fit_info': sm.fit_info,
                'lag_rms': float(np.sqrt(np.mean((sm.predict(u) - lag) ** 2)))}
        if tau_order == 0 and T_s_s <= coef[0] <= MAX_TAU_S / 5.0:
            # a constant tau is a linear, unit-DC-gain filter H: refit g THROUGH it (output
            # error, linear in g's coefficients) so the lag cannot bend the static map (a lag
            # under one sample is no lag: the derivative fit's g stays)
            sm, tau = _fit_through_lag(pieces, T_s_s, float(coef[0]), sm, kwargs)
            coef = np.array([tau])
            info['output_error_tau_s'] = tau
        return cls(sm, coef, fit_info=info)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict:
        """Return the flat dict (the SM's keys plus ``tau_coefficients``); see from_dict."""
        out = self.slow_manifold.to_dict()
        out['model_type'] = MODEL_TYPE
        out['tau_coefficients'] = [float(c) for c in self.tau_coefficients]
        return out

    def to_json(self) -> str:
        """Return the model as one JSON object (the ``model`` ROS parameter)."""
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, d, build: bool = True) -> 'RateAwareModel':
        """
        Build a model from :meth:`to_dict` output, refusing anything malformed as a whole.

        Parameters
        ----------
        d : dict
            ``model_type`` ``'rate_aware_first_order_lag'`` (required), the keys of
            :meth:`SlowManifold.from_dict` and ``tau_coefficients`` (1 to
            ``MAX_TAU_COEFFICIENTS`` finite numbers, in s / output_unit^j).
        build : bool, optional
            Build the SM's dense inverse table now.

        Raises
        ------
        ModelError
            Naming the field: what :meth:`SlowManifold.from_dict` refuses, a missing or bad
            ``tau_coefficients``, or a ``tau`` outside ``[0, MAX_TAU_S]`` s.

        """
        if not isinstance(d, dict):
            raise ModelError(f'a rate-aware model must be a dict, got {type(d).__name__}')
        if d.get('model_type') != MODEL_TYPE:
            raise ModelError(f"model_type must be '{MODEL_TYPE}', got "
                             f'{_describe(d.get("model_type"))}')
        if 'tau_coefficients' not in d:
            raise ModelError(f"model_type '{MODEL_TYPE}' needs tau_coefficients (the time "
                             'constant tau(s) in s)')
        tau = d['tau_coefficients']
        if not isinstance(tau, (list, tuple)):
            raise ModelError(f'tau_coefficients must be a list of numbers, got '
                             f'{_describe(tau)}')
        sm_dict = {k: v for k, v in d.items() if k not in _TAU_KEYS}
        sm_dict['model_type'] = SM_MODEL_TYPE
        sm = SlowManifold.from_dict(sm_dict, build=False)
        model = cls(sm, list(tau))
        if build:
            model.build_inverse()
        return model


def _lag_filter(X, T_s_s: float, tau_s: float, sizes):
    """Apply ``s_k = a s_{k-1} + (1 - a) x_k``, ``a = exp(-T_s / tau)``, per trajectory."""
    a = math.exp(-T_s_s / tau_s)
    out, start = [], 0
    for n in sizes:
        block = X[start:start + n]
        zi = a * block[:1]          # at rest at the first sample
        y, _ = lfilter([1.0 - a], [1.0, -a], block, axis=0, zi=zi)
        out.append(y)
        start += n
    return np.vstack(out)


def _fit_through_lag(pieces, T_s_s: float, tau0_s: float, sm: SlowManifold, kwargs: dict):
    """
    Return ``(g, tau)`` minimising ``|s - H_tau[g(u)]|`` (the lag's output error).

    ``g`` is fitted through the lag filter (monotone Bernstein least squares, linear in its
    coefficients, on the SM's range and order), ``tau`` by a bounded scalar search around the
    derivative fit's ``tau0_s``.  The unit DC gain of ``H`` leaves the settled data to fix
    ``g``: the static map is not bent to absorb the lag.
    """
    u = np.concatenate([p[0] for p in pieces])
    s = np.concatenate([p[1] for p in pieces])
    sizes = [p[0].size for p in pieces]
    order = sm.order
    scale = _scale_of(sm.u_min, sm.u_max)
    z, z0, z1 = u / scale, sm.u_min / scale, sm.u_max / scale
    direction = 1.0 if sm.increasing else -1.0

    def fit_g(tau):
        scaled = _monotone_fit(z, s, order, z0, z1, direction,
                               transform=lambda X: _lag_filter(X, T_s_s, tau, sizes))
        return scaled

    def cost(log_tau):
        tau = math.exp(log_tau)
        scaled = fit_g(tau)
        x = np.polynomial.polynomial.polyval(z, scaled)
        return float(np.mean((s - _lag_filter(x[:, None], T_s_s, tau, sizes)[:, 0]) ** 2))

    lo = math.log(max(T_s_s / 10.0, tau0_s / 5.0))   # tau0 in [T_s, MAX_TAU_S / 5]: lo < hi
    hi = math.log(min(MAX_TAU_S, tau0_s * 5.0))
    res = minimize_scalar(cost, bounds=(lo, hi), method='bounded',
                          options={'xatol': 1e-3})
    tau = float(math.exp(res.x))
    scaled = fit_g(tau)
    coef = scaled / scale ** np.arange(order + 1)
    fitted = SlowManifold(coef, sm.u_min, sm.u_max, input_unit=sm.input_unit,
                          output_unit=sm.output_unit, n_grid=sm.n_grid, build=False,
                          fit_info=dict(sm.fit_info, fitted_through_lag=True))
    return fitted, tau
