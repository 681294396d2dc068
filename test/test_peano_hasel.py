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


"""The calibrated 14-pouch Peano-HASEL: fill from the geometry, the YAML, the measured step."""

import os

from hasel_ssm_ros.bench.modeling import load_hasel_params
from hasel_ssm_ros.plant.hasel import (alpha0_from_fill, design_fill_area_m2, fill_area_m2,
                                       HaselActuator, HaselParams, PouchGeometry)
from hasel_ssm_ros.plant.joint import JOINT_MUSCLE, JointParams
import numpy as np
import pytest
import yaml

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config',
                      'peano_hasel_14.yaml')

#: The published measurement of the actuator: a 5.5 kV step.
STEP_V = 5500.0
MEASURED_FINAL_M = 5.33e-3
MEASURED_RISE_S = 0.470


def _rise_10_90_s(t, y):
    """Return the 10-90 % rise time in s of a monotone step response and its final value."""
    final = y[-1]
    return t[np.argmax(y >= 0.9 * final)] - t[np.argmax(y >= 0.1 * final)], final


@pytest.fixture(scope='module')
def peano():
    """Return the actuator of config/peano_hasel_14.yaml, loaded by the package's loader."""
    return HaselActuator(load_hasel_params(CONFIG))


def test_design_fill_is_round_exactly_at_full_zipping():
    """With A = (L_p - L_e)^2 / pi the pouch becomes a circle exactly when l_e = L_e."""
    L_p, L_e = 9.86e-3, 4.94e-3
    a0 = alpha0_from_fill(L_p, L_e, 1.0)
    assert fill_area_m2(L_p, a0) == pytest.approx(design_fill_area_m2(L_p, L_e), rel=1e-12)
    assert 0.2 < a0 < 0.3
    # at alpha = pi/2 the unzipped arcs are semicircles of length L_p - L_e
    geo = PouchGeometry.build(L_p, L_e, a0)
    l_p, l_e, *_ = geo.at_alpha(np.array([0.5 * np.pi]))
    assert l_e[0] == pytest.approx(L_e, rel=1e-9)
    assert l_p[0] == pytest.approx(L_p - L_e, rel=1e-9)
    assert geo.alpha_max_rad == pytest.approx(0.5 * np.pi, abs=1e-6)
    # less liquid: the electrodes zip completely first; more: the pouch is round first
    assert PouchGeometry.build(L_p, L_e, alpha0_from_fill(L_p, L_e, 0.8)).electrode_limited
    assert not PouchGeometry.build(L_p, L_e, alpha0_from_fill(L_p, L_e, 1.2)).electrode_limited


def test_fill_ratio_round_trip_and_bad_fills():
    """alpha0 and fill_ratio convert both ways; impossible fills are refused."""
    for ratio in (0.3, 1.0, 2.0):
        p = HaselParams.from_dict({'fill_ratio': ratio})
        assert p.fill_ratio == pytest.approx(ratio, rel=1e-12)
        assert p.fill_area_m2 == pytest.approx(ratio * design_fill_area_m2(p.L_p_m, p.L_e_m))
    assert HaselParams.from_dict({'fill_ratio': 1.0}) == HaselParams()
    assert JOINT_MUSCLE.fill_ratio == pytest.approx(
        fill_area_m2(9.9e-3, 0.7) / design_fill_area_m2(9.9e-3, 4.9e-3))
    with pytest.raises(ValueError, match='fill_ratio'):
        alpha0_from_fill(9.86e-3, 4.94e-3, 0.0)
    with pytest.raises(ValueError, match='fill_ratio'):
        alpha0_from_fill(9.86e-3, 4.94e-3, 1.01 * (9.86 / 4.92) ** 2)   # more than a circle
    with pytest.raises(ValueError, match='L_e_m'):
        alpha0_from_fill(4.0e-3, 4.94e-3)
    with pytest.raises(ValueError, match='not both'):
        HaselParams.from_dict({'fill_ratio': 1.0, 'alpha0_rad': 0.3})
    with pytest.raises(ValueError, match='stiffness'):
        HaselParams.from_dict({'stiffness': 3.0})
    with pytest.raises(ValueError, match='R_ohm'):
        HaselParams.from_dict({'R_ohm': 'high'})
    with pytest.raises(ValueError, match='k_N_per_m'):
        HaselParams.from_dict({'k_N_per_m': -1.0})
    p = HaselParams.from_dict({'L_p_m': 12e-3, 'fill_ratio': 1.0})
    assert p.alpha0_rad == pytest.approx(alpha0_from_fill(12e-3, 4.94e-3))
    assert HaselParams.from_dict(HaselParams().to_dict()) == HaselParams()


