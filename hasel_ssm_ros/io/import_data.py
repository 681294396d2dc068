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
``import_data``: turn a lab's text / CSV measurements into a bag the trainer reads.

``import_data data.txt --rate-hz 100 --output-unit mm --out bag`` reads a headerless
two-column file (column 0 the voltage in V, column 1 the stroke in mm, 100 Hz) and writes the
bag folder ``bag`` with ``/joint_states`` and ``/muscle_command`` of the single-muscle layout
(:mod:`hasel_ssm_ros.io.text`, doc/import_data.md).  It prints one summary line and exits 0;
every failure (a bad file or option, an existing ``--out``, a file it cannot read or that
changes while it is read, a bag it cannot write, running out of memory, an unexpected error)
is one line on stderr and exit status 2, an interrupt (Ctrl-C) one line and status 130, and no
bag is left behind.  A regular file is read twice, one line at a time (checked in full, then
written), so the memory does not grow with the file.  No rclpy here.
"""

from __future__ import annotations

import argparse
import sys
from typing import Optional, Sequence

from hasel_ssm_ros.interfaces import ANTAGONISTIC, MUSCLES, SINGLE
from hasel_ssm_ros.io.bags import BagError, STORAGES
from hasel_ssm_ros.io.text import (DECIMALS, DEFAULT_JOINT_NAME, DEFAULT_START_TIME_S,
                                   DELIMITERS, INPUT_UNITS, open_table, OUTPUT_UNITS,
                                   TableError, TIME_UNITS, write_bag)

EXIT_BAD_INPUT = 2
"""Exit status on any failure (argparse's own status for a bad command line)."""
EXIT_INTERRUPTED = 130
"""Exit status after an interrupt (SIGINT, Ctrl-C): 128 + 2, as a shell reports it."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line on stderr and status 2."""

    def error(self, message: str):
        """Print one line and exit with status 2."""
        self.exit(EXIT_BAD_INPUT, f'import_data: {" ".join(message.split())}\n')


def build_parser() -> argparse.ArgumentParser:
    """Return the command line of ``import_data``."""
    p = _Parser(prog='import_data', description=(
        'Import a text / CSV table of measurements (input voltage, output stroke or angle, '
        'and a time column or a sample rate) as a rosbag2 bag for the trainer.'))
    p.add_argument('file', help='the table (UTF-8 text; # comment lines, optional header)')
    p.add_argument('--out', required=True, help='bag folder to write (must not exist)')
    p.add_argument('--input-column', default='0',
                   help='input (voltage) column: header name or 0-based index (default 0)')
    p.add_argument('--output-column', default='1',
                   help='output (stroke or angle) column: name or 0-based index (default 1)')
    when = p.add_mutually_exclusive_group()
    when.add_argument('--time-column', default=None,
                      help='column of the sample times (strictly increasing), name or index')
    when.add_argument('--rate-hz', type=float, default=None,
                      help='sample rate in Hz instead of a time column')
    p.add_argument('--time-unit', choices=list(TIME_UNITS), default='s',
                   help='unit of the time column (default s)')
    p.add_argument('--input-unit', choices=list(INPUT_UNITS), default='V',
                   help='unit of the input column (default V)')
    p.add_argument('--output-unit', choices=list(OUTPUT_UNITS), default='m',
                   help='unit of the output column: m | mm | um (stroke), rad | deg (angle); '
                        'default m')
    p.add_argument('--delimiter', choices=['auto', *DELIMITERS], default='auto',
                   help='cell delimiter (default auto: tab, semicolon, comma or whitespace)')
    p.add_argument('--decimal', choices=list(DECIMALS), default='point',
                   help='decimal separator of the numbers (default point; comma: 1,5 with a '
                        'semicolon, tab or whitespace delimiter)')
    p.add_argument('--joint-name', default=DEFAULT_JOINT_NAME,
                   help=f'joint name in the bag (default {DEFAULT_JOINT_NAME}; give the '
                        'trainer the same joint_name)')
    p.add_argument('--muscles', choices=list(MUSCLES), default=SINGLE,
                   help=f'layout: {SINGLE} (one muscle, no clutch; default) or {ANTAGONISTIC} '
                        '(signed input split into V_R, V_L with the clutches; angle output)')
    p.add_argument('--start-time-s', type=float, default=DEFAULT_START_TIME_S,
                   help=f'stamp of the first sample in s (default {DEFAULT_START_TIME_S})')
    p.add_argument('--storage', choices=list(STORAGES), default='mcap',
                   help='storage plugin of the bag (default mcap)')
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """
    Run ``import_data``; return the exit status (0 written, 2 refused).

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments (default ``sys.argv[1:]``).

    """
    args = build_parser().parse_args(argv)
    try:
        table = open_table(args.file, args.input_column, args.output_column,
                           time_column=args.time_column, rate_hz=args.rate_hz,
                           input_unit=args.input_unit, output_unit=args.output_unit,
                           time_unit=args.time_unit, delimiter=args.delimiter,
                           decimal=args.decimal)
        summary = write_bag(table, args.out, muscles=args.muscles, joint_name=args.joint_name,
                            start_time_s=args.start_time_s, storage=args.storage)
    except (TableError, BagError) as err:
        return _fail(str(err))
    except MemoryError:
        return _fail(f'{args.file}: out of memory while importing (no bag written)')
    except KeyboardInterrupt:
        return _fail('interrupted (no bag written)', EXIT_INTERRUPTED)
    except OSError as err:
        return _fail(f'{err.filename or args.file}: {err.strerror or err} (no bag written)')
    except Exception as err:  # noqa: B902  (one line, never a traceback)
        return _fail(f'{args.file}: unexpected {type(err).__name__}: {err} (no bag written; '
                     'please report it)')
    _write_line(sys.stdout, summary.one_line())
    return 0


def _write_line(stream, text: str) -> None:
    """Write one line, escaping what the stream's encoding cannot hold (never raising)."""
    encoding = getattr(stream, 'encoding', None) or 'utf-8'
    stream.write(text.encode(encoding, 'backslashreplace').decode(encoding) + '\n')
    stream.flush()


def _fail(message: str, status: int = EXIT_BAD_INPUT) -> int:
    """Print ``import_data: <message>`` as one line on stderr; return ``status``."""
    _write_line(sys.stderr, f'import_data: {" ".join(str(message).split())}')
    return status


if __name__ == '__main__':
    sys.exit(main())
