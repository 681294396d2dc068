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
The device's own limits on what it drives (defence in depth: the device never trusts the host).

:class:`OutputGuard` runs once per device period on the command in force and returns the
outputs the device drives, ``(V_R, V_L, D_R, D_L)`` (volts, clutch outputs).  With ``V`` the
driven voltage of a side in the previous period, ``a`` the number of consecutive periods its
clutch has been driven engaged before this one and ``u`` the command's voltage of that side:

1. a command with both clutches engaged, with ``u > V_max``, with ``u > 0`` on a released
   clutch, with ``u > 0`` on a clutch with ``a < n_eng`` (``tau_eng`` in the device's own
   periods), or with ``u - V > dV_trip`` is a **violation**: it is not applied, the guard
   **latches** (both muscles 0 V, both clutches released, status ``LIMIT``) until
   :meth:`OutputGuard.clear` (an authenticated CLEAR_FAULTS at 0 V);
2. otherwise the driven voltage follows the command, rises by at most ``dV_max`` per period
   (``V' = min(u, V + dV_max)``) and falls at once (``V' = u`` for ``u < V``: de-energising is
   always safe, and the host's safe state is a jump to 0 V); the clutches follow the command.

So by construction, in every period: the driven voltage rises by at most ``dV_max``, both
clutches are never driven, and a muscle has a voltage only on a clutch driven engaged for at
least ``n_eng`` periods.

Why ``dV_trip`` and not ``dV_max`` as the trip threshold: the host's slew bound holds between
the commands it *sends* (``|u_k - u_{k-1}| <= dV_max`` per sample), not between what the device
*receives* in consecutive periods.  A lost datagram, or one that arrives a period late (two in
the next period, of which only the last counts), makes the command in force jump by ``2
dV_max``; n missing periods in a row, ``(n + 1) dV_max``.  The slew limiter keeps the driven
voltage within ``dV_max`` of a legitimate command stream whatever the pattern of single losses
(``u - V <= 2 dV_max`` after any isolated loss).  A host that stalls and then sends what it
owed in a burst (n commands in one period) makes it ``(n + 1) dV_max``: a 10 ms stall of a
loaded Linux host at 1 kHz is 11 ``dV_max``, and tripping on it would latch the rig for
nothing, since the slew limiter bounds what is driven anyway.  So ``dV_trip = 50 dV_max``
(1000 V at the defaults): it never trips on a legitimate stream with isolated losses,
tolerates 49 consecutive missing periods in a full-slew ramp, and still trips at once on a
command far from what is driven (a host that lost track of the device: 0 -> 3000 V).  A host
that resumes after the outputs went off (watchdog, a deactivate, a restart) trips on the
clutch rule anyway: the clutch it commands was released, so it is younger than ``tau_eng``.
``tau_eng`` of the device is shorter than the host's (default 20 ms against the scheduler's
30 ms) by a margin for the arrival jitter and losses of the engaging and the energising
commands.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Optional

from hasel_ssm_ros import limits as lim

SAFE_OUTPUTS = (0.0, 0.0, 0, 0)
"""0 V on both muscles, both clutches released."""

DV_TRIP_FACTOR = 50.0
"""Default ``dV_trip`` in units of ``dV_max``."""


