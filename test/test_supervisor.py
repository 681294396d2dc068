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

"""Watchdogs and the latch of the safety supervisor's core."""

import math

from hasel_ssm_ros.control.safety import SAFE_COMMAND, SafetyLimits, SideCommand
from hasel_ssm_ros.control.supervisor import (HELD_MAX, INACTIVE, RUNNING, Supervisor, TRIPPED,
                                              WAITING, WatchdogLimits)
from hasel_ssm_ros.plant.joint import AntagonisticJoint, JointParams
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

ON = SideCommand(3000.0, 0.0, 1, 0)
IDLE = SideCommand(0.0, 0.0, 0, 0)       # what the controllers ask once they see the safe state


def _running(t=0.0):
    sup = Supervisor(SafetyLimits(dV_max_V=1e4))
    sup.on_joint_state(0.1, t, t)
    sup.on_request(ON, t, t)
    return sup


def test_waits_in_the_safe_state_until_both_inputs_arrived():
    sup = Supervisor()
    assert sup.state == WAITING and sup.tick(0.0) == SAFE_COMMAND
    assert sup.on_request(ON, 0.0, 0.0) == SAFE_COMMAND      # no joint state yet
    sup.on_joint_state(0.0, 0.001, 0.001)
    assert sup.on_request(ON, 0.001, 0.001) != SAFE_COMMAND and sup.state == RUNNING
    assert sup.trip_reason is None                            # waiting was not a fault


@pytest.mark.parametrize('which', ['joint', 'request'])
def test_a_stale_input_trips_within_timeout_plus_one_tick(which):
    sup = _running()
    t = 0.0
    while sup.state == RUNNING and t < 1.0:
        t = round(t + 0.001, 9)                               # 1 kHz ticks
        if which == 'request':
            sup.on_joint_state(0.1, t, t)                     # joints keep coming
        else:
            sup.on_request(ON, t, t)                          # requests keep coming
        sup.tick(t)
    assert sup.state == TRIPPED and 'stale' in sup.trip_reason
    assert sup.trip_time_s <= 0.01 + 0.001 + 1e-9             # timeout + one tick
    assert sup.on_request(ON, t + 0.0001, t + 0.0001) == SAFE_COMMAND   # it stays safe
    assert sup.tick(t + 0.5) == SAFE_COMMAND                            # and repeats it


@pytest.mark.parametrize('theta, why', [(math.nan, 'non-finite'), (1.3, 'outside'),
                                        (-2.0, 'outside')])
def test_bad_angles_trip_at_once(theta, why):
    sup = _running()
    sup.on_joint_state(theta, 0.001, 0.001)
    assert sup.state == TRIPPED and why in sup.trip_reason
    assert sup.on_request(ON, 0.001, 0.0011) == SAFE_COMMAND


def test_plant_fault_latches_and_reset_needs_fresh_sane_inputs():
    sup = _running()
    sup.report_fault('over-voltage', 0.002)
    assert sup.state == TRIPPED and sup.trip_reason == 'plant fault: over-voltage'
    assert sup.reset(0.002) == (False, 'the safe state has not gone out yet')
    assert sup.tick(0.002) == SAFE_COMMAND                   # it goes out on the next tick
    assert sup.reset(0.5) == (False, 'no fresh joint state')
    sup.on_joint_state(0.1, 0.5, 0.5)
    assert sup.reset(0.5) == (False, 'no fresh controller request')
    assert sup.on_request(ON, 0.5, 0.5) == SAFE_COMMAND      # still latched
    done, why = sup.reset(0.5)          # the request was made before the controllers saw it
    assert not done and 'still ask for voltage' in why
    sup.on_joint_state(0.1, 0.5005, 0.5005)
    assert sup.on_request(IDLE, 0.5005, 0.5005) == SAFE_COMMAND
    assert sup.reset(0.5005) == (True, 'reset') and sup.state == RUNNING
    sup.on_joint_state(0.1, 0.501, 0.501)
    out = sup.on_request(ON, 0.501, 0.501)
    assert 0.0 < out.V_right_V <= 1e4 and out.clutch_right == 1


