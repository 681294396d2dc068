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
Benchmark of model updates on a running ``feedforward``: refusals, acceptances, control stall.

Cases (the ``model`` parameter's value): a 10 MB string (a 2-million-coefficient list), deep
nesting (8000 levels, within the length bound), a 400-digit integer for ``u_min``, ``n_grid =
10**13``, an order-300000 model (1.5 MB), the largest valid model (32 coefficients, ``n_grid
= MAX_N_GRID``) and a small valid one (order 3); each is refused or accepted.  Per case:

* ``callback_ms``: the node's own cost, ``Feedforward.set_parameters`` in THIS process (no
  DDS), median of a few runs: what the node bounds;
* ``deser_ms``: rclpy deserialising the ``SetParameters`` request (the typesupport work the
  node's executor does on a request before any callback: the node cannot bound it);
* ``service_ms``: request sent -> response received by a separate setter process, through
  ``/feedforward/set_parameters`` of a ``feedforward`` process (DDS transport, rclpy's
  deserialisation, the callback, the response);
* on the running graph (``joint_sim`` at 1 kHz with simulated-time stamps ``k`` ms and
  ``feedforward`` in their own processes; a probe in this process records both streams):
  ``missed``, the longest run of ``joint_states`` samples without a ``feedforward`` answer
  from 20 ms before the request to 0.5 s (``--quick``: 0.3 s) after the response, and
  ``late_max_ms``, the largest ``feedforward`` arrival minus the arrival of its
  ``joint_states`` sample in that window (the baseline row: the same over as many windows
  with no request as all the cases have, so that a loaded machine's own hiccups show there
  too);
* ``in_force_ms``: for an accepted model, response -> first ``feedforward`` output with the
  new model's ``V_ff`` (its inverse table is built off the control path).

Runs: ``quiet`` and ``loaded`` (two extra busy-loop processes for the run).  Prints a table,
writes ``DIR/model_update.json`` and ``DIR/model_update.png``.  Run: ``bench_model_update
--out results/`` (``--quick``: quiet only, fewer repetitions).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from hasel_ssm_interfaces.msg import FeedforwardState, JointReference
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.bench import common
from hasel_ssm_ros.bench.ros_graph import _stamp_ns, _stop_process
from hasel_ssm_ros.control.stages import FeedforwardStage
from hasel_ssm_ros.io.params import write_params_yaml
from hasel_ssm_ros.limits import V_MAX_V
from hasel_ssm_ros.model import slow_manifold as sm_mod
from hasel_ssm_ros.nodes.common import control_qos, joint_reference, make_executor
from hasel_ssm_ros.nodes.feedforward import Feedforward
import numpy as np
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

DOMAIN_ID = 74
THETA_D_RAD = 0.3
"""The reference held during the run."""
BASE = {'model_type': sm_mod.MODEL_TYPE, 'coefficients': [0.0, 1.2e-4, 0.0, 1e-13],
        'u_min': -8000.0, 'u_max': 8000.0, 'input_unit': 'V', 'output_unit': 'rad'}
"""The model in force when the run starts."""


def _model(**change) -> str:
    return json.dumps({**BASE, **change})


def cases(repeats: int = 1) -> list:
    """
    Return ``(name, texts)`` of every case, in the order they are set.

    A refused case repeats one text; an accepted one gets ``repeats`` different models (a
    value equal to the one in force would change nothing).
    """
    big = ('{"coefficients": [0.0, 1.2e-4, ' + '0.0, ' * 2_000_000 + 'NaN], "u_min": -8000.0, '
           '"u_max": 8000.0, "input_unit": "V", "output_unit": "rad"}')

    def largest(k):
        coef = [0.0, 1.5e-4 + 2e-6 * k] + [0.0] * (sm_mod.MAX_COEFFICIENTS - 3) + [1e-130]
        return _model(coefficients=coef, n_grid=sm_mod.MAX_N_GRID)

    refused = [
        ('10 MB string', big),
        ('deep nesting', '[' * 8000 + ']' * 8000),
        ('400-digit u_min', _model(u_min=-10 ** 400)),
        ('n_grid 10**13', _model(n_grid=10 ** 13)),
        ('order 300k', json.dumps({'coefficients': [0.0, 0.5] + [0.0] * 299_999, 'u_min': -1.0,
                                   'u_max': 1.0, 'input_unit': 'V', 'output_unit': 'rad'})),
    ]
    return [(name, [text] * repeats) for name, text in refused] + [
        ('largest valid', [largest(k) for k in range(repeats)]),
        ('small valid', [_model(coefficients=[0.0, 1.0e-4 - 2e-6 * k, 0.0, 1e-13])
                         for k in range(repeats)]),
    ]


def _v_ff(text: str) -> float:
    return FeedforwardStage(sm_mod.SlowManifold.from_json(text), V_MAX_V).compute(THETA_D_RAD)


# ---------------------------------------------------------------------------- in-process
def node_side(case_list) -> dict:
    """
    Time each case's ``set_parameters`` on a Feedforward node in this process (no DDS).

    The first refusal of a node is logged (rclpy's logger: about 0.6 ms), the next ones
    within a second are counted only: ``callback_max_ms`` is the logged one.

    Parameters
    ----------
    case_list : list
        ``(name, texts)`` pairs (see :func:`cases`).

    Returns
    -------
    dict
        Case name -> ``{'callback_ms', 'callback_max_ms', 'deser_ms', 'build_ms'}`` (medians
        over the texts; ``build_ms``: the table build after an acceptance, off the callback).

    """
    out = {}
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN_ID + 1)
    try:
        for name, texts in case_list:
            node = Feedforward(context=context, parameter_overrides=[
                Parameter('model', value=_model())])
            times, build = [], []
            for text in texts:
                param = Parameter('model', value=text)
                t0 = time.perf_counter()
                res = node.set_parameters([param])[0]
                times.append(time.perf_counter() - t0)
                if res.successful:
                    t1 = time.perf_counter()
                    node.wait_for_model(30.0)
                    build.append(time.perf_counter() - t1)
            node.destroy_node()
            value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=texts[0])
            req = SetParameters.Request(parameters=[ParameterMsg(name='model', value=value)])
            data = serialize_message(req)
            deser = []
            for _ in texts:
                t0 = time.perf_counter()
                deserialize_message(data, SetParameters.Request)
                deser.append(time.perf_counter() - t0)
            out[name] = {'callback_ms': 1e3 * float(np.median(times)),
                         'callback_max_ms': 1e3 * float(np.max(times)),
                         'deser_ms': 1e3 * float(np.median(deser)),
                         'build_ms': 1e3 * float(np.median(build)) if build else None}
    finally:
        rclpy.try_shutdown(context=context)
    return out


