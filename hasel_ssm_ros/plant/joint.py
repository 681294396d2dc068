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
Antagonistic HASEL-clutch joint (paper Fig. 1b and Fig. HASEL_experiments c; Kazemipour 2024).

A rigid link hangs from a pin joint.  Two N-pouch HASEL muscles (the model of
:mod:`hasel_ssm_ros.plant.hasel`, one per side) pull on tendons wrapped on a pulley of radius
``r``; each tendon passes through an electrostatic clutch.  The right muscle raises the joint
angle ``theta`` (rad, REP 103 sign), the left one lowers it.

Per side ``j`` (``sigma_R = +1``, ``sigma_L = -1``), with identical pouches of stroke ``x``
(m) and charge ``Q`` (C)::

    c x'  = 1/2 Q^2 C_x(x) / C(x)^2 - k x - F_pre - F_j        (massless pouches)
    Q'    = (V_j - Q / C(x)) / R                                 (RC charging)
    F_j   = k_t * (N x - sigma_j r theta - d_j),  0 <= F_j <= e_j F_hold
    e_j'  = (D_j - e_j) / tau_c                                  (clutch engagement)

``F_pre`` is the muscle's pretension spring (it keeps the pouch stack taut and sets the
zipping threshold ``sqrt(2 F_pre / C_x(0))``), ``F_j`` the force the clutch transmits
from the muscle to the tendon (tendon stiffness ``k_t``), ``d_j`` the slip offset of the
tendon in the clutch and ``D_j`` in {0, 1} the clutch's digital output.  An engaged clutch
(``e = 1``) holds up to ``F_hold``; beyond it the tendon slips (``d_j`` moves).  A released
clutch (``e = 0``) lets the tendon slide freely (``F_j = 0``, ``d_j`` follows).  The tendon
can pull but not push (``F_j >= 0``); an engaged clutch keeps a slack tendon's ``d_j``.  The link::

    I theta'' = r (F_R - F_L) - b theta' - k_theta theta - m g l sin(theta)
                - tau_c tanh(theta' / omega_s)

with hard stops at ``+-theta_stop``.  Two memory effects make the angle depend on the
history and not only on the present voltage, as on the real rig: the Coulomb friction
``tau_c`` (a hysteresis loop of width ``~2 tau_c / k`` around the static map) and the
clutch offset ``d_j`` (a clutch engaged while the link is away from rest keeps that offset).
The commands reach the plant through a transport delay of a few samples, and each muscle
voltage ``V_j`` is the output of a first-order high-voltage amplifier with a current limit
that sources but does not sink current (a falling command discharges the muscle through the
amplifier's bleed resistor only, slowly), seen by the pouches through a play operator (the
voltage-domain hysteresis; :mod:`hasel_ssm_ros.plant.amplifier`); the encoder is a 12-bit
magnetic encoder (Gaussian noise, then quantisation).  Delay, amplifier and encoder are
what limit feedback gains on a real rig.

Deviation from the isolated actuator of the paper: the pouches carry the tendon force and
the pretension instead of a hanging payload, and their inertia is neglected (a few grams of
film and liquid against the link's reflected inertia ``I / r^2`` of several kg).  The
pouches of one muscle are identical (``pouch_spread`` must be 0); plant-to-plant variation
comes from :meth:`JointParams.variant`, which perturbs the two muscles independently.

Integration: every sample ``T_s`` is split into ``substeps`` equal steps; the pouch stroke
is advanced linearly implicitly (stiff tendon-pouch mode ``N k_t / c``), the charge with the
exact exponential of its linear equation, the clutch engagement exactly, and the link
semi-implicitly (implicit in the damping and friction).  Pure-Python float arithmetic on the
lookup tables of :class:`~hasel_ssm_ros.plant.hasel.HaselActuator`.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, fields, replace
import math
from typing import Optional

from hasel_ssm_ros.limits import T_S_S
from hasel_ssm_ros.plant.base import GaussianNoise, sampled_input
from hasel_ssm_ros.plant.hasel import HaselActuator, HaselParams
import numpy as np

JOINT_MUSCLE = HaselParams(n_pouches=15, L_p_m=9.9e-3, L_e_m=4.9e-3, w_m=90e-3, t_m=15e-6,
                           eps_r=3.15, alpha0_rad=0.7, load_kg=0.155, k_N_per_m=458.0,
                           c_N_s_per_m=60.0, R_ohm=5.6e7, C_par_F=10e-12)
"""
The joint's muscle: the package's earlier 15-pouch HASEL defaults, pinned here.

:class:`~hasel_ssm_ros.plant.hasel.HaselParams` now defaults to the calibrated 14-pouch
Peano-HASEL (``config/peano_hasel_14.yaml``), whose RC time constant is about ten times
slower.  The joint keeps the muscle its controllers, tests and benchmarks are tuned to (free
fill ``alpha0 = 0.7`` rad, the paper's ``k`` and ``R`` taken per pouch); moving the joint to
the calibrated actuator is left for a later issue.
"""

RIGHT = 1
"""Side index value of the right muscle (raises ``theta``)."""
LEFT = -1
"""Side index value of the left muscle (lowers ``theta``)."""


@dataclass(frozen=True)
class JointParams:
    """
    Physical parameters of the antagonistic joint (SI units in every name).

    The defaults describe a plausible version of the paper's rig (8 kV muscles of 15
    pouches, a joint range of about +-40 deg at 8 kV); the reasoning is given per field.

    Attributes
    ----------
    muscle_right, muscle_left : HaselParams
        The two muscles (default: :data:`JOINT_MUSCLE`, the earlier 15-pouch actuator, not
        the ``HaselParams()`` defaults).  Their ``load_kg`` is not used here (the pouches are
        loaded by ``muscle_preload_N`` and the tendon).
    muscle_preload_N : float
        Pretension of each muscle's return spring (0.5 N).  Keeps the stack taut and gives a
        zipping threshold ``sqrt(2 F_pre / C_x(0))`` of about 1.9 kV, i.e. the voltage dead
        band of a real HASEL.
    pulley_radius_m : float
        Tendon pulley radius ``r`` (12 mm): 15 pouches contract ~10 mm at 8 kV under the
        joint's load, i.e. ~45 deg of rotation.
    tendon_stiffness_N_per_m : float
        Series stiffness ``k_t`` of tendon, clutch films and attachments (2 kN/m; a braided
        line alone is stiffer, the clutch film is the compliant part).
    clutch_hold_force_N : float
        Holding force ``F_hold`` of an engaged clutch (20 N; electroadhesive clutches of a few
        cm^2 hold tens of N, Kazemipour 2024), about twice the muscles' blocked force at 8 kV.
    tendon_return_force_N : float
        Pull of the light spring that keeps each tendon taut on the joint side (0.1 N): a
        slack tendon is pulled through its clutch while the clutch holds less than this,
        so a released side never accumulates slack.  It acts on both sides alike, so its
        torques cancel and it is not part of the link equation.
    clutch_engage_time_s : float
        Time constant of engagement (8 ms; electroadhesion builds up in a few ms).  The
        scheduler's ``tau_eng`` should cover a few of these.
    clutch_release_time_s : float
        Time constant of release (15 ms; residual charge decays more slowly).
    payload_kg : float
        Mass at the end of the hanging forearm (30 g).
    payload_arm_m : float
        Distance of the payload from the pivot (0.10 m); gravity ``m g l sin(theta)``
        returns the unactuated link to ``theta = 0``.
    link_inertia_kg_m2 : float
        Inertia of the link itself about the pivot (1e-4 kg m^2); the payload adds
        ``m l^2`` = 3e-4.
    joint_damping_N_m_s_per_rad : float
        Viscous damping ``b`` of bearing and soft tissue (6e-3 N m s/rad: damping ratio about
        0.75 for the gravity pendulum, :attr:`damping_ratio`, i.e. a settling time of
        ~0.15 s).  **Uncertain**: the paper gives no value, and a link on ball bearings with
        little soft tissue is far less damped; :meth:`with_damping_ratio` (e.g. 0.1, the
        lightly damped variant ``bench_control --plant lightly_damped``) sets it from a
        damping ratio.  The muscles add damping of their own through the tendons.
    joint_stiffness_N_m_per_rad : float
        Passive elastic stiffness ``k_theta`` of the joint (0.01 N m/rad).
    joint_friction_N_m : float
        Coulomb friction ``tau_c`` (1.5e-3 N m, ~4 % of the gravity torque at 40 deg); the
        hysteresis a static map cannot capture.
    friction_velocity_rad_per_s : float
        Velocity scale ``omega_s`` of the smoothed friction (0.02 rad/s).
    theta_stop_rad : float
        Hard stops at ``+-theta_stop`` (1.4 rad = 80 deg).
    amplifier_time_constant_s : float
        First-order time constant of each high-voltage amplifier driving its muscle's
        capacitive load (10 ms: compact HV supplies for HASELs reach 8 kV in a few tens of
        ms).  The muscle voltage ``V_j`` above is the amplifier output, not the command.
    command_delay_samples : int
        Transport delay of the command (voltages and clutch outputs) in samples, from the
        controller through the DAQ link to the amplifiers (2 samples = 2 ms; 0 disables).
    encoder_counts_per_rev : int
        Encoder resolution (4096: a 12-bit magnetic encoder, 0.088 deg per count).
    encoder_noise_rad : float
        Standard deviation of the encoder noise before quantisation (5e-4 rad = 0.03 deg).
    g_m_per_s2 : float
        Gravitational acceleration.
    T_s_s : float
        Output sampling period (1 ms, the paper's 1 kHz control loop).
    substeps : int
        Integration substeps per sample (2).
    amplifier_current_limit_A : float
        Output current limit ``I_max`` of each muscle's amplifier (0.25 mA, i.e. a 2 W
        module at 8 kV; compact HV supplies for HASELs deliver 0.1-1 mA): the charging
        current of the muscle's pouches together, bleed included, never exceeds it
        (:mod:`hasel_ssm_ros.plant.amplifier`).  It takes ~80 ms to charge the fully zipped
        muscle (2.4 nF) to 8 kV; under the command slew bound of 20 V per sample it seldom
        binds.  0 disables it.
    amplifier_bleed_resistance_ohm : float
        Bleed resistor ``R_bleed`` across each amplifier's output (200 MOhm: 0.3 W at 8 kV).
        The amplifiers are source-only: they do not sink current, so a muscle whose command
        falls discharges only through the bleed, with a time constant ``R_bleed C`` of
        30 ms (unzipped, 0.15 nF) to 0.5 s (zipped, 2.4 nF), against a few ms for charging.
        0 models an amplifier that sinks current (discharge as fast as charging).
    voltage_play_V : float
        Half-width ``w`` of the play (backlash) operator on the voltage that charges the
        pouches (100 V, a 200 V wide loop, 2.5 % of 8 kV): the voltage-domain hysteresis of
        the actuator, phenomenological and of uncertain size
        (:mod:`hasel_ssm_ros.plant.amplifier`).  0 disables it.

    """

    muscle_right: HaselParams = JOINT_MUSCLE
    muscle_left: HaselParams = JOINT_MUSCLE
    muscle_preload_N: float = 0.5
    pulley_radius_m: float = 0.012
    tendon_stiffness_N_per_m: float = 2000.0
    clutch_hold_force_N: float = 20.0
    tendon_return_force_N: float = 0.1
    clutch_engage_time_s: float = 0.008
    clutch_release_time_s: float = 0.015
    payload_kg: float = 0.03
    payload_arm_m: float = 0.10
    link_inertia_kg_m2: float = 1e-4
    joint_damping_N_m_s_per_rad: float = 6e-3
    joint_stiffness_N_m_per_rad: float = 0.01
    joint_friction_N_m: float = 1.5e-3
    friction_velocity_rad_per_s: float = 0.02
    theta_stop_rad: float = 1.4
    amplifier_time_constant_s: float = 0.01
    command_delay_samples: int = 2
    encoder_counts_per_rev: int = 4096
    encoder_noise_rad: float = 5e-4
    g_m_per_s2: float = 9.81
    T_s_s: float = T_S_S
    substeps: int = 2
    amplifier_current_limit_A: float = 2.5e-4
    amplifier_bleed_resistance_ohm: float = 2e8
    voltage_play_V: float = 100.0

    def __post_init__(self):
        """Validate the parameters; raise ``ValueError`` naming the offending one."""
        for side in ('muscle_right', 'muscle_left'):
            m = getattr(self, side)
            if not isinstance(m, HaselParams):
                raise ValueError(f'{side} must be a HaselParams, got {type(m).__name__}')
            if m.pouch_spread != 0.0:
                raise ValueError(f'{side}.pouch_spread must be 0 for the joint (identical '
                                 f'pouches per muscle), got {m.pouch_spread}')
        positive = ('muscle_preload_N', 'pulley_radius_m', 'tendon_stiffness_N_per_m',
                    'clutch_hold_force_N', 'tendon_return_force_N', 'clutch_engage_time_s',
                    'clutch_release_time_s',
                    'payload_arm_m', 'link_inertia_kg_m2', 'friction_velocity_rad_per_s',
                    'theta_stop_rad', 'amplifier_time_constant_s', 'T_s_s')
        non_negative = ('payload_kg', 'joint_damping_N_m_s_per_rad',
                        'joint_stiffness_N_m_per_rad', 'joint_friction_N_m',
                        'encoder_noise_rad', 'g_m_per_s2', 'amplifier_current_limit_A',
                        'amplifier_bleed_resistance_ohm', 'voltage_play_V')
        for name in positive + non_negative:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) \
                    or not math.isfinite(value):
                raise ValueError(f'{name} must be a finite number, got {value!r}')
            if name in positive and value <= 0.0:
                raise ValueError(f'{name} must be > 0, got {value!r}')
            if value < 0.0:
                raise ValueError(f'{name} must be >= 0, got {value!r}')
        for name, low in (('encoder_counts_per_rev', 1), ('substeps', 1),
                          ('command_delay_samples', 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
                    or value < low:
                raise ValueError(f'{name} must be an integer >= {low}, got {value!r}')
        if self.theta_stop_rad >= 0.5 * math.pi:
            raise ValueError(f'theta_stop_rad must be < pi/2, got {self.theta_stop_rad}')

    def to_dict(self) -> dict:
        """Return the parameters as a dict of plain types (muscles as nested dicts)."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = ({g.name: getattr(value, g.name) for g in fields(value)}
                           if isinstance(value, HaselParams) else value)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> 'JointParams':
        """
        Build parameters from a (partial) mapping, e.g. ``config/antagonistic_joint.yaml``.

        Missing keys keep their defaults; ``muscle_right`` / ``muscle_left`` may be partial
        mappings of :class:`HaselParams` fields, applied on :data:`JOINT_MUSCLE`
        (:meth:`HaselParams.from_dict`, so ``fill_ratio`` is accepted too).  An unknown key
        raises ``ValueError`` naming it, a bad value the field's own validation error.

        Parameters
        ----------
        data : dict
            Field names to values.

        Returns
        -------
        JointParams
            The parameters.

        """
        if not isinstance(data, dict):
            raise ValueError(f'joint parameters must be a mapping, got {type(data).__name__}')
        names = {f.name for f in fields(cls)}
        muscle_names = {f.name for f in fields(HaselParams)}
        kwargs = {}
        for key, value in data.items():
            if key not in names:
                raise ValueError(f'unknown joint parameter {key!r}')
            if key in ('muscle_right', 'muscle_left'):
                if not isinstance(value, dict):
                    raise ValueError(f'{key} must be a mapping of HaselParams fields')
                unknown = set(value) - muscle_names - {'fill_ratio'}
                if unknown:
                    raise ValueError(f'unknown {key} parameter(s) {sorted(unknown)}')
                value = HaselParams.from_dict(value, base=JOINT_MUSCLE)
            kwargs[key] = value
        return cls(**kwargs)

    @property
    def V_max_V(self) -> float:
        """Largest admissible muscle voltage in V (the smaller of the two muscles')."""
        return float(min(self.muscle_right.V_max_V, self.muscle_left.V_max_V))

    @property
    def damping_ratio(self) -> float:
        """
        Return the link's damping ratio ``b / (2 sqrt(I K))`` (dimensionless).

        ``I`` is the link's inertia with the payload (kg m^2) and ``K = k_theta + m g l`` (N m
        /rad) the stiffness of the unactuated pendulum at rest, without the muscles.
        """
        return self.joint_damping_N_m_s_per_rad / self._critical_damping_N_m_s_per_rad()

    def _critical_damping_N_m_s_per_rad(self) -> float:
        """Return ``2 sqrt(I K)`` in N m s/rad, the critical damping of the link."""
        inertia = self.link_inertia_kg_m2 + self.payload_kg * self.payload_arm_m ** 2
        stiffness = self.joint_stiffness_N_m_per_rad \
            + self.payload_kg * self.g_m_per_s2 * self.payload_arm_m
        return 2.0 * math.sqrt(inertia * stiffness)

    def with_damping_ratio(self, zeta: float) -> 'JointParams':
        """
        Return these parameters with the link damping set from a damping ratio.

        Parameters
        ----------
        zeta : float
            Damping ratio (>= 0) of the unactuated pendulum, :attr:`damping_ratio`; 0.1 is
            the lightly damped link (a bare link on ball bearings).

        Returns
        -------
        JointParams
            The same joint with ``joint_damping_N_m_s_per_rad = 2 zeta sqrt(I K)``.

        """
        if not (isinstance(zeta, (int, float)) and math.isfinite(zeta) and zeta >= 0.0):
            raise ValueError(f'zeta must be a finite number >= 0, got {zeta!r}')
        b = zeta * self._critical_damping_N_m_s_per_rad()
        return replace(self, joint_damping_N_m_s_per_rad=float(b))

    def without_rig_effects(self) -> 'JointParams':
        """Return these parameters without the amplifier's current limit, bleed and play."""
        return replace(self, amplifier_current_limit_A=0.0, amplifier_bleed_resistance_ohm=0.0,
                       voltage_play_V=0.0)

    def variant(self, index: int, spread: float = 0.1) -> 'JointParams':
        """
        Return another joint of the same design (a different build of the rig).

        Every continuous physical parameter (of the joint and, independently, of each
        muscle: ``L_p``, ``k``, ``c``, ``R``) is multiplied by ``1 + spread * a`` with ``a``
        uniform in ``[-1, 1]``, drawn from a generator seeded by ``index``; the pouch length
        gets a third of the spread (it moves the threshold and the stroke strongly).
        ``index = 0`` returns the nominal parameters unchanged.

        Parameters
        ----------
        index : int
            Variant number (>= 0).
        spread : float, optional
            Relative spread in ``[0, 0.3]`` (default 10 %).

        Returns
        -------
        JointParams
            The perturbed parameters.

        """
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
            raise ValueError(f'variant index must be an integer >= 0, got {index!r}')
        if not 0.0 <= spread <= 0.3:
            raise ValueError(f'spread must be in [0, 0.3], got {spread!r}')
        if index == 0:
            return self
        rng = np.random.default_rng([7919, int(index)])

        def scale(value, rel=1.0):
            return float(value * (1.0 + rel * spread * rng.uniform(-1.0, 1.0)))

        muscles = {}
        for side in ('muscle_right', 'muscle_left'):
            m = getattr(self, side)
            muscles[side] = replace(m, L_p_m=scale(m.L_p_m, 1.0 / 3.0),
                                    k_N_per_m=scale(m.k_N_per_m),
                                    c_N_s_per_m=scale(m.c_N_s_per_m), R_ohm=scale(m.R_ohm))
        skip = {'muscle_right', 'muscle_left', 'theta_stop_rad', 'encoder_counts_per_rev',
                'command_delay_samples',
                'g_m_per_s2', 'T_s_s', 'substeps', 'friction_velocity_rad_per_s'}
        changes = {f.name: scale(getattr(self, f.name)) for f in fields(self)
                   if f.name not in skip}
        return replace(self, **muscles, **changes)


@dataclass(frozen=True)
class JointSnapshot:
    """
    Snapshot of the true joint state (for evaluation; a controller sees only the encoder).

    Attributes
    ----------
    theta_rad, omega_rad_per_s : float
        Joint angle and velocity.
    stroke_m : tuple of float
        Muscle contraction ``N x`` (right, left) in m.
    charge_C : tuple of float
        Charge per pouch (right, left) in C.
    engagement : tuple of float
        Clutch engagement level ``e`` (right, left), 0 released .. 1 engaged.
    tendon_force_N : tuple of float
        Force ``F_j`` transmitted by each clutch to its tendon (right, left) in N.
    slip_offset_m : tuple of float
        Tendon slip offsets ``d_j`` in m.
    muscle_voltage_V : tuple of float
        Amplifier output voltage on each muscle (right, left) in V: the lagged command (the
        voltage the amplifier regulates to while it sources current; the pouches see it
        through the play, and a falling one only through the bleed).
    time_s : float
        Simulated time since the last reset.

    """

    theta_rad: float
    omega_rad_per_s: float
    stroke_m: tuple
    charge_C: tuple
    engagement: tuple
    tendon_force_N: tuple
    slip_offset_m: tuple
    muscle_voltage_V: tuple
    time_s: float


@dataclass(frozen=True)
class JointTrajectory:
    """
    Sampled open-loop run of the joint.

    Attributes
    ----------
    t_s : ndarray, shape (K,)
        Sample times in s.
    V_right_V, V_left_V : ndarray, shape (K,)
        Applied muscle voltages in V (held over each sample).
    clutch_right, clutch_left : ndarray of int, shape (K,)
        Clutch digital outputs.
    theta_meas_rad : ndarray, shape (K,)
        Encoder reading after each sample.
    theta_rad : ndarray, shape (K,)
        True joint angle after each sample.

    """

    t_s: np.ndarray
    V_right_V: np.ndarray
    V_left_V: np.ndarray
    clutch_right: np.ndarray
    clutch_left: np.ndarray
    theta_meas_rad: np.ndarray
    theta_rad: np.ndarray

    @property
    def u_V(self) -> np.ndarray:
        """Signed input ``u = V_right - V_left`` in V (the paper's scalar joint input)."""
        return self.V_right_V - self.V_left_V


def command_interlock(V_right_V: float, V_left_V: float, clutch_right: int,
                      clutch_left: int, V_max_V: float) -> Optional[str]:
    """
    Return why the plant refuses a command, or None: its own interlocks, whoever sent it.

    The safety supervisor never sends such a command; a plant that gets one has a second
    commander (or a broken one), so it drives the safe state instead (0 V on both muscles,
    both clutches released) and reports the fault.  The same checks the device firmware's
    protocol makes (:mod:`hasel_ssm_ros.device.protocol`).

    Parameters
    ----------
    V_right_V, V_left_V : float
        Commanded muscle voltages in V.
    clutch_right, clutch_left : int
        Clutch outputs, 0 released / 1 engaged.
    V_max_V : float
        Highest voltage the plant takes, in V.

    Returns
    -------
    str or None
        ``'BOTH_CLUTCHES: ...'``, ``'OVER_VOLTAGE: ...'`` (outside ``[0, V_max]``) or
        ``'VOLTAGE_ON_RELEASED_SIDE: ...'``, naming the values; None for an admissible command.

    """
    if clutch_right and clutch_left:
        return 'BOTH_CLUTCHES: both clutches commanded engaged'
    for side, v, engaged in (('right', V_right_V, clutch_right), ('left', V_left_V,
                                                                  clutch_left)):
        if not 0.0 <= v <= V_max_V:
            return f'OVER_VOLTAGE: {v:.6g} V on the {side} muscle, outside [0, {V_max_V:g}] V'
        if v > 0.0 and not engaged:
            return f'VOLTAGE_ON_RELEASED_SIDE: {v:.6g} V on the released {side} muscle'
    return None


class _Side:
    """Mutable state and constants of one muscle-clutch side (scalar floats, hot path)."""

    __slots__ = ('sigma', 'n', 'k', 'c', 'R', 'inv_dx', 'table', 'x_max', 'top',
                 'x', 'Q', 'e', 'd', 'F', 'V', 'Ve')

    def __init__(self, sigma, muscle: HaselActuator):
        self.sigma = float(sigma)
        p = muscle.params
        self.n = float(p.n_pouches)
        self.k = float(muscle.pouch_k_N_per_m[0])
        self.c = float(p.c_N_s_per_m)
        self.R = float(p.R_ohm)
        self.inv_dx, self.table, self.x_max = muscle.pouch_table(0)
        self.top = float(len(self.table) - 1) - 1e-9
        self.x = self.Q = self.e = self.d = self.F = self.V = self.Ve = 0.0


class AntagonisticJoint:
    """
    Simulated antagonistic HASEL-clutch joint; the package's embedded default plant.

    Parameters
    ----------
    params : JointParams, optional
        Physical parameters (default: the nominal rig).
    seed : int, optional
        Seed of the encoder noise (runs are reproducible).

    """

    def __init__(self, params: Optional[JointParams] = None, seed: int = 0):
        """Build both muscles and start at rest (see :meth:`reset`)."""
        params = JointParams() if params is None else params
        if not isinstance(params, JointParams):
            raise ValueError(f'params must be a JointParams, got {type(params).__name__}')
        self.params = params
        self._muscles = (HaselActuator(params.muscle_right), HaselActuator(params.muscle_left))
        self._sides = (_Side(RIGHT, self._muscles[0]), _Side(LEFT, self._muscles[1]))
        p = params
        self._h = p.T_s_s / p.substeps
        self._inertia = p.link_inertia_kg_m2 + p.payload_kg * p.payload_arm_m ** 2
        self._mgl = p.payload_kg * p.g_m_per_s2 * p.payload_arm_m
        self._quantum = 2.0 * math.pi / p.encoder_counts_per_rev
        self._seed = seed
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, theta_rad: float = 0.0, seed: Optional[int] = None):
        """
        Put the joint at rest: muscles discharged and relaxed, clutches released.

        Parameters
        ----------
        theta_rad : float, optional
            Initial angle (default 0, the rest position of the hanging link).  The link is
            held there at zero velocity; it swings back once the simulation runs.
        seed : int, optional
            New encoder-noise seed (default: the constructor's).

        """
        if not math.isfinite(theta_rad) or abs(theta_rad) > self.params.theta_stop_rad:
            raise ValueError(f'theta_rad must be finite and within +-theta_stop_rad, '
                             f'got {theta_rad!r}')
        self._noise = GaussianNoise(self._seed if seed is None else seed)
        self._theta = float(theta_rad)
        self._omega = 0.0
        self._time = 0.0
        self._queue = collections.deque([(0.0, 0.0, 0.0, 0.0)]
                                        * self.params.command_delay_samples)
        for s in self._sides:
            s.x = s.Q = s.e = s.F = s.V = s.Ve = 0.0
            s.d = -s.sigma * self.params.pulley_radius_m * self._theta
        return self.measure()

    @property
    def theta_rad(self) -> float:
        """Return the true joint angle in rad."""
        return self._theta

    @property
    def state(self) -> JointSnapshot:
        """Return a snapshot of the true state."""
        r, left = self._sides
        return JointSnapshot(self._theta, self._omega, (r.n * r.x, left.n * left.x),
                             (r.Q, left.Q), (r.e, left.e), (r.F, left.F), (r.d, left.d),
                             (r.V, left.V), self._time)

    def measure(self) -> float:
        """Return an encoder reading of the present angle (noise, then quantisation) in rad."""
        n = self._noise.draw()
        q = self._quantum
        return q * round((self._theta + self.params.encoder_noise_rad * n) / q)

    # ------------------------------------------------------------------ dynamics
    def step(self, V_right_V: float, V_left_V: float, clutch_right: int,
             clutch_left: int) -> float:
        """
        Advance one sample ``T_s`` with the given command held; return the encoder reading.

        Parameters
        ----------
        V_right_V, V_left_V : float
            Muscle voltages in V, clipped to ``[0, V_max]`` (the amplifiers cannot do more).
        clutch_right, clutch_left : int
            Clutch digital outputs: any truthy value engages.

        Returns
        -------
        float
            Encoder reading in rad after the sample.

        """
        v_r = float(V_right_V)
        v_l = float(V_left_V)
        if not (math.isfinite(v_r) and math.isfinite(v_l)):
            raise ValueError(f'muscle voltages must be finite, got {V_right_V!r}, {V_left_V!r}')
        p = self.params
        vmax = p.V_max_V
        v_r = 0.0 if v_r < 0.0 else (vmax if v_r > vmax else v_r)
        v_l = 0.0 if v_l < 0.0 else (vmax if v_l > vmax else v_l)
        cmd = (v_r, v_l, 1.0 if clutch_right else 0.0, 1.0 if clutch_left else 0.0)
        queue = self._queue
        if queue:
            queue.append(cmd)
            cmd = queue.popleft()
        volts = cmd[:2]
        clutch = cmd[2:]
        h = self._h
        a_amp = math.exp(-h / p.amplifier_time_constant_s)
        r = p.pulley_radius_m
        kt = p.tendon_stiffness_N_per_m
        f_hold = p.clutch_hold_force_N
        f_pre = p.muscle_preload_N
        f_ret = p.tendon_return_force_N
        a_eng = math.exp(-h / p.clutch_engage_time_s)
        a_rel = math.exp(-h / p.clutch_release_time_s)
        inertia = self._inertia
        b = p.joint_damping_N_m_s_per_rad
        k_th = p.joint_stiffness_N_m_per_rad
        mgl = self._mgl
        tau_c = p.joint_friction_N_m
        w_s = p.friction_velocity_rad_per_s
        stop = p.theta_stop_rad
        sides = self._sides
        i_max = p.amplifier_current_limit_A
        r_bleed = p.amplifier_bleed_resistance_ohm
        play = p.voltage_play_V
        for _ in range(p.substeps):
            theta = self._theta
            torque = 0.0
            for j in (0, 1):
                s = sides[j]
                s.V = volts[j] + (s.V - volts[j]) * a_amp   # amplifier output
                V = s.V
                if play > 0.0:   # voltage-domain hysteresis (amplifier.play_V, inlined)
                    ve = s.Ve
                    if V > ve + play:
                        ve = V - play
                    elif V < ve - play:
                        ve = V + play
                    V = s.Ve = ve if ve > 0.0 else 0.0
                # clutch engagement (exact first-order response towards the digital output)
                target = clutch[j]
                s.e = target + (s.e - target) * (a_eng if target > s.e else a_rel)
                cap = s.e * f_hold
                # capacitance tables at the present stroke
                z = s.x * s.inv_dx
                if z > s.top:
                    z = s.top
                i = int(z)
                fr = z - i
                C0, Cx0, Cxx0, dC, dCx, dCxx = s.table[i]
                C = C0 + fr * dC
                Cx = Cx0 + fr * dCx
                Cxx = Cxx0 + fr * dCxx
                # charge: exact solution of the linear RC equation with C frozen, within the
                # amplifier's current limit and, source-only, discharging through its bleed
                # (amplifier.charge_step_C and charge_limit_C, inlined: the hot path)
                CV = C * V
                Q = CV + (s.Q - CV) * math.exp(-h / (s.R * C))
                if Q > s.Q:
                    if i_max > 0.0:
                        avail = i_max - (s.V / r_bleed if r_bleed > 0.0 else 0.0)
                        dq_max = (avail if avail > 0.0 else 0.0) * h / s.n
                        if Q - s.Q > dq_max:
                            Q = s.Q + dq_max
                elif r_bleed > 0.0:
                    q_bleed = s.Q * math.exp(-h / ((s.R + s.n * r_bleed) * C))
                    if q_bleed > Q:
                        Q = q_bleed
                s.Q = Q
                iC = 1.0 / C
                # pouch stroke, linearly implicit in x (stiff tendon-pouch mode)
                stretch = s.n * s.x - s.sigma * r * theta - s.d
                f_t = kt * stretch
                if f_t <= 0.0:
                    f_t, df_t = 0.0, 0.0
                elif f_t >= cap:
                    f_t, df_t = cap, 0.0
                else:
                    df_t = kt * s.n
                qq = 0.5 * Q * Q * iC * iC
                f = qq * Cx - s.k * s.x - f_pre - f_t
                fx = qq * (Cxx - 2.0 * Cx * Cx * iC) - s.k - df_t
                den = s.c - h * fx
                if den < s.c:
                    den = s.c
                x = s.x + h * f / den
                s.x = 0.0 if x < 0.0 else (s.x_max if x > s.x_max else x)
                # clutch: stick up to the holding force, slip beyond; free when released
                stretch = s.n * s.x - s.sigma * r * theta - s.d
                f_t = kt * stretch
                if f_t > cap:
                    s.d += (f_t - cap) / kt
                    f_t = cap
                elif f_t < 0.0:
                    f_t = 0.0
                    if cap < f_ret:
                        s.d += stretch   # the return spring pulls the slack through the clutch
                s.F = f_t
                torque += s.sigma * r * f_t
            # link, implicit in damping and friction
            omega = self._omega
            th = math.tanh(omega / w_s)
            torque -= k_th * theta + mgl * math.sin(theta) + b * omega + tau_c * th
            slope = b + tau_c * (1.0 - th * th) / w_s
            omega += h * torque / (inertia + h * slope)
            theta += h * omega
            if theta > stop:
                theta, omega = stop, 0.0
            elif theta < -stop:
                theta, omega = -stop, 0.0
            self._theta = theta
            self._omega = omega
        self._time += p.T_s_s
        return self.measure()

    def simulate(self, V_right_V, V_left_V, clutch_right, clutch_left) -> JointTrajectory:
        """
        Run an open-loop command sequence from the present state.

        Parameters
        ----------
        V_right_V, V_left_V : array_like, shape (K,)
            Muscle voltages in V, one per sample.
        clutch_right, clutch_left : array_like, shape (K,)
            Clutch digital outputs per sample.

        Returns
        -------
        JointTrajectory
            Commands, encoder readings and true angles; ``t_s`` starts one sample after the
            present time.

        """
        n = len(V_right_V)
        t = self._time + self.params.T_s_s * np.arange(1, n + 1)
        _, vr = sampled_input(t, V_right_V, 'V_right_V')
        _, vl = sampled_input(t, V_left_V, 'V_left_V')
        cr = np.asarray(clutch_right).astype(int).reshape(-1)
        cl = np.asarray(clutch_left).astype(int).reshape(-1)
        if cr.shape != (n,) or cl.shape != (n,):
            raise ValueError(f'clutch outputs must have {n} samples, got {cr.shape}, '
                             f'{cl.shape}')
        meas = np.empty(n)
        true = np.empty(n)
        step = self.step
        for k, (a, b_, c, d) in enumerate(zip(vr.tolist(), vl.tolist(), cr.tolist(),
                                              cl.tolist())):
            meas[k] = step(a, b_, c, d)
            true[k] = self._theta
        return JointTrajectory(t, vr, vl, cr, cl, meas, true)

    # ------------------------------------------------------------------ static analysis
    def threshold_voltage_V(self, side: int = RIGHT) -> float:
        """
        Return the zipping threshold ``sqrt(2 F_pre / C_x(0))`` of one muscle in V.

        Parameters
        ----------
        side : int, optional
            ``RIGHT`` (+1) or ``LEFT`` (-1).

        """
        muscle = self._muscles[0 if side == RIGHT else 1]
        cx0 = float(muscle.capacitance_derivative_F_per_m(0.0))
        return math.sqrt(2.0 * self.params.muscle_preload_N / cx0)

    def static_angle_rad(self, u_V):
        """
        Quasi-static joint angle for a constant signed input (frictionless midline).

        ``u > 0`` drives the right muscle with ``u`` V (right clutch engaged at rest),
        ``u < 0`` the left one with ``|u|``.  Solved on a dense grid of angles: for each
        ``theta`` the tendon force balancing gravity and the joint spring fixes the pouch
        stroke and hence the holding voltage ``U(theta)^2 = 2 (k x + F_pre + F) / C_x(x)``;
        the angle at ``u`` is the first where the running maximum of ``U`` reaches ``|u|``.
        Coulomb friction shifts the rising and falling branches by about ``+-tau_c / k``
        around this curve.

        Parameters
        ----------
        u_V : array_like
            Signed input in V.

        Returns
        -------
        ndarray or float
            Joint angle in rad.

        """
        u = np.asarray(u_V, dtype=float)
        if not np.all(np.isfinite(u)):
            raise ValueError('u_V must be finite')
        out = np.zeros_like(u)
        for side, mask in ((RIGHT, u > 0.0), (LEFT, u < 0.0)):
            if np.any(mask):
                th, U = self._holding_voltage_curve(side)
                idx = np.searchsorted(U, np.minimum(np.abs(u[mask]), U[-1]), side='left')
                out[mask] = side * th[np.minimum(idx, len(th) - 1)]
        return float(out) if out.ndim == 0 else out

    def _holding_voltage_curve(self, side):
        """Angles ``|theta|`` (rad) and the running maximum of the holding voltage (V)."""
        p = self.params
        muscle = self._muscles[0 if side == RIGHT else 1]
        s = self._sides[0 if side == RIGHT else 1]
        th = np.linspace(0.0, p.theta_stop_rad, 20001)
        force = (p.joint_stiffness_N_m_per_rad * th + self._mgl * np.sin(th)) \
            / p.pulley_radius_m
        x = (force / p.tendon_stiffness_N_per_m + p.pulley_radius_m * th) / s.n
        ok = x < s.x_max
        th, force, x = th[ok], force[ok], x[ok]
        cx = muscle.capacitance_derivative_F_per_m(x)
        U = np.sqrt(2.0 * (s.k * x + p.muscle_preload_N + force) / np.maximum(cx, 1e-300))
        return th, np.maximum.accumulate(U)
