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

from types import SimpleNamespace

from hasel_ssm_ros.model.alternatives import MlpRegressor, RbfNetworkRegressor, RbfRegressor
from hasel_ssm_ros.model.slow_manifold import ModelError
import numpy as np
import pytest

ALL = [RbfRegressor, MlpRegressor, RbfNetworkRegressor]
NOISE = 0.01
# Held-out RMS error against the noise-free function on [-0.95, 0.95]. The fixed RBF model
# (15 Gaussians, width = spacing) cannot follow the slope near the range ends and sits near
# 8e-3 for this function whatever the data; the trained networks reach ~5e-4.
TOLERANCE = {'rbf': 1.5e-2, 'mlp': 2e-3, 'rbf_net': 2e-3}


def _g(u):
    return np.tanh(2.0 * u) + 0.3 * u


def _trajectories(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, n)
    u_random = rng.uniform(-1.0, 1.0, n)
    u_sweep = np.sin(2 * np.pi * 3 * t) * np.cos(2 * np.pi * 0.4 * t)
    return [(u, _g(u) + NOISE * rng.standard_normal(n)) for u in (u_random, u_sweep)]


@pytest.fixture(scope='module')
def fitted():
    data = _trajectories()
    return {cls.name: cls().fit(data) for cls in ALL}


@pytest.mark.parametrize('name', ['rbf', 'mlp', 'rbf_net'])
def test_each_regressor_fits_a_smooth_monotone_function_on_held_out_points(fitted, name):
    model = fitted[name]
    u_test = np.random.default_rng(42).uniform(-0.95, 0.95, 500)
    rms = np.sqrt(np.mean((model.predict(u_test) - _g(u_test)) ** 2))
    assert rms < TOLERANCE[name]
    assert model.fit_info['n_samples'] == 6000
    assert model.fit_info['n_trajectories'] == 2
    # the training residual is the noise plus the model error
    assert model.fit_info['train_rms'] == pytest.approx(NOISE, abs=TOLERANCE[name])


def test_names_and_parameter_counts():
    assert [cls.name for cls in ALL] == ['rbf', 'mlp', 'rbf_net']
    assert RbfRegressor().n_parameters == 16
    assert MlpRegressor().n_parameters == 31
    assert RbfNetworkRegressor().n_parameters == 46
    assert MlpRegressor(n_hidden=4).n_parameters == 13
    assert RbfNetworkRegressor(n_centres=5).n_parameters == 16