# ---------------------------------------------------------------------------- the setter
def setter_main(target: str, folder: str) -> int:
    """
    Run the setter process: set case ``k`` (``FOLDER/case<k>.json``) per stdin line ``k``.

    The requests are built before the run, so that at each send this process does little
    besides serialising the request (its CPU burst competes with the graph on a small
    machine).  Prints one JSON line per request: ``{"t_send_ns", "t_done_ns", "successful",
    "reason"}`` (``time.time_ns()``, the probe's clock).
    """
    requests = {}
    for name in os.listdir(folder):
        if name.startswith('case') and name.endswith('.json'):
            with open(os.path.join(folder, name), encoding='utf-8') as f:
                requests[int(name[4:-5])] = SetParameters.Request(parameters=[ParameterMsg(
                    name='model', value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                       string_value=f.read()))])
    rclpy.init()
    node = Node('model_update_setter')
    client = node.create_client(SetParameters, f'{target}/set_parameters')
    if not client.wait_for_service(timeout_sec=60.0):
        print(json.dumps({'error': f'{target} has no set_parameters service'}), flush=True)
        return 1
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print(json.dumps({'ready': True}), flush=True)
    for line in sys.stdin:
        t_send = time.time_ns()
        future = client.call_async(requests[int(line)])
        deadline = time.monotonic() + 60.0
        while not future.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        t_done = time.time_ns()
        res = future.result() if future.done() else None
        result = res.results[0] if res is not None and res.results else None
        print(json.dumps({'t_send_ns': t_send, 't_done_ns': t_done,
                          'successful': bool(result and result.successful),
                          'reason': (result.reason if result else 'no answer')[:200]}),
              flush=True)
    executor.remove_node(node)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# ---------------------------------------------------------------------------- the graph
