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

The interleavings are forced, not hoped for (issue 24, finding 12: the free-running swapper
of f1df29d got 4 swaps in on a loaded machine where the test wanted 11).  A trace function
stops the sampling thread before chosen bytecodes of the code under test and hands over to the
swapper thread, which swaps the model once and hands back (two semaphores: whatever the
scheduler does, the swap lands exactly there).  Each interleaving exercised is therefore
proven, and the sweeps below exercise a swap before every single bytecode of a sample; a
stage that reads its model twice is caught by the same sweep every time.
"""

import sys
import threading

from builtin_interfaces.msg import Time
from hasel_ssm_ros.control.stages import FeedforwardSample, FeedforwardStage
from hasel_ssm_ros.model.rate_aware import MODEL_TYPE as RA_TYPE, RateAwareModel
from hasel_ssm_ros.model.rate_aware import SM_MODEL_TYPE as SM_TYPE
from hasel_ssm_ros.model.slow_manifold import SlowManifold
from hasel_ssm_ros.nodes.feedforward import Feedforward
from hypothesis import given, Phase, settings, strategies as st
import numpy as np
import pytest
import rclpy

THETA_D, THETA_D_DOT = 0.1, 0.25
HANDOFF_TIMEOUT_S = 120.0
"""How long the sampling thread waits for the swapper to answer (a dead swapper fails)."""


def _static(gain):
    model = SlowManifold(np.array([0.0, gain]), -8000.0, 8000.0, 'V', 'rad')
    model.build_inverse()
    return model


def _rate_aware():
    model = RateAwareModel(_static(2e-4), [0.2])
    model.build_inverse()
    return model


STATIC, STATIC_2, RATE_AWARE = _static(1e-4), _static(2.5e-4), _rate_aware()
MODELS = [None, STATIC, STATIC_2, RATE_AWARE]
EXPECTED = {SM_TYPE: (STATIC.inverse(THETA_D), 0.0),
            RA_TYPE: (RATE_AWARE.inverse(THETA_D, THETA_D_DOT), THETA_D_DOT),
            '': (0.0, 0.0)}
"""model_type -> (V_ff, theta_d_dot) of one consistent sample (STATIC_2 checked by identity)."""


def test_the_three_models_give_three_different_answers():
    answers = {STATIC.inverse(THETA_D), STATIC_2.inverse(THETA_D),
               RATE_AWARE.inverse(THETA_D, THETA_D_DOT), 0.0}
    assert len(answers) == 4          # so a sample mixing two models cannot look consistent


def _whose(s) -> object:
    """Return the model a sample is wholly from (None: no model), or fail naming the mix."""
    if s.model is STATIC_2:
        assert s.model_type == SM_TYPE and s.V_ff_V == STATIC_2.inverse(THETA_D), s
        assert s.theta_d_dot == 0.0, s
        return STATIC_2
    by_type = {'': None, SM_TYPE: STATIC, RA_TYPE: RATE_AWARE}
    assert s.model_type in by_type, s
    assert s.model is by_type[s.model_type], s
    assert (s.V_ff_V, s.theta_d_dot) == EXPECTED[s.model_type], s
    return s.model


def _put(stage, model):
    if model is None:
        stage.clear_model()
    else:
        stage.set_model(model)


class _Interleaver:
    """
    Swap a stage's model from another thread exactly before chosen bytecodes of a call.

    :meth:`run` traces the calling thread's frames of ``codes`` (opcode events, numbered from
    0 per run); before event ``i`` with ``plan(i)`` true it wakes the swapper thread, which
    puts the next model of ``sequence`` in force, and waits until it has.  Use as a context
    manager (the swapper thread lives inside it).
    """

    def __init__(self, stage, sequence, codes):
        self.stage, self.sequence, self.codes = stage, list(sequence), frozenset(codes)
        self.swaps = 0
        self.events = 0
        self._plan = None
        self._go, self._done = threading.Semaphore(0), threading.Semaphore(0)
        self._stop = False
        self._thread = threading.Thread(target=self._swap_on_demand, daemon=True)

    def _swap_on_demand(self):
        while True:
            self._go.acquire()
            if self._stop:
                return
            _put(self.stage, self.sequence[self.swaps % len(self.sequence)])
            self.swaps += 1
            self._done.release()

    def _opcode(self, frame, event, arg):
        if event == 'opcode':
            i, self.events = self.events, self.events + 1
            if self._plan(i):
                self._go.release()
                if not self._done.acquire(timeout=HANDOFF_TIMEOUT_S):
                    raise AssertionError(f'the swapper did not answer in {HANDOFF_TIMEOUT_S} s')
        return self._opcode

    def _call(self, frame, event, arg):
        if frame.f_code in self.codes:
            frame.f_trace_lines = False
            frame.f_trace_opcodes = True
            return self._opcode
        return None

    def run(self, call, plan):
        """Return ``call()``, the model swapped before each opcode event ``i`` with plan(i)."""
        self._plan, self.events = plan, 0
        previous = sys.gettrace()
        sys.settrace(self._call)
        try:
            return call()
        finally:
            sys.settrace(previous)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop = True
        self._go.release()
        self._thread.join(HANDOFF_TIMEOUT_S)


STAGE_CODES = (FeedforwardStage.sample.__code__, FeedforwardStage._compute.__code__)
"""The stage's code a sample runs (the model's own inverse reads nothing of the stage)."""


def _sample(stage):
    return lambda: stage.sample(THETA_D, THETA_D_DOT)


def _events(stage_class, start, codes=None) -> int:
    """Return the opcode events of one sample of a stage holding ``start`` (no swap)."""
    stage = stage_class(None, 8000.0)
    _put(stage, start)
    with _Interleaver(stage, [start], codes or _codes(stage_class)) as swaps:
        swaps.run(_sample(stage), lambda i: False)
        assert swaps.swaps == 0
        return swaps.events


def _codes(stage_class):
    return STAGE_CODES + ((stage_class.sample.__code__,)
                          if stage_class is not FeedforwardStage else ())


def _sweep(stage_class, start, then):
    """
    Sample once per bytecode position k, the model swapped from ``start`` to ``then`` at k.

    Returns the list of ``(k, sample)``; fails on a sample that is not wholly one model's.
    """
    out = []
    for k in range(_events(stage_class, start) + 1):   # + 1: no swap inside the sample
        stage = stage_class(None, 8000.0)
        _put(stage, start)
        with _Interleaver(stage, [then], _codes(stage_class)) as swaps:
            s = swaps.run(_sample(stage), lambda i, k=k: i == k)
            assert swaps.swaps == (1 if k < swaps.events else 0)
        out.append((k, s))
    return out


@pytest.mark.parametrize('start, then', [(a, b) for a in MODELS for b in MODELS if a is not b],
                         ids=lambda m: 'none' if m is None else
                         {id(STATIC): 'static', id(STATIC_2): 'static2',
                          id(RATE_AWARE): 'rate_aware'}[id(m)])
def test_a_swap_before_any_single_bytecode_of_a_sample_gives_one_models_sample(start, then):
    results = _sweep(FeedforwardStage, start, then)
    whose = [_whose(s) for _, s in results]
    assert set(map(id, whose)) <= {id(start), id(then)}
    # both sides of the one read were exercised: a swap before it gives the new model's
    # sample, one after it the old model's (so the sweep is not vacuous)
    assert whose[0] is then and whose[-1] is start, whose


class _ReadsTwice(FeedforwardStage):
    """A broken stage: it reads the model in force once for V_ff and again for the rest."""

    __slots__ = ()

    def sample(self, theta_d_rad, theta_d_dot_rad_per_s=0.0):
        v = self._compute(self._in_force, theta_d_rad, theta_d_dot_rad_per_s)
        entry = self._in_force
        if entry is None:
            return FeedforwardSample(v, 0.0, '')
        return FeedforwardSample(v, float(theta_d_dot_rad_per_s) if entry.rate_aware else 0.0,
                                 entry.model_type, entry.model)


def test_the_sweep_catches_a_stage_that_reads_its_model_twice():
    # the same sweep on a stage with the bug this file guards against: some position mixes
    # two models, every run (nothing left to the scheduler)
    mixed = []
    for k, s in _sweep(_ReadsTwice, STATIC, RATE_AWARE):
        try:
            _whose(s)
        except AssertionError:
            mixed.append(k)
    assert mixed, 'no position between the two reads was swapped at'


@settings(max_examples=60, deadline=None, phases=[Phase.generate, Phase.shrink])
@given(st.lists(st.sampled_from(MODELS), min_size=1, max_size=6),
       st.lists(st.lists(st.booleans(), max_size=80), min_size=1, max_size=6),
       st.sampled_from(MODELS))
def test_a_stage_sample_is_wholly_one_models_however_the_swaps_interleave(
        sequence, plans, start):
    # many swaps per sample, at the bytecodes hypothesis chooses (plan[i]: swap before
    # opcode event i of the sample), one sample after another on the same stage
    stage = FeedforwardStage(None, 8000.0)
    _put(stage, start)
    with _Interleaver(stage, sequence, STAGE_CODES) as swaps:
        for plan in plans:
            before = swaps.swaps
            s = swaps.run(_sample(stage), lambda i, p=plan: i < len(p) and p[i])
            _whose(s)
            assert swaps.swaps - before == sum(plan[:swaps.events])    # each where planned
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
    # the node's own path, _on_joint -> stage.sample -> publish, swept: one swap per
    # sample before bytecode k of the callback, for every k, then every bytecode swapped
    node = feedforward
    node.pub = _Capture()               # the node's own publish path, without DDS
    node._on_reference((THETA_D, THETA_D_DOT), Time())
    codes = STAGE_CODES + (Feedforward._on_joint.__code__,)
    sequence = [STATIC, None, RATE_AWARE, STATIC]
    with _Interleaver(node.stage, sequence, codes) as swaps:
        swaps.run(lambda: node._on_joint(0.0, Time(sec=1)), lambda i: False)
        n = swaps.events
        assert n > 10
        plans = [lambda i, k=k: i == k for k in range(n)] + [lambda i: True] * 8
        for k, plan in enumerate(plans):
            swaps.run(lambda k=k: node._on_joint(0.0, Time(sec=1, nanosec=k)), plan)
        assert swaps.swaps == n + 8 * n        # one per swept position, then every bytecode
    msgs = node.pub.msgs
    assert len(msgs) == 1 + len(plans)
    seen = set()
    for m in msgs:
        assert m.model_type in EXPECTED, m.model_type
        assert (m.v_ff_v, m.theta_d_dot) == EXPECTED[m.model_type], m
        seen.add(m.model_type)
    assert seen == set(EXPECTED)        # every model (and none) was in force at a read
