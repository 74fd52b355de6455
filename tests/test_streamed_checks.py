"""The streamed detectors (suspscan.diagnosis.streamed_checks) equal the whole-log ones
exactly, on every fixture and on logs made to hit each one's special cases, fed in
pieces of several sizes."""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from itertools import chain, cycle
from pathlib import Path

import numpy as np
import pytest
from streamed_logs import Sliced, config_of, fixture_corners

from suspscan.api import corner_vehicle
from suspscan.diagnosis import streamed_checks as sc
from suspscan.diagnosis.baselines import limit_check
from suspscan.diagnosis.conditioning import Signals, _segments
from suspscan.diagnosis.corner import _condition, _read, bridge_s, read_options
from suspscan.diagnosis.detectors import (
    NoiseReading,
    flat_line_flags,
    flat_line_notes,
    hold_flags,
    judged_runs,
    noise_reading,
    rate_of_change,
    rate_of_change_flags,
    spike_flags,
)
from suspscan.diagnosis.streaming import SignalsPiece, StreamedConditioning

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"
G = 9.80665
RANGES = (19.6133, 490.3325)


# -- the fixtures ---------------------------------------------------------------------


@functools.cache
def fixture_case(log: Path, corner: str):
    vehicle = corner_vehicle(config_of(log), corner)
    options = read_options(log, vehicle, "auto", None, None)
    rec, chosen, _ = _read(log, vehicle, None, None, None, options, None)
    signals = _condition(rec, chosen, vehicle, "auto", "auto", ("auto", "auto"))
    return rec, chosen, vehicle, signals


# -- feeding a stream -------------------------------------------------------------------


def pieces(signals: Signals, sizes: list[int]) -> Iterator[SignalsPiece]:
    """The whole-log signals cut into pieces of the sizes given, in turn."""
    a, n = 0, len(signals.time_s)
    for size in cycle(sizes):
        if a >= n:
            return
        b = min(n, a + size)
        yield SignalsPiece(a, signals.time_s[a:b], signals.accel[a:b], signals.valid[a:b], signals.clipped[a:b],
                           signals.over_range[a:b])  # fmt: skip
        a = b


def gathered(stream, blocks: Iterator[SignalsPiece], n: int) -> np.ndarray:
    """Every block a stream gives over a log, checked to follow on from each other and
    to cover the grid, concatenated."""
    out = [b for piece in chain(blocks, [None]) for b in stream.add(piece)]
    at = 0
    for b in out:
        assert b.start == at, (b.start, at)
        at += len(b.flags)
    assert at == n
    return np.concatenate([b.flags for b in out])


SIZES = {"61": [61], "997": [997], "whole": [1 << 40], "odd": [1, 2, 3, 250, 7, 1000, 13]}


def batch_limits(signals: Signals) -> np.ndarray:
    checks = limit_check(signals, RANGES)
    return np.stack([np.column_stack([getattr(c, f) for c in checks]) for f in sc.LIMIT_FIELDS], axis=1)


DETECTORS: dict[str, tuple[Callable[[Signals], object], Callable[[Signals], np.ndarray]]] = {
    "limit_check": (lambda s: sc.LimitCheckStream(s.sample_rate, s.quanta, RANGES), batch_limits),
    "spikes": (lambda s: sc.SpikeStream(s.sample_rate, s.quanta), spike_flags),
    "rate_statistic": (lambda s: sc.RateOfChangeStatisticStream(s.sample_rate, s.quanta), rate_of_change),
    "rate_of_change": (
        lambda s: sc.RateOfChangeStream(s.sample_rate, s.quanta),
        lambda s: rate_of_change_flags(rate_of_change(s)),
    ),
    "dropout": (lambda s: sc.HoldStream(s.sample_rate, s.quanta), lambda s: hold_flags(s, judged_runs(s))),
    "flat_line": (
        lambda s: sc.FlatLineStream(s.sample_rate, s.quanta),
        lambda s: flat_line_flags(s, limit_check(s, RANGES), judged_runs(s)),
    ),
}


