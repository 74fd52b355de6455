"""Logs that used to end in an internal error (exit 3) or in a silent wrong answer: each
case of the robust-input issue, through the real CLI entry point."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from suspscan.datatypes import SensorLog
from suspscan.formats import read_labels, write_log
from suspscan.formats.ingest import read_log
from suspscan.simulation.faults import fault_intervals, parse_fault

ROOT = Path(__file__).parents[1]
FIXTURES = ROOT / "fixtures"
PUBLIC = ROOT / "tests" / "data" / "public"
CHANNELS = {
    "sprung": "/suspension/sprung_imu.linear_acceleration.z",
    "unsprung": "/suspension/unsprung_imu.linear_acceleration.z",
}


def suspscan(*args: str | Path, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """The installed command line in a new process, as a user runs it."""
    return subprocess.run(
        [sys.executable, "-m", "suspscan", *map(str, args)], capture_output=True, text=True, cwd=cwd, check=False
    )


def one_error_line(result: subprocess.CompletedProcess, *parts: str) -> None:
    assert result.returncode == 2, result.stderr
    assert result.stderr.startswith("error: ") and result.stderr.count("\n") == 1, result.stderr
    assert "internal error" not in result.stderr
    for part in parts:
        assert part in result.stderr, result.stderr


def copy_alone(name: str, dest: Path) -> Path:
    """A fixture log copied without its labels sidecar."""
    src = FIXTURES / name
    target = dest / name
    (shutil.copytree if src.is_dir() else shutil.copy)(src, target)
    assert read_labels(target) is None
    return target


@pytest.mark.parametrize(
    "name", ["fig07_sine_bias.mcap", "fig08_sweep_bias.bag", "fig12_sweep_eval", "fig14_sweep_sprung_loss"]
)
@pytest.mark.slow
def test_simulated_logs_without_their_sidecar_are_analysed_and_evaluated(tmp_path, name, corner_of):
    log = copy_alone(name, tmp_path)
    result = suspscan("analyze", log, "--format", "json", "--json", "--quiet", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    summary = corner_of(json.loads(result.stdout))
    assert any(s["faulty"] for s in summary["sensors"].values())
    # The in-log label topic (a UInt8MultiArray) is the ground truth now.
    result = suspscan("evaluate", log, "--json", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["pooled"]["svm"]


def test_a_truncated_cdr_mcap_is_read_up_to_the_damage_with_a_warning_in_messages_and_seconds(tmp_path, corner_of):
    log = tmp_path / "cut.mcap"
    log.write_bytes((FIXTURES / "fig07_sine_bias.mcap").read_bytes()[:900_000])
    result = suspscan("analyze", log, "--format", "json", "--json", "--quiet", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    warning = next(w for w in corner_of(json.loads(result.stdout))["warnings"] if w.startswith("damaged MCAP file"))
    assert " messages, " in warning and " s of the log" in warning and "()" not in warning
    assert "truncated" in warning


def test_inject_on_a_truncated_mcap_names_the_reason(tmp_path):
    log = tmp_path / "cut.mcap"
    log.write_bytes((FIXTURES / "fig07_sine_bias.mcap").read_bytes()[:900_000])
    result = suspscan("inject", log, "--fault", "sprung:bias:1@2", "--out", tmp_path / "o.mcap")
    one_error_line(result, "cut.mcap: damaged MCAP file (")
    assert "()" not in result.stderr and not (tmp_path / "o.mcap").exists()


def chunk_offsets(path: Path) -> list[int]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return sorted(i.chunk_start_offset for i in summary.chunk_indexes)


def test_a_corrupted_zstd_chunk_is_skipped_with_a_warning(tmp_path):
    data = bytearray((FIXTURES / "fig07_sine_bias.mcap").read_bytes())
    at = chunk_offsets(FIXTURES / "fig07_sine_bias.mcap")[3] + 200
    data[at : at + 64] = bytes(64)
    log = tmp_path / "bad_chunk.mcap"
    log.write_bytes(bytes(data))
    rec = read_log(log, list(CHANNELS.values()))
    assert any("damaged MCAP chunk" in w and "skipped" in w for w in rec.warnings)
    full = read_log(FIXTURES / "fig07_sine_bias.mcap", list(CHANNELS.values()))
    kept = rec.channels[CHANNELS["sprung"]]
    assert 0 < len(kept.values) < len(full.channels[CHANNELS["sprung"]].values)
    assert suspscan("analyze", log, "--format", "json", "--quiet", cwd=tmp_path).returncode == 0


def test_a_bag_of_random_bytes_is_one_line(tmp_path):
    log = tmp_path / "random.bag"
    log.write_bytes(np.random.default_rng(1).bytes(5000))
    one_error_line(suspscan("channels", log), "random.bag: not a readable ROS 1 bag (")


def test_a_string_field_as_selector_names_its_type(tmp_path):
    result = suspscan(
        "analyze", FIXTURES / "fig07_sine_bias.mcap", "--sprung", "/suspension/sprung_imu.header.frame_id", cwd=tmp_path
    )
    one_error_line(result, "header.frame_id of sensor_msgs/msg/Imu is a string, not a number")


@pytest.fixture(scope="module")
def short_mcap(tmp_path_factory) -> Path:
    """A 10 s rig run at 200 Hz in MCAP, the fixtures' topics: inject rewrites a log
    message by message, which takes seconds on a fixture's 100,000."""
    from suspscan.api import simulate

    out = tmp_path_factory.mktemp("short") / "short.mcap"
    simulate("genesis_coupe", "sine", out, duration=10.0, rate=200.0)
    return out


