"""A log read piece by piece (open_chunks) joins into exactly the arrays of the whole read
(read_log): every fixture, in every format; a long MCAP file streamed in bounded memory,
on one and two workers; damaged and index-less MCAP files; the same errors up front."""

from __future__ import annotations

import json
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from suspscan.datatypes import Channel, SensorLog
from suspscan.errors import SuspscanError
from suspscan.formats import mcaplog
from suspscan.formats.chunks import LogChunks, open_chunks
from suspscan.formats.ingest import DEFAULT_CHANNELS, read_log

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"
DBC = [FIXTURES / "suspscan_accel.dbc"]
SELS = [DEFAULT_CHANNELS["topic"]["sprung"], DEFAULT_CHANNELS["topic"]["unsprung"]]
LONG_S = 120.0
"""The long log's length: two Imus at 1 kHz, 240 000 messages in 83 chunks of 1 MiB. [s]"""


def fixture_logs() -> list[Path]:
    return sorted(FIXTURES / p.name.removesuffix(".labels.json") for p in FIXTURES.glob("*.labels.json"))


def fixture_selectors(log: Path) -> list[str]:
    """The sidecar's channels, else (a car's log) up to two fields of every topic."""
    sels = list(json.loads((FIXTURES / f"{log.name}.labels.json").read_text())["channels"].values())
    if sels:
        return sels
    return [f"{t.name}.{f}" for t in read_log(log, dbc=DBC).topics for f in t.fields[:2]]


def joined(chunks: LogChunks, pieces: list[dict[str, Channel]]) -> dict[str, Channel]:
    """Each selector's pieces joined, after its metadata's empty arrays (which fix the types)."""
    out = {}
    for sel, meta in chunks.channels.items():

        def cat(name: str, meta: Channel = meta, sel: str = sel) -> np.ndarray:
            return np.concatenate([getattr(meta, name), *(getattr(p[sel], name) for p in pieces)])

        header = None if meta.header_ns is None else cat("header_ns")
        out[sel] = Channel(sel, meta.msgtype, cat("log_ns"), cat("values"), header, meta.frame_id, meta.unit)
    return out


def assert_whole(chunks: LogChunks, pieces: list[dict[str, Channel]], path: Path, sels: list[str]) -> None:
    """The pieces and the listing equal read_log's Recording, array for array, bit for bit."""
    whole = read_log(path, sels, dbc=DBC)
    assert (chunks.path, chunks.format, chunks.topics, chunks.first_ns) == (
        whole.path,
        whole.format,
        whole.topics,
        whole.first_ns,
    )
    assert chunks.all_warnings() == whole.warnings
    assert list(chunks.channels) == list(whole.channels)
    got = joined(chunks, pieces)
    for sel, ch in whole.channels.items():
        meta, c = chunks.channels[sel], got[sel]
        assert len(meta.log_ns) == len(meta.values) == 0
        assert (meta.selector, meta.msgtype, meta.frame_id, meta.unit) == (
            ch.selector,
            ch.msgtype,
            ch.frame_id,
            ch.unit,
        )
        for name in ("log_ns", "values", "header_ns"):
            a, b = getattr(ch, name), getattr(c, name)
            assert (a is None) == (b is None), (sel, name)
            if a is not None:
                assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), (sel, name)
        assert ch.values.tobytes() == c.values.tobytes()  # NaN bit patterns too
        for p in pieces:
            assert (p[sel].header_ns is None) == (ch.header_ns is None)
            assert len(p[sel].log_ns) == len(p[sel].values) <= chunks.max_samples


@pytest.mark.parametrize("max_samples", [1, 1 << 18])
@pytest.mark.parametrize("log", fixture_logs(), ids=lambda p: p.name)
def test_every_fixture_joins_into_the_whole_read(log, max_samples):
    sels = fixture_selectors(log)
    chunks = open_chunks(log, sels, dbc=DBC, max_samples=max_samples)
    # The .mcap files have their summaries: streamed; every other format is read whole.
    assert chunks.streamed == (log.suffix == ".mcap")
    pieces = list(chunks.pieces())
    assert pieces
    assert_whole(chunks, pieces, log, sels)
    assert chunks.warnings == chunks.all_warnings()  # no damage: every warning known on opening


