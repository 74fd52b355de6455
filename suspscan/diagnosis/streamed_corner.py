"""A corner's verdict from a log read in pieces (issue 29): every verdict detector's
intervals, the baselines' and each sensor's verdict with a fault's kind, size and
onset, equal to those of :func:`~suspscan.diagnosis.corner.diagnose`, in memory
bounded by the pieces, the detectors' look-backs and the windows around the faults,
not by the log.

The log is read by :func:`~suspscan.formats.chunks.open_chunks` and conditioned by
:class:`~suspscan.diagnosis.streaming.StreamedConditioning` (a survey read first); each
pass of the latch's loop (:func:`~suspscan.diagnosis.streaming.judge_streamed`) reads it
again. The detectors that read only the signals run in the first pass (the latch does
not change them); the sequential test runs in every pass, on the judged residuals of
that pass, and the last pass's is kept.

Where a sensor is faulty, one more pass (the capture, :func:`~suspscan.diagnosis.streaming.read_pass`
with the latch's converged faulty-from times, so the judged residuals are the last
pass's) keeps the samples the kind, size and onset rules of
:mod:`~suspscan.diagnosis.verdict` read: one window per faulty sensor, around the first
span of the detectors that name its kind (:func:`capture_windows`), at most
:data:`~suspscan.diagnosis.verdict.KIND_SPAN_S` of it and the onset search before (77.6 s
on the built-in designs), whatever the log's length. The rules then run unchanged
(:func:`~suspscan.diagnosis.corner.described`) on a :class:`VerdictInput` of those
windows.

Not streamed yet, so not in :class:`StreamedVerdict`: the methods compared, the
reports, the export, the damper-command gain test (a log with the command is refused),
ground-truth metrics, and the whole car.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import SENSORS, Recording
from suspscan.diagnosis.baselines import RESIDUAL_THRESHOLD
from suspscan.diagnosis.budget import committed_budget
from suspscan.diagnosis.conditioning import Signals, sibling_axes
from suspscan.diagnosis.corner import (
    DEFAULT_RULE,
    DETECTORS,
    MIN_SAMPLE_RATE_HZ,
    axis_selectors,
    bridge_s,
    channel_checks,
    described,
    named_channels,
    read_options,
    read_truth,
    residual_thresholds,
    sequential_refused,
    step_response,
)
from suspscan.diagnosis.detectors import NoiseReading, noise_warnings
from suspscan.diagnosis.evaluator import (
    Evaluator,
    IntervalRule,
    design_warnings,
    intervals_from_indicator,
    intervals_from_runs,
    load_model,
)
from suspscan.diagnosis.features import FeaturePipeline
from suspscan.diagnosis.metrics import score
from suspscan.diagnosis.sequential import SequentialResult, fault_templates, verdict_calibration
from suspscan.diagnosis.series import ReportSeries
from suspscan.diagnosis.streamed_checks import (
    FlatLineStream,
    HoldStream,
    LimitCheckStream,
    NoiseStream,
    RateOfChangeStream,
    SpikeStream,
)
from suspscan.diagnosis.streamed_sequential import SequentialStream
from suspscan.diagnosis.streamed_series import SeriesCapture
from suspscan.diagnosis.streaming import (
    FlagRuns,
    JudgeBlock,
    JudgedPiece,
    JudgedStream,
    NotStreamableError,
    PassObserver,
    ResidualPiece,
    SignalsPiece,
    StreamedConditioning,
    grid_index,
    judge_streamed,
    read_pass,
)
from suspscan.diagnosis.types import Diagnosis
from suspscan.diagnosis.verdict import (
    DRIFT_FIT_S,
    KIND_SPAN_S,
    ONSET_SEARCH_S,
    SENSOR_NAMES,
    VERDICT_DETECTORS,
    Intervals,
    ResidualContext,
    SensorVerdict,
    VerdictContext,
    VerdictInput,
    decided_intervals,
    judge,
    kind_group,
    union,
)
from suspscan.errors import SuspscanError
from suspscan.formats import input_format, mcaplog
from suspscan.formats.chunks import LogChunks, open_chunks
from suspscan.formats.ingest import command_channel, read_log, select_channels
from suspscan.model.observer import FaultIsolationObserver, design_for_vehicle

CAPTURE_PAD_S = 1.0
"""What the capture keeps beyond the samples the kind and onset rules read: the spike
rule's neighbours (a sample either side) and the rounding of times onto the grid. [s]"""


