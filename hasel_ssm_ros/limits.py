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
The one definition of the values that several parts of the graph must agree on.

Every default below is used by the core (:class:`~hasel_ssm_ros.control.safety.SafetyLimits`,
the plant, the device protocol, the trainer's core, the benchmarks) and by the nodes, which
declare the shared ones (``joint_name``, ``voltage_max_v``, ``voltage_step_max_v``,
``sample_period_s``) through one helper and read them from the ``/**:`` section of
``config/nodes.yaml``.  The PI feedback's conditional-integration anti-windup only works if its
``V_max`` and ``dV_max`` are the safety supervisor's: :func:`disagreements` names the
differences between two nodes' values.

No rclpy here (lowest layer).
"""

from __future__ import annotations

from typing import List, Mapping

V_MAX_V = 8000.0
"""
Highest muscle voltage ``V_max`` in V: the HV amplifiers' range (dielectric breakdown of the
muscle), the saturation of ``V_ff`` and of the PI, and the range of the device protocol's
voltage fields (doc/protocol.md).
"""

V_MIN_V = 0.0
"""Lowest voltage ``V_min`` of an energised side in V (the driver's minimum; 0 = none)."""

DV_MAX_V = 20.0
"""
Slew bound ``dV_max`` in V per sample (20 V at ``T_s`` = 1 ms: ``S_max`` = 20 kV/s), applied by
the safety supervisor and assumed by the PI's conditional integration.
"""

T_S_S = 1e-3
"""Sampling period ``T_s`` in s of ``joint_states`` and the control loop (1 kHz)."""

RATE_HZ = 1.0 / T_S_S
"""``1 / T_s`` in Hz: the default ``rate_hz`` of joint_sim, reference and excitation."""

TAU_ENG_S = 0.03
"""
Clutch engagement time ``tau_eng`` in s: the clutch scheduler waits it with both voltages at
zero after engaging a clutch, and the safety supervisor gives no voltage to a side whose clutch
(as it commands it) has been engaged for less.
"""

TAU_COOL_S = 0.1
"""
Cooldown ``tau_cool`` in s after a side switch's ramp, before the next switch; the supervisor
refuses an engagement sooner than ``tau_eng + tau_cool`` after the other side's.
"""

MAX_SPEED_RAD_PER_S = 10.0
"""
Fastest the joint moves in rad/s: the safety supervisor's angle-jump check (two samples ``dt``
apart may differ by ``max_angle_step_rad + max_speed_rad_per_s dt``) and the fastest set point
or trajectory ``reference`` takes.
"""

THETA_MIN_RAD = -1.2
"""Lowest admissible joint angle ``theta_min`` in rad (about -69 deg); below it trips."""

THETA_MAX_RAD = 1.2
"""Highest admissible joint angle ``theta_max`` in rad (about +69 deg); above it trips."""

SHARED_PARAMETERS = ('joint_name', 'voltage_max_v', 'voltage_step_max_v', 'sample_period_s',
                     'muscles', 'output_unit')
"""
Node parameters that must be equal in every node of one joint's graph that declares them
(they sit in the ``/**:`` section of ``config/nodes.yaml``).
"""


def disagreements(mine: Mapping[str, object], theirs: Mapping[str, object],
                  mine_label: str = 'here', their_label: str = 'there',
                  names=SHARED_PARAMETERS) -> List[str]:
    """
    Return one ``'name a in <mine_label>, b in <their_label>'`` text per differing parameter.

    Only names present in both mappings are compared (a node declares the shared parameters
    it uses).

    Parameters
    ----------
    mine, theirs : mapping
        Parameter name -> value of two nodes.
    mine_label, their_label : str, optional
        How the two nodes are named in the text.
    names : sequence of str, optional
        The names to compare (default :data:`SHARED_PARAMETERS`).

    """
    out = []
    for name in names:
        if name in mine and name in theirs and mine[name] != theirs[name]:
            out.append(f'{name} {mine[name]!r} in {mine_label}, {theirs[name]!r} in '
                       f'{their_label}')
    return out
