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
``reference``: plays a desired joint-angle trajectory ``theta_d`` (rad) on ``reference``.

The trajectory (randomized as in the paper, calibration, sine, steps, or a CSV file; see
:func:`~hasel_ssm_ros.control.references.reference_signal`) is precomputed at start-up and
played against the node clock (``use_sim_time`` respected) from the first tick; after
``duration_s`` the last value is held (or the trajectory repeats with ``loop``).
"""

import math

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.control.references import KINDS, reference_signal
from hasel_ssm_ros.limits import RATE_HZ
from hasel_ssm_ros.nodes.common import CONTROL_PUBLISHER_QOS, declare, joint_state, ParamGuard, run
from hasel_ssm_ros.nodes.shared_limits import declare_layout, declare_shared_limits
from rclpy.node import Node
from sensor_msgs.msg import JointState


class Reference(Node):
    """The reference player (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters, build the trajectory, start the timer."""
        super().__init__('reference', **kwargs)
        self.joint_name = declare_shared_limits(self, 'joint_name')['joint_name']
        self.muscles, self.output_unit = declare_layout(self)
        self.rate_hz = declare(self, 'rate_hz', RATE_HZ, 'publishing rate in Hz', 1.0, 5000.0,
                               read_only=True)
        kind = declare(self, 'kind', 'random', f'trajectory family, one of {list(KINDS)}',
                       read_only=True)
        duration = declare(self, 'duration_s', 60.0, 'trajectory length in s', 0.01, 1e5,
                           read_only=True)
        amplitude = declare(self, 'amplitude_rad', math.radians(30.0),
                            'amplitude in rad', 0.0, 1.5, read_only=True)
        seed = declare(self, 'seed', 0, 'seed of the random families', 0, 2 ** 31 - 1,
                       read_only=True)
        knots = declare(self, 'knot_spacing_s', 2.5, 'knot spacing of random/calibration in s',
                        0.01, 1e4, read_only=True)
        freq = declare(self, 'frequency_hz', 0.2, 'sine frequency in Hz', 1e-4, 100.0,
                       read_only=True)
        step = declare(self, 'step_period_s', 3.0, 'level duration of steps in s', 0.01, 1e4,
                       read_only=True)
        csv = declare(self, 'csv_file', '', 'CSV of "t_s, theta_rad" rows for kind=csv',
                      read_only=True)
        self.loop = declare(self, 'loop', False, 'repeat the trajectory instead of holding '
                            'its last value')
        self.theta_d = reference_signal(kind, duration, 1.0 / self.rate_hz, amplitude, seed,
                                        knots, freq, step, csv).tolist()
        self.pub = self.create_publisher(JointState, itf.TOPIC_REFERENCE, CONTROL_PUBLISHER_QOS)
        self._t0 = None
        self.finished = False
        self.timer = self.create_timer(1.0 / self.rate_hz, self.tick)
        ParamGuard(self, lambda values: None, self._apply)

    def _apply(self, values, changed):
        self.loop = bool(values['loop'])

    def tick(self):
        """Publish the reference sample for the present time."""
        now = self.get_clock().now()
        if self._t0 is None:
            self._t0 = now
        k = int(round((now - self._t0).nanoseconds * 1e-9 * self.rate_hz))
        n = len(self.theta_d)
        if k >= n:
            self.finished = True
            k = k % n if self.loop else n - 1
        self.pub.publish(joint_state(now.to_msg(), [self.joint_name], [self.theta_d[k]]))


def main(args=None):
    """Run the ``reference`` node."""
    return run(Reference, args)


if __name__ == '__main__':
    raise SystemExit(main())
