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
The static SM's feedforward against the richer model types on the simulated joint (ours).

Per plant variant, from the same forced-response recordings as ``bench_control``
(:func:`~hasel_ssm_ros.bench.control.record_forced`, three for the fit, one held out):

1. fit the static SM ``theta = g(u)`` (:func:`~hasel_ssm_ros.bench.control.fit_models`), the
   rate-aware model ``theta + tau(theta) dtheta/dt = g(u)``
   (:class:`~hasel_ssm_ros.model.rate_aware.RateAwareModel`) and the hysteresis models
   ``theta = g(Gamma[u])`` and ``theta = H[g(Gamma[u])]``
   (:class:`~hasel_ssm_ros.model.hysteresis.HysteresisModel`); report each held-out NMTE
   (the SM's ``g(u)``, the others' simulated trajectories);
2. tune the 'ff+fb' PI gains once per feedforward on the calibration reference, as
   ``bench_control`` does (:func:`~hasel_ssm_ros.bench.control.tune_gains`);
3. run 'ff' and 'ff+fb' with each feedforward on the randomized reference at 0.5x, 1x and 2x
   its speed (knot spacing 2.5 s divided by the factor; the rate-aware and the dynamic
   feedforwards get the reference's analytic rate,
   :func:`~hasel_ssm_ros.control.references.reference_velocity`; the hysteresis ones follow
   the applied command), under identical voltage and slew limits;
4. print RMS ``|e|`` (deg) per speed and controller, each model's reduction against the
   static SM (of the means, and the range over runs), and PASS / FAIL of the targets: issue
   12 C (the rate-aware model at 1x: >= 30 % in 'ff', >= 20 % in 'ff+fb'; reductions that
   grow with the speed) and issue 25 (the best type at 1x: >= 30 % in 'ff', >= 35 % in
   'ff+fb').

Writes ``DIR/feedforward.json`` (rows and summary) and ``DIR/feedforward.png``.  Run:
``bench_feedforward --out results/`` (``--quick``: two seeds, one variant, 20 s references).
"""

from __future__ import annotations

import os
import time

from hasel_ssm_ros.bench import common
from hasel_ssm_ros.bench import control as bc
from hasel_ssm_ros.control.references import reference_signal, reference_velocity
from hasel_ssm_ros.model.hysteresis import HysteresisModel
from hasel_ssm_ros.model.metrics import nmte
from hasel_ssm_ros.model.rate_aware import RateAwareModel
from hasel_ssm_ros.plant.joint import JointParams
from hasel_ssm_ros.training import predict_trajectory
import numpy as np

SPEEDS = (0.5, 1.0, 2.0)
"""Reference speed factors: the knot spacing is ``REFERENCE_KNOT_SPACING_S / factor``."""
FEEDFORWARDS = ('static', 'rate_aware', 'hysteresis', 'hysteresis_dynamic')
"""The feedforward models: the static SM's inverse, then each richer model's."""
MODES = ('ff', 'ff+fb')
TARGETS = {'ff': 0.30, 'ff+fb': 0.20}
"""Issue 12 C: least reduction of the rate-aware model's mean RMS error at 1x speed."""
BEST_TARGETS = {'ff': 0.30, 'ff+fb': 0.35}
"""Issue 25: least reduction of the best model type's mean RMS error at 1x speed."""


def fit_rate_aware(train, V_max_V: float = bc.LIMITS.V_max_V) -> RateAwareModel:
    """
    Fit the rate-aware model as ``fit_models`` fits the SM (order 7, monotone, +-V_max).

    Parameters
    ----------
    train : list of tuple
        ``(u_V, theta_rad)`` forced trajectories sampled every ``T_S_S``.
    V_max_V : float, optional
        The model covers ``u`` in ``[-V_max, V_max]`` V.

    """
    return RateAwareModel.fit(train, bc.T_S_S, order=7, monotone=True, input_unit='V',
                              output_unit='rad', u_range=(-V_max_V, V_max_V))


def fit_hysteresis(train, dynamic: bool, V_max_V: float = bc.LIMITS.V_max_V) -> HysteresisModel:
    """
    Fit a hysteresis model as ``fit_models`` fits the SM (order 7, +-V_max).

    Parameters
    ----------
    train : list of tuple
        ``(u_V, theta_rad)`` forced trajectories sampled every ``T_S_S``, each from rest.
    dynamic : bool
        With the second-order load dynamics.
    V_max_V : float, optional
        The model covers ``u`` in ``[-V_max, V_max]`` V.

    """
    return HysteresisModel.fit(train, bc.T_S_S, dynamic=dynamic, order=7, input_unit='V',
                               output_unit='rad', u_range=(-V_max_V, V_max_V))


