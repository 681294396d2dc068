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

"""What every benchmark's ``main`` does alike: its command line, its JSON and PNG, its plot."""

import argparse
import contextlib
import json
import math
import os
import subprocess
import sys
import time

import numpy as np
from scipy.optimize import minimize


def parser(doc: str, out_default, out_help: str, quick_help: str) -> argparse.ArgumentParser:
    """
    Return a benchmark's argument parser with the ``--out`` and ``--quick`` options.

    Parameters
    ----------
    doc : str
        The benchmark module's docstring: its first paragraph is the description.
    out_default : str or None
        Default output folder (None: write nothing unless ``--out`` is given).
    out_help, quick_help : str
        Help texts of ``--out`` and ``--quick``.

    """
    parser = argparse.ArgumentParser(description=doc.strip().split('\n\n')[0])
    parser.add_argument('--out', default=out_default, help=out_help)
    parser.add_argument('--quick', action='store_true', help=quick_help)
    return parser


MAX_JOINTS = 16
"""Most joints a bench's ``--joints`` takes."""


def add_joints_option(parser: argparse.ArgumentParser, help_text: str) -> None:
    """Add ``--joints N[,N...]`` (default 1) to a bench's parser; see :func:`joint_counts`."""
    parser.add_argument('--joints', default='1', metavar='N[,N...]',
                        help=f'{help_text} (default %(default)s)')


def joint_counts(parser: argparse.ArgumentParser, prog: str, value: str) -> tuple:
    """
    Return the joint counts of a ``--joints`` value; exit with status 2 naming it if bad.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The bench's parser (its ``exit`` is called on a bad value).
    prog : str
        The bench's name, first in the message.
    value : str
        What was given: numbers in 1..:data:`MAX_JOINTS` separated by commas.

    """
    try:
        counts = tuple(int(n) for n in value.split(','))
    except ValueError:
        counts = ()
    if not counts or min(counts) < 1 or max(counts) > MAX_JOINTS:
        parser.exit(2, f'{prog}: --joints must be numbers in 1..{MAX_JOINTS} separated by '
                    f'commas, got {value!r}\n')
    return counts


BUSY_LOOP_MARK = 'hasel_ssm_ros busy loop'
"""In the command line of every :func:`busy_loops` process (to find one left behind)."""


BUSY_LOOP_CODE = ('import os, sys\n'
                  'parent = int(sys.argv[1])   # the starter (it may be gone already)\n'
                  '# normal scheduling even when started by a SCHED_FIFO process (inherited)\n'
                  'os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))\n'
                  'while os.getppid() == parent:   # orphaned (the bench killed): end\n'
                  f'    for _ in range(200000): pass  # {BUSY_LOOP_MARK}\n')
"""One busy loop: a whole core at normal scheduling, until the bench that started it (its
first argument) is not its parent any more: it checks every ~5 ms, so a SIGKILLed bench leaves
no loop running, even one killed before the loop's interpreter had started."""


def start_busy_loops(n: int) -> list:
    """
    Start ``n`` busy loops (:data:`BUSY_LOOP_CODE`, one process each); return their handles.

    The caller kills them (:func:`busy_loops` does, however its block ends); should it die
    first, each loop ends by itself within milliseconds.

    Parameters
    ----------
    n : int
        Number of loops (0: none).

    """
    if n < 0:
        raise ValueError(f'--load {n}: expected a number of busy loops >= 0')
    return [subprocess.Popen([sys.executable, '-c', BUSY_LOOP_CODE, str(os.getpid())],
                             stdin=subprocess.DEVNULL) for _ in range(n)]


@contextlib.contextmanager
def busy_loops(n: int):
    """
    Run ``n`` busy loops (one process each, always normal scheduling) while the block runs.

    The load a musculoskeletal robot's other software puts on the control computer, as the
    benches measure it (``--load N``): each loop wants a whole core.  They are killed when
    the block ends, however it ends, and end by themselves if this process dies.

    Parameters
    ----------
    n : int
        Number of loops (0: none).

    """
    procs = start_busy_loops(n)
    try:
        yield procs
    finally:
        for proc in procs:
            proc.kill()
        for proc in procs:
            proc.wait()


def write_json(path: str, data, indent: int = 1, **kwargs) -> None:
    """Write ``data`` to the JSON file ``path`` (``kwargs``: more of ``json.dump``'s)."""
    with open(path, 'w', encoding='utf-8') as f:
        json.dump(data, f, indent=indent, **kwargs)


