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

"""Tests of the HV amplifier's effects (current limit, discharge, play) and the robust tuner."""

import math

from hasel_ssm_ros.bench import common, control
from hasel_ssm_ros.plant.amplifier import charge_limit_C, charge_step_C, play_V
from hasel_ssm_ros.plant.joint import AntagonisticJoint, JointParams
import numpy as np
import pytest

C_F, R_OHM, H_S = 1e-10, 5.6e7, 5e-4


def _charge_history(params, volts, n, clutch=(1, 0)):
    """Hold ``volts`` on the right muscle for ``n`` samples; return its charge per pouch."""
    joint = AntagonisticJoint(params)
    out = []
    for _ in range(n):
        joint.step(volts, 0.0, *clutch)
        out.append(joint.state.charge_C[0])
    return joint, np.array(out)


def test_play_operator_has_a_loop_of_twice_its_half_width():
    up = np.linspace(0.0, 5000.0, 501)
    path = np.concatenate([up, up[::-1]])
    for w in (0.0, 100.0, 400.0):
        state, out = 0.0, []
        for v in path:
            state = play_V(v, state, w)
            out.append(state)
        out = np.array(out)
        rising, falling = out[:501], out[501:][::-1]
        mid = (up > 1000.0) & (up < 4000.0)
        np.testing.assert_allclose(falling[mid] - rising[mid], 2.0 * w, atol=1e-9)
        assert out.min() >= 0.0


def test_charge_step_caps_charging_and_discharges_through_the_bleed_only():
    ideal = charge_step_C(0.0, C_F, 5000.0, R_OHM, H_S, math.inf, 0.0)
    capped = charge_step_C(0.0, C_F, 5000.0, R_OHM, H_S, 1e-9, 0.0)
    assert capped == pytest.approx(1e-9) and ideal > capped
    q0 = C_F * 5000.0
    sink = charge_step_C(q0, C_F, 0.0, R_OHM, H_S, math.inf, 0.0)
    bleed = charge_step_C(q0, C_F, 0.0, R_OHM, H_S, math.inf, 15 * 2e8)
    assert sink < bleed < q0
    assert bleed == pytest.approx(q0 * math.exp(-H_S / ((R_OHM + 15 * 2e8) * C_F)))
    # the bleed takes its share of the current limit first
    assert charge_limit_C(2.5e-4, 8000.0, 2e8, 15, H_S) == pytest.approx(
        (2.5e-4 - 4e-5) * H_S / 15)
    assert charge_limit_C(0.0, 8000.0, 2e8, 15, H_S) == math.inf


@pytest.mark.parametrize('i_max', [2e-5, 2.5e-4])
def test_current_limit_bounds_the_muscles_charging_current(i_max):
    params = JointParams(amplifier_current_limit_A=i_max, command_delay_samples=0,
                         voltage_play_V=0.0, amplifier_bleed_resistance_ohm=0.0)
    _, q = _charge_history(params, 8000.0, 400)
    n = params.muscle_right.n_pouches
    current = n * np.diff(np.concatenate([[0.0], q])) / params.T_s_s
    assert np.max(current) <= i_max * (1.0 + 1e-9)
    free = JointParams(amplifier_current_limit_A=0.0, command_delay_samples=0,
                       voltage_play_V=0.0, amplifier_bleed_resistance_ohm=0.0)
    _, q_free = _charge_history(free, 8000.0, 400)
    if i_max < 1e-4:          # a small limit binds: the muscle charges more slowly
        assert np.max(current) > 0.9 * i_max
        assert q[50] < 0.5 * q_free[50]
    else:                     # the default is rarely reached, even by an 8 kV step
        assert np.max(n * np.diff(q_free) / params.T_s_s) < 2.0 * i_max


def test_source_only_amplifier_discharges_more_slowly_than_it_charges():
    def rise_and_fall(params):
        joint = AntagonisticJoint(params)
        q = []
        for k in range(3000):
            joint.step(6000.0 if k < 1500 else 0.0, 0.0, 1, 0)
            q.append(joint.state.charge_C[0])
        q = np.array(q)
        top = q[1499]
        rise = np.argmax(q > 0.9 * top)
        fall = np.argmax(q[1500:] < 0.1 * top)
        return rise, fall, q

    bleed = JointParams(voltage_play_V=0.0)
    rise, fall, q = rise_and_fall(bleed)
    assert fall > 2 * rise              # slower than charging (itself set by the zipping)
    sink_rise, sink_fall, _ = rise_and_fall(replace_bleed(bleed, 0.0))
    assert sink_rise == rise            # the bleed barely slows the charging ...
    assert sink_fall < 0.5 * sink_rise  # ... an amplifier that sinks discharges fast
    assert fall > 5 * sink_fall         # the source-only one through the bleed, slowly
    assert np.all(np.diff(q[1500:]) <= 0.0)


