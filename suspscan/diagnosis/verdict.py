"""The headline verdict per sensor: every detector meant to be trusted, three states and
the time that was actually judged.

- The verdict detectors form one registry, :data:`VERDICT_DETECTORS`: the FIO with the
  SVM, the signal-integrity checks of limit checking (flat line, beyond full scale, rate
  of change), and the level, noise, spike and dropout tests of
  :mod:`suspscan.diagnosis.detectors`. A new detector is one new entry: it prepares its
  own statistic from the shared :class:`VerdictContext` and declares whether it works
  on a sensor checked alone, its fault kinds with their words and advice, its onset
  rule and its report label and style; the verdict, the kinds, the onsets, the reports
  and the summary schema's enums read them from here. The fixed residual threshold and
  limit checking as one combined baseline stay comparisons; they are not in the verdict.
- Coverage is the time in which the FIO + SVM decided: the runs of windows after each
  residual's warm-up, on valid data, at a sample rate the detectors were validated at.
- A sensor is ``fault`` when any verdict detector flagged it, whatever the coverage;
  ``ok`` when none did and the decided time covers at least :data:`MIN_COVERAGE` of the
  log and at least :data:`MIN_DECIDED_S`; ``undecided`` otherwise.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Any

import numpy as np

from suspscan.config.vehicle import STANDARD_GRAVITY
from suspscan.datatypes import SENSORS
from suspscan.diagnosis.baselines import LimitCheck, limit_check
from suspscan.diagnosis.budget import committed_budget
from suspscan.diagnosis.conditioning import Signals
from suspscan.diagnosis.damper_gain import WINDOW_S as DAMPER_GAIN_WINDOW_S
from suspscan.diagnosis.damper_gain import DamperGainTest, DamperInput, damper_gain_test, sensor_factors
from suspscan.diagnosis.detectors import (
    JudgedRuns,
    NoiseReading,
    flat_line_flags,
    flat_line_notes,
    hold_flags,
    judged_runs,
    noise_reading,
    noise_warnings,
    rate_of_change,
    rate_of_change_flags,
    spike_flags,
)
from suspscan.diagnosis.evaluator import IntervalRule, intervals_from_indicator, segment_cuts
from suspscan.diagnosis.features import WindowFeatures
from suspscan.diagnosis.sequential import RATE_HZ, Alarm, SequentialResult

MIN_COVERAGE = 0.5
"""Fraction of the log the FIO + SVM must have decided for an ``ok``."""
MIN_DECIDED_S = 3.0
"""Decided time the FIO + SVM needs for an ``ok``. [s]"""

Intervals = list[tuple[float, float]]
Span = tuple[float, float]
Flags = tuple[np.ndarray, np.ndarray]  # (times [s], booleans)


@dataclass(frozen=True)
class ResidualContext:
    """What the FIO + SVM stage hands the detectors that judge the residuals: the SVM's
    window indicators at their decision times [s], the level test's per-sample flags,
    the judged residuals and the scaled low-passed ones before the common-motion step
    [m/s^2], each judged residual's settling time on a step, 3/|lambda_k| [s], the
    low-passed residual k after a unit bias on sensor k at 0, at the sample rate [-],
    the judged residuals' low-pass corner [Hz], and the sequential test on each judged
    residual (:mod:`suspscan.diagnosis.sequential`; empty where it did not run); and the
    same test under the committed thresholds of ``models/sequential_thresholds.json``
    (the methods compared, :mod:`suspscan.diagnosis.comparison`), run beside it on the
    log's own segments, empty where the verdict's were cut at a saturation."""

    window_time_s: np.ndarray
    indicators: np.ndarray  # (n_windows, 2) F_s, F_u
    levels: np.ndarray  # (N, 2) the level test's flags
    judged: np.ndarray  # (N, 2) in m/s^2 of equivalent bias
    lowpassed: np.ndarray  # (N, 2)
    settle_s: tuple[float, float]
    step_response: np.ndarray  # (n, 2)
    judged_lowpass_hz: float
    sequential: tuple[SequentialResult, ...] = ()
    sequential_committed: tuple[SequentialResult, ...] = ()


@dataclass(frozen=True)
class VerdictContext:
    """The inputs every verdict detector may read: the conditioned signals, the interval
    rule, the limit checks (a baseline too), the configured noise limits of the two
    columns [m/s^2/sqrt(Hz)], the wheel-hop frequency [Hz], and the residuals' part,
    None for a sensor checked alone (no observer). ``alone``: both columns hold one
    sensor's channel (:func:`suspscan.diagnosis.car.check_alone`). ``noise_scales``: the
    false-alarm budget's scales on the noise limits per band (None: 1; a sensor checked
    alone keeps its own road factor, ``ALONE_ROAD_RATIO``, since the scales were
    calibrated on a corner's pair). ``median_step_s``: the median step of the whole log's
    sample times [s] where ``signals`` holds only windows of it (None: of ``signals``;
    the grid's steps differ from 1 / ``sample_rate`` by ulps, and the onsets date by
    their median)."""

    signals: Signals
    rule: IntervalRule
    limit_checks: tuple[LimitCheck, LimitCheck]
    noise_limits: tuple[float, float]
    wheel_hop_hz: float
    residual: ResidualContext | None = None
    alone: bool = False
    damper: DamperInput | None = None
    noise_scales: dict[str, tuple[float, float]] | None = None
    median_step_s: float | None = None

    @property
    def sample_time_s(self) -> np.ndarray:
        return self.signals.time_s

    @property
    def accel(self) -> np.ndarray:
        return self.signals.accel

    @cached_property
    def sample_cuts(self) -> np.ndarray:
        """:func:`~suspscan.diagnosis.evaluator.segment_cuts` of the samples' times, found once."""
        return segment_cuts(self.signals.time_s)

    @cached_property
    def judged_runs(self) -> JudgedRuns:
        """The runs of equal samples the flat-line and dropout tests share
        (:func:`~suspscan.diagnosis.detectors.judged_runs`), found once."""
        return judged_runs(self.signals)

    @property
    def gravity_removed(self) -> tuple[bool, bool]:
        return (SENSORS[0] in self.signals.gravity_removed, SENSORS[1] in self.signals.gravity_removed)


