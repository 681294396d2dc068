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


def _mc(name=(), voltage_v=(), clutch_engaged=(), ramp_gain=(), sec=1, nanosec=0):
    return SimpleNamespace(name=list(name), voltage_v=list(voltage_v),
                           clutch_engaged=list(clutch_engaged), ramp_gain=list(ramp_gain),
                           header=SimpleNamespace(
                               stamp=SimpleNamespace(sec=sec, nanosec=nanosec)))


def _ff(joint_name='elbow', output_unit='rad', theta_d=0.1, theta_d_dot=0.0, v_ff_v=900.0,
        model_type='slow_manifold', sec=1, nanosec=0):
    return SimpleNamespace(joint_name=joint_name, output_unit=output_unit, theta_d=theta_d,
                           theta_d_dot=theta_d_dot, v_ff_v=v_ff_v, model_type=model_type,
                           header=SimpleNamespace(
                               stamp=SimpleNamespace(sec=sec, nanosec=nanosec)))


def _typed(**fields):
    """Return a stand-in of a typed message with these fields and a header."""
    return SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=1, nanosec=0)),
                           **fields)


def _ref(joint_name='elbow', output_unit='rad', position=-0.2, velocity=0.0):
    return _typed(joint_name=joint_name, output_unit=output_unit, position=position,
                  velocity=velocity)


def _fb(joint_name='elbow', output_unit='rad', theta_filtered=0.1, error=0.05, v_fb_v=-50.0):
    return _typed(joint_name=joint_name, output_unit=output_unit,
                  theta_filtered=theta_filtered, error=error, v_fb_v=v_fb_v)


def _exc(joint_name='elbow', u_v=4000.0):
    return _typed(joint_name=joint_name, u_v=u_v)


def test_each_topic_layout_is_decoded():
    assert itf.decode_joint_state(_msg(['elbow'], [0.3]), 'elbow') == 0.3
    assert itf.decode_reference(_ref(), 'elbow') == (-0.2, 0.0)
    assert itf.decode_excitation(_exc(), 'elbow') == 4000.0
    assert itf.decode_feedforward(_ff(), 'elbow') == (0.1, 900.0, 0.0, 'slow_manifold')
    assert itf.decode_feedback(_fb(), 'elbow') == (0.1, 0.05, -50.0)
    m = itf.decode_muscles(_mc(NAMES, (3000.0, 0.0), (True, False), (0.5, 0.0)), NAMES)
    assert m == itf.Muscles(3000.0, 0.0, 1, 0, 0.5, 0.0) and type(m.clutch_right) is int
    bare = itf.decode_muscles(_mc(NAMES, (0.0, 20.0), (False, True)), NAMES)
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
    ((NAMES[::-1], (10.0, 0.0), (True, False)), 'are not'),
    ((NAMES, (10.0, 0.0), (True,)), '1 clutch_engaged values'),
    ((NAMES, (10.0,), (True, False)), '1 voltage_v'),
    ((NAMES, (math.nan, 0.0), (True, False)), 'non-finite voltage_v'),
    ((NAMES, (10.0, 0.0), (True, False), (0.5,)), '1 ramp_gain values, need 0 or 2'),
])
def test_muscle_messages_of_another_shape_are_refused_when_strict(fields, why):
    with pytest.raises(itf.BadMessage, match=why):
        itf.decode_muscles(_mc(*fields), NAMES)


def test_the_supervisor_decodes_requests_leniently_and_judges_the_values_itself():
    m = itf.decode_muscles(_mc(NAMES, (math.nan, 1e9), (True, False)), NAMES, strict=False)
    assert math.isnan(m.V_right_V) and m.clutch_right == 1 and m.V_left_V == 1e9


