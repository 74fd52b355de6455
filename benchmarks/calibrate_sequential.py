"""Calibrate the sequential test (:mod:`suspscan.diagnosis.sequential`) on healthy drives
and write ``suspscan/diagnosis/models/sequential_thresholds.json``.

The calibration drives are their own: seeds from 70000 (apart from training's 100+, the
held-out set's 20000 and 30000, the level test's 60000 and this test's benchmark 80000),
48 healthy drives of 225 s (3.0 h) over the built-in vehicles on ISO A-E and bumps at
their own speeds, four controllers, loads 0.8-1.2, noise 1-2x, random sags, crests and
braking, a mount tilt and in-spec static offsets (+-0.1 m/s^2 body, +-0.1 wheel). Each
is analysed by :func:`suspscan.diagnosis.corner.diagnose` and the test is run on its
``Diagnosis.judged``: first each window's healthy spread, then the threshold per sensor
and kind for ``TARGET_PER_H`` alarm episodes per hour (extrapolated along the fitted
exceedance tail, never below the healthy peak).

    python benchmarks/calibrate_sequential.py [--workers 2]
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import tempfile
from concurrent.futures import ProcessPoolExecutor
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.config.vehicle import builtin_vehicles, load_vehicle
from suspscan.datatypes import SENSORS
from suspscan.diagnosis.corner import diagnose
from suspscan.diagnosis.evaluator import load_model
from suspscan.diagnosis.sequential import (
    KINDS,
    RATE_HZ,
    SCHEMA,
    WINDOWS_S,
    Templates,
    calibration_path,
    fault_templates,
    healthy_scales,
    segment_estimates,
    threshold_for_rate,
)
from suspscan.diagnosis.types import Diagnosis
from suspscan.evaluation.training import Scenario, random_drive_events, write_scenario_log
from suspscan.model.observer import design_for_vehicle

TARGET_PER_H = 0.02  # alarm episodes per hour per sensor and kind
SEED0 = 70000
DRIVE_S = 225.0
CALIBRATION_ROADS = ("iso:A@80", "iso:B@65", "iso:C@50", "iso:D@35", "iso:E@20", "bumps@25", "iso:C@70", "iso:B@100")
CONTROLLERS = ("passive", "skyhook", "groundhook", "random")


def healthy_scenarios(seed0: int, roads: tuple[str, ...], repeats: int, duration_s: float) -> list[Scenario]:
    """Healthy drives: every vehicle on every road ``repeats`` times, from seed ``seed0``."""
    out = []
    for vehicle, road, _ in itertools.product(builtin_vehicles(), roads, range(repeats)):
        i = len(out)
        rng = np.random.default_rng([seed0, i])
        out.append(
            Scenario(
                vehicle,
                road + random_drive_events(rng, duration_s),
                CONTROLLERS[i % 4],
                (0.8, 1.0, 1.2)[i % 3],
                1.0 + (i % 3) * 0.5,
                (),
                seed=seed0 + i,
                duration_s=duration_s,
                offsets=(float(rng.uniform(-0.1, 0.1)), float(rng.uniform(-0.1, 0.1))),
                tilt_deg=(float(rng.uniform(0, 0.7)), 0.0),
                start_s=20.0,
                case="healthy",
            )
        )
    return out


@cache
def templates_for(vehicle: str, sample_rate: float) -> Templates:
    v = load_vehicle(vehicle)
    fio, _, _ = design_for_vehicle(v)
    dc = np.diag(fio.sensor_bias_dc_gain())
    pipeline = load_model().pipeline.for_design((dc[0], dc[1]), fio.eigenvalues)
    return fault_templates(fio, pipeline, sample_rate)


def diagnose_scenario(s: Scenario) -> Diagnosis:
    """The scenario written as a CSV log and diagnosed by the product."""
    vehicle = load_vehicle(s.vehicle)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "run.csv"
        write_scenario_log(s, vehicle, path)
        return diagnose(path, vehicle)


def analysed(s: Scenario) -> dict[str, Any]:
    """The scenario through the real pipeline: its diagnosis's judged residuals from the
    warm-up on at the test's rate, and the diagnosis itself for the caller's use."""
    d = diagnose_scenario(s)
    fs = d.signals.sample_rate
    q = max(1, int(round(fs / RATE_HZ)))
    (start, stop), warmup = d.signals.segments[0], d.warmups_s[0]
    xs = [d.judged[start + int(round(warmup[k] * fs)) : stop : q, k] for k in range(2)]
    return {"scenario": s, "fs": fs, "x": xs, "diagnosis": d}


def drive_estimates(run: dict[str, Any]) -> list[dict[str, np.ndarray]]:
    s = run["scenario"]
    tpl = templates_for(s.vehicle, run["fs"])
    return [segment_estimates(run["x"][k], tpl, k) for k in range(2)]


def _light(s: Scenario) -> dict[str, Any]:
    run = analysed(s)
    del run["diagnosis"]  # not picklable cheaply; the judged residuals are enough here
    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    runs = healthy_scenarios(SEED0, CALIBRATION_ROADS, 2, DRIVE_S)
    with ProcessPoolExecutor(args.workers) as executor:
        done = list(executor.map(_light, runs, chunksize=2))
    hours = sum(len(r["x"][0]) for r in done) / RATE_HZ / 3600  # tested time, after the warm-ups
    estimates = [drive_estimates(r) for r in done]
    sensors: dict[str, Any] = {}
    for k, sensor in enumerate(SENSORS):
        sensors[sensor] = {}
        for kind in KINDS:
            est = [e[k][kind] for e in estimates]
            scale = healthy_scales(est)
            stats = [np.nanmax((e / scale[:, None]) ** 2 / 2, axis=0, initial=0.0) for e in est]
            fit = threshold_for_rate(stats, hours, TARGET_PER_H)
            sensors[sensor][kind] = {"scale": [float(v) for v in scale]} | fit
            print(sensor, kind, f"h={fit['threshold']:.2f} (extrapolated {fit['extrapolated']:.2f}, "
                  f"peak {fit['healthy_peak']:.2f})")  # fmt: skip
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    doc = {
        "schema": SCHEMA,
        "rate_hz": RATE_HZ,
        "windows_s": list(WINDOWS_S),
        "target_per_h": TARGET_PER_H,
        "sensors": sensors,
        "provenance": {
            "script": "benchmarks/calibrate_sequential.py",
            "commit": commit,
            "healthy_hours": hours,
            "units": "scale: m/s^2 (step) and m/s^2/s (ramp) per window; threshold: max_L z_L^2/2 [-]",
            "scenarios": [s.to_dict() for s in runs],
        },
    }
    calibration_path().write_text(json.dumps(doc, indent=1) + "\n")
    print(f"{hours:.2f} h of healthy drives -> {calibration_path()}")


if __name__ == "__main__":
    main()