def assert_streams_equal(signals: Signals, detector: str, sizes: list[int]) -> np.ndarray:
    make, batch = DETECTORS[detector]
    whole = batch(signals)
    stream = make(signals)
    streamed = gathered(stream, pieces(signals, sizes), len(signals.time_s))
    assert streamed.dtype == whole.dtype and streamed.shape == whole.shape
    assert np.array_equal(streamed, whole), np.argwhere(streamed != whole)[:10]
    if detector == "flat_line":
        assert stream.notes() == flat_line_notes(signals, judged_runs(signals))
    return whole


@pytest.mark.parametrize("detector", list(DETECTORS))
@pytest.mark.parametrize(("log", "corner"), fixture_corners(), ids=lambda c: getattr(c, "name", c))
def test_every_fixture_streams_to_the_whole_logs_flags(log, corner, detector):
    signals = fixture_case(log, corner)[3]
    for sizes in SIZES.values():
        assert_streams_equal(signals, detector, sizes)


@pytest.mark.parametrize("detector", list(DETECTORS))
def test_the_streamed_conditioning_feeds_the_streamed_detectors(detector):
    """From the log's slices through StreamedConditioning's blocks, as the streamed
    analysis will run it."""
    log, corner = next((log, c) for log, c in fixture_corners() if log.name == "fig07_sine_bias.mcap")
    rec, chosen, vehicle, signals = fixture_case(log, corner)
    stream = StreamedConditioning(
        Sliced(rec, 997), chosen["sprung"], chosen["unsprung"], rec.first_ns,
        gravity=(vehicle.sprung_gravity, vehicle.unsprung_gravity),
        ranges=(vehicle.sprung_range, vehicle.unsprung_range), bridge_s=bridge_s(vehicle),
    )  # fmt: skip
    assert stream.quanta == signals.quanta and stream.n == len(signals.time_s)
    make, batch = DETECTORS[detector]
    assert np.array_equal(gathered(make(signals), stream.pieces(), stream.n), batch(signals))


def test_the_streamed_conditioning_feeds_the_streamed_noise_test():
    log, corner = next((log, c) for log, c in fixture_corners() if log.name == "fig17_sine_unsprung_noise.mcap")
    rec, chosen, vehicle, signals = fixture_case(log, corner)
    stream = StreamedConditioning(
        Sliced(rec, 997), chosen["sprung"], chosen["unsprung"], rec.first_ns,
        gravity=(vehicle.sprung_gravity, vehicle.unsprung_gravity),
        ranges=(vehicle.sprung_range, vehicle.unsprung_range), bridge_s=bridge_s(vehicle),
    )  # fmt: skip
    hop = vehicle.natural_frequencies_hz()[1]
    noise = sc.NoiseStream(stream.sample_rate, stream.quanta, hop)
    for piece in chain(stream.pieces(), [None]):
        noise.add(piece)
    whole = noise_reading(signals, hop, (0.05, 0.5))
    assert_same_noise(noise.reading((0.05, 0.5)), whole)
    assert len(whole.estimate.time_s) > 10


# -- made logs --------------------------------------------------------------------------


def _signals(accel: np.ndarray, fs: float, invalid: np.ndarray | None = None, quanta=(None, None),
             clipped: np.ndarray | None = None, over: np.ndarray | None = None) -> Signals:  # fmt: skip
    """Signals as conditioning gives them: NaN, unclipped and in no segment where invalid."""
    n = len(accel)
    valid = np.ones(n, dtype=bool) if invalid is None else ~invalid
    accel = accel.copy()
    accel[~valid] = np.nan
    clipped = np.zeros((n, 2), dtype=bool) if clipped is None else clipped & valid[:, None]
    over = np.zeros((n, 2), dtype=bool) if over is None else over & valid[:, None]
    return Signals(np.arange(n) / fs, accel, valid, clipped, fs, _segments(valid), {}, [], "log", {}, over, quanta)


