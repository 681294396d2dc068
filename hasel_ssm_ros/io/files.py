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

"""Small file helpers shared by the nodes, bringup and the benchmarks."""

from __future__ import annotations

from pathlib import Path
from typing import Union

import yaml

PathLike = Union[str, Path]
"""A file or folder path: ``str`` or :class:`pathlib.Path`."""


def read_yaml(path: str, what: str):
    """
    Read a YAML file; any failure is a one-line ``ValueError`` naming ``what`` and the path.

    Parameters
    ----------
    path : str
        The file.
    what : str
        What the file is, for the message (for example ``'graph file'``).

    Returns
    -------
    object
        The parsed document (None for an empty file).

    """
    try:
        with open(path) as f:
            return yaml.safe_load(f)
    except OSError as exc:
        raise ValueError(f'{what} {path}: cannot read ({exc.strerror})') from None
    except yaml.YAMLError as exc:
        raise ValueError(f'{what} {path}: not valid YAML ({" ".join(str(exc).split())})') \
            from None
