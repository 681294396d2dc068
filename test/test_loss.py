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

"""The recorder's loss accounting (hasel_ssm_ros.io.loss): what it counts, and what it cannot."""

import json
import random

from hasel_ssm_ros.io.loss import (check_loss_record, decode_loss_record, encode_loss_record,
                                   RECORD_FIELDS, TopicLoss, WRITE_FIELDS)
from hypothesis import given, settings, strategies as st
import pytest


def _interleave(lengths, seed):
    """Return (publisher, sequence number) of several publishers' samples, interleaved."""
    rnd = random.Random(seed)
    left = [list(range(n, 0, -1)) for n in lengths]
    out = []
    while any(left):
        i = rnd.choice([i for i, rest in enumerate(left) if rest])
        out.append((i, left[i].pop()))
    return out


@settings(max_examples=300, deadline=None)
@given(n=st.integers(3, 400), drop=st.sets(st.integers(2, 399), max_size=60),
       start=st.integers(1, 10 ** 12))
def test_with_one_publisher_every_gap_is_counted_exactly(n, drop, start):
    # the first and the last sample arrive (nothing before the first or after the last can
    # be seen); anything between may be lost
    dropped = {d for d in drop if d < n}
    loss = TopicLoss()
    loss.on_matched(1, 1)
    shown = sum(loss.on_sample(start + k - 1) for k in range(1, n + 1) if k not in dropped)
    assert loss.sequence_gaps == shown == loss.lost == len(dropped)
    assert loss.received == n - len(dropped)
    assert loss.record()['exact'] and loss.publication_runs == 1


@settings(max_examples=300, deadline=None)
@given(lengths=st.lists(st.integers(1, 300), min_size=1, max_size=5),
       seed=st.integers(0, 2 ** 32), matched_first=st.booleans())
def test_several_publishers_without_loss_count_no_gap_whatever_the_interleaving(
        lengths, seed, matched_first):
    # publishers created after the recorder: each numbers its samples 1, 2, ...
    loss = TopicLoss()
    if matched_first:
        loss.on_matched(len(lengths), len(lengths))
    for _, seq in _interleave(lengths, seed):
        loss.on_sample(seq)
    assert loss.sequence_gaps == 0 and loss.lost == 0
    assert loss.received == sum(lengths)
    assert loss.record()['exact'] == (len(lengths) == 1)


def test_publishers_matched_before_the_recorder_open_runs_instead_of_gaps():
    # the recorder starts in a running graph: first samples 5000 and 70 of two publishers
    loss = TopicLoss()
    loss.on_matched(2, 2)
    for a, b in zip(range(5000, 5100), range(70, 170)):
        loss.on_sample(a)
        loss.on_sample(b)
    assert loss.lost == 0 and loss.publication_runs == 2 and not loss.record()['exact']
    loss.on_sample(5105)                              # the first one loses 5100..5104
    assert loss.sequence_gaps == 5


def test_a_restarted_publisher_starts_a_new_run_not_a_gap():
    loss = TopicLoss()
    loss.on_matched(1, 1)
    for k in range(1, 500):
        loss.on_sample(k)
    loss.on_matched(0, -1)                            # killed
    loss.on_matched(1, 1)                             # restarted: numbers from 1 again
    for k in range(1, 300):
        loss.on_sample(k)
    assert loss.lost == 0 and loss.publication_runs == 2 and loss.record()['exact']
    loss.on_sample(305)
    assert loss.sequence_gaps == 5


def test_message_lost_events_count_on_their_own_and_lost_is_the_larger_count():
    loss = TopicLoss()
    loss.on_matched(1, 1)
    loss.on_message_lost(3)
    loss.on_message_lost(0)
    loss.on_message_lost(-2)                          # never negative
    assert loss.message_lost == 3 and loss.lost == 3
    for k in (1, 2, 6):                               # the same three samples, seen as a gap
        loss.on_sample(k)
    assert loss.sequence_gaps == 3 and loss.lost == 3


@pytest.mark.parametrize('seq', [None, 0, -1, 2 ** 64 - 1])
def test_samples_without_a_sequence_number_are_counted_and_make_the_record_inexact(seq):
    loss = TopicLoss()
    loss.on_matched(1, 1)
    assert loss.on_sample(seq) == 0
    rec = loss.record()
    assert rec['unnumbered'] == 1 and rec['received'] == 1 and not rec['exact']


def test_the_record_round_trips_through_json_and_bad_records_are_refused():
    loss = TopicLoss()
    loss.on_matched(1, 1)
    for k in (1, 2, 5):
        loss.on_sample(k)
    records = {'/joint_states': loss.record(), '/muscle_command': TopicLoss().record()}
    text = encode_loss_record(records)
    assert decode_loss_record(text) == records
    assert decode_loss_record(text)['/joint_states']['lost'] == 2
    # a record of an older recorder (no write fields) reads as nothing unwritten
    old = {t: {k: v for k, v in r.items() if k not in WRITE_FIELDS} for t, r in records.items()}
    assert decode_loss_record(json.dumps(old)) == records
    written = dict(records['/joint_states'], not_written=7, first_not_written_ns=12)
    assert decode_loss_record(encode_loss_record({'/j': written}))['/j'] == written
    good = records['/joint_states']
    bad = [
        ('[]', 'not a mapping'),
        ('{"/x": 3}', 'not topic -> fields'),
        (json.dumps({'/x': {k: v for k, v in good.items() if k != 'lost'}}), 'lacks lost'),
        (json.dumps({'/x': dict(good, lost=-1)}), 'lost = -1'),
        (json.dumps({'/x': dict(good, lost=True)}), 'lost = True'),
        (json.dumps({'/x': dict(good, lost=1.5)}), 'lost = 1.5'),
        (json.dumps({'/x': dict(good, exact='yes')}), 'exact'),
        (json.dumps({'/x': dict(good, not_written=-2)}), 'not_written = -2'),
        (json.dumps({'/x': dict(good, not_written=True)}), 'not_written = True'),
        (json.dumps({'/x': dict(good, first_not_written_ns=-1)}), 'first_not_written_ns'),
        (json.dumps({'/x': dict(good, first_not_written_ns=0.5)}), 'first_not_written_ns'),
        ('{"/x": ', 'not JSON'),
        ('[' * 100000 + ']' * 100000, 'not JSON'),
    ]
    for text, why in bad:
        with pytest.raises(ValueError, match=why):
            decode_loss_record(text)
    with pytest.raises(ValueError, match='1 MB'):
        decode_loss_record(' ' * 2_000_000)
    assert set(check_loss_record(records)['/joint_states']) == \
        set(RECORD_FIELDS) | {'exact'} | set(WRITE_FIELDS)
