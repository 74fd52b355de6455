"""``suspscan analyze`` on a log read in pieces (issue 29): the same summary and reports
as the whole read, but for the methods compared, which it does not run; when it streams,
and how it falls back; and what the reports draw, gathered from lagging blocks
(:class:`~suspscan.diagnosis.streamed_series.SeriesCapture`), equal to the whole arrays'."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from types import SimpleNamespace

import jsonschema
import numpy as np
import pytest
from streamed_logs import assert_same_series, copy_mcap
from typer.testing import CliRunner

import suspscan.api as suspscan_api
from suspscan.cli import app
from suspscan.diagnosis.series import report_series
from suspscan.diagnosis.streamed_series import SeriesCapture
from suspscan.diagnosis.streaming import NotStreamableError
from suspscan.errors import SuspscanError
from suspscan.report.common import STREAMED_NOT_COMPARED

FIXTURES = Path(__file__).parents[1] / "fixtures"
runner = CliRunner()


def summary_of(out: Path, log: Path, *flags: str) -> dict:
    result = runner.invoke(app, ["analyze", str(log), "--out", str(out), "--quiet", *flags])
    assert result.exit_code == 0, result.output
    return json.loads((out / "summary.json").read_text())


def without_comparison(s: dict) -> dict:
    s = {k: v for k, v in s.items() if k != "generated_at"}
    s["corners"] = {name: {k: v for k, v in c.items() if k != "methods_compared"} for name, c in s["corners"].items()}
    return s


@pytest.mark.parametrize("name", ["fig07_sine_bias.mcap", "healthy_sweep_json.mcap"])
def test_a_streamed_analysis_writes_the_whole_reads_summary_and_reports(tmp_path, name):
    streamed = summary_of(tmp_path / "streamed", FIXTURES / name, "--stream", "--format", "json,pdf")
    whole = summary_of(tmp_path / "whole", FIXTURES / name, "--no-stream", "--format", "json")
    assert without_comparison(streamed) == without_comparison(whole)
    jsonschema.validate(streamed, json.loads((FIXTURES.parent / "docs" / "summary.schema.json").read_text()))
    ((corner,),) = [list(streamed["corners"].values())]
    assert corner["methods_compared"]["not_run"] == STREAMED_NOT_COMPARED
    assert whole["corners"]["rig"]["methods_compared"]["methods"]
    text = subprocess.run(["pdftotext", str(tmp_path / "streamed" / "report.pdf"), "-"], capture_output=True,
                          text=True, check=True).stdout  # fmt: skip
    for sensor in streamed["sensors"].values():
        assert sensor["verdict"].split(" (")[0] in " ".join(text.split())


def test_auto_streams_an_mcap_log_from_the_threshold(monkeypatch):
    log = FIXTURES / "fig07_sine_bias.mcap"
    monkeypatch.setattr(suspscan_api, "STREAM_FROM_S", 10.0)
    assert suspscan_api.analyze(log).corners["rig"].streamed
    monkeypatch.setattr(suspscan_api, "STREAM_FROM_S", 30.0)  # the log lasts 25 s
    assert not suspscan_api.analyze(log).corners["rig"].streamed
    # A format the pieces do not save memory on is read whole, whatever its length.
    monkeypatch.setattr(suspscan_api, "STREAM_FROM_S", 0.0)
    assert not suspscan_api.analyze(FIXTURES / "fig08_sweep_bias.bag").corners["rig"].streamed


def test_a_log_the_pieces_refuse_is_read_whole_with_a_warning(monkeypatch):
    def refuse(path, *args, **kwargs):
        raise NotStreamableError(f"{path}: stamps that go backwards")

    monkeypatch.setattr(suspscan_api, "diagnose_streamed", refuse)
    monkeypatch.setattr(suspscan_api, "STREAM_FROM_S", 0.0)
    log = FIXTURES / "fig07_sine_bias.mcap"
    d = suspscan_api.analyze(log)
    assert not d.corners["rig"].streamed
    assert d.corners["rig"].warnings[-1] == f"read whole, not in pieces: {log}: stamps that go backwards"
    with pytest.raises(NotStreamableError):
        suspscan_api.analyze(log, stream="always")


def test_stream_refuses_in_one_line_what_it_cannot_take(tmp_path):
    bag = runner.invoke(app, ["analyze", str(FIXTURES / "fig08_sweep_bias.bag"), "--stream", "--out", str(tmp_path)])
    assert bag.exit_code == 2 and "only an MCAP log is read in pieces" in bag.output
    log = FIXTURES / "fig07_sine_bias.mcap"
    both = runner.invoke(app, ["analyze", str(log), "--stream", "--export", str(tmp_path / "x.mcap"),
                               "--out", str(tmp_path)])  # fmt: skip
    assert both.exit_code == 2 and "--export reads the log whole" in both.output
    with pytest.raises(SuspscanError, match="only a rig or one corner"):
        suspscan_api.analyze(FIXTURES / "car_iso_c_fr_body_bias.mcap", "genesis_coupe_car", stream="always")


def test_the_streamed_progress_rises_to_one():
    seen: list[float] = []
    suspscan_api.analyze(FIXTURES / "fig07_sine_bias.mcap", stream="always", progress=seen.append)
    assert seen[-1] == 1.0 and all(b >= a for a, b in zip(seen, seen[1:], strict=False))
    assert any(0.0 < f < 1.0 for f in seen)


def made_corner(n: int, rate: float, seed: int) -> SimpleNamespace:
    """A corner's arrays, as report_series reads them: three segments (NaN between),
    a spell of exact zeros and one of NaN within a segment's judged residual (ties and
    empty columns), an infinity, and many intervals of every length."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    accel, judged, low = (rng.normal(0.0, 1.0, (n, 2)) for _ in range(3))
    cuts = [(int(0.3 * n), int(0.32 * n)), (int(0.64 * n), int(0.65 * n))]
    for a, b in cuts:
        accel[a:b] = judged[a:b] = low[a:b] = np.nan
    judged[int(0.1 * n) : int(0.2 * n), 0] = 0.0
    judged[int(0.4 * n) : int(0.42 * n), 1] = np.nan
    low[int(0.7 * n), 0] = np.inf
    segments = [(0, cuts[0][0]), (cuts[0][1], cuts[1][0]), (cuts[1][1], n)]
    end = t[-1]
    starts = np.sort(rng.uniform(0.0, end, 40))
    sprung = [(float(a), float(min(end, a + w))) for a, w in zip(starts, rng.uniform(0.01, 0.3 * end, 40), strict=True)]
    wheel = [(a, min(end, b + 1.0)) for a, b in sprung[::4]]
    verdict = {"sprung": sprung, "unsprung": wheel}
    return SimpleNamespace(
        signals=SimpleNamespace(time_s=t, accel=accel, segments=segments, sample_rate=rate),
        judged=judged,
        scaled_lowpassed=low,
        intervals={"verdict": verdict, "svm": {"sprung": sprung[:5], "unsprung": []}, "level": verdict},
    )