def verdict_context(
    signals: Signals,
    ranges: tuple[float, float],
    noise_limits: tuple[float, float],
    wheel_hop_hz: float,
    rule: IntervalRule,
    residual: ResidualContext | None = None,
    alone: bool = False,
    damper: DamperInput | None = None,
) -> VerdictContext:
    """The common inputs of the verdict detectors, for a corner (with ``residual``) and
    for a sensor checked alone (without, and ``alone``: its channel in both columns):
    full scales ``ranges`` [m/s^2], configured noise limits [m/s^2/sqrt(Hz)] and the
    wheel-hop frequency [Hz]; ``damper`` the logged damper command, where there is one.
    The noise limits of a pair are scaled as the committed false-alarm budget says."""
    return VerdictContext(
        signals, rule, limit_check(signals, ranges), noise_limits, wheel_hop_hz, residual, alone, damper,
        None if alone else committed_budget().noise_scales(),
    )  # fmt: skip


@dataclass(frozen=True)
class VerdictInput:
    """What the verdict detectors looked at: the common context and each prepared
    detector's own statistic, by name (only those that work alone for a sensor checked
    alone)."""

    context: VerdictContext
    prepared: dict[str, Any]

    @property
    def sample_time_s(self) -> np.ndarray:
        return self.context.sample_time_s

    @property
    def accel(self) -> np.ndarray:
        return self.context.accel

    @property
    def residual(self) -> ResidualContext:
        if self.context.residual is None:
            raise ValueError("no residuals: this sensor was checked alone")
        return self.context.residual

    def inside(self, span: Span) -> np.ndarray:
        """True at the samples within ``span`` [s]."""
        t = self.sample_time_s
        return (t >= span[0]) & (t <= span[1])


RECURRING_HOLD_S = 2.0
"""Spikes and dropouts come at random times (2 a second in the fault library): events up
to this far apart make one interval, which counts once it lasts the rule's minimum. [s]"""


@dataclass(frozen=True)
class FaultKind:
    """A kind of fault as the verdict names it: its words, those that lead to its size
    (empty: no size is told), the unit of its size, whether the size is signed, and what
    to check next (guidance for the workshop, not a finding)."""

    name: str
    words: str
    advice: str
    lead: str = ""
    unit: str | None = None
    signed: bool = False


KindRule = Callable[[Any, VerdictInput, int, Span], tuple[str, float | None]]
"""(the detector's statistic, the input, sensor index, its first span) -> (kind, size)."""
OnsetRule = Callable[[VerdictInput, dict[str, dict[str, Intervals]], str, str, "VerdictDetector"], tuple]
"""(input, intervals, sensor, kind, the detector) -> (onset [s], half its 95 % interval [s])."""


def _column(stat: Flags, k: int) -> Flags:
    return stat[0], stat[1][:, k]


@dataclass(frozen=True)
class VerdictDetector:
    """One detector of the headline verdict and its facts.

    - ``name`` for the JSON, ``label`` for people, ``style`` its colour in the figures
      (None: not shaded on its own);
    - ``prepare`` computes its statistic from a :class:`VerdictContext`, ``flag`` turns
      that into sensor k's (times [s], flags); ``alone`` says it needs no observer (it
      runs on a sensor checked alone);
    - ``recurring`` detectors flag single samples (limit checks, spikes, holds): the
      interval rule merges those first (:class:`IntervalRule`), over at least ``hold_s``;
      they date an onset by their first flag (:func:`onset`);
    - ``kinds`` the fault kinds it can name; ``kind_of`` names one from its first flagged
      span, and ``rank`` orders the detectors for that (the lowest that fired names the
      kind; detectors of one rank judge together, from their earliest span); ``onset``
      dates a fault of its kinds;
    - ``notes`` its warnings about a diagnosis (a test that did not run);
    - ``needs_damper``: it runs only where the log carries the damper command.
    """

    name: str
    label: str
    prepare: Callable[[VerdictContext], Any]
    kinds: tuple[FaultKind, ...]
    kind_of: KindRule
    rank: int
    onset: OnsetRule
    flag: Callable[[Any, int], Flags] = _column
    alone: bool = False
    recurring: bool = False
    hold_s: float = 0.0
    style: str | None = None
    notes: Callable[[Any, VerdictContext], list[str]] | None = None
    needs_damper: bool = False

    def rule(self, v: VerdictInput) -> IntervalRule:
        return self.rule_for(v.context.rule)

    def rule_for(self, rule: IntervalRule) -> IntervalRule:
        """The interval rule this detector's flags are read with, from the verdict's ``rule``."""
        if not self.recurring:
            return rule
        return replace(rule, recurring=True, hold_s=max(rule.hold_s, self.hold_s))

    def flags(self, v: VerdictInput, k: int) -> Flags:
        """Sensor k's flags with their times [s]."""
        return self.flag(v.prepared[self.name], k)

    def detect(self, v: VerdictInput, k: int) -> Intervals:
        """Sensor k's flagged intervals [(start, end)] [s]."""
        t, flags = self.flags(v, k)
        cuts = v.context.sample_cuts if t is v.context.sample_time_s else None
        return intervals_from_indicator(t, flags, self.rule(v), cuts)

    def confirmed_s(self, v: VerdictInput, k: int, start_s: float) -> float:
        """When the interval starting at ``start_s`` became one: its first flag at least
        the rule's minimum duration after its start. A decision is known only then, so
        detection delays count to here. [s]"""
        t, flags = self.flags(v, k)
        later = t[flags & (t >= start_s + self.rule(v).min_duration_s - 1e-9)]
        return float(later[0]) if later.size else start_s


