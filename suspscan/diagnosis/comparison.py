"""The methods of the paper's comparison (issue 30), each at one false-alarm budget.

The paper argues for the FIO + SVM against parity space ([19], [20]), an adaptive
threshold on a full-car model ([21]) and a sliding-mode observer with a displacement
sensor ([17]). Each method here turns its own residual into a statistic per sensor, and
flags where the statistic exceeds the method's threshold. Every threshold is calibrated
for the same budget, ``BUDGET_PER_H`` false alarms per hour per sensor, on the same
healthy calibration drives (``models/comparison_thresholds.json``, written by
``benchmarks/comparison.py calibrate``), so that methods are compared at equal false
alarms and not each at its best-looking point.

The statistics (one value per sample, or per window for the SVM):

- ``fio_svm``: the frozen SVM's decision value on each window's features (the paper's
  evaluator; the product's SVM flags at 0, here at the budget's offset);
- ``sequential``: the GLR of :mod:`suspscan.diagnosis.sequential`, the larger of its step
  and ramp statistics each over its own committed threshold;
- ``parity_space``: |parity-space residual| (:mod:`suspscan.model.parity_space`), scaled
  to equivalent bias and low-passed as the FIO's residual is;
- ``adaptive_threshold``: |FIO body residual| over T(t) = theta_0 + theta_1 E(t)
  (:mod:`suspscan.diagnosis.adaptive`), body sensor only, as in [21];
- ``sliding_mode``: |sliding-mode residual| (:mod:`suspscan.model.sliding_mode`), where the
  corner has a ride-height sensor;
- ``fixed_threshold``: |FIO residual| (scaled, low-passed), one fixed threshold;
- ``limit_check``: |a|, the acceleration itself against one limit.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import SENSORS
from suspscan.diagnosis.adaptive import AdaptiveThreshold, road_excitation
from suspscan.diagnosis.corner import MIN_SAMPLE_RATE_HZ
from suspscan.diagnosis.evaluator import (
    Evaluator,
    IntervalRule,
    ModelError,
    intervals_from_indicator,
    read_model_document,
    segment_cuts,
)
from suspscan.diagnosis.features import FeaturePipeline, WindowFeatures
from suspscan.diagnosis.metrics import score
from suspscan.diagnosis.sequential import (
    KINDS,
    SequentialResult,
    calibration_path,
    fault_templates,
    load_calibration,
    sequential_test,
)
from suspscan.diagnosis.types import Diagnosis
from suspscan.errors import SuspscanError
from suspscan.model.observer import FaultIsolationObserver, design_for_vehicle
from suspscan.model.parity_space import design_parity_space, parity_space_residuals
from suspscan.model.sliding_mode import SETTLE_S as SMO_SETTLE_S
from suspscan.model.sliding_mode import design_sliding_mode, sliding_mode_residuals

SCHEMA = "suspscan.comparison/1"
BUDGET_PER_H = 0.1
"""The false-alarm budget of every compared method: alarms per hour per sensor on the
calibration drives. [1/h]"""


@dataclass(frozen=True)
class Method:
    """A compared method: its label, its reference, the residual it judges, its
    assumptions, and the sensors it can cover."""

    name: str
    label: str
    reference: str
    statistic: str
    assumptions: str
    sensors: tuple[str, ...]


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("fio_svm", "FIO + SVM", "the paper (Jeong, Choi and Choi)",
               "SVM decision value on each window's [|mean|, std] of the FIO residual",
               "quarter car (4) with bounded damping; road input unknown", SENSORS),
        Method("sequential", "FIO + sequential test", "GLR for a step or a ramp (Lai 1998)",
               "GLR of the judged FIO residual against the log's own baseline",
               "a change after the first 17 s of a segment", SENSORS),
        Method("parity_space", "parity space", "Börner, Isermann and Schmitt [19]; Varrier et al. [20]",
               "|parity residual|, the road input decoupled over a window of s+1 samples",
               "the discretised model at the damping midpoint c0; damping uncertainty not decoupled", SENSORS),
        Method("adaptive_threshold", "adaptive threshold", "Kim and Lee [21]",
               "|FIO body residual| / (theta_0 + theta_1 E), E the wheel's rms acceleration",
               "body sensor only; the form fitted on healthy drives", ("sprung",)),
        Method("sliding_mode", "sliding-mode observer", "Chamseddine and Noura [17]",
               "|sliding-mode residual|, injection on the ride height",
               "a ride-height (displacement) sensor at the corner", (*SENSORS, "deflection")),
        Method("fixed_threshold", "FIO + fixed threshold", "the paper's baseline",
               "|FIO residual|, scaled and low-passed", "as the FIO", SENSORS),
        Method("limit_check", "limit checking", "traditional",
               "|a|, the measured acceleration", "none: no model", SENSORS),
    )
}  # fmt: skip
"""Every compared method, by name, in the order of the tables."""


@dataclass(frozen=True)
class Statistic:
    """One method's statistic: ``value[sensor]`` at ``time_s`` [s], NaN where the method
    does not decide (a warm-up, a gap). Flags are value > threshold."""

    time_s: np.ndarray
    value: dict[str, np.ndarray]


@dataclass(frozen=True)
class Thresholds:
    """The calibrated thresholds: per method and sensor; the adaptive threshold's form;
    the budget [1/h]; and the document with its provenance."""

    threshold: dict[str, dict[str, float]]
    adaptive: AdaptiveThreshold
    budget_per_h: float
    doc: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class CornerInput:
    """What the methods read of one diagnosed corner: the conditioned accelerations a_s,
    a_u (N, 2) [m/s^2] at ``time_s`` [s] and ``sample_rate`` [Hz] with their segments
    and per-segment warm-ups [s]; the FIO and its feature pipeline; the scaled low-passed
    and the judged residuals (N, 2) [m/s^2]; the SVM's window features; and the ride
    height (N,) [m] where the corner has one."""

    vehicle: Vehicle
    time_s: np.ndarray
    accel: np.ndarray
    sample_rate: float
    segments: list[tuple[int, int]]
    warmups_s: list[tuple[float, float]]
    fio: FaultIsolationObserver
    pipeline: FeaturePipeline
    scaled_lowpassed: np.ndarray
    judged: np.ndarray
    features: WindowFeatures
    evaluator: Evaluator
    deflection: np.ndarray | None = None
    decisions: np.ndarray | None = None  # (n_windows, 2) the SVM's on ``features``, when the diagnosis kept them
    sequential: tuple[SequentialResult, ...] = ()
    """The sequential test on these inputs under the committed thresholds, when the
    diagnosis ran it (:attr:`~suspscan.diagnosis.verdict.ResidualContext.sequential_committed`)."""


def _decided(x: np.ndarray, c: CornerInput, k: int) -> np.ndarray:
    """``x`` (N,) with NaN before each segment's warm-up of residual k and outside segments."""
    out = np.full(len(x), np.nan)
    for (start, stop), warm in zip(c.segments, c.warmups_s, strict=True):
        first = start + int(round(warm[k] * c.sample_rate))
        out[first:stop] = x[first:stop]
    return out


