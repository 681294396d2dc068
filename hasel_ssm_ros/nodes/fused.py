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
In-process delivery of the control path: the ``fused`` layout of ``bringup``.

rclpy has no intra-process transport: in the ``composed`` layout every control-path message
still goes through DDS (serialised, matched, taken and deserialised by the executor), which
costs one executor event per delivery, 12 per joint sample (see ``bench_rclpy_floor``).  In the
``fused`` layout :class:`~hasel_ssm_ros.bringup.ComposedGraph` gives the process one
:class:`LocalBus`, and every control-path topic that has a publisher IN THE PROCESS is
delivered by a direct call instead:

* a control-path publisher (:func:`~hasel_ssm_ros.nodes.common.control_publisher`) hands each
  message to the bus, which calls every in-process subscription of the topic (the same decoder
  and callback as a DDS delivery: bad messages are refused and counted the same way; as over
  DDS, a subscription hears only publishers of its own message type);
* the message goes out on DDS as well, but only while somebody outside the bus listens
  (``get_subscription_count() > 0``: a recorder, a probe, a bridge in another process): the
  graph stays observable and a plant in another process is still commanded;
* deliveries are breadth-first (a FIFO): a message published from a callback is delivered
  after the message being delivered has reached EVERY subscription of its topic.  So every
  node takes joint sample k before anything computed from sample k reaches it, the causal
  order of the offline pipeline (:mod:`hasel_ssm_ros.control.pipeline`).  One joint sample
  runs the whole chain (feedforward, PI, scheduler, supervisor, plant) inside the plant's
  timer callback.

The rule that comes with it: **a topic published in the process is not subscribed on DDS**,
so another process publishing on it is not heard (a second joint-state source, a test
injecting samples, a rogue ``muscle_request``).  A topic with no publisher in the process (say
``joint_states`` from a plant on another host) keeps its DDS subscription.  A second publisher
on ``muscle_command`` still trips the supervisor: its graph check counts DDS publishers, and
the fused publisher is one.  Use the ``composed`` or ``isolated`` layout where outside
publishers on the control path must be heard.

The decision is made once the graph's nodes exist (:meth:`LocalBus.seal`): subscriptions made
before it wait in the bus; afterwards (a managed node subscribing on *configure*) it is made
at once.  A chain of more than :data:`MAX_CHAIN` messages (a loop in the graph) is cut and
reported.  Nothing here imports rclpy: the bus only calls the node's own methods.
"""

from __future__ import annotations

from collections import deque
from typing import Callable, Dict, List, Optional

MAX_CHAIN = 1000
"""Most messages one delivery chain (one outermost publish, say a joint sample) may carry.

