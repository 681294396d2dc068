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
PI feedback with trapezoidal integration and conditional-integration anti-windup.

Paper, Methods "PI feedback": ``V_fb = k_p e + k_i int e dt`` on the tracking error
``e = theta_d - theta~`` (rad), discretised with the trapezoidal rule. Anti-windup is
conditional integration: the integrator is frozen whenever the tentative total command
``V_tent = V_ff + k_p e_k + k_i I_c`` would violate the saturation ``[V_lo, V_hi]`` or the slew
bound ``|V_tent - V_prev| <= dV_max``, or when the caller holds it (the clutch scheduler does so
while both voltages are forced to zero).

By default the freeze is *directional* (the "clamping" form of conditional integration): a
violation stops the integrator only if this sample's integration would push the command
further out of the bound it violates, and then only beyond that bound: the integral moves as
far as keeps the tentative command on the bound (never back).  Integration towards the
admissible range goes on.  Without that partial step the integrator locks up whenever one
sample's increment ``k_i T_s |e|`` alone exceeds ``dV_max`` (for example 2e7 V/(m s) x 1 ms x
2 mm = 40 V > 20 V on a single muscle): the tentative command then always exceeds the last
command by more than ``dV_max``, the integral never moves and the error stays, although the
command is not slew-limited at all.  The
paper's sentence read literally (freeze on any violation) is available with
``directional=False``, but it can lock up: an integral left on the wrong side of a bound keeps
the tentative command outside it, so the integrator never moves again and the output stays
pinned (for example at 0 V on one side of the antagonistic joint while the error persists).
"""

import math
import numbers
from typing import Optional

_INF = math.inf


def _nonneg(name: str, value, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f'{name} must be a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{name} must be finite, got {value!r}')
    if positive and not value > 0.0:
        raise ValueError(f'{name} must be > 0, got {value!r}')
    if value < 0.0:
        raise ValueError(f'{name} must be >= 0, got {value!r}')
    return value


def _onto_bound(room: float, V_ff: float, kp_e: float, ki: float, bound: float,
                side: float) -> float:
    """
    Return an integral ``I`` near ``room`` whose total ``V_ff + (kp_e + ki I)`` is on ``bound``.

    ``room`` solves ``V_ff + kp_e + ki I = bound`` in exact arithmetic; in floating point the
    total can overshoot the bound by an ulp.  ``side`` is +1 for an upper bound (the total must
    not exceed it), -1 for a lower one.  ``I`` is moved back by steps that double from one ulp
    of ``room``, so a few iterations suffice.
    """
    step = max(abs(room), 1e-300) * 2.3e-16
    for _ in range(64):
        if side * (V_ff + (kp_e + ki * room) - bound) <= 0.0:
            break
        room -= side * step
        step *= 2.0
    return room


class PiController:
    """
    Discrete PI controller ``V_fb = k_p e_k + k_i I_k`` with conditional integration.

    The integral state ``I`` (rad s) follows the trapezoidal rule: the candidate is
    ``I_c = I + T_s / 2 (e_k + e_{k-1})``, with ``e_{-1} = e_0`` on the first call after
    construction or :meth:`reset`. It is accepted (``I = I_c``) unless the integrator is frozen
    (see :meth:`update`).

    Parameters
    ----------
    kp_V_per_rad : float
        Proportional gain ``k_p`` in V/rad, >= 0.
    ki_V_per_rad_s : float
        Integral gain ``k_i`` in V/(rad s), >= 0.
    T_s_s : float
        Sampling period ``T_s`` in s, > 0.
    directional : bool, optional
        Freeze only integration that pushes further into a violated bound (default True);
        False freezes on any violation, the paper's rule read literally.

    Raises
    ------
    ValueError
        If a gain is negative or not finite, or ``T_s_s`` is not a finite positive number.

    """

    __slots__ = ('_kp', '_ki', '_T_s', '_half_T_s', '_integral', '_e_prev', '_frozen',
                 '_directional')

    def __init__(self, kp_V_per_rad: float, ki_V_per_rad_s: float, T_s_s: float,
                 directional: bool = True):
        self._kp = _nonneg('kp_V_per_rad', kp_V_per_rad)
        self._ki = _nonneg('ki_V_per_rad_s', ki_V_per_rad_s)
        self._T_s = _nonneg('T_s_s', T_s_s, positive=True)
        self._half_T_s = 0.5 * self._T_s
        self._integral = 0.0
        self._e_prev: Optional[float] = None
        self._frozen = False
        self._directional = bool(directional)

    @property
    def directional(self) -> bool:
        """Tell whether only integration into a violated bound is frozen (see the class)."""
        return self._directional

    @property
    def kp_V_per_rad(self) -> float:
        """Return the proportional gain ``k_p`` in V/rad."""
        return self._kp

    @property
    def ki_V_per_rad_s(self) -> float:
        """Return the integral gain ``k_i`` in V/(rad s)."""
        return self._ki

    @property
    def T_s_s(self) -> float:
        """Return the sampling period ``T_s`` in s."""
        return self._T_s

    @property
    def integral_rad_s(self) -> float:
        """Return the integral state ``I`` (integral of the error) in rad s."""
        return self._integral

    @property
    def frozen(self) -> bool:
        """Tell whether the last :meth:`update` froze the integrator."""
        return self._frozen

    def update(self, e_rad: float, V_ff_V: float = 0.0, V_lo_V: float = -_INF,
               V_hi_V: float = _INF, V_prev_V: Optional[float] = None,
               dV_max_V: float = _INF, hold: bool = False) -> float:
        """
        Advance one sample and return the feedback voltage ``V_fb``.

        The tentative total ``V_tent = V_ff + k_p e_k + k_i I_c`` decides the integration: the
        integrator is frozen (``I`` unchanged) if ``hold`` is True, if ``V_tent`` is not
        finite, if ``V_tent`` lies outside ``[V_lo, V_hi]``, or if ``V_prev`` is given and
        ``|V_tent - V_prev| > dV_max``.  In the directional form (the default) the last two
        apply only when the increment ``k_i (I_c - I)`` points further out of the violated
        bound, and then ``I`` moves towards ``I_c`` as far as keeps ``V_tent`` on the
        tightest such bound (not at all if it is already beyond it); otherwise ``I = I_c``.
        ``e_k`` is remembered as ``e_{k-1}`` in every case.

        Parameters
        ----------
        e_rad : float
            Tracking error ``e_k = theta_d - theta~`` in rad.
        V_ff_V : float
            Feedforward ``V_ff`` in V that the feedback is added to (only used for the
            saturation and slew tests).
        V_lo_V : float
            Lower saturation bound of the total command in V.
        V_hi_V : float
            Upper saturation bound of the total command in V.
        V_prev_V : float, optional
            Total command applied at the previous sample in V; None skips the slew test.
        dV_max_V : float
            Slew bound ``dV_max`` per sample in V.
        hold : bool
            Freeze the integrator unconditionally (for example while the clutch scheduler
            forces both voltages to zero).

        Returns
        -------
        float
            ``V_fb = k_p e_k + k_i I`` in V, with the (possibly frozen) ``I``.

        """
        e_prev = self._e_prev
        if e_prev is None:
            e_prev = e_rad
        self._e_prev = e_rad
        kp_e = self._kp * e_rad
        candidate = self._integral + self._half_T_s * (e_rad + e_prev)
        if hold:
            frozen = True
        else:
            ki = self._ki
            v_tent = V_ff_V + kp_e + ki * candidate
            if not math.isfinite(v_tent):
                frozen = True
            elif self._directional:
                push = ki * (candidate - self._integral)
                frozen = False
                if push > 0.0:
                    top = V_hi_V if V_prev_V is None else min(V_hi_V, V_prev_V + dV_max_V)
                    if v_tent > top:      # integrate up to the tightest violated bound only
                        room = _onto_bound(candidate + (top - v_tent) / ki, V_ff_V, kp_e,
                                           ki, top, 1.0)
                        candidate = max(self._integral, min(candidate, room))
                        frozen = candidate == self._integral
                elif push < 0.0:
                    bottom = V_lo_V if V_prev_V is None else max(V_lo_V, V_prev_V - dV_max_V)
                    if v_tent < bottom:
                        room = _onto_bound(candidate + (bottom - v_tent) / ki, V_ff_V,
                                           kp_e, ki, bottom, -1.0)
                        candidate = min(self._integral, max(candidate, room))
                        frozen = candidate == self._integral
            else:
                frozen = not (V_lo_V <= v_tent <= V_hi_V) or (
                    V_prev_V is not None and not abs(v_tent - V_prev_V) <= dV_max_V)
        self._frozen = frozen
        if not frozen:
            self._integral = candidate
        return kp_e + self._ki * self._integral

    def reset(self, integral: float = 0.0):
        """
        Set the integral state and forget the previous error.

        Parameters
        ----------
        integral : float
            New integral state ``I`` in rad s.

        Raises
        ------
        ValueError
            If ``integral`` is not a finite number.

        """
        if isinstance(integral, bool) or not isinstance(integral, numbers.Real) \
                or not math.isfinite(integral):
            raise ValueError(f'integral must be a finite number, got {integral!r}')
        self._integral = float(integral)
        self._e_prev = None
        self._frozen = False
