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
Leading-order adiabatic spectral submanifold (aSSM) learnt from decaying trajectories.

Paper, Methods "Data-driven modeling via adiabatic spectral submanifolds" (steps 1-9) and
Supplementary "Procedure for the parametrization of the adiabatic SSM". For every frozen input
level ``u = ū``:

1. the steady state ``s0(ū)`` is taken from the tails of the decays (or from a calibrating SM);
2. the scalar observable is delay-embedded, ``x_k = (s_k, s_{k+tau}, ..., s_{k+(p-1)tau})``;
3. shifted to the fixed point, ``xi = x - x0(ū)`` with ``x0 = s0(ū) 1_p``;
4. the tangent space ``V in R^{p x d}`` is the leading left-singular subspace of ``xi``;
5. reduced coordinates ``eta = V^T xi``;
6. the parametrisation ``xi = h0(eta; ū) = sum_{1<=|k|<=m} H_k(ū) eta^k`` and
7. the reduced dynamics ``eta' = r(eta; ū) = sum_{1<=|k|<=r} R_k(ū) eta^k`` are least-squares
   polynomial fits.

The levels' charts are aligned (sign and basis, by orthogonal Procrustes to the neighbouring
level, the first one oriented so that ``V^T 1_p > 0``) and ``s0``, ``V``, ``H`` and ``R`` are
interpolated across ``u``. The predicted observable is ``s = s0(u) + [h0(eta; u)]_0``.

Two ways to run it under a time-varying input (:meth:`AdiabaticSSM.predict`):

* ``moving_fixed_point=False``, the paper's printed leading-order reduced dynamics (Methods,
  Eq. aSSM_reduced_dynamics): ``eta' = r(eta; u(t))`` alone. The ``-D_u x0(u) u'`` term of the
  shifted dynamics is dropped, so nothing drives ``eta`` off zero: started on the critical
  manifold (``eta = 0``), the prediction is ``s0(u(t))``, the frozen-limit fixed points. This is
  the reproduction of the paper.
* ``moving_fixed_point=True`` (the default, our extension): the term is kept. With the
  zero-order-hold input of a sampled drive, each input step ``u_{k-1} -> u_k`` shifts the
  reduced state by ``-V^T (x0(u_k) - x0(u_{k-1}))``, after which ``eta`` obeys ``r(eta; u_k)``:
  the state lags the moving fixed point, which corrects the SM's lag under faster inputs.

