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
The simulated plants' YAML files: a single muscle's condition (actuator and rig).

``config/peano_hasel_14.yaml`` (the published step) and ``config/peano_hasel_14_forced.yaml``
(the real recordings' condition, with a ``rig:`` mapping) are read here for ``joint_sim``'s
``hasel_params_file`` and the benchmarks alike.
"""

from __future__ import annotations

from typing import Tuple

from hasel_ssm_ros.io.files import read_yaml
from hasel_ssm_ros.plant.hasel import HaselParams
from hasel_ssm_ros.plant.muscle import muscle_condition_from_dict, MuscleRig


def load_muscle_condition(path: str, what: str = 'muscle condition file') \
        -> Tuple[HaselParams, MuscleRig]:
    """
    Read a single muscle's condition from YAML: the defaults for ``''``.

    Parameters
    ----------
    path : str
        YAML mapping of :class:`~hasel_ssm_ros.plant.hasel.HaselParams` fields (SI units in
        every key, ``config/peano_hasel_14.yaml``) and, optionally, a ``rig:`` mapping of
        :class:`~hasel_ssm_ros.plant.muscle.MuscleRig` fields
        (``config/peano_hasel_14_forced.yaml``); ``''`` gives ``(HaselParams(), MuscleRig())``.
    what : str, optional
        What the file is to the caller, first in the message (for example
        ``'parameter hasel_params_file:'``).

    Raises
    ------
    ValueError
        One line naming ``what``, the file and the bad key or value.

    """
    if not path:
        return HaselParams(), MuscleRig()
    data = read_yaml(path, what) or {}
    try:
        return muscle_condition_from_dict(data)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{what} {path}: {exc}') from None
