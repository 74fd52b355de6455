"""The paper's comparison (issue 30): the adaptive threshold of [21], the plant variations
of the robustness sweep, the calibrated thresholds and every method on labelled logs."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from typer.testing import CliRunner

from suspscan.cli import app
from suspscan.config.vehicle import load_vehicle
from suspscan.diagnosis import comparison
from suspscan.diagnosis.adaptive import EXCITATION_S, fit_adaptive_threshold, road_excitation
from suspscan.diagnosis.comparison import (
    METHODS,
    SCHEMA,
    check_design,
    compare,
    corner_input,
    last_at_or_before,
    load_thresholds,
    rate_note,
    thresholds_from_dict,
    thresholds_path,
)
from suspscan.diagnosis.corner import diagnose
from suspscan.diagnosis.evaluator import ModelError, load_model
from suspscan.diagnosis.sequential import KINDS, fault_templates, load_calibration, sequential_test
from suspscan.errors import SuspscanError
from suspscan.model.observer import design_for_vehicle
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road

runner = CliRunner()
FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"


def test_road_excitation_is_the_running_rms_of_the_wheel_motion() -> None:
    fs = 500.0
    t = np.arange(int(20 * fs)) / fs
    a_u = 3.0 * np.sin(2 * np.pi * 12.0 * t) + 0.4  # a static offset is not excitation
    e = road_excitation(a_u, fs)
    settled = t > 2 * EXCITATION_S
    assert np.allclose(e[settled], 3.0 / np.sqrt(2), rtol=0.02)
    # Causal: a motion that starts at 10 s leaves the excitation before it at zero.
    assert np.all(road_excitation(np.r_[np.zeros(5000), a_u[:5000]], fs)[:5000] < 1e-12)


def test_the_fitted_form_follows_the_upper_tail_and_ignores_one_outlier() -> None:
    rng = np.random.default_rng(3)
    e = rng.uniform(0.5, 10.0, 200_000)
    r = rng.uniform(0, 1, e.size) * (0.02 + 0.01 * e)  # the true envelope: 0.02 + 0.01 E
    form = fit_adaptive_threshold(r, e)
    assert form.theta_0 == pytest.approx(0.02, abs=0.003)
    assert form.theta_1 == pytest.approx(0.01, rel=0.05)
    # Five transients at a low excitation, ten times the envelope (half the 0.1 % tail of
    # their bin), do not flatten the line; the least line above every sample would be
    # flat at their level.
    n = 5
    spiked = fit_adaptive_threshold(np.r_[r, np.full(n, 0.3)], np.r_[e, rng.uniform(0.5, 0.9, n)])
    assert spiked.theta_1 == pytest.approx(form.theta_1, rel=0.1)
    assert spiked(np.array([0.75]))[0] < 0.1
    with pytest.raises(ValueError, match="at least"):
        fit_adaptive_threshold(r[:50], e[:50])


def test_plant_variations_of_the_robustness_sweep() -> None:
    v = load_vehicle("genesis_coupe")
    road = parse_road("iso:C@60")
    base = simulate(v, road, 8.0, 500.0, "passive", seed=4)
    stiff = simulate(v, road, 8.0, 500.0, "passive", tire_stiffness_scale=1.15, seed=4)
    relaxed = simulate(v, road, 8.0, 500.0, "passive", damper_relaxation_s=0.005, seed=4)
    assert stiff.meta["tire_stiffness_scale"] == 1.15 and relaxed.meta["damper_relaxation_s"] == 0.005
    assert not np.allclose(base.measured[:, 1], stiff.measured[:, 1], atol=0.05)

    def suspension_force(sim) -> np.ndarray:
        # m_s a_s = -(k_s d + F_d): the damper force from the body's equation (1).
        return -v.sprung_mass * sim.true_accel[:, 0] - v.spring_stiffness * sim.state[:, 0]

    def loop_area(sim) -> float:
        # A memoryless damper's force is a single-valued function of velocity (area 0);
        # a force that lags the velocity encloses an area in the force-velocity plane.
        f, vel = suspension_force(sim), sim.state[:, 1] - sim.state[:, 3]
        return float(abs(np.sum(f[:-1] * np.diff(vel))))

    assert loop_area(relaxed) > 3 * loop_area(base)
    with pytest.raises(SuspscanError, match="relaxation"):
        simulate(v, road, 1.0, 500.0, "passive", damper_relaxation_s=-1.0)


def test_committed_thresholds_load_for_every_method_and_are_refused_for_another_design() -> None:
    th = load_thresholds()
    assert th.doc["schema"] == SCHEMA and th.budget_per_h > 0
    assert set(th.threshold) == set(METHODS)
    for name, method in METHODS.items():
        assert set(th.threshold[name]) == set(method.sensors)
    assert th.doc["calibration"]["hours"] >= 10.0
    fio, _, _ = design_for_vehicle(load_vehicle("genesis_coupe"))
    corner = SimpleNamespace(fio=fio, evaluator=load_model(), sample_rate=500.0)
    assert check_design(th, corner) is None
    other = fio.__class__(**{**fio.__dict__, "eigenvalues": (-2.0, -0.35)})
    assert "calibrated for" in check_design(th, SimpleNamespace(**{**corner.__dict__, "fio": other}))
    assert check_design(th, SimpleNamespace(**{**corner.__dict__, "sample_rate": 200.0})) is None
    assert rate_note(th, 500.0) is None and "200 Hz" in rate_note(th, 200.0)
    model = SimpleNamespace(sha256="0" * 64)
    assert "model" in check_design(th, SimpleNamespace(**{**corner.__dict__, "evaluator": model}))
    doc = json.loads(thresholds_path().read_text())
    with pytest.raises(ModelError, match="schema"):
        thresholds_from_dict({**doc, "schema": "suspscan.comparison/0"})
    with pytest.raises(ModelError, match="parity_space"):
        thresholds_from_dict({**doc, "thresholds": {k: v for k, v in doc["thresholds"].items() if k != "parity_space"}})
    one_sensor = {**doc["thresholds"], "fio_svm": {"sprung": 0.1}}
    with pytest.raises(ModelError, match="fio_svm needs"):
        thresholds_from_dict({**doc, "thresholds": one_sensor})
    with pytest.raises(ModelError, match="malformed"):
        thresholds_from_dict({k: v for k, v in doc.items() if k != "adaptive"})
    with pytest.raises(ModelError, match="schema"):
        thresholds_from_dict([1, 2])


def test_a_corrupt_thresholds_file_leaves_the_comparison_out_in_one_line(bias_log, tmp_path, monkeypatch) -> None:
    import suspscan.diagnosis.comparison as comparison

    bad = tmp_path / "comparison_thresholds.json"
    bad.write_text("{not json")
    monkeypatch.setattr(comparison, "thresholds_path", lambda: bad)
    result = runner.invoke(app, ["evaluate", str(bias_log), "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.stdout)
    assert (
        doc["comparison"]["methods"] == []
        and "cannot read the comparison thresholds" in doc["comparison"]["notes"][0]
    )
    out = tmp_path / "report"
    result = runner.invoke(app, ["analyze", str(bias_log), "--out", str(out), "--format", "json"])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    compared = next(iter(summary["corners"].values()))["methods_compared"]
    assert compared["methods"] == [] and "cannot read" in compared["not_run"]


@pytest.fixture(scope="module")
def bias_log(tmp_path_factory):
    """A labelled CSV drive with a 0.8 m/s^2 body bias from 30 s, written by the product."""
    folder = tmp_path_factory.mktemp("cmp")
    path = folder / "bias.csv"
    args = ["--out", str(path), "--road", "iso:B@60", "--duration", "60", "--rate", "500"]
    result = runner.invoke(app, ["simulate", *args, "--fault", "sprung:bias:0.8@30", "--seed", "11"])
    assert result.exit_code == 0, result.output
    return path


def test_every_method_on_a_body_bias(bias_log) -> None:
    d = diagnose(bias_log, load_vehicle("genesis_coupe"))
    c = compare(d)
    assert set(c.intervals) == set(METHODS) - {"sliding_mode"}  # no ride height in the log
    assert set(c.intervals["adaptive_threshold"]) == {"sprung"}
    found = {name: c.first_detection(name, "sprung") for name in c.intervals}
    for name in ("fio_svm", "fixed_threshold", "parity_space", "adaptive_threshold", "sequential"):
        assert found[name] is not None and 30.0 <= found[name] < 45.0, (name, found[name])
    # Isolated: the wheel is not put at fault; limit checking sees nothing of 0.8 m/s^2.
    for name in ("fio_svm", "fixed_threshold", "parity_space"):
        assert c.intervals[name]["unsprung"] == [], name
    assert c.intervals["limit_check"] == {"sprung": [], "unsprung": []}
    assert c.metrics is not None and c.metrics["fio_svm"]["sprung"]["faults"] == 1


def test_the_compared_sequential_test_is_the_diagnosiss_run_under_the_committed_thresholds(bias_log) -> None:
    """The diagnosis runs the comparison's sequential test beside the verdict's (their
    window sums once): what it keeps is, number for number, the comparison's own run of
    the committed thresholds on the log's segments, and so is the statistic it flags on."""
    d = diagnose(bias_log, load_vehicle("genesis_coupe"))
    c = corner_input(d)
    assert len(c.sequential) == 2
    templates = fault_templates(c.fio, c.pipeline, c.sample_rate)
    fresh = sequential_test(c.judged, c.time_s, c.segments, c.warmups_s, templates, load_calibration(), c.sample_rate)
    for kept, own in zip(c.sequential, fresh, strict=True):
        assert kept.sensor == own.sensor and kept.alarms == own.alarms
        assert np.array_equal(kept.time_s, own.time_s) and np.array_equal(kept.flags, own.flags)
        for kind in KINDS:
            assert np.array_equal(kept.statistic[kind], own.statistic[kind], equal_nan=True)
    ran = comparison._sequential(replace(c, sequential=()))  # the comparison's own run
    reused = comparison._sequential(c)
    for sensor in ran.value:
        assert np.array_equal(ran.value[sensor], reused.value[sensor], equal_nan=True)
    # Not the verdict's run passed off: its thresholds (the budget's) flag the body elsewhere.
    verdict, body = d.verdict_input.context.residual.sequential[0], c.sequential[0]
    assert body.alarms and not np.array_equal(verdict.flags, body.flags)


