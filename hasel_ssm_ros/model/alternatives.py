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
Alternative regressors for the slow manifold ``s = g(u)`` (numpy/scipy only).

Paper, Supplementary "Slow Manifold modeling of antagonistic musculoskeletal joint": besides
the polynomial SM (:mod:`hasel_ssm_ros.model.slow_manifold`) the authors compared

* ``rbf``: a radial basis function approximation with ``M = 15`` centres uniformly
  distributed over ``[u_min, u_max]`` and ``sigma = (u_max - u_min) / M``
  (:class:`RbfRegressor`);
* ``mlp``: a feedforward network with one hidden layer of 10 tanh neurons
  (:class:`MlpRegressor`);
* ``rbf_net``: an RBF neural network, a Gaussian first layer with trained centres and widths
  and a linear output layer (:class:`RbfNetworkRegressor`).

The paper calls ``sigma`` a variance but gives it as a length (input units); here it is the
width (standard deviation) of the Gaussian, ``phi_j(u) = exp(-(u - c_j)^2 / (2 sigma^2))``.

All three take the training data exactly as :meth:`SlowManifold.fit` does: a sequence of
``(u, s)`` pairs or Trajectory-like objects with ``.u`` and ``.y``. ``u`` is in the input unit
and ``s`` in the output unit; the models do not carry unit strings. None of them is
guaranteed monotone, and none offers an inverse: they are for comparing forward predictions.
The RBF weights are a linear least-squares fit to all samples. The two networks are trained
by Levenberg-Marquardt (``scipy.optimize.least_squares``) on at most ``max_points`` points:
with more samples, the samples are averaged in equal-width input bins, each bin weighted by
its sample count, so every sample still counts and a fit of 30 000 samples takes a second or
two (the worst case is bounded by ``max_nfev``). The networks' random starts come from a seeded
generator, so the same seed and data give the same model to rounding: scipy's MINPACK
Levenberg-Marquardt is not bit-reproducible across memory layouts (identical residuals and
Jacobians have given steps that differ in the last bits), which moves the trained weights by
about 1e-9 relative from one run to the next.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

from hasel_ssm_ros.model.slow_manifold import _stack, ModelError
import numpy as np
from scipy.optimize import least_squares

#: Default largest number of (binned) points the networks are trained on.
MAX_FIT_POINTS = 4000
#: Default penalty of the networks (weight decay, in standardised units).
DEFAULT_REGULARIZATION = 1e-6
#: ``ftol`` and ``xtol`` of the networks' Levenberg-Marquardt runs.
LSQ_TOL = 1e-6


