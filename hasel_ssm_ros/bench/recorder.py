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
No-loss check of the ``recorder``: what is published at 1 kHz is what the bag holds.

A publisher node in this process sends ``joint_states`` (``sensor_msgs/JointState``, the
control-path publisher QoS) at 1 kHz from a wall timer, numbering every message
(``position[0]`` = its sequence number k = 0, 1, ...); the ``recorder`` runs as its own OS
process (``python -m hasel_ssm_ros.nodes.recorder``, the executable users run).  Two runs:

* ``full``: publish for ``--duration`` seconds (600 by default: 10 minutes), wait 1 s, stop
  the recorder with SIGINT, then read the bag: the count read, the count in ``metadata.yaml``
  and the count published must be equal, and every sequence number present once;
* ``interrupted``: SIGINT the recorder while the publisher is still sending: the bag must
  open, its ``metadata.yaml`` count must equal what can be read, and the numbers read must be
  one gap-free run (the bag reads to its last flushed message).

``--load N`` and/or ``--flood`` run the ``loaded`` check instead: the recorder records every
control-path topic (its defaults, ``controller_state`` records included) while a stand-in for
the graph in this process publishes all seven topics at 1 kHz from one timer with the package's
control-path publisher QoS (each message numbered: ``joint_states`` in ``velocity``,
``reference`` in ``velocity``, ``feedforward`` in ``theta_d_dot``, ``feedback`` in ``error``,
``excitation`` in ``u_v``, the muscle topics in ``ramp_gain``; all with one stamp, so the
recorder joins them into ``controller_state`` records as in the real graph); ``--load N``
starts N busy loops (:func:`~hasel_ssm_ros.bench.common.start_busy_loops`) for the run and
stops them after it;
``--flood`` adds a rogue publisher process on ``muscle_request`` (keep-last 10, like a
careless user's node) that sends at 10x the joint rate
(10 per ms, numbered negative) for ``--flood-s`` seconds every ``--flood-every`` seconds. Per
topic it reports what was published, what the bag holds and its metadata count, what the
recorder counted as lost (its loss record in the bag,
:func:`hasel_ssm_ros.io.bags.read_loss_record`), and whether the numbers in the bag are
gap-free; every message published must be in the bag or counted lost (exit status 1 otherwise).

Prints a table, writes ``DIR/recorder.json`` (one row per run) and ``DIR/recorder.png``
(messages per second in the bag over the run); the bags are deleted unless ``--keep-bags``.
``--quick``: 20 s and 5 s (the loaded run: 20 s).
Run: ``bench_recorder --out results/``; loaded: ``bench_recorder --load 2 --flood --out
results/``.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.bench import common
from hasel_ssm_ros.bench.ros_graph import cpu_seconds
from hasel_ssm_ros.io.bags import (read_joint_states, read_loss_record, read_messages,
                                   read_muscle_commands, read_topic_series)
from hasel_ssm_ros.nodes.common import (CONTROL_PUBLISHER_QOS, control_qos, excitation,
                                        feedback_state, feedforward_state, joint_reference,
                                        joint_state, make_executor, message_class,
                                        muscle_command)
import numpy as np
import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState
import yaml

DOMAIN_ID = 93


def _bag_stats(bag: str, topic: str) -> dict:
    """Read a bag's topic; return counts and the sequence numbers found."""
    series = read_joint_states(bag, topic)
    seq = np.rint(series.position[:, 0]).astype(np.int64)
    with open(os.path.join(bag, 'metadata.yaml'), encoding='utf-8') as f:
        meta = yaml.safe_load(f)
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['rosbag2_bagfile_information']['topics_with_message_count']}
    return {'read': int(seq.size), 'metadata': int(counts.get(topic, -1)), 'seq': seq,
            'recv_ns': series.recv_ns}


