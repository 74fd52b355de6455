"""The noise test's road-following limit: calibrated on healthy drives with what a real
car adds, judged on held-out drives, with the noise it must still find.

The white reading of :func:`suspscan.diagnosis.detectors.noise_density` is the upper
half-band's power less what the lower half predicts for the road; its spread grows with
the road's own density in the band (``NoiseEstimate.road``). A window is flagged where
the reading exceeds hypot(limit, NOISE_ROAD_RATIO road). This script:

- simulates healthy quarter-car drives of every built-in rig config on ISO A-E at 30 to
  130 km/h (every other one accelerating and braking), at 100 Hz (where the whole band
  is read, and both limits follow the wheel's road excitation in the wheel-hop band,
  ``WHOLE_BAND_ROAD_RATIO``), 500 Hz and 1 kHz (the split band), cycling the
  controllers, with the effect ``texture`` (ISO 8608's slope to 20 cycles/m, through the
  tyre's contact patch on half the drives and unfiltered on the others) and, in turn,
  none or one of ``powertrain``, ``imbalance`` and ``mount``, or every effect (``all``);
- reads the body channel as :func:`suspscan.diagnosis.car.check_alone` does for a body
  sensor without a wheel sensor (both columns the body's; at 100 Hz its limit follows
  the road read on its own channel, ``ALONE_ROAD_RATIO``);
- on calibration drives: the smallest factor that leaves every healthy window
  unflagged, sqrt(max(white^2 - limit^2, 0)) / road at its largest, for each sensor
  and mode (the shipped factors are set above them);
- on held-out drives (other seeds, other speeds) the healthy windows flagged at
  the shipped factor, counted as alarm groups per hour with their 95 % upper bound, and
  on the same drives with white noise from 10 s (0.032 m/s^2/sqrt(Hz) on the body, 0.32
  and 0.13 on the wheel; at 100 Hz, 3 times the drive's own median healthy reading
  on each sensor, the body alone too) the runs flagged within 3 s;
- a figure: each healthy and noisy window's reading against the road's density at 500 Hz
  and 1 kHz, with the limit.

Writes ``benchmarks/results/noise_road.json`` and ``noise_road.png``.

    python benchmarks/calibrate_noise.py [--workers 2] [--drives 8]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from suspscan.config.vehicle import builtin_vehicles, load_vehicle
from suspscan.diagnosis.conditioning import Signals
from suspscan.diagnosis.detectors import ALONE_ROAD_RATIO, NOISE_ROAD_RATIO, WHOLE_BAND_ROAD_RATIO, noise_reading
from suspscan.simulation import roads
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road

RESULTS = Path(__file__).parent / "results"
EFFECTS = ("texture",)
EXTRA = ((), ("powertrain",), ("imbalance",), ("mount",), ("all",))
"""Besides texture, each drive has one of these (or none, or every effect), in turn."""
CLASSES = "ABCDE"
RATES = (100.0, 500.0, 1000.0)
CONTROLLERS = ("passive", "skyhook", "groundhook", "random")
CALIBRATION = {"speeds": (30, 55, 80, 105, 130), "first_seed": 61000}
HELD_OUT = {"speeds": (40, 65, 90, 115, 125), "first_seed": 62000}
DURATION_S = 30.0
CONTACT_LENGTHS_M = (roads.CONTACT_LENGTH_M, 0.0)
"""Half the drives' texture goes through the tyre's contact patch, half through none: an
independent simulator's roads (ISO 8608's slope to 10 cycles/m, no enveloping) lifted
healthy wheels' readings to 0.07-0.14 m/s^2/sqrt(Hz), so the limit must hold there too."""
MANOEUVRES = "+accelerate:1.5@4-14+brake:2.5@18-24"
"""Every other drive speeds up and brakes: the engine's rpm sweeps through its gears."""
ONSET_S = 10.0
WITHIN_S = 3.0
NOISE = {"body 0.032": (0, 0.032), "wheel 0.32": (1, 0.32), "wheel 0.13": (1, 0.13)}
"""Noise faults added from ONSET_S: (channel, density [m/s^2/sqrt(Hz)])."""
BAND_FACTOR = 3.0
"""Where the whole band is read (100 Hz), noise of this many times the drive's own
median healthy reading is added from ONSET_S too (issue 27's level there). [-]"""
WHOLE_BAND_NOISE = {"body 3x band": (0, False), "wheel 3x band": (1, False), "body alone 3x band": (0, True)}
"""The 100 Hz noise faults: (channel, read alone)."""


