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
Issue 10, point 1: one definition of each shared limit, and a check that the nodes agree.

The shared parameters come from the ``/**:`` section of a params file (in-process nodes get it
through their ``--ros-args``, as ``bringup --layout composed`` passes it; a separate process
through its command line, as ``--layout isolated`` does); the safety supervisor asks
``pi_feedback`` for its values and refuses to leave the safe state when ``dV_max`` differs.
"""

import os
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hasel_ssm_interfaces.msg import MuscleCommand
from hasel_ssm_ros import bringup
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros import limits as lim
from hasel_ssm_ros.control.safety import SafetyLimits
from hasel_ssm_ros.device import protocol
from hasel_ssm_ros.nodes.common import (CONTROL_QOS, control_qos, joint_state, make_executor,
                                        muscle_command)
from hasel_ssm_ros.nodes.pi_feedback import PiFeedback
from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
from hasel_ssm_ros.plant.hasel import HaselParams
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
import yaml

WAIT_S = 30.0          # discovery of a node in another process, on a loaded machine


def _params_file(tmp_path, shared, name='limits.yaml', **sections):
    data = {'/**': {'ros__parameters': shared}}
    data.update({k: {'ros__parameters': v} for k, v in sections.items()})
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return str(path)


class _Bench(Node):
    """Play the plant and the request path; record the supervisor's commands and diagnostics."""

    def __init__(self, context, namespace):
        super().__init__('bench', namespace=namespace, context=context)
        self.js = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
        self.req = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST, CONTROL_QOS)
        self.cmds, self.diag = [], []
        self.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, self.cmds.append,
                                 control_qos(1000))
        self.create_subscription(DiagnosticArray, '/diagnostics', self.diag.append, 10)
        self.names = list(itf.side_names(itf.DEFAULT_JOINT_NAME))

    def sample(self):
        stamp = self.get_clock().now().to_msg()
        self.js.publish(joint_state(stamp, [itf.DEFAULT_JOINT_NAME], [0.1]))
        self.req.publish(muscle_command(stamp, self.names, (3000.0, 0.0, 1, 0), (1.0, 0.0)))


def _spin(ex, until, seconds, each=None, period_s=0.005):
    """
    Spin until ``until()`` or ``seconds``; call ``each`` every ``period_s`` on the way.

    One sample per loop would queue events faster than ``spin_once`` takes them (each sample
    is two messages, and a command back): a backlog that delays timers and service answers.
    """
    t_end = time.monotonic() + seconds
    t_next = 0.0
    while time.monotonic() < t_end and not until():
        if each is not None and time.monotonic() >= t_next:
            t_next = time.monotonic() + period_s
            each()
        ex.spin_once(timeout_sec=0.001)
    return until()


@pytest.fixture()
def ros(fresh_domain):
    """Return ``(context, domain, made)``: an initialised context; nodes in ``made`` die."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    made = []
    yield context, fresh_domain, made
    for n in made:
        n.destroy_node()
    rclpy.try_shutdown(context=context)


# ------------------------------------------------------------------ one definition

def test_the_core_defaults_are_the_limits_module():
    assert SafetyLimits() == SafetyLimits(lim.V_MIN_V, lim.V_MAX_V, lim.DV_MAX_V,
                                          lim.THETA_MIN_RAD, lim.THETA_MAX_RAD)
    assert HaselParams().V_max_V == lim.V_MAX_V == protocol.V_MAX_V == 8000.0
    assert lim.DV_MAX_V == 20.0 and lim.T_S_S == 1e-3


def test_disagreements_name_both_values_and_skip_what_one_side_lacks():
    a = {'voltage_max_v': 8000.0, 'voltage_step_max_v': 20.0, 'joint_name': 'elbow',
         'sample_period_s': 1e-3}
    b = {'voltage_max_v': 8000.0, 'voltage_step_max_v': 5.0, 'joint_name': 'elbow'}
    assert lim.disagreements(a, b, '/sup', '/pi') == [
        'voltage_step_max_v 20.0 in /sup, 5.0 in /pi']
    assert lim.disagreements(a, dict(a)) == []


def test_the_wildcard_section_reaches_nodes_in_any_namespace(ros, tmp_path):
    context, _, made = ros
    path = _params_file(tmp_path, {'voltage_max_v': 4000.0, 'voltage_step_max_v': 5.0},
                        pi_feedback={'kp': 7.0})
    for ns in ('/', '/arm/left'):
        args = ['--ros-args', '-r', f'__ns:={ns}', '--params-file', path]
        pi = PiFeedback(context=context, cli_args=args)
        sup = SafetySupervisor(context=context, cli_args=args)
        made += [pi, sup]
        for n in (pi, sup):
            assert n.get_parameter('voltage_max_v').value == 4000.0, (ns, n.get_name())
            assert n.get_parameter('voltage_step_max_v').value == 5.0, (ns, n.get_name())
        assert sup.sup.limits.dV_max_V == 5.0 and sup.sup.limits.V_max_V == 4000.0
    # a node-name section without a namespace is the root namespace's only
    assert made[0].get_parameter('kp').value == 7.0
    assert made[2].get_parameter('kp').value == 0.0


# ------------------------------------------------------------------ the start-up check

def _supervisor_rig(context, made, namespace='/j', params_file=None):
    args = ['--ros-args'] + (['--params-file', params_file] if params_file else [])
    sup = SafetySupervisor(context=context, namespace=namespace, cli_args=args,
                           parameter_overrides=[Parameter('joint_state_timeout_s', value=0.5),
                                                Parameter('command_timeout_s', value=0.5)])
    bench = _Bench(context, namespace)
    made += [sup, bench]
    ex = make_executor(context)
    for n in (sup, bench):
        ex.add_node(n)
    return ex, sup, bench


def test_a_pi_feedback_with_another_dv_max_keeps_the_supervisor_in_the_safe_state(ros, tmp_path):
    # pi_feedback in its own process (as bringup --layout isolated starts it), dV_max 5 V from
    # the /**: section of its params file; the supervisor here has the default 20 V
    context, domain, made = ros
    path = _params_file(tmp_path, {'voltage_step_max_v': 5.0})
    proc = subprocess.Popen(
        [sys.executable, '-m', 'hasel_ssm_ros.nodes.pi_feedback', '--ros-args', '-r',
         '__ns:=/j', '--params-file', path], env=dict(os.environ, ROS_DOMAIN_ID=str(domain)),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        ex, sup, bench = _supervisor_rig(context, made)
        if not _spin(ex, lambda: sup.peer_check.answers > 0, WAIT_S, bench.sample):
            proc.terminate()
            pytest.fail(f'pi_feedback never answered: {proc.communicate(timeout=20)[1]}')
        reason = sup.sup.trip_reason
        assert sup.sup.state == 'TRIPPED'
        assert 'voltage_step_max_v 20.0 in /j/safety_supervisor, 5.0 in /j/pi_feedback' \
            in reason
        assert 'voltage_max_v' not in reason                       # only what differs
        # fresh, sane inputs keep coming: only the safe state goes out, ERROR on /diagnostics
        _spin(ex, lambda: False, 0.5)          # the bench receives what was sent before
        n = len(bench.cmds)
        _spin(ex, lambda: False, 1.5, bench.sample)
        assert len(bench.cmds) > n and all(m.voltage_v[0] == 0.0 and not m.clutch_engaged[0]
                                           for m in bench.cmds[n:])
        errors = [s for d in bench.diag for s in d.status if s.level == DiagnosticStatus.ERROR
                  and s.name.startswith('/j/safety_supervisor')]
        assert errors and errors[-1].message == reason and '\n' not in reason
        ok, why = sup.reset()
        assert not ok and 'voltage_step_max_v 20.0' in why
        assert sup.sup.state == 'TRIPPED'
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def test_a_pi_feedback_with_the_same_limits_lets_the_supervisor_run(ros, tmp_path):
    # both in this process (as bringup --layout composed makes them), both read dV_max 1e4 V
    # from the /**: section
    context, _, made = ros
    path = _params_file(tmp_path, {'voltage_step_max_v': 1e4})
    pi = PiFeedback(context=context, cli_args=['--ros-args', '-r', '__ns:=/j',
                                               '--params-file', path])
    made.append(pi)
    ex, sup, bench = _supervisor_rig(context, made, params_file=path)
    ex.add_node(pi)
    assert sup.sup.limits.dV_max_V == pi.stage._dV_max == 1e4
    assert _spin(ex, lambda: sup.peer_check.answers > 0, WAIT_S, bench.sample), \
        'pi_feedback never answered'
    assert sup.peer_check.mismatch is None and sup.sup.trip_reason is None
    assert _spin(ex, lambda: sup.sup.state == 'RUNNING' and any(
        m.voltage_v[0] == 3000.0 for m in bench.cmds), 5.0, bench.sample)   # 3 kV in one step
    assert sup.reset()[0]


def test_without_a_pi_feedback_the_supervisor_warns_once_and_runs(ros):
    context, _, made = ros
    ex, sup, bench = _supervisor_rig(context, made)
    assert _spin(ex, lambda: sup.peer_check._warned, 10.0, bench.sample)
    assert sup.peer_check.answers == 0 and sup.sup.trip_reason is None
    assert sup.sup.state == 'RUNNING' and any(m.voltage_v[0] > 0.0 for m in bench.cmds)


# ------------------------------------------------------------------ bringup

def test_composed_bringup_refuses_nodes_that_disagree_naming_both_values(ros, tmp_path):
    context, _, _ = ros
    _, specs = bringup.parse_graph({'nodes': [
        {'executable': 'pi_feedback', 'parameters': {'voltage_step_max_v': 5.0}},
        {'executable': 'safety_supervisor'}]})
    with pytest.raises(bringup.GraphError) as info:
        bringup.ComposedGraph(specs, context=context)
    text = str(info.value)
    assert 'voltage_step_max_v differs in namespace /: 5.0 in /pi_feedback, 20.0 in ' \
           '/safety_supervisor' in text and '\n' not in text
    # one /**: section for the whole graph: they agree
    path = _params_file(tmp_path, {'voltage_step_max_v': 5.0, 'voltage_max_v': 6000.0,
                                   'kp': 1.0})
    _, specs = bringup.parse_graph({'params_file': os.path.basename(path), 'nodes': [
        {'executable': 'pi_feedback', 'parameters': {'kp': 3.0}},
        {'executable': 'safety_supervisor'}, {'executable': 'feedforward'}]}, str(tmp_path))
    graph = bringup.ComposedGraph(specs, context=context)
    try:
        assert {n.get_name(): n.get_parameter('voltage_max_v').value for n in graph.nodes} == {
            'pi_feedback': 6000.0, 'safety_supervisor': 6000.0, 'feedforward': 6000.0}
        assert graph.node('safety_supervisor').sup.limits.dV_max_V == 5.0
        # a node's own parameters come after the graph's /**: section, and win
        assert graph.node('pi_feedback').get_parameter('kp').value == 3.0
    finally:
        graph.stop()


def test_a_graph_params_file_comes_first_on_every_node(tmp_path):
    (tmp_path / 'all.yaml').write_text('{}\n')
    (tmp_path / 'own.yaml').write_text('{}\n')
    _, specs = bringup.parse_graph({'params_file': 'all.yaml', 'nodes': [
        {'executable': 'joint_sim', 'params_file': 'own.yaml'}, {'executable': 'reference'}]},
        str(tmp_path))
    assert specs[0].ros_args() == ['--ros-args', '--params-file', str(tmp_path / 'all.yaml'),
                                   '--params-file', str(tmp_path / 'own.yaml')]
    assert specs[1].ros_args() == ['--ros-args', '--params-file', str(tmp_path / 'all.yaml')]
    with pytest.raises(bringup.GraphError, match='params_file .*missing.yaml does not exist'):
        bringup.parse_graph({'params_file': 'missing.yaml', 'nodes': [
            {'executable': 'joint_sim'}]}, str(tmp_path))
