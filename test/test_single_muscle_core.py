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

"""Issue 11, finding 2: the core of the single-muscle layout (no rclpy)."""

import random
import re

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.safety import SafetyLimits, SafetyStage, SideCommand
from hasel_ssm_ros.control.stages import check_joint_model, FeedbackStage, FeedforwardStage
from hasel_ssm_ros.control.supervisor import Supervisor, WatchdogLimits
from hasel_ssm_ros.model.slow_manifold import SlowManifold
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

V_MAX = 8000.0


def _model(unit='m', u_min=0.0, u_max=V_MAX, slope=1.5e-6):
    return SlowManifold(coefficients=np.array([0.0, slope]), u_min=u_min, u_max=u_max,
                        input_unit='V', output_unit=unit)


def test_the_single_muscle_pi_stops_integrating_below_0_V_and_above_V_max():
    stage = FeedbackStage(0.0, 1e5, 1e-3, 1.0, V_MAX, 1e9)
    for _ in range(20):            # the stroke is above its target: the error asks for less
        v_fb = stage.update(0.002, 0.003, 0.0, 1, False, 0.0)
        assert stage.pi.frozen and v_fb == 0.0     # V_ff + V_fb would go below 0 V: frozen
    assert stage.pi.integral_rad_s == 0.0
    for _ in range(2):             # asks for more: integrates (trapezoid: from the 2nd)
        v_fb = stage.update(0.004, 0.003, 0.0, 1, False, 0.0)
        assert not stage.pi.frozen
    assert v_fb > 0.0
    stage.reset()
    for _ in range(20):            # at V_max already, the error asks for more: frozen
        stage.update(0.004, 0.003, V_MAX, 1, False, V_MAX)
        assert stage.pi.frozen
    for _ in range(2):             # asks for less: integrates
        stage.update(0.002, 0.003, V_MAX, 1, False, V_MAX)
        assert not stage.pi.frozen
    assert stage.pi.integral_rad_s < 0.0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.01, 0.01), st.floats(0.0, V_MAX)), min_size=1,
                max_size=40))
def test_the_single_muscle_integrator_never_winds_into_a_violated_bound(samples):
    stage = FeedbackStage(1e4, 1e6, 1e-3, 1.0, V_MAX, 1e9)
    for e_m, v_ff in samples:
        before = stage.pi.integral_rad_s
        v_fb = stage.update(0.005 + e_m, 0.005, v_ff, 1, False, v_ff)
        moved = stage.pi.integral_rad_s - before
        total = v_ff + v_fb
        assert not (total < 0.0 and moved < 0.0), (total, moved)
        assert not (total > V_MAX and moved > 0.0), (total, moved)


def test_a_model_of_the_other_unit_is_refused_in_one_line_naming_both():
    with pytest.raises(ValueError, match=re.escape('maps V -> rad, but parameter output_unit '
                                                   "is 'm'")):
        check_joint_model(_model('rad'), 'm')
    with pytest.raises(ValueError, match='must map V to rad, got V -> m'):
        check_joint_model(_model('m'))                # the antagonistic rule as before
    check_joint_model(_model('m'), 'm', (0.0, V_MAX))
    check_joint_model(_model('rad', -V_MAX, V_MAX))   # signed joint models: no range check


def test_a_single_muscle_takes_only_models_calibrated_within_0_to_V_max():
    stage = FeedforwardStage(None, V_MAX, 'm', 0.0)
    with pytest.raises(ValueError, match=re.escape('calibrated on [-1000, 8000] V, outside '
                                                   'the voltages the muscle takes [0, 8000]')):
        stage.set_model(_model(u_min=-1000.0))
    assert stage.model is None
    stage.set_model(_model(u_min=500.0, u_max=7000.0))
    assert stage.compute(-1.0) == pytest.approx(500.0)      # the inverse keeps its range
    assert stage.compute(1.0) == pytest.approx(7000.0)
    assert stage.compute(0.003) == pytest.approx(2000.0)
    joint = FeedforwardStage(_model('rad', -V_MAX, V_MAX, 1e-4), V_MAX)
    assert joint.compute(-0.4) == pytest.approx(-4000.0)   # antagonistic: signed, as before


def test_the_stroke_bounds_trip_in_m_and_say_so():
    limits = SafetyLimits(theta_min_rad=-0.002, theta_max_rad=0.03, observable_unit='m')
    stage = SafetyStage(limits)
    assert stage.apply(SideCommand(100.0, 0.0, 1, 0), 0.01).command.V_right_V == 20.0
    result = stage.apply(SideCommand(100.0, 0.0, 1, 0), 0.031)
    assert result.command == SideCommand(0.0, 0.0, 0, 0)
    assert result.fault == 'stroke s_m=0.031 outside [-0.002, 0.03] m'
    sup = Supervisor(limits, WatchdogLimits(max_angle_step_rad=0.002,
                                            max_speed_rad_per_s=0.5))
    sup.on_joint_state(0.001, 1.0, 1.0)
    sup.on_joint_state(0.0045, 1.001, 1.001)       # 3.5 mm in 1 ms > 2 mm + 0.5 mm
    assert sup.trip_reason.startswith('stroke jumped 0.003500 m in 1.0 ms')
    with pytest.raises(ValueError, match='observable_unit'):
        SafetyLimits(observable_unit='mm')


def test_the_array_decoder_reads_both_layouts_and_refuses_others():
    one = itf.decode_muscle_arrays(1, (), (), (2500.0,))
    assert one == itf.Muscles(2500.0, 0.0, 1, 0, None, None)
    assert itf.decode_muscle_arrays(2, (True, False), (0.5, 0.0), (10.0, 0.0)) == itf.Muscles(
        10.0, 0.0, 1, 0, 0.5, 0.0)
    with pytest.raises(itf.BadMessage, match='3 names'):
        itf.decode_muscle_arrays(3, (), (), (1.0,))


def test_a_partial_integration_lands_on_the_bound_never_an_ulp_beyond():
    # the partial step solves V_ff + kp e + ki I = bound; rounding once left the total
    # 8000.000000000001 V or -4e-16 V with the integral moved outwards (seeded search)
    rng = random.Random(20261218)
    for _ in range(3000):
        stage = FeedbackStage(1e4, 1e6, 1e-3, 1.0, V_MAX, 1e9)
        for _ in range(rng.randint(1, 20)):
            v_ff = rng.choice([0.0, V_MAX, rng.uniform(0.0, V_MAX)])
            before = stage.pi.integral_rad_s
            total = v_ff + stage.update(0.005 + rng.uniform(-0.01, 0.01), 0.005, v_ff, 1,
                                        False, v_ff)
            moved = stage.pi.integral_rad_s - before
            assert not (total < 0.0 and moved < 0.0), (total, moved)
            assert not (total > V_MAX and moved > 0.0), (total, moved)
