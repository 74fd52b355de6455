"""The whole car: four-corner configs, the full-car simulator and the parity equation
of four body sensors."""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import scipy.signal
from typer.testing import CliRunner

from suspscan.cli import app
from suspscan.config.car import CORNERS, load_car
from suspscan.config.vehicle import load_vehicle
from suspscan.diagnosis.parity import (
    OFFSET_SPEC,
    isolate,
    offset_limit,
    parity_baseline,
    parity_flags,
    parity_residual,
    parity_weights,
)
from suspscan.errors import ConfigError
from suspscan.model.observer import design_for_vehicle, residuals
from suspscan.simulation.faults import parse_fault
from suspscan.simulation.full_car import simulate_car
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road

ROOT = Path(__file__).parents[1]
SYMMETRIC = Path(__file__).parent / "data" / "cars" / "symmetric.toml"
BUILTIN = Path(__file__).parents[1] / "suspscan" / "config" / "vehicles" / "genesis_coupe_car.toml"
runner = CliRunner()


def test_a_four_corner_config_loads_with_its_axles_geometry_and_channels():
    car = load_car("genesis_coupe_car")
    assert list(car.corners) == list(CORNERS)
    fl, rr = car.corners["FL"], car.corners["RR"]
    assert fl.vehicle.sprung_mass == 374.03 and rr.vehicle.sprung_mass == 340.0  # Table I front, assumed rear
    # The centre of mass follows from the corner masses: 680 of 1428.06 kg on the rear axle.
    assert car.com_to_front == pytest.approx(2.82 * 680 / 1428.06)
    assert (fl.x, fl.y) == pytest.approx((car.com_to_front, 0.79))
    assert (rr.x, rr.y) == pytest.approx((car.com_to_front - 2.82, -0.795))
    assert fl.vehicle.channels.sprung == "/chassis/fl/body_imu.linear_acceleration.z"
    assert rr.vehicle.channels.unsprung_column == "unsprung_accel_rr"
    # A format 1 config is a car of one corner, rig.
    rig = load_car("genesis_coupe")
    assert list(rig.corners) == ["rig"] and rig.corners["rig"].vehicle.name == "genesis_coupe"
    assert load_car("genesis_coupe_car").corner("rl").vehicle.spring_stiffness == 25000.0


def _variant(tmp_path: Path, old: str, new: str) -> Path:
    text = BUILTIN.read_text()
    assert old in text
    path = tmp_path / "car.toml"
    path.write_text(text.replace(old, new))
    return path


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            "cg_height = 0.50",
            "cg_height = 0.50\ncenter_of_mass_to_front = 1.2",
            r"corner sprung masses put it at 1\.343",
        ),
        ("[corners.RR]", "[corners.RX]", r"unknown corner \[corners\.RX\]"),
        ("[corners.RR]", '[corners.RR]\nsensors = ["body"]', r"corners\.RR\.sensors: expected a list"),
        ("[corners.RR]", "[corners.RR]\nspring_stifness = 1", r"unknown key corners\.RR\.spring_stifness"),
        ("wheelbase = 2.82", "wheelbase = -2.82", r"body\.wheelbase: expected a positive value"),
        ("[axles.rear]\nsprung_mass = 340.0", "[axles.rear]\nsprung_mass = 340000.0", r"corners\.RL\].*sprung_mass"),
    ],
)
def test_a_bad_car_config_is_one_clear_error(tmp_path, old, new, message):
    with pytest.raises(ConfigError, match=message):
        load_car(_variant(tmp_path, old, new))


def test_a_corner_with_one_sensor_and_a_corner_override(tmp_path):
    path = _variant(tmp_path, "[corners.RR]", '[corners.RR]\nsensors = ["sprung"]\nsprung_range = 39.2266')
    car = load_car(path)
    assert car.corners["RR"].sensors == ("sprung",) and car.corners["FL"].sensors == ("sprung", "unsprung")
    assert car.corners["RR"].vehicle.sprung_range == 39.2266 and car.corners["RL"].vehicle.sprung_range == 19.6133
    with pytest.raises(ConfigError, match="a four-corner config"):
        load_vehicle(path)


