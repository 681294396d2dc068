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
Analytic N-pouch Peano-HASEL actuator (paper section ``model_literature``).

Per pouch ``i`` (``x`` contraction in m, ``v`` in m/s, charge ``Q`` in C, voltage ``u`` in V)::

    N m x_i'' + c x_i' + k x_i = -m g + 1/2 Q_i^2 C_x(x_i) / C(x_i)^2
    Q_i' = -Q_i / (R C(x_i)) + u / R
    C(x) = C_par + eps_r eps_0 w l_e(alpha(x)) / (2 t)          (F)

with the Kellaris (2019) zipping geometry ``l_e(alpha)``, ``x(alpha)`` (:class:`PouchGeometry`)
and inelastic stops at ``x = 0`` and ``x = x_max``.  The pouches are massless springs in series
carrying the payload ``m`` at the end of the chain: the tension is the same in every pouch and
the payload moves by the total stroke, so each pouch's equation sees the inertia ``N m``
(identical pouches: ``m X'' = T - m g`` with ``X = N x_i``).  The undamped mechanical frequency
is then ``sqrt(k / (N m)) / 2 pi`` = ``sqrt(k_whole / m) / 2 pi``, 8.7 Hz for the calibrated
actuator, near the resonance the real muscle shows (before the electrostatic stiffness); with
unequal pouches (``pouch_spread > 0``) ``N m`` per pouch is the identical-pouch approximation
of that chain.  The state is stored block-wise, ``[x_1 .. x_N, v_1 .. v_N, Q_1 .. Q_N]``
(m, m/s, C); the output is the total stroke in m.
The derivation, the sign convention, the deviations from the paper and the reasoning behind
each constant are in ``doc/hasel_model.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
import math
from typing import Tuple

from hasel_ssm_ros.limits import V_MAX_V
from hasel_ssm_ros.plant.base import sampled_input, Trajectory
import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline

EPS_0_F_PER_M = 8.8541878128e-12
"""Vacuum permittivity in F/m (CODATA 2018)."""

_N_ALPHA_GRID = 4001
_N_TABLE = 8193


def _seg(alpha):
    """Return ``(alpha - sin alpha cos alpha) / alpha^2`` and its derivative."""
    s, c = np.sin(alpha), np.cos(alpha)
    num = alpha - s * c
    f = num / alpha ** 2
    df = (2.0 * s * s * alpha - 2.0 * num) / alpha ** 3
    return f, df


def design_fill_area_m2(L_p_m: float, L_e_m: float) -> float:
    """
    Return the design liquid cross-section ``A_d = (L_p - L_e)^2 / pi`` of a pouch in m^2.

    The fill at which the unzipped part of the pouch becomes a full circle (``alpha = pi/2``,
    both films semicircles of arc length ``L_p - L_e``) exactly when the electrodes are fully
    zipped (``l_e = L_e``): Kellaris (2019)'s design rule, and the fill of the open PH-HASEL
    model.  Less liquid lets the electrodes zip completely before the pouch is round, more
    leaves part of the electrodes unused.

    Parameters
    ----------
    L_p_m, L_e_m : float
        Pouch and electrode length in m, ``0 < L_e < L_p``.

    Returns
    -------
    float
        ``A_d`` in m^2 (the liquid volume per pouch is ``A_d w``).

    """
    return (float(L_p_m) - float(L_e_m)) ** 2 / np.pi


def fill_area_m2(L_p_m: float, alpha0_rad: float) -> float:
    """
    Return the liquid cross-section ``A = 1/2 L_p^2 (alpha0 - sin alpha0 cos alpha0) / alpha0^2``.

    Parameters
    ----------
    L_p_m : float
        Pouch length in m.
    alpha0_rad : float
        Unzipped half-angle in rad, in ``(0, pi/2]``.

    Returns
    -------
    float
        ``A`` in m^2.

    """
    return float(0.5 * L_p_m ** 2 * _seg(float(alpha0_rad))[0])


