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
One muscle on a bench: text file -> import -> train -> track a stroke through the ROS graph.

The path a lab takes with one Peano-HASEL (``config/peano_hasel_14.yaml``, simulated by
:class:`~hasel_ssm_ros.plant.muscle.SingleMuscle`):

1. **Step**: the plant's 5.5 kV step beside the published one (5.33 mm, 10-90 % rise
   ~470 ms).
2. **Record**: a random slow voltage over 0-8 kV forces the muscle; the voltage (V) and the
   stroke (mm) are written at 100 Hz as a two-column text file ``OUT/forced.txt``, as a bench
   DAQ would.
3. **Import and train** with the two commands a user runs: ``import_data`` (text -> bag) and
   the ``trainer`` (one-shot, ``muscles: single``, ``output_unit: m``, ``order: auto``);
   reported: the chosen order and each order's CV error, the held-out NMTE, the calibrated
   range and the inverse of the lowest recorded stroke (never below ``V_min`` = 0 V).
4. **Gains**: the PI gains of ``fb`` and ``ff+fb`` are tuned on the simulated plant (not on
   the model; the model is in the ``ff+fb`` feedforward path) with a separate calibration
   reference, by the same core stages the nodes run.
5. **Gain sweep** (offline): ``fb`` and ``ff+fb`` with the same PI, ``fb``'s tuned gains
   scaled by :data:`GAIN_SCALES`, on the same reference: what the feedforward adds at the
   gains a rig would run.
6. **Control** through the graph (``joint_sim`` with the single muscle, ``reference``,
   ``feedforward`` with the trained params file, ``pi_feedback``, ``clutch_scheduler`` as the
   summing junction, ``safety_supervisor``, ``recorder``) on an unseen random stroke
   reference, for ``ff``, ``fb`` and ``ff+fb``; RMS and max error from the bags (from
   ``SETTLE_S`` on), beside the offline loop on the same reference.

``--quick``: a 120 s recording and 12 s runs (else 300 s and 30 s).

``--condition forced`` (:func:`run_forced`) runs the muscle as the real recordings show it
(``config/peano_hasel_14_forced.yaml``): the recording protocol, the trainer once per model
type, ``bench_control``'s robust tuner, ``ff`` and ``ff+fb`` with each type beside ``fb``
(issue 11's criterion ``ff+fb <= min(ff, fb)`` per type); writes ``rig_forced.json`` and
``rig_forced.png``.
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

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros import limits as lim
from hasel_ssm_ros.bench import common
from hasel_ssm_ros.bench.control import oscillation_deg
from hasel_ssm_ros.bench.workflow import bag_run, run_graph, WATCHDOG
from hasel_ssm_ros.control.references import reference_signal, reference_velocity
from hasel_ssm_ros.control.safety import SafetyLimits, SafetyStage, SideCommand
from hasel_ssm_ros.control.stages import FeedbackStage, FeedforwardStage
from hasel_ssm_ros.io.files import package_file, read_yaml
from hasel_ssm_ros.io.params import read_params_yaml
from hasel_ssm_ros.io.plant_files import load_muscle_condition
from hasel_ssm_ros.model.excitation import random_excitation, recording_protocol
from hasel_ssm_ros.model.metrics import nmte
from hasel_ssm_ros.plant.hasel import HaselParams
from hasel_ssm_ros.plant.muscle import SingleMuscle
import numpy as np

PARAMS_FILE = str(package_file('config/peano_hasel_14.yaml'))
"""The published actuator (the source tree's, else the installed share/ copy)."""
FORCED_PARAMS_FILE = str(package_file('config/peano_hasel_14_forced.yaml'))
"""The same actuator as the real recordings show it (issue 25: resonance, hysteresis, creep)."""
CONDITIONS = {'step': PARAMS_FILE, 'forced': FORCED_PARAMS_FILE}
"""``--condition``: the published step's simulator, or the forced recordings' one."""
JOINT_NAME = 'hasel'
"""The muscle's name in the messages."""
T_S_S = lim.T_S_S
DAQ_RATE_HZ = 100.0
"""Rate of the recorded text file (a bench DAQ), in Hz."""
FORCING_KNOT_SPACING_S = 3.0
"""Knot spacing of the random slow forcing in s (the muscle's slow time constant is ~0.2 s)."""
PROTOCOL_KNOT_SPACING_S = 1.0
"""Knot spacing of the recording protocol's random part in s (``bench_recording``'s)."""
REFERENCE_OFFSET_M = 3.0e-3
REFERENCE_AMPLITUDE_M = 2.0e-3
"""The stroke reference: ``3 +- 2 mm``, inside the calibrated image (0-7.9 mm)."""
REFERENCE_KNOT_SPACING_S = 2.5
EMA_ALPHA = 0.2
"""EMA factor of the stroke measurement (the laser sensor is quieter than the encoder)."""
PUBLISHED_STEP = {'V': 5500.0, 'stroke_mm': 5.33, 'rise_s': 0.47}
"""The measured 5.5 kV step of the open PH-HASEL model's actuator."""
RECORD_SEED, REFERENCE_SEED, SIM_SEED, CAL_SEED = 21, 4, 600, 9100
MODES = ('ff', 'fb', 'ff+fb')
GAIN_SCALES = (0.01, 0.03, 0.1, 0.3, 1.0)
"""Fractions of ``fb``'s tuned (minimal-RMS) PI gains of the offline sweep, the same PI for
``fb`` and ``ff+fb``: a rig engineer runs gains below the optimum of a simulated plant."""


def load_params(path: str = PARAMS_FILE) -> HaselParams:
    """Return the actuator's parameters from a YAML of ``HaselParams`` fields."""
    return HaselParams.from_dict(read_yaml(path, 'hasel_params_file') or {})


def make_plant(params: HaselParams, seed: int, rig=None) -> SingleMuscle:
    """Return the simulated muscle at 1 kHz: the ideal rig, or ``rig`` (a ``MuscleRig``)."""
    return SingleMuscle(params, T_s_s=T_S_S, seed=seed, rig=rig)


def step_response(params: HaselParams, V_V: float = PUBLISHED_STEP['V'],
                  duration_s: float = 3.0, rig=None) -> dict:
    """
    Return the final stroke (mm) and the 10-90 % rise time (s) of a voltage step.

    The true stroke of :class:`SingleMuscle` (amplifier and delay included), the final value
    being the mean of the last 0.5 s.
    """
    plant = make_plant(params, 0, rig)
    n = int(round(duration_s / T_S_S))
    s = np.empty(n)
    for k in range(n):
        plant.step(V_V)
        s[k] = plant.stroke_m
    final = float(np.mean(s[-int(0.5 / T_S_S):]))
    t = T_S_S * np.arange(1, n + 1)
    rise = float(t[np.argmax(s >= 0.9 * final)] - t[np.argmax(s >= 0.1 * final)])
    return {'V': V_V, 'stroke_mm': 1e3 * final, 'rise_s': rise}


def record_forced(params: HaselParams, duration_s: float, seed: int = RECORD_SEED,
                  rig=None, protocol: bool = False):
    """
    Force the muscle with a random slow voltage over ``[0, V_max]`` at 1 kHz.

    With ``protocol`` the forcing is the ``excitation`` node's default program, the recording
    protocol (:func:`~hasel_ssm_ros.model.excitation.recording_protocol`: holds, cycles of
    three amplitudes, then random forcing with knots every :data:`PROTOCOL_KNOT_SPACING_S`).

    Returns
    -------
    u_V, s_m : ndarray
        The applied voltage and the measured stroke, decimated to :data:`DAQ_RATE_HZ`.

    """
    if protocol:
        _, u = recording_protocol(duration_s, T_S_S, 0.0, params.V_max_V,
                                  PROTOCOL_KNOT_SPACING_S, seed)
    else:
        _, u = random_excitation(duration_s, T_S_S, 0.0, params.V_max_V,
                                 FORCING_KNOT_SPACING_S, seed=seed, u_start=0.0)
    plant = make_plant(params, seed, rig)
    s = np.empty(u.size)
    for k, v in enumerate(u.tolist()):
        s[k] = plant.step(v)
    every = int(round(1.0 / (DAQ_RATE_HZ * T_S_S)))
    return u[::every], s[::every]


def write_text(path: str, u_V, s_m) -> None:
    """Write ``voltage_V stroke_mm`` rows without a header, as a bench DAQ exports them."""
    with open(path, 'w', encoding='utf-8') as f:
        for v, s in zip(np.asarray(u_V).tolist(), np.asarray(s_m).tolist()):
            f.write(f'{v:.3f} {1e3 * s:.6f}\n')


def _run(cmd, env) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f'{os.path.basename(cmd[2])} failed: {proc.stderr.strip()}')
    return proc


