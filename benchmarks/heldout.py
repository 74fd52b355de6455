"""Held-out evaluation of the frozen evaluator against both baselines.

Simulates :func:`suspscan.training.heldout_scenarios` (seeds and roads not used in
training, every built-in vehicle, loads 0.85-1.15; healthy runs, +-0.5 m/s^2 biases, and
the untrained signal loss and random noise), writes each as a labelled CSV log, runs the
whole analysis on it (ingest, conditioning, FIO, SVM, limit checking, residual
threshold) and scores it with :mod:`suspscan.metrics`. Writes
``benchmarks/results/heldout.json`` and ``heldout.md``.

    python benchmarks/heldout.py [--model PATH] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from suspscan.datatypes import SensorLog
from suspscan.evaluator import load_model
from suspscan.faults import fault_intervals, label_events
from suspscan.formats import write_log
from suspscan.metrics import pool
from suspscan.pipeline import DETECTORS, diagnose
from suspscan.training import Scenario, heldout_scenarios, run_scenario
from suspscan.vehicle import load_vehicle

RESULTS = Path(__file__).parent / "results"


def case(s: Scenario) -> str:
    if not s.faults:
        return "healthy"
    f = s.faults[0]
    # Noise runs sweep the level, so each level is its own case.
    return f"{f.sensor} {f.kind}" + (f" {f.magnitude:04.1f}" if f.kind == "noise" else "")


def one(args: tuple[int, Scenario, str, str | None]) -> dict[str, Any]:
    i, s, workdir, model = args
    vehicle = load_vehicle(s.vehicle)
    t, y, truth = run_scenario(s, {s.vehicle: vehicle})
    path = Path(workdir) / f"run{i:03d}.csv"
    intervals = fault_intervals(list(s.faults))
    doc = {
        "schema": "suspscan.labels/1",
        "start_ns": SensorLog(t, y).start_ns,
        "intervals": {k: [[a, b] for a, b in v] for k, v in intervals.items()},
        "faults": [f.to_dict() for f in s.faults],
        "meta": s.to_dict(),
    }
    log = SensorLog(t, y, truth, s.to_dict())
    write_log(
        path,
        log,
        {"sprung": "sprung_accel", "unsprung": "unsprung_accel"},
        label_events(log.start_ns, intervals),
        doc,
        "csv",
    )
    d = diagnose(path, vehicle, load_model(model))
    return {"scenario": s.to_dict(), "case": case(s), "duration_s": d.duration_s, "metrics": d.metrics}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    scenarios = heldout_scenarios()
    with tempfile.TemporaryDirectory() as workdir, ProcessPoolExecutor(args.workers) as pool_:
        runs = list(pool_.map(one, [(i, s, workdir, args.model) for i, s in enumerate(scenarios)]))
    model = load_model(args.model)
    cases = sorted({r["case"] for r in runs})
    pooled = {det: pool([r["metrics"][det] for r in runs]) for det in DETECTORS}
    by_case = {c: {det: pool([r["metrics"][det] for r in runs if r["case"] == c]) for det in DETECTORS} for c in cases}
    by_vehicle = {
        v: {det: pool([r["metrics"][det] for r in runs if r["scenario"]["vehicle"] == v]) for det in DETECTORS}
        for v in sorted({r["scenario"]["vehicle"] for r in runs})
    }
    hours = sum(r["duration_s"] for r in runs) / 3600
    doc = {
        "model": model.model_id,
        "model_sha256": model.sha256,
        "runs": len(runs),
        "hours": hours,
        "pooled": pooled,
        "by_case": by_case,
        "by_vehicle": by_vehicle,
        "per_run": runs,
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "heldout.json").write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    (RESULTS / "heldout.md").write_text(markdown(doc))
    print(markdown(doc))


def markdown(doc: dict[str, Any]) -> str:
    def f(v: Any) -> str:
        return "-" if v is None else f"{v:.2f}"

    lines = [
        f"# Held-out evaluation: {doc['runs']} simulated runs, {doc['hours']:.2f} h, model {doc['model']}",
        "",
        "Produced by `python benchmarks/heldout.py`. Delays are from fault onset to the first flagged interval.",
        "",
        "| case | detector | sensor | detected | false alarms | isolation errors | delay median [s] | delay max [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c, per in doc["by_case"].items():
        for det, sensors in per.items():
            for sensor, m in sensors.items():
                lines.append(
                    f"| {c} | {det} | {sensor} | {m['detected']}/{m['faults']} | {m['false_alarms']} | "
                    f"{m['isolation_errors']} | {f(m['delay_median_s'])} | {f(m['delay_max_s'])} |"
                )
    lines += [
        "",
        "Pooled over all runs:",
        "",
        "| detector | sensor | precision | recall | F0.5 | false alarms/h |",
        "|---|---|---|---|---|---|",
    ]
    for det, sensors in doc["pooled"].items():
        for sensor, m in sensors.items():
            lines.append(
                f"| {det} | {sensor} | {m['precision']:.3f} | {m['recall']:.3f} | {m['f0_5']:.3f} | "
                f"{m['false_alarms_per_hour']:.2f} |"
            )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
