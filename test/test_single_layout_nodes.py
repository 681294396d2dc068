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
Issue 11, finding 2: the nodes in the single-muscle layout (``muscles: single``, stroke in m).

One process, the real rclpy.  The plant is a first-order stand-in defined here (the package's
``SingleMuscle`` comes on another branch): ``joint_sim`` builds it through its
``_make_plant`` factory, monkeypatched.
"""

import os
import subprocess
import sys
import time

from conftest import tracking_errors
from hasel_ssm_interfaces.msg import MuscleCommand
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.io.bags import FeedforwardCdr, JointStateCdr, MuscleCommandCdr, read_messages
from hasel_ssm_ros.model.slow_manifold import SlowManifold
from hasel_ssm_ros.nodes import joint_sim
from hasel_ssm_ros.nodes.clutch_scheduler import ClutchSchedulerNode
from hasel_ssm_ros.nodes.common import (CONTROL_QOS, control_qos, feedback_state,
                                        feedforward_state, joint_reference, joint_state,
                                        make_executor, message_class)
from hasel_ssm_ros.nodes.excitation import Excitation
from hasel_ssm_ros.nodes.feedforward import Feedforward
from hasel_ssm_ros.nodes.hardware_bridge import HardwareBridge
from hasel_ssm_ros.nodes.pi_feedback import PiFeedback
from hasel_ssm_ros.nodes.recorder import Recorder
from hasel_ssm_ros.nodes.reference import Reference
from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter

NAME = 'hasel'
NAMES = [NAME]
SLOPE_M_PER_V = 1.5e-6
"""Static map of the stand-in: 12 mm at 8 kV (the package's 14-pouch model gives 12.8 mm)."""
BIN = os.path.dirname(sys.executable)


def _layout(**kw):
    base = {'muscles': 'single', 'output_unit': 'm', 'joint_name': NAME}
    base.update(kw)
    return [Parameter(k, value=v) for k, v in base.items()]


def _model_json(slope=SLOPE_M_PER_V, unit='m', u_min=0.0):
    return SlowManifold(coefficients=np.array([0.0, slope]), u_min=u_min, u_max=8000.0,
                        input_unit='V', output_unit=unit).to_json()


class StandInMuscle:
    """A first-order muscle ``tau s' = k V - s`` in m (the SingleMuscle API, no more)."""

    def __init__(self, T_s_s, tau_s=0.02, slope=SLOPE_M_PER_V):
        self.T_s_s, self.tau_s, self.slope = T_s_s, tau_s, slope
        self.n_steps = 0
        self.stroke_m = 0.0

    def step(self, V_V):
        self.stroke_m += self.T_s_s / self.tau_s * (self.slope * V_V - self.stroke_m)
        self.n_steps += 1
        return self.stroke_m

    def measure(self):
        return self.stroke_m

    def reset(self):
        self.stroke_m = 0.0


class Bench(Node):
    """Publish on the joint's topics and record what comes back."""

    TOPICS = (itf.TOPIC_JOINT_STATES, itf.TOPIC_FEEDFORWARD, itf.TOPIC_FEEDBACK,
              itf.TOPIC_REFERENCE, itf.TOPIC_MUSCLE_REQUEST, itf.TOPIC_MUSCLE_COMMAND)

    def __init__(self, context, listen=()):
        super().__init__('bench', context=context)
        self.pubs = {t: self.create_publisher(_type(t), t, CONTROL_QOS)
                     for t in self.TOPICS if t not in listen}
        self.got = {t: [] for t in listen}
        for t in listen:
            self.create_subscription(_type(t), t, lambda m, t=t: self.got[t].append(m),
                                     control_qos(1000))

    def send(self, topic, stamp, position=(), effort=(), names=NAMES):
        if topic in itf.MUSCLE_TOPICS:       # effort: the voltages, position: the clutches
            msg = MuscleCommand(name=list(names), voltage_v=list(effort),
                                clutch_engaged=[p == 1.0 for p in position])
            msg.header.stamp = stamp
            self.pubs[topic].publish(msg)
            return
        if topic == itf.TOPIC_FEEDFORWARD:   # a stroke in m and V_ff
            self.pubs[topic].publish(feedforward_state(stamp, names[0], 'm', position[0], 0.0,
                                                       effort[0], 'slow_manifold'))
            return
        if topic == itf.TOPIC_FEEDBACK:      # a filtered stroke in m and V_fb
            self.pubs[topic].publish(feedback_state(stamp, names[0], 'm', position[0], 0.0,
                                                    effort[0]))
            return
        if topic == itf.TOPIC_REFERENCE:     # a set point: a stroke in m
            self.pubs[topic].publish(joint_reference(stamp, names[0], 'm', position[0]))
            return
        self.pubs[topic].publish(joint_state(stamp, names, position, (), effort))


def _type(topic):
    return message_class(topic)


def _spin_until(context, nodes, done, timeout_s=20.0, each=None):
    ex = make_executor(context)
    for n in nodes:
        ex.add_node(n)
    t_end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < t_end and not done():
            if each is not None:
                each()
            ex.spin_once(timeout_sec=0.002)
    finally:
        for n in nodes:
            ex.remove_node(n)
    return done()


def _connected(bench, node_pub_topics):
    return lambda: all(bench.count_subscribers(t) >= 1 for t in node_pub_topics)


def test_the_scheduler_sums_ff_and_fb_of_one_stamp_into_one_muscle(ros_nodes):
    context, nodes = ros_nodes
    sched = ClutchSchedulerNode(context=context, parameter_overrides=_layout(mode='ff+fb'))
    bench = Bench(context, listen=(itf.TOPIC_MUSCLE_REQUEST,))
    nodes += [sched, bench]
    assert _spin_until(context, nodes, _connected(bench, (itf.TOPIC_FEEDFORWARD,
                                                          itf.TOPIC_FEEDBACK)))
    assert sched.count_subscribers(itf.TOPIC_MUSCLE_COMMAND) == 0   # no clutch to restart
    sent, pending = [], []

    def each():
        if pending:          # the V_ff of this stamp is in: its V_fb follows
            stamp, v_fb = pending[0]
            if itf.stamp_to_ns(stamp.sec, stamp.nanosec) in sched._v_ff:
                bench.send(itf.TOPIC_FEEDBACK, stamp, [0.003], [v_fb])
                sent.append(pending.pop())
        elif len(sent) < 3:
            k = len(sent)
            stamp = bench.get_clock().now().to_msg()
            bench.send(itf.TOPIC_FEEDFORWARD, stamp, [0.004], [(3000.0, 2000.0, 100.0)[k]])
            pending.append((stamp, (500.0, -2500.0, 0.0)[k]))

    got = bench.got[itf.TOPIC_MUSCLE_REQUEST]
    assert _spin_until(context, nodes, lambda: len(got) >= 3, each=each)
    for msg in got:
        assert list(msg.name) == NAMES and len(msg.clutch_engaged) == 0 and \
            len(msg.ramp_gain) == 0
    assert [list(m.voltage_v) for m in got] == [[3500.0], [0.0], [100.0]]   # >= 0: it pulls
    assert [m.header.stamp for m in got] == [stamp for stamp, _ in sent]


def test_the_supervisor_clamps_slews_trips_on_the_stroke_and_sends_voltage_0(ros_nodes):
    context, nodes = ros_nodes
    sup = SafetySupervisor(context=context, parameter_overrides=_layout(
        voltage_step_max_v=1000.0, voltage_min_v=0.0, joint_state_timeout_s=0.5,
        command_timeout_s=0.5,
        limits_peer=''))
    bench = Bench(context, listen=(itf.TOPIC_MUSCLE_COMMAND,))
    nodes += [sup, bench]
    assert _spin_until(context, nodes, _connected(bench, (itf.TOPIC_JOINT_STATES,
                                                          itf.TOPIC_MUSCLE_REQUEST)))
    strokes = [0.002] * 12 + [0.002 + 0.0004 * k for k in range(1, 28)] + [0.0128] * 10
    plan = list(zip(strokes, [9500.0] * len(strokes)))
    got = bench.got[itf.TOPIC_MUSCLE_COMMAND]
    last = []

    def each():
        if plan:
            s, v = plan.pop(0)
            stamp = bench.get_clock().now().to_msg()
            bench.send(itf.TOPIC_JOINT_STATES, stamp, [s])
            bench.send(itf.TOPIC_MUSCLE_REQUEST, stamp, (), [v])
            last[:] = [stamp]
            time.sleep(0.002)

    def answered():
        return not plan and any(m.header.stamp == last[0] for m in got[-3:])

    assert _spin_until(context, nodes, lambda: sup.sup.state == 'TRIPPED' or answered(),
                       each=each)
    assert sup.sup.state == 'RUNNING', sup.sup.trip_reason   # 0.4 mm a sample: no jump
    for msg in got:
        assert list(msg.name) == NAMES and len(msg.clutch_engaged) == 0 and \
            len(msg.ramp_gain) == 0
    volts = [m.voltage_v[0] for m in got if m.voltage_v[0] > 0.0]
    assert volts[:3] == [1000.0, 2000.0, 3000.0]          # slewed by dV_max from 0 V
    assert max(volts) == 8000.0                           # saturated to V_max
    plan[:] = [(0.0128 + 0.0004 * k, 9500.0) for k in range(1, 43)]    # up to 29.6 mm
    plan += [(0.0305, 9500.0)] * 5                         # beyond s_max = 0.03 m: trips
    assert _spin_until(context, nodes, lambda: sup.sup.state == 'TRIPPED', each=each)
    assert sup.sup.trip_reason == 'stroke 0.030500 m outside [-0.002, 0.03]'   # s_max_m
    assert _spin_until(context, nodes, lambda: got[-1].voltage_v[0] == 0.0, each=each)
    n = len(got)
    assert _spin_until(context, nodes, lambda: len(got) > n + 2, each=each)   # repeated ...
    for msg in got[n - 1:]:                               # ... the safe state: voltage [0]
        assert list(msg.voltage_v) == [0.0] and list(msg.name) == NAMES and \
            not msg.clutch_engaged


def test_the_supervisor_trips_on_a_stroke_outside_its_bounds_in_m(ros_nodes):
    context, nodes = ros_nodes
    sup = SafetySupervisor(context=context, parameter_overrides=_layout(
        s_min_m=-0.001, s_max_m=0.012, max_step_m=0.05, joint_state_timeout_s=0.2,
        command_timeout_s=0.2, limits_peer=''))
    bench = Bench(context, listen=(itf.TOPIC_MUSCLE_COMMAND,))
    nodes += [sup, bench]
    assert sup.sup.limits.theta_max_rad == 0.012 and sup.sup.watchdog.max_angle_step_rad == 0.05
    assert _spin_until(context, nodes, _connected(bench, (itf.TOPIC_JOINT_STATES,
                                                          itf.TOPIC_MUSCLE_REQUEST)))
    plan = [0.005] * 5 + [0.02] * 5

    def each():
        if plan:
            stamp = bench.get_clock().now().to_msg()
            bench.send(itf.TOPIC_JOINT_STATES, stamp, [plan.pop(0)])
            bench.send(itf.TOPIC_MUSCLE_REQUEST, stamp, (), [100.0])
            time.sleep(0.002)

    assert _spin_until(context, nodes, lambda: sup.sup.state == 'TRIPPED', each=each)
    assert sup.sup.trip_reason == 'stroke 0.020000 m outside [-0.001, 0.012]'


def test_pi_feedback_takes_kp_ki_in_the_unit_and_range_of_its_output_unit(ros_nodes):
    context, nodes = ros_nodes
    # kp 1e9 V/m is in the stroke's range [0, 1e10], 1e9 V/rad is outside [0, 1e8]
    with pytest.raises(ValueError) as err:
        PiFeedback(context=context, parameter_overrides=_layout(
            muscles='antagonistic', output_unit='rad', joint_name='elbow', kp=1e9))
    msg = str(err.value)
    assert '\n' not in msg and 'parameter kp' in msg and '[0.0, 100000000.0]' in msg, msg
    wide = PiFeedback(context=context, parameter_overrides=_layout(kp=1e9, ki=1e10))
    assert wide.stage.pi.kp_V_per_rad == 1e9 and wide.stage.pi.ki_V_per_rad_s == 1e10
    assert 'V/m' in wide.describe_parameter('kp').description
    assert 'V/(m s)' in wide.describe_parameter('ki').description
    wide.destroy_node()
    pi = PiFeedback(context=context, parameter_overrides=_layout(
        mode='fb', kp=2e5, ki=0.0, ema_alpha=1.0))
    bench = Bench(context, listen=(itf.TOPIC_FEEDBACK,))
    nodes += [pi, bench]
    assert not pi.set_parameters([Parameter('ki', value=2e11)])[0].successful   # > 1e11
    assert pi.set_parameters([Parameter('ki', value=1e3)])[0].successful
    assert pi.stage.pi.ki_V_per_rad_s == 1e3
    assert (pi._sigma, pi._hold) == (1, False)           # the right side, never held
    assert _spin_until(context, nodes, _connected(bench, (itf.TOPIC_JOINT_STATES,
                                                          itf.TOPIC_REFERENCE)))
    got = bench.got[itf.TOPIC_FEEDBACK]
    sent = []

    def each():
        if len(sent) < 5:
            stamp = bench.get_clock().now().to_msg()
            bench.send(itf.TOPIC_REFERENCE, stamp, [0.004])
            bench.send(itf.TOPIC_MUSCLE_COMMAND, stamp, (), [1500.0])
            time.sleep(0.005)
            bench.send(itf.TOPIC_JOINT_STATES, stamp, [0.003])
            sent.append(stamp)
            time.sleep(0.005)

    assert _spin_until(context, nodes, lambda: len(got) >= 3, each=each)
    assert pi._v_prev == 1500.0 and (pi._sigma, pi._hold) == (1, False)
    assert got[-1].output_unit == 'm' and got[-1].joint_name == NAME
    assert got[-1].theta_filtered == 0.003 and got[-1].error == pytest.approx(0.001)
    v_fb = got[-1].v_fb_v
    assert 200.0 <= v_fb < 210.0           # k_p e = 2e5 V/m * 1 mm, plus a little integral


def test_feedforward_refuses_a_model_of_the_other_unit_or_a_signed_range(ros_nodes):
    context, nodes = ros_nodes
    with pytest.raises(ValueError) as err:
        Feedforward(context=context, parameter_overrides=_layout(model=_model_json(unit='rad')))
    msg = str(err.value)
    assert msg.startswith('parameter model: ') and '\n' not in msg
    assert "maps V -> rad, but parameter output_unit is 'm'" in msg
    ff = Feedforward(context=context, parameter_overrides=_layout(model=_model_json()))
    nodes.append(ff)
    for bad, words in ((_model_json(unit='rad'), 'output_unit'),
                       (_model_json(u_min=-8000.0), 'outside the voltages the muscle takes')):
        result = ff.set_parameters([Parameter('model', value=bad)])[0]
        assert not result.successful and words in result.reason, result.reason
    assert ff.stage.model.output_unit == 'm'
    assert ff.stage.compute(0.003) == pytest.approx(2000.0)
    assert ff.stage.compute(-0.01) == pytest.approx(0.0)


def test_the_reference_plays_a_stroke_around_its_offset_in_m(ros_nodes):
    context, nodes = ros_nodes
    ref = Reference(context=context, parameter_overrides=_layout(kind='sine', duration_s=10.0,
                                                                 frequency_hz=1.0))
    nodes.append(ref)
    values = np.array(ref.theta_d)
    assert values.min() == pytest.approx(0.0005, abs=1e-6)
    assert values.max() == pytest.approx(0.0045, abs=1e-6)
    joint = Reference(context=context, parameter_overrides=[
        Parameter('kind', value='sine'), Parameter('duration_s', value=10.0)])
    nodes.append(joint)
    assert max(joint.theta_d) == pytest.approx(np.radians(30.0))     # rad: unchanged


def test_the_excitation_of_a_single_muscle_is_one_sided(ros_nodes):
    context, nodes = ros_nodes
    one = Excitation(context=context, parameter_overrides=_layout(duration_s=60.0, seed=2))
    two = Excitation(context=context, parameter_overrides=[
        Parameter('duration_s', value=60.0), Parameter('seed', value=2)])
    nodes += [one, two]
    assert min(one.u) >= 0.0 and max(one.u) > 6000.0        # [0, V_max]: the muscle's range
    assert min(two.u) < -6000.0 and max(two.u) > 6000.0      # the joint: signed


def test_joint_sim_drives_its_single_muscle_with_the_one_voltage(ros_nodes, monkeypatch):
    context, nodes = ros_nodes
    made = []

    def make(muscles, T_s_s, seed, *args):
        assert muscles == 'single'
        made.append(StandInMuscle(T_s_s))
        return made[-1], 8000.0

    monkeypatch.setattr(joint_sim, '_make_plant', make)
    with pytest.raises(ValueError, match="output_unit must be 'm'"):
        joint_sim.JointSim(context=context, parameter_overrides=_layout(output_unit='rad'))
    sim = joint_sim.JointSim(context=context, parameter_overrides=_layout())
    bench = Bench(context, listen=(itf.TOPIC_JOINT_STATES,))
    nodes += [sim, bench]
    assert _spin_until(context, nodes, _connected(bench, (itf.TOPIC_MUSCLE_COMMAND,)))
    bench.send(itf.TOPIC_MUSCLE_COMMAND, bench.get_clock().now().to_msg(), (), [4000.0])
    got = bench.got[itf.TOPIC_JOINT_STATES]
    assert _spin_until(context, nodes, lambda: got and got[-1].position[0] > 0.005)
    assert list(got[-1].name) == NAMES and sim.n_commands == 1
    bench.send(itf.TOPIC_MUSCLE_COMMAND, bench.get_clock().now().to_msg(), (), [9000.0])
    assert _spin_until(context, nodes, lambda: sim.n_interlock == 1)   # over V_max: refused
    assert sim._command == (0.0, 0.0, 0, 0)


def test_the_hardware_bridge_refuses_the_single_layout_in_one_line(ros_nodes):
    context, _ = ros_nodes
    with pytest.raises(ValueError) as err:
        HardwareBridge(context=context, parameter_overrides=_layout())
    msg = str(err.value)
    assert '\n' not in msg and 'muscles' in msg and 'antagonistic' in msg


def test_start_up_refusals_of_the_single_layout_are_one_line_and_status_2(fresh_domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain))
    single = ['-p', 'muscles:=single', '-p', 'output_unit:=m']
    cases = [('pi_feedback', single + ['-p', 'kp:=1e11'],
              ['parameter kp', '100000000000.0', '[0.0, 10000000000.0]']),
             ('hardware_bridge', single, ['parameter muscles', "'single'", 'antagonistic']),
             ('feedforward', single + ['-p', "model:='" + _model_json(unit='rad') + "'"],
              ['parameter model', "maps V -> rad, but parameter output_unit is 'm'"])]
    procs = [(exe, words, subprocess.Popen([os.path.join(BIN, exe), '--ros-args', *args],
                                           env=env, stdout=subprocess.PIPE,
                                           stderr=subprocess.PIPE, text=True))
             for exe, args, words in cases]
    for exe, words, proc in procs:
        out, err = proc.communicate(timeout=120)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert proc.returncode == 2, (exe, proc.returncode, err)
        assert len(lines) == 1 and 'Traceback' not in err and not out.strip(), (exe, err)
        for w in words:
            assert w in lines[0], (exe, w, lines[0])


