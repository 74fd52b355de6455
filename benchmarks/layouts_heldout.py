"""Held-out benchmark of the layouts besides the paper's pair (issue 28): the level test
of each layout's own FIO on healthy drives and on biases.

Drives disjoint from the calibration (``benchmarks/calibrate_layouts.py``): seeds 1-999
(the calibration's are 1001+), speeds and loads it did not use (loads 0.9 and 1.1, ISO
8608 A-E at other speeds, bumps at 20 km/h), groundhook and random damper control (the
calibration covers every controller), 60 s at 500 Hz, every training vehicle. Each healthy drive is judged by every
layout at once (the same drive measured by all three sensors), so the healthy hours
count per layout. Biases: 0.5 m/s^2 on each accelerometer and 5 mm on the ride height,
both signs, from t = 30 s, on drives of their own seeds; found when the sensor's level
test flags within 10 s of the onset, on the right sensor, with no flag on another sensor
of the layout before it.

The level test runs as the product runs it (:func:`suspscan.diagnosis.layout.judged_residuals`
and the limit c_k e_k(t) of the committed calibration), on the simulator's arrays; the
integrity checks and the log readers are not part of this benchmark.

    python benchmarks/layouts_heldout.py [--hours 5] [--seeds 20] [--workers 2]
    python benchmarks/layouts_heldout.py --hours 0 --deflection-bias 0.02 \
        --out benchmarks/results/layouts_bias_20mm.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy.stats import chi2

from suspscan.config.vehicle import load_vehicle
from suspscan.datatypes import OUTPUTS
from suspscan.diagnosis.layout import excitation, judged_residuals, layout_key, layout_limits
from suspscan.evaluation.training import TRAINING_VEHICLES
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road

RATE = 500.0
DURATION_S = 60.0
ONSET_S = 30.0
WINDOW_S = 10.0
DEFLECTION_NOISE_M = 2e-4
ROADS = ("iso:A@90", "iso:B@70", "iso:B@120", "iso:C@50", "iso:C@100", "iso:D@40", "iso:D@60", "iso:E@20", "bumps@20")
LOADS = (0.9, 1.1)
CONTROLLERS = ("groundhook", "random")
LAYOUTS = [c for k in (1, 2, 3) for c in itertools.combinations(OUTPUTS, k) if "deflection" in c]
BIAS = {"sprung": 0.5, "unsprung": 0.5, "deflection": 0.005}
OUT = Path(__file__).resolve().parent / "results" / "layouts_heldout.json"


def drive(vehicle_name: str, road: str, load: float, controller: str, seed: int) -> dict[str, np.ndarray]:
    vehicle = load_vehicle(vehicle_name)
    sim = simulate(vehicle, parse_road(road), DURATION_S, RATE, controller, sprung_mass_scale=load, seed=seed)
    noise = DEFLECTION_NOISE_M * np.random.default_rng([seed, 7]).standard_normal(len(sim.time_s))
    return {"sprung": sim.measured[:, 0], "unsprung": sim.measured[:, 1], "deflection": sim.state[:, 0] + noise}


def flags(vehicle_name: str, layout: tuple[str, ...], y: dict[str, np.ndarray]) -> np.ndarray:
    """The level test's flags (N, p) of one layout on one drive."""
    vehicle = load_vehicle(vehicle_name)
    signals = np.column_stack([y[o] for o in layout])
    judged = judged_residuals(vehicle, layout, signals, RATE)
    slopes = np.array([layout_limits()["limits"][layout_key(layout)][o] for o in layout])
    return np.nan_to_num(np.abs(judged)) > slopes * excitation(layout, signals, RATE)


def healthy_case(case: tuple[str, str, float, str, int]) -> dict[str, dict[str, int]]:
    """Per layout and sensor: the false alarms of one drive, each run of flags one."""
    name, road, load, controller, seed = case
    y = drive(name, road, load, controller, seed)
    out = {}
    for layout in LAYOUTS:
        f = flags(name, layout, y)
        rising = np.diff(f.astype(np.int8), axis=0, prepend=0) == 1
        out[layout_key(layout)] = {o: int(rising[:, k].sum()) for k, o in enumerate(layout)}
    return out