def _per_segment(
    c: CornerInput, y: np.ndarray, residual: Callable[[np.ndarray], np.ndarray], start_s: float
) -> np.ndarray:
    """A residual generator run over each segment of ``y`` (N, p): its scaled residuals
    (N, p) low-passed as the FIO's are, NaN for the generator's own start ``start_s`` [s]
    (a window filling, an observer settling) and the low-pass's settling after it
    (:attr:`FeaturePipeline.settle_s`)."""
    out = np.full(y.shape, np.nan)
    first = int(round((start_s + c.pipeline.settle_s) * c.sample_rate))
    for start, stop in c.segments:
        r = residual(y[start:stop])
        began = _first_finite_row(r)
        rest = r[began:]
        if not np.isfinite(rest).all():  # else nan_to_num would only copy it
            rest = np.nan_to_num(rest)
        low = np.full(r.shape, np.nan)
        low[began:] = c.pipeline.lowpassed(rest, c.sample_rate)
        low[: max(first, began)] = np.nan
        out[start:stop] = low
    return out


def _first_finite_row(r: np.ndarray, block: int = 4096) -> int:
    """``int(np.argmax(np.isfinite(r).all(axis=1)))`` of a residual (n, p): the first row
    with no NaN (after a generator's start), 0 when there is none; found in growing blocks
    from the start rather than over the whole log."""
    a = 0
    while a < len(r):
        ok = np.isfinite(r[a : a + block]).all(axis=1)
        if ok.any():
            return a + int(np.argmax(ok))
        a, block = a + block, 2 * block
    return 0


