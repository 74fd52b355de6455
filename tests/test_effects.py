"""The named effects of a real car: each produces what it names, specs parse or are
refused in one line, and a run without effects is the run it was before them."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import scipy.signal
from typer.testing import CliRunner

from suspscan import api
from suspscan.cli import app
from suspscan.config.car import load_car
from suspscan.config.vehicle import load_vehicle
from suspscan.datatypes import LOG_START_NS
from suspscan.errors import SuspscanError
from suspscan.formats import input_format, read_labels
from suspscan.simulation.effects import (
    DRIFT_TIME_CONSTANT_S,
    EFFECTS,
    LOGGER_SKEW_PPM,
    RIM_RADIUS_M,
    WHEEL_RADIUS_M,
    Effect,
    drift_offset,
    mount_filter,
    parse_effects,
)
from suspscan.simulation.full_car import simulate_car
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import CONTACT_LENGTH_M, ISO_8608_GD_N0, parse_road, road_tracks
from suspscan.simulation.sensors import default_sensors

RATE = 500.0


@pytest.fixture(scope="module")
def rig():
    return load_vehicle("genesis_coupe")


@pytest.fixture(scope="module")
def car():
    return load_car("genesis_coupe_car")


def digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def periodogram(x: np.ndarray, nfft: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    return scipy.signal.periodogram(x, fs=RATE, window="hann", nfft=nfft)


def peak_hz(x: np.ndarray, lo: float, hi: float, nfft: int | None = None) -> float:
    f, p = periodogram(x, nfft)
    band = (f >= lo) & (f <= hi)
    return float(f[band][np.argmax(p[band])])


# --- specs ---------------------------------------------------------------------------


def test_specs_parse_with_registry_defaults():
    chosen = parse_effects(["offsets:0.05", "texture", "Powertrain:0.3"])
    assert chosen.specs == ["texture:20", "offsets:0.05", "powertrain:0.3"]  # registry order
    assert chosen.size("texture") == EFFECTS["texture"].default
    every = parse_effects(["all", "latency:2"])
    assert [e.name for e in every.items] == list(EFFECTS) and every.every
    assert every.size("latency") == 2.0 and every.size("offsets") == 0.1
    assert not parse_effects([]) and not parse_effects(None)
    assert parse_effects([Effect("drift", 0.02)]).size("drift") == 0.02


@pytest.mark.parametrize(
    "spec, words",
    [
        ("texure", "did you mean 'texture'"),
        ("wobble", "unknown effect"),
        ("offsets:abc", "SIZE of offsets is in m/s^2"),
        ("offsets:-0.1", "above 0"),
        ("offsets:2", "at most 1"),
        ("quantum:nan", "SIZE of quantum"),
        ("texture:2", "above 2.83"),
        ("all:3", "all takes no size"),
    ],
)
def test_bad_specs_are_refused_in_one_line(spec, words):
    with pytest.raises(SuspscanError, match="^--effect") as err:
        parse_effects([spec])
    assert words in str(err.value) and "\n" not in str(err.value)


def test_an_effect_given_twice_or_off_its_road_is_refused(rig):
    with pytest.raises(SuspscanError, match="given twice"):
        parse_effects(["drift", "drift:0.02"])
    with pytest.raises(SuspscanError, match="--effect imbalance: needs a driven road"):
        simulate(rig, parse_road("sine"), 1.0, RATE, effects=["imbalance"])
    with pytest.raises(SuspscanError, match="below 0.4 x --rate"):
        simulate(rig, parse_road("sine"), 1.0, RATE, effects=["mount:250"])
    # all leaves out what a rig cannot have, and says so.
    sim = simulate(rig, parse_road("sine"), 1.0, RATE, effects=["all"])
    assert set(sim.meta["effects"]["skipped"]) == {"texture", "powertrain", "imbalance"}
    assert "offsets" in sim.meta["effects"]


def test_cli_refuses_an_unknown_effect_with_exit_2(tmp_path):
    result = CliRunner().invoke(
        app, ["simulate", "--out", str(tmp_path / "x.csv"), "--duration", "1", "--effect", "offset"]
    )
    assert result.exit_code == 2
    assert "error: --effect 'offset': unknown effect (did you mean 'offsets'?)" in result.output
    assert not (tmp_path / "x.csv").exists()


# --- without effects -----------------------------------------------------------------

# Digests of seeded runs made at main 2adbd92, before effects existed. The braking rig
# run's own arrays are kept instead (tests/data/pre_effects_rig.npz, written by 2adbd92's
# ``simulate(genesis_coupe, "iso:C@60+brake:2@0.5-1", 1.0, 500.0, seed=7)``): its last bits
# differ between CPUs (numpy's vectorised maths), so a digest holds on one machine only.
PRE_EFFECTS_RIG = Path(__file__).parent / "data" / "pre_effects_rig.npz"
CAR_DIGEST = "ac138284fc07decf"
MCAP_DIGEST = "143415fc1b3e6fa5"


def test_without_effects_runs_are_unchanged(rig, car, tmp_path):
    s = simulate(rig, parse_road("iso:C@60+brake:2@0.5-1"), 1.0, RATE, seed=7, effects=())
    with np.load(PRE_EFFECTS_RIG, allow_pickle=False) as before:
        for name in ("measured", "road", "state"):
            np.testing.assert_allclose(getattr(s, name), before[name], rtol=1e-9, atol=1e-12, err_msg=name)
    assert "effects" not in s.meta
    c = simulate_car(car, parse_road("iso:B@80"), 1.0, RATE, seed=7)
    assert digest(*[c.measured[k] for k in sorted(c.measured)], *[c.road[k] for k in sorted(c.road)]) == CAR_DIGEST
    out = tmp_path / "x.mcap"
    api.simulate(rig, "iso:C@60", out, duration=1.0, rate=RATE, seed=7)
    assert hashlib.sha256(out.read_bytes()).hexdigest()[:16] == MCAP_DIGEST
    assert "effects" not in read_labels(out)["meta"]


def test_an_effect_leaves_the_noise_and_the_road_of_the_run(rig):
    base = simulate(rig, parse_road("iso:C@60"), 2.0, RATE, seed=3)
    s = simulate(rig, parse_road("iso:C@60"), 2.0, RATE, seed=3, effects=["offsets"])
    assert np.array_equal(s.road, base.road) and np.array_equal(s.true_accel, base.true_accel)
    # The analog signals differ by the constant offsets alone.
    diff = s.analog - base.analog
    assert np.allclose(diff, diff[0], atol=1e-12) and np.abs(diff[0]).max() > 0


# --- texture -------------------------------------------------------------------------


def road_psd(road, tex: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Welch PSD of a 333 m profile [m^3] against spatial frequency [cycles/m], with the
    class's n^-2 slope and the tyre's envelope there."""
    t = np.arange(160_000) / 4000.0
    dx = road.speed_kmh / 3.6 / 4000.0
    z = replace(road, texture_per_m=tex).profile(t, np.random.default_rng(1))
    f, p = scipy.signal.welch(z, fs=1 / dx, nperseg=2**14)
    slope = ISO_8608_GD_N0[road.iso_class] * (np.maximum(f, 1e-9) / 0.1) ** -2
    return f, p, slope * np.sinc(f * CONTACT_LENGTH_M) ** 2


