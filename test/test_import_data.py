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

import json
import math
import os
from pathlib import Path
import subprocess
import sys
import tempfile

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
