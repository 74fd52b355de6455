"""One corner's diagnosis: log -> ingest -> conditioning -> FIO residuals -> features ->
SVM, integrity checks and baselines -> :class:`~suspscan.diagnosis.types.Diagnosis`."""

from __future__ import annotations

import time as time_module
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import DEFLECTION, SENSORS, Recording
from suspscan.diagnosis.baselines import LimitCheck, residual_threshold
from suspscan.diagnosis.budget import RERUN, committed_budget, design_problem
from suspscan.diagnosis.conditioning import (
    Signals,
    condition,
    imu_axes,
    message_times,
    saturated,
    sibling_axes,
    signal_axes,
)
from suspscan.diagnosis.damper_gain import DamperInput, command_on_grid
from suspscan.diagnosis.detectors import LEVEL_LIMIT, level_flags
from suspscan.diagnosis.evaluator import (
    Evaluator,
    IntervalRule,
    design_warnings,
    intervals_from_indicator,
    load_model,
    segment_cuts,
)
from suspscan.diagnosis.features import LATCH_PASSES, FeaturePipeline, WindowFeatures, recently
from suspscan.diagnosis.metrics import score
from suspscan.diagnosis.sequential import fault_templates, load_calibration, sequential_tests, verdict_calibration
from suspscan.diagnosis.types import Diagnosis
from suspscan.diagnosis.verdict import (
    SENSOR_NAMES,
    VERDICT_DETECTORS,
    Intervals,
    ResidualContext,
    SensorVerdict,
    VerdictInput,
    damper_gain_note,
    decided_intervals,
    fault_kind,
    judge,
    onset,
    prepare_verdict,
    union,
    verdict_context,
    verdict_intervals,
)
from suspscan.errors import SuspscanError
from suspscan.formats import format_of, input_format, labels_path, read_labels
from suspscan.formats.canframes import dbc_signals, load_dbcs
from suspscan.formats.ingest import (
    acceleration_problem,
    command_channel,
    default_channels,
    read_log,
    select_channels,
    vehicle_dbc,
)
from suspscan.formats.ros import LABEL_TOPIC
from suspscan.model.observer import FaultIsolationObserver, design_for_vehicle, residuals, start_from_data
from suspscan.selectors import resolve

DETECTORS = ("verdict", "svm", "limit_check", "residual_threshold")
"""The detectors ``evaluate`` scores: the headline verdict, the FIO + SVM, and the two
baselines."""
DEFAULT_RULE = IntervalRule()
BRIDGE_WHEEL_HOP_SHARE = 0.25
"""Gaps up to this share of the wheel-hop period (22 ms on Table I) are bridged and the
observer carries on; a straight line across a longer one misses the wheel's motion, and
the residuals' transient then reads as a fault (bridging 0.1-0.3 s gaps raised false
alarms in 10 of 18 ISO C-E runs), so longer gaps restart the observer. [-]"""


def bridge_s(vehicle: Vehicle) -> float:
    """The longest gap bridged without restarting the observer on ``vehicle``
    (:data:`BRIDGE_WHEEL_HOP_SHARE` of its wheel-hop period). [s]"""
    return BRIDGE_WHEEL_HOP_SHARE / vehicle.natural_frequencies_hz()[1]


MIN_SAMPLE_RATE_HZ = 100.0
"""Lowest sample rate at which the FIO + SVM was trained and validated. [Hz]

Why not lower: the residuals carry the road through the suspension's band, up to the
wheel hop (11.4 Hz on Table I) and the index band's 20 Hz edge (14)-(15); at 100 Hz the
Nyquist frequency is 2.5 times that edge, so that the logger's anti-alias filter and the
observer's sample-and-hold leave the band intact. Below it the residual's healthy level
is unknown to the SVM, so its verdict would be a guess."""


