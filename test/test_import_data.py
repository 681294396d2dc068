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

"""Issue 11, finding 1: a lab's text / CSV measurements imported as a bag the trainer reads."""

import contextlib
import io
import json
import math
import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import threading
import tracemalloc

from hasel_ssm_ros import training
from hasel_ssm_ros.interfaces import JOINT_STATE_TYPE, MUSCLE_COMMAND_TYPE
from hasel_ssm_ros.io import bags, text
from hasel_ssm_ros.io.import_data import main
from hasel_ssm_ros.io.text import read_table, TableError, write_bag
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest

STROKE_MM = [0.0, 0.125, 0.5, 1.25, 2.0, 2.5]
VOLTS = [0.0, 1000.0, 2500.0, 4000.0, 6000.0, 8000.0]


def _write(tmp_path, name, content, mode='w'):
    path = tmp_path / name
    if mode == 'wb':
        path.write_bytes(content)
    else:
        path.write_text(content, encoding='utf-8')
    return path


def _plain_txt(tmp_path):
    """Return a headerless two-column file (V, mm) with comments and blank lines."""
    rows = '\n'.join(f'  {v!r}\t  {s!r} ' if k % 2 else f'{v!r}   {s!r}'
                     for k, (v, s) in enumerate(zip(VOLTS, STROKE_MM)))
    return _write(tmp_path, 'data.txt', f'# bench run 3, 100 Hz\n\n{rows}\n\n# end\n')


def _one_line(err):
    msg = str(err)
    assert '\n' not in msg and '\r' not in msg, msg
    return msg


# ---------------------------------------------------------------------------- reading
def test_a_headerless_whitespace_file_with_a_rate_is_read_in_si_units(tmp_path):
    path = _plain_txt(tmp_path)
    table = read_table(path, rate_hz=100, output_unit='mm')
    assert len(table) == len(VOLTS)
    assert table.delimiter == 'whitespace' and table.header is None
    assert table.columns == {'input': 0, 'output': 1, 'time': None}
    np.testing.assert_array_equal(table.u_V, VOLTS)
    np.testing.assert_array_equal(table.y, np.array(STROKE_MM) * 1e-3)
    np.testing.assert_allclose(table.t_s, np.arange(len(VOLTS)) * 0.01, rtol=0, atol=1e-15)
    assert table.y_unit == 'm' and table.rate_hz == 100.0 and table.time_unit is None
    assert list(table.lines) == [3, 4, 5, 6, 7, 8]
    assert table.duration_s == pytest.approx(0.05)


def test_a_csv_with_a_header_and_a_time_column_is_read_by_column_names(tmp_path):
    path = _write(tmp_path, 'run.csv', '# logger v2\ntime,Voltage,stroke,note\n'
                  '0.5,0,0.0,start\n0.51,100,0.001,x\n0.53,200,0.004,"a b"\n')
    table = read_table(path, 'voltage', 'stroke', time_column='time', output_unit='mm')
    assert table.delimiter == 'comma'
    assert table.header == ('time', 'Voltage', 'stroke', 'note')
    assert table.columns == {'input': 1, 'output': 2, 'time': 0}
    assert table.column_name('input') == "1 'Voltage'"
    np.testing.assert_array_equal(table.t_s, [0.5, 0.51, 0.53])
    np.testing.assert_array_equal(table.u_V, [0.0, 100.0, 200.0])
    np.testing.assert_array_equal(table.y, np.array([0.0, 0.001, 0.004]) * 1e-3)


def test_a_semicolon_table_in_kv_and_um_is_converted_to_v_and_m(tmp_path):
    path = _write(tmp_path, 'eu.csv', 'u_kV;s_um\n0;0\n1.5;12.5\n7.25;-3\n')
    table = read_table(path, 'u_kV', 's_um', rate_hz=50, input_unit='kV', output_unit='um')
    assert table.delimiter == 'semicolon'
    np.testing.assert_array_equal(table.u_V, np.array([0.0, 1.5, 7.25]) * 1e3)
    np.testing.assert_array_equal(table.y, np.array([0.0, 12.5, -3.0]) * 1e-6)
    np.testing.assert_allclose(table.t_s, [0.0, 0.02, 0.04])


def test_tab_and_index_columns_under_a_header_and_a_time_column_in_ms(tmp_path):
    path = _write(tmp_path, 'tab.tsv', 't_ms\tangle_deg\tu\n0\t0\t0\n10\t90\t-100\n'
                  '20\t-45\t50\n')
    table = read_table(path, '2', 1, time_column=0, time_unit='ms', output_unit='deg')
    assert table.delimiter == 'tab'
    np.testing.assert_allclose(table.t_s, [0.0, 0.01, 0.02])
    np.testing.assert_array_equal(table.u_V, [0.0, -100.0, 50.0])
    np.testing.assert_array_equal(table.y, np.array([0.0, 90.0, -45.0]) * (math.pi / 180))
    assert table.y_unit == 'rad'


def test_the_delimiter_can_be_forced(tmp_path):
    path = _write(tmp_path, 'x.txt', '1.5 2 x,3\n2.5 4 x,3\n')
    with pytest.raises(TableError, match=r"line 1, column 0: '1.5 2 x' is not a number"):
        read_table(path, rate_hz=10)
    table = read_table(path, rate_hz=10, delimiter='whitespace')
    np.testing.assert_array_equal(table.u_V, [1.5, 2.5])
    np.testing.assert_array_equal(table.y, [2.0, 4.0])


