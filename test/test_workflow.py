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

"""The main job, shortened: record -> train -> control through the node graph, from bags."""

import json

from hasel_ssm_ros.bench import workflow


def test_workflow_runs_end_to_end_and_agrees_with_the_offline_pipeline(tmp_path, capsys):
    rows, summary, traces = workflow.run(str(tmp_path), quick=True, domain_id=82,
                                         record_s=16.0, run_s=8.0)
    assert [r['controller'] for r in rows] == ['ff', 'fb', 'ff+fb']
    assert (tmp_path / 'forced' / 'metadata.yaml').exists()
    assert (tmp_path / 'feedforward.yaml').exists()
    for r in rows:
        assert (tmp_path / f'run_{r["controller"]}' / 'metadata.yaml').exists()
        assert r['samples'] > 7500                       # ~8 s at 1 kHz came through
        g, o = r['graph'], r['offline']
        if r['controller'] == 'fb':
            # pi_feedback learns the applied command (its side, hold and previous voltage,
            # which the anti-windup needs) from muscle_command, one or two samples after the
            # one-process pipeline does; the feedback-only loop, with the highest gains,
            # feels it. The offline loop at lag 0 (= lag 1) and at lag 2 brackets the graph:
            # on this quick run graph 3.15 deg, offline 3.88 at lag 0 and 2.50 at lag 2
            late = r['offline_lag2']['rms_deg']
            lo, hi = sorted((o['rms_deg'], late))
            assert lo - 0.2 < g['rms_deg'] < 2.5 * hi + 0.5, (g['rms_deg'], o['rms_deg'], late)
        else:                 # one sample's delay costs the other two almost nothing
            assert abs(g['rms_deg'] - o['rms_deg']) < 0.1 * o['rms_deg'] + 0.1
        assert abs(g['effort_mean'] - o['effort_mean']) < 0.2 * o['effort_mean']
    assert 0.0 < summary['nmte_holdout'] < 0.3
    # every bag on the sim clock: it lasts the simulated time it recorded (issue 24, finding
    # 10: on f1df29d the forced bag's messages before the first /clock had wall-clock times)
    durations = summary['bag_duration_s']
    assert abs(durations['forced'] - 16.0) < 0.1, durations
    for r in rows:
        assert abs(durations[f'run_{r["controller"]}'] - 8.0) < 0.1, durations
    workflow.print_table(rows, summary)
    assert 'graph RMS deg' in capsys.readouterr().out
    json.dumps(summary)                                  # plain types only
