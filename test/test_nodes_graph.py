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

"""The control graph's nodes in one process (topics in -> topics out), over the real rclpy."""

import json
import math
import time

from conftest import tracking_errors
from hasel_ssm_interfaces.msg import MuscleCommand
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.bench.control import record_forced
from hasel_ssm_ros.model.slow_manifold import SlowManifold
from hasel_ssm_ros.nodes.clutch_scheduler import ClutchSchedulerNode
from hasel_ssm_ros.nodes.common import CONTROL_QOS, make_executor, message_class, muscle_command
from hasel_ssm_ros.nodes.feedforward import Feedforward
from hasel_ssm_ros.nodes.joint_sim import JointSim
from hasel_ssm_ros.nodes.pi_feedback import PiFeedback
from hasel_ssm_ros.nodes.reference import Reference
from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
from hasel_ssm_ros.plant.joint import JointParams
import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter


@pytest.fixture(scope='module')
def model_json():
    """Return the JSON of an SM fitted offline on two short forced recordings."""
    data = [record_forced(JointParams(), 30.0, seed=s) for s in (1, 2)]
    sm = SlowManifold.fit(data, order=7, monotone=True, input_unit='V', output_unit='rad',
                          u_range=(-8000.0, 8000.0))
    return sm.to_json()


@pytest.fixture()
def ros():
    """Initialise rclpy on an isolated domain for one test."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=77)
    yield context
    rclpy.try_shutdown(context=context)


class Monitor(Node):
    """Record what arrives on the joint's topics."""

    def __init__(self, context, namespace):
        super().__init__('monitor', namespace=namespace, context=context)
        self.msgs = {t: [] for t in (itf.TOPIC_JOINT_STATES, itf.TOPIC_REFERENCE,
                                     itf.TOPIC_MUSCLE_COMMAND, itf.TOPIC_FEEDFORWARD)}
        for topic in self.msgs:
            self.create_subscription(message_class(topic), topic,
                                     lambda m, t=topic: self.msgs[t].append(m), CONTROL_QOS)


def _graph(context, namespace, mode, model, kp, ki, ref, clock=True):
    def p(**kw):
        return [Parameter(k, value=v) for k, v in kw.items()]

    # joint_sim is the time source (/clock); the others follow it, so a loaded machine slows
    # the whole graph down instead of desynchronising the reference from the plant
    kw = {'context': context, 'namespace': namespace}
    sim = p(use_sim_time=True) if clock else []
    nodes = [JointSim(parameter_overrides=p(seed=3, publish_clock=clock), **kw),
             Reference(parameter_overrides=p(**ref) + sim, **kw),
             ClutchSchedulerNode(parameter_overrides=p(mode=mode) + sim, **kw),
             SafetySupervisor(parameter_overrides=sim, **kw)]
    if mode in ('ff', 'ff+fb'):
        nodes.append(Feedforward(parameter_overrides=p(model=model) + sim, **kw))
    if mode in ('fb', 'ff+fb'):
        nodes.append(PiFeedback(parameter_overrides=p(mode=mode, kp=kp, ki=ki) + sim, **kw))
    return nodes


def _spin(context, nodes, sims, n_ticks, wall_limit_s=60.0):
    ex = make_executor(context)
    for n in nodes:
        ex.add_node(n)
    t0 = time.monotonic()
    while min(s.plant.state.time_s for s in sims) < n_ticks * 1e-3 \
            and time.monotonic() - t0 < wall_limit_s:
        ex.spin_once(timeout_sec=0.01)
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()


def _tracking(monitor):
    """Return RMS error (deg) of joint_states against the latest reference, last 60 %."""
    err, v_js = tracking_errors(monitor.msgs[itf.TOPIC_REFERENCE],
                                monitor.msgs[itf.TOPIC_JOINT_STATES])
    err = np.degrees(err)
    tail = err[int(0.4 * err.size):]
    return float(np.sqrt(np.mean(tail ** 2))), float(np.max(np.abs(v_js)))


