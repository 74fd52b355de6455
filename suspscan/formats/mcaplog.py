"""MCAP files (not ROS 2 bag folders) with ROS 2 CDR, ROS 1, protobuf or JSON messages,
through the ``mcap`` library; ROS (de)serialisation through rosbags, protobuf through the
file's own descriptor sets (:mod:`suspscan.formats.protobuf`)."""

from __future__ import annotations

import dataclasses
import json
import os
import struct
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import lz4.frame
import numpy as np
import zstandard
from isal.isal_zlib import crc32
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Channel as McapChannel
from mcap.records import Chunk, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from rosbags.typesys.msg import normalize_msgtype

from suspscan.datatypes import MAX_NS, Channel, Recording, SensorLog, Topic
from suspscan.errors import SuspscanError
from suspscan.formats import protobuf
from suspscan.formats.base import (
    Fields,
    LogError,
    Targets,
    advance,
    guarded,
    labels_due,
    library_call,
    reason,
    received,
)
from suspscan.formats.decode import (
    ChannelCollector,
    Codec,
    Gathered,
    gather,
    lattice_step,
    offset_runs,
    register_definition,
    ros_codec,
    set_path,
    strided_fields,
    topic_fields,
)
from suspscan.formats.ros import (
    FLOAT64,
    IMU,
    LABEL_TOPIC,
    LABELS,
    height_messages,
    height_topic,
    imu_field,
    imu_messages,
    label_message,
    log_store,
    number,
    typestore,
)
from suspscan.selectors import resolve

LIBRARY = "suspscan"  # written into the MCAP header instead of the library version, for reproducible files


def _imu_json_schema() -> dict[str, Any]:
    vec = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
    quat = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
    cov = {"type": "array", "items": {"type": "number"}, "minItems": 9, "maxItems": 9}
    stamp = {"type": "object", "properties": {"sec": {"type": "integer"}, "nanosec": {"type": "integer"}}}
    return {
        "title": IMU,
        "type": "object",
        "properties": {
            "header": {"type": "object", "properties": {"stamp": stamp, "frame_id": {"type": "string"}}},
            "orientation": quat,
            "orientation_covariance": cov,
            "angular_velocity": vec,
            "angular_velocity_covariance": cov,
            "linear_acceleration": vec,
            "linear_acceleration_covariance": cov,
        },
    }


def _to_json(msg: Any) -> Any:
    """A rosbags message object as plain JSON values."""
    if hasattr(msg, "__dataclass_fields__"):
        return {k: _to_json(getattr(msg, k)) for k in msg.__dataclass_fields__ if k != "__msgtype__"}
    if isinstance(msg, np.ndarray):
        return msg.tolist()
    if isinstance(msg, (list, tuple)):
        return [_to_json(v) for v in msg]
    return msg


ROS1_NAMES = {IMU: "sensor_msgs/Imu", LABELS: "std_msgs/UInt8MultiArray", FLOAT64: "std_msgs/Float64"}
"""The ROS 1 names of the types suspscan writes, as ROS 1 MCAP schemas spell them."""
PROFILES = {"cdr": "ros2", "ros1": "ros1"}


def _encode(encoding: str, msg: Any, msgtype: str) -> bytes:
    if encoding == "json":
        return json.dumps(msg if isinstance(msg, dict) else _to_json(msg), separators=(",", ":")).encode()
    if encoding == "ros1":
        return bytes(typestore(1).serialize_ros1(msg, msgtype))
    return bytes(typestore(2).serialize_cdr(msg, msgtype))


def _imu_payloads(encoding: str, log: SensorLog, values: np.ndarray, axis: str, frame_id: str) -> Iterator[bytes]:
    """The serialised Imu messages of one accelerometer's ``values`` [m/s^2] in a message encoding."""
    if encoding == "protobuf":
        return protobuf.imu_messages(log.stamps_ns, values, axis, frame_id)
    ros_version = 1 if encoding == "ros1" else 2
    msgs = imu_messages(ros_version, log.stamps_ns, values, axis, frame_id=frame_id)
    return (_encode(encoding, m, IMU) for m in msgs)


def _height_payloads(encoding: str, values: np.ndarray) -> Iterator[bytes]:
    """The serialised Float64 messages of a ride-height (or damper command) channel's ``values``."""
    if encoding == "protobuf":
        # suspscan's protobuf descriptor set holds its Imu and label types only.
        raise SuspscanError(
            "a ride-height or damper command channel is written to MCAP as ROS 2 CDR, ROS 1 or JSON, not protobuf"
        )
    msgs = height_messages(1 if encoding == "ros1" else 2, values)
    return (_encode(encoding, m, FLOAT64) for m in msgs)


def _label_payload(encoding: str, state: tuple[bool, bool]) -> bytes:
    if encoding == "protobuf":
        return protobuf.label_message(state)
    return _encode(encoding, label_message(1 if encoding == "ros1" else 2, state), LABELS)


def write(path: Path, log: SensorLog, channels: dict[str, str], labels: list, encoding: str = "cdr") -> None:
    """Write a :class:`SensorLog` as an MCAP file, zstd chunks, Imu messages in a
    message encoding: ROS 2 CDR, ROS 1, JSON or protobuf (suspscan.Imu, laid out like
    sensor_msgs/Imu's header and linear acceleration); a ride-height or damper command
    channel as std_msgs/Float64 (not in protobuf)."""
    with open(path, "wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile=PROFILES.get(encoding, ""), library=LIBRARY)
        streams = []
        for sensor, values in log.channel_values(channels).items():  # in the order of channels
            if SensorLog.is_scalar(sensor):
                topic = height_topic(channels[sensor])
                cid = writer.register_channel(topic, encoding, _schema(writer, FLOAT64, encoding))
                streams.append((cid, _height_payloads(encoding, values)))
                continue
            topic, axis = imu_field(channels[sensor])
            cid = writer.register_channel(topic, encoding, _schema(writer, IMU, encoding))
            streams.append((cid, _imu_payloads(encoding, log, values, axis, f"{sensor}_imu")))
        label_cid = None
        if labels:
            label_cid = writer.register_channel(LABEL_TOPIC, encoding, _schema(writer, LABELS, encoding))
        pending = list(labels)
        if log.receive_ns is None:
            for seq, ns in enumerate(log.stamps_ns.tolist()):
                for lns, state in labels_due(pending, ns):
                    writer.add_message(label_cid, lns, _label_payload(encoding, state), lns)
                for cid, msgs in streams:
                    writer.add_message(cid, ns, next(msgs), ns, sequence=seq)
        else:
            # In receive order at the log times; the publish time is the sample's stamp.
            stamps, taken = log.stamps_ns.tolist(), [0] * len(streams)
            for ns, i, seq in received(log.receive_ns, list(channels)):
                for lns, state in labels_due(pending, ns):
                    writer.add_message(label_cid, lns, _label_payload(encoding, state), lns)
                cid, msgs = streams[i]
                writer.add_message(cid, ns, advance(msgs, taken[i], seq), stamps[seq], sequence=seq)
                taken[i] = seq + 1
        writer.finish()


def recompress(path: Path, compression: CompressionType = CompressionType.ZSTD) -> None:
    """Rewrite an MCAP file in place with chunks of ``compression``, every record kept:
    for the uncompressed storage files of rosbags' ROS 2 writer."""
    tmp = path.with_name(path.name + ".tmp")
    with open(path, "rb") as src, open(tmp, "wb") as dst:
        reader = make_reader(src)
        header = reader.get_header()
        writer = Writer(dst, compression=compression, chunk_size=4 * 1024 * 1024)
        writer.start(profile=header.profile, library=header.library)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.id not in channels:
                if schema.id not in schemas:
                    schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id], dict(channel.metadata)
                )
            writer.add_message(
                channels[channel.id], message.log_time, message.data, message.publish_time, message.sequence
            )
        writer.finish()
    tmp.replace(path)


