"""The headline verdict on healthy drives with what a real car adds, and a bias under it.

Quarter-car drives of every built-in rig config on ISO A-E roads and speed bumps at 30
to 130 km/h (every other one accelerating and braking), at 100 Hz, 500 Hz and 1 kHz,
cycling the controllers, each with every effect of :mod:`suspscan.simulation.effects`
at its default (``--effect all``: texture, in-spec offsets, powertrain, imbalance, the
body sensor's mount mode, a CAN quantum, receive latency with skew and message loss,
thermal drift; what a road cannot carry is skipped). Each drive is written as an MCAP
log with the real writer and analysed from the file as ``analyze`` does.

Per sensor: the healthy drives whose verdict put the sensor at fault (a false alarm
each, with the detectors that raised it) over the healthy hours, with the 95 % upper bound; then the same drives
with a bias of 0.5 and of 0.2 m/s^2 (random sign) from 40 s on one sensor (drawn for each drive): found on the
right sensor and named a bias, the other one left ok, the delay (to the first
detection), found within 3 s (body) / 6 s (wheel), the onset estimate within +-0.5 s,
the size's error and the detector that saw it first. ``--car-drives`` more drives of the whole
car (genesis_coupe_car, 500 Hz, ISO B-D with braking and cornering on half of them),
healthy, with every effect: each sensor's false alarms and the parity level's peak and
its largest change from the baseline.

Writes ``benchmarks/results/effects_heldout.json`` and ``effects_heldout.md``.

    python benchmarks/effects_heldout.py [--workers 2] [--drives 240] [--car-drives 16] [--checkpoint F]

A long run (``--drives 1200``, 20 h of driving, about two hours here) can be stopped and
started again with the same ``--checkpoint``: each finished drive is appended to that
JSON-lines file, and the drives already in it are not run again.
"""

from __future__ import annotations

import argparse
import itertools
import json
import platform
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
from drives import RATES, ROADS, drawn_drive, rigs

from suspscan.config.vehicle import load_vehicle
from suspscan.datatypes import SENSORS
from suspscan.diagnosis.corner import diagnose
from suspscan.diagnosis.metrics import false_alarm_upper_bound
from suspscan.diagnosis.parity import PARITY_LIMIT
from suspscan.simulation.faults import parse_fault
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.roads import parse_road

RESULTS = Path(__file__).parent / "results"
SPEEDS_KMH = (30, 50, 70, 90, 110, 130)
MANOEUVRES = "+accelerate:1.5@4-14+brake:2.5@18-24"
DURATION_S = 60.0
ONSET_S = 40.0
BIASES = (0.5, 0.2)
WITHIN_S = {"sprung": 3.0, "unsprung": 6.0}
ONSET_TOLERANCE_S = 0.5
FIRST_SEED = 63000


def _jobs(drives: int) -> list[dict[str, Any]]:
    """Every road, speed and rate in turn; the vehicle, controller, manoeuvres and the
    sensor biased drawn for each drive, so that none of them goes with another."""
    vehicles = rigs()
    rng = np.random.default_rng(FIRST_SEED)
    cells = [(r, v, f) for r in ROADS for v in SPEEDS_KMH for f in RATES]
    out = []
    for k in range(drives):
        drive = drawn_drive(rng, *cells[k % len(cells)], vehicles, MANOEUVRES)
        biased = SENSORS[rng.integers(2)]
        out.append({**drive, "seed": FIRST_SEED + k, "biased": biased, "sign": float(rng.choice((-1.0, 1.0)))})
    return out


def _one(job: dict[str, Any]) -> dict[str, Any]:
    vehicle = load_vehicle(job["vehicle"])
    out: dict[str, Any] = {"job": job}
    with tempfile.TemporaryDirectory() as tmp:
        cases = [("healthy", [])] + [
            (f"bias {b:g}", [parse_fault(f"{job['biased']}:bias:{job['sign'] * b:g}@{ONSET_S:g}")]) for b in BIASES
        ]
        for label, faults in cases:
            log = Path(tmp) / f"{label}.mcap"
            doc = simulate_log(
                vehicle, parse_road(job["road"]), log, DURATION_S, job["rate"], job["controller"], faults,
                seed=job["seed"], effects=("all",),
            )  # fmt: skip
            d = diagnose(log, vehicle)
            out[label] = {
                s: {
                    "status": d.verdicts[s].status,
                    "detected_by": list(d.verdicts[s].detected_by),
                    "first_s": d.verdicts[s].first_detection_s,
                    "kind": d.verdicts[s].kind,
                    "size": d.verdicts[s].size,
                    "onset_s": d.verdicts[s].onset_s,
                    "first_by": min(
                        (d.intervals[n][s][0][0], n) for n in d.verdict_input.prepared if d.intervals[n][s]
                    )[1]
                    if d.verdicts[s].status == "fault"
                    else None,
                }
                for s in SENSORS
            }
            out[label]["duration_s"] = d.duration_s
            out["skipped"] = sorted(doc["meta"].get("effects", {}).get("skipped", {}))
    return out


