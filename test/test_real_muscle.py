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

"""The real muscle's forced condition: its rig (amplifier, friction, retention, creep, drift)."""

from dataclasses import replace
import math
import os

from hasel_ssm_ros.bench import modeling, real_muscle
from hasel_ssm_ros.plant.hasel import HaselActuator, HaselParams
from hasel_ssm_ros.plant.muscle import muscle_condition_from_dict, MuscleRig, SingleMuscle
import numpy as np
import pytest
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FORCED = os.path.join(ROOT, 'config', 'peano_hasel_14_forced.yaml')
STEP = os.path.join(ROOT, 'config', 'peano_hasel_14.yaml')


@pytest.fixture(scope='module')
def forced():
    """Return the forced condition's (HaselParams, MuscleRig), loaded by the bench's loader."""
    return modeling.load_muscle_condition(FORCED)


@pytest.fixture(scope='module')
def figures(forced):
    """Return the forced condition's figures by the protocols of the real recordings."""
    return real_muscle.figures(*forced)


def test_the_two_conditions_are_the_same_pouches_and_load_on_two_rigs(forced):
    """Same pouches and load; the step condition keeps the ideal rig and its own file."""
    params, rig = forced
    step_params, step_rig = modeling.load_muscle_condition(STEP)
    assert step_params == HaselParams() and step_rig == MuscleRig()
    for name in ('n_pouches', 'L_p_m', 'L_e_m', 'w_m', 't_m', 'load_kg'):
        assert getattr(params, name) == pytest.approx(getattr(step_params, name)), name
    assert rig.retention_weights and rig.creep_fractions and rig != MuscleRig()
    with open(FORCED) as f:
        raw = yaml.safe_load(f)
    assert set(raw['rig']) <= set(MuscleRig().to_dict())
    assert MuscleRig.from_dict(rig.to_dict()) == rig


@pytest.mark.parametrize('row', ['creep within a hold', '5.5 kV step: final',
                                 'linear 2nd-order fit: natural frequency', 'chirp resonance',
                                 'hysteresis 1-2 kV', 'hysteresis 1-4 kV', 'hysteresis 1-7 kV',
                                 'hysteresis at 1 Hz'])
def test_the_forced_condition_reproduces_the_measured_figure(figures, row):
    """Each figure the calibration reaches, within the issue's tolerance (the table: bench)."""
    rows = {r['figure']: r for r in real_muscle.compare(figures)}
    match = [r for name, r in rows.items() if name.startswith(row)]
    assert len(match) == 1, (row, list(rows))
    assert match[0]['ok'], match[0]


def test_the_hold_curve_within_0_3_mm_above_the_threshold_region(figures):
    """From 1.5 kV up every hold within 0.3 mm; at 0.5 and 1 kV the zipping threshold."""
    err = np.array(figures['hold_mm']) - np.array(real_muscle.MEASURED['hold_mm'])
    assert np.all(np.abs(err[2:]) <= 0.3), err
    # the threshold region: 0.03 and 0.35 mm measured; the simulated muscle has not left its
    # stop at 1 kV (the retention takes ~530 V off a rising voltage)
    assert figures['hold_mm'][0] < 0.05 and 0.0 <= figures['hold_mm'][1] <= 0.35


def test_hysteresis_is_rate_independent_and_grows_with_the_cycle(forced):
    """Slow cycles: the same width at 0.25 and 0.5 Hz; a larger cycle, a wider loop."""
    params, rig = forced
    widths = [real_muscle.hysteresis_mm(params, rig, 1e3 * kv, frequencies_hz=(0.25, 0.5))
              for kv in real_muscle.CYCLE_HIGH_KV]
    for w0, by_f in widths:
        assert w0 > 0.3
        assert abs(by_f[0.25] - by_f[0.5]) < 0.25 * w0, by_f
    assert widths[0][0] < widths[1][0] < widths[2][0]
    ideal = real_muscle.hysteresis_mm(params, MuscleRig(), 4000.0, frequencies_hz=(0.25, 0.5))
    assert abs(ideal[0]) < 0.15        # without the rig's memory: (almost) no loop