On a constant input the two coincide.
"""

from __future__ import annotations

from dataclasses import dataclass
import itertools
from typing import Callable, Optional, Sequence

from hasel_ssm_ros.model.slow_manifold import ModelError
import numpy as np
from scipy.interpolate import PchipInterpolator


def monomial_exponents(dim: int, order: int) -> np.ndarray:
    """Multi-indices ``k`` with ``1 <= |k| <= order`` in ``dim`` variables, graded order."""
    rows = []
    for total in range(1, order + 1):
        for combo in itertools.combinations_with_replacement(range(dim), total):
            k = np.zeros(dim, dtype=int)
            for i in combo:
                k[i] += 1
            rows.append(k)
    return np.array(rows)


def _monomials(eta: np.ndarray, exps: np.ndarray) -> np.ndarray:
    """Evaluate ``eta^k`` for every multi-index; ``eta`` has shape (n, d) -> (n, len(exps))."""
    return np.prod(eta[:, None, :] ** exps[None, :, :], axis=2)


def delay_embed(s: np.ndarray, embed_dim: int, delay_samples: int) -> np.ndarray:
    """Rows ``(s_k, s_{k+tau}, ..., s_{k+(p-1)tau})`` for every complete window."""
    n = s.size - (embed_dim - 1) * delay_samples
    if n < 2:
        raise ModelError(f'a trajectory of {s.size} samples is too short for a delay embedding '
                         f'of dimension {embed_dim} with delay {delay_samples}')
    return np.stack([s[i * delay_samples:i * delay_samples + n] for i in range(embed_dim)],
                    axis=1)


@dataclass(frozen=True)
class DecayTrajectory:
    """A decay at a frozen input level: ``u_level`` held over the whole record ``(t_s, s)``."""

    u_level: float
    t_s: np.ndarray
    s: np.ndarray


@dataclass
class LevelFit:
    """Local SSM at one frozen input level."""

    u_level: float
    s0: float
    V: np.ndarray          # (p, d) tangent space
    H: np.ndarray          # (p, n_param_monomials) parametrisation coefficients
    R: np.ndarray          # (d, n_dyn_monomials) reduced-dynamics coefficients
    eigenvalue_per_s: np.ndarray  # eigenvalues of the linear part of r, in 1/s


class AdiabaticSSM:
    """Leading-order aSSM model ``eta' = r(eta; u)``, ``s = s0(u) + [h0(eta; u)]_0``."""

    def __init__(self, levels: Sequence[LevelFit], embed_dim: int, delay_samples: int,
                 ssm_dim: int, param_order: int, dyn_order: int,
                 fixed_point: Optional[Callable] = None):
        """Assemble a model from fitted levels (use :meth:`fit`)."""
        self.levels = sorted(levels, key=lambda lv: lv.u_level)
        self.embed_dim, self.delay_samples = embed_dim, delay_samples
        self.ssm_dim, self.param_order, self.dyn_order = ssm_dim, param_order, dyn_order
        self._param_exps = monomial_exponents(ssm_dim, param_order)
        self._dyn_exps = monomial_exponents(ssm_dim, dyn_order)
        self.u_levels = np.array([lv.u_level for lv in self.levels])
        self._V = np.stack([lv.V for lv in self.levels])
        self._H = np.stack([lv.H for lv in self.levels])
        self._R = np.stack([lv.R for lv in self.levels])
        s0 = np.array([lv.s0 for lv in self.levels])
        if fixed_point is not None:
            self._s0 = fixed_point
        elif len(self.levels) >= 2:
            self._s0 = PchipInterpolator(self.u_levels, s0, extrapolate=False)
        else:
            self._s0 = lambda u: np.full(np.shape(u), s0[0])

    # ------------------------------------------------------------------ fitting
    @classmethod
    def fit(cls, decays: Sequence[DecayTrajectory], embed_dim: int = 3, delay_samples: int = 1,
            ssm_dim: int = 1, param_order: int = 3, dyn_order: int = 3, trim_s: float = 0.0,
            tail_fraction: float = 0.1, fixed_point: Optional[Callable] = None,
            tangent: str = 'local') -> 'AdiabaticSSM':
        """
        Fit the local SSMs level by level and align their charts.

        Parameters
        ----------
        decays : sequence of DecayTrajectory
            Decays at constant input levels (several per level are pooled). Each starts where
            the input jumped to ``u_level`` from another value.
        embed_dim, delay_samples : int
            Delay-embedding dimension ``p`` and delay ``tau`` in samples.
        ssm_dim : int
            SSM dimension ``d`` (1 by default, as in the paper).
        param_order, dyn_order : int
            Polynomial orders ``m`` of ``h0`` and ``r`` in ``eta``.
        trim_s : float
            Time (s) cut from the start of each decay so that fast transients off the SSM have
            died out.
        tail_fraction : float
            Fraction of each decay's end averaged to estimate ``s0(ū)`` when no
            ``fixed_point`` is given.
        fixed_point : callable, optional
            ``s0(u)`` calibrated elsewhere, for example a :class:`SlowManifold`'s ``predict``
            (Supplementary: hysteresis can leave decays at one level on different fixed
            points, so the SM selects one).
        tangent : {'local', 'common'}
            Per-level tangent spaces (aligned) or one tangent space from all levels pooled.

        """
        if not decays:
            raise ModelError('no decay trajectories given')
        if tangent not in ('local', 'common'):
            raise ModelError(f"tangent must be 'local' or 'common', got {tangent!r}")
        if embed_dim < ssm_dim or ssm_dim < 1:
            raise ModelError(f'need 1 <= ssm_dim <= embed_dim, got d={ssm_dim}, p={embed_dim}')
        groups: dict[float, list[DecayTrajectory]] = {}
        for dec in decays:
            groups.setdefault(float(dec.u_level), []).append(dec)
        pexps = monomial_exponents(ssm_dim, param_order)
        dexps = monomial_exponents(ssm_dim, dyn_order)

        prepared = []
        for u_bar in sorted(groups):
            xis, ts = [], []
            tails = []
            for dec in groups[u_bar]:
                t = np.asarray(dec.t_s, dtype=float)
                s = np.asarray(dec.s, dtype=float)
                if t.shape != s.shape or t.ndim != 1:
                    raise ModelError(f'decay at u={u_bar}: t_s and s differ in shape')
                if not (np.all(np.isfinite(t)) and np.all(np.isfinite(s))):
                    raise ModelError(f'decay at u={u_bar}: non-finite samples')
                keep = t >= t[0] + trim_s
                t, s = t[keep], s[keep]
                n_tail = max(1, int(round(tail_fraction * s.size)))
                tails.append(s[-n_tail:])
                xis.append(delay_embed(s, embed_dim, delay_samples))
                ts.append(t[:xis[-1].shape[0]])
            s0 = float(fixed_point(u_bar)) if fixed_point is not None else \
                float(np.mean(np.concatenate(tails)))
            xis = [x - s0 for x in xis]
            prepared.append((u_bar, s0, xis, ts))

        if tangent == 'common':
            stacked = np.vstack([x for _, _, xis, _ in prepared for x in xis])
            v_common = np.linalg.svd(stacked, full_matrices=False)[2][:ssm_dim].T
        levels = []
        v_prev = None
        for u_bar, s0, xis, ts in prepared:
            stacked = np.vstack(xis)
            if np.max(np.abs(stacked)) <= 1e-9 * abs(s0) or not np.any(stacked):
                raise ModelError(f'the decays at u={u_bar} do not move away from their fixed '
                                 'point: no SSM can be fitted there')
            v = v_common if tangent == 'common' else \
                np.linalg.svd(stacked, full_matrices=False)[2][:ssm_dim].T
            v = _align(v, v_prev)
            v_prev = v
            etas = [x @ v for x in xis]
            eta_dots = [np.gradient(e, t, axis=0) for e, t in zip(etas, ts)]
            eta_all = np.vstack(etas)
            phi = _monomials(eta_all, pexps)
            if phi.shape[0] <= phi.shape[1]:
                raise ModelError(f'too few samples at u={u_bar} for order {param_order}')
            h = np.linalg.lstsq(phi, stacked, rcond=None)[0].T
            phi_r = _monomials(eta_all, dexps)
            r = np.linalg.lstsq(phi_r, np.vstack(eta_dots), rcond=None)[0].T
            lin = r[:, :ssm_dim]  # the first d monomials are the linear ones
            levels.append(LevelFit(u_bar, s0, v, h, r, np.linalg.eigvals(lin)))
        return cls(levels, embed_dim, delay_samples, ssm_dim, param_order, dyn_order,
                   fixed_point)

    # ------------------------------------------------------------------ evaluation
    def s0(self, u):
        """Return the interpolated steady observable at ``u``, clamped to the sampled levels."""
        uc = np.clip(np.asarray(u, dtype=float), self.u_levels[0], self.u_levels[-1])
        return np.asarray(self._s0(uc), dtype=float)

    def _interp(self, table: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Linear interpolation of per-level arrays, clamped at the ends; -> (len(u), ...)."""
        if len(self.levels) == 1:
            return np.repeat(table, u.size, axis=0)
        uc = np.clip(u, self.u_levels[0], self.u_levels[-1])
        i = np.clip(np.searchsorted(self.u_levels, uc) - 1, 0, len(self.levels) - 2)
        w = (uc - self.u_levels[i]) / (self.u_levels[i + 1] - self.u_levels[i])
        w = w.reshape((-1,) + (1,) * (table.ndim - 1))
        return (1 - w) * table[i] + w * table[i + 1]

    def predict(self, t_s, u, s_initial: Optional[float] = None,
                substeps: int = 1, moving_fixed_point: bool = True) -> np.ndarray:
        """
        Predict the observable ``s(t_k)`` for a sampled, zero-order-hold input ``u``.

        Parameters
        ----------
        t_s, u : array_like, shape (N,)
            Sample times and input samples (``u[k]`` acts on ``[t_k, t_{k+1})``).
        s_initial : float, optional
            Observed ``s(t_0)``; the initial reduced state is chosen on the SSM to match it.
            By default the system starts at the fixed point of ``u[0]`` (``eta = 0``).
        substeps : int
            RK4 steps per sample interval.
        moving_fixed_point : bool
            Keep the ``-D_u x0(u) u'`` term (default: the lag-corrected model, our extension);
            ``False`` gives the paper's printed leading-order equations, whose prediction from
            ``eta = 0`` is ``s0(u(t))`` (see the module docstring).

        Returns
        -------
        ndarray, shape (N,)
            The predicted observable.

        """
        t = np.asarray(t_s, dtype=float)
        uu = np.asarray(u, dtype=float)
        if t.shape != uu.shape or t.ndim != 1:
            raise ModelError(f't_s and u must be 1-D of equal length, got {t.shape}, {uu.shape}')
        d = self.ssm_dim
        s0 = self.s0(uu)
        V = self._interp(self._V, uu)
        H = self._interp(self._H, uu)
        R = self._interp(self._R, uu)
        c_shift = V.sum(axis=1)  # V^T 1_p, shape (N, d): x0 = s0 1_p
        pexps, dexps = self._param_exps, self._dyn_exps
        eta = np.zeros(d)
        if s_initial is not None:
            eta = self._eta_matching(float(s_initial) - s0[0], H[0])
        out = np.empty(t.size)
        out[0] = s0[0] + H[0, 0] @ _monomials(eta[None], pexps)[0]

        def rhs(e, rk):
            return rk @ _monomials(e[None], dexps)[0]

        for k in range(t.size - 1):
            rk = R[k]
            h = (t[k + 1] - t[k]) / substeps
            for _ in range(substeps):
                k1 = rhs(eta, rk)
                k2 = rhs(eta + 0.5 * h * k1, rk)
                k3 = rhs(eta + 0.5 * h * k2, rk)
                k4 = rhs(eta + h * k3, rk)
                eta = eta + h * (k1 + 2 * k2 + 2 * k3 + k4) / 6
            out[k + 1] = s0[k] + H[k, 0] @ _monomials(eta[None], pexps)[0]
            if moving_fixed_point:
                # input step u_k -> u_{k+1}: the fixed point moves, the state does not
                eta = eta - c_shift[k + 1] * (s0[k + 1] - s0[k])
        return out

    def _eta_matching(self, ds: float, h: np.ndarray) -> np.ndarray:
        """Reduced state on the SSM whose first delay coordinate is ``ds`` (Newton, along H_1)."""
        lin = h[0, :self.ssm_dim]
        direction = lin / (lin @ lin)
        a = ds
        for _ in range(30):
            eta = a * direction
            f = h[0] @ _monomials(eta[None], self._param_exps)[0] - ds
            deps = 1e-7 * (abs(a) + 1e-12)
            fp = (h[0] @ _monomials(((a + deps) * direction)[None], self._param_exps)[0]
                  - ds - f) / deps
            if fp == 0:
                break
            a -= f / fp
        return a * direction


def _align(v: np.ndarray, v_ref: Optional[np.ndarray]) -> np.ndarray:
    """Rotate/reflect ``v`` onto ``v_ref`` (orthogonal Procrustes); orient the first level."""
    if v_ref is None:
        signs = np.sign(v.sum(axis=0))
        signs[signs == 0] = 1.0
        return v * signs
    u_, _, wt = np.linalg.svd(v.T @ v_ref)
    return v @ (u_ @ wt)
