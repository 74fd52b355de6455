"""Dropout and flat-line tests against the channel's quantum (issue 27 §8, issue 28),
before (every run of equal samples a dropout, every flat window a flat line: the channel
taken for a float one, ``quanta`` None) and after (the runs judged at the quantum).

- The CANedge logs of ``tests/data/public/canedge``: the car's IMU (10 bit, 0.125 m/s^2,
  ~100 Hz) as a body sensor checked alone; the flagged intervals of the dropout,
  flat-line and noise tests and the runs of equal samples judged unlikely.
- Simulated body channels rounded to 0.125 m/s^2 at 100 Hz and 1 kHz over ``--seeds``
  seeds (ISO A at 30 km/h, 12 s): healthy, the fault library's dropouts
  (``sprung:dropout:0.3@4-10``, losses to -g of 50-200 ms), a loss (``sprung:loss@6-8``)
  and a logger holding its last value for 0.15 s at a random time in 3-10 s
  (``stuck``); per case the runs (seeds) with a dropout or flat-line interval, and
  those with a run of equal samples judged unlikely (the interval rule makes an
  interval only of recurring flags, so one hold may be flagged and still no interval).

Writes ``benchmarks/results/dropout_quantum.json``.

    python benchmarks/dropout_quantum.py [--seeds 24]
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.config.vehicle import STANDARD_GRAVITY, load_vehicle
from suspscan.datatypes import Channel
from suspscan.diagnosis.conditioning import Signals, condition
from suspscan.diagnosis.corner import DEFAULT_RULE
from suspscan.diagnosis.detectors import HOLD_MIN_S, HOLD_MIN_SAMPLES, repeat_runs, unlikely_runs
from suspscan.diagnosis.verdict import VERDICT_DETECTORS, prepare_verdict, verdict_context
from suspscan.formats.ingest import read_log
from suspscan.simulation.faults import fault_signal, parse_fault
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road
from suspscan.simulation.sensors import default_sensors

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
CANEDGE = ROOT / "tests" / "data" / "public" / "canedge"
IMU = "gnss_imu.AccelerationX"
LOGS = {
    "3BA199E2/00000164/00000001-60FE3F04.MF4": "canmod-gps.dbc",
    "3BA199E2/00000164/00000005-60FEB5A8.MF4": "canmod-gps.dbc",
    "2F6913DB/00000004/00000001.MF4": "gnss.dbc",
}
Q = 0.125  # [m/s^2]
DETECTORS = ("dropout", "flat_line", "noise")


def intervals(signals: Signals) -> dict[str, int]:
    """The body column's flagged intervals per detector, as a body sensor checked alone."""
    vehicle = load_vehicle("genesis_coupe")
    ranges = (vehicle.sprung_range, vehicle.sprung_range)
    limits = (vehicle.sprung_noise_limit, vehicle.sprung_noise_limit)
    context = verdict_context(signals, ranges, limits, vehicle.natural_frequencies_hz()[1], DEFAULT_RULE)
    checks = prepare_verdict(context)
    return {name: len(VERDICT_DETECTORS[name].detect(checks, 0)) for name in DETECTORS}


def runs(signals: Signals) -> dict[str, int]:
    """The body column's runs of equal samples the dropout test looks at (at least
    ``HOLD_MIN_S``) and those judged unlikely."""
    total = unlikely = 0
    shortest = max(HOLD_MIN_SAMPLES, math.ceil(HOLD_MIN_S * signals.sample_rate))
    for start, stop in signals.segments:
        x = signals.accel[start:stop, 0]
        a, b = repeat_runs(x, shortest)
        total += len(a)
        unlikely += int(unlikely_runs(x, a, b, signals.quanta[0], signals.sample_rate).sum())
    return {"runs": total, "unlikely": unlikely}


def before_after(signals: Signals) -> dict[str, Any]:
    old = replace(signals, quanta=(None, None))
    return {
        "before": {**intervals(old), **runs(old)},
        "after": {**intervals(signals), **runs(signals)},
    }


def canedge() -> dict[str, Any]:
    out = {}
    for name, dbc in LOGS.items():
        recording = read_log(CANEDGE / name, [IMU], dbc=[CANEDGE / "dbc" / dbc])
        imu = recording.channels[IMU]
        vehicle = load_vehicle("genesis_coupe")
        signals = condition(imu, imu, recording.first_ns, ranges=(vehicle.sprung_range, vehicle.sprung_range))
        out[name] = {"duration_s": round(signals.duration_s, 1), "quantum": signals.quanta[0], **before_after(signals)}
        print(name, out[name], flush=True)
    return out


def _signals(t: np.ndarray, x: np.ndarray) -> Signals:
    ch = Channel("body", "csv", np.round(t * 1e9).astype(np.int64), np.round(x / Q) * Q)
    r = 2 * STANDARD_GRAVITY
    return condition(ch, ch, 0, gravity="none", ranges=(r, r))


def simulated(seeds: int) -> dict[str, Any]:
    vehicle = load_vehicle("genesis_coupe")
    body, wheel = default_sensors(vehicle)
    sensors = (replace(body, bits=0), replace(wheel, bits=0))
    out: dict[str, Any] = {}
    for rate in (100.0, 1000.0):
        counts: dict[str, dict[str, dict[str, int]]] = {}
        for seed in range(seeds):
            sim = simulate(vehicle, parse_road("iso:A@30"), 12.0, rate, sensors=sensors, seed=seed)
            start = float(np.random.default_rng([seed, 7]).uniform(3.0, 10.0))
            cases = {
                "healthy": [],
                "dropout": ["sprung:dropout:0.3@4-10"],
                "loss": ["sprung:loss@6-8"],
                "hold_0.15s": [f"sprung:stuck@{start:.3f}-{start + 0.15:.3f}"],
            }
            for case, specs in cases.items():
                x, _ = fault_signal(sim.analog[:, 0], sim.time_s, [parse_fault(f) for f in specs],
                                    np.random.default_rng(seed))  # fmt: skip
                result = before_after(_signals(sim.time_s, x))
                mine = counts.setdefault(case, {"before": {}, "after": {}})
                for when in ("before", "after"):
                    for name in ("dropout", "flat_line"):
                        mine[when][name] = mine[when].get(name, 0) + int(result[when][name] > 0)
                    either = result[when]["dropout"] + result[when]["flat_line"] > 0
                    mine[when]["either"] = mine[when].get("either", 0) + int(either)
                    # A run judged unlikely, whether or not the interval rule made an interval of it.
                    mine[when]["a_run_flagged"] = mine[when].get("a_run_flagged", 0) + int(result[when]["unlikely"] > 0)
        out[f"{rate:g} Hz"] = {"seeds": seeds, "runs_with_an_interval": counts}
        print(rate, json.dumps(counts), flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=24)
    args = parser.parse_args()
    doc = {"canedge": canedge(), "simulated": simulated(args.seeds)}
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "dropout_quantum.json").write_text(json.dumps(doc, indent=2) + "\n")


if __name__ == "__main__":
    main()
