"""The numpy ASC and candump readers (suspscan.formats.cantext) against python-can's
ASCReader and CanutilsLogReader, frame for frame: on every ASC and candump file in the
repository, on files python-can writes (standard, extended, CAN FD, remote and error
frames on several channels), on hand-written lines python-can's writers do not make, and
on mutated files, where a line the numpy reader leaves to python-can makes the scan
read the file with python-can and say why."""

from __future__ import annotations

import io
from pathlib import Path

import can
import numpy as np
import pytest

from suspscan.errors import SuspscanError
from suspscan.formats import canlog, cantext

ROOT = Path(__file__).resolve().parent.parent
REPO_TEXT = sorted(
    [
        p
        for pattern in ("*.asc", "*.log")
        for p in (*ROOT.joinpath("fixtures").rglob(pattern), *ROOT.joinpath("tests", "data").rglob(pattern))
    ],
    key=lambda p: p.name,
)
CONTAINER = {".asc": "asc", ".log": "candump"}
FALLBACK = "read by python-can, frame by frame"


def scans(path: Path, wanted: set[int] | None = None):
    """(the numpy scan or its error, python-can's scan or its error)."""
    out = []
    for scan in (canlog.scan, lambda p, c, w: canlog.scan_python_can(p, c, w)):
        try:
            out.append(scan(path, CONTAINER[path.suffix], wanted))
        except SuspscanError as err:
            out.append(err)
    return out


