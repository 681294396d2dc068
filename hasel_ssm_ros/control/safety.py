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
Terminal safety stage of the antagonistic joint (paper, Methods "Safety enforcement").

All checks run on the final command delivered to the hardware, in this order:

(a) a non-finite voltage, a non-finite joint angle, or an angle outside
    ``[theta_min, theta_max]`` puts the outputs into the safe state (both sides 0 V, both
    clutches released) and latches it until :meth:`SafetyStage.reset`;
(b) digital clutch outputs must be exactly 0 or 1 (ints, bools, or floats equal to 0.0 / 1.0);
    anything else is treated as 0 (released) and reported;
(c) a request to engage both clutches releases both and sets both voltages to 0 (reported,
    not latched);
(d) a side whose resulting clutch output is 0 gets no voltage;
(e) the voltage of an engaged side is saturated to ``[V_min, V_max]``;
(f) each side's voltage moves by at most ``dV_max`` per sample, rising and falling;
(g) the clutch sequence, when the limits give ``tau_eng_s`` / ``tau_cool_s`` and the call a time
    ``t_s`` (the stamp of the joint sample the command answers): a side whose clutch output
    went from released to engaged less than ``tau_eng`` ago gets no voltage (as (d):
    immediate), and engaging a side less than ``tau_eng + tau_cool`` after the other side was
    last engaged releases both clutches for that command (reported, not latched).  A clutch
    released by anything (a trip included) starts its ``tau_eng`` again when it re-engages,
    so the muscle never pulls on a clutch that has not closed, whatever the scheduler asks.

