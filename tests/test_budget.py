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


def test_the_level_and_noise_tests_use_the_budgets_thresholds_and_a_budget_can_set_them(tmp_path, monkeypatch):
    from suspscan.diagnosis import corner, verdict
    from suspscan.diagnosis.detectors import LEVEL_LIMIT

    b = committed_budget()
    limits = b.level_limits()
    scales = b.noise_scales()
    for calibrated in (limits, *(scales or {}).values()):
        assert calibrated is None or min(calibrated) > 0
    # The level limits are at least the fixed one (in-spec offsets are healthy), the
    # noise scales at least 1 (noise within the configured limit is healthy).
    assert limits is None or min(limits) >= LEVEL_LIMIT
    assert scales is None or min(x for v in scales.values() for x in v) >= 1.0

    genesis = load_vehicle("genesis_coupe")
    # At 500 Hz, where the noise test reads its split band; noise at half the body's
    # configured limit (healthy), so that a scale well below 1 finds it.
    noise = [f"sprung:noise:{genesis.sprung_noise_limit / 2}/rtHz@0"]
    log = tmp_path / "within_spec.csv"
    simulate_log(genesis, parse_road("iso:B@60"), log, 40.0, 500.0, faults=[parse_fault(f) for f in noise], seed=5)
    d = diagnose(log, genesis)
    reading = d.verdict_input.prepared["noise"]
    assert reading.estimate.judged and not reading.estimate.whole_band
    band = "whole_band" if reading.estimate.whole_band else "band"
    assert reading.scale == (scales[band] if scales else (1.0, 1.0))
    # The verdict's FIO + SVM decides at the budget's thresholds on the decision value.
    svm = b.svm_thresholds() or (0.0, 0.0)
    assert min(svm) >= 0.0
    np.testing.assert_array_equal(d.indicators, (d.decisions > np.asarray(svm)) & d.features.valid)

    # A budget with other thresholds moves both tests: a level limit below the healthy
    # residual flags it, a noise scale below the healthy reading flags it.
    doc = json.loads(budget_path().read_text())
    doc["shares"]["level"] |= {"how": "calibrated", "threshold": {"sprung": 1e-3, "unsprung": 1e-3}}
    doc["shares"]["noise"] |= {"how": "calibrated",
                               "threshold": {s: {"band": 1e-3, "whole_band": 1e-3} for s in SENSORS}}  # fmt: skip
    strict = budget_from_dict(doc)
    monkeypatch.setattr(corner, "committed_budget", lambda: strict)
    monkeypatch.setattr(verdict, "committed_budget", lambda: strict)
    tight = diagnose(log, genesis)
    scaled = tight.verdict_input.prepared["noise"]
    assert scaled.scale == (1e-3, 1e-3)
    for k in range(2):
        np.testing.assert_allclose(scaled.limit(k), 1e-3 * reading.limit(k) / reading.scale[k])
    assert tight.intervals["noise"]["sprung"] and not d.intervals["noise"]["sprung"]
    assert all(tight.intervals["level"][s] for s in SENSORS) and not any(d.intervals["level"][s] for s in SENSORS)
    # Another design keeps the fixed level limit: the budget's is on its judged residual.
    assert corner.residual_thresholds(False) == corner.ResidualThresholds((0.0, 0.0), (LEVEL_LIMIT, LEVEL_LIMIT))
    assert corner.residual_thresholds(True).level == (1e-3, 1e-3)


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
