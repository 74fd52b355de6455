"""``analyze --export`` at disk speed: the results MCAP of one hour at 1 kHz.

Simulates (or reuses, in ``--workdir``; or reads ``--log``) the one-hour log of
``bench_analyze.py`` (genesis_coupe, ISO 8608 class C at 60 km/h, 1 kHz, a +0.5 m/s^2 body
bias from 1800 s; two Imu topics in a zstd MCAP), diagnoses it once, then times only the
export (``export_mcap``) ``--runs`` times, interleaved with two references measured in the
same run on the same machine:

- ``numpy.save`` of the arrays the export holds (grid times, the six residual columns,
  the window times, features, decided flags and indicators) to the same folder;
- one zstd call (the export's level) on those arrays' bytes;

and, for the size, the six residual columns alone as float32, zstd-compressed (what any
per-sample message of them cannot go below with zstd).

The file's size is split into its chunks (compressed) and its message indexes (16 bytes a
message, not compressed, and needed by Foxglove's indexed reader). For each column the
export decimates, the reconstruction error is measured: the kept samples (float32, as
written) joined by straight lines, as a plot draws them, against every grid sample up to
the last kept one (max, RMS, 99.99th percentile of the absolute error [m/s^2]), beside the
column's standard deviation and the fraction of its variance above the topic's Nyquist
frequency (Welch). For reference the export with r1, r2 at the full grid rate is written
once too. With ``--before COMMIT`` that commit's export is timed in each run too, after
this one's (its size split the same way). With ``--sweep`` each zstd level and chunk size
of ``SWEEP`` is written (best of ``--runs``). The load average is recorded before and after.

The machine is shared, so each figure is recorded absolute and as a ratio to these. With
``--json-baseline`` the JSON export it replaces (commit dfe8584, ``git show``) is timed once
on the same diagnosis too. Writes ``benchmarks/results/export.json``.

    python benchmarks/bench_export.py [--log LOG | --workdir DIR] [--runs 3] [--sweep] [--before COMMIT]
                                      [--json-baseline]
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
SWEEP = [(1, 10_000), (1, 20_000), (1, 80_000), (1, 160_000), (2, 40_000), (3, 40_000), (5, 40_000)]
"""(zstd level, grid samples per chunk) written with ``--sweep``, beside the export's own."""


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


def composition(path: Path) -> dict[str, float]:
    """An MCAP file's chunks (compressed and not) and message indexes [MB], from its summary."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    return {
        "file_mb": path.stat().st_size / 1e6,
        "chunks_compressed_mb": sum(c.compressed_size for c in s.chunk_indexes) / 1e6,
        "chunks_uncompressed_mb": sum(c.uncompressed_size for c in s.chunk_indexes) / 1e6,
        "message_indexes_mb": sum(c.message_index_length for c in s.chunk_indexes) / 1e6,
    }


def reconstruction(d, every: dict[str, int]) -> dict[str, dict[str, float]]:
    """Per decimated column: the error of straight lines between its kept float32 samples
    against the full-rate diagnosis array [m/s^2], and the column's spectrum above the
    topic's Nyquist frequency (see the module docstring)."""
    import scipy.signal

    t, fs = d.signals.time_s, d.signals.sample_rate
    columns = {
        "/suspscan/residuals": {"r1": d.residuals[:, 0], "r2": d.residuals[:, 1]},
        "/suspscan/lowpassed": {
            "r1_scaled_lowpassed": d.scaled_lowpassed[:, 0],
            "r2_scaled_lowpassed": d.scaled_lowpassed[:, 1],
            "r1_judged": d.judged[:, 0],
            "r2_judged": d.judged[:, 1],
        },
    }
    out = {}
    for topic, values in columns.items():
        n = every[topic]
        kept = np.arange(0, len(t), n)
        upto = kept[-1] + 1  # beyond the last kept sample a plot draws nothing
        nyquist = fs / n / 2
        for name, x in values.items():
            ok = np.isfinite(x[:upto])
            line = np.interp(t[:upto], t[kept], x[kept].astype(np.float32).astype(float))
            e = np.abs(line - x[:upto])[ok]
            f, p = scipy.signal.welch(x[np.isfinite(x)] - np.nanmean(x), fs=fs, nperseg=min(1 << 16, ok.sum()))
            out[f"{topic}.{name}"] = row = {
                "rate_hz": fs / n,
                "max_error": float(e.max()),
                "rms_error": float(np.sqrt(np.mean(e**2))),
                "p9999_error": float(np.quantile(e, 0.9999)),
                "std": float(np.nanstd(x)),
                "variance_above_nyquist": float(p[f > nyquist].sum() / p.sum()),
            }
            if topic == "/suspscan/lowpassed":
                # The judged series steps in one sample where the common part switches
                # sensor: at any rate a plot of kept samples moves a step by < 1/rate.
                row["one_sample_steps_over_0.01"] = int((np.abs(np.diff(x)) > 0.01).sum())
    return out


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