De-energising is always allowed: a drop to exactly 0 V forced by (a), (c) or (d) is immediate
and bypasses the slew limit. A voltage of 0 V *requested* on an engaged side is slew-limited
like any other value. Saturation is the last operation (``V = sat(rl(V_req))`` as in the
paper), so the hardware bounds always hold on an engaged side; the only slew exception besides
de-energising is a driver minimum ``V_min > dV_max``, where energising from 0 V steps straight
to ``V_min``. With ``V_min > 0`` an engaged side never goes below ``V_min``; releasing its
clutch de-energises it.
"""

from dataclasses import dataclass
import math
import numbers
from typing import NamedTuple, Optional

from hasel_ssm_ros import limits as lim
from hasel_ssm_ros.interfaces import OUTPUT_UNITS


@dataclass(frozen=True)
class SafetyLimits:
    """
    Hardware limits enforced by :class:`SafetyStage` (defaults: :mod:`hasel_ssm_ros.limits`).

    Parameters
    ----------
    V_min_V : float
        Lowest voltage of an energised side in V, ``0 <= V_min < V_max``.
    V_max_V : float
        Highest voltage in V (HV driver range, dielectric breakdown of the muscle).
    dV_max_V : float
        Slew bound ``dV_max`` in V per sample, > 0 (``S_max = dV_max / T_s`` in V/s).
    theta_min_rad : float
        Lowest admissible joint angle in rad.  Generally the lowest admissible value of the
        observable ``s`` in its unit ``observable_unit``: a single muscle's stroke in m
        (the names stay those of the antagonistic joint's angle).
    theta_max_rad : float
        Highest admissible joint angle in rad (the observable's upper bound in its unit),
        > ``theta_min_rad``.
    observable_unit : str
        Unit of the observable and of its two bounds: 'rad' (the joint angle, default) or
        'm' (a single muscle's stroke ``s``); names it in the trip reasons.
    tau_eng_s : float
        Clutch engagement time ``tau_eng`` in s, >= 0: no voltage on a side engaged for less
        (rule (g); 0, the default, turns the check off).
    tau_cool_s : float
        Cooldown ``tau_cool`` in s, >= 0: a side may be engaged only ``tau_eng + tau_cool``
        after the other side's last engagement (rule (g); with ``tau_eng_s`` 0 as well, off).

    Raises
    ------
    ValueError
        If a value is not a finite number or the bounds are inconsistent.

    """

    V_min_V: float = lim.V_MIN_V
    V_max_V: float = lim.V_MAX_V
    dV_max_V: float = lim.DV_MAX_V
    theta_min_rad: float = lim.THETA_MIN_RAD
    theta_max_rad: float = lim.THETA_MAX_RAD
    observable_unit: str = 'rad'
    tau_eng_s: float = 0.0
    tau_cool_s: float = 0.0

    def __post_init__(self):
        """Validate the fields."""
        for name in ('V_min_V', 'V_max_V', 'dV_max_V', 'theta_min_rad', 'theta_max_rad',
                     'tau_eng_s', 'tau_cool_s'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ValueError(f'{name} must be a number, got {value!r}')
            if not math.isfinite(value):
                raise ValueError(f'{name} must be finite, got {value!r}')
            object.__setattr__(self, name, float(value))
        if self.V_min_V < 0:
            raise ValueError(f'V_min_V must be >= 0, got {self.V_min_V!r}')
        if not self.V_max_V > self.V_min_V:
            raise ValueError(f'V_max_V ({self.V_max_V!r}) must be > V_min_V ({self.V_min_V!r})')
        if not self.dV_max_V > 0:
            raise ValueError(f'dV_max_V must be > 0, got {self.dV_max_V!r}')
        for name in ('tau_eng_s', 'tau_cool_s'):
            if getattr(self, name) < 0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)!r}')
        if self.observable_unit not in OUTPUT_UNITS:
            raise ValueError(f'observable_unit must be one of {list(OUTPUT_UNITS)}, got '
                             f'{self.observable_unit!r}')
        if not self.theta_max_rad > self.theta_min_rad:
            raise ValueError(f'theta_max_rad ({self.theta_max_rad!r}) must be > theta_min_rad '
                             f'({self.theta_min_rad!r})')

    @property
    def timed(self) -> bool:
        """Tell whether rule (g), the clutch sequence, is on (``tau_eng`` or ``tau_cool`` > 0)."""
        return self.tau_eng_s > 0 or self.tau_cool_s > 0

    @property
    def observable(self) -> str:
        """Return what the observable is, for the trip reasons: 'joint angle' or 'stroke'."""
        return 'joint angle' if self.observable_unit == 'rad' else 'stroke'


class SideCommand(NamedTuple):
    """
    Per-side command of the antagonistic joint.

    Attributes
    ----------
    V_right_V : float
        Voltage of the right muscle in V.
    V_left_V : float
        Voltage of the left muscle in V.
    clutch_right : int
        Right clutch digital output, 0 released / 1 engaged.
    clutch_left : int
        Left clutch digital output, 0 released / 1 engaged.

    """

    V_right_V: float
    V_left_V: float
    clutch_right: int
    clutch_left: int


#: Both sides de-energised, both clutches released.
SAFE_COMMAND = SideCommand(0.0, 0.0, 0, 0)

TIME_TOLERANCE_S = 1e-6
"""Rule (g) compares stamps to the microsecond (stamps taken in s as floats from ns)."""


class SafetyResult(NamedTuple):
    """
    Outcome of :meth:`SafetyStage.apply`.

    Attributes
    ----------
    command : SideCommand
        The command as applied to the hardware.
    saturated : bool
        An engaged side's voltage was clipped to ``[V_min, V_max]``.
    slew_limited : bool
        An engaged side's voltage change was clipped to ``dV_max``.
    fault : str or None
        What was wrong on this sample (the latched trip reason while tripped), or None.

    """

    command: SideCommand
    saturated: bool
    slew_limited: bool
    fault: Optional[str]


def _digital(d, name: str):
    """Return ``(output, fault)``: a clutch request as 0 / 1, and the refusal's text or None."""
    t = type(d)
    if (t is int or t is bool or t is float) and (d == 1 or d == 0):
        return (1 if d else 0), None
    out = _digital_slow(d)
    if out is None:
        return 0, f'{name} output {d!r} is not 0 or 1, treated as released'
    return out, None


def _digital_slow(d) -> Optional[int]:
    """Return 0/1 for a numeric 0/1 of any numeric type, None for anything else."""
    kind = getattr(getattr(d, 'dtype', None), 'kind', '')
    if isinstance(d, bool) or isinstance(d, numbers.Real) or kind == 'b':
        try:
            if d == 1:
                return 1
            if d == 0:
                return 0
        except (TypeError, ValueError):
            return None
    return None


def _as_float(x) -> float:
    """Return ``float(x)``, or NaN if ``x`` is not a real number."""
    if type(x) is float:
        return x
    if isinstance(x, (str, bytes)):
        return math.nan
    try:
        return float(x)
    except (TypeError, ValueError, OverflowError):
        return math.nan


def _clamp_side(v: float, prev: float, lo: float, hi: float, dv: float):
    """
    Saturate one engaged side's voltage, then limit its slew from ``prev``.

    Returns ``(v, saturated, slew_limited)``; a rise from 0 V towards a driver minimum
    ``V_min > dV_max`` steps straight to ``V_min``.
    """
    saturated = slew_limited = False
    if v > hi:
        v, saturated = hi, True
    elif v < lo:
        v, saturated = lo, True
    if v - prev > dv:
        v, slew_limited = prev + dv, True
    elif prev - v > dv:
        v, slew_limited = prev - dv, True
    if v < lo:
        v = lo
    return v, saturated, slew_limited


class SafetyStage:
    """
    Enforce the limits on every command sent to the joint (see the module docstring).

    Parameters
    ----------
    limits : SafetyLimits
        Limits to enforce; defaults to ``SafetyLimits()``.

    Raises
    ------
    ValueError
        If ``limits`` is not a :class:`SafetyLimits`.

    """

    __slots__ = ('_limits', '_v_lo', '_v_hi', '_dv', '_th_lo', '_th_hi', '_previous',
                 '_tripped', '_engaged_s')

    def __init__(self, limits: SafetyLimits = None):
        if limits is None:
            limits = SafetyLimits()
        if not isinstance(limits, SafetyLimits):
            raise ValueError(f'limits must be a SafetyLimits, got {type(limits).__name__}')
        self._limits = limits
        self._v_lo = limits.V_min_V
        self._v_hi = limits.V_max_V
        self._dv = limits.dV_max_V
        self._th_lo = limits.theta_min_rad
        self._th_hi = limits.theta_max_rad
        self._previous = SAFE_COMMAND
        self._tripped: Optional[str] = None
        self._engaged_s = [-math.inf, -math.inf]    # when each clutch last engaged (rule (g))

    @property
    def limits(self) -> SafetyLimits:
        """Return the limits enforced by this stage."""
        return self._limits

    @property
    def previous(self) -> SideCommand:
        """Return the last applied command (``SAFE_COMMAND`` before the first one)."""
        return self._previous

    @property
    def tripped(self) -> Optional[str]:
        """Return the reason of the latched safe state, or None when not tripped."""
        return self._tripped

    def trip(self, reason: str):
        """
        Latch the safe state from outside (for example on a non-finite reference).

        The next :meth:`apply` outputs ``SAFE_COMMAND`` until :meth:`reset`, and the slew
        reference (:attr:`previous`) becomes the safe state at once: it is what goes out from
        now on, whether or not :meth:`apply` is called again before the reset. A trip that is
        already latched keeps its first reason.

        Parameters
        ----------
        reason : str
            Cause, reported as the fault of every sample until the reset.

        """
        if self._tripped is None:
            self._tripped = str(reason)
        self._previous = SAFE_COMMAND

    def reset(self):
        """
        Clear the latch; the slew reference :attr:`previous` stays what went out last.

        After a trip that is the safe state (0 V, :meth:`trip` made it so), so the muscles
        ramp up from 0 V again.  A reset without a trip changes nothing: it does not make
        the output jump (a slew reference dropped to 0 V under an energised muscle would let
        the next sample step down by more than ``dV_max``).
        """
        self._tripped = None

    def _safe(self, reason: str) -> SafetyResult:
        self.trip(reason)
        self._previous = SAFE_COMMAND
        return SafetyResult(SAFE_COMMAND, False, False, self._tripped)

    def apply(self, cmd: SideCommand, theta_rad: float,
              t_s: Optional[float] = None) -> SafetyResult:
        """
        Turn a requested command into the command applied to the hardware.

        Parameters
        ----------
        cmd : SideCommand
            Requested voltages (V) and clutch outputs.
        theta_rad : float
            Measured joint angle in rad (the observable in ``limits.observable_unit``).
        t_s : float, optional
            Time of the command in s (the stamp of the joint sample it answers), never going
            back between calls: turns on rule (g) when the limits have ``tau_eng_s`` or
            ``tau_cool_s``.  None: no clutch timing.

        Returns
        -------
        SafetyResult
            The applied command, the saturation / slew flags and the fault (if any).

        Raises
        ------
        ValueError
            If ``cmd`` is not a :class:`SideCommand` (a programming error, not a runtime
            fault).

        """
        if type(cmd) is not SideCommand and not isinstance(cmd, SideCommand):
            raise ValueError(f'cmd must be a SideCommand, got {type(cmd).__name__}')
        if self._tripped is not None:
            return self._safe(self._tripped)
        # (a) non-finite values, joint-angle bounds: latch the safe state
        th = _as_float(theta_rad)
        if not (self._th_lo <= th <= self._th_hi):
            what, unit = self._limits.observable, self._limits.observable_unit
            name = 'theta_rad' if unit == 'rad' else 's_m'
            if th != th or th in (math.inf, -math.inf):
                return self._safe(f'non-finite {what} {name}={theta_rad!r}')
            return self._safe(f'{what} {name}={th!r} outside '
                              f'[{self._th_lo!r}, {self._th_hi!r}] {unit}')
        vr = _as_float(cmd.V_right_V)
        vl = _as_float(cmd.V_left_V)
        if not (math.isfinite(vr) and math.isfinite(vl)):
            name = 'V_right_V' if not math.isfinite(vr) else 'V_left_V'
            return self._safe(f'non-finite voltage {name}={getattr(cmd, name)!r}')
        # (b) digital outputs exactly 0 or 1
        cr, fault = _digital(cmd.clutch_right, 'clutch_right')
        cl, msg = _digital(cmd.clutch_left, 'clutch_left')
        if msg is not None:
            fault = msg if fault is None else f'{fault}; {msg}'
        # (c) never both clutches
        if cr and cl:
            cr = cl = 0
            msg = 'both clutches requested, both released'
            fault = msg if fault is None else f'{fault}; {msg}'
        prev = self._previous
        hot_r, hot_l = cr, cl           # sides that may carry voltage
        if t_s is not None and (cr or cl) and self._limits.timed:
            cr, cl, hot_r, hot_l, msg = self._sequence(cr, cl, vr, vl, prev, t_s)
            if msg is not None:
                fault = msg if fault is None else f'{fault}; {msg}'
        # (d) no voltage on a released side (immediate); (f) slew, then (e) saturation
        lo, hi, dv = self._v_lo, self._v_hi, self._dv
        vr, sat_r, slew_r = (_clamp_side(vr, prev[0], lo, hi, dv) if hot_r
                             else (0.0, False, False))
        vl, sat_l, slew_l = (_clamp_side(vl, prev[1], lo, hi, dv) if hot_l
                             else (0.0, False, False))
        saturated, slew_limited = sat_r or sat_l, slew_r or slew_l
        out = SideCommand(vr, vl, cr, cl)
        self._previous = out
        return SafetyResult(out, saturated, slew_limited, fault)

    def _sequence(self, cr: int, cl: int, vr: float, vl: float, prev: SideCommand, t_s: float):
        """
        Rule (g): return ``(cr, cl, hot_r, hot_l, fault)`` for the clutch outputs ``cr, cl``.

        ``hot_*`` tells whether a side may carry voltage (engaged for ``tau_eng`` at least);
        the fault names a refused switch, or a voltage asked on a side engaged too recently.
        """
        limits, engaged = self._limits, self._engaged_s
        fault = None
        for i, (on, was) in enumerate(((cr, prev.clutch_right), (cl, prev.clutch_left))):
            if on and not was:               # an engagement
                since_other_s = t_s - engaged[1 - i]
                wait_s = limits.tau_eng_s + limits.tau_cool_s
                if since_other_s < wait_s - TIME_TOLERANCE_S:
                    side = ('right', 'left')[i]
                    return 0, 0, 0, 0, (
                        f'{side} clutch engaged {1e3 * since_other_s:.1f} ms after the other '
                        f'side (< tau_eng + tau_cool = {1e3 * wait_s:.1f} ms): both released')
                engaged[i] = t_s
        young = [on and t_s - engaged[i] < limits.tau_eng_s - TIME_TOLERANCE_S
                 for i, on in enumerate((cr, cl))]
        if (young[0] and vr != 0.0) or (young[1] and vl != 0.0):
            fault = (f'voltage asked on a clutch engaged for less than tau_eng = '
                     f'{1e3 * limits.tau_eng_s:.1f} ms: 0 V')
        return cr, cl, cr and not young[0], cl and not young[1], fault
