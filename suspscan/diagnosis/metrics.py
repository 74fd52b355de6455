"""Detection metrics against ground truth, per detector and per sensor.

Every detector is judged by its flagged intervals, sampled at the evaluator's window
times, so the SVM and the baselines are scored alike:

- window counts (TP, FP, FN, TN) -> precision, recall, F0.5 (precision weighted, as the
  paper argues a false alarm costs more than a late detection);
- false alarms per hour of healthy data: flagged intervals that start while the sensor
  is healthy and no fault is on the other sensor;
- detection delay: from each fault's onset to the first interval starting after it
  (and before the fault ends); a fault with none is missed;
- isolation errors: intervals on one sensor that start while only the other is faulty.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from suspscan.datatypes import SENSORS

Intervals = list[tuple[float, float | None]]


def _inside(t: np.ndarray, spans: Intervals, end_s: float) -> np.ndarray:
    out = np.zeros(len(t), dtype=bool)
    for a, b in spans:
        out |= (t >= a) & (t <= (end_s if b is None else b))
    return out


def f_beta(tp: int, fp: int, fn: int, beta: float = 0.5) -> float:
    """F-beta from counts; 1.0 when there is nothing to find and nothing was flagged."""
    if tp == 0:
        return 1.0 if fp == 0 and fn == 0 else 0.0
    p, r = tp / (tp + fp), tp / (tp + fn)
    b2 = beta * beta
    return (1 + b2) * p * r / (b2 * p + r)


def score(
    window_s: np.ndarray,
    flagged: dict[str, Intervals],
    truth: dict[str, Intervals],
    duration_s: float,
) -> dict[str, Any]:
    """Metrics of one detector on one log; see the module docstring."""
    out: dict[str, Any] = {}
    for k, sensor in enumerate(SENSORS):
        other = SENSORS[1 - k]
        pred = _inside(window_s, flagged.get(sensor, []), duration_s)
        real = _inside(window_s, truth.get(sensor, []), duration_s)
        tp, fp = int(np.sum(pred & real)), int(np.sum(pred & ~real))
        fn, tn = int(np.sum(~pred & real)), int(np.sum(~pred & ~real))
        starts = np.array([a for a, _ in flagged.get(sensor, [])])
        own = _inside(starts, truth.get(sensor, []), duration_s)
        theirs = _inside(starts, truth.get(other, []), duration_s)
        healthy_s = duration_s - sum((duration_s if b is None else b) - a for a, b in truth.get(sensor, []))
        delays, missed = [], 0
        for a, b in truth.get(sensor, []):
            end = duration_s if b is None else b
            hits = [s for s, _ in flagged.get(sensor, []) if a <= s <= end]
            # An interval already open at the onset detects it at once.
            open_at_onset = any(s < a <= e for s, e in flagged.get(sensor, []))
            if hits or open_at_onset:
                delays.append(0.0 if open_at_onset else min(hits) - a)
            else:
                missed += 1
        precision = tp / (tp + fp) if tp + fp else (1.0 if fn == 0 else 0.0)
        recall = tp / (tp + fn) if tp + fn else 1.0
        out[sensor] = {
            "confusion": {"tp": tp, "fp": fp, "fn": fn, "tn": tn},
            "precision": precision,
            "recall": recall,
            "f0_5": f_beta(tp, fp, fn),
            "false_alarms": int(np.sum(~own & ~theirs)),
            "healthy_hours": max(healthy_s, 0.0) / 3600,
            "faults": len(truth.get(sensor, [])),
            "detected": len(delays),
            "missed": missed,
            "delays_s": delays,
            "isolation_errors": int(np.sum(~own & theirs)),
        }
    return out


def false_alarm_upper_bound(alarms: int, hours: float, confidence: float = 0.95) -> float | None:
    """One-sided upper confidence bound on a Poisson false-alarm rate from ``alarms`` seen
    in ``hours``: chi2(confidence, 2 alarms + 2) / (2 hours), 3.0 / hours for none. [1/h]"""
    from scipy.stats import chi2

    return float(chi2.ppf(confidence, 2 * alarms + 2) / (2 * hours)) if hours > 0 else None


def pool(per_log: list[dict[str, Any]], sensors: Sequence[str] = SENSORS) -> dict[str, Any]:
    """Pooled metrics of one detector over many logs, for each of ``sensors`` that a log
    scored (a method that covers one sensor, a ride height)."""
    out: dict[str, Any] = {}
    for sensor in sensors:
        rows = [m[sensor] for m in per_log if sensor in m]
        if not rows:
            continue
        c = {key: sum(r["confusion"][key] for r in rows) for key in ("tp", "fp", "fn", "tn")}
        delays = [d for r in rows for d in r["delays_s"]]
        hours = sum(r["healthy_hours"] for r in rows)
        alarms = sum(r["false_alarms"] for r in rows)
        out[sensor] = {
            "confusion": c,
            "precision": c["tp"] / (c["tp"] + c["fp"]) if c["tp"] + c["fp"] else 1.0,
            "recall": c["tp"] / (c["tp"] + c["fn"]) if c["tp"] + c["fn"] else 1.0,
            "f0_5": f_beta(c["tp"], c["fp"], c["fn"]),
            "false_alarms": alarms,
            "healthy_hours": hours,
            "false_alarms_per_hour": alarms / hours if hours else 0.0,
            "false_alarms_per_hour_upper_95": false_alarm_upper_bound(alarms, hours),
            "faults": sum(r["faults"] for r in rows),
            "detected": sum(r["detected"] for r in rows),
            "missed": sum(r["missed"] for r in rows),
            "delay_median_s": float(np.median(delays)) if delays else None,
            "delay_p95_s": float(np.percentile(delays, 95)) if delays else None,
            "delay_max_s": float(np.max(delays)) if delays else None,
            "isolation_errors": sum(r["isolation_errors"] for r in rows),
        }
    return out
