"""What the tests of the streamed analysis share (a helper module, as ``fuzzing.py``: no
test module imports another): a recording handed out in slices, the fixtures with each
corner that logs both accelerometers, the equality of two ``Signals`` and of two
``ReportSeries``, and a gap cut into an MCAP log."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import Writer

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


def copy_mcap(path: Path, out: Path, keep=None, rename=None) -> Path:
    """A copy of the MCAP log ``path``, with the real reader and writer: the messages
    ``keep(message, k, first_ns)`` keeps (k: its number on its channel; first_ns: the
    log's first log time [ns]; all without ``keep``), the topics renamed by ``rename``."""
    with open(path, "rb") as src, open(out, "wb") as dst:
        reader = make_reader(src)
        writer = Writer(dst)
        header = reader.get_header()
        writer.start(profile=header.profile, library=header.library)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        seen: dict[int, int] = {}
        first = None
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            first = message.log_time if first is None else first
            seen[channel.id] = k = seen.get(channel.id, -1) + 1
            if keep is not None and not keep(message, k, first):
                continue
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                sid = schemas[schema.id] if schema is not None else 0
                topic = rename(channel.topic) if rename else channel.topic
                channels[channel.id] = writer.register_channel(topic, channel.message_encoding, sid,
                                                               dict(channel.metadata))  # fmt: skip
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time,
                               message.sequence)  # fmt: skip
        writer.finish()
    return out


def with_gap(path: Path, out: Path, start_s: float, stop_s: float) -> None:
    """A copy of the MCAP log ``path`` without the messages logged from ``start_s`` to
    ``stop_s`` after its first one [s], on every topic: a gap in both channels."""
    copy_mcap(path, out, lambda m, k, first: not start_s <= (m.log_time - first) / 1e9 <= stop_s)


def assert_same_series(a, b) -> None:
    """Two :class:`ReportSeries` equal in every field, NaN equal to NaN."""
    for name in ("index", "time_s", "segment"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert set(a.values) == set(b.values)
    for name in a.values:
        np.testing.assert_array_equal(a.values[name], b.values[name], err_msg=name)
    assert {c: set(p) for c, p in a.envelopes.items()} == {c: set(p) for c, p in b.envelopes.items()}
    for c, per in a.envelopes.items():
        for name, rows in per.items():
            np.testing.assert_array_equal(rows, b.envelopes[c][name], err_msg=f"{c} {name}")
    for name in ("detail", "detail_spans", "flagged", "zooms", "n_samples", "first_s", "last_s", "sample_rate"):
        assert getattr(a, name) == getattr(b, name), name
    assert {d: set(p) for d, p in a.peaks.items()} == {d: set(p) for d, p in b.peaks.items()}
    for det, per in a.peaks.items():
        for sensor, peaks in per.items():
            np.testing.assert_array_equal(peaks, b.peaks[det][sensor], err_msg=f"{det} {sensor}")
