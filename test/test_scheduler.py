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

from hasel_ssm_ros.control.scheduler import ClutchScheduler, Phase, SchedulerParams
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest


def _run(sched, requests):
    return [sched.step(r) for r in requests]


def test_sample_counts_are_rounded_from_the_times():
    p = SchedulerParams()
    assert (p.n_eng, p.n_ramp, p.n_cool) == (30, 50, 100)
    p = SchedulerParams(tau_eng_s=0.0304, tau_ramp_s=0.0096, tau_cool_s=0.0, T_s_s=2e-3)
    assert (p.n_eng, p.n_ramp, p.n_cool) == (15, 5, 0)


def test_starts_idle_and_stays_idle_without_a_request():
    sched = ClutchScheduler(SchedulerParams())
    assert sched.phase == Phase.IDLE
    for out in _run(sched, [0] * 20):
        assert out.phase == Phase.IDLE
        assert (out.active_side, out.clutch_right, out.clutch_left) == (0, 0, 0)
        assert out.gain == 0.0 and out.hold


def test_full_sequence_with_its_timings():
    p = SchedulerParams()        # n_eng = 30, n_ramp = 50, n_cool = 100
    n_eng, n_ramp, n_cool = p.n_eng, p.n_ramp, p.n_cool
    sched = ClutchScheduler(p)
    # engaging towards the right side: n_eng samples, gain 0, voltages held at zero
    outs = _run(sched, [1] * n_eng)
    for out in outs:
        assert out.phase == Phase.ENGAGING
        assert (out.active_side, out.clutch_right, out.clutch_left) == (1, 1, 0)
        assert out.gain == 0.0 and out.hold
    # ramping: gain j / n_ramp for j = 1 .. n_ramp
    outs = _run(sched, [1] * n_ramp)
    for j, out in enumerate(outs, start=1):
        assert out.phase == Phase.RAMPING
        assert (out.active_side, out.clutch_right, out.clutch_left) == (1, 1, 0)
        assert out.gain == pytest.approx(j / n_ramp, abs=1e-15)
        assert not out.hold
    assert outs[-1].gain == 1.0
    # cooldown: a reverse request is ignored for exactly n_cool samples after the ramp
    outs = _run(sched, [-1] * n_cool)
    for out in outs:
        assert out.phase == Phase.ACTIVE
        assert (out.active_side, out.clutch_right, out.clutch_left, out.gain) == (1, 1, 0, 1.0)
        assert not out.hold
    # ... and the next sample switches, releasing the old clutch at once
    out = sched.step(-1)
    assert out.phase == Phase.ENGAGING
    assert (out.active_side, out.clutch_right, out.clutch_left) == (-1, 0, 1)
    assert out.gain == 0.0 and out.hold
    outs = _run(sched, [-1] * (n_eng - 1))
    assert all(o.phase == Phase.ENGAGING and o.clutch_left == 1 for o in outs)
    outs = _run(sched, [0] * n_ramp)
    assert [o.phase for o in outs] == [Phase.RAMPING] * n_ramp
    assert [o.gain for o in outs] == pytest.approx([j / n_ramp for j in range(1, n_ramp + 1)])
    assert all((o.active_side, o.clutch_right, o.clutch_left) == (-1, 0, 1) for o in outs)
    assert sched.step(0).phase == Phase.ACTIVE


def test_cooldown_expires_without_requests_and_a_late_request_switches_at_once():
    p = SchedulerParams(tau_eng_s=0.002, tau_ramp_s=0.003, tau_cool_s=0.004)
    sched = ClutchScheduler(p)
    _run(sched, [1] * (2 + 3))
    _run(sched, [0] * 10)              # cooldown long over
    out = sched.step(-1)
    assert out.phase == Phase.ENGAGING and out.active_side == -1
    assert (out.clutch_right, out.clutch_left) == (0, 1)


def test_requests_during_engaging_and_ramping_are_ignored():
    p = SchedulerParams(tau_eng_s=0.003, tau_ramp_s=0.004, tau_cool_s=0.0)
    sched = ClutchScheduler(p)
    outs = _run(sched, [1, -1, -1, -1, 0, -1, -1])
    assert [o.phase for o in outs] == [Phase.ENGAGING] * 3 + [Phase.RAMPING] * 4
    assert all(o.active_side == 1 for o in outs)
    # no cooldown: the still-present reverse request switches on the first ACTIVE sample
    out = sched.step(-1)
    assert out.phase == Phase.ENGAGING and out.active_side == -1


def test_zero_request_and_same_side_request_keep_the_active_side():
    sched = ClutchScheduler(SchedulerParams(0.001, 0.001, 0.0))
    _run(sched, [1, 1])
    for out in _run(sched, [0, 1, 0, 1, 0] * 10):
        assert out.phase == Phase.ACTIVE and out.active_side == 1
        assert (out.clutch_right, out.clutch_left) == (1, 0)


