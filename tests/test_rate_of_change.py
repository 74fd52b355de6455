"""The verdict's rate-of-change test against a limit that follows the excitation (issue
27, item 3), and a CAN quantum's top step read as the sensor's range, not as a dropout."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from suspscan.config.vehicle import STANDARD_GRAVITY, load_vehicle
from suspscan.datatypes import Channel
from suspscan.diagnosis.baselines import limit_check
from suspscan.diagnosis.conditioning import CLIP_FRACTION, Signals, clip_level, condition
from suspscan.diagnosis.corner import diagnose
from suspscan.diagnosis.detectors import (
    RATE_OF_CHANGE_THRESHOLD,
    hold_flags,
    rate_excitation,
    rate_of_change,
    rate_of_change_flags,
)
from suspscan.diagnosis.evaluator import intervals_from_indicator
from suspscan.diagnosis.verdict import VERDICT_DETECTORS
from suspscan.simulation.effects import QuantisedSensor
from suspscan.simulation.faults import parse_fault
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.roads import parse_road

VEHICLE = load_vehicle("genesis_coupe")
RANGE = 2 * STANDARD_GRAVITY  # the body sensor's full scale [m/s^2]
Q = 0.125  # a CAN signal's quantum [m/s^2]


def _signals(x: np.ndarray, rate: float, quanta: tuple[float | None, float | None] = (None, None)) -> Signals:
    n = len(x)
    return Signals(np.arange(n) / rate, x, np.ones(n, bool), np.zeros((n, 2), bool), rate, [(0, n)], {}, quanta=quanta)


@pytest.mark.slow
@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_a_healthy_drive_with_the_mount_mode_on_a_rough_road_raises_no_jump(tmp_path, rate):
    """ISO E at 110 km/h with the body sensor's 40 Hz bracket mode: the fixed limit of the
    limit-checking baseline (100 full scales a second) is passed on the body, the verdict's
    test, whose limit follows the channel's own steps, stays quiet on both sensors."""
    log = tmp_path / "healthy.mcap"
    simulate_log(VEHICLE, parse_road("iso:E@110"), log, 20.0, rate, "passive", seed=21, effects=("mount",))
    d = diagnose(log, VEHICLE)
    v = d.verdict_input
    rule = VERDICT_DETECTORS["rate_of_change"].rule(v)
    fixed = intervals_from_indicator(v.sample_time_s, v.context.limit_checks[0].rate, rule)
    assert fixed, "the drive no longer raises the fixed limit: the test lost its case"
    assert d.intervals["rate_of_change"] == {"sprung": [], "unsprung": []}
    assert all("rate_of_change" not in d.verdicts[s].detected_by for s in ("sprung", "unsprung"))


@pytest.mark.slow
@pytest.mark.parametrize(("sensor", "road"), [("sprung", "iso:D@70"), ("unsprung", "iso:C@60")])
def test_spikes_are_still_found_as_jumps(tmp_path, sensor, road):
    """Spikes of 20 m/s^2 from 10 s at 1 kHz with the mount mode: each is a step far
    beyond the excitation around it, on the wheel too (whose full scale of 50 g the fixed
    limit never let a spike pass at this rate), and only on the sensor that has them. On
    ISO D at 70 km/h the wheel's own median step at 1 kHz is 2.4 m/s^2, and a 20 m/s^2
    spike, 8 of them, is left to the spike test."""
    log = tmp_path / "spikes.mcap"
    fault = parse_fault(f"{sensor}:spikes:20@10")
    simulate_log(VEHICLE, parse_road(road), log, 20.0, 1000.0, "passive", [fault], seed=22, effects=("mount",))
    d = diagnose(log, VEHICLE)
    other = "unsprung" if sensor == "sprung" else "sprung"
    spans = d.intervals["rate_of_change"][sensor]
    assert spans and spans[0][0] >= 10.0, spans
    assert d.intervals["rate_of_change"][other] == []
    assert d.verdicts[sensor].status == "fault"


def test_one_jump_does_not_raise_its_own_limit_and_a_transient_does():
    """White motion of 1 m/s^2 at 500 Hz: a single step of 20 m/s^2 stands above the
    threshold, since neither the block median nor the third largest step around it moves;
    a burst that moves 20 steps in a row raises the excitation with it."""
    rate = 500.0
    rng = np.random.default_rng(3)
    x = np.column_stack([rng.standard_normal(5000), rng.standard_normal(5000)])
    before = rate_excitation(_signals(x, rate))
    x[2000:, 0] += 20.0  # a jump in the level of the body channel
    burst = np.zeros(5000)
    burst[3000:3020] = 30.0 * np.sin(np.arange(20) * 2.0)
    x[:, 1] += burst
    s = _signals(x, rate)
    stat = rate_of_change(s)
    assert rate_excitation(s)[2000, 0] == pytest.approx(before[2000, 0], rel=0.05)
    assert stat[2000, 0] > RATE_OF_CHANGE_THRESHOLD  # 20 over a median step of about 1
    flags = rate_of_change_flags(stat)
    assert np.flatnonzero(flags[:, 0]).tolist() == [2000]
    assert not flags[3000:3021, 1].any()
    assert rate_of_change_flags(stat, threshold=stat[2000, 0] + 1.0).sum() == 0  # the caller's threshold


