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

"""The trainer's hysteresis model types on the real muscle's forced condition (issue 25)."""

import json

from hasel_ssm_ros import training
from hasel_ssm_ros.bench import recording as rec
from hasel_ssm_ros.io import params
from hasel_ssm_ros.model.excitation import random_excitation
from hasel_ssm_ros.model.hysteresis import HysteresisModel
from hasel_ssm_ros.model.metrics import nmte
from hasel_ssm_ros.model.slow_manifold import ModelError, SlowManifold
import numpy as np
import pytest

T_S = rec.T_S_S
"""The real recordings' 100 Hz."""
SINGLE = rec.LAYOUT
_muscle_run = rec.muscle_run
_bag = rec.write_bag
_test_family = rec.unseen_family


@pytest.fixture(scope='module')
def forced(tmp_path_factory):
    """Record 160 s of a random 0-8 kV forcing of the forced condition; simulate the family."""
    _, u = random_excitation(160.0, T_S, 0.0, 8000.0, 0.15, seed=1, u_start=0.0)
    s = _muscle_run(u)
    u_te = _test_family()
    return _bag(tmp_path_factory.mktemp('forced') / 'bag', u, s), u_te, _muscle_run(u_te)


def _score(model, u, s):
    if isinstance(model, SlowManifold):
        return nmte(s, model.predict(u))
    if isinstance(model, HysteresisModel):
        return nmte(s, model.simulate(u, T_S))
    return nmte(s, model.simulate(u, T_S))


def test_on_an_unseen_excitation_family_hysteresis_dynamic_beats_the_static_sm(forced):
    """Issue 25's criterion: <= 0.6 x the static SM's NMTE; rate_aware <= the static SM's."""
    bag, u_te, s_te = forced
    kw = SINGLE
    static = training.train(bag, **kw)
    dyn = training.train(bag, model_type='hysteresis_dynamic', **kw)
    lag = training.train(bag, model_type='rate_aware', **kw)
    assert dyn.model_type == 'hysteresis_dynamic' and dyn.note == ''
    assert isinstance(dyn.model, HysteresisModel) and dyn.model.dynamic
    e_sm, e_dyn = _score(static.model, u_te, s_te), _score(dyn.model, u_te, s_te)
    e_lag = _score(lag.model, u_te, s_te)
    assert e_dyn <= 0.6 * e_sm, (e_dyn, e_sm)
    assert e_lag <= e_sm, (e_lag, e_sm)
    # and on the bag's own held-out end
    assert dyn.nmte_holdout <= 0.6 * dyn.nmte_by_model['slow_manifold']


def test_auto_keeps_the_best_held_out_type_and_says_which(forced):
    bag, _, _ = forced
    res = training.train(bag, model_type='auto', **SINGLE)
    assert set(res.nmte_by_model) == set(training.FITTED_TYPES)
    assert res.model_type == min(res.nmte_by_model, key=res.nmte_by_model.get)
    assert res.requested_model_type == 'auto'
    assert res.note.startswith(f'model_type auto: {res.model_type}') and '\n' not in res.note


def test_a_hysteresis_model_round_trips_its_params_file(forced, tmp_path):
    bag, _, _ = forced
    res = training.train(bag, model_type='hysteresis', **SINGLE)
    assert res.model_type == 'hysteresis' and not res.model.dynamic
    out = tmp_path / 'ff.yaml'
    params.write_params_yaml(out, 'feedforward', res.model)
    assert params.read_params_yaml(out, 'feedforward').to_dict() == res.model.to_dict()


def test_a_hysteresis_fit_on_a_plant_without_hysteresis_keeps_the_static_sm(tmp_path):
    """No memory in the plant: the operator cannot beat the SM held out, so the SM stays."""
    _, u = random_excitation(120.0, T_S, 0.0, 8000.0, 2.0, seed=4, u_start=0.0)
    s = 5.3e-3 * np.tanh(np.clip(u - 1000.0, 0.0, None) / 1500.0)
    s = s + 5e-6 * np.random.default_rng(4).standard_normal(u.size)
    res = training.train(_bag(tmp_path / 'bag', u, s), model_type='hysteresis', **SINGLE)
    assert res.model_type == 'slow_manifold' and isinstance(res.model, SlowManifold)
    assert 'kept the static SM' in res.note and '\n' not in res.note


