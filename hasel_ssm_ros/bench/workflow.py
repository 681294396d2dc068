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
The record -> train -> control workflow on the simulated joint, through the real node graph.

1. **Record**: ``joint_sim``, ``excitation``, ``clutch_scheduler`` (open loop),
   ``safety_supervisor`` and ``recorder`` run over DDS; the forced response goes to
   ``OUT/forced`` (mcap).
2. **Train**: the ``trainer`` executable, one-shot, on that bag, writes
   ``OUT/feedforward.yaml`` (the model as a ``--params-file``).
3. **Gains**: the PI gains for ``fb`` and ``ff+fb`` are tuned offline on the simulated
   plant (the true joint, not a model of it) with the trained model in the feedforward path
   of ``ff+fb``, on a calibration reference of their own, with ``bench_control``'s robust
   tuner (the loop must stay stable with the gains doubled).
4. **Control**: for ``ff``, ``fb`` and ``ff+fb`` the control graph (``joint_sim``,
   ``reference`` with an unseen randomized reference, ``feedforward`` loading the params file,
   ``pi_feedback``, ``clutch_scheduler``, ``safety_supervisor``, ``recorder``) runs and
   records ``OUT/run_<mode>``.
5. **Evaluate**: RMS / max error, effort and the ``V_ff`` / ``V_fb`` split are computed from the
   bags' ControllerState records, printed beside the offline pipeline on the same seeds, model
   and gains, and drawn in ``OUT/workflow.png``; ``OUT/workflow.json`` holds the rows.

