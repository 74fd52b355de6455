"""The whole car's gain test: the parity residual regressed on each body sensor's own
signal names a gain or an inversion on a body sensor and estimates its factor
(:func:`suspscan.diagnosis.parity.gain_fits`, :func:`suspscan.diagnosis.car.gain_findings`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from suspscan.config.car import CORNERS, load_car
from suspscan.diagnosis.car import GAIN, INVERSION, PARITY_BIAS, diagnose_car, gain_findings
from suspscan.diagnosis.corner import DEFAULT_RULE
from suspscan.diagnosis.parity import gain_fits, parity_weights
from suspscan.diagnosis.types import CarDiagnosis
from suspscan.report.write import write_reports
from suspscan.simulation.faults import parse_fault
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.roads import parse_road

RATE = 200.0
ONSET_S = 8.0


def _drive(tmp_path: Path, road: str, seed: int, fault: tuple[str, str] | None = None, **options) -> CarDiagnosis:
    car = load_car("genesis_coupe_car")
    faults = [] if fault is None else [(fault[0], parse_fault(f"{fault[1]}@{ONSET_S}"))]
    log = tmp_path / "car.mcap"
    simulate_log(car, parse_road(road), log, options.pop("duration", 24.0), RATE, faults=faults, seed=seed, **options)
    return diagnose_car(log, car)


def _findings(cd: CarDiagnosis) -> list[tuple[str, str, float]]:
    p = cd.parity
    return [(c, k, f) for c, k, f in zip(p.isolated, p.kinds, p.factors, strict=True) if k != PARITY_BIAS]


def test_a_gain_of_1_5_on_a_body_sensor_is_named_with_its_factor(tmp_path):
    """FR's body sensor reads 1.5 times its acceleration from 8 s on, with every effect
    of a real car: the gain test puts a gain of 1.5 +- 0.05 on FR and nothing elsewhere,
    and the car's status of FR's body sensor is a fault."""
    cd = _drive(tmp_path, "iso:C@60", 93300, ("FR", "sprung:gain:1.5"), effects=("all",))
    found = _findings(cd)
    assert found and {c for c, _, _ in found} == {"FR"}
    assert {k for _, k, _ in found} == {GAIN}
    assert all(abs(f - 1.5) < 0.05 for _, _, f in found), found
    assert set(cd.parity.isolated) == {"FR"}  # a level interval it leaves is put on FR too
    assert min(a for a, _ in cd.parity.intervals) >= ONSET_S
    assert cd.status("FR", "sprung") == "fault"
    # The summary says what the parity check found, in words and in its intervals.
    s, _ = write_reports(cd, tmp_path / "out", formats=("json",))
    assert {i["kind"] for i in s["parity"]["intervals"]} == {GAIN}
    assert all(abs(i["factor"] - 1.5) < 0.05 for i in s["parity"]["intervals"])
    fr = s["sensors"]["FR.sprung"]
    # FR's own corner does not see a gain (its FIO isolates biases): the parity check names it.
    assert fr["verdict"] == (
        "FAULT. The parity check of the four body sensors puts a gain error (the reading scaled by a wrong factor) "
        "of about ×1.5 on this sensor."
    )
    assert fr["kind"] == GAIN


def test_a_gain_of_0_6_is_named_and_dated_after_its_onset(tmp_path):
    cd = _drive(tmp_path, "iso:B@80", 93301, ("RL", "sprung:gain:0.6"))
    (finding,) = gain_findings(cd.parity.gain, DEFAULT_RULE)
    (a, _), sensor, kind, factor = finding
    assert (CORNERS[sensor], kind) == ("RL", GAIN) and abs(factor - 0.6) < 0.05
    assert ONSET_S < a < ONSET_S + 6.0


def test_an_inversion_on_a_gravity_free_body_channel_is_named(tmp_path):
    cd = _drive(tmp_path, "iso:D@40", 93302, ("RL", "sprung:inversion"), effects=("all",))
    found = _findings(cd)
    assert found and {(c, k) for c, k, _ in found} == {("RL", INVERSION)}
    assert all(abs(f + 1.0) < 0.1 for _, _, f in found), found
    assert cd.status("RL", "sprung") == "fault"


def test_a_healthy_drive_with_offsets_and_every_effect_has_no_gain_finding(tmp_path):
    cd = _drive(tmp_path, "iso:C@60+brake:4@10-13", 93303, effects=("all",), duration=40.0)
    g = cd.parity.gain
    assert g.decided.mean() > 0.9  # the body moves: it was judged, and found healthy
    assert not g.flagged.any() and not _findings(cd)


def test_a_still_car_gives_no_decision_not_an_alarm():
    """A parked car: the body sensors read their in-spec offsets, their noise (0.02 m/s^2)
    and a CAN quantum of 0.125 m/s^2. The parity residual is their noise, which any one
    sensor explains in part; no window is judged, so none is flagged."""
    w = parity_weights(load_car("genesis_coupe_car").body_geometry())
    rng = np.random.default_rng(93304)
    t = np.arange(0.0, 60.0, 1 / RATE)
    body = rng.uniform(-0.1, 0.1, 4) + 0.02 * rng.standard_normal((len(t), 4))
    for quantum in (0.0, 0.125):
        read = np.round(body / quantum) * quantum if quantum else body
        read[:, 1] *= 1.5  # a gain fault too: nothing moves, so nothing to see
        g = gain_fits(t, read, w, RATE)
        assert len(g.time_s) and not g.decided.any() and not g.flagged.any()


def test_a_crawling_car_is_not_judged(tmp_path):
    cd = _drive(tmp_path, "iso:A@1", 93305, ("FL", "sprung:gain:1.5"), effects=("all",), duration=20.0)
    assert not cd.parity.gain.decided.any() and not _findings(cd)


def test_in_pure_heave_no_sensor_is_named():
    """Every body point moves alike: p is a multiple of every sensor's signal and the
    fits cannot tell which sensor it is, so none is named."""
    w = parity_weights(load_car("genesis_coupe_car").body_geometry())
    rng = np.random.default_rng(93306)
    t = np.arange(0.0, 30.0, 1 / RATE)
    heave = np.sin(2 * np.pi * 1.3 * t) + 0.5 * np.sin(2 * np.pi * 2.1 * t + 1.0)
    body = np.tile(heave[:, None], 4) + 0.02 * rng.standard_normal((len(t), 4))
    body[:, 2] *= 1.5
    g = gain_fits(t, body, w, RATE)
    assert g.decided.all() and not g.flagged.any()
    # With pitch and roll as well, the same gain is named on its sensor.
    x, y = load_car("genesis_coupe_car").body_geometry()[:, 1:].T
    pitch, roll = np.sin(2 * np.pi * 1.7 * t + 0.3), np.sin(2 * np.pi * 0.9 * t + 2.0)
    body = heave[:, None] + x * pitch[:, None] + y * roll[:, None] + 0.02 * rng.standard_normal((len(t), 4))
    body[:, 2] *= 1.5
    (((_, _), sensor, kind, factor),) = gain_findings(gain_fits(t, body, w, RATE), DEFAULT_RULE)
    assert (sensor, kind) == (2, GAIN) and abs(factor - 1.5) < 0.02


def test_a_gap_leaves_its_windows_unjudged():
    w = parity_weights(load_car("genesis_coupe_car").body_geometry())
    rng = np.random.default_rng(93307)
    t = np.arange(0.0, 30.0, 1 / RATE)
    x, y = load_car("genesis_coupe_car").body_geometry()[:, 1:].T
    body = np.sin(2 * np.pi * 1.2 * t)[:, None] + x * np.sin(2 * np.pi * 1.7 * t)[:, None]
    body += y * np.sin(2 * np.pi * 0.8 * t)[:, None] + 0.02 * rng.standard_normal((len(t), 4))
    body[(t >= 10.0) & (t < 10.5), 3] = np.nan
    g = gain_fits(t, body, w, RATE)
    inside = (g.time_s >= 10.0) & (g.time_s < 13.5)  # windows of 4 s that hold the gap
    clear = (g.time_s < 10.0) | (g.time_s > 14.5)
    assert not g.decided[inside].any() and g.decided[clear].all() and not g.flagged.any()


def test_the_summary_schema_takes_a_parity_interval_with_its_kind_and_factor():
    import json

    import jsonschema

    path = Path(__file__).parents[1] / "docs" / "summary.schema.json"
    schema = json.loads(path.read_text())["properties"]["parity"]
    parity = {"corners": list(CORNERS), "weights": [1.0, -1.0, -1.0, 1.0], "limit": 0.1, "baseline": 0.0}
    parity |= {"offset_limit": 0.5, "peak_level": 0.3}
    interval = {"start_s": 12.0, "end_s": 20.0, "isolated_corner": "FR"}
    kinds = ({"kind": PARITY_BIAS, "factor": None}, {"kind": GAIN, "factor": 1.5}, {"kind": INVERSION, "factor": -1.0})
    for extra in ({}, *kinds):
        jsonschema.validate(parity | {"intervals": [interval | extra]}, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(parity | {"intervals": [interval | {"kind": "gain_fault"}]}, schema)
