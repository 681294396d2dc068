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
``excitation``: the random, slowly varying forcing for forced-response recordings.

``program: protocol`` (the default) is the recording recipe that makes every model type
learnable (:func:`~hasel_ssm_ros.model.excitation.recording_protocol`, doc/recording.md):
from rest, a rising staircase of slow holds (including two below the zipping threshold), cosine
cycles of three amplitudes (the hysteresis loops), then the random forcing for the rest of
``duration_s``; on the joint, the holds and cycles on the right side, then the left.
``program: random`` is the random forcing alone.  The random forcing is a seeded PCHIP
voltage ``u(t)`` in ``[-amplitude_v, amplitude_v]`` (signed: > 0 right muscle, < 0 left;
``[0, amplitude_v]`` with ``muscles: single``;
:func:`~hasel_ssm_ros.model.excitation.random_excitation`) with knots every
``knot_spacing_s``, or, when ``target_rho > 0``, with the knot spacing chosen so that the
signal's normalised rate, its time mean removed, equals ``target_rho * decay_rate_per_s`` (the
slowness measure rho against an autonomous decay of that rate; :func:`excitation_for_rate`).
Published on ``excitation`` (``hasel_ssm_interfaces/Excitation``: ``joint_name``, ``u_v``
in V) once per ``joint_states`` sample of its joint (other names, other
lengths or a non-finite angle: ignored and counted), stamped with that sample's stamp (it takes
the feedforward/feedback place on the control path); the clutch scheduler in ``open_loop`` mode
turns it into side voltages.
"""

from hasel_ssm_interfaces.msg import Excitation as ExcitationMsg
from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros.limits import RATE_HZ, V_MAX_V
from hasel_ssm_ros.model.excitation import (excitation_for_rate, MIN_PROTOCOL_S,
                                            random_excitation, recording_protocol)
from hasel_ssm_ros.nodes.common import (control_publisher, declare, excitation, ParamGuard,
                                        RejectCounter, run, subscribe)
from hasel_ssm_ros.nodes.realtime import declare_realtime
from hasel_ssm_ros.nodes.shared_limits import declare_layout, declare_shared_limits
from rclpy.node import Node


PROGRAMS = ('protocol', 'random')
"""Values of the ``program`` parameter."""


class Excitation(Node):
    """The excitation source (see the module docstring)."""

    def __init__(self, **kwargs):
        """Declare the parameters and build the signal."""
        super().__init__('excitation', **kwargs)
        declare_realtime(self)   # realtime_priority, lock_memory
        self.joint_name = declare_shared_limits(self, 'joint_name')['joint_name']
        self.muscles, _ = declare_layout(self)
        rate = declare(self, 'rate_hz', RATE_HZ, 'sample rate of the signal in Hz (the '
                       'joint_states rate)', 1.0, 5000.0, read_only=True)
        duration = declare(self, 'duration_s', 90.0, 'signal length in s (then 0 V)', 0.01,
                           1e5, read_only=True)
        amp = declare(self, 'amplitude_v', V_MAX_V, 'amplitude A in V: the signal spans [-A, A] '
                      'on the antagonistic joint, [0, A] for a single muscle', 0.0, 1e4,
                      read_only=True)
        seed = declare(self, 'seed', 0, 'seed of the random knots', 0, 2 ** 31 - 1,
                       read_only=True)
        knots = declare(self, 'knot_spacing_s', 2.0, 'knot spacing in s of the random forcing '
                        '(if target_rho = 0)',
                        0.01, 1e4, read_only=True)
        rho = declare(self, 'target_rho', 0.0, 'slowness rho of the forcing (its time mean '
                      'removed) against a decay of rate decay_rate_per_s (0 = use '
                      'knot_spacing_s)', 0.0, 10.0,
                      read_only=True)
        decay = declare(self, 'decay_rate_per_s', 5.6, "normalised rate of the joint's "
                        'autonomous decay in 1/s (5.6 for the simulated joint)', 1e-3, 1e4,
                        read_only=True)
        program = declare(self, 'program', 'protocol', 'protocol: slow holds (two below the '
                          'zipping threshold), cycles of three amplitudes, then the random '
                          'forcing (the recipe of doc/recording.md); random: the random '
                          'forcing alone', read_only=True)
        if program not in PROGRAMS:
            raise ValueError(f'parameter program: {program!r} is refused: one of '
                             f'{list(PROGRAMS)}')
        if program == 'protocol' and duration < MIN_PROTOCOL_S:
            raise ValueError(f'parameter duration_s: {duration:g} s is too short for program '
                             f'protocol (at least {MIN_PROTOCOL_S:g} s; the recipe asks for '
                             'minutes)')
        ParamGuard(self)                  # every parameter is read-only; use_sim_time too
        dt = 1.0 / rate
        lo = 0.0 if self.muscles == itf.SINGLE else -amp
        if amp == 0.0:
            u = [0.0] * (int(round(duration * rate)) + 1)
        else:
            if rho > 0.0:
                t, u, knots = excitation_for_rate(duration, dt, lo, amp, rho * decay, seed=seed,
                                                  u_start=0.0)
            else:
                t, u = random_excitation(duration, dt, lo, amp, knots, seed=seed, u_start=0.0)
            if program == 'protocol':
                try:
                    t, u = recording_protocol(duration, dt, lo, amp, knots, seed)
                except ValueError as exc:   # e.g. a rate below the protocol's 100 Hz
                    raise ValueError(f'parameter program: protocol: {exc} (or set program: '
                                     'random)') from None
            u = u.tolist()
        self.program = program
        self.u = u
        self.k = 0
        self.finished = False
        self.pub = control_publisher(self, ExcitationMsg, itf.TOPIC_EXCITATION)
        self.reject = RejectCounter(self)
        subscribe(self, itf.TOPIC_JOINT_STATES,
                  lambda m: itf.decode_joint_state(m, self.joint_name), self._on_joint,
                  self.reject)

    def _on_joint(self, theta, stamp):
        if self.k < len(self.u):
            u = self.u[self.k]
            self.k += 1
        else:
            u = 0.0
            self.finished = True
        self.pub.publish(excitation(stamp, self.joint_name, u))


def main(args=None):
    """Run the ``excitation`` node."""
    return run(Excitation, args)


if __name__ == '__main__':
    raise SystemExit(main())