def prepare_verdict(context: VerdictContext) -> VerdictInput:
    """Every applicable detector's statistic: all of them on a corner, those that work
    alone on a sensor checked alone (``context.residual`` None); the damper-command gain
    test only where the log carries the command."""
    names = [
        n
        for n, d in VERDICT_DETECTORS.items()
        if (d.alone or context.residual is not None) and (not d.needs_damper or context.damper is not None)
    ]
    return VerdictInput(context, {n: VERDICT_DETECTORS[n].prepare(context) for n in names})


def budgeted_detectors() -> tuple[str, ...]:
    """The verdict detectors that run on every corner, among which the false-alarm
    budget is split (:mod:`suspscan.diagnosis.budget`): all but those that need the
    damper command, whose healthy alarms are measured on their own
    (``benchmarks/damper_gain.py``)."""
    return tuple(n for n, d in VERDICT_DETECTORS.items() if not d.needs_damper)


def alone_detectors() -> tuple[str, ...]:
    """The verdict detectors that judge one sensor on its own signal: no observer needed."""
    return tuple(n for n, d in VERDICT_DETECTORS.items() if d.alone)


def fault_kinds() -> dict[str, FaultKind]:
    """Every fault kind the verdict detectors name, by name, in registry order, then
    those only the whole car's parity check names (:data:`CAR_KINDS`)."""
    out: dict[str, FaultKind] = {}
    for kind in [k for d in VERDICT_DETECTORS.values() for k in d.kinds] + list(CAR_KINDS):
        out.setdefault(kind.name, kind)
    return out


def advice(kind: str | None) -> str | None:
    """What to check next for a fault of ``kind``; None for an unknown kind."""
    known = fault_kinds().get(kind) if kind else None
    return known.advice if known else None


def union(spans: list[Intervals]) -> Intervals:
    """One sorted list of intervals covering every interval of ``spans``."""
    merged: list[list[float]] = []
    for a, b in sorted(x for s in spans for x in s):
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged]


def verdict_intervals(v: VerdictInput) -> dict[str, dict[str, Intervals]]:
    """Every prepared verdict detector's flagged intervals: detector -> sensor -> [(start, end)]."""
    return {name: {s: VERDICT_DETECTORS[name].detect(v, k) for k, s in enumerate(SENSORS)} for name in v.prepared}


@dataclass(frozen=True)
class SensorVerdict:
    """The headline verdict of one sensor. Times are seconds from the log's first
    message.

    ``decided`` are the intervals the FIO + SVM judged and ``decided_fraction`` their
    share of the log; ``detected_by`` names the verdict detectors that flagged the
    sensor. For a fault, ``kind`` is the most likely fault kind (:func:`fault_kind`),
    ``size`` its estimated size in ``size_unit`` where one is estimated, and ``onset_s``
    its estimated start, within ``onset_uncertainty_s`` either side (:func:`onset`).
    """

    status: str
    decided: Intervals
    decided_fraction: float
    detected_by: tuple[str, ...]
    first_detection_s: float | None
    undecided_reason: str | None = None
    onset_s: float | None = None
    kind: str | None = None
    size: float | None = None
    size_unit: str | None = None
    onset_uncertainty_s: float | None = None
    note: str | None = None
    """A sentence the verdict adds (the pair a gain is put on), None for most."""

    @property
    def decided_s(self) -> float:
        return float(sum(b - a for a, b in self.decided))


def decided_intervals(features: WindowFeatures, k: int) -> Intervals:
    """The runs of windows residual k decided, as [(first, last decision time)] [s]."""
    valid = features.valid[:, k]
    if not valid.any():
        return []
    # Runs split where the window times jump (a gap between segments).
    return intervals_from_indicator(features.time_s, valid, IntervalRule(min_duration_s=0.0, hold_s=0.0))


def judge(
    intervals: dict[str, dict[str, Intervals]],
    decided: dict[str, Intervals],
    duration_s: float,
    undecided_reason: str | None = None,
) -> dict[str, SensorVerdict]:
    """The three-state verdict of each sensor from the verdict detectors' intervals and
    the FIO + SVM's decided intervals; ``undecided_reason`` says why the FIO + SVM did
    not judge at all (a sample rate too low), if so."""
    out = {}
    for sensor in SENSORS:
        fired = tuple(name for name in VERDICT_DETECTORS if name in intervals and intervals[name][sensor])
        first = min((intervals[name][sensor][0][0] for name in fired), default=None)
        spans = decided[sensor]
        total = float(sum(b - a for a, b in spans))
        fraction = total / duration_s if duration_s > 0 else 0.0
        if fired:
            status, why = "fault", None
        elif undecided_reason is None and fraction >= MIN_COVERAGE and total >= MIN_DECIDED_S:
            status, why = "ok", None
        else:
            status = "undecided"
            why = undecided_reason or (
                f"the FIO + SVM decided {total:.1f} s, {fraction:.0%} of the log; an OK needs "
                f"{MIN_DECIDED_S:g} s and {MIN_COVERAGE:.0%}"
            )
        out[sensor] = SensorVerdict(status, spans, fraction, fired, first, why)
    return out


