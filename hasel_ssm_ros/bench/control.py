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
Three-controller benchmark on the simulated antagonistic joint (paper Section control_section).

The paper's protocol, offline, with the same core code the ROS nodes run:

1. record three forced-response trajectories (random slow signed voltage through the clutch
   scheduler and the safety stage, ``open_loop`` mode) and fit the 7th-order SM
   ``theta = g(u)``; report its NMTE on a held-out forced trajectory (paper: 8.13 %), and the
   Supplementary comparison with RBF, a tanh network and an RBF network on that trajectory;
2. tune the PI gains separately for 'fb' and 'ff+fb' on the simulated plant (variant 0, the
   trained SM in the feedforward path) and a short calibration reference of its own (a log
   grid, then Nelder-Mead, minimising the RMS error under the same limits), robustly: with
   the gains doubled the loop must stay stable and calm on variant 0 and on +-10 % check
   variants (:func:`tune_gains`); hold them fixed for every variant;
3. run 'ff', 'fb' and 'ff+fb' on distinct randomized references under identical limits and
   clutch scheduling, for several seeds and plant variants (each with its own SM), and the
   three controllers with the gains scaled 0.05-1x (the gain-scale sweep);
4. report RMS and max ``|e|`` (deg, from the encoder reading, as on the rig), the effort
   ``|u_right| + |u_left|`` (kV; mean and RMS) and, for 'ff+fb', the ``V_ff`` / ``V_fb``
   contributions (kV; mean ``|.|`` and RMS).

The plant is the nominal joint with the amplifier's current limit, source-only discharge
and voltage play (``--no-rig-effects`` removes them; ``--plant lightly_damped`` sets the link
to damping ratio 0.1).  Prints fb against ff without forcing an order, and issue 12's
criterion B (ff+fb <= min(ff, fb) in the mean and on >= 80 % of runs, ff/(ff+fb) >= 1.2) as
PASS or FAIL.