def _schema(writer: Writer, msgtype: str, encoding: str) -> int:
    """Register the schema of one of the types suspscan writes (IMU, LABELS or FLOAT64)."""
    if encoding == "json":
        if msgtype == IMU:
            schema = _imu_json_schema()
        elif msgtype == FLOAT64:
            schema = {"title": msgtype, "type": "object", "properties": {"data": {"type": "number"}}}
        else:
            schema = {"title": msgtype, "type": "object"}
        return writer.register_schema(msgtype, "jsonschema", json.dumps(schema, sort_keys=True).encode())
    if encoding == "protobuf":
        name = protobuf.IMU if msgtype == IMU else protobuf.LABELS
        return writer.register_schema(name, "protobuf", protobuf.descriptor_set())
    if encoding == "ros1":
        text, _ = typestore(1).generate_msgdef(msgtype, ros_version=1)
        return writer.register_schema(ROS1_NAMES[msgtype], "ros1msg", text.encode())
    text, _ = typestore(2).generate_msgdef(msgtype, ros_version=2)
    return writer.register_schema(msgtype, "ros2msg", text.encode())


def _open(path: Path) -> tuple[IO[bytes], Any]:
    stream = open(path, "rb")
    try:
        with library_call(path, "not a readable MCAP file"):
            return stream, make_reader(stream)
    except SuspscanError:
        stream.close()
        raise


def iter_raw(path: Path) -> Iterator[tuple[Any, Any, Any]]:
    """(schema, channel, message) records in log-time order."""
    stream, reader = _open(path)
    with stream:
        yield from guarded(reader.iter_messages(log_time_order=True), path, "damaged MCAP file")


def read_targets(path: Path, channels: dict[str, str]) -> Targets:
    """The target fields of an MCAP file, with the file's first log time."""
    first = None
    encoding = "cdr"
    fields: Fields = {}
    found: dict[str, tuple[list[int], list[float]]] = {s: ([], []) for s in channels}
    codecs: dict[int, Codec | str] = {}
    store = _log_stores()
    topics: set[str] = set()
    for schema, channel, message in iter_raw(path):
        first = message.log_time if first is None else min(first, message.log_time)
        if channel.topic not in topics:
            topics.add(channel.topic)
            for sensor, sel in channels.items():
                hit = resolve(sel, [channel.topic])
                if sensor not in fields and hit is not None and hit[1]:
                    fields[sensor] = hit
        for sensor, (topic, field) in fields.items():
            if channel.topic == topic:
                if channel.id not in codecs:
                    codecs[channel.id] = _codec(schema, channel, store)
                codec = codecs[channel.id]
                if isinstance(codec, str):
                    raise SuspscanError(f"{path}: topic {topic} cannot be decoded: {codec}")
                encoding = channel.message_encoding
                with library_call(path, f"a message on {topic} does not decode"):
                    msg = codec.decode(message.data)
                found[sensor][0].append(message.log_time)
                found[sensor][1].append(number(msg, field, channels[sensor], codec.msgtype))
    if first is None:
        raise SuspscanError(f"{path}: the MCAP file holds no messages")
    missing = [s for s in channels if s not in fields]
    if missing:
        raise SuspscanError(
            f"{path}: no topic for the {missing[0]} selector {channels[missing[0]]!r}; "
            f"topics are {', '.join(sorted(topics))}"
        )
    series = {s: (np.array(t, dtype=np.int64), np.array(v)) for s, (t, v) in found.items()}
    return Targets(first, series, fields, encoding)


def rewrite(
    path: Path, out: Path, fields: Fields, replacements: dict[str, np.ndarray], labels: list, label_encoding: str
) -> None:
    """Copy an MCAP file, replacing the target fields' values and the label topic.

    Every other message is copied byte for byte, with its channel, schema, log time,
    publish time and sequence; metadata and attachments are copied too.
    """
    stream, reader = _open(path)
    with stream, open(out, "wb") as dst:
        with library_call(path, "damaged MCAP header"):
            header = reader.get_header()
        writer = Writer(dst, compression=CompressionType.ZSTD)
        writer.start(profile=header.profile, library=header.library)
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        codecs: dict[int, Any] = {}
        store = _log_stores()
        index = {s: 0 for s in fields}
        label_channel = None
        pending = list(labels)

        def channel_for(schema: Any, channel: Any) -> int:
            if channel.id not in channel_ids:
                sid = 0
                if schema is not None:
                    if schema.id not in schema_ids:
                        schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                    sid = schema_ids[schema.id]
                channel_ids[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, sid, dict(channel.metadata)
                )
            return channel_ids[channel.id]

        def flush_labels(until_ns: int | None) -> None:
            nonlocal label_channel
            for lns, state in labels_due(pending, until_ns):
                if label_channel is None:
                    sid = _schema(writer, LABELS, label_encoding)
                    label_channel = writer.register_channel(LABEL_TOPIC, label_encoding, sid)
                writer.add_message(label_channel, lns, _label_payload(label_encoding, state), lns)

        for schema, channel, message in iter_raw(path):
            if channel.topic == LABEL_TOPIC:
                continue
            flush_labels(message.log_time)
            data = message.data
            for sensor, (topic, field) in fields.items():
                if channel.topic == topic:
                    if channel.id not in codecs:
                        codecs[channel.id] = _codec(schema, channel, store)
                    codec = codecs[channel.id]
                    with library_call(path, f"a message on {topic} does not decode"):
                        msg = codec.decode(data)
                    set_path(msg, field, float(replacements[sensor][index[sensor]]))
                    index[sensor] += 1
                    data = codec.encode(msg) if codec.encode else json.dumps(msg, separators=(",", ":")).encode()
            writer.add_message(
                channel_for(schema, channel), message.log_time, data, message.publish_time, message.sequence
            )
        flush_labels(None)
        for meta in guarded(reader.iter_metadata(), path, "damaged MCAP metadata"):
            writer.add_metadata(meta.name, dict(meta.metadata))
        for att in guarded(reader.iter_attachments(), path, "damaged MCAP attachment"):
            writer.add_attachment(att.create_time, att.log_time, att.name, att.media_type, att.data)
        writer.finish()


# ---------------------------------------------------------------- reading


def _log_stores() -> dict[int, Any]:
    """A log's own typestores, ROS 1 and ROS 2, for the definitions its schemas carry."""
    return {1: log_store(1), 2: log_store(2)}


def _codec(schema: Any, channel: Any, stores: dict[int, Any]) -> Codec | str:
    """The codec of an MCAP channel, or the reason it cannot be read: ROS 2 CDR and
    ROS 1 through the log's own typestores, protobuf through its descriptor set, JSON."""
    name = schema.name if schema is not None else ""
    encoding = channel.message_encoding
    if encoding == "json":
        return Codec(name or "json", json.loads)
    if encoding == "protobuf":
        if schema is None or schema.encoding != "protobuf":
            return f"no protobuf schema for {channel.topic}"
        return protobuf.codec(name, schema.data)
    if encoding not in ("cdr", "ros2", "ros1"):
        return f"message encoding {encoding!r} is not supported (cdr, ros1, protobuf and json are)"
    ros_version = 1 if encoding == "ros1" else 2
    expected = ("ros1msg",) if ros_version == 1 else ("ros2msg", "ros2idl")
    if schema is None or schema.encoding not in expected:
        return f"no {expected[0]} schema for {channel.topic}"
    try:
        text = schema.data.decode()
    except UnicodeDecodeError:
        return f"the schema of {name} is not UTF-8 text"
    store = stores[ros_version]
    if ros_version == 1:
        name = normalize_msgtype(name)  # sensor_msgs/Imu, as ROS 1 names it, is sensor_msgs/msg/Imu
    return register_definition(store, name, text) or ros_codec(store, name, ros_version)


