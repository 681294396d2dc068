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
The model codec: every model type from its dict, its JSON or the ``model`` ROS parameter.

One entry point per form, whichever the type (``model_type``):

- ``slow_manifold_polynomial`` (or no ``model_type``: dicts written before the others existed
  still decode): :class:`~hasel_ssm_ros.model.slow_manifold.SlowManifold`, the paper's SM;
- ``rate_aware_first_order_lag``: :class:`~hasel_ssm_ros.model.rate_aware.RateAwareModel`;
- ``hysteresis_prandtl_ishlinskii`` and ``hysteresis_dynamic_second_order``:
  :class:`~hasel_ssm_ros.model.hysteresis.HysteresisModel`.

Anything else, or a dict mixing the types' keys, is refused as a whole in one line.
"""

from __future__ import annotations

from hasel_ssm_ros.model import hysteresis, rate_aware
from hasel_ssm_ros.model.slow_manifold import (_describe, MAX_JSON_CHARS,
                                               MODEL_TYPE as SM_MODEL_TYPE, ModelError,
                                               parse_model_json, SlowManifold)

MODEL_TYPES = (SM_MODEL_TYPE, rate_aware.MODEL_TYPE) + hysteresis.MODEL_TYPES
"""Every ``model_type`` string the codec decodes."""
_FOREIGN_KEYS = {
    SM_MODEL_TYPE: ('tau_coefficients', 'play_half_widths', 'play_weights', 'operator_min',
                    'operator_max') + hysteresis._KEYS_DYNAMIC,
    rate_aware.MODEL_TYPE: ('play_half_widths', 'play_weights', 'operator_min',
                            'operator_max') + hysteresis._KEYS_DYNAMIC,
}


def model_from_dict(d, build: bool = True):
    """
    Build the model a dict describes, by its ``model_type`` (see the module docstring).

    Parameters
    ----------
    d : dict
        The model's dict.
    build : bool, optional
        Build the dense inverse table now.

    Raises
    ------
    ModelError
        One line naming the field.

    """
    if not isinstance(d, dict):
        raise ModelError(f'a model must be a dict, got {type(d).__name__}')
    kind = d.get('model_type', SM_MODEL_TYPE)
    if not isinstance(kind, str) or kind not in MODEL_TYPES:
        raise ModelError(f'model_type must be one of {list(MODEL_TYPES)}, got '
                         f'{_describe(kind)}')
    if kind in hysteresis.MODEL_TYPES:
        return hysteresis.HysteresisModel.from_dict(d, build=build)
    mixed = [k for k in _FOREIGN_KEYS[kind] if k in d]
    if mixed:
        raise ModelError(f"model has {mixed} but model_type is '{kind}'; set the model_type "
                         'those keys belong to')
    if kind == rate_aware.MODEL_TYPE:
        return rate_aware.RateAwareModel.from_dict(d, build=build)
    return SlowManifold.from_dict(d, build=build)


def model_from_json(text: str, build: bool = True):
    """
    Build any model from its JSON (bounded as :meth:`SlowManifold.from_json`).

    Parameters
    ----------
    text : str
        One JSON object (see :func:`model_from_dict`).
    build : bool, optional
        Build the dense inverse table now.

    Raises
    ------
    ModelError
        One line naming what is wrong (for any string).

    """
    return model_from_dict(parse_model_json(text), build=build)


def model_from_parameter(text: str, build: bool = True):
    """
    Build any model from the ``model`` ROS parameter: its JSON, or '' for no model.

    Parameters
    ----------
    text : str
        The JSON, or an empty / blank string.
    build : bool, optional
        Build the dense inverse table now (False: leave it to a worker).

    Returns
    -------
    SlowManifold, RateAwareModel, HysteresisModel or None
        The model, or None for an empty parameter.

    Raises
    ------
    ModelError
        What :func:`model_from_json` refuses.

    """
    if isinstance(text, str) and len(text) <= MAX_JSON_CHARS and not text.strip():
        return None
    return model_from_json(text, build=build)


def model_type_of(model) -> str:
    """Return the ``model_type`` string of a model (``'none'`` for None)."""
    if model is None:
        return 'none'
    kind = getattr(model, 'model_type', None)
    if isinstance(kind, str):
        return kind
    return rate_aware.MODEL_TYPE if getattr(model, 'rate_aware', False) else SM_MODEL_TYPE
