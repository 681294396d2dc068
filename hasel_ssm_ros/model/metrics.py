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
Error and slowness measures used throughout the paper.

* NMTE, the normalised mean trajectory error of Cenedese et al. (2022), computed per trajectory
  as SSMLearn's ``computeTrajectoryErrors`` does: the mean over samples of ``||x_j - x̂_j||``
  divided by the largest ``||x_j||`` of the reference trajectory.
* rho, the dimensionless slowness of a forced response ``gamma(t)`` relative to the autonomous
  decay ``s(t)`` (paper, section "Adiabatic spectral submanifold and slow manifold"), here with
  ``gamma``'s time mean removed by default (the paper's mean-kept value stays available), and
  its closed form against the slowest decay rate ``|Re lambda_1|``.
* RMS and maximum absolute error, in the units of their inputs.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


def _as_samples(a, name):
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[0] == 0:
        raise ValueError(f'{name} must be a non-empty array of shape (N,) or (N, dim), '
                         f'got shape {np.shape(a)}')
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name} contains non-finite values')
    return arr


def _pair(x_true, x_pred):
    xt = _as_samples(x_true, 'x_true')
    xp = _as_samples(x_pred, 'x_pred')
    if xt.shape != xp.shape:
        raise ValueError(f'x_true has shape {xt.shape} but x_pred has shape {xp.shape}')
    return xt, xp


def nmte(x_true, x_pred) -> float:
    """
    Normalised mean trajectory error of one trajectory, as a fraction (not percent).

    Parameters
    ----------
    x_true : array_like, shape (N,) or (N, dim)
        Reference samples ``x_j`` (one row per time sample).
    x_pred : array_like, same shape
        Model prediction ``x̂_j``.

    Returns
    -------
    float
        ``mean_j ||x_j - x̂_j|| / max_j ||x_j||``.

    Raises
    ------
    ValueError
        If the shapes differ, a value is not finite, or the reference is identically zero.

    """
    xt, xp = _pair(x_true, x_pred)
    scale = np.max(np.linalg.norm(xt, axis=1))
    if scale == 0.0:
        raise ValueError('NMTE is undefined for a reference trajectory that is identically zero')
    return float(np.mean(np.linalg.norm(xt - xp, axis=1)) / scale)


def nmte_per_trajectory(true_list: Sequence, pred_list: Sequence) -> np.ndarray:
    """NMTE of each trajectory in a list (SSMLearn's ``normedTrajDist``); average it yourself."""
    if len(true_list) != len(pred_list):
        raise ValueError(f'{len(true_list)} reference trajectories but {len(pred_list)} '
                         'predictions')
    return np.array([nmte(a, b) for a, b in zip(true_list, pred_list)])


def rms_error(x_true, x_pred) -> float:
    """Root-mean-square of ``x_true - x_pred`` over all samples (units of the inputs)."""
    xt, xp = _pair(x_true, x_pred)
    return float(np.sqrt(np.mean(np.sum((xt - xp) ** 2, axis=1))))


def max_abs_error(x_true, x_pred) -> float:
    """Largest ``||x_j - x̂_j||`` over the samples (units of the inputs)."""
    xt, xp = _pair(x_true, x_pred)
    return float(np.max(np.linalg.norm(xt - xp, axis=1)))


# numpy >= 2.0 renamed trapz to trapezoid; Jazzy ships numpy 1.26.
_trapezoid = getattr(np, 'trapezoid', None) or np.trapz


def _l2(t, f):
    return float(np.sqrt(_trapezoid(f * f, t)))


def _check_signal(t_s, sig, name):
    t = np.asarray(t_s, dtype=float)
    s = np.asarray(sig, dtype=float)
    if t.ndim != 1 or s.shape != t.shape or t.size < 3:
        raise ValueError(f'{name}: need 1-D time and signal arrays of equal length >= 3, got '
                         f'{t.shape} and {s.shape}')
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(s))):
        raise ValueError(f'{name}: non-finite values')
    if np.any(np.diff(t) <= 0):
        raise ValueError(f'{name}: time stamps must be strictly increasing')
    return t, s


def rate_ratio(t_s, sig, remove_mean: bool = False) -> float:
    """
    Return ``||d/dt sig||_L2 / ||sig||_L2`` over the sampled interval, in 1/s.

    This is ``||d/dt sig~||_L2`` for the L2-normalised signal ``sig~ = sig / ||sig||_L2``,
    the building block of rho. Derivatives are second-order finite differences.

    Parameters
    ----------
    t_s, sig : array_like, shape (N,)
        Strictly increasing sample times (s) and the signal.
    remove_mean : bool
        Normalise ``sig - mean(sig)`` (the time mean, trapezoidal) instead of ``sig``. The
        derivative is unchanged; only the norm in the denominator loses the constant part, so
        the result no longer depends on where the signal's zero lies.

    Returns
    -------
    float
        The rate in 1/s.

    """
    t, s = _check_signal(t_s, sig, 'rate_ratio')
    if remove_mean:
        s = s - time_mean(t, s)
    norm = _l2(t, s)
    if norm == 0.0:
        raise ValueError('rate_ratio: the signal is identically zero'
                         + (' (after removing its time mean)' if remove_mean else ''))
    return _l2(t, np.gradient(s, t)) / norm


