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
The nodes as programs: a stop signal is caught from the first line, before any import.

A node's imports (numpy, scipy, rclpy: about a second) run before its ``main()``; a SIGINT in
them raised ``KeyboardInterrupt`` inside whatever was being imported: a traceback and exit
status -2, or, inside numpy's C import, an ``ImportError`` naming ``datetime`` and status 1 (a
library that imports an optional C extension under ``try: … except ImportError`` would even
lose it).  Caught from here, the program exits 0 without making the node.
So each node's console script enters here (:func:`catch` first, then the node's module;
not the trainer's, whose one-shot run a SIGINT interrupts as any program), and so does the
isolated layout (``python -m hasel_ssm_ros.nodes.programs NAME [--ros-args …]``);
:func:`~hasel_ssm_ros.nodes.common.run` reads the signals caught.  ``python -m
hasel_ssm_ros.nodes.NAME`` runs the same node but catches signals only once its imports are
done.  Imports nothing heavy.
"""

import importlib
import signal
import sys
import threading
from typing import Callable, List

from hasel_ssm_ros.nodes import NODES

PROGRAMS = tuple(name for name in NODES if name != 'trainer')
"""The nodes that run here (the trainer's one-shot run is interrupted by SIGINT as usual)."""

_CAUGHT: List[int] = []


def _record(signum, frame):
    _CAUGHT.append(signum)


def catch() -> List[int]:
    """
    Record SIGINT and SIGTERM from now on (main thread only); return the list they go to.

    Idempotent: the list is the process's one record of stop signals, read by
    :func:`~hasel_ssm_ros.nodes.common.run`.  Off the main thread nothing is installed
    (Python allows signal handlers there only).
    """
    if signal.getsignal(signal.SIGINT) is not _record and \
            threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _record)
        signal.signal(signal.SIGTERM, _record)
    return _CAUGHT


def _program(name: str) -> Callable[[], int]:
    def main() -> int:
        catch()
        return importlib.import_module(NODES[name][0]).main()
    main.__name__ = name
    main.__doc__ = f'Run the ``{name}`` node (the console script).'
    return main


joint_sim = _program('joint_sim')
reference = _program('reference')
excitation = _program('excitation')
feedforward = _program('feedforward')
pi_feedback = _program('pi_feedback')
clutch_scheduler = _program('clutch_scheduler')
safety_supervisor = _program('safety_supervisor')
hardware_bridge = _program('hardware_bridge')
recorder = _program('recorder')


def main(argv=None) -> int:
    """Run ``NAME [node arguments…]`` (``python -m hasel_ssm_ros.nodes.programs``)."""
    catch()
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] not in PROGRAMS:
        print(f'programs: give a node name first, one of {", ".join(PROGRAMS)}', file=sys.stderr)
        return 2
    sys.argv = [argv[0]] + argv[1:]           # what the node's own main() parses
    return _program(argv[0])()


if __name__ == '__main__':
    raise SystemExit(main())
