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

from collections import deque
import math
import subprocess
import sys

from hasel_ssm_ros.control.pipeline import ControllerConfig, ControlPipeline, StepResult
from hasel_ssm_ros.control.safety import SAFE_COMMAND, SafetyLimits
from hasel_ssm_ros.control.scheduler import Phase, SchedulerParams
from hasel_ssm_ros.control.stages import SideMapper
from hasel_ssm_ros.limits import DV_MAX_V
from hasel_ssm_ros.model.slow_manifold import SlowManifold
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

T_S = 1e-3
N_ENG, N_RAMP, N_COOL = 30, 50, 100          # the SchedulerParams defaults at 1 kHz
FAST_SLEW = SafetyLimits(dV_max_V=1e5)         # slew never binds: the scheduler timing shows


def _linear_model(rad_per_V=1e-4, V_range=8000.0):
    """Return the SM ``theta = rad_per_V * V`` over ``[-V_range, V_range]`` V."""
    return SlowManifold([0.0, rad_per_V], -V_range, V_range, input_unit='V', output_unit='rad')


class FirstOrderJoint:
    """``tau dtheta/dt = -theta + K (V_right - V_left)``, exactly discretised at T_s."""

    def __init__(self, K_rad_per_V=1e-4, tau_s=0.05, theta0=0.0):
        self.a = math.exp(-T_S / tau_s)
        self.K = K_rad_per_V
        self.theta = theta0

    def step(self, res):
        v = res.V_right_V - res.V_left_V
        self.theta = self.a * self.theta + (1.0 - self.a) * self.K * v
        return self.theta


# ---------------------------------------------------------------- open loop

def test_open_loop_signed_input_follows_the_scheduler_timings():
    pipe = ControlPipeline(ControllerConfig(mode='open_loop', limits=FAST_SLEW))
    u = [2000.0] * 300 + [-1500.0] * 300
    res = [pipe.step(0.0, 0.0, v) for v in u]
    assert all(isinstance(r, StepResult) for r in res)
    # right side: engagement with 0 V, ramp 2000 j / n_ramp, then 2000 V
    for k in range(N_ENG):
        r = res[k]
        assert (r.phase, r.V_right_V, r.V_left_V) == (Phase.ENGAGING, 0.0, 0.0)
        assert (r.clutch_right, r.clutch_left, r.active_side) == (1, 0, 1)
    for j in range(1, N_RAMP + 1):
        r = res[N_ENG + j - 1]
        assert r.phase == Phase.RAMPING
        assert r.V_right_V == pytest.approx(2000.0 * j / N_RAMP)
        assert r.V_left_V == 0.0
    for r in res[N_ENG + N_RAMP:300]:
        assert (r.phase, r.V_right_V, r.V_left_V, r.clutch_right) == (Phase.ACTIVE, 2000.0,
                                                                      0.0, 1)
    # the sign change at k = 300 (cooldown long over): right released and at 0 V at once
    r = res[300]
    assert (r.phase, r.active_side, r.clutch_right, r.clutch_left) == (Phase.ENGAGING, -1, 0, 1)
    assert (r.V_right_V, r.V_left_V) == (0.0, 0.0)
    assert all(x.V_left_V == 0.0 and x.V_right_V == 0.0 for x in res[300:300 + N_ENG])
    for j in range(1, N_RAMP + 1):
        assert res[300 + N_ENG + j - 1].V_left_V == pytest.approx(1500.0 * j / N_RAMP)
    assert all(x.V_left_V == 1500.0 and x.clutch_left == 1 for x in res[300 + N_ENG + N_RAMP:])
    assert all(x.V_tot_V == v and x.V_ff_V == 0.0 and x.V_fb_V == 0.0 for x, v in zip(res, u))


