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
The slow manifold (SM) as a polynomial map from input to observable, and its inverse.

Paper, Methods "Data-driven modeling via slow manifold": for a scalar input ``u`` and a scalar
observable ``s``, the SM is ``s = g(u) = sum_i S_i u^i``, fitted to forced-response samples.
Methods "Numerical inverse": the feedforward ``V_ff = g^{-1}(theta_d)`` is read from a dense
precomputed interpolant over ``(u, g(u))``; ``theta_d`` is clipped to the calibrated image of
``g`` first, so the inverse never extrapolates.

Inputs may be signed: the antagonistic joint uses ``u in [-V_max, V_max]`` in V, the sign
selecting the side, and ``s`` is the joint angle in rad. The units are carried as strings in
``input_unit`` / ``output_unit`` and travel with the model.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field, InitVar
import json
import math
import reprlib
import time
from typing import Optional, Sequence

import numpy as np
from scipy.optimize import lsq_linear
from scipy.special import comb

MODEL_TYPE = 'slow_manifold_polynomial'
DEFAULT_MAX_ORDER = 7
DEFAULT_N_GRID = 4097
_MONOTONE_GRID = 2001
#: Largest fold of ``g``, as a fraction of its image span, accepted as monotone.
MONOTONE_TOLERANCE = 1e-3

# Bounds of a model (the schema of :meth:`SlowManifold.from_dict` / :meth:`from_json`).  A
# fitted order-7 model is about 340 characters of JSON; the largest the schema allows (32
# coefficients of 24 characters, pretty-printed) about 1.3 k.
MAX_COEFFICIENTS = 32
"""Most polynomial coefficients ``S_0 .. S_31`` (order 31; the paper uses up to 7)."""
MIN_N_GRID = 16
MAX_N_GRID = 65537
"""Most points of the dense inverse table (its build takes a few ms; 4097 is the default)."""
MAX_UNIT_CHARS = 32
"""Longest ``input_unit`` / ``output_unit`` string."""
MAX_IMAGE = 1e300
"""Refuse a ``g`` whose bound ``sum_i |S_i| u_scale^i`` exceeds this (it cannot be evaluated
without overflow; ``u_scale = max(|u_min|, |u_max|)``)."""
MAX_JSON_CHARS = 16384
"""Longest model JSON accepted (about 12 times the largest the schema allows)."""
MAX_JSON_CONTAINERS = 4
"""Most ``[`` and ``{`` characters in a model JSON (one flat object and its lists: the
hysteresis model has three): this bounds the nesting depth before the text is parsed."""
MAX_JSON_COMMAS = MAX_COEFFICIENTS + 48
"""Most ``,`` characters in a model JSON (32 coefficients, 2 x 8 plays and 13 keys need 60)."""
_MAX_INT_DIGITS = 30
_KEYS_REQUIRED = ('coefficients', 'u_min', 'u_max')
_KEYS = _KEYS_REQUIRED + ('model_type', 'input_unit', 'output_unit', 'n_grid')
_TABLE_CHUNK = 2048


class ModelError(ValueError):
    """A model could not be fitted or loaded; the message names the problem."""


class NonMonotoneError(ModelError):
    """The fitted ``g`` is not monotone over the calibrated range, so it has no inverse."""


class _LongInteger:
    """Placeholder for a JSON integer of more than ``_MAX_INT_DIGITS`` digits (not converted)."""

    __slots__ = ('digits',)

    def __init__(self, text: str):
        self.digits = len(text.lstrip('-'))


def _parse_int(text: str):
    return int(text) if len(text) <= _MAX_INT_DIGITS else _LongInteger(text)


class _ShortRepr(reprlib.Repr):
    """
    A ``reprlib`` with short limits that never calls ``repr()`` on a huge integer.

    Beyond ``sys.get_int_max_str_digits()`` digits that ``repr()`` raises ValueError.
    """

    def repr_int(self, x, level):
        if abs(x) < 10 ** 18:
            return repr(x)
        return f'<an integer of about {int(x.bit_length() * math.log10(2)) + 1} digits>'

    def repr__LongInteger(self, x, level):
        return f'<a {x.digits}-digit integer>'