def read_truth(
    path: Path,
    rec: Recording,
    time_column: str | None = None,
    time_unit: str | None = None,
    chosen: dict[str, str] | None = None,
) -> dict[str, list[tuple[float, float | None]]] | None:
    """Labelled fault intervals: the ``.labels.json`` sidecar, else the label topic or
    columns in the log; None for an unlabelled log. ``chosen``: the selectors of the
    corner's sensors, which name its part of a four-corner sidecar (without them, the
    corner whose channels ``rec`` holds)."""
    doc = read_labels(path)
    if doc is not None:
        # Sidecar times count from its start_ns; shift them onto this log's zero. A log
        # whose times count from its first sample (CSV, ASC) already shares that zero.
        fmt = format_of(rec)
        shift = 0.0 if fmt.times_from_start else (int(doc.get("start_ns", rec.first_ns)) - rec.first_ns) / 1e9
        intervals = doc.get("intervals")
        if not isinstance(intervals, dict):
            raise SuspscanError(
                f"{labels_path(path)}: no 'intervals' in the labels sidecar; give each sensor's labelled faults as "
                '"intervals": {"sprung": [[START_S, END_S or null], ...], "unsprung": [...]}, or remove the file'
            )
        # A four-corner log: the labels of the corner whose two channels were read.
        for corner in doc.get("corners", {}).values():
            # The recording of a whole car holds every corner's channels: the corner's
            # own selectors say which part is its.
            mine = set(chosen.values()) if chosen else set(rec.channels)
            if set(corner["channels"].values()) <= mine:
                intervals = corner["intervals"]
        # A ride height's labels come along where the sidecar has them.
        sensors = [*SENSORS, DEFLECTION] if DEFLECTION in intervals else list(SENSORS)
        return {s: [(a + shift, None if b is None else b + shift) for a, b in intervals.get(s, [])] for s in sensors}
    names = {t.name for t in rec.topics}
    label_columns = format_of(rec).label_columns
    if label_columns and set(label_columns) <= names:
        selectors = list(label_columns)
    elif LABEL_TOPIC in names:
        selectors = [f"{LABEL_TOPIC}.data[0]", f"{LABEL_TOPIC}.data[1]"]
    else:
        return None
    labels = read_log(path, selectors, time_column=time_column, time_unit=time_unit)
    out = {}
    for sensor, sel in zip(SENSORS, selectors, strict=True):
        ch = labels.channels[sel]
        t = (ch.log_ns - rec.first_ns) / 1e9
        order = np.argsort(t, kind="stable")
        t, v = t[order], ch.values[order] > 0.5
        spans: list[tuple[float, float | None]] = []
        edges = np.diff(np.concatenate([[0], v.astype(np.int8), [0]]))
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
            spans.append((float(t[a]), float(t[b]) if b < len(t) else None))
        out[sensor] = spans
    return out


def named_channels(path: Path, vehicle: Vehicle, sprung: str | None, unsprung: str | None) -> dict[str, str] | None:
    """The two selectors from the flags, else from the vehicle config; None when a
    sensor has neither."""
    defaults = default_channels(vehicle, input_format(path))
    s, u = sprung or defaults["sprung"], unsprung or defaults["unsprung"]
    return {"sprung": s, "unsprung": u} if s and u and s != u else None


class _Stopwatch:
    """Lap times into a dict, or nothing when there is none."""

    def __init__(self, laps: dict[str, float] | None) -> None:
        self.laps = laps
        self.t = time_module.perf_counter()

    def lap(self, name: str) -> None:
        now = time_module.perf_counter()
        if self.laps is not None:
            self.laps[name] = now - self.t
        self.t = now


