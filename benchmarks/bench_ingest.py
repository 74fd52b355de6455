"""Ingest speed and memory: suspscan's readers against rosbags' AnyReader.

Writes one log of two ``sensor_msgs/msg/Imu`` topics (default one hour at 1 kHz each,
7.2 million messages) in three containers: a ROS 2 bag with MCAP storage and zstd
chunks, a ROS 1 bag, and a ROS 2 bag with sqlite3 storage. Then, per file, in a fresh
process each:

- ``anyreader``: rosbags' AnyReader with full ``deserialize`` of every message,
  appending ``header.stamp`` and ``linear_acceleration.z`` to lists;
- ``suspscan``: :func:`suspscan.formats.ingest.read_log` with the two selectors.

The same drive as a CSV file (one row per sample) is read by ``read_log`` and by
``numpy.loadtxt``, the target being within 2x of the latter. As an ASAM MDF 4 file
(``mdf4``: the two accelerations as float32 in one channel group, beside 50 other channels
at 100 Hz in five more groups, as a measurement tool logs them) it is read by
``read_log`` and by asammdf's own ``MDF.get`` of the two channels (issue 17's targets:
1.5 s, 1.2 times asammdf, and resident memory growing by at most twice the two arrays).

As a Vector BLF file (``blf``: one 8-byte frame per sample carrying both accelerations,
packed by suspscan's DBC, 3.6 million frames in an hour) python-can's reader reads the
container, and the time is split into that read and the decoding of the two signals
from the frames; the decoding is set against cantools' ``decode_message`` called per
frame on the same frames (issue 17's target: at most a fifth of its time).

It checks that both give identical values and stamps (the BLF decoding: values equal to
cantools' within 1e-9), and records wall time and peak resident memory (ru_maxrss) in
``benchmarks/results/ingest.json``.

    python benchmarks/bench_ingest.py [--seconds 3600] [--rate 1000] [--workdir DIR] [--only csv blf ...]

With ``--floor`` it measures instead, in turn in one run, the zstd decompression of every
chunk of one MCAP file on one and on two threads (the compressed bytes read beforehand)
against ``read_log`` of the file's two Imu topics, wall and CPU time, and their ratio
(issue 29's target: the ingest's wall time within twice the two-thread floor's);
``--mcap FILE`` takes an existing file, e.g. ``bench_stages``' hour, instead of writing
the drive:

    python benchmarks/bench_ingest.py --floor [--mcap hour.mcap] [--workdir DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TOPICS = ("/suspension/sprung_imu", "/suspension/unsprung_imu")
FIELD = "linear_acceleration.z"


def imu_block(ts, version: int, n: int, t0_ns: int, rate: float, values: np.ndarray) -> tuple[np.ndarray, int]:
    """n serialised Imu messages as an (n, L) byte array, patched from one template."""
    from suspscan.formats.decode import _probe, ros_codec
    from suspscan.formats.ros import imu_messages

    template = next(imu_messages(version, np.array([t0_ns]), np.array([0.0]), "z", "imu_link"))
    codec = ros_codec(ts, "sensor_msgs/msg/Imu", version)
    if version == 1:
        template.header.seq = 0
    raw = codec.encode(template)

    block = np.tile(np.frombuffer(raw, dtype=np.uint8), (n, 1))
    stamps = t0_ns + np.round(np.arange(n) * 1e9 / rate).astype(np.int64)
    for path, column in (
        (("header", "stamp", "sec"), (stamps // 1_000_000_000)),
        (("header", "stamp", "nanosec"), (stamps % 1_000_000_000)),
        (("linear_acceleration", "z"), values),
    ):
        at, dtype = _probe(raw, codec, path)
        width = np.dtype(dtype).itemsize
        block[:, at : at + width] = np.ascontiguousarray(column.astype(dtype)).view(np.uint8).reshape(n, width)
    return block, stamps


def drive_values(n: int, rate: float) -> list[np.ndarray]:
    """The two Imus' vertical accelerations of the benchmark drive, ``n`` samples at
    ``rate`` [Hz]: a 1.2 Hz body and an 11 Hz wheel motion with noise. [m/s^2]"""
    rng = np.random.default_rng(0)
    t = np.arange(n) / rate
    return [
        np.sin(2 * np.pi * 1.2 * t) + 0.05 * rng.normal(size=n),
        8 * np.sin(2 * np.pi * 11 * t) + rng.normal(size=n),
    ]


def make_logs(workdir: Path, seconds: float, rate: float) -> dict[str, Path]:
    """The three test logs; values are a 1.2 Hz sine plus noise, different per topic."""
    from mcap.writer import CompressionType
    from rosbags.rosbag1 import Writer as Bag1Writer
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Bag2Writer
    from rosbags.typesys import Stores, get_typestore

    from suspscan.formats.mcaplog import recompress

    n = int(seconds * rate)
    t0 = 1_700_000_000_000_000_000
    values = drive_values(n, rate)
    ts1, ts2 = get_typestore(Stores.ROS1_NOETIC), get_typestore(Stores.ROS2_HUMBLE)
    paths = {"ros2-mcap-zstd": workdir / "bag_mcap", "ros1": workdir / "drive.bag", "ros2-sqlite3": workdir / "bag_db3"}
    chunk = 200_000

    def blocks(ts, version):
        for start in range(0, n, chunk):
            stop = min(n, start + chunk)
            parts = [
                imu_block(ts, version, stop - start, t0 + round(start * 1e9 / rate), rate, v[start:stop])
                for v in values
            ]
            yield parts

    def fill(writer, ts, version):
        """Both Imu topics into an open rosbags writer, interleaved in time."""
        conns = [writer.add_connection(topic, "sensor_msgs/msg/Imu", typestore=ts) for topic in TOPICS]
        for parts in blocks(ts, version):
            for i in range(parts[0][0].shape[0]):
                for conn, (block, stamps) in zip(conns, parts, strict=True):
                    writer.write(conn, int(stamps[i]), block[i].tobytes())

    # ROS 2 bag, sqlite3 storage, through rosbags' own writer.
    with Bag2Writer(paths["ros2-sqlite3"], version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        fill(w, ts2, 2)
    # ROS 2 bag, MCAP storage: rosbags writes the folder and metadata; the storage file is
    # then rewritten with the mcap library in zstd chunks (rosbags writes it uncompressed).
    with Bag2Writer(paths["ros2-mcap-zstd"], version=9, storage_plugin=StoragePlugin.MCAP) as w:
        fill(w, ts2, 2)
    (storage,) = paths["ros2-mcap-zstd"].glob("*.mcap")
    recompress(storage, CompressionType.ZSTD)
    # ROS 1 bag.
    with Bag1Writer(paths["ros1"]) as w:
        fill(w, ts1, 1)
    return paths


def make_mcap(workdir: Path, seconds: float, rate: float) -> Path:
    """The ROS 2 drive of :func:`make_logs` as one plain MCAP file, written with the mcap
    library in 4 MB zstd chunks (as :func:`suspscan.formats.mcaplog.recompress` writes the
    bag's storage file), without the two other containers: for the decompression floor."""
    from mcap.writer import CompressionType, Writer
    from rosbags.typesys import Stores, get_typestore

    n = int(seconds * rate)
    t0 = 1_700_000_000_000_000_000
    values = drive_values(n, rate)
    ts = get_typestore(Stores.ROS2_HUMBLE)
    path = workdir / "drive.mcap"
    step = 200_000
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, chunk_size=4 * 1024 * 1024)
        w.start(profile="ros2", library="bench")
        text, _ = ts.generate_msgdef("sensor_msgs/msg/Imu", ros_version=2)
        sid = w.register_schema("sensor_msgs/msg/Imu", "ros2msg", text.encode())
        ids = [w.register_channel(topic, "cdr", sid) for topic in TOPICS]
        for start in range(0, n, step):
            stop = min(n, start + step)
            t_start = t0 + round(start * 1e9 / rate)
            parts = [imu_block(ts, 2, stop - start, t_start, rate, v[start:stop]) for v in values]
            stamps = parts[0][1].tolist()
            for i, ns in enumerate(stamps):
                for cid, (block, _) in zip(ids, parts, strict=True):
                    w.add_message(cid, ns, block[i].tobytes(), ns)
        w.finish()
    return path


