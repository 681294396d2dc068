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
The hardware bridge's own interlocks, and what the supervisor learns of them (issue 24).

* finding 2: a second publisher on ``muscle_command`` (6000 V): on f1df29d the bridge passed
  the rogue's commands after the supervisor had tripped; now it sends the device the safe
  state while the topic has more than one publisher and reports ``SECOND_PUBLISHER``;
* finding 3: a bridge deactivated and activated 10 ms apart: on f1df29d the device jumped
  0 V -> 3000 V in one period with the clutch engaging in the same one, and the supervisor
  stayed RUNNING; now the supervisor trips (``BRIDGE_INACTIVE`` / ``LINK_RESTARTED``), the
  bridge forwards nothing energised before a safe command, and after a reset the joint ramps
  from 0 V through ``tau_eng`` again.

What the bridge *sends* is recorded at its client (each COMMAND), what the device *drives* at
the device (each period); both are checked command by command and period by period.
"""

from contextlib import contextmanager
from dataclasses import replace
import inspect
import time
from types import SimpleNamespace

from hasel_ssm_interfaces.msg import MuscleCommand, PlantFault
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.device.fake_device import FakeDevice
from hasel_ssm_ros.nodes.common import barrier_of, CONTROL_QOS, make_executor, muscle_command
from hasel_ssm_ros.nodes.hardware_bridge import HardwareBridge
from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
from hasel_ssm_ros.plant.joint import JointParams
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

PERIOD_S = 0.005            # one process for all (see test_hardware_bridge.PERIOD_S)
DV_MAX_V = 20.0
NAMES = list(itf.side_names('elbow'))


def _device(key, periods, **kwargs):
    """Return a fake device at PERIOD_S that appends every period it drives to ``periods``."""
    default = JointParams()
    params = replace(default, T_s_s=PERIOD_S,
                     substeps=round(PERIOD_S / (default.T_s_s / default.substeps)))
    kwargs = {'seed': 3, 'period_s': PERIOD_S, 'params': params, 'watchdog_s': 0.5,
              'key': key, 'on_period': periods.append, **kwargs}
    accepted = inspect.signature(FakeDevice).parameters      # (f1df29d had no key, no hook)
    return FakeDevice(**{k: v for k, v in kwargs.items() if k in accepted})


def _bridge(context, dev, key_file):
    params = {'device_host': '127.0.0.1', 'device_port': dev.address[1],
              'device_key_file': key_file, 'autostart': False, 'hello_timeout_s': 2.0,
              'link_timeout_s': 1.0}
    return HardwareBridge(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in params.items()])


def _record_sent(bridge, sent):
    """Append every COMMAND the bridge's client sends to ``sent`` as (V_R, V_L, C_R, C_L)."""
    client = bridge.client
    send = client.send_command

    def recorded(V_right_V, V_left_V, clutch_right, clutch_left, *args, **kwargs):
        sent.append((float(V_right_V), float(V_left_V), int(clutch_right), int(clutch_left)))
        return send(V_right_V, V_left_V, clutch_right, clutch_left, *args, **kwargs)

    client.send_command = recorded


def _jumps(stream, start=0, rises=True):
    """
    Return the commands of ``stream[start:]`` that energise as they engage, or rise > dV_max.

    Without ``rises`` only the first: a bridge that held a young clutch's voltage then sends
    the commander's voltage, which the device's own slew limit brings up from 0 V (its
    periods are checked for that).
    """
    bad = []
    for prev, cmd in zip(stream[max(start - 1, 0):], stream[max(start, 1):]):
        for i in (0, 1):
            engaging = cmd[2 + i] and not prev[2 + i]
            rise = rises and cmd[i] - prev[i] > DV_MAX_V + 1e-3
            if rise or (cmd[i] > 0.0 and engaging):
                bad.append((prev, cmd))
    return bad