def _svm(c: CornerInput) -> Statistic:
    value = {}
    # Below the rate the FIO + SVM was validated at it decides nothing, as in the verdict.
    decides = len(c.features.time_s) > 0 and c.sample_rate >= MIN_SAMPLE_RATE_HZ
    for k, sensor in enumerate(SENSORS):
        if not decides:
            d = np.zeros(0)
        elif c.decisions is not None:  # the diagnosis's own: computed once
            d = c.decisions[:, k]
        else:
            d = c.evaluator.classifiers[k].decision_function(c.features.X(k))
        value[sensor] = (
            np.where(c.features.valid[:, k], d, np.nan) if decides else np.full(len(c.features.time_s), np.nan)
        )
    return Statistic(c.features.time_s, value)


def _sequential(c: CornerInput) -> Statistic:
    cal = load_calibration()
    results = c.sequential
    if not results:  # the diagnosis did not run it: its segments were cut at a saturation
        templates = fault_templates(c.fio, c.pipeline, c.sample_rate)
        results = sequential_test(c.judged, c.time_s, c.segments, c.warmups_s, templates, cal, c.sample_rate)
    value = {}
    for r in results:
        # Each kind over its own committed threshold, so that one budget threshold
        # applies to both; held onto the log's samples (each sensor is tested from its
        # own warm-up, at the test's rate), NaN where it was not tested (a gap).
        stat = np.fmax.reduce([r.statistic[k] / cal.threshold[r.sensor][k] for k in KINDS])
        held = np.full(len(c.time_s), np.nan)
        if len(r.time_s) > 1:
            i = np.clip(last_at_or_before(r.time_s, c.time_s), 0, len(r.time_s) - 1)
            tested = (c.time_s >= r.time_s[0]) & (c.time_s - r.time_s[i] <= 1.5 * np.median(np.diff(r.time_s)))
            held[tested] = stat[i[tested]]
        value[r.sensor] = held
    return Statistic(c.time_s, value)


def last_at_or_before(times: np.ndarray, at: np.ndarray) -> np.ndarray:
    """For each of ``at`` (N,) [s], ascending, the index of the last of ``times`` (n,)
    [s], ascending, at or before it (-1 before the first): ``np.searchsorted(times, at,
    side="right") - 1``, from n binary searches rather than N (an hour's test at 50 Hz
    held onto 1 kHz samples)."""
    # at[j] >= times[m] exactly when j >= the first j at or past times[m]: the count of
    # such m at each j is a cumulative count.
    first = np.searchsorted(at, times, side="left")
    index = np.bincount(first, minlength=len(at) + 1)[: len(at)]
    # In place: one (N,) array, as searchsorted's own result is.
    np.cumsum(index, out=index)
    index -= 1
    return index


def _parity(c: CornerInput) -> Statistic:
    design = design_parity_space(c.vehicle, c.sample_rate, lowpass_hz=c.pipeline.lowpass_hz)
    r = _per_segment(c, c.accel, lambda y: parity_space_residuals(design, y), design.span_s)
    return Statistic(c.time_s, {s: _decided(np.abs(r[:, k]), c, k) for k, s in enumerate(SENSORS)})


def excitation(c: CornerInput) -> np.ndarray:
    """The adaptive threshold's excitation E (N,) over each segment, NaN outside. [m/s^2]"""
    e = np.full(len(c.time_s), np.nan)
    for start, stop in c.segments:
        e[start:stop] = road_excitation(c.accel[start:stop, 1], c.sample_rate)
    return e


def _adaptive(c: CornerInput, form: AdaptiveThreshold) -> Statistic:
    body = _decided(np.abs(c.scaled_lowpassed[:, 0]), c, 0) / form(excitation(c))
    return Statistic(c.time_s, {"sprung": body})