def test_stamps_from_the_future_or_the_past_are_ignored_and_counted():
    sup = _running(1.0)
    assert not sup.on_joint_state(0.2, 5.0, 1.001)                 # 4 s in the future
    assert not sup.on_joint_state(0.2, 0.5, 1.001)                 # stale data (0.5 s old)
    assert not sup.on_joint_state(0.1, 0.9995, 1.001)              # older than the newest
    assert sup._theta == 0.1 and sum(sup.ignored.values()) == 3
    assert sup.ignored == {'joint state stamped in the future': 1,
                           'joint state stamped too far in the past': 1,
                           'joint state not newer than the newest': 1}
    before = sup.published
    assert sup.on_request(SideCommand(0.0, 0.0, 0, 0), 0.2, 1.002) is None   # nothing out
    assert sup.on_request(SideCommand(0.0, 0.0, 0, 0), 0.9999, 1.002) is None
    assert sup.published == before
    assert sup.ignored['request stamped too far in the past'] == 1
    assert sup.ignored['request older than the newest'] == 1
    assert sup.state == RUNNING                                    # ignored, not acted on


def test_a_source_sending_only_stale_stamps_starves_the_watchdog():
    sup = _running(1.0)
    t = 1.0
    while t < 1.05:
        t = round(t + 0.001, 9)
        sup.on_joint_state(0.1, t - 0.5, t)                        # a replay, 0.5 s late
        sup.on_request(ON, t, t)
        sup.tick(t)
    assert sup.state == TRIPPED and 'joint state stale' in sup.trip_reason
    assert sup.trip_time_s <= 1.0 + 0.01 + 0.001 + 1e-9


