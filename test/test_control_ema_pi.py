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

import math

from hasel_ssm_ros.control.ema import EmaFilter
from hasel_ssm_ros.control.pi import PiController
import numpy as np
import pytest


# ---------------------------------------------------------------- EMA

@pytest.mark.parametrize('alpha', [0.05, 0.2, 0.5, 1.0])
def test_ema_step_response_is_one_minus_beta_to_the_k(alpha):
    f = EmaFilter(alpha)
    assert f.update(0.0) == 0.0
    for k in range(1, 60):
        assert f.update(1.0) == pytest.approx(1.0 - (1.0 - alpha) ** k, rel=1e-12, abs=1e-15)


def test_ema_first_sample_initialises_the_state():
    f = EmaFilter(0.1)
    assert f.value is None
    assert f.update(0.7) == 0.7
    assert f.value == 0.7
    assert f.update(0.7) == pytest.approx(0.7)
    f.reset()
    assert f.value is None
    assert f.update(-0.3) == -0.3


def test_ema_reset_to_a_value_and_recursion():
    f = EmaFilter(0.25)
    f.reset(2.0)
    assert f.value == 2.0
    assert f.update(6.0) == pytest.approx(0.25 * 6.0 + 0.75 * 2.0)
    with pytest.raises(ValueError, match='value'):
        f.reset(math.nan)


@pytest.mark.parametrize('alpha', [0.0, -0.1, 1.5, math.nan, math.inf, '0.5', True, None])
def test_ema_refuses_bad_alpha(alpha):
    with pytest.raises(ValueError, match='alpha'):
        EmaFilter(alpha)


# ---------------------------------------------------------------- PI: integral and output

def test_trapezoidal_integral_is_exact_on_a_ramp_error():
    a, T_s = 3.0, 1e-3
    pi = PiController(0.0, 1.0, T_s)
    for k in range(0, 2001):
        pi.update(a * k * T_s)
        t = k * T_s
        assert pi.integral_rad_s == pytest.approx(a * t * t / 2.0, rel=1e-9, abs=1e-15)
        assert not pi.frozen


def test_first_call_uses_e0_as_previous_error():
    pi = PiController(0.0, 1.0, 0.01)
    pi.update(2.0)
    assert pi.integral_rad_s == pytest.approx(0.01 * 2.0)   # T_s/2 (e_0 + e_0)
    pi.update(4.0)
    assert pi.integral_rad_s == pytest.approx(0.02 + 0.005 * 6.0)


def test_pi_output_is_kp_e_plus_ki_integral():
    pi = PiController(10.0, 100.0, 0.001)
    v0 = pi.update(0.5)
    assert v0 == pytest.approx(10.0 * 0.5 + 100.0 * 0.001 * 0.5)
    v1 = pi.update(0.5)
    assert v1 == pytest.approx(5.0 + 100.0 * 0.001)
    assert v1 == pytest.approx(10.0 * 0.5 + 100.0 * pi.integral_rad_s)


def test_reset_sets_integral_and_forgets_previous_error():
    pi = PiController(1.0, 1.0, 0.1)
    pi.update(1.0)
    pi.update(5.0)
    pi.reset(0.25)
    assert pi.integral_rad_s == 0.25
    assert not pi.frozen
    pi.update(-1.0)     # first call again: e_{-1} = e_0 = -1
    assert pi.integral_rad_s == pytest.approx(0.25 - 0.1)
    with pytest.raises(ValueError, match='integral'):
        pi.reset(math.inf)


# ---------------------------------------------------------------- PI: anti-windup

def _drive(pi, errors, V_hi, anti_windup):
    """Feed the errors; return the saturated outputs and the integral after each sample."""
    outs, integrals = [], []
    for e in errors:
        v = pi.update(e, V_hi_V=V_hi) if anti_windup else pi.update(e)
        outs.append(min(v, V_hi))
        integrals.append(pi.integral_rad_s)
    return outs, integrals