def read(
    path: Path,
    selectors: list[str] | None = None,
    fast: bool = True,
    progress: Any = None,
    workers: int | None = None,
) -> Recording:
    """Read an MCAP file: its topics and, when ``selectors`` are given, those fields.

    ``workers`` threads decompress the indexed chunks (default :func:`default_workers`;
    1 decompresses in the calling thread); the result does not depend on it.

    Through the summary's chunk and message indexes where they are sound; a chunk that
    does not decompress or fails its CRC is skipped with a warning. A file whose summary
    or tail is damaged is read as a stream up to the damage, with a warning saying how
    much was read.
    """
    store = _log_stores()
    warnings: list[str] = []
    size = path.stat().st_size
    if size == 0:
        raise SuspscanError(f"{path}: the file is empty")
    with open(path, "rb") as stream:
        summary = _summary(path, stream)
        if _indexed(summary):
            try:
                return _read_indexed(
                    path, stream, summary, store, selectors, fast, progress, workers or default_workers()
                )
            except _BadIndexError as err:
                warnings.append(f"the MCAP index is unusable ({err}); the file was read as a stream")
        stream.seek(0)
        rec = _read_stream(path, stream, size, store, selectors, fast, progress)
    if summary is None and not any(w.startswith("damaged MCAP file") for w in rec.warnings):
        warnings.append("the MCAP file has no summary section (an interrupted recording?); it was read as a stream")
    return Recording(rec.path, rec.format, rec.topics, rec.channels, rec.first_ns, (*warnings, *rec.warnings))


def _summary(path: Path, stream: IO[bytes]) -> Any:
    """The summary section of an MCAP file, or None where the mcap library cannot read
    one (the file is then read as a stream); raises for a file that is not MCAP."""
    if stream.read(8) != b"\x89MCAP0\r\n":
        raise SuspscanError(f"{path}: not an MCAP file (bad magic); expected an MCAP recording")
    stream.seek(0)
    try:
        return make_reader(stream).get_summary()
    except Exception:  # noqa: BLE001 - any failure of the mcap library here: read as a stream
        return None


def span_s(path: Path) -> float | None:
    """The time from an MCAP file's first message to its last [s], from its summary's
    statistics (the file is not read); None where it has no usable summary."""
    with open(path, "rb") as stream:
        summary = _summary(path, stream)
    if not _indexed(summary):
        return None
    stats = summary.statistics
    return max(0, stats.message_end_time - stats.message_start_time) / 1e9


def _indexed(summary: Any) -> bool:
    """True when a summary has what the read through the indexes needs."""
    return summary is not None and bool(summary.chunk_indexes) and summary.statistics is not None


def _read_stream(
    path: Path, stream: IO[bytes], size: int, store: Any, selectors: list[str] | None, fast: bool, progress: Any
) -> Recording:
    """Read an MCAP file record by record up to its end or its first damage."""
    # No record can be longer than the file: a damaged length field stops here.
    reader = StreamReader(stream, skip_magic=False, emit_chunks=False, validate_crcs=True, record_size_limit=size)
    topics: dict[str, dict[str, Any]] = {}
    codecs: dict[str, Codec | str] = {}
    collector = ChannelCollector(selectors or [], codecs, fast)
    warnings: list[str] = []
    count, last = 0, None
    try:
        for schema, channel, message in _messages(reader, path):
            if message.log_time > MAX_NS:
                raise LogError(f"{path}: damaged MCAP file (a log time beyond 2^63 ns)")
            count += 1
            info = topics.get(channel.topic)
            if info is None:
                codec = codecs[channel.topic] = _codec(schema, channel, store)
                info = topics[channel.topic] = {
                    "msgtype": schema.name if schema is not None else channel.message_encoding,
                    "count": 0,
                    "start": message.log_time,
                    "end": message.log_time,
                    "fields": topic_fields(codecs, channel.topic, message.data, warnings),
                }
                if collector.bind(channel.topic):
                    collector.check_decodable(path)
                if isinstance(codec, str):
                    warnings.append(f"topic {channel.topic}: {codec}")
            info["count"] += 1
            info["start"] = min(info["start"], message.log_time)
            info["end"] = max(info["end"], message.log_time)
            last = message.log_time if last is None else max(last, message.log_time)
            if channel.topic in collector.by_topic:
                collector.add(channel.topic, message.log_time, message.data)
            if progress is not None and count % 20000 == 0:
                progress(stream.tell() / size)
    except LogError as err:
        if not topics:
            raise
        first = min(t["start"] for t in topics.values())
        cause = err.__cause__
        why = "the file ends inside a record (truncated)" if isinstance(cause, EndOfFile) else reason(cause or err)
        warnings.append(
            f"damaged MCAP file: read {count} messages, {(last - first) / 1e9:.3f} s of the log, "
            f"before the damage: {why}; the rest is lost"
        )
    if count == 0:
        raise SuspscanError(f"{path}: the MCAP file holds no messages")
    channels = collector.finish() if selectors else {}
    return Recording(
        path=str(path),
        format="mcap",
        topics=tuple(
            Topic(name, t["msgtype"], t["count"], t["start"], t["end"], t["fields"])
            for name, t in sorted(topics.items())
        ),
        channels=channels,
        first_ns=min(t["start"] for t in topics.values()),
        warnings=(*warnings, *collector.warnings()),
    )


def _messages(reader: StreamReader, path: Path) -> Iterator[tuple[Any, Any, Any]]:
    """(schema, channel, message) of a stream, each record read inside the boundary."""
    schemas: dict[int, Any] = {}
    channels: dict[int, Any] = {}
    for record in guarded(reader.records, path, "damaged MCAP file"):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, McapChannel):
            channels[record.id] = record
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None:
                raise LogError(f"{path}: damaged MCAP file (a message on channel {record.channel_id}, never defined)")
            yield schemas.get(channel.schema_id), channel, record


class _BadIndexError(Exception):
    """The summary's chunk and message indexes do not describe the file."""


WINDOW_MAX = 256 << 20
"""The most bytes of a chunk record and its message indexes read at once (a larger or
implausible span is read record by record). [B]"""
GAP_MAX = 64 << 10
"""The most bytes besides a group's chunks and message indexes read with them. [B]"""


class _Window:
    """Bytes of the file read at once: a chunk record and the message indexes after it."""

    def __init__(self, start: int, data: bytes) -> None:
        self.start = start
        self.data = memoryview(data)

    @classmethod
    def read(cls, stream: IO[bytes], index: Any, size: int) -> _Window | None:
        """The span of a chunk index's chunk and message indexes, or None when it is
        implausible (beyond the file's ``size`` or WINDOW_MAX)."""
        start, span = index.chunk_start_offset, index.chunk_length + index.message_index_length
        if not (0 <= start and 0 < span <= WINDOW_MAX and start + span <= size):
            return None
        stream.seek(start)
        return cls(start, stream.read(span))

    @classmethod
    def read_group(cls, stream: IO[bytes], indexes: list[Any], size: int) -> _Window | None:
        """The span of a group's chunks and message indexes in one read, or None when it is
        implausible or holds more than a little besides them (other topics' chunks)."""
        start = min(i.chunk_start_offset for i in indexes)
        end = max(i.chunk_start_offset + i.chunk_length + i.message_index_length for i in indexes)
        own = sum(i.chunk_length + i.message_index_length for i in indexes)
        if not (0 <= start < end <= size and end - start <= min(WINDOW_MAX, own + GAP_MAX)):
            return None
        stream.seek(start)
        return cls(start, stream.read(end - start))

    def get(self, offset: int, n: int) -> memoryview | None:
        """``n`` bytes from file offset ``offset``, or None when they are not all inside."""
        at = offset - self.start
        return self.data[at : at + n] if 0 <= at and n >= 0 and at + n <= len(self.data) else None