def speed_reference(duration_s: float, seed: int, speed: float):
    """
    Return the randomized reference at ``speed`` times its speed and its rate.

    Parameters
    ----------
    duration_s : float
        Length in s.
    seed : int
        Seed of the knots (the same shape at every speed).
    speed : float
        Speed factor (> 0): knots every ``REFERENCE_KNOT_SPACING_S / speed`` s.

    Returns
    -------
    theta_d_rad, theta_d_dot_rad_per_s : ndarray
        The reference in rad and its analytic rate in rad/s.

    """
    args = ('random', duration_s, bc.T_S_S, bc.REFERENCE_AMPLITUDE_RAD, seed,
            bc.REFERENCE_KNOT_SPACING_S / speed)
    return reference_signal(*args), reference_velocity(*args)


def run(quick: bool = False, seeds=None, variants=None, speeds=SPEEDS, base=None,
        test_s=None, forced_s=None, cal_s=None, feedforwards=FEEDFORWARDS):
    """
    Run the benchmark; return ``(rows, summary, traces)``.

    Parameters
    ----------
    quick : bool, optional
        Two seeds, one variant, 20 s references, the quick gain tuner.
    seeds, variants : sequence of int, optional
        Reference seeds (default 5, 2 with ``quick``) and plant variants (0 and 1; 0).
    speeds : sequence of float, optional
        Reference speed factors.
    base : ControllerConfig, optional
        Shared settings (default ``bench.control.BASE``).
    test_s, forced_s, cal_s : float, optional
        Lengths in s of the test references (60, as bench_control; 20 quick), of each forced
        recording (90; 40 quick) and of the calibration reference (20; 12 quick).
    feedforwards : sequence of str, optional
        Which of :data:`FEEDFORWARDS` to run (``'static'`` always, first).

    The ff+fb gains are tuned once per feedforward, on the first variant, by
    :func:`hasel_ssm_ros.bench.control.tune_gains` with bench_control's check variants
    (the same protocol, so the static rows at 1x are bench_control's ff and ff+fb).

    """
    base = bc.BASE if base is None else base
    seeds = list(seeds if seeds is not None else (range(2) if quick else range(5)))
    variants = list(variants if variants is not None else ((0,) if quick else (0, 1)))
    test_s = (20.0 if quick else 60.0) if test_s is None else float(test_s)
    forced_s = (40.0 if quick else 90.0) if forced_s is None else float(forced_s)
    checks = bc.CHECK_VARIANTS[:1] if quick else bc.CHECK_VARIANTS
    cal_s = (12.0 if quick else 20.0) if cal_s is None else float(cal_s)
    rows, per_variant, traces = [], {}, {}
    gains = tuning = None
    for variant in variants:
        params = JointParams().variant(variant)
        forced = [bc.record_forced(params, forced_s, 100 * variant + i, base)
                  for i in range(4)]
        sm, _, _ = bc.fit_models(forced[:3], forced[3], base.limits.V_max_V)
        u_test, th_test = forced[3]
        models = {'static': sm}
        for name in feedforwards:
            if name == 'rate_aware':
                models[name] = fit_rate_aware(forced[:3], base.limits.V_max_V)
            elif name in ('hysteresis', 'hysteresis_dynamic'):
                models[name] = fit_hysteresis(forced[:3], name == 'hysteresis_dynamic',
                                              base.limits.V_max_V)
        scores = {name: nmte(th_test, predict_trajectory(m, u_test, bc.T_S_S))
                  for name, m in models.items()}
        if gains is None:   # tune once, on the first variant, as bench_control does
            gains, tuning = bc.tune_once(JointParams(), variant,
                                         {n: ('ff+fb', m) for n, m in models.items()}, cal_s,
                                         checks, quick, base)
        for speed in speeds:
            for seed in seeds:
                theta_d, rate = speed_reference(test_s, seed, speed)
                for name, model in models.items():
                    for mode in MODES:
                        result = bc.run_closed_loop(params, mode, model, gains[name], theta_d,
                                                    seed + 500, base, theta_d_dot=rate)
                        s = bc.score(result)
                        rows.append({'feedforward': name, 'controller': mode, 'speed': speed,
                                     'seed': seed, 'variant': variant, **s})
                        if variant == variants[0] and seed == seeds[0]:
                            traces[(speed, name, mode)] = result
        per_variant[variant] = {'nmte_holdout': scores, 'models': {
            name: m.to_dict() for name, m in models.items()}}
        if 'rate_aware' in models:
            per_variant[variant]['tau_coefficients_s'] = list(
                models['rate_aware'].tau_coefficients)
    names = list(models)
    summary = {'variants': per_variant, 'tuning': tuning, 'feedforwards': names,
               'aggregate': aggregate(rows, speeds, names),
               'quick': quick, 'seeds': seeds, 'variant_ids': variants,
               'speeds': list(speeds), 'test_s': test_s, 'dV_max_V': base.limits.dV_max_V}
    summary['targets'] = targets(summary['aggregate'], speeds)
    return rows, summary, traces


