"""A ride-height (suspension deflection) sensor in the simulator, the fault library, the
log writers and ``inject`` (issue 28): its channel is the model's deflection, is written
by every writer that takes it and read back by suspscan's own reader, every fault kind
changes it as documented and is labelled, and logs without one are unchanged."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from suspscan import SuspscanError, api
from suspscan.config.car import load_car
from suspscan.config.vehicle import load_vehicle
from suspscan.datatypes import DEFLECTION, OUTPUTS, SensorLog
from suspscan.diagnosis.conditioning import quantum
from suspscan.formats import input_format, output_format, write_log
from suspscan.formats.canlog import DEFAULT_DBC
from suspscan.formats.ingest import default_channels, read_log
from suspscan.simulation.faults import DEFLECTION_ZERO, FAULTS, Fault, parse_fault
from suspscan.simulation.logs import faulty_deflection, inject, simulate_log
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road
from suspscan.simulation.sensors import RideHeightSensor, default_height_sensor

RATE, DURATION, START = 200.0, 2.0, 1.0  # a short run; faults from 1 s
LSB = 0.2 / 2**12  # the default sensor's step: 12 bits over +-0.1 m [m]
ROOT = Path(__file__).resolve().parent.parent

# Every format a ride-height channel is written to, by registry name and file name.
WRITTEN = {
    "csv": "log.csv",
    "mcap": "log.mcap",
    "mcap-json": "log.mcap",
    "mcap-ros1": "log.mcap",
    "ros1": "log.bag",
    "ros2-sqlite3": "bag",
    "ros2-mcap": "bag",
    "mdf4": "log.mf4",
    "mdf3": "log.mdf",
}


@pytest.fixture(scope="module")
def vehicle():
    return replace(load_vehicle("genesis_coupe"), fitted=OUTPUTS)


@pytest.fixture(scope="module")
def run(vehicle):
    return simulate(vehicle, parse_road("sine"), DURATION, RATE, seed=4)


def _column(path: Path, name: str) -> np.ndarray:
    rec = read_log(path, [name])
    return rec.channels[name].values


def _simulated(tmp_path: Path, vehicle, faults: list[str], name: str = "log.csv", **kw) -> tuple[Path, dict]:
    out = tmp_path / name
    doc = simulate_log(vehicle, parse_road("sine"), out, DURATION, RATE, faults=[parse_fault(f) for f in faults], **kw)
    return out, doc


def test_the_channel_is_the_models_deflection_on_a_noise_free_sensor(run):
    ideal = RideHeightSensor(0.1, noise_std=0.0, bits=0)
    values, truth = faulty_deflection(run, ideal, [], np.random.default_rng(0))
    np.testing.assert_array_equal(values, run.deflection)
    assert not truth.any()
    # The deflection is the state x[0] = z_s - z_u through the anti-alias filter: close to it.
    x0 = run.state[:, 0]
    assert np.max(np.abs(run.deflection - x0)) < 0.05 * np.max(np.abs(x0))
    # A sensor reading the static ride height reports it plus the deflection.
    offset, _ = faulty_deflection(run, replace(ideal, static_m=0.3), [], np.random.default_rng(0))
    np.testing.assert_allclose(offset, 0.3 + run.deflection, atol=1e-15)


def test_the_default_sensor_has_its_noise_steps_and_travel(vehicle, run):
    sensor = default_height_sensor(vehicle)
    assert (sensor.range, sensor.noise_std, sensor.bits, sensor.static_m) == (0.1, 2e-4, 12, 0.0)
    values, _ = faulty_deflection(run, sensor, [], np.random.default_rng(0))
    np.testing.assert_allclose(values / LSB, np.round(values / LSB), atol=1e-9)
    assert 1.5e-4 < np.std(values - run.deflection) < 2.5e-4
    # The converter saturates at the ends of travel.
    assert sensor.digitize(np.array([0.5, -0.5])).tolist() == [0.1, -0.1]


@pytest.mark.parametrize("fmt", list(WRITTEN))
def test_a_ride_height_channel_round_trips_through_each_writer(tmp_path, vehicle, run, fmt):
    spec = output_format(tmp_path / WRITTEN[fmt], fmt)
    channels = default_channels(vehicle, spec)
    assert list(channels) == ["sprung", "unsprung", DEFLECTION]
    deflection, _ = faulty_deflection(run, default_height_sensor(vehicle), [], np.random.default_rng(0))
    log = SensorLog(run.time_s, run.measured, None, {}, deflection=deflection)
    path = tmp_path / WRITTEN[fmt]
    write_log(path, log, channels, [], {"schema": "suspscan.labels/1"}, fmt)
    rec = read_log(path, list(channels.values()))
    got = rec.channels[channels[DEFLECTION]]
    f32 = fmt.startswith("mdf")  # MDF stores float32 channels, as a measurement tool does
    np.testing.assert_allclose(got.values, deflection, rtol=1e-6 if f32 else 0, atol=1e-9 if f32 else 0)
    # The message logs keep the stamps to the ns; CSV and MDF times are floats from the start.
    np.testing.assert_allclose(
        got.log_ns - got.log_ns[0], log.stamps_ns - log.start_ns, atol=0 if spec.selector_kind == "topic" else 1e3
    )
    np.testing.assert_allclose(rec.channels[channels["sprung"]].values, run.measured[:, 0], rtol=1e-6 if f32 else 0)
    if fmt.startswith(("mcap", "ros")):
        assert got.msgtype in ("std_msgs/msg/Float64", "std_msgs/Float64")
    if f32:
        assert got.unit == "m"


def test_the_accelerometers_are_those_of_a_run_without_a_ride_height_sensor(tmp_path, vehicle):
    with_height, doc = _simulated(tmp_path, vehicle, ["sprung:bias:0.5@1"], "with.csv")
    without, plain = _simulated(tmp_path, load_vehicle("genesis_coupe"), ["sprung:bias:0.5@1"], "without.csv")
    for name in ("sprung_accel", "unsprung_accel", "sprung_fault", "unsprung_fault"):
        np.testing.assert_array_equal(_column(with_height, name), _column(without, name))
    assert doc["intervals"] == {**plain["intervals"], DEFLECTION: []}
    assert DEFLECTION not in plain["intervals"] and DEFLECTION not in plain["channels"]
    assert doc["meta"]["sensors"][DEFLECTION] == {"range": 0.1, "noise_std": 2e-4, "bits": 12, "static_m": 0.0}


@pytest.fixture(scope="module")
def healthy(tmp_path_factory, vehicle) -> np.ndarray:
    path, _ = _simulated(tmp_path_factory.mktemp("healthy"), vehicle, [])
    return _column(path, "deflection")


def _expected(kind: str, x: np.ndarray, t: np.ndarray) -> np.ndarray | None:
    """A fault kind's documented effect on the healthy channel after its start, where it is
    one signal (the random kinds are checked by their statistics)."""
    after = t >= START
    held = x[np.argmax(after) - 1]
    return {
        "bias": x + 0.005,
        "gain": 1.5 * x,
        "drift": x + 0.001 * (t - START),
        "stuck": np.full_like(x, held),
        "loss": np.full_like(x, DEFLECTION_ZERO),
        "inversion": -x,
    }.get(kind)


@pytest.mark.parametrize("kind", list(FAULTS))
def test_each_fault_kind_changes_the_channel_as_documented_and_is_labelled(tmp_path, vehicle, healthy, kind):
    path, doc = _simulated(tmp_path, vehicle, [f"deflection:{kind}@{START:g}"])
    x = _column(path, "deflection")
    t = np.arange(len(x)) / RATE
    after = t >= START
    np.testing.assert_array_equal(x[~after], healthy[~after])  # untouched before its start
    assert doc["intervals"] == {"sprung": [], "unsprung": [], DEFLECTION: [[START, None]]}
    assert doc["faults"][0]["sensor"] == DEFLECTION and doc["faults"][0]["magnitude"] == FAULTS[kind].height_default
    assert not _column(path, "sprung_fault").any()  # the in-log labels are the accelerometers'
    expected = _expected(kind, healthy, t)
    if expected is not None:
        # Faults act before the converter: within one step of the healthy reading's fault.
        np.testing.assert_allclose(x[after], expected[after], atol=LSB * 1.6)
    elif kind == "noise":
        assert 0.0015 < np.std(x[after] - healthy[after]) < 0.0025  # 2 mm rms
    elif kind == "spikes":
        jumps = np.abs(x[after] - healthy[after])
        assert 0 < np.sum(jumps > 0.01) < 10 and np.all((jumps < LSB * 1.6) | (np.abs(jumps - 0.02) < LSB * 1.6))
    elif kind == "dropout":
        lost = x[after] == DEFLECTION_ZERO
        assert 0.05 < lost.mean() < 0.8
        np.testing.assert_array_equal(x[after][~lost], healthy[after][~lost])
    else:
        pytest.fail(f"no documented effect checked for {kind}")


def test_a_deflection_fault_spec_parses_with_its_units_in_metres():
    assert parse_fault("deflection:bias:0.005@5") == Fault(DEFLECTION, "bias", 0.005, 5.0)
    assert parse_fault("deflection:noise:0.001/rtHz@2-4") == Fault(DEFLECTION, "noise", 0.001, 2.0, 4.0, True)
    assert parse_fault("deflection:drift@1").magnitude == 0.001  # 1 mm/s, not 0.05 m/s^2/s
    assert parse_fault("sprung:bias@1").magnitude == 0.5  # the accelerometers' defaults are kept
    assert [FAULTS[k].unit_for(DEFLECTION) for k in ("bias", "noise", "drift", "spikes")] == ["m", "m", "m/s", "m"]
    with pytest.raises(SuspscanError, match=r"\[m\]"):
        parse_fault("deflection:bias:five@5")
    with pytest.raises(SuspscanError, match=r"sprung or unsprung \(or deflection"):
        parse_fault("height:bias@5")


def test_what_a_ride_height_channel_cannot_be_written_to_is_refused(tmp_path, vehicle):
    with pytest.raises(SuspscanError, match="not protobuf"):
        _simulated(tmp_path, vehicle, [], "log.mcap", fmt="mcap-protobuf")
    with pytest.raises(SuspscanError, match="fits no deflection sensor"):
        _simulated(tmp_path, load_vehicle("genesis_coupe"), ["deflection:bias@1"])


@pytest.mark.parametrize(("fmt", "name"), [("blf", "log.blf"), ("asc", "log.asc"), ("candump", "log.log")])
def test_a_ride_height_channel_round_trips_through_each_can_writer(tmp_path, vehicle, run, fmt, name):
    """A CAN log carries the ride height in a message of its own (``SUSP_HEIGHT`` of
    suspscan's DBC, in the default sensor's own step), a frame of it beside each frame of
    the accelerations, decoded with that DBC to the same values: a finer DBC step would
    hide the sensor's quantum, which the dropout test judges repeats by."""
    spec = output_format(tmp_path / name, fmt)
    channels = default_channels(vehicle, spec)
    assert channels[DEFLECTION] == "SUSP_HEIGHT.RideHeight"
    deflection, _ = faulty_deflection(run, default_height_sensor(vehicle), [], np.random.default_rng(0))
    log = SensorLog(run.time_s, run.measured, None, {}, deflection=deflection)
    path = tmp_path / name
    write_log(path, log, channels, [], {"schema": "suspscan.labels/1"}, fmt)
    rec = read_log(path, list(channels.values()), dbc=[DEFAULT_DBC])
    got = rec.channels[channels[DEFLECTION]]
    assert len(got.values) == len(run.time_s) and got.unit == "m"
    np.testing.assert_allclose(got.values, deflection, rtol=0, atol=1e-12)
    assert quantum(got.values) == pytest.approx(LSB)
    np.testing.assert_allclose(rec.channels[channels["sprung"]].values, run.measured[:, 0], rtol=0, atol=0.5e-3 + 1e-12)
    np.testing.assert_allclose(got.log_ns - got.log_ns[0], log.stamps_ns - log.start_ns, atol=1e3)