LOSS_TOLERANCE = 0.5
"""A flat line within this of -g is a lost signal, else a stuck one. [m/s^2]"""
INVERSION_TOLERANCE = 0.25
"""A bias within this fraction of -2 g on a channel that carried gravity is an
inversion (the sign flip turned +g into -g). [-]"""
DRIFT_MIN_RATE = 0.01
"""A bias whose level grows by at least this over its first interval is a drift. [m/s^2/s]"""
DRIFT_FIT_S = 10.0
"""The drift rate is fitted from the first detection over the residual's settling time
and this long after it. [s]"""
KIND_SPAN_S = 60.0
"""The kind, size and onset rules read at most this much of a fault's first span, from
its start: a span can last hours (a bias to the end of a drive), and a median over it
would then read the whole log, which the streamed analysis cannot keep. A minute is
well past what the level fit reads (the judged residual's settling time, 8.6 s on
the built-in designs, plus :data:`DRIFT_FIT_S`), holds a hundred spikes or dropouts at
the fault library's two a second for their median and their spacing, and is still
short to keep per detector: 60 s of a 1 kHz log's two channels are 1 MB. [s]"""


def _capped(span: Span) -> Span:
    """The part of a fault's span the kind, size and onset rules read: its first
    :data:`KIND_SPAN_S`. [s]"""
    return span[0], min(span[1], span[0] + KIND_SPAN_S)


def fault_kind(
    v: VerdictInput, intervals: dict[str, dict[str, Intervals]], sensor: str
) -> tuple[str | None, float | None, str | None]:
    """The most likely kind of a flagged sensor's fault, with its size and unit.

    The detectors that fired are asked by rank (:class:`VerdictDetector`): those that
    name a kind by themselves come first (dropout, flat line, spikes, noise, a reading
    beyond full scale); a fault only the residual tests (FIO + SVM, level test) saw is a
    bias, a drift when its level grows, or an inversion when it is -2 g on a channel that
    carried gravity; a fault only the rate-of-change check saw is jumps. A gain is not
    told from a bias or from the damping: see the README. None when none fired.
    """
    group, span = kind_group(v.prepared, intervals, sensor)
    if span is None:
        return None, None, None
    kind, size = group[0].kind_of(v.prepared[group[0].name], v, SENSORS.index(sensor), span)
    return kind, size, fault_kinds()[kind].unit


def kind_group(
    names: Iterable[str], intervals: dict[str, dict[str, Intervals]], sensor: str
) -> tuple[list[VerdictDetector], Span | None]:
    """The detectors among ``names`` that name a flagged sensor's fault kind (those of
    the lowest rank that fired) and their earliest first span [s], which the kind, size
    and onset rules read (its first :data:`KIND_SPAN_S`, and the onset search before
    its start); ([], None) when none fired."""
    fired = [VERDICT_DETECTORS[name] for name in names if intervals[name][sensor]]
    if not fired:
        return [], None
    group = [d for d in fired if d.rank == min(x.rank for x in fired)]
    return group, min(intervals[d.name][sensor][0] for d in group)


def _dropout_kind(stat: Any, v: VerdictInput, k: int, span: Span) -> tuple[str, float | None]:
    return "dropout", None


def _flat_kind(stat: Any, v: VerdictInput, k: int, span: Span) -> tuple[str, float | None]:
    level = float(np.nanmedian(v.accel[v.inside(_capped(span)), k]))
    return ("loss", None) if abs(level + STANDARD_GRAVITY) < LOSS_TOLERANCE else ("stuck", level)


def _spike_kind(stat: Flags, v: VerdictInput, k: int, span: Span) -> tuple[str, float | None]:
    # The size: the median height of the flagged spikes above their neighbours' mean.
    x = v.accel[:, k]
    i = np.flatnonzero(stat[1][:, k] & v.inside(_capped(span)))
    i = i[(i > 0) & (i < len(x) - 1)]
    return "spikes", float(np.median(np.abs(x[i] - 0.5 * (x[i - 1] + x[i + 1])))) if i.size else None


def _noise_kind(stat: NoiseReading, v: VerdictInput, k: int, span: Span) -> tuple[str, float | None]:
    t, (a, b) = stat.estimate.time_s, _capped(span)
    rows = (t >= a) & (t <= b)
    return "noise", float(np.median(stat.estimate.density[rows, k]))


def _over_range_kind(stat: Any, v: VerdictInput, k: int, span: Span) -> tuple[str, float | None]:
    return "over_range", None  # no healthy sensor reads beyond its range


def _jumps_kind(stat: Any, v: VerdictInput, k: int, span: Span) -> tuple[str, float | None]:
    return "jumps", None


