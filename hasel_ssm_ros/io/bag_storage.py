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
The storage under :class:`~hasel_ssm_ros.io.bags.BagWriter`: files that hold whole commits only.

A bag is written a **commit** at a time (about :data:`COMMIT_BYTES` of messages): in mcap one
chunk with its message indexes, in sqlite3 one transaction.  A commit either is in the file
entirely or not at all, and whatever happens to a commit (a full disk, an I/O error), the
bag can still be finished with the commits before it: a storage file readers accept and a
``metadata.yaml`` whose counts are what the file holds.  So that the finishing writes fit on
a disk the recording has just filled, their room is taken before it is needed:

* **mcap** (:class:`McapCommits`): the file's blocks are allocated (``posix_fallocate``)
  ahead of the data by what its summary and footer need (:meth:`McapCommits.summary_bound`:
  schemas, channels, one index per chunk, statistics, the ``rosbag2`` metadata record),
  *before* a commit is written.  A commit the disk cannot take fails at that allocation and
  writes nothing; the summary then goes into the room already held, and the file is cut to
  its end.  Should the summary itself fail (an I/O error), a bare footer (summary offset 0)
  is written instead, which mcap readers (rosbags, the mcap library rosbag2 uses) read by
  scanning the chunks.
* **sqlite3** (:class:`SqliteCommits`): the journal is kept in memory and writes are not
  synced, rosbag2's own default pragmas (``journal_mode = MEMORY``, ``synchronous = OFF``);
  a transaction the disk cannot take is rolled back by SQLite, and the committed rows stay.
  The ``metadata`` table's row (which rosbag2 reads back as the bag's metadata) is inserted
  at open, padded to the size bound of the final one, and updated in place at the end:
  a shorter value frees pages and needs none.
* **metadata.yaml** (:func:`finish_metadata_yaml`): its room is the bag folder's
  ``metadata.yaml.reserved``, written at open as a valid placeholder (zero counts) padded
  with YAML comment lines to the size bound of the final metadata
  (:func:`metadata_bound`); at the end the final text is written into it in place
  (blocks already allocated; on copy-on-write file systems such as btrfs or ZFS an
  overwrite may still need some) and it is renamed to ``metadata.yaml``.  Until then the
  folder has no ``metadata.yaml``, so an unfinished or aborted bag is not read as a bag.