@pytest.mark.slow
def test_the_textbook_full_car_loads_checks_and_is_diagnosed(tmp_path):
    """jazar_full_car (Jazar's full-car example, passive dampers): the centre of mass 1.40 m
    behind the front axle and 0.70 m from the left wheels, as the source states; on it a
    wheel bias is found by the FIO + SVM and a small body bias by parity."""
    from suspscan.diagnosis.car import diagnose_car

    car = load_car("jazar_full_car")
    assert car.sprung_mass == pytest.approx(840.0, abs=0.01) and car.com_to_front == pytest.approx(1.40, abs=0.01)
    assert car.corners["FL"].y == pytest.approx(0.70, abs=0.005)  # the centre of mass sits left of centre
    assert car.corners["FR"].y == pytest.approx(-0.75, abs=0.005)
    assert "Jazar" in car.source
    result = runner.invoke(app, ["check", "jazar_full_car"])
    assert result.exit_code == 0, result.output
    log = tmp_path / "jazar.mcap"
    faults = [("RL", parse_fault("unsprung:bias:0.5@6")), ("FR", parse_fault("sprung:bias:0.2@8"))]
    simulate_log(car, parse_road("iso:C@60+brake:4@12-14"), log, 20.0, 500.0, faults=faults, seed=4)
    cd = diagnose_car(log, car)
    status = {f"{c}.{s}": cd.status(c, s) for c in CORNERS for s in ("sprung", "unsprung")}
    assert status == {k: "ok" for k in status} | {"RL.unsprung": "fault", "FR.sprung": "fault"}
    assert cd.parity.isolated == ["FR"]


