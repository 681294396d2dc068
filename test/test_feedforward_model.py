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
Issue 9, findings 2 to 4: run-time parameters no node may die or stall from.

Malformed and oversized ``model`` values for ``feedforward`` (refused with the reason, the
old model answering), exceptions in any node's parameter callbacks, ``use_sim_time`` switched
at run time on every node, and the control loop's stall while big or hostile models are set,
counted in control samples.
"""

import importlib
import json
import os
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hasel_ssm_interfaces.msg import FeedforwardState, JointReference
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.bringup import NODES
from hasel_ssm_ros.control.stages import FeedforwardStage
from hasel_ssm_ros.model import slow_manifold as sm_mod
from hasel_ssm_ros.nodes.common import control_qos, joint_reference, make_executor, ParamGuard
from hasel_ssm_ros.nodes.feedforward import Feedforward
import numpy as np
import pytest
from rcl_interfaces.msg import Log
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile

GOOD = {'model_type': sm_mod.MODEL_TYPE, 'coefficients': [0.0, 1.2e-4, 0.0, 1e-13],
        'u_min': -8000.0, 'u_max': 8000.0, 'input_unit': 'V', 'output_unit': 'rad'}
DOMAIN = 72


def _model(**change):
    return json.dumps({**GOOD, **change})


def _big_list_model(n_chars: int) -> str:
    """About ``n_chars`` of JSON: a huge coefficient list ending in a NaN (refused at last)."""
    n = n_chars // 5
    return ('{"coefficients": [0.0, 1.2e-4, ' + '0.0, ' * n + 'NaN], "u_min": -8000.0, '
            '"u_max": 8000.0, "input_unit": "V", "output_unit": "rad"}')


def _order_300k_model() -> str:
    """Return an order-300000 model a bound-less parser accepts (g = 0.5 u, [-1, 1] V)."""
    return json.dumps({'coefficients': [0.0, 0.5] + [0.0] * 299_999, 'u_min': -1.0,
                       'u_max': 1.0, 'input_unit': 'V', 'output_unit': 'rad'})


def _largest_valid_model() -> str:
    """Return the costliest model the schema accepts: 32 coefficients, MAX_N_GRID."""
    coef = [0.0, 1.2e-4] + [0.0] * (sm_mod.MAX_COEFFICIENTS - 3) + [1e-130]
    return _model(coefficients=coef, n_grid=sm_mod.MAX_N_GRID)


@pytest.fixture()
def ros():
    """Initialise rclpy on an isolated domain for one test."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.mark.parametrize('text, why', [
    ('[' * 8000 + ']' * 8000, "'['"),                             # RecursionError on main
    (_model(coefficients=json.loads('[' * 4 + '0.0' + ']' * 4)), "'['"),
    (_model(u_min=-10 ** 400), 'u_min'),                            # OverflowError on main
    (_model(n_grid=10 ** 13), 'n_grid'),                            # MemoryError on main
    (_model()[:-1] + ', "n_grid": ' + '1' * 5000 + '}', 'n_grid'),   # int digit limit
    (_model(coefficients=[0.0, 1.2e-4] + [0.0] * 31), 'at most 32'),
    (_model(coefficients=[0.0, 1.2e-4, float('nan')]), 'finite'),
    (_model() + ' ' * 10_000_000, 'characters'),                    # 10 MB: accepted on main
    (_big_list_model(10_000_000), 'characters'),                    # 10 MB: seconds on main
    (_order_300k_model(), 'characters'),                            # accepted on main
    (_model(u_min=9000.0), 'empty or reversed'),
    (_model(output_unit='m'), 'rad'),
])
def test_malformed_models_are_refused_naming_the_problem_and_the_old_model_answers(
        ros, text, why):
    node = Feedforward(context=ros, parameter_overrides=[Parameter('model', value=_model())])
    before, answer = node.stage.model, node.stage.compute(0.3)
    res = node.set_parameters([Parameter('model', value=text)])[0]
    assert not res.successful and why in res.reason, res.reason[:500]
    assert '\n' not in res.reason and len(res.reason) <= 300
    assert node.stage.model is before and node.stage.compute(0.3) == answer
    assert node.get_parameter('model').value == _model() and node.n_model_updates == 0
    node.destroy_node()


def test_an_accepted_model_comes_in_force_off_the_parameter_callback_and_is_counted(ros):
    node = Feedforward(context=ros)
    assert node.stage.model is None and node.stage.compute(0.3) == 0.0
    res = node.set_parameters([Parameter('model', value=_largest_valid_model())])[0]
    assert res.successful, res.reason
    assert node.wait_for_model(10.0) and node.n_model_updates == 1
    assert node.stage.model.n_grid == sm_mod.MAX_N_GRID and node.stage.model.order == 31
    assert abs(node.stage.compute(0.3) - 2500.0) < 1.0          # 0.3 rad = 1.2e-4 V^-1 u
    assert node.set_parameters([Parameter('model', value='')])[0].successful
    assert node.stage.model is None and node.n_model_updates == 2   # cleared at once
    node.destroy_node()


