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
The real-time option: SCHED_FIFO on every thread of a node's process, locked memory.

Each case that changes the scheduling runs in a child process (the test process keeps its
own).  The machine's user is root here, so the priority is granted; the refusal is exercised
in a child without CAP_SYS_NICE / CAP_IPC_LOCK and with an unprivileged user's limits.
"""

import json
import os
import resource
import shutil
import subprocess
import sys
import textwrap

from hasel_ssm_ros.nodes import realtime
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


SETPRIV = shutil.which('setpriv')
#: what is left of root without the privileges: no CAP_SYS_NICE / CAP_IPC_LOCK (dropped from
#: the inheritable and bounding sets, so the exec'd interpreter has neither), an rtprio limit
#: of 0 and a 64 KiB memlock limit (an unprivileged user's defaults)
UNPRIVILEGED = [SETPRIV, '--inh-caps=-sys_nice,-ipc_lock', '--bounding-set=-sys_nice,-ipc_lock',
                '--']


def _limits():
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    resource.setrlimit(resource.RLIMIT_MEMLOCK, (65536, 65536))


def _child(code, unprivileged=False):
    """Run ``code`` in a fresh interpreter; return its last stdout line as JSON, and stderr."""
    env = dict(os.environ, PYTHONPATH=ROOT)
    prefix = UNPRIVILEGED if unprivileged else []
    proc = subprocess.run(prefix + [sys.executable, '-c', textwrap.dedent(code)], env=env,
                          cwd=ROOT, capture_output=True, text=True, timeout=120,
                          preexec_fn=_limits if unprivileged else None)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1]), proc.stderr


APPLY = """
    import json, os, threading, time
    from hasel_ssm_ros.nodes import realtime
    stop = threading.Event()
    early = threading.Thread(target=stop.wait)          # a thread that exists before
    early.start()
    out = realtime.apply_realtime({priority}, lock_memory={lock})
    late = []
    t = threading.Thread(target=lambda: late.append(realtime.thread_scheduling(
        threading.get_native_id())))                   # one started after: inherits
    t.start(); t.join()
    every = [realtime.thread_scheduling(tid) for tid in realtime.process_threads()]
    stop.set(); early.join()
    vmlck = [l.split()[1] for l in open('/proc/self/status') if l.startswith('VmLck')][0]
    print(json.dumps({{'threads': out.threads, 'locked': out.locked,
                      'problems': list(out.problems), 'every': every, 'late': late,
                      'vmlck_kb': int(vmlck), 'fifo': os.SCHED_FIFO}}))
"""


def test_every_thread_gets_the_priority_and_later_threads_inherit_it():
    got, _ = _child(APPLY.format(priority=40, lock=True))
    assert got['problems'] == [] and got['threads'] >= 2 and got['locked']
    assert all(tuple(s) == (got['fifo'], 40) for s in got['every']), got['every']
    assert [tuple(s) for s in got['late']] == [(got['fifo'], 40)]
    assert got['vmlck_kb'] > 0                                  # mlockall took the pages


def test_priority_0_leaves_the_scheduling_alone():
    got, _ = _child(APPLY.format(priority=0, lock=False))
    assert got['threads'] == 0 and not got['locked'] and got['problems'] == []
    assert all(tuple(s) == (0, 0) for s in got['every'])       # SCHED_OTHER, as started


@pytest.mark.parametrize('bad', [-1, 100, 1.5, True, '50'])
def test_a_priority_outside_0_to_99_is_refused_naming_it(bad):
    with pytest.raises(ValueError, match=r'^realtime_priority .*: expected an int in 0\.\.99'):
        realtime.apply_realtime(bad)


needs_setpriv = pytest.mark.skipif(SETPRIV is None or os.geteuid() != 0,
                                   reason='dropping CAP_SYS_NICE needs root and setpriv '
                                   '(util-linux)')


@needs_setpriv
def test_without_the_privilege_it_says_how_to_grant_it_and_runs_as_it_was():
    got, _ = _child(APPLY.format(priority=40, lock=True), unprivileged=True)
    assert got['threads'] == 0 and not got['locked']
    assert all(tuple(s) == (0, 0) for s in got['every'])
    fifo, lock = got['problems']
    assert fifo.startswith('SCHED_FIFO priority 40 refused (EPERM): grant it with an rtprio '
                           'limit') and 'CAP_SYS_NICE' in fifo and 'normal scheduling' in fifo
    assert fifo.startswith('SCHED_FIFO') and lock.startswith('mlockall refused (')
    assert 'memlock' in lock and 'CAP_IPC_LOCK' in lock


NODE = """
    import json, os
    import rclpy
    from rclpy.parameter import Parameter
    from hasel_ssm_ros.nodes.{module} import {cls}
    from hasel_ssm_ros.nodes import realtime
    rclpy.init(domain_id={domain})
    over = [Parameter('realtime_priority', value={priority}),
            Parameter('lock_memory', value={lock})]
    nodes = [{cls}(parameter_overrides=over) for _ in range(2)]   # two in one process
    every = [realtime.thread_scheduling(t) for t in realtime.process_threads()]
    ro = nodes[0].describe_parameter('realtime_priority').read_only
    for n in nodes:
        n.destroy_node()
    rclpy.shutdown()
    print(json.dumps({{'every': every, 'fifo': os.SCHED_FIFO, 'read_only': ro}}))
"""


def test_a_node_puts_its_middleware_threads_at_the_priority_too(fresh_domain):
    got, err = _child(NODE.format(module='pi_feedback', cls='PiFeedback', domain=fresh_domain,
                                  priority=30, lock=False))
    assert got['read_only'] and len(got['every']) >= 3         # the executor's and DDS's
    assert all(tuple(s) == (got['fifo'], 30) for s in got['every']), got['every']
    assert err.count('SCHED_FIFO priority 30 on') == 1          # said once per process


@needs_setpriv
def test_an_unprivileged_node_warns_once_and_runs(fresh_domain):
    got, err = _child(NODE.format(module='safety_supervisor', cls='SafetySupervisor',
                                  domain=fresh_domain, priority=30, lock=True),
                      unprivileged=True)
    assert all(tuple(s) == (0, 0) for s in got['every'])
    assert err.count('SCHED_FIFO priority 30 refused (EPERM)') == 1, err
    assert err.count('mlockall refused') == 1, err


def test_bringup_gives_the_option_to_exactly_the_nodes_that_declare_it():
    import importlib
    import inspect

    from hasel_ssm_ros import bringup
    declaring = {exe for exe, (module, cls) in bringup.NODES.items()
                 if 'declare_realtime(self)' in inspect.getsource(
                     getattr(importlib.import_module(module), cls).__init__)}
    assert declaring == set(bringup.REALTIME_EXECUTABLES)
    specs = [bringup.NodeSpec(exe) for exe in bringup.NODES]
    bringup.with_realtime(specs, 50, lock_memory=True)
    for spec in specs:
        expected = {'realtime_priority': 50, 'lock_memory': True} \
            if spec.executable in declaring else {}
        assert spec.parameters == expected, spec.executable
        assert ('realtime_priority:=50' in spec.ros_args()) == bool(expected)
    with pytest.raises(bringup.GraphError, match=r'^--realtime-priority 100: expected 0\.\.99'):
        bringup.with_realtime(specs, 100)
    graph = os.path.join(ROOT, 'config', 'sim_graph.yaml')
    assert bringup.main([graph, '--realtime-priority', '-3']) == 2
