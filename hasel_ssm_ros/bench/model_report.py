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

"""
model_report: every model type fitted to a lab's own forced-response recording, side by side.

::

    model_report BAG [--test-bag BAG2] --out DIR [--muscles single] [--joint-name NAME]

fits each model type of :data:`~hasel_ssm_ros.training.FITTED_TYPES` (the static SM, the
rate-aware lag, the hysteresis SM and the hysteresis SM with load dynamics) with the trainer's
own split and cross-validation (:func:`~hasel_ssm_ros.training.train`, ``model_type: auto``),
prints one row per type (held-out NMTE, and the NMTE on ``--test-bag``, a recording the fit
never saw, when given) and writes

- ``DIR/model_report.json``: ``{"<model_type>": {"nmte_holdout": x, "nmte_test": y | null,
  "order": n}, ...}`` (NMTE as fractions);
- ``DIR/model_report.png``: measured against predicted on the held-out part (the test bag when
  given), and the hysteresis loops (stroke or angle against voltage).

The type the trainer's ``model_type: auto`` keeps is the last line.  A bag the trainer refuses
gives its one-line error and exit status 1.  A bag from ``import_data`` (a lab's text table)
or from ``make run`` (``results/workflow/forced``) reads the same way.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

from hasel_ssm_ros.bench import common
from hasel_ssm_ros.interfaces import ANTAGONISTIC, DEFAULT_JOINT_NAME, SINGLE
from hasel_ssm_ros.io.bags import BagError
from hasel_ssm_ros.limits import V_MAX_V, V_MIN_V
from hasel_ssm_ros.model.metrics import nmte
from hasel_ssm_ros.model.slow_manifold import ModelError
from hasel_ssm_ros.training import (FITTED_TYPES, load_forced_trajectory, predict_trajectory,
                                    train)

EXIT_FAILURE = 1


def build_parser() -> argparse.ArgumentParser:
    """Return the command line parser."""
    p = argparse.ArgumentParser(prog='model_report', description=__doc__.split('\n\n')[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('bag', help='forced-response bag (joint_states + muscle_command)')
    p.add_argument('--test-bag', default=None,
                   help='a second recording of the same muscle, never fitted: each type is '
                        'scored on it too (it must start at rest at 0 V)')
    p.add_argument('--out', required=True, help='output folder (JSON and PNG)')
    p.add_argument('--muscles', choices=(ANTAGONISTIC, SINGLE), default=ANTAGONISTIC,
                   help='the layout the bag was recorded with (default %(default)s)')
    p.add_argument('--joint-name', default=DEFAULT_JOINT_NAME,
                   help='the joint or muscle name in the bag (default %(default)s)')
    p.add_argument('--voltage-max-v', type=float, default=V_MAX_V,
                   help='V_max of the declared range in V (default %(default)s)')
    p.add_argument('--voltage-min-v', type=float, default=V_MIN_V,
                   help="V_min of a single muscle's declared range in V (default %(default)s)")
    p.add_argument('--holdout-fraction', type=float, default=0.25,
                   help="the recording's end held out for the score (default %(default)s)")
    return p


def report(bag: str, test_bag=None, muscles: str = ANTAGONISTIC,
           joint_name: str = DEFAULT_JOINT_NAME, V_max_V: float = V_MAX_V,
           V_min_V: float = V_MIN_V, holdout_fraction: float = 0.25):
    """
    Fit every model type to ``bag``; return ``(rows, result, traces)``.

    ``rows`` is the JSON's dict (see the module docstring), ``result`` the
    :class:`~hasel_ssm_ros.training.TrainResult` of ``model_type: auto`` and ``traces`` what
    the figure draws.

    Raises
    ------
    BagError, ModelError
        What the trainer refuses, for either bag (one line).

    """
    layout = {'muscles': muscles, 'joint_name': joint_name}
    res = train(bag, model_type='auto', V_max_V=V_max_V, V_min_V=V_min_V,
                holdout_fraction=holdout_fraction, **layout)
    t_s, u, s = load_forced_trajectory(bag, **layout)
    test = None
    if test_bag is not None:
        t_te, u_te, s_te = load_forced_trajectory(test_bag, **layout)
        test = (t_te - t_te[0], u_te, s_te)
    rows, predicted = {}, {}
    for kind in FITTED_TYPES:
        model = res.models_by_type[kind]
        score_test = None
        if test is not None:
            pred = predict_trajectory(model, test[1], res.T_s_s, s0=float(test[2][0]))
            score_test = float(nmte(test[2], pred))
            predicted[kind] = pred
        else:
            # the held-out part of the training bag, as the trainer scored it
            if kind == 'rate_aware':
                pred = predict_trajectory(model, u[res.n_train:], res.T_s_s,
                                          s0=float(s[res.n_train - 1]))
            else:
                pred = predict_trajectory(model, u, res.T_s_s)[res.n_train:]
            predicted[kind] = pred
        rows[kind] = {'nmte_holdout': float(res.nmte_by_model[kind]), 'nmte_test': score_test,
                      'order': int(model.order)}
    if test is None:
        shown = ((t_s - t_s[0])[res.n_train:], u[res.n_train:], s[res.n_train:])
    else:
        shown = test
    traces = {'t_s': shown[0], 'u_V': shown[1], 's': shown[2], 'predicted': predicted,
              'output_unit': res.model.output_unit, 'on': 'test bag' if test else 'held out'}
    return rows, res, traces


def format_table(rows: dict, res) -> str:
    """Return the printed table: one row per model type, then the type ``auto`` keeps."""
    lines = [f'{"model_type":<20} {"order":>5} {"NMTE held out":>14} {"NMTE test bag":>14}']
    for kind, row in rows.items():
        test = '-' if row['nmte_test'] is None else f'{100.0 * row["nmte_test"]:.2f} %'
        lines.append(f'{kind:<20} {row["order"]:>5} {100.0 * row["nmte_holdout"]:>12.2f} % '
                     f'{test:>14}')
    lines.append(f'model_type auto keeps: {res.model_type}'
                 + ('' if res.model_type != 'slow_manifold' or not res.note
                    else f' ({res.note})'))
    return '\n'.join(lines)


def plot(traces: dict, rows: dict, path: str) -> None:
    """Draw measured against predicted over time, and the loops, into the PNG ``path``."""
    plt = common.pyplot()
    fig, (ax_t, ax_l) = plt.subplots(1, 2, figsize=(13, 4.8),
                                     gridspec_kw={'width_ratios': [1.6, 1.0]})
    scale, unit = (1e3, 'mm') if traces['output_unit'] == 'm' else (1.0, 'rad')
    t, u, s = traces['t_s'], traces['u_V'], traces['s']
    ax_t.plot(t, scale * s, color='k', lw=1.6, label='measured')
    for kind, pred in traces['predicted'].items():
        score = rows[kind]['nmte_test'] if rows[kind]['nmte_test'] is not None else \
            rows[kind]['nmte_holdout']
        ax_t.plot(t, scale * pred, lw=0.9, label=f'{kind} ({100.0 * score:.2f} %)')
    ax_t.set_xlabel('t [s]')
    ax_t.set_ylabel(f's [{unit}]')
    ax_t.set_title(f'measured vs predicted ({traces["on"]}), NMTE in the legend')
    ax_t.legend(fontsize=7, loc='upper right')
    ax_l.plot(1e-3 * u, scale * s, color='k', lw=0.6, label='measured')
    for kind in ('slow_manifold', 'hysteresis_dynamic'):
        if kind in traces['predicted']:
            ax_l.plot(1e-3 * u, scale * traces['predicted'][kind], lw=0.6, label=kind)
    ax_l.set_xlabel('u [kV]')
    ax_l.set_ylabel(f's [{unit}]')
    ax_l.set_title('hysteresis loops')
    ax_l.legend(fontsize=7)
    common.save_figure(fig, path, 110)


def main(argv=None) -> int:
    """Run ``model_report`` (``argv``: default ``sys.argv[1:]``); return the exit status."""
    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    for name in ('voltage_max_v', 'voltage_min_v', 'holdout_fraction'):
        if not math.isfinite(getattr(args, name)):
            print(f'model_report: --{name.replace("_", "-")} must be finite', file=sys.stderr)
            return EXIT_FAILURE
    try:
        rows, res, traces = report(args.bag, args.test_bag, args.muscles, args.joint_name,
                                   args.voltage_max_v, args.voltage_min_v,
                                   args.holdout_fraction)
    except (BagError, ModelError, OSError) as exc:
        print(f'model_report: {" ".join(str(exc).split())}', file=sys.stderr)
        return EXIT_FAILURE
    print(format_table(rows, res))
    try:
        os.makedirs(args.out, exist_ok=True)
        with open(os.path.join(args.out, 'model_report.json'), 'w', encoding='utf-8') as f:
            json.dump(rows, f, indent=1)
        plot(traces, rows, os.path.join(args.out, 'model_report.png'))
    except OSError as exc:
        print(f'model_report: cannot write {args.out}: {" ".join(str(exc).split())}',
              file=sys.stderr)
        return EXIT_FAILURE
    print(f'wrote {args.out}/model_report.json, model_report.png in '
          f'{time.perf_counter() - t0:.0f} s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
