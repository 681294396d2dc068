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

"""The ``reference`` node follows a planner's ``trajectory_msgs/JointTrajectory`` (real rclpy)."""


from builtin_interfaces.msg import Duration
from conftest import spin_until
from hasel_ssm_interfaces.msg import JointReference
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.nodes.common import CONTROL_QOS, make_executor
from hasel_ssm_ros.nodes.reference import Reference
import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

RATE_HZ = 200.0


class Planner(Node):
    """Send trajectories; record the reference."""

    def __init__(self, context):
        super().__init__('planner', context=context)
        self.pub = self.create_publisher(JointTrajectory, itf.TOPIC_TRAJECTORY, CONTROL_QOS)
        self.refs = []
        self.create_subscription(JointReference, itf.TOPIC_REFERENCE, self.refs.append,
                                 CONTROL_QOS)

    def send(self, names, points, stamp=None):
        msg = JointTrajectory()
        if stamp is not None:
            msg.header.stamp = stamp
        msg.joint_names = names
        for tfs, positions, velocities in points:
            p = JointTrajectoryPoint(positions=positions, velocities=velocities)
            p.time_from_start = Duration(sec=int(tfs), nanosec=int(round((tfs % 1) * 1e9)))
            msg.points.append(p)
        self.pub.publish(msg)


def _graph(ros, **params):
    ref = Reference(context=ros, parameter_overrides=[
        Parameter('rate_hz', value=RATE_HZ), Parameter('kind', value='hold'),
        Parameter('offset_rad', value=0.1)] + [Parameter(k, value=v) for k, v in params.items()])
    planner = Planner(ros)
    ex = make_executor(ros)
    ex.add_node(ref)
    ex.add_node(planner)
    assert spin_until(ex, lambda: ref.count_publishers(itf.TOPIC_TRAJECTORY) >= 1
                      and len(planner.refs) >= 5)
    return ref, planner, ex


def _close(ex, *nodes):
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()


def test_the_reference_follows_a_trajectory_of_its_joint_with_its_rate_and_holds_the_end(ros):
    ref, planner, ex = _graph(ros)
    try:
        assert all(m.position == pytest.approx(0.1) for m in planner.refs)   # hold: offset
        # the wrist's column is ignored; velocities given: cubic Hermite through them
        planner.send(['wrist', 'elbow'], [(0.3, [9.0, 0.4], [0.0, 1.0]),
                                          (0.6, [9.0, -0.2], [0.0, 0.0])])
        assert spin_until(ex, lambda: ref.n_trajectories == 1)
        path = ref.follower.path
        mark = len(planner.refs)
        assert spin_until(ex, lambda: itf.stamp_of(planner.refs[-1]) * 1e-9
                          > ref._t0.nanoseconds * 1e-9 + path.end_s + 0.2)
        got = planner.refs[mark:]
        t = np.array([(itf.stamp_of(m) - ref._t0.nanoseconds) * 1e-9 for m in got])
        theta = np.array([m.position for m in got])
        rate = np.array([m.velocity for m in got])
        want = np.array([path.sample(x) for x in t])
        np.testing.assert_allclose(theta, want[:, 0], atol=1e-12)       # the interpolant
        np.testing.assert_allclose(rate, want[:, 1], atol=1e-12)        # with its rate
        start = path.t_s[0]
        assert path.sample(start + 0.3) == pytest.approx((0.4, 1.0))     # through the points
        assert theta.max() > 0.35 and np.max(np.abs(rate)) > 0.5         # it moved
        held = t > path.end_s
        assert held.sum() >= 5 and np.all(theta[held] == pytest.approx(-0.2))
        assert np.all(rate[held] == 0.0)
        # the rate is the derivative of the published angle (within a sample's curvature)
        moving = t < path.end_s
        slope = np.diff(theta[moving]) / np.diff(t[moving])
        mid = 0.5 * (rate[moving][1:] + rate[moving][:-1])
        assert np.max(np.abs(slope - mid)) < 0.1
    finally:
        _close(ex, ref, planner)