@pytest.fixture(scope="module")
def long_log(tmp_path_factory) -> Path:
    """Two minutes of two Imus at 1 kHz through suspscan's MCAP writer."""
    n = int(LONG_S * 1000)
    t = np.arange(n) / 1000.0
    rng = np.random.default_rng(4)
    accel = np.column_stack([np.sin(2 * np.pi * 1.2 * t), 8 * np.sin(2 * np.pi * 11 * t)]) + rng.normal(size=(n, 2))
    path = tmp_path_factory.mktemp("long") / "long.mcap"
    mcaplog.write(path, SensorLog(t, accel), {"sprung": SELS[0], "unsprung": SELS[1]}, [])
    return path


def chunk_sizes(path: Path) -> list[int]:
    with open(path, "rb") as f:
        return [i.uncompressed_size for i in make_reader(f).get_summary().chunk_indexes]


@pytest.mark.parametrize("workers", [1, 2])
def test_a_long_mcap_file_streams_in_groups_of_chunks(long_log, workers):
    chunks = open_chunks(long_log, SELS, workers=workers)
    assert chunks.streamed
    pieces = list(chunks.pieces())
    assert_whole(chunks, pieces, long_log, SELS)
    # 87 MB of records in groups of about 8 MiB: one piece per group, each at most a
    # group's messages (the 8 MiB and the chunk that reaches them, over 2 topics).
    sizes = chunk_sizes(long_log)
    assert len(sizes) > 40
    assert 8 <= len(pieces) <= 14
    record = sum(sizes) / (2 * LONG_S * 1000)  # bytes of one message record [B]
    bound = (mcaplog.GROUP_BYTES + max(sizes)) / record / 2
    assert all(0 < len(p[s].log_ns) <= bound for p in pieces for s in SELS)


def test_smaller_pieces_and_groups_join_into_the_same_arrays(long_log):
    chunks = open_chunks(long_log, SELS, max_samples=700, max_bytes=1 << 20, workers=2)
    pieces = list(chunks.pieces())
    assert_whole(chunks, pieces, long_log, SELS)
    assert max(len(p[s].log_ns) for p in pieces for s in SELS) == 700
    assert len(pieces) > 2 * LONG_S * 1000 / 700 / 2  # every group cut in slices of 700


def test_pieces_called_twice_give_the_same_pieces(long_log):
    chunks = open_chunks(long_log, SELS, max_bytes=4 << 20)
    first, second = list(chunks.pieces()), list(chunks.pieces())
    assert len(first) == len(second) > 1
    for a, b in zip(first, second, strict=True):
        for sel in SELS:
            assert a[sel].values.tobytes() == b[sel].values.tobytes()
            assert np.array_equal(a[sel].log_ns, b[sel].log_ns) and np.array_equal(a[sel].header_ns, b[sel].header_ns)


def test_a_whole_read_format_also_reads_twice(tmp_path):
    log = FIXTURES / "fig09_rect_bias.csv"
    chunks = open_chunks(log, ["sprung_accel", "unsprung_accel"], max_samples=300)
    assert not chunks.streamed
    first, second = list(chunks.pieces()), list(chunks.pieces())
    assert len(first) == len(second) > 1
    for a, b in zip(first, second, strict=True):
        assert all(np.array_equal(a[s].values, b[s].values) for s in a)


def test_the_streamed_read_holds_a_few_groups_not_the_log(long_log):
    # tracemalloc sees numpy's arrays: the whole read's peak holds at least its arrays,
    # the streamed read's (one worker, groups of one 1 MiB chunk, each piece dropped) a
    # group's buffer and pieces. Collecting the file before the first piece would hold
    # the whole arrays, twice the bound.
    whole = read_log(long_log, SELS)
    arrays = sum(c.log_ns.nbytes + c.values.nbytes + c.header_ns.nbytes for c in whole.channels.values())
    del whole
    chunks = open_chunks(long_log, SELS, workers=1, max_bytes=256 << 10)
    tracemalloc.start()
    try:
        count = 0
        for piece in chunks.pieces():
            count += 1
            del piece
        _, streamed_peak = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        read_log(long_log, SELS)
        _, whole_peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert count == len(chunk_sizes(long_log))  # one group per chunk
    assert whole_peak > arrays  # the check sees the arrays
    assert streamed_peak < arrays / 2


def damaged_copy(path: Path, out: Path, chunks: tuple[int, ...]) -> Path:
    with open(path, "rb") as f:
        offsets = sorted(i.chunk_start_offset for i in make_reader(f).get_summary().chunk_indexes)
    data = bytearray(path.read_bytes())
    for k in chunks:
        data[offsets[k] + 120 : offsets[k] + 152] = bytes(32)  # inside the chunk's compressed bytes
    out.write_bytes(bytes(data))
    return out


