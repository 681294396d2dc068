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
* numbers are written with a decimal point (``1.5``, ``-2e3``), or, with ``decimal='comma'``,
  with a decimal comma (``1,5``; the delimiter is then never a comma);
* the first line is a header if none of its cells looks like a number (digits with signs,
  points, commas, apostrophes, spaces or an exponent, ``nan``, ``inf``), so that a data row is
  never taken for a header; columns are chosen by header name or by 0-based index;
* every row has as many cells as the first; the chosen columns hold finite decimal numbers
  (ASCII); a time column strictly increases; no line is longer than :data:`MAX_LINE_CHARS`.

Every refusal is a :class:`TableError`, one line naming the file, the line (1-based) and the
column (0-based index, and its name under a header).

The file is read one line at a time and never held whole: :func:`read_table` keeps the samples
(four numbers a row); :func:`scan_table` keeps none, only what the bag's stamps and summary
need, and :meth:`TableScan.samples` reads the file again, so that ``import_data``'s memory
does not grow with the file (:func:`open_table` chooses between the two).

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

from array import array
from dataclasses import dataclass, field
import hashlib
import io
import json
import math
import os
from pathlib import Path
import re
import shutil
import stat
from typing import Iterator, Optional, Sequence, Union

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
DECIMALS = {'point': '.', 'comma': ','}
"""Decimal separators of the numbers: names -> the character (default ``'point'``)."""
MIN_ROWS = 2
"""A table needs at least this many data rows (two samples give a sample spacing)."""
MIN_SPACING_NS = 2
"""Smallest sample spacing in ns: command ``k`` is stamped half of it before sample ``k``."""
MAX_STAMP_S = 2 ** 31 - 1
"""The last stamp must stay below this many s (``builtin_interfaces/Time.sec`` is int32)."""
MAX_LINE_CHARS = 1 << 20
"""A line longer than this many characters is refused (no table's row; it bounds memory)."""
DEFAULT_START_TIME_S = 1.0
"""Stamp in s of the first sample unless given (> 0, so every command stamp is >= 0)."""
DEFAULT_JOINT_NAME = 'hasel'
"""Joint name of an imported bag unless given (pass the same ``joint_name`` to the trainer)."""
CUSTOM_DATA_KEY = 'hasel_ssm_ros.import'
"""``custom_data`` key of the bag's ``metadata.yaml`` under which the import is described."""

_NUMBER = re.compile(r'[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?', re.ASCII)
_COMMA_NUMBER = re.compile(r'[+-]?(?:\d+,?\d*|,\d+)(?:[eE][+-]?\d+)?', re.ASCII)
_DECIMAL_COMMA = re.compile(r'[+-]?\d*,\d+(?:[eE][+-]?\d+)?', re.ASCII)
_NOT_FINITE = re.compile(r'[+-]?(?:nan|inf|infinity)', re.ASCII | re.IGNORECASE)
_NUMERIC_LOOKING = re.compile(r"[+-]?[0-9.,' ]*[0-9][0-9.,' eE+-]*", re.ASCII)
_QUOTES = ('"', "'")

Column = Union[int, str]
"""A column: a 0-based index, or a header name (a string of digits is an index unless a
header has a column of that name)."""


class TableError(ValueError):
    """A table that cannot be imported; the message is one line naming file, line and column."""


class _Source:
    """
    What :func:`write_bag` and :func:`describe` read of a table, in memory or streamed.

    Subclasses give ``source``, ``delimiter``, ``decimal``, ``header``, ``columns``,
    ``input_unit``, ``output_unit``, ``time_unit``, ``rate_hz``, ``y_unit``, ``len()`` and
    the properties below, and :meth:`samples`.
    """

    def column_name(self, role: str) -> str:
        """Return the ``'input'`` / ``'output'`` / ``'time'`` column as ``index 'name'``."""
        return _column_label(self.columns[role], self.header)

    def samples(self) -> Iterator[tuple]:
        """Yield ``(t_s, u_V, y)`` of every sample in order (floats, SI units)."""
        raise NotImplementedError


