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
