"""The sensor sets real cars carry: the FIO of each layout, `check` of it, and the layout
table of what each can decide (issue 28)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from suspscan import api
from suspscan.config.car import load_car, rig_car
from suspscan.config.vehicle import load_vehicle
from suspscan.diagnosis.layout import LONE_ACCELEROMETER, decisions, layout_limits, observable, smallest_found
from suspscan.model.observer import check_assumptions, design_for_outputs, design_for_vehicle
from suspscan.simulation.faults import FAULTS

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"
LAYOUTS = [
    ("sprung",),
    ("unsprung",),
    ("deflection",),
    ("sprung", "deflection"),
    ("unsprung", "deflection"),
    ("sprung", "unsprung", "deflection"),
]


@pytest.fixture(scope="module")
def genesis():
    return load_vehicle("genesis_coupe")


@pytest.mark.parametrize("outputs", LAYOUTS, ids="+".join)
def test_theorem_1_applies_to_every_layout_and_the_fault_transfer_is_diagonal(genesis, outputs):
    fio, model, fault = design_for_outputs(genesis, outputs)
    assert fio.outputs == outputs and fio.L.shape == (4, len(outputs))
    np.testing.assert_allclose(fio.C @ fio.J, np.eye(len(outputs)), atol=1e-9)  # J is a right inverse of C
    assert all(a.holds for a in check_assumptions(model.A, model.C, fault.E_f))
    assert np.all(fio.poles.real < 0)
    # (13): a bias on sensor k moves residual k alone, by m_k / lambda_k in steady state.
    dc = fio.sensor_bias_dc_gain()
    np.testing.assert_allclose(dc, np.diag(np.array(fio.post_gain) / np.array(fio.eigenvalues)), atol=1e-6)


def test_the_pair_keeps_the_papers_observer(genesis):
    paper, _, _ = design_for_vehicle(genesis)
    same, _, _ = design_for_outputs(genesis, ("sprung", "unsprung"))
    np.testing.assert_allclose(same.L, paper.L)
    np.testing.assert_allclose(same.J, np.linalg.pinv(same.C))


def test_a_ride_height_sensor_needs_another_right_inverse_than_pinv(genesis):
    # With J = pinv(C) its pseudo-actuator fault reaches the deflection through two
    # integrations: C E_f loses rank (assumption 3), which the chosen J restores.
    fio, model, _ = design_for_outputs(genesis, ("sprung", "unsprung", "deflection"))
    pinv = np.linalg.pinv(model.C)
    assert not check_assumptions(model.A, model.C, model.A @ pinv)[2].holds
    assert not np.allclose(fio.J, pinv)


@pytest.mark.parametrize("name", ["body_only_rig", "ride_height_rig", "ride_height_corner"])
def test_check_of_a_layout_prints_its_own_observer(name, capsys):
    from typer.testing import CliRunner

    from suspscan.cli import app

    result = CliRunner().invoke(app, ["check", str(FIXTURES / f"{name}.toml"), "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    fitted = load_vehicle(FIXTURES / f"{name}.toml").fitted
    assert doc["outputs"] == list(fitted)
    assert np.array(doc["L"]).shape == (4, len(fitted)) and np.array(doc["V"]).shape == (len(fitted),) * 2
    assert all(a["holds"] for a in doc["assumptions"])
    assert {(r["sensor"], r["kind"]) for r in doc["layout"]} == {(s, k) for s in fitted for k in FAULTS}


def rows(car, sensor):
    return {(r.corner, r.kind): r for r in decisions(car, tuple(FAULTS)) if r.sensor == sensor}


def test_the_layout_table_of_the_papers_pair(genesis):
    table = rows(rig_car(genesis), "sprung")
    assert table[("rig", "bias")].detectors == ("sequential", "svm", "level") and table[("rig", "bias")].isolated
    assert table[("rig", "stuck")].detectors == ("flat_line",)
    assert not table[("rig", "gain")].detected  # no detector names a gain


def test_the_layout_table_of_a_body_sensor_alone():
    car = rig_car(load_vehicle(FIXTURES / "body_only_rig.toml"))
    table = rows(car, "sprung")
    # Theorem 1 holds for a body accelerometer alone, but its residual flagged every
    # healthy CANedge log: the integrity checks alone judge it, and a bias is not detected.
    assert observable(car.corners["rig"].vehicle, ("sprung",)) == LONE_ACCELEROMETER
    assert not table[("rig", "bias")].detected and not table[("rig", "drift")].detected
    assert table[("rig", "stuck")].detectors == ("flat_line",) and table[("rig", "noise")].detectors == ("noise",)


def test_the_layout_table_of_three_body_and_two_front_wheel_sensors():
    car = load_car(FIXTURES / "three_plus_two_car.toml")
    assert car.corners["RR"].sensors == ()  # a corner of the car, without sensors
    body = rows(car, "sprung")
    # Three body sensors fix heave, pitch and roll exactly: no parity. The front corners
    # have the paper's FIO + SVM; a rear body bias is left to the integrity checks, which
    # do not name a bias.
    assert body[("FL", "bias")].detectors == ("sequential", "svm", "level")
    assert not body[("RL", "bias")].detected and body[("RL", "stuck")].detectors == ("flat_line",)
    assert all("parity" not in r.detectors for r in body.values())
    assert set(rows(car, "unsprung")) == {(c, k) for c in ("FL", "FR") for k in FAULTS}


def test_four_body_sensors_add_parity_and_it_isolates_through_the_corners_fio():
    car = load_car("genesis_coupe_car")
    body = rows(car, "sprung")
    assert body[("RR", "bias")].detectors == ("sequential", "svm", "level", "parity") and body[("RR", "bias")].isolated


def test_the_layout_table_of_a_ride_height_corner():
    car = rig_car(load_vehicle(FIXTURES / "ride_height_corner.toml"))
    height = rows(car, "deflection")
    # The observer is listed for a bias where the held-out benchmark found one in >= 95 %.
    measured = smallest_found("sprung+unsprung+deflection", "deflection", "within_30_s")
    assert height[("rig", "bias")].detectors == (("observer",) if measured is not None else ())
    assert not height[("rig", "drift")].detected  # a drift's detection was not measured: not claimed
    assert height[("rig", "stuck")].detectors == ("flat_line",)
    # The noise and rate-of-change limits are accelerations': not applied to a ride height.
    assert not height[("rig", "noise")].detected
    assert rows(car, "sprung")[("rig", "bias")].detectors == ("sequential", "svm", "level")


def test_the_calibration_is_refused_for_another_level_test(monkeypatch):
    import suspscan.diagnosis.layout as layout
    from suspscan.errors import SuspscanError

    layout_limits.cache_clear()
    monkeypatch.setattr(layout, "WINDOWS_S", (1.0, 2.0))
    with pytest.raises(SuspscanError, match="calibrated for another level test"):
        layout_limits()
    layout_limits.cache_clear()
    monkeypatch.setattr(layout, "WINDOWS_S", layout.WINDOWS_S)
    monkeypatch.setattr(layout, "MARGIN_MIN", 1.2)  # the margin's rule is a setting of the calibration too
    with pytest.raises(SuspscanError, match="calibrated for another level test"):
        layout_limits()
    layout_limits.cache_clear()


def test_every_layout_with_a_ride_height_sensor_has_calibrated_limits_with_provenance():
    from suspscan.diagnosis.layout import WINDOWS_S

    doc = layout_limits()
    for outputs in (o for o in LAYOUTS if "deflection" in o):
        limits = doc["limits"]["+".join(outputs)]
        assert set(limits) == set(outputs)
        for o in outputs:
            assert set(limits[o]) == {f"{w:g}" for w in WINDOWS_S}
            # The affine envelope covers every healthy peak of its calibration.
            for w, ab in limits[o].items():
                assert ab["a"] >= 0 and ab["b"] >= 0 and ab["a"] + ab["b"] > 0
                assert ab["a"] + ab["b"] * 1e9 >= doc["healthy_peaks"]["+".join(outputs)][o][w]["max"]
    assert doc["provenance"]["script"] == "benchmarks/calibrate_layouts.py" and doc["provenance"]["drives"] > 100
    assert doc["provenance"]["seeds"][0] > 999  # disjoint from the held-out seeds 1-999


def test_the_limit_is_affine_in_the_excitation_and_longer_windows_are_tighter_on_a_road():
    from suspscan.diagnosis.layout import window_limits

    # The ride height's excitation [m], about the calibration's mean (0.011 m) and half of
    # it. At the floor (0.001 m) the 10 s limit is the wider since town-speed drives (ISO E
    # at 15 km/h, bumps at 10 km/h) joined the calibration: their ride height wanders at
    # little excitation, which lifts the 10 s line's intercept as its slope falls (its
    # healthy peaks stay below the 1 s mean's on every road).
    e = np.array([[0.0, 0.005], [0.0, 0.01]])
    lim = window_limits("sprung+deflection", ("sprung", "deflection"), e)[:, :, 1]
    cal = layout_limits()["limits"]["sprung+deflection"]["deflection"]
    np.testing.assert_allclose(lim[0], cal["1"]["margin"] * (cal["1"]["a"] + cal["1"]["b"] * e[:, 1]))
    # The margin: how far a fit without one calibration road misses it, at least 1.5.
    assert cal["1"]["margin"] == pytest.approx(max(1.5, *cal["1"]["left_out_road_ratio"].values()), abs=1e-3)
    assert np.all(lim[-1] < lim[0])  # the 10 s mean's healthy wander is smaller than the 1 s mean's


def analyse(tmp_path, log: str, config: str) -> dict:
    from typer.testing import CliRunner

    from suspscan.cli import app

    args = ["analyze", str(FIXTURES / log), "--vehicle", str(FIXTURES / config), "--out", str(tmp_path)]
    result = CliRunner().invoke(app, [*args, "--format", "json"])
    assert result.exit_code == 0, result.output
    return json.loads((tmp_path / "summary.json").read_text())


def test_a_body_sensor_alone_is_judged_by_the_integrity_checks(tmp_path):
    summary = analyse(tmp_path, "body_only_rig_loss.mcap", "body_only_rig.toml")
    sensor = summary["sensors"]["rig.sprung"]
    assert sensor["status"] == "fault" and sensor["judged_by"] == "integrity checks"
    flat = summary["checked_alone"]["rig.sprung"]["intervals"]["flat_line"]
    assert flat and abs(flat[0][0] - 15.0) < 0.1  # the labelled loss from 15 s
    assert summary["checked_alone"]["rig.sprung"]["observer"] is None


def test_a_ride_height_bias_is_found_on_the_ride_height_sensor_alone(tmp_path):
    summary = analyse(tmp_path, "ride_height_rig_bias.mf4", "ride_height_rig.toml")
    height, body = summary["sensors"]["rig.deflection"], summary["sensors"]["rig.sprung"]
    assert height["status"] == "fault" and body["status"] == "undecided"
    observer = summary["checked_alone"]["rig.deflection"]["observer"]
    assert observer["outputs"] == ["sprung", "deflection"] and observer["unit"] == "m"
    assert 15.0 < observer["intervals"][0][0] < 20.0  # a 10 mm bias from 15 s
    assert not summary["checked_alone"]["rig.sprung"]["observer"]["intervals"]  # isolated: not on the body


def test_a_ride_height_corner_keeps_the_papers_verdict_on_its_accelerometers(tmp_path):
    summary = analyse(tmp_path, "ride_height_corner_bias.mcap", "ride_height_corner.toml")
    body = summary["sensors"]["rig.sprung"]
    assert body["status"] == "fault" and body["judged_by"] == "FIO + SVM" and body["kind"] == "bias"
    assert summary["sensors"]["rig.unsprung"]["status"] == "ok"
    height = summary["checked_alone"]["rig.deflection"]
    assert height["observer"]["outputs"] == ["sprung", "unsprung", "deflection"] and not height["observer"]["intervals"]
    assert summary["sensors"]["rig.deflection"]["status"] == "undecided"


def test_three_body_and_two_front_wheel_sensors(tmp_path):
    summary = analyse(tmp_path, "three_plus_two_car_rl_loss.mcap", "three_plus_two_car.toml")
    assert set(summary["sensors"]) == {"FL.sprung", "FL.unsprung", "FR.sprung", "FR.unsprung", "RL.sprung"}
    assert summary["parity"] is None  # three body sensors fix heave, pitch and roll exactly
    assert summary["sensors"]["RL.sprung"]["status"] == "fault"
    assert all(summary["sensors"][k]["status"] == "ok" for k in ("FL.sprung", "FR.sprung", "FL.unsprung"))
    table = {(r["corner"], r["sensor"], r["kind"]): r for r in summary["layout"]}
    assert table[("RL", "sprung", "loss")]["detectors"] == ["flat_line"]
    assert table[("RL", "sprung", "bias")]["detectors"] == []


def test_every_corner_with_a_sensor_takes_corner_and_a_corner_without_one_is_refused(tmp_path):
    from typer.testing import CliRunner

    from suspscan.cli import app

    log, config = FIXTURES / "three_plus_two_car_rl_loss.mcap", FIXTURES / "three_plus_two_car.toml"
    for corner in ("FL", "FR", "RL"):
        out = tmp_path / corner
        result = CliRunner().invoke(app, ["analyze", str(log), "--vehicle", str(config), "--corner", corner,
                                          "--out", str(out), "--format", "json"])  # fmt: skip
        assert result.exit_code == 0, result.output
        assert {s["corner"] for s in json.loads((out / "summary.json").read_text())["sensors"].values()} == {corner}
    result = CliRunner().invoke(app, ["analyze", str(log), "--vehicle", str(config), "--corner", "RR"])
    assert result.exit_code == 2 and "corner RR carries no sensor; pick one of FL, FR, RL" in result.stderr


def test_the_html_and_pdf_reports_carry_the_layout_table(tmp_path, need):
    import subprocess

    need("pdftotext")
    from typer.testing import CliRunner

    from suspscan.cli import app

    args = ["analyze", str(FIXTURES / "ride_height_rig_bias.mf4"), "--vehicle", str(FIXTURES / "ride_height_rig.toml")]
    result = CliRunner().invoke(app, [*args, "--out", str(tmp_path), "--format", "html,pdf"])
    assert result.exit_code == 0, result.output
    html = (tmp_path / "report.html").read_text()
    table = html[html.index('<details id="layout">') :]
    assert 'rig.deflection</td><td class="l">bias</td><td class="l">observer' in table
    text = subprocess.run(["pdftotext", str(tmp_path / "report.pdf"), "-"], capture_output=True, text=True).stdout
    assert "What this layout can decide" in text and "rig.deflection" in text


def test_the_excitation_is_the_running_rms_of_the_signals_motion_and_ignores_a_bias():
    from suspscan.diagnosis.layout import EXCITATION_FLOOR, excitation

    fs = 500.0
    t = np.arange(0, 20, 1 / fs)
    y = (0.5 * np.sin(2 * np.pi * 2.0 * t) + 3.0 * (t > 10))[:, None]  # 2 Hz motion, a 3 m/s^2 bias at 10 s
    e = excitation(("sprung",), y, fs)[:, 0]
    np.testing.assert_allclose(e[int(8 * fs)], 0.5 / np.sqrt(2), rtol=0.05)
    np.testing.assert_allclose(e[int(19.9 * fs)], 0.5 / np.sqrt(2), rtol=0.05)  # the bias has left the window
    quiet = excitation(("deflection",), np.zeros((1000, 1)), fs)[:, 0]
    assert np.all(quiet == EXCITATION_FLOOR["deflection"])


def test_the_level_test_judges_change_from_the_logs_own_baseline(genesis):
    from suspscan.diagnosis.layout import judged_residuals

    fs = 500.0
    n = int(40 * fs)
    rng = np.random.default_rng(3)
    noise = 2e-4 * rng.standard_normal(n)
    static = judged_residuals(genesis, ("deflection",), (0.004 + noise)[:, None], fs)[:, :, 0]
    assert np.nanmax(np.abs(static)) < 5e-4  # an offset from the start is no fault, in any window
    step = noise + 0.004 * (np.arange(n) >= int(25 * fs))
    late = judged_residuals(genesis, ("deflection",), step[:, None], fs)[:, :, 0]
    for window in late:  # one in units of its bias, in every window
        assert np.nanmean(window[int(37 * fs) :]) == pytest.approx(0.004, rel=0.1)
    # A window is judged once it lies wholly after the warm-up (3 / |lambda| = 3 s).
    assert np.isnan(late[-1, int(12.9 * fs)]) and np.isfinite(late[-1, int(13.1 * fs)])


def test_a_ride_height_reading_is_taken_about_its_static_height():
    from suspscan.datatypes import Channel
    from suspscan.diagnosis.layout import about_static

    ns = np.arange(0, 10_000_000_000, 10_000_000)  # 10 s at 100 Hz
    values = 0.32 + 0.001 * np.sin(np.arange(len(ns)) / 10)
    out = about_static(Channel("/h.data", "std_msgs/msg/Float64", ns, values))
    head = ns <= 2_000_000_000  # STATIC_S: its first 2 s
    assert abs(np.median(out.values[head])) < 1e-12 and np.ptp(out.values) == pytest.approx(np.ptp(values))


def test_the_calibration_is_refused_for_other_observer_settings():
    import dataclasses

    vehicle = load_vehicle(FIXTURES / "ride_height_rig.toml")
    assert observable(vehicle, vehicle.fitted) is None
    other = dataclasses.replace(vehicle, deflection_eigenvalue=-2.0)
    assert "calibrated for the observer settings" in observable(other, other.fitted)


def test_a_stuck_ride_height_sensor_is_found_by_the_flat_line_test(tmp_path):
    log = tmp_path / "stuck.mcap"
    config = FIXTURES / "ride_height_rig.toml"
    api.simulate(config, "iso:C@60", log, duration=30.0, rate=200.0, faults=["deflection:stuck@15"], seed=5)
    cd = api.analyze(log, config)
    flat = cd.alone["rig.deflection"].intervals["flat_line"]
    assert flat and abs(flat[0][0] - 15.0) < 0.5 and cd.status("rig", "deflection") == "fault"
    assert cd.status("rig", "sprung") == "undecided"


def test_the_held_out_measurement_is_tied_to_the_limits_it_measured(monkeypatch):
    import suspscan.diagnosis.layout as layout

    doc = layout_limits()
    assert layout.heldout() is not None, "rerun benchmarks/layouts_heldout.py after the calibration"
    results = json.loads((Path(__file__).parents[1] / doc["heldout"]["results"]).read_text())
    assert results["calibration"]["limits"] == doc["limits"]
    # The note's figures are the measurement's.
    size = layout.smallest_found("sprung+deflection", "sprung")
    assert size is not None and f"sprung from {size:g} m/s^2 within 10 s" in layout.table_note()
    other = dict(doc, limits={**doc["limits"], "deflection": {}})
    monkeypatch.setattr(layout, "layout_limits", lambda: other)
    assert layout.heldout() is None and "not measured with the committed limits" in layout.table_note()
    car = rig_car(load_vehicle(FIXTURES / "ride_height_rig.toml"))
    assert not rows(car, "deflection")[("rig", "bias")].detected  # not measured: not claimed


@pytest.fixture(scope="module")
def smooth_drives(tmp_path_factory):
    """A healthy and a ride-height-biased drive of the body + ride height rig on a smooth
    road (ISO A at 90 km/h), the bias the smallest the held-out benchmark found in >= 95 %
    within 10 s on that road (5 mm, the issue's size, when it was)."""
    import suspscan.diagnosis.layout as layout

    measured = layout.heldout()
    assert measured is not None, "rerun benchmarks/layouts_heldout.py after the calibration"
    size = measured["smallest_found_95_by_road"]["sprung+deflection"]["deflection"]["iso:A@90"]
    assert size is not None, "no ride-height bias tried was found on the smooth held-out road"
    config = FIXTURES / "ride_height_rig.toml"
    out = {}
    for name, faults in (("healthy", []), ("bias", [f"deflection:bias:{size:g}@30"])):
        log = tmp_path_factory.mktemp(name) / "drive.mcap"
        api.simulate(config, "iso:A@90", log, duration=60.0, rate=200.0, faults=faults, seed=11, controller="passive")
        out[name] = api.analyze(log, config)
    return out


def test_a_small_ride_height_bias_on_a_smooth_road_is_found_on_the_ride_height(smooth_drives):
    cd = smooth_drives["bias"]
    observed = cd.alone["rig.deflection"].observer
    first = observed.intervals["deflection"][0][0]
    assert 30.0 < first < 40.0  # within 10 s of the onset
    assert cd.status("rig", "deflection") == "fault"
    assert not observed.intervals["sprung"]  # isolated: the body sensor's residual stays below its limit


def test_a_healthy_smooth_drive_is_clean(smooth_drives):
    cd = smooth_drives["healthy"]
    observed = cd.alone["rig.deflection"].observer
    assert not observed.intervals["deflection"] and not observed.intervals["sprung"]
    assert cd.status("rig", "deflection") == "undecided" and cd.status("rig", "sprung") == "undecided"
