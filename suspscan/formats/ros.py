"""ROS message pieces shared by the MCAP and bag formats: typestores, the Imu messages
the writers produce, the fault-label topic, codecs of bag connections, and the copy and
target reading that ``inject`` uses on bags."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from suspscan.datatypes import SensorLog
from suspscan.errors import SuspscanError
from suspscan.formats.base import Fields, Targets, advance, guarded, labels_due, library_call, received
from suspscan.formats.decode import Codec, get_path, is_number, kind_of, register_definition, ros_codec, set_path
from suspscan.selectors import FieldPath, format_field_path, resolve, split_for_writing

IMU = "sensor_msgs/msg/Imu"
FLOAT64 = "std_msgs/msg/Float64"
"""The type of a ride-height channel suspscan writes: data = the reading. [m]"""
LABELS = "std_msgs/msg/UInt8MultiArray"
LABEL_TOPIC = "/suspscan/fault_labels"
"""Ground truth in a ROS log: UInt8MultiArray data = [sprung_fault, unsprung_fault],
published at the first sample and at every change."""

_TYPESTORES: dict[int, Any] = {}


def typestore(ros_version: int) -> Any:
    """The rosbags typestore of the messages suspscan writes (ROS 1 Noetic or ROS 2
    Humble definitions); nothing read from a log is registered into it."""
    if ros_version not in _TYPESTORES:
        _TYPESTORES[ros_version] = get_typestore(Stores.ROS1_NOETIC if ros_version == 1 else Stores.ROS2_HUMBLE)
    return _TYPESTORES[ros_version]


def imu_field(selector: str) -> tuple[str, str]:
    """Topic and axis of a selector the writers can produce (an Imu linear acceleration)."""
    topic, path = split_for_writing(selector)
    if len(path) != 2 or path[0] != "linear_acceleration" or path[1] not in ("x", "y", "z"):
        raise SuspscanError(
            f"selector {selector!r}: the log writers produce sensor_msgs/Imu, so the field must be "
            "linear_acceleration.x, .y or .z"
        )
    return topic, str(path[1])


def height_topic(selector: str) -> str:
    """Topic of a ride-height selector the writers can produce (a Float64's ``data``)."""
    topic, path = split_for_writing(selector)
    if tuple(path) != ("data",):
        raise SuspscanError(
            f"selector {selector!r}: the log writers produce a ride height as std_msgs/Float64, so the field "
            "must be data"
        )
    return topic


def height_messages(ros_version: int, values: np.ndarray) -> Iterator[Any]:
    """Float64 messages carrying a ride-height reading ``values`` [m]; the type has no
    header, so the log time is the only stamp."""
    float64 = typestore(ros_version).types[FLOAT64]
    return (float64(data=v) for v in values.tolist())


def _stamp(types: dict[str, Any], ns: int) -> Any:
    return types["builtin_interfaces/msg/Time"](sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def imu_messages(
    ros_version: int,
    stamps_ns: np.ndarray,
    values: np.ndarray,
    axis: str,
    frame_id: str,
    others: dict[str, np.ndarray] | None = None,
) -> Iterator[Any]:
    """Imu messages carrying ``values`` [m/s^2] on one linear-acceleration axis (and
    ``others`` on the other axes, else 0), with orientation unknown (covariance[0] = -1,
    as REP 145 asks)."""
    types = typestore(ros_version).types
    vector3, quaternion, header = (
        types["geometry_msgs/msg/Vector3"],
        types["geometry_msgs/msg/Quaternion"],
        types["std_msgs/msg/Header"],
    )
    imu = types[IMU]
    no_orientation = np.array([-1.0] + [0.0] * 8)
    zeros = np.zeros(9)
    for seq, (ns, value) in enumerate(zip(stamps_ns.tolist(), values.tolist(), strict=True)):
        head = (
            header(seq=seq, stamp=_stamp(types, ns), frame_id=frame_id)
            if ros_version == 1
            else header(stamp=_stamp(types, ns), frame_id=frame_id)
        )
        accel = {"x": 0.0, "y": 0.0, "z": 0.0} | {a: float(v[seq]) for a, v in (others or {}).items()}
        accel[axis] = value
        yield imu(
            header=head,
            orientation=quaternion(x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=no_orientation,
            angular_velocity=vector3(x=0.0, y=0.0, z=0.0),
            angular_velocity_covariance=zeros,
            linear_acceleration=vector3(**accel),
            linear_acceleration_covariance=zeros,
        )


def label_message(ros_version: int, state: tuple[bool, bool]) -> Any:
    """A fault-label message: data = [sprung_fault, unsprung_fault]."""
    types = typestore(ros_version).types
    layout = types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    return types[LABELS](layout=layout, data=np.array(state, dtype=np.uint8))


def write_bag(
    writer: Any, ros_version: int, stamps_ns: np.ndarray, log: SensorLog, channels: dict, labels: list
) -> None:
    """Fill an open rosbags writer (ROS 1 or ROS 2) with one topic per channel, in the
    order of ``channels`` (an Imu per accelerometer, a Float64 per ride-height sensor),
    and the fault-label topic, in time order."""
    ts = typestore(ros_version)
    serialize = ts.serialize_ros1 if ros_version == 1 else ts.serialize_cdr
    streams = []
    for sensor, values in log.channel_values(channels).items():
        if SensorLog.is_scalar(sensor):
            conn = writer.add_connection(height_topic(channels[sensor]), FLOAT64, typestore=ts)
            streams.append((conn, FLOAT64, height_messages(ros_version, values)))
            continue
        topic, axis = imu_field(channels[sensor])
        conn = writer.add_connection(topic, IMU, typestore=ts)
        streams.append((conn, IMU, imu_messages(ros_version, stamps_ns, values, axis, f"{sensor}_imu")))
    label_conn = writer.add_connection(LABEL_TOPIC, LABELS, typestore=ts) if labels else None
    pending = list(labels)
    if log.receive_ns is not None:
        # In receive order at the log times (the latency effect); the headers keep the stamps.
        taken = [0] * len(streams)
        for ns, i, seq in received(log.receive_ns, list(channels)):
            for lns, state in labels_due(pending, ns):
                writer.write(label_conn, lns, serialize(label_message(ros_version, state), LABELS))
            conn, msgtype, msgs = streams[i]
            writer.write(conn, ns, serialize(advance(msgs, taken[i], seq), msgtype))
            taken[i] = seq + 1
        return
    for ns in stamps_ns.tolist():
        for lns, state in labels_due(pending, ns):
            writer.write(label_conn, lns, serialize(label_message(ros_version, state), LABELS))
        for conn, msgtype, msgs in streams:
            writer.write(conn, ns, serialize(next(msgs), msgtype))


def log_store(ros_version: int) -> Any:
    """A typestore of one log's own: the types its connections define, registered into
    a fresh store (ROS 1: empty, so the bag's own layout wins; ROS 2: Humble, for bags
    that store no definitions). Input files never write into a shared store."""
    return get_typestore(Stores.EMPTY if ros_version == 1 else Stores.ROS2_HUMBLE)


def connection_codec(store: Any, conn: Any, ros_version: int) -> Codec | str:
    """The codec of a rosbags connection, or the reason it cannot be decoded."""
    text = conn.msgdef.data if conn.msgdef is not None else ""
    if conn.msgtype not in store.types and not text:
        return f"no definition of {conn.msgtype} in the bag"
    return register_definition(store, conn.msgtype, text) or ros_codec(store, conn.msgtype, ros_version)


def copy_bag(
    reader: Any,
    writer: Any,
    conns: dict[int, Any],
    ros_version: int,
    fields: Fields,
    replacements: dict[str, np.ndarray],
    labels: list,
    path: Path,
) -> None:
    """Copy every message of an open rosbags reader to ``writer`` (through the
    connection map ``conns``): the target fields get their replacement values, the old
    label topic is replaced by ``labels``, every other message keeps its bytes."""
    ts = typestore(ros_version)
    serialize = ts.serialize_ros1 if ros_version == 1 else ts.serialize_cdr
    label_conn = writer.add_connection(LABEL_TOPIC, LABELS, typestore=ts) if labels else None
    index = dict.fromkeys(fields, 0)
    store = log_store(ros_version)
    codecs: dict[int, Any] = {}
    pending = list(labels)

    def flush(until: int | None) -> None:
        for lns, state in labels_due(pending, until):
            writer.write(label_conn, lns, serialize(label_message(ros_version, state), LABELS))

    for conn, timestamp, raw in guarded(reader.messages(), path, "damaged bag"):
        if conn.topic == LABEL_TOPIC:
            continue
        flush(timestamp)
        data = raw
        for sensor, (topic, field) in fields.items():
            if conn.topic == topic:
                if conn.id not in codecs:
                    codecs[conn.id] = _require(connection_codec(store, conn, ros_version), path, topic)
                codec = codecs[conn.id]
                with library_call(path, f"a message on {topic} does not decode"):
                    msg = codec.decode(raw)
                set_path(msg, field, float(replacements[sensor][index[sensor]]))
                index[sensor] += 1
                data = codec.encode(msg)
        writer.write(conns[conn.id], timestamp, data)
    flush(None)


def _require(codec: Codec | str, path: Path, topic: str) -> Codec:
    if isinstance(codec, str):
        raise SuspscanError(f"{path}: topic {topic} cannot be decoded: {codec}")
    return codec


def bag_targets(reader: Any, channels: dict[str, str], ros_version: int, path: Path) -> Targets:
    """The target fields of an open rosbags reader, as :class:`~suspscan.formats.base.Targets`."""
    topics = sorted({c.topic for c in reader.connections})
    fields = resolve_targets(channels, topics, path)
    store = log_store(ros_version)
    found: dict[str, tuple[list[int], list[float]]] = {s: ([], []) for s in fields}
    for sensor, (topic, field) in fields.items():
        conns = [c for c in reader.connections if c.topic == topic]
        codec = _require(connection_codec(store, conns[0], ros_version), path, topic)
        for _, timestamp, raw in guarded(reader.messages(connections=conns), path, "damaged bag"):
            with library_call(path, f"a message on {topic} does not decode"):
                msg = codec.decode(raw)
            found[sensor][0].append(timestamp)
            found[sensor][1].append(number(msg, field, channels[sensor], codec.msgtype))
    series = {s: (np.array(t, dtype=np.int64), np.array(v)) for s, (t, v) in found.items()}
    return Targets(reader.start_time, series, fields)


def number(msg: Any, path: FieldPath, selector: str, msgtype: str) -> float:
    """A field of a decoded message as a float, or a clear error for a missing or
    non-numeric field."""
    try:
        value = get_path(msg, path)
    except (AttributeError, KeyError, IndexError, TypeError):
        raise SuspscanError(
            f"selector {selector!r}: {msgtype} has no field {format_field_path(path)}; "
            "`suspscan channels` lists the numeric fields"
        ) from None
    if not is_number(value):
        raise SuspscanError(f"selector {selector!r}: the field of {msgtype} is {kind_of(value)}, not a number")
    return float(value)


def resolve_targets(channels: dict[str, str], topics: list[str], path: Path) -> dict[str, tuple[str, FieldPath]]:
    """Each sensor's (topic, field path) among a log's topics, or an error naming it."""
    out = {}
    for sensor, sel in channels.items():
        found = resolve(sel, topics)
        if found is None or not found[1]:
            raise SuspscanError(
                f"{path}: no topic for the {sensor} selector {sel!r}; topics are {', '.join(topics) or 'none'}"
            )
        out[sensor] = found
    return out
