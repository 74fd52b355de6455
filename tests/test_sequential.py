"""The sequential test (suspscan.diagnosis.sequential): a step and a ramp in a simulated
judged residual are found, dated and sized; healthy noise at a threshold calibrated for
a false-alarm rate stays within that rate; the committed thresholds load and are sane."""

from __future__ import annotations

import json
from dataclasses import replace
from functools import cache

import numpy as np
import pytest
import scipy.signal
import scipy.stats

from suspscan.config.vehicle import load_vehicle
from suspscan.diagnosis.evaluator import load_model
from suspscan.diagnosis.sequential import (
    KINDS,
    RATE_HZ,
    SCHEMA,
    WINDOWS_S,
    Calibration,
    SequentialResult,
    Templates,
    calibration_from_dict,
    calibration_path,
    fault_templates,
    healthy_scales,
    load_calibration,
    segment_estimates,
    sequential_test,
    sequential_tests,
    threshold_for_rate,
)
from suspscan.model.observer import design_for_vehicle

SEGMENT_S = 300.0
ONSET_S = 150.0


@cache
def templates() -> Templates:
    fio, _, _ = design_for_vehicle(load_vehicle("ctms_bus"))
    dc = np.diag(fio.sensor_bias_dc_gain())
    pipeline = load_model().pipeline.for_design((dc[0], dc[1]), fio.eigenvalues)
    return fault_templates(fio, pipeline, 500.0)


def noise(rng: np.random.Generator, n: int, kind: str, rms: float) -> np.ndarray:
    """(n, 2) healthy residual noise at RATE_HZ: white, or low-passed at 0.5 Hz like the
    judged residual (correlated over about a second)."""
    w = rng.standard_normal((n, 2))
    if kind == "coloured":
        sos = scipy.signal.butter(2, 0.5, fs=RATE_HZ, output="sos")
        w = scipy.signal.sosfilt(sos, w, axis=0)
        w = w / w[int(10 * RATE_HZ) :].std()
    return rms * w


# Known limit, not tested here: the fit after an alarm assumes white noise; in 0.5 Hz
# low-passed noise 3 of 12 step/ramp cases missed the +-0.5 s onset by 0.06-0.18 s.
RMS = {"white": 0.05, "coloured": 0.02}  # the healthy judged residual's rms is 0.008-0.031 m/s^2


@cache
def calibration(kind: str, target_per_h: float = 0.05) -> Calibration:
    """Scales and thresholds from 30 segments (2.5 h) of noise, seeds 1000+."""
    n = int(SEGMENT_S * RATE_HZ)
    xs = [noise(np.random.default_rng(1000 + i), n, kind, RMS[kind]) for i in range(30)]
    scale, threshold = {}, {}
    for k, sensor in enumerate(("sprung", "unsprung")):
        est = [segment_estimates(x[:, k], templates(), k) for x in xs]
        scale[sensor], threshold[sensor] = {}, {}
        for c in KINDS:
            scale[sensor][c] = healthy_scales([e[c] for e in est])
            stats = [np.nanmax((e[c] / scale[sensor][c][:, None]) ** 2 / 2, axis=0, initial=0.0) for e in est]
            threshold[sensor][c] = threshold_for_rate(stats, 30 * SEGMENT_S / 3600, target_per_h)["threshold"]
    return Calibration(WINDOWS_S, scale, threshold, target_per_h)


def with_fault(kind: str, k: int, shape: str, value: float, seed: int) -> np.ndarray:
    """Noise plus the residual's own response to a bias (``value`` [m/s^2]) or a drift
    (``value`` [m/s^2/s]) on sensor k from ONSET_S."""
    n = int(SEGMENT_S * RATE_HZ)
    x = noise(np.random.default_rng(seed), n, kind, RMS[kind])
    i0 = int(ONSET_S * RATE_HZ)
    tpl = templates().step[:, k] if shape == "step" else templates().ramp[:, k]
    response = np.empty(n - i0)
    m = min(len(tpl), n - i0)
    response[:m] = tpl[:m]
    if shape == "step":
        response[m:] = tpl[-1]
    else:  # after the template, a ramp's response grows at the rate (DC gain 1)
        response[m:] = tpl[-1] + (np.arange(1, n - i0 - m + 1) / RATE_HZ)
    x[i0:, k] += value * response
    return x


