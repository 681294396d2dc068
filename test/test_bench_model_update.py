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

"""Smoke test of bench_model_update: its window analysis, and a quick run on a real graph."""

import json

from hasel_ssm_ros.bench import model_update


def test_window_analysis_counts_the_longest_unanswered_run_and_the_lateness():
    ms = 1_000_000
    js = [(k * ms + 100, k * ms) for k in range(100)]                  # (arrival, stamp)
    ff = [(k * ms + 300, k * ms, 0.0) for k in range(100) if not 40 <= k < 47]
    ff[10] = (10 * ms + 5 * ms, 10 * ms, 0.0)                          # 5 ms late
    missed, late = model_update._runs(js, ff, 0, 100 * ms)
    assert missed == 7 and abs(late - (5 * ms - 100) * 1e-6) < 1e-9
    assert model_update._runs(js, ff, 50 * ms, 60 * ms) == (0, 200 * 1e-6)
    assert model_update._runs(js, ff, 200 * ms, 300 * ms) == (None, None)


def test_quick_run_refuses_the_hostile_models_accepts_the_valid_and_writes_its_files(
        tmp_path, capfd, living_children):
    out = tmp_path / 'out'
    assert model_update.main(['--quick', '--out', str(out)]) == 0
    printed = capfd.readouterr().out
    assert 'missed' in printed and 'baseline (no request)' in printed
    rows = json.loads((out / 'model_update.json').read_text())
    by_case = {r['case']: r for r in rows}
    for name in ('10 MB string', 'deep nesting', '400-digit u_min', 'n_grid 10**13',
                 'order 300k'):
        assert by_case[name]['accepted'] is False, by_case[name]
    for name in ('largest valid', 'small valid'):
        r = by_case[name]
        assert r['accepted'] is True and r['in_force_ms'] is not None, r
        assert r['build_ms'] is not None
    for r in rows:
        assert r['missed_max'] is not None and r['missed_max'] >= 0
        assert r['n'] == (2 * 7 if r['case'].startswith('baseline') else 2)
        assert r['load'] == 'quiet' and r['busy_loops'] == 0
    assert by_case['10 MB string']['deser_ms'] > by_case['deep nesting']['deser_ms']
    assert (out / 'model_update.png').stat().st_size > 10_000
    assert not living_children()
