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
Joint trajectories a planner sends, interpolated at the loop rate: ``theta_d(t)`` and its rate.

Plain Python (the ``reference`` node feeds it ``trajectory_msgs/JointTrajectory`` points of its
joint, decoded by :func:`hasel_ssm_ros.interfaces.decode_trajectory`).

Interpolation.  The knots are the state the reference is in when the trajectory starts
(``theta_d``, ``theta_d_dot`` at the start time: the motion continues without a jump in angle
or rate) followed by the points at ``start + time_from_start``.  Between two knots the path is
the cubic Hermite polynomial of their angles and rates, so it passes through every point and
its rate is the exact derivative of the angle, continuous at every knot.

* With velocities given (one per point) they are the knots' rates.
* Without, the rates of the interior points are the Fritsch-Carlson (PCHIP) slopes, the same
  shape-preserving rule as the randomized reference family: 0 at a local extremum of the
  points, so the path never overshoots a point between two monotone segments (a plain
  natural spline would, and could leave the joint bounds the points respect), and C1 (a
  piecewise-linear path would make the rate, which a rate-aware feedforward uses, jump at
  every point).  The last point's rate is 0: the hold after it starts without a jump in rate.

After the last point its angle is held with rate 0.

Replacement (as ``joint_trajectory_controller`` does): a new trajectory takes over at its
start time (``header.stamp``, 0 = when it arrives); until then the running one continues.  At
the start it begins from the reference's state at that instant, its points at or before that
instant are dropped, and a trajectory whose last point is already past is refused.  A
trajectory received while another is waiting to start replaces the waiting one.

