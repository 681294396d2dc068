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
The trainer's core: fit the slow manifold ``s = g(u)`` to a recorded forced response.

A forced-response bag holds ``joint_states`` (the observable ``s``, ``position[0]``: the joint
angle in rad, or a single muscle's stroke in m) and ``muscle_command`` (the supervisor's
output, a ``MuscleCommand``: ``voltage_v = [V_R, V_L]`` in V on the antagonistic joint,
``[V]`` for a single muscle; :mod:`hasel_ssm_ros.interfaces`; older bags' ``JointState``
layout, the voltages in ``effort``, still reads), both stamped with the joint-state sample
they belong to: a command stamped ``t_k`` was computed from sample ``k`` and acts after it.
:func:`load_forced_trajectory` pairs each sample with the input ``u`` that was held while it
was reached (zero-order hold; ``u = V_R - V_L`` on the joint), :func:`train` fits the model
on the first part and scores it (NMTE) on the held-out rest;
:func:`hasel_ssm_ros.io.params.write_params_yaml` stores it as a ``--params-file``.

With ``model_type='rate_aware'`` (our extension, not the paper's) the same samples also give
the first-order lag ``s + tau(s) ds/dt = g(u)``
(:class:`~hasel_ssm_ros.model.rate_aware.RateAwareModel`, whose feedforward is
``V_ff = g^{-1}(s_d + tau(s_d) ds_d/dt)``); its held-out NMTE is that of its simulated
trajectory (from the last training sample), printed beside the static SM's; when it does not
beat the static SM there, the static SM is kept and the result says so.  The default,
``'slow_manifold'``, is the paper's static SM.

The model's calibrated range ``[u_min, u_max]`` is the span of the training input (the
inverse never leaves what was excited), within the declared range (``[-V_max, V_max]`` on
the joint, ``[V_min, V_max]`` for a single muscle), which the data may not exceed.  The
order is chosen by cross-validation over contiguous blocks of the recording unless fixed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Optional

from hasel_ssm_ros.interfaces import (ANTAGONISTIC, check_layout, DEFAULT_JOINT_NAME,
                                      muscle_names, SINGLE, TOPIC_JOINT_STATES,
                                      TOPIC_MUSCLE_COMMAND)
from hasel_ssm_ros.io.bags import BagError, read_joint_states, read_muscle_commands
from hasel_ssm_ros.io.files import PathLike
from hasel_ssm_ros.limits import V_MAX_V, V_MIN_V
from hasel_ssm_ros.model.hysteresis import HysteresisModel
from hasel_ssm_ros.model.metrics import nmte
from hasel_ssm_ros.model.rate_aware import RateAwareModel
from hasel_ssm_ros.model.slow_manifold import DEFAULT_MAX_ORDER, ModelError, SlowManifold
import numpy as np

MIN_SAMPLES_PER_COEFFICIENT = 20
"""Training needs at least this many samples per polynomial coefficient (``order + 1``)."""
MIN_SPAN_FRACTION = 0.05
"""The training input must span at least this fraction of the declared range."""
RANGE_TOLERANCE = 0.01
"""Inputs beyond the declared range by more than this fraction of its width are refused."""
CV_FOLDS = 5
"""Contiguous blocks of the training part used by the cross-validated order choice."""
MAX_ORDER = 15
"""Highest fixed order the trainer accepts."""
MODEL_TYPES = ('slow_manifold', 'rate_aware', 'hysteresis', 'hysteresis_dynamic', 'auto')
"""What :func:`train` fits: the paper's static SM, the rate-aware first-order lag model, the SM
behind a Prandtl-Ishlinskii operator (without or with second-order load dynamics), or
``'auto'``: every one of them, keeping the best on the held-out part."""
FITTED_TYPES = MODEL_TYPES[:-1]
"""The model types ``'auto'`` fits and compares."""
MIN_DYNAMIC_GAIN = 0.02
"""Least relative drop of the held-out NMTE for which a model richer than the static SM is
kept over it (2 %: a smaller gain is the smoothing of its fit, not its dynamics)."""
MIN_HYSTERESIS_ORDER = 3
"""Least polynomial order of ``g`` behind the hysteresis operator when the order is chosen by
cross-validation (the operator bends the input, so the SM's order on the raw input is only a
floor); a fixed ``order`` is used as given."""
MAX_GAP_FACTOR = 3.0
"""A rate-aware fit refuses a recording with a sample gap over this many median periods."""