def alpha0_from_fill(L_p_m: float, L_e_m: float, fill_ratio: float = 1.0) -> float:
    """
    Return the unzipped half-angle ``alpha0`` in rad of a pouch holding a given fill.

    Solves ``1/2 L_p^2 (alpha0 - sin alpha0 cos alpha0) / alpha0^2 = fill_ratio A_d`` with
    ``A_d`` of :func:`design_fill_area_m2` (bisection; the segment area of an arc of fixed
    length grows strictly with ``alpha`` up to the semicircle, so the root is unique).

    Parameters
    ----------
    L_p_m, L_e_m : float
        Pouch and electrode length in m, ``0 < L_e < L_p``.
    fill_ratio : float, optional
        Liquid cross-section as a multiple of the design fill ``A_d`` (default 1, the design
        fill); must be > 0 and leave ``alpha0 < pi/2``, i.e. ``fill_ratio A_d < L_p^2 / pi``.

    Returns
    -------
    float
        ``alpha0`` in rad, in ``(0, pi/2)``.

    """
    L_p, L_e, ratio = float(L_p_m), float(L_e_m), float(fill_ratio)
    if not (np.isfinite(L_p) and np.isfinite(L_e) and 0.0 < L_e < L_p):
        raise ValueError(f'need 0 < L_e_m < L_p_m, got L_p_m={L_p_m!r}, L_e_m={L_e_m!r}')
    target = ratio * design_fill_area_m2(L_p, L_e)
    if not np.isfinite(ratio) or ratio <= 0.0 or target >= L_p ** 2 / np.pi:
        raise ValueError(f'fill_ratio must be > 0 and below (L_p / (L_p - L_e))^2 = '
                         f'{(L_p / (L_p - L_e)) ** 2:.6g} (a round pouch), got {fill_ratio!r}')
    lo, hi = 1e-9, 0.5 * np.pi
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if fill_area_m2(L_p, mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


PEANO_N_POUCHES = 14
"""Pouches of the published Peano-HASEL (the open PH-HASEL model's actuator)."""
PEANO_L_P_M = 9.86e-3
"""Its pouch length ``L_p`` in m."""
PEANO_L_E_M = 4.94e-3
"""Its electrode length ``L_e`` in m."""
PEANO_K_LUMPED_N_PER_M = 458.18
"""Its identified stiffness in N/m of the whole actuator (14 pouches lumped into one)."""
PEANO_R_LUMPED_OHM = 3.246e7
"""
Its identified series resistance in ohm of the whole actuator (the identification at the finest
step, 0.2 ms, of the open model; its final 5.56e7 does not reproduce the measured rise time,
see ``doc/hasel_model.md``).
"""


@dataclass(frozen=True)
class HaselParams:
    """
    Physical parameters of the N-pouch HASEL actuator (SI units in every name).

    The defaults describe the published 14-pouch Peano-HASEL of the open PH-HASEL model and
    its measurements (``config/peano_hasel_14.yaml``): its geometry, load and film, its fill
    derived from the geometry (:func:`alpha0_from_fill` with the design fill), its lumped
    stiffness and resistance converted to per-pouch values.  They reproduce the measured
    5.5 kV step (final stroke and rise time); where each value comes from, the conversions
    and why ``c_N_s_per_m`` and ``C_par_F``, which the source does not give, are chosen as they
    are is in ``doc/hasel_model.md``.  The antagonistic joint keeps the earlier 15-pouch values
    (:data:`hasel_ssm_ros.plant.joint.JOINT_MUSCLE`).

    Attributes
    ----------
    n_pouches : int
        Number of pouches in series.
    L_p_m : float
        Pouch (film) length ``L_p`` in m.
    L_e_m : float
        Electrode length ``L_e`` in m; smaller than ``L_p_m``.
    w_m : float
        Pouch and electrode width ``w`` in m.
    t_m : float
        Film thickness ``t`` in m; the zipped electrodes are ``2 t`` apart.
    eps_r : float
        Relative permittivity of the film (dimensionless).
    alpha0_rad : float
        Half-angle of the unzipped pouch's circular segments in rad, in ``(0, pi/2)``; fixes
        the liquid cross-section ``A`` (:func:`fill_area_m2`).  Default: derived from the
        design fill, ``alpha0_from_fill(L_p, L_e, 1.0)`` = 0.2405 rad; :meth:`from_dict`
        takes a ``fill_ratio`` instead.
    load_kg : float
        Payload mass ``m`` in kg, carried by every pouch; each pouch's equation sees the
        inertia ``N m`` (the module docstring).
    k_N_per_m : float
        Linear stiffness ``k`` per pouch in N/m (``N`` times the stiffness of the whole
        actuator: the pouches are springs in series).
    c_N_s_per_m : float
        Viscous damping ``c`` per pouch in N s/m.
    R_ohm : float
        Series resistance ``R`` of each pouch's charging branch in ohm (``N`` times the
        resistance of the whole actuator: the pouches' capacitors are charged in parallel).
    C_par_F : float
        Parasitic capacitance ``C_par`` in F, added to the zipped-region capacitance.
    g_m_per_s2 : float
        Gravitational acceleration in m/s^2.
    V_max_V : float
        Maximum admissible voltage in V (:data:`hasel_ssm_ros.limits.V_MAX_V`); the
        benchmarks' input range.
    pouch_spread : float
        Relative manufacturing spread ``s`` in ``[0, 0.5)``: pouch ``i`` gets
        ``L_p (1 + s a_i)`` and ``k (1 + s b_i)``, ``a_i, b_i`` uniform in ``[-1, 1]``.
    pouch_seed : int
        Seed of the random generator drawing the spread.

    """

    n_pouches: int = PEANO_N_POUCHES
    L_p_m: float = PEANO_L_P_M
    L_e_m: float = PEANO_L_E_M
    w_m: float = 90.25e-3
    t_m: float = 15e-6
    eps_r: float = 3.15
    alpha0_rad: float = alpha0_from_fill(PEANO_L_P_M, PEANO_L_E_M, 1.0)
    load_kg: float = 0.155
    k_N_per_m: float = PEANO_N_POUCHES * PEANO_K_LUMPED_N_PER_M
    c_N_s_per_m: float = 60.0
    R_ohm: float = PEANO_N_POUCHES * PEANO_R_LUMPED_OHM
    C_par_F: float = 10e-12
    g_m_per_s2: float = 9.81
    V_max_V: float = V_MAX_V
    pouch_spread: float = 0.0
    pouch_seed: int = 0

    def __post_init__(self):
        """Validate the parameters; raise ``ValueError`` naming the offending one."""
        if isinstance(self.n_pouches, bool) or not isinstance(self.n_pouches, (int, np.integer)):
            raise ValueError(f'n_pouches must be an integer, got {self.n_pouches!r}')
        if self.n_pouches < 1:
            raise ValueError(f'n_pouches must be >= 1, got {self.n_pouches}')
        positive = ('L_p_m', 'L_e_m', 'w_m', 't_m', 'eps_r', 'load_kg', 'k_N_per_m',
                    'c_N_s_per_m', 'R_ohm', 'C_par_F', 'V_max_V', 'alpha0_rad')
        for name in positive:
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f'{name} must be finite and > 0, got {value!r}')
        if not np.isfinite(self.g_m_per_s2) or self.g_m_per_s2 < 0.0:
            raise ValueError(f'g_m_per_s2 must be finite and >= 0, got {self.g_m_per_s2!r}')
        if self.L_e_m >= self.L_p_m:
            raise ValueError(
                f'L_e_m ({self.L_e_m}) must be smaller than L_p_m ({self.L_p_m})')
        if self.alpha0_rad >= 0.5 * np.pi:
            raise ValueError(f'alpha0_rad must be in (0, pi/2), got {self.alpha0_rad}')
        if not np.isfinite(self.pouch_spread) or not 0.0 <= self.pouch_spread < 0.5:
            raise ValueError(f'pouch_spread must be in [0, 0.5), got {self.pouch_spread!r}')
        if self.L_e_m >= self.L_p_m * (1.0 - self.pouch_spread):
            raise ValueError(
                f'L_e_m ({self.L_e_m}) must be smaller than the shortest pouch length '
                f'L_p_m (1 - pouch_spread) = {self.L_p_m * (1.0 - self.pouch_spread)}')

    @property
    def fill_area_m2(self) -> float:
        """Return the liquid cross-section ``A`` of a pouch in m^2 (:func:`fill_area_m2`)."""
        return fill_area_m2(self.L_p_m, self.alpha0_rad)

    @property
    def fill_ratio(self) -> float:
        """Return ``A / A_d``, the fill over the design fill (:func:`design_fill_area_m2`)."""
        return self.fill_area_m2 / design_fill_area_m2(self.L_p_m, self.L_e_m)

    def to_dict(self) -> dict:
        """Return the parameters as a dict of plain types (field names to values)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict, base: 'HaselParams | None' = None) -> 'HaselParams':
        """
        Build parameters from a (partial) mapping, e.g. ``config/peano_hasel_14.yaml``.

        Missing keys keep the values of ``base``.  The fill may be given as ``alpha0_rad`` or
        as ``fill_ratio`` (the liquid cross-section over the design fill
        ``(L_p - L_e)^2 / pi``, converted with :func:`alpha0_from_fill` using the mapping's
        (else ``base``'s) ``L_p_m`` and ``L_e_m``), not both; without either, ``base``'s
        ``alpha0_rad`` is kept, like any other missing field.

        Parameters
        ----------
        data : dict
            Field names (and ``fill_ratio``) to numbers.
        base : HaselParams, optional
            Values of the missing keys (default: the package defaults, ``HaselParams()``).

        Returns
        -------
        HaselParams
            The parameters.

        Raises
        ------
        ValueError
            For a non-mapping, an unknown key (named), a value that is not a number, both
            ``alpha0_rad`` and ``fill_ratio``, or a value the fields' validation refuses.

        """
        if not isinstance(data, dict):
            raise ValueError(f'HaselParams: expected a mapping, got {type(data).__name__}')
        base = cls() if base is None else base
        names = {f.name for f in fields(cls)}
        for key, value in data.items():
            if key not in names and key != 'fill_ratio':
                raise ValueError(f'unknown HaselParams key {key!r}')
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise ValueError(f'{key} must be a number, got {value!r}')
        kwargs = {k: v for k, v in data.items() if k != 'fill_ratio'}
        if 'fill_ratio' in data and 'alpha0_rad' in data:
            raise ValueError('give the fill as alpha0_rad or as fill_ratio, not both')
        if 'fill_ratio' in data:
            kwargs['alpha0_rad'] = alpha0_from_fill(kwargs.get('L_p_m', base.L_p_m),
                                                    kwargs.get('L_e_m', base.L_e_m),
                                                    data['fill_ratio'])
        return replace(base, **kwargs)


@dataclass(frozen=True)
class PouchGeometry:
    """
    Zipping geometry of one pouch, parametrised by the half-angle ``alpha``.

    Attributes
    ----------
    L_p_m, L_e_m, alpha0_rad : float
        Pouch length, electrode length and unzipped half-angle.
    area_m2 : float
        Liquid cross-section ``A``.
    h_m : float
        Unzipped pouch height ``L_p sin(alpha0) / alpha0``.
    alpha_max_rad : float
        Largest half-angle: ``min(pi/2, alpha at l_e = L_e)``.
    x_max_m : float
        Stroke at ``alpha_max_rad``.
    electrode_limited : bool
        True if the electrode length (``l_e = L_e``) ends the zipping, False if the liquid
        region becomes a full circle (``alpha = pi/2``) first.

    """

    L_p_m: float
    L_e_m: float
    alpha0_rad: float
    area_m2: float
    h_m: float
    alpha_max_rad: float
    x_max_m: float
    electrode_limited: bool

    @classmethod
    def build(cls, L_p_m: float, L_e_m: float, alpha0_rad: float) -> 'PouchGeometry':
        """
        Build the geometry of a pouch.

        Parameters
        ----------
        L_p_m : float
            Pouch length in m.
        L_e_m : float
            Electrode length in m.
        alpha0_rad : float
            Unzipped half-angle in rad.

        Returns
        -------
        PouchGeometry
            The geometry, with the zipping range already resolved.

        """
        f0, _ = _seg(alpha0_rad)
        area = 0.5 * L_p_m ** 2 * f0
        h = L_p_m * np.sin(alpha0_rad) / alpha0_rad
        # l_e is increasing on [alpha0, pi/2]; find where it reaches L_e (if it does).
        le_circle = L_p_m - np.sqrt(2.0 * area / _seg(0.5 * np.pi)[0])
        if le_circle > L_e_m:
            lo, hi = alpha0_rad, 0.5 * np.pi
            for _ in range(200):
                mid = 0.5 * (lo + hi)
                if L_p_m - np.sqrt(2.0 * area / _seg(mid)[0]) > L_e_m:
                    hi = mid
                else:
                    lo = mid
            alpha_max, limited = lo, True
        else:
            alpha_max, limited = 0.5 * np.pi, False
        geo = cls(L_p_m, L_e_m, alpha0_rad, area, h, alpha_max, 0.0, limited)
        x_max = float(geo.at_alpha(np.array([alpha_max]))[2][0])
        return cls(L_p_m, L_e_m, alpha0_rad, area, h, alpha_max, x_max, limited)

    def at_alpha(self, alpha):
        """
        Evaluate the geometry at half-angles ``alpha``.

        Parameters
        ----------
        alpha : array_like
            Half-angles in rad, within ``[alpha0_rad, pi/2]``.

        Returns
        -------
        l_p, l_e, x, dle_dalpha, dx_dalpha : ndarray
            Unzipped arc length, zipped length, stroke (m) and the derivatives of ``l_e`` and
            ``x`` with respect to ``alpha`` (m/rad).

        """
        alpha = np.asarray(alpha, dtype=float)
        f, df = _seg(alpha)
        l_p = np.sqrt(2.0 * self.area_m2 / f)
        dlp = -0.5 * l_p * df / f
        l_e = self.L_p_m - l_p
        s = np.sin(alpha) / alpha
        ds = (alpha * np.cos(alpha) - np.sin(alpha)) / alpha ** 2
        x = self.h_m - (l_p * s + l_e)
        dx = dlp * (1.0 - s) - l_p * ds
        return l_p, l_e, x, -dlp, dx


class HaselActuator:
    """
    N-pouch HASEL actuator of the paper, Eq. ``governing_eq_analytic_HASEL``.

    Parameters
    ----------
    params : HaselParams, optional
        Physical parameters; the defaults describe the calibrated 14-pouch Peano-HASEL
        (``config/peano_hasel_14.yaml``).

    Notes
    -----
    ``C(x)`` and ``C_x(x)`` are splines through the exact geometry (static and linear
    analysis); the integrator uses uniform-grid tables sampled from them (see
    ``doc/hasel_model.md``).

    """

    def __init__(self, params: HaselParams = HaselParams()):
        """Build the pouch geometries and the lookup tables."""
        if not isinstance(params, HaselParams):
            raise ValueError(f'params must be a HaselParams, got {type(params).__name__}')
        self.params = params
        p = params
        n = int(p.n_pouches)
        self.n_pouches = n
        if p.pouch_spread > 0.0:
            rng = np.random.default_rng(p.pouch_seed)
            a = rng.uniform(-1.0, 1.0, size=n)
            b = rng.uniform(-1.0, 1.0, size=n)
            L_p = p.L_p_m * (1.0 + p.pouch_spread * a)
            k = p.k_N_per_m * (1.0 + p.pouch_spread * b)
        else:
            L_p = np.full(n, p.L_p_m)
            k = np.full(n, p.k_N_per_m)
        self.pouch_L_p_m = L_p
        self.pouch_k_N_per_m = k
        self._identical = bool(np.all(L_p == L_p[0]) and np.all(k == k[0]))
        self._c_per_m = p.eps_r * EPS_0_F_PER_M * p.w_m / (2.0 * p.t_m)
        n_build = 1 if self._identical else n
        self._geo = []
        self._C_spl = []
        self._Cx_spl = []
        for i in range(n_build):
            geo = PouchGeometry.build(float(L_p[i]), p.L_e_m, p.alpha0_rad)
            alpha = geo.alpha0_rad + (geo.alpha_max_rad - geo.alpha0_rad) * 0.5 * (
                1.0 - np.cos(np.linspace(0.0, np.pi, _N_ALPHA_GRID)))
            _, l_e, x, dle, dx = geo.at_alpha(alpha)
            if not np.all(np.diff(x) > 0.0) or not np.all(dx > 0.0):
                raise ValueError('stroke x(alpha) is not monotone for these parameters '
                                 '(check alpha0_rad, L_p_m, L_e_m)')
            x[0] = 0.0
            C = p.C_par_F + self._c_per_m * l_e
            Cx = self._c_per_m * dle / dx
            self._geo.append(geo)
            self._C_spl.append(CubicHermiteSpline(x, C, Cx))
            self._Cx_spl.append(CubicSpline(x, Cx))
        self._x_max_b = np.array([g.x_max_m for g in self._geo])
        self._k_b = k[:n_build].copy()
        self._build_tables()

    # ------------------------------------------------------------------ geometry helpers
    @property
    def inertia_kg(self) -> float:
        """Return the inertia ``N m`` in kg that each pouch's equation sees (module docstring)."""
        return float(self.params.n_pouches * self.params.load_kg)

    @property
    def state_size(self) -> int:
        """Dimension ``3 N`` of the state ``[x_1..x_N, v_1..v_N, Q_1..Q_N]``."""
        return 3 * self.n_pouches

    @property
    def x_max_m(self) -> np.ndarray:
        """Maximum stroke of every pouch in m, shape ``(N,)``."""
        return self._expand(self._x_max_b)

    @property
    def max_total_stroke_m(self) -> float:
        """Largest possible total stroke ``sum_i x_max_i`` in m."""
        return float(np.sum(self.x_max_m))

    @property
    def geometries(self) -> Tuple[PouchGeometry, ...]:
        """Geometry of every pouch (length ``N``)."""
        if self._identical:
            return tuple(self._geo[0] for _ in range(self.n_pouches))
        return tuple(self._geo)

    def _expand(self, arr_b):
        """Map a per-built-pouch array (length 1 or N) to all N pouches."""
        arr_b = np.asarray(arr_b)
        if self._identical:
            return np.repeat(arr_b, self.n_pouches, axis=0)
        return arr_b

    def split_state(self, state) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Split state vector(s) into strokes, velocities and charges.

        Parameters
        ----------
        state : array_like, shape (..., 3N)
            State vector(s).

        Returns
        -------
        x_m, v_m_per_s, Q_C : ndarray, shape (..., N)
            Pouch strokes, velocities and charges.

        """
        state = np.asarray(state, dtype=float)
        if state.shape[-1] != self.state_size:
            raise ValueError(f'state must have {self.state_size} entries, got {state.shape}')
        n = self.n_pouches
        return state[..., :n], state[..., n:2 * n], state[..., 2 * n:]

    def capacitance_F(self, x_m, pouch: int = 0):
        """
        Capacitance ``C(x)`` of one pouch (including ``C_par``).

        Parameters
        ----------
        x_m : array_like
            Pouch strokes in m, clipped to ``[0, x_max]``.
        pouch : int, optional
            Pouch index (only matters with ``pouch_spread > 0``).

        Returns
        -------
        ndarray
            Capacitance in F.

        """
        b = self._pouch_b(pouch)
        x = np.clip(np.asarray(x_m, dtype=float), 0.0, self._x_max_b[b])
        return self._C_spl[b](x)

    def capacitance_derivative_F_per_m(self, x_m, pouch: int = 0, order: int = 1):
        """
        Return ``dC/dx`` (``order=1``) or ``d2C/dx2`` (``order=2``) of one pouch.

        Parameters
        ----------
        x_m : array_like
            Pouch strokes in m, clipped to ``[0, x_max]``.
        pouch : int, optional
            Pouch index.
        order : int, optional
            1 or 2.

        Returns
        -------
        ndarray
            ``C_x`` in F/m or ``C_xx`` in F/m^2.

        """
        if order not in (1, 2):
            raise ValueError(f'order must be 1 or 2, got {order}')
        b = self._pouch_b(pouch)
        x = np.clip(np.asarray(x_m, dtype=float), 0.0, self._x_max_b[b])
        return self._Cx_spl[b](x, order - 1)

    def _pouch_b(self, pouch):
        """Index into the built pouch list."""
        if not 0 <= int(pouch) < self.n_pouches:
            raise ValueError(f'pouch must be in [0, {self.n_pouches}), got {pouch}')
        return 0 if self._identical else int(pouch)

    # ------------------------------------------------------------------ static analysis
    def pouch_threshold_voltages_V(self) -> np.ndarray:
        """Zipping threshold voltage ``sqrt(2 m g / C_x(0))`` of every pouch, shape ``(N,)``."""
        p = self.params
        cx0 = np.array([float(s(0.0)) for s in self._Cx_spl])
        return self._expand(np.sqrt(2.0 * p.load_kg * p.g_m_per_s2 / cx0))

    def threshold_voltage_V(self) -> float:
        """
        Zipping threshold voltage in V.

        Below it ``1/2 u^2 C_x(0) < m g`` and the loaded pouches stay on the ``x = 0`` stop.
        ``C_par`` does not change ``C_x`` and hence not the threshold.  With
        ``pouch_spread > 0`` the smallest pouch threshold is returned (the voltage at which
        the total stroke leaves zero).

        Returns
        -------
        float
            ``sqrt(2 m g / C_x(0))`` in V.

        """
        return float(np.min(self.pouch_threshold_voltages_V()))

    def _check_voltage(self, u_V, name='u_V'):
        """Convert to a float array and reject non-finite values."""
        u = np.asarray(u_V, dtype=float)
        if not np.all(np.isfinite(u)):
            raise ValueError(f'{name} must be finite')
        return u

    def pouch_static_strokes_m(self, u_V) -> np.ndarray:
        """
        Equilibrium stroke of every pouch for constant voltages.

        Solves ``k x + m g = 1/2 u^2 C_x(x)`` on the stable branch reached from ``x = 0`` by
        a quasi-static increase of ``u`` (0 at and below the threshold, ``x_max`` if the net
        force still pulls there; the branch selection is in ``doc/hasel_model.md``).

        Parameters
        ----------
        u_V : array_like
            Constant voltages in V (the sign is irrelevant).

        Returns
        -------
        ndarray, shape ``u_V.shape + (N,)``
            Pouch strokes in m.

        """
        u = self._check_voltage(u_V)
        shape = u.shape
        u2 = u.reshape(-1) ** 2
        p = self.params
        mg = p.load_kg * p.g_m_per_s2
        out = np.empty((u2.size, len(self._geo)))
        for b, geo in enumerate(self._geo):
            spl = self._Cx_spl[b]
            xg = spl.x
            k = self._k_b[b]
            cxg = spl(xg)
            with np.errstate(divide='ignore'):
                hold = np.where(cxg > 0.0, 2.0 * (k * xg + mg) / np.where(cxg > 0.0, cxg, 1.0),
                                np.inf)
            hold_max = np.maximum.accumulate(hold)
            first = np.searchsorted(hold_max, u2, side='left')
            xs = np.where(first == 0, 0.0, geo.x_max_m)
            mid = (first > 0) & (first < xg.size)
            if np.any(mid):
                j = first[mid]
                uu = u2[mid]
                x0, x1 = xg[j - 1], xg[j]
                g0 = 0.5 * uu * cxg[j - 1] - k * x0 - mg
                g1 = 0.5 * uu * cxg[j] - k * x1 - mg
                xr = x0 + (x1 - x0) * g0 / (g0 - g1)
                for _ in range(4):  # Newton polish on the spline, kept inside the bracket
                    gv = 0.5 * uu * spl(xr) - k * xr - mg
                    dg = 0.5 * uu * spl(xr, 1) - k
                    step = np.where(dg < 0.0, gv / np.where(dg < 0.0, dg, -1.0), 0.0)
                    xr = np.clip(xr - step, x0, x1)
                xs[mid] = xr
            out[:, b] = xs
        return self._expand(out.T).T.reshape(shape + (self.n_pouches,))

    def static_stroke_m(self, u_V):
        """
        Equilibrium total stroke for constant voltage(s).

        Parameters
        ----------
        u_V : array_like or float
            Constant voltage(s) in V.

        Returns
        -------
        ndarray or float
            ``sum_i x_i`` in m, same shape as ``u_V``: 0 below :meth:`threshold_voltage_V`,
            strictly increasing above it, at most ``N x_max``.  See
            :meth:`pouch_static_strokes_m` for the branch selection.

        """
        s = self.pouch_static_strokes_m(u_V).sum(axis=-1)
        return float(s) if np.ndim(u_V) == 0 else s

    def equilibrium_state(self, u_V: float) -> np.ndarray:
        """
        Equilibrium state for a constant voltage.

        Parameters
        ----------
        u_V : float
            Constant voltage in V.

        Returns
        -------
        ndarray, shape (3N,)
            ``[x_i (static strokes), v_i = 0, Q_i = C(x_i) u]``.

        """
        u = float(self._check_voltage(u_V))
        x = self.pouch_static_strokes_m(u)
        Q = np.array([self.capacitance_F(x[i], i) for i in range(self.n_pouches)]) * u
        return np.concatenate([x, np.zeros(self.n_pouches), Q])

    def rest_state(self) -> np.ndarray:
        """Equilibrium for ``u = 0``: every pouch on the ``x = 0`` stop, at rest, uncharged."""
        return np.zeros(self.state_size)

    # ------------------------------------------------------------------ dynamics
    def rhs(self, state, u_V: float) -> np.ndarray:
        """
        Unconstrained vector field of Eq. ``governing_eq_analytic_HASEL``.

        The stops are not part of it (:meth:`simulate` enforces them); ``C`` and ``C_x``
        are extrapolated smoothly just outside ``[0, x_max]``.

        Parameters
        ----------
        state : array_like, shape (3N,)
            ``[x_i, v_i, Q_i]``.
        u_V : float
            Voltage in V.

        Returns
        -------
        ndarray, shape (3N,)
            Time derivative of the state.

        """
        x, v, Q = self.split_state(state)
        u = float(self._check_voltage(u_V))
        p = self.params
        C = np.empty_like(x)
        Cx = np.empty_like(x)
        for i in range(self.n_pouches):
            b = 0 if self._identical else i
            C[i] = self._C_spl[b](x[i])
            Cx[i] = self._Cx_spl[b](x[i])
        k = self.pouch_k_N_per_m
        force = 0.5 * Q * Q * Cx / (C * C) - k * x - p.c_N_s_per_m * v \
            - p.load_kg * p.g_m_per_s2
        return np.concatenate([v, force / self.inertia_kg, (u - Q / C) / p.R_ohm])

    def linearised_eigenvalues(self, u_V: float) -> np.ndarray:
        """
        Eigenvalues of the Jacobian of :meth:`rhs` at :meth:`equilibrium_state`.

        Central finite differences of the unconstrained vector field; at or below the
        threshold they describe the motion just off the ``x = 0`` stop.

        Parameters
        ----------
        u_V : float
            The constant voltage in V of :meth:`equilibrium_state`.

        Returns
        -------
        ndarray of complex, shape (3N,)
            Eigenvalues in 1/s sorted by decreasing real part (slowest first).

        """
        z0 = self.equilibrium_state(u_V)
        p = self.params
        n = self.n_pouches
        q_scale = max(abs(float(u_V)), 1.0) * (p.C_par_F + self._c_per_m * p.L_e_m)
        scale = np.concatenate([np.full(n, 1e-6 * float(np.max(self._x_max_b))),
                                np.full(n, 1e-6), np.full(n, 1e-7 * q_scale)])
        J = np.empty((3 * n, 3 * n))
        for j in range(3 * n):
            dz = np.zeros(3 * n)
            dz[j] = scale[j]
            J[:, j] = (self.rhs(z0 + dz, u_V) - self.rhs(z0 - dz, u_V)) / (2.0 * scale[j])
        lam = np.linalg.eigvals(J)
        return lam[np.argsort(-lam.real, kind='stable')]

    def _build_tables(self):
        """Uniform-grid tables of ``C``, ``C_x``, ``C_xx`` (and slopes) for the integrator."""
        M = _N_TABLE
        self._tables = []
        for b in range(len(self._geo)):
            xg = np.linspace(0.0, self._x_max_b[b], M)
            vals = np.stack([self._C_spl[b](xg), self._Cx_spl[b](xg),
                             self._Cx_spl[b](xg, 1)], axis=1)
            slopes = np.zeros_like(vals)
            slopes[:-1] = np.diff(vals, axis=0)
            # Python lists: the scalar integrator indexes them much faster than arrays.
            table = np.concatenate([vals, slopes], axis=1).tolist()
            self._tables.append(((M - 1) / self._x_max_b[b], table))
        p = self.params
        m = self.inertia_kg
        self._consts = [
            (m, p.c_N_s_per_m, p.R_ohm, p.load_kg * p.g_m_per_s2, float(self._k_b[b]),
             float(self._x_max_b[b]), self._tables[b][0], self._tables[b][1],
             float(M - 1) - 1e-9, -p.c_N_s_per_m / m)
            for b in range(len(self._geo))]

    def pouch_table(self, pouch: int = 0):
        """
        Return the integrator's lookup table of one pouch (for other plants built on it).

        Parameters
        ----------
        pouch : int, optional
            Pouch index (only matters with ``pouch_spread > 0``).

        Returns
        -------
        inv_dx_per_m : float
            Reciprocal grid spacing in 1/m; row ``i`` covers ``x`` in
            ``[i / inv_dx, (i + 1) / inv_dx]``.
        rows : list of tuple
            Per grid point ``(C, C_x, C_xx, dC, dC_x, dC_xx)`` in F, F/m, F/m^2 and their
            increments to the next row (linear interpolation).
        x_max_m : float
            Largest stroke of the pouch in m.

        """
        b = self._pouch_b(pouch)
        inv_dx, table = self._tables[b]
        return float(inv_dx), table, float(self._x_max_b[b])

    def simulate(self, t_s, u_V, x0=None, max_step_s: float = 2.5e-4,
                 store_state: bool = True) -> Trajectory:
        """
        Simulate the actuator with zero-order-hold input.

        Each output interval is split into equal substeps of at most ``min(max_step_s,
        2 R C_par)``, each one linearly implicit trapezoidal (Rosenbrock) step of a pouch's
        ``(x, v, Q)`` equations; a pouch crossing a stop is put on it with zero velocity.
        The scheme and its accuracy are in ``doc/hasel_model.md``.

        Parameters
        ----------
        t_s : array_like, shape (K,)
            Strictly increasing sample times in s.
        u_V : array_like, shape (K,)
            Input voltage in V at each sample, held until the next sample (the last sample
            is only recorded).
        x0 : array_like, shape (3N,), optional
            Initial state ``[x_i, v_i, Q_i]``; default :meth:`rest_state`.
        max_step_s : float, optional
            Largest integration substep in s (default 0.25 ms).
        store_state : bool, optional
            Store the full state in ``Trajectory.x`` (shape ``(K, 3N)``); default True.

        Returns
        -------
        Trajectory
            ``y`` is the total stroke ``sum_i x_i`` in m, ``x`` the state at every sample.

        """
        return self._simulate(t_s, u_V, x0, max_step_s, store_state, reduce=True)

    def _simulate(self, t_s, u_V, x0, max_step_s, store_state, reduce):
        """Implement :meth:`simulate`; ``reduce=False`` integrates every pouch separately."""
        t, u = sampled_input(t_s, u_V, 'u_V')
        if not np.isfinite(max_step_s) or max_step_s <= 0.0:
            raise ValueError(f'max_step_s must be finite and > 0, got {max_step_s!r}')
        n = self.n_pouches
        z0 = self.rest_state() if x0 is None else np.asarray(x0, dtype=float).reshape(-1)
        if z0.shape != (3 * n,):
            raise ValueError(f'x0 must have {3 * n} entries, got shape {z0.shape}')
        if not np.all(np.isfinite(z0)):
            raise ValueError('x0 must be finite')
        xs, vs, Qs = self.split_state(z0)
        if np.any(xs < 0.0) or np.any(xs > self.x_max_m):
            raise ValueError('x0 strokes must lie within [0, x_max]')
        h_max = min(float(max_step_s), 2.0 * self.params.R_ohm * self.params.C_par_F)
        nsub = np.maximum(1, np.ceil(np.diff(t) / h_max - 1e-9)).astype(int).tolist()
        dts = np.diff(t).tolist()
        u_list = u.tolist()
        states = np.empty((len(t), 3, n))
        same = self._identical and np.all(xs == xs[0]) and np.all(vs == vs[0]) \
            and np.all(Qs == Qs[0])
        todo = [0] if (reduce and same) else range(n)
        for i in todo:
            b = 0 if self._identical else i
            states[:, :, i] = self._integrate_pouch(
                b, float(xs[i]), float(vs[i]), float(Qs[i]), dts, nsub, u_list)
        if reduce and same:
            states[:, :, 1:] = states[:, :, :1]
        y = states[:, 0, :].sum(axis=1)
        full = states.reshape(len(t), 3 * n) if store_state else None
        return Trajectory(t_s=t, u=u, y=y, x=full)

    def _integrate_pouch(self, b, x, v, Q, dts, nsub, u_list):
        """Integrate one pouch with scalar arithmetic; return its states, shape ``(K, 3)``."""
        advance = self._advance
        out = [(x, v, Q)]
        append = out.append
        for j, dt in enumerate(dts):
            ns = nsub[j]
            x, v, Q = advance(b, x, v, Q, u_list[j], dt / ns, ns)
            append((x, v, Q))
        return np.array(out)

    def substeps_per_sample(self, T_s_s: float, max_step_s: float = 2.5e-4) -> int:
        """
        Return the number of substeps :meth:`simulate` takes per sample of ``T_s_s`` s.

        Parameters
        ----------
        T_s_s : float
            Sample period in s.
        max_step_s : float, optional
            Largest substep in s, as in :meth:`simulate`.

        Returns
        -------
        int
            ``max(1, ceil(T_s / min(max_step_s, 2 R C_par)))``.

        """
        h_max = min(float(max_step_s), 2.0 * self.params.R_ohm * self.params.C_par_F)
        return max(1, int(np.ceil(float(T_s_s) / h_max - 1e-9)))

    def advance_pouch(self, x_m: float, v_m_per_s: float, Q_C: float, u_V: float, h_s: float,
                      n_sub: int, pouch: int = 0, force_N: float = 0.0,
                      dQ_max_C: float = math.inf, R_bleed_pouch_ohm: float = 0.0):
        """
        Advance one pouch ``n_sub`` substeps of ``h_s`` s with the voltage held.

        The integrator of :meth:`simulate` (one linearly implicit trapezoidal step per
        substep, inelastic stops), for plants that step sample by sample
        (:class:`hasel_ssm_ros.plant.muscle.SingleMuscle`); no input checks.

        Parameters
        ----------
        x_m, v_m_per_s, Q_C : float
            Stroke, velocity and charge of the pouch.
        u_V : float
            Voltage in V, held over the ``n_sub`` substeps.
        h_s : float
            Substep in s.
        n_sub : int
            Number of substeps.
        pouch : int, optional
            Pouch index (only matters with ``pouch_spread > 0``).
        force_N : float, optional
            An extra force on the pouch in N, held over the substeps (positive contracts):
            the rig's friction and creep (:class:`hasel_ssm_ros.plant.muscle.MuscleRig`).
        dQ_max_C : float, optional
            Largest charge increase per substep in C, the amplifier's current limit
            (:func:`hasel_ssm_ros.plant.amplifier.charge_limit_C`; default none).
        R_bleed_pouch_ohm : float, optional
            ``N R_bleed`` in ohm of a source-only amplifier: the charge falls no faster than
            through ``R + N R_bleed`` (default 0: the amplifier sinks current).

        Returns
        -------
        tuple of float
            ``(x_m, v_m_per_s, Q_C)`` after the substeps.

        """
        return self._advance(self._pouch_b(pouch), x_m, v_m_per_s, Q_C, u_V, h_s, n_sub,
                             force_N, dQ_max_C, R_bleed_pouch_ohm)

    def _advance(self, b, x, v, Q, uj, h, ns, force=0.0, dq_max=math.inf, r_bleed=0.0):
        """Take ``ns`` substeps of ``h`` of pouch ``b`` (scalar hot path of the integrator)."""
        m, c, R, mg, k, x_max, inv_dx, table, top, av = self._consts[b]
        mg -= force
        h_bleed = h / (R + r_bleed) if r_bleed > 0.0 else 0.0
        g = 0.5 * h
        for _ in range(ns):
            s = x * inv_dx
            if s < 0.0:
                s = 0.0
            elif s > top:
                s = top
            i = int(s)
            fr = s - i
            C0, Cx0, Cxx0, dC, dCx, dCxx = table[i]
            C = C0 + fr * dC
            Cx = Cx0 + fr * dCx
            Cxx = Cxx0 + fr * dCxx
            iC = 1.0 / C
            qc = Q * Cx * iC * iC
            # f = (v, a, dQ/dt); Jacobian rows (0 1 0), (ax av aQ), (qx 0 qQ).
            f2 = (0.5 * Q * qc - k * x - c * v - mg) / m
            f3 = (uj - Q * iC) / R
            ax = -(k - 0.5 * Q * Q * iC * iC * (Cxx - 2.0 * Cx * Cx * iC)) / m
            aQ = qc / m
            qx = qc / R
            dq = 1.0 + g * iC / R
            hf1 = h * v
            hf3 = h * f3
            lhs = 1.0 - g * av - g * g * ax - g * g * g * aQ * qx / dq
            dv = (h * f2 + g * ax * hf1 + g * aQ * (hf3 + g * qx * hf1) / dq) / lhs
            xn = x + hf1 + g * dv
            if xn <= 0.0:
                xn = 0.0
                v = 0.0
            elif xn >= x_max:
                xn = x_max
                v = 0.0
            else:
                v += dv
            dQ = (hf3 + g * qx * (xn - x)) / dq
            if dQ > dq_max:   # the amplifier's current limit
                dQ = dq_max
            elif h_bleed > 0.0 and dQ < 0.0:   # source-only: down through the bleed at most
                floor = Q * (math.exp(-h_bleed * iC) - 1.0)
                if dQ < floor:
                    dQ = floor
            Q += dQ
            x = xn
        return x, v, Q
