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

import math

from hasel_ssm_ros.control.safety import (SAFE_COMMAND, SafetyLimits, SafetyResult, SafetyStage,
                                          SideCommand)
from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

LIM = SafetyLimits(dV_max_V=40.0)   # 0..8000 V, 40 V per sample, +-1.2 rad
TOL = 1e-9


def _stage_at(v_right=0.0, v_left=0.0, limits=LIM):
    """Return a stage whose previous applied voltages are the given ones (slewed there)."""
    stage = SafetyStage(limits)
    side = (1, 0) if v_right else (0, 1)
    for _ in range(1000):
        res = stage.apply(SideCommand(v_right, v_left, *side), 0.0)
        if res.command[:2] == (v_right, v_left):
            return stage
    raise AssertionError('could not reach the requested state')


def test_valid_command_passes_unchanged():
    stage = SafetyStage(LIM)
    res = stage.apply(SideCommand(30.0, 0.0, 1, 0), 0.1)
    assert isinstance(res, SafetyResult)
    assert res.command == SideCommand(30.0, 0.0, 1, 0)
    assert not res.saturated and not res.slew_limited and res.fault is None
    assert stage.previous == res.command


def test_slew_limits_rises_and_voluntary_falls():
    stage = SafetyStage(LIM)
    vs = [stage.apply(SideCommand(1000.0, 0.0, 1, 0), 0.0).command.V_right_V for _ in range(5)]
    assert vs == pytest.approx([40.0, 80.0, 120.0, 160.0, 200.0])
    res = stage.apply(SideCommand(0.0, 0.0, 1, 0), 0.0)       # 0 V requested, clutch engaged
    assert res.command.V_right_V == pytest.approx(160.0) and res.slew_limited


@pytest.mark.parametrize('cmd, cause', [
    (SideCommand(0.0, 0.0, 0, 1), 'clutch released'),                 # (d) right released
    (SideCommand(300.0, 0.0, 1, 1), 'both'),                          # (c)
    (SideCommand(math.nan, 0.0, 1, 0), 'non-finite'),                 # (a)
])
def test_forced_de_energising_is_immediate(cmd, cause):
    stage = _stage_at(v_right=400.0)
    res = stage.apply(cmd, 0.0)
    assert res.command.V_right_V == 0.0
    assert not res.slew_limited
    if cause == 'both':
        assert 'both clutches' in res.fault and stage.tripped is None
        assert res.command == SAFE_COMMAND
    if cause == 'non-finite':
        assert 'V_right_V' in res.fault and stage.tripped is not None


def test_saturation_to_the_voltage_range():
    stage = _stage_at(v_right=7990.0)
    res = stage.apply(SideCommand(1e9, 0.0, 1, 0), 0.0)
    assert res.command.V_right_V == 8000.0 and res.saturated
    stage = _stage_at(v_left=20.0)
    res = stage.apply(SideCommand(0.0, -500.0, 0, 1), 0.0)
    assert res.command.V_left_V == 0.0 and res.saturated and not res.slew_limited


def test_positive_driver_minimum_holds_on_an_engaged_side():
    lim = SafetyLimits(V_min_V=100.0, V_max_V=8000.0, dV_max_V=40.0)
    stage = SafetyStage(lim)
    # energising from 0 V steps straight to V_min (the driver cannot output less)
    assert stage.apply(SideCommand(50.0, 0.0, 1, 0), 0.0).command.V_right_V == 100.0
    assert stage.apply(SideCommand(500.0, 0.0, 1, 0), 0.0).command.V_right_V == 140.0
    # a requested 0 V on the engaged side stays at V_min; releasing the clutch de-energises
    for _ in range(5):
        stage.apply(SideCommand(0.0, 0.0, 1, 0), 0.0)
    assert stage.previous.V_right_V == 100.0
    assert stage.apply(SideCommand(0.0, 0.0, 0, 0), 0.0).command.V_right_V == 0.0


