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

"""The hysteresis-aware SM (issue 25 item 2): operator, memory, inverse, fit and codec."""

import json
import math

from hasel_ssm_ros.control.stages import FeedforwardStage
from hasel_ssm_ros.model.codec import model_from_dict, model_from_json, model_type_of
from hasel_ssm_ros.model.excitation import random_excitation
from hasel_ssm_ros.model.hysteresis import (advance_plays, apply_dynamics, DYNAMIC_MODEL_TYPE,
                                            HysteresisModel, MIN_DIRECT_WEIGHT, MODEL_TYPE,
                                            operator_inverse, TurningPoints)
from hasel_ssm_ros.model.metrics import nmte
from hasel_ssm_ros.model.slow_manifold import ModelError, SlowManifold
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

RADII = (300.0, 1200.0)
WEIGHTS = (0.5, 0.3)
G = [0.0, 1.0e-3, -4.0e-8]
"""A monotone quadratic stroke map in mm over Gamma in [0, 8] kV (scaled to m below)."""


def _sm(lo=0.0, hi=8000.0):
    return SlowManifold(np.array(G) * 1e-3, lo, hi, output_unit='m')


def _model(**kw):
    return HysteresisModel(_sm(), RADII, WEIGHTS, 0.0, 8000.0, **kw)


volts = st.floats(0.0, 8000.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(volts, min_size=1, max_size=30), volts)
def test_the_operator_inverse_is_exact_from_any_reachable_state(history, target_u):
    """Gamma[inverse(Gamma_d)] = Gamma_d from any state an input history leaves."""
    model = _model()
    state = model.initial_state()
    for u in history:
        state = model.advance(state, u)
    gamma_d = float(model.operator([target_u], state)[0])
    u = operator_inverse(gamma_d, state, RADII, WEIGHTS)
    assert float(model.operator([u], state)[0]) == pytest.approx(gamma_d, abs=1e-6)
    # strictly increasing: a larger target never needs a smaller input
    u2 = operator_inverse(gamma_d + 10.0, state, RADII, WEIGHTS)
    assert u2 > u


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.floats(-8000.0, 8000.0), st.sampled_from([-1.0, 0.0, 1.0, 2.0])),
                min_size=1, max_size=60),
       st.tuples(st.floats(1.0, 3000.0), st.floats(1.0, 3000.0)))
def test_turning_points_give_the_state_of_the_whole_history(history, radii):
    """Replaying the dominant extrema gives what the whole applied history gives (signed too)."""
    memory = TurningPoints(resolution=0.0)
    state = (0.0, 0.0)
    for u in history:
        memory.add(u)
        state = advance_plays(state, u, radii)
    assert memory.play_state(radii) == pytest.approx(state, abs=1e-9)


def test_an_excursion_across_rest_is_wiped_by_a_larger_one_on_the_other_side():
    """The outside review's case: -1, 2, -1 V through a 1.5 V play from rest."""
    memory, state = TurningPoints(resolution=0.0), (0.0,)
    for u in (-1.0, 2.0, -1.0):
        memory.add(u)
        state = advance_plays(state, u, (1.5,))
    assert state == (0.5,) and memory.play_state((1.5,)) == (0.5,)


def test_the_memory_stays_short_under_a_long_noisy_history():
    rng = np.random.default_rng(0)
    memory = TurningPoints(resolution=1.0)
    for u in 4000.0 + 50.0 * rng.standard_normal(100_000):
        memory.add(u)
    assert len(memory.points) < 600


def test_zero_volts_leaves_each_play_at_most_its_half_width():
    """The safe state does not wipe a symmetric play: it leaves p_i = min(p_i, r_i)."""
    state = advance_plays((0.0, 0.0), 6000.0, RADII)
    assert state == (5700.0, 4800.0)
    state = advance_plays(state, 0.0, RADII)
    assert state == RADII


def test_the_model_reproduces_the_widths_of_its_loops():
    model = _model()
    up = np.linspace(0.0, 6000.0, 601)
    u = np.concatenate([up, up[::-1]])
    gamma = model.operator(u)
    mid = 300                      # 3 kV, rising vs falling
    width_V = gamma[-1 - mid] - gamma[mid]
    # a full reversal opens each play's band to 2 r: width sum_i w_i 2 r_i
    assert width_V == pytest.approx(sum(2 * r * w for r, w in zip(RADII, WEIGHTS)), rel=1e-9)


