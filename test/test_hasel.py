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

"""Tests of the analytic N-pouch HASEL actuator plant."""

import dataclasses

from hasel_ssm_ros.plant.base import Trajectory
from hasel_ssm_ros.plant.hasel import HaselActuator, HaselParams, PouchGeometry
import numpy as np
import pytest


@pytest.fixture(scope='module')
def act():
    """Return the default actuator (the calibrated 14-pouch Peano-HASEL)."""
    return HaselActuator()


@pytest.fixture(scope='module')
def spread_act():
    """Return an actuator with a 5 % pouch spread."""
    return HaselActuator(HaselParams(pouch_spread=0.05, pouch_seed=7))


def _random_steps(n_samples, n_levels, seed, v_max=8000.0):
    """Return a piecewise-constant random voltage signal."""
    rng = np.random.default_rng(seed)
    levels = rng.uniform(0.0, v_max, n_levels)
    return np.repeat(levels, int(np.ceil(n_samples / n_levels)))[:n_samples]


def test_geometry_identities(act):
    """l_e = 0 and x = 0 at alpha0, x increasing in alpha, C_x > 0, C(0) = C_par."""
    p = act.params
    geo = PouchGeometry.build(p.L_p_m, p.L_e_m, p.alpha0_rad)
    l_p, l_e, x, dle, dx = geo.at_alpha(np.array([p.alpha0_rad]))
    assert l_p[0] == pytest.approx(p.L_p_m, rel=1e-12)
    assert abs(l_e[0]) < 1e-15
    assert abs(x[0]) < 1e-15
    alpha = np.linspace(p.alpha0_rad, geo.alpha_max_rad, 2000)
    _, l_e, x, dle, dx = geo.at_alpha(alpha)
    assert np.all(np.diff(x) > 0.0)
    assert np.all(dx > 0.0)
    assert np.all(l_e <= p.L_e_m + 1e-15)
    assert x[-1] == pytest.approx(geo.x_max_m)
    xs = np.linspace(0.0, act.x_max_m[0], 500)[:-1]
    assert np.all(act.capacitance_derivative_F_per_m(xs) > 0.0)
    assert act.capacitance_F(0.0) == pytest.approx(p.C_par_F, rel=1e-9)
    assert np.all(np.diff(act.capacitance_F(xs)) > 0.0)


def test_electrode_limited_geometry():
    """A nearly flat pouch is stopped by the electrode length, l_e(alpha_max) = L_e."""
    geo = PouchGeometry.build(9.9e-3, 4.9e-3, 0.2)
    assert geo.electrode_limited
    assert geo.alpha_max_rad < 0.5 * np.pi
    l_e = geo.at_alpha(np.array([geo.alpha_max_rad]))[1][0]
    assert l_e == pytest.approx(4.9e-3, rel=1e-9)
    act = HaselActuator(HaselParams.from_dict({'fill_ratio': 0.5}))
    assert act.geometries[0].electrode_limited
    assert act.static_stroke_m(8000.0) == pytest.approx(act.max_total_stroke_m)


def test_threshold_voltage_formula(act):
    """The threshold is sqrt(2 m g / C_x(0)), a few kV below V_max."""
    p = act.params
    cx0 = float(act.capacitance_derivative_F_per_m(0.0))
    u_th = act.threshold_voltage_V()
    assert u_th == pytest.approx(np.sqrt(2.0 * p.load_kg * p.g_m_per_s2 / cx0))
    assert 1000.0 < u_th < p.V_max_V


def test_parasitic_capacitance_does_not_change_threshold():
    """C_par shifts C but not C_x, hence not the threshold voltage."""
    a = HaselActuator(HaselParams(C_par_F=5e-12)).threshold_voltage_V()
    b = HaselActuator(HaselParams(C_par_F=40e-12)).threshold_voltage_V()
    assert a == pytest.approx(b, rel=1e-9)


def test_static_stroke_threshold_and_monotone(act):
    """Zero below threshold, strictly increasing above, bounded by N x_max."""
    u_th = act.threshold_voltage_V()
    below = np.linspace(0.0, 0.999 * u_th, 50)
    assert np.all(act.static_stroke_m(below) == 0.0)
    assert act.static_stroke_m(-0.5 * u_th) == 0.0
    above = np.linspace(1.001 * u_th, act.params.V_max_V, 200)
    s = act.static_stroke_m(above)
    assert s[0] > 0.0
    assert np.all(np.diff(s) > 0.0)
    assert np.all(s <= act.max_total_stroke_m)
    frac = act.static_stroke_m(act.params.V_max_V) / act.max_total_stroke_m
    assert 0.3 < frac < 0.8
    assert 3e-3 < act.static_stroke_m(act.params.V_max_V) < 2e-2
    assert act.static_stroke_m(5000.0) == pytest.approx(act.static_stroke_m(-5000.0))


