"""ROS 2 bag folders (``metadata.yaml`` with sqlite3 or mcap storage) through rosbags."""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag2 import Reader, StoragePlugin, Writer, WriterError
from ruamel.yaml import YAML, YAMLError

from suspscan.datatypes import Channel, Recording, SensorLog, Topic
from suspscan.errors import SuspscanError
from suspscan.formats import mcaplog
from suspscan.formats.base import Fields, LogError, Targets, library_call, reason
from suspscan.formats.decode import ChannelCollector, Codec, register_definition, ros_codec, topic_fields
from suspscan.formats.mcaplog import recompress
from suspscan.formats.ros import LABEL_TOPIC, bag_targets, copy_bag, log_store, typestore, write_bag
from suspscan.selectors import resolve

STORAGE = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}


def write(
    path: Path, log: SensorLog, channels: dict[str, str], labels: list, storage: str = "sqlite3", zstd: bool = False
) -> None:
    """Write a :class:`SensorLog` as a ROS 2 bag folder of sensor_msgs/msg/Imu messages
    (std_msgs/msg/Float64 for a ride-height channel);
    with ``zstd``, an MCAP storage file gets zstd chunks (as rosbag2's mcap storage does
    with a compressing preset), which rosbags' writer does not write."""
    with Writer(path, version=9, storage_plugin=STORAGE[storage]) as writer:
        write_bag(writer, 2, log.stamps_ns, log, channels, labels)
    if zstd and storage == "mcap":
        for storage_file in Path(path).glob("*.mcap"):
            recompress(storage_file)


def _reader(path: Path) -> Reader:
    with library_call(path, "not a readable ROS 2 bag folder"):
        reader = Reader(path)
        reader.open()
    return reader


def read_targets(path: Path, channels: dict[str, str]) -> Targets:
    """The target fields of a ROS 2 bag, with the bag's first log time."""
    reader = _reader(path)
    try:
        return bag_targets(reader, channels, 2, path)
    finally:
        reader.close()


def rewrite(
    path: Path, out: Path, fields: Fields, replacements: dict[str, np.ndarray], labels: list, label_encoding: str
) -> None:
    """Copy a ROS 2 bag, replacing the target fields and the label topic; every other
    message is copied byte for byte with its connection's type, definition, hash,
    serialization format and QoS profiles, into the same storage."""
    ts = typestore(2)
    reader = _reader(path)
    storage = STORAGE["mcap"] if any(Path(path).glob("*.mcap")) else STORAGE["sqlite3"]
    try:
        with Writer(out, version=9, storage_plugin=storage) as writer:
            conns: dict[int, Any] = {}
            for c in reader.connections:
                if c.topic == LABEL_TOPIC:
                    continue
                conns[c.id] = writer.add_connection(
                    c.topic,
                    c.msgtype,
                    # Keep the source's definition and hash; where the bag lacks them
                    # (older sqlite3 bags), rosbags generates them from its typestore.
                    typestore=ts if not (c.msgdef.data and c.digest) else None,
                    msgdef=c.msgdef.data or None,
                    rihs01=c.digest or None,
                    serialization_format=c.ext.serialization_format,
                    offered_qos_profiles=c.ext.offered_qos_profiles,
                )
            copy_bag(reader, writer, conns, 2, fields, replacements, labels, path)
    except WriterError as err:
        raise SuspscanError(f"{out}: cannot write the bag: {err}") from err
    finally:
        reader.close()


# ---------------------------------------------------------------- reading


def _natural(path: Path) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def read(path: Path, selectors: list[str] | None = None, fast: bool = True, progress: Any = None) -> Recording:
    """Read a ROS 2 bag: a folder with ``metadata.yaml``, or a bare ``.db3`` file.

    The storage files are read with their own libraries (sqlite3, mcap), not through the
    metadata's topic order, and the message count is checked against ``metadata.yaml``:
    rosbags 0.11's reader yields no messages from bags whose metadata lists the topics in
    another order than the storage.
    """
    warnings: list[str] = []
    expected = None
    if path.is_dir():
        files = sorted([*path.glob("*.db3"), *path.glob("*.mcap")], key=_natural)
        if not files:
            raise SuspscanError(f"{path}: the bag folder holds no .db3 or .mcap storage file")
        try:
            info = YAML(typ="safe").load((path / "metadata.yaml").read_text(encoding="utf-8"))
            expected = int(info["rosbag2_bagfile_information"]["message_count"])
        except (OSError, YAMLError, KeyError, TypeError, ValueError) as err:
            warnings.append(f"metadata.yaml cannot be read ({err}); the storage files were read directly")
    else:
        files = [path]
    parts = [(_read_db3 if f.suffix == ".db3" else mcaplog.read)(f, selectors, fast, progress) for f in files]
    fmt = "ros2-mcap" if files[0].suffix == ".mcap" else "ros2-sqlite3"
    rec = _merge(path, parts, fmt)
    total = sum(t.count for t in rec.topics)
    if expected is not None and expected != total:
        warnings.append(f"metadata.yaml counts {expected} messages, the storage holds {total}")
    return Recording(rec.path, rec.format, rec.topics, rec.channels, rec.first_ns, (*rec.warnings, *warnings))


