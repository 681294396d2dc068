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

from hasel_ssm_ros.model.metrics import (max_abs_error, nmte, nmte_per_trajectory, rate_ratio,
                                         rms_error, slow_decay_rate_per_s, slowness_rho,
                                         slowness_rho_linear, time_mean)
import numpy as np
import pytest


def test_nmte_on_hand_computed_arrays():
    x = np.array([1.0, -2.0, 4.0, 0.0])
    xh = np.array([1.5, -2.0, 3.0, 0.5])
    # mean |err| = (0.5 + 0 + 1 + 0.5) / 4 = 0.5 ; max |x| = 4
    assert nmte(x, xh) == pytest.approx(0.125)


def test_nmte_uses_vector_norms_per_sample():
    x = np.array([[3.0, 4.0], [0.0, 1.0]])       # norms 5, 1
    xh = np.array([[0.0, 0.0], [0.0, 1.0]])      # errors 5, 0
    assert nmte(x, xh) == pytest.approx((5.0 + 0.0) / 2 / 5.0)


def test_nmte_per_trajectory_normalises_each_by_its_own_maximum():
    a, b = np.array([1.0, 2.0]), np.array([10.0, 20.0])
    vals = nmte_per_trajectory([a, b], [a + 1.0, b + 1.0])
    np.testing.assert_allclose(vals, [1.0 / 2.0, 1.0 / 20.0])


def test_nmte_refuses_bad_input():
    with pytest.raises(ValueError, match='shape'):
        nmte([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match='identically zero'):
        nmte([0.0, 0.0], [1.0, 1.0])
    with pytest.raises(ValueError, match='non-finite'):
        nmte([1.0, np.nan], [1.0, 1.0])


def test_rms_and_max_error():
    x, xh = np.array([0.0, 3.0, 0.0, 0.0]), np.zeros(4)
    assert rms_error(x, xh) == pytest.approx(1.5)
    assert max_abs_error(x, xh) == pytest.approx(3.0)


def test_rho_of_exponential_decay_against_slow_sinusoid_matches_closed_form():
    lam = -8.0
    t_dec = np.linspace(0.0, 6.0, 60001)
    s = 0.3 * np.exp(lam * t_dec)
    assert rate_ratio(t_dec, s) == pytest.approx(abs(lam), rel=1e-3)
    omega = 0.8
    t = np.linspace(0.0, 2 * np.pi / omega * 5, 50001)
    gamma = 1.0 + 0.5 * np.sin(omega * t)
    rho = slowness_rho(t, gamma, t_dec, s, remove_mean=False)
    assert rho == pytest.approx(slowness_rho_linear(t, gamma, lam, remove_mean=False), rel=1e-3)
    # analytic: ||gamma'|| / ||gamma|| over whole periods = omega * 0.5/sqrt(2) / sqrt(1 + 1/8)
    expected = omega * (0.5 / np.sqrt(2)) / np.sqrt(1.0 + 0.125) / abs(lam)
    assert rho == pytest.approx(expected, rel=1e-3)
    # mean removed (the default): a sinusoid's rate is its frequency, rho = omega / |lambda|
    rho = slowness_rho(t, gamma, t_dec, s)
    assert rho == pytest.approx(omega / abs(lam), rel=1e-3)
    assert slowness_rho_linear(t, gamma, lam) == pytest.approx(omega / abs(lam), rel=1e-4)


def test_rho_with_the_mean_removed_ignores_where_the_zero_lies():
    t = np.linspace(0.0, 30.0, 30001)
    gamma = 0.3 * np.sin(0.7 * t) + 0.1 * np.sin(2.3 * t + 1.0) ** 2
    base = slowness_rho_linear(t, gamma, 5.0)
    for offset in (-4.0, 0.5, 12.0):
        assert slowness_rho_linear(t, gamma + offset, 5.0) == pytest.approx(base, rel=1e-9)
    kept = [slowness_rho_linear(t, gamma + c, 5.0, remove_mean=False) for c in (0.5, 12.0)]
    assert kept[1] < 0.1 * kept[0] < base  # mean kept: the offset makes it read slow
    assert time_mean(t, 2.0 + 0 * t) == pytest.approx(2.0)
    with pytest.raises(ValueError, match='after removing its time mean'):
        rate_ratio(t, np.full(t.size, 3.0), remove_mean=True)


def test_slow_decay_rate_is_the_slowest_real_part():
    assert slow_decay_rate_per_s([-7.8, -5.8]) == pytest.approx(5.8)
    assert slow_decay_rate_per_s(np.array([-3 + 4j, -3 - 4j, -40.0])) == pytest.approx(3.0)
    with pytest.raises(ValueError, match='not asymptotically stable'):
        slow_decay_rate_per_s([-1.0, 0.2])
    with pytest.raises(ValueError, match='finite'):
        slow_decay_rate_per_s([])


def test_rho_grows_with_forcing_speed():
    t_dec = np.linspace(0, 5, 5001)
    s = np.exp(-5 * t_dec)
    t = np.linspace(0, 20 * np.pi, 50001)  # whole periods of both
    slow = slowness_rho(t, 1 + np.sin(0.2 * t), t_dec, s)
    fast = slowness_rho(t, 1 + np.sin(2.0 * t), t_dec, s)
    assert fast == pytest.approx(10 * slow, rel=0.05)


def test_rate_ratio_refuses_bad_time_axis():
    with pytest.raises(ValueError, match='increasing'):
        rate_ratio([0.0, 2.0, 1.0], [1.0, 2.0, 3.0])
