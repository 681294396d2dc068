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
SIGINT / SIGTERM leave the plant in the safe state (issue 24, finding 6).

The managed nodes run as programs (``python -m hasel_ssm_ros.nodes.<node>``, what the console
scripts and the isolated layout start) beside a test node that energises them, then get a
signal.  What is asserted is the order of the messages (the last ``muscle_command`` is the
safe state and came after the energised ones) and the device's state at the bridge's exit,
never how long anything took.
"""

import os
import signal
import subprocess
import sys
import threading

from conftest import is_safe_command, spin_for, spin_until
from hasel_ssm_interfaces.msg import MuscleCommand
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.device.fake_device import FakeDevice
from hasel_ssm_ros.nodes.common import (control_qos, joint_state, make_executor,
                                        muscle_command)
import pytest
from rclpy.node import Node
from sensor_msgs.msg import JointState

#: The voltage the test asks for, in V, and what counts as energised on the way there.
VOLTS_V = 1000.0
ENERGISED_V = 900.0

#: Loose watchdogs for the supervisor under test: a loaded 2-core machine stalls the test's
#: feeding process at times, and a trip would put the supervisor in the safe state before the
#: signal (these tests are about the signal, not the watchdogs).
SUPERVISOR_ARGS = ['-p', 'joint_state_timeout_s:=1.0', '-p', 'command_timeout_s:=1.0',
                   '-p', 'max_stamp_lead_s:=1.0', '-p', 'clock_timeout_s:=1.0',
                   '-p', "limits_peer:=''"]


def _env(domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1')
    env.pop('ROS_LOCALHOST_ONLY', None)
    return env


def _start(module, args, domain):
    return subprocess.Popen([sys.executable, '-m', 'hasel_ssm_ros.nodes.programs', module,
                             '--ros-args', *args], env=_env(domain),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _finish(proc, timeout_s=30.0):
    """Return ``(status, output)`` of ``proc`` (killed if it does not end in ``timeout_s``)."""
    try:
        out, _ = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        pytest.fail(f'the process did not exit within {timeout_s} s of the signal:\n{out}')
    return proc.returncode, out


class _Controller(Node):
    """Play the plant and the controller of a supervisor; record what it commands."""

    def __init__(self, context):
        super().__init__('shutdown_test', context=context)
        self.js = self.create_publisher(JointState, itf.TOPIC_JOINT_STATES, control_qos(10))
        self.req = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_REQUEST,
                                         control_qos(10))
        self.cmds = []
        self.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, self.cmds.append,
                                 control_qos(100000))
        self.names = list(itf.side_names('elbow'))

    def sample(self):
        stamp = self.get_clock().now().to_msg()
        self.js.publish(joint_state(stamp, ['elbow'], [0.05]))
        self.req.publish(muscle_command(stamp, self.names, (VOLTS_V, 0.0, 1, 0), (1.0, 0.0)))

    def energised(self):
        return [k for k, m in enumerate(self.cmds)
                if m.voltage_v[0] >= ENERGISED_V and m.clutch_engaged[0]]


def _signal_when_energised(ros, proc, signals, gap_s=0.0):
    """Feed ``proc``'s supervisor until it energises, send ``signals``; return the commands."""
    bench = _Controller(ros)
    ex = make_executor(ros)
    ex.add_node(bench)
    try:
        assert spin_until(ex, lambda: len(bench.energised()) >= 5, 60.0, bench.sample,
                          0.002), f'the supervisor never energised: {bench.cmds[-3:]}'
        for k, signum in enumerate(signals):
            if k:
                spin_for(ex, gap_s, bench.sample, 0.001)
            proc.send_signal(signum)
        # keep feeding while it stops: the safe state must come anyway
        spin_until(ex, lambda: proc.poll() is not None, 30.0, bench.sample, 0.002)
        spin_for(ex, 0.5)                    # what is still on the way
        return list(bench.cmds)
    finally:
        ex.remove_node(bench)
        bench.destroy_node()


def _assert_safe_last(cmds, out):
    energised = [k for k, m in enumerate(cmds) if m.voltage_v[0] >= ENERGISED_V]
    assert energised, 'no energised command before the signal'
    last = cmds[-1]
    assert is_safe_command(last), (
        f'the last muscle_command ({len(cmds)} received, the last energised one #'
        f'{energised[-1]}) is {list(last.voltage_v)} V, clutches {list(last.clutch_engaged)}'
        f', not the safe state\n{out}')
    safe_after = [k for k in range(energised[-1] + 1, len(cmds)) if is_safe_command(cmds[k])]
    assert safe_after, 'no safe state after the last energised command'
    return energised[-1], safe_after[0], len(cmds)


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_the_supervisor_sends_the_safe_state_before_it_exits_on_a_signal(
        ros, fresh_domain, signum):
    proc = _start('safety_supervisor', SUPERVISOR_ARGS, fresh_domain)
    try:
        cmds = _signal_when_energised(ros, proc, [signum])
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        status, out = _finish(proc)
    last_energised, first_safe, n = _assert_safe_last(cmds, out)
    print(f'{signal.Signals(signum).name}: exit {status}; {n} commands, the last energised '
          f'#{last_energised} ({cmds[last_energised].voltage_v[0]:.0f} V), the first safe '
          f'after it #{first_safe}')
    assert status == 0, out
    assert 'shutdown' in out and 'Traceback' not in out, out


