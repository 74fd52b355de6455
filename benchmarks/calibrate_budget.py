"""Calibrate the verdict's false-alarm budget and write ``suspscan/diagnosis/models/budget.json``.

The budget (:mod:`suspscan.diagnosis.budget`) is one healthy false-alarm rate per sensor,
``PER_SENSOR_PER_H``, split among the verdict detectors by ``SHARES``. The calibration
drives are their own: seeds from 76000 (training uses 100+, the held-out sets 20000,
30000 and 63000+, the level test 60000, the sequential test's spreads 70000 and its
benchmark 80000), every built-in rig config on ISO A-E and speed bumps at 30-130 km/h,
half of them accelerating and braking, at 100 Hz, 500 Hz and 1 kHz, cycling the
controllers, three in four with every real-car effect (``--effect all``) and one in four
with none. Each drive is written as an MCAP log with the real writer and diagnosed from
the file, as ``analyze`` does.

- ``calibrated``: each threshold for its detector's share, along the fitted exceedance
  tail of its statistic on these drives (:func:`suspscan.diagnosis.budget.fitted_threshold`;
  never below the healthy peak, so these drives raise none by construction):
  - the sequential test's, per sensor and kind (step, ramp), for half the share each
    (:func:`suspscan.diagnosis.sequential.threshold_for_rate`);
  - the noise test's scale per sensor on its road-following limit, for the split band
    (500 Hz and 1 kHz) and for the whole band (100 Hz) each, since a drive is read in one.
  For the noise test, an alarm episode is counted as the verdict counts an
  interval (:func:`~suspscan.diagnosis.evaluator.intervals_from_indicator` with the
  verdict's rule: flags held 0.3 s, merged within 1 s), on a grid of levels.
- ``fixed``: every other detector keeps its physical or frozen limit (the model, the
  configured full scale); its alarms on these drives are counted, so the budget says
  what its share rests on. For the SVM (its decision value) and the level test, the
  threshold for the share is measured as for the noise test and recorded beside the
  fixed one (``for_share``), but not taken (:data:`KEPT_FIXED` says why).

The judged residual the SVM's and the level test's statistics are read on comes from the
diagnosis at the committed thresholds: where those flag a sensor, the common-mode step
(the latch) has already taken its bias off from there.

Writes the budget file, ``benchmarks/results/budget.{json,md}`` (the README's table),
``budget.png`` (the sequential test's healthy tail, its fit and thresholds) and
``budget_tails.png`` (the same for the SVM, the level and the noise tests).

    python benchmarks/calibrate_budget.py [--workers 2] [--drives 180] [--figure] [--take-fixed]
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from drives import RATES, ROADS, drawn_drive, rigs

from suspscan.config.vehicle import load_vehicle
from suspscan.datatypes import SENSORS
from suspscan.diagnosis.budget import (
    NOISE_BANDS,
    PER_SENSOR_PER_H,
    SCHEMA,
    budget_from_dict,
    budget_path,
    fitted_threshold,
)
from suspscan.diagnosis.conditioning import saturated
from suspscan.diagnosis.corner import DEFAULT_RULE, diagnose, unsaturated_segments
from suspscan.diagnosis.detectors import LEVEL_LIMIT, level_statistic
from suspscan.diagnosis.evaluator import intervals_from_indicator, load_model, segment_cuts
from suspscan.diagnosis.features import recently
from suspscan.diagnosis.metrics import false_alarm_upper_bound
from suspscan.diagnosis.sequential import (
    KINDS,
    RATE_HZ,
    fault_templates,
    load_calibration,
    sequential_test,
    threshold_for_rate,
)
from suspscan.diagnosis.types import Diagnosis
from suspscan.diagnosis.verdict import budgeted_detectors
from suspscan.model.observer import design_for_vehicle
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.roads import parse_road

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
SEED0 = 76000
SPEEDS_KMH = (30, 50, 70, 90, 110, 130)
MANOEUVRES = "+accelerate:1.5@10-30+brake:2.5@50-60"
DRIVE_S = 120.0

SHARES = {
    "sequential": 0.020,
    "svm": 0.005,
    "level": 0.005,
    "noise": 0.005,
    "rate_of_change": 0.005,
    "spikes": 0.004,
    "dropout": 0.003,
    "flat_line": 0.002,
    "full_scale": 0.001,
}
"""Each verdict detector's share of ``PER_SENSOR_PER_H`` [1/h]: the sequential test,
the one that reaches smallest biases, gets the most."""
LEVEL_GRID = np.round(np.arange(0.05, 1.5001, 0.005), 4)
"""The level test's candidate limits [m/s^2]."""
NOISE_GRID = np.round(np.arange(0.2, 8.0001, 0.01), 3)
"""The noise test's candidate scales on its limit [-]."""
SVM_GRID = np.round(np.arange(-1.0, 6.0001, 0.01), 3)
"""The candidate thresholds on the SVM's decision value [-]."""
GRIDS = {"svm": (SVM_GRID, 0.0), "level": (LEVEL_GRID, LEVEL_LIMIT), "noise": (NOISE_GRID, 1.0)}
"""Each fitted detector's grid and the floor its threshold never goes below: the model's
own decision 0, the level limit that clears in-spec offsets, and a scale of 1 (noise
within the configured limit is healthy by definition)."""

