"""Held-out evaluation of the headline verdict, the FIO + SVM and both baselines.

Simulates :func:`suspscan.evaluation.training.heldout_scenarios`: 20.4 h of healthy drives that
start mid-drive, with vertical curves, braking through a mount tilt and in-spec offsets;
every fixture scenario over 20 seeds; the smallest biases; static offsets; 10 s rig runs;
and the noise sweep. None of it shares a profile, seed or vehicle-road-controller-load
combination with training. Each run is written as a labelled CSV log and analysed
whole (ingest, conditioning, FIO, SVM, limit checking, residual threshold), then scored
with :mod:`suspscan.diagnosis.metrics`. Writes ``benchmarks/results/heldout.json`` and
``heldout.md`` and prints the targets of issue 12 against the measured figures.

    python benchmarks/heldout.py [--model PATH] [--workers 2] [--only CASE]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.config.vehicle import load_vehicle
from suspscan.datatypes import SENSORS
from suspscan.diagnosis.corner import DETECTORS, diagnose
from suspscan.diagnosis.evaluator import load_model
from suspscan.diagnosis.metrics import pool
from suspscan.diagnosis.verdict import VERDICT_DETECTORS
from suspscan.evaluation.training import Scenario, heldout_scenarios, write_scenario_log

RESULTS = Path(__file__).parent / "results"


def one(args: tuple[int, Scenario, str, str | None]) -> dict[str, Any]:
    i, s, workdir, model = args
    vehicle = load_vehicle(s.vehicle)
    path = Path(workdir) / f"run{i:03d}.csv"
    write_scenario_log(s, vehicle, path)
    d = diagnose(path, vehicle, load_model(model))
    path.unlink()
    return {
        "scenario": s.to_dict(),
        "case": s.case,
        "duration_s": d.duration_s,
        "metrics": d.metrics,
        "status": {k: v.status for k, v in d.verdicts.items()},
        # Intervals per verdict detector: on a healthy run, each is a false alarm.
        "intervals": {
            k: {name: len(d.intervals.get(name, {}).get(k, [])) for name in VERDICT_DETECTORS} for k in SENSORS
        },
        "first_decided_s": {k: (v.decided[0][0] if v.decided else None) for k, v in d.verdicts.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=None)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--only", default=None, help="run only the cases whose name contains this")
    args = parser.parse_args()
    scenarios = [s for s in heldout_scenarios() if args.only is None or args.only in s.case]
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as workdir, ProcessPoolExecutor(args.workers) as executor:
        jobs = [(i, s, workdir, args.model) for i, s in enumerate(scenarios)]
        runs = []
        for n, run in enumerate(executor.map(one, jobs, chunksize=4), 1):
            runs.append(run)
            if n % 25 == 0 or n == len(jobs):
                print(f"{n}/{len(jobs)} runs, {time.perf_counter() - start:.0f} s", file=sys.stderr, flush=True)
    model = load_model(args.model)
    cases = sorted({r["case"] for r in runs})
    by_case = {c: {det: pool([r["metrics"][det] for r in runs if r["case"] == c]) for det in DETECTORS} for c in cases}
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    doc = {
        "commit": commit,
        "model": model.model_id,
        "model_sha256": model.sha256,
        "runs": len(runs),
        "hours": sum(r["duration_s"] for r in runs) / 3600,
        "wall_s": time.perf_counter() - start,
        "workers": args.workers,
        # Every run's healthy time counts for false alarms.
        "pooled": {det: pool([r["metrics"][det] for r in runs]) for det in DETECTORS},
        "by_case": by_case,
        "targets": targets(runs),
        "per_run": runs,
    }
    RESULTS.mkdir(exist_ok=True)
    name = "heldout" if args.only is None else "heldout_partial"
    (RESULTS / f"{name}.json").write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    (RESULTS / f"{name}.md").write_text(markdown(doc))
    print(markdown(doc))


def _delays(runs: list[dict[str, Any]], case: str, sensor: str) -> list[float]:
    return [d for r in runs if r["case"] == case for d in r["metrics"]["verdict"][sensor]["delays_s"]]


def _faults(runs: list[dict[str, Any]], case: str, sensor: str) -> int:
    return sum(r["metrics"]["verdict"][sensor]["faults"] for r in runs if r["case"] == case)


def targets(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Issue 12's targets, each with the measured figure and whether it is met."""
    out = []

    def add(target: str, measured: str, met: bool | None) -> None:
        out.append({"target": target, "measured": measured, "met": bool(met)})

    verdict = pool([r["metrics"]["verdict"] for r in runs])
    drives = pool([r["metrics"]["verdict"] for r in runs if r["case"] == "healthy drive"])
    for sensor in SENSORS:
        m = verdict[sensor]
        add(
            f"0 false alarms in >= 20 h healthy, 95 % bound <= 0.15/h ({sensor})",
            f"{m['false_alarms']} in {m['healthy_hours']:.1f} h of all runs' healthy time "
            f"({drives[sensor]['false_alarms']} in the {drives[sensor]['healthy_hours']:.1f} h of healthy drives); "
            f"bound {m['false_alarms_per_hour_upper_95']:.3f}/h",
            m["healthy_hours"] >= 20 and m["false_alarms"] == 0 and m["false_alarms_per_hour_upper_95"] <= 0.15,
        )
    bias_cases = [c for c in sorted({r["case"] for r in runs}) if "bias" in c and c.startswith("fig")]
    for sensor, (median_target, p95_target) in (("sprung", (1.0, 2.0)), ("unsprung", (2.5, 4.0))):
        delays = [d for c in bias_cases for d in _delays(runs, c, sensor)]
        faults = sum(_faults(runs, c, sensor) for c in bias_cases)
        if faults:
            med, p95 = (np.median(delays), np.percentile(delays, 95)) if delays else (np.inf, np.inf)
            add(
                f"0.5 m/s^2 bias, {sensor}: median delay <= {median_target} s, p95 <= {p95_target} s",
                f"median {med:.2f} s, p95 {p95:.2f} s, detected {len(delays)}/{faults} "
                f"(fixture scenarios {', '.join(bias_cases)}, 20 seeds each)",
                len(delays) == faults and med <= median_target and p95 <= p95_target,
            )
    for sensor, within in (("sprung", 3.0), ("unsprung", 6.0)):
        case = f"{sensor} bias 0.2"
        delays = _delays(runs, case, sensor)
        faults = _faults(runs, case, sensor)
        if faults:
            hit = sum(d <= within for d in delays)
            add(
                f"0.2 m/s^2 bias, {sensor}: >= 95 % found within {within:g} s",
                f"{hit}/{faults} ({hit / faults:.0%}); found at all {len(delays)}/{faults}",
                hit >= 0.95 * faults,
            )
    for sensor in SENSORS:
        rig = [r for r in runs if r["case"] == f"10 s rig, {sensor} bias 1 at 3 s"]
        if rig:
            decided = [r["first_decided_s"][s] for r in rig for s in SENSORS]
            late = [x for x in decided if x is None or x > 1.5]
            found = sum(r["status"][sensor] == "fault" for r in rig)
            add(
                f"10 s rig, {sensor} bias 1 m/s^2 at 3 s: both sensors decided from 1.5 s, bias found",
                f"{len(decided) - len(late)}/{len(decided)} sensor-runs decided by 1.5 s "
                f"(latest {max((x for x in decided if x is not None), default=float('nan')):.1f} s, "
                f"{sum(x is None for x in decided)} never); found {found}/{len(rig)}",
                not late and found == len(rig),
            )
        healthy = [r for r in runs if r["case"] == f"{sensor} offset 0.1 (healthy)"]
        faulty = [r for r in runs if r["case"] == f"{sensor} offset 0.25"]
        if healthy:
            ok = sum(r["status"]["sprung"] != "fault" and r["status"]["unsprung"] != "fault" for r in healthy)
            add(f"static offset +-0.1 on the {sensor} sensor is healthy", f"{ok}/{len(healthy)}", ok == len(healthy))
        if faulty:
            hit = sum(r["status"][sensor] == "fault" for r in faulty)
            add(f"static offset +-0.25 on the {sensor} sensor is a fault", f"{hit}/{len(faulty)}", hit == len(faulty))
    return out


