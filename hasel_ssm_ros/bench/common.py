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
import json
import os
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

    kps = np.linspace(*log_kp, 3 if quick else 5)
    kis = np.linspace(*log_ki, 3 if quick else 6)
    best = min(((cost((a, b)), (a, b)) for a in kps for b in kis))
    res = minimize(cost, np.array(best[1]), method='Nelder-Mead',
                   options={'maxfev': 8 if quick else 30, 'xatol': 0.02, 'fatol': fatol,
                            'initial_simplex': np.array(best[1]) + np.array(
                                [[0.0, 0.0], [0.25, 0.0], [0.0, 0.25]])})
    z = res.x if res.fun <= best[0] else np.array(best[1])
    return (float(10 ** z[0]), float(10 ** z[1])), float(min(res.fun, best[0])), len(cache)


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