def write_results(out: str, name: str, data, plot, t0: float) -> None:
    """
    Write ``OUT/<name>.json`` and ``OUT/<name>.png``; print that, and the time since ``t0``.

    Parameters
    ----------
    out : str
        Output folder (made if missing).
    name : str
        Base name of both files.
    data : object
        What the JSON holds.
    plot : callable
        ``plot(png_path)`` draws the PNG.
    t0 : float
        ``time.perf_counter()`` at the benchmark's start.

    """
    os.makedirs(out, exist_ok=True)
    write_json(os.path.join(out, f'{name}.json'), data)
    plot(os.path.join(out, f'{name}.png'))
    print(f'wrote {out}/{name}.json, {name}.png in {time.perf_counter() - t0:.0f} s')


def plot_command_split(ax, t_s, V_ff_V, V_fb_V, V_applied_V, applied_label: str) -> None:
    """
    Draw the ff+fb command split (``V_ff``, ``V_fb`` and the applied command, in kV) on ``ax``.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The panel.
    t_s : array_like
        Sample times in s.
    V_ff_V, V_fb_V, V_applied_V : array_like
        The contributions and the applied command in V.
    applied_label : str
        Legend of the applied command (for example 'applied u').

    """
    ax.plot(t_s, np.asarray(V_ff_V) / 1e3, label='V_ff')
    ax.plot(t_s, np.asarray(V_fb_V) / 1e3, label='V_fb')
    ax.plot(t_s, np.asarray(V_applied_V) / 1e3, 'k', lw=0.6, label=applied_label)
    ax.set(xlabel='t [s]', ylabel='voltage [kV]', title='ff+fb command split')
    ax.legend(fontsize=8)


def _log_grid(log_kp, log_ki, quick: bool):
    """Return the ``(log10 k_p, log10 k_i)`` grid of the tuners (3 x 3 quick, else 5 x 6)."""
    kps = np.linspace(*log_kp, 3 if quick else 5)
    kis = np.linspace(*log_ki, 3 if quick else 6)
    return [(a, b) for a in kps for b in kis]


def _nelder_mead(cost, start, quick: bool, fatol: float):
    """Refine from ``start`` in ``log10`` space (8 evaluations quick, else 30); return scipy's."""
    start = np.array(start, dtype=float)
    return minimize(cost, start, method='Nelder-Mead',
                    options={'maxfev': 8 if quick else 30, 'xatol': 0.02, 'fatol': fatol,
                             'initial_simplex': start + np.array([[0.0, 0.0], [0.25, 0.0],
                                                                  [0.0, 0.25]])})


def tune_pi(cost_of, log_kp, log_ki, quick: bool = False, fatol: float = 1e-3):
    """
    Tune PI gains ``(k_p, k_i)`` for minimal cost: a log grid, then Nelder-Mead in ``log10``.

    Parameters
    ----------
    cost_of : callable
        ``cost_of((k_p, k_i))`` -> float, one closed-loop run (for example its RMS error);
        each gain pair (rounded to 0.001 in ``log10``) is run once.
    log_kp, log_ki : (float, float)
        ``log10`` ranges of the grid (3 points each with ``quick``, else 5 and 6).
    quick : bool, optional
        Coarser grid and 8 instead of 30 Nelder-Mead evaluations.
    fatol : float, optional
        Nelder-Mead's absolute tolerance on the cost.

    Returns
    -------
    gains : tuple of float
        ``(k_p, k_i)``.
    cost : float
        The cost with these gains.
    n_runs : int
        Closed-loop runs spent.

    """
    cache = {}

    def cost(z):
        key = (round(float(z[0]), 3), round(float(z[1]), 3))
        if key not in cache:
            cache[key] = cost_of((10 ** key[0], 10 ** key[1]))
        return cache[key]

    best = min((cost(z), z) for z in _log_grid(log_kp, log_ki, quick))
    res = _nelder_mead(cost, best[1], quick, fatol)
    z = res.x if res.fun <= best[0] else np.array(best[1])
    return (float(10 ** z[0]), float(10 ** z[1])), float(min(res.fun, best[0])), len(cache)


def loop_is_robust(nominal: dict, doubled: dict, rms_factor: float = 1.25,
                   osc_factor: float = 2.0, osc_floor: float = 0.0) -> bool:
    """
    Return True if a loop stays stable and calm with its gains doubled (a gain margin of 2).

    The measurable criterion: with the gains doubled the run does not trip the safety
    stage, its RMS error is at most ``rms_factor`` times the nominal one (a loop near its
    stability limit rings, and its error grows), and its oscillation (the RMS of the error's
    fast part, ``osc``) is at most ``max(osc_factor * nominal, osc_floor)`` (no limit cycle).

    Parameters
    ----------
    nominal, doubled : dict
        ``{'rms': float, 'osc': float, 'tripped': bool}`` of the run with the gains and with
        twice the gains (any one unit, the same for both).
    rms_factor, osc_factor : float, optional
        Allowed growth of the RMS error and of the oscillation.
    osc_floor : float, optional
        Oscillation always accepted (the sensor noise's share), in the unit of ``osc``.

    """
    if nominal['tripped'] or doubled['tripped']:
        return False
    if not doubled['rms'] <= rms_factor * nominal['rms']:
        return False
    return bool(doubled['osc'] <= max(osc_factor * nominal['osc'], osc_floor))


