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


"""The benches' load: busy loops at normal scheduling that never outlive the bench."""

import os
import subprocess
import sys
import time

from hasel_ssm_ros.bench import common, rclpy_floor, ros_graph
import pytest


def _running(pid):
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


def _is_loop(pid):
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as f:
            return _running(pid) and common.BUSY_LOOP_MARK.encode() in f.read()
    except FileNotFoundError:
        return False


@pytest.mark.parametrize('when', ['once the loops run', 'before their interpreters start'])
def test_busy_loops_end_by_themselves_when_the_bench_that_started_them_is_killed(when):
    # a stand-in bench starts two loops and is SIGKILLed: nothing runs its cleanup (killed
    # at once, the loops find themselves orphaned before they could note their parent)
    code = ('import time; from hasel_ssm_ros.bench import common; '
            'print(" ".join(str(p.pid) for p in common.start_busy_loops(2)), flush=True); '
            'time.sleep(600)')
    bench = subprocess.Popen([sys.executable, '-c', code], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(p) for p in bench.stdout.readline().split()]
        assert len(pids) == 2
        if when == 'once the loops run':
            t_end = time.monotonic() + 30.0          # until both have exec'd their loop
            while not all(_is_loop(p) for p in pids) and time.monotonic() < t_end:
                time.sleep(0.05)
            assert all(_is_loop(p) for p in pids)
    finally:
        bench.kill()
        bench.wait()
    t_end = time.monotonic() + 60.0
    while any(_running(p) for p in pids) and time.monotonic() < t_end:
        time.sleep(0.05)
    assert not any(_running(p) for p in pids), 'a busy loop outlived its bench'


def test_busy_loops_run_at_normal_scheduling_and_are_killed_with_the_block():
    with common.busy_loops(1) as (loop,):
        assert _running(loop.pid)
        assert os.sched_getscheduler(loop.pid) == os.SCHED_OTHER
    assert loop.returncode is not None
    assert common.start_busy_loops(0) == []


@pytest.mark.parametrize('bench', [ros_graph, rclpy_floor], ids=['ros_graph', 'rclpy_floor'])
@pytest.mark.parametrize('joints', ['0', '2,x', '', '17'])
def test_a_bad_joint_count_is_refused_naming_the_bench_and_the_option(bench, joints, capfd):
    with pytest.raises(SystemExit) as exit_:
        bench.main(['--joints', joints])
    assert exit_.value.code == 2
    assert f'bench_{bench.__name__.rsplit(".", 1)[1]}: --joints must be numbers in 1..16 ' \
        f'separated by commas, got {joints!r}' in capfd.readouterr().err