def diagnose(
    path: str | Path,
    vehicle: Vehicle,
    evaluator: Evaluator | None = None,
    sprung: str | None = None,
    unsprung: str | None = None,
    time: str = "auto",
    gravity: str = "auto",
    units: tuple[str, str] = ("auto", "auto"),
    rule: IntervalRule = DEFAULT_RULE,
    progress: Callable[[float], None] | None = None,
    timings: dict[str, float] | None = None,
    time_unit: str | None = None,
    force_channel: bool = False,
    dbc: list[Path] | None = None,
    recording: Recording | None = None,
) -> Diagnosis:
    """Read a log, condition it, run the FIO and the frozen SVM and both baselines.

    ``recording`` is the log already read with the channels this vehicle names (a
    whole car's channels in one pass); it is used instead of reading when it holds them.

    ``time`` is auto, header, log or the name of a CSV time column, whose unit
    ``time_unit`` (s, ms, us, ns) is otherwise detected. ``timings``, when given,
    receives the wall time of each stage (ingest, residuals, evaluator, baselines) [s].
    A channel whose name or type says it is not an acceleration is refused unless
    ``force_channel``. Raises :class:`SuspscanError` when the log cannot be read, has
    no usable accelerometer channels, or the observer cannot be designed for ``vehicle``.
    """
    clock = _Stopwatch(timings)
    path = Path(path)
    evaluator = evaluator or load_model()
    time_column = time if time not in ("auto", "header", "log") else None
    options = read_options(path, vehicle, time, time_unit, dbc)
    rec, chosen, notes = _read(path, vehicle, sprung, unsprung, progress, options, recording)
    checks_warnings = channel_checks(path, rec, chosen, force_channel)
    signals = _condition(rec, chosen, vehicle, "auto" if time_column else time, gravity, units)
    truth = read_truth(path, rec, time_column, time_unit, chosen)
    damper, damper_notes = _damper_command(path, rec, signals, vehicle, options)
    # The two chosen channels are what the diagnosis keeps of the log: an Imu's other
    # axes served the mount tilt, and an hour of them at 1 kHz holds 115 MB.
    rec = replace(rec, channels={sel: rec.channels[sel] for sel in dict.fromkeys(chosen.values())})
    clock.lap("ingest")
    res = _residuals(signals, vehicle, evaluator)
    clock.lap("residuals")
    refused = sequential_refused(res.fio, evaluator)
    judged = _judge(evaluator, res, signals, rule, residual_thresholds(refused is None))
    clock.lap("evaluator")
    verdict_input, intervals, verdicts = _verdict(signals, vehicle, refused is None, res, judged, rule, damper)
    checks = verdict_input.context.limit_checks
    intervals |= _baselines(signals, checks, res.lowpassed, rule)
    clock.lap("baselines")
    model_warnings = design_warnings(evaluator, vehicle)
    if refused:
        model_warnings.append(f"the sequential test did not run: {refused}")
    head = list(rec.warnings) + notes + checks_warnings + list(signals.warnings) + damper_notes
    warnings = head + _verdict_warnings(verdict_input, verdicts) + model_warnings
    duration = float(signals.time_s[-1]) if len(signals.time_s) else 0.0
    metrics = None
    if truth is not None:
        metrics = {det: score(judged.features.time_s, intervals[det], truth, duration) for det in DETECTORS}
    return Diagnosis(
        log=rec,
        signals=signals,
        vehicle=vehicle,
        evaluator=evaluator,
        feature_pipeline=res.feature_pipeline,
        residuals=res.residuals,
        scaled_lowpassed=res.lowpassed,
        judged=judged.judged,
        features=judged.features,
        indicators=judged.indicators,
        decisions=judged.decisions,
        intervals=intervals,
        limit_checks=checks,
        truth=truth,
        verdicts=verdicts,
        warmups_s=res.warmups,
        metrics=metrics,
        warnings=warnings,
        model_warnings=model_warnings,
        verdict_input=verdict_input,
    )


def _read(
    path: Path,
    vehicle: Vehicle,
    sprung: str | None,
    unsprung: str | None,
    progress: Callable[[float], None] | None,
    options: dict[str, Any],
    recording: Recording | None,
) -> tuple[Recording, dict[str, str], list[str]]:
    """The read stage: the recording with the two chosen channels, the chosen selectors
    and the notes of choosing them. ``recording`` is used when it holds the named ones."""
    rec, chosen, notes = None, {}, []
    named = named_channels(path, vehicle, sprung, unsprung)
    named_error = None
    if named is not None and recording is not None and set(named.values()) <= set(recording.channels):
        return recording, named, notes
    if named is not None:
        # One pass when the channels are named (flags or config); the listing pass below
        # (detection, did-you-mean) runs only when they are not in the log.
        try:
            rec = read_with_axes(path, [named["sprung"], named["unsprung"]], progress, options)
            chosen = named
        except SuspscanError as err:
            named_error = err
    if rec is None:
        listing = read_log(path, **options)
        try:
            chosen, notes = select_channels(listing, vehicle, sprung, unsprung)
        except SuspscanError:
            # In a CAN log the named signals' own error (no such frames, a DBC that does
            # not match) says more than a search of the listing by name.
            if named_error is not None and input_format(path).signals:
                raise named_error from None
            raise
        rec = read_with_axes(path, [chosen["sprung"], chosen["unsprung"]], progress, options)
    return rec, chosen, notes