@dataclass(frozen=True)
class StreamedVerdict:
    """What the streamed diagnosis of a corner gives: the intervals [(start, end)] [s]
    by detector (the verdict detectors, the baselines ``limit_check`` and
    ``residual_threshold``, and ``verdict``, their union) and sensor; each sensor's
    verdict, a fault's kind, size and onset included; the grid's rate [Hz] and duration
    [s]; the conditioning's warnings; the latch's passes (the capture pass not counted);
    and where a sensor is faulty, the grid index ranges [start, stop) the capture kept
    and what the kind and onset rules read there (None without a fault)."""

    intervals: dict[str, dict[str, Intervals]]
    verdicts: dict[str, SensorVerdict]
    sample_rate: float
    duration_s: float
    warnings: list[str]
    passes: int
    captured: list[tuple[int, int]] = field(default_factory=list)
    verdict_input: VerdictInput | None = None
    series: ReportSeries | None = None  # what the reports draw, with series=True
    diagnosis: Diagnosis | None = None  # what the reports take, with series=True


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


EXPECTED_READS = 4
"""The reads of a streamed analysis that its progress counts on: the survey, two passes
of the latch's loop and the capture pass (a healthy log takes one latch pass, a log
whose channel needs its quantum read again one more read)."""


class _Progress:
    """A log's pieces with the fraction of the reads done reported as they come:
    :data:`EXPECTED_READS` reads, each by the log time it has reached."""

    def __init__(self, chunks: LogChunks, progress: Callable[[float], None], last_ns: int | None) -> None:
        self.chunks, self.progress, self.last_ns = chunks, progress, last_ns
        self.channels = chunks.channels
        self.reads = 0

    def pieces(self) -> Iterator[dict]:
        done, span = self.reads, max(1, (self.last_ns or 0) - self.chunks.first_ns)
        self.reads += 1
        for piece in self.chunks.pieces():
            reached = max((int(c.log_ns[-1]) for c in piece.values() if len(c.log_ns)), default=self.chunks.first_ns)
            within = min(1.0, max(0.0, (reached - self.chunks.first_ns) / span)) if self.last_ns else 0.0
            self.progress(min(0.99, (done + within) / EXPECTED_READS))
            yield piece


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
    series: bool = False,
    force_channel: bool = False,
    progress: Callable[[float], None] | None = None,
) -> StreamedVerdict:
    """:func:`~suspscan.diagnosis.corner.diagnose`'s verdict of a log read in pieces;
    with ``series``, also the :class:`~suspscan.diagnosis.series.ReportSeries` of its
    reports (one more read of the log where no sensor is faulty) and the
    :class:`~suspscan.diagnosis.types.Diagnosis` the reports take (``diagnosis``: its
    per-sample arrays empty, its ``series`` set). ``force_channel`` as ``diagnose``'s;
    ``progress`` is called with the fraction of the log's reads done.

    Raises :class:`SuspscanError` where ``diagnose`` would, and
    :class:`~suspscan.diagnosis.streaming.NotStreamableError` for a log the streamed
    path does not take yet (the message says why)."""
    path = Path(path)
    evaluator = evaluator or load_model()
    options = read_options(path, vehicle, time, None, None)
    if command_channel(vehicle, input_format(path)) is not None:
        raise NotStreamableError(f"{path}: the damper-command gain test is not streamed yet")
    # The channels as corner._read chooses them: the named ones when the log has them,
    # else those the listing detects (with its notes).
    named, notes, chunks, named_error = named_channels(path, vehicle, sprung, unsprung), [], None, None
    if named is not None:
        try:
            chunks = _chunks(path, [named["sprung"], named["unsprung"]], options)
        except SuspscanError as err:
            named_error = err
    if chunks is None:
        try:
            named, notes = select_channels(read_log(path, **options), vehicle, sprung, unsprung)
        except SuspscanError:
            if named_error is not None and input_format(path).signals:
                raise named_error from None
            raise
        chunks = _chunks(path, [named["sprung"], named["unsprung"]], options)
    s, u = named["sprung"], named["unsprung"]
    meta = Recording(str(path), chunks.format, chunks.topics, {sel: chunks.channels[sel] for sel in (s, u)},
                     chunks.first_ns, chunks.warnings)  # fmt: skip
    checks_warnings = channel_checks(path, meta, named, force_channel)
    axes = {}
    for sensor, sel in named.items():
        xy = sibling_axes(chunks.channels[sel])
        if xy and all(a in chunks.channels for a in xy):
            axes[sensor] = (xy[0], xy[1])
    ranges = (vehicle.sprung_range, vehicle.unsprung_range)
    source: LogChunks | _Progress = chunks
    if progress is not None:
        span = mcaplog.span_s(path) if chunks.streamed else None
        source = _Progress(chunks, progress, None if span is None else chunks.first_ns + int(span * 1e9))
    stream = StreamedConditioning(
        source, s, u, chunks.first_ns, "auto" if time not in ("auto", "header", "log") else time, units,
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
    assert first.noise is not None
    noise = first.noise.reading(
        (vehicle.sprung_noise_limit, vehicle.unsprung_noise_limit), False, committed_budget().noise_scales()
    )
    sequential: tuple[SequentialResult, ...] = ()
    if last.sequential is not None:
        sequential = tuple(last.sequential.results()[0])
    intervals = _intervals(first, noise, sequential, judged, stream, rule, undecided)
    decided = {s: [] if undecided else decided_intervals(judged.features, k) for k, s in enumerate(SENSORS)}
    duration = float((stream.start_s + np.arange(stream.n - 1, stream.n) / stream.sample_rate)[0]) if stream.n else 0.0
    # The detectors diagnose prepares on a corner without the damper command, in its order.
    detectors = [n for n, d in VERDICT_DETECTORS.items() if not d.needs_damper]
    verdict_spans = {n: intervals[n] for n in detectors}
    verdicts = judge(verdict_spans, decided, duration, undecided)
    windows = capture_windows(verdict_spans, verdicts, stream, pipeline.warmup_s)
    intervals["verdict"] = {s: union([intervals[n][s] for n in detectors]) for s in SENSORS}
    v, drawn = None, None
    if windows or series:
        # One more read with the converged latch: the kind rules' windows and what the
        # reports draw, both known only once the intervals are.
        capture = _Capture(windows, stream) if windows else None
        drawn = SeriesCapture(stream, intervals) if series else None
        read_pass(stream, fio, pipeline, judged.since_s, thresholds.level, Watches(capture, drawn))
        if capture is not None:
            v = _window_input(capture, stream, detectors, noise, sequential, judged, fio, pipeline, vehicle, rule,
                              undecided is not None)  # fmt: skip
            verdicts = described(v, verdict_spans, verdicts)
    header = stream.header()
    diagnosis = None
    if drawn is not None:
        meta = replace(meta, warnings=chunks.all_warnings())
        warnings = [*meta.warnings, *notes, *checks_warnings, *header.warnings]
        assert isinstance(first.checks["flat_line"], FlatLineStream)
        warnings += first.checks["flat_line"].notes() + noise_warnings(noise, header.sample_rate,
                                                                      vehicle.natural_frequencies_hz()[1])  # fmt: skip
        warnings += [f"{SENSOR_NAMES[x]} undecided: {v.undecided_reason}" for x, v in verdicts.items()
                     if v.status == "undecided"]  # fmt: skip
        model_warnings = design_warnings(evaluator, vehicle)
        if refused:
            model_warnings.append(f"the sequential test did not run: {refused}")
        truth = read_truth(path, meta, options.get("time_column"), options.get("time_unit"), named)
        metrics = None
        if truth is not None:
            metrics = {det: score(judged.features.time_s, intervals[det], truth, duration) for det in DETECTORS}
        empty = np.empty((0, 2))
        diagnosis = Diagnosis(
            log=meta, signals=header, vehicle=vehicle, evaluator=evaluator, feature_pipeline=pipeline,
            residuals=empty, scaled_lowpassed=empty, judged=empty, features=judged.features,
            indicators=np.zeros_like(judged.indicators) if undecided else judged.indicators,  # corner._judge's
            decisions=judged.decisions, intervals=intervals, limit_checks=(),
            truth=truth, verdicts=verdicts, warmups_s=judged.warmups, metrics=metrics,
            warnings=warnings + model_warnings, model_warnings=model_warnings, series=drawn.result(),
        )  # fmt: skip
    if progress is not None:
        progress(1.0)
    return StreamedVerdict(intervals, verdicts, stream.sample_rate, duration, list(header.warnings), len(watches),
                           windows, v, diagnosis.series if diagnosis else None, diagnosis)  # fmt: skip


class Watches:
    """Several observers of one streamed pass, each shown every block in turn."""

    def __init__(self, *watches: PassObserver | None) -> None:
        self.watches = [w for w in watches if w is not None]

    def signals(self, piece: SignalsPiece | None) -> None:
        for w in self.watches:
            w.signals(piece)

    def residuals(self, pieces: list[ResidualPiece]) -> None:
        for w in self.watches:
            w.residuals(pieces)

    def judged(self, blocks: list[JudgeBlock]) -> None:
        for w in self.watches:
            w.judged(blocks)


def capture_windows(
    intervals: dict[str, dict[str, Intervals]],
    verdicts: dict[str, SensorVerdict],
    stream: StreamedConditioning,
    settle_s: tuple[float, float],
) -> list[tuple[int, int]]:
    """The grid index ranges [start, stop) that the kind, size and onset rules read of
    the faulty sensors, sorted and merged: around the first span of the detectors that
    name each one's kind (:func:`~suspscan.diagnosis.verdict.kind_group`; the change-point
    fit dates a residual kind from the same first detection), from the onset search's
    start (the judged residual's settling time ``settle_s`` [s], ``ONSET_SEARCH_S`` and
    2 s before) to the capped span's end or the level fit's, whichever is later, with
    :data:`CAPTURE_PAD_S` either side."""
    before = max(settle_s) + ONSET_SEARCH_S + 2.0 + CAPTURE_PAD_S
    after = max(KIND_SPAN_S, max(settle_s) + DRIFT_FIT_S) + CAPTURE_PAD_S
    spans = []
    for sensor, verdict in verdicts.items():
        _, span = kind_group(intervals, intervals, sensor)
        if verdict.status == "fault" and span is not None:
            start = span[0]
            spans.append((grid_index(stream, start - before), min(stream.n, grid_index(stream, start + after) + 1)))
    spans.sort()
    merged: list[tuple[int, int]] = []
    for a, b in spans:
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], b))
        else:
            merged.append((a, b))
    return merged