def test_without_a_model_it_says_v_ff_is_zero_on_diagnostics_and_in_a_warn_line(ros):
    # issue 13, finding 1: never a silent zero
    node = Feedforward(context=ros)
    probe = Node('ff_probe', context=ros)
    diag, logs = [], []
    probe.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diag.extend(
        s for s in m.status if s.name == '/feedforward: model'), 100)
    probe.create_subscription(Log, '/rosout', lambda m: logs.append(m) if m.name ==
                              'feedforward' else None, QoSProfile(depth=100))
    ex = make_executor(ros)
    ex.add_node(node)
    ex.add_node(probe)

    def wait_for(level, text):
        t_end = time.monotonic() + 10.0
        while time.monotonic() < t_end:
            if diag and diag[-1].level == level and text in diag[-1].message:
                return True
            ex.spin_once(timeout_sec=0.02)
        return False

    assert wait_for(DiagnosticStatus.WARN, 'V_ff = 0: no model')
    assert node.set_parameters([Parameter('model', value=_model())])[0].successful
    assert node.wait_for_model(10.0)
    assert wait_for(DiagnosticStatus.OK,
                    f'model in force: model_type {sm_mod.MODEL_TYPE}, order 3')
    assert node.set_parameters([Parameter('model', value='')])[0].successful
    assert wait_for(DiagnosticStatus.WARN, 'V_ff = 0: no model')
    t_end = time.monotonic() + 5.0

    def warned():
        return any(m.level == Log.WARN and 'model cleared: V_ff = 0' in m.msg for m in logs)

    while not warned() and time.monotonic() < t_end:
        ex.spin_once(timeout_sec=0.02)
    assert warned()
    for n in (node, probe):
        ex.remove_node(n)
        n.destroy_node()


def test_param_guard_turns_any_check_exception_into_a_refusal_and_apply_errors_are_logged(ros):
    node = Node('guarded', context=ros)
    node.declare_parameter('x', 1.0)
    applied = []

    def check(values):
        if values['x'] < 0:
            raise RuntimeError('negative x broke the check')
        if values['x'] > 100:
            raise RecursionError('maximum recursion depth exceeded')

    def apply(values, changed):
        applied.append(values['x'])
        if values['x'] == 13.0:
            raise ZeroDivisionError('apply failed')

    ParamGuard(node, check, apply)
    for value, kind in ((-1.0, 'RuntimeError'), (1e3, 'RecursionError')):
        res = node.set_parameters([Parameter('x', value=value)])[0]
        assert not res.successful and kind in res.reason, res.reason
        assert node.get_parameter('x').value == 1.0
    assert node.set_parameters([Parameter('x', value=13.0)])[0].successful   # no exception
    assert applied == [13.0] and node.get_parameter('x').value == 13.0
    node.destroy_node()


def _node_of(exe, context, tmp_path, overrides=()):
    module, cls = NODES[exe]
    over = list(overrides)
    if exe == 'recorder':
        over.append(Parameter('bag', value=str(tmp_path / f'bag{len(os.listdir(tmp_path))}')))
    return getattr(importlib.import_module(module), cls)(context=context,
                                                         parameter_overrides=over)


@pytest.mark.parametrize('exe', sorted(NODES))
def test_use_sim_time_cannot_be_switched_at_run_time_and_the_clock_stays(ros, tmp_path, exe):
    for start in (False, True):
        node = _node_of(exe, ros, tmp_path, [Parameter('use_sim_time', value=start)])
        assert node.get_clock().ros_time_is_active is start
        res = node.set_parameters([Parameter('use_sim_time', value=not start)])[0]
        assert not res.successful and 'use_sim_time:=true' in res.reason, res.reason
        assert node.get_parameter('use_sim_time').value is start
        assert node.get_clock().ros_time_is_active is start            # clock not switched
        assert node._time_source.ros_time_is_active is start
        # rclpy's TimeSource callback runs after the node's guard: the guard comes first
        guards = [cb for cb in node._on_set_parameters_callbacks
                  if getattr(cb, '__self__', None).__class__ is ParamGuard]
        assert guards and node._on_set_parameters_callbacks[0] is guards[0]
        assert node.set_parameters([Parameter('use_sim_time', value=start)])[0].successful
        node.destroy_node()


# ------------------------------------------------------------------ stall in control samples
STALL_MARGIN_SAMPLES = 100
"""Largest gap in feedforward's output accepted while a model is set: one sample is the
target (see bench_model_update); the rest is room for a loaded 2-core machine (today's main
stalls 2000 and more)."""


class _Probe(Node):
    """Send one reference now and then; note the stamp of every feedforward output."""

    def __init__(self, context):
        super().__init__('stall_probe', context=context)
        self.stamps = []
        self.v_ff = None
        self.create_subscription(FeedforwardState, itf.TOPIC_FEEDFORWARD, self._on_ff,
                                 control_qos(100_000))
        self.pub = self.create_publisher(JointReference, itf.TOPIC_REFERENCE, control_qos(10))
        self.create_timer(0.1, self._send)

    def _on_ff(self, msg):
        self.stamps.append(itf.stamp_to_ns(msg.header.stamp.sec, msg.header.stamp.nanosec))
        self.v_ff = msg.v_ff_v

    def _send(self):
        self.pub.publish(joint_reference(self.get_clock().now().to_msg(),
                                         itf.DEFAULT_JOINT_NAME, 'rad', 0.3))


