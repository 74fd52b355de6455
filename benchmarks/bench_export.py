"""``analyze --export`` at disk speed: the results MCAP of one hour at 1 kHz.

Simulates (or reuses, in ``--workdir``) the one-hour log of ``bench_analyze.py`` (genesis_coupe,
ISO 8608 class C at 60 km/h, 1 kHz, a +0.5 m/s^2 body bias from 1800 s; two Imu topics in a
zstd MCAP), diagnoses it once, then times only the export (``export_mcap``) ``--runs`` times,
with two references measured in the same run on the same machine:

- ``numpy.save`` of the arrays the export holds (grid times, the six residual columns,
  the window times, features, decided flags and indicators) to the same folder;
- one zstd call (the export's level) on those arrays' bytes;

and, for the size, the six residual columns alone as float32, zstd-compressed (what any
per-sample message of them cannot go below with zstd).

The machine is shared, so each figure is recorded absolute and as a ratio to these. With
``--json-baseline`` the JSON export it replaces (commit dfe8584, ``git show``) is timed once
on the same diagnosis too. Writes ``benchmarks/results/export.json``.

    python benchmarks/bench_export.py [--workdir DIR] [--runs 3] [--json-baseline]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).parent / "results" / "export.json"
JSON_EXPORT_COMMIT = "dfe8584"


def hour_log(work: Path) -> Path:
    """The one-hour log of bench_analyze (made once per workdir)."""
    from bench_analyze import mcap_log, simulate

    log = work / "hour.mcap"
    if not log.exists():
        t, y = simulate(3600.0, 1000.0, 1800.0, seed=1)
        mcap_log(log, t, y)
    return log


def arrays(d) -> list[np.ndarray]:
    """What the export writes, as plain arrays."""
    f_ = d.features
    return [d.signals.time_s, d.residuals, d.scaled_lowpassed, d.judged, f_.time_s, f_.mean, f_.std, f_.valid,
            d.indicators]  # fmt: skip


def timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def references(d, work: Path, level: int) -> dict[str, float]:
    """numpy.save of the export's arrays, and one zstd call on their bytes [s]."""
    import zstandard

    data = arrays(d)
    path = work / "arrays.npz"

    def save() -> None:
        with open(path, "wb") as f:
            for a in data:
                np.save(f, a)

    raw = b"".join(np.ascontiguousarray(a).tobytes() for a in data)
    ref = {"numpy_save_s": timed(save), "numpy_save_mb": path.stat().st_size / 1e6}
    ref["zstd_s"] = timed(lambda: zstandard.ZstdCompressor(level=level).compress(raw))
    ref["zstd_input_mb"] = len(raw) / 1e6
    # The floor of a row-wise export: the six residual columns alone, float32, compressed.
    values = np.column_stack([d.residuals, d.scaled_lowpassed, d.judged]).astype(np.float32).tobytes()
    ref["residual_values_f32_zstd_mb"] = len(zstandard.ZstdCompressor(level=level).compress(values)) / 1e6
    path.unlink()
    return ref


def json_export(root: Path, work: Path):
    """The JSON export of commit JSON_EXPORT_COMMIT, loaded from git as a module."""
    text = subprocess.run(
        ["git", "-C", str(root), "show", f"{JSON_EXPORT_COMMIT}:suspscan/report/export.py"],
        check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    path = work / "json_export.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("json_export", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.export_mcap


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workdir", type=Path, default=None)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--json-baseline", action="store_true")
    args = parser.parse_args()
    from mcap.reader import make_reader

    from suspscan import api
    from suspscan.report import export

    work = args.workdir or Path(tempfile.mkdtemp(prefix="bench-export-"))
    work.mkdir(parents=True, exist_ok=True)
    log = hour_log(work)
    start = time.perf_counter()
    report = api.analyze_and_report(log, "genesis_coupe", work / "report", formats=["json"])
    analyze_s = time.perf_counter() - start
    ((name, d),) = report.diagnosis.corners.items()
    s = report.summary["corners"][name]
    out = work / "hour.results.mcap"
    runs, refs = [], []
    counts: dict[str, int] = {}
    for _ in range(args.runs):
        refs.append(references(d, work, export.ZSTD_LEVEL))
        start = time.perf_counter()
        counts = export.export_mcap(d, s, out)
        runs.append(time.perf_counter() - start)
    with open(out, "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count == sum(counts.values()), (stats, counts)
    median = float(np.median(runs))
    doc = {
        "what": "export_mcap of one hour at 1 kHz (the diagnosis built once; only the export timed)",
        "machine": f"{platform.machine()}, {os.cpu_count()} cores shared with other jobs (timings are noisy)",
        "python": platform.python_version(),
        "log_mb": log.stat().st_size / 1e6,
        "analyze_json_s": analyze_s,
        "messages": counts,
        "chunks": stats.chunk_count,
        "export_s": runs,
        "export_median_s": median,
        "export_mb": out.stat().st_size / 1e6,
        "references": refs,
        "ratio_to_numpy_save": [r / ref["numpy_save_s"] for r, ref in zip(runs, refs, strict=True)],
        "ratio_to_zstd": [r / ref["zstd_s"] for r, ref in zip(runs, refs, strict=True)],
        "targets": {"export_s": 5.0, "export_mb": 60.0},
    }
    if args.json_baseline:
        old = work / "hour.results-json.mcap"
        ref = references(d, work, export.ZSTD_LEVEL)
        seconds = timed(lambda: json_export(Path(__file__).parents[1], work)(d, s, old))
        doc["json_export_" + JSON_EXPORT_COMMIT] = {
            "export_s": seconds,
            "export_mb": old.stat().st_size / 1e6,
            "references": ref,
            "ratio_to_numpy_save": seconds / ref["numpy_save_s"],
        }
        old.unlink()
    RESULTS.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    print(json.dumps(doc, indent=1, sort_keys=True))


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parent))
    main()