@pytest.mark.slow
def test_faults_with_one_start_and_an_open_end_are_valid(tmp_path, short_mcap):
    faults = [parse_fault("sprung:bias:0.5@4"), parse_fault("sprung:noise:1@4-10"), parse_fault("sprung:drift@6-8")]
    assert fault_intervals(faults)["sprung"] == [(4.0, None)]
    out = tmp_path / "o.mcap"
    result = suspscan("inject", short_mcap, *[a for f in faults for a in ("--fault", f.spec)], "--out", out)
    assert result.returncode == 0, result.stderr
    assert read_labels(out)["intervals"]["sprung"] == [[4.0, None]]
    sim = tmp_path / "s.csv"
    result = suspscan("simulate", "--duration", "6", "--rate", "200", "--fault", "unsprung:loss@2", "--fault",
                      "unsprung:bias@2-3", "--out", sim, "--quiet")  # fmt: skip
    assert result.returncode == 0, result.stderr


@pytest.mark.slow
def test_a_fault_after_the_end_of_the_log_is_an_error(tmp_path, short_mcap):
    result = suspscan("inject", short_mcap, "--fault", "sprung:bias@400", "--out", tmp_path / "o")
    one_error_line(result, "starts at 400 s, after the end of the log")
    result = suspscan("simulate", "--duration", "5", "--fault", "sprung:bias@5", "--out", tmp_path / "s.csv")
    one_error_line(result, "after the end of the log (5.00 s)")


@pytest.mark.slow
def test_inject_accepts_the_slash_selector_form(tmp_path, short_mcap):
    out = tmp_path / "o.mcap"
    result = suspscan(
        "inject",
        short_mcap,
        "--sprung",
        "/suspension/sprung_imu/linear_acceleration/z",
        "--fault",
        "sprung:bias:1@2",
        "--out",
        out,
    )
    assert result.returncode == 0, result.stderr
    before = read_log(short_mcap, [CHANNELS["sprung"]]).channels[CHANNELS["sprung"]]
    after = read_log(out, [CHANNELS["sprung"]]).channels[CHANNELS["sprung"]]
    t = (before.log_ns - before.log_ns[0]) / 1e9
    assert np.allclose(after.values[t >= 2.01] - before.values[t >= 2.01], 1.0, atol=1e-3)


def test_channels_gives_no_rate_for_synthetic_stamps():
    result = suspscan("channels", PUBLIC / "rosbag2" / "mcap-split-wbag", "--json")
    assert result.returncode == 0, result.stderr
    doc = json.loads(result.stdout)
    assert all(t["rate_hz"] is None for t in doc["topics"])
    assert any("its log times give no rate" in w for w in doc["warnings"])


def test_a_duplicated_csv_column_names_both_positions(tmp_path):
    log = tmp_path / "dup.csv"
    log.write_text("time_s,sprung_accel,unsprung_accel,sprung_accel\n0,1,2,3\n0.01,1,2,3\n")
    one_error_line(suspscan("analyze", log), "column 'sprung_accel' appears twice (columns 2 and 4)")


def csv_log(path: Path, rate: float, columns: tuple[str, str] = ("sprung_accel", "unsprung_accel")) -> Path:
    n = int(20 * rate)
    t = np.arange(n) / rate
    rng = np.random.default_rng(2)
    accel = np.column_stack([0.3 * np.sin(2 * np.pi * 1.1 * t), 2.0 * np.sin(2 * np.pi * 9 * t)])
    accel += rng.normal(0, [0.02, 0.2], (n, 2))
    log = SensorLog(t, accel)
    fmt = "csv" if path.suffix == ".csv" else None
    channels = dict(zip(("sprung", "unsprung"), columns, strict=True)) if fmt else CHANNELS
    write_log(path, log, channels, [], {"schema": "suspscan.labels/1"}, fmt)
    path.with_name(path.name + ".labels.json").unlink()
    return path


