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
The paper's single-degree-of-freedom phenomenological HASEL model (Eq. SDOF_oscillator).

``m x'' + (c~ - beta u^2) x' + k x + alpha x^3 = gamma u^2``

All quantities are nondimensional, as in the paper; time is nondimensional too (the ``_s``
suffix of the shared API is kept for uniformity).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from hasel_ssm_ros.plant.base import sampled_input, Trajectory
import numpy as np


@dataclass(frozen=True)
class SdofParams:
    """Parameters of the SDOF oscillator; defaults are the paper's values (overdamped at u=0)."""

    m: float = 0.022
    k: float = 1.0
    c_tilde: float = 0.3
    alpha: float = 0.7
    beta: float = 5e-3
    gamma: float = 0.5

    def __post_init__(self):
        """Refuse non-physical parameters."""
        for name in ('m', 'k', 'c_tilde'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f'SdofParams.{name} must be positive and finite, got {value}')
        for name in ('alpha', 'beta', 'gamma'):
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f'SdofParams.{name} must be finite')


class SdofOscillator:
    """Voltage-driven nonlinear oscillator; observable ``s = x``; state ``(x, x')``."""

    state_size = 2

    def __init__(self, params: SdofParams = SdofParams()):
        """Store the parameters."""
        self.params = params

    def rhs(self, state, u):
        """Time derivative of ``(x, v)`` at input ``u``."""
        p = self.params
        x, v = state
        acc = (p.gamma * u * u - (p.c_tilde - p.beta * u * u) * v - p.k * x
               - p.alpha * x ** 3) / p.m
        return np.array([v, acc])

    def static_response(self, u):
        """Return the fixed point, the real root of ``k x + alpha x^3 = gamma u^2``."""
        p = self.params
        f = p.gamma * np.asarray(u, dtype=float) ** 2
        x = f / p.k
        for _ in range(60):  # Newton on a monotone cubic, started from the linear solution
            x = x - (p.k * x + p.alpha * x ** 3 - f) / (p.k + 3 * p.alpha * x ** 2)
        return x

    def equilibrium_state(self, u):
        """Full state at the fixed point for constant ``u``."""
        return np.array([float(self.static_response(u)), 0.0])

    def linearised_eigenvalues(self, u: float) -> np.ndarray:
        """Return the Jacobian eigenvalues at the fixed point of ``u``, slowest first."""
        p = self.params
        x0 = float(self.static_response(u))
        jac = np.array([[0.0, 1.0],
                        [-(p.k + 3 * p.alpha * x0 ** 2) / p.m,
                         -(p.c_tilde - p.beta * u * u) / p.m]])
        ev = np.linalg.eigvals(jac)
        return ev[np.argsort(-ev.real)]

    def simulate(self, t_s, u, x0: Optional[np.ndarray] = None,
                 substeps: int = 4) -> Trajectory:
        """
        Integrate with classical RK4, ``substeps`` steps per sample, input held per sample.

        Parameters
        ----------
        t_s : array_like, shape (N,)
            Strictly increasing sample times.
        u : array_like, shape (N,)
            Input samples (zero-order hold over each interval).
        x0 : array_like, shape (2,), optional
            Initial state; default is the fixed point of ``u[0]``.
        substeps : int
            RK4 steps per sample interval.

        """
        t, uu = sampled_input(t_s, u)
        p = self.params
        m, k, ct, al, be, ga = p.m, p.k, p.c_tilde, p.alpha, p.beta, p.gamma
        x, v = self.equilibrium_state(uu[0]) if x0 is None else (float(x0[0]), float(x0[1]))
        out = np.empty((t.size, 2))
        out[0] = x, v
        for i in range(t.size - 1):
            ui2 = uu[i] * uu[i]
            force, damp = ga * ui2, ct - be * ui2
            h = (t[i + 1] - t[i]) / substeps
            for _ in range(substeps):
                a1 = (force - damp * v - k * x - al * x * x * x) / m
                x2, v2 = x + 0.5 * h * v, v + 0.5 * h * a1
                a2 = (force - damp * v2 - k * x2 - al * x2 * x2 * x2) / m
                x3, v3 = x + 0.5 * h * v2, v + 0.5 * h * a2
                a3 = (force - damp * v3 - k * x3 - al * x3 * x3 * x3) / m
                x4, v4 = x + h * v3, v + h * a3
                a4 = (force - damp * v4 - k * x4 - al * x4 * x4 * x4) / m
                x += h * (v + 2 * v2 + 2 * v3 + v4) / 6
                v += h * (a1 + 2 * a2 + 2 * a3 + a4) / 6
            out[i + 1] = x, v
        return Trajectory(t_s=t, u=uu, y=out[:, 0].copy(), x=out)