def import_and_train(text_path: str, out: str, domain_id: int,
                     model_types=(None,)) -> dict:
    """
    Run ``import_data`` and the one-shot ``trainer`` on a text file; return what they said.

    The commands are those of the README's "One muscle on a bench" walkthrough.  With
    ``model_types`` other than ``(None,)`` (the trainer's default type) the bag is trained
    once per type (``-p model_type:=...``), each into ``OUT/feedforward_<type>.yaml``, and the
    result is ``{type: what the trainer said}``.
    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    bag = os.path.join(out, 'forced_bag')
    shutil.rmtree(bag, ignore_errors=True)
    imported = _run([sys.executable, '-m', 'hasel_ssm_ros.io.import_data', text_path,
                     '--rate-hz', f'{DAQ_RATE_HZ:g}', '--output-unit', 'mm', '--out', bag],
                    env)
    said = {}
    for model_type in model_types:
        name = 'feedforward.yaml' if model_type is None else f'feedforward_{model_type}.yaml'
        params_yaml = os.path.join(out, name)
        extra = [] if model_type is None else ['-p', f'model_type:={model_type}']
        trained = _run([sys.executable, '-m', 'hasel_ssm_ros.nodes.trainer', '--ros-args',
                        '-p', f'bag:={bag}', '-p', 'one_shot:=true', '-p',
                        f'output_yaml:={params_yaml}', '-p', f'joint_name:={JOINT_NAME}',
                        '-p', 'muscles:=single', '-p', 'output_unit:=m'] + extra, env)
        found = re.search(r'nmte_holdout=([0-9.eE+-]+)', trained.stdout)
        cv = re.search(r'^order: (.*)$', trained.stdout, re.M)
        said[model_type] = {
            'bag': bag, 'params_yaml': params_yaml,
            'import_line': imported.stdout.strip(), 'train_line': trained.stdout.strip(),
            'nmte_holdout': float(found.group(1)) if found else math.nan,
            'order_choice': cv.group(1) if cv else 'fixed'}
    return said[None] if tuple(model_types) == (None,) else said


def stroke_reference(duration_s: float, seed: int, kind: str = 'random') -> np.ndarray:
    """Return a stroke reference in m: ``offset + amplitude * (a unit random signal)``."""
    unit = reference_signal(kind, duration_s, T_S_S, 1.0, seed, REFERENCE_KNOT_SPACING_S)
    return REFERENCE_OFFSET_M + REFERENCE_AMPLITUDE_M * unit


def stroke_rate(duration_s: float, seed: int, kind: str = 'random') -> np.ndarray:
    """Return the analytic rate in m/s of :func:`stroke_reference` (same arguments)."""
    unit = reference_velocity(kind, duration_s, T_S_S, 1.0, seed, REFERENCE_KNOT_SPACING_S)
    return REFERENCE_AMPLITUDE_M * unit


def closed_loop(params: HaselParams, mode: str, model, gains, s_d, seed: int, rig=None,
                s_d_dot=None) -> dict:
    """
    Run the single-muscle loop offline with the nodes' core stages; return the traces.

    ``V_ff = g^-1(s_d)`` (:class:`FeedforwardStage`; a rate-aware or dynamic model also gets
    the reference's rate ``s_d_dot`` in m/s, default 0, and a hysteresis model follows the
    applied voltage), ``V_fb`` from :class:`FeedbackStage` (the muscle is the right side,
    always active), ``V = V_ff + V_fb`` through :class:`SafetyStage` (saturation to [0, V_max],
    slew ``dV_max``), then the plant (``rig``: its ``MuscleRig``, default the ideal one).
    """
    limits = SafetyLimits(theta_min_rad=-0.002, theta_max_rad=0.03)
    safety = SafetyStage(limits)
    ff = FeedforwardStage(model if mode in ('ff', 'ff+fb') else None, limits.V_max_V,
                          output_unit='m', V_lo_V=0.0)
    kp, ki = gains if gains is not None else (0.0, 0.0)
    fb = FeedbackStage(kp, ki, T_S_S, EMA_ALPHA, limits.V_max_V, limits.dV_max_V)
    use_fb = mode in ('fb', 'ff+fb')
    plant = make_plant(params, seed, rig)
    y = plant.measure()
    rates = np.zeros(len(s_d)) if s_d_dot is None else np.asarray(s_d_dot, dtype=float)
    v_prev = 0.0
    n = len(s_d)
    out = {k: np.zeros(n) for k in ('s_d', 's', 'V_ff', 'V_fb', 'V')}
    tripped = False
    for k, (target, rate) in enumerate(zip(np.asarray(s_d).tolist(), rates.tolist())):
        s_f = fb.filter_measurement(y)
        v_ff = ff.compute(target, rate)
        v_fb = fb.update(target, s_f, v_ff, 1, False, v_prev) if use_fb else 0.0
        res = safety.apply(SideCommand(v_ff + v_fb, 0.0, 1, 0), y)
        tripped = tripped or res.fault is not None
        v_prev = res.command.V_right_V
        ff.observe_applied(v_prev)          # a hysteresis model follows the applied voltage
        out['s_d'][k], out['s'][k], out['V_ff'][k], out['V_fb'][k], out['V'][k] = (
            target, y, v_ff, v_fb, v_prev)
        y = plant.step(v_prev)
    out['tripped'] = tripped
    return out


SETTLE_S = 1.0
"""Errors are scored from this time on: the muscle starts at rest, 1-5 mm below the target."""


def score(run) -> dict:
    """Return RMS and max tracking error in mm (from ``SETTLE_S``) and the mean kV of a run."""
    k0 = int(round(SETTLE_S / T_S_S))
    e = (np.asarray(run['s_d']) - np.asarray(run['s']))[k0:]
    return {'rms_mm': float(1e3 * np.sqrt(np.mean(e ** 2))),
            'max_mm': float(1e3 * np.max(np.abs(e))),
            'V_mean_kV': float(np.mean(run['V'][k0:]) / 1e3), 'tripped': bool(run['tripped'])}


def tune_gains(params: HaselParams, mode: str, model, s_d, seed: int, quick: bool = False):
    """
    Tune ``(kp_V_per_m, ki_V_per_m_s)`` for minimal RMS error on a calibration reference.

    A log grid (kp 10^5..10^7 V/m, ki 10^6..10^8.5 V/(m s)) and Nelder-Mead in ``log10``;
    a run that trips costs 10^3 mm.
    """
    def cost_of(gains):
        s = score(closed_loop(params, mode, model, gains, s_d, seed))
        return 1e3 if s['tripped'] else s['rms_mm']

    gains, cost, _ = common.tune_pi(cost_of, (5.0, 7.0), (6.0, 8.5), quick, fatol=1e-4)
    return gains, cost


def _single(params: dict) -> dict:
    """Return a node's parameters with the single-muscle layout's shared ones."""
    return dict(params, joint_name=JOINT_NAME, muscles=itf.SINGLE, output_unit='m')


def graph_nodes(mode: str, bag: str, params_yaml: str, gains, run_s: float,
                hasel_params_file: str = PARAMS_FILE) -> list:
    """Return the bringup node list of one control run through the graph."""
    nodes = [
        {'executable': 'joint_sim', 'parameters': _single({
            'seed': SIM_SEED, 'hasel_params_file': hasel_params_file})},
        {'executable': 'reference', 'parameters': _single({
            'kind': 'random', 'seed': REFERENCE_SEED, 'duration_s': run_s + 10.0,
            'offset_m': REFERENCE_OFFSET_M, 'amplitude_m': REFERENCE_AMPLITUDE_M,
            'knot_spacing_s': REFERENCE_KNOT_SPACING_S})},
        {'executable': 'clutch_scheduler', 'parameters': _single({'mode': mode})},
        {'executable': 'safety_supervisor', 'parameters': _single(dict(
            WATCHDOG, s_min_m=-0.002, s_max_m=0.03))},
        {'executable': 'recorder', 'parameters': _single({'bag': bag, 'mode': mode})},
    ]
    if mode in ('ff', 'ff+fb'):
        nodes.append({'executable': 'feedforward', 'params_file': params_yaml,
                      'parameters': _single({})})
    if mode in ('fb', 'ff+fb'):
        kp, ki = gains[mode]
        nodes.append({'executable': 'pi_feedback', 'parameters': _single({
            'mode': mode, 'kp': kp, 'ki': ki, 'ema_alpha': EMA_ALPHA})})
    return nodes


def graph_trace(bag: str, n_max: int) -> dict:
    """Return a run's bag as :func:`closed_loop`'s traces, at most ``n_max`` samples."""
    got = bag_run(bag)
    n = min(len(got['theta']), n_max)
    return {'s_d': got['theta_d'][:n], 's': got['theta'][:n], 'V': got['V_right'][:n],
            'V_ff': got['V_ff'][:n], 'V_fb': got['V_fb'][:n], 'tripped': False}


def run(out: str, quick: bool = False, domain_id: int = 44, layout: str = 'composed',
        graph: bool = True):
    """
    Run the whole bench; return ``(summary, rows, traces)``.

    Parameters
    ----------
    out : str
        Output folder (text file, bag, params file, runs, JSON, PNG).
    quick : bool, optional
        Short recording and runs.
    domain_id : int, optional
        ROS domain of the trainer and the graphs.
    layout : str, optional
        'composed', 'fused' or 'isolated' (bringup).
    graph : bool, optional
        Also run the three controllers through the ROS graph (else offline only).

    """
    record_s = 120.0 if quick else 300.0
    run_s = 12.0 if quick else 30.0
    os.makedirs(out, exist_ok=True)
    params = load_params()
    timing = {}
    t0 = time.monotonic()
    step = step_response(params)
    u, s = record_forced(params, record_s)
    text_path = os.path.join(out, 'forced.txt')
    write_text(text_path, u, s)
    timing['record'] = time.monotonic() - t0
    t0 = time.monotonic()
    trained = import_and_train(text_path, out, domain_id)
    timing['import_train'] = time.monotonic() - t0
    model = read_params_yaml(trained['params_yaml'], 'feedforward')
    lowest = float(np.min(s))
    summary = {
        'step': step, 'published_step': PUBLISHED_STEP, 'record_s': record_s, 'run_s': run_s,
        'daq_rate_hz': DAQ_RATE_HZ, 'order': model.order, 'order_choice':
            trained['order_choice'], 'nmte_holdout': trained['nmte_holdout'],
        'u_range_V': [model.u_min, model.u_max], 'lowest_stroke_mm': 1e3 * lowest,
        'inverse_of_lowest_stroke_V': float(model.inverse(lowest)),
        'inverse_of_zero_V': float(model.inverse(0.0)),
        'import_line': trained['import_line'], 'train_line': trained['train_line'],
        'model': model.to_dict(), 'layout': layout}
    t0 = time.monotonic()
    cal = stroke_reference(20.0, CAL_SEED, 'calibration')
    gains = {m: tune_gains(params, m, model, cal, 77, quick=quick)[0] for m in ('fb', 'ff+fb')}
    summary['gains'] = {m: {'kp_V_per_m': g[0], 'ki_V_per_m_s': g[1]} for m, g in gains.items()}
    timing['tune'] = time.monotonic() - t0
    s_ref = stroke_reference(run_s + 10.0, REFERENCE_SEED)[:int(round(run_s / T_S_S))]
    rows, traces = [], {}
    for mode in MODES:
        off = closed_loop(params, mode, model, gains.get(mode), s_ref, SIM_SEED)
        row = {'controller': mode, 'offline': score(off)}
        traces[mode] = off
        if graph:
            bag = os.path.join(out, f'run_{mode}')
            shutil.rmtree(bag, ignore_errors=True)
            timing[f'run_{mode}'] = run_graph(graph_nodes(mode, bag, trained['params_yaml'],
                                                          gains, run_s),
                                              layout, run_s, domain_id)
            g = graph_trace(bag, s_ref.size)
            row['graph'] = score(g)
            row['samples'] = len(g['s'])
            traces[mode] = g
        rows.append(row)
    t0 = time.monotonic()
    sweep = []
    for scale in GAIN_SCALES:
        entry = {'scale': scale}
        kp, ki = gains['fb']   # the same PI in both: what the feedforward adds at equal gains
        for mode in ('fb', 'ff+fb'):
            entry[mode] = score(closed_loop(params, mode, model, (scale * kp, scale * ki), s_ref,
                                            SIM_SEED))['rms_mm']
        sweep.append(entry)
    timing['sweep'] = time.monotonic() - t0
    summary['gain_sweep'] = sweep
    summary['wall_time_s'] = timing
    summary['nmte_check'] = float(nmte(s, model.predict(u)))
    return summary, rows, traces


FORCED_MODEL_TYPES = ('slow_manifold', 'rate_aware', 'hysteresis', 'hysteresis_dynamic')
"""The model types of the forced condition, each trained by the ``trainer`` on the same bag."""
CHECK_DRIFT_GAINS = (0.9, 1.1)
"""Stroke gains of the tuner's check plants: the forced muscle recorded on another day
(issue 25's drift), +-10 %, with the same model: the mismatch is part of the check."""
ROBUST = {'rms_factor': 1.25, 'osc_factor': 2.0, 'osc_floor': 0.01}
"""The robust tuner's criterion (:func:`hasel_ssm_ros.bench.common.loop_is_robust`),
bench_control's with the oscillation floor in mm (the laser's 1 um noise alone gives ~0.001 mm)."""
FORCED_LOG_KP, FORCED_LOG_KI = (4.0, 7.0), (6.0, 8.5)
"""``log10`` ranges of the robust tuner's grid (V/m, V/(m s)): a decade lower in ``kp`` than
:func:`tune_gains`'s, where the quick run's tuned ``kp`` sat on the lower edge (1e5 V/m: the
resonating load wants a low proportional gain)."""
FORCED_SEEDS = (4, 5, 6)
"""Reference seeds of the forced condition's offline runs (``--quick``: the first)."""


def check_plants(params: HaselParams, rig) -> list:
    """Return ``[(params, rig)]`` and the check plants of :data:`CHECK_DRIFT_GAINS`."""
    return [(params, rig)] + [(params, replace(rig, drift_gain=rig.drift_gain * g))
                              for g in CHECK_DRIFT_GAINS]


def tune_robust(plants, mode: str, model, s_d, s_d_dot, quick: bool = False):
    """
    Tune ``(kp_V_per_m, ki_V_per_m_s)`` with ``bench_control``'s robust tuner.

    Minimal RMS error on ``plants[0]`` (a ``(HaselParams, MuscleRig)`` pair) on the
    calibration reference ``s_d`` (rate ``s_d_dot``), admissible only if the loop stays stable
    and calm with the gains doubled on every plant (:data:`ROBUST`,
    :func:`hasel_ssm_ros.bench.common.tune_pi_robust`) over :data:`FORCED_LOG_KP` and
    :data:`FORCED_LOG_KI`.

    Returns
    -------
    gains : tuple of float
        ``(kp, ki)``.
    tuning : dict
        The gains, the calibration RMS (mm), the runs spent and whether robust.

    """
    k0 = int(round(SETTLE_S / T_S_S))

    def evaluate(gains, k):
        params, rig = plants[k]
        run = closed_loop(params, mode, model, gains, s_d, 77, rig, s_d_dot)
        e_mm = 1e3 * (np.asarray(run['s_d']) - np.asarray(run['s']))[k0:]
        sc = score(run)
        # bench_control's oscillation measure (the error minus its 0.2 s moving average), in mm
        return {'rms': sc['rms_mm'], 'osc': oscillation_deg(e_mm), 'tripped': sc['tripped']}

    gains, cost, n, robust = common.tune_pi_robust(evaluate, FORCED_LOG_KP, FORCED_LOG_KI,
                                                   len(plants), quick, fatol=1e-4, **ROBUST)
    return gains, {'kp_V_per_m': gains[0], 'ki_V_per_m_s': gains[1],
                   'calibration_rms_mm': cost, 'tuning_runs': n, 'robust': robust}


def forced_verdicts(means: dict) -> dict:
    """
    Return per model type whether ``ff+fb <= min(ff, fb)`` (issue 11's criterion) and by how much.

    Parameters
    ----------
    means : dict
        ``{'fb': rms, '<type>': {'ff': rms, 'ff+fb': rms}}``: mean RMS errors in mm.

    """
    out = {}
    for name, m in means.items():
        if name == 'fb':
            continue
        best_alone = min(m['ff'], means['fb'])
        out[name] = {'ff+fb_mm': m['ff+fb'], 'min_ff_fb_mm': best_alone,
                     'margin': 1.0 - m['ff+fb'] / best_alone,
                     'holds': bool(m['ff+fb'] <= best_alone)}
    return out


def run_forced(out: str, quick: bool = False, domain_id: int = 44, layout: str = 'composed',
               graph: bool = True, model_types=FORCED_MODEL_TYPES, record_s=None, run_s=None,
               cal_s=None):
    """
    Run the forced condition (``config/peano_hasel_14_forced.yaml``); return the results.

    Returns ``(summary, rows, traces)``.

    The muscle as the real recordings show it (resonance, film hysteresis, creep): the
    recording protocol (the ``excitation`` node's default program) over 0-8 kV, as a text
    file, imported and trained once per :data:`FORCED_MODEL_TYPES`; ``fb``'s and each type's
    ``ff+fb`` gains tuned robustly (:func:`tune_robust`, check plants of
    :data:`CHECK_DRIFT_GAINS`); ``fb``, then ``ff`` and ``ff+fb`` with each type, offline on
    the references of :data:`FORCED_SEEDS`; through the graph (reference seed
    :data:`REFERENCE_SEED`) ``fb``, and ``ff`` and ``ff+fb`` with the type whose ``ff+fb`` is
    best offline and with the one whose ``ff`` is.

    Parameters
    ----------
    out, quick, domain_id, layout, graph
        As :func:`run`.
    model_types : sequence of str, optional
        The types trained and run (default all of :data:`FORCED_MODEL_TYPES`).
    record_s, run_s, cal_s : float, optional
        Lengths in s of the recording (300, quick 120), of each run (30, quick 12) and of the
        calibration reference (20, quick 12).

    """
    record_s = (120.0 if quick else 300.0) if record_s is None else float(record_s)
    run_s = (12.0 if quick else 30.0) if run_s is None else float(run_s)
    cal_s = (12.0 if quick else 20.0) if cal_s is None else float(cal_s)
    seeds = FORCED_SEEDS[:1] if quick else FORCED_SEEDS
    os.makedirs(out, exist_ok=True)
    params, rig = load_muscle_condition(FORCED_PARAMS_FILE)
    timing = {}
    t0 = time.monotonic()
    step = step_response(params, rig=rig)
    u, s = record_forced(params, record_s, RECORD_SEED, rig, protocol=True)
    text_path = os.path.join(out, 'forced.txt')
    write_text(text_path, u, s)
    timing['record'] = time.monotonic() - t0
    t0 = time.monotonic()
    trained = import_and_train(text_path, out, domain_id, tuple(model_types))
    timing['import_train'] = time.monotonic() - t0
    models = {name: read_params_yaml(t['params_yaml'], 'feedforward')
              for name, t in trained.items()}
    t0 = time.monotonic()
    plants = check_plants(params, rig)
    cal = stroke_reference(cal_s, CAL_SEED, 'calibration')
    cal_rate = stroke_rate(cal_s, CAL_SEED, 'calibration')
    gains, tuning = {}, {}
    gains['fb'], tuning['fb'] = tune_robust(plants, 'fb', None, cal, cal_rate, quick)
    for name, model in models.items():
        gains[name], tuning[name] = tune_robust(plants, 'ff+fb', model, cal, cal_rate, quick)
    timing['tune'] = time.monotonic() - t0
    t0 = time.monotonic()
    n = int(round(run_s / T_S_S))
    rows, traces = [], {}
    for seed in seeds:
        s_ref = stroke_reference(run_s + 10.0, seed)[:n]
        rate = stroke_rate(run_s + 10.0, seed)[:n]
        jobs = [('fb', None)] + [(mode, name) for name in models for mode in ('ff', 'ff+fb')]
        for mode, name in jobs:
            run = closed_loop(params, mode, models.get(name), gains[name or 'fb'] if
                              mode != 'ff' else None, s_ref, SIM_SEED, rig, rate)
            rows.append({'controller': mode, 'model_type': name or '', 'seed': seed,
                         'offline': score(run)})
            if seed == seeds[0]:
                traces[(mode, name)] = run
    timing['offline'] = time.monotonic() - t0
    means = {'fb': float(np.mean([r['offline']['rms_mm'] for r in rows
                                  if r['controller'] == 'fb']))}
    for name in models:
        means[name] = {mode: float(np.mean([r['offline']['rms_mm'] for r in rows
                                            if r['controller'] == mode
                                            and r['model_type'] == name]))
                       for mode in ('ff', 'ff+fb')}
    best = min(models, key=lambda name: means[name]['ff+fb'])
    best_ff = min(models, key=lambda name: means[name]['ff'])
    graph_rows = []
    if graph:
        s_ref = stroke_reference(run_s + 10.0, REFERENCE_SEED)[:n]
        jobs = [('fb', None)] + [(mode, name) for name in dict.fromkeys((best, best_ff))
                                 for mode in ('ff', 'ff+fb')]
        for mode, name in jobs:
            tag = mode if name is None else f'{mode}_{name}'
            bag = os.path.join(out, f'run_{tag}')
            shutil.rmtree(bag, ignore_errors=True)
            yaml_path = trained[name]['params_yaml'] if name else ''
            timing[f'run_{tag}'] = run_graph(
                graph_nodes(mode, bag, yaml_path, {'fb': gains['fb'], 'ff+fb': gains.get(name)},
                            run_s, FORCED_PARAMS_FILE), layout, run_s, domain_id)
            g = graph_trace(bag, s_ref.size)
            graph_rows.append({'controller': mode, 'model_type': name or '',
                               'graph': score(g), 'samples': len(g['s'])})
    summary = {
        'condition': 'forced', 'params_file': os.path.basename(FORCED_PARAMS_FILE),
        'step': step, 'record_s': record_s, 'run_s': run_s, 'cal_s': cal_s,
        'seeds': list(seeds), 'daq_rate_hz': DAQ_RATE_HZ, 'layout': layout,
        'trained': {name: {'nmte_holdout': t['nmte_holdout'], 'order': models[name].order,
                           'order_choice': t['order_choice'], 'train_line': t['train_line']}
                    for name, t in trained.items()},
        'import_line': next(iter(trained.values()))['import_line'],
        'tuning': tuning, 'means_mm': means, 'verdicts': forced_verdicts(means),
        'best_ff+fb': best, 'best_ff': best_ff, 'graph': graph_rows, 'wall_time_s': timing}
    return summary, rows, traces


def print_forced(summary) -> None:
    """Print the forced condition's figures (:func:`run_forced`'s summary)."""
    st = summary['step']
    print(f'forced condition ({summary["params_file"]}): 5.5 kV step from rest '
          f'{st["stroke_mm"]:.2f} mm, 10-90 % rise {1e3 * st["rise_s"]:.0f} ms')
    print(f'recorded {summary["record_s"]:.0f} s of the recording protocol at '
          f'{summary["daq_rate_hz"]:.0f} Hz -> {summary["import_line"]}')
    tu, means = summary['tuning'], summary['means_mm']
    print(f'fb alone: {means["fb"]:.4f} mm (kp {tu["fb"]["kp_V_per_m"]:.3g} V/m, ki '
          f'{tu["fb"]["ki_V_per_m_s"]:.3g} V/(m s), robust {tu["fb"]["robust"]})')
    print(f'offline RMS |e| in mm, mean over reference seeds {summary["seeds"]} '
          f'({summary["run_s"]:g} s each, from {SETTLE_S:g} s on); gains tuned robustly on the '
          f'{summary["cal_s"]:g} s calibration reference, checked with the stroke gain x '
          f'{", ".join(f"{g:g}" for g in CHECK_DRIFT_GAINS)}')
    print(f'{"model_type":<20}{"order":>6}{"NMTE held out":>15}{"ff":>9}{"ff+fb":>9}'
          f'{"fb":>9}  ff+fb <= min(ff, fb)   ff+fb gains kp V/m, ki V/(m s)')
    for name, v in summary['verdicts'].items():
        tr, t = summary['trained'][name], tu[name]
        print(f'{name:<20}{tr["order"]:>6}{100 * tr["nmte_holdout"]:>13.2f} %'
              f'{means[name]["ff"]:>9.4f}{means[name]["ff+fb"]:>9.4f}{means["fb"]:>9.4f}  '
              f'{"holds" if v["holds"] else "FAILS":<5} ({100 * v["margin"]:+5.1f} %)'
              f'        {t["kp_V_per_m"]:.3g}, {t["ki_V_per_m_s"]:.3g}'
              f'{"" if t["robust"] else " (none robust)"}')
    if summary['graph']:
        print(f'through the graph ({summary["layout"]}, reference seed {REFERENCE_SEED}; the '
              f'best ff+fb offline: {summary["best_ff+fb"]}, the best ff: '
              f'{summary["best_ff"]}):')
        for r in summary['graph']:
            who = f'{r["controller"]} {r["model_type"]}'.strip()
            print(f'  {who:<26} RMS {r["graph"]["rms_mm"]:.4f} mm, max '
                  f'{r["graph"]["max_mm"]:.4f} mm, mean {r["graph"]["V_mean_kV"]:.2f} kV, '
                  f'{r["samples"]} samples')
    print('wall time: ' + ', '.join(f'{k} {v:.0f} s' for k, v in summary['wall_time_s'].items()))


def plot_forced(summary, traces, path: str) -> None:
    """Draw, for the first seed, the best type's runs and every type's RMS errors."""
    plt = common.pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(14, 5), gridspec_kw={'width_ratios': [2, 1]})
    best = summary['best_ff+fb']
    first = traces[('fb', None)]
    t = T_S_S * np.arange(len(first['s']))
    ax[0].plot(t, 1e3 * np.asarray(first['s_d']), 'k--', lw=1.2, label='target')
    for (mode, name), colour in ((('fb', None), 'tab:red'), (('ff', best), 'tab:orange'),
                                 (('ff+fb', best), 'tab:green')):
        ax[0].plot(t, 1e3 * np.asarray(traces[(mode, name)]['s']), color=colour, lw=0.9,
                   label=mode if name is None else f'{mode} ({name})')
    ax[0].set(xlabel='t [s]', ylabel='stroke s [mm]',
              title='the forced condition tracking a stroke reference (offline)')
    ax[0].legend(fontsize=8)
    names = list(summary['verdicts'])
    x = np.arange(len(names))
    means = summary['means_mm']
    ax[1].bar(x - 0.2, [means[n]['ff'] for n in names], 0.4, label='ff', color='tab:orange')
    ax[1].bar(x + 0.2, [means[n]['ff+fb'] for n in names], 0.4, label='ff+fb',
              color='tab:green')
    ax[1].axhline(means['fb'], color='tab:red', lw=1.0, label='fb')
    ax[1].set_xticks(x, [n.replace('_', '\n') for n in names], fontsize=8)
    ax[1].set(ylabel='RMS error [mm]', title='per model type')
    ax[1].legend(fontsize=8)
    common.save_figure(fig, path, dpi=100)