def fault_case(case: tuple[str, str, float, str, int, str, float]) -> dict[str, dict[str, float | None]]:
    """Per layout holding ``sensor``: the delay of its flag after the onset [s] (None: not
    within the window, or another sensor flagged first)."""
    name, road, load, controller, seed, sensor, size = case
    y = drive(name, road, load, controller, seed)
    start = int(ONSET_S * RATE)
    y[sensor] = y[sensor].copy()
    y[sensor][start:] += size
    out = {}
    for layout in (lay for lay in LAYOUTS if sensor in lay):
        f = flags(name, layout, y)
        first = [np.flatnonzero(f[start:, k])[:1] for k in range(len(layout))]
        mine = first[layout.index(sensor)]
        delay = float(mine[0] / RATE) if len(mine) else None
        others = [x for k, x in enumerate(first) if layout[k] != sensor and len(x)]
        earlier = any(delay is None or x[0] / RATE < delay for x in others)
        before = bool(f[:start].any())
        out[layout_key(layout)] = None if delay is None or delay > WINDOW_S or earlier or before else delay
    return out


def upper_95(k: int, hours: float) -> float:
    """The 95 % upper bound of a Poisson rate with k events in ``hours``. [1/h]"""
    return float(chi2.ppf(0.95, 2 * k + 2) / 2 / hours)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--hours", type=float, default=5.0)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--deflection-bias", type=float, default=BIAS["deflection"], help="[m]")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    BIAS["deflection"] = args.deflection_bias
    grid = list(itertools.product(TRAINING_VEHICLES, ROADS, LOADS, CONTROLLERS))
    n_healthy = int(np.ceil(args.hours * 3600 / DURATION_S))
    healthy = [(*grid[i % len(grid)], 1 + i) for i in range(n_healthy)]
    faults = [
        (*grid[(7 * i) % len(grid)], 500 + i + 100 * j, sensor, sign * BIAS[sensor])
        for j, sensor in enumerate(OUTPUTS)
        for i, sign in zip(range(args.seeds), itertools.cycle((1, -1)), strict=False)
    ]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        healthy_results = list(pool.map(healthy_case, healthy, chunksize=4))
        fault_results = list(pool.map(fault_case, faults, chunksize=2))
    hours = n_healthy * DURATION_S / 3600 or float("nan")  # --hours 0: biases only
    summary: dict[str, dict] = {}
    for layout in LAYOUTS:
        key = layout_key(layout)
        entry: dict[str, dict] = {}
        for o in layout:
            alarms = sum(r[key][o] for r in healthy_results)
            delays = [r[key] for r, c in zip(fault_results, faults, strict=True) if c[5] == o and key in r]
            found = [d for d in delays if d is not None]
            entry[o] = {
                "healthy_hours": round(hours, 2) if n_healthy else 0.0,
                "false_alarms": alarms,
                "false_alarms_per_hour_upper_95": round(upper_95(alarms, hours), 3) if n_healthy else None,
                "bias": BIAS[o],
                "runs": len(delays),
                "found_within_10_s": len(found),
                "found_share": round(len(found) / len(delays), 3) if delays else None,
                "delay_median_s": round(float(np.median(found)), 2) if found else None,
                "delay_p95_s": round(float(np.percentile(found, 95)), 2) if found else None,
            }
        summary[key] = entry
    doc = {
        "command": "python benchmarks/layouts_heldout.py "
        + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items()),
        "wall_s": round(time.perf_counter() - t0, 1),
        "drive_s": DURATION_S,
        "rate_hz": RATE,
        "roads": list(ROADS),
        "loads": list(LOADS),
        "controllers": list(CONTROLLERS),
        "vehicles": list(TRAINING_VEHICLES),
        "false_alarm_counting": "every run of flagged samples on a healthy drive is one false alarm",
        "calibration": {k: layout_limits()[k] for k in ("test", "observer", "limits", "provenance")},
        "layouts": summary,
    }
    args.out.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