def test_static_force_balance(act):
    """The static stroke satisfies k x + m g = 1/2 u^2 C_x(x)."""
    p = act.params
    for u in (4000.0, 6000.0, 8000.0):
        x = act.pouch_static_strokes_m(u)[0]
        lhs = p.k_N_per_m * x + p.load_kg * p.g_m_per_s2
        rhs = 0.5 * u ** 2 * float(act.capacitance_derivative_F_per_m(x))
        assert lhs == pytest.approx(rhs, rel=1e-9)


def test_equilibrium_state_is_fixed_point(act):
    """The equilibrium state makes the vector field vanish."""
    z = act.equilibrium_state(7000.0)
    x, v, Q = act.split_state(z)
    assert np.all(v == 0.0)
    assert Q == pytest.approx(act.capacitance_F(x[0]) * 7000.0)
    f = act.rhs(z, 7000.0)
    fx, fv, fq = act.split_state(f)
    assert np.max(np.abs(fv)) < 1e-6 * act.params.g_m_per_s2
    assert np.max(np.abs(fq)) < 1e-9 * 7000.0 / act.params.R_ohm
    assert np.all(act.rest_state() == 0.0)
    assert act.rest_state().shape == (act.state_size,) == (3 * act.params.n_pouches,)


def test_heavier_load_higher_threshold():
    """A heavier payload needs a higher zipping voltage and gives less stroke."""
    light = HaselActuator(HaselParams(load_kg=0.1))
    heavy = HaselActuator(HaselParams(load_kg=0.3))
    assert heavy.threshold_voltage_V() > light.threshold_voltage_V()
    assert heavy.static_stroke_m(8000.0) < light.static_stroke_m(8000.0)


def test_step_converges_to_static(act):
    """A constant-voltage step from rest settles on the static stroke (RC-limited, ~0.2 s)."""
    t = np.arange(3001) * 1e-3
    for u in (4000.0, 6500.0, 8000.0):
        tr = act.simulate(t, np.full(t.size, u))
        assert isinstance(tr, Trajectory)
        assert tr.x.shape == (t.size, act.state_size)
        assert tr.y[-1] == pytest.approx(act.static_stroke_m(u), rel=1e-5)
        assert np.all(np.diff(tr.y) >= -1e-12)  # overdamped: no overshoot
    tr = act.simulate(t, np.full(t.size, 0.9 * act.threshold_voltage_V()))
    assert np.all(tr.y == 0.0)


def test_higher_voltage_more_stroke(act):
    """At every time after the step, more voltage gives more stroke."""
    t = np.arange(301) * 1e-3
    lo = act.simulate(t, np.full(t.size, 6000.0)).y
    hi = act.simulate(t, np.full(t.size, 8000.0)).y
    assert np.all(hi[2:] > lo[2:])


def test_stroke_stays_in_bounds(act):
    """Under random forcing the stroke stays within [0, N x_max] and returns to 0."""
    n = 3001
    t = np.arange(n) * 1e-3
    u = _random_steps(n, 40, seed=3)
    u[-400:] = 0.0
    tr = act.simulate(t, u)
    x, v, Q = act.split_state(tr.x)
    assert np.all(x >= 0.0)
    assert np.all(x <= act.x_max_m)
    assert np.all(tr.y <= act.max_total_stroke_m)
    assert np.allclose(tr.y, x.sum(axis=1))
    assert tr.y.max() > 0.0
    assert tr.y[-1] == 0.0
    assert np.all(np.isfinite(tr.x))


def test_zero_voltage_from_rest_stays_at_rest(act):
    """The rest state is an equilibrium for u = 0 (held on the x = 0 stop)."""
    t = np.arange(501) * 1e-3
    tr = act.simulate(t, np.zeros(t.size))
    assert np.all(tr.y == 0.0)
    assert np.all(tr.x == 0.0)


def test_release_returns_to_stop(act):
    """Dropping the voltage from an equilibrium brings every pouch back onto x = 0."""
    t = np.arange(1001) * 1e-3
    tr = act.simulate(t, np.zeros(t.size), x0=act.equilibrium_state(8000.0))
    assert tr.y[0] == pytest.approx(act.static_stroke_m(8000.0))
    assert np.all(np.diff(tr.y) <= 1e-12)
    assert tr.y[-1] == 0.0


def test_step_halving_convergence(act):
    """Halving the integration step changes the stroke by < 0.1 % of its maximum."""
    n = 1501
    t = np.arange(n) * 1e-3
    u = _random_steps(n, 15, seed=11)
    a = act.simulate(t, u).y
    b = act.simulate(t, u, max_step_s=1.25e-4).y
    assert np.max(np.abs(a - b)) < 1e-3 * np.max(np.abs(b))


def test_nonuniform_time_grid(act):
    """A non-uniform sub-grid of the samples (containing the input switches) agrees."""
    t = np.arange(401) * 1e-3
    u = np.repeat([7000.0, 3000.0, 8000.0, 0.0], 100)
    u = np.append(u, 0.0)
    fine = act.simulate(t, u)
    rng = np.random.default_rng(2)
    keep = np.unique(np.r_[0, 100, 200, 300, 400, rng.choice(401, 60, replace=False)])
    coarse = act.simulate(t[keep], u[keep])
    assert np.any(np.diff(keep) > 1)
    assert np.max(np.abs(coarse.y - fine.y[keep])) < 1e-9 * np.max(fine.y)


