"""A corner's verdict from a log read in pieces (issue 29): every verdict detector's
intervals, the baselines' and each sensor's three-state verdict, equal to those of
:func:`~suspscan.diagnosis.corner.diagnose`, in memory bounded by the pieces and the
detectors' look-backs, not by the log.

The log is read by :func:`~suspscan.formats.chunks.open_chunks` and conditioned by
:class:`~suspscan.diagnosis.streaming.StreamedConditioning` (a survey read first); each
pass of the latch's loop (:func:`~suspscan.diagnosis.streaming.judge_streamed`) reads it
again. The detectors that read only the signals run in the first pass (the latch does
not change them); the sequential test runs in every pass, on the judged residuals of
that pass, and the last pass's is kept.

Not streamed yet, so not in :class:`StreamedVerdict`: a fault's kind, size and onset,
the methods compared, the reports, the export, the damper-command gain test (a log with
the command is refused), ground-truth metrics, and the whole car.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import SENSORS
from suspscan.diagnosis.baselines import RESIDUAL_THRESHOLD
from suspscan.diagnosis.budget import committed_budget
from suspscan.diagnosis.conditioning import sibling_axes
from suspscan.diagnosis.corner import (
    DEFAULT_RULE,
    MIN_SAMPLE_RATE_HZ,
    axis_selectors,
    bridge_s,
    named_channels,
    read_options,
    residual_thresholds,
    sequential_refused,
)
from suspscan.diagnosis.evaluator import (
    Evaluator,
    IntervalRule,
    intervals_from_indicator,
    intervals_from_runs,
    load_model,
)
from suspscan.diagnosis.sequential import SequentialResult, fault_templates, verdict_calibration
from suspscan.diagnosis.streamed_checks import (
    FlatLineStream,
    HoldStream,
    LimitCheckStream,
    NoiseStream,
    RateOfChangeStream,
    SpikeStream,
)
from suspscan.diagnosis.streamed_sequential import SequentialStream
from suspscan.diagnosis.streaming import (
    FlagRuns,
    JudgeBlock,
    JudgedPiece,
    NotStreamableError,
    ResidualPiece,
    SignalsPiece,
    StreamedConditioning,
    judge_streamed,
)
from suspscan.diagnosis.verdict import (
    VERDICT_DETECTORS,
    Intervals,
    SensorVerdict,
    decided_intervals,
    judge,
    union,
)
from suspscan.errors import SuspscanError
from suspscan.formats import input_format
from suspscan.formats.chunks import LogChunks, open_chunks
from suspscan.formats.ingest import command_channel, read_log, select_channels
from suspscan.model.observer import design_for_vehicle


@dataclass(frozen=True)
class StreamedVerdict:
    """What the streamed diagnosis of a corner gives: the intervals [(start, end)] [s]
    by detector (the verdict detectors, the baselines ``limit_check`` and
    ``residual_threshold``, and ``verdict``, their union) and sensor; each sensor's
    verdict (without a kind, size or onset: not streamed yet); the grid's rate [Hz] and
    duration [s]; the conditioning's warnings; the latch's passes."""

    intervals: dict[str, dict[str, Intervals]]
    verdicts: dict[str, SensorVerdict]
    sample_rate: float
    duration_s: float
    warnings: list[str]
    passes: int


class _Parts:
    """The judged blocks cut into the parts the sequential test runs on
    (``corner.unsaturated_segments``): each segment's runs out of a saturation's reach,
    each with what is left of the segment's warm-up from its start."""

    def __init__(self, sequential: SequentialStream, sample_rate: float) -> None:
        self.sequential, self.rate = sequential, sample_rate
        self.open: tuple[int, tuple[float, float]] | None = None  # the open part's start and warm-ups

    def add(self, blocks: list[JudgeBlock]) -> None:
        for block in blocks:
            j = block.judged
            ok = block.unsaturated
            edges = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
            starts, stops = np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()
            if self.open is not None and (not len(ok) or not ok[0]):
                self.open = None
            for a, b in zip(starts, stops, strict=True):
                if self.open is None or a > 0:
                    offset = (j.start + a - j.segment_start) / self.rate
                    warmups = (max(0.0, j.warmups_s[0] - offset), max(0.0, j.warmups_s[1] - offset))
                    self.open = (j.start + a, warmups)
                start, warmups = self.open
                last = b == len(ok) and j.ends_segment
                self.sequential.add(JudgedPiece(j.start + a, j.time_s[a:b], j.judged[a:b], start, warmups,
                                                last or b < len(ok)))  # fmt: skip
                if last or b < len(ok):
                    self.open = None
            if j.ends_segment:
                self.open = None


