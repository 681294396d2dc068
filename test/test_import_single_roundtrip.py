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
An imported single-muscle bag round-trips through the trainer's loader (``muscles='single'``).

Needs ``training.load_forced_trajectory(..., muscles=...)`` (added on main beside this
branch); kept apart from test_import_data.py until the two are merged.
"""

from hasel_ssm_ros import training
from hasel_ssm_ros.io.import_data import main
from hasel_ssm_ros.io.text import read_table
import numpy as np

VOLTS = [0.0, 1000.0, 2500.0, 4000.0, 6000.0, 8000.0, 3000.0, 0.0]
STROKE_MM = [0.0, 0.125, 0.5, 1.25, 2.0, 2.5, 0.75, 0.0]


def test_an_imported_single_muscle_bag_gives_back_the_files_voltage_and_stroke(tmp_path):
    path = tmp_path / 'data.txt'
    path.write_text(''.join(f'{v!r} {s!r}\n' for v, s in zip(VOLTS, STROKE_MM)))
    assert main([str(path), '--rate-hz', '100', '--output-unit', 'mm', '--out',
                 str(tmp_path / 'bag')]) == 0
    table = read_table(path, rate_hz=100, output_unit='mm')
    t_s, u_V, s_m = training.load_forced_trajectory(tmp_path / 'bag', joint_name='hasel',
                                                    muscles='single')
    np.testing.assert_array_equal(u_V, VOLTS)
    np.testing.assert_array_equal(u_V, table.u_V)
    np.testing.assert_array_equal(s_m, table.y)
    np.testing.assert_array_equal(s_m, np.array(STROKE_MM) * 1e-3)
    np.testing.assert_allclose(t_s, np.arange(len(VOLTS)) * 0.01, rtol=0, atol=1e-12)