class _Capture:
    """The capture pass's observer: every series the kind and onset rules read, kept
    on the grid index ranges ``windows`` [start, stop) only (NaN or False where the
    pass gives nothing, off the segments, as the whole-log arrays hold there), and the
    spike and dropout tests run again for their per-sample flags."""

    FLOATS = ("time_s", "accel", "lowpassed", "judged")
    SHAPES = {"time_s": (), "valid": ()}  # the others have a column per sensor

    def __init__(self, windows: list[tuple[int, int]], stream: StreamedConditioning) -> None:
        self.windows = windows
        names = ("time_s", "accel", "valid", "clipped", "over_range", "lowpassed", "judged", "levels", "spikes",
                 "dropout")  # fmt: skip
        self.kept: dict[str, list[np.ndarray]] = {
            name: [np.full((b - a, *self.SHAPES.get(name, (2,))), np.nan if name in self.FLOATS else False)
                   for a, b in windows]
            for name in names
        }  # fmt: skip
        self.spikes = SpikeStream(stream.sample_rate, stream.quanta)
        self.holds = HoldStream(stream.sample_rate, stream.quanta)

    def _put(self, name: str, start: int, x: np.ndarray) -> None:
        """Grid indices [start, start + len(x)) of series ``name`` where the windows hold them."""
        for (a, b), out in zip(self.windows, self.kept[name], strict=True):
            lo, hi = max(a, start), min(b, start + len(x))
            if lo < hi:
                out[lo - a : hi - a] = x[lo - start : hi - start]

    def signals(self, piece: SignalsPiece | None) -> None:
        if piece is not None:
            for name in ("time_s", "accel", "valid", "clipped", "over_range"):
                self._put(name, piece.start, getattr(piece, name))
        for block in self.spikes.add(piece):
            self._put("spikes", block.start, block.flags)
        for block in self.holds.add(piece):
            self._put("dropout", block.start, block.flags)

    def residuals(self, pieces: list[ResidualPiece]) -> None:
        for r in pieces:
            self._put("lowpassed", r.start, r.lowpassed)

    def judged(self, blocks: list[JudgeBlock]) -> None:
        for block in blocks:
            self._put("judged", block.judged.start, block.judged.judged)
            self._put("levels", block.judged.start, block.levels)

    def array(self, name: str) -> np.ndarray:
        """Series ``name`` over the windows, one after the other."""
        return np.concatenate(self.kept[name])


