"""The integrity checks on a lone accelerometer (issue 28): false alarms over healthy drives.

A corner that carries one accelerometer alone (a body sensor, as a data logger's IMU
carries it, or a wheel sensor) gets no FIO of its own
(:data:`suspscan.diagnosis.layout.LONE_ACCELEROMETER`): only the verdict's integrity
detectors judge it (flat line, full scale, dropout, rate of change, noise, spikes; the
registry :data:`~suspscan.diagnosis.verdict.VERDICT_DETECTORS`). Healthy quarter-car
drives of the three training vehicles on ISO 8608 A-E at 30-130 km/h and speed bumps
(every other one accelerating and braking), every damper controller, at 100, 500 and
1000 Hz, each with every real-car effect of :mod:`suspscan.simulation.effects` at its
default (``all``). Each drive is written as an MCAP log with the real writer and analysed
from the file by :func:`suspscan.api.analyze` twice, once for a config whose only fitted
sensor is the body accelerometer and once for the wheel's, as ``analyze`` runs it.

A false alarm is a drive whose lone sensor the verdict put at fault; per detector, the
drives it flagged and its flagged intervals. Rates with the 95 % Poisson upper bound
(:func:`suspscan.diagnosis.metrics.false_alarm_upper_bound`). Seeds 71000+, disjoint from
every other benchmark's.

Writes ``benchmarks/results/layouts_integrity.json``.

    python benchmarks/layouts_integrity.py [--hours 5] [--workers 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from suspscan import api
from suspscan.config.vehicle import load_vehicle
from suspscan.datatypes import SENSORS
from suspscan.diagnosis.metrics import false_alarm_upper_bound
from suspscan.evaluation.training import TRAINING_VEHICLES
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.roads import parse_road

OUT = Path(__file__).resolve().parent / "results" / "layouts_integrity.json"
ROADS = ("iso:A", "iso:B", "iso:C", "iso:D", "iso:E", "bumps")
SPEEDS_KMH = (30, 50, 70, 90, 110, 130)
RATES = (100.0, 500.0, 1000.0)
CONTROLLERS = ("passive", "skyhook", "groundhook", "random")
MANOEUVRES = "+accelerate:1.5@4-14+brake:2.5@18-24"
DURATION_S = 60.0
FIRST_SEED = 71000


def jobs(drives: int) -> list[dict[str, Any]]:
    """Every road, speed and rate in turn; vehicle, controller and manoeuvres drawn per drive."""
    rng = np.random.default_rng(FIRST_SEED)
    cells = [(r, v, f) for r in ROADS for v in SPEEDS_KMH for f in RATES]
    out = []
    for k in range(drives):
        road, kmh, rate = cells[k % len(cells)]
        spec = f"{road}@{min(kmh, 60) if road == 'bumps' else kmh}" + (MANOEUVRES if rng.random() < 0.5 else "")
        out.append(
            {
                "vehicle": TRAINING_VEHICLES[rng.integers(len(TRAINING_VEHICLES))],
                "road": spec,
                "rate": rate,
                "controller": CONTROLLERS[rng.integers(len(CONTROLLERS))],
                "seed": FIRST_SEED + k,
            }
        )
    return out


def one(job: dict[str, Any]) -> dict[str, Any]:
    """One healthy drive: per lone sensor, its status and each detector's intervals [s]."""
    vehicle = load_vehicle(job["vehicle"])
    out: dict[str, Any] = {"job": job}
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "drive.mcap"
        simulate_log(
            vehicle, parse_road(job["road"]), log, DURATION_S, job["rate"], job["controller"], [],
            seed=job["seed"], effects=("all",),
        )  # fmt: skip
        for sensor in SENSORS:
            # The same log read by a config that fits this accelerometer alone.
            cd = api.analyze(log, dataclasses.replace(vehicle, fitted=(sensor,)))
            check = cd.alone[f"rig.{sensor}"]
            out[sensor] = {
                "status": cd.status("rig", sensor),
                "observer": check.observer is not None,
                "intervals": {n: [[float(a), float(b)] for a, b in spans] for n, spans in check.intervals.items()},
                "duration_s": float(check.time_s[-1] - check.time_s[0]) if len(check.time_s) else 0.0,
            }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=5.0)
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    began = time.time()
    todo = jobs(int(np.ceil(args.hours * 3600 / DURATION_S)))
    with ProcessPoolExecutor(args.workers) as pool:
        runs = list(pool.map(one, todo))
    doc: dict[str, Any] = {
        "command": f"python benchmarks/layouts_integrity.py --hours {args.hours:g} --workers {args.workers}",
        "machine": platform.platform(),
        "wall_s": round(time.time() - began, 1),
        "drives": len(runs),
        "drive_s": DURATION_S,
        "rates_hz": list(RATES),
        "roads": list(ROADS),
        "speeds_kmh": list(SPEEDS_KMH),
        "controllers": list(CONTROLLERS),
        "vehicles": list(TRAINING_VEHICLES),
        "effects": "all",
        "false_alarm": "a healthy drive whose lone sensor the verdict put at fault",
        "sensors": {},
    }
    for sensor in SENSORS:
        hours = sum(r[sensor]["duration_s"] for r in runs) / 3600
        alarms = [r for r in runs if r[sensor]["status"] == "fault"]
        names = sorted({n for r in runs for n in r[sensor]["intervals"]})
        per_detector = {}
        for n in names:
            drives = [r for r in runs if r[sensor]["intervals"].get(n)]
            per_detector[n] = {
                "drives_flagged": len(drives),
                "intervals": sum(len(r[sensor]["intervals"][n]) for r in runs),
                "drives_per_h_upper_95": round(false_alarm_upper_bound(len(drives), hours), 3),
                "by_rate_hz": {f"{f:g}": sum(1 for r in drives if r["job"]["rate"] == f) for f in RATES},
                "by_road": {x: sum(1 for r in drives if r["job"]["road"].startswith(x + "@")) for x in ROADS},
            }
        doc["sensors"][sensor] = {
            "healthy_hours": round(hours, 3),
            "with_observer": sum(r[sensor]["observer"] for r in runs),
            "false_alarms": len(alarms),
            "per_h": round(len(alarms) / hours, 3),
            "per_h_upper_95": round(false_alarm_upper_bound(len(alarms), hours), 3),
            "detectors": per_detector,
            "alarm_drives": [r["job"] | {"by": [n for n, s in r[sensor]["intervals"].items() if s]} for r in alarms],
        }
    OUT.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(
        json.dumps(
            {s: {k: v for k, v in d.items() if k != "alarm_drives"} for s, d in doc["sensors"].items()}, indent=1
        )
    )


if __name__ == "__main__":
    main()
