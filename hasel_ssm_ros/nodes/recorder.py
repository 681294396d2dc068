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
``recorder``: writes rosbag2 bags of chosen topics, for machines without ``ros2 bag``.

mcap (default) or sqlite3, metadata version 9 as Jazzy's ``ros2 bag record`` writes it.  The
control-path topics (all ``sensor_msgs/JointState``) are taken as raw CDR and written
unchanged, stamped with the reception time; the message count per topic in ``metadata.yaml``
is exactly what was received.  With ``controller_state`` (default on) it also writes one
``hasel_ssm_ros/msg/ControllerState`` record (``msg_defs/ControllerState.msg``) per
``muscle_command``, joining the messages that carry the same joint-state stamp.  SIGINT
closes the bag cleanly (metadata written); the bag opens and reads to its last message.
Its subscriptions are reliable with a deep queue (``queue_depth``, 1000 by default: one
second at 1 kHz), so a stalled write loses nothing (``bench_recorder`` measures it).
"""

from collections import OrderedDict

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.io.bags import BagError, BagWriter, controller_state
from hasel_ssm_ros.nodes.common import (control_qos, declare, ParamGuard, remember_by_stamp,
                                        run)
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

DEFAULT_TOPICS = [itf.TOPIC_JOINT_STATES, itf.TOPIC_REFERENCE, itf.TOPIC_FEEDFORWARD,
                  itf.TOPIC_FEEDBACK, itf.TOPIC_EXCITATION, itf.TOPIC_MUSCLE_REQUEST,
                  itf.TOPIC_MUSCLE_COMMAND]
"""Recorded by default: every control-path topic."""

_JOIN = (itf.TOPIC_JOINT_STATES, itf.TOPIC_FEEDFORWARD, itf.TOPIC_FEEDBACK,
         itf.TOPIC_REFERENCE)


class Recorder(Node):
    """The recorder node (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters, open the bag and subscribe."""
        super().__init__('recorder', **kwargs)
        path = declare(self, 'bag', '', 'output bag folder (must not exist)', read_only=True)
        storage = declare(self, 'storage', 'mcap', "'mcap' or 'sqlite3'", read_only=True)
        topics = declare(self, 'topics', list(DEFAULT_TOPICS), 'topics to record '
                         '(sensor_msgs/JointState), relative names resolve in the namespace',
                         read_only=True)
        self.with_state = declare(self, 'controller_state', True, 'also write one '
                                  'ControllerState record per muscle_command', read_only=True)
        self.mode = declare(self, 'mode', '', 'mode string stored in the ControllerState '
                            'records', read_only=True)
        depth = declare(self, 'queue_depth', 1000, 'subscription queue depth (reliable, keep '
                        'last): messages buffered while a write stalls, 1 s at 1 kHz',
                        1, 1000000, read_only=True)
        ParamGuard(self)                  # every parameter is read-only; use_sim_time too
        qos = control_qos(depth)
        if not path:
            raise ValueError('parameter bag (the output folder) is required')
        self.bag = BagWriter(path, storage)
        self.bag.__enter__()
        self.received = {}
        self._latest = {t: OrderedDict() for t in _JOIN}
        self._names = {}
        for topic in topics:
            name = self.resolve_topic_name(topic)
            self.bag.add_topic(name, itf.JOINT_STATE_TYPE)
            self.received[name] = 0
            self._names[topic] = name
            self.create_subscription(JointState, topic,
                                     lambda data, t=topic, n=name: self._on_raw(t, n, data),
                                     qos, raw=True)
        self._state_topic = None
        if self.with_state:
            self._state_topic = self.resolve_topic_name(itf.TOPIC_CONTROLLER_STATE)
            self.bag.add_topic(self._state_topic, itf.CONTROLLER_STATE_TYPE)
            self.received[self._state_topic] = 0
        self._closed = False

    def _on_raw(self, topic, name, data):
        now = self.get_clock().now().nanoseconds
        self.bag.write_raw(name, now, data)
        self.received[name] += 1
        if self._state_topic is None:
            return
        if topic in _JOIN:
            msg = deserialize_message(data, JointState)
            remember_by_stamp(self._latest[topic], msg.header.stamp, msg, 200)
        elif topic == itf.TOPIC_MUSCLE_COMMAND:
            self._write_state(now, deserialize_message(data, JointState))

    def _write_state(self, now, cmd):
        key = itf.stamp_to_ns(cmd.header.stamp.sec, cmd.header.stamp.nanosec)
        js = self._latest[itf.TOPIC_JOINT_STATES].get(key)
        if js is None or len(cmd.effort) != 2 or len(cmd.position) != 2:
            return
        ff = self._latest[itf.TOPIC_FEEDFORWARD].get(key)
        fb = self._latest[itf.TOPIC_FEEDBACK].get(key)
        refs = self._latest[itf.TOPIC_REFERENCE]
        if ff is not None:
            theta_d = ff.position[0]
        elif refs:
            theta_d = next(reversed(refs.values())).position[0]
        else:
            theta_d = float('nan')
        rec = controller_state(
            now, key, theta_d_rad=theta_d, theta_rad=js.position[0],
            theta_filtered_rad=fb.position[0] if fb is not None else float('nan'),
            v_ff_v=ff.effort[0] if ff is not None else 0.0,
            v_fb_v=fb.effort[0] if fb is not None else 0.0,
            v_right_v=cmd.effort[0], v_left_v=cmd.effort[1],
            clutch_right=int(cmd.position[0]), clutch_left=int(cmd.position[1]),
            mode=self.mode)
        self.bag.write(self._state_topic, now, rec)
        self.received[self._state_topic] += 1

    def close(self):
        """Close the bag (write metadata.yaml); idempotent."""
        if not self._closed:
            self._closed = True
            self.bag.__exit__(None, None, None)

    def destroy_node(self):
        """Close the bag, then destroy the node."""
        self.close()
        return super().destroy_node()


def main(args=None):
    """Run the ``recorder`` node."""
    try:
        return run(Recorder, args)
    except BagError as exc:
        print(f'recorder: {exc}')
        return 2


if __name__ == '__main__':
    raise SystemExit(main())
