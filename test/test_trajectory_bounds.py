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
No trajectory freezes the graph, none asks the joint to move faster than it can.

Issue 24, finding 8 and the 1 ns step of finding 11.

On f1df29d rclpy deserialised a whole ``trajectory`` before the refusal, on the executor the
control path shares in the composed and fused layouts: 100 000 points froze the graph for
1.6-2.8 s, 1 000 000 for 27.7 s.  A ``joint_command`` velocity of 1e300 rad/s and a step to
``theta_max`` in 1 ns were accepted.  Now a trajectory is bounded by its serialised length and
point count before it is read, read from its bytes (only the joint's column), and the speed
limit (``max_speed_rad_per_s``, the supervisor's) bounds set points and trajectories.
"""

import os
import re
import struct
import subprocess
import sys
import threading
import time

from builtin_interfaces.msg import Duration, Time
from conftest import spin_for, spin_until
from hasel_ssm_interfaces.msg import JointReference, MuscleCommand
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.trajectory import TrajectoryError, TrajectoryFollower
from hasel_ssm_ros.nodes.common import CONTROL_QOS, control_qos, make_executor
from hasel_ssm_ros.nodes.reference import Reference
from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# --------------------------------------------------------------------------- a CDR writer
def _pad(buf, n):
    body = len(buf) - 4                     # alignment counts from after the header
    buf.extend(b'\0' * ((-body) % n))


def trajectory_cdr(names, points, stamp=(0, 0), frame_id='', big_endian=False) -> bytes:
    """
    Serialise a ``JointTrajectory`` (XCDR1) by hand, in either byte order.

    ``points`` are ``(positions, velocities, accelerations, effort, (sec, nanosec))``.
    """
    e = '>' if big_endian else '<'
    buf = bytearray(b'\0\0\0\0' if big_endian else b'\0\1\0\0')

    def u32(v):
        _pad(buf, 4)
        buf.extend(struct.pack(e + 'I', v))

    def string(text):
        raw = text.encode() + b'\0'
        u32(len(raw))
        buf.extend(raw)

    _pad(buf, 4)
    buf.extend(struct.pack(e + 'iI', *stamp))
    string(frame_id)
    u32(len(names))
    for name in names:
        string(name)
    u32(len(points))
    for *arrays, (sec, nanosec) in points:
        for values in arrays:
            u32(len(values))
            if values:
                _pad(buf, 8)
                buf.extend(struct.pack(f'{e}{len(values)}d', *values))
        _pad(buf, 4)
        buf.extend(struct.pack(e + 'iI', sec, nanosec))
    return bytes(buf)


def long_trajectory_cdr(n_points: int, theta=0.1) -> bytes:
    """
    Return a serialised one-joint trajectory of ``n_points`` (positions and velocities).

    Built with numpy: rclpy takes about 12 s to build and serialise a million points.
    """
    for frame_id in ('', 'a', 'ab', 'abc', 'abcd'):     # the points start 8-aligned
        head = trajectory_cdr(['elbow'], [], frame_id=frame_id)
        if (len(head) - 4) % 8 == 0:
            break
    head = bytearray(head[:-4]) + struct.pack('<I', n_points)
    assert (len(head) - 4) % 8 == 0
    rec = np.dtype([('n_pos', '<u4'), ('p0', '<u4'), ('pos', '<f8'), ('n_vel', '<u4'),
                    ('p1', '<u4'), ('vel', '<f8'), ('n_acc', '<u4'), ('n_eff', '<u4'),
                    ('sec', '<i4'), ('nanosec', '<u4')])
    assert rec.itemsize == 48
    points = np.zeros(n_points, dtype=rec)
    points['n_pos'] = points['n_vel'] = 1
    points['pos'] = theta
    t_ns = np.arange(1, n_points + 1, dtype=np.int64) * 1_000_000
    points['sec'], points['nanosec'] = t_ns // 10 ** 9, t_ns % 10 ** 9
    return bytes(head) + points.tobytes()


def _message(names, points, stamp=(0, 0), frame_id=''):
    msg = JointTrajectory(joint_names=list(names))
    msg.header.stamp = Time(sec=stamp[0], nanosec=stamp[1])
    msg.header.frame_id = frame_id
    for pos, vel, acc, eff, (sec, nanosec) in points:
        msg.points.append(JointTrajectoryPoint(
            positions=pos, velocities=vel, accelerations=acc, effort=eff,
            time_from_start=Duration(sec=sec, nanosec=nanosec)))
    return msg


NAMES = st.sampled_from([['elbow'], ['wrist', 'elbow'], ['elbow', 'a', 'b'], ['x'],
                         ['elbow', 'elbow'], []])
FRAME = st.sampled_from(['', 'w', 'abcde', 'base_link'])
STAMP = st.tuples(st.sampled_from([0, 3, -1, 2 ** 31 - 1]),
                  st.sampled_from([0, 7, 999_999_999, 1_000_000_000]))


@st.composite
def trajectories(draw):
    """Draw ``(names, points, stamp, frame_id)``: mostly one layout for every point, or any."""
    names = draw(NAMES)
    n = len(names)
    lengths = st.sampled_from([n, n, 0, 1, 2])
    uniform = draw(st.booleans())
    layout = [draw(lengths) for _ in range(4)]
    points = []
    for _ in range(draw(st.integers(0, 9))):
        counts = layout if uniform else [draw(lengths) for _ in range(4)]
        arrays = [draw(st.lists(st.floats(allow_nan=True), min_size=c, max_size=c))
                  for c in counts]
        points.append((*arrays, (draw(st.integers(-2, 5)), draw(st.integers(0, 999_999_999)))))
    return names, points, draw(STAMP), draw(FRAME)


def _decoded(decode, *args):
    try:
        return decode(*args)
    except itf.BadMessage as exc:
        return f'refused: {exc}'


def _same(a, b):
    """Equal decodes (NaN equal to NaN), or the same refusal."""
    if isinstance(a, str) or isinstance(b, str):
        return a == b
    if a.stamp_ns != b.stamp_ns:
        return False
    for x, y in zip(a[1:], b[1:]):
        if (x is None) != (y is None) or x is not None and not np.array_equal(
                np.array(x, dtype=float), np.array(y, dtype=float), equal_nan=True):
            return False
    return True


@settings(max_examples=400, deadline=None)
@given(trajectories())
def test_the_writer_of_these_tests_writes_what_rclpy_reads(drawn):
    names, points, stamp, frame_id = drawn
    want = _message(names, points, stamp, frame_id)
    # (byte for byte they differ: rmw leaves padding unset and may add bytes at the end)
    got = deserialize_message(trajectory_cdr(names, points, stamp, frame_id), JointTrajectory)
    assert (got.header, got.joint_names) == (want.header, want.joint_names)
    assert len(got.points) == len(want.points)
    for p, q in zip(got.points, want.points):
        assert p.time_from_start == q.time_from_start
        for field in ('positions', 'velocities', 'accelerations', 'effort'):
            assert np.array_equal(getattr(p, field), getattr(q, field), equal_nan=True)


@settings(max_examples=600, deadline=None)
@given(trajectories())
def test_the_cdr_decoder_reads_what_the_message_decoder_reads(drawn):
    names, points, stamp, frame_id = drawn
    msg = _message(names, points, stamp, frame_id)
    want = _decoded(itf.decode_trajectory, msg, 'elbow')
    got = _decoded(itf.decode_trajectory_cdr, serialize_message(msg), 'elbow')
    assert _same(got, want), (got, want)
    big = _decoded(itf.decode_trajectory_cdr,
                   trajectory_cdr(names, points, stamp, frame_id, big_endian=True), 'elbow')
    assert _same(big, want), (big, want)


@settings(max_examples=400, deadline=None, suppress_health_check=list(HealthCheck))
@given(trajectories(), st.data())
def test_cut_or_scrambled_bytes_are_refused_in_one_line_never_raised(drawn, data):
    names, points, stamp, frame_id = drawn
    raw = bytearray(trajectory_cdr(names, points, (0, 0), frame_id))
    how = data.draw(st.sampled_from(['cut', 'flip', 'noise']))
    if how == 'cut':
        raw = raw[:data.draw(st.integers(0, len(raw)))]
    elif how == 'flip':
        for _ in range(data.draw(st.integers(1, 4))):
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    else:
        raw = bytearray(data.draw(st.binary(max_size=200)))
    try:
        itf.decode_trajectory_cdr(bytes(raw), 'elbow')
    except itf.BadMessage as exc:
        assert '\n' not in str(exc) and len(str(exc)) < 300


def test_a_trajectory_too_long_is_refused_by_its_length_and_count_before_it_is_read():
    with pytest.raises(itf.BadMessage, match='bytes serialised, at most 4194304'):
        itf.decode_trajectory_cdr(long_trajectory_cdr(1_000_000), 'elbow')
    # a count of 4e9 points in a few bytes: refused by the count, nothing more read
    head = trajectory_cdr(['elbow'], [])
    claim = head[:-4] + struct.pack('<I', 2 ** 32 - 1)
    with pytest.raises(itf.BadMessage, match='4294967295 points, at most 10000'):
        itf.decode_trajectory_cdr(claim, 'elbow')
    claim = head[:-4] + struct.pack('<I', 5000)
    with pytest.raises(itf.BadMessage, match='says 5000 points but has 0 bytes left'):
        itf.decode_trajectory_cdr(claim, 'elbow')
    # the longest accepted: every point read, in the columns the strided views give
    got = itf.decode_trajectory_cdr(long_trajectory_cdr(itf.MAX_TRAJECTORY_POINTS, 0.2),
                                    'elbow')
    assert len(got.theta) == itf.MAX_TRAJECTORY_POINTS and set(got.theta) == {0.2}
    assert got.times_s[0] == pytest.approx(0.001) and got.times_s[-1] == pytest.approx(10.0)


# --------------------------------------------------------------------------- the speed limit
def test_a_step_to_theta_max_in_one_nanosecond_is_refused_in_one_line():
    f = TrajectoryFollower(-1.2, 1.2, theta_dot_max=10.0)
    for times, theta, rates in (([1e-9], [1.2], None),              # from the state at 0 rad
                                ([0.5, 0.5 + 1e-9], [0.0, 1.2], None),   # between two points
                                ([1.0], [0.5], [1e300])):           # a velocity beyond it
        with pytest.raises(TrajectoryError) as err:
            f.submit(0.0, None, times, theta, rates, 0.0, 0.0)
        assert 'speed limit 10.0 rad/s' in str(err.value) and '\n' not in str(err.value)
    assert f.n_refused == 3 and f.path is None
    f.submit(0.0, None, [1.0], [0.5], None, 0.0, 0.0)          # 0.75 rad/s at most: taken
    assert f.path is not None


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.floats(1e-6, 2.0), st.floats(-1.2, 1.2)), min_size=1,
                max_size=6),
       st.one_of(st.none(), st.lists(st.floats(-30.0, 30.0), min_size=6, max_size=6)),
       st.floats(0.5, 20.0), st.floats(-1.0, 1.0), st.floats(-5.0, 5.0))
def test_an_accepted_trajectory_never_asks_for_more_than_the_speed_limit(
        steps, rates, limit, theta_0, rate_0):
    times = list(np.cumsum([dt for dt, _ in steps]))
    theta = [q for _, q in steps]
    rates = None if rates is None else rates[:len(theta)]
    f = TrajectoryFollower(-1.2, 1.2, theta_dot_max=limit)
    rate_0 = max(-limit, min(limit, rate_0))          # the state it starts from is in limits
    try:
        f.submit(0.0, None, times, theta, rates, theta_0, rate_0)
    except TrajectoryError as exc:
        assert '\n' not in str(exc)
        return
    for t in np.linspace(0.0, times[-1] + 0.1, 2001):
        _, rate = f.sample(float(t), theta_0, rate_0)
        assert abs(rate) <= limit * (1 + 1e-6), (t, rate)


# --------------------------------------------------------------------------- the node
class _Planner(Node):
    def __init__(self, context):
        super().__init__('bounds_planner', context=context)
        self.traj = self.create_publisher(JointTrajectory, itf.TOPIC_TRAJECTORY, CONTROL_QOS)
        self.cmd = self.create_publisher(JointState, itf.TOPIC_JOINT_COMMAND, CONTROL_QOS)
        self.refs = []
        self.create_subscription(JointReference, itf.TOPIC_REFERENCE, self.refs.append,
                                 control_qos(10000))


def _reference(ros):
    ref = Reference(context=ros, parameter_overrides=[
        Parameter('rate_hz', value=200.0), Parameter('kind', value='hold')])
    planner = _Planner(ros)
    ex = make_executor(ros)
    for n in (ref, planner):
        ex.add_node(n)
    assert spin_until(ex, lambda: ref.count_publishers(itf.TOPIC_TRAJECTORY) >= 1 and
                      ref.count_publishers(itf.TOPIC_JOINT_COMMAND) >= 1 and
                      len(planner.refs) >= 5)
    return ref, planner, ex


def _close(ex, *nodes):
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()


def _fastest(refs):
    return max(abs(m.velocity) for m in refs)


def test_the_reference_refuses_a_set_point_faster_than_the_joint(ros):
    ref, planner, ex = _reference(ros)
    try:
        planner.cmd.publish(JointState(name=['elbow'], position=[0.1], velocity=[1e300]))
        refused = spin_until(ex, lambda: ref.n_refused_commands == 1, 5.0)
        spin_for(ex, 0.2)
        print(f'joint_command at 1e300 rad/s: refused {refused} ({ref.last_refusal}); the '
              f'fastest reference published {_fastest(planner.refs):.3g} rad/s')
        assert refused and 'speed limit 10.0 rad/s' in ref.last_refusal
        # a set point of 200 KB: refused by its length, unread
        planner.cmd.publish(JointState(name=['elbow'] * 20000, position=[0.1] * 20000))
        assert spin_until(ex, lambda: ref.n_refused_commands == 2, 5.0)
        assert 'at most 65536 (refused unread)' in ref.last_refusal
        planner.cmd.publish(JointState(name=['elbow'], position=[0.1], velocity=[2.0]))
        assert spin_until(ex, lambda: ref.n_commands == 1)           # within it: taken
        assert spin_until(ex, lambda: planner.refs[-1].velocity == 2.0)
        assert _fastest(planner.refs) == 2.0
    finally:
        _close(ex, ref, planner)


def test_the_reference_refuses_a_step_to_theta_max_in_one_nanosecond(ros):
    ref, planner, ex = _reference(ros)
    try:
        planner.traj.publish(_message(['elbow'], [([1.2], [], [], [], (0, 1))]))
        assert spin_until(ex, lambda: ref.n_refused + ref.n_trajectories == 1)
        spin_for(ex, 0.2)
        print(f'a step to 1.2 rad in 1 ns: refused {ref.n_refused} ({ref.last_refusal}); the '
              f'fastest reference published {_fastest(planner.refs):.3g} rad/s')
        assert ref.n_refused == 1 and ref.n_trajectories == 0
        assert 'faster than the speed limit 10.0 rad/s' in ref.last_refusal
        assert _fastest(planner.refs) == 0.0
        planner.traj.publish(_message(['elbow'], [([1.2], [], [], [], (1, 0))]))
        assert spin_until(ex, lambda: ref.n_trajectories == 1)      # in 1 s: taken
        assert spin_until(ex, lambda: planner.refs[-1].position == pytest.approx(1.2))
        assert 0.0 < _fastest(planner.refs) <= 10.0
    finally:
        _close(ex, ref, planner)


def test_the_speed_limit_is_one_parameter_with_the_supervisors_name_and_default(ros):
    ref = Reference(context=ros)
    sup = SafetySupervisor(context=ros, parameter_overrides=[
        Parameter('autostart', value=False), Parameter('limits_peer', value='')])
    try:
        for name in ('max_speed_rad_per_s', 'max_speed_m_per_s'):
            assert ref.get_parameter(name).value == sup.get_parameter(name).value, name
    finally:
        ref.destroy_node()
        sup.destroy_node()


# --------------------------------------------------------------------------- the whole graph
N_POINTS = 1_000_000
STALL_BOUND_SAMPLES = 1000
"""
Longest gap allowed in the muscle_command stamps around the trajectory, in joint samples (1 ms
each).  Generous for a loaded 2-core machine: what is left is the middleware's copy of the 48 MB
before the length check (the GIL held), 138-215 samples at load 14-32 and 253-379 under two
busy loops at load 26; f1df29d left 28 000-35 000.
"""


class _Probe(Node):
    """Record muscle_command stamps; publish a serialised trajectory."""

    def __init__(self, context):
        super().__init__('bounds_probe', context=context)
        self.stamps = []
        self.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND,
                                 lambda m: self.stamps.append(itf.stamp_of(m)),
                                 control_qos(100000))
        self.traj = self.create_publisher(JointTrajectory, itf.TOPIC_TRAJECTORY, CONTROL_QOS)


def _largest_gap_ns(stamps, start_ns, end_ns):
    inside = sorted({s for s in stamps if start_ns <= s <= end_ns})
    edges = [start_ns, *inside, end_ns]
    return int(np.max(np.diff(edges)))


@pytest.mark.parametrize('layout', ['composed', 'fused'])
def test_a_million_point_trajectory_does_not_stall_the_control_path(ros, fresh_domain, layout):
    data = long_trajectory_cdr(N_POINTS)
    env = dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain), PYTHONUNBUFFERED='1')
    proc = subprocess.Popen(
        [sys.executable, '-m', 'hasel_ssm_ros.bringup',
         os.path.join(ROOT, 'config', 'sim_graph.yaml'), '--layout', layout], env=env,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, '')),
                              daemon=True)
    reader.start()
    probe = _Probe(ros)
    ex = make_executor(ros)
    ex.add_node(probe)
    refused = re.compile(r'\[(\d+)\.(\d+)\] \[reference\]: trajectory refused')
    try:
        assert spin_until(ex, lambda: len(probe.stamps) >= 2000 and
                          probe.traj.get_subscription_count() >= 1, 120.0), \
            f'the graph did not run: {"".join(lines)[-2000:]}'
        t_sent = time.time_ns()
        probe.traj.publish(data)
        assert spin_until(ex, lambda: any(refused.search(x) for x in lines), 300.0), \
            f'the trajectory was never refused: {"".join(lines)[-2000:]}'
        when = next(refused.search(x) for x in lines if refused.search(x))
        t_refused = int(when.group(1)) * 10 ** 9 + int(when.group(2))
        t_end = max(t_refused, time.time_ns()) + 1_000_000_000     # and 1 s after it
        spin_until(ex, lambda: probe.stamps and probe.stamps[-1] >= t_end, 60.0)
        spin_for(ex, 0.2)
    finally:
        ex.remove_node(probe)
        probe.destroy_node()
        proc.send_signal(2)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    gap = _largest_gap_ns(probe.stamps, t_sent - 500_000_000, t_end) / 1e6
    before = _largest_gap_ns(probe.stamps, t_sent - 2_500_000_000, t_sent - 500_000_000) / 1e6
    line = next(x for x in lines if refused.search(x)).strip()
    print(f'{layout}: {N_POINTS} points ({len(data)} bytes): the largest gap in the '
          f'muscle_command stamps {gap:.0f} samples of 1 ms, from 0.5 s before the publish '
          f'to 1 s after the refusal ({(t_refused - t_sent) / 1e9:.2f} s after the publish; '
          f'{before:.0f} in the 2 s before that; '
          f'{line[line.index("trajectory refused"):][:100]})')
    assert gap <= STALL_BOUND_SAMPLES, f'the control path stalled for {gap:.0f} samples'
