"""The streamed corner verdict (suspscan.diagnosis.streamed_corner) equals
corner.diagnose's: every detector's and baseline's intervals and each sensor's status,
detectors, first detection and decided time, on every fixture corner and on a long log."""

from __future__ import annotations

import pytest
from streamed_logs import config_of, fixture_corners

import suspscan.api as suspscan_api
from suspscan.api import corner_vehicle
from suspscan.diagnosis.corner import diagnose
from suspscan.diagnosis.streamed_corner import diagnose_streamed
from suspscan.diagnosis.streaming import NotStreamableError


def assert_same_verdict(streamed, whole) -> None:
    for name, by_sensor in streamed.intervals.items():
        assert by_sensor == whole.intervals[name], name
    missing = set(whole.intervals) - set(streamed.intervals) - {"damper_gain"}
    assert not missing, missing
    for sensor, v in streamed.verdicts.items():
        w = whole.verdicts[sensor]
        for field in ("status", "decided", "decided_fraction", "detected_by", "first_detection_s", "undecided_reason"):
            assert getattr(v, field) == getattr(w, field), (sensor, field)


@pytest.mark.parametrize(("log", "corner"), fixture_corners(), ids=lambda c: getattr(c, "name", c))
def test_every_fixture_corner_streams_to_diagnoses_verdict(log, corner):
    vehicle = corner_vehicle(config_of(log), corner)
    whole = diagnose(log, vehicle)
    try:
        streamed = diagnose_streamed(log, vehicle)
    except NotStreamableError as err:
        pytest.skip(str(err))
    assert_same_verdict(streamed, whole)


DRIVES = {
    "bias, spikes, effects": ("iso:C@60", ["sprung:bias:0.5@40", "unsprung:spikes@70-90"], ("all",)),
    "stuck, dropout, noise": (
        "iso:D@40",
        ["unsprung:stuck@30-32", "sprung:dropout@50-70", "unsprung:noise:0.5@90"],
        (),
    ),
    "drift on rough road": ("iso:E@30", ["sprung:drift:0.05@20"], ("all",)),
}


EXPECTED = {
    "bias, spikes, effects": {"level", "sequential", "spikes", "svm"},
    "stuck, dropout, noise": {"dropout", "flat_line", "rate_of_change"},
    "drift on rough road": {"sequential"},
}
"""What must fire in each made drive, so that the equality above is not of empty lists."""


@pytest.mark.parametrize("name", DRIVES)
def test_made_drives_stream_to_diagnoses_verdict(name, tmp_path):
    """Two-minute drives at 500 Hz written as MCAP files (streamed by chunk groups), with
    faults every detector family sees; the detectors named must fire in both."""
    road, faults, effects = DRIVES[name]
    log = tmp_path / "drive.mcap"
    suspscan_api.simulate("genesis_coupe", road, log, duration=120.0, rate=500.0, faults=faults, seed=7,
                          effects=effects)  # fmt: skip
    vehicle = corner_vehicle("genesis_coupe")
    whole = diagnose(log, vehicle)
    streamed = diagnose_streamed(log, vehicle)
    assert_same_verdict(streamed, whole)
    fired = {d for v in whole.verdicts.values() for d in v.detected_by}
    assert fired >= EXPECTED[name], fired