def test_damaged_chunks_are_skipped_with_the_whole_reads_warnings(long_log, tmp_path):
    bad = damaged_copy(long_log, tmp_path / "bad.mcap", (0, 30, 31))
    chunks = open_chunks(bad, SELS, max_bytes=2 << 20)
    assert chunks.streamed
    # The first chunk is read on opening (the topics' fields): its damage is known then.
    assert sum("damaged MCAP chunk" in w for w in chunks.warnings) == 1
    with pytest.raises(RuntimeError):
        chunks.all_warnings()
    pieces = list(chunks.pieces())
    assert_whole(chunks, pieces, bad, SELS)
    assert sum("damaged MCAP chunk" in w and "skipped" in w for w in chunks.all_warnings()) == 3


def test_an_mcap_file_without_its_summary_is_read_whole(long_log, tmp_path):
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(long_log.read_bytes()[: long_log.stat().st_size // 2])
    chunks = open_chunks(cut, SELS, max_samples=10_000)
    assert not chunks.streamed
    assert any("read as a stream" in w or "damaged MCAP file" in w for w in chunks.warnings)
    assert_whole(chunks, list(chunks.pieces()), cut, SELS)


@pytest.mark.parametrize(
    "log, sels",
    [
        (FIXTURES / "nothing.mcap", SELS),
        (FIXTURES / "fig07_sine_bias.mcap", ["/suspension/sprung_imu.linear_acceleration.q"]),
        (FIXTURES / "fig07_sine_bias.mcap", ["/suspension/no_such_imu.linear_acceleration.z"]),
        (FIXTURES / "fig09_rect_bias.csv", ["sprung_acel"]),
        (FIXTURES / "example_rig.toml", SELS),
    ],
)
def test_open_chunks_raises_what_read_log_raises(log, sels):
    with pytest.raises(SuspscanError) as whole:
        read_log(log, sels)
    with pytest.raises(SuspscanError) as chunked:
        open_chunks(log, sels)
    assert str(chunked.value) == str(whole.value)


def test_a_topic_that_starts_late_has_the_metadata_of_the_whole_read(tmp_path):
    # /late's first message lies groups after the file's start: opening decodes up to
    # it for its header stamps and frame; the pieces before it hold none of its samples.
    from mcap.writer import CompressionType, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    imu, f64 = "sensor_msgs/msg/Imu", "std_msgs/msg/Float64"
    Imu, Header, Time = ts.types[imu], ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    Vec, Quat = ts.types["geometry_msgs/msg/Vector3"], ts.types["geometry_msgs/msg/Quaternion"]
    path = tmp_path / "late.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, chunk_size=20_000)
        w.start(profile="ros2", library="test")
        schemas = {
            t: w.register_schema(t, "ros2msg", ts.generate_msgdef(t, ros_version=2)[0].encode()) for t in (imu, f64)
        }
        early, late = (
            w.register_channel("/early", "cdr", schemas[f64]),
            w.register_channel("/late", "cdr", schemas[imu]),
        )
        for i in range(6000):
            ns = 1_700_000_000_000_000_000 + i * 1_000_000
            w.add_message(early, ns, bytes(ts.serialize_cdr(ts.types[f64](float(i)), f64)), ns)
            if i >= 4000:
                z = Vec(0.0, 0.0, float(i))
                msg = Imu(
                    Header(Time(ns // 10**9, ns % 10**9), "late_link"),
                    Quat(0.0, 0.0, 0.0, 1.0),
                    np.zeros(9),
                    z,
                    np.zeros(9),
                    z,
                    np.zeros(9),
                )
                w.add_message(late, ns, bytes(ts.serialize_cdr(msg, imu)), ns)
        w.finish()
    sels = ["/early.data", "/late.linear_acceleration.z"]
    chunks = open_chunks(path, sels, max_bytes=40_000)
    assert chunks.streamed
    assert chunks.channels["/late.linear_acceleration.z"].frame_id == "late_link"
    assert chunks.channels["/late.linear_acceleration.z"].header_ns is not None
    assert chunks.channels["/early.data"].header_ns is None
    pieces = list(chunks.pieces())
    assert len(pieces[0]["/late.linear_acceleration.z"].log_ns) == 0 and len(pieces[0]["/early.data"].log_ns) > 0
    assert_whole(chunks, pieces, path, sels)
