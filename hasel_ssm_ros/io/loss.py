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
Loss accounting of one subscription: what a recorder missed, from what it received.

Two independent counts per topic, both from what the middleware hands a subscription:

* **message-lost events** (rmw ``message_lost``): samples the middleware knows it will never
  deliver, such as a reliable writer's samples that left its history before this reader got
  them (the writer then sends a GAP).  Counted whatever the number of publishers; it does not
  see samples the reader's own queue (keep last) dropped before they were taken.
* **sequence gaps**: every sample carries its writer's publication sequence number (1, 2, ...
  per writer); a number that does not follow the previous one of the same writer means
  missing samples, wherever they were lost (the writer's history, the reader's queue).

With one publisher on the topic the gap count is exact.  rmw gives no publisher id with a
sample, so with several publishers the numbers interleave and the writers cannot be told
apart for certain.  :class:`TopicLoss` then separates them into *runs*: a sample continues
the run that ends just below it; one that continues none opens a run if a publisher matched
recently and has not been seen yet (within ``new_publisher_window`` samples) or if it lies
below every run (a publisher that started after the others, or restarted), and otherwise
counts as a gap in the run that ends nearest below it.  Without loss this counts no gap,
whatever the interleaving, for publishers that started after the recorder (numbered from 1)
or were matched when it started; with loss, the total can come out too high or too low
when two publishers' numbers lie close together (a loss is then taken for the other
publisher's next sample, or the other way round).  So a record of a topic that had more than
one publisher says ``exact: false`` (its ``message_lost`` count stays exact for what it sees).
Samples without a sequence number (an rmw that does not report it) are counted as
``unnumbered`` and make the record inexact too.

The record (:meth:`TopicLoss.record`) is what the ``recorder`` writes into the bag; ``lost``
is the larger of the two counts (one lost sample usually shows in both).

**Not written** is a third account, of the bag rather than the subscription: samples the
recorder received but could not write after a write error stopped it (a full disk), per
topic ``not_written`` and ``first_not_written_ns`` (the log time, on the bag's clock, of the
first of them; None when none).  They are the end of the recording, not gaps in it: what
the bag holds of a topic is every sample received up to the first one not written.  Both
fields are optional in a record (:data:`WRITE_FIELDS`; 0 and None when absent, as in the
bags of older recorders), and the failure itself is one line under
:data:`WRITE_FAILURE_KEY`.
"""

from __future__ import annotations

import json
from typing import Optional

LOSS_RECORD_KEY = 'hasel_ssm_ros.loss_record'
"""Key of the loss record in a bag's ``metadata.yaml`` ``custom_data`` (value: JSON)."""
RECORD_FIELDS = ('received', 'lost', 'message_lost', 'sequence_gaps', 'publishers_max',
                 'publication_runs', 'unnumbered')
"""Integer fields of one topic's loss record (all >= 0), beside the bool ``exact``."""
WRITE_FIELDS = ('not_written', 'first_not_written_ns')
"""Optional fields of a loss record: samples received but not written after a write error
(a count >= 0, default 0) and the log time in ns of the first of them (>= 0, or None)."""
WRITE_FAILURE_KEY = 'hasel_ssm_ros.write_failure'
"""Key in ``custom_data`` of the write error that stopped a recording (one line), if any."""
_MAX_SEQ = 2 ** 63
_UNKNOWN_CAP = 8


