"""Where the SVM's grouped cross-validation stops short of F0.5 0.99, window by window.

Re-simulates the training runs of ``suspscan train`` (``training_scenarios``: 108 runs)
and keeps, for each window the SVM would see, its run, its two features (mean and
standard deviation of the low-passed scaled residual [m/s^2]), the time since the fault's
onset [s] and the fault's magnitude [m/s^2]. Then, per residual and with the shipped
kernel:

- grouped cross-validation (5-fold ``StratifiedGroupKFold`` by run, as ``train``) under
  several settle rules: windows in the first ``c / |lambda_k| + window`` after an onset
  left out, for c in ``CS`` (the shipped rule is ``SETTLE_TIME_CONSTANTS``);
- at the shipped rule, the missed faulty windows by fault magnitude and the false alarms
  by run, with the healthy events the run carries (vertical curves, braking);
- the overlap that sets the ceiling: the healthy windows' |mean| against the settled
  windows of the smallest trained bias (0.3 m/s^2).

Whether leaving a class of training runs out would lift the score is shown too, and
marked as what it is: an attribution of the errors, not a model to ship.

    python benchmarks/svm_ceiling.py

Writes ``benchmarks/results/svm_ceiling.{json,md}``.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from sklearn.model_selection import StratifiedGroupKFold

from suspscan.config.vehicle import load_vehicle
from suspscan.diagnosis.evaluator import DEFAULT_KERNEL, fit_classifier
from suspscan.diagnosis.features import FeaturePipeline
from suspscan.diagnosis.metrics import f_beta
from suspscan.evaluation import training
from suspscan.model.observer import design_for_vehicle, residuals

RESULTS = Path(__file__).parent / "results"
CS = (0.5, 1.0, 2.0, 3.0, 5.0)
"""Settle rules tried, in time constants of the residual's eigenvalue [-]."""
SMALLEST_BIAS = 0.3  # the smallest trained bias [m/s^2]


def windows() -> tuple[dict[int, dict[str, np.ndarray]], float]:
    """Per residual: every valid window's run, features, time since onset [s] (-inf
    without a fault on that sensor), magnitude [m/s^2] and eigenvalue's rate [1/s];
    and the window length [s]."""
    scenarios = training.training_scenarios()
    reference = load_vehicle("genesis_coupe")
    fio, _, _ = design_for_vehicle(reference)
    dc = np.diag(fio.sensor_bias_dc_gain())
    base = FeaturePipeline(dc_gain=(1.0, 1.0)).for_design((float(dc[0]), float(dc[1])), reference.eigenvalues)
    vehicles = {n: load_vehicle(n) for n in {s.vehicle for s in scenarios}}
    observers = {n: design_for_vehicle(v)[0] for n, v in vehicles.items()}
    cols: dict[int, dict[str, list[np.ndarray]]] = {k: {} for k in range(2)}
    for i, s in enumerate(scenarios):
        t, meas, _ = training.run_scenario(s, vehicles)
        f = observers[s.vehicle]
        d = np.diag(f.sensor_bias_dc_gain())
        pipeline = replace(base.for_design((d[0], d[1]), f.eigenvalues), hop_s=training.TRAIN_HOP_S)
        feats = pipeline.transform(residuals(f, meas, training.RATE), training.RATE, t)
        lam = vehicles[s.vehicle].eigenvalues
        for k in range(2):
            valid = feats.valid[:, k]
            since = np.full(len(feats.time_s), -np.inf)
            magnitude = np.zeros(len(feats.time_s))
            for fault in s.faults:
                if fault.sensor == ("sprung", "unsprung")[k]:
                    since, magnitude = feats.time_s - fault.start_s, np.full(len(feats.time_s), fault.magnitude)
            n = int(valid.sum())
            for name, value in (
                ("run", np.full(n, i)),
                ("X", feats.X(k)[valid]),
                ("since", since[valid]),
                ("magnitude", magnitude[valid]),
                ("rate", np.full(n, abs(lam[k]))),
            ):
                cols[k].setdefault(name, []).append(value)
        print(f"\rsimulated {i + 1}/{len(scenarios)}", end="", flush=True)
    print()
    return {k: {name: np.concatenate(v) for name, v in c.items()} for k, c in cols.items()}, base.window_s


def labels(w: dict[str, np.ndarray], c: float, window_s: float) -> np.ndarray:
    """training.window_labels' rule with settle constant c: 1, 0 or -1 (left out)."""
    settle = c / w["rate"] + window_s
    return np.where(w["since"] < 0, 0, np.where(w["since"] < settle, -1, 1))


def grouped_predictions(X: np.ndarray, y: np.ndarray, run: np.ndarray) -> np.ndarray:
    """Each window's prediction by the fold that held its run out."""
    pred = np.zeros(len(y), int)
    for train, test in StratifiedGroupKFold(5, shuffle=True, random_state=0).split(X, y, run):
        pred[test] = fit_classifier(X[train], y[train], DEFAULT_KERNEL).predict(X[test])
    return pred


def score(y: np.ndarray, pred: np.ndarray) -> dict[str, float | int]:
    tp, fp = int(np.sum((pred == 1) & (y == 1))), int(np.sum((pred == 1) & (y == 0)))
    fn, tn = int(np.sum((pred == 0) & (y == 1))), int(np.sum((pred == 0) & (y == 0)))
    return {"f0_5_pooled": f_beta(tp, fp, fn), "tp": tp, "fp": fp, "fn": fn, "tn": tn}