def test_where_the_verdicts_segments_are_cut_the_comparison_runs_its_own(bias_log, monkeypatch) -> None:
    """A saturation cuts the verdict's segments: the diagnosis keeps no run for the
    comparison, which tests the log's own segments itself."""
    import suspscan.diagnosis.corner as corner

    def cut(signals, warmups, settle_s):  # a saturation at 20 s, as unsaturated_segments cuts it
        (start, stop), w = signals.segments[0], warmups[0]
        mid = start + int(20 * signals.sample_rate)
        return [(start, mid), (mid + 1000, stop)], [w, (0.0, 0.0)]

    monkeypatch.setattr(corner, "unsaturated_segments", cut)
    d = diagnose(bias_log, load_vehicle("genesis_coupe"))
    assert len(d.verdict_input.context.residual.sequential) == 2
    assert corner_input(d).sequential == ()
    found = compare(d).first_detection("sequential", "sprung")
    assert found is not None and 30.0 <= found < 45.0


@pytest.mark.parametrize("n", [0, 1, 5, 1000])
def test_the_last_time_at_or_before_is_searchsorteds(n) -> None:
    rng = np.random.default_rng(n)
    at = np.sort(rng.uniform(0, 10, 4000).round(2))  # ties, and times before the first
    times = np.sort(rng.choice(at, n, replace=False)) if n <= len(np.unique(at)) else at
    times = np.concatenate([times, [10.5]]) if n == 5 else times  # one past the last
    expected = np.searchsorted(times, at, side="right") - 1
    assert np.array_equal(last_at_or_before(times, at), expected)