What this does not cover: a process killed mid-recording (SIGKILL, power loss) leaves the
commits written so far, ``metadata.yaml.reserved`` and, in mcap, a file without its
summary.
"""

from __future__ import annotations

from collections import defaultdict
import errno
from io import BytesIO, StringIO
import os
from pathlib import Path
import sqlite3
from typing import Optional

from rosbags.rosbag2.metadata import dump_qos_v9
from rosbags.rosbag2.storage_mcap import McapWriter, PendingChunk, write_record, write_uint64
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from ruamel.yaml import YAML

COMMIT_BYTES = 128 * 1024
"""Bytes of messages per commit (an mcap chunk, an sqlite3 transaction): what a failure loses."""
ALLOCATE_AHEAD_BYTES = 1024 * 1024
"""An mcap file's blocks are allocated this far beyond what the next commit needs (fewer
``posix_fallocate`` calls); when the disk cannot give that much, exactly what is needed."""
CUSTOM_DATA_ROOM_BYTES = 1024
"""Room kept in the metadata for ``custom_data`` set after the last topic was added, in bytes
(plus :data:`CUSTOM_DATA_ROOM_PER_TOPIC_BYTES` per topic: the recorder's loss record)."""
CUSTOM_DATA_ROOM_PER_TOPIC_BYTES = 768
"""Room per topic for later ``custom_data``, in bytes (one loss record entry is ~300)."""
_MAX_INT64 = 2 ** 63 - 1
_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


# ---------------------------------------------------------------------------- metadata
def metadata_info(version: int, storage_identifier: str, file_name: str, connections,
                  counts: dict, start_ns: int, end_ns: int, custom_data: dict,
                  ros_distro: str) -> dict:
    """
    Return ``rosbag2_bagfile_information`` as rosbag2 writes it (metadata version 9).

    Parameters
    ----------
    version : int
        Metadata version.
    storage_identifier : str
        ``mcap`` or ``sqlite3``.
    file_name : str
        The storage file's name (relative to the bag folder).
    connections : sequence of rosbags Connection
        The topics, in the order they were added.
    counts : dict
        Topic name -> messages of it in the storage file.
    start_ns, end_ns : int
        Earliest and latest log time in the file, in ns (ignored when it holds nothing: the
        bag then starts at 0 with duration 0, as rosbag2 reads an empty bag).
    custom_data : dict
        str -> str (None in the file when empty).
    ros_distro : str
        ``ros_distro`` recorded.

    """
    total = sum(counts.get(c.topic, 0) for c in connections)
    if total == 0:
        start_ns, end_ns = 0, 0
    duration = {'nanoseconds': max(0, int(end_ns) - int(start_ns))}
    start = {'nanoseconds_since_epoch': int(start_ns)}
    return {
        'version': version,
        'storage_identifier': storage_identifier,
        'relative_file_paths': [file_name],
        'duration': duration,
        'starting_time': start,
        'message_count': total,
        'topics_with_message_count': [
            {'topic_metadata': {'name': c.topic, 'type': c.msgtype,
                                'serialization_format': c.ext.serialization_format,
                                'offered_qos_profiles': dump_qos_v9(c.ext.offered_qos_profiles),
                                'type_description_hash': c.digest},
             'message_count': counts.get(c.topic, 0)}
            for c in connections],
        'compression_format': '',
        'compression_mode': '',
        'files': [{'path': file_name, 'starting_time': dict(start), 'duration': dict(duration),
                   'message_count': total}],
        'custom_data': dict(custom_data) or None,
        'ros_distro': ros_distro,
    }


def dump_yaml(document) -> str:
    """Return a document as YAML in block style, as rosbag2 (and rosbags) write metadata."""
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    out = StringIO()
    yaml.dump(document, out)
    return out.getvalue()


def metadata_texts(info: dict) -> tuple[str, str]:
    """
    Return ``(metadata.yaml, serialized metadata)`` of one ``rosbag2_bagfile_information``.

    The serialized metadata (the inner map, without its key) is what rosbag2 stores in the
    mcap file's ``rosbag2`` metadata record and in the sqlite3 ``metadata`` table.
    """
    return dump_yaml({'rosbag2_bagfile_information': info}), dump_yaml(info).strip()


def metadata_bound(version: int, storage_identifier: str, file_name: str, connections,
                   custom_data: dict, ros_distro: str) -> int:
    """
    Return a size bound of the final ``metadata.yaml`` in bytes (and of its serialized form).

    The metadata with every count and time at its widest (2**63 - 1), the ``custom_data``
    set so far, and :data:`CUSTOM_DATA_ROOM_BYTES` plus
    :data:`CUSTOM_DATA_ROOM_PER_TOPIC_BYTES` per topic for ``custom_data`` set later.
    """
    counts = {c.topic: _MAX_INT64 for c in connections}
    info = metadata_info(version, storage_identifier, file_name, connections, counts, 0,
                         _MAX_INT64, custom_data, ros_distro)
    info['starting_time']['nanoseconds_since_epoch'] = _MAX_INT64
    info['files'][0]['starting_time']['nanoseconds_since_epoch'] = _MAX_INT64
    info['message_count'] = info['files'][0]['message_count'] = _MAX_INT64
    text, _ = metadata_texts(info)
    return (len(text.encode('utf-8')) + CUSTOM_DATA_ROOM_BYTES
            + CUSTOM_DATA_ROOM_PER_TOPIC_BYTES * len(connections))


def padded(text: str, size: int) -> bytes:
    """Return YAML ``text`` padded with comment lines to at least ``size`` bytes (UTF-8)."""
    data = text.encode('utf-8')
    if not data.endswith(b'\n'):
        data += b'\n'
    line = b'#' + b' ' * 78 + b'\n'
    short = size - len(data)
    if short <= 0:
        return data
    lines = -(-short // len(line))
    return data + line * lines


RESERVED_METADATA = 'metadata.yaml.reserved'
"""The file in a bag folder that holds ``metadata.yaml``'s room until the bag is finished."""


def hold_metadata_yaml(bag: Path, placeholder: bytes) -> None:
    """Write (or rewrite) the reserved file of a bag folder: its final metadata's room."""
    (bag / RESERVED_METADATA).write_bytes(placeholder)


def finish_metadata_yaml(bag: Path, text: str) -> None:
    """
    Write a bag's ``metadata.yaml``: into its reserved file, in place, then renamed.

    The reserved file's blocks are allocated already (:func:`hold_metadata_yaml`, padded
    to the final metadata's bound), so on a full disk the text fits without new blocks (on
    copy-on-write file systems, such as btrfs or ZFS, an overwrite may still need some);
    the rename makes ``metadata.yaml`` appear whole or not at all.

    Raises
    ------
    OSError
        If the reserved file cannot be written or renamed.

    """
    reserved = bag / RESERVED_METADATA
    with reserved.open('r+b') as f:
        f.write(text.encode('utf-8'))
        f.truncate()
    os.replace(reserved, bag / 'metadata.yaml')


def drop_metadata_yaml(bag: Path) -> None:
    """Remove a bag folder's reserved file (an aborted bag has no metadata)."""
    try:
        (bag / RESERVED_METADATA).unlink()
    except OSError:
        pass


# ---------------------------------------------------------------------------- mcap
def allocate(fd: int, offset: int, length: int) -> None:
    """
    Allocate the blocks of ``[offset, offset + length)`` of a file (it grows to cover them).

    ``posix_fallocate``; where the file system has no fallocate, by writing zeros.

    Raises
    ------
    OSError
        ENOSPC (or EDQUOT, EFBIG) if the disk cannot give them.

    """
    if length <= 0:
        return
    try:
        os.posix_fallocate(fd, offset, length)
        return
    except AttributeError:          # pragma: no cover - no posix_fallocate (not Linux)
        pass
    except OSError as err:
        if err.errno not in (errno.EOPNOTSUPP, errno.EINVAL, errno.ENOSYS):
            raise
    zeros = bytes(min(length, 65536))
    end = offset + length
    while offset < end:
        offset += os.pwrite(fd, zeros[:end - offset], offset)


class PreallocatedFile:
    """
    A storage file written one commit at a time, its blocks allocated ahead of its data.

    Stands in for the file object of rosbags' :class:`McapWriter` (``write``, ``tell``,
    ``close``): writes are buffered until :meth:`commit`, which first allocates the blocks
    up to the commit's end plus ``room`` bytes, then writes the commit (``pwrite``).  A
    commit the disk cannot take fails at the allocation, before any byte of it is written.
    :meth:`close` writes what is buffered and cuts the file to its data's end.

    Parameters
    ----------
    path : pathlib.Path
        An existing file.
    offset : int
        Its data's end (its length so far).

    """

    def __init__(self, path: Path, offset: int):
        """Open ``path`` for writing at ``offset``."""
        self.path = Path(path)
        self._fd: Optional[int] = os.open(self.path, os.O_WRONLY)
        self._offset = int(offset)
        self._allocated = os.fstat(self._fd).st_size
        self._buf = BytesIO()

    @property
    def committed_bytes(self) -> int:
        """Return the bytes written to the file so far (its data's end)."""
        return self._offset

    def write(self, data) -> int:
        """Buffer ``data`` for the next commit; return its length."""
        return self._buf.write(data)

    def tell(self) -> int:
        """Return the offset the next byte written goes to."""
        return self._offset + self._buf.tell()

    def flush(self) -> None:
        """Do nothing: bytes reach the file by :meth:`commit` only."""

    def reserve(self, end: int) -> None:
        """
        Allocate the file's blocks up to ``end`` (beyond it when the disk has room).

        Raises
        ------
        OSError
            If the disk cannot give the blocks up to ``end`` (ENOSPC).

        """
        if end <= self._allocated:
            return
        ahead = end + ALLOCATE_AHEAD_BYTES
        try:
            allocate(self._fd, self._allocated, ahead - self._allocated)
            self._allocated = ahead
            return
        except OSError as err:
            if err.errno not in _FULL:
                raise
        allocate(self._fd, self._allocated, end - self._allocated)
        self._allocated = end

    def commit(self, room: int = 0) -> None:
        """
        Write what is buffered, after allocating its blocks and ``room`` bytes beyond them.

        Raises
        ------
        OSError
            If the allocation (nothing written then) or the write fails; the buffer is kept
            (:meth:`discard` drops it).

        """
        data = self._buf.getvalue()
        end = self._offset + len(data)
        self.reserve(end + room)
        view = memoryview(data)
        pos = self._offset
        while view:
            n = os.pwrite(self._fd, view, pos)
            pos += n
            view = view[n:]
        self._offset = end
        self._buf = BytesIO()

    def discard(self) -> None:
        """Drop what is buffered (a commit that failed)."""
        self._buf = BytesIO()

    def close(self) -> None:
        """Write what is buffered, cut the file at its data's end and close it."""
        if self._fd is None:
            return
        self.commit()
        os.ftruncate(self._fd, self._offset)
        os.close(self._fd)
        self._fd = None

    def abandon(self) -> None:
        """Cut the file at the end of its last commit and close it, writing nothing more."""
        if self._fd is None:
            return
        self._buf = BytesIO()
        try:
            os.ftruncate(self._fd, self._offset)
        finally:
            os.close(self._fd)
            self._fd = None


class McapCommits:
    """
    Commits of a rosbags :class:`McapWriter`: one chunk each, in a :class:`PreallocatedFile`.

    Parameters
    ----------
    storage : McapWriter
        Just opened (its header written, nothing else).

    """

    def __init__(self, storage: McapWriter):
        """Move the writer onto a :class:`PreallocatedFile`."""
        self.storage = storage
        old = storage.bio
        old.flush()
        offset = old.tell()
        old.close()
        self.file = PreallocatedFile(storage.path, offset)
        storage.bio = self.file
        self._saved = None
        self._snapshot()

    def _snapshot(self) -> None:
        s = self.storage
        self._saved = (dict(s.channel_stats), s.message_start_time, s.message_end_time,
                       len(s.chunks))

    def rollback(self) -> None:
        """Forget the messages since the last commit (the summary then covers the commits)."""
        s = self.storage
        stats, start, end, n_chunks = self._saved
        for cid in s.channel_stats:
            s.channel_stats[cid] = stats.get(cid, 0)
        s.message_start_time, s.message_end_time = start, end
        del s.chunks[n_chunks:]
        s.chunk = PendingChunk(2 ** 63 - 1, 0, BytesIO(), defaultdict(list))
        self.file.discard()

    def summary_bound(self, metadata_bytes: int) -> int:
        """
        Return a bound of the bytes the summary and footer take, in bytes.

        One more chunk index than the chunks so far (the next commit's), the schemas and
        channels, the statistics, the ``rosbag2`` metadata record (``metadata_bytes``: the
        serialized metadata's bound), the summary offsets, the footer and the magic.
        """
        s = self.storage
        n_channels = len(s.channels)
        schemas = sum(32 + len(x.name.encode()) + len(x.encoding) + len(x.data.encode())
                      for x in s.schemas)
        channels = sum(32 + len(x.topic.encode()) + len(x.message_encoding)
                       + len(x.metadata) for x in s.channels)
        chunk_indexes = (len(s.chunks) + 1) * (96 + 10 * n_channels)
        statistics = 64 + 10 * n_channels
        return 512 + metadata_bytes + schemas + channels + chunk_indexes + statistics

    def reserve(self, room: int) -> None:
        """Allocate ``room`` bytes beyond the data written so far (see :meth:`commit`)."""
        self.file.reserve(self.file.tell() + room)

    def pending(self) -> bool:
        """Return True if messages (or schemas, channels) wait for the next commit."""
        return bool(self.storage.chunk.bio.tell() or self.file.tell()
                    > self.file.committed_bytes)

    def commit(self, room: int) -> None:
        """
        Write the pending chunk, ``room`` bytes (the summary's bound) allocated beyond it.

        Raises
        ------
        OSError
            The chunk is not in the file (:meth:`rollback` has been called).

        """
        s = self.storage
        try:
            if s.chunk.bio.tell():
                s.close_chunk()
            self.file.commit(room)
        except BaseException:
            self.rollback()
            raise
        self._snapshot()

    def finish(self, version: int, serialized_metadata: str) -> Optional[str]:
        """
        Write the summary and footer after the last commit; return a note if it fell back.

        The pending chunk must have been committed or rolled back.  If the summary cannot be
        written, a bare footer (no summary: readers scan the chunks) goes in its place and
        the note says so.

        Raises
        ------
        OSError
            If not even the bare footer could be written.

        """
        try:
            self.storage.close(version, serialized_metadata)
            return None
        except OSError as err:
            self.file.discard()
            rec = BytesIO()
            rec.write((0).to_bytes(4, 'little'))
            write_record(self.file, 0x0F, rec)                 # data end
            rec = BytesIO()
            write_uint64(rec, 0)                               # no summary
            write_uint64(rec, 0)
            rec.write((0).to_bytes(4, 'little'))
            write_record(self.file, 0x02, rec)                 # footer
            self.file.write(b'\x89MCAP\x30\r\n')
            self.file.close()
            return (f'summary not written ({type(err).__name__}: {err}); a footer without '
                    'summary instead (readers scan the chunks)')

    def abort(self) -> None:
        """Close the file without summary, cut at its last commit."""
        self.file.abandon()


# ---------------------------------------------------------------------------- sqlite3
class SqliteCommits:
    """
    Commits of a rosbags :class:`Sqlite3Writer`: one transaction each.

    Parameters
    ----------
    storage : Sqlite3Writer
        Just opened (its schema created).
    ros_distro : str
        Written into the ``schema`` table (rosbags writes its own name).

    """

    def __init__(self, storage: Sqlite3Writer, ros_distro: str):
        """Set rosbag2's write pragmas; record the distro."""
        self.storage = storage
        conn = storage.conn
        conn.commit()
        conn.execute('PRAGMA journal_mode = MEMORY')
        conn.execute('PRAGMA synchronous = OFF')
        conn.execute('UPDATE schema SET ros_distro = ?', (ros_distro,))
        self._row: Optional[int] = None

    def hold_metadata(self, version: int, placeholder: str) -> None:
        """Insert (or resize) the ``metadata`` row with its padded placeholder; commit."""
        conn = self.storage.conn
        if self._row is None:
            cur = conn.execute('INSERT INTO metadata(metadata_version, metadata) VALUES(?, ?)',
                               (version, placeholder))
            self._row = cur.lastrowid
        else:
            conn.execute('UPDATE metadata SET metadata_version = ?, metadata = ? WHERE id = ?',
                         (version, placeholder, self._row))
        self.commit(0)

    def rollback(self) -> None:
        """Roll the open transaction back (SQLite may have done it already)."""
        try:
            self.storage.conn.rollback()
        except sqlite3.Error:
            pass

    def pending(self) -> bool:
        """Return True if a transaction is open."""
        return self.storage.conn.in_transaction

    def reserve(self, room: int) -> None:
        """Do nothing: the metadata row is the room the end needs (:meth:`hold_metadata`)."""

    def commit(self, room: int) -> None:
        """
        Commit the open transaction (``room`` is not used).

        Raises
        ------
        sqlite3.Error
            Rolled back (:meth:`rollback`).

        """
        try:
            self.storage.conn.commit()
        except BaseException:
            self.rollback()
            raise

    def finish(self, version: int, serialized_metadata: str) -> Optional[str]:
        """Update the metadata row in place, commit and close; return None."""
        conn = self.storage.conn
        conn.execute('UPDATE metadata SET metadata_version = ?, metadata = ? WHERE id = ?',
                     (version, serialized_metadata, self._row))
        conn.commit()
        try:
            conn.execute('PRAGMA optimize')
        except sqlite3.Error:            # an optimisation only: a full disk may refuse it
            pass
        conn.close()
        return None

    def abort(self) -> None:
        """Roll back and close."""
        self.storage.abort()


def commits_for(storage, ros_distro: str):
    """Return :class:`McapCommits` or :class:`SqliteCommits` for a just opened storage."""
    if isinstance(storage, McapWriter):
        return McapCommits(storage)
    if isinstance(storage, Sqlite3Writer):
        return SqliteCommits(storage, ros_distro)
    raise TypeError(f'no commits for {type(storage).__name__}')


__all__ = ['ALLOCATE_AHEAD_BYTES', 'allocate', 'COMMIT_BYTES', 'commits_for',
           'CUSTOM_DATA_ROOM_BYTES', 'CUSTOM_DATA_ROOM_PER_TOPIC_BYTES', 'dump_yaml',
           'drop_metadata_yaml', 'finish_metadata_yaml', 'hold_metadata_yaml',
           'McapCommits', 'metadata_bound', 'metadata_info', 'metadata_texts', 'padded',
           'PreallocatedFile', 'RESERVED_METADATA', 'SqliteCommits']