def test_zero_engagement_time_starts_the_ramp_on_the_trigger_sample():
    sched = ClutchScheduler(SchedulerParams(tau_eng_s=0.0, tau_ramp_s=0.002, tau_cool_s=0.0))
    outs = _run(sched, [-1, -1, -1])
    assert [o.phase for o in outs] == [Phase.RAMPING, Phase.RAMPING, Phase.ACTIVE]
    assert [o.gain for o in outs] == [0.5, 1.0, 1.0]
    assert all((o.clutch_right, o.clutch_left) == (0, 1) for o in outs)


def test_zero_ramp_time_goes_from_engaging_to_active():
    sched = ClutchScheduler(SchedulerParams(tau_eng_s=0.002, tau_ramp_s=0.0, tau_cool_s=0.002))
    outs = _run(sched, [1, 1, -1, -1, -1])
    assert [o.phase for o in outs] == [Phase.ENGAGING] * 2 + [Phase.ACTIVE] * 2 + [
        Phase.ENGAGING]
    assert [o.gain for o in outs] == [0.0, 0.0, 1.0, 1.0, 0.0]
    assert outs[-1].active_side == -1


def test_all_zero_times_switch_on_the_trigger_sample():
    sched = ClutchScheduler(SchedulerParams(0.0, 0.0, 0.0))
    outs = _run(sched, [1, -1, 0, 1])
    assert [o.active_side for o in outs] == [1, -1, -1, 1]
    assert all(o.phase == Phase.ACTIVE and o.gain == 1.0 and not o.hold for o in outs)
    assert [(o.clutch_right, o.clutch_left) for o in outs] == [(1, 0), (0, 1), (0, 1), (1, 0)]


def test_all_zero_transition_with_cooldown_counts_from_the_next_sample():
    sched = ClutchScheduler(SchedulerParams(0.0, 0.0, 0.003))
    outs = _run(sched, [1, -1, -1, -1, -1])
    assert [o.active_side for o in outs] == [1, 1, 1, 1, -1]


def test_reset_returns_to_idle():
    sched = ClutchScheduler(SchedulerParams(0.001, 0.001, 0.1))
    _run(sched, [1, 1, 1])
    sched.reset()
    assert sched.phase == Phase.IDLE and sched.active_side == 0 and sched.cooldown_left == 0
    out = sched.step(-1)                 # no cooldown left after the reset
    assert out.phase == Phase.ENGAGING and out.active_side == -1


def test_phase_compares_as_its_name():
    assert Phase.ACTIVE == 'ACTIVE'
    assert str(Phase.RAMPING) == 'RAMPING'


@settings(max_examples=200, deadline=None)
@given(requests=st.lists(st.sampled_from([-1, 0, 1]), min_size=1, max_size=400),
       n_eng=st.integers(0, 5), n_ramp=st.integers(0, 5), n_cool=st.integers(0, 8))
def test_invariants_over_random_request_streams(requests, n_eng, n_ramp, n_cool):
    sched = ClutchScheduler(SchedulerParams(n_eng * 1e-3, n_ramp * 1e-3, n_cool * 1e-3))
    prev = None
    for r in requests:
        out = sched.step(r)
        assert not (out.clutch_right and out.clutch_left)
        assert out.clutch_right in (0, 1) and out.clutch_left in (0, 1)
        assert 0.0 <= out.gain <= 1.0
        assert out.hold == (out.phase in (Phase.IDLE, Phase.ENGAGING))
        if out.hold:
            assert out.gain == 0.0
        if out.active_side == 1:
            assert (out.clutch_right, out.clutch_left) == (1, 0)
        elif out.active_side == -1:
            assert (out.clutch_right, out.clutch_left) == (0, 1)
        else:
            assert out.phase == Phase.IDLE
        if prev is not None and out.active_side != prev.active_side:
            # a switch always starts where the sequence starts: engaging (or the first
            # ramp sample, or ACTIVE when both phases are zero-length), with a request for it
            assert out.active_side == r
            expected = (Phase.ENGAGING if n_eng else Phase.RAMPING if n_ramp
                        else Phase.ACTIVE)
            assert out.phase == expected
        prev = out


@pytest.mark.parametrize('kwargs, name', [
    ({'tau_eng_s': -0.01}, 'tau_eng_s'),
    ({'tau_ramp_s': math.nan}, 'tau_ramp_s'),
    ({'tau_cool_s': math.inf}, 'tau_cool_s'),
    ({'T_s_s': 0.0}, 'T_s_s'),
    ({'T_s_s': '1e-3'}, 'T_s_s'),
    ({'tau_eng_s': 1e300, 'T_s_s': 1e-300}, 'tau_eng_s'),
])
def test_params_refuse_bad_values(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SchedulerParams(**kwargs)


def test_scheduler_refuses_bad_params_and_requests():
    with pytest.raises(ValueError, match='SchedulerParams'):
        ClutchScheduler({'tau_eng_s': 0.03})
    sched = ClutchScheduler(SchedulerParams())
    for bad in (2, -2, 0.5, math.nan, 'left', None):
        with pytest.raises(ValueError, match='request_side'):
            sched.step(bad)
