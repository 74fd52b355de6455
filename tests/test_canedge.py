"""Real CANedge logger files (ASAM MDF 4 bus logging, CSS Electronics' public examples):
listed and analyzed as a new user would, with their own DBCs; and one set of config keys
(``*_signal``) naming a CAN signal in MDF bus logging as in BLF, ASC and candump."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest
from typer.testing import CliRunner

from suspscan.cli import app
from suspscan.config.vehicle import Channels, load_vehicle
from suspscan.diagnosis.conditioning import condition
from suspscan.errors import SuspscanError
from suspscan.formats import FORMATS
from suspscan.formats.ingest import config_channels, default_channels, read_log, select_channels, vehicle_channels

ROOT = Path(__file__).parents[1]
CANEDGE = ROOT / "tests" / "data" / "public" / "canedge"
DBC = CANEDGE / "dbc"
CAR_CONFIG = ROOT / "suspscan" / "config" / "vehicles" / "genesis_coupe_car.toml"
CAR_LOG = CANEDGE / "3BA199E2" / "00000164" / "00000001-60FE3F04.MF4"
IMU = "gnss_imu.AccelerationX"  # the car's vertical axis (gravity on X, see the data README)

# Each copied log and the DBCs that decode it; 94C49784's J1939 traffic has no message of
# these DBCs (nor an IMU frame on 0x9), so its signals stay unknown.
LOGS = {
    "3BA199E2/00000164/00000001-60FE3F04.MF4": ["canmod-gps.dbc"],
    "3BA199E2/00000164/00000005-60FEB5A8.MF4": ["canmod-gps.dbc"],
    "2F6913DB/00000004/00000001.MF4": ["gnss.dbc"],
    "94C49784/00000005/00000002.MF4": ["gnss.dbc", "CSS-Electronics-SAE-J1939-DEMO.dbc"],
    "11111111/00000012/00000001.MF4": ["gnss.dbc", "CSS-Electronics-SAE-J1939-DEMO.dbc"],
}
EMPTY_GROUP_CHANNELS = 24  # CANedge's LIN and CAN error/remote-frame groups, empty in every file here

runner = CliRunner()


def _dbc_args(names: list[str]) -> list[str]:
    return [arg for name in names for arg in ("--dbc", str(DBC / name))]


def _handled(result) -> None:
    """A result (exit 0) or exactly one ``error:`` line with exit 2; never a traceback."""
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    assert "Traceback" not in result.output
    if result.exit_code == 2:
        assert [line for line in result.stderr.splitlines() if line.startswith("error:")] == [
            result.stderr.splitlines()[-1]
        ], result.stderr
        assert result.stderr.count("error:") == 1, result.stderr
    else:
        assert result.exit_code == 0, result.output


def _body_only_car(tmp_path: Path, dbc: list[str], key: str = "sprung_signal", name: str = IMU) -> Path:
    """A car config of one corner, FL, with a body sensor only, read from the IMU."""
    text = CAR_CONFIG.read_text()
    text = text[: text.index("[channels]")]
    dbc_line = f'dbc = "{(DBC / dbc[0]).as_posix()}"\n'
    config = tmp_path / "canedge_car.toml"
    config.write_text(f'{text}[channels]\n{key} = "{name}"\n{dbc_line}\n[corners.FL]\nsensors = ["sprung"]\n')
    return config


@pytest.mark.parametrize("name", LOGS)
def test_channels_lists_each_canedge_log_without_its_empty_groups(name):
    log = CANEDGE / name
    result = runner.invoke(app, ["channels", str(log), *_dbc_args(LOGS[name]), "--json"])
    _handled(result)
    assert result.exit_code == 0
    doc = json.loads(result.stdout)
    assert doc["schema"] == "suspscan.channels/1" and doc["format"] == "mdf4"
    assert all(t["count"] > 0 for t in doc["topics"])
    if name.startswith("94C49784"):
        # No frame the DBCs know: nothing to list but the empty groups, and a warning says why.
        assert doc["topics"] == [] and any("are not in the DBC" in w for w in doc["warnings"])
    else:
        assert IMU in {t["name"] for t in doc["topics"]}
    assert doc["hidden_empty"] == EMPTY_GROUP_CHANNELS
    everything = json.loads(
        runner.invoke(app, ["channels", str(log), *_dbc_args(LOGS[name]), "--json", "--all"]).stdout
    )
    assert everything["hidden_empty"] == 0
    assert len(everything["topics"]) == len(doc["topics"]) + EMPTY_GROUP_CHANNELS
    assert {t["name"] for t in everything["topics"] if t["count"] == 0} >= {"LIN_Frame.ID", "CAN_ErrorFrame.ErrorType"}
    table = runner.invoke(app, ["channels", str(log), *_dbc_args(LOGS[name])])
    assert table.exit_code == 0, table.output
    assert f"{EMPTY_GROUP_CHANNELS} empty channels hidden; --all lists them" in table.stdout
    assert "LIN_Frame.ID" not in table.stdout
    assert "LIN_Frame.ID" in runner.invoke(app, ["channels", str(log), *_dbc_args(LOGS[name]), "--all"]).stdout


@pytest.mark.parametrize("name", [n for n in LOGS if not n.startswith("94C49784")])
def test_the_imu_is_decoded_at_about_100_hz(name):
    doc = json.loads(runner.invoke(app, ["channels", str(CANEDGE / name), *_dbc_args(LOGS[name]), "--json"]).stdout)
    imu = next(t for t in doc["topics"] if t["name"] == IMU)
    assert 95 < imu["rate_hz"] < 105 and imu["type"].startswith("CAN 0x9 on CAN2, 10 bit")


def test_without_a_dbc_the_frames_are_listed_by_identifier():
    doc = json.loads(runner.invoke(app, ["channels", str(CAR_LOG), "--json"]).stdout)
    assert "CAN2:0x9" in {t["name"] for t in doc["topics"]} and doc["hidden_empty"] == EMPTY_GROUP_CHANNELS
    doc = json.loads(runner.invoke(app, ["channels", str(CANEDGE / "94C49784/00000005/00000002.MF4"), "--json"]).stdout)
    assert len(doc["topics"]) == 50 and all(t["type"].startswith("CAN frame, ") for t in doc["topics"])


@pytest.mark.parametrize("name", LOGS)
def test_analyze_each_canedge_log_with_its_imu_as_the_body_sensor(tmp_path, name):
    config = _body_only_car(tmp_path, LOGS[name])
    result = runner.invoke(
        app, ["analyze", str(CANEDGE / name), "--vehicle", str(config), *_dbc_args(LOGS[name]), "--out", str(tmp_path)]
    )
    _handled(result)
    if name.startswith("94C49784"):
        # No IMU frame in it: an error, never a verdict.
        assert result.exit_code == 2 and ("gnss_imu" in result.stderr or "none; 24 empty" in result.stderr)
    else:
        # A car's IMU on CAN, 10 bit at 0.125 m/s^2: the coarse quantum makes repeats
        # ordinary, and none of them is a dropout or a flat line (issue 28); no noise flag
        # either. Without a wheel sensor the verdict stays undecided, never a fault.
        assert result.exit_code == 0, result.output
        sensor = json.loads((tmp_path / "summary.json").read_text())["sensors"]["FL.sprung"]
        assert sensor["channel"] == IMU
        assert sensor["status"] == "undecided" and sensor["kind"] is None and sensor["first_detection_s"] is None


@pytest.mark.parametrize("name", [n for n in LOGS if not n.startswith("94C49784")])
def test_the_imu_quantum_is_read_from_each_canedge_log(name):
    recording = read_log(CANEDGE / name, [IMU], dbc=[DBC / d for d in LOGS[name]])
    imu = recording.channels[IMU]
    signals = condition(imu, imu, recording.first_ns)
    assert signals.quanta == (pytest.approx(0.125), pytest.approx(0.125))


def test_both_channels_named_give_a_verdict_on_the_short_car_log(tmp_path):
    name = "3BA199E2/00000164/00000005-60FEB5A8.MF4"
    args = ["--sprung", IMU, "--unsprung", "gnss_imu.AccelerationZ", "--out", str(tmp_path), "--json"]
    result = runner.invoke(
        app, ["analyze", str(CANEDGE / name), "--vehicle", "genesis_coupe", *_dbc_args(LOGS[name]), *args]
    )
    _handled(result)
    assert result.exit_code == 0
    summary = json.loads(result.stdout)
    assert summary["corners"]["rig"]["log"]["channels"] == {"sprung": IMU, "unsprung": "gnss_imu.AccelerationZ"}


# ------------------------------------------------------------ one set of config keys


@pytest.mark.parametrize("key", ["sprung_signal", "sprung_column"])
def test_the_signal_key_and_the_column_key_both_name_an_mdf_bus_signal(tmp_path, key):
    config = _body_only_car(tmp_path, LOGS[str(CAR_LOG.relative_to(CANEDGE))], key=key)
    result = runner.invoke(app, ["channels", str(CAR_LOG), "--vehicle", str(config), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["mapping"] == [
        {"corner": "FL", "sensor": "sprung", "selector": IMU, "found": True}
    ]


def test_config_keys_per_format():
    ch = Channels(sprung_column="body_col", sprung_signal="BODY.Acc", sprung="/imu.linear_acceleration.z")
    vehicle = load_vehicle("genesis_coupe")
    vehicle = replace(vehicle, channels=ch)
    assert config_channels(vehicle, FORMATS["mdf4"])["sprung"] == ("body_col", "BODY.Acc")
    for can in ("blf", "asc", "candump"):
        assert config_channels(vehicle, FORMATS[can])["sprung"] == ("BODY.Acc",)
    assert config_channels(vehicle, FORMATS["csv"])["sprung"] == ("body_col",)
    assert config_channels(vehicle, FORMATS["mcap"])["sprung"] == ("/imu.linear_acceleration.z",)
    assert config_channels(vehicle, FORMATS["mdf4"])["unsprung"] == ()
    # The column wins in MDF where both are named; suspscan's own names where none is.
    assert default_channels(vehicle, FORMATS["mdf4"]) == {"sprung": "body_col", "unsprung": "unsprung_accel"}
    signal_only = replace(vehicle, channels=Channels(sprung_signal=IMU))
    assert default_channels(signal_only, FORMATS["mdf4"])["sprung"] == IMU


def test_an_mdf_file_takes_the_column_or_the_signal_that_it_holds():
    genesis = load_vehicle("genesis_coupe")  # names the columns sprung_accel and the signals SUSP_ACCEL.*
    both = replace(genesis, channels=Channels(sprung_column="sprung_accel", sprung_signal=IMU))
    bus = read_log(CAR_LOG, dbc=[DBC / "canmod-gps.dbc"])
    assert vehicle_channels(both, bus)["sprung"] == IMU
    plain = read_log(ROOT / "fixtures" / "fig09_rect_bias.mf4")  # a non-bus MDF file: channels by name
    assert vehicle_channels(both, plain)["sprung"] == "sprung_accel"
    chosen, notes = select_channels(plain, genesis)
    assert chosen == {"sprung": "sprung_accel", "unsprung": "unsprung_accel"} and not notes
    signal_only = replace(genesis, channels=Channels(sprung_signal=IMU))
    with pytest.raises(SuspscanError, match="no unsprung-mass accelerometer"):
        select_channels(bus, signal_only)  # the body from the config; no wheel sensor in the log
    chosen, notes = select_channels(bus, signal_only, unsprung="gnss_imu.AccelerationZ")
    assert chosen["sprung"] == IMU and not notes


def test_a_can_imu_axis_without_gravity_is_warned_of_the_axis_that_carries_it(tmp_path):
    # The car's IMU carries gravity on X; selecting its Z axis names X, from the DBC's
    # sibling signals of the same message.
    name = "3BA199E2/00000164/00000005-60FEB5A8.MF4"
    config = _body_only_car(tmp_path, LOGS[name], name="gnss_imu.AccelerationZ")
    result = runner.invoke(
        app, ["analyze", str(CANEDGE / name), "--vehicle", str(config), *_dbc_args(LOGS[name]), "--out", str(tmp_path)]
    )
    assert result.exit_code == 0, result.output
    warnings = json.loads((tmp_path / "summary.json").read_text())["checked_alone"]["FL.sprung"]["warnings"]
    expected = "gravity is on gnss_imu.AccelerationX, not on the selected gnss_imu.AccelerationZ"
    assert any(expected in w for w in warnings)
