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

"""The one decoder per topic: layouts taken, anything else refused with the reason."""

import math
import re
from types import SimpleNamespace

from hasel_ssm_ros import interfaces as itf
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

NAMES = itf.side_names('elbow')


def _msg(name=(), position=(), velocity=(), effort=(), sec=1, nanosec=0):
    return SimpleNamespace(name=list(name), position=list(position), velocity=list(velocity),
                           effort=list(effort),
                           header=SimpleNamespace(
                               stamp=SimpleNamespace(sec=sec, nanosec=nanosec)))


def test_each_topic_layout_is_decoded():
    assert itf.decode_joint_state(_msg(['elbow'], [0.3]), 'elbow') == 0.3
    assert itf.decode_reference(_msg(['elbow'], [-0.2]), 'elbow') == -0.2
    assert itf.decode_excitation(_msg(['elbow'], effort=[4000.0]), 'elbow') == 4000.0
    assert itf.decode_feedforward(_msg(['elbow'], [0.1], effort=[900.0]), 'elbow') == \
        (0.1, 900.0)
    assert itf.decode_feedback(_msg(['elbow'], [0.1], effort=[-50.0]), 'elbow') == \
        (0.1, -50.0)
    m = itf.decode_muscles(_msg(NAMES, (1.0, 0.0), (0.5, 0.0), (3000.0, 0.0)), NAMES)
    assert m == itf.Muscles(3000.0, 0.0, 1, 0, 0.5, 0.0) and type(m.clutch_right) is int
    bare = itf.decode_muscles(_msg(NAMES, (0.0, 1.0), (), (0.0, 20.0)), NAMES)
    assert (bare.gain_right, bare.gain_left) == (None, None)     # no gains carried
    assert itf.stamp_of(_msg(sec=2, nanosec=5)) == 2_000_000_005


@pytest.mark.parametrize('msg, why', [
    (_msg(['knee'], [0.1]), r"names \['knee'\] \(1 names\) are not"),
    (_msg(['elbow', 'knee'], [0.1, 0.2]), 'are not'),
    (_msg(['elbow'], []), '0 position values'),
    (_msg(['elbow'], [math.nan]), 'non-finite joint angle'),
    (_msg(['elbow'], [math.inf]), 'non-finite joint angle'),
])
def test_joint_states_of_another_shape_are_refused_with_the_reason(msg, why):
    with pytest.raises(itf.BadMessage, match=why):
        itf.decode_joint_state(msg, 'elbow')


def test_the_supervisor_gets_a_non_finite_angle_to_trip_on():
    assert math.isnan(itf.decode_joint_state(_msg(['elbow'], [math.nan]), 'elbow',
                                             allow_non_finite=True))
    with pytest.raises(itf.BadMessage):                          # but not another joint
        itf.decode_joint_state(_msg(['knee'], [0.1]), 'elbow', allow_non_finite=True)


@pytest.mark.parametrize('fields, why', [
    ((NAMES[::-1], (1.0, 0.0), (), (10.0, 0.0)), 'are not'),
    ((NAMES, (1.0,), (), (10.0, 0.0)), '1 positions'),
    ((NAMES, (1.0, 0.0), (), (math.nan, 0.0)), 'non-finite voltage'),
    ((NAMES, (0.5, 0.0), (), (10.0, 0.0)), 'not 0 or 1'),
    ((NAMES, (1.0, math.nan), (), (10.0, 0.0)), 'not 0 or 1'),
])
def test_muscle_messages_of_another_shape_are_refused_when_strict(fields, why):
    with pytest.raises(itf.BadMessage, match=why):
        itf.decode_muscles(_msg(*fields), NAMES)


def test_the_supervisor_decodes_requests_leniently_and_judges_the_values_itself():
    m = itf.decode_muscles(_msg(NAMES, (0.5, math.nan), (), (math.nan, 1e9)), NAMES,
                           strict=False)
    assert math.isnan(m.V_right_V) and m.clutch_right == 0.5 and m.V_left_V == 1e9


FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)
ARRAYS = st.lists(FLOATS, max_size=3)
NAME_LISTS = st.lists(st.sampled_from(['elbow', 'knee', 'elbow_right', 'elbow_left', '']),
                      max_size=3)
