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
Generate ``doc/parameters.md`` from the nodes' own declarations (descriptors).

Every node of :data:`hasel_ssm_ros.nodes.NODES` is made in a private context, its declared
parameters are read back with their descriptors (description, range, read-only) and written
as tables: the shared parameters of the ``/**:`` section first, then one table per node.
``test/test_params_doc.py`` fails when the file differs from what this produces.  Run::

    .venv/bin/python -m hasel_ssm_ros.nodes.params_doc            # rewrite doc/parameters.md
    .venv/bin/python -m hasel_ssm_ros.nodes.params_doc --check    # status 1 if out of date
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import tempfile
from typing import Dict, List

from hasel_ssm_ros.nodes import NODES
from hasel_ssm_ros.nodes.common import RENAMED_PARAMETERS
from hasel_ssm_ros.nodes.shared_limits import SHARED
import rclpy
from rclpy.parameter import Parameter

DOC_PATH = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__)))), 'doc', 'parameters.md')
"""``doc/parameters.md`` of the source tree."""

COMMAND = '.venv/bin/python -m hasel_ssm_ros.nodes.params_doc'
"""The command that regenerates the file."""

DOMAIN_ID = 231
"""ROS domain the nodes are made in: none of the package's tests or benches uses it."""

_SKIP = ('use_sim_time', 'start_type_description_service')

_RENAMED_ROWS = '\n'.join(f'| `{old}` | `{new}` |' for old, new in RENAMED_PARAMETERS.items())

INTRO = f"""# Node parameters

<!-- Generated from the nodes' declarations, do not edit by hand: regenerate with
`{COMMAND}` (test/test_params_doc.py fails when this file is out of date). -->

Every parameter is declared with a descriptor: a description with its unit, a range where one
applies and a read-only flag (`ros2 param describe <node> <name>` shows it).  rclpy enforces
the ranges: a start-up value (`-p`, `--params-file`) of the wrong type or out of range stops
the node with one line naming the parameter, the value and what is allowed (exit status 2).
A read-only parameter is fixed at start-up; a run-time change of any parameter that the node
cannot take (read-only, out of range, or refused by the node's own check) is refused with a
reason (`SetParametersResult.reason`) and the old value stays in force.  `use_sim_time`
cannot change while a node runs.

The shared parameters below are the values several nodes must agree on (defaults from
`hasel_ssm_ros/limits.py`).  They sit in the `/**:` section of `config/nodes.yaml`, which every
node under any namespace reads.  Without a params file every node has these defaults; to
change a shared value, change it once, in a `/**:` section given to every node
(`--params-file`; `bringup`'s graph-level `params_file`; the launch file's `params_file`).
A node-name section of a params file beats `-p` values and launch parameter dicts (rcl's
precedence: a node's own section before `/**`), so such a file should hold the `/**:` section
and no copy of another node section.  The PI feedback's anti-windup assumes the safety supervisor's
`voltage_max_v` and `voltage_step_max_v`: the supervisor asks its `limits_peer` (`pi_feedback`
in its namespace) for them at start-up and stays in the safe state, ERROR on `/diagnostics`,
when they differ; `bringup --layout composed` compares all nodes of a namespace before it
starts.

Renamed parameters: an old name is refused, at start-up (exit status 2) and by
`SetParameters`, with a line naming the new one.

| old name | new name |
|---|---|
{_RENAMED_ROWS}
"""


def _cell(text) -> str:
    return str(text).replace('|', '\\|').replace('\n', ' ')


def _value(value) -> str:
    if isinstance(value, str):
        return f"`'{value}'`"
    if isinstance(value, bool):
        return f'`{str(value).lower()}`'
    if isinstance(value, (list, tuple)):
        return '`[' + ', '.join(str(v) for v in value) + ']`'
    return f'`{value!r}`'


def _range(desc) -> str:
    for r in list(desc.floating_point_range) + list(desc.integer_range):
        return f'[{r.from_value!r}, {r.to_value!r}]'
    return ''


def collect(domain_id: int = DOMAIN_ID) -> Dict[str, List[tuple]]:
    """
    Make every node once and return node name -> ``[(name, default, range, ro, text)]``.

    The parameters are sorted by name; ``use_sim_time`` is left out (every node has it).  The
    nodes are never spun.

    Parameters
    ----------
    domain_id : int, optional
        ROS domain of the private context (one no running graph uses).

    """
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    out = {}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for exe, (module, cls) in NODES.items():
                over = [Parameter('bag', value=os.path.join(tmp, 'bag'))] \
                    if exe == 'recorder' else []
                node = getattr(importlib.import_module(module), cls)(
                    context=context, parameter_overrides=over)
                try:
                    rows = []
                    for name in sorted(node._parameters):
                        if name in _SKIP:
                            continue
                        desc = node.describe_parameter(name)
                        value = '' if exe == 'recorder' and name == 'bag' \
                            else node.get_parameter(name).value
                        rows.append((name, value, _range(desc), desc.read_only,
                                     desc.description))
                    out[node.get_name()] = rows
                finally:
                    node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    return out


def render(nodes: Dict[str, List[tuple]] = None) -> str:
    """
    Return the text of ``doc/parameters.md``.

    Parameters
    ----------
    nodes : dict, optional
        What :func:`collect` returns (default: collect now).

    """
    nodes = collect() if nodes is None else nodes
    lines = [INTRO, '## Shared parameters (`/**:`)', '',
             '| parameter | default | range | read-only | declared by | description |',
             '|---|---|---|---|---|---|']
    for name in SHARED:
        users = [n for n, rows in nodes.items() if any(r[0] == name for r in rows)]
        row = next(r for n in users for r in nodes[n] if r[0] == name)
        lines.append(f'| `{name}` | {_value(row[1])} | {row[2]} | '
                     f'{"yes" if row[3] else "no"} | {", ".join(users)} | {_cell(row[4])} |')
    for node, rows in nodes.items():
        own = [r for r in rows if r[0] not in SHARED]
        shared = [r[0] for r in rows if r[0] in SHARED]
        lines += ['', f'## {node}', '']
        if shared:
            lines += ['Shared: ' + ', '.join(f'`{n}`' for n in shared) + '.', '']
        lines += ['| parameter | default | range | read-only | description |',
                  '|---|---|---|---|---|']
        for name, value, rng, ro, text in own:
            lines.append(f'| `{name}` | {_value(value)} | {rng} | {"yes" if ro else "no"} | '
                         f'{_cell(text)} |')
    return '\n'.join(lines) + '\n'


def main(argv=None) -> int:
    """
    Write ``doc/parameters.md`` (or, with ``--check``, compare it); return the exit status.

    Parameters
    ----------
    argv : list of str, optional
        Command line (default ``sys.argv[1:]``).

    """
    parser = argparse.ArgumentParser(description='Generate doc/parameters.md.')
    parser.add_argument('--check', action='store_true',
                        help='do not write; exit 1 if the file is out of date')
    parser.add_argument('--out', default=DOC_PATH, help='output file (default %(default)s)')
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        try:
            with open(args.out, encoding='utf-8') as f:
                same = f.read() == text
        except OSError:
            same = False
        if not same:
            print(f'{args.out} is out of date: run {COMMAND}', file=sys.stderr)
        return 0 if same else 1
    with open(args.out, 'w', encoding='utf-8') as f:
        f.write(text)
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
