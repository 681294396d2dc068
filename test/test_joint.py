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

"""Tests of the antagonistic HASEL-clutch joint simulator."""

import math
from pathlib import Path

from hasel_ssm_ros.plant.hasel import HaselParams
from hasel_ssm_ros.plant.joint import AntagonisticJoint, JointParams, LEFT, RIGHT
import numpy as np
import pytest
import yaml

CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'antagonistic_joint.yaml'


@pytest.fixture()
def joint():
    """Return the nominal joint at rest."""
    return AntagonisticJoint(seed=3)


def _hold(joint, n, v_r=0.0, v_l=0.0, c_r=0, c_l=0):
    """Hold one command for ``n`` samples; return the true angles."""
    out = []
    for _ in range(n):
        joint.step(v_r, v_l, c_r, c_l)
        out.append(joint.theta_rad)
    return np.array(out)


@pytest.mark.parametrize('side', [RIGHT, LEFT])
def test_released_clutch_transmits_no_muscle_force(joint, side):
    v_r, v_l = (8000.0, 0.0) if side == RIGHT else (0.0, 8000.0)
    theta = _hold(joint, 1500, v_r, v_l, 0, 0)
    st = joint.state
    i = 0 if side == RIGHT else 1
    assert st.stroke_m[i] > 5e-3          # the muscle itself contracts ...
    assert st.tendon_force_N == (0.0, 0.0)  # ... but nothing reaches the tendon
    assert np.max(np.abs(theta)) < 1e-9
    # engaging now grips the tendon at the contracted length: no motion ...
    c_r, c_l = (1, 0) if side == RIGHT else (0, 1)
    theta = _hold(joint, 1000, v_r, v_l, c_r, c_l)
    assert np.max(np.abs(theta)) < math.radians(0.5)
    # ... the scheduler's order is needed: release, relax, engage at rest, then energise
    _hold(joint, 1000)
    _hold(joint, 50, 0.0, 0.0, c_r, c_l)
    theta = _hold(joint, 1500, v_r, v_l, c_r, c_l)
    assert side * theta[-1] > math.radians(30.0)


@pytest.mark.parametrize('side', [RIGHT, LEFT])
def test_quasi_static_angle_rises_monotonically_with_voltage(joint, side):
    n = 20000                                   # 0 -> 8 kV in 20 s, far slower than the joint
    volts = np.linspace(0.0, 8000.0, n)
    c_r, c_l = (1, 0) if side == RIGHT else (0, 1)
    theta = np.empty(n)
    for k, v in enumerate(volts):
        joint.step(v if side == RIGHT else 0.0, v if side == LEFT else 0.0, c_r, c_l)
        theta[k] = side * joint.theta_rad
    thr = joint.threshold_voltage_V(side)
    assert np.all(np.diff(theta) > -1e-7)       # never moves back while the voltage rises
    above = volts > thr + 500.0
    assert np.all(np.diff(theta[above]) > 0.0)  # strictly rising above the threshold
    assert theta[-1] > math.radians(35.0)
    assert np.max(np.abs(theta[volts < thr - 100.0])) < math.radians(0.2)
    # the static map is monotone, odd, and the slow ramp stays within the friction band
    grid = np.linspace(0.0, 8000.0, 400)
    static = side * joint.static_angle_rad(side * grid)
    assert np.all(np.diff(static) >= 0.0) and static[-1] > static[0]
    p = joint.params
    band = p.joint_friction_N_m / (p.payload_kg * p.g_m_per_s2 * p.payload_arm_m
                                   + p.joint_stiffness_N_m_per_rad)
    lag = np.interp(volts[above], grid, static) - theta[above]
    assert np.all(lag > -0.2 * band) and np.all(lag < 2.0 * band)


def test_static_map_is_zero_below_threshold_and_antisymmetric(joint):
    thr = joint.threshold_voltage_V()
    assert 1500.0 < thr < 2500.0
    assert joint.static_angle_rad(0.9 * thr) == 0.0
    u = np.linspace(-8000.0, 8000.0, 101)
    np.testing.assert_allclose(joint.static_angle_rad(u), -joint.static_angle_rad(-u))


def test_clutch_slips_beyond_its_holding_force():
    joint = AntagonisticJoint(JointParams(clutch_hold_force_N=0.5))
    forces = []
    for _ in range(2000):
        joint.step(8000.0, 0.0, 1, 0)
        forces.append(joint.state.tendon_force_N[0])
    assert max(forces) == pytest.approx(0.5, rel=1e-6)   # capped at F_hold ...
    assert joint.state.slip_offset_m[0] > 1e-3           # ... by slipping
    nominal = AntagonisticJoint()
    _hold(nominal, 2000, 8000.0, 0.0, 1, 0)
    assert joint.theta_rad < 0.5 * nominal.theta_rad