ERRORS = [
    # (file content, read_table keywords, regex the one-line message must match)
    ('1 2\n3\n', {}, r'x\.txt, line 2: 1 cells, expected 2 as on line 1 \(whitespace'),
    ('a,b\n1,2\n3,4,5\n', {}, r'x\.txt, line 3: 3 cells, expected 2 as on line 1 \(comma'),
    ('1 2\n3 abc\n', {}, r"x\.txt, line 2, column 1: 'abc' is not a number"),
    ('1 2\n1_0 2\n', {}, r"x\.txt, line 2, column 0: '1_0' is not a number"),
    ('v,s\n1,2\n,3\n', {'input_column': 'v', 'output_column': 's'},
     r"x\.txt, line 3, column 0 'v': an empty cell is not a number"),
    ('1 2\n3 nan\n', {}, r"x\.txt, line 2, column 1: 'nan' is not a finite output value"),
    ('1 2\n-inf 3\n', {}, r"x\.txt, line 2, column 0: '-inf' is not a finite input value"),
    ('1e306 2\n1 3\n', {'input_unit': 'kV'},
     r"x\.txt, line 1, column 0: '1e306' kV is not finite in SI units"),
    ('0 1 2\n0.01 1 2\n0.01 1 3\n', {'time_column': 0, 'input_column': 1,
                                     'output_column': 2, 'rate_hz': None},
     r'x\.txt, line 3, column 0: time 0\.01 s does not increase \(line 2 has 0\.01 s\)'),
    ('t u s\n0 1 2\n# gap\n0.2 1 2\n0.1 1 3\n',
     {'time_column': 't', 'input_column': 'u', 'output_column': 's', 'rate_hz': None},
     r"x\.txt, line 5, column 0 't': time 0\.1 s does not increase \(line 4 has 0\.2 s\)"),
    ('t,voltage,stroke\n0,1,2\n1,1,2\n', {'input_column': 'volts'},
     r"x\.txt, line 1: no input column 'volts' \(the header has 't', 'voltage', 'stroke'\)"),
    ('1 2\n3 4\n', {'output_column': 'stroke'},
     r"x\.txt: output column 'stroke' given by name, but the table has no header row; give "
     r'a 0-based index \(0\.\.1\)'),
    ('1 2\n3 4\n', {'output_column': 2},
     r'x\.txt: output column 2 does not exist \(the table has 2 columns: 0\.\.1\)'),
    ('1 2\n3 4\n', {'output_column': 0}, r'x\.txt: the input and the output column are the '
                                         r'same column 0'),
    ('# only\n1 2\n', {}, r'x\.txt: 1 data rows, need at least 2'),
    ('u s\n1 2\n', {}, r'x\.txt: 1 data rows, need at least 2'),
    ('', {}, r'x\.txt: no data rows \(only blank or # comment lines\)'),
    ('# nothing\n\n  \n', {}, r'x\.txt: no data rows'),
    ('0 1 2\n1 3 4\n', {'time_column': 0, 'input_column': 1, 'output_column': 2},
     r'x\.txt: give either a time column or a sample rate \(rate_hz\), not both'),
    ('1 2\n3 4\n', {'rate_hz': None},
     r'x\.txt: give either a time column or a sample rate \(rate_hz\), got neither'),
    ('1 2\n3 4\n', {'rate_hz': 0.0}, r'x\.txt: rate_hz must be finite and > 0 Hz, got 0\.0'),
    ('1 2\n3 4\n', {'rate_hz': float('nan')}, r'x\.txt: rate_hz must be finite and > 0 Hz'),
    ('1 2\n3 4\n', {'input_unit': 'mV'},
     r"x\.txt: input_unit must be one of V \| kV, got 'mV'"),
    ('1 2\n3 4\n', {'output_unit': 'cm'}, r'x\.txt: output_unit must be one of m \| mm \| um '
                                          r'\| rad \| deg'),
    ('1 2\n3 4\n', {'delimiter': 'pipe'}, r'x\.txt: delimiter must be auto \| comma'),
]


@pytest.mark.parametrize('content, kwargs, pattern', ERRORS,
                         ids=[f'error{i}' for i in range(len(ERRORS))])
def test_a_bad_table_is_refused_in_one_line_naming_file_line_and_column(
        tmp_path, content, kwargs, pattern):
    path = _write(tmp_path, 'x.txt', content)
    kwargs = {'rate_hz': 100.0, **kwargs}
    with pytest.raises(TableError, match=pattern) as exc:
        read_table(path, **kwargs)
    _one_line(exc.value)
    assert str(path) in str(exc.value)


def test_a_file_that_cannot_be_read_or_is_not_utf8_is_refused(tmp_path):
    with pytest.raises(TableError, match=r'missing\.txt: cannot read \(No such file'):
        read_table(tmp_path / 'missing.txt', rate_hz=1)
    path = _write(tmp_path, 'bin.txt', b'1 2\n3 4\n\xff\xfe 1\n', mode='wb')
    with pytest.raises(TableError, match=r'bin\.txt, line 3: not UTF-8 text \(byte 0xff\)'):
        read_table(path, rate_hz=1)
    path = _write(tmp_path, 'nul.txt', b'1 2\n3\x00 4\n', mode='wb')
    with pytest.raises(TableError, match=r'nul\.txt, line 2: a NUL byte'):
        read_table(path, rate_hz=1)


def test_a_byte_order_mark_and_crlf_line_ends_are_accepted(tmp_path):
    path = _write(tmp_path, 'bom.csv', '\ufeffu,s\r\n1,2\r\n3,4\r\n'.encode('utf-8'), 'wb')
    table = read_table(path, 'u', 's', rate_hz=10)
    assert table.header == ('u', 's')
    np.testing.assert_array_equal(table.u_V, [1.0, 3.0])


# ---------------------------------------------------------------------------- writing
def test_a_single_muscle_bag_holds_the_table_with_commands_half_a_spacing_early(tmp_path):
    table = read_table(_plain_txt(tmp_path), rate_hz=100, output_unit='mm')
    summary = write_bag(table, tmp_path / 'bag', joint_name='hasel')
    js = bags.read_joint_states(tmp_path / 'bag', 'joint_states')
    cmd = bags.read_muscle_commands(tmp_path / 'bag', 'muscle_command')
    assert js.topic == '/joint_states' and cmd.topic == '/muscle_command'
    assert js.name == ['hasel'] and cmd.name == ['hasel']
    np.testing.assert_array_equal(js.position[:, 0], table.y)
    assert js.velocity.shape == (6, 0) and js.effort.shape == (6, 0)
    np.testing.assert_array_equal(cmd.effort[:, 0], table.u_V)
    assert cmd.position.shape == (6, 0) and cmd.velocity.shape == (6, 0)
    expected = 1_000_000_000 + 10_000_000 * np.arange(6)
    np.testing.assert_array_equal(js.stamp_ns, expected)
    np.testing.assert_array_equal(cmd.stamp_ns, expected - 5_000_000)
    np.testing.assert_array_equal(js.recv_ns, js.stamp_ns)
    # the trainer's zero-order hold: the last command strictly before each sample is its own
    idx = np.searchsorted(cmd.stamp_ns, js.stamp_ns, side='left') - 1
    np.testing.assert_array_equal(idx, np.arange(6))
    assert summary.samples == 6 and summary.stamp_offset_ns == 5_000_000
    assert summary.duration_s == pytest.approx(0.05) and summary.rate_hz == pytest.approx(100)
    assert summary.input_range_V == (0.0, 8000.0)
    assert summary.output_range == (0.0, 2.5e-3) and summary.output_unit == 'm'
    assert summary.topics == ('/joint_states', '/muscle_command')


