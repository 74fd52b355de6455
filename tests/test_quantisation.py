"""Dropouts and flat lines against the channel's quantum (issue 27 §8, issue 28): a coarse
converter repeats values as a matter of course, so a repeat is a dropout only where the
signal around it makes it unlikely at that quantum."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from suspscan.config.vehicle import STANDARD_GRAVITY, load_vehicle
from suspscan.datatypes import Channel
from suspscan.diagnosis.baselines import FLATLINE_S, limit_check
from suspscan.diagnosis.conditioning import Signals, condition, quantum
from suspscan.diagnosis.detectors import (
    HOLD_FALSE_ALARM,
    flat_line_flags,
    flat_line_notes,
    hold_flags,
    repeat_runs,
    unlikely_runs,
)
from suspscan.simulation.faults import fault_signal, parse_fault
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road
from suspscan.simulation.sensors import default_sensors

Q = 0.125  # the CANedge IMU's quantum [m/s^2]
RANGE = 2 * STANDARD_GRAVITY  # [m/s^2]


def _channel(t: np.ndarray, x: np.ndarray) -> Channel:
    return Channel("body", "csv", np.round(t * 1e9).astype(np.int64), x)


def _signals(t: np.ndarray, x: np.ndarray) -> Signals:
    """One recorded channel conditioned as a sensor checked alone: in as both columns."""
    ch = _channel(t, x)
    return condition(ch, ch, 0, gravity="none", ranges=(RANGE, RANGE))


def _drive(seed: int, rate: float, faults: tuple[str, ...] = (), road: str = "iso:A@30") -> tuple[np.ndarray, ...]:
    """A simulated body signal before its converter, with ``faults``, and the times [s, m/s^2]."""
    vehicle = load_vehicle("genesis_coupe")
    body, wheel = default_sensors(vehicle)
    sim = simulate(vehicle, parse_road(road), 12.0, rate, sensors=(replace(body, bits=0), replace(wheel, bits=0)),
                   seed=seed)  # fmt: skip
    x, _ = fault_signal(sim.analog[:, 0], sim.time_s, [parse_fault(f) for f in faults], np.random.default_rng(seed))
    return sim.time_s, x


def _quantised(x: np.ndarray, q: float = Q) -> np.ndarray:
    return np.round(x / q) * q


# ------------------------------------------------------------------ the quantum


def test_the_quantum_is_the_common_step_of_a_scaled_integer_channel():
    rng = np.random.default_rng(3)
    walk = np.cumsum(rng.standard_normal(2000)) * 0.1
    assert quantum(_quantised(walk) - STANDARD_GRAVITY) == pytest.approx(Q, rel=1e-9)  # g taken off
    assert quantum(_quantised(walk, 0.001) * STANDARD_GRAVITY) == pytest.approx(0.001 * STANDARD_GRAVITY)  # g to m/s^2
    assert quantum(np.round(walk * 100) * 0.01) == pytest.approx(0.01)  # a DBC factor of 0.01
    # A channel that never steps by one quantum: steps of 2 q and 3 q still share q.
    assert quantum(np.cumsum(rng.choice([2.0, -3.0], 500)) * Q) == pytest.approx(Q)
    assert quantum(walk) is None  # a float channel
    assert quantum(_quantised(walk)[:10]) is None  # too few steps to tell
    assert quantum(_quantised(walk) + rng.normal(0, 1e-6, 2000)) is None  # a lattice blurred


def test_conditioning_reads_the_quantum_before_the_grid_blurs_it():
    # Jittered stamps: the grid's interpolated values fall between the levels; the
    # quantum comes from the recorded samples.
    rng = np.random.default_rng(4)
    t = np.arange(2000) / 100.0 + rng.uniform(-2e-3, 2e-3, 2000)
    x = _quantised(np.sin(2 * np.pi * 1.3 * t))
    s = _signals(t, x)
    assert s.quanta == (pytest.approx(Q), pytest.approx(Q))
    assert quantum(s.accel[:, 0]) is None  # what the grid would have given
    assert _signals(t, np.sin(2 * np.pi * 1.3 * t)).quanta == (None, None)


# ------------------------------------------------------------------ dropouts


@pytest.mark.parametrize("rate", [100.0, 1000.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_quantised_healthy_channel_gives_no_dropout_and_no_flat_line(seed, rate):
    t, x = _drive(seed, rate)
    s = _signals(t, _quantised(x))
    runs = repeat_runs(s.accel[:, 0], 5)[0]
    assert runs.size >= 10  # the quantum makes repeats ordinary: there is something to judge
    assert not hold_flags(s).any()
    assert not flat_line_flags(s, limit_check(s, (RANGE, RANGE))).any()
    # Without the quantum the same channel is full of "dropouts": the old rule.
    assert hold_flags(replace(s, quanta=(None, None))).any()


def _steepest(t: np.ndarray, x: np.ndarray, length_s: float) -> float:
    """The start [s] of the stretch of ``length_s`` over which x moves most, after 2 s."""
    n = int(round(length_s / (t[1] - t[0])))
    moved = np.abs(x[n:] - x[:-n])
    moved[t[:-n] < 2.0] = 0
    return float(t[int(np.argmax(moved))])


@pytest.mark.parametrize("rate", [100.0, 1000.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_held_stretch_on_a_quantised_channel_is_found(seed, rate):
    # A logger repeating its last value for 0.15 s while the signal moves.
    t, healthy = _drive(seed, rate)
    start = _steepest(t, healthy, 0.15)
    t, x = _drive(seed, rate, (f"sprung:stuck@{start:.4f}-{start + 0.15:.4f}",))
    flags = hold_flags(_signals(t, _quantised(x)))[:, 0]
    held = (t >= start) & (t < start + 0.15)
    assert flags[held].all()
    # Nothing else: the run of the held value only, which begins at the last value before
    # the hold (and earlier where the signal sat at that level).
    run = np.flatnonzero(flags)
    assert np.all(np.diff(run) == 1) and np.all(_quantised(x)[run] == _quantised(x)[run[-1]])
    assert run[-1] == np.flatnonzero(held)[-1] and len(run) < held.sum() + 0.05 * rate


@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_dropouts_of_the_fault_library_on_a_quantised_channel_are_found(rate):
    t, x = _drive(5, rate, ("sprung:dropout:0.3@4-10",))
    s = _signals(t, _quantised(x))
    # Neighbouring losses merge into runs of 0.2 s or more: the flat-line test's.
    flags = (hold_flags(s) | flat_line_flags(s, limit_check(s, (RANGE, RANGE))))[:, 0]
    lost = _quantised(x) == _quantised(np.full(1, -STANDARD_GRAVITY))[0]
    assert lost.sum() > 0.5 * rate  # the fault held the channel for over half a second in all
    assert flags[lost].mean() > 0.95 and not flags[~lost].any()


def test_the_noise_rule_finds_a_repeat_that_noise_above_the_quantum_rules_out():
    # White noise of sigma = 4 q: a sample falls in one bin with at most 1 / (4 sqrt(2 pi))
    # = 0.1; read through the quantum, the noise is at least 2.7 q, and 8 equal samples
    # come with at most (1 / (2.7 sqrt(2 pi)))^7 = 1e-6, under the false-alarm rate.
    rng = np.random.default_rng(6)
    x = _quantised(4 * Q * rng.standard_normal(400))
    x[200:208] = x[199]  # held at the last value: the step into it is 0
    x[208] = x[199] + Q  # and the step out of it one quantum: the movement rule cannot see it
    a, b = repeat_runs(x, 5)
    assert a.tolist() == [198] and b.tolist() == [207]  # x[198] happens to equal x[199]
    assert unlikely_runs(x, a, b, Q, 100.0).tolist() == [True]
    # At 5 samples (n - 1 = 4) the same bound, 2e-3, is above the false-alarm rate.
    y = x.copy()
    y[204:208] = _quantised(4 * Q * rng.standard_normal(4))
    y[204] = x[199] + Q
    a, b = repeat_runs(y, 5)
    assert a.tolist() == [198] and unlikely_runs(y, a, b, Q, 100.0).tolist() == [False]
    assert (1 / (2.7 * np.sqrt(2 * np.pi))) ** 4 > HOLD_FALSE_ALARM > (1 / (2.7 * np.sqrt(2 * np.pi))) ** 7


def test_the_movement_rule_finds_a_hold_on_a_slow_quiet_signal():
    # A ramp of q / 3.3 a sample: natural runs of 3 and 4 samples; one held 15 samples
    # leaves with a jump of 4.5 q, over the largest step (q) and 2 q.
    x = _quantised(np.arange(300) * Q / 3.3)
    natural = repeat_runs(x, 3)
    assert natural[0].size > 50 and not unlikely_runs(x, *natural, Q, 100.0).any()
    x[100:115] = x[100]
    a, b = repeat_runs(x, 5)
    assert b.tolist() == [114] and unlikely_runs(x, a, b, Q, 100.0).tolist() == [True]
    assert unlikely_runs(x, a, b, None, 100.0).tolist() == [True]  # a float channel: every run
    # Held 6 samples, it leaves with 1.8 q: as a slow signal's own run would.
    x = _quantised(np.arange(300) * Q / 3.3)
    x[100:106] = x[100]
    a, b = repeat_runs(x, 5)
    assert b.tolist() == [105] and unlikely_runs(x, a, b, Q, 100.0).tolist() == [False]


def test_a_quiet_run_just_before_a_speed_bump_is_no_dropout():
    """The noise is the sensor's, the same on both sides of a run: a bump on one side bends
    the signal there by far more (its second differences read as a sigma of metres per
    second squared), so each side bounds the noise alone and the smaller bound is kept.
    A quiet body that flickers between two levels before the bump holds its levels for
    5-8 samples as a matter of course (a healthy 100 Hz drive over bumps was flagged so);
    the same hold amid noise, with the bump on its far side, is still a dropout."""
    rng = np.random.default_rng(8)
    quiet = -Q * (np.arange(102) // 6 % 2)  # runs of 6 samples at 0 and -q
    t = np.arange(60) / 100.0
    bump = _quantised(8.0 * np.sin(2 * np.pi * 2.0 * t) + 0.5 * rng.standard_normal(60))
    x = np.concatenate([quiet, bump])
    a, b = repeat_runs(x, 5)
    assert 101 in b and not unlikely_runs(x, a, b, Q, 100.0).any()
    noisy = _quantised(4 * Q * rng.standard_normal(100))
    y = np.concatenate([noisy, bump])
    y[85:93] = y[84]  # held amid noise of sigma 4 q, the bump within its after side
    a, b = repeat_runs(y, 8)
    assert b.tolist() == [92] and unlikely_runs(y, a, b, Q, 100.0).tolist() == [True]


@pytest.mark.parametrize("edge", ["start", "end"])
def test_a_hold_near_a_segment_edge_is_judged_on_its_full_side(edge):
    """A side cut short by the segment's edge (a few samples) says too little about the
    noise to outvote the other: a sensor stuck for 15 samples right after a log's start
    (or just before its end) amid noise of 4 quanta is a dropout."""
    y = _quantised(4 * Q * np.random.default_rng(9).standard_normal(500))
    at = 4 if edge == "start" else len(y) - 4 - 15
    y[at : at + 15] = y[at]
    a, b = repeat_runs(y, 15)
    assert b.tolist() == [at + 14] and unlikely_runs(y, a, b, Q, 500.0).tolist() == [True]


# ------------------------------------------------------------------ flat line


def test_a_still_car_at_a_coarse_quantum_is_no_flat_line_but_is_noted():
    # A parked car: sensor noise of 0.02 m/s^2 under a quantum of 0.125 holds one level.
    rng = np.random.default_rng(7)
    t = np.arange(3000) / 100.0
    s = _signals(t, _quantised(0.02 * rng.standard_normal(len(t)) + 0.3))
    checks = limit_check(s, (RANGE, RANGE))
    assert checks[0].flatline.any()  # limit checking alone calls it stuck
    assert not flat_line_flags(s, checks).any()
    notes = flat_line_notes(s)
    assert len(notes) == 2 and notes[0].startswith("sprung: held one value") and "0.125 m/s^2" in notes[0]
    # A float channel frozen at one value is a flat line: nothing explains it.
    frozen = _signals(t, np.where(t < 10, 0.02 * rng.standard_normal(len(t)), 0.31))
    assert frozen.quanta[0] is None
    assert flat_line_flags(frozen, limit_check(frozen, (RANGE, RANGE)))[t > 10.5, 0].all()
    assert flat_line_notes(frozen) == []


@pytest.mark.parametrize("rate", [100.0, 1000.0])
def test_a_sensor_stuck_while_driving_is_a_flat_line_on_a_quantised_channel(rate):
    t, healthy = _drive(8, rate)
    start = _steepest(t, healthy, 1.0)
    t, x = _drive(8, rate, (f"sprung:stuck@{start:.3f}-{start + 1.0:.3f}",))
    s = _signals(t, _quantised(x))
    flags = flat_line_flags(s, limit_check(s, (RANGE, RANGE)))[:, 0]
    stuck = (t >= start + FLATLINE_S) & (t < start + 1.0)
    assert flags[stuck].all()


def test_a_step_between_two_runs_is_blamed_on_the_run_off_the_signal():
    # A slow staircase (natural runs of 60 samples at 1 kHz) with a loss to -g that begins
    # and ends right on natural runs: the loss is unlikely, its neighbours are not.
    x = Q * (np.arange(3000) // 60).astype(float)
    x[1530:1590] = -STANDARD_GRAVITY
    a, b = repeat_runs(x, 20)
    unlikely = unlikely_runs(x, a, b, Q, 1000.0)
    assert a[unlikely].tolist() == [1530] and b[unlikely].tolist() == [1589]
    assert (a == 1590).any() and (b == 1529).any()  # the neighbours are runs of their own
    # A logger holding its last value just before a natural run: the step of 4 q between
    # them may be either's (neither leaves the signal on its other side): both are flagged.
    y = Q * (np.arange(3000) // 60).astype(float)
    y[1530:1770] = y[1530]
    a, b = repeat_runs(y, 20)
    unlikely = unlikely_runs(y, a, b, Q, 1000.0)
    assert a[unlikely].tolist() == [1500, 1770] and b[unlikely].tolist() == [1769, 1799]
