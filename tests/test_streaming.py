"""The streamed conditioning (suspscan.diagnosis.streaming) equals the whole-log one,
array for array and warning for warning, on every fixture and on logs made to hit
each of its whole-log statistics."""

from __future__ import annotations

from dataclasses import replace
from itertools import chain

import numpy as np
import pytest
from streamed_logs import Sliced, assert_same_signals, config_of, fixture_corners

from suspscan.api import corner_vehicle
from suspscan.datatypes import Channel, Recording
from suspscan.diagnosis import streaming
from suspscan.diagnosis.conditioning import condition, sibling_axes
from suspscan.diagnosis.corner import (
    DEFAULT_RULE,
    _condition,
    _judge_residuals,
    _read,
    _residuals,
    bridge_s,
    read_options,
)
from suspscan.diagnosis.evaluator import load_model
from suspscan.diagnosis.streaming import (
    NotStreamableError,
    ResidualStream,
    StreamedConditioning,
    condition_streamed,
    judge_streamed,
)
from suspscan.model.observer import design_for_vehicle

T0 = 1_700_000_000_000_000_000
G = 9.80665


@pytest.mark.parametrize(("log", "corner"), fixture_corners(), ids=lambda c: getattr(c, "name", c))
def test_every_fixture_streams_to_the_whole_logs_signals(log, corner):
    vehicle = corner_vehicle(config_of(log), corner)
    options = read_options(log, vehicle, "auto", None, None)
    rec, chosen, _ = _read(log, vehicle, None, None, None, options, None)
    whole = _condition(rec, chosen, vehicle, "auto", "auto", ("auto", "auto"))
    axes = {}
    for sensor, sel in chosen.items():
        xy = sibling_axes(rec.channels[sel])
        if xy and all(a in rec.channels for a in xy):
            axes[sensor] = (xy[0], xy[1])
    for size in (997, 1 << 18):
        streamed = condition_streamed(
            Sliced(rec, size), chosen["sprung"], chosen["unsprung"], rec.first_ns,
            gravity=(vehicle.sprung_gravity, vehicle.unsprung_gravity),
            ranges=(vehicle.sprung_range, vehicle.unsprung_range), axes=axes, bridge_s=bridge_s(vehicle),
        )  # fmt: skip
        assert_same_signals(streamed, whole)


def _imu(sel: str, t_s: np.ndarray, x: np.ndarray, header_s: np.ndarray | None = None, frame: str = "base") -> Channel:
    ns = T0 + np.round(t_s * 1e9).astype(np.int64)
    header = None if header_s is None else T0 + np.round(header_s * 1e9).astype(np.int64)
    return Channel(sel, "sensor_msgs/msg/Imu", ns, np.asarray(x, dtype=float), header, frame)


def _recording(*channels: Channel) -> Recording:
    first = min(int(ch.log_ns.min()) for ch in channels)
    return Recording("made.mcap", "mcap", (), {ch.selector: ch for ch in channels}, first)


RNG = np.random.default_rng(7)
T = np.arange(0, 20, 0.001)
MOTION = 0.3 * np.sin(2 * np.pi * 1.3 * T) + 0.05 * RNG.standard_normal(len(T))


