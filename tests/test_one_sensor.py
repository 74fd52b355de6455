"""A corner of one accelerometer (issue 28): a body IMU alone, a rig of one sensor, every
corner of a car by --corner; the onset never after the first detection; the vertical
axis checked against gravity."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from typer.testing import CliRunner

import suspscan
from suspscan import api
from suspscan.cli import app
from suspscan.config.car import load_car
from suspscan.config.vehicle import load_vehicle
from suspscan.datatypes import Channel
from suspscan.diagnosis import detectors
from suspscan.diagnosis.conditioning import STANDARD_GRAVITY, condition
from suspscan.diagnosis.verdict import SensorVerdict, verdict_text
from suspscan.report.write import write_reports
from suspscan.simulation.faults import parse_fault
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.roads import parse_road

ROOT = Path(__file__).resolve().parent.parent
SCHEMA = json.loads((ROOT / "docs" / "summary.schema.json").read_text())
BUILTIN = ROOT / "suspscan" / "config" / "vehicles"


def _one_sensor_config(tmp_path: Path, sensor: str) -> Path:
    """genesis_coupe with only ``sensor`` fitted (format 1)."""
    text = (BUILTIN / "genesis_coupe.toml").read_text()
    path = tmp_path / f"{sensor}_only.toml"
    path.write_text(text.replace("[sensors]", f'[sensors]\nfitted = ["{sensor}"]', 1))
    return path


@pytest.fixture(scope="module")
def body_rig(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    folder = tmp_path_factory.mktemp("body")
    config = _one_sensor_config(folder, "sprung")
    log = folder / "healthy.mcap"
    api.simulate(config, "iso:C@60", log, duration=15.0, gravity=True)
    return config, log


def test_a_format_1_config_names_its_fitted_sensors(tmp_path):
    car = api.as_car(_one_sensor_config(tmp_path, "sprung"))
    assert car.corners["rig"].sensors == ("sprung",)
    assert api.as_car("genesis_coupe").corners["rig"].sensors == ("sprung", "unsprung")
    bad = _one_sensor_config(tmp_path, "body")
    with pytest.raises(suspscan.SuspscanError, match=r"sensors\.fitted: expected a list"):
        api.as_car(bad)


def test_a_healthy_body_sensor_alone_is_undecided_and_its_reports_render(body_rig, tmp_path):
    config, log = body_rig
    cd = api.analyze(log, config)
    assert list(cd.alone) == ["rig.sprung"] and cd.corners == {}
    assert cd.status("rig", "sprung") == "undecided"
    s, files = write_reports(cd, tmp_path / "out", ["json", "html", "pdf"])
    jsonschema.validate(s, SCHEMA)
    assert s["sensors"]["rig.sprung"]["status"] == "undecided"
    assert s["log"]["path"] == str(log)
    assert "UNDECIDED" in (tmp_path / "out" / "report.html").read_text()
    assert (tmp_path / "out" / "report.pdf").read_bytes().startswith(b"%PDF")


def test_the_cli_analyses_a_body_sensor_alone(body_rig, tmp_path):
    config, log = body_rig
    result = CliRunner().invoke(
        app, ["analyze", str(log), "--vehicle", str(config), "--out", str(tmp_path / "r"), "--format", "json"]
    )
    assert result.exit_code == 0, result.output
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["sensors"]["rig.sprung"]["status"] == "undecided"
    undecided = CliRunner().invoke(
        app, ["analyze", str(log), "--vehicle", str(config), "--out", str(tmp_path / "u"), "--fail-on-undecided"]
    )
    assert undecided.exit_code == 1


@pytest.mark.parametrize(("sensor", "fault"), [("sprung", "stuck"), ("unsprung", "stuck"), ("sprung", "spikes")])
def test_a_fault_on_a_sensor_alone_is_a_fault(tmp_path, sensor, fault):
    config = _one_sensor_config(tmp_path, sensor)
    log = tmp_path / "faulty.csv"
    api.simulate(config, "iso:C@60", log, duration=12.0, faults=[f"{sensor}:{fault}@5"])
    cd = api.analyze(log, config)
    assert cd.status("rig", sensor) == "fault"
    s, _ = write_reports(cd, tmp_path / "out", ["json", "html"])
    jsonschema.validate(s, SCHEMA)
    assert s["sensors"][f"rig.{sensor}"]["verdict"].startswith("FAULT")
    result = CliRunner().invoke(
        app, ["analyze", str(log), "--vehicle", str(config), "--out", str(tmp_path / "r"), "--fail-on-fault"]
    )
    assert result.exit_code == 1, result.output


def test_every_corner_of_a_car_by_corner_whatever_its_sensors(tmp_path):
    text = (BUILTIN / "genesis_coupe_car.toml").read_text()
    config = tmp_path / "car.toml"
    config.write_text(text.replace("[corners.RR]", '[corners.RR]\nsensors = ["sprung"]', 1))
    log = ROOT / "fixtures" / "car_iso_c_fr_body_bias.mcap"
    for name in load_car(config).corners:
        cd = api.analyze(log, config, corner=name)
        assert list(cd.car.corners) == [name]
        status = cd.status(name, "sprung")
        if name == "RR":
            assert list(cd.alone) == ["RR.sprung"] and status in ("undecided", "fault")
        else:
            assert list(cd.corners) == [name] and status == ("fault" if name == "FR" else "ok")
    result = CliRunner().invoke(
        app, ["analyze", str(log), "--vehicle", str(config), "--corner", "RR", "--out", str(tmp_path / "r")]
    )
    assert result.exit_code == 0, result.output
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    jsonschema.validate(s, SCHEMA)
    assert list(s["sensors"]) == ["RR.sprung"] and s["corners"] == {}


def test_a_one_corner_car_of_one_body_sensor_is_analysed(tmp_path):
    """Format 2 with one corner and a body sensor only: no --corner needed."""
    text = (BUILTIN / "genesis_coupe_car.toml").read_text()
    head, _, rest = text.partition("[corners.FL]")
    fl = "[corners.FL]" + rest.split("[corners.FR]")[0]
    config = tmp_path / "one.toml"
    config.write_text(head + fl.replace("[corners.FL]", '[corners.FL]\nsensors = ["sprung"]', 1))
    cd = api.analyze(ROOT / "fixtures" / "car_iso_c_fr_body_bias.mcap", config)
    assert list(cd.alone) == ["FL.sprung"] and cd.status("FL", "sprung") == "undecided"


def test_an_onset_is_never_after_the_first_detection(tmp_path):
    """A bias the FIO + SVM detects, then dropouts: the dropout test names the kind, and
    its own onset rule (its first flag) lands after the SVM's first detection."""
    log = tmp_path / "bias_then_dropouts.csv"
    api.simulate("genesis_coupe", "iso:C@60", log, duration=25.0, faults=["sprung:bias:1.0@4", "sprung:dropout@15"])
    cd = api.analyze(log, "genesis_coupe")
    v = cd.corners["rig"].verdicts["sprung"]
    assert v.status == "fault" and v.kind == "dropout"
    assert v.first_detection_s < 15.0  # the case: detected before the dropouts began
    assert v.onset_s is not None and v.onset_s <= v.first_detection_s
    s, _ = write_reports(cd, tmp_path / "out", ["json"])
    own = s["corners"]["rig"]["sensors"]["sprung"]
    assert own["onset_s"] <= own["first_detection_s"]