def _rig_configs() -> list[str]:
    return [name for name in builtin_vehicles() if _is_rig(name)]


def _is_rig(name: str) -> bool:
    try:
        load_vehicle(name)
    except Exception:  # a car config: the full car is not what this calibrates
        return False
    return True


def _drives(plan: dict, drives: int) -> list[tuple]:
    """(vehicle, road spec, rate, controller, seed, contact length, extra effects) of one
    set: every class, speed and rate, ``drives`` seeds each; the vehicle, controller,
    manoeuvres, contact length and extra effect drawn for each drive from the set's
    first seed, so that none of them goes with another."""
    vehicles = _rig_configs()
    rng = np.random.default_rng(plan["first_seed"])
    out = []
    for k, (cls, kmh, rate, _) in enumerate(itertools.product(CLASSES, plan["speeds"], RATES, range(drives))):
        road = f"iso:{cls}@{kmh}" + (MANOEUVRES if rng.random() < 0.5 else "")
        vehicle, controller = vehicles[rng.integers(len(vehicles))], CONTROLLERS[rng.integers(len(CONTROLLERS))]
        contact, extra = CONTACT_LENGTHS_M[rng.integers(2)], EXTRA[rng.integers(len(EXTRA))]
        out.append((vehicle, road, rate, controller, plan["first_seed"] + k, contact, extra))
    return out


def _windows(job: tuple) -> dict:
    """One drive: the noise test's readings, road densities and limits per window,
    healthy and with each noise fault from ONSET_S."""
    name, road, rate, controller, seed, contact, extra = job
    # The bounding case of a tyre that envelopes nothing (the texture effect's contact
    # length, a module constant of the roads, set for this worker's drive).
    roads.CONTACT_LENGTH_M = contact
    vehicle = load_vehicle(name)
    drive = parse_road(road)
    sim = simulate(vehicle, drive, DURATION_S, rate, controller=controller, seed=seed, effects=EFFECTS + tuple(extra))
    t, n = sim.time_s, len(sim.time_s)
    hop = vehicle.natural_frequencies_hz()[1]
    limits = (vehicle.sprung_noise_limit, vehicle.unsprung_noise_limit)
    rng = np.random.default_rng(seed + 10**6)

    def read(accel: np.ndarray, alone: bool = False) -> tuple:
        if alone:  # the body's channel in both columns, as check_alone reads a body sensor alone
            accel = np.column_stack([accel[:, 0], accel[:, 0]])
        signals = Signals(t, accel, np.ones(n, bool), np.zeros((n, 2), bool), rate, [(0, n)], {})
        r = noise_reading(signals, hop, (limits[0], limits[0]) if alone else limits, alone=alone)
        e = r.estimate
        return e.time_s, e.density, e.road, np.column_stack([r.limit(0), r.limit(1)]), r

    def run(alone: bool) -> dict:
        time_s, white, road, limit, reading = read(sim.measured, alone)
        return {
            "job": list(job),
            "whole_band": reading.estimate.whole_band,
            "limits": list(reading.limits),  # the whole-band ones where they apply
            "time_s": time_s.tolist(),
            "white": white.tolist(),
            "road": road.tolist(),
            "limit": limit.tolist(),
        }

    def fault(k: int, density: float, alone: bool = False) -> dict:
        noisy = sim.measured.copy()
        # A white-noise density d is a standard deviation d sqrt(fs / 2) at the rate fs.
        noisy[t >= ONSET_S, k] += density * math.sqrt(rate / 2) * rng.standard_normal(int((t >= ONSET_S).sum()))
        ft, fw, fr, fl, _ = read(noisy, alone)
        after = ft >= ONSET_S
        flagged = ft[after][fw[after, k] > fl[after, k]]
        return {
            "first_s": float(flagged[0] - ONSET_S) if len(flagged) else None,
            "white": fw[after, k].tolist(),
            "road": fr[after, k].tolist(),
        }

    out = run(alone=False) | {"alone": run(alone=True), "faults": {}}
    for label, (k, density) in NOISE.items():
        out["faults"][label] = fault(k, density)
    if out["whole_band"]:
        for label, (k, alone) in WHOLE_BAND_NOISE.items():
            healthy = np.array((out["alone"] if alone else out)["white"])[:, k]
            out["faults"][label] = fault(k, BAND_FACTOR * float(np.median(healthy)), alone)
    return out