def _window_chunk(window: _Window, index: Any) -> Chunk | None:
    """The Chunk record at a chunk index's offset, parsed from ``window`` as the mcap
    library parses it, or None unless the whole record lies inside (the library then
    reads it, with its own errors)."""
    base = index.chunk_start_offset + 1 + 8
    head = window.get(base, 8 + 8 + 8 + 4 + 4)
    if head is None:
        return None
    start_time, end_time, uncompressed_size, crc, name_length = struct.unpack("<QQQII", head)
    name = window.get(base + 32, name_length)
    size = window.get(base + 32 + name_length, 8)
    if name is None or size is None:
        return None
    (data_length,) = struct.unpack("<Q", size)
    data = window.get(base + 40 + name_length, data_length) if data_length else memoryview(b"")
    if data is None:
        return None
    try:
        compression = str(name, "utf-8")
    except UnicodeDecodeError:
        return None
    return Chunk(
        compression=compression,
        data=bytes(data),
        message_end_time=end_time,
        message_start_time=start_time,
        uncompressed_crc=crc,
        uncompressed_size=uncompressed_size,
    )


def _chunk_record(path: Path, stream: IO[bytes], index: Any) -> Chunk:
    """The Chunk record (compressed) that a chunk index points at, through the mcap library."""
    with library_call(path, f"damaged MCAP chunk at byte {index.chunk_start_offset}"):
        stream.seek(index.chunk_start_offset + 1 + 8)
        return Chunk.read(ReadDataStream(stream))


def _inflate(path: Path, offset: int, chunk: Chunk) -> bytes:
    """The decompressed records of a chunk, checked against its size and CRC.

    Safe in a worker thread: it touches no file, and zstandard and lz4 release the GIL
    while they work. The CRC-32 (MCAP's is zlib's) is ISA-L's: over the 2.5 GB of an
    hour of two Imus at 1 kHz, zlib's took about a second, ISA-L's a fifth of that.
    """
    with library_call(path, f"damaged MCAP chunk at byte {offset}"):
        if chunk.compression == "zstd":
            data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            data = lz4.frame.decompress(chunk.data)
        elif chunk.compression == "":
            data = bytes(chunk.data)
        else:
            raise SuspscanError(
                f"{path}: MCAP chunk compression {chunk.compression!r} is not supported (zstd and lz4 are)"
            )
    if len(data) != chunk.uncompressed_size or (chunk.uncompressed_crc and crc32(data) != chunk.uncompressed_crc):
        raise LogError(f"{path}: damaged MCAP chunk at byte {offset} (CRC or size mismatch)")
    return data


def _chunk_data(path: Path, stream: IO[bytes], index: Any) -> np.ndarray:
    """The decompressed records of one chunk, checked against its CRC."""
    return np.frombuffer(_inflate(path, index.chunk_start_offset, _chunk_record(path, stream, index)), np.uint8)


def _message_index(
    stream: IO[bytes], index: Any, channel_id: int, window: _Window | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(log times [ns], record offsets [B]) of one channel's MessageIndex record in a chunk.

    The record (opcode 0x07, u64 length, u16 channel, then an array of (u64 log time, u64
    offset) pairs behind its u32 byte length) is read as one numpy array: the mcap
    library's parser reads it a field at a time, which took most of the ingest of a
    one-hour log. From ``window`` when the record lies inside it, else from the file.
    """
    offset = index.message_index_offsets[channel_id]
    if not 0 <= offset < 1 << 63:  # beyond what a file offset can be: seek() would raise
        raise _BadIndexError("a message index does not parse: its offset lies beyond any file")
    head = None if window is None else window.get(offset, 15)
    if head is None:
        stream.seek(offset)
        head = stream.read(1 + 8 + 2 + 4)
    if len(head) < 15 or head[0] != 0x07:
        raise _BadIndexError("a message index does not parse: no MessageIndex record at its offset")
    length, channel, size = struct.unpack_from("<QHI", head, 1)
    if channel != channel_id or size % 16 or size + 6 > length:
        raise _BadIndexError("a message index does not parse: its channel or lengths do not match")
    body = None if window is None else window.get(offset + 15, size)
    if body is None:
        stream.seek(offset + 15)
        body = stream.read(size)
    if len(body) < size:
        raise _BadIndexError("a message index does not parse: the file ends inside it")
    entries = np.frombuffer(body, dtype="<u8").reshape(-1, 2)
    if entries.size and entries.max() > MAX_NS:
        raise _BadIndexError("a message index holds a time or offset beyond 2^63")
    signed = entries.view("<i8")  # below 2^63: the same numbers, without a copy
    return signed[:, 0], signed[:, 1]


_RECORD_FIELDS = ((0, "u1"), (1, "<i8"), (9, "<u2"), (15, "<i8"), (0, "<u8"), (7, "<u4"))
"""A Message record's opcode, length, channel and log time (byte offset, numpy type; the
u64 fields read as int64, as :func:`_records` casts them), and its first 11 bytes as two
words."""


def _records(
    data: np.ndarray, channel_id: int, times: np.ndarray, offsets: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(log times, payload starts, payload lengths) of the Message records that a
    channel's index entries point at in a decompressed chunk.

    Each entry must point at a Message record (opcode 0x05, u64 length, u16 channel, u32
    sequence, u64 log and publish times, then the payload) of that channel and log time
    whose payload ends inside the chunk; each field is one gather over all records.
    """
    return _lattice_records(data, channel_id, times, offsets, lattice_step(offsets))[:3]


def _lattice_records(
    data: np.ndarray, channel_id: int, times: np.ndarray, offsets: np.ndarray, step: int | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int | None]:
    """:func:`_records` of offsets ``step`` bytes apart (:func:`lattice_step`, None when
    they are not), with the step."""
    if offsets.size == 0:
        return times, offsets, offsets, None
    lo, hi = (offsets[0], offsets[-1]) if step is not None else (offsets.min(), offsets.max())
    if lo < 0 or hi + 31 > data.size:
        raise _BadIndexError("a message index points past its chunk")
    view = None if step is None else strided_fields(data, int(lo), step, len(offsets), _RECORD_FIELDS)
    if view is not None:
        # Records on one lattice (nearly always): each field is one strided view. Records
        # of one length share their first 11 bytes (opcode, length, channel): two
        # comparisons check them all, and the first record's length bounds every payload.
        first = data[int(lo) : int(lo) + 11]
        size = int(first[1:9].view("<i8")[0])
        if (
            first[0] == 0x05
            and int(first[9:11].view("<u2")[0]) == channel_id
            and (view["f4"] == view["f4"][0]).all()
            and (view["f5"] == view["f5"][0]).all()
            and size >= 22
            and int(hi) + 31 + size - 22 <= data.size
        ):
            if not (view["f3"] == times).all():
                raise _BadIndexError("a message index entry does not point at its message")
            return times, offsets + 31, np.full(len(offsets), size - 22, np.int64), step
        opcodes, sizes, channels, log_times = view["f0"], view["f1"], view["f2"], view["f3"]
    else:
        runs = offset_runs(offsets)
        opcodes = gather(data, offsets, "u1", runs)
        sizes = gather(data, offsets + 1, "<u8", runs, np.int64)
        channels = gather(data, offsets + 9, "<u2", runs)
        log_times = gather(data, offsets + 15, "<u8", runs, np.int64)
    lengths = sizes - 22
    if not (
        (opcodes == 0x05).all()
        and (channels == channel_id).all()
        and np.array_equal(log_times, times)
        and lengths.min() >= 0
        and (offsets + 31 + lengths <= data.size).all()
    ):
        raise _BadIndexError("a message index entry does not point at its message")
    return times, offsets + 31, lengths, step