CAR = "genesis_coupe_car"
CAR_ROADS = ("iso:B@80", "iso:C@60+brake:3@8-10+left:3@12-15", "iso:D@45", "iso:C@100+right:2@5-12")


def _car(k: int) -> dict[str, Any]:
    """One healthy whole-car drive with every effect: its sensors' statuses and the
    parity level's peak and largest change from its baseline [m/s^2]."""
    from suspscan.config.car import load_car
    from suspscan.diagnosis.car import diagnose_car

    car = load_car(CAR)
    road = CAR_ROADS[k % len(CAR_ROADS)]
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "car.mcap"
        simulate_log(car, parse_road(road), log, DURATION_S, 500.0, seed=FIRST_SEED + 10_000 + k, effects=("all",))
        cd = diagnose_car(log, car)
    p = cd.parity
    return {
        "road": road,
        "seed": FIRST_SEED + 10_000 + k,
        "duration_s": float(p.time_s[-1] - p.time_s[0]),
        "faulty": [f"{c}.{s}" for c in car.corners for s in SENSORS if cd.status(c, s) == "fault"],
        "parity_peak": float(np.abs(p.level).max()),
        "parity_change": float(np.abs(p.level - p.baseline).max()),
        "parity_intervals": len(p.intervals),
    }


def _key(task: tuple[str, Any]) -> str:
    kind, what = task
    return f"drive {what['seed']}" if kind == "drive" else f"car {what}"


def _task(task: tuple[str, Any]) -> dict[str, Any]:
    kind, what = task
    return _one(what) if kind == "drive" else _car(what)


def _same_task(task: tuple[str, Any], result: dict[str, Any] | None) -> bool:
    """Whether a checkpoint's result is of this task: a drive's job as drawn now (another
    vehicle list or road table draws other jobs from the same seeds), a car drive's seed.
    The code that judged it is not checked: start a new checkpoint after a change."""
    if result is None:
        return False
    kind, what = task
    return result["job"] == what if kind == "drive" else result["seed"] == FIRST_SEED + 10_000 + what


def _resumed(path: Path | None) -> dict[str, Any]:
    """The drives a checkpoint file holds, by key. A torn last line (a killed run) is cut
    off the file, so that the next line appended starts a line of its own."""
    out: dict[str, Any] = {}
    if path is None or not path.exists():
        return out
    text = path.read_text()
    whole = text[: text.rfind("\n") + 1]
    if whole != text:
        path.write_text(whole)
    for line in whole.splitlines():
        entry = json.loads(line)
        out[entry["key"]] = entry["result"]
    return out


