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
Reproduce Results "Illustration of data-driven aSSM and SM modeling on analytic models".

Cases
-----
* SDOF oscillator (paper Eq. SDOF_oscillator) under random forcing at rho = 0.1, 0.5, 1.2.
* N-pouch analytic HASEL actuator (paper Eq. governing_eq_analytic_HASEL) at rho = 0.13.

For each case the SM ``s = g(u)`` is fitted to three forced trajectories (order by
leave-one-trajectory-out cross-validation, at most 7), the leading-order aSSM to decays after
voltage jumps at frozen levels, and both predict held-out forced trajectories (three by
default, other seeds); the NMTE of each is reported as mean ± sd over them. Both plants'
quasi-static maps are monotone on the ranges used, so the SM is fitted under the monotonicity
constraint. Two aSSMs are reported side by side (:mod:`hasel_ssm_ros.model.assm`):

* ``aSSM LO``, the paper's printed leading-order reduced dynamics, without the moving-fixed-
  point term ``-D_u x0(u) u'``: the reproduction. Started on the critical manifold, it
  predicts ``s0(u(t))`` from the decays' fixed points, so it can only match the SM, not beat
  it (the paper: "offering no significant improvement" on the HASEL).
* ``aSSM lag``, the same fit with the term kept (our extension): the reduced state lags the
  moving fixed point, which corrects the SM's lag.

