"""The numpy BLF reader (suspscan.formats.blf) against python-can's BLFReader, frame for
frame, on every BLF in the repository, on files python-can writes, on hand-built objects
python-can's writer does not make, and on damaged files."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import can
import numpy as np
import pytest

from suspscan.errors import SuspscanError
from suspscan.formats import blf, canlog

ROOT = Path(__file__).resolve().parent.parent
REPO_BLFS = sorted(
    [*(ROOT / "fixtures").glob("*.blf"), *(ROOT / "tests" / "data").rglob("*.blf")], key=lambda p: p.name
)


def python_can(path: Path) -> tuple[list[can.Message], int, bool]:
    """python-can's data frames (remote ones too), its error frame count, and whether it raised."""
    frames, errors = [], 0
    try:
        for msg in can.BLFReader(str(path)):
            if msg.is_error_frame:
                errors += 1
            else:
                frames.append(msg)
    except Exception:  # noqa: BLE001 - python-can raises many types on a damage
        return frames, errors, True
    return frames, errors, False


def assert_same_frames(path: Path, damaged: bool = False) -> blf.BlfFrames:
    """The numpy reader gives python-can's frames, field for field, and fails where it
    fails. In a ``damaged`` file it may stop earlier, at an object too small for its type
    that python-can reads on from the next object's bytes: its frames up to there."""
    want, errors, failed = python_can(path)
    got = blf.read(path)
    if damaged and got.damage is not None:
        assert len(got.t_s) <= len(want) and got.errors <= errors
        want = want[: len(got.t_s)]
    else:
        assert (got.damage is not None) == failed and got.errors == errors
    assert len(got.t_s) == len(want)
    if not want:
        return got
    rows = got.rows(np.arange(len(want)))
    np.testing.assert_array_equal(got.t_s, [m.timestamp for m in want])  # to the bit
    np.testing.assert_array_equal(got.can_id, [m.arbitration_id for m in want])
    np.testing.assert_array_equal(got.extended, [m.is_extended_id for m in want])
    np.testing.assert_array_equal(got.channel, [m.channel for m in want])
    np.testing.assert_array_equal(got.remote, [m.is_remote_frame for m in want])
    np.testing.assert_array_equal(got.length, [len(m.data) for m in want])
    for k, msg in enumerate(want):
        assert rows[k, : len(msg.data)].tobytes() == bytes(msg.data), k
        assert not rows[k, len(msg.data) :].any()
    return got


def assert_same_scan(path: Path, wanted: set[int] | None = None) -> None:
    """canlog.scan of a BLF (the numpy reader) equals its frame-by-frame scan through python-can."""
    ours, theirs = canlog.scan(path, "blf", wanted), canlog.scan_python_can(path, "blf", wanted)
    for name in ("t_ns", "can_id", "extended", "bus", "length", "data"):
        np.testing.assert_array_equal(getattr(ours.frames, name), getattr(theirs.frames, name), err_msg=name)
        assert getattr(ours.frames, name).dtype == getattr(theirs.frames, name).dtype, name
    assert ours.frames.data.shape == theirs.frames.data.shape
    assert ours.frames.buses == theirs.frames.buses
    assert (ours.counts, ours.errors, ours.remote) == (theirs.counts, theirs.errors, theirs.remote)
    # Besides python-can's: a note of what both readers skip (python-can's goes to its logger).
    notes = blf.read(path).notes
    assert ours.warnings[: len(notes)] == notes and len(ours.warnings) == len(notes) + len(theirs.warnings)


@pytest.mark.parametrize("path", REPO_BLFS, ids=lambda p: p.name)
def test_every_blf_in_the_repository_reads_as_python_can_reads_it(path):
    got = assert_same_frames(path)
    assert got.damage is None
    if len(got.t_s):
        assert_same_scan(path)
        assert_same_scan(path, {int(got.can_id[0])})


def test_the_repository_has_the_blf_files_these_tests_rely_on():
    names = {p.name for p in REPO_BLFS}
    assert "fig07_sine_bias.blf" in names and "test_CanFdMessage.blf" in names