@dataclass(frozen=True)
class Table(_Source):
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
    decimal : str
        The numbers' decimal separator (a key of :data:`DECIMALS`).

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
    decimal: str = 'point'

    def __len__(self) -> int:
        """Return the number of samples."""
        return int(self.t_s.size)

    @property
    def duration_s(self) -> float:
        """Return the time from the first to the last sample in s."""
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def first_time_s(self) -> float:
        """Return the first sample's time ``t_0`` in s."""
        return float(self.t_s[0])

    @property
    def line_range(self) -> tuple:
        """Return the file lines (1-based) of the first and the last sample."""
        return int(self.lines[0]), int(self.lines[-1])

    @property
    def input_range_V(self) -> tuple:
        """Return the lowest and the highest input in V."""
        return _low_high(self.u_V)

    @property
    def output_range(self) -> tuple:
        """Return the lowest and the highest output in ``y_unit``."""
        return _low_high(self.y)

    @property
    def last_span_ns(self) -> float:
        """Return ``round((t_N-1 - t_0) * 1e9)``, the last sample's offset in ns (a float)."""
        return float(np.round((self.t_s[-1] - self.t_s[0]) * 1e9))

    @property
    def min_step_ns(self) -> int:
        """Return the smallest spacing of the samples' ns offsets (call once the span fits)."""
        span = np.round((self.t_s - self.t_s[0]) * 1e9).astype(np.int64)
        return int(np.min(np.diff(span)))

    def samples(self) -> Iterator[tuple]:
        """Yield ``(t_s, u_V, y)`` of every sample in order (floats, SI units)."""
        for k in range(len(self)):
            yield float(self.t_s[k]), float(self.u_V[k]), float(self.y[k])


@dataclass(frozen=True)
class TableScan(_Source):
    """
    A table file checked in full by :func:`scan_table`, its samples left in the file.

    It holds what :func:`write_bag` needs before the first sample (the layout, the count, the
    first time, the stamps' span and spacing, the ranges); :meth:`samples` reads the file
    again, one line at a time, so the memory of an import does not grow with the file.

    Attributes
    ----------
    source, delimiter, decimal, header, columns, input_unit, output_unit, time_unit,
    rate_hz, y_unit
        As :class:`Table`'s.
    count : int
        Samples (data rows).
    first_time_s : float
        The first sample's time ``t_0`` in s.
    line_range : (int, int)
        File lines (1-based) of the first and the last sample.
    input_range_V : (float, float)
        Lowest and highest input in V.
    output_range : (float, float)
        Lowest and highest output in ``y_unit``.
    last_span_ns : float
        ``round((t_N-1 - t_0) * 1e9)``.
    min_step_ns : int
        Smallest spacing of consecutive ``round((t_k - t_0) * 1e9)``.
    digest : bytes
        SHA-256 of the file as scanned: :meth:`samples` refuses a file that changed since.

    """

    source: str
    delimiter: str
    decimal: str
    header: Optional[tuple]
    columns: dict
    input_unit: str
    output_unit: str
    time_unit: Optional[str]
    rate_hz: Optional[float]
    y_unit: str
    count: int
    first_time_s: float
    line_range: tuple
    input_range_V: tuple
    output_range: tuple
    last_span_ns: float
    min_step_ns: int
    digest: bytes = field(repr=False)
    options: '_Options' = field(repr=False, compare=False)

    def __len__(self) -> int:
        """Return the number of samples."""
        return self.count

    @property
    def duration_s(self) -> float:
        """Return the time from the first to the last sample in s (from the ns span)."""
        return self.last_span_ns * 1e-9

    def samples(self) -> Iterator[tuple]:
        """
        Read the file again and yield ``(t_s, u_V, y)`` of every sample in order.

        Raises
        ------
        TableError
            If the file cannot be read again or changed since the scan (other bytes, another
            layout or another number of samples): nothing read from it may be kept then.

        """
        where = _path_text(self.source)
        changed = TableError(f'{where}: the file changed while it was imported (it was '
                             'scanned, then read again to write the bag)')
        digest = hashlib.sha256()
        rows = _parse(Path(self.source), where, self.options, digest)
        layout = next(rows)
        if layout != (self.delimiter, self.header, self.columns):
            raise changed
        count = 0
        for _, t_s, u_V, y, _ in rows:
            count += 1
            if count > self.count:
                raise changed
            yield t_s, u_V, y
        if count != self.count or digest.digest() != self.digest:
            raise changed