def test_drift_moves_the_stroke_by_its_gain_and_offset(forced):
    """drift_gain / drift_offset_m: the recording-to-recording change, as parameters."""
    params, rig = forced
    u = np.concatenate([np.linspace(0.0, 5000.0, 1000), np.full(1000, 5000.0)])
    base = real_muscle._run(params, rig, u)
    up = real_muscle._run(params, replace(rig, drift_offset_m=0.9e-3), u)
    np.testing.assert_allclose(up - base, 0.9, atol=1e-9)
    gain = real_muscle._run(params, replace(rig, drift_gain=1.15), u)
    np.testing.assert_allclose(gain, 1.15 * base, rtol=1e-12, atol=1e-12)
    ramp = real_muscle._run(params, replace(rig, drift_offset_m_per_s=1e-4), u)
    assert ramp[-1] - base[-1] == pytest.approx(0.1 * 2.0, rel=1e-9)   # 0.1 mm/s over 2 s


def test_the_amplifier_limits_hold_at_every_sample(forced):
    """Slew and current limit: the applied voltage and the charge never move faster."""
    params, rig = forced
    rig = replace(rig, amplifier_slew_V_per_s=20000.0, amplifier_current_limit_A=2e-4,
                  sensor_noise_m=0.0)
    m = SingleMuscle(params, rig=rig)
    V, Q = [], []
    for v in np.concatenate([np.full(600, 8000.0), np.zeros(300), np.full(300, 4000.0)]):
        m.step(v)
        V.append(m.voltage_V)
        Q.append(m._Q)
    assert np.max(np.abs(np.diff(V))) <= 20000.0 * 1e-3 + 1e-9
    dq_max = 2e-4 * 1e-3 / params.n_pouches
    assert np.max(np.diff(Q)) <= dq_max * (1 + 1e-9)
    assert max(V) == pytest.approx(8000.0)


def test_a_flat_pouch_forgets_its_friction(forced):
    """Released to 0 V the pouches land on their stop: no zipping front, nothing sticks."""
    params, rig = forced
    m = SingleMuscle(params, rig=replace(rig, sensor_noise_m=0.0, friction_forces_N=(0.3, 0.2),
                                         friction_stiffnesses_N_per_m=(6000.0, 100.0)))
    for v in [6000.0] * 1500 + [2000.0] * 500:
        m.step(v)
    assert m.friction_force_N != 0.0          # it holds the stroke up on the way down
    for v in [0.0] * 3000:
        m.step(v)
    assert m._x == 0.0 and m.friction_force_N == 0.0


def test_the_payload_inertia_is_reflected_to_every_pouch():
    """Series pouches carry the load at the chain's end: each pouch's equation sees N m."""
    act = HaselActuator()
    p = act.params
    assert act.inertia_kg == pytest.approx(p.n_pouches * p.load_kg)
    lam = act.linearised_eigenvalues(0.0)          # uncharged: the mechanics alone
    M = act.inertia_kg
    disc = complex(p.c_N_s_per_m ** 2 - 4.0 * p.k_N_per_m * M)
    want = sorted([(-p.c_N_s_per_m + s * disc ** 0.5) / (2.0 * M) for s in (1, -1)],
                  key=lambda z: z.imag)
    mech = sorted([z for z in lam if abs(z.imag) > 1.0], key=lambda z: z.imag)
    assert len(mech) >= 2
    assert mech[0] == pytest.approx(want[0], rel=1e-3)
    assert mech[-1] == pytest.approx(want[1], rel=1e-3)
    f_n = math.sqrt(p.k_N_per_m / M) / (2.0 * math.pi)
    assert 8.0 < f_n < 9.5      # sqrt(k_whole / m) / 2 pi, near the real muscle's resonance


