"""Streamed read against whole read: peak resident memory and time of iterating
``open_chunks(...).pieces()`` over a long MCAP file, against ``read_log`` of the same
file (issue 29).

The file is two ``sensor_msgs/msg/Imu`` topics at 1 kHz: ``--mcap PATH``, or, where
that is not given or does not exist, one written into ``--workdir`` (``--seconds``,
default 8 h) by :func:`bench_ingest.make_mcap`, the one-hour drive of
``bench_ingest.py --floor`` (Imu messages serialised by suspscan's template and patched
per sample, 4 MB zstd chunks through the mcap library): suspscan's own
``mcaplog.write`` serialises each message with rosbags, some 40 us a message (9.7 s for
two minutes of two Imus, on a loaded machine), about 40 minutes for 8 h.

Each run is a fresh process (``--child``), so that its peak RSS (VmHWM) is its own; the
two readers take turns, ``--repeats`` times each, and each run records the 1-minute load
average before and after (the machine is shared: the times are noisy, the memory is
not). The timed runs only count the samples; one more run of each hashes every array
(SHA-256 of each selector's log times, values and header stamps, joined), to check that
the pieces join into the whole read's arrays.

    python benchmarks/bench_chunks.py [--mcap PATH] [--workdir DIR] [--seconds 28800] [--repeats 3] [--label 8h]

The results go to ``benchmarks/results/chunks.json`` under ``--label`` (default: the
file's length in hours, e.g. ``8h``), other labels kept.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TOPICS = ("/suspension/sprung_imu", "/suspension/unsprung_imu")
SELECTORS = [f"{t}.linear_acceleration.z" for t in TOPICS]


def _status_mb(field: str) -> float:
    """A field of /proc/self/status (VmHWM: the peak resident set, VmRSS: now). [MB]"""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no {field} in /proc/self/status")


def _load() -> float:
    """The 1-minute load average. [-]"""
    return float(Path("/proc/loadavg").read_text().split()[0])


def _child(kind: str, path: str, digest: bool) -> None:
    """One run in this fresh process; prints its figures as one JSON line."""
    from suspscan.formats.chunks import open_chunks
    from suspscan.formats.ingest import read_log

    hashes = {sel: [hashlib.sha256() for _ in range(3)] for sel in SELECTORS}

    def take(channels: dict) -> int:
        for sel, h in hashes.items() if digest else ():
            c = channels[sel]
            for hh, a in zip(h, (c.log_ns, c.values, c.header_ns), strict=True):
                hh.update(a.tobytes())
        return sum(len(channels[sel].log_ns) for sel in SELECTORS)

    baseline = _status_mb("VmRSS")
    load = _load()
    start, cpu = time.perf_counter(), time.process_time()
    out: dict = {}
    if kind == "chunks":
        chunks = open_chunks(path, SELECTORS)
        out["streamed"] = chunks.streamed
        pieces = samples = biggest = 0
        for piece in chunks.pieces():
            pieces += 1
            samples += take(piece)
            biggest = max(biggest, *(len(piece[sel].log_ns) for sel in SELECTORS))
            del piece
        out |= {"pieces": pieces, "largest_piece_samples": biggest}
    else:
        rec = read_log(path, SELECTORS)
        samples = take(rec.channels)
        del rec
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    peak = _status_mb("VmHWM")
    out |= {
        "wall_s": wall,
        "cpu_s": cpu,
        "peak_rss_mb": peak,
        "rss_before_mb": baseline,
        "samples": samples,
        "load_1min_before": load,
        "load_1min_after": _load(),
    }
    if digest:
        out["sha256"] = {sel: [h.hexdigest() for h in hs] for sel, hs in hashes.items()}
    print(json.dumps(out))


def measure(kind: str, path: Path, digest: bool = False) -> dict:
    args = [sys.executable, __file__, "--child", kind, str(path)] + (["--digest"] if digest else [])
    result = subprocess.run(args, check=True, capture_output=True, text=True)
    return json.loads(result.stdout.strip().splitlines()[-1])


def the_file(mcap: Path | None, workdir: Path | None, seconds: float) -> Path:
    """The MCAP file to read: ``mcap`` where it exists, else one written into ``workdir``."""
    if mcap is not None and mcap.exists():
        return mcap
    if workdir is None:
        raise SystemExit("give --mcap PATH (an existing file) or --workdir DIR to write one into")
    sys.path.insert(0, str(HERE))
    from bench_ingest import make_mcap

    workdir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    path = make_mcap(workdir, seconds, 1000.0)
    print(f"wrote {path} ({seconds:.0f} s at 1 kHz) in {time.perf_counter() - start:.0f} s", file=sys.stderr)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mcap", type=Path, default=None)
    parser.add_argument("--workdir", type=Path, default=None)
    parser.add_argument("--seconds", type=float, default=8 * 3600.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--label", default=None)
    parser.add_argument("--out", type=Path, default=HERE / "results" / "chunks.json")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    parser.add_argument("--digest", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(*args.child, args.digest)
        return

    path = the_file(args.mcap, args.workdir, args.seconds)
    runs: dict[str, list[dict]] = {"chunks": [], "read_log": []}
    for _ in range(args.repeats):  # in turn, so that both see the same load
        runs["chunks"].append(measure("chunks", path))
        runs["read_log"].append(measure("read_log", path))
    digests = {kind: measure(kind, path, digest=True) for kind in runs}
    samples = {run["samples"] for kind in runs for run in runs[kind]}
    assert len(samples) == 1, samples
    (n,) = samples
    hours = n / len(SELECTORS) / 1000.0 / 3600.0
    best = {
        kind: {key: min(r[key] for r in rs) for key in ("wall_s", "cpu_s", "peak_rss_mb")} for kind, rs in runs.items()
    }
    result = {
        "file": str(path),
        "file_mb": path.stat().st_size / 1e6,
        "samples_per_selector": n // len(SELECTORS),
        "hours_at_1khz": hours,
        "streamed": runs["chunks"][0]["streamed"],
        "pieces": runs["chunks"][0]["pieces"],
        "largest_piece_samples": runs["chunks"][0]["largest_piece_samples"],
        "identical_arrays": digests["chunks"]["sha256"] == digests["read_log"]["sha256"],
        "best": best,
        "peak_rss_ratio_chunks_over_read_log": best["chunks"]["peak_rss_mb"] / best["read_log"]["peak_rss_mb"],
        "wall_ratio_chunks_over_read_log": [
            c["wall_s"] / w["wall_s"] for c, w in zip(runs["chunks"], runs["read_log"], strict=True)
        ],
        "runs": runs,
        "digest_runs": {kind: {k: v for k, v in d.items() if k != "sha256"} for kind, d in digests.items()},
        "machine": f"{platform.machine()}, {platform.python_version()}; shared 2-core machine, see load_1min_*",
    }
    label = args.label or f"{hours:g}h"
    doc = json.loads(args.out.read_text()) if args.out.exists() else {}
    doc["benchmark"] = "open_chunks(...).pieces() against read_log of one MCAP file of two Imu topics at 1 kHz"
    doc.setdefault("results", {})[label] = result
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps({label: {k: result[k] for k in ("identical_arrays", "best", "pieces")}}, indent=2))


if __name__ == "__main__":
    main()