def _merge(path: Path, parts: list[Recording], fmt: str) -> Recording:
    """One recording from the files of a split bag."""
    if len(parts) == 1:
        p = parts[0]
        return Recording(str(path), fmt, p.topics, p.channels, p.first_ns, p.warnings)
    topics: dict[str, Topic] = {}
    for p in parts:
        for t in p.topics:
            if t.name in topics:
                o = topics[t.name]
                t = Topic(
                    t.name,
                    t.msgtype,
                    o.count + t.count,
                    min(o.start_ns, t.start_ns),
                    max(o.end_ns, t.end_ns),
                    o.fields or t.fields,
                )
            topics[t.name] = t
    channels: dict[str, Channel] = {}
    for sel in dict.fromkeys(k for p in parts for k in p.channels):
        pieces = [p.channels[sel] for p in parts if sel in p.channels]
        header = None if any(c.header_ns is None for c in pieces) else np.concatenate([c.header_ns for c in pieces])
        channels[sel] = Channel(
            sel,
            pieces[0].msgtype,
            np.concatenate([c.log_ns for c in pieces]),
            np.concatenate([c.values for c in pieces]),
            header,
            pieces[0].frame_id,
        )
    return Recording(
        str(path),
        fmt,
        tuple(sorted(topics.values(), key=lambda t: t.name)),
        channels,
        min(p.first_ns for p in parts),
        tuple(w for p in parts for w in p.warnings),
    )


def _read_db3(path: Path, selectors: list[str] | None, fast: bool, progress: Any) -> Recording:
    """A rosbag2 sqlite3 storage file, through Python's sqlite3 (read-only)."""
    if path.stat().st_size == 0:
        raise SuspscanError(f"{path}: the file is empty")
    with library_call(path, "not a readable rosbag2 sqlite3 file"):
        db = sqlite3.connect(f"file:{path}?mode=ro&immutable=1", uri=True)
    try:
        with library_call(path, "not a readable rosbag2 sqlite3 file"):
            tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        try:
            return _read_tables(path, db, tables, selectors, fast, progress)
        except sqlite3.Error as err:  # only sqlite3's own errors: the file is damaged
            raise LogError(f"{path}: damaged rosbag2 sqlite3 file ({reason(err)})") from err
    finally:
        db.close()


def _definitions(db: sqlite3.Connection, tables: set[str], store: Any) -> dict[str, str]:
    """Register the bag's own message definitions; each type's problem ("" for none)."""
    problems: dict[str, str] = {}
    if "message_definitions" in tables:
        for msgtype, encoding, text in db.execute(
            "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
        ):
            if encoding == "ros2msg" and text and isinstance(msgtype, str):
                problems[msgtype] = register_definition(store, msgtype, str(text)) or ""
    return problems


def _topic_rows(db: sqlite3.Connection, selectors: list[str] | None) -> list[Any]:
    """(id, name, type, serialization, count, first, last log time) of every topic."""
    if selectors:
        # Reading channels: skip the full-table statistics scan; the counts of the
        # selected topics come from their data below.
        return db.execute(
            "SELECT t.id, t.name, t.type, t.serialization_format, "
            "(SELECT COUNT(*) FROM (SELECT 1 FROM messages m WHERE m.topic_id = t.id LIMIT 1)), "
            "(SELECT MIN(timestamp) FROM messages), (SELECT MAX(timestamp) FROM messages) "
            "FROM topics t ORDER BY t.name"
        ).fetchall()
    return db.execute(
        "SELECT t.id, t.name, t.type, t.serialization_format, COUNT(m.id), MIN(m.timestamp), MAX(m.timestamp) "
        "FROM topics t LEFT JOIN messages m ON m.topic_id = t.id GROUP BY t.id ORDER BY t.name"
    ).fetchall()


