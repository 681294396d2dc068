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
The graph split across two hosts: the control loop on one, the recorder and trainer on the other.

Two network namespaces stand for the hosts, joined by a veth pair that the test makes
(10.213.x.1 and .2/24, a multicast route for DDS discovery); nothing else reaches either, and
Fast DDS is held to UDPv4 (``FASTDDS_BUILTIN_TRANSPORTS``), so no shared-memory segment
carries a sample past the link.  The workflow runs across it:

1. *control host*: ``joint_sim``, ``excitation``, ``clutch_scheduler`` (open loop) and the
   ``safety_supervisor``; *tools host*: the ``recorder``, whose bag must be complete (its loss
   record: 0 lost on every topic);
2. *control host*: the ff+fb graph, its ``feedforward`` without a model; *tools host*: the
   ``trainer`` trains on that bag and pushes the model to ``/feedforward`` over SetParameters,
   across the link, and a second ``recorder`` records the run: the model is in force
   (``model_type`` named, ``V_ff`` non-zero), the joint follows the reference, and V_ff
   carries most of the command.

Skipped, with the reason, where the namespaces or the veth pair cannot be made (not root, no
``ip``).
"""

import os
import signal
import subprocess
import sys
import time

from hasel_ssm_ros.io.bags import read_messages, require_no_loss
import numpy as np
import pytest
import yaml

SUBNET = '10.213.{}.{}'
DOMAIN = 63
RECORD_S = 20.0                 # 12 s of the random forcing gave models of 16-39 % held-out NMTE


def _ip(*args, netns=None):
    cmd = ['ip'] + (['-n', netns] if netns else []) + list(args)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=30)


@pytest.fixture()
def hosts():
    """Yield ``(control, tools)``: two network namespaces joined by a veth pair, then remove."""
    tag = f'{os.getpid() % 100000}'
    control, tools = f'hsr{tag}c', f'hsr{tag}t'
    net = os.getpid() % 250 + 1
    made = []
    try:
        for ns in (control, tools):
            done = _ip('netns', 'add', ns)
            if done.returncode != 0:
                pytest.skip(f'cannot make network namespace {ns}: {done.stderr.strip()}')
            made.append(ns)
            _ip('link', 'set', 'lo', 'up', netns=ns)
        steps = [('link', 'add', f'v{tag}c', 'netns', control, 'type', 'veth', 'peer', 'name',
                  f'v{tag}t', 'netns', tools)]
        for ns, end, host in ((control, f'v{tag}c', 1), (tools, f'v{tag}t', 2)):
            steps += [('-n', ns, 'addr', 'add', SUBNET.format(net, host) + '/24', 'dev', end),
                      ('-n', ns, 'link', 'set', end, 'up', 'multicast', 'on'),
                      ('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', end)]
        for step in steps:
            done = _ip(*step)
            if done.returncode != 0:
                pytest.skip(f'cannot make the veth link (ip {" ".join(step)}): '
                            f'{done.stderr.strip()}')
        yield control, tools
    finally:
        for ns in made:
            _ip('netns', 'del', ns)


def _env():
    # the whole environment (the wheels' bootstrap needs it), UDP only: no shared memory
    return dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), FASTDDS_BUILTIN_TRANSPORTS='UDPv4',
                ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET', PYTHONUNBUFFERED='1')


def _start(netns, module, *args, log=None):
    cmd = ['ip', 'netns', 'exec', netns, sys.executable, '-m', module, *args]
    return subprocess.Popen(cmd, env=_env(), stdout=log, stderr=subprocess.STDOUT, text=True)


def _graph(path, nodes):
    path.write_text(yaml.safe_dump({'layout': 'composed', 'nodes': nodes}))
    return str(path)


def _stop(proc, timeout_s=20.0):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return None


def _wait_until(done, timeout_s, procs=()):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if done():
            return True
        for proc in procs:
            assert proc.poll() is None, f'{proc.args[4:6]} exited with {proc.returncode}'
        time.sleep(0.2)
    return False


def _wait_for(path, text, timeout_s, procs=()):
    return _wait_until(lambda: text in path.read_text(), timeout_s, procs)


WATCHDOG = {'joint_state_timeout_s': 0.5, 'command_timeout_s': 0.5}
GAINS = {'kp': 1.5e4, 'ki': 3e4}       # bench_ros_graph's ff+fb gains (V/rad, V/(rad s))


def test_record_and_train_on_one_host_control_on_the_other_with_nothing_lost(hosts, tmp_path):
    control, tools = hosts
    forced, run = str(tmp_path / 'forced'), str(tmp_path / 'run_ff')
    params_yaml = str(tmp_path / 'feedforward.yaml')
    logs = {name: open(tmp_path / f'{name}.log', 'w+') for name in
            ('rec1', 'loop1', 'rec2', 'loop2', 'trainer')}
    procs = []
    try:
        # 1. record across the link
        rec = _start(tools, 'hasel_ssm_ros.nodes.recorder', '--ros-args', '-p',
                     f'bag:={forced}', '-p', 'mode:=open_loop', log=logs['rec1'])
        procs.append(rec)
        assert _wait_until(lambda: os.path.isdir(forced), 60.0, [rec]), \
            (tmp_path / 'rec1.log').read_text()
        loop = _start(control, 'hasel_ssm_ros.bringup', _graph(tmp_path / 'record.yaml', [
            {'executable': 'joint_sim', 'parameters': {'seed': 11}},
            # the random forcing: this test records only the first RECORD_S seconds, which
            # the default protocol spends on its holds; in 12 s the random forcing covered
            # [-7541, 1624] V in one run (the recording starts when discovery allows), and the
            # model's V_ff carried only 1.8x the PI's V_fb (ci on 728c38d)
            {'executable': 'excitation', 'parameters': {'seed': 11, 'program': 'random',
                                                        'duration_s': RECORD_S + 30.0}},
            {'executable': 'clutch_scheduler', 'parameters': {'mode': 'open_loop'}},
            {'executable': 'safety_supervisor', 'parameters': WATCHDOG}]),
            '--duration', str(RECORD_S + 4.0), log=logs['loop1'])
        procs.append(loop)
        assert loop.wait(timeout=RECORD_S + 120.0) == 0, (tmp_path / 'loop1.log').read_text()
        time.sleep(1.0)                           # the last samples cross the link
        assert _stop(rec) == 0, (tmp_path / 'rec1.log').read_text()
        loss = require_no_loss(forced, ['joint_states', 'muscle_command', 'excitation'])
        received = {topic: rec_['received'] for topic, rec_ in loss.items()}
        assert received['/joint_states'] > 1000, received   # it came across the link
        # 2. control there with a model trained here and pushed over SetParameters
        rec2 = _start(tools, 'hasel_ssm_ros.nodes.recorder', '--ros-args', '-p',
                      f'bag:={run}', '-p', 'mode:=ff+fb', log=logs['rec2'])
        procs.append(rec2)
        assert _wait_until(lambda: os.path.isdir(run), 60.0, [rec2])
        loop2 = _start(control, 'hasel_ssm_ros.bringup', _graph(tmp_path / 'control.yaml', [
            {'executable': 'joint_sim', 'parameters': {'seed': 500}},
            {'executable': 'reference', 'parameters': {'kind': 'sine', 'amplitude_rad': 0.3,
                                                       'frequency_hz': 0.1}},
            {'executable': 'feedforward'},
            {'executable': 'pi_feedback', 'parameters': {'mode': 'ff+fb', **GAINS}},
            {'executable': 'clutch_scheduler', 'parameters': {'mode': 'ff+fb'}},
            {'executable': 'safety_supervisor', 'parameters': WATCHDOG}]),
            log=logs['loop2'])
        procs.append(loop2)
        # the model-free feedforward has crossed the link and is being recorded before the
        # trainer starts (it trains in seconds): the bag must show the loop without a model
        assert _wait_for(tmp_path / 'rec2.log', 'recording /feedforward: first message', 120.0,
                         [loop2, rec2]), (tmp_path / 'rec2.log').read_text()
        time.sleep(2.0)
        trainer = _start(tools, 'hasel_ssm_ros.nodes.trainer', '--ros-args', '-p',
                         f'bag:={forced}', '-p', f'output_yaml:={params_yaml}', '-p',
                         'push_timeout_s:=60.0', log=logs['trainer'])
        procs.append(trainer)
        assert _wait_for(tmp_path / 'trainer.log', 'model pushed to', 120.0,
                         [trainer, loop2, rec2]), (tmp_path / 'trainer.log').read_text()
        t_pushed = time.time()
        time.sleep(10.0)                          # control with it
        assert _stop(trainer) == 0
        assert _stop(loop2) == 0, (tmp_path / 'loop2.log').read_text()[-3000:]
        time.sleep(1.0)
        assert _stop(rec2) == 0, (tmp_path / 'rec2.log').read_text()
    finally:
        for proc in procs:
            _stop(proc, 5.0)
        for f in logs.values():
            f.close()
    require_no_loss(run, ['joint_states', 'muscle_command', 'feedforward'])
    states = [m for _, m in read_messages(run, '/controller_state')]
    with_model = [m for m in states
                  if m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec > t_pushed + 2.0]
    assert len(with_model) > 1000, len(with_model)      # 8 s of the loop, recorded across
    ff = [m for _, m in read_messages(run, '/feedforward')]
    assert ff[-1].model_type.startswith('slow_manifold') and abs(ff[-1].v_ff_v) > 0.0
    before = [m for m in ff if m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec < t_pushed
              - 1.0]
    assert before and all(m.model_type == '' and m.v_ff_v == 0.0 for m in before)
    theta = np.array([m.theta_rad for m in with_model])
    error = np.array([m.theta_d_rad - m.theta_rad for m in with_model])
    v_ff = np.array([abs(m.v_ff_v) for m in with_model])
    v_fb = np.array([abs(m.v_fb_v) for m in with_model])
    assert np.ptp(theta) > np.radians(20.0)              # the joint moves with the sine
    rms_deg = np.degrees(np.sqrt(np.mean(error ** 2)))
    motion_deg = np.degrees(np.std([m.theta_d_rad for m in with_model]))
    # and follows it: the error is well below the motion (how well is bench_ros_graph's figure,
    # which depends on the host's load; 4.55 deg against 12 deg of motion at load 4.8)
    assert rms_deg < 0.5 * motion_deg, (rms_deg, motion_deg)
    assert np.mean(v_ff) > 2.0 * np.mean(v_fb), (np.mean(v_ff), np.mean(v_fb))   # the model's
