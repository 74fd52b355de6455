"""The streamed stages against the whole-log ones: peak resident memory and time of
the read, the conditioning, the residuals and the judge stage (the FIO, the windows,
the SVM and the level test, with the latch's passes) of one long MCAP file, streamed
(``open_chunks`` -> ``StreamedConditioning`` -> ``judge_streamed``) and whole
(``read_log`` -> ``condition`` -> ``_residuals`` -> ``_judge_residuals``), and whether
they give the same windows, decisions, indicators and level intervals (issue 29).

What is not streamed yet (the verdict's other detectors, the verdict, the reports) is
not run on either side; see ``docs/site/streaming.md``.

The file is :mod:`bench_chunks`'s (``--mcap PATH``, or one written into ``--workdir``
of ``--seconds``, two Imu topics at 1 kHz). Each run is a fresh process; the two take
turns ``--repeats`` times; each records the 1-minute load average (the machine is
shared: times are noisy, memory is not).

    python benchmarks/bench_streaming.py --mcap PATH [--repeats 2] [--label 8h] [--only streamed]

Results: ``benchmarks/results/streaming.json`` under ``--label``.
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


def _digest(features, decisions, indicators, level_intervals, warmups) -> str:
    h = hashlib.sha256()
    for a in (features.time_s, features.mean, features.std, features.valid, decisions, indicators):
        h.update(a.tobytes())
    h.update(json.dumps([level_intervals, warmups]).encode())
    return h.hexdigest()


def _child(kind: str, path: str) -> None:
    import numpy as np

    from suspscan.api import corner_vehicle
    from suspscan.diagnosis.corner import (
        DEFAULT_RULE,
        _condition,
        _judge_residuals,
        _residuals,
        bridge_s,
        residual_thresholds,
    )
    from suspscan.diagnosis.evaluator import intervals_from_indicator, intervals_from_runs, load_model
    from suspscan.diagnosis.streaming import StreamedConditioning, judge_streamed
    from suspscan.formats.chunks import open_chunks
    from suspscan.formats.ingest import read_log
    from suspscan.model.observer import design_for_vehicle

    vehicle = corner_vehicle(VEHICLE)
    evaluator = load_model()
    thresholds = residual_thresholds(True)
    chosen = {"sprung": SELECTORS[0], "unsprung": SELECTORS[1]}
    baseline, load = _status_mb("VmRSS"), _load()
    start, cpu = time.perf_counter(), time.process_time()
    if kind == "streamed":
        fio, _, _ = design_for_vehicle(vehicle)
        dc = np.diag(fio.sensor_bias_dc_gain())
        pipeline = evaluator.pipeline.for_design((dc[0], dc[1]), fio.eigenvalues)
        chunks = open_chunks(path, SELECTORS)
        stream = StreamedConditioning(
            chunks, *SELECTORS, chunks.first_ns, gravity=(vehicle.sprung_gravity, vehicle.unsprung_gravity),
            ranges=(vehicle.sprung_range, vehicle.unsprung_range), bridge_s=bridge_s(vehicle),
        )  # fmt: skip
        passes: list[int] = []

        class Count:
            def __init__(self, number: int) -> None:
                passes.append(number)

            def signals(self, piece: object) -> None: ...

            def residuals(self, pieces: object) -> None: ...

            def judged(self, blocks: object) -> None: ...

        r = judge_streamed(stream, fio, pipeline, evaluator, DEFAULT_RULE, thresholds.svm, thresholds.level, Count)
        levels = [intervals_from_runs(r.level_runs[k], DEFAULT_RULE) for k in (0, 1)]
        digest = _digest(r.features, r.decisions, r.indicators, levels, r.warmups)
        extra = {"latch_passes": max(passes) + 1, "streamed_read": chunks.streamed}
    else:
        rec = read_log(path, SELECTORS)
        signals = _condition(rec, chosen, vehicle, "auto", "auto", ("auto", "auto"))
        del rec
        res = _residuals(signals, vehicle, evaluator)
        features, decisions, indicators, _, flags = _judge_residuals(
            evaluator, res.feature_pipeline, res.residuals, signals, res.warmups, DEFAULT_RULE, res.lowpassed,
            thresholds,
        )  # fmt: skip
        levels = [intervals_from_indicator(signals.time_s, flags[:, k], DEFAULT_RULE) for k in (0, 1)]
        digest = _digest(features, decisions, indicators, levels, res.warmups)
        extra = {}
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
    parser.add_argument("--out", type=Path, default=HERE / "results" / "streaming.json")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(*args.child)
        return
    path = the_file(args.mcap, args.workdir, args.seconds)
    kinds = [args.only] if args.only else ["streamed", "whole"]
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
    doc = json.loads(args.out.read_text()) if args.out.exists() else {}
    doc["benchmark"] = (
        "read, condition, residuals and judge stage (FIO, windows, SVM, level test, latch) of one MCAP file of two "
        "Imu topics at 1 kHz: streamed against whole-log, each a fresh process"
    )
    doc.setdefault("results", {})[label] = result
    args.out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps({label: {k: result[k] for k in ("same_results", "best")}}, indent=2))


if __name__ == "__main__":
    main()
