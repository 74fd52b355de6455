"""The sequential test (:mod:`suspscan.diagnosis.sequential`) against the level test, the
fixed residual threshold and the verdict, on held-out simulated drives.

Held out from the calibration (``calibrate_sequential.py``, seeds 70000+): seeds from
80000, and roads of their own (the ISO classes at other speeds, so other profiles, and
bumps at another speed). Healthy: 18 drives of 250 s over the built-in vehicles, in-spec
offsets, tilts and random curves and braking. Faults: a bias of 0.5 and of 0.2 m/s^2
(random sign) on each sensor at 30 s into a 40 s log, 20 seeds each. Every run is
analysed by :func:`suspscan.diagnosis.corner.diagnose`; the product's own intervals give
the level test, the residual threshold and the verdict, and the sequential test runs on
``Diagnosis.judged`` with the committed thresholds. An interval detector's delay is to
its first interval's start plus the interval rule's 0.3 s (when it is confirmed); the
sequential test's to its alarm. False alarms: intervals (alarms) per healthy hour, with
the Poisson 95 % upper bound chi2.ppf(0.95, 2k + 2) / 2 / T.

    python benchmarks/sequential_test.py [--workers 2]
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import scipy.stats

sys.path.insert(0, str(Path(__file__).parent))
from calibrate_sequential import CONTROLLERS, diagnose_scenario, healthy_scenarios, templates_for  # noqa: E402

from suspscan.config.vehicle import builtin_vehicles  # noqa: E402
from suspscan.datatypes import SENSORS  # noqa: E402
from suspscan.diagnosis.corner import DEFAULT_RULE  # noqa: E402
from suspscan.diagnosis.sequential import RATE_HZ, calibration_path, sequential_test  # noqa: E402
from suspscan.evaluation.training import Scenario  # noqa: E402
from suspscan.simulation.faults import Fault  # noqa: E402

RESULTS = Path(__file__).parent / "results"
SEED0 = 80000
HELDOUT_ROADS = ("iso:A@95", "iso:B@55", "iso:C@60", "iso:D@28", "iso:E@15", "bumps@40")
FAULT_ROADS = ("iso:A@60", "iso:B@85", "iso:C@40", "iso:D@45", "bumps@35")
ONSET_S, FAULT_LOG_S, SEEDS = 30.0, 40.0, 20
SIZES = (0.5, 0.2)
HEALTHY_S = 250.0  # 18 drives: 1.25 h (the CPU budget of a shared machine)
DETECTORS = ("sequential", "level", "residual_threshold", "verdict")
WITHIN_S = {"sprung": 3.0, "unsprung": 6.0}


def fault_scenarios() -> list[Scenario]:
    out = []
    vehicles = builtin_vehicles()
    for size, sensor, i in itertools.product(SIZES, SENSORS, range(SEEDS)):
        n = len(out)
        rng = np.random.default_rng([SEED0 + 5000, n])
        fault = Fault(sensor, "bias", float(size * rng.choice([-1, 1])), ONSET_S)
        out.append(
            Scenario(
                vehicles[i % len(vehicles)],
                FAULT_ROADS[i % len(FAULT_ROADS)],
                CONTROLLERS[i % 4],
                (0.8, 1.0, 1.2)[i % 3],
                1.0,
                (fault,),
                seed=SEED0 + 5000 + n,
                duration_s=FAULT_LOG_S,
                offsets=(float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-0.1, 0.1))),
                start_s=10.0,
                case=f"{sensor} {size:g}",
            )
        )
    return out


def one(s: Scenario) -> dict[str, Any]:
    """One run through the product: per sensor and interval detector the times its
    intervals are confirmed [s] and the judged time [s]; and the judged residuals at the
    sequential test's rate, for :func:`sequential_part` once the thresholds are there."""
    d = diagnose_scenario(s)
    fs = d.signals.sample_rate
    q = max(1, int(round(fs / RATE_HZ)))
    out: dict[str, Any] = {"case": s.case, "seed": s.seed, "vehicle": s.vehicle, "fs": fs, "sensors": {}}
    out["series"] = (d.judged[::q], d.signals.time_s[::q], d.signals.segments, d.warmups_s)
    for k, sensor in enumerate(SENSORS):
        cell: dict[str, Any] = {"judged_s": float(d.signals.time_s[-1] - d.warmups_s[0][k])}
        for name in DETECTORS[1:]:
            cell[name] = [a + DEFAULT_RULE.min_duration_s for a, _ in d.intervals[name][sensor]]
        out["sensors"][sensor] = cell
    return out


