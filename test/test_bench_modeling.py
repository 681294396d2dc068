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

import json
import os

from hasel_ssm_ros.bench import modeling
from hasel_ssm_ros.plant.hasel import HaselActuator, HaselParams
import numpy as np
import yaml

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config',
                      'hasel_actuator.yaml')


def test_shipped_hasel_yaml_holds_the_package_defaults():
    assert modeling.load_hasel_params(CONFIG) == HaselParams()
    with open(CONFIG) as f:
        # every field, the fill given as fill_ratio (derived, not a free alpha0_rad)
        assert set(yaml.safe_load(f)) == (set(HaselParams.__dataclass_fields__)
                                          - {'alpha0_rad'}) | {'fill_ratio'}


def test_bad_params_file_is_refused_with_its_name(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('k_N_per_m: -3.0\n')
    assert modeling.main(['--quick', '--hasel-params', str(bad), '--out', str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert 'bad.yaml' in err and 'k_N_per_m' in err
    unknown = tmp_path / 'unknown.yaml'
    unknown.write_text('stiffness: 3.0\n')
    assert modeling.main(['--hasel-params', str(unknown), '--out', str(tmp_path)]) == 2
    assert 'stiffness' in capsys.readouterr().err
    assert not (tmp_path / 'modeling.json').exists()


def test_quick_run_writes_the_table_json_and_png_with_the_paper_pattern(tmp_path, capsys):
    assert modeling.main(['--quick', '--out', str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert 'NMTE SM' in out and 'aSSM LO' in out and 'aSSM lag' in out and 'rho kept' in out
    data = json.loads((tmp_path / 'modeling.json').read_text())
    rows = data['rows']
    assert [(r['case'], r['rho_target']) for r in rows] == [
        ('sdof', 0.1), ('sdof', 0.5), ('sdof', 1.2), ('hasel', 0.13)]
    for r in rows:
        assert r['heldout_seeds'] == [3, 4, 5] and not set(r['train_seeds']) & {3, 4, 5}
        assert len(r['nmte_sm']) == len(r['nmte_assm_lo']) == len(r['nmte_assm_lag']) == 3
        for key in ('nmte_sm', 'nmte_assm_lo', 'nmte_assm_lag'):
            assert all(0.0 < x < 1.0 for x in r[key])  # fractions
        assert abs(r['rho_forcing_mean'] - r['rho_target']) < 0.05 * r['rho_target']
        # the stroke sits on an offset: the mean-kept reading is far slower
        assert r['rho_forcing_mean_kept_mean'] < 0.5 * r['rho_forcing_mean']
        assert r['signal'] in out and r['signal'].endswith('PCHIP')
    sdof = {r['rho_target']: r for r in rows if r['case'] == 'sdof'}
    assert sdof[0.1]['nmte_sm_mean'] < 0.05                              # SM accurate when slow
    assert sdof[0.5]['nmte_assm_lag_mean'] < sdof[0.5]['nmte_sm_mean']   # lag-corrected better
    assert sdof[1.2]['nmte_sm_mean'] > sdof[0.1]['nmte_sm_mean']         # both degrade when fast
    assert sdof[1.2]['nmte_assm_lag_mean'] > sdof[0.1]['nmte_assm_lag_mean']
    assert sdof[0.1]['linear_static_error'] < 0.015  # a linear SM suffices on the range
    # one computed PASS/FAIL line per criterion, as in the JSON
    for c in data['criteria']:
        assert f"{'PASS' if c['passed'] else 'FAIL'}  {c['name']}" in out
    n_ok = sum(c['passed'] for c in data['criteria'])
    assert f"issue 12 A: {n_ok} of {len(data['criteria'])} criteria pass" in out
    assert (tmp_path / 'modeling.png').stat().st_size > 10_000
    # then the real muscle's figures beside its forced condition's, as in the JSON
    assert 'the real muscle beside its forced condition' in out
    real = data['real_muscle']
    assert real['params_file'].endswith('peano_hasel_14_forced.yaml')
    assert {r['figure'].split(' [')[0] for r in real['rows']} >= {
        'hold curve 0.5-8 kV', 'chirp resonance', 'hysteresis 1-7 kV at 0 Hz'}
    for r in real['rows']:
        assert r['figure'] in out and isinstance(r['ok'], bool)


def test_hasel_decays_last_long_enough_to_reach_their_fixed_points():
    plant = HaselActuator()
    setup = modeling.hasel_setup(plant, quick=True)
    slowest = min(modeling.slow_decay_rate_per_s(plant.linearised_eigenvalues(u))
                  for u in np.linspace(setup.u_min, setup.u_max, 9))
    assert setup.decay_s * slowest > 6.0  # e^-6: the tail is within 0.3 % of the jump
    tail = [d.s[-1] for d in modeling._decays(plant, setup) if d.u_level == setup.u_max]
    assert np.allclose(tail, plant.static_stroke_m(setup.u_max), rtol=5e-3)


def _row(case, rho, sm, lo, lag):
    row = {'case': case, 'rho_target': rho}
    for key, vals in (('nmte_sm', sm), ('nmte_assm_lo', lo), ('nmte_assm_lag', lag)):
        row[key] = vals
        row[key + '_mean'] = sum(vals) / len(vals)
    return row


def test_criteria_are_computed_from_the_rows():
    rows = [_row('sdof', 0.1, [0.03, 0.04, 0.045], [0.03] * 3, [0.01] * 3),
            _row('sdof', 0.5, [0.10, 0.11, 0.12], [0.10, 0.11, 0.12], [0.02, 0.02, 0.03]),
            _row('sdof', 1.2, [0.15, 0.16, 0.17], [0.10, 0.12, 0.11], [0.04, 0.05, 0.05]),
            _row('hasel', 0.13, [0.020, 0.025, 0.028], [0.021, 0.031, 0.029], [0.004] * 3)]
    checks = {name: ok for name, ok, _ in modeling.criteria(rows)}
    assert len(checks) == 8

    def check(prefix):
        (ok,) = [v for k, v in checks.items() if k.startswith(prefix)]
        return ok

    assert check('hasel rho 0.13: SM NMTE') is False          # 2.8 % on one seed > 2.7 %
    assert check("hasel rho 0.13: paper's") is False         # 0.6 points on one seed
    assert check('sdof rho 0.1') is True
    assert check('sdof rho 0.5: lag') is True
    assert check("sdof rho 0.5: paper's") is False
    assert check('sdof: SM clearly') is True
    assert check("sdof: paper's leading-order aSSM clearly") is False  # one seed not worse
    assert check('sdof: lag-corrected aSSM (ours) clearly') is True


def test_inverse_timing_bench_writes_its_rows(tmp_path, capsys):
    from hasel_ssm_ros.bench import inverse
    assert inverse.main(['--quick', '--out', str(tmp_path)]) == 0
    rows = json.loads((tmp_path / 'inverse.json').read_text())
    assert [r['path'] for r in rows] == ['scalar', 'vector', 'vector']
    assert all(r['median_us'] > 0 for r in rows)
    assert (tmp_path / 'inverse.png').exists()
    assert 'median us/sample' in capsys.readouterr().out
