"""The false-alarm budget (suspscan.diagnosis.budget): the committed file loads, splits one
rate per sensor among every verdict detector, gives the verdict's sequential test its
thresholds, and is refused for another observer design or model."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from suspscan.config.vehicle import load_vehicle, parse_vehicle
from suspscan.datatypes import SENSORS
from suspscan.diagnosis.budget import (
    HOW,
    NOISE_BANDS,
    PER_SENSOR_PER_H,
    budget_from_dict,
    budget_path,
    committed_budget,
    design_problem,
    load_budget,
)
from suspscan.diagnosis.corner import diagnose
from suspscan.diagnosis.evaluator import ModelError, load_model
from suspscan.diagnosis.sequential import KINDS, verdict_calibration
from suspscan.diagnosis.verdict import budgeted_detectors
from suspscan.model.observer import design_for_vehicle
from suspscan.simulation.faults import parse_fault
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.roads import parse_road


def test_the_committed_budget_splits_one_rate_among_every_verdict_detector():
    b = load_budget()
    assert b.per_sensor_per_h == PER_SENSOR_PER_H
    assert set(b.shares) == set(budgeted_detectors())
    assert sum(s.per_h for s in b.shares.values()) == pytest.approx(PER_SENSOR_PER_H)
    assert all(s.how in HOW and s.per_h > 0 for s in b.shares.values())
    seq = b.shares["sequential"]
    assert seq.how == "calibrated" and seq.hours > 0
    fits = json.loads(budget_path().read_text())["shares"]["sequential"]["fit"]
    for sensor in SENSORS:
        for kind in KINDS:
            # The healthy tail was fitted on this sensor's own tested hours, and it decays.
            assert fits[sensor][kind]["hours"] > 1.0 and fits[sensor][kind]["fit"]["slope_per_unit"] < 0
    for key in ("command", "commit", "seeds", "hours", "rates_hz", "effects"):
        assert key in b.calibration


def test_the_verdicts_sequential_test_uses_the_budgets_thresholds():
    cal, b = verdict_calibration(), committed_budget()
    for sensor in SENSORS:
        for kind in KINDS:
            assert cal.threshold[sensor][kind] == b.sequential_threshold(sensor, kind)


def test_the_budget_holds_for_its_design_and_is_refused_for_another():
    b = committed_budget()
    fio, _, _ = design_for_vehicle(load_vehicle("genesis_coupe"))
    sha = load_model().sha256
    assert design_problem(b, fio.eigenvalues, fio.post_gain, sha) is None
    problem = design_problem(b, (-2.0, -0.7), fio.post_gain, sha)
    assert problem and "eigenvalues [-1.0, -0.35] 1/s" in problem and "[-2.0, -0.7]" in problem
    assert "post gain" in design_problem(b, fio.eigenvalues, (2.0, 1.0), sha)
    assert "calibrated with the model" in design_problem(b, fio.eigenvalues, fio.post_gain, "0" * 64)


def test_a_malformed_budget_is_refused_with_the_reason():
    doc = json.loads(budget_path().read_text())
    wrong = copy.deepcopy(doc)
    wrong["shares"]["svm"]["per_h"] *= 2
    with pytest.raises(ModelError, match="shares sum to"):
        budget_from_dict(wrong)
    with pytest.raises(ModelError, match="schema"):
        budget_from_dict({**doc, "schema": "suspscan.budget/0"})
    missing = copy.deepcopy(doc)
    del missing["shares"]["sequential"]["threshold"]["sprung"]
    with pytest.raises(ModelError, match="malformed"):
        budget_from_dict(missing)


def _log(tmp_path: Path, vehicle, faults: list[str]) -> Path:
    out = tmp_path / "drive.csv"
    simulate_log(vehicle, parse_road("iso:B@60"), out, 60.0, 200.0, faults=[parse_fault(f) for f in faults], seed=4)
    return out


def test_another_design_diagnoses_without_the_sequential_test_and_says_why(tmp_path):
    text = (Path(__file__).parents[1] / "suspscan" / "config" / "vehicles" / "genesis_coupe.toml").read_text()
    fast = parse_vehicle(text.replace("eigenvalues = [-1.0, -0.35]", "eigenvalues = [-2.0, -0.7]"))
    genesis = load_vehicle("genesis_coupe")
    log = _log(tmp_path, genesis, ["sprung:bias:0.6@40"])
    d = diagnose(log, fast)
    assert d.verdict_input.context.residual.sequential == ()
    # Nor do the budget's residual thresholds, were they calibrated: the fixed ones judge.
    from suspscan.diagnosis import corner

    strict = budget_from_dict(_strict_budget())
    with pytest.MonkeyPatch.context() as m:
        m.setattr(corner, "committed_budget", lambda: strict)
        fixed = diagnose(log, fast)
    assert not fixed.intervals["level"]["unsprung"] and fixed.intervals["svm"] == d.intervals["svm"]
    assert d.intervals["sequential"] == {s: [] for s in SENSORS}
    refused = "the sequential test did not run: the false-alarm budget was calibrated"
    assert any(w.startswith(refused) for w in d.warnings)
    assert d.verdicts["sprung"].status == "fault"  # the other residual tests still judge it
    ours = diagnose(log, genesis)
    assert len(ours.verdict_input.context.residual.sequential) == 2
    assert not any("sequential test did not run" in w for w in ours.warnings)
    assert ours.intervals["sequential"]["sprung"] and not ours.intervals["sequential"]["unsprung"]
    v = ours.verdicts["sprung"]
    assert v.kind == "bias" and "sequential" in v.detected_by
    assert v.size == pytest.approx(0.6, abs=0.1)
    assert abs(v.onset_s - 40.0) <= max(v.onset_uncertainty_s, 0.5)
    assert np.isfinite(v.onset_uncertainty_s)


def _strict_budget() -> dict:
    """The committed budget with every SVM, level and noise threshold calibrated, and
    each sensor and band its own: the level and split-band noise thresholds far below any
    healthy reading, the SVM's far above any decision."""
    doc = json.loads(budget_path().read_text())
    doc["shares"]["svm"] |= {"how": "calibrated", "threshold": {"sprung": 1e3, "unsprung": 2e3}}
    doc["shares"]["level"] |= {"how": "calibrated", "threshold": {"sprung": 1e-3, "unsprung": 2e-3}}
    doc["shares"]["noise"] |= {
        "how": "calibrated",
        "threshold": {"sprung": {"band": 1e-3, "whole_band": 7.0}, "unsprung": {"band": 2e-3, "whole_band": 9.0}},
    }
    return doc