def test_a_second_signal_during_the_teardown_does_not_skip_the_safe_state(ros, fresh_domain):
    proc = _start('safety_supervisor', SUPERVISOR_ARGS, fresh_domain)
    try:
        cmds = _signal_when_energised(ros, proc, [signal.SIGINT, signal.SIGTERM,
                                                  signal.SIGINT], gap_s=0.0)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        status, out = _finish(proc)
    _assert_safe_last(cmds, out)
    assert status == 0 and 'Traceback' not in out, out


def test_a_signal_before_the_node_exists_exits_cleanly_with_nothing_energised(
        ros, fresh_domain):
    bench = _Controller(ros)
    ex = make_executor(ros)
    ex.add_node(bench)
    proc = _start('safety_supervisor', SUPERVISOR_ARGS, fresh_domain)
    try:
        # at once: the interpreter is still importing, rclpy not initialised
        proc.send_signal(signal.SIGINT)
        spin_until(ex, lambda: proc.poll() is not None, 30.0, bench.sample, 0.002)
        spin_for(ex, 0.3)
    finally:
        status, out = _finish(proc)
        ex.remove_node(bench)
        bench.destroy_node()
    assert all(is_safe_command(m) for m in bench.cmds), out
    assert status in (0, -signal.SIGINT, 128 + signal.SIGINT, 1), out


SIGNAL_IN_THE_IMPORTS = """
import os, signal, sys
from hasel_ssm_ros.nodes import programs     # what a console script enters first
programs.catch()
os.kill(os.getpid(), signal.SIGINT)          # the signal comes while the node's imports run
try:                                          # a library's optional C extension: a
    import hasel_ssm_ros_no_such_module       # KeyboardInterrupt that a C import turns
except ImportError:                           # into an ImportError would be lost here
    pass
sys.argv = ['safety_supervisor'] + sys.argv[1:]
from hasel_ssm_ros.nodes.safety_supervisor import main
raise SystemExit(main())
"""