def run(x: np.ndarray, cal: Calibration) -> list:
    t = np.arange(len(x)) / RATE_HZ
    return sequential_test(x, t, [(0, len(x))], [(0.0, 0.0)], templates(), cal, RATE_HZ)


@pytest.mark.parametrize("kind", ["white"])
@pytest.mark.parametrize("k", [0, 1])
@pytest.mark.parametrize("size", [0.5, -0.2])
def test_step_found_dated_and_sized(kind: str, k: int, size: float) -> None:
    cal = calibration(kind)
    for seed in range(3):
        result = run(with_fault(kind, k, "step", size, 50 + seed), cal)
        first = result[k].first
        assert first is not None, f"seed {seed}: no alarm"
        assert first.alarm_s > ONSET_S
        assert abs(first.onset_s - ONSET_S) <= 0.5, first
        assert abs(first.size - size) <= 0.2 * abs(size), first
        assert result[1 - k].first is None, "the other sensor alarmed"


@pytest.mark.parametrize("kind", ["white"])
@pytest.mark.parametrize("k", [0, 1])
def test_ramp_found_dated_with_its_rate(kind: str, k: int) -> None:
    cal = calibration(kind)
    rate = 0.05  # [m/s^2/s]: 0.25 m/s^2 after 5 s
    for seed in range(3):
        first = run(with_fault(kind, k, "ramp", rate, 80 + seed), cal)[k].first
        assert first is not None and first.kind == "ramp", first
        assert abs(first.onset_s - ONSET_S) <= 0.5, first
        assert first.rate is not None and abs(first.rate - rate) <= 0.2 * rate, first


@pytest.mark.parametrize("kind", ["white", "coloured"])
def test_healthy_noise_stays_within_the_calibrated_rate(kind: str) -> None:
    """Fresh noise (seeds 5000+, apart from the calibration's), 20 segments of 300 s
    (1.7 h): the alarm count, two sensors, must be one a Poisson rate of 0.05/h allows
    (99.6 % quantile), where an uncalibrated h = 3 alarms often."""
    cal = calibration(kind)
    n = int(SEGMENT_S * RATE_HZ)
    x = np.concatenate([noise(np.random.default_rng(5000 + i), n, kind, RMS[kind]) for i in range(20)])
    segments = [(i * n, (i + 1) * n) for i in range(20)]
    t = np.arange(len(x)) / RATE_HZ
    hours = 20 * SEGMENT_S / 3600
    count = sum(len(r.alarms) for r in sequential_test(x, t, segments, [(0.0, 0.0)] * 20, templates(), cal, RATE_HZ))
    assert count <= scipy.stats.poisson.ppf(0.996, 0.05 * hours * 2)  # two sensors
    # The check can fail: a threshold too low is seen, on the first 4 segments already
    # (each of its many alarms is sized by a fit, which is what makes it slow).
    low = Calibration(WINDOWS_S, cal.scale, {s: dict.fromkeys(KINDS, 3.0) for s in cal.scale})
    few = segments[:4]
    loose = sum(len(r.alarms) for r in sequential_test(x, t, few, [(0.0, 0.0)] * 4, templates(), low, RATE_HZ))
    assert loose > count + 3


def same_result(a: SequentialResult, b: SequentialResult) -> bool:
    """Two results equal number for number: statistics, times, flags and alarms."""
    return (
        a.sensor == b.sensor
        and np.array_equal(a.time_s, b.time_s)
        and all(np.array_equal(a.statistic[c], b.statistic[c], equal_nan=True) for c in KINDS)
        and np.array_equal(a.flags, b.flags)
        and a.alarms == b.alarms
    )