def test_the_svm_level_and_noise_tests_use_the_budgets_thresholds(tmp_path, monkeypatch):
    from suspscan.diagnosis import corner, verdict
    from suspscan.diagnosis.detectors import LEVEL_LIMIT

    b = committed_budget()
    scales = b.noise_scales()
    # The committed budget: the SVM and the level test fixed (the paper's 0, LEVEL_LIMIT),
    # the noise scales at least 1 (noise within the configured limit is healthy).
    assert b.svm_thresholds() is None and b.level_limits() is None
    assert scales is not None and min(x for v in scales.values() for x in v) >= 1.0

    genesis = load_vehicle("genesis_coupe")
    # Noise at half the body's configured limit (healthy), at 500 Hz (the split band) and
    # 100 Hz (the whole band); a wheel bias for the SVM.
    noise = [parse_fault(f"sprung:noise:{genesis.sprung_noise_limit / 2}/rtHz@0")]
    logs = {}
    for name, rate, faults in (("band", 500.0, noise), ("whole_band", 100.0, noise),
                               ("bias", 500.0, [parse_fault("unsprung:bias:0.8@20")])):  # fmt: skip
        logs[name] = tmp_path / f"{name}.csv"
        simulate_log(genesis, parse_road("iso:B@60"), logs[name], 40.0, rate, faults=faults, seed=5)
    d = {name: diagnose(log, genesis) for name, log in logs.items()}
    for band in NOISE_BANDS:
        reading = d[band].verdict_input.prepared["noise"]
        assert reading.estimate.judged and reading.estimate.whole_band == (band == "whole_band")
        assert reading.scale == scales[band]
    # At the committed thresholds: the healthy noise raises nothing; the wheel bias the SVM finds.
    assert not any(d["band"].intervals[n][s] for n in ("level", "noise") for s in SENSORS)
    assert d["bias"].intervals["svm"]["unsprung"]
    np.testing.assert_array_equal(d["bias"].indicators, (d["bias"].decisions > 0) & d["bias"].features.valid)

    strict = budget_from_dict(_strict_budget())
    monkeypatch.setattr(corner, "committed_budget", lambda: strict)
    monkeypatch.setattr(verdict, "committed_budget", lambda: strict)
    tight = {name: diagnose(log, genesis) for name, log in logs.items()}
    for band, expected in (("band", (1e-3, 2e-3)), ("whole_band", (7.0, 9.0))):
        scaled, reading = tight[band].verdict_input.prepared["noise"], d[band].verdict_input.prepared["noise"]
        assert scaled.scale == expected
        for k in range(2):
            np.testing.assert_allclose(scaled.limit(k), expected[k] * reading.limit(k) / reading.scale[k])
    assert tight["band"].intervals["noise"]["sprung"]
    assert all(tight["band"].intervals["level"][s] for s in SENSORS)
    # The SVM decides at the budget's threshold: nothing beyond 1e3.
    t = tight["bias"]
    assert not t.indicators.any() and not any(t.intervals["svm"][s] for s in SENSORS)
    assert corner.residual_thresholds(True) == corner.ResidualThresholds((1e3, 2e3), (1e-3, 2e-3))
    assert corner.residual_thresholds(False) == corner.ResidualThresholds((0.0, 0.0), (LEVEL_LIMIT, LEVEL_LIMIT))


def test_the_fitted_threshold_extrapolates_an_exponential_tail_and_never_sits_below_the_healthy_peak():
    from suspscan.diagnosis.budget import fitted_threshold

    levels = np.round(np.arange(0.0, 3.0001, 0.05), 3)
    hours = 10.0
    # 50 episodes per hour beyond 0, falling e-fold every 0.2: rate(u) = 50 exp(-5 u).
    episodes = np.floor(hours * 50 * np.exp(-5 * levels)).astype(int)
    fit = fitted_threshold(levels, episodes, hours, 0.005)
    assert fit["fit"]["slope_per_unit"] == pytest.approx(-5.0, rel=0.15)
    assert fit["threshold"] == pytest.approx(np.log(50 / 0.005) / 5, rel=0.1)  # 1.84
    # A share the drives already show is met at the first level they never crossed.
    loose = fitted_threshold(levels, episodes, hours, 100.0)
    assert loose["threshold"] == levels[np.flatnonzero(episodes)[-1] + 1]
    with pytest.raises(ValueError, match="widen the levels"):
        fitted_threshold(levels, np.ones(len(levels), dtype=int), hours, 0.005)
