"""Gain faults on one corner found with the logged damper command (issue 27, item 8).

Gains of 1.5 and 0.6 on the body and on the wheel sensor from 10 s, and healthy drives,
all with the damper command channel logged: genesis_coupe (Table I) with suspscan's
command channel named (N s/m, the ``[damper]`` defaults), every real-car effect
(``effects=("all",)``), 40 s drives. Each seed takes its road (ISO 8608 B at 90 km/h,
C at 40, E at 30, bumps at 30: none of them a calibration road), its controller and its
rate (100, 500, 1000 Hz) in turn. Seeds 96000+ (disjoint from training, the held-out
sets and every calibration, 95000+ included): the four cases share seeds 96000+, the
gravity cases (1.5 on the body and 0.6 on the wheel, both channels reporting +g at
rest) take 96200+, the healthy drives 96500+. Each drive is written as MCAP by the real
writer and analysed by ``suspscan.analyze``.

Per case: found (the headline verdict of the faulty sensor is ``fault`` of kind
``gain`` from the damper-command gain test), the sensors named (the pair where neither
channel carries gravity), the factor's error on the faulty sensor, the delay from the
onset to the first detection, and the excitation (band RMS of the body reading) of the
windows judged. Healthy drives: every flagged interval of a sensor by the gain test is a
false alarm on it (a finding on the pair counts on both), per sensor and hour with the
95 % upper bound
(:func:`~suspscan.diagnosis.metrics.false_alarm_upper_bound`); also any headline fault.

Written to ``results/damper_gain.json`` and ``results/damper_gain.md``.

    python benchmarks/damper_gain.py [--seeds 20] [--healthy 24] [--gravity-seeds 10] [--workers 1]
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

import suspscan
from suspscan.config.vehicle import load_vehicle
from suspscan.diagnosis.damper_gain import WINDOW_S, limit
from suspscan.diagnosis.metrics import false_alarm_upper_bound
from suspscan.simulation.dampers import CONTROLLERS
from suspscan.simulation.faults import parse_fault
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.roads import parse_road

ROADS = ("iso:B@90", "iso:C@40", "iso:E@30", "bumps@30")
RATES = (100.0, 500.0, 1000.0)
DURATION_S = 40.0
ONSET_S = 10.0
SEED0 = 96000
CASES = ("sprung:gain:1.5", "sprung:gain:0.6", "unsprung:gain:1.5", "unsprung:gain:0.6")
GRAVITY_CASES = ("sprung:gain:1.5", "unsprung:gain:0.6")
"""Run again with both channels reporting gravity (+g at rest): the static level names the sensor."""
HERE = Path(__file__).resolve().parent


def setting(seed: int) -> tuple[str, str, float]:
    """The road, controller and rate of a seed: each in turn."""
    return ROADS[seed % len(ROADS)], CONTROLLERS[(seed // len(ROADS)) % len(CONTROLLERS)], RATES[seed % len(RATES)]


def one_run(job: tuple[str | None, int, bool]) -> dict:
    """Simulate, write and analyse one drive (``case`` None: healthy; ``gravity``: the
    channels report gravity)."""
    from calibrate_damper_gain import with_command

    case, seed, gravity = job
    road, controller, rate = setting(seed)
    vehicle = with_command(load_vehicle("genesis_coupe"))
    faults = [parse_fault(f"{case}@{ONSET_S:g}")] if case else []
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "drive.mcap"
        simulate_log(vehicle, parse_road(road), log, DURATION_S, rate, controller, faults=faults, seed=seed,
                     effects=("all",), gravity=gravity)  # fmt: skip
        corner = suspscan.analyze(log, vehicle).corners["rig"]
    test = corner.verdict_input.prepared["damper_gain"]
    f = test.fits
    spans = corner.intervals["damper_gain"]
    out = {
        "case": (case or "healthy") + (" +g" if gravity else ""),
        "seed": seed,
        "gravity": gravity,
        "road": road,
        "controller": controller,
        "rate_hz": rate,
        "windows": int(len(f.time_s)),
        "decided": int(f.decided.sum()),
        "excitation_median": float(np.median(f.excitation[f.decided])) if f.decided.any() else None,
        "max_abs_ln_ratio": float(np.abs(np.log(f.ratio[f.decided])).max()) if f.decided.any() else None,
        "gain_intervals": {s: [list(x) for x in v] for s, v in spans.items()},
        "status": {s: v.status for s, v in corner.verdicts.items()},
        "kind": {s: v.kind for s, v in corner.verdicts.items()},
        "size": {s: v.size for s, v in corner.verdicts.items()},
        "detected_by": {s: list(v.detected_by) for s, v in corner.verdicts.items()},
        "first_detection_s": {s: v.first_detection_s for s, v in corner.verdicts.items()},
        "onset_s": {s: v.onset_s for s, v in corner.verdicts.items()},
    }
    if case:
        sensor, _, factor = case.split(":")
        v = corner.verdicts[sensor]
        found = v.status == "fault" and v.kind == "gain" and "damper_gain" in v.detected_by
        after = f.decided & (f.time_s >= ONSET_S + WINDOW_S)  # windows wholly after the onset
        out |= {
            "sensor": sensor,
            "factor": float(factor),
            "found": bool(found),
            "named": [s for s in spans if spans[s]],
            "factor_error": abs(v.size - float(factor)) if found and v.size is not None else None,
            "delay_s": (v.first_detection_s - ONSET_S) if found else None,
            "excitation_after_onset": float(np.median(f.excitation[after])) if after.any() else None,
        }
    return out


def table(runs: list[dict], hours: float) -> list[str]:
    lines = [
        "| case | runs | found (kind gain, by the damper-command test) | pair named | factor error median / max "
        "| delay median / 95th pct / max [s] | excitation median [m/s^2] | faulty sensor alone named |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for case in [*CASES, *(f"{c} +g" for c in GRAVITY_CASES)]:
        mine = [r for r in runs if r["case"] == case]
        if not mine:
            continue
        found = [r for r in mine if r["found"]]
        errors = [r["factor_error"] for r in found]
        delays = [r["delay_s"] for r in found]
        pair = sum(r["named"] == ["sprung", "unsprung"] for r in found)
        alone = sum(r["named"] == [r["sensor"]] for r in found)
        ex = [r["excitation_after_onset"] for r in mine if r["excitation_after_onset"] is not None]
        err = f"{np.median(errors):.3f} / {max(errors):.3f}" if errors else "-"
        dl = f"{np.median(delays):.1f} / {np.percentile(delays, 95):.1f} / {max(delays):.1f}" if delays else "-"
        exc = f"{np.median(ex):.2f}" if ex else "-"
        lines.append(f"| {case} | {len(mine)} | {len(found)} | {pair} | {err} | {dl} | {exc} | {alone} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--healthy", type=int, default=24)
    parser.add_argument("--gravity-seeds", type=int, default=10)
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    jobs = [(case, SEED0 + i, False) for case, i in itertools.product(CASES, range(args.seeds))]
    jobs += [(case, SEED0 + 200 + i, True) for case, i in itertools.product(GRAVITY_CASES, range(args.gravity_seeds))]
    jobs += [(None, SEED0 + 500 + i, False) for i in range(args.healthy)]
    started = time.time()
    with ProcessPoolExecutor(args.workers) as pool:
        runs = list(pool.map(one_run, jobs))
    elapsed = time.time() - started
    healthy = [r for r in runs if r["case"] == "healthy"]
    hours = len(healthy) * DURATION_S / 3600
    strays = [r["max_abs_ln_ratio"] for r in healthy if r["max_abs_ln_ratio"] is not None]
    # Per sensor, as the budget counts: a finding on the pair is an alarm on each.
    alarms = {s: sum(len(r["gain_intervals"][s]) for r in healthy) for s in ("sprung", "unsprung")}
    headline = {s: sum(r["status"][s] == "fault" for r in healthy) for s in ("sprung", "unsprung")}
    bound = {s: false_alarm_upper_bound(n, hours) for s, n in alarms.items()}
    commit = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True, cwd=HERE)
    doc = {
        "commit": commit.stdout.strip(),
        "command": f"python benchmarks/damper_gain.py --seeds {args.seeds} --healthy {args.healthy} "
        f"--gravity-seeds {args.gravity_seeds} --workers {args.workers}",
        "elapsed_s": elapsed,
        "limit_ratio": float(np.exp(limit())),
        "healthy": {
            "runs": len(healthy),
            "hours": hours,
            "gain_test_alarms": alarms,
            "upper_95_per_h": bound,
            "headline_faults": headline,
        },
        "runs": runs,
    }
    (HERE / "results" / "damper_gain.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    lines = [
        "# Gain faults with the damper command logged",
        "",
        f"`{doc['command']}` at commit {doc['commit']}, {elapsed / 60:.1f} min; genesis_coupe with the damper "
        f"command channel, every effect, {DURATION_S:g} s drives, faults from {ONSET_S:g} s; roads "
        f"{', '.join(ROADS)}, every controller, 100/500/1000 Hz in turn; limit: a pair ratio beyond "
        f"{doc['limit_ratio']:.3f} or below {1 / doc['limit_ratio']:.3f}.",
        "",
        *table([r for r in runs if r["case"] != "healthy"], hours),
        "",
        f"Healthy drives with the channel: {len(healthy)} ({hours:.2f} h); gain-test alarms body / wheel "
        f"{alarms['sprung']} / {alarms['unsprung']} (95 % upper bound {bound['sprung']:.2f} / "
        f"{bound['unsprung']:.2f} per hour); headline faults body / wheel {headline['sprung']} / "
        f"{headline['unsprung']}. Largest healthy |ln rho| of a decided window: "
        f"{max(strays):.3f} (limit {limit():.3f}); {len(healthy) - len(strays)} drives had no decided window.",
        "",
        "Without gravity on the channels a gain found is put on the pair (both sensors named, each with the "
        "factor it would have); the rows marked +g have both channels reporting gravity, whose static level "
        "names the sensor. The factor error is the faulty sensor's. The delay counts from the onset to the "
        "first detection (the end of the first flagged 8 s window).",
    ]
    (HERE / "results" / "damper_gain.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