def run_anyreader(path: str, out: str) -> None:
    from rosbags.highlevel import AnyReader

    stamps: dict[str, list[int]] = {t: [] for t in TOPICS}
    values: dict[str, list[float]] = {t: [] for t in TOPICS}
    with AnyReader([Path(path)]) as reader:
        conns = [c for c in reader.connections if c.topic in TOPICS]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamps[conn.topic].append(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
            values[conn.topic].append(msg.linear_acceleration.z)
    np.savez(
        out,
        **{f"{t}|stamp": np.array(stamps[t]) for t in TOPICS},
        **{f"{t}|value": np.array(values[t]) for t in TOPICS},
    )


CSV_COLUMNS = ("sprung_accel", "unsprung_accel")


def make_csv(workdir: Path, seconds: float, rate: float) -> Path:
    """The same drive as a CSV file, as suspscan's writer writes it."""
    from suspscan.datatypes import SensorLog
    from suspscan.formats import csvlog

    n = int(seconds * rate)
    t = np.arange(n) / rate
    values = np.column_stack([np.sin(2 * np.pi * 1.3 * t), 3 * np.sin(2 * np.pi * 11 * t)])
    path = workdir / "drive.csv"
    csvlog.write(path, SensorLog(t, values), dict(zip(("sprung", "unsprung"), CSV_COLUMNS, strict=True)), [])
    return path


MDF_OTHER_GROUPS, MDF_OTHER_PER_GROUP, MDF_OTHER_RATE = 5, 10, 100.0


def make_mdf(workdir: Path, seconds: float, rate: float) -> Path:
    """The same drive as an MDF 4 file with 50 other channels in five more groups."""
    from asammdf import MDF, Signal

    n = int(seconds * rate)
    t = np.arange(n) / rate
    values = np.column_stack([np.sin(2 * np.pi * 1.3 * t), 3 * np.sin(2 * np.pi * 11 * t)]).astype(np.float32)
    mdf = MDF(version="4.10")
    mdf.append([Signal(values[:, k], t, name=c, unit="m/s^2") for k, c in enumerate(CSV_COLUMNS)])
    t_other = np.arange(int(seconds * MDF_OTHER_RATE)) / MDF_OTHER_RATE
    for g in range(MDF_OTHER_GROUPS):
        mdf.append(
            [
                Signal(np.sin(t_other * (g + 1) + c).astype(np.float32), t_other, name=f"ECU{g}_signal{c}", unit="-")
                for c in range(MDF_OTHER_PER_GROUP)
            ]
        )
    path = workdir / "drive.mf4"
    mdf.save(path, overwrite=True)
    return path


def make_blf(workdir: Path, seconds: float, rate: float) -> Path:
    """The same drive as a BLF file, as ``suspscan simulate`` writes one."""
    from suspscan.datatypes import SensorLog
    from suspscan.formats import canlog

    n = int(seconds * rate)
    t = np.arange(n) / rate
    values = np.column_stack([np.sin(2 * np.pi * 1.3 * t), 3 * np.sin(2 * np.pi * 11 * t)])
    path = workdir / "drive.blf"
    signals = {"sprung": "SUSP_ACCEL.BodyAccelZ", "unsprung": "SUSP_ACCEL.WheelAccelZ"}
    canlog.write(path, SensorLog(t, values), signals, [])
    return path


def run_can(path: str, out: str) -> dict[str, float]:
    """python-can's read, suspscan's decoding, and cantools' per-frame decoding, timed apart."""
    import can
    import cantools

    from suspscan.formats import canframes, canlog

    signals = canframes.dbc_signals(canframes.load_dbcs([canlog.DEFAULT_DBC]))
    names = ["SUSP_ACCEL.BodyAccelZ", "SUSP_ACCEL.WheelAccelZ"]
    start = time.perf_counter()
    for _ in can.BLFReader(path):  # the container's floor: python-can's iteration alone
        pass
    iterate_s = time.perf_counter() - start
    start = time.perf_counter()
    found = canlog.scan(Path(path), "blf", canlog.wanted_ids(signals, names))
    read_s = time.perf_counter() - start
    start = time.perf_counter()
    _, channels, _ = canlog.decode_signals(Path(path), found.frames, found.counts, signals, names)
    decode_s = time.perf_counter() - start
    db = cantools.database.load_file(canlog.DEFAULT_DBC)
    frames = found.frames
    payloads = [row.tobytes() for row in frames.data]
    ids = frames.can_id.tolist()
    start = time.perf_counter()
    decoded = [db.decode_message(i, p) for i, p in zip(ids, payloads, strict=True)]
    cantools_s = time.perf_counter() - start
    for name in names:
        reference = np.array([d[name.split(".")[1]] for d in decoded], dtype=float)
        if not np.allclose(channels[name].values, reference, rtol=0, atol=1e-9):
            raise SystemExit(f"{name}: suspscan's decoding differs from cantools'")
    np.savez(out, **{f"{n}|value": channels[n].values for n in names})
    return {
        "python_can_iterate_s": iterate_s,
        "read_s": read_s,
        "decode_s": decode_s,
        "cantools_decode_message_s": cantools_s,
        "frames": len(ids),
    }


def run_asammdf(path: str, out: str) -> None:
    from asammdf import MDF

    mdf = MDF(path)
    np.savez(out, **{f"{c}|value": mdf.get(c).samples for c in CSV_COLUMNS})


def run_loadtxt(path: str, out: str) -> None:
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    np.savez(out, **{f"{c}|value": data[:, k + 1] for k, c in enumerate(CSV_COLUMNS)})


def run_suspscan(path: str, out: str) -> dict[str, float] | None:
    from suspscan.formats.ingest import read_log

    if path.endswith(".blf"):
        names = ["SUSP_ACCEL.BodyAccelZ", "SUSP_ACCEL.WheelAccelZ"]
        from suspscan.formats.canlog import DEFAULT_DBC

        rec = read_log(path, names, dbc=[DEFAULT_DBC])
        np.savez(out, **{f"{n}|value": rec.channels[n].values for n in names})
        return
    if path.endswith((".csv", ".mf4")):
        rec = read_log(path, list(CSV_COLUMNS))
        # With the arrays alive: the anonymous memory and the pages of mapped files
        # (asammdf maps the MDF file; the pages it reads count in the RSS too).
        held = {"rss_anon_mb": _rss_mb("RssAnon"), "rss_file_mb": _rss_mb("RssFile")}
        np.savez(out, **{f"{c}|value": rec.channels[c].values for c in CSV_COLUMNS})
        return held
    selectors = [f"{t}.{FIELD}" for t in TOPICS]
    start, cpu = time.perf_counter(), _cpu_s()
    rec = read_log(path, selectors)
    read_s = time.perf_counter() - start  # without the writing of the arrays below
    read_cpu_s = _cpu_s() - cpu
    arrays = {}
    for t, sel in zip(TOPICS, selectors, strict=True):
        arrays[f"{t}|stamp"] = rec.channels[sel].header_ns
        arrays[f"{t}|value"] = rec.channels[sel].values
    np.savez(out, **arrays)
    return {"read_s": read_s, "read_cpu_s": read_cpu_s}


def _cpu_s() -> float:
    """This process's CPU time so far, user and system, all threads. [s]"""
    return time.process_time()


def zstd_floor(path: str, workers: int) -> tuple[float, float]:
    """Wall and CPU time (user + system) to decompress every chunk of an MCAP file on
    ``workers`` threads, the compressed bytes read beforehand (the floor an ingest cannot
    beat). [s]"""
    import zstandard
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        blobs = []
        for index in sorted(summary.chunk_indexes, key=lambda i: i.chunk_start_offset):
            f.seek(index.chunk_start_offset + 1 + 8 + 8 + 8 + 8 + 4)
            name = f.read(int.from_bytes(f.read(4), "little"))
            assert name == b"zstd"
            blobs.append((f.read(int.from_bytes(f.read(8), "little")), index.uncompressed_size))

    def inflate(blob: tuple[bytes, int]) -> int:
        return len(zstandard.ZstdDecompressor().decompress(blob[0], max_output_size=blob[1]))

    start, cpu = time.perf_counter(), _cpu_s()
    if workers == 1:
        total = sum(map(inflate, blobs))
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(workers) as pool:
            total = sum(pool.map(inflate, blobs))
    wall, cpu = time.perf_counter() - start, _cpu_s() - cpu
    assert total == sum(n for _, n in blobs)
    return wall, cpu


def _message_count(path: Path) -> int:
    """The messages an MCAP file's statistics count."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return int(make_reader(f).get_summary().statistics.message_count)


def run_floor(path: str, workdir: Path, repeats: int = 3) -> dict:
    """The 1- and 2-thread zstd floors and suspscan's ingest of one MCAP file, taken in
    turn ``repeats`` times in this run (the best of each kept: the machine may be busy),
    wall and CPU time (user + system, all threads: less sensitive to the load), with the
    ingest's peak resident memory (the least of the runs)."""
    names = ("zstd_1_thread", "zstd_2_threads", "suspscan_read_log")
    floors: dict[str, list[float]] = {f"{n}{unit}": [] for n in names for unit in ("_s", "_cpu_s")}
    peaks = []
    for _ in range(repeats):
        for name, workers in (("zstd_1_thread", 1), ("zstd_2_threads", 2)):
            wall, cpu = zstd_floor(path, workers)
            floors[f"{name}_s"].append(wall)
            floors[f"{name}_cpu_s"].append(cpu)
        ours = measure("suspscan", Path(path), workdir / "floor_ours.npz")
        floors["suspscan_read_log_s"].append(ours["read_s"])  # the read alone, not the saving of its arrays
        floors["suspscan_read_log_cpu_s"].append(ours["read_cpu_s"])
        peaks.append(ours["peak_rss_mb"])
    best = {k: min(v) for k, v in floors.items()}
    return {
        "file_mb": Path(path).stat().st_size / 1e6,
        **best,
        "suspscan_peak_rss_mb": min(peaks),
        "runs": floors,
        "ingest_over_2_thread_floor": best["suspscan_read_log_s"] / best["zstd_2_threads_s"],
        "ingest_over_1_thread_floor": best["suspscan_read_log_s"] / best["zstd_1_thread_s"],
        "ingest_cpu_over_2_thread_floor_cpu": best["suspscan_read_log_cpu_s"] / best["zstd_2_threads_cpu_s"],
        "target_ratio": 2.0,
    }


def _peak_rss_mb() -> float:
    """This process's resident-set high-water mark (VmHWM, reset at exec). [MB]"""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _child(kind: str, path: str, out: str) -> None:
    # Import first, so that the time is the reading alone for both readers.
    import rosbags.highlevel  # noqa: F401

    import suspscan.formats.ingest  # noqa: F401

    if path.endswith(".mf4"):
        import asammdf  # noqa: F401
    if path.endswith(".blf"):
        import can  # noqa: F401
        import cantools  # noqa: F401
    baseline, anon = _rss_mb(), _rss_mb("RssAnon")  # RSS = anonymous + file pages
    start = time.perf_counter()
    runs = {"anyreader": run_anyreader, "loadtxt": run_loadtxt, "suspscan": run_suspscan, "asammdf": run_asammdf}
    laps = (runs | {"can": run_can})[kind](path, out) or {}
    wall = time.perf_counter() - start
    peak = _peak_rss_mb()
    if "rss_anon_mb" in laps:
        laps["anon_growth_mb"] = laps.pop("rss_anon_mb") - anon
        laps["file_pages_growth_mb"] = laps.pop("rss_file_mb") - (baseline - anon)
    print(json.dumps({"wall_s": wall, "peak_rss_mb": peak, "rss_growth_mb": peak - baseline, **laps}))


def _rss_mb(field: str = "VmRSS") -> float:
    """This process's resident set now (``RssAnon``: its anonymous part, without the
    pages of mapped files). [MB]"""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1]) / 1024
    return 0.0


