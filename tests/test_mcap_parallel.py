"""MCAP chunks decompressed on worker threads give exactly the Recording of the serial
read: values, log times, header stamps, topics and warnings, on every MCAP fixture, on
logs written with the mcap library in each chunk compression, and on a damaged file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

from suspscan.datatypes import Recording
from suspscan.formats import mcaplog
from suspscan.formats.decode import ChannelCollector, gather

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"
IMU = "sensor_msgs/msg/Imu"


def assert_same(a: Recording, b: Recording) -> None:
    assert a.topics == b.topics and a.first_ns == b.first_ns and a.warnings == b.warnings
    assert a.channels.keys() == b.channels.keys()
    for name, ca in a.channels.items():
        cb = b.channels[name]
        assert ca.values.tobytes() == cb.values.tobytes(), name  # bit for bit, NaN included
        np.testing.assert_array_equal(ca.log_ns, cb.log_ns)
        assert (ca.header_ns is None) == (cb.header_ns is None)
        if ca.header_ns is not None:
            np.testing.assert_array_equal(ca.header_ns, cb.header_ns)


def selectors(path: Path) -> list[str]:
    """Up to two numeric fields of every topic, stamps too where a topic has them."""
    rec = mcaplog.read(path)
    return [f"{t.name}.{f}" for t in rec.topics for f in t.fields[:2]]


@pytest.fixture
def small_groups(monkeypatch):
    # Many groups in flight even for small files, so that two workers overlap.
    monkeypatch.setattr(mcaplog, "GROUP_BYTES", 8 << 10)


@pytest.mark.parametrize("name", sorted(p.name for p in FIXTURES.glob("*.mcap")))
def test_every_mcap_fixture_reads_the_same_on_one_and_two_workers(name, small_groups):
    path = FIXTURES / name
    sels = selectors(path)
    assert sels
    assert_same(mcaplog.read(path, sels, workers=1), mcaplog.read(path, sels, workers=2))


def write_imus(path: Path, compression: CompressionType, n: int = 3000, chunk: int = 20_000) -> None:
    """Three Imu topics interleaved, one of them at a third of the rate, in small chunks
    that straddle the channels; lengths vary with the frame id."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    imu = ts.types[IMU]
    hdr, stamp = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    vec, quat = ts.types["geometry_msgs/msg/Vector3"], ts.types["geometry_msgs/msg/Quaternion"]
    zeros = np.zeros(9)
    rng = np.random.default_rng(3)
    with open(path, "wb") as f:
        w = Writer(f, compression=compression, chunk_size=chunk)
        w.start(profile="ros2", library="test")
        text, _ = ts.generate_msgdef(IMU, ros_version=2)
        sid = w.register_schema(IMU, "ros2msg", text.encode())
        ids = [w.register_channel(f"/imu{k}", "cdr", sid) for k in range(3)]
        for i in range(n):
            ns = 1_700_000_000_000_000_000 + i * 1_000_000
            for k, cid in enumerate(ids):
                if k == 2 and i % 3:
                    continue
                msg = imu(
                    hdr(stamp(ns // 10**9, ns % 10**9 + k), "imu" + "x" * (i % 5 if k == 1 else 0)),
                    quat(0.0, 0.0, 0.0, 1.0),
                    zeros,
                    vec(0.0, 0.0, float(k)),
                    zeros,
                    vec(float(i), float(rng.normal()), 9.81 + rng.normal()),
                    zeros,
                )
                w.add_message(cid, ns, bytes(ts.serialize_cdr(msg, IMU)), ns)
        w.finish()


SELS = ["/imu0.linear_acceleration.z", "/imu1.linear_acceleration.x", "/imu2.linear_acceleration.y"]


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE])
def test_a_written_log_reads_the_same_on_one_and_two_workers(tmp_path, compression, small_groups):
    path = tmp_path / "imus.mcap"
    write_imus(path, compression)
    one, two = mcaplog.read(path, SELS, workers=1), mcaplog.read(path, SELS, workers=2)
    assert_same(one, two)
    assert not one.warnings
    # And the values are the ones written, stamps included.
    np.testing.assert_array_equal(two.channels[SELS[1]].values, np.arange(3000.0))
    assert len(two.channels[SELS[2]].values) == 1000
    sprung = two.channels[SELS[0]]
    np.testing.assert_array_equal(sprung.header_ns, sprung.log_ns)
    np.testing.assert_array_equal(two.channels[SELS[2]].header_ns, two.channels[SELS[2]].log_ns + 2)