def test_old_bags_muscle_layout_is_read_and_its_clutch_values_checked():
    assert itf.legacy_muscle_arrays((1.0, 0.0), (0.5, 0.0), (10.0, 0.0)) == (
        [True, False], [0.5, 0.0], [10.0, 0.0])
    with pytest.raises(itf.BadMessage, match='not 0 or 1'):
        itf.legacy_muscle_arrays((0.5, 0.0), (), (10.0, 0.0))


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
    joint = names[0] if names else 'elbow'
    unit = ('rad', 'm', 'mm', '')[len(velocity)]
    a, b, c = (position + [0.0, 0.0, 0.0])[:3]
    if k == 2:                                                   # JointReference
        msg = _ref(joint, unit, a, b)
    if k == 3:                                                   # Excitation
        msg = _exc(joint, a)
    if k == 4:                                                   # FeedforwardState
        msg = _ff(joint, unit, a, b, c, '' if effort else 'slow_manifold')
    if k == 5:                                                   # FeedbackState
        msg = _fb(joint, unit, a, b, c)
    if k >= 6:                                                   # the muscle topics
        msg = _mc(names, effort, [p == 1.0 for p in position], velocity)
    try:
        out = DECODERS[k](msg)
    except itf.BadMessage as exc:
        assert str(exc)                                          # with a reason
        return
    values = out if isinstance(out, tuple) else (out,)
    if k == 4:
        assert out.model_type in ('', 'slow_manifold')
        values = values[:3]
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
    fields = itf.encode_muscles(names, (2500.0, 0.0, 1, 0))
    assert fields == {'name': ['hasel'], 'voltage_v': [2500.0], 'clutch_engaged': [],
                      'ramp_gain': []}
    got = itf.decode_muscles(_mc(**fields), names)
    assert got == itf.Muscles(2500.0, 0.0, 1, 0, None, None)
    # the antagonistic encoder is the inverse of its decoder as well
    two = itf.muscle_names('elbow')
    fields = itf.encode_muscles(two, (0.0, 900.0, 0, 1), (0.0, 0.5))
    assert fields['clutch_engaged'] == [False, True]
    assert itf.decode_muscles(_mc(**fields), two) == itf.Muscles(0.0, 900.0, 0, 1, 0.0, 0.5)


@pytest.mark.parametrize('fields, why', [
    ({'name': ['hasel_right', 'hasel_left'], 'voltage_v': [1.0, 0.0],
      'clutch_engaged': [True, False]}, 'are not'),
    ({'name': ['hasel'], 'voltage_v': [1.0, 0.0]},
     '2 voltage_v and 0 clutch_engaged values, need 1 and 0'),
    ({'name': ['hasel'], 'voltage_v': [1.0], 'clutch_engaged': [True]},
     'need 1 and 0 (one muscle'),
    ({'name': ['hasel'], 'voltage_v': [math.nan]}, 'non-finite voltage_v'),
])
def test_one_muscle_messages_of_another_shape_are_refused(fields, why):
    with pytest.raises(itf.BadMessage, match=re.escape(why)):
        itf.decode_muscles(_mc(**fields), ('hasel',))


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


def test_a_plant_fault_is_encoded_decoded_and_an_empty_name_refused():
    fields = itf.encode_plant_fault(['ESTOP', 'OVER_VOLTAGE'], 0x5)
    assert fields == {'faults': ['ESTOP', 'OVER_VOLTAGE'], 'device_status': 5}
    assert itf.decode_plant_fault(SimpleNamespace(**fields)) == 'ESTOP,OVER_VOLTAGE'
    assert itf.decode_plant_fault(SimpleNamespace(faults=[], device_status=0)) == ''
    with pytest.raises(itf.BadMessage, match=re.escape('faults[1] is empty')):
        itf.decode_plant_fault(SimpleNamespace(faults=['ESTOP', ''], device_status=1))


def test_a_feedforward_state_is_encoded_and_decoded_in_either_unit():
    lag = 'rate_aware_first_order_lag'
    fields = itf.encode_feedforward('elbow', 'rad', 0.2, -0.5, 1200.0, lag)
    assert fields == {'joint_name': 'elbow', 'output_unit': 'rad', 'theta_d': 0.2,
                      'theta_d_dot': -0.5, 'v_ff_v': 1200.0,
                      'model_type': lag}
    got = itf.decode_feedforward(_ff(**fields), 'elbow', 'rad')
    assert got == itf.Feedforward(0.2, 1200.0, -0.5, lag)
    # one muscle: a stroke in m, and no model (V_ff = 0) is a valid message that says so
    one = itf.encode_feedforward('hasel', 'm', 0.004, 0.0, 0.0, '')
    got = itf.decode_feedforward(_ff(**one), 'hasel', 'm')
    assert got == itf.Feedforward(0.004, 0.0, 0.0, '') and got.model_type == ''
    assert itf.decode_feedforward(_ff(**one), 'hasel') == got      # either unit accepted
    assert itf.topic_type('/elbow/feedforward') == itf.FEEDFORWARD_STATE_TYPE


