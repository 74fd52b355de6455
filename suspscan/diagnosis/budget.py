"""The verdict's false-alarm budget: one healthy false-alarm rate per sensor, split among
the verdict detectors, with each detector's threshold for its share.

The budget is data with provenance, like the frozen model: ``models/budget.json``,
written by ``benchmarks/calibrate_budget.py`` from healthy calibration drives of their
own (seeds apart from training's and the held-out sets', ISO A-E and bumps, 100, 500
and 1000 Hz, every real-car effect of :mod:`suspscan.simulation.effects`). Each entry
names its detector's statistic, its share [1/h], how its threshold was set
(``calibrated``: for its share, along the statistic's fitted exceedance tail
(:func:`fitted_threshold`); ``fixed``: a physical or frozen limit whose healthy rate the
calibration measures), and the alarms it raised on the calibration drives with their hours.

The committed file calibrates the sequential test's thresholds (per sensor and kind) and
the noise test's scale on its road-following limit per sensor, for the split band and for
the whole band (below ``min_noise_rate_hz``) [-]. It measures what the SVM's threshold on
its decision [-] and the level test's limit [m/s^2] would be for their shares
(``for_share``) and keeps them fixed; a budget that calibrates them
(``calibrate_budget.py --take-fixed``) is read too. The thresholds on the residuals (the
sequential, SVM and level tests') hold for one observer design and one frozen model: the
file records them (``design``) and :func:`design_problem` refuses it for another.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.datatypes import SENSORS
from suspscan.diagnosis.evaluator import ModelError, read_model_document

SCHEMA = "suspscan.budget/1"
PER_SENSOR_PER_H = 0.05
"""The verdict's healthy false-alarm rate per sensor, the sum of the detectors' shares. [1/h]"""
HOW = ("calibrated", "fixed")
NOISE_BANDS = ("band", "whole_band")
"""The noise test's two readings, each with its own calibrated scale: the split band
above the wheel hop, and the whole band where the sample rate leaves no split."""
RERUN = "rerun `python benchmarks/calibrate_budget.py`"


@dataclass(frozen=True)
class Share:
    """One detector's part of the budget: its statistic (in words), its share [1/h],
    how its threshold was set, the threshold per sensor (and per kind for the
    sequential test's step and ramp) [in the statistic's unit], and its alarms on the
    healthy calibration drives per sensor over ``hours`` [h]."""

    detector: str
    statistic: str
    per_h: float
    how: str
    threshold: dict[str, Any]
    alarms: dict[str, int]
    hours: float


@dataclass(frozen=True)
class Budget:
    """The budget per sensor [1/h], each detector's :class:`Share`, the design the
    residual thresholds hold for (FIO eigenvalues [1/s], post gain, the model's sha256)
    and the calibration's provenance (script, commit, seeds, drives, hours)."""

    per_sensor_per_h: float
    shares: dict[str, Share]
    design: dict[str, Any]
    calibration: dict[str, Any]

    def sequential_threshold(self, sensor: str, kind: str) -> float:
        """The sequential test's alarm threshold on max_L z_L^2/2 for ``kind`` (step, ramp). [-]"""
        return float(self.shares["sequential"].threshold[sensor][kind])

    def level_limits(self) -> tuple[float, float] | None:
        """The level test's limits (body, wheel) on the retimed 0.5 s mean [m/s^2], or
        None where its share is ``fixed`` (``detectors.LEVEL_LIMIT`` then holds)."""
        share = self.shares["level"]
        if share.how != "calibrated":
            return None
        return (float(share.threshold["sprung"]), float(share.threshold["unsprung"]))

    def svm_thresholds(self) -> tuple[float, float] | None:
        """The verdict's thresholds (r1, r2) on the frozen SVM's decision value, or None
        where its share is ``fixed`` (the model's own 0 then holds). [-]"""
        share = self.shares["svm"]
        if share.how != "calibrated":
            return None
        return (float(share.threshold["sprung"]), float(share.threshold["unsprung"]))

    def noise_scales(self) -> dict[str, tuple[float, float]] | None:
        """The noise test's scales (body, wheel) on its road-following limit, per band
        (``band``: the split band; ``whole_band``: below ``min_noise_rate_hz``) [-], or
        None where its share is ``fixed`` (a scale of 1)."""
        share = self.shares["noise"]
        if share.how != "calibrated":
            return None
        t = share.threshold
        return {b: (float(t["sprung"][b]), float(t["unsprung"][b])) for b in NOISE_BANDS}


def budget_path() -> Path:
    """The committed budget file."""
    return Path(str(resources.files("suspscan.diagnosis") / "models" / "budget.json"))


def budget_from_dict(doc: Any) -> Budget:
    """A :class:`Budget` from the budget file's document; checks the schema, that the
    shares are positive and sum to the budget, that every share has an alarm count per
    sensor, and that the sequential test's thresholds are positive. Raises
    :class:`ModelError` with the reason."""
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        found = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise ModelError(f"false-alarm budget: schema {found!r}, expected {SCHEMA!r}; {RERUN}")
    try:
        shares = {}
        for name, e in doc["shares"].items():
            share = Share(name, str(e["statistic"]), float(e["per_h"]), str(e["how"]), dict(e["threshold"]),
                          {s: int(e["alarms"][s]) for s in SENSORS}, float(e["hours"]))  # fmt: skip
            if share.how not in HOW or not share.per_h > 0:
                raise ValueError(f"{name}: how {share.how!r}, share {share.per_h}")
            shares[name] = share
        budget = Budget(float(doc["per_sensor_per_h"]), shares, dict(doc["design"]), dict(doc["calibration"]))
        for s in SENSORS:
            for kind in ("step", "ramp"):
                if not budget.sequential_threshold(s, kind) > 0:
                    raise ValueError(f"sequential {s} {kind} threshold")
        thresholds = list(budget.level_limits() or ()) + [x for v in (budget.noise_scales() or {}).values() for x in v]
        if not all(np.isfinite(x) and x > 0 for x in thresholds):
            raise ValueError(f"level or noise thresholds {thresholds}")
        if not all(np.isfinite(x) and x >= 0 for x in budget.svm_thresholds() or ()):
            raise ValueError(f"svm thresholds {budget.svm_thresholds()}")
        for key in ("eigenvalues", "post_gain", "model_sha256"):
            budget.design[key]  # noqa: B018 (checked present)
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise ModelError(f"false-alarm budget: malformed ({type(err).__name__}: {err}); {RERUN}") from None
    total = sum(s.per_h for s in shares.values())
    if not np.isclose(total, budget.per_sensor_per_h, rtol=1e-6):
        raise ModelError(
            f"false-alarm budget: the shares sum to {total:g}/h, not {budget.per_sensor_per_h:g}/h; {RERUN}"
        )
    return budget


def load_budget(path: Path | None = None) -> Budget:
    """The committed budget (``models/budget.json``) or the one at ``path``. Raises
    :class:`ModelError` when it cannot be read or is not a budget."""
    return budget_from_dict(read_model_document(path or budget_path(), "the false-alarm budget"))


@cache
def committed_budget() -> Budget:
    """The committed budget, read once."""
    return load_budget()


def fitted_threshold(levels: np.ndarray, episodes: np.ndarray, hours: float, target_per_h: float) -> dict[str, Any]:
    """The threshold at which a healthy statistic makes ``target_per_h`` alarm episodes
    per hour, from its episode counts ``episodes`` beyond each of the increasing
    ``levels`` over ``hours`` [h] of healthy calibration drives. The log of the rate is
    fitted as a line in the level over the tail (the levels crossed at least 3 and at
    most 30 times; a Gaussian statistic's tail falls faster, so the line errs high) and
    extrapolated when the target lies below the rates these hours can show. Never below
    the first level no episode crossed, so these drives raise none at the threshold.
    Returns the threshold, the extrapolation, the peak, the fit and the tail's counts;
    raises ValueError without hours, without a tail of two levels, or where it does not
    fall, and where the last level is still crossed."""
    levels, episodes = np.asarray(levels, dtype=float), np.asarray(episodes)
    if not hours > 0:
        raise ValueError(f"no healthy hours to fit ({hours})")
    crossed = np.flatnonzero(episodes > 0)
    if crossed.size and crossed[-1] + 1 >= len(levels):
        raise ValueError(f"healthy episodes beyond the last level {levels[-1]:g}: widen the levels")
    clear = float(levels[crossed[-1] + 1]) if crossed.size else float(levels[0])
    tail = (episodes >= 3) & (episodes <= 30)
    if tail.sum() < 3:
        tail = episodes >= 1
    if tail.sum() < 2:
        raise ValueError("fewer than two levels with healthy episodes: no tail to fit; add calibration drives")
    slope, intercept = np.polyfit(levels[tail], np.log(episodes[tail] / hours), 1)
    if not slope < 0:
        raise ValueError(f"the healthy tail does not fall (slope {slope:g}): no threshold for a share")
    h = (np.log(target_per_h) - intercept) / slope
    return {
        "threshold": float(max(h, clear)),
        "extrapolated": float(h),
        "first_clear_level": clear,
        "fit": {"slope_per_unit": float(slope), "intercept_log_per_h": float(intercept)},
        "levels": [round(float(u), 4) for u in levels[tail]],
        "episodes": [int(c) for c in episodes[tail]],
        "hours": hours,
    }


def design_problem(
    budget: Budget, eigenvalues: tuple[float, ...], post_gain: tuple[float, ...], model_sha256: str
) -> str | None:
    """Why the budget's residual thresholds do not hold for this observer design
    (eigenvalues Lambda [1/s], post gain M) and model, or None when they do: the judged
    residual's healthy spread and its response to a fault follow from (Lambda, M) and
    the frozen model's low-pass and scale."""
    d = budget.design
    lam, m = d["eigenvalues"], d["post_gain"]
    if len(lam) != len(eigenvalues) or not np.allclose(lam, eigenvalues) or not np.allclose(m, post_gain):
        return (f"the false-alarm budget was calibrated for the observer eigenvalues {lam} 1/s and post gain {m}; "
                f"this vehicle's are {list(eigenvalues)} and {list(post_gain)}")  # fmt: skip
    if d["model_sha256"] != model_sha256:
        return f"the false-alarm budget was calibrated with the model {d['model_sha256'][:12]}, not {model_sha256[:12]}"
    return None
