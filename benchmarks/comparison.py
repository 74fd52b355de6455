"""The paper's comparison (issue 30): every method at one false-alarm budget, on the same
drives, with the same scoring.

    python benchmarks/comparison_drives.py --cache /tmp/cmp        # simulate the drives once
    python benchmarks/comparison.py calibrate --cache /tmp/cmp     # thresholds at the budget
    python benchmarks/comparison.py run --cache /tmp/cmp           # held-out, faults, robustness

``calibrate`` runs the calibration drives (10 h, disjoint from training and from the
held-out set) through the product (each drive written as a CSV log and diagnosed by
:func:`suspscan.diagnosis.corner.diagnose`), fits the adaptive threshold's form on them,
and sets each method's threshold per sensor to the least level at which the calibration
drives make at most ``BUDGET_PER_H`` x hours alarms (the product's interval rule; the
low-passed statistics on their running maximum over 20 ms, conservative by at most a
sample's worth, the raw |a| of limit checking at full rate with the limit check's
recurring rule). It writes ``suspscan/diagnosis/models/comparison_thresholds.json``.

``run`` scores every method at those thresholds on the held-out healthy drives (20 h),
on biases (0.5 and 0.2 m/s^2 on each accelerometer, 5 and 10 mm on the ride height, from
t = 30 s, 20 seeds each), and on a robustness sweep of the plant against the config (the
config and every design keep the nominal values): 1 h healthy and 20 seeds of a 0.5 m/s^2
bias on each accelerometer per variant. A bias is found when the method flags the right
sensor between the onset and the drive's end, 30 s later (the log's labels: the metrics
of :mod:`suspscan.diagnosis.metrics`). It writes ``benchmarks/results/comparison.json``,
``comparison.md`` and ``comparison.png``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from comparison_drives import RATE_HZ, ROBUSTNESS, Drive, drives, load  # noqa: E402
from full_car import ROADS as CAR_ROADS  # noqa: E402  (the whole car's benchmark drives)

from suspscan.config.vehicle import load_vehicle  # noqa: E402
from suspscan.datatypes import SENSORS, SensorLog  # noqa: E402
from suspscan.diagnosis.adaptive import AdaptiveThreshold, fit_adaptive_threshold  # noqa: E402
from suspscan.diagnosis.comparison import (  # noqa: E402
    BUDGET_PER_H,
    METHODS,
    RULE,
    RULES,
    SCHEMA,
    Thresholds,
    compared_intervals,
    corner_input,
    excitation,
    load_thresholds,
    sequential_sha256,
    statistics,
    thresholds_path,
)
from suspscan.diagnosis.corner import DETECTORS, diagnose  # noqa: E402
from suspscan.diagnosis.evaluator import intervals_from_indicator  # noqa: E402
from suspscan.diagnosis.metrics import false_alarm_upper_bound, pool, score  # noqa: E402
from suspscan.formats import write_log  # noqa: E402
from suspscan.simulation.faults import label_events  # noqa: E402

ONSET_S = 30.0
DOWNSAMPLE = 10  # 500 Hz -> 50 Hz running maxima for the calibration's pooled statistics
FULL_RATE = ("limit_check",)  # statistics the calibration keeps at the log's rate
RESULTS = Path(__file__).resolve().parent / "results"
FAULT_CASES = [
    ("sprung", 0.5),
    ("unsprung", 0.5),
    ("sprung", 0.2),
    ("unsprung", 0.2),
    ("deflection", 0.005),
    ("deflection", 0.010),
]


@dataclass(frozen=True)
class Case:
    drive: Drive
    sensor: str | None = None
    size: float = 0.0

    @property
    def label(self) -> str:
        return "healthy" if self.sensor is None else f"{self.sensor} bias {self.size:g}"


def diagnosed(cache: Path, case: Case) -> tuple[Any, np.ndarray]:
    """The case as the product sees it: a CSV log (with labels) diagnosed; and its ride
    height on the same grid [m]."""
    a = load(cache, case.drive)
    n = len(a["sprung"])
    t = np.arange(n) / RATE_HZ
    accel = np.column_stack([a["sprung"], a["unsprung"]])
    deflection = a["deflection"].copy()
    onset = int(round(ONSET_S * RATE_HZ))
    truth = np.zeros((n, 2), dtype=bool)
    intervals: dict[str, list[list[float]]] = {s: [] for s in SENSORS}
    if case.sensor in SENSORS:
        k = SENSORS.index(case.sensor)
        accel[onset:, k] += case.size
        truth[onset:, k] = True
        intervals[case.sensor] = [[ONSET_S, float(t[-1])]]
    elif case.sensor == "deflection":
        deflection[onset:] += case.size
    log = SensorLog(t, accel, truth, {"drive": case.drive.name, "case": case.label})
    doc = {
        "schema": "suspscan.labels/1",
        "start_ns": log.start_ns,
        "intervals": intervals,
        "faults": [],
        "meta": log.meta,
    }
    vehicle = load_vehicle(case.drive.vehicle)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "drive.csv"
        spans = {s: [(a0, b0) for a0, b0 in v] for s, v in intervals.items()}
        write_log(
            path,
            log,
            {"sprung": "sprung_accel", "unsprung": "unsprung_accel"},
            label_events(log.start_ns, spans),
            doc,
            "csv",
        )
        d = diagnose(path, vehicle)
    return d, deflection


def _running_max(x: np.ndarray) -> np.ndarray:
    n = len(x) // DOWNSAMPLE * DOWNSAMPLE
    return np.nanmax(np.nan_to_num(x[:n], nan=-np.inf).reshape(-1, DOWNSAMPLE), axis=1).astype(np.float32)


def calibration_work(args: tuple[Path, Case]) -> dict[str, Any]:
    """One calibration drive's statistics (the adaptive one as |r| and E, to fit)."""
    d, deflection = diagnosed(*args)
    c = corner_input(d, deflection)
    stats = statistics(c, AdaptiveThreshold(1.0, 0.0))
    out: dict[str, Any] = {"hours": d.duration_s / 3600, "stats": {}}
    for name, st in stats.items():
        # Raw |a| crosses a level for single samples: kept whole, so that its alarms count
        # as at full rate; the low-passed statistics keep their 20 ms maxima.
        per_sample = len(st.time_s) == len(c.time_s) and name not in FULL_RATE
        out["stats"][name] = {
            "time_s": (
                st.time_s[: len(st.time_s) // DOWNSAMPLE * DOWNSAMPLE : DOWNSAMPLE] if per_sample else st.time_s
            ),
            **{s: (_running_max(v) if per_sample else v.astype(np.float32)) for s, v in st.value.items()},
        }
    e = excitation(c)
    n = len(e) // DOWNSAMPLE * DOWNSAMPLE
    # The adaptive statistic |r| / T(E) is formed once the form is fitted; E changes
    # slowly (a 2 s rms), so its least value over a block keeps the block's maximum safe.
    out["excitation"] = e[:n].reshape(-1, DOWNSAMPLE).min(axis=1).astype(np.float32)
    body = stats["adaptive_threshold"].value["sprung"]
    keep = np.isfinite(body)
    out["adaptive_fit"] = (body[keep][::25].astype(np.float32), e[keep][::25].astype(np.float32))
    return out


def episodes(runs: list[dict[str, Any]], name: str, sensor: str, level: float) -> int:
    """Alarms of one method and sensor over the runs at ``level``, by the product's rule."""
    total = 0
    for r in runs:
        st = r["stats"][name]
        v = st[sensor]
        rule = RULES.get(name, RULE)
        total += len(intervals_from_indicator(st["time_s"], np.nan_to_num(v, nan=-np.inf) > level, rule))
    return total


def budget_threshold(runs: list[dict[str, Any]], name: str, sensor: str, allowed: int) -> dict[str, Any]:
    """The least level with at most ``allowed`` alarms over the runs (bisection: the count
    falls as the level rises)."""
    values = np.concatenate([np.asarray(r["stats"][name][sensor], dtype=float) for r in runs])
    values = values[np.isfinite(values)]
    lo, hi = float(values.min()), float(values.max()) + 1e-9
    if episodes(runs, name, sensor, lo) <= allowed:
        return {"threshold": lo, "alarms": episodes(runs, name, sensor, lo), "healthy_peak": hi}
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if episodes(runs, name, sensor, mid) <= allowed:
            hi = mid
        else:
            lo = mid
        if hi - lo < 1e-4 * max(abs(hi), 1e-6):
            break
    return {"threshold": hi, "alarms": episodes(runs, name, sensor, hi), "healthy_peak": float(values.max())}


def calibrate(cache: Path, workers: int) -> None:
    cases = [Case(d) for d in drives() if d.set == "calibration"]
    t0 = time.time()
    with ProcessPoolExecutor(workers) as pool_:
        runs = list(pool_.map(calibration_work, [(cache, c) for c in cases], chunksize=4))
    hours = sum(r["hours"] for r in runs)
    # The drives' nominal length (their last sample is one step short of 60 s).
    allowed = int(np.floor(BUDGET_PER_H * round(hours, 2)))
    # The adaptive threshold's form: the LP envelope of |r| against E over the drives.
    r_all = np.concatenate([r["adaptive_fit"][0] for r in runs]).astype(float)
    e_all = np.concatenate([r["adaptive_fit"][1] for r in runs]).astype(float)
    form = fit_adaptive_threshold(r_all, e_all)
    thresholds: dict[str, dict[str, float]] = {}
    detail: dict[str, dict[str, Any]] = {}
    adaptive_runs = [calibration_adaptive(r, form) for r in runs]
    for name, method in METHODS.items():
        thresholds[name], detail[name] = {}, {}
        source = adaptive_runs if name == "adaptive_threshold" else runs
        for sensor in method.sensors:
            if not all(sensor in r["stats"].get(name, {}) for r in source):
                continue
            res = budget_threshold(source, name, sensor, allowed)
            thresholds[name][sensor] = res["threshold"]
            detail[name][sensor] = res
    first = corner_input(diagnosed(cache, cases[0])[0])
    doc = {
        "schema": SCHEMA,
        "budget_per_h": BUDGET_PER_H,
        "thresholds": thresholds,
        "adaptive": form.to_dict(),
        "design": {
            "eigenvalues": list(first.fio.eigenvalues),
            "post_gain": list(first.fio.post_gain),
            "model_sha256": first.evaluator.sha256,
            "sequential_sha256": sequential_sha256(),
            "sample_rate_hz": RATE_HZ,
        },
        "calibration": {
            "command": "python benchmarks/comparison.py calibrate --cache DIR",
            "drives": len(runs),
            "hours": round(hours, 3),
            "alarms_allowed": allowed,
            "seeds": [cases[0].drive.seed, cases[-1].drive.seed],
            "vehicles": sorted({c.drive.vehicle for c in cases}),
            "roads": sorted({c.drive.road for c in cases}),
            "loads": sorted({c.drive.sprung_mass_scale for c in cases}),
            "controllers": sorted({c.drive.controller for c in cases}),
            "drive_s": 60.0,
            "rate_hz": RATE_HZ,
            "rule": {"min_duration_s": RULE.min_duration_s, "hold_s": RULE.hold_s},
            "detail": detail,
            "wall_s": round(time.time() - t0, 1),
        },
    }
    path = thresholds_path()
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    tmp.replace(path)
    print(f"{len(runs)} drives, {hours:.2f} h, {allowed} alarms allowed; wrote {path}")
    for name in thresholds:
        print(f"  {name}: {thresholds[name]}")


def calibration_adaptive(run: dict[str, Any], form: AdaptiveThreshold) -> dict[str, Any]:
    """A run's adaptive statistic with the fitted form: |r| / T(E) on the stored grid."""
    st = run["stats"]["adaptive_threshold"]
    e = run["excitation"]
    return {"stats": {"adaptive_threshold": {"time_s": st["time_s"], "sprung": st["sprung"] / form(e)}}}


def run_work(args: tuple[Path, Case, Thresholds]) -> dict[str, Any]:
    cache, case, th = args
    d, deflection = diagnosed(cache, case)
    c = corner_input(d, deflection)
    flagged = compared_intervals(statistics(c, th.adaptive), th)
    out: dict[str, Any] = {"hours": d.duration_s / 3600, "metrics": {}, "deflection": None}
    truth = d.truth or {s: [] for s in SENSORS}
    for name, spans in flagged.items():
        m = score(d.features.time_s, spans, truth, d.duration_s)
        out["metrics"][name] = {s: m[s] for s in SENSORS if s in spans}
    for det in DETECTORS:  # the product's own detectors, at their own thresholds
        out["metrics"][f"product:{det}"] = d.metrics[det]
    if "deflection" in flagged.get("sliding_mode", {}):
        spans = flagged["sliding_mode"]["deflection"]
        onset = ONSET_S if case.sensor == "deflection" else None
        before = [a for a, _ in spans if onset is None or a < onset]
        after = [a for a, _ in spans if onset is not None and a >= onset]
        out["deflection"] = {
            "false_alarms": len(before),
            "delay_s": (min(after) - onset) if after else None,
            "healthy_hours": (onset or d.duration_s) / 3600,
        }
    return out


def summarise(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Pooled metrics of each method and sensor over the results of one case group."""
    names = sorted({n for r in results for n in r["metrics"]})
    out: dict[str, Any] = {}
    for name in names:
        per = [r["metrics"][name] for r in results if name in r["metrics"]]
        sensors = [s for s in SENSORS if any(s in m for m in per)]
        out[name] = {s: _short(p) for s, p in pool(per, sensors).items()}
    defl = [r["deflection"] for r in results if r.get("deflection")]
    if defl:
        alarms, hours = sum(x["false_alarms"] for x in defl), sum(x["healthy_hours"] for x in defl)
        delays = [x["delay_s"] for x in defl if x["delay_s"] is not None]
        out.setdefault("sliding_mode", {})["deflection"] = {
            "false_alarms": alarms,
            "healthy_hours": round(hours, 3),
            "false_alarms_per_hour_upper_95": false_alarm_upper_bound(alarms, hours),
            "found": len(delays),
            "runs": len(defl),
            "delay_median_s": float(np.median(delays)) if delays else None,
        }
    return out


def _short(p: dict[str, Any]) -> dict[str, Any]:
    keys = (
        "precision",
        "recall",
        "f0_5",
        "false_alarms",
        "healthy_hours",
        "false_alarms_per_hour",
        "false_alarms_per_hour_upper_95",
        "faults",
        "detected",
        "missed",
        "delay_median_s",
        "delay_p95_s",
        "isolation_errors",
    )
    return {k: (round(p[k], 4) if isinstance(p[k], float) else p[k]) for k in keys}


def run(cache: Path, workers: int) -> None:
    th = load_thresholds()
    all_drives = drives()
    groups: dict[str, list[Case]] = {"heldout healthy": [Case(d) for d in all_drives if d.set == "heldout"]}
    faults = [d for d in all_drives if d.set == "faults"]
    for sensor, size in FAULT_CASES:
        groups[f"{sensor} bias {size:g}"] = [Case(d, sensor, size) for d in faults]
    for variant in ROBUSTNESS:
        if variant == "nominal":
            continue
        groups[f"robust {variant}: healthy"] = [
            Case(d) for d in all_drives if d.set == "robust" and d.variant == variant
        ]
        fd = [d for d in all_drives if d.set == "robust-faults" and d.variant == variant]
        for sensor in SENSORS:
            groups[f"robust {variant}: {sensor} bias 0.5"] = [Case(d, sensor, 0.5) for d in fd]
    t0 = time.time()
    flat = [(g, c) for g, cs in groups.items() for c in cs]
    with ProcessPoolExecutor(workers) as pool_:
        done = list(pool_.map(run_work, [(cache, c, th) for _, c in flat], chunksize=4))
    by_group: dict[str, list[dict[str, Any]]] = {g: [] for g in groups}
    for (g, _), r in zip(flat, done, strict=True):
        by_group[g].append(r)
    doc = {
        "command": "python benchmarks/comparison.py run --cache DIR",
        "budget_per_h": th.budget_per_h,
        "thresholds": th.threshold,
        "adaptive": th.doc["adaptive"],
        "onset_s": ONSET_S,
        "groups": {
            g: {"runs": len(rs), "hours": round(sum(r["hours"] for r in rs), 3), "methods": summarise(rs)}
            for g, rs in by_group.items()
        },
        "wall_s": round(time.time() - t0, 1),
    }
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "comparison.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"{len(flat)} runs in {doc['wall_s']} s; wrote {RESULTS / 'comparison.json'}")
    report()


CAR_SEED0 = 95000  # used nowhere else
CORNERS = ("FL", "FR", "RL", "RR")


def car_work(args: tuple[int, str | None, Thresholds]) -> dict[str, Any]:
    """One full-car drive (60 s at 500 Hz, ``genesis_coupe_car``) written as an MCAP log and
    diagnosed as ``analyze`` does; every method on every corner at the thresholds."""
    from suspscan.config.car import load_car
    from suspscan.diagnosis.car import diagnose_car
    from suspscan.diagnosis.evaluator import load_model
    from suspscan.simulation.faults import parse_fault
    from suspscan.simulation.logs import simulate_log
    from suspscan.simulation.roads import parse_road

    seed, target, th = args
    car = load_car("genesis_coupe_car")
    faults = [(target, parse_fault(f"sprung:bias:0.5@{ONSET_S}"))] if target else []
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "car.mcap"
        simulate_log(car, parse_road(CAR_ROADS[seed % len(CAR_ROADS)]), log, 60.0, RATE_HZ, faults=faults, seed=seed)
        cd = diagnose_car(log, car, load_model())
    out: dict[str, Any] = {"target": target, "hours": 60.0 / 3600, "first_s": {}, "alarms": {}}
    for corner in CORNERS:
        d = cd.corners[corner]
        flagged = compared_intervals(statistics(corner_input(d), th.adaptive), th)
        flagged["product:verdict"] = {s: d.intervals["verdict"][s] for s in SENSORS}
        for name, spans in flagged.items():
            for sensor, iv in spans.items():
                out["alarms"][f"{name}|{corner}.{sensor}"] = [a for a, _ in iv]
    p = cd.parity
    out["alarms"]["parity check|body"] = [a for a, _ in p.intervals] if p is not None else []
    out["parity_isolated"] = list(p.isolated) if p is not None else []
    return out


def car(workers: int, healthy_runs: int, seeds: int) -> None:
    """The whole car: every method on each corner of ``genesis_coupe_car``, healthy drives
    and a 0.5 m/s^2 bias on each body sensor from 30 s; the car's parity check beside."""
    th = load_thresholds()
    jobs = [(CAR_SEED0 + i, None, th) for i in range(healthy_runs)]
    jobs += [(CAR_SEED0 + 1000 + i, CORNERS[i % 4], th) for i in range(seeds)]
    t0 = time.time()
    with ProcessPoolExecutor(workers) as pool_:
        done = list(pool_.map(car_work, jobs, chunksize=2))
    healthy = [r for r in done if r["target"] is None]
    hours = sum(r["hours"] for r in healthy)
    keys = sorted({k for r in done for k in r["alarms"]})
    methods: dict[str, Any] = {}
    for key in keys:
        name, where = key.split("|")
        sensor = where.split(".")[-1]
        entry = methods.setdefault(name, {}).setdefault(sensor, {"false_alarms": 0, "sensor_hours": 0.0})
        entry["false_alarms"] += sum(len(r["alarms"].get(key, [])) for r in healthy)
        entry["sensor_hours"] += hours
    for name, per in methods.items():
        for entry in per.values():
            entry["false_alarms_per_hour_upper_95"] = false_alarm_upper_bound(
                entry["false_alarms"], entry["sensor_hours"]
            )
        body = per.get("sprung") or per.get("body")
        if body is None:
            continue
        delays, wrong = [], 0
        biased = [r for r in done if r["target"] is not None]
        for r in biased:
            key = f"{name}|{r['target']}.sprung" if name != "parity check" else "parity check|body"
            hits = [a - ONSET_S for a in r["alarms"].get(key, []) if a >= ONSET_S]
            if name == "parity check":
                hits = hits if r["target"] in r["parity_isolated"] else []
            if hits:
                delays.append(min(hits))
            others = [c for c in CORNERS if c != r["target"]]
            wrong += any(a >= ONSET_S for c in others for a in r["alarms"].get(f"{name}|{c}.sprung", []))
        body["bias_0.5"] = {
            "runs": len(biased),
            "found": len(delays),
            "delay_median_s": float(np.median(delays)) if delays else None,
            "delay_p95_s": float(np.percentile(delays, 95)) if delays else None,
            "other_body_flagged": wrong,
        }
    doc = {
        "command": f"python benchmarks/comparison.py car --healthy-runs {healthy_runs} --seeds {seeds}",
        "vehicle": "genesis_coupe_car",
        "healthy_hours": round(hours, 3),
        "roads": list(CAR_ROADS),
        "methods": methods,
        "wall_s": round(time.time() - t0, 1),
    }
    (RESULTS / "comparison_car.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"{len(done)} car drives in {doc['wall_s']} s; wrote {RESULTS / 'comparison_car.json'}")


ROWS = [*METHODS, "product:verdict"]
LABELS = {**{n: m.label for n, m in METHODS.items()}, "product:verdict": "suspscan verdict (own budget)"}


def _cell(group: dict[str, Any], name: str, sensor: str, key: str) -> Any:
    return group["methods"].get(name, {}).get(sensor, {}).get(key)


def _fmt(v: Any, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def report() -> None:
    """``comparison.md`` and ``comparison.png`` from ``comparison.json``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    doc = json.loads((RESULTS / "comparison.json").read_text(encoding="utf-8"))
    g = doc["groups"]
    healthy = g["heldout healthy"]
    lines = [
        "# The paper's comparison: every method at one false-alarm budget",
        "",
        f"Command: `{doc['command']}` (after `python benchmarks/comparison_drives.py --cache DIR` and "
        "`python benchmarks/comparison.py calibrate --cache DIR`). Budget: "
        f"{doc['budget_per_h']} false alarms per hour per sensor on 10 h of calibration drives; the held-out "
        f"healthy set is {healthy['hours']:.1f} h ({healthy['runs']} drives of 60 s at 500 Hz). Biases from "
        f"t = {doc['onset_s']:g} s, 20 seeds per case; found = flagged on the right sensor before the drive ends. "
        f"Adaptive threshold: {doc['adaptive']['form']}, E = {doc['adaptive']['excitation']}.",
        "",
        "## Held-out: false alarms and biases",
        "",
        "| method | sensor | false alarms (per h, 95 % bound) | 0.5 m/s² found, median / p95 delay [s] | "
        "0.2 m/s² found, median delay [s] | isolation errors (0.5) |",
        "|---|---|---|---|---|---|",
    ]
    for name in ROWS:
        for sensor in SENSORS:
            if _cell(healthy, name, sensor, "false_alarms") is None:
                continue
            big, small = g[f"{sensor} bias 0.5"], g[f"{sensor} bias 0.2"]
            lines.append(
                f"| {LABELS[name]} | {sensor} | {_cell(healthy, name, sensor, 'false_alarms')} "
                f"({_fmt(_cell(healthy, name, sensor, 'false_alarms_per_hour'))}, "
                f"{_fmt(_cell(healthy, name, sensor, 'false_alarms_per_hour_upper_95'))}) | "
                f"{_cell(big, name, sensor, 'detected')}/{big['runs']}, "
                f"{_fmt(_cell(big, name, sensor, 'delay_median_s'))} / "
                f"{_fmt(_cell(big, name, sensor, 'delay_p95_s'))} | "
                f"{_cell(small, name, sensor, 'detected')}/{small['runs']}, "
                f"{_fmt(_cell(small, name, sensor, 'delay_median_s'))} | "
                f"{_isolation(g, name, sensor)} |"
            )
    smo = {
        k: g[k]["methods"].get("sliding_mode", {}).get("deflection")
        for k in ("heldout healthy", "deflection bias 0.005", "deflection bias 0.01")
    }
    if smo["heldout healthy"]:
        lines += [
            "",
            "Ride-height sensor (sliding-mode observer only): "
            f"{smo['heldout healthy']['false_alarms']} false alarms in "
            f"{smo['heldout healthy']['healthy_hours']:.1f} h; "
            + "; ".join(
                f"{k}: {v['found']}/{v['runs']} found, median {_fmt(v['delay_median_s'])} s"
                for k, v in smo.items()
                if k != "heldout healthy" and v
            )
            + ".",
        ]
    variants = [k[len("robust ") : -len(": healthy")] for k in g if k.startswith("robust ") and k.endswith(": healthy")]
    lines += [
        "",
        "## Robustness: the plant against the config",
        "",
        "Per variant, body / wheel: false alarms in 1 h of healthy drives; 0.5 m/s² biases found of 20; "
        "their median delay [s].",
        "",
        "| method | " + " | ".join(variants) + " |",
        "|---|" + "---|" * len(variants),
    ]
    for name in ROWS:
        cells = []
        for v in variants:
            h = g[f"robust {v}: healthy"]
            parts = []
            for sensor in SENSORS:
                alarms = _cell(h, name, sensor, "false_alarms")
                biased = g[f"robust {v}: {sensor} bias 0.5"]
                found = _cell(biased, name, sensor, "detected")
                delay = _cell(biased, name, sensor, "delay_median_s")
                parts.append("n/a" if alarms is None else f"{alarms}, {found}, {_fmt(delay, '.1f')}")
            cells.append(" / ".join(parts))
        lines.append(f"| {LABELS[name]} | " + " | ".join(cells) + " |")
    (RESULTS / "comparison.md").write_text("\n".join(lines) + "\n", encoding="utf-8")

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    names = [n for n in ROWS if _cell(healthy, n, "sprung", "false_alarms") is not None]
    y = np.arange(len(names))
    for k, sensor in enumerate(SENSORS):
        off = (k - 0.5) * 0.38
        fa = [_cell(healthy, n, sensor, "false_alarms_per_hour") for n in names]
        ub = [_cell(healthy, n, sensor, "false_alarms_per_hour_upper_95") for n in names]
        axes[0].barh(y + off, [np.nan if v is None else v for v in fa], 0.36, label=sensor)
        axes[0].errorbar([np.nan if v is None else v for v in ub], y + off, fmt="k|", ms=8)
        d = [_cell(g[f"{sensor} bias 0.5"], n, sensor, "delay_median_s") for n in names]
        axes[1].barh(y + off, [np.nan if v is None else v for v in d], 0.36, label=sensor)
        for yi, v in zip(y + off, d, strict=True):
            if v is None and _cell(healthy, names[int(round(yi - off))], sensor, "false_alarms") is not None:
                axes[1].text(0.02, yi, "none found", va="center", fontsize=7, color="grey")
        found = [_cell(g[f"{sensor} bias 0.2"], n, sensor, "detected") for n in names]
        axes[2].barh(y + off, [np.nan if v is None else v / 20 for v in found], 0.36, label=sensor)
    axes[0].axvline(doc["budget_per_h"], color="grey", ls="--", lw=1)
    axes[0].set_xlabel("held-out false alarms per hour (| 95 % bound)")
    axes[1].set_xlabel("0.5 m/s² bias: median delay [s]")
    axes[2].set_xlabel("0.2 m/s² bias: share found")
    for ax in axes:
        ax.set_yticks(y, [LABELS[n] for n in names] if ax is axes[0] else [])
        ax.grid(axis="x", alpha=0.3)
    axes[0].legend(loc="lower right")
    for ax in axes:
        ax.invert_yaxis()  # the paper's method on top
    fig.suptitle(f"Methods at one false-alarm budget ({doc['budget_per_h']}/h per sensor), held-out drives")
    fig.tight_layout()
    fig.savefig(RESULTS / "comparison.png", dpi=110)
    print(f"wrote {RESULTS / 'comparison.md'} and comparison.png")


def _isolation(g: dict[str, Any], name: str, sensor: str) -> str:
    """Flags on the other sensor while only this one had its 0.5 m/s^2 bias."""
    other = SENSORS[1 - SENSORS.index(sensor)]
    v = _cell(g[f"{sensor} bias 0.5"], name, other, "isolation_errors")
    return _fmt(v, "d")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("step", choices=("calibrate", "run", "report", "car"))
    ap.add_argument("--cache", type=Path)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--healthy-runs", type=int, default=60, help="car: healthy 60 s drives")
    ap.add_argument("--seeds", type=int, default=20, help="car: biased drives, each corner in turn")
    args = ap.parse_args()
    if args.step == "report":
        report()
        return
    if args.step == "car":
        car(args.workers, args.healthy_runs, args.seeds)
        return
    if args.cache is None:
        ap.error("--cache is needed to calibrate and to run")
    (calibrate if args.step == "calibrate" else run)(args.cache, args.workers)


if __name__ == "__main__":
    main()
