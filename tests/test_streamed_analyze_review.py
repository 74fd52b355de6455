"""What a cold review of the streamed ``suspscan analyze`` (issue 29) found differing
from the whole read, each fixed: channels the config does not name, detected as the whole
read detects them; the progress of a log the pieces refuse after the survey; the methods
compared's reason said once; and (a whole-read bug) each corner of a car its own labels."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from streamed_logs import copy_mcap

import suspscan.api as suspscan_api


@pytest.fixture(scope="module")
def renamed_log(tmp_path_factory) -> Path:
    """A 30 s rig log at 200 Hz whose topics are not the config's: the whole read detects them by name."""
    tmp = tmp_path_factory.mktemp("renamed")
    made = tmp / "made.mcap"
    suspscan_api.simulate("genesis_coupe", "iso:C@60", made, duration=30.0, rate=200.0,
                          faults=["sprung:bias:0.5@15"], seed=5)  # fmt: skip
    names = {"/suspension/sprung_imu": "/body_imu", "/suspension/unsprung_imu": "/wheel_imu"}
    return copy_mcap(made, tmp / "renamed.mcap", rename=lambda topic: names.get(topic, topic))


def test_a_streamed_log_whose_channels_are_detected_reads_as_the_whole_one(renamed_log, monkeypatch):
    # Cause: streamed_corner.diagnose_streamed takes named_channels() (the config's default selectors, never
    # None) as the channels, so it never detects them (select_channels) as diagnose's _read does: it raises
    # "no channel ... in the log" (a SuspscanError, not NotStreamableError: no fallback), and would drop the
    # "detected by name" notes.
    whole = suspscan_api.analyze(renamed_log, stream="never").corners["rig"]
    assert any("detected by name" in w for w in whole.warnings)
    monkeypatch.setattr(suspscan_api, "STREAM_FROM_S", 0.0)  # as a log of half an hour or more
    streamed = suspscan_api.analyze(renamed_log).corners["rig"]
    assert streamed.warnings == whole.warnings
    assert streamed.verdicts == whole.verdicts


def test_the_progress_of_a_log_the_pieces_refuse_after_the_survey_still_rises(tmp_path, monkeypatch):
    # Cause: api.analyze hands the same progress callback to diagnose_streamed, whose survey reports up to
    # 0.25 before _plan raises NotStreamableError (stamps going backwards), then to diagnose_car, whose
    # whole read starts again from 0.
    import json

    fixture = Path(__file__).parents[1] / "fixtures" / "healthy_sweep_json.mcap"
    log = tmp_path / "backwards.mcap"
    with open(log, "wb") as dst:
        writer = Writer(dst)
        writer.start(profile="", library="review")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        n = 0
        for rep in range(4):  # 100 s: the whole read reports several fractions
            with open(fixture, "rb") as src:
                for schema, channel, message in make_reader(src).iter_messages():
                    if schema.id not in schemas:
                        schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
                    if channel.id not in channels:
                        sid = schemas[schema.id]
                        channels[channel.id] = writer.register_channel(
                            channel.topic, channel.message_encoding, sid, dict(channel.metadata)
                        )
                    doc = json.loads(message.data)
                    if "header" in doc:
                        doc["header"]["stamp"]["sec"] += 30 * rep
                        if channel.topic == "/suspension/sprung_imu":
                            n += 1
                            if n == 20_000:  # one header stamp 50 ms back
                                stamp = doc["header"]["stamp"]
                                stamp["nanosec"] = max(0, stamp["nanosec"] - 50_000_000)
                    t = message.log_time + rep * 30 * 10**9
                    writer.add_message(channels[channel.id], t, json.dumps(doc).encode(), t, message.sequence)
        writer.finish()
    monkeypatch.setattr(suspscan_api, "STREAM_FROM_S", 0.0)
    seen: list[float] = []
    d = suspscan_api.analyze(log, progress=seen.append).corners["rig"]
    assert not d.streamed and d.warnings[-1].startswith("read whole, not in pieces:")
    assert seen[-1] == 1.0
    assert all(b >= a for a, b in zip(seen, seen[1:], strict=False)), seen


def test_each_corner_of_a_whole_car_gets_its_own_labels():
    # Cause (before issue 29, not of this change): corner.read_truth takes the last sidecar corner whose
    # channels are all in the recording, and diagnose_car hands every corner the one recording of all
    # corners' channels, so each corner gets RR's labels.
    log = Path(__file__).parents[1] / "fixtures" / "car_iso_c_fr_body_bias.mcap"
    car = suspscan_api.analyze(log, "genesis_coupe_car")
    alone = suspscan_api.analyze(log, "genesis_coupe_car", corner="FR", stream="never")
    assert alone.corners["FR"].truth["sprung"]  # the FR body bias is labelled
    assert car.corners["FR"].truth == alone.corners["FR"].truth


def test_the_streamed_report_says_not_run_once(tmp_path):
    # Cause: report.common.STREAMED_NOT_COMPARED begins with "not run:", and templates/corner.html.j2:58
    # (and report/pdf.py:198) put "Not run: " before it: the page reads "Not run: not run: the log was ...".
    from suspscan.report.write import write_reports

    log = Path(__file__).parents[1] / "fixtures" / "fig07_sine_bias.mcap"
    write_reports(suspscan_api.analyze(log, stream="always"), tmp_path, ["html"], "a4")
    text = " ".join((tmp_path / "report.html").read_text().split())
    assert "the log was analysed in pieces" in text
    assert "Not run: not run" not in text