Refusal.  A trajectory with non-finite values, times not strictly increasing (or negative),
velocities not one per point, or a point or an interpolated path beyond the joint bounds
``[theta_min, theta_max]`` is refused as a whole (:class:`TrajectoryError` names the problem);
the running motion continues unchanged.  So is one the joint cannot follow: with a speed
limit ``theta_dot_max`` (the ``reference`` node's ``max_speed_rad_per_s`` /
``max_speed_m_per_s``, the supervisor's), a point's velocity beyond it, two points closer in
time than the joint can move between them (``|theta_k - theta_k-1| / (t_k - t_k-1)`` beyond
it: say a step to ``theta_max`` in 1 ns), or an interpolated path whose rate (the
``theta_d_dot`` the reference publishes, which a rate-aware feedforward turns into volts)
exceeds it anywhere, from the reference's state at the start on.  A point at
``time_from_start`` 0 is the start itself (the reference jumps to it as to a set point; its
rate is bounded like a set point's).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Optional, Sequence, Tuple

import numpy as np


class TrajectoryError(ValueError):
    """A trajectory refused as a whole; the message names the problem."""


def pchip_slopes(t_s: Sequence[float], theta: Sequence[float], start_rate: float,
                 end_rate: float = 0.0) -> np.ndarray:
    """
    Return the knot rates of a shape-preserving (Fritsch-Carlson) cubic Hermite path.

    Parameters
    ----------
    t_s : sequence of float
        Knot times in s, strictly increasing.
    theta : sequence of float
        Knot angles in rad (or strokes in m).
    start_rate : float
        Rate at the first knot in rad/s.
    end_rate : float, optional
        Rate at the last knot in rad/s (0: the hold after it starts smoothly).

    Returns
    -------
    ndarray
        ``d theta / dt`` at each knot: the harmonic mean of the neighbouring secant slopes,
        weighted by the interval lengths, at interior knots (0 where the secants differ in
        sign or one is 0); the given rates at the ends.

    """
    t = np.asarray(t_s, dtype=float)
    q = np.asarray(theta, dtype=float)
    h = np.diff(t)
    delta = np.diff(q) / h
    m = np.empty(q.size)
    m[0], m[-1] = start_rate, end_rate
    for k in range(1, q.size - 1):
        d0, d1 = delta[k - 1], delta[k]
        if d0 * d1 <= 0.0:
            m[k] = 0.0
        else:
            w0, w1 = 2.0 * h[k] + h[k - 1], h[k] + 2.0 * h[k - 1]
            m[k] = (w0 + w1) * d0 * d1 / (w0 * d1 + w1 * d0)   # (w0 + w1) / (w0/d0 + w1/d1)
    return m


@dataclass(frozen=True)
class HermitePath:
    """
    A piecewise cubic Hermite path through knots ``(t_k, theta_k, theta_dot_k)``.

    Attributes
    ----------
    t_s : ndarray
        Knot times in s (strictly increasing, at least two).
    theta : ndarray
        Knot angles in rad (or m).
    theta_dot : ndarray
        Knot rates in rad/s (or m/s).

    """

    t_s: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray

    @property
    def end_s(self) -> float:
        """Time of the last knot in s (the hold starts there)."""
        return float(self.t_s[-1])

    def sample(self, t: float) -> Tuple[float, float]:
        """
        Return ``(theta_d, theta_d_dot)`` at time ``t`` in s.

        Before the first knot the first knot's state, after the last the last angle held
        with rate 0.
        """
        if t >= self.t_s[-1]:
            return float(self.theta[-1]), 0.0
        if t <= self.t_s[0]:
            return float(self.theta[0]), float(self.theta_dot[0])
        k = int(np.searchsorted(self.t_s, t, side='right')) - 1
        h = float(self.t_s[k + 1] - self.t_s[k])
        s = (t - float(self.t_s[k])) / h
        q0, q1 = float(self.theta[k]), float(self.theta[k + 1])
        m0, m1 = float(self.theta_dot[k]) * h, float(self.theta_dot[k + 1]) * h
        s2, s3 = s * s, s * s * s
        theta = ((2 * s3 - 3 * s2 + 1) * q0 + (s3 - 2 * s2 + s) * m0
                 + (-2 * s3 + 3 * s2) * q1 + (s3 - s2) * m1)
        dtheta = ((6 * s2 - 6 * s) * q0 + (3 * s2 - 4 * s + 1) * m0
                  + (-6 * s2 + 6 * s) * q1 + (3 * s2 - 2 * s) * m1) / h
        return theta, dtheta

    def segment_speed(self, k: int) -> float:
        """
        Return the largest ``|d theta / dt|`` on segment ``k`` (knot ``k`` to ``k + 1``).

        Exact: the derivative is a quadratic in the segment's parameter, so its largest
        magnitude is at an end or at its vertex.
        """
        h = float(self.t_s[k + 1] - self.t_s[k])
        q0, q1 = float(self.theta[k]), float(self.theta[k + 1])
        m0, m1 = float(self.theta_dot[k]) * h, float(self.theta_dot[k + 1]) * h
        a = 2 * q0 + m0 - 2 * q1 + m1
        b = -3 * q0 - 2 * m0 + 3 * q1 - m1
        speeds = [abs(m0), abs(m1)]                # theta'(s) = 3 a s^2 + 2 b s + m0
        if a != 0.0 and 0.0 < -b / (3.0 * a) < 1.0:
            speeds.append(abs(m0 - b * b / (3.0 * a)))
        return max(speeds) / h

    def segment_range(self, k: int) -> Tuple[float, float]:
        """
        Return the lowest and highest angle of segment ``k`` (knot ``k`` to ``k + 1``).

        Exact: the cubic's end values and its interior extrema (roots of its derivative).
        """
        h = float(self.t_s[k + 1] - self.t_s[k])
        q0, q1 = float(self.theta[k]), float(self.theta[k + 1])
        m0, m1 = float(self.theta_dot[k]) * h, float(self.theta_dot[k + 1]) * h
        # theta(s) = a s^3 + b s^2 + m0 s + q0 on s in [0, 1]
        a = 2 * q0 + m0 - 2 * q1 + m1
        b = -3 * q0 - 2 * m0 + 3 * q1 - m1
        values = [q0, q1]
        # theta'(s) / h = 3 a s^2 + 2 b s + m0 = 0
        if a != 0.0:
            disc = b * b - 3.0 * a * m0
            roots = [] if disc < 0.0 else [(-b + sign * math.sqrt(disc)) / (3.0 * a)
                                           for sign in (-1.0, 1.0)]
        else:
            roots = [-m0 / (2.0 * b)] if b != 0.0 else []
        for r in roots:
            if 0.0 < r < 1.0:
                values.append(((a * r + b) * r + m0) * r + q0)
        return min(values), max(values)


SPEED_TOLERANCE = 1e-9
"""Relative slack of the speed checks (a path at exactly the limit is not refused by rounding)."""


def _too_fast(speed: float, theta_dot_max: float) -> bool:
    return speed > theta_dot_max * (1.0 + SPEED_TOLERANCE)


def check_points(times_s: Sequence[float], theta: Sequence[float],
                 theta_dot: Optional[Sequence[float]], theta_min: float,
                 theta_max: float, theta_dot_max: float = math.inf,
                 unit: str = 'rad') -> None:
    """
    Refuse a trajectory's points that cannot be followed (raise :class:`TrajectoryError`).

    Parameters
    ----------
    times_s : sequence of float
        ``time_from_start`` of each point in s: finite, >= 0, strictly increasing.
    theta : sequence of float
        Angle of each point in rad (or m): finite, in ``[theta_min, theta_max]``.
    theta_dot : sequence of float or None
        Rate of each point in rad/s, one per point (finite, at most ``theta_dot_max`` in
        magnitude), or None (none given).
    theta_min, theta_max : float
        The joint bounds in rad (or m).
    theta_dot_max : float, optional
        The joint's speed limit in rad/s (or m/s): no point's velocity beyond it, and no two
        consecutive points further apart than it covers in their time apart (default: none).
    unit : str, optional
        ``'rad'`` or ``'m'``, for the messages.

    """
    n = len(times_s)
    if n == 0:
        raise TrajectoryError('the trajectory has no points')
    if len(theta) != n:
        raise TrajectoryError(f'{len(theta)} positions for {n} points')
    if theta_dot is not None and len(theta_dot) != n:
        raise TrajectoryError(f'{len(theta_dot)} velocities for {n} points (need one per '
                              'point, or none)')
    for label, values in (('time_from_start', times_s), ('position', theta),
                          ('velocity', theta_dot if theta_dot is not None else ())):
        for k, value in enumerate(values):
            if not math.isfinite(value):
                raise TrajectoryError(f'point {k} has a non-finite {label} ({value!r})')
    if times_s[0] < 0.0:
        raise TrajectoryError(f'point 0 has a negative time_from_start ({times_s[0]!r} s)')
    for k in range(1, n):
        if not times_s[k] > times_s[k - 1]:
            raise TrajectoryError(f'time_from_start must be strictly increasing: point {k} at '
                                  f'{times_s[k]!r} s after point {k - 1} at '
                                  f'{times_s[k - 1]!r} s')
    for k, value in enumerate(theta):
        if not theta_min <= value <= theta_max:
            raise TrajectoryError(f'point {k} position {value!r} is beyond the joint bounds '
                                  f'[{theta_min!r}, {theta_max!r}]')
    if theta_dot is not None:
        for k, value in enumerate(theta_dot):
            if _too_fast(abs(value), theta_dot_max):
                raise TrajectoryError(f'point {k} velocity {value!r} {unit}/s is beyond the '
                                      f'speed limit {theta_dot_max!r} {unit}/s')
    for k in range(1, n):
        dt, step = times_s[k] - times_s[k - 1], abs(theta[k] - theta[k - 1])
        if _too_fast(step / dt, theta_dot_max):
            raise TrajectoryError(
                f'point {k} is {dt:.3g} s after point {k - 1} and {step:.3g} {unit} away: '
                f'{step / dt:.3g} {unit}/s, faster than the speed limit {theta_dot_max!r} '
                f'{unit}/s')


def plan(start_s: float, theta_0: float, theta_dot_0: float, times_s: Sequence[float],
         theta: Sequence[float], theta_dot: Optional[Sequence[float]], theta_min: float,
         theta_max: float, theta_dot_max: float = math.inf, unit: str = 'rad') -> HermitePath:
    """
    Return the path from the state at ``start_s`` through the points (checked).

    Parameters
    ----------
    start_s : float
        Start time in s (the points are at ``start_s + times_s``).
    theta_0, theta_dot_0 : float
        The reference's angle (rad) and rate (rad/s) at ``start_s``: the first knot.
    times_s, theta, theta_dot, theta_min, theta_max, theta_dot_max, unit
        As :func:`check_points`.  A point at ``time_from_start`` 0 replaces the first knot
        (the reference jumps to it, as a ``joint_trajectory_controller`` does).

    Raises
    ------
    TrajectoryError
        What :func:`check_points` refuses, an interpolated path beyond the bounds, or one
        whose rate exceeds ``theta_dot_max`` anywhere (the segment from the start state to
        the first point included).

    """
    check_points(times_s, theta, theta_dot, theta_min, theta_max, theta_dot_max, unit)
    t = [start_s] + [start_s + float(x) for x in times_s]
    q = [float(theta_0)] + [float(x) for x in theta]
    if theta_dot is not None:
        m = np.array([float(theta_dot_0)] + [float(x) for x in theta_dot])
    if times_s[0] == 0.0:                       # the first point is the start
        t, q = t[1:], q[1:]
        if theta_dot is not None:
            m = m[1:]
    if len(t) == 1:                             # one point at 0: jump and hold
        t, q = [t[0], t[0] + 1e-9], [q[0], q[0]]
        m = np.zeros(2)
    elif theta_dot is None:
        m = pchip_slopes(t, q, theta_dot_0 if times_s[0] > 0.0 else 0.0)
    path = HermitePath(np.array(t), np.array(q), np.asarray(m, dtype=float))
    for k in range(len(t) - 1):
        lo, hi = path.segment_range(k)
        if lo < theta_min or hi > theta_max:
            worst = lo if lo < theta_min else hi
            raise TrajectoryError(f'the interpolated path between knots {k} and {k + 1} '
                                  f'reaches {worst!r}, beyond the joint bounds '
                                  f'[{theta_min!r}, {theta_max!r}]')
        speed = path.segment_speed(k)
        if _too_fast(speed, theta_dot_max):
            raise TrajectoryError(f'the interpolated path between knots {k} and {k + 1} '
                                  f'moves at {speed:.3g} {unit}/s, faster than the speed '
                                  f'limit {theta_dot_max!r} {unit}/s')
    return path


@dataclass
class _Pending:
    start_s: float
    times_s: tuple
    theta: tuple
    theta_dot: Optional[tuple]


class TrajectoryFollower:
    """
    The trajectory a ``reference`` plays: submit, replace, sample (see the module docstring).

    Parameters
    ----------
    theta_min, theta_max : float
        The joint bounds in rad (or m).
    theta_dot_max : float, optional
        The joint's speed limit in rad/s (or m/s) a trajectory must respect
        (:func:`check_points`, :func:`plan`); default none.
    unit : str, optional
        ``'rad'`` or ``'m'``, for the messages.

    """

    def __init__(self, theta_min: float, theta_max: float, theta_dot_max: float = math.inf,
                 unit: str = 'rad'):
        """Start with no trajectory (``sample`` returns what it is given)."""
        if not theta_min < theta_max:
            raise ValueError(f'joint bounds [{theta_min!r}, {theta_max!r}] are empty')
        if not theta_dot_max > 0.0:
            raise ValueError(f'speed limit {theta_dot_max!r} must be > 0')
        self.theta_min = float(theta_min)
        self.theta_max = float(theta_max)
        self.theta_dot_max = float(theta_dot_max)
        self.unit = unit
        self.path: Optional[HermitePath] = None
        self.pending: Optional[_Pending] = None
        self.last_refusal = ''
        """The reason of the last refused trajectory ('' while none was)."""
        self.n_refused = 0
        """Trajectories refused (by ``submit`` or at their start)."""

    def cancel(self) -> None:
        """Drop the running and the pending trajectory (a set point takes over)."""
        self.path = None
        self.pending = None

    def submit(self, now_s: float, start_s: Optional[float], times_s, theta, theta_dot,
               theta_0: float, theta_dot_0: float) -> None:
        """
        Take a trajectory: it starts now or waits for ``start_s`` (raise TrajectoryError).

        Parameters
        ----------
        now_s : float
            Present time in s.
        start_s : float or None
            Start time in s (None: now, a stamp of 0).
        times_s, theta, theta_dot
            Its points (as :func:`check_points`).
        theta_0, theta_dot_0 : float
            What the reference plays now without a trajectory (the family's sample): the
            start state when it starts now and none runs (else the running path's state).

        """
        try:
            check_points(times_s, theta, theta_dot, self.theta_min, self.theta_max,
                         self.theta_dot_max, self.unit)
            start = now_s if start_s is None else float(start_s)
            if start + float(times_s[-1]) < now_s:
                raise TrajectoryError(f'its last point is {now_s - start - times_s[-1]:.3f} s '
                                      'in the past')
            pending = _Pending(start, tuple(times_s), tuple(theta),
                               None if theta_dot is None else tuple(theta_dot))
            if start <= now_s:
                here = (self.path.sample(now_s) if self.path is not None
                        else (theta_0, theta_dot_0))
                self.path = self._start(pending, now_s, *here)
                self.pending = None
            else:
                self.pending = pending
        except TrajectoryError as exc:
            self.last_refusal = str(exc)
            self.n_refused += 1
            raise

    def _start(self, p: _Pending, now_s: float, theta_0: float,
               theta_dot_0: float) -> HermitePath:
        """Return the path of ``p`` from the state at ``now_s``; points past are dropped."""
        keep = [k for k, x in enumerate(p.times_s) if p.start_s + x > now_s]
        if p.start_s >= now_s:
            keep = list(range(len(p.times_s)))
        elif not keep:                          # the last point is now: jump to it
            keep = [len(p.times_s) - 1]
        times = [max(0.0, p.start_s + p.times_s[k] - now_s) for k in keep]
        return plan(now_s, theta_0, theta_dot_0, times, [p.theta[k] for k in keep],
                    None if p.theta_dot is None else [p.theta_dot[k] for k in keep],
                    self.theta_min, self.theta_max, self.theta_dot_max, self.unit)

    def sample(self, now_s: float, theta_0: float, theta_dot_0: float) -> Tuple[float, float]:
        """
        Return ``(theta_d, theta_d_dot)`` at ``now_s``.

        Parameters
        ----------
        now_s : float
            Present time in s (non-decreasing from call to call).
        theta_0, theta_dot_0 : float
            What the reference plays without a trajectory (returned while none has started).

        """
        here = self.path.sample(now_s) if self.path is not None else (theta_0, theta_dot_0)
        if self.pending is not None and now_s >= self.pending.start_s:
            pending, self.pending = self.pending, None
            try:
                self.path = self._start(pending, now_s, *here)
            except TrajectoryError as exc:    # its path from this state leaves the bounds
                self.last_refusal = f'at its start: {exc}'
                self.n_refused += 1
                return here
            return self.path.sample(now_s)
        return here
