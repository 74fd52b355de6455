"""Calibrate the damper-command gain test (:mod:`suspscan.diagnosis.damper_gain`).

Healthy simulated drives of two passenger-car corners (genesis_coupe, the paper's Table I,
and mathworks_qcar), each with every real-car effect (``effects=("all",)``), every damper
controller, four roads (ISO 8608 A at 110 km/h, C at 60, D at 45, and bumps at 40 km/h)
and three output rates (100, 500 and 1000 Hz): 96 drives of 40 s, seeds 95000+ (disjoint
from training 100+/20000+/30000+, the held-out sets 50000+/63000+/71000+ and the other
calibrations 61000+/62000+/76000+/91000+/92000+). Each drive is written as an MCAP log by
the real writer with the damper command channel (the controller's command c_u in N s/m,
the config's ``[damper]`` defaults: a linear map, a 30 Hz actuator lag, as the simulator
has), read back and conditioned as ``analyze`` does, and fitted window by window.

The limit on |ln rho| is the largest healthy value over the decided windows times
``MARGIN``, and at least ln 1.2 (a 1.2x or 0.83x pair passes, as the car's gain test lets
1.2 and 0.8 pass). Written to ``suspscan/diagnosis/models/damper_gain.json`` (with the
design it holds for, which the package checks) and ``benchmarks/results/damper_gain_calibration.md``.

    python benchmarks/calibrate_damper_gain.py [--workers 1]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import subprocess
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from suspscan.config.vehicle import Vehicle, load_vehicle
from suspscan.diagnosis.corner import damper_signals
from suspscan.diagnosis.damper_gain import EXPLAINED_MIN, SCHEMA, damper_gain_fits, design
from suspscan.simulation.dampers import CONTROLLERS
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.roads import parse_road

VEHICLES = ("genesis_coupe", "mathworks_qcar")
ROADS = ("iso:A@110", "iso:C@60", "iso:D@45", "bumps@40")
RATES = (100.0, 500.0, 1000.0)
DURATION_S = 40.0
SEED0 = 95000
MARGIN = 1.5
LIMIT_MIN = math.log(1.2)
ROOT = Path(__file__).resolve().parent.parent
MODEL = ROOT / "suspscan" / "diagnosis" / "models" / "damper_gain.json"
RESULTS = ROOT / "benchmarks" / "results" / "damper_gain_calibration.md"
POINTS = ROOT / "benchmarks" / "results" / "damper_gain_calibration.json"


def with_command(vehicle: Vehicle) -> Vehicle:
    """``vehicle`` with suspscan's damper command channels named (N s/m, the defaults)."""
    channels = replace(
        vehicle.channels,
        damper_command="/suspension/damper_command.data",
        damper_command_column="damper_command",
    )
    return replace(vehicle, channels=channels)


