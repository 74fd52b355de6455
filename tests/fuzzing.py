"""A structure-aware fuzzer for the log readers, run in-process.

Seeds are small valid logs written by suspscan's writers (the real mcap, rosbags and csv
writers), with the fault-label topic. Each input is one seed with a few mutations:
truncation, byte flips, random or zeroed ranges, inserted and deleted ranges, and edits
that know the container (MCAP record lengths and chunk CRCs, ROS 1 record-header
lengths, sqlite3 pages, CSV cells). Each input is read and analysed as ``analyze`` does
(``read_log``, then ``diagnose`` and the JSON summary) under a watchdog. The outcome is
``ok`` (exit 0), ``error`` (a :class:`SuspscanError`: exit 2), ``internal`` (any other
exception: exit 3, a bug) or ``hang`` (over the time limit).

Input ``k`` of a format is rebuilt from (format, k) alone, so a failure reproduces with
:func:`mutate` and :func:`run_one`.
"""

from __future__ import annotations

import re
import shutil
import signal
import struct
import tempfile
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from suspscan.datatypes import SensorLog
from suspscan.diagnosis.corner import diagnose
from suspscan.errors import SuspscanError
from suspscan.formats import write_log
from suspscan.formats.ingest import read_log
from suspscan.report.common import corner_summary
from suspscan.simulation.faults import fault_intervals, label_events, parse_fault

FORMATS = (
    "mcap",
    "mcap-json",
    "mcap-ros1",
    "mcap-protobuf",
    "ros1-none",
    "ros1-lz4",
    "ros1-bz2",
    "ros2-sqlite3",
    "ros2-mcap",
    "csv",
    "mdf4",
    "blf",
    "asc",
    "candump",
)
CHANNELS = {
    "sprung": "/suspension/sprung_imu.linear_acceleration.z",
    "unsprung": "/suspension/unsprung_imu.linear_acceleration.z",
}
COLUMNS = {"sprung": "sprung_accel", "unsprung": "unsprung_accel"}
SIGNALS = {"sprung": "SUSP_ACCEL.BodyAccelZ", "unsprung": "SUSP_ACCEL.WheelAccelZ"}


class WatchdogError(Exception):
    """The watchdog fired."""


@dataclass(frozen=True)
class Seed:
    """A valid log: the bytes of its one file, and how to lay them out on disk."""

    fmt: str
    data: bytes
    name: str  # file name; inside a folder with metadata.yaml for ROS 2 bags
    metadata: bytes | None = None


def make_seeds(workdir: Path, duration: float = 3.0, rate: float = 200.0) -> dict[str, Seed]:
    """One small valid log per fuzzed format, with a bias fault and its label topic."""
    n = int(duration * rate)
    t = np.arange(n) / rate
    rng = np.random.default_rng(7)
    accel = np.column_stack([0.3 * np.sin(2 * np.pi * t), 2.0 * np.sin(2 * np.pi * 9 * t)])
    accel += rng.normal(0, [0.02, 0.2], (n, 2))
    faults = [parse_fault("sprung:bias:0.5@1.5")]
    truth = np.column_stack([faults[0].mask(t), np.zeros(n, bool)])
    log = SensorLog(t, accel + np.column_stack([truth[:, 0] * 0.5, np.zeros(n)]), truth, {})
    seeds = {}
    for fmt in FORMATS:
        base, _, compression = fmt.partition("-") if fmt.startswith("ros1") else (fmt, "", "")
        suffix = {"csv": "csv", "ros1": "bag", "mdf4": "mf4", "blf": "blf", "asc": "asc", "candump": "log"}
        name = f"seed.{suffix[base]}" if base in suffix else "seed.mcap" if base.startswith("mcap") else "seed"
        out = workdir / fmt / name
        out.parent.mkdir(parents=True, exist_ok=True)
        events = label_events(log.start_ns, fault_intervals(faults))
        options = {"compression": compression} if base == "ros1" else {}
        channels = {"csv": COLUMNS, "mdf4": COLUMNS, "blf": SIGNALS, "asc": SIGNALS, "candump": SIGNALS}.get(
            fmt, CHANNELS
        )
        write_log(out, log, channels, events, {"schema": "suspscan.labels/1"}, base, **options)
        if out.is_dir():
            storage = next(p for p in out.iterdir() if p.name != "metadata.yaml")
            seeds[fmt] = Seed(fmt, storage.read_bytes(), storage.name, (out / "metadata.yaml").read_bytes())
        else:
            seeds[fmt] = Seed(fmt, out.read_bytes(), out.name)
    return seeds


