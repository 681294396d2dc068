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
Timing benchmark of the 1 kHz ff+fb control graph over ROS 2: composed, isolated and fused.

The graph: ``joint_sim`` (1 kHz wall timer), ``reference`` (a looped 20 deg, 0.25 Hz sine),
``feedforward`` (a slow-manifold model fitted offline on two forced recordings, handed over
as a ``--params-file``), ``pi_feedback`` (ff+fb, k_p 1.5e4 V/rad, k_i 3e4 V/(rad s)),
``clutch_scheduler`` (ff+fb) and ``safety_supervisor``, so the chain per sample is
``joint_states -> feedforward -> feedback -> muscle_request -> muscle_command -> joint_sim``.
Three layouts, one after the other, from the same graph file:

* ``composed``: all six nodes in ONE child process, ``python -m hasel_ssm_ros.bringup FILE
  --layout composed`` (:class:`~hasel_ssm_ros.bringup.ComposedGraph`, one EventsExecutor);
* ``isolated``: one child process per node (:class:`~hasel_ssm_ros.bringup.IsolatedGraph`);
* ``fused``: composed, with the control path delivered in process
  (:mod:`hasel_ssm_ros.nodes.fused`, ``bringup --layout fused``).

In every layout the probe is a node in THIS (the bench) process, on its own EventsExecutor,
with raw (undeserialised) subscriptions to every control-path topic (fused: ``joint_states``
and ``muscle_command`` only, :data:`ENDS`, so the hops are not measured): it notes the wall-clock
arrival time (``time.time_ns()``, the clock the nodes stamp with) and the header stamp of every
message.  From those, over the measurement window (after the graph is up and a warm-up):

