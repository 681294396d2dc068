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
Antagonistic clutch state machine (paper, Methods "Antagonistic actuation timing with clutches").

Only one of the two clutches is ever engaged, and only the engaged side receives voltage. A side
switch runs through fixed, sample-exact phases (times are counted in integer samples,
``n = round(tau / T_s)``):

``IDLE``
    No clutch engaged, gain 0 (the start state).
``ENGAGING``
    Both voltages forced to zero, the old clutch released and the target clutch engaged at
    once; lasts ``n_eng`` samples (the mechanical engagement time ``tau_eng``).
``RAMPING``
    The active-side voltage magnitude is multiplied by ``gain = j / n_ramp`` on the ``j``-th
    ramp sample, ``j = 1 .. n_ramp`` (the ramp time ``tau_ramp``).
``ACTIVE``
    Gain 1.

A switch is triggered in ``IDLE`` or ``ACTIVE`` when the requested side is non-zero, differs from
the active side, and the cooldown has expired. The cooldown ``tau_cool`` covers the ``n_cool``
samples right after the last ramp sample; requests during ``ENGAGING``, ``RAMPING`` or the
cooldown are ignored (the request is a level signal, so it is re-evaluated on later samples).
A phase of zero samples is skipped: with ``n_eng = n_ramp = 0`` the trigger sample is already
``ACTIVE`` and the cooldown counts from the next sample.
"""

from dataclasses import dataclass
import enum
import math
import numbers
from typing import NamedTuple

from hasel_ssm_ros.limits import T_S_S, TAU_COOL_S, TAU_ENG_S


class Phase(str, enum.Enum):
    """Phase of the clutch scheduler (compares equal to its name as a string)."""

    IDLE = 'IDLE'
    ENGAGING = 'ENGAGING'
    RAMPING = 'RAMPING'
    ACTIVE = 'ACTIVE'

    def __str__(self) -> str:
        """Return the bare name, as in ROS messages and logs."""
        return self.value


_IDLE = Phase.IDLE
_ENGAGING = Phase.ENGAGING
_RAMPING = Phase.RAMPING
_ACTIVE = Phase.ACTIVE


def _samples(tau_s: float, T_s_s: float) -> int:
    return int(round(tau_s / T_s_s))


@dataclass(frozen=True)
class SchedulerParams:
    """
    Timing of the clutch scheduler, in seconds.

    Parameters
    ----------
    tau_eng_s : float
        Engagement wait ``tau_eng`` in s (both voltages zero, target clutch engaged), >= 0.
    tau_ramp_s : float
        Linear ramp time ``tau_ramp`` in s of the active-side gain from 0 to 1, >= 0.
    tau_cool_s : float
        Cooldown ``tau_cool`` in s after the ramp during which no new switch starts, >= 0.
    T_s_s : float
        Sampling period ``T_s`` in s, > 0; the times are rounded to whole samples.

    Raises
    ------
    ValueError
        If a time is negative or not finite, or ``T_s_s`` is not positive.

    """

    tau_eng_s: float = TAU_ENG_S
    tau_ramp_s: float = 0.05
    tau_cool_s: float = TAU_COOL_S
    T_s_s: float = T_S_S

    def __post_init__(self):
        """Validate the fields."""
        for name in ('tau_eng_s', 'tau_ramp_s', 'tau_cool_s', 'T_s_s'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ValueError(f'{name} must be a number, got {value!r}')
            if not math.isfinite(value):
                raise ValueError(f'{name} must be finite, got {value!r}')
            if value < 0:
                raise ValueError(f'{name} must be >= 0, got {value!r}')
            object.__setattr__(self, name, float(value))
        if not self.T_s_s > 0:
            raise ValueError(f'T_s_s must be > 0, got {self.T_s_s!r}')
        for name in ('tau_eng_s', 'tau_ramp_s', 'tau_cool_s'):
            if not math.isfinite(getattr(self, name) / self.T_s_s):
                raise ValueError(f'{name} / T_s_s does not give a finite number of samples')

    @property
    def n_eng(self) -> int:
        """Return the engagement wait ``tau_eng`` in samples, ``round(tau_eng / T_s)``."""
        return _samples(self.tau_eng_s, self.T_s_s)

    @property
    def n_ramp(self) -> int:
        """Return the ramp length ``tau_ramp`` in samples, ``round(tau_ramp / T_s)``."""
        return _samples(self.tau_ramp_s, self.T_s_s)

    @property
    def n_cool(self) -> int:
        """Return the cooldown ``tau_cool`` in samples, ``round(tau_cool / T_s)``."""
        return _samples(self.tau_cool_s, self.T_s_s)


class SchedulerOutput(NamedTuple):
    """
    Output of one scheduler sample.

    Attributes
    ----------
    phase : Phase
        Current phase.
    active_side : int
        +1 right, -1 left, 0 none (the side whose clutch is engaged or engaging).
    clutch_right : int
        Digital output of the right clutch, 0 released / 1 engaged.
    clutch_left : int
        Digital output of the left clutch, 0 released / 1 engaged.
    gain : float
        Multiplier in [0, 1] for the active side's voltage magnitude.
    hold : bool
        True when the voltages are forced to zero (``IDLE``, ``ENGAGING``); feedback
        controllers freeze their integrators then.

    """

    phase: Phase
    active_side: int
    clutch_right: int
    clutch_left: int
    gain: float
    hold: bool


_OUT_IDLE = SchedulerOutput(_IDLE, 0, 0, 0, 0.0, True)
_OUT_ENGAGING = {1: SchedulerOutput(_ENGAGING, 1, 1, 0, 0.0, True),
                 -1: SchedulerOutput(_ENGAGING, -1, 0, 1, 0.0, True)}
_OUT_ACTIVE = {1: SchedulerOutput(_ACTIVE, 1, 1, 0, 1.0, False),
               -1: SchedulerOutput(_ACTIVE, -1, 0, 1, 1.0, False)}


class ClutchScheduler:
    """
    Sample-exact clutch state machine of the antagonistic joint.

    Parameters
    ----------
    params : SchedulerParams
        Timing; defaults to ``SchedulerParams()``.

    Raises
    ------
    ValueError
        If ``params`` is not a :class:`SchedulerParams`.

    """

    __slots__ = ('_params', '_n_eng', '_n_ramp', '_n_cool', '_phase', '_side', '_k',
                 '_cool_left')

    def __init__(self, params: SchedulerParams = None):
        if params is None:
            params = SchedulerParams()
        if not isinstance(params, SchedulerParams):
            raise ValueError(f'params must be a SchedulerParams, got {type(params).__name__}')
        self._params = params
        self._n_eng = params.n_eng
        self._n_ramp = params.n_ramp
        self._n_cool = params.n_cool
        self.reset()

    @property
    def params(self) -> SchedulerParams:
        """Return the timing parameters."""
        return self._params

    @property
    def phase(self) -> Phase:
        """Return the phase of the last sample (``IDLE`` before the first one)."""
        return self._phase

    @property
    def active_side(self) -> int:
        """Return the side whose clutch is engaged or engaging: +1 right, -1 left, 0 none."""
        return self._side

    @property
    def cooldown_left(self) -> int:
        """Return the cooldown samples left before a new switch is accepted."""
        return self._cool_left

    def reset(self):
        """Return to ``IDLE`` with no clutch engaged and no cooldown."""
        self._phase = _IDLE
        self._side = 0
        self._k = 0
        self._cool_left = 0

    def _settle(self):
        """Leave finished (or zero-length) transient phases."""
        if self._phase is _ENGAGING and self._k >= self._n_eng:
            self._phase = _RAMPING
            self._k = 0
        if self._phase is _RAMPING and self._k >= self._n_ramp:
            self._phase = _ACTIVE
            self._cool_left = self._n_cool

    def step(self, request_side: int) -> SchedulerOutput:
        """
        Advance one sample.

        Parameters
        ----------
        request_side : int
            Requested side: +1 right, -1 left, 0 no preference (keep the current state).

        Returns
        -------
        SchedulerOutput
            Phase, active side, both clutch outputs, gain and hold for this sample.

        Raises
        ------
        ValueError
            If ``request_side`` is not -1, 0 or +1.

        """
        if request_side not in (-1, 0, 1):
            raise ValueError(f'request_side must be -1, 0 or +1, got {request_side!r}')
        phase = self._phase
        if phase is _ENGAGING or phase is _RAMPING:
            self._settle()
            phase = self._phase
        if phase is _ACTIVE or phase is _IDLE:
            if self._cool_left > 0:
                # One cooldown sample (the first ACTIVE sample after the ramp is the first).
                self._cool_left -= 1
            elif request_side and request_side != self._side:
                self._side = 1 if request_side > 0 else -1
                self._phase = _ENGAGING
                self._k = 0
                self._settle()
                phase = self._phase
        if phase is _ENGAGING:
            self._k += 1
            return _OUT_ENGAGING[self._side]
        if phase is _RAMPING:
            k = self._k = self._k + 1
            side = self._side
            if side > 0:
                return SchedulerOutput(_RAMPING, 1, 1, 0, k / self._n_ramp, False)
            return SchedulerOutput(_RAMPING, -1, 0, 1, k / self._n_ramp, False)
        if phase is _ACTIVE:
            return _OUT_ACTIVE[self._side]
        return _OUT_IDLE
