"""A review of the streamed conditioning, residual and judge stages
(suspscan.diagnosis.streaming): inputs on which they differ from the whole-log path
(``conditioning.condition``, ``corner._residuals``, ``corner._judge_residuals``), refuse
a log the whole path takes, or hold memory that grows with the log.

Each finding is a test marked ``xfail(strict=True)`` with its cause: it fails today,
and passes (so strict xfail turns red) once the streamed path is fixed, which is the
cue to drop the mark."""

from __future__ import annotations

import tracemalloc
from dataclasses import dataclass, replace
from itertools import chain

import numpy as np
import pytest
from streamed_logs import Sliced, assert_same_signals, cut

from suspscan.api import corner_vehicle
from suspscan.datatypes import Channel, Recording
from suspscan.diagnosis.conditioning import condition
from suspscan.diagnosis.corner import _residuals
from suspscan.diagnosis.evaluator import load_model
from suspscan.diagnosis.streaming import ResidualStream, StreamedConditioning, condition_streamed
from suspscan.errors import SuspscanError
from suspscan.model.observer import RUN_BLOCK

T0 = 1_700_000_000_000_000_000
G = 9.80665
BODY, WHEEL = "/body/imu.linear_acceleration.z", "/wheel/imu.linear_acceleration.z"


@dataclass
class TimeSliced:
    """A recording handed out in spans of ``span_ns`` of log time, every channel's
    samples of the span in each piece (as a chunked reader of a file in time order)."""

    rec: Recording
    span_ns: int

    @property
    def channels(self) -> dict[str, Channel]:
        return {s: cut(ch, slice(0, 0)) for s, ch in self.rec.channels.items()}

    def pieces(self):
        first = min(int(ch.log_ns[0]) for ch in self.rec.channels.values())
        last = max(int(ch.log_ns[-1]) for ch in self.rec.channels.values())
        for a in range(first, last + 1, self.span_ns):
            piece = {}
            for s, ch in self.rec.channels.items():
                i, j = np.searchsorted(ch.log_ns, [a, a + self.span_ns])
                piece[s] = cut(ch, slice(int(i), int(j)))
            yield piece


def _imu(sel: str, t_s: np.ndarray, x: np.ndarray, header_s: np.ndarray | None = None) -> Channel:
    ns = T0 + np.round(t_s * 1e9).astype(np.int64)
    header = None if header_s is None else T0 + np.round(header_s * 1e9).astype(np.int64)
    return Channel(sel, "sensor_msgs/msg/Imu", ns, np.asarray(x, dtype=float), header, "base")


def _recording(*channels: Channel) -> Recording:
    first = min(int(ch.log_ns.min()) for ch in channels)
    return Recording("made.mcap", "mcap", (), {ch.selector: ch for ch in channels}, first)