def test_an_angle_jump_trips_but_encoder_noise_and_fast_motion_do_not():
    # the simulated joint's encoder under full-voltage steps, alternating sides every 0.5 s
    # (its fastest motion, about 5 rad/s, plus quantisation and noise)
    n = 3000
    on = (np.arange(n) // 500) % 2 == 0
    traj = AntagonisticJoint(JointParams(), seed=0).simulate(
        np.where(on, 8000.0, 0.0), np.where(on, 0.0, 8000.0), on.astype(int),
        (~on).astype(int))
    assert np.max(np.abs(np.diff(traj.theta_rad))) > 0.004       # it does move fast
    sup = Supervisor(SafetyLimits(dV_max_V=1e4))
    for k, theta in enumerate(traj.theta_meas_rad.tolist()):
        t = 0.001 * (k + 1)
        sup.on_joint_state(theta, t, t)
        sup.on_request(ON, t, t)
    assert sup.state == RUNNING, sup.trip_reason
    sup.on_joint_state(theta + 0.3, t + 0.001, t + 0.001)          # within bounds, 0.3 rad
    assert sup.state == TRIPPED and 'jumped' in sup.trip_reason
    sup2 = _running()
    sup2.on_joint_state(0.1 + 0.09, 0.008, 0.008)                  # after an 8 ms gap: allowed
    assert sup2.state == RUNNING


def test_a_request_flood_trips_but_one_request_per_sample_in_bursts_does_not():
    sup = _running()
    t = 0.0
    for k in range(300):                            # a stalled process: bursts of 10 + 10
        if k % 10 == 0:
            t = round(t + 0.01, 9)
        sup.on_joint_state(0.1, t - 0.001 * (9 - k % 10), t)
        sup.on_request(ON, t - 0.001 * (9 - k % 10), t)
        sup.tick(t)
    assert sup.state == RUNNING, sup.trip_reason
    t0 = t
    for k in range(1, 200):                         # a second controller at 10 kHz
        t = round(t0 + 0.0001 * k, 9)
        sup.on_request(ON, t, t)
        if k % 10 == 0:
            sup.on_joint_state(0.1, t, t)
        if sup.state == TRIPPED:
            break
    assert sup.state == TRIPPED and 'request flood' in sup.trip_reason
    assert sup.trip_time_s - t0 < 0.01              # about 4 ms at 10 kHz


def test_repeated_answers_to_one_sample_trip_as_a_flood():
    sup = _running()
    sup.on_joint_state(0.1, 0.001, 0.001)
    assert sup.on_request(ON, 0.001, 0.001).clutch_right == 1
    for k in range(5):                               # ignored, counted: not yet a flood
        sup.on_request(ON, 0.001, 0.0011 + 1e-5 * k)
    assert sup.state == RUNNING and sup.ignored['second request for one joint sample'] == 5
    sup.on_request(ON, 0.001, 0.0012)
    assert sup.state == TRIPPED and 'answer one joint sample' in sup.trip_reason


def test_every_trip_and_reset_make_the_safe_state_the_slew_reference():
    # issue 9 finding 1: the slew reference is the last command handed out; a trip while
    # the angle is NaN (no apply) used to keep the pre-trip voltage as the reference
    sup = Supervisor(SafetyLimits(dV_max_V=20.0))
    t = 0.0
    for _ in range(5):
        t = round(t + 0.001, 9)
        sup.on_joint_state(0.1, t, t)
        out = sup.on_request(ON, t, t)
    assert out.V_right_V == 100.0                            # five rises of 20 V
    sup.on_joint_state(math.nan, t + 0.001, t + 0.001)
    assert sup.tick(t + 0.001) == SAFE_COMMAND and sup.published == SAFE_COMMAND
    assert sup.stage.previous == SAFE_COMMAND
    sup.on_joint_state(0.1, t + 0.002, t + 0.002)
    sup.on_request(IDLE, t + 0.002, t + 0.002)               # the controllers saw the trip
    sup.on_joint_state(0.1, t + 0.003, t + 0.003)
    assert sup.reset(t + 0.003) == (True, 'reset')           # before any tick or request
    out = sup.on_request(ON, t + 0.003, t + 0.003)
    assert out == SideCommand(20.0, 0.0, 1, 0)               # from 0 V, not from 100 V


def test_the_safe_state_goes_out_once_then_every_safe_repeat_s():
    sup = _running()
    sup.report_fault('x', 0.001)
    assert sup.tick(0.001, 10.0) == SAFE_COMMAND
    assert sup.tick(0.002, 10.001) is None                   # not again at once
    assert sup.tick(0.011, 10.0101) == SAFE_COMMAND          # 10 ms later (steady)
    sup2 = Supervisor()
    assert sup2.tick(0.0, 1.0) == SAFE_COMMAND               # a (re)started supervisor
    assert sup2.tick(0.001, 1.001) is None


def test_a_node_clock_that_stops_or_goes_back_trips_on_the_steady_clock():
    # issue 9 finding 2: a frozen /clock (use_sim_time) silenced the node-clock watchdogs
    sup = _running()
    steady = 50.0
    sup.tick(0.0, steady)
    for k in range(1, 200):                                  # node clock stuck at 0.0 s
        steady += 0.001
        if sup.tick(0.0, steady) is not None:                # (the node-clock watchdogs
            break                                            # see no time pass)
    assert sup.state == TRIPPED and 'node clock stopped' in sup.trip_reason
    assert 0.05 < k * 0.001 <= 0.05 + 0.002                  # clock_timeout_s + one tick
    back = _running(1.0)
    back.tick(1.0, 5.0)
    back.tick(0.9, 5.001)                                    # 100 ms back
    assert back.state == TRIPPED and 'went back' in back.trip_reason
    blind = _running(1.0)                                    # without the steady clock too
    blind.tick(0.5)
    assert blind.state == TRIPPED and 'went back' in blind.trip_reason


def test_a_starved_process_is_not_taken_for_a_frozen_clock():
    # seen in a one-process sim-time graph on a loaded machine: the executor ran nothing for
    # 110 ms, then the tick came before the /clock messages that had queued up meanwhile
    sup = _running()
    sup.tick(0.0, 10.0)
    sup.tick(0.0, 10.11)                                     # one 110 ms gap between ticks
    assert sup.state == RUNNING
    sup.on_joint_state(0.1, 0.001, 0.001)
    sup.on_request(ON, 0.001, 0.001)
    assert sup.tick(0.001, 10.111) is None and sup.state == RUNNING


def test_a_reset_is_refused_while_the_node_clock_stands_still():
    sup = _running()
    for k in range(61):                                      # 60 ms of ticks, no advance
        sup.tick(0.0, 10.0 + 0.001 * k)
    assert sup.state == TRIPPED and 'node clock stopped' in sup.trip_reason
    assert sup.reset(0.0, 10.061) == (False, 'the node clock is not advancing')
    sup.on_joint_state(0.1, 0.001, 0.001)
    sup.on_request(IDLE, 0.001, 0.001)
    assert sup.reset(0.001, 10.062) == (True, 'reset')       # it moves again


def test_watchdog_limits_are_validated():
    with pytest.raises(ValueError, match='command_timeout_s'):
        WatchdogLimits(command_timeout_s=0.0)
    with pytest.raises(ValueError, match='max_speed_rad_per_s'):
        WatchdogLimits(max_speed_rad_per_s=math.nan)


def test_a_hold_gives_the_safe_state_at_once_pauses_the_watchdogs_and_release_waits_for_inputs():
    sup = Supervisor(SafetyLimits(dV_max_V=1000.0), WatchdogLimits())
    sup.on_joint_state(0.1, 0.0, 0.0)
    assert sup.on_request(SideCommand(5000.0, 0.0, 1, 0), 0.0, 0.0).V_right_V == 1000.0
    assert sup.state == RUNNING
    sup.hold('inactive')
    assert sup.state == INACTIVE and sup.tick(0.001, 0.001) == SAFE_COMMAND   # at once
    assert sup.tick(0.002, 0.002) is None
    assert sup.tick(0.0115, 0.0115) == SAFE_COMMAND                          # every 10 ms
    assert sup.on_request(SideCommand(5000.0, 0.0, 1, 0), 0.012, 0.012) == SAFE_COMMAND
    assert sup.tick(1.0, 1.0) == SAFE_COMMAND and sup.trip_reason is None   # no watchdog
    sup.release()
    assert sup.state == WAITING and sup.tick(1.001, 1.001) is None
    assert sup.trip_reason is None                    # the old inputs are not taken as stale
    sup.on_joint_state(0.1, 1.002, 1.002)
    out = sup.on_request(SideCommand(5000.0, 0.0, 1, 0), 1.002, 1.002)
    assert sup.state == RUNNING and out.V_right_V == 1000.0           # slewed from 0 V again
    sup.report_fault('x', 1.003)
    sup.hold('inactive')
    sup.release()
    assert sup.state == TRIPPED                                       # a trip latches


EVENTS = st.lists(st.tuples(st.sampled_from(['joint', 'request', 'early_request', 'tick',
                                             'fault', 'reset', 'bad_angle', 'replay', 'hold',
                                             'release']),
                            st.floats(0.0, 0.02)), min_size=1, max_size=200)


@settings(max_examples=200, deadline=None)
@given(EVENTS)
def test_invariants_over_random_event_streams(events):
    sup = Supervisor()
    t, tick_at = 0.0, 0.0
    last_joint = None
    for kind, dt in events:
        t += dt
        out = None
        if kind in ('joint', 'bad_angle'):
            sup.on_joint_state(0.05 if kind == 'joint' else 2.0, t, t)
            last_joint = t
            held = sup.pass_held(t)
            assert all(s <= t for _, s, _ in held)            # only answers to samples taken
            if kind == 'bad_angle':
                assert held == []                            # a bad sample drops its answers
            out = held[-1][0] if held else None
        elif kind == 'replay':                               # stale data is never taken
            theta_before = sup._theta
            assert not sup.on_joint_state(0.5, t - 0.5, t)
            assert sup._theta == theta_before
        elif kind in ('request', 'early_request'):    # early: before the sample it answers
            stamp = t if kind == 'early_request' or last_joint is None else last_joint
            out = sup.on_request(SideCommand(5000.0, 0.0, 1, 0), stamp, t)
        elif kind == 'tick':
            out = sup.tick(t)
            tick_at = t
        elif kind == 'fault':
            sup.report_fault('x', t)
        elif kind == 'hold':                                 # the node's lifecycle
            sup.hold('inactive')
        elif kind == 'release':
            reason = sup.trip_reason
            sup.release()
            assert sup.trip_reason == reason                 # a trip latches through it
            last_joint = None                                # it waits for fresh inputs
            assert sup.state in (WAITING, TRIPPED)
        else:
            sup.reset(t)
        if sup.hold_reason is not None:
            assert sup.state in (INACTIVE, TRIPPED)
            assert out is None or out == SAFE_COMMAND        # never energised while held
        if sup.state != RUNNING and out is not None:
            assert out == SAFE_COMMAND                       # never energised unless running
        if out is not None and out != SAFE_COMMAND:
            assert not (out.clutch_right and out.clutch_left)
            assert out.clutch_right or out.V_right_V == 0.0
        if kind == 'tick' and last_joint is not None and sup.hold_reason is None \
                and tick_at - last_joint > sup.watchdog.joint_state_timeout_s:
            assert sup.state == TRIPPED                      # a stale joint never passes a tick


def test_a_request_that_comes_before_its_joint_sample_waits_until_the_sample_is_checked():
    sup = _running()
    assert sup.on_request(ON, 0.001, 0.001, tag='a') is None        # its sample not taken yet
    assert sup.ignored == {} and sup.pass_held(0.001) == []
    sup.on_joint_state(0.1, 0.001, 0.0012)
    (cmd, stamp, tag), = sup.pass_held(0.0012)
    assert (cmd, stamp, tag) == (ON, 0.001, 'a') and sup.published == ON
    assert sup.pass_held(0.0012) == []                              # handed out once


def test_a_sample_that_trips_drops_the_requests_held_for_it():
    sup = _running()
    assert sup.on_request(ON, 0.001, 0.001) is None
    sup.on_joint_state(0.1 + 0.5, 0.001, 0.001)                     # a 0.5 rad jump in 1 ms
    assert sup.state == TRIPPED and sup.pass_held(0.001) == []
    assert sup.tick(0.001) == SAFE_COMMAND
    sup.on_joint_state(0.6, 0.002, 0.002)
    assert sup.pass_held(0.002) == []                               # dropped, not delayed


def test_held_requests_pass_on_a_newer_sample_in_order_and_stale_or_surplus_ones_are_counted():
    sup = _running()
    for k in range(1, 3):
        assert sup.on_request(ON._replace(V_right_V=1000.0 * k), 0.001 * k, 0.001 * k) is None
    sup.on_joint_state(0.1, 0.003, 0.003)          # the samples of 1 and 2 ms were lost here
    assert [c.V_right_V for c, _, _ in sup.pass_held(0.003)] == [1000.0, 2000.0]
    sup.on_request(ON, 0.004, 0.004)
    sup.on_joint_state(0.1, 0.1, 0.1)             # 96 ms later: the request went stale
    assert sup.pass_held(0.1) == [] and sup.ignored == {
        'request stamped too far in the past': 1}
    sup = _running()
    for k in range(1, HELD_MAX + 2):
        sup.on_request(ON, 1e-4 * k, 1e-4 * k)
    assert sup.ignored == {'request whose joint sample never came': 1}
    sup.on_joint_state(0.1, 0.002, 0.002)
    assert [s for _, s, _ in sup.pass_held(0.002)] == [1e-4 * k for k in range(2, HELD_MAX + 2)]


def test_a_trip_or_a_hold_drops_the_held_requests():
    for stop in ('trip', 'hold'):
        sup = _running()
        sup.on_request(ON, 0.001, 0.001)
        sup.report_fault('x', 0.001) if stop == 'trip' else sup.hold('inactive')
        if stop == 'hold':
            sup.release()
        sup.on_joint_state(0.1, 0.002, 0.002)
        assert sup.pass_held(0.002) == []
