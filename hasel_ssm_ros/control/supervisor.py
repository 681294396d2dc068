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
Watchdogs and the fault latch around the safety stage (the ``safety_supervisor``'s core).

:class:`Supervisor` takes the joint-state samples, the controller's requests and a periodic
``tick``, all with the caller's clock in s (a steady clock on a real rig), and decides what
the plant gets:

* before it has seen a joint state and a request it outputs the safe state (0 V on both
  muscles, both clutches released); not a fault, nothing to reset;
* a joint state older than ``joint_state_timeout_s``, controller requests older than
  ``command_timeout_s``, a non-finite value, the joint angle outside its bounds, an angle jump
  no joint can make (more than ``max_angle_step_rad + max_speed_rad_per_s * dt`` between two
  samples ``dt`` apart: an encoder glitch or a wrong source), a request flood (within the
  last ``flood_window_s``, more than ``2 m + flood_margin`` requests while ``m >= 1`` joint
  samples came, or more than 5 second answers to one sample: a controller answers each
  sample once, so this is a second controller on the topic or a runaway one), or a reported
  plant fault **trips** it: the safe state is output from that call on (so within one tick
  period plus the timeout of the fault), the reason is kept, and it latches;
* leaving the trip needs :meth:`Supervisor.reset` with fresh, sane inputs;
* a message whose stamp lies in the future by more than ``max_stamp_lead_s``, in the past by
  more than its timeout (stale data: a replayed or delayed source), or before the newest one
  already taken, is ignored and counted (not acted on); a source that sends only such
  messages starves the watchdog, which then trips; a second request with the stamp of the
  newest one (a second answer to the same joint sample) is ignored too.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
from typing import Dict, Optional, Tuple

from .safety import SAFE_COMMAND, SafetyLimits, SafetyStage, SideCommand

WAITING = 'WAITING'
RUNNING = 'RUNNING'
TRIPPED = 'TRIPPED'


@dataclass(frozen=True)
class WatchdogLimits:
    """
    Timeouts of the supervisor (s).

    Attributes
    ----------
    joint_state_timeout_s : float
        Longest gap between two joint-state samples before the supervisor trips.
    command_timeout_s : float
        Longest gap between two controller requests before it trips.
    max_stamp_lead_s : float
        A message stamped further in the future than this is ignored.
    max_angle_step_rad : float
        Largest angle change in rad between two consecutive joint samples at ``dt -> 0``
        (encoder noise and quantisation must stay below it).
    max_speed_rad_per_s : float
        Fastest the joint can move, in rad/s: two samples ``dt`` apart may differ by
        ``max_angle_step_rad + max_speed_rad_per_s * dt``; more trips the supervisor.
    flood_window_s : float
        Window in s of the flood check.
    flood_margin : int
        Requests tolerated beyond twice the joint samples within the window (a stalled
        process delivers its queues, 10 messages each, in a burst).

    """

    joint_state_timeout_s: float = 0.01
    command_timeout_s: float = 0.01
    max_stamp_lead_s: float = 0.01
    max_angle_step_rad: float = 0.02
    max_speed_rad_per_s: float = 10.0
    flood_window_s: float = 0.02
    flood_margin: int = 15

    def __post_init__(self):
        """Refuse non-positive or non-finite limits, naming the field."""
        for name in ('joint_state_timeout_s', 'command_timeout_s', 'max_stamp_lead_s',
                     'max_angle_step_rad', 'max_speed_rad_per_s', 'flood_window_s'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f'{name} must be a finite number > 0, got {value!r}')
        n = self.flood_margin
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f'flood_margin must be an integer >= 1, got {n!r}')


