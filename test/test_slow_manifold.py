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

import json
import math

from hasel_ssm_ros.model import slow_manifold as sm_mod
from hasel_ssm_ros.model.slow_manifold import ModelError, NonMonotoneError, SlowManifold
import numpy as np
import pytest


def _noisy_poly(coef, u, sigma, seed):
    rng = np.random.default_rng(seed)
    return np.polynomial.polynomial.polyval(u, coef) + sigma * rng.standard_normal(u.size)


def _trajectories(coef, u_lo, u_hi, sigma=0.0, n=3, samples=2000):
    out = []
    for k in range(n):
        rng = np.random.default_rng(100 + k)
        u = rng.uniform(u_lo, u_hi, samples)
        out.append((u, _noisy_poly(coef, u, sigma, k)))
    return out


def test_fit_recovers_known_cubic_from_noisy_data_and_selects_its_order():
    true = np.array([0.01, 0.8, 0.0, 0.15])  # monotone on [-1, 1]
    sm = SlowManifold.fit(_trajectories(true, -1.0, 1.0, sigma=0.01), max_order=7,
                          input_unit='1', output_unit='1')
    assert sm.order == 3
    np.testing.assert_allclose(sm.coefficients, true, atol=0.01)
    assert set(sm.fit_info['cv_nmte_by_order']) == set(range(1, 8))


def test_fit_in_volts_keeps_physical_coefficients_and_is_well_conditioned():
    # s = 1.56e-3 * u(kV) like the paper's experimental linear SM, u in V up to 8 kV
    u = np.linspace(0.0, 8000.0, 4000)
    s = 1.12e-7 + 1.56e-6 * u + 2e-11 * u ** 2
    sm = SlowManifold.fit([(u[::2], s[::2]), (u[1::2], s[1::2])], order=2)
    np.testing.assert_allclose(sm.coefficients, [1.12e-7, 1.56e-6, 2e-11], rtol=1e-6)


def test_inverse_round_trip_over_the_range_and_clipping_outside():
    true = np.array([0.0, 0.5, 0.0, 0.2])
    sm = SlowManifold.fit(_trajectories(true, -2.0, 2.0), order=3)
    u = np.linspace(-2.0, 2.0, 501)
    np.testing.assert_allclose(sm.inverse(sm.predict(u)), u, atol=2e-3)
    for uk in u[::50]:
        assert sm.inverse(float(sm.predict(uk))) == pytest.approx(uk, abs=2e-3)
    assert sm.inverse(sm.s_max + 10.0) == pytest.approx(sm.u_max)
    assert sm.inverse(sm.s_min - 10.0) == pytest.approx(sm.u_min)
    assert np.all(sm.inverse(np.array([-1e9, 1e9])) == np.array([sm.u_min, sm.u_max]))


def test_scalar_and_vector_inverse_agree_and_nan_never_escapes():
    sm = SlowManifold(np.array([0.0, 1.0, 0.0, 0.3]), -1.0, 1.0)
    s = np.linspace(sm.s_min, sm.s_max, 97)
    np.testing.assert_allclose([sm.inverse(float(x)) for x in s], sm.inverse(s), atol=1e-12)
    assert math.isfinite(sm.inverse(float('nan')))


def test_signed_input_decreasing_map_is_inverted():
    # antagonistic joint: positive voltage drives one side, negative the other
    u = np.linspace(-8000.0, 8000.0, 3001)
    s = -0.4 * np.tanh(u / 5000.0)
    sm = SlowManifold.fit([(u, s)], order=5, output_unit='rad')
    assert not sm.increasing
    for target in (-0.25, 0.0, 0.1, 0.3):
        assert sm.predict(sm.inverse(target)) == pytest.approx(target, abs=1e-4)


def test_non_monotone_fit_is_refused_with_a_clear_message():
    u = np.linspace(-1.0, 1.0, 2000)
    s = u ** 2  # not invertible on [-1, 1]
    with pytest.raises(NonMonotoneError, match='not monotone'):
        SlowManifold.fit([(u, s)], order=2)


def test_monotone_fit_on_request_gives_an_invertible_map():
    u = np.linspace(0.0, 1.0, 2000)
    s = u + 0.3 * np.sin(12 * u)  # wiggles: the least-squares fit is not monotone
    with pytest.raises(NonMonotoneError):
        SlowManifold.fit([(u, s)], order=7)
    sm = SlowManifold.fit([(u, s)], order=7, monotone=True)
    assert np.all(np.diff(sm.predict(np.linspace(0, 1, 5000))) >= -1e-12)
    assert sm.predict(sm.inverse(0.5)) == pytest.approx(0.5, abs=1e-3)


def test_ridge_shrinks_coefficients():
    data = _trajectories(np.array([0.0, 1.0, 0.0, 0.2]), 0.0, 1.0, sigma=0.05)
    plain = SlowManifold.fit(data, order=5)
    ridged = SlowManifold.fit(data, order=5, ridge=10.0)
    assert np.linalg.norm(ridged.coefficients[1:]) < np.linalg.norm(plain.coefficients[1:])


