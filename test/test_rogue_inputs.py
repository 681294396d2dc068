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
Rogue and careless publishers against the nodes, in one process over the real rclpy.

Issue 9: a second publisher on ``muscle_command`` drove the plant (finding 6), and
``feedforward`` answered joint states of another joint (finding 5).  Here the plant's own
interlocks, its second-publisher check and every node's one decoder per topic are tried.
"""


from conftest import spin_until
from hasel_ssm_interfaces.msg import (Excitation as ExcitationMsg, FeedbackState,
                                      FeedforwardState, JointReference, MuscleCommand,
                                      PlantFault)
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.nodes.clutch_scheduler import ClutchSchedulerNode
from hasel_ssm_ros.nodes.common import (CONTROL_QOS, excitation, feedback_state,
                                        feedforward_state, joint_reference, joint_state,
                                        make_executor, message_class, muscle_command)
from hasel_ssm_ros.nodes.excitation import Excitation
from hasel_ssm_ros.nodes.feedforward import Feedforward
from hasel_ssm_ros.nodes.joint_sim import JointSim
from hasel_ssm_ros.nodes.pi_feedback import PiFeedback
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

NAMES = list(itf.side_names(itf.DEFAULT_JOINT_NAME))
SAFE = (0.0, 0.0, 0, 0)


class Commander(Node):
    """Publish on muscle_command; record the plant's faults."""

    def __init__(self, context, name='commander'):
        super().__init__(name, context=context)
        self.pub = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, CONTROL_QOS)
        self.faults = []
        self.create_subscription(PlantFault, itf.TOPIC_PLANT_FAULT,
                                 lambda m: self.faults.append(','.join(m.faults)), CONTROL_QOS)

    def command(self, v_r, v_l, c_r, c_l):
        self.pub.publish(muscle_command(self.get_clock().now().to_msg(), NAMES,
                                        (v_r, v_l, c_r, c_l), (1.0, 0.0)))


def _rig(ros, *nodes):
    ex = make_executor(ros)
    for n in nodes:
        ex.add_node(n)
    return ex


def _teardown(ex, *nodes):
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()


@pytest.mark.parametrize('command, fault', [
    ((4000.0, 4000.0, 1, 1), 'BOTH_CLUTCHES'),
    ((9000.0, 0.0, 1, 0), 'OVER_VOLTAGE'),
    ((0.0, 3000.0, 1, 0), 'VOLTAGE_ON_RELEASED_SIDE'),
])
def test_the_plant_refuses_what_no_supervisor_sends_and_reports_it(ros, command, fault):
    # issue 9 finding 6 (a): the joint_sim took 8 kV on both sides with both clutches
    sim = JointSim(context=ros)
    cmd = Commander(ros)
    ex = _rig(ros, sim, cmd)
    on = (3000.0, 0.0, 1, 0)
    assert spin_until(ex, lambda: sim._command == on, each=lambda: cmd.command(*on))
    assert spin_until(ex, lambda: cmd.faults, each=lambda: cmd.command(*command))
    assert sim._command == SAFE and sim.n_interlock > 0
    assert cmd.faults[0].startswith(fault), cmd.faults
    n_faults = len(cmd.faults)
    spin_until(ex, lambda: False, timeout_s=0.3, each=lambda: cmd.command(*command))
    assert sim._command == SAFE                              # it holds while they come
    assert 1 < len(cmd.faults) - n_faults + 1 <= 5           # reported every 100 ms
    assert spin_until(ex, lambda: sim._command == on, each=lambda: cmd.command(*on))
    _teardown(ex, sim, cmd)


def test_the_plant_refuses_every_command_while_a_second_publisher_is_on_the_topic(ros):
    # issue 9 finding 6 (b): a rogue publisher beside the supervisor, with plausible commands
    sim = JointSim(context=ros)
    good = Commander(ros, 'safety_supervisor')
    ex = _rig(ros, sim, good)
    on = (3000.0, 0.0, 1, 0)
    assert spin_until(ex, lambda: sim._command == on, each=lambda: good.command(*on))
    rogue = Commander(ros, 'rogue')
    ex.add_node(rogue)
    assert spin_until(ex, lambda: good.faults, each=lambda: good.command(*on))
    assert sim._command == SAFE
    assert good.faults[0].startswith('SECOND_PUBLISHER: 2 publishers on muscle_command')
    spin_until(ex, lambda: False, timeout_s=0.2, each=lambda: rogue.command(2000.0, 0, 1, 0))
    assert sim._command == SAFE                              # the rogue's commands too
    ex.remove_node(rogue)
    rogue.destroy_node()                                     # the rogue leaves
    assert spin_until(ex, lambda: sim._command == on, each=lambda: good.command(*on))
    _teardown(ex, sim, good)