def _found(v: dict[str, Any]) -> bool:
    """A bias found: the sensor at fault, named a bias, first flagged after the onset."""
    return v["status"] == "fault" and v["kind"] == "bias" and (v["first_s"] or 0.0) >= ONSET_S


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--drives", type=int, default=240)
    parser.add_argument("--car-drives", type=int, default=16)
    parser.add_argument("--checkpoint", type=Path, help="JSON-lines file of finished drives, to resume from")
    args = parser.parse_args()
    began = time.time()
    done = _resumed(args.checkpoint)
    todo = [("drive", job) for job in _jobs(args.drives)] + [("car", k) for k in range(args.car_drives)]
    with ProcessPoolExecutor(args.workers) as pool:
        futures = {pool.submit(_task, t): t for t in todo if not _same_task(t, done.get(_key(t)))}
        for future in as_completed(futures):  # each as it ends: a kill loses only what runs
            task, result = futures[future], future.result()
            done[_key(task)] = result
            if args.checkpoint:
                with args.checkpoint.open("a") as f:
                    f.write(json.dumps({"key": _key(task), "result": result}) + "\n")
    runs = [done[_key(t)] for t in todo if t[0] == "drive"]
    cars = [done[_key(t)] for t in todo if t[0] == "car"]
    hours = sum(r["healthy"]["duration_s"] for r in runs) / 3600
    doc: dict[str, Any] = {
        "command": f"python benchmarks/effects_heldout.py --workers {args.workers} --drives {args.drives} "
        f"--car-drives {args.car_drives}",
        "machine": platform.platform(),
        "drives": len(runs),
        "healthy_hours": hours,
        "rates_hz": list(RATES),
        "roads": list(ROADS),
        "vehicles": rigs(),
        "sensors": {},
    }
    lines = [
        "# The verdict with every real-car effect",
        "",
        f"Command: `{doc['command']}`. {len(runs)} drives of {DURATION_S:g} s ({hours:.2f} h healthy), every effect at "
        f"its default (`--effect all`), ISO A-E and bumps at 30-130 km/h, at 100, 500 and 1000 Hz; then the same "
        f"drives with a bias of {' and of '.join(f'{b:g}' for b in BIASES)} m/s^2 (random sign) from {ONSET_S:g} s "
        "on one sensor, drawn for each drive.",
        "",
        "| sensor | false alarms (per h, 95 % bound) | raised by |",
        "|---|---|---|",
    ]
    for s in SENSORS:
        alarms = [r for r in runs if r["healthy"][s]["status"] == "fault"]
        by: dict[str, int] = {}
        for r in alarms:
            for name in r["healthy"][s]["detected_by"]:
                by[name] = by.get(name, 0) + 1
        doc["sensors"][s] = {
            "false_alarms": len(alarms),
            "per_h": len(alarms) / hours,
            "per_h_95": false_alarm_upper_bound(len(alarms), hours),
            "raised_by": by,
            "alarm_drives": [r["job"] for r in alarms][:20],
        }
        e = doc["sensors"][s]
        lines.append(
            f"| {s} | {len(alarms)} ({e['per_h']:.2f}, {e['per_h_95']:.2f}) | "
            f"{', '.join(f'{k} {v}' for k, v in sorted(by.items())) or '-'} |"
        )
    lines += [
        "",
        "| sensor | bias [m/s^2] | found and named / runs | within 3 s body, 6 s wheel | other sensor flagged | "
        "median / p95 delay [s] | onset within 0.5 s | median size error [m/s^2] | first raised by |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s, b in itertools.product(SENSORS, BIASES):
        label = f"bias {b:g}"
        biased = [r for r in runs if r["job"]["biased"] == s]
        found = [r for r in biased if _found(r[label][s])]
        other = SENSORS[1 - SENSORS.index(s)]
        crossed = [r for r in biased if r[label][other]["status"] == "fault"]
        delays = [r[label][s]["first_s"] - ONSET_S for r in found]
        onsets = [abs(r[label][s]["onset_s"] - ONSET_S) <= ONSET_TOLERANCE_S for r in found]
        sizes = [abs(r[label][s]["size"] - r["job"]["sign"] * b) for r in found if r[label][s]["size"] is not None]
        first: dict[str, int] = {}
        for r in found:
            name = r[label][s]["first_by"]
            first[name] = first.get(name, 0) + 1
        entry = {
            "runs": len(biased),
            "found": len(found),
            "within": sum(d <= WITHIN_S[s] for d in delays),
            "other_sensor_flagged": len(crossed),
            "delay_median_s": float(np.median(delays)) if delays else None,
            "delay_p95_s": float(np.percentile(delays, 95)) if delays else None,
            "onset_within": int(sum(onsets)),
            "size_error_median": float(np.median(sizes)) if sizes else None,
            "detected_by": first,
        }
        doc["sensors"][s][label] = entry
        median = "-" if not delays else f"{entry['delay_median_s']:.2f} / {entry['delay_p95_s']:.2f}"
        size = "-" if entry["size_error_median"] is None else f"{entry['size_error_median']:.3f}"
        lines.append(
            f"| {s} | {b:g} | {len(found)}/{len(biased)} | {entry['within']}/{len(biased)} | {len(crossed)} | "
            f"{median} | {entry['onset_within']}/{len(found)} | {size} | "
            f"{', '.join(f'{k} {v}' for k, v in sorted(first.items())) or '-'} |"
        )
    car_hours = sum(c["duration_s"] for c in cars) / 3600
    flagged = sum(len(c["faulty"]) for c in cars)
    doc["car"] = {"vehicle": CAR, "drives": cars, "hours": car_hours, "false_alarms": flagged}
    if cars:
        lines += [
            "",
            f"Whole car ({CAR}, 500 Hz, {len(cars)} healthy drives, {car_hours:.2f} h, every effect): "
            f"{flagged} sensors put at fault over the eight sensors; parity level peak "
            f"{max(c['parity_peak'] for c in cars):.3f} m/s^2, largest change from its baseline "
            f"{max(c['parity_change'] for c in cars):.3f} m/s^2 (limit {PARITY_LIMIT:g}), "
            f"{sum(c['parity_intervals'] for c in cars)} parity intervals.",
        ]
    doc["seconds"] = round(time.time() - began, 1)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "effects_heldout.json").write_text(json.dumps(doc, indent=2) + "\n")
    (RESULTS / "effects_heldout.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