def time_mean(t_s, sig) -> float:
    """Return the time mean ``(1 / (t_f - t_i)) int sig dt`` (trapezoidal), in sig's units."""
    t, s = _check_signal(t_s, sig, 'time_mean')
    return float(_trapezoid(s, t) / (t[-1] - t[0]))


def slow_decay_rate_per_s(eigenvalues) -> float:
    """
    Return ``|Re lambda_1|`` in 1/s, the decay rate of the slowest eigenvalue.

    Parameters
    ----------
    eigenvalues : array_like of complex
        Eigenvalues ``lambda_j`` (1/s) of the linearisation at a fixed point, in any order
        (for example :meth:`HaselActuator.linearised_eigenvalues` at mid-range).

    Raises
    ------
    ValueError
        If no eigenvalue is given, one is not finite, or the slowest is not stable
        (``Re lambda_1 >= 0``).

    """
    lam = np.asarray(eigenvalues, dtype=complex).ravel()
    if lam.size == 0 or not np.all(np.isfinite(lam)):
        raise ValueError(f'need finite eigenvalues, got {eigenvalues!r}')
    re1 = float(np.max(lam.real))
    if not re1 < 0.0:
        raise ValueError(f'the slowest eigenvalue has Re lambda_1 = {re1:.4g} >= 0: the fixed '
                         'point is not asymptotically stable, rho is undefined')
    return -re1


def slowness_rho(t_forced_s, gamma, t_decay_s, s_decay, remove_mean: bool = True) -> float:
    """
    Slowness measure rho of a forced response relative to an autonomous decay.

    Paper, section "Adiabatic spectral submanifold and slow manifold":
    ``rho = ||d/dt gamma~||_L2[t_i, t_f] / ||d/dt s~||_L2[0, inf)`` with
    ``s~ = s / ||s||_L2[0, inf)`` and, by default here, ``gamma~ = (gamma - <gamma>) /
    ||gamma - <gamma>||_L2[t_i, t_f]``, where ``<gamma>`` is the time mean on ``[t_i, t_f]``.

    The paper normalises ``gamma`` itself. Its rho then depends on where the observable's zero
    lies: a stroke that oscillates about a large offset reads slow however fast it moves (on
    the analytic HASEL, whose stroke has mean/std about 3.3, the mean-kept rho is about 3x
    smaller). Removing the mean makes rho a property of the forcing's speed alone;
    ``remove_mean=False`` gives the paper's literal, mean-kept value.

    Parameters
    ----------
    t_forced_s, gamma : array_like
        Forced response (or desired path) ``gamma(t)`` on ``[t_i, t_f]``; times in s.
    t_decay_s, s_decay : array_like
        Autonomous decay ``s(t)``, long enough to have decayed (it stands in for ``[0, inf)``).
        It must be shifted so that the unforced fixed point is the origin
        (``s -> 0`` as ``t -> inf``); its mean is never removed.
    remove_mean : bool
        Remove ``gamma``'s time mean before normalising (default, see above).

    Returns
    -------
    float
        rho (dimensionless).

    """
    return (rate_ratio(t_forced_s, gamma, remove_mean=remove_mean)
            / rate_ratio(t_decay_s, s_decay))


def slowness_rho_linear(t_forced_s, gamma, decay_rate_per_s: float,
                        remove_mean: bool = True) -> float:
    """
    Return rho in closed form for a linear decay ``s(t) = s0 exp(lambda t)``.

    That is ``rho = ||d/dt gamma~||_L2 / |lambda|`` (paper, closed form of rho), the primary
    reading here with ``|lambda| = |Re lambda_1|`` the slowest decay rate at mid-range
    (:func:`slow_decay_rate_per_s`).

    Parameters
    ----------
    t_forced_s, gamma : array_like
        Forced response (or desired path) ``gamma(t)``; times in s.
    decay_rate_per_s : float
        ``lambda`` (or ``|lambda|``) in 1/s.
    remove_mean : bool
        Remove ``gamma``'s time mean before normalising (default; see :func:`slowness_rho`).

    Returns
    -------
    float
        rho (dimensionless).

    """
    lam = abs(float(decay_rate_per_s))
    if not np.isfinite(lam) or lam == 0.0:
        raise ValueError(f'decay_rate_per_s must be finite and non-zero, got {decay_rate_per_s}')
    return rate_ratio(t_forced_s, gamma, remove_mean=remove_mean) / lam