def test_the_import_is_described_in_the_bags_custom_data(tmp_path):
    path = _write(tmp_path, 'run.csv', 't,u,s\n2.0,1,0.5\n2.01,2,0.6\n2.03,3,0.7\n')
    table = read_table(path, 'u', 's', time_column='t', output_unit='mm')
    write_bag(table, tmp_path / 'bag')
    record = json.loads(bags.read_custom_data(tmp_path / 'bag')[text.CUSTOM_DATA_KEY])
    assert record['source'] == 'run.csv' and record['source_path'] == str(path.resolve())
    assert record['columns'] == {'input': {'index': 1, 'name': 'u'},
                                 'output': {'index': 2, 'name': 's'},
                                 'time': {'index': 0, 'name': 't'}}
    assert record['units'] == {'input': 'V', 'output': 'mm', 'time': 's'}
    assert record['si_units'] == {'input': 'V', 'output': 'm', 'time': 's'}
    assert record['first_time_s'] == 2.0 and record['samples'] == 3
    assert record['muscles'] == 'single' and record['joint_name'] == 'hasel'
    assert record['command_offset_ns'] == 5_000_000 and record['rate_hz'] is None
    meta = (tmp_path / 'bag' / 'metadata.yaml').read_text()
    assert 'version: 9' in meta and 'storage_identifier: mcap' in meta


def test_an_irregular_time_column_keeps_its_spacing_and_the_start_time_is_chosen(tmp_path):
    path = _write(tmp_path, 'irr.txt', '10.0 1 0\n10.004 2 1\n10.01 3 2\n10.011 4 3\n')
    table = read_table(path, 1, 2, time_column=0)
    write_bag(table, tmp_path / 'bag', start_time_s=0.25)
    js = bags.read_joint_states(tmp_path / 'bag', 'joint_states')
    cmd = bags.read_muscle_commands(tmp_path / 'bag', 'muscle_command')
    np.testing.assert_array_equal(js.stamp_ns, [250_000_000, 254_000_000, 260_000_000,
                                                261_000_000])
    np.testing.assert_array_equal(cmd.stamp_ns, js.stamp_ns - 500_000)


def test_antagonistic_in_deg_round_trips_through_the_trainers_loader(tmp_path):
    u = [0.0, 1500.0, -2000.0, -0.5, 7999.0, 0.0, -8000.0]
    deg = [0.0, 10.0, -12.5, -0.1, 45.0, 0.0, -60.0]
    rows = '\n'.join(f'{a!r},{b!r}' for a, b in zip(u, deg))
    path = _write(tmp_path, 'joint.csv', f'u_V,theta_deg\n{rows}\n')
    table = read_table(path, 'u_V', 'theta_deg', rate_hz=1000, output_unit='deg')
    write_bag(table, tmp_path / 'bag', muscles='antagonistic', joint_name='elbow')
    t_s, u_V, theta = training.load_forced_trajectory(tmp_path / 'bag', joint_name='elbow')
    np.testing.assert_array_equal(u_V, table.u_V)
    np.testing.assert_array_equal(theta, np.array(deg) * (math.pi / 180))
    np.testing.assert_allclose(t_s, np.arange(len(u)) * 1e-3, rtol=0, atol=1e-12)
    cmd = bags.read_muscle_commands(tmp_path / 'bag', 'muscle_command')
    assert cmd.name == ['elbow_right', 'elbow_left']
    np.testing.assert_array_equal(cmd.effort, [text.command_sides(v)[:2] for v in u])
    np.testing.assert_array_equal(cmd.position, [[0, 0], [1, 0], [0, 1], [0, 1], [1, 0],
                                                 [0, 0], [0, 1]])
    assert np.all(cmd.effort >= 0)


def test_antagonistic_refuses_a_stroke_and_bad_write_options_leave_nothing(tmp_path):
    table = read_table(_plain_txt(tmp_path), rate_hz=100, output_unit='mm')
    out = tmp_path / 'bag'
    cases = [({'muscles': 'antagonistic'}, r"the antagonistic joint's output is its angle "
                                           r'\(rad \| deg\), got a stroke in mm'),
             ({'muscles': 'triple'}, r'muscles must be one of antagonistic \| single'),
             ({'joint_name': ''}, r'joint_name must be a non-empty printable name'),
             ({'start_time_s': 0.001}, r'start_time_s 0\.001 s is below half the sample '
                                       r'spacing \(0\.005 s\)'),
             ({'start_time_s': -1.0}, r'start_time_s must be a finite number >= 0 s'),
             ({'start_time_s': 3e9}, r'the last stamp would be 3e\+09 s, beyond 2147483647 s')]
    for kwargs, pattern in cases:
        with pytest.raises(TableError, match=pattern) as exc:
            write_bag(table, out, **kwargs)
        _one_line(exc.value)
        assert not out.exists()


def test_a_failure_while_writing_leaves_no_half_bag_and_an_existing_path_is_kept(
        tmp_path, monkeypatch):
    table = read_table(_plain_txt(tmp_path), rate_hz=100, output_unit='mm')
    calls = []

    def failing(*args, **kwargs):
        calls.append(args)
        if len(calls) > 3:
            raise bags.BagError('disk full (simulated)')
        return bags.joint_state(*args, **kwargs)

    monkeypatch.setattr(text, 'joint_state', failing)
    with pytest.raises(bags.BagError, match='simulated'):
        write_bag(table, tmp_path / 'bag')
    assert not (tmp_path / 'bag').exists() and len(calls) == 4
    monkeypatch.undo()
    (tmp_path / 'taken').mkdir()
    (tmp_path / 'taken' / 'keep.txt').write_text('mine')
    with pytest.raises(bags.BagError, match=r'taken: the path exists already'):
        write_bag(table, tmp_path / 'taken')
    assert (tmp_path / 'taken' / 'keep.txt').read_text() == 'mine'


# ---------------------------------------------------------------------------- CLI
def test_the_plain_command_imports_a_two_column_file(tmp_path, capsys, monkeypatch):
    _plain_txt(tmp_path)
    monkeypatch.chdir(tmp_path)
    assert main(['data.txt', '--rate-hz', '100', '--output-unit', 'mm', '--out', 'bag']) == 0
    out, err = capsys.readouterr()
    assert err == '' and len(out.splitlines()) == 1
    line = out.strip()
    for word in ('wrote bag:', '6 samples', '0.05 s at 100 Hz', 'input 0..8000 V',
                 'output 0..0.0025 m', 'muscles single', 'joint hasel',
                 'topics /joint_states /muscle_command'):
        assert word in line, (word, line)
    js = bags.read_joint_states(tmp_path / 'bag', 'joint_states', joint_name='hasel')
    np.testing.assert_array_equal(js.position[:, 0], np.array(STROKE_MM) * 1e-3)