def test_several_calibrations_at_once_give_each_its_own_run() -> None:
    """sequential_tests computes the window sums once for every calibration: each
    calibration's result is its own run's bit for bit, whether it freezes the baseline
    at another alarm than the first calibration, never alarms, or has other scales; over
    two segments, one with a body bias, from their warm-ups."""
    cal = calibration("white")
    n = int(SEGMENT_S * RATE_HZ)
    x = np.concatenate([with_fault("white", 0, "step", 0.5, 50), noise(np.random.default_rng(7), n, "white", 0.05)])
    t = np.arange(len(x)) / RATE_HZ
    segments, warmups = [(0, n), (n, 2 * n)], [(0.0, 0.0), (1.0, 2.0)]
    higher = replace(cal, threshold={s: {c: 1.5 * h for c, h in th.items()} for s, th in cal.threshold.items()})
    never = replace(cal, threshold={s: dict.fromkeys(KINDS, np.inf) for s in cal.threshold})
    rescaled = replace(cal, scale={s: {c: 1.1 * v for c, v in sc.items()} for s, sc in cal.scale.items()})
    cals = (cal, higher, never, rescaled)
    together = sequential_tests(x, t, segments, warmups, templates(), cals, RATE_HZ)
    assert len(together) == len(cals)
    for c, results in zip(cals, together, strict=True):
        alone = sequential_test(x, t, segments, warmups, templates(), c, RATE_HZ)
        assert all(same_result(a, b) for a, b in zip(alone, results, strict=True))
    # Not one run four times: the first two freeze at different alarms, the third never.
    first, other = together[0][0], together[1][0]
    assert first.alarms and other.alarms and np.argmax(first.flags) != np.argmax(other.flags)
    assert not np.array_equal(first.statistic["step"], other.statistic["step"], equal_nan=True)
    assert together[2][0].alarms == [] and not together[2][0].flags.any()


def test_committed_thresholds_load_and_are_sane() -> None:
    cal = load_calibration()
    doc = json.loads(calibration_path().read_text())
    assert doc["schema"] == SCHEMA and doc["rate_hz"] == RATE_HZ
    prov = doc["provenance"]
    assert prov["script"] == "benchmarks/calibrate_sequential.py" and prov["healthy_hours"] >= 2.0
    seeds = [s["seed"] for s in prov["scenarios"]]
    assert len(set(seeds)) == len(seeds) and min(seeds) >= 70000 and max(seeds) < 80000  # own seeds
    for sensor in ("sprung", "unsprung"):
        for c in KINDS:
            entry = doc["sensors"][sensor][c]
            # Never below what the healthy calibration drives reached, and a GLR h of a
            # few to some tens (z of 2.5-10), not a degenerate value.
            assert cal.threshold[sensor][c] >= entry["healthy_peak"]
            assert 3.0 < cal.threshold[sensor][c] < 60.0
            assert np.all(np.diff(cal.scale[sensor][c][5:]) < 0)  # longer windows: less spread
    bad = dict(doc, windows_s=doc["windows_s"][:-1])
    with pytest.raises(ValueError, match="window grid"):
        calibration_from_dict(bad)
    with pytest.raises(ValueError, match="schema"):
        calibration_from_dict(dict(doc, schema="x"))


@pytest.mark.slow
def test_on_a_diagnosis_a_wheel_bias_is_found_on_its_sensor(tmp_path) -> None:
    """Through the product: a simulated drive with a 0.3 m/s^2 wheel bias at 30 s
    (seed 90001, apart from calibration and benchmark), analysed by diagnose; the
    committed thresholds find it on the wheel within 6 s, dated to 1 s, and not on the body."""
    from suspscan.diagnosis.corner import diagnose
    from suspscan.evaluation.training import Scenario, write_scenario_log
    from suspscan.simulation.faults import Fault

    vehicle = load_vehicle("ctms_bus")
    s = Scenario("ctms_bus", "iso:B@60", "passive", 1.0, 1.0, (Fault("unsprung", "bias", 0.3, 30.0),), 90001, 40.0,
                 offsets=(0.05, -0.08), start_s=10.0)  # fmt: skip
    write_scenario_log(s, vehicle, tmp_path / "run.csv")
    d = diagnose(tmp_path / "run.csv", vehicle)
    fio, _, _ = design_for_vehicle(vehicle)
    tpl = fault_templates(fio, d.feature_pipeline, d.signals.sample_rate)
    body, wheel = sequential_test(d.judged, d.signals.time_s, d.signals.segments, d.warmups_s, tpl)
    assert body.first is None
    assert wheel.first is not None and 30.0 < wheel.first.alarm_s <= 36.0, wheel.first
    assert abs(wheel.first.onset_s - 30.0) <= 1.0 and abs(wheel.first.size - 0.3) <= 0.1, wheel.first
