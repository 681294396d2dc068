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
Issue 9, finding 8: a refused start-up parameter gives one line, no traceback, status 2.

The console scripts run in subprocesses (the whole environment passed on); every node's every
declared parameter is also tried in-process with a value of the wrong type and one outside
its range.
"""

import importlib
import os
import shutil
import subprocess
import sys
import textwrap
import warnings

from hasel_ssm_ros.bringup import NODES
from hasel_ssm_ros.nodes.common import TEARDOWN_TIMEOUT_S
import pytest
import rclpy
from rclpy.parameter import Parameter

BIN = os.path.dirname(sys.executable)
DOMAIN = 75
HUGE = '9' * 400
TEARDOWN_HUNG = 'the teardown after the refusal did not end in'

CLI_CASES = [
    # (console script, --ros-args, words the one line must hold)
    ('trainer', ['-p', 'voltage_max_v:=4000'],
     ['parameter voltage_max_v', '4000', 'an integer', 'expected a double']),
    ('trainer', ['-p', 'order:=0'], ['parameter order', ' 0 ', "'auto'", '[1, 15]']),
    ('trainer', ['-p', 'order:=best'], ['parameter order', "'best'", "'auto'", '[1, 15]']),
    ('trainer', ['-p', 'holdout_fraction:=0.95'],
     ['parameter holdout_fraction', '0.95', '[0.05, 0.9]']),
    ('trainer', ['-p', 'one_shot:=maybe'], ['parameter one_shot', "'maybe'", 'expected a bool']),
    ('trainer', ['-p', 'order:=[1,2'], ['bad command line', "'-p order:=[1,2'"]),
    ('feedforward', ['-p', 'voltage_max_v:=4000'],
     ['parameter voltage_max_v', 'expected a double']),
    ('feedforward', ['-p', "model:='" + '{"coefficients": [0, 1e-4], "u_min": -1, "u_max": '
                     + HUGE + "}'"], ['parameter model', 'u_max', '400-digit integer']),
    ('feedforward', ['-p', "model:='" + '[' * 5000 + ']' * 5000 + "'"],
     ['parameter model', "'['"]),
    ('joint_sim', ['-p', 'rate_hz:=1.0'], ['parameter rate_hz', '1.0', '[10.0, 5000.0]']),
    ('reference', ['-p', 'duration_s:=0.0'], ['parameter duration_s', '0.0', '[0.01, 100000.0]']),
    ('reference', ['-p', 'kind:=zigzag'], ['reference kind must be one of']),
    ('excitation', ['-p', 'seed:=-1'], ['parameter seed', '-1', '[0, 2147483647]']),
    ('pi_feedback', ['-p', 'kp:=-1.0'], ['parameter kp', '-1.0']),
    ('clutch_scheduler', ['-p', 'sample_period_s:=2.0'],
     ['parameter sample_period_s', '2.0', '[1e-05, 1.0]']),
    ('safety_supervisor', ['-p', 'voltage_max_v:=1e9'],
     ['parameter voltage_max_v', '[1.0, 100000.0]']),
    # an old (renamed) name is refused, naming the new one, never silently ignored
    ('safety_supervisor', ['-p', 'dV_max_V:=5.0'],
     ['parameter dV_max_V was renamed to voltage_step_max_v', '5.0']),
    ('pi_feedback', ['-p', 'ki_V_per_rad_s:=100.0'],
     ['parameter ki_V_per_rad_s', 'renamed to ki']),
    ('hardware_bridge', ['-p', 'device_port:=70000'], ['parameter device_port', '70000',
                                                       '[1, 65535]']),
    ('recorder', ['-p', 'queue_depth:=0'], ['parameter queue_depth', ' 0 ', '[1, 1000000]']),
]


def _stacks(proc):
    """Return a hung child's native thread stacks (gdb, where there is one), then kill it."""
    text = 'no gdb here to show its stacks'
    if shutil.which('gdb'):
        done = subprocess.run(['gdb', '-p', str(proc.pid), '-batch', '-ex', 'thread apply all bt'],
                              capture_output=True, text=True, timeout=120)
        text = done.stdout[-12000:]
    proc.kill()
    proc.communicate()
    return text