def test_open_loop_dead_zone_and_cooldown():
    pipe = ControlPipeline(ControllerConfig(mode='open_loop', limits=FAST_SLEW, eps_V=300.0))
    # inside the dead zone nothing is requested: stays IDLE
    for r in [pipe.step(0.0, 0.0, 200.0) for _ in range(10)]:
        assert r.phase == Phase.IDLE and (r.V_right_V, r.V_left_V) == (0.0, 0.0)
    # engage the right side, then go back into the dead zone: the side is kept
    [pipe.step(0.0, 0.0, 1000.0) for _ in range(N_ENG + N_RAMP)]
    r = pipe.step(0.0, 0.0, 200.0)
    assert (r.phase, r.active_side, r.V_right_V) == (Phase.ACTIVE, 1, 200.0)
    # a small negative u on the right side gives 0 V (a muscle only pulls), side kept
    r = pipe.step(0.0, 0.0, -200.0)
    assert (r.active_side, r.V_right_V, r.V_left_V) == (1, 0.0, 0.0)
    # a reverse request during the rest of the cooldown is ignored ...
    res = [pipe.step(0.0, 0.0, -1000.0) for _ in range(N_COOL - 2)]
    assert all(x.active_side == 1 and x.V_right_V == 0.0 for x in res)
    # ... and accepted on the first sample after it
    r = pipe.step(0.0, 0.0, -1000.0)
    assert (r.phase, r.active_side, r.clutch_right, r.clutch_left) == (Phase.ENGAGING, -1, 0, 1)


def test_open_loop_is_slew_limited_by_default():
    pipe = ControlPipeline(ControllerConfig(mode='open_loop'))     # dV_max = 20 V per sample
    assert DV_MAX_V == 20.0                    # the default of hasel_ssm_ros.limits
    res = [pipe.step(0.0, 0.0, 8000.0) for _ in range(N_ENG + 400)]
    v = [r.V_right_V for r in res]
    assert v[:N_ENG] == [0.0] * N_ENG
    # the ramp asks for 160 V per sample; the safety stage allows 20
    assert v[N_ENG:N_ENG + 5] == pytest.approx([20.0, 40.0, 60.0, 80.0, 100.0])
    assert v[N_ENG + 398] == pytest.approx(7980.0) and v[N_ENG + 399] == pytest.approx(8000.0)
    assert max(v) == 8000.0


# ---------------------------------------------------------------- feedforward

@pytest.mark.parametrize('theta_d, side', [(0.3, 1), (-0.3, -1)])
def test_ff_constant_reference_gives_the_inverse_voltage_after_ramp(theta_d, side):
    model = _linear_model(1e-4)
    pipe = ControlPipeline(ControllerConfig(mode='ff'), model)
    res = [pipe.step(theta_d, 0.0) for _ in range(400)]
    V_target = 3000.0
    assert all(r.V_ff_V == pytest.approx(side * V_target) for r in res)
    assert all(r.V_fb_V == 0.0 for r in res)
    mag = [r.V_right_V if side > 0 else r.V_left_V for r in res]
    other = [r.V_left_V if side > 0 else r.V_right_V for r in res]
    assert other == [0.0] * 400
    assert mag[:N_ENG] == [0.0] * N_ENG
    # ramp gain j / n_ramp on 3000 V, subject to the default slew bound (20 V per sample)
    prev = 0.0
    for k in range(N_ENG, 400):
        j = k - N_ENG + 1
        wanted = V_target * min(1.0, j / N_RAMP)
        expected = min(wanted, prev + DV_MAX_V)
        assert mag[k] == pytest.approx(expected)
        prev = mag[k]
    assert mag[-1] == pytest.approx(V_target)
    assert res[-1].phase == Phase.ACTIVE and res[-1].active_side == side


def test_ff_dead_zone_keeps_idle_and_targets_outside_the_image_are_clipped():
    pipe = ControlPipeline(ControllerConfig(mode='ff', eps_V=300.0), _linear_model(1e-4))
    r = pipe.step(0.02, 0.0)                     # V_ff = 200 V < eps_V
    assert r.V_ff_V == pytest.approx(200.0) and r.phase == Phase.IDLE
    r = pipe.step(5.0, 0.0)                      # beyond g's image (0.8 rad): 8000 V
    assert r.V_ff_V == pytest.approx(8000.0) and r.phase == Phase.ENGAGING
    # a model calibrated beyond V_max: V_ff is clipped to [-V_max, V_max]
    wide = ControlPipeline(ControllerConfig(mode='ff'), _linear_model(1e-4, V_range=12000.0))
    assert wide.step(1.1, 0.0).V_ff_V == 8000.0
    assert wide.step(-1.1, 0.0).V_ff_V == -8000.0


# ---------------------------------------------------------------- feedback

def _closed_loop(pipe, plant, refs):
    theta = plant.theta
    out = []
    for th_d in refs:
        r = pipe.step(th_d, theta)
        theta = plant.step(r)
        out.append((r, theta))
    return out