def _table_topics(
    db: sqlite3.Connection, tables: set[str], selectors: list[str] | None, warnings: list[str]
) -> tuple[list[Topic], dict[str, Codec | str], dict[str, int]]:
    """The listing of an open rosbag2 sqlite3 file, each topic's codec and its topic id."""
    store = log_store(2)
    problems = _definitions(db, tables, store)
    codecs: dict[str, Codec | str] = {}
    ids: dict[str, int] = {}
    topics = []
    for tid, name, msgtype, serialization, count, start, end in _topic_rows(db, selectors):
        ids[name] = tid
        name, msgtype = str(name), str(msgtype)
        if serialization != "cdr":
            codecs[name] = f"serialization {serialization!r} is not supported (cdr is)"
        elif msgtype not in store.types:
            codecs[name] = problems.get(msgtype) or f"no definition of {msgtype} in the bag or the ROS 2 Humble types"
        else:
            codecs[name] = problems.get(msgtype) or ros_codec(store, msgtype, 2)
        fields: tuple[str, ...] = ()
        codec = codecs[name]
        if isinstance(codec, str):
            warnings.append(f"topic {name}: {codec}")
        elif count:
            (raw,) = db.execute("SELECT data FROM messages WHERE topic_id = ? LIMIT 1", (tid,)).fetchone()
            fields = topic_fields(codecs, name, raw if isinstance(raw, bytes) else b"", warnings)
        if count and isinstance(start, int) and isinstance(end, int):
            topics.append(Topic(name, msgtype, count, start, end, fields))
    return topics, codecs, ids


def _collect_rows(
    db: sqlite3.Connection, collector: ChannelCollector, names: dict[int, str], total: int, progress: Any
) -> int:
    """Hand the wanted topics' messages to the collector; the number of rows skipped
    for a timestamp that is not an integer or data that is not bytes."""
    done = 0
    # One scan of the messages table for all wanted topics (it has no topic index).
    marks = ",".join("?" * len(names))
    cursor = db.execute(f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks})", list(names))
    mistyped = 0
    while batch := cursor.fetchmany(100000):
        good = [row for row in batch if isinstance(row[1], int) and isinstance(row[2], bytes)]
        mistyped += len(batch) - len(good)
        if not good:
            continue
        tids, times, raws = zip(*good, strict=True)
        tids, times = np.array(tids), np.array(times, dtype=np.int64)
        lengths = np.fromiter(map(len, raws), dtype=np.int64, count=len(raws))
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        buf = np.frombuffer(b"".join(raws), dtype=np.uint8)
        for tid, topic in names.items():
            sel = tids == tid
            collector.add_block(topic, times[sel], buf, starts[sel], lengths[sel])
        done += len(batch)
        if progress is not None:
            progress(done / total)
    return mistyped


def _read_tables(
    path: Path, db: sqlite3.Connection, tables: set[str], selectors: list[str] | None, fast: bool, progress: Any
) -> Recording:
    """The topics and selected fields of an open rosbag2 sqlite3 file; the caller turns
    sqlite3's errors on a damaged file into one line."""
    if not {"topics", "messages"} <= tables:
        raise SuspscanError(f"{path}: an SQLite file but not a rosbag2 storage (no topics and messages tables)")
    warnings: list[str] = []
    topics, codecs, ids = _table_topics(db, tables, selectors, warnings)
    if not topics:
        raise SuspscanError(f"{path}: the bag holds no messages")
    channels: dict[str, Channel] = {}
    if selectors:
        collector = ChannelCollector(selectors, codecs, fast)
        collector.bind_all([t.name for t in topics])
        collector.check_decodable(path)
        total = sum(t.count for t in topics if t.name in collector.topics) or 1
        names = {ids[t]: t for t in collector.topics if t in ids}
        mistyped = _collect_rows(db, collector, names, total, progress)
        channels = collector.finish()
        warnings += collector.warnings()
        if mistyped:
            warnings.append(f"{mistyped} message rows hold no integer timestamp or no binary data; they are skipped")
        topics = [_with_counts(t, channels) for t in topics]
    return Recording(
        str(path), "ros2-sqlite3", tuple(topics), channels, min(t.start_ns for t in topics), tuple(warnings)
    )


def _with_counts(topic: Topic, channels: dict[str, Channel]) -> Topic:
    """A topic's count and time span from the data read for it, where there is some."""
    for ch in channels.values():
        found = resolve(ch.selector, [topic.name])
        if found is not None and found[0] == topic.name and len(ch.log_ns):
            start, end = int(ch.log_ns.min()), int(ch.log_ns.max())
            return Topic(topic.name, topic.msgtype, len(ch.log_ns), start, end, topic.fields)
    return topic
