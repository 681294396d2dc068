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
Fuzz of the ``model`` parameter (issue 9): arbitrary JSON and near-valid model dicts.

Against the codec (:meth:`SlowManifold.from_json`, many examples) and against the
``feedforward`` node's parameter validation in-process (``node.set_parameters``, fewer
examples, no DDS traffic needed): every value is refused (``ModelError`` / an unsuccessful
result with a reason) or accepted, never an exception; after a refusal the old model still
answers, after an acceptance the new one does.
"""

import json
import math

from hasel_ssm_ros.model import slow_manifold as sm_mod
from hasel_ssm_ros.model.slow_manifold import ModelError, SlowManifold
from hasel_ssm_ros.nodes.feedforward import Feedforward
from hypothesis import event, given, HealthCheck, settings
from hypothesis import strategies as st
import rclpy
from rclpy.parameter import Parameter

VALID = {'model_type': sm_mod.MODEL_TYPE, 'coefficients': [0.0, 1.2e-4, 0.0, 1e-13],
         'u_min': -8000.0, 'u_max': 8000.0, 'input_unit': 'V', 'output_unit': 'rad',
         'n_grid': 257}
"""A valid joint model (theta = g(V), monotone on [-8, 8] kV)."""

_numbers = st.one_of(
    st.integers(), st.integers(min_value=-10 ** 400, max_value=10 ** 400),
    st.floats(), st.floats(allow_nan=False, allow_infinity=False, width=16),
    st.sampled_from([0, 1, -1, 15, 16, 17, sm_mod.MAX_N_GRID, sm_mod.MAX_N_GRID + 1, 10 ** 13,
                     2 ** 63, -2 ** 63, 1e308, -1e308, 5e-324, 8000.0, -8000.0, 1e-300,
                     float('nan'), float('inf'), -float('inf')]))
_scalars = st.one_of(st.none(), st.booleans(), _numbers, st.text(max_size=40))
json_values = st.recursive(
    _scalars, lambda inner: st.one_of(st.lists(inner, max_size=6),
                                      st.dictionaries(st.text(max_size=12), inner, max_size=6)),
    max_leaves=25)
"""Any JSON value (NaN and infinities included: Python's json writes and reads them)."""


@st.composite
def near_valid(draw):
    """Draw a valid model dict with a few mutations of keys, types, sizes and numbers."""
    d = json.loads(json.dumps(VALID))
    keys = list(sm_mod._KEYS) + ['extra', '', 'coefficient']
    for _ in range(draw(st.integers(1, 4))):
        key = draw(st.sampled_from(keys))
        how = draw(st.sampled_from(['drop', 'value', 'number', 'coefficients', 'size', 'unit']))
        if how == 'drop':
            d.pop(key, None)
        elif how == 'value':
            d[key] = draw(json_values)
        elif how == 'number':
            d[key] = draw(_numbers)
        elif how == 'coefficients':
            coef = list(d.get('coefficients', [0.0, 1e-4])) if isinstance(
                d.get('coefficients'), list) else [0.0, 1e-4]
            if coef:
                coef[draw(st.integers(0, len(coef) - 1))] = draw(_scalars)
            d['coefficients'] = coef
        elif how == 'size':
            n = draw(st.sampled_from([0, 1, 2, 3, 31, 32, 33, 40]))
            d['coefficients'] = [0.0, 1e-4] + [draw(st.sampled_from([0.0, 1e-40, -1e-40]))] \
                * max(0, n - 2) if n >= 2 else [0.0] * n
        else:
            d[draw(st.sampled_from(['input_unit', 'output_unit']))] = draw(
                st.sampled_from(['V', 'rad', 'm', '', 'x' * 33, 'kV']))
    return d


@st.composite
def model_texts(draw):
    """Draw a model parameter value: JSON of anything, of near-valid dicts, or damaged text."""
    kind = draw(st.sampled_from(['any', 'near', 'near', 'text', 'damaged', 'nested']))
    if kind == 'any':
        return json.dumps(draw(json_values))
    if kind == 'near':
        return json.dumps(draw(near_valid()), indent=draw(st.sampled_from([None, 2])))
    if kind == 'text':
        return draw(st.text(max_size=200))
    text = json.dumps(draw(near_valid()))
    if kind == 'damaged':
        i = draw(st.integers(0, len(text)))
        junk = draw(st.sampled_from(['', '[', '{', ']', '}', ',', '"', '1' * 500, 'NaN',
                                     ' ' * 20000]))
        return text[:i] + junk + text[i + 1:]
    depth = draw(st.sampled_from([3, 50, 5000, 100000]))
    return text.replace('[', '[' * depth, 1).replace(']', ']' * depth, 1)


def _check_model(model: SlowManifold):
    """Check that an accepted model answers: a finite inverse in its range, any target."""
    for target in (-1e9, -0.5, 0.0, 0.5, 1e9, float('nan'), float('inf')):
        u = model.inverse(target)
        assert math.isfinite(u) and model.u_min <= u <= model.u_max


@settings(max_examples=600, deadline=None)
@given(text=model_texts())
def test_codec_refuses_or_accepts_any_text_and_never_raises_anything_else(text):
    try:
        model = SlowManifold.from_json(text)
    except ModelError as exc:
        msg = str(exc)
        assert msg and '\n' not in msg and len(msg) < 400, msg
        event('refused')
        return
    event('accepted')
    _check_model(model)
    assert SlowManifold.from_json(model.to_json()).to_dict() == model.to_dict()


@settings(max_examples=300, deadline=None)
@given(value=st.one_of(json_values, near_valid()))
def test_from_dict_refuses_or_accepts_any_json_value_and_never_raises_anything_else(value):
    try:
        model = SlowManifold.from_dict(value)
    except ModelError:
        return
    _check_model(model)


def test_feedforward_parameter_validation_fuzz_in_process():
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=72)
    node = Feedforward(context=context, parameter_overrides=[
        Parameter('model', value=json.dumps(VALID))])
    seen = {True: 0, False: 0}
    try:
        # derandomize: the draw is the same alone and in the suite (seeded from the global
        # random state, it came out at 2 valid models of 120 in the suite, every run, once
        # test files were added before this one)
        @settings(max_examples=120, deadline=None, derandomize=True,
                  suppress_health_check=[HealthCheck.too_slow])
        @given(text=model_texts())
        def one(text):
            before = node.stage.model
            answer = node.stage.compute(0.3)
            res = node.set_parameters([Parameter('model', value=text)])[0]
            seen[res.successful] += 1
            if not res.successful:
                assert res.reason.startswith('refused model: ') and '\n' not in res.reason
                assert len(res.reason) <= 300
                assert node.stage.model is before and node.stage.compute(0.3) == answer
                return
            assert node.get_parameter('model').value == text
            assert node.wait_for_model(10.0)
            if not text.strip():
                assert node.stage.model is None and node.stage.compute(0.3) == 0.0
            else:
                assert node.stage.model.to_dict() == SlowManifold.from_json(text).to_dict()
                assert math.isfinite(node.stage.compute(0.3))
            # back to a known model for the next example
            assert node.set_parameters([Parameter('model', value=json.dumps(VALID))])[0] \
                .successful
            assert node.wait_for_model(10.0) and node.stage.model is not None

        one()
        assert node.n_model_failures == 0
        assert seen[True] >= 3 and seen[False] >= 30, seen       # both paths were exercised
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
