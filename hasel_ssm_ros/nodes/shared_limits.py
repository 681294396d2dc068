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
The parameters every node of one joint's graph shares, declared once, and their agreement.

:data:`SHARED` is the one description of each shared parameter (``joint_name``,
``voltage_max_v``, ``voltage_step_max_v``, ``sample_period_s``, the clutch timing
``tau_eng_s`` and ``tau_cool_s``, the layout ``muscles`` and ``output_unit``; defaults from
:mod:`hasel_ssm_ros.limits` and :mod:`hasel_ssm_ros.interfaces`): every node that uses one
declares it with :func:`declare_shared_limits`, read-only, and ``config/nodes.yaml`` sets them
in its ``/**:`` section, which every node under any namespace reads.

Two checks that the values agree:

* :class:`PeerLimitsCheck` (the safety supervisor runs it against ``pi_feedback``): asks the
  peer node in its own namespace for its shared parameters through the standard
  ``rcl_interfaces/srv/GetParameters`` service, asynchronously (never in a control callback),
  and hands a mismatch to the node as one line naming both values; a peer that is not there
  is reported once at WARN;
* :func:`graph_disagreements`: in one process (``bringup --layout composed``) every node's
  values are compared directly.
"""

from __future__ import annotations

import time
from typing import Callable, Dict, List, Optional, Sequence

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros import limits as lim
from hasel_ssm_ros.nodes.common import declare
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python

SHARED: Dict[str, tuple] = {
    'joint_name': (itf.DEFAULT_JOINT_NAME, 'joint name in the messages (the same in every '
                   'node of the joint)', None, None),
    'voltage_max_v': (lim.V_MAX_V, 'voltage bound V_max in V: the supervisor saturates each '
                      'muscle to [V_min, V_max], V_ff and the PI are clipped to [-V_max, '
                      'V_max], the trainer fits the SM over [-V_max, V_max]', 1.0, 1e5),
    'voltage_step_max_v': (lim.DV_MAX_V, 'slew bound dV_max in V per sample (the largest '
                           'change of a muscle voltage from one sample to the next): the '
                           "supervisor's clamp and the PI's conditional integration "
                           '(anti-windup), which must agree', 1e-3, 1e5),
    'sample_period_s': (lim.T_S_S, 'sampling period T_s in s (the joint_states period; the '
                        'scheduler counts samples, the PI integrates over it)', 1e-5, 1.0),
    'muscles': (itf.ANTAGONISTIC, "layout: 'antagonistic' (two muscles and clutches on a "
                "joint) or 'single' (one muscle on a load, no clutch; interfaces.MUSCLES)",
                None, None),
    'tau_eng_s': (lim.TAU_ENG_S, 'clutch engagement wait tau_eng in s: the clutch scheduler '
                  'waits it with both voltages zero after engaging a clutch, the safety '
                  'supervisor gives no voltage to a clutch engaged for less', 0.0, 10.0),
    'tau_cool_s': (lim.TAU_COOL_S, 'cooldown tau_cool in s after a side switch: the clutch '
                   'scheduler starts no switch sooner, the safety supervisor refuses an '
                   "engagement sooner than tau_eng + tau_cool after the other side's", 0.0,
                   100.0),
    'output_unit': ('rad', "unit of the observable s: 'rad' (a joint angle) or 'm' (a "
                    "muscle's stroke; muscles: single only); the model must carry the same",
                    None, None),
}
"""Shared parameter name -> (default, description with the unit, lo, hi); all read-only."""


def declare_shared_limits(node: Node, *names: str) -> Dict[str, object]:
    """
    Declare the shared parameters ``names`` (read-only) and return their values.

    Parameters
    ----------
    node : Node
        The node.
    *names : str
        Keys of :data:`SHARED` this node uses.

    Raises
    ------
    ParameterError
        A start-up value of the wrong type or out of range (one line, see ``declare``).

    """
    out = {}
    for name in names:
        default, description, lo, hi = SHARED[name]
        out[name] = declare(node, name, default, description, lo, hi, read_only=True)
    return out


def declare_layout(node: Node) -> tuple:
    """
    Declare ``muscles`` and ``output_unit`` (read-only) and return them, checked.

    Parameters
    ----------
    node : Node
        The node.

    Returns
    -------
    (str, str)
        ``(muscles, output_unit)``.

    Raises
    ------
    ValueError
        An unknown layout or unit, or ``output_unit: m`` on the antagonistic joint (one
        line, see :func:`hasel_ssm_ros.interfaces.check_layout`).

    """
    values = declare_shared_limits(node, 'muscles', 'output_unit')
    itf.check_layout(values['muscles'], values['output_unit'])
    return values['muscles'], values['output_unit']


def shared_of(node: Node) -> Dict[str, object]:
    """
    Return the shared parameters ``node`` declares, name -> value.

    Parameters
    ----------
    node : Node
        Any node of the package.

    """
    return {n: node.get_parameter(n).value for n in SHARED if node.has_parameter(n)}


def graph_disagreements(nodes: Sequence[Node]) -> List[str]:
    """
    Return one line per shared parameter whose value differs between nodes of one namespace.

    Nodes in different namespaces may drive different joints, so only nodes of the same
    namespace are compared.

    Parameters
    ----------
    nodes : sequence of Node
        The nodes of one process (a composed graph).

    """
    by_ns: Dict[str, List[Node]] = {}
    for n in nodes:
        by_ns.setdefault(n.get_namespace(), []).append(n)
    out = []
    for ns, group in by_ns.items():
        values = [(n.get_fully_qualified_name(), shared_of(n)) for n in group]
        for name in SHARED:
            seen = [(who, v[name]) for who, v in values if name in v]
            if len({repr(v) for _, v in seen}) > 1:
                out.append(f'{name} differs in namespace {ns}: ' + ', '.join(
                    f'{v!r} in {who}' for who, v in seen))
    return out


class PeerLimitsCheck:
    """
    Compare this node's shared parameters with a peer node's (GetParameters, asynchronous).

    Every ``period_s`` (steady clock) it looks whether the peer's ``get_parameters`` service
    is there; each time it appears it asks which of the shared parameters this node declares
    the peer declares too (``list_parameters``: rclpy answers a ``get_parameters`` that names
    one undeclared parameter with no values at all, which would pass for agreement), then
    for their values, and compares them (parameters the peer does not declare are skipped).
    ``on_result`` gets ``None`` when they agree and one line naming both values of each
    difference when they do not.  A peer absent ``wait_s`` after start is reported once at
    WARN; a peer that comes later is still checked.

    Parameters
    ----------
    node : Node
        The node whose values are compared (it must have declared them).
    peer : str
        The peer's node name, resolved in ``node``'s namespace (or absolute, ``/ns/name``).
    on_result : callable
        ``on_result(mismatch: Optional[str])``, called from the executor.
    period_s : float, optional
        Polling period in s.
    wait_s : float, optional
        How long after start a missing peer is reported, in s.

    """

    def __init__(self, node: Node, peer: str, on_result: Callable[[Optional[str]], None],
                 period_s: float = 0.2, wait_s: float = 2.0):
        """Create the client and the polling timer (nothing is sent yet)."""
        self._node = node
        ns = node.get_namespace().rstrip('/')
        self.peer = peer if peer.startswith('/') else f'{ns}/{peer}'
        self._mine = shared_of(node)
        self._on_result = on_result
        self._client = node.create_client(GetParameters, f'{self.peer}/get_parameters')
        self._lister = node.create_client(ListParameters, f'{self.peer}/list_parameters')
        self._asked = []
        self._future = None
        self._was_ready = False
        self._warned = False
        self._t_end = time.monotonic() + wait_s
        self.answers = 0
        """Answers of the peer compared so far."""
        self.mismatch: Optional[str] = None
        """The last comparison's mismatch line, None if they agreed (or none was made)."""
        self._timer = node.create_timer(period_s, self._poll,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _poll(self):
        ready = self._client.service_is_ready()
        if ready and not self._was_ready and self._future is None:
            self._future = self._lister.call_async(ListParameters.Request())
            self._future.add_done_callback(self._on_list)
        elif not ready and not self._warned and self.answers == 0 \
                and time.monotonic() >= self._t_end:
            self._warned = True
            self._node.get_logger().warning(
                f'no {self.peer} in the graph (no get_parameters service): the agreement of '
                f'{", ".join(self._mine)} with it is not checked; going on')
        self._was_ready = ready

    def _result(self, future):
        """Return the service answer, or None after a WARN (asked again on the next poll)."""
        try:
            return future.result()
        except Exception as exc:   # noqa: B902 - a failed call must not kill the node
            self._node.get_logger().warning(f'asking {self.peer} for its limits failed: '
                                            f'{type(exc).__name__}: {exc}')
            self._future = None
            self._was_ready = False
            return None

    def _on_list(self, future):
        answer = self._result(future)
        if answer is None:
            return
        declared = set(answer.result.names)
        self._asked = [name for name in self._mine if name in declared]
        self._future = self._client.call_async(GetParameters.Request(names=self._asked))
        self._future.add_done_callback(self._on_answer)

    def _on_answer(self, future):
        answer = self._result(future)
        if answer is None:
            return
        self._future = None
        values = answer.values
        if len(values) != len(self._asked):      # undeclared since the list: ask again
            self._was_ready = False
            return
        theirs = {name: parameter_value_to_python(v) for name, v in zip(self._asked, values)
                  if v.type != ParameterType.PARAMETER_NOT_SET}
        name = self._node.get_fully_qualified_name()
        diffs = lim.disagreements(self._mine, theirs, name, self.peer)
        self.answers += 1
        if diffs:
            self.mismatch = ('shared limits disagree: ' + '; '.join(diffs)
                             + ' (set them once, in the /**: section of the params file)')
        else:
            self.mismatch = None
            self._node.get_logger().info(
                f'shared limits agree with {self.peer}: ' + ', '.join(
                    f'{k} {v!r}' for k, v in theirs.items()))
        self._on_result(self.mismatch)