def main() -> None:
    started = time.perf_counter()
    scenarios = training.training_scenarios()
    data, window_s = windows()
    out: dict[str, object] = {"kernel": DEFAULT_KERNEL, "runs": len(scenarios), "window_s": window_s}
    for k, sensor in enumerate(("sprung", "unsprung")):
        w = data[k]
        res: dict[str, object] = {"settle_rules": {}}
        for c in CS:
            y = labels(w, c, window_s)
            keep = y >= 0
            cv = training.cross_validate(w["X"][keep], y[keep], DEFAULT_KERNEL, w["run"][keep])
            res["settle_rules"][str(c)] = {"f0_5": cv["f0_5"], "confusion": cv["confusion"], "windows": int(keep.sum())}
        c = training.SETTLE_TIME_CONSTANTS[k]
        y = labels(w, c, window_s)
        keep = y >= 0
        X, yk, run = w["X"][keep], y[keep], w["run"][keep]
        mag = np.abs(w["magnitude"][keep])
        pred = grouped_predictions(X, yk, run)
        missed = (yk == 1) & (pred == 0)
        false = (yk == 0) & (pred == 1)
        res["shipped_rule"] = {
            "c": c,
            **score(yk, pred),
            "missed_by_magnitude": {
                f"{m:g}": [int(np.sum(missed & (mag == m))), int(np.sum((yk == 1) & (mag == m)))]
                for m in sorted(set(mag[yk == 1].tolist()))
            },
            "false_alarms_by_run": {
                str(r): {"windows": int(np.sum(false & (run == r))), "road": scenarios[r].road}
                for r in sorted(set(run[false].tolist()))
            },
        }
        healthy = np.abs(X[yk == 0, 0])
        small = np.abs(X[(yk == 1) & (mag == SMALLEST_BIAS), 0])
        res["overlap"] = {
            "healthy_abs_mean_p50_p99_max": [
                float(np.percentile(healthy, 50)),
                float(np.percentile(healthy, 99)),
                float(healthy.max()),
            ],
            "bias_0.3_abs_mean_p1_p10_p50": [float(np.percentile(small, q)) for q in (1, 10, 50)],
        }
        # Attribution only: the runs of the smallest bias, or with a vertical curve, left out.
        curve = np.array(["sag" in s.road or "crest" in s.road for s in scenarios])
        for name, drop in (("without_0.3_biases", mag == SMALLEST_BIAS), ("without_vertical_curves", curve[run])):
            kept = ~drop
            cv = training.cross_validate(X[kept], yk[kept], DEFAULT_KERNEL, run[kept])
            res[name] = {"f0_5": cv["f0_5"], "confusion": cv["confusion"]}
        out[sensor] = res
        print(sensor, json.dumps(res["settle_rules"]), res["shipped_rule"]["missed_by_magnitude"])
    out["seconds"] = time.perf_counter() - started
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "svm_ceiling.json").write_text(json.dumps(out, indent=1) + "\n")
    (RESULTS / "svm_ceiling.md").write_text(markdown(out))


def markdown(out: dict) -> str:
    lines = [
        "# The SVM's grouped cross-validation: where it stops short of F0.5 0.99",
        "",
        f"Kernel {out['kernel']}, {out['runs']} training runs re-simulated, 5-fold StratifiedGroupKFold by run. "
        "`python benchmarks/svm_ceiling.py`",
        "",
        "| residual | " + " | ".join(f"c = {c:g}" for c in CS) + " |",
        "|---|" + "---|" * len(CS),
    ]
    for k, sensor in enumerate(("sprung", "unsprung")):
        rules = out[sensor]["settle_rules"]
        lines.append(f"| r{k + 1} | " + " | ".join(f"{rules[str(c)]['f0_5']:.4f}" for c in CS) + " |")
    lines += [
        "",
        "F0.5 (mean over folds) by settle rule: windows in the first c/|lambda| + window after an onset left out.",
        "",
    ]
    for k, sensor in enumerate(("sprung", "unsprung")):
        s = out[sensor]["shipped_rule"]
        o = out[sensor]["overlap"]
        missed = ", ".join(f"{m}: {a}/{b}" for m, a, b in ((m, *v) for m, v in s["missed_by_magnitude"].items()))
        runs = "; ".join(f"run {r} ({v['road']}): {v['windows']}" for r, v in s["false_alarms_by_run"].items())
        lines += [
            f"## r{k + 1} at the shipped rule (c = {s['c']:g})",
            "",
            f"- missed faulty windows by |bias| [m/s^2]: {missed}",
            f"- false alarms ({s['fp']} windows): {runs}",
            "- healthy windows' |mean| p50 / p99 / max: "
            + " / ".join(f"{x:.3f}" for x in o["healthy_abs_mean_p50_p99_max"]),
            "- 0.3 m/s^2 bias windows' |mean| p1 / p10 / p50: "
            + " / ".join(f"{x:.3f}" for x in o["bias_0.3_abs_mean_p1_p10_p50"]),
            f"- attribution only (not a model to ship): without the 0.3 biases' windows "
            f"{out[sensor]['without_0.3_biases']['f0_5']:.4f}; without the runs with a vertical curve "
            f"{out[sensor]['without_vertical_curves']['f0_5']:.4f}",
            "",
        ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
