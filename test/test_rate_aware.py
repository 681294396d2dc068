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

"""Tests of the rate-aware model (issue 12 C): fit, simulation, inverse, codec, stage, bench."""

import json
import math

from hasel_ssm_ros.bench import feedforward as bff
from hasel_ssm_ros.control.references import reference_signal, reference_velocity
from hasel_ssm_ros.control.stages import FeedforwardStage
from hasel_ssm_ros.io import params
from hasel_ssm_ros.model.codec import model_from_dict, model_from_json, model_from_parameter
from hasel_ssm_ros.model.excitation import random_excitation
from hasel_ssm_ros.model.rate_aware import MODEL_TYPE, RateAwareModel
from hasel_ssm_ros.model.slow_manifold import ModelError, SlowManifold
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

T_S = 1e-3
G_COEF = [0.02, 6e-5, 0.0, -2e-13]
"""A monotone cubic g(u) on [-8, 8] kV (V -> rad), not symmetric (S_0 != 0)."""


def _lag_plant(u, tau_of, coef=G_COEF, noise_rad=0.0, seed=0):
    """Exact first-order lag s + tau(s) s' = g(u), sampled after each held input."""
    g = np.polynomial.polynomial.polyval(u, coef)
    out = np.empty(u.size)
    s = float(g[0])
    for k, gk in enumerate(g):
        s = gk + (s - gk) * math.exp(-T_S / tau_of(s))
        out[k] = s
    return out + np.random.default_rng(seed).normal(0.0, noise_rad, u.size)


def _forcing(seed, duration_s=60.0, spacing_s=1.0):
    return random_excitation(duration_s, T_S, -8000.0, 8000.0, spacing_s, seed=seed,
                             u_start=0.0)[1]


def _linear_model(tau=(0.2,)):
    sm = SlowManifold(np.array([0.0, 1e-4]), -8000.0, 8000.0, 'V', 'rad')
    return RateAwareModel(sm, list(tau))


def test_fit_recovers_a_constant_tau_of_a_first_order_lag_plant():
    tau_true = 0.12
    data = [(u, _lag_plant(u, lambda s: tau_true, noise_rad=1e-3, seed=i))
            for i, u in enumerate(_forcing(s) for s in range(3))]
    model = RateAwareModel.fit(data, T_S, order=3, input_unit='V', output_unit='rad')
    assert model.tau_coefficients.shape == (1,)
    assert model.tau_coefficients[0] == pytest.approx(tau_true, rel=0.05)
    # the refitted g is the true static map (the lag bias removed)
    u = np.linspace(-8000.0, 8000.0, 101)
    true = np.polynomial.polynomial.polyval(u, G_COEF)
    assert np.max(np.abs(model.predict(u) - true)) < 0.01 * np.ptp(true)


def test_fit_recovers_a_tau_that_depends_on_the_angle():
    def tau_of(s):
        return 0.1 + 0.1 * s

    data = [(u, _lag_plant(u, tau_of, seed=i))
            for i, u in enumerate(_forcing(s, spacing_s=0.7) for s in range(3))]
    model = RateAwareModel.fit(data, T_S, tau_order=1, order=3, input_unit='V',
                               output_unit='rad')
    assert model.tau_coefficients == pytest.approx([0.1, 0.1], abs=0.01)


def test_the_lag_model_predicts_held_out_data_better_than_the_static_map():
    data = [(u, _lag_plant(u, lambda s: 0.15, noise_rad=1e-3, seed=i))
            for i, u in enumerate(_forcing(s) for s in range(4))]
    model = RateAwareModel.fit(data[:3], T_S, order=3, input_unit='V', output_unit='rad')
    sm = SlowManifold.fit(data[:3], order=3, input_unit='V', output_unit='rad')
    u, s = data[3]
    err_lag = np.mean(np.abs(model.simulate(u, T_S, s0=s[0]) - s))
    err_sm = np.mean(np.abs(sm.predict(u) - s))
    assert err_lag < 0.5 * err_sm