def test_rbf_uses_uniform_centres_and_the_range_over_m_width():
    u = np.linspace(-2.0, 3.0, 400)
    centres = np.linspace(-2.0, 3.0, 15)
    sigma = 5.0 / 15
    weights = np.random.default_rng(1).normal(size=16)
    phi = np.exp(-(u[:, None] - centres[None, :]) ** 2 / (2 * sigma ** 2))
    s = weights[0] + phi @ weights[1:]
    model = RbfRegressor(ridge=0.0).fit([(u, s)])
    np.testing.assert_allclose(model.centres, centres, atol=1e-12)
    assert model.sigma == pytest.approx(sigma)
    np.testing.assert_allclose(model.weights, weights, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(model.predict(u), s, atol=1e-9)


def test_u_range_places_the_rbf_centres():
    model = RbfRegressor().fit(_trajectories(n=500), u_range=(-2.0, 2.0))
    assert (model.u_min, model.u_max) == (-2.0, 2.0)
    np.testing.assert_allclose(model.centres, np.linspace(-2.0, 2.0, 15))


@pytest.mark.parametrize('cls', [MlpRegressor, RbfNetworkRegressor])
def test_networks_are_deterministic_given_the_seed(cls):
    data = _trajectories(n=400, seed=3)
    u = np.linspace(-1.0, 1.0, 101)
    a = cls(seed=7, n_restarts=2).fit(data)
    b = cls(seed=7, n_restarts=2).fit(data)
    # equal to rounding only: scipy's MINPACK is not bit-reproducible across memory layouts,
    # and a weight near zero on a flat direction of the objective moved by 2e-6 of itself
    # (4.7e-8 absolute, on a loaded machine): compare to the scale of the weight vector
    scale = float(np.max(np.abs(a.params)))
    np.testing.assert_allclose(a.params, b.params, rtol=1e-6, atol=1e-7 * scale)
    np.testing.assert_allclose(a.predict(u), b.predict(u), rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.fit_info['objective_per_start'],
                               b.fit_info['objective_per_start'], rtol=1e-8)
    # another seed draws other starts (the rbf_net's first start is the fixed RBF grid)
    c = cls(seed=8, n_restarts=2).fit(data)
    first, second = a.fit_info['objective_per_start'], c.fit_info['objective_per_start']
    assert abs(first[1] - second[1]) > 1e-6 * first[1]
    if cls is MlpRegressor:
        assert np.max(np.abs(a.params - c.params)) > 1e-3
    else:
        assert first[0] == pytest.approx(second[0], rel=1e-8)


def test_networks_bin_large_data_sets_and_still_fit():
    data = _trajectories(n=3000, seed=5)
    u_test = np.linspace(-0.95, 0.95, 201)
    for cls in (MlpRegressor, RbfNetworkRegressor):
        model = cls(max_points=300).fit(data)
        assert model.fit_info['n_points'] <= 300
        assert np.sqrt(np.mean((model.predict(u_test) - _g(u_test)) ** 2)) < 3e-3


@pytest.mark.parametrize('name', ['rbf', 'mlp', 'rbf_net'])
def test_float_in_float_out_and_arrays_keep_their_shape(fitted, name):
    model = fitted[name]
    for scalar in (0.3, 1, np.float64(0.3), np.array(0.3)):
        assert type(model.predict(scalar)) is float
    assert model.predict(0.3) == pytest.approx(_g(0.3), abs=3 * TOLERANCE[name])
    grid = np.linspace(-0.5, 0.5, 6).reshape(2, 3)
    out = model.predict(grid)
    assert isinstance(out, np.ndarray) and out.shape == (2, 3)
    np.testing.assert_allclose(out.ravel(), model.predict(grid.ravel()))
    assert model.predict([0.3]).shape == (1,)


@pytest.mark.parametrize('cls', ALL)
def test_trajectory_objects_give_the_same_fit_as_pairs(cls):
    data = _trajectories(n=400, seed=2)
    objects = [SimpleNamespace(t=np.arange(u.size) * 1e-3, u=u, y=s) for u, s in data]
    u = np.linspace(-1.0, 1.0, 11)
    np.testing.assert_allclose(cls().fit(data).predict(u), cls().fit(objects).predict(u),
                               rtol=0, atol=1e-8)


@pytest.mark.parametrize('cls', ALL)
def test_bad_input_raises_a_model_error_naming_the_problem(cls):
    u = np.linspace(-1.0, 1.0, 200)
    with pytest.raises(ModelError, match='no trajectories'):
        cls().fit([])
    with pytest.raises(ModelError, match='empty'):
        cls().fit([(np.array([]), np.array([]))])
    with pytest.raises(ModelError, match='samples'):
        cls().fit([(u, _g(u)[:-1])])
    with pytest.raises(ModelError, match='non-finite'):
        cls().fit([(u, np.where(u > 0.5, np.nan, u))])
    with pytest.raises(ModelError, match='input range is empty'):
        cls().fit([(np.full(200, 0.4), _g(u))])
    with pytest.raises(ModelError, match='input range is empty'):
        cls().fit([(u, _g(u))], u_range=(1.0, -1.0))
    with pytest.raises(ModelError, match='finite'):
        cls().fit([(u, _g(u))], u_range=(-1.0, np.inf))
    with pytest.raises(ModelError, match='too few samples'):
        cls().fit([(u[:10], _g(u[:10]))])
    with pytest.raises(ModelError, match='distinct input levels'):
        levels = np.repeat([-1.0, 0.0, 1.0], 100)
        cls().fit([(levels, _g(levels))])


@pytest.mark.parametrize('cls', ALL)
def test_predict_before_fit_and_a_failed_refit(cls):
    with pytest.raises(ModelError, match='not fitted'):
        cls().predict(0.0)
    model = cls().fit(_trajectories(n=400, seed=4))
    before = model.predict(np.linspace(-1.0, 1.0, 5))
    with pytest.raises(ModelError):
        model.fit([])
    np.testing.assert_array_equal(model.predict(np.linspace(-1.0, 1.0, 5)), before)


def test_bad_hyperparameters_are_refused():
    with pytest.raises(ModelError, match='n_centres'):
        RbfRegressor(n_centres=1)
    with pytest.raises(ModelError, match='ridge'):
        RbfRegressor(ridge=-1.0)
    with pytest.raises(ModelError, match='n_hidden'):
        MlpRegressor(n_hidden=0)
    with pytest.raises(ModelError, match='seed'):
        MlpRegressor(seed=-1)
    with pytest.raises(ModelError, match='n_restarts'):
        MlpRegressor(n_restarts=0)
    with pytest.raises(ModelError, match='max_nfev'):
        RbfNetworkRegressor(max_nfev=0)
    with pytest.raises(ModelError, match='regularization'):
        RbfNetworkRegressor(regularization=float('nan'))
