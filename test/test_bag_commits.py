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
Whatever commit of a bag fails, and however, the bag is finished with the commits before it.

A property test over message streams (topics, sizes) and failures injected into the storage
layer (:mod:`hasel_ssm_ros.io.bag_storage`): an mcap commit refused before a byte is written
(ENOSPC at the allocation), an mcap commit cut half-way (an I/O error after a partial
write), an sqlite3 commit refused (SQLite rolls the transaction back), and an mcap summary
that cannot be written (a bare footer goes in its place).  After every example: the bag
reads, each topic is a prefix of what was sent, the whole bag is a prefix of the stream,
``metadata.yaml`` counts what is read, and what is missing is what ``unwritten`` says.
"""

import errno
import os
import shutil
import sqlite3
import tempfile

from hasel_ssm_ros.io import bag_storage, bags
from hasel_ssm_ros.io.bags import BagWriteError, BagWriter, JOINT_STATE_TYPE
from hypothesis import given, HealthCheck, settings, strategies as st
import pytest
import yaml

TOPICS = ('/a', '/b', '/c')


class _Injector:
    """Fail the n-th storage commit (counted once armed) in one of the ways above."""

    def __init__(self, monkeypatch, fail_at, how):
        self.n = 0
        self.armed = False
        self.closing = False
        self.fail_at = fail_at
        self.how = how
        self.failed = False
        file_commit = bag_storage.PreallocatedFile.commit
        file_close = bag_storage.PreallocatedFile.close
        sqlite_commit = bag_storage.SqliteCommits.commit
        injector = self

        def commit(self, room=0):
            if injector._due('mcap'):
                if injector.how == 'partial':
                    data = self._buf.getvalue()
                    os.pwrite(self._fd, data[:len(data) // 2], self._offset)
                    raise OSError(errno.EIO, 'Input/output error (injected)')
                raise OSError(errno.ENOSPC, 'No space left on device (injected)')
            return file_commit(self, room)

        def close(self):                     # writes the summary (not a data commit)
            if injector.armed and injector.how == 'summary' and not injector.failed:
                injector.failed = True
                raise OSError(errno.EIO, 'Input/output error (injected)')
            injector.closing = True
            try:
                return file_close(self)
            finally:
                injector.closing = False

        def commit_sqlite(self, room):
            if injector._due('sqlite'):
                self.rollback()                  # what SQLite does on SQLITE_FULL
                raise sqlite3.OperationalError('database or disk is full (injected)')
            return sqlite_commit(self, room)

        monkeypatch.setattr(bag_storage.PreallocatedFile, 'commit', commit)
        monkeypatch.setattr(bag_storage.PreallocatedFile, 'close', close)
        monkeypatch.setattr(bag_storage.SqliteCommits, 'commit', commit_sqlite)

    def _due(self, kind):
        if not self.armed or self.failed or self.closing or self.how == 'summary':
            return False
        if (kind == 'sqlite') != (self.how == 'sqlite'):
            return False
        self.n += 1
        if self.n == self.fail_at:
            self.failed = True
            return True
        return False


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(how=st.sampled_from(['enospc', 'partial', 'summary', 'sqlite']),
       stream=st.lists(st.tuples(st.sampled_from(TOPICS), st.integers(1, 40000)),
                       min_size=1, max_size=60),
       fail_at=st.integers(1, 8))
def test_any_failed_commit_leaves_a_bag_that_is_a_prefix_of_what_was_written(
        monkeypatch, how, stream, fail_at):
    root = tempfile.mkdtemp(prefix='bag_commits_')
    try:
        with monkeypatch.context() as patch:
            injector = _Injector(patch, fail_at, how)
            _check(root, how, stream, injector)
    finally:
        shutil.rmtree(root, ignore_errors=True)


def _check(root, how, stream, injector):
    path = os.path.join(root, 'bag')
    storage = 'sqlite3' if how == 'sqlite' else 'mcap'
    bag = BagWriter(path, storage)
    bag.__enter__()
    for topic in TOPICS:
        bag.add_topic(topic, JOINT_STATE_TYPE)
    injector.armed = True
    sent = []
    raised = 0
    for k, (topic, size) in enumerate(stream):
        t = 1_000_000_000 + k * 1_000_000
        sent.append((topic, t))
        try:
            bag.write(topic, t, bags.joint_state(t, ['x' * size], [float(k)]))
        except BagWriteError:
            raised += 1
    try:
        bag.close()
    except BagWriteError:
        raised += 1
    assert (raised > 0) == (bag.failure is not None)
    info = yaml.safe_load(open(os.path.join(path, 'metadata.yaml')))[
        'rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    read = {topic: [t for t, _ in bags.read_messages(path, topic)] if counts[topic] else []
            for topic in TOPICS}
    assert {t: len(v) for t, v in read.items()} == counts == bag.counts
    # the bag is a prefix of the stream (commits go in order), each topic a prefix of its own
    n = sum(counts.values())
    assert sorted((topic, t) for topic, ts in read.items() for t in ts) == sorted(sent[:n])
    missing = {}
    for topic, t in sent[n:]:
        count, first = missing.get(topic, (0, None))
        missing[topic] = (count + 1, t if first is None else first)
    assert bag.unwritten == missing
    if how == 'summary':
        assert bag.failure is None and n == len(sent)        # every message kept
        assert bag.finish_note is not None and 'footer without summary' in bag.finish_note
    elif injector.failed:
        assert bag.failure is not None and n < len(sent)
    else:                                                    # fewer commits than fail_at
        assert bag.failure is None and n == len(sent)
    assert not os.path.exists(os.path.join(path, bag_storage.RESERVED_METADATA))


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_metadata_yaml_appears_only_when_the_bag_is_finished(tmp_path, storage):
    path = tmp_path / 'bag'
    bag = BagWriter(path, storage)
    bag.__enter__()
    bag.add_topic('/a', JOINT_STATE_TYPE)
    bag.write('/a', 5, bags.joint_state(5, ['x'], [1.0]))
    reserved = path / bag_storage.RESERVED_METADATA
    assert not (path / 'metadata.yaml').exists() and reserved.exists()
    room = reserved.stat().st_size
    bag.close()
    assert (path / 'metadata.yaml').stat().st_size < room
    assert not reserved.exists() and bags.count_messages(path, '/a') == 1