def test_serialisation_round_trip_is_exact():
    sm = SlowManifold.fit(_trajectories(np.array([0.1, 0.7, 0.05, 0.1]), -1, 1, 0.01),
                          order=3, output_unit='rad')
    d = sm.to_dict()
    assert all(isinstance(v, (str, int, float, list)) for v in d.values())
    back = SlowManifold.from_dict(d)
    assert back.to_dict() == d
    u = np.linspace(-1, 1, 333)
    assert np.array_equal(back.predict(u), sm.predict(u))
    assert np.array_equal(back.inverse(sm.predict(u)), sm.inverse(sm.predict(u)))


def test_yaml_round_trip_is_exact(tmp_path):
    yaml = pytest.importorskip('yaml')
    sm = SlowManifold(np.array([1e-7, 1.56e-6, 3.3e-12]), 0.0, 8000.0)
    path = tmp_path / 'sm.yaml'
    path.write_text(yaml.safe_dump(sm.to_dict()))
    assert SlowManifold.from_dict(yaml.safe_load(path.read_text())).to_dict() == sm.to_dict()


@pytest.mark.parametrize('change, message', [
    ({'coefficients': [0.0, float('nan')]}, 'non-finite'),
    ({'coefficients': 'abc'}, 'list of numbers'),
    ({'coefficients': [0.0, 'x']}, 'numbers'),
    ({'coefficients': [1.0]}, 'at least'),
    ({'u_min': 2.0, 'u_max': 1.0}, 'empty or reversed'),
    ({'u_min': 1.0, 'u_max': 1.0}, 'empty or reversed'),
    ({'u_max': 'big'}, 'u_max must be a number'),
    ({'coefficients': [0.0, 0.0, 1.0], 'u_min': -1.0}, 'not monotone'),
    ({'model_type': 'rbf'}, 'model_type'),
    ({'extra': 1}, 'unknown keys'),
])
def test_from_dict_refuses_bad_models_naming_the_problem(change, message):
    d = SlowManifold(np.array([0.0, 1.0]), 0.0, 1.0).to_dict()
    d.update(change)
    with pytest.raises(ModelError, match=message):
        SlowManifold.from_dict(d)


def test_from_dict_refuses_missing_keys():
    with pytest.raises(ModelError, match='missing'):
        SlowManifold.from_dict({'coefficients': [0.0, 1.0]})


def test_fit_refuses_too_little_data():
    with pytest.raises(ModelError, match='input range'):
        SlowManifold.fit([(np.ones(100), np.ones(100))])
    with pytest.raises(ModelError, match='too few'):
        SlowManifold.fit([(np.array([0.0, 1.0, 2.0]), np.array([0.0, 1.0, 2.0]))], order=3)
    with pytest.raises(ModelError, match='non-finite'):
        SlowManifold.fit([(np.array([0.0, np.nan]), np.array([0.0, 1.0]))])


# ---------------------------------------------------------------- the codec's bounds (issue 9)
def _json(**change):
    d = SlowManifold(np.array([0.0, 1.0, 0.0, 0.3]), -1.0, 1.0, output_unit='rad').to_dict()
    d.update(change)
    return json.dumps(d)


def test_to_json_round_trip_is_exact_and_small():
    sm = SlowManifold.fit(_trajectories(np.array([0.1, 0.7, 0.05, 0.1]), -1, 1, 0.01),
                          order=3, output_unit='rad')
    text = sm.to_json()
    assert json.loads(text) == sm.to_dict() and len(text) < 400
    back = SlowManifold.from_json(text)
    assert back.to_dict() == sm.to_dict()
    u = np.linspace(-1, 1, 333)
    assert np.array_equal(back.inverse(sm.predict(u)), sm.inverse(sm.predict(u)))
    widest = SlowManifold([0.0, 1.0] + [-1.2345678901234567e-123] * (sm_mod.MAX_COEFFICIENTS - 2),
                          -8000.123456789012, 8000.123456789012, n_grid=sm_mod.MAX_N_GRID)
    pretty = json.dumps(widest.to_dict(), indent=4)        # the largest the schema allows
    assert len(pretty) < sm_mod.MAX_JSON_CHARS / 10
    assert SlowManifold.from_json(pretty).to_dict() == widest.to_dict()


