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

"""The trajectory core: interpolation of a planner's points, replacement and refusal."""

import math
from types import SimpleNamespace

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.trajectory import (HermitePath, pchip_slopes, plan, TrajectoryError,
                                              TrajectoryFollower)
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

LO, HI = -1.2, 1.2


@st.composite
def _points(draw, with_velocities):
    """Draw 1..6 points: increasing times in s, angles inside the bounds, maybe rates."""
    n = draw(st.integers(1, 6))
    gaps = draw(st.lists(st.floats(0.05, 2.0), min_size=n, max_size=n))
    times = list(np.cumsum(gaps))
    theta = draw(st.lists(st.floats(-0.8, 0.8), min_size=n, max_size=n))
    rates = (draw(st.lists(st.floats(-0.3, 0.3), min_size=n, max_size=n))
             if with_velocities else None)
    start = draw(st.tuples(st.floats(-0.8, 0.8), st.floats(-0.3, 0.3)))
    return times, theta, rates, start


def _path(times, theta, rates, start):
    try:
        return plan(0.0, start[0], start[1], times, theta, rates, -5.0, 5.0)
    except TrajectoryError:   # cannot be: the bounds are far
        raise AssertionError('refused inside wide bounds')


@settings(max_examples=150, deadline=None)
@given(st.booleans().flatmap(_points))
def test_the_path_hits_every_point_and_starts_from_the_state_it_replaces(case):
    times, theta, rates, start = case
    path = _path(times, theta, rates, start)
    assert path.sample(0.0) == pytest.approx(start, abs=1e-12)
    for k, (t, q) in enumerate(zip(times, theta)):
        got, rate = path.sample(t)
        assert got == pytest.approx(q, abs=1e-9)
        if rates is not None and k < len(times) - 1:
            assert rate == pytest.approx(rates[k], abs=1e-9)
    assert path.sample(times[-1] + 5.0) == (pytest.approx(theta[-1], abs=1e-12), 0.0)  # held


@settings(max_examples=150, deadline=None)
@given(st.booleans().flatmap(_points), st.floats(0.0, 1.0))
def test_the_rate_is_the_derivative_of_the_angle_and_both_are_continuous(case, where):
    times, theta, rates, start = case
    path = _path(times, theta, rates, start)
    knots = [0.0] + list(times)
    h = 1e-6
    for k in range(len(knots) - 1):
        t = knots[k] + where * (knots[k + 1] - knots[k])
        t = min(max(t, knots[k] + 2 * h), knots[k + 1] - 2 * h)
        slope = (path.sample(t + h)[0] - path.sample(t - h)[0]) / (2 * h)
        assert path.sample(t)[1] == pytest.approx(slope, rel=1e-4, abs=1e-5)
    scale = 1.0 + max(abs(x) for x in theta) + max(abs(x) for x in (rates or [0.0]))
    for t in times[:-1]:                                   # interior knots: C1
        left, right = path.sample(t - 1e-9), path.sample(t + 1e-9)
        assert left[0] == pytest.approx(right[0], abs=1e-6 * scale)
        slope_scale = scale / min(np.diff(knots))
        assert left[1] == pytest.approx(right[1], abs=1e-5 * slope_scale)


@settings(max_examples=150, deadline=None)
@given(_points(False))
def test_without_velocities_the_path_never_overshoots_the_points_between_them(case):
    times, theta, _, start = case
    path = plan(0.0, start[0], 0.0, times, theta, None, -5.0, 5.0)
    q = [start[0]] + list(theta)
    for k in range(len(q) - 1):
        lo, hi = path.segment_range(k)
        assert lo >= min(q[k], q[k + 1]) - 1e-12 and hi <= max(q[k], q[k + 1]) + 1e-12
    assert path.theta_dot[-1] == 0.0                         # the hold starts without a jump
    assert path.sample(times[-1] - 1e-9)[1] == pytest.approx(0.0, abs=1e-3)


def test_pchip_slopes_are_zero_at_an_extremum_and_harmonic_in_a_monotone_run():
    m = pchip_slopes([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 0.0, 0.0], 0.5)
    assert m[0] == 0.5 and m[1] == 0.0 and m[2] == 0.0 and m[3] == 0.0
    m = pchip_slopes([0.0, 1.0, 2.0], [0.0, 1.0, 3.0], 0.0)
    assert m[1] == pytest.approx(2.0 / (1.0 / 1.0 + 1.0 / 2.0))     # equal intervals