def test_the_cli_takes_names_units_a_time_column_and_the_antagonistic_layout(tmp_path, capsys):
    path = _write(tmp_path, 'j.csv', 'time;volt_kV;angle\n0;0;0\n0.002;-1.5;-3\n0.004;2;4\n')
    out = tmp_path / 'bag'
    assert main([str(path), '--out', str(out), '--time-column', 'time', '--input-column',
                 'volt_kV', '--output-column', 'angle', '--input-unit', 'kV', '--output-unit',
                 'deg', '--muscles', 'antagonistic', '--joint-name', 'knee',
                 '--storage', 'sqlite3']) == 0
    line = capsys.readouterr().out.strip()
    assert 'input -1500..2000 V' in line and 'muscles antagonistic' in line
    _, u_V, theta = training.load_forced_trajectory(out, joint_name='knee')
    np.testing.assert_array_equal(u_V, [0.0, -1500.0, 2000.0])
    np.testing.assert_allclose(theta, np.radians([0.0, -3.0, 4.0]), rtol=1e-15)
    assert any(p.suffix == '.db3' for p in out.iterdir())


@pytest.mark.parametrize('argv, words', [
    (['{bad}', '--rate-hz', '100'], ["bad.txt, line 3, column 1: 'x' is not a number"]),
    (['{bad}'], ['give either a time column or a sample rate']),
    (['{good}', '--rate-hz', '100', '--output-column', 'stroke'],
     ["output column 'stroke' given by name, but the table has no header row"]),
    (['{good}', '--rate-hz', '-5'], ['rate_hz must be finite and > 0 Hz, got -5.0']),
    (['{good}', '--rate-hz', '100', '--muscles', 'antagonistic', '--output-unit', 'mm'],
     ["the antagonistic joint's output is its angle"]),
    (['{missing}', '--rate-hz', '100'], ['missing.txt: cannot read']),
])
def test_the_cli_refuses_a_bad_file_in_one_line_with_status_2_and_leaves_nothing(
        tmp_path, capsys, argv, words):
    files = {'bad': _write(tmp_path, 'bad.txt', '1 2\n3 4\n5 x\n'), 'good': _plain_txt(tmp_path),
             'missing': tmp_path / 'missing.txt'}
    out = tmp_path / 'bag'
    argv = [a.format(**files) for a in argv] + ['--out', str(out)]
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.out == ''
    lines = captured.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith('import_data: '), captured.err
    for word in words:
        assert word in lines[0], (word, lines[0])
    assert not out.exists()


def test_the_cli_refuses_an_existing_out_and_conflicting_options(tmp_path, capsys):
    path = _plain_txt(tmp_path)
    (tmp_path / 'bag').mkdir()
    assert main([str(path), '--rate-hz', '100', '--out', str(tmp_path / 'bag')]) == 2
    err = capsys.readouterr().err
    assert 'the path exists already' in err and len(err.splitlines()) == 1
    assert list((tmp_path / 'bag').iterdir()) == []
    for argv in (['--rate-hz', '100', '--time-column', '0'], ['--rate-hz', 'fast'],
                 ['--output-unit', 'inch', '--rate-hz', '1'], []):
        with pytest.raises(SystemExit) as exc:
            main([str(path), *argv] + (['--out', str(tmp_path / 'b2')] if argv else []))
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert len(err.splitlines()) == 1 and err.startswith('import_data: '), err
        assert not (tmp_path / 'b2').exists()


def test_the_installed_console_script_runs_in_a_subprocess(tmp_path):
    path = _plain_txt(tmp_path)
    exe = os.path.join(os.path.dirname(sys.executable), 'import_data')
    assert os.access(exe, os.X_OK), f'no console script {exe} (run make venv)'
    proc = subprocess.run([exe, str(path), '--rate-hz', '100', '--output-unit', 'mm', '--out',
                           str(tmp_path / 'bag')], env=dict(os.environ), capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == '' and len(proc.stdout.splitlines()) == 1
    assert '6 samples' in proc.stdout
    cmd = bags.read_muscle_commands(tmp_path / 'bag', 'muscle_command')
    np.testing.assert_array_equal(cmd.effort[:, 0], VOLTS)


# ---------------------------------------------------------------------------- properties
_FINITE = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


@st.composite
def _tables(draw):
    n = draw(st.integers(min_value=2, max_value=25))
    u = draw(st.lists(_FINITE, min_size=n, max_size=n))
    y = draw(st.lists(_FINITE, min_size=n, max_size=n))
    steps = draw(st.lists(st.floats(min_value=1e-6, max_value=10.0), min_size=n - 1,
                          max_size=n - 1))
    t0 = draw(st.floats(min_value=-100.0, max_value=100.0))
    t = list(np.cumsum([t0] + steps))
    delim = draw(st.sampled_from(sorted(text.DELIMITERS)))
    header = draw(st.booleans())
    timed = draw(st.booleans())
    order = draw(st.permutations(['t', 'u', 'y']))
    return n, u, y, t, delim, header, timed, order


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_tables(), st.sampled_from(sorted(text.INPUT_UNITS)),
       st.sampled_from(sorted(text.OUTPUT_UNITS)))
def test_well_formed_tables_round_trip_through_a_bag(case, input_unit, output_unit):
    n, u, y, t, delim, header, timed, order = case
    sep = {'whitespace': '  '}.get(delim, text.DELIMITERS[delim])
    cols = {'t': t, 'u': u, 'y': y}
    lines = ['# generated'] + ([sep.join(order)] if header else [])
    lines += [sep.join(repr(float(cols[c][k])) for c in order) for k in range(n)]
    pick = {c: (c if header else str(order.index(c))) for c in order}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 'table.txt'
        path.write_text('\n'.join(lines) + '\n')
        table = read_table(path, pick['u'], pick['y'], rate_hz=None if timed else 200.0,
                           time_column=pick['t'] if timed else None, input_unit=input_unit,
                           output_unit=output_unit, delimiter=delim)
        assert table.delimiter == delim and len(table) == n
        np.testing.assert_array_equal(table.u_V, np.array(u) * text.INPUT_UNITS[input_unit])
        np.testing.assert_array_equal(table.y, np.array(y) * text.OUTPUT_UNITS[output_unit])
        if timed:
            np.testing.assert_array_equal(table.t_s, t)
        muscles = 'antagonistic' if table.y_unit == 'rad' and n % 2 else 'single'
        write_bag(table, Path(tmp) / 'bag', muscles=muscles, start_time_s=10.0)
        js = bags.read_joint_states(Path(tmp) / 'bag', 'joint_states')
        cmd = bags.read_muscle_commands(Path(tmp) / 'bag', 'muscle_command')
        np.testing.assert_array_equal(js.position[:, 0], table.y)
        idx = np.searchsorted(cmd.stamp_ns, js.stamp_ns, side='left') - 1
        np.testing.assert_array_equal(idx, np.arange(n))
        if muscles == 'single':
            np.testing.assert_array_equal(cmd.effort[:, 0], table.u_V)
        else:
            _, u_back, theta = training.load_forced_trajectory(Path(tmp) / 'bag',
                                                               joint_name='hasel')
            np.testing.assert_array_equal(u_back, table.u_V)
            np.testing.assert_array_equal(theta, table.y)