def test_engagement_takes_finite_time(joint):
    _hold(joint, 1500, 6000.0, 0.0, 0, 0)     # muscle pre-contracted, clutch released
    delay = joint.params.command_delay_samples
    _hold(joint, delay, 6000.0, 0.0, 1, 0)    # the command is still in transit
    assert joint.state.engagement[0] == 0.0
    joint.step(6000.0, 0.0, 1, 0)
    early = joint.state.engagement[0]
    _hold(joint, 60, 6000.0, 0.0, 1, 0)
    late = joint.state.engagement[0]
    tau = joint.params.clutch_engage_time_s
    assert early == pytest.approx(1.0 - math.exp(-joint.params.T_s_s / tau), rel=1e-9)
    assert late > 0.99
    _hold(joint, delay + 1, 0.0, 0.0, 0, 0)
    assert 0.0 < joint.state.engagement[0] < 1.0   # release is not instantaneous either


def test_amplifier_lags_the_command(joint):
    p = joint.params
    _hold(joint, p.command_delay_samples + 1, 8000.0, 0.0, 1, 0)
    tau = p.amplifier_time_constant_s
    assert joint.state.muscle_voltage_V[0] == pytest.approx(
        8000.0 * (1.0 - math.exp(-p.T_s_s / tau)), rel=1e-9)
    _hold(joint, int(10 * tau / p.T_s_s), 8000.0, 0.0, 1, 0)
    assert joint.state.muscle_voltage_V[0] == pytest.approx(8000.0, rel=1e-3)


def test_memory_effects_give_hysteresis_and_history_dependence(joint):
    up = np.linspace(0.0, 8000.0, 8000)
    theta_up = np.array([joint.step(v, 0.0, 1, 0) for v in up])
    theta_dn = np.array([joint.step(v, 0.0, 1, 0) for v in up[::-1]])[::-1]
    mid = (up > 4000.0) & (up < 6000.0)
    assert np.mean(theta_dn[mid] - theta_up[mid]) > math.radians(1.0)
    # clutch engaged while the link is held away from rest: a different steady angle
    a = AntagonisticJoint()
    _hold(a, 5, 0.0, 0.0, 1, 0)
    b = AntagonisticJoint()
    b.reset(theta_rad=0.3)
    _hold(b, 5, 0.0, 0.0, 1, 0)
    ta = _hold(a, 3000, 5000.0, 0.0, 1, 0)[-1]
    tb = _hold(b, 3000, 5000.0, 0.0, 1, 0)[-1]
    assert abs(tb - ta) > math.radians(2.0)


def test_internal_transients_are_fast_against_slow_references(joint):
    _hold(joint, 10, 0.0, 0.0, 1, 0)
    theta = _hold(joint, 2000, 6000.0, 0.0, 1, 0)
    final = theta[-1]
    settled = np.nonzero(np.abs(theta - final) > 0.05 * abs(final))[0][-1] + 1
    assert settled * joint.params.T_s_s < 0.5   # 95 % settling in well under a second


def test_encoder_is_quantised_noisy_and_reproducible():
    q = 2.0 * math.pi / 4096
    a, b = AntagonisticJoint(seed=11), AntagonisticJoint(seed=11)
    ra = [a.step(4000.0, 0.0, 1, 0) for _ in range(500)]
    rb = [b.step(4000.0, 0.0, 1, 0) for _ in range(500)]
    assert ra == rb
    counts = np.array(ra) / q
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    a.reset()
    readings = {a.measure() for _ in range(200)}
    assert len(readings) > 1 and max(abs(r) for r in readings) < 5 * q


def test_bad_input_is_refused_with_a_named_reason(joint):
    with pytest.raises(ValueError, match='finite'):
        joint.step(float('nan'), 0.0, 1, 0)
    with pytest.raises(ValueError, match='tendon_stiffness_N_per_m'):
        JointParams(tendon_stiffness_N_per_m=-1.0)
    with pytest.raises(ValueError, match='pouch_spread'):
        JointParams(muscle_left=HaselParams(pouch_spread=0.05))
    with pytest.raises(ValueError, match='unknown joint parameter'):
        JointParams.from_dict({'pulley_radius': 0.01})
    with pytest.raises(ValueError, match='theta_rad'):
        joint.reset(theta_rad=3.0)


def test_variants_are_reproducible_and_differ_from_nominal():
    nominal = JointParams()
    assert nominal.variant(0) == nominal
    v1, v1b, v2 = nominal.variant(1), nominal.variant(1), nominal.variant(2)
    assert v1 == v1b and v1 != v2 and v1 != nominal
    assert v1.muscle_right != v1.muscle_left
    u = np.linspace(-8000.0, 8000.0, 41)
    g0 = AntagonisticJoint(nominal).static_angle_rad(u)
    g1 = AntagonisticJoint(v1).static_angle_rad(u)
    rel = np.max(np.abs(g1 - g0)) / np.max(np.abs(g0))
    assert 0.01 < rel < 0.5


def test_config_file_holds_the_defaults():
    with open(CONFIG) as f:
        data = yaml.safe_load(f)
    assert JointParams.from_dict(data) == JointParams()
    assert JointParams.from_dict(JointParams().to_dict()) == JointParams()