def test_a_still_channel_and_a_coarse_one_stay_finite():
    """A stuck (constant) channel and a quantised one flickering by one quantum: the floor
    keeps the statistic finite, and a one-quantum step is no jump."""
    rate = 100.0
    x = np.zeros((1000, 2))
    x[::2, 1] = Q
    stat = rate_of_change(_signals(x, rate, (None, Q)))
    assert np.isfinite(stat).all()
    assert not rate_of_change_flags(stat).any()


@pytest.mark.slow
def test_a_sensor_checked_alone_is_judged_for_jumps(tmp_path):
    """A rig of one body sensor (no wheel channel, so no observer): spikes from 10 s are
    found by the rate-of-change test, which works alone, and the healthy stretch is not."""
    from suspscan import api

    assert VERDICT_DETECTORS["rate_of_change"].alone
    text = (Path(api.__file__).parent / "config" / "vehicles" / "genesis_coupe.toml").read_text()
    config = tmp_path / "sprung_only.toml"
    config.write_text(text.replace("[sensors]", '[sensors]\nfitted = ["sprung"]', 1))
    log = tmp_path / "alone.csv"
    api.simulate(config, "iso:D@70", log, duration=20.0, rate=1000.0, faults=["sprung:spikes:20@10"],
                 effects=["mount"])  # fmt: skip
    cd = api.analyze(log, config)
    spans = cd.alone["rig.sprung"].intervals["rate_of_change"]
    assert spans and spans[0][0] >= 10.0, spans
    assert cd.status("rig", "sprung") == "fault"


def _top_step_channel(rate: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    """A body signal that swings past the 2 g range three times a second, through the
    quantum effect's converter (0.125 m/s^2, saturating on its grid at 19.5): held at the
    top for some 8 samples at a time, with steps of 2 m/s^2 around, what the dropout test
    calls unlikely."""
    t = np.arange(0, 10, 1 / rate)
    analog = 21.0 * np.sin(2 * np.pi * 1.5 * t) + 0.3 * np.random.default_rng(4).standard_normal(len(t))
    return t, QuantisedSensor(RANGE, quantum=Q).digitize(analog)


def test_the_quantum_effect_tops_out_below_the_clip_fraction():
    """The diagnosis behind the fix: the converter holds 19.5 m/s^2, below CLIP_FRACTION of
    the 2 g range, so the old rule never called it clipped."""
    _, x = _top_step_channel()
    assert np.max(x) == pytest.approx(19.5)
    assert np.max(x) < CLIP_FRACTION * RANGE
    assert clip_level(RANGE, Q) <= 19.5 < clip_level(RANGE, None)
    # A range on the grid is its own top step; the step below it is not at the range.
    assert clip_level(20.0, Q) > 20.0 - Q


def test_a_quantised_channel_held_at_its_top_step_is_clipped_not_a_dropout():
    t, x = _top_step_channel()
    ch = Channel("body", "csv", np.round(t * 1e9).astype(np.int64), x)
    s = condition(ch, ch, 0, gravity="none", ranges=(RANGE, RANGE))
    top = np.isclose(np.abs(s.accel[:, 0]), 19.5)
    assert top.sum() >= 100
    # The grid marks a sample clipped where either source sample around it is, so the
    # one after each clipped one too; none further away.
    near = top | np.roll(top, 1) | np.roll(top, -1)
    assert s.clipped[top, 0].all() and not s.clipped[~near, 0].any()
    assert not hold_flags(s)[top, 0].any()
    assert limit_check(s, (RANGE, RANGE))[0].range[top].all()
    # The same samples held anywhere below the range would be judged: the fix is the range's.
    lowered = Channel("body", "csv", ch.log_ns, np.clip(x, -19.5 + 6 * Q, 19.5 - 6 * Q))
    s2 = condition(lowered, lowered, 0, gravity="none", ranges=(RANGE, RANGE))
    assert not s2.clipped[:, 0].any()
    assert hold_flags(s2)[:, 0].any()