def _case(name: str) -> tuple[Recording, dict]:
    """A log made to hit one of the whole-log statistics, and condition()'s options."""
    s, u = "/body/imu.linear_acceleration.z", "/wheel/imu.linear_acceleration.z"
    body, wheel = G + MOTION, G + 3 * MOTION
    options: dict = {}
    t = T
    if name == "header clock":  # header stamps with receive jitter
        jitter = 1e-4 * RNG.random(len(T))
        return _recording(_imu(s, T + jitter, body, T), _imu(u, T + jitter, wheel, T)), options
    if name == "header mostly zero":
        stamped = _imu(s, T, body, T)
        zeros = replace(stamped, header_ns=np.where(T < 15, 0, stamped.header_ns))
        return _recording(zeros, _imu(u, T, wheel, T)), options
    if name == "header clock since boot":
        return _recording(_imu(s, T, body, T + 1234.5), _imu(u, T, wheel, T - 300.25)), options
    if name == "nan, duplicates, gaps, bridged":
        body = body.copy()
        body[[100, 5000, 5001]] = np.nan
        t = T.copy()
        t[2000:2003] = t[1999]  # repeated stamps
        keep = (T < 7.0) | (T > 7.5)  # a long gap
        keep &= ~((T > 11.0) & (T < 11.006))  # a short one, bridged at 10 ms
        options["bridge_s"] = 0.010
        return _recording(_imu(s, t[keep], body[keep]), _imu(u, T, wheel)), options
    if name == "clipped, quantised":
        q = 0.125
        body = np.round(np.clip(G + 8 * MOTION, -19.6, 19.6) / q) * q
        wheel = np.round((G + 40 * MOTION) / q) * q
        options["ranges"] = (19.6, 19.6)
        return _recording(_imu(s, T, body), _imu(u, T, np.clip(wheel, -19.6, 19.6))), options
    if name == "fine quantum, many distinct steps":  # the third read decides the quantum (with a small table)
        q = 1e-3
        options["ranges"] = (19.6, 19.6)
        return _recording(_imu(s, T, np.round(body / q) * q), _imu(u, T, np.round(wheel / q) * q)), options
    if name == "down axis, tail off":
        body = np.where(T < 15, -G + MOTION, MOTION)
        return _recording(_imu(s, T, body, frame="body_ned"), _imu(u, T, -wheel)), options
    if name == "tilted imu":
        tilt = np.radians(3.0)
        z, x = body * np.cos(tilt), body * np.sin(tilt)
        chans = [_imu(s, T, z), _imu(s.replace(".z", ".x"), T, x), _imu(s.replace(".z", ".y"), T, 0 * x),
                 _imu(u, T, wheel)]  # fmt: skip
        options["axes"] = {"sprung": (s.replace(".z", ".x"), s.replace(".z", ".y"))}
        return _recording(*chans), options
    if name == "two rates":
        slow = T[::10]
        return _recording(_imu(s, slow, body[::10]), _imu(u, T + 3e-4, wheel)), options
    if name == "short":
        return _recording(_imu(s, T[:1500], body[:1500]), _imu(u, T[:1500], wheel[:1500])), options
    raise KeyError(name)


CASES = ["header clock", "header mostly zero", "header clock since boot", "nan, duplicates, gaps, bridged",
         "clipped, quantised", "fine quantum, many distinct steps", "down axis, tail off", "tilted imu", "two rates",
         "short"]  # fmt: skip


@pytest.mark.parametrize("name", CASES)
@pytest.mark.parametrize("size", [61, 997, 1 << 18])
def test_made_logs_stream_to_the_whole_logs_signals(name, size, monkeypatch):
    if name == "fine quantum, many distinct steps":
        monkeypatch.setattr(streaming, "SMALLEST_KEPT", 64)  # the table of steps overflows
    rec, options = _case(name)
    s = next(sel for sel in rec.channels if sel.startswith("/body") and sel.endswith(".z"))
    u = next(sel for sel in rec.channels if sel.startswith("/wheel"))
    axes = options.pop("axes", None)
    whole_axes = None if axes is None else {k: tuple(rec.channels[a] for a in v) for k, v in axes.items()}
    whole = condition(rec.channels[s], rec.channels[u], rec.first_ns, axes=whole_axes, **options)
    source = Sliced(rec, size)
    streamed = condition_streamed(source, s, u, rec.first_ns, axes=axes, **options)
    assert_same_signals(streamed, whole)
    # The survey, the pass, and a second survey for a clock since boot or a third read for a quantum.
    # (a clock since boot at -1234.5 s, on a rounding edge of its warning's whole seconds, costs one more).
    assert source.reads == {"header clock since boot": 4, "fine quantum, many distinct steps": 3}.get(name, 2)


def test_the_cases_reach_what_they_are_made_for():
    """Each made log takes the path it names (else the test above proves little)."""

    def warnings(name):
        rec, options = _case(name)
        s = next(sel for sel in rec.channels if sel.startswith("/body") and sel.endswith(".z"))
        u = next(sel for sel in rec.channels if sel.startswith("/wheel"))
        axes = options.pop("axes", None)
        axes = None if axes is None else {k: tuple(rec.channels[a] for a in v) for k, v in axes.items()}
        return condition(rec.channels[s], rec.channels[u], rec.first_ns, axes=axes, **options)

    assert warnings("header clock").time_source == "header"
    assert any("mostly zero" in w for w in warnings("header mostly zero").warnings)
    assert sum("off the log clock" in w for w in warnings("header clock since boot").warnings) == 2
    text = " ".join(warnings("nan, duplicates, gaps, bridged").warnings)
    for part in ("NaN", "duplicate", "bridged", "gaps in the data"):
        assert part in text
    sig = warnings("clipped, quantised")
    assert sig.quanta[0] == 0.125 and sig.clipped.any()
    assert warnings("fine quantum, many distinct steps").quanta[0] == pytest.approx(1e-3)
    text = " ".join(warnings("down axis, tail off").warnings)
    assert "points down" in text and "last 2 s" in text
    assert any("mount tilt" in w for w in warnings("tilted imu").warnings)
    assert any("resampled" in w for w in warnings("two rates").warnings)


