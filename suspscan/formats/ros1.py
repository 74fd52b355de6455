"""ROS 1 ``.bag`` files through rosbags: plain, lz4 or bz2 chunks."""

from __future__ import annotations

import itertools
from collections import defaultdict
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Reader, Writer, WriterError
from rosbags.rosbag1.reader import Header, RecordType, decompressors

from suspscan.datatypes import Recording, SensorLog, Topic
from suspscan.errors import SuspscanError
from suspscan.formats.base import Fields, Targets, guarded, library_call
from suspscan.formats.decode import ChannelCollector, Codec, topic_fields
from suspscan.formats.ros import LABEL_TOPIC, bag_targets, connection_codec, copy_bag, log_store, write_bag

COMPRESSION = {"none": None, "lz4": Writer.CompressionFormat.LZ4, "bz2": Writer.CompressionFormat.BZ2}


def write(path: Path, log: SensorLog, channels: dict[str, str], labels: list, compression: str = "lz4") -> None:
    """Write a :class:`SensorLog` as a ROS 1 bag of sensor_msgs/Imu messages (std_msgs/Float64
    for a ride-height channel)."""
    writer = Writer(path)
    if COMPRESSION[compression] is not None:
        writer.set_compression(COMPRESSION[compression])
    with writer:
        write_bag(writer, 1, log.stamps_ns, log, channels, labels)


def _reader(path: Path, kind: type[Reader] = Reader) -> Reader:
    if path.stat().st_size == 0:
        raise SuspscanError(f"{path}: the file is empty")
    with library_call(path, "not a readable ROS 1 bag"):
        reader = kind(path)
        reader.open()
    return reader


class _CompactIndexReader(Reader):
    """rosbags' Reader keeping the message index as one numpy array per connection
    (time, chunk position, offset): 24 bytes a message instead of one Python object of
    about 170. rosbags still parses every index record; only where its result is kept
    differs. The base class's ``messages()`` is not available on it.
    """

    def open(self) -> None:
        self._parts: dict[int, list[np.ndarray]] = {}
        super().open()
        self.compact = {
            c.id: _by_time(np.concatenate(self._parts.get(c.id, [np.zeros((0, 3), dtype=np.int64)])))
            for c in self.connections
        }
        del self._parts

    def read_index_data(self, pos: int, indexes: dict[int, list[Any]]) -> None:
        scratch: dict[int, list[Any]] = defaultdict(list)
        super().read_index_data(pos, scratch)

        for conn, entries in scratch.items():
            flat = np.fromiter(itertools.chain.from_iterable(entries), dtype=np.int64, count=3 * len(entries))
            self._parts.setdefault(conn, []).append(flat.reshape(-1, 3))


def _by_time(rows: np.ndarray) -> np.ndarray:
    return rows[np.argsort(rows[:, 0], kind="stable")]


def read_targets(path: Path, channels: dict[str, str]) -> Targets:
    """The target fields of a bag, with the bag's first log time."""
    reader = _reader(path)
    try:
        if reader.message_count == 0:
            raise SuspscanError(f"{path}: the bag holds no messages")
        return bag_targets(reader, channels, 1, path)
    finally:
        reader.close()


def _compression_of(reader: Reader) -> Any:
    names = {fn: name for name, fn in decompressors.items()}
    used = {names.get(chunk.decompressor, "none") for chunk in reader.chunks.values()}
    used.discard("none")
    return COMPRESSION[sorted(used)[0]] if used else None


def rewrite(
    path: Path, out: Path, fields: Fields, replacements: dict[str, np.ndarray], labels: list, label_encoding: str
) -> None:
    """Copy a bag, replacing the target fields and the label topic; every other message
    is copied byte for byte with its connection's definition, md5, caller id and latching."""
    reader = _reader(path)
    try:
        writer = Writer(out)
        compression = _compression_of(reader)
        if compression is not None:
            writer.set_compression(compression)
        with writer:
            conns: dict[int, Any] = {}
            for c in reader.connections:
                if c.topic == LABEL_TOPIC:
                    continue
                conns[c.id] = writer.add_connection(
                    c.topic,
                    c.msgtype,
                    msgdef=c.msgdef.data,
                    md5sum=c.digest,
                    callerid=c.ext.callerid,
                    latching=c.ext.latching,
                )
            copy_bag(reader, writer, conns, 1, fields, replacements, labels, path)
    except WriterError as err:
        raise SuspscanError(f"{out}: cannot write the bag: {err}") from err
    finally:
        reader.close()


# ---------------------------------------------------------------- reading