def _messages(n: int, seed: int = 0) -> list[can.Message]:
    """Frames on three channels: 11- and 29-bit, classic and FD of every length, remote
    frames, error frames, and payloads that spell LOBJ (a false object start)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        t = 1.7e9 + k * 1e-4 + float(rng.integers(0, 1000)) * 1e-9
        ext = bool(rng.integers(2))
        ident = int(rng.integers(0, 1 << 29 if ext else 1 << 11))
        channel = int(rng.integers(3))
        kind = rng.random()
        if kind < 0.02:
            out.append(can.Message(timestamp=t, is_error_frame=True, arbitration_id=ident, channel=channel))
            continue
        if kind < 0.04:
            out.append(can.Message(timestamp=t, arbitration_id=ident, is_extended_id=ext, is_remote_frame=True,
                                   dlc=int(rng.integers(9)), channel=channel))  # fmt: skip
            continue
        fd = kind < 0.3
        size = int(rng.choice([0, 1, 8, 12, 16, 20, 24, 32, 48, 64])) if fd else int(rng.integers(9))
        data = bytearray(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
        if size >= 8 and rng.random() < 0.1:
            data[size - 6 : size - 2] = b"LOBJ"
        out.append(can.Message(timestamp=t, arbitration_id=ident, is_extended_id=ext, is_fd=fd, data=data,
                               channel=channel, is_rx=bool(rng.integers(2))))  # fmt: skip
    return out


def _write(path: Path, messages: list[can.Message], **options) -> Path:
    writer = can.BLFWriter(str(path), **options)
    for msg in messages:
        writer.on_message_received(msg)
    writer.stop()
    return path


@pytest.mark.parametrize(
    "options",
    [{}, {"compression_level": 0}, {"max_container_size": 1000}, {"max_container_size": 777, "compression_level": 0}],
    ids=["zlib", "uncompressed", "many-containers", "many-uncompressed"],
)
def test_files_python_can_writes_read_the_same(tmp_path, options):
    path = _write(tmp_path / "mixed.blf", _messages(4000), **options)
    got = assert_same_frames(path)
    assert got.errors > 0 and got.remote.any() and got.extended.any() and (got.length > 8).any()
    assert len(set(got.channel.tolist())) == 3
    assert_same_scan(path)
    assert_same_scan(path, {int(got.can_id[5]) | (1 << 31 if got.extended[5] else 0)})


def test_a_long_file_of_many_containers_reads_the_same(tmp_path):
    # One 8-byte frame every ms for 200 s: ~75 containers of 128 kB, objects straddling them.
    n = 200_000
    rng = np.random.default_rng(3)
    payloads = rng.integers(0, 256, (n, 8), dtype=np.uint8)
    messages = (
        can.Message(
            timestamp=1.6e9 + k * 1e-3,
            arbitration_id=0x310,
            is_extended_id=False,
            data=payloads[k].tobytes(),
            channel=0,
        )  # fmt: skip
        for k in range(n)
    )
    path = tmp_path / "long.blf"
    writer = can.BLFWriter(str(path))
    for msg in messages:
        writer.on_message_received(msg)
    writer.stop()
    assert path.read_bytes().count(b"LOBJ") > 50
    got = blf.read(path)
    np.testing.assert_array_equal(got.rows(np.arange(n)), payloads)
    np.testing.assert_array_equal(got.rows(), payloads)  # the uniform stream's payloads, read as it inflates
    assert got.stride == 8
    assert_same_scan(path)


# ---------------------------------------------------------------- hand-built objects


def _object(kind: int, body: bytes, ticks: int, version: int = 1, flags: int = 2, size: int | None = None) -> bytes:
    """One BLF object: base header, object header v1 or v2, body, python-can's padding."""
    header = struct.pack("<LHHQ", flags, 0, 0, ticks) if version == 1 else struct.pack("<LBxHQ8x", flags, 0, 0, ticks)
    if version not in (1, 2):
        header = bytes(16)
    total = 16 + len(header) + len(body) if size is None else size
    return struct.pack("<4sHHLL", b"LOBJ", 16 + len(header), version, total, kind) + header + body + bytes(total % 4)