def test_yaml_describes_the_published_actuator_and_is_the_default():
    """Geometry, load and film as published; lumped k and R converted per pouch (x N)."""
    with open(CONFIG) as f:
        raw = yaml.safe_load(f)
    assert 'alpha0_rad' not in raw and raw['fill_ratio'] == 1.0   # the fill, not a free angle
    p = load_hasel_params(CONFIG)
    assert p == HaselParams()
    assert (p.n_pouches, p.L_p_m, p.L_e_m, p.w_m, p.t_m, p.eps_r, p.load_kg) == (
        14, 9.86e-3, 4.94e-3, 90.25e-3, 15e-6, 3.15, 0.155)
    assert p.k_N_per_m == pytest.approx(14 * 458.18)     # springs in series: k_whole = k / N
    assert p.R_ohm == pytest.approx(14 * 3.246e7)        # branches in parallel: R_whole = R / N


def test_lumped_resistance_conversion_keeps_the_charging_time_constant(peano):
    """R C per pouch equals the lumped R_whole (N C_pouch) at every stroke."""
    p = peano.params
    x = np.linspace(0.0, peano.x_max_m[0], 7)
    tau_pouch = p.R_ohm * peano.capacitance_F(x)
    tau_lumped = (p.R_ohm / p.n_pouches) * (p.n_pouches * peano.capacitance_F(x))
    assert tau_pouch == pytest.approx(tau_lumped, rel=1e-12)


def test_threshold_in_the_hardware_region(peano):
    """The zipping threshold is 1-2 kV, where the real actuator starts to move."""
    u_th = peano.threshold_voltage_V()
    assert 1000.0 <= u_th <= 2000.0
    assert peano.static_stroke_m(0.99 * u_th) == 0.0
    assert 0.5e-3 < peano.static_stroke_m(2000.0) < 3e-3   # ~mm at 2 kV, as the hardware


def test_step_reproduces_the_measurement(peano):
    """5.5 kV step: final stroke within 10 % of 5.33 mm, 10-90 % rise within 25 % of 470 ms."""
    t = np.arange(4001) * 1e-3
    tr = peano.simulate(t, np.full(t.size, STEP_V))
    assert np.all(np.diff(tr.y) >= -1e-12)   # overdamped, no overshoot
    rise, final = _rise_10_90_s(t, tr.y)
    assert final == pytest.approx(peano.static_stroke_m(STEP_V), rel=1e-4)   # settled
    assert abs(final - MEASURED_FINAL_M) <= 0.10 * MEASURED_FINAL_M
    assert abs(rise - MEASURED_RISE_S) <= 0.25 * MEASURED_RISE_S


def test_joint_keeps_its_muscle():
    """The joint's muscles stay the earlier 15-pouch actuator, not the new defaults."""
    jp = JointParams()
    assert jp.muscle_right == jp.muscle_left == JOINT_MUSCLE != HaselParams()
    assert (JOINT_MUSCLE.n_pouches, JOINT_MUSCLE.alpha0_rad, JOINT_MUSCLE.k_N_per_m,
            JOINT_MUSCLE.R_ohm) == (15, 0.7, 458.0, 5.6e7)
    partial = JointParams.from_dict({'muscle_left': {'k_N_per_m': 480.0}})
    assert partial.muscle_left.n_pouches == 15 and partial.muscle_left.alpha0_rad == 0.7