def test_the_inverse_tracks_a_loop_exactly_through_the_stage():
    """V_ff from the stage, applied and observed, gives the desired stroke on both branches."""
    model = _model()
    stage = FeedforwardStage(model, 8000.0, 'm', 0.0)
    s_d = 1e-3 * np.concatenate([np.linspace(0.5, 4.0, 200), np.linspace(4.0, 0.5, 200)])
    state = model.initial_state()
    out = []
    for target in s_d:
        v = stage.compute(float(target))
        stage.observe_applied(v)
        state = model.advance(state, v)
        out.append(float(model.slow_manifold.predict(model.operator([v], state)[0])))
    np.testing.assert_allclose(out, s_d, atol=1e-9)
    # the same targets without the state (the static SM's inverse) miss on the way down
    static = np.array([_sm().inverse(float(t)) for t in s_d])
    assert np.max(np.abs(static - np.array([stage.model.inverse(float(t)) for t in s_d]))) > 0


def test_a_model_put_in_force_later_starts_from_the_exact_state():
    model = _model()
    stage = FeedforwardStage(None, 8000.0, 'm', 0.0)
    state = model.initial_state()
    for v in (1000.0, 6000.0, 2500.0, 4000.0, 3000.0):
        stage.observe_applied(v)
        state = model.advance(state, v)
    stage.set_model(model)
    assert stage.operator_state() == pytest.approx(state)
    assert stage.compute(2e-3) == pytest.approx(model.inverse(2e-3, 0.0, state))


def test_dynamics_have_unit_dc_gain_and_the_recording_convention():
    x = np.r_[np.zeros(5), np.ones(2000)]
    y = apply_dynamics(x, 1e-3, 10.0, 0.3, 0.0)
    assert y[5] > 0.0 and y[4] == 0.0           # the held input acts within its sample
    assert y[-1] == pytest.approx(1.0, abs=1e-6)
    assert np.max(y) > 1.3                       # zeta 0.3 overshoots (37 %)
    delayed = apply_dynamics(x, 1e-3, 10.0, 0.3, 0.003)
    np.testing.assert_allclose(delayed[3:], y[:-3], atol=1e-12)


def _pi_plant(u, T_s_s, fn=0.0, zeta=1.0, noise=0.0, seed=0):
    model = HysteresisModel(_sm(), RADII, WEIGHTS, 0.0, 8000.0, natural_frequency_hz=fn,
                            damping_ratio=zeta)
    s = model.simulate(u, T_s_s)
    return s + noise * np.random.default_rng(seed).standard_normal(s.size)


def test_the_fit_recovers_a_hysteresis_plant_that_the_static_sm_cannot():
    T = 0.01
    _, u = random_excitation(200.0, T, 0.0, 8000.0, 1.0, seed=3, u_start=0.0)
    s = _pi_plant(u, T, noise=2e-6)
    _, u_te = random_excitation(60.0, T, 0.0, 8000.0, 0.7, seed=11, u_start=0.0)
    s_te = _pi_plant(u_te, T)
    sm = SlowManifold.fit([(u, s)], order=3, monotone=True, output_unit='m')
    model = HysteresisModel.fit([(u, s)], T, order=3, output_unit='m')
    e_sm = nmte(s_te, sm.predict(u_te))
    e_h = nmte(s_te, model.simulate(u_te, T))
    assert e_h < 0.2 * e_sm
    assert model.direct_weight >= MIN_DIRECT_WEIGHT
    # the operator fitted has the plant's total loop width within 15 %
    width = sum(2 * r * w for r, w in zip(model.play_half_widths, model.play_weights))
    assert width == pytest.approx(sum(2 * r * w for r, w in zip(RADII, WEIGHTS)), rel=0.15)


def test_the_dynamic_fit_finds_the_resonance_without_moving_the_static_map():
    T = 0.005
    _, u = random_excitation(120.0, T, 0.0, 8000.0, 0.15, seed=5, u_start=0.0)
    s = _pi_plant(u, T, fn=9.0, zeta=0.4, noise=2e-6)
    model = HysteresisModel.fit([(u, s)], T, dynamic=True, order=3, output_unit='m')
    assert model.natural_frequency_hz == pytest.approx(9.0, rel=0.1)
    assert model.damping_ratio == pytest.approx(0.4, rel=0.2)
    static = HysteresisModel.fit([(u, s)], T, dynamic=False, order=3, output_unit='m')
    # settled holds (rising): the dynamic model's static map is the plant's, the static
    # model's is bent by the resonance it had to absorb
    holds = np.repeat(np.arange(500.0, 8001.0, 500.0), int(3.0 / T))
    truth = _pi_plant(holds, T)[int(3.0 / T) - 1::int(3.0 / T)]
    dyn_err = np.max(np.abs(model.simulate(holds, T)[int(3.0 / T) - 1::int(3.0 / T)] - truth))
    assert dyn_err < 0.03e-3
    sta_err = np.max(np.abs(static.simulate(holds)[int(3.0 / T) - 1::int(3.0 / T)] - truth))
    assert dyn_err < sta_err