def test_a_damaged_chunk_gives_the_same_warnings_on_one_and_two_workers(tmp_path, small_groups):
    path = tmp_path / "imus.mcap"
    write_imus(path, CompressionType.ZSTD)
    with open(path, "rb") as f:
        offsets = sorted(i.chunk_start_offset for i in make_reader(f).get_summary().chunk_indexes)
    data = bytearray(path.read_bytes())
    for at in (offsets[4] + 120, offsets[9] + 120):  # inside two chunks' compressed bytes
        data[at : at + 32] = bytes(32)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    one, two = mcaplog.read(bad, SELS, workers=1), mcaplog.read(bad, SELS, workers=2)
    assert_same(one, two)
    assert sum("damaged MCAP chunk" in w and "skipped" in w for w in two.warnings) == 2
    assert 0 < len(two.channels[SELS[0]].values) < 3000


@pytest.mark.parametrize("error", [-1000, -1, 0, 1, 10**6, 2**62, None])
def test_the_reserved_arrays_give_the_same_recording_whatever_the_statistics_say(tmp_path, monkeypatch, error):
    # The statistics' message counts size the arrays the blocks are copied into; a file
    # whose counts are short, long (beyond what numpy can allocate) or absent reads the
    # same, the extra blocks joined on.
    path = tmp_path / "imus.mcap"
    write_imus(path, CompressionType.ZSTD)
    plain = mcaplog.read(path, SELS, workers=1)
    stated = mcaplog._expected_counts

    def wrong(summary, wanted):
        counts = stated(summary, wanted)
        assert counts == {"/imu0": 3000, "/imu1": 3000, "/imu2": 1000}
        return {} if error is None else {t: max(0, n + error) for t, n in counts.items()}

    monkeypatch.setattr(mcaplog, "_expected_counts", wrong)
    assert_same(plain, mcaplog.read(path, SELS, workers=2))


def test_gather_reads_unaligned_values_in_runs_and_scattered():
    buf = np.frombuffer(np.random.default_rng(0).bytes(4096), np.uint8)
    for at in (np.arange(0, 4000, 37), np.array([5, 3000, 7, 7, 1]), np.r_[np.arange(9, 900, 9), np.arange(3, 90, 5)]):
        expected = np.array([buf[a : a + 8].view("<u8")[0] for a in at])
        np.testing.assert_array_equal(gather(buf, at, "<u8"), expected)
    with pytest.raises(IndexError):
        gather(buf, np.array([4090]), "<u8")


def gathered_blocks(monkeypatch) -> list[int | None]:
    """Where each block that the workers gathered was written in its reserved arrays
    (None: arrays of its own), as the collector takes them in."""
    seen: list[int | None] = []
    add = ChannelCollector.add_gathered

    def spy(self, blocks):
        seen.extend(got.at for *_, got in blocks if got is not None)
        return add(self, blocks)

    monkeypatch.setattr(ChannelCollector, "add_gathered", spy)
    return seen


def test_the_fields_gathered_by_the_workers_equal_the_exact_decode(tmp_path, small_groups, monkeypatch):
    # /imu1's frame id changes length from message to message (the exact path), the
    # other two topics keep one layout (gathered in the workers, into the reserved arrays).
    path = tmp_path / "imus.mcap"
    write_imus(path, CompressionType.ZSTD)
    exact = mcaplog.read(path, SELS, fast=False, workers=1)
    seen = gathered_blocks(monkeypatch)
    assert_same(exact, mcaplog.read(path, SELS, workers=2))
    # A topic's reserved arrays are made when the collector keeps its first block; a
    # worker that starts a block of the groups in flight before then (at most workers + 1)
    # gathers it into arrays of its own, which are copied in: correct, one copy more. Every
    # later block lands in place.
    placed = next((i for i, at in enumerate(seen) if at is not None), len(seen))
    assert seen and placed <= 3 and all(at is not None for at in seen[placed:]), seen