_REPR = _ShortRepr()
_REPR.maxlevel, _REPR.maxstring, _REPR.maxother, _REPR.maxlist, _REPR.maxdict = 2, 30, 30, 4, 4


def _describe(value) -> str:
    """Return a short description of a refused value (never its whole text)."""
    if isinstance(value, np.integer):
        value = int(value)
    return _REPR.repr(value)


def _finite_number(key: str, value) -> float:
    """Return ``value`` as a finite float, or refuse it naming ``key``."""
    if isinstance(value, _LongInteger):
        raise ModelError(f'{key} must be a finite number of at most {_MAX_INT_DIGITS} digits, '
                         f'got {_describe(value)}')
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer,
                                                                     np.floating)):
        raise ModelError(f'{key} must be a number, got {_describe(value)}')
    try:
        out = float(value)
    except OverflowError:
        raise ModelError(f'{key} must be a finite number, got {_describe(value)}') from None
    if not math.isfinite(out):
        raise ModelError(f'{key} must be a finite number (non-finite values are refused), '
                         f'got {out}')
    return out


def _check_n_grid(value) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or not MIN_N_GRID <= value <= MAX_N_GRID:
        raise ModelError(f'n_grid must be an integer in [{MIN_N_GRID}, {MAX_N_GRID}], got '
                         f'{_describe(value)}')
    return int(value)


def _check_unit(key: str, value) -> str:
    if not isinstance(value, str) or len(value) > MAX_UNIT_CHARS:
        raise ModelError(f'{key} must be a string of at most {MAX_UNIT_CHARS} characters, got '
                         f'{_describe(value)}')
    return value


def _scale_of(u_min: float, u_max: float) -> float:
    s = max(abs(u_min), abs(u_max))
    return s if s > 0 else 1.0


def _vander(z: np.ndarray, order: int) -> np.ndarray:
    return np.vander(z, order + 1, increasing=True)


