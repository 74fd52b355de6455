"""The rate-of-change test's excitation-following limit: calibrated on healthy drives with
and without what a real car adds, judged on held-out drives, with the jumps it must
still find.

The verdict's rate-of-change statistic (:func:`suspscan.diagnosis.detectors.rate_of_change`)
is each step |a[n] - a[n-1]| over the channel's excitation (the median step of its
1 s block and its neighbours, at least the third largest of the 7 steps around) plus a
floor (``RATE_FLOOR_JERK`` over the rate, plus a quantum); a jump is flagged above
``RATE_OF_CHANGE_THRESHOLD``. The limit-checking baseline's fixed limit (100 full scales
a second) raised 11 of 16 body false alarms in ``benchmarks/effects_heldout.py``. This
script:

- simulates healthy quarter-car drives of every built-in rig config on ISO A-E and speed
  bumps at 30 to 130 km/h (every other one accelerating and braking), at 100 Hz, 500 Hz
  and 1 kHz, cycling the controllers; two in three with every effect
  (``--effect all``: the mount's 40 Hz bracket mode, a CAN quantum, texture, latency,
  ...), one in three without; each written as an MCAP log and analysed from the file as
  ``analyze`` does;
- on calibration drives (seeds from 91000): the statistic's largest healthy value per
  sensor (the threshold that leaves every healthy sample unflagged) and the smallest
  threshold that leaves every drive without a verdict interval; the shipped threshold
  is set above the first with a stated margin;
- on held-out drives (seeds from 92000, other speeds): the drives whose verdict the
  rate-of-change test put at fault per sensor, per hour with the 95 % upper bound
  (Poisson: chi2.ppf(0.95, 2k + 2) / 2 / hours), beside what the fixed limit of the
  limit-checking baseline did on the same drives; then each drive again with a jump
  fault of the fault library from 10 s (spikes of 20 m/s^2 or dropouts over 0.3 of the
  time, on one sensor, both drawn): found by the verdict, found by the rate-of-change
  test itself, and by the fixed limit;
- a figure: the healthy statistic (each 1 s block's largest) against the excitation
  measure at that sample, per sensor, with the faults' and the threshold.

Writes ``benchmarks/results/rate_of_change.json`` and ``rate_of_change.png``.

    python benchmarks/calibrate_rate.py [--workers 1] [--drives 2]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import platform
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from drives import RATES, ROADS, drawn_drive, rigs

from suspscan.config.vehicle import load_vehicle
from suspscan.datatypes import SENSORS
from suspscan.diagnosis.corner import diagnose
from suspscan.diagnosis.detectors import (
    RATE_FLOOR_JERK,
    RATE_OF_CHANGE_THRESHOLD,
    rate_excitation,
    rate_floor,
    rate_of_change,
)
from suspscan.diagnosis.evaluator import intervals_from_indicator
from suspscan.diagnosis.metrics import false_alarm_upper_bound
from suspscan.diagnosis.verdict import VERDICT_DETECTORS
from suspscan.simulation.faults import parse_fault
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.roads import parse_road

RESULTS = Path(__file__).parent / "results"
MANOEUVRES = "+accelerate:1.5@4-14+brake:2.5@18-24"
CALIBRATION = {"speeds": (30, 60, 90, 120), "first_seed": 91000}
HELD_OUT = {"speeds": (40, 70, 100, 130), "first_seed": 92000}
EFFECT_SHARE = 2 / 3
"""This share of the drives has every effect (``--effect all``), the others none."""
DURATION_S = 30.0
ONSET_S = 10.0
FAULTS = ("spikes:20", "dropout:0.3")
"""The fault library's jumps: one-sample spikes of 20 m/s^2 at 2 a second, and 50-200 ms
dropouts to what a silent sensor reads over 0.3 of the time."""
MARGIN = 1.25
"""The shipped threshold is at least this times the largest healthy statistic of the
calibration drives (rounded up to 0.5)."""
DETECTOR = "rate_of_change"


def _jobs(plan: dict[str, Any], drives: int) -> list[dict[str, Any]]:
    """Every road, speed and rate, ``drives`` seeds each; the vehicle, controller,
    manoeuvres, effects and the fault (kind, sensor) drawn for each drive from the set's
    first seed, so that none of them goes with another."""
    vehicles = rigs()
    rng = np.random.default_rng(plan["first_seed"])
    out = []
    for k, (road, kmh, rate, _) in enumerate(itertools.product(ROADS, plan["speeds"], RATES, range(drives))):
        drive = drawn_drive(rng, road, kmh, rate, vehicles, MANOEUVRES)
        effects = ["all"] if rng.random() < EFFECT_SHARE else []
        fault = f"{SENSORS[rng.integers(2)]}:{FAULTS[rng.integers(len(FAULTS))]}@{ONSET_S:g}"
        out.append({**drive, "seed": plan["first_seed"] + k, "effects": effects, "fault": fault})
    return out


def _needed_for_no_interval(t: np.ndarray, stat: np.ndarray, rule: Any) -> float:
    """The smallest threshold at which ``stat`` (N,) makes no interval by ``rule``: an
    interval with fewer flags is at most as long, so a bisection finds it."""
    top = float(np.max(stat)) if len(stat) else 0.0
    if not intervals_from_indicator(t, stat > 0.0, rule):
        return 0.0
    lo, hi = 0.0, top
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if intervals_from_indicator(t, stat > mid, rule) else (lo, mid)
    return hi


def _blocks(t: np.ndarray, stat: np.ndarray, excitation: np.ndarray, since_s: float = 0.0) -> list[list[float]]:
    """Each 1 s block's largest statistic from ``since_s`` [s] and the excitation at it
    [m/s^2 a step]."""
    out = []
    for a in np.arange(since_s, t[-1], 1.0):
        inside = np.flatnonzero((t >= a) & (t < a + 1.0) & np.isfinite(excitation))
        if inside.size:
            i = inside[int(np.argmax(stat[inside]))]
            out.append([float(excitation[i]), float(stat[i])])
    return out


def _run(job: dict[str, Any], faulty: bool, log: Path) -> dict[str, Any]:
    """One drive, healthy or with the job's fault: per sensor the verdict, the
    rate-of-change test's intervals, the fixed limit's and the statistic's summary."""
    vehicle = load_vehicle(job["vehicle"])
    faults = [parse_fault(job["fault"])] if faulty else []
    simulate_log(vehicle, parse_road(job["road"]), log, DURATION_S, job["rate"], job["controller"], faults,
                 seed=job["seed"], effects=tuple(job["effects"]))  # fmt: skip
    d = diagnose(log, vehicle)
    v = d.verdict_input
    signals = v.context.signals
    t = signals.time_s
    stat = rate_of_change(signals)
    excitation = rate_excitation(signals) + rate_floor(signals)
    rule = VERDICT_DETECTORS[DETECTOR].rule(v)
    out: dict[str, Any] = {"duration_s": d.duration_s, "quanta": list(signals.quanta)}
    for k, s in enumerate(SENSORS):
        fixed = intervals_from_indicator(t, v.context.limit_checks[k].rate, rule)
        out[s] = {
            "status": d.verdicts[s].status,
            "detected_by": list(d.verdicts[s].detected_by),
            "kind": d.verdicts[s].kind,
            "verdict_starts": sorted(a for name in d.verdict_input.prepared for a, _ in d.intervals[name][s]),
            "rate_intervals": d.intervals[DETECTOR][s],
            "fixed_intervals": fixed,
            "max": float(np.max(stat[:, k])),
            "samples_above_threshold": int(np.count_nonzero(stat[:, k] > RATE_OF_CHANGE_THRESHOLD)),
            "needed_no_interval": _needed_for_no_interval(t, stat[:, k], rule),
            "blocks": _blocks(t, stat[:, k], excitation[:, k], ONSET_S if faulty else 0.0),
        }
    return out