class _Commander(Node):
    """
    Answer each joint sample on muscle_command as one supervisor would.

    The safe state for the first samples, then the right clutch engaged at 0 V for 20 samples
    (100 ms, more than the device's tau_eng), then a 20 V ramp up to ``volts``; with
    ``rogue`` every answer is ``volts`` at once.
    """

    def __init__(self, context, name='commander', volts=1000.0, rogue=False):
        super().__init__(name, context=context)
        self.pub = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, CONTROL_QOS)
        self.volts, self.target, self.rogue = 0.0, volts, rogue
        self.samples = 0
        self.answering = True
        self.faults = []
        self.create_subscription(PlantFault, itf.TOPIC_PLANT_FAULT,
                                 lambda m: self.faults.append(list(m.faults)), CONTROL_QOS)
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES, self._answer, CONTROL_QOS)

    def _answer(self, msg):
        if not self.answering:
            return
        self.samples += 1
        if self.rogue:
            cmd = (self.target, 0.0, 1, 0)
        elif self.samples <= 3:
            cmd = (0.0, 0.0, 0, 0)
        elif self.samples <= 23:
            cmd = (0.0, 0.0, 1, 0)
        else:
            self.volts = min(self.target, self.volts + DV_MAX_V)
            cmd = (self.volts, 0.0, 1, 0)
        self.pub.publish(muscle_command(msg.header.stamp, NAMES, cmd))


def _spin(ex, n=3):
    for _ in range(n):
        ex.spin_once(timeout_sec=0.001)


@contextmanager
def _commanded_bridge(ros, device_key, ramp=True):
    """
    Yield ``(dev, bridge, cmd, ex, periods, sent)``: an active bridge, one commander.

    With ``ramp`` the commander has brought the device to its target voltage first.
    """
    key_file, key = device_key
    periods, sent = [], []
    with _device(key, periods) as dev:
        bridge = _bridge(ros, dev, key_file)
        cmd = _Commander(ros)
        ex = make_executor(ros)
        nodes = [bridge, cmd]
        for n in nodes:
            ex.add_node(n)
        try:
            bridge.trigger_configure()
            assert bridge.lifecycle_state == 'inactive', bridge.configure_error
            _record_sent(bridge, sent)
            bridge.trigger_activate()
            if ramp:
                t_end = time.monotonic() + 60.0    # until the device drives the ramp's top
                while dev.applied[0] < cmd.target and time.monotonic() < t_end:
                    _spin(ex)
                assert dev.applied[0] == cmd.target, (dev.applied, dev.status)
            yield dev, bridge, cmd, ex, periods, sent
        finally:
            for n in nodes:
                ex.remove_node(n)
                n.destroy_node()


def test_a_second_muscle_command_publisher_never_reaches_the_device(ros, device_key):
    with _commanded_bridge(ros, device_key) as (dev, bridge, cmd, ex, periods, sent):
        rogue = _Commander(ros, 'rogue_commander', volts=6000.0, rogue=True)
        ex.add_node(rogue)
        try:
            n_sent = len(sent)
            t_end = time.monotonic() + 60.0       # 400 samples answered by both
            while rogue.samples < 400 and time.monotonic() < t_end:
                _spin(ex)
            assert rogue.samples >= 400
        finally:
            ex.remove_node(rogue)
            rogue.destroy_node()
    rogue_sent = [c for c in sent[n_sent:] if c[0] > cmd.target + DV_MAX_V]
    rogue_driven = [p for p in periods if p.V_right_V > cmd.target + DV_MAX_V]
    print(f'{len(sent) - n_sent} commands sent after the rogue came, {len(rogue_sent)} of them '
          f"the rogue's; the device drove above {cmd.target:g} V in {len(rogue_driven)} periods")
    assert not rogue_sent and not rogue_driven
    assert any(c == (0.0, 0.0, 0, 0) for c in sent[n_sent:])        # the device went safe
    assert any('SECOND_PUBLISHER' in f for faults in cmd.faults for f in faults)
    assert not _jumps(sent, rises=False)
    rises = [b.V_right_V - a.V_right_V for a, b in zip(periods, periods[1:])]
    assert max(rises, default=0.0) <= DV_MAX_V + 1e-3