def _residual_kind(stat: Any, v: VerdictInput, k: int, span: Span) -> tuple[str, float | None]:
    """A bias, a drift or an inversion from the judged residual over the first span
    (its first :data:`KIND_SPAN_S`)."""
    t, res, span = v.sample_time_s, v.residual, _capped(span)
    level = res.judged[:, k]
    near = v.inside(span) & np.isfinite(level)
    bias = float(np.median(level[near])) if near.any() else float("nan")
    reading = float(np.nanmedian(v.accel[v.inside(span), k]))
    if (
        v.context.gravity_removed[k]
        and abs(reading + 2 * STANDARD_GRAVITY) < INVERSION_TOLERANCE * 2 * STANDARD_GRAVITY
    ):
        return "inversion", None
    fit = _level_fit(t, level, span[0], res.settle_s[k])
    if fit is None:
        # Too short to settle: the level at the end of the first interval, a lower bound.
        last = near & (t >= span[1] - 1.0)
        return "bias", float(np.median(level[last])) if last.any() else bias
    settled, rate = fit
    if abs(rate) >= DRIFT_MIN_RATE and np.sign(rate) == np.sign(settled):
        return "drift", rate
    return "bias", settled


def _alarm(v: VerdictInput, k: int, span: Span) -> Alarm | None:
    """The sequential test's alarm that opened ``span`` [s], the first detection of its
    rank's detectors, if it did: an alarm raised later, against a baseline the fault had
    already entered, sizes and dates the change less well than the other residual tests."""
    results = v.residual.sequential
    tolerance = 1.0 / RATE_HZ
    alarms = [a for a in results[k].alarms if abs(a.alarm_s - span[0]) <= tolerance] if results else []
    return alarms[0] if alarms else None


def _sequential_kind(stat: Flags, v: VerdictInput, k: int, span: Span) -> tuple[str, float | None]:
    """A step is a bias of the fitted size, a ramp a drift of the fitted rate; an
    inversion as the other residual tests tell it (:func:`_residual_kind`)."""
    alarm = _alarm(v, k, span)
    kind, size = _residual_kind(stat, v, k, span)
    if alarm is None or kind == "inversion":
        return kind, size
    return ("drift", alarm.rate) if alarm.kind == "ramp" else ("bias", alarm.size)


ONSET_SEARCH_S = 5.0
"""The onset of a bias is searched from this long plus the residual's settling time
before its first detection. [s]"""
ONSET_FIT_HZ = 50.0
"""The judged residual is low-passed below 1 Hz: the change-point fit samples it at this
rate. [Hz]"""


CHI2_95 = 3.841
"""95 % point of chi-squared with one degree of freedom: the likelihood-ratio interval
of a change point."""

Onset = tuple[float | None, float | None]


def onset(v: VerdictInput, intervals: dict[str, dict[str, Intervals]], sensor: str, kind: str | None) -> Onset:
    """The estimated start of a flagged sensor's fault of ``kind`` and its uncertainty,
    half the width of a 95 % interval [s], by the onset rule of the first detector that
    names the kind; (None, None) for a kind no detector names. The onset is at most the
    first detection by any detector: a kind named by one detector (dropouts) may have been
    detected earlier by another (the FIO + SVM), and a fault cannot begin after it was seen."""
    for d in VERDICT_DETECTORS.values():
        if d.name in v.prepared and any(kind == x.name for x in d.kinds):
            start, spread = d.onset(v, intervals, sensor, kind, d)
            detected = min(_first(intervals, sensor).values(), default=None)
            if start is not None and detected is not None:
                start = min(start, detected)
            return start, spread
    return None, None


def _first(intervals: dict[str, dict[str, Intervals]], sensor: str) -> dict[str, float]:
    return {name: spans[sensor][0][0] for name, spans in intervals.items() if spans[sensor]}


def _sample_rate(v: VerdictInput) -> float:
    """1 / the median step of the log's sample times [Hz]: ``VerdictContext.median_step_s``
    where it is given (the streamed analysis, whose samples are windows of the log),
    else that of the samples'."""
    step = v.context.median_step_s
    if step is None:
        t = v.sample_time_s
        return 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    return 1.0 / step


def _noise_onset(v: VerdictInput, intervals: dict, sensor: str, kind: str, d: VerdictDetector) -> Onset:
    """The noise test decides on the last second's frames by their median, so more than
    half of them are noisy: the onset is half a window before its first flag, to half a
    window."""
    window = v.prepared[d.name].estimate.window_s
    return max(0.0, intervals[d.name][sensor][0][0] - 0.5 * window), 0.5 * window


def _dated(v: VerdictInput, intervals: dict, sensor: str) -> list[float]:
    """The first flags of the per-sample (recurring) detectors that fired [s]."""
    first = _first(intervals, sensor)
    return [first[n] for n in v.prepared if VERDICT_DETECTORS[n].recurring and n in first]


def _sample_onset(v: VerdictInput, intervals: dict, sensor: str, kind: str, d: VerdictDetector) -> Onset:
    """A per-sample detector dates its first flag, and the earliest of them is the onset
    (a flat line from its first flat sample), to a sample period."""
    dated = _dated(v, intervals, sensor)
    if not dated:
        return None, None
    return min(dated), 1.0 / _sample_rate(v)


