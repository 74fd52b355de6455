"""Held-out benchmark of the layouts besides the paper's pair (issue 28): the level test
of each layout's own FIO on healthy drives and on biases.

Drives disjoint from the calibration (``benchmarks/calibrate_layouts.py``): seeds 1-999
(the calibration's are 1001+), speeds and loads it did not use (loads 0.9 and 1.1, ISO
8608 A-E at other speeds, bumps at 20 km/h), groundhook and random damper control (the
calibration covers every controller), 60 s at 500 Hz, every training vehicle, every road
in turn. Each healthy drive is judged by every layout at once (the same drive measured
by all three sensors), so the healthy hours count per layout; a false alarm is each run
of flagged samples.

Biases, on the first ``--seeds`` healthy drives of each road (so ``--seeds`` runs per
road and case, signs alternating): each of :data:`SIZES` on each sensor from t = 30 s,
one bias per run, by superposition on the healthy drive's judged residuals
(:func:`step_response`; exact, the test being linear, and checked against the direct path
on one drive per road: ``superposition_check``). Found when the sensor's level test flags within 10 s (and, a column
of its own, within 30 s, the drive's end) of the onset, on the right sensor, with no
flag on another sensor of the layout before it and none before the onset
(``flagged_within_10_s_any_order``: the sensor's own flag within 10 s, whatever flagged first).

The level test runs as the product runs it (:func:`suspscan.diagnosis.layout.level_test`
with the committed calibration), on the simulator's arrays; the integrity checks and the
log readers are not part of this benchmark (``benchmarks/layouts_integrity.py``).

Writes ``benchmarks/results/layouts_heldout.json`` (and ``.md``) and the measured detection the layout
table states (``"heldout"`` of ``suspscan/diagnosis/models/layout_limits.json``, tied to
the limits it was measured with).

    python benchmarks/layouts_heldout.py [--hours 5] [--seeds 20] [--workers 2]
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from concurrent.futures import ProcessPoolExecutor
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.config.vehicle import load_vehicle
from suspscan.datatypes import OUTPUTS
from suspscan.diagnosis.layout import (
    FOUND_SHARE,
    excitation,
    judged_residuals,
    layout_key,
    layout_limits,
    level_test,
    limits_digest,
    nearest_window,
    window_limits,
)
from suspscan.diagnosis.metrics import false_alarm_upper_bound
from suspscan.evaluation.training import TRAINING_VEHICLES
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road

RATE = 500.0
DURATION_S = 60.0
ONSET_S = 30.0
WITHIN_S = (10.0, 30.0)
DEFLECTION_NOISE_M = 2e-4
ROADS = ("iso:A@90", "iso:B@70", "iso:B@120", "iso:C@50", "iso:C@100", "iso:D@40", "iso:D@60", "iso:E@20", "bumps@20")
LOADS = (0.9, 1.1)
CONTROLLERS = ("groundhook", "random")
LAYOUTS = [c for k in (1, 2, 3) for c in itertools.combinations(OUTPUTS, k) if "deflection" in c]
SIZES = {"sprung": (0.5, 1.0), "unsprung": (0.5, 1.0), "deflection": (0.005, 0.01, 0.02)}
"""The biases tried on each sensor, each on its own run. [m/s^2, m/s^2, m]"""
OUT = Path(__file__).resolve().parent / "results" / "layouts_heldout.json"
LIMITS = Path(__file__).resolve().parents[1] / "suspscan" / "diagnosis" / "models" / "layout_limits.json"


def drive(vehicle_name: str, road: str, load: float, controller: str, seed: int) -> dict[str, np.ndarray]:
    vehicle = load_vehicle(vehicle_name)
    sim = simulate(vehicle, parse_road(road), DURATION_S, RATE, controller, sprung_mass_scale=load, seed=seed)
    noise = DEFLECTION_NOISE_M * np.random.default_rng([seed, 7]).standard_normal(len(sim.time_s))
    return {"sprung": sim.measured[:, 0], "unsprung": sim.measured[:, 1], "deflection": sim.state[:, 0] + noise}


def flags(vehicle_name: str, layout: tuple[str, ...], y: dict[str, np.ndarray]) -> np.ndarray:
    """The level test's flags (N, p) of one layout on one drive."""
    signals = np.column_stack([y[o] for o in layout])
    return level_test(load_vehicle(vehicle_name), layout, signals, RATE)[2]