class TopicLoss:
    """
    Count the samples one subscription lost (see the module docstring).

    Parameters
    ----------
    new_publisher_window : int
        After a publisher matched, how many samples of the topic may pass before the first
        sample that continues no run is no longer taken as the new publisher's first.

    """

    def __init__(self, new_publisher_window: int = 1000):
        """Start with nothing received."""
        self.window = int(new_publisher_window)
        self.received = 0
        self.message_lost = 0
        self.sequence_gaps = 0
        self.unnumbered = 0
        self.publishers = 0
        self.publishers_max = 0
        self.publication_runs = 0
        self._runs: list = []            # [last sequence number, sample index of last use]
        self._hot: Optional[list] = None
        self._n = 0
        self._budget = 0
        self._budget_until = 0

    @property
    def lost(self) -> int:
        """Return the samples counted lost: the larger of the two counts."""
        return max(self.message_lost, self.sequence_gaps)

    def on_sample(self, seq) -> int:
        """
        Account one received sample.

        Parameters
        ----------
        seq : int or None
            Its publication sequence number (None or out of range if the rmw gives none).

        Returns
        -------
        int
            Samples this one shows to be missing (0 if it follows on).

        """
        self.received += 1
        if seq is None or seq <= 0 or seq >= _MAX_SEQ:
            self.unnumbered += 1
            return 0
        self._n += 1
        run = self._hot
        if run is not None and run[0] == seq - 1:
            run[0] = seq
            run[1] = self._n
            return 0
        return self._place(int(seq))

    def _place(self, seq: int) -> int:
        below = None
        for run in self._runs:
            if run[0] == seq - 1:
                return self._extend(run, seq)
            if run[0] < seq and (below is None or run[0] > below[0]):
                below = run
        if self._budget > 0 and self._n <= self._budget_until:
            self._budget -= 1
            self._open(seq)
            return 0
        if below is None:
            self._open(seq)
            return 0
        gap = seq - below[0] - 1
        self.sequence_gaps += gap
        self._extend(below, seq)
        return gap

    def _extend(self, run: list, seq: int) -> int:
        run[0] = seq
        run[1] = self._n
        self._hot = run
        return 0

    def _open(self, seq: int) -> None:
        run = [seq, self._n]
        self._runs.append(run)
        self._hot = run
        self.publication_runs += 1
        # runs of publishers that left are dropped (the least recently continued first) once
        # there are more runs than publishers; without matched events, up to _UNKNOWN_CAP
        cap = max(self.publishers, 1) if self.publishers_max > 0 else _UNKNOWN_CAP
        while len(self._runs) > cap:
            oldest = min((r for r in self._runs if r is not run), key=lambda r: r[1])
            self._runs.remove(oldest)

    def on_message_lost(self, count_change: int) -> None:
        """
        Account a message-lost event.

        Parameters
        ----------
        count_change : int
            Samples lost since the previous event (rmw ``total_count_change``).

        """
        if count_change > 0:
            self.message_lost += int(count_change)

    def on_matched(self, current_count: int, count_change: int) -> None:
        """
        Account a change of the matched publishers.

        Parameters
        ----------
        current_count : int
            Publishers matched now.
        count_change : int
            Change since the previous event (> 0: new publishers, whose first samples open
            runs instead of counting as gaps).

        """
        self.publishers = max(int(current_count), 0)
        self.publishers_max = max(self.publishers_max, self.publishers)
        if count_change > 0:
            self._budget += int(count_change)
            self._budget_until = self._n + self.window

    @property
    def exact(self) -> bool:
        """
        Return True if the gap count is exact: one publisher at a time, every sample numbered.

        Without matched events (``publishers_max`` 0) only a single run is known to be one
        publisher's.
        """
        if self.unnumbered or self.publishers_max > 1:
            return False
        return self.publishers_max == 1 or self.publication_runs <= 1

    def record(self) -> dict:
        """
        Return the loss record: :data:`RECORD_FIELDS`, ``exact`` and :data:`WRITE_FIELDS`.

        The write fields are the recorder's to fill (0 and None here).
        """
        out = {key: int(getattr(self, key)) for key in RECORD_FIELDS}
        out['exact'] = self.exact
        out['not_written'] = 0
        out['first_not_written_ns'] = None
        return out


def encode_loss_record(records: dict) -> str:
    """
    Return the loss records of a bag as the JSON text stored under :data:`LOSS_RECORD_KEY`.

    Parameters
    ----------
    records : dict
        Topic name -> :meth:`TopicLoss.record`.

    """
    return json.dumps(check_loss_record(records), sort_keys=True, separators=(',', ':'))


def check_loss_record(records) -> dict:
    """
    Return a loss record checked field by field, or raise ``ValueError`` naming the problem.

    Parameters
    ----------
    records : object
        Topic name -> {field: value}, as decoded from JSON.

    """
    if not isinstance(records, dict):
        raise ValueError(f'the loss record is a {type(records).__name__}, not a mapping')
    out = {}
    for topic, rec in records.items():
        if not isinstance(topic, str) or not isinstance(rec, dict):
            raise ValueError(f'loss record entry {topic!r} is not topic -> fields')
        missing = [k for k in RECORD_FIELDS + ('exact',) if k not in rec]
        if missing:
            raise ValueError(f'loss record of {topic} lacks {", ".join(missing)}')
        for key in RECORD_FIELDS:
            value = rec[key]
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f'loss record of {topic}: {key} = {value!r} is not a '
                                 'count >= 0')
        if not isinstance(rec['exact'], bool):
            raise ValueError(f'loss record of {topic}: exact = {rec["exact"]!r} is not a bool')
        out[topic] = {key: rec[key] for key in RECORD_FIELDS + ('exact',)}
        not_written = rec.get('not_written', 0)
        first = rec.get('first_not_written_ns')
        if isinstance(not_written, bool) or not isinstance(not_written, int) \
                or not_written < 0:
            raise ValueError(f'loss record of {topic}: not_written = {not_written!r} is not a '
                             'count >= 0')
        if first is not None and (isinstance(first, bool) or not isinstance(first, int)
                                  or first < 0):
            raise ValueError(f'loss record of {topic}: first_not_written_ns = {first!r} is '
                             'not a time >= 0 in ns or null')
        out[topic]['not_written'] = not_written
        out[topic]['first_not_written_ns'] = first
    return out


def decode_loss_record(text: str) -> dict:
    """
    Parse the JSON text of a loss record (see :func:`encode_loss_record`).

    Parameters
    ----------
    text : str
        The ``custom_data`` value.

    Raises
    ------
    ValueError
        If it is not JSON or not a well-formed record (one line naming the problem).

    """
    if not isinstance(text, str) or len(text) > 1_000_000:
        raise ValueError('the loss record is not a JSON string of at most 1 MB')
    try:
        records = json.loads(text)
    except (ValueError, RecursionError) as err:
        raise ValueError(f'the loss record is not JSON ({type(err).__name__})') from None
    return check_loss_record(records)
