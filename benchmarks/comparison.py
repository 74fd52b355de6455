"""The paper's comparison (issue 30): every method at one false-alarm budget, on the same
drives, with the same scoring.

    python benchmarks/comparison_drives.py --cache /tmp/cmp        # simulate the drives once
    python benchmarks/comparison.py calibrate --cache /tmp/cmp     # thresholds at the budget
    python benchmarks/comparison.py run --cache /tmp/cmp           # held-out, faults, robustness

``calibrate`` runs the calibration drives (10 h, disjoint from training and from the
held-out set) through the product (each drive written as a CSV log and diagnosed by
:func:`suspscan.diagnosis.corner.diagnose`), fits the adaptive threshold's form on them,
and sets each method's threshold per sensor to the least level at which the calibration
drives make at most ``BUDGET_PER_H`` x hours alarms (the product's interval rule, on the
statistic's running maximum over 20 ms: conservative by at most a sample's worth). It
writes ``suspscan/diagnosis/models/comparison_thresholds.json``.

``run`` scores every method at those thresholds on the held-out healthy drives (20 h),
on biases (0.5 and 0.2 m/s^2 on each accelerometer, 5 and 10 mm on the ride height, from
t = 30 s, 20 seeds each), and on a robustness sweep of the plant against the config (the
config and every design keep the nominal values): 1 h healthy and 20 seeds of a 0.5 m/s^2
bias on each accelerometer per variant. A bias is found when the method's first interval
on the right sensor starts within ``FOUND_WITHIN_S`` of the onset (the log's labels: the
metrics of :mod:`suspscan.diagnosis.metrics`). It writes ``benchmarks/results/comparison.json``,
``comparison.md`` and ``comparison.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from comparison_drives import RATE_HZ, ROBUSTNESS, Drive, drives, load  # noqa: E402

from suspscan.config.vehicle import load_vehicle  # noqa: E402
from suspscan.datatypes import SENSORS, SensorLog  # noqa: E402
from suspscan.diagnosis.adaptive import AdaptiveThreshold, fit_adaptive_threshold, road_excitation  # noqa: E402
from suspscan.diagnosis.comparison import (  # noqa: E402
    BUDGET_PER_H,
    METHODS,
    RULE,
    SCHEMA,
    Thresholds,
    compared_intervals,
    corner_input,
    load_thresholds,
    statistics,
    thresholds_path,
)
from suspscan.diagnosis.corner import DETECTORS, diagnose  # noqa: E402
from suspscan.diagnosis.evaluator import intervals_from_indicator  # noqa: E402
from suspscan.diagnosis.metrics import false_alarm_upper_bound, pool, score  # noqa: E402
from suspscan.formats import write_log  # noqa: E402
from suspscan.simulation.faults import label_events  # noqa: E402

ONSET_S = 30.0
FOUND_WITHIN_S = 20.0
DOWNSAMPLE = 10  # 500 Hz -> 50 Hz running maxima for the calibration's pooled statistics
RESULTS = Path(__file__).resolve().parent / "results"
FAULT_CASES = [("sprung", 0.5), ("unsprung", 0.5), ("sprung", 0.2), ("unsprung", 0.2),
               ("deflection", 0.005), ("deflection", 0.010)]  # fmt: skip


@dataclass(frozen=True)
class Case:
    drive: Drive
    sensor: str | None = None
    size: float = 0.0

    @property
    def label(self) -> str:
        return "healthy" if self.sensor is None else f"{self.sensor} bias {self.size:g}"


def diagnosed(cache: Path, case: Case) -> tuple[Any, np.ndarray]:
    """The case as the product sees it: a CSV log (with labels) diagnosed; and its ride
    height on the same grid [m]."""
    a = load(cache, case.drive)
    n = len(a["sprung"])
    t = np.arange(n) / RATE_HZ
    accel = np.column_stack([a["sprung"], a["unsprung"]])
    deflection = a["deflection"].copy()
    onset = int(round(ONSET_S * RATE_HZ))
    truth = np.zeros((n, 2), dtype=bool)
    intervals: dict[str, list[list[float]]] = {s: [] for s in SENSORS}
    if case.sensor in SENSORS:
        k = SENSORS.index(case.sensor)
        accel[onset:, k] += case.size
        truth[onset:, k] = True
        intervals[case.sensor] = [[ONSET_S, float(t[-1])]]
    elif case.sensor == "deflection":
        deflection[onset:] += case.size
    log = SensorLog(t, accel, truth, {"drive": case.drive.name, "case": case.label})
    doc = {"schema": "suspscan.labels/1", "start_ns": log.start_ns, "intervals": intervals, "faults": [],
           "meta": log.meta}  # fmt: skip
    vehicle = load_vehicle(case.drive.vehicle)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "drive.csv"
        spans = {s: [(a0, b0) for a0, b0 in v] for s, v in intervals.items()}
        write_log(path, log, {"sprung": "sprung_accel", "unsprung": "unsprung_accel"},
                  label_events(log.start_ns, spans), doc, "csv")  # fmt: skip
        d = diagnose(path, vehicle)
    return d, deflection


def _running_max(x: np.ndarray) -> np.ndarray:
    n = len(x) // DOWNSAMPLE * DOWNSAMPLE
    return np.nanmax(np.nan_to_num(x[:n], nan=-np.inf).reshape(-1, DOWNSAMPLE), axis=1).astype(np.float32)


def calibration_work(args: tuple[Path, Case]) -> dict[str, Any]:
    """One calibration drive's statistics (the adaptive one as |r| and E, to fit)."""
    d, deflection = diagnosed(*args)
    c = corner_input(d, deflection)
    stats = statistics(c, AdaptiveThreshold(1.0, 0.0))
    out: dict[str, Any] = {"hours": d.duration_s / 3600, "stats": {}}
    for name, st in stats.items():
        per_sample = len(st.time_s) == len(c.time_s)
        out["stats"][name] = {
            "time_s": (
                st.time_s[: len(st.time_s) // DOWNSAMPLE * DOWNSAMPLE : DOWNSAMPLE] if per_sample else st.time_s
            ),
            **{s: (_running_max(v) if per_sample else v.astype(np.float32)) for s, v in st.value.items()},
        }
    e = road_excitation(c.accel[:, 1], c.sample_rate)
    n = len(e) // DOWNSAMPLE * DOWNSAMPLE
    # The adaptive statistic |r| / T(E) is formed once the form is fitted; E changes
    # slowly (a 2 s rms), so its least value over a block keeps the block's maximum safe.
    out["excitation"] = e[:n].reshape(-1, DOWNSAMPLE).min(axis=1).astype(np.float32)
    body = stats["adaptive_threshold"].value["sprung"]
    keep = np.isfinite(body)
    out["adaptive_fit"] = (body[keep][::25].astype(np.float32), e[keep][::25].astype(np.float32))
    return out


def episodes(runs: list[dict[str, Any]], name: str, sensor: str, level: float) -> int:
    """Alarms of one method and sensor over the runs at ``level``, by the product's rule."""
    total = 0
    for r in runs:
        st = r["stats"][name]
        v = st[sensor]
        total += len(intervals_from_indicator(st["time_s"], np.nan_to_num(v, nan=-np.inf) > level, RULE))
    return total


def budget_threshold(runs: list[dict[str, Any]], name: str, sensor: str, allowed: int) -> dict[str, Any]:
    """The least level with at most ``allowed`` alarms over the runs (bisection: the count
    falls as the level rises)."""
    values = np.concatenate([np.asarray(r["stats"][name][sensor], dtype=float) for r in runs])
    values = values[np.isfinite(values)]
    lo, hi = float(values.min()), float(values.max()) + 1e-9
    if episodes(runs, name, sensor, lo) <= allowed:
        return {"threshold": lo, "alarms": episodes(runs, name, sensor, lo), "healthy_peak": hi}
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if episodes(runs, name, sensor, mid) <= allowed:
            hi = mid
        else:
            lo = mid
        if hi - lo < 1e-4 * max(abs(hi), 1e-6):
            break
    return {"threshold": hi, "alarms": episodes(runs, name, sensor, hi), "healthy_peak": float(values.max())}


def calibrate(cache: Path, workers: int) -> None:
    cases = [Case(d) for d in drives() if d.set == "calibration"]
    t0 = time.time()
    with ProcessPoolExecutor(workers) as pool_:
        runs = list(pool_.map(calibration_work, [(cache, c) for c in cases], chunksize=4))
    hours = sum(r["hours"] for r in runs)
    allowed = int(np.floor(BUDGET_PER_H * hours))
    # The adaptive threshold's form: the LP envelope of |r| against E over the drives.
    r_all = np.concatenate([r["adaptive_fit"][0] for r in runs]).astype(float)
    e_all = np.concatenate([r["adaptive_fit"][1] for r in runs]).astype(float)
    form = fit_adaptive_threshold(r_all, e_all)
    thresholds: dict[str, dict[str, float]] = {}
    detail: dict[str, dict[str, Any]] = {}
    adaptive_runs = [calibration_adaptive(r, form) for r in runs]
    for name, method in METHODS.items():
        thresholds[name], detail[name] = {}, {}
        source = adaptive_runs if name == "adaptive_threshold" else runs
        for sensor in method.sensors:
            if not all(sensor in r["stats"].get(name, {}) for r in source):
                continue
            res = budget_threshold(source, name, sensor, allowed)
            thresholds[name][sensor] = res["threshold"]
            detail[name][sensor] = res
    first = cases[0].drive
    fio_design = corner_input(diagnosed(cache, cases[0])[0]).fio
    doc = {
        "schema": SCHEMA,
        "budget_per_h": BUDGET_PER_H,
        "thresholds": thresholds,
        "adaptive": form.to_dict(),
        "design": {"eigenvalues": list(fio_design.eigenvalues), "post_gain": list(fio_design.post_gain)},
        "calibration": {
            "command": "python benchmarks/comparison.py calibrate --cache DIR",
            "drives": len(runs),
            "hours": round(hours, 3),
            "alarms_allowed": allowed,
            "seeds": [cases[0].drive.seed, cases[-1].drive.seed],
            "first_drive": first.__dict__,
            "rule": {"min_duration_s": RULE.min_duration_s, "hold_s": RULE.hold_s},
            "detail": detail,
            "wall_s": round(time.time() - t0, 1),
        },
    }
    path = thresholds_path()
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    tmp.replace(path)
    print(f"{len(runs)} drives, {hours:.2f} h, {allowed} alarms allowed; wrote {path}")
    for name in thresholds:
        print(f"  {name}: {thresholds[name]}")


def calibration_adaptive(run: dict[str, Any], form: AdaptiveThreshold) -> dict[str, Any]:
    """A run's adaptive statistic with the fitted form: |r| / T(E) on the stored grid."""
    st = run["stats"]["adaptive_threshold"]
    e = run["excitation"]
    return {"stats": {"adaptive_threshold": {"time_s": st["time_s"], "sprung": st["sprung"] / form(e)}}}


def run_work(args: tuple[Path, Case, Thresholds]) -> dict[str, Any]:
    cache, case, th = args
    d, deflection = diagnosed(cache, case)
    c = corner_input(d, deflection)
    flagged = compared_intervals(statistics(c, th.adaptive), th)
    out: dict[str, Any] = {"hours": d.duration_s / 3600, "metrics": {}, "deflection": None}
    truth = d.truth or {s: [] for s in SENSORS}
    for name, spans in flagged.items():
        m = score(d.features.time_s, spans, truth, d.duration_s)
        out["metrics"][name] = {s: m[s] for s in SENSORS if s in spans}
    for det in DETECTORS:  # the product's own detectors, at their own thresholds
        out["metrics"][f"product:{det}"] = d.metrics[det]
    if "deflection" in flagged.get("sliding_mode", {}):
        spans = flagged["sliding_mode"]["deflection"]
        onset = ONSET_S if case.sensor == "deflection" else None
        before = [a for a, _ in spans if onset is None or a < onset]
        after = [a for a, _ in spans if onset is not None and a >= onset]
        out["deflection"] = {"false_alarms": len(before), "delay_s": (min(after) - onset) if after else None,
                             "healthy_hours": (onset or d.duration_s) / 3600}  # fmt: skip
    return out


def summarise(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Pooled metrics of each method and sensor over the results of one case group."""
    names = sorted({n for r in results for n in r["metrics"]})
    out: dict[str, Any] = {}
    for name in names:
        per = [r["metrics"][name] for r in results if name in r["metrics"]]
        sensors = sorted({s for m in per for s in m}, key=SENSORS.index)
        filled = [{s: m.get(s) or _empty() for s in SENSORS} for m in per]
        pooled = pool(filled)
        out[name] = {s: _short(pooled[s]) for s in sensors}
    defl = [r["deflection"] for r in results if r.get("deflection")]
    if defl:
        alarms, hours = sum(x["false_alarms"] for x in defl), sum(x["healthy_hours"] for x in defl)
        delays = [x["delay_s"] for x in defl if x["delay_s"] is not None]
        out.setdefault("sliding_mode", {})["deflection"] = {
            "false_alarms": alarms, "healthy_hours": round(hours, 3),
            "false_alarms_per_hour_upper_95": false_alarm_upper_bound(alarms, hours),
            "found": len(delays), "runs": len(defl),
            "delay_median_s": float(np.median(delays)) if delays else None,
        }  # fmt: skip
    return out


def _empty() -> dict[str, Any]:
    return {"confusion": {"tp": 0, "fp": 0, "fn": 0, "tn": 0}, "false_alarms": 0, "healthy_hours": 0.0,
            "faults": 0, "detected": 0, "missed": 0, "delays_s": [], "isolation_errors": 0}  # fmt: skip


def _short(p: dict[str, Any]) -> dict[str, Any]:
    keys = ("precision", "recall", "f0_5", "false_alarms", "healthy_hours", "false_alarms_per_hour",
            "false_alarms_per_hour_upper_95", "faults", "detected", "missed", "delay_median_s", "delay_p95_s",
            "isolation_errors")  # fmt: skip
    return {k: (round(p[k], 4) if isinstance(p[k], float) else p[k]) for k in keys}


def run(cache: Path, workers: int) -> None:
    th = load_thresholds()
    all_drives = drives()
    groups: dict[str, list[Case]] = {"heldout healthy": [Case(d) for d in all_drives if d.set == "heldout"]}
    faults = [d for d in all_drives if d.set == "faults"]
    for sensor, size in FAULT_CASES:
        groups[f"{sensor} bias {size:g}"] = [Case(d, sensor, size) for d in faults]
    for variant in ROBUSTNESS:
        if variant == "nominal":
            continue
        groups[f"robust {variant}: healthy"] = [
            Case(d) for d in all_drives if d.set == "robust" and d.variant == variant
        ]
        fd = [d for d in all_drives if d.set == "robust-faults" and d.variant == variant]
        for sensor in SENSORS:
            groups[f"robust {variant}: {sensor} bias 0.5"] = [Case(d, sensor, 0.5) for d in fd]
    t0 = time.time()
    flat = [(g, c) for g, cs in groups.items() for c in cs]
    with ProcessPoolExecutor(workers) as pool_:
        done = list(pool_.map(run_work, [(cache, c, th) for _, c in flat], chunksize=4))
    by_group: dict[str, list[dict[str, Any]]] = {g: [] for g in groups}
    for (g, _), r in zip(flat, done, strict=True):
        by_group[g].append(r)
    doc = {
        "command": "python benchmarks/comparison.py run --cache DIR",
        "budget_per_h": th.budget_per_h,
        "thresholds": th.threshold,
        "adaptive": th.doc["adaptive"],
        "found_within_s": FOUND_WITHIN_S,
        "onset_s": ONSET_S,
        "groups": {
            g: {"runs": len(rs), "hours": round(sum(r["hours"] for r in rs), 3), "methods": summarise(rs)}
            for g, rs in by_group.items()
        },  # fmt: skip
        "wall_s": round(time.time() - t0, 1),
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "comparison.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"{len(flat)} runs in {doc['wall_s']} s; wrote {RESULTS / 'comparison.json'}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("step", choices=("calibrate", "run"))
    ap.add_argument("--cache", type=Path, required=True)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    (calibrate if args.step == "calibrate" else run)(args.cache, args.workers)


if __name__ == "__main__":
    main()