@cache
def step_response(vehicle_name: str, layout: tuple[str, ...], sensor: str, n: int) -> np.ndarray:
    """The judged residuals (windows, N, p) of a unit step on ``sensor`` at the onset alone
    (every other signal zero). The level test's residual is linear in the signals (the
    FIO, its start fitted over the warm-up, the low-pass, the baseline before the onset
    and the means), so a biased drive's is the healthy drive's plus the bias times this:
    one FIO run per drive, not one per bias. [m/s^2 or m per unit]"""
    step = np.zeros((n, len(layout)))
    step[int(ONSET_S * RATE) :, layout.index(sensor)] = 1.0
    return judged_residuals(load_vehicle(vehicle_name), layout, step, RATE)


def biased_flags(
    vehicle_name: str, layout: tuple[str, ...], y: dict[str, np.ndarray], healthy: np.ndarray, sensor: str, bias: float
) -> np.ndarray:
    """The level test's flags (N, p) with ``bias`` on ``sensor`` from the onset, by
    superposition on the healthy drive's judged residuals ``healthy``; the excitation is
    the biased signals' own (the step passes the high-pass for a moment)."""
    signals = np.column_stack([y[o] for o in layout])
    signals[int(ONSET_S * RATE) :, layout.index(sensor)] += bias
    judged = healthy + bias * step_response(vehicle_name, layout, sensor, len(signals))
    limit = window_limits(layout_key(layout), layout, excitation(layout, signals, RATE))
    return nearest_window(judged, limit)[2]


def delay_of(f: np.ndarray, layout: tuple[str, ...], sensor: str, isolated: bool = True) -> float | None:
    """The delay of ``sensor``'s first flag after the onset [s]; None when a flag came
    before the onset, or none came, or (``isolated``) another sensor of the layout flagged first."""
    start = int(ONSET_S * RATE)
    if f[:start].any():
        return None
    first = [np.flatnonzero(f[start:, k])[:1] for k in range(len(layout))]
    mine = first[layout.index(sensor)]
    if not len(mine):
        return None
    if isolated and any(len(x) and x[0] < mine[0] for k, x in enumerate(first) if layout[k] != sensor):
        return None
    return float(mine[0] / RATE)


def case(job: tuple[str, str, float, str, int, bool]) -> dict[str, Any]:
    """One drive: per layout and sensor, its false alarms healthy (each run of flags one);
    with ``biased``, per sensor, size and layout holding it, the delay of its flag [s],
    and on the first biased drive the largest difference between the superposed and the
    directly computed flags (the check that superposition is the product's path)."""
    name, road, load, controller, seed, biased = job
    vehicle = load_vehicle(name)
    y = drive(name, road, load, controller, seed)
    out: dict[str, Any] = {"healthy": {}, "faults": []}
    judged = {}
    for layout in LAYOUTS:
        signals = np.column_stack([y[o] for o in layout])
        judged[layout] = judged_residuals(vehicle, layout, signals, RATE)
        f = nearest_window(
            judged[layout], window_limits(layout_key(layout), layout, excitation(layout, signals, RATE))
        )[2]
        rising = np.diff(f.astype(np.int8), axis=0, prepend=0) == 1
        out["healthy"][layout_key(layout)] = {o: int(rising[:, k].sum()) for k, o in enumerate(layout)}
    if not biased:
        return out
    sign = 1.0 if seed % 2 else -1.0
    for sensor, sizes in SIZES.items():
        for size in sizes:
            delays, own = {}, {}
            for lay in (lay for lay in LAYOUTS if sensor in lay):
                f = biased_flags(name, lay, y, judged[lay], sensor, sign * size)
                delays[layout_key(lay)] = delay_of(f, lay, sensor)
                own[layout_key(lay)] = delay_of(f, lay, sensor, isolated=False)
            out["faults"].append({"sensor": sensor, "size": size, "sign": sign, "delays": delays, "own": own})
    if seed <= len(ROADS):  # the first drive of each road: the direct path, for the check
        lay = LAYOUTS[-1]
        z = dict(y)
        z["deflection"] = y["deflection"].copy()
        z["deflection"][int(ONSET_S * RATE) :] += sign * SIZES["deflection"][0]
        direct = flags(name, lay, z)
        superposed = biased_flags(name, lay, y, judged[lay], "deflection", sign * SIZES["deflection"][0])
        out["superposition_check"] = {"samples_differing": int((direct != superposed).sum()), "samples": direct.size}
    return out


