"""Conformance of every registered verdict detector: healthy drives stay clean, a fault
of its kind on one sensor flags that sensor and not the other, a detector that works
alone finds it on the sensor checked alone, and bad input gives a clean result or a
SuspscanError, never a crash. A new registry entry must name its fault in FAULT_OF."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from suspscan.config.vehicle import Vehicle, load_vehicle
from suspscan.datatypes import SENSORS, Channel
from suspscan.diagnosis.car import check_alone
from suspscan.diagnosis.conditioning import Signals, condition
from suspscan.diagnosis.corner import diagnose
from suspscan.diagnosis.evaluator import IntervalRule
from suspscan.diagnosis.types import Diagnosis
from suspscan.diagnosis.verdict import (
    VERDICT_DETECTORS,
    ResidualContext,
    budgeted_detectors,
    prepare_verdict,
    verdict_context,
    verdict_intervals,
)
from suspscan.errors import SuspscanError
from suspscan.formats import input_format
from suspscan.formats.ingest import default_channels, read_log
from suspscan.simulation.faults import FAULTS, parse_fault
from suspscan.simulation.logs import inject, simulate_log
from suspscan.simulation.roads import parse_road

FIXTURES = Path(__file__).parents[1] / "fixtures"
DURATION_S = 20.0
RATE_HZ = 500.0  # above the noise test's full band (190 Hz on Table I)
ONSET_S = 8.0

FAULT_OF = {
    # Levels well above each detector's limit on Table I's sensors (+-2 g body, +-50 g
    # wheel): a 1 m/s^2 bias against the level test's 0.3; the full scales 19.6 and
    # 490 m/s^2 exceeded by half; spikes 5 and 3 times the rate-of-change limit per
    # sample at 500 Hz (3.9 and 98 m/s^2); noise 3 and 5 times the 0.01 and 0.06
    # m/s^2/sqrt(Hz) limits; dropouts over 30 % of the time.
    "sequential": {"sprung": "bias:1", "unsprung": "bias:1"},
    "svm": {"sprung": "bias:1", "unsprung": "bias:1"},
    "level": {"sprung": "bias:1", "unsprung": "bias:1"},
    "flat_line": {"sprung": "stuck", "unsprung": "stuck"},
    "full_scale": {"sprung": "bias:30", "unsprung": "bias:750"},  # injected: see INJECTED
    "rate_of_change": {"sprung": "spikes:20", "unsprung": "spikes:300"},
    "noise": {"sprung": "noise:0.032/rtHz", "unsprung": "noise:0.32/rtHz"},
    "spikes": {"sprung": "spikes:20", "unsprung": "spikes:20"},
    "dropout": {"sprung": "dropout:0.3", "unsprung": "dropout:0.3"},
}
"""For each verdict detector, the fault-library fault of its kind it must find."""
INJECTED = {"full_scale"}
"""Faults put into the healthy drive's log by :func:`inject`, past the simulated
converter's saturation: a reading beyond full scale is a sensor whose real range exceeds
the configured one, which a simulated converter (saturating at it) never outputs."""
DETECTORS = list(budgeted_detectors())
"""Every detector that runs on any log: the damper-command gain test, which needs the
command channel and puts a gain on the pair, is tested in tests/test_damper_gain.py."""
ALONE = [name for name in DETECTORS if VERDICT_DETECTORS[name].alone]


@pytest.fixture(scope="module")
def vehicle() -> Vehicle:
    return load_vehicle("genesis_coupe")


@pytest.fixture(scope="module")
def drive(tmp_path_factory, vehicle):
    """A short simulated drive with one fault (or none) on one sensor, simulated and
    diagnosed once per (sensor, fault)."""
    done: dict[tuple[str, str, bool], tuple[Path, Diagnosis]] = {}
    folder = tmp_path_factory.mktemp("conformance")

    def get(sensor: str, fault: str, injected: bool = False) -> tuple[Path, Diagnosis]:
        if (sensor, fault, injected) not in done:
            log = folder / f"{sensor}_{fault.replace(':', '_').replace('/', '_')}_{injected}.csv"
            faults = [parse_fault(f"{sensor}:{fault}@{ONSET_S:g}")] if fault else []
            if injected:
                healthy, _ = get(sensor, "")
                inject(healthy, log, faults, default_channels(vehicle, input_format(healthy)))
            else:
                simulate_log(vehicle, parse_road("iso:B@80"), log, DURATION_S, RATE_HZ, faults=faults, seed=11)
            done[(sensor, fault, injected)] = log, diagnose(log, vehicle)
        return done[(sensor, fault, injected)]

    return get


def test_every_detector_names_a_fault_of_the_library():
    assert set(FAULT_OF) == set(budgeted_detectors()), "add the new detector's fault to FAULT_OF"
    for faults in FAULT_OF.values():
        assert {f.split(":")[0] for f in faults.values()} <= set(FAULTS)


@pytest.fixture(scope="module")
def healthy(drive, vehicle) -> list[Diagnosis]:
    """A simulated drive and two committed healthy fixtures (sine and rectangle profiles)."""
    return [drive("sprung", "")[1], *(diagnose(FIXTURES / name, vehicle) for name in ("healthy_sine", "healthy_rect"))]


@pytest.mark.parametrize("name", DETECTORS)
def test_healthy_drives_stay_clean(healthy, name):
    for d in healthy:
        assert d.intervals[name] == {"sprung": [], "unsprung": []}, (d.log.path, d.intervals[name])


@pytest.mark.parametrize("sensor", SENSORS)
@pytest.mark.parametrize("name", DETECTORS)
def test_a_fault_of_its_kind_flags_its_sensor_only(drive, name, sensor):
    _, d = drive(sensor, FAULT_OF[name][sensor], name in INJECTED)
    other = SENSORS[1 - SENSORS.index(sensor)]
    spans = d.intervals[name][sensor]
    assert spans and spans[0][0] >= ONSET_S - 0.1, (name, spans)
    assert d.verdicts[sensor].status == "fault" and name in d.verdicts[sensor].detected_by
    assert not d.intervals["verdict"][other], {n: d.intervals[n][other] for n in DETECTORS}


@pytest.mark.parametrize("sensor", SENSORS)
@pytest.mark.parametrize("name", ALONE)
def test_a_detector_that_works_alone_finds_it_on_a_sensor_checked_alone(drive, vehicle, name, sensor):
    for fault in ("", FAULT_OF[name][sensor]):
        log, _ = drive(sensor, fault, bool(fault) and name in INJECTED)
        selector = default_channels(vehicle, input_format(log))[sensor]
        check = check_alone(read_log(log, [selector]), selector, "rig", sensor, vehicle)
        assert list(check.intervals) == ALONE
        spans = check.intervals[name]
        if fault:
            assert spans and spans[0][0] >= ONSET_S - 0.1, spans
        else:
            assert spans == [], spans


def _signals(accel: np.ndarray, rate: float = RATE_HZ) -> Signals:
    """Signals as conditioning would give them for these samples (NaN invalid)."""
    n = len(accel)
    valid = np.isfinite(accel).all(axis=1) if n else np.zeros(0, dtype=bool)
    edges = np.diff(np.concatenate([[0], valid.astype(np.int8), [0]]))
    segments = list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True))
    clipped = np.zeros((n, 2), dtype=bool)
    return Signals(np.arange(n) / rate, accel, valid, clipped, rate, segments, {}, over_range=clipped.copy())


BAD = {
    "empty": np.zeros((0, 2)),
    "one_sample": np.zeros((1, 2)),
    "three_samples": np.array([[0.0, 1.0], [5.0, -3.0], [0.0, 1.0]]),
    "all_nan": np.full((400, 2), np.nan),
    "nan_holes": np.where(np.arange(400)[:, None] % 7 == 0, np.nan, np.sin(np.arange(400))[:, None] * [1.0, 4.0]),
    "constant": np.ones((40, 2)),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_gives_a_clean_result_never_a_crash(vehicle, case):
    signals = _signals(BAD[case])
    n = len(signals.time_s)
    residual = ResidualContext(
        window_time_s=np.empty(0),
        indicators=np.zeros((0, 2)),
        levels=np.zeros((n, 2), dtype=bool),
        judged=np.full((n, 2), np.nan),
        lowpassed=np.full((n, 2), np.nan),
        settle_s=(1.0, 1.0),
        step_response=np.zeros((2, 2)),
        judged_lowpass_hz=1.0,
    )
    ranges = (vehicle.sprung_range, vehicle.unsprung_range)
    limits = (vehicle.sprung_noise_limit, vehicle.unsprung_noise_limit)
    for res in (residual, None):
        v = prepare_verdict(verdict_context(signals, ranges, limits, 11.4, IntervalRule(), res))
        assert set(v.prepared) == set(DETECTORS if res else ALONE)
        intervals = verdict_intervals(v)
        # A few samples, none, or none valid: nothing to flag; a flat line needs 0.2 s.
        flagged = {name for name, per in intervals.items() if any(per.values())}
        assert flagged <= ({"flat_line"} if case == "constant" else set()), flagged


@pytest.mark.parametrize("values", [np.zeros(0), np.array([1.0]), np.full(50, np.nan)], ids=["empty", "one", "nan"])
def test_bad_channels_are_a_suspscan_error(values):
    ch = Channel("a", "std_msgs/Float64", np.arange(len(values), dtype=np.int64) * 2_000_000, values)
    with pytest.raises(SuspscanError):
        condition(ch, ch, 0)
