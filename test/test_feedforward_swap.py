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
A model swapped while the feedforward samples: every FeedforwardState is one model's.

``model_type``, ``theta_d_dot`` and ``V_ff`` of one sample must come from the same model even
when another thread (the model loader) swaps the model between any two bytecodes: the stage
keeps ONE reference to an immutable :class:`~hasel_ssm_ros.control.stages.ModelInForce`.
The thread switch interval is cut to 1 us so that the swapper interleaves with the samples
as often as the interpreter allows.
"""

import sys
import threading

from builtin_interfaces.msg import Time
from hasel_ssm_ros.control.stages import FeedforwardStage
from hasel_ssm_ros.model.rate_aware import MODEL_TYPE as RA_TYPE, RateAwareModel
from hasel_ssm_ros.model.rate_aware import SM_MODEL_TYPE as SM_TYPE
from hasel_ssm_ros.model.slow_manifold import SlowManifold
from hasel_ssm_ros.nodes.feedforward import Feedforward
from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
import rclpy

THETA_D, THETA_D_DOT = 0.1, 0.25


def _static(gain):
    model = SlowManifold(np.array([0.0, gain]), -8000.0, 8000.0, 'V', 'rad')
    model.build_inverse()
    return model


def _rate_aware():
    model = RateAwareModel(_static(2e-4), [0.2])
    model.build_inverse()
    return model


STATIC, STATIC_2, RATE_AWARE = _static(1e-4), _static(2.5e-4), _rate_aware()
EXPECTED = {SM_TYPE: (STATIC.inverse(THETA_D), 0.0),
            RA_TYPE: (RATE_AWARE.inverse(THETA_D, THETA_D_DOT), THETA_D_DOT),
            '': (0.0, 0.0)}
"""model_type -> (V_ff, theta_d_dot) of one consistent sample (STATIC_2 checked by identity)."""


def test_the_three_models_give_three_different_answers():
    answers = {STATIC.inverse(THETA_D), STATIC_2.inverse(THETA_D),
               RATE_AWARE.inverse(THETA_D, THETA_D_DOT), 0.0}
    assert len(answers) == 4          # so a sample mixing two models cannot look consistent


class _Swapper:
    """Swap the stage's model in a thread: the given sequence, round and round."""

    def __init__(self, stage, sequence):
        self.stage, self.sequence = stage, sequence
        self.stop = threading.Event()
        self.swaps = 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self.stop.is_set():
            for model in self.sequence:
                if model is None:
                    self.stage.clear_model()
                else:
                    self.stage.set_model(model)
                self.swaps += 1

    def __enter__(self):
        self._interval = sys.getswitchinterval()
        sys.setswitchinterval(1e-6)
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(5.0)
        sys.setswitchinterval(self._interval)


@settings(max_examples=10, deadline=None)
@given(st.lists(st.sampled_from([None, STATIC, STATIC_2, RATE_AWARE]), min_size=2,
                max_size=6).filter(lambda seq: len(set(map(id, seq))) > 1))
def test_a_stage_sample_is_wholly_one_models_while_another_thread_swaps(sequence):
    stage = FeedforwardStage(None, 8000.0)
    with _Swapper(stage, sequence) as swapper:
        samples = [stage.sample(THETA_D, THETA_D_DOT) for _ in range(3000)]
    assert swapper.swaps > 10
    for s in samples:
        if s.model is STATIC_2:
            assert s.model_type == SM_TYPE and s.V_ff_V == STATIC_2.inverse(THETA_D)
            continue
        assert s.model is {'': None, SM_TYPE: STATIC,
                           RA_TYPE: RATE_AWARE}[s.model_type]
        assert (s.V_ff_V, s.theta_d_dot) == EXPECTED[s.model_type]
    assert stage.compute(THETA_D) == stage.sample(THETA_D).V_ff_V


class _Capture:
    def __init__(self):
        self.msgs = []

    def publish(self, msg):
        self.msgs.append(msg)


@pytest.fixture()
def feedforward(fresh_domain):
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=fresh_domain)
    node = Feedforward(context=context)
    yield node
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def test_every_published_feedforward_state_names_the_model_that_gave_its_v_ff(feedforward):
    node = feedforward
    node.pub = _Capture()               # the node's own publish path, without DDS
    node._on_reference((THETA_D, THETA_D_DOT), Time())
    with _Swapper(node.stage, [STATIC, None, RATE_AWARE, STATIC]) as swapper:
        for k in range(60000):
            node._on_joint(0.0, Time(sec=1, nanosec=k))
    assert swapper.swaps > 100
    msgs = node.pub.msgs
    assert len(msgs) == 60000
    seen = set()
    for m in msgs:
        assert m.model_type in EXPECTED, m.model_type
        assert (m.v_ff_v, m.theta_d_dot) == EXPECTED[m.model_type], m
        seen.add(m.model_type)
    assert seen == set(EXPECTED)        # every model (and none) was seen in force