def measure(kind: str, path: Path, out: Path) -> dict[str, float]:
    result = subprocess.run(
        [sys.executable, __file__, "--child", kind, str(path), str(out)], check=True, capture_output=True, text=True
    )
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3600.0)
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--workdir", type=Path, default=None)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "ingest.json")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    parser.add_argument("--reuse", action="store_true", help="reuse the logs already in --workdir")
    parser.add_argument("--only", nargs="*", default=None, help="measure only these containers")
    parser.add_argument(
        "--floor",
        action="store_true",
        help="only the zstd decompression floor against suspscan's ingest of one plain MCAP file (key mcap-floor)",
    )
    parser.add_argument(
        "--mcap",
        type=Path,
        default=None,
        help="with --floor: this MCAP file of the two Imu topics (e.g. an analyze benchmark's hour) instead of"
        " the written drive; its result is kept under mcap-floor:NAME",
    )

    args = parser.parse_args()
    if args.child:
        _child(*args.child)
        return
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="suspscan-bench-"))
    workdir.mkdir(parents=True, exist_ok=True)
    if args.floor:
        key = "mcap-floor"
        if args.mcap is not None:
            mcap_path, key = args.mcap, f"mcap-floor:{args.mcap.name}"
            messages = _message_count(mcap_path)
        else:
            mcap_path = workdir / "drive.mcap"
            if not (args.reuse and mcap_path.exists()):
                make_mcap(workdir, args.seconds, args.rate)
            messages = int(2 * args.seconds * args.rate)
        doc = json.loads(args.out.read_text()) if args.out.exists() else {"results": {}}
        load = os.getloadavg()[0]
        doc["results"][key] = {"messages": messages, **run_floor(str(mcap_path), workdir)}
        doc["results"][key]["machine_note"] = (
            f"2-core machine, 1-min load average {load:.2f} at the start, {os.getloadavg()[0]:.2f} at the end;"
            " best of 3 in turn"
        )
        print(json.dumps(doc["results"][key], indent=2))
        args.out.write_text(json.dumps(doc, indent=2) + "\n")
        return
    start = time.perf_counter()
    if args.reuse:
        paths = {
            "ros2-mcap-zstd": workdir / "bag_mcap",
            "ros1": workdir / "drive.bag",
            "ros2-sqlite3": workdir / "bag_db3",
        }
        paths["csv"] = workdir / "drive.csv"
        paths["mdf4"] = workdir / "drive.mf4"
        paths["blf"] = workdir / "drive.blf"
    else:
        wanted = set(args.only or ("ros2-mcap-zstd", "ros1", "ros2-sqlite3", "csv", "mdf4", "blf"))
        paths = make_logs(workdir, args.seconds, args.rate) if wanted - {"csv", "mdf4", "blf"} else {}
        if "csv" in wanted:
            paths["csv"] = make_csv(workdir, args.seconds, args.rate)
        if "mdf4" in wanted:
            paths["mdf4"] = make_mdf(workdir, args.seconds, args.rate)
        if "blf" in wanted:
            paths["blf"] = make_blf(workdir, args.seconds, args.rate)
        print(f"wrote the logs in {time.perf_counter() - start:.0f} s", flush=True)
    previous = json.loads(args.out.read_text())["results"] if args.only and args.out.exists() else {}
    # With --only, the other containers keep their earlier results.
    results = {name: r for name, r in previous.items() if name not in (args.only or ())}
    for name, path in paths.items():
        if args.only is not None and name not in args.only:
            continue

        size = path.stat().st_size if path.is_file() else sum(p.stat().st_size for p in path.rglob("*"))
        other = {"csv": "loadtxt", "mdf4": "asammdf", "blf": "can"}.get(name, "anyreader")
        ours = measure("suspscan", path, workdir / "ours.npz")
        theirs = measure(other, path, workdir / "theirs.npz")
        a, b = np.load(workdir / "ours.npz"), np.load(workdir / "theirs.npz")
        identical = all(np.array_equal(a[k], b[k]) for k in b.files)
        results[name] = {
            "file_mb": size / 1e6,
            "messages": int(args.seconds * args.rate)
            if name in ("csv", "mdf4", "blf")
            else int(2 * args.seconds * args.rate),
            "suspscan": ours,
            {"csv": "numpy_loadtxt", "mdf4": "asammdf_get", "blf": "split"}.get(name, "anyreader_deserialize"): theirs,
            "speedup": theirs["wall_s"] / ours["wall_s"],
            "identical_values_and_stamps": identical,
        }
        if name == "blf":
            # The target: decoding at most a fifth of cantools' per-frame decode_message.
            results[name]["decode_share_of_cantools"] = theirs["decode_s"] / theirs["cantools_decode_message_s"]
        print(name, json.dumps(results[name]), flush=True)
    import mcap
    import rosbags

    doc = {
        "benchmark": "read two Imu topics into arrays: suspscan.formats.ingest.read_log vs rosbags AnyReader"
        " + deserialize",
        "duration_s": args.seconds,
        "rate_hz": args.rate,
        "results": results,
        "rosbags": rosbags.__version__ if hasattr(rosbags, "__version__") else "unknown",
        "mcap": getattr(mcap, "__version__", "unknown"),
        "numpy": np.__version__,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    if args.workdir is None:
        shutil.rmtree(workdir, ignore_errors=True)


if __name__ == "__main__":
    main()