def _condition(
    rec: Recording, chosen: dict[str, str], vehicle: Vehicle, time: str, gravity: str, units: tuple[str, str]
) -> Signals:
    """The condition stage: the two chosen channels on one grid, an Imu's vertical read
    along gravity where its x and y axes were read too."""
    axes = {}
    for sensor, sel in chosen.items():
        xy = sibling_axes(rec.channels[sel])
        if xy and all(a in rec.channels for a in xy):
            axes[sensor] = (rec.channels[xy[0]], rec.channels[xy[1]])
    try:
        return condition(
            rec.channels[chosen["sprung"]],
            rec.channels[chosen["unsprung"]],
            rec.first_ns,
            time=time,
            units=units,
            # --gravity auto defers to the config's reading of each channel.
            gravity=(vehicle.sprung_gravity, vehicle.unsprung_gravity) if gravity == "auto" else gravity,
            ranges=(vehicle.sprung_range, vehicle.unsprung_range),
            axes=axes,
            bridge_s=bridge_s(vehicle),
        )
    except SuspscanError as err:
        # condition() knows the channel, not the file; the one error line names the file.
        raise type(err)(f"{rec.path}: {err}") from None


@dataclass(frozen=True)
class _Residuals:
    """The residual stage's output: the observer, the feature pipeline on its design,
    the raw and the scaled low-passed residuals [m/s^2] and each segment's warm-ups [s]."""

    fio: FaultIsolationObserver
    feature_pipeline: FeaturePipeline
    residuals: np.ndarray
    lowpassed: np.ndarray
    warmups: list[tuple[float, float]]


def _residuals(signals: Signals, vehicle: Vehicle, evaluator: Evaluator) -> _Residuals:
    """The residual stage: the FIO of this vehicle run over each segment."""
    fio, _, _ = design_for_vehicle(vehicle)
    # The features read in m/s^2 of sensor bias on this vehicle's own design.
    dc = np.diag(fio.sensor_bias_dc_gain())
    feature_pipeline = evaluator.pipeline.for_design((dc[0], dc[1]), fio.eigenvalues)
    r = np.full(signals.accel.shape, np.nan)
    low = np.full(signals.accel.shape, np.nan)
    warmups = []
    for start, stop in signals.segments:
        # Each segment starts the observer from its own data (a fitted initial state);
        # it is decided from when that fit settles, else after the design's warm-up.
        y = signals.accel[start:stop]
        x0, settled = start_from_data(fio, y, signals.sample_rate, max(feature_pipeline.warmup_s))
        warmups.append(feature_pipeline.warmup_s if settled is None else (settled, settled))
        r[start:stop] = residuals(fio, y, signals.sample_rate, x0)
        low[start:stop] = feature_pipeline.lowpassed(feature_pipeline.scaled(r[start:stop]), signals.sample_rate)
    return _Residuals(fio, feature_pipeline, r, low, warmups)


@dataclass(frozen=True)
class _Judged:
    """The judge stage's output: window features, SVM indicators, the judged residuals
    [m/s^2], the level test's flags, why the FIO + SVM did not decide (None if it did),
    and the SVM's decision values on the windows (for the comparison's FIO + SVM)."""

    features: WindowFeatures
    indicators: np.ndarray
    judged: np.ndarray
    levels: np.ndarray
    undecided: str | None
    decisions: np.ndarray


@dataclass(frozen=True)
class ResidualThresholds:
    """The verdict's thresholds on the residuals: the SVM's on its decision value (r1,
    r2) [-] and the level test's limits (body, wheel) [m/s^2]."""

    svm: tuple[float, float] = (0.0, 0.0)
    level: tuple[float, float] = (LEVEL_LIMIT, LEVEL_LIMIT)


def residual_thresholds(budget_holds: bool) -> ResidualThresholds:
    """The false-alarm budget's calibrated thresholds where it holds for this design
    (they are on its residuals, like the sequential test's), else the frozen model's 0
    and the fixed ``LEVEL_LIMIT``."""
    budget, fixed = committed_budget(), ResidualThresholds()
    if not budget_holds:
        return fixed
    return ResidualThresholds(budget.svm_thresholds() or fixed.svm, budget.level_limits() or fixed.level)