Slowness. rho is the paper's ``||d/dt gamma~|| / ||d/dt s~||`` with ``gamma``'s time mean
removed (:func:`slowness_rho`; a rho that depends on where the observable's zero lies is not a
property of the forcing) and, as the denominator, the closed form ``|Re lambda_1|`` of the
slowest eigenvalue of the linearisation at mid-range, in 1/s (for the nondimensional SDOF, per
unit of its time). The paper's mean-kept value is printed beside it (``rho kept``), and the
numeric decay rate of a voltage step to mid-range below the table. ``gamma`` is the forcing's
quasi-static path ``s0(u(t))`` (the path the input asks for; the "desired path" reading of the
paper's gamma), which is what the excitation is generated to meet; the rho of the response
actually realised (``rho resp``, mean removed) is lower at large rho, because the plant low-pass
filters what it is asked to follow. Every rho is tied to its input range and signal family:
shape-preserving (PCHIP) interpolants through uniform random knots in the range, started at
its lower end (:func:`excitation_for_rate`).

The SDOF range is ``u in [0.2, 0.35]`` (see :func:`sdof_setup`), where a linear SM suffices as
the paper says; the benchmark prints the static error of the best linear fit there.

After the table one PASS/FAIL line per criterion of issue 12, part A, computed from the rows,
then the real muscle's figures beside those of its forced condition
(``config/peano_hasel_14_forced.yaml``, :mod:`hasel_ssm_ros.bench.real_muscle`).

Usage: ``python -m hasel_ssm_ros.bench.modeling --out results [--quick] [--seed N]
[--heldout K]``.

"""

from __future__ import annotations

from dataclasses import dataclass
import os
import sys
import time

from hasel_ssm_ros.bench import common, real_muscle
from hasel_ssm_ros.io.files import package_file, read_yaml
from hasel_ssm_ros.io.plant_files import load_muscle_condition
from hasel_ssm_ros.model.assm import AdiabaticSSM, DecayTrajectory
from hasel_ssm_ros.model.excitation import excitation_for_rate
from hasel_ssm_ros.model.metrics import (nmte, rate_ratio, slow_decay_rate_per_s,
                                         slowness_rho_linear)
from hasel_ssm_ros.model.slow_manifold import SlowManifold
from hasel_ssm_ros.plant.hasel import HaselActuator, HaselParams
from hasel_ssm_ros.plant.sdof import SdofOscillator
import numpy as np

#: The paper's values, for the table.
PAPER = {
    ('sdof', 0.1): 'SM accurate',
    ('sdof', 0.5): 'aSSM clearly better',
    ('sdof', 1.2): 'both degrade',
    ('hasel', 0.13): 'SM 1.8 %, aSSM 1.7 %',
}

#: Issue 12 A: the HASEL SM within the paper's 1.8 % times or divided by this factor.
HASEL_SM_FACTOR = 1.5
#: Issue 12 A: the paper's leading-order aSSM within this many NMTE points of the SM.
HASEL_LO_POINTS = 0.5
#: Issue 12 A: the SDOF SM at rho 0.1 at most this NMTE (fraction).
SDOF_SM_SLOW_MAX = 0.05

#: Signal family of every forcing (see :func:`excitation_for_rate`).
SIGNAL_FAMILY = 'PCHIP'

#: The real muscle's forced condition, whose figures the benchmark sets beside the measured.
FORCED_PARAMS_FILE = str(package_file('config/peano_hasel_14_forced.yaml'))


@dataclass(frozen=True)
class CaseSetup:
    """How one plant is excited and modelled."""

    name: str
    u_min: float            # forcing range (plant input units)
    u_max: float
    dt_s: float             # sample period
    duration_s: float       # length of each forced trajectory
    decay_s: float          # length of each decay after a voltage jump
    n_levels: int           # frozen input levels for the aSSM
    jump_fraction: float    # voltage jump before each decay, as a fraction of the range
    trim_s: float           # transient cut from each decay before the SSM fit
    param_order: int        # aSSM parametrisation order m
    dyn_order: int          # aSSM reduced-dynamics order r
    embed_dim: int = 3
    delay_samples: int = 1
    unit: str = ''          # of the input, for the table

    @property
    def u_mid(self) -> float:
        """Mid-range input, where the decay rate of rho is taken."""
        return 0.5 * (self.u_min + self.u_max)

    def signal(self) -> str:
        """Input range and signal family, as printed beside every rho."""
        if self.u_max >= 100.0:
            rng = f'[{self.u_min / 1e3:.2f}, {self.u_max / 1e3:.2f}] k{self.unit}'
        else:
            rng = f'[{self.u_min:g}, {self.u_max:g}]{self.unit}'
        return f'{rng} {SIGNAL_FAMILY}'


def _decays(plant, setup: CaseSetup):
    """Decays at frozen levels, each started from the steady state of a neighbouring level."""
    span = setup.u_max - setup.u_min
    n = int(round(setup.decay_s / setup.dt_s)) + 1
    t = np.arange(n) * setup.dt_s
    out = []
    for u_bar in np.linspace(setup.u_min, setup.u_max, setup.n_levels):
        for sign in (-1.0, 1.0):
            u_prev = float(np.clip(u_bar + sign * setup.jump_fraction * span,
                                   setup.u_min, setup.u_max))
            if u_prev == u_bar:
                continue
            tr = plant.simulate(t, np.full(n, u_bar), x0=plant.equilibrium_state(u_prev))
            out.append(DecayTrajectory(float(u_bar), t, tr.y))
    return out


def _autonomous_decay(plant, setup: CaseSetup):
    """
    Return ``(t_s, s)``: the decay after a jump from ``u_min`` to the mid-range input.

    With the input frozen the plant is autonomous; ``s`` is shifted by its final value so that
    it vanishes at the fixed point, as the paper's definition of rho asks.
    """
    n = int(round(2 * setup.decay_s / setup.dt_s)) + 1
    t = np.arange(n) * setup.dt_s
    tr = plant.simulate(t, np.full(n, setup.u_mid), x0=plant.equilibrium_state(setup.u_min))
    return t, tr.y - tr.y[-1]


def slow_rate_per_s(plant, setup: CaseSetup) -> float:
    """Return ``|Re lambda_1|`` (1/s) of the plant's linearisation at mid-range."""
    return slow_decay_rate_per_s(plant.linearised_eigenvalues(setup.u_mid))


def linear_static_error(static_map, u_min: float, u_max: float, n: int = 2001) -> float:
    """Return the NMTE (fraction) of the least-squares line through ``static_map`` on a range."""
    u = np.linspace(u_min, u_max, n)
    s = np.asarray(static_map(u), dtype=float)
    return nmte(s, np.polyval(np.polyfit(u, s, 1), u))


def _forced(plant, setup, static_map, rate_per_s, seed):
    t, u, _ = excitation_for_rate(setup.duration_s, setup.dt_s, setup.u_min, setup.u_max,
                                  rate_per_s, seed=seed, u_start=setup.u_min,
                                  response=lambda tt, uu: static_map(uu))
    return plant.simulate(t, u, x0=plant.equilibrium_state(setup.u_min))


def _stats(values):
    a = np.asarray(values, dtype=float)
    return float(np.mean(a)), float(np.std(a, ddof=1)) if a.size > 1 else 0.0


def run_case(plant, setup: CaseSetup, static_map, rho_target: float, seed: int,
             n_heldout: int = 3):
    """
    Fit SM and aSSM for one plant at one rho and score them on held-out trajectories.

    The SM trains on the forcings of seeds ``seed .. seed + 2``; the held-out trajectories
    are those of seeds ``seed + 3 .. seed + 2 + n_heldout``.
    """
    lam = slow_rate_per_s(plant, setup)
    t_dec, s_dec = _autonomous_decay(plant, setup)
    train = [_forced(plant, setup, static_map, rho_target * lam, seed + k) for k in range(3)]
    sm = SlowManifold.fit(train, max_order=7, monotone=True)
    assm = AdiabaticSSM.fit(_decays(plant, setup), embed_dim=setup.embed_dim,
                            delay_samples=setup.delay_samples, param_order=setup.param_order,
                            dyn_order=setup.dyn_order, trim_s=setup.trim_s)
    held = list(range(seed + 3, seed + 3 + n_heldout))
    per = {k: [] for k in ('rho_forcing', 'rho_forcing_mean_kept', 'rho_measured', 'nmte_sm',
                           'nmte_assm_lo', 'nmte_assm_lag')}
    traces = None
    for s in held:
        test = _forced(plant, setup, static_map, rho_target * lam, s)
        gamma = static_map(test.u)
        y_sm = sm.predict(test.u)
        y_lo = assm.predict(test.t_s, test.u, moving_fixed_point=False)
        y_lag = assm.predict(test.t_s, test.u, moving_fixed_point=True)
        per['rho_forcing'].append(slowness_rho_linear(test.t_s, gamma, lam))
        per['rho_forcing_mean_kept'].append(
            slowness_rho_linear(test.t_s, gamma, lam, remove_mean=False))
        per['rho_measured'].append(slowness_rho_linear(test.t_s, test.y, lam))
        per['nmte_sm'].append(nmte(test.y, y_sm))
        per['nmte_assm_lo'].append(nmte(test.y, y_lo) if np.all(np.isfinite(y_lo))
                                   else float('nan'))
        per['nmte_assm_lag'].append(nmte(test.y, y_lag) if np.all(np.isfinite(y_lag))
                                    else float('nan'))
        if traces is None:
            traces = {'t_s': test.t_s, 'y': test.y, 'sm': y_sm, 'assm_lo': y_lo,
                      'assm_lag': y_lag}
    row = {
        'case': setup.name,
        'u_min': setup.u_min,
        'u_max': setup.u_max,
        'signal': setup.signal(),
        'rho_target': rho_target,
        'decay_rate_per_s': lam,
        'decay_rate_numeric_per_s': rate_ratio(t_dec, s_dec),
        'train_seeds': [seed, seed + 1, seed + 2],
        'heldout_seeds': held,
        'sm_order': sm.order,
        'paper': PAPER.get((setup.name, rho_target), ''),
    }
    for k, v in per.items():
        row[k] = [float(x) for x in v]
        row[k + '_mean'], row[k + '_sd'] = _stats(v)
    return row, traces


def sdof_setup(quick: bool) -> CaseSetup:
    """
    SDOF oscillator, inputs in [0.2, 0.35]: overdamped, and a linear SM suffices there.

    Two constraints fix the range. Overdamped: with c~ = 0.3, m = 0.022, k = 1 the fixed point
    at u = 0 is barely overdamped (eigenvalues -5.8 and -7.8); the cubic stiffening and the
    falling damping make the pair complex for u above about 0.42 (the spectral gap closes
    on the way: -6.1 and -7.5 at u = 0.35), so the paper's overdamped regime, where a 1-D SSM
    exists, is kept with a margin by u <= 0.35. Linear: the static map ``x0(u)`` is close to
    ``gamma u^2 / k``, which no line fits from u = 0 (the best line is 6.4 % NMTE wrong on
    [0, 0.35], whatever the upper end); the paper says "a linear approximation suffices",
    which holds only away from u = 0. On [0.2, 0.35] the best line is 1.2 % wrong, a quarter of
    the 5 % the SM is allowed at rho 0.1, and the response's mean/std (3.2) is close to the
    HASEL stroke's (3.3), so NMTE's normalisation by the largest response treats both alike.
    """
    return CaseSetup('sdof', 0.2, 0.35, dt_s=0.005, duration_s=30.0 if quick else 60.0,
                     decay_s=2.0, n_levels=8, jump_fraction=0.3, trim_s=0.1,
                     param_order=1, dyn_order=1)


def hasel_setup(plant: HaselActuator, quick: bool) -> CaseSetup:
    """
    HASEL actuator, voltages from just above the zipping threshold to V_max.

    Each decay lasts 1.5 s, about 7 slow time constants (``|Re lambda_1|`` is 4.9 to 5.9 1/s
    on the range): the decays' tails give the aSSM its fixed points ``s0(u)``, and a shorter
    record (0.5 s, 2.5 time constants, before issue 12) leaves them 5 to 9 % of the jump short
    of the fixed point, an offset the aSSM then carries everywhere.
    """
    v_max = plant.params.V_max_V
    v_th = plant.threshold_voltage_V()
    u_min = v_th + 0.1 * (v_max - v_th)  # below threshold the stroke is 0: no SSM to learn
    return CaseSetup('hasel', u_min, v_max, dt_s=1e-3, duration_s=10.0 if quick else 30.0,
                     decay_s=1.5, n_levels=8, jump_fraction=0.3, trim_s=0.01,
                     param_order=1, dyn_order=1, unit='V')


def load_hasel_params(path: str) -> HaselParams:
    """
    Read HaselParams from a YAML mapping (see ``config/hasel_actuator.yaml``).

    Missing keys keep the package defaults; the fill may be given as ``alpha0_rad`` or as
    ``fill_ratio`` (:meth:`HaselParams.from_dict`).  Raises ``ValueError`` naming the file
    and the bad key or value.
    """
    data = read_yaml(path, 'HaselParams file')
    if not isinstance(data, dict):
        raise ValueError(f'{path}: expected a mapping of HaselParams fields')
    try:
        return HaselParams.from_dict(data)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{path}: {exc}') from None


def run(quick: bool = False, seed: int = 0, hasel_params: HaselParams = HaselParams(),
        n_heldout: int = 3):
    """Run every case; return (rows, traces): one row per case and rho, see :func:`run_case`."""
    rows, traces = [], []
    sdof = SdofOscillator()
    s_setup = sdof_setup(quick)
    for rho in (0.1, 0.5, 1.2):
        r, tr = run_case(sdof, s_setup, sdof.static_response, rho, seed, n_heldout)
        r['linear_static_error'] = linear_static_error(sdof.static_response, s_setup.u_min,
                                                       s_setup.u_max)
        rows.append(r)
        traces.append(tr)
    hasel = HaselActuator(hasel_params)
    h_setup = hasel_setup(hasel, quick)
    r, tr = run_case(hasel, h_setup, hasel.static_stroke_m, 0.13, seed, n_heldout)
    r['linear_static_error'] = linear_static_error(hasel.static_stroke_m, h_setup.u_min,
                                                   h_setup.u_max)
    rows.append(r)
    traces.append(tr)
    return rows, traces


def _pm(r, key):
    return f"{100 * r[key + '_mean']:.2f}±{100 * r[key + '_sd']:.2f}"


def format_table(rows) -> str:
    """Render the results as a fixed-width text table (NMTE in %, mean ± sd over seeds)."""
    head = (f"{'case':<6} {'input range, signal':<22} {'rho':>5} {'rho kept':>8} "
            f"{'rho resp':>8} {'NMTE SM %':>11} {'aSSM LO %':>11} {'aSSM lag %':>11} "
            f"{'SM ord':>6}  paper")
    lines = [head, '-' * len(head)]
    for r in rows:
        lines.append(
            f"{r['case']:<6} {r['signal']:<22} {r['rho_forcing_mean']:>5.3f} "
            f"{r['rho_forcing_mean_kept_mean']:>8.3f} {r['rho_measured_mean']:>8.3f} "
            f"{_pm(r, 'nmte_sm'):>11} {_pm(r, 'nmte_assm_lo'):>11} "
            f"{_pm(r, 'nmte_assm_lag'):>11} {r['sm_order']:>6d}  {r['paper']}")
    notes = []
    for case in dict.fromkeys(r['case'] for r in rows):
        r = next(x for x in rows if x['case'] == case)
        notes.append(
            f"{case}: |Re lambda_1| at mid-range {r['decay_rate_per_s']:.3f} 1/s (numeric decay "
            f"of a step from u_min to mid-range: {r['decay_rate_numeric_per_s']:.3f} 1/s); best "
            f"linear static map {100 * r['linear_static_error']:.2f} % NMTE on the range")
    seeds = rows[0]
    lines += ['', 'rho: gamma = s0(u(t)), time mean removed, over |Re lambda_1|; rho kept: '
              "the paper's mean-kept value; rho resp: the realised response, mean removed. "
              f"Train seeds {seeds['train_seeds']}, held-out seeds {seeds['heldout_seeds']}. "
              "aSSM LO: the paper's printed leading order (reproduction); aSSM lag: with the "
              'moving-fixed-point term (ours).'] + notes
    return '\n'.join(lines)


def _arr(r, key):
    return np.asarray(r[key], dtype=float)


def _clearly_worse(fast, slow, key):
    """Every seed worse at ``fast`` and the mean gap above twice the sd of the paired gaps."""
    gap = _arr(fast, key) - _arr(slow, key)
    sd = float(np.std(gap, ddof=1)) if gap.size > 1 else 0.0
    ok = bool(np.all(gap > 0) and np.mean(gap) > 2 * sd)
    m_fast, m_slow = fast[key + '_mean'], slow[key + '_mean']
    return ok, (f'{100 * m_fast:.2f} vs {100 * m_slow:.2f} % (x{m_fast / m_slow:.2f}, gap '
                f'{100 * np.mean(gap):.2f} ± {100 * sd:.2f} points)')


def criteria(rows):
    """
    Return ``[(name, passed, detail)]``, the criteria of issue 12 part A, from the rows.

    Each is checked on every held-out seed. "Clearly worse" is: worse on every seed (the seeds
    draw the same random knots at every rho, stretched in time, so they pair), with the mean
    gap above twice the seeds' standard deviation of the gap.
    """
    by = {(r['case'], r['rho_target']): r for r in rows}
    out = []
    h = by.get(('hasel', 0.13))
    if h is not None:
        sm, lo = _arr(h, 'nmte_sm'), _arr(h, 'nmte_assm_lo')
        lo_b, hi_b = 0.018 / HASEL_SM_FACTOR, 0.018 * HASEL_SM_FACTOR
        out.append((f'hasel rho 0.13: SM NMTE in [{100 * lo_b:.1f}, {100 * hi_b:.1f}] % '
                    f'(paper 1.8 % x/÷ {HASEL_SM_FACTOR:g}) on every seed',
                    bool(np.all((sm >= lo_b) & (sm <= hi_b))),
                    'per seed ' + ', '.join(f'{100 * x:.2f}' for x in sm) + ' %'))
        d = np.abs(lo - sm)
        out.append((f"hasel rho 0.13: paper's leading-order aSSM within {HASEL_LO_POINTS:g} "
                    'points of the SM on every seed', bool(np.all(d <= HASEL_LO_POINTS / 100)),
                    'differences ' + ', '.join(f'{100 * x:.2f}' for x in d) + ' points'))
    s1, s5, s12 = by.get(('sdof', 0.1)), by.get(('sdof', 0.5)), by.get(('sdof', 1.2))
    if s1 is not None:
        sm = _arr(s1, 'nmte_sm')
        out.append((f'sdof rho 0.1: SM NMTE <= {100 * SDOF_SM_SLOW_MAX:g} % on every seed',
                    bool(np.all(sm <= SDOF_SM_SLOW_MAX)),
                    'per seed ' + ', '.join(f'{100 * x:.2f}' for x in sm) + ' %'))
    if s5 is not None:
        sm = _arr(s5, 'nmte_sm')
        for key, label in (('nmte_assm_lag', 'lag-corrected aSSM (ours)'),
                           ('nmte_assm_lo', "paper's leading-order aSSM")):
            a = _arr(s5, key)
            out.append((f'sdof rho 0.5: {label} <= half the SM on every seed',
                        bool(np.all(a <= 0.5 * sm)),
                        'ratio aSSM/SM ' + ', '.join(f'{x:.2f}' for x in a / sm)))
    if s5 is not None and s12 is not None:
        for key, label in (('nmte_sm', 'SM'), ('nmte_assm_lo', "paper's leading-order aSSM"),
                           ('nmte_assm_lag', 'lag-corrected aSSM (ours)')):
            ok, detail = _clearly_worse(s12, s5, key)
            out.append((f'sdof: {label} clearly worse at rho 1.2 than at 0.5', ok, detail))
    return out


def format_criteria(checks) -> str:
    """One ``PASS``/``FAIL`` line per criterion, then the count."""
    lines = [f"{'PASS' if ok else 'FAIL'}  {name}: {detail}" for name, ok, detail in checks]
    n_ok = sum(ok for _, ok, _ in checks)
    lines.append(f'issue 12 A: {n_ok} of {len(checks)} criteria pass')
    return '\n'.join(lines)


def plot(rows, traces, path: str):
    """Predicted vs true trajectories (first held-out seed), one panel per case."""
    plt = common.pyplot()

    fig, axes = plt.subplots(len(rows), 1, figsize=(9, 2.6 * len(rows)))
    for ax, r, tr in zip(np.atleast_1d(axes), rows, traces):
        t = tr['t_s']
        sel = t <= t[0] + min(t[-1] - t[0], 15.0)
        scale = 1e3 if r['case'] == 'hasel' else 1.0
        ax.plot(t[sel], scale * tr['y'][sel], 'k', lw=1.6, label='test trajectory')
        ax.plot(t[sel], scale * tr['sm'][sel], color='tab:orange', lw=1.2,
                label=f"SM ({100 * r['nmte_sm'][0]:.2f} %)")
        ax.plot(t[sel], scale * tr['assm_lo'][sel], ':', color='tab:blue', lw=1.4,
                label=f"aSSM, paper's leading order ({100 * r['nmte_assm_lo'][0]:.2f} %)")
        ax.plot(t[sel], scale * tr['assm_lag'][sel], '--', color='tab:green', lw=1.2,
                label=f"aSSM, lag-corrected ({100 * r['nmte_assm_lag'][0]:.2f} %)")
        ax.set_title(f"{r['case']}, {r['signal']}: rho {r['rho_forcing'][0]:.2f} (mean "
                     f"removed; kept {r['rho_forcing_mean_kept'][0]:.2f}), response "
                     f"{r['rho_measured'][0]:.2f}, seed {r['heldout_seeds'][0]}", fontsize=9)
        ax.set_ylabel('stroke [mm]' if r['case'] == 'hasel' else 'x [-]')
        ax.legend(fontsize=7, loc='upper right')
    np.atleast_1d(axes)[-1].set_xlabel('t [s] (nondimensional for the SDOF)')
    common.save_figure(fig, path, dpi=110)


def main(argv=None) -> int:
    """Console entry point: ``bench_modeling [--out DIR] [--quick] [--seed N] [--heldout K]``."""
    parser = common.parser(__doc__, 'results', 'folder for modeling.json/.png',
                           'shorter trajectories (< 1 min)')
    parser.add_argument('--seed', type=int, default=0,
                        help='first seed of the random forcing (N..N+2 train, then held out)')
    parser.add_argument('--heldout', type=int, default=3,
                        help='number of held-out trajectories (seeds), at least 2')
    parser.add_argument('--hasel-params', metavar='YAML',
                        help='HaselParams overrides (see config/hasel_actuator.yaml)')
    parser.add_argument('--forced-params', metavar='YAML', default=FORCED_PARAMS_FILE,
                        help="the real muscle's forced condition whose figures are set beside "
                             'the measured ones (default config/peano_hasel_14_forced.yaml)')
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    if args.heldout < 2:
        print(f'bench_modeling: --heldout must be at least 2, got {args.heldout}',
              file=sys.stderr)
        return 2
    try:
        params = load_hasel_params(args.hasel_params) if args.hasel_params else HaselParams()
    except (OSError, ValueError) as exc:
        print(f'bench_modeling: {exc}', file=sys.stderr)
        return 2
    try:
        forced = load_muscle_condition(args.forced_params)
    except (OSError, ValueError) as exc:
        print(f'bench_modeling: {exc}', file=sys.stderr)
        return 2
    rows, traces = run(quick=args.quick, seed=args.seed, hasel_params=params,
                       n_heldout=args.heldout)
    checks = criteria(rows)
    print(format_table(rows))
    print()
    print(format_criteria(checks))
    figures = real_muscle.figures(*forced)
    real = real_muscle.compare(figures)
    print()
    print(f'the real muscle beside its forced condition ({args.forced_params}):')
    print(real_muscle.format_table(real))
    os.makedirs(args.out, exist_ok=True)
    common.write_json(os.path.join(args.out, 'modeling.json'),
                      {'rows': rows, 'criteria': [{'name': n, 'passed': ok, 'detail': d}
                                                  for n, ok, d in checks],
                       'real_muscle': {'params_file': args.forced_params, 'rows': real,
                                       'figures': figures}}, indent=2)
    plot(rows, traces, os.path.join(args.out, 'modeling.png'))
    print(f'wrote {args.out}/modeling.json and {args.out}/modeling.png '
          f'in {time.perf_counter() - t0:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