def band_ratio(f, p, expected, lo, hi):
    band = (f >= lo) & (f <= hi)
    return p[band].sum() / expected[band].sum()


def test_texture_follows_n_minus_2_to_its_end_through_the_contact_patch():
    road = parse_road("iso:C@60")
    f, p, enveloped = road_psd(road, 20.0)
    # n^-2 enveloped by sinc(n L), in the side lobes between the nulls at 6.7 and 13.3 /m too.
    for lo, hi in [(1.5, 2.5), (3.0, 5.5), (7.5, 12.0), (14.0, 19.0)]:
        assert band_ratio(f, p, enveloped, lo, hi) == pytest.approx(1.0, abs=0.08)
    assert band_ratio(f, p, enveloped, 25.0, 40.0) < 1e-3  # nothing beyond the stated end
    # Without the effect the road ends at 2.83 /m and has no envelope.
    f, p, enveloped = road_psd(road, 0.0)
    assert band_ratio(f, p, enveloped, 3.0, 5.5) < 1e-3
    assert band_ratio(f, p, enveloped, 1.5, 2.5) > 1.25  # the point contact keeps it all
    f, p, enveloped = road_psd(road, 8.0)
    assert band_ratio(f, p, enveloped, 3.0, 5.5) == pytest.approx(1.0, abs=0.08)
    assert band_ratio(f, p, enveloped, 10.0, 12.0) < 1e-3


