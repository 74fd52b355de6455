"""`check`: the library report and the command, its JSON and its exit codes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from suspscan import load_vehicle
from suspscan.cli import app
from suspscan.model.check import check_vehicle

runner = CliRunner()
PAPER_L1 = np.array([0.0920, -0.5368, 0.3697, 0.1289])
PAPER_V1 = np.array([-0.4632, -0.3682])


def run(*args):
    result = runner.invoke(app, list(args))
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    return result


def test_check_json_meets_the_acceptance_figures():
    result = run("check", "genesis_coupe", "--json")
    assert result.exit_code == 0
    data = json.loads(result.stdout)
    assert data["schema"] == "suspscan.check/1"  # a documented name that scripts match on
    for key in ("params", "findings", "assumptions", "L", "V", "poles", "fault_dc_gain", "index"):
        assert key in data
    L, V = np.array(data["L"]), np.array(data["V"])
    np.testing.assert_allclose(L[:, 0], PAPER_L1, rtol=0.01)
    np.testing.assert_allclose(V[:, 0], PAPER_V1, rtol=0.01)
    poles = np.array([p["real"] + 1j * p["imag"] for p in data["poles"]])
    for lam in (-1.0, -0.35):
        assert np.min(np.abs(poles - lam)) < 1e-6
    g = np.abs(np.array(data["fault_dc_gain"]))
    assert max(g[0, 1], g[1, 0]) < 0.01 * min(g[0, 0], g[1, 1])
    assert all(a["holds"] for a in data["assumptions"])
    assert data["params"][0] == {"symbol": "m_s", "quantity": "Sprung mass", "value": 374.03, "unit": "kg"}


def test_check_explains_the_second_columns_by_the_choice_of_j():
    result = check_vehicle(load_vehicle("genesis_coupe"))
    p = result.published
    assert max(p.column_error_L[0], p.column_error_V[0]) < 0.01
    assert p.column_error_V[1] > 0.1  # pinv(C) does not give the printed second column
    assert p.fit_error < 2e-3  # another right inverse of C does, to the printed digits
    model_C = result.observer.C
    np.testing.assert_allclose(model_C @ p.J_fit, np.eye(2), atol=1e-9)


def test_check_prints_tables_for_people():
    result = run("check", "genesis_coupe")
    assert result.exit_code == 0
    for text in (
        "Sprung mass",
        "374.03",
        "Theorem 1 assumptions",
        "Observer gain L",
        "Post filter V",
        "Poles of A + L C",
        "-0.35",
        "Performance index",
        "published",
    ):
        assert text in result.stdout, text


def test_check_against_shows_deviations_and_their_effect():
    result = run("check", "genesis_coupe", "--against", "mathworks_qcar", "--json")
    assert result.exit_code == 0
    against = json.loads(result.stdout)["against"]
    dev = {d["symbol"]: d for d in against["deviations"]}
    assert dev["m_s"]["relative"] == pytest.approx(300.0 / 374.03 - 1)
    assert against["isolating"] is True
    ref, other = np.array(against["road_gain_reference"]), np.array(against["road_gain_other"])
    assert ref.shape == other.shape == (3, 2)
    assert not np.allclose(ref, other)  # the healthy residual level changes with the plant
    human = run("check", "genesis_coupe", "--against", "mathworks_qcar")
    assert "still isolating" in human.stdout and "-50.8%" in human.stdout


def test_reference_design_on_itself_has_the_design_road_gain():
    v = load_vehicle("genesis_coupe")
    result = check_vehicle(v, against=v)
    np.testing.assert_allclose(result.against.road_gain_reference, result.against.road_gain_other)
    # At c0 the true plant is the design model, and the road reaches r with gain ~1.
    assert 0.8 < result.against.road_gain_reference[1].max() < 1.3


CONFIG = """\
format = 1
name = "rig"
[quarter_car]
sprung_mass = 374.03
unsprung_mass = 52.25
spring_stiffness = 22080.0
tire_stiffness = 248193.0
nominal_damping = 1562.0
control_damping = [0.0, 6096.77]
[sensors]
sprung_range = 19.6133
unsprung_range = 490.3325
[observer]
eigenvalues = EIG
"""


def test_a_config_that_loads_but_fails_a_check_exits_1(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text(CONFIG.replace("EIG", "[0.5, -0.35]"))
    result = run("check", str(path), "--json")
    assert result.exit_code == 1
    data = json.loads(result.stdout)
    assert data["L"] is None
    assert any(f["level"] == "error" and "negative eigenvalues" in f["message"] for f in data["findings"])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("format = 1\nname = ", "not valid TOML"),
        (CONFIG.replace("EIG", "[-1.0, -0.35]").replace("sprung_mass", "sprung_mas"), "did you mean 'sprung_mass'"),
        (CONFIG.replace("EIG", '"fast"'), "observer.eigenvalues: expected two numbers"),
        (CONFIG.replace("EIG", "[-1.0, -0.35]").replace("22080.0", "22.08"), "looks like N/mm"),
    ],
)
def test_a_config_that_cannot_load_is_one_line_and_exit_2(tmp_path, text, message):
    path = tmp_path / "rig.toml"
    path.write_text(text)
    result = run("check", str(path))
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}: ")
    assert message in lines[0]
    assert "Traceback" not in result.output


def test_unknown_vehicle_exit_2_with_suggestion():
    result = run("check", "genesis")
    assert result.exit_code == 2
    assert "did you mean 'genesis_coupe'" in result.stderr


def test_check_reports_the_parity_space_design_beside_the_fio():
    result = run("check", "genesis_coupe", "--json")
    parity = json.loads(result.stdout)["parity_space"]
    assert parity["outputs"] == ["sprung", "unsprung"] and parity["sample_rate_hz"] == 500.0
    assert 2 <= parity["order"] <= 24
    assert len(parity["ratio"]) == 2 and min(parity["ratio"]) > 0
    np.testing.assert_allclose(parity["bias_gain"], np.eye(2), atol=1e-9)
    assert parity["decoupling"]["state"] < 1e-12
    assert parity["decoupling"]["road_decoupled_isolates"] is False
    text = run("check", "genesis_coupe").stdout
    for phrase in ("Parity space at 500 Hz", f"order s = {parity['order']}", "Parity decoupling", "cannot isolate"):
        assert phrase in text, phrase


def test_check_says_why_a_single_sensor_has_no_parity_space():
    import dataclasses

    vehicle = dataclasses.replace(load_vehicle("genesis_coupe"), fitted=("sprung",))
    data = check_vehicle(vehicle).to_dict()
    assert "at least two outputs" in data["parity_space"]["error"]