def test_a_signal_during_the_imports_is_not_lost(fresh_domain):
    # the console scripts and the isolated layout catch SIGINT / SIGTERM from their first line
    # (hasel_ssm_ros.nodes.programs); run() then makes no node and exits 0 (before: a
    # KeyboardInterrupt traceback from inside the imports, status -2 or 1)
    proc = subprocess.Popen([sys.executable, '-c', SIGNAL_IN_THE_IMPORTS, '--ros-args',
                             *SUPERVISOR_ARGS], env=_env(fresh_domain),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    status, out = _finish(proc)
    assert status == 0 and 'configure' not in out and 'Traceback' not in out, out


class _Bridged(Node):
    """
    Command a bridge as the supervisor would: safe, engage, wait, ramp by 20 V a sample.

    (The bridge forwards an energised command only after a safe one; the device refuses a
    rise of more than its dV_max per period and voltage on a clutch engaged for less than its
    tau_eng.)
    """

    def __init__(self, context):
        super().__init__('shutdown_commander', context=context)
        self.pub = self.create_publisher(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND,
                                         control_qos(10))
        self.n_samples = 0
        self.volts = 0.0
        self.create_subscription(JointState, itf.TOPIC_JOINT_STATES, self._on_joint,
                                 control_qos(10))
        self.names = list(itf.side_names('elbow'))

    def _on_joint(self, msg):
        self.n_samples += 1
        clutch = int(self.n_samples > 20)        # 0.1 s safe, then 0.2 s engaged at 0 V
        if self.n_samples > 60:
            self.volts = min(VOLTS_V, self.volts + 20.0)
        self.pub.publish(muscle_command(msg.header.stamp, self.names,
                                        (self.volts, 0.0, clutch, 0)))


#: The fake device's command watchdog in these tests, in s: far longer than a bridge takes
#: to exit, so outputs that are safe right after the exit were made safe by the bridge's
#: COMMAND, not by the device timing out.
DEVICE_WATCHDOG_S = 30.0


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_the_bridge_commands_the_device_safe_and_closes_the_link_on_a_signal(
        ros, fresh_domain, signum, tmp_path):
    from hasel_ssm_ros.device.keys import write_key_file
    key_file = tmp_path / 'device.key'
    key = write_key_file(key_file)
    with FakeDevice(bind_addr=('127.0.0.1', 0), watchdog_s=DEVICE_WATCHDOG_S,
                    period_s=0.005, key=key) as dev:
        args = ['-p', 'device_host:=127.0.0.1', '-p', f'device_port:={dev.address[1]}',
                '-p', f'device_key_file:={key_file}', '-p', 'hello_timeout_s:=10.0',
                '-p', 'link_timeout_s:=5.0']
        proc = _start('hardware_bridge', args, fresh_domain)
        bench = _Bridged(ros)
        ex = make_executor(ros)
        ex.add_node(bench)
        try:
            if not spin_until(ex, lambda: dev.applied[0] == VOLTS_V, 60.0, None, 0.005):
                proc.send_signal(signal.SIGINT)
                status, out = _finish(proc)
                pytest.fail(f'the device was never energised: {dev.applied} after '
                            f'{bench.n_samples} samples, {bench.volts} V asked, device '
                            f'violation {dev.last_violation!r}; the bridge (exit {status}):\n'
                            + '\n'.join(x for x in out.splitlines() if 'WATCHDOG' not in x))
            t_signal = dev.tick
            proc.send_signal(signum)
            spin_until(ex, lambda: proc.poll() is not None, 30.0, None, 0.005)
            applied, t_exit = dev.applied, dev.tick
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
            status, out = _finish(proc)
            ex.remove_node(bench)
            bench.destroy_node()
        waited = (t_exit - t_signal) * dev.period_s
        print(f'{signal.Signals(signum).name}: exit {status}; the device applied {applied} '
              f'{t_exit - t_signal} periods ({waited:.3f} s of device time) after the signal, '
              f'its watchdog is {dev.watchdog_ticks} periods')
        assert t_exit - t_signal < dev.watchdog_ticks, 'the device watchdog could have fired'
        assert applied[0] == 0.0 and applied[1] == 0.0 and not any(applied[2:]), (
            f'the device still drives {applied} after the bridge exited\n{out}')
        assert dev.n_limit_violations == 0, dev.last_violation
        assert status == 0 and 'Traceback' not in out, out


ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class _Listener(Node):
    def __init__(self, context):
        super().__init__('shutdown_listener', context=context)
        self.cmds = []
        self.create_subscription(MuscleCommand, itf.TOPIC_MUSCLE_COMMAND, self.cmds.append,
                                 control_qos(100000))


@pytest.mark.parametrize('layout, signum', [('isolated', signal.SIGINT),
                                            ('isolated', signal.SIGTERM),
                                            ('composed', signal.SIGTERM),
                                            ('fused', signal.SIGINT)],
                         ids=['isolated-SIGINT', 'isolated-SIGTERM', 'composed-SIGTERM',
                              'fused-SIGINT'])
def test_a_signal_to_bringup_leaves_the_safe_state_last_in_every_layout(ros, fresh_domain,
                                                                        layout, signum):
    proc = subprocess.Popen([sys.executable, '-m', 'hasel_ssm_ros.bringup',
                             os.path.join(ROOT, 'config', 'sim_graph.yaml'), '--layout', layout],
                            env=_env(fresh_domain), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines = []
    threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, '')),
                     daemon=True).start()
    listener = _Listener(ros)
    ex = make_executor(ros)
    ex.add_node(listener)
    try:
        energised = spin_until(ex, lambda: sum(max(m.voltage_v) >= 500.0
                                               for m in listener.cmds) >= 20, 120.0)
        proc.send_signal(signum if energised else signal.SIGINT)
        spin_until(ex, lambda: proc.poll() is not None, 60.0)
        spin_for(ex, 0.5)
    finally:
        ex.remove_node(listener)
        listener.destroy_node()
        if proc.poll() is None:
            proc.kill()
        proc.wait()
    out = ''.join(lines)
    assert energised, f'the graph never energised a muscle:\n{out[-3000:]}'
    cmds = listener.cmds
    last_energised = max(k for k, m in enumerate(cmds) if max(m.voltage_v) >= 500.0)
    print(f'{layout} {signal.Signals(signum).name}: exit {proc.returncode}; {len(cmds)} '
          f'commands, the last energised #{last_energised} '
          f'({max(cmds[last_energised].voltage_v):.0f} V), the last '
          f'{list(cmds[-1].voltage_v)} V, clutches {list(cmds[-1].clutch_engaged)}')
    assert is_safe_command(cmds[-1]), (
        f'the last muscle_command is {list(cmds[-1].voltage_v)} V, clutches '
        f'{list(cmds[-1].clutch_engaged)}, not the safe state\n{out[-3000:]}')
    assert proc.returncode == 0 and 'Traceback' not in out, out[-3000:]