_GARBAGE = st.lists(st.sampled_from(list('0123456789.-+eE ,;\t\n\r#xnaif_"\'\x00') +
                                    ['nan', 'inf', '1e999', '\u00e9', '\u0661', '\n1 2',
                                     '\n0.5,1,2']), max_size=80).map(''.join)


@st.composite
def _corrupted(draw):
    """Return a well-formed two- or three-column table with garbage spliced in somewhere."""
    n = draw(st.integers(min_value=2, max_value=8))
    rows = ''.join(f'{k * 0.01!r} {draw(_FINITE)!r} {draw(_FINITE)!r}\n' for k in range(n))
    at = draw(st.integers(min_value=0, max_value=len(rows)))
    return rows[:at] + draw(_GARBAGE.map(lambda g: g[:6])) + rows[at:]


@settings(max_examples=300, deadline=None)
@given(st.one_of(_GARBAGE, _corrupted()), st.sampled_from([0, 1, '1']),
       st.sampled_from([1, 2, '2', 'u', 'y']), st.sampled_from([None, 0, 'time']),
       st.sampled_from([None, 100.0, 1e12, -1.0]),
       st.sampled_from(['auto', 'comma', 'whitespace']))
def test_garbage_is_read_or_refused_in_one_line_never_another_exception(
        content, input_column, output_column, time_column, rate_hz, delimiter):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 'g.txt'
        path.write_bytes(content.encode('utf-8'))
        try:
            table = read_table(path, input_column, output_column, time_column=time_column,
                               rate_hz=rate_hz, delimiter=delimiter)
        except TableError as err:
            _one_line(err)
            return
        assert len(table) >= text.MIN_ROWS
        assert np.all(np.isfinite(table.u_V)) and np.all(np.isfinite(table.y))
        assert np.all(np.diff(table.t_s) > 0)
        try:
            write_bag(table, Path(tmp) / 'bag')
        except TableError as err:
            _one_line(err)
            assert not (Path(tmp) / 'bag').exists()
            return
        js = bags.read_joint_states(Path(tmp) / 'bag', 'joint_states')
        np.testing.assert_array_equal(js.position[:, 0], table.y)


def test_the_bag_topics_have_the_types_the_nodes_publish(tmp_path):
    table = read_table(_plain_txt(tmp_path), rate_hz=100, output_unit='mm')
    write_bag(table, tmp_path / 'bag')
    for topic, msgtype in (('/joint_states', JOINT_STATE_TYPE),
                           ('/muscle_command', MUSCLE_COMMAND_TYPE)):
        msgs = bags.read_messages(tmp_path / 'bag', topic, msgtype)
        assert len(msgs) == 6


ROUND_TRIP_VOLTS = [0.0, 1000.0, 2500.0, 4000.0, 6000.0, 8000.0, 3000.0, 0.0]
ROUND_TRIP_STROKE_MM = [0.0, 0.125, 0.5, 1.25, 2.0, 2.5, 0.75, 0.0]