def test_ff_fb_graph_tracks_a_sine_and_carries_the_sensor_stamps(ros, model_json):
    ref = {'kind': 'sine', 'amplitude_rad': math.radians(20.0), 'frequency_hz': 0.25,
           'duration_s': 60.0}
    nodes = _graph(ros, '/arm', 'ff+fb', model_json, 1.5e4, 3e4, ref)
    mon = Monitor(ros, '/arm')
    _spin(ros, nodes + [mon], [nodes[0]], 4000)
    rms, peak = _tracking(mon)
    assert peak > math.radians(10.0)              # it moved, on both sides of zero ...
    assert rms < 4.0                              # ... and followed the sine
    js_stamps = {(m.header.stamp.sec, m.header.stamp.nanosec)
                 for m in mon.msgs[itf.TOPIC_JOINT_STATES]}
    cmd = mon.msgs[itf.TOPIC_MUSCLE_COMMAND]
    carried = [(m.header.stamp.sec, m.header.stamp.nanosec) in js_stamps for m in cmd]
    assert sum(carried) > 0.9 * len(cmd)          # commands carry their sensor sample's stamp
    for m in cmd:
        assert list(m.name) == list(itf.side_names('elbow'))
        assert not (m.clutch_engaged[0] and m.clutch_engaged[1])   # never both clutches
        assert all(0.0 <= v <= 8000.0 for v in m.voltage_v)
        assert m.clutch_engaged[0] or m.voltage_v[0] == 0.0   # no voltage on a released side
        assert m.clutch_engaged[1] or m.voltage_v[1] == 0.0


def test_two_joints_side_by_side_in_namespaces_do_not_cross_talk(ros, model_json):
    up = {'kind': 'sine', 'amplitude_rad': math.radians(15.0), 'frequency_hz': 0.3}
    hold = {'kind': 'sine', 'amplitude_rad': 0.0}
    a = _graph(ros, '/left_arm', 'ff', model_json, 0.0, 0.0, up)
    b = _graph(ros, '/right_arm', 'ff', model_json, 0.0, 0.0, hold, clock=False)  # one /clock
    mon_a, mon_b = Monitor(ros, '/left_arm'), Monitor(ros, '/right_arm')
    _spin(ros, a + b + [mon_a, mon_b], [a[0], b[0]], 2500)
    assert _tracking(mon_a)[1] > math.radians(8.0)
    assert _tracking(mon_b)[1] < math.radians(0.5)   # nothing from /left_arm reached it
    assert max(abs(m.theta_d) for m in mon_a.msgs[itf.TOPIC_FEEDFORWARD]) > 0.2
    assert mon_b.msgs[itf.TOPIC_FEEDFORWARD]
    assert all(m.theta_d == 0.0 for m in mon_b.msgs[itf.TOPIC_FEEDFORWARD])


def test_feedforward_refuses_a_malformed_model_and_keeps_the_old_one(ros, model_json):
    node = Feedforward(parameter_overrides=[Parameter('model', value=model_json)],
                       context=ros)
    before = node.stage.model
    bad = json.loads(model_json)
    bad['coefficients'] = [0.0, -1e-4] + bad['coefficients'][2:]   # folds back
    for text, why in ((json.dumps(bad), 'monoton'), ('{"coefficients": [1.0]', 'JSON'),
                      (json.dumps({**json.loads(model_json), 'u_min': 9000.0}), 'range'),
                      (json.dumps({**json.loads(model_json), 'output_unit': 'm'}), 'rad')):
        res = node.set_parameters([Parameter('model', value=text)])[0]
        assert not res.successful and why in res.reason, res.reason
        assert node.stage.model is before
    assert node.get_parameter('model').value == model_json
    good = SlowManifold.from_dict(json.loads(model_json))
    assert node.set_parameters([Parameter('model', value=good.to_json())])[0] \
        .successful
    assert node.wait_for_model(10.0)           # its inverse table is built off the control path
    assert node.stage.model is not before and node.n_model_updates == 1
    assert node.set_parameters([Parameter('model', value='')])[0].successful
    assert node.stage.model is None and node.stage.compute(0.3) == 0.0   # cleared: V_ff = 0
    node.destroy_node()


