"""The damper command channel (issue 27, item 8): its config keys, the simulator's
writers, and the gain test of the body equation with the logged command. Logs are
written by the real writers; a log without the channel is diagnosed as before."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from suspscan import SuspscanError, api
from suspscan.config.vehicle import Vehicle, load_vehicle, parse_vehicle
from suspscan.diagnosis.damper_gain import (
    check_calibration,
    damper_gain_calibration,
    design,
    limit,
    named_sensors,
)
from suspscan.errors import ConfigError
from suspscan.formats.ingest import read_log
from suspscan.model.check import check_vehicle
from suspscan.report.common import corner_summary
from suspscan.simulation.faults import parse_fault
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.roads import parse_road

ROOT = Path(__file__).resolve().parent.parent
SUMMARY_SCHEMA = json.loads((ROOT / "docs" / "summary.schema.json").read_text())
COMMAND_TOPIC = "/suspension/damper_command.data"
BASE = (ROOT / "suspscan" / "config" / "vehicles" / "genesis_coupe.toml").read_text()


def commanded(unit_lines: str = "") -> Vehicle:
    """Table I with the damper command channel named, and ``unit_lines`` in [damper]."""
    text = BASE.replace("[channels]\n", f'[channels]\ndamper_command = "{COMMAND_TOPIC}"\n')
    if unit_lines:
        text += f"\n[damper]\n{unit_lines}\n"
    return parse_vehicle(text, origin="test.toml")


def drive(tmp_path: Path, vehicle: Vehicle, faults: list[str], name: str = "log.mcap") -> Path:
    out = tmp_path / name
    simulate_log(
        vehicle, parse_road("iso:C@60"), out, 40.0, 500.0, "skyhook",
        faults=[parse_fault(f) for f in faults], seed=95917, effects=("all",),
    )  # fmt: skip
    return out


@pytest.mark.parametrize(
    ("lines", "message"),
    [
        ('command_unit = "mA"', 'damper.command_unit: expected "N s/m" or "A"'),
        ('map = "linaer"', "did you mean 'linear'"),
        ('command_unit = "A"', "damper.command_range: a command in A needs its range"),
        ("command_range = [1.0, 1.0]", "damper.command_range: the two ends must differ"),
        ("bandwidth_hz = 0", "damper.bandwidth_hz: must be positive"),
        ("stroke = 1", "unknown key damper.stroke"),
    ],
)
def test_damper_section_refused_with_one_line(lines: str, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        commanded(lines)
    assert message in str(err.value) and str(err.value).startswith("test.toml: ")
    assert "\n" not in str(err.value)


def test_command_selector_checked() -> None:
    text = BASE.replace("[channels]\n", "[channels]\ndamper_command = 5\n")
    with pytest.raises(ConfigError, match="channels.damper_command"):
        parse_vehicle(text, origin="test.toml")


def test_current_command_maps_onto_the_control_range() -> None:
    v = commanded('command_unit = "A"\ncommand_range = [1.6, 0.3]')
    lo, hi = v.control_damping
    assert np.allclose(v.damper.control_damping(np.array([1.6, 0.3, 0.95, 2.0]), v.control_damping),
                       [lo, hi, 0.5 * (lo + hi), lo])  # fmt: skip
    assert np.allclose(v.damper.command_of(np.array([lo, hi]), v.control_damping), [1.6, 0.3])


def test_builtin_configs_name_no_command() -> None:
    v = load_vehicle("genesis_coupe")
    assert v.channels.damper_command is None and v.damper.unit == "N s/m"


@pytest.mark.parametrize("name", ["log.csv", "log.mcap", "log.bag"])
def test_simulate_writes_the_command(tmp_path: Path, name: str) -> None:
    v = commanded('command_unit = "A"\ncommand_range = [1.6, 0.3]')
    out = tmp_path / name
    doc = simulate_log(v, parse_road("sine"), out, 2.0, 200.0, "random", seed=3)
    selector = doc["channels"]["damper_command"]
    values = read_log(out, [selector]).channels[selector].values
    assert len(values) == 400 and values.min() >= 0.3 - 1e-9 and values.max() <= 1.6 + 1e-9
    assert len(np.unique(values)) > 2  # the random controller's levels, not a constant


def test_calibration_refused_for_another_design() -> None:
    doc = dict(damper_gain_calibration())
    assert check_calibration(doc) is doc
    other = {**doc, "design": {**design(), "window_s": 4.0}}
    with pytest.raises(SuspscanError, match="calibrated for another design.*calibrate_damper_gain.py"):
        check_calibration(other)
    with pytest.raises(SuspscanError):
        check_calibration({**doc, "schema": "suspscan.damper_gain/0"})
    with pytest.raises(SuspscanError, match="limit: expected a positive number"):
        check_calibration({k: v for k, v in doc.items() if k != "limit"})
    assert 0 < limit() < np.log(1.5)  # a 1.5x gain is beyond the calibrated limit


def test_gravity_names_the_sensor() -> None:
    # The wheel channel carried gravity and reads it as 1 g: the body is named.
    assert named_sensors(1.5, np.array([0.0, 0.02]), {"unsprung": "removed"}) == ("sprung",)
    # The body channel carried gravity and its level fits 1.5x: it is named.
    assert named_sensors(1.5, np.array([0.5 * 9.80665, 0.0]), {"sprung": "removed"}) == ("sprung",)
    # No gravity reading: the pair.
    assert named_sensors(1.5, np.array([0.0, 0.0]), {}) == ("sprung", "unsprung")
    # Both read 1 g: no sensor's gain explains the ratio, so none is named.
    assert named_sensors(1.5, np.array([0.01, -0.02]), {"sprung": "removed", "unsprung": "removed"}) == ()


def test_a_ratio_both_gravity_readings_contradict_is_a_warning_not_a_fault() -> None:
    from suspscan.diagnosis.damper_gain import DamperGainFits, DamperGainTest

    n = 6
    flagged = np.array([False, True, True, False, False, False])
    fits = DamperGainFits(
        np.arange(n, dtype=float), np.full(n, 1.3), np.ones(n), np.ones(n), np.zeros((n, 2)),
        np.ones(n, bool), flagged, np.full(n, 1.0), np.full(n, 1.3),
    )  # fmt: skip
    unnamed = DamperGainTest(fits, np.zeros((n, 2), bool))
    (note,) = unnamed.unexplained()
    assert "ratio of 1.30 in 2 windows" in note and "[damper]" in note
    assert DamperGainTest(fits, np.ones((n, 2), bool)).unexplained() == []


def test_clipped_samples_are_in_no_window(tmp_path: Path) -> None:
    from suspscan.diagnosis.corner import damper_signals
    from suspscan.diagnosis.damper_gain import WINDOW_S, damper_gain_fits

    v = commanded()
    signals, damper, _ = damper_signals(drive(tmp_path, v, []), v)
    whole = damper_gain_fits(signals, damper.control, v, limit())
    clipped = signals.clipped.copy()
    middle = np.searchsorted(signals.time_s, 20.0)
    clipped[middle : middle + 5, 0] = True  # 10 ms of the body reading at its range
    cut = damper_gain_fits(replace(signals, clipped=clipped), damper.control, v, limit())
    held = lambda f: (f.time_s - WINDOW_S <= 20.0) & (f.time_s >= 20.0)  # noqa: E731
    assert held(whole).any() and not held(cut).any()


def test_the_command_goes_onto_the_accelerations_header_clock() -> None:
    from suspscan.datatypes import Channel, Recording
    from suspscan.diagnosis.corner import _header_offset_s

    log = np.arange(0, 10_000_000_000, 1_000_000, dtype=np.int64)
    zeros = np.zeros(len(log))
    late = Channel("/imu.z", "sensor_msgs/msg/Imu", log, zeros, log - 20_000_000)  # received 20 ms after its stamp
    other = Channel("/clock.z", "sensor_msgs/msg/Imu", log, zeros, log - 100_000_000_000)  # another clock: not used
    rec = Recording("x.mcap", "mcap", (), {"a": late, "b": other}, int(log[0]))
    assert _header_offset_s(rec) == pytest.approx(-0.020)


def test_a_car_config_refuses_the_damper_command(tmp_path: Path) -> None:
    from suspscan.config.car import load_car

    text = (ROOT / "suspscan" / "config" / "vehicles" / "genesis_coupe_car.toml").read_text()
    path = tmp_path / "car.toml"
    path.write_text(text.replace("[channels]\n", '[channels]\ndamper_command = "/damper/{corner}/command.data"\n', 1))
    with pytest.raises(ConfigError, match="damper_command: the damper-command gain test is for one-corner"):
        load_car(path)


def test_gain_found_with_its_factor(tmp_path: Path) -> None:
    v = commanded()
    d = api.analyze(drive(tmp_path, v, ["sprung:gain:1.5@12"]), v)
    corner = d.corners["rig"]
    body, wheel = corner.verdicts["sprung"], corner.verdicts["unsprung"]
    assert body.status == wheel.status == "fault"
    assert body.kind == wheel.kind == "gain" and "damper_gain" in body.detected_by
    assert body.size == pytest.approx(1.5, abs=0.1)
    assert wheel.size == pytest.approx(1 / 1.5, abs=0.05)
    assert body.onset_s - body.onset_uncertainty_s <= 12.0 <= body.onset_s + body.onset_uncertainty_s
    # Neither channel carries gravity: the pair is named, with both readings of the factor.
    assert "both are named" in body.note
    summary = corner_summary(corner, check_vehicle(v))
    part = summary["damper_gain"]
    assert part["channel"] == COMMAND_TOPIC and len(part["findings"]) == 1
    assert part["findings"][0]["sensors"] == ["sprung", "unsprung"]
    assert part["findings"][0]["factors"]["sprung"] == pytest.approx(1.5, abs=0.1)
    # The corner's part against its definition, with the schema's $defs for its references.
    corner_schema = {**SUMMARY_SCHEMA, **SUMMARY_SCHEMA["$defs"]["corner"]}
    jsonschema.validate(json.loads(json.dumps(summary, default=float)), corner_schema)


def test_healthy_with_the_command_stays_ok(tmp_path: Path) -> None:
    v = commanded()
    corner = api.analyze(drive(tmp_path, v, []), v).corners["rig"]
    assert {s: x.status for s, x in corner.verdicts.items()} == {"sprung": "ok", "unsprung": "ok"}
    test = corner.verdict_input.prepared["damper_gain"]
    assert test.fits.decided.sum() > 10 and not test.fits.flagged.any()
    assert np.all(np.abs(np.log(test.fits.ratio[test.fits.decided])) < limit())


def test_log_without_the_command_unchanged(tmp_path: Path) -> None:
    plain = load_vehicle("genesis_coupe")
    log = drive(tmp_path, plain, ["sprung:gain:1.5@12"])
    before = api.analyze(log, plain).corners["rig"]
    # The config names the channel, the log lacks it: a warning, and the same diagnosis.
    after = api.analyze(log, commanded()).corners["rig"]
    assert "damper_gain" not in after.verdict_input.prepared
    assert any("damper command channel" in w for w in after.warnings)
    assert after.intervals == before.intervals
    assert after.verdicts == before.verdicts
    assert "damper_gain" not in corner_summary(after, check_vehicle(commanded()))


def test_no_command_keeps_the_registry_out(tmp_path: Path) -> None:
    v = replace(commanded(), channels=load_vehicle("genesis_coupe").channels)
    assert v.channels.damper_command is None


def test_check_says_a_gain_is_isolated_only_with_a_stated_gravity_reading() -> None:
    from suspscan.config.car import rig_car
    from suspscan.diagnosis.layout import decisions

    def gain_rows(v: Vehicle) -> dict[str, tuple[tuple[str, ...], bool]]:
        return {r.sensor: (r.detectors, r.isolated) for r in decisions(rig_car(v), ("gain",))}

    assert gain_rows(load_vehicle("genesis_coupe")) == {"sprung": ((), False), "unsprung": ((), False)}
    assert gain_rows(commanded()) == {"sprung": (("damper_gain",), False), "unsprung": (("damper_gain",), False)}
    pinned = replace(commanded(), unsprung_gravity="+g")
    assert gain_rows(pinned) == {"sprung": (("damper_gain",), True), "unsprung": (("damper_gain",), True)}