@pytest.mark.parametrize('theta', [1.2000001, -1.3, math.nan, math.inf, -math.inf, 'x', None])
def test_joint_angle_out_of_bounds_or_non_finite_latches_the_safe_state(theta):
    stage = _stage_at(v_right=400.0)
    res = stage.apply(SideCommand(400.0, 0.0, 1, 0), theta)
    assert res.command == SAFE_COMMAND
    assert res.fault and stage.tripped == res.fault
    assert 'theta_rad' in res.fault
    # latched: even a perfectly valid command and angle give the safe output
    for _ in range(3):
        res = stage.apply(SideCommand(10.0, 0.0, 1, 0), 0.0)
        assert res.command == SAFE_COMMAND and res.fault == stage.tripped
    stage.reset()
    assert stage.tripped is None
    # after the reset the previous voltage is the applied 0 V: slew from there
    res = stage.apply(SideCommand(400.0, 0.0, 1, 0), 0.0)
    assert res.command == SideCommand(40.0, 0.0, 1, 0) and res.fault is None


def test_angle_bounds_are_inclusive():
    stage = SafetyStage(LIM)
    assert stage.apply(SideCommand(0.0, 0.0, 0, 0), 1.2).fault is None
    assert stage.apply(SideCommand(0.0, 0.0, 0, 0), -1.2).fault is None
    assert stage.tripped is None


def test_external_trip_keeps_the_first_reason():
    stage = SafetyStage(LIM)
    stage.trip('operator stop')
    stage.trip('second reason')
    res = stage.apply(SideCommand(10.0, 0.0, 1, 0), 0.0)
    assert res.command == SAFE_COMMAND and res.fault == 'operator stop'


@pytest.mark.parametrize('d, expected, valid', [
    (1, 1, True), (0, 0, True), (True, 1, True), (False, 0, True), (1.0, 1, True),
    (0.0, 0, True), (np.int64(1), 1, True), (np.True_, 1, True), (np.float32(0.0), 0, True),
    (0.5, 0, False), (2, 0, False), (-1, 0, False), (math.nan, 0, False), ('1', 0, False),
    (None, 0, False),
])
def test_digital_outputs_must_be_exactly_zero_or_one(d, expected, valid):
    stage = SafetyStage(LIM)
    res = stage.apply(SideCommand(20.0, 0.0, d, 0), 0.0)
    assert res.command.clutch_right == expected
    assert type(res.command.clutch_right) is int
    assert res.command.V_right_V == (20.0 if expected else 0.0)
    if valid:
        assert res.fault is None
    else:
        assert 'clutch_right' in res.fault and 'released' in res.fault
    assert stage.tripped is None


def test_both_outputs_invalid_are_both_reported():
    res = SafetyStage(LIM).apply(SideCommand(0.0, 0.0, 0.5, 2), 0.0)
    assert 'clutch_right' in res.fault and 'clutch_left' in res.fault


def test_apply_refuses_a_non_command():
    with pytest.raises(ValueError, match='SideCommand'):
        SafetyStage(LIM).apply((0.0, 0.0, 0, 0), 0.0)
    with pytest.raises(ValueError, match='SafetyLimits'):
        SafetyStage({'V_max_V': 1.0})


@pytest.mark.parametrize('kwargs, name', [
    ({'V_min_V': -1.0}, 'V_min_V'),
    ({'V_min_V': 9000.0}, 'V_max_V'),
    ({'V_max_V': math.inf}, 'V_max_V'),
    ({'dV_max_V': 0.0}, 'dV_max_V'),
    ({'dV_max_V': math.nan}, 'dV_max_V'),
    ({'theta_min_rad': 1.5}, 'theta_max_rad'),
    ({'theta_max_rad': '1'}, 'theta_max_rad'),
])
def test_limits_refuse_bad_values(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SafetyLimits(**kwargs)


# ---------------------------------------------------------------- property tests

_voltages = st.one_of(
    st.floats(-1e4, 1e4),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, 8000.0, 8000.1, -0.0, 1e300, -1e300]),
    st.floats(0.0, 200.0),
)
_digitals = st.one_of(st.sampled_from([0, 1, 0.0, 1.0, True, False, 0.5, 2, -1, math.nan, None]),
                      st.sampled_from([0, 1]))