def _motion(t: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Body and wheel readings with gravity, as an Imu z axis gives them [m/s^2]."""
    rng = np.random.default_rng(seed)
    body = G + 0.3 * np.sin(2 * np.pi * 1.3 * t) + 0.05 * rng.standard_normal(len(t))
    wheel = G + 2.0 * np.sin(2 * np.pi * 11 * t) + 0.3 * rng.standard_normal(len(t))
    return body, wheel


def _both(rec: Recording, source, **options) -> None:
    """The whole-log conditioning of the recording's two channels, and the streamed one
    from ``source``: the streamed must not raise, and must equal the whole."""
    whole = condition(rec.channels[BODY], rec.channels[WHEEL], rec.first_ns, **options)
    assert_same_signals(condition_streamed(source, BODY, WHEEL, rec.first_ns, **options), whole)


# --- Different results ------------------------------------------------------------------


def test_a_segment_one_sample_longer_than_the_run_block_streams_to_the_whole_logs_residuals():
    t = np.arange(RUN_BLOCK + 1) * 1e-3
    body, wheel = _motion(t, 0)
    rec = _recording(_imu(BODY, t, body), _imu(WHEEL, t, wheel))
    signals = condition(rec.channels[BODY], rec.channels[WHEEL], rec.first_ns)
    assert signals.segments == [(0, RUN_BLOCK + 1)]
    whole = _residuals(signals, corner_vehicle("genesis_coupe"), load_model())
    stream = StreamedConditioning(Sliced(rec, RUN_BLOCK), BODY, WHEEL, rec.first_ns)
    residual = ResidualStream(whole.fio, whole.feature_pipeline, stream.sample_rate)
    blocks = [b for piece in chain(stream.pieces(), [None]) for b in residual.add(piece)]
    assert [len(b.residuals) for b in blocks if len(b.residuals)] == [RUN_BLOCK, 1]  # the observer's partition
    assert np.array_equal(np.concatenate([b.lowpassed for b in blocks]), whole.lowpassed)
    assert np.array_equal(np.concatenate([b.residuals for b in blocks]), whole.residuals)


# --- Refused: the survey's capped tables of distinct values -------------------------


def test_a_header_clock_that_drifts_for_18_min_streams():
    t = np.arange(1_100_000) * 1e-3  # 18 min at 1 kHz
    body, wheel = _motion(t, 1)
    header = t * (1 + 100e-6)  # the sensor's clock runs 100 ppm fast: 0.11 s over the log
    rec = _recording(_imu(BODY, t, body, header), _imu(WHEEL, t, wheel, header))
    _both(rec, Sliced(rec, 1 << 18))


@pytest.mark.slow
def test_receive_stamps_with_jitter_for_33_min_stream():
    t = np.arange(2_000_000) * 1e-3
    body, wheel = _motion(t, 2)
    late = t + 9e-4 * np.random.default_rng(3).random(len(t))  # never backwards: each step is over 0.1 ms
    rec = _recording(_imu(BODY, late, body), _imu(WHEEL, t, wheel))
    _both(rec, Sliced(rec, 1 << 18))


# --- Refused: a time base the whole path never reads ---------------------------------


def test_log_stamps_out_of_order_under_a_header_clock_stream():
    t = np.arange(0, 20, 0.001)
    body, wheel = _motion(t, 4)
    received = t.copy()
    received[[5000, 5001]] = received[[5001, 5000]]  # two messages received in the other order
    rec = _recording(_imu(BODY, received, body, t), _imu(WHEEL, t, wheel, t))
    whole = condition(rec.channels[BODY], rec.channels[WHEEL], rec.first_ns)
    assert whole.time_source == "header" and not any("backwards" in w for w in whole.warnings)
    _both(rec, Sliced(rec, 997))


def test_header_stamps_that_stop_midway_stream():
    t = np.arange(0, 20, 0.001)
    body, wheel = _motion(t, 5)
    stamped = _imu(BODY, t, body, t)
    stopped = replace(stamped, header_ns=np.where(t < 8, stamped.header_ns, 0))  # zero from 8 s on
    rec = _recording(stopped, _imu(WHEEL, t, wheel))
    whole = condition(rec.channels[BODY], rec.channels[WHEEL], rec.first_ns)
    assert any("mostly zero" in w for w in whole.warnings)
    _both(rec, Sliced(rec, 997))


def test_an_out_of_order_stamp_on_a_nan_sample_streams():
    t = np.arange(0, 20, 0.001)
    body, wheel = _motion(t, 6)
    stamps = t.copy()
    stamps[5000] = t[4000]  # a message with no reading and a stale stamp
    body[5000] = np.nan
    rec = _recording(_imu(BODY, stamps, body), _imu(WHEEL, t, wheel))
    _both(rec, Sliced(rec, 997))


@pytest.mark.xfail(
    strict=True,
    reason="_Steps keeps only the 4096 smallest steps above the running rounding 1e-9*max|x|; one corrupt "
    "sample (1e30) late in a float channel lifts that rounding above every kept step, the table runs empty "
    "and the log is refused ('smallest step was not kept'), where quantum() of the whole channel gives None",
)
def test_a_corrupt_sample_late_in_a_float_channel_streams():
    t = np.arange(0, 20, 0.001)
    body, wheel = _motion(t, 7)
    body[15_000] = 1e30  # after the table of steps filled
    rec = _recording(_imu(BODY, t, body), _imu(WHEEL, t, wheel))
    _both(rec, Sliced(rec, 4099))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the whole path's median of no header offsets
def test_a_stamped_channel_without_samples_raises_the_whole_paths_error():
    t = np.arange(0, 20, 0.001)
    body, _ = _motion(t, 9)
    empty = _imu(WHEEL, t[:0], t[:0], t[:0])
    rec = Recording("made.mcap", "mcap", (), {BODY: _imu(BODY, t, body, t), WHEEL: empty}, T0)
    with pytest.raises(SuspscanError, match="fewer than two usable samples"):
        condition(rec.channels[BODY], rec.channels[WHEEL], rec.first_ns)
    with pytest.raises(SuspscanError, match="fewer than two usable samples"):
        condition_streamed(Sliced(rec, 997), BODY, WHEEL, rec.first_ns)


# --- Memory that grows with the log ----------------------------------------------------


def _peak_bytes(rec: Recording, span_ns: int) -> int:
    """Peak traced memory [B] of the streamed conditioning's pass over ``rec`` in
    ``span_ns`` pieces, its blocks let go as they come (the survey is not counted)."""
    stream = StreamedConditioning(TimeSliced(rec, span_ns), BODY, WHEEL, rec.first_ns)
    tracemalloc.start()
    try:
        for _ in stream.pieces():
            pass
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def _one_channel_missing(layout: str, missing_s: float) -> Recording:
    """20 s of both channels, and ``missing_s`` of the wheel alone: after the body's
    end, before its start, or inside the body's stream (a drop-out)."""
    t = np.arange(0, 20 + missing_s, 0.001)
    body, wheel = _motion(t, 8)
    if layout == "ends earlier":
        keep = t < 20
    elif layout == "starts later":
        keep = t >= missing_s
    else:  # a long gap in the body's channel
        keep = (t < 10) | (t >= 10 + missing_s)
    return _recording(_imu(BODY, t[keep], body[keep]), _imu(WHEEL, t, wheel))


LONG_GAP = (
    "_Pass holds every cleaned sample of a channel until the grid passes it, and the grid waits for the other "
    "channel: while one channel drops out within the grid (a long gap), the other's buffer grows with the time "
    "(before the grid's start and after its end the samples it never needs are let go)"
)


@pytest.mark.parametrize(
    "layout",
    ["ends earlier", "starts later", pytest.param("long gap", marks=pytest.mark.xfail(strict=True, reason=LONG_GAP))],
)
def test_memory_does_not_grow_while_one_channel_is_missing(layout):
    second = 10**9  # pieces of 1 s of log time
    short = _peak_bytes(_one_channel_missing(layout, 30.0), second)
    long = _peak_bytes(_one_channel_missing(layout, 300.0), second)
    assert long < 2 * short, (short, long)


def _tilted_imu_with_zero_stamps(seconds: float, zero_share: float) -> tuple[Recording, dict]:
    """A tilted body Imu (x, y and z) whose header stamps are 0 over the first
    ``zero_share`` of the log (a driver before its clock is set), fewer than half, so
    the header clock is used; and a wheel channel."""
    t = np.arange(0, seconds, 0.001)
    body, wheel = _motion(t, 10)
    tilt = np.radians(3.0)
    z = _imu(BODY, t, body * np.cos(tilt), t)
    z = replace(z, header_ns=np.where(t < zero_share * seconds, 0, z.header_ns))
    x_sel, y_sel = BODY.replace(".z", ".x"), BODY.replace(".z", ".y")
    x = replace(z, selector=x_sel, values=body * np.sin(tilt))
    y = replace(z, selector=y_sel, values=0 * body)
    return _recording(z, x, y, _imu(WHEEL, t, wheel, t)), {"sprung": (x_sel, y_sel)}


@pytest.mark.xfail(
    strict=True,
    reason="_Vertical holds an Imu's raw pieces until a stamp lies GRAVITY_HEAD_S past its first one, to take the "
    "mount tilt from that head; stamps stuck at one value (header stamps of 0 at the start) never pass it, so "
    "every piece of that stretch is held (twice: in the survey and in the pass)",
)
def test_memory_does_not_grow_with_zero_header_stamps_at_a_tilted_imus_start():
    def peak(zero_share: float) -> int:
        rec, axes = _tilted_imu_with_zero_stamps(200.0, zero_share)
        tracemalloc.start()
        try:
            stream = StreamedConditioning(TimeSliced(rec, 10**9), BODY, WHEEL, rec.first_ns, axes=axes)
            for _ in stream.pieces():
                pass
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    rec, axes = _tilted_imu_with_zero_stamps(200.0, 0.3)
    whole_axes = {"sprung": tuple(rec.channels[a] for a in axes["sprung"])}
    whole = condition(rec.channels[BODY], rec.channels[WHEEL], rec.first_ns, axes=whole_axes)
    assert whole.time_source == "header" and any("mount tilt" in w for w in whole.warnings)
    stamped, stuck = peak(0.0), peak(0.3)  # 60 s of the 200 s with zero stamps
    assert stuck < 2 * stamped, (stamped, stuck)