def test_an_imported_single_muscle_bag_gives_back_the_files_voltage_and_stroke(tmp_path):
    path = tmp_path / 'data.txt'
    rows = zip(ROUND_TRIP_VOLTS, ROUND_TRIP_STROKE_MM)
    path.write_text(''.join(f'{v!r} {s!r}\n' for v, s in rows))
    assert main([str(path), '--rate-hz', '100', '--output-unit', 'mm', '--out',
                 str(tmp_path / 'bag')]) == 0
    table = read_table(path, rate_hz=100, output_unit='mm')
    t_s, u_V, s_m = training.load_forced_trajectory(tmp_path / 'bag', joint_name='hasel',
                                                    muscles='single')
    np.testing.assert_array_equal(u_V, ROUND_TRIP_VOLTS)
    np.testing.assert_array_equal(u_V, table.u_V)
    np.testing.assert_array_equal(s_m, table.y)
    np.testing.assert_array_equal(s_m, np.array(ROUND_TRIP_STROKE_MM) * 1e-3)
    np.testing.assert_allclose(t_s, np.arange(len(ROUND_TRIP_VOLTS)) * 0.01, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------- issue 24, 11
# import_data streams (its memory does not grow with the file), every failure is one line
# with status 2, and a data row is never taken for a header (a decimal-comma file).
def _numeric_csv(path, n, seed=1):
    """Write ``n`` rows of ``time,voltage,stroke`` (a header, then 1 kHz samples)."""
    rng = np.random.default_rng(seed)
    with open(path, 'w') as f:
        f.write('time,voltage,stroke\n')
        for k, (u, s) in enumerate(zip(rng.uniform(-8000, 8000, n), rng.uniform(0, 3, n))):
            f.write(f'{k * 0.001!r},{float(u)!r},{float(s)!r}\n')
    return path


def _run(argv):
    """Run import_data in process; return ``(status, stdout, stderr)`` (SystemExit caught)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main(argv)
        except SystemExit as exc:
            status = exc.code
    return status, out.getvalue(), err.getvalue()


def _refused_in_one_line(status, out, err, *words):
    assert status == 2, (status, out, err)
    assert out == '' and len(err.splitlines()) == 1 and err.endswith('\n'), err
    assert err.startswith('import_data: ') and 'Traceback' not in err, err
    for word in words:
        assert word in err, (word, err)


NAMED = ['--time-column', 'time', '--input-column', 'voltage', '--output-column', 'stroke']

MEMORY_ROWS = 3000
"""The small file's rows (the big one has 4x): both beyond one mcap chunk (1 MiB) of bag."""
MEMORY_GROWTH_BYTES = 512 * 1024
"""Allowed peak growth from N to 4N rows (f1df29d: +4.7 MiB; streaming: +0.04 MiB)."""
MEMORY_PEAK_BYTES = 4 * 1024 * 1024
"""Generous bound of the traced peak at 4N rows (f1df29d: 6.6 MiB; streaming: 0.9 MiB)."""


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_import_data_memory_does_not_grow_with_the_file(tmp_path, storage):
    # Python's traced peak (numpy's buffers included) while importing N and 4N rows: the
    # text, the cells and the samples are never held whole, so the peak is the writer's
    # buffers and one row, whatever the file's length (no timing involved)
    small = _numeric_csv(tmp_path / 'small.csv', MEMORY_ROWS)
    big = _numeric_csv(tmp_path / 'big.csv', 4 * MEMORY_ROWS, seed=2)
    warm = _numeric_csv(tmp_path / 'warm.csv', 50)
    assert _run([str(warm), *NAMED, '--storage', storage,
                 '--out', str(tmp_path / 'warm_bag')])[0] == 0   # imports, type caches
    peaks = {}
    for name, path in (('small', small), ('big', big)):
        tracemalloc.start()
        try:
            status, out, err = _run([str(path), *NAMED, '--storage', storage,
                                     '--out', str(tmp_path / f'{name}_bag')])
            peaks[name] = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert status == 0, err
    growth = peaks['big'] - peaks['small']
    assert growth < MEMORY_GROWTH_BYTES and peaks['big'] < MEMORY_PEAK_BYTES, \
        f'peak {peaks["small"] / 2**20:.2f} MiB at {MEMORY_ROWS} rows, ' \
        f'{peaks["big"] / 2**20:.2f} MiB at {4 * MEMORY_ROWS} rows ({storage})'
    js = bags.read_joint_states(tmp_path / 'big_bag', 'joint_states')
    assert js.stamp_ns.size == 4 * MEMORY_ROWS         # and it wrote the whole file
    np.testing.assert_array_equal(
        js.position[:, 0], read_table(big, 'voltage', 'stroke', time_column='time').y)


@pytest.mark.parametrize('phase', ['reading', 'writing'])
def test_out_of_memory_is_one_line_with_status_2_and_leaves_no_bag(tmp_path, monkeypatch,
                                                                   phase):
    path = _numeric_csv(tmp_path / 'run.csv', 200)
    calls = []
    target = {'reading': '_split', 'writing': 'joint_state'}[phase]
    real = getattr(text, target)

    def failing(*args, **kwargs):
        calls.append(1)
        if len(calls) == 120:
            raise MemoryError()
        return real(*args, **kwargs)

    monkeypatch.setattr(text, target, failing)
    status, out, err = _run([str(path), *NAMED, '--out', str(tmp_path / 'bag')])
    _refused_in_one_line(status, out, err, 'run.csv', 'out of memory', 'no bag written')
    assert len(calls) == 120 and not (tmp_path / 'bag').exists()


def test_an_unexpected_error_or_an_interrupt_is_one_line_and_leaves_no_bag(tmp_path,
                                                                           monkeypatch):
    path = _numeric_csv(tmp_path / 'run.csv', 50)
    for exc, status_expected, word in ((RuntimeError('boom'), 2, 'unexpected RuntimeError'),
                                       (OSError(5, 'Input/output error'), 2,
                                        'Input/output error'),
                                       (KeyboardInterrupt(), 130, 'interrupted')):
        calls = []

        def failing(*args, exc=exc, **kwargs):
            calls.append(1)
            if len(calls) == 20:
                raise exc
            return bags.muscle_command(*args, **kwargs)

        monkeypatch.setattr(text, 'muscle_command', failing)
        status, out, err = _run([str(path), *NAMED, '--out', str(tmp_path / 'bag')])
        assert status == status_expected, (exc, err)
        assert out == '' and len(err.splitlines()) == 1 and word in err, err
        assert not (tmp_path / 'bag').exists()


def test_files_that_are_not_tables_are_refused_in_one_line(tmp_path):
    (tmp_path / 'plain').write_text('1 2\n3 4\n')
    png = b'\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR' + bytes(range(256))
    cases = {
        'a directory': (tmp_path, ['Is a directory']),
        'a path through a file': (tmp_path / 'plain' / 'x.csv', ['cannot read',
                                                                 'Not a directory']),
        'a missing file': (tmp_path / 'missing.csv', ['No such file']),
        'a binary file': (_write(tmp_path, 'img.png', png, mode='wb'),
                          ['img.png, line 1: not UTF-8 text (byte 0x89)']),
        'a NUL after text': (_write(tmp_path, 'nul.txt', b'1 2\r3 4\r5\x00 6\r', mode='wb'),
                             ['nul.txt, line 3: a NUL byte']),
        'Latin-1 on a CR-only line 3': (_write(tmp_path, 'l1.txt', b'1 2\r3 4\r5 \xb5\r',
                                               mode='wb'), ['l1.txt, line 3: not UTF-8']),
        'a decimal-comma CSV': (_write(tmp_path, 'eu.csv', '0,001;1200,5\n0,002;1300,5\n'),
                                ['eu.csv, line 1, column 0', 'decimal comma']),
        'a missing column': (_write(tmp_path, 'h.csv', 't,u\n0,1\n1,2\n'),
                             ["no output column 'stroke'"]),
    }
    for path in (str(tmp_path / 'a\0b.csv'), tmp_path / 'a\0b.csv'):     # the API only
        with pytest.raises(TableError, match=r'cannot read \(embedded null'):
            text.open_table(path, rate_hz=100)
    for what, (path, words) in cases.items():
        argv = [str(path), '--rate-hz', '100', '--out', str(tmp_path / 'bag')]
        if what == 'a missing column':
            argv += ['--input-column', 'u', '--output-column', 'stroke']
        status, out, err = _run(argv)
        _refused_in_one_line(status, out, err, *words)
        assert not (tmp_path / 'bag').exists(), what


def test_an_endless_device_is_refused_in_one_line_within_a_memory_limit(tmp_path):
    # /dev/zero never ends: f1df29d read it whole and died of a MemoryError (a traceback,
    # status 1); read a line at a time, its first line is refused at once (2 GiB of address
    # space is the child's limit, ~12x what the imports take with one BLAS thread)
    env = dict(os.environ, OPENBLAS_NUM_THREADS='1', OMP_NUM_THREADS='1', MKL_NUM_THREADS='1')
    proc = subprocess.run(['sh', '-c', 'ulimit -v 2097152 && exec "$0" "$@"', sys.executable,
                           '-m', 'hasel_ssm_ros.io.import_data', '/dev/zero', '--rate-hz',
                           '100', '--out', str(tmp_path / 'bag')],
                          capture_output=True, text=True, timeout=300, env=env)
    _refused_in_one_line(proc.returncode, proc.stdout, proc.stderr,
                         '/dev/zero, line 1: a NUL byte')
    assert not (tmp_path / 'bag').exists()


def test_an_overlong_line_is_refused_naming_it(tmp_path, monkeypatch):
    monkeypatch.setattr(text, 'MAX_LINE_CHARS', 64)
    path = _write(tmp_path, 'long.txt', '1 2\n3 4\n' + '5 ' + '6' * 80 + '\n7 8\n')
    with pytest.raises(TableError, match=r'long\.txt, line 3: longer than 64 characters'):
        read_table(path, rate_hz=10)
    _write(tmp_path, 'ok.txt', '1 2\r\n' + '3 ' + '4' * 62 + '\r\n5 6\r\n')
    assert len(read_table(tmp_path / 'ok.txt', rate_hz=10)) == 3     # 64 + CR LF fits


def test_a_file_that_changes_between_the_scan_and_the_write_leaves_no_bag(tmp_path):
    path = _numeric_csv(tmp_path / 'run.csv', 100)
    scan = text.scan_table(path, 'voltage', 'stroke', time_column='time')
    assert len(scan) == 100 and scan.header == ('time', 'voltage', 'stroke')
    data = path.read_bytes()
    path.write_bytes(data.replace(b'0.001,', b'0.001,1', 1))      # same layout, new value
    with pytest.raises(TableError, match=r'run\.csv: the file changed while it was imported'):
        write_bag(scan, tmp_path / 'bag')
    assert not (tmp_path / 'bag').exists()
    path.write_bytes(data)
    write_bag(scan, tmp_path / 'bag')                           # as scanned: written
    assert bags.read_joint_states(tmp_path / 'bag', 'joint_states').stamp_ns.size == 100


def test_a_pipe_is_read_once_and_imported(tmp_path):
    fifo = tmp_path / 'pipe'
    os.mkfifo(fifo)
    content = ''.join(f'{k * 100.0!r} {k * 0.01!r}\n' for k in range(30))
    writer = threading.Thread(target=fifo.write_text, args=(content,), daemon=True)
    writer.start()
    status, out, err = _run([str(fifo), '--rate-hz', '100', '--out', str(tmp_path / 'bag')])
    writer.join(60)
    assert status == 0 and '30 samples' in out, err
    cmd = bags.read_muscle_commands(tmp_path / 'bag', 'muscle_command')
    np.testing.assert_array_equal(cmd.effort[:, 0], np.arange(30) * 100.0)


def test_the_streamed_import_writes_what_the_in_memory_table_holds(tmp_path):
    # the CLI's scan-then-write and read_table + write_bag: the same bag, byte for byte
    path = _write(tmp_path, 'j.csv', '\ufeff# run\r\ntime;u_kV;theta\r\n' + ''.join(
        f'{0.5 + k * 0.0015 + (k % 3) * 1e-4!r};{math.sin(k) * 7.9!r};"{k * 0.1 - 9!r}"\r\n'
        for k in range(400)))
    opts = {'time_column': 'time', 'input_unit': 'kV', 'output_unit': 'deg'}
    summaries = []
    for source, folder in ((read_table(path, 'u_kV', 'theta', **opts), 'a'),
                           (text.scan_table(path, 'u_kV', 'theta', **opts), 'b')):
        (tmp_path / folder).mkdir()
        summaries.append(write_bag(source, tmp_path / folder / 'bag', muscles='antagonistic',
                                   start_time_s=3.0))
    assert summaries[0].samples == 400
    assert summaries[0].one_line().replace('/a/', '/b/') == summaries[1].one_line()
    files = sorted(p.name for p in (tmp_path / 'a' / 'bag').iterdir())
    assert files == sorted(p.name for p in (tmp_path / 'b' / 'bag').iterdir())
    for name in files:
        assert (tmp_path / 'a' / 'bag' / name).read_bytes() == \
            (tmp_path / 'b' / 'bag' / name).read_bytes(), name


# a data row is never a header: decimal commas and thousands separators
def test_a_decimal_comma_row_is_never_taken_for_a_header(tmp_path):
    rate = {'rate_hz': 100.0}
    cases = [
        # (content, read_table keywords, what the one-line refusal must name)
        ('0,001;1200,5\n0,002;1300,5\n0,003;1400,5\n', rate,
         r"line 1, column 0: '0,001' is not a number: a decimal comma\?"),
        ('0,5;1,5\n0.6;1.6\n0.7;1.7\n', rate,          # f1df29d: 2 samples, line 1 swallowed
         r"line 1, column 0: '0,5' is not a number: a decimal comma\?"),
        ("1'200.5;3\n1300.5;4\n1400.5;5\n", rate,
         r"line 1, column 0: \"1'200.5\" is not a number \(a decimal point, no thousands"),
        ('0,001 1200,5\n0,002 1300,5\n', rate,
         r'line 1: .* reads as whitespace-separated numbers with decimal commas'),
        ('# bench\nt;u;y\n0,001;1200,5;0,1\n0,002;1300,5;0,2\n',
         {'time_column': 't', 'input_column': 'u', 'output_column': 'y'},
         r"line 3, column 1 'u': '1200,5' is not a number: a decimal comma\?"),
    ]
    for k, (content, kwargs, pattern) in enumerate(cases):
        path = _write(tmp_path, f'eu{k}.csv', content)
        with pytest.raises(TableError, match=pattern) as exc:
            read_table(path, **kwargs)
        _one_line(exc.value)


def test_a_decimal_comma_file_is_read_when_asked_and_recorded(tmp_path):
    path = _write(tmp_path, 'eu.csv', 'Zeit;Spannung;Weg\n0,000;1200,5;0,25\n'
                  '0,001;-1300,25;1,5e-1\n0,002;+1400;,75\n')
    table = read_table(path, 'Spannung', 'Weg', time_column='Zeit', output_unit='mm',
                       decimal='comma')
    assert table.delimiter == 'semicolon' and table.decimal == 'comma'
    np.testing.assert_array_equal(table.u_V, [1200.5, -1300.25, 1400.0])
    np.testing.assert_array_equal(table.y, np.array([0.25, 0.15, 0.75]) * 1e-3)
    np.testing.assert_array_equal(table.t_s, [0.0, 0.001, 0.002])
    status, out, err = _run([str(path), '--decimal', 'comma', '--time-column', 'Zeit',
                             '--input-column', 'Spannung', '--output-column', 'Weg',
                             '--output-unit', 'mm', '--out', str(tmp_path / 'bag')])
    assert status == 0 and '3 samples' in out, err
    record = json.loads(bags.read_custom_data(tmp_path / 'bag')[text.CUSTOM_DATA_KEY])
    assert record['decimal'] == 'comma'
    cmd = bags.read_muscle_commands(tmp_path / 'bag', 'muscle_command')
    np.testing.assert_array_equal(cmd.effort[:, 0], table.u_V)
    # a point under a decimal comma, and a comma that would separate both, are refused
    _write(tmp_path, 'pt.csv', '1.5;2\n2.5;3\n')
    with pytest.raises(TableError, match=r"line 1, column 0: '1.5' is not a number with a "
                                         r'decimal comma'):
        read_table(tmp_path / 'pt.csv', rate_hz=10, decimal='comma')
    with pytest.raises(TableError, match='a comma cannot be both the delimiter and the '
                                         'decimal separator'):
        read_table(path, rate_hz=10, delimiter='comma', decimal='comma')
    # whitespace-separated decimal commas: auto never picks the comma then
    _write(tmp_path, 'ws.txt', '0,5 1,5\n0,75 -2,5\n')
    np.testing.assert_array_equal(read_table(tmp_path / 'ws.txt', rate_hz=10,
                                             decimal='comma').y, [1.5, -2.5])


_FOREIGN = {
    'decimal comma': lambda v: repr(v).replace('.', ','),
    'thousands comma': lambda v: f'{v:,.3f}',
    'thousands apostrophe': lambda v: f'{v:,.3f}'.replace(',', "'"),
    'thousands space, decimal comma': lambda v: f'{v:,.2f}'.replace(',', ' ').replace('.', ','),
}


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(min_value=-1e7, max_value=1e7, allow_nan=False), min_size=4,
                max_size=4 * 6).map(lambda v: [v[i:i + 2] for i in range(0, len(v) - 1, 2)]),
       st.lists(st.sampled_from(sorted(_FOREIGN) + ['plain']), min_size=2, max_size=2),
       st.sampled_from(['semicolon', 'tab']), st.booleans())