``--rate-aware`` adds our extension (not the paper's): the trainer also fits the rate-aware
model (``model_type:=rate_aware``, same bag, ``OUT/feedforward_rate_aware.yaml``), the
'ff+fb' gains are tuned for it the same way, and 'ff' and 'ff+fb' run again with it
(``OUT/run_ff_rate_aware``, ``OUT/run_ff+fb_rate_aware``; the ``reference`` node's
``velocity`` feeds its rate); the table adds the RMS reductions against the static SM.

``--layout composed`` (default) runs every graph in this process with one executor (DDS all
the same); ``--layout fused`` the same with the control path delivered in process
(:mod:`hasel_ssm_ros.nodes.fused`); ``--layout isolated`` runs one process per node.
``--quick``: 20 s of recording and 12 s runs.
"""

from __future__ import annotations

from dataclasses import replace
import math
import os
import re
import shutil
import subprocess
import sys
import time

from hasel_ssm_ros import bringup
from hasel_ssm_ros.bench import common, control as offline
from hasel_ssm_ros.control.references import reference_signal
from hasel_ssm_ros.io.bags import bag_duration_s, read_messages
from hasel_ssm_ros.io.params import read_params_yaml
from hasel_ssm_ros.plant.joint import JointParams
import numpy as np
import rclpy

RECORD_SEED = 11
"""Seed of the forcing (and of the simulator's encoder noise while recording)."""
REFERENCE_SEED = 3
"""Seed of the unseen randomized reference."""
SIM_SEED = 500
"""Encoder-noise seed of the control runs (the offline comparison uses the same)."""
WATCHDOG = {'joint_state_timeout_s': 0.25, 'command_timeout_s': 0.25}
"""The supervisor's watchdogs in the workflow (a benchmark, not a fault test): loose enough
that a process starved on a busy 2-core machine (``--layout isolated``) does not trip them."""


def run_graph(nodes, layout: str, sim_time_s: float, domain_id: int) -> float:
    """
    Run one graph for ``sim_time_s`` of simulated time; return the wall time it took.

    ``joint_sim`` is the time source (``publish_clock``); every other node runs on its
    ``/clock`` (``use_sim_time``), so the reference follows the simulation's samples.
    """
    for node in nodes:
        key = 'publish_clock' if node['executable'] == 'joint_sim' else 'use_sim_time'
        node.setdefault('parameters', {})[key] = True
    _, specs = bringup.parse_graph({'nodes': nodes})
    t0 = time.monotonic()
    if layout == 'isolated':
        graph = bringup.IsolatedGraph(specs, env=dict(os.environ,
                                                      ROS_DOMAIN_ID=str(domain_id)))
        graph.start()
        try:
            time.sleep(sim_time_s + 3.0)     # start-up of the processes, then the run
            dead = graph.poll()
            if dead:
                raise RuntimeError(dead)
        finally:
            graph.stop()
        return time.monotonic() - t0
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        graph = bringup.ComposedGraph(specs, context=context, fused=layout == 'fused')
        sim = graph.node('joint_sim')
        graph.spin(until=lambda: sim.sim_time_s >= sim_time_s,
                   duration_s=10.0 * sim_time_s + 30.0)
        graph.stop()
    finally:
        rclpy.try_shutdown(context=context)
    return time.monotonic() - t0


def bag_run(bag: str) -> dict:
    """Read a run's ControllerState records into the arrays :func:`offline.score` takes."""
    recs = [m for _, m in read_messages(bag, '/controller_state')]
    if not recs:
        raise RuntimeError(f'{bag}: no controller_state records')

    def arr(name):
        return np.array([getattr(m, name) for m in recs], dtype=float)

    return {'theta_d': arr('theta_d_rad'), 'theta': arr('theta_rad'), 'V_ff': arr('v_ff_v'),
            'V_fb': arr('v_fb_v'), 'V_right': arr('v_right_v'), 'V_left': arr('v_left_v'),
            'clutch_right': arr('clutch_right'), 'clutch_left': arr('clutch_left'),
            'tripped': False}


RATE_AWARE = ' rate-aware'
"""Suffix of the controller names of the runs with the rate-aware feedforward."""


def train_graph(bag: str, params_yaml: str, domain_id: int, model_type: str):
    """
    Run the ``trainer`` executable one-shot on ``bag``; return its held-out NMTE(s).

    Parameters
    ----------
    bag : str
        The forced-response bag.
    params_yaml : str
        The params file to write.
    domain_id : int
        ROS domain.
    model_type : str
        The trainer's ``model_type`` parameter.

    Returns
    -------
    dict
        ``{'nmte_holdout': x, ...}`` as the trainer printed them (fractions).

    """
    proc = subprocess.run(
        [sys.executable, '-m', 'hasel_ssm_ros.nodes.trainer', '--ros-args', '-p',
         f'bag:={bag}', '-p', 'one_shot:=true', '-p', f'output_yaml:={params_yaml}',
         '-p', f'model_type:={model_type}'],
        env=dict(os.environ, ROS_DOMAIN_ID=str(domain_id)), capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f'trainer failed: {proc.stderr.strip()}')
    found = re.findall(r'(nmte_holdout\w*)=([0-9.eE+-]+)', proc.stdout)
    return {k: float(v) for k, v in found}


def run(out: str, quick: bool = False, layout: str = 'composed', domain_id: int = 42,
        record_s=None, run_s=None, rate_aware: bool = False):
    """
    Run the whole workflow; return ``(rows, summary, traces)``.

    Parameters
    ----------
    out : str
        Output folder (bags, params file, JSON, PNG); bags of an earlier run are replaced.
    quick : bool, optional
        Short recording and runs.
    layout : str, optional
        'composed', 'fused' or 'isolated'.
    domain_id : int, optional
        ROS domain of the graphs.
    record_s, run_s : float, optional
        Override the recording length and the length of each control run (s).
    rate_aware : bool, optional
        Also train the rate-aware model and run 'ff' and 'ff+fb' with it.

    """
    record_s = record_s or (20.0 if quick else 60.0)
    run_s = run_s or (12.0 if quick else 30.0)
    os.makedirs(out, exist_ok=True)
    for name in ('forced', 'run_ff', 'run_fb', 'run_ff+fb', 'run_ff_rate_aware',
                 'run_ff+fb_rate_aware'):
        shutil.rmtree(os.path.join(out, name), ignore_errors=True)
    timing = {}
    # 1. record
    forced = os.path.join(out, 'forced')
    timing['record'] = run_graph([
        {'executable': 'joint_sim', 'parameters': {'seed': RECORD_SEED}},
        {'executable': 'excitation', 'parameters': {'seed': RECORD_SEED,
                                                    'duration_s': record_s + 10.0}},
        {'executable': 'clutch_scheduler', 'parameters': {'mode': 'open_loop'}},
        {'executable': 'safety_supervisor', 'parameters': dict(WATCHDOG)},
        {'executable': 'recorder', 'parameters': {'bag': forced, 'mode': 'open_loop'}},
    ], layout, record_s, domain_id)
    # 2. train (the real executable, one-shot)
    params_yaml = os.path.join(out, 'feedforward.yaml')
    t0 = time.monotonic()
    nmte = train_graph(forced, params_yaml, domain_id, 'slow_manifold').get(
        'nmte_holdout', math.nan)
    timing['train'] = time.monotonic() - t0
    model = read_params_yaml(params_yaml, 'feedforward')
    ra_yaml = os.path.join(out, 'feedforward_rate_aware.yaml')
    nmte_ra = math.nan
    if rate_aware:
        t0 = time.monotonic()
        nmte_ra = train_graph(forced, ra_yaml, domain_id, 'rate_aware').get(
            'nmte_holdout', math.nan)
        timing['train_rate_aware'] = time.monotonic() - t0
        model_ra = read_params_yaml(ra_yaml, 'feedforward')
    # 3. gains, offline, on the simulated plant (the trained model in the ff+fb path)
    params = JointParams()
    cal = offline.make_calibration_reference(20.0, seed=9000)
    t0 = time.monotonic()
    gains = {m: offline.tune_gains(params, m, model, cal, 77, quick=True)[0]
             for m in ('fb', 'ff+fb')}
    if rate_aware:
        gains['ff+fb' + RATE_AWARE] = offline.tune_gains(params, 'ff+fb', model_ra, cal, 77,
                                                         quick=True)[0]
    timing['tune'] = time.monotonic() - t0
    # 4. control runs through the graph, 5. evaluation
    theta_ref = reference_signal('random', run_s + 10.0, offline.T_S_S,
                                 offline.REFERENCE_AMPLITUDE_RAD, REFERENCE_SEED,
                                 offline.REFERENCE_KNOT_SPACING_S)
    rows, traces = [], {}
    runs = [(mode, mode, model, params_yaml) for mode in offline.CONTROLLERS]
    if rate_aware:
        runs += [(mode + RATE_AWARE, mode, model_ra, ra_yaml) for mode in ('ff', 'ff+fb')]
    for name, mode, ff_model, ff_yaml in runs:
        bag = os.path.join(out, f'run_{name.replace(RATE_AWARE, "_rate_aware")}')
        nodes = [
            {'executable': 'joint_sim', 'parameters': {'seed': SIM_SEED}},
            {'executable': 'reference', 'parameters': {
                'kind': 'random', 'seed': REFERENCE_SEED, 'duration_s': run_s + 10.0,
                'amplitude_rad': offline.REFERENCE_AMPLITUDE_RAD,
                'knot_spacing_s': offline.REFERENCE_KNOT_SPACING_S}},
            {'executable': 'clutch_scheduler', 'parameters': {'mode': mode}},
            {'executable': 'safety_supervisor', 'parameters': dict(WATCHDOG)},
            {'executable': 'recorder', 'parameters': {'bag': bag, 'mode': mode}},
        ]
        if mode in ('ff', 'ff+fb'):
            nodes.append({'executable': 'feedforward', 'params_file': ff_yaml})
        if mode in ('fb', 'ff+fb'):
            kp, ki = gains[name]
            nodes.append({'executable': 'pi_feedback', 'parameters': {
                'mode': mode, 'kp': kp, 'ki': ki}})
        timing[f'run_{name}'] = run_graph(nodes, layout, run_s, domain_id)
        graph_run = bag_run(bag)
        n = min(len(graph_run['theta']), int(run_s / offline.T_S_S))
        graph_run = {k: (v[:n] if isinstance(v, np.ndarray) else v)
                     for k, v in graph_run.items()}
        off = offline.run_closed_loop(params, mode, ff_model, gains.get(name),
                                      theta_ref[:int(run_s / offline.T_S_S)], SIM_SEED)
        g, o = offline.score(graph_run), offline.score(off)
        row = {'controller': name, 'graph': g, 'offline': o, 'samples': n}
        if mode in ('fb', 'ff+fb'):
            # pi_feedback learns side, hold and applied voltage from muscle_command one or
            # two samples late (the offline loop at lag 1 equals lag 0): the offline loop at
            # the later bound brackets the graph's
            late = offline.run_closed_loop(params, mode, ff_model, gains.get(name),
                                           theta_ref[:int(run_s / offline.T_S_S)], SIM_SEED,
                                           replace(offline.BASE, schedule_lag_samples=2))
            row['offline_lag2'] = offline.score(late)
        rows.append(row)
        traces[name] = graph_run
    gain_table = {m: {'kp_V_per_rad': g[0], 'ki_V_per_rad_s': g[1]} for m, g in gains.items()}
    # each bag's duration on its clock (the sim clock: the recorder runs on use_sim_time),
    # to be read beside the simulated time it recorded
    bags_s = {'forced': bag_duration_s(forced)}
    for name, *_ in runs:
        key = f'run_{name.replace(RATE_AWARE, "_rate_aware")}'
        bags_s[key] = bag_duration_s(os.path.join(out, key))
    summary = {'nmte_holdout': nmte, 'gains': gain_table,
               'layout': layout, 'record_s': record_s, 'run_s': run_s,
               'wall_time_s': timing, 'model': model.to_dict(), 'bag_duration_s': bags_s}
    if rate_aware:
        summary['nmte_holdout_rate_aware'] = nmte_ra
        summary['model_rate_aware'] = model_ra.to_dict()
        summary['reductions'] = reductions(rows)
    return rows, summary, traces


def reductions(rows) -> dict:
    """
    Return the RMS reduction of the rate-aware feedforward against the static SM.

    ``{mode: {'graph': r, 'offline': r}}`` with ``r = 1 - RMS(rate-aware) / RMS(static)``
    for 'ff' and 'ff+fb'.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`run` (with the rate-aware runs).

    """
    by = {r['controller']: r for r in rows}
    out = {}
    for mode in ('ff', 'ff+fb'):
        if mode in by and mode + RATE_AWARE in by:
            out[mode] = {k: 1.0 - by[mode + RATE_AWARE][k]['rms_deg'] / by[mode][k]['rms_deg']
                         for k in ('graph', 'offline')}
    return out


def print_table(rows, summary):
    """Print the comparison of the graph runs with the offline pipeline (``run``'s results)."""
    print(f'record -> train -> control through the ROS graph ({summary["layout"]} layout, '
          f'{summary["record_s"]:.0f} s recorded, {summary["run_s"]:.0f} s per run)')
    order = len(summary['model']['coefficients']) - 1
    print(f'trainer: held-out NMTE of the SM of order {order} (order: auto) '
          f'{100 * summary["nmte_holdout"]:.2f} % (paper, hardware, order 7: 8.13 %)')
    if 'nmte_holdout_rate_aware' in summary:
        tau = ', '.join(f'{c:.4g}' for c in summary['model_rate_aware']['tau_coefficients'])
        print(f'trainer (model_type rate_aware): held-out NMTE of the simulated lag model '
              f'{100 * summary["nmte_holdout_rate_aware"]:.2f} % (tau [{tau}] s)')
    print(f'{"controller":<20}{"graph RMS deg":>14}{"offline RMS":>12}{"graph max":>11}'
          f'{"offline max":>12}{"effort kV graph/offl.":>23}{"samples":>9}')
    for r in rows:
        g, o = r['graph'], r['offline']
        print(f'{r["controller"]:<20}{g["rms_deg"]:>14.2f}{o["rms_deg"]:>12.2f}'
              f'{g["max_deg"]:>11.2f}{o["max_deg"]:>12.2f}'
              f'{g["effort_mean"]:>14.2f} / {o["effort_mean"]:<6.2f}{r["samples"]:>9}')
    late = ', '.join(f'{r["controller"]} {r["offline_lag2"]["rms_deg"]:.2f}' for r in rows
                     if 'offline_lag2' in r)
    print(f'offline RMS deg with the PI two samples late on side, hold and applied voltage '
          f'(the later bound of the graph): {late}')
    order_g = [r['controller'] for r in sorted(rows, key=lambda r: r['graph']['rms_deg'])]
    order_o = [r['controller'] for r in sorted(rows, key=lambda r: r['offline']['rms_deg'])]
    print(f'ranking by RMS: graph {" < ".join(order_g)}; offline {" < ".join(order_o)}')
    for mode, red in summary.get('reductions', {}).items():
        print(f'rate-aware vs static SM, {mode}: RMS {100 * red["graph"]:.1f} % lower through '
              f'the graph, {100 * red["offline"]:.1f} % offline')
    t = summary['wall_time_s']
    print('wall time: ' + ', '.join(f'{k} {v:.0f} s' for k, v in t.items()))
    if 'bag_duration_s' in summary:
        print('bag durations (log time, sim clock): ' + ', '.join(
            f'{k} {v:.3f} s' for k, v in summary['bag_duration_s'].items()))


def plot(traces, path):
    """
    Draw target vs measured angle of the three graph runs (from the bags).

    Parameters
    ----------
    traces : dict
        Per mode, the arrays read from its bag.
    path : str
        PNG file.

    """
    plt = common.pyplot()

    fig, ax = plt.subplots(2, 1, figsize=(12, 7), sharex=True)
    first = traces['ff+fb']
    t = offline.T_S_S * np.arange(len(first['theta']))
    ax[0].plot(t, np.degrees(first['theta_d']), 'k--', lw=1.2, label='target')
    for mode, colour in (('fb', 'tab:red'), ('ff', 'tab:orange'), ('ff+fb', 'tab:green'),
                         ('ff' + RATE_AWARE, 'tab:brown'), ('ff+fb' + RATE_AWARE, 'tab:cyan')):
        if mode not in traces:
            continue
        tr = traces[mode]
        ax[0].plot(offline.T_S_S * np.arange(len(tr['theta'])), np.degrees(tr['theta']),
                   color=colour, lw=0.9, label=mode, ls='--' if RATE_AWARE in mode else '-')
    ax[0].set(ylabel='theta [deg]', title='runs through the ROS graph (from the bags)')
    ax[0].legend(fontsize=8)
    common.plot_command_split(ax[1], t, first['V_ff'], first['V_fb'],
                              first['V_right'] - first['V_left'], 'applied u')
    common.save_figure(fig, path, dpi=100)


def main(argv=None) -> int:
    """Run the workflow from the command line (``argv``: default ``sys.argv[1:]``)."""
    parser = common.parser(__doc__, 'results/workflow', 'output folder',
                           'short recording and runs')
    parser.add_argument('--layout', choices=('composed', 'isolated', 'fused'),
                        default='composed')
    parser.add_argument('--domain-id', type=int, default=42, help='ROS_DOMAIN_ID to use')
    parser.add_argument('--rate-aware', action='store_true',
                        help='also train the rate-aware model and run ff and ff+fb with it')
    args = parser.parse_args(argv)
    try:
        rows, summary, traces = run(args.out, args.quick, args.layout, args.domain_id,
                                    rate_aware=args.rate_aware)
    except (RuntimeError, ValueError) as exc:
        print(f'workflow: {" ".join(str(exc).split())}', file=sys.stderr)
        return 1
    common.write_json(os.path.join(args.out, 'workflow.json'), {'rows': rows, 'summary': summary})
    plot(traces, os.path.join(args.out, 'workflow.png'))
    print_table(rows, summary)
    print(f'wrote {args.out}/workflow.json, workflow.png and the bags forced/, run_*/')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
