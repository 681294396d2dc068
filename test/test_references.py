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

"""Reference trajectory families (what the ``reference`` node plays)."""

import math

from hasel_ssm_ros.control.references import reference_signal
import numpy as np
import pytest


def test_random_and_calibration_start_at_rest_and_stay_within_the_amplitude():
    a = math.radians(30.0)
    for kind in ('random', 'calibration'):
        th = reference_signal(kind, 20.0, 1e-3, a, seed=2)
        assert th.size == 20001 and th[0] == 0.0
        assert np.max(np.abs(th)) <= a + 1e-12
        np.testing.assert_array_equal(th, reference_signal(kind, 20.0, 1e-3, a, seed=2))
    cal = reference_signal('calibration', 20.0, 1e-3, a, seed=2)
    assert cal.max() > 0.25 * a and cal.min() < -0.25 * a     # both sides, every time


def test_sine_and_steps():
    th = reference_signal('sine', 10.0, 1e-3, 0.3, frequency_hz=0.5)
    np.testing.assert_allclose(th[[0, 500, 1000]], [0.0, 0.3, 0.0], atol=1e-12)
    st = reference_signal('steps', 9.0, 1e-3, 0.3, seed=1, step_period_s=3.0)
    assert st[0] == 0.0 and len(set(np.round(st, 12))) <= 4
    assert np.all(st[:3000] == 0.0) and np.all(st[3000:6000] == st[3000])


def test_csv_is_interpolated_and_held(tmp_path):
    f = tmp_path / 'ref.csv'
    f.write_text('t_s,theta_rad\n0.0, 0.0\n1.0, 0.2\n2.0, -0.2\n')
    th = reference_signal('csv', 3.0, 1e-3, csv_path=str(f))
    np.testing.assert_allclose(th[[0, 500, 1000, 1500, 2000, 3000]],
                               [0.0, 0.1, 0.2, 0.0, -0.2, -0.2], atol=1e-12)


@pytest.mark.parametrize('text, why', [
    ('0.0, 0.0\n', 'at least two rows'),
    ('0.0, 0.0\n1.0, x\n', 'line 2'),
    ('0.0, 0.0\n0.0, 0.1\n', 'strictly increasing'),
    ('0.0, 0.0\n1.0, nan\n', 'non-finite'),
])
def test_bad_csv_is_refused_naming_the_problem(tmp_path, text, why):
    f = tmp_path / 'bad.csv'
    f.write_text(text)
    with pytest.raises(ValueError, match=why):
        reference_signal('csv', 1.0, 1e-3, csv_path=str(f))


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match='kind must be one of'):
        reference_signal('zigzag', 1.0)
    with pytest.raises(ValueError, match='duration_s'):
        reference_signal('sine', -1.0)
    with pytest.raises(ValueError, match='cannot read'):
        reference_signal('csv', 1.0, csv_path='/nonexistent.csv')


def test_hold_plays_zero_with_zero_rate():
    from hasel_ssm_ros.control.references import reference_velocity
    th = reference_signal('hold', 2.0, 1e-3, 0.3, seed=4)
    assert th.size == 2001 and np.all(th == 0.0)
    assert np.all(reference_velocity('hold', 2.0, 1e-3, 0.3) == 0.0)