def _judge(
    evaluator: Evaluator, res: _Residuals, signals: Signals, rule: IntervalRule, thresholds: ResidualThresholds
) -> _Judged:
    """The judge stage: the SVM and the level test, at ``thresholds``, on the residuals;
    neither decides below the sample rate the FIO + SVM was validated at."""
    features, decisions, indicators, judged, levels = _judge_residuals(
        evaluator, res.feature_pipeline, res.residuals, signals, res.warmups, rule, res.lowpassed, thresholds
    )
    undecided = None
    if signals.sample_rate < MIN_SAMPLE_RATE_HZ:
        undecided = (
            f"the sample rate of {signals.sample_rate:g} Hz is below the {MIN_SAMPLE_RATE_HZ:g} Hz at which "
            "the FIO + SVM was validated; log at 100 Hz or more"
        )
        indicators, levels = np.zeros_like(indicators), np.zeros_like(levels)
    return _Judged(features, indicators, judged, levels, undecided, decisions)


def damper_signals(path: str | Path, vehicle: Vehicle) -> tuple[Signals, DamperInput | None, list[str]]:
    """A log read and conditioned as :func:`diagnose` reads it, with its damper command
    on the grid where the config names the channel and the log has it, and the warnings
    about the command: what the gain test of :mod:`suspscan.diagnosis.damper_gain` looks
    at, without the rest of the diagnosis (its calibration runs on this)."""
    path = Path(path)
    options = read_options(path, vehicle)
    rec, chosen, _ = _read(path, vehicle, None, None, None, options, None)
    signals = _condition(rec, chosen, vehicle, "auto", "auto", ("auto", "auto"))
    damper, notes = _damper_command(path, rec, signals, vehicle, options)
    return signals, damper, notes


def _damper_command(
    path: Path, rec: Recording, signals: Signals, vehicle: Vehicle, options: dict[str, Any]
) -> tuple[DamperInput | None, list[str]]:
    """The damper command on the signals' grid where the config names its channel and
    the log has it (:func:`~suspscan.diagnosis.damper_gain.command_on_grid`), and a
    warning where the config names one that the log lacks. None without: the diagnosis
    is then the one of a log without the channel."""
    fmt = input_format(path)
    selector = command_channel(vehicle, fmt)
    if selector is None:
        named = vehicle.channels.damper_command or vehicle.channels.damper_command_column
        return None, [f"the config names a damper command channel, which suspscan does not read from {fmt.name} "
                      "logs: no damper-command gain test"] if named else []  # fmt: skip
    try:
        found = read_log(path, [selector], **{k: v for k, v in options.items() if k != "dbc"})
    except SuspscanError:
        return None, [
            f"the config names the damper command channel {selector!r}, which the log does not hold: "
            "no damper-command gain test"
        ]
    ch = found.channels[selector]
    # A command is a plain number: its log times, on the grid's zero (the log's first message).
    t = message_times(ch, "log", rec.first_ns)
    if "header" in signals.time_source:
        # The accelerations are on their sensors' own stamps, the command on the logger's
        # receive clock: move it by the accelerometers' median receive latency, the best
        # estimate of its own (a command 20 ms late reads as a ratio of about 0.8).
        t = t + _header_offset_s(rec)
    control = command_on_grid(signals, t, np.asarray(ch.values, dtype=float), vehicle)
    if not np.isfinite(control).any():
        return None, [f"damper command {selector!r}: no command within the accelerations' time: no gain test"]
    return DamperInput(vehicle, control, selector), []


def _header_offset_s(rec: Recording) -> float:
    """The median of (header stamp - log time) over the log's channels that have header
    stamps on the log's clock (within 60 s of it, as conditioning takes them), 0 when
    none has. [s]"""
    offsets = [
        float(np.median(ch.header_ns - ch.log_ns)) / 1e9
        for ch in rec.channels.values()
        if ch.header_ns is not None and np.count_nonzero(ch.header_ns) >= len(ch.header_ns) // 2 > 0
    ]
    near = [x for x in offsets if abs(x) <= 60]
    return float(np.median(near)) if near else 0.0