def test_texture_on_the_full_car_reaches_the_rear_one_wheelbase_later(car, rig):
    road = replace(parse_road("iso:C@60"), texture_per_m=20.0)
    t = np.arange(20_000) / 4000.0
    tracks = road_tracks(car, road, t, np.random.default_rng(2))
    delay = int(round(car.wheelbase / (60 / 3.6) * 4000.0))
    assert np.array_equal(tracks["RL"][delay:], tracks["FL"][:-delay])
    plain = road_tracks(car, parse_road("iso:C@60"), t, np.random.default_rng(2))
    f, p = scipy.signal.welch(tracks["FL"], fs=4000.0, nperseg=4096)
    _, q = scipy.signal.welch(plain["FL"], fs=4000.0, nperseg=4096)
    short = (f > 3.5 * 60 / 3.6) & (f < 5.5 * 60 / 3.6)  # 3.5-5.5 cycles/m
    assert p[short].sum() > 1e3 * q[short].sum()
    sim = simulate_car(car, parse_road("iso:C@60"), 1.0, RATE, seed=1, effects=["texture"])
    assert sim.meta["effects"]["texture"]["contact_length_m"] == CONTACT_LENGTH_M
    # The quarter car's wheel sees it as content well above 3x the wheel hop.
    base = simulate(rig, parse_road("iso:C@60"), 4.0, RATE, seed=1)
    s = simulate(rig, parse_road("iso:C@60"), 4.0, RATE, seed=1, effects=["texture"])
    f, p = periodogram(s.measured[:, 1])
    _, q = periodogram(base.measured[:, 1])
    high = (f > 60) & (f < 150)
    assert p[high].sum() > 3 * q[high].sum()


# --- powertrain ----------------------------------------------------------------------


def test_powertrain_is_a_line_at_twice_the_engine_speed(rig):
    road = parse_road("iso:C@100")
    base = simulate(rig, road, 8.0, RATE, seed=2)
    s = simulate(rig, road, 8.0, RATE, seed=2, effects=["powertrain"])
    meta = s.meta["effects"]["powertrain"]
    rpm = meta["rpm"][0]
    # 100 km/h in sixth: the wheel's speed times 2.67.
    assert rpm == pytest.approx(100 / 3.6 / WHEEL_RADIUS_M * 2.67 * 60 / (2 * math.pi), rel=1e-3)
    assert meta["rpm_min"] == meta["rpm_max"] and meta["shifts"] == []
    line = 2 * rpm / 60
    assert peak_hz(s.measured[:, 0], 20, 200) == pytest.approx(line, abs=0.3)
    assert abs(peak_hz(base.measured[:, 0], 20, 200) - line) > 5
    # A force in the equations of motion: the body about SIZE, the wheel a smaller share.
    amplitude = math.sqrt(2) * (s.measured - base.measured).std(axis=0)
    assert 0.1 < amplitude[0] < 0.5 and amplitude[0] == pytest.approx(EFFECTS["powertrain"].default, rel=0.2)
    assert 0.02 < amplitude[1] < 0.5 * amplitude[0]
    assert not np.array_equal(s.state, base.state)  # the suspension moves with it


