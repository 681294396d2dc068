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

"""Tests of the bare-rclpy floor benchmark: its graph shape is the control graph's, and a run."""

import json

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.bench import rclpy_floor, ros_graph
from hasel_ssm_ros.bringup import ComposedGraph, load_graph
import rclpy

CONTROL = {itf.TOPIC_JOINT_STATES, itf.TOPIC_REFERENCE, itf.TOPIC_FEEDFORWARD,
           itf.TOPIC_FEEDBACK, itf.TOPIC_MUSCLE_REQUEST, itf.TOPIC_MUSCLE_COMMAND}


def test_the_graph_shape_subscribes_and_publishes_what_the_composed_graph_does(
        tmp_path, fresh_domain):
    # the benchmarked ff+fb graph, composed: every node's control-path subscriptions and
    # publications and its 1 kHz timers must be the bench's ``graph`` shape, or the floor it
    # measures is another graph's
    model = ros_graph.fit_model(duration_s=5.0, seeds=(1,))
    _, specs = load_graph(ros_graph.write_graph(str(tmp_path), model))
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    try:
        composed = ComposedGraph(specs, context=context)
        try:
            seen = {}
            for node in composed.nodes:
                subs = {s.topic_name.lstrip('/') for s in node.subscriptions} & CONTROL
                pubs = {p.topic_name.lstrip('/') for p in node.publishers} & CONTROL
                fast = sum(1 for t in node.timers if t.timer_period_ns == 1_000_000)
                seen[node.get_name()] = (subs, pubs, fast)
        finally:
            composed.stop()
    finally:
        rclpy.try_shutdown(context=context)
    shape = {name: (set(subs), set(outs), 1 if timer else 0)
             for name, (timer, subs, _, outs) in rclpy_floor.SHAPES['graph'].items()}
    assert seen == shape
    assert rclpy_floor.counts('graph') == {'publishes': 6, 'deliveries': 13, 'timers': 3}


def test_a_short_run_of_two_shapes_measures_each_joint_and_writes_its_files(
        tmp_path, capfd, living_children, fresh_domain):
    out = tmp_path / 'out'
    assert rclpy_floor.main(['--shape', 'fused', '--shape', 'chain5', '--joints', '1,2',
                             '--duration', '1.5', '--warmup', '0.5', '--out', str(out),
                             '--domain-id', str(fresh_domain)]) == 0
    printed = capfd.readouterr().out
    rows = json.loads((out / 'rclpy_floor.json').read_text())
    assert [(r['shape'], r['joints']) for r in rows] == [
        ('fused', 1), ('fused', 2), ('chain5', 1), ('chain5', 2)]
    for r in rows:
        assert len(r['rate_hz']) == r['joints'] and min(r['rate_hz']) > 100.0, r
        # every joint's loop closed: commands came back for its samples, none from nowhere
        assert all(0 < c <= s + 10 for c, s in zip(r['commands'], r['samples'])), r
        assert 0.0 < r['latency_ms'][0] <= r['latency_ms'][1] <= r['latency_ms'][2]
        assert r['cpu_percent'] > 0.0
        assert abs(r['cpu_per_joint_at_1khz_percent'] - r['cpu_percent'] / r['joints']
                   * 1000.0 / (sum(r['rate_hz']) / r['joints'])) < 1e-6
        assert f'{r["shape"]:8s} {r["joints"]:6d}' in printed
    assert (out / 'rclpy_floor.png').stat().st_size > 10_000
    assert not living_children()