def print_table(summary, rows) -> None:
    """Print the bench's figures (``run``'s results)."""
    st, pub = summary['step'], summary['published_step']
    print(f'step {st["V"] / 1e3:.1f} kV: final stroke {st["stroke_mm"]:.2f} mm (published '
          f'{pub["stroke_mm"]:.2f}, {100 * (st["stroke_mm"] / pub["stroke_mm"] - 1):+.1f} %), '
          f'10-90 % rise {1e3 * st["rise_s"]:.0f} ms (published {1e3 * pub["rise_s"]:.0f}, '
          f'{100 * (st["rise_s"] / pub["rise_s"] - 1):+.1f} %)')
    print(f'recorded {summary["record_s"]:.0f} s at {summary["daq_rate_hz"]:.0f} Hz -> '
          f'{summary["import_line"]}')
    print(f'trainer: order {summary["order"]} ({summary["order_choice"]})')
    lo, hi = summary['u_range_V']
    print(f'held-out NMTE {100 * summary["nmte_holdout"]:.2f} %; calibrated range '
          f'[{lo:.0f}, {hi:.0f}] V; inverse of the lowest stroke '
          f'({summary["lowest_stroke_mm"]:.3f} mm) {summary["inverse_of_lowest_stroke_V"]:.0f} V, '
          f'of 0 mm {summary["inverse_of_zero_V"]:.0f} V (V_min 0 V)')
    g = summary['gains']
    print('gains (tuned on the simulated plant): ' + '; '.join(
        f'{m} kp {v["kp_V_per_m"]:.3g} V/m, ki {v["ki_V_per_m_s"]:.3g} V/(m s)'
        for m, v in g.items()))
    graph = 'graph' in rows[0]
    print(f'{"controller":<11}' + (f'{"graph RMS mm":>13}{"graph max":>10}' if graph else '')
          + f'{"offline RMS":>12}{"offline max":>12}{"mean kV":>9}')
    for r in rows:
        o = r['offline']
        line = f'{r["controller"]:<11}'
        if graph:
            line += f'{r["graph"]["rms_mm"]:>13.3f}{r["graph"]["max_mm"]:>10.3f}'
        print(line + f'{o["rms_mm"]:>12.3f}{o["max_mm"]:>12.3f}'
              f'{(r["graph"] if graph else o)["V_mean_kV"]:>9.2f}')
    key = 'graph' if graph else 'offline'
    order = [r['controller'] for r in sorted(rows, key=lambda r: r[key]['rms_mm'])]
    print(f'ranking by RMS ({key}): {" < ".join(order)}')
    ff = next(r['offline']['rms_mm'] for r in rows if r['controller'] == 'ff')
    print("offline RMS mm with fb's tuned PI gains scaled, the same PI in both "
          f'(ff alone: {ff:.4f}):')
    print('gain scale  ' + ''.join(f'{e["scale"]:>9g}' for e in summary['gain_sweep']))
    for mode in ('fb', 'ff+fb'):
        print(f'{mode:<12}' + ''.join(f'{e[mode]:>9.4f}' for e in summary['gain_sweep']))
    print('wall time: ' + ', '.join(f'{k} {v:.0f} s' for k, v in summary['wall_time_s'].items()))