def test_stamps_that_go_backwards_are_not_streamed():
    t = T.copy()
    t[[3000, 3001]] = t[[3001, 3000]]
    rec = _recording(_imu("/body/imu.linear_acceleration.z", t, G + MOTION),
                     _imu("/wheel/imu.linear_acceleration.z", T, G + MOTION))  # fmt: skip
    with pytest.raises(NotStreamableError, match="backwards"):
        condition_streamed(Sliced(rec, 997), *rec.channels, rec.first_ns)


def _residuals_streamed(source, s, u, first_ns, vehicle, **options):
    """The streamed conditioning through the streamed residual stage, gathered."""
    fio, _, _ = design_for_vehicle(vehicle)
    dc = np.diag(fio.sensor_bias_dc_gain())
    pipeline = load_model().pipeline.for_design((dc[0], dc[1]), fio.eigenvalues)
    stream = StreamedConditioning(source, s, u, first_ns, **options)
    residual = ResidualStream(fio, pipeline, stream.sample_rate)
    blocks = [b for piece in chain(stream.pieces(), [None]) for b in residual.add(piece)]
    starts = [b.start for b in blocks]
    assert starts == sorted(starts) and starts[0] == 0
    r = np.concatenate([b.residuals for b in blocks])
    low = np.concatenate([b.lowpassed for b in blocks])
    return r, low, residual.warmups


def _same_residuals(streamed, whole) -> None:
    r, low, warmups = streamed
    assert np.array_equal(r, whole.residuals, equal_nan=True)
    assert np.array_equal(low, whole.lowpassed, equal_nan=True)
    assert warmups == whole.warmups


@pytest.mark.parametrize(("log", "corner"), fixture_corners()[:6], ids=lambda c: getattr(c, "name", c))
def test_fixtures_stream_to_the_whole_logs_residuals(log, corner):
    vehicle = corner_vehicle(config_of(log), corner)
    options = read_options(log, vehicle, "auto", None, None)
    rec, chosen, _ = _read(log, vehicle, None, None, None, options, None)
    whole = _residuals(_condition(rec, chosen, vehicle, "auto", "auto", ("auto", "auto")), vehicle, load_model())
    streamed = _residuals_streamed(
        Sliced(rec, 997), chosen["sprung"], chosen["unsprung"], rec.first_ns, vehicle,
        gravity=(vehicle.sprung_gravity, vehicle.unsprung_gravity),
        ranges=(vehicle.sprung_range, vehicle.unsprung_range), bridge_s=bridge_s(vehicle),
    )  # fmt: skip
    _same_residuals(streamed, whole)


def test_a_long_log_with_gaps_streams_to_the_whole_logs_residuals():
    """Ten minutes at 1 kHz: segments longer than the observer's run block (2^18
    samples), a gap inside a block, a segment shorter than the start fit's head."""
    t = np.arange(0, 600, 0.001)
    rng = np.random.default_rng(3)
    body = G + 0.4 * np.sin(2 * np.pi * 1.1 * t) + 0.05 * rng.standard_normal(len(t))
    wheel = G + 2.0 * np.sin(2 * np.pi * 11 * t) + 0.3 * rng.standard_normal(len(t))
    keep = ~((t > 300) & (t < 301)) & ~((t > 590) & (t < 590.5)) & ~((t > 595) & (t < 595.5))
    rec = _recording(_imu("/body/imu.linear_acceleration.z", t[keep], body[keep]),
                     _imu("/wheel/imu.linear_acceleration.z", t, wheel))  # fmt: skip
    vehicle = corner_vehicle("genesis_coupe")
    s, u = rec.channels
    whole_signals = condition(rec.channels[s], rec.channels[u], rec.first_ns)
    assert len(whole_signals.segments) == 4 and whole_signals.segments[0][1] > (1 << 18)
    whole = _residuals(whole_signals, vehicle, load_model())
    for size in (4099, 1 << 17):
        _same_residuals(_residuals_streamed(Sliced(rec, size), s, u, rec.first_ns, vehicle), whole)


