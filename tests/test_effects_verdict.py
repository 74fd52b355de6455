"""Each real-car effect of the simulator on its own: a healthy drive gets no alarm on
either sensor, and a fault under the effect is found on the right sensor and named.

The drives are written with the real MCAP writer and analysed from the file, as
``analyze`` reads them. Texture reaches the noise test's band at speed (ISO 8608's
slope to 20 cycles/m); the other effects are the road's and the sensors' (see
:mod:`suspscan.simulation.effects`).
"""

from __future__ import annotations

import numpy as np
import pytest

from suspscan.config.vehicle import load_vehicle
from suspscan.diagnosis.conditioning import Signals
from suspscan.diagnosis.corner import diagnose
from suspscan.diagnosis.detectors import WHOLE_BAND_LIMITS, noise_reading
from suspscan.simulation import roads
from suspscan.simulation.effects import EFFECTS
from suspscan.simulation.faults import parse_fault
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road

VEHICLE = load_vehicle("genesis_coupe")
FAULTS = {"unsprung:bias:0.8@10": ("unsprung", "bias"), "sprung:noise:0.032/rtHz@10": ("sprung", "noise")}


@pytest.mark.slow
@pytest.mark.parametrize("effect", list(EFFECTS))
def test_each_effect_is_healthy_on_its_own_and_a_fault_under_it_is_found(effect, tmp_path):
    healthy = tmp_path / "healthy.mcap"
    simulate_log(VEHICLE, parse_road("iso:B@80"), healthy, 20.0, 500.0, seed=11, effects=(effect,))
    d = diagnose(healthy, VEHICLE)
    assert {s: d.verdicts[s].status for s in ("sprung", "unsprung")} == {"sprung": "ok", "unsprung": "ok"}, effect
    for k, (spec, (sensor, kind)) in enumerate(FAULTS.items()):
        log = tmp_path / f"fault{k}.mcap"
        simulate_log(VEHICLE, parse_road("iso:B@80"), log, 20.0, 500.0, faults=[parse_fault(spec)], seed=11,
                     effects=(effect,))  # fmt: skip
        d = diagnose(log, VEHICLE)
        other = "sprung" if sensor == "unsprung" else "unsprung"
        assert d.verdicts[other].status == "ok", (effect, spec)
        first = d.verdicts[sensor].first_detection_s
        if effect == "mount" and kind == "noise":
            # A shortfall, stated: the mount mode lifts the band's lower half, which the
            # noise floor is read against, so body noise is found late or not at all
            # (17/41 held-out drives with it in benchmarks/results/noise_road.json).
            assert first is None or first >= 10.0, (effect, spec)
            continue
        assert d.verdicts[sensor].status == "fault" and d.verdicts[sensor].kind == kind, (effect, spec)
        assert 10.0 <= first <= 13.0, (effect, spec)


def _readings(accel: np.ndarray, t: np.ndarray, rate: float):
    n = len(t)
    signals = Signals(t, accel, np.ones(n, bool), np.zeros((n, 2), bool), rate, [(0, n)], {})
    limits = (VEHICLE.sprung_noise_limit, VEHICLE.unsprung_noise_limit)
    return noise_reading(signals, VEHICLE.natural_frequencies_hz()[1], limits)


