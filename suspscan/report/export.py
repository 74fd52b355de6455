"""Results for the viewers people already have: an MCAP file that lines up with the source
log in Foxglove.

Every message's log time (and publish time) is the source log's own log time of the
moment it describes [ns since the Unix epoch]: the grid's sample times mapped back
through the sensor messages' log times. With ``--time header`` the per-sample and
per-window messages also carry a ``std_msgs/Header header`` whose stamp is the source
messages' header stamp of that moment. The file's ``suspscan.export`` metadata record
gives the layout's version (``LAYOUT_VERSION``), the grid rate, every how many grid
samples each per-sample topic takes one, and the grid's zero ``time_zero_ns`` (the log's
first log time) and clock ``time_source`` (``log`` or ``header``). Topics (layout 2):

- ``/suspscan/residuals`` (ROS 2 CDR, ``suspscan/msg/Residuals``): the FIO's residuals
  r1, r2 (8) [m/s^2] at ``RESIDUALS_HZ`` at most (250 Hz: every 4th sample of a 1 kHz
  grid, every 2nd of a 500 Hz one, every sample of a grid at 250 Hz or slower);
- ``/suspscan/lowpassed`` (CDR, ``suspscan/msg/Lowpassed``): the scaled and low-passed
  residuals and the judged ones the SVM's windows are taken from [m/s^2], at
  ``LOWPASSED_HZ`` (50 Hz);
- ``/suspscan/features`` (CDR, ``suspscan/msg/Features``): per window, ``t_s`` [s], the
  SVM's features (mean, standard deviation of the low-passed scaled residuals [m/s^2])
  and whether the window is decided;
- ``/suspscan/indicators`` (CDR, ``suspscan/msg/Indicators``): per window, ``t_s`` [s]
  and the fault indicators F_s, F_u;
- ``/suspscan/intervals`` (JSON, with a JSON schema): one message per flagged interval,
  at its start;
- ``/suspscan/verdict`` (JSON, with a JSON schema): the verdict of both sensors, at the
  log's first message and again at its last, so that a viewer shows it over the whole
  drive.

``t_s`` [s from the log's first message] is float64, on the per-window topics only (the
per-sample ones have the message's log time, which a plot's x axis uses); the values
float32 (7 significant digits; float16 is no ROS 2 message type, so no viewer would
decode it); NaN where the diagnosis has none. Decimation is plain: each message is the
diagnosis at that grid sample, no filter.

Why these rates (figures of one hour at 1 kHz, ``benchmarks/results/export.json``):
every message costs a 16-byte entry in its chunk's message index, not compressed, and
Foxglove's indexed reader refuses a chunk without one; so a topic at 1 kHz costs 57.6 MB
an hour before any data, and with r1, r2 at 1 kHz the hour was 121.8 MB (layout 1, all
six columns at 1 kHz: 178 MB). What each column carries:

- r1, r2: the road reaches them across 0.2-20 Hz; 0.22-0.23 % of their variance lies above
  125 Hz. Straight lines between the 250 Hz samples, as a plot draws them, are within
  0.022 m/s^2 RMS (0.19 at most) of every grid sample (r1, whose standard deviation is
  0.38 m/s^2);
- the scaled low-passed residuals: a 2nd-order Butterworth low-pass at 0.5 Hz
  (``FeaturePipeline.lowpass_hz``) leaves 2e-6 of their variance above 25 Hz; lines
  between the 50 Hz samples are within 5.1e-4 m/s^2 of every grid sample;
- the judged residuals: the low-passed ones less the common part, which can switch from
  one sensor's to the other's in one sample (about a thousand steps over 0.01 m/s^2 an
  hour on r1), so at any rate below the grid's a plot moves such a step by less than a
  period (20 ms at 50 Hz): up to 0.066 m/s^2 at the step, 0.0016 m/s^2 RMS over the hour.
  The SVM's windows (``/suspscan/features``) are taken from the full-rate series.

The hour is then 37 MB. zstd levels 1 to 5 and 10,000 to 160,000 grid samples per chunk
all give 37.0-38.5 MB; level 1 is the fastest.

Why ROS 2 CDR and not protobuf: a message of float64, float32 and bool fields (and a header with
an empty frame id) has one fixed layout, so a whole chunk of MCAP Message records is one
numpy structured array, filled column by column; protobuf would need the optional
protobuf runtime to build its FileDescriptorSet and its varint-coded header stamps have
no fixed width. The ``ros2msg`` schema is text, which rosbags and Foxglove read.

Why the records are framed here: the mcap library's writer takes one Python call per
message (1.1 million an hour); here each chunk's records are packed by numpy, zstd
compresses the chunk in one call, and the framing (chunk, message index, summary with
schemas, channels, statistics, metadata and chunk indexes, summary offsets) is written with
``mcap.records``.
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from suspscan.diagnosis.conditioning import message_times
from suspscan.diagnosis.types import Diagnosis
from suspscan.files import produce_atomic

SAMPLES_PER_CHUNK = 40_000
"""Grid samples per chunk (40 s at 1 kHz; 90 chunks an hour)."""
ZSTD_LEVEL = 1
"""zstd level 1 (see ``benchmarks/results/export.json`` for the levels measured)."""
LAYOUT_VERSION = 2
"""The layout of the topics below, in the file's ``suspscan.export`` metadata record:
1 had one per-sample topic with ``t_s`` and all six residual columns; 2 splits it."""
RESIDUALS_HZ = 250.0
"""Rate of ``/suspscan/residuals`` (r1, r2) at most [Hz]: every ``grid rate / RESIDUALS_HZ``-th
grid sample (rounded up; every sample on grids at or below it). See the module docstring."""
LOWPASSED_HZ = 50.0
"""Rate of ``/suspscan/lowpassed`` (the scaled low-passed and the judged residuals) at most [Hz]."""

RESIDUAL_FIELDS = ("r1", "r2")
LOWPASSED_FIELDS = ("r1_scaled_lowpassed", "r2_scaled_lowpassed", "r1_judged", "r2_judged")
FEATURE_FIELDS = ("mean_r1", "mean_r2", "std_r1", "std_r2")
DECIDED_FIELDS = ("decided_r1", "decided_r2")
INDICATOR_FIELDS = ("F_s", "F_u")
BINARY = {
    "/suspscan/residuals": ("suspscan/msg/Residuals", tuple((f, "float32") for f in RESIDUAL_FIELDS)),
    "/suspscan/lowpassed": ("suspscan/msg/Lowpassed", tuple((f, "float32") for f in LOWPASSED_FIELDS)),
    "/suspscan/features": (
        "suspscan/msg/Features",
        (("t_s", "float64"), *((f, "float32") for f in FEATURE_FIELDS), *((f, "bool") for f in DECIDED_FIELDS)),
    ),
    "/suspscan/indicators": (
        "suspscan/msg/Indicators",
        (("t_s", "float64"), *((f, "float32") for f in INDICATOR_FIELDS)),
    ),
}
"""The CDR topics: their message type and fields (name, ROS type), in layout order."""

SEPARATOR = "=" * 80
HEADER_DEFINITIONS = (
    f"{SEPARATOR}\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    f"{SEPARATOR}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)


def definition(topic: str, header: bool) -> str:
    """The ``ros2msg`` schema text of a CDR topic, with a ``std_msgs/Header header``
    first (and the definitions it uses) when the messages carry header stamps."""
    _, fields = BINARY[topic]
    text = "".join(f"{kind} {name}\n" for name, kind in fields)
    return f"std_msgs/Header header\n{text}{HEADER_DEFINITIONS}" if header else text


def _schema(title: str, properties: dict[str, Any]) -> bytes:
    return json.dumps(
        {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": title,
            "type": "object",
            "properties": properties,
        }
    ).encode()


SCHEMAS = {
    "/suspscan/intervals": _schema(
        "suspscan.Interval",
        {
            "sensor": {"enum": ["sprung", "unsprung"]},
            "detector": {"type": "string"},
            "in_verdict": {"type": "boolean"},
            "start_s": {"type": "number"},
            "end_s": {"type": "number"},
            "duration_s": {"type": "number"},
        },
    ),
    "/suspscan/verdict": _schema(
        "suspscan.Verdict",
        {"sprung": {"type": "object"}, "unsprung": {"type": "object"}, "log": {"type": "string"}},
    ),
}
"""The JSON schemas of the JSON topics."""
TOPICS = (*BINARY, *SCHEMAS)
FIELDS = {
    **{topic: tuple(name for name, _ in fields) for topic, (_, fields) in BINARY.items()},
    **{topic: tuple(json.loads(schema)["properties"]) for topic, schema in SCHEMAS.items()},
}
"""Every topic's top-level fields (the CDR ones without the optional header)."""