def test_blocks_after_a_damaged_chunk_move_down_to_their_place(tmp_path, small_groups, monkeypatch):
    # The workers write each block where it would go were no chunk damaged; a damaged
    # chunk leaves the later blocks short of that, and they are moved down.
    path = tmp_path / "imus.mcap"
    write_imus(path, CompressionType.ZSTD)
    with open(path, "rb") as f:
        offsets = sorted(i.chunk_start_offset for i in make_reader(f).get_summary().chunk_indexes)
    data = bytearray(path.read_bytes())
    data[offsets[6] + 120 : offsets[6] + 152] = bytes(32)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    exact = mcaplog.read(bad, SELS, fast=False, workers=1)
    seen = gathered_blocks(monkeypatch)
    assert_same(exact, mcaplog.read(bad, SELS, workers=2))
    assert len(exact.channels[SELS[0]].values) < 3000
    assert seen


def test_a_topic_on_two_channels_reads_as_the_exact_decode(tmp_path, small_groups):
    # Two channels of one topic taking turns: one topic's blocks come from both.
    ts = get_typestore(Stores.ROS2_HUMBLE)
    f64 = ts.types["std_msgs/msg/Float64"]
    path = tmp_path / "two.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, chunk_size=4000)
        w.start(profile="ros2", library="test")
        text, _ = ts.generate_msgdef("std_msgs/msg/Float64", ros_version=2)
        sid = w.register_schema("std_msgs/msg/Float64", "ros2msg", text.encode())
        ids = [w.register_channel("/h", "cdr", sid), w.register_channel("/h", "cdr", sid)]
        for i in range(2000):
            ns = 1_700_000_000_000_000_000 + i * 1_000_000
            w.add_message(ids[(i // 7) % 2], ns, bytes(ts.serialize_cdr(f64(float(i)), "std_msgs/msg/Float64")), ns)
        w.finish()
    exact = mcaplog.read(path, ["/h.data"], fast=False, workers=1)
    for workers in (1, 2):
        assert_same(exact, mcaplog.read(path, ["/h.data"], workers=workers))
    assert sorted(exact.channels["/h.data"].values) == list(np.arange(2000.0))


@pytest.mark.parametrize("name", sorted(p.name for p in FIXTURES.glob("*.mcap")))
def test_chunks_and_message_indexes_read_at_once_equal_the_record_by_record_read(name):
    path = FIXTURES / name
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        size = path.stat().st_size
        for index in summary.chunk_indexes if summary is not None else []:
            window = mcaplog._Window.read(f, index, size)
            assert window is not None
            assert mcaplog._window_chunk(window, index) == mcaplog._chunk_record(path, f, index)
            for cid in index.message_index_offsets:
                at_once = mcaplog._message_index(f, index, cid, window)
                one_by_one = mcaplog._message_index(f, index, cid)
                assert all(np.array_equal(a, b) for a, b in zip(at_once, one_by_one, strict=True))


def group_jobs(path: Path):
    """Every group of an MCAP file read and decompressed, with the wanted channels (all)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        wanted = {cid: ch.topic for cid, ch in summary.channels.items()}
        for group in mcaplog._groups(summary, wanted):
            job = mcaplog._read_job(path, f, group, wanted)
            yield job, mcaplog._inflate_group(path, job, mcaplog._Buffers())


@pytest.mark.parametrize("name", [*sorted(p.name for p in FIXTURES.glob("*.mcap")), "written"])
def test_a_group_checked_at_once_equals_its_chunks_checked_one_by_one(name, tmp_path, small_groups):
    # The records of each channel over a group's buffer, at once, are those of its chunks
    # one by one; and each chunk streamed into the buffer is the chunk decompressed alone.
    path = FIXTURES / name
    if name == "written":
        path = tmp_path / "imus.mcap"
        write_imus(path, CompressionType.ZSTD)
    checked = 0
    for job, (_, data, pieces, damaged) in group_jobs(path):
        assert not damaged
        for (base, size, _), (offset, chunk, _) in zip(pieces, job.chunks, strict=True):
            assert data[base : base + size].tobytes() == mcaplog._inflate(path, offset, chunk)
        by_chunk = mcaplog._chunk_records(data, pieces)
        for cid, found in by_chunk.items():
            at_once = mcaplog._group_records(data, pieces, cid)
            assert at_once is not None and found is not None
            for a, b in zip(at_once[:3], found[:3], strict=True):
                np.testing.assert_array_equal(a, b)
            checked += len(found[0])
    assert checked