def _motion(n: int, fs: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    body = 0.6 * np.sin(2 * np.pi * 1.2 * t) + 0.02 * rng.standard_normal(n)
    wheel = 3.0 * np.sin(2 * np.pi * 11.0 * t) + 0.3 * rng.standard_normal(n)
    return np.column_stack([body, wheel])


def _gaps_and_short_segments() -> Signals:
    """1 kHz, 40 s: gaps of several lengths, segments of 1, 2, 3, 5, 40 and 700
    samples, spikes on and beside the 1 s block edges, jumps, a stuck stretch over many
    blocks, clipping at the body's range and readings beyond the wheel's."""
    fs, n = 1000.0, 40_000
    x = _motion(n, fs, 1)
    invalid = np.zeros(n, dtype=bool)
    invalid[5000:5300] = True  # a gap
    for a, length in ((6000, 1), (6010, 2), (6020, 3), (6030, 5), (6040, 40), (6100, 700)):
        invalid[a - 3 : a] = True  # short segments between short gaps
        invalid[a + length : a + length + 3] = True
    invalid[-500:-499] = True  # a one-sample gap near the end
    seg = 7000  # the segment from here: spikes at its block edges, both channels
    for edge, off in zip(range(seg + 1000, seg + 6000, 1000), (-2, -1, 0, 1, 2), strict=True):
        x[edge + off] += (25.0, 80.0)
    x[[7000, 7001], 0] += 30.0  # at the segment's first two samples (never flagged)
    x[4997, 1] -= 90.0  # the third last sample before the gap
    x[4998, 0] += 30.0  # the second last (never flagged)
    x[12_400:12_410, 0] += 4.0  # a jump up and down
    x[13_500, 1] += 60.0
    x[15_000:23_000, 0] = x[15_000, 0]  # stuck for 8 s
    x[24_000:24_300, 1] = x[24_000, 1]  # a short flat line on the wheel
    x[33_000:33_050, 1] = x[33_000, 1]  # dropouts: one in the segment, one at its end
    x[39_460:39_500, 0] = x[39_460, 0]
    clipped = np.zeros((n, 2), dtype=bool)
    x[30_000:30_050, 0] = RANGES[0] - G
    clipped[30_000:30_050, 0] = True
    over = np.zeros((n, 2), dtype=bool)
    over[31_000:31_020, 1] = True
    clipped[5100:5110] = True  # in the gap: dropped by conditioning's & valid
    return _signals(x, fs, invalid, clipped=clipped, over=over)


def _can_like() -> Signals:
    """100 Hz, 0.125 m/s^2 quantum (a 10-bit IMU on CAN): natural repeats while the car
    is still, dropouts (a value held while the signal moves), a long stuck run and a
    spike at a block edge; a gap."""
    fs, n, q = 100.0, 12_000, 0.125
    x = _motion(n, fs, 2)
    x[2000:3500] *= 0.02  # still: the body sits on one level, the wheel flickers
    for a in (4000, 4321, 5555, 7010):  # dropouts of 5-15 samples
        x[a : a + 5 + a % 11] = x[a]
    x[8000:9800, 1] = x[8000, 1]  # stuck for 18 s
    x[7500:7510, 0], x[7510:7800, 0] = 5.0, -3.0  # a dropout sharing its step out with a flat line
    x[6100, 0] += 12.0
    x[6199:6201, 1] += 70.0
    x = np.round(x / q) * q
    invalid = np.zeros(n, dtype=bool)
    invalid[10_000:10_040] = True
    return _signals(x, fs, invalid, quanta=(q, q))


def _stuck_throughout() -> Signals:
    """A sensor stuck from its first sample to the last (one value over the whole
    segment, every block) beside a moving one, 200 Hz."""
    fs, n = 200.0, 9000
    x = _motion(n, fs, 3)
    x[:, 0] = 0.25
    return _signals(x, fs)


def _fine_dropouts() -> Signals:
    """1 kHz with a 1 mm/s^2 quantum under 20 mm/s^2 of noise: every second difference
    its own value, so a sample more or less beside a run moves its neighbour scales;
    dropouts of 20-60 samples, some sharing a step, and one held to the segment's end."""
    fs, n, q = 1000.0, 20_000, 0.001
    x = _motion(n, fs, 8)
    rng = np.random.default_rng(9)
    for a in np.sort(rng.choice(np.arange(100, n - 200, 137), 60, replace=False)):
        length = int(rng.integers(20, 60))
        x[a : a + length] = x[a] + (0.0 if a % 3 else 0.5)
    x[12_000:12_030, 0], x[12_030:12_070, 0] = 1.0, -1.0  # touching
    x[-40:, 1] = x[-40, 1]
    x = np.round(x / q) * q
    invalid = np.zeros(n, dtype=bool)
    invalid[9000:9100] = True
    return _signals(x, fs, invalid, quanta=(q, q))


MADE: dict[str, Callable[[], Signals]] = {
    "gaps and short segments": _gaps_and_short_segments,
    "can-like": _can_like,
    "stuck throughout": _stuck_throughout,
    "fine quantum, dropouts": _fine_dropouts,
}


@functools.cache
def made(name: str) -> Signals:
    return MADE[name]()


@pytest.mark.parametrize("sizes", list(SIZES), ids=str)
@pytest.mark.parametrize("detector", list(DETECTORS))
@pytest.mark.parametrize("name", list(MADE))
def test_made_logs_stream_to_the_whole_logs_flags(name, detector, sizes):
    assert_streams_equal(made(name), detector, SIZES[sizes])


def test_the_made_logs_trigger_each_detector():
    """Else the equality above proves little: each detector flags something, and at the
    special cases it was made for."""
    gaps, can = made("gaps and short segments"), made("can-like")
    assert len(gaps.segments) >= 9 and min(b - a for a, b in gaps.segments) == 1
    limits = batch_limits(gaps)
    for j, name in enumerate(sc.LIMIT_FIELDS):
        assert limits[:, j].any(), name
    assert limits[15_000:23_000, 1, 0].all() and limits[24_000:24_300, 1, 1].all()
    spikes = spike_flags(gaps)
    edges = [e + off for e, off in zip(range(8000, 13_000, 1000), (-2, -1, 0, 1, 2), strict=True)]
    assert spikes[edges].all() and not spikes[7000:7002].any()
    assert spikes[4997, 1] and not spikes[4998, 0]
    assert spike_flags(can)[6100, 0]
    jumps = rate_of_change_flags(rate_of_change(gaps))
    assert jumps[12_400, 0] and jumps[12_410, 0] and jumps[13_500:13_502, 1].all()
    assert rate_of_change_flags(rate_of_change(can)).any()
    dropouts = hold_flags(gaps, judged_runs(gaps))
    assert dropouts[33_000:33_050, 1].all() and dropouts[39_460:39_500, 0].all()
    assert not dropouts[30_000:30_050].any()  # clipped: the sensor holds its limit
    dropouts = hold_flags(can, judged_runs(can))
    assert dropouts[4000:4005].any(axis=0).all() and not dropouts[8000:9800].any()
    a, b, _ = judged_runs(can)[(0, 0, 10_000)]
    assert [7500, 7510] in np.column_stack([a, b + 1]).tolist() and [7510, 7800] in np.column_stack([a, b + 1]).tolist()
    flat = flat_line_flags(can, limit_check(can, RANGES), judged_runs(can))
    assert flat[8000:9800, 1].all()  # stuck while the wheel moves
    assert dropouts[7500:7510, 0].all() and flat[7510:7800, 0].all()  # the touching pair
    assert len(flat_line_notes(can, judged_runs(can))) == 2
    fine = made("fine quantum, dropouts")
    dropouts = hold_flags(fine, judged_runs(fine))
    assert dropouts.any(axis=0).all() and dropouts[12_000:12_070, 0].all() and dropouts[-40:, 1].all()
    assert batch_limits(can)[2000:3500, 1, 0].any() and not flat[2000:3500, 0].any()  # still, at the quantum
    stuck = batch_limits(made("stuck throughout"))
    assert stuck[:, 1, 0].all() and not stuck[:, 1, 1].any()


def test_a_sensor_stuck_for_an_hour_is_pending_state_not_samples():
    """An hour at 1 kHz with a coarse channel stuck on one value from 10 s to 10 s before the end:
    the streams' own memory (traced, the pieces being views of the whole log) stays
    that of a few pieces, not of the run, which comes out as one broadcast block; and
    every block equals the whole log's flags."""
    import tracemalloc

    fs, n, q = 1000.0, 3_600_000, 0.125
    x = np.round(_motion(n, fs, 4) * 8 / q) * q
    x[10_000 : n - 10_000, 0] = 3.0  # well off the signal at both ends
    signals = _signals(x, fs, quanta=(q, q))
    whole = {"dropout": hold_flags(signals, judged_runs(signals)),
             "flat_line": flat_line_flags(signals, limit_check(signals, RANGES), judged_runs(signals))}  # fmt: skip
    assert whole["flat_line"][10_000 : n - 10_000, 0].all()
    piece_size = 16_384
    for name, expected in whole.items():
        stream = DETECTORS[name][0](signals)
        tracemalloc.start()
        longest = at = 0
        for piece in chain(pieces(signals, [piece_size]), [None]):
            for block in stream.add(piece):
                assert block.start == at
                for a in range(0, len(block.flags), piece_size):  # compared in parts: no copy of the run
                    part = block.flags[a : a + piece_size]
                    assert np.array_equal(part, expected[at + a : at + a + len(part)]), name
                at += len(block.flags)
                longest = max(longest, len(block.flags))
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert at == n
        # 16 pieces' accel (4.2 MB; 2.9 MB measured for the flat line): the temporaries of a
        # piece, where holding the run's samples would take 29 MB.
        assert peak < 16 * piece_size * 2 * 8, (name, peak)
        if name == "flat_line":
            assert longest > n - 20_000 - 2 * piece_size  # the run given out in one block


# -- the noise test ---------------------------------------------------------------------


def streamed_noise(signals: Signals, wheel_hop_hz: float, sizes: list[int]) -> NoiseReading:
    stream = sc.NoiseStream(signals.sample_rate, signals.quanta, wheel_hop_hz)
    times = []
    for piece in chain(pieces(signals, sizes), [None]):
        times += [w.time_s for w in stream.add(piece)]
    if times:  # in order, each once
        t = np.concatenate(times)
        assert np.all(np.diff(t) > 0)
    return stream.reading((0.05, 0.5))


def assert_same_noise(streamed: NoiseReading, whole: NoiseReading) -> None:
    a, b = streamed.estimate, whole.estimate
    for name in ("time_s", "density", "road"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None and y is None) or np.array_equal(x, y, equal_nan=True), name
    assert np.array_equal(a.band_hz, b.band_hz, equal_nan=True) and a.whole_band == b.whole_band
    assert streamed.limits == whole.limits and streamed.scale == whole.scale


@pytest.mark.parametrize(("log", "corner"), fixture_corners(), ids=lambda c: getattr(c, "name", c))
def test_every_fixture_streams_to_the_whole_logs_noise_windows(log, corner):
    _, _, vehicle, signals = fixture_case(log, corner)
    hop = vehicle.natural_frequencies_hz()[1]
    whole = noise_reading(signals, hop, (0.05, 0.5))
    assert len(whole.estimate.time_s)
    for sizes in SIZES.values():
        assert_same_noise(streamed_noise(signals, hop, sizes), whole)


def _long_noisy() -> Signals:
    """200 Hz, 12 min: segments longer than a block of 4096 frames (5.5 min), a gap
    inside one, a segment just over 1 s and one just under, white noise on the body
    sensor from 4 min."""
    fs, n = 200.0, 144_000
    x = _motion(n, fs, 5)
    x[48_000:, 0] += 1.5 * np.random.default_rng(6).standard_normal(n - 48_000)  # 0.15 m/s^2/sqrt(Hz)
    invalid = np.zeros(n, dtype=bool)
    invalid[70_000:70_010] = True
    invalid[70_210:70_215] = True  # 200 samples between: just 1 s
    invalid[70_414:70_420] = True  # 199: under 1 s
    return _signals(x, fs, invalid)


def _frame_counts() -> Signals:
    """1 kHz (128-sample frames every 64 samples), white noise on both sensors, segments
    of 126 and 151 frames (8128 and 9728 samples): with blocks of 50 frames the
    whole-log spectrogram ends them with blocks of 26 and of 1 frame, and a block of one
    frame gives other bits, so another partition shows."""
    fs = 1000.0
    lengths = (8128, 9728, 30_000)
    n = sum(lengths) + 10 * len(lengths)
    x = _motion(n, fs, 10) + 0.05 * np.random.default_rng(11).standard_normal((n, 2))
    invalid = np.zeros(n, dtype=bool)
    at = 0
    for length in lengths:
        invalid[at + length : at + length + 10] = True
        at += length + 10
    return _signals(x, fs, invalid)


@pytest.mark.parametrize("blocks", [(4096, 512), (50, 3)], ids=["as set", "small blocks"])
@pytest.mark.parametrize("name", ["long noisy", "frame counts", *MADE])
def test_made_logs_stream_to_the_whole_logs_noise_windows(name, blocks, monkeypatch):
    """On made logs at 100 Hz (the whole band), 200 and 1000 Hz, with the frame and
    window blocks as set and small (more of the partitions the streamed test must keep)."""
    from suspscan.diagnosis import detectors

    monkeypatch.setattr(detectors, "NOISE_FRAME_BLOCK", blocks[0])
    monkeypatch.setattr(detectors, "NOISE_WINDOW_BLOCK", blocks[1])
    signals = {"long noisy": _long_noisy, "frame counts": _frame_counts}.get(name, lambda: made(name))()
    whole = noise_reading(signals, 12.0, (0.05, 0.5))
    for sizes in ([997], [1 << 40], [61, 4099, 30_011]):
        assert_same_noise(streamed_noise(signals, 12.0, sizes), whole)


def test_the_noise_cases_reach_what_they_are_made_for():
    signals = _long_noisy()
    reading = noise_reading(signals, 12.0, (0.05, 0.5))
    t = reading.estimate.time_s
    assert not reading.estimate.whole_band and len(signals.segments) == 4
    assert signals.segments[0][1] > 4096 * 16 + 32 and signals.segments[3][1] - signals.segments[3][0] > 4096 * 16
    assert (reading.estimate.density[:, 0] > reading.limit(0))[t > 250].mean() > 0.8  # 0.90 measured
    assert not (reading.estimate.density[:, 0] > reading.limit(0))[t < 230].any()
    assert noise_reading(made("can-like"), 12.0, (0.05, 0.5)).estimate.whole_band
    counts = _frame_counts()
    assert [b - a for a, b in counts.segments] == [8128, 9728, 30_000]
    assert [(b - a - 128) // 64 + 1 for a, b in counts.segments[:2]] == [126, 151]


def test_arange_values_are_numpys():
    """The streamed noise test computes the whole segment's window ends and frame
    centres from any index on; they must be np.arange's own values, bit for bit."""
    rng = np.random.default_rng(1)
    for _ in range(500):
        start, step = rng.uniform(-3, 3), rng.uniform(1e-3, 1)
        values = np.arange(start, start + step * rng.integers(1, 5000) + rng.uniform(0, step), step)
        assert np.array_equal(sc.arange_values(start, step, np.arange(len(values))), values)


def test_the_streamed_noise_tests_memory_does_not_grow_with_the_log():
    """Traced peak over 80 min at 200 Hz within 1.2 times that over 20 min (12.5 and
    13.6 MB measured): what grows is the window-rate results held behind a window of a
    rare frame count, not the samples or frames."""
    import tracemalloc

    peaks = []
    for minutes in (20, 80):
        n = int(200 * 60 * minutes)
        signals = _signals(_motion(n, 200.0, 7), 200.0)
        stream = sc.NoiseStream(200.0, signals.quanta, 12.0)
        tracemalloc.start()
        for piece in chain(pieces(signals, [65_536]), [None]):
            stream.add(piece)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        assert_same_noise(stream.reading((0.05, 0.5)), noise_reading(signals, 12.0, (0.05, 0.5)))
    assert peaks[1] < 1.2 * peaks[0], peaks


@pytest.mark.parametrize("sizes", [[61], [1, 2, 3, 250, 7, 1000, 13], [1 << 40]], ids=str)
@pytest.mark.parametrize("name", ["can-like", "fine quantum, dropouts"])
def test_each_run_reads_the_whole_logs_neighbours(name, sizes, monkeypatch):
    """Finer than the flags (which a sample more or less around a run seldom moves):
    each run's neighbour scales, repeats and edge steps, as the streamed judge reads
    them from its held context, equal the whole-log loop's on the whole segment."""
    from suspscan.diagnosis import detectors

    def reading(x, ordinary, curve, a, b, q, m):
        sides = (np.arange(max(0, a - m - 1), a - 1), np.arange(b + 1, min(len(x), b + 1 + m)))
        scale = detectors._neighbour_scale(x, ordinary, curve, sides, q, m)
        edges = (x[a] - x[a - 1] if a > 0 else None, x[b + 1] - x[b] if b + 1 < len(x) else None)
        return (*scale, min(b - a, m), *edges)

    signals = made(name)
    fs = signals.sample_rate
    m = detectors.hold_neighbours(fs)
    total = 0
    for k in range(2):
        for start, stop in signals.segments:
            x = signals.accel[start:stop, k]
            a, b = detectors.repeat_runs(x, max(detectors.HOLD_MIN_SAMPLES, int(np.ceil(detectors.HOLD_MIN_S * fs))))
            ordinary, curve = detectors.run_context(x, detectors.runs_mask(len(x), a, b + 1))
            whole = [reading(x, ordinary, curve, i, j, signals.quanta[k], m) for i, j in zip(a, b, strict=True)]
            streamed: list[tuple] = []

            def recorded(*args, out=streamed):
                out.append(reading(*args))
                return False, False, True

            monkeypatch.setattr(sc, "run_evidence", recorded)
            judge = sc._ChannelRuns(fs, signals.quanta[k], 0)
            judge.begin()
            sub = _signals(signals.accel[start:stop], fs, quanta=signals.quanta)
            for piece in pieces(sub, sizes):
                judge.feed(piece.accel[:, k], piece.clipped[:, k])
            judge.end()
            assert streamed == whole, (k, start)
            total += len(whole)
    assert total > 100


@pytest.mark.parametrize("blocks", [(4096, 512), (50, 3)], ids=["as set", "small blocks"])
@pytest.mark.parametrize("name", ["frame counts", "can-like", "gaps and short segments"])
def test_the_noise_stream_computes_the_whole_logs_frames_and_groups(name, blocks, monkeypatch):
    """Finer than the readings (a median seldom selects the one frame a partition
    changes): the stream's spectrogram blocks and its groups of windows are the
    whole-log test's, frame power for frame power and window for window."""
    from suspscan.diagnosis import detectors

    monkeypatch.setattr(detectors, "NOISE_FRAME_BLOCK", blocks[0])
    monkeypatch.setattr(detectors, "NOISE_WINDOW_BLOCK", blocks[1])
    spectrogram, windows = detectors.spectrogram, detectors.noise_windows
    calls: dict[str, list] = {"frames": [], "groups": []}

    def recorded_spectrogram(x, fs, frame):
        out = spectrogram(x, fs, frame)
        calls["frames"].append(out[2])
        return out

    def recorded_windows(p, *args):
        calls["groups"].append(p.tobytes())
        return windows(p, *args)

    monkeypatch.setattr(detectors, "spectrogram", recorded_spectrogram)
    monkeypatch.setattr(detectors, "noise_windows", recorded_windows)
    signals = _frame_counts() if name == "frame counts" else made(name)
    detectors.noise_density(signals, 12.0)
    whole = {key: list(value) for key, value in calls.items()}
    for sizes in ([997], [61, 4099, 30_011]):
        calls["frames"].clear()
        calls["groups"].clear()
        streamed_noise(signals, 12.0, sizes)
        # The whole log's spectrogram is one call a segment: its frames, in order.
        assert np.array_equal(np.concatenate(calls["frames"], axis=2), np.concatenate(whole["frames"], axis=2))
        assert sorted(calls["groups"]) == sorted(whole["groups"]) and len(whole["groups"]) > 3
