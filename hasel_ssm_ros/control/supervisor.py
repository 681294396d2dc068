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
``tick``, all with the caller's node clock in s (``use_sim_time`` may make it the simulated
time), and the tick also with a steady clock in s.  It decides what goes out to the plant:
every method that may change the output returns the command to publish now (or None), and
the caller publishes exactly that.  The last command handed out is the slew reference of
each muscle (:attr:`Supervisor.published`): every trip, safe-state repeat and reset makes it
the safe state, so no command rises by more than ``dV_max`` over the previous published one.

* before it has seen a joint state and a request it outputs the safe state (0 V on both
  muscles, both clutches released); not a fault, nothing to reset;
* a joint state older than ``joint_state_timeout_s``, controller requests older than
  ``command_timeout_s``, a non-finite value, the joint angle outside its bounds, an angle jump
  no joint can make (more than ``max_angle_step_rad + max_speed_rad_per_s * dt`` between two
  samples ``dt`` apart: an encoder glitch or a wrong source), a request flood (within the
  last ``flood_window_s``, more than ``2 m + flood_margin`` requests while ``m >= 1`` joint
  samples came, or more than 5 second answers to one sample: a controller answers each
  sample once, so this is a second controller on the topic or a runaway one), a reported
  plant fault, or a node clock that stops (no advance for ``clock_timeout_s`` of steady time:
  a frozen or dead ``/clock``, which would otherwise silence the watchdogs) or goes back,
  **trips** it: the safe state is output from that call on (the next :meth:`tick` hands it
  out at once), the reason is kept, and it latches;
* while it holds the safe state, :meth:`tick` hands it out again every ``safe_repeat_s``
  (steady time);
* leaving the trip needs :meth:`Supervisor.reset` with fresh, sane inputs, a running node
  clock, the safe state handed out since the trip, no plant fault reported within the last
  ``fault_hold_s`` that was not cleared since (:meth:`Supervisor.clear_fault`: the plant said
  all its faults are gone), and a request that asks no voltage (the controllers have seen the
  safe state: a request made before the trip never passes after the reset);
* with clutch timing in its :class:`~hasel_ssm_ros.control.safety.SafetyLimits`
  (``tau_eng_s``, ``tau_cool_s``), each request is clamped by rule (g) of the safety stage on
  its stamp: no voltage on a clutch engaged for less than ``tau_eng`` (after a trip, a hold or
  a reset the clutches are released, so the joint waits the whole ``tau_eng`` again), and no
  engagement of a side sooner than ``tau_eng + tau_cool`` after the other side's (both
  released instead); each such clamp is counted in :attr:`Supervisor.enforced`;
* :meth:`Supervisor.on_link_restart`: the plant's link restarted (the hardware bridge was
  activated again, the device restarted) and the plant drives the safe state whatever was
  published last: it trips unless the last command handed out is the safe state already, so
  the slew restarts from 0 V behind a reset;