def test_anti_windup_stops_integration_while_saturated_and_recovers_fast():
    kp, ki, T_s, V_hi = 1.0, 100.0, 1e-3, 10.0
    n_pos = 2000
    aw = PiController(kp, ki, T_s)
    plain = PiController(kp, ki, T_s)
    out_aw, int_aw = _drive(aw, [1.0] * n_pos, V_hi, True)
    _, int_plain = _drive(plain, [1.0] * n_pos, V_hi, False)
    # the output reaches the limit within ~0.09 s; from there on the integral is constant
    k_sat = next(k for k, v in enumerate(out_aw) if v >= V_hi - 0.1)
    assert k_sat < 100
    assert max(int_aw) <= (V_hi - kp) / ki
    assert int_aw[-1] == pytest.approx((V_hi - kp) / ki, abs=T_s)
    assert int_aw[k_sat + 1:] == [int_aw[k_sat + 1]] * (n_pos - k_sat - 1)
    assert aw.frozen
    # without anti-windup the integral keeps growing: n T_s after n samples of e = 1
    assert int_plain[-1] == pytest.approx(n_pos * T_s, rel=1e-9)

    def samples_until_unsaturated(pi, anti_windup):
        for j in range(n_pos):
            v = pi.update(-1.0, V_hi_V=V_hi) if anti_windup else pi.update(-1.0)
            if v < V_hi:
                return j + 1
        return n_pos

    n_aw = samples_until_unsaturated(aw, True)
    n_plain = samples_until_unsaturated(plain, False)
    assert n_aw <= 3
    assert n_plain > 1800            # the wound-up integrator needs ~1.9 s to come back
    assert not aw.frozen             # the reversed error is integrated again


def test_directional_freeze_lets_a_wrong_side_integral_unwind():
    # an integral left below the side's bound [0, V_hi]: the error now asks for more voltage
    kw = {'V_lo_V': 0.0, 'V_hi_V': 8000.0}
    directional = PiController(1000.0, 5000.0, 1e-3)
    literal = PiController(1000.0, 5000.0, 1e-3, directional=False)
    for pi in (directional, literal):
        pi.reset(integral=-0.5)             # k_i I = -2500 V: tentative command below 0 V
    out_d = [directional.update(0.1, **kw) for _ in range(6000)]
    out_l = [literal.update(0.1, **kw) for _ in range(6000)]
    assert literal.integral_rad_s == -0.5   # the literal rule never integrates again ...
    assert max(out_l) < 0.0                 # ... so the muscle side sees 0 V for good
    assert directional.integral_rad_s > -0.5 + 0.1 * 5.9
    assert out_d[-1] > 0.0                  # the directional rule recovers on its own
    # the directional rule still stops growth into a violated bound
    pi = PiController(0.0, 1000.0, 1e-3)
    pi.reset(integral=9.0)                   # 9000 V > V_hi
    pi.update(1.0, **kw)
    assert pi.frozen and pi.integral_rad_s == 9.0
    pi.update(-1.0, **kw)                    # trapezoid: (1 + -1) / 2 = 0, no change yet
    pi.update(-1.0, **kw)
    assert not pi.frozen and pi.integral_rad_s < 9.0


@pytest.mark.parametrize('e, V_ff, frozen, integral', [
    (1.0, 9000.0, True, 0.0),         # V_ff alone is beyond V_hi
    (1.0, 7999.5, False, 0.5e-3),     # V_ff + ki I_c = 7999.5 + 1 > V_hi: up to V_hi only
    (-1.0, 0.0, True, 0.0),           # below V_lo
    (1.0, 100.0, False, 1e-3),        # inside
    (-1.0, 500.0, False, -1e-3),      # inside, integrating downwards
])
def test_integrator_freezes_when_tentative_total_leaves_the_bounds(e, V_ff, frozen, integral):
    pi = PiController(0.0, 1000.0, 1e-3)
    pi.update(e, V_ff_V=V_ff, V_lo_V=0.0, V_hi_V=8000.0)
    assert pi.frozen is frozen
    assert pi.integral_rad_s == pytest.approx(integral, abs=1e-15)
    pi.update(e, V_ff_V=V_ff, V_lo_V=0.0, V_hi_V=8000.0)
    if V_ff > 7000.0:                 # on (or beyond) the bound: no further
        assert pi.frozen and pi.integral_rad_s == pytest.approx(integral, abs=1e-15)
        assert V_ff + 1000.0 * pi.integral_rad_s <= 8000.0 + 1e-9 or V_ff > 8000.0