@pytest.mark.parametrize('fields, unit, why', [
    ({'joint_name': 'knee'}, 'rad', "joint_name 'knee' is not 'elbow'"),
    ({'output_unit': 'm'}, 'rad', "output_unit 'm' is not 'rad'"),
    ({'output_unit': 'mm'}, None, "output_unit 'mm' is not ['rad', 'm']"),
    ({'theta_d': math.nan}, 'rad', 'non-finite theta_d'),
    ({'theta_d_dot': math.inf}, 'rad', 'non-finite theta_d_dot'),
    ({'v_ff_v': -math.inf}, 'rad', 'non-finite v_ff_v'),
])
def test_a_feedforward_state_that_does_not_fit_is_refused_naming_the_field(fields, unit, why):
    with pytest.raises(itf.BadMessage, match=re.escape(why)):
        itf.decode_feedforward(_ff(**fields), 'elbow', unit)


@pytest.mark.parametrize('unit', ['rad', 'm'])
def test_a_joint_reference_is_encoded_and_decoded_and_a_set_point_has_rate_0(unit):
    fields = itf.encode_reference('elbow', unit, 0.2, -0.5)
    assert fields == {'joint_name': 'elbow', 'output_unit': unit, 'position': 0.2,
                      'velocity': -0.5}
    assert itf.decode_reference(_ref(**fields), 'elbow', unit) == itf.Reference(0.2, -0.5)
    set_point = itf.encode_reference('elbow', unit, 0.004)          # no rate given: 0
    assert set_point['velocity'] == 0.0
    assert itf.decode_reference(_ref(**set_point), 'elbow') == itf.Reference(0.004, 0.0)
    assert itf.topic_type('/elbow/reference') == itf.JOINT_REFERENCE_TYPE


@pytest.mark.parametrize('fields, unit, why', [
    ({'joint_name': 'knee'}, 'rad', "joint_name 'knee' is not 'elbow'"),
    ({'output_unit': 'm'}, 'rad', "output_unit 'm' is not 'rad'"),
    ({'output_unit': ''}, None, "output_unit '' is not ['rad', 'm']"),
    ({'position': math.nan}, 'rad', 'non-finite position'),
    ({'velocity': -math.inf}, 'rad', 'non-finite velocity'),
])
def test_a_joint_reference_that_does_not_fit_is_refused_naming_the_field(fields, unit, why):
    with pytest.raises(itf.BadMessage, match=re.escape(why)):
        itf.decode_reference(_ref(**fields), 'elbow', unit)


def test_a_feedback_state_is_encoded_and_decoded_in_either_unit():
    fields = itf.encode_feedback('elbow', 'rad', 0.1, 0.02, 350.0)
    assert fields == {'joint_name': 'elbow', 'output_unit': 'rad', 'theta_filtered': 0.1,
                      'error': 0.02, 'v_fb_v': 350.0}
    assert itf.decode_feedback(_fb(**fields), 'elbow', 'rad') == itf.Feedback(0.1, 0.02, 350.0)
    one = itf.encode_feedback('hasel', 'm', 0.003, 0.001, 90.0)       # a stroke in m
    assert itf.decode_feedback(_fb(**one), 'hasel', 'm') == itf.Feedback(0.003, 0.001, 90.0)
    assert itf.topic_type('feedback') == itf.FEEDBACK_STATE_TYPE


@pytest.mark.parametrize('fields, unit, why', [
    ({'joint_name': 'knee'}, 'rad', "joint_name 'knee' is not 'elbow'"),
    ({'output_unit': 'rad'}, 'm', "output_unit 'rad' is not 'm'"),
    ({'theta_filtered': math.nan}, 'rad', 'non-finite theta_filtered'),
    ({'error': math.inf}, 'rad', 'non-finite error'),
    ({'v_fb_v': math.nan}, 'rad', 'non-finite v_fb_v'),
])
def test_a_feedback_state_that_does_not_fit_is_refused_naming_the_field(fields, unit, why):
    with pytest.raises(itf.BadMessage, match=re.escape(why)):
        itf.decode_feedback(_fb(**fields), 'elbow', unit)


