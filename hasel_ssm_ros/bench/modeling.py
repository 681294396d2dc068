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
voltage jumps at frozen levels, and both predict a fourth, held-out forced trajectory; the NMTE
of each is reported. Both plants' quasi-static maps are monotone on the ranges used, so the
SM is fitted under the monotonicity constraint (an unconstrained fit of lagged data can fold
back slightly where ``dg/du`` vanishes, at ``u = 0`` for the SDOF).

Slowness. rho needs an autonomous decay ``s(t)``: with the input frozen at mid-range after a
jump from ``u_min`` (a voltage step, what an experimenter records), shifted to vanish at its
fixed point. The forcing
is generated so that its quasi-static path ``gamma = s0(u(t))`` (the path the input asks for;
the "desired path" reading of the paper's gamma) has the target rho; the rho of the response
actually realised by the plant is reported beside it as ``rho_measured``. The two differ at
large rho because the plant low-pass filters what it is asked to follow.

Usage: ``python -m hasel_ssm_ros.bench.modeling --out results [--quick]``.

"""

from __future__ import annotations

from dataclasses import dataclass
import os
import sys
import time

from hasel_ssm_ros.bench import common
from hasel_ssm_ros.io.files import read_yaml
from hasel_ssm_ros.model.assm import AdiabaticSSM, DecayTrajectory
from hasel_ssm_ros.model.excitation import excitation_for_rate
from hasel_ssm_ros.model.metrics import nmte, rate_ratio, slowness_rho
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
    u_mid = 0.5 * (setup.u_min + setup.u_max)
    tr = plant.simulate(t, np.full(n, u_mid), x0=plant.equilibrium_state(setup.u_min))
    return t, tr.y - tr.y[-1]


def run_case(plant, setup: CaseSetup, static_map, rho_target: float, seed: int):
    """Fit SM and aSSM for one plant at one rho and score them on a held-out trajectory."""
    t_dec, s_dec = _autonomous_decay(plant, setup)
    decay_rate = rate_ratio(t_dec, s_dec)
    forced = []
    for k in range(4):
        t, u, _ = excitation_for_rate(
            setup.duration_s, setup.dt_s, setup.u_min, setup.u_max, rho_target * decay_rate,
            seed=seed + k, u_start=setup.u_min,
            response=lambda tt, uu: static_map(uu))
        forced.append(plant.simulate(t, u, x0=plant.equilibrium_state(setup.u_min)))
    train, test = forced[:3], forced[3]
    sm = SlowManifold.fit(train, max_order=7, monotone=True)
    assm = AdiabaticSSM.fit(_decays(plant, setup), embed_dim=setup.embed_dim,
                            delay_samples=setup.delay_samples, param_order=setup.param_order,
                            dyn_order=setup.dyn_order, trim_s=setup.trim_s)
    y_sm = sm.predict(test.u)
    y_assm = assm.predict(test.t_s, test.u)
    row = {
        'case': setup.name,
        'rho_target': rho_target,
        'rho_forcing': slowness_rho(test.t_s, static_map(test.u), t_dec, s_dec),
        'rho_measured': slowness_rho(test.t_s, test.y, t_dec, s_dec),
        'nmte_sm': nmte(test.y, y_sm),
        'nmte_assm': nmte(test.y, y_assm) if np.all(np.isfinite(y_assm)) else float('nan'),
        'sm_order': sm.order,
    }
    traces = {'t_s': test.t_s, 'y': test.y, 'sm': y_sm, 'assm': y_assm}
    return row, traces


def sdof_setup(quick: bool) -> CaseSetup:
    """SDOF oscillator, inputs in [0, 0.35] where its linearisation stays overdamped."""
    # With c~ = 0.3, m = 0.022, k = 1 the fixed point at u = 0 is barely overdamped
    # (eigenvalues -5.8 and -7.8); the cubic stiffening makes the pair complex for u above
    # about 0.38, so the paper's overdamped regime, where a 1-D SSM exists, is u <= 0.35.
    return CaseSetup('sdof', 0.0, 0.35, dt_s=0.005, duration_s=30.0 if quick else 60.0,
                     decay_s=2.0, n_levels=8, jump_fraction=0.3, trim_s=0.1,
                     param_order=1, dyn_order=1)


def hasel_setup(plant: HaselActuator, quick: bool) -> CaseSetup:
    """HASEL actuator, voltages from just above the zipping threshold to V_max."""
    v_max = plant.params.V_max_V
    v_th = plant.threshold_voltage_V()
    u_min = v_th + 0.1 * (v_max - v_th)  # below threshold the stroke is 0: no SSM to learn
    return CaseSetup('hasel', u_min, v_max, dt_s=1e-3, duration_s=10.0 if quick else 30.0,
                     decay_s=0.5, n_levels=8, jump_fraction=0.3, trim_s=0.01,
                     param_order=1, dyn_order=1)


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


def run(quick: bool = False, seed: int = 0, hasel_params: HaselParams = HaselParams()):
    """Run every case; return (rows, traces)."""
    rows, traces = [], []
    sdof = SdofOscillator()
    s_setup = sdof_setup(quick)
    for rho in (0.1, 0.5, 1.2):
        r, tr = run_case(sdof, s_setup, sdof.static_response, rho, seed)
        rows.append(r)
        traces.append(tr)
    hasel = HaselActuator(hasel_params)
    r, tr = run_case(hasel, hasel_setup(hasel, quick), hasel.static_stroke_m, 0.13, seed)
    rows.append(r)
    traces.append(tr)
    return rows, traces


def format_table(rows) -> str:
    """Render the results as a fixed-width text table."""
    head = (f"{'case':<6} {'rho_target':>10} {'rho_forcing':>11} {'rho_measured':>12} "
            f"{'NMTE_SM %':>9} {'NMTE_aSSM %':>11} {'SM order':>8}  paper")
    lines = [head, '-' * len(head)]
    for r in rows:
        lines.append(
            f"{r['case']:<6} {r['rho_target']:>10.2f} {r['rho_forcing']:>11.3f} "
            f"{r['rho_measured']:>12.3f} {100 * r['nmte_sm']:>9.2f} "
            f"{100 * r['nmte_assm']:>11.2f} {r['sm_order']:>8d}  "
            f"{PAPER.get((r['case'], r['rho_target']), '')}")
    return '\n'.join(lines)


def plot(rows, traces, path: str):
    """Predicted vs true trajectories, one panel per case, like the paper's figures."""
    plt = common.pyplot()

    fig, axes = plt.subplots(len(rows), 1, figsize=(9, 2.6 * len(rows)))
    for ax, r, tr in zip(np.atleast_1d(axes), rows, traces):
        t = tr['t_s']
        sel = t <= t[0] + min(t[-1] - t[0], 15.0 if r['case'] == 'sdof' else 5.0)
        scale, unit = (1e3, 'mm') if r['case'] == 'hasel' else (1.0, '-')
        ax.plot(t[sel], scale * tr['y'][sel], 'k', lw=1.6, label='test trajectory')
        ax.plot(t[sel], scale * tr['sm'][sel], color='tab:orange', lw=1.2,
                label=f"SM ({100 * r['nmte_sm']:.2f} %)")
        ax.plot(t[sel], scale * tr['assm'][sel], '--', color='tab:green', lw=1.2,
                label=f"aSSM ({100 * r['nmte_assm']:.2f} %)")
        ax.set_title(f"{r['case']}: rho target {r['rho_target']}, "
                     f"measured {r['rho_measured']:.2f}", fontsize=9)
        ax.set_ylabel('stroke [mm]' if r['case'] == 'hasel' else 'x [-]')
        ax.legend(fontsize=7, loc='upper right')
    np.atleast_1d(axes)[-1].set_xlabel('t [s] (nondimensional for the SDOF)')
    common.save_figure(fig, path, dpi=110)


def main(argv=None) -> int:
    """Console entry point: ``bench_modeling [--out DIR] [--quick] [--seed N]``."""
    parser = common.parser(__doc__, 'results', 'folder for modeling.json/.png',
                           'shorter trajectories (< 1 min)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the random forcing')
    parser.add_argument('--hasel-params', metavar='YAML',
                        help='HaselParams overrides (see config/hasel_actuator.yaml)')
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    try:
        params = load_hasel_params(args.hasel_params) if args.hasel_params else HaselParams()
    except (OSError, ValueError) as exc:
        print(f'bench_modeling: {exc}', file=sys.stderr)
        return 2
    rows, traces = run(quick=args.quick, seed=args.seed, hasel_params=params)
    print(format_table(rows))
    os.makedirs(args.out, exist_ok=True)
    common.write_json(os.path.join(args.out, 'modeling.json'), rows, indent=2)
    plot(rows, traces, os.path.join(args.out, 'modeling.png'))
    print(f'wrote {args.out}/modeling.json and {args.out}/modeling.png '
          f'in {time.perf_counter() - t0:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