* rate and loop period from consecutive ``joint_states`` stamps;
* end-to-end latency: ``muscle_command`` arrival minus its stamp (if several commands carry
  one stamp, e.g. a watchdog's safe state and the real one, the last is taken);
* per-hop latency: the same for ``feedforward``, ``feedback``, ``muscle_request`` and
  ``muscle_command`` (each is cumulative from the sensor sample, not a single hop's share);
* late cycles: ``joint_states`` samples whose ``muscle_command`` did not arrive within one
  period (1 ms) of the stamp, or never arrived;
* CPU per process (``utime + stime`` from ``/proc/<pid>/stat``, children included) in % of
  one core over the window.

Many joints (``--joints N`` or a list ``--joints 1,2,4``): the graph once per joint, under
``/joint1 .. /jointN`` (:func:`~hasel_ssm_ros.bringup.for_joints`: each joint its own sim,
reference, feedforward, PI, scheduler and supervisor), composed in ONE process or as ``6 N``
processes; the probe listens to every joint's topics and each joint is analysed on its own.
A row's rate, p99 and late fraction are then the WORST joint's (the targets hold for every
joint), ``joints`` holds each joint's statistics, ``cpu_per_joint_percent`` is the graph's
CPU (the probe left out) divided by N and ``cpu_per_joint_at_1khz_percent`` that scaled to
1 kHz per joint (:func:`cpu_at_1khz`: a saturated graph runs slower, not hotter).  One
joint (the default) runs without a namespace, as before.

Caveats.  Every latency includes the probe's OWN receive latency (DDS delivery into a third
process and the probe's executor wake-up), so the probe's numbers are an upper bound of what
``joint_sim`` sees; the probe is not free either: each publisher also delivers to it, and it
competes for the machine's cores.  Nothing is tuned to meet the targets; they are printed next
to the measured numbers with the gap.  Writes ``DIR/ros_graph.json`` (one row per layout) and
``DIR/ros_graph.png`` (end-to-end latency CDFs; CPU per joint and the worst joint's p99
against N).  Run: ``bench_ros_graph --out results/`` (30 s per layout; ``--quick``: 10 s).
"""

from __future__ import annotations

import math
import os
import signal
import struct
import subprocess
import sys
import tempfile
import time
from typing import Optional

from hasel_ssm_ros import bringup
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.bench import common
from hasel_ssm_ros.bench.control import record_forced
from hasel_ssm_ros.io.params import write_params_yaml
from hasel_ssm_ros.limits import V_MAX_V
from hasel_ssm_ros.model.slow_manifold import SlowManifold
from hasel_ssm_ros.nodes.common import control_qos, make_executor, message_class
from hasel_ssm_ros.nodes.realtime import apply_realtime
from hasel_ssm_ros.plant.joint import JointParams
import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
import yaml

PERIOD_S = 1e-3
"""Control period in s (``joint_sim`` at 1 kHz); the late threshold."""
LAYOUTS = ('composed', 'isolated', 'fused')
HOPS = (itf.TOPIC_FEEDFORWARD, itf.TOPIC_FEEDBACK, itf.TOPIC_MUSCLE_REQUEST,
        itf.TOPIC_MUSCLE_COMMAND)
"""Control-path topics after ``joint_states``, in chain order."""
TOPICS = (itf.TOPIC_JOINT_STATES,) + HOPS
ENDS = (itf.TOPIC_JOINT_STATES, itf.TOPIC_MUSCLE_COMMAND)
"""What the probe listens to in the fused layout: its inner topics go on DDS only while
somebody listens (:mod:`hasel_ssm_ros.nodes.fused`), so a probe of the hops would cost the
graph what fusing saves."""
TARGETS = {
    'composed': {'rate_hz': 999.0, 'e2e_p99_ms': 1.0, 'late_fraction': 0.005},
    'isolated': {'rate_hz': 990.0, 'e2e_p99_ms': 3.0},
    'fused': {'rate_hz': 999.0, 'e2e_p99_ms': 1.0, 'late_fraction': 0.005},
}
"""
Targets per layout: composed (and fused) 1 kHz (read as >= 999 Hz, i.e. < 0.1 % of the ticks
missing), e2e p99 <= 1 ms, <= 0.5 % late; isolated >= 990 Hz, e2e p99 <= 3 ms (no late target).
"""
GAINS = {'kp': 1.5e4, 'ki': 3e4}
"""PI gains of the benchmarked graph (pi_feedback's kp in V/rad, ki in V/(rad s))."""
GRACE_S = 0.25
"""After the window, the probe keeps listening this long for the window's last commands."""
MIN_CYCLES_TIMEOUT_S = 300.0
"""With ``min_cycles``, the window is kept open past its duration at most this long (s)."""
STARTUP_TIMEOUT_S = 90.0
"""Default wait for the graph to come up (every probed topic of every joint heard), in s."""


def fit_model(duration_s: float = 30.0, seeds=(1, 2)) -> SlowManifold:
    """
    Fit the feedforward's slow manifold offline on forced recordings of the simulated joint.

    Parameters
    ----------
    duration_s : float, optional
        Length of each recording in s.
    seeds : sequence of int, optional
        One recording per seed.

    """
    data = [record_forced(JointParams(), duration_s, seed=s) for s in seeds]
    return SlowManifold.fit(data, order=7, monotone=True, input_unit='V', output_unit='rad',
                            u_range=(-V_MAX_V, V_MAX_V))


def graph_description(params_file: str) -> dict:
    """
    Return the bringup graph mapping of the benchmarked ff+fb graph.

    Parameters
    ----------
    params_file : str
        Absolute path of the feedforward's params YAML (holding the model).

    """
    return {'nodes': [
        {'executable': 'joint_sim', 'parameters': {'seed': 3}},
        {'executable': 'reference', 'parameters': {
            'kind': 'sine', 'amplitude_rad': math.radians(20.0), 'frequency_hz': 0.25,
            'duration_s': 4.0, 'loop': True}},
        {'executable': 'feedforward', 'params_file': params_file},
        {'executable': 'pi_feedback', 'parameters': dict(mode='ff+fb', **GAINS)},
        {'executable': 'clutch_scheduler', 'parameters': {'mode': 'ff+fb'}},
        {'executable': 'safety_supervisor'},
    ]}


def write_graph(folder: str, model: SlowManifold) -> str:
    """
    Write the model's params YAML and the graph file into ``folder``; return the graph file.

    Parameters
    ----------
    folder : str
        Existing directory.
    model : SlowManifold
        The feedforward's model.

    """
    params = os.path.join(folder, 'feedforward.yaml')
    write_params_yaml(params, '/**/feedforward', model)   # under any namespace
    path = os.path.join(folder, 'ros_graph.yaml')
    with open(path, 'w') as f:
        yaml.safe_dump(graph_description(params), f)
    return path


def cpu_seconds(pid: int, children: bool = True) -> float:
    """
    Return the CPU time (user + system, s) of a process (all threads), 0 if it is gone.

    Parameters
    ----------
    pid : int
        Process id.
    children : bool, optional
        Add the CPU time of its living descendants.

    """
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        ticks = int(fields[11]) + int(fields[12])       # utime, stime (fields 14, 15)
        kids = []
        if children:
            for tid in os.listdir(f'/proc/{pid}/task'):
                with open(f'/proc/{pid}/task/{tid}/children') as f:
                    kids += [int(c) for c in f.read().split()]
    except (OSError, IndexError, ValueError):
        return 0.0
    return ticks / os.sysconf('SC_CLK_TCK') + sum(cpu_seconds(c) for c in kids)


def fifo_threads(pid: int, priority: int) -> list:
    """
    Return ``[n_at_priority, n_threads]`` of process ``pid`` and its children's threads.

    ``n_at_priority`` counts the threads running SCHED_FIFO at ``priority`` (with 0: those
    running normal scheduling), as the kernel reports them at the call.
    """
    pids, n_at, n_all = [pid], 0, 0
    try:
        with open(f'/proc/{pid}/task/{pid}/children') as f:
            pids += [int(c) for c in f.read().split()]
    except OSError:
        pass
    for p in pids:
        try:
            tids = [int(t) for t in os.listdir(f'/proc/{p}/task')]
        except OSError:
            continue
        for tid in tids:
            try:
                policy, prio = os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority
            except OSError:
                continue
            n_all += 1
            n_at += (policy == os.SCHED_FIFO and prio == priority) if priority else \
                policy == os.SCHED_OTHER
    return [n_at, n_all]


def _stamp_ns(data: bytes) -> int:
    """Return the header stamp (ns) of a serialised control-path message (CDR)."""
    endian = '<' if data[1] & 1 else '>'
    sec, nanosec = struct.unpack_from(endian + 'iI', data, 4)
    return sec * 1_000_000_000 + nanosec


def joint_names(n: int) -> list:
    """Return the namespaces of ``n`` joints: ``['']`` for one, else ``joint1 .. joint<n>``."""
    if n < 1:
        raise ValueError(f'the number of joints must be >= 1, got {n}')
    return [''] if n == 1 else [f'joint{k}' for k in range(1, n + 1)]


def _topic(joint: str, topic: str) -> str:
    return f'/{joint}/{topic}' if joint else topic


def probe_topics(layout: str) -> tuple:
    """Return the topics the probe listens to in ``layout``: all, or the fused one's ends."""
    return ENDS if layout == 'fused' else TOPICS


def make_probe(context, joints=('',), topics=TOPICS):
    """
    Create the probe node: raw subscriptions to the control-path topics of every joint.

    Parameters
    ----------
    context : rclpy.Context
        Initialised context (on the graph's domain).
    joints : sequence of str, optional
        Joint namespaces (``''``: none).
    topics : sequence of str, optional
        The topics (default: all of :data:`TOPICS`; see :func:`probe_topics`).

    Returns
    -------
    node : rclpy.node.Node
        The probe.
    log : dict
        Topic (under its joint's namespace) -> list of ``(arrival_ns, serialised message)``,
        appended as messages arrive.

    """
    qos = control_qos(1000)
    node = Node('ros_graph_probe', context=context)
    log = {}
    clock = time.time_ns
    for joint in joints:
        for topic in topics:
            append = log.setdefault(_topic(joint, topic), []).append
            node.create_subscription(message_class(topic), _topic(joint, topic),
                                     lambda data, a=append: a((clock(), data)), qos, raw=True)
    return node, log


def _quantiles(x) -> dict:
    """Return median, p99 and max of ``x`` (None each if empty)."""
    if len(x) == 0:
        return {'p50': None, 'p99': None, 'max': None}
    p50, p99 = np.percentile(x, [50.0, 99.0])
    return {'p50': float(p50), 'p99': float(p99), 'max': float(np.max(x))}


def analyse(log, t0_ns: int, t1_ns: int, period_s: float = PERIOD_S, joint: str = '') -> tuple:
    """
    Compute the timing statistics of one measurement window.

    Parameters
    ----------
    log : dict
        Probe log (see :func:`make_probe`).
    t0_ns, t1_ns : int
        Window (wall clock, ns): the cycles are the ``joint_states`` stamps within it.
    period_s : float, optional
        Nominal period: the late threshold.
    joint : str, optional
        The joint's namespace (``''``: none): its topics are analysed.

    Returns
    -------
    stats : dict
        ``rate_hz``, ``period_*_ms``, ``e2e_*_ms``, ``late_fraction``, ``hop_<topic>_p50_ms``
        / ``_p99_ms``, ``n_cycles``, ``n_missing`` (no command at all) and
        ``probe_missed_js`` (stamps seen downstream but not on ``joint_states``).
    e2e_ms : ndarray
        End-to-end latency per cycle whose command arrived, in ms.

    """
    parsed = {}
    for topic in TOPICS:        # a hop the (fused) probe did not listen to: no rows
        entries = log[_topic(joint, topic)] if topic in ENDS else \
            log.get(_topic(joint, topic), ())
        rows = [(_stamp_ns(data), t) for t, data in entries]
        parsed[topic] = np.array(rows, dtype=np.int64).reshape(-1, 2)
    js = parsed[itf.TOPIC_JOINT_STATES]
    stamps = np.unique(js[(js[:, 0] >= t0_ns) & (js[:, 0] <= t1_ns), 0])
    window_s = (t1_ns - t0_ns) * 1e-9
    stats = {'n_cycles': int(stamps.size), 'window_s': window_s,
             'rate_hz': stamps.size / window_s if window_s > 0 else 0.0}
    period = _quantiles(np.diff(stamps) * 1e-6)
    stats.update({f'period_{k}_ms': v for k, v in period.items()})
    last_arrival = {}
    for stamp, arrival in parsed[itf.TOPIC_MUSCLE_COMMAND].tolist():
        last_arrival[stamp] = max(arrival, last_arrival.get(stamp, arrival))
    e2e = np.array([last_arrival[s] - s for s in stamps.tolist() if s in last_arrival],
                   dtype=np.int64) * 1e-6
    stats.update({f'e2e_{k}_ms': v for k, v in _quantiles(e2e).items()})
    n_late_arrivals = int(np.sum(e2e > period_s * 1e3))
    stats['n_missing'] = int(stamps.size - e2e.size)
    stats['late_fraction'] = (n_late_arrivals + stats['n_missing']) / stamps.size \
        if stamps.size else 1.0
    in_window = set(stamps.tolist())
    for topic in HOPS:
        arr = parsed[topic]
        sel = np.isin(arr[:, 0], stamps)
        q = _quantiles((arr[sel, 1] - arr[sel, 0]) * 1e-6)
        stats[f'hop_{topic}_p50_ms'] = q['p50']
        stats[f'hop_{topic}_p99_ms'] = q['p99']
    downstream = parsed[itf.TOPIC_MUSCLE_REQUEST][:, 0]
    if not downstream.size:             # the fused probe: the commands' stamps instead
        downstream = parsed[itf.TOPIC_MUSCLE_COMMAND][:, 0]
    downstream = set(downstream[(downstream >= t0_ns) & (downstream <= t1_ns)].tolist())
    stats['probe_missed_js'] = len(downstream - in_window)
    return stats, e2e


def cpu_at_1khz(graph_cpu_percent: float, n_joints: int, rates_hz) -> Optional[float]:
    """
    Return the graph's CPU per joint scaled to 1 kHz per joint, in % of one core.

    A saturated graph takes the same CPU whatever N and runs slower instead, so CPU / N
    alone hides the cost: this is ``graph CPU / N * 1000 Hz / (mean joint rate)``, the CPU
    one joint would need at 1 kHz (None if no joint ran).

    Parameters
    ----------
    graph_cpu_percent : float
        The graph's CPU (the probe left out), in % of one core.
    n_joints : int
        Joints.
    rates_hz : sequence of float
        Each joint's measured rate, in Hz.

    """
    mean = float(np.mean(rates_hz)) if len(rates_hz) else 0.0
    return graph_cpu_percent / n_joints * (1.0 / PERIOD_S) / mean if mean > 0 else None


def worst_joint(stats: dict) -> dict:
    """
    Return the statistics of a run of many joints as its worst joint's.

    The lowest ``rate_hz`` and the highest of every latency, period and ``late_fraction``;
    ``n_cycles``, ``n_missing`` and ``probe_missed_js`` are summed.  One joint: its own.

    Parameters
    ----------
    stats : dict
        Joint -> :func:`analyse` statistics.

    """
    rows = list(stats.values())
    if len(rows) == 1:
        return dict(rows[0])
    out = {}
    for key in rows[0]:
        values = [r[key] for r in rows]
        if key in ('n_cycles', 'n_missing', 'probe_missed_js'):
            out[key] = int(sum(values))
        elif key == 'rate_hz':
            out[key] = float(min(values))
        elif key == 'window_s':
            out[key] = values[0]
        else:
            known = [v for v in values if v is not None]
            out[key] = max(known) if len(known) == len(values) else None
    return out


class CycleCounter:
    """
    Count, per joint, the cycles from ``t0_ns`` on, and those a ``muscle_command`` answered.

    A cycle is a ``joint_states`` stamp at or after ``t0_ns``; it is answered once a
    ``muscle_command`` with the same stamp reached the probe (what :func:`analyse` measures
    the end-to-end latency of).  Only the log entries new since the last call are read.

    Parameters
    ----------
    log : dict
        Probe log (:func:`make_probe`).
    joints : sequence of str
        Joint namespaces.
    t0_ns : int
        Start of the window (wall clock, ns).

    """

    def __init__(self, log, joints, t0_ns: int):
        self._t0 = t0_ns
        self._joints = [(log[_topic(j, itf.TOPIC_JOINT_STATES)],
                         log[_topic(j, itf.TOPIC_MUSCLE_COMMAND)], [0, 0], set(), set(), [0])
                        for j in joints]

    def counts(self) -> list:
        """Return ``(cycles, answered cycles)`` of every joint so far, in the joints' order."""
        out = []
        for js, cmd, read, cycles, answers, answered in self._joints:
            for k, (entries, mine, other) in enumerate(((js, cycles, answers),
                                                        (cmd, answers, cycles))):
                end = len(entries)
                for _, data in entries[read[k]:end]:
                    stamp = _stamp_ns(data)
                    if stamp >= self._t0 and stamp not in mine:
                        mine.add(stamp)
                        answered[0] += stamp in other
                read[k] = end
            out.append((len(cycles), answered[0]))
        return out

    def reached(self, min_cycles: int) -> bool:
        """Return whether every joint has ``min_cycles`` cycles, at least one answered."""
        return all(n >= min_cycles and a >= 1 for n, a in self.counts())


def _stop_process(proc: subprocess.Popen, grace_s: float = 5.0):
    """SIGINT a child, wait up to ``grace_s``, then SIGKILL it."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def measure_layout(layout: str, graph_file: str, duration_s: float, warmup_s: float = 2.0,
                   domain_id: int = 94, startup_timeout_s: float = STARTUP_TIMEOUT_S,
                   realtime_priority: int = 0, n_joints: int = 1,
                   profile: Optional[str] = None, min_cycles: int = 0,
                   min_cycles_timeout_s: float = MIN_CYCLES_TIMEOUT_S) -> tuple:
    """
    Start the graph in one layout, probe it for a window, stop it; return the statistics.

    Parameters
    ----------
    layout : str
        'composed', 'isolated' or 'fused'.
    graph_file : str
        Bringup graph YAML (see :func:`write_graph`).
    duration_s : float
        Measurement window in s (the least, with ``min_cycles``).
    warmup_s : float, optional
        Time between the graph being up and the window's start, in s.
    domain_id : int, optional
        ``ROS_DOMAIN_ID`` of the graph and the probe.
    startup_timeout_s : float, optional
        Give up unless the graph is up within this long: 100 requests of every joint (the
        fused probe: 100 command stamps) and a message on every probed topic of every joint.
    realtime_priority : int, optional
        SCHED_FIFO priority of every graph node (``bringup --realtime-priority``); 0 = normal
        scheduling.  The bench process (the probe) is given it by :func:`run`.
    n_joints : int, optional
        Joints (:func:`joint_names`): the graph once per joint, each under its namespace.
    profile : str, optional
        Composed or fused only: profile the graph process (``bringup --profile``) into this pstats
        file; the row gets ``profile`` (:func:`profile_breakdown`).
    min_cycles : int, optional
        Keep the window open past ``duration_s`` until every joint has this many cycles and a
        ``muscle_command`` answered at least one of them (:class:`CycleCounter`), at most
        ``min_cycles_timeout_s`` longer: a loaded machine runs the graph slower, and the
        window then holds as many cycles as asked rather than as many as fit (0: the window
        is ``duration_s``).  The row's ``window_s`` is the window's length,
        ``min_cycles_reached`` whether every joint got them.
    min_cycles_timeout_s : float, optional
        See ``min_cycles``.

    Returns
    -------
    row : dict
        :func:`analyse` statistics (of the worst joint: lowest rate, highest p99 and late
        fraction, the missing cycles summed) plus ``layout``, ``n_joints``, ``joints`` (each
        joint's statistics), ``cpu_percent`` (per process, % of one core),
        ``cpu_total_percent``, ``cpu_per_joint_percent`` (the graph's, without the probe,
        over N), ``cpu_per_joint_at_1khz_percent`` (:func:`cpu_at_1khz`), ``min_cycles``
        and ``min_cycles_reached``.
    e2e_ms : ndarray
        End-to-end latencies (ms).

    Raises
    ------
    RuntimeError
        If the graph does not come up or a node process exits during the run.

    """
    if layout not in LAYOUTS:
        raise ValueError(f'layout must be one of {LAYOUTS}, got {layout!r}')
    if profile and layout == 'isolated':
        raise ValueError('only the composed and fused layouts are profiled (one process)')
    if min_cycles < 0:
        raise ValueError(f'min_cycles must be >= 0, got {min_cycles}')
    _, specs = bringup.load_graph(graph_file)
    joints = joint_names(n_joints)
    if n_joints > 1:
        specs = bringup.for_joints(specs, joints)
    specs = bringup.with_graph_mode(specs)      # as bringup's command line does (composed)
    bringup.with_realtime(specs, realtime_priority)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id,
               signal_handler_options=SignalHandlerOptions.NO)
    probe, executor, graph, procs = None, None, None, {}
    try:
        probe, log = make_probe(context, joints, probe_topics(layout))
        executor = make_executor(context)
        executor.add_node(probe)
        if layout != 'isolated':
            proc = subprocess.Popen([sys.executable, '-m', 'hasel_ssm_ros.bringup', graph_file,
                                     '--layout', layout, '--realtime-priority',
                                     str(realtime_priority)]
                                    + (['--joints', ','.join(joints)] if n_joints > 1 else [])
                                    + (['--profile', profile] if profile else []), env=env)
            procs = {'graph': proc}

            def dead():
                return None if proc.poll() is None else \
                    f'the {layout} graph exited with status {proc.returncode}'
        else:
            graph = bringup.IsolatedGraph(specs, env=env)
            try:
                graph.start()
            finally:
                procs = {bringup.node_fqn(s).lstrip('/'): p for s, p in zip(specs, graph.procs)}
            dead = graph.poll

        def spin_until(t_end_s, stop=None):
            while time.monotonic() < t_end_s:
                executor.spin_once(timeout_sec=0.01)
                if stop is not None and stop():
                    return True
                problem = dead()
                if problem:
                    raise RuntimeError(f'{layout}: {problem}')
            return False

        # up: 100 requests passed (the fused probe: 100 command stamps; a held safe state
        # repeats the last request's stamp), and every probed topic of every joint heard (the
        # probe discovers each publisher on its own, late ones on a loaded machine)
        requests = [log.get(_topic(j, itf.TOPIC_MUSCLE_REQUEST)) for j in joints]
        commands = [log[_topic(j, itf.TOPIC_MUSCLE_COMMAND)] for j in joints]
        probed = [log[_topic(j, topic)] for j in joints for topic in probe_topics(layout)]

        def up():
            if not all(probed):
                return False
            if layout != 'fused':
                return all(len(r) >= 100 for r in requests)
            return all(len({_stamp_ns(data) for _, data in c}) >= 100 for c in commands)

        if not spin_until(time.monotonic() + startup_timeout_s, up):
            raise RuntimeError(f'{layout}: no muscle_command reached the probe within '
                               f'{startup_timeout_s:g} s')
        spin_until(time.monotonic() + warmup_s)
        for entries in log.values():
            entries.clear()
        pids = {name: p.pid for name, p in procs.items()}

        def cpu():
            times = {name: cpu_seconds(pid) for name, pid in pids.items()}
            times['probe'] = cpu_seconds(os.getpid(), children=False)   # the graph's parent
            return times

        cpu0 = cpu()
        t0_ns, m0 = time.time_ns(), time.monotonic()
        spin_until(m0 + duration_s)
        reached = True
        if min_cycles:
            counter = CycleCounter(log, joints, t0_ns)
            reached = counter.reached(min_cycles) or spin_until(
                time.monotonic() + min_cycles_timeout_s, lambda: counter.reached(min_cycles))
        t1_ns, m1 = time.time_ns(), time.monotonic()
        cpu1 = cpu()
        loadavg_1min = os.getloadavg()[0]
        scheduling = {name: fifo_threads(pid, realtime_priority) for name, pid in pids.items()}
        spin_until(m1 + GRACE_S)
    finally:
        if graph is not None:
            graph.stop()
        for proc in procs.values():
            _stop_process(proc)
        if executor is not None:
            executor.remove_node(probe)
        if probe is not None:
            probe.destroy_node()
        rclpy.try_shutdown(context=context)
    per_joint = {j: analyse(log, t0_ns, t1_ns, joint=j) for j in joints}
    stats = worst_joint({j: st for j, (st, _) in per_joint.items()})
    e2e = np.concatenate([lat for _, lat in per_joint.values()])
    usage = {name: 100.0 * (cpu1[name] - cpu0[name]) / (m1 - m0) for name in cpu0}
    graph_cpu = float(sum(v for name, v in usage.items() if name != 'probe'))
    row = {'layout': layout, **stats, 'n_joints': n_joints,
           'joints': {j or '/': st for j, (st, _) in per_joint.items()}, 'cpu_percent': usage,
           'cpu_total_percent': float(sum(usage.values())),
           'cpu_per_joint_percent': graph_cpu / n_joints,
           'cpu_per_joint_at_1khz_percent': cpu_at_1khz(graph_cpu, n_joints, [
               st['rate_hz'] for st, _ in per_joint.values()]),
           'min_cycles': min_cycles, 'min_cycles_reached': bool(reached),
           'realtime_priority': realtime_priority, 'loadavg_1min_end': loadavg_1min,
           'fifo_threads': scheduling,
           'probe': 'raw subscriptions in the bench process (its own EventsExecutor)'}
    if profile:
        row['profile'] = profile_breakdown(profile, n_joints)
    return row, e2e


PROFILE_GROUPS = (
    ('the package (hasel_ssm_ros: nodes, core, decoders)', ('hasel_ssm_ros/',)),
    ('rclpy executor (spin_once: take, deserialise, dispatch)',
     ('rclpy/executors.py', 'rclpy/task.py', '_rclpy_pybind11.spin_once', 'EventsExecutor')),
    ('publish (serialise, DDS write)', ('rclpy/publisher.py', '_rclpy_pybind11.publish')),
    ('message objects (constructors, field setters)', ('/msg/_',)),
    ('rclpy other (clocks, time, node, parameters)', ('rclpy/', '_rclpy_pybind11')),
    ('numpy', ('numpy/',)),
)
"""The profile's groups, in order: a function belongs to the first whose text it holds."""
COUNTED = {'Header()': ('_header.py', '__init__'), 'Time()': ('_time.py', '__init__'),
           'publish()': ('rclpy/publisher.py', 'publish')}
"""Calls counted per joint sample: (file ending, function)."""


def profile_breakdown(path: str, n_joints: int = 1) -> dict:
    """
    Return where the composed graph's time went, per joint sample, from a pstats file.

    Self time (``tottime``, in the process's CPU time: ``bringup --profile`` times with
    ``time.process_time``, so the waits cost nothing and the middleware threads' work counts
    where the main thread was) of every function, grouped by :data:`PROFILE_GROUPS` (the
    first group whose text is in the function's file or name; else ``other``), in us per
    sample and in % of the profiled CPU time; the samples are ``joint_sim.tick`` calls (all
    joints').  cProfile slows Python code more than C++ code, so the Python shares are upper
    bounds.

    Parameters
    ----------
    path : str
        pstats file (``bringup --profile``).
    n_joints : int, optional
        Joints in the graph (to tell the samples per joint).

    """
    import pstats  # lazy: only with --profile
    stats = pstats.Stats(path).stats
    ticks = sum(st[1] for (file, _, name), st in stats.items()
                if file.endswith('joint_sim.py') and name == 'tick')
    total = sum(st[2] for st in stats.values())
    groups = {name: 0.0 for name, _ in PROFILE_GROUPS}
    groups['other (Python, stdlib)'] = 0.0
    counts = dict.fromkeys(COUNTED, 0)
    for (file, _, func), (_, ncalls, tottime, _, _) in stats.items():
        text = f'{file}:{func}'
        group = next((name for name, keys in PROFILE_GROUPS if any(k in text for k in keys)),
                     'other (Python, stdlib)')
        groups[group] += tottime
        for name, (end, fn) in COUNTED.items():
            if file.endswith(end) and func == fn:
                counts[name] += ncalls
    per = max(1, ticks)
    return {'samples': ticks, 'samples_per_joint': ticks / max(1, n_joints),
            'profiled_s': total,
            'us_per_sample': {g: 1e6 * t / per for g, t in groups.items()},
            'percent': {g: 100.0 * t / total if total else 0.0 for g, t in groups.items()},
            'calls_per_sample': {n: c / per for n, c in counts.items()}}


def run(duration_s: float = 30.0, warmup_s: float = 2.0, layouts=LAYOUTS,
        domain_id: int = 94, load: int = 0, realtime_priority: int = 0,
        joint_counts=(1,), profile_dir: Optional[str] = None, min_cycles: int = 0,
        startup_timeout_s: float = STARTUP_TIMEOUT_S) -> tuple:
    """
    Fit the model, then measure each layout and joint count; return ``(rows, e2e)``.

    Parameters
    ----------
    duration_s : float, optional
        Measurement window per layout in s.
    warmup_s : float, optional
        Warm-up per layout in s.
    layouts : sequence of str, optional
        Layouts to measure, in order.
    domain_id : int, optional
        ``ROS_DOMAIN_ID`` (use one no other run on the machine uses).
    load : int, optional
        Busy loops run during the measurements (:func:`~hasel_ssm_ros.bench.common.busy_loops`,
        started after the model fit, stopped at the end).
    realtime_priority : int, optional
        SCHED_FIFO priority of the graph's nodes and of this process (the probe), 0 = none;
        without the privilege the graph's nodes warn and this raises.
    joint_counts : sequence of int, optional
        Numbers of joints to measure (each layout with each, in order).
    profile_dir : str, optional
        Profile every composed and fused run (:func:`profile_breakdown`), its pstats file
        ``ros_graph_profile_<N>joints[_fused].pstats`` in this directory.
    min_cycles : int, optional
        Keep each window open until every joint has this many cycles, one answered at least
        (:func:`measure_layout`; 0: each window is ``duration_s``).
    startup_timeout_s : float, optional
        How long each layout may take to come up, in s.

    Returns
    -------
    rows : list of dict
        One per layout and joint count (:func:`measure_layout`).
    e2e : dict
        ``(layout, n_joints)`` -> end-to-end latencies of every joint, in ms.

    Raises
    ------
    RuntimeError
        ``realtime_priority`` was not granted to the bench process.

    """
    model = fit_model()
    rows, e2e = [], {}
    with tempfile.TemporaryDirectory(prefix='bench_ros_graph_') as folder, \
            common.busy_loops(load) as loops:
        if realtime_priority:
            granted = apply_realtime(realtime_priority)
            if granted.problems:
                raise RuntimeError(f'bench_ros_graph: {granted.problems[0]}')
        graph_file = write_graph(folder, model)
        for layout, n_joints in [(a, n) for a in layouts for n in joint_counts]:
            profile = None
            if profile_dir and layout != 'isolated':
                profile = os.path.join(profile_dir, f'ros_graph_profile_{n_joints}joints'
                                       + ('' if layout == 'composed' else f'_{layout}')
                                       + '.pstats')
            row, lat = measure_layout(layout, graph_file, duration_s, warmup_s, domain_id,
                                      startup_timeout_s=startup_timeout_s,
                                      realtime_priority=realtime_priority, n_joints=n_joints,
                                      profile=profile, min_cycles=min_cycles)
            row['load_busy_loops'] = load
            row['busy_loops_normal_scheduling'] = all(
                os.sched_getscheduler(p.pid) == os.SCHED_OTHER for p in loops)
            row['duration_s'] = duration_s
            row['warmup_s'] = warmup_s
            row['targets'] = TARGETS[layout]
            row['target_gaps'] = target_gaps(row)
            rows.append(row)
            e2e[(layout, n_joints)] = lat
    return rows, e2e


def target_gaps(row) -> dict:
    """
    Return, per target of the row's layout, the measured value minus the target (signed).

    A target is met when its gap is <= 0 (for ``rate_hz``: >= 0).

    Parameters
    ----------
    row : dict
        A row of :func:`run`.

    """
    gaps = {}
    for key, target in TARGETS[row['layout']].items():
        value = row.get(key)
        gaps[key] = None if value is None else float(value - target)
    return gaps


def _verdict(row) -> str:
    """Return 'met' or the missed targets with their gaps, for the table."""
    missed = []
    for key, gap in row['target_gaps'].items():
        target = TARGETS[row['layout']][key]
        if gap is None:
            missed.append(f'{key} not measured')
        elif key == 'rate_hz' and gap < 0:
            missed.append(f'rate {-gap:.1f} Hz below {target:g}')
        elif key == 'e2e_p99_ms' and gap > 0:
            missed.append(f'p99 {gap:.2f} ms over {target:g}')
        elif key == 'late_fraction' and gap > 0:
            missed.append(f'late {100 * gap:.2f} pp over {100 * target:g} %')
    return 'met' if not missed else 'MISSED: ' + '; '.join(missed)


def _fmt(v, spec='.2f') -> str:
    """Format a number for the table ('-' for None)."""
    return '-' if v is None else format(v, spec)


def print_table(rows):
    """
    Print the per-layout table with the targets and the gaps.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`run`.

    """
    r0 = rows[0]
    print(f'ROS 2 graph timing, 1 kHz ff+fb graph (joint_sim, reference, feedforward, '
          f'pi_feedback, clutch_scheduler, safety_supervisor): {r0["duration_s"]:g} s per '
          f'layout after {r0["warmup_s"]:g} s warm-up; probe = raw subscriptions in the bench '
          f'process (latencies include its receive latency)')
    rt = r0.get('realtime_priority', 0)
    print(f'machine: {os.cpu_count()} cores; {r0.get("load_busy_loops", 0)} extra busy loops; '
          + (f'graph and probe SCHED_FIFO priority {rt}' if rt else 'normal scheduling')
          + '; load average (1 min) at the end of each window: '
          + ', '.join(f'{r["layout"]} {r.get("loadavg_1min_end", float("nan")):.2f}'
                      for r in rows))
    print('joints: the graph once per joint, each under its namespace; a row of N > 1 joints '
          'shows its worst joint (lowest rate, highest latencies), missing cycles summed')
    print(f'{"layout":<10}{"joints":>7}{"rate Hz":>9}{"period p50/p99/max ms":>24}'
          f'{"e2e p50/p99/max ms":>22}{"late %":>8}{"missing":>9}  target')
    for r in rows:
        t = TARGETS[r['layout']]
        tgt = f'>= {t["rate_hz"]:g} Hz, p99 <= {t["e2e_p99_ms"]:g} ms'
        if 'late_fraction' in t:
            tgt += f', late <= {100 * t["late_fraction"]:g} %'
        period = '/'.join(_fmt(r[f'period_{k}_ms']) for k in ('p50', 'p99', 'max'))
        e2e = '/'.join(_fmt(r[f'e2e_{k}_ms']) for k in ('p50', 'p99', 'max'))
        print(f'{r["layout"]:<10}{r.get("n_joints", 1):>7}{r["rate_hz"]:>9.1f}{period:>24}'
              f'{e2e:>22}{100 * r["late_fraction"]:>8.2f}{r["n_missing"]:>9}  {tgt}: '
              f'{_verdict(r)}')
        if r.get('n_joints', 1) > 1:
            for joint, st in r['joints'].items():
                print(f'  {joint:<15}rate {st["rate_hz"]:.1f} Hz, e2e p50/p99/max '
                      + '/'.join(_fmt(st[f'e2e_{k}_ms']) for k in ('p50', 'p99', 'max'))
                      + f' ms, late {100 * st["late_fraction"]:.2f} %, missing '
                      f'{st["n_missing"]}')
    print('per-hop latency at the probe, arrival - joint_states stamp, p50/p99 ms:')
    for r in rows:
        hops = ', '.join(f'{topic} {_fmt(r[f"hop_{topic}_p50_ms"])}/'
                         f'{_fmt(r[f"hop_{topic}_p99_ms"])}' for topic in HOPS)
        print(f'  {r["layout"]:<10}x{r.get("n_joints", 1):<3}{hops}')
    print('CPU, % of one core over the window (2 cores on this machine: 200 % is all):')
    for r in rows:
        usage = r['cpu_percent']
        cpu = ', '.join(f'{name} {v:.0f}' for name, v in usage.items()) if len(usage) <= 8 \
            else f'{len(usage) - 1} graph processes, probe {usage.get("probe", 0.0):.0f}'
        print(f'  {r["layout"]:<10}x{r.get("n_joints", 1):<3}{cpu}; total '
              f'{r["cpu_total_percent"]:.0f}; per joint (graph over N) '
              f'{r.get("cpu_per_joint_percent", float("nan")):.0f}, at 1 kHz '
              f'{_fmt(r.get("cpu_per_joint_at_1khz_percent"), ".0f")}')
    for r in rows:
        if 'profile' not in r:
            continue
        prof = r['profile']
        print(f'where the {r["layout"]} graph spends its CPU (cProfile self time in process CPU '
              f'time, {r["n_joints"]} joint(s), {prof["samples"]} samples; cProfile slows '
              'Python more than C++):')
        for group, us in sorted(prof['us_per_sample'].items(), key=lambda kv: -kv[1]):
            print(f'  {group:<58}{us:>8.1f} us/sample {prof["percent"][group]:>6.1f} %')
        print('  per sample: ' + ', '.join(f'{n} {c:.1f}' for n, c in
                                           prof['calls_per_sample'].items()))
    for r in rows:
        if r.get('min_cycles'):
            print(f'note: {r["layout"]} x{r.get("n_joints", 1)}: window {r["window_s"]:.2f} s, '
                  f'kept open until every joint had {r["min_cycles"]} cycles, one answered'
                  + ('' if r['min_cycles_reached'] else
                     f' (NOT reached within {MIN_CYCLES_TIMEOUT_S:g} s more)'))
    for r in rows:
        if r['probe_missed_js']:
            print(f'note: {r["layout"]} x{r.get("n_joints", 1)}: {r["probe_missed_js"]} '
                  f'joint_states samples seen downstream never reached the probe on '
                  f'joint_states')


def plot(e2e, path, rows=()):
    """
    Write the end-to-end latency histograms and tail CDFs, and CPU and p99 against N.

    Parameters
    ----------
    e2e : dict
        ``(layout, n_joints)`` -> end-to-end latencies in ms (every joint's).
    path : str
        PNG file to write.
    rows : sequence of dict, optional
        The rows of :func:`run`: panel (c), each layout's CPU per joint and worst joint's
        e2e p99 against the number of joints.

    """
    plt = common.pyplot()

    fig, ax = plt.subplots(1, 3, figsize=(17, 4.5))
    colours = {'composed': 'tab:blue', 'isolated': 'tab:orange', 'fused': 'tab:green'}
    styles = ['-', '--', ':', '-.']
    counts = sorted({n for _, n in e2e})
    values = [v for v in e2e.values() if len(v)]
    lo = max(1e-3, min((float(np.min(v)) for v in values), default=0.1))
    hi = max([3.0] + [float(np.max(v)) for v in values])
    bins = np.geomspace(lo * 0.9, hi * 1.1, 80)
    for (layout, n), lat in e2e.items():
        if len(lat) == 0:
            continue
        ls = styles[counts.index(n) % len(styles)]
        label = f'{layout}, {n} joint{"s" if n > 1 else ""} (n={len(lat)})'
        ax[0].hist(lat, bins=bins, weights=np.full(len(lat), 1.0 / len(lat)),
                   histtype='step', lw=1.4, ls=ls, color=colours.get(layout), label=label)
        x = np.sort(lat)
        survival = (x.size - np.arange(x.size)) / x.size
        ax[1].step(x, survival, where='post', ls=ls, color=colours.get(layout), label=label)
    for a in ax[:2]:
        a.axvline(PERIOD_S * 1e3, color='k', ls='--', lw=0.8, label='1 period (1 ms)')
        a.set_xscale('log')
        a.set_xlabel('muscle_command arrival - joint_states stamp [ms]')
        a.legend(fontsize=7)
        a.grid(alpha=0.3, which='both')
    ax[0].set(ylabel='fraction of cycles per bin', title='(a) end-to-end latency at the probe')
    ax[1].set_yscale('log')
    ax[1].set(ylabel='P(latency >= x)', title='(b) tail (1 - CDF)')
    right = ax[2].twinx()
    for layout in LAYOUTS:
        mine = sorted((r for r in rows if r['layout'] == layout),
                      key=lambda r: r.get('n_joints', 1))
        if not mine:
            continue
        n = [r.get('n_joints', 1) for r in mine]
        ax[2].plot(n, [np.nan if r.get('cpu_per_joint_at_1khz_percent') is None
                       else r['cpu_per_joint_at_1khz_percent'] for r in mine], 'o-',
                   color=colours[layout], label=f'{layout}: CPU per joint at 1 kHz')
        right.plot(n, [np.nan if r['e2e_p99_ms'] is None else r['e2e_p99_ms'] for r in mine],
                   's--', color=colours[layout], label=f'{layout}: worst joint e2e p99')
    ax[2].axhline(15.0, color='tab:blue', lw=0.8, ls=':', label='target: 15 % per joint')
    right.axhline(1.0, color='k', lw=0.8, ls=':', label='target: p99 1 ms (composed)')
    ax[2].set(xlabel='joints', ylabel='graph CPU / joints, scaled to 1 kHz [% of one core]',
              title='(c) against the number of joints')
    right.set_ylabel('e2e p99 [ms]')
    right.set_yscale('log')
    handles = ax[2].get_legend_handles_labels()
    more = right.get_legend_handles_labels()
    ax[2].legend(handles[0] + more[0], handles[1] + more[1], fontsize=7)
    ax[2].grid(alpha=0.3)
    common.save_figure(fig, path, dpi=110)


def main(argv=None):
    """Run the benchmark from the command line (``argv``: default ``sys.argv[1:]``)."""
    parser = common.parser(__doc__, None, 'write ros_graph.json and ros_graph.png into this '
                           'directory', '10 s per layout instead of 30 s')
    parser.add_argument('--duration', type=float, default=None,
                        help='measurement window per layout in s (overrides --quick)')
    parser.add_argument('--warmup', type=float, default=2.0,
                        help='warm-up per layout in s (default %(default)s)')
    parser.add_argument('--layout', choices=LAYOUTS, action='append', default=None,
                        help='measure only this layout (repeatable; default all three)')
    parser.add_argument('--domain-id', type=int, default=94,
                        help='ROS_DOMAIN_ID of the graph and the probe (default %(default)s)')
    parser.add_argument('--load', type=int, default=0, metavar='N',
                        help='run N busy loops during the measurement (default 0)')
    parser.add_argument('--realtime-priority', type=int, default=0, metavar='P',
                        help='SCHED_FIFO priority 1..99 of the graph and the probe (default 0: '
                        'normal scheduling)')
    parser.add_argument('--profile', action='store_true',
                        help='profile the composed graph (cProfile in its process) and print '
                        'where its time goes; the pstats files go to --out')
    parser.add_argument('--min-cycles', type=int, default=0, metavar='N',
                        help='keep each window open past --duration until every joint has N '
                        'cycles, one at least answered by a muscle_command (at most '
                        f'{MIN_CYCLES_TIMEOUT_S:g} s more; default 0: the window is '
                        '--duration)')
    parser.add_argument('--startup-timeout', type=float, default=STARTUP_TIMEOUT_S,
                        metavar='S', help='how long each layout may take to come up, in s '
                        '(default %(default)s)')
    common.add_joints_option(parser, 'number of namespaced joints, or a list of them to '
                             'measure in turn')
    args = parser.parse_args(argv)
    counts = common.joint_counts(parser, 'bench_ros_graph', args.joints)
    if args.load < 0 or not 0 <= args.realtime_priority <= 99:
        parser.exit(2, 'bench_ros_graph: --load must be >= 0 and --realtime-priority in '
                    '0..99\n')
    duration = args.duration if args.duration is not None else (10.0 if args.quick else 30.0)
    if duration <= 0 or args.warmup < 0:
        parser.exit(2, 'bench_ros_graph: --duration must be > 0 and --warmup >= 0\n')
    if args.min_cycles < 0 or not args.startup_timeout > 0:
        parser.exit(2, 'bench_ros_graph: --min-cycles must be >= 0 and --startup-timeout > 0\n')
    t0 = time.perf_counter()
    layouts = tuple(args.layout or LAYOUTS)
    if args.profile and layouts == ('isolated',):
        parser.exit(2, 'bench_ros_graph: --profile profiles the composed and fused layouts; '
                    'neither is measured\n')
    with tempfile.TemporaryDirectory(prefix='bench_ros_graph_profile_') as scratch:
        profile_dir = None
        if args.profile:
            profile_dir = os.path.abspath(args.out) if args.out else scratch
            os.makedirs(profile_dir, exist_ok=True)
        rows, e2e = run(duration, args.warmup, layouts, args.domain_id, args.load,
                        args.realtime_priority, counts, profile_dir, args.min_cycles,
                        args.startup_timeout)
    print_table(rows)
    if args.out:
        common.write_results(args.out, 'ros_graph', rows, lambda png: plot(e2e, png, rows), t0)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