def test_the_words_never_put_the_onset_after_the_detection():
    v = SensorVerdict("fault", [], 0.0, ("svm", "dropout"), 31.76, onset_s=55.2, kind="dropout")
    text = verdict_text(v, 60.0)
    assert "began at about 31.8 s" in text and "55.2" not in text and "detected at 31.76 s" in text
    earlier = SensorVerdict("fault", [], 0.0, ("svm",), 31.76, onset_s=30.0, kind="bias")
    assert "began at about 30.0 s" in verdict_text(earlier, 60.0)


def _imu(selector: str, t_ns: np.ndarray, values: np.ndarray) -> Channel:
    return Channel(selector, "sensor_msgs/msg/Imu", t_ns, values)


@pytest.mark.parametrize(
    ("x_level", "z_level", "warned"), [(STANDARD_GRAVITY, 0.0, True), (0.0, -STANDARD_GRAVITY, False)]
)
def test_gravity_on_another_axis_of_the_imu_is_named(x_level, z_level, warned):
    """An IMU on its side (gravity on x) is named; upside down (-g on z) is not this
    warning: it stays what it was (a fault from t = 0)."""
    rng = np.random.default_rng(0)
    t_ns = np.arange(0, 10_000_000_000, 2_000_000, dtype=np.int64)
    n = len(t_ns)
    topic = "/gnss_imu.linear_acceleration."
    x = _imu(topic + "x", t_ns, x_level + 0.05 * rng.standard_normal(n))
    y = _imu(topic + "y", t_ns, 0.05 * rng.standard_normal(n))
    z = _imu(topic + "z", t_ns, z_level + 0.05 * rng.standard_normal(n))
    wheel = Channel("/wheel.linear_acceleration.z", "sensor_msgs/msg/Imu", t_ns, 9.8 + rng.standard_normal(n))
    signals = condition(z, wheel, 0, axes={"sprung": (x, y)})
    named = [w for w in signals.warnings if "gravity is on" in w]
    if warned:
        assert named == [
            f"sprung: gravity is on {topic}x, not on the selected {topic}z; is the IMU mounted on its side? "
            "Select the vertical axis"
        ]
    else:
        assert named == []


def test_a_body_imu_alone_at_100_hz_keeps_its_bracket_mode_out_of_the_noise_test(tmp_path, monkeypatch):
    """A body sensor alone, logged at 100 Hz, is read on the whole noise band (34-45 Hz on
    this car), where its 40 Hz bracket mode lifts a healthy reading on ISO E far above
    the whole-band limit. Without a wheel sensor the road is read on the body's own
    wheel-hop band, and the limit follows it by ``ALONE_ROAD_RATIO``: with the factor of
    a pair's body (read on the wheel) the same drive is flagged (the 20 noise alarms in
    5 h of ``benchmarks/layouts_integrity.py`` before), and heavy noise is still found."""
    vehicle = replace(load_vehicle("mathworks_qcar"), fitted=("sprung",))

    def noise_intervals(faults: list) -> tuple[str, list]:
        log = tmp_path / f"drive{len(faults)}.mcap"
        simulate_log(
            vehicle, parse_road("iso:E@70"), log, 30.0, 100.0, "groundhook", faults, seed=71186, effects=("all",)
        )
        cd = api.analyze(log, vehicle)
        return cd.status("rig", "sprung"), cd.alone["rig.sprung"].intervals.get("noise", [])

    assert noise_intervals([]) == ("undecided", [])
    status, noise = noise_intervals([parse_fault("sprung:noise:1.5/rtHz@10")])
    assert status == "fault" and 10.0 <= noise[0][0] <= 12.0
    monkeypatch.setattr(detectors, "ALONE_ROAD_RATIO", detectors.WHOLE_BAND_ROAD_RATIO[0])
    assert noise_intervals([])[1]
