"""Scores of the detectors on labelled logs: ``suspscan evaluate``.

Each log is diagnosed as ``analyze`` does it; its labels (a ``.labels.json``, a label
topic or label columns) give each detector's confusion, false alarms per hour and
detection delays (:mod:`suspscan.diagnosis.metrics`), pooled over the logs. The methods
of the paper's comparison (:mod:`suspscan.diagnosis.comparison`), each at the same
calibrated false-alarm budget, are scored the same way in ``comparison``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from suspscan.config.car import Car
from suspscan.datatypes import SENSORS
from suspscan.diagnosis.car import diagnose_car
from suspscan.diagnosis.comparison import METHODS, compare, load_thresholds
from suspscan.diagnosis.corner import DETECTORS
from suspscan.diagnosis.evaluator import Evaluator, ModelError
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
    budget_per_h: float | None
    notes: list[str] = field(default_factory=list)
    """Why the comparison (or a method of it) was not run, and rates it was not
    calibrated at, per log."""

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
            "comparison": {"budget_per_h": self.budget_per_h, "notes": self.notes, "methods": rows},
        }


def evaluate_logs(logs: list[Path], car: Car, evaluator: Evaluator) -> Evaluation:
    """Diagnose every labelled log of the one-corner ``car`` with ``evaluator`` and score
    the detectors and the compared methods (the sliding-mode observer where the corner
    has a ride-height sensor).

    Raises
    ------
    SuspscanError
        A log cannot be read, or carries no labels; the corner lacks an accelerometer.
    """
    (name, corner), *more = car.corners.items()
    if more or not set(SENSORS) <= set(corner.sensors):
        raise SuspscanError(
            f"{car.path or car.name}: evaluate scores a corner's body and wheel accelerometers; "
            f"corner {name} has {', '.join(corner.sensors) or 'no sensor'}"
        )
    per_log, compared, notes = {}, [], []
    try:
        thresholds = load_thresholds()
    except ModelError as err:
        thresholds, notes = None, [str(err)]
    for log in logs:
        cd = diagnose_car(log, car, evaluator)
        d = cd.corners[name]
        if d.metrics is None:
            raise SuspscanError(f"{log}: no labels (no .labels.json, label topic or label columns); cannot evaluate")
        per_log[str(log)] = d.metrics
        if thresholds is None:
            continue
        try:
            c = compare(d, cd.ride_height(name), thresholds)
        except ModelError as err:
            notes.append(f"{log}: {err}")
            continue
        compared.append(c.metrics or {})
        notes += [f"{log}: {n}" for n in c.notes]
    pooled = {det: pool([m[det] for m in per_log.values()]) for det in DETECTORS}
    comparison = {}
    for method in METHODS:
        runs = [m[method] for m in compared if method in m]
        if runs:
            comparison[method] = pool(runs, list(runs[0]))
    budget = thresholds.budget_per_h if thresholds else None
    return Evaluation(evaluator.model_id, per_log, pooled, comparison, budget, notes)