def _event_onset(v: VerdictInput, intervals: dict, sensor: str, kind: str, d: VerdictDetector) -> Onset:
    """Spikes and dropouts come at random times: the first one flagged follows the onset
    by an exponential wait, which exceeds three mean spacings of the events 5 % of the
    time (their spacing read over the first span's first :data:`KIND_SPAN_S`)."""
    dated = _dated(v, intervals, sensor)
    if not dated:
        return None, None
    times, flags = d.flags(v, SENSORS.index(sensor))
    a, b = _capped(intervals[d.name][sensor][0])
    inside = flags & (times >= a) & (times <= b)
    events = int(inside[0]) + int(np.count_nonzero(inside[1:] & ~inside[:-1]))
    return min(dated), 3.0 * (b - a) / max(events - 1, 1)


def _change_point_onset(v: VerdictInput, intervals: dict, sensor: str, kind: str, d: VerdictDetector) -> Onset:
    """A bias, drift or inversion seen by the residual tests (the detectors of ``d``'s
    rank) shows in the residual only through its dynamics (9): the onset is the change
    point t0 whose step response a + b s_k(t - t0) fits the scaled low-passed residual
    best up to the first detection (for a drift, the same fit is of a ramp). It is fitted
    before the common-motion step, whose clipping and latching the linear template does
    not model. Its interval holds the t0 whose fit is within the likelihood-ratio bound,
    with the 2 f_c T independent samples that a residual low-passed at f_c carries over
    the fitted T seconds, and is at least the low-pass's delay."""
    k, t, res = SENSORS.index(sensor), v.sample_time_s, v.residual
    first = _first(intervals, sensor)
    group = [n for n in v.prepared if VERDICT_DETECTORS[n].rank == d.rank and n in first]
    if not group:
        return None, None
    detected = min(first[n] for n in group)
    fs = _sample_rate(v)
    level = res.lowpassed[:, k]
    step = max(1, int(round(fs / ONSET_FIT_HZ)))
    use = (t >= detected - res.settle_s[k] - ONSET_SEARCH_S - 2.0) & (t <= detected) & np.isfinite(level)
    ts, ys = t[use][::step], level[use][::step]
    if ts.size < 10:
        return None, None
    response = res.step_response[:, k]
    if kind == "drift":
        response = np.cumsum(response) / fs  # a unit ramp's response
    candidates = ts[ts >= detected - res.settle_s[k] - ONSET_SEARCH_S]
    sse = np.empty(len(candidates))
    for j, t0 in enumerate(candidates):
        i = np.clip(np.round((ts - t0) * fs).astype(int), -1, len(response) - 1)
        model = np.where(i >= 0, response[np.maximum(i, 0)], 0.0)
        design = np.column_stack([np.ones_like(ts), model])
        coef, *_ = np.linalg.lstsq(design, ys, rcond=None)
        sse[j] = float(np.sum((design @ coef - ys) ** 2))
    best = int(np.argmin(sse))
    n_eff = max(2.0, 2.0 * res.judged_lowpass_hz * float(ts[-1] - ts[0]))
    near = n_eff * np.log(np.maximum(sse, 1e-300) / max(sse[best], 1e-300)) <= CHI2_95
    spread = float(np.max(np.abs(candidates[near] - candidates[best])))
    # The 2nd-order Butterworth low-pass delays any change by sqrt(2) / (2 pi f_c) at
    # DC; the fit cannot date the change more finely than that.
    return float(candidates[best]), max(spread, np.sqrt(2.0) / (2.0 * np.pi * res.judged_lowpass_hz))


def _sequential_onset(v: VerdictInput, intervals: dict, sensor: str, kind: str, d: VerdictDetector) -> Onset:
    """The sequential test dates the change with its decision (the maximising window,
    refitted ``SIZE_S`` after the alarm) when it was the first of the residual tests to
    see it; otherwise the change-point fit of :func:`_change_point_onset` dates it."""
    first = _first(intervals, sensor)
    group = [first[n] for n in v.prepared if VERDICT_DETECTORS[n].rank == d.rank and n in first]
    alarm = _alarm(v, SENSORS.index(sensor), (min(group), np.inf)) if group else None
    if alarm is None:
        return _change_point_onset(v, intervals, sensor, kind, d)
    return alarm.onset_s, alarm.onset_uncertainty_s


def _level_fit(t: np.ndarray, level: np.ndarray, start_s: float, settle_s: float) -> tuple[float, float] | None:
    """The settled level a [m/s^2] and growth rate b [m/s^2/s] of a judged residual from
    ``start_s``, fitted as a + b t + c exp(lambda (t - start)), so that a step still
    settling (at the residual's eigenvalue lambda = -3 / settle_s, (9)) is neither read
    as a drift nor sized by its rise; None when less than the settling time and 2 s of
    data follow."""
    fit = (t >= start_s) & (t <= start_s + settle_s + DRIFT_FIT_S) & np.isfinite(level)
    if fit.sum() < 10 or t[fit][-1] - t[fit][0] < settle_s + 2.0:
        return None  # the settled level would be an extrapolation
    dt = t[fit] - start_s
    design = np.column_stack([np.ones_like(dt), dt, np.exp(-3.0 * dt / settle_s)])
    a, b, _ = np.linalg.lstsq(design, level[fit], rcond=None)[0]
    return float(a), float(b)


SENSOR_NAMES = {
    "sprung": "Body sensor (sprung mass)",
    "unsprung": "Wheel sensor (unsprung mass)",
    "deflection": "Ride-height sensor (suspension deflection)",
}
"""What people read for each sensor; the JSON keeps ``sprung`` / ``unsprung``."""

UNITS = {"m/s^2": "m/s²", "m/s^2/s": "m/s²/s", "m/s^2/sqrt(Hz)": "m/s²/√Hz", "x": "×"}