def test_fb_drives_a_first_order_plant_to_the_reference_on_both_sides():
    cfg = ControllerConfig(mode='fb', kp_V_per_rad=5000.0, ki_V_per_rad_s=1e5)
    pipe = ControlPipeline(cfg)
    plant = FirstOrderJoint(K_rad_per_V=1e-4, tau_s=0.05)
    out = _closed_loop(pipe, plant, [0.3] * 3000 + [-0.2] * 3000)
    r, theta = out[2999]
    assert theta == pytest.approx(0.3, abs=1e-3)
    assert r.active_side == 1 and r.V_right_V == pytest.approx(3000.0, rel=0.01)
    assert r.V_ff_V == 0.0 and r.V_fb_V == pytest.approx(r.V_tot_V)
    r, theta = out[-1]
    assert theta == pytest.approx(-0.2, abs=1e-3)
    assert r.active_side == -1 and r.V_left_V == pytest.approx(2000.0, rel=0.01)
    for r, _ in out:
        assert not (r.clutch_right and r.clutch_left)
        assert r.fault is None


def test_pi_integrator_restarts_at_a_side_switch():
    # Without the restart the right side's positive integral would keep the tentative
    # command of the left side above 0 V, freeze the integrator there and leave the joint at
    # rest (the two-sided test above would end at 0 rad instead of -0.2 rad).
    cfg = ControllerConfig(mode='fb', kp_V_per_rad=5000.0, ki_V_per_rad_s=1e5)
    pipe = ControlPipeline(cfg)
    plant = FirstOrderJoint()
    _closed_loop(pipe, plant, [0.3] * 1000)
    assert pipe.pi.integral_rad_s > 0.02
    r, _ = _closed_loop(pipe, plant, [-0.2])[0]
    assert r.phase == Phase.ENGAGING and r.active_side == -1
    assert pipe.pi.integral_rad_s == 0.0


def test_fb_integrator_is_held_while_idle_and_engaging():
    cfg = ControllerConfig(mode='fb', kp_V_per_rad=5000.0, ki_V_per_rad_s=1e5)
    pipe = ControlPipeline(cfg)
    for _ in range(N_ENG):
        r = pipe.step(0.3, 0.0)
        assert r.phase == Phase.ENGAGING and pipe.pi.frozen
    assert pipe.pi.integral_rad_s == 0.0
    pipe2 = ControlPipeline(ControllerConfig(mode='fb', kp_V_per_rad=1.0, ki_V_per_rad_s=1.0,
                                             eps_theta_rad=0.05))
    pipe2.step(0.01, 0.0)                        # inside the dead zone: IDLE, held
    assert pipe2.scheduler.phase == Phase.IDLE and pipe2.pi.frozen


def test_ff_fb_removes_the_steady_state_error_of_a_wrong_model():
    model = _linear_model(1e-4)                  # the model believes K = 1e-4 rad/V
    refs = [0.3] * 3000
    ff = ControlPipeline(ControllerConfig(mode='ff'), model)
    out_ff = _closed_loop(ff, FirstOrderJoint(K_rad_per_V=0.8e-4), refs)
    both = ControlPipeline(ControllerConfig(mode='ff+fb', kp_V_per_rad=2000.0,
                                            ki_V_per_rad_s=4e4), model)
    out_both = _closed_loop(both, FirstOrderJoint(K_rad_per_V=0.8e-4), refs)
    assert out_ff[-1][1] == pytest.approx(0.24, abs=1e-3)          # 20 % gain error
    assert out_both[-1][1] == pytest.approx(0.3, abs=1e-3)
    r = out_both[-1][0]
    assert r.V_ff_V == pytest.approx(3000.0)
    assert r.V_fb_V == pytest.approx(750.0, rel=0.02)
    assert r.V_right_V == pytest.approx(r.V_tot_V)


@pytest.mark.parametrize('mode, args', [
    ('open_loop', (0.0, 0.0, 0.0)),
    ('fb', (0.0, 0.0)),
    ('ff', (0.0, 0.0)),
])
def test_zero_dead_zone_requests_no_side_for_an_exact_zero(mode, args):
    cfg = ControllerConfig(mode=mode, eps_V=0.0, eps_theta_rad=0.0)
    pipe = ControlPipeline(cfg, _linear_model() if mode == 'ff' else None)
    assert pipe.step(*args).phase == Phase.IDLE
    r = pipe.step(1e-6, 0.0, 1e-6)
    assert r.phase == Phase.ENGAGING and r.active_side == 1


