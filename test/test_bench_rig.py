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

"""bench_rig: one muscle on a bench, text file -> import -> train -> the three controllers."""

import json

from hasel_ssm_ros.bench import rig
from hasel_ssm_ros.io.plant_files import load_muscle_condition
from hasel_ssm_ros.io.text import read_table
import numpy as np

DOMAIN = 93


def test_the_recorded_text_file_is_what_a_bench_daq_writes(tmp_path):
    params = rig.load_params()
    u, s = rig.record_forced(params, 20.0, seed=3)
    assert u.size == s.size == 2001                       # 100 Hz
    assert 0.0 <= u.min() and u.max() <= params.V_max_V
    path = tmp_path / 'forced.txt'
    rig.write_text(str(path), u, s)
    table = read_table(path, rate_hz=rig.DAQ_RATE_HZ, output_unit='mm')
    np.testing.assert_allclose(table.u_V, u, atol=1e-3)
    np.testing.assert_allclose(table.y, s, atol=1e-9)      # mm with 6 decimals


def test_the_offline_bench_trains_through_the_cli_and_ff_plus_fb_tracks_best(tmp_path):
    out = tmp_path / 'rig'
    assert rig.main(['--quick', '--offline-only', '--out', str(out),
                     '--domain-id', str(DOMAIN)]) == 0
    data = json.loads((out / 'rig.json').read_text())
    assert (out / 'rig.png').stat().st_size > 10_000
    summary, rows = data['summary'], {r['controller']: r for r in data['rows']}
    # the model's range is the data's (0..8 kV), its inverse never below V_min = 0 V
    lo, hi = summary['u_range_V']
    assert 0.0 <= lo < 50.0 and 7000.0 < hi <= 8000.0
    assert summary['inverse_of_lowest_stroke_V'] >= 0.0
    assert summary['model']['output_unit'] == 'm'
    assert summary['order_choice'].startswith('auto, cross-validated NMTE by order 1: ')
    assert 1 <= summary['order'] <= 7 and summary['nmte_holdout'] < 0.08
    rms = {m: r['offline']['rms_mm'] for m, r in rows.items()}
    assert not any(r['offline']['tripped'] for r in rows.values())
    assert rms['ff+fb'] < rms['ff'] and rms['fb'] < rms['ff'], rms
    assert rms['ff+fb'] < 0.05 and rms['ff'] < 0.5, rms   # mm, on a 1..5 mm reference
    # at a tenth of the tuned gains (where a rig runs) the feedforward carries the loop
    sweep = {e['scale']: e for e in summary['gain_sweep']}
    assert sweep[0.1]['ff+fb'] < sweep[0.1]['fb'] < rms['ff'], sweep
    assert sweep[0.01]['ff+fb'] < sweep[0.01]['fb'], sweep


def test_the_verdict_compares_ff_plus_fb_with_the_better_of_ff_and_fb():
    verdicts = rig.forced_verdicts({'fb': 0.10, 'slow_manifold': {'ff': 0.50, 'ff+fb': 0.12},
                                    'hysteresis': {'ff': 0.08, 'ff+fb': 0.06}})
    assert not verdicts['slow_manifold']['holds']        # fb alone (0.10) is better
    assert verdicts['slow_manifold']['min_ff_fb_mm'] == 0.10
    assert abs(verdicts['slow_manifold']['margin'] - (1.0 - 0.12 / 0.10)) < 1e-12
    assert verdicts['hysteresis']['holds'] and verdicts['hysteresis']['min_ff_fb_mm'] == 0.08
    assert 'fb' not in verdicts


def test_the_check_plants_are_the_forced_muscle_with_its_stroke_gain_drifted():
    params, forced_rig = load_muscle_condition(rig.FORCED_PARAMS_FILE)
    plants = rig.check_plants(params, forced_rig)
    assert plants[0] == (params, forced_rig)
    assert [p[1].drift_gain for p in plants[1:]] == [forced_rig.drift_gain * g
                                                     for g in rig.CHECK_DRIFT_GAINS]
    assert all(p[0] == params and p[1].retention_weights == forced_rig.retention_weights
               for p in plants)
    # the drifted plant's stroke is the nominal one's times the gain, at the same voltage
    strokes = []
    for p, r in plants:
        plant = rig.make_plant(p, 5, r)
        for _ in range(2000):
            plant.step(4000.0)
        strokes.append(plant.stroke_m)
    assert strokes[0] > 2e-3
    for s, g in zip(strokes[1:], rig.CHECK_DRIFT_GAINS):
        assert abs(s - g * strokes[0]) < 1e-9 + 1e-6 * strokes[0], (s, g, strokes[0])


def test_the_forced_condition_trains_each_type_through_the_cli_and_tunes_robustly(tmp_path):
    # issue 25 items 6-7: the muscle as the real recordings show it (resonance, film
    # hysteresis, creep); the trainer fits each type from the recording protocol's text file
    summary, rows, _ = rig.run_forced(str(tmp_path), quick=True, domain_id=DOMAIN, graph=False,
                                      model_types=('slow_manifold', 'hysteresis_dynamic'),
                                      record_s=90.0, run_s=8.0, cal_s=8.0)
    trained = summary['trained']
    for name, t in trained.items():
        assert f'model_type={name}' in t['train_line'], t['train_line']
    # the memory the static map cannot have: the hysteresis model predicts far better
    assert trained['hysteresis_dynamic']['nmte_holdout'] < \
        0.5 * trained['slow_manifold']['nmte_holdout'], trained
    assert not any(r['offline']['tripped'] for r in rows)
    assert all(t['robust'] for t in summary['tuning'].values()), summary['tuning']
    means = summary['means_mm']
    # its inverse follows the film's memory: the feedforward alone errs far less
    assert means['hysteresis_dynamic']['ff'] < 0.5 * means['slow_manifold']['ff'], means
    for name in ('slow_manifold', 'hysteresis_dynamic'):
        assert means[name]['ff+fb'] < means[name]['ff'], means   # the feedback helps each
        v = summary['verdicts'][name]
        assert v['min_ff_fb_mm'] == min(means[name]['ff'], means['fb'])
    assert summary['best_ff+fb'] in trained


def test_record_only_writes_the_condition_asked_for(tmp_path):
    assert rig.main(['--record-only', '--quick', '--condition', 'forced',
                     '--out', str(tmp_path / 'f')]) == 0
    assert rig.main(['--record-only', '--quick', '--out', str(tmp_path / 's')]) == 0
    forced = read_table(tmp_path / 'f' / 'forced.txt', rate_hz=rig.DAQ_RATE_HZ, output_unit='mm')
    step = read_table(tmp_path / 's' / 'forced.txt', rate_hz=rig.DAQ_RATE_HZ, output_unit='mm')
    # the forced file is the recording protocol on the forced muscle; the step file is not
    params, forced_rig = load_muscle_condition(rig.FORCED_PARAMS_FILE)
    u, _ = rig.record_forced(params, 120.0, rig.RECORD_SEED, forced_rig, protocol=True)
    np.testing.assert_allclose(forced.u_V, u, atol=1e-3)
    assert not np.allclose(step.u_V[:forced.u_V.size], forced.u_V[:step.u_V.size], atol=1.0)
