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

"""What the plants share: the trajectory container, input sampling, the sensor-noise stream."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """
    One sampled trajectory of a plant.

    Attributes
    ----------
    t_s : ndarray, shape (N,)
        Sample times in seconds (nondimensional time for the SDOF oscillator).
    u : ndarray, shape (N,)
        Input at each sample; it is held constant over ``[t_k, t_{k+1})`` (zero-order hold).
        Units are the plant's (V for the HASEL actuator, nondimensional for the SDOF).
    y : ndarray, shape (N,)
        Scalar observable ``s`` at each sample (stroke in m for the HASEL actuator,
        displacement ``x`` for the SDOF).
    x : ndarray, shape (N, n), optional
        Full state at each sample, for evaluation only.

    """

    t_s: np.ndarray
    u: np.ndarray
    y: np.ndarray
    x: Optional[np.ndarray] = None

    def __post_init__(self):
        """Check that the arrays line up."""
        n = len(self.t_s)
        if len(self.u) != n or len(self.y) != n:
            raise ValueError(
                f'Trajectory arrays differ in length: t_s {n}, u {len(self.u)}, y {len(self.y)}')
        if self.x is not None and len(self.x) != n:
            raise ValueError(f'Trajectory state has {len(self.x)} rows for {n} samples')


def sampled_input(t_s, u, u_name: str = 'u') -> tuple[np.ndarray, np.ndarray]:
    """
    Validate a sampled input for a plant's ``simulate``; return float 1-D ``(t_s, u)``.

    Raises ``ValueError`` naming ``t_s`` or ``u_name`` when the times are empty, non-finite or
    not strictly increasing, when an input sample is not finite, or when the lengths differ.
    """
    t = np.asarray(t_s, dtype=float).reshape(-1)
    uu = np.asarray(u, dtype=float).reshape(-1)
    if t.size < 1 or not np.all(np.isfinite(t)):
        raise ValueError('t_s must be a non-empty array of finite times')
    if np.any(np.diff(t) <= 0.0):
        raise ValueError('t_s must be strictly increasing')
    if not np.all(np.isfinite(uu)):
        raise ValueError(f'{u_name} must be finite')
    if uu.shape != t.shape:
        raise ValueError(f'{u_name} has {uu.size} samples for {t.size} times in t_s')
    return t, uu


class GaussianNoise:
    """
    Standard normal samples for a sensor, drawn in blocks of 4096 (a cheap read per sample).

    Parameters
    ----------
    seed : int
        Seed of ``numpy.random.default_rng``: equal seeds give equal streams.

    """

    __slots__ = ('_rng', '_block', '_i')

    def __init__(self, seed: int):
        self._rng = np.random.default_rng(seed)
        self._block = self._rng.standard_normal(4096).tolist()
        self._i = 0

    def draw(self) -> float:
        """Return the next sample of N(0, 1)."""
        if self._i >= len(self._block):
            self._block = self._rng.standard_normal(4096).tolist()
            self._i = 0
        n = self._block[self._i]
        self._i += 1
        return n
