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
bench_recording: what the recording protocol buys the trainer (the real muscle's condition).

::

    python -m hasel_ssm_ros.bench.recording --out results/recording

Records the forced condition (``config/peano_hasel_14_forced.yaml``, 100 Hz, 0-8 kV) under the
random forcing alone and under ``recording_protocol`` (same length, seed and knots), trains the
static SM and ``hysteresis_dynamic`` on each with the trainer, and scores them on 5 s holds
rising 0.5-8 kV and on an unseen family (sines of several amplitudes and a 0.2-10 Hz chirp).
Prints the table of doc/recording.md and writes ``recording.json`` and ``recording.png``.
"""

from __future__ import annotations

import os
import tempfile
import time

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.bench import common
from hasel_ssm_ros.bench.modeling import load_muscle_condition
from hasel_ssm_ros.interfaces import JOINT_STATE_TYPE, MUSCLE_COMMAND_TYPE
from hasel_ssm_ros.io.bags import BagWriter, joint_state, muscle_command
from hasel_ssm_ros.model.excitation import random_excitation, recording_protocol
from hasel_ssm_ros.model.metrics import nmte
from hasel_ssm_ros.plant.muscle import SingleMuscle
from hasel_ssm_ros.training import predict_trajectory, train
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
FORCED_PARAMS = os.path.join(HERE, '..', '..', 'config', 'peano_hasel_14_forced.yaml')
T_S_S = 0.01
"""The real recordings' 100 Hz."""
T0_NS = 1_700_000_000_000_000_000
NAME = 'hasel'
LAYOUT = {'muscles': itf.SINGLE, 'V_min_V': 0.0, 'joint_name': NAME}
"""The trainer's arguments for these bags (one muscle named ``hasel``)."""
HOLD_LEVELS_V = np.arange(500.0, 8001.0, 500.0)
HOLD_S = 5.0


def muscle_run(u_V, params_file: str = FORCED_PARAMS) -> np.ndarray:
    """Return the stroke in m of a fresh forced-condition muscle driven by ``u_V`` at 100 Hz."""
    hasel, rig = load_muscle_condition(params_file)
    return SingleMuscle(hasel, T_s_s=T_S_S, rig=rig).simulate(np.asarray(u_V, dtype=float))


def write_bag(path, u_V, s_m):
    """Write a single-muscle forced-response bag (joint_states + muscle_command) at 100 Hz."""
    names = itf.muscle_names(NAME, itf.SINGLE)
    with BagWriter(path) as bag:
        bag.add_topic('/joint_states', JOINT_STATE_TYPE)
        bag.add_topic('/muscle_command', MUSCLE_COMMAND_TYPE)
        for k, (v, s) in enumerate(zip(np.asarray(u_V).tolist(), np.asarray(s_m).tolist())):
            stamp = T0_NS + k * 10_000_000
            bag.write('/joint_states', stamp, joint_state(stamp, [NAME], [s]))
            bag.write('/muscle_command', stamp + 1, muscle_command(stamp, names, (v, 0.0, 1, 0)))
    return path


def unseen_family() -> np.ndarray:
    """Return sines of several amplitudes and frequencies and a 0.2-10 Hz chirp, 1-7.2 kV."""
    t = np.arange(0.0, 20.0, T_S_S)
    parts = [1000.0 + (hi - 1000.0) / 2 * (1 - np.cos(2 * np.pi * f * t))
             for hi, f in ((2000.0, 0.5), (4000.0, 0.5), (7000.0, 0.25), (7000.0, 1.0),
                           (6000.0, 3.0))]
    tc = np.arange(0.0, 60.0, T_S_S)
    f = 0.2 + 9.8 * tc / 60.0
    parts.append(1000.0 + 3100.0 * (1 - np.cos(2 * np.pi * np.cumsum(f) * T_S_S)))
    return np.concatenate([np.zeros(100)] + parts)


def run(duration_s: float = 300.0, seed: int = 2, knot_spacing_s: float = 1.0) -> list:
    """Return one row per (recording, model type); see the module docstring."""
    u_te = unseen_family()
    s_te = muscle_run(u_te)
    n = int(round(HOLD_S / T_S_S))
    u_h = np.repeat(HOLD_LEVELS_V, n)
    s_h = muscle_run(u_h)[n - 1::n]
    recordings = {
        'random': random_excitation(duration_s, T_S_S, 0.0, 8000.0, knot_spacing_s,
                                    seed=seed, u_start=0.0)[1],
        'protocol': recording_protocol(duration_s, T_S_S, 0.0, 8000.0, knot_spacing_s,
                                       seed)[1]}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, u in recordings.items():
            bag = write_bag(os.path.join(tmp, name), u, muscle_run(u))
            for kind in ('slow_manifold', 'hysteresis_dynamic'):
                res = train(bag, model_type=kind, **LAYOUT)
                model = res.model
                holds = (np.asarray(model.predict(HOLD_LEVELS_V)) if kind == 'slow_manifold'
                         else predict_trajectory(model, u_h, T_S_S)[n - 1::n])
                unseen = predict_trajectory(model, u_te, T_S_S)
                rows.append({'recording': name, 'model_type': res.model_type,
                             'nmte_holdout': float(res.nmte_holdout),
                             'nmte_unseen': float(nmte(s_te, unseen)),
                             'hold_max_error_mm': float(1e3 * np.max(np.abs(holds - s_h))),
                             'at_0_5kV_mm': float(1e3 * holds[0]),
                             'truth_0_5kV_mm': float(1e3 * s_h[0]),
                             'holds_mm': [float(1e3 * v) for v in holds],
                             'truth_holds_mm': [float(1e3 * v) for v in s_h]})
    return rows


def format_table(rows: list) -> str:
    """Return the printed table."""
    out = [f'{"recording":<9} {"model":<19} {"held out":>9} {"unseen":>8} {"worst hold":>10} '
           f'{"at 0.5 kV":>10}']
    for r in rows:
        out.append(f'{r["recording"]:<9} {r["model_type"]:<19} {100 * r["nmte_holdout"]:8.2f}% '
                   f'{100 * r["nmte_unseen"]:7.2f}% {r["hold_max_error_mm"]:7.2f} mm '
                   f'{r["at_0_5kV_mm"]:7.2f} mm (truth {r["truth_0_5kV_mm"]:.2f})')
    return '\n'.join(out)


def plot(rows: list, path: str) -> None:
    """Draw each model's hold curve against the settled truth."""
    plt = common.pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    kv = 1e-3 * HOLD_LEVELS_V
    ax.plot(kv, rows[0]['truth_holds_mm'], 'k-o', lw=2, label='settled (5 s holds)')
    for r in rows:
        ax.plot(kv, r['holds_mm'], '--' if r['recording'] == 'random' else '-',
                label=f'{r["model_type"]}, {r["recording"]}')
    ax.set_xlabel('V [kV]')
    ax.set_ylabel('stroke [mm]')
    ax.set_title('static map learnt from each recording')
    ax.legend(fontsize=8)
    common.save_figure(fig, path, 110)


def main(argv=None) -> int:
    """Run the benchmark from the command line (``argv``: default ``sys.argv[1:]``)."""
    parser = common.parser(__doc__, 'results/recording', 'output directory',
                           'reduced run (120 s recordings)')
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    rows = run(duration_s=120.0 if args.quick else 300.0)
    print(format_table(rows))
    common.write_results(args.out, 'recording', {'rows': rows},
                         lambda png: plot(rows, png), t0)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