@pytest.mark.parametrize('text, message', [
    ('[' * 8000 + ']' * 8000, "'\\['"),                                 # RecursionError before
    (_json(coefficients=[[[[0.0]]], 1.0]), "'\\['"),
    (_json(u_min=-10 ** 400), 'u_min must be a finite number.*401-digit integer'),
    (_json(u_max=1e120), 'not finite over the calibrated range'),
    (_json()[:-1] + ', "n_grid": ' + '7' * 5000 + '}', 'n_grid must be an integer in'),
    (_json(n_grid=10 ** 13), 'n_grid must be an integer in'),          # MemoryError before
    (_json(n_grid=sm_mod.MAX_N_GRID + 1), 'n_grid must be an integer in'),
    (_json(n_grid=15), 'n_grid'),
    (_json(n_grid=True), 'n_grid'),
    (_json(n_grid=4097.0), 'n_grid'),
    (_json(coefficients=[0.0, 1.0] + [0.0] * 31), 'at most 32'),
    (_json(coefficients=[0.0, 1.0, 1e308], u_min=-1e300, u_max=1e300), 'not finite'),
    (_json(coefficients=[0.0, 1.0], u_min=-1.7e308, u_max=1.7e308), 'too wide'),
    (_json(u_min=float('inf')), 'u_min must be a finite number'),
    (_json(u_min=True), 'u_min must be a number'),
    (_json(input_unit='V' * 33), 'input_unit'),
    (_json(output_unit=None), 'output_unit'),
    (' ' * (sm_mod.MAX_JSON_CHARS + 1), 'characters long'),
    (_json() + ' ' * 10_000_000, 'characters long'),
    ('{' + ', '.join(f'"k{i}": 1' for i in range(100)) + '}', "','"),
    ('[]', 'must be a dict'),
    ('"model"', 'must be a dict'),
    ('{"coefficients": [0, 1], "u_min": 0, "u_max": 1', 'not valid JSON'),
    ('', 'not valid JSON'),
])
def test_from_json_refuses_malformed_and_oversized_text_naming_the_problem(text, message):
    with pytest.raises(ModelError, match=message):
        SlowManifold.from_json(text)


def test_from_dict_refuses_python_values_json_cannot_hold_without_other_exceptions():
    d = SlowManifold(np.array([0.0, 1.0]), 0.0, 1.0).to_dict()
    for change, message in (({'u_min': -10 ** 5000}, 'u_min'),        # no OverflowError
                            ({'coefficients': [0.0, 10 ** 400]}, r'coefficients\[1\]'),
                            ({'coefficients': list(range(300_000))}, 'at most 32'),
                            ({'coefficients': {'a': 1}}, 'list of numbers'),
                            ({'n_grid': np.int64(10 ** 13)}, 'n_grid'),
                            ({10 ** 5000: 1, 'x': 2}, 'unknown keys')):
        with pytest.raises(ModelError, match=message):
            SlowManifold.from_dict({**d, **change})


def test_the_constructor_bounds_n_grid_and_the_order_too():
    with pytest.raises(ModelError, match='n_grid'):                     # MemoryError before
        SlowManifold(np.array([0.0, 1.0]), 0.0, 1.0, n_grid=10 ** 13)
    with pytest.raises(ModelError, match='at most 32'):
        SlowManifold(np.r_[0.0, 1.0, np.zeros(300_000)], -1.0, 1.0)


def test_the_inverse_table_can_be_built_later_and_gives_the_same_inverse():
    eager = SlowManifold(np.array([0.0, 1.0, 0.0, 0.3]), -1.0, 1.0, n_grid=5000)
    late = SlowManifold(np.array([0.0, 1.0, 0.0, 0.3]), -1.0, 1.0, n_grid=5000, build=False)
    assert eager.inverse_built and not late.inverse_built
    late.build_inverse(pause_s=1e-5)
    assert late.inverse_built and late.s_min == eager.s_min and late.s_max == eager.s_max
    s = np.linspace(eager.s_min - 0.1, eager.s_max + 0.1, 101)
    assert np.array_equal(late.inverse(s), eager.inverse(s))
    lazy = SlowManifold(np.array([0.0, 1.0, 0.0, 0.3]), -1.0, 1.0, n_grid=5000, build=False)
    assert lazy.inverse(0.5) == eager.inverse(0.5) and lazy.inverse_built   # built on first use
    with pytest.raises(NonMonotoneError):                  # validated without the table
        SlowManifold(np.array([0.0, 0.0, 1.0]), -1.0, 1.0, build=False)


def test_the_inverse_never_lands_an_ulp_beyond_the_calibrated_range():
    # found by test_model_fuzz: on [-8000, 1e-9] V the last segment's interpolation rounded to
    # 1.0000000827e-09 V, beyond u_max
    sm = SlowManifold(np.array([0.0, 1e-4] + [-1e-40] * 29), u_min=-8000.0, u_max=1e-9)
    lo, hi = sorted((sm.predict(sm.u_min), sm.predict(sm.u_max)))
    targets = np.concatenate([np.linspace(lo, hi, 2001), [hi - 1e-13, hi * (1 - 1e-12)]])
    for s in targets:
        assert sm.u_min <= sm.inverse(float(s)) <= sm.u_max, s
    u = sm.inverse(targets)
    assert np.all(u >= sm.u_min) and np.all(u <= sm.u_max)
