"""Calibrate the level test of every sensor layout other than the paper's pair.

Healthy simulated drives of every training vehicle (ISO 8608 A-E at 30-120 km/h and
bumps, every damper controller, body load 0.8-1.2, 30 s at 500 Hz, seeds
1000+), each measured by the default accelerometers and a ride-height sensor of
0.2 mm rms noise. For each layout and sensor, the peak over all drives and samples of
|judged residual| / excitation (:func:`suspscan.diagnosis.layout.judged_residuals`,
:func:`~suspscan.diagnosis.layout.excitation`), times :data:`MARGIN`, is the factor c_k
of the level test's limit c_k e_k(t). The seeds are disjoint from those of
``benchmarks/layouts_heldout.py`` (1-999); its roads, speeds and loads too, not its
controllers (the calibration covers every controller, as a workshop's cars may run any).

    python benchmarks/calibrate_layouts.py   # writes suspscan/diagnosis/models/layout_limits.json
"""

from __future__ import annotations

import itertools
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from suspscan.config.vehicle import load_vehicle
from suspscan.datatypes import OUTPUTS
from suspscan.diagnosis.layout import excitation, judged_residuals, layout_key, observer_settings, test_settings
from suspscan.evaluation.training import TRAINING_VEHICLES
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road

RATE = 500.0
DURATION_S = 30.0
MARGIN = 1.5
"""c_k = this x the calibration's healthy peak ratio: room for drives unlike the set's."""
DEFLECTION_NOISE_M = 2e-4
ROADS = ("iso:A@120", "iso:B@100", "iso:B@60", "iso:C@80", "iso:C@40", "iso:D@50", "iso:D@30", "iso:E@30", "bumps@30")
LOADS = (0.8, 1.0, 1.2)
CONTROLLERS = ("passive", "skyhook", "groundhook", "random")
LAYOUTS = [c for k in (1, 2, 3) for c in itertools.combinations(OUTPUTS, k) if "deflection" in c]
"""The layouts with an FIO of their own: those with a ride-height sensor."""
OUT = Path(__file__).resolve().parents[1] / "suspscan" / "diagnosis" / "models" / "layout_limits.json"


def healthy_outputs(vehicle_name: str, road: str, load: float, controller: str, seed: int) -> dict[str, np.ndarray]:
    """One healthy drive's measured outputs: the two accelerometers [m/s^2] and the
    ride height about static [m]."""
    vehicle = load_vehicle(vehicle_name)
    sim = simulate(vehicle, parse_road(road), DURATION_S, RATE, controller, sprung_mass_scale=load, seed=seed)
    rng = np.random.default_rng([seed, 7])
    deflection = sim.state[:, 0] + DEFLECTION_NOISE_M * rng.standard_normal(len(sim.time_s))
    return {"sprung": sim.measured[:, 0], "unsprung": sim.measured[:, 1], "deflection": deflection}


def drive_peaks(case: tuple[str, str, float, str, int]) -> dict[str, dict[str, float]]:
    """One healthy drive's peak |judged| / excitation per layout and sensor."""
    name, road, load, controller, seed = case
    y = healthy_outputs(name, road, load, controller, seed)
    vehicle = load_vehicle(name)
    out = {}
    for lay in LAYOUTS:
        signals = np.column_stack([y[o] for o in lay])
        ratio = np.abs(judged_residuals(vehicle, lay, signals, RATE)) / excitation(lay, signals, RATE)
        out[layout_key(lay)] = {o: float(np.nanmax(ratio[:, k])) for k, o in enumerate(lay)}
    return out


def main() -> None:
    grid = itertools.product(TRAINING_VEHICLES, ROADS, LOADS, CONTROLLERS)
    cases = [(*case, 1001 + i) for i, case in enumerate(grid)]
    with ProcessPoolExecutor(2) as pool:
        drives = list(pool.map(drive_peaks, cases, chunksize=4))
    peaks = {key: {o: max(d[key][o] for d in drives) for o in v} for key, v in drives[0].items()}
    seed = cases[-1][-1]
    settings = [observer_settings(load_vehicle(name)) for name in TRAINING_VEHICLES]
    assert all(x == settings[0] for x in settings), "the training vehicles' observers differ"
    doc = {
        "test": test_settings(),
        "observer": settings[0],
        "margin": MARGIN,
        "limits": {k: {o: round(MARGIN * p, 6) for o, p in v.items()} for k, v in peaks.items()},
        "healthy_peak_ratios": {k: {o: round(p, 6) for o, p in v.items()} for k, v in peaks.items()},
        "provenance": {
            "script": "benchmarks/calibrate_layouts.py",
            "vehicles": list(TRAINING_VEHICLES),
            "roads": list(ROADS),
            "loads": list(LOADS),
            "controllers": list(CONTROLLERS),
            "duration_s": DURATION_S,
            "rate_hz": RATE,
            "seeds": [1001, seed],
            "deflection_noise_m": DEFLECTION_NOISE_M,
            "drives": seed - 1000,
        },
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(json.dumps(doc["limits"], indent=1))


if __name__ == "__main__":
    main()