def parse_model_type(value) -> str:
    """
    Return the model type asked for, one of :data:`MODEL_TYPES`.

    Raises
    ------
    ModelError
        Anything else, in one line.

    """
    if not isinstance(value, str) or value.strip().lower() not in MODEL_TYPES:
        raise ModelError(f'model_type must be one of {list(MODEL_TYPES)}, got {value!r}')
    return value.strip().lower()


def parse_order(value) -> Optional[int]:
    """
    Return the polynomial order asked for: None for ``'auto'``, else an int in 1..MAX_ORDER.

    Parameters
    ----------
    value : str or int
        ``'auto'`` (cross-validated choice of ``1..7``), an integer, or its text (``'5'``).

    Raises
    ------
    ModelError
        Anything else, in one line.

    """
    if isinstance(value, str):
        text = value.strip().lower()
        if text == 'auto':
            return None
        if text.isdigit():
            value = int(text)
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_ORDER:
        raise ModelError(f"order must be 'auto' or an integer in 1..{MAX_ORDER}, got "
                         f'{value!r}')
    return value


def _strictly_increasing(stamps: np.ndarray, bag: PathLike, topic: str) -> None:
    """Refuse stamps that do not strictly increase, naming the first offending index."""
    bad = np.flatnonzero(np.diff(stamps) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise BagError(f'bag {bag}: topic {topic}: header stamps do not increase at message '
                       f'{i} ({int(stamps[i])} ns after {int(stamps[i - 1])} ns)')


def load_forced_trajectory(path: PathLike, input_topic: str = TOPIC_MUSCLE_COMMAND,
                           output_topic: str = TOPIC_JOINT_STATES,
                           joint_name: str = DEFAULT_JOINT_NAME, muscles: str = ANTAGONISTIC
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Read a forced response from a bag as aligned ``(t, u, s)`` arrays.

    Each joint-state sample at stamp ``t`` is paired with the last command stamped strictly
    before ``t`` (zero-order hold: the command computed from a sample acts after it, so the
    sample it was computed from never sees it).  Samples before the first command are
    dropped; the last command is held to the end of the recording.

    Parameters
    ----------
    path : str or pathlib.Path
        The bag (folder or storage file).
    input_topic : str
        ``MuscleCommand`` with ``name = muscle_names(joint_name, muscles)``: ``voltage_v =
        [V_R, V_L]`` in V (antagonistic) or ``[V]`` (single); or, in bags written before
        the typed messages, a ``JointState`` with the voltages in ``effort``
        (:func:`~hasel_ssm_ros.io.bags.read_muscle_commands`).
    output_topic : str
        ``JointState`` with ``name[0] = joint_name`` and ``position[0] = s`` (rad or m).
    joint_name : str
        The joint's (or the single muscle's) name.
    muscles : str
        ``'antagonistic'`` or ``'single'`` (:data:`hasel_ssm_ros.interfaces.MUSCLES`).

    Returns
    -------
    t_s : numpy.ndarray
        Sample times in s, from the first kept sample (0.0).
    u_V : numpy.ndarray
        Input held at each sample, in V: ``u = V_R - V_L`` (signed) on the joint, the
        muscle's voltage for a single muscle.
    s : numpy.ndarray
        The observable at each sample (rad or m, as recorded).

    Raises
    ------
    BagError
        Anything :func:`~hasel_ssm_ros.io.bags.read_joint_states` refuses; muscle names other
        than ``muscle_names(joint_name, muscles)``; a joint name other than ``joint_name``; missing
        effort or position; joint-state stamps that do not strictly increase; command
        stamps that decrease; no overlap in time; fewer than two aligned samples.

    """
    cmd = read_muscle_commands(path, input_topic)
    want = list(muscle_names(joint_name, muscles))
    if cmd.name != want:
        other = ANTAGONISTIC if muscles == SINGLE else SINGLE
        hint = ''
        if cmd.name == list(muscle_names(joint_name, other)):
            hint = f' (a bag of the {other!r} layout: set muscles: {other})'
        raise BagError(f'bag {path}: topic {cmd.topic}: names are {cmd.name}, expected {want} '
                       f'for joint {joint_name!r} with muscles: {muscles}{hint}')
    if cmd.effort.shape[1] != len(want):
        raise BagError(f'bag {path}: topic {cmd.topic}: voltage_v has {cmd.effort.shape[1]} '
                       f'values, expected {"[V_R, V_L]" if len(want) == 2 else "[V]"} in V')
    js = read_joint_states(path, output_topic)
    if not js.name or js.name[0] != joint_name:
        raise BagError(f'bag {path}: topic {js.topic}: name[0] is '
                       f'{js.name[0] if js.name else None!r}, expected {joint_name!r} '
                       f'(names {js.name})')
    if js.position.shape[1] == 0:
        raise BagError(f'bag {path}: topic {js.topic}: position is empty, expected theta')
    _strictly_increasing(js.stamp_ns, path, js.topic)
    back = np.flatnonzero(np.diff(cmd.stamp_ns) < 0)
    if back.size:
        i = int(back[0]) + 1
        raise BagError(f'bag {path}: topic {cmd.topic}: header stamps go back at message {i} '
                       f'({int(cmd.stamp_ns[i])} ns after {int(cmd.stamp_ns[i - 1])} ns)')
    u_cmd = cmd.effort[:, 0] - cmd.effort[:, 1] if len(want) == 2 else cmd.effort[:, 0]
    idx = np.searchsorted(cmd.stamp_ns, js.stamp_ns, side='left') - 1
    keep = idx >= 0
    if not np.any(keep):
        raise BagError(
            f'bag {path}: {js.topic} and {cmd.topic} do not overlap in time: joint states '
            f'[{js.stamp_ns[0] * 1e-9:.9f}, {js.stamp_ns[-1] * 1e-9:.9f}] s, commands from '
            f'{cmd.stamp_ns[0] * 1e-9:.9f} s')
    if np.count_nonzero(keep) < 2:
        raise BagError(f'bag {path}: only {np.count_nonzero(keep)} joint-state sample follows '
                       f'the first command on {cmd.topic}; need at least 2')
    stamps = js.stamp_ns[keep]
    t_s = (stamps - stamps[0]).astype(float) * 1e-9
    return t_s, u_cmd[idx[keep]], js.position[keep, 0].astype(float)


@dataclass(frozen=True)
class TrainResult:
    """
    Outcome of :func:`train`.

    Attributes
    ----------
    model : SlowManifold or RateAwareModel
        The fitted ``s = g(u)`` (V -> rad or m), or the rate-aware model around it.
    nmte_holdout : float
        NMTE (fraction) of the model on the held-out part (the rate-aware model's simulated
        trajectory).
    n_train, n_holdout : int
        Aligned samples used for the fit and for the score.
    u_range : tuple of float
        Calibrated input range in V: the span of the training input.
    source : str
        The bag.
    declared_range : tuple of float
        The range the input had to stay within, in V.
    cv_nmte_by_order : dict
        Order -> cross-validated NMTE (fraction) when the order was chosen ('auto'), else {}.
    model_type : str
        The type kept, one of :data:`FITTED_TYPES`.
    nmte_by_model : dict
        Held-out NMTE (fraction) per model type fitted: the static SM's always, and the
        requested type's (every type's with ``'auto'``).
    requested_model_type : str
        The ``model_type`` asked for; differs from :attr:`model_type` when a dynamic model
        did not beat the static SM on the held-out part and the static SM was kept.
    note : str
        Why the static SM was kept, or (``'auto'``) which type won and every score; one
        line, else empty.
    models_by_type : dict
        Every model fitted, by type (the keys of :attr:`nmte_by_model`).
    T_s_s : float
        The joint states' median sample period in s (None when only the SM was fitted).

    """

    model: object
    nmte_holdout: float
    n_train: int
    n_holdout: int
    u_range: tuple
    source: str
    declared_range: tuple = ()
    cv_nmte_by_order: dict = field(default_factory=dict)
    model_type: str = 'slow_manifold'
    nmte_by_model: dict = field(default_factory=dict)
    requested_model_type: str = ''
    note: str = ''
    models_by_type: dict = field(default_factory=dict)
    T_s_s: Optional[float] = None


def train(path: PathLike, input_topic: str = TOPIC_MUSCLE_COMMAND,
          output_topic: str = TOPIC_JOINT_STATES, joint_name: str = DEFAULT_JOINT_NAME,
          order='auto', monotone: bool = True, holdout_fraction: float = 0.25,
          u_range: Optional[tuple] = None, V_max_V: float = V_MAX_V,
          muscles: str = ANTAGONISTIC, output_unit: Optional[str] = None,
          V_min_V: float = V_MIN_V, max_order: int = DEFAULT_MAX_ORDER,
          model_type: str = 'slow_manifold', tau_order: int = 0) -> TrainResult:
    """
    Fit the slow manifold to a forced-response bag and score it on its held-out end.

    Parameters
    ----------
    path : str or pathlib.Path
        The bag (see :func:`load_forced_trajectory`).
    input_topic, output_topic : str
        Command and joint-state topics.
    joint_name : str
        The joint's (or the single muscle's) name.
    order : 'auto' or int
        Polynomial order of ``g``; ``'auto'`` (the default) takes the order ``1..max_order``
        with the lowest NMTE in a cross-validation over ``CV_FOLDS`` contiguous blocks of the
        training part (the smallest within 0.5 % of the best), see
        :meth:`SlowManifold.fit`.
    monotone : bool
        Fit under a monotonicity constraint (else a fit that folds back on the calibrated
        range is refused).
    holdout_fraction : float
        Fraction of the aligned samples, at the end of the recording, held out for the score;
        in (0, 1).
    u_range : (float, float), optional
        Declared input range in V; default ``(-V_max_V, V_max_V)`` on the antagonistic joint
        and ``(V_min_V, V_max_V)`` for a single muscle.  The model's calibrated range is the
        training input's span within it.
    V_max_V, V_min_V : float
        Voltage limits defining the default declared range, in V.
    muscles : str
        ``'antagonistic'`` or ``'single'``.
    output_unit : str, optional
        Unit of the observable carried by the model, ``'rad'`` or ``'m'``; default ``'rad'``
        on the joint and ``'m'`` (a stroke) for a single muscle.
    max_order : int
        Highest order the cross-validation tries.
    model_type : str
        ``'slow_manifold'`` (the paper's static SM, the default), ``'rate_aware'`` (the
        first-order lag model around it), ``'hysteresis'`` (the SM behind a
        Prandtl-Ishlinskii operator, :class:`~hasel_ssm_ros.model.hysteresis.HysteresisModel`),
        ``'hysteresis_dynamic'`` (that with second-order load dynamics) or ``'auto'`` (all of
        them, the best held-out kept); every type but the SM needs uniformly sampled joint
        states, and the hysteresis types assume the recording starts at rest at 0 V.  A
        model whose held-out NMTE does not beat the static SM's by :data:`MIN_DYNAMIC_GAIN`
        of it is not kept: the result then carries the static SM, ``model_type``
        ``'slow_manifold'`` and a :attr:`TrainResult.note` saying why.
    tau_order : int
        Polynomial order of ``tau(s)`` for ``'rate_aware'`` (0: a constant).

    Returns
    -------
    TrainResult
        The model, its held-out NMTE and (for ``'auto'``) each order's CV error.

    Raises
    ------
    BagError
        The bag cannot be read or aligned (see :func:`load_forced_trajectory`), has fewer
        than ``20 (order + 1)`` training samples, its input leaves the declared range by more
        than 1 % of its width, or its training input has fewer than ``order + 1`` distinct
        levels or spans less than 5 % of the declared range.
    ModelError
        Bad arguments, a fit that fails or is not monotone, or an undefined NMTE.

    """
    fixed = parse_order(order)
    model_type = parse_model_type(model_type)
    if not (isinstance(holdout_fraction, (int, float)) and 0.0 < holdout_fraction < 1.0):
        raise ModelError(f'holdout_fraction must be in (0, 1), got {holdout_fraction!r}')
    if output_unit is None:
        output_unit = 'm' if muscles == SINGLE else 'rad'
    try:
        check_layout(muscles, output_unit)
    except ValueError as err:
        raise ModelError(str(err)) from None
    if u_range is None:
        for name, value in (('V_max_V', V_max_V), ('V_min_V', V_min_V)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ModelError(f'{name} must be finite and >= 0, got {value!r}')
        if not V_max_V > 0:
            raise ModelError(f'V_max_V must be finite and > 0, got {V_max_V!r}')
        u_range = (-float(V_max_V), float(V_max_V)) if muscles == ANTAGONISTIC else \
            (float(V_min_V), float(V_max_V))
    lo, hi = (float(v) for v in u_range)
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
        raise ModelError(f'u_range must be finite and increasing, got {tuple(u_range)}')
    t_s, u, s = load_forced_trajectory(path, input_topic, output_topic, joint_name, muscles)
    tol = RANGE_TOLERANCE * (hi - lo)
    if float(np.min(u)) < lo - tol or float(np.max(u)) > hi + tol:
        raise BagError(f'bag {path}: the input spans [{np.min(u):.6g}, {np.max(u):.6g}] V, '
                       f'beyond the declared range [{lo:g}, {hi:g}] V (V_min_V / V_max_V): '
                       'declare the range the rig was driven over')
    n_hold = int(round(holdout_fraction * u.size))
    n_train = u.size - n_hold
    need_order = fixed if fixed is not None else 1
    need = MIN_SAMPLES_PER_COEFFICIENT * (need_order + 1)
    if n_train < need or n_hold < 1:
        raise BagError(f'bag {path}: {u.size} aligned samples give {n_train} for training and '
                       f'{n_hold} held out; order {need_order} needs at least {need} for '
                       'training and one held out')
    u_fit, s_fit = u[:n_train], s[:n_train]
    levels = np.unique(u_fit).size
    u_lo, u_hi = max(float(np.min(u_fit)), lo), min(float(np.max(u_fit)), hi)
    if levels < need_order + 1 or u_hi - u_lo < MIN_SPAN_FRACTION * (hi - lo):
        raise BagError(f'bag {path}: the training input has {levels} distinct levels over '
                       f'[{np.min(u_fit):.6g}, {np.max(u_fit):.6g}] V; order {need_order} '
                       f'needs at least {need_order + 1} levels spanning '
                       f'{100 * MIN_SPAN_FRACTION:g} % of the declared range [{lo:g}, {hi:g}] '
                       'V (excite the joint over more of its range)')
    if fixed is None:
        # the CV tries orders up to what the data can carry
        max_order = max(1, min(int(max_order), n_train // MIN_SAMPLES_PER_COEFFICIENT - 1,
                               levels - 1))
    sm_args = {'order': fixed, 'max_order': max_order, 'monotone': monotone, 'input_unit': 'V',
               'output_unit': output_unit, 'u_range': (u_lo, u_hi), 'n_folds_single': CV_FOLDS}
    model = SlowManifold.fit([(u_fit, s_fit)], **sm_args)
    sm_args['tau_order'] = tau_order
    try:
        scores = {'slow_manifold': nmte(s[n_train:], model.predict(u[n_train:]))}
    except ValueError as err:
        raise ModelError(f'bag {path}: the held-out NMTE is undefined: {err}') from None
    cv = dict(model.fit_info.get('cv_nmte_by_order', {}))
    static = model
    wanted = FITTED_TYPES[1:] if model_type == 'auto' else \
        ((model_type,) if model_type != 'slow_manifold' else ())
    models = {'slow_manifold': static}
    T_s_s = _sample_period(t_s, path) if wanted else None
    failed = {}
    for kind in wanted:
        try:
            models[kind], scores[kind] = _fit_type(kind, u, s, n_train, T_s_s, sm_args,
                                                   static)
        except (ModelError, ValueError) as exc:
            if model_type != 'auto':
                raise ModelError(f'bag {path}: model_type {kind}: '
                                 f'{" ".join(str(exc).split())}') from None
            failed[kind] = ' '.join(str(exc).split())    # auto: compare the others
    kept = min(scores, key=scores.get)
    note = ''
    if kept != 'slow_manifold' and \
            not scores[kept] < (1.0 - MIN_DYNAMIC_GAIN) * scores['slow_manifold']:
        # a richer model that does not beat the static SM where neither was fitted is not
        # worth its state: keep the SM (and say so)
        note = (f'model_type {kept}: held-out NMTE {100.0 * scores[kept]:.3g} % does not '
                f'beat the static SM\'s {100.0 * scores["slow_manifold"]:.3g} % by '
                f'{100 * MIN_DYNAMIC_GAIN:g} % of it; kept the static SM')
        kept = 'slow_manifold'
    elif model_type not in ('auto', kept):
        note = (f'model_type {model_type}: held-out NMTE {100.0 * scores[model_type]:.3g} % '
                f'does not beat the static SM\'s {100.0 * scores["slow_manifold"]:.3g} %; kept '
                'the static SM')
    elif model_type == 'auto':
        note = (f'model_type auto: {kept} has the lowest held-out NMTE (' +
                ', '.join(f'{k} {100.0 * v:.3g} %' for k, v in scores.items()) + ')')
    if failed:
        note += ''.join(f'; {k} not fitted: {why}' for k, why in failed.items())
    return TrainResult(models[kept], scores[kept], n_train, n_hold, (u_lo, u_hi), str(path),
                       (lo, hi), cv, kept, scores, model_type, note, models, T_s_s)


def predict_trajectory(model, u, T_s_s: Optional[float] = None, s0: Optional[float] = None):
    """
    Return the observable a model of any type predicts along a sampled input ``u`` in V.

    The static SM is ``g(u)``; the rate-aware model integrates its lag from ``s0`` (default
    ``g(u[0])``); a hysteresis model runs its operator from rest at 0 V (and its dynamics from
    rest).  ``T_s_s`` (s) is needed by the dynamic types.
    """
    u = np.asarray(u, dtype=float)
    if isinstance(model, SlowManifold):
        return np.asarray(model.predict(u), dtype=float)
    if isinstance(model, RateAwareModel):
        return model.simulate(u, T_s_s, s0=s0)
    return model.simulate(u, T_s_s)


def _fit_type(kind: str, u, s, n_train: int, T_s_s: float, sm_args: dict, static):
    """Fit one model type on the training part; return it and its held-out NMTE."""
    u_fit, s_fit = u[:n_train], s[:n_train]
    if kind == 'rate_aware':
        args = {k: v for k, v in sm_args.items() if k != 'tau_order'}
        model = RateAwareModel.fit([(u_fit, s_fit)], T_s_s, tau_order=sm_args['tau_order'],
                                   **{**args, 'order': static.order})
        sim = predict_trajectory(model, u[n_train:], T_s_s, s0=float(s[n_train - 1]))
        return model, nmte(s[n_train:], sim)
    # a fixed order is the user's; the cross-validated one is a floor (the operator bends
    # the input, so a low order on the raw input may be too low on Gamma)
    order = static.order if sm_args['order'] is not None else min(
        max(static.order, MIN_HYSTERESIS_ORDER), max(sm_args['max_order'], static.order))
    model = HysteresisModel.fit([(u_fit, s_fit)], T_s_s, dynamic=kind == 'hysteresis_dynamic',
                                order=order, output_unit=sm_args['output_unit'],
                                u_range=sm_args['u_range'])
    # the operator's state at the held-out part comes from the (known) training input: the
    # whole recording is simulated from rest and scored on its held-out end
    sim = predict_trajectory(model, u, T_s_s)
    return model, nmte(s[n_train:], sim[n_train:])


def _sample_period(t_s: np.ndarray, path: PathLike) -> float:
    """Return the median sample period in s, refusing gaps (the lag fit differentiates)."""
    dt = np.diff(t_s)
    period = float(np.median(dt))
    if not period > 0.0:
        raise BagError(f'bag {path}: the joint states have no sample period')
    worst = float(np.max(dt))
    if worst > MAX_GAP_FACTOR * period:
        i = int(np.argmax(dt))
        raise BagError(f'bag {path}: a gap of {1e3 * worst:.3g} ms after sample {i} '
                       f'(median period {1e3 * period:.3g} ms): the rate-aware fit needs '
                       f'uniformly sampled joint states (no gap over {MAX_GAP_FACTOR:g} '
                       'periods); record again or train model_type slow_manifold')
    return period