def _verdict(
    signals: Signals,
    vehicle: Vehicle,
    sequential_holds: bool,
    res: _Residuals,
    j: _Judged,
    rule: IntervalRule,
    damper: DamperInput | None = None,
) -> tuple[VerdictInput, dict[str, dict[str, Intervals]], dict[str, SensorVerdict]]:
    """The verdict stage: every verdict detector on the common inputs (the sequential
    test where the budget ``sequential_holds`` for this design, the damper-command gain
    test where the log carries the command), each sensor's three-state verdict, and a
    fault's kind, size and onset."""
    fp = res.feature_pipeline
    sequential: tuple = ()
    committed: tuple = ()
    if j.undecided is None and sequential_holds:
        templates = fault_templates(res.fio, fp, signals.sample_rate)
        segments, warmups = unsaturated_segments(signals, res.warmups, fp.settle_s)
        # On the log's own segments (nothing saturated), the methods compared run the same
        # test under the committed thresholds: run here, its window sums are the verdict's.
        own = segments == list(signals.segments) and warmups == list(res.warmups)
        cals = (verdict_calibration(), load_calibration()) if own else (verdict_calibration(),)
        runs = sequential_tests(j.judged, signals.time_s, segments, warmups, templates, cals, signals.sample_rate)
        sequential = tuple(runs[0])
        committed = tuple(runs[1]) if own else ()
    residual = ResidualContext(
        window_time_s=j.features.time_s,
        indicators=j.indicators,
        levels=j.levels,
        judged=j.judged,
        lowpassed=res.lowpassed,
        settle_s=fp.warmup_s,
        step_response=step_response(res.fio, fp, signals.sample_rate),
        judged_lowpass_hz=fp.lowpass_hz,
        sequential=sequential,
        sequential_committed=committed,
    )
    context = verdict_context(
        signals,
        (vehicle.sprung_range, vehicle.unsprung_range),
        (vehicle.sprung_noise_limit, vehicle.unsprung_noise_limit),
        vehicle.natural_frequencies_hz()[1],
        rule,
        residual,
        damper=damper,
    )
    verdict_input = prepare_verdict(context)
    intervals = verdict_intervals(verdict_input)
    decided = {s: [] if j.undecided else decided_intervals(j.features, k) for k, s in enumerate(SENSORS)}
    duration = float(signals.time_s[-1]) if len(signals.time_s) else 0.0
    verdicts = described(verdict_input, intervals, judge(intervals, decided, duration, j.undecided))
    intervals["verdict"] = {s: union([intervals[name][s] for name in verdict_input.prepared]) for s in SENSORS}
    return verdict_input, intervals, verdicts


def described(
    v: VerdictInput, intervals: dict[str, dict[str, Intervals]], verdicts: dict[str, SensorVerdict]
) -> dict[str, SensorVerdict]:
    """The verdicts with each fault's kind, size, onset and note, from the verdict
    detectors' ``intervals`` and what they looked at, ``v`` (the streamed analysis
    gives a window of the log around each fault: the rules read no more,
    :data:`~suspscan.diagnosis.verdict.KIND_SPAN_S`)."""
    out = dict(verdicts)
    for sensor, verdict in verdicts.items():
        if verdict.status == "fault":
            kind, size, unit = fault_kind(v, intervals, sensor)
            start, spread = onset(v, intervals, sensor, kind)
            # A gain the damper-command test puts on the pair says so, with both readings.
            note = damper_gain_note(v, intervals) if kind == "gain" else None
            out[sensor] = replace(
                verdict, kind=kind, size=size, size_unit=unit, onset_s=start, onset_uncertainty_s=spread, note=note
            )
    return out


def unsaturated_segments(
    signals: Signals, warmups: list[tuple[float, float]], settle_s: float
) -> tuple[list[tuple[int, int]], list[tuple[float, float]]]:
    """The segments cut where the signals saturate, and the settling time ``settle_s``
    [s] after it (the residuals use both channels and are not judged there, as in the
    SVM's windows), each part with what is left of its segment's warm-up from the part's
    start [s]. Each part is a new baseline for the sequential test."""
    clipped, n = saturated(signals), int(round(settle_s * signals.sample_rate))
    segments, out = [], []
    for (start, stop), warmup in zip(signals.segments, warmups, strict=True):
        near = recently(clipped[start:stop], n)  # within the segment: a gap ends a saturation's reach
        edges = np.diff(np.concatenate([[1], near.astype(np.int8), [1]]))
        for a, b in zip(np.flatnonzero(edges == -1), np.flatnonzero(edges == 1), strict=True):
            segments.append((start + int(a), start + int(b)))
            out.append((max(0.0, warmup[0] - a / signals.sample_rate), max(0.0, warmup[1] - a / signals.sample_rate)))
    return segments, out


