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
Read a lab's measurements from a text / CSV table and write them as a trainer's bag (no rclpy).

:func:`read_table` reads two columns, the input ``u`` (V or kV) and the output ``y`` (a
stroke in m, mm or um, or an angle in rad or deg), and the sample times (a time column in s,
ms or us, or a sample rate in Hz), and converts them to SI (s, V, m or rad).  The format:

* lines starting with ``#`` and blank lines are skipped;
* the delimiter is a comma, a semicolon, a tab or runs of whitespace, detected from the first
  line that is not skipped (tab, else semicolon, else comma, else whitespace) unless given;
* the first line is a header if none of its cells is a number; columns are chosen by header
  name or by 0-based index;
* every row has as many cells as the first; the chosen columns hold finite decimal numbers
  (ASCII, ``1.5``, ``-2e3``); a time column strictly increases.

Every refusal is a :class:`TableError`, one line naming the file, the line (1-based) and the
column (0-based index, and its name under a header).

:func:`write_bag` writes the result as a bag of the trainer's layout
(:mod:`hasel_ssm_ros.interfaces`): ``/joint_states`` (``name [<j>]``, ``position [y]``) and
``/muscle_command`` (one muscle: ``name [<j>]``, ``effort [V]``; antagonistic: the signed
``u`` split into ``V_R = max(u, 0)``, ``V_L = max(-u, 0)``, the powered side's clutch
engaged).  A bench measures ``u_k`` and ``y_k`` at the same instant ``t_k``, and the trainer
pairs each joint-state sample with the last command stamped strictly before it (zero-order
hold), so sample ``k`` is stamped ``t_k`` and command ``k`` half the smallest sample spacing
earlier: the trainer reads back exactly the table's ``u`` and ``y``.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
import math
from pathlib import Path
import re
import shutil
from typing import Optional, Sequence, Union

from hasel_ssm_ros.interfaces import (ANTAGONISTIC, JOINT_STATE_TYPE, MUSCLE_COMMAND_TYPE,
                                      muscle_names, MUSCLES, SINGLE, TOPIC_JOINT_STATES,
                                      TOPIC_MUSCLE_COMMAND)
from hasel_ssm_ros.io.bags import BagWriter, joint_state, muscle_command
from hasel_ssm_ros.io.files import PathLike
import numpy as np

INPUT_UNITS = {'V': 1.0, 'kV': 1e3}
"""Units of the input column -> factor to V."""
STROKE_UNITS = {'m': 1.0, 'mm': 1e-3, 'um': 1e-6}
"""Units of a stroke output column -> factor to m."""
ANGLE_UNITS = {'rad': 1.0, 'deg': math.pi / 180.0}
"""Units of an angle output column -> factor to rad."""
OUTPUT_UNITS = {**STROKE_UNITS, **ANGLE_UNITS}
"""Units of the output column -> factor to its SI unit (m or rad)."""
TIME_UNITS = {'s': 1.0, 'ms': 1e-3, 'us': 1e-6}
"""Units of a time column -> factor to s."""
DELIMITERS = {'comma': ',', 'semicolon': ';', 'tab': '\t', 'whitespace': None}
"""Delimiter names -> the character (None: runs of whitespace); ``'auto'`` detects one."""
MIN_ROWS = 2
"""A table needs at least this many data rows (two samples give a sample spacing)."""
MIN_SPACING_NS = 2
"""Smallest sample spacing in ns: command ``k`` is stamped half of it before sample ``k``."""
MAX_STAMP_S = 2 ** 31 - 1
"""The last stamp must stay below this many s (``builtin_interfaces/Time.sec`` is int32)."""
DEFAULT_START_TIME_S = 1.0
"""Stamp in s of the first sample unless given (> 0, so every command stamp is >= 0)."""
DEFAULT_JOINT_NAME = 'hasel'
"""Joint name of an imported bag unless given (pass the same ``joint_name`` to the trainer)."""
CUSTOM_DATA_KEY = 'hasel_ssm_ros.import'
"""``custom_data`` key of the bag's ``metadata.yaml`` under which the import is described."""

_NUMBER = re.compile(r'[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?', re.ASCII)
_NOT_FINITE = re.compile(r'[+-]?(?:nan|inf|infinity)', re.ASCII | re.IGNORECASE)
_QUOTES = ('"', "'")

Column = Union[int, str]
"""A column: a 0-based index, or a header name (a string of digits is an index unless a
header has a column of that name)."""


