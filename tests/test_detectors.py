"""The fault-kind detectors: each kind found on its own sensor and named, impacts left
alone, and a noise verdict that does not depend on the sample rate."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from suspscan.diagnosis.conditioning import Signals
from suspscan.diagnosis.corner import diagnose
from suspscan.diagnosis.detectors import hold_flags, min_noise_rate_hz, noise_band, spike_flags
from suspscan.diagnosis.verdict import VERDICT_DETECTORS
from suspscan.simulation.faults import Fault, fault_signal, parse_fault
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.roads import parse_road


def analysed(tmp_path: Path, vehicle, faults: list[str], road: str = "iso:B@80", rate: float = 500.0, **options):
    log = tmp_path / f"run{rate:g}.csv"
    simulate_log(vehicle, parse_road(road), log, 30.0, rate, faults=[parse_fault(f) for f in faults], seed=5, **options)
    return diagnose(log, vehicle)


KINDS = [
    ("noise:0.032/rtHz", "noise", {}),
    ("stuck", "stuck", {}),
    ("spikes:20", "spikes", {}),
    ("dropout:0.3", "dropout", {}),
    ("drift:0.05", "drift", {}),
    ("bias:0.5", "bias", {}),
    ("loss", "loss", {}),
    ("inversion", "inversion", {"gravity": True}),
]


@pytest.mark.parametrize("sensor", ["sprung", "unsprung"])
@pytest.mark.parametrize(("fault", "kind", "options"), KINDS, ids=[k[1] for k in KINDS])
def test_each_kind_is_found_on_its_own_sensor_and_named(tmp_path, genesis, sensor, fault, kind, options):
    if kind == "noise" and sensor == "unsprung":
        fault = "noise:0.32/rtHz"  # the wheel's target level
    d = analysed(tmp_path, genesis, [f"{sensor}:{fault}@10"], **options)
    other = "unsprung" if sensor == "sprung" else "sprung"
    v = d.verdicts[sensor]
    assert v.status == "fault" and v.kind == kind, (v.kind, v.detected_by)
    assert v.first_detection_s >= 9.9
    assert d.verdicts[other].status == "ok", d.verdicts[other]
    assert not d.intervals["verdict"][other]


def test_the_sizes_read_what_was_put_in(tmp_path, genesis):
    d = analysed(tmp_path, genesis, ["sprung:bias:0.5@8", "unsprung:noise:0.32/rtHz@8"])
    assert d.verdicts["sprung"].size == pytest.approx(0.5, abs=0.05)
    assert d.verdicts["sprung"].size_unit == "m/s^2"
    assert d.verdicts["unsprung"].size == pytest.approx(0.32, rel=0.25)
    assert d.verdicts["unsprung"].size_unit == "m/s^2/sqrt(Hz)"
    d = analysed(tmp_path, genesis, ["unsprung:drift:0.05@5"])
    assert d.verdicts["unsprung"].kind == "drift"
    assert d.verdicts["unsprung"].size == pytest.approx(0.05, rel=0.1)


@pytest.mark.parametrize("rate", [500.0, 1000.0])
def test_bumps_and_potholes_raise_no_alarm(tmp_path, genesis, rate):
    # A 0.07 m hump and a 0.04 m pothole every 10 s: short, high-energy events on both
    # sensors, not noise and not spikes.
    d = analysed(tmp_path, genesis, [], road="bumps@40", rate=rate)
    for sensor in ("sprung", "unsprung"):
        assert d.verdicts[sensor].status == "ok"
        assert all(not d.intervals[name][sensor] for name in VERDICT_DETECTORS if name in d.intervals)


def test_the_noise_verdict_does_not_depend_on_the_sample_rate(tmp_path, genesis):
    # One density, logged at three rates: the same verdict, the same level read.
    levels = []
    for rate in (200.0, 500.0, 1000.0):
        d = analysed(tmp_path, genesis, ["unsprung:noise:0.32/rtHz@10"], road="sine", rate=rate)
        v = d.verdicts["unsprung"]
        assert v.status == "fault" and v.kind == "noise" and "noise" in v.detected_by
        assert d.verdicts["sprung"].status == "ok"
        levels.append(v.size)
    assert max(levels) / min(levels) < 1.2, levels


def test_heavy_body_noise_is_named_at_100_500_and_1000_hz(tmp_path, genesis):
    # At 100 Hz the band above the wheel hop (34-45 Hz) is too narrow to split road from
    # noise: the whole band is read against higher limits, and the report says so. The
    # false-alarm budget raises the body's whole-band limit further (its healthy readings
    # on ISO D and E at speed): on ISO C at 60 km/h it reads about 0.46 m/s^2/sqrt(Hz), so
    # 0.32, found on the split band at 500 Hz and 1 kHz, is not found there, and 0.64 is.
    hop = genesis.natural_frequencies_hz()[1]
    assert noise_band(100.0, hop) is None and noise_band(200.0, hop) is not None
    assert 150.0 < min_noise_rate_hz(hop) < 200.0
    read = []
    low = analysed(tmp_path, genesis, ["sprung:noise:0.32/rtHz@10"], road="iso:C@60", rate=100.0)
    assert "noise" not in low.intervals or not low.intervals["noise"]["sprung"]
    for rate, level in ((100.0, 0.64), (500.0, 0.32), (1000.0, 0.32)):
        d = analysed(tmp_path, genesis, [f"sprung:noise:{level}/rtHz@10"], road="iso:C@60", rate=rate)
        v = d.verdicts["sprung"]
        assert v.status == "fault" and v.kind == "noise" and "noise" in v.detected_by, (rate, v)
        assert d.verdicts["unsprung"].status == "ok" and not d.intervals["verdict"]["unsprung"]
        assert any("reduced sensitivity" in w for w in d.warnings) == (rate == 100.0)
        read.append(v.size / level)
    assert max(read) / min(read) < 1.2, read
    # The same rates, healthy: no alarm from the whole-band reading on a rough road.
    d = analysed(tmp_path, genesis, [], road="iso:D@45", rate=100.0)
    assert {s: v.status for s, v in d.verdicts.items()} == {"sprung": "ok", "unsprung": "ok"}


def test_a_density_spec_is_a_standard_deviation_at_the_log_rate():
    f = parse_fault("unsprung:noise:0.13/rtHz@1")
    assert f.density and f.spec == "unsprung:noise:0.13/rtHz@1" and f.to_dict()["density"] is True
    assert "density" not in parse_fault("unsprung:noise:2@1").to_dict()
    t = np.arange(0, 20, 1 / 500)
    x, _ = fault_signal(np.zeros_like(t), t, [f], np.random.default_rng(0))
    assert np.std(x[t >= 1]) == pytest.approx(0.13 * math.sqrt(250), rel=0.03)
    with pytest.raises(Exception, match="only a noise level can be a density"):
        parse_fault("sprung:bias:0.5/rtHz@1")


def test_an_inversion_flips_the_sign():
    t = np.arange(0, 2, 0.01)
    x, truth = fault_signal(np.ones_like(t), t, [Fault("sprung", "inversion", None, 1.0)], np.random.default_rng(0))
    assert np.all(x[t < 1] == 1) and np.all(x[t >= 1] == -1) and truth.sum() == 100


def test_the_onset_is_dated_before_the_detection(tmp_path, genesis):
    # A bias shows in the judged residual through its dynamics: the change point of the
    # step response dates it; a flat line dates itself.
    d = analysed(tmp_path, genesis, ["sprung:bias:0.5@8", "unsprung:loss@12"], road="sine")
    bias, loss = d.verdicts["sprung"], d.verdicts["unsprung"]
    assert bias.onset_s == pytest.approx(8.0, abs=1.0) and bias.onset_s < bias.first_detection_s - 0.5
    assert loss.kind == "loss" and loss.onset_s == pytest.approx(12.0, abs=0.01)
    assert loss.onset_uncertainty_s == pytest.approx(1 / 500)  # a flat line is dated to a sample
    assert bias.onset_uncertainty_s >= 0.45  # at least the 0.5 Hz low-pass's delay


def test_random_events_are_dated_to_three_of_their_spacings(tmp_path, genesis):
    """Spikes come at random times (2 a second): the first one flagged only bounds the
    onset, by an exponential wait of mean 0.5 s."""
    d = analysed(tmp_path, genesis, ["sprung:spikes:20@10"])
    v = d.verdicts["sprung"]
    assert v.kind == "spikes" and v.onset_s >= 10.0
    assert 0.5 < v.onset_uncertainty_s < 5.0 and v.onset_s - v.onset_uncertainty_s < 10.0


def _signals(x: np.ndarray, rate: float) -> Signals:
    n = len(x)
    accel = np.column_stack([x, np.zeros(n)])
    return Signals(
        time_s=np.arange(n) / rate,
        accel=accel,
        valid=np.ones(n, dtype=bool),
        clipped=np.zeros((n, 2), dtype=bool),
        sample_rate=rate,
        segments=[(0, n)],
        channels={"sprung": "a", "unsprung": "b"},
    )


def test_a_spike_is_flagged_and_a_cusp_is_not():
    # A tyre that lands turns the wheel's acceleration round in one sample (a cusp); a
    # spike leaves the signal around it where it was.
    rate = 500.0
    t = np.arange(0, 2, 1 / rate)
    x = 0.2 * np.random.default_rng(1).standard_normal(len(t))
    x[500] += 20.0
    assert np.flatnonzero(spike_flags(_signals(x, rate))[:, 0]).tolist() == [500]
    cusp = 90.0 - 4000.0 * np.abs(t - 1.0)  # slopes of +-4000 m/s^3 meeting at 1 s
    assert not spike_flags(_signals(cusp, rate)).any()


def test_a_hold_is_flagged_on_exactly_its_samples():
    x = np.sin(np.arange(1000) * 0.05)
    x[300:320] = x[300]  # 20 equal samples
    x[600:603] = x[600]  # 3: too short to be a dropout
    flags = hold_flags(_signals(x, 500.0))[:, 0]
    assert np.flatnonzero(flags).tolist() == list(range(300, 320))
