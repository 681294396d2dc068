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
The real muscle's figures, measured on a simulated single muscle by the same protocols.

The figures (:data:`MEASURED`) were measured on real recordings of the 14-pouch Peano-HASEL
with its 155 g load at 100 Hz (an open data set; the recordings stay outside the repo): the
static map of 5 s holds and the creep within them, a 5.5 kV step, 1-7.2 kV sines and chirps
(resonance, a linear second-order fit), and the falling-minus-rising stroke of slow cycles
(hysteresis).  :func:`figures` runs each protocol on a
:class:`~hasel_ssm_ros.plant.muscle.SingleMuscle` at 1 kHz, noise-free, and :func:`compare`
sets the results beside the measurements with the tolerance of each (issue 25: the hold curve
within 0.3 mm per point, the resonance within 1 Hz, the hysteresis widths within 0.3 mm, the
rest within 15 %).  ``bench_modeling`` prints the table for ``config/peano_hasel_14_forced.yaml``;
the protocols are documented in ``doc/hasel_model.md``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Dict, List, Optional

from hasel_ssm_ros.plant.hasel import HaselParams
from hasel_ssm_ros.plant.muscle import MuscleRig, SingleMuscle
import numpy as np

T_S_S = 1e-3
"""Sample period of every protocol in s (the simulator's 1 kHz)."""

HOLD_KV = tuple(0.5 * i for i in range(1, 17))
"""Hold voltages in kV: 0.5 to 8 kV in steps of 0.5 kV, each held 5 s, rising."""
HOLD_S = 5.0
"""Length of each hold in s."""
CYCLE_LOW_V = 1000.0
"""Lower end of the hysteresis cycles and of the sines and chirps in V."""
CYCLE_HIGH_KV = (2.0, 4.0, 7.0)
"""Upper ends of the hysteresis cycles in kV (1-2, 1-4 and 1-7 kV)."""
CYCLE_FREQUENCIES_HZ = (0.25, 0.5, 1.0)
"""Cycle frequencies whose widths are extrapolated (linearly in f) to zero frequency."""
SINE_HIGH_V = 7200.0
"""Upper end of the sines and chirps in V."""

MEASURED = {
    'hold_mm': (0.03, 0.35, 0.96, 1.82, 2.73, 3.58, 4.35, 5.12, 5.91, 6.64, 7.26, 7.81, 8.38,
                8.82, 9.42, 9.90),
    'creep_mm_per_5s': (0.04, 0.14),
    'step_final_mm': 7.15,
    'step_rise_s': 0.11,
    'sine_7hz_pp_mm': 13.7,
    'resonance_hz': (8.3, 8.4),
    'fit_natural_hz': 11.5,
    'fit_damping_ratio': 0.56,
    'hysteresis_mm': (0.72, 1.17, 1.76),
    'hysteresis_1hz_mm': (0.27, 2.07),
}
"""The real muscle's figures (issue 25), strokes in mm."""


def _run(params: HaselParams, rig: MuscleRig, u_V: np.ndarray) -> np.ndarray:
    """Return the noise-free stroke in mm of a fresh muscle driven by ``u_V`` at 1 kHz."""
    muscle = SingleMuscle(params, T_s_s=T_S_S, rig=replace(rig, sensor_noise_m=0.0))
    return 1e3 * muscle.simulate(u_V)


def holds(params: HaselParams, rig: MuscleRig):
    """
    Return the settled stroke at each hold and the creep within it, both in mm.

    A rising staircase over :data:`HOLD_KV`, :data:`HOLD_S` each; the settled stroke is the
    mean of a hold's last 0.1 s, its creep the stroke at its end less the stroke 0.5 s after
    its step (when the step's transient has rung out).
    """
    n = int(round(HOLD_S / T_S_S))
    y = _run(params, rig, np.repeat(np.array(HOLD_KV) * 1e3, n)).reshape(len(HOLD_KV), n)
    return y[:, -100:].mean(axis=1), y[:, -1] - y[:, int(0.5 / T_S_S)]


def step(params: HaselParams, rig: MuscleRig, start_V: float = 900.0,
         step_V: float = 5500.0) -> Dict[str, float]:
    """
    Return a step's start, final stroke in mm, 10-90 % rise in s and overshoot in %.

    The muscle holds ``start_V`` for 3 s (the record's step starts from 0.21 mm, about
    0.9 kV on its hold curve), then ``step_V`` for 3 s; the final stroke is the last sample.
    """
    n = 3000
    y = _run(params, rig, np.concatenate([np.full(n, start_V), np.full(n, step_V)]))
    y0, y1, s = y[n - 1], y[-1], y[n:]
    lo, hi = y0 + 0.1 * (y1 - y0), y0 + 0.9 * (y1 - y0)
    rise = (int(np.argmax(s >= hi)) - int(np.argmax(s >= lo))) * T_S_S
    return {'start_mm': float(y0), 'final_mm': float(y1), 'rise_s': float(rise),
            'overshoot_pct': float(100.0 * (s.max() - y1) / (y1 - y0))}