class Player(Node):
    """Publish joint states and references; record what comes back."""

    def __init__(self, context):
        super().__init__('player', context=context)
        self.js = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
        self.ref = self.create_publisher(JointReference, itf.TOPIC_REFERENCE, CONTROL_QOS)
        self.ff = self.create_publisher(FeedforwardState, itf.TOPIC_FEEDFORWARD, CONTROL_QOS)
        self.out = {t: [] for t in (itf.TOPIC_FEEDFORWARD, itf.TOPIC_EXCITATION,
                                    itf.TOPIC_FEEDBACK)}
        for topic in self.out:
            self.create_subscription(message_class(topic), topic,
                                     lambda m, t=topic: self.out[t].append(m), CONTROL_QOS)

    def stamp(self):
        return self.get_clock().now().to_msg()


BAD_JOINT_STATES = [
    (['knee'], [0.1]),                      # another joint
    (['elbow', 'knee'], [0.1, 0.2]),        # two joints
    (['elbow'], []),                        # no position
    (['elbow'], [float('nan')]),            # a non-finite angle
]


def test_every_node_ignores_and_counts_joint_states_that_are_not_its_joints(ros):
    # issue 9 finding 5: feedforward answered joint states of another joint
    ff = Feedforward(context=ros)
    exc = Excitation(context=ros)
    pi = PiFeedback(context=ros, parameter_overrides=[Parameter('mode', value='ff+fb')])
    player = Player(ros)
    nodes = (ff, exc, pi, player)
    ex = _rig(ros, *nodes)
    spin_until(ex, lambda: ff.count_subscribers(itf.TOPIC_JOINT_STATES) >= 3, 2.0)
    player.ref.publish(joint_reference(player.stamp(), 'elbow', 'rad', 0.1))
    spin_until(ex, lambda: ff._reference is not None)
    for names, position in BAD_JOINT_STATES:
        player.js.publish(joint_state(player.stamp(), names, position))
    player.ff.publish(feedforward_state(player.stamp(), 'knee', 'rad', 0.1, 0.0, 100.0, ''))
    bad = len(BAD_JOINT_STATES)
    assert spin_until(ex, lambda: ff.reject.total == bad and exc.reject.total == bad
                      and pi.reject.total == bad + 1)
    spin_until(ex, lambda: False, timeout_s=0.2)
    answered = [m for m in player.out[itf.TOPIC_FEEDFORWARD] if m.joint_name != 'knee']
    assert answered == []                                    # nothing answered them
    assert player.out[itf.TOPIC_EXCITATION] == []
    assert pi._theta is None                                 # the filter never saw them
    player.js.publish(joint_state(player.stamp(), ['elbow'], [0.1]))   # a good one is answered
    assert spin_until(ex, lambda: player.out[itf.TOPIC_FEEDFORWARD]
                      and player.out[itf.TOPIC_EXCITATION])
    _teardown(ex, *nodes)


BAD_REFERENCES = [('knee', 'rad', 0.1, 0.0),             # another joint
                  ('elbow', 'm', 0.1, 0.0),              # another output_unit
                  ('elbow', 'rad', float('nan'), 0.0),   # a non-finite theta_d
                  ('elbow', 'rad', 0.1, float('inf'))]   # a non-finite rate
BAD_FEEDBACK = [('knee', 'rad', 0.1, 0.0, 10.0), ('elbow', 'm', 0.1, 0.0, 10.0),
                ('elbow', 'rad', 0.1, float('inf'), 10.0),
                ('elbow', 'rad', 0.1, 0.0, float('nan'))]
BAD_EXCITATIONS = [('knee', 1000.0), ('elbow', float('-inf'))]