def _runs(js, ff, t0_ns, t1_ns):
    """Return (longest unanswered run in samples, max ff lateness in ms) over a window."""
    stamps = [s for a, s in js if t0_ns <= a <= t1_ns]
    if not stamps:
        return None, None
    answered = {s: a for a, s, _ in ff}
    arrival = {s: a for a, s in js}
    run = longest = 0
    late = []
    for s in stamps:
        if s in answered:
            run = 0
            late.append((answered[s] - arrival[s]) * 1e-6)
        else:
            run += 1
            longest = max(longest, run)
    return longest, (max(late) if late else None)


class _Lines:
    """Complete lines from a pipe, read without blocking."""

    def __init__(self, fd: int):
        self._fd = fd
        self._buf = b''
        os.set_blocking(fd, False)

    def poll(self) -> list:
        try:
            chunk = os.read(self._fd, 65536)
        except BlockingIOError:
            chunk = b''
        self._buf += chunk
        *done, self._buf = self._buf.split(b'\n')
        return [d.decode() for d in done if d.strip()]


def _row(name, windows, answers, in_force) -> dict:
    """Summarise the repetitions of one case (or of the baseline windows)."""
    missed = [w[0] for w in windows if w[0] is not None]
    late = [w[1] for w in windows if w[1] is not None]
    row = {'case': name, 'n': len(windows),
           'missed_max': int(max(missed)) if missed else None,
           'missed_median': float(np.median(missed)) if missed else None,
           'late_max_ms': float(max(late)) if late else None,
           'late_median_of_max_ms': float(np.median(late)) if late else None}
    if answers:
        ok = {a['successful'] for a in answers}
        row['accepted'] = ok.pop() if len(ok) == 1 else None
        row['reason'] = answers[-1]['reason'][:120]
        row['service_ms'] = float(np.median([(a['t_done_ns'] - a['t_send_ns']) * 1e-6
                                             for a in answers]))
        row['service_max_ms'] = float(max((a['t_done_ns'] - a['t_send_ns']) * 1e-6
                                          for a in answers))
        row['in_force_ms'] = float(np.nanmedian(in_force)) if in_force else None
        row['in_force_max_ms'] = float(np.nanmax(in_force)) if in_force else None
    return row


