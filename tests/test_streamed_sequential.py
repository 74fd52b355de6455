"""The sequential test in pieces (suspscan.diagnosis.streamed_sequential) equals the
whole-log one (sequential.sequential_tests) bit for bit: every array equal and every
alarm equal, field for field, for pieces of 1, 61 and 997 samples and whole segments, on
every fixture, on made logs that raise alarms (a step, a ramp, two alarms, an alarm near
a segment end, several segments), on flags that come and go, and on a 10 min log at
1 kHz, whose stream holds much less than its judged residuals."""

from __future__ import annotations

import tracemalloc
from dataclasses import dataclass, replace

import numpy as np
import pytest
import scipy.signal
from streamed_logs import config_of, fixture_corners

from suspscan.api import corner_vehicle, simulate
from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import Recording
from suspscan.diagnosis.corner import (
    DEFAULT_RULE,
    _condition,
    _judge,
    _read,
    _residuals,
    read_options,
    residual_thresholds,
    sequential_refused,
    unsaturated_segments,
)
from suspscan.diagnosis.evaluator import load_model
from suspscan.diagnosis.sequential import (
    HOLD_S,
    KINDS,
    SIZE_S,
    Calibration,
    SequentialResult,
    Templates,
    _runs,
    fault_templates,
    load_calibration,
    sequential_tests,
    verdict_calibration,
)
from suspscan.diagnosis.streamed_sequential import SequentialStream
from suspscan.diagnosis.streaming import JudgedPiece
from suspscan.model.observer import design_for_vehicle

SIZES = (1, 61, 997, None)  # None: each segment in one piece
MADE_SIZES = (997,)  # on the longer made logs (small pieces of minutes at 200 Hz take long; whole
# segments in one piece are tested on the fixtures and the long log)


def calibrations() -> tuple:
    """The verdict's and the committed thresholds, as ``corner._verdict`` runs them."""
    return verdict_calibration(), load_calibration()


@dataclass(frozen=True)
class Inputs:
    """What ``corner._verdict`` hands ``sequential_tests``."""

    judged: np.ndarray
    time_s: np.ndarray
    segments: list[tuple[int, int]]
    warmups: list[tuple[float, float]]
    templates: Templates
    sample_rate: float
    cals: tuple[Calibration, ...] = ()  # () for calibrations()

    def calibrations(self) -> tuple[Calibration, ...]:
        return self.cals or calibrations()

    def whole(self) -> list[list[SequentialResult]]:
        return sequential_tests(self.judged, self.time_s, self.segments, self.warmups, self.templates,
                                self.calibrations(), self.sample_rate)  # fmt: skip

    def pieces(self, size: int | None):
        for (start, stop), warmup in zip(self.segments, self.warmups, strict=True):
            step = size or max(1, stop - start)
            for a in range(start, stop, step):
                b = min(stop, a + step)
                yield JudgedPiece(a, self.time_s[a:b], self.judged[a:b], start, warmup, b == stop)

    def streamed(self, size: int | None) -> list[list[SequentialResult]]:
        stream = SequentialStream(self.templates, self.calibrations(), self.sample_rate)
        for piece in self.pieces(size):
            stream.add(piece)
        stream.add(None)
        return stream.results()


def package_inputs(rec: Recording, chosen: dict[str, str], vehicle: Vehicle) -> Inputs:
    """The judged residuals, segments and templates as ``corner.diagnose`` builds them."""
    signals = _condition(rec, chosen, vehicle, "auto", "auto", ("auto", "auto"))
    evaluator = load_model()
    res = _residuals(signals, vehicle, evaluator)
    thresholds = residual_thresholds(sequential_refused(res.fio, evaluator) is None)
    judged = _judge(evaluator, res, signals, DEFAULT_RULE, thresholds)
    fp = res.feature_pipeline
    segments, warmups = unsaturated_segments(signals, res.warmups, fp.settle_s)
    templates = fault_templates(res.fio, fp, signals.sample_rate)
    return Inputs(judged.judged, signals.time_s, segments, warmups, templates, signals.sample_rate)


def assert_same(streamed: list[list[SequentialResult]], whole: list[list[SequentialResult]]) -> None:
    assert len(streamed) == len(whole)
    for ours, theirs in zip(streamed, whole, strict=True):
        assert [r.sensor for r in ours] == [r.sensor for r in theirs]
        for a, b in zip(ours, theirs, strict=True):
            assert a.time_s.dtype == b.time_s.dtype and np.array_equal(a.time_s, b.time_s)
            assert a.statistic.keys() == b.statistic.keys()
            for kind in b.statistic:
                x, y = a.statistic[kind], b.statistic[kind]
                assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True), kind
            assert a.flags.dtype == b.flags.dtype and np.array_equal(a.flags, b.flags)
            assert a.alarms == b.alarms


def decided_lengths(inputs: Inputs) -> list[int]:
    """Each segment's decided samples at the test's rate (the longer warm-up's)."""
    q = max(1, int(round(inputs.sample_rate / inputs.templates.rate_hz)))
    return [len(range(a + int(round(max(w) * inputs.sample_rate)), b, q))
            for (a, b), w in zip(inputs.segments, inputs.warmups, strict=True)]  # fmt: skip


