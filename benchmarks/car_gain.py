"""The whole car's gain test (issue 27, item 8): a gain or an inversion on a body sensor,
found by the parity residual regressed on each body sensor's own signal.

``genesis_coupe_car`` is driven by the full-car simulator on ISO A-E and bump roads at
100 and 200 Hz, every other run with every real-car effect (``effects=("all",)``: texture,
in-spec offsets, powertrain, imbalance, the sensor bracket's mode, CAN quantum,
latency and thermal drift) and every other without; every run is written as an
eight-channel MCAP log and analysed as ``analyze --vehicle genesis_coupe_car`` does
(:func:`suspscan.diagnosis.car.diagnose_car`).

- healthy: ``--healthy-runs`` drives of ``--duration`` s; every gain-test finding is a
  false alarm, counted per hour with its 95 % upper bound;
- faults: a gain of 1.5, a gain of 0.6 and an inversion from ``ONSET_S`` on each of the
  four body sensors, ``--seeds`` runs each of ``FAULT_S`` (and a bias step of 5 m/s^2, in
  every fourth round, which must name no gain): found (a gain-test finding
  starting after the onset) on the right sensor, with the right kind, the delay from the
  onset to its confirmation (its start plus ``GAIN_CONFIRM_S``), the factor's error, and
  whether any parity interval (the level test's too) reaching past the onset was put on
  another sensor (the level test's alarms before it are its own healthy false alarms).

Seeds from 94000 (``--seed0``) are used nowhere else. ``--calibration`` runs the same
cases on seeds from 93000 and keeps, per run, the gain test's window statistics that the
limits in :mod:`suspscan.diagnosis.parity` were set from (``results/car_gain_calibration.json``).

    python benchmarks/car_gain.py --calibration --healthy-runs 12 --seeds 2 --workers 1
    python benchmarks/car_gain.py --healthy-runs 40 --seeds 16 --workers 1
    python benchmarks/car_gain.py --summarise   # the tables again from the runs written
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROADS = (
    "iso:A@100+brake:4@20-23",
    "iso:B@80+left:4@30-34",
    "iso:C@60+accelerate:3@10-14",
    "iso:D@40",
    "iso:E@30",
    "bumps@40",
)
RATES = (100.0, 200.0)
SEED0 = 94000
CALIBRATION_SEED0 = 93000
ONSET_S = 10.0
FAULT_S = 24.0
CORNERS = ("FL", "FR", "RL", "RR")
BIAS = "bias 5"
FAULTS = {
    "gain 1.5": "sprung:gain:1.5",
    "gain 0.6": "sprung:gain:0.6",
    "inversion": "sprung:inversion",
    BIAS: "sprung:bias:5",
}
"""The faults from ``ONSET_S``; a bias step of 5 m/s^2 is no gain, and is there to see
that its transient through the band-pass names none."""
TRUE_FACTOR = {"gain 1.5": 1.5, "gain 0.6": 0.6, "inversion": -1.0}
RESULTS = Path(__file__).parent / "results"


def run(job: tuple[str, int, str | None, float]) -> dict:
    """One drive: (case, seed, faulty corner or None, duration [s])."""
    from suspscan.config.car import load_car
    from suspscan.diagnosis.car import diagnose_car, gain_findings
    from suspscan.diagnosis.corner import DEFAULT_RULE
    from suspscan.diagnosis.evaluator import load_model
    from suspscan.simulation.faults import parse_fault
    from suspscan.simulation.logs import simulate_log
    from suspscan.simulation.roads import parse_road

    case, seed, corner, duration = job
    car = load_car("genesis_coupe_car")
    # Every road at every rate, with the effects and without (a seed's parity alone
    # would tie the effects to every other road).
    road = ROADS[seed % len(ROADS)]
    rate = RATES[(seed // len(ROADS)) % len(RATES)]
    effects = ("all",) if (seed // (len(ROADS) * len(RATES))) % 2 else ()
    faults = [] if corner is None else [(corner, parse_fault(f"{FAULTS[case]}@{ONSET_S}"))]
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "car.mcap"
        simulate_log(car, parse_road(road), log, duration, rate, faults=faults, seed=seed, effects=effects)
        cd = diagnose_car(log, car, load_model())
    p = cd.parity
    g = p.gain
    rows = np.arange(len(g.best))
    best = g.explained[rows, g.best]
    # Windows wholly before the onset (or the whole healthy drive) and wholly after it.
    clean = g.decided & ((g.time_s < ONSET_S) if corner else np.ones(len(rows), dtype=bool))
    after = g.decided & (g.time_s - 4.0 >= ONSET_S) if corner else np.zeros(len(rows), dtype=bool)
    k = CORNERS.index(corner) if corner else None
    return {
        "case": case,
        "seed": seed,
        "road": road,
        "rate_hz": rate,
        "effects": bool(effects),
        "corner": corner,
        "duration_s": duration,
        "intervals": [
            {"start_s": a, "end_s": b, "corner": c, "kind": kind, "factor": f}
            for (a, b), c, kind, f in zip(p.intervals, p.isolated, p.kinds, p.factors, strict=True)
        ],
        # The gain test's own findings, dated by their first flagged window.
        "findings": [
            {"start_s": a, "end_s": b, "corner": CORNERS[i], "kind": kind, "factor": f}
            for (a, b), i, kind, f in gain_findings(g, DEFAULT_RULE)
        ],
        "windows": int(len(rows)),
        "decided_windows": int(g.decided.sum()),
        # Healthy windows: the largest share of p any sensor explains, and the largest
        # |g - 1| among windows whose best share is at least a half.
        "healthy_best_share_max": float(best[clean].max()) if clean.any() else None,
        "healthy_factor_dev_max": float(np.abs(g.factor[rows, g.best] - 1)[clean & (best >= 0.5)].max(initial=0.0)),
        "healthy_motion_min": float(g.motion[clean].min()) if clean.any() else None,
        # Fault windows: the faulty sensor's share, the best other one, and its factor.
        "fault_share_min": float(g.explained[after, k].min()) if k is not None and after.any() else None,
        "fault_other_share_max": float(np.delete(g.explained[after], k, axis=1).max())
        if k is not None and after.any()
        else None,
        # The best fit's unexplained share over the next best's (GAIN_SEPARATION):
        # the largest on fault windows, and on healthy windows whose best share is a half.
        "fault_separation_max": float(_separation(g)[after].max()) if after.any() else None,
        "healthy_separation_min": float(_separation(g)[clean & (best >= 0.5)].min(initial=1.0)),
        "fault_named_windows": int((g.best[after] == k).sum()) if k is not None else None,
        "fault_after_windows": int(after.sum()),
        "fault_factor_median": float(np.median(g.factor[after, k])) if k is not None and after.any() else None,
    }


def _separation(g) -> np.ndarray:
    ranked = np.sort(g.explained, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (1 - ranked[:, -1]) / (1 - ranked[:, -2])


def _summarise(runs: list[dict]) -> dict:
    from suspscan.diagnosis.metrics import false_alarm_upper_bound
    from suspscan.diagnosis.parity import GAIN_CONFIRM_S

    out: dict = {}
    healthy = [r for r in runs if r["case"] == "healthy"]
    for label, mine in (
        ("all", healthy),
        ("effects", [r for r in healthy if r["effects"]]),
        ("no_effects", [r for r in healthy if not r["effects"]]),
    ):
        hours = sum(r["duration_s"] for r in mine) / 3600
        n = sum(len(r["findings"]) for r in mine)
        bias = sum(1 for r in mine for i in r["intervals"] if i["kind"] == "bias")
        out.setdefault("healthy", {})[label] = {
            "runs": len(mine),
            "hours": hours,
            "gain_alarms": n,
            "gain_upper_bound_per_h": false_alarm_upper_bound(n, hours) if hours else None,
            "level_alarms": bias,
            "best_share_max": max((r["healthy_best_share_max"] or 0.0 for r in mine), default=None),
            "factor_dev_max": max((r["healthy_factor_dev_max"] for r in mine), default=None),
            "motion_min": min((r["healthy_motion_min"] for r in mine if r["healthy_motion_min"]), default=None),
            "decided_share": sum(r["decided_windows"] for r in mine) / max(1, sum(r["windows"] for r in mine)),
        }
    table = {}
    for case in TRUE_FACTOR:
        for corner in CORNERS:
            mine = [r for r in runs if r["case"] == case and r["corner"] == corner]
            if not mine:
                continue
            found, named, delays, errors, elsewhere = 0, 0, [], [], 0
            for r in mine:
                gains = [i for i in r["findings"] if i["start_s"] >= ONSET_S]
                right = [i for i in gains if i["corner"] == corner]
                if right:
                    found += 1
                    first = right[0]
                    named += first["kind"] == ("inversion" if case == "inversion" else "gain")
                    delays.append(first["start_s"] + GAIN_CONFIRM_S - ONSET_S)
                    errors.append(abs(first["factor"] - TRUE_FACTOR[case]))
                elsewhere += any(i["corner"] != corner and i["end_s"] >= ONSET_S for i in r["intervals"])
            table[f"{case} {corner}"] = {
                "runs": len(mine),
                "found_on_sensor": found,
                "kind_named": named,
                "other_sensor_flagged": elsewhere,
                "delay_median_s": float(np.median(delays)) if delays else None,
                "delay_max_s": float(np.max(delays)) if delays else None,
                "factor_error_median": float(np.median(errors)) if errors else None,
                "factor_error_max": float(np.max(errors)) if errors else None,
            }
    out["faults"] = table
    by_road = {}
    for road in ROADS:
        for effects in (False, True):
            mine = [r for r in runs if r["case"] in TRUE_FACTOR and r["road"] == road and r["effects"] == effects]
            found = [
                r for r in mine if any(i["corner"] == r["corner"] and i["start_s"] >= ONSET_S for i in r["findings"])
            ]
            elsewhere = [
                r for r in mine if any(i["corner"] != r["corner"] and i["end_s"] >= ONSET_S for i in r["intervals"])
            ]
            by_road[f"{road}{' +effects' if effects else ''}"] = {
                "runs": len(mine),
                "found_on_sensor": len(found),
                "other_sensor_flagged": len(elsewhere),
            }
    out["faults_by_road"] = by_road
    steps = [r for r in runs if r["case"] == BIAS]
    out["bias_steps"] = {
        "runs": len(steps),
        "with_a_gain_finding": sum(bool(r["findings"]) for r in steps),
        "level_interval_on_the_sensor": sum(
            any(i["corner"] == r["corner"] and i["kind"] == "bias" for i in r["intervals"]) for r in steps
        ),
    }
    faults = [r for r in runs if r["case"] in TRUE_FACTOR]
    out["fault_windows"] = {
        "faulty_share_min": min(
            (r["fault_share_min"] for r in faults if r["fault_share_min"] is not None), default=None
        ),
        "other_share_max": max(
            (r["fault_other_share_max"] for r in faults if r["fault_other_share_max"] is not None), default=None
        ),
        "separation_max": max(
            (r["fault_separation_max"] for r in faults if r["fault_separation_max"] is not None), default=None
        ),
        "named_windows": sum(r["fault_named_windows"] or 0 for r in faults),
        "after_windows": sum(r["fault_after_windows"] for r in faults),
    }
    return out


def markdown(doc: dict) -> str:
    """The results as a short page."""
    lines = [
        "# The whole car's gain test",
        "",
        f"`python benchmarks/car_gain.py {doc['args']}` at commit {doc['commit']}; {doc['benchmark']}; "
        f"runs {doc.get('runs_done', len(doc['per_run']))}.",
        "",
        "## Healthy drives",
        "",
        "| drives | runs | hours | gain/inversion alarms | 95 % upper bound /h | level-test alarms | best share max |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for label, h in doc["healthy"].items():
        bound = "-" if h["gain_upper_bound_per_h"] is None else f"{h['gain_upper_bound_per_h']:.2f}"
        share = "-" if h["best_share_max"] is None else f"{h['best_share_max']:.3f}"
        alarms = f"{h['gain_alarms']} | {bound} | {h['level_alarms']}"
        lines.append(f"| {label} | {h['runs']} | {h['hours']:.2f} | {alarms} | {share} |")
    lines += [
        "",
        f"## Faults from {ONSET_S:g} s",
        "",
        "| case | runs | found on the sensor | kind named | another sensor flagged after the onset "
        "| delay median / max [s] "
        "| factor error median / max |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for case, c in doc["faults"].items():
        delay = "-" if c["delay_median_s"] is None else f"{c['delay_median_s']:.1f} / {c['delay_max_s']:.1f}"
        err = "-"
        if c["factor_error_median"] is not None:
            err = f"{c['factor_error_median']:.3f} / {c['factor_error_max']:.3f}"
        lines.append(
            f"| {case} | {c['runs']} | {c['found_on_sensor']} | {c['kind_named']} | {c['other_sensor_flagged']} "
            f"| {delay} | {err} |"
        )
    lines += [
        "",
        "By road (every gain and inversion case):",
        "",
        "| road | runs | found on the sensor | another sensor flagged after the onset |",
    ]
    lines += ["| --- | --- | --- | --- |"]
    for road, c in doc["faults_by_road"].items():
        lines.append(f"| {road} | {c['runs']} | {c['found_on_sensor']} | {c['other_sensor_flagged']} |")
    b = doc["bias_steps"]
    lines += [
        "",
        f"Bias steps of 5 m/s^2 from {ONSET_S:g} s: {b['with_a_gain_finding']} of {b['runs']} runs with a gain-test "
        f"finding; {b['level_interval_on_the_sensor']} with a level-test (bias) interval on the biased sensor.",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--healthy-runs", type=int, default=48)
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--calibration", action="store_true", help="the calibration drives, seeds from 93000")
    parser.add_argument("--summarise", action="store_true", help="summarise the runs already written again")
    args = parser.parse_args()
    name = "car_gain_calibration" if args.calibration else "car_gain"
    if args.summarise:
        doc = json.loads((RESULTS / f"{name}.json").read_text())
        doc.update(_summarise(doc["per_run"]))
        (RESULTS / f"{name}.json").write_text(json.dumps(doc, indent=2) + "\n")
        (RESULTS / f"{name}.md").write_text(markdown(doc))
        print(markdown(doc))
        return
    seed = CALIBRATION_SEED0 if args.calibration else SEED0
    # Round by round, so that a run stopped early has every case: each round one drive
    # of every fault case, a share of the healthy drives and every fourth round the
    # bias steps.
    jobs: list[tuple[str, int, str | None, float]] = []
    healthy = 0
    for k in range(max(args.seeds, 1)):
        cases = [c for c in FAULTS if c != BIAS or k % 4 == 0] if args.seeds else []
        for case in cases:
            for corner in CORNERS:
                jobs.append((case, seed, corner, FAULT_S))
                seed += 1
        share = -(-args.healthy_runs * (k + 1) // max(args.seeds, 1)) - healthy
        for _ in range(min(share, args.healthy_runs - healthy)):
            jobs.append(("healthy", seed, None, args.duration))
            seed += 1
            healthy += 1
    start = time.perf_counter()
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()

    def write(runs: list[dict], partial: bool) -> dict:
        doc = {
            "benchmark": "genesis_coupe_car on the full-car simulator, analysed as analyze --vehicle genesis_coupe_car",
            "commit": commit,
            "args": " ".join(sys.argv[1:]),
            "onset_s": ONSET_S,
            "seed0": CALIBRATION_SEED0 if args.calibration else SEED0,
            "runs_done": f"{len(runs)}/{len(jobs)}" + (" (partial)" if partial else ""),
            **_summarise(runs),
            "per_run": runs,
            "wall_s": time.perf_counter() - start,
        }
        (RESULTS / f"{name}.json").write_text(json.dumps(doc, indent=2) + "\n")
        (RESULTS / f"{name}.md").write_text(markdown(doc))
        return doc

    runs = []
    with ProcessPoolExecutor(args.workers) as pool:
        for r in pool.map(run, jobs):
            runs.append(r)
            print(f"{len(runs)}/{len(jobs)} runs, {time.perf_counter() - start:.0f} s", file=sys.stderr, flush=True)
            if len(runs) % 10 == 0:  # what is done so far survives a stop
                write(runs, True)
    doc = write(runs, False)
    print(json.dumps({k: v for k, v in doc.items() if k != "per_run"}, indent=2))


if __name__ == "__main__":
    main()