_thetas = st.one_of(st.floats(-1.1, 1.1), st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([1.2, -1.2, 1.21, -5.0]))
_commands = st.tuples(_voltages, _voltages, _digitals, _digitals, _thetas,
                      st.integers(0, 9))

_limits = st.one_of(
    st.just(LIM),
    st.builds(SafetyLimits, V_min_V=st.floats(0.0, 500.0), V_max_V=st.floats(600.0, 1e4),
              dV_max_V=st.floats(1.0, 1000.0)),
)


def _finite(x):
    return isinstance(x, float) and math.isfinite(x)


def _expected_clutches(d_r, d_l):
    """Return the expected clutch outputs (rules b, c): 1 only for a numeric 1, never both."""
    r = 1 if d_r is not None and d_r == 1 else 0
    l_ = 1 if d_l is not None and d_l == 1 else 0
    return (0, 0) if r and l_ else (r, l_)


@settings(max_examples=300, deadline=None)
@given(limits=_limits, stream=st.lists(_commands, min_size=1, max_size=60))
# found by this test: a reset while running dropped the slew reference to 0 V, so the next
# sample stepped down by more than dV_max (or a ramp restarted from 0 V)
@example(limits=SafetyLimits(V_min_V=0.5, V_max_V=600.0, dV_max_V=1.0),
         stream=[(0.0, 0.0, 0, 0, 0.0, 0), (1.0, 0.0, 1, 0, 0.0, 0), (2.0, 0.0, 1, 0, 0.0, 1),
                 (0.0, 0.0, 1, 0, 0.0, 0)])
@example(limits=SafetyLimits(V_min_V=0.0, V_max_V=600.0, dV_max_V=1.0),
         stream=[(0.0, 0.0, 0, 0, 0.0, 0), (1.0, 0.0, 1, 0, 0.0, 0), (2.0, 0.0, 1, 0, 0.0, 0)])
def test_safety_invariants_over_random_command_streams(limits, stream):
    stage = SafetyStage(limits)
    prev = SAFE_COMMAND
    latched = False
    for v_r, v_l, d_r, d_l, theta, reset_roll in stream:
        if reset_roll == 0:       # an operator reset now and then
            stage.reset()
            latched = False
        res = stage.apply(SideCommand(v_r, v_l, d_r, d_l), theta)
        out = res.command
        # digital outputs are ints 0/1, never both engaged
        assert type(out.clutch_right) is int and type(out.clutch_left) is int
        assert out.clutch_right in (0, 1) and out.clutch_left in (0, 1)
        assert not (out.clutch_right and out.clutch_left)
        for v, clutch, p in ((out.V_right_V, out.clutch_right, prev.V_right_V),
                             (out.V_left_V, out.clutch_left, prev.V_left_V)):
            assert _finite(v)
            # no voltage on a released side; an engaged side within [V_min, V_max]
            if not clutch:
                assert v == 0.0
            else:
                assert limits.V_min_V <= v <= limits.V_max_V
            # slew bound, except de-energising to 0 V (and the step to a driver minimum)
            if v != 0.0 and not (p == 0.0 and v == limits.V_min_V):
                assert abs(v - p) <= limits.dV_max_V * (1 + TOL)
        bad_theta = not (isinstance(theta, float) and limits.theta_min_rad <= theta
                         <= limits.theta_max_rad)
        bad_volt = not (_finite(v_r) and _finite(v_l))
        if bad_theta or bad_volt:
            latched = True
        if latched:
            assert out == SAFE_COMMAND
            assert stage.tripped is not None and res.fault == stage.tripped
        else:
            assert stage.tripped is None
            assert (out.clutch_right, out.clutch_left) == _expected_clutches(d_r, d_l)
            # an admissible request on an engaged side passes unchanged
            for v_req, v, clutch, p in ((v_r, out.V_right_V, out.clutch_right, prev.V_right_V),
                                        (v_l, out.V_left_V, out.clutch_left, prev.V_left_V)):
                if clutch and limits.V_min_V <= v_req <= limits.V_max_V \
                        and abs(v_req - p) <= limits.dV_max_V:
                    assert v == v_req
        assert stage.previous == out
        prev = out
