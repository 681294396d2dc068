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
Issue 13, finding 9: ROS-style parameter names, and the old names refused, naming the new.

A user upgrading with an old params file or ``-p`` must not get a silent default: an old name
given at start-up stops the node with one line naming the new one, and one set at run time
(``SetParameters``, ``SetParametersAtomically``, ``Node.set_parameters``) is refused with a
reason naming the new one while the old value stays in force.
"""

import importlib
import os
import subprocess
import sys

from conftest import spin_until
from hasel_ssm_ros.bringup import NODES
from hasel_ssm_ros.nodes.common import make_executor, RENAMED_PARAMETERS
from hasel_ssm_ros.nodes.pi_feedback import PiFeedback
from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
from hypothesis import given, HealthCheck, settings, strategies as st
import pytest
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
import rclpy
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter
import yaml

BIN = os.path.dirname(sys.executable)
DOMAIN = 76
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _make(exe, context, tmp_path, overrides=()):
    module, cls = NODES[exe]
    over = list(overrides)
    if exe == 'recorder':
        over.append(Parameter('bag', value=str(tmp_path / f'bag{len(os.listdir(tmp_path))}')))
    return getattr(importlib.import_module(module), cls)(context=context,
                                                         parameter_overrides=over)


@pytest.fixture()
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _declared(context, tmp_path):
    """Return node executable -> {parameter name: value} of every node with its defaults."""
    out = {}
    for exe in sorted(NODES):
        node = _make(exe, context, tmp_path)
        out[exe] = {n: p.value for n, p in node._parameters.items()}
        node.destroy_node()
    return out


def test_every_new_name_is_declared_and_no_old_name_is(context, tmp_path):
    declared = _declared(context, tmp_path)
    every = set().union(*declared.values())
    assert set(RENAMED_PARAMETERS.values()) <= every
    assert not set(RENAMED_PARAMETERS) & every
    # ROS style: lowercase snake_case, for every parameter of every node
    assert all(n == n.lower() for n in every), sorted(n for n in every if n != n.lower())
    # config/nodes.yaml holds no old name in any section
    with open(os.path.join(ROOT, 'config', 'nodes.yaml'), encoding='utf-8') as f:
        data = yaml.safe_load(f)
    keys = {k for section in data.values() for k in section['ros__parameters']}
    assert not keys & set(RENAMED_PARAMETERS)


def test_an_old_name_at_start_up_stops_every_node_that_declares_the_new_one(context, tmp_path):
    declared = _declared(context, tmp_path)
    tried = 0
    for exe, names in declared.items():
        for old, new in RENAMED_PARAMETERS.items():
            if new not in names:
                continue
            value = names[new]
            with pytest.raises(ValueError) as exc:       # ParameterError: run() prints it
                _make(exe, context, tmp_path, [Parameter(old, value=value)]).destroy_node()
            msg = str(exc.value)
            assert '\n' not in msg and msg.startswith(f'parameter {old} was renamed to {new}')
            assert f'set {new} instead' in msg, msg
            tried += 1
    # every old name is refused by at least one node (the gains by pi_feedback, twice each)
    assert tried >= len(RENAMED_PARAMETERS)


def test_the_old_name_and_the_new_one_together_are_still_refused(context, tmp_path):
    # the new value would win silently otherwise: the old one is a mistake either way
    with pytest.raises(ValueError, match='parameter V_max_V was renamed to voltage_max_v'):
        SafetySupervisor(context=context, parameter_overrides=[
            Parameter('voltage_max_v', value=6000.0), Parameter('V_max_V', value=6000.0)])


def test_set_parameters_services_refuse_an_old_name_naming_the_new_one(context):
    pi = PiFeedback(context=context, parameter_overrides=[Parameter('mode', value='fb'),
                                                          Parameter('kp', value=100.0)])
    client_node = rclpy.create_node('renamed_client', context=context)
    ex = make_executor(context)
    for n in (pi, client_node):
        ex.add_node(n)
    try:
        one = client_node.create_client(SetParameters, '/pi_feedback/set_parameters')
        atomic = client_node.create_client(SetParametersAtomically,
                                           '/pi_feedback/set_parameters_atomically')
        assert spin_until(ex, lambda: one.service_is_ready() and atomic.service_is_ready())
        req = SetParameters.Request(parameters=[
            Parameter('kp_V_per_rad', value=5.0).to_parameter_msg(),
            Parameter('ki', value=7.0).to_parameter_msg()])
        future = one.call_async(req)
        assert spin_until(ex, future.done)
        old, new = future.result().results
        assert not old.successful
        assert 'parameter kp_V_per_rad was renamed to kp' in old.reason, old.reason
        assert new.successful                      # SetParameters: each parameter on its own
        req = SetParametersAtomically.Request(parameters=[
            Parameter('kp', value=9.0).to_parameter_msg(),
            Parameter('dV_max_V', value=5.0).to_parameter_msg()])
        future = atomic.call_async(req)
        assert spin_until(ex, future.done)
        result = future.result().result
        assert not result.successful
        assert 'dV_max_V was renamed to voltage_step_max_v' in result.reason, result.reason
        # the old values stay: kp as at start-up (the atomic request failed as a whole)
        assert pi.get_parameter('kp').value == 100.0 and pi.stage.pi.kp_V_per_rad == 100.0
        assert pi.get_parameter('ki').value == 7.0 and pi.stage.pi.ki_V_per_rad_s == 7.0
        assert not pi.has_parameter('kp_V_per_rad') and not pi.has_parameter('dV_max_V')
    finally:
        ex.shutdown()
        client_node.destroy_node()
        pi.destroy_node()


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(old=st.lists(st.sampled_from(sorted(RENAMED_PARAMETERS)), min_size=1, max_size=4),
       kp=st.floats(0.0, 1e4), ema=st.floats(1e-3, 1.0))
def test_any_request_holding_an_old_name_changes_nothing_and_names_each_new_one(
        context, old, kp, ema):
    pi = PiFeedback(context=context, parameter_overrides=[Parameter('mode', value='fb')])
    try:
        before = {n: p.value for n, p in pi._parameters.items()}
        request = [Parameter('kp', value=kp), Parameter('ema_alpha', value=ema)] + [
            Parameter(n, value=1.0) for n in old]
        with pytest.raises(ParameterNotDeclaredException) as exc:
            pi.set_parameters_atomically(request)
        for n in old:
            assert f'parameter {n} was renamed to {RENAMED_PARAMETERS[n]}' in str(exc.value)
        assert {n: p.value for n, p in pi._parameters.items()} == before
        assert pi.stage.pi.kp_V_per_rad == 0.0
        # without the old names the same request goes through
        assert pi.set_parameters_atomically(request[:2]).successful
        assert pi.get_parameter('kp').value == kp and pi.stage.pi.kp_V_per_rad == kp
    finally:
        pi.destroy_node()


def test_an_old_params_file_stops_the_console_scripts_naming_the_new_names(tmp_path):
    path = tmp_path / 'old.yaml'
    path.write_text(yaml.safe_dump({
        '/**': {'ros__parameters': {'T_s_s': 0.001, 'V_max_V': 8000.0}},
        'clutch_scheduler': {'ros__parameters': {'eps_V': 300.0}},
        'excitation': {'ros__parameters': {'amplitude_V': 4000.0}}}))
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN))
    cases = [('clutch_scheduler', 'parameter T_s_s was renamed to sample_period_s'),
             ('excitation', 'parameter amplitude_V was renamed to amplitude_v'),
             ('feedforward', 'parameter V_max_V was renamed to voltage_max_v')]
    procs = [(exe, words, subprocess.Popen(
        [os.path.join(BIN, exe), '--ros-args', '--params-file', str(path)], env=env,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)) for exe, words in cases]
    for exe, words, proc in procs:
        out, err = proc.communicate(timeout=120)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert proc.returncode == 2, (exe, proc.returncode, err)
        assert len(lines) == 1 and 'Traceback' not in err, (exe, err)
        assert words in lines[0], (exe, lines[0])