@pytest.mark.parametrize(("log", "corner"), fixture_corners(), ids=lambda c: getattr(c, "name", c))
def test_every_fixture_streams_to_the_whole_logs_test(log, corner):
    vehicle = corner_vehicle(config_of(log), corner)
    rec, chosen, _ = _read(log, vehicle, None, None, None, read_options(log, vehicle, "auto", None, None), None)
    inputs = package_inputs(rec, chosen, vehicle)
    whole = inputs.whole()
    for size in SIZES:
        assert_same(inputs.streamed(size), whole)


# Made logs, 1 kHz rig drives of ctms_bus (the design the committed thresholds hold for):
# (faults, duration [s], gaps cut out of both channels [s]).
MADE = {
    "step": (["unsprung:bias:0.5@150"], 200.0, ()),
    "ramp": (["sprung:drift:0.02@100"], 200.0, ()),
    "two alarms": (["sprung:bias:0.5@130-150", "sprung:bias:0.5@175"], 200.0, ()),
    "near a segment end": (["unsprung:bias:0.5@150"], 200.0, ((154.5, 155.5),)),
    "several segments": (
        ["sprung:bias:0.5@30", "sprung:bias:-0.5@75", "unsprung:bias:0.5@200"],
        260.0,
        ((40.0, 41.0), (170.0, 171.0)),
    ),
}


def _cut(rec: Recording, gaps: tuple[tuple[float, float], ...]) -> Recording:
    """The recording without its messages within ``gaps`` [s from its first message]."""
    channels = {}
    for sel, ch in rec.channels.items():
        t = (ch.log_ns - rec.first_ns) / 1e9
        keep = np.ones(len(t), dtype=bool)
        for a, b in gaps:
            keep &= ~((t > a) & (t < b))
        header = None if ch.header_ns is None else ch.header_ns[keep]
        channels[sel] = replace(ch, log_ns=ch.log_ns[keep], values=ch.values[keep], header_ns=header)
    return replace(rec, channels=channels)


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    cache: dict[str, Inputs] = {}

    def inputs(name: str) -> Inputs:
        if name not in cache:
            faults, duration, gaps = MADE[name]
            out = tmp_path_factory.mktemp("made") / "run.csv"
            simulate("ctms_bus", "iso:B@60", out, duration=duration, rate=200.0, faults=faults, seed=11)
            vehicle = corner_vehicle("ctms_bus")
            rec, chosen, _ = _read(out, vehicle, None, None, None, read_options(out, vehicle, "auto", None, None), None)
            cache[name] = package_inputs(_cut(rec, gaps), chosen, vehicle)
        return cache[name]

    return inputs


@pytest.mark.slow
@pytest.mark.parametrize("name", list(MADE))
def test_made_logs_stream_to_the_whole_logs_test(name, made):
    inputs = made(name)
    whole = inputs.whole()
    for size in MADE_SIZES:
        assert_same(inputs.streamed(size), whole)


@pytest.mark.slow
def test_the_made_logs_raise_what_they_are_made_for(made):
    """Each made log raises its alarms (so that its equality tests the alarms), and the
    logs hold segments both shorter and longer than the stream's long_n."""
    long_n = SequentialStream(made("step").templates, calibrations(), made("step").sample_rate).long_n
    alarms = {name: [r.alarms for r in made(name).whole()[0]] for name in MADE}
    assert alarms["step"][1] and alarms["step"][1][0].kind == "step"
    assert alarms["ramp"][0] and alarms["ramp"][0][0].kind == "ramp"
    assert len(alarms["two alarms"][0]) >= 2
    near = made("near a segment end")
    ends = [near.time_s[b - 1] for _, b in near.segments]
    assert any(a.sized_s < a.alarm_s + SIZE_S - 0.01 and a.sized_s in ends for a in alarms["near a segment end"][1])
    several = made("several segments")
    assert len(several.segments) >= 3
    firsts = {int(np.searchsorted(several.time_s[[a for a, _ in several.segments]], a.alarm_s)) for s in
              alarms["several segments"] for a in s}  # fmt: skip
    assert len(firsts) >= 3, firsts  # alarms in three segments
    lengths = decided_lengths(several) + decided_lengths(made("step"))
    assert min(lengths) < long_n <= max(lengths)


