"""`suspscan analyze`: verdicts, the JSON summary, the HTML in a real browser, the PDF."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer as McapWriter
from rosbags.typesys import Stores, get_typestore
from typer.testing import CliRunner

from suspscan.cli import app
from suspscan.formats.ros import imu_messages

ROOT = Path(__file__).parents[1]
FIXTURES = ROOT / "fixtures"
PUBLIC = ROOT / "tests" / "data" / "public"
runner = CliRunner()


LAYOUT_CONFIGS = [c.stem for c in FIXTURES.glob("*.toml")]


def on_its_own_config(name: str) -> bool:
    """A layout's fixture, analysed on its example config (tests/test_layouts.py)."""
    return any(name.startswith(f"{c}_") for c in LAYOUT_CONFIGS)


LABELLED = sorted(
    p.name.removesuffix(".labels.json")
    for p in FIXTURES.glob("*.labels.json")
    if "corners" not in json.loads(p.read_text())  # the whole cars: tests/test_car.py
    and not on_its_own_config(p.name)
)
# The detection delay [s] each fault kind may take on its fixture, fixed here (not read
# from benchmarks/results/, so a regenerated benchmark cannot move the test):
# - bias: the level test confirms an offset once the 0.5 Hz low-pass has passed most of
#   the step and the confirmation window has filled; the 20-seed held-out spread of the
#   fixtures' bias scenarios was 1.7-2.9 s when this was written, and a delay past 3.5 s
#   is a regression, not noise;
# - loss: a flat line is dated from its first flat sample, so the delay is nil to within
#   a 10 ms step of the stamps;
# - noise: the noise test decides over a 1 s window, so the delay is about 1 s (0.998 s
#   over the 20 seeds), at most 1.1 s.
MAX_DELAY_S = {"bias": 3.5, "loss": 0.01, "noise": 1.1}


@pytest.mark.parametrize("name", LABELLED)
def test_every_fixture_is_diagnosed_as_its_labels_say(tmp_path, name, analyze, corner_of):
    """The right sensor at fault, the other OK, first detected at or after the onset and
    within its kind's MAX_DELAY_S; healthy fixtures OK. Labels come from the sidecar."""
    labels = json.loads((FIXTURES / f"{name}.labels.json").read_text())
    kinds = {f["sensor"]: f["kind"] for f in labels["faults"]}
    result, out = analyze(tmp_path, FIXTURES / name, "--format", "json")
    assert result.exit_code == 0, result.output
    s = corner_of(json.loads((out / "summary.json").read_text()))
    for sensor, spans in labels["intervals"].items():
        verdict = s["sensors"][sensor]
        assert verdict["status"] == ("fault" if spans else "ok"), (sensor, verdict)
        if spans:
            delay = verdict["first_detection_s"] - spans[0][0]
            assert 0.0 <= delay <= MAX_DELAY_S[kinds[sensor]], (sensor, kinds[sensor], delay)


def test_the_fixtures_cover_every_paper_scenario():
    faults = [json.loads((FIXTURES / f"{n}.labels.json").read_text())["faults"] for n in LABELLED]
    kinds = {(f["sensor"], f["kind"]) for fs in faults for f in fs}
    assert kinds == {(s, k) for s in ("sprung", "unsprung") for k in ("bias", "loss", "noise")}
    assert [] in faults  # and a healthy run


def test_limit_checking_sees_the_signal_loss_fixture(tmp_path, analyze, corner_of):

    result, out = analyze(tmp_path, FIXTURES / "fig14_sweep_sprung_loss", "--format", "json")
    s = corner_of(json.loads((out / "summary.json").read_text()))
    lc = next(c for c in s["comparison"] if c["detector"] == "limit_check")
    assert lc["sprung"]["flagged"] and lc["sprung"]["first_s"] == pytest.approx(7.0, abs=0.3)
    assert not lc["unsprung"]["flagged"]


def test_summary_validates_against_its_schema_and_is_deterministic(tmp_path, analyze, corner_of):
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads((ROOT / "docs" / "summary.schema.json").read_text())
    first, out1 = analyze(tmp_path / "a", FIXTURES / "fig08_sweep_bias.bag", "--format", "json")
    second, out2 = analyze(tmp_path / "b", FIXTURES / "fig08_sweep_bias.bag", "--format", "json")
    a, b = (json.loads((o / "summary.json").read_text()) for o in (out1, out2))
    jsonschema.validate(a, schema)
    a.pop("generated_at"), b.pop("generated_at")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert a["log"]["format"] == "ros1" and corner_of(a)["model"]["extrapolating"] is False
    assert list(a["sensors"]) == ["rig.sprung", "rig.unsprung"] and a["vehicle"]["corners"] == ["rig"]


def test_exit_codes_and_json_on_stdout(tmp_path, analyze):
    result, _ = analyze(tmp_path, FIXTURES / "fig09_rect_bias.csv", "--format", "json", "--fail-on-fault")
    assert result.exit_code == 1
    result = runner.invoke(
        app,
        [
            "analyze",
            str(FIXTURES / "fig09_rect_bias.csv"),
            "--out",
            str(tmp_path / "j"),
            "--format",
            "json",
            "--json",
            "--quiet",
        ],
    )
    assert result.exit_code == 0 and json.loads(result.stdout)["schema"] == "suspscan.summary/3"