A sample of a joint's graph is about ten; more means a loop (a remapping that feeds
``muscle_command`` back into ``muscle_request``, say) that would otherwise hold the executor,
the supervisor's watchdog included, for ever: the rest of the chain is dropped and reported
(:attr:`LocalBus.on_cut`)."""

_BUSES: Dict[int, 'LocalBus'] = {}


def attach(bus: 'LocalBus', context) -> None:
    """
    Make ``bus`` the local bus of every node created in ``context`` from now on.

    Raises
    ------
    RuntimeError
        ``context`` has a bus already (one fused graph per context: its nodes would
        otherwise make their later subscriptions on the other graph's bus).

    """
    other = _BUSES.get(id(context))
    if other is not None and other.context is context:
        raise RuntimeError('a fused graph runs in this context already: one per context '
                           '(stop it first, or give the new graph a context of its own)')
    bus.context = context
    _BUSES[id(context)] = bus


def detach(bus: 'LocalBus') -> None:
    """Forget ``bus`` (its nodes are destroyed): nothing is delivered through it any more."""
    if _BUSES.get(id(bus.context)) is bus:
        del _BUSES[id(bus.context)]
    bus.clear()


def bus_of(node) -> Optional['LocalBus']:
    """Return the local bus of ``node``'s context, or None (not fused: plain DDS)."""
    if not _BUSES:
        return None
    context = node.context
    bus = _BUSES.get(id(context))
    return bus if bus is not None and bus.context is context else None


class LocalSubscription:
    """
    A control-path subscription of the fused layout: delivered by the bus, or by DDS.

    Attributes
    ----------
    topic : str
        The resolved (fully qualified) topic name.
    dds : rclpy.subscription.Subscription or None
        The DDS subscription, when the topic has no publisher in the process.

    """

    def __init__(self, bus, node, topic, name, msg_type, callback, qos):
        self.bus, self.node, self.topic = bus, node, topic
        self.key = (topic, msg_type)
        self._args = (msg_type, name, callback, qos)
        self.callback = callback
        self.dds = None
        self.removed = False

    def to_dds(self):
        """Subscribe on DDS instead (the topic has no publisher in the process)."""
        if self.dds is None:
            msg_type, name, callback, qos = self._args
            self.dds = self.node.create_subscription(msg_type, name, callback, qos)

    def from_dds(self):
        """Drop the DDS subscription (the topic got a publisher in the process)."""
        if self.dds is not None:
            self.node.destroy_subscription(self.dds)
            self.dds = None

    def get_publisher_count(self) -> int:
        """Return how many publishers reach this subscription (in process, or DDS-matched)."""
        if self.dds is not None:
            return self.dds.get_publisher_count()
        return self.bus.publisher_count(self.topic, self._args[0])

    def destroy(self):
        """Unsubscribe: from the bus and from DDS."""
        self.bus.remove(self)
        self.from_dds()


class FusedPublisher:
    """
    A control-path publisher of the fused layout (wraps the node's rclpy publisher).

    :meth:`publish` hands the message to the bus and, while anybody outside the bus listens,
    to DDS; every other attribute is the wrapped publisher's.
    """

    def __init__(self, bus: 'LocalBus', publisher, topic: str):
        self._bus, self._pub, self.topic = bus, publisher, topic
        self._key = (topic, publisher.msg_type)

    def publish(self, msg):
        """Publish ``msg``: on DDS first (if matched), then to the in-process subscriptions."""
        if self._pub.get_subscription_count():
            self._pub.publish(msg)
        self._bus.deliver(self._key, msg)

    def __getattr__(self, name):
        return getattr(self._pub, name)


class LocalBus:
    """
    The in-process deliveries of one composed process (see the module docstring).

    Attributes
    ----------
    context : rclpy.Context or None
        The context whose nodes use the bus (:func:`attach`).
    delivered : int
        Messages delivered by a direct call so far (one per subscription reached).
    n_cut : int
        Delivery chains cut at :data:`MAX_CHAIN` messages (a loop in the graph).
    on_cut : callable or None
        ``on_cut(topics, n)`` after a chain was cut: the topics of its last message and of
        those still queued, and how many it carried (the composed graph logs it as an error).

    """

    def __init__(self):
        self.context = None
        self.delivered = 0
        self.n_cut = 0
        self.on_cut = None
        # keyed by (resolved topic, message type): as in DDS, a subscription hears only the
        # publishers of its own type on the topic
        self._subs: Dict[tuple, List[LocalSubscription]] = {}
        self._published: Dict[tuple, int] = {}     # key -> publishers in the process
        self._sealed = False
        self._queue = deque()
        self._draining = False

    # ------------------------------------------------------------------ graph
    def publisher(self, publisher) -> FusedPublisher:
        """Wrap the rclpy ``publisher``: its topic is from now on delivered in process."""
        topic = publisher.topic_name
        key = (topic, publisher.msg_type)
        self._published[key] = self._published.get(key, 0) + 1
        if self._sealed:
            for sub in self._subs.get(key, ()):
                sub.from_dds()
        return FusedPublisher(self, publisher, topic)

    def subscribe(self, node, name: str, msg_type, callback: Callable, qos) -> LocalSubscription:
        """
        Subscribe ``callback(msg)`` to the control-path topic ``name`` of ``node``.

        Delivered by the bus if the topic has a publisher in the process, else by DDS (decided
        at :meth:`seal`, or at once after it).
        """
        topic = node.resolve_topic_name(name)
        sub = LocalSubscription(self, node, topic, name, msg_type, callback, qos)
        # copy on write: a delivery iterates the list it found, untouched by (un)subscribing
        self._subs[sub.key] = self._subs.get(sub.key, []) + [sub]
        if self._sealed and sub.key not in self._published:
            sub.to_dds()
        return sub

    def seal(self):
        """Decide every subscription made so far: in process, or DDS (no publisher here)."""
        self._sealed = True
        for key, subs in self._subs.items():
            if key not in self._published:
                for sub in subs:
                    sub.to_dds()

    def routes(self) -> Dict[str, List[str]]:
        """
        Return ``{'local': [...], 'dds': [...]}``: the subscribed topics, by route.

        Resolved names: those delivered in process, and those left to DDS (no publisher in
        the process).
        """
        subscribed = [k for k, subs in self._subs.items() if subs]
        return {'local': sorted({k[0] for k in subscribed if k in self._published}),
                'dds': sorted({k[0] for k in subscribed if k not in self._published})}

    def publisher_count(self, topic: str, msg_type=None) -> int:
        """Return how many publishers here publish ``topic`` (a resolved name) as ``msg_type``."""
        return self._published.get((topic, msg_type), 0)

    def remove(self, sub: LocalSubscription):
        """Forget ``sub`` (nothing more is delivered to it)."""
        sub.removed = True
        subs = self._subs.get(sub.key, [])
        if sub in subs:
            self._subs[sub.key] = [s for s in subs if s is not sub]

    def clear(self):
        """Forget every subscription and queued message."""
        self._subs.clear()
        self._queue.clear()

    # ------------------------------------------------------------------ delivery
    def deliver(self, key: tuple, msg):
        """
        Call every in-process subscription of ``key`` (topic, type) with ``msg``, breadth-first.

        Called from a callback (a publish while delivering), the message is queued behind
        the ones being delivered and this returns at once; the outermost call delivers them
        all, at most :data:`MAX_CHAIN` of them.  An exception from a callback propagates (as
        from an executor's callback) and the queue is dropped.
        """
        self._queue.append((key, msg))
        if self._draining:
            return
        self._draining = True
        carried = 0
        try:
            queue = self._queue
            while queue:
                if carried == MAX_CHAIN:
                    self._cut(carried, key)
                    break
                carried += 1
                key, msg = queue.popleft()
                subs = self._subs.get(key)
                if not subs:
                    continue
                for sub in subs:
                    if sub.dds is None and not sub.removed:
                        self.delivered += 1
                        sub.callback(msg)
        except BaseException:
            self._queue.clear()
            raise
        finally:
            self._draining = False

    def _cut(self, carried: int, last: tuple):
        topics = sorted({last[0]} | {k[0] for k, _ in self._queue})
        self._queue.clear()
        self.n_cut += 1
        if self.on_cut is not None:
            self.on_cut(topics, carried)