def _low_high(values) -> tuple:
    """Return ``(min, max)`` of an array as floats, a zero's sign dropped."""
    return float(np.min(values)) + 0.0, float(np.max(values)) + 0.0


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


def _detect(line: str, decimal: str = 'point') -> str:
    """Return the delimiter name for a table whose first line is ``line``."""
    for name in ('tab', 'semicolon') + (('comma',) if decimal == 'point' else ()):
        if DELIMITERS[name] in line:
            return name
    return 'whitespace'


def _looks_numeric(cell: str) -> bool:
    """Return whether a cell reads as a number in any common notation (so: no header)."""
    return bool(_NUMERIC_LOOKING.fullmatch(cell) or _NOT_FINITE.fullmatch(cell))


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


class _Digesting(io.RawIOBase):
    """A binary file whose bytes read are added to a hash on the way."""

    def __init__(self, raw, digest):
        super().__init__()
        self._raw, self._digest = raw, digest

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        n = self._raw.readinto(buffer)
        if n:
            self._digest.update(memoryview(buffer)[:n])
        return n


def _line_of(text: str, n_before: int) -> int:
    """Return the line (1-based) of the character after ``text``, ``n_before`` lines before it."""
    return n_before + len((text + '.').splitlines())


def _lines(path: Path, where: str, digest=None) -> Iterator[tuple]:
    """
    Yield ``(line number, text)`` of a UTF-8 file's lines, reading one line at a time.

    The lines and their numbers are ``str.splitlines``'s of the whole text (LF, CR LF, CR
    and the rarer separators), a byte-order mark dropped; a file that
    cannot be read, a line that is not UTF-8, holds a NUL or is longer than
    :data:`MAX_LINE_CHARS` characters is a :class:`TableError` naming its line.
    """
    try:
        raw = open(path, 'rb', buffering=0)
    except (OSError, ValueError) as err:        # ValueError: a NUL in the path
        raise TableError(f'{where}: cannot read ({getattr(err, "strerror", None) or err})') \
            from None
    # latin-1 maps each byte to one character: the wrapper splits at b'\n', b'\r\n' and
    # b'\r' (never inside a UTF-8 character) and its readline is bounded in bytes
    lines = io.TextIOWrapper(io.BufferedReader(raw if digest is None else
                                               _Digesting(raw, digest)),
                             encoding='latin-1', newline='')
    with lines, raw:
        n = 0
        while True:
            try:
                piece = lines.readline(MAX_LINE_CHARS + 2)
            except OSError as err:
                raise TableError(f'{where}, line {n + 1}: cannot read '
                                 f'({err.strerror or type(err).__name__})') from None
            if not piece:
                return
            data = piece.encode('latin-1')
            codec = 'utf-8-sig' if n == 0 else 'utf-8'
            try:
                text = data.decode(codec)
            except UnicodeDecodeError as err:
                line = _line_of(data[:err.start].decode(codec), n)
                raise TableError(f'{where}, line {line}: not UTF-8 text (byte '
                                 f'0x{data[err.start]:02x})') from None
            if '\0' in text:
                line = _line_of(text[:text.index('\0')], n)
                raise TableError(f'{where}, line {line}: a NUL byte (not a text file?)')
            if len(piece.rstrip('\r\n')) > MAX_LINE_CHARS:
                raise TableError(f'{where}, line {n + 1}: longer than {MAX_LINE_CHARS} '
                                 'characters (not a table?)')
            for part in text.splitlines():
                n += 1
                yield n, part