def assert_same_scan(path: Path, wanted: set[int] | None = None, fallback: bool | None = False) -> None:
    """canlog.scan (the numpy reader) gives python-can's frames, counts and refusals; it
    read the file itself unless ``fallback`` (None: either)."""
    ours, theirs = scans(path, wanted)
    if isinstance(theirs, Exception) or isinstance(ours, Exception):
        assert type(ours) is type(theirs), (ours, theirs)
        if fallback is False:
            assert str(ours) == str(theirs)
        return
    for name in ("t_ns", "can_id", "extended", "bus", "length", "data"):
        a, b = getattr(ours.frames, name), getattr(theirs.frames, name)
        np.testing.assert_array_equal(a, b, err_msg=name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
    assert ours.frames.buses == theirs.frames.buses
    assert (ours.counts, ours.errors, ours.remote) == (theirs.counts, theirs.errors, theirs.remote)
    fell_back = bool(ours.warnings) and ours.warnings[0].startswith(f"{CONTAINER[path.suffix].upper()} file {FALLBACK}")
    if fallback is not None:
        assert fell_back == fallback, ours.warnings
    assert ours.warnings[fell_back:] == theirs.warnings


@pytest.mark.parametrize("path", REPO_TEXT, ids=lambda p: p.name)
def test_every_asc_and_candump_file_in_the_repository_reads_as_python_can_reads_it(path):
    assert_same_scan(path)
    assert_same_scan(path, {0x64, 0x18EBFF00 | 1 << 31})


def test_the_repository_has_the_files_these_tests_rely_on():
    assert {"logfile.asc", "logfile_errorframes.asc", "issue_1256.asc"} <= {p.name for p in REPO_TEXT}


def _messages(n: int, seed: int = 0) -> list[can.Message]:
    """Standard, extended, CAN FD (with and without bit rate switch), remote and error
    frames on three channels, payloads of every length."""
    rng = np.random.default_rng(seed)
    out = []
    t = 1.7e9 + rng.uniform(0, 1)
    for i in range(n):
        t += float(rng.uniform(1e-6, 2e-3))
        kind = rng.integers(10)
        channel = int(rng.integers(3))
        extended = bool(rng.integers(2))
        can_id = int(rng.integers(1 << 29 if extended else 1 << 11))
        if kind == 0:
            out.append(can.Message(timestamp=t, is_error_frame=True, channel=channel))
        elif kind == 1:
            out.append(
                can.Message(timestamp=t, arbitration_id=can_id, is_extended_id=extended, is_remote_frame=True,
                            dlc=int(rng.integers(9)), channel=channel)
            )  # fmt: skip
        elif kind <= 3:
            size = int(rng.choice([0, 1, 8, 12, 16, 20, 24, 32, 48, 64]))
            out.append(
                can.Message(timestamp=t, arbitration_id=can_id, is_extended_id=extended, is_fd=True,
                            bitrate_switch=bool(rng.integers(2)), data=rng.bytes(size), channel=channel)
            )  # fmt: skip
        else:
            out.append(
                can.Message(timestamp=t, arbitration_id=can_id, is_extended_id=extended,
                            data=rng.bytes(int(rng.integers(9))), channel=channel, is_rx=bool(i % 2))
            )  # fmt: skip
    return out


def write_asc(path: Path, messages: list[can.Message]) -> Path:
    writer = can.ASCWriter(str(path))
    for msg in messages:
        writer.on_message_received(msg)
    writer.stop()
    return path


def write_candump(path: Path, messages: list[can.Message], interface: bool = True) -> Path:
    text = io.StringIO()
    writer = can.CanutilsLogWriter(text)
    for msg in messages:
        if interface:
            msg.channel = f"can{msg.channel}" if isinstance(msg.channel, int) else msg.channel
        writer.on_message_received(msg)
    path.write_text(text.getvalue())
    return path


@pytest.mark.parametrize("seed", [0, 1])
def test_files_python_can_writes_read_the_same(tmp_path, seed):
    asc = write_asc(tmp_path / "all.asc", _messages(3000, seed))
    assert_same_scan(asc)
    assert_same_scan(asc, set())
    log = write_candump(tmp_path / "all.log", _messages(3000, seed))
    assert_same_scan(log)
    assert_same_scan(log, {int(canlog.keys(canlog.scan(log, "candump", None).frames)[0])})
    # python-can's channel numbers as candump interfaces ("0": CAN1).
    assert_same_scan(write_candump(tmp_path / "numbers.log", _messages(500, seed), interface=False))


def test_a_file_of_many_blocks_reads_the_same(tmp_path, monkeypatch):
    monkeypatch.setattr(cantext, "BLOCK", 4096)
    assert_same_scan(write_asc(tmp_path / "long.asc", _messages(4000, 5)))
    assert_same_scan(write_candump(tmp_path / "long.log", _messages(4000, 5)))


def test_suspscans_own_logs_read_the_same(tmp_path, genesis):
    from suspscan.simulation.logs import simulate_log
    from suspscan.simulation.roads import parse_road

    for suffix in (".asc", ".log"):
        log = tmp_path / f"run{suffix}"
        simulate_log(genesis, parse_road("sine"), log, 3.0, 500.0, seed=1)
        assert_same_scan(log)
        assert_same_scan(log, {0x310})


ASC_HEAD = "date Tue May 27 04:09:35.000 pm 2014\nbase {base}  timestamps absolute\ninternal events logged\n"
ASC_LINES = [
    "// version 10.0.1",
    "Begin Triggerblock Tue May 27 04:09:35.000 pm 2014",
    "   0.000000 Start of measurement",
    "   0.015991 CAN 1 Status:chip status error passive - TxErr: 132 RxErr: 0",
    "   1.015991 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%",
    "   2.501000 1 ErrorFrame",
    "   2.501020 2 ErrorFrame Flags = 0xe CodeExt = 0x20a2 Code = 0x82 ID = 0 DLC = 0",
    "   2.510001 2 100 Tx r",
    "   2.584921 4 300 Tx r 8 Length = 1704000 BitCount = 145 ID = 88888888x",
    "   3.098426 1  18EBFF00x       Rx d 8 01 A0 0F A6 60 3B D1 40    Length = 273910 BitCount = 141",
    "   3.1 1  1A       rx d 3 01 A0 0F",
    "   3.2 3  1B       Tx D 2 01 A0 0F 33",
    "   3.3 3  1C       Txx d 12 01 02 03 04 05 06 07 08 09",
    "   3.4\t1\t7FF\tRx\td\t0",
    "   3.5 1  7fe Rx d 1 5",
    "   3.297743 1  J1939TP FEE3p        6    0  0   -   Rx   d 23 A0 0F A6 60 3B D1 40",
    "  30.005071 CANFD   2 Rx        300  Generic_Name_12                  1 0 8  8 01 02 03 04 05 06 07 08 "
    "  102203  133   303000 e0006659 46500250 4b140250 20011736 2001040d",
    "  30.300981 CANFD   3 Tx     50005x                                0 0 5 0 140000 73 200050 7a60 46500250",
    "  30.506898 CANFD   4 Rx        4EE                                   0 0 9 12 01 02 03 04 00 00 00 00 00 "
    "00 00 00 1331984 11 0 46500250 460a0250 20011736 20010205",
    "  30.806898 CANFD   5 Tx ErrorFrame Not Acknowledge error, dominant error flag fffe c7 31ca Arb. 556 44 0 0",
    "  31.0 canfd 1 Rx 100 0 0 8 8 01 02 03 04 05 06 07 08",
    "  31.1 CANFD 1 Rx 101 1 0 8 3 01 02",
    "  31.2 5 1D Rx d 8 01 02",
    "  113.016026 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%",
    "1.5 1 12 Rx d 2 AA BB",
    "123456789.123456789012 1 13 Rx d 1 CC",
    "0.1234567890123456789012 1 14 Rx d 1 DD",
    "",
    "End TriggerBlock",
]

ASC_DEC_LINES = [
    *ASC_LINES[:9],
    "   3.098426 1  418119424x       Rx d 8 1 160 15 166 96 59 209 64    Length = 273910 BitCount = 141",
    "   3.1 1  26       rx d 3 1 160 15",
    "   3.4\t1\t2047\tRx\td\t0",
    "  30.005071 CANFD   2 Rx        768  Generic_Name_12                  1 0 8  8 1 2 3 4 5 6 7 255 "
    "  102203  133   303000 e0006659 46500250",
    "  30.300981 CANFD   3 Tx     327685x                                0 0 5 0 140000 73 200050 7a60 46500250",
    "  30.506898 CANFD   4 Rx        1262                                   0 0 9 12 1 2 3 4 0 0 0 0 0 0 0 0",
    "  31.2 5 29 Rx d 8 1 2",
    "End TriggerBlock",
]


@pytest.mark.parametrize("base", ["hex", "dec"])
@pytest.mark.parametrize("newline", ["\n", "\r\n", "\r"])
def test_hand_written_asc_lines_read_as_python_can_reads_them(tmp_path, base, newline):
    path = tmp_path / "hand.asc"
    lines = ASC_LINES if base == "hex" else ASC_DEC_LINES
    path.write_bytes((ASC_HEAD.format(base=base) + "\n".join(lines)).replace("\n", newline).encode())
    ours, theirs = scans(path)
    assert len(theirs.frames.t_ns) >= 6  # the lines are read, not all refused
    assert_same_scan(path)


CANDUMP_LINES = [
    "(1436509052.249713) can0 123#DEADBEEF R",
    "(1436509052.249714) can0 12345678#00 T",
    "(1436509052.249715) vcan1 1F334455#1122334455667788",
    "(1436509052.249716) can0 123#R",
    "(1436509052.249717) can0 123#R7",
    "(1436509052.249718) can1 321##1001122334455667788",
    "(1436509052.249719) can1 321##3",
    "(0.5) 0 7FF#0",
    "(5) 00 7FE#ABC",
    "(.5) can0 7FD#",
    "(1234567890.1234567890123) can0 7FC#01",
    "(1436509052.249720) can0 200000A0#0000000000000000",
    "   (1436509052.249721)    can0    124#01    ",
    "",
]


def test_hand_written_candump_lines_read_as_python_can_reads_them(tmp_path):
    path = tmp_path / "hand.log"
    path.write_text("\n".join(CANDUMP_LINES))
    assert_same_scan(path)
    ours = canlog.scan(path, "candump", None)
    assert ours.frames.buses == ("can0", "vcan1", "can1", "CAN1") and ours.errors == 1 and ours.remote == 2


@pytest.mark.parametrize(
    ("container", "line", "why"),
    [
        ("asc", "   3.0 1  0x10 Rx d 1 01", "an identifier python-can reads otherwise"),
        ("asc", "   3.0 1  10 Rx d 1 1_0", "a data byte python-can does not read as a byte"),
        ("asc", "   3.0 1  10 Rx d", "a data frame without its length"),
        ("asc", "   3.0 1  10 Rx", "a frame line cut short"),
        ("asc", "   3.0 1  10 Rx d 8 01 02 03 Length = 0", "a data byte"),
        ("asc", "   3.0 CANFD 1 Rx 10 0 0 8", "a CAN FD frame cut short"),
        ("asc", "   3.0 1  10 Rx d 1 01\x0c", "byte 0x0c"),
        ("asc", "   3.0 1  10 Rx d 1 01 é", "not ASCII"),
        ("candump", "(1.0) can0 10#0G", "data python-can reads otherwise"),
        ("candump", "(1.0) can0 10-00", "a frame without '#'"),
        ("candump", "(1e3) can0 10#00", "a time python-can reads otherwise"),
        ("candump", "(1.0) can0 10#00 x", "not the fields of a candump -L line"),
        ("candump", "(1.0) can0 10##", "CAN FD flags python-can fails on"),
    ],
)
def test_lines_left_to_python_can_are_read_by_it_with_the_reason(tmp_path, container, line, why):
    good = "   2.0 1  10 Rx d 1 01" if container == "asc" else "(0.5) can0 10#01"
    path = tmp_path / ("odd.asc" if container == "asc" else "odd.log")
    path.write_text((ASC_HEAD.format(base="hex") if container == "asc" else "") + f"{good}\n{line}\n{good}\n")
    with pytest.raises(cantext.UnhandledError, match=why):
        (cantext.read_asc if container == "asc" else cantext.read_candump)(path)
    assert_same_scan(path, fallback=True)
    found = canlog.scan(path, container, None)
    assert found.warnings[0].startswith(f"{container.upper()} file {FALLBACK}: line ") and why in found.warnings[0]


def test_files_without_data_frames_give_one_line(tmp_path):
    for name, text, message in [
        (
            "errors.asc",
            ASC_HEAD.format(base="hex") + "   2.5 1 ErrorFrame\n",
            r"holds no data frames \(1 error frames\)",
        ),
        ("header.asc", ASC_HEAD.format(base="hex"), r"holds no data frames \(0 error frames\)"),
        ("text.log", "hello\n", "damaged CANDUMP file"),
        ("blank.log", "\n\n  \n", r"holds no data frames \(0 error frames\)"),
    ]:
        path = tmp_path / name
        path.write_text(text)
        with pytest.raises(SuspscanError, match=message) as err:
            canlog.scan(path, CONTAINER[path.suffix], None)
        assert str(err.value).startswith(f"{path}: ") and "\n" not in str(err.value)
        assert_same_scan(path, fallback=None)


def _mutations(data: bytes, rng: np.random.Generator, tokens: list[bytes]) -> bytes:
    out = bytearray(data)
    for _ in range(int(rng.integers(1, 4))):
        n = len(out)
        choice = rng.integers(4)
        at = int(rng.integers(n)) if n else 0
        if choice == 0:
            del out[at : at + int(rng.integers(1, 40))]
        elif choice == 1 and n:
            out[at] = int(rng.choice(list(b" \t\n#.xXrR0189aFfG-_()")))
        elif choice == 2:
            out[at:at] = tokens[int(rng.integers(len(tokens)))]
        else:
            del out[at:]
    return bytes(out)


@pytest.mark.parametrize("container", ["asc", "candump"])
def test_mutated_files_read_as_python_can_reads_them(tmp_path, container):
    """Any bytes: the same frames as python-can, or python-can's read with a warning, or
    the same refusal."""
    rng = np.random.default_rng(11)
    messages = _messages(60, 3)
    seed = (write_asc if container == "asc" else write_candump)(tmp_path / f"seed.{container}", messages)
    data = seed.read_bytes()
    odd = [b" ", b"  x", b" ErrorFrame ", b" CANFD ", b" r ", b" d ", b"#", b"##1", b" R", b" 0x1", b" 1_0", b"\r"]
    path = seed.with_name("mutated" + seed.suffix)
    path = path.with_suffix(".asc" if container == "asc" else ".log")
    handled = 0
    for _ in range(300):
        path.write_bytes(_mutations(data, rng, odd))
        assert_same_scan(path, fallback=None)
        try:
            (cantext.read_asc if container == "asc" else cantext.read_candump)(path)
            handled += 1
        except cantext.UnhandledError:
            pass
    # Most mutated ASC files are still read by numpy; a mutated candump line is mostly one
    # python-can fails on, which the numpy reader leaves to it.
    assert handled > (100 if container == "asc" else 30)


@pytest.mark.parametrize(
    "head",
    [
        "date Sam Sep 30 15:06:13.191 2017\nbase dec  timestamps relative\n// a comment\nno internal events logged\n",
        "date Sam Sep 30 15:06:13.191 2017\nbase hex\n",  # the header ends at (and takes) the first frame line
        "",
        "base HEX  timestamps absolute\n",  # python-can refuses the upper-case base
        "date Mär 30 15:06:13.191 2017\n",  # a German month: text that is not ASCII, in the header
        "\n".join(["// comment"] * 20) + "\n",
    ],
)
def test_asc_headers_are_read_as_python_can_reads_them(tmp_path, head):
    path = tmp_path / "head.asc"
    path.write_text(head + "   0.1 1  10 Rx d 1 16\n   0.2 1  11 Rx d 2 01 02\n", encoding="utf-8")
    assert_same_scan(path, fallback=True if "HEX" in head else False)


@pytest.fixture(scope="module")
def fuzz_seeds(tmp_path_factory: pytest.TempPathFactory) -> dict:
    from fuzzing import make_seeds

    return make_seeds(tmp_path_factory.mktemp("seeds"))


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["asc", "candump"])
def test_the_fuzz_campaigns_inputs_read_as_python_can_reads_them(tmp_path, fmt, fuzz_seeds):
    """The fuzz campaign checks that no input ends in an internal error; here its inputs
    also give python-can's frames (inputs 0-99; 1,500 of each were checked so when this
    was written)."""
    from fuzzing import mutate

    seed = fuzz_seeds[fmt]
    path = tmp_path / ("input.asc" if fmt == "asc" else "input.log")
    for k in range(100):
        path.write_bytes(mutate(seed, k))
        assert_same_scan(path, fallback=None)
        assert_same_scan(path, {0x310}, fallback=None)