def aggregate(rows, speeds, feedforwards=FEEDFORWARDS[:2]) -> dict:
    """
    Return, per speed and mode, the mean / sd RMS error of each feedforward and its reduction.

    A model's reduction is ``1 - mean(model) / mean(static)`` (under ``reductions``; the
    rate-aware model's also as ``reduction``, issue 12's); ``paired_min`` / ``paired_max`` are
    the least and largest over the (seed, variant) runs.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`run`.
    speeds : sequence of float
        Speed factors.
    feedforwards : sequence of str, optional
        The feedforwards run (``'static'`` first).

    """
    out = {}
    for speed in speeds:
        out[str(speed)] = {}
        for mode in MODES:
            entry = {}
            runs = {}
            for ff in feedforwards:
                sel = [r for r in rows if r['speed'] == speed and r['controller'] == mode
                       and r['feedforward'] == ff]
                vals = [r['rms_deg'] for r in sel]
                entry[ff] = {'mean': float(np.mean(vals)),
                             'sd': float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0,
                             'tripped': sum(r['tripped'] for r in sel)}
                for r in sel:
                    runs.setdefault((r['seed'], r['variant']), {})[ff] = r['rms_deg']
            entry['reductions'] = {}
            for ff in feedforwards[1:]:
                paired = [1.0 - v[ff] / v['static'] for v in runs.values()]
                entry['reductions'][ff] = {
                    'mean': 1.0 - entry[ff]['mean'] / entry['static']['mean'],
                    'paired_min': float(np.min(paired)), 'paired_max': float(np.max(paired))}
            if 'rate_aware' in entry['reductions']:
                red = entry['reductions']['rate_aware']
                entry['reduction'] = red['mean']
                entry['paired_min'], entry['paired_max'] = red['paired_min'], red['paired_max']
            out[str(speed)][mode] = entry
    return out


def targets(agg, speeds) -> dict:
    """
    Evaluate the targets on the aggregate: ``{name: (value, passed)}``.

    Parameters
    ----------
    agg : dict
        :func:`aggregate` output.
    speeds : sequence of float
        Speed factors (the 1x targets need 1.0 among them, the growth two or more).

    """
    out = {}
    ordered = sorted(speeds)
    for mode in MODES:
        if 'reduction' not in agg[str(ordered[0])][mode]:
            continue
        if 1.0 in ordered:
            red = agg[str(1.0)][mode]['reduction']
            out[f'{mode} rate-aware reduction at 1x >= {100 * TARGETS[mode]:.0f} %'] = (
                red, bool(red >= TARGETS[mode]))
        if len(ordered) > 1:
            reds = [agg[str(s)][mode]['reduction'] for s in ordered]
            out[f'{mode} rate-aware reduction grows with speed'] = (
                reds, bool(all(b > a for a, b in zip(reds, reds[1:]))))
    if 1.0 in ordered:
        for mode in MODES:
            reds = {ff: r['mean'] for ff, r in agg[str(1.0)][mode]['reductions'].items()}
            if reds:
                best = max(reds, key=reds.get)
                out[f'{mode} best type ({best}) reduction at 1x >= '
                    f'{100 * BEST_TARGETS[mode]:.0f} %'] = (
                        reds[best], bool(reds[best] >= BEST_TARGETS[mode]))
    return out