def markdown(doc: dict[str, Any]) -> str:
    def f(v: Any) -> str:
        return "-" if v is None else f"{v:.2f}"

    lines = [
        f"# Held-out evaluation: {doc['runs']} simulated runs, {doc['hours']:.2f} h, model {doc['model']}",
        "",
        f"Produced by `python benchmarks/heldout.py` at commit {doc['commit']} in {doc['wall_s'] / 60:.0f} min on "
        f"{doc['workers']} workers. Delays are from fault onset to the first flagged interval.",
        "",
        "## Targets (issue 12), headline verdict",
        "",
        "| target | measured | met |",
        "|---|---|---|",
    ]
    for t in doc["targets"]:
        lines.append(f"| {t['target']} | {t['measured']} | {'yes' if t['met'] else 'no'} |")
    drives = [r for r in doc["per_run"] if r["case"] == "healthy drive"]
    hours = sum(r["duration_s"] for r in drives) / 3600
    lines += [
        "",
        f"## Intervals per verdict detector on the {len(drives)} healthy drives ({hours:.1f} h): each a false alarm",
        "",
        "| detector | sprung | unsprung |",
        "|---|---|---|",
    ]
    for name in VERDICT_DETECTORS:
        counts = [sum(r["intervals"][k][name] for r in drives) for k in SENSORS]
        lines.append(f"| {name} | {counts[0]} | {counts[1]} |")
    lines += [
        "",
        "## Per case",
        "",
        "| case | detector | sensor | detected | false alarms | isolation errors | delay median [s] "
        "| delay p95 [s] | delay max [s] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c, per in doc["by_case"].items():
        for det, sensors in per.items():
            for sensor, m in sensors.items():
                lines.append(
                    f"| {c} | {det} | {sensor} | {m['detected']}/{m['faults']} | {m['false_alarms']} | "
                    f"{m['isolation_errors']} | {f(m['delay_median_s'])} | {f(m['delay_p95_s'])} | "
                    f"{f(m['delay_max_s'])} |"
                )
    lines += [
        "",
        "## Pooled over all runs",
        "",
        "| detector | sensor | precision | recall | F0.5 | healthy hours | false alarms | per hour "
        "| 95 % bound [1/h] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for det, sensors in doc["pooled"].items():
        for sensor, m in sensors.items():
            lines.append(
                f"| {det} | {sensor} | {m['precision']:.3f} | {m['recall']:.3f} | {m['f0_5']:.3f} | "
                f"{m['healthy_hours']:.2f} | {m['false_alarms']} | {m['false_alarms_per_hour']:.2f} | "
                f"{m['false_alarms_per_hour_upper_95']:.3f} |"
            )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