Writes ``DIR/control.json`` (one row per controller, seed and variant), ``DIR/
control_summary.json`` (models, gains, aggregates, ratios, criterion, gain sweep, simulator
speed), ``DIR/control.png``, ``DIR/control_gain_scale.json`` and ``DIR/
control_gain_scale.png`` (RMS of ff, fb, ff+fb against the gain scale).  Run: ``bench_control
--out results/`` (``--quick``: fewer seeds, shorter references, two variants, a coarse
tuning, about 1.5 min).
"""

from __future__ import annotations

from dataclasses import replace
import math
import os
import time

from hasel_ssm_ros import limits as lim
from hasel_ssm_ros.bench import common
from hasel_ssm_ros.control.pipeline import ControllerConfig, ControlPipeline
from hasel_ssm_ros.control.references import reference_signal
from hasel_ssm_ros.control.safety import SafetyLimits
from hasel_ssm_ros.control.scheduler import SchedulerParams
from hasel_ssm_ros.model.alternatives import MlpRegressor, RbfNetworkRegressor, RbfRegressor
from hasel_ssm_ros.model.excitation import random_excitation
from hasel_ssm_ros.model.metrics import nmte
from hasel_ssm_ros.model.slow_manifold import SlowManifold
from hasel_ssm_ros.plant.joint import AntagonisticJoint, JointParams
import numpy as np

T_S_S = lim.T_S_S
"""Control period in s (1 kHz, as in the paper; :data:`hasel_ssm_ros.limits.T_S_S`)."""
LIMITS = SafetyLimits(V_min_V=lim.V_MIN_V, V_max_V=lim.V_MAX_V, dV_max_V=lim.DV_MAX_V,
                      theta_min_rad=lim.THETA_MIN_RAD, theta_max_rad=lim.THETA_MAX_RAD)
"""
Identical limits for every controller, those of the node graph (:mod:`hasel_ssm_ros.limits`):
0..8 kV, +-69 deg, and a slew bound of 20 V per sample (20 kV/s).  The paper tunes ``dV_max``
"to limit abrupt command changes that can cause overshoot"; 20 V is the peak feedforward rate
on this reference family (about 17 V per sample where ``V_ff`` crosses the muscles' dead band)
rounded up, so it never limits the feedforward but does limit fast feedback chatter.
``--dv-max`` changes it.
"""
SCHEDULER = SchedulerParams(tau_eng_s=0.03, tau_ramp_s=0.05, tau_cool_s=0.1, T_s_s=T_S_S)
"""Clutch timing: tau_eng 30 ms (~4 clutch time constants), tau_ramp 50 ms, tau_cool 100 ms."""
BASE = ControllerConfig(mode='open_loop', ema_alpha=0.05, T_s_s=T_S_S, eps_V=300.0,
                        eps_theta_rad=math.radians(0.5), scheduler=SCHEDULER, limits=LIMITS)
"""Settings shared by all runs: EMA alpha 0.05 (the paper's "small alpha"), dead zones 300 V
and 0.5 deg."""
REFERENCE_AMPLITUDE_RAD = math.radians(30.0)
"""Randomized references stay within +-30 deg (the joint reaches ~+-40 deg at 8 kV)."""
REFERENCE_KNOT_SPACING_S = 2.5
"""Random reference knots every 2.5 s (slow against the joint's ~0.2 s settling)."""
FORCING_KNOT_SPACING_S = 2.0
"""Random forcing knots every 2 s for the forced-response recordings."""

PAPER = {
    'rms_deg': {'ff+fb': 2.38, 'ff': 3.63, 'fb': 7.63},
    'max_deg': {'ff+fb': 10.41, 'ff': 16.67, 'fb': 26.00},
    'nmte_sm': 0.0813,
    'ratio_fb_over_ffb': 7.63 / 2.38,
    'ratio_ff_over_ffb': 3.63 / 2.38,
    'ff_contribution': {'mean': 1.47, 'rms': 1.77},
    'fb_contribution': {'mean': 1.21, 'rms': 1.32},
}
"""The paper's hardware results (its effort values are in the amplifiers' command volts)."""

CONTROLLERS = ('ff', 'fb', 'ff+fb')


def record_forced(params: JointParams, duration_s: float, seed: int, base=None):
    """
    Record one forced-response trajectory of the simulated joint.

    A random PCHIP voltage in ``[-V_max, V_max]`` (knots every ``FORCING_KNOT_SPACING_S``,
    starting at 0) goes through the scheduler and the safety stage (``open_loop`` mode); the
    applied signed input ``u = V_right - V_left`` and the encoder reading are recorded.

    Parameters
    ----------
    params : JointParams
        The plant.
    duration_s : float
        Length in s.
    seed : int
        Seed of the forcing and of the encoder noise.
    base : ControllerConfig, optional
        Shared settings (default :data:`BASE`).

    Returns
    -------
    tuple of ndarray
        ``(u_V, theta_meas_rad)`` sample by sample (the angle after the input was held).

    """
    base = BASE if base is None else base
    v_max = base.limits.V_max_V
    _, u_cmd = random_excitation(duration_s, T_S_S, -v_max, v_max, FORCING_KNOT_SPACING_S,
                                 seed=seed, u_start=0.0)
    joint = AntagonisticJoint(params, seed=seed + 1000)
    pipe = ControlPipeline(base)
    theta = joint.measure()
    u_applied = np.empty(u_cmd.size)
    theta_out = np.empty(u_cmd.size)
    step, jstep = pipe.step, joint.step
    for k, u in enumerate(u_cmd.tolist()):
        r = step(0.0, theta, u)
        theta = jstep(r.V_right_V, r.V_left_V, r.clutch_right, r.clutch_left)
        u_applied[k] = r.V_right_V - r.V_left_V
        theta_out[k] = theta
    return u_applied, theta_out


def fit_models(train, test, V_max_V: float = LIMITS.V_max_V):
    """
    Fit the 7th-order SM and the Supplementary alternatives; score them on ``test``.

    Parameters
    ----------
    train : list of tuple
        ``(u_V, theta_rad)`` forced trajectories.
    test : tuple
        Held-out ``(u_V, theta_rad)``.
    V_max_V : float, optional
        The models cover ``u`` in ``[-V_max, V_max]`` V.

    Returns
    -------
    model : SlowManifold
        The monotone 7th-order polynomial SM (used by the feedforward).
    scores : dict
        NMTE (fraction) per model name on the held-out trajectory.
    predictions : dict
        Predicted angle on the held-out trajectory per model name.

    """
    u_range = (-V_max_V, V_max_V)
    model = SlowManifold.fit(train, order=7, monotone=True, input_unit='V',
                             output_unit='rad', u_range=u_range)
    predictions = {'poly7': model.predict(test[0])}
    for reg in (RbfRegressor(), MlpRegressor(seed=0), RbfNetworkRegressor(seed=0)):
        reg.fit(train, u_range=u_range)
        predictions[reg.name] = reg.predict(test[0])
    scores = {name: nmte(test[1], pred) for name, pred in predictions.items()}
    return model, scores, predictions


def make_reference(duration_s: float, seed: int):
    """
    Return a randomized reference ``theta_d`` in rad (PCHIP, starting at 0).

    Parameters
    ----------
    duration_s : float
        Length in s.
    seed : int
        Seed of the knots.

    """
    return reference_signal('random', duration_s, T_S_S, REFERENCE_AMPLITUDE_RAD, seed,
                            REFERENCE_KNOT_SPACING_S)


def make_calibration_reference(duration_s: float, seed: int):
    """
    Return the short calibration reference for the gain tuning, in rad.

    The 'calibration' family of :func:`~hasel_ssm_ros.control.references.reference_signal`:
    knots whose signs alternate, so that a short record covers both sides, the side switches
    and large angles (a random reference of a few knots may not).

    Parameters
    ----------
    duration_s : float
        Length in s.
    seed : int
        Seed of the knot magnitudes.

    """
    return reference_signal('calibration', duration_s, T_S_S, REFERENCE_AMPLITUDE_RAD, seed,
                            REFERENCE_KNOT_SPACING_S)


def run_closed_loop(params: JointParams, mode: str, model, gains, theta_d, seed: int,
                    base=None, theta_d_dot=None):
    """
    Run one controller on one reference.

    Parameters
    ----------
    params : JointParams
        The plant.
    mode : str
        'ff', 'fb' or 'ff+fb'.
    model : SlowManifold or None
        The SM for the feedforward modes.
    gains : tuple of float
        ``(kp_V_per_rad, ki_V_per_rad_s)`` (ignored in 'ff').
    theta_d : ndarray
        Reference in rad, one sample per ``T_s``.
    seed : int
        Encoder noise seed.
    base : ControllerConfig, optional
        Shared settings (default :data:`BASE`).
    theta_d_dot : ndarray, optional
        The reference's rate in rad/s, for a rate-aware model (default: the central
        difference of ``theta_d``; the static SM ignores it).

    Returns
    -------
    dict of ndarray
        ``theta_d``, ``theta`` (encoder reading the controller saw), ``V_ff``, ``V_fb``,
        ``V_right``, ``V_left`` (V), ``clutch_right``, ``clutch_left`` and ``tripped``
        (True if the safety stage latched).

    """
    kp, ki = (0.0, 0.0) if mode == 'ff' else gains
    cfg = replace(BASE if base is None else base, mode=mode, kp_V_per_rad=float(kp),
                  ki_V_per_rad_s=float(ki))
    pipe = ControlPipeline(cfg, model if mode != 'fb' else None)
    joint = AntagonisticJoint(params, seed=seed)
    n = len(theta_d)
    out = np.empty((n, 7))
    theta = joint.measure()
    step, jstep = pipe.step, joint.step
    rate = (np.gradient(theta_d, T_S_S) if theta_d_dot is None else theta_d_dot).tolist()
    for k, th_d in enumerate(theta_d.tolist()):
        r = step(th_d, theta, 0.0, rate[k])
        out[k] = (theta, r.V_ff_V, r.V_fb_V, r.V_right_V, r.V_left_V, r.clutch_right,
                  r.clutch_left)
        theta = jstep(r.V_right_V, r.V_left_V, r.clutch_right, r.clutch_left)
    return {'theta_d': np.asarray(theta_d), 'theta': out[:, 0], 'V_ff': out[:, 1],
            'V_fb': out[:, 2], 'V_right': out[:, 3], 'V_left': out[:, 4],
            'clutch_right': out[:, 5], 'clutch_left': out[:, 6],
            'tripped': pipe.safety.tripped is not None}


def score(run) -> dict:
    """
    Return RMS / max error (deg) and effort / contributions (kV) of one run.

    Parameters
    ----------
    run : dict
        Output of :func:`run_closed_loop`.

    """
    e = np.degrees(run['theta_d'] - run['theta'])
    effort = (np.abs(run['V_right']) + np.abs(run['V_left'])) / 1000.0
    return {
        'rms_deg': float(np.sqrt(np.mean(e ** 2))), 'max_deg': float(np.max(np.abs(e))),
        'osc_deg': oscillation_deg(e),
        'effort_mean': float(np.mean(effort)), 'effort_rms': float(np.sqrt(np.mean(effort ** 2))),
        'ff_mean': float(np.mean(np.abs(run['V_ff']))) / 1000.0,
        'ff_rms': float(np.sqrt(np.mean(run['V_ff'] ** 2))) / 1000.0,
        'fb_mean': float(np.mean(np.abs(run['V_fb']))) / 1000.0,
        'fb_rms': float(np.sqrt(np.mean(run['V_fb'] ** 2))) / 1000.0,
        'tripped': bool(run['tripped']),
    }


OSCILLATION_WINDOW_S = 0.2
"""Window in s of the moving average that :func:`oscillation_deg` removes (0.2 s)."""
ROBUST = {'rms_factor': 1.25, 'osc_factor': 2.0, 'osc_floor': 0.1}
"""
The robustness criterion of the tuner (:func:`hasel_ssm_ros.bench.common.loop_is_robust`):
with the gains doubled, on every check plant, no trip, the RMS error at most 1.25 times the
nominal gains' one, the oscillation (:func:`oscillation_deg`) at most twice the nominal one
or 0.1 deg (the encoder's noise and quantisation alone give ~0.04 deg).
"""
CHECK_VARIANTS = (101, 102)
"""Plant variants (+-10 %) the tuner checks its gains on, apart from the test variants."""
GAIN_SCALES = (0.05, 0.1, 0.2, 0.5, 1.0)
"""Scales of the tuned gains in the gain-scale sweep."""


def oscillation_deg(e_deg) -> float:
    """
    Return the RMS in deg of the fast part of an error signal (ringing, limit cycles).

    The error minus its centred moving average over :data:`OSCILLATION_WINDOW_S`: what is left
    is faster than ~5 Hz, far faster than the references (knots every 2.5 s).

    Parameters
    ----------
    e_deg : array_like
        Tracking error in deg, one sample per ``T_s``.

    """
    e = np.asarray(e_deg, dtype=float)
    n = max(1, int(round(OSCILLATION_WINDOW_S / T_S_S)) | 1)
    if e.size <= n:
        return 0.0
    ma = np.convolve(e, np.ones(n) / n, mode='valid')
    fast = e[n // 2: n // 2 + ma.size] - ma
    return float(np.sqrt(np.mean(fast ** 2)))


def tune_gains(params, mode, model, theta_d, seed, quick=False, base=None,
               check_params=None):
    """
    Tune ``(kp, ki)`` for one mode on the simulated plant and a calibration reference.

    The gains are tuned on the true (simulated) plant ``params``, with the trained model
    ``model`` in the feedforward path, on a calibration reference of its own.  They minimise
    the calibration RMS error, subject to robustness
    (:func:`hasel_ssm_ros.bench.common.tune_pi_robust` with :data:`ROBUST`): with the gains
    doubled the loop must stay stable and calm on ``params`` and on every plant of
    ``check_params`` (e.g. +-10 % variants; the same model, so the model mismatch is part
    of the check).  A log grid (kp 10^2.5..10^4.5 V/rad, ki 10^2.5..10^5.5 V/(rad s)) followed
    by Nelder-Mead in ``log10`` space.  A run that trips the safety stage costs 10^3 deg.

    Parameters
    ----------
    params : JointParams
        The plant tuned on.
    mode : str
        'fb' or 'ff+fb'.
    model : SlowManifold or None
        The SM (for 'ff+fb').
    theta_d : ndarray
        Calibration reference in rad.
    seed : int
        Encoder noise seed.
    quick : bool, optional
        Coarser grid and fewer Nelder-Mead evaluations.
    base : ControllerConfig, optional
        Shared settings (default :data:`BASE`).
    check_params : sequence of JointParams, optional
        More plants the gains must be robust on (default none: only ``params``).

    Returns
    -------
    gains : tuple of float
        ``(kp_V_per_rad, ki_V_per_rad_s)``.
    rms_deg : float
        Calibration RMS error with these gains.
    n_runs : int
        Number of closed-loop runs spent.
    robust : bool
        Whether the gains meet the robustness criterion (False: none of the grid did).

    """
    plants = [params] + list(check_params or ())

    def evaluate(gains, plant):
        s = score(run_closed_loop(plants[plant], mode, model, gains, theta_d, seed, base))
        return {'rms': s['rms_deg'], 'osc': s['osc_deg'], 'tripped': s['tripped']}

    return common.tune_pi_robust(evaluate, (2.5, 4.5), (2.5, 5.5), len(plants), quick,
                                 fatol=1e-3, **ROBUST)


def tune_once(params0, variant: int, jobs, cal_s: float, checks, quick=False, base=None):
    """
    Tune the gains of every job once, on one variant, robust on the check variants.

    Parameters
    ----------
    params0 : JointParams
        The plant preset; ``params0.variant(variant)`` is tuned on, ``params0.variant(k)``
        for ``k`` in ``checks`` are the check plants of :func:`tune_gains`.
    variant : int
        The variant tuned on (its calibration reference has seed ``9000 + variant``).
    jobs : dict
        ``{name: (mode, model)}``: the gains of each name are tuned for that mode and model.
    cal_s : float
        Length of the calibration reference in s.
    checks : sequence of int
        Check variants.
    quick : bool, optional
        The quick tuner.
    base : ControllerConfig, optional
        Shared settings (default :data:`BASE`).

    Returns
    -------
    gains : dict
        ``{name: (kp_V_per_rad, ki_V_per_rad_s)}``.
    tuning : dict
        Per name the gains, calibration RMS (deg), runs spent and whether robust; and
        ``tuned_on_variant``, ``check_variants``.

    """
    params = params0.variant(variant)
    cal = make_calibration_reference(cal_s, seed=9000 + variant)
    check_params = [params0.variant(k) for k in checks]
    gains, tuning = {}, {}
    for name, (mode, model) in jobs.items():
        g, cal_rms, n, robust = tune_gains(params, mode, model, cal, 77, quick, base,
                                           check_params)
        gains[name] = g
        tuning[name] = {'kp_V_per_rad': g[0], 'ki_V_per_rad_s': g[1],
                        'calibration_rms_deg': cal_rms, 'tuning_runs': n, 'robust': robust}
    tuning['tuned_on_variant'] = variant
    tuning['check_variants'] = list(checks)
    return gains, tuning


def simulator_speed() -> dict:
    """Measure the real-time factor of the plant alone and of plant + 'ff+fb' pipeline."""
    joint = AntagonisticJoint()
    n = 5000
    t0 = time.perf_counter()
    for k in range(n):
        joint.step(5000.0 if k > 10 else 0.0, 0.0, 1, 0)
    plant = n * T_S_S / (time.perf_counter() - t0)
    return {'plant_realtime_factor': plant}


PLANTS = ('nominal', 'lightly_damped')
"""Plant presets of ``--plant``: the nominal joint, or its link at damping ratio 0.1."""
LIGHT_DAMPING_RATIO = 0.1
"""Damping ratio of the lightly damped link (a bare link on ball bearings)."""


def plant_params(plant: str = 'nominal', rig_effects: bool = True) -> JointParams:
    """
    Return the joint of a plant preset (variant 0; the others are its ``.variant(k)``).

    Parameters
    ----------
    plant : str, optional
        'nominal' (``JointParams()``) or 'lightly_damped' (its link at damping ratio
        :data:`LIGHT_DAMPING_RATIO`, :meth:`JointParams.with_damping_ratio`).
    rig_effects : bool, optional
        Keep the amplifier's current limit, source-only discharge and voltage play (the
        defaults); False removes them (:meth:`JointParams.without_rig_effects`).

    """
    if plant not in PLANTS:
        raise ValueError(f'plant must be one of {PLANTS}, got {plant!r}')
    params = JointParams()
    if plant == 'lightly_damped':
        params = params.with_damping_ratio(LIGHT_DAMPING_RATIO)
    return params if rig_effects else params.without_rig_effects()


def gain_scale_sweep(params, model, gains, seeds, duration_s, scales=GAIN_SCALES, base=None):
    """
    Run ff, fb and ff+fb with the tuned gains scaled by each of ``scales``.

    Parameters
    ----------
    params : JointParams
        The plant.
    model : SlowManifold
        The SM of the feedforward.
    gains : dict
        ``{'fb': (kp, ki), 'ff+fb': (kp, ki)}`` in V/rad and V/(rad s).
    seeds : sequence of int
        Reference seeds (as in :func:`run`).
    duration_s : float
        Reference length in s.
    scales : sequence of float, optional
        Gain scales (default :data:`GAIN_SCALES`).
    base : ControllerConfig, optional
        Shared settings (default :data:`BASE`).

    Returns
    -------
    list of dict
        ``{'scale', 'ff', 'fb', 'ff+fb', 'tripped'}`` per scale: the mean RMS errors in deg
        over the seeds (ff does not depend on the scale) and whether any run tripped.

    """
    refs = {seed: make_reference(duration_s, seed=seed) for seed in seeds}
    ff = np.mean([score(run_closed_loop(params, 'ff', model, None, refs[seed], seed + 500,
                                        base))['rms_deg'] for seed in seeds])
    out = []
    for scale in scales:
        row = {'scale': float(scale), 'ff': float(ff), 'tripped': False}
        for mode in ('fb', 'ff+fb'):
            g = (scale * gains[mode][0], scale * gains[mode][1])
            runs = [score(run_closed_loop(params, mode, model, g, refs[seed], seed + 500,
                                          base)) for seed in seeds]
            row[mode] = float(np.mean([r['rms_deg'] for r in runs]))
            row['tripped'] = row['tripped'] or any(r['tripped'] for r in runs)
        out.append(row)
    return out


def run(quick: bool = False, seeds=None, variants=None, base=None, params=None):
    """
    Run the benchmark; return ``(rows, summary, traces)``.

    The SM is fitted per variant (each rig records its own data); the PI gains are tuned
    once, on the first variant (variant 0) with its SM, robustly (:func:`tune_gains`, checked
    on :data:`CHECK_VARIANTS`), and then used unchanged on every variant.

    Parameters
    ----------
    quick : bool, optional
        Two seeds, variants 0 and 1, 30 s references, a coarse tuning on one check variant
        and a 12 s calibration reference, three gain scales on one seed.
    seeds : sequence of int, optional
        Reference seeds (default 5 seeds, 2 with ``quick``).
    variants : sequence of int, optional
        Plant variants (default 0, 1 and 2; 0 and 1 with ``quick``); the first is tuned on.
    base : ControllerConfig, optional
        Shared settings (default :data:`BASE`).
    params : JointParams, optional
        Variant 0 of the plant (default :func:`plant_params`, the nominal joint with the rig
        effects); the others are its :meth:`JointParams.variant`.

    """
    base = BASE if base is None else base
    params0 = plant_params() if params is None else params
    seeds = list(seeds if seeds is not None else (range(2) if quick else range(5)))
    variants = list(variants if variants is not None else ((0, 1) if quick else (0, 1, 2)))
    checks = CHECK_VARIANTS[:1] if quick else CHECK_VARIANTS
    forced_s = 40.0 if quick else 90.0
    cal_s = 12.0 if quick else 20.0
    test_s = 30.0 if quick else 60.0
    rows, per_variant, traces = [], {}, {}
    gains, tuning = None, {}
    for variant in variants:
        params = params0.variant(variant)
        forced = [record_forced(params, forced_s, 100 * variant + i, base) for i in range(4)]
        model, nmte_scores, predictions = fit_models(forced[:3], forced[3],
                                                     base.limits.V_max_V)
        if gains is None:   # tune once, on the first variant, robust on the check variants
            gains, tuning = tune_once(params0, variant, {m: (m, model) for m in ('fb', 'ff+fb')},
                                      cal_s, checks, quick, base)
            sweep_model, sweep_params = model, params
        for seed in seeds:
            theta_d = make_reference(test_s, seed=seed)
            for mode in CONTROLLERS:
                result = run_closed_loop(params, mode, model, gains.get(mode), theta_d,
                                         seed + 500, base)
                s = score(result)
                rows.append({'controller': mode, 'seed': seed, 'variant': variant, **s})
                if variant == variants[0] and seed == seeds[0]:
                    traces[mode] = result
        per_variant[variant] = {
            'nmte_models': nmte_scores, 'sm_coefficients': list(model.coefficients),
            'damping_ratio': params.damping_ratio}
        if variant == variants[0]:
            traces['forced_test'] = (forced[3], predictions)
    sweep = gain_scale_sweep(sweep_params, sweep_model, gains, seeds[:1 if quick else 2],
                             test_s, GAIN_SCALES[::2] if quick else GAIN_SCALES, base)
    summary = {'variants': per_variant, 'tuning': tuning, 'aggregate': aggregate(rows),
               'criterion': criterion(rows), 'gain_scale': sweep, 'paper': PAPER,
               'speed': simulator_speed(), 'quick': quick, 'seeds': seeds,
               'variant_ids': variants, 'dV_max_V': base.limits.dV_max_V,
               'ema_alpha': base.ema_alpha, 'plant': params0.to_dict(),
               'damping_ratio': params0.damping_ratio}
    return rows, summary, traces


def _rms_by_run(rows) -> dict:
    """Return ``{(seed, variant): {controller: RMS error in deg}}`` of the rows of ``run``."""
    by_run = {}
    for r in rows:
        by_run.setdefault((r['seed'], r['variant']), {})[r['controller']] = r['rms_deg']
    return by_run


def aggregate(rows) -> dict:
    """
    Mean and standard deviation per controller, and the error ratios against 'ff+fb'.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`run`.

    """
    out = {}
    for mode in CONTROLLERS:
        sel = [r for r in rows if r['controller'] == mode]
        out[mode] = {key: {'mean': float(np.mean([r[key] for r in sel])),
                           'sd': float(np.std([r[key] for r in sel], ddof=1))
                           if len(sel) > 1 else 0.0}
                     for key in ('rms_deg', 'max_deg', 'effort_mean', 'effort_rms',
                                 'ff_mean', 'ff_rms', 'fb_mean', 'fb_rms')}
    by_run = _rms_by_run(rows)
    fb = [v['fb'] / v['ff+fb'] for v in by_run.values()]
    ff = [v['ff'] / v['ff+fb'] for v in by_run.values()]
    out['ratio_fb_over_ffb'] = {'mean': float(np.mean(fb)), 'min': float(np.min(fb))}
    out['ratio_ff_over_ffb'] = {'mean': float(np.mean(ff)), 'min': float(np.min(ff))}
    return out


CRITERION = {'win_fraction': 0.8, 'ff_over_ffb': 1.2}
"""Issue 12 B: ff+fb <= min(ff, fb) in the mean and on >= 80 % of runs, ff/(ff+fb) >= 1.2."""


def criterion(rows) -> dict:
    """
    Check issue 12's criterion B on the rows, and compare fb with ff without an order.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`run`.

    Returns
    -------
    dict
        ``mean_ok`` (mean RMS of ff+fb <= the smaller of ff's and fb's), ``win_fraction``
        (share of seed x variant runs where ff+fb <= min(ff, fb)), ``ff_over_ffb`` (mean
        per-run ratio), ``passed``; and ``fb_below_ff`` (runs where fb beats ff),
        ``fb_over_ff`` (mean per-run ratio), ``n_runs``.

    """
    by_run = list(_rms_by_run(rows).values())
    mean = {m: float(np.mean([v[m] for v in by_run])) for m in CONTROLLERS}
    wins = sum(v['ff+fb'] <= min(v['ff'], v['fb']) for v in by_run)
    out = {'n_runs': len(by_run), 'mean_ok': bool(mean['ff+fb'] <= min(mean['ff'], mean['fb'])),
           'win_fraction': wins / len(by_run),
           'ff_over_ffb': float(np.mean([v['ff'] / v['ff+fb'] for v in by_run])),
           'fb_below_ff': int(sum(v['fb'] < v['ff'] for v in by_run)),
           'fb_over_ff': float(np.mean([v['fb'] / v['ff'] for v in by_run]))}
    out['passed'] = bool(out['mean_ok'] and out['win_fraction'] >= CRITERION['win_fraction']
                         and out['ff_over_ffb'] >= CRITERION['ff_over_ffb'])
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
    agg = summary['aggregate']
    n = len({(r['seed'], r['variant']) for r in rows})
    print(f'Three-controller benchmark on the simulated joint ({n} reference runs: seeds '
          f'{summary["seeds"]}, variants {summary["variant_ids"]}; dV_max '
          f'{summary["dV_max_V"]:g} V/sample, EMA alpha {summary["ema_alpha"]:g}); mean +- sd')
    print(f'{"controller":<11}{"RMS |e| deg":>15}{"max |e| deg":>15}{"effort mean kV":>17}'
          f'{"effort RMS kV":>16}{"paper RMS/max deg":>20}')
    for mode in CONTROLLERS:
        a = agg[mode]
        print(f'{mode:<11}{a["rms_deg"]["mean"]:>8.2f} +-{a["rms_deg"]["sd"]:>5.2f}'
              f'{a["max_deg"]["mean"]:>8.2f} +-{a["max_deg"]["sd"]:>5.2f}'
              f'{a["effort_mean"]["mean"]:>10.2f} +-{a["effort_mean"]["sd"]:>4.2f}'
              f'{a["effort_rms"]["mean"]:>9.2f} +-{a["effort_rms"]["sd"]:>4.2f}'
              f'{PAPER["rms_deg"][mode]:>13.2f} / {PAPER["max_deg"][mode]:.2f}')
    c = agg['ff+fb']
    print(f'ff+fb contributions: V_ff mean {c["ff_mean"]["mean"]:.2f} kV, RMS '
          f'{c["ff_rms"]["mean"]:.2f} kV; V_fb mean {c["fb_mean"]["mean"]:.2f} kV, RMS '
          f'{c["fb_rms"]["mean"]:.2f} kV (paper, amplifier volts: 1.47/1.77 vs 1.21/1.32)')
    print(f'RMS ratios: fb/(ff+fb) {agg["ratio_fb_over_ffb"]["mean"]:.2f} (min '
          f'{agg["ratio_fb_over_ffb"]["min"]:.2f}; paper {PAPER["ratio_fb_over_ffb"]:.2f}), '
          f'ff/(ff+fb) {agg["ratio_ff_over_ffb"]["mean"]:.2f} (min '
          f'{agg["ratio_ff_over_ffb"]["min"]:.2f}; paper {PAPER["ratio_ff_over_ffb"]:.2f})')
    c = summary['criterion']
    n_runs = c['n_runs']
    print(f'fb against ff: fb lower on {c["fb_below_ff"]} of {n_runs} runs, fb/ff '
          f'{c["fb_over_ff"]:.2f} (mean of runs)')
    print(f'criterion B (ff+fb <= min(ff, fb) in the mean: {c["mean_ok"]}; on '
          f'{100 * c["win_fraction"]:.0f} % of runs, >= 80 % wanted; ff/(ff+fb) '
          f'{c["ff_over_ffb"]:.2f}, >= 1.2 wanted): {"PASS" if c["passed"] else "FAIL"}')
    t = summary['tuning']
    for mode in ('fb', 'ff+fb'):
        g = t[mode]
        print(f'gains {mode:<5}: kp {g["kp_V_per_rad"]:.0f} V/rad, ki {g["ki_V_per_rad_s"]:.0f} '
              f'V/(rad s) (tuned on variant {t["tuned_on_variant"]}, robust with gains x2 on '
              f'it and variants {t["check_variants"]}: {g["robust"]}; calibration RMS '
              f'{g["calibration_rms_deg"]:.2f} deg, {g["tuning_runs"]} runs)')
    for variant, v in summary['variants'].items():
        scores = ', '.join(f'{k} {100 * x:.2f} %' for k, x in v['nmte_models'].items())
        print(f'variant {variant}: held-out forced NMTE {scores} (paper poly 8.13 %); link '
              f'damping ratio {v["damping_ratio"]:.2f}')
    print('gain scale (x tuned gains; mean RMS deg over the sweep seeds, variant '
          f'{t["tuned_on_variant"]}):')
    print(f'{"scale":>7}{"ff":>8}{"fb":>8}{"ff+fb":>8}{"fb/(ff+fb)":>12}{"ff/(ff+fb)":>12}')
    for r in summary['gain_scale']:
        print(f'{r["scale"]:>7.2f}{r["ff"]:>8.2f}{r["fb"]:>8.2f}{r["ff+fb"]:>8.2f}'
              f'{r["fb"] / r["ff+fb"]:>12.2f}{r["ff"] / r["ff+fb"]:>12.2f}'
              f'{"  (tripped)" if r["tripped"] else ""}')
    print(f'simulator: {summary["speed"]["plant_realtime_factor"]:.0f}x faster than real time '
          f'at 1 kHz (plant alone, one core)')


def plot(traces, rows, path):
    """
    Write the figure (tracking, FF/FB split with clutch shading, error bars, SM fits).

    Parameters
    ----------
    traces : dict
        Traces of :func:`run`.
    rows : list of dict
        Rows of :func:`run`.
    path : str
        PNG file to write.

    """
    plt = common.pyplot()

    fig, ax = plt.subplots(2, 2, figsize=(13, 8))
    first = traces['ff+fb']
    t = T_S_S * np.arange(len(first['theta_d']))
    a = ax[0, 0]
    a.plot(t, np.degrees(first['theta_d']), 'k--', lw=1.2, label='target')
    for mode, colour in (('fb', 'tab:red'), ('ff', 'tab:orange'), ('ff+fb', 'tab:green')):
        a.plot(t, np.degrees(traces[mode]['theta']), color=colour, lw=0.9, label=mode)
    a.set(xlabel='t [s]', ylabel='theta [deg]', title='(a) tracking, unseen reference')
    a.legend(loc='upper right', fontsize=8)
    a = ax[0, 1]
    a.plot(t, first['V_ff'] / 1000.0, color='tab:blue', lw=0.9, label='V_ff')
    a.plot(t, first['V_fb'] / 1000.0, color='tab:purple', lw=0.9, label='V_fb')
    a.plot(t, (first['V_right'] - first['V_left']) / 1000.0, 'k', lw=0.6,
           label='applied u = V_R - V_L')
    lo, hi = a.get_ylim()
    a.fill_between(t, lo, hi, where=first['clutch_right'] > 0.5, color='tab:green',
                   alpha=0.12, lw=0, label='right clutch')
    a.fill_between(t, lo, hi, where=first['clutch_left'] > 0.5, color='tab:red',
                   alpha=0.12, lw=0, label='left clutch')
    a.set(xlabel='t [s]', ylabel='voltage [kV]', title='(b) ff+fb command split')
    a.legend(loc='upper right', fontsize=8, ncol=2)
    a = ax[1, 0]
    x = np.arange(len(CONTROLLERS))
    for off, key, label in ((-0.2, 'rms_deg', 'RMS |e|'), (0.2, 'max_deg', 'max |e|')):
        vals = [[r[key] for r in rows if r['controller'] == m] for m in CONTROLLERS]
        a.bar(x + off, [np.mean(v) for v in vals], 0.4, yerr=[np.std(v) for v in vals],
              label=label, capsize=3)
        a.scatter(x + off, [PAPER[key][m] for m in CONTROLLERS], marker='x', color='k',
                  zorder=3, label=f'paper {label}' if off < 0 else None)
    a.set_xticks(x, CONTROLLERS)
    a.set(ylabel='error [deg]', title='(c) error over seeds and variants')
    a.legend(fontsize=8)
    a = ax[1, 1]
    (u, th), predictions = traces['forced_test']
    tf = T_S_S * np.arange(len(th))
    a.plot(tf, np.degrees(th), 'k', lw=1.0, label='held-out forced response')
    for name, pred in predictions.items():
        a.plot(tf, np.degrees(pred), lw=0.8, label=name)
    a.set(xlabel='t [s]', ylabel='theta [deg]', title='(d) SM fits (Supplementary)')
    a.legend(fontsize=8, loc='upper right')
    common.save_figure(fig, path, dpi=110)


def plot_gain_scale(sweep, path):
    """
    Write the gain-scale figure: RMS error of ff, fb and ff+fb against the gain scale.

    Parameters
    ----------
    sweep : list of dict
        ``summary['gain_scale']`` of :func:`run`.
    path : str
        PNG file to write.

    """
    plt = common.pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    scale = [r['scale'] for r in sweep]
    for mode, colour in (('ff', 'tab:orange'), ('fb', 'tab:red'), ('ff+fb', 'tab:green')):
        ax.plot(scale, [r[mode] for r in sweep], 'o-', color=colour, label=mode)
    ax.set_xscale('log')
    ax.set(xlabel='PI gain scale (x robustly tuned gains)', ylabel='RMS error [deg]',
           title='Tracking error against the PI gains')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend()
    common.save_figure(fig, path, dpi=110)


def main(argv=None):
    """Run the benchmark from the command line (``argv``: default ``sys.argv[1:]``)."""
    parser = common.parser(__doc__, 'results', 'output directory', 'reduced run (< 1 min)')
    parser.add_argument('--dv-max', type=float, default=LIMITS.dV_max_V,
                        help='slew bound dV_max in V per sample (default %(default)s)')
    parser.add_argument('--ema-alpha', type=float, default=BASE.ema_alpha,
                        help='EMA factor alpha of the measurement filter (default %(default)s)')
    parser.add_argument('--plant', choices=PLANTS, default='nominal',
                        help='plant preset: the nominal joint or its lightly damped link '
                        '(damping ratio 0.1) (default %(default)s)')
    parser.add_argument('--no-rig-effects', action='store_true',
                        help="remove the amplifier's current limit, source-only discharge "
                        'and voltage play (on by default)')
    args = parser.parse_args(argv)
    try:
        base = replace(BASE, ema_alpha=args.ema_alpha,
                       limits=replace(LIMITS, dV_max_V=args.dv_max))
    except ValueError as exc:
        parser.exit(2, f'bench_control: {exc}\n')
    t0 = time.perf_counter()
    params = plant_params(args.plant, not args.no_rig_effects)
    rows, summary, traces = run(quick=args.quick, base=base, params=params)
    summary['plant_preset'] = {'plant': args.plant, 'rig_effects': not args.no_rig_effects}
    summary['wall_time_s'] = time.perf_counter() - t0
    os.makedirs(args.out, exist_ok=True)
    common.write_json(os.path.join(args.out, 'control.json'), [
        {k: r[k] for k in ('controller', 'seed', 'variant', 'rms_deg', 'max_deg', 'effort_mean',
                           'effort_rms', 'ff_mean', 'ff_rms', 'fb_mean', 'fb_rms')}
        for r in rows])
    common.write_json(os.path.join(args.out, 'control_summary.json'), summary, default=str)
    common.write_json(os.path.join(args.out, 'control_gain_scale.json'), summary['gain_scale'])
    plot(traces, rows, os.path.join(args.out, 'control.png'))
    plot_gain_scale(summary['gain_scale'], os.path.join(args.out, 'control_gain_scale.png'))
    print_table(rows, summary)
    print(f'wrote {args.out}/control.json, control_summary.json, control.png, '
          f'control_gain_scale.json, control_gain_scale.png in {summary["wall_time_s"]:.0f} s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