def test_a_ride_height_bias_in_a_blf_log_is_found(tmp_path, vehicle):
    out = tmp_path / "drive.blf"
    simulate_log(vehicle, parse_road("iso:B@60"), out, 20.0, 500.0, faults=[parse_fault("deflection:bias:0.02@8")])
    cd = api.analyze(out, vehicle)
    assert cd.status("rig", DEFLECTION) == "fault"
    assert cd.status("rig", "sprung") == cd.status("rig", "unsprung") == "ok"


@pytest.mark.parametrize("fmt", ["csv", "mcap", "ros1", "mdf4", "blf"])
def test_inject_adds_a_deflection_bias_to_a_written_log(tmp_path, vehicle, fmt):
    src, doc = _simulated(tmp_path, vehicle, [], WRITTEN.get(fmt, "log.blf"), fmt=fmt)
    dest = tmp_path / f"faulty{src.suffix}"
    dbc = [DEFAULT_DBC] if fmt == "blf" else None
    out = inject(src, dest, [parse_fault("deflection:bias:0.005@1")], doc["channels"], dbc=dbc)
    channels = doc["channels"]
    before, after = (read_log(path, list(channels.values()), dbc=dbc) for path in (src, dest))
    old, new = before.channels[channels[DEFLECTION]].values, after.channels[channels[DEFLECTION]].values
    t = (after.channels[channels[DEFLECTION]].log_ns - after.first_ns) / 1e9
    np.testing.assert_array_equal(new[t < 1], old[t < 1])
    # A CAN signal carries the biased value in the DBC's step, the sensor's own (LSB).
    np.testing.assert_allclose(new[t >= 1], old[t >= 1] + 0.005, atol=LSB / 2 + 1e-12 if dbc else 1e-9)
    for sensor in ("sprung", "unsprung"):  # no gravity taken off, nothing else touched
        np.testing.assert_array_equal(after.channels[channels[sensor]].values, before.channels[channels[sensor]].values)
    assert out["intervals"][DEFLECTION] == [[1.0, None]] and out["intervals"]["sprung"] == []
    assert input_format(dest).name == input_format(src).name