def test_the_codec_round_trips_both_types_and_old_strings_still_decode():
    for kw in ({}, {'natural_frequency_hz': 8.5, 'damping_ratio': 0.5, 'delay_s': 0.01}):
        model = _model(**kw)
        again = model_from_json(model.to_json())
        assert isinstance(again, HysteresisModel)
        assert again.to_dict() == model.to_dict()
        assert model_type_of(again) == (DYNAMIC_MODEL_TYPE if kw else MODEL_TYPE)
    old = {'coefficients': [0.0, 1e-6], 'u_min': 0.0, 'u_max': 8000.0}
    assert isinstance(model_from_dict(old), SlowManifold)


@pytest.mark.parametrize('change, message', [
    ({'play_weights': [0.7, 0.3]}, 'sum to'),
    ({'play_weights': [0.5]}, 'same length'),
    ({'play_half_widths': [0.0, 100.0]}, '> 0 V'),
    ({'play_weights': [-0.1, 0.3]}, '>= 0'),
    ({'play_half_widths': 'wide'}, 'list of numbers'),
    ({'play_half_widths': [1.0] * 9, 'play_weights': [0.1] * 9}, 'at most 8'),
    ({'operator_min': -100.0}, 'within the input range'),
    ({'natural_frequency_hz': 5.0}, 'no dynamics'),
    ({'model_type': DYNAMIC_MODEL_TYPE}, 'missing'),
    ({'model_type': DYNAMIC_MODEL_TYPE, 'natural_frequency_hz': 0.0, 'damping_ratio': 1.0,
      'delay_s': 0.0}, 'natural_frequency_hz > 0'),
    ({'model_type': DYNAMIC_MODEL_TYPE, 'natural_frequency_hz': 5.0, 'damping_ratio': 1.0,
      'delay_s': 9.0}, 'delay_s'),
    ({'tau_coefficients': [0.1]}, 'unknown keys'),
    ({'model_type': ['x']}, 'model_type must be one of'),
])
def test_bad_hysteresis_dicts_are_refused_in_one_line(change, message):
    d = dict(_model().to_dict(), **change)
    with pytest.raises(ModelError, match=message) as err:
        model_from_dict(d)
    assert '\n' not in str(err.value)


@pytest.mark.parametrize('change, message', [
    ({'natural_frequency_hz': 1e-320}, 'natural_frequency_hz must be 0'),
    ({'play_weights': np.array(0.2)}, 'list of numbers'),
    ({'operator_min': 'x'}, 'operator_min'),
    ({'operator_min': 9000.0}, 'operator_min'),
])
def test_the_outside_reviews_bad_dicts_are_refused_naming_the_field(change, message):
    d = dict(_model(natural_frequency_hz=5.0, damping_ratio=0.5).to_dict(), **change)
    with pytest.raises(ModelError, match=message):
        model_from_dict(d)


def test_an_operator_state_of_the_wrong_length_is_refused():
    with pytest.raises(ValueError, match='2 plays'):
        _model().inverse(2e-3, 0.0, (0.0,))


def test_a_fit_on_data_that_never_rest_at_zero_volts_covers_zero():
    """The operator starts at rest at 0 V: the model's input range takes 0 in."""
    T = 0.01
    _, u = random_excitation(60.0, T, 1000.0, 5000.0, 1.0, seed=2, u_start=1000.0)
    model = HysteresisModel.fit([(u, _pi_plant(u, T))], T, order=3, output_unit='m')
    assert model.u_min == 0.0 and model.u_max == pytest.approx(float(u.max()))


def test_a_static_dict_carrying_hysteresis_keys_is_refused():
    d = dict(_sm().to_dict(), play_weights=[0.1])
    with pytest.raises(ModelError, match='play_weights'):
        model_from_dict(d)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(sorted(_model(natural_frequency_hz=5.0, damping_ratio=0.5,
                                     delay_s=0.0).to_dict())),
       st.one_of(st.none(), st.booleans(), st.integers(-10 ** 30, 10 ** 30),
                 st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
                 st.lists(st.floats(-1e4, 1e4), max_size=10)))
def test_any_mutated_dict_gives_a_valid_model_or_a_model_error(key, value):
    d = _model(natural_frequency_hz=5.0, damping_ratio=0.5, delay_s=0.0).to_dict()
    d[key] = value
    try:
        model = model_from_dict(d)
    except ModelError as exc:
        assert '\n' not in str(exc)
        return
    v = model.inverse(2e-3, 1e-3, model.initial_state())
    assert model.u_min <= v <= model.u_max and math.isfinite(v)
    json.loads(model.to_json())