STATISTICS = {
    "sequential": "GLR max_L z_L^2/2 of a step or a ramp in the judged residual",
    "svm": "the frozen SVM's decision on 0.5 s windows of the residual features",
    "level": "0.5 s mean of the retimed judged residual [m/s^2]",
    "noise": "band noise density against the road's own band [m/s^2/sqrt(Hz)]",
    "rate_of_change": "a sample-to-sample step over the channel's own excitation and a floor [-]",
    "spikes": "a sample's height above its neighbours against the local spread",
    "dropout": "runs of one value the signal's movement makes unlikely at the quantum",
    "flat_line": "runs of one value for 0.5 s and more beyond the quantum's",
    "full_scale": "readings at or beyond the configured full scale",
}


def jobs(drives: int) -> list[dict[str, Any]]:
    """Every road, speed and rate in turn; the vehicle, controller, manoeuvres and effects
    drawn for each drive."""
    vehicles = rigs()
    rng = np.random.default_rng(SEED0)
    cells = [(r, v, f) for r in ROADS for v in SPEEDS_KMH for f in RATES]
    out = []
    for k in range(drives):
        drive = drawn_drive(rng, *cells[k % len(cells)], vehicles, MANOEUVRES)
        out.append({**drive, "seed": SEED0 + k, "effects": ["all"] if k % 4 else []})
    return out


def healthy_diagnosis(job: dict[str, Any]) -> Diagnosis:
    """One healthy calibration drive of :func:`jobs`, written as an MCAP log with the real
    writer and diagnosed from the file, as ``analyze`` does."""
    vehicle = load_vehicle(job["vehicle"])
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "healthy.mcap"
        simulate_log(vehicle, parse_road(job["road"]), log, DRIVE_S, job["rate"], job["controller"], [],
                     seed=job["seed"], effects=tuple(job["effects"]))  # fmt: skip
        return diagnose(log, vehicle)