@pytest.mark.slow
def test_a_velocity_or_position_field_is_refused_unless_forced(tmp_path, corner_of):
    log = csv_log(tmp_path / "speeds.csv", 200.0, ("body_velocity", "wheel_speed"))
    args = ("analyze", log, "--sprung", "body_velocity", "--unsprung", "wheel_speed", "--format", "json")
    one_error_line(suspscan(*args, cwd=tmp_path), "'body_velocity' is a CSV column whose name says 'veloc'")
    forced = suspscan(*args, "--force-channel", "--json", "--quiet", cwd=tmp_path)
    assert forced.returncode == 0, forced.stderr
    assert any("used anyway (--force-channel)" in w for w in corner_of(json.loads(forced.stdout))["warnings"])
    turtle = PUBLIC / "rosbag.js" / "example-lz4.bag"
    result = suspscan("analyze", turtle, "--sprung", "/turtle1/pose.x", "--unsprung", "/turtle1/pose.y", cwd=tmp_path)
    one_error_line(result, "'/turtle1/pose.x' is a field of turtlesim/msg/Pose whose name says 'pose'")


def test_a_30_hz_log_is_undecided_with_a_warning(tmp_path, corner_of):
    log = csv_log(tmp_path / "slow.csv", 30.0)
    result = suspscan("analyze", log, "--format", "json", "--json", "--quiet", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    s = corner_of(json.loads(result.stdout))
    assert all(x["status"] == "undecided" and not x["faulty"] for x in s["sensors"].values())
    assert any("below the 100 Hz" in w for w in s["warnings"])
    assert not [i for i in s["intervals"] if i["detector"] == "svm"]


def test_one_imu_for_both_sensors_is_warned_about(tmp_path, corner_of):
    log = csv_log(tmp_path / "one.mcap", 200.0)
    result = suspscan(
        "analyze",
        log,
        "--sprung",
        "/suspension/sprung_imu.linear_acceleration.z",
        "--unsprung",
        "/suspension/sprung_imu.linear_acceleration.y",
        "--format",
        "json",
        "--json",
        "--quiet",
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    assert any("both sensors are read from one topic" in w for w in corner_of(json.loads(result.stdout))["warnings"])


def test_batch_exits_2_when_logs_failed(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not a log")
    result = suspscan("batch", bad, "--out", tmp_path / "out", "--quiet", "--workers", "1")
    assert result.returncode == 2 and "failed: " in result.stderr and "internal error" not in result.stderr


@pytest.mark.parametrize(
    ("args", "part"),
    [
        (("analyze",), "Missing argument"),
        (("analyze", "x.mcap", "--bogus"), "No such option: --bogus"),
        (("design", "genesis_coupe", "--points", "1"), "--points"),
        (("nonsense",), "No such command"),
    ],
)
def test_usage_errors_are_one_error_line(args, part):
    one_error_line(suspscan(*args), part)


def test_no_test_reads_outside_the_repository():
    # A user's fresh clone has nothing beside it.
    for path in (ROOT / "tests").glob("*.py"):
        if path.name != Path(__file__).name:
            text = path.read_text()
            assert "ROOT.parent" not in text and "public-logs" not in text, path


@pytest.mark.parametrize("name", ["fig07_sine_bias.mcap", "fig08_sweep_bias.bag", "fig12_sweep_eval"])
def test_inject_names_a_missing_field(tmp_path, name):
    result = suspscan(
        "inject", FIXTURES / name, "--sprung", "/suspension/sprung_imu.linear_acceleration.w", "--fault",
        "sprung:bias@1", "--out", tmp_path / ("o" + Path(name).suffix),
    )  # fmt: skip
    one_error_line(result, name, "has no field linear_acceleration.w")


def test_a_labels_sidecar_without_intervals_is_one_line(tmp_path):
    log = tmp_path / "run.mcap"
    shutil.copy(FIXTURES / "fig07_sine_bias.mcap", log)
    (tmp_path / "run.mcap.labels.json").write_text('{"schema": "suspscan.labels/1"}')
    one_error_line(suspscan("analyze", log, "--format", "json", cwd=tmp_path), "no 'intervals' in the labels sidecar")
    (tmp_path / "run.mcap.labels.json").write_text("[1, 2]")
    one_error_line(suspscan("analyze", log, "--format", "json", cwd=tmp_path), "not a suspscan labels file")