def _sliding_mode(c: CornerInput) -> Statistic | None:
    if c.deflection is None:
        return None
    outputs = (*SENSORS, "deflection")
    design = design_sliding_mode(c.vehicle, c.sample_rate, outputs)
    y = np.column_stack([c.accel, c.deflection])
    r = _per_segment(c, y, lambda seg: sliding_mode_residuals(design, seg), SMO_SETTLE_S)
    # The deflection residual decides after the wheel's warm-up, the longer one.
    return Statistic(c.time_s, {s: _decided(np.abs(r[:, k]), c, min(k, 1)) for k, s in enumerate(outputs)
                                if s in design.covers})  # fmt: skip


def _fixed(c: CornerInput) -> Statistic:
    return Statistic(c.time_s, {s: _decided(np.abs(c.scaled_lowpassed[:, k]), c, k) for k, s in enumerate(SENSORS)})


def _limit(c: CornerInput) -> Statistic:
    return Statistic(c.time_s, {s: np.abs(c.accel[:, k]) for k, s in enumerate(SENSORS)})


def statistics(c: CornerInput, adaptive: AdaptiveThreshold, notes: list[str] | None = None) -> dict[str, Statistic]:
    """Every method's statistic on one corner. A method that does not apply (the sliding-
    mode observer without a ride-height sensor) is left out, and so is one that cannot be
    designed for this vehicle, with the reason appended to ``notes``."""
    return dict(each_statistic(c, adaptive, notes))


def each_statistic(
    c: CornerInput, adaptive: AdaptiveThreshold, notes: list[str] | None = None
) -> Iterator[tuple[str, Statistic]]:
    """:func:`statistics` one method at a time, as (name, statistic): a caller that keeps
    only each one's intervals holds one hour's statistic at a time, not all of them."""
    runs: dict[str, Callable[[], Statistic | None]] = {
        "fio_svm": lambda: _svm(c),
        "sequential": lambda: _sequential(c),
        "parity_space": lambda: _parity(c),
        "adaptive_threshold": lambda: _adaptive(c, adaptive),
        "sliding_mode": lambda: _sliding_mode(c),
        "fixed_threshold": lambda: _fixed(c),
        "limit_check": lambda: _limit(c),
    }
    for name, run in runs.items():
        try:
            stat = run()
        except SuspscanError as err:
            if notes is not None:
                notes.append(f"{METHODS[name].label}: not run: {err}")
            continue
        if stat is not None:
            yield name, stat
            stat = None  # not held while the next one is computed


RULE = IntervalRule()
"""Flags become intervals as the product's detectors' do (0.3 s minimum, 1 s hold)."""


def intervals(
    stat: Statistic, sensor: str, threshold: float, rule: IntervalRule = RULE, cuts: np.ndarray | None = None
) -> list[tuple[float, float]]:
    """The flagged intervals [s] of one sensor's statistic beyond ``threshold``
    (``cuts``: :func:`~suspscan.diagnosis.evaluator.segment_cuts` of its times, else found)."""
    # NaN (not decided) is never beyond a threshold: no NaN-free copy of the statistic.
    flags = np.greater(stat.value[sensor], threshold)
    return intervals_from_indicator(stat.time_s, flags, rule, cuts)


RULES = {"limit_check": replace(RULE, recurring=True)}
"""Per method where it differs from ``RULE``: a raw acceleration crosses a limit for single
samples (each half period of the wheel hop), so its exceedances merge first, as the
product's limit check does (:class:`~suspscan.diagnosis.evaluator.IntervalRule`)."""