def test_check_prints_the_body_and_every_corner():
    result = runner.invoke(app, ["check", "genesis_coupe_car", "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert doc["schema"] == "suspscan.check_car/1" and list(doc["corners"]) == list(CORNERS)
    f = doc["body"]["frequencies_hz"]
    assert 1.0 < f["bounce"] < 1.5 and 1.0 < f["pitch"] < 1.6 and 1.2 < f["roll"] < 2.0
    assert doc["body"]["front_share"] == pytest.approx(748.06 / 1428.06)


@pytest.mark.parametrize("road", ["sine", "sweep"])
def test_in_pure_heave_a_symmetric_car_is_four_quarter_cars(road):
    car = load_car(SYMMETRIC)
    full = simulate_car(car, parse_road(road), 4.0, 500.0, controller="passive", seed=3)
    quarter = simulate(car.corners["FL"].vehicle, parse_road(road), 4.0, 500.0, controller="passive", seed=3)
    for name in CORNERS:
        error = np.abs(full.true_accel[name] - quarter.true_accel).max(axis=0)
        assert np.all(error <= 1e-4 * np.abs(quarter.true_accel).max(axis=0)), (name, error)
    assert np.abs(full.motion[:, 1:]).max() < 1e-12  # no pitch, no roll
    # Skyhook switches on the same velocities; the small differences in the states move
    # the switching instants (2.6 % of the peak measured on the sine road).
    sky = simulate_car(car, parse_road(road), 4.0, 500.0, controller="skyhook", seed=3)
    q_sky = simulate(car.corners["FL"].vehicle, parse_road(road), 4.0, 500.0, controller="skyhook", seed=3)
    assert np.abs(sky.true_accel["FL"] - q_sky.true_accel).max() <= 0.05 * np.abs(q_sky.true_accel).max()


def test_braking_pitches_the_nose_down_and_a_left_turn_rolls_to_the_right():
    car = load_car("genesis_coupe_car")
    sim = simulate_car(car, parse_road("sine:0.2+brake:6@2-4+left:4@6-8"), 10.0, 200.0, controller="passive")
    t = sim.time_s

    def early(name, start):  # the body sensor's mean over the event's first 0.3 s
        return sim.true_accel[name][(t >= start) & (t < start + 0.3), 0].mean()

    assert early("FL", 2.0) < 0 < early("RL", 2.0)  # nose down: the front drops, the rear lifts
    assert early("FR", 6.0) < 0 < early("FL", 6.0)  # left turn: the right side drops, the left lifts


def test_the_rear_wheels_follow_the_front_ones_and_the_tracks_are_coherent_at_long_waves():
    car = load_car("genesis_coupe_car")
    sim = simulate_car(car, parse_road("iso:C@72"), 10.0, 1000.0, controller="passive", seed=4)
    delay = round(2.82 / 20.0 * 1000.0)  # 72 km/h: 141 ms
    front, rear = sim.road["FL"], sim.road["RL"]
    lag = np.argmax(np.correlate(rear - rear.mean(), front - front.mean(), "full")) - (len(front) - 1)
    assert abs(lag - delay) <= 1
    f, coherence = scipy.signal.coherence(sim.road["FL"], sim.road["FR"], fs=1000.0, nperseg=4096)
    speed = 20.0
    long_waves = (f > 0.2) & (f < 0.5 * speed / 5.0)  # waves of 10 m and longer
    short_waves = (f > 8.0) & (f < 20.0)  # waves of 1-2.5 m
    assert coherence[long_waves].mean() > 0.8 and coherence[short_waves].mean() < 0.5


def test_parity_weights_annul_every_rigid_body_motion():
    car = load_car("genesis_coupe_car")
    g = car.body_geometry()
    w = parity_weights(g)
    np.testing.assert_allclose(w @ g, 0, atol=1e-12)
    assert np.max(np.abs(w)) == 1.0
    with pytest.raises(ValueError, match="four body sensors"):
        parity_weights(g[:3])


@pytest.mark.parametrize("road", ["iso:C@60", "iso:D@45+brake:6@10-12+left:4@14-17"])
@pytest.mark.slow
def test_parity_finds_a_small_body_bias_on_each_sensor_and_the_fio_residuals_name_it(road):
    car = load_car("genesis_coupe_car")
    rate = 500.0
    sim = simulate_car(car, parse_road(road), 20.0, rate, seed=5)
    body = np.column_stack([sim.measured[c][:, 0] for c in CORNERS])
    w = parity_weights(car.body_geometry())
    assert not parity_flags(parity_residual(body, w, rate), rate, w).any()  # healthy: no alarm
    # Every sensor at the edge of its spec, signed to add up in w^T o: still healthy.
    body = body + OFFSET_SPEC * np.sign(w)
    level = parity_residual(body, w, rate)
    assert abs(level).max() > 3 * OFFSET_SPEC  # a fixed limit of 0.1 would call this a fault
    assert not parity_flags(level, rate, w).any()
    fios = [design_for_vehicle(car.corners[c].vehicle)[0] for c in CORNERS]
    lowpass = scipy.signal.butter(2, 0.5, fs=rate, output="sos")
    onset = int(8 * rate)
    for i, name in enumerate(CORNERS):
        biased = body.copy()
        biased[onset:, i] += 0.2
        level = parity_residual(biased, w, rate)
        first = np.flatnonzero(parity_flags(level, rate, w))
        assert len(first) and onset <= first[0] <= onset + 2 * rate, name  # within 2 s
        # The body residual settles at -b for a bias b (Table I's DC gain, README).
        estimates = -np.array(
            [
                scipy.signal.sosfilt(
                    lowpass, residuals(fio, np.column_stack([biased[:, j], sim.measured[c][:, 1]]), rate)[:, 0]
                )
                for j, (c, fio) in enumerate(zip(CORNERS, fios, strict=True))
            ]
        )
        at = onset + int(2 * rate)  # 2 s after the onset
        start = np.array([parity_baseline(e, rate)[at] for e in estimates])  # the offsets, as the level's baseline
        assert isolate(level[at] - parity_baseline(level, rate)[at], estimates[:, at] - start, w)[0] == i, name


def test_an_offset_present_from_the_start_is_found_only_beyond_what_in_spec_offsets_sum_to():
    """A constant level (a rigid body at rest plus offsets) has no change: the offset
    limit alone judges it."""
    rate = 100.0
    w = parity_weights(load_car("genesis_coupe_car").body_geometry())
    assert 0.45 < offset_limit(w) < 0.55  # about four offsets of 0.1 on a near-rectangular layout, and 0.1
    rng = np.random.default_rng(0)
    noise = 0.01 * rng.standard_normal((2000, 4))
    in_spec = noise + OFFSET_SPEC * np.sign(w)  # the largest sum in spec
    assert not parity_flags(parity_residual(in_spec, w, rate), rate, w).any()
    beyond = in_spec.copy()
    beyond[:, 0] += 0.2 * np.sign(w[0])  # one sensor 0.3 off from the start
    flags = parity_flags(parity_residual(beyond, w, rate), rate, w)
    window = int(0.5 * rate)
    assert not flags[: window - 1].any() and flags[window - 1 :].all()  # from one averaging window on
    common = noise + 0.3 + np.linspace(0, 0.2, 2000)[:, None]  # a common offset and drift cancel
    assert not parity_flags(parity_residual(common, w, rate), rate, w).any()


def test_a_gap_leaves_parity_judging_the_rest_of_the_log():
    """A second of no data on one body sensor (NaN on the grid) is no level and no flag,
    and a bias after it is still found."""
    rate = 100.0
    w = parity_weights(load_car("genesis_coupe_car").body_geometry())
    body = 0.01 * np.random.default_rng(2).standard_normal((3000, 4))
    body[1000:1100, 2] = np.nan
    body[2000:, 1] += 0.2 * np.sign(w[1])
    level = parity_residual(body, w, rate)
    assert np.isnan(level[1050]) and np.isfinite(level[1200:]).all()
    flags = parity_flags(level, rate, w)
    assert not flags[:2000].any() and flags[2050:2500].all()


def test_the_parity_baseline_trails_a_warm_up_drift_and_takes_in_a_step_after_half_its_window():
    """Four in-spec drifts signed to add up in w^T o (0.05 m/s^2 each, 180 s time
    constant) move the level by about 0.2 m/s^2 over ten minutes, twice the limit, but
    slowly enough for the trailing baseline; a 0.2 m/s^2 step on one sensor is flagged
    from its onset until the baseline has taken it in, half the trailing window later."""
    rate = 20.0
    w = parity_weights(load_car("genesis_coupe_car").body_geometry())
    t = np.arange(0, 600, 1 / rate)
    rng = np.random.default_rng(1)
    drift = 0.05 * (1 - np.exp(-t / 180.0))[:, None] * np.sign(w)
    body = 0.01 * rng.standard_normal((len(t), 4)) + drift
    level = parity_residual(body, w, rate)
    assert abs(level[-1] - level[100]) > 0.18  # a baseline fixed at the start would flag it
    assert not parity_flags(level, rate, w).any()
    still = 0.01 * rng.standard_normal((len(t), 4))
    onset = int(200 * rate)
    still[onset:, 1] += 0.2 * np.sign(w[1])
    flags = parity_flags(parity_residual(still, w, rate), rate, w)
    first, last = np.flatnonzero(flags)[[0, -1]] / rate
    assert 200.0 <= first <= 201.0
    assert 225.0 <= last <= 235.0 and not flags[int(240 * rate) :].any()


@pytest.mark.slow
def test_a_car_log_holds_every_corner_and_each_corner_is_analysed_on_its_own(tmp_path):
    car = load_car("genesis_coupe_car")
    log = tmp_path / "car.mcap"
    doc = simulate_log(
        car, parse_road("iso:C@60"), log, 16.0, 500.0, faults=[("RL", parse_fault("sprung:bias:0.5@6"))], seed=2
    )
    assert doc["corners"]["RL"]["intervals"]["sprung"] == [[6.0, None]]
    listing = runner.invoke(app, ["channels", str(log), "--json"])
    topics = {t["name"] for t in json.loads(listing.stdout)["topics"]}
    assert topics == {f"/chassis/{c.lower()}/{s}_imu" for c in CORNERS for s in ("body", "wheel")}
    for name in CORNERS:
        result = runner.invoke(
            app,
            ["analyze", str(log), "--vehicle", "genesis_coupe_car", "--corner", name, "--out", str(tmp_path / name)]
            + ["--format", "json", "--json", "--quiet"],
        )
        assert result.exit_code == 0, result.output
        s = json.loads(result.stdout)
        assert list(s["corners"]) == [name] and list(s["sensors"]) == [f"{name}.sprung", f"{name}.unsprung"]
        summary = s["corners"][name]
        assert summary["log"]["channels"]["sprung"] == f"/chassis/{name.lower()}/body_imu.linear_acceleration.z"
        status = summary["sensors"]["sprung"]["status"]
        assert status == ("fault" if name == "RL" else "ok"), (name, summary["sensors"]["sprung"]["verdict"])
        assert summary["sensors"]["unsprung"]["status"] == "ok", name
    bad = runner.invoke(
        app, ["analyze", str(log), "--vehicle", "genesis_coupe_car", "--sprung", "/x.y", "--out", str(tmp_path / "x")]
    )
    assert bad.exit_code == 2 and "name one corner's channels; add --corner" in bad.output


@pytest.mark.slow
def test_a_body_sensor_alone_gets_the_integrity_checks_and_the_parity_check(tmp_path):
    """RL and RR have no wheel sensor: a bias on RL's body sensor is found by parity and
    put on it, a stuck RR body sensor by the flat-line test; healthy, both are undecided
    (no FIO + SVM judged them), never ok."""
    config = tmp_path / "car.toml"
    text = BUILTIN.read_text()
    for name in ("RL", "RR"):
        text = text.replace(f"[corners.{name}]", f'[corners.{name}]\nsensors = ["sprung"]')
    config.write_text(text)
    faults = [("RL", parse_fault("sprung:bias:0.3@6")), ("RR", parse_fault("sprung:stuck@9"))]
    for name, injected in (("faulty", faults), ("healthy", [])):
        log = tmp_path / f"{name}.mcap"
        simulate_log(load_car("genesis_coupe_car"), parse_road("iso:C@60"), log, 16.0, 500.0, faults=injected, seed=3)
        out = tmp_path / name
        # The reports of the faulty drive; the summary alone of the healthy one.
        formats = [] if name == "faulty" else ["--format", "json"]
        result = runner.invoke(app, ["analyze", str(log), "--vehicle", str(config), "--out", str(out), "--quiet",
                                     *formats])  # fmt: skip
        assert result.exit_code == 0, result.output
        s = json.loads((out / "summary.json").read_text())
        jsonschema.validate(s, json.loads((ROOT / "docs" / "summary.schema.json").read_text()))
        assert set(s["sensors"]) == {"FL.sprung", "FL.unsprung", "FR.sprung", "FR.unsprung", "RL.sprung", "RR.sprung"}
        alone = {k: s["sensors"][k] for k in ("RL.sprung", "RR.sprung")}
        assert {v["judged_by"] for v in alone.values()} == {"integrity checks"}
        assert all(s["sensors"][f"{c}.{x}"]["status"] == "ok" for c in ("FL", "FR") for x in ("sprung", "unsprung"))
        if name == "healthy":
            assert {v["status"] for v in alone.values()} == {"undecided"} and not s["parity"]["intervals"]
            assert "no wheel sensor" in alone["RL.sprung"]["verdict"]
        else:
            assert {v["status"] for v in alone.values()} == {"fault"}
            assert alone["RR.sprung"]["verdict"].startswith("FAULT: flat line from 9.0")
            assert {i["isolated_corner"] for i in s["parity"]["intervals"]} == {"RL"}
            assert 6.0 <= s["parity"]["intervals"][0]["start_s"] <= 8.0
        assert (out / "report.html").is_file() == (name == "faulty") and not (out / "RL").exists()


@pytest.fixture(scope="module")
def car_report(tmp_path_factory):
    """One whole-car analysis: a 0.5 m/s^2 bias on the RL wheel sensor and a 0.2 m/s^2
    one on the FR body sensor, too small for the FIO + SVM, which parity finds."""
    tmp = tmp_path_factory.mktemp("car")
    log = tmp / "car.mcap"
    faults = [("RL", parse_fault("unsprung:bias:0.5@6")), ("FR", parse_fault("sprung:bias:0.2@8"))]
    simulate_log(load_car("genesis_coupe_car"), parse_road("iso:C@60"), log, 18.0, 500.0, faults=faults, seed=6)
    out = tmp / "report"
    result = runner.invoke(
        app, ["analyze", str(log), "--vehicle", "genesis_coupe_car", "--out", str(out), "--format", "html,json,pdf"]
    )
    return result, out


@pytest.mark.slow
def test_analyze_on_the_whole_car_names_the_faulty_sensors(car_report):
    result, out = car_report
    assert result.exit_code == 0, result.output
    s = json.loads((out / "summary.json").read_text())
    assert s["schema"] == "suspscan.summary/3" and list(s["corners"]) == list(CORNERS)
    jsonschema.validate(s, json.loads((ROOT / "docs" / "summary.schema.json").read_text()))
    status = {k: v["status"] for k, v in s["sensors"].items()}
    assert status == {f"{c}.{x}": "ok" for c in CORNERS for x in ("sprung", "unsprung")} | {
        "RL.unsprung": "fault",
        "FR.sprung": "fault",
    }
    assert s["corners"]["FR"]["sensors"]["sprung"]["status"] == "ok"  # the FIO + SVM alone misses 0.2
    (interval,) = s["parity"]["intervals"]
    assert interval["isolated_corner"] == "FR" and 8.0 <= interval["start_s"] <= 10.0
    assert not any((out / c).exists() for c in CORNERS)  # one page, one PDF: a section per corner
    assert "FR.sprung (body): FAULT. The parity check" in result.output


@pytest.mark.browser
def test_the_car_page_renders_in_chromium_with_every_corner_and_its_plot(car_report, need):
    """One page: the top view, the table of sensors linking to each corner's section,
    and four interactive plots, each zoomed by its own corner's table of intervals."""
    chromium = need("chromium")
    playwright = pytest.importorskip("playwright.sync_api")
    _, out = car_report
    requests, errors = [], []
    ranges = "[0, 1, 2, 3].map(k => Bokeh.documents.map(d => d.get_model_by_name('time-' + k)).find(Boolean))"
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 1200, "height": 1000})
        page.on("request", lambda r: requests.append(r.url))
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto((out / "report.html").as_uri())
        page.wait_for_function("document.body.dataset.plotReadyMs !== undefined", timeout=60_000)
        natural = page.evaluate("document.getElementById('overview').naturalWidth")
        rows = page.locator("#sensors tbody tr").count()
        faults = page.locator("#sensors td.fault").all_inner_texts()
        links = page.locator("#sensors a").evaluate_all("els => els.map(e => e.getAttribute('href'))")
        sections = page.locator("section.corner h2").all_inner_texts()
        before = page.evaluate(f"{ranges}.map(r => [r.start, r.end])")
        page.locator("#corner-RL tr.zoom").first.click()
        after = page.evaluate(f"{ranges}.map(r => [r.start, r.end])")
        browser.close()
    assert not errors, errors
    assert all(u.startswith(("file:", "data:")) for u in requests), requests
    assert natural > 300 and rows == 8 and faults == ["FAULT", "FAULT"]
    assert set(links) == {f"#corner-{c}" for c in CORNERS}
    assert sections == [f"Corner {c}" for c in CORNERS]
    moved = [k for k in range(4) if after[k] != before[k]]
    assert moved == [CORNERS.index("RL")]  # only the RL plot zooms to its interval


