"""The streamed corner verdict (suspscan.diagnosis.streamed_corner) equals
corner.diagnose's: every detector's and baseline's intervals and each sensor's verdict
in every field (a fault's kind, size and onset too), on every fixture corner and on
made drives; the capture pass keeps only windows of the log, which hold the whole log's
samples there."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from streamed_logs import assert_same_series, config_of, fixture_corners, with_gap

import suspscan.api as suspscan_api
from suspscan.api import corner_vehicle
from suspscan.diagnosis.corner import described, diagnose
from suspscan.diagnosis.series import report_series
from suspscan.diagnosis.streamed_corner import CAPTURE_PAD_S, diagnose_streamed
from suspscan.diagnosis.streaming import NotStreamableError
from suspscan.diagnosis.verdict import DRIFT_FIT_S, KIND_SPAN_S, ONSET_SEARCH_S, SensorVerdict, VerdictInput


def _same(a, b) -> bool:
    nan = isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)
    return nan or a == b


def assert_same_verdict(streamed, whole) -> None:
    for name, by_sensor in streamed.intervals.items():
        assert by_sensor == whole.intervals[name], name
    missing = set(whole.intervals) - set(streamed.intervals) - {"damper_gain"}
    assert not missing, missing
    for sensor, v in streamed.verdicts.items():
        w = whole.verdicts[sensor]
        for field in dataclasses.fields(SensorVerdict):
            assert _same(getattr(v, field.name), getattr(w, field.name)), (sensor, field.name)
    assert_captured_as_whole(streamed, whole)


def assert_captured_as_whole(streamed, whole) -> None:
    """The capture holds the whole log's samples at its windows, and only those."""
    faults = [s for s, v in whole.verdicts.items() if v.status == "fault"]
    assert (streamed.verdict_input is None) == (not faults)
    if not faults:
        return
    v, w = streamed.verdict_input, whole.verdict_input
    rows = np.concatenate([np.arange(a, b) for a, b in streamed.captured])
    assert len(streamed.captured) <= len(faults) and len(v.sample_time_s) == len(rows)
    assert np.array_equal(v.sample_time_s, w.sample_time_s[rows])
    pairs = [(v.accel, w.accel), (v.residual.judged, w.residual.judged), (v.residual.lowpassed, w.residual.lowpassed),
             (v.residual.levels, w.residual.levels), (v.prepared["spikes"][1], w.prepared["spikes"][1]),
             (v.prepared["dropout"][1], w.prepared["dropout"][1])]  # fmt: skip
    for a, b in pairs:
        assert np.array_equal(a, b[rows], equal_nan=a.dtype.kind == "f")
    assert_rules_read_only(streamed.captured, whole)


def assert_rules_read_only(captured, whole) -> None:
    """The whole log's kinds, sizes and onsets stay the same with every sample outside
    the captured windows poisoned (1e6, every flag up): the rules read nothing there."""
    w = whole.verdict_input
    outside = np.ones(len(w.sample_time_s), dtype=bool)
    for a, b in captured:
        outside[a:b] = False
    poison = lambda x: np.where(outside[:, None], True if x.dtype == bool else 1e6, x)  # noqa: E731
    res = dataclasses.replace(w.residual, judged=poison(w.residual.judged), lowpassed=poison(w.residual.lowpassed))
    signals = dataclasses.replace(w.context.signals, accel=poison(w.accel))
    prepared = dict(w.prepared)
    for name in ("spikes", "dropout"):
        prepared[name] = (w.prepared[name][0], poison(w.prepared[name][1]))
    v = VerdictInput(dataclasses.replace(w.context, signals=signals, residual=res), prepared)
    again = described(v, {n: whole.intervals[n] for n in w.prepared}, whole.verdicts)
    for sensor, verdict in whole.verdicts.items():
        for field in dataclasses.fields(SensorVerdict):
            assert _same(getattr(again[sensor], field.name), getattr(verdict, field.name)), (sensor, field.name)


@pytest.mark.parametrize(("log", "corner"), fixture_corners(), ids=lambda c: getattr(c, "name", c))
def test_every_fixture_corner_streams_to_diagnoses_verdict(log, corner):
    vehicle = corner_vehicle(config_of(log), corner)
    whole = diagnose(log, vehicle)
    try:
        streamed = diagnose_streamed(log, vehicle, series=True)
    except NotStreamableError as err:
        pytest.skip(str(err))
    assert_same_verdict(streamed, whole)
    assert_same_series(streamed.series, report_series(whole))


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
    streamed = diagnose_streamed(log, vehicle, series=True)
    assert_same_verdict(streamed, whole)
    assert_same_series(streamed.series, report_series(whole))
    fired = {d for v in whole.verdicts.values() for d in v.detected_by}
    assert fired >= EXPECTED[name], fired


def test_a_fault_longer_than_the_kind_span_streams_to_diagnoses_kind_in_a_window(tmp_path):
    """Three minutes at 250 Hz, MCAP, with a gap (two segments): a wheel bias dated by
    the change-point fit, whose onset search reaches back across the gap, and later
    dropouts on the body sensor whose first span outlasts KIND_SPAN_S. Kinds and onsets
    equal diagnose's, and the capture keeps one window per sensor of the length the
    rules read, not the log."""
    made, log = tmp_path / "made.mcap", tmp_path / "drive.mcap"
    suspscan_api.simulate("genesis_coupe", "iso:C@60", made, duration=180.0, rate=250.0,
                          faults=["unsprung:bias:0.5@25", "sprung:dropout@106-178"], seed=1)  # fmt: skip
    with_gap(made, log, 15.0, 15.5)
    vehicle = corner_vehicle("genesis_coupe")
    whole = diagnose(log, vehicle)
    streamed = diagnose_streamed(log, vehicle, series=True)
    assert_same_series(streamed.series, report_series(whole))
    assert len(whole.signals.segments) == 2
    first = whole.intervals["dropout"]["sprung"][0]
    assert first[1] - first[0] > KIND_SPAN_S + 5.0, first
    assert [v.kind for v in whole.verdicts.values()] == ["dropout", "bias"]
    # Dated by the fit, not by a sequential alarm at the first detection.
    alarms = whole.verdict_input.residual.sequential[1].alarms
    assert all(a.alarm_s != whole.verdicts["unsprung"].first_detection_s for a in alarms)
    assert_same_verdict(streamed, whole)
    settle = max(whole.verdict_input.residual.settle_s)
    longest = (settle + ONSET_SEARCH_S + 2.0 + max(KIND_SPAN_S, settle + DRIFT_FIT_S) + 2 * CAPTURE_PAD_S) * 250.0 + 2
    (a0, b0), (a1, b1) = streamed.captured
    assert b0 - a0 <= longest and b1 - a1 <= longest and b0 < a1, (streamed.captured, longest)
    detected = whole.verdicts["unsprung"].first_detection_s
    assert detected - settle - ONSET_SEARCH_S - 2.0 < 15.0 < detected  # the onset search crosses the gap
