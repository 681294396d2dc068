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
The trainer's core: fit the slow manifold ``theta = g(u)`` to a recorded forced response.

A forced-response bag holds ``joint_states`` (the encoder, ``position[0]`` in rad) and
``muscle_command`` (the supervisor's output, ``effort = [V_R, V_L]`` in V), both stamped with
the joint-state sample they belong to: a command stamped ``t_k`` was computed from sample
``k`` and acts after it.  :func:`load_forced_trajectory` pairs each sample with the signed
input ``u = V_R - V_L`` that was held while it was reached (zero-order hold), :func:`train`
fits the model on the first part and scores it (NMTE) on the held-out rest;
:func:`hasel_ssm_ros.io.params.write_params_yaml` stores it as a ``--params-file``.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Optional

from hasel_ssm_ros.interfaces import (DEFAULT_JOINT_NAME, side_names, TOPIC_JOINT_STATES,
                                      TOPIC_MUSCLE_COMMAND)
from hasel_ssm_ros.io.bags import BagError, read_joint_states
from hasel_ssm_ros.io.files import PathLike
from hasel_ssm_ros.limits import V_MAX_V
from hasel_ssm_ros.model.metrics import nmte
from hasel_ssm_ros.model.slow_manifold import ModelError, SlowManifold
import numpy as np

MIN_SAMPLES_PER_COEFFICIENT = 20
"""Training needs at least this many samples per polynomial coefficient (``order + 1``)."""
MIN_SPAN_FRACTION = 0.05
"""The training input must span at least this fraction of the requested ``u_range``."""


def _strictly_increasing(stamps: np.ndarray, bag: PathLike, topic: str) -> None:
    """Refuse stamps that do not strictly increase, naming the first offending index."""
    bad = np.flatnonzero(np.diff(stamps) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise BagError(f'bag {bag}: topic {topic}: header stamps do not increase at message '
                       f'{i} ({int(stamps[i])} ns after {int(stamps[i - 1])} ns)')


def load_forced_trajectory(path: PathLike, input_topic: str = TOPIC_MUSCLE_COMMAND,
                           output_topic: str = TOPIC_JOINT_STATES,
                           joint_name: str = DEFAULT_JOINT_NAME
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Read a forced response from a bag as aligned ``(t, u, theta)`` arrays.

    Each joint-state sample at stamp ``t`` is paired with the last command stamped strictly
    before ``t`` (zero-order hold: the command computed from a sample acts after it, so the
    sample it was computed from never sees it).  Samples before the first command are
    dropped; the last command is held to the end of the recording.

    Parameters
    ----------
    path : str or pathlib.Path
        The bag (folder or storage file).
    input_topic : str
        Two-entry ``JointState`` with ``name = [<joint>_right, <joint>_left]`` and
        ``effort = [V_R, V_L]`` in V.
    output_topic : str
        ``JointState`` with ``name[0] = joint_name`` and ``position[0] = theta`` in rad.
    joint_name : str
        The joint's name.

    Returns
    -------
    t_s : numpy.ndarray
        Sample times in s, from the first kept sample (0.0).
    u_V : numpy.ndarray
        Signed input ``u = V_R - V_L`` held at each sample, in V.
    theta_rad : numpy.ndarray
        Joint angle at each sample, in rad.

    Raises
    ------
    BagError
        Anything :func:`~hasel_ssm_ros.io.bags.read_joint_states` refuses; muscle names other
        than ``<joint>_right, <joint>_left``; a joint name other than ``joint_name``; missing
        effort or position; joint-state stamps that do not strictly increase; command
        stamps that decrease; no overlap in time; fewer than two aligned samples.

    """
    cmd = read_joint_states(path, input_topic)
    want = list(side_names(joint_name))
    if cmd.name != want:
        raise BagError(f'bag {path}: topic {cmd.topic}: names are {cmd.name}, expected {want} '
                       f'for joint {joint_name!r}')
    if cmd.effort.shape[1] != 2:
        raise BagError(f'bag {path}: topic {cmd.topic}: effort is empty, expected [V_R, V_L]')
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
    u_cmd = cmd.effort[:, 0] - cmd.effort[:, 1]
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
    model : SlowManifold
        The fitted ``theta = g(u)`` (V -> rad).
    nmte_holdout : float
        NMTE (fraction) of the model on the held-out part.
    n_train, n_holdout : int
        Aligned samples used for the fit and for the score.
    u_range : tuple of float
        Calibrated input range in V.
    source : str
        The bag.

    """

    model: SlowManifold
    nmte_holdout: float
    n_train: int
    n_holdout: int
    u_range: tuple
    source: str


def train(path: PathLike, input_topic: str = TOPIC_MUSCLE_COMMAND,
          output_topic: str = TOPIC_JOINT_STATES, joint_name: str = DEFAULT_JOINT_NAME,
          order: int = 7, monotone: bool = True, holdout_fraction: float = 0.25,
          u_range: Optional[tuple] = None, V_max_V: float = V_MAX_V) -> TrainResult:
    """
    Fit the slow manifold to a forced-response bag and score it on its held-out end.

    Parameters
    ----------
    path : str or pathlib.Path
        The bag (see :func:`load_forced_trajectory`).
    input_topic, output_topic : str
        Command and joint-state topics.
    joint_name : str
        The joint's name.
    order : int
        Polynomial order of ``g``.
    monotone : bool
        Fit under a monotonicity constraint (else a non-monotone least-squares fit is
        refused).
    holdout_fraction : float
        Fraction of the aligned samples, at the end of the recording, held out for the score;
        in (0, 1).
    u_range : (float, float), optional
        Calibrated input range in V; default ``(-V_max_V, V_max_V)``.
    V_max_V : float
        Voltage limit defining the default range.

    Returns
    -------
    TrainResult
        The model and its held-out NMTE.

    Raises
    ------
    BagError
        The bag cannot be read or aligned (see :func:`load_forced_trajectory`), has fewer
        than ``20 (order + 1)`` training samples, or its training input has fewer than
        ``order + 1`` distinct levels or spans less than 5 % of ``u_range``.
    ModelError
        Bad arguments, a fit that fails or is not monotone, or an undefined NMTE.

    """
    if isinstance(order, bool) or not isinstance(order, int) or order < 1:
        raise ModelError(f'order must be an integer >= 1, got {order!r}')
    if not (isinstance(holdout_fraction, (int, float)) and 0.0 < holdout_fraction < 1.0):
        raise ModelError(f'holdout_fraction must be in (0, 1), got {holdout_fraction!r}')
    if u_range is None:
        if not (math.isfinite(V_max_V) and V_max_V > 0):
            raise ModelError(f'V_max_V must be finite and > 0, got {V_max_V!r}')
        u_range = (-float(V_max_V), float(V_max_V))
    lo, hi = (float(v) for v in u_range)
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
        raise ModelError(f'u_range must be finite and increasing, got {tuple(u_range)}')
    _, u, theta = load_forced_trajectory(path, input_topic, output_topic, joint_name)
    n_hold = int(round(holdout_fraction * u.size))
    n_train = u.size - n_hold
    need = MIN_SAMPLES_PER_COEFFICIENT * (order + 1)
    if n_train < need or n_hold < 1:
        raise BagError(f'bag {path}: {u.size} aligned samples give {n_train} for training and '
                       f'{n_hold} held out; order {order} needs at least {need} for training '
                       'and one held out')
    u_fit, theta_fit = u[:n_train], theta[:n_train]
    levels = np.unique(u_fit).size
    span = float(np.max(u_fit) - np.min(u_fit))
    if levels < order + 1 or span < MIN_SPAN_FRACTION * (hi - lo):
        raise BagError(f'bag {path}: the training input has {levels} distinct levels over '
                       f'[{np.min(u_fit):.6g}, {np.max(u_fit):.6g}] V; order {order} needs at '
                       f'least {order + 1} levels spanning {100 * MIN_SPAN_FRACTION:g} % of '
                       f'u_range [{lo:g}, {hi:g}] V (excite the joint over more of its range)')
    model = SlowManifold.fit([(u_fit, theta_fit)], order=order, monotone=monotone,
                             input_unit='V', output_unit='rad', u_range=(lo, hi))
    try:
        score = nmte(theta[n_train:], model.predict(u[n_train:]))
    except ValueError as err:
        raise ModelError(f'bag {path}: the held-out NMTE is undefined: {err}') from None
    return TrainResult(model, score, n_train, n_hold, (lo, hi), str(path))
