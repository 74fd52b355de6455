"""The streamed corner analysis against the whole-log one: peak resident memory and
time of ``diagnose_streamed`` (the log read in pieces by ``open_chunks``, conditioned by
``StreamedConditioning``, the latch's passes each reading it again; every verdict
detector's intervals, the baselines' and each sensor's verdict) and of
``corner.diagnose`` (the log read whole) on one long MCAP file, and whether they give
the same intervals and verdicts (issue 29).

Neither side writes reports. The digest leaves out a fault's kind, size and onset, which
the streamed verdict did not give before the capture pass (now it does, tested equal in
``tests/test_streamed_corner.py``), so that the digests of earlier runs compare. See
``docs/site/streaming.md``.

The file is :mod:`bench_chunks`'s (``--mcap PATH``, or one written into ``--workdir``
of ``--seconds``, two Imu topics at 1 kHz). Each run is a fresh process; the two take
turns ``--repeats`` times; each records the 1-minute load average (the machine is
shared: times are noisy, memory is not).

    python benchmarks/bench_streaming.py --mcap PATH [--repeats 2] [--label 8h] [--only streamed]

Results: ``benchmarks/results/streaming.json`` under ``--label``.

With ``--reports``, each side is ``suspscan analyze`` as the command line runs it
(``api.analyze_and_report``: HTML, PDF and JSON, ``--stream`` against ``--no-stream``),
and the digest is of its summary without ``generated_at`` and the methods compared
(which a streamed analysis does not run): ``benchmarks/results/streaming_analyze.json``.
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
sys.path.insert(0, str(HERE))
from bench_chunks import SELECTORS, _load, _status_mb, the_file  # noqa: E402

VEHICLE = "genesis_coupe"


def _digest(intervals: dict, verdicts: dict) -> str:
    """SHA-256 of every detector's intervals and each sensor's verdict (no kind, size or onset)."""
    fields = ("status", "decided", "decided_fraction", "detected_by", "first_detection_s", "undecided_reason")
    doc = {"intervals": {name: intervals[name] for name in sorted(intervals) if name != "damper_gain"},
           "verdicts": {s: [getattr(v, f) for f in fields] for s, v in sorted(verdicts.items())}}  # fmt: skip
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


def _summary_digest(s: dict) -> str:
    """SHA-256 of an analysis summary without its time of writing and methods compared."""
    s = {k: v for k, v in s.items() if k != "generated_at"}
    s["corners"] = {n: {k: v for k, v in c.items() if k != "methods_compared"} for n, c in s["corners"].items()}
    return hashlib.sha256(json.dumps(s, sort_keys=True).encode()).hexdigest()


def _child(kind: str, path: str) -> None:
    import tempfile

    from suspscan.api import analyze_and_report, corner_vehicle
    from suspscan.diagnosis.corner import diagnose
    from suspscan.diagnosis.streamed_corner import diagnose_streamed
    from suspscan.memory import keep_freed_memory

    vehicle = corner_vehicle(VEHICLE)
    baseline, load = _status_mb("VmRSS"), _load()
    start, cpu = time.perf_counter(), time.process_time()
    extra: dict = {}
    if kind.startswith("analyze-"):
        keep_freed_memory()  # as the command line
        with tempfile.TemporaryDirectory() as out:
            channels = {"sprung": SELECTORS[0], "unsprung": SELECTORS[1]}
            stream = "always" if kind == "analyze-streamed" else "never"
            report = analyze_and_report(path, VEHICLE, Path(out), channels=channels, stream=stream)
        digest = _summary_digest(report.summary)
    elif kind == "streamed":
        v = diagnose_streamed(path, vehicle, sprung=SELECTORS[0], unsprung=SELECTORS[1])
        digest = _digest(v.intervals, v.verdicts)
        extra["latch_passes"] = v.passes
    else:
        d = diagnose(path, vehicle, sprung=SELECTORS[0], unsprung=SELECTORS[1])
        digest = _digest(d.intervals, d.verdicts)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    print(json.dumps({"wall_s": wall, "cpu_s": cpu, "peak_rss_mb": _status_mb("VmHWM"), "rss_before_mb": baseline,
                      "load_1min_before": load, "load_1min_after": _load(), "digest": digest, **extra}))  # fmt: skip


def measure(kind: str, path: Path) -> dict:
    result = subprocess.run([sys.executable, __file__, "--child", kind, str(path)], check=True, capture_output=True,
                            text=True)  # fmt: skip
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mcap", type=Path, default=None)
    parser.add_argument("--workdir", type=Path, default=None)
    parser.add_argument("--seconds", type=float, default=3600.0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--label", default=None)
    parser.add_argument("--only", choices=("streamed", "whole"), default=None, help="run one side only")
    parser.add_argument("--reports", action="store_true", help="suspscan analyze with its three reports, each side")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(*args.child)
        return
    path = the_file(args.mcap, args.workdir, args.seconds)
    kinds = [args.only] if args.only else ["streamed", "whole"]
    if args.reports:
        kinds = [f"analyze-{kind}" for kind in kinds]
    out = args.out or HERE / "results" / ("streaming_analyze.json" if args.reports else "streaming.json")
    runs: dict[str, list[dict]] = {kind: [] for kind in kinds}
    for _ in range(args.repeats):  # in turn, so that both see the same load
        for kind in kinds:
            runs[kind].append(measure(kind, path))
    digests = {run["digest"] for rs in runs.values() for run in rs}
    best = {kind: {key: min(r[key] for r in rs) for key in ("wall_s", "cpu_s", "peak_rss_mb")}
            for kind, rs in runs.items()}  # fmt: skip
    result = {
        "file": str(path),
        "file_mb": path.stat().st_size / 1e6,
        "same_results": len(digests) == 1 if len(kinds) == 2 else None,
        "best": best,
        "runs": runs,
        "machine": f"{platform.machine()}, {platform.python_version()}; shared 2-core machine, see load_1min_*",
    }
    label = args.label or path.stem
    doc = json.loads(out.read_text()) if out.exists() else {}
    doc["benchmark"] = (
        "suspscan analyze with its HTML, PDF and JSON reports of one MCAP file of two Imu topics at 1 kHz, --stream "
        "against --no-stream, each a fresh process; the digest of the summary without generated_at and the methods "
        "compared"
        if args.reports
        else "a corner's verdict (every verdict detector's and baseline's intervals, each sensor's status) of one MCAP "
        "file of two Imu topics at 1 kHz: diagnose_streamed against diagnose, each a fresh process, no reports"
    )
    doc.setdefault("results", {})[label] = result
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps({label: {k: result[k] for k in ("same_results", "best")}}, indent=2))


if __name__ == "__main__":
    main()