DECODERS = [lambda m: itf.decode_joint_state(m, 'elbow'),
            lambda m: itf.decode_joint_state(m, 'elbow', allow_non_finite=True),
            lambda m: itf.decode_reference(m, 'elbow'),
            lambda m: itf.decode_excitation(m, 'elbow'),
            lambda m: itf.decode_feedforward(m, 'elbow'),
            lambda m: itf.decode_feedback(m, 'elbow'),
            lambda m: itf.decode_muscles(m, NAMES),
            lambda m: itf.decode_muscles(m, ('elbow',)),              # one muscle
            lambda m: itf.decode_muscles(m, NAMES, strict=False),
            lambda m: itf.decode_muscles(m, ('elbow',), strict=False)]


@settings(max_examples=200, deadline=None)
@given(NAME_LISTS, ARRAYS, ARRAYS, ARRAYS, st.sampled_from(range(len(DECODERS))))
def test_any_message_is_decoded_or_refused_never_an_other_exception(
        names, position, velocity, effort, k):
    msg = _msg(names, position, velocity, effort)
    try:
        out = DECODERS[k](msg)
    except itf.BadMessage as exc:
        assert str(exc)                                          # with a reason
        return
    values = out if isinstance(out, tuple) else (out,)
    if k in (0, 2, 3, 4, 5, 6, 7):                               # the strict decoders
        assert all(v is None or math.isfinite(v) for v in values)
    if k in (7, 9):                     # one muscle: the right side, engaged, nothing else
        assert values[1:] == (0.0, 1, 0, None, None) and len(effort) == 1


def test_a_reason_shows_at_most_three_names_each_cut_short():
    with pytest.raises(itf.BadMessage) as err:
        itf.decode_joint_state(_msg(['x' * 10000] * 5000, [0.1] * 5000), 'elbow')
    assert len(str(err.value)) < 300 and '(5000 names)' in str(err.value)


def test_a_single_muscle_message_is_the_right_side_with_its_clutch_engaged():
    names = itf.muscle_names('hasel', itf.SINGLE)
    assert names == ('hasel',)
    position, velocity, effort = itf.muscle_arrays(names, (2500.0, 0.0, 1, 0))
    assert (position, velocity, effort) == ((), (), (2500.0,))
    got = itf.decode_muscles(_msg(list(names), position, velocity, effort), names)
    assert got == itf.Muscles(2500.0, 0.0, 1, 0, None, None)
    # the antagonistic encoder is the inverse of its decoder as well
    two = itf.muscle_names('elbow')
    arrays = itf.muscle_arrays(two, (0.0, 900.0, 0, 1), (0.0, 0.5))
    assert itf.decode_muscles(_msg(list(two), *arrays), two) == itf.Muscles(
        0.0, 900.0, 0, 1, 0.0, 0.5)


@pytest.mark.parametrize('fields, why', [
    ({'name': ['hasel_right', 'hasel_left'], 'effort': [1.0, 0.0], 'position': [1.0, 0.0]},
     'are not'),
    ({'name': ['hasel'], 'effort': [1.0, 0.0]}, '2 efforts and 0 positions, need 1 and 0'),
    ({'name': ['hasel'], 'effort': [1.0], 'position': [1.0]}, 'need 1 and 0 (one muscle'),
    ({'name': ['hasel'], 'effort': [math.nan]}, 'non-finite voltage'),
])
def test_one_muscle_messages_of_another_shape_are_refused(fields, why):
    with pytest.raises(itf.BadMessage, match=re.escape(why)):
        itf.decode_muscles(_msg(**fields), ('hasel',))


@pytest.mark.parametrize('muscles, unit, why', [
    ('tri', 'rad', "muscles must be one of ['antagonistic', 'single']"),
    ('single', 'mm', "output_unit must be one of ['rad', 'm']"),
    ('antagonistic', 'm', "the antagonistic joint's observable is its angle"),
])
def test_a_layout_that_cannot_be_is_refused_naming_the_parameter(muscles, unit, why):
    with pytest.raises(ValueError, match=re.escape(why)):
        itf.check_layout(muscles, unit)
    itf.check_layout('single', 'm')
    itf.check_layout('single', 'rad')
