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
Managed (lifecycle) nodes of the package: ``hardware_bridge`` and ``safety_supervisor``.

:class:`ManagedNode` is an ``rclpy.lifecycle.LifecycleNode`` whose transitions go through
:meth:`ManagedNode.transition`: a step that returns a reason is a FAILURE (the node stays in
its state, e.g. unconfigured, and the transition can be asked again), a step that raises is
an ERROR (rclpy then runs ``on_error`` and the node ends unconfigured); both log one line
naming the transition and the cause, and neither kills the node.

``autostart`` (a read-only bool parameter, default true) makes the node configure and activate
itself at the end of its constructor, as a node started alone (``ros2 run``, ``bringup``'s
isolated layout) needs; ``bringup``'s composed layout and the launch file set it false and
drive the transitions themselves.

On SIGINT / SIGTERM (:func:`~hasel_ssm_ros.nodes.common.run`) and when the composed layout
stops, the node goes through its *shutdown* transition (:meth:`ManagedNode.shut_down`) before
its context ends: the safety supervisor publishes the safe state and the hardware bridge
commands the device safe and closes the link.
"""

from typing import Callable, Optional

from hasel_ssm_ros.nodes.common import declare
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
ERROR = TransitionCallbackReturn.ERROR

SHUTDOWN_FROM = ('unconfigured', 'inactive', 'active')
"""The primary states with a *shutdown* transition (to ``finalized``)."""


class ManagedNode(LifecycleNode):
    """A lifecycle node whose transitions report their failures (see the module docstring)."""

    def declare_autostart(self) -> bool:
        """Declare ``autostart``; return it."""
        self._autostart = declare(
            self, 'autostart', True, 'configure and activate at start-up (false: stay '
            'unconfigured until a lifecycle manager, bringup or the launch file, drives the '
            'transitions)', read_only=True)
        return self._autostart

    @property
    def lifecycle_state(self) -> str:
        """Return the label of the current lifecycle state (``unconfigured``, ``active``...)."""
        final = getattr(self, '_final_state', None)
        if final is not None:        # destroyed: rcl's state machine is gone (reading it crashes)
            return final
        return self._state_machine.current_state[1]

    def transition(self, name: str, step: Callable[[], Optional[str]]):
        """
        Run one transition's ``step``; return SUCCESS, FAILURE or ERROR.

        Parameters
        ----------
        name : str
            The transition (``configure``, ``activate``...), for the log line.
        step : callable
            ``step()`` returns None when done, or a one-line reason to refuse (FAILURE); an
            exception is an ERROR.

        """
        try:
            why = step()
        except Exception as exc:   # noqa: B902 - a transition must never kill the node
            self.get_logger().error(f'{name} failed (ERROR, back to unconfigured): '
                                    f'{type(exc).__name__}: {exc}')
            return ERROR
        if why:
            self.get_logger().error(f'{name} failed (FAILURE, state kept): {why}')
            return FAILURE
        self.get_logger().info(f'{name}: done')
        return SUCCESS

    def _LifecycleNodeMixin__on_change_state(self, request, response):
        """
        Answer ``~/change_state``; a transition the current state has not is refused.

        rclpy's own handler lets rcl's error for such a transition (say *activate* while
        unconfigured) escape from the service callback, which ends the spin and the process;
        here it is logged and answered ``success: false``.
        """
        try:
            return super()._LifecycleNodeMixin__on_change_state(request, response)
        except Exception as exc:   # noqa: B902 - a service request must never kill the node
            self.get_logger().error(
                f'change_state refused: transition {request.transition.id} '
                f'{request.transition.label!r} is not possible from {self.lifecycle_state}: '
                f'{str(exc).split(", at ")[0]}')
            response.success = False
            return response

    def shut_down(self) -> bool:
        """
        Run the *shutdown* transition now, if the state has one; return True if it succeeded.

        From ``unconfigured``, ``inactive`` or ``active``, while the node's context lives (its
        ``on_shutdown`` publishes: the supervisor's safe state, the bridge's safe COMMAND).
        Never raises: a failure is logged in one line (the transition's own failures are
        logged by :meth:`transition`, and rclpy then runs ``on_error``, which sends the safe
        state too).  :func:`~hasel_ssm_ros.nodes.common.stop_node` calls it on SIGINT /
        SIGTERM, and the composed layout's ``stop()``.
        """
        try:
            if self.lifecycle_state not in SHUTDOWN_FROM or not self.context.ok():
                return False
            return self.trigger_shutdown() == SUCCESS
        except Exception as exc:   # noqa: B902 - a stopping node must still be destroyed
            self.get_logger().error(f'shutdown failed: {type(exc).__name__}: '
                                    f'{str(exc).split(", at ")[0]}')
            return False

    def destroy_node(self):
        """
        Destroy the node and its lifecycle state machine.

        rclpy's lifecycle node leaves its state machine (which holds the node's handle) to the
        garbage collector: until then the node, with its ``~/transition_event`` publisher,
        stays in the DDS graph after ``destroy_node`` (seen in a test process, minutes later).
        The last state stays readable as :attr:`lifecycle_state`.
        """
        if getattr(self, '_final_state', None) is not None:
            return
        state = self.lifecycle_state
        super().destroy_node()
        self._final_state = state
        self._state_machine.destroy_when_not_in_use()

    def start_up(self) -> bool:
        """Configure and activate now if ``autostart``; return True if the node is active."""
        if not getattr(self, '_autostart', False):
            return False
        if self.trigger_configure() != SUCCESS:
            return False
        return self.trigger_activate() == SUCCESS


def bring_up(node) -> Optional[str]:
    """
    Configure and activate a managed node; return None, or a line naming what failed.

    Parameters
    ----------
    node : ManagedNode
        A node in the unconfigured state (``autostart: false``).

    """
    for name, trigger in (('configure', node.trigger_configure),
                          ('activate', node.trigger_activate)):
        if trigger() != SUCCESS:
            return (f'{node.get_fully_qualified_name()}: {name} failed (the log line above '
                    'names the cause)')
    return None