def test_a_first_row_in_a_foreign_number_format_is_data_or_refused_never_a_header(
        rows, formats, delimiter, comment):
    sep = text.DELIMITERS[delimiter]
    first = sep.join(_FOREIGN[f](v) if f != 'plain' else repr(v)
                     for f, v in zip(formats, rows[0]))
    lines = (['# bench'] if comment else []) + [first] + [sep.join(map(repr, r))
                                                          for r in rows[1:]]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 't.txt'
        path.write_text('\n'.join(lines) + '\n')
        try:
            table = read_table(path, rate_hz=100.0)
        except TableError as err:
            # refused: on the first row (the others are plain), naming it, in one line
            assert f'line {1 + comment}' in _one_line(err), err
            return
    assert table.header is None and len(table) == len(rows)       # no row lost
    np.testing.assert_array_equal(table.u_V[1:], [r[0] for r in rows[1:]])


# every input: exit 0 with what the file holds, or one line with status 2
def _cell(cell):
    cell = cell.strip()
    if len(cell) >= 2 and cell[0] == cell[-1] and cell[0] in '"\'':
        cell = cell[1:-1].strip()
    return cell


def _check_bag_against_the_text(data, bag, opts):
    """Check that the bag's samples are the text's data rows, in order, with their values."""
    record = json.loads(bags.read_custom_data(bag)[text.CUSTOM_DATA_KEY])
    lines = data.decode('utf-8-sig').splitlines()
    rows = [(n, line) for n, line in enumerate(lines, start=1)
            if line.strip() and not line.lstrip().startswith('#')]
    sep = text.DELIMITERS[record['delimiter']]

    def split(line):
        return [_cell(c) for c in (line.split() if sep is None else line.split(sep))]

    if record['header'] is not None:
        assert split(rows[0][1]) == record['header']
        assert not any(re.search(r'\d', c) and re.fullmatch(r"[0-9.,'eE +-]*", c)
                       for c in record['header'])          # no number passes for a name
        rows = rows[1:]
    assert len(rows) == record['samples'] and record['lines'] == [rows[0][0], rows[-1][0]]
    js = bags.read_joint_states(bag, 'joint_states')
    cmd = bags.read_muscle_commands(bag, 'muscle_command')
    assert js.stamp_ns.size == cmd.stamp_ns.size == len(rows)
    cols = {r: c['index'] for r, c in record['columns'].items() if c}
    number = re.compile(r'[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?', re.ASCII)
    times = []
    for k, (_, line) in enumerate(rows):
        cells = split(line)
        for role in cols:
            assert number.fullmatch(cells[cols[role]]), (line, role)
        assert float(cells[cols['input']]) == cmd.effort[k, 0]
        assert float(cells[cols['output']]) == js.position[k, 0]
        times.append(float(cells[cols['time']]) if 'time' in cols else k / opts['rate'])
    span = np.array([round((t - times[0]) * 1e9) for t in times], dtype=np.int64)
    np.testing.assert_array_equal(js.stamp_ns - js.stamp_ns[0], span)