def test_an_integral_step_larger_than_the_slew_bound_does_not_lock_the_integrator():
    # k_i T_s e = 2e7 x 1e-3 x 2e-3 = 40 V per sample > dV_max = 20 V.  The paper's rule
    # (and a directional freeze of the whole step) would freeze the integrator for good: the
    # tentative command always exceeds the last one by more than dV_max.  Integrating up to
    # the slew bound makes the command rise by dV_max per sample, as fast as it may.
    pi = PiController(1e6, 2e7, 1e-3)
    v = pi.update(2e-3, V_lo_V=0.0, V_hi_V=8000.0, V_prev_V=2000.0, dV_max_V=20.0)
    outputs = [v]
    for _ in range(50):
        v = pi.update(2e-3, V_lo_V=0.0, V_hi_V=8000.0, V_prev_V=v, dV_max_V=20.0)
        outputs.append(v)
        assert not pi.frozen
    np.testing.assert_allclose(np.diff(outputs), 20.0, rtol=1e-9)
    literal = PiController(1e6, 2e7, 1e-3, directional=False)
    v = 2000.0
    for _ in range(50):
        v = literal.update(2e-3, V_lo_V=0.0, V_hi_V=8000.0, V_prev_V=v, dV_max_V=20.0)
    assert literal.frozen and literal.integral_rad_s == 0.0 and v == pytest.approx(2000.0)


def test_integrator_freezes_on_slew_violation_and_on_hold():
    pi = PiController(100.0, 1000.0, 1e-3)
    # |V_tent - V_prev| = |100 + 1 - 0| > 40: frozen
    v = pi.update(1.0, V_prev_V=0.0, dV_max_V=40.0)
    assert pi.frozen and pi.integral_rad_s == 0.0 and v == pytest.approx(100.0)
    # now close to the previous output: integrates
    pi.update(1.0, V_prev_V=100.0, dV_max_V=40.0)
    assert not pi.frozen
    stored = pi.integral_rad_s
    pi.update(1.0, hold=True)
    assert pi.frozen and pi.integral_rad_s == stored


def test_frozen_sample_still_becomes_the_previous_error():
    pi = PiController(0.0, 1.0, 1.0)
    pi.update(2.0, hold=True)           # frozen, but e_{k-1} := 2
    pi.update(4.0)
    assert pi.integral_rad_s == pytest.approx(0.5 * (4.0 + 2.0))


def test_non_finite_tentative_command_freezes():
    pi = PiController(1.0, 1.0, 1e-3)
    pi.update(math.nan)
    assert pi.frozen and pi.integral_rad_s == 0.0


@pytest.mark.parametrize('args, name', [
    ((-1.0, 0.0, 1e-3), 'kp_V_per_rad'),
    ((math.nan, 0.0, 1e-3), 'kp_V_per_rad'),
    ((0.0, -1.0, 1e-3), 'ki_V_per_rad_s'),
    ((0.0, math.inf, 1e-3), 'ki_V_per_rad_s'),
    ((0.0, 0.0, 0.0), 'T_s_s'),
    ((0.0, 0.0, -1e-3), 'T_s_s'),
    ((0.0, 0.0, '1e-3'), 'T_s_s'),
])
def test_pi_refuses_bad_parameters(args, name):
    with pytest.raises(ValueError, match=name):
        PiController(*args)