def test_a_composed_single_muscle_graph_closes_the_loop_and_tracks(ros_nodes, monkeypatch):
    context, nodes = ros_nodes
    plants = []

    def make(muscles, T_s_s, seed, *args):
        plants.append(StandInMuscle(T_s_s))
        return plants[-1], 8000.0

    monkeypatch.setattr(joint_sim, '_make_plant', make)
    sim_time = [Parameter('use_sim_time', value=True)]
    # the model is 10 % off the plant's slope: the PI takes the rest
    graph = [joint_sim.JointSim(context=context, parameter_overrides=_layout(
                 publish_clock=True)),
             Reference(context=context, parameter_overrides=_layout(
                 kind='sine', frequency_hz=0.5, duration_s=60.0) + sim_time),
             Feedforward(context=context, parameter_overrides=_layout(
                 model=_model_json(slope=1.1 * SLOPE_M_PER_V)) + sim_time),
             PiFeedback(context=context, parameter_overrides=_layout(
                 kp=1e5, ki=5e6) + sim_time),
             ClutchSchedulerNode(context=context, parameter_overrides=_layout() + sim_time),
             SafetySupervisor(context=context, parameter_overrides=_layout(
                 joint_state_timeout_s=0.5, command_timeout_s=0.5, clock_timeout_s=1.0)
                 + sim_time)]
    # (the bench listens to muscle_request too: a publisher there beside the clutch_scheduler
    # would be a second controller, which trips the supervisor)
    bench = Bench(context, listen=(itf.TOPIC_JOINT_STATES, itf.TOPIC_REFERENCE,
                                   itf.TOPIC_MUSCLE_COMMAND, itf.TOPIC_MUSCLE_REQUEST))
    nodes += graph + [bench]
    plant = plants[0]
    assert _spin_until(context, nodes, lambda: plant.n_steps >= 4000, timeout_s=240.0)
    sup = graph[-1]
    assert sup.sup.state == 'RUNNING', sup.sup.trip_reason
    cmds = bench.got[itf.TOPIC_MUSCLE_COMMAND]
    assert cmds and all(list(m.name) == NAMES and len(m.voltage_v) == 1 for m in cmds)
    err, v_js = tracking_errors(bench.got[itf.TOPIC_REFERENCE],
                                bench.got[itf.TOPIC_JOINT_STATES])
    err = err[len(v_js) // 2:]                               # the second half
    assert v_js.max() > 0.004 and v_js.min() >= 0.0          # it followed the sine up ...
    assert float(np.sqrt(np.mean(err ** 2))) < 0.0003        # ... within 0.3 mm RMS


def test_the_recorder_writes_a_one_muscle_command_as_decoded(ros_nodes, tmp_path):
    context, _ = ros_nodes
    rec = Recorder(context=context, parameter_overrides=[
        Parameter('bag', value=str(tmp_path / 'bag')), Parameter('mode', value='ff+fb')])
    stamp = 1_000_000_000
    rec._latest[itf.TOPIC_JOINT_STATES][stamp] = JointStateCdr(stamp, 1, (0.003,), (), ())
    rec._latest[itf.TOPIC_FEEDFORWARD][stamp] = FeedforwardCdr(stamp, 0.004, 0.0, 2000.0)
    assert rec._write_state(stamp + 5, MuscleCommandCdr(stamp, 1, (2100.0,), (), ()))
    assert rec.received['/controller_state'] == 1
    rec.destroy_node()
    (_, state), = read_messages(tmp_path / 'bag', '/controller_state')
    assert (state.v_right_v, state.v_left_v, state.clutch_right, state.clutch_left) == (
        2100.0, 0.0, 1, 0)
    assert (state.theta_rad, state.theta_d_rad, state.v_ff_v) == (0.003, 0.004, 2000.0)
