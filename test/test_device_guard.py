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
The device's own limits (``device.guard``): what it drives, whatever the host commands.

Issue 24, "defence in depth": the driven voltage never rises more than dV_max per period, both
clutches are never driven, no voltage on a clutch engaged for less than tau_eng; a violating
command is not applied and latches LIMIT.  The rule never trips on a legitimate supervisor
stream with lost or late datagrams (the control pipeline's own commands through a lossy
channel).  Through the FakeDevice too, over UDP.
"""

import os
import time

from hasel_ssm_ros.control.pipeline import ControllerConfig, ControlPipeline
from hasel_ssm_ros.device import protocol as bp
from hasel_ssm_ros.device.client import BridgeClient
from hasel_ssm_ros.device.fake_device import FakeDevice
from hasel_ssm_ros.device.guard import DeviceLimits, OutputGuard, SAFE_OUTPUTS
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

LIMITS = DeviceLimits(V_max_V=8000.0, dV_max_V=20.0, dV_trip_V=200.0, tau_eng_periods=20)
GUARD_S = 60.0


def _engaged(guard, side=0, periods=20):
    """Hold the clutch of ``side`` engaged at 0 V for ``periods``."""
    out = [0.0, 0.0, 0, 0]
    out[2 + side] = 1
    for _ in range(periods):
        guard.step(tuple(out))
    return guard


def test_the_limits_validate_and_default_dv_trip_to_fifty_dv_max():
    assert DeviceLimits(dV_max_V=20.0).dV_trip_V == 1000.0
    assert DeviceLimits(dV_max_V=400.0).dV_trip_V == 8000.0          # at most the range
    for kwargs, problem in (({'V_max_V': 9000.0}, 'above the protocol range'),
                            ({'dV_max_V': 0.0}, 'dV_max_V must be'),
                            ({'dV_trip_V': 10.0}, 'dV_trip_V must be in'),
                            ({'tau_eng_periods': -1}, 'tau_eng_periods')):
        with pytest.raises(ValueError, match=problem):
            DeviceLimits(**kwargs)


def test_a_command_stepping_more_than_dv_max_is_followed_at_dv_max_per_period():
    guard = _engaged(OutputGuard(LIMITS))
    driven = [guard.step((150.0, 0.0, 1, 0))[0] for _ in range(10)]
    assert driven == [20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 140.0, 150.0, 150.0, 150.0]
    assert guard.violation is None
    assert guard.step((0.0, 0.0, 1, 0)) == (0.0, 0.0, 1, 0)     # falls at once


def test_a_command_more_than_dv_trip_above_what_is_driven_latches_limit():
    guard = _engaged(OutputGuard(LIMITS))
    assert guard.step((200.0, 0.0, 1, 0)) == (20.0, 0.0, 1, 0)     # 200 V ahead: followed
    assert guard.step((220.0 + 0.5, 0.0, 1, 0)) == SAFE_OUTPUTS    # 200.5 V ahead of 20 V
    assert 'is 200.5 V above the driven 20 V (dV_trip_V 200 V)' in guard.violation
    for cmd in ((0.0, 0.0, 1, 0), (20.0, 0.0, 1, 0), SAFE_OUTPUTS):
        assert guard.step(cmd) == SAFE_OUTPUTS                    # latched
    assert guard.n_violations == 1 and guard.engaged_periods == (0, 0)
    assert guard.clear() and guard.violation is None
    # after the clear everything starts from 0 V and released clutches
    assert guard.step((20.0, 0.0, 1, 0)) == SAFE_OUTPUTS
    assert 'engaged for 0 periods (tau_eng 20 periods)' in guard.violation


def test_energising_a_clutch_younger_than_tau_eng_latches_limit():
    guard = _engaged(OutputGuard(LIMITS), periods=19)
    assert guard.engaged_periods == (19, 0)
    assert guard.step((20.0, 0.0, 1, 0)) == SAFE_OUTPUTS
    assert 'V_right_V 20 V on a right clutch engaged for 19 periods' in guard.violation
    guard = _engaged(OutputGuard(LIMITS), periods=20)
    assert guard.step((20.0, 0.0, 1, 0)) == (20.0, 0.0, 1, 0)
    # engaging and energising in the same command (the finding's 0 -> 8000 V)
    guard = OutputGuard(LIMITS)
    assert guard.step((8000.0, 0.0, 1, 0)) == SAFE_OUTPUTS and guard.violation
    # a side switch: the new side waits its own tau_eng
    guard = _engaged(OutputGuard(LIMITS), side=0)
    guard.step((20.0, 0.0, 1, 0))
    assert guard.step((0.0, 0.0, 0, 1)) == (0.0, 0.0, 0, 1)
    assert guard.step((0.0, 20.0, 0, 1)) == SAFE_OUTPUTS
    assert 'left clutch engaged for 1 periods' in guard.violation


@pytest.mark.parametrize('cmd, problem', [
    ((0.0, 0.0, 1, 1), 'both clutches engaged'),
    ((20.0, 0.0, 0, 0), 'V_right_V 20 V on the released right clutch'),
    ((0.0, 20.0, 1, 0), 'V_left_V 20 V on the released left clutch'),
    ((float('nan'), 0.0, 1, 0), 'is not a voltage'),
    ((-1.0, 0.0, 1, 0), 'is not a voltage'),
])
def test_both_clutches_and_voltage_on_a_released_side_latch_limit(cmd, problem):
    guard = _engaged(OutputGuard(LIMITS))
    assert guard.step(cmd) == SAFE_OUTPUTS
    assert problem in guard.violation


def test_a_voltage_above_the_device_v_max_latches_limit():
    guard = _engaged(OutputGuard(DeviceLimits(V_max_V=100.0, dV_max_V=20.0)))
    for _ in range(5):
        guard.step((100.0, 0.0, 1, 0))
    assert guard.driven == (100.0, 0.0, 1, 0)
    assert guard.step((100.5, 0.0, 1, 0)) == SAFE_OUTPUTS
    assert 'above V_max_V 100 V' in guard.violation


commands = st.one_of(
    st.none(),
    st.tuples(st.floats(0.0, 8000.0, width=32), st.floats(0.0, 8000.0, width=32),
              st.integers(0, 1), st.integers(0, 1)),
    st.tuples(st.floats(0.0, 400.0), st.just(0.0), st.just(1), st.just(0)))


@settings(deadline=None, max_examples=200)
@given(cmds=st.lists(commands, max_size=300), n_eng=st.integers(0, 30),
       clear_every=st.integers(5, 100))
def test_whatever_is_commanded_what_is_driven_keeps_the_invariants(cmds, n_eng, clear_every):
    limits = DeviceLimits(V_max_V=8000.0, dV_max_V=20.0, tau_eng_periods=n_eng)
    guard = OutputGuard(limits)
    prev, age = SAFE_OUTPUTS, [0, 0]
    for k, cmd in enumerate(cmds):
        if k % clear_every == 0:
            guard.clear()
        out = guard.step(cmd)
        for i in (0, 1):
            assert out[i] - prev[i] <= limits.dV_max_V              # rises <= dV_max
            assert 0.0 <= out[i] <= limits.V_max_V
            if out[i] > 0.0:                                      # energised: engaged long
                assert out[2 + i] and age[i] >= n_eng
        assert not (out[2] and out[3])
        if cmd is not None and out != SAFE_OUTPUTS:
            assert out[2:] == tuple(cmd[2:])                      # clutches as commanded
            assert all(o <= c for o, c in zip(out[:2], cmd[:2]))  # never above the command
        age = [a + 1 if c else 0 for a, c in zip(age, out[2:])]
        prev = out


def _supervisor_stream(seed, n=2500):
    """Return the control pipeline's commands (scheduler, safety) for a random open loop."""
    import numpy as np
    rng = np.random.default_rng(seed)
    pipe = ControlPipeline(ControllerConfig(mode='open_loop'))
    out, u = [], float(rng.choice([-1.0, 1.0]) * rng.uniform(2000.0, 8000.0))
    for k in range(1, n + 1):
        if k % int(rng.integers(50, 400)) == 0:
            u = float(rng.choice([-1.0, 1.0, 0.0]) * rng.uniform(0.0, 8000.0))
        r = pipe.step(0.0, 0.0, u_open_V=u)
        out.append((bp.float32(r.V_right_V), bp.float32(r.V_left_V), r.clutch_right,
                    r.clutch_left))
    return out


