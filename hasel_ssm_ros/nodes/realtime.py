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
Real-time scheduling of a node's process: a SCHED_FIFO priority and locked memory.

What ros2_control's controller_manager offers (a thread priority, locked memory), for the
Python nodes of the control path: every one of them declares the read-only parameters
``realtime_priority`` (1..99 = SCHED_FIFO at that priority; 0, the default = the scheduling
the process was started with) and ``lock_memory`` (``mlockall``: no page fault stalls a
control cycle) and applies them at start-up with :func:`apply_realtime`.

The priority is given to **every thread of the process** (``/proc/self/task``): the executor's
thread and the middleware's (Fast DDS receive and event threads, which the node's creation has
already started), so a sample is not held up in a non-real-time DDS thread; threads started
later inherit it from the thread that starts them.  That is what running the process under
``chrt -f P`` does.  Without the privilege (an ``rtprio`` limit or ``CAP_SYS_NICE``;
``memlock`` or ``CAP_IPC_LOCK`` for the lock) the node logs one warning saying how to grant it
and runs with normal scheduling.

In one process holding many nodes (``bringup --layout composed``) the process has one
scheduling: ``bringup --realtime-priority P`` gives every node the same value, and the warning
comes once per process.  On a kernel without PREEMPT_RT, SCHED_FIFO still puts the control
loop ahead of every normal process (two busy loops, a compiler), which is what
``bench_ros_graph --load 2 --realtime-priority 50`` measures; Linux's real-time throttling
(``kernel.sched_rt_runtime_us``, 95 % by default) keeps a runaway loop from locking the
machine.
"""

from __future__ import annotations

import ctypes
import errno
import os
from typing import NamedTuple, Tuple

from hasel_ssm_ros.nodes.common import declare

#: The highest SCHED_FIFO priority Linux accepts.
PRIORITY_MAX = 99

MCL_CURRENT = 1
MCL_FUTURE = 2

GRANT_PRIORITY = ('grant it with an rtprio limit (/etc/security/limits.d: "@realtime - rtprio '
                  '99", then log in again; systemd LimitRTPRIO=99; docker --cap-add SYS_NICE '
                  '--ulimit rtprio=99) or CAP_SYS_NICE (setcap cap_sys_nice+ep on the '
                  'interpreter)')
GRANT_LOCK = ('raise the memlock limit (/etc/security/limits.d: "@realtime - memlock '
              'unlimited"; systemd LimitMEMLOCK=infinity; docker --ulimit memlock=-1) or grant '
              'CAP_IPC_LOCK')


class RealtimeOutcome(NamedTuple):
    """What :func:`apply_realtime` did: threads set, memory locked, and what was refused."""

    priority: int
    """The SCHED_FIFO priority asked for (0: none asked)."""
    threads: int
    """How many of the process's threads got it."""
    locked: bool
    """True if ``mlockall(MCL_CURRENT | MCL_FUTURE)`` succeeded."""
    problems: Tuple[str, ...]
    """One line per refusal, each naming the cause and how to grant the privilege."""


def process_threads() -> list:
    """Return the thread ids (``/proc/self/task``) of this process."""
    return sorted(int(t) for t in os.listdir('/proc/self/task'))


def thread_scheduling(tid: int) -> Tuple[int, int]:
    """Return ``(policy, priority)`` of thread ``tid`` (``os.SCHED_FIFO``, ``os.SCHED_OTHER``)."""
    return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority


def _mlockall() -> int:
    """Call ``mlockall(MCL_CURRENT | MCL_FUTURE)``; return 0 or the errno."""
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
        return 0
    return ctypes.get_errno()


def apply_realtime(priority: int, lock_memory: bool = False) -> RealtimeOutcome:
    """
    Give every thread of this process SCHED_FIFO ``priority``; lock its memory if asked.

    Parameters
    ----------
    priority : int
        1..99: SCHED_FIFO at that priority; 0: leave the scheduling as it is.
    lock_memory : bool, optional
        Lock the process's pages, present and future (``mlockall``).

    Returns
    -------
    RealtimeOutcome
        What was done; ``problems`` is empty when everything asked was granted.  Nothing
        is raised for a missing privilege: the process then runs as it was.

    Raises
    ------
    ValueError
        ``priority`` outside 0..99.

    """
    if isinstance(priority, bool) or not isinstance(priority, int) \
            or not 0 <= priority <= PRIORITY_MAX:
        raise ValueError(f'realtime_priority {priority!r}: expected an int in 0..{PRIORITY_MAX} '
                         '(0 = normal scheduling)')
    problems, threads, locked = [], 0, False
    if priority:
        param = os.sched_param(priority)
        for tid in process_threads():
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
                threads += 1
            except ProcessLookupError:      # the thread ended meanwhile
                continue
            except PermissionError:
                problems.append(f'SCHED_FIFO priority {priority} refused (EPERM): '
                                f'{GRANT_PRIORITY}; running with normal scheduling')
                break
    if lock_memory:
        err = _mlockall()
        if err:
            problems.append(f'mlockall refused ({errno.errorcode.get(err, err)}: '
                            f'{os.strerror(err)}): {GRANT_LOCK}; running with unlocked memory')
        else:
            locked = True
    return RealtimeOutcome(priority, threads, locked, tuple(problems))


_warned = set()


def declare_realtime(node) -> RealtimeOutcome:
    """
    Declare ``realtime_priority`` and ``lock_memory`` on ``node`` and apply them to its process.

    A refusal (no privilege) is logged as one warning per process and cause; the node then
    runs with the scheduling it had.  Called by every control-path node's constructor.

    Parameters
    ----------
    node : rclpy.node.Node
        The node (its parameters and logger).

    Returns
    -------
    RealtimeOutcome
        What :func:`apply_realtime` did.

    """
    priority = declare(node, 'realtime_priority', 0,
                       'SCHED_FIFO priority (1..99) given at start-up to every thread of the '
                       "node's process; 0 = the scheduling it was started with",
                       0, PRIORITY_MAX, read_only=True)
    lock = declare(node, 'lock_memory', False,
                   "lock the process's memory at start-up (mlockall): no page fault stalls "
                   'a control cycle', read_only=True)
    outcome = apply_realtime(priority, lock)
    for problem in outcome.problems:
        if problem not in _warned:
            _warned.add(problem)
            node.get_logger().warning(problem)
    if outcome.threads and ('fifo', priority) not in _warned:
        _warned.add(('fifo', priority))
        node.get_logger().info(f'SCHED_FIFO priority {priority} on {outcome.threads} threads'
                               + (', memory locked' if outcome.locked else ''))
    return outcome


__all__ = ['apply_realtime', 'declare_realtime', 'PRIORITY_MAX', 'process_threads',
           'RealtimeOutcome', 'thread_scheduling']