def test_model_report_writes_its_json_as_specified_and_its_figure(forced, tmp_path, capsys):
    from hasel_ssm_ros.bench import model_report
    bag, u_te, s_te = forced
    test_bag = _bag(tmp_path / 'test_bag', u_te, s_te)
    out = tmp_path / 'report'
    argv = [str(bag), '--test-bag', str(test_bag), '--out', str(out), '--muscles', 'single',
            '--joint-name', 'hasel', '--voltage-min-v', '0']
    assert model_report.main(argv) == 0
    rows = json.loads((out / 'model_report.json').read_text())
    assert list(rows) == list(training.FITTED_TYPES)
    for row in rows.values():
        assert set(row) == {'nmte_holdout', 'nmte_test', 'order'}
        assert 0.0 < row['nmte_holdout'] < 1.0 and 0.0 < row['nmte_test'] < 1.0
        assert isinstance(row['order'], int) and row['order'] >= 1
    # the unseen family: the hysteresis-dynamic model within 0.6 x the static SM's NMTE
    assert rows['hysteresis_dynamic']['nmte_test'] <= 0.6 * rows['slow_manifold']['nmte_test']
    assert (out / 'model_report.png').stat().st_size > 10_000
    printed = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in printed[1:5]] == list(training.FITTED_TYPES)
    assert printed[5].startswith('model_type auto keeps: ')


def test_model_report_runs_on_an_imported_text_table(forced, tmp_path, capsys):
    """A lab's text file (time, kV, mm) -> import_data -> model_report, nmte_test null."""
    from hasel_ssm_ros.bench import model_report
    from hasel_ssm_ros.io import import_data
    u = random_excitation(80.0, T_S, 0.0, 8000.0, 0.3, seed=8, u_start=0.0)[1]
    s = _muscle_run(u)
    table = tmp_path / 'lab.csv'
    table.write_text('t_s,voltage_kV,stroke_mm\n' + ''.join(
        f'{k * T_S:.2f},{1e-3 * v:.5f},{1e3 * x:.5f}\n' for k, (v, x) in enumerate(zip(u, s))))
    bag = tmp_path / 'lab_bag'
    assert import_data.main([str(table), '--out', str(bag), '--input-column', 'voltage_kV',
                             '--output-column', 'stroke_mm', '--time-column', 't_s',
                             '--input-unit', 'kV', '--output-unit', 'mm',
                             '--joint-name', 'hasel']) == 0
    out = tmp_path / 'report'
    assert model_report.main([str(bag), '--out', str(out), '--muscles', 'single',
                              '--joint-name', 'hasel', '--voltage-min-v', '0']) == 0
    rows = json.loads((out / 'model_report.json').read_text())
    assert all(row['nmte_test'] is None for row in rows.values())
    assert rows['hysteresis_dynamic']['nmte_holdout'] < rows['slow_manifold']['nmte_holdout']


def test_model_report_refuses_a_bad_bag_in_one_line(tmp_path, capsys):
    from hasel_ssm_ros.bench import model_report
    assert model_report.main([str(tmp_path / 'missing'), '--out', str(tmp_path / 'o')]) == 1
    err = capsys.readouterr().err
    assert err.startswith('model_report: ') and err.count('\n') == 1
    assert not (tmp_path / 'o').exists()


def test_the_dynamic_fits_do_not_bend_the_static_map_on_the_settled_holds(forced):
    """Issue 25 item 3: the lag's fit must not move the static map (5 s holds, rising)."""
    bag, _, _ = forced
    levels = np.arange(500.0, 8001.0, 500.0)
    n = int(5.0 / T_S)
    u_holds = np.repeat(levels, n)
    settled = _muscle_run(u_holds)[n - 1::n]
    static = training.train(bag, **SINGLE).model
    lag = training.train(bag, model_type='rate_aware', **SINGLE)
    dyn = training.train(bag, model_type='hysteresis_dynamic', **SINGLE).model
    assert lag.model_type == 'rate_aware'
    e_sm = np.max(np.abs(static.predict(levels) - settled))
    e_lag = np.max(np.abs(lag.model.predict(levels) - settled))
    e_dyn = np.max(np.abs(dyn.simulate(u_holds, T_S)[n - 1::n] - settled))
    assert e_lag <= e_sm, (e_lag, e_sm)
    # the hysteresis model, run through the holds from rest, stays within 0.6 mm of each
    assert e_dyn < 0.6e-3 and e_dyn < 0.5 * e_sm, (e_dyn, e_sm)


def test_auto_goes_on_without_a_type_that_cannot_be_fitted(forced, monkeypatch):
    bag, _, _ = forced
    real = HysteresisModel.fit

    def fail_dynamic(*args, **kwargs):
        if kwargs.get('dynamic'):
            raise ModelError('no dynamics in this recording')
        return real(*args, **kwargs)

    monkeypatch.setattr(HysteresisModel, 'fit', staticmethod(fail_dynamic))
    res = training.train(bag, model_type='auto', **SINGLE)
    assert 'hysteresis_dynamic' not in res.nmte_by_model
    assert 'hysteresis_dynamic not fitted: no dynamics in this recording' in res.note
    with pytest.raises(ModelError, match='model_type hysteresis_dynamic: no dynamics'):
        training.train(bag, model_type='hysteresis_dynamic', **SINGLE)