def _one(job: tuple[dict[str, Any], bool]) -> dict[str, Any]:
    plan, with_fault = job
    with tempfile.TemporaryDirectory() as tmp:
        out = {"job": plan, "healthy": _run(plan, False, Path(tmp) / "healthy.mcap")}
        if with_fault:
            out["fault"] = _run(plan, True, Path(tmp) / "fault.mcap")
    return out


def _run_all(jobs: list[dict[str, Any]], with_fault: bool, workers: int) -> list[dict[str, Any]]:
    with ProcessPoolExecutor(workers) as pool:
        return list(pool.map(_one, [(j, with_fault) for j in jobs]))


def _share(runs: list[dict[str, Any]], found: Any) -> str:
    return f"{sum(bool(found(r)) for r in runs)}/{len(runs)}"


def _figure(calibration: list[dict[str, Any]], held_out: list[dict[str, Any]], threshold: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    for k, (s, ax) in enumerate(zip(SENSORS, axes, strict=True)):
        # The faults first, the healthy drives over them: a healthy exceedance stays in view.
        for kind, colour in zip(FAULTS, ("#e65100", "#6a1b9a"), strict=True):
            mine = [r for r in held_out if r["job"]["fault"].startswith(f"{s}:{kind}")]
            b = np.array([x for r in mine for x in r["fault"][s]["blocks"]])
            if len(b):
                ax.scatter(b[:, 0], b[:, 1], s=3, alpha=0.35, color=colour, label=f"{kind.split(':')[0]} from 10 s")
        for runs, colour, label in (
            (calibration, "#616161", "healthy, calibration"),
            (held_out, "#1565c0", "healthy, held out"),
        ):
            b = np.array([x for r in runs for x in r["healthy"][s]["blocks"]])
            ax.scatter(b[:, 0], b[:, 1], s=3, alpha=0.5, color=colour, label=label)
        ax.axhline(threshold, color="#c62828", label=f"threshold {threshold:g}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("excitation + floor (the limit's scale) [m/s^2 a step]")
        ax.set_ylabel("statistic, each 1 s block's largest [-]")
        ax.set_title(("body (sprung)", "wheel (unsprung)")[k])
        ax.legend(fontsize=7, markerscale=4)
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--drives", type=int, default=2, help="seeds per road, speed and rate")
    parser.add_argument("--calibration-only", action="store_true", help="print what calibration needs, and stop")
    args = parser.parse_args()
    began = time.time()
    calibration = _run_all(_jobs(CALIBRATION, args.drives), False, args.workers)
    if args.calibration_only:
        for s in SENSORS:
            worst = max(calibration, key=lambda r, s=s: r["healthy"][s]["max"])
            print(s, "largest", worst["healthy"][s]["max"], worst["job"], "no interval",
                  max(r["healthy"][s]["needed_no_interval"] for r in calibration))  # fmt: skip
        return
    held_out = _run_all(_jobs(HELD_OUT, args.drives), True, args.workers)
    cal_hours = sum(r["healthy"]["duration_s"] for r in calibration) / 3600
    held_hours = sum(r["healthy"]["duration_s"] for r in held_out) / 3600
    doc: dict[str, Any] = {
        "command": f"python benchmarks/calibrate_rate.py --workers {args.workers} --drives {args.drives}",
        "machine": platform.platform(),
        "vehicles": rigs(),
        "roads": list(ROADS),
        "rates_hz": list(RATES),
        "duration_s": DURATION_S,
        "effect_share": EFFECT_SHARE,
        "shipped": {"threshold": RATE_OF_CHANGE_THRESHOLD, "floor_jerk_m_s3": RATE_FLOOR_JERK, "margin": MARGIN},
        "calibration": {"drives": len(calibration), "hours": cal_hours, **CALIBRATION},
        "held_out": {"drives": len(held_out), "hours": held_hours, **HELD_OUT},
    }
    needed_all = 0.0
    for s in SENSORS:
        worst = sorted(calibration, key=lambda r: -r["healthy"][s]["max"])
        needed = worst[0]["healthy"][s]["max"]
        needed_all = max(needed_all, needed)
        doc["calibration"][s] = {
            "largest_statistic": needed,
            "needed_for_no_interval": max(r["healthy"][s]["needed_no_interval"] for r in calibration),
            "worst": [{"job": r["job"], "max": r["healthy"][s]["max"]} for r in worst[:5]],
            "largest_by_rate": {
                f"{f:g} Hz": max(r["healthy"][s]["max"] for r in calibration if r["job"]["rate"] == f) for f in RATES
            },
            "largest_with_effects": max(
                (r["healthy"][s]["max"] for r in calibration if r["job"]["effects"]), default=0
            ),
            "largest_without": max((r["healthy"][s]["max"] for r in calibration if not r["job"]["effects"]), default=0),
        }
    doc["calibration"]["threshold_from_margin"] = math.ceil(2 * MARGIN * needed_all) / 2
    doc["calibration"]["shipped_over_largest"] = RATE_OF_CHANGE_THRESHOLD / needed_all if needed_all else None
    for s in SENSORS:
        alarms = [r for r in held_out if r["healthy"][s]["rate_intervals"]]
        fixed = [r for r in held_out if r["healthy"][s]["fixed_intervals"]]
        verdict = [r for r in held_out if r["healthy"][s]["status"] == "fault"]
        by: dict[str, int] = {}
        for r in verdict:
            for name in r["healthy"][s]["detected_by"]:
                by[name] = by.get(name, 0) + 1
        doc["held_out"][s] = {
            "rate_of_change_alarms": len(alarms),
            "rate_of_change_per_h_95": false_alarm_upper_bound(len(alarms), held_hours),
            "rate_of_change_alarm_drives": [r["job"] for r in alarms][:10],
            "fixed_limit_alarms": len(fixed),
            "fixed_limit_per_h_95": false_alarm_upper_bound(len(fixed), held_hours),
            "largest_statistic": max(r["healthy"][s]["max"] for r in held_out),
            "healthy_samples_above_threshold": sum(r["healthy"][s]["samples_above_threshold"] for r in held_out),
            "worst": [
                {"job": r["job"], "max": r["healthy"][s]["max"]}
                for r in sorted(held_out, key=lambda r, s=s: -r["healthy"][s]["max"])[:5]
            ],
            "verdict_false_alarms": len(verdict),
            "verdict_raised_by": by,
        }
    found: dict[str, Any] = {}
    for kind in FAULTS:
        for s in SENSORS:
            mine = [r for r in held_out if r["job"]["fault"].startswith(f"{s}:{kind}")]
            if not mine:
                continue
            other = SENSORS[1 - SENSORS.index(s)]

            def verdict(r: dict[str, Any], s: str = s) -> bool:
                f = r["fault"][s]
                return f["status"] == "fault" and any(a >= ONSET_S for a in f["verdict_starts"])

            def by_rate(r: dict[str, Any], s: str = s) -> bool:
                return any(a >= ONSET_S for a, _ in r["fault"][s]["rate_intervals"])

            def by_fixed(r: dict[str, Any], s: str = s) -> bool:
                return any(a >= ONSET_S for a, _ in r["fault"][s]["fixed_intervals"])

            found[f"{s} {kind}"] = {
                "runs": len(mine),
                "verdict_found": _share(mine, verdict),
                "named": _share(
                    mine, lambda r, s=s, kind=kind: verdict(r) and r["fault"][s]["kind"] == kind.split(":")[0]
                ),
                "rate_of_change_found": _share(mine, by_rate),
                "fixed_limit_found": _share(mine, by_fixed),
                "rate_of_change_found_by_rate": {
                    f"{f:g} Hz": _share([r for r in mine if r["job"]["rate"] == f], by_rate) for f in RATES
                },
                "other_sensor_flagged_by_rate_of_change": sum(bool(r["fault"][other]["rate_intervals"]) for r in mine),
            }
    doc["held_out"]["faults"] = found
    doc["seconds"] = round(time.time() - began, 1)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "rate_of_change.json").write_text(json.dumps(doc, indent=2) + "\n")
    _figure(calibration, held_out, RATE_OF_CHANGE_THRESHOLD, RESULTS / "rate_of_change.png")
    print(json.dumps({k: doc[k] for k in ("calibration", "held_out")}, indent=2)[:6000])


if __name__ == "__main__":
    main()