def sequential_refused(fio: FaultIsolationObserver, evaluator: Evaluator) -> str | None:
    """Why the false-alarm budget's sequential thresholds do not hold for this design and
    model (:func:`~suspscan.diagnosis.budget.design_problem`), with the fix; None when they do."""
    problem = design_problem(committed_budget(), fio.eigenvalues, fio.post_gain, evaluator.sha256)
    if problem is None:
        return None
    return (f"{problem}; the other detectors still judge the log, the SVM at its decision 0 and the level test at "
            f"its fixed {LEVEL_LIMIT:g} m/s^2 ({RERUN} for this design)")  # fmt: skip


def _baselines(
    signals: Signals, checks: tuple[LimitCheck, LimitCheck], lowpassed: np.ndarray, rule: IntervalRule
) -> dict[str, dict[str, Intervals]]:
    """The baselines' intervals: limit checking as one combined check, and the fixed
    residual threshold on the scaled low-passed residuals."""
    threshold = residual_threshold(lowpassed)
    limits = [checks[k].any for k in range(2)]
    # The gaps' cuts once, where anything is flagged at all.
    flagged = any(f.any() for f in limits) or threshold.any()
    cuts = segment_cuts(signals.time_s) if flagged and len(signals.time_s) else None
    return {
        "limit_check": {
            s: intervals_from_indicator(signals.time_s, limits[k], replace(rule, recurring=True), cuts)
            for k, s in enumerate(SENSORS)
        },
        "residual_threshold": {
            s: intervals_from_indicator(signals.time_s, threshold[:, k], rule, cuts) for k, s in enumerate(SENSORS)
        },
    }


def _verdict_warnings(v: VerdictInput, verdicts: dict[str, SensorVerdict]) -> list[str]:
    """The warnings stage: each verdict detector's notes (a test that did not run), and
    why a sensor is undecided."""
    warnings = []
    for name, stat in v.prepared.items():
        notes = VERDICT_DETECTORS[name].notes
        warnings += notes(stat, v.context) if notes else []
    for sensor, verdict in verdicts.items():
        if verdict.status == "undecided":
            warnings.append(f"{SENSOR_NAMES[sensor]} undecided: {verdict.undecided_reason}")
    return warnings


def step_response(fio: FaultIsolationObserver, feature_pipeline: FeaturePipeline, sample_rate: float) -> np.ndarray:
    """Column k: the scaled low-passed residual k after a unit bias on sensor k at t = 0,
    over the longer design warm-up, from rest (the template of :func:`verdict.onset`)."""
    n = int(round(max(feature_pipeline.warmup_s) * sample_rate)) + 1
    out = np.empty((n, 2))
    for k in range(2):
        y = np.zeros((n, 2))
        y[1:, k] = 1.0
        r = residuals(fio, y, sample_rate, "zero")
        out[:, k] = feature_pipeline.lowpassed(feature_pipeline.scaled(r), sample_rate)[:, k]
    return out


