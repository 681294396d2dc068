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

from hasel_ssm_ros.model.excitation import excitation_for_rate, random_excitation
from hasel_ssm_ros.model.metrics import rate_ratio
import numpy as np
import pytest


def test_signal_is_bounded_reproducible_and_starts_where_asked():
    t, u = random_excitation(20.0, 0.001, -8000.0, 8000.0, 0.5, seed=3, u_start=0.0)
    assert t.size == 20001 and u[0] == 0.0
    assert u.min() >= -8000.0 and u.max() <= 8000.0
    assert u.max() - u.min() > 8000.0  # it actually explores the range
    _, again = random_excitation(20.0, 0.001, -8000.0, 8000.0, 0.5, seed=3, u_start=0.0)
    _, other = random_excitation(20.0, 0.001, -8000.0, 8000.0, 0.5, seed=4, u_start=0.0)
    assert np.array_equal(u, again)
    assert not np.array_equal(u, other)


def test_requested_rate_is_met_on_the_input_and_on_a_response():
    # by default with the time mean removed, the definition of slowness_rho
    t, u, spacing = excitation_for_rate(60.0, 0.005, 0.0, 1.0, 0.6, seed=1)
    assert rate_ratio(t, u, remove_mean=True) == pytest.approx(0.6, rel=0.05)
    t, u, _ = excitation_for_rate(60.0, 0.005, 0.0, 1.0, 0.6, seed=1,
                                  response=lambda tt, uu: uu ** 2)
    assert rate_ratio(t, u ** 2, remove_mean=True) == pytest.approx(0.6, rel=0.05)
    t, u, kept = excitation_for_rate(60.0, 0.005, 0.0, 1.0, 0.6, seed=1, remove_mean=False)
    assert rate_ratio(t, u) == pytest.approx(0.6, rel=0.05)
    assert kept < spacing  # the mean-kept reading needs a faster signal for the same rate


def test_slower_rate_means_wider_knot_spacing():
    _, _, fast = excitation_for_rate(60.0, 0.005, 0.0, 1.0, 1.0, seed=2)
    _, _, slow = excitation_for_rate(60.0, 0.005, 0.0, 1.0, 0.2, seed=2)
    assert slow > 3 * fast


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match='u_max > u_min'):
        random_excitation(1.0, 0.01, 1.0, 0.0, 0.1, seed=0)
    with pytest.raises(ValueError, match='outside'):
        random_excitation(1.0, 0.01, 0.0, 1.0, 0.1, seed=0, u_start=2.0)
    with pytest.raises(ValueError, match='could not reach'):
        # a response that cannot vary faster than a fixed, slow sinusoid
        excitation_for_rate(20.0, 0.01, 0.0, 1.0, 50.0, seed=0,
                            response=lambda tt, uu: 1.0 + np.sin(0.1 * tt))


@pytest.mark.parametrize('u_min', [0.0, -8000.0])
def test_the_recording_protocol_holds_cycles_and_forces_within_the_range(u_min):
    from hasel_ssm_ros.model.excitation import (CYCLE_HIGH_FRACTIONS, HOLD_FRACTIONS,
                                                recording_protocol)
    dt = 0.01
    t, u = recording_protocol(180.0, dt, u_min, 8000.0, 1.0, seed=3)
    assert t.size == u.size == 18001 and u[0] == 0.0
    assert np.all(u >= u_min) and np.all(u <= 8000.0)
    sides = (8000.0,) if u_min == 0.0 else (8000.0, -8000.0)
    # every hold level, on each side, held for at least 1.5 s (at 180 s: 2.7 s or 5.4 s)
    for end in sides:
        for frac in HOLD_FRACTIONS:
            held = np.flatnonzero(np.isclose(u, frac * end))
            assert held.size * dt >= 1.5, (end, frac, held.size)
        # and the cycles reach each upper end
        for frac in CYCLE_HIGH_FRACTIONS:
            assert np.min(np.abs(u - frac * end)) < 1.0
    # the two holds below the zipping threshold (0.5 and 1 kV of 8 kV) are there
    assert HOLD_FRACTIONS[:2] == (0.0625, 0.125)
    # the last 25 % (the trainer's held-out end) is the random forcing: no long holds
    tail = u[int(0.75 * u.size):]
    assert np.max(np.abs(np.diff(tail))) > 0.0 and np.unique(np.round(tail)).size > 1000


def test_the_recording_protocol_refuses_a_bad_range_or_length():
    from hasel_ssm_ros.model.excitation import recording_protocol
    with pytest.raises(ValueError, match='u_min <= 0 < u_max'):
        recording_protocol(60.0, 0.01, 1000.0, 8000.0, 1.0, 0)
    with pytest.raises(ValueError, match='duration_s >= 2'):
        recording_protocol(1.5, 0.01, 0.0, 8000.0, 1.0, 0)
    with pytest.raises(ValueError, match='finite numbers'):
        recording_protocol(float('inf'), 0.01, 0.0, 8000.0, 1.0, 0)
    # the shortest accepted protocol is made at every control rate (0.2 ms to 10 ms)
    for dt in (2e-4, 1e-3, 1e-2):
        _, u = recording_protocol(2.0, dt, -8000.0, 8000.0, 1.0, 0)
        assert u.size == round(2.0 / dt) + 1
