"""Held-out evaluation of every fault kind: detected, on the right sensor, named right,
and how fast.

A case is one (kind, sensor, level). Each case has 24 runs with their own seeds: eight
roads (ISO A-D, bumps, and the paper's Table II rig roads sine, sweep and rect) at 100
Hz, 500 Hz and 1 kHz, cycling over the built-in vehicles and the four controllers.
Drives start mid-drive; rig runs start at rest. Each run is 30 s with the fault from
10 s, written as a labelled CSV log and analysed whole. Seeds count from
``FIRST_SEED``, apart from training's and the other held-out sets'.

Per run: *detected* when the headline verdict of the faulty sensor is ``fault`` with a
verdict-detector interval starting at or after the onset (a flat line from 0.25 s
before: it is dated from its first flat sample, and a stuck sensor holds the sample
before the onset); the *delay* runs from the
onset to when the first such interval was confirmed (its first flag the interval
rule's minimum duration after its start, :meth:`VerdictDetector.confirmed_s`); *named*
when the verdict's kind is the fault's; *isolated* when no verdict detector flagged the
healthy sensor at all; the *onset error* is the estimated onset's distance from the true
one. For a drift the delay counts from when its offset reaches 0.25
m/s^2 (5 s at 0.05 m/s^2/s).

Writes ``benchmarks/results/fault_kinds.json`` and ``fault_kinds.md``.

    python benchmarks/fault_kinds.py [--workers 2] [--only TEXT]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.config.vehicle import builtin_vehicles, load_vehicle
from suspscan.diagnosis.corner import diagnose
from suspscan.diagnosis.verdict import VERDICT_DETECTORS
from suspscan.evaluation.training import MID_DRIVE_S, Scenario, write_scenario_log
from suspscan.simulation.faults import SENSORS, parse_fault

RESULTS = Path(__file__).parent / "results"
ROADS = ("iso:A@100", "iso:B@80", "iso:C@60", "iso:D@40", "bumps@40", "sine", "sweep", "rect")
RATES = (100.0, 500.0, 1000.0)
CONTROLLERS = ("passive", "skyhook", "groundhook", "random")
ONSET_S = 10.0
FIRST_SEED = 50000
"""Seeds count from here. The first run, from 40000 at commit c773084, showed the spike
test firing on rig-profile corners at 100 Hz; the floor it then got (``SPIKE_JERK``) is
judged on these fresh seeds."""
EARLY_S = 0.25  # a flat line is dated from its first flat sample: a stuck sensor holds the one before the onset [s]


@dataclass(frozen=True)
class Case:
    """One (kind, sensor, level) and its target: found within ``within_s`` of
    ``delay_from_s`` after the onset, named ``kind``; ``roads`` limits the runs."""

    name: str
    spec: str  # fault spec with {sensor}, at the onset
    kind: str
    within_s: float
    roads: tuple[str, ...] = ROADS
    gravity: bool = False
    delay_from_s: float = 0.0
    repeats: int = 1  # runs per road and rate


def cases() -> list[Case]:
    out = [
        Case("body noise 0.032/rtHz", "sprung:noise:0.032/rtHz", "noise", 2.0),
        Case("wheel noise 0.32/rtHz", "unsprung:noise:0.32/rtHz", "noise", 3.0),
        Case("wheel noise 0.13/rtHz (Table II roads)", "unsprung:noise:0.13/rtHz", "noise", 3.0, ROADS[5:], repeats=3),
    ]
    for sensor, who in (("sprung", "body"), ("unsprung", "wheel")):
        out += [
            Case(f"{who} stuck", f"{sensor}:stuck", "stuck", 2.0),
            Case(f"{who} spikes 20", f"{sensor}:spikes:20", "spikes", 2.0),
            Case(f"{who} inversion (+g channel)", f"{sensor}:inversion", "inversion", 3.0, gravity=True),
            Case(f"{who} inversion (gravity-free)", f"{sensor}:inversion", "inversion", 3.0),
            Case(f"{who} dropout 0.3", f"{sensor}:dropout:0.3", "dropout", 3.0),
            Case(f"{who} drift 0.05", f"{sensor}:drift:0.05", "drift", 3.0, delay_from_s=5.0),
            Case(f"{who} gain 1.5", f"{sensor}:gain:1.5", "gain", 10.0),
            Case(f"{who} gain 0.6", f"{sensor}:gain:0.6", "gain", 10.0),
            Case(f"{who} loss", f"{sensor}:loss", "loss", 2.0),
            Case(f"{who} bias 0.5", f"{sensor}:bias:0.5", "bias", 3.0),
        ]
    return out


def scenarios(case: Case, first_seed: int) -> list[Scenario]:
    vehicles = builtin_vehicles()
    out = []
    for road in case.roads:
        for rate in RATES:
            for _ in range(case.repeats):
                i = len(out)
                drive = road.startswith(("iso", "bumps"))
                out.append(
                    Scenario(
                        vehicle=vehicles[(first_seed + i) % len(vehicles)],
                        road=road,
                        controller=CONTROLLERS[(first_seed + i) % len(CONTROLLERS)],
                        load=1.0,
                        noise=1.0,
                        faults=(parse_fault(f"{case.spec}@{ONSET_S:g}"),),
                        seed=first_seed + i,
                        rate_hz=rate,
                        start_s=MID_DRIVE_S if drive else 0.0,
                        case=case.name,
                        gravity=case.gravity,
                    )
                )
    return out


def one(args: tuple[Case, Scenario, str]) -> dict[str, Any]:
    case, s, workdir = args
    vehicle = load_vehicle(s.vehicle)
    path = Path(workdir) / f"run{s.seed}.csv"
    write_scenario_log(s, vehicle, path)
    d = diagnose(path, vehicle)
    path.unlink()
    faulty = s.faults[0].sensor
    k = SENSORS.index(faulty)
    healthy = SENSORS[1 - k]
    v = d.verdicts[faulty]
    confirmed = [
        VERDICT_DETECTORS[name].confirmed_s(d.verdict_input, k, a)
        for name in d.verdict_input.prepared  # the detectors that ran (the damper test needs its channel)
        for a, _ in d.intervals[name][faulty]
        if a >= ONSET_S - EARLY_S
    ]
    detected = v.status == "fault" and bool(confirmed)
    return {
        "case": case.name,
        "scenario": s.to_dict(),
        "detected": detected,
        "delay_s": (min(confirmed) - ONSET_S - case.delay_from_s) if detected else None,
        "kind": v.kind,
        "onset_error_s": (v.onset_s - ONSET_S) if detected and v.onset_s is not None else None,
        "onset_uncertainty_s": v.onset_uncertainty_s,
        "size": v.size,
        "size_unit": v.size_unit,
        "detected_by": list(v.detected_by),
        "isolated": not d.intervals["verdict"][healthy],
        "healthy_flagged_by": list(d.verdicts[healthy].detected_by),
    }


def summarise(case: Case, runs: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(runs)
    delays = [r["delay_s"] for r in runs if r["detected"]]
    in_time = sum(1 for x in delays if x <= case.within_s)
    named = sum(1 for r in runs if r["detected"] and r["kind"] == case.kind)
    by_rate = {}
    for rate in RATES:
        mine = [r for r in runs if r["scenario"]["rate_hz"] == rate]
        by_rate[f"{rate:g}"] = sum(1 for r in mine if r["detected"] and r["delay_s"] <= case.within_s)
    dated = [r for r in runs if r["onset_error_s"] is not None]
    errors = [abs(r["onset_error_s"]) for r in dated]
    return {
        "case": case.name,
        "runs": n,
        "onset_error_median_s": float(np.median(errors)) if errors else None,
        "onset_error_p95_s": float(np.percentile(errors, 95)) if errors else None,
        "onset_dated": len(dated),
        "onset_within_stated": sum(1 for r in dated if abs(r["onset_error_s"]) <= r["onset_uncertainty_s"] + 1e-9),
        "detected": len(delays),
        "in_time": in_time,
        "within_s": case.within_s,
        "named": named,
        "isolated": sum(r["isolated"] for r in runs),
        "delay_median_s": float(np.median(delays)) if delays else None,
        "delay_max_s": float(np.max(delays)) if delays else None,
        "in_time_by_rate": by_rate,
        "kinds_named": sorted({str(r["kind"]) for r in runs if r["detected"]}),
    }


def table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| case | runs | detected | in time (target) | 100 / 500 / 1000 Hz in time | named right | isolated "
        "| delay median / max [s] | onset error median / p95 [s] | onset within its stated ± | kinds named |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        per = " / ".join(str(r["in_time_by_rate"][f"{x:g}"]) for x in RATES)
        med = "-" if r["delay_median_s"] is None else f"{r['delay_median_s']:.2f} / {r['delay_max_s']:.2f}"
        err = (
            "-"
            if r["onset_error_median_s"] is None
            else f"{r['onset_error_median_s']:.2f} / {r['onset_error_p95_s']:.2f}"
        )
        lines.append(
            f"| {r['case']} | {r['runs']} | {r['detected']} | {r['in_time']} (<= {r['within_s']:g} s) | {per} | "
            f"{r['named']} | {r['isolated']} | {med} | {err} | {r['onset_within_stated']}/{r['onset_dated']} | "
            f"{', '.join(r['kinds_named'])} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--only", default=None, help="run only the cases whose name contains this")
    args = parser.parse_args()
    start = time.perf_counter()
    jobs = []
    for i, case in enumerate(cases()):
        if args.only is None or args.only in case.name:
            jobs += [(case, s) for s in scenarios(case, FIRST_SEED + 100 * i)]
    with tempfile.TemporaryDirectory() as workdir, ProcessPoolExecutor(args.workers) as executor:
        runs = list(executor.map(one, [(c, s, workdir) for c, s in jobs], chunksize=4))
    rows = [
        summarise(c, [r for r in runs if r["case"] == c.name])
        for c in cases()
        if any(r["case"] == c.name for r in runs)
    ]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    elapsed = time.perf_counter() - start
    doc = {"commit": commit, "elapsed_s": elapsed, "cases": rows, "per_run": runs}
    suffix = "" if args.only is None else "_partial"
    (RESULTS / f"fault_kinds{suffix}.json").write_text(json.dumps(doc, indent=1) + "\n")
    head = f"Commit {commit}; `python benchmarks/fault_kinds.py`; {len(runs)} runs in {elapsed / 60:.1f} min."
    md = f"# Fault kinds, held out\n\n{head}\n\n{table(rows)}\n"
    (RESULTS / f"fault_kinds{suffix}.md").write_text(md)
    print(table(rows))


if __name__ == "__main__":
    main()
