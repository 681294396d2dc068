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
The high-voltage amplifier's effects on a HASEL muscle, shared by the simulated plants.

Three effects of a real rig that the ideal voltage source of the pouch equations lacks:

**Current limit.**  Compact high-voltage supplies for HASELs (DC-DC converter modules of
0.5-4 W at 8-10 kV) deliver 0.1-1 mA.  The charging current of the whole muscle (its ``N``
pouches in parallel) cannot exceed ``I_max``; the supply's own bleed takes its share first,
so per pouch ``dQ/dt <= (I_max - V / R_bleed) / N``.

**Source-only discharge.**  Such supplies source current but sink none: a muscle whose
command falls discharges only through the supply's bleed resistor ``R_bleed`` (in series with
the pouch's own ``R``), per pouch with the time constant ``(R + N R_bleed) C``, i.e. the
whole muscle with about ``R_bleed C_muscle``, much slower than it charges.  The charge falls
no faster than an ideal (sinking) amplifier would take it down either: per pouch
``Q >= max(Q_ideal, Q_bleed)``.

**Voltage-domain hysteresis.**  A play (backlash) operator of half-width ``w`` on the
voltage that charges the pouches: the effective voltage follows the amplifier output only
once it is more than ``w`` away, so a rising and a falling command give branches ``2 w``
apart.  It is phenomenological, the building block of the Prandtl-Ishlinskii models used
for the rate-independent hysteresis of electrostatic soft actuators (dielectric charging of
film and liquid, electrode friction); its size is uncertain.  The effective voltage never
goes below 0 V, so after a full release it keeps at most ``w`` (a remanent charge below the
zipping threshold).

Pure-Python floats, for every integration substep of a plant.  The joint
(:class:`~hasel_ssm_ros.plant.joint.AntagonisticJoint`) inlines the same arithmetic in its
hot path (a function call per substep costs it about a third of its speed); these functions
are the reference its behaviour is tested against.
"""

import math


def play_V(v_in_V: float, state_V: float, half_width_V: float) -> float:
    """
    Return the output of a play operator of half-width ``half_width_V`` in V.

    Parameters
    ----------
    v_in_V : float
        Input voltage in V (the amplifier output).
    state_V : float
        The operator's present output in V.
    half_width_V : float
        Half-width ``w`` of the play in V (0 passes the input through).

    Returns
    -------
    float
        New output in V: ``state`` while ``|v_in - state| <= w``, else ``v_in -+ w``;
        never below 0 V.

    """
    if v_in_V > state_V + half_width_V:
        state_V = v_in_V - half_width_V
    elif v_in_V < state_V - half_width_V:
        state_V = v_in_V + half_width_V
    return state_V if state_V > 0.0 else 0.0


def charge_step_C(Q_C: float, C_F: float, V_V: float, R_ohm: float, h_s: float,
                  dQ_max_C: float, R_bleed_pouch_ohm: float) -> float:
    """
    Advance one pouch's charge ``h_s`` s towards ``C V`` through ``R`` with a real amplifier.

    The ideal step is the exact solution of ``Q' = (V - Q / C) / R`` with ``C`` frozen.  While
    charging it is capped at ``dQ_max_C`` (the current limit over the step); while
    discharging with a source-only amplifier the charge falls no faster than through the
    bleed, ``Q exp(-h / ((R + R_bleed_pouch) C))``.

    Parameters
    ----------
    Q_C : float
        Present charge of the pouch in C.
    C_F : float
        Its present capacitance in F.
    V_V : float
        Voltage driving it in V (held over the step).
    R_ohm : float
        Its series resistance in ohm.
    h_s : float
        Step in s.
    dQ_max_C : float
        Largest charge increase over the step in C (``I_max h / N`` less the bleed's share;
        ``math.inf`` for no current limit).
    R_bleed_pouch_ohm : float
        The bleed resistance seen by one pouch, ``N R_bleed``, in ohm (0: an amplifier that
        sinks current, no discharge limit).

    Returns
    -------
    float
        The charge after the step in C.

    """
    cv = C_F * V_V
    q = cv + (Q_C - cv) * math.exp(-h_s / (R_ohm * C_F))
    if q > Q_C:
        if q - Q_C > dQ_max_C:
            q = Q_C + (dQ_max_C if dQ_max_C > 0.0 else 0.0)
    elif R_bleed_pouch_ohm > 0.0:
        q_bleed = Q_C * math.exp(-h_s / ((R_ohm + R_bleed_pouch_ohm) * C_F))
        if q_bleed > q:
            q = q_bleed
    return q


def charge_limit_C(I_max_A: float, V_V: float, R_bleed_ohm: float, n_pouches: float,
                   h_s: float) -> float:
    """
    Return the largest charge increase of one pouch over ``h_s`` s in C (the current limit).

    Parameters
    ----------
    I_max_A : float
        The amplifier's output current limit in A (0: no limit, ``math.inf`` returned).
    V_V : float
        Its output voltage in V (the bleed draws ``V / R_bleed`` of ``I_max`` first).
    R_bleed_ohm : float
        The amplifier's bleed resistance in ohm (0: none).
    n_pouches : float
        Pouches of the muscle, charged in parallel.
    h_s : float
        Step in s.

    """
    if I_max_A <= 0.0:
        return math.inf
    avail = I_max_A - (V_V / R_bleed_ohm if R_bleed_ohm > 0.0 else 0.0)
    return (avail if avail > 0.0 else 0.0) * h_s / n_pouches