def test_simulate_follows_the_exact_exponential_of_a_step():
    model = _linear_model((0.05,))
    u = np.full(200, 4000.0)
    out = model.simulate(u, T_S, s0=0.0)
    t = T_S * np.arange(1, 201)
    assert out == pytest.approx(0.4 * (1.0 - np.exp(-t / 0.05)), abs=1e-12)


def test_inverse_is_g_inverse_of_the_lag_corrected_target():
    model = _linear_model((0.2,))
    assert model.inverse(0.1, 0.5) == pytest.approx(2000.0)          # g^-1(0.1 + 0.2 * 0.5)
    assert model.inverse(0.1, 0.0) == pytest.approx(1000.0)
    assert model.inverse(0.1) == model.slow_manifold.inverse(0.1)
    assert model.inverse(0.79, 5.0) == pytest.approx(8000.0)         # clipped to the image
    assert model.inverse(0.1, float('nan')) == pytest.approx(1000.0)  # no rate: the static one
    arr = model.inverse(np.array([0.1, -0.1]), np.array([0.5, 0.5]))
    assert arr == pytest.approx([2000.0, 0.0])


def test_stage_with_the_rate_aware_model_equals_the_static_one_at_zero_rate():
    sm = SlowManifold(np.array(G_COEF), -8000.0, 8000.0, 'V', 'rad')
    ra = RateAwareModel(sm, [0.15, 0.02])
    static, rate = FeedforwardStage(sm, 8000.0), FeedforwardStage(ra, 8000.0)
    for theta_d in np.linspace(-0.5, 0.5, 41).tolist():
        assert rate.compute(theta_d, 0.0) == static.compute(theta_d)
        assert rate.compute(theta_d) == static.compute(theta_d, 3.0)   # the SM ignores it
        # a rising reference needs more voltage (g increases)
        assert rate.compute(theta_d, 0.5) >= static.compute(theta_d)


def test_stage_clips_the_rate_aware_command_to_the_voltage_bound():
    stage = FeedforwardStage(_linear_model((0.2,)), 3000.0)
    assert stage.compute(0.25, 0.5) == 3000.0
    assert stage.compute(-0.25, -0.5) == -3000.0


def test_codec_round_trip_and_old_sm_dicts_still_decode():
    model = _linear_model((0.2, 0.01))
    text = model.to_json()
    back = model_from_json(text)
    assert isinstance(back, RateAwareModel)
    assert back.to_dict() == model.to_dict()
    assert back.to_dict()['model_type'] == MODEL_TYPE
    sm = SlowManifold(np.array(G_COEF), -8000.0, 8000.0, 'V', 'rad')
    for d in (sm.to_dict(), {k: v for k, v in sm.to_dict().items() if k != 'model_type'}):
        assert isinstance(model_from_dict(d), SlowManifold)
    assert model_from_parameter('  ') is None
    assert isinstance(model_from_parameter(sm.to_json()), SlowManifold)


def test_params_file_carries_a_rate_aware_model(tmp_path):
    model = _linear_model((0.2,))
    path = tmp_path / 'ff.yaml'
    params.write_params_yaml(path, 'feedforward', model)
    assert params.read_params_yaml(path, 'feedforward').to_dict() == model.to_dict()