class TableError(ValueError):
    """A table that cannot be imported; the message is one line naming file, line and column."""


@dataclass(frozen=True)
class Table:
    """
    The measurements read from a table, in SI units.

    Attributes
    ----------
    t_s : numpy.ndarray of float, shape (N,)
        Sample times in s: the time column's values, or ``k / rate_hz`` (from 0).
    u_V : numpy.ndarray of float, shape (N,)
        The input in V.
    y : numpy.ndarray of float, shape (N,)
        The output in ``y_unit``.
    y_unit : str
        ``'m'`` (a stroke) or ``'rad'`` (an angle).
    source : str
        The file read.
    delimiter : str
        Name of the delimiter used (a key of :data:`DELIMITERS`).
    header : tuple of str or None
        The header row's names, None if the table has none.
    columns : dict
        ``{'input': index, 'output': index, 'time': index or None}`` (0-based).
    input_unit, output_unit : str
        Units of the input and output columns in the file.
    time_unit : str or None
        Unit of the time column in the file (None with a sample rate).
    rate_hz : float or None
        The sample rate given instead of a time column, in Hz.
    lines : numpy.ndarray of int, shape (N,)
        File line (1-based) of each sample.

    """

    t_s: np.ndarray
    u_V: np.ndarray
    y: np.ndarray
    y_unit: str
    source: str
    delimiter: str
    header: Optional[tuple]
    columns: dict
    input_unit: str
    output_unit: str
    time_unit: Optional[str]
    rate_hz: Optional[float]
    lines: np.ndarray

    def __len__(self) -> int:
        """Return the number of samples."""
        return int(self.t_s.size)

    @property
    def duration_s(self) -> float:
        """Return the time from the first to the last sample in s."""
        return float(self.t_s[-1] - self.t_s[0])

    def column_name(self, role: str) -> str:
        """Return the ``'input'`` / ``'output'`` / ``'time'`` column as ``index 'name'``."""
        return _column_label(self.columns[role], self.header)


def _show(text: str, limit: int = 40) -> str:
    """Return ``text`` quoted for a one-line message, cut to ``limit`` characters."""
    shown = repr(text[:limit])
    return shown + ('...' if len(text) > limit else '')


def _path_text(path) -> str:
    """Return a path for a one-line message (repr if it holds control characters)."""
    text = str(path)
    return repr(text) if any(not c.isprintable() for c in text) else text


def _column_label(index: Optional[int], header: Optional[Sequence[str]]) -> str:
    if index is None:
        return 'none'
    return f'{index} {_show(header[index])}' if header else str(index)


def _split(line: str, delimiter: Optional[str]) -> list:
    """Return the cells of a line, stripped of whitespace and of one pair of quotes."""
    cells = line.split() if delimiter is None else [c.strip() for c in line.split(delimiter)]
    out = []
    for cell in cells:
        if len(cell) >= 2 and cell[0] == cell[-1] and cell[0] in _QUOTES:
            cell = cell[1:-1].strip()
        out.append(cell)
    return out


def _detect(line: str) -> str:
    """Return the delimiter name for a table whose first line is ``line``."""
    for name in ('tab', 'semicolon', 'comma'):
        if DELIMITERS[name] in line:
            return name
    return 'whitespace'


def _is_number(cell: str) -> bool:
    return bool(_NUMBER.fullmatch(cell) or _NOT_FINITE.fullmatch(cell))


def _choose(what: str, option: str, column: Optional[Column], header: Optional[tuple],
            width: int, where: str) -> Optional[int]:
    """Return the 0-based index of a column given by name or index, or refuse it."""
    if column is None:
        return None
    if isinstance(column, bool) or not isinstance(column, (int, str)):
        raise TableError(f'{where}: {option} must be a column name or a 0-based index, got '
                         f'{type(column).__name__}')
    if header and isinstance(column, str):
        exact = [i for i, name in enumerate(header) if name == column]
        loose = [i for i, name in enumerate(header) if name.casefold() == column.casefold()]
        found = exact or loose
        if len(found) > 1:
            raise TableError(f'{where}: {option} {_show(column)} names {len(found)} columns '
                             f'({", ".join(map(str, found))}); give a 0-based index')
        if found:
            return found[0]
    if isinstance(column, str):
        text = column.strip()
        if not text.isascii() or not text.isdigit():
            if header:
                names = ', '.join(_show(n, 30) for n in header[:12])
                more = ', ...' if len(header) > 12 else ''
                raise TableError(f'{where}: no {what} column {_show(column)} (the header has '
                                 f'{names}{more})')
            raise TableError(f'{where}: {what} column {_show(column)} given by name, but the '
                             f'table has no header row; give a 0-based index (0..{width - 1})')
        column = int(text)
    if not 0 <= column < width:
        raise TableError(f'{where}: {what} column {column} does not exist (the table has '
                         f'{width} columns: 0..{width - 1})')
    return column


