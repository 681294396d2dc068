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

from hasel_ssm_ros.bench.modeling import linear_static_error, run_case, sdof_setup
from hasel_ssm_ros.plant.sdof import SdofOscillator, SdofParams
import numpy as np
import pytest


def test_paper_parameters_are_overdamped_at_rest():
    ev = SdofOscillator().linearised_eigenvalues(0.0)
    assert np.all(np.isreal(ev)) and np.all(ev.real < 0)
    # m s^2 + c s + k = 0 with the paper's values
    np.testing.assert_allclose(sorted(ev.real), sorted(np.roots([0.022, 0.3, 1.0]).real))


def test_fixed_point_solves_the_static_balance_and_simulation_reaches_it():
    p = SdofOscillator()
    for u in (0.0, 0.2, 0.35, 1.0):
        x = p.static_response(u)
        assert x + 0.7 * x ** 3 == pytest.approx(0.5 * u ** 2)
    t = np.arange(0, 4.0, 0.005)
    tr = p.simulate(t, np.full(t.size, 0.3), x0=[0.0, 0.0])
    assert tr.y[-1] == pytest.approx(p.static_response(0.3), rel=1e-4)


def test_rk4_converges_when_the_step_is_halved():
    p = SdofOscillator()
    t = np.arange(0, 3.0, 0.01)
    u = 0.3 * (t > 0.5)
    a = p.simulate(t, u, substeps=2).y
    b = p.simulate(t, u, substeps=4).y
    assert np.max(np.abs(a - b)) < 1e-6 * np.max(np.abs(b))


def test_bad_parameters_and_inputs_are_refused():
    with pytest.raises(ValueError, match='m must be positive'):
        SdofParams(m=-1.0)
    with pytest.raises(ValueError, match='finite'):
        SdofOscillator().simulate(np.arange(3.0), np.array([0.0, np.nan, 0.0]))


def test_benchmark_range_is_overdamped_and_linear_enough():
    p = SdofOscillator()
    setup = sdof_setup(quick=True)
    for u in np.linspace(setup.u_min, setup.u_max, 16):
        assert np.all(np.isreal(p.linearised_eigenvalues(u)))
    assert not np.all(np.isreal(p.linearised_eigenvalues(0.43)))  # underdamped beyond
    # the best line through gamma u^2 / k from u = 0 is 6.4 % NMTE off (closed form for u^2:
    # 2 (F(r1) - F(r2)), F the antiderivative of t^2 - t + 1/6, r1,2 its roots)
    f = np.poly1d([1.0, -1.0, 1.0 / 6.0]).integ()
    r1, r2 = (1 - 1 / np.sqrt(3)) / 2, (1 + 1 / np.sqrt(3)) / 2
    assert linear_static_error(lambda u: u ** 2, 0.0, 1.0) == pytest.approx(
        2 * (f(r1) - f(r2)), rel=3e-3)  # sample mean on 2001 points vs the integral
    assert linear_static_error(p.static_response, 0.0, 0.35) > 0.06
    assert linear_static_error(p.static_response, setup.u_min, setup.u_max) < 0.015


def test_assm_beats_sm_at_rho_half_and_sm_is_accurate_at_rho_tenth():
    p = SdofOscillator()
    setup = sdof_setup(quick=True)
    fast, _ = run_case(p, setup, p.static_response, 0.5, seed=0, n_heldout=2)
    assert fast['nmte_assm_lag_mean'] < 0.5 * fast['nmte_sm_mean']
    assert fast['rho_forcing_mean'] == pytest.approx(0.5, rel=0.05)
    slow, _ = run_case(p, setup, p.static_response, 0.1, seed=0, n_heldout=2)
    assert slow['nmte_sm_mean'] < 0.05
    assert slow['nmte_sm_mean'] < fast['nmte_sm_mean']
    assert slow['heldout_seeds'] == [3, 4] and len(slow['nmte_sm']) == 2
