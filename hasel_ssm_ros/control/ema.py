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
Exponential moving average (EMA) of the measured joint angle.

Paper, Methods "PI feedback": the measurement is low-pass filtered as
``theta~_k = alpha theta_k + (1 - alpha) theta~_{k-1}`` with a small ``alpha`` before the PI
error is formed. The filter is unit-agnostic (the output has the unit of the input, rad for the
joint angle); the first sample after construction or :meth:`EmaFilter.reset` initialises the
state, so there is no start-up transient from zero.
"""

import math
import numbers
from typing import Optional


def _check_alpha(alpha) -> float:
    if isinstance(alpha, bool) or not isinstance(alpha, numbers.Real):
        raise ValueError(f'alpha must be a number in (0, 1], got {alpha!r}')
    alpha = float(alpha)
    if not (math.isfinite(alpha) and 0.0 < alpha <= 1.0):
        raise ValueError(f'alpha must be in (0, 1], got {alpha!r}')
    return alpha


class EmaFilter:
    """
    First-order low-pass ``theta~_k = alpha theta_k + (1 - alpha) theta~_{k-1}``.

    Parameters
    ----------
    alpha : float
        Smoothing factor in (0, 1] (dimensionless); 1 passes the input through unchanged.
        For a sampling period ``T_s`` the equivalent time constant is about
        ``T_s (1 - alpha) / alpha``.

    Raises
    ------
    ValueError
        If ``alpha`` is not a finite number in (0, 1].

    """

    __slots__ = ('_alpha', '_beta', '_value')

    def __init__(self, alpha: float):
        self._alpha = _check_alpha(alpha)
        self._beta = 1.0 - self._alpha
        self._value: Optional[float] = None

    @property
    def alpha(self) -> float:
        """Return the smoothing factor ``alpha`` (dimensionless)."""
        return self._alpha

    @property
    def value(self) -> Optional[float]:
        """Return ``theta~_k`` after the last update (unit of the input), None before any."""
        return self._value

    def update(self, x: float) -> float:
        """
        Filter one sample and return the new state.

        Parameters
        ----------
        x : float
            Raw sample ``theta_k`` (rad for the joint angle). A non-finite sample propagates
            into the state; :class:`hasel_ssm_ros.control.pipeline.ControlPipeline` never
            feeds one.

        Returns
        -------
        float
            ``theta~_k``; equal to ``x`` on the first sample after construction or reset.

        """
        v = self._value
        if v is None:
            v = float(x)
        else:
            v = self._alpha * x + self._beta * v
        self._value = v
        return v

    def reset(self, value: Optional[float] = None):
        """
        Forget the state.

        Parameters
        ----------
        value : float, optional
            New state ``theta~`` (unit of the input). If None, the next sample initialises it.

        Raises
        ------
        ValueError
            If ``value`` is given and is not a finite number.

        """
        if value is not None:
            if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                    or not math.isfinite(value):
                raise ValueError(f'value must be a finite number or None, got {value!r}')
            value = float(value)
        self._value = value