class Supervisor:
    """
    Safety stage plus watchdogs and a latch (see the module docstring).

    Parameters
    ----------
    limits : SafetyLimits
        The clamps of :class:`~hasel_ssm_ros.control.safety.SafetyStage`.
    watchdog : WatchdogLimits
        Timeouts.

    """

    def __init__(self, limits: SafetyLimits = SafetyLimits(),
                 watchdog: WatchdogLimits = WatchdogLimits()):
        """Start in ``WAITING`` (safe output)."""
        self.limits = limits
        self.watchdog = watchdog
        self.stage = SafetyStage(limits)
        self.ignored: Dict[str, int] = {}
        self.trip_reason: Optional[str] = None
        self.trip_time_s: Optional[float] = None
        self._theta: Optional[float] = None
        self._joint_rx_s: Optional[float] = None
        self._joint_stamp_s = -math.inf
        self._request_rx_s: Optional[float] = None
        self._request_stamp_s = -math.inf
        self._joint_arrivals = deque()       # arrival times (s) within the flood window
        self._request_arrivals = deque()
        self._duplicates = deque()           # arrival times of second answers to a sample

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> str:
        """Return ``WAITING``, ``RUNNING`` or ``TRIPPED``."""
        if self.trip_reason is not None:
            return TRIPPED
        if self._joint_rx_s is None or self._request_rx_s is None:
            return WAITING
        return RUNNING

    def _ignore(self, why: str):
        self.ignored[why] = self.ignored.get(why, 0) + 1

    def trip(self, reason: str, now_s: float):
        """
        Latch the safe state with a reason (the first reason is kept).

        Parameters
        ----------
        reason : str
            What happened.
        now_s : float
            Time of the trip in s.

        """
        if self.trip_reason is None:
            self.trip_reason = reason
            self.trip_time_s = now_s
            self.stage.trip(reason)

    # ------------------------------------------------------------------ inputs
    def on_joint_state(self, theta_rad: float, stamp_s: float, now_s: float) -> bool:
        """
        Take one joint-state sample; return False if it was ignored.

        A non-finite or out-of-bounds angle trips the supervisor (the sample is taken).

        Parameters
        ----------
        theta_rad : float
            Measured angle in rad.
        stamp_s : float
            Its stamp in s.
        now_s : float
            Reception time in s.

        """
        w = self.watchdog
        if not math.isfinite(stamp_s) or stamp_s > now_s + w.max_stamp_lead_s:
            self._ignore('joint state stamped in the future')
            return False
        if stamp_s < now_s - w.joint_state_timeout_s:
            self._ignore('joint state stamped too far in the past')
            return False
        if stamp_s <= self._joint_stamp_s:
            self._ignore('joint state not newer than the newest')
            return False
        dt_s = stamp_s - self._joint_stamp_s
        theta_prev = self._theta
        self._joint_stamp_s = stamp_s
        self._joint_rx_s = now_s
        _count_recent(self._joint_arrivals, now_s, w.flood_window_s, arrived=True)
        self._theta = theta_rad
        if not math.isfinite(theta_rad):
            self.trip(f'non-finite joint angle {theta_rad!r}', now_s)
        elif not self.limits.theta_min_rad <= theta_rad <= self.limits.theta_max_rad:
            self.trip(f'joint angle {theta_rad:.4f} rad outside [{self.limits.theta_min_rad}, '
                      f'{self.limits.theta_max_rad}]', now_s)
        elif theta_prev is not None and math.isfinite(theta_prev):
            step = abs(theta_rad - theta_prev)
            allowed = w.max_angle_step_rad + w.max_speed_rad_per_s * dt_s
            if step > allowed:
                self.trip(f'joint angle jumped {step:.4f} rad in {1e3 * dt_s:.1f} ms '
                          f'(> {allowed:.4f} rad)', now_s)
        return True

    def on_request(self, cmd: SideCommand, stamp_s: float, now_s: float) -> SideCommand:
        """
        Take one controller request and return the command for the plant.

        Parameters
        ----------
        cmd : SideCommand
            Requested voltages and clutch outputs.
        stamp_s : float
            Its stamp (the joint sample it answers) in s.
        now_s : float
            Reception time in s.

        Returns
        -------
        SideCommand
            The applied command: the safe state while waiting or tripped, else the clamped
            request.  An ignored request returns the previous applied command.

        """
        if not math.isfinite(stamp_s) or stamp_s > now_s + self.watchdog.max_stamp_lead_s:
            self._ignore('request stamped in the future')
            return self.stage.previous
        if stamp_s < now_s - self.watchdog.command_timeout_s:
            self._ignore('request stamped too far in the past')
            return self.stage.previous
        if stamp_s < self._request_stamp_s:
            self._ignore('request older than the newest')
            return self.stage.previous
        self._check_flood(now_s)
        if stamp_s == self._request_stamp_s:
            self._ignore('second request for one joint sample')
            n = _count_recent(self._duplicates, now_s, self.watchdog.flood_window_s,
                              arrived=True)
            if n > 5:       # one controller answers a sample once: several are at work
                self.trip(f'request flood: {n + 1} requests answer one joint sample', now_s)
            return self.stage.previous
        self._request_stamp_s = stamp_s
        self._request_rx_s = now_s
        self.tick(now_s)
        if self.state != RUNNING:
            return self._safe()
        applied = self.stage.apply(cmd, self._theta).command
        if self.stage.tripped is not None:
            self.trip(self.stage.tripped, now_s)
        return applied

    def _check_flood(self, now_s: float):
        """Count a request's arrival; trip if requests outnumber joint samples by far."""
        w = self.watchdog
        n = _count_recent(self._request_arrivals, now_s, w.flood_window_s, arrived=True)
        m = _count_recent(self._joint_arrivals, now_s, w.flood_window_s)
        # no joint samples in the window is the joint watchdog's case, not a flood (a process
        # still connecting, or a stalled one delivering its request queue first)
        if m > 0 and n > 2 * m + w.flood_margin:
            self.trip(f'request flood: {n} requests for {m} joint samples in '
                      f'{1e3 * w.flood_window_s:.0f} ms', now_s)

    def report_fault(self, reason: str, now_s: float):
        """
        Trip on a fault the plant or the hardware reported.

        Parameters
        ----------
        reason : str
            The plant's fault description.
        now_s : float
            Time in s.

        """
        self.trip(f'plant fault: {reason}', now_s)

    def tick(self, now_s: float) -> Optional[SideCommand]:
        """
        Check the watchdogs; return the safe command if the output must be (re)sent as safe.

        Call it periodically (the node's timer, e.g. every 1 ms).

        Parameters
        ----------
        now_s : float
            Time in s.

        Returns
        -------
        SideCommand or None
            ``SAFE_COMMAND`` when waiting or tripped, else None (the last request stands).

        """
        w = self.watchdog
        if self.trip_reason is None and self._joint_rx_s is not None \
                and now_s - self._joint_rx_s > w.joint_state_timeout_s:
            self.trip(f'joint state stale ({1e3 * (now_s - self._joint_rx_s):.1f} ms > '
                      f'{1e3 * w.joint_state_timeout_s:.1f} ms)', now_s)
        if self.trip_reason is None and self._request_rx_s is not None \
                and now_s - self._request_rx_s > w.command_timeout_s:
            self.trip(f'controller commands stale ({1e3 * (now_s - self._request_rx_s):.1f} '
                      f'ms > {1e3 * w.command_timeout_s:.1f} ms)', now_s)
        return self._safe() if self.state != RUNNING else None

    def _safe(self) -> SideCommand:
        if self._theta is not None and math.isfinite(self._theta):
            self.stage.apply(SAFE_COMMAND, self._theta)   # the slew memory becomes 0 V
        return SAFE_COMMAND

    def reset(self, now_s: float) -> Tuple[bool, str]:
        """
        Leave the trip if the inputs are fresh and sane; return ``(done, why)``.

        Parameters
        ----------
        now_s : float
            Time in s.

        """
        if self.trip_reason is None:
            return True, 'not tripped'
        w = self.watchdog
        if self._joint_rx_s is None or now_s - self._joint_rx_s > w.joint_state_timeout_s:
            return False, 'no fresh joint state'
        if self._request_rx_s is None or now_s - self._request_rx_s > w.command_timeout_s:
            return False, 'no fresh controller request'
        theta = self._theta
        if not (math.isfinite(theta) and
                self.limits.theta_min_rad <= theta <= self.limits.theta_max_rad):
            return False, f'joint angle {theta!r} rad is not sane'
        self.trip_reason = None
        self.trip_time_s = None
        self.stage.reset()
        return True, 'reset'


def _count_recent(arrivals: deque, now_s: float, window_s: float, arrived: bool = False) -> int:
    """Note an arrival at ``now_s`` if ``arrived``; drop those older than the window; count."""
    if arrived:
        arrivals.append(now_s)
    while arrivals and arrivals[0] < now_s - window_s:
        arrivals.popleft()
    return len(arrivals)