class _Controller(Node):
    """Answer each joint sample on muscle_request with ``volts`` on the right side."""

    def __init__(self, context):
        super().__init__('controller', context=context)
        self.pub = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST, CONTROL_QOS)
        self.volts = 3000.0
        self.samples = 0
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES, self._answer, CONTROL_QOS)

    def _answer(self, msg):
        self.samples += 1
        cmd = (self.volts, 0.0, 1, 0) if self.volts > 0.0 else (0.0, 0.0, 0, 0)
        self.pub.publish(muscle_command(msg.header.stamp, NAMES, cmd, (1.0, 0.0)))


def test_a_bridge_deactivated_and_activated_again_makes_the_supervisor_start_from_zero(
        ros, device_key):
    key_file, key = device_key
    periods, sent = [], []
    with _device(key, periods) as dev:
        bridge = _bridge(ros, dev, key_file)
        sup = SafetySupervisor(context=ros, parameter_overrides=[
            Parameter(k, value=v) for k, v in {
                'joint_state_timeout_s': 0.5, 'command_timeout_s': 0.5,
                'limits_peer': ''}.items()])
        ctl = _Controller(ros)
        ex = make_executor(ros)
        nodes = (bridge, sup, ctl)
        for n in nodes:
            ex.add_node(n)
        try:
            bridge.trigger_configure()
            assert bridge.lifecycle_state == 'inactive', bridge.configure_error
            _record_sent(bridge, sent)
            bridge.trigger_activate()
            t_end = time.monotonic() + 60.0
            while not (dev.applied[0] >= 600.0) and time.monotonic() < t_end:
                _spin(ex)
            assert dev.applied[0] >= 600.0, (dev.applied, sup.sup.state, sup.sup.trip_reason)
            assert sup.sup.state == 'RUNNING'
            n_before = len(sent)
            bridge.trigger_deactivate()
            t_back = time.monotonic() + 0.01      # 10 ms later
            while time.monotonic() < t_back:
                _spin(ex, 1)
            bridge.trigger_activate()
            n_active = len(sent)
            t_end = time.monotonic() + 1.0
            while time.monotonic() < t_end:
                _spin(ex)
            state, reason = sup.sup.state, sup.sup.trip_reason
            jumps = _jumps(sent, n_active)
            print(f'after deactivate/activate: supervisor {state} ({reason}); '
                  f'{len(jumps)} sent commands rising > {DV_MAX_V:g} V or energising as they '
                  f'engage, e.g. {jumps[:2]}; largest sent then '
                  f'{max(c[0] for c in sent[n_active:]):.0f} V')
            assert state == 'TRIPPED', reason
            assert 'BRIDGE_INACTIVE' in reason or 'LINK_RESTARTED' in reason
            assert not jumps
            assert sent[n_before] == (0.0, 0.0, 0, 0)     # deactivate sent the safe state
            # the controller sees the safe state and asks 0 V; then the reset lets it ramp
            ctl.volts = 0.0
            t_end = time.monotonic() + 10.0
            done, why = False, ''
            while not done and time.monotonic() < t_end:
                _spin(ex)
                done, why = sup.reset()
            assert done, why
            ctl.volts = 3000.0
            n_reset = len(sent)
            t_end = time.monotonic() + 60.0
            while not (dev.applied[0] >= 200.0) and time.monotonic() < t_end:
                _spin(ex)
            assert dev.applied[0] >= 200.0, (dev.applied, sup.sup.state, sup.sup.trip_reason)
            assert not _jumps(sent, n_reset, rises=False)
        finally:
            for n in nodes:
                ex.remove_node(n)
                n.destroy_node()
    # what the device drove, period by period: never more than dV_max up, never a voltage on a
    # clutch driven engaged for less than tau_eng (its own count; the guard's invariant)
    rises = [b.V_right_V - a.V_right_V for a, b in zip(periods, periods[1:])]
    assert max(rises, default=0.0) <= DV_MAX_V + 1e-3
    assert all(p.V_right_V == 0.0 or p.engaged_periods[0] >= 1 for p in periods)