def test_segment_range_finds_the_cubic_extremum():
    path = HermitePath(np.array([0.0, 1.0]), np.array([0.0, 0.0]), np.array([1.0, 1.0]))
    lo, hi = path.segment_range(0)        # s - 3 s^2 + 2 s^3: extrema at s = 0.21, 0.79
    grid = [path.sample(t)[0] for t in np.linspace(0.0, 1.0, 10001)]
    assert lo == pytest.approx(min(grid), abs=1e-7) and hi == pytest.approx(max(grid), abs=1e-7)
    assert hi > 0.09 and lo < -0.09
    for theta_dot in ([0.0, 0.0], [2.0, 0.0], [0.0, -3.0]):      # quadratic and flat cubics
        path = HermitePath(np.array([0.0, 0.5]), np.array([0.2, 0.4]), np.array(theta_dot))
        grid = [path.sample(t)[0] for t in np.linspace(0.0, 0.5, 5001)]
        lo, hi = path.segment_range(0)
        assert lo == pytest.approx(min(grid), abs=1e-7)
        assert hi == pytest.approx(max(grid), abs=1e-7)


@pytest.mark.parametrize('times, theta, rates, why', [
    ([], [], None, 'no points'),
    ([1.0, 2.0], [0.1], None, '1 positions for 2 points'),
    ([1.0, 2.0], [0.1, 0.2], [0.0], '1 velocities for 2 points'),
    ([1.0, math.nan], [0.1, 0.2], None, 'point 1 has a non-finite time_from_start'),
    ([1.0, 2.0], [0.1, math.inf], None, 'point 1 has a non-finite position'),
    ([1.0, 2.0], [0.1, 0.2], [0.0, math.nan], 'point 1 has a non-finite velocity'),
    ([-1.0, 2.0], [0.1, 0.2], None, 'negative time_from_start'),
    ([1.0, 1.0], [0.1, 0.2], None, 'strictly increasing: point 1 at 1.0 s'),
    ([2.0, 1.0], [0.1, 0.2], None, 'strictly increasing'),
    ([1.0, 2.0], [0.1, 1.3], None, 'point 1 position 1.3 is beyond the joint bounds'),
    ([1.0], [-1.25], None, 'beyond the joint bounds [-1.2, 1.2]'),
    # every point inside, but the given rates make the cubic swing past theta_max
    ([0.2, 0.4], [1.1, 1.1], [5.0, 0.0], 'interpolated path between knots'),
])
def test_bad_trajectories_are_refused_naming_the_problem(times, theta, rates, why):
    with pytest.raises(TrajectoryError, match=why.replace('[', r'\[').replace(']', r'\]')):
        plan(0.0, 1.0, 0.0, times, theta, rates, LO, HI)


def _follow(f, t0, t1, dt=1e-3, family=(0.0, 0.0)):
    return [f.sample(t, *family) for t in np.arange(t0, t1, dt)]


def test_a_trajectory_starts_now_plays_and_holds_its_last_point():
    f = TrajectoryFollower(LO, HI)
    assert f.sample(0.5, 0.2, 0.1) == (0.2, 0.1)             # none yet: the family plays
    f.submit(1.0, None, [1.0, 2.0], [0.5, -0.5], None, 0.2, 0.1)
    assert f.sample(1.0, 9.0, 9.0) == pytest.approx((0.2, 0.1))   # from the family's state
    assert f.sample(2.0, 9.0, 9.0)[0] == pytest.approx(0.5)
    assert f.sample(3.0, 9.0, 9.0) == (pytest.approx(-0.5), 0.0)
    assert f.sample(100.0, 9.0, 9.0) == (pytest.approx(-0.5), 0.0)


def test_a_new_trajectory_replaces_the_running_one_at_its_start_from_the_state_it_is_in():
    f = TrajectoryFollower(LO, HI)
    f.submit(0.0, None, [2.0], [1.0], None, 0.0, 0.0)
    f.submit(0.5, 1.0, [1.0], [-0.5], None, 0.0, 0.0)        # waits until t = 1 s
    assert f.pending is not None
    running = f.path.sample(0.9)
    assert f.sample(0.9, 9.0, 9.0) == running                # the old one still runs
    at_switch = f.path.sample(1.0)
    assert f.sample(1.0, 9.0, 9.0) == pytest.approx(at_switch)   # no jump, no rate jump
    assert f.pending is None and f.path.t_s[0] == 1.0
    assert f.sample(2.0, 9.0, 9.0)[0] == pytest.approx(-0.5)
    # a stamp in the past: its points already past are dropped, the rest played from now
    f.submit(5.0, 4.0, [0.5, 2.0], [0.9, 0.1], None, 0.0, 0.0)
    assert list(f.path.theta) == [pytest.approx(-0.5), 0.1]
    assert f.path.t_s[-1] == pytest.approx(6.0)