def sine_pp_mm(params: HaselParams, rig: MuscleRig, frequency_hz: float = 7.0,
               duration_s: float = 3.0) -> float:
    """Return the stroke's peak-to-peak in mm over the last 1 s of a 1-7.2 kV sine."""
    t = np.arange(int(round(duration_s / T_S_S))) * T_S_S
    mid, amp = 0.5 * (CYCLE_LOW_V + SINE_HIGH_V), 0.5 * (SINE_HIGH_V - CYCLE_LOW_V)
    y = _run(params, rig, mid - amp * np.cos(2.0 * np.pi * frequency_hz * t))
    tail = y[t > duration_s - 1.0]
    return float(tail.max() - tail.min())


def chirp(params: HaselParams, rig: MuscleRig, f0_hz: float = 0.2, f1_hz: float = 10.0,
          duration_s: float = 40.0) -> Dict[str, float]:
    """
    Return a 1-7.2 kV linear chirp's resonance and a linear second-order fit of it.

    ``resonance_hz``: the frequency, above 3 Hz, of the largest peak-to-peak stroke in
    0.5 s windows.  ``fit_natural_hz`` and ``fit_damping_ratio``: the poles of an ARX(2, 2)
    model with a constant, fitted by least squares on the record resampled to 100 Hz (the
    real recordings' rate), as a continuous second-order system.
    """
    t = np.arange(int(round(duration_s / T_S_S))) * T_S_S
    phase = 2.0 * np.pi * (f0_hz * t + 0.5 * (f1_hz - f0_hz) / duration_s * t * t)
    mid, amp = 0.5 * (CYCLE_LOW_V + SINE_HIGH_V), 0.5 * (SINE_HIGH_V - CYCLE_LOW_V)
    u = mid - amp * np.cos(phase)
    y = _run(params, rig, u)
    f = f0_hz + (f1_hz - f0_hz) * t / duration_s
    w = 500
    starts = range(0, len(t) - w, w // 2)
    pp = np.array([y[i:i + w].max() - y[i:i + w].min() for i in starts])
    fc = np.array([f[i + w // 2] for i in starts])
    above = fc >= 3.0
    ud, yd = u[::10], y[::10]
    A = np.column_stack([yd[1:-1], yd[:-2], ud[1:-1], ud[:-2], np.ones(len(yd) - 2)])
    a1, a2 = np.linalg.lstsq(A, yd[2:], rcond=None)[0][:2]
    s = np.log(np.roots([1.0, -a1, -a2]).astype(complex)) / 0.01
    wn = float(np.sqrt(abs(s[0] * s[1])))
    return {'resonance_hz': float(fc[above][np.argmax(pp[above])]),
            'fit_natural_hz': wn / (2.0 * np.pi),
            'fit_damping_ratio': float(-(s[0].real + s[1].real) / (2.0 * wn))}


def hysteresis_mm(params: HaselParams, rig: MuscleRig, high_V: float,
                  frequencies_hz=CYCLE_FREQUENCIES_HZ, cycles: int = 3):
    """
    Return the falling-minus-rising stroke at mid-voltage of 1 kV-``high_V`` cycles, in mm.

    Triangular cycles after a 0.5 s ramp to 1 kV; the last of ``cycles`` is measured at each
    frequency.  Returns ``(width extrapolated to 0 Hz, {frequency: width})``.
    """
    mid = 0.5 * (CYCLE_LOW_V + high_V)
    widths = {}
    for f in frequencies_hz:
        n = int(round(1.0 / (f * T_S_S)))
        phase = (np.arange(n * cycles) * T_S_S * f) % 1.0
        tri = np.where(phase < 0.5, 2.0 * phase, 2.0 - 2.0 * phase)
        u = CYCLE_LOW_V + (high_V - CYCLE_LOW_V) * tri
        y = _run(params, rig, np.concatenate([np.linspace(0.0, CYCLE_LOW_V, 500), u]))[500:]
        last = slice(n * (cycles - 1), n * cycles)
        ul, yl, rising = u[last], y[last], phase[last] < 0.5
        y_up = np.interp(mid, ul[rising], yl[rising])
        y_down = np.interp(mid, ul[~rising][::-1], yl[~rising][::-1])
        widths[float(f)] = float(y_down - y_up)
    fr = np.array(list(widths))
    coef = np.polyfit(fr, np.array(list(widths.values())), 1)
    return float(np.polyval(coef, 0.0)), widths


def figures(params: HaselParams, rig: Optional[MuscleRig] = None) -> dict:
    """Run every protocol; return the simulated figures keyed as :data:`MEASURED`."""
    rig = MuscleRig() if rig is None else rig
    settled, creep = holds(params, rig)
    st = step(params, rig)
    ch = chirp(params, rig)
    hyst = [hysteresis_mm(params, rig, 1e3 * kv) for kv in CYCLE_HIGH_KV]
    mid = slice(2, len(HOLD_KV))   # holds above the threshold region
    return {
        'hold_mm': [float(v) for v in settled],
        'creep_mm_per_5s': (float(np.min(creep[mid])), float(np.max(creep[mid]))),
        'step_final_mm': st['final_mm'], 'step_rise_s': st['rise_s'],
        'step_start_mm': st['start_mm'], 'step_overshoot_pct': st['overshoot_pct'],
        'sine_7hz_pp_mm': sine_pp_mm(params, rig),
        'resonance_hz': ch['resonance_hz'], 'fit_natural_hz': ch['fit_natural_hz'],
        'fit_damping_ratio': ch['fit_damping_ratio'],
        'hysteresis_mm': [w0 for w0, _ in hyst],
        'hysteresis_1hz_mm': [w[1.0] for _, w in hyst],
    }


def compare(sim: dict) -> List[dict]:
    """
    Set each simulated figure beside the measured one; one row per figure.

    Each row: ``figure``, ``measured``, ``simulated`` (text), ``tolerance`` and ``ok``.
    """
    m = MEASURED
    rows = []

    def row(name, measured, simulated, tolerance, ok):
        rows.append({'figure': name, 'measured': measured, 'simulated': simulated,
                     'tolerance': tolerance, 'ok': bool(ok)})

    err = np.abs(np.array(sim['hold_mm']) - np.array(m['hold_mm']))
    worst = HOLD_KV[int(np.argmax(err))]
    row('hold curve 0.5-8 kV [mm]', '0.03 .. 9.90',
        f"{sim['hold_mm'][0]:.2f} .. {sim['hold_mm'][-1]:.2f} (worst {err.max():.2f} off at "
        f'{worst:g} kV)', '0.3 mm per point', err.max() <= 0.3)
    lo, hi = m['creep_mm_per_5s']
    c_lo, c_hi = sim['creep_mm_per_5s']
    row('creep within a hold [mm/5 s]', f'{lo:.2f}-{hi:.2f}', f'{c_lo:.3f}-{c_hi:.3f}',
        'inside, 15 % wider', c_lo >= 0.85 * lo and c_hi <= 1.15 * hi)
    for key, name, unit in (('step_final_mm', '5.5 kV step: final', 'mm'),
                            ('step_rise_s', '5.5 kV step: 10-90 % rise', 's'),
                            ('sine_7hz_pp_mm', '1-7.2 kV sine at 7 Hz: peak-to-peak', 'mm'),
                            ('fit_natural_hz', 'linear 2nd-order fit: natural frequency', 'Hz'),
                            ('fit_damping_ratio', 'linear 2nd-order fit: damping ratio', '')):
        unit_txt = f' [{unit}]' if unit else ''
        row(name + unit_txt, f'{m[key]:g}', f'{sim[key]:.3g}', '15 %',
            abs(sim[key] - m[key]) <= 0.15 * m[key])
    r_lo, r_hi = m['resonance_hz']
    row('chirp resonance [Hz]', f'{r_lo:g}-{r_hi:g}', f"{sim['resonance_hz']:.2f}", '1 Hz',
        r_lo - 1.0 <= sim['resonance_hz'] <= r_hi + 1.0)
    for kv, meas, got in zip(CYCLE_HIGH_KV, m['hysteresis_mm'], sim['hysteresis_mm']):
        row(f'hysteresis 1-{kv:g} kV at 0 Hz [mm]', f'{meas:.2f}', f'{got:.2f}', '0.3 mm',
            abs(got - meas) <= 0.3)
    h_lo, h_hi = m['hysteresis_1hz_mm']
    got = sim['hysteresis_1hz_mm']
    row('hysteresis at 1 Hz, 1-2 .. 1-7 kV [mm]', f'{h_lo:.2f}-{h_hi:.2f}',
        f'{min(got):.2f}-{max(got):.2f}', '0.3 mm at each end',
        abs(min(got) - h_lo) <= 0.3 and abs(max(got) - h_hi) <= 0.3)
    return rows


def format_table(rows: List[dict]) -> str:
    """Return the comparison as a fixed-width text table."""
    lines = [f"{'figure':<46} {'measured':>13} {'simulated':>34} {'tolerance':>18}  ok"]
    for r in rows:
        lines.append(f"{r['figure']:<46} {r['measured']:>13} {r['simulated']:>34} "
                     f"{r['tolerance']:>18}  {'yes' if r['ok'] else 'NO'}")
    return '\n'.join(lines)