@dataclass
class _Watch:
    """What one latch pass feeds its later stages."""

    first: bool
    sequential: SequentialStream | None
    checks: dict[str, object] = field(default_factory=dict)
    runs: dict[str, FlagRuns] = field(default_factory=dict)
    noise: NoiseStream | None = None
    parts: _Parts | None = None
    ended: bool = False

    def signals(self, piece: SignalsPiece | None) -> None:
        self.ended = piece is None
        if not self.first:
            return
        for name, check in self.checks.items():
            blocks = check.add(piece)  # type: ignore[attr-defined]
            if name != "limit_check":
                for b in blocks:
                    self.runs[name].add(b.start, b.flags)
                continue
            for b in blocks:  # (L, 4, 2): range, flat line, rate, beyond (LIMIT_FIELDS)
                self.runs["limit_check"].add(b.start, b.flags[:, :3].any(axis=1))
                self.runs["full_scale"].add(b.start, b.flags[:, 3])
        if self.noise is not None:
            self.noise.add(piece)

    def residuals(self, pieces: list[ResidualPiece]) -> None:
        if not self.first:
            return
        for r in pieces:
            flags = np.abs(r.lowpassed) > RESIDUAL_THRESHOLD  # NaN off the segments: False
            self.runs["residual_threshold"].add(r.start, flags)

    def judged(self, blocks: list[JudgeBlock]) -> None:
        if self.parts is not None:
            self.parts.add(blocks)
            if self.ended:  # the pass's last blocks: the log has ended
                self.parts.sequential.add(None)


def _chunks(path: Path, selectors: list[str], options: dict) -> LogChunks:
    """The chosen channels in pieces, with an Imu's x and y axes where the topic has
    them (``corner.read_with_axes``)."""
    extra = axis_selectors(selectors, options)
    kwargs = {k: v for k, v in options.items() if k in ("time_column", "time_unit", "dbc")}
    if extra:
        try:
            return open_chunks(path, selectors + extra, **kwargs)
        except SuspscanError:
            pass
    return open_chunks(path, selectors, **kwargs)


def diagnose_streamed(
    path: str | Path,
    vehicle: Vehicle,
    evaluator: Evaluator | None = None,
    sprung: str | None = None,
    unsprung: str | None = None,
    time: str = "auto",
    gravity: str = "auto",
    units: tuple[str, str] = ("auto", "auto"),
    rule: IntervalRule = DEFAULT_RULE,
) -> StreamedVerdict:
    """:func:`~suspscan.diagnosis.corner.diagnose`'s verdict of a log read in pieces.

    Raises :class:`SuspscanError` where ``diagnose`` would, and
    :class:`~suspscan.diagnosis.streaming.NotStreamableError` for a log the streamed
    path does not take yet (the message says why)."""
    path = Path(path)
    evaluator = evaluator or load_model()
    options = read_options(path, vehicle, time, None, None)
    if command_channel(vehicle, input_format(path)) is not None:
        raise NotStreamableError(f"{path}: the damper-command gain test is not streamed yet")
    named = named_channels(path, vehicle, sprung, unsprung)
    if named is None:
        named, _ = select_channels(read_log(path, **options), vehicle, sprung, unsprung)
    s, u = named["sprung"], named["unsprung"]
    chunks = _chunks(path, [s, u], options)
    axes = {}
    for sensor, sel in named.items():
        xy = sibling_axes(chunks.channels[sel])
        if xy and all(a in chunks.channels for a in xy):
            axes[sensor] = (xy[0], xy[1])
    ranges = (vehicle.sprung_range, vehicle.unsprung_range)
    stream = StreamedConditioning(
        chunks, s, u, chunks.first_ns, "auto" if time not in ("auto", "header", "log") else time, units,
        (vehicle.sprung_gravity, vehicle.unsprung_gravity) if gravity == "auto" else gravity, ranges, axes,
        bridge_s(vehicle),
    )  # fmt: skip
    fio, _, _ = design_for_vehicle(vehicle)
    dc = np.diag(fio.sensor_bias_dc_gain())
    pipeline = evaluator.pipeline.for_design((dc[0], dc[1]), fio.eigenvalues)
    refused = sequential_refused(fio, evaluator)
    thresholds = residual_thresholds(refused is None)
    undecided = None
    if stream.sample_rate < MIN_SAMPLE_RATE_HZ:
        undecided = (
            f"the sample rate of {stream.sample_rate:g} Hz is below the {MIN_SAMPLE_RATE_HZ:g} Hz at which "
            "the FIO + SVM was validated; log at 100 Hz or more"
        )
    templates = fault_templates(fio, pipeline, stream.sample_rate) if undecided is None and refused is None else None
    watches: list[_Watch] = []

    def watch(number: int) -> _Watch:
        if watches:  # a later pass: the last one's sequential test is not the verdict's
            watches[-1].sequential = watches[-1].parts = None
        sequential = None
        if templates is not None:  # the alarms only: the verdict reads no statistic
            sequential = SequentialStream(templates, (verdict_calibration(),), stream.sample_rate, series=False)
        w = _Watch(number == 0, sequential)
        if sequential is not None:
            w.parts = _Parts(sequential, stream.sample_rate)
        if w.first:
            fs, quanta = stream.sample_rate, stream.quanta
            w.checks = {
                "limit_check": LimitCheckStream(fs, quanta, ranges),
                "flat_line": FlatLineStream(fs, quanta),
                "rate_of_change": RateOfChangeStream(fs, quanta),
                "spikes": SpikeStream(fs, quanta),
                "dropout": HoldStream(fs, quanta),
            }
            w.noise = NoiseStream(fs, quanta, vehicle.natural_frequencies_hz()[1])
            names = (*w.checks, "full_scale", "residual_threshold")
            w.runs = {name: FlagRuns(stream.start_s, stream.sample_rate) for name in names}
        watches.append(w)
        return w

    judged = judge_streamed(stream, fio, pipeline, evaluator, rule, thresholds.svm, thresholds.level, watch)
    first, last = watches[0], watches[-1]
    intervals = _intervals(first, last, judged, stream, vehicle, rule, undecided)
    decided = {s: [] if undecided else decided_intervals(judged.features, k) for k, s in enumerate(SENSORS)}
    duration = float((stream.start_s + np.arange(stream.n - 1, stream.n) / stream.sample_rate)[0]) if stream.n else 0.0
    verdicts = judge({n: i for n, i in intervals.items() if n in VERDICT_DETECTORS}, decided, duration, undecided)
    detectors = [n for n in VERDICT_DETECTORS if n in intervals]
    intervals["verdict"] = {s: union([intervals[n][s] for n in detectors]) for s in SENSORS}
    header = stream.header()
    return StreamedVerdict(intervals, verdicts, stream.sample_rate, duration, list(header.warnings), len(watches))


