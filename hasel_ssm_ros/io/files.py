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
import sys
from typing import List, Union

import yaml

PathLike = Union[str, Path]
"""A file or folder path: ``str`` or :class:`pathlib.Path`."""

PACKAGE = 'hasel_ssm_ros'


def package_file_candidates(relative: str) -> List[Path]:
    """
    Return where a data file of the package may be: source tree, install prefix, ament index.

    Parameters
    ----------
    relative : str
        Its path in the source tree, e.g. ``'config/peano_hasel_14.yaml'`` (installed under
        ``share/hasel_ssm_ros/``).

    """
    here = Path(__file__).resolve()
    found = [here.parents[2] / relative]
    if len(here.parents) > 5:  # <prefix>/lib/pythonX.Y/site-packages/hasel_ssm_ros/io/
        found.append(here.parents[5] / 'share' / PACKAGE / relative)
    found.append(Path(sys.prefix) / 'share' / PACKAGE / relative)
    try:
        # lazy: optional (an ament index is there only in a ROS install)
        from ament_index_python.packages import get_package_share_directory
        share = get_package_share_directory(PACKAGE)
    except Exception:  # noqa: B902  (not installed, or no ament index at all)
        share = None
    if share:
        found.append(Path(share) / relative)
    return found


def package_file(relative: str) -> Path:
    """
    Return the first existing :func:`package_file_candidates` of ``relative``.

    Raises
    ------
    FileNotFoundError
        If there is none (naming the places searched, in one line).

    """
    candidates = package_file_candidates(relative)
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(f'{Path(relative).name} not found; looked in '
                            f'{", ".join(str(p.parent) for p in candidates)}')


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