def test_powertrain_line_moves_with_the_rpm_through_the_gears(rig):
    s = simulate(rig, parse_road("iso:C@30+accelerate:3@1-9"), 10.0, RATE, seed=2, effects=["powertrain"])
    meta = s.meta["effects"]["powertrain"]
    rpm = np.array(meta["rpm"])
    at = np.arange(len(rpm)) * meta["rpm_every_s"]
    assert 800 <= rpm.min() and rpm.max() <= 5000 and len(meta["shifts"]) >= 2
    found, expected = [], []
    for centre in (1.5, 3.0, 4.5, 7.5, 9.5):
        window = (s.time_s >= centre - 0.125) & (s.time_s < centre + 0.125)
        expected.append(2 * np.interp(centre, at, rpm) / 60)
        found.append(peak_hz(s.measured[window, 0], 40, 220, nfft=2048))
    assert np.allclose(found, expected, atol=4.0)
    assert max(expected) - min(expected) > 60  # a sweep, not one line


def test_powertrain_on_the_full_car_acts_at_the_front(car):
    road = parse_road("iso:C@100")
    base = simulate_car(car, road, 3.0, RATE, seed=2)
    s = simulate_car(car, road, 3.0, RATE, seed=2, effects=["powertrain"])
    amp = {c: math.sqrt(2) * (s.measured[c][:, 0] - base.measured[c][:, 0]).std() for c in s.measured}
    assert amp["FL"] == pytest.approx(0.2, rel=0.3) and amp["RL"] < 0.5 * amp["FL"]


# --- imbalance -----------------------------------------------------------------------


@pytest.mark.parametrize("kmh", [60, 100])
def test_imbalance_is_a_line_at_the_wheel_rotation(rig, kmh):
    road = parse_road(f"iso:A@{kmh}")
    base = simulate(rig, road, 8.0, RATE, seed=2)
    s = simulate(rig, road, 8.0, RATE, seed=2, effects=["imbalance"])
    line = kmh / 3.6 / (2 * math.pi * WHEEL_RADIUS_M)
    diff = s.measured[:, 1] - base.measured[:, 1]
    assert peak_hz(diff, 3, 60) == pytest.approx(line, abs=0.2)
    amplitude = math.sqrt(2) * diff.std()
    force = 0.050 * RIM_RADIUS_M * (kmh / 3.6 / WHEEL_RADIUS_M) ** 2  # m_e e omega^2 [N]
    if kmh == 100:  # 50 g at 0.2 m: 75 N, a few m/s^2 on the wheel near its hop
        assert s.meta["effects"]["imbalance"]["force_at_100kmh_n"] == pytest.approx(force)
        assert 1.5 < amplitude < 5.0
        # It stands out of the road's wheel-hop content in the measured spectrum.
        f, p = periodogram(s.measured[:, 1])
        at, near = np.argmin(np.abs(f - line)), (np.abs(f - line) > 0.5) & (np.abs(f - line) < 3)
        assert p[at] > 4 * np.median(p[near])
    else:
        assert 0.2 < amplitude < 1.2  # omega^2: much less at 60 km/h
        assert force < 30
    assert math.sqrt(2) * (s.measured[:, 0] - base.measured[:, 0]).std() < 0.2 * amplitude


# --- sensors -------------------------------------------------------------------------


def test_offsets_on_every_sensor_within_size_and_not_all_equal(rig, car):
    base = simulate_car(car, parse_road("iso:C@60"), 1.0, RATE, seed=4)
    s = simulate_car(car, parse_road("iso:C@60"), 1.0, RATE, seed=4, effects=["offsets:0.05"])
    drawn = s.meta["effects"]["offsets"]
    found = []
    for c in s.measured:
        # The drawn offset replaces the sensor model's factory bias.
        factory = [m.bias for m in default_sensors(car.corners[c].vehicle)]
        offsets = (s.measured[c] - base.measured[c]).mean(axis=0) + factory
        found.extend(offsets)
        assert offsets == pytest.approx([drawn[f"{c}.sprung"], drawn[f"{c}.unsprung"]], abs=0.01)
    assert len(found) == 8 and np.all(np.abs(found) <= 0.05 + 0.01)
    assert np.std(found) > 0.005 and len(set(np.round(found, 4))) == 8
    one = simulate(rig, parse_road("iso:C@60"), 1.0, RATE, seed=4, effects=["offsets"]).meta["effects"]["offsets"]
    assert abs(one["sprung"]) <= 0.1 and abs(one["unsprung"]) <= 0.1 and one["sprung"] != one["unsprung"]