def _intervals(
    first: _Watch,
    last: _Watch,
    judged: object,
    stream: StreamedConditioning,
    vehicle: Vehicle,
    rule: IntervalRule,
    undecided: str | None,
) -> dict[str, dict[str, Intervals]]:
    """Every detector's and baseline's intervals, as ``corner._verdict`` and
    ``corner._baselines`` find them."""
    out: dict[str, dict[str, Intervals]] = {}

    def of_runs(name: str, runs: FlagRuns, k: int) -> Intervals:
        r = replace(rule, recurring=True) if name == "limit_check" else VERDICT_DETECTORS[name].rule_for(rule)
        return intervals_from_runs(runs.times(k), r)

    for name in ("flat_line", "rate_of_change", "spikes", "dropout", "full_scale"):
        out[name] = {s: of_runs(name, first.runs[name], k) for k, s in enumerate(SENSORS)}
    out["limit_check"] = {s: of_runs("limit_check", first.runs["limit_check"], k) for k, s in enumerate(SENSORS)}
    assert first.noise is not None
    reading = first.noise.reading(
        (vehicle.sprung_noise_limit, vehicle.unsprung_noise_limit), False, committed_budget().noise_scales()
    )
    out["noise"] = {
        s: intervals_from_indicator(reading.estimate.time_s, reading.estimate.density[:, k] > reading.limit(k), rule)
        for k, s in enumerate(SENSORS)
    }
    features, indicators = judged.features, judged.indicators  # type: ignore[attr-defined]
    if undecided is not None:
        indicators = np.zeros_like(indicators)
    out["svm"] = {s: intervals_from_indicator(features.time_s, indicators[:, k], rule) for k, s in enumerate(SENSORS)}
    level_runs = [[] for _ in SENSORS] if undecided else judged.level_runs  # type: ignore[attr-defined]
    out["level"] = {s: intervals_from_runs(level_runs[k], rule) for k, s in enumerate(SENSORS)}
    out["sequential"] = {s: [] for s in SENSORS}
    if last.sequential is not None:
        results: list[SequentialResult] = last.sequential.results()[0]
        out["sequential"] = {s: _alarm_intervals(results[k], stream, rule) for k, s in enumerate(SENSORS)}
    out["residual_threshold"] = {
        s: intervals_from_runs(first.runs["residual_threshold"].times(k), rule) for k, s in enumerate(SENSORS)
    }
    return out


def _alarm_intervals(result: SequentialResult, stream: StreamedConditioning, rule: IntervalRule) -> Intervals:
    """``verdict._sequential_flags``' intervals: the grid samples from each alarm to the
    end of its change, merged where alarms overlap."""
    runs: list[tuple[float, float]] = []
    for a in sorted(result.alarms, key=lambda a: a.alarm_s):
        if runs and a.alarm_s <= runs[-1][1] + 1.5 / stream.sample_rate:
            runs[-1] = (runs[-1][0], max(runs[-1][1], a.end_s))
        else:
            runs.append((a.alarm_s, a.end_s))
    return intervals_from_runs(runs, rule)