def long_log(minutes: float, fs: float = 1000.0) -> Inputs:
    """A judged residual at ``fs`` [Hz]: noise low-passed at 0.5 Hz as the judged
    residual is, a bias of 0.4 m/s^2 on the body from 200 s and a drift of 0.01 m/s^2/s
    on the wheel from 400 s, with gaps (NaN) that cut it into three segments."""
    fio, _, _ = design_for_vehicle(corner_vehicle("ctms_bus"))
    dc = np.diag(fio.sensor_bias_dc_gain())
    pipeline = load_model().pipeline.for_design((dc[0], dc[1]), fio.eigenvalues)
    templates = fault_templates(fio, pipeline, fs)
    n = int(minutes * 60 * fs)
    t = np.arange(n) / fs
    sos = scipy.signal.butter(2, 0.5, fs=fs, output="sos")
    x = scipy.signal.sosfilt(sos, np.random.default_rng(5).standard_normal((n, 2)), axis=0)
    x *= 0.02 / x[int(10 * fs) :].std(axis=0)
    x[t >= 200, 0] += 0.4
    x[t >= 400, 1] += 0.01 * (t[t >= 400] - 400)
    cuts = [(int(100 * fs), int(101 * fs)), (int(250.5 * fs), int(251 * fs))]
    segments, a = [], 0
    for c0, c1 in cuts + [(n, n)]:
        if c0 <= n and c0 > a:
            segments.append((a, min(c0, n)))
        a = c1
    for c0, c1 in cuts:
        x[c0:c1] = np.nan
    return Inputs(x, t, segments, [(1.0, 2.0)] * len(segments), templates, fs)


@pytest.mark.slow
def test_a_long_log_streams_to_the_whole_logs_test_in_bounded_memory():
    """Ten minutes at 1 kHz, and five: the stream's equality, and what it allocates
    (traced by tracemalloc, which sees numpy's arrays), the templates' spectra it makes
    at its start included: once its start is done, it holds no more at the end than its
    results; at its peak, beyond its results, less than 3/4 of the 10 min log's judged
    residuals (9.6 MB); and that excess does not grow from the 5 min log to the 10 min one."""
    beyond = {}
    for minutes in (5.0, 10.0):
        inputs = long_log(minutes)
        whole = inputs.whole()
        assert any(r.alarms for r in whole[0]) and len(inputs.segments) == 3
        assert max(decided_lengths(inputs)) > SequentialStream(inputs.templates, calibrations(), 1000.0).long_n
        tracemalloc.start()
        try:
            stream = SequentialStream(inputs.templates, calibrations(), inputs.sample_rate)
            started, _ = tracemalloc.get_traced_memory()
            for piece in inputs.pieces(997):
                stream.add(piece)
            stream.add(None)
            held, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        streamed = stream.results()
        assert_same(streamed, whole)
        kept = sum(a.nbytes for rs in streamed for r in rs for a in (r.time_s, r.flags, *r.statistic.values()))
        assert held - started <= kept, (held, started, kept)
        beyond[minutes] = (peak - kept, inputs.judged.nbytes)
    assert beyond[10.0][0] < beyond[10.0][1] * 3 / 4, beyond
    assert beyond[10.0][0] - beyond[5.0][0] < beyond[10.0][1] / 16, beyond


@pytest.mark.slow
def test_flickering_flags_stream_to_the_whole_logs_alarms():
    """Thresholds low enough that the flags come and go: runs merged within the hold and
    not, one gap of exactly the hold, many alarms, each fitted."""
    inputs = long_log(5.0)
    cal = load_calibration()
    low = replace(cal, threshold={s: {c: 0.05 for c in KINDS} for s in cal.threshold})
    inputs = replace(inputs, cals=(low, cal))
    whole = inputs.whole()
    hold = int(round(HOLD_S * inputs.templates.rate_hz))
    gaps = []
    for r in whole[0]:
        runs = _runs(r.flags)
        gaps += [b[0] - a[1] for a, b in zip(runs[:-1], runs[1:], strict=True)]
    assert hold in gaps and min(gaps) < hold < max(gaps), sorted(gaps)
    assert sum(len(r.alarms) for r in whole[0]) >= 10
    for size in (61, 997, None):
        assert_same(inputs.streamed(size), whole)


@pytest.mark.parametrize("fs", [120.0, 200.0])
def test_other_rates_stream_to_the_whole_logs_test(fs):
    """At 200 Hz (every 4th sample) and at 120 Hz (every 2nd: the test at 60 Hz, with
    its own window lengths and FFT blocks), on segments long and short."""
    inputs = long_log(5.0, fs)
    whole = inputs.whole()
    assert any(r.alarms for r in whole[0])
    long_n = SequentialStream(inputs.templates, calibrations(), fs).long_n
    assert min(decided_lengths(inputs)) < long_n < max(decided_lengths(inputs))
    for size in (1, 61, None):
        assert_same(inputs.streamed(size), whole)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["several segments"])
def test_alarms_only_keeps_the_whole_logs_alarms_and_no_series(name, made):
    """``series=False`` (what the streamed verdict runs): the same alarms, no 50 Hz arrays."""
    inputs = made(name)
    stream = SequentialStream(inputs.templates, inputs.calibrations(), inputs.sample_rate, series=False)
    for piece in inputs.pieces(997):
        stream.add(piece)
    stream.add(None)
    for ours, theirs in zip(stream.results(), inputs.whole(), strict=True):
        for a, b in zip(ours, theirs, strict=True):
            assert a.alarms == b.alarms and len(a.time_s) == len(a.flags) == 0
    assert any(r.alarms for r in inputs.whole()[0])