def _window_input(
    capture: _Capture,
    stream: StreamedConditioning,
    detectors: list[str],
    noise: NoiseReading,
    sequential: tuple[SequentialResult, ...],
    judged: JudgedStream,
    fio: FaultIsolationObserver,
    pipeline: FeaturePipeline,
    vehicle: Vehicle,
    rule: IntervalRule,
    undecided: bool,
) -> VerdictInput:
    """``corner._verdict``'s :class:`VerdictInput` on the captured windows: their samples
    one after the other (the rules select samples by time, and a window holds all they
    read around its span), with the grid's rate and the log's gravity reading; the
    statistics the rules read (the spike and dropout flags on the windows, the noise
    reading of the log; None for the others), the sequential test's alarms and the
    windows of the FIO + SVM (their flags off where it did not decide, ``undecided``,
    as ``corner._judge`` leaves them). The limit checks are left out: the rules do not
    read them."""
    h = stream.header()
    indicators, levels = judged.indicators, capture.array("levels")
    if undecided:
        indicators, levels = np.zeros_like(indicators), np.zeros_like(levels)
    t = capture.array("time_s")
    accel, valid, clipped, over = (capture.array(n) for n in ("accel", "valid", "clipped", "over_range"))
    signals = Signals(t, accel, valid, clipped, h.sample_rate, [], h.channels, [], h.time_source, h.gravity_removed,
                      over, h.quanta)  # fmt: skip
    residual = ResidualContext(
        window_time_s=judged.features.time_s,
        indicators=indicators,
        levels=levels,
        judged=capture.array("judged"),
        lowpassed=capture.array("lowpassed"),
        settle_s=pipeline.warmup_s,
        step_response=step_response(fio, pipeline, h.sample_rate),
        judged_lowpass_hz=pipeline.lowpass_hz,
        sequential=sequential,
    )
    context = VerdictContext(
        signals, rule, (), (vehicle.sprung_noise_limit, vehicle.unsprung_noise_limit),  # type: ignore[arg-type]
        vehicle.natural_frequencies_hz()[1], residual, noise_scales=committed_budget().noise_scales(),
        median_step_s=median_step_s(stream),
    )  # fmt: skip
    prepared: dict[str, object] = dict.fromkeys(detectors)
    prepared |= {"spikes": (t, capture.array("spikes")), "dropout": (t, capture.array("dropout")), "noise": noise}
    return VerdictInput(context, prepared)


