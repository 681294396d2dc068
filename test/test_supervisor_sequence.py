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
The supervisor enforces what it promises (issue 24, findings 4 and 5), over rclpy.

* the clutch sequence, whatever the requests ask: no voltage on a clutch engaged (in the
  published commands) for less than ``tau_eng``, no engagement sooner than
  ``tau_eng + tau_cool`` after the other side's; checked on the stamps of what it publishes
  while a second controller answers every sample with the other side;
* a second publisher on ``muscle_request`` trips it, naming it;
* ``~/reset`` is refused, naming it, while a tripping condition persists: a second publisher
  (on ``muscle_command`` or ``muscle_request``), a plant fault still reported, a request that
  still asks for voltage (the reset gap: a request made before the trip).

On f1df29d the second controller made hundreds of side switches a second, engaged and
energised a clutch in one command, and never tripped it; each reset below succeeded.
"""

import math
import time

from hasel_ssm_interfaces.msg import MuscleCommand, PlantFault
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.nodes.common import (CONTROL_QOS, control_qos, joint_state, make_executor,
                                        muscle_command)
from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

TAU_ENG_S = 0.03            # the shared defaults (limits.TAU_ENG_S, TAU_COOL_S)
TAU_COOL_S = 0.1
TOL_S = 1e-6
NAMES = list(itf.side_names('elbow'))


def _ns(stamp) -> int:
    return itf.stamp_to_ns(stamp.sec, stamp.nanosec)


def _time(ns: int):
    msg = JointState().header.stamp
    msg.sec, msg.nanosec = divmod(int(ns), 1_000_000_000)
    return msg


class _Bench(Node):
    """The plant and one controller (right side); records what the supervisor publishes."""

    def __init__(self, context):
        super().__init__('bench', context=context)
        self.js = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, CONTROL_QOS)
        self.req = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST, CONTROL_QOS)
        self.fault = self.create_publisher(PlantFault, itf.TOPIC_PLANT_FAULT, CONTROL_QOS)
        self.cmds = []
        self.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, self.cmds.append,
                                 control_qos(1000))
        self.stamp_ns = 0

    def sample(self, volts=3000.0, side=0):
        self.stamp_ns = self.get_clock().now().nanoseconds
        stamp = _time(self.stamp_ns)
        self.js.publish(joint_state(stamp, ['elbow'], [0.1]))
        cmd = (volts, 0.0, 1, 0) if side == 0 else (0.0, volts, 0, 1)
        self.req.publish(muscle_command(stamp, NAMES, cmd, (1.0, 1.0)))

    def plant_fault(self, *faults):
        msg = PlantFault(**itf.encode_plant_fault(faults))
        msg.header.stamp = self.get_clock().now().to_msg()
        self.fault.publish(msg)


class _Rogue(Node):
    """A second controller: answers each sample, stamped 1.5 ms later, on either side."""

    def __init__(self, context, topic=itf.TOPIC_MUSCLE_REQUEST):
        super().__init__('rogue_controller', context=context)
        self.pub = self.create_publisher(MuscleCommand, topic, CONTROL_QOS)

    def answer(self, stamp_ns, volts=3000.0, side=1):
        cmd = (volts, 0.0, 1, 0) if side == 0 else (0.0, volts, 0, 1)
        self.pub.publish(muscle_command(_time(stamp_ns + 1_500_000), NAMES, cmd, (1.0, 1.0)))


@pytest.fixture()
def rig(ros):
    """Return ``make(**params) -> (executor, supervisor, bench)``; 0.5 s watchdogs."""
    made = []

    def make(**params):
        params = {'joint_state_timeout_s': 0.5, 'command_timeout_s': 0.5,
                  'max_stamp_lead_s': 0.05, **params}
        sup = SafetySupervisor(context=ros, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()])
        bench = _Bench(ros)
        ex = make_executor(ros)
        for n in (sup, bench):
            ex.add_node(n)
            made.append((ex, n))
        return ex, sup, bench

    make.made = made
    yield make
    for ex, n in made:
        ex.remove_node(n)
        n.destroy_node()


def _spin(ex, n=5):
    for _ in range(n):
        ex.spin_once(timeout_sec=0.001)


def _run(ex, bench, samples=100):
    """Wait until the bench hears the supervisor, then feed it ``samples`` samples."""
    assert _until(ex, lambda: bench.count_subscribers(itf.TOPIC_MUSCLE_COMMAND) >= 1)
    for _ in range(samples):
        bench.sample()
        _spin(ex)


def _until(ex, cond, timeout_s=10.0, each=None):
    t_end = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < t_end:
        if each is not None:
            each()
        _spin(ex, 2)
    return cond()


def _sequence_violations(cmds):
    """
    Return ``(young, early, switches)`` of a published stream, on its stamps.

    ``young``: commands with voltage on a clutch engaged for less than tau_eng; ``early``:
    engagements sooner than tau_eng + tau_cool after the other side's; ``switches``: the
    engagements of a side whose last engaged predecessor was the other side.
    """
    engaged_s = [-math.inf, -math.inf]
    last_side = None
    prev = (False, False)
    young = early = switches = 0
    for m in cmds:
        t = _ns(m.header.stamp) * 1e-9
        on = (bool(m.clutch_engaged[0]), bool(m.clutch_engaged[1]))
        for i in (0, 1):
            if on[i] and not prev[i]:
                if t - engaged_s[1 - i] < TAU_ENG_S + TAU_COOL_S - TOL_S:
                    early += 1
                if last_side is not None and last_side != i:
                    switches += 1
                engaged_s[i], last_side = t, i
            if on[i] and m.voltage_v[i] > 0.0 and t - engaged_s[i] < TAU_ENG_S - TOL_S:
                young += 1
        prev = on
    return young, early, switches


def test_a_second_controller_cannot_make_the_clutches_chatter(rig, ros):
    # the graph check held off (10 s) to see what the supervisor's own sequence rule does
    # with two controllers, the real one on the right and a rogue on the left
    ex, sup, bench = rig(graph_check_period_s=10.0)
    rogue = _Rogue(ros)
    rig.made.append((ex, rogue))
    ex.add_node(rogue)
    assert _until(ex, lambda: bench.count_subscribers(itf.TOPIC_MUSCLE_COMMAND) >= 1
                  and sup.count_publishers(itf.TOPIC_MUSCLE_REQUEST) >= 2)
    t0 = time.monotonic()
    for k in range(800):                # the rogue asks the other side every other sample
        bench.sample()
        rogue.answer(bench.stamp_ns, side=(k // 2) % 2)
        _spin(ex)
    span_s = time.monotonic() - t0
    assert sup.sup.state == 'RUNNING', sup.sup.trip_reason
    _until(ex, lambda: any(_ns(m.header.stamp) >= bench.stamp_ns for m in bench.cmds[-20:]),
           timeout_s=5.0)
    cmds = [m for m in bench.cmds if _ns(m.header.stamp) > 0]
    assert len(cmds) > 100
    young, early, switches = _sequence_violations(cmds)
    print(f'{len(cmds)} commands over {span_s:.2f} s: {switches} side switches, {young} '
          f'energised before tau_eng, {early} engagements before tau_eng + tau_cool; '
          f'clamps {getattr(sup.sup, "enforced", None)}')
    assert young == 0 and early == 0
    stamps_s = (_ns(cmds[-1].header.stamp) - _ns(cmds[0].header.stamp)) * 1e-9
    assert switches <= stamps_s / (TAU_ENG_S + TAU_COOL_S) + 1
    # the requests did ask for switches and early voltage: the supervisor refused them
    assert sup.sup.enforced.get('switch before tau_eng + tau_cool', 0) > 0
    assert sup.sup.enforced.get('voltage before tau_eng', 0) > 0


def test_a_second_publisher_on_muscle_request_trips_it_and_blocks_the_reset(rig, ros):
    ex, sup, bench = rig()
    _run(ex, bench)
    assert sup.sup.state == 'RUNNING'
    rogue = _Rogue(ros)
    rig.made.append((ex, rogue))
    ex.add_node(rogue)
    assert _until(ex, lambda: sup.sup.state == 'TRIPPED', each=lambda: (
        bench.sample(), rogue.answer(bench.stamp_ns)))
    assert 'second publisher on muscle_request' in sup.sup.trip_reason
    assert 'rogue_controller' in sup.sup.trip_reason
    for _ in range(50):                 # the controllers see the safe state and ask 0 V
        bench.sample(volts=0.0)
        _spin(ex)
    ok, why = sup.reset()
    assert not ok and 'second publisher on muscle_request' in why, why
    rig.made.remove((ex, rogue))
    ex.remove_node(rogue)
    rogue.destroy_node()
    assert _until(ex, lambda: sup.count_publishers(itf.TOPIC_MUSCLE_REQUEST) == 1)
    assert _until(ex, lambda: sup.reset()[0], each=lambda: bench.sample(volts=0.0))


def test_a_reset_is_refused_while_a_second_muscle_command_publisher_is_there(rig, ros):
    # finding 4: on f1df29d the reset succeeded and 5-7 commands up to 140 V went out
    # before the next graph check tripped it again
    ex, sup, bench = rig()
    rogue = _Rogue(ros, topic=itf.TOPIC_MUSCLE_COMMAND)
    rig.made.append((ex, rogue))
    ex.add_node(rogue)
    assert _until(ex, lambda: sup.sup.state == 'TRIPPED', each=lambda: bench.sample(0.0))
    assert 'second publisher on muscle_command' in sup.sup.trip_reason
    assert _until(ex, lambda: 'second publisher' in sup.reset()[1],
                  each=lambda: bench.sample(volts=0.0))
    ok, why = sup.reset()
    assert not ok and 'second publisher on muscle_command' in why and 'rogue' in why
    t_ns = bench.stamp_ns               # the answers to the samples after the refusal: safe
    for _ in range(50):
        bench.sample(volts=0.0)
        _spin(ex)
    bad = [(m.voltage_v, m.clutch_engaged) for m in bench.cmds if _ns(m.header.stamp) > t_ns
           and (any(m.clutch_engaged) or any(m.voltage_v))]
    assert not bad, (bad[:5], sup.sup.state, sup.sup.trip_reason)


def test_a_reset_waits_until_the_plant_says_its_fault_is_gone(rig):
    # finding 4: ENCODER_FAULT still reported (every 100 ms, as the bridge does), yet the
    # reset succeeded on f1df29d and the device drove 1840-1900 V with the encoder frozen
    ex, sup, bench = rig()
    assert _until(ex, lambda: bench.count_subscribers(itf.TOPIC_MUSCLE_COMMAND) >= 1
                  and sup.count_publishers(itf.TOPIC_PLANT_FAULT) >= 1)
    for _ in range(50):
        bench.sample()
        _spin(ex)
    bench.plant_fault('ENCODER_FAULT')
    assert _until(ex, lambda: sup.sup.state == 'TRIPPED', each=lambda: bench.sample(0.0))
    assert 'ENCODER_FAULT' in sup.sup.trip_reason
    refused = []
    last = time.monotonic()
    t_end = last + 0.6                  # six repeats of the fault, 0 V requests in between
    while time.monotonic() < t_end:
        if time.monotonic() - last >= 0.1:
            bench.plant_fault('ENCODER_FAULT')
            last = time.monotonic()
        bench.sample(volts=0.0)
        _spin(ex)
        ok, why = sup.reset()
        if not (ok or 'no fresh' in why):
            refused.append(why)
        assert not ok, why
    assert refused and 'ENCODER_FAULT' in refused[-1] and 'still reported' in refused[-1]
    bench.plant_fault()                 # the plant's all clear
    assert _until(ex, lambda: sup.reset()[0], each=lambda: bench.sample(volts=0.0))


def test_the_reset_gap_is_closed(rig):
    # finding 5: a reset as soon as the trip is seen passed the request made before the trip,
    # slewed from 0 V (20 V) on a clutch engaged 0 ms before (tau_eng 30 ms required)
    ex, sup, bench = rig()
    _run(ex, bench)
    assert max(m.voltage_v[0] for m in bench.cmds) > 0.0
    bench.js.publish(joint_state(_time(bench.get_clock().now().nanoseconds), ['elbow'],
                                 [math.nan]))
    assert _until(ex, lambda: sup.sup.state == 'TRIPPED')
    assert _until(ex, lambda: not any(bench.cmds[-1].clutch_engaged))   # the safe state
    bench.sample()                      # the controller has not seen it yet: still 3000 V
    assert _until(ex, lambda: sup.sup._request_stamp_s * 1e9 >= bench.stamp_ns - 1000)
    ok, why = sup.reset()
    assert not ok and 'still ask for voltage' in why, why
    bench.sample(volts=0.0)             # now it has: IDLE, 0 V
    assert _until(ex, lambda: sup.sup._request_stamp_s * 1e9 >= bench.stamp_ns - 1000)
    ok, why = sup.reset()
    assert ok, why
    n = len(bench.cmds)
    for _ in range(300):                # the controller engages again and asks 3000 V at once
        bench.sample()
        _spin(ex)
    _until(ex, lambda: _ns(bench.cmds[-1].header.stamp) >= bench.stamp_ns, timeout_s=5.0)
    after = bench.cmds[n:]
    young, early, _ = _sequence_violations(bench.cmds)
    assert young == 0 and early == 0
    energised = [m for m in after if m.voltage_v[0] > 0.0]
    engaged = next(m for m in after if m.clutch_engaged[0])
    assert energised, 'the joint never ran again after the reset'
    waited_s = (_ns(energised[0].header.stamp) - _ns(engaged.header.stamp)) * 1e-9
    assert waited_s >= TAU_ENG_S - TOL_S and energised[0].voltage_v[0] <= 20.0


def test_a_callback_that_fails_half_way_trips_it_to_the_safe_state(rig):
    # the exception barrier keeps the node alive; for the supervisor that is not enough: a
    # callback that failed half-way may have left its state inconsistent, so it trips
    ex, sup, bench = rig()
    _run(ex, bench)
    assert sup.sup.state == 'RUNNING'

    def broken(*args, **kwargs):
        raise RuntimeError('injected')

    sup.sup.on_request = broken
    assert _until(ex, lambda: sup.sup.state == 'TRIPPED', each=bench.sample)
    assert 'internal error in' in sup.sup.trip_reason and 'injected' in sup.sup.trip_reason
    assert _until(ex, lambda: not any(bench.cmds[-1].clutch_engaged)
                  and not any(bench.cmds[-1].voltage_v))