def _indexed_messages(
    path: Path, stream: IO[bytes], index: Any, channel_id: int, data: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(log times, payload starts, payload lengths) of one channel's messages in a chunk."""
    return _records(data, channel_id, *_message_index(stream, index, channel_id))


GROUP_BYTES = 8 << 20
"""Decompressed chunk bytes decoded together (:func:`_collect_indexed`): 8 MiB, as fewer
groups cost less (each block's fixed checks); a group's buffer is held once per group in
flight. [B]"""

Blocks = dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, Gathered | None]]
"""Per channel id, its messages in a group's records, in log order: (log times, payload
starts, lengths, the fields gathered by the fast path or None)."""


@dataclass
class _Job:
    """A group of consecutive chunks, read from the file, to be decoded together.

    ``chunks`` holds each chunk's offset, its Chunk record (or why it could not be read)
    and the wanted channels' index entries (or why they do not parse, raised only when
    the chunk itself is sound, as a serial read would). ``places`` holds where each
    channel's messages are expected in its topic's reserved arrays, were no chunk of
    the group damaged.
    """

    chunks: list[tuple[int, Chunk | LogError, dict[int, tuple[np.ndarray, np.ndarray] | _BadIndexError]]]
    last: int  # the position of the group's last chunk among the file's chunks
    places: dict[int, int] = dataclasses.field(default_factory=dict)


def _read_job(
    path: Path, stream: IO[bytes], group: list[tuple[int, Any]], wanted: dict[int, str], size: int | None = None
) -> _Job:
    """Read a group's chunk records and message indexes (in the calling thread: the file
    is not shared with the workers); ``size`` is the file's [B], asked of the system when
    not given."""
    job = _Job([], group[-1][0])
    if size is None:
        size = os.fstat(stream.fileno()).st_size
    # One read for the group's chunks and message indexes where they follow one another,
    # else one per chunk where the index's lengths are plausible; whatever does not lie
    # inside is read record by record (a window only saves reads of the same bytes).
    shared = _Window.read_group(stream, [index for _, index in group], size)
    for _, index in group:
        entries: dict[int, tuple[np.ndarray, np.ndarray] | _BadIndexError] = {}
        window = shared or _Window.read(stream, index, size)
        try:
            chunk: Chunk | LogError | None = None if window is None else _window_chunk(window, index)
            if chunk is None:
                chunk = _chunk_record(path, stream, index)
        except LogError as err:
            chunk = err
        else:
            for cid in index.message_index_offsets:
                if cid in wanted:
                    try:
                        entries[cid] = _message_index(stream, index, cid, window)
                    except _BadIndexError as err:
                        entries[cid] = err
        job.chunks.append((index.chunk_start_offset, chunk, entries))
    return job


def _place(job: _Job, wanted: dict[int, str], cursor: dict[str, int]) -> None:
    """Where each channel's messages of a group go in its topic's reserved arrays, the
    groups placed one after the other from ``cursor`` (each topic's messages so far,
    advanced here): the channels in the order :func:`_decode_job` meets them."""
    for cid, n in _counts(job).items():
        topic = wanted[cid]
        job.places[cid] = cursor.get(topic, 0)
        cursor[topic] = job.places[cid] + n


def _counts(job: _Job) -> dict[int, int]:
    """Each wanted channel's index entries in a group's chunks, in the order met."""
    counts: dict[int, int] = {}
    for _, _, entries in job.chunks:
        for cid, found in entries.items():
            counts[cid] = counts.get(cid, 0) + (0 if isinstance(found, _BadIndexError) else len(found[0]))
    return counts


class _GroupData:
    """A group's decompressed chunks, one after the other in one buffer (a view of a
    :class:`_Buffers` array, handed back once the collector is done with the group)."""

    def __init__(self, data: np.ndarray, owner: np.ndarray | None = None) -> None:
        self.data = data
        self.owner = owner  # the pooled array ``data`` is a view of

    def __call__(self) -> np.ndarray:
        return self.data