def graph_run(case_list, busy: int, repeats: int, settle_s: float = 0.5) -> list:
    """
    Set every case on a running graph; return one row per case (and a baseline row).

    Parameters
    ----------
    case_list : list
        ``(name, texts)`` pairs (see :func:`cases`).
    busy : int
        Extra busy-loop processes started for the run.
    repeats : int
        Requests per case; the baseline has as many windows (of ``settle_s``) as all the
        cases together, so that its tail compares with theirs.
    settle_s : float, optional
        Time after each response that counts to its window, in s.

    """
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN_ID))
    busy_loops = common.start_busy_loops(busy)      # they end by themselves if this dies
    procs = []
    tmp = tempfile.mkdtemp(prefix='bench_model_update_')
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN_ID)
    rows = []
    try:
        # everything this process computes or writes is done before the graph runs: a busy
        # probe process would delay its own arrival stamps
        plan, n = [], 0
        for name, texts in case_list:
            prepared = []
            for text in texts:
                path = os.path.join(tmp, f'case{n}.json')
                n += 1
                with open(path, 'w', encoding='utf-8') as f:
                    f.write(text)
                try:
                    want = _v_ff(text)
                except ValueError:
                    want = None
                prepared.append((n - 1, want))
            plan.append((name, prepared))
        py = [sys.executable, '-m']
        procs.append(subprocess.Popen(py + ['hasel_ssm_ros.nodes.joint_sim', '--ros-args', '-p',
                                            'publish_clock:=true'], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        params = os.path.join(tmp, 'feedforward.yaml')
        write_params_yaml(params, 'feedforward', sm_mod.SlowManifold.from_json(_model()))
        procs.append(subprocess.Popen(py + ['hasel_ssm_ros.nodes.feedforward', '--ros-args',
                                            '--params-file', params], env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        setter = subprocess.Popen(py + ['hasel_ssm_ros.bench.model_update', '--setter',
                                        '/feedforward', tmp], env=env, stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True, bufsize=1)
        procs.append(setter)
        probe = Node('model_update_probe', context=context)
        js, ff = [], []
        clock = time.time_ns
        qos = control_qos(100_000)
        probe.create_subscription(JointState, itf.TOPIC_JOINT_STATES,
                                  lambda d: js.append((clock(), _stamp_ns(d))), qos, raw=True)
        probe.create_subscription(
            FeedforwardState, itf.TOPIC_FEEDFORWARD, lambda m: ff.append((clock(), itf.stamp_to_ns(
                m.header.stamp.sec, m.header.stamp.nanosec), m.v_ff_v)), qos)
        ref = probe.create_publisher(JointReference, itf.TOPIC_REFERENCE, control_qos(10))

        def send_ref():           # a set point: rate 0
            ref.publish(joint_reference(probe.get_clock().now().to_msg(),
                                        itf.DEFAULT_JOINT_NAME, 'rad', THETA_D_RAD))

        probe.create_timer(0.1, send_ref)
        ex = make_executor(context)
        ex.add_node(probe)

        def spin(until):
            while not until():
                ex.spin_once(timeout_sec=0.01)

        def spin_for(duration_s):
            t_end = time.monotonic() + duration_s
            spin(lambda: time.monotonic() > t_end)

        t_start = time.monotonic()
        spin(lambda: len(ff) > 2000 or time.monotonic() - t_start > 90.0)
        if len(ff) <= 2000:
            raise RuntimeError('the graph did not come up: no feedforward output in 90 s')
        ready = setter.stdout.readline()
        if 'ready' not in ready:
            raise RuntimeError(f'setter: {ready.strip()}')
        lines = _Lines(setter.stdout.fileno())
        windows = []
        for _ in range(repeats * len(plan)):      # as many windows as the cases have
            t0 = clock()
            spin_for(settle_s + 0.02)              # the length of a case's window
            windows.append(_runs(js, ff, t0, clock()))
        rows.append(_row('baseline (no request)', windows, [], []))
        for name, prepared in plan:
            windows, answers, in_force = [], [], []
            for k, want in prepared:
                setter.stdin.write(f'{k}\n')
                setter.stdin.flush()
                answer = []

                def got():
                    answer.extend(lines.poll())
                    return bool(answer) or setter.poll() is not None

                spin(got)
                if not answer:
                    raise RuntimeError('the setter died')
                a = json.loads(answer[0])
                mark = len(ff)
                spin_for(settle_s)
                windows.append(_runs(js, ff, a['t_send_ns'] - 20_000_000,
                                     a['t_done_ns'] + int(settle_s * 1e9)))
                answers.append(a)
                if a['successful']:
                    hit = [t for t, _, v in ff[max(mark - 2000, 0):]
                           if abs(v - want) < 1e-6 and t >= a['t_send_ns']]
                    in_force.append((hit[0] - a['t_done_ns']) * 1e-6 if hit else np.nan)
            rows.append(_row(name, windows, answers, in_force))
        ex.remove_node(probe)
        probe.destroy_node()
    finally:
        for p in busy_loops:
            p.kill()
            p.wait()
        if len(procs) > 2 and procs[-1].stdin:
            procs[-1].stdin.close()                    # the setter ends with its input
            try:
                procs[-1].wait(10)
            except subprocess.TimeoutExpired:
                pass
        for p in reversed(procs):
            if p.poll() is None:
                _stop_process(p)
        rclpy.try_shutdown(context=context)
        for name in os.listdir(tmp):
            os.unlink(os.path.join(tmp, name))
        os.rmdir(tmp)
    return rows


# ---------------------------------------------------------------------------- report
def run(quick: bool = False) -> list:
    """Measure every case (node side once, the graph quiet and, unless quick, loaded)."""
    repeats, settle_s = (2, 0.3) if quick else (8, 0.5)
    case_list = cases(repeats)
    side = node_side(case_list)
    rows = []
    for load, busy in (('quiet', 0),) + ((() if quick else (('loaded', 2),))):
        with open('/proc/loadavg') as f:
            loadavg = float(f.read().split()[0])
        for r in graph_run(case_list, busy, repeats, settle_s):
            r.update(side.get(r['case'], {}))
            r['load'], r['busy_loops'], r['loadavg_1min_at_start'] = load, busy, loadavg
            rows.append(r)
    return rows


def _fmt(v, spec='.1f'):
    return '-' if v is None else format(v, spec)


def print_table(rows):
    """Print one line per run and case."""
    print('model updates on a running feedforward (joint_sim 1 kHz): median / max over n '
          'requests (windows); times in ms, missed = longest run of unanswered control samples '
          '(1 ms) per window')
    print(f'{"load":6} {"case":20} {"n":>2} {"result":8} {"callback":>13} {"deser":>6} '
          f'{"service":>13} {"missed":>9} {"ff late":>11} {"in force":>11}')
    for r in rows:
        result = '-' if 'accepted' not in r else {True: 'accepted', False: 'refused'}.get(
            r['accepted'], 'mixed')

        def pair(a, b, spec='.1f'):
            return f'{_fmt(r.get(a), spec)} / {_fmt(r.get(b), spec)}'

        print(f'{r["load"]:6} {r["case"]:20} {r["n"]:>2} {result:8} '
              f'{pair("callback_ms", "callback_max_ms", ".2f"):>13} '
              f'{_fmt(r.get("deser_ms")):>6} {pair("service_ms", "service_max_ms"):>13} '
              f'{pair("missed_median", "missed_max", ".0f"):>9} '
              f'{pair("late_median_of_max_ms", "late_max_ms"):>11} '
              f'{pair("in_force_ms", "in_force_max_ms"):>11}')
    loads = sorted({(r['load'], r['busy_loops'], r['loadavg_1min_at_start']) for r in rows})
    for load, busy, avg in loads:
        print(f'{load}: {busy} extra busy loops, 1-min load average {avg:.2f} at its start')
    print('ff late: the largest feedforward arrival minus its joint_states arrival per window '
          '(median / max over the windows)')


def plot(rows, path):
    """Write the per-case times (node callback vs service round trip) and missed samples."""
    plt = common.pyplot()

    names = [r['case'] for r in rows if r['load'] == 'quiet']
    x = np.arange(len(names))
    fig, ax = plt.subplots(1, 2, figsize=(13, 4.8))
    for k, (load, colour) in enumerate((('quiet', 'tab:blue'), ('loaded', 'tab:orange'))):
        sel = {r['case']: r for r in rows if r['load'] == load}
        if not sel:
            continue

        def col(key):
            return [sel[n].get(key) if sel.get(n, {}).get(key) is not None else np.nan
                    for n in names]

        if k == 0:
            ax[0].bar(x - 0.3, col('callback_max_ms'), 0.2, color='tab:green',
                      label='node callback, max (in-process)')
            ax[0].bar(x - 0.1, col('deser_ms'), 0.2, color='tab:gray',
                      label='rclpy deserialising the request')
        ax[0].bar(x + 0.1 + 0.2 * k, col('service_max_ms'), 0.2, color=colour,
                  label=f'service round trip, max ({load})')
        ax[1].bar(x - 0.2 + 0.4 * k, col('late_max_ms'), 0.4, color=colour,
                  label=f'{load}: ff late, max')
        ax[1].plot(x - 0.2 + 0.4 * k, col('missed_max'), 'kx' if k == 0 else 'k+', ms=8,
                   label=f'{load}: control samples missed, max')
    ax[0].axhline(1.0, color='k', ls='--', lw=0.8, label='one control sample (1 ms)')
    ax[0].set(yscale='log', ylabel='time [ms]', title='(a) cost of setting the model')
    ax[1].axhline(1.0, color='k', ls='--', lw=0.8, label='1 ms')
    ax[1].set_yscale('symlog', linthresh=1.0)
    ax[1].set(ylabel='ms / samples', title='(b) feedforward output while it is set')
    for a in ax:
        a.set_xticks(x, names, rotation=25, ha='right', fontsize=8)
        a.legend(fontsize=7)
        a.grid(alpha=0.3, axis='y', which='both')
    common.save_figure(fig, path, dpi=110)


def main(argv=None) -> int:
    """Run the benchmark from the command line (``argv``: default ``sys.argv[1:]``)."""
    parser = common.parser(__doc__, None, 'write model_update.json and model_update.png into '
                           'this directory', 'quiet run only, 2 repetitions, 0.3 s windows')
    parser.add_argument('--setter', nargs=2, metavar=('NODE', 'DIR'), default=None,
                        help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.setter:
        return setter_main(*args.setter)
    t0 = time.perf_counter()
    rows = run(args.quick)
    print_table(rows)
    if args.out:
        common.write_results(args.out, 'model_update', rows, lambda png: plot(rows, png), t0)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