@dataclass(frozen=True)
class _Options:
    """The checked reading options of a table (see :func:`read_table`)."""

    columns: tuple
    rate_hz: Optional[float]
    factors: dict
    units: dict
    delimiter: str
    decimal: str


def _options(path: PathLike, input_column, output_column, time_column, rate_hz, input_unit,
             output_unit, time_unit, delimiter, decimal) -> tuple:
    """Check the reading options; return ``(path, where, _Options)``."""
    path = Path(path)
    where = _path_text(path)
    _check_unit('input_unit', input_unit, INPUT_UNITS, where)
    _check_unit('output_unit', output_unit, OUTPUT_UNITS, where)
    _check_unit('time_unit', time_unit, TIME_UNITS, where)
    if delimiter != 'auto' and delimiter not in DELIMITERS:
        raise TableError(f'{where}: delimiter must be auto | {" | ".join(DELIMITERS)}, got '
                         f'{_show(str(delimiter))}')
    if decimal not in DECIMALS:
        raise TableError(f'{where}: decimal must be {" | ".join(DECIMALS)}, got '
                         f'{_show(str(decimal))}')
    if decimal == 'comma' and delimiter == 'comma':
        raise TableError(f'{where}: a comma cannot be both the delimiter and the decimal '
                         'separator (decimal comma: delimiter semicolon, tab or whitespace)')
    if (time_column is None) == (rate_hz is None):
        raise TableError(f'{where}: give either a time column or a sample rate (rate_hz), '
                         f'{"not both" if rate_hz is not None else "got neither"}')
    if rate_hz is not None:
        rate_hz = _check_positive('rate_hz', rate_hz, where, 'Hz')
        if 1e9 / rate_hz < MIN_SPACING_NS:
            raise TableError(f'{where}: rate_hz {rate_hz!r} Hz is too high (samples less than '
                             f'{MIN_SPACING_NS} ns apart)')
    return path, where, _Options(
        columns=(('input', 'input_column', input_column),
                 ('output', 'output_column', output_column),
                 ('time', 'time_column', time_column)),
        rate_hz=rate_hz,
        factors={'input': INPUT_UNITS[input_unit], 'output': OUTPUT_UNITS[output_unit],
                 'time': TIME_UNITS[time_unit]},
        units={'input': input_unit, 'output': output_unit, 'time': time_unit},
        delimiter=delimiter, decimal=decimal)


def _not_a_number(cell: str, decimal: str) -> str:
    """Return why a cell that is not a number is not one (for the one-line message)."""
    if not cell:
        return 'an empty cell is not a number'
    shown = _show(cell)
    if decimal == 'comma':
        return f'{shown} is not a number with a decimal comma (decimal comma chosen)'
    if _DECIMAL_COMMA.fullmatch(cell):
        return (f'{shown} is not a number: a decimal comma? (give decimal comma, '
                '--decimal comma, or convert the file)')
    if _NUMERIC_LOOKING.fullmatch(cell):
        return f'{shown} is not a number (a decimal point, no thousands separators)'
    return f'{shown} is not a number'