@pytest.mark.parametrize("name", ["rosbag.js/example-lz4.bag", "rosbag2/sqlite3-talker", "rosbag2/mcap-talker"])
def test_analyze_on_a_log_without_accelerometers_is_a_clear_error(tmp_path, name, analyze):
    result, out = analyze(tmp_path, PUBLIC / name)
    assert result.exit_code == 2
    assert "no sprung-mass accelerometer channel found; give --sprung" in result.stderr
    assert result.stderr.count("\n") == 1 and not out.exists()


def script_topic_log(path: Path) -> None:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    t = np.arange(0, 12, 0.005)
    stamps = 1_700_000_000_000_000_000 + np.round(t * 1e9).astype(np.int64)
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start(profile="ros2", library="test")
        text, _ = ts.generate_msgdef("sensor_msgs/msg/Imu", ros_version=2)
        sid = w.register_schema("sensor_msgs/msg/Imu", "ros2msg", text.encode())
        topics = ["<script>alert(1)</script>", "/wheel_imu"]
        ids = [w.register_channel(topic, "cdr", sid) for topic in topics]
        values = [0.5 * np.sin(2 * np.pi * t) + (t > 6) * 0.5, 5 * np.sin(2 * np.pi * 9 * t)]
        streams = [imu_messages(2, stamps, v, "z", "imu") for v in values]
        for ns in stamps.tolist():
            for cid, msgs in zip(ids, streams, strict=True):
                w.add_message(cid, ns, bytes(ts.serialize_cdr(next(msgs), "sensor_msgs/msg/Imu")), ns)
        w.finish()


@pytest.mark.slow
def test_html_and_pdf_escape_log_strings(tmp_path, analyze, need):
    log = tmp_path / "xss.mcap"
    script_topic_log(log)
    result, out = analyze(
        tmp_path, log, "--sprung", "<script>alert(1)</script>.linear_acceleration.z", "--format", "html,pdf"
    )
    assert result.exit_code == 0, result.output
    html = (out / "report.html").read_text()
    assert "<script>alert(1)" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    need("pdftotext")
    text = subprocess.run(["pdftotext", str(out / "report.pdf"), "-"], capture_output=True, text=True).stdout
    assert "<script>alert(1)</script>.linear_acceleration.z" in text  # printed as text, not read as markup


def test_letter_paper(tmp_path, analyze, need):
    need("pdfinfo")
    result, out = analyze(tmp_path, FIXTURES / "healthy_sine", "--format", "pdf", "--paper", "letter")
    assert result.exit_code == 0
    info = subprocess.run(["pdfinfo", str(out / "report.pdf")], capture_output=True, text=True, check=True).stdout
    assert "letter" in info.lower()


def test_bad_options_are_usage_errors(tmp_path, analyze):
    result, _ = analyze(tmp_path, FIXTURES / "healthy_sine", "--format", "docx")
    assert result.exit_code == 2 and "--format" in result.stderr
    result, _ = analyze(tmp_path, FIXTURES / "healthy_sine", "--model", str(tmp_path / "none.json"))
    assert result.exit_code == 2 and "cannot read the model file" in result.stderr


def test_evaluate_scores_every_detector_against_the_labels():
    logs = [str(FIXTURES / "fig08_sweep_bias.bag"), str(FIXTURES / "healthy_sine")]
    result = runner.invoke(app, ["evaluate", *logs, "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    svm = data["pooled"]["svm"]
    assert svm["sprung"]["detected"] == 1 and svm["unsprung"]["detected"] == 1
    assert svm["sprung"]["false_alarms"] == 0 and svm["sprung"]["isolation_errors"] == 0
    assert data["pooled"]["limit_check"]["sprung"]["missed"] == 1  # it cannot see a 0.5 m/s^2 bias
    table = runner.invoke(app, ["evaluate", *logs])
    assert "limit_check" in table.stdout and "Delay median" in table.stdout


def test_evaluate_needs_labels(tmp_path):
    csv = tmp_path / "x.csv"
    csv.write_text("time_s,sprung_accel,unsprung_accel\n" + "".join(f"{k / 100},0.0,0.0\n" for k in range(600)))
    result = runner.invoke(app, ["evaluate", str(csv)])
    assert result.exit_code == 2 and "no labels" in result.stderr


def test_csv_time_column_and_unit_flags(tmp_path, analyze, corner_of):
    src = (FIXTURES / "fig09_rect_bias.csv").read_text().splitlines()
    lines = ["clock_ms" + src[0][len("time_s") :]]
    lines += [f"{float(r.split(',')[0]) * 1000:.3f}" + r[r.index(",") :] for r in src[1:]]
    log = tmp_path / "ms.csv"
    log.write_text("\n".join(lines) + "\n")
    result, out = analyze(tmp_path, log, "--time", "clock_ms", "--time-unit", "ms", "--format", "json")
    assert result.exit_code == 0, result.output
    s = corner_of(json.loads((out / "summary.json").read_text()))
    assert s["log"]["sample_rate_hz"] == 500.0 and s["sensors"]["sprung"]["faulty"]
