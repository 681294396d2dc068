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
from hasel_ssm_ros.plant.hasel import HaselParams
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
    assert 'NMTE_SM' in out and 'hasel' in out
    rows = json.loads((tmp_path / 'modeling.json').read_text())
    assert [(r['case'], r['rho_target']) for r in rows] == [
        ('sdof', 0.1), ('sdof', 0.5), ('sdof', 1.2), ('hasel', 0.13)]
    for r in rows:
        assert {'case', 'rho_target', 'rho_measured', 'nmte_sm', 'nmte_assm'} <= set(r)
        assert 0.0 < r['nmte_sm'] < 1.0 and 0.0 < r['nmte_assm'] < 1.0  # fractions
        assert abs(r['rho_forcing'] - r['rho_target']) < 0.05 * r['rho_target']
    sdof = {r['rho_target']: r for r in rows if r['case'] == 'sdof'}
    assert sdof[0.1]['nmte_sm'] < 0.05                       # SM accurate when slow
    assert sdof[0.5]['nmte_assm'] < sdof[0.5]['nmte_sm']     # aSSM better when faster
    assert sdof[1.2]['nmte_sm'] > sdof[0.1]['nmte_sm']       # both degrade when fast
    assert sdof[1.2]['nmte_assm'] > sdof[0.1]['nmte_assm']
    assert (tmp_path / 'modeling.png').stat().st_size > 10_000


def test_inverse_timing_bench_writes_its_rows(tmp_path, capsys):
    from hasel_ssm_ros.bench import inverse
    assert inverse.main(['--quick', '--out', str(tmp_path)]) == 0
    rows = json.loads((tmp_path / 'inverse.json').read_text())
    assert [r['path'] for r in rows] == ['scalar', 'vector', 'vector']
    assert all(r['median_us'] > 0 for r in rows)
    assert (tmp_path / 'inverse.png').exists()
    assert 'median us/sample' in capsys.readouterr().out
