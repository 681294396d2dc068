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
A slow-manifold model as a ``--params-file`` YAML (what the trainer writes, ``feedforward`` reads).

The file is ``{node_key: {ros__parameters: {model: '<JSON>', ...}}}`` (the trainer's key is
``/**/feedforward``, so the file applies to ``feedforward`` under any namespace): the model
is ONE string parameter, :data:`MODEL_PARAM`, holding :meth:`SlowManifold.to_json` (so a
model is accepted or refused as a whole), plus any further plain parameters.  The JSON is
built and parsed by the model's own codec (:meth:`SlowManifold.to_json` /
:meth:`SlowManifold.from_json`, with its bounds); this module only places it in the file.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import tempfile
from typing import Optional

from hasel_ssm_ros.io.files import PathLike
from hasel_ssm_ros.model.codec import model_from_json
from hasel_ssm_ros.model.slow_manifold import ModelError, SlowManifold
import numpy as np
import yaml


MODEL_PARAM = 'model'
"""Name of the one string parameter holding the model's JSON (the feedforward node's)."""


def _plain(key: str, value):
    """Return ``value`` as a plain YAML/ROS-parameter type, or refuse it naming ``key``."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(value):
            raise ModelError(f'parameter {key!r} is not finite: {value!r}')
        return float(value)
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple, np.ndarray)):
        items = [_plain(key, v) for v in value]
        if len({type(v) for v in items}) > 1 or any(isinstance(v, list) for v in items):
            raise ModelError(f'parameter {key!r} must be a flat list of one type (a ROS '
                             'parameter array)')
        return items
    raise ModelError(f'parameter {key!r} cannot be written to a params file: '
                     f'{type(value).__name__} {value!r}')


def write_params_yaml(path: PathLike, node_name: str, model: SlowManifold,
                      extra: Optional[dict] = None) -> Path:
    """
    Write a model as a ``--params-file`` YAML, atomically.

    It is written to a temporary file in the same folder and moved into place with
    ``os.replace``, so a failure leaves neither a partial file nor a changed target (nor a
    temporary file).

    Parameters
    ----------
    path : str or pathlib.Path
        Target file.
    node_name : str
        Node whose parameters these are, as the params file's key: ``/**/feedforward``
        (the trainer's default: that node under any namespace), a fully qualified
        ``/elbow/feedforward``, or a bare ``feedforward`` (only the node of that name in the
        root namespace).
    model : SlowManifold
        The model; its :meth:`~SlowManifold.to_json` becomes the ``model`` parameter.
    extra : dict, optional
        Further parameters (plain numbers, strings, bools or flat lists) next to ``model``.

    Returns
    -------
    pathlib.Path
        The written file.

    Raises
    ------
    ModelError
        A value that is not a plain ROS parameter type, a key clash, a bad node name.
    OSError
        If the file cannot be written (nothing is left behind).

    """
    if not isinstance(node_name, str) or not node_name.strip():
        raise ModelError(f'node_name must be a non-empty string, got {node_name!r}')
    params = {MODEL_PARAM: model.to_json()}
    for key, value in (extra or {}).items():
        if not isinstance(key, str) or not key or key == MODEL_PARAM:
            raise ModelError(f'extra parameter name {key!r} is empty, not a string, or the '
                             f'reserved {MODEL_PARAM!r}')
        params[key] = _plain(key, value)
    text = yaml.safe_dump({node_name: {'ros__parameters': params}}, default_flow_style=False,
                          sort_keys=False)
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f'.{target.name}.', suffix='.tmp', dir=target.parent)
    try:
        os.chmod(tmp, 0o644)  # mkstemp makes it 0600; a params file is read by other users
        with os.fdopen(fd, 'w', encoding='utf-8') as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return target


def _node_key(doc, node_name: str):
    """
    Return the key of ``doc`` that holds ``node_name``'s parameters, a list if ambiguous.

    The exact key wins; otherwise a bare name (``feedforward``) also finds the keys a ROS 2
    params file gives that node under a namespace: ``/**/feedforward`` (any namespace) or
    a fully qualified ``/ns/feedforward``.  None if there is none.
    """
    if not isinstance(doc, dict):
        return None
    if node_name in doc:
        return node_name
    if '/' in node_name:
        return None
    found = [k for k in doc if isinstance(k, str) and k.startswith('/')
             and k.rsplit('/', 1)[-1] == node_name]
    return found[0] if len(found) == 1 else (found or None)


def read_params_yaml(path: PathLike, node_name: str) -> SlowManifold:
    """
    Load a model from a ``--params-file`` YAML (the inverse of :func:`write_params_yaml`).

    Parameters
    ----------
    path : str or pathlib.Path
        The params file.
    node_name : str
        The node whose ``model`` parameter (the model's JSON) to load: its key as written,
        or a bare node name, which also finds ``/**/<name>`` and ``/<ns>/<name>`` (one of
        them; several are refused as ambiguous).

    Returns
    -------
    SlowManifold
        The model.

    Raises
    ------
    ModelError
        One line naming the file: unreadable or not YAML, no such node, no
        ``ros__parameters``, no ``model`` string parameter, or anything
        :meth:`SlowManifold.from_json` refuses.

    """
    try:
        doc = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        detail = ' '.join(str(err).split())
        raise ModelError(f'params file {path}: cannot read: {type(err).__name__}: '
                         f'{detail}') from None
    key = _node_key(doc, node_name)
    if key is None:
        nodes = sorted(str(k) for k in doc) if isinstance(doc, dict) else []
        raise ModelError(f'params file {path}: no node {node_name!r} (nodes: '
                         f'{", ".join(nodes) or "none"})')
    if isinstance(key, list):
        raise ModelError(f'params file {path}: node {node_name!r} is ambiguous: it matches '
                         f'{", ".join(key)}; name one of them')
    node_name = key
    section = doc[key]
    if not isinstance(section, dict) or not isinstance(section.get('ros__parameters'), dict):
        raise ModelError(f'params file {path}: node {node_name!r} has no ros__parameters dict')
    text = section['ros__parameters'].get(MODEL_PARAM)
    if not isinstance(text, str):
        found = 'none' if text is None else type(text).__name__
        raise ModelError(f'params file {path}: node {node_name!r} has no {MODEL_PARAM!r} '
                         f'string parameter (the model JSON; found {found})')
    try:
        return model_from_json(text)
    except ModelError as err:
        raise ModelError(f'params file {path}: node {node_name!r}: parameter '
                         f'{MODEL_PARAM!r}: {err}') from None