def test_evaluate_json_has_a_row_per_method(bias_log) -> None:
    result = runner.invoke(app, ["evaluate", str(bias_log), "--json"])
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    rows = {r["method"]: r for r in doc["comparison"]["methods"]}
    assert set(rows) == set(METHODS) - {"sliding_mode"}
    assert doc["comparison"]["budget_per_h"] == load_thresholds().budget_per_h
    for r in rows.values():
        for m in r["sensors"].values():
            assert {"precision", "recall", "f0_5", "false_alarms_per_hour_upper_95", "delay_median_s",
                    "isolation_errors"} <= set(m)  # fmt: skip
    table = runner.invoke(app, ["evaluate", str(bias_log)])
    assert "Methods compared at" in table.output and "parity space" in table.output


def test_evaluate_on_a_ride_height_corner_adds_the_sliding_mode_observer() -> None:
    log, config = FIXTURES / "ride_height_corner_bias.mcap", FIXTURES / "ride_height_corner.toml"
    result = runner.invoke(app, ["evaluate", str(log), "--vehicle", str(config), "--json"])
    assert result.exit_code == 0, result.output
    rows = {r["method"]: r for r in json.loads(result.output)["comparison"]["methods"]}
    assert set(rows) == set(METHODS)
    smo = rows["sliding_mode"]["sensors"]
    assert set(smo) == {"sprung", "unsprung", "deflection"}
    assert smo["deflection"]["faults"] == 0 and smo["sprung"]["faults"] == 1
    # The fixture's 0.5 m/s^2 body bias from 12 s: the FIO's methods at the budget find it.
    for name in ("fio_svm", "parity_space", "fixed_threshold"):
        assert rows[name]["sensors"]["sprung"]["detected"] == 1, name