def sequential_part(run: dict[str, Any]) -> None:
    """The sequential test on a run's judged residuals (committed thresholds), into its cells."""
    judged, t, segments, warmups = run.pop("series")
    q = max(1, int(round(run["fs"] / RATE_HZ)))
    segments = [(a // q, -(-b // q)) for a, b in segments]
    seq = sequential_test(
        judged, t, segments, warmups, templates_for(run["vehicle"], run["fs"]), sample_rate=run["fs"] / q
    )
    for k, sensor in enumerate(SENSORS):
        r, cell = seq[k], run["sensors"][sensor]
        cell["tested_s"] = float(np.isfinite(r.statistic["step"]).sum() / (run["fs"] / q))
        cell["sequential"] = [{"alarm_s": a.alarm_s, "onset_s": a.onset_s, "size": a.size, "kind": a.kind,
                               "rate": a.rate} for a in r.alarms]  # fmt: skip


def poisson_upper(k: int, hours: float) -> float:
    return float(scipy.stats.chi2.ppf(0.95, 2 * k + 2) / 2 / hours)


def false_alarms(healthy: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for sensor, name in itertools.product(SENSORS, DETECTORS):
        key = "tested_s" if name == "sequential" else "judged_s"
        hours = sum(r["sensors"][sensor][key] for r in healthy) / 3600
        k = sum(len(r["sensors"][sensor][name]) for r in healthy)
        out[f"{sensor} {name}"] = {
            "alarms": k,
            "hours": hours,
            "per_h": k / hours,
            "upper95_per_h": poisson_upper(k, hours),
        }
    return out


def detections(faulty: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for size, sensor, name in itertools.product(SIZES, SENSORS, DETECTORS):
        runs = [r for r in faulty if r["case"] == f"{sensor} {size:g}"]
        delays, onset_err, size_err = [], [], []
        for r in runs:
            hits = r["sensors"][sensor][name]
            times = [h["alarm_s"] if name == "sequential" else h for h in hits]
            after = [(t, h) for t, h in zip(times, hits, strict=True) if t >= ONSET_S - 1.0]
            if not after:
                continue
            t, h = after[0]
            delays.append(t - ONSET_S)
            if name == "sequential":
                onset_err.append(h["onset_s"] - ONSET_S)
                size_err.append(abs(h["size"]) / size - 1)
        d = np.array(delays)
        found = (d <= WITHIN_S[sensor]).sum() if d.size else 0
        cell = {"runs": len(runs), "found": int(d.size), f"within_{WITHIN_S[sensor]:g}s": int(found),
                "median_s": float(np.median(d)) if d.size else None,
                "p95_s": float(np.percentile(d, 95)) if d.size else None}  # fmt: skip
        if name == "sequential" and onset_err:
            cell["onset_err_median_abs_s"] = float(np.median(np.abs(onset_err)))
            cell["onset_err_p95_abs_s"] = float(np.percentile(np.abs(onset_err), 95))
            cell["size_err_median_abs"] = float(np.median(np.abs(size_err)))
        out[f"{sensor} {size:g} {name}"] = cell
    return out


def markdown(doc: dict[str, Any]) -> str:
    lines = [
        "# Sequential test against the level test, the residual threshold and the verdict",
        "",
        f"`python benchmarks/sequential_test.py`, commit {doc['commit']}; held-out drives (seeds 80000+, roads "
        "of their own), thresholds from `suspscan/diagnosis/models/sequential_thresholds.json`.",
        "",
        "## Healthy false alarms",
        "",
        "| sensor | detector | alarms | hours | per h | 95 % upper per h |",
        "|---|---|---|---|---|---|",
    ]
    for key, c in doc["false_alarms"].items():
        sensor, name = key.split()
        lines.append(f"| {sensor} | {name} | {c['alarms']} | {c['hours']:.2f} | {c['per_h']:.2f} | "
                     f"{c['upper95_per_h']:.2f} |")  # fmt: skip
    lines += ["", "## Bias detection (delay after onset; body within 3 s, wheel within 6 s)", "",
              "| sensor | bias [m/s^2] | detector | found | within | median [s] | p95 [s] | onset error med/p95 [s] |"
              " size error med |", "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for key, c in doc["detections"].items():
        sensor, size, name = key.split()
        within = c[f"within_{WITHIN_S[sensor]:g}s"]
        fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
        onset = (
            f"{fmt(c.get('onset_err_median_abs_s'))} / {fmt(c.get('onset_err_p95_abs_s'))}"
            if name == "sequential"
            else ""
        )
        size_err = fmt(c.get("size_err_median_abs")) if name == "sequential" else ""
        lines.append(f"| {sensor} | {size} | {name} | {c['found']}/{c['runs']} | {within}/{c['runs']} | "
                     f"{fmt(c['median_s'])} | {fmt(c['p95_s'])} | {onset} | {size_err} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    if not calibration_path().exists():
        raise SystemExit(f"{calibration_path()}: no thresholds yet; run benchmarks/calibrate_sequential.py first")
    healthy_runs = healthy_scenarios(SEED0, HELDOUT_ROADS, 1, HEALTHY_S)
    runs = healthy_runs + fault_scenarios()
    with ProcessPoolExecutor(args.workers) as executor:
        results = list(executor.map(one, runs, chunksize=2))
    for r in results:
        sequential_part(r)
    healthy = [r for r in results if r["case"] == "healthy"]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    doc = {
        "commit": commit,
        "false_alarms": false_alarms(healthy),
        "detections": detections([r for r in results if r["case"] != "healthy"]),
        "scenarios": [s.to_dict() for s in runs],
        "runs": results,
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "sequential_test.json").write_text(json.dumps(doc, indent=1) + "\n")
    text = markdown(doc)
    (RESULTS / "sequential_test.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
