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
Time the slow-manifold inverse ``V_ff = g^{-1}(theta_d)`` (Methods "Numerical inverse").

A 7th-order signed SM of the joint's shape (``u`` in V over [-8 kV, 8 kV], ``s`` in rad) is
inverted per scalar call (the feedforward's per-sample path) and vectorised; the table gives
the time per call / per sample in microseconds, median and 99th percentile over repeats.

Usage: ``python -m hasel_ssm_ros.bench.inverse --out results [--quick]``.
"""

import os
import sys
import timeit

from hasel_ssm_ros.bench import common
from hasel_ssm_ros.limits import V_MAX_V
from hasel_ssm_ros.model.slow_manifold import SlowManifold
import numpy as np


def _model() -> SlowManifold:
    u = np.linspace(-V_MAX_V, V_MAX_V, 4001)
    s = 0.6 * np.tanh(u / 5000.0) + 0.02 * np.sin(u / 3000.0)
    return SlowManifold.fit([(u, s)], order=7, output_unit='rad', monotone=True)


def run(quick: bool = False):
    """Return a list of timing rows ``{'path', 'n', 'median_us', 'p99_us'}``."""
    sm = _model()
    rng = np.random.default_rng(0)
    targets = rng.uniform(sm.s_min - 0.05, sm.s_max + 0.05, 1000).tolist()
    repeats = 20 if quick else 100
    rows = []
    calls = []
    for _ in range(repeats):
        t = timeit.timeit(lambda: [sm.inverse(x) for x in targets], number=1)
        calls.append(t / len(targets) * 1e6)
    rows.append({'path': 'scalar', 'n': 1, 'median_us': float(np.median(calls)),
                 'p99_us': float(np.percentile(calls, 99))})
    for n in (1000, 100000):
        arr = rng.uniform(sm.s_min, sm.s_max, n)
        per = [timeit.timeit(lambda: sm.inverse(arr), number=1) / n * 1e6
               for _ in range(max(5, repeats // 5))]
        rows.append({'path': 'vector', 'n': n, 'median_us': float(np.median(per)),
                     'p99_us': float(np.percentile(per, 99))})
    return rows, calls


def main(argv=None) -> int:
    """Console entry point: ``bench_inverse [--out DIR] [--quick]``."""
    parser = common.parser(__doc__, 'results', 'folder for inverse.json/.png', 'fewer repeats')
    args = parser.parse_args(argv)
    rows, calls = run(args.quick)
    print(f"{'path':<7} {'samples/call':>12} {'median us/sample':>17} {'p99 us/sample':>14}")
    for r in rows:
        print(f"{r['path']:<7} {r['n']:>12d} {r['median_us']:>17.3f} {r['p99_us']:>14.3f}")
    os.makedirs(args.out, exist_ok=True)
    common.write_json(os.path.join(args.out, 'inverse.json'), rows, indent=2)
    plt = common.pyplot()
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.hist(calls, bins=30)
    ax.set_xlabel('scalar inverse, mean us per call (one repeat of 1000 calls)')
    ax.set_ylabel('repeats')
    common.save_figure(fig, os.path.join(args.out, 'inverse.png'), dpi=100)
    print(f'wrote {args.out}/inverse.json and {args.out}/inverse.png')
    return 0


if __name__ == '__main__':
    sys.exit(main())