def test_parameters_are_validated_and_a_refused_value_leaves_the_old_one(ros):
    pi = PiFeedback(context=ros, parameter_overrides=[Parameter('mode', value='fb'),
                                                      Parameter('kp', value=100.0)])
    res = pi.set_parameters([Parameter('kp', value=-5.0)])[0]
    assert not res.successful and pi.get_parameter('kp').value == 100.0
    assert pi.stage.pi.kp_V_per_rad == 100.0
    assert pi.set_parameters([Parameter('kp', value=250.0)])[0].successful
    assert pi.stage.pi.kp_V_per_rad == 250.0                 # an accepted change is applied
    res = pi.set_parameters([Parameter('voltage_step_max_v', value=5.0)])[0]
    assert not res.successful                                 # read-only after start-up
    pi.destroy_node()
    with pytest.raises(ValueError, match="mode must be 'fb' or 'ff\\+fb'"):
        PiFeedback(context=ros, parameter_overrides=[Parameter('mode', value='ff')])
    with pytest.raises(ValueError, match='reference kind must be one of'):
        Reference(context=ros, parameter_overrides=[Parameter('kind', value='zigzag')])


def test_config_nodes_yaml_holds_every_node_default(ros, tmp_path):
    """
    ``config/nodes.yaml`` is the list of defaults: it must match what the nodes declare.

    The shared parameters are in its ``/**:`` section only (with the defaults of
    ``hasel_ssm_ros.limits``), never repeated in a node's section; each node's section and the
    shared ones it declares are exactly its declarations.
    """
    import importlib
    from pathlib import Path

    from hasel_ssm_ros.bringup import NODES
    from hasel_ssm_ros.nodes.shared_limits import SHARED
    import yaml

    path = Path(__file__).resolve().parents[1] / 'config' / 'nodes.yaml'
    data = yaml.safe_load(path.read_text())
    shared = data.pop('/**')['ros__parameters']
    assert shared == {name: spec[0] for name, spec in SHARED.items()}
    seen, users = set(), {name: [] for name in SHARED}
    for exe, (module, cls) in NODES.items():
        over = [Parameter('bag', value=str(tmp_path / 'b'))] if exe == 'recorder' else []
        node = getattr(importlib.import_module(module), cls)(context=ros,
                                                             parameter_overrides=over)
        section = data[node.get_name()]['ros__parameters']
        seen.add(node.get_name())
        declared = {n: node.get_parameter(n).value for n in node._parameters
                    if n not in ('use_sim_time', 'start_type_description_service')}
        if exe == 'recorder':
            declared['bag'] = ''
        for name in SHARED:
            if name in declared:
                users[name].append(exe)
                assert node.describe_parameter(name).read_only, (exe, name)
                assert node.describe_parameter(name).description == SHARED[name][1], (exe, name)
        node.destroy_node()
        assert not set(section) & set(shared), (exe, 'repeats a shared parameter')
        assert dict(section, **{k: v for k, v in shared.items() if k in declared}) == declared, \
            exe
    assert seen == set(data)
    # the limits the anti-windup depends on are declared by both ends
    assert {'pi_feedback', 'safety_supervisor'} <= set(users['voltage_step_max_v'])
    assert {'pi_feedback', 'safety_supervisor', 'feedforward', 'trainer'} \
        <= set(users['voltage_max_v'])


def test_joint_sim_releases_the_muscles_when_commands_stop(ros):
    sim = JointSim(context=ros, parameter_overrides=[
        Parameter('command_timeout_samples', value=50)])
    cmd = Node('commander', context=ros)
    pub = cmd.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, CONTROL_QOS)
    ex = make_executor(ros)
    for n in (sim, cmd):
        ex.add_node(n)
    names = list(itf.side_names(itf.DEFAULT_JOINT_NAME))
    on = muscle_command(sim.get_clock().now().to_msg(), names, (4000.0, 0.0, 1.0, 0.0),
                        (1.0, 0.0))
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:                   # a supervisor commanding 4 kV
        pub.publish(on)
        ex.spin_once(timeout_sec=0.001)
    assert sim._command == (4000.0, 0.0, 1, 0) and sim.n_watchdog == 0
    ticks = sim._ticks                                # ... that dies
    while sim._command != (0.0, 0.0, 0, 0) and sim._ticks - ticks < 1000:
        ex.spin_once(timeout_sec=0.001)
    assert sim._command == (0.0, 0.0, 0, 0) and sim.n_watchdog == 1
    # the timeout in samples, counted from the last command taken (a few may still have been
    # queued when the commander stopped)
    assert 50 <= sim._ticks - ticks <= 61
    for n in (sim, cmd):
        ex.remove_node(n)
        n.destroy_node()