CDR_LE = b"\x00\x01\x00\x00"  # the encapsulation header: plain CDR, little-endian
ALIGN = {"float64": 8, "float32": 4, "bool": 1}
NUMPY = {"float64": "<f8", "float32": "<f4", "bool": "u1"}


def cdr_dtype(topic: str, header: bool) -> np.dtype:
    """The fixed layout of one CDR message of ``topic`` as a numpy structured dtype:
    the encapsulation header, then each field at its CDR alignment (counted from the
    end of the encapsulation header), with no trailing padding."""
    names, formats, offsets = ["encapsulation"], ["V4"], [0]
    pos = 0  # offset in the CDR body, after the 4-byte encapsulation header
    if header:
        # std_msgs/Header: stamp (int32 sec, uint32 nanosec), frame_id "" (uint32 length 1, NUL).
        for name, fmt in (("sec", "<i4"), ("nanosec", "<u4"), ("frame_id_length", "<u4"), ("frame_id", "u1")):
            names.append(name), formats.append(fmt), offsets.append(4 + pos)
            pos += np.dtype(fmt).itemsize
    for name, kind in BINARY[topic][1]:
        pos = -(-pos // ALIGN[kind]) * ALIGN[kind]
        names.append(name), formats.append(NUMPY[kind]), offsets.append(4 + pos)
        pos += np.dtype(NUMPY[kind]).itemsize
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": 4 + pos})


def record_dtype(payload: np.dtype) -> np.dtype:
    """An MCAP Message record (opcode 0x05) with a fixed-size payload, packed."""
    return np.dtype(
        [
            ("opcode", "u1"),
            ("length", "<u8"),
            ("channel_id", "<u2"),
            ("sequence", "<u4"),
            ("log_time", "<u8"),
            ("publish_time", "<u8"),
            ("data", payload),
        ]
    )


MESSAGE_RECORD_FIXED = 2 + 4 + 8 + 8
"""A Message record's length before its payload [bytes]: channel, sequence, two times."""


def _clock(d: Diagnosis) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray] | None]:
    """Functions from grid times [s] to the source log's log times and header stamps
    [ns], interpolated between the body sensor's messages; None for the header stamps
    unless the analysis ran on them."""
    ch = d.log.channels[d.signals.channels["sprung"]]
    t = message_times(ch, d.signals.time_source, d.log.first_ns)
    order = np.argsort(t, kind="stable")
    t = t[order]

    def through(stamps: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        # Interpolate offsets from the first message, so float64 keeps ns resolution.
        rel = (stamps[order] - d.log.first_ns).astype(float)
        return lambda x: d.log.first_ns + np.round(np.interp(x, t, rel)).astype(np.int64)

    header = ch.header_ns is not None and d.signals.time_source == "header"
    return through(ch.log_ns), (through(ch.header_ns) if header else None)


class Columns:
    """One CDR topic's messages: their grid times [s], log times and header stamps [ns]
    and their fields' values (every field of the topic, ``t_s`` too where it has one),
    as whole arrays."""

    def __init__(
        self, topic: str, time_s: np.ndarray, log_ns: np.ndarray, header_ns: np.ndarray | None, **values: np.ndarray
    ) -> None:
        self.topic, self.time_s, self.log_ns, self.header_ns, self.values = topic, time_s, log_ns, header_ns, values
        assert set(values) == {name for name, _ in BINARY[topic][1]}, (topic, sorted(values))
        self.dtype = record_dtype(cdr_dtype(topic, header_ns is not None))

    def __len__(self) -> int:
        return len(self.time_s)

    def records(self, channel_id: int, lo: int, hi: int) -> np.ndarray:
        """Messages ``lo`` to ``hi`` as packed MCAP Message records."""
        rec = np.zeros(hi - lo, self.dtype)
        rec["opcode"] = 0x05
        rec["length"] = MESSAGE_RECORD_FIXED + self.dtype["data"].itemsize
        rec["channel_id"] = channel_id
        rec["sequence"] = 0  # optional in MCAP; a counter here costs 8% of the compressed file
        rec["log_time"] = rec["publish_time"] = self.log_ns[lo:hi]
        data = rec["data"]
        data["encapsulation"] = np.frombuffer(CDR_LE, "V4")[0]
        if self.header_ns is not None:
            sec, nanosec = np.divmod(self.header_ns[lo:hi], 1_000_000_000)
            data["sec"], data["nanosec"], data["frame_id_length"] = sec, nanosec, 1
        for name, value in self.values.items():
            data[name] = value[lo:hi]
        return rec


def _message_index(channel_id: int, log_ns: np.ndarray, offsets: np.ndarray) -> bytes:
    """A MessageIndex record (opcode 0x07): (log time, offset in the chunk) per message,
    in log-time order."""
    order = np.argsort(log_ns, kind="stable")
    entries = np.empty(len(log_ns), [("log_time", "<u8"), ("offset", "<u8")])
    entries["log_time"], entries["offset"] = log_ns[order], offsets[order]
    body = entries.tobytes()
    return struct.pack("<BQHI", 0x07, 2 + 4 + len(body), channel_id, len(body)) + body


class McapOut:
    """An MCAP file written record by record: chunks packed by the caller, the summary
    (schemas, channels, statistics, chunk indexes, summary offsets) collected here."""

    def __init__(self, f: IO[bytes]):
        import zstandard
        from mcap.data_stream import RecordBuilder
        from mcap.records import Header, Statistics
        from mcap.writer import MCAP0_MAGIC

        self.f, self.builder = f, RecordBuilder
        self.schemas: list[Any] = []
        self.channels: list[Any] = []
        self.chunk_indexes: list[Any] = []
        self.metadata_indexes: list[Any] = []
        self.stats = Statistics(
            attachment_count=0,
            channel_count=0,
            channel_message_counts={},
            chunk_count=0,
            message_count=0,
            message_end_time=0,
            message_start_time=0,
            metadata_count=0,
            schema_count=0,
        )
        self.compressor = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        f.write(MCAP0_MAGIC)
        self._put(Header(profile="ros2", library="suspscan"))

    def _put(self, *records: Any) -> None:
        b = self.builder()
        for r in records:
            r.write(b)
        self.f.write(b.end())

    def metadata(self, name: str, values: dict[str, str]) -> None:
        """A Metadata record, written now and indexed in the summary."""
        from mcap.records import Metadata, MetadataIndex

        offset = self.f.tell()
        self._put(Metadata(name=name, metadata=values))
        self.metadata_indexes.append(MetadataIndex(offset=offset, length=self.f.tell() - offset, name=name))
        self.stats.metadata_count += 1

    def channel(self, topic: str, schema_name: str, schema_encoding: str, schema: bytes, encoding: str) -> int:
        """A new schema and its channel, written now; the channel's id."""
        from mcap.records import Channel, Schema

        self.schemas.append(Schema(id=len(self.schemas) + 1, name=schema_name, encoding=schema_encoding, data=schema))
        self.channels.append(
            Channel(
                id=len(self.channels) + 1,
                topic=topic,
                message_encoding=encoding,
                schema_id=len(self.schemas),
                metadata={},
            )
        )
        self._put(self.schemas[-1], self.channels[-1])
        self.stats.channel_message_counts[len(self.channels)] = 0
        return len(self.channels)

    def chunk(self, parts: list[tuple[int, bytes, np.ndarray, np.ndarray]]) -> None:
        """One chunk of ``parts``: (channel id, its Message records, their log times [ns]
        and their records' offsets from the part's start), zstd-compressed in one call,
        followed by its message indexes."""
        from mcap.records import Chunk, ChunkIndex

        parts = [p for p in parts if len(p[2])]
        if not parts:
            return
        data = b"".join(p[1] for p in parts)
        start = min(int(p[2].min()) for p in parts)
        end = max(int(p[2].max()) for p in parts)
        compressed = self.compressor.compress(data)
        offset = self.f.tell()
        self._put(
            Chunk(
                compression="zstd",
                data=compressed,
                message_start_time=start,
                message_end_time=end,
                uncompressed_crc=zlib.crc32(data),
                uncompressed_size=len(data),
            )
        )
        index_start = self.f.tell()
        index_offsets, base = {}, 0
        for channel_id, records, log_ns, offsets in parts:
            index_offsets[channel_id] = self.f.tell()
            self.f.write(_message_index(channel_id, log_ns, offsets + base))
            base += len(records)
            self.stats.channel_message_counts[channel_id] += len(log_ns)
        self.chunk_indexes.append(
            ChunkIndex(
                message_start_time=start,
                message_end_time=end,
                chunk_start_offset=offset,
                chunk_length=index_start - offset,
                message_index_offsets=index_offsets,
                message_index_length=self.f.tell() - index_start,
                compression="zstd",
                compressed_size=len(compressed),
                uncompressed_size=len(data),
            )
        )
        first = self.stats.message_count == 0
        self.stats.message_start_time = start if first else min(start, self.stats.message_start_time)
        self.stats.message_end_time = max(end, self.stats.message_end_time)
        self.stats.message_count += sum(len(p[2]) for p in parts)
        self.stats.chunk_count += 1

    def finish(self) -> None:
        """The data end, the summary, its offsets and the footer."""
        from mcap.opcode import Opcode
        from mcap.records import DataEnd, Footer, SummaryOffset
        from mcap.writer import MCAP0_MAGIC

        self._put(DataEnd(0))
        self.stats.schema_count, self.stats.channel_count = len(self.schemas), len(self.channels)
        summary_start = self.f.tell()
        b = self.builder()
        offsets = []
        groups = (Opcode.SCHEMA, self.schemas), (Opcode.CHANNEL, self.channels), (Opcode.STATISTICS, [self.stats])
        indexes = (Opcode.METADATA_INDEX, self.metadata_indexes), (Opcode.CHUNK_INDEX, self.chunk_indexes)
        for opcode, group in (*groups, *indexes):
            at = b.count
            for r in group:
                r.write(b)
            offsets.append(
                SummaryOffset(group_opcode=opcode, group_start=summary_start + at, group_length=b.count - at)
            )
        offset_start = summary_start + b.count
        for r in offsets:
            r.write(b)
        summary = b.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offset_start), zlib.crc32(summary))
        self.f.write(summary)
        self._put(Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=crc))
        self.f.write(MCAP0_MAGIC)