def _file(inner: bytes, chunk: int = 100, method: int = 2) -> bytes:
    """A BLF file of the inner objects cut into containers of ``chunk`` bytes each."""
    out = bytearray(struct.pack("<4sL8BQQLL8H8H", b"LOGG", 144, 5, 0, 0, 0, 2, 6, 8, 1, 0, 0, 0, 0,
                                2024, 5, 3, 17, 8, 30, 15, 250, *[0] * 8))  # fmt: skip
    out += bytes(144 - len(out))
    for at in range(0, len(inner), chunk):
        part = inner[at : at + chunk]
        data = zlib.compress(part) if method == 2 else part
        size = 16 + 16 + len(data)
        out += struct.pack("<4sHHLL", b"LOBJ", 16, 1, size, 10) + struct.pack("<H6xL4x", method, len(part))
        out += data + bytes(size % 4)
    return bytes(out)


def _hand_built() -> bytes:
    """Every frame object type python-can reads, v1 and v2 headers, 10 us and ns stamps,
    an FD64 frame whose length runs past its bytes, a marker and an odd header version."""
    fd_data = bytes(range(64))
    objs = [
        _object(1, struct.pack("<HBBL8s", 1, 0, 8, 0x123, b"ABCDEFGH"), 1_000, flags=1),
        _object(86, struct.pack("<HBBL8s", 2, 0, 3, 0x18FF0001 | 1 << 31, b"xyz\0\0\0\0\0"), 2_000_000, version=2),
        _object(1, struct.pack("<HBBL8s", 1, 0x80, 4, 0x124, bytes(8)), 2_500_000),  # remote
        _object(1, struct.pack("<HBBL8s", 1, 0, 15, 0x125, b"12345678"), 2_600_000),  # dlc beyond 8
        _object(100, struct.pack("<HBBLLBBB5x64s", 3, 0, 13, 0x200, 0, 0, 1, 32, fd_data), 3_000_000),
        _object(100, struct.pack("<HBBLLBBB5x64s", 3, 0, 15, 0x201, 0, 0, 1, 200, fd_data), 3_100_000),
        _object(
            101,
            struct.pack("<BBBBLLLLLLLHBBL", 2, 12, 20, 0, 0x300, 0, 0x1000, 0, 0, 0, 0, 0, 0, 0, 0)
            + bytes(range(100, 112)),
            4_000_000,
            version=2,
        ),  # fmt: skip
        _object(
            101,
            struct.pack("<BBBBLLLLLLLHBBL", 2, 8, 8, 0, 0x301, 0, 0x1010, 0, 0, 0, 0, 0, 1, 0, 0) + bytes(8),
            4_100_000,
        ),  # remote FD64  # fmt: skip
        _object(73, struct.pack("<HHLBBBxLLH2x8s", 1, 0, 0, 0, 0, 8, 0, 0x7FF, 0, bytes(8)), 5_000_000),
        _object(96, bytes(40), 6_000_000),  # a global marker: neither reader takes it
        _object(1, struct.pack("<HBBL8s", 1, 0, 8, 0x126, bytes(8)), 7_000_000, version=3),  # unknown version
        _object(1, struct.pack("<HBBL8s", 1, 0, 2, 0x127, b"ok\0\0\0\0\0\0"), (1 << 54) + 12345),  # beyond 2**53
    ]
    return b"".join(objs)


@pytest.mark.parametrize("chunk, method", [(64, 2), (100, 0), (10_000, 2), (37, 0)])
def test_hand_built_objects_read_as_python_can_reads_them(tmp_path, chunk, method):
    path = tmp_path / "hand.blf"
    path.write_bytes(_file(_hand_built(), chunk, method))
    got = assert_same_frames(path)
    assert got.errors == 1 and len(got.t_s) == 9 and got.remote.sum() == 2
    assert got.length.tolist() == [8, 3, 0, 8, 32, 64, 20, 0, 2]  # remote frames carry no data
    assert any("unknown header version" in note for note in got.notes)
    assert_same_scan(path)


def test_an_unknown_compression_method_is_skipped_with_a_note(tmp_path):
    path = tmp_path / "method.blf"
    raw = bytearray(_file(_hand_built(), 10_000, 2))
    struct.pack_into("<H", raw, 144 + 16, 7)
    path.write_bytes(raw)
    got = assert_same_frames(path)
    assert not len(got.t_s) and any("compression method 7" in note for note in got.notes)


# ---------------------------------------------------------------- damage