@pytest.mark.parametrize(("n", "block", "lag"), [(90_000, 997, 5000), (90_000, 40_000, 0), (2_500, 300, 700)])
def test_the_series_capture_gives_the_whole_arrays_report_series(n, block, lag):
    """Blocks of several sizes, the judged ones lagging the others (as the judge stage
    holds them) and given only within the segments."""
    d = made_corner(n, 200.0, seed=block)
    stream = SimpleNamespace(n=n, start_s=0.0, sample_rate=200.0, segments=d.signals.segments)
    capture = SeriesCapture(stream, d.intervals)
    t = d.signals.time_s
    judged_to = 0

    def judged_upto(stop: int) -> list:
        nonlocal judged_to
        out = []
        for a, b in d.signals.segments:
            lo, hi = max(a, judged_to), min(b, stop)
            for s in range(lo, hi, block):
                e = min(hi, s + block)
                out.append(SimpleNamespace(judged=SimpleNamespace(start=s, judged=d.judged[s:e])))
        judged_to = max(judged_to, stop)
        return out

    for s in range(0, n, block):
        e = min(n, s + block)
        capture.signals(SimpleNamespace(start=s, time_s=t[s:e], accel=d.signals.accel[s:e]))
        capture.residuals([SimpleNamespace(start=s, lowpassed=d.scaled_lowpassed[s:e])])
        capture.judged(judged_upto(max(0, e - lag)))
    capture.signals(None)
    capture.residuals([])
    capture.judged(judged_upto(n))
    assert_same_series(capture.result(), report_series(d))


@pytest.mark.parametrize("every", [1, 4])
def test_the_streamed_diagnosis_holds_the_whole_ones_windows_and_warnings(tmp_path, every):
    """What the reports take besides the series: the windows, their indicators (off where
    a 50 Hz log leaves the FIO + SVM undecided) and SVM decisions, the warm-ups, the warnings."""
    made = tmp_path / "made.mcap"
    suspscan_api.simulate("genesis_coupe", "sine", made, duration=20.0, rate=200.0, faults=["sprung:bias:0.5@8"])
    log = copy_mcap(made, tmp_path / "run.mcap", lambda m, k, first: k % every == 0)  # every-th message kept
    streamed, whole = (suspscan_api.analyze(log, stream=s).corners["rig"] for s in ("always", "never"))
    assert streamed.streamed and not whole.streamed
    for name in ("time_s", "valid"):
        np.testing.assert_array_equal(getattr(streamed.features, name), getattr(whole.features, name))
    np.testing.assert_array_equal(streamed.indicators, whole.indicators)
    np.testing.assert_array_equal(streamed.decisions, whole.decisions)
    assert (streamed.warmups_s, streamed.warnings) == (whole.warmups_s, whole.warnings)
    assert (every > 1) == (whole.verdicts["sprung"].status == "undecided")


def test_a_still_car_at_a_coarse_quantum_gets_the_whole_reads_flat_line_notes(tmp_path):
    """A parked car: noise of 0.02 m/s^2 under a quantum of 0.125 m/s^2 holds one level
    for seconds, which the flat-line test leaves to the quantum and notes; the streamed
    warnings say so as the whole read's do."""
    from suspscan.datatypes import SensorLog
    from suspscan.formats import write_log

    rate, q = 100.0, 0.125
    t = np.arange(int(40 * rate)) / rate
    rng = np.random.default_rng(7)
    drive = np.where(t < 20.0, np.sin(2 * np.pi * 1.3 * t), 0.0)[:, None] * [1.0, 4.0]  # then parked
    accel = np.round((drive + 0.02 * rng.standard_normal((len(t), 2)) + 0.3) / q) * q
    log = tmp_path / "parked.mcap"
    channels = {"sprung": "/suspension/sprung_imu.linear_acceleration.z",
                "unsprung": "/suspension/unsprung_imu.linear_acceleration.z"}  # fmt: skip
    labels = {"schema": "suspscan.labels/1", "intervals": {"sprung": [], "unsprung": []}}
    write_log(log, SensorLog(t, accel, None, {}), channels, [], labels, "mcap")
    streamed, whole = (suspscan_api.analyze(log, stream=s).corners["rig"] for s in ("always", "never"))
    notes = [w for w in whole.warnings if "held one value" in w]
    assert notes and streamed.warnings == whole.warnings