def _json_records(channel_id: int, messages: list[tuple[int, dict[str, Any]]]) -> tuple[bytes, np.ndarray, np.ndarray]:
    """JSON messages (log time [ns], object) as Message records, their log times and offsets."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import Message

    b, offsets = RecordBuilder(), []
    for ns, m in messages:
        offsets.append(b.count)
        Message(
            channel_id=channel_id, sequence=0, log_time=int(ns), publish_time=int(ns), data=json.dumps(m).encode()
        ).write(b)
    return b.end(), np.array([ns for ns, _ in messages], np.int64), np.array(offsets, np.int64)


def strides(sample_rate: float) -> dict[str, int]:
    """Every how many grid samples each per-sample topic takes one, on a grid of
    ``sample_rate`` [Hz]: the grid rate over the topic's rate, rounded up (a topic is
    never faster than its rate), at least 1."""
    rates = {"/suspscan/residuals": RESIDUALS_HZ, "/suspscan/lowpassed": LOWPASSED_HZ}
    return {topic: max(1, math.ceil(sample_rate / hz - 1e-9)) for topic, hz in rates.items()}


def _cdr_columns(
    d: Diagnosis, log_ns: Callable[[np.ndarray], np.ndarray], header_ns: Callable[[np.ndarray], np.ndarray] | None
) -> list[Columns]:
    """The CDR topics of ``d`` on the source log's clock (see :func:`_clock`)."""

    def cols(topic: str, t: np.ndarray, **values: np.ndarray) -> Columns:
        return Columns(topic, t, log_ns(t), header_ns(t) if header_ns is not None else None, **values)

    f_ = d.features
    t, every = d.signals.time_s, strides(d.signals.sample_rate)
    # Plain decimation, no filter: each message is the diagnosis at that grid sample.
    raw, low = slice(None, None, every["/suspscan/residuals"]), slice(None, None, every["/suspscan/lowpassed"])
    return [
        cols("/suspscan/residuals", t[raw], r1=d.residuals[raw, 0], r2=d.residuals[raw, 1]),
        cols(
            "/suspscan/lowpassed",
            t[low],
            r1_scaled_lowpassed=d.scaled_lowpassed[low, 0],
            r2_scaled_lowpassed=d.scaled_lowpassed[low, 1],
            r1_judged=d.judged[low, 0],
            r2_judged=d.judged[low, 1],
        ),
        cols(
            "/suspscan/features",
            f_.time_s,
            t_s=f_.time_s,
            mean_r1=f_.mean[:, 0],
            mean_r2=f_.mean[:, 1],
            std_r1=f_.std[:, 0],
            std_r2=f_.std[:, 1],
            decided_r1=f_.valid[:, 0],
            decided_r2=f_.valid[:, 1],
        ),
        cols("/suspscan/indicators", f_.time_s, t_s=f_.time_s, F_s=d.indicators[:, 0], F_u=d.indicators[:, 1]),
    ]