def test_ema_filters_the_measurement():
    pipe = ControlPipeline(ControllerConfig(mode='fb', ema_alpha=0.5))
    assert pipe.step(0.0, 0.4).theta_filt_rad == 0.4
    assert pipe.step(0.0, 0.0).theta_filt_rad == pytest.approx(0.2)


# ---------------------------------------------------------------- faults and reset

def test_out_of_bounds_angle_trips_and_re_engages_from_scratch_after_reset():
    pipe = ControlPipeline(ControllerConfig(mode='open_loop', limits=FAST_SLEW))
    [pipe.step(0.0, 0.0, 1000.0) for _ in range(200)]
    r = pipe.step(0.0, 1.5, 1000.0)
    assert (r.V_right_V, r.V_left_V, r.clutch_right, r.clutch_left) == (0.0, 0.0, 0, 0)
    assert 'theta_rad' in r.fault and pipe.safety.tripped
    for _ in range(5):                            # latched although the angle is fine again
        r = pipe.step(0.0, 0.0, 1000.0)
        assert (r.V_right_V, r.clutch_right, r.phase) == (0.0, 0, Phase.IDLE)
        assert r.fault == pipe.safety.tripped
    pipe.safety.reset()
    res = [pipe.step(0.0, 0.0, 1000.0) for _ in range(N_ENG + 1)]
    assert [x.phase for x in res] == [Phase.ENGAGING] * N_ENG + [Phase.RAMPING]
    assert all(x.fault is None for x in res)
    assert res[-1].V_right_V == pytest.approx(1000.0 / N_RAMP)


@pytest.mark.parametrize('mode, args, name', [
    ('fb', (math.nan, 0.0), 'theta_d_rad'),
    ('ff', (math.inf, 0.0), 'theta_d_rad'),
    ('fb', (0.1, math.nan), 'theta_meas_rad'),
    ('open_loop', (0.0, 0.0, math.nan), 'u_open_V'),
])
def test_non_finite_inputs_trip_without_poisoning_the_state(mode, args, name):
    model = _linear_model() if mode == 'ff' else None
    pipe = ControlPipeline(ControllerConfig(mode=mode, kp_V_per_rad=100.0,
                                            ki_V_per_rad_s=100.0), model)
    pipe.step(0.1, 0.05, 1000.0)
    r = pipe.step(*args)
    assert (r.V_right_V, r.V_left_V, r.clutch_right, r.clutch_left) == (0.0, 0.0, 0, 0)
    assert name in r.fault and name in pipe.safety.tripped
    assert math.isfinite(pipe.ema.value) and math.isfinite(pipe.pi.integral_rad_s)
    pipe.reset()
    assert pipe.safety.tripped is None and pipe.scheduler.phase == Phase.IDLE
    assert pipe.ema.value is None and pipe.pi.integral_rad_s == 0.0
    assert pipe.step(0.1, 0.0, 1000.0).fault is None


def test_non_numeric_input_is_a_value_error():
    pipe = ControlPipeline(ControllerConfig(mode='fb'))
    with pytest.raises(ValueError, match='theta_meas_rad'):
        pipe.step(0.0, 'zero')
    with pytest.raises(ValueError, match='theta_d_rad'):
        pipe.step(None, 0.0)


# ---------------------------------------------------------------- configuration