def test_inject_needs_the_ride_height_channel_for_a_deflection_fault(tmp_path):
    src, doc = _simulated(tmp_path, load_vehicle("genesis_coupe"), [])
    with pytest.raises(SuspscanError, match="ride-height channel"):
        inject(src, tmp_path / "out.csv", [parse_fault("deflection:bias@1")], doc["channels"])


def test_a_car_corner_with_a_ride_height_sensor_gets_its_channel(tmp_path):
    text = (ROOT / "suspscan/config/vehicles/genesis_coupe_car.toml").read_text()
    text = text.replace("[corners.FL]", '[corners.FL]\nsensors = ["sprung", "unsprung", "deflection"]')
    text = text.replace(
        'unsprung_column = "unsprung_accel_{corner}"',
        'unsprung_column = "unsprung_accel_{corner}"\ndeflection_column = "deflection_{corner}"',
    )
    config = tmp_path / "car.toml"
    config.write_text(text)
    car = load_car(config)
    out = tmp_path / "car.csv"
    faults = [("FL", parse_fault("deflection:bias:0.005@1"))]
    doc = simulate_log(car, parse_road("iso:C@60"), out, DURATION, RATE, faults=faults, seed=2)
    header = out.read_text().splitlines()[0].split(",")
    assert [h for h in header if h.startswith("deflection")] == ["deflection_fl"]
    assert doc["corners"]["FL"]["intervals"][DEFLECTION] == [[1.0, None]]
    assert DEFLECTION not in doc["corners"]["FR"]["intervals"]
    from suspscan.simulation.full_car import simulate_car

    sim = simulate_car(car, parse_road("iso:C@60"), DURATION, RATE, seed=2)
    x = _column(out, "deflection_fl")
    t = np.arange(len(x)) / RATE
    want = sim.deflection["FL"] + 0.005 * (t >= 1)
    assert np.std(x - want) < 3e-4  # the sensor's 0.2 mm noise and its steps
    assert np.std(sim.deflection["FL"]) > 1e-3 and set(sim.deflection) == {"FL", "FR", "RL", "RR"}
    # The other corners' accelerometers are those of a car without the sensor.
    plain = tmp_path / "plain.csv"
    simulate_log(load_car("genesis_coupe_car"), parse_road("iso:C@60"), plain, DURATION, RATE, seed=2)
    np.testing.assert_array_equal(_column(out, "sprung_accel_rr"), _column(plain, "sprung_accel_rr"))
    assert json.loads((tmp_path / "car.csv.labels.json").read_text())["corners"]["FL"]["channels"][DEFLECTION] == (
        "deflection_fl"
    )