def found(delays: list[float | None], within: float) -> dict[str, Any]:
    """Runs found within ``within`` seconds, their share and delays. [-, s]"""
    hit = [d for d in delays if d is not None and d <= within]
    return {
        "found": len(hit),
        "share": round(len(hit) / len(delays), 3) if delays else None,
        "delay_median_s": round(float(np.median(hit)), 2) if hit else None,
        "delay_p95_s": round(float(np.percentile(hit, 95)), 2) if hit else None,
    }


def smallest(entry: dict[str, Any], within: str) -> float | None:
    """The smallest size found in >= :data:`FOUND_SHARE` of runs within ``within``. [m/s^2 or m]"""
    ok = [float(s) for s, v in entry.items() if v[within]["share"] is not None and v[within]["share"] >= FOUND_SHARE]
    return min(ok) if ok else None


NAMES = {"sprung": "body", "unsprung": "wheel", "deflection": "ride height"}


def _size(sensor: str, size: float | str | None) -> str:
    if size is None:
        return "none tried"
    return f"{float(size) * 1000:g} mm" if sensor == "deflection" else f"{float(size):g} m/s^2"


def render(doc: dict[str, Any]) -> str:
    """The results as markdown: per layout and sensor, the false alarms, each size found
    within 10 s and 30 s with the delays, and per road the 5 mm / 0.5 m/s^2 bias."""
    lines = [
        "# Layouts held out",
        "",
        f"Command: `{doc['command']}` ({doc['wall_s']:g} s). Level test settings and limits: "
        "`suspscan/diagnosis/models/layout_limits.json` (copied under `calibration`).",
        "",
        "| layout | sensor | false alarms (95 % bound /h) | bias | found within 10 s | delay median / p95 [s] "
        "| found within 30 s | delay median / p95 [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, entry in doc["layouts"].items():
        for o, e in entry.items():
            for size, v in e["sizes"].items():
                a, b = v["within_10_s"], v["within_30_s"]
                lines.append(
                    f"| {key} | {NAMES[o]} | {e['false_alarms']} in {e['healthy_hours']:g} h "
                    f"({e['false_alarms_per_hour_upper_95']:g}) | {_size(o, size)} | {a['found']}/{v['runs']} | "
                    f"{a['delay_median_s']} / {a['delay_p95_s']} | {b['found']}/{v['runs']} | "
                    f"{b['delay_median_s']} / {b['delay_p95_s']} |"
                )
    roads = doc["roads"]
    lines += [
        "",
        "Per road: found within 10 s (within 30 s) of the runs, and the delay median within 10 s [s].",
        "",
        "| layout | sensor | bias | " + " | ".join(roads) + " |",
        "|---|---|---|" + "---|" * len(roads),
    ]
    for key, entry in doc["layouts"].items():
        for o, e in entry.items():
            for size, v in e["sizes"].items():
                cells = []
                for r in roads:
                    a, b = v["by_road"][r]["within_10_s"], v["by_road"][r]["within_30_s"]
                    n = doc.get("seeds_per_road") or int(doc["command"].split("--seeds ")[1].split()[0])
                    cells.append(f"{a['found']}/{n} ({b['found']}) {a['delay_median_s'] or '-'}")
                lines.append(f"| {key} | {NAMES[o]} | {_size(o, size)} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"Smallest bias found in >= {doc['found_share']:.0%} of runs over every road (within 10 s / 30 s), and the "
        "roads where no size tried reaches it within 10 s:",
        "",
    ]
    for key, entry in doc["layouts"].items():
        for o, e in entry.items():
            s = e["smallest_found_95"]
            worst = [r for r, x in e["smallest_found_95_by_road"].items() if x is None]
            lines.append(
                f"- {key}, {NAMES[o]}: {_size(o, s['within_10_s'])} / {_size(o, s['within_30_s'])}"
                + (f"; not within 10 s on {', '.join(worst)}" if worst else "")
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=5.0)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--render", action="store_true", help="only rewrite the markdown from the JSON")
    args = parser.parse_args()
    if args.render:
        OUT.with_suffix(".md").write_text(render(json.loads(OUT.read_text(encoding="utf-8"))), encoding="utf-8")
        return
    t0 = time.perf_counter()
    # Every road in turn, the vehicle, load and controller cycling within it.
    others = list(itertools.product(TRAINING_VEHICLES, LOADS, CONTROLLERS))
    n = int(np.ceil(args.hours * 3600 / DURATION_S))
    jobs = []
    for i in range(n):
        road, k = ROADS[i % len(ROADS)], i // len(ROADS)
        v, load, c = others[k % len(others)]
        jobs.append((v, road, load, c, 1 + i, k < args.seeds))
    assert jobs[-1][4] < 1000, "held-out seeds are 1-999"
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(case, jobs, chunksize=2))
    hours = n * DURATION_S / 3600
    summary: dict[str, dict] = {}
    for layout in LAYOUTS:
        key = layout_key(layout)
        entry: dict[str, dict] = {}
        for o in layout:
            alarms = sum(r["healthy"][key][o] for r in results)
            sizes: dict[str, Any] = {}
            for size in SIZES[o]:
                runs = [(j, f) for j, r in zip(jobs, results, strict=True) for f in r["faults"]]
                mine = [(j, f["delays"][key]) for j, f in runs if f["sensor"] == o and f["size"] == size]
                own = [f["own"][key] for _, f in runs if f["sensor"] == o and f["size"] == size]
                sizes[f"{size:g}"] = {
                    "runs": len(mine),
                    "flagged_within_10_s_any_order": found(own, 10.0)["found"],
                    **{f"within_{w:g}_s": found([d for _, d in mine], w) for w in WITHIN_S},
                    "by_road": {
                        road: {f"within_{w:g}_s": found([d for j, d in mine if j[1] == road], w) for w in WITHIN_S}
                        for road in ROADS
                    },
                }
            entry[o] = {
                "healthy_hours": round(hours, 2),
                "false_alarms": alarms,
                "false_alarms_per_hour_upper_95": round(false_alarm_upper_bound(alarms, hours), 3),
                "sizes": sizes,
                "smallest_found_95": {f"within_{w:g}_s": smallest(sizes, f"within_{w:g}_s") for w in WITHIN_S},
                "smallest_found_95_by_road": {
                    road: smallest({s: v["by_road"][road] for s, v in sizes.items()}, "within_10_s") for road in ROADS
                },
            }
        summary[key] = entry
    limits = layout_limits()
    doc = {
        "command": f"python benchmarks/layouts_heldout.py --hours {args.hours:g} --seeds {args.seeds} "
        f"--workers {args.workers}",
        "wall_s": round(time.perf_counter() - t0, 1),
        "drive_s": DURATION_S,
        "onset_s": ONSET_S,
        "rate_hz": RATE,
        "roads": list(ROADS),
        "loads": list(LOADS),
        "controllers": list(CONTROLLERS),
        "vehicles": list(TRAINING_VEHICLES),
        "sizes": {o: list(s) for o, s in SIZES.items()},
        "false_alarm_counting": "every run of flagged samples on a healthy drive is one false alarm",
        "found_share": FOUND_SHARE,
        "seeds_per_road": args.seeds,
        "superposition_check": [r["superposition_check"] for r in results if "superposition_check" in r],
        "calibration": {k: limits[k] for k in ("test", "observer", "limits", "provenance")},
        "layouts": summary,
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    OUT.with_suffix(".md").write_text(render(doc), encoding="utf-8")
    # What the layout table states, tied to the limits it was measured with.
    model = json.loads(LIMITS.read_text(encoding="utf-8"))
    model["heldout"] = {
        "limits_sha256": limits_digest(model["limits"]),
        "results": "benchmarks/results/layouts_heldout.json",
        "command": doc["command"],
        "healthy_hours": round(hours, 2),
        "false_alarms": {k: {o: e["false_alarms"] for o, e in v.items()} for k, v in summary.items()},
        "smallest_found_95": {k: {o: e["smallest_found_95"] for o, e in v.items()} for k, v in summary.items()},
        "smallest_found_95_by_road": {
            k: {o: e["smallest_found_95_by_road"] for o, e in v.items()} for k, v in summary.items()
        },
    }
    LIMITS.write_text(json.dumps(model, indent=1) + "\n", encoding="utf-8")
    print(json.dumps(model["heldout"], indent=1))


if __name__ == "__main__":
    main()