def test_a_refused_trajectory_leaves_the_running_motion_unchanged():
    f = TrajectoryFollower(LO, HI)
    f.submit(0.0, None, [1.0, 2.0], [0.4, 0.0], [0.2, 0.0], 0.0, 0.0)
    path = f.path
    for times, theta, why in (([0.5, 0.5], [0.1, 0.2], 'strictly increasing'),
                              ([0.5], [2.0], 'beyond the joint bounds')):
        with pytest.raises(TrajectoryError, match=why):
            f.submit(0.5, None, times, theta, None, 0.0, 0.0)
        assert f.path is path and why in f.last_refusal
    with pytest.raises(TrajectoryError, match='in the past'):
        f.submit(10.0, 3.0, [1.0], [0.1], None, 0.0, 0.0)
    assert f.path is path and f.n_refused == 3


def test_a_waiting_trajectory_whose_path_leaves_the_bounds_at_its_start_is_refused_then():
    f = TrajectoryFollower(LO, HI)
    f.submit(0.0, None, [0.5], [1.19], [3.0], 0.0, 0.0)      # ends at 1.19 rad, fast
    # inside the bounds from rest, but from the state at 0.45 s (1.035 rad, 3.2 rad/s) its
    # cubic swings to 1.21 rad
    f.submit(0.1, 0.45, [0.3], [1.15], None, 0.0, 0.0)
    assert plan(0.0, 1.035, 0.0, [0.3], [1.15], None, LO, HI)
    values = _follow(f, 0.1, 1.0)
    assert f.n_refused == 1 and f.last_refusal.startswith('at its start')
    assert max(v[0] for v in values) <= HI


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 3.0), st.floats(0.01, 2.0), st.floats(-1.5, 1.5),
                          st.booleans()), min_size=1, max_size=6))
def test_any_sequence_of_trajectories_keeps_the_reference_inside_the_bounds_and_continuous(
        sends):
    f = TrajectoryFollower(LO, HI)
    sends = sorted(sends)
    out, k, t = [], 0, 0.0
    while t < 8.0:
        while k < len(sends) and sends[k][0] <= t:
            _, duration, goal, later = sends[k]
            try:
                f.submit(t, t + 0.3 if later else None, [duration], [goal], None, 0.0, 0.0)
            except TrajectoryError as exc:
                assert abs(goal) > HI or 'joint bounds' in str(exc)
            k += 1
        out.append(f.sample(t, 0.0, 0.0))
        t += 2e-3
    theta = np.array([o[0] for o in out])
    assert np.all(theta >= LO - 1e-12) and np.all(theta <= HI + 1e-12)
    rate = np.array([o[1] for o in out])
    # no jump: every step within what the fastest rate seen covers in a sample
    assert np.max(np.abs(np.diff(theta))) <= 1.1 * 2e-3 * np.max(np.abs(rate)) + 1e-12


def _msg(names, points, stamp_ns=0):
    def point(p):
        tfs, pos, vel = p
        return SimpleNamespace(positions=pos, velocities=vel, accelerations=[], effort=[],
                               time_from_start=SimpleNamespace(sec=int(tfs),
                                                               nanosec=round((tfs % 1) * 1e9)))
    stamp = SimpleNamespace(sec=stamp_ns // 10 ** 9, nanosec=stamp_ns % 10 ** 9)
    return SimpleNamespace(header=SimpleNamespace(stamp=stamp), joint_names=names,
                           points=[point(p) for p in points])


def test_decode_trajectory_picks_the_joint_column_and_ignores_the_others():
    msg = _msg(['wrist', 'elbow'], [(0.5, [9.0, 0.1], [8.0, 0.2]), (1.25, [9.0, 0.3], [8.0, 0.0])],
               stamp_ns=3 * 10 ** 9 + 5)
    got = itf.decode_trajectory(msg, 'elbow')
    assert got == itf.TrajectoryPoints(3 * 10 ** 9 + 5, (0.5, 1.25), (0.1, 0.3), (0.2, 0.0))
    assert itf.decode_trajectory(_msg(['elbow'], [(1.0, [0.1], [])]), 'elbow').theta_dot is None


@pytest.mark.parametrize('names, points, why', [
    (['wrist'], [(1.0, [0.1], [])], "do not include 'elbow'"),
    (['elbow', 'elbow'], [(1.0, [0.1, 0.1], [])], 'name twice'),
    (['elbow'], [], 'no points'),
    (['elbow'], [(1.0 + k, [0.1], []) for k in range(itf.MAX_TRAJECTORY_POINTS + 1)],
     'points, at most'),
    (['wrist', 'elbow'], [(1.0, [0.1], [])], 'point 0 has 1 positions for 2 joint_names'),
    (['elbow'], [(1.0, [0.1], [0.0, 0.0])], 'point 0 has 2 velocities'),
    (['elbow'], [(1.0, [0.1], [0.0]), (2.0, [0.2], [])], '1 of 2 points give velocities'),
])
def test_decode_trajectory_refuses_a_message_it_cannot_read_naming_the_problem(
        names, points, why):
    with pytest.raises(itf.BadMessage, match=why):
        itf.decode_trajectory(_msg(names, points), 'elbow')