@pytest.mark.parametrize("rate", [500.0, 1000.0])
def test_texture_at_speed_lifts_the_wheel_reading_and_the_limit_follows_it(rate, monkeypatch):
    """On ISO C at 110 km/h, texture that no tyre envelopes (the bounding case; an
    independent simulator's roads were so) fills the band: a healthy wheel reads above
    the configured 0.06 limit, but not above the limit raised with the road's own
    density. Sensor noise of 0.32 m/s^2/sqrt(Hz) still reads as itself there, but the
    limit has risen to about its level: it is found on ISO B at that speed, not reliably
    on ISO C (``benchmarks/calibrate_noise.py`` counts it by road class). Through the
    tyre's contact patch the healthy reading stays under the configured limit."""
    enveloped = simulate(VEHICLE, parse_road("iso:C@110"), 12.0, rate, seed=3, effects=("texture",))
    reading = _readings(enveloped.measured, enveloped.time_s, rate)
    assert (reading.estimate.density[:, 1] <= VEHICLE.unsprung_noise_limit).all()
    monkeypatch.setattr(roads, "CONTACT_LENGTH_M", 0.0)
    for road, found in (("iso:B@110", 0.9), ("iso:C@110", None)):
        sim = simulate(VEHICLE, parse_road(road), 12.0, rate, seed=3, effects=("texture",))
        healthy = _readings(sim.measured, sim.time_s, rate)
        judged = healthy.estimate.time_s > 2.0
        wheel = healthy.estimate.density[judged, 1]
        assert not (wheel > healthy.limit(1)[judged]).any(), road
        noisy = sim.measured.copy()
        noisy[:, 1] += 0.32 * np.sqrt(rate / 2) * np.random.default_rng(0).standard_normal(len(sim.time_s))
        reading = _readings(noisy, sim.time_s, rate)
        assert 0.25 < np.median(reading.estimate.density[judged, 1]) < 0.4, road
        share = np.mean(reading.estimate.density[judged, 1] > reading.limit(1)[judged])
        if found is not None:
            assert share > found, road
        else:
            assert wheel.max() > VEHICLE.unsprung_noise_limit  # the fixed limit alone would flag it
            assert 0.25 < np.median(reading.limit(1)[judged]) < 0.5  # at the noise's level


@pytest.mark.parametrize("rate", [100.0, 200.0, 500.0])
def test_white_noise_alone_is_found_and_does_not_raise_its_own_limit(rate):
    """On a still rig (no road), white noise at twice the limit the test works with at
    this rate, on either sensor, reads above its limit in every window: the road share
    the limit follows leaves the noise out. At 100 Hz the whole band is read, against the
    higher ``WHOLE_BAND_LIMITS`` raised with the wheel's excitation in the wheel-hop band
    less the band's power: white noise on the wheel lifts both alike, but their
    difference spreads, so the wheel's noise is found in most windows there (58-89 %
    over six seeds), not all."""
    t = np.arange(0, 10, 1 / rate)
    limits = (VEHICLE.sprung_noise_limit, VEHICLE.unsprung_noise_limit)
    for k in (0, 1):
        x = np.zeros((len(t), 2))
        reading = _readings(x, t, rate)
        level = 2 * max(limits[k], WHOLE_BAND_LIMITS[k] if reading.estimate.whole_band else 0.0)
        x[:, k] = level * np.sqrt(rate / 2) * np.random.default_rng(k).standard_normal(len(t))
        reading = _readings(x, t, rate)
        share = np.mean(reading.estimate.density[:, k] > reading.limit(k))
        assert share > (0.5 if reading.estimate.whole_band and k == 1 else 0.999), (rate, k, share)
        assert np.median(reading.estimate.density[:, k]) == pytest.approx(level, rel=0.2)


def test_an_engine_order_on_the_body_is_no_noise():
    """A 0.3 m/s^2 second engine order sweeping 50-150 Hz through the band on the body
    reads as a tone, cut to its neighbours, not as a white floor; broadband noise of
    0.032 m/s^2/sqrt(Hz) still does."""
    rate = 500.0
    sim = simulate(VEHICLE, parse_road("iso:B@80"), 20.0, rate, seed=3)
    t = sim.time_s
    rpm = 1500 + 3000 * (0.5 - 0.5 * np.cos(2 * np.pi * t / 10))
    tone = sim.measured.copy()
    tone[:, 0] += 0.3 * np.sin(2 * np.pi * np.cumsum(2 * rpm / 60) / rate)
    reading = _readings(tone, t, rate)
    assert not (reading.estimate.density[:, 0] > reading.limit(0)).any()
    noisy = tone.copy()
    noisy[:, 0] += 0.032 * np.sqrt(rate / 2) * np.random.default_rng(1).standard_normal(len(t))
    reading = _readings(noisy, t, rate)
    assert np.mean(reading.estimate.density[:, 0] > reading.limit(0)) > 0.9
