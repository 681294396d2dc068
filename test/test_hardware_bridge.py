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

"""The hardware_bridge node against the fake device on loopback (an authenticated link)."""

from dataclasses import replace
import os
import time

from conftest import spin_until
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hasel_ssm_interfaces.msg import MuscleCommand, PlantFault
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.device.fake_device import FakeDevice
from hasel_ssm_ros.device.keys import write_key_file
from hasel_ssm_ros.nodes import hardware_bridge
from hasel_ssm_ros.nodes.common import CONTROL_QOS, make_executor, muscle_command
from hasel_ssm_ros.nodes.hardware_bridge import HardwareBridge
from hasel_ssm_ros.nodes.lifecycle import FAILURE, SUCCESS
from hasel_ssm_ros.plant.joint import JointParams
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState


#: Device period in s of these tests (the product's default is 1 ms): the device thread, the
#: bridge, the supervisor and the test's controller share one process and one GIL here, and
#: with two extra busy loops on this 2-core machine that process answered only about 500 of
#: the 1000 samples a second; the samples queued up (up to 93 per poll) and a fault reached the
#: safe state after 38-107 ms of wall time.  At 5 ms it keeps up under the same load (204
#: commands a second, at most 2 samples per poll; the safe state 4-22 ms after the fault).
PERIOD_S = 0.005


class _Rig(Node):
    """Answer every joint sample with ``command``, its voltages rising by 20 V a sample."""

    def __init__(self, context):
        super().__init__('rig_test', context=context)
        self.theta = []
        self.pub = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, CONTROL_QOS)
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES,
                                 self._on_joint, CONTROL_QOS)
        self.command = ([0.0, 0.0], [0.0, 0.0])
        self.sent = [0.0, 0.0]
        self.names = list(itf.side_names('elbow'))

    def _on_joint(self, msg):
        self.theta.append(msg.position[0])
        clutch, volts = self.command
        self.sent = [min(v, s + 20.0) for v, s in zip(volts, self.sent)]
        self.pub.publish(muscle_command(msg.header.stamp, self.names, (*self.sent, *clutch)))


def _device(**kwargs):
    """Return the fake device at PERIOD_S, integrating in the default steps (0.5 ms)."""
    default = JointParams()
    step_s = default.T_s_s / default.substeps
    params = replace(default, T_s_s=PERIOD_S, substeps=round(PERIOD_S / step_s))
    return FakeDevice(seed=2, period_s=PERIOD_S, params=params, **kwargs)


def _bridge(context, dev_or_port, key_file, **params):
    """Return a hardware_bridge on ``dev_or_port`` (a FakeDevice or a port), ``key_file``."""
    port = dev_or_port if isinstance(dev_or_port, int) else dev_or_port.address[1]
    overrides = {'device_host': '127.0.0.1', 'device_port': port, 'device_key_file': key_file,
                 **params}
    return HardwareBridge(context=context, parameter_overrides=[
        Parameter(k, value=v) for k, v in overrides.items()])


def test_bridge_closes_the_loop_with_the_fake_device(ros, device_key, capfd):
    key_file, key = device_key
    # the device's command watchdog at 0.5 s: this test checks the loop, not the watchdog
    with _device(watchdog_s=0.5, key=key) as dev:
        bridge = _bridge(ros, dev, key_file)
        assert bridge.lifecycle_state == 'active', bridge.configure_error
        rig = _Rig(ros)
        ex = make_executor(ros)
        ex.add_node(bridge)
        ex.add_node(rig)

        def spin_for(seconds, limit_s=60.0):
            n = len(rig.theta) + round(seconds / PERIOD_S)
            t0 = time.monotonic()
            while len(rig.theta) < n and time.monotonic() - t0 < limit_s:
                ex.spin_once(timeout_sec=0.01)

        spin_for(0.2)                                    # idle: released, 0 V
        assert max(abs(t) for t in rig.theta) < 0.01
        rig.command = ([1.0, 0.0], [0.0, 0.0])          # engage at rest ...
        spin_for(0.1)
        rig.command = ([1.0, 0.0], [6000.0, 0.0])       # ... then ramp the right muscle up
        spin_for(2.5)                                    # 300 samples of ramp, then held
        assert rig.theta[-1] > 0.25                      # the joint rose (static ~0.48 rad)
        assert dev.applied == (6000.0, 0.0, 1, 0) and dev.n_limit_violations == 0
        n_answered = len(rig.theta)
        rig.names = ['wrong', 'names']                   # malformed commands: ignored, counted
        spin_for(0.1)
        assert bridge.reject.total > 0
        assert bridge.client.n_received >= n_answered and bridge.client.n_malformed == 0
        assert bridge.client.n_auth_failed == 0 and bridge.client.authenticated
        for n in (bridge, rig):
            ex.remove_node(n)
            n.destroy_node()
    logged = capfd.readouterr()
    assert key.hex() not in logged.out + logged.err          # the key is never logged