def test_typed_reference_feedback_and_excitation_that_do_not_fit_are_ignored_and_counted(ros):
    ff = Feedforward(context=ros)
    pi = PiFeedback(context=ros, parameter_overrides=[Parameter('mode', value='fb')])
    cs_fb = ClutchSchedulerNode(context=ros, parameter_overrides=[Parameter('mode', value='fb')])
    cs_ol = ClutchSchedulerNode(context=ros, cli_args=['--ros-args', '-r', '__node:=cs_ol'],
                                parameter_overrides=[Parameter('mode', value='open_loop')])
    player = Node('typed_player', context=ros)
    pubs = {t: player.create_publisher(cls, t, CONTROL_QOS) for t, cls in (
        (itf.TOPIC_REFERENCE, JointReference), (itf.TOPIC_FEEDBACK, FeedbackState),
        (itf.TOPIC_EXCITATION, ExcitationMsg))}
    requests = []
    player.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST, requests.append,
                               CONTROL_QOS)
    nodes = (ff, pi, cs_fb, cs_ol, player)
    ex = _rig(ros, *nodes)
    assert spin_until(ex, lambda: pubs[itf.TOPIC_REFERENCE].get_subscription_count() >= 3
                      and pubs[itf.TOPIC_FEEDBACK].get_subscription_count() >= 1
                      and pubs[itf.TOPIC_EXCITATION].get_subscription_count() >= 1
                      and player.count_publishers(itf.TOPIC_MUSCLE_REQUEST) >= 2, 3.0)

    def stamp():
        return player.get_clock().now().to_msg()

    pubs[itf.TOPIC_REFERENCE].publish(joint_reference(stamp(), 'elbow', 'rad', 0.2, 0.5))
    assert spin_until(ex, lambda: ff._reference == (0.2, 0.5) and pi._theta_d == 0.2
                      and cs_fb._theta_d == 0.2)
    for fields in BAD_REFERENCES:
        pubs[itf.TOPIC_REFERENCE].publish(joint_reference(stamp(), *fields))
    for fields in BAD_FEEDBACK:
        pubs[itf.TOPIC_FEEDBACK].publish(feedback_state(stamp(), *fields))
    for fields in BAD_EXCITATIONS:
        pubs[itf.TOPIC_EXCITATION].publish(excitation(stamp(), *fields))
    n_ref, n_fb = len(BAD_REFERENCES), len(BAD_FEEDBACK)
    assert spin_until(ex, lambda: ff.reject.total == n_ref and pi.reject.total == n_ref
                      and cs_fb.reject.total == n_ref + n_fb
                      and cs_ol.reject.total == len(BAD_EXCITATIONS))
    spin_until(ex, lambda: False, timeout_s=0.2)
    # the last good reference stays; nothing answered the bad feedback or excitation
    assert ff._reference == (0.2, 0.5) and pi._theta_d == 0.2 and cs_fb._theta_d == 0.2
    assert requests == []
    reasons = ' '.join(str(r) for n in (ff, cs_fb, cs_ol) for r in n.reject.counts)
    for why in ("joint_name 'knee'", "output_unit 'm' is not 'rad'", 'non-finite position',
                'non-finite velocity', 'non-finite error', 'non-finite v_fb_v',
                'non-finite u_v'):
        assert why in reasons, (why, reasons)
    pubs[itf.TOPIC_FEEDBACK].publish(feedback_state(stamp(), 'elbow', 'rad', 0.1, 0.1, 10.0))
    pubs[itf.TOPIC_EXCITATION].publish(excitation(stamp(), 'elbow', 1000.0))
    assert spin_until(ex, lambda: len(requests) >= 2)        # good ones are answered
    _teardown(ex, *nodes)


def test_the_sros2_policy_lets_only_the_supervisor_publish_muscle_command():
    # README "Security": the policy the keystore's permissions are made from (SROS2 is not
    # tested here: the PyPI Fast DDS has no security libraries)
    import os
    import xml.etree.ElementTree as ET
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        'config', 'sros2')
    policy = ET.parse(os.path.join(root, 'hasel_joint.policy.xml')).getroot()
    ET.parse(os.path.join(root, 'node_common.xml'))                # well-formed too
    publishers, subscribers = set(), set()
    for context in policy.iter('context'):
        node = context.get('path').rsplit('/', 1)[-1]
        for topics in context.iter('topics'):
            names = {t.text for t in topics.iter('topic')}
            if itf.TOPIC_MUSCLE_COMMAND in names and topics.get('publish') == 'ALLOW':
                publishers.add(node)
            if itf.TOPIC_MUSCLE_COMMAND in names and topics.get('subscribe') == 'ALLOW':
                subscribers.add(node)
    assert publishers == {'safety_supervisor'}
    assert {'joint_sim', 'hardware_bridge', 'pi_feedback', 'clutch_scheduler'} <= subscribers


def test_a_flood_of_distinct_bad_messages_is_counted_in_a_bounded_table(ros):
    # every reason names the message's fields: a rogue must not grow the table without end
    ff = Feedforward(context=ros)
    player = Player(ros)
    ex = _rig(ros, ff, player)
    spin_until(ex, lambda: player.js.get_subscription_count() >= 1, 2.0)
    for k in range(300):
        player.js.publish(joint_state(player.stamp(), [f'joint_{k}'], [0.1]))
        ex.spin_once(timeout_sec=0.0)
    assert spin_until(ex, lambda: ff.reject.total == 300, 5.0), ff.reject.total
    assert len(ff.reject.counts) <= 33 and 'joint_states: other reasons' in ff.reject.counts
    _teardown(ex, ff, player)
