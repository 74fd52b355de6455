"""Scores of the detectors on labelled logs: ``suspscan evaluate``.

Each log is diagnosed as ``analyze`` does it; its labels (a ``.labels.json``, a label
topic or label columns) give each detector's confusion, false alarms per hour and
detection delays (:mod:`suspscan.diagnosis.metrics`), pooled over the logs. The methods
of the paper's comparison (:mod:`suspscan.diagnosis.comparison`), each at the same
calibrated false-alarm budget, are scored the same way in ``comparison``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from suspscan.config.vehicle import Vehicle
from suspscan.diagnosis.comparison import METHODS, compare, load_thresholds
from suspscan.diagnosis.corner import DETECTORS, diagnose
from suspscan.diagnosis.evaluator import Evaluator
from suspscan.diagnosis.metrics import pool
from suspscan.errors import SuspscanError


@dataclass(frozen=True)
class Evaluation:
    """The metrics of every detector on each log (keyed by the log's path) and pooled
    over all of them, for the model ``model_id``; and ``comparison``, each compared
    method's pooled metrics per sensor it covers at the budget ``budget_per_h``."""

    model_id: str
    per_log: dict[str, dict[str, Any]]
    pooled: dict[str, Any]
    comparison: dict[str, dict[str, Any]]
    budget_per_h: float

    def to_dict(self) -> dict[str, Any]:
        """The ``suspscan.evaluate/1`` document of ``suspscan evaluate --json``."""
        rows = [
            {"method": name, "label": METHODS[name].label, "reference": METHODS[name].reference, "sensors": per}
            for name, per in self.comparison.items()
        ]
        return {
            "schema": "suspscan.evaluate/1",
            "model": self.model_id,
            "logs": self.per_log,
            "pooled": self.pooled,
            "comparison": {"budget_per_h": self.budget_per_h, "methods": rows},
        }


def evaluate_logs(logs: list[Path], vehicle: Vehicle, evaluator: Evaluator) -> Evaluation:
    """Diagnose every labelled log with ``vehicle`` and ``evaluator`` and score the detectors.

    Raises
    ------
    SuspscanError
        A log cannot be read, or carries no labels.
    """
    thresholds = load_thresholds()
    per_log, compared = {}, []
    for log in logs:
        d = diagnose(log, vehicle, evaluator)
        if d.metrics is None:
            raise SuspscanError(f"{log}: no labels (no .labels.json, label topic or label columns); cannot evaluate")
        per_log[str(log)] = d.metrics
        compared.append(compare(d, thresholds=thresholds).metrics or {})
    pooled = {det: pool([m[det] for m in per_log.values()]) for det in DETECTORS}
    comparison = {}
    for name in METHODS:
        runs = [m[name] for m in compared if name in m]
        if runs:
            covered = [s for s in runs[0]]
            comparison[name] = {s: v for s, v in pool([_both(r) for r in runs]).items() if s in covered}
    return Evaluation(evaluator.model_id, per_log, pooled, comparison, thresholds.budget_per_h)


def _both(per_sensor: dict[str, Any]) -> dict[str, Any]:
    """A method's metrics with an empty entry for a sensor it does not cover, for :func:`pool`."""
    empty = {"confusion": {"tp": 0, "fp": 0, "fn": 0, "tn": 0}, "false_alarms": 0, "healthy_hours": 0.0,
             "faults": 0, "detected": 0, "missed": 0, "delays_s": [], "isolation_errors": 0}  # fmt: skip
    return {s: per_sensor.get(s, empty) for s in ("sprung", "unsprung")}