def export_mcap(
    d: Diagnosis, summary: dict[str, Any], path: Path, progress: Callable[[float], None] | None = None
) -> dict[str, int]:
    """Write the results of a diagnosis ``d`` (with its ``summary``) to the MCAP file
    ``path``, whole or not at all. When the analysis ran on header stamps, each CDR
    message carries its header stamp too. Returns the number of messages per topic."""
    if d.streamed:
        raise ValueError("export_mcap needs a diagnosis of a log read whole (analyze(..., stream='never'))")
    log_ns, header_ns = _clock(d)
    columns = _cdr_columns(d, log_ns, header_ns)
    t = d.signals.time_s
    # Chunk k holds samples [k K, (k+1) K) and the windows of that span, so that chunks
    # do not overlap in time and a viewer loads only the chunks of what it shows.
    starts = t[SAMPLES_PER_CHUNK::SAMPLES_PER_CHUNK]
    bounds = [np.concatenate([[0], np.searchsorted(c.time_s, starts), [len(c)]]) for c in columns]
    intervals = [
        (int(log_ns(np.array([i["start_s"]]))[0]), {k: i[k] for k in FIELDS["/suspscan/intervals"]})
        for i in summary["intervals"]
    ]
    verdict = {"log": summary["log"]["path"], **summary["sensors"]}
    ends = log_ns(np.array([0.0, float(t[-1]) if len(t) else 0.0]))
    verdicts = [(end, verdict) for end in dict.fromkeys(ends.tolist())]
    fs, every = d.signals.sample_rate, strides(d.signals.sample_rate)
    layout = {"layout_version": str(LAYOUT_VERSION), "grid_rate_hz": repr(float(fs))}
    # The grid's zero and clock: a sample's time [s] is (its log time, or its header stamp
    # on the header clock, less time_zero_ns) / 1e9, as layout 1's per-sample t_s was.
    layout |= {"time_zero_ns": str(d.log.first_ns), "time_source": d.signals.time_source}
    for topic, n in every.items():
        layout[f"{topic.rsplit('/', 1)[1]}_every"] = str(n)

    def produce(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            out = McapOut(f)
            ids = [
                out.channel(
                    c.topic, BINARY[c.topic][0], "ros2msg", definition(c.topic, c.header_ns is not None).encode(), "cdr"
                )
                for c in columns
            ]
            json_ids = [out.channel(topic, topic[1:], "jsonschema", SCHEMAS[topic], "json") for topic in SCHEMAS]
            out.metadata("suspscan.export", layout)
            for k in range(len(starts) + 1):
                parts = []
                for c, cid, b in zip(columns, ids, bounds, strict=True):
                    lo, hi = int(b[k]), int(b[k + 1])
                    offsets = np.arange(hi - lo, dtype=np.int64) * c.dtype.itemsize
                    parts.append((cid, c.records(cid, lo, hi).tobytes(), c.log_ns[lo:hi], offsets))
                out.chunk(parts)
                if progress is not None:
                    progress(0.95 * (k + 1) / (len(starts) + 1))
            out.chunk([(cid, *_json_records(cid, m)) for cid, m in zip(json_ids, (intervals, verdicts), strict=True)])
            out.finish()
        if progress is not None:
            progress(1.0)

    produce_atomic(Path(path), produce)
    return {
        **{c.topic: len(c) for c in columns},
        "/suspscan/intervals": len(intervals),
        "/suspscan/verdict": len(verdicts),
    }
