"""The verdict-detector registry carries every fact of a detector: one new entry, and
nothing else, shows a detector in the verdict, the kinds and their words, the sensors
checked alone, the JSON summary, the schema's enums and the HTML report; and the
committed schema's enums are the generated ones."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from suspscan.config.car import load_car
from suspscan.diagnosis.car import check_alone, one_corner
from suspscan.diagnosis.corner import diagnose
from suspscan.diagnosis.verdict import (
    VERDICT_DETECTORS,
    FaultKind,
    VerdictContext,
    VerdictDetector,
    VerdictInput,
    alone_detectors,
    fault_kinds,
)
from suspscan.formats import input_format
from suspscan.formats.ingest import default_channels, read_log
from suspscan.report.schema import schema_enums, schema_text, with_enums
from suspscan.report.write import write_reports
from suspscan.simulation.logs import simulate_log
from suspscan.simulation.roads import parse_road

ROOT = Path(__file__).parents[1]
SCHEMA = ROOT / "docs" / "summary.schema.json"
TOY_FROM_S = 6.0
"""The toy detector flags the wheel sensor from here on. [s]"""
TOY_KIND = FaultKind("toy_kind", "A toy fault", "check the toy wiring", lead="of about", unit="m/s^2")


def _toy_prepare(c: VerdictContext) -> tuple[np.ndarray, np.ndarray]:
    # The wheel sensor (column 1) flagged from TOY_FROM_S on, the body sensor never.
    t = c.sample_time_s
    return t, np.column_stack([np.zeros(len(t), dtype=bool), t >= TOY_FROM_S])


def _toy_kind(stat, v: VerdictInput, k: int, span) -> tuple[str, float | None]:
    return "toy_kind", 1.25


def _toy_onset(v, intervals, sensor, kind, d) -> tuple[float | None, float | None]:
    return intervals[d.name][sensor][0][0], 0.5


TOY = VerdictDetector(
    "toy",
    "toy test",
    _toy_prepare,
    (TOY_KIND,),
    _toy_kind,
    rank=-1,  # before every other detector: it names the kind
    onset=_toy_onset,
    alone=True,
)


@pytest.fixture()
def toy(monkeypatch):
    """The toy detector registered for one test, by one registry entry."""
    monkeypatch.setitem(VERDICT_DETECTORS, "toy", TOY)
    return TOY


@pytest.fixture(scope="module")
def healthy_log(tmp_path_factory) -> Path:
    log = tmp_path_factory.mktemp("toy") / "healthy.csv"
    simulate_log(load_car("genesis_coupe").corners["rig"].vehicle, parse_road("iso:B@60"), log, 14.0, 200.0, seed=2)
    return log


def test_the_committed_schema_has_the_generated_enums():
    text = SCHEMA.read_text(encoding="utf-8")
    assert schema_text(with_enums(json.loads(text))) == text, "run python -m suspscan.report.schema"
    enums = schema_enums()
    assert list(VERDICT_DETECTORS) == next(v for keys, v in enums.items() if keys[-2:] == ("detected_by", "items"))


def test_integrity_detectors_are_the_entries_that_work_alone():
    assert alone_detectors() == ("flat_line", "full_scale", "rate_of_change", "noise", "spikes", "dropout")
    # Every kind the verdict can name has words, advice and at most one declaration; a
    # gain only the whole car's parity check names.
    assert set(fault_kinds()) == {
        "bias", "drift", "inversion", "stuck", "loss", "over_range", "jumps", "noise", "spikes", "dropout", "gain",
    }  # fmt: skip


def test_a_toy_detector_is_one_registry_entry(toy, healthy_log, tmp_path):
    car = load_car("genesis_coupe")
    vehicle = car.corners["rig"].vehicle
    d = diagnose(healthy_log, vehicle)
    # The verdict: its interval flags the wheel sensor, names the kind and dates it.
    assert d.intervals["toy"]["unsprung"] and d.intervals["toy"]["unsprung"][0][0] == pytest.approx(TOY_FROM_S)
    assert not d.intervals["toy"]["sprung"]
    wheel = d.verdicts["unsprung"]
    assert wheel.status == "fault" and wheel.detected_by == ("toy",)
    assert (wheel.kind, wheel.size, wheel.size_unit) == ("toy_kind", 1.25, "m/s^2")
    assert wheel.onset_s == pytest.approx(TOY_FROM_S) and wheel.onset_uncertainty_s == 0.5
    assert d.verdicts["sprung"].status == "ok"
    assert d.intervals["verdict"]["unsprung"] == d.intervals["toy"]["unsprung"]

    # The summary: detected by it, of its kind, with its advice and its intervals.
    s, _ = write_reports(one_corner(car, "rig", d), tmp_path, ["json", "html"])
    doc = json.loads((tmp_path / "summary.json").read_text())
    sensor = doc["corners"]["rig"]["sensors"]["unsprung"]
    assert sensor["detected_by"] == ["toy"] and sensor["kind"] == "toy_kind"
    assert sensor["advice"] == "check the toy wiring"
    assert sensor["verdict"].startswith("FAULT. A toy fault of about 1.2 m/s² began at about 6.0 s")
    assert {i["detector"] for i in doc["corners"]["rig"]["intervals"]} == {"toy"}
    # The schema: the generated enums take it; the committed ones, written before it, do not.
    committed = json.loads(SCHEMA.read_text())
    jsonschema.validate(doc, with_enums(committed))
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(doc, committed)
    # The HTML report: its label in the verdict and in the intervals table.
    html = (tmp_path / "report.html").read_text()
    text = re.sub(r"<script.*?</script>", "", html, flags=re.S)
    assert "by toy test" in text and ">toy test</td>" in text and "A toy fault" in text

    # A sensor checked alone: the toy works alone, so it runs there too.
    assert "toy" in alone_detectors()
    selector = default_channels(vehicle, input_format(healthy_log))["unsprung"]
    recording = read_log(healthy_log, [selector])
    check = check_alone(recording, selector, "rig", "unsprung", vehicle)
    assert list(check.intervals)[-1] == "toy" and check.intervals["toy"][0][0] == pytest.approx(TOY_FROM_S)
    assert all(not spans for name, spans in check.intervals.items() if name != "toy")


def test_without_the_toy_the_same_log_is_healthy(healthy_log):
    d = diagnose(healthy_log, load_car("genesis_coupe").corners["rig"].vehicle)
    assert "toy" not in d.intervals and {v.status for v in d.verdicts.values()} == {"ok"}