def test_every_truncation_reads_the_frames_python_can_reads(tmp_path):
    raw = _write(tmp_path / "whole.blf", _messages(600, seed=4), max_container_size=900).read_bytes()
    cut = tmp_path / "cut.blf"
    for end in range(0, len(raw), 97):
        cut.write_bytes(raw[:end])
        if end < 72:
            with pytest.raises(SuspscanError, match="not a readable BLF file"):
                blf.read(cut)
            continue
        assert_same_frames(cut)


def test_damaged_sizes_and_bytes_end_cleanly_where_python_can_stops(tmp_path):
    rng = np.random.default_rng(5)
    raw = _write(tmp_path / "whole.blf", _messages(300, seed=6), compression_level=0).read_bytes()
    objects = [k for k in range(len(raw)) if raw.startswith(b"LOBJ", k)]
    path = tmp_path / "bad.blf"
    stopped = 0
    for _ in range(150):
        data = bytearray(raw)
        at = objects[int(rng.integers(len(objects)))] + int(rng.choice([4, 6, 8, 12]))
        # Sizes python-can walks in a loop forever (0) are left to the test below.
        struct.pack_into("<H", data, at, int(rng.choice([1, 3, 16, 17, 47, 49, 1000, 65535])))
        path.write_bytes(data)
        stopped += assert_same_frames(path, damaged=True).damage is not None
    assert stopped > 10  # the damage path is taken, not only the clean one


def test_an_object_of_size_zero_ends_the_read_instead_of_hanging(tmp_path):
    # python-can reads such an object again and again; the numpy reader stops there.
    inner = _hand_built()
    second = inner.index(b"LOBJ", 4)
    bad = bytearray(inner)
    struct.pack_into("<L", bad, second + 8, 0)
    path = tmp_path / "zero.blf"
    path.write_bytes(_file(bytes(bad), 10_000, 0))
    got = blf.read(path)
    assert len(got.t_s) == 1 and "too small for its type" in got.damage
    found = canlog.scan(path, "blf", None)
    assert any(w.startswith("damaged BLF file: read 1 frames") for w in found.warnings)


@pytest.mark.parametrize(
    "content, message",
    [
        (b"LOGG" + bytes(range(256)) * 4, "holds no data frames"),  # a header size past the end
        (b"LOGX" + bytes(200), "not a readable BLF file"),
        (b"LOGG", "not a readable BLF file"),
        (_file(b""), "holds no data frames"),
    ],
    ids=["garbage", "signature", "short", "no-frames"],
)
def test_files_that_hold_no_frames_give_one_line(tmp_path, content, message):
    path = tmp_path / "bad.blf"
    path.write_bytes(content)
    with pytest.raises(SuspscanError, match=message) as err:
        canlog.scan(path, "blf", None)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)


# ---------------------------------------------------------------- the uniform-stream path


def _general(monkeypatch: pytest.MonkeyPatch, path: Path) -> blf.BlfFrames:
    """blf.read of a file through the general walk, the uniform-stream path turned off."""
    with monkeypatch.context() as m:
        m.setattr(blf, "_uniform", lambda *args: None)
        return blf.read(path)