def _publisher_node(name: str, domain_id: int) -> tuple:
    """Return ``(context, node, executor)``: a node ``name`` on its own context and domain."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node(name, context=context)
    ex = make_executor(context)
    ex.add_node(node)
    return context, node, ex


def _wait_for_recorder(ex, pubs) -> None:
    """Spin until the recorder subscribes to every publisher of ``pubs`` (at most 60 s)."""
    t_end = time.monotonic() + 60.0
    while min(p.get_subscription_count() for p in pubs) < 1 and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.05)
    if min(p.get_subscription_count() for p in pubs) < 1:
        raise RuntimeError('the recorder did not subscribe within 60 s')


def _spin_for(ex, seconds: float) -> None:
    """Spin ``ex`` for ``seconds`` of wall time."""
    t_wait = time.monotonic() + seconds
    while time.monotonic() < t_wait:
        ex.spin_once(timeout_sec=0.01)


def _close(context, node, ex, rec) -> float:
    """Destroy the publisher node and its context; SIGINT the recorder; return when (monotonic)."""
    ex.remove_node(node)
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    t_sigint = time.monotonic()
    if rec.poll() is None:
        rec.send_signal(signal.SIGINT)
    return t_sigint


def run(out_dir: str, duration_s: float, interrupt_after_s=None,
        domain_id: int = DOMAIN_ID, storage: str = 'mcap') -> dict:
    """
    Publish numbered messages at 1 kHz into a recorder process; return the run's row.

    Parameters
    ----------
    out_dir : str
        Where the bag folder goes (it must not exist yet: ``out_dir/bag_<kind>``).
    duration_s : float
        How long to publish, in s.
    interrupt_after_s : float, optional
        If given, SIGINT the recorder this long (s) after publishing started, while it goes
        on; otherwise stop it 1 s after the last message.
    domain_id : int
        ``ROS_DOMAIN_ID`` of the publisher and the recorder.
    storage : str
        ``mcap`` or ``sqlite3``.

    """
    kind = 'full' if interrupt_after_s is None else 'interrupted'
    bag = os.path.join(out_dir, f'bag_{kind}_{storage}')
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    rec = subprocess.Popen([sys.executable, '-m', 'hasel_ssm_ros.nodes.recorder', '--ros-args',
                            '-p', f'bag:={bag}', '-p', f'storage:={storage}',
                            '-p', 'controller_state:=false',
                            '-p', f'topics:=[{itf.TOPIC_JOINT_STATES}]'], env=env)
    context, node, ex = _publisher_node('numbered_publisher', domain_id)
    pub = node.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_PUBLISHER_QOS)
    state = {'k': 0, 'on': False}

    def tick():
        if state['on']:
            pub.publish(joint_state(node.get_clock().now().to_msg(), [itf.DEFAULT_JOINT_NAME],
                                    [float(state['k'])]))
            state['k'] += 1

    node.create_timer(0.001, tick)
    try:
        _wait_for_recorder(ex, [pub])
        _spin_for(ex, 1.0)
        state['on'] = True
        t0 = time.monotonic()
        interrupted = False
        while time.monotonic() - t0 < duration_s:
            ex.spin_once(timeout_sec=0.01)
            if interrupt_after_s is not None and not interrupted \
                    and time.monotonic() - t0 >= interrupt_after_s:
                rec.send_signal(signal.SIGINT)
                interrupted = True
        state['on'] = False
        published = state['k']
        elapsed = time.monotonic() - t0
        _spin_for(ex, 1.0)
    finally:
        _close(context, node, ex, rec)
        status = rec.wait(timeout=60.0)
    stats = _bag_stats(bag, '/' + itf.TOPIC_JOINT_STATES)
    seq = stats['seq']
    unique = np.unique(seq)
    gap_free = bool(seq.size and unique.size == seq.size
                    and unique[-1] - unique[0] + 1 == unique.size)
    row = {'run': kind, 'storage': storage, 'duration_s': round(elapsed, 2),
           'rate_hz': round(published / elapsed, 1), 'published': published,
           'in_bag': stats['read'], 'in_metadata': stats['metadata'],
           'lost': published - int(unique.size) if kind == 'full' else None,
           'duplicates': int(seq.size - unique.size), 'gap_free': gap_free,
           'first_seq': int(unique[0]) if unique.size else None,
           'last_seq': int(unique[-1]) if unique.size else None,
           'recorder_status': status, 'bag': bag}
    row['_recv_ns'] = stats['recv_ns']
    return row


LOADED_TOPICS = ('joint_states', 'reference', 'feedforward', 'feedback', 'excitation',
                 'muscle_request', 'muscle_command')
"""The control-path topics of the loaded run (the recorder's defaults), in chain order."""
_TWO_SIDED = ('muscle_request', 'muscle_command')
_NUMBERED = {itf.TOPIC_REFERENCE: 'velocity', itf.TOPIC_FEEDFORWARD: 'theta_d_dot',
             itf.TOPIC_FEEDBACK: 'error', itf.TOPIC_EXCITATION: 'u_v'}
"""The field each typed single-joint topic carries the sample number in."""

ROGUE = """
import json, sys, time
import rclpy
from rclpy.duration import Duration
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.nodes.common import control_qos, muscle_command
from builtin_interfaces.msg import Time
from hasel_ssm_interfaces.msg import MuscleCommand
per_ms, burst_s, every_s, duration_s = int(sys.argv[1]), *map(float, sys.argv[2:5])
rclpy.init()
node = rclpy.create_node('rogue_muscle_request')
pub = node.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST, control_qos(10))
t_end = time.monotonic() + 60.0
while pub.get_subscription_count() < 1 and time.monotonic() < t_end:
    time.sleep(0.05)
print('ready', flush=True)
sys.stdin.readline()                                  # go: the stand-in started publishing
msg = muscle_command(Time(), itf.side_names(itf.DEFAULT_JOINT_NAME), (8000.0, 0.0, 1, 0))
t0 = time.monotonic()
n, bursts = 0, []
start = every_s / 2.0
while start + burst_s <= duration_s:
    while time.monotonic() - t0 < start:
        time.sleep(0.001)
    b0 = time.monotonic()
    nxt = b0
    while time.monotonic() - b0 < burst_s:
        msg.header.stamp.sec, msg.header.stamp.nanosec = itf.ns_to_stamp(time.time_ns())
        for _ in range(per_ms):
            n += 1
            msg.ramp_gain = (-float(n), -float(n))
            pub.publish(msg)
        nxt += 0.001
        ahead = nxt - time.monotonic()
        if ahead > 0:
            time.sleep(ahead)
    bursts.append([round(b0 - t0, 3), round(time.monotonic() - b0, 4)])
    start += every_s
pub.wait_for_all_acked(Duration(seconds=10))     # what it sent is delivered, then it quits
print(json.dumps({'published': n, 'bursts': bursts}), flush=True)
node.destroy_node()
rclpy.shutdown()
"""
"""The rogue ``muscle_request`` publisher of ``--flood`` (its messages numbered -1, -2, ...)."""


def stop_all(procs) -> None:
    """
    Kill the processes this bench started (by their handles) and reap them.

    Parameters
    ----------
    procs : sequence of subprocess.Popen
        Processes started by this module.

    """
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
    for proc in procs:
        proc.wait()


def _topic_rows(bag: str, published: dict, rogue_published: int) -> list:
    """Read every topic of the loaded run's bag; return one table row per topic."""
    with open(os.path.join(bag, 'metadata.yaml'), encoding='utf-8') as f:
        meta = yaml.safe_load(f)['rosbag2_bagfile_information']
    in_meta = {t['topic_metadata']['name']: t['message_count']
               for t in meta['topics_with_message_count']}
    record = read_loss_record(bag)
    rows = []
    for topic in LOADED_TOPICS:
        name = '/' + topic
        if topic in _NUMBERED:
            typed = read_topic_series(bag, name)
            num = np.rint(typed.fields[_NUMBERED[topic]]).astype(np.int64)
            recv_ns, stamp_ns = typed.recv_ns, typed.stamp_ns
        else:
            read = read_muscle_commands if topic in _TWO_SIDED else read_joint_states
            series = read(bag, name)
            num = np.rint(series.velocity[:, 0]).astype(np.int64)
            recv_ns, stamp_ns = series.recv_ns, series.stamp_ns
        own = np.sort(num[num >= 0])
        rogue = num[num < 0]
        n_pub = published[topic] + (rogue_published if topic == 'muscle_request' else 0)
        loss = (record or {}).get(name)
        counted = None if loss is None else int(loss['lost'])
        row = {'topic': topic, 'published': n_pub, 'in_bag': len(num),
               'in_metadata': int(in_meta.get(name, -1)), 'counted_lost': counted,
               'missing': n_pub - len(num),
               'gap_free': bool(np.array_equal(own, np.arange(published[topic]))),
               'rogue_published': rogue_published if topic == 'muscle_request' else None,
               'rogue_in_bag': int(rogue.size) if topic == 'muscle_request' else None,
               'loss_record': loss,
               '_recv_ns': recv_ns, '_lag_ns': recv_ns - stamp_ns}
        row['exact'] = None if loss is None else loss['exact']
        if counted is None or row['in_bag'] != row['in_metadata']:
            row['accounted'] = False
        elif loss['exact']:
            row['accounted'] = row['in_bag'] + counted == n_pub
        else:                       # several publishers: an estimate, but never silent
            row['accounted'] = (row['missing'] == 0) == (counted == 0)
        rows.append(row)
    states = read_messages(bag, '/controller_state')
    loss = (record or {}).get('/controller_state')
    rows.append({'topic': 'controller_state', 'published': None, 'in_bag': len(states),
                 'in_metadata': int(in_meta.get('/controller_state', -1)),
                 'counted_lost': None if loss is None else int(loss['lost']),
                 'missing': None, 'gap_free': None, 'exact': None, 'accounted': True,
                 'loss_record': loss,
                 '_recv_ns': np.array([t for t, _ in states], dtype=np.int64)})
    return rows


def run_loaded(out_dir: str, duration_s: float, load: int = 0, flood: bool = False,
               domain_id: int = DOMAIN_ID, storage: str = 'mcap', publisher_depth=None,
               flood_s: float = 0.5, flood_every_s: float = 5.0, drain_s: float = 2.0) -> dict:
    """
    Record every control-path topic under load and/or a request flood; return the run's row.

    Parameters
    ----------
    out_dir : str
        Where the bag folder goes (``out_dir/bag_loaded_<storage>``, must not exist).
    duration_s : float
        How long the stand-in publishes, in s.
    load : int
        Busy loops running for the whole run.
    flood : bool
        Add the rogue ``muscle_request`` publisher (:data:`ROGUE`).
    domain_id : int
        ``ROS_DOMAIN_ID`` of every process of the run.
    storage : str
        ``mcap`` or ``sqlite3``.
    publisher_depth : int, optional
        History depth (keep last) of the stand-in's publishers; default the package's
        control-path publisher QoS.
    flood_s, flood_every_s : float
        Length of each flood burst and the time between burst starts, in s.
    drain_s : float
        Wait after the last message before the SIGINT, in s.

    Returns
    -------
    dict
        ``topics`` (one row per topic: ``published``, ``in_bag``, ``in_metadata``,
        ``counted_lost``, ``missing``, ``gap_free``, ``accounted``) and the run's figures.

    """
    if publisher_depth is None:
        publisher_depth = CONTROL_PUBLISHER_QOS.depth
    bag = os.path.join(out_dir, f'bag_loaded_{storage}')
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    started = []
    loops = common.start_busy_loops(load)          # they end by themselves if this dies
    started += loops
    rec = subprocess.Popen([sys.executable, '-m', 'hasel_ssm_ros.nodes.recorder', '--ros-args',
                            '-p', f'bag:={bag}', '-p', f'storage:={storage}'], env=env)
    rogue = None
    if flood:
        rogue = subprocess.Popen([sys.executable, '-c', ROGUE, '10', str(flood_s),
                                  str(flood_every_s), str(duration_s)], env=env,
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        started.append(rogue)
    context, node, ex = _publisher_node('graph_stand_in', domain_id)
    qos = control_qos(publisher_depth)
    pubs = {t: node.create_publisher(message_class(t), t, qos) for t in LOADED_TOPICS}
    one = [itf.DEFAULT_JOINT_NAME]
    two = list(itf.side_names(itf.DEFAULT_JOINT_NAME))
    state = {'k': 0, 'on': False}

    def tick():
        if not state['on']:
            return
        stamp = node.get_clock().now().to_msg()
        k = float(state['k'])
        for topic, pub in pubs.items():
            if topic in _TWO_SIDED:
                pub.publish(muscle_command(stamp, two, (100.0, 0.0, 1, 0), (k, k)))
            elif topic == itf.TOPIC_REFERENCE:         # numbered as _NUMBERED says
                pub.publish(joint_reference(stamp, one[0], 'rad', 0.1, k))
            elif topic == itf.TOPIC_FEEDFORWARD:
                pub.publish(feedforward_state(stamp, one[0], 'rad', 0.1, k, 50.0, 'bench'))
            elif topic == itf.TOPIC_FEEDBACK:
                pub.publish(feedback_state(stamp, one[0], 'rad', 0.1, k, 50.0))
            elif topic == itf.TOPIC_EXCITATION:
                pub.publish(excitation(stamp, one[0], k))
            else:
                pub.publish(joint_state(stamp, one, (0.1,), (k,), (50.0,)))
        state['k'] += 1

    node.create_timer(0.001, tick)
    rogue_out = {'published': 0, 'bursts': []}
    try:
        _wait_for_recorder(ex, pubs.values())
        if rogue is not None and rogue.stdout.readline().strip() != 'ready':
            raise RuntimeError('the rogue publisher did not start')
        _spin_for(ex, 1.0)
        cpu0 = cpu_seconds(rec.pid)
        state['on'] = True
        t0 = time.monotonic()
        if rogue is not None:
            rogue.stdin.write('go\n')
            rogue.stdin.flush()
        while time.monotonic() - t0 < duration_s:
            ex.spin_once(timeout_sec=0.01)
        state['on'] = False
        elapsed = time.monotonic() - t0
        cpu = cpu_seconds(rec.pid) - cpu0
        for pub in pubs.values():
            pub.wait_for_all_acked(Duration(seconds=10))
        if rogue is not None:
            out, err = rogue.communicate(timeout=60.0)
            lines = out.strip().splitlines()
            if rogue.returncode != 0 or not lines:
                raise RuntimeError(f'the rogue publisher failed (status {rogue.returncode}): '
                                   f'{" | ".join(err.strip().splitlines()[-3:])}')
            rogue_out = json.loads(lines[-1])
        _spin_for(ex, drain_s)
    finally:
        t_sigint = _close(context, node, ex, rec)
        try:
            # a recorder that lags writes its whole queue before it exits (up to 10 s of the
            # seven topics at 1 kHz: seconds of CPU, minutes on a saturated machine)
            status = rec.wait(timeout=300.0)
        except subprocess.TimeoutExpired:
            rec.send_signal(signal.SIGUSR1)         # its threads' tracebacks, to its stderr
            time.sleep(2.0)
            raise
        finally:
            stop_all(started + [rec])
        exit_s = time.monotonic() - t_sigint
    published = {t: state['k'] for t in LOADED_TOPICS}
    topics = _topic_rows(bag, published, rogue_out['published'])
    flood_time = sum(b[1] for b in rogue_out['bursts'])
    return {'run': 'loaded', 'storage': storage, 'load': load, 'flood': flood,
            'publisher_depth': publisher_depth, 'duration_s': round(elapsed, 2),
            'rate_hz': round(state['k'] / elapsed, 1),
            'flood_rate_hz': round(rogue_out['published'] / flood_time, 1) if flood_time else None,
            'flood_bursts': rogue_out['bursts'],
            'recorder_cpu_percent': round(100 * cpu / elapsed),
            'recorder_status': status, 'recorder_exit_s': round(exit_s, 2), 'bag': bag,
            'topics': topics,
            'accounted': all(r['accounted'] for r in topics),
            'lost': sum(r['missing'] for r in topics if r['missing'] is not None)}


def print_loaded(row) -> None:
    """Print the loaded run's per-topic table."""
    flood = (f"flood {row['flood_rate_hz']} Hz on muscle_request, {len(row['flood_bursts'])} "
             'bursts' if row['flood'] else 'no flood')
    print(f"loaded run: {row['load']} busy loops, {flood}; {row['duration_s']:.1f} s at "
          f"{row['rate_hz']:.1f} Hz, publisher depth {row['publisher_depth']}, recorder CPU "
          f"{row['recorder_cpu_percent']} % of one core")
    print('topic             published   in bag  metadata  counted lost  missing  gap-free'
          '  exact count')
    for r in row['topics']:
        def cell(key, width):
            return f"{'-' if r[key] is None else r[key]!s:>{width}}"
        print(f"{r['topic']:<16} {cell('published', 10)} {cell('in_bag', 8)} "
              f"{cell('in_metadata', 9)} {cell('counted_lost', 13)} {cell('missing', 8)}  "
              f"{cell('gap_free', 8)}  {cell('exact', 11)}")
        if r.get('rogue_published'):
            print(f"  of which rogue {r['rogue_published']:>10} {r['rogue_in_bag']:>8}")
    verdict = 'every loss is counted' if row['accounted'] \
        else 'NOT ACCOUNTED: messages missing from the bag that the recorder did not count'
    print(f"missing in all: {row['lost']}; {verdict} (gap-free: the stand-in's own numbers; "
          'exact count: one publisher on the topic, else the count is an estimate)')


def _per_second(recv) -> tuple:
    """Return (seconds, messages per second) of log times in ns."""
    recv = np.asarray(recv, dtype=np.int64)
    if not recv.size:
        return np.zeros(0), np.zeros(0)
    counts = np.bincount((recv - recv.min()) // 1_000_000_000)
    return np.arange(counts.size), counts


def _figure(rows, path):
    plt = common.pyplot()

    loaded = [r for r in rows if r['run'] == 'loaded']
    fig, axes = plt.subplots(1, 2 if loaded else 1, figsize=(12 if loaded else 7, 3.4),
                             squeeze=False)
    ax = axes[0][0]
    for row in rows:
        if row['run'] == 'loaded':
            for r in row['topics']:
                ax.plot(*_per_second(r['_recv_ns']), label=r['topic'], lw=1)
        else:
            ax.plot(*_per_second(row['_recv_ns']), label=f"{row['run']} ({row['storage']})")
    ax.set_xlabel('time in the run (s)')
    ax.set_ylabel('messages per second in the bag')
    ax.legend(fontsize=7)
    if loaded:
        ax = axes[0][1]
        for r in loaded[0]['topics']:
            if '_lag_ns' in r and r['_lag_ns'].size:
                t = (r['_recv_ns'] - r['_recv_ns'].min()) * 1e-9
                ax.plot(t, r['_lag_ns'] * 1e-6, '.', ms=1, label=r['topic'])
        ax.set_xlabel('time in the run (s)')
        ax.set_ylabel('reception (bag log time) - stamp (ms)')
        ax.set_yscale('symlog', linthresh=1.0)
        ax.legend(fontsize=7, markerscale=8)
        ax.set_title(f"{loaded[0]['load']} busy loops, flood {loaded[0]['flood']}", fontsize=9)
    common.save_figure(fig, path, dpi=120)


def _jsonable(row) -> dict:
    """Return a run row without its private arrays (keys starting with '_')."""
    out = {k: v for k, v in row.items() if not k.startswith('_')}
    if 'topics' in out:
        out['topics'] = [_jsonable(t) for t in out['topics']]
    return out


def main(argv=None) -> int:
    """Run the checks; print the table; write the JSON and the PNG."""
    parser = common.parser(__doc__, 'results', 'output folder', '20 s and 5 s instead of 600 s')
    parser.add_argument('--duration', type=float, default=None, help='full run length in s')
    parser.add_argument('--storage', default='mcap', choices=['mcap', 'sqlite3'])
    parser.add_argument('--domain-id', type=int, default=DOMAIN_ID)
    parser.add_argument('--keep-bags', action='store_true',
                        help='keep the bags (10 min at 1 kHz is about 100 MB)')
    parser.add_argument('--load', type=int, default=0, metavar='N',
                        help='loaded run: N busy loops during it (started and stopped here)')
    parser.add_argument('--flood', action='store_true', help='loaded run: a rogue '
                        'muscle_request publisher at 10x the joint rate, in bursts')
    parser.add_argument('--flood-s', type=float, default=0.5, help='length of a flood burst, s')
    parser.add_argument('--flood-every', type=float, default=5.0,
                        help='time between flood burst starts, s')
    parser.add_argument('--publisher-depth', type=int, default=None,
                        help='loaded run: history depth of the stand-in publishers (default: '
                        "the package's control-path publisher QoS)")
    args = parser.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    work = os.path.join(args.out, f'recorder_bags_{os.getpid()}')
    os.makedirs(work)
    t0 = time.monotonic()
    if args.load or args.flood:
        duration = args.duration or (20.0 if args.quick else 120.0)
        rows = [run_loaded(work, duration, args.load, args.flood, args.domain_id, args.storage,
                           args.publisher_depth, args.flood_s, args.flood_every)]
        print_loaded(rows[0])
        ok = rows[0]['accounted'] and rows[0]['recorder_status'] == 0
    else:
        duration = args.duration or (20.0 if args.quick else 600.0)
        rows = [run(work, duration, None, args.domain_id, args.storage),
                run(work, 5.0 if args.quick else 30.0, 3.0 if args.quick else 20.0,
                    args.domain_id, args.storage)]
        print('run          storage  seconds  rate Hz  published  in bag  metadata  lost  '
              'gap-free')
        for r in rows:
            lost = '-' if r['lost'] is None else r['lost']
            print(f"{r['run']:<12} {r['storage']:<8} {r['duration_s']:>7.1f} "
                  f"{r['rate_hz']:>8.1f} {r['published']:>10} {r['in_bag']:>7} "
                  f"{r['in_metadata']:>9} {lost!s:>5}  {r['gap_free']}")
        full, cut = rows
        ok = (full['lost'] == 0 and full['in_bag'] == full['published'] == full['in_metadata']
              and cut['gap_free'] and cut['in_bag'] == cut['in_metadata'])
    _figure(rows, os.path.join(args.out, 'recorder.png'))
    common.write_json(os.path.join(args.out, 'recorder.json'), [_jsonable(r) for r in rows])
    if not args.keep_bags:
        shutil.rmtree(work)
    print(f'wrote {args.out}/recorder.json and recorder.png in {time.monotonic() - t0:.0f} s')
    return 0 if ok else 1


if __name__ == '__main__':
    raise SystemExit(main())