def test_console_scripts_refuse_bad_start_up_parameters_with_one_line_and_status_2():
    env = dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN))
    procs = []
    for exe, args, words in CLI_CASES:                      # all at once: ~1 s each
        path = os.path.join(BIN, exe)
        assert os.access(path, os.X_OK), f'no console script {path}'
        procs.append((exe, args, words, subprocess.Popen(
            [path, '--ros-args', *args], env=env, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True)))
    for exe, args, words, proc in procs:
        try:
            out, err = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired as exc:
            pytest.fail(f'{exe} {args} did not exit in 120 s; it had written {exc.stderr!r}; '
                        f'its threads:\n{_stacks(proc)}')
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert proc.returncode == 2, (exe, args, proc.returncode, err)
        # the one line; after it only run()'s teardown watchdog may speak (a middleware hang,
        # reported as a warning: the refusal itself still held)
        hung = [ln for ln in lines[1:] if TEARDOWN_HUNG in ln]
        if hung:
            warnings.warn(f'{exe}: {hung[0]}')
        lines = [ln for ln in lines if ln not in hung]
        assert len(lines) == 1 and 'Traceback' not in err and not out.strip(), (exe, err)
        assert len(lines[0]) <= 320, lines[0]
        for w in words:
            assert w in lines[0], (exe, w, lines[0])


def test_a_refused_start_whose_teardown_hangs_still_exits_with_status_2_and_says_where():
    # the watchdog run() arms after a refusal, against a teardown that never ends
    code = textwrap.dedent("""
        import time
        from hasel_ssm_ros.nodes.common import _exit_if_teardown_hangs
        print('Prog: parameter x: refused', flush=True)
        _exit_if_teardown_hangs('Prog', 2, 0.5)
        def stuck_in_teardown():
            time.sleep(600.0)
        stuck_in_teardown()
    """)
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=120)                # long before the stuck teardown's 600 s
    assert done.returncode == 2, done
    assert done.stdout == 'Prog: parameter x: refused\n'
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'Prog: {TEARDOWN_HUNG} 0.5 s (at '), lines
    assert 'stuck_in_teardown' in lines[0], lines[0]
    assert 1.0 <= TEARDOWN_TIMEOUT_S <= 30.0


def _bad_values(default, descriptor):
    """Yield (value, words) overrides the node must refuse for this parameter."""
    if descriptor.dynamic_typing:            # e.g. trainer's order: 'auto' or an integer
        yield 2.5, ['is refused']
        yield 'zigzag', ['is refused']
        return
    wrong = {bool: 'yes', int: 2.5, float: 4000, str: 3, list: 3}[type(default)]
    yield wrong, ['expected']
    for r in list(descriptor.integer_range) + list(descriptor.floating_point_range):
        lo, hi = r.from_value, r.to_value
        step = 1 if isinstance(default, int) else max(abs(hi), 1.0)
        yield hi + step, ['outside the allowed range', repr(hi)]
        yield lo - step, ['outside the allowed range', repr(lo)]


def _make(exe, context, tmp_path, overrides):
    module, cls = NODES[exe]
    over = list(overrides)
    if exe == 'recorder' and not any(p.name == 'bag' for p in over):
        over.append(Parameter('bag', value=str(tmp_path / f'bag{len(os.listdir(tmp_path))}')))
    return getattr(importlib.import_module(module), cls)(context=context,
                                                         parameter_overrides=over)


@pytest.mark.parametrize('exe', sorted(NODES))
def test_every_start_up_parameter_of_every_node_is_refused_in_one_line(exe, tmp_path):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    # one node lives through the test, so that the context's DDS participant does too: each
    # refused node is the context's only one otherwise, and hundreds of participants made and
    # destroyed in a row once hung in Fast DDS's participant teardown (its listener still in
    # use, a full-suite run; the participant of a real node lives as long as its process)
    keeper = rclpy.create_node('startup_params_keeper', context=context)
    try:
        node = _make(exe, context, tmp_path, [])
        params = {n: (node.get_parameter(n).value, node.describe_parameter(n))
                  for n in node._parameters
                  if n not in ('use_sim_time', 'start_type_description_service')}
        node.destroy_node()
        tried = 0
        for name, (default, descriptor) in sorted(params.items()):
            for value, words in _bad_values(default, descriptor):
                with pytest.raises(ValueError) as exc:     # ParameterError: run() prints it
                    _make(exe, context, tmp_path, [Parameter(name, value=value)]).destroy_node()
                msg = str(exc.value)
                assert '\n' not in msg and msg.startswith(f'parameter {name}: '), msg
                assert all(w in msg for w in words), (words, msg)
                tried += 1
        assert tried >= len(params)
    finally:
        keeper.destroy_node()
        rclpy.try_shutdown(context=context)