class _Buffers:
    """Arrays that groups are decompressed into, reused from group to group: a fresh
    array for each group had its pages faulted in and zeroed by the kernel each time
    (2.6 GB over an hour of two Imus at 1 kHz). At most one array per group in flight."""

    def __init__(self) -> None:
        self._free: list[np.ndarray] = []

    def take(self, size: int) -> np.ndarray:
        """An array of at least ``size`` bytes (safe in a worker thread: list.pop is atomic)."""
        try:
            buf = self._free.pop()
        except IndexError:
            buf = np.empty(0, np.uint8)
        if len(buf) < size:
            buf = np.empty(size + size // 4, np.uint8)  # room for the next, slightly larger group
        return buf

    def give(self, data: _GroupData) -> None:
        """Take back a group's array, once nothing refers to its bytes any more."""
        if data.owner is not None:
            self._free.append(data.owner)
            data.owner = None


STREAMED_MAX = WINDOW_MAX
"""The most bytes of zstd chunks decompressed straight into one group's buffer, as their
records state their sizes; the chunks beyond are decompressed on their own first, so that
damaged sizes cannot make the buffer huge. [B]"""


def _zstd_into(chunk: Chunk, out: memoryview) -> bool:
    """Decompress a zstd chunk into ``out`` (its stated uncompressed size); True when the
    frame held exactly that many bytes, ended there and its CRC matches. Anything else
    (a damaged chunk) is left to :func:`_inflate`, which says why as a serial read would."""
    try:
        reader = zstandard.ZstdDecompressor().stream_reader(chunk.data, read_size=len(chunk.data) or 1)
        got = 0
        while got < len(out):
            n = reader.readinto(out[got:])
            if n == 0:
                return False
            got += n
        if reader.read(1):
            return False
    except Exception:  # noqa: BLE001 - any failure: _inflate says what it is
        return False
    return not chunk.uncompressed_crc or crc32(out) == chunk.uncompressed_crc


Piece = tuple[int, int, dict[int, tuple[np.ndarray, np.ndarray] | _BadIndexError]]
"""A decompressed chunk of a group: where it starts in the group's buffer, its size [B],
and the wanted channels' index entries in it."""


def _inflate_group(
    path: Path, job: _Job, buffers: _Buffers
) -> tuple[np.ndarray, np.ndarray, list[Piece], list[tuple[int, str]]]:
    """A group's sound chunks decompressed one after the other into one pooled array:
    (the array, the view of the bytes used, the chunks placed, the damaged chunks with
    their reasons in file order)."""
    reasons: dict[int, str] = {}
    raws: dict[int, bytes] = {}  # chunks decompressed on their own first
    streamed = 0
    for k, (offset, chunk, _) in enumerate(job.chunks):
        try:
            if isinstance(chunk, LogError):
                raise chunk
            if chunk.compression == "zstd" and streamed + chunk.uncompressed_size <= STREAMED_MAX:
                streamed += chunk.uncompressed_size
                continue
            raws[k] = _inflate(path, offset, chunk)
        except LogError as err:
            reasons[k] = str(err).removeprefix(f"{path}: ")
    owner = buffers.take(streamed + sum(map(len, raws.values())))
    view = memoryview(owner)
    pieces: list[Piece] = []
    base = 0
    for k, (offset, chunk, entries) in enumerate(job.chunks):
        if k in reasons:
            continue
        raw = raws.get(k)
        if raw is None:
            n = chunk.uncompressed_size
            if not _zstd_into(chunk, view[base : base + n]):
                try:
                    raw = _inflate(path, offset, chunk)  # the reason, or (should the stream differ) the bytes
                except LogError as err:
                    reasons[k] = str(err).removeprefix(f"{path}: ")
                    continue
        if raw is not None:
            view[base : base + len(raw)] = raw
        n = chunk.uncompressed_size
        pieces.append((base, n, entries))
        base += n
    damaged = [(job.chunks[k][0], reasons[k]) for k in sorted(reasons)]
    return owner, owner[:base], pieces, damaged


Records = tuple[np.ndarray, np.ndarray, np.ndarray, int | None]
"""One channel's records in a group: (log times [ns], payload starts [B] in the group's
buffer, payload lengths [B], the lattice step [B] of the starts or None)."""


def _group_records(data: np.ndarray, pieces: list[Piece], cid: int) -> Records | None:
    """:func:`_lattice_records` of one channel over all of a group's chunks at once, in
    the group's buffer (starts counted from its beginning); None unless every chunk's
    entries are sound (the chunk by chunk check then says which is not, and why).

    The records of chunks that follow one another without a gap lie on one lattice
    (nearly always): one strided view checks them all, each chunk's bounds checked at its
    first and last record."""
    found = [(base, size, entries[cid]) for base, size, entries in pieces if cid in entries]
    if any(isinstance(f, _BadIndexError) for _, _, f in found):
        return None
    counts = [len(f[0]) for _, _, f in found]
    times = np.concatenate([f[0] for _, _, f in found])
    local = np.concatenate([f[1] for _, _, f in found])
    if not len(local):
        return times, local, local, None
    at = local + np.repeat(np.array([base for base, _, _ in found], np.int64), counts)
    step = lattice_step(at)
    if step is not None:
        # Increasing offsets: each chunk's first and last are its least and greatest.
        spans = [(int(f[1][0]), int(f[1][-1]), size) for _, size, f in found if len(f[1])]
        if any(lo < 0 or hi + 31 > size for lo, hi, size in spans):
            return None
        view = strided_fields(data, int(at[0]), step, len(at), _RECORD_FIELDS)
        first = data[int(at[0]) : int(at[0]) + 11]
        length = int(first[1:9].view("<i8")[0]) - 22
        if (
            view is not None
            and first[0] == 0x05
            and int(first[9:11].view("<u2")[0]) == cid
            and (view["f4"] == view["f4"][0]).all()
            and (view["f5"] == view["f5"][0]).all()
            and length >= 0
            and all(hi + 31 + length <= size for _, hi, size in spans)
            and (view["f3"] == times).all()
        ):
            return times, at + 31, np.full(len(at), length, np.int64), step
    ends = np.repeat(np.array([size for _, size, _ in found], np.int64), counts)  # each record's chunk size
    if local.min() < 0 or not (local + 31 <= ends).all():
        return None
    runs = offset_runs(at)
    lengths = gather(data, at + 1, "<u8", runs, np.int64) - 22
    if not (
        (gather(data, at, "u1", runs) == 0x05).all()
        and (gather(data, at + 9, "<u2", runs) == cid).all()
        and np.array_equal(gather(data, at + 15, "<u8", runs, np.int64), times)
        and lengths.min() >= 0
        and (local + 31 + lengths <= ends).all()
    ):
        return None
    return times, at + 31, lengths, step


def _decode_job(
    path: Path, job: _Job, collector: ChannelCollector, wanted: dict[int, str], buffers: _Buffers
) -> tuple[_GroupData, Blocks, list[tuple[int, str]]]:
    """Decompress and check a group of chunks (in a worker thread): their records one
    after the other in one buffer, each wanted channel's messages in them, the fields of
    those the fast path serves (written into the reserved arrays), and the damaged
    chunks with their reasons.

    Each channel's messages are checked and gathered over the whole group at once (a
    few numpy calls a group, not a chunk: the GIL is held less); a group whose entries
    do not all check out is checked chunk by chunk, as a serial read raises."""
    owner, data, pieces, damaged = _inflate_group(path, job, buffers)
    gatherers = {cid: collector.gatherer(wanted[cid], n, job.places.get(cid)) for cid, n in _counts(job).items()}
    order = list(dict.fromkeys(cid for _, _, entries in pieces for cid in entries))
    at_once = {cid: _group_records(data, pieces, cid) for cid in order}
    records = {cid: r for cid, r in at_once.items() if r is not None}
    if len(records) < len(at_once):
        records = _chunk_records(data, pieces)
    blocks: Blocks = {}
    for cid, (times, starts, lengths, step) in records.items():
        gatherer = gatherers.get(cid)
        if gatherer is not None:
            gatherer.add(data, starts, lengths, step, times)
        blocks[cid] = (times, starts, lengths, None if gatherer is None else gatherer.result())
    return _GroupData(data, owner), blocks, damaged


def _chunk_records(data: np.ndarray, pieces: list[Piece]) -> dict[int, Records]:
    """Each channel's records in a group, checked chunk by chunk in file order (raising
    the first chunk's error, as a serial read does), with no lattice step."""
    found_parts: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    for base, size, entries in pieces:
        chunk = data[base : base + size]
        for cid, found in entries.items():
            if isinstance(found, _BadIndexError):
                raise found
            times, starts, lengths, _ = _lattice_records(chunk, cid, *found, lattice_step(found[1]))
            found_parts.setdefault(cid, []).append((times, starts + base, lengths))
    return {
        cid: (*(np.concatenate([p[k] for p in parts]) for k in range(3)), None) for cid, parts in found_parts.items()
    }


def _add_group(collector: ChannelCollector, wanted: dict[int, str], data: _GroupData, blocks: Blocks) -> None:
    """Hand a decoded group to the collector as one block per channel, in log order."""
    collector.add_gathered([(wanted[cid], t, data, s, n, got) for cid, (t, s, n, got) in blocks.items()])


MAX_RESERVED = 1 << 32
"""The most messages reserved for a topic, whatever a summary states (more are kept as
blocks): 4.3 billion, 50 days at 1 kHz. [-]"""
MESSAGE_RECORD_MIN = 31
"""The least bytes of an MCAP message record: opcode, length, channel, sequence and two times. [B]"""


def _expected_counts(summary: Any, wanted: dict[int, str]) -> dict[str, int]:
    """Each wanted topic's message count as the file's statistics state it, at most what
    its chunks' decompressed sizes can hold (a damaged or hostile summary reserves no
    more than the chunks could)."""
    counts: dict[str, int] = {}
    room: dict[str, int] = {}
    stated = summary.statistics.channel_message_counts if summary.statistics else {}
    for cid, topic in wanted.items():
        counts[topic] = counts.get(topic, 0) + int(stated.get(cid, 0))
    for index in summary.chunk_indexes:
        for topic in {wanted[c] for c in index.message_index_offsets if c in wanted}:
            room[topic] = room.get(topic, 0) + index.uncompressed_size // MESSAGE_RECORD_MIN
    return {topic: max(0, min(n, room.get(topic, 0), MAX_RESERVED)) for topic, n in counts.items()}


def _index_spans(summary: Any) -> dict[int, list[int]]:
    """Each channel's [first, last] log time over the chunk indexes. [ns]"""
    spans: dict[int, list[int]] = {}
    for index in summary.chunk_indexes:
        if max(index.message_start_time, index.message_end_time) > MAX_NS:
            raise _BadIndexError("a chunk index holds a time beyond 2^63 ns")
        for cid in index.message_index_offsets:
            lo, hi = spans.get(cid, [index.message_start_time, index.message_end_time])
            spans[cid] = [min(lo, index.message_start_time), max(hi, index.message_end_time)]
    return spans


def _safe_chunk(path: Path, stream: IO[bytes], index: Any, damaged: dict[int, str]) -> np.ndarray | None:
    """A chunk's decompressed bytes, or None for a damaged chunk (its reason noted in ``damaged``)."""
    try:
        return _chunk_data(path, stream, index)
    except LogError as err:
        damaged[index.chunk_start_offset] = str(err).removeprefix(f"{path}: ")
        return None


def _first_fields(
    path: Path,
    stream: IO[bytes],
    summary: Any,
    cid: int,
    codecs: dict[str, Codec | str],
    warnings: list[str],
    damaged: dict[int, str],
) -> tuple[str, ...]:
    """A topic's numeric fields, from its first message in the first chunk that holds channel ``cid``."""
    topic = summary.channels[cid].topic
    first = next(i for i in summary.chunk_indexes if cid in i.message_index_offsets)
    data = _safe_chunk(path, stream, first, damaged)
    if data is None:
        return ()
    _, starts, lengths = _indexed_messages(path, stream, first, cid, data)
    if not len(starts):
        return ()
    return topic_fields(codecs, topic, data[starts[0] : starts[0] + lengths[0]].tobytes(), warnings)


def _indexed_topics(
    path: Path,
    stream: IO[bytes],
    summary: Any,
    store: Any,
    by_topic: dict[str, list[int]],
    warnings: list[str],
    damaged: dict[int, str],
) -> tuple[list[Topic], dict[str, Codec | str]]:
    """The listing of an indexed MCAP file (topics with messages, in name order) and each topic's codec."""
    counts = summary.statistics.channel_message_counts
    spans = _index_spans(summary)
    codecs: dict[str, Codec | str] = {}
    topics = []
    for topic, cids in sorted(by_topic.items()):
        count = sum(counts.get(c, 0) for c in cids)
        present = [c for c in cids if c in spans]
        if not count or not present:
            continue
        channel = summary.channels[cids[0]]
        schema = summary.schemas.get(channel.schema_id)
        codecs[topic] = _codec(schema, channel, store)
        fields: tuple[str, ...] = ()
        if isinstance(codecs[topic], str):
            warnings.append(f"topic {topic}: {codecs[topic]}")
        else:
            fields = _first_fields(path, stream, summary, present[0], codecs, warnings, damaged)
        start = min(spans[c][0] for c in present)
        end = max(spans[c][1] for c in present)
        topics.append(Topic(topic, schema.name if schema else channel.message_encoding, count, start, end, fields))
    return topics, codecs


def _groups(summary: Any, wanted: dict[int, str], group_bytes: int | None = None) -> list[list[tuple[int, Any]]]:
    """The chunks that hold wanted channels, in file order, in groups of about
    ``group_bytes`` decompressed (default GROUP_BYTES; a group ends with the chunk that
    reaches it), each chunk with its position among all chunks."""
    limit = GROUP_BYTES if group_bytes is None else group_bytes
    chunks = sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset)
    groups: list[list[tuple[int, Any]]] = [[]]
    size = 0
    for k, index in enumerate(chunks):
        if not any(cid in wanted for cid in index.message_index_offsets):
            continue
        if size >= limit:
            groups.append([])
            size = 0
        groups[-1].append((k, index))
        size += index.uncompressed_size
    return [g for g in groups if g]