def _judge_residuals(
    evaluator: Evaluator,
    feature_pipeline: FeaturePipeline,
    r: np.ndarray,
    signals: Signals,
    warmups: list[tuple[float, float]],
    rule: IntervalRule,
    lowpassed: np.ndarray | None = None,
    thresholds: ResidualThresholds | None = None,
) -> tuple[WindowFeatures, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Window features, the SVM's decisions and indicators, the judged series they come from
    (:meth:`FeaturePipeline.judged`) and the level test's flags on it. A sensor the SVM
    or the level test finds faulty is the other's common-mode reference only with its
    bias taken off, from its first flagged interval on
    (:meth:`FeaturePipeline.common_mode_free`); that can reveal a fault on the other
    sensor, and so on: repeat until the first detections settle."""
    since: tuple[float | None, float | None] = (None, None)
    thresholds = thresholds or ResidualThresholds()
    fs, t, segments = signals.sample_rate, signals.time_s, signals.segments
    # Saturated spans (either sensor feeds both residuals) are not decided on.
    excluded = saturated(signals)
    near_saturation = recently(excluded, int(round(feature_pipeline.settle_s * fs)))[:, None]
    sample_cuts = None  # segment_cuts(t), once something is flagged at the samples
    for _ in range(LATCH_PASSES):
        series = feature_pipeline.judged(r, fs, t, segments, since, lowpassed)
        features = feature_pipeline.windows(series, fs, t, segments, warmups, excluded)
        decisions = evaluator.decisions(features)
        indicators = evaluator.indicators(features, decisions, thresholds.svm)
        levels = level_flags(series, fs, segments, feature_pipeline.eigenvalues, warmups, thresholds.level)
        levels &= ~near_saturation
        if sample_cuts is None and levels.any():
            sample_cuts = segment_cuts(t)
        first = tuple(
            _first_flagged(rule, (features.time_s, indicators[:, k], None), (t, levels[:, k], sample_cuts))
            for k in range(2)
        )
        if first == since:
            break
        since = first
    return features, decisions, indicators, series, levels


def read_options(
    path: Path, vehicle: Vehicle, time: str = "auto", time_unit: str | None = None, dbc: list[Path] | None = None
) -> dict[str, Any]:
    """The options of :func:`~suspscan.formats.ingest.read_log` for a diagnosis: the CSV time
    column and unit, and a CAN log's DBC (``dbc``, else the vehicle's)."""
    time_column = time if time not in ("auto", "header", "log") else None
    options: dict[str, Any] = {"time_column": time_column, "time_unit": time_unit}
    if input_format(path).dbc:
        options["dbc"] = dbc or vehicle_dbc(vehicle)
    return options


def axis_selectors(selectors: list[str], options: dict) -> list[str]:
    """The x and y axes to read beside each selected z axis of an Imu, or of a CAN IMU
    where the DBC (``options["dbc"]``) has them (a signal named for its axis)."""
    extra = [a for sel in selectors for a in imu_axes(sel)]
    if options.get("dbc"):
        known = dbc_signals(load_dbcs(options["dbc"]))
        extra += [a for sel in selectors for a in signal_axes(sel) if a in known]
    return extra


def read_with_axes(
    path: Path, selectors: list[str], progress: Callable[[float], None] | None, options: dict
) -> Recording:
    """The selected channels, with an Imu's x and y axes beside each z axis where the
    topic has them (for its mount tilt, :func:`~suspscan.diagnosis.conditioning.vertical_along_gravity`)."""
    extra = axis_selectors(selectors, options)
    if extra:
        try:
            return read_log(path, selectors + extra, progress=progress, **options)
        except SuspscanError:
            pass  # a type with a z axis alone: read what was asked for
    return read_log(path, selectors, progress=progress, **options)


def _first_flagged(rule: IntervalRule, *flags: tuple[np.ndarray, np.ndarray, np.ndarray | None]) -> float | None:
    """The earliest start of an interval among (times [s], flags, their segment cuts or
    None) series, or None."""
    starts = [spans[0][0] for t, f, cuts in flags if (spans := intervals_from_indicator(t, f, rule, cuts))]
    return min(starts, default=None)


def channel_checks(path: Path, rec: Recording, chosen: dict[str, str], force: bool) -> list[str]:
    """Refuse channels that are not accelerations (unless ``force``); warn when both
    sensors come from one topic."""
    warnings = []
    for sensor in SENSORS:
        ch = rec.channels[chosen[sensor]]
        problem = acceleration_problem(ch.selector, ch.msgtype)
        if problem and not force:
            raise SuspscanError(
                f"{path}: the {sensor} channel {problem}; choose an acceleration with --{sensor}, "
                "or give --force-channel to use it anyway"
            )
        if problem:
            warnings.append(f"the {sensor} channel {problem}; used anyway (--force-channel)")
    if format_of(rec).selector_kind == "topic":
        topics = [resolve(chosen[s], [t.name for t in rec.topics]) for s in SENSORS]
        if topics[0] and topics[1] and topics[0][0] == topics[1][0]:
            warnings.append(
                f"both sensors are read from one topic, {topics[0][0]}: the body and the wheel sensor are separate "
                "devices on two masses, so one of the selectors is probably wrong"
            )
    return warnings