def episodes_beyond(time_s: np.ndarray, statistic: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """How many intervals the verdict would make of ``statistic > u`` for each level u of
    ``grid`` (NaN never beyond), by its rule; 0 above the statistic's peak."""
    counts = np.zeros(len(grid), dtype=int)
    peak = np.nanmax(statistic) if np.isfinite(statistic).any() else -np.inf
    cuts = segment_cuts(time_s)
    for i, u in enumerate(grid):
        if u >= peak:
            break
        counts[i] = len(intervals_from_indicator(time_s, np.nan_to_num(statistic, nan=-np.inf) > u, DEFAULT_RULE, cuts))
    return counts


def grid_episodes(d: Diagnosis) -> dict[str, Any]:
    """The SVM's, the level and the noise tests' episode counts on their grids per
    sensor, with the judged hours: the SVM's decision value on its valid windows, the
    level statistic as :func:`~suspscan.diagnosis.detectors.level_flags` forms it (not
    where a saturation was near, as the judge stage leaves it), and the noise reading over
    its limit at a scale of 1, with the band it was read in."""
    fs, t = d.signals.sample_rate, d.signals.time_s
    fp = d.feature_pipeline
    w = d.features
    decision = np.where(w.valid, d.decisions, np.nan)
    hop = float(np.median(np.diff(w.time_s))) if len(w.time_s) > 1 else 0.0
    level = level_statistic(d.judged, fs, d.signals.segments, fp.eigenvalues, d.warmups_s)
    level[recently(saturated(d.signals), int(round(fp.settle_s * fs)))] = np.nan
    out: dict[str, Any] = {
        "svm": {s: episodes_beyond(w.time_s, decision[:, k], SVM_GRID).tolist() for k, s in enumerate(SENSORS)},
        "svm_hours": {s: float(w.valid[:, k].sum() * hop / 3600.0) for k, s in enumerate(SENSORS)},
        "level": {s: episodes_beyond(t, level[:, k], LEVEL_GRID).tolist() for k, s in enumerate(SENSORS)},
        "level_hours": {s: float(np.isfinite(level[:, k]).sum() / fs / 3600.0) for k, s in enumerate(SENSORS)},
        "noise": None,
    }
    reading = d.verdict_input.prepared["noise"] if d.verdict_input else None
    if reading is not None and reading.estimate.judged and len(reading.estimate.time_s):
        unscaled = replace(reading, scale=(1.0, 1.0))
        e = reading.estimate
        ratio = {s: e.density[:, k] / unscaled.limit(k) for k, s in enumerate(SENSORS)}
        out["noise"] = {
            "band": "whole_band" if e.whole_band else "band",
            "episodes": {s: episodes_beyond(e.time_s, ratio[s], NOISE_GRID).tolist() for s in SENSORS},
            "hours": d.duration_s / 3600.0,
        }
    return out


def one(job: dict[str, Any]) -> dict[str, Any]:
    """One healthy drive: each detector's alarm intervals per sensor, the sequential
    test's statistic per sensor and kind with no threshold (nothing frozen), and the
    SVM's, the level and the noise tests' episodes on their grids."""
    vehicle = load_vehicle(job["vehicle"])
    d = healthy_diagnosis(job)
    fio, _, _ = design_for_vehicle(vehicle)
    fs = d.signals.sample_rate
    unbounded = replace(load_calibration(), threshold={s: dict.fromkeys(KINDS, np.inf) for s in SENSORS})
    segments, warmups = unsaturated_segments(d.signals, d.warmups_s, d.feature_pipeline.settle_s)
    tests = sequential_test(d.judged, d.signals.time_s, segments, warmups,
                            fault_templates(fio, d.feature_pipeline, fs), unbounded, fs)  # fmt: skip
    return {
        "job": job,
        "duration_s": d.duration_s,
        "alarms": {name: {s: len(d.intervals[name][s]) for s in SENSORS} for name in budgeted_detectors()},
        "statistic": {r.sensor: {c: r.statistic[c].astype(np.float32) for c in KINDS} for r in tests},
        **grid_episodes(d),
    }


KEPT_FIXED = {
    name: "at the thresholds for their shares (for_share), the SVM and the level test missed the paper's Fig. 8 "
    "wheel bias (0.5 m/s^2 at 7 s) within its 12 s rig run and slowed the wheel's biases on the held-out drives "
    "of sequential_test.py (docs/site/benchmarks.md, the false-alarm budget): they keep the paper's and the "
    "physical limits, and their shares are not met"
    for name in ("svm", "level")
}
"""The detectors whose threshold the budget measures for its share but does not take, and why."""


def table(doc: dict[str, Any]) -> str:
    """The README's table: detector, statistic, threshold, share, and what the
    calibration drives showed."""
    cal = doc["calibration"]
    rows = [
        "| detector | statistic | threshold | share [1/h] | "
        "calibration: alarms body / wheel in h (95 % bound body / wheel [1/h]) |",
        "|---|---|---|---|---|",
    ]
    for name, e in doc["shares"].items():
        if name == "sequential":
            h = e["threshold"]
            threshold = "step {:.1f} / {:.1f}, ramp {:.1f} / {:.1f} (body / wheel)".format(
                h["sprung"]["step"], h["unsprung"]["step"], h["sprung"]["ramp"], h["unsprung"]["ramp"]
            )
        elif name in KEPT_FIXED and e["how"] == "calibrated":
            h = e["threshold"]
            threshold = "{:.3g} / {:.3g} (body / wheel)".format(h["sprung"], h["unsprung"])
        elif "for_share" in e:
            h = e["for_share"]["threshold"]
            threshold = "{} (for its share: {:.3g} / {:.3g}, not taken)".format(
                e["threshold"]["words"], h["sprung"], h["unsprung"]
            )
        elif name == "noise" and e["how"] == "calibrated":
            t = e["threshold"]
            threshold = ("x {:.2f} / {:.2f} on the split band's limit, x {:.2f} / {:.2f} on the whole band's "
                         "(body / wheel)").format(t["sprung"]["band"], t["unsprung"]["band"],
                                                  t["sprung"]["whole_band"], t["unsprung"]["whole_band"])  # fmt: skip
        else:
            threshold = e["threshold"].get("words", "-")
        a, hours = e["alarms"], e["hours"]
        seen = f"{a['sprung']} / {a['unsprung']} in {hours:.2f} h ({false_alarm_upper_bound(a['sprung'], hours):.2f} / "
        seen += f"{false_alarm_upper_bound(a['unsprung'], hours):.2f})"
        if name == "sequential" or (name in KEPT_FIXED and e["how"] == "calibrated"):
            tested = e["tested_hours"]
            seen = (f"none by construction (each threshold is at least the healthy peak), tested "
                    f"{tested['sprung']:.2f} / {tested['unsprung']:.2f} h")  # fmt: skip
        elif name == "noise" and e["how"] == "calibrated":
            tested = e["tested_hours"]
            seen = (f"none by construction (each scale is at least the healthy peak's), tested "
                    f"{tested['band']:.2f} h split band / {tested['whole_band']:.2f} h whole band")  # fmt: skip
        rows.append(f"| {name} | {e['statistic']} | {threshold} | {e['per_h']:g} ({e['how']}) | {seen} |")
    rows.append("")
    rows.append(
        f"Budget {doc['per_sensor_per_h']:g} false alarms per hour per sensor. Calibration: {cal['drives']} "
        f"healthy drives of {cal['drive_s']:g} s ({cal['hours']:.2f} h), "
        f"seeds {cal['seeds'][0]}-{cal['seeds'][1]}, `{cal['command']}`, commit {cal['commit']}."
    )
    return "\n".join(rows) + "\n"


FIXED_WORDS = {
    "svm": "the frozen model's decision 0 (models/default.json)",
    "level": "0.3 m/s^2 (detectors.LEVEL_LIMIT)",
    "rate_of_change": "10 (detectors.RATE_OF_CHANGE_THRESHOLD, calibrate_rate.py)",
    "spikes": "8 robust sigmas and 3 m/s^2 (detectors.SPIKE_SIGMAS, SPIKE_MIN)",
    "dropout": "a repeat of probability 1e-4 (detectors.HOLD_FALSE_ALARM)",
    "flat_line": "0.5 s of one value",
    "full_scale": "the config's range",
}


def figure(doc: dict[str, Any], path: Path) -> None:
    """The sequential test's healthy exceedances per hour against the level, per sensor and
    kind, with the fitted exp tail, its extrapolation to the share and the threshold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    share = doc["shares"]["sequential"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, sensor in zip(axes, SENSORS, strict=True):
        for kind, colour in zip(KINDS, ("#1565c0", "#c62828"), strict=True):
            fit = share["fit"][sensor][kind]
            u = np.asarray(fit["levels"])
            ax.semilogy(u, np.asarray(fit["episodes"]) / fit["hours"], "o", color=colour, ms=4,
                        label=f"{kind}: healthy episodes")  # fmt: skip
            h = fit["threshold"]
            line = np.linspace(u.min() if u.size else 0.0, h, 50)
            f = fit["fit"]
            ax.semilogy(line, np.exp(f["intercept_log_per_h"] + f["slope_per_unit"] * line), "-", color=colour, lw=1)
            ax.axvline(h, color=colour, ls="--", lw=1, label=f"{kind} threshold {h:.1f}")
        ax.axhline(share["per_h"] / len(KINDS), color="0.4", lw=0.8, ls=":", label="share per kind")
        ax.set_title(f"{sensor}: {share['tested_hours'][sensor]:.2f} h tested on calibration drives")
        ax.set_xlabel("GLR statistic max_L z_L^2/2 [-]")
        ax.legend(fontsize=7)
    axes[0].set_ylabel("alarm episodes per hour beyond the level")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def floored_fit(name: str, episodes: list[list[int]], hours: float, per_h: float) -> tuple[float, dict[str, Any]]:
    """Detector ``name``'s threshold for ``per_h`` [1/h] from the drives' episode counts on
    its grid over ``hours`` [h], never below its floor (:data:`GRIDS`), with the fit."""
    grid, floor = GRIDS[name]
    fit = fitted_threshold(grid, np.sum(episodes, axis=0), hours, per_h)
    return max(fit["threshold"], floor), fit


def threshold_for_share(done: list[dict[str, Any]], per_h: float, name: str) -> dict[str, Any]:
    """What the SVM's (``svm``: on its decision value [-]) or the level test's (``level``:
    its limit [m/s^2]) threshold per sensor would be for its share on these drives, with
    the fit and the hours tested."""
    threshold, fits, hours = {}, {}, {}
    for s in SENSORS:
        hours[s] = sum(r[f"{name}_hours"][s] for r in done)
        threshold[s], fits[s] = floored_fit(name, [r[name][s] for r in done], hours[s], per_h)
    return {"threshold": threshold, "fit": fits, "tested_hours": hours}


def calibrated_noise(done: list[dict[str, Any]], per_h: float) -> dict[str, Any]:
    """The noise test's budget entry: a scale per sensor and band on its limit, at least
    1 [-], each band for the whole share (a drive is read in one band)."""
    threshold: dict[str, dict[str, float]] = {s: {} for s in SENSORS}
    fits: dict[str, dict[str, Any]] = {s: {} for s in SENSORS}
    hours = {}
    for band in NOISE_BANDS:
        runs = [r["noise"] for r in done if r["noise"] and r["noise"]["band"] == band]
        hours[band] = sum(n["hours"] for n in runs)
        for s in SENSORS:
            episodes = [n["episodes"][s] for n in runs]
            threshold[s][band], fits[s][band] = floored_fit("noise", episodes, hours[band], per_h)
    return {"how": "calibrated", "threshold": threshold, "fit": fits, "alarms": dict.fromkeys(SENSORS, 0),
            "hours": min(hours.values()), "tested_hours": hours}  # fmt: skip


def tails_figure(doc: dict[str, Any], path: Path) -> None:
    """The SVM's, the level and the noise tests' healthy episodes per hour against the
    threshold on their statistic, per sensor, with the fitted tail, the share and the
    threshold taken (never below the physical floor)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("svm", None, "SVM decision value [-]"), ("level", None, "level |retimed 0.5 s mean| [m/s^2]"),
              ("noise", "band", "noise: scale on the split band's limit [-]"),
              ("noise", "whole_band", "noise: scale on the whole band's limit [-]")]  # fmt: skip
    fig, axes = plt.subplots(1, len(panels), figsize=(16, 4))
    for ax, (name, band, label) in zip(axes, panels, strict=True):
        share = doc["shares"][name]
        src = share.get("for_share", share)  # a fixed threshold's measured one for the share
        for sensor, colour in zip(SENSORS, ("#1565c0", "#c62828"), strict=True):
            fit = src["fit"][sensor] if band is None else src["fit"][sensor][band]
            h = src["threshold"][sensor] if band is None else src["threshold"][sensor][band]
            u = np.asarray(fit["levels"])
            if u.size:
                ax.semilogy(u, np.asarray(fit["episodes"]) / fit["hours"], "o", color=colour, ms=4,
                            label=f"{sensor}: healthy episodes ({fit['hours']:.2f} h)")  # fmt: skip
                line = np.linspace(u.min(), max(h, u.max()), 50)
                f = fit["fit"]
                ax.semilogy(line, np.exp(f["intercept_log_per_h"] + f["slope_per_unit"] * line), "-", color=colour)
            taken = "for the share, not taken" if "for_share" in share else "threshold"
            ax.axvline(h, color=colour, ls="--", lw=1, label=f"{sensor} {taken} {h:.3g}")
        if "for_share" in share:
            fixed = GRIDS[name][1]
            ax.axvline(fixed, color="0.2", lw=1.2, label=f"fixed threshold {fixed:g} (taken)")
        ax.axhline(share["per_h"], color="0.4", lw=0.8, ls=":", label=f"share {share['per_h']:g}/h")
        ax.set_ylim(bottom=share["per_h"] / 10)  # a floored threshold's line falls far below
        ax.set_xlabel(label)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("alarm episodes per hour beyond the threshold")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--drives", type=int, default=180)
    parser.add_argument("--figure", action="store_true", help="only redraw the figure from the committed budget")
    parser.add_argument(
        "--take-fixed", action="store_true", help="take the SVM's and level test's thresholds for their shares"
    )
    args = parser.parse_args()
    if args.figure:
        doc = json.loads(budget_path().read_text(encoding="utf-8"))
        figure(doc, RESULTS / "budget.png")
        tails_figure(doc, RESULTS / "budget_tails.png")
        return
    assert set(SHARES) == set(budgeted_detectors()), "every verdict detector that always runs needs a share"
    assert abs(sum(SHARES.values()) - PER_SENSOR_PER_H) < 1e-12
    fios = [design_for_vehicle(load_vehicle(v))[0] for v in rigs()]
    designs = {(fio.eigenvalues, fio.post_gain) for fio in fios}
    assert len(designs) == 1, f"the built-in rigs have more than one design: {designs}"
    ((eigenvalues, post_gain),) = designs
    started = time.time()
    todo = jobs(args.drives)
    with ProcessPoolExecutor(args.workers) as pool:
        done = list(pool.map(one, todo, chunksize=1))
    hours = sum(r["duration_s"] for r in done) / 3600.0
    shares: dict[str, Any] = {}
    for name, per_h in SHARES.items():
        alarms = {s: sum(r["alarms"][name][s] for r in done) for s in SENSORS}
        entry: dict[str, Any] = {
            "statistic": STATISTICS[name],
            "per_h": per_h,
            "how": "fixed",
            "threshold": {"words": FIXED_WORDS.get(name, "-")},
            "alarms": alarms,
            "hours": hours,
        }
        if name == "sequential":
            threshold: dict[str, Any] = {}
            fits: dict[str, Any] = {}
            tested: dict[str, float] = {}
            for s in SENSORS:
                threshold[s], fits[s] = {}, {}
                for c in KINDS:
                    stats = [r["statistic"][s][c].astype(float) for r in done]
                    tested[s] = sum(np.isfinite(x).sum() for x in stats) / RATE_HZ / 3600.0  # this sensor's own
                    fit = threshold_for_rate(stats, tested[s], per_h / len(KINDS))
                    threshold[s][c], fits[s][c] = fit["threshold"], fit | {"hours": tested[s]}
            # No alarm on these drives, by construction: each threshold is at least their healthy peak.
            entry |= {"how": "calibrated", "threshold": threshold, "fit": fits, "alarms": dict.fromkeys(SENSORS, 0),
                      "hours": min(tested.values()), "tested_hours": tested}  # fmt: skip
        if name in KEPT_FIXED:
            for_share = threshold_for_share(done, per_h, name)
            if args.take_fixed:  # the budget then decides at them (Budget.svm_thresholds, level_limits)
                entry |= {"how": "calibrated", **for_share, "alarms": dict.fromkeys(SENSORS, 0),
                          "hours": min(for_share["tested_hours"].values())}  # fmt: skip
            else:
                entry["for_share"] = for_share | {"why_fixed": KEPT_FIXED[name]}
        if name == "noise":
            entry |= calibrated_noise(done, per_h)
        shares[name] = entry
    git = ["git", "rev-parse", "--short", "HEAD"]
    commit = subprocess.run(git, capture_output=True, text=True, cwd=ROOT).stdout.strip()
    doc = {
        "schema": SCHEMA,
        "per_sensor_per_h": PER_SENSOR_PER_H,
        "design": {"eigenvalues": list(eigenvalues), "post_gain": list(post_gain), "model_sha256": load_model().sha256},
        "calibration": {
            "command": f"python benchmarks/calibrate_budget.py --drives {args.drives}",
            "commit": commit,
            "seeds": [SEED0, SEED0 + args.drives - 1],
            "drives": len(done),
            "drive_s": DRIVE_S,
            "hours": hours,
            "tested_hours": shares["sequential"]["tested_hours"],
            "roads": list(ROADS),
            "speeds_kmh": list(SPEEDS_KMH),
            "rates_hz": list(RATES),
            "effects": "all on 3 drives in 4, none on 1 in 4",
            "vehicles": rigs(),
        },
        "shares": shares,
    }
    budget_from_dict(doc)  # what the package will read
    budget_path().write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    RESULTS.mkdir(exist_ok=True)
    per_drive = [{"job": r["job"], "alarms": r["alarms"]} for r in done]
    (RESULTS / "budget.json").write_text(
        json.dumps(
            {
                "budget": doc,
                "drives": per_drive,
                "machine": platform.platform(),
                "wall_s": round(time.time() - started, 1),
            },
            indent=1,
        )
        + "\n",
        encoding="utf-8",  # fmt: skip
    )
    (RESULTS / "budget.md").write_text("# The false-alarm budget\n\n" + table(doc), encoding="utf-8")
    figure(doc, RESULTS / "budget.png")
    tails_figure(doc, RESULTS / "budget_tails.png")
    print(table(doc))


if __name__ == "__main__":
    main()