def _judged_streamed(source, s, u, first_ns, vehicle, **options):
    """The streamed judge stage, with its last pass's blocks gathered into whole arrays."""
    fio, _, _ = design_for_vehicle(vehicle)
    dc = np.diag(fio.sensor_bias_dc_gain())
    evaluator = load_model()
    pipeline = evaluator.pipeline.for_design((dc[0], dc[1]), fio.eigenvalues)
    stream = StreamedConditioning(source, s, u, first_ns, **options)
    passes: dict[int, list] = {}

    class Gather:
        def __init__(self, number):
            self.blocks = passes.setdefault(number, [])

        def signals(self, piece):
            pass

        def residuals(self, pieces):
            pass

        def judged(self, blocks):
            self.blocks.extend(blocks)

    result = judge_streamed(stream, fio, pipeline, evaluator, DEFAULT_RULE, observe=Gather)
    judged = np.full((stream.n, 2), np.nan)
    levels = np.zeros((stream.n, 2), dtype=bool)
    for b in passes[max(passes)]:
        judged[b.judged.start : b.judged.start + len(b.levels)] = b.judged.judged
        levels[b.judged.start : b.judged.start + len(b.levels)] = b.levels
    return result, judged, levels, len(passes)


def _same_judged(streamed, whole) -> None:
    result, judged, levels, _ = streamed
    features, decisions, indicators, series, whole_levels = whole
    for name in ("time_s", "mean", "std", "valid"):
        assert np.array_equal(getattr(result.features, name), getattr(features, name)), name
    assert np.array_equal(result.decisions, decisions)
    assert np.array_equal(result.indicators, indicators)
    assert np.array_equal(judged, series, equal_nan=True)
    assert np.array_equal(levels, whole_levels)


def _whole_judged(signals, vehicle):
    res = _residuals(signals, vehicle, load_model())
    return _judge_residuals(load_model(), res.feature_pipeline, res.residuals, signals, res.warmups, DEFAULT_RULE,
                            res.lowpassed)  # fmt: skip


@pytest.mark.parametrize(("log", "corner"), fixture_corners(), ids=lambda c: getattr(c, "name", c))
def test_fixtures_stream_to_the_whole_logs_judge_stage(log, corner):
    vehicle = corner_vehicle(config_of(log), corner)
    options = read_options(log, vehicle, "auto", None, None)
    rec, chosen, _ = _read(log, vehicle, None, None, None, options, None)
    whole = _whole_judged(_condition(rec, chosen, vehicle, "auto", "auto", ("auto", "auto")), vehicle)
    streamed = _judged_streamed(
        Sliced(rec, 997), chosen["sprung"], chosen["unsprung"], rec.first_ns, vehicle,
        gravity=(vehicle.sprung_gravity, vehicle.unsprung_gravity),
        ranges=(vehicle.sprung_range, vehicle.unsprung_range), bridge_s=bridge_s(vehicle),
    )  # fmt: skip
    _same_judged(streamed, whole)


def test_a_long_log_with_a_bias_clipping_and_gaps_streams_to_the_whole_logs_judge_stage():
    """Ten minutes at 1 kHz, a body bias from 200 s (the latch), wheel readings
    clipped at the sensor's range for 3-40 ms at a time (saturation, the windows it
    touches), and gaps; judged in blocks of several sizes."""
    t = np.arange(0, 600, 0.001)
    rng = np.random.default_rng(5)
    body = G + 0.4 * np.sin(2 * np.pi * 1.1 * t) + 0.05 * rng.standard_normal(len(t)) + np.where(t > 200, 0.5, 0)
    wheel = G + 2.0 * np.sin(2 * np.pi * 11 * t) + 0.3 * rng.standard_normal(len(t))
    for at, samples in ((100_000, 40), (262_140, 10), (262_300, 3), (400_050, 5), (400_500, 4), (450_000, 25)):
        wheel[at : at + samples] = 30.0  # 5 samples (5 ms) and more saturate
    keep = ~((t > 300) & (t < 301)) & ~((t > 590) & (t < 590.5))
    rec = _recording(_imu("/body/imu.linear_acceleration.z", t[keep], body[keep]),
                     _imu("/wheel/imu.linear_acceleration.z", t, wheel))  # fmt: skip
    vehicle = corner_vehicle("genesis_coupe")
    s, u = rec.channels
    ranges = (19.6, 19.6)
    signals = condition(rec.channels[s], rec.channels[u], rec.first_ns, ranges=ranges)
    assert signals.clipped.any() and len(signals.segments) == 3
    whole = _whole_judged(signals, vehicle)
    for size in (4099, 1 << 17):
        streamed = _judged_streamed(Sliced(rec, size), s, u, rec.first_ns, vehicle, ranges=ranges)
        assert streamed[0].since_s[0] is not None and streamed[3] >= 2  # the bias latched
        _same_judged(streamed, whole)