def one_drive(case: tuple[int, str, str, str, float]) -> dict:
    """Simulate, write, read back and fit one healthy drive."""
    seed, name, road, controller, rate = case
    vehicle = with_command(load_vehicle(name))
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "drive.mcap"
        simulate_log(vehicle, parse_road(road), log, DURATION_S, rate, controller, seed=seed, effects=("all",))
        signals, damper, notes = damper_signals(log, vehicle)
    if damper is None:
        raise RuntimeError(f"seed {seed}: no damper command read back: {notes}")
    fits = damper_gain_fits(signals, damper.control, vehicle, math.inf)
    ln = np.abs(np.log(fits.ratio[fits.decided]))
    # Every window the fit explains, whatever its excitation: how the healthy ratio strays
    # as the body moves less (what EXCITATION_MIN was chosen by).
    fitted = (fits.explained >= EXPLAINED_MIN) & (fits.ratio > 0)
    return {
        "seed": seed,
        "vehicle": name,
        "road": road,
        "controller": controller,
        "rate_hz": rate,
        "windows": int(len(fits.time_s)),
        "decided": int(fits.decided.sum()),
        "max_abs_ln_ratio": float(ln.max()) if ln.size else None,
        "ratio_range": [float(fits.ratio[fits.decided].min()), float(fits.ratio[fits.decided].max())]
        if ln.size
        else None,
        "excitation_range": [float(fits.excitation.min()), float(fits.excitation.max())] if len(fits.time_s) else None,
        "explained_min": float(fits.explained.min()) if len(fits.time_s) else None,
        "points": [
            [float(e), float(r)] for e, r in zip(fits.excitation[fitted], np.log(fits.ratio[fitted]), strict=True)
        ],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    cases = [(SEED0 + i, *combo) for i, combo in enumerate(itertools.product(VEHICLES, ROADS, CONTROLLERS, RATES))]
    started = time.time()
    with ProcessPoolExecutor(args.workers) as pool:
        drives = list(pool.map(one_drive, cases))
    elapsed = time.time() - started
    worst = max(d["max_abs_ln_ratio"] or 0.0 for d in drives)
    limit = max(LIMIT_MIN, MARGIN * worst)
    decided = sum(d["decided"] for d in drives)
    # "-dirty" when the working tree differs from the commit: the calibration is then of uncommitted code.
    commit = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True, cwd=ROOT)
    doc = {
        "schema": SCHEMA,
        "design": design(),
        "limit": limit,
        "provenance": {
            "script": "benchmarks/calibrate_damper_gain.py",
            "commit": commit.stdout.strip(),
            "rule": f"max(ln 1.2, {MARGIN} x the largest healthy |ln rho| over decided windows)",
            "largest_healthy_abs_ln_ratio": worst,
            "drives": len(drives),
            "hours": len(drives) * DURATION_S / 3600,
            "decided_windows": decided,
            "seeds": [cases[0][0], cases[-1][0]],
            "vehicles": list(VEHICLES),
            "roads": list(ROADS),
            "controllers": list(CONTROLLERS),
            "rates_hz": list(RATES),
            "effects": ["all"],
        },
    }
    MODEL.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    POINTS.write_text(json.dumps({"provenance": doc["provenance"], "drives": drives}) + "\n", encoding="utf-8")
    lines = [
        "# Calibration of the damper-command gain test",
        "",
        f"`python benchmarks/calibrate_damper_gain.py --workers {args.workers}` at commit "
        f"{doc['provenance']['commit']}, {elapsed / 60:.1f} min; {len(drives)} healthy drives of {DURATION_S:g} s "
        f"({doc['provenance']['hours']:.2f} h), "
        f"every effect, seeds {cases[0][0]}-{cases[-1][0]}; {decided} decided windows of "
        f"{design()['window_s']:g} s.",
        "",
        f"Largest healthy |ln rho|: {worst:.4f} (rho {math.exp(-worst):.3f}-{math.exp(worst):.3f}); "
        f"limit {limit:.4f} (a pair ratio beyond {math.exp(limit):.3f} or below {math.exp(-limit):.3f} is a fault).",
        "",
        "| vehicle | road | controller | rate [Hz] | decided / windows | rho range | excitation range [m/s^2] "
        "| max abs ln rho |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for d in drives:
        rho = "-" if d["ratio_range"] is None else f"{d['ratio_range'][0]:.3f}-{d['ratio_range'][1]:.3f}"
        ex = "-" if d["excitation_range"] is None else f"{d['excitation_range'][0]:.3f}-{d['excitation_range'][1]:.3f}"
        worst_d = "-" if d["max_abs_ln_ratio"] is None else f"{d['max_abs_ln_ratio']:.4f}"
        lines.append(
            f"| {d['vehicle']} | {d['road']} | {d['controller']} | {d['rate_hz']:g} | {d['decided']} / {d['windows']} "
            f"| {rho} | {ex} | {worst_d} |"
        )
    RESULTS.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"limit {limit:.4f} from the largest healthy |ln rho| {worst:.4f} over {decided} windows; {elapsed:.0f} s")


if __name__ == "__main__":
    main()