def _parse(path: Path, where: str, opts: _Options, digest=None) -> Iterator[tuple]:
    """
    Read a table file one line at a time: yield its layout, then its samples.

    The first item is ``(delimiter name, header or None, columns)``; then one
    ``(line, t_s, u_V, y, span_ns)`` per data row, checked (``span_ns`` is
    ``round((t_k - t_0) * 1e9)`` as a float); a table of fewer than :data:`MIN_ROWS` rows is
    refused when the file ends.
    """
    lines = _lines(path, where, digest)
    first_line = first_text = None
    for n, line in lines:
        if line.strip() and not line.lstrip().startswith('#'):
            first_line, first_text = n, line
            break
    if first_line is None:
        raise TableError(f'{where}: no data rows (only blank or # comment lines)')
    delim = _detect(first_text, opts.decimal) if opts.delimiter == 'auto' else opts.delimiter
    spaced = first_text.split()
    if opts.delimiter == 'auto' and delim == 'comma' and len(spaced) > 1 and \
            all(_DECIMAL_COMMA.fullmatch(c) for c in spaced):
        raise TableError(f'{where}, line {first_line}: {_show(first_text.strip())} reads as '
                         'whitespace-separated numbers with decimal commas, not as a '
                         'comma-separated row (give decimal comma, --decimal comma)')
    sep = DELIMITERS[delim]
    first = _split(first_text, sep)
    width = len(first)
    # a header is text: a row with any cell that reads as a number is data (and is refused
    # below if that cell is chosen and not a number here), never taken for a header
    header = None if any(_looks_numeric(c) for c in first) else tuple(first)
    at = f'{where}, line {first_line}' if header else where
    chosen = {role: _choose(role, option, column, header, width, at)
              for role, option, column in opts.columns}
    used = [(r, i) for r, i in chosen.items() if i is not None]
    for k, (role, index) in enumerate(used):
        for other, index2 in used[k + 1:]:
            if index == index2:
                raise TableError(f'{at}: the {role} and the {other} column are the same '
                                 f'column {_column_label(index, header)}')
    yield delim, header, chosen
    number = _NUMBER if opts.decimal == 'point' else _COMMA_NUMBER
    comma = opts.decimal == 'comma'
    labels = {role: _column_label(index, header) for role, index in used}
    timed = chosen['time'] is not None
    rate = opts.rate_hz

    def rows():
        if header is None:
            yield first_line, first
        for n, line in lines:
            if line.strip() and not line.lstrip().startswith('#'):
                cells = _split(line, sep)
                if len(cells) != width:
                    raise TableError(f'{where}, line {n}: {len(cells)} cells, expected {width} '
                                     f'as on line {first_line} ({delim}-delimited)')
                yield n, cells

    count, t0, prev_t, prev_span, prev_line, line0 = 0, 0.0, 0.0, 0.0, first_line, first_line
    for n, cells in rows():
        values = {}
        for role, index in used:
            cell = cells[index]
            if _NOT_FINITE.fullmatch(cell):
                raise TableError(f'{where}, line {n}, column {labels[role]}: {_show(cell)} is '
                                 f'not a finite {role} value')
            if not number.fullmatch(cell):
                raise TableError(f'{where}, line {n}, column {labels[role]}: '
                                 f'{_not_a_number(cell, opts.decimal)}')
            value = float(cell.replace(',', '.') if comma else cell) * opts.factors[role]
            if not math.isfinite(value):
                raise TableError(f'{where}, line {n}, column {labels[role]}: {_show(cell)} '
                                 f'{opts.units[role]} is not finite in SI units')
            values[role] = value
        t_s = values['time'] if timed else count / rate
        if count == 0:
            t0, span, line0 = t_s, 0.0, n
        else:
            offset_s = t_s - t0
            if timed and not math.isfinite(offset_s):
                raise TableError(f'{where}, line {n}, column {labels["time"]}: the time span '
                                 f'from line {line0} is not finite')
            span = offset_s * 1e9
            span = float(round(span)) if math.isfinite(span) else span
            if timed and (not t_s - prev_t > 0 or span - prev_span < MIN_SPACING_NS):
                raise TableError(f'{where}, line {n}, column {labels["time"]}: time '
                                 f'{t_s!r} s does not increase (line {prev_line} has '
                                 f'{prev_t!r} s)')
        yield n, t_s, values['input'], values['output'], span
        count += 1
        prev_t, prev_span, prev_line = t_s, span, n
    if count < MIN_ROWS:
        raise TableError(f'{where}: {count} data rows, need at least {MIN_ROWS}')


