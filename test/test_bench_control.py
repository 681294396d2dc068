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

"""Tests of the three-controller benchmark (quick mode) and its building blocks."""

import json
import math

from hasel_ssm_ros.bench import control
from hasel_ssm_ros.plant.joint import JointParams
import numpy as np


def test_forced_recording_goes_through_the_scheduler_and_safety_stage():
    u, theta = control.record_forced(JointParams(), 12.0, seed=4)
    assert u.shape == theta.shape == (12001,)
    assert np.max(np.abs(u)) <= control.LIMITS.V_max_V
    du = np.abs(np.diff(u))
    assert np.all((du <= control.LIMITS.dV_max_V + 1e-9) | (u[1:] == 0.0))   # slew or drop
    assert np.max(u) > 3000.0 and np.min(u) < -3000.0      # both sides are excited
    assert np.corrcoef(u, theta)[0, 1] > 0.9               # the angle follows the input


def test_calibration_reference_covers_both_sides_and_starts_at_rest():
    th = control.make_calibration_reference(20.0, seed=1)
    assert th[0] == 0.0 and th.size == 20001
    assert np.max(th) > 0.25 * control.REFERENCE_AMPLITUDE_RAD
    assert np.min(th) < -0.25 * control.REFERENCE_AMPLITUDE_RAD
    assert np.max(np.abs(th)) <= control.REFERENCE_AMPLITUDE_RAD + 1e-12


def test_quick_run_writes_rows_summary_and_figure(tmp_path, capsys):
    assert control.main(['--quick', '--out', str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert 'RMS |e| deg' in out and 'paper' in out
    rows = json.loads((tmp_path / 'control.json').read_text())
    keys = {'controller', 'seed', 'variant', 'rms_deg', 'max_deg', 'effort_mean', 'effort_rms'}
    assert rows and all(keys <= set(r) for r in rows)
    assert sorted({r['controller'] for r in rows}) == ['fb', 'ff', 'ff+fb']
    for r in rows:
        assert 0.0 < r['rms_deg'] <= r['max_deg'] < 90.0
        assert 0.0 < r['effort_mean'] <= r['effort_rms'] <= 8.0 * math.sqrt(2.0)  # kV
    summary = json.loads((tmp_path / 'control_summary.json').read_text())
    v0 = summary['variants']['0']
    assert set(v0['nmte_models']) == {'poly7', 'rbf', 'mlp', 'rbf_net'}
    assert all(0.0 < x < 0.3 for x in v0['nmte_models'].values())
    tuning = summary['tuning']
    assert tuning['tuned_on_variant'] == 0 and tuning['check_variants']
    for mode in ('fb', 'ff+fb'):
        assert tuning[mode]['kp_V_per_rad'] > 0.0 and tuning[mode]['robust']
        assert f'gains {mode:<5}: kp' in out
    assert sorted({r['variant'] for r in rows}) == [0, 1]   # tuned on 0, tested on 0 and 1
    # the feedforward path helps the PI: the combined controller beats feedforward alone
    by_run = {}
    for r in rows:
        by_run.setdefault((r['seed'], r['variant']), {})[r['controller']] = r['rms_deg']
    assert all(v['ff+fb'] < v['ff'] for v in by_run.values())
    # the criterion is computed from the rows, and printed as PASS or FAIL
    c = summary['criterion']
    wins = sum(v['ff+fb'] <= min(v['ff'], v['fb']) for v in by_run.values())
    assert c['win_fraction'] == wins / len(by_run)
    assert ('criterion B' in out) and (('PASS' if c['passed'] else 'FAIL') in out)
    sweep = json.loads((tmp_path / 'control_gain_scale.json').read_text())
    assert [r['scale'] for r in sweep] == [0.05, 0.2, 1.0]
    assert all(r['ff'] == sweep[0]['ff'] for r in sweep)      # ff has no gains
    assert sweep[0]['fb'] > sweep[-1]['fb']                   # feedback needs its gains
    assert (tmp_path / 'control.png').stat().st_size > 10_000
    assert (tmp_path / 'control_gain_scale.png').stat().st_size > 10_000


def test_plant_presets_switch_the_damping_and_the_rig_effects():
    nominal = control.plant_params()
    assert nominal == JointParams()
    light = control.plant_params('lightly_damped')
    assert math.isclose(light.damping_ratio, 0.1)
    assert nominal.damping_ratio > 0.5
    bare = control.plant_params(rig_effects=False)
    assert bare.amplifier_current_limit_A == bare.amplifier_bleed_resistance_ohm == 0.0
    assert bare.voltage_play_V == 0.0


def test_oscillation_measure_sees_ringing_and_not_slow_error():
    t = np.arange(0.0, 10.0, control.T_S_S)
    slow = 5.0 * np.sin(2 * np.pi * 0.2 * t)                 # tracking lag, deg
    ring = 0.5 * np.sin(2 * np.pi * 12.0 * t)                # a 12 Hz limit cycle, deg
    assert control.oscillation_deg(slow) < 0.05
    assert control.oscillation_deg(slow + ring) > 0.3
