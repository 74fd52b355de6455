"""Calibrate the level test of every sensor layout other than the paper's pair.

Healthy simulated drives of every training vehicle (ISO 8608 A-E at 15-120 km/h and
bumps at 10 and 30 km/h, every damper controller, body load 0.8-1.2 in turn, 60 s at
500 Hz, seeds 1001+: 132 drives, 2.2 h), each
measured by the default accelerometers and a ride-height sensor of 0.2 mm rms noise.
For each layout, sensor and window of :data:`~suspscan.diagnosis.layout.WINDOWS_S`, the
judged residual |r_W,k(t)| (:func:`suspscan.diagnosis.layout.judged_residuals`) of every
drive and sample is set against the excitation e_k(t)
(:func:`~suspscan.diagnosis.layout.excitation`), and the affine envelope a + b e that
covers every healthy point with the least mean over the calibration's samples is found by
a linear programme (a, b >= 0): the limit follows the road's excitation, the adaptive
threshold of the paper's reference [21] fitted from data. The run-time limit is a
margin times it: leave one road out, the largest ratio by which a road's healthy points
pass the envelope fitted on the other eight (how far the fit misses a road it has not
seen, as the held-out roads are), at least :data:`~suspscan.diagnosis.layout.MARGIN_MIN`.
Only the upper envelope of each drive's points enters the programme: each drive's samples
are sorted by e into :data:`BINS` runs, each giving (least e, largest |r|), a point the limit must cover if every
sample of the run is.

The seeds are disjoint from those of ``benchmarks/layouts_heldout.py`` (1-999); its roads,
speeds and loads too, not its controllers (the calibration covers every controller, as a
workshop's cars may run any). The held-out drives play no part here.

    python benchmarks/calibrate_layouts.py [--workers 2]   # writes suspscan/diagnosis/models/layout_limits.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy.optimize import linprog

from suspscan.config.vehicle import load_vehicle
from suspscan.datatypes import OUTPUTS
from suspscan.diagnosis.layout import (
    MARGIN_MIN,
    WINDOWS_S,
    excitation,
    judged_residuals,
    layout_key,
    observer_settings,
    test_settings,
)
from suspscan.evaluation.training import TRAINING_VEHICLES
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road

RATE = 500.0
DURATION_S = 60.0
DEFLECTION_NOISE_M = 2e-4
BINS = 40
ROADS = (
    "iso:A@120", "iso:B@100", "iso:B@60", "iso:C@80", "iso:C@40", "iso:D@50", "iso:D@30", "iso:E@30", "iso:E@15",
    "bumps@30", "bumps@10",
)  # fmt: skip
"""Town speeds too: with roads at 30 km/h and above only, the held-out drives of the bus
on ISO E and bumps at 20 km/h passed the limits (1-3 false alarms in 5 h per layout)."""
LOADS = (0.8, 1.0, 1.2)
CONTROLLERS = ("passive", "skyhook", "groundhook", "random")
LAYOUTS = [c for k in (1, 2, 3) for c in itertools.combinations(OUTPUTS, k) if "deflection" in c]
"""The layouts with an FIO of their own: those with a ride-height sensor."""
OUT = Path(__file__).resolve().parents[1] / "suspscan" / "diagnosis" / "models" / "layout_limits.json"

Points = dict[str, dict[str, dict[str, dict[str, list[float] | float]]]]


def healthy_outputs(vehicle_name: str, road: str, load: float, controller: str, seed: int) -> dict[str, np.ndarray]:
    """One healthy drive's measured outputs: the two accelerometers [m/s^2] and the
    ride height about static [m]."""
    vehicle = load_vehicle(vehicle_name)
    sim = simulate(vehicle, parse_road(road), DURATION_S, RATE, controller, sprung_mass_scale=load, seed=seed)
    rng = np.random.default_rng([seed, 7])
    deflection = sim.state[:, 0] + DEFLECTION_NOISE_M * rng.standard_normal(len(sim.time_s))
    return {"sprung": sim.measured[:, 0], "unsprung": sim.measured[:, 1], "deflection": deflection}


def envelope_points(e: np.ndarray, r: np.ndarray) -> tuple[list[float], list[float]]:
    """(least e, largest |r|) of each of :data:`BINS` runs of the samples sorted by e."""
    ok = np.isfinite(r)
    order = np.argsort(e[ok])
    es, rs = e[ok][order], np.abs(r[ok][order])
    runs = [x for x in np.array_split(np.arange(len(es)), BINS) if len(x)]
    return [float(es[x[0]]) for x in runs], [float(rs[x].max()) for x in runs]


def drive_points(case: tuple[str, str, float, str, int]) -> Points:
    """One healthy drive's envelope points, peak |r| and sum and count of e over the
    judged samples, per layout, sensor and window."""
    name, road, load, controller, seed = case
    y = healthy_outputs(name, road, load, controller, seed)
    vehicle = load_vehicle(name)
    out: Points = {}
    for lay in LAYOUTS:
        signals = np.column_stack([y[o] for o in lay])
        judged = judged_residuals(vehicle, lay, signals, RATE)
        e = excitation(lay, signals, RATE)
        out[layout_key(lay)] = {}
        for k, o in enumerate(lay):
            out[layout_key(lay)][o] = {}
            for j, w in enumerate(WINDOWS_S):
                r = judged[j, :, k]
                es, rs = envelope_points(e[:, k], r)
                ok = np.isfinite(r)
                out[layout_key(lay)][o][f"{w:g}"] = {
                    "e": es,
                    "r": rs,
                    "peak": float(np.abs(r[ok]).max()),
                    "e_sum": float(e[ok, k].sum()),
                    "n": int(ok.sum()),
                }
    return out


def fit(e: np.ndarray, r: np.ndarray, e_mean: float) -> tuple[float, float]:
    """The affine envelope a + b e >= r of least mean a + b e_mean, a, b >= 0. [units of r, -]"""
    res = linprog([1.0, e_mean], A_ub=-np.column_stack([np.ones_like(e), e]), b_ub=-r, bounds=[(0, None)] * 2)
    if not res.success:
        raise RuntimeError(res.message)
    a, b = res.x
    # linprog meets its constraints to a tolerance: lift a to cover every point exactly.
    return float(a + max(0.0, float(np.max(r - a - b * e)))), float(b)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    began = time.time()
    # Every vehicle, road and controller; the load cycling over them (132 drives, 2.2 h).
    grid = itertools.product(TRAINING_VEHICLES, ROADS, CONTROLLERS)
    cases = [(v, road, LOADS[i % len(LOADS)], c, 1001 + i) for i, (v, road, c) in enumerate(grid)]
    with ProcessPoolExecutor(args.workers) as pool:
        drives = list(pool.map(drive_points, cases, chunksize=4))
    limits: dict = {}
    peaks: dict = {}
    for lay in LAYOUTS:
        key = layout_key(lay)
        limits[key], peaks[key] = {}, {}
        for o in lay:
            limits[key][o], peaks[key][o] = {}, {}
            for w in (f"{w:g}" for w in WINDOWS_S):
                cells = [d[key][o][w] for d in drives]
                e = np.concatenate([c["e"] for c in cells])
                r = np.concatenate([c["r"] for c in cells])
                road_of = np.concatenate([[case[1]] * len(c["e"]) for c, case in zip(cells, cases, strict=True)])
                e_mean = sum(c["e_sum"] for c in cells) / sum(c["n"] for c in cells)
                a, b = fit(e, r, e_mean)
                # Leave one road out: how far a fit without a road misses that road's points.
                missed = {}
                for road in ROADS:
                    out = road_of == road
                    a_o, b_o = fit(e[~out], r[~out], e_mean)
                    missed[road] = round(float(np.max(r[out] / (a_o + b_o * e[out]))), 4)
                margin = max(MARGIN_MIN, *missed.values())
                limits[key][o][w] = {
                    "a": round(a, 7),
                    "b": round(b, 6),
                    "margin": round(margin, 4),
                    "mean_excitation": round(e_mean, 6),
                    "left_out_road_ratio": missed,
                }
                by_road = {
                    road: round(max(c["peak"] for c, case in zip(cells, cases, strict=True) if case[1] == road), 6)
                    for road in ROADS
                }
                peaks[key][o][w] = {"max": round(max(c["peak"] for c in cells), 6), "by_road": by_road}
    settings = [observer_settings(load_vehicle(name)) for name in TRAINING_VEHICLES]
    assert all(x == settings[0] for x in settings), "the training vehicles' observers differ"
    doc = {
        "test": test_settings(),
        "observer": settings[0],
        "limits": limits,
        "healthy_peaks": peaks,
        "units": "a and the peaks in m/s^2 (accelerometers) or m (ride height); b dimensionless",
        "provenance": {
            "script": "benchmarks/calibrate_layouts.py",
            "command": f"python benchmarks/calibrate_layouts.py --workers {args.workers}",
            "wall_s": round(time.time() - began, 1),
            "fit": "least mean a + b e covering every healthy (e, |r|) point, a, b >= 0 (scipy linprog, HiGHS)",
            "vehicles": list(TRAINING_VEHICLES),
            "roads": list(ROADS),
            "loads": list(LOADS),
            "controllers": list(CONTROLLERS),
            "duration_s": DURATION_S,
            "rate_hz": RATE,
            "seeds": [cases[0][-1], cases[-1][-1]],
            "deflection_noise_m": DEFLECTION_NOISE_M,
            "drives": len(cases),
        },
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(json.dumps(doc["limits"], indent=1))


if __name__ == "__main__":
    main()