def _run_all(jobs: list[tuple], workers: int) -> list[dict]:
    with ProcessPoolExecutor(workers) as pool:
        return list(pool.map(_windows, jobs))


def _ratio(runs: list[dict], k: int) -> tuple[float, list[dict]]:
    """The smallest factor that flags no healthy window of sensor ``k``, and the five
    drives that need the most (their settings, the window's time and factor)."""
    worst = []
    for r in runs:
        w, road = np.array(r["white"])[:, k], np.array(r["road"])[:, k]
        excess = np.sqrt(np.clip(w**2 - r["limits"][k] ** 2, 0.0, None))
        # A reading above the limit with no road to blame needs an infinite factor.
        need = np.where(road > 0, excess / np.where(road > 0, road, 1.0), np.where(excess > 0, np.inf, 0.0))
        if len(need):
            i = int(np.argmax(need))
            worst.append({"job": r["job"], "time_s": r["time_s"][i], "factor": float(need[i])})
    worst.sort(key=lambda x: -x["factor"])
    return (worst[0]["factor"] if worst else 0.0), worst[:5]


def _alarms(runs: list[dict], k: int) -> tuple[int, float, dict[str, int]]:
    """Healthy alarm groups of sensor ``k`` (runs of consecutive flagged windows), the
    hours judged, and the groups by rate."""
    groups, hours, by_rate = 0, 0.0, {}
    for r in runs:
        w, lim = np.array(r["white"])[:, k], np.array(r["limit"])[:, k]
        flags = w > lim
        count = int(np.sum(flags[1:] & ~flags[:-1]) + (flags[0] if len(flags) else 0))
        groups += count
        rate = f"{r['job'][2]:g} Hz"
        by_rate[rate] = by_rate.get(rate, 0) + count
        hours += DURATION_S / 3600.0
    return groups, hours, by_rate


def _upper_95(count: int, hours: float) -> float:
    """The one-sided 95 % Poisson upper bound of a rate from ``count`` events. [/h]"""
    from scipy.stats import chi2

    return float(chi2.ppf(0.95, 2 * (count + 1)) / 2 / hours)