def _ride_height_drive(folder: Path, faults: list[str], seed: int):
    """A 60 s drive of the ride-height corner (both accelerometers and a ride height) on
    ISO B at 60 km/h, 500 Hz, written by the product, diagnosed as analyze does."""
    from suspscan import api
    from suspscan.diagnosis.car import diagnose_car

    config = FIXTURES / "ride_height_corner.toml"
    log = folder / f"drive-{seed}.mcap"
    api.simulate(config, "iso:B@60", log, duration=60.0, rate=500.0, faults=faults, seed=seed)
    cd = diagnose_car(log, api.as_car(config))
    return cd.corners["rig"], cd.ride_height("rig")


def test_no_method_flags_a_healthy_ride_height_corner(tmp_path) -> None:
    d, ride = _ride_height_drive(tmp_path, [], seed=21)
    c = compare(d, ride)
    assert set(c.intervals["sliding_mode"]) == {"sprung", "unsprung", "deflection"}
    flagged = {(m, s): spans for m, per in c.intervals.items() for s, spans in per.items() if spans}
    assert flagged == {}


@pytest.mark.parametrize(
    ("fault", "sensor", "methods"),
    [
        ("unsprung:bias:0.8@30", "unsprung", ("fio_svm", "parity_space", "fixed_threshold")),
        # The sliding-mode observer's healthy residual is the damping remainder, (c - c0) v
        # / m_s, whatever the road: at the budget it needs biases over its thresholds of
        # about 1.4 m/s^2 and, on the ride height (over k_s / m_s), a few cm.
        ("sprung:bias:2@30", "sprung", ("sliding_mode",)),
        ("unsprung:bias:2@30", "unsprung", ("sliding_mode",)),
        ("deflection:bias:0.06@30", "deflection", ("sliding_mode",)),
    ],
)
def test_each_residual_generator_finds_a_bias_on_a_sensor_it_covers(tmp_path, fault, sensor, methods) -> None:
    d, ride = _ride_height_drive(tmp_path, [fault], seed=22)
    c = compare(d, ride)
    for m in methods:
        first = c.first_detection(m, sensor)
        assert first is not None and 30.0 <= first < 45.0, (m, first)