STEP_BLOCK = 1 << 20
"""Grid times whose steps are counted together by :func:`median_step_s`. [-]"""


def median_step_s(stream: StreamedConditioning) -> float | None:
    """``np.median(np.diff(t))`` of the whole grid's times t [s] (``start_s + i / rate``,
    as the pieces compute them), from the grid's size alone, a block at a time: the
    steps take a few values a few ulps apart, and their counts give the median. None
    for a grid of one sample."""
    if stream.n < 2:
        return None
    counts: dict[float, int] = {}
    for i in range(0, stream.n - 1, STEP_BLOCK):
        t = stream.start_s + np.arange(i, min(stream.n, i + STEP_BLOCK + 1)) / stream.sample_rate
        values, seen = np.unique(np.diff(t), return_counts=True)
        for value, count in zip(values.tolist(), seen.tolist(), strict=True):
            counts[value] = counts.get(value, 0) + count
    steps = sorted(counts)
    cumulative = np.cumsum([counts[x] for x in steps])

    def ranked(r: int) -> float:  # the r-th smallest step (from 0)
        return steps[int(np.searchsorted(cumulative, r, side="right"))]

    total = stream.n - 1
    if total % 2:
        return ranked(total // 2)
    return float(np.mean([ranked(total // 2 - 1), ranked(total // 2)]))  # as np.median takes two


def _intervals(
    first: _Watch,
    reading: NoiseReading,
    sequential: tuple[SequentialResult, ...],
    judged: JudgedStream,
    stream: StreamedConditioning,
    rule: IntervalRule,
    undecided: str | None,
) -> dict[str, dict[str, Intervals]]:
    """Every detector's and baseline's intervals, as ``corner._verdict`` and
    ``corner._baselines`` find them, from the first pass's checks and noise ``reading``
    and the last pass's judged windows and ``sequential`` test."""
    out: dict[str, dict[str, Intervals]] = {}

    def of_runs(name: str, runs: FlagRuns, k: int) -> Intervals:
        r = replace(rule, recurring=True) if name == "limit_check" else VERDICT_DETECTORS[name].rule_for(rule)
        return intervals_from_runs(runs.times(k), r)

    for name in ("flat_line", "rate_of_change", "spikes", "dropout", "full_scale"):
        out[name] = {s: of_runs(name, first.runs[name], k) for k, s in enumerate(SENSORS)}
    out["limit_check"] = {s: of_runs("limit_check", first.runs["limit_check"], k) for k, s in enumerate(SENSORS)}
    out["noise"] = {
        s: intervals_from_indicator(reading.estimate.time_s, reading.estimate.density[:, k] > reading.limit(k), rule)
        for k, s in enumerate(SENSORS)
    }
    features, indicators = judged.features, judged.indicators
    if undecided is not None:
        indicators = np.zeros_like(indicators)
    out["svm"] = {s: intervals_from_indicator(features.time_s, indicators[:, k], rule) for k, s in enumerate(SENSORS)}
    level_runs = [[] for _ in SENSORS] if undecided else judged.level_runs
    out["level"] = {s: intervals_from_runs(level_runs[k], rule) for k, s in enumerate(SENSORS)}
    out["sequential"] = {s: [] for s in SENSORS}
    if sequential:
        out["sequential"] = {s: _alarm_intervals(sequential[k], stream, rule) for k, s in enumerate(SENSORS)}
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