def _figure(runs: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
    for k, ax in enumerate(axes):
        road = np.concatenate([np.array(r["road"])[:, k] for r in runs])
        white = np.concatenate([np.array(r["white"])[:, k] for r in runs])
        ax.scatter(road, white, s=2, color="#616161", alpha=0.3, label="healthy window")
        colours = iter(("#e65100", "#6a1b9a"))
        for label, (j, _) in NOISE.items():
            if j != k:
                continue
            fr = np.concatenate([r["faults"][label]["road"] for r in runs])
            fw = np.concatenate([r["faults"][label]["white"] for r in runs])
            ax.scatter(fr, fw, s=2, alpha=0.3, color=next(colours), label=f"noise {label.split()[1]} m/s^2/sqrt(Hz)")
        top = max(float(road.max()), 1e-3)
        x = np.linspace(0, top, 200)
        base = runs[0]["limits"][k]
        ax.plot(x, np.hypot(base, NOISE_ROAD_RATIO * x), color="#c62828", label="limit (default config, split band)")
        ax.set_xlabel("road's density in the band's upper half [m/s^2/sqrt(Hz)]")
        ax.set_ylabel("white reading [m/s^2/sqrt(Hz)]")
        ax.set_title(("body", "wheel")[k])
        ax.legend(fontsize=7, markerscale=4)
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--drives", type=int, default=2, help="seeds per class, speed and rate")
    args = parser.parse_args()
    began = time.time()
    calibration = _run_all(_drives(CALIBRATION, args.drives), args.workers)
    held_out = _run_all(_drives(HELD_OUT, args.drives), args.workers)
    doc: dict = {
        "command": f"python benchmarks/calibrate_noise.py --workers {args.workers} --drives {args.drives}",
        "machine": platform.platform(),
        "effects": list(EFFECTS),
        "extra_effects": [list(e) for e in EXTRA],
        "contact_lengths_m": list(CONTACT_LENGTHS_M),
        "vehicles": _rig_configs(),
        "rates_hz": list(RATES),
        "duration_s": DURATION_S,
        "shipped_ratio": {
            "split": NOISE_ROAD_RATIO,
            "whole_band": list(WHOLE_BAND_ROAD_RATIO),
            "body_alone": ALONE_ROAD_RATIO,
        },
        "calibration": {"drives": len(calibration), "hours": len(calibration) * DURATION_S / 3600, **CALIBRATION},
        "held_out": {"drives": len(held_out), "hours": len(held_out) * DURATION_S / 3600, **HELD_OUT},
    }
    for k, sensor in enumerate(("body", "wheel")):
        for mode, whole in (("split", False), ("whole_band", True)):
            runs = [r for r in calibration if r["whole_band"] == whole]
            needed, worst = _ratio(runs, k)
            doc["calibration"][f"{sensor}_{mode}_ratio_needed"] = needed
            doc["calibration"][f"{sensor}_{mode}_worst"] = worst
        groups, hours, by_rate = _alarms(held_out, k)
        doc["held_out"][f"{sensor}_alarms"] = groups
        doc["held_out"][f"{sensor}_alarms_by_rate"] = by_rate
        doc["held_out"][f"{sensor}_alarms_per_h_95"] = _upper_95(groups, hours)
    # A body sensor alone: read on its own channel; its limit differs only at 100 Hz.
    needed, worst = _ratio([r["alone"] for r in calibration if r["whole_band"]], 0)
    doc["calibration"]["body_alone_whole_band_ratio_needed"] = needed
    doc["calibration"]["body_alone_whole_band_worst"] = worst
    groups, hours, by_rate = _alarms([r["alone"] for r in held_out], 0)
    doc["held_out"] |= {
        "body_alone_alarms": groups, "body_alone_alarms_by_rate": by_rate,
        "body_alone_alarms_per_h_95": _upper_95(groups, hours),
    }  # fmt: skip
    faults = {}
    for label in [*NOISE, *WHOLE_BAND_NOISE]:
        runs = [r for r in held_out if label in r["faults"]]
        firsts = [r["faults"][label]["first_s"] for r in runs]
        found = [f for f in firsts if f is not None and f <= WITHIN_S]

        def share(runs: list[dict], label: str = label) -> str:
            sub = [r["faults"][label]["first_s"] for r in runs]
            return f"{sum(f is not None and f <= WITHIN_S for f in sub)}/{len(sub)}"

        faults[label] = {
            "runs": len(firsts),
            f"found_within_{WITHIN_S:g}_s": len(found),
            "median_s": float(np.median(found)) if found else None,
            "by_class": {c: share([r for r in runs if r["job"][1].startswith(f"iso:{c}")]) for c in CLASSES},
            "by_effect": {
                "+".join(e) or "texture only": share([r for r in runs if tuple(r["job"][6]) == e]) for e in EXTRA
            },
            "by_rate": {f"{f:g} Hz": share([r for r in runs if r["job"][2] == f]) for f in RATES},
        }
    doc["held_out"]["noise_found"] = faults
    doc["seconds"] = round(time.time() - began, 1)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "noise_road.json").write_text(json.dumps(doc, indent=2) + "\n")
    _figure([r for r in held_out if not r["whole_band"]], RESULTS / "noise_road.png")  # 500 Hz and 1 kHz
    print(json.dumps({k: v for k, v in doc.items() if k in ("calibration", "held_out")}, indent=2))


if __name__ == "__main__":
    main()
