"""What the tests of the streamed analysis share (a helper module, as ``fuzzing.py``: no
test module imports another): a recording handed out in slices, the fixtures with each
corner that logs both accelerometers, and the equality of two ``Signals``."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from suspscan.api import as_car
from suspscan.datatypes import Channel, Recording
from suspscan.diagnosis.conditioning import Signals
from suspscan.formats.ingest import logged_sensors

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"


@dataclass
class Sliced:
    """A recording handed out in slices of ``size`` samples of every channel; ``reads``
    counts the passes over it."""

    rec: Recording
    size: int
    reads: int = 0

    @property
    def channels(self) -> dict[str, Channel]:
        return {s: cut(ch, slice(0, 0)) for s, ch in self.rec.channels.items()}

    def pieces(self):
        self.reads += 1
        longest = max(len(ch.log_ns) for ch in self.rec.channels.values())
        for a in range(0, longest, self.size):
            yield {s: cut(ch, slice(a, a + self.size)) for s, ch in self.rec.channels.items()}


def cut(ch: Channel, part: slice) -> Channel:
    """The samples ``part`` of a channel."""
    header = None if ch.header_ns is None else ch.header_ns[part]
    return replace(ch, log_ns=ch.log_ns[part], values=ch.values[part], header_ns=header)


def assert_same_signals(streamed: Signals, whole: Signals) -> None:
    for name in ("time_s", "accel", "valid", "clipped", "over_range"):
        a, b = getattr(streamed, name), getattr(whole, name)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), name
    for name in ("sample_rate", "segments", "channels", "warnings", "time_source", "gravity_removed", "quanta"):
        assert getattr(streamed, name) == getattr(whole, name), name


def fixture_logs() -> list[Path]:
    """Every log in fixtures/ (a labels sidecar beside it)."""
    return sorted(p.with_name(p.name.removesuffix(".labels.json")) for p in FIXTURES.glob("*.labels.json"))


def config_of(log: Path) -> str:
    """The config a fixture was written for (as ``benchmarks/fixture_summaries.py`` finds it)."""
    for config in sorted(FIXTURES.glob("*.toml")):
        if log.name.startswith(config.stem + "_"):
            return str(config)
    return "genesis_coupe_car" if log.name.startswith("car_") else "genesis_coupe"


def fixture_corners() -> list[tuple[Path, str]]:
    """Every fixture with every corner of its config that logs both accelerometers."""
    return [(log, name) for log in fixture_logs() for name, corner in as_car(config_of(log)).corners.items()
            if set(logged_sensors(corner.vehicle)) >= {"sprung", "unsprung"}]  # fmt: skip