@st.composite
def _mutated_csv(draw):
    n = draw(st.integers(min_value=2, max_value=6))
    sep = draw(st.sampled_from([',', ';', '\t', '  ']))
    body = ''.join(f'{k * 0.01!r}{sep}{draw(_FINITE)!r}{sep}{draw(_FINITE)!r}\n'
                   for k in range(n))
    data = bytearray((f'time{sep}u{sep}y\n' if draw(st.booleans()) else '') + body, 'utf-8')
    interesting = st.sampled_from(list(b'0123456789.,;\t \n\r#"\'eE-+x') +
                                  [0x00, 0xff, 0xc3, 0x85, 0xe2])
    for _ in range(draw(st.integers(min_value=0, max_value=4))):
        at = draw(st.integers(min_value=0, max_value=len(data)))
        op = draw(st.sampled_from(['insert', 'delete', 'replace']))
        byte = draw(st.one_of(interesting, st.integers(min_value=0, max_value=255)))
        if op == 'insert':
            data[at:at] = bytes([byte])
        elif at < len(data):
            data[at:at + 1] = b'' if op == 'delete' else bytes([byte])
    return bytes(data)


@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.one_of(st.binary(max_size=200), _mutated_csv()),
       st.sampled_from([{'args': ['--time-column', '0', '--input-column', '1',
                                  '--output-column', '2']},
                        {'args': ['--time-column', 'time', '--input-column', 'u',
                                  '--output-column', 'y']},
                        {'args': ['--rate-hz', '250', '--input-column', '1',
                                  '--output-column', '2'], 'rate': 250.0}]))
def test_any_bytes_give_a_correct_bag_or_one_line_with_status_2(data, opts):
    with tempfile.TemporaryDirectory() as tmp:
        path, bag = Path(tmp) / 'in.csv', Path(tmp) / 'bag'
        path.write_bytes(data)
        status, out, err = _run([str(path), *opts['args'], '--out', str(bag)])
        if status == 0:
            assert err == '' and len(out.splitlines()) == 1
            _check_bag_against_the_text(data, bag, opts)
        else:
            _refused_in_one_line(status, out, err)
            assert not bag.exists()