@pytest.mark.parametrize('change,field', [
    ({'friction_forces_N': [0.1]}, 'friction_forces_N'),
    ({'friction_forces_N': [-0.1], 'friction_stiffnesses_N_per_m': [10.0]}, 'friction_forces_N'),
    ({'retention_half_widths_V': [500.0], 'retention_weights': [1.5]}, 'retention_weights'),
    ({'creep_fractions': [0.6, 0.6], 'creep_time_constants_s': [1.0, 2.0]}, 'creep_fractions'),
    ({'creep_fractions': [0.1], 'creep_time_constants_s': [0.0]}, 'creep_time_constants_s'),
    ({'drift_gain': 0.0}, 'drift_gain'),
    ({'amplifier_slew_V_per_s': -1.0}, 'amplifier_slew_V_per_s'),
    ({'amplifier_current_limit_A': float('nan')}, 'amplifier_current_limit_A'),
    ({'command_delay_samples': 1.5}, 'command_delay_samples'),
    ({'command_delay_samples': 10 ** 12}, 'command_delay_samples'),
    ({'drift_offset_m': 10 ** 400}, 'drift_offset_m'),
    ({'creep_fractions': [10 ** 400], 'creep_time_constants_s': [1.0]}, 'creep_fractions'),
    ({'retention_weights': 'a', 'retention_half_widths_V': 'b'}, 'retention'),
    ({'drift_offset_m': 'up'}, 'drift_offset_m'),
    ({'stiction': 1.0}, 'stiction'),
])
def test_a_bad_rig_is_refused_in_one_line_naming_the_field(change, field):
    with pytest.raises(ValueError) as exc:
        MuscleRig.from_dict(change)
    assert field in str(exc.value) and '\n' not in str(exc.value)
    with pytest.raises(ValueError) as exc:
        muscle_condition_from_dict({'k_N_per_m': 5000.0, 'rig': change})
    assert field in str(exc.value)


def test_the_bench_refuses_a_bad_condition_file_naming_it(tmp_path, capsys):
    bad = tmp_path / 'forced.yaml'
    bad.write_text('k_N_per_m: 5000.0\nrig: {creep_fractions: [0.1]}\n')
    assert modeling.main(['--quick', '--forced-params', str(bad), '--out', str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert 'forced.yaml' in err and 'creep' in err
    assert not (tmp_path / 'modeling.json').exists()


def test_a_rig_is_plain_data_and_a_bare_rig_key_is_the_ideal_rig():
    rig = MuscleRig(command_delay_samples=np.int64(2), drift_gain=np.float32(1.5),
                    creep_fractions=[np.float64(0.1)], creep_time_constants_s=(2,))
    text = yaml.safe_dump(rig.to_dict())
    assert MuscleRig.from_dict(yaml.safe_load(text)) == rig
    assert muscle_condition_from_dict(yaml.safe_load('k_N_per_m: 5000.0\nrig:\n'))[1] \
        == MuscleRig()


def test_a_gain_that_drifts_down_stops_at_zero(forced):
    params, rig = forced
    m = SingleMuscle(params, rig=replace(rig, drift_gain=1.0, drift_gain_per_s=-1.0,
                                         sensor_noise_m=0.0))
    y = [m.step(5000.0) for _ in range(3000)]
    assert min(y) >= 0.0 and y[-1] == 0.0


def test_the_rig_keywords_and_the_rig_do_not_mix():
    with pytest.raises(ValueError, match='in rig'):
        SingleMuscle(rig=MuscleRig(), sensor_noise_m=0.0)
    assert SingleMuscle(rig=MuscleRig(sensor_noise_m=0.0)).sensor_noise_m == 0.0


def test_joint_sim_builds_the_forced_condition_and_refuses_a_bad_rig_in_one_line(tmp_path):
    """hasel_params_file may carry a rig: mapping; a bad one is refused naming file and key."""
    from hasel_ssm_ros.nodes import joint_sim
    plant, v_max = joint_sim._make_plant('single', 1e-3, 0, hasel_params_file=FORCED)
    assert isinstance(plant, SingleMuscle) and v_max == 8000.0
    assert plant.rig == modeling.load_muscle_condition(FORCED)[1]
    bad = tmp_path / 'bad.yaml'
    bad.write_text('k_N_per_m: 5000.0\nrig: {retention_weights: [0.5]}\n')
    with pytest.raises(ValueError) as exc:
        joint_sim._make_plant('single', 1e-3, 0, hasel_params_file=str(bad))
    text = str(exc.value)
    assert 'hasel_params_file' in text and 'bad.yaml' in text and 'retention' in text
    assert '\n' not in text
