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

from hasel_ssm_ros.model.assm import AdiabaticSSM, DecayTrajectory, delay_embed
from hasel_ssm_ros.model.assm import monomial_exponents
from hasel_ssm_ros.model.excitation import random_excitation
from hasel_ssm_ros.model.metrics import nmte
from hasel_ssm_ros.model.slow_manifold import ModelError, SlowManifold
import numpy as np
import pytest

LAM = 20.0  # decay rate of the toy plant, 1/s


def g(u):
    return 0.2 * u + 0.05 * u ** 3


def first_order_plant(t, u, s_init):
    """Exact ZOH solution of s' = -LAM (s - g(u))."""
    s = np.empty(t.size)
    s[0] = s_init
    for k in range(t.size - 1):
        target = g(u[k])
        s[k + 1] = target + (s[k] - target) * np.exp(-LAM * (t[k + 1] - t[k]))
    return s


def _decays():
    t = np.arange(0, 0.5, 1e-3)
    out = []
    for u_bar in np.linspace(0.0, 2.0, 6):
        for u_prev in (u_bar - 0.6, u_bar + 0.6):
            s = first_order_plant(t, np.full(t.size, u_bar), g(u_prev))
            out.append(DecayTrajectory(u_bar, t, s))
    return out


def test_monomials_and_delay_embedding():
    assert monomial_exponents(1, 3).tolist() == [[1], [2], [3]]
    assert monomial_exponents(2, 2).tolist() == [[1, 0], [0, 1], [2, 0], [1, 1], [0, 2]]
    emb = delay_embed(np.arange(6.0), 3, 2)
    assert emb.tolist() == [[0, 2, 4], [1, 3, 5]]


def test_linear_plant_recovers_decay_rate_fixed_points_and_aligned_charts():
    model = AdiabaticSSM.fit(_decays(), embed_dim=3, param_order=1, dyn_order=1)
    for lv in model.levels:
        assert lv.eigenvalue_per_s.real[0] == pytest.approx(-LAM, rel=0.01)
        assert lv.s0 == pytest.approx(g(lv.u_level), abs=1e-4)
        assert lv.V.sum() > 0  # consistently oriented chart
    u = np.linspace(0, 2, 21)
    np.testing.assert_allclose(model.s0(u), g(u), atol=2e-3)


def test_assm_captures_the_lag_that_the_sm_misses_under_fast_forcing():
    model = AdiabaticSSM.fit(_decays(), param_order=1, dyn_order=1)
    t, u = random_excitation(10.0, 1e-3, 0.0, 2.0, 0.1, seed=5, u_start=0.0)
    s = first_order_plant(t, u, g(0.0))
    sm = SlowManifold.fit([(u, s)], order=3)
    pred = model.predict(t, u)
    assert nmte(s, pred) < 0.2 * nmte(s, sm.predict(u))
    assert nmte(s, pred) < 0.01


def test_initial_condition_off_the_fixed_point_is_honoured():
    model = AdiabaticSSM.fit(_decays(), param_order=1, dyn_order=1)
    t = np.arange(0, 0.4, 1e-3)
    u = np.full(t.size, 1.0)
    s = first_order_plant(t, u, 0.0)
    pred = model.predict(t, u, s_initial=0.0)
    assert pred[0] == pytest.approx(0.0, abs=1e-6)
    assert nmte(s, pred) < 0.01


def test_leading_order_and_lag_corrected_agree_on_a_constant_input():
    model = AdiabaticSSM.fit(_decays(), param_order=1, dyn_order=1)
    t = np.arange(0, 0.4, 1e-3)
    u = np.full(t.size, 1.2)
    lo = model.predict(t, u, s_initial=0.05, moving_fixed_point=False)
    lag = model.predict(t, u, s_initial=0.05)
    np.testing.assert_array_equal(lo, lag)
    assert np.ptp(lo) > 0.1  # a real decay, not a constant
    assert lo[-1] == pytest.approx(g(1.2), abs=1e-3)


def test_leading_order_from_rest_follows_the_fixed_points_and_misses_the_lag():
    model = AdiabaticSSM.fit(_decays(), param_order=1, dyn_order=1)
    t, u = random_excitation(10.0, 1e-3, 0.0, 2.0, 0.1, seed=5, u_start=0.0)
    s = first_order_plant(t, u, g(0.0))
    lo = model.predict(t, u, moving_fixed_point=False)
    # nothing drives eta off zero: the prediction is s0(u(t)), the critical manifold
    np.testing.assert_allclose(lo[1:], model.s0(u[:-1]), atol=1e-12)
    lag = model.predict(t, u)
    assert nmte(s, lag) < 0.2 * nmte(s, lo)


def test_fixed_points_can_be_calibrated_by_a_slow_manifold():
    sm = SlowManifold(np.array([0.0, 0.2, 0.0, 0.05]), 0.0, 2.0)
    model = AdiabaticSSM.fit(_decays(), fixed_point=sm.predict, param_order=1, dyn_order=1)
    assert model.levels[2].s0 == pytest.approx(sm.predict(model.levels[2].u_level))


def test_common_tangent_space_option():
    model = AdiabaticSSM.fit(_decays(), tangent='common', param_order=1, dyn_order=1)
    vs = np.stack([lv.V for lv in model.levels])
    assert np.allclose(vs, vs[0])


def test_bad_decay_data_is_refused():
    with pytest.raises(ModelError, match='no decay'):
        AdiabaticSSM.fit([])
    t = np.arange(0, 0.1, 1e-3)
    flat = [DecayTrajectory(1.0, t, np.full(t.size, 0.3))]
    with pytest.raises(ModelError, match='do not move'):
        AdiabaticSSM.fit(flat)
    with pytest.raises(ModelError, match='tangent'):
        AdiabaticSSM.fit(_decays(), tangent='global')