def print_table(rows, summary):
    """
    Print the results table.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`run`.
    summary : dict
        Summary of :func:`run`.

    """
    names = summary['feedforwards']
    n = len({(r['seed'], r['variant']) for r in rows})
    print(f"The static SM's feedforward against each model type on the simulated joint ({n} "
          f'reference runs per speed: seeds {summary["seeds"]}, variants '
          f'{summary["variant_ids"]}; {summary["test_s"]:g} s references; dV_max '
          f'{summary["dV_max_V"]:g} V/sample); RMS |e| in deg, mean +- sd, and below it the '
          'reduction against the static SM (range over runs)')
    print(f'{"speed":<7}{"mode":<7}' + ''.join(f'{name:>20}' for name in names))
    for speed in summary['speeds']:
        for mode in MODES:
            e = summary['aggregate'][str(speed)][mode]
            trips = sum(e[name]['tripped'] for name in names)
            line = f'{speed:<7g}{mode:<7}' + ''.join(
                f'{e[name]["mean"]:>12.2f} +-{e[name]["sd"]:>5.2f}' for name in names)
            print(line + (f'  ({trips} runs tripped)' if trips else ''))
            print(f'{"":<14}{"":>20}' + ''.join(
                (f'{100 * r["mean"]:.1f}% ({100 * r["paired_min"]:.0f}..'
                 f'{100 * r["paired_max"]:.0f})').rjust(20)
                for r in e['reductions'].values()))
    for variant, v in summary['variants'].items():
        print(f'variant {variant}: held-out forced NMTE ' + ', '.join(
            f'{name} {100 * s:.2f} %' for name, s in v['nmte_holdout'].items()))
    t = summary['tuning']
    for name in names:
        print(f'ff+fb gains with the {name} feedforward: kp {t[name]["kp_V_per_rad"]:.0f} V/rad, '
              f'ki {t[name]["ki_V_per_rad_s"]:.0f} V/(rad s) (tuned on variant '
              f'{t["tuned_on_variant"]}, robust with the gains x2 on it and variants '
              f'{t["check_variants"]}: {t[name]["robust"]})')
    for name, (value, ok) in summary['targets'].items():
        shown = (', '.join(f'{100 * x:.1f} %' for x in value) if isinstance(value, list)
                 else f'{100 * value:.1f} %')
        print(f'{"PASS" if ok else "FAIL"}  {name}: {shown}')


COLOURS = {'static': 'tab:orange', 'rate_aware': 'tab:green', 'hysteresis': 'tab:purple',
           'hysteresis_dynamic': 'tab:blue'}


def plot(traces, rows, summary, path):
    """
    Write the figure: 1x tracking of each feedforward, and RMS error against speed.

    Parameters
    ----------
    traces : dict
        Traces of :func:`run`, keyed ``(speed, feedforward, mode)``.
    rows : list of dict
        Rows of :func:`run`.
    summary : dict
        Summary of :func:`run`.
    path : str
        PNG file to write.

    """
    plt = common.pyplot()
    names = summary['feedforwards']
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    speed = 1.0 if 1.0 in summary['speeds'] else summary['speeds'][0]
    for a, mode in zip(ax[:2], MODES):
        first = traces[(speed, 'static', mode)]
        t = bc.T_S_S * np.arange(len(first['theta_d']))
        a.plot(t, np.degrees(first['theta_d']), 'k--', lw=1.2, label='target')
        for ff in names:
            a.plot(t, np.degrees(traces[(speed, ff, mode)]['theta']), color=COLOURS[ff],
                   lw=0.9, label=f'{mode}, {ff}')
        a.set(xlabel='t [s]', ylabel='theta [deg]', title=f'{mode} at {speed:g}x speed')
        a.legend(loc='upper right', fontsize=8)
    a = ax[2]
    speeds = summary['speeds']
    for mode, style in zip(MODES, ('-', '--')):
        for ff in names:
            means = [summary['aggregate'][str(s)][mode][ff]['mean'] for s in speeds]
            sds = [summary['aggregate'][str(s)][mode][ff]['sd'] for s in speeds]
            a.errorbar(speeds, means, yerr=sds, color=COLOURS[ff], ls=style, marker='o',
                       capsize=3, label=f'{mode}, {ff}')
    a.set_xscale('log', base=2)
    a.set_xticks(speeds, [f'{s:g}x' for s in speeds])
    a.set(xlabel='reference speed', ylabel='RMS |e| [deg]', title='RMS error against speed')
    a.legend(fontsize=7)
    common.save_figure(fig, path, dpi=110)


def main(argv=None):
    """Run the benchmark from the command line (``argv``: default ``sys.argv[1:]``)."""
    parser = common.parser(__doc__, 'results', 'output directory',
                           'reduced run (two seeds, one variant, 20 s references)')
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    rows, summary, traces = run(quick=args.quick)
    summary['wall_time_s'] = time.perf_counter() - t0
    os.makedirs(args.out, exist_ok=True)
    common.write_json(os.path.join(args.out, 'feedforward.json'),
                      {'rows': rows, 'summary': summary}, default=str)
    plot(traces, rows, summary, os.path.join(args.out, 'feedforward.png'))
    print_table(rows, summary)
    print(f'wrote {args.out}/feedforward.json, feedforward.png in '
          f'{summary["wall_time_s"]:.0f} s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