BIAS = FaultKind(
    "bias",
    "An offset",
    "check the sensor's mounting and alignment, then its supply; replace the sensor if the offset stays",
    lead="of about",
    unit="m/s^2",
    signed=True,
)
DRIFT = FaultKind(
    "drift",
    "A drift",
    "check the sensor's supply and temperature; replace the sensor if the drift stays",
    lead="of about",
    unit="m/s^2/s",
    signed=True,
)
INVERSION = FaultKind(
    "inversion",
    "A polarity inversion (the reading's sign flipped)",
    "check the connector's pin-out and the sensor's orientation (mounted upside down)",
)
RESIDUAL_KINDS = (BIAS, DRIFT, INVERSION)
"""The kinds the residual tests (FIO + SVM, level test) name."""
GAIN = FaultKind(
    "gain",
    "A gain error (the reading scaled by a wrong factor)",
    "check the sensor's configured range and sensitivity and the logger's scaling; replace the sensor if the "
    "factor stays",
    lead="by a factor of about",
    unit="x",
)
CAR_KINDS = (GAIN,)
"""The kinds the whole car's parity check names besides the verdict detectors' (its gain
test, :func:`suspscan.diagnosis.parity.gain_fits`); it names bias and inversion too."""


def _damper_gain_flag(stat: DamperGainTest, k: int) -> Flags:
    return stat.fits.time_s, stat.fits.flagged & stat.named[:, k]


def _damper_gain_kind(stat: DamperGainTest, v: VerdictInput, k: int, span: Span) -> tuple[str, float | None]:
    """A gain of the factor this sensor would have, from the ratio fitted over the span."""
    return "gain", sensor_factors(stat.run_ratio(span))[k]


def _window_onset(v: VerdictInput, intervals: dict, sensor: str, kind: str, d: VerdictDetector) -> Onset:
    """A window test's first flagged window saw the fault somewhere in its length: the
    onset is its middle, within half a window either side."""
    spans = intervals.get(d.name, {}).get(sensor) or []
    if not spans:
        return None, None
    return spans[0][0] - 0.5 * DAMPER_GAIN_WINDOW_S, 0.5 * DAMPER_GAIN_WINDOW_S


def damper_gain_note(v: VerdictInput, intervals: dict[str, dict[str, Intervals]]) -> str | None:
    """The sentence a verdict adds where the damper-command gain test put a gain on the
    pair, not on one sensor: both readings of the factor."""
    stat = v.prepared.get("damper_gain")
    spans = intervals.get("damper_gain", {})
    first = sorted(s for sensor in SENSORS for s in spans.get(sensor, []))
    if stat is None or not first or not stat.pair(first[0]):
        return None
    body, wheel = sensor_factors(stat.run_ratio(first[0]))
    return (
        f"The body and wheel readings disagree by a factor of {body:.2f}: the body sensor reads {body:.2f}x or "
        f"the wheel sensor {wheel:.2f}x; no gravity reading tells which, so both are named"
    )


def _limit(attribute: str) -> Callable[[VerdictContext], Flags]:
    """A limit check's per-sample flags of both sensors."""
    return lambda c: (c.sample_time_s, np.column_stack([getattr(check, attribute) for check in c.limit_checks]))


def _noise_flag(stat: NoiseReading, k: int) -> Flags:
    return stat.estimate.time_s, stat.estimate.density[:, k] > stat.limit(k)


def _sequential_flags(c: VerdictContext) -> Flags:
    """The sequential test's alarms as flags on the sample grid: from each alarm to the
    end of its change."""
    t = c.sample_time_s
    flags = np.zeros((len(t), 2), dtype=bool)
    for k, result in enumerate(c.residual.sequential if c.residual else ()):
        for a in result.alarms:
            flags[(t >= a.alarm_s) & (t <= a.end_s), k] = True
    return t, flags