* :meth:`Supervisor.hold` (the node's lifecycle: unconfigured or inactive) makes it output
  the safe state as a trip does, with the watchdogs paused (the inputs may stop while it is
  inactive), until :meth:`Supervisor.release`, after which it waits (safe state) for a fresh
  joint state and request as at start; a hold is no fault and does not latch, and a trip
  latches through it (inputs that come while it holds are still checked);
* a message whose stamp lies in the future by more than ``max_stamp_lead_s``, in the past by
  more than its timeout (stale data: a replayed or delayed source), or before the newest one
  already taken, is ignored and counted (not acted on); a source that sends only such
  messages starves the watchdog, which then trips; a second request with the stamp of the
  newest one (a second answer to the same joint sample) is ignored too;
* a request answers the joint sample of its stamp, and none passes before the supervisor has
  checked that sample: one stamped newer than the newest joint sample taken (it came first,
  its sample still queued or in flight: a lagging process takes one message per
  subscription in turn) is **held**, and :meth:`Supervisor.pass_held` hands it out once a
  joint sample at least as new has been taken without a trip.  A sample that trips the
  supervisor drops the requests held for it (the safe state goes out instead); so do a
  trip, a hold or more than :data:`HELD_MAX` held requests (the oldest, counted as
  ignored).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
from typing import Any, Dict, List, Optional, Tuple

from hasel_ssm_ros import limits as lim
from hasel_ssm_ros.control.safety import SAFE_COMMAND, SafetyLimits, SafetyStage, SideCommand

WAITING = 'WAITING'
RUNNING = 'RUNNING'
TRIPPED = 'TRIPPED'
INACTIVE = 'INACTIVE'
INTERLOCK = 'INTERLOCK'
"""The safety supervisor's diagnostics ``state`` while only the no-model interlock holds
(:class:`ModelInterlock`; the core's own state is then ``INACTIVE``, a hold)."""
HELD_MAX = 10
"""Most requests held for a joint sample not taken yet (a subscription's keep-last depth)."""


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
        (encoder noise and quantisation must stay below it); generally the observable's
        largest step in its unit (m for a single muscle's stroke, see
        :class:`~hasel_ssm_ros.control.safety.SafetyLimits`).
    max_speed_rad_per_s : float
        Fastest the joint can move, in rad/s (the observable's unit per s): two samples
        ``dt`` apart may differ by ``max_angle_step_rad + max_speed_rad_per_s * dt``; more
        trips the supervisor.
    flood_window_s : float
        Window in s of the flood check.
    flood_margin : int
        Requests tolerated beyond twice the joint samples within the window (a stalled
        process delivers its queues, 10 messages each, in a burst).
    clock_timeout_s : float
        Steady time in s the node clock may stand still before the supervisor trips (a
        frozen or dead ``/clock`` under ``use_sim_time``).
    safe_repeat_s : float
        Steady time in s between two repeats of the safe state while it holds.
    fault_hold_s : float
        A reported plant fault counts as still there for this long in s (node clock) unless
        the plant clears it; a reset is refused meanwhile.  The plants repeat a lasting fault
        every 100 ms, so it must exceed that.

    """

    joint_state_timeout_s: float = 0.01
    command_timeout_s: float = 0.01
    max_stamp_lead_s: float = 0.01
    max_angle_step_rad: float = 0.02
    max_speed_rad_per_s: float = lim.MAX_SPEED_RAD_PER_S
    flood_window_s: float = 0.02
    flood_margin: int = 15
    clock_timeout_s: float = 0.05
    safe_repeat_s: float = 0.01
    fault_hold_s: float = 0.25

    def __post_init__(self):
        """Refuse non-positive or non-finite limits, naming the field."""
        for name in ('joint_state_timeout_s', 'command_timeout_s', 'max_stamp_lead_s',
                     'max_angle_step_rad', 'max_speed_rad_per_s', 'flood_window_s',
                     'clock_timeout_s', 'safe_repeat_s', 'fault_hold_s'):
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
        self.enforced: Dict[str, int] = {}   # requests clamped by the clutch sequence
        self.trip_reason: Optional[str] = None
        self.trip_time_s: Optional[float] = None
        self._theta: Optional[float] = None
        self._joint_rx_s: Optional[float] = None
        self._joint_stamp_s = -math.inf
        self._request_rx_s: Optional[float] = None
        self._request_stamp_s = -math.inf
        self._request_cmd: Optional[SideCommand] = None   # the newest request taken
        self._fault: Optional[Tuple[str, float]] = None   # (plant fault, node s last reported)
        self._joint_arrivals = deque()       # arrival times (s) within the flood window
        self._request_arrivals = deque()
        self._duplicates = deque()           # arrival times of second answers to a sample
        self._held = deque()                 # (cmd, stamp_s, tag): answers to untaken samples
        self._published: Optional[SideCommand] = None   # the last command handed out
        self._safe_out_s: Optional[float] = None  # steady time the safe state last went out
        self._clock: Optional[Tuple[float, float]] = None  # (node s, steady s) at the last tick
        self._stalled_s = 0.0                # steady time the ticks saw the node clock still
        self.hold_reason: Optional[str] = None

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> str:
        """Return ``WAITING``, ``RUNNING``, ``TRIPPED`` or ``INACTIVE`` (held)."""
        if self.trip_reason is not None:
            return TRIPPED
        if self.hold_reason is not None:
            return INACTIVE
        if self._joint_rx_s is None or self._request_rx_s is None:
            return WAITING
        return RUNNING

    @property
    def published(self) -> SideCommand:
        """Return the last command handed out for the plant (the slew reference)."""
        return SAFE_COMMAND if self._published is None else self._published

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
        self._held.clear()

    def hold(self, reason: str):
        """
        Output the safe state until :meth:`release` (not a fault); call :meth:`tick` next.

        Parameters
        ----------
        reason : str
            Why (e.g. the lifecycle state), kept in :attr:`hold_reason`.

        """
        self.hold_reason = reason
        self.stage.trip(reason)          # the slew reference is the safe state from now on
        self._held.clear()

    def release(self):
        """Leave the hold: WAITING until a fresh joint state and request (a trip latches)."""
        self.hold_reason = None
        if self.trip_reason is None:     # the muscles ramp up from 0 V (a trip stays latched)
            self.stage.reset()
        self._joint_rx_s = None          # the watchdogs re-arm on inputs taken after this
        self._request_rx_s = None
        self._clock = None               # the clock check restarts from the next tick
        self._stalled_s = 0.0

    def _out(self, cmd: SideCommand) -> SideCommand:
        """Hand ``cmd`` out for publication: it becomes the slew reference."""
        self._published = cmd
        return cmd

    # ------------------------------------------------------------------ inputs
    def on_joint_state(self, theta_rad: float, stamp_s: float, now_s: float) -> bool:
        """
        Take one joint-state sample; return False if it was ignored.

        A non-finite or out-of-bounds angle trips the supervisor (the sample is taken); call
        :meth:`tick` next so that the safe state goes out at once.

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
        what, unit = self.limits.observable, self.limits.observable_unit
        fmt = '.4f' if unit == 'rad' else '.6f'
        if not math.isfinite(theta_rad):
            self.trip(f'non-finite {what} {theta_rad!r}', now_s)
        elif not self.limits.theta_min_rad <= theta_rad <= self.limits.theta_max_rad:
            self.trip(f'{what} {theta_rad:{fmt}} {unit} outside [{self.limits.theta_min_rad}, '
                      f'{self.limits.theta_max_rad}]', now_s)
        elif theta_prev is not None and math.isfinite(theta_prev):
            step = abs(theta_rad - theta_prev)
            allowed = w.max_angle_step_rad + w.max_speed_rad_per_s * dt_s
            if step > allowed:
                self.trip(f'{what} jumped {step:{fmt}} {unit} in {1e3 * dt_s:.1f} ms '
                          f'(> {allowed:{fmt}} {unit})', now_s)
        return True

    def on_request(self, cmd: SideCommand, stamp_s: float, now_s: float,
                   tag: Any = None) -> Optional[SideCommand]:
        """
        Take one controller request; return the command to publish, or None.

        Parameters
        ----------
        cmd : SideCommand
            Requested voltages and clutch outputs.
        stamp_s : float
            Its stamp (the joint sample it answers) in s.
        now_s : float
            Reception time in s.
        tag : object, optional
            Given back with the command by :meth:`pass_held` if the request is held (the node
            keeps the request's header stamp and ramp gains in it).

        Returns
        -------
        SideCommand or None
            The safe state while waiting or tripped, else the clamped request (slewed from
            :attr:`published`); None for an ignored request and for one held until its joint
            sample is taken (nothing to publish now; see :meth:`pass_held`).

        """
        if not math.isfinite(stamp_s) or stamp_s > now_s + self.watchdog.max_stamp_lead_s:
            self._ignore('request stamped in the future')
            return None
        if stamp_s < now_s - self.watchdog.command_timeout_s:
            self._ignore('request stamped too far in the past')
            return None
        if stamp_s < self._request_stamp_s:
            self._ignore('request older than the newest')
            return None
        self._check_flood(now_s)
        if stamp_s == self._request_stamp_s:
            self._ignore('second request for one joint sample')
            n = _count_recent(self._duplicates, now_s, self.watchdog.flood_window_s,
                              arrived=True)
            if n > 5:       # one controller answers a sample once: several are at work
                self.trip(f'request flood: {n + 1} requests answer one joint sample', now_s)
            return None
        self._request_stamp_s = stamp_s
        self._request_rx_s = now_s
        self._request_cmd = cmd
        if self.hold_reason is None:
            self._check_watchdogs(now_s)
        if self.state != RUNNING:
            return self._out(SAFE_COMMAND)
        if stamp_s > self._joint_stamp_s:        # its joint sample is not checked yet
            self._held.append((cmd, stamp_s, tag))
            if len(self._held) > HELD_MAX:
                self._held.popleft()
                self._ignore('request whose joint sample never came')
            return None
        return self._apply(cmd, stamp_s, now_s)

    def _apply(self, cmd: SideCommand, stamp_s: float, now_s: float) -> SideCommand:
        """Clamp and slew a request of a checked sample; hand it out (a stage trip latches)."""
        result = self.stage.apply(cmd, self._theta, stamp_s)
        if self.stage.tripped is not None:
            self.trip(self.stage.tripped, now_s)
        elif result.fault is not None and 'tau_' in result.fault:
            key = ('switch before tau_eng + tau_cool' if 'released' in result.fault
                   else 'voltage before tau_eng')
            self.enforced[key] = self.enforced.get(key, 0) + 1
        return self._out(result.command)

    def pass_held(self, now_s: float) -> List[Tuple[SideCommand, float, Any]]:
        """
        Hand out the held requests whose joint sample has now been taken and checked.

        Call it after :meth:`on_joint_state` (and before :meth:`tick`).  While the supervisor
        is not running (a trip, a hold) the held requests are dropped: the safe state goes
        out instead.  A held request that has gone stale is ignored and counted.

        Parameters
        ----------
        now_s : float
            Node-clock time in s.

        Returns
        -------
        list of (SideCommand, float, object)
            In stamp order: the command to publish (clamped and slewed as by
            :meth:`on_request`), the request's stamp in s and its ``tag``.

        """
        out = []
        while self._held and self._held[0][1] <= self._joint_stamp_s:
            cmd, stamp_s, tag = self._held.popleft()
            if self.state != RUNNING:
                break
            if stamp_s < now_s - self.watchdog.command_timeout_s:
                self._ignore('request stamped too far in the past')
                continue
            out.append((self._apply(cmd, stamp_s, now_s), stamp_s, tag))
        if self.state != RUNNING:
            self._held.clear()
        return out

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
        Trip on a fault the plant or the hardware reported; call :meth:`tick` next.

        Parameters
        ----------
        reason : str
            The plant's fault description.
        now_s : float
            Time in s.

        """
        self._fault = (reason, now_s)
        self.trip(f'plant fault: {reason}', now_s)

    def clear_fault(self):
        """Take the plant's all clear: a reset need not wait ``fault_hold_s`` any more."""
        self._fault = None

    def on_link_restart(self, reason: str, now_s: float) -> bool:
        """
        Take a restart of the plant's link (the plant is at the safe state); True if it trips.

        It trips (call :meth:`tick` next) unless the last command handed out is the safe state:
        the plant no longer drives what was published, so the slew must restart from 0 V, and
        only a reset (with the request at 0 V) lets commands pass again.

        Parameters
        ----------
        reason : str
            What the plant said.
        now_s : float
            Time in s.

        """
        if self._published is None or self._published == SAFE_COMMAND:
            return False
        self.trip(f'plant fault: {reason} (the plant is at the safe state, not at the last '
                  'command)', now_s)
        return True

    def _check_watchdogs(self, now_s: float):
        w = self.watchdog
        for rx_s, timeout_s, what in ((self._joint_rx_s, w.joint_state_timeout_s,
                                       'joint state'),
                                      (self._request_rx_s, w.command_timeout_s,
                                       'controller commands')):
            if self.trip_reason is not None or rx_s is None:
                continue
            age_s = now_s - rx_s
            if age_s > timeout_s:
                self.trip(f'{what} stale ({1e3 * age_s:.1f} ms > {1e3 * timeout_s:.1f} ms)',
                          now_s)
            elif age_s < 0.0:         # the clock went back: the watchdog would be blind
                self.trip(f'node clock went back by {-1e3 * age_s:.1f} ms before the last '
                          f'{what}', now_s)

    def _check_clock(self, now_s: float, steady_s: float):
        """
        Trip if the node clock goes back, or stands still while the supervisor runs on.

        The stand-still is the steady time of the ticks that saw no advance, each tick
        counting for at most a fifth of ``clock_timeout_s``: a process that was starved
        (every clock of the graph paused with it) is not taken for a frozen ``/clock``; a
        supervisor that runs and ticks while the clock stands still is.
        """
        clock = self._clock
        self._clock = (now_s, steady_s)
        if clock is None or self.state == WAITING:     # not armed before both inputs came
            self._stalled_s = 0.0
            return
        node0_s, steady0_s = clock
        if now_s > node0_s:
            self._stalled_s = 0.0
        elif now_s < node0_s:
            self.trip(f'node clock went back by {1e3 * (node0_s - now_s):.1f} ms', now_s)
        else:
            cap_s = 0.2 * self.watchdog.clock_timeout_s
            self._stalled_s += min(max(steady_s - steady0_s, 0.0), cap_s)
            if self._stalled_s > self.watchdog.clock_timeout_s:
                self.trip(f'node clock stopped: no advance in {1e3 * self._stalled_s:.1f} ms '
                          f'of steady time (> {1e3 * self.watchdog.clock_timeout_s:.1f} ms; '
                          'is /clock frozen or dead?)', now_s)

    def _clock_stopped(self, now_s: float) -> bool:
        if self._clock is None:
            return False
        return now_s <= self._clock[0] and self._stalled_s > self.watchdog.clock_timeout_s

    def tick(self, now_s: float, steady_s: Optional[float] = None) -> Optional[SideCommand]:
        """
        Check the watchdogs (and the node clock); return the command to publish now, if any.

        Call it periodically on a steady timer (the node's, e.g. every 1 ms), and right after
        :meth:`on_joint_state` and :meth:`report_fault`.

        Parameters
        ----------
        now_s : float
            Node-clock time in s.
        steady_s : float, optional
            Steady-clock time in s: arms the check that the node clock advances, and times
            the safe-state repeats (node time without it).

        Returns
        -------
        SideCommand or None
            ``SAFE_COMMAND`` when waiting or tripped and it was not the last command handed
            out, or ``safe_repeat_s`` after the last repeat; else None (the last command
            stands).

        """
        if self.hold_reason is None:
            if steady_s is not None:
                self._check_clock(now_s, steady_s)
            self._check_watchdogs(now_s)
        if self.state == RUNNING:
            self._safe_out_s = None
            return None
        self._held.clear()
        t_s = steady_s if steady_s is not None else now_s
        if self._published != SAFE_COMMAND:
            self._safe_out_s = t_s
            return self._out(SAFE_COMMAND)
        if self._safe_out_s is None:        # it went out in answer to a request: time repeats
            self._safe_out_s = t_s
        elif t_s - self._safe_out_s >= self.watchdog.safe_repeat_s:
            self._safe_out_s = t_s
            return self._out(SAFE_COMMAND)
        return None

    def reset(self, now_s: float, steady_s: Optional[float] = None) -> Tuple[bool, str]:
        """
        Leave the trip if the inputs are fresh and sane; return ``(done, why)``.

        Refused while the inputs are stale or the angle is not sane, while the node clock
        stands still, and before the safe state was handed out after the trip.

        Parameters
        ----------
        now_s : float
            Node-clock time in s.
        steady_s : float, optional
            Steady-clock time in s (refuses a reset while the node clock stands still).

        """
        if self.trip_reason is None:
            return True, 'not tripped'
        w = self.watchdog
        if self._published != SAFE_COMMAND:
            return False, 'the safe state has not gone out yet'
        if steady_s is not None and self._clock_stopped(now_s):
            return False, 'the node clock is not advancing'
        if self._joint_rx_s is None or not 0.0 <= now_s - self._joint_rx_s \
                <= w.joint_state_timeout_s:
            return False, 'no fresh joint state'
        if self._request_rx_s is None or not 0.0 <= now_s - self._request_rx_s \
                <= w.command_timeout_s:
            return False, 'no fresh controller request'
        theta = self._theta
        if not (math.isfinite(theta) and
                self.limits.theta_min_rad <= theta <= self.limits.theta_max_rad):
            return False, (f'{self.limits.observable} {theta!r} '
                           f'{self.limits.observable_unit} is not sane')
        if self._fault is not None and 0.0 <= now_s - self._fault[1] < w.fault_hold_s:
            return False, (f'the plant fault {self._fault[0]!r} is still reported (last '
                           f'{1e3 * (now_s - self._fault[1]):.0f} ms ago)')
        req = self._request_cmd
        if req is not None and not (req.V_right_V == 0.0 and req.V_left_V == 0.0):
            return False, (f'the controllers still ask for voltage ({req.V_right_V!r} V right, '
                           f'{req.V_left_V!r} V left): reset once their request is 0 V (they '
                           'have seen the safe state)')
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


FF_MODES = ('ff', 'ff+fb')
"""Controller modes whose command is built on the feedforward ``V_ff = g^-1(theta_d)``."""
CONTROLLER_MODES = ('', 'fb', 'ff', 'ff+fb', 'open_loop')
"""Values of the supervisor's ``mode`` parameter (``''``: not told, no model interlock)."""
DEFAULT_CONTROLLER_MODE = 'ff+fb'
"""The declared default ``mode`` of ``pi_feedback`` and ``clutch_scheduler``."""


class ModelInterlock:
    """
    The no-model interlock: in an ff mode, hold the safe state while there is no model.

    Without a model the feedforward node sends ``V_ff = 0`` (``model_type ''``); in the modes
    :data:`FF_MODES` the plant would then get a command built on nothing.  The interlock
    starts engaged in those modes (no ``feedforward`` seen yet), lets go when a ``feedforward``
    message names a model, and engages again when one says there is none (the model was
    cleared).  In the other modes it never engages.

    Parameters
    ----------
    mode : str
        The graph's controller mode (one of :data:`CONTROLLER_MODES`).

    """

    def __init__(self, mode: str):
        """Engage in an ff mode; refuse an unknown mode."""
        if mode not in CONTROLLER_MODES:
            raise ValueError(f'parameter mode must be one of {list(CONTROLLER_MODES)}, got '
                             f'{mode!r}')
        self.mode = mode
        self.reason: Optional[str] = (
            f'mode {mode}: no feedforward with a model yet (safe state until feedforward '
            'names a model_type)' if mode in FF_MODES else None)

    @property
    def engaged(self) -> bool:
        """Tell whether the safe state must hold (:attr:`reason` says why)."""
        return self.reason is not None

    def on_feedforward(self, model_type: str) -> bool:
        """
        Take the ``model_type`` of one ``feedforward`` message; return True if the reason changed.

        Parameters
        ----------
        model_type : str
            The message's ``model_type``: ``''`` = the feedforward node has no model.

        """
        if self.mode not in FF_MODES:
            return False
        was = self.reason
        self.reason = None if model_type else (
            f"mode {self.mode}: the feedforward node has no model (model_type '', V_ff = 0): "
            'safe state until it has one')
        return was != self.reason