def test_mount_has_its_gain_peak_on_the_body_channel(rig):
    base = simulate(rig, parse_road("iso:C@60"), 10.0, RATE, seed=2)
    s = simulate(rig, parse_road("iso:C@60"), 10.0, RATE, seed=2, effects=["mount"])
    assert np.array_equal(s.measured[:, 1], base.measured[:, 1])  # the wheel sensor has none
    f, pxy = scipy.signal.csd(s.true_accel[:, 0], s.analog[:, 0], fs=RATE, nperseg=512)
    _, pxx = scipy.signal.welch(s.true_accel[:, 0], fs=RATE, nperseg=512)
    gain = np.abs(pxy / pxx)
    band = (f > 5) & (f < 150)
    assert f[band][np.argmax(gain[band])] == pytest.approx(40.0, abs=2.0)
    assert gain[band].max() > 5 and np.interp(5.0, f, gain) == pytest.approx(1.0, abs=0.1)
    # The filter itself: |1 + 2 j zeta| / (2 zeta) at its mode, 1 far below it.
    x = np.zeros(20_000)
    x[0] = 1.0
    h = np.abs(np.fft.rfft(mount_filter(x, RATE, 40.0)))
    freqs = np.fft.rfftfreq(len(x), 1 / RATE)
    assert h[np.argmin(np.abs(freqs - 40.0))] == pytest.approx(math.hypot(1, 0.1) / 0.1, rel=0.01)
    assert h[np.argmin(np.abs(freqs - 2.0))] == pytest.approx(1.0, abs=0.01)


def test_quantum_puts_both_accelerometers_on_its_grid(rig):
    s = simulate(rig, parse_road("iso:C@60"), 2.0, RATE, seed=1, effects=["quantum"])
    steps = s.measured / 0.125
    assert np.array_equal(steps, np.round(steps))
    assert len(np.unique(s.measured[:, 0])) > 5  # not stuck at one step
    body, wheel = s.meta["sensors"]["sprung"], s.meta["sensors"]["unsprung"]
    assert body["quantum"] == 0.125 and wheel["quantum"] == 0.125
    # It saturates within the configured full scale, on the grid: never beyond it.
    assert body["range"] == rig.sprung_range and wheel["range"] == rig.unsprung_range
    loud = simulate(rig, parse_road("iso:E@130"), 2.0, RATE, seed=1, effects=["quantum"])
    assert np.abs(loud.measured[:, 0]).max() <= rig.sprung_range
    base = simulate(rig, parse_road("iso:C@60"), 2.0, RATE, seed=1)
    assert not np.array_equal(base.measured / 0.125, np.round(base.measured / 0.125))


def test_drift_warms_up_to_its_size(rig):
    base = simulate(rig, parse_road("sine"), 10.0, RATE, seed=5)
    s = simulate(rig, parse_road("sine"), 10.0, RATE, seed=5, effects=["drift:0.08"])
    drawn = s.meta["effects"]["drift"]
    assert drawn["time_constant_s"] == DRIFT_TIME_CONSTANT_S
    for col, sensor in enumerate(("sprung", "unsprung")):
        final = drawn[sensor]
        assert abs(final) == 0.08
        expected = final * (1 - np.exp(-s.time_s / DRIFT_TIME_CONSTANT_S))
        assert np.allclose(s.analog[:, col] - base.analog[:, col], expected, atol=1e-12)
    # After the warm-up (five time constants), the offset is its size.
    assert drift_offset(5 * DRIFT_TIME_CONSTANT_S, 0.08) == pytest.approx(0.08, rel=0.01)
    assert drift_offset(0.0, 0.08) == 0.0