def plot(traces, sweep, path: str) -> None:
    """Draw the stroke target and the three runs, the ff+fb voltage split, the gain sweep."""
    plt = common.pyplot()
    fig = plt.figure(figsize=(14, 7))
    grid = fig.add_gridspec(2, 3)
    ax = [fig.add_subplot(grid[0, :2])]
    ax.append(fig.add_subplot(grid[1, :2], sharex=ax[0]))
    sw = fig.add_subplot(grid[:, 2])
    for mode, colour in (('fb', 'tab:red'), ('ff+fb', 'tab:green')):
        sw.loglog([e['scale'] for e in sweep], [e[mode] for e in sweep], 'o-', color=colour,
                  label=mode)
    sw.set(xlabel='PI gains / tuned gains', ylabel='RMS error [mm] (offline)',
           title='gain sweep')
    sw.legend(fontsize=8)
    first = traces['ff+fb']
    t = T_S_S * np.arange(len(first['s']))
    ax[0].plot(t, 1e3 * np.asarray(first['s_d']), 'k--', lw=1.2, label='target')
    for mode, colour in (('fb', 'tab:red'), ('ff', 'tab:orange'), ('ff+fb', 'tab:green')):
        tr = traces[mode]
        ax[0].plot(T_S_S * np.arange(len(tr['s'])), 1e3 * np.asarray(tr['s']), color=colour,
                   lw=0.9, label=mode)
    ax[0].set(ylabel='stroke s [mm]', title='one Peano-HASEL tracking a stroke reference')
    ax[0].legend(fontsize=8)
    common.plot_command_split(ax[1], t, first['V_ff'], first['V_fb'], first['V'], 'applied V')
    common.save_figure(fig, path, dpi=100)