def _stack(data) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Concatenate ``(u, s)`` pairs or Trajectory-like objects; return group index per sample."""
    us, ss, groups = [], [], []
    for i, item in enumerate(data):
        if hasattr(item, 'u') and hasattr(item, 'y'):
            u, s = item.u, item.y
        else:
            u, s = item
        u = np.asarray(u, dtype=float).ravel()
        s = np.asarray(s, dtype=float).ravel()
        if u.shape != s.shape:
            raise ModelError(f'trajectory {i}: input has {u.size} samples but the observable '
                             f'has {s.size}')
        if u.size == 0:
            raise ModelError(f'trajectory {i} is empty')
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(s))):
            raise ModelError(f'trajectory {i} contains non-finite samples')
        us.append(u)
        ss.append(s)
        groups.append(np.full(u.size, i))
    if not us:
        raise ModelError('no trajectories given')
    return np.concatenate(us), np.concatenate(ss), np.concatenate(groups)


def _lstsq_poly(z, s, order, ridge):
    phi = _vander(z, order)
    if ridge > 0:
        reg = math.sqrt(ridge) * np.eye(order + 1)[1:]
        phi = np.vstack([phi, reg])
        s = np.concatenate([s, np.zeros(order)])
    coef, *_ = np.linalg.lstsq(phi, s, rcond=None)
    return coef


def _bernstein_to_power(b: np.ndarray, z0: float, z1: float) -> np.ndarray:
    """Power coefficients in ``z`` of ``sum_j b_j B_{j,n}((z - z0)/(z1 - z0))``."""
    n = len(b) - 1
    # coefficients in w = (z - z0)/(z1 - z0): a_k = sum_{j<=k} b_j C(n,k) C(k,j) (-1)^(k-j)
    a_w = np.zeros(n + 1)
    for k in range(n + 1):
        for j in range(k + 1):
            a_w[k] += b[j] * comb(n, k) * comb(k, j) * (-1) ** (k - j)
    # substitute w = (z - z0) / L
    poly = np.polynomial.Polynomial(a_w)
    lin = np.polynomial.Polynomial([-z0 / (z1 - z0), 1.0 / (z1 - z0)])
    out = poly(lin).coef
    return np.pad(out, (0, n + 1 - out.size))


def _monotone_fit(z, s, order, z0, z1, direction, transform=None):
    """
    Least squares with a monotone Bernstein parametrisation on ``[z0, z1]``.

    ``b_j = c + direction * sum_{i<=j} d_i`` with ``d_i >= 0``: non-decreasing (or
    non-increasing) Bernstein coefficients are sufficient for a monotone polynomial.
    ``transform``, if given, is a linear map applied to the design's columns (an
    ``(n, k)`` array to an ``(n, k)`` array, such as a unit-DC-gain output filter ``H``):
    the fit is then of ``H[g(z)]`` to ``s``, which is still linear in the coefficients.
    """
    w = (z - z0) / (z1 - z0)
    n = order
    basis = np.stack([comb(n, j) * w ** j * (1 - w) ** (n - j) for j in range(n + 1)], axis=1)
    cum = np.tril(np.ones((n + 1, n)), -1)  # b = c*1 + direction * cum @ d
    design = np.hstack([basis.sum(axis=1, keepdims=True), direction * basis @ cum])
    if transform is not None:
        design = transform(design)
    lower = np.r_[-np.inf, np.zeros(n)]
    upper = np.full(n + 1, np.inf)
    res = lsq_linear(design, s, bounds=(lower, upper), lsmr_tol='auto', max_iter=2000)
    b = res.x[0] + direction * cum @ res.x[1:]
    return _bernstein_to_power(b, z0, z1)


@dataclass
class SlowManifold:
    """
    Polynomial slow manifold ``s = g(u) = sum_i S_i u^i`` with a dense inverse.

    Build one with :meth:`fit` (from forced trajectories), :meth:`from_dict` (from YAML) or
    :meth:`from_json` (from the ``model`` ROS parameter). ``coefficients[i]`` is ``S_i`` in
    ``output_unit / input_unit**i``. ``[u_min, u_max]`` is the calibrated input range; the
    inverse is confined to its image.

    Construction validates the model (at most ``MAX_COEFFICIENTS`` coefficients, finite
    numbers, a range on which ``g`` is finite and monotone, ``MIN_N_GRID <= n_grid <=
    MAX_N_GRID``) at a bounded cost (about 0.2 ms at order 31) and then builds the dense
    inverse table of ``n_grid`` points (a few ms at ``MAX_N_GRID``).  With ``build=False`` the
    table is left for :meth:`build_inverse` (for example in a worker thread); :meth:`inverse`
    builds it on first use otherwise.
    """

    coefficients: np.ndarray
    u_min: float
    u_max: float
    input_unit: str = 'V'
    output_unit: str = 'm'
    n_grid: int = DEFAULT_N_GRID
    fit_info: dict = field(default_factory=dict, compare=False, repr=False)
    build: InitVar[bool] = True

    def __post_init__(self, build: bool = True):
        """Validate, check monotonicity and (unless ``build`` is False) build the table."""
        coef = self.coefficients
        if isinstance(coef, (str, bytes)) or not hasattr(coef, '__len__'):
            raise ModelError(f'coefficients must be a list of numbers, got {_describe(coef)}')
        if len(coef) < 2:
            raise ModelError(f'coefficients must hold at least S_0 and S_1, got {len(coef)}')
        if len(coef) > MAX_COEFFICIENTS:
            raise ModelError(f'coefficients hold {len(coef)} values; at most '
                             f'{MAX_COEFFICIENTS} (order {MAX_COEFFICIENTS - 1}) are accepted')
        try:
            coef = np.array(coef, dtype=float).ravel()
        except (TypeError, ValueError, OverflowError):
            raise ModelError('coefficients must all be numbers') from None
        if coef.size < 2 or coef.size > MAX_COEFFICIENTS:
            raise ModelError(f'coefficients must be a flat list of 2 to {MAX_COEFFICIENTS} '
                             'numbers')
        if not np.all(np.isfinite(coef)):
            raise ModelError('coefficients contain non-finite values')
        u_min = _finite_number('u_min', self.u_min)
        u_max = _finite_number('u_max', self.u_max)
        if not u_max > u_min:
            raise ModelError(f'the calibrated range is empty or reversed: '
                             f'u_min={u_min} >= u_max={u_max}')
        if not math.isfinite(u_max - u_min):
            raise ModelError(f'the calibrated range [{u_min}, {u_max}] is too wide to compute '
                             'with')
        self.n_grid = _check_n_grid(self.n_grid)
        self.input_unit = _check_unit('input_unit', self.input_unit)
        self.output_unit = _check_unit('output_unit', self.output_unit)
        self.coefficients = coef
        self.u_min = u_min
        self.u_max = u_max
        self._scale = _scale_of(u_min, u_max)
        with np.errstate(all='ignore'):
            self._scaled = coef * self._scale ** np.arange(coef.size)
            # |u| <= u_scale on the range, so every Horner partial sum is bounded by this
            bound = float(np.sum(np.abs(self._scaled)))
        if not bound <= MAX_IMAGE:
            raise ModelError(f'g(u) is not finite over the calibrated range (sum |S_i| '
                             f'u_scale^i = {bound:.3g} exceeds {MAX_IMAGE:g})')
        self._check_monotone()
        self._increasing = self.predict(u_max) >= self.predict(u_min)
        self._table = None
        if build:
            self.build_inverse()

    def build_inverse(self, pause_s: float = 0.0) -> None:
        """
        Build the dense inverse table over ``n_grid`` points (nothing if it is built).

        Parameters
        ----------
        pause_s : float, optional
            Sleep this long, in s, between chunks of the build (2048 points each).  The
            numpy steps release the GIL, the conversions to Python lists do not: in a worker
            thread a pause of a few tens of microseconds hands the GIL to a waiting control
            thread at least once per chunk (tens of us) instead of once per switch interval
            (5 ms).  0 (the default) builds in one go.

        """
        if self._table is not None:
            return

        def pause():
            if pause_s > 0.0:
                time.sleep(pause_s)

        with np.errstate(all='ignore'):
            u_grid = np.linspace(self.u_min, self.u_max, self.n_grid)
            pause()
            s_grid = self.predict(u_grid)
            pause()
            if not self._increasing:
                u_grid, s_grid = u_grid[::-1], s_grid[::-1]
            # Numerical flat spots (|g'| ~ 0) must not break the interpolation order.
            s_grid = np.maximum.accumulate(s_grid)
        if not (np.all(np.isfinite(s_grid)) and s_grid[-1] > s_grid[0]):  # excluded above
            raise ModelError('g(u) cannot be inverted over the calibrated range')
        # Python lists for the scalar path (bisect on a list is the fastest, ~1 us); tolist()
        # holds the GIL, some tens of microseconds per chunk of 2048 points
        u_list, s_list = [], []
        for start in range(0, self.n_grid, _TABLE_CHUNK):
            u_list.extend(u_grid[start:start + _TABLE_CHUNK].tolist())
            s_list.extend(s_grid[start:start + _TABLE_CHUNK].tolist())
            pause()
        # one assignment: a reader sees no table or the whole table
        self._table = (u_grid, s_grid, u_list, s_list)

    # ------------------------------------------------------------------ evaluation
    @property
    def order(self) -> int:
        """Polynomial order ``n`` (highest power of ``u``)."""
        return self.coefficients.size - 1

    @property
    def increasing(self) -> bool:
        """Tell whether ``g`` increases with ``u`` over the calibrated range."""
        return bool(self._increasing)

    @property
    def inverse_built(self) -> bool:
        """Tell whether the dense inverse table is built."""
        return self._table is not None

    def _tables(self):
        if self._table is None:
            self.build_inverse()
        return self._table

    @property
    def s_min(self) -> float:
        """Lower end of the calibrated image in ``output_unit``."""
        return self._tables()[3][0]

    @property
    def s_max(self) -> float:
        """Upper end of the calibrated image in ``output_unit``."""
        return self._tables()[3][-1]

    def predict(self, u):
        """Evaluate ``s = g(u)`` (vectorised; a scalar in gives a float out). No clipping."""
        z = np.asarray(u, dtype=float) / self._scale
        out = np.polynomial.polynomial.polyval(z, self._scaled)
        return float(out) if np.ndim(out) == 0 else out

    def derivative(self, u):
        """Evaluate ``dg/du`` in ``output_unit / input_unit`` (vectorised)."""
        z = np.asarray(u, dtype=float) / self._scale
        d = np.polynomial.polynomial.polyder(self._scaled) / self._scale
        out = np.polynomial.polynomial.polyval(z, d)
        return float(out) if np.ndim(out) == 0 else out

    def inverse(self, s):
        """
        Return ``u = g^{-1}(s)``, with ``s`` clipped to the calibrated image ``[s_min, s_max]``.

        A Python float takes a pure-Python path (bisection on the dense table plus linear
        interpolation, about a microsecond); arrays take ``numpy.interp``.
        """
        if isinstance(s, (float, int)):
            return self._inverse_scalar(float(s))
        arr = np.asarray(s, dtype=float)
        if arr.ndim == 0:
            return self._inverse_scalar(float(arr))
        u_grid, s_grid, _, s_list = self._tables()
        u = np.interp(np.clip(arr, s_list[0], s_list[-1]), s_grid, u_grid)
        return np.clip(u, self.u_min, self.u_max)

    def _inverse_scalar(self, s: float) -> float:
        table = self._table
        if table is None:
            table = self._tables()
        ul, sl = table[2], table[3]
        if not s > sl[0]:  # also catches NaN: a NaN target maps to the range end, never NaN
            return ul[0]
        if s >= sl[-1]:
            return ul[-1]
        i = bisect.bisect_right(sl, s)
        s0, s1 = sl[i - 1], sl[i]
        u0, u1 = ul[i - 1], ul[i]
        if not s1 > s0:
            return u0
        # the fraction first: (u1 - u0) * (s - s0) can overflow on a huge calibrated range;
        # rounding can put the sum an ulp beyond the segment (beyond u_max at the last one)
        u = u0 + (u1 - u0) * ((s - s0) / (s1 - s0))
        lo, hi = (u0, u1) if u0 <= u1 else (u1, u0)
        return lo if u < lo else hi if u > hi else u

    def _check_monotone(self):
        """
        Refuse a ``g`` that folds back over the calibrated range.

        The fold is measured on ``g`` itself: the largest drop below the running extreme (in
        the direction ``g`` moves) must stay under ``MONOTONE_TOLERANCE`` of the image span.
        Smaller wiggles, such as a fitted slope of 1e-12 of the wrong sign where the true
        ``dg/du`` vanishes, leave the inverse unique to that precision and are accepted.
        The span and the direction are those of the *excited* inputs when :meth:`fit` knows
        them (``fit_info['excited_range']``): a polynomial's growth where no data were (a
        range declared wider than the excitation) must not make a fold inside the data look
        small.
        """
        u = np.linspace(self.u_min, self.u_max, _MONOTONE_GRID)
        g = self.predict(u)
        ref = g
        excited = self.fit_info.get('excited_range') if isinstance(self.fit_info, dict) else None
        if excited is not None and excited[1] > excited[0]:
            ref = self.predict(np.linspace(excited[0], excited[1], _MONOTONE_GRID))
        span = float(np.max(ref) - np.min(ref))
        if span == 0.0:
            raise ModelError('g(u) is constant over the calibrated range; it cannot be inverted')
        h = g if ref[-1] >= ref[0] else -g
        fold = np.maximum.accumulate(h) - h
        if np.max(fold) > MONOTONE_TOLERANCE * span:
            bad = u[fold > MONOTONE_TOLERANCE * span]
            raise NonMonotoneError(
                f'the fitted slow manifold is not monotone on [{self.u_min:.6g}, '
                f'{self.u_max:.6g}] {self.input_unit}: g folds back by '
                f'{100 * np.max(fold) / span:.2g} % of its range on [{bad.min():.6g}, '
                f'{bad.max():.6g}] {self.input_unit}, so it has no inverse. '
                'Fit with monotone=True, choose a lower order, or widen the excitation.')

    # ------------------------------------------------------------------ fitting
    @classmethod
    def fit(cls, trajectories: Sequence, order: Optional[int] = None,
            max_order: int = DEFAULT_MAX_ORDER, ridge: float = 0.0, monotone: bool = False,
            input_unit: str = 'V', output_unit: str = 'm',
            u_range: Optional[tuple[float, float]] = None,
            n_grid: int = DEFAULT_N_GRID, n_folds_single: int = 5) -> 'SlowManifold':
        """
        Fit ``g`` to forced-response samples.

        Parameters
        ----------
        trajectories : sequence
            Each item is a ``(u, s)`` pair of equal-length arrays or an object with ``.u`` and
            ``.y`` (such as :class:`hasel_ssm_ros.plant.base.Trajectory`).
        order : int, optional
            Fixed polynomial order. If omitted, the order ``1..max_order`` with the lowest
            leave-one-trajectory-out NMTE is taken (with one trajectory, ``n_folds_single``
            contiguous blocks stand in for trajectories); the smallest order within 0.5 % of the
            best wins.
        max_order : int
            Highest order tried by the cross-validation (the paper uses up to 7).
        ridge : float
            Ridge penalty on the non-constant coefficients of the polynomial in ``u / u_scale``
            (``u_scale = max(|u_min|, |u_max|)``); 0 disables it.
        monotone : bool
            If True, fit under a monotonicity constraint (monotone Bernstein coefficients on the
            calibrated range) instead of refusing a non-monotone least-squares fit.
        input_unit, output_unit : str
            Units of ``u`` and ``s`` (for example 'V' and 'rad'), carried with the model.
        u_range : (float, float), optional
            Calibrated range; defaults to the range of the training inputs.
        n_grid : int
            Points of the dense inverse table over the calibrated range.
        n_folds_single : int
            Contiguous folds used for the cross-validation when only one trajectory is given.

        Raises
        ------
        ModelError
            Too few samples, too little input range, bad arrays.
        NonMonotoneError
            The least-squares fit is not monotone over the range and ``monotone`` is False.

        """
        u, s, groups = _stack(trajectories)
        if not (isinstance(max_order, int) and max_order >= 1):
            raise ModelError(f'max_order must be an integer >= 1, got {max_order!r}')
        if order is not None and not (isinstance(order, int) and order >= 1):
            raise ModelError(f'order must be an integer >= 1, got {order!r}')
        if not (math.isfinite(ridge) and ridge >= 0):
            raise ModelError(f'ridge must be finite and >= 0, got {ridge}')
        if u_range is None:
            u_min, u_max = float(u.min()), float(u.max())
        else:
            u_min, u_max = (float(v) for v in u_range)
        if not u_max > u_min:
            raise ModelError(f'the input range of the data is empty ([{u_min}, {u_max}] '
                             f'{input_unit}): excite the plant over a range of inputs')
        wanted = order if order is not None else max_order
        distinct = np.unique(np.round(u / (u_max - u_min), 6)).size
        if distinct <= wanted or u.size < 2 * (wanted + 1):
            raise ModelError(f'too few distinct input samples ({distinct} levels, {u.size} '
                             f'samples) for a polynomial of order {wanted}')
        scale = _scale_of(u_min, u_max)
        z, z0, z1 = u / scale, u_min / scale, u_max / scale
        direction = 1.0 if np.polyfit(z, s, 1)[0] >= 0 else -1.0

        def solve(mask, n):
            if monotone:
                return _monotone_fit(z[mask], s[mask], n, z0, z1, direction)
            return _lstsq_poly(z[mask], s[mask], n, ridge)

        cv = {}
        if order is None:
            folds = np.unique(groups)
            if folds.size < 2:
                edges = np.linspace(0, u.size, n_folds_single + 1).astype(int)
                groups = np.searchsorted(edges, np.arange(u.size), side='right') - 1
                folds = np.unique(groups)
            for n in range(1, max_order + 1):
                errs = []
                for f in folds:
                    train, test = groups != f, groups == f
                    coef = solve(train, n)
                    pred = np.polynomial.polynomial.polyval(z[test], coef)
                    ref = np.max(np.abs(s[test]))
                    errs.append(np.mean(np.abs(pred - s[test])) / (ref if ref > 0 else 1.0))
                cv[n] = float(np.mean(errs))
            best = min(cv.values())
            order = min(n for n, e in cv.items() if e <= 1.005 * best)
        scaled = solve(np.ones(u.size, dtype=bool), order)
        coef = scaled / scale ** np.arange(order + 1)
        resid = s - np.polynomial.polynomial.polyval(z, scaled)
        excited = (max(float(u.min()), u_min), min(float(u.max()), u_max))
        info = {'cv_nmte_by_order': cv, 'order': order, 'ridge': ridge, 'monotone': monotone,
                'excited_range': excited,
                'train_rms': float(np.sqrt(np.mean(resid ** 2))), 'n_samples': int(u.size),
                'n_trajectories': int(np.unique(groups).size)}
        return cls(coef, u_min, u_max, input_unit=input_unit, output_unit=output_unit,
                   n_grid=n_grid, fit_info=info)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict:
        """Return a flat dict of plain types (ROS parameters, YAML); ``from_dict`` inverts it."""
        return {
            'model_type': MODEL_TYPE,
            'coefficients': [float(c) for c in self.coefficients],
            'u_min': self.u_min,
            'u_max': self.u_max,
            'input_unit': self.input_unit,
            'output_unit': self.output_unit,
            'n_grid': int(self.n_grid),
        }

    def to_json(self) -> str:
        """Return the model as one JSON object (the ``model`` ROS parameter); see from_json."""
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, d, build: bool = True) -> 'SlowManifold':
        """
        Build a model from :meth:`to_dict` output, refusing anything malformed.

        Any value (every JSON value, every YAML document) either gives a model or raises
        :class:`ModelError`; nothing else escapes.

        Parameters
        ----------
        d : dict
            ``model_type`` (optional), ``coefficients`` (2 to ``MAX_COEFFICIENTS`` finite
            numbers), ``u_min`` < ``u_max`` (finite, in ``input_unit``), ``input_unit`` and
            ``output_unit`` (optional strings), ``n_grid`` (optional integer in
            ``[MIN_N_GRID, MAX_N_GRID]``).
        build : bool, optional
            Build the dense inverse table now (see the class docstring).

        Raises
        ------
        ModelError
            Missing or unknown keys, wrong types, non-finite or out-of-range values, too many
            coefficients, an empty or reversed range, or a map that is not monotone on the
            range (NonMonotoneError).

        """
        if not isinstance(d, dict):
            raise ModelError(f'a slow-manifold model must be a dict, got {type(d).__name__}')
        missing = [k for k in _KEYS_REQUIRED if k not in d]
        if missing:
            raise ModelError(f'model is missing {missing}')
        unknown = [k for k in d if k not in _KEYS]
        if unknown:
            raise ModelError(f'model has unknown keys {_describe(unknown)}')
        if d.get('model_type', MODEL_TYPE) != MODEL_TYPE:
            raise ModelError(f"model_type must be '{MODEL_TYPE}', got "
                             f"{_describe(d['model_type'])}")
        coef = d['coefficients']
        if not isinstance(coef, (list, tuple)):
            raise ModelError(f'coefficients must be a list of numbers, got {_describe(coef)}')
        if not 2 <= len(coef) <= MAX_COEFFICIENTS:
            raise ModelError(f'coefficients must hold at least S_0 and S_1 and at most '
                             f'{MAX_COEFFICIENTS} values, got {len(coef)}')
        try:
            coef = [_finite_number(f'coefficients[{i}]', c) for i, c in enumerate(coef)]
        except ModelError as exc:
            raise ModelError(f'coefficients must all be finite numbers: {exc}') from None
        u_min = _finite_number('u_min', d['u_min'])
        u_max = _finite_number('u_max', d['u_max'])
        input_unit = _check_unit('input_unit', d.get('input_unit', 'V'))
        output_unit = _check_unit('output_unit', d.get('output_unit', 'm'))
        n_grid = _check_n_grid(d.get('n_grid', DEFAULT_N_GRID))
        return cls(np.array(coef, dtype=float), u_min, u_max, input_unit=input_unit,
                   output_unit=output_unit, n_grid=n_grid, build=build)

    @classmethod
    def from_json(cls, text: str, build: bool = True) -> 'SlowManifold':
        """
        Build a model from :meth:`to_json` text, refusing anything malformed.

        The text is bounded BEFORE it is parsed: at most ``MAX_JSON_CHARS`` characters (O(1)
        check), at most ``MAX_JSON_CONTAINERS`` brackets ``[`` / ``{`` (so no nesting can
        exhaust the parser's recursion) and ``MAX_JSON_COMMAS`` commas (so the parse is a
        few tens of microseconds).  Integers of more than 30 digits are not converted (no
        ``int`` digit limit, no float overflow): they are refused naming their key.  Then
        :meth:`from_dict`.  Every string either gives a model or raises :class:`ModelError`.

        Parameters
        ----------
        text : str
            One JSON object (see :meth:`from_dict`).
        build : bool, optional
            Build the dense inverse table now (see the class docstring).

        Raises
        ------
        ModelError
            One line naming what is wrong.

        """
        return cls.from_dict(parse_model_json(text), build=build)


class AroundSlowManifold:
    """
    What a model built around a :class:`SlowManifold` (its ``slow_manifold``) answers as the SM.

    The units, ``g``'s coefficients and order, and its dense inverse table are the SM's; a
    subclass adds its own input range, ``predict`` and ``inverse``.
    """

    @property
    def input_unit(self) -> str:
        """Return the unit of ``u`` (V)."""
        return self.slow_manifold.input_unit

    @property
    def output_unit(self) -> str:
        """Return the unit of ``s`` (rad or m)."""
        return self.slow_manifold.output_unit

    @property
    def coefficients(self) -> np.ndarray:
        """Return the coefficients ``S_i`` of ``g`` (see :class:`SlowManifold`)."""
        return self.slow_manifold.coefficients

    @property
    def order(self) -> int:
        """Return the polynomial order of ``g``."""
        return self.slow_manifold.order

    @property
    def n_grid(self) -> int:
        """Return the points of the SM's dense inverse table."""
        return self.slow_manifold.n_grid

    @property
    def inverse_built(self) -> bool:
        """Tell whether the SM's dense inverse table is built."""
        return self.slow_manifold.inverse_built

    def build_inverse(self, pause_s: float = 0.0) -> None:
        """Build the SM's dense inverse table (see :meth:`SlowManifold.build_inverse`)."""
        self.slow_manifold.build_inverse(pause_s)


def parse_model_json(text: str):
    """
    Parse a model JSON under the bounds of :meth:`SlowManifold.from_json` (any model type).

    Parameters
    ----------
    text : str
        One JSON object.

    Returns
    -------
    object
        The parsed value (a dict for a well-formed model; the caller checks its keys).

    Raises
    ------
    ModelError
        The text is not a string, too long, too nested, has too many commas or is not JSON.

    """
    if not isinstance(text, str):
        raise ModelError(f'a model JSON must be a string, got {type(text).__name__}')
    if len(text) > MAX_JSON_CHARS:
        raise ModelError(f'model JSON is {len(text)} characters long; at most '
                         f'{MAX_JSON_CHARS} are accepted (a model of {MAX_COEFFICIENTS} '
                         'coefficients needs about 1300)')
    containers = text.count('[') + text.count('{')
    if containers > MAX_JSON_CONTAINERS:
        raise ModelError(f"model JSON has {containers} '[' or '{{' (at most "
                         f'{MAX_JSON_CONTAINERS}): a model is one flat object with flat '
                         'lists of numbers')
    commas = text.count(',')
    if commas > MAX_JSON_COMMAS:
        raise ModelError(f"model JSON has {commas} ',' (at most {MAX_JSON_COMMAS}): a model "
                         f'has at most {MAX_COEFFICIENTS} coefficients, 8 plays and 13 keys')
    try:
        data = json.loads(text, parse_int=_parse_int)
    except json.JSONDecodeError as exc:
        raise ModelError(f'model is not valid JSON ({exc.msg} at char {exc.pos})') from None
    except (ValueError, RecursionError) as exc:   # not reachable within the bounds above
        raise ModelError(f'model is not valid JSON ({_describe(str(exc))})') from None
    return data