def test_an_excitation_is_encoded_decoded_and_refused_naming_the_field():
    fields = itf.encode_excitation('elbow', -4000.0)
    assert fields == {'joint_name': 'elbow', 'u_v': -4000.0}
    assert itf.decode_excitation(_exc(**fields), 'elbow') == -4000.0
    assert itf.topic_type('/arm/excitation') == itf.EXCITATION_TYPE
    with pytest.raises(itf.BadMessage, match=re.escape("joint_name 'knee' is not 'elbow'")):
        itf.decode_excitation(_exc('knee'), 'elbow')
    with pytest.raises(itf.BadMessage, match='non-finite u_v'):
        itf.decode_excitation(_exc(u_v=math.inf), 'elbow')


def test_only_joint_states_stays_a_joint_state():
    typed = {t: itf.topic_type(t) for t in (itf.TOPIC_REFERENCE, itf.TOPIC_FEEDFORWARD,
                                            itf.TOPIC_FEEDBACK, itf.TOPIC_EXCITATION,
                                            itf.TOPIC_MUSCLE_REQUEST, itf.TOPIC_MUSCLE_COMMAND)}
    assert all(t.startswith(itf.INTERFACES_PACKAGE + '/msg/') for t in typed.values())
    assert itf.topic_type(itf.TOPIC_JOINT_STATES) == itf.JOINT_STATE_TYPE


@pytest.mark.parametrize('topic, arrays, fields', [
    ('reference', ([0.2], [0.5], []), {'position': 0.2, 'velocity': 0.5}),
    ('/elbow/reference', ([0.2], [], []), {'position': 0.2, 'velocity': 0.0}),
    ('feedforward', ([0.3], [], [1200.0]), {'theta_d': 0.3, 'theta_d_dot': 0.0,
                                            'v_ff_v': 1200.0}),
    ('feedback', ([0.1], [], [-40.0]), {'theta_filtered': 0.1, 'v_fb_v': -40.0}),
    ('excitation', ([], [], [3000.0]), {'u_v': 3000.0}),
])
def test_old_bags_single_joint_layouts_read_as_the_typed_fields(topic, arrays, fields):
    got = itf.legacy_fields(topic, *arrays)
    base = topic.rsplit('/', 1)[-1]
    assert tuple(got) == itf.NUMERIC_FIELDS[base]
    assert {k: v for k, v in got.items() if k in fields} == fields
    if base == 'feedback':
        assert math.isnan(got['error'])                  # the old layout sent no error


@pytest.mark.parametrize('topic, arrays, why', [
    ('reference', ([], [], []), '0 position values in an old-layout reference message'),
    ('reference', ([0.1], [0.1, 0.2], []), '2 velocity values'),
    ('feedback', ([0.1], [], []), '0 effort values'),
    ('excitation', ([], [], [1.0, 2.0]), '2 effort values'),
    ('joint_states', ([0.1], [], []), 'has no old JointState layout'),
])
def test_old_layout_messages_that_do_not_fit_are_refused(topic, arrays, why):
    with pytest.raises(itf.BadMessage, match=re.escape(why)):
        itf.legacy_fields(topic, *arrays)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(itf.LEGACY_TOPICS + ('joint_states', 'muscle_command')), ARRAYS, ARRAYS,
       ARRAYS)
def test_any_old_layout_message_reads_as_its_typed_fields_or_is_refused(
        topic, position, velocity, effort):
    try:
        got = itf.legacy_fields(topic, position, velocity, effort)
    except itf.BadMessage as exc:
        assert str(exc) and '\n' not in str(exc)
        return
    assert tuple(got) == itf.NUMERIC_FIELDS[topic]
    need_one = {'reference': (position,), 'feedforward': (position, effort),
                'feedback': (position, effort), 'excitation': (effort,)}[topic]
    assert all(len(a) == 1 for a in need_one)
    if topic == 'reference':                      # the rate: one value, or none (0)
        assert len(velocity) <= 1
        rate = velocity[0] if velocity else 0.0
        assert got['velocity'] == rate or (math.isnan(rate) and math.isnan(got['velocity']))