def test_a_bridge_callback_that_fails_half_way_commands_the_device_safe(ros, device_key):
    with _commanded_bridge(ros, device_key) as (dev, bridge, cmd, ex, periods, sent):

        def broken(*args, **kwargs):
            raise RuntimeError('injected')

        bridge._interlock = broken
        t_end = time.monotonic() + 10.0
        while dev.applied[0] > 0.0 and time.monotonic() < t_end:
            _spin(ex)
        assert dev.applied == (0.0, 0.0, 0, 0)
        assert sent[-1] == (0.0, 0.0, 0, 0)
        assert barrier_of(bridge).counts          # caught and counted, the node lives


def test_a_burst_that_engages_and_energises_at_once_is_held_not_latched(ros, device_key):
    # a host that stalls after the supervisor engaged the clutch sends the engaging and the
    # first energised commands together: the device refuses voltage on a clutch it has driven
    # engaged for less than its tau_eng and latches LIMIT (seen 3 times in 11 loaded runs of
    # test_hardware_bridge); the bridge holds that voltage instead, on its own clock
    rig = _commanded_bridge(ros, device_key, ramp=False)
    with rig as (dev, bridge, cmd, ex, periods, sent):
        cmd.answering = False                    # the test sends the commands itself
        stamp = cmd.get_clock().now().to_msg()
        burst = [(0.0, 0.0, 0, 0), (0.0, 0.0, 1, 0)] + [
            (20.0 * k, 0.0, 1, 0) for k in range(1, 6)]
        for c in burst:                          # one burst, no wait: a stalled host's backlog
            cmd.pub.publish(muscle_command(stamp, NAMES, c))
        t_end = time.monotonic() + 30.0
        while time.monotonic() < t_end and not (dev.applied[0] >= 100.0):
            cmd.pub.publish(muscle_command(cmd.get_clock().now().to_msg(), NAMES,
                                           (100.0, 0.0, 1, 0)))
            _spin(ex)
        assert dev.status & 0x40 == 0 and dev.n_limit_violations == 0, dev.last_violation
        assert dev.applied[0] >= 100.0, (dev.applied, dev.status)
        assert bridge.n_held > 0
    assert all(p.V_right_V == 0.0 or p.engaged_periods[0] >= dev.limits.tau_eng_periods
               for p in periods)


def test_commands_queued_over_a_host_stall_longer_than_the_watchdog_do_not_latch_limit(
        ros, device_key):
    # the machine's finding (test_device_link_machine, an outside pass): after a host stall
    # longer than the device's watchdog the device is safe, but the commands queued during
    # the stall can reach the bridge before the samples that say so; forwarded, the first
    # energised one is a voltage on a released clutch, and the device latched LIMIT (which
    # needs a configure to clear); now the bridge disarms and says LINK_RESTARTED
    with _commanded_bridge(ros, device_key) as (dev, bridge, cmd, ex, periods, sent):
        cmd.answering = False
        watchdog_s = dev.watchdog_ticks * PERIOD_S
        t_stall = time.monotonic() + 2.0 * watchdog_s      # the host stalls: no spinning
        while time.monotonic() < t_stall:
            time.sleep(0.01)
        assert dev.status & 0x01                              # the device's watchdog: safe
        n_faults = len(cmd.faults)
        # the queue of the stall reaches the bridge before the samples do: its callback is
        # called here directly, before the executor runs the bridge's poll again
        queued = SimpleNamespace(V_right_V=cmd.target, V_left_V=0.0, clutch_right=1,
                                 clutch_left=0)
        for _ in range(5):
            bridge._on_command(queued, cmd.get_clock().now().to_msg())
        t_end = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            _spin(ex)
        assert dev.n_limit_violations == 0 and not dev.status & 0x40, dev.last_violation
        assert dev.applied == (0.0, 0.0, 0, 0)
        assert any('LINK_RESTARTED' in f for f in cmd.faults[n_faults:]), cmd.faults[n_faults:]