def test_identical_pouches_general_path(act):
    """Perturbing one pouch's initial state leaves the other (identical) pouches unchanged."""
    t = np.arange(1001) * 1e-3   # the 8.7 Hz mode (inertia N m) decays in ~0.3 s
    u = np.full(t.size, 7000.0)
    z0 = act.equilibrium_state(5000.0)
    ref = act.simulate(t, u, x0=z0)
    z1 = z0.copy()
    z1[0] *= 0.5
    pert = act.simulate(t, u, x0=z1)
    x_ref, _, _ = act.split_state(ref.x)
    x_pert, _, _ = act.split_state(pert.x)
    assert np.allclose(x_pert[:, 1:], x_ref[:, 1:], rtol=0.0, atol=1e-15)
    assert np.allclose(x_ref, x_ref[:, :1])
    assert not np.allclose(x_pert[:, 0], x_ref[:, 0])
    assert x_pert[-1, 0] == pytest.approx(x_ref[-1, 0], rel=1e-3)


def test_pouch_spread(act, spread_act):
    """Spread pouches differ slightly; total stroke is the sum of the pouch strokes."""
    strokes = spread_act.pouch_static_strokes_m(8000.0)
    assert strokes.shape == (spread_act.n_pouches,)
    assert np.std(strokes) > 0.0
    total = spread_act.static_stroke_m(8000.0)
    assert total == pytest.approx(strokes.sum())
    rel = abs(total - act.static_stroke_m(8000.0)) / act.static_stroke_m(8000.0)
    assert 0.0 < rel < 0.05
    t = np.arange(3001) * 1e-3
    tr = spread_act.simulate(t, np.full(t.size, 8000.0))
    x, _, _ = spread_act.split_state(tr.x)
    assert np.allclose(tr.y, x.sum(axis=1), rtol=0.0, atol=1e-15)
    assert x[-1] == pytest.approx(strokes, rel=1e-4)
    assert np.std(x[-1]) > 0.0
    assert np.all(x <= spread_act.x_max_m)
    lam = spread_act.linearised_eigenvalues(6000.0)
    assert lam.shape == (3 * spread_act.n_pouches,)
    assert np.all(lam.real < 0.0)


def test_pouch_spread_is_seeded():
    """The same seed gives the same pouches, another seed other pouches."""
    a = HaselActuator(HaselParams(pouch_spread=0.05, pouch_seed=1))
    b = HaselActuator(HaselParams(pouch_spread=0.05, pouch_seed=1))
    c = HaselActuator(HaselParams(pouch_spread=0.05, pouch_seed=2))
    assert np.array_equal(a.pouch_L_p_m, b.pouch_L_p_m)
    assert not np.array_equal(a.pouch_L_p_m, c.pouch_L_p_m)


def test_eigenvalues_time_scale_separation(act):
    """Above threshold: stable, slow real (RC-limited) mode of ~0.2 s, clearly separated."""
    for u in (4000.0, 6000.0, 8000.0):
        lam = act.linearised_eigenvalues(u)
        assert lam.shape == (act.state_size,)
        assert np.all(lam.real < 0.0)
        slow = lam[0]
        assert abs(slow.imag) < 1e-9
        assert 2.0 < -slow.real < 20.0
        faster = lam[np.abs(lam - slow) > 1e-3 * abs(slow)]
        assert np.min(np.abs(faster)) > 3.0 * abs(slow)


def test_bad_parameters_raise():
    """Invalid parameters raise ValueError naming the parameter."""
    with pytest.raises(ValueError, match='load_kg'):
        HaselParams(load_kg=-0.1)
    with pytest.raises(ValueError, match='L_e_m'):
        HaselParams(L_e_m=12e-3)
    with pytest.raises(ValueError, match='alpha0_rad'):
        HaselParams(alpha0_rad=2.0)
    with pytest.raises(ValueError, match='n_pouches'):
        HaselParams(n_pouches=0)
    with pytest.raises(ValueError, match='k_N_per_m'):
        HaselParams(k_N_per_m=float('nan'))
    with pytest.raises(ValueError, match='pouch_spread'):
        HaselParams(pouch_spread=-0.1)
    with pytest.raises(ValueError, match='C_par_F'):
        dataclasses.replace(HaselParams(), C_par_F=0.0)


def test_bad_inputs_raise(act):
    """Non-finite voltages and malformed time grids raise ValueError."""
    t = np.arange(5) * 1e-3
    u = np.array([0.0, 1000.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match='u_V'):
        act.simulate(t, u)
    with pytest.raises(ValueError, match='u_V'):
        act.static_stroke_m(np.inf)
    with pytest.raises(ValueError, match='u_V'):
        act.simulate(t, np.zeros(4))
    with pytest.raises(ValueError, match='t_s'):
        act.simulate(t[::-1], np.zeros(5))
    with pytest.raises(ValueError, match='x0'):
        act.simulate(t, np.zeros(5), x0=np.zeros(3))