class _Controller(Node):
    """Answer every joint sample with a request to energise the right muscle; watch the plant."""

    def __init__(self, context):
        super().__init__('controller_test', context=context)
        self.names = list(itf.side_names('elbow'))
        self.req = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST, CONTROL_QOS)
        self.cmds = []
        self.faults = []
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES, self._on_joint,
                                 CONTROL_QOS)
        self.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND,
                                 lambda m: self.cmds.append((time.monotonic(), m)),
                                 CONTROL_QOS)
        self.create_subscription(PlantFault, itf.TOPIC_PLANT_FAULT,
                                 lambda m: self.faults.append(m), CONTROL_QOS)

    def _on_joint(self, msg):
        self.req.publish(muscle_command(msg.header.stamp, self.names, (3000.0, 0.0, 1.0, 0.0),
                                        (1.0, 0.0)))


@pytest.mark.parametrize('fault, name', [({'estop': True}, 'ESTOP'),
                                         ({'over_voltage': True}, 'OVER_VOLTAGE'),
                                         ({'encoder_fault': True}, 'ENCODER_FAULT'),
                                         ({'limit': True}, 'LIMIT')])
def test_a_fault_the_device_reports_trips_the_supervisor(ros, device_key, fault, name):
    from hasel_ssm_ros.nodes.safety_supervisor import SafetySupervisor
    key_file, key = device_key
    periods = []
    # the device's own command watchdog at 2 s like the supervisor's timeouts here: at its
    # 20 ms default a scheduling gap of this one-process test on a loaded machine trips the
    # device (WATCHDOG, a plant fault too) before the fault under test is injected (and at
    # 0.5 s the supervisor's joint-state watchdog once, a 634 ms stall at load 20).  Its
    # tau_eng is the default: a stall of this process right after the supervisor engaged the
    # clutch bunched the engaging and the first energising commands into one device period,
    # and the device latched LIMIT (3 times in 11 runs under two busy loops) until the bridge
    # held the voltage of a clutch it sent engaged less than the device's tau_eng ago
    with _device(watchdog_s=2.0, key=key, on_period=periods.append) as dev:
        nodes = [_bridge(ros, dev, key_file),
                 SafetySupervisor(context=ros, parameter_overrides=[
                     Parameter('joint_state_timeout_s', value=2.0),
                     Parameter('command_timeout_s', value=2.0)]),
                 _Controller(ros)]
        bridge, sup, ctl = nodes
        ex = make_executor(ros)
        for n in nodes:
            ex.add_node(n)

        def spin(seconds):
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                ex.spin_once(timeout_sec=0.01)

        spin(1.5)
        first = next((i for i, p in enumerate(periods) if p.status & 0x40), len(periods))
        assert sup.sup.state == 'RUNNING', (sup.sup.trip_reason, dev.last_violation,
                                            bridge.n_refused, [
                                                (p.tick, p.V_right_V, p.clutch_right,
                                                 p.engaged_periods[0], p.command_sequence,
                                                 p.status) for p in periods[first - 30:first + 1]])
        assert any(m.voltage_v[0] > 0.0 for _, m in ctl.cmds[-20:])     # energised
        assert dev.n_limit_violations == 0, dev.last_violation
        t_fault = time.monotonic()
        dev.inject(**fault)
        spin(0.5)
        assert sup.sup.state == 'TRIPPED' and name in sup.sup.trip_reason
        reports = [m for m in ctl.faults if name in m.faults]             # on plant_fault
        assert reports
        safe = [t for t, m in ctl.cmds if t > t_fault and m.voltage_v[0] == 0.0
                and not m.clutch_engaged[0]]
        assert safe, 'no safe command after the device fault'
        print(f'{name}: safe {1e3 * (safe[0] - t_fault):.1f} ms after the injection (wall)')
        # bound on stamps, not on wall time: the sample the device reported the fault in is
        # the last one that may still be answered energised (its answer can be taken before
        # the plant_fault); no command answering a later sample is energised
        t_report = itf.stamp_of(reports[0])
        energised = {itf.stamp_of(m) for _, m in ctl.cmds if itf.stamp_of(m) > t_report
                     and (m.voltage_v[0] > 0.0 or m.clutch_engaged[0])}
        assert len(energised) <= 1, f'{len(energised)} samples after the fault answered energised'
        late = [m for t, m in ctl.cmds if t > safe[0]]
        assert late and all(m.voltage_v[0] == 0.0 and not m.clutch_engaged[0] for m in late)
        for n in nodes:
            ex.remove_node(n)
            n.destroy_node()


# ---------------------------------------------------------------------------- the link key
def _unconfigured(context, dev_or_port, key_file, **params):
    return _bridge(context, dev_or_port, key_file, autostart=False, hello_timeout_s=0.5,
                   **params)