@settings(deadline=None, max_examples=25)
@given(seed=st.integers(0, 2 ** 31), data=st.data())
def test_a_legitimate_supervisor_stream_with_lost_and_late_datagrams_never_trips(seed, data):
    stream = _supervisor_stream(seed)
    n = len(stream)
    # isolated losses (never two in a row) and arrivals one period late, anywhere
    lost = set(data.draw(st.lists(st.integers(1, n - 1), max_size=40)))
    lost = {k for k in lost if k - 1 not in lost}
    late = set(data.draw(st.lists(st.integers(1, n - 1), max_size=40))) - lost
    guard = OutputGuard(DeviceLimits(V_max_V=8000.0, dV_max_V=20.0, tau_eng_periods=20))
    arrived = {}                     # period -> indices of the commands arriving in it
    for k in range(n):
        if k not in lost:
            arrived.setdefault(k + (k in late), []).append(k)
    in_force = None
    for k in range(n):
        newest = max(arrived.get(k, [-1]))
        if newest > (in_force if in_force is not None else -1):
            in_force = newest
        guard.step(stream[in_force] if in_force is not None else None)
        assert guard.violation is None, (k, in_force, stream[in_force], guard.violation)
    assert max(v for c in stream for v in c[:2]) > 0.0        # the stream did energise


def test_the_fake_device_applies_its_limits_and_a_clear_at_0_v_releases_the_latch():
    key = os.urandom(32)
    with FakeDevice(key=key, watchdog_s=0.5) as dev, BridgeClient(dev.address, key=key) as c:
        c.open_session(GUARD_S)

        def run(cmd, periods):
            k_end, t_end = dev.tick + periods, time.monotonic() + GUARD_S
            out = []
            while dev.tick < k_end:
                assert time.monotonic() < t_end
                c.send_command(*cmd)
                out += c.poll(0.002)
            return out

        run((0.0, 0.0, 1, 0), 25)                 # engaged for > 20 ms
        samples = run((100.0, 0.0, 1, 0), 20)
        rises = [b.V_right_V - a.V_right_V for a, b in zip(samples, samples[1:])]
        assert max(rises) <= 20.0 and samples[-1].V_right_V == 100.0
        samples = run((3000.0, 0.0, 1, 0), 20)
        assert samples[-1].status & bp.STATUS_LIMIT and samples[-1].outputs_off
        assert dev.n_limit_violations == 1 and 'above the driven 100 V' in dev.last_violation
        samples = run((0.0, 0.0, 1, 0), 10)      # latched: 0 V does not clear it
        assert all(s.status & bp.STATUS_LIMIT for s in samples[-5:])
        c.clear_faults()
        samples = run((0.0, 0.0, 0, 0), 10)
        assert not samples[-1].status & bp.STATUS_LIMIT
        assert dev.n_limit_violations == 1