# ---------------------------------------------------------------- mutations


def _mcap_records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of the top-level MCAP records, as far as they parse."""
    out, at = [], 8
    while at + 9 <= len(data):
        opcode, length = data[at], struct.unpack_from("<Q", data, at + 1)[0]
        out.append((at, opcode, length))
        if at + 9 + length > len(data):
            break
        at += 9 + length
    return out


def _ros1_records(data: bytes) -> list[int]:
    """Offsets of the ROS 1 top-level records (u32 header length, header, u32 data length, data)."""
    out, at = [], 13  # after "#ROSBAG V2.0\n"
    while at + 8 <= len(data) and len(out) < 10_000:
        out.append(at)
        header = struct.unpack_from("<I", data, at)[0]
        if at + 4 + header + 4 > len(data):
            break
        size = struct.unpack_from("<I", data, at + 4 + header)[0]
        at += 8 + header + size
    return out


def _structural(fmt: str, data: bytearray, rng: np.random.Generator) -> None:
    """One edit that knows the container: a length or CRC field, a page, a cell."""
    if fmt.startswith("mcap") or fmt == "ros2-mcap":
        records = _mcap_records(bytes(data))
        if not records:
            return
        at, opcode, length = records[rng.integers(len(records))]
        choice = rng.integers(4)
        if choice == 0:  # wrong record length
            new = int(rng.choice([0, 1, length - 1, length + 1, length * 2, 2**32, 2**63 - 1]))
            struct.pack_into("<Q", data, at + 1, max(0, new) % 2**64)
        elif choice == 1 and opcode == 0x06 and length > 40:  # a chunk: wrong CRC or uncompressed size
            field = at + 9 + int(rng.choice([16, 24]))
            struct.pack_into("<I", data, field, int(rng.integers(2**32)))
        elif choice == 2:  # wrong opcode
            data[at] = int(rng.integers(256))
        else:  # flip bytes inside one record's body
            for _ in range(int(rng.integers(1, 6))):
                if length:
                    data[at + 9 + int(rng.integers(min(length, len(data) - at - 9) or 1))] ^= 1 << int(rng.integers(8))
    elif fmt.startswith("ros1"):
        records = _ros1_records(bytes(data))
        if not records:
            return
        at = records[rng.integers(len(records))]
        header = struct.unpack_from("<I", data, at)[0]
        if rng.random() < 0.5:  # wrong header or data length
            target = at if rng.random() < 0.5 else at + 4 + header
            if target + 4 <= len(data):
                struct.pack_into("<I", data, target, int(rng.choice([0, 1, 3, 2**31, int(rng.integers(2**32))])))
        else:  # a header field's length or an op byte
            inside = at + 4 + int(rng.integers(max(header, 1)))
            if inside < len(data):
                data[inside] = int(rng.integers(256))
    elif fmt == "mdf4":  # an MDF block (##XX, reserved, length, link count): its length or a link
        blocks = [m.start() for m in re.finditer(rb"##[A-Z]{2}", bytes(data))]
        if not blocks:
            return
        at = blocks[rng.integers(len(blocks))]
        field = at + int(rng.choice([8, 16, 24, 32]))
        if field + 8 <= len(data):
            struct.pack_into("<Q", data, field, int(rng.choice([0, 1, 7, 2**31, 2**63 - 1, int(rng.integers(2**32))])))
    elif fmt == "blf":  # a BLF object (LOBJ, header size, version, object size, type): a size or the type
        objects = [m.start() for m in re.finditer(rb"LOBJ", bytes(data))]
        if not objects:
            return
        at = objects[rng.integers(len(objects))] + int(rng.choice([4, 8, 12]))
        if at + 4 <= len(data):
            struct.pack_into("<I", data, at, int(rng.choice([0, 1, 16, 2**31, int(rng.integers(2**32))])))
    elif fmt == "ros2-sqlite3":
        page = 4096 * int(rng.integers(max(len(data) // 4096, 1)))
        for _ in range(int(rng.integers(1, 16))):
            k = page + int(rng.integers(4096))
            if k < len(data):
                data[k] = int(rng.integers(256))
    elif fmt in ("asc", "candump") and rng.random() < 0.5:  # a field of a frame line: an odd one
        text = bytes(data)
        fields = [m.span() for m in re.finditer(rb"[^ \t\n]+", text)]
        if not fields:
            return
        odd = [b"", b"x", b"ErrorFrame", b"CANFD", b"r", b"R", b"d", b"#", b"##1", b"123#", b"0x1F", b"1_0", b"-1",
               b"FFFFFFFFF", b"1e3", b"(1.5)", b"99", b"Rx", b"\t", b"\r", b"\x0c", b"\xc3\xa9", b"1."]  # fmt: skip
        at, end = fields[int(rng.integers(len(fields)))]
        data[at:end] = odd[int(rng.integers(len(odd)))]
    else:  # csv, asc and candump: replace a cell or a delimiter with something odd
        text = data.decode("utf-8", "replace")
        odd = ["", "nan", "inf", "-", "1e400", "0x10", '"', ",", ";", "\t", "é", "1,5", "  ", "\x00", "time_s"]
        cut = int(rng.integers(len(text) or 1))
        end = text.find(",", cut)
        end = len(text) if end < 0 else end
        text = text[:cut] + str(rng.choice(odd)) + text[end:]
        data[:] = text.encode("utf-8", "surrogatepass")


def mutate(seed: Seed, k: int) -> bytes:
    """Input ``k`` of a format: its seed with 1-3 mutations drawn from (format, k)."""
    rng = np.random.default_rng([FORMATS.index(seed.fmt), k])
    data = bytearray(seed.data)
    for _ in range(int(rng.integers(1, 4))):
        n = len(data)
        if n == 0:
            break
        choice = rng.integers(8)
        if choice == 0:  # truncate
            del data[int(rng.integers(n)) :]
        elif choice == 1:  # flip bits
            for _ in range(int(rng.integers(1, 9))):
                data[int(rng.integers(n))] ^= 1 << int(rng.integers(8))
        elif choice == 2:  # random bytes over a range
            at, size = int(rng.integers(n)), int(rng.integers(1, 256))
            data[at : at + size] = rng.bytes(min(size, n - at))
        elif choice == 3:  # zero a range
            at, size = int(rng.integers(n)), int(rng.integers(1, 4096))
            data[at : at + size] = bytes(min(size, n - at))
        elif choice == 4:  # duplicate a range
            at, size = int(rng.integers(n)), int(rng.integers(1, 1024))
            data[at:at] = data[at : at + size]
        elif choice == 5:  # delete a range
            at, size = int(rng.integers(n)), int(rng.integers(1, 1024))
            del data[at : at + size]
        else:
            _structural(seed.fmt, data, rng)
    return bytes(data)


# ---------------------------------------------------------------- running


def _write(seed: Seed, data: bytes, folder: Path) -> Path:
    """Lay the input out as its format wants, in an emptied ``folder``."""
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    if seed.metadata is not None:
        bag = folder / "bag"
        bag.mkdir()
        (bag / "metadata.yaml").write_bytes(seed.metadata)
        (bag / seed.name).write_bytes(data)
        return bag
    path = folder / seed.name
    path.write_bytes(data)
    return path


def analyse(path: Path, vehicle: object, evaluator: object, check: object) -> None:
    """What ``analyze`` does before writing files: list, diagnose, summarise."""
    read_log(path)
    d = diagnose(path, vehicle, evaluator)
    corner_summary(d, check)


class StreamedDiffersError(AssertionError):
    """The streamed verdict differs from the whole-log one."""


def analyse_streamed(path: Path, vehicle: object, evaluator: object, check: object) -> None:
    """The streamed analysis (:func:`~suspscan.diagnosis.streamed_corner.diagnose_streamed`,
    which reads an MCAP file chunk by chunk) and, where it gives a verdict, the whole-log
    one, which must be equal: intervals and verdicts."""
    from suspscan.diagnosis.streamed_corner import diagnose_streamed

    streamed = diagnose_streamed(path, vehicle, evaluator)
    d = diagnose(path, vehicle, evaluator)
    for name, spans in streamed.intervals.items():
        if spans != d.intervals[name]:
            raise StreamedDiffersError(f"the streamed {name} intervals differ from diagnose's")
    if streamed.verdicts != d.verdicts:
        raise StreamedDiffersError("the streamed verdicts differ from diagnose's")


def _alarm(signum: int, frame: object) -> None:
    raise WatchdogError


def run_one(
    seed: Seed, data: bytes, folder: Path, run: Callable[[Path], None], limit_s: float | None = 10.0
) -> tuple[str, float, str]:
    """(outcome, seconds, detail) of one input under a ``limit_s`` watchdog (none with
    None: the tests assert no wall-clock limit, the benchmark does)."""
    path = _write(seed, data, folder)
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, limit_s or 0)
    start = time.perf_counter()
    try:
        run(path)
        outcome, detail = "ok", ""
    except WatchdogError:
        outcome, detail = "hang", ""
    except SuspscanError as err:
        outcome, detail = "error", str(err)
    except Exception as err:  # noqa: BLE001 - what the fuzzer looks for
        outcome, detail = "internal", f"{type(err).__name__}: {err}\n{traceback.format_exc(limit=-4)}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    return outcome, time.perf_counter() - start, detail


def campaign(
    fmt: str,
    start: int,
    count: int,
    limit_s: float | None = 10.0,
    prepare: Callable[[Seed, Path], Seed] | None = None,
    name: str | None = None,
    run: Callable[[Path, object, object, object], None] = analyse,
) -> dict:
    """Run inputs ``start .. start + count - 1`` of one format; the tally and the failures.
    ``prepare`` rewrites the format's seed first (given a scratch folder), ``name``
    labels the result (by default ``fmt``) and ``run`` analyses an input (by default
    :func:`analyse`)."""
    from suspscan.config.vehicle import load_vehicle
    from suspscan.diagnosis.evaluator import load_model
    from suspscan.model.check import check_vehicle

    vehicle, evaluator = load_vehicle("genesis_coupe"), load_model()
    check = check_vehicle(vehicle)
    with tempfile.TemporaryDirectory() as tmp:
        seed = make_seeds(Path(tmp) / "seeds")[fmt]
        if prepare is not None:
            seed = prepare(seed, Path(tmp) / "prepared")
        tally = {"ok": 0, "error": 0, "internal": 0, "hang": 0}
        failures, slowest = [], (0.0, -1)
        for k in range(start, start + count):
            outcome, seconds, detail = run_one(
                seed, mutate(seed, k), Path(tmp) / "input", lambda p: run(p, vehicle, evaluator, check), limit_s
            )
            tally[outcome] += 1
            slowest = max(slowest, (seconds, k))
            if outcome in ("internal", "hang"):
                failures.append({"input": k, "outcome": outcome, "detail": detail})
    return {"format": name or fmt, "inputs": count, **tally, "slowest_s": slowest[0], "slowest_input": slowest[1],
            "failures": failures}  # fmt: skip