@pytest.mark.parametrize("name", ["car_iso_c_fr_body_bias.mcap", "car_iso_b_rl_wheel_bias"])
@pytest.mark.slow
def test_the_car_fixtures_are_diagnosed_as_their_labels_say(tmp_path, name):
    fixture = Path(__file__).parents[1] / "fixtures" / name
    labels = json.loads(fixture.with_name(name + ".labels.json").read_text())
    result = runner.invoke(
        app, ["analyze", str(fixture), "--vehicle", "genesis_coupe_car", "--out", str(tmp_path), "--json", "--quiet"]
    )
    assert result.exit_code == 0, result.output
    sensors = json.loads(result.stdout)["sensors"]
    for corner, doc in labels["corners"].items():
        for sensor, spans in doc["intervals"].items():
            assert sensors[f"{corner}.{sensor}"]["status"] == ("fault" if spans else "ok"), (corner, sensor)


def test_batch_gives_a_whole_car_a_status_column_per_sensor(tmp_path):
    from suspscan.batch import run_batch

    fixture = Path(__file__).parents[1] / "fixtures" / "car_iso_c_fr_body_bias.mcap"
    (row,) = run_batch([fixture], "genesis_coupe_car", tmp_path, workers=1, formats=("json",))
    assert row["status"] == "ok", row["error"]
    header, values = (tmp_path / "summary.csv").read_text().splitlines()
    cells = dict(zip(header.split(","), values.split(","), strict=True))
    assert {k: v for k, v in cells.items() if k.endswith("_status") and "." in k} == {
        f"{c}.{s}_status": ("fault" if (c, s) == ("FR", "sprung") else "ok")
        for c in CORNERS
        for s in ("sprung", "unsprung")
    }


def test_the_car_pdf_lists_every_sensor_and_the_parity_check(car_report, need):
    _, out = car_report
    text = subprocess.run(
        [need("pdftotext"), "-layout", str(out / "report.pdf"), "-"], capture_output=True, text=True, check=True
    ).stdout
    words = " ".join(text.split())
    assert "Suspension accelerometer diagnosis: genesis_coupe_car" in words and "Cross-corner parity check" in words
    assert len(re.findall(r"\bFAULT\b", text)) >= 2 and "on the FR body sensor" in words
    # Each corner's own pages follow, in order.
    at = [words.index(f"Corner {c} ") for c in CORNERS]
    assert at == sorted(at) and words.count("Signals, residuals and fault indicators") == 4