def read(path: Path, selectors: list[str] | None = None, fast: bool = True, progress: Any = None) -> Recording:
    """Read a ROS 1 bag: its topics and, when ``selectors`` are given, those fields.

    Message types are built from the definitions stored in the bag, into a typestore of
    this bag's own, so the bag's own layout is decoded, not a library default.
    """
    reader = _reader(path, _CompactIndexReader if fast else Reader)
    try:
        with library_call(path, "damaged ROS 1 bag index"):
            index = reader.compact if fast else {c.id: _entries(reader, c.id) for c in reader.connections}
        store = log_store(1)
        codecs: dict[str, Codec | str] = {}
        warnings: list[str] = []
        topics = []
        for topic, conns in _by_topic(reader).items():
            msgtype = conns[0].msgtype
            codecs[topic] = connection_codec(store, conns[0], 1)
            rows = np.concatenate([index[c.id] for c in conns])
            if not len(rows):
                continue
            fields: tuple[str, ...] = ()
            codec = codecs[topic]
            if isinstance(codec, str):
                warnings.append(f"topic {topic}: {codec}")
            else:
                with library_call(path, f"damaged chunk of topic {topic}"):
                    first = _payload(reader, rows[0])
                fields = topic_fields(codecs, topic, first, warnings)
            topics.append(Topic(topic, msgtype, len(rows), int(rows[:, 0].min()), int(rows[:, 0].max()), fields))
        if not topics:
            raise SuspscanError(f"{path}: the bag holds no messages")
        channels: dict[str, Any] = {}
        if selectors:
            collector = ChannelCollector(selectors, codecs, fast)
            collector.bind_all([t.name for t in topics])
            collector.check_decodable(path)
            wanted = [c for c in reader.connections if c.topic in collector.topics]
            if fast:
                _verify_framing(reader, wanted)
                _read_bulk(
                    reader, {c.id: index[c.id] for c in wanted}, {c.id: c.topic for c in wanted}, collector, progress
                )
            else:
                total = sum(c.msgcount for c in wanted) or 1
                messages = guarded(reader.messages(connections=wanted), path, "damaged ROS 1 bag")
                for k, (conn, timestamp, raw) in enumerate(messages):
                    collector.add(conn.topic, timestamp, raw)
                    if progress is not None and k % 20000 == 0:
                        progress(k / total)
            channels = collector.finish()
            warnings += collector.warnings()
        return Recording(
            path=str(path),
            format="ros1",
            topics=tuple(sorted(topics, key=lambda t: t.name)),
            channels=channels,
            first_ns=min(t.start_ns for t in topics),
            warnings=tuple(warnings),
        )
    finally:
        reader.close()


def _by_topic(reader: Reader) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    for c in reader.connections:
        out.setdefault(c.topic, []).append(c)
    return out


def _payloads(data: np.ndarray, offsets: np.ndarray, path: Path | str) -> tuple[np.ndarray, np.ndarray]:
    """Payload starts and lengths of the message records at ``offsets`` in a chunk.

    rosbags' index points at each message data record: a u32 header length, the
    header, a u32 data length and the serialised message.
    """

    def u32(at: np.ndarray) -> np.ndarray:
        if at.size and (at.min() < 0 or at.max() + 4 > data.size):
            raise SuspscanError(f"{path}: damaged ROS 1 bag: a message record runs past its chunk")
        return data[at[:, None] + np.arange(4)].view("<u4")[:, 0].astype(np.int64)

    header_len = u32(offsets)
    data_at = offsets + 4 + header_len
    starts, lengths = data_at + 4, u32(data_at)
    if lengths.size and (starts + lengths).max() > data.size:
        raise SuspscanError(f"{path}: damaged ROS 1 bag: a message runs past its chunk")
    return starts, lengths


def _chunk(reader: Reader, pos: int) -> np.ndarray:
    """One chunk's records, decompressed by rosbags' decompressor (lz4, bz2 or none)."""
    with library_call(reader.path, f"damaged ROS 1 bag chunk at byte {pos}"):
        chunk = reader.chunks[pos]
        reader.bio.seek(chunk.datapos)
        return np.frombuffer(chunk.decompressor(reader.bio.read(chunk.datasize)), dtype=np.uint8)


def _entries(reader: Reader, cid: int) -> np.ndarray:
    """One connection's index of a standard Reader as an (n, 3) array."""
    entries = reader.indexes.get(cid, [])
    return np.fromiter(itertools.chain.from_iterable(entries), dtype=np.int64, count=3 * len(entries)).reshape(-1, 3)


def _payload(reader: Reader, row: np.ndarray) -> bytes:
    data = _chunk(reader, int(row[1]))
    starts, lengths = _payloads(data, row[2:3], reader.path)
    return data[starts[0] : starts[0] + lengths[0]].tobytes()


def _verify_framing(reader: Reader, conns: list[Any]) -> None:
    """rosbags' own record-header parser confirms, on the first messages of each
    connection, that the index points at that connection's message data record."""
    for conn in conns:
        for time_ns, pos, offset in reader.compact[conn.id][:3].tolist():
            data = _chunk(reader, pos)
            with library_call(reader.path, "damaged ROS 1 bag: a message record header does not parse"):
                header = Header.read(BytesIO(data[offset:].tobytes()), RecordType.MSGDATA)
                matches = header.get_uint32("conn") == conn.id and header.get_time("time") == time_ns
            if not matches:
                raise SuspscanError(f"{reader.path}: the bag index does not match its chunks")


def _read_bulk(
    reader: Reader, index: dict[int, np.ndarray], topics: dict[int, str], collector: ChannelCollector, progress: Any
) -> None:
    """Every indexed message of the given connections, chunk by chunk: rosbags' index
    and decompression, payloads gathered with numpy."""
    # Each connection's entries grouped by chunk once (a stable sort keeps time order).
    groups: dict[int, dict[int, np.ndarray]] = {}
    for cid, rows in index.items():
        rows = rows[np.argsort(rows[:, 1], kind="stable")]
        positions, first = np.unique(rows[:, 1], return_index=True)
        for pos, part in zip(positions.tolist(), np.split(rows, first[1:]), strict=True):
            groups.setdefault(pos, {})[cid] = part
    for k, pos in enumerate(sorted(groups)):
        data = _chunk(reader, pos)
        for cid, rows in groups[pos].items():
            starts, lengths = _payloads(data, rows[:, 2], reader.path)
            collector.add_block(topics[cid], rows[:, 0], data, starts, lengths)
        if progress is not None:
            progress((k + 1) / len(groups))