@dataclass(frozen=True)
class DeviceLimits:
    """
    The device's limits (constructor arguments of a device; reported in its INFO).

    Parameters
    ----------
    V_max_V : float
        Highest voltage driven ``V_max`` in V, in (0, 8000].
    dV_max_V : float
        Largest rise of a driven voltage per device period ``dV_max`` in V, > 0.
    dV_trip_V : float, optional
        A command more than this above the driven voltage is a violation, in V, >= dV_max
        (default ``50 dV_max``, at most 8000 V).
    tau_eng_periods : int
        Periods a clutch must have been driven engaged before its muscle gets a voltage
        (``n_eng``, the device's ``tau_eng`` over its period), >= 0.

    """

    V_max_V: float = lim.V_MAX_V
    dV_max_V: float = lim.DV_MAX_V
    dV_trip_V: Optional[float] = None
    tau_eng_periods: int = 20

    def __post_init__(self):
        """Validate the fields; fill the default ``dV_trip_V``."""
        for name in ('V_max_V', 'dV_max_V'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be a finite number > 0, got {v!r}')
        if self.V_max_V > lim.V_MAX_V:
            raise ValueError(f'V_max_V={self.V_max_V!r} above the protocol range '
                             f'{lim.V_MAX_V:g} V')
        trip = self.dV_trip_V
        if trip is None:
            trip = min(DV_TRIP_FACTOR * self.dV_max_V, lim.V_MAX_V)
            object.__setattr__(self, 'dV_trip_V', float(trip))
        if not (isinstance(trip, (int, float)) and math.isfinite(trip)
                and self.dV_max_V <= trip <= lim.V_MAX_V):
            raise ValueError(f'dV_trip_V must be in [dV_max_V, {lim.V_MAX_V:g}] V, got '
                             f'{trip!r}')
        n = self.tau_eng_periods
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise ValueError(f'tau_eng_periods must be an int >= 0, got {n!r}')


class OutputGuard:
    """
    What the device drives, one period per :meth:`step`, under :class:`DeviceLimits`.

    Parameters
    ----------
    limits : DeviceLimits
        The device's limits.

    Attributes
    ----------
    violation : str or None
        The latched violation (one line), None when not latched.
    n_violations : int
        Violations since construction.

    """

    def __init__(self, limits: DeviceLimits):
        if not isinstance(limits, DeviceLimits):
            raise ValueError(f'limits must be a DeviceLimits, got {type(limits).__name__}')
        self.limits = limits
        self._driven = SAFE_OUTPUTS
        self._age = [0, 0]
        self.violation: Optional[str] = None
        self.n_violations = 0

    @property
    def driven(self) -> tuple:
        """Return the outputs of the last period, ``(V_right_V, V_left_V, c_right, c_left)``."""
        return self._driven

    @property
    def engaged_periods(self) -> tuple:
        """Return how many consecutive periods each clutch has been driven engaged (R, L)."""
        return tuple(self._age)

    @property
    def safe(self) -> bool:
        """Return True if the last period drove the safe state (0 V, clutches released)."""
        return self._driven == SAFE_OUTPUTS

    def check(self, outputs: tuple) -> Optional[str]:
        """
        Return why ``outputs`` would break the limits in the next period, or None.

        Parameters
        ----------
        outputs : tuple
            A command's ``(V_right_V, V_left_V, clutch_right, clutch_left)``.

        """
        lim_ = self.limits
        if outputs[2] and outputs[3]:
            return 'both clutches engaged'
        for i, side in ((0, 'right'), (1, 'left')):
            u = outputs[i]
            if not (u >= 0.0 and math.isfinite(u)):       # NaN or negative
                return f'V_{side}_V={u!r} is not a voltage >= 0'
            if u > lim_.V_max_V:
                return f'V_{side}_V {u:g} V above V_max_V {lim_.V_max_V:g} V'
            if u > 0.0:
                if not outputs[2 + i]:
                    return f'V_{side}_V {u:g} V on the released {side} clutch'
                if self._age[i] < lim_.tau_eng_periods:
                    return (f'V_{side}_V {u:g} V on a {side} clutch engaged for '
                            f'{self._age[i]} periods (tau_eng {lim_.tau_eng_periods} periods)')
            rise = u - self._driven[i]
            if rise > lim_.dV_trip_V:
                return (f'V_{side}_V {u:g} V is {rise:g} V above the driven '
                        f'{self._driven[i]:g} V (dV_trip_V {lim_.dV_trip_V:g} V)')
        return None

    def step(self, outputs: Optional[tuple]) -> tuple:
        """
        Compute one period; return the outputs driven in it.

        Parameters
        ----------
        outputs : tuple or None
            The command in force ``(V_right_V, V_left_V, clutch_right, clutch_left)``, or
            None when the device's other gates (watchdog, e-stop, over-voltage, no command)
            hold the outputs off.

        Returns
        -------
        tuple
            The driven ``(V_right_V, V_left_V, clutch_right, clutch_left)``:
            :data:`SAFE_OUTPUTS` when latched or off.

        """
        if outputs is not None and self.violation is None:
            why = self.check(outputs)
            if why is not None:
                self.violation = why
                self.n_violations += 1
        if outputs is None or self.violation is not None:
            self._driven = SAFE_OUTPUTS
            self._age = [0, 0]
            return SAFE_OUTPUTS
        dv = self.limits.dV_max_V
        prev = self._driven
        volts = [u if u <= v else min(u, v + dv) for u, v in zip(outputs[:2], prev[:2])]
        clutch = (int(outputs[2]), int(outputs[3]))
        self._age = [a + 1 if c else 0 for a, c in zip(self._age, clutch)]
        self._driven = (float(volts[0]), float(volts[1])) + clutch
        return self._driven

    def clear(self) -> bool:
        """
        Clear a latched violation (the device's CLEAR_FAULTS at 0 V); return True if one was.

        The outputs are safe while latched, so clearing never energises anything: the next
        command is checked against 0 V and released clutches.
        """
        was = self.violation is not None
        self.violation = None
        return was