def _check_positive(name: str, value, where: str, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TableError(f'{where}: {name} must be a number in {unit}, got '
                         f'{type(value).__name__}')
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise TableError(f'{where}: {name} must be finite and > 0 {unit}, got {value!r}')
    return value


def _check_unit(name: str, unit: str, allowed: dict, where: str) -> None:
    if unit not in allowed:
        raise TableError(f'{where}: {name} must be one of {" | ".join(allowed)}, got '
                         f'{_show(str(unit))}')


def _read_lines(path: Path, where: str) -> list:
    try:
        data = path.read_bytes()
    except OSError as err:
        raise TableError(f'{where}: cannot read ({err.strerror or type(err).__name__})') \
            from None
    try:
        text = data.decode('utf-8-sig')
    except UnicodeDecodeError as err:
        line = data.count(b'\n', 0, err.start) + 1
        raise TableError(f'{where}, line {line}: not UTF-8 text (byte '
                         f'0x{data[err.start]:02x})') from None
    if '\0' in text:
        line = text.count('\n', 0, text.index('\0')) + 1
        raise TableError(f'{where}, line {line}: a NUL byte (not a text file?)')
    return text.splitlines()


def read_table(path: PathLike, input_column: Column = 0, output_column: Column = 1, *,
               time_column: Optional[Column] = None, rate_hz: Optional[float] = None,
               input_unit: str = 'V', output_unit: str = 'm', time_unit: str = 's',
               delimiter: str = 'auto') -> Table:
    """
    Read the input, the output and the sample times of a text / CSV table, in SI units.

    Parameters
    ----------
    path : str or pathlib.Path
        The file (UTF-8 text; the format: the module docstring).
    input_column, output_column : int or str, optional
        The input (voltage) and output (stroke or angle) columns: a header name or a 0-based
        index (default 0 and 1).
    time_column : int or str, optional
        The column of the sample times (strictly increasing, in ``time_unit``).
    rate_hz : float, optional
        The sample rate in Hz instead of a time column: sample ``k`` is at ``k / rate_hz`` s.
    input_unit : str, optional
        Unit of the input column: a key of :data:`INPUT_UNITS` (V or kV).
    output_unit : str, optional
        Unit of the output column: a key of :data:`OUTPUT_UNITS` (m, mm, um for a stroke;
        rad, deg for an angle).
    time_unit : str, optional
        Unit of the time column: a key of :data:`TIME_UNITS` (s, ms, us).
    delimiter : str, optional
        ``'auto'`` or a key of :data:`DELIMITERS`.

    Returns
    -------
    Table
        The samples (``t_s`` in s, ``u_V`` in V, ``y`` in m or rad) and what was read.

    Raises
    ------
    TableError
        One line naming the file and, where there is one, the line and the column: an
        unreadable or non-UTF-8 file; unknown options; a time column and a rate both or
        neither given; an unknown column name (listing the header's names) or index; the
        same column chosen twice; a row with another number of cells than the first;
        a chosen cell that is not a number, or not finite (also after the unit conversion);
        a time that does not increase (by at least :data:`MIN_SPACING_NS`); fewer than
        :data:`MIN_ROWS` data rows.

    """
    path = Path(path)
    where = _path_text(path)
    _check_unit('input_unit', input_unit, INPUT_UNITS, where)
    _check_unit('output_unit', output_unit, OUTPUT_UNITS, where)
    _check_unit('time_unit', time_unit, TIME_UNITS, where)
    if delimiter != 'auto' and delimiter not in DELIMITERS:
        raise TableError(f'{where}: delimiter must be auto | {" | ".join(DELIMITERS)}, got '
                         f'{_show(str(delimiter))}')
    if (time_column is None) == (rate_hz is None):
        raise TableError(f'{where}: give either a time column or a sample rate (rate_hz), '
                         f'{"not both" if rate_hz is not None else "got neither"}')
    if rate_hz is not None:
        rate_hz = _check_positive('rate_hz', rate_hz, where, 'Hz')
        if 1e9 / rate_hz < MIN_SPACING_NS:
            raise TableError(f'{where}: rate_hz {rate_hz!r} Hz is too high (samples less than '
                             f'{MIN_SPACING_NS} ns apart)')
    rows = [(n, line) for n, line in enumerate(_read_lines(path, where), start=1)
            if line.strip() and not line.lstrip().startswith('#')]
    if not rows:
        raise TableError(f'{where}: no data rows (only blank or # comment lines)')
    delim = _detect(rows[0][1]) if delimiter == 'auto' else delimiter
    sep = DELIMITERS[delim]
    first_line, first = rows[0][0], _split(rows[0][1], sep)
    width = len(first)
    header = None
    if not any(_is_number(c) for c in first):
        header = tuple(first)
        rows = rows[1:]
    body = []
    for n, line in rows:
        cells = _split(line, sep)
        if len(cells) != width:
            raise TableError(f'{where}, line {n}: {len(cells)} cells, expected {width} as on '
                             f'line {first_line} ({delim}-delimited)')
        body.append((n, cells))
    if len(body) < MIN_ROWS:
        raise TableError(f'{where}: {len(body)} data rows, need at least {MIN_ROWS}')
    chosen = {}
    at = f'{where}, line {first_line}' if header else where
    for role, option, column in (('input', 'input_column', input_column),
                                 ('output', 'output_column', output_column),
                                 ('time', 'time_column', time_column)):
        chosen[role] = _choose(role, option, column, header, width, at)
    used = [(r, i) for r, i in chosen.items() if i is not None]
    for k, (role, index) in enumerate(used):
        for other, index2 in used[k + 1:]:
            if index == index2:
                raise TableError(f'{at}: the {role} and the {other} column are the same '
                                 f'column {_column_label(index, header)}')
    factors = {'input': INPUT_UNITS[input_unit], 'output': OUTPUT_UNITS[output_unit],
               'time': TIME_UNITS[time_unit]}
    units = {'input': input_unit, 'output': output_unit, 'time': time_unit}
    values = {}
    for role, index in used:
        col = np.empty(len(body))
        label = _column_label(index, header)
        for k, (n, cells) in enumerate(body):
            cell = cells[index]
            if _NOT_FINITE.fullmatch(cell):
                raise TableError(f'{where}, line {n}, column {label}: {_show(cell)} is not a '
                                 f'finite {role} value')
            if not _NUMBER.fullmatch(cell):
                raise TableError(f'{where}, line {n}, column {label}: '
                                 f'{"an empty cell" if not cell else _show(cell)} is not a '
                                 'number')
            value = float(cell) * factors[role]
            if not math.isfinite(value):
                raise TableError(f'{where}, line {n}, column {label}: {_show(cell)} '
                                 f'{units[role]} is not finite in SI units')
            col[k] = value
        values[role] = col
    lines = np.array([n for n, _ in body], dtype=np.int64)
    if chosen['time'] is None:
        t_s = np.arange(len(body)) / rate_hz
    else:
        t_s = values['time']
        span = t_s - t_s[0]
        label = _column_label(chosen['time'], header)
        if not np.all(np.isfinite(span)):
            k = int(np.flatnonzero(~np.isfinite(span))[0])
            raise TableError(f'{where}, line {lines[k]}, column {label}: the time span from '
                             f'line {lines[0]} is not finite')
        step = np.diff(np.round(span * 1e9))
        bad = np.flatnonzero(~(np.diff(t_s) > 0) | (step < MIN_SPACING_NS))
        if bad.size:
            k = int(bad[0]) + 1
            raise TableError(f'{where}, line {lines[k]}, column {label}: time '
                             f'{float(t_s[k])!r} s does not increase (line {lines[k - 1]} has '
                             f'{float(t_s[k - 1])!r} s)')
    return Table(t_s=t_s, u_V=values['input'], y=values['output'],
                 y_unit='m' if output_unit in STROKE_UNITS else 'rad', source=str(path),
                 delimiter=delim, header=header, columns=chosen, input_unit=input_unit,
                 output_unit=output_unit,
                 time_unit=None if chosen['time'] is None else time_unit, rate_hz=rate_hz,
                 lines=lines)


@dataclass(frozen=True)
class ImportSummary:
    """
    What :func:`write_bag` wrote.

    Attributes
    ----------
    bag : str
        The bag folder.
    samples : int
        Joint-state samples (as many commands).
    duration_s : float
        First to last sample in s.
    rate_hz : float
        Mean sample rate in Hz (``(N - 1) / duration_s``).
    input_range_V : (float, float)
        Lowest and highest input in V.
    output_range : (float, float)
        Lowest and highest output in ``output_unit``.
    output_unit : str
        ``'m'`` or ``'rad'``.
    topics : tuple of str
        The topics written.
    muscles : str
        The layout (``'single'`` or ``'antagonistic'``).
    joint_name : str
        ``name[0]`` of the joint states.
    stamp_offset_ns : int
        How much earlier than its sample each command is stamped, in ns.

    """

    bag: str
    samples: int
    duration_s: float
    rate_hz: float
    input_range_V: tuple
    output_range: tuple
    output_unit: str
    topics: tuple
    muscles: str
    joint_name: str
    stamp_offset_ns: int

    def one_line(self) -> str:
        """Return the summary as one line of text, as ``import_data`` prints it."""
        return (f'wrote {self.bag}: {self.samples} samples, {self.duration_s:.6g} s at '
                f'{self.rate_hz:.6g} Hz, input {self.input_range_V[0]:.6g}..'
                f'{self.input_range_V[1]:.6g} V, output {self.output_range[0]:.6g}..'
                f'{self.output_range[1]:.6g} {self.output_unit}, muscles {self.muscles}, '
                f'joint {self.joint_name}, topics {" ".join(self.topics)}')


def command_sides(u_V: float) -> tuple:
    """
    Return ``(V_R, V_L, clutch_R, clutch_L)`` of the antagonistic joint for a signed ``u``.

    Parameters
    ----------
    u_V : float
        Signed input in V (> 0 right, < 0 left).

    Returns
    -------
    tuple
        ``V_R = max(u, 0)`` and ``V_L = max(-u, 0)`` in V, and the powered side's clutch
        engaged (1), the other released (0); both released at ``u = 0``.

    """
    u = float(u_V)
    return (max(u, 0.0), max(-u, 0.0), 1.0 if u > 0.0 else 0.0, 1.0 if u < 0.0 else 0.0)


def stamps_ns(table: Table, start_time_s: float = DEFAULT_START_TIME_S) -> tuple:
    """
    Return the joint-state and the command stamps of a table's samples, in integer ns.

    Parameters
    ----------
    table : Table
        What :func:`read_table` returned.
    start_time_s : float, optional
        Stamp of the first sample in s; sample ``k`` is at ``start + t_k - t_0``.

    Returns
    -------
    sample_ns, command_ns : numpy.ndarray of int64
        Sample ``k``'s stamp, and command ``k``'s, half the smallest spacing earlier.
    offset_ns : int
        That half spacing in ns (>= 1).

    Raises
    ------
    TableError
        If ``start_time_s`` is not finite, is below the half spacing (a command stamp would be
        negative), or the last stamp is beyond :data:`MAX_STAMP_S`.

    """
    where = _path_text(table.source)
    if isinstance(start_time_s, bool) or not isinstance(start_time_s, (int, float)) \
            or not math.isfinite(start_time_s) or start_time_s < 0:
        raise TableError(f'{where}: start_time_s must be a finite number >= 0 s, got '
                         f'{start_time_s!r}')
    span_ns = np.round((table.t_s - table.t_s[0]) * 1e9)
    end_s = float(start_time_s) + float(span_ns[-1]) * 1e-9
    if end_s >= MAX_STAMP_S:
        raise TableError(f'{where}: the last stamp would be {end_s:.6g} s, beyond '
                         f'{MAX_STAMP_S} s (start_time_s {start_time_s!r} s, duration '
                         f'{span_ns[-1] * 1e-9:.6g} s)')
    sample = int(round(start_time_s * 1e9)) + span_ns.astype(np.int64)
    offset = int(np.min(np.diff(sample))) // 2
    if offset < 1:
        raise TableError(f'{where}: samples less than {MIN_SPACING_NS} ns apart')
    if sample[0] - offset < 0:
        raise TableError(f'{where}: start_time_s {start_time_s!r} s is below half the sample '
                         f'spacing ({offset * 1e-9:.9g} s): a command stamp would be negative')
    return sample, sample - offset, offset


def describe(table: Table, muscles: str, joint_name: str, offset_ns: int) -> str:
    """Return the import record stored in the bag's ``custom_data`` (one line of JSON)."""
    return json.dumps({
        'source': Path(table.source).name, 'source_path': str(Path(table.source).resolve()),
        'delimiter': table.delimiter, 'header': list(table.header) if table.header else None,
        'columns': {r: None if i is None else
                    {'index': i, 'name': table.header[i] if table.header else None}
                    for r, i in table.columns.items()},
        'units': {'input': table.input_unit, 'output': table.output_unit,
                  'time': table.time_unit},
        'si_units': {'input': 'V', 'output': table.y_unit, 'time': 's'},
        'rate_hz': table.rate_hz, 'samples': len(table),
        'first_time_s': float(table.t_s[0]), 'lines': [int(table.lines[0]),
                                                       int(table.lines[-1])],
        'muscles': muscles, 'joint_name': joint_name, 'command_offset_ns': int(offset_ns),
    }, sort_keys=True)


def write_bag(table: Table, out: PathLike, *, muscles: str = SINGLE,
              joint_name: str = DEFAULT_JOINT_NAME,
              start_time_s: float = DEFAULT_START_TIME_S,
              storage: str = 'mcap') -> ImportSummary:
    """
    Write a table as a bag the trainer reads (``/joint_states`` and ``/muscle_command``).

    Parameters
    ----------
    table : Table
        What :func:`read_table` returned.
    out : str or pathlib.Path
        The bag folder to create (it must not exist).  On any failure nothing is left.
    muscles : str, optional
        :data:`~hasel_ssm_ros.interfaces.SINGLE` (one muscle: command ``effort [u V]``) or
        :data:`~hasel_ssm_ros.interfaces.ANTAGONISTIC` (``u`` split by :func:`command_sides`;
        the output must be an angle).
    joint_name : str, optional
        ``name[0]`` of the joint states (the muscle names follow
        :func:`~hasel_ssm_ros.interfaces.muscle_names`).
    start_time_s : float, optional
        Stamp in s of the first sample (:func:`stamps_ns`).
    storage : str, optional
        ``'mcap'`` or ``'sqlite3'``.

    Returns
    -------
    ImportSummary
        What was written.

    Raises
    ------
    TableError
        A bad layout, joint name or start time, or an antagonistic bag of a stroke.
    hasel_ssm_ros.io.bags.BagError
        If ``out`` exists or the bag cannot be written.

    """
    where = _path_text(table.source)
    if muscles not in MUSCLES:
        raise TableError(f'{where}: muscles must be one of {" | ".join(MUSCLES)}, got '
                         f'{_show(str(muscles))}')
    if muscles == ANTAGONISTIC and table.y_unit != 'rad':
        raise TableError(f"{where}: the antagonistic joint's output is its angle (rad | deg), "
                         f'got a stroke in {table.output_unit} (or use muscles {SINGLE})')
    if not isinstance(joint_name, str) or not joint_name or not joint_name.isprintable():
        raise TableError(f'{where}: joint_name must be a non-empty printable name, got '
                         f'{joint_name!r}')
    sample_ns, command_ns, offset = stamps_ns(table, start_time_s)
    out = Path(out)
    names = muscle_names(joint_name, muscles)
    js_topic, cmd_topic = '/' + TOPIC_JOINT_STATES, '/' + TOPIC_MUSCLE_COMMAND
    writer = BagWriter(out, storage)             # refuses an existing path: nothing created
    try:
        with writer:
            writer.add_topic(js_topic, JOINT_STATE_TYPE)
            writer.add_topic(cmd_topic, MUSCLE_COMMAND_TYPE)
            writer.set_custom_data(CUSTOM_DATA_KEY,
                                   describe(table, muscles, joint_name, offset))
            for k in range(len(table)):
                u = float(table.u_V[k])
                sides = command_sides(u) if muscles == ANTAGONISTIC else (u, 0.0, 1.0, 0.0)
                t_cmd, t_js = int(command_ns[k]), int(sample_ns[k])
                writer.write(cmd_topic, t_cmd, muscle_command(t_cmd, names, sides))
                writer.write(js_topic, t_js, joint_state(t_js, [joint_name],
                                                         [float(table.y[k])]))
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    duration = (int(sample_ns[-1]) - int(sample_ns[0])) * 1e-9
    return ImportSummary(
        bag=str(out), samples=len(table), duration_s=duration,
        rate_hz=(len(table) - 1) / duration, input_range_V=(float(np.min(table.u_V)),
                                                            float(np.max(table.u_V))),
        output_range=(float(np.min(table.y)), float(np.max(table.y))), output_unit=table.y_unit,
        topics=(js_topic, cmd_topic), muscles=muscles, joint_name=joint_name,
        stamp_offset_ns=offset)
