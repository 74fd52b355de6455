"""The committed fixtures: regenerated bit for bit by their script, within the size limits."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from suspscan.formats import input_format, read_labels
from suspscan.formats.ingest import read_log

ROOT = Path(__file__).parents[1]
FIXTURES = ROOT / "fixtures"
SOURCES = {"make_fixtures.py"}
"""The fixtures' sources besides the configs (``*.toml``: the example rig and the layouts')."""


def logs():
    return sorted(
        p
        for p in FIXTURES.iterdir()
        if p.name not in SOURCES and not p.name.endswith((".labels.json", ".dbc", ".toml"))
    )


def files(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name not in SOURCES and p.suffix != ".toml" and "__pycache__" not in p.parts
    }


def size(path: Path) -> int:
    return path.stat().st_size if path.is_file() else sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


PINNED = ("numpy", "scipy", "rosbags", "mcap", "zstandard", "python-can")


def pinned_versions_installed() -> bool:
    """True when the packages that fix the fixtures' bytes are at CI's pinned versions."""
    pins = dict(
        line.split("==", 1) for line in (ROOT / ".ci" / "constraints.txt").read_text().splitlines() if "==" in line
    )
    return all(metadata.version(name) == pins.get(name) for name in PINNED)


@pytest.mark.slow
def test_fixtures_regenerate(tmp_path):
    """Bit for bit under CI's pinned versions; under others (the README's unpinned
    install), the same labels and the same decoded samples to 1e-9 m/s^2."""
    subprocess.run(
        [sys.executable, str(FIXTURES / "make_fixtures.py"), "--out", str(tmp_path)], check=True, capture_output=True
    )
    if pinned_versions_installed():
        assert files(tmp_path) == files(FIXTURES)
        return
    for log in logs():
        doc = read_labels(log)
        assert read_labels(tmp_path / log.name) == doc
        selectors = [doc["channels"]["sprung"], doc["channels"]["unsprung"]]
        dbc = [FIXTURES / "suspscan_accel.dbc"]
        old, new = read_log(log, selectors, dbc=dbc), read_log(tmp_path / log.name, selectors, dbc=dbc)
        for sel in selectors:
            assert np.array_equal(old.channels[sel].log_ns, new.channels[sel].log_ns)
            assert np.allclose(old.channels[sel].values, new.channels[sel].values, rtol=0, atol=1e-9)


def test_fixture_sizes_are_within_the_limits():
    assert all(size(p) < 2_000_000 for p in logs())
    assert size(FIXTURES) < 20_000_000


def test_every_format_is_among_the_fixtures_and_each_has_labels():
    formats = {input_format(p).name for p in logs()}
    assert formats >= {"csv", "ros1", "ros2-sqlite3", "ros2-mcap", "mdf4", "blf"}
    assert {read_labels(p)["format"] for p in logs()} == {
        "csv",
        "mcap",
        "mcap-json",
        "ros1",
        "ros2-sqlite3",
        "ros2-mcap",
        "mdf4",
        "blf",
    }


@pytest.mark.parametrize(
    ("name", "sensor", "start"),
    [
        ("fig07_sine_bias.mcap", "sprung", 4.0),
        ("fig08_sweep_bias.bag", "unsprung", 7.0),
        ("fig14_sweep_sprung_loss", "sprung", 7.0),
        ("fig17_sine_unsprung_noise.mcap", "unsprung", 12.0),
    ],
)
def test_fixture_labels_follow_the_paper(name, sensor, start):
    doc = read_labels(FIXTURES / name)
    assert any(f["sensor"] == sensor and f["start_s"] == start for f in doc["faults"])
    assert doc["meta"]["vehicle"] == "genesis_coupe"
