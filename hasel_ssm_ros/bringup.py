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
``bringup``: start a graph described in a YAML file (``launch`` is not available everywhere).

Three layouts: ``isolated`` (one OS process per node, each ``python -m
hasel_ssm_ros.nodes.<executable> --ros-args ...`` with the whole environment passed on),
``composed`` (all nodes in this process, one EventsExecutor, DDS between them) or ``fused``
(composed, and every control-path topic published in this process delivered to its
subscriptions here by a direct call, on DDS only while another process listens; publishers in
other processes on those topics are not heard: :mod:`hasel_ssm_ros.nodes.fused`).  The file::

    layout: composed            # or isolated, fused (the command line's --layout wins)
    params_file: limits.yaml    # optional: a --params-file every node gets first, e.g. a
                                # /**: section with the shared limits (a node-name section
                                # there would beat the nodes' `parameters`: rcl precedence)
    nodes:
      - executable: joint_sim   # a node of this package (see NODES)
        name: joint_sim         # optional: rename the node
        namespace: /elbow       # optional
        parameters: {seed: 3}   # optional: parameter values
        params_file: sim.yaml   # optional: a --params-file (relative to the graph file)
        remappings: {joint_states: /elbow/encoder}   # optional: from -> to

Run ``bringup graph.yaml [--layout composed|isolated|fused] [--duration S] [--params-file F]...
[--joints elbow,wrist [--model-params DIR | --model-params F1 --model-params F2 ...]]
[--realtime-priority P] [--lock-memory]``
(each ``--params-file`` goes to every node, after the graph's and the node's own, e.g. the
trainer's params file for ``feedforward``).  ``--joints`` starts the graph once per joint,
each copy under the namespace ``/<joint>`` (before a node's own namespace) with ``joint_name``
set to the joint (unless the node sets it); ``--model-params`` gives each joint's nodes its
own trainer params file: a directory holding ``<joint>.yaml`` for every joint, or one file per
joint in the order of ``--joints`` (the trainer writes ``/**/feedforward:``, which applies
under any namespace; see :func:`joint_model_files`).  ``--realtime-priority P`` and
``--lock-memory`` set ``realtime_priority`` / ``lock_memory`` on every control-path node
(:func:`with_realtime`; :mod:`hasel_ssm_ros.nodes.realtime`): each process of the isolated
layout, and the one process of the composed layout, then runs SCHED_FIFO.  SIGINT or
SIGTERM stops it (a second one changes nothing): composed and fused, every managed node goes
through its *shutdown* transition first (the supervisor publishes the safe state, the bridge
commands the device safe and closes the link; :meth:`ComposedGraph.stop`); isolated, the
children get SIGINT, each takes its managed node through the same transition
(:func:`~hasel_ssm_ros.nodes.common.run`), and a child still running after a grace period
gets SIGKILL.  A bad file is refused with one line naming the problem, before anything
starts; so is a composed graph whose nodes of one namespace disagree on a shared parameter
(``voltage_max_v``, ``voltage_step_max_v``, ``sample_period_s``, ``joint_name``).

The no-model interlock: each ``safety_supervisor`` gets the graph's controller mode as its
``mode`` (:func:`with_graph_mode`: the ``mode`` of the ``pi_feedback`` / ``clutch_scheduler``
of its namespace, as the launch file passes it), so that in ``ff`` / ``ff+fb`` it holds the
safe state until ``feedforward`` names a model; a supervisor ``mode`` set in the file or a
params file wins, and controllers of one namespace that disagree on the mode are refused.

The managed nodes (:data:`MANAGED`: ``hardware_bridge``, ``safety_supervisor``) are brought
up by their lifecycle: in the composed layout bringup starts them with ``autostart: false``
and drives *configure* then *activate* itself, in the order of the file, once every node
exists; one whose *configure* fails (say no device answers the bridge) is logged with the cause
and stays unconfigured while the graph runs (the safety supervisor sends the safe state), and
bringup asks again every ``RETRY_S``.  In the isolated layout each managed node process
configures and activates itself (``autostart``, its default).  A node's own ``autostart``
parameter in the file wins (false: nobody drives it).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field, replace
import importlib
import os
import re
import signal
import subprocess
import sys
import time
from typing import Dict, List, Optional

from hasel_ssm_ros.control.supervisor import DEFAULT_CONTROLLER_MODE
from hasel_ssm_ros.io.files import read_yaml
from hasel_ssm_ros.nodes import NODES
from hasel_ssm_ros.nodes.programs import PROGRAMS
import yaml


LAYOUTS = ('isolated', 'composed', 'fused')
"""The layouts: one process per node; all nodes in one process (DDS between them); the same
with in-process delivery of the control path (:mod:`hasel_ssm_ros.nodes.fused`)."""

MANAGED = frozenset({'hardware_bridge', 'safety_supervisor'})
"""The executables that are lifecycle (managed) nodes."""

RETRY_S = 1.0
"""Composed layout: period in s of a new *configure* of a managed node that failed it."""

CHECK_PERIOD_S = 0.01
"""Composed layout: the spin loop checks shutdown, the stop condition and the retries this
often, in s (not after every one of the ~15 executor events of a sample)."""


class GraphError(ValueError):
    """A graph description that cannot be started (the message names the problem)."""


@dataclass
class NodeSpec:
    """
    One node of a graph.

    Attributes
    ----------
    executable : str
        Key of :data:`NODES`.
    name, namespace : str or None
        Node name and namespace overrides.
    parameters : dict
        Parameter values.
    params_file : str or None
        Path of a ``--params-file``.
    remappings : dict
        Topic remappings ``from -> to``.
    graph_params_file : str or None
        Path of the graph's ``--params-file``, given before the node's own.
    extra_params_files : list of str
        ``--params-file`` paths of the command line (``bringup --params-file``), given after
        the node's own: e.g. the trainer's params file, whose ``feedforward:`` section only
        the feedforward node reads.

    """

    executable: str
    name: Optional[str] = None
    namespace: Optional[str] = None
    parameters: dict = field(default_factory=dict)
    params_file: Optional[str] = None
    remappings: dict = field(default_factory=dict)
    graph_params_file: Optional[str] = None
    extra_params_files: List[str] = field(default_factory=list)

    def ros_args(self) -> List[str]:
        """Return the ``--ros-args`` list of this node."""
        args = ['--ros-args']
        if self.name:
            args += ['-r', f'__node:={self.name}']
        if self.namespace:
            args += ['-r', f'__ns:={self.namespace}']
        for src, dst in self.remappings.items():
            args += ['-r', f'{src}:={dst}']
        for path in (self.graph_params_file, self.params_file, *self.extra_params_files):
            if path:
                args += ['--params-file', path]
        for key, value in self.parameters.items():
            args += ['-p', f'{key}:={_ros_value(value)}']
        return args


def _ros_value(value) -> str:
    """Render a parameter value for ``-p name:=value`` (YAML syntax, as ros2 expects)."""
    if isinstance(value, str):
        return yaml.safe_dump(value, default_style="'").strip().replace('\n', ' ')
    return yaml.safe_dump(value, default_flow_style=True).strip().replace('\n...', '')


def load_graph(path: str) -> tuple:
    """
    Read a graph file; return ``(layout, [NodeSpec, ...])``.

    Parameters
    ----------
    path : str
        YAML file (see the module docstring).

    Raises
    ------
    GraphError
        Naming the file and the problem.

    """
    try:
        data = read_yaml(path, 'graph file')
    except ValueError as exc:
        raise GraphError(str(exc)) from None
    return parse_graph(data, os.path.dirname(os.path.abspath(path)), path)


def parse_graph(data, base_dir: str = '.', where: str = 'graph') -> tuple:
    """
    Validate a graph mapping; return ``(layout, [NodeSpec, ...])``.

    Parameters
    ----------
    data : dict
        The parsed YAML.
    base_dir : str, optional
        Folder that relative ``params_file`` paths are relative to.
    where : str, optional
        Name used in error messages.

    """
    if not isinstance(data, dict) or not isinstance(data.get('nodes'), list) \
            or not data['nodes']:
        raise GraphError(f'{where}: need a mapping with a non-empty list "nodes"')
    unknown = set(data) - {'layout', 'nodes', 'params_file'}
    if unknown:
        raise GraphError(f'{where}: unknown keys {sorted(unknown)}')
    layout = data.get('layout', 'isolated')
    if layout not in LAYOUTS:
        raise GraphError(f'{where}: layout must be one of {", ".join(LAYOUTS)}, got {layout!r}')
    graph_pfile = data.get('params_file')
    if graph_pfile is not None:
        if not isinstance(graph_pfile, str):
            raise GraphError(f'{where}: params_file must be a path')
        graph_pfile = os.path.join(base_dir, graph_pfile)
        if not os.path.isfile(graph_pfile):
            raise GraphError(f'{where}: params_file {graph_pfile} does not exist')
    specs = []
    keys = {'executable', 'name', 'namespace', 'parameters', 'params_file', 'remappings'}
    for i, item in enumerate(data['nodes']):
        if not isinstance(item, dict):
            raise GraphError(f'{where}: nodes[{i}] must be a mapping')
        bad = set(item) - keys
        if bad:
            raise GraphError(f'{where}: nodes[{i}] has unknown keys {sorted(bad)}')
        exe = item.get('executable')
        if exe not in NODES:
            raise GraphError(f'{where}: nodes[{i}].executable {exe!r} is not one of '
                             f'{sorted(NODES)}')
        for key in ('parameters', 'remappings'):
            if not isinstance(item.get(key, {}), dict):
                raise GraphError(f'{where}: nodes[{i}].{key} must be a mapping')
        pfile = item.get('params_file')
        if pfile is not None:
            pfile = os.path.join(base_dir, pfile)
            if not os.path.isfile(pfile):
                raise GraphError(f'{where}: nodes[{i}].params_file {pfile} does not exist')
        specs.append(NodeSpec(exe, item.get('name'), item.get('namespace'),
                              dict(item.get('parameters', {})), pfile,
                              dict(item.get('remappings', {})), graph_pfile))
    return layout, specs


JOINT_NAME = re.compile(r'[A-Za-z][A-Za-z0-9_]*')
"""A joint name: a valid ROS name token, so ``/<joint>`` is a valid namespace."""


def parse_joints(text) -> List[str]:
    """
    Return the joint list of ``joints:=[elbow, wrist]`` (launch) or ``--joints elbow,wrist``.

    Parameters
    ----------
    text : str or list of str
        A YAML flow list, a comma-separated list, or a list; '' or '[]' is no joints.

    Raises
    ------
    GraphError
        A name that is not a ROS name token, or a joint named twice.

    """
    if isinstance(text, str):
        stripped = text.strip()
        if stripped.startswith('['):
            try:
                items = yaml.safe_load(stripped)
            except yaml.YAMLError:
                raise GraphError(f'joints {text!r} is not a list like [elbow, wrist]') from None
        else:
            items = stripped.split(',') if stripped else []
    else:
        items = text
    if not isinstance(items, list):
        raise GraphError(f'joints {text!r} is not a list like [elbow, wrist]')
    joints = [str(j).strip() for j in items]
    for joint in joints:
        if not JOINT_NAME.fullmatch(joint):
            raise GraphError(f'joint name {joint!r} is not a ROS name token (a letter, then '
                             'letters, digits or _)')
    if len(set(joints)) != len(joints):
        raise GraphError(f'joints {joints} name a joint twice')
    return joints


def joint_model_files(joints: List[str], model_params,
                      what: str = 'model params') -> Dict[str, Optional[str]]:
    """
    Return each joint's trainer params file (absolute), or None for every joint.

    Parameters
    ----------
    joints : list of str
        The joints (:func:`parse_joints`).
    model_params : str or list of str
        Nothing ('' or []): no model files.  One directory: ``<dir>/<joint>.yaml`` for every
        joint.  Files (a list, or a YAML flow list as text): one per joint, in the joints'
        order; a single file therefore only for a single joint (another joint would
        silently get the first one's model).
    what : str
        What the files are, for the messages (the launch file's ``hardware params`` too).

    Raises
    ------
    GraphError
        A missing file, a directory without a joint's file, or a count that does not match.

    """
    paths = model_params
    if isinstance(paths, str):
        text = paths.strip()
        try:
            paths = (yaml.safe_load(text) if text.startswith('[') else [text]) if text else []
        except yaml.YAMLError:
            raise GraphError(f'{what} {model_params!r} is not a list like [a.yaml, '
                             'b.yaml]') from None
    if not isinstance(paths, list):
        raise GraphError(f'{what} {model_params!r} is not a file, directory or list')
    paths = [str(p) for p in paths]
    if not paths:
        return dict.fromkeys(joints)
    if len(paths) == 1 and os.path.isdir(paths[0]):
        files = {j: os.path.join(paths[0], f'{j}.yaml') for j in joints}
    elif len(paths) != len(joints):
        raise GraphError(f'{len(paths)} {what} files for {len(joints)} joints {joints} '
                         '(give one per joint, in their order, or a directory of '
                         '<joint>.yaml)')
    else:
        files = dict(zip(joints, paths))
    for joint, path in files.items():
        if not os.path.isfile(path):
            raise GraphError(f'{what} of joint {joint!r}: {path} does not exist')
    return {joint: os.path.abspath(path) for joint, path in files.items()}


def for_joints(specs: List[NodeSpec], joints: List[str],
               model_files: Optional[Dict[str, Optional[str]]] = None) -> List[NodeSpec]:
    """
    Return the graph ``specs`` once per joint, each copy under ``/<joint>``.

    Parameters
    ----------
    specs : list of NodeSpec
        One joint's graph.
    joints : list of str
        The joints.
    model_files : dict, optional
        Joint -> its trainer params file (:func:`joint_model_files`), given to that joint's
        nodes after their other params files.

    """
    out = []
    for joint in joints:
        model = (model_files or {}).get(joint)
        for spec in specs:
            inner = (spec.namespace or '').strip('/')
            params = dict(spec.parameters)
            params.setdefault('joint_name', joint)
            out.append(replace(spec, namespace=f'/{joint}' + (f'/{inner}' if inner else ''),
                               parameters=params,
                               extra_params_files=list(spec.extra_params_files)
                               + ([model] if model else [])))
    return out


MODE_SOURCES = ('pi_feedback', 'clutch_scheduler')
"""The executables whose ``mode`` parameter is the graph's controller mode."""


def _node_keys(data, prefix: str = '') -> List[tuple]:
    """
    Return ``[(node key, ros__parameters), ...]`` of a params-file mapping, in file order.

    A key is kept as written (rcl keeps ``**`` and ``/**`` apart, though both match every
    node); nested mappings without ``ros__parameters`` are namespaces.
    """
    out = []
    if not isinstance(data, dict):
        return out
    for key, value in data.items():
        if not isinstance(value, dict):
            continue
        name = f'{prefix}/{str(key).strip("/")}' if prefix else str(key)
        if isinstance(value.get('ros__parameters'), dict):
            out.append((name, value['ros__parameters']))
        else:
            out += _node_keys(value, name)
    return out


def _key_matches(key: str, fqn: str) -> bool:
    """Tell whether a params-file node key (``/**``, ``/**/name``, ``/ns/*``) names ``fqn``."""
    pattern = ''.join('(/[^/]+)*' if tok == '**' else '/[^/]+' if tok == '*'
                      else '/' + re.escape(tok) for tok in key.strip('/').split('/') if tok)
    return re.fullmatch(pattern or '/', fqn) is not None


def node_fqn(spec: NodeSpec) -> str:
    """Return the fully qualified node name of ``spec`` (``/<namespace>/<name>``)."""
    ns = (spec.namespace or '').strip('/')
    return (f'/{ns}' if ns else '') + '/' + (spec.name or spec.executable)


def parameter_value(spec: NodeSpec, name: str, default=None):
    """
    Return the value the node of ``spec`` will get for parameter ``name``, or ``default``.

    As rcl resolves it: the params files (the graph's, the node's, the command line's) and
    then ``parameters`` (``-p``, node key ``/**``) are collected into one table of node keys
    in order of first appearance, and the value is that of the last key matching the node's
    fully qualified name (so a node-name section that appears before any ``/**`` section or
    ``-p`` beats them, and one after them is beaten).

    Parameters
    ----------
    spec : NodeSpec
        The node.
    name : str
        The parameter.
    default : object, optional
        Returned when nothing sets it (the node's declared default applies).

    Raises
    ------
    GraphError
        A params file that cannot be read.

    """
    table: Dict[str, dict] = {}
    for path in (spec.graph_params_file, spec.params_file, *spec.extra_params_files):
        if not path:
            continue
        try:
            data = read_yaml(path, 'params file')
        except ValueError as exc:
            raise GraphError(str(exc)) from None
        for key, params in _node_keys(data):
            table.setdefault(key, {}).update(params)
    if spec.parameters:
        table.setdefault('/**', {}).update(spec.parameters)
    value = default
    fqn = node_fqn(spec)
    for key, params in table.items():
        if name in params and _key_matches(key, fqn):
            value = params[name]
    return value


def with_graph_mode(specs: List[NodeSpec]) -> List[NodeSpec]:
    """
    Return ``specs`` with the graph's controller mode given to each ``safety_supervisor``.

    As the launch file does: the mode of a namespace is the ``mode`` of its ``pi_feedback``
    and ``clutch_scheduler`` nodes (their declared default ``ff+fb`` when nothing sets it;
    :func:`parameter_value`), and a ``safety_supervisor`` of that namespace gets it as its
    ``mode`` (in ``ff`` / ``ff+fb`` its no-model interlock then holds the safe state until
    ``feedforward`` names a model).  A supervisor whose ``mode`` is set (its ``parameters`` or
    a params file) keeps it; a namespace without either controller leaves it ``''``.

    Parameters
    ----------
    specs : list of NodeSpec
        The graph's nodes (after :func:`for_joints`, when there are joints).

    Raises
    ------
    GraphError
        The controllers of one namespace disagree on the mode (naming each node's).

    """
    modes: Dict[str, Dict[str, object]] = {}
    for spec in specs:
        if spec.executable in MODE_SOURCES:
            modes.setdefault((spec.namespace or '').strip('/'), {})[node_fqn(spec)] = \
                parameter_value(spec, 'mode', DEFAULT_CONTROLLER_MODE)
    for ns, found in modes.items():
        if len(set(map(str, found.values()))) > 1:
            raise GraphError(f'the controllers of namespace /{ns} disagree on mode: '
                             + ', '.join(f'{fqn} {mode!r}' for fqn, mode in found.items())
                             + ' (the safety supervisor needs one graph mode)')
    out = []
    for spec in specs:
        found = modes.get((spec.namespace or '').strip('/'))
        if spec.executable == 'safety_supervisor' and found \
                and parameter_value(spec, 'mode') is None:
            spec = replace(spec, parameters={**spec.parameters,
                                             'mode': next(iter(found.values()))})
        out.append(spec)
    return out


class IsolatedGraph:
    """
    One OS process per node.

    Parameters
    ----------
    specs : list of NodeSpec
        The nodes.
    env : dict, optional
        Environment of the children (default: this process's, whole: the ROS wheels'
        bootstrapper needs ``LD_LIBRARY_PATH`` together with its marker).

    """

    def __init__(self, specs, env=None):
        """Remember the nodes (the supervisor told the graph's mode); nothing starts yet."""
        self.specs = with_graph_mode(specs)
        self.env = dict(os.environ if env is None else env)
        self.procs: List[subprocess.Popen] = []
        self._said = set()

    def start(self):
        """Start every node's process."""
        for spec in self.specs:
            if spec.executable in PROGRAMS:    # catching a stop signal from its first line
                cmd = ['-m', 'hasel_ssm_ros.nodes.programs', spec.executable]
            else:
                cmd = ['-m', NODES[spec.executable][0]]
            self.procs.append(subprocess.Popen(
                [sys.executable] + cmd + spec.ros_args(), env=self.env))

    def poll(self) -> Optional[str]:
        """
        Return a line naming a node process that has exited, or None.

        A child that exited with its :data:`NONFATAL_EXITS` status (a recorder whose disk
        filled: its bag is finished) is said once on stderr and does not stop the graph.
        """
        for spec, proc in zip(self.specs, self.procs):
            if proc.poll() is None:
                continue
            if NONFATAL_EXITS.get(spec.executable) == proc.returncode:
                if id(proc) not in self._said:
                    self._said.add(id(proc))
                    print(f'bringup: {spec.executable} exited with status {proc.returncode} '
                          '(its bag is finished, see its last line); the graph goes on',
                          file=sys.stderr)
                continue
            return f'{spec.executable} exited with status {proc.returncode}'
        return None

    def stop(self, grace_s: float = 5.0) -> List[int]:
        """
        Send SIGINT to every child, wait, SIGKILL the stragglers; return exit statuses.

        Parameters
        ----------
        grace_s : float, optional
            How long to wait for a clean exit.

        """
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + grace_s
        for proc in self.procs:
            try:
                proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return [p.returncode for p in self.procs]


NONFATAL_EXITS = {'recorder': 3}
"""
Exit status of a child, by executable, that does not stop the isolated layout: the recorder's
after a write error (a full disk) finished its bag (``nodes.recorder.WRITE_ERROR_STATUS``).
"""


class ComposedGraph:
    """
    All nodes in this process, spun by one executor.

    The nodes of one namespace must agree on the shared parameters (they are compared
    directly, see :func:`~hasel_ssm_ros.nodes.shared_limits.graph_disagreements`).

    Parameters
    ----------
    specs : list of NodeSpec
        The nodes.
    context : rclpy.Context, optional
        Context to create the nodes in (default: the global one, initialised by the caller).
    fused : bool, optional
        The ``fused`` layout: every control-path topic published in the process is delivered
        to the process's subscriptions by a direct call, breadth-first, and on DDS only while
        another process listens (:mod:`hasel_ssm_ros.nodes.fused`; outside publishers on those
        topics are then not heard).  Default False: everything through DDS (``composed``).

    """

    def __init__(self, specs, context=None, fused: bool = False):
        """Create the nodes (rclpy must be initialised); GraphError if limits disagree."""
        # lazy: rclpy only where the composed layout needs it (the isolated one runs no ROS here)
        from hasel_ssm_ros.nodes import fused as fused_bus
        from hasel_ssm_ros.nodes.common import make_executor
        from hasel_ssm_ros.nodes.shared_limits import graph_disagreements
        import rclpy.utilities
        self.specs = specs = with_graph_mode(specs)
        self.context = context
        self.nodes = []
        self.managed = []          # the managed nodes bringup drives
        self.bus = None            # fused: the LocalBus
        if fused:
            self.bus = fused_bus.LocalBus()
            fused_bus.attach(self.bus, context if context is not None
                             else rclpy.utilities.get_default_context())
        try:
            for spec in specs:
                module, cls_name = NODES[spec.executable]
                cls = getattr(importlib.import_module(module), cls_name)
                args = spec.ros_args()
                driven = spec.executable in MANAGED and 'autostart' not in spec.parameters
                if driven:
                    args += ['-p', 'autostart:=false']
                self.nodes.append(cls(cli_args=args, context=context))
                if driven:
                    self.managed.append(self.nodes[-1])
            bad = graph_disagreements(self.nodes)
            if bad:
                raise GraphError('shared limits disagree: ' + '; '.join(bad)
                                 + ' (set them once, in the /**: section of the params file)')
            if self.bus is not None:
                self.bus.seal()
                logger = self.nodes[0].get_logger()
                self.bus.on_cut = lambda topics, n: logger.error(
                    f'fused layout: one delivery chain carried {n} messages and was cut '
                    f'(its last topics: {", ".join(topics)}): a loop in the graph, say a '
                    'remapping that feeds a topic back into its own chain',
                    throttle_duration_sec=1.0)
        except BaseException:
            self._detach()
            for n in self.nodes:
                n.destroy_node()
            self.nodes = []
            raise
        self.executor = make_executor(context)
        for n in self.nodes:
            self.executor.add_node(n)
        self._retry_at = time.monotonic()
        self.bring_up()

    def routes(self) -> Optional[Dict[str, List[str]]]:
        """
        Fused: return ``{'local': [...], 'dds': [...]}``, else None.

        The subscribed control-path topics (resolved names) delivered in process, and those
        left to DDS because no node of the process publishes them.
        """
        return None if self.bus is None else self.bus.routes()

    def bring_up(self) -> List[str]:
        """
        Configure and activate every managed node still unconfigured; return what failed.

        A failure is logged by the node (the transition and its cause); the node stays
        unconfigured and the next call (every ``RETRY_S`` while :meth:`spin` runs) tries again.
        """
        from hasel_ssm_ros.nodes.lifecycle import bring_up   # lazy: as in __init__
        failed = []
        for n in self.managed:
            if n.lifecycle_state == 'unconfigured':
                why = bring_up(n)
                if why is not None:
                    failed.append(why)
        self._retry_at = time.monotonic() + RETRY_S
        return failed

    def node(self, executable: str):
        """
        Return the first node started from ``executable``.

        Parameters
        ----------
        executable : str
            Key of :data:`NODES`.

        """
        for spec, n in zip(self.specs, self.nodes):
            if spec.executable == executable:
                return n
        raise KeyError(executable)

    def spin(self, until=None, duration_s: Optional[float] = None):
        """
        Spin until ``until()`` is true, ``duration_s`` has passed, or shutdown.

        An exception a callback lets through the executor is caught, counted in its node's
        exception barrier and logged once a second (:func:`~hasel_ssm_ros.nodes.common.survive`):
        no input ends the graph.

        Parameters
        ----------
        until : callable, optional
            Stop condition, checked every :data:`CHECK_PERIOD_S` (first before any
            ``spin_once``, as is the shutdown).
        duration_s : float, optional
            Wall-clock limit in s.

        """
        from hasel_ssm_ros.nodes.common import survive  # lazy: as in __init__
        import rclpy  # lazy: as in __init__
        from rclpy.executors import ExternalShutdownException
        t_end = None if duration_s is None else time.monotonic() + duration_s
        next_check = 0.0
        while True:
            now = time.monotonic()
            if now >= next_check:       # a sample is ~15 events: check every 10 ms, not each
                next_check = now + CHECK_PERIOD_S
                if not rclpy.ok(context=self.context):      # before the first spin too
                    break
                if now >= self._retry_at:
                    self.bring_up()
                if until is not None and until():
                    break
                if t_end is not None and now >= t_end:
                    break
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except (KeyboardInterrupt, ExternalShutdownException):
                raise
            except Exception as exc:   # noqa: B902 - the barrier: no callback ends the graph
                survive(self.nodes, exc)

    def stop(self):
        """
        Shut the managed nodes down (the supervisor's safe state), destroy them all.

        Every managed node (driven by bringup or by its own ``autostart``) goes through its
        *shutdown* transition in the order of the file (the supervisor publishes the safe
        state, the bridge commands the device safe and closes the link), then each waits up
        to ``SHUTDOWN_FLUSH_S`` for its subscribers in other processes to acknowledge it.
        With the context already shut down (rclpy's own SIGINT handler) nothing can be
        published any more: the transitions are skipped, and the plant's own command
        watchdog (the device's, ``joint_sim``'s ``command_timeout_samples``) releases the
        muscles.  The executor is shut down last.
        """
        from hasel_ssm_ros.nodes.common import flush_publishers  # lazy: as in __init__
        managed = [n for n in self.nodes if hasattr(n, 'shut_down')]
        for n in managed:
            n.shut_down()
        for n in managed:
            flush_publishers(n)
        self._detach()
        for n in self.nodes:
            self.executor.remove_node(n)
            n.destroy_node()
        self.nodes = []
        # the executor's wait generator holds the handles of what it last waited on, and
        # rclpy destroys a node only once none is in use: without this a stopped graph stays
        # in the DDS graph for as long as the process lives (seen: every graph of an
        # in-process test still discoverable, its supervisor tripping later tests'
        # second-publisher checks on the same domain)
        self.executor.shutdown(timeout_sec=1.0)

    def _detach(self):
        """Fused: forget the bus (nothing more is delivered in process)."""
        if self.bus is not None:
            from hasel_ssm_ros.nodes import fused as fused_bus   # lazy: as in __init__
            fused_bus.detach(self.bus)


#: The executables that declare ``realtime_priority`` and ``lock_memory`` (the control path;
#: see :mod:`hasel_ssm_ros.nodes.realtime`).
REALTIME_EXECUTABLES = ('joint_sim', 'hardware_bridge', 'reference', 'excitation', 'feedforward',
                        'pi_feedback', 'clutch_scheduler', 'safety_supervisor')


def with_realtime(specs: List[NodeSpec], priority: Optional[int] = None,
                  lock_memory: bool = False) -> List[NodeSpec]:
    """
    Give every control-path node of ``specs`` ``realtime_priority`` / ``lock_memory``.

    Parameters
    ----------
    specs : list of NodeSpec
        The graph, changed in place (and returned).
    priority : int, optional
        SCHED_FIFO priority 0..99 (None: leave the nodes' own values).
    lock_memory : bool, optional
        Lock their memory (False: leave the nodes' own values).

    Raises
    ------
    GraphError
        A priority outside 0..99.

    """
    if priority is not None and not 0 <= priority <= 99:
        raise GraphError(f'--realtime-priority {priority}: expected 0..99 (0 = normal '
                         'scheduling)')
    for spec in specs:
        if spec.executable in REALTIME_EXECUTABLES:
            if priority is not None:
                spec.parameters['realtime_priority'] = priority
            if lock_memory:
                spec.parameters['lock_memory'] = True
    return specs


def main(argv=None) -> int:
    """
    Run ``bringup``.

    Parameters
    ----------
    argv : list of str, optional
        Command line (default ``sys.argv[1:]``); ``--ros-args`` is not used.

    """
    parser = argparse.ArgumentParser(description='Start a hasel_ssm_ros graph from YAML.')
    parser.add_argument('graph', help='graph YAML file')
    parser.add_argument('--layout', choices=LAYOUTS,
                        help="override the file's layout")
    parser.add_argument('--duration', type=float, default=None,
                        help='stop after this many seconds (default: until SIGINT)')
    parser.add_argument('--params-file', action='append', default=[], metavar='FILE',
                        help="a --params-file for every node, after the graph's own (for "
                        "example the trainer's params file); may be repeated")
    parser.add_argument('--joints', default='', metavar='J1,J2',
                        help='start the graph once per joint, under /<joint> each (a comma '
                        'list or [elbow, wrist])')
    parser.add_argument('--model-params', action='append', default=[], metavar='PATH',
                        help="with --joints: each joint's trainer params file, one per joint "
                        'in order (repeat the option), or a directory of <joint>.yaml')
    parser.add_argument('--realtime-priority', type=int, default=None, metavar='P',
                        help='SCHED_FIFO priority 1..99 of every control-path node (their '
                        'realtime_priority; composed: the whole process); 0 = normal')
    parser.add_argument('--lock-memory', action='store_true',
                        help='lock the memory of every control-path node (lock_memory)')
    parser.add_argument('--profile', default=None, metavar='FILE',
                        help='composed: profile the spin loop (cProfile, in process CPU time) '
                        'and write its statistics to FILE (pstats) when the graph stops')
    args = parser.parse_args(argv)
    try:
        layout, specs = load_graph(args.graph)
        for path in args.params_file:
            if not os.path.isfile(path):
                raise GraphError(f'--params-file {path} does not exist')
        for spec in specs:
            spec.extra_params_files = [os.path.abspath(p) for p in args.params_file]
        joints = parse_joints(args.joints)
        if args.model_params and not joints:
            raise GraphError('--model-params needs --joints (one model per joint; for one '
                             'graph without namespaces use --params-file)')
        if joints:
            specs = for_joints(specs, joints, joint_model_files(joints, args.model_params))
        specs = with_graph_mode(specs)
        with_realtime(specs, args.realtime_priority, args.lock_memory)
    except GraphError as exc:
        print(f'bringup: {exc}', file=sys.stderr)
        return 2
    layout = args.layout or layout
    if args.profile and layout == 'isolated':
        print('bringup: --profile profiles the composed or fused layout only (one process)',
              file=sys.stderr)
        return 2
    stop = []
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    t_end = None if args.duration is None else time.monotonic() + args.duration
    if layout == 'isolated':
        graph = IsolatedGraph(specs)
        graph.start()
        status = 0
        while not stop and (t_end is None or time.monotonic() < t_end):
            dead = graph.poll()
            if dead:
                print(f'bringup: {dead}; stopping the graph', file=sys.stderr)
                status = 1
                break
            time.sleep(0.1)
        graph.stop()
        return status
    import rclpy  # lazy: only the composed layout runs ROS in this process
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    try:
        graph = ComposedGraph(specs, fused=layout == 'fused')
    except ValueError as exc:
        print(f'bringup: {exc}', file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    profiler = None
    if args.profile:
        import cProfile  # lazy: only when asked
        profiler = cProfile.Profile(time.process_time)   # CPU, not waiting, is profiled
        profiler.enable()
    try:
        graph.spin(until=lambda: bool(stop), duration_s=args.duration)
    finally:
        if profiler is not None:
            profiler.disable()
            profiler.dump_stats(args.profile)
        graph.stop()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
