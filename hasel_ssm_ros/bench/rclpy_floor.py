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
What rclpy alone costs a joint: bare graphs of the control graph's shapes, one process each.

``bench_ros_graph`` measures the package's composed joint; this bench runs the same message
traffic through nodes whose callbacks do nothing but answer (copy the stamp, publish), in
one process on the executor the composed ``bringup`` spins (``nodes.common.make_executor``:
rclpy's ``EventsExecutor``), with the same spin loop and QoS, so what it
measures is the floor that any Python graph of that shape pays on this machine: message
construction, serialisation, delivery, deserialisation and the executor.  The difference
to ``bench_ros_graph``'s figure is the package's own code.  Shapes (:data:`SHAPES`):

* ``graph``: the ``ff+fb`` control graph's shape: ``joint_sim`` (1 kHz timer), ``reference``
  (1 kHz timer), ``feedforward``, ``pi_feedback``, ``clutch_scheduler`` and
  ``safety_supervisor`` (its 1 kHz tick timer), each subscribing what the node subscribes in
  the composed graph and publishing on what makes the node publish, with the package's
  message types at their real sizes: 6 publishes, 13 deliveries and 3 timer events per
  sample;
* ``chain5``: a bare 5-hop chain, simulator -> 4 nodes -> simulator (the shape the issue's
  "about 10 %" was measured on);
* ``fused``: what one callback per joint sample would leave: the simulator and one
  controller node (with the supervisor's tick timer), ``joint_states`` and
  ``muscle_command`` only;
* ``timer``: one node with an empty 1 kHz timer, nothing published: what one executor event
  costs before any message moves.

Every shape runs ``--joints N`` times side by side (``/joint1 ..``) in a child process of its
own; its CPU is that process's (all threads).  The table gives per shape the publishes,
deliveries and timer events per sample, the rate the simulator reached, the process's CPU,
the CPU per joint at 1 kHz (as ``bench_ros_graph``'s ``cpu_per_joint_at_1khz_percent``) and
the loop latency (the command's arrival at the simulator - the sample's stamp).  Run it as
``python -m hasel_ssm_ros.bench.rclpy_floor`` (console ``bench_rclpy_floor``).
"""

import argparse
import json
import os
import subprocess
import sys
import time

from hasel_ssm_ros.bench import common
import numpy as np

PERIOD_S = 1e-3
"""The simulator's (and every timer's) period in s."""

# node: (timer?, subscriptions, trigger, publications); a node publishes its publications
# each time its trigger topic delivers (a timer node: each timer event); 'tick' is a timer
# that publishes nothing (the supervisor's watchdog tick)
SHAPES = {
    'graph': {
        'joint_sim': ('timer', ('muscle_command',), None, ('joint_states',)),
        'reference': ('timer', (), None, ('reference',)),
        'feedforward': (None, ('joint_states', 'reference', 'muscle_command'), 'joint_states',
                        ('feedforward',)),
        'pi_feedback': (None, ('joint_states', 'feedforward', 'muscle_command'), 'feedforward',
                        ('feedback',)),
        'clutch_scheduler': (None, ('feedforward', 'feedback', 'muscle_command'), 'feedback',
                             ('muscle_request',)),
        'safety_supervisor': ('tick', ('joint_states', 'muscle_request', 'feedforward'),
                              'muscle_request', ('muscle_command',)),
    },
    'chain5': {
        'joint_sim': ('timer', ('muscle_command',), None, ('joint_states',)),
        'hop1': (None, ('joint_states',), 'joint_states', ('feedforward',)),
        'hop2': (None, ('feedforward',), 'feedforward', ('feedback',)),
        'hop3': (None, ('feedback',), 'feedback', ('muscle_request',)),
        'hop4': (None, ('muscle_request',), 'muscle_request', ('muscle_command',)),
    },
    'fused': {
        'joint_sim': ('timer', ('muscle_command',), None, ('joint_states',)),
        'controller': ('tick', ('joint_states',), 'joint_states', ('muscle_command',)),
    },
    'timer': {
        'joint_sim': ('timer', (), None, ()),
    },
}
"""The shapes measured: per node, its timer (``'timer'`` publishes, ``'tick'`` does not),
the topics it subscribes, the one whose delivery makes it publish, and what it publishes."""


def counts(shape: str) -> dict:
    """Return the publishes, deliveries and timer events per sample of a shape (one joint)."""
    nodes = SHAPES[shape].values()
    pubs = [t for _, _, _, out in nodes for t in out]
    return {'publishes': len(pubs),
            'deliveries': sum(1 for _, subs, _, _ in nodes for t in subs if t in pubs),
            'timers': sum(1 for timer, _, _, _ in nodes if timer)}


def _messages():
    """Return ``{topic: factory(stamp) -> message}`` at the sizes the package's nodes send."""
    from hasel_ssm_interfaces.msg import (FeedbackState, FeedforwardState, JointReference,
                                          MuscleCommand)
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    def header(stamp):
        return Header(stamp=stamp, frame_id='')

    def joint_state(stamp):
        return JointState(header=header(stamp), name=['joint'], position=[0.1])

    def reference(stamp):
        return JointReference(header=header(stamp), joint_name='joint', output_unit='rad',
                              position=0.1, velocity=0.0)

    def feedforward(stamp):
        return FeedforwardState(header=header(stamp), joint_name='joint', output_unit='rad',
                                theta_d=0.1, theta_d_dot=0.0, v_ff_v=3000.0,
                                model_type='slow_manifold')

    def feedback(stamp):
        return FeedbackState(header=header(stamp), joint_name='joint', output_unit='rad',
                             theta_filtered=0.1, error=0.0, v_fb_v=10.0)

    def muscles(stamp):
        return MuscleCommand(header=header(stamp), name=['joint_right', 'joint_left'],
                             voltage_v=[3000.0, 0.0], clutch_engaged=[True, False],
                             ramp_gain=[0.0, 0.0])

    return {'joint_states': (JointState, joint_state), 'reference': (JointReference, reference),
            'feedforward': (FeedforwardState, feedforward),
            'feedback': (FeedbackState, feedback),
            'muscle_request': (MuscleCommand, muscles),
            'muscle_command': (MuscleCommand, muscles)}


def run_child(shape: str, n_joints: int, duration_s: float, warmup_s: float,
              domain_id: int = 95) -> dict:
    """
    Run ``n_joints`` copies of a shape in this process; return what was measured.

    The simulator of each copy publishes from its 1 kHz timer for ``warmup_s`` and then
    ``duration_s`` (both in s, wall clock); only the second window is measured.

    Returns
    -------
    dict
        ``samples`` and ``commands`` per joint in the window, ``rate_hz`` per joint,
        ``cpu_percent`` (this process, all threads, % of one core), ``latency_ms``
        (p50, p99, max over all joints) and the window ``duration_s``.

    """
    import rclpy
    from rclpy.node import Node
    from hasel_ssm_ros.nodes.common import CONTROL_QOS, make_executor

    messages = _messages()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    executor = make_executor(context)
    window = {'on': False}
    stats = []
    nodes = []
    for j in range(n_joints):
        ns = f'/joint{j + 1}'
        joint = {'samples': 0, 'lat_ns': []}
        stats.append(joint)
        for name, (timer, subs, trigger, outs) in SHAPES[shape].items():
            node = Node(name, namespace=ns, context=context, start_parameter_services=False,
                        enable_rosout=False)
            pubs = [(node.create_publisher(messages[t][0], t, CONTROL_QOS), messages[t][1])
                    for t in outs]

            def publish(stamp, pubs=pubs):
                for pub, make in pubs:
                    pub.publish(make(stamp))

            for topic in subs:
                if name == 'joint_sim':           # the command closes the loop: its latency
                    def on_msg(msg, joint=joint):
                        if window['on']:
                            st = msg.header.stamp
                            joint['lat_ns'].append(time.time_ns() - st.sec * 10**9 - st.nanosec)
                elif topic == trigger:
                    def on_msg(msg, publish=publish):
                        publish(msg.header.stamp)
                else:
                    def on_msg(msg):
                        pass
                node.create_subscription(messages[topic][0], topic, on_msg, CONTROL_QOS)
            if timer == 'timer':
                def on_timer(node=node, publish=publish, joint=joint, name=name):
                    publish(node.get_clock().now().to_msg())
                    if name == 'joint_sim' and window['on']:
                        joint['samples'] += 1
                node.create_timer(PERIOD_S, on_timer)
            elif timer == 'tick':
                node.create_timer(PERIOD_S, lambda node=node: node.get_clock().now())
            executor.add_node(node)
            nodes.append(node)
    t_on = time.monotonic() + warmup_s
    t_off = t_on + duration_s
    cpu0 = None
    while True:
        executor.spin_once(timeout_sec=0.05)
        now = time.monotonic()
        if cpu0 is None and now >= t_on:
            window['on'] = True
            cpu0, wall0 = time.process_time(), now
        if now >= t_off:
            break
    cpu1, wall1 = time.process_time(), time.monotonic()
    window['on'] = False
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown(context=context)
    wall = wall1 - wall0
    lat = np.concatenate([np.asarray(j['lat_ns'], float) for j in stats]) * 1e-6
    return {'samples': [j['samples'] for j in stats],
            'commands': [len(j['lat_ns']) for j in stats],
            'rate_hz': [j['samples'] / wall for j in stats],
            'cpu_percent': 100.0 * (cpu1 - cpu0) / wall,
            'latency_ms': [float(np.percentile(lat, q)) for q in (50, 99)] + [float(lat.max())]
            if lat.size else None,
            'duration_s': wall}


def measure(shape: str, n_joints: int, duration_s: float, warmup_s: float,
            domain_id: int = 95) -> dict:
    """Run one shape in a child process (the whole environment passed on); return its row."""
    cmd = [sys.executable, '-m', 'hasel_ssm_ros.bench.rclpy_floor', '--child', shape,
           '--joints', str(n_joints), '--duration', str(duration_s), '--warmup', str(warmup_s),
           '--domain-id', str(domain_id)]
    out = subprocess.run(cmd, env=dict(os.environ), capture_output=True, text=True,
                         timeout=warmup_s + duration_s + 120.0)
    if out.returncode != 0:
        raise RuntimeError(f'bench_rclpy_floor: the {shape} child failed '
                           f'(status {out.returncode}): {out.stderr.strip()[-2000:]}')
    m = json.loads(out.stdout.strip().splitlines()[-1])
    mean_rate = float(np.mean(m['rate_hz']))
    row = {'shape': shape, 'joints': n_joints, **counts(shape), **m,
           'cpu_per_joint_percent': m['cpu_percent'] / n_joints,
           'cpu_per_joint_at_1khz_percent': (m['cpu_percent'] / n_joints / (mean_rate * PERIOD_S)
                                             if mean_rate > 0 else None)}
    return row


def print_table(rows):
    """Print one line per shape and joint count."""
    print('bare rclpy graphs, one process each (callbacks only answer); per joint and sample: '
          'publishes / deliveries / timer events; CPU in % of one core')
    print(f'{"shape":8s} {"joints":>6s} {"pub/del/tim":>11s} {"rate Hz":>8s} '
          f'{"CPU %":>6s} {"CPU/joint at 1 kHz %":>21s} {"latency p50/p99/max ms":>23s}')
    for r in rows:
        lat = '/'.join(f'{v:.2f}' for v in r['latency_ms']) if r['latency_ms'] else '-'
        per = r['cpu_per_joint_at_1khz_percent']
        print(f'{r["shape"]:8s} {r["joints"]:6d} '
              f'{r["publishes"]:>3d}/{r["deliveries"]:>3d}/{r["timers"]:>3d} '
              f'{min(r["rate_hz"]):8.1f} {r["cpu_percent"]:6.1f} '
              f'{"-" if per is None else f"{per:.1f}":>21s} {lat:>23s}')


def plot(rows, path: str, target_percent: float = 15.0):
    """Bar chart of the CPU per joint at 1 kHz per shape and joint count, with the target."""
    plt = common.pyplot()
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    labels = [f'{r["shape"]}\nx{r["joints"]}' for r in rows]
    values = [r['cpu_per_joint_at_1khz_percent'] or 0.0 for r in rows]
    ax.bar(range(len(rows)), values, color='tab:blue')
    ax.axhline(target_percent, color='tab:red', ls='--', label=f'target {target_percent:g} %')
    ax.set_xticks(range(len(rows)), labels)
    ax.set_ylabel('CPU per joint at 1 kHz (% of a core)')
    ax.set_title('bare rclpy graphs (callbacks only answer), one process')
    ax.legend()
    common.save_figure(fig, path, 120)


def main(argv=None):
    """Run the benchmark from the command line (``argv``: default ``sys.argv[1:]``)."""
    parser = common.parser(__doc__, None, 'write rclpy_floor.json and rclpy_floor.png into '
                           'this directory', '5 s per shape instead of 15 s')
    parser.add_argument('--shape', choices=tuple(SHAPES), action='append', default=None,
                        help='measure only this shape (repeatable; default all)')
    common.add_joints_option(parser, 'joints side by side, or a list of counts to measure in '
                             'turn')
    parser.add_argument('--duration', type=float, default=None,
                        help='measurement window per run in s (overrides --quick)')
    parser.add_argument('--warmup', type=float, default=1.0,
                        help='warm-up per run in s (default %(default)s)')
    parser.add_argument('--load', type=int, default=0, metavar='N',
                        help='run N busy loops during the measurement (default 0)')
    parser.add_argument('--domain-id', type=int, default=95,
                        help='ROS_DOMAIN_ID of the graphs (default %(default)s)')
    parser.add_argument('--child', choices=tuple(SHAPES), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    joint_counts = common.joint_counts(parser, 'bench_rclpy_floor', args.joints)
    duration = args.duration if args.duration is not None else (5.0 if args.quick else 15.0)
    if duration <= 0 or args.warmup < 0 or args.load < 0:
        parser.exit(2, 'bench_rclpy_floor: --duration must be > 0, --warmup and --load '
                    '>= 0\n')
    if args.child:
        print(json.dumps(run_child(args.child, joint_counts[0], duration, args.warmup,
                                   args.domain_id)))
        return 0
    t0 = time.perf_counter()
    rows = []
    with common.busy_loops(args.load):
        for shape in args.shape or tuple(SHAPES):
            for n in joint_counts:
                rows.append({**measure(shape, n, duration, args.warmup, args.domain_id),
                             'load': args.load})
    print_table(rows)
    if args.out:
        common.write_results(args.out, 'rclpy_floor', rows, lambda png: plot(rows, png), t0)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