def read_table(path: PathLike, input_column: Column = 0, output_column: Column = 1, *,
               time_column: Optional[Column] = None, rate_hz: Optional[float] = None,
               input_unit: str = 'V', output_unit: str = 'm', time_unit: str = 's',
               delimiter: str = 'auto', decimal: str = 'point') -> Table:
    """
    Read the input, the output and the sample times of a text / CSV table, in SI units.

    The file is read once, a line at a time; the samples are kept (four numbers a row), the
    text is not.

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
    decimal : str, optional
        The numbers' decimal separator, a key of :data:`DECIMALS`: ``'point'`` (default) or
        ``'comma'`` (then the delimiter is not a comma; ``'auto'`` detects tab, semicolon or
        whitespace).

    Raises
    ------
    TableError
        One line naming the file and, where there is one, the line and the column: an
        unreadable or non-UTF-8 file, a NUL byte, a line longer than
        :data:`MAX_LINE_CHARS`; unknown options; a time column and a rate both or neither
        given; an unknown column name (listing the header's names) or index; the same column
        chosen twice; a row with another number of cells than the first; a chosen cell that
        is not a number (naming a decimal comma or a thousands separator if it looks like
        one), or not finite (also after the unit conversion); a time that does not increase
        (by at least :data:`MIN_SPACING_NS`); fewer than :data:`MIN_ROWS` data rows.

    Returns
    -------
    Table
        The samples (``t_s`` in s, ``u_V`` in V, ``y`` in m or rad) and what was read.

    """
    path, where, opts = _options(path, input_column, output_column, time_column, rate_hz,
                                 input_unit, output_unit, time_unit, delimiter, decimal)
    rows = _parse(path, where, opts)
    delim, header, chosen = next(rows)
    t, u, y, lines = array('d'), array('d'), array('d'), array('q')
    for n, t_s, u_V, y_k, _ in rows:
        lines.append(n)
        t.append(t_s)
        u.append(u_V)
        y.append(y_k)
    return Table(t_s=np.array(t, dtype=float), u_V=np.array(u, dtype=float),
                 y=np.array(y, dtype=float),
                 y_unit='m' if output_unit in STROKE_UNITS else 'rad', source=str(path),
                 delimiter=delim, header=header, columns=chosen, input_unit=input_unit,
                 output_unit=output_unit,
                 time_unit=None if chosen['time'] is None else time_unit,
                 rate_hz=opts.rate_hz, lines=np.array(lines, dtype=np.int64), decimal=decimal)


