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


"""Tests of the stepping single-muscle plant (a HASEL on a hanging load, 1 kHz)."""

from hasel_ssm_ros.limits import T_S_S
from hasel_ssm_ros.plant.hasel import HaselActuator, HaselParams
from hasel_ssm_ros.plant.muscle import SENSOR_NOISE_M, SingleMuscle
import numpy as np
import pytest


def _run(muscle, u):
    """Step through ``u``; return (measured, true) strokes after each sample."""
    meas, true = [], []
    for v in u:
        meas.append(muscle.step(v))
        true.append(muscle.stroke_m)
    return np.array(meas), np.array(true)


def _applied(u, delay, tau_s, T_s=T_S_S):
    """Return the amplifier output held over each sample: delayed, clipped, filtered."""
    u = np.clip(np.concatenate([np.zeros(delay), np.asarray(u, float)])[:len(u)], 0.0, 8000.0)
    a = np.exp(-T_s / tau_s) if tau_s > 0 else 0.0
    out = np.empty_like(u)
    prev = 0.0
    for k, v in enumerate(u):
        prev = v + (prev - v) * a
        out[k] = prev
    return out


@pytest.mark.parametrize('delay,tau_s', [(0, 0.0), (1, 0.01), (2, 0.02)])
def test_agrees_with_hasel_simulate_step_and_ramp(delay, tau_s):
    """Same applied voltage: the stepped plant follows HaselActuator.simulate."""
    act = HaselActuator()
    step = np.full(1500, 5500.0)
    ramp = np.concatenate([np.linspace(0.0, 8000.0, 2000), np.linspace(8000.0, 0.0, 2000)])
    for u in (step, ramp):
        muscle = SingleMuscle(amplifier_time_constant_s=tau_s, command_delay_samples=delay,
                              sensor_noise_m=0.0)
        meas, true = _run(muscle, u)
        assert np.array_equal(meas, true)   # no noise: the reading is the stroke
        t = np.arange(len(u) + 1) * T_S_S
        ref = act.simulate(t, np.append(_applied(u, delay, tau_s), 0.0)).y[1:]
        assert np.max(np.abs(true - ref)) < 1e-9 * np.max(ref)
        assert np.max(ref) > 1e-3


def test_delay_and_amplifier_lag_slow_the_response():
    """With delay and lag the stroke starts later than without them."""
    fast = SingleMuscle(amplifier_time_constant_s=0.0, command_delay_samples=0,
                        sensor_noise_m=0.0)
    slow = SingleMuscle(amplifier_time_constant_s=0.02, command_delay_samples=2,
                        sensor_noise_m=0.0)
    u = np.full(300, 5500.0)
    _, y_fast = _run(fast, u)
    _, y_slow = _run(slow, u)
    assert np.all(y_slow <= y_fast + 1e-15)
    assert y_slow[50] < y_fast[50]
    assert slow.voltage_V == pytest.approx(5500.0, rel=1e-4)


def test_reset_restores_rest_and_reproduces_the_run():
    """reset() returns to rest; the same inputs then give the same readings."""
    muscle = SingleMuscle(seed=3)
    u = np.linspace(0.0, 7000.0, 400)
    first, _ = _run(muscle, u)
    assert muscle.stroke_m > 0.0 and muscle.time_s == pytest.approx(0.4)
    muscle.reset()
    assert muscle.stroke_m == 0.0 and muscle.time_s == 0.0 and muscle.voltage_V == 0.0
    again, _ = _run(muscle, u)
    assert np.array_equal(first, again)


def test_seed_sets_the_noise_only():
    """The same seed gives the same readings, another seed other noise but the same stroke."""
    u = np.full(500, 6000.0)
    a_meas, a_true = _run(SingleMuscle(seed=1), u)
    b_meas, b_true = _run(SingleMuscle(seed=1), u)
    c_meas, c_true = _run(SingleMuscle(seed=2), u)
    assert np.array_equal(a_meas, b_meas)
    assert not np.array_equal(a_meas, c_meas)
    assert np.array_equal(a_true, c_true)
    m = SingleMuscle(seed=1)
    m.reset(seed=2)
    assert np.array_equal(_run(m, u)[0], c_meas)


def test_sensor_noise_level():
    """The reading scatters around the true stroke with the stated standard deviation."""
    meas, true = _run(SingleMuscle(seed=5), np.full(5000, 4000.0))   # > 4096: noise refill
    err = meas - true
    assert abs(np.mean(err)) < 0.1 * SENSOR_NOISE_M
    assert np.std(err) == pytest.approx(SENSOR_NOISE_M, rel=0.1)
    assert SENSOR_NOISE_M < 1e-2 * SingleMuscle().actuator.static_stroke_m(4000.0)


def test_voltage_clipped_to_the_amplifier_range():
    """Negative commands act as 0 V, commands above V_max as V_max."""
    a = SingleMuscle(sensor_noise_m=0.0)
    b = SingleMuscle(sensor_noise_m=0.0)
    assert a.V_max_V == HaselParams().V_max_V == 8000.0
    assert _run(a, np.full(50, -300.0))[1].max() == 0.0
    ya = _run(a, np.full(300, 1e6))[1]
    yb = _run(b, np.concatenate([np.zeros(50), np.full(300, 8000.0)]))[1][50:]
    assert np.array_equal(ya, yb)
    assert a.voltage_V <= a.V_max_V


def test_non_finite_input_refused_and_bad_construction():
    """Non-finite voltages raise ValueError (state unchanged); bad options are refused."""
    muscle = SingleMuscle()
    muscle.step(3000.0)
    x = muscle.stroke_m
    for bad in (float('nan'), float('inf'), -float('inf')):
        with pytest.raises(ValueError, match='V_V'):
            muscle.step(bad)
    assert muscle.stroke_m == x
    with pytest.raises(ValueError, match='u_V'):
        muscle.simulate([0.0, float('nan')])
    with pytest.raises(ValueError, match='pouch_spread'):
        SingleMuscle(HaselParams(pouch_spread=0.05))
    with pytest.raises(ValueError, match='params'):
        SingleMuscle(params={'k_N_per_m': 1.0})
    with pytest.raises(ValueError, match='T_s_s'):
        SingleMuscle(T_s_s=0.0)
    with pytest.raises(ValueError, match='command_delay_samples'):
        SingleMuscle(command_delay_samples=-1)
    with pytest.raises(ValueError, match='sensor_noise_m'):
        SingleMuscle(sensor_noise_m=float('nan'))


def test_simulate_matches_stepping_and_settles_on_the_static_stroke():
    """simulate(u) returns what step() would; a long 5.5 kV hold reaches the static stroke."""
    u = np.full(3000, 5500.0)
    a = SingleMuscle(seed=4)
    b = SingleMuscle(seed=4)
    y = a.simulate(u)
    assert y.shape == (3000,)
    assert np.array_equal(y, _run(b, u)[0])
    assert a.stroke_m == pytest.approx(a.actuator.static_stroke_m(5500.0), rel=1e-4)