def _check_int(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ModelError(f'{name} must be an integer >= {minimum}, got {value!r}')
    return int(value)


def _check_nonnegative(name, value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ModelError(f'{name} must be a number, got {value!r}') from None
    if not (math.isfinite(value) and value >= 0):
        raise ModelError(f'{name} must be finite and >= 0, got {value}')
    return value


def _check_seed(seed):
    if seed is not None:
        _check_int('seed', seed, 0)
    return seed


def _gaussians(z, centres, widths):
    """Gaussian design matrix ``exp(-(z_i - c_j)^2 / (2 w_j^2))``, shape (N, M)."""
    d = z[:, None] - centres[None, :]
    return np.exp(-0.5 * (d / widths[None, :]) ** 2)


class _Regressor:
    """Shared input handling: range, sample checks, scaling, scalar/array prediction."""

    name = ''

    def __init__(self):
        self.u_min: Optional[float] = None
        self.u_max: Optional[float] = None
        self.fit_info: dict = {}

    # subclasses: n_parameters, _min_levels, _fit_scaled(z, s, rng), _eval_scaled(z)
    @property
    def n_parameters(self) -> int:  # pragma: no cover - overridden
        raise NotImplementedError

    @property
    def _min_levels(self) -> int:  # pragma: no cover - overridden
        raise NotImplementedError

    @property
    def is_fitted(self) -> bool:
        """Tell whether :meth:`fit` has been run successfully."""
        return self.u_min is not None

    def _z(self, u):
        """Map the input unit to ``[-1, 1]`` over the calibrated range."""
        mid = 0.5 * (self.u_min + self.u_max)
        half = 0.5 * (self.u_max - self.u_min)
        return (u - mid) / half

    def fit(self, trajectories: Sequence,
            u_range: Optional[tuple[float, float]] = None) -> '_Regressor':
        """
        Fit the regressor to forced-response samples.

        Parameters
        ----------
        trajectories : sequence
            Each item is a ``(u, s)`` pair of equal-length arrays (input unit, output unit)
            or an object with ``.u`` and ``.y`` (such as
            :class:`hasel_ssm_ros.plant.base.Trajectory`).
        u_range : (float, float), optional
            Calibrated input range ``(u_min, u_max)`` in the input unit; it places the RBF
            centres and scales the input. Defaults to the range of the training inputs.

        Returns
        -------
        self
            The fitted regressor.

        Raises
        ------
        ModelError
            Bad arrays (see :meth:`SlowManifold.fit`), an empty, reversed or non-finite input
            range, or fewer samples or distinct input levels than the model needs. A failed
            fit leaves the regressor as it was.

        """
        u, s, groups = _stack(trajectories)
        if u_range is None:
            u_min, u_max = float(u.min()), float(u.max())
        else:
            try:
                u_min, u_max = (float(v) for v in u_range)
            except (TypeError, ValueError):
                raise ModelError(f'u_range must be a pair of numbers, got {u_range!r}') from None
        if not (math.isfinite(u_min) and math.isfinite(u_max)):
            raise ModelError(f'the input range must be finite, got [{u_min}, {u_max}]')
        if not u_max > u_min:
            raise ModelError(f'the input range is empty or reversed ([{u_min}, {u_max}] input '
                             'units): excite the plant over a range of inputs')
        distinct = np.unique(np.round((u - u_min) / (u_max - u_min), 6)).size
        if u.size < self.n_parameters or distinct < self._min_levels:
            raise ModelError(f'too few samples for the {self.name} model: {u.size} samples at '
                             f'{distinct} distinct input levels, it needs at least '
                             f'{self.n_parameters} samples and {self._min_levels} levels')
        previous = dict(self.__dict__)
        self.u_min, self.u_max = u_min, u_max
        rng = np.random.default_rng(getattr(self, 'seed', None))
        try:
            info = self._fit_scaled(self._z(u), s, rng)
        except BaseException:
            self.__dict__.clear()
            self.__dict__.update(previous)
            raise
        resid = s - self._eval_scaled(self._z(u))
        self.fit_info = {'train_rms': float(np.sqrt(np.mean(resid ** 2))),
                         'n_samples': int(u.size),
                         'n_trajectories': int(np.unique(groups).size), **info}
        return self

    def predict(self, u):
        """
        Evaluate ``s = g(u)`` (vectorised; a scalar in gives a float out).

        Parameters
        ----------
        u : float or array_like
            Input in the input unit. Values outside the calibrated range are extrapolated
            without clipping.

        Returns
        -------
        float or numpy.ndarray
            Prediction in the output unit, with the shape of ``u``.

        Raises
        ------
        ModelError
            If the regressor has not been fitted.

        """
        if not self.is_fitted:
            raise ModelError(f'the {self.name} regressor is not fitted: call fit() first')
        arr = np.asarray(u, dtype=float)
        out = self._eval_scaled(self._z(arr.ravel())).reshape(arr.shape)
        return float(out) if out.ndim == 0 else out

    def _aggregate(self, z, s):
        """
        Reduce the samples to at most ``max_points`` weighted points for a nonlinear fit.

        With more samples than that, ``z`` is cut into ``max_points`` equal-width bins and each
        non-empty bin becomes one point at the mean ``(z, s)`` of its samples, weighted by its
        share of the samples. ``sum_b w_b (g(z_b) - s_b)^2`` then differs from the mean
        squared error over all samples by the mean within-bin variance of ``s`` (which does
        not depend on ``g``) and by terms of the order of ``(g' * bin width)^2``.
        """
        n = z.size
        if n <= self.max_points:
            return z, s, np.full(n, 1.0 / n)
        lo, hi = float(z.min()), float(z.max())
        idx = np.minimum(((z - lo) / (hi - lo) * self.max_points).astype(int),
                         self.max_points - 1)
        counts = np.bincount(idx, minlength=self.max_points).astype(float)
        keep = counts > 0
        zb = np.bincount(idx, weights=z, minlength=self.max_points)[keep] / counts[keep]
        sb = np.bincount(idx, weights=s, minlength=self.max_points)[keep] / counts[keep]
        return zb, sb, counts[keep] / n


class RbfRegressor(_Regressor):
    """
    Radial basis function approximation with fixed, uniformly spaced Gaussian centres.

    ``g(u) = a_0 + sum_j a_j exp(-(u - c_j)^2 / (2 sigma^2))`` with ``n_centres`` centres
    ``c_j`` spaced uniformly over ``[u_min, u_max]`` (both ends included) and the width
    ``sigma = (u_max - u_min) / n_centres`` in the input unit (the paper's "variance" taken as
    the Gaussian's standard deviation). The weights solve the linear least-squares problem
    ``min mean((g(u_i) - s_i)^2) + ridge * sum_{j>=1} a_j^2`` on all samples, computed with
    the input scaled to ``[-1, 1]``; the penalty is invariant to the output unit and to the
    number of samples.

    Parameters
    ----------
    n_centres : int
        Number ``M`` of Gaussian centres (the paper uses 15); at least 2.
    ridge : float
        Ridge penalty on the Gaussian weights (not on the constant), finite and >= 0.

    Attributes
    ----------
    centres : numpy.ndarray
        Centres ``c_j`` in the input unit (after :meth:`fit`).
    sigma : float
        Gaussian width in the input unit (after :meth:`fit`).
    weights : numpy.ndarray
        ``[a_0, a_1, ..., a_M]`` in the output unit (after :meth:`fit`).

    """

    name = 'rbf'

    def __init__(self, n_centres: int = 15, ridge: float = 1e-9):
        super().__init__()
        self.n_centres = _check_int('n_centres', n_centres, 2)
        self.ridge = _check_nonnegative('ridge', ridge)
        self.weights: Optional[np.ndarray] = None

    @property
    def n_parameters(self) -> int:
        """Return the number of fitted coefficients: one weight per centre plus the constant."""
        return self.n_centres + 1

    @property
    def _min_levels(self) -> int:
        return self.n_centres + 1

    @property
    def centres(self) -> np.ndarray:
        """Return the centres ``c_j`` in the input unit."""
        half = 0.5 * (self.u_max - self.u_min)
        return 0.5 * (self.u_min + self.u_max) + half * self._zc

    @property
    def sigma(self) -> float:
        """Return the Gaussian width in the input unit, ``(u_max - u_min) / n_centres``."""
        return (self.u_max - self.u_min) / self.n_centres

    def _design(self, z):
        phi = _gaussians(z, self._zc, np.full(self.n_centres, self._zw))
        return np.hstack([np.ones((z.size, 1)), phi])

    def _fit_scaled(self, z, s, rng):
        self._zc = np.linspace(-1.0, 1.0, self.n_centres)
        self._zw = 2.0 / self.n_centres
        phi = self._design(z)
        if self.ridge > 0:
            reg = math.sqrt(self.ridge * z.size) * np.eye(self.n_centres + 1)[1:]
            phi = np.vstack([phi, reg])
            s = np.concatenate([s, np.zeros(self.n_centres)])
        self.weights, *_ = np.linalg.lstsq(phi, s, rcond=None)
        return {'ridge': self.ridge}

    def _eval_scaled(self, z):
        return self._design(z) @ self.weights


class _Network(_Regressor):
    """
    Shared training of the two networks: weighted points, penalty rows, restarts.

    The parameters are three blocks of one value per neuron, the output weights third, and
    the output bias; the penalty acts on the two blocks ``_PENALISED`` names, in that order.
    """

    _PENALISED = (0, 2)

    def __init__(self, n_neurons, seed, n_restarts, max_nfev, max_points, regularization):
        super().__init__()
        self._n = n_neurons
        self.seed = _check_seed(seed)
        self.n_restarts = _check_int('n_restarts', n_restarts, 1)
        self.max_nfev = _check_int('max_nfev', max_nfev, 1)
        self.max_points = _check_int('max_points', max_points, 2)
        self.regularization = _check_nonnegative('regularization', regularization)
        self.params: Optional[np.ndarray] = None

    def _train(self, z, s, rng):
        """Standardise, aggregate and run Levenberg-Marquardt from each start; keep the best."""
        self._ym, self._ys = float(np.mean(s)), float(np.std(s))
        if self._ys == 0.0:
            self._ys = 1.0
        zb, sb, wb = self._aggregate(z, s)
        if zb.size < self._min_levels:
            raise ModelError(f'too few distinct input levels for the {self.name} model: '
                             f'{zb.size} after binning, it needs {self._min_levels}')
        x = self._features(zb)
        y = (sb - self._ym) / self._ys
        sw = np.sqrt(wb)
        sr = math.sqrt(self.regularization)
        best, starts = None, []
        for k in range(self.n_restarts):
            p0 = self._start(x, k, rng)
            # output layer: weighted linear least squares for the drawn hidden layer
            design = self._hidden(p0, x)[0]
            out, *_ = np.linalg.lstsq(design * sw[:, None], y * sw, rcond=None)
            p0 = self._with_output(p0, out)

            def resid(p):
                return np.concatenate([sw * (self._hidden(p, x)[0] @ self._output(p) - y),
                                       sr * self._penalised(p)])

            def jac(p):
                return np.vstack([sw[:, None] * self._jacobian(p, x),
                                  sr * self._penalty_jacobian(p)])

            res = least_squares(resid, p0, jac=jac, method='lm', ftol=LSQ_TOL, xtol=LSQ_TOL,
                                max_nfev=self.max_nfev)
            starts.append(float(2.0 * res.cost))
            if np.all(np.isfinite(res.x)) and (best is None or res.cost < best.cost):
                best = res
        if best is None:
            raise ModelError(f'the {self.name} training diverged to non-finite weights')
        self.params = best.x
        return {'n_points': int(zb.size), 'nfev': int(best.nfev), 'status': int(best.status),
                'objective': float(2.0 * best.cost), 'objective_per_start': starts,
                'regularization': self.regularization}

    def _fit_scaled(self, z, s, rng):
        return self._train(z, s, rng)

    def _eval_scaled(self, z):
        x = self._features(z)
        return self._ym + self._ys * (self._hidden(self.params, x)[0] @ self._output(self.params))

    @property
    def n_parameters(self) -> int:
        """Return the number of trained values: three per neuron and the output bias."""
        return 3 * self._n + 1

    @property
    def _min_levels(self) -> int:
        return self._n + 1

    def _output(self, p):
        return p[2 * self._n:]

    def _with_output(self, p, out):
        return np.concatenate([p[:2 * self._n], out])

    def _penalty_jacobian(self, p):
        n = self._n
        rows = np.zeros((2 * n, p.size))
        for i, block in enumerate(self._PENALISED):
            rows[i * n + np.arange(n), block * n + np.arange(n)] = 1.0
        return rows


class MlpRegressor(_Network):
    """
    Feedforward network with one hidden layer of tanh neurons and a linear output.

    ``s~ = w2 . tanh(W1 u~ + b1) + b2``, where ``u~`` and ``s~`` are the input and output
    standardised with the mean and standard deviation of the training samples. The weights
    minimise ``mean((s~_pred - s~)^2) + regularization * (|W1|^2 + |w2|^2)`` by
    Levenberg-Marquardt (``scipy.optimize.least_squares(method='lm')``, analytic Jacobian,
    ``ftol = xtol = LSQ_TOL``). With more than ``max_points`` samples, the samples are first
    averaged in ``max_points`` equal-width input bins (each bin weighted by its sample count),
    which keeps the objective of all samples at a fraction of the cost.

    Each of the ``n_restarts`` starts draws ``|W1|`` uniformly in ``[0.5, 3]`` with random
    sign and places the tanh kinks ``-b1 / W1`` uniformly over the data, then solves the
    output layer by linear least squares; the start with the lowest final objective wins.

    Parameters
    ----------
    n_hidden : int
        Hidden neurons (the paper uses 10); at least 1.
    seed : int or None
        Seed of the initialisations; the same seed and data give the same model. None draws
        fresh entropy (not reproducible).
    n_restarts : int
        Number of random starts; at least 1.
    max_nfev : int
        Largest number of residual evaluations per start.
    max_points : int
        Largest number of (binned) points the network is trained on.
    regularization : float
        Weight decay on the input and output weights (not the biases), in standardised units;
        finite and >= 0. The default only keeps the weights from running away.

    Attributes
    ----------
    params : numpy.ndarray
        ``[W1, b1, w2, b2]`` in standardised units (after :meth:`fit`).

    """

    name = 'mlp'

    def __init__(self, n_hidden: int = 10, seed: Optional[int] = 0, n_restarts: int = 3,
                 max_nfev: int = 2000, max_points: int = MAX_FIT_POINTS,
                 regularization: float = DEFAULT_REGULARIZATION):
        self.n_hidden = _check_int('n_hidden', n_hidden, 1)
        super().__init__(self.n_hidden, seed, n_restarts, max_nfev, max_points, regularization)

    def _fit_scaled(self, z, s, rng):
        self._xm, self._xs = float(np.mean(z)), float(np.std(z))
        return self._train(z, s, rng)

    def _features(self, z):
        return (z - self._xm) / self._xs

    def _start(self, x, k, rng):
        h = self.n_hidden
        w1 = rng.uniform(0.5, 3.0, h) * rng.choice([-1.0, 1.0], h)
        b1 = -w1 * rng.uniform(x.min(), x.max(), h)
        return np.concatenate([w1, b1, np.zeros(h + 1)])

    def _hidden(self, p, x):
        """Return the design ``[tanh(W1 x + b1), 1]`` and the activations."""
        h = self.n_hidden
        act = np.tanh(x[:, None] * p[None, :h] + p[None, h:2 * h])
        return np.hstack([act, np.ones((x.size, 1))]), act

    def _jacobian(self, p, x):
        h = self.n_hidden
        design, act = self._hidden(p, x)
        dact = (1.0 - act ** 2) * p[None, 2 * h:3 * h]
        return np.hstack([dact * x[:, None], dact, design])

    def _penalised(self, p):
        h = self.n_hidden
        return np.concatenate([p[:h], p[2 * h:3 * h]])


class RbfNetworkRegressor(_Network):
    """
    RBF neural network: Gaussian layer with trained centres and widths, linear output layer.

    ``s~ = b + sum_j w_j exp(-(u~ - c_j)^2 / (2 exp(2 l_j)))`` with the input ``u~`` scaled
    to ``[-1, 1]`` over the calibrated range and the output ``s~`` standardised. Centres
    ``c_j``, log-widths ``l_j``, weights ``w_j`` and bias ``b`` are trained jointly to minimise
    ``mean((s~_pred - s~)^2) + regularization * (|w|^2 + |l - l_0|^2)`` by
    Levenberg-Marquardt (``scipy.optimize.least_squares(method='lm')``, analytic Jacobian,
    ``ftol = xtol = LSQ_TOL``); the penalty keeps a width from collapsing onto one sample or
    growing without bound. Samples beyond ``max_points`` are averaged in equal-width input
    bins as in :class:`MlpRegressor`.

    The first start is the fixed RBF model of :class:`RbfRegressor`: centres uniform over the
    range, width ``l_0`` equal to ``(u_max - u_min) / n_centres``, least-squares output
    weights. Further starts (``n_restarts > 1``) shift each centre by up to half a spacing
    and scale each width by up to ``e^(+-0.5)``, drawn from ``seed``; the start with the
    lowest final objective wins. With one start the fit does not depend on the seed.

    Parameters
    ----------
    n_centres : int
        Number of Gaussian neurons; at least 2.
    seed : int or None
        Seed of the perturbed extra starts; the same seed and data give the same model.
    max_nfev : int
        Largest number of residual evaluations per start.
    n_restarts : int
        Number of starts; at least 1.
    max_points : int
        Largest number of (binned) points the network is trained on.
    regularization : float
        Penalty on the output weights and on the log-width deviations, in standardised units;
        finite and >= 0.

    Attributes
    ----------
    params : numpy.ndarray
        ``[c, l, w, b]`` with ``c`` and ``exp(l)`` in the scaled input and ``w``, ``b`` in the
        standardised output (after :meth:`fit`); see :attr:`centres` and :attr:`widths`.

    """

    name = 'rbf_net'
    _PENALISED = (2, 1)

    def __init__(self, n_centres: int = 15, seed: Optional[int] = 0, max_nfev: int = 2000,
                 n_restarts: int = 1, max_points: int = MAX_FIT_POINTS,
                 regularization: float = DEFAULT_REGULARIZATION):
        self.n_centres = _check_int('n_centres', n_centres, 2)
        super().__init__(self.n_centres, seed, n_restarts, max_nfev, max_points, regularization)

    @property
    def centres(self) -> np.ndarray:
        """Return the trained centres in the input unit."""
        half = 0.5 * (self.u_max - self.u_min)
        return 0.5 * (self.u_min + self.u_max) + half * self.params[:self.n_centres]

    @property
    def widths(self) -> np.ndarray:
        """Return the trained Gaussian standard deviations in the input unit."""
        m = self.n_centres
        return 0.5 * (self.u_max - self.u_min) * np.exp(self.params[m:2 * m])

    @property
    def _l0(self) -> float:
        return math.log(2.0 / self.n_centres)

    def _features(self, z):
        return z

    def _start(self, x, k, rng):
        m = self.n_centres
        c0 = np.linspace(-1.0, 1.0, m)
        l0 = np.full(m, self._l0)
        if k > 0:
            c0 = c0 + rng.uniform(-0.5, 0.5, m) * (2.0 / (m - 1))
            l0 = l0 + rng.uniform(-0.5, 0.5, m)
        return np.concatenate([c0, l0, np.zeros(m + 1)])

    def _hidden(self, p, x):
        """Return the design ``[phi_1 .. phi_M, 1]`` and the Gaussians."""
        m = self.n_centres
        phi = _gaussians(x, p[:m], np.exp(p[m:2 * m]))
        return np.hstack([phi, np.ones((x.size, 1))]), phi

    def _jacobian(self, p, x):
        m = self.n_centres
        design, phi = self._hidden(p, x)
        c, lw, w = p[:m], p[m:2 * m], p[2 * m:3 * m]
        d = x[:, None] - c[None, :]
        q = phi * d * np.exp(-2.0 * lw)[None, :] * w[None, :]   # w_j phi_j (x - c_j) / s_j^2
        return np.hstack([q, q * d, design])

    def _penalised(self, p):
        m = self.n_centres
        return np.concatenate([p[2 * m:3 * m], p[m:2 * m] - self._l0])