def scan_table(path: PathLike, input_column: Column = 0, output_column: Column = 1, *,
               time_column: Optional[Column] = None, rate_hz: Optional[float] = None,
               input_unit: str = 'V', output_unit: str = 'm', time_unit: str = 's',
               delimiter: str = 'auto', decimal: str = 'point') -> TableScan:
    """
    Check a table file in full, one line at a time, and keep none of its samples.

    The same checks as :func:`read_table`'s; the result (:class:`TableScan`) reads the
    samples from the file again when :func:`write_bag` asks.  The file must be a regular
    file (a pipe cannot be read twice: :func:`open_table` reads one with :func:`read_table`).
    Parameters and refusals: :func:`read_table`'s, and a file that is not a regular file.
    """
    path, where, opts = _options(path, input_column, output_column, time_column, rate_hz,
                                 input_unit, output_unit, time_unit, delimiter, decimal)
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError) as err:        # ValueError: a NUL in the path
        raise TableError(f'{where}: cannot read ({getattr(err, "strerror", None) or err})') \
            from None
    if not stat.S_ISREG(mode) and not stat.S_ISDIR(mode):
        raise TableError(f'{where}: not a regular file (a scan reads the file twice)')
    digest = hashlib.sha256()
    rows = _parse(path, where, opts, digest)
    delim, header, chosen = next(rows)
    count, lo_u, hi_u, lo_y, hi_y = 0, math.inf, -math.inf, math.inf, -math.inf
    first_line = last_line = 0
    t0 = last_span = 0.0
    prev_span, min_step = 0, None
    for n, t_s, u_V, y, span in rows:
        if count == 0:
            first_line, t0 = n, t_s
        else:
            step = int(span) - prev_span if math.isfinite(span) else None
            if step is not None and (min_step is None or step < min_step):
                min_step = step
        if math.isfinite(span):
            prev_span = int(span)
        lo_u, hi_u = min(lo_u, u_V), max(hi_u, u_V)
        lo_y, hi_y = min(lo_y, y), max(hi_y, y)
        last_line, last_span = n, span
        count += 1
    return TableScan(
        source=str(path), delimiter=delim, decimal=decimal, header=header, columns=chosen,
        input_unit=input_unit, output_unit=output_unit,
        time_unit=None if chosen['time'] is None else time_unit, rate_hz=opts.rate_hz,
        y_unit='m' if output_unit in STROKE_UNITS else 'rad', count=count, first_time_s=t0,
        line_range=(first_line, last_line), input_range_V=(lo_u + 0.0, hi_u + 0.0),
        output_range=(lo_y + 0.0, hi_y + 0.0), last_span_ns=last_span,
        min_step_ns=0 if min_step is None else min_step, digest=digest.digest(),
        options=opts)


def open_table(path: PathLike, input_column: Column = 0, output_column: Column = 1, *,
               time_column: Optional[Column] = None, rate_hz: Optional[float] = None,
               input_unit: str = 'V', output_unit: str = 'm', time_unit: str = 's',
               delimiter: str = 'auto', decimal: str = 'point') -> _Source:
    """
    Return a table as :func:`write_bag` takes it: scanned if it is a file, else read.

    A regular file gives a :class:`TableScan` (:func:`scan_table`: the import's memory does
    not grow with the file); a pipe or a device gives a :class:`Table` (:func:`read_table`,
    read once).  Parameters and refusals: :func:`read_table`'s.
    """
    kwargs = {'time_column': time_column, 'rate_hz': rate_hz, 'input_unit': input_unit,
              'output_unit': output_unit, 'time_unit': time_unit, 'delimiter': delimiter,
              'decimal': decimal}
    try:
        mode = os.stat(path).st_mode
    except (OSError, TypeError, ValueError):
        mode = stat.S_IFREG               # scan_table names the problem
    special = not stat.S_ISREG(mode) and not stat.S_ISDIR(mode)
    read = read_table if special else scan_table
    return read(path, input_column, output_column, **kwargs)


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


def _stamp_plan(table: _Source, start_time_s: float) -> tuple:
    """Check the stamps of a table's samples; return ``(first sample ns, command offset ns)``."""
    where = _path_text(table.source)
    if isinstance(start_time_s, bool) or not isinstance(start_time_s, (int, float)) \
            or not math.isfinite(start_time_s) or start_time_s < 0:
        raise TableError(f'{where}: start_time_s must be a finite number >= 0 s, got '
                         f'{start_time_s!r}')
    span_ns = table.last_span_ns
    end_s = float(start_time_s) + float(span_ns) * 1e-9
    if end_s >= MAX_STAMP_S:
        raise TableError(f'{where}: the last stamp would be {end_s:.6g} s, beyond '
                         f'{MAX_STAMP_S} s (start_time_s {start_time_s!r} s, duration '
                         f'{span_ns * 1e-9:.6g} s)')
    first_ns = int(round(start_time_s * 1e9))
    offset = int(table.min_step_ns) // 2
    if offset < 1:
        raise TableError(f'{where}: samples less than {MIN_SPACING_NS} ns apart')
    if first_ns - offset < 0:
        raise TableError(f'{where}: start_time_s {start_time_s!r} s is below half the sample '
                         f'spacing ({offset * 1e-9:.9g} s): a command stamp would be negative')
    return first_ns, offset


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
    first_ns, offset = _stamp_plan(table, start_time_s)
    sample = first_ns + np.round((table.t_s - table.t_s[0]) * 1e9).astype(np.int64)
    return sample, sample - offset, offset