def replace_bleed(params, r_ohm):
    """Return ``params`` with another bleed resistance in ohm."""
    from dataclasses import replace
    return replace(params, amplifier_bleed_resistance_ohm=r_ohm)


def test_voltage_play_widens_the_joints_hysteresis_loop():
    def loop_width_rad(play):
        joint = AntagonisticJoint(JointParams(voltage_play_V=play, encoder_noise_rad=0.0))
        up = np.linspace(0.0, 8000.0, 8000)
        th_up = []
        for v in up:
            joint.step(v, 0.0, 1, 0)
            th_up.append(joint.theta_rad)
        th_dn = []
        for v in up[::-1]:
            joint.step(v, 0.0, 1, 0)
            th_dn.append(joint.theta_rad)
        th_dn = np.array(th_dn)[::-1]
        mid = (up > 4000.0) & (up < 6000.0)
        return float(np.mean(th_dn[mid] - np.array(th_up)[mid]))

    widths = [loop_width_rad(w) for w in (0.0, 100.0, 300.0)]
    assert widths[0] > 0.0                       # friction and the bleed alone
    assert widths[0] < widths[1] < widths[2]     # the play adds to it


def test_rig_effects_are_on_by_default_and_can_be_removed():
    p = JointParams()
    assert p.amplifier_current_limit_A > 0.0 and p.amplifier_bleed_resistance_ohm > 0.0
    assert p.voltage_play_V > 0.0
    bare = p.without_rig_effects()
    assert bare.amplifier_current_limit_A == bare.amplifier_bleed_resistance_ohm == 0.0
    assert bare.voltage_play_V == 0.0 and bare != p
    # off, a released muscle keeps no remanent charge; with the play on, at most C w
    for params, most in ((bare, 0.0), (p, 1.0)):
        joint, _ = _charge_history(params, 6000.0, 500)
        for _ in range(3000):
            joint.step(0.0, 0.0, 1, 0)
        assert joint.state.charge_C[0] <= most * 2e-10 * p.voltage_play_V + 1e-15
    with pytest.raises(ValueError, match='voltage_play_V'):
        JointParams(voltage_play_V=-1.0)


def test_lightly_damped_link_rings():
    light = JointParams().with_damping_ratio(0.1)
    assert light.damping_ratio == pytest.approx(0.1)
    assert JointParams().with_damping_ratio(JointParams().damping_ratio) == JointParams()

    def overshoot(params):
        joint = AntagonisticJoint(params)
        joint.reset(theta_rad=0.3)
        theta = [joint.step(0.0, 0.0, 0, 0) for _ in range(1500)]
        return -min(theta)

    assert overshoot(light) > 3 * max(overshoot(JointParams()), math.radians(0.5))


def _toy(gains, plant=0):
    """First-order lag with a 20 ms delay under PI, tracking a 0.5 Hz sine."""
    kp, ki = gains
    a = math.exp(-1e-3 / (0.05, 0.055, 0.045)[plant])
    n, d = 4000, 20
    r = np.sin(2 * np.pi * 0.5 * 1e-3 * np.arange(n)).tolist()
    x, integ, queue, err = 0.0, 0.0, [0.0] * d, []
    for k in range(n):
        e = r[k] - x
        integ += ki * e * 1e-3
        queue.append(kp * e + integ)
        x = a * x + (1 - a) * queue.pop(0)
        if abs(x) > 10.0:
            return {'rms': 1e3, 'osc': 1e3, 'tripped': True}
        err.append(e)
    e = np.array(err)
    return {'rms': float(np.sqrt(np.mean(e ** 2))), 'osc': control.oscillation_deg(e),
            'tripped': False}


def test_robust_tuner_returns_gains_whose_doubled_loop_stays_stable():
    def plain_cost(g):
        r = _toy(g)
        return 1e3 if r['tripped'] else r['rms']

    plain, _, _ = common.tune_pi(plain_cost, (-1.0, 2.0), (-1.0, 3.0), quick=True)
    assert _toy((2 * plain[0], 2 * plain[1]))['tripped']      # the plain optimum: no margin
    gains, cost, _, robust = common.tune_pi_robust(_toy, (-1.0, 2.0), (-1.0, 3.0), 3,
                                                   quick=True, rms_factor=1.25,
                                                   osc_factor=2.0)
    assert robust and gains[0] < plain[0]
    for plant in range(3):
        nominal = _toy(gains, plant)
        doubled = _toy((2 * gains[0], 2 * gains[1]), plant)
        assert common.loop_is_robust(nominal, doubled, rms_factor=1.25, osc_factor=2.0)
    assert cost == pytest.approx(_toy(gains)['rms'])
