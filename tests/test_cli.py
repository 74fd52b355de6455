"""The command line as a whole: help, version, `design`, and no tracebacks."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from suspscan.cli import app
from suspscan.version import __version__

runner = CliRunner()


def commands():
    import typer.main

    return sorted(typer.main.get_command(app).commands)


@pytest.mark.parametrize("name", commands())
def test_every_command_has_help(name):
    result = runner.invoke(app, [name, "--help"])
    assert result.exit_code == 0
    assert len(result.stdout.strip()) > 40


def test_version():
    result = runner.invoke(app, ["--version"])
    assert result.stdout.strip() == f"suspscan {__version__}"


def test_python_dash_m_runs_the_cli():
    result = subprocess.run([sys.executable, "-m", "suspscan", "--version"], capture_output=True, text=True)
    assert result.returncode == 0 and __version__ in result.stdout


def test_design_writes_plots_json_and_html(tmp_path):
    out = tmp_path / "d"
    result = runner.invoke(app, ["design", "genesis_coupe", "--out", str(out), "--points", "9"])
    assert result.exit_code == 0, result.output
    assert "paper: Lambda = diag(-1, -0.35)" in result.stdout
    assert "best on grid" in result.stdout
    assert (out / "design_index.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "design_index.svg").read_text().lstrip().startswith("<?xml")
    data = json.loads((out / "design.json").read_text())
    assert data["schema"] == "suspscan.design/1"
    assert [p["label"] for p in data["points"]][:2] == ["paper", "best on grid"]
    html = (out / "design.html").read_text()
    assert "data:image/png;base64," in html and "http" not in html.replace("http-equiv", "")
    assert not list(out.glob("*.part"))


def test_design_escapes_config_strings_in_html(tmp_path):
    config = tmp_path / "x.toml"
    from pathlib import Path

    text = (Path(__file__).parents[1] / "suspscan" / "config" / "vehicles" / "genesis_coupe.toml").read_text()
    config.write_text(text.replace('description = "', 'description = "<script>alert(1)</script>'))
    out = tmp_path / "d"
    result = runner.invoke(app, ["design", str(config), "--out", str(out), "--points", "5"])
    assert result.exit_code == 0, result.output
    html = (out / "design.html").read_text()
    assert "<script>" not in html and "&lt;script&gt;alert(1)&lt;/script&gt;" in html


def test_design_rejects_a_bad_range():
    result = runner.invoke(app, ["design", "genesis_coupe", "--slowest", "5", "--fastest", "1"])
    assert result.exit_code == 2
    assert result.stderr.startswith("error: --slowest and --fastest")


def test_design_into_an_unwritable_place_is_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    result = runner.invoke(app, ["design", "genesis_coupe", "--out", str(blocker / "sub"), "--points", "5"])
    assert result.exit_code == 2
    assert result.stderr.count("\n") == 1 and "cannot write the design files" in result.stderr


def test_unknown_option_is_a_usage_error_exit_2():
    result = runner.invoke(app, ["check", "genesis_coupe", "--nope"])
    assert result.exit_code == 2


def test_simulate_then_inject_through_the_cli(tmp_path):
    log = tmp_path / "drive.bag"
    result = runner.invoke(
        app,
        [
            "simulate",
            "--out",
            str(log),
            "--road",
            "rect",
            "--duration",
            "3",
            "--rate",
            "200",
            "--fault",
            "sprung:bias:0.5@1",
            "--seed",
            "4",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "wrote" in result.stderr and "sprung:bias:0.5@1" in result.stderr
    out = tmp_path / "drive_loss.bag"
    result = runner.invoke(app, ["inject", str(log), "--fault", "unsprung:loss@2-2.5", "--out", str(out)])
    assert result.exit_code == 0, result.output
    doc = json.loads((tmp_path / "drive_loss.bag.labels.json").read_text())
    assert [f["spec"] for f in doc["faults"]] == ["sprung:bias:0.5@1", "unsprung:loss@2-2.5"]


def test_simulate_a_ros2_bag_needs_the_format_flag(tmp_path):
    result = runner.invoke(app, ["simulate", "--out", str(tmp_path / "bag"), "--duration", "1", "--rate", "100"])
    assert result.exit_code == 2 and "--format ros2-sqlite3 or ros2-mcap" in result.stderr
    result = runner.invoke(
        app,
        [
            "simulate",
            "--out",
            str(tmp_path / "bag"),
            "--format",
            "ros2-mcap",
            "--duration",
            "1",
            "--rate",
            "100",
            "--quiet",
        ],
    )
    assert result.exit_code == 0 and (tmp_path / "bag" / "metadata.yaml").is_file()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--road", "moon"], "unknown road"),
        (["--fault", "sprung:bias"], "missing @START"),
        (["--rate", "20"], "--rate: expected 100 to 5000 Hz"),
        (["--vehicle", "genesis"], "did you mean"),
    ],
)
def test_simulate_bad_input_is_one_line_exit_2(tmp_path, args, message):
    result = runner.invoke(app, ["simulate", "--out", str(tmp_path / "x.csv"), *args])
    assert result.exit_code == 2
    assert result.stderr.startswith("error: ") and message in result.stderr and result.stderr.count("\n") == 1


def test_inject_needs_a_fault_and_an_existing_log(tmp_path):
    result = runner.invoke(
        app, ["inject", str(tmp_path / "nope.mcap"), "--out", str(tmp_path / "o.mcap"), "--fault", "sprung:bias@1"]
    )
    assert result.exit_code == 2 and "no such log" in result.stderr
    result = runner.invoke(app, ["inject", str(tmp_path / "nope.mcap"), "--out", str(tmp_path / "o.mcap")])
    assert result.exit_code == 2 and "at least one --fault" in result.stderr


def test_help_and_version_do_not_import_the_jobs_modules():
    # The command that runs imports suspscan.api and what it needs (about 2 s of scipy,
    # scikit-learn and the report libraries); --help, --version and a usage error do not.
    code = (
        "import sys, suspscan.cli; heavy = {'scipy', 'sklearn', 'matplotlib', 'bokeh', 'reportlab'}; "
        "print(sorted(heavy & {m.split('.')[0] for m in sys.modules}))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "[]", done.stdout