@pytest.mark.parametrize('kwargs, name', [
    ({'mode': 'pid'}, 'mode'),
    ({'mode': None}, 'mode'),
    ({'mode': 'fb', 'kp_V_per_rad': -1.0}, 'kp_V_per_rad'),
    ({'mode': 'fb', 'ki_V_per_rad_s': math.nan}, 'ki_V_per_rad_s'),
    ({'mode': 'fb', 'ema_alpha': 0.0}, 'ema_alpha'),
    ({'mode': 'fb', 'ema_alpha': 1.5}, 'ema_alpha'),
    ({'mode': 'fb', 'T_s_s': 0.0}, 'T_s_s'),
    ({'mode': 'fb', 'T_s_s': 2e-3}, 'T_s_s'),                       # differs from scheduler.T_s_s
    ({'mode': 'fb', 'eps_V': -1.0}, 'eps_V'),
    ({'mode': 'fb', 'eps_theta_rad': math.inf}, 'eps_theta_rad'),
    ({'mode': 'fb', 'scheduler': {'tau_eng_s': 0.03}}, 'scheduler'),
    ({'mode': 'fb', 'limits': None}, 'limits'),
])
def test_config_refuses_bad_fields(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ControllerConfig(**kwargs)


def test_config_needs_a_mode():
    with pytest.raises(TypeError, match='mode'):
        ControllerConfig()


def test_config_accepts_a_consistent_sampling_period():
    cfg = ControllerConfig(mode='fb', T_s_s=2e-3, scheduler=SchedulerParams(T_s_s=2e-3))
    assert cfg.T_s_s == 2e-3 and cfg.scheduler.n_eng == 15


def test_ff_modes_need_a_joint_model():
    for mode in ('ff', 'ff+fb'):
        with pytest.raises(ValueError, match='model'):
            ControlPipeline(ControllerConfig(mode=mode))
        with pytest.raises(ValueError, match='rad'):
            ControlPipeline(ControllerConfig(mode=mode),
                            SlowManifold([0.0, 1e-6], -8000.0, 8000.0))   # V -> m
        with pytest.raises(ValueError, match='inverse'):
            ControlPipeline(ControllerConfig(mode=mode), object())
    assert ControlPipeline(ControllerConfig(mode='fb')).model is None
    with pytest.raises(ValueError, match='ControllerConfig'):
        ControlPipeline({'mode': 'fb'})


def test_control_core_does_not_import_rclpy():
    code = ('import sys, hasel_ssm_ros.control, hasel_ssm_ros.control.pipeline; '
            "sys.exit(1 if 'rclpy' in sys.modules else 0)")
    assert subprocess.run([sys.executable, '-c', code]).returncode == 0


@settings(max_examples=100, deadline=None)
@given(mode=st.sampled_from(['ff', 'fb', 'ff+fb', 'open_loop']),
       stream=st.lists(st.tuples(st.floats(-1.5, 1.5), st.floats(-1.3, 1.3),
                                 st.floats(-9000.0, 9000.0)), min_size=1, max_size=300),
       reps=st.integers(1, 40))
def test_pipeline_outputs_respect_the_limits_for_any_input(mode, stream, reps):
    lim = SafetyLimits()
    model = _linear_model() if mode in ('ff', 'ff+fb') else None
    sched = SchedulerParams(0.003, 0.005, 0.004)
    pipe = ControlPipeline(ControllerConfig(mode=mode, kp_V_per_rad=3000.0,
                                            ki_V_per_rad_s=3e4, scheduler=sched), model)
    prev_r = prev_l = 0.0
    for th_d, th, u in stream:
        for _ in range(reps):                  # hold each input a while
            r = pipe.step(th_d, th, u)
            assert not (r.clutch_right and r.clutch_left)
            assert 0.0 <= r.V_right_V <= lim.V_max_V and 0.0 <= r.V_left_V <= lim.V_max_V
            assert r.V_right_V == 0.0 or r.clutch_right == 1
            assert r.V_left_V == 0.0 or r.clutch_left == 1
            for v, p in ((r.V_right_V, prev_r), (r.V_left_V, prev_l)):
                assert v == 0.0 or abs(v - p) <= lim.dV_max_V * (1 + 1e-9)
            if r.phase in (Phase.IDLE, Phase.ENGAGING):
                assert (r.V_right_V, r.V_left_V) == (0.0, 0.0)
            if abs(th) > lim.theta_max_rad:
                assert r.fault is not None
            if r.fault is not None and pipe.safety.tripped:
                pipe.reset()
            prev_r, prev_l = r.V_right_V, r.V_left_V


def test_side_mapper_restarts_the_sequence_when_its_clutch_was_released_downstream():
    # the node graph's counterpart of the re-engagement above: the clutch_scheduler node
    # sees the supervisor's safe state on muscle_command and restarts from IDLE
    mapper = SideMapper(SchedulerParams(), eps_V=300.0, eps_theta_rad=0.01)
    outs = [mapper.step(1) for _ in range(N_ENG + N_RAMP + 10)]
    assert outs[-1].phase == Phase.ACTIVE
    requested = mapper.command(2000.0, outs[-1])
    assert not mapper.observe_applied(requested, requested)      # passed through: no change
    assert mapper.scheduler.phase == Phase.ACTIVE
    assert mapper.observe_applied(requested, SAFE_COMMAND)         # released: restart
    assert mapper.scheduler.phase == Phase.IDLE
    again = [mapper.step(1) for _ in range(N_ENG + 1)]
    assert [o.phase for o in again] == [Phase.ENGAGING] * N_ENG + [Phase.RAMPING]
    assert mapper.command(2000.0, again[-1]).V_right_V == pytest.approx(2000.0 / N_RAMP)
    idle = mapper.command(0.0, SideMapper(SchedulerParams(), 0.0, 0.0).step(0))
    assert not mapper.observe_applied(idle, SAFE_COMMAND)          # nothing was engaged


@settings(max_examples=300, deadline=None)
@given(lag=st.integers(0, 30), batch=st.integers(1, 15), feedback_first=st.booleans(),
       trips=st.lists(st.tuples(st.integers(0, 150), st.integers(1, 150)), max_size=3),
       side=st.sampled_from([1, -1]))
def test_the_plant_gets_the_whole_engagement_wait_when_the_applied_commands_are_seen_late(
        lag, batch, feedback_first, trips, side):
    # the clutch_scheduler node's view, as a lagging executor gives it: the node runs every
    # `batch` samples; its feedback and muscle_command subscriptions keep the last 10 messages
    # each (the oldest are dropped), one queue taken before the other; what the supervisor
    # applied arrives `lag` samples after it was sent.  The supervisor answers every request:
    # the safe state during each trip (a gap before it, then its length beyond the time the
    # scheduler needs to see it: a reset within that lag is not covered, see the README) and
    # at the start (waiting for its inputs), the request itself otherwise.  Every time the
    # plant gets a clutch engaged it gets it at 0 V for at least n_eng samples before any
    # voltage on that side: a stage that lags passes fewer commands, not a shorter wait
    mapper = SideMapper(SchedulerParams(), eps_V=300.0, eps_theta_rad=0.01)
    # the scheduler sees a safe command `lag` samples after it went out, at its next wake
    # after that, and it may take that wake's samples first: 2 wakes plus the lag
    seen_after = lag + 2 * batch
    tripped = set(range(0, seen_after + 1))
    t = len(tripped)
    for gap, extra in trips:
        t += gap
        length = seen_after + extra
        tripped.update(range(t, t + length))
        t += length
    feedback, seen = deque(maxlen=10), deque(maxlen=10)
    in_flight, plant = deque(), []
    for k in range(t + 2 * (lag + batch) + N_ENG + N_RAMP + 20):
        feedback.append(k)
        if k % batch != batch - 1:
            continue
        while in_flight and in_flight[0][0] <= k:
            seen.append(in_flight.popleft()[1])
        for queue in ((feedback, seen) if feedback_first else (seen, feedback)):
            while queue:
                item = queue.popleft()
                if queue is seen:
                    mapper.observe_applied(*item)
                    continue
                req = mapper.command(2000.0 * side, mapper.step(side))
                app = SAFE_COMMAND if k in tripped else req
                plant.append(app)
                in_flight.append((k + lag, (req, app)))
    clutch, volts = (2, 0) if side > 0 else (3, 1)
    run = 0              # commands the plant got with this side's clutch engaged at 0 V
    for i, c in enumerate(plant):
        if c[clutch] < 0.5:
            assert c[volts] == 0.0
            run = 0
        elif c[volts] == 0.0 and run >= 0:
            run += 1
        elif run >= 0:
            assert run >= N_ENG, f'voltage after {run} engaged commands at 0 V (command {i})'
            run = -1     # energised: the wait is over until the clutch is released again
    assert plant[-1][volts] > 0.0, 'the joint never got voltage after the last trip'


def test_a_schedule_lag_shows_the_pi_the_hold_of_that_many_samples_ago():
    # in 'fb' the side and hold follow theta_d alone, so they are the same at every lag;
    # with small gains and one side (the error never pushes below 0 V) no bound is hit, and
    # the integrator is frozen exactly when held
    refs = [0.0] * 5 + [0.3] * 300 + [0.0] * 300

    def frozen(lag):
        pipe = ControlPipeline(ControllerConfig(mode='fb', kp_V_per_rad=10.0,
                                                ki_V_per_rad_s=10.0,
                                                schedule_lag_samples=lag))
        flags = []
        for th_d in refs:
            pipe.step(th_d, 0.0)
            flags.append(pipe.pi.frozen)
        return flags

    now, late = frozen(0), frozen(3)
    assert any(now) and not all(now)
    assert late == [True] * 3 + now[:-3]
    assert frozen(0) == now


@pytest.mark.parametrize('bad', [-1, 1.5, True, '2'])
def test_a_bad_schedule_lag_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match='schedule_lag_samples must be an int >= 0'):
        ControllerConfig(mode='fb', schedule_lag_samples=bad)