def compared_intervals(
    stats: Iterable[tuple[str, Statistic]] | dict[str, Statistic], thresholds: Thresholds
) -> dict[str, dict[str, list[tuple[float, float]]]]:
    """Each method's flagged intervals per sensor it covers, at the calibrated thresholds;
    ``stats`` by name, or as (name, statistic) pairs (:func:`each_statistic`)."""
    # Most methods share the samples' times: their gaps' cuts found once a times array,
    # the first time one of its statistics flags anything. Kept beside the array itself,
    # so that its id is not one of a freed array's.
    cuts: list[tuple[np.ndarray, np.ndarray]] = []

    def cuts_of(time_s: np.ndarray) -> np.ndarray:
        found = next((cut for times, cut in cuts if times is time_s), None)
        if found is None:
            found = segment_cuts(time_s)
            cuts.append((time_s, found))
        return found

    def flagged(name: str, stat: Statistic, sensor: str) -> list[tuple[float, float]]:
        threshold = thresholds.threshold[name][sensor]
        if len(stat.time_s) == 0 or not np.greater(stat.value[sensor], threshold).any():
            return []
        return intervals(stat, sensor, threshold, RULES.get(name, RULE), cuts_of(stat.time_s))

    out = {}
    for name, stat in stats.items() if isinstance(stats, dict) else stats:
        out[name] = {s: flagged(name, stat, s) for s in stat.value}
        del stat  # not held while the next one is computed
    return out


DESIGN_KEYS = ("eigenvalues", "post_gain", "model_sha256", "sequential_sha256", "sample_rate_hz")
"""What the thresholds were calibrated with, recorded in their ``design`` and checked at run time."""


def sequential_sha256() -> str:
    """The sha256 of the committed sequential thresholds, over which the sequential
    statistic is normalised."""
    return hashlib.sha256(calibration_path().read_bytes()).hexdigest()


def thresholds_path() -> Path:
    """The committed thresholds file."""
    return Path(str(resources.files("suspscan.diagnosis") / "models" / "comparison_thresholds.json"))


def thresholds_from_dict(doc: Any) -> Thresholds:
    """The thresholds of a ``suspscan.comparison/1`` document; checks its schema, that
    every method has a finite threshold for every sensor it covers, and the form of the
    adaptive threshold. Raises :class:`ModelError` with the reason."""
    rerun = "rerun `python benchmarks/comparison.py calibrate`"
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        found = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise ModelError(f"comparison thresholds: schema {found!r}, expected {SCHEMA!r}")
    try:
        threshold = {}
        for name, method in METHODS.items():
            entry = {s: float(h) for s, h in doc["thresholds"].get(name, {}).items()}
            if set(entry) != set(method.sensors) or not all(np.isfinite(list(entry.values()))):
                raise ModelError(
                    f"comparison thresholds: {name} needs a finite threshold for each of "
                    f"{', '.join(method.sensors)}, found {sorted(entry) or 'none'}; {rerun}"
                )
            threshold[name] = entry
        a = doc["adaptive"]
        adaptive = AdaptiveThreshold(float(a["theta_0"]), float(a["theta_1"]))
        budget = float(doc["budget_per_h"])
        missing = [k for k in DESIGN_KEYS if k not in doc["design"]]
        if missing:
            raise KeyError(f"design.{missing[0]}")
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise ModelError(f"comparison thresholds: malformed ({type(err).__name__}: {err}); {rerun}") from None
    if not adaptive.theta_0 > 0 or adaptive.theta_1 < 0 or budget != BUDGET_PER_H:
        raise ModelError(f"comparison thresholds: form {adaptive.form}, budget {budget}/h; {rerun}")
    return Thresholds(threshold, adaptive, budget, doc)


def load_thresholds(path: Path | None = None) -> Thresholds:
    """The committed thresholds (``models/comparison_thresholds.json``) or those at ``path``.
    Raises :class:`ModelError` when the file cannot be read or is not a thresholds file."""
    return thresholds_from_dict(read_model_document(path or thresholds_path(), "the comparison thresholds"))


def check_design(thresholds: Thresholds, c: CornerInput) -> str | None:
    """Why the thresholds do not hold for this corner, or None when they do: they were
    calibrated for one FIO design (Lambda, M), one frozen SVM (its sha256, which the
    SVM's offset and the features' scale belong to) and one set of sequential thresholds
    (which its statistic is normalised by). Another sample rate gets :func:`rate_note`."""
    d = thresholds.doc["design"]
    lam, m, fio = d["eigenvalues"], d["post_gain"], c.fio
    if len(lam) != len(fio.eigenvalues) or not np.allclose(lam, fio.eigenvalues) or not np.allclose(m, fio.post_gain):
        return (f"the comparison's thresholds were calibrated for Lambda = {lam}, M = {m}; this design has "
                f"Lambda = {list(fio.eigenvalues)}, M = {list(fio.post_gain)}")  # fmt: skip
    if d["model_sha256"] != c.evaluator.sha256:
        return f"the comparison's thresholds were calibrated with the model {d['model_sha256'][:12]}, not this one"
    if d["sequential_sha256"] != sequential_sha256():
        return "the comparison's thresholds were calibrated with other sequential-test thresholds"
    return None