def export_at(root: Path, work: Path, commit: str):
    """``export_mcap`` of ``suspscan/report/export.py`` at ``commit``, loaded from git as a module."""
    text = subprocess.run(
        ["git", "-C", str(root), "show", f"{commit}:suspscan/report/export.py"],
        check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    path = work / f"export_{commit}.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location(f"export_{commit}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.export_mcap


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workdir", type=Path, default=None)
    parser.add_argument("--log", type=Path, default=None, help="the one-hour log (read only); else simulated")
    parser.add_argument("--sweep", action="store_true")
    parser.add_argument("--before", default=None, help="a commit whose export is timed too, interleaved")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--json-baseline", action="store_true")
    args = parser.parse_args()
    from mcap.reader import make_reader

    from suspscan import api
    from suspscan.report import export

    work = args.workdir or Path(tempfile.mkdtemp(prefix="bench-export-"))
    work.mkdir(parents=True, exist_ok=True)
    load_before = os.getloadavg()
    log = args.log or hour_log(work)
    start = time.perf_counter()
    # Read whole: the export writes every sample's residuals.
    report = api.analyze_and_report(log, "genesis_coupe", work / "report", formats=["json"], stream="never")
    analyze_s = time.perf_counter() - start
    ((name, d),) = report.diagnosis.corners.items()
    s = report.summary["corners"][name]
    out = work / "hour.results.mcap"
    runs, refs = [], []
    counts: dict[str, int] = {}
    before = export_at(Path(__file__).parents[1], work, args.before) if args.before else None
    before_out, before_runs = work / "hour.results-before.mcap", []
    for _ in range(args.runs):
        refs.append(references(d, work, export.ZSTD_LEVEL))
        start = time.perf_counter()
        counts = export.export_mcap(d, s, out)
        runs.append(time.perf_counter() - start)
        if before is not None:
            before_runs.append(timed(lambda: before(d, s, before_out)))
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    stats = summary.statistics
    assert stats.message_count == sum(counts.values()), (stats, counts)
    (layout,) = (m for m in summary.metadata_indexes if m.name == "suspscan.export")
    every = export.strides(d.signals.sample_rate)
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
        "export_best_s": min(runs),
        "export_mb": out.stat().st_size / 1e6,
        "layout_version": export.LAYOUT_VERSION,
        "grid_rate_hz": d.signals.sample_rate,
        "every": every,
        "composition": composition(out),
        "reconstruction": reconstruction(d, every),
        "references": refs,
        "ratio_to_numpy_save": [r / ref["numpy_save_s"] for r, ref in zip(runs, refs, strict=True)],
        "ratio_to_zstd": [r / ref["zstd_s"] for r, ref in zip(runs, refs, strict=True)],
        "targets": {"export_s": 5.0, "export_mb": 60.0},
    }
    assert layout.name == "suspscan.export"
    if before is not None:
        doc["before"] = {"commit": args.before, "export_s": before_runs, "best_s": min(before_runs),
                         **composition(before_out)}  # fmt: skip
        before_out.unlink()
    # The same export with r1, r2 at the full grid rate, once: what that rate costs.
    full = work / "hour.results-full-rate.mcap"
    rate = export.RESIDUALS_HZ
    try:
        export.RESIDUALS_HZ = d.signals.sample_rate
        seconds = timed(lambda: export.export_mcap(d, s, full))
    finally:
        export.RESIDUALS_HZ = rate
    doc["full_rate_residuals"] = {"export_s": seconds, **composition(full)}
    full.unlink()
    if args.sweep:
        level, chunk = export.ZSTD_LEVEL, export.SAMPLES_PER_CHUNK
        doc["sweep"] = []
        try:
            for zstd_level, samples_per_chunk in [(level, chunk), *SWEEP]:
                export.ZSTD_LEVEL, export.SAMPLES_PER_CHUNK = zstd_level, samples_per_chunk
                seconds = min(timed(lambda: export.export_mcap(d, s, out)) for _ in range(args.runs))
                doc["sweep"].append({"zstd_level": export.ZSTD_LEVEL, "samples_per_chunk": export.SAMPLES_PER_CHUNK,
                                     "best_s": seconds, "mb": out.stat().st_size / 1e6})  # fmt: skip
        finally:
            export.ZSTD_LEVEL, export.SAMPLES_PER_CHUNK = level, chunk
    if args.json_baseline:
        old = work / "hour.results-json.mcap"
        ref = references(d, work, export.ZSTD_LEVEL)
        seconds = timed(lambda: export_at(Path(__file__).parents[1], work, JSON_EXPORT_COMMIT)(d, s, old))
        doc["json_export_" + JSON_EXPORT_COMMIT] = {
            "export_s": seconds,
            "export_mb": old.stat().st_size / 1e6,
            "references": ref,
            "ratio_to_numpy_save": seconds / ref["numpy_save_s"],
        }
        old.unlink()
    doc["load_average_1_5_15_min"] = {"before": load_before, "after": os.getloadavg()}
    doc["command"] = "python " + " ".join(sys.argv)
    out.unlink()
    RESULTS.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    print(json.dumps(doc, indent=1, sort_keys=True))


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parent))
    main()