def default_workers() -> int:
    """Threads that decompress MCAP chunks: two, or one on a one-core machine."""
    return min(2, os.cpu_count() or 1)


Decoded = tuple[_GroupData, Blocks, list[tuple[int, str]], int]
"""A decoded group of chunks: its data, each wanted channel's block (with the fields the
workers gathered), its damaged chunks with their reasons, and the position of its last
chunk among the file's chunks."""


def _decoded_groups(
    path: Path,
    stream: IO[bytes],
    summary: Any,
    collector: ChannelCollector,
    wanted: dict[int, str],
    workers: int,
    buffers: _Buffers,
    group_bytes: int | None = None,
) -> Iterator[Decoded]:
    """The wanted channels' chunks decoded in groups (of ``group_bytes``, default
    GROUP_BYTES), in file order.

    Chunks are decoded in groups of GROUP_BYTES: with many topics a chunk holds few
    messages of each, and every block handed to the collector costs a fixed amount.
    With ``workers`` > 1 the groups are decompressed and gathered on that many threads
    while this one reads the file; at most ``workers + 1`` groups are in flight, so
    memory stays bounded, and they are yielded in file order, for the caller to hand to
    the collector (:func:`_add_group`) or, later, to consume block by block.
    """
    cursor: dict[str, int] = {}
    # Once, not per group: each call that lets go of the GIL waits to take it back from
    # the workers.
    size = os.fstat(stream.fileno()).st_size

    def read_job(group: list[tuple[int, Any]]) -> _Job:
        job = _read_job(path, stream, group, wanted, size)
        _place(job, wanted, cursor)
        return job

    groups = _groups(summary, wanted, group_bytes)
    if workers <= 1:
        for group in groups:
            job = read_job(group)
            yield (*_decode_job(path, job, collector, wanted, buffers), job.last)
        return
    pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="suspscan-mcap")
    try:
        pending: deque[tuple[Future, int]] = deque()
        for group in groups:
            job = read_job(group)
            pending.append((pool.submit(_decode_job, path, job, collector, wanted, buffers), job.last))
            if len(pending) > workers:
                future, last = pending.popleft()
                yield (*future.result(), last)
        while pending:
            future, last = pending.popleft()
            yield (*future.result(), last)
    finally:
        # On an error, the groups not yet started are dropped, the running ones awaited.
        pool.shutdown(wait=True, cancel_futures=True)


def _collect_indexed(
    path: Path,
    stream: IO[bytes],
    summary: Any,
    collector: ChannelCollector,
    wanted: dict[int, str],
    damaged: dict[int, str],
    progress: Any,
    workers: int,
) -> None:
    """Hand the wanted channels' messages to the collector, group by group in file order."""
    total = len(summary.chunk_indexes)
    # Closed at once on an error, so that the workers are stopped before it propagates.
    buffers = _Buffers()
    with closing(_decoded_groups(path, stream, summary, collector, wanted, workers, buffers)) as decoded:
        for data, blocks, bad, last in decoded:
            damaged.update(bad)
            _add_group(collector, wanted, data, blocks)
            buffers.give(data)  # the collector keeps no view of the group's bytes
            if progress is not None:
                progress((last + 1) / total)