VERDICT_DETECTORS: dict[str, VerdictDetector] = {
    d.name: d
    for d in (
        VerdictDetector(
            "sequential",
            "sequential test",
            _sequential_flags,
            RESIDUAL_KINDS,
            _sequential_kind,
            rank=5,
            onset=_sequential_onset,
            style="#9467bd",
        ),
        VerdictDetector(
            "svm",
            "FIO + SVM",
            lambda c: (c.residual.window_time_s, c.residual.indicators > 0),
            RESIDUAL_KINDS,
            _residual_kind,
            rank=5,
            onset=_change_point_onset,
            style="#d62728",
        ),
        VerdictDetector(
            "level",
            "level test",
            lambda c: (c.sample_time_s, c.residual.levels),
            RESIDUAL_KINDS,
            _residual_kind,
            rank=5,
            onset=_change_point_onset,
        ),
        VerdictDetector(
            "flat_line",
            "flat line",
            lambda c: (c.sample_time_s, flat_line_flags(c.signals, c.limit_checks, c.judged_runs)),
            (
                FaultKind(
                    "stuck",
                    "The reading stuck",
                    "check the connector and the wiring, then the sensor's supply; "
                    "replace the sensor if it stays frozen",
                    lead="at",
                    unit="m/s^2",
                    signed=True,
                ),
                FaultKind(
                    "loss",
                    "A signal loss (the reading flat at -g)",
                    "check the connector and the wiring for an open circuit, then the sensor's supply",
                ),
            ),
            _flat_kind,
            rank=1,
            onset=_sample_onset,
            alone=True,
            recurring=True,
            notes=lambda r, c: flat_line_notes(c.signals, c.judged_runs),  # runs a coarse quantum explains
        ),
        VerdictDetector(
            "full_scale",
            "beyond full scale",
            _limit("beyond"),
            (
                FaultKind(
                    "over_range",
                    "Readings beyond the sensor's full scale",
                    "check the configured range against the sensor's data sheet, then the wiring for interference",
                ),
            ),
            _over_range_kind,
            rank=4,
            onset=_sample_onset,
            alone=True,
            recurring=True,
        ),
        VerdictDetector(
            "rate_of_change",
            "rate of change",
            # Jumps against a limit that follows the channel's own movement, not the
            # limit-checking baseline's fixed one (which a bracket mode on a rough road passes).
            lambda c: (c.sample_time_s, rate_of_change_flags(rate_of_change(c.signals))),
            (
                FaultKind(
                    "jumps",
                    "Jumps faster than the sensor's rate-of-change limit",
                    "check the connector for an intermittent contact and the mounting for impacts",
                ),
            ),
            _jumps_kind,
            rank=6,
            onset=_sample_onset,
            alone=True,
            recurring=True,
        ),
        VerdictDetector(
            "noise",
            "noise test",
            lambda c: noise_reading(c.signals, c.wheel_hop_hz, c.noise_limits, c.alone, c.noise_scales),
            (
                FaultKind(
                    "noise",
                    "Noise",
                    "check the mounting (a loose bracket), the wiring's shield and ground, and the supply",
                    lead="of about",
                    unit="m/s^2/sqrt(Hz)",
                ),
            ),
            _noise_kind,
            rank=3,
            onset=_noise_onset,
            flag=_noise_flag,
            alone=True,
            notes=lambda r, c: noise_warnings(r, c.signals.sample_rate, c.wheel_hop_hz),
        ),
        VerdictDetector(
            "spikes",
            "spike test",
            lambda c: (c.sample_time_s, spike_flags(c.signals)),
            (
                FaultKind(
                    "spikes",
                    "Spikes",
                    "check the connector for an intermittent contact and the wiring's shield and ground",
                    lead="of about",
                    unit="m/s^2",
                ),
            ),
            _spike_kind,
            rank=2,
            onset=_event_onset,
            alone=True,
            recurring=True,
            hold_s=RECURRING_HOLD_S,
        ),
        VerdictDetector(
            "damper_gain",
            "damper-command gain test",
            lambda c: damper_gain_test(c.signals, c.damper),
            (GAIN,),
            _damper_gain_kind,
            rank=4,
            onset=_window_onset,
            flag=_damper_gain_flag,
            style="#17becf",
            needs_damper=True,
            notes=lambda r, c: r.unexplained(),
        ),
        VerdictDetector(
            "dropout",
            "dropout test",
            lambda c: (c.sample_time_s, hold_flags(c.signals, c.judged_runs)),
            (
                FaultKind(
                    "dropout",
                    "Dropouts (the reading held for short spells)",
                    "check the connector for an intermittent contact, then the bus or logger for lost messages",
                ),
            ),
            _dropout_kind,
            rank=0,
            onset=_event_onset,
            alone=True,
            recurring=True,
            hold_s=RECURRING_HOLD_S,
        ),
    )
}
"""The verdict-detector registry: name -> :class:`VerdictDetector`, in the order of the
JSON's ``detected_by``."""


def _kind_words(v: SensorVerdict) -> str:
    if v.kind is None:
        return "A fault"
    kind = fault_kinds()[v.kind]
    if v.size is None or not v.size_unit or not kind.lead:
        return kind.words
    signed = "+" if kind.signed else ""
    return f"{kind.words} {kind.lead} {v.size:{signed}.2g} {UNITS.get(v.size_unit, v.size_unit)}"


def verdict_text(v: SensorVerdict, duration_s: float) -> str:
    """A sensor's verdict in plain words, the same in the terminal, the HTML and the
    PDF, e.g. ``FAULT. An offset of about +0.5 m/s² began at about 4.6 s (± 0.4 s)
    (detected at 5.92 s, by FIO + SVM, level test)``."""
    labels = ", ".join(VERDICT_DETECTORS[name].label for name in v.detected_by)
    if v.status == "fault":
        began = ""
        if v.onset_s is not None:
            spread = f" (± {v.onset_uncertainty_s:.2g} s)" if v.onset_uncertainty_s is not None else ""
            # Never after the detection the same sentence names (:func:`onset` clamps it too).
            start = min(v.onset_s, v.first_detection_s) if v.first_detection_s is not None else v.onset_s
            began = f" began at about {start:.1f} s{spread}"
        else:
            began = " was found"
        note = f". {v.note}" if v.note else ""
        return f"FAULT. {_kind_words(v)}{began} (detected at {v.first_detection_s:.2f} s, by {labels}){note}"
    if v.status == "undecided":
        return f"UNDECIDED: {v.undecided_reason}"
    start, end = v.decided[0][0], v.decided[-1][1]
    text = f"OK over {start:.1f}-{end:.1f} s"
    gaps = len(v.decided) - 1
    notes = [f"undecided before {start:.1f} s"] if start > 0 else []
    notes += [f"{gaps} undecided gaps"] if gaps else []
    notes += [f"undecided after {end:.1f} s"] if duration_s - end > 1.0 else []
    return text + (f" ({'; '.join(notes)})" if notes else "")