@pytest.mark.parametrize('change, field', [
    ({'tau_coefficients': None}, 'tau_coefficients'),
    ({'tau_coefficients': []}, 'tau_coefficients'),
    ({'tau_coefficients': [0.1] * 5}, 'tau_coefficients'),
    ({'tau_coefficients': ['0.1']}, 'tau_coefficients[0]'),
    ({'tau_coefficients': [float('nan')]}, 'tau_coefficients[0]'),
    ({'tau_coefficients': [-0.01]}, 'tau(s)'),
    ({'tau_coefficients': [0.0, 1.0]}, 'tau(s)'),            # negative below s = 0
    ({'tau_coefficients': [1e3]}, 'tau(s)'),
    ({'model_type': 'slow_manifold_polynomial'}, 'tau_coefficients'),   # mixed
    ({'model_type': 'rate_aware'}, 'model_type'),
    ({'coefficients': [0.0]}, 'coefficients'),
    ({'u_min': 9000.0}, 'range'),
    ({'extra': 1}, 'unknown keys'),
    ({'output_unit': 7}, 'output_unit'),
])
def test_bad_rate_aware_dicts_are_refused_as_a_whole_naming_the_field(change, field):
    d = dict(_linear_model((0.2,)).to_dict(), **change)
    d = {k: v for k, v in d.items() if v is not None}
    with pytest.raises(ModelError) as exc:
        model_from_dict(d)
    assert field in str(exc.value)
    with pytest.raises(ModelError):
        model_from_json(json.dumps(d))


def test_a_rate_aware_dict_without_tau_is_refused():
    d = _linear_model().to_dict()
    del d['tau_coefficients']
    with pytest.raises(ModelError, match='needs tau_coefficients'):
        model_from_dict(d)


_VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 40, 10 ** 40),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                    st.lists(st.floats(-1e3, 1e3), max_size=6))


@settings(max_examples=200, deadline=None)
@given(key=st.sampled_from(['model_type', 'coefficients', 'u_min', 'u_max', 'input_unit',
                            'output_unit', 'n_grid', 'tau_coefficients', 'other']),
       value=_VALUES)
def test_any_mutated_dict_gives_a_valid_model_or_a_model_error(key, value):
    d = _linear_model((0.2,)).to_dict()
    d[key] = value
    try:
        model = model_from_json(json.dumps(d))
    except ModelError:
        return
    # accepted: it is a whole, usable model
    assert math.isfinite(model.inverse(0.0, 0.1))
    if isinstance(model, RateAwareModel):
        assert np.all(model.tau(np.linspace(model.slow_manifold.s_min,
                                            model.slow_manifold.s_max, 11)) >= 0.0)


def test_reference_velocity_is_the_derivative_of_the_reference():
    for kind in ('random', 'calibration', 'sine', 'steps'):
        args = (kind, 12.0, T_S, 0.5, 4, 0.8, 0.3, 2.0)
        theta, rate = reference_signal(*args), reference_velocity(*args)
        assert rate.shape == theta.shape
        inner = np.gradient(theta, T_S)[1:-1]
        if kind == 'steps':
            assert np.all(rate == 0.0)
            continue
        assert np.max(np.abs(inner - rate[1:-1])) < 0.01 * np.max(np.abs(rate)) + 1e-9


def test_bench_smoke_tiny():
    rows, summary, traces = bff.run(quick=True, seeds=[0], speeds=(1.0, 2.0), test_s=2.0,
                                    forced_s=12.0, cal_s=3.0)
    assert len(rows) == 2 * 4 * 2          # speeds x feedforwards x modes
    assert {r['feedforward'] for r in rows} == set(bff.FEEDFORWARDS)
    assert all(math.isfinite(r['rms_deg']) for r in rows)
    v = summary['variants'][0]
    assert v['tau_coefficients_s'][0] >= 0.0
    assert set(v['nmte_holdout']) == set(bff.FEEDFORWARDS)
    assert len(summary['targets']) == 6    # issue 12's four, issue 25's two
    for value, ok in summary['targets'].values():
        assert isinstance(ok, bool)
    assert (1.0, 'rate_aware', 'ff+fb') in traces


def test_a_plant_without_a_lag_fits_without_error():
    """The outside review: a static plant gave tau ~ 1e-9 s and reversed search bounds."""
    _, u = random_excitation(20.0, T_S, -8000.0, 8000.0, 1.0, seed=1, u_start=0.0)
    theta = np.polynomial.polynomial.polyval(u, G_COEF)
    model = RateAwareModel.fit([(u, theta)], T_S, order=3, monotone=True, output_unit='rad')
    assert model.tau(0.0) < T_S