def assert_same_as_general(monkeypatch: pytest.MonkeyPatch, path: Path) -> bool:
    """blf.read equals the general walk's read, field for field; whether it took the uniform path."""
    taken = []
    uniform = blf._uniform

    def spy(*args):
        got = uniform(*args)
        taken.append(got is not None)
        return got

    monkeypatch.setattr(blf, "_uniform", spy)
    got, want = blf.read(path), _general(monkeypatch, path)
    for name in ("t_s", "channel", "can_id", "extended", "remote", "length"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
        assert getattr(got, name).dtype == getattr(want, name).dtype, name
    np.testing.assert_array_equal(got.rows(), want.rows())
    np.testing.assert_array_equal(got.rows(np.arange(len(got.t_s))[::3]), want.rows(np.arange(len(want.t_s))[::3]))
    assert (got.errors, got.damage, got.notes) == (want.errors, want.damage, want.notes)
    return taken == [True]


def _classic(n: int, seed: int) -> list[can.Message]:
    """Classic frames only (remote ones too, three channels, 11- and 29-bit): objects of one size."""
    return [m for m in _messages(n, seed) if not (m.is_fd or m.is_error_frame)]


@pytest.mark.parametrize(
    "options",
    [{}, {"compression_level": 0}, {"max_container_size": 1000}, {"max_container_size": 777, "compression_level": 0}],
    ids=["zlib", "uncompressed", "many-containers", "many-uncompressed"],
)
def test_a_uniform_stream_reads_as_the_general_walk_reads_it(tmp_path, monkeypatch, options):
    path = _write(tmp_path / "classic.blf", _classic(3000, seed=8), **options)
    assert assert_same_as_general(monkeypatch, path)
    got = assert_same_frames(path)
    assert got.remote.any() and got.extended.any() and len(set(got.channel.tolist())) == 3
    assert_same_scan(path)
    assert_same_scan(path, {int(got.can_id[7]) | (1 << 31 if got.extended[7] else 0)})


def test_hand_built_uniform_objects_read_as_python_can_reads_them(tmp_path, monkeypatch):
    # CAN_MESSAGE2 with v2 headers, 10 us and ns stamps, a dlc beyond 8, a count beyond 2**53.
    objs = [
        _object(86, struct.pack("<HBBL8s", 1, 0, 8, 0x123, b"ABCDEFGH"), 1_000, version=2, flags=1),
        _object(86, struct.pack("<HBBL8s", 2, 0, 3, 0x18FF0001 | 1 << 31, b"xyz\0\0\0\0\0"), 2_000_000, version=2),
        _object(86, struct.pack("<HBBL8s", 1, 0x80, 4, 0x124, bytes(8)), 2_500_000, version=2),  # remote
        _object(86, struct.pack("<HBBL8s", 1, 0, 15, 0x125, b"12345678"), 2_600_000, version=2),
        _object(86, struct.pack("<HBBL8s", 1, 0, 2, 0x127, b"ok\0\0\0\0\0\0"), (1 << 54) + 12345, version=2),
    ]
    path = tmp_path / "uniform.blf"
    path.write_bytes(_file(b"".join(objs), 50, 2))
    assert assert_same_as_general(monkeypatch, path)
    got = assert_same_frames(path)
    assert got.length.tolist() == [8, 3, 0, 8, 2]
    assert_same_scan(path)


def test_truncations_and_damage_of_a_uniform_stream_read_as_before(tmp_path, monkeypatch):
    raw = _write(tmp_path / "whole.blf", _classic(500, seed=9), max_container_size=900).read_bytes()
    cut = tmp_path / "cut.blf"
    for end in range(144, len(raw), 89):
        cut.write_bytes(raw[:end])
        assert_same_as_general(monkeypatch, cut)
        assert_same_frames(cut)
    rng = np.random.default_rng(10)
    objects = [k for k in range(len(raw)) if raw.startswith(b"LOBJ", k)]
    bad = tmp_path / "bad.blf"
    stopped = 0
    for _ in range(40):  # a container's deflate bytes spoiled: the read stops there, as python-can's does
        data = bytearray(raw)
        at = objects[int(rng.integers(len(objects)))] + 32 + int(rng.integers(2, 40))
        data[at : at + 4] = bytes(rng.integers(0, 256, 4, dtype=np.uint8))
        bad.write_bytes(data)
        assert_same_as_general(monkeypatch, bad)
        stopped += "does not inflate" in (assert_same_frames(bad, damaged=True).damage or "")
    assert stopped > 10


@pytest.mark.parametrize("declared", [0, 1, 10**9])
def test_a_container_that_declares_another_size_reads_as_python_can_reads_it(tmp_path, declared):
    # The stream is laid out by the declared sizes; a lie is met by growing it, as python-can ignores them.
    raw = bytearray(_write(tmp_path / "whole.blf", _classic(400, seed=11), max_container_size=900).read_bytes())
    at = 144
    while at < len(raw):
        size = struct.unpack_from("<L", raw, at + 8)[0]
        struct.pack_into("<L", raw, at + 24, declared)
        at += size + size % 4
    path = tmp_path / "declared.blf"
    path.write_bytes(raw)
    got = assert_same_frames(path)
    assert got.damage is None and len(got.t_s) > 250
    assert_same_scan(path)