def describe(table: _Source, muscles: str, joint_name: str, offset_ns: int) -> str:
    """Return the import record stored in the bag's ``custom_data`` (one line of JSON)."""
    record = {
        'source': Path(table.source).name, 'source_path': str(Path(table.source).resolve()),
        'delimiter': table.delimiter, 'header': list(table.header) if table.header else None,
        'columns': {r: None if i is None else
                    {'index': i, 'name': table.header[i] if table.header else None}
                    for r, i in table.columns.items()},
        'units': {'input': table.input_unit, 'output': table.output_unit,
                  'time': table.time_unit},
        'si_units': {'input': 'V', 'output': table.y_unit, 'time': 's'},
        'rate_hz': table.rate_hz, 'samples': len(table),
        'first_time_s': float(table.first_time_s), 'lines': list(table.line_range),
        'muscles': muscles, 'joint_name': joint_name, 'command_offset_ns': int(offset_ns),
    }
    if table.decimal != 'point':              # only then: a decimal point's record unchanged
        record['decimal'] = table.decimal
    return json.dumps(record, sort_keys=True)


def write_bag(table: _Source, out: PathLike, *, muscles: str = SINGLE,
              joint_name: str = DEFAULT_JOINT_NAME,
              start_time_s: float = DEFAULT_START_TIME_S,
              storage: str = 'mcap') -> ImportSummary:
    """
    Write a table as a bag the trainer reads (``/joint_states`` and ``/muscle_command``).

    The samples are written one at a time as ``table.samples()`` gives them (a
    :class:`TableScan` reads them from its file then, holding one row at a time).

    Parameters
    ----------
    table : Table or TableScan
        What :func:`read_table`, :func:`scan_table` or :func:`open_table` returned.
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
        A bad layout, joint name or start time, or an antagonistic bag of a stroke; a
        scanned file that changed or cannot be read again (no bag is left).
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
    first_ns, offset = _stamp_plan(table, start_time_s)
    out = Path(out)
    names = muscle_names(joint_name, muscles)
    js_topic, cmd_topic = '/' + TOPIC_JOINT_STATES, '/' + TOPIC_MUSCLE_COMMAND
    t0 = table.first_time_s
    writer = BagWriter(out, storage)             # refuses an existing path: nothing created
    try:
        with writer:
            writer.add_topic(js_topic, JOINT_STATE_TYPE)
            writer.add_topic(cmd_topic, MUSCLE_COMMAND_TYPE)
            writer.set_custom_data(CUSTOM_DATA_KEY,
                                   describe(table, muscles, joint_name, offset))
            for t_s, u, y in table.samples():
                sides = command_sides(u) if muscles == ANTAGONISTIC else (u, 0.0, 1.0, 0.0)
                t_js = first_ns + int(round((t_s - t0) * 1e9))
                t_cmd = t_js - offset
                writer.write(cmd_topic, t_cmd, muscle_command(t_cmd, names, sides))
                writer.write(js_topic, t_js, joint_state(t_js, [joint_name], [y]))
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    duration = int(table.last_span_ns) * 1e-9
    return ImportSummary(
        bag=str(out), samples=len(table), duration_s=duration,
        rate_hz=(len(table) - 1) / duration, input_range_V=table.input_range_V,
        output_range=table.output_range, output_unit=table.y_unit,
        topics=(js_topic, cmd_topic), muscles=muscles, joint_name=joint_name,
        stamp_offset_ns=offset)