def test_bad_trajectories_are_refused_with_the_reason_and_the_running_motion_goes_on(ros):
    ref, planner, ex = _graph(ros)
    try:
        planner.send(['elbow'], [(1.0, [0.5], [])])
        assert spin_until(ex, lambda: ref.n_trajectories == 1)
        path = ref.follower.path
        bad = [
            (['wrist'], [(0.5, [0.1], [])], "do not include 'elbow'"),
            (['elbow'], [(0.5, [float('nan')], [])], 'non-finite position'),
            (['elbow'], [(0.5, [0.1], []), (0.5, [0.2], [])], 'strictly increasing'),
            (['elbow', 'wrist'], [(0.5, [0.1], [])], '1 positions for 2 joint_names'),
            (['elbow'], [(0.5, [1.5], [])], 'beyond the joint bounds'),
        ]
        for k, (names, points, why) in enumerate(bad, start=1):
            planner.send(names, points)
            assert spin_until(ex, lambda: ref.n_refused == k), why
            assert why in ref.last_refusal, ref.last_refusal
            assert ref.follower.path is path                 # the running one goes on
        mark = len(planner.refs)
        assert spin_until(ex, lambda: len(planner.refs) > mark + 10)
        for m in planner.refs[mark:]:
            t = (itf.stamp_of(m) - ref._t0.nanoseconds) * 1e-9
            assert m.position == pytest.approx(path.sample(t)[0], abs=1e-12)
        # a new good one replaces it at once (stamp 0), from the state it was in
        planner.send(['elbow'], [(0.2, [-0.3], [])])
        assert spin_until(ex, lambda: ref.n_trajectories == 2)
        new = ref.follower.path
        assert new is not path and new.sample(new.t_s[0]) == pytest.approx(
            path.sample(new.t_s[0]))
        assert ref.n_refused == len(bad)
    finally:
        _close(ex, ref, planner)


def test_a_stamped_trajectory_waits_for_its_start_on_the_node_clock(ros):
    ref, planner, ex = _graph(ros, theta_max_rad=0.5)
    try:
        planner.send(['elbow'], [(0.2, [0.6], [])])              # beyond the bound set here
        assert spin_until(ex, lambda: ref.n_refused == 1)
        start = ref.get_clock().now().nanoseconds + 500_000_000
        stamp = rclpy.time.Time(nanoseconds=start).to_msg()
        planner.send(['elbow'], [(0.2, [0.45], [])], stamp=stamp)
        assert spin_until(ex, lambda: ref.n_trajectories == 1)
        assert ref.follower.pending is not None and ref.follower.path is None
        assert spin_until(ex, lambda: ref.follower.path is not None)
        mark = len(planner.refs)
        assert spin_until(ex, lambda: planner.refs[-1].position == pytest.approx(0.45))
        first = [m for m in planner.refs[:mark] if m.position != pytest.approx(0.1)]
        assert all(itf.stamp_of(m) >= start for m in first)     # nothing moved before it
    finally:
        _close(ex, ref, planner)


def test_a_stacks_joint_command_set_point_is_held_refused_when_bad_and_yields_to_a_trajectory(
        ros):
    ref, planner, ex = _graph(ros)
    commands = planner.create_publisher(JointState, itf.TOPIC_JOINT_COMMAND, CONTROL_QOS)

    def command(names, position, velocity=()):
        commands.publish(JointState(name=names, position=position, velocity=list(velocity)))

    def newest(position, rate):
        return lambda: (planner.refs[-1].position, planner.refs[-1].velocity) == (position,
                                                                                  rate)
    try:
        assert spin_until(ex, lambda: ref.count_publishers(itf.TOPIC_JOINT_COMMAND) >= 1)
        command(['elbow'], [0.25])                  # a set point: held, rate 0
        assert spin_until(ex, newest(0.25, 0.0))
        mark = len(planner.refs)
        assert spin_until(ex, lambda: len(planner.refs) > mark + 20)
        assert all(m.position == 0.25 for m in planner.refs[mark:])
        command(['elbow'], [0.3], [0.5])            # with its velocity: the rate
        assert spin_until(ex, newest(0.3, 0.5))
        bad = [(['wrist'], [0.1], ()), (['elbow', 'wrist'], [0.1, 0.2], ()),
               (['elbow'], [float('nan')], ()), (['elbow'], [0.1], [float('inf')]),
               (['elbow'], [0.1], [1.0, 2.0]), (['elbow'], [], ()), (['elbow'], [9.0], ())]
        for names, position, velocity in bad:
            n = ref.n_refused_commands
            command(names, position, velocity)
            assert spin_until(ex, lambda: ref.n_refused_commands == n + 1), (names, position)
        assert 'outside' in ref.last_refusal          # the last one: beyond the bounds
        mark = len(planner.refs)
        assert spin_until(ex, lambda: len(planner.refs) > mark + 20)
        assert all((m.position, m.velocity) == (0.3, 0.5) for m in planner.refs[mark:])
        # a trajectory takes over from the held set point, without a jump
        planner.send(['elbow'], [(0.2, [0.4], [0.0])])
        assert spin_until(ex, lambda: ref.n_trajectories == 1)
        assert spin_until(ex, lambda: planner.refs[-1].position == pytest.approx(0.4))
        steps = np.diff([m.position for m in planner.refs[mark:]])
        assert np.max(np.abs(steps)) < 0.05
        # and the next command takes over from the trajectory
        command(['elbow'], [-0.2])
        assert spin_until(ex, newest(-0.2, 0.0)) and ref.n_commands == 3
    finally:
        _close(ex, ref, planner)