# --- latency -------------------------------------------------------------------------


def test_latency_skew_and_loss_read_back_from_mcap(rig, tmp_path):
    out = tmp_path / "drive.mcap"
    doc = api.simulate(
        rig, "iso:C@60", out, duration=10.0, rate=RATE, seed=3, effects=["latency"], faults=["sprung:bias:0.5@5"]
    )
    n = int(10.0 * RATE)
    rec = input_format(out).read(out, list(doc["channels"].values()))
    lost = doc["meta"]["effects"]["latency"]["lost"]
    for sensor, selector in doc["channels"].items():
        ch = rec.channels[selector]
        # Header stamps keep the true sample times; the lost messages are missing.
        k = (ch.header_ns - LOG_START_NS) / 2e6
        assert np.array_equal(k, np.round(k)) and np.all(np.diff(k) >= 1)
        assert n - len(ch.log_ns) == lost[sensor]
        assert 0.001 < lost[sensor] / n < 0.012
        t = (ch.header_ns - LOG_START_NS) / 1e9
        delay = (ch.log_ns - ch.header_ns) / 1e6  # [ms]
        latency = delay - LOGGER_SKEW_PPM * 1e-6 * t * 1e3
        assert latency.min() >= 0.75 * 5.0 - 0.01 and latency.mean() == pytest.approx(5.0, rel=0.15)
        assert np.all(np.diff(ch.log_ns) > 0)  # first in first out
        # The skew: the least delay of each second grows by 50 ppm of the time.
        seconds = np.floor(t).astype(int)
        least = np.array([delay[seconds == s].min() for s in range(10)])
        slope = np.polyfit(np.arange(10) + 0.5, least, 1)[0] * 1e-3  # [s/s]
        assert slope == pytest.approx(LOGGER_SKEW_PPM * 1e-6, rel=0.1)
    # The two channels lost different messages, and the labels keep the true times.
    assert doc["start_ns"] == LOG_START_NS and doc["intervals"]["sprung"] == [[5.0, None]]
    plain = api.simulate(
        rig, "iso:C@60", tmp_path / "plain.mcap", duration=10.0, rate=RATE, seed=3, faults=["sprung:bias:0.5@5"]
    )
    assert plain["intervals"] == doc["intervals"]


def test_latency_in_csv_writes_the_log_times_without_lost_rows(rig, tmp_path):
    out = tmp_path / "drive.csv"
    doc = api.simulate(rig, "sine", out, duration=4.0, rate=RATE, seed=3, effects=["latency:10"])
    rows = out.read_text().splitlines()[1:]
    times = np.array([float(r.split(",")[0]) for r in rows])
    lost = doc["meta"]["effects"]["latency"]["lost"]
    assert lost["sprung"] == lost["unsprung"] == int(4.0 * RATE) - len(rows)
    assert times[0] >= 0.0075 and np.all(np.diff(times) > 0)
    assert json.loads((tmp_path / "drive.csv.labels.json").read_text())["meta"]["effects"]["latency"]["size"] == 10.0


def test_api_records_every_effect_in_the_labels(car, tmp_path):
    out = tmp_path / "car.mcap"
    doc = api.simulate(car, "iso:C@80", out, duration=1.0, rate=RATE, seed=1, effects=["all"])
    effects = read_labels(out)["meta"]["effects"]
    assert set(effects) == set(EFFECTS) and doc["meta"]["effects"] == effects
    assert len(effects["offsets"]) == 2 + 8 and len(effects["imbalance"]["phases_rad"]) == 4
    assert set(effects["latency"]["lost"]) == {
        f"{c}.{s}" for c in ("FL", "FR", "RL", "RR") for s in ("sprung", "unsprung")
    }