def test_configure_refuses_a_key_file_others_may_read_missing_or_short(
        ros_nodes, tmp_path, capfd):
    context, made = ros_nodes
    key = os.urandom(32)
    readable = tmp_path / 'readable.key'
    write_key_file(readable, key)
    os.chmod(readable, 0o644)
    short = tmp_path / 'short.key'
    write_key_file(short, os.urandom(16))
    zero = tmp_path / 'zero.key'
    write_key_file(zero, bytes(32))
    cases = [(str(readable), f'device key file {readable} has mode 0644: group or others'),
             (str(tmp_path / 'missing.key'), f'device key file {tmp_path}/missing.key does not '
                                             f'exist'),
             (str(short), f'device key file {short} holds a 16-byte key, at least 32'),
             (str(zero), 'the all-zero key of an unauthenticated link'),
             ('', 'no device key: set device_key_file')]
    with _device(key=key) as dev:
        for key_file, problem in cases:
            bridge = _unconfigured(context, dev, key_file)
            made.append(bridge)
            assert bridge.trigger_configure() == FAILURE
            assert bridge.client is None and bridge.lifecycle_state == 'unconfigured'
            assert problem in bridge.configure_error, bridge.configure_error
            assert '\n' not in bridge.configure_error
            level, message, values = bridge.device_status()
            assert level == DiagnosticStatus.ERROR and problem in message
            for text in [message] + [str(v) for _, v in values]:
                assert key.hex() not in text
        assert dev.host is None and dev.n_received == 0       # nothing reached the device
        # fixed on disk, the next configure reads the file again and goes through
        os.chmod(readable, 0o600)
        bridge = _unconfigured(context, dev, str(readable))
        made.append(bridge)
        assert bridge.trigger_configure() == SUCCESS, bridge.configure_error
        assert bridge.client.authenticated and dev.host is not None
        level, message, values = bridge.device_status()
        assert all(key.hex() not in str(v) for _, v in values)
    logged = capfd.readouterr()
    assert key.hex() not in logged.out + logged.err and 'mode 0644' in logged.err


def test_configure_with_another_key_than_the_device_fails_naming_the_address(ros_nodes,
                                                                             device_key):
    context, made = ros_nodes
    key_file, _ = device_key
    with _device(key=os.urandom(32)) as dev:
        bridge = _unconfigured(context, dev, key_file)
        made.append(bridge)
        assert bridge.trigger_configure() == FAILURE
        assert f'no device at 127.0.0.1:{dev.address[1]}: no INFO answered HELLO' \
            in bridge.configure_error
        assert dev.n_auth_failed >= 1 and dev.host is None


@pytest.mark.parametrize('device, bridge_params, problem', [
    ({}, {'voltage_max_v': 6000.0},
     "the device's V_max_V 8000 V is above this bridge's voltage_max_v 6000 V"),
    ({'dV_max_V': 40.0}, {},
     "the device's dV_max_V 40 V is above this bridge's voltage_step_max_v 20 V"),
])
def test_configure_refuses_a_device_whose_limits_are_looser_than_the_graph(
        ros_nodes, device_key, device, bridge_params, problem):
    context, made = ros_nodes
    key_file, key = device_key
    with _device(key=key, **device) as dev:
        bridge = _unconfigured(context, dev, key_file, **bridge_params)
        made.append(bridge)
        assert bridge.trigger_configure() == FAILURE
        assert problem in bridge.configure_error, bridge.configure_error
        assert bridge.client is None


def test_an_unauthenticated_link_warns_every_period_on_the_log_and_diagnostics(
        ros_nodes, monkeypatch, capfd):
    context, made = ros_nodes
    monkeypatch.setattr(hardware_bridge, 'UNAUTHENTICATED_WARNING_PERIOD_S', 0.3)
    with _device(key=None, watchdog_s=0.5) as dev:
        bridge = _bridge(context, dev, '', allow_unauthenticated_link=True,
                         diagnostics_period_s=0.1)
        made.append(bridge)
        assert bridge.lifecycle_state == 'active', bridge.configure_error
        assert not bridge.client.authenticated
        listener = Node('diag_listener', context=context)
        made.append(listener)
        diag = []
        listener.create_subscription(DiagnosticArray, '/diagnostics', lambda m: diag.extend(
            s for s in m.status if s.name.endswith(': device')), 100)
        ex = make_executor(context)
        ex.add_node(bridge)
        ex.add_node(listener)
        n0 = bridge.n_unauthenticated_warnings
        assert n0 >= 1                                   # once at configure
        assert spin_until(ex, lambda: bridge.n_unauthenticated_warnings >= n0 + 3, 30.0)
        assert spin_until(ex, lambda: len(diag) >= 5, 30.0)
        # never OK while the link is unauthenticated, and it says why
        assert all(s.level != DiagnosticStatus.OK for s in diag)
        assert all('UNAUTHENTICATED device link' in s.message for s in diag)
        assert all({kv.key: kv.value for kv in s.values}['authenticated'] == 'no'
                   for s in diag)
        ex.remove_node(bridge)
        ex.remove_node(listener)
    err = capfd.readouterr().err
    assert err.count('UNAUTHENTICATED device link to 127.0.0.1') >= n0 + 3
    # and without allow_unauthenticated_link the bridge refuses before it sends anything
    bridge = _unconfigured(context, 47800, '')
    made.append(bridge)
    assert bridge.trigger_configure() == FAILURE
    assert 'allow_unauthenticated_link: true' in bridge.configure_error