def rate_note(thresholds: Thresholds, sample_rate: float) -> str | None:
    """A note when the log's rate [Hz] is not the one the thresholds were calibrated at:
    the statistics are judged after a 0.5 Hz low-pass, so they carry over, but their
    false-alarm rate at this rate was not measured."""
    calibrated = float(thresholds.doc["design"]["sample_rate_hz"])
    if abs(sample_rate - calibrated) <= 0.02 * calibrated:
        return None
    return (f"the thresholds were calibrated at {calibrated:g} Hz and this log is at {sample_rate:g} Hz: "
            "the budget of 0.1 false alarms per hour was not measured at this rate")  # fmt: skip


def corner_input(d: Diagnosis, deflection: np.ndarray | None = None) -> CornerInput:
    """The methods' view of one diagnosed corner; ``deflection`` is the ride height (N,)
    [m] on the diagnosis's time grid, where the corner has one."""
    fio, _, _ = design_for_vehicle(d.vehicle)
    if deflection is not None and len(deflection) != len(d.signals.time_s):
        raise ValueError(f"the ride height has {len(deflection)} samples, the accelerations {len(d.signals.time_s)}")
    return CornerInput(
        vehicle=d.vehicle,
        time_s=d.signals.time_s,
        accel=d.signals.accel,
        sample_rate=d.signals.sample_rate,
        segments=d.signals.segments,
        warmups_s=d.warmups_s,
        fio=fio,
        pipeline=d.feature_pipeline,
        scaled_lowpassed=d.scaled_lowpassed,
        judged=d.judged,
        features=d.features,
        evaluator=d.evaluator,
        deflection=deflection,
        decisions=d.decisions,
        sequential=d.verdict_input.context.residual.sequential_committed
        if d.verdict_input is not None and d.verdict_input.context.residual is not None
        else (),
    )


@dataclass(frozen=True)
class Comparison:
    """Every method on one corner at the budget: flagged intervals per method and sensor
    [s], each method's metrics against the labels (None for an unlabelled log), and the
    thresholds used."""

    intervals: dict[str, dict[str, list[tuple[float, float]]]]
    metrics: dict[str, dict[str, Any]] | None
    thresholds: Thresholds
    notes: list[str] = field(default_factory=list)
    """Why a method was not run on this corner, and a rate the thresholds were not
    calibrated at."""

    def first_detection(self, method: str, sensor: str) -> float | None:
        spans = self.intervals.get(method, {}).get(sensor, [])
        return spans[0][0] if spans else None


def compare(d: Diagnosis, deflection: np.ndarray | None = None, thresholds: Thresholds | None = None) -> Comparison:
    """Run every method on a diagnosed corner at the calibrated thresholds.

    Raises
    ------
    ModelError
        The thresholds are missing, or were calibrated for another observer design.
    """
    th = thresholds or load_thresholds()
    c = corner_input(d, deflection)
    why = check_design(th, c)
    if why:
        raise ModelError(why)
    notes = [note] if (note := rate_note(th, c.sample_rate)) else []
    flagged = compared_intervals(each_statistic(c, th.adaptive, notes), th)
    metrics = None
    if d.truth is not None:
        metrics = {}
        for name, spans in flagged.items():
            m = score(d.features.time_s, spans, d.truth, d.duration_s)
            metrics[name] = {s: m[s] for s in SENSORS if s in spans}
            for s in [s for s in spans if s not in SENSORS and s in d.truth]:
                # A ride height is scored alone: the metrics' first slot, nothing beside it.
                metrics[name][s] = score(d.features.time_s, {"sprung": spans[s]}, {"sprung": d.truth[s]},
                                         d.duration_s)["sprung"]  # fmt: skip
    return Comparison(flagged, metrics, th, notes)
