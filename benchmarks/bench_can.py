"""One hour of BLF, ASC and candump read and decoded: suspscan's numpy readers against python-can.

    python benchmarks/bench_can.py [--seconds 3600] [--rate 1000] [--repeats 3] [--workdir DIR] [--reuse]
                                   [--containers blf asc candump]

The log is ``bench_ingest.make_blf``'s (one 8-byte SUSP_ACCEL frame per sample on CAN1,
written by ``canlog.write`` through python-can's BLFWriter: 3.6 M frames for one hour at
1 kHz). Timed, in this process, interleaved ``--repeats`` times so that a busy machine
slows all of them alike:

* ``python_can_iterate_s``: ``for msg in can.BLFReader(path)``, no work per frame (the reference);
* ``read_s``: ``canlog.scan`` (the numpy reader, the frames of SUSP_ACCEL kept);
* ``decode_s``: ``canlog.decode_signals`` of the two accelerations;
* ``inflate_s``: zlib alone over the file's containers, the floor of any reader.

Once: ``canlog.scan_python_can``, the frame-by-frame scan the numpy reader replaces, and a
check that both give the same frames and counts. Each figure is written absolute and as a
ratio to python-can's iteration in the same round, to ``benchmarks/results/can.json``.

ASC and candump (``--containers``): the same drive written by ``canlog.write`` through
python-can's ASCWriter and CanutilsLogWriter, timed alike (``can.ASCReader`` and
``can.CanutilsLogReader`` iterated, ``canlog.scan`` with :mod:`suspscan.formats.cantext`,
the decoding), in wall-clock and (read and iteration) CPU seconds; no inflate floor, the
text is the floor. Their results go under
``text_logs`` in the same file; a run of some containers keeps the others' results.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import struct
import subprocess
import sys
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_ingest import make_blf  # noqa: E402

NAMES = ["SUSP_ACCEL.BodyAccelZ", "SUSP_ACCEL.WheelAccelZ"]


def inflate(path: Path) -> float:
    """Seconds to inflate every container of a BLF file, nothing else."""
    raw = path.read_bytes()
    start, at = time.perf_counter(), struct.unpack_from("<L", raw, 4)[0]
    while at + 16 <= len(raw):
        size = struct.unpack_from("<L", raw, at + 8)[0]
        zlib.decompressobj().decompress(raw[at + 32 : at + size])
        at += size + size % 4
    return time.perf_counter() - start


def one_round(path: Path) -> dict[str, float]:
    import can

    from suspscan.formats import canframes, canlog

    signals = canframes.dbc_signals(canframes.load_dbcs([canlog.DEFAULT_DBC]))
    start = time.perf_counter()
    for _ in can.BLFReader(str(path)):
        pass
    iterate_s = time.perf_counter() - start
    start = time.perf_counter()
    found = canlog.scan(path, "blf", canlog.wanted_ids(signals, NAMES))
    read_s = time.perf_counter() - start
    start = time.perf_counter()
    canlog.decode_signals(path, found.frames, found.counts, signals, NAMES)
    decode_s = time.perf_counter() - start
    return {"python_can_iterate_s": iterate_s, "read_s": read_s, "decode_s": decode_s, "inflate_s": inflate(path)}


def same_as_python_can(path: Path, container: str = "blf") -> tuple[bool, float, int]:
    """Whether the numpy scan of a log equals python-can's frame-by-frame one; that one's
    seconds; frames."""
    from suspscan.formats import canframes, canlog

    wanted = canlog.wanted_ids(canframes.dbc_signals(canframes.load_dbcs([canlog.DEFAULT_DBC])), NAMES)
    ours = canlog.scan(path, container, wanted)
    start = time.perf_counter()
    theirs = canlog.scan_python_can(path, container, wanted)
    seconds = time.perf_counter() - start
    same = all(
        np.array_equal(getattr(ours.frames, f), getattr(theirs.frames, f))
        for f in ("t_ns", "can_id", "extended", "bus", "length", "data")
    ) and (ours.counts, ours.errors, ours.remote, ours.frames.buses) == (
        theirs.counts,
        theirs.errors,
        theirs.remote,
        theirs.frames.buses,
    )
    return same, seconds, len(theirs.frames.t_ns)


READERS = {"asc": "ASCReader", "candump": "CanutilsLogReader"}
SUFFIX = {"asc": ".asc", "candump": ".log"}


def make_text(workdir: Path, container: str, seconds: float, rate: float) -> Path:
    """The benchmark drive as an ASC or candump file, as ``suspscan simulate`` writes one."""
    from suspscan.datatypes import SensorLog
    from suspscan.formats import canlog

    n = int(seconds * rate)
    t = np.arange(n) / rate
    values = np.column_stack([np.sin(2 * np.pi * 1.3 * t), 3 * np.sin(2 * np.pi * 11 * t)])
    path = workdir / f"drive{SUFFIX[container]}"
    signals = {"sprung": NAMES[0], "unsprung": NAMES[1]}
    canlog.write(path, SensorLog(t, values), signals, [], container=container)
    return path


def text_round(path: Path, container: str) -> dict[str, float]:
    import can

    from suspscan.formats import canframes, canlog

    signals = canframes.dbc_signals(canframes.load_dbcs([canlog.DEFAULT_DBC]))
    start, cpu = time.perf_counter(), time.process_time()
    reader = getattr(can, READERS[container])(str(path))
    for _ in reader:
        pass
    iterate_s, iterate_cpu_s = time.perf_counter() - start, time.process_time() - cpu
    start, cpu = time.perf_counter(), time.process_time()
    found = canlog.scan(path, container, canlog.wanted_ids(signals, NAMES))
    read_s, read_cpu_s = time.perf_counter() - start, time.process_time() - cpu
    start = time.perf_counter()
    canlog.decode_signals(path, found.frames, found.counts, signals, NAMES)
    decode_s = time.perf_counter() - start
    assert not found.warnings, found.warnings  # read by numpy, not handed to python-can
    row = {"python_can_iterate_s": iterate_s, "read_s": read_s, "decode_s": decode_s}
    row["read_decode_s"] = read_s + decode_s
    for key in ("read_s", "decode_s", "read_decode_s"):
        row[key.removesuffix("_s") + "_per_python_can_iterate"] = row[key] / iterate_s
    # CPU seconds of this process: what a busy machine's other jobs change least.
    row |= {"python_can_iterate_cpu_s": iterate_cpu_s, "read_cpu_s": read_cpu_s}
    row["read_cpu_per_python_can_iterate_cpu"] = read_cpu_s / iterate_cpu_s
    return row


def bench_text(args: argparse.Namespace, workdir: Path, container: str) -> dict:
    path = workdir / f"drive{SUFFIX[container]}"
    if not (args.reuse and path.exists()):
        started = time.perf_counter()
        make_text(workdir, container, args.seconds, args.rate)
        print(f"wrote {path} in {time.perf_counter() - started:.0f} s", flush=True)
    rounds = []
    for k in range(args.repeats):
        rounds.append(text_round(path, container))
        print(
            f"{container} round {k + 1}: " + json.dumps({key: round(v, 3) for key, v in rounds[-1].items()}), flush=True
        )
    same, old_s, frames = same_as_python_can(path, container)
    best = min(rounds, key=lambda r: r["read_decode_s"])
    return {
        "file_mb": path.stat().st_size / 1e6,
        "frames": frames,
        "rounds": rounds,
        "best_round": best,
        "frame_by_frame_scan_s": old_s,
        "frame_by_frame_scan_per_python_can_iterate": old_s / best["python_can_iterate_s"],
        "identical_frames_to_frame_by_frame_scan": same,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3600.0)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workdir", type=Path, default=None)
    parser.add_argument("--reuse", action="store_true", help="reuse the drive.blf already in --workdir")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "can.json")
    parser.add_argument("--containers", nargs="*", choices=["blf", *READERS], default=["blf", *READERS])
    parser.add_argument("--note", default=None, help="replaces the note on the machine's load")
    args = parser.parse_args()
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="suspscan-bench-can-"))
    workdir.mkdir(parents=True, exist_ok=True)
    previous = json.loads(args.out.read_text()) if args.out.exists() else {}
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    command = "python benchmarks/bench_can.py " + " ".join(sys.argv[1:])
    text_logs = dict(previous.get("text_logs", {}))
    for container in (c for c in args.containers if c in READERS):
        text_logs[container] = {
            "command": command,
            "commit": commit.stdout.strip() or "unknown",
            "note": args.note or "timed on a shared 2-core machine with other jobs running: compare the ratios",
            "duration_s": args.seconds,
            "rate_hz": args.rate,
            **bench_text(args, workdir, container),
        }
    if "blf" not in args.containers:
        doc = {**previous, "text_logs": text_logs}
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(doc, indent=2) + "\n")
        print(json.dumps({c: {k: v for k, v in r.items() if k != "rounds"} for c, r in text_logs.items()}, indent=2))
        if args.workdir is None:
            shutil.rmtree(workdir, ignore_errors=True)
        return
    path = workdir / "drive.blf"
    if not (args.reuse and path.exists()):
        started = time.perf_counter()
        make_blf(workdir, args.seconds, args.rate)
        print(f"wrote {path} in {time.perf_counter() - started:.0f} s", flush=True)
    rounds = []
    for k in range(args.repeats):
        row = one_round(path)
        row["read_decode_s"] = row["read_s"] + row["decode_s"]
        for key in ("read_s", "decode_s", "read_decode_s", "inflate_s"):
            row[key.removesuffix("_s") + "_per_python_can_iterate"] = row[key] / row["python_can_iterate_s"]
        rounds.append(row)
        print(f"round {k + 1}: " + json.dumps({key: round(v, 3) for key, v in row.items()}), flush=True)
    same, old_s, frames = same_as_python_can(path)
    best = min(rounds, key=lambda r: r["read_decode_s"])
    doc = {
        "schema": "suspscan.bench.can/1",
        "benchmark": "one hour of BLF: canlog.scan (numpy BLF reader) + decode_signals vs python-can's iteration",
        "command": command,
        "commit": commit.stdout.strip() or "unknown",
        "note": args.note
        or "timed on a shared 2-core machine with other jobs running: compare the ratios, not the seconds",
        "duration_s": args.seconds,
        "rate_hz": args.rate,
        "file_mb": path.stat().st_size / 1e6,
        "frames": frames,
        "rounds": rounds,
        "best_round": best,
        "frame_by_frame_scan_s": old_s,
        "frame_by_frame_scan_per_python_can_iterate": old_s / best["python_can_iterate_s"],
        "identical_frames_to_frame_by_frame_scan": same,
        "target_read_decode_s": 1.5,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "text_logs": text_logs,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps({k: v for k, v in doc.items() if k != "rounds"}, indent=2))
    if args.workdir is None:
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