def tune_pi_robust(evaluate, log_kp, log_ki, n_plants: int, quick: bool = False,
                   fatol: float = 1e-3, **criterion):
    """
    Tune PI gains for minimal cost on plant 0 that stay robust on every plant, gains doubled.

    The search of :func:`tune_pi` (a log grid, then Nelder-Mead in ``log10``) on the cost of
    plant 0, constrained: gains are admissible only if :func:`loop_is_robust` holds for the
    runs with the gains and with twice the gains on each of the ``n_plants`` plants (plant 0,
    the one tuned on, and the perturbed ones, e.g. +-10 % variants).  The constraint is
    checked lazily, only for gains better than the best admissible ones so far, cheapest
    first (the doubled gains on plant 0), and an inadmissible pair costs its own cost plus
    a penalty of ten times the best admissible cost so far, so the simplex moves back into
    the admissible set.

    Parameters
    ----------
    evaluate : callable
        ``evaluate((k_p, k_i), plant)`` -> ``{'rms': float, 'osc': float, 'tripped':
        bool}``, one closed-loop run on plant ``plant`` (0 .. ``n_plants - 1``); each (gains,
        plant) pair is run once.  The cost is ``rms``, or 1e3 for a run that trips.
    log_kp, log_ki : (float, float)
        ``log10`` ranges of the grid (3 points each with ``quick``, else 5 and 6).
    n_plants : int
        Plants the robustness is checked on (>= 1).
    quick : bool, optional
        Coarser grid and 8 instead of 30 Nelder-Mead evaluations.
    fatol : float, optional
        Nelder-Mead's absolute tolerance on the cost.
    **criterion
        Keyword arguments of :func:`loop_is_robust`.

    Returns
    -------
    gains : tuple of float
        ``(k_p, k_i)``; the lowest-cost grid pair if none is admissible (``robust`` False).
    cost : float
        Cost of plant 0 with these gains.
    n_runs : int
        Closed-loop runs spent.
    robust : bool
        Whether the returned gains meet the constraint.

    """
    runs = {}

    def run(key, plant):
        if (key, plant) not in runs:
            runs[(key, plant)] = evaluate((10 ** key[0], 10 ** key[1]), plant)
        return runs[(key, plant)]

    def cost_of(r):
        return 1e3 if r['tripped'] else float(r['rms'])

    def admissible(key):
        double = (round(key[0] + math.log10(2.0), 3), round(key[1] + math.log10(2.0), 3))
        for plant in range(n_plants):
            if not loop_is_robust(run(key, plant), run(double, plant), **criterion):
                return False
        return True

    state = {'best': math.inf, 'key': None}
    verdict = {}

    def cost(z):
        key = (round(float(z[0]), 3), round(float(z[1]), 3))
        c = cost_of(run(key, 0))
        if c < state['best']:
            if key not in verdict:
                verdict[key] = admissible(key)
            if verdict[key]:
                state['best'], state['key'] = c, key
                return c
        if verdict.get(key) is False:
            return c + 10.0 * (state['best'] if math.isfinite(state['best']) else 1e3)
        return c

    keys = [(round(a, 3), round(b, 3)) for a, b in _log_grid(log_kp, log_ki, quick)]
    grid = sorted((cost_of(run(key, 0)), key) for key in keys)
    for _, key in grid:
        cost(np.array(key))
        if state['key'] is not None:
            break
    if state['key'] is None:
        key = grid[0][1]
        return (10 ** key[0], 10 ** key[1]), grid[0][0], len(runs), False
    _nelder_mead(cost, state['key'], quick, fatol)
    key = state['key']
    return (float(10 ** key[0]), float(10 ** key[1])), state['best'], len(runs), True


def save_figure(fig, path: str, dpi: int) -> None:
    """Lay out ``fig``, write it to the PNG ``path`` at ``dpi`` and close it."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)


def pyplot():
    """Return ``matplotlib.pyplot`` on the non-interactive Agg backend."""
    import matplotlib  # lazy: slow to import; only a plot needs it (not --help, not a run)
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt  # lazy: as matplotlib
    return plt