def _read_indexed(
    path: Path,
    stream: IO[bytes],
    summary: Any,
    store: Any,
    selectors: list[str] | None,
    fast: bool,
    progress: Any,
    workers: int,
) -> Recording:
    """Read an MCAP file through its summary: chunk indexes and message indexes."""
    warnings: list[str] = []
    damaged: dict[int, str] = {}
    listing = _Listing.read(path, stream, summary, store, warnings, damaged)
    topics = listing.topics
    channels: dict[str, Channel] = {}
    if selectors:
        collector, wanted = listing.collector(path, selectors, fast)
        collector.reserve(_expected_counts(summary, wanted))
        _collect_indexed(path, stream, summary, collector, wanted, damaged, progress, workers)
        channels = collector.finish()
        warnings += collector.warnings()
    warnings += _skipped(damaged)
    return Recording(
        str(path),
        "mcap",
        tuple(topics),
        channels,
        min(t.start_ns for t in topics),
        tuple(warnings),
    )


def _skipped(damaged: dict[int, str]) -> list[str]:
    """The warnings of the damaged chunks, in the order met."""
    return [f"{why}: its messages are skipped" for why in damaged.values()]


@dataclass(frozen=True)
class _Listing:
    """An indexed MCAP file's channel ids per topic, its topics (with messages, in name
    order) and each topic's codec, from the summary and each topic's first message."""

    by_topic: dict[str, list[int]]
    topics: list[Topic]
    codecs: dict[str, Codec | str]

    @classmethod
    def read(
        cls, path: Path, stream: IO[bytes], summary: Any, store: Any, warnings: list[str], damaged: dict[int, str]
    ) -> _Listing:
        by_topic: dict[str, list[int]] = {}
        for cid, channel in summary.channels.items():
            by_topic.setdefault(channel.topic, []).append(cid)
        topics, codecs = _indexed_topics(path, stream, summary, store, by_topic, warnings, damaged)
        if not topics:
            raise SuspscanError(f"{path}: the MCAP file holds no messages")
        return cls(by_topic, topics, codecs)

    def collector(self, path: Path, selectors: list[str], fast: bool) -> tuple[ChannelCollector, dict[int, str]]:
        """A collector with the selectors bound (raising for a topic that cannot be
        decoded), and the channel ids it wants with their topics."""
        collector = ChannelCollector(selectors, self.codecs, fast)
        collector.bind_all([t.name for t in self.topics])
        collector.check_decodable(path)
        return collector, {cid: topic for topic in collector.topics for cid in self.by_topic[topic]}


class IndexedChunks:
    """An indexed MCAP file read piece by piece, one group of chunks at a time
    (:func:`_groups`: about ``group_bytes`` decompressed), through the decoder of
    :func:`read`; see :func:`open_chunks`.

    ``head`` is the Recording :func:`read` gives, but with every channel's arrays empty
    (their types, header stamps or None, frame and message type as the whole read's)
    and the warnings known before the messages are read (those of the listing and of a
    damaged first chunk of a topic). :meth:`pieces` yields, per group, every selector's
    channel with the group's samples; their concatenation is :func:`read`'s arrays.
    After a complete pass, ``warnings`` holds all of :func:`read`'s warnings (messages
    that do not decode and damaged chunks are known only as they are met).
    """

    def __init__(
        self,
        path: Path,
        summary: Any,
        listing: _Listing,
        head: Recording,
        listed: list[str],
        damaged: dict[int, str],
        selectors: list[str],
        fast: bool,
        workers: int,
        group_bytes: int | None,
    ) -> None:
        self.path = path
        self.head = head
        self.warnings: tuple[str, ...] | None = None
        self._summary = summary
        self._listing = listing
        self._listed = listed
        self._damaged = damaged
        self._selectors = selectors
        self._fast = fast
        self._workers = workers
        self._group_bytes = group_bytes

    def pieces(self) -> Iterator[dict[str, Channel]]:
        """Every selector's channel per group of chunks, in file order: each holds the
        group's samples (empty arrays where it has none). At most ``workers + 1``
        groups are in flight (``workers`` threads decompress them), so memory stays
        bounded by a few groups, whatever the file's length; each call reads the file
        again.

        Raises :class:`SuspscanError` where a message index turns out unusable (the
        whole read then reads the file as a stream instead)."""
        damaged = dict(self._damaged)
        collector, wanted = self._listing.collector(self.path, self._selectors, self._fast)
        buffers = _Buffers()
        if self._selectors:
            with open(self.path, "rb") as stream:
                groups = _decoded_groups(
                    self.path,
                    stream,
                    self._summary,
                    collector,
                    wanted,
                    self._workers,
                    buffers,
                    self._group_bytes,
                )
                with closing(groups) as decoded:
                    try:
                        for data, blocks, bad, _ in decoded:
                            damaged.update(bad)
                            _add_group(collector, wanted, data, blocks)
                            buffers.give(data)  # the collector keeps no view of the group's bytes
                            yield collector.take()
                    except _BadIndexError as err:
                        raise SuspscanError(
                            f"{self.path}: the MCAP index is unusable ({err}); read the file whole (read_log), "
                            "which reads it as a stream"
                        ) from err
        self.warnings = (*self._listed, *collector.warnings(), *_skipped(damaged))


def open_chunks(
    path: Path,
    selectors: list[str] | None,
    fast: bool = True,
    workers: int | None = None,
    group_bytes: int | None = None,
) -> IndexedChunks | None:
    """An MCAP file opened for a read piece by piece through its indexes, or None where
    :func:`read` would read it as a stream (no summary, no chunk indexes or statistics,
    an unusable index met while listing or in the first groups).

    Raises what :func:`read` raises up front (not an MCAP file, empty, no messages, a
    selected topic that cannot be decoded, a selector naming a field its topic lacks:
    :class:`~suspscan.formats.decode.FieldError`). The channels' metadata come from
    their topics' first blocks: the groups are decoded from the start (in this thread)
    until every selected topic's first block has been met, usually in the first group.
    """
    size = path.stat().st_size
    if size == 0:
        raise SuspscanError(f"{path}: the file is empty")
    selectors = list(selectors or [])
    store = _log_stores()
    warnings: list[str] = []
    damaged: dict[int, str] = {}
    with open(path, "rb") as stream:
        summary = _summary(path, stream)
        if not _indexed(summary):
            return None
        try:
            listing = _Listing.read(path, stream, summary, store, warnings, damaged)
            channels = _head_channels(path, stream, summary, listing, selectors, fast, group_bytes) if selectors else {}
        except _BadIndexError:
            return None
    head = Recording(
        str(path),
        "mcap",
        tuple(listing.topics),
        channels,
        min(t.start_ns for t in listing.topics),
        (*warnings, *_skipped(damaged)),
    )
    workers = workers or default_workers()
    return IndexedChunks(path, summary, listing, head, warnings, damaged, selectors, fast, workers, group_bytes)


def _head_channels(
    path: Path,
    stream: IO[bytes],
    summary: Any,
    listing: _Listing,
    selectors: list[str],
    fast: bool,
    group_bytes: int | None,
) -> dict[str, Channel]:
    """Every selector's channel with empty arrays, as the whole read gives it: the
    groups (those the pass will read) decoded from the start until each selected
    topic's first block is extracted (which fixes its header stamps and frame), their
    samples dropped."""
    collector, wanted = listing.collector(path, selectors, fast)
    unknown = set(collector.topics)
    buffers = _Buffers()
    with closing(_decoded_groups(path, stream, summary, collector, wanted, 1, buffers, group_bytes)) as decoded:
        for data, blocks, _, _ in decoded:
            _add_group(collector, wanted, data, blocks)
            buffers.give(data)
            collector.take()
            unknown = {t for t in unknown if not collector.extracted(t)}
            if not unknown:
                break
    return collector.take()  # nothing added since the last: every channel empty
