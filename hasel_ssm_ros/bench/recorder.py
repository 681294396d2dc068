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
control-path QoS) at 1 kHz from a wall timer, numbering every message (``position[0]`` = its
sequence number k = 0, 1, ...); the ``recorder`` runs as its own OS process
(``python -m hasel_ssm_ros.nodes.recorder``, the executable users run).  Two runs:

* ``full``: publish for ``--duration`` seconds (600 by default: 10 minutes), wait 1 s, stop
  the recorder with SIGINT, then read the bag: the count read, the count in ``metadata.yaml``
  and the count published must be equal, and every sequence number present once;
* ``interrupted``: SIGINT the recorder while the publisher is still sending: the bag must
  open, its ``metadata.yaml`` count must equal what can be read, and the numbers read must be
  one gap-free run (the bag reads to its last flushed message).

Prints a table, writes ``DIR/recorder.json`` (one row per run) and ``DIR/recorder.png``
(messages per second in the bag over the run); the bags are deleted unless ``--keep-bags``.
``--quick``: 20 s and 5 s.
Run: ``bench_recorder --out results/``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np

DOMAIN_ID = 93


def _bag_stats(bag: str, topic: str) -> dict:
    """Read a bag's topic; return counts and the sequence numbers found."""
    import yaml

    from hasel_ssm_ros.io.bags import read_joint_states

    series = read_joint_states(bag, topic)
    seq = np.rint(series.position[:, 0]).astype(np.int64)
    with open(os.path.join(bag, 'metadata.yaml'), encoding='utf-8') as f:
        meta = yaml.safe_load(f)
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['rosbag2_bagfile_information']['topics_with_message_count']}
    return {'read': int(seq.size), 'metadata': int(counts.get(topic, -1)), 'seq': seq,
            'recv_ns': series.recv_ns}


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
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from hasel_ssm_ros import interfaces as itf
    from hasel_ssm_ros.nodes.common import CONTROL_QOS, joint_state, make_executor

    kind = 'full' if interrupt_after_s is None else 'interrupted'
    bag = os.path.join(out_dir, f'bag_{kind}_{storage}')
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    rec = subprocess.Popen([sys.executable, '-m', 'hasel_ssm_ros.nodes.recorder', '--ros-args',
                            '-p', f'bag:={bag}', '-p', f'storage:={storage}',
                            '-p', 'controller_state:=false',
                            '-p', f'topics:=[{itf.TOPIC_JOINT_STATES}]'], env=env)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = Node('numbered_publisher', context=context)
    pub = node.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
    ex = make_executor(context)
    ex.add_node(node)
    state = {'k': 0, 'on': False}

    def tick():
        if state['on']:
            pub.publish(joint_state(node.get_clock().now().to_msg(), [itf.DEFAULT_JOINT_NAME],
                                    [float(state['k'])]))
            state['k'] += 1

    node.create_timer(0.001, tick)
    try:
        t_end = time.monotonic() + 60.0
        while pub.get_subscription_count() < 1 and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        if pub.get_subscription_count() < 1:
            raise RuntimeError('the recorder did not subscribe within 60 s')
        t_wait = time.monotonic() + 1.0
        while time.monotonic() < t_wait:
            ex.spin_once(timeout_sec=0.01)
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
        t_wait = time.monotonic() + 1.0
        while time.monotonic() < t_wait:
            ex.spin_once(timeout_sec=0.01)
    finally:
        ex.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        if rec.poll() is None:
            rec.send_signal(signal.SIGINT)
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


def _figure(rows, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.2))
    for row in rows:
        recv = np.asarray(row['_recv_ns'], dtype=np.int64)
        if recv.size:
            sec = (recv - recv[0]) // 1_000_000_000
            counts = np.bincount(sec)
            ax.plot(np.arange(counts.size), counts, label=f"{row['run']} ({row['storage']})")
    ax.set_xlabel('time in the run (s)')
    ax.set_ylabel('messages per second in the bag')
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    """Run both checks; print the table; write the JSON and the PNG."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default='results', help='output folder')
    parser.add_argument('--quick', action='store_true', help='20 s and 5 s instead of 600 s')
    parser.add_argument('--duration', type=float, default=None, help='full run length in s')
    parser.add_argument('--storage', default='mcap', choices=['mcap', 'sqlite3'])
    parser.add_argument('--domain-id', type=int, default=DOMAIN_ID)
    parser.add_argument('--keep-bags', action='store_true',
                        help='keep the bags (10 min at 1 kHz is about 100 MB)')
    args = parser.parse_args(argv)
    duration = args.duration or (20.0 if args.quick else 600.0)
    os.makedirs(args.out, exist_ok=True)
    work = os.path.join(args.out, f'recorder_bags_{os.getpid()}')
    os.makedirs(work)
    t0 = time.monotonic()
    rows = [run(work, duration, None, args.domain_id, args.storage),
            run(work, 5.0 if args.quick else 30.0, 3.0 if args.quick else 20.0,
                args.domain_id, args.storage)]
    print('run          storage  seconds  rate Hz  published  in bag  metadata  lost  '
          'gap-free')
    for r in rows:
        lost = '-' if r['lost'] is None else r['lost']
        print(f"{r['run']:<12} {r['storage']:<8} {r['duration_s']:>7.1f} {r['rate_hz']:>8.1f} "
              f"{r['published']:>10} {r['in_bag']:>7} {r['in_metadata']:>9} {lost!s:>5}  "
              f"{r['gap_free']}")
    _figure(rows, os.path.join(args.out, 'recorder.png'))
    with open(os.path.join(args.out, 'recorder.json'), 'w', encoding='utf-8') as f:
        json.dump([{k: v for k, v in r.items() if not k.startswith('_')} for r in rows], f,
                  indent=1)
    if not args.keep_bags:
        shutil.rmtree(work)
    print(f'wrote {args.out}/recorder.json and recorder.png in {time.monotonic() - t0:.0f} s')
    full, cut = rows
    ok = (full['lost'] == 0 and full['in_bag'] == full['published'] == full['in_metadata']
          and cut['gap_free'] and cut['in_bag'] == cut['in_metadata'])
    return 0 if ok else 1


if __name__ == '__main__':
    raise SystemExit(main())