def main(argv=None) -> int:
    """Run the bench from the command line (``argv``: default ``sys.argv[1:]``)."""
    parser = common.parser(__doc__, 'results/rig', 'output folder',
                           'a 120 s recording and 12 s runs')
    parser.add_argument('--domain-id', type=int, default=44, help='ROS_DOMAIN_ID to use')
    parser.add_argument('--layout', choices=('composed', 'isolated', 'fused'),
                        default='composed')
    parser.add_argument('--offline-only', action='store_true',
                        help='skip the runs through the ROS graph')
    parser.add_argument('--condition', choices=tuple(CONDITIONS), default='step',
                        help="the simulated muscle: 'step' (config/peano_hasel_14.yaml, the "
                        "published step) or 'forced' (config/peano_hasel_14_forced.yaml, as "
                        'the real recordings show it: every model type, the robust tuner)')
    parser.add_argument('--record-only', action='store_true',
                        help='only write OUT/forced.txt (the simulated bench file) and stop')
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    if args.record_only:
        os.makedirs(args.out, exist_ok=True)
        if args.condition == 'forced':      # the forced condition's muscle and protocol
            params, forced_rig = load_muscle_condition(FORCED_PARAMS_FILE)
            u, s = record_forced(params, 120.0 if args.quick else 300.0, RECORD_SEED,
                                 forced_rig, protocol=True)
        else:
            u, s = record_forced(load_params(), 120.0 if args.quick else 300.0)
        path = os.path.join(args.out, 'forced.txt')
        write_text(path, u, s)
        print(f'wrote {path}: {u.size} rows of voltage_V stroke_mm at {DAQ_RATE_HZ:g} Hz')
        return 0
    try:
        if args.condition == 'forced':
            summary, rows, traces = run_forced(args.out, args.quick, args.domain_id,
                                               args.layout, graph=not args.offline_only)
            print_forced(summary)
            common.write_results(args.out, 'rig_forced', {'summary': summary, 'rows': rows},
                                 lambda path: plot_forced(summary, traces, path), t0)
            return 0
        summary, rows, traces = run(args.out, args.quick, args.domain_id, args.layout,
                                    graph=not args.offline_only)
    except (RuntimeError, ValueError) as exc:
        print(f'bench_rig: {" ".join(str(exc).split())}', file=sys.stderr)
        return 1
    print_table(summary, rows)
    common.write_results(args.out, 'rig', {'summary': summary, 'rows': rows},
                         lambda path: plot(traces, summary['gain_sweep'], path), t0)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