def _missed_samples(stamps_ns, period_ns=1_000_000) -> int:
    """Return the most consecutive joint samples without a feedforward answer."""
    s = np.unique(np.asarray(stamps_ns, dtype=np.int64))
    return int(np.max(np.diff(s)) // period_ns - 1) if s.size > 1 else 10 ** 9


def test_big_and_hostile_models_do_not_stall_the_control_loop(ros):
    """joint_sim (1 kHz, simulated-time stamps k ms) in its own process; feedforward here."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN))
    sim = subprocess.Popen([sys.executable, '-m', 'hasel_ssm_ros.nodes.joint_sim',
                            '--ros-args', '-p', 'publish_clock:=true'],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ff = Feedforward(context=ros, parameter_overrides=[Parameter('model', value=_model())])
    probe = _Probe(ros)
    ex = make_executor(ros)
    ex.add_node(ff)
    ex.add_node(probe)
    results = []

    def spin(duration_s):
        t_end = time.monotonic() + duration_s
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.01)

    def set_on_the_executor(text):
        # like a SetParameters request: the parameter callback runs on the executor thread
        def once():
            timer.cancel()
            results.append(ff.set_parameters([Parameter('model', value=text)])[0])
        timer = ff.create_timer(0.001, once)

    # built before the graph runs: the test thread is the executor's (no spin while building)
    cases = [('10 MB', _big_list_model(10_000_000)), ('order 300k', _order_300k_model()),
             ('largest valid', _largest_valid_model())]
    try:
        t0 = time.monotonic()
        while len(probe.stamps) < 1000 and time.monotonic() - t0 < 60.0:
            ex.spin_once(timeout_sec=0.01)
        assert len(probe.stamps) >= 1000, 'feedforward does not answer joint_sim'
        gaps, accepted = {}, {}
        for name, text in cases:
            mark = len(probe.stamps)
            set_on_the_executor(text)
            while not results:                          # a stalled callback ends late
                spin(0.05)
            spin(0.5)                                   # the answers after it arrive
            accepted[name] = results.pop().successful
            gaps[name] = _missed_samples(probe.stamps[max(mark - 5, 0):])
        print(f'control samples missed while setting: {gaps}')
        assert all(g <= STALL_MARGIN_SAMPLES for g in gaps.values()), gaps
        assert accepted == {'10 MB': False, 'order 300k': False, 'largest valid': True}
        assert ff.wait_for_model(10.0) and ff.stage.model.n_grid == sm_mod.MAX_N_GRID
        mark = len(probe.stamps)
        t0 = time.monotonic()
        while len(probe.stamps) < mark + 200 and time.monotonic() - t0 < 20.0:
            spin(0.05)
        assert len(probe.stamps) >= mark + 200         # still answering with the new model
        new = FeedforwardStage(sm_mod.SlowManifold.from_json(_largest_valid_model()), 8000.0)
        assert probe.v_ff == new.compute(0.3)
    finally:
        for n in (ff, probe):
            ex.remove_node(n)
            n.destroy_node()
        sim.terminate()
        sim.wait(10)


def _namespaced(tmp_path, key, namespaces):
    """Start one feedforward per namespace with a params file of ``key``; return their models."""
    from hasel_ssm_ros.io.params import write_params_yaml
    path = tmp_path / 'model.yaml'
    write_params_yaml(path, key, sm_mod.SlowManifold.from_json(_model()))
    context = rclpy.Context()
    args = ['--ros-args', '--params-file', str(path)]
    rclpy.init(context=context, domain_id=DOMAIN, args=args)
    try:
        nodes = [Feedforward(context=context, namespace=ns) for ns in namespaces]
        found = {n.get_fully_qualified_name(): n.stage.model is not None for n in nodes}
        for n in nodes:
            n.destroy_node()
        return found
    finally:
        rclpy.try_shutdown(context=context)


def test_the_trainers_params_file_gives_the_model_to_feedforward_under_any_namespace(tmp_path):
    # the trainer's default key; two joints side by side and the root namespace
    assert _namespaced(tmp_path, '/**/feedforward', ['elbow', 'wrist', '/']) == {
        '/elbow/feedforward': True, '/wrist/feedforward': True, '/feedforward': True}
    # a fully qualified key reaches that one node only
    assert _namespaced(tmp_path, '/elbow/feedforward', ['elbow', 'wrist']) == {
        '/elbow/feedforward': True, '/wrist/feedforward': False}
    # the old bare key, the trap of issue 13: only the root namespace's node matches it
    assert _namespaced(tmp_path, 'feedforward', ['elbow', '/']) == {
        '/elbow/feedforward': False, '/feedforward': True}
