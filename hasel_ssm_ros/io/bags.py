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
Read and write rosbag2 bags (mcap or sqlite3) through rosbags, without rclpy.

A bag is a folder with ``metadata.yaml`` and storage files, or a single ``.mcap`` / ``.db3``
storage file.  Every failure is a :class:`BagError` whose message is one line naming the
problem and the path.

Reading never trusts the folder-level reader alone: rosbags (0.11.9) matches the topics of
``metadata.yaml`` to those of the storage file by QoS as well, and a bag whose two QoS records
differ (for example the rosbag2 ``talker`` test bags) then yields no messages and no error.
After reading a topic, the number of messages read is compared with the ``message_count``
recorded for it; on a mismatch the storage files are read directly, and if the counts still
differ the bag is refused, naming both counts.

Bags are written as Jazzy's rosbag2 writes them: metadata version 9, ``ros_distro: jazzy``
(``metadata.yaml`` and, in mcap, the ``rosbag2`` metadata record), each topic's RIHS01 type
hash in ``metadata.yaml`` (``type_description_hash``) and, in mcap, in its channel's metadata
(``topic_type_hash``).

Messages are typestore objects of :func:`typestore` (ROS 2 Jazzy types plus the package's
messages of ``hasel_ssm_interfaces``, registered from ``msg_defs/msg/*.msg``; the
``ControllerState`` also under its pre-interfaces name ``hasel_ssm_ros/msg/ControllerState``,
so older bags still read).  Bags written before the typed messages hold the control-path
topics as ``sensor_msgs/msg/JointState``: :func:`read_muscle_commands` and
:func:`read_topic_series` (``reference``, ``feedforward``, ``feedback``, ``excitation``) read
either layout into the same arrays.

Bags of the package's ``recorder`` carry its loss record (per topic: samples received, and
lost as counted from message-lost events and sequence gaps, :mod:`hasel_ssm_ros.io.loss`) in
``metadata.yaml``'s ``custom_data`` (a map of strings, as rosbag2 reads it);
:func:`read_loss_record` reads it and :func:`require_no_loss` refuses a bag that lost
samples, for analyses that take differences between consecutive messages.
"""

from __future__ import annotations

from dataclasses import dataclass
import functools
from io import BytesIO
from pathlib import Path, PurePath
import re
import struct
from types import TracebackType
from typing import Any, NamedTuple, Optional, Sequence

from hasel_ssm_ros.interfaces import (BadMessage, CONTROLLER_STATE_TYPE, encode_muscles,
                                      interface_type, joint_state_fields, JOINT_STATE_TYPE,
                                      LEGACY_CONTROLLER_STATE_TYPE, legacy_fields,
                                      legacy_muscle_arrays, MESSAGE_NAMES, MUSCLE_COMMAND_TYPE,
                                      ns_to_stamp, NUMERIC_FIELDS, topic_type)
from hasel_ssm_ros.io import bag_storage
from hasel_ssm_ros.io.files import package_file, PathLike
from hasel_ssm_ros.io.loss import decode_loss_record, LOSS_RECORD_KEY, WRITE_FAILURE_KEY
import numpy as np
from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                QosReliability, QosTime)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import Channel, McapWriter, write_channel, write_string
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
import yaml

STORAGE_SUFFIXES = {'.mcap': 'mcap', '.db3': 'sqlite3'}
"""Storage-file suffixes accepted as a bag path, with their storage plugin."""
STORAGES = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}
"""Storage plugins :class:`BagWriter` writes."""
BAG_VERSION = 9
"""Metadata version written (what Jazzy's ``ros2 bag record`` writes)."""
ROS_DISTRO = 'jazzy'
"""``ros_distro`` written into ``metadata.yaml`` and the mcap file's ``rosbag2`` metadata."""

_INFINITE = QosTime(sec=9223372036, nsec=854775807)
DEFAULT_QOS = Qos(history=QosHistory.KEEP_LAST, depth=10, reliability=QosReliability.RELIABLE,
                  durability=QosDurability.VOLATILE, deadline=_INFINITE, lifespan=_INFINITE,
                  liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=_INFINITE,
                  avoid_ros_namespace_conventions=False)
"""Offered QoS recorded for every topic :class:`BagWriter` adds (rclpy's default, depth 10)."""


class BagError(ValueError):
    """A bag could not be read or written; the message is one line naming problem and path."""


def seconds_text(ns: int) -> str:
    """Return a time in ns as exact decimal seconds (``1798163377.756976537``)."""
    ns = int(ns)
    sign = '-' if ns < 0 else ''
    return f'{sign}{abs(ns) // 1_000_000_000}.{abs(ns) % 1_000_000_000:09d}'


def _one_line(err: BaseException) -> str:
    """Return an exception as one line: its message with whitespace runs collapsed."""
    text = ' '.join(str(err).split())
    return f'{type(err).__name__}: {text}' if text else type(err).__name__


# ---------------------------------------------------------------------------- typestore
def msg_path(name: str = 'ControllerState') -> Path:
    """
    Return the path of ``msg_defs/msg/<name>.msg``.

    Parameters
    ----------
    name : str, optional
        One of :data:`~hasel_ssm_ros.interfaces.MESSAGE_NAMES`.

    Returns
    -------
    pathlib.Path
        The first existing candidate: the source tree, then the install prefix's
        ``share/hasel_ssm_ros/msg_defs/msg``, then the ament index.

    Raises
    ------
    BagError
        If none exists (naming the places searched).

    """
    try:
        return package_file(f'msg_defs/msg/{name}.msg')
    except FileNotFoundError as exc:
        raise BagError(str(exc)) from None


def controller_state_msg_path() -> Path:
    """Return the path of ``msg_defs/msg/ControllerState.msg`` (:func:`msg_path`)."""
    return msg_path('ControllerState')


@functools.lru_cache(maxsize=1)
def typestore():
    """
    Return the package's cached typestore.

    Returns
    -------
    rosbags.typesys.store.Typestore
        ROS 2 Jazzy's types with every message of ``hasel_ssm_interfaces`` registered
        (and ``ControllerState`` under its legacy name ``hasel_ssm_ros/msg/ControllerState``).

    Raises
    ------
    BagError
        If a message definition cannot be found or parsed.

    """
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name in MESSAGE_NAMES:
        path = msg_path(name)
        text = path.read_text(encoding='utf-8')
        try:
            types.update(get_types_from_msg(text, interface_type(name)))
            if name == 'ControllerState':
                types.update(get_types_from_msg(text, LEGACY_CONTROLLER_STATE_TYPE))
        except Exception as err:  # noqa: B902  (rosbags raises several types on a bad .msg)
            raise BagError(f'cannot register {interface_type(name)} from {path}: '
                           f'{_one_line(err)}') from None
    store.register(types)
    return store


# ---------------------------------------------------------------------------- reading
@dataclass(frozen=True)
class _Topic:
    """Raw messages of one topic, as read and checked against the recorded count."""

    name: str
    msgtype: str
    log_ns: list
    raw: list


def _bag_path(path: PathLike) -> Path:
    """Return ``path`` as a readable bag path (folder or storage file), or refuse it."""
    p = Path(path)
    if not p.exists():
        raise BagError(f'bag {p}: no such file or folder')
    if p.is_file() and p.name == 'metadata.yaml':
        p = p.parent
    if p.is_dir():
        if not (p / 'metadata.yaml').is_file():
            raise BagError(f'bag {p}: not a rosbag2 bag (the folder has no metadata.yaml)')
    elif p.suffix not in STORAGE_SUFFIXES:
        raise BagError(f'bag {p}: not a rosbag2 bag (expected a folder with metadata.yaml or a '
                       f'{" / ".join(STORAGE_SUFFIXES)} storage file)')
    return p


def _metadata(bag: Path) -> dict:
    """Return ``rosbag2_bagfile_information`` of a bag folder (refuse bad YAML)."""
    meta = bag / 'metadata.yaml'
    try:
        info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
        info['relative_file_paths'] = [PurePath(str(x)).name
                                       for x in info['relative_file_paths']]
    except Exception as err:  # noqa: B902  (unreadable or malformed metadata)
        raise BagError(f'bag {bag}: metadata.yaml is unreadable or malformed '
                       f'({_one_line(err)})') from None
    return info


def _storage_files(bag: Path) -> list[Path]:
    """Return the storage files ``metadata.yaml`` of a bag folder lists."""
    return [bag / name for name in _metadata(bag)['relative_file_paths']]


def _check_sqlite_size(path: Path, bag: Path) -> None:
    """
    Refuse a ``.db3`` shorter than the size its SQLite header records (a truncated copy).

    SQLite opened read-only and immutable reads a truncated file without complaint as long
    as the queries touch no missing page, so a cut-off bag could otherwise lose messages
    silently wherever the recorded count is itself stored in the cut-off part.
    """
    try:
        with path.open('rb') as fh:
            head = fh.read(100)
        size = path.stat().st_size
    except OSError as err:
        raise BagError(f'bag {bag}: cannot read storage file {path.name}: '
                       f'{_one_line(err)}') from None
    if len(head) < 100 or not head.startswith(b'SQLite format 3\0'):
        raise BagError(f'bag {bag}: storage file {path.name} is not an SQLite database '
                       '(truncated or corrupt?)')
    page_size = int.from_bytes(head[16:18], 'big')
    page_size = 65536 if page_size == 1 else page_size
    pages = int.from_bytes(head[28:32], 'big')
    header_valid = head[24:28] == head[92:96]
    if header_valid and size < page_size * pages:
        raise BagError(f'bag {bag}: storage file {path.name} is truncated ({size} bytes, its '
                       f'header records {page_size * pages})')


def _check_storage(bag: Path) -> None:
    """Refuse malformed metadata and run the cheap integrity checks on the storage files."""
    for file in _storage_files(bag) if bag.is_dir() else [bag]:
        if file.suffix == '.db3' and file.is_file():
            _check_sqlite_size(file, bag)


def _topic_names(topic: str) -> tuple[str, ...]:
    """Return the recorded names a requested topic may have (``x`` also matches ``/x``)."""
    return (topic,) if topic.startswith('/') else (topic, '/' + topic)


def _list_topics(reader: Reader) -> str:
    """Return the topics of an open reader as ``name (type), ...``."""
    types: dict = {}
    for conn in reader.connections:
        types.setdefault(conn.topic, set()).add(conn.msgtype)
    if not types:
        return 'none'
    return ', '.join(f'{name} ({"|".join(sorted(t))})' for name, t in sorted(types.items()))


def _read_storage(path: Path, bag: Path, topic: str, msgtype: str,
                  log_ns: list, raw: list) -> None:
    """Append the messages of ``topic`` in one storage file, opened directly."""
    try:
        with Reader(path) as reader:
            conns = [c for c in reader.connections if c.topic == topic and c.msgtype == msgtype]
            if conns:
                for _, stamp, data in reader.messages(connections=conns):
                    log_ns.append(stamp)
                    raw.append(bytes(data))
    except Exception as err:  # noqa: B902  (rosbags, apsw, struct, OS errors on bad files)
        raise BagError(f'bag {bag}: cannot read storage file {path.name} '
                       f'(truncated or corrupt?): {_one_line(err)}') from None


def _read_topic(path: PathLike, topic: str, msgtype: Optional[str] = None,
                allow_empty: bool = False) -> _Topic:
    """
    Read the raw messages of one topic, checked against the recorded message count.

    Parameters
    ----------
    path : str or pathlib.Path
        Bag folder, its ``metadata.yaml`` or a storage file.
    topic : str
        Topic name; a relative name ``x`` also matches the recorded ``/x``.
    msgtype : str, optional
        Required message type.
    allow_empty : bool
        Return an empty topic (and accept an empty bag) instead of refusing it.

    Raises
    ------
    BagError
        On every problem (see :func:`read_joint_states`).

    """
    bag = _bag_path(path)
    _check_storage(bag)
    log_ns: list = []
    raw: list = []
    try:
        with Reader(bag) as reader:
            total = reader.message_count
            names = _topic_names(topic)
            conns = [c for c in reader.connections if c.topic in names]
            if not conns and total == 0 and not allow_empty:
                raise BagError(f'bag {bag}: the bag is empty (0 messages)')
            if not conns:
                raise BagError(f'bag {bag}: no topic {topic!r}; the bag has '
                               f'{_list_topics(reader)}')
            name = conns[0].topic
            conns = [c for c in conns if c.topic == name]
            types = sorted({c.msgtype for c in conns})
            if len(types) > 1:
                raise BagError(f'bag {bag}: topic {name} was recorded with several types '
                               f'({", ".join(types)})')
            if msgtype is not None and types != [msgtype]:
                raise BagError(f'bag {bag}: topic {name} is {types[0]}, not {msgtype}')
            if total == 0 and not allow_empty:
                raise BagError(f'bag {bag}: the bag is empty (0 messages)')
            found = types[0]
            expected = sum(c.msgcount for c in conns)
            if expected == 0 and not allow_empty:
                raise BagError(f'bag {bag}: topic {name} ({found}) has no messages')
            for _, stamp, data in reader.messages(connections=conns):
                log_ns.append(stamp)
                raw.append(bytes(data))
    except BagError:
        raise
    except Exception as err:  # noqa: B902  (rosbags, apsw, struct, OS errors on bad files)
        raise BagError(f'bag {bag}: cannot read (truncated or corrupt?): '
                       f'{_one_line(err)}') from None
    if len(raw) != expected and bag.is_dir():
        # The trap: the folder reader drops connections whose QoS differs between
        # metadata.yaml and the storage file.  Read the storage files themselves.
        first = len(raw)
        log_ns, raw = [], []
        compression = str(_metadata(bag).get('compression_mode') or 'none').lower()
        for file in _storage_files(bag):
            if file.suffix not in STORAGE_SUFFIXES or compression != 'none':
                raise BagError(f'bag {bag}: read {first} messages of {name} but metadata.yaml '
                               f'records {expected}, and the compressed storage file '
                               f'{file.name} cannot be read directly')
            _read_storage(file, bag, name, found, log_ns, raw)
    if len(raw) != expected:
        raise BagError(f'bag {bag}: read {len(raw)} messages of {name} but the bag records '
                       f'{expected} (truncated storage or edited metadata?)')
    return _Topic(name, found, log_ns, raw)


def count_messages(path: PathLike, topic: str) -> int:
    """
    Return the number of messages of a topic, read and checked against the recorded count.

    Unlike ``message_count`` in ``metadata.yaml`` this counts what can actually be read: the
    messages are read (through the storage files if the folder reader yields fewer, see the
    module docstring) and the bag is refused if the counts still differ.

    Parameters
    ----------
    path : str or pathlib.Path
        Bag folder, its ``metadata.yaml`` or a ``.mcap`` / ``.db3`` storage file.
    topic : str
        Topic name (``x`` also matches ``/x``); any message type.

    Returns
    -------
    int
        Messages read (0 for a topic that was recorded without messages).

    Raises
    ------
    BagError
        If the bag cannot be read, the topic is missing or the counts disagree.

    """
    return len(_read_topic(path, topic, allow_empty=True).raw)


def _decode(bag: Path, data: _Topic) -> list[tuple[int, Any]]:
    """Deserialise the raw messages of a topic."""
    store = typestore()
    out = []
    for i, (stamp, raw) in enumerate(zip(data.log_ns, data.raw)):
        try:
            out.append((stamp, store.deserialize_cdr(raw, data.msgtype)))
        except Exception as err:  # noqa: B902  (unknown type, corrupt payload)
            raise BagError(f'bag {bag}: message {i} of {data.name} ({data.msgtype}) cannot be '
                           f'deserialised: {_one_line(err)}') from None
    return out


def read_messages(path: PathLike, topic: str,
                  msgtype: Optional[str] = None) -> list[tuple[int, Any]]:
    """
    Read and deserialise every message of a topic.

    Parameters
    ----------
    path : str or pathlib.Path
        Bag folder, its ``metadata.yaml`` or a ``.mcap`` / ``.db3`` storage file.
    topic : str
        Topic name (``x`` also matches ``/x``).
    msgtype : str, optional
        Required message type (for example ``hasel_ssm_ros/msg/ControllerState``); any type
        if omitted.

    Returns
    -------
    list of (int, object)
        ``(log time in ns, typestore message)`` in storage order.

    Raises
    ------
    BagError
        As :func:`read_joint_states`, or if a message cannot be deserialised.

    """
    bag = _bag_path(path)
    return _decode(bag, _read_topic(bag, topic, msgtype))


def bag_duration_s(path: PathLike) -> float:
    """
    Return a bag's duration in s: its last log time minus its first, as the bag records it.

    Parameters
    ----------
    path : str or pathlib.Path
        Bag folder, its ``metadata.yaml`` or a storage file.

    Raises
    ------
    BagError
        If the bag cannot be read.

    """
    bag = _bag_path(path)
    try:
        with Reader(bag) as reader:
            return reader.duration * 1e-9 if reader.message_count else 0.0
    except Exception as err:  # noqa: B902  (rosbags, apsw, OS errors on bad files)
        raise BagError(f'bag {bag}: cannot read (truncated or corrupt?): '
                       f'{_one_line(err)}') from None


def read_custom_data(path: PathLike) -> dict:
    """
    Return the ``custom_data`` of a bag folder's ``metadata.yaml`` (metadata version >= 6).

    Parameters
    ----------
    path : str or pathlib.Path
        Bag folder or its ``metadata.yaml``; a bare storage file has no metadata: ``{}``.

    Returns
    -------
    dict
        Key -> value, both str (empty if the bag has none, ``custom_data: ~``).

    Raises
    ------
    BagError
        If the bag cannot be read or ``custom_data`` is not a map of strings.

    """
    bag = _bag_path(path)
    if not bag.is_dir():
        return {}
    custom = _metadata(bag).get('custom_data')
    if custom is None:
        return {}
    if not isinstance(custom, dict) or not all(isinstance(k, str) and isinstance(v, str)
                                               for k, v in custom.items()):
        raise BagError(f'bag {bag}: custom_data in metadata.yaml is not a map of strings')
    return dict(custom)


def read_loss_record(path: PathLike) -> Optional[dict]:
    """
    Return the recorder's loss record of a bag, or None if the bag has none.

    Parameters
    ----------
    path : str or pathlib.Path
        Bag folder or its ``metadata.yaml``.

    Returns
    -------
    dict or None
        Topic name -> ``{'received', 'lost', 'message_lost', 'sequence_gaps',
        'publishers_max', 'publication_runs', 'unnumbered', 'exact', 'not_written',
        'first_not_written_ns'}`` (see :mod:`hasel_ssm_ros.io.loss`; the last two 0 and
        None in the bags of older recorders); None for a bag written by something else
        (``ros2 bag record``, an older recorder) or a bare storage file.

    Raises
    ------
    BagError
        If the bag cannot be read or its loss record is malformed.

    """
    bag = _bag_path(path)
    text = read_custom_data(bag).get(LOSS_RECORD_KEY)
    if text is None:
        return None
    try:
        return decode_loss_record(text)
    except ValueError as err:
        raise BagError(f'bag {bag}: {err}') from None


def read_write_failure(path: PathLike) -> Optional[str]:
    """
    Return the write error that stopped the recorder of a bag (one line), or None.

    A bag the ``recorder`` finished after a write error (a full disk) holds every sample
    received up to the error; its loss record says, per topic, how many were not written
    and from when (``not_written``, ``first_not_written_ns``: :func:`read_loss_record`).

    Raises
    ------
    BagError
        If the bag cannot be read.

    """
    return read_custom_data(path).get(WRITE_FAILURE_KEY)


def require_no_loss(path: PathLike, topics: Sequence[str]) -> dict:
    """
    Refuse a bag whose recorder lost samples of the given topics; return their loss records.

    Call it before taking differences between consecutive messages (a lost sample turns two
    steps into one).

    Parameters
    ----------
    path : str or pathlib.Path
        Bag folder or its ``metadata.yaml``.
    topics : sequence of str
        Topic names (``x`` also matches ``/x``).

    Returns
    -------
    dict
        Recorded topic name -> its loss record (``lost`` 0 in each).

    Raises
    ------
    BagError
        If the bag has no loss record, a topic is not in it, or a topic lost samples (naming
        the topic and the counts).

    """
    bag = _bag_path(path)
    record = read_loss_record(bag)
    if record is None:
        raise BagError(f'bag {bag}: no loss record (not written by the hasel_ssm_ros '
                       'recorder?), so gaps cannot be ruled out')
    out = {}
    for topic in topics:
        name = next((n for n in _topic_names(topic) if n in record), None)
        if name is None:
            raise BagError(f'bag {bag}: the loss record has no topic {topic!r} (it has '
                           f'{", ".join(sorted(record)) or "none"})')
        rec = record[name]
        if rec['lost']:
            raise BagError(f'bag {bag}: the recorder lost {rec["lost"]} samples of {name} '
                           f'({rec["message_lost"]} message-lost events, '
                           f'{rec["sequence_gaps"]} in sequence gaps, {rec["received"]} '
                           'received)')
        out[name] = rec
    return out


@dataclass(frozen=True)
class JointSeries:
    """
    The messages of one ``sensor_msgs/msg/JointState`` topic as arrays.

    Attributes
    ----------
    topic : str
        Topic name as recorded.
    stamp_ns : numpy.ndarray of int64, shape (N,)
        ``header.stamp`` of each message in ns.
    recv_ns : numpy.ndarray of int64, shape (N,)
        Bag log time (reception by the recorder) of each message in ns.
    name : list of str
        Joint names (the same in every message), or ``[joint_name]`` if one was selected.
    position, velocity, effort : numpy.ndarray of float, shape (N, len(name)) or (N, 0)
        One row per message; a field left empty in every message has zero columns.

    """

    topic: str
    stamp_ns: np.ndarray
    recv_ns: np.ndarray
    name: list
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def __len__(self) -> int:
        """Return the number of messages."""
        return int(self.stamp_ns.size)


def _field_matrix(where: str, field: str, rows: list,
                  joint_name: Optional[str]) -> np.ndarray:
    """
    Stack one JointState field into (N, width) or (N, 0); refuse ragged messages.

    ``rows`` holds ``(names, values)`` per message; ``joint_name`` selects that joint's
    column (found per message), None keeps all columns.
    """
    if all(len(values) == 0 for _, values in rows):
        return np.empty((len(rows), 0))
    for i, (names, values) in enumerate(rows):
        if len(values) != len(names):
            raise BagError(f'{where}: message {i} has {len(values)} {field} entries for '
                           f'{len(names)} names (a field must be empty in every message or '
                           'have one entry per name)')
    if joint_name is None:
        return np.array([np.asarray(values, dtype=float) for _, values in rows], dtype=float)
    return np.array([[float(values[names.index(joint_name)])] for names, values in rows])


def read_joint_states(path: PathLike, topic: str,
                      joint_name: Optional[str] = None) -> JointSeries:
    """
    Read a ``sensor_msgs/msg/JointState`` topic of a bag into arrays.

    Parameters
    ----------
    path : str or pathlib.Path
        Bag folder (mcap or sqlite3, metadata version 4..9), its ``metadata.yaml``, or a
        ``.mcap`` / ``.db3`` storage file.
    topic : str
        Topic name; a relative name (``joint_states``) also matches the recorded
        ``/joint_states``.
    joint_name : str, optional
        Keep only this joint's column (it must be in every message's ``name``; the messages
        may name other joints too).  Without it, every message must have the same ``name``.

    Returns
    -------
    JointSeries
        Stamps, log times, names and the position / velocity / effort matrices.

    Raises
    ------
    BagError
        One line naming the problem and the path: the path does not exist; it is not a bag;
        the bag is empty; the topic is missing (listing the topics there with their types) or
        of another type; a storage file is truncated or corrupt; the messages read differ in
        number from the recorded ``message_count`` even when read from the storage files;
        names that differ between messages, a missing ``joint_name``, ragged fields.

    """
    bag = _bag_path(path)
    data = _read_topic(bag, topic, JOINT_STATE_TYPE)
    msgs = _decode(bag, data)
    where = f'bag {bag}: topic {data.name}'
    names = [list(m.name) for _, m in msgs]
    if joint_name is None:
        bad = next((i for i, n in enumerate(names) if n != names[0]), None)
        if bad is not None:
            raise BagError(f'{where}: message {bad} names {names[bad]} but message 0 names '
                           f'{names[0]} (select one joint with joint_name)')
        name = names[0]
    else:
        bad = next((i for i, n in enumerate(names) if joint_name not in n), None)
        if bad is not None:
            raise BagError(f'{where}: joint {joint_name!r} is not in message {bad} (names '
                           f'{names[bad]})')
        name = [joint_name]
    fields = {f: _field_matrix(where, f, [(n, getattr(m, f)) for n, (_, m) in
                                          zip(names, msgs)], joint_name)
              for f in ('position', 'velocity', 'effort')}
    stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                       for _, m in msgs], dtype=np.int64)
    recv = np.array([t for t, _ in msgs], dtype=np.int64)
    return JointSeries(data.name, stamps, recv, name, fields['position'], fields['velocity'],
                       fields['effort'])


def read_muscle_commands(path: PathLike, topic: str) -> JointSeries:
    """
    Read a ``muscle_request`` / ``muscle_command`` topic of a bag into arrays.

    Reads the typed ``hasel_ssm_interfaces/msg/MuscleCommand`` and the layout of bags
    written before it (``sensor_msgs/msg/JointState``: effort the voltages, position the
    clutch outputs 0 / 1, velocity the ramp gains).

    Returns
    -------
    JointSeries
        With ``effort`` the voltages in V, ``position`` the clutch states (1.0 engaged,
        0.0 released; no columns for a single muscle) and ``velocity`` the ramp gains.

    Raises
    ------
    BagError
        What :func:`read_joint_states` refuses; a topic of another type; names that differ
        between messages; arrays of other lengths than the names (clutch and ramp gains may
        be empty); legacy clutch outputs other than 0 or 1.

    """
    bag = _bag_path(path)
    data = _read_topic(bag, topic)
    if data.msgtype == JOINT_STATE_TYPE:
        series = read_joint_states(bag, topic)
        try:
            legacy_muscle_arrays(series.position.ravel(), (), ())
        except BadMessage as exc:
            raise BagError(f'bag {bag}: topic {data.name}: {exc}') from None
        return series
    if data.msgtype != MUSCLE_COMMAND_TYPE:
        raise BagError(f'bag {bag}: topic {data.name} is {data.msgtype}, not '
                       f'{MUSCLE_COMMAND_TYPE} (or {JOINT_STATE_TYPE} of older bags)')
    msgs = _decode(bag, data)
    where = f'bag {bag}: topic {data.name}'
    names = [list(m.name) for _, m in msgs]
    bad = next((i for i, n in enumerate(names) if n != names[0]), None)
    if bad is not None:
        raise BagError(f'{where}: message {bad} names {names[bad]} but message 0 names '
                       f'{names[0]}')
    fields = {key: _field_matrix(where, key, [(n, np.asarray(getattr(m, attr), dtype=float))
                                              for n, (_, m) in zip(names, msgs)], None)
              for key, attr in (('position', 'clutch_engaged'), ('velocity', 'ramp_gain'),
                                ('effort', 'voltage_v'))}
    stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                       for _, m in msgs], dtype=np.int64)
    recv = np.array([t for t, _ in msgs], dtype=np.int64)
    return JointSeries(data.name, stamps, recv, names[0], fields['position'],
                       fields['velocity'], fields['effort'])


@dataclass(frozen=True)
class TopicSeries:
    """
    The messages of one typed single-joint topic as arrays, by the message's field names.

    The topics ``reference``, ``feedforward``, ``feedback`` and ``excitation``
    (:func:`read_topic_series`).

    Attributes
    ----------
    topic : str
        Topic name as recorded.
    msgtype : str
        Its type as recorded: the typed message, or ``sensor_msgs/msg/JointState`` in a bag
        of the old layout.
    joint_name : str
        The joint the messages name (the same in every message).
    stamp_ns, recv_ns : numpy.ndarray of int64, shape (N,)
        ``header.stamp`` and the bag's log time (reception) of each message in ns.
    fields : dict
        Field name -> numpy.ndarray of float, shape (N,):
        :data:`~hasel_ssm_ros.interfaces.NUMERIC_FIELDS` of the topic (old layout: read by
        :func:`~hasel_ssm_ros.interfaces.legacy_fields`).

    """

    topic: str
    msgtype: str
    joint_name: str
    stamp_ns: np.ndarray
    recv_ns: np.ndarray
    fields: dict

    def __len__(self) -> int:
        """Return the number of messages."""
        return int(self.stamp_ns.size)


def read_topic_series(path: PathLike, topic: str) -> TopicSeries:
    """
    Read a ``reference``, ``feedforward``, ``feedback`` or ``excitation`` topic into arrays.

    Reads the typed message (``JointReference``, ``FeedforwardState``, ``FeedbackState``,
    ``Excitation``; the topic is known by its last name component) and the
    ``sensor_msgs/msg/JointState`` layout of bags written before them
    (:func:`~hasel_ssm_ros.interfaces.legacy_fields`: a reference without velocity has rate
    0, an old feedback no error, NaN).

    Raises
    ------
    BagError
        What :func:`read_joint_states` refuses; a topic that is not one of these four, or
        of another type; messages that name different joints; an old-layout message whose
        arrays do not fit its topic's layout (naming the message).

    """
    bag = _bag_path(path)
    base = topic.rsplit('/', 1)[-1]
    if base not in NUMERIC_FIELDS:
        raise BagError(f'bag {bag}: topic {topic} is not one of {list(NUMERIC_FIELDS)}')
    data = _read_topic(bag, topic)
    want = topic_type(base)
    if data.msgtype not in (want, JOINT_STATE_TYPE):
        raise BagError(f'bag {bag}: topic {data.name} is {data.msgtype}, not {want} (or '
                       f'{JOINT_STATE_TYPE} of older bags)')
    msgs = _decode(bag, data)
    where = f'bag {bag}: topic {data.name}'
    rows, names = [], []
    for i, (_, m) in enumerate(msgs):
        if data.msgtype == want:
            names.append(str(m.joint_name))
            rows.append([float(getattr(m, f)) for f in NUMERIC_FIELDS[base]])
            continue
        names.append(str(m.name[0]) if len(m.name) == 1 else repr(list(m.name)))
        try:
            old = legacy_fields(base, m.position, m.velocity, m.effort)
        except BadMessage as exc:
            raise BagError(f'{where}: message {i}: {exc}') from None
        rows.append([old[f] for f in NUMERIC_FIELDS[base]])
    bad = next((i for i, n in enumerate(names) if n != names[0]), None)
    if bad is not None:
        raise BagError(f'{where}: message {bad} names {names[bad]!r} but message 0 names '
                       f'{names[0]!r}')
    values = np.array(rows, dtype=float).reshape(len(rows), len(NUMERIC_FIELDS[base]))
    stamps = np.array([m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                       for _, m in msgs], dtype=np.int64)
    recv = np.array([t for t, _ in msgs], dtype=np.int64)
    return TopicSeries(data.name, data.msgtype, names[0] if names else '', stamps, recv,
                       {f: values[:, k] for k, f in enumerate(NUMERIC_FIELDS[base])})


class JointStateCdr(NamedTuple):
    """Stamp and arrays of one serialised ``sensor_msgs/JointState`` (see below)."""

    stamp_ns: int
    n_names: int
    position: tuple
    velocity: tuple
    effort: tuple


def _parse_cdr(data, arrays: str, what: str):
    """
    Read ``header.stamp``, the number of ``name`` entries and the arrays after them.

    ``arrays`` spells the sequences that follow ``string[] name``: ``d`` a float64[], ``b``
    a bool[] (XCDR1, ``CDR_LE`` / ``CDR_BE``, as rmw sends it).
    """
    try:
        if len(data) < 16 or data[0] != 0 or data[1] > 1:
            raise ValueError('not XCDR1 data')
        end = '<' if data[1] else '>'
        u32 = struct.Struct(end + 'I').unpack_from
        sec, nanosec = struct.unpack_from(end + 'iI', data, 4)
        size = len(data) - 4
        off = 8 + 4 + u32(data, 12)[0]                       # frame_id (length with NUL)
        off = (off + 3) & ~3
        n_names = u32(data, 4 + off)[0]
        if n_names * 4 > size:
            raise ValueError(f'{n_names} names')
        off += 4
        for _ in range(n_names):
            off = (off + 3) & ~3
            off += 4 + u32(data, 4 + off)[0]
        found = []
        for kind in arrays:
            off = (off + 3) & ~3
            count = u32(data, 4 + off)[0]
            off += 4
            if not count:
                found.append(())
            elif kind == 'd':
                off = (off + 7) & ~7
                if off + 8 * count > size:
                    raise ValueError(f'{count} values')
                found.append(struct.unpack_from(f'{end}{count}d', data, 4 + off))
                off += 8 * count
            else:
                if off + count > size:
                    raise ValueError(f'{count} values')
                found.append(tuple(b != 0 for b in data[4 + off:4 + off + count]))
                off += count
        if off > size:
            raise ValueError('truncated')
    except (struct.error, TypeError, IndexError) as err:
        raise ValueError(f'not a serialised {what} ({_one_line(err)})') from None
    except ValueError as err:
        raise ValueError(f'not a serialised {what} ({err})') from None
    return sec * 1_000_000_000 + nanosec, n_names, found


def parse_joint_state_cdr(data) -> JointStateCdr:
    """
    Read stamp and arrays of a CDR-serialised ``sensor_msgs/JointState``, without rclpy.

    About twenty times cheaper than deserialising a message object (the recorder joins four
    topics per control sample with it and the typed parsers below).  XCDR1 (``CDR_LE`` /
    ``CDR_BE``), as rmw sends it.

    Parameters
    ----------
    data : bytes-like
        The serialised message, encapsulation header included.

    Returns
    -------
    JointStateCdr
        ``header.stamp`` in ns, the number of names, and position / velocity / effort.

    Raises
    ------
    ValueError
        If the data is truncated or not a JointState (one line).

    """
    stamp_ns, n_names, arrays = _parse_cdr(data, 'ddd', 'JointState')
    return JointStateCdr(stamp_ns, n_names, *arrays)


class MuscleCommandCdr(NamedTuple):
    """Stamp and arrays of one serialised ``hasel_ssm_interfaces/MuscleCommand``."""

    stamp_ns: int
    n_names: int
    voltage_v: tuple
    clutch_engaged: tuple
    ramp_gain: tuple


def parse_muscle_command_cdr(data) -> MuscleCommandCdr:
    """
    Read stamp and arrays of a CDR-serialised ``MuscleCommand``, without rclpy.

    As :func:`parse_joint_state_cdr`, for ``muscle_request`` / ``muscle_command``.

    Raises
    ------
    ValueError
        If the data is truncated or not a MuscleCommand (one line).

    """
    stamp_ns, n_names, arrays = _parse_cdr(data, 'dbd', 'MuscleCommand')
    return MuscleCommandCdr(stamp_ns, n_names, *arrays)


def _parse_fixed_cdr(data, n_strings: int, n_doubles: int, what: str):
    """
    Read ``header.stamp`` and the float64 fields after ``n_strings`` strings (XCDR1).

    The layout of the typed single-joint messages: the header, the strings (``joint_name``,
    ``output_unit``), then ``n_doubles`` float64 (the strings after them are not read).
    """
    try:
        if len(data) < 16 or data[0] != 0 or data[1] > 1:
            raise ValueError('not XCDR1 data')
        end = '<' if data[1] else '>'
        u32 = struct.Struct(end + 'I').unpack_from
        sec, nanosec = struct.unpack_from(end + 'iI', data, 4)
        size = len(data) - 4
        off = 8 + 4 + u32(data, 12)[0]                       # frame_id (length with NUL)
        for _ in range(n_strings):
            off = (off + 3) & ~3
            off += 4 + u32(data, 4 + off)[0]
        off = (off + 7) & ~7
        if off + 8 * n_doubles > size:
            raise ValueError('truncated')
        values = struct.unpack_from(f'{end}{n_doubles}d', data, 4 + off)
    except (struct.error, TypeError, IndexError) as err:
        raise ValueError(f'not a serialised {what} ({_one_line(err)})') from None
    except ValueError as err:
        raise ValueError(f'not a serialised {what} ({err})') from None
    return (sec * 1_000_000_000 + nanosec, *values)


class FeedforwardCdr(NamedTuple):
    """Stamp and numbers of one serialised ``hasel_ssm_interfaces/FeedforwardState``."""

    stamp_ns: int
    theta_d: float
    theta_d_dot: float
    v_ff_v: float


def parse_feedforward_cdr(data) -> FeedforwardCdr:
    """
    Read stamp, ``theta_d``, ``theta_d_dot``, ``v_ff_v`` of a serialised ``FeedforwardState``.

    As :func:`parse_joint_state_cdr` (XCDR1, without rclpy), for ``feedforward``:
    the header, the strings ``joint_name`` and ``output_unit``, then the three float64.

    Raises
    ------
    ValueError
        If the data is truncated or not a FeedforwardState (one line).

    """
    return FeedforwardCdr(*_parse_fixed_cdr(data, 2, 3, 'FeedforwardState'))


class ReferenceCdr(NamedTuple):
    """Stamp and numbers of one serialised ``hasel_ssm_interfaces/JointReference``."""

    stamp_ns: int
    position: float
    velocity: float


def parse_reference_cdr(data) -> ReferenceCdr:
    """
    Read stamp, ``position`` (theta_d) and ``velocity`` of a serialised ``JointReference``.

    As :func:`parse_feedforward_cdr`, for ``reference``: the header, ``joint_name`` and
    ``output_unit``, then the two float64.

    Raises
    ------
    ValueError
        If the data is truncated or not a JointReference (one line).

    """
    return ReferenceCdr(*_parse_fixed_cdr(data, 2, 2, 'JointReference'))


class FeedbackCdr(NamedTuple):
    """Stamp and numbers of one serialised ``hasel_ssm_interfaces/FeedbackState``."""

    stamp_ns: int
    theta_filtered: float
    error: float
    v_fb_v: float


def parse_feedback_cdr(data) -> FeedbackCdr:
    """
    Read stamp, ``theta_filtered``, ``error``, ``v_fb_v`` of a serialised ``FeedbackState``.

    As :func:`parse_feedforward_cdr`, for ``feedback``: the header, ``joint_name`` and
    ``output_unit``, then the three float64.

    Raises
    ------
    ValueError
        If the data is truncated or not a FeedbackState (one line).

    """
    return FeedbackCdr(*_parse_fixed_cdr(data, 2, 3, 'FeedbackState'))


# ---------------------------------------------------------------------------- writing
def _time(stamp_ns: int):
    """Return a ``builtin_interfaces/msg/Time`` typestore object for ``stamp_ns``."""
    sec, nanosec = ns_to_stamp(stamp_ns)
    return typestore().types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec)


def joint_state(stamp_ns: int, names: Sequence[str], position: Sequence[float] = (),
                velocity: Sequence[float] = (), effort: Sequence[float] = (),
                frame_id: str = ''):
    """
    Build a ``sensor_msgs/msg/JointState`` typestore message.

    Parameters
    ----------
    stamp_ns : int
        ``header.stamp`` in ns (>= 0).
    names : sequence of str
        ``name[]``.
    position, velocity, effort : sequence of float
        The fields; each empty or one entry per name.
    frame_id : str
        ``header.frame_id``.

    Returns
    -------
    object
        A message object for :meth:`BagWriter.write`.

    Raises
    ------
    BagError
        If a non-empty field does not have one entry per name.

    """
    fields = joint_state_fields([str(n) for n in names], position, velocity, effort)
    for key in ('position', 'velocity', 'effort'):
        size = len(fields[key])
        if size not in (0, len(names)):
            raise BagError(f'joint_state: {key} has {size} entries for {len(names)} names')
        fields[key] = np.array(fields[key], dtype=np.float64)
    types = typestore().types
    header = types['std_msgs/msg/Header'](stamp=_time(stamp_ns), frame_id=frame_id)
    return types[JOINT_STATE_TYPE](header=header, **fields)


def muscle_command(stamp_ns: int, names: Sequence[str], command, gains=(0.0, 0.0),
                   frame_id: str = ''):
    """
    Build a ``hasel_ssm_interfaces/msg/MuscleCommand`` typestore message.

    Parameters
    ----------
    stamp_ns : int
        Header stamp in ns.
    names : sequence of str
        ``muscle_names(joint_name, muscles)``.
    command : sequence
        ``(V_right_V, V_left_V, clutch_right, clutch_left)`` (a single muscle: the first).
    gains : (float, float), optional
        Ramp gains (antagonistic only).
    frame_id : str, optional
        Header frame id.

    """
    fields = encode_muscles(tuple(str(n) for n in names), command, gains)
    fields['voltage_v'] = np.array(fields['voltage_v'], dtype=np.float64)
    fields['ramp_gain'] = np.array(fields['ramp_gain'], dtype=np.float64)
    fields['clutch_engaged'] = np.array(fields['clutch_engaged'], dtype=np.bool_)
    types = typestore().types
    header = types['std_msgs/msg/Header'](stamp=_time(stamp_ns), frame_id=frame_id)
    return types[MUSCLE_COMMAND_TYPE](header=header, **fields)


def controller_state(stamp_ns: int, source_stamp_ns: int, *, theta_d_rad: float = 0.0,
                     theta_rad: float = 0.0, theta_filtered_rad: float = 0.0,
                     v_ff_v: float = 0.0, v_fb_v: float = 0.0, v_right_v: float = 0.0,
                     v_left_v: float = 0.0, clutch_right: int = 0, clutch_left: int = 0,
                     mode: str = 'ff+fb', frame_id: str = ''):
    """
    Build a ``hasel_ssm_ros/msg/ControllerState`` typestore message.

    Parameters
    ----------
    stamp_ns : int
        ``header.stamp`` (this record) in ns.
    source_stamp_ns : int
        Stamp of the joint-state sample that caused the record, in ns.
    theta_d_rad, theta_rad, theta_filtered_rad : float
        Desired, measured and EMA-filtered joint angle in rad.
    v_ff_v, v_fb_v : float
        Feedforward and feedback voltage in V.
    v_right_v, v_left_v : float
        Voltages applied to the right and left muscle in V.
    clutch_right, clutch_left : int
        Clutch outputs, 0 released or 1 engaged.
    mode : str
        Controller mode ('ff', 'fb' or 'ff+fb').
    frame_id : str
        ``header.frame_id``.

    Returns
    -------
    object
        A ``hasel_ssm_ros/msg/ControllerState`` for :meth:`BagWriter.write`.

    Raises
    ------
    BagError
        If a clutch output is not 0 or 1.

    """
    for key, value in (('clutch_right', clutch_right), ('clutch_left', clutch_left)):
        if value not in (0, 1):
            raise BagError(f'controller_state: {key} must be 0 or 1, got {value!r}')
    types = typestore().types
    header = types['std_msgs/msg/Header'](stamp=_time(stamp_ns), frame_id=frame_id)
    return types[CONTROLLER_STATE_TYPE](
        header=header, source_stamp=_time(source_stamp_ns), theta_d_rad=float(theta_d_rad),
        theta_rad=float(theta_rad), theta_filtered_rad=float(theta_filtered_rad),
        v_ff_v=float(v_ff_v), v_fb_v=float(v_fb_v), v_right_v=float(v_right_v),
        v_left_v=float(v_left_v), clutch_right=int(clutch_right), clutch_left=int(clutch_left),
        mode=str(mode))


def _with_ros_distro(metadata_yaml: str) -> str:
    """Return rosbags' metadata text with ``ros_distro: jazzy`` (rosbags writes its own name)."""
    return re.sub(r'^(\s*)ros_distro: .*$', rf'\1ros_distro: {ROS_DISTRO}', metadata_yaml,
                  count=1, flags=re.M)


def _as_rosbag2_writes_mcap(storage: McapWriter) -> None:
    """
    Make a rosbags mcap writer record what Jazzy's rosbag2 records (rosbags 0.11.9 internals).

    Each channel's metadata gets ``topic_type_hash`` (the type's RIHS01 hash) beside
    ``offered_qos_profiles``, and the ``serialized_metadata`` of the file's ``rosbag2``
    metadata record says ``ros_distro: jazzy``.
    """
    def add_connection(connection, offered_qos_profiles: str) -> None:
        meta = BytesIO()
        for key, value in (('offered_qos_profiles', offered_qos_profiles),
                           ('topic_type_hash', connection.digest)):
            write_string(meta, key)
            write_string(meta, value)
        storage.channels.append(Channel(connection.id, connection.msgtype, connection.topic,
                                        connection.ext.serialization_format, meta.getvalue()))
        storage.channel_stats[connection.id] = 0
        write_channel(storage.chunk.bio, storage.channels[-1], storage.schemas)

    close = storage.close

    def close_with_distro(version: int, metadata: str) -> None:
        close(version, _with_ros_distro(metadata))

    storage.add_connection = add_connection
    storage.close = close_with_distro


class BagWriteError(BagError):
    """
    The storage could not take a write (a full disk, an I/O error); writing has stopped.

    The bag keeps every commit before the failure and can still be finished
    (:meth:`BagWriter.close`): :attr:`BagWriter.failure` names the cause and
    :attr:`BagWriter.unwritten` what was not written, per topic.
    """


class BagWriter:
    """
    Write a new rosbag2 bag (metadata version 9, as Jazzy's ``ros2 bag record``).

    Use as a context manager; ``metadata.yaml`` is written on a clean exit, and the bag is
    aborted (left without metadata) if the block raises anything but a
    :class:`BagWriteError`, which finishes the bag before it propagates.

    Messages go to the storage file a commit at a time
    (:data:`~hasel_ssm_ros.io.bag_storage.COMMIT_BYTES` of messages: an mcap chunk, an
    sqlite3 transaction; :meth:`flush` commits earlier), and the room the bag's end needs
    (the mcap summary and footer, sqlite3's metadata row, ``metadata.yaml``) is held from
    the start (:mod:`hasel_ssm_ros.io.bag_storage`).  When a commit fails (ENOSPC or any
    write error) the write or flush that made it raises :class:`BagWriteError`, naming the
    error and what was lost; the messages since the last commit, and every one written
    after it, are not in the bag and are counted in :attr:`unwritten`; :meth:`close` then
    finishes the bag with what it holds: a storage file readers accept and a
    ``metadata.yaml`` whose counts are the file's.

    Parameters
    ----------
    path : str or pathlib.Path
        Bag folder to create; it must not exist.
    storage : str
        'mcap' or 'sqlite3'.

    Raises
    ------
    BagError
        If the path exists or the storage is unknown.

    Examples
    --------
    >>> with BagWriter(tmp / 'run') as bag:                       # doctest: +SKIP
    ...     bag.add_topic('/joint_states', JOINT_STATE_TYPE)
    ...     bag.write('/joint_states', t_ns, joint_state(t_ns, ['elbow'], [0.1]))

    """

    def __init__(self, path: PathLike, storage: str = 'mcap'):
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f'bag {self.path}: the path exists already (a bag is never '
                           'overwritten)')
        if storage not in STORAGES:
            raise BagError(f'bag {self.path}: unknown storage {storage!r} (use one of '
                           f'{", ".join(STORAGES)})')
        self.storage = storage
        self.failure: Optional[str] = None
        """None, or the write error (one line) that stopped writing."""
        self.finish_note: Optional[str] = None
        """None, or what :meth:`close` had to do differently (a summary not written)."""
        self._writer: Optional[Writer] = None
        self._commits = None
        self._connections: dict = {}
        self._committed: dict = {}
        self._pending: dict = {}
        self._pending_bytes = 0
        self._unwritten: dict = {}
        self._span = [None, None]            # log times of the committed messages
        self._pending_span = [None, None]
        self._custom: dict = {}
        self._meta_room = 0

    @property
    def counts(self) -> dict:
        """Return the messages per topic in the bag: committed, or waiting for the next commit."""
        return {t: self._committed[t] + self._pending.get(t, (0, None))[0]
                for t in self._connections}

    @property
    def unwritten(self) -> dict:
        """
        Return the messages per topic that are not in the bag after a failure.

        Topic -> ``(count, first log time in ns)``: those of the commit that failed and every
        one written after it (empty while writing works).
        """
        return {t: (n, first) for t, (n, first) in self._unwritten.items()}

    def _file_name(self) -> str:
        return f'{self.path.name}.{"mcap" if self.storage == "mcap" else "db3"}'

    def _info(self, counts: dict, start_ns: int, end_ns: int) -> dict:
        return bag_storage.metadata_info(
            BAG_VERSION, self.storage, self._file_name(), self._writer.connections, counts,
            start_ns, end_ns, self._custom, ROS_DISTRO)

    def _hold_room(self) -> None:
        """
        (Re)write the placeholder metadata, padded to the final one's bound; hold the room.

        Called at open and per topic added (while the disk has room): ``metadata.yaml``
        and, in sqlite3, the ``metadata`` row; in mcap the summary's room is allocated.
        """
        writer = self._writer
        bound = bag_storage.metadata_bound(BAG_VERSION, self.storage, self._file_name(),
                                           writer.connections, self._custom, ROS_DISTRO)
        text, serialized = bag_storage.metadata_texts(self._info({}, 0, 0))
        data = bag_storage.padded(text, bound)
        bag_storage.hold_metadata_yaml(self.path, data)
        self._meta_room = len(data)
        if isinstance(self._commits, bag_storage.SqliteCommits):
            self._commits.hold_metadata(BAG_VERSION,
                                        bag_storage.padded(serialized, bound).decode('utf-8'))
        self._commits.reserve(self._room())

    def _room(self) -> int:
        """Return the bytes the end needs beyond the data (the mcap summary's bound)."""
        if isinstance(self._commits, bag_storage.McapCommits):
            return self._commits.summary_bound(self._meta_room)
        return 0

    def _open(self) -> 'BagWriter':
        """Create the bag folder, its storage file and its placeholder metadata; return self."""
        if self._writer is not None:
            raise BagError(f'bag {self.path}: already open')
        writer = Writer(self.path, version=BAG_VERSION, storage_plugin=STORAGES[self.storage])
        try:
            writer.open()
        except Exception as err:  # noqa: B902  (WriterError, OSError)
            raise BagError(f'bag {self.path}: cannot create: {_one_line(err)}') from None
        try:
            if isinstance(writer.storage, McapWriter):
                _as_rosbag2_writes_mcap(writer.storage)
            self._commits = bag_storage.commits_for(writer.storage, ROS_DISTRO)
            self._writer = writer
            self._hold_room()
        except Exception as err:  # noqa: B902  (OSError, sqlite3.Error: no room at the start)
            self._writer = None
            try:
                if self._commits is not None:
                    self._commits.abort()
                else:
                    writer.abort()
            except Exception:  # noqa: B902  (nothing to save: the bag never started)
                pass
            bag_storage.drop_metadata_yaml(self.path)
            raise BagError(f'bag {self.path}: cannot create: {_one_line(err)}') from None
        return self

    def _fail(self, err: BaseException, topic: Optional[str] = None,
              timestamp_ns: Optional[int] = None) -> None:
        """Stop writing after a storage error: count what is lost, raise BagWriteError."""
        self._commits.rollback()
        for name, (n, first) in self._pending.items():
            self._lose(name, n, first)
        if topic is not None:
            self._lose(topic, 1, timestamp_ns)
        self._pending = {}
        self._pending_bytes = 0
        self._pending_span = [None, None]
        self.failure = _one_line(err)
        lost = sum(n for n, _ in self._unwritten.values())
        first = min((f for _, f in self._unwritten.values() if f is not None), default=None)
        since = '' if first is None else f' from log time {seconds_text(first)} s'
        raise BagWriteError(f'bag {self.path}: cannot write ({self.failure}): writing '
                            f'stopped; {lost} messages not written{since}, the bag holds '
                            f'{sum(self._committed.values())}')

    def _lose(self, topic: str, n: int, first_ns) -> None:
        count, first = self._unwritten.get(topic, (0, None))
        if first is None or (first_ns is not None and first_ns < first):
            first = first_ns
        self._unwritten[topic] = (count + n, first)

    def _commit(self) -> None:
        """Commit what is pending (BagWriteError if the storage cannot take it)."""
        if not self._commits.pending():
            return
        try:
            self._commits.commit(self._room())
        except Exception as err:  # noqa: B902  (OSError, sqlite3.Error, rosbags errors)
            self._fail(err)
        for topic, (n, _) in self._pending.items():
            self._committed[topic] += n
        lo, hi = self._pending_span
        if lo is not None:
            self._span = [lo if self._span[0] is None else min(lo, self._span[0]),
                          hi if self._span[1] is None else max(hi, self._span[1])]
        self._pending = {}
        self._pending_bytes = 0
        self._pending_span = [None, None]

    def flush(self) -> None:
        """
        Commit the messages written so far (they are in the file when this returns).

        Raises
        ------
        BagWriteError
            If the storage cannot take them (see the class docstring).
        BagError
            If the bag is not open.

        """
        self._require_open()
        if self.failure is None:
            self._commit()

    def close(self) -> None:
        """
        Commit what is pending, write the storage's end and ``metadata.yaml``.

        After a failure (:class:`BagWriteError`) this finishes the bag with the commits
        before it.

        Raises
        ------
        BagWriteError
            If the last commit failed (the bag is finished without it).
        BagError
            If the bag is not open or cannot be finished.

        """
        self._require_open()
        lost = None
        if self.failure is None:
            try:
                self._commit()
            except BagWriteError as exc:
                lost = exc
        start, end = self._span
        info = self._info(dict(self._committed), start or 0, end or 0)
        self._writer = None
        text, serialized = bag_storage.metadata_texts(info)
        try:
            self.finish_note = self._commits.finish(BAG_VERSION, serialized)
            bag_storage.finish_metadata_yaml(self.path, text)
        except Exception as err:  # noqa: B902  (OSError, sqlite3.Error)
            raise BagError(f'bag {self.path}: cannot finish: {_one_line(err)}') from None
        if lost is not None:
            raise lost

    def abort(self) -> None:
        """Close the storage without writing its end or ``metadata.yaml`` (after an error)."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.storage = None
            try:
                self._commits.abort()
            except Exception:  # noqa: B902  (already broken: nothing more to save)
                pass
            bag_storage.drop_metadata_yaml(self.path)

    def __enter__(self) -> 'BagWriter':
        """Create the bag folder and its storage file."""
        return self._open()

    def __exit__(self, exc_type: Optional[type], exc: Optional[BaseException],
                 tb: Optional[TracebackType]) -> bool:
        """Close the bag; finish it after a BagWriteError; abort it if the block raised."""
        if exc_type is None:
            self.close()
        elif issubclass(exc_type, BagWriteError) and self._writer is not None:
            try:
                self.close()
            except BagError:
                pass                        # the BagWriteError propagates: it says more
        else:
            self.abort()
        return False

    def set_custom_data(self, key: str, value: str) -> None:
        """
        Set one ``custom_data`` entry of ``metadata.yaml`` (written when the bag closes).

        Writes nothing now: the room held for ``metadata.yaml`` counts on
        :data:`~hasel_ssm_ros.io.bag_storage.CUSTOM_DATA_ROOM_BYTES` for entries set after
        the last topic was added.

        Parameters
        ----------
        key, value : str
            rosbag2 reads ``custom_data`` as a map of strings.

        Raises
        ------
        BagError
            If key or value is not a string (or the key is empty), or the bag is not open.

        """
        writer = self._require_open()
        if not isinstance(key, str) or not key or not isinstance(value, str):
            raise BagError(f'bag {self.path}: custom_data needs a non-empty str key and a str '
                           f'value, got {type(key).__name__} -> {type(value).__name__}')
        writer.set_custom_data(key, value)
        self._custom[key] = value

    def _require_open(self) -> Writer:
        if self._writer is None:
            raise BagError(f'bag {self.path}: not open (use BagWriter as a context manager)')
        return self._writer

    def add_topic(self, name: str, msgtype: str) -> None:
        """
        Register a topic.

        Parameters
        ----------
        name : str
            Topic name as ``ros2 bag record`` records it (absolute, such as
            ``/joint_states``).
        msgtype : str
            Message type known to :func:`typestore`, such as ``sensor_msgs/msg/JointState``.

        Raises
        ------
        BagError
            If the topic exists already, the type is unknown, the bag is not open, or the
            room for the larger metadata cannot be held.

        """
        writer = self._require_open()
        if name in self._connections:
            raise BagError(f'bag {self.path}: topic {name} was added already')
        store = typestore()
        if msgtype not in store.types:
            raise BagError(f'bag {self.path}: unknown message type {msgtype!r} for {name}')
        try:
            conn = writer.add_connection(name, msgtype, typestore=store,
                                         offered_qos_profiles=[DEFAULT_QOS])
        except Exception as err:  # noqa: B902  (WriterError)
            raise BagError(f'bag {self.path}: cannot add {name}: {_one_line(err)}') from None
        self._connections[name] = conn
        self._committed[name] = 0
        if self.failure is None:
            try:
                self._hold_room()
            except Exception as err:  # noqa: B902  (OSError, sqlite3.Error)
                raise BagError(f'bag {self.path}: cannot hold the room for the metadata '
                               f'with {name}: {_one_line(err)}') from None

    def _connection(self, topic: str):
        conn = self._connections.get(topic)
        if conn is None:
            raise BagError(f'bag {self.path}: topic {topic} was not added (added: '
                           f'{", ".join(self._connections) or "none"})')
        return conn

    def _check_time(self, timestamp_ns) -> None:
        if isinstance(timestamp_ns, bool) or not isinstance(timestamp_ns, (int, np.integer)) \
                or timestamp_ns < 0:
            raise BagError(f'bag {self.path}: timestamp_ns must be an integer >= 0, got '
                           f'{timestamp_ns!r}')

    def _append(self, conn, topic: str, timestamp_ns: int, data: bytes) -> None:
        """Hand one serialised message to the storage; commit when a commit is full."""
        if self.failure is not None:
            self._lose(topic, 1, timestamp_ns)
            raise BagWriteError(f'bag {self.path}: not written: writing stopped after '
                                f'{self.failure}')
        try:
            self._writer.write(conn, timestamp_ns, data)
        except Exception as err:  # noqa: B902  (sqlite3.Error on a spill, rosbags errors)
            self._fail(err, topic, timestamp_ns)
        n, first = self._pending.get(topic, (0, None))
        self._pending[topic] = (n + 1, timestamp_ns if first is None else first)
        lo, hi = self._pending_span
        self._pending_span = [timestamp_ns if lo is None else min(lo, timestamp_ns),
                              timestamp_ns if hi is None else max(hi, timestamp_ns)]
        self._pending_bytes += len(data)
        if self._pending_bytes >= bag_storage.COMMIT_BYTES:
            self._commit()

    def write_raw(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        """
        Write one already-serialised (CDR) message, e.g. as an rclpy raw subscription gives it.

        Parameters
        ----------
        topic : str
            A topic added with :meth:`add_topic`.
        timestamp_ns : int
            Log time (the recorder's reception time) in ns, >= 0.
        data : bytes
            The CDR bytes of one message of the topic's type.

        Raises
        ------
        BagError
            Unknown topic, a bad timestamp, or data that is not bytes.
        BagWriteError
            The storage cannot take it, or writing stopped after an earlier failure (see
            the class docstring).

        """
        self._require_open()
        conn = self._connection(topic)
        if not isinstance(data, (bytes, bytearray, memoryview)) or len(data) < 4:
            raise BagError(f'bag {self.path}: raw data for {topic} must be CDR bytes')
        self._check_time(timestamp_ns)
        self._append(conn, topic, int(timestamp_ns), bytes(data))

    def write(self, topic: str, timestamp_ns: int, message: Any) -> None:
        """
        Serialise and write one message.

        Parameters
        ----------
        topic : str
            A topic added with :meth:`add_topic`.
        timestamp_ns : int
            Log time (the recorder's reception time) in ns.
        message : object
            A typestore message of the topic's type (see :func:`joint_state` and
            :func:`controller_state`).

        Raises
        ------
        BagError
            Unknown topic, wrong message type, bad timestamp, or a message that cannot be
            serialised.
        BagWriteError
            As :meth:`write_raw`.

        """
        self._require_open()
        conn = self._connection(topic)
        got = getattr(message, '__msgtype__', type(message).__name__)
        if got != conn.msgtype:
            raise BagError(f'bag {self.path}: topic {topic} is {conn.msgtype}, got a {got}')
        self._check_time(timestamp_ns)
        try:
            data = typestore().serialize_cdr(message, conn.msgtype)
        except Exception as err:  # noqa: B902  (field type errors from the serializer)
            raise BagError(f'bag {self.path}: cannot serialise a {conn.msgtype} for {topic}: '
                           f'{_one_line(err)}') from None
        self._append(conn, topic, int(timestamp_ns), data)
