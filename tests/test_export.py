"""The results export (``analyze --export``) read back with the mcap library, by its
summary (indexed), as a stream and record by record, every CDR message decoded by rosbags
from the file's own ``ros2msg`` schemas and compared with the Diagnosis arrays it was
written from (the decimated topics with the same arrays decimated)."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import NonSeekingReader, make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from typer.testing import CliRunner

from suspscan import api
from suspscan.cli import app
from suspscan.report import export
from suspscan.report.export import BINARY, FIELDS, SCHEMAS, TOPICS

ROOT = Path(__file__).parents[1]
FIXTURES = ROOT / "fixtures"
runner = CliRunner()
SMALL_CHUNKS = 3000  # samples per chunk in the exports below, so that each has several chunks


def _export(tmp: Path, log: Path, residuals_hz: float | None = None) -> tuple[object, dict, Path]:
    path = tmp / "results.mcap"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(export, "SAMPLES_PER_CHUNK", SMALL_CHUNKS)
        if residuals_hz is not None:
            mp.setattr(export, "RESIDUALS_HZ", residuals_hz)
        report = api.analyze_and_report(log, "genesis_coupe", tmp / "r", formats=["json"], export=path)
    ((name, d),) = report.diagnosis.corners.items()
    return d, report.summary["corners"][name], path


def _late(source: Path, dest: Path) -> None:
    """``source`` with each message logged 5 to 5.6 ms after its header stamp (a varying
    latency), so that log times and header stamps tell apart."""
    from mcap.writer import Writer

    with open(source, "rb") as f, open(dest, "wb") as g:
        reader = make_reader(f)
        w = Writer(g)
        w.start(profile="ros2", library="test")
        ids, schema_ids = {}, {}
        for i, (schema, channel, m) in enumerate(reader.iter_messages()):
            if schema.id not in schema_ids:
                schema_ids[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in ids:
                ids[channel.id] = w.register_channel(channel.topic, channel.message_encoding, schema_ids[schema.id])
            late = m.log_time + 5_000_000 + (i % 7) * 100_000
            w.add_message(ids[channel.id], late, m.data, late)
        w.finish()


@pytest.fixture(scope="module")
def stamped(tmp_path_factory):
    """fig07 (MCAP, its messages carry header stamps: the analysis runs on them), logged late."""
    tmp = tmp_path_factory.mktemp("stamped")
    _late(FIXTURES / "fig07_sine_bias.mcap", tmp / "late.mcap")
    return (*_export(tmp, tmp / "late.mcap"), tmp / "late.mcap")


@pytest.fixture(scope="module")
def unstamped(tmp_path_factory):
    """fig09 (CSV: no header stamps, 500 Hz), with r1, r2 at the full grid rate."""
    log = FIXTURES / "fig09_rect_bias.csv"
    return (*_export(tmp_path_factory.mktemp("unstamped"), log, residuals_hz=1000.0), log)


def _layout(path: Path) -> dict[str, str]:
    """The file's ``suspscan.export`` metadata record."""
    with open(path, "rb") as f:
        (m,) = [m for m in make_reader(f).iter_metadata() if m.name == "suspscan.export"]
    return m.metadata


def _every(path: Path) -> tuple[int, int]:
    """Every how many grid samples ``/suspscan/residuals`` and ``/suspscan/lowpassed`` take one."""
    layout = _layout(path)
    return int(layout["residuals_every"]), int(layout["lowpassed_every"])


def _typestore(schemas) -> object:
    ts = get_typestore(Stores.EMPTY)  # every type from the file's own schemas
    for schema in schemas:
        if schema.encoding == "ros2msg":
            ts.register(get_types_from_msg(schema.data.decode(), schema.name))
    return ts


def _read(path: Path, indexed: bool = True, decode: bool = True) -> tuple[dict[str, list], object]:
    """Per topic, (log time, publish time, sequence, decoded message, raw bytes); and
    the typestore built from the file's schemas. Without ``decode``, the messages are
    None (the raw bytes alone)."""
    got: dict[str, list] = {t: [] for t in TOPICS}
    with open(path, "rb") as f:
        reader = make_reader(f) if indexed else NonSeekingReader(f)
        ts = None
        for schema, channel, m in reader.iter_messages():
            if not decode:
                got[channel.topic].append((m.log_time, m.publish_time, m.sequence, None, m.data))
                continue
            if ts is None or schema.name not in ts.types:
                ts = _typestore(reader.get_summary().schemas.values() if indexed else [schema])
            if channel.message_encoding == "cdr":
                assert schema.encoding == "ros2msg" and schema.name == BINARY[channel.topic][0]
                value = ts.deserialize_cdr(m.data, schema.name)
            else:
                assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
                value = json.loads(m.data)
            got[channel.topic].append((m.log_time, m.publish_time, m.sequence, value, m.data))
    return got, ts


def _column(got: list, name: str) -> np.ndarray:
    return np.array([getattr(v, name) for *_, v, _ in got])


def _stamps(got: list) -> np.ndarray:
    return np.array([v.header.stamp.sec * 1_000_000_000 + v.header.stamp.nanosec for *_, v, _ in got], np.int64)


def _source(log: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The source MCAP's log times and header stamps [ns] per topic."""
    ts = get_typestore(Stores.ROS2_HUMBLE)
    out: dict[str, list] = {}
    with open(log, "rb") as f:
        for schema, channel, m in make_reader(f).iter_messages(log_time_order=False):
            if schema.name != "sensor_msgs/msg/Imu":
                continue
            h = ts.deserialize_cdr(m.data, "sensor_msgs/msg/Imu").header.stamp
            out.setdefault(channel.topic, []).append((m.log_time, h.sec * 1_000_000_000 + h.nanosec))
    return {topic: tuple(np.array(c, np.int64) for c in zip(*rows, strict=True)) for topic, rows in out.items()}


def test_the_rates_follow_the_grid():
    assert export.strides(1000.0) == {"/suspscan/residuals": 4, "/suspscan/lowpassed": 20}
    assert export.strides(500.0) == {"/suspscan/residuals": 2, "/suspscan/lowpassed": 10}
    # At or below RESIDUALS_HZ every grid sample is kept; never fewer than one in one.
    assert export.strides(200.0) == {"/suspscan/residuals": 1, "/suspscan/lowpassed": 4}
    assert export.strides(20.0) == {"/suspscan/residuals": 1, "/suspscan/lowpassed": 1}


@pytest.mark.parametrize("which", ["stamped", "unstamped"])
def test_every_message_decodes_to_the_diagnosis_arrays(which, request):
    d, s, path, _ = request.getfixturevalue(which)
    got, _ = _read(path)
    n_raw, n_low = _every(path)
    # stamped: 1 kHz at the default rates (every 4th and 20th sample); unstamped: 500 Hz,
    # r1, r2 at the full rate.
    assert (n_raw, n_low) == ((4, 20) if which == "stamped" else (1, 10))
    assert _layout(path)["layout_version"] == str(export.LAYOUT_VERSION) == "2"
    layout = _layout(path)
    assert float(layout["grid_rate_hz"]) == d.signals.sample_rate
    assert layout["time_source"] == ("header" if which == "stamped" else "log") == d.signals.time_source
    residuals, lowpassed, features, indicators = (got[t] for t in BINARY)
    t = d.signals.time_s
    assert len(residuals) == len(t[::n_raw]) and len(lowpassed) == len(t[::n_low])
    assert len(features) == len(indicators) == len(d.features.time_s)
    for k, name in enumerate(export.RESIDUAL_FIELDS):
        np.testing.assert_array_equal(_column(residuals, name), d.residuals[::n_raw, k].astype(np.float32))
    low = np.column_stack([d.scaled_lowpassed, d.judged])[::n_low]
    for k, name in enumerate(export.LOWPASSED_FIELDS):
        np.testing.assert_array_equal(_column(lowpassed, name), low[:, k].astype(np.float32))
    assert np.isfinite(low).any() and not np.array_equal(low[:, 0], low[:, 2])  # not all NaN, judged apart
    f_ = d.features
    for k in range(2):
        np.testing.assert_array_equal(_column(features, f"mean_r{k + 1}"), f_.mean[:, k].astype(np.float32))
        np.testing.assert_array_equal(_column(features, f"std_r{k + 1}"), f_.std[:, k].astype(np.float32))
        np.testing.assert_array_equal(_column(features, f"decided_r{k + 1}"), f_.valid[:, k])
    np.testing.assert_array_equal(_column(features, "t_s"), f_.time_s)
    np.testing.assert_array_equal(_column(indicators, "t_s"), f_.time_s)
    np.testing.assert_array_equal(_column(indicators, "F_s"), d.indicators[:, 0].astype(np.float32))
    np.testing.assert_array_equal(_column(indicators, "F_u"), d.indicators[:, 1].astype(np.float32))
    for topic in BINARY:
        log_time, publish, seq = (np.array(c) for c in list(zip(*got[topic], strict=True))[:3])
        assert (log_time == publish).all() and (seq == 0).all()
        assert (np.diff(log_time.astype(np.int64)) >= 0).all()
        assert all(hasattr(v, "header") == (which == "stamped") for *_, v, _ in got[topic][:5])
        per_window = topic in ("/suspscan/features", "/suspscan/indicators")
        assert all(hasattr(v, "t_s") == per_window for *_, v, _ in got[topic][:5])  # per sample: the log time
    # Layout 1's per-sample t_s, from the metadata's zero and clock, to the ns.
    stamps = [
        (np.array([m[0] for m in got[topic]]) if which == "unstamped" else _stamps(got[topic]))
        - int(layout["time_zero_ns"])
        for topic in ("/suspscan/residuals", "/suspscan/lowpassed")
    ]
    np.testing.assert_allclose(stamps[0] / 1e9, t[::n_raw], rtol=0, atol=1e-9)
    np.testing.assert_allclose(stamps[1] / 1e9, t[::n_low], rtol=0, atol=1e-9)
    # The decimated topics' messages are at the log times of their own grid samples: the
    # samples both keep, and a window's grid time, get the same log time.
    res_ns, low_ns = (np.array([m[0] for m in got[topic]]) for topic in ("/suspscan/residuals", "/suspscan/lowpassed"))
    both = np.arange(0, len(t), np.lcm(n_raw, n_low))
    np.testing.assert_array_equal(res_ns[both // n_raw], low_ns[both // n_low])
    window_at = np.searchsorted(t, f_.time_s)
    on_grid = t[np.minimum(window_at, len(t) - 1)] == f_.time_s
    assert on_grid.any()
    feature_ns = np.array([m[0] for m in features])
    kept = on_grid & (window_at % n_raw == 0)  # every window where r1, r2 are at the full rate
    assert kept.any() or n_raw > 1
    np.testing.assert_array_equal(feature_ns[kept], res_ns[window_at[kept] // n_raw])
    # Else between the residual messages of the kept samples either side (if any is after).
    before = window_at[on_grid] // n_raw
    inner = before + 1 < len(res_ns)
    assert (res_ns[before] <= feature_ns[on_grid]).all() and inner.sum() >= len(before) - 1
    assert (feature_ns[on_grid][inner] <= res_ns[before[inner] + 1]).all()
    assert len(got["/suspscan/intervals"]) == len(s["intervals"]) and len(got["/suspscan/verdict"]) == 2
    for topic, schema in SCHEMAS.items():
        for *_, m, _ in got[topic]:
            jsonschema.Draft202012Validator(json.loads(schema)).validate(m)
    assert [m for *_, m, _ in got["/suspscan/verdict"]][0]["sprung"] == s["sensors"]["sprung"]
    assert [m for *_, m, _ in got["/suspscan/intervals"]] == [
        {k: i[k] for k in FIELDS["/suspscan/intervals"]} for i in s["intervals"]
    ]


def test_the_times_are_the_source_logs_log_times_and_header_stamps(stamped):
    d, _, path, log = stamped
    got, _ = _read(path)
    source = _source(log)
    log_ns, header_ns = source["/suspension/sprung_imu"]
    # fig07's grid is its body sensor's messages, one for one: each kept sample's log time
    # and header stamp are that message's.
    assert len(d.signals.time_s) == len(log_ns) and (np.diff(header_ns) > 0).all()
    for topic, every in zip(("/suspscan/residuals", "/suspscan/lowpassed"), _every(path), strict=True):
        assert every > 1  # decimated
        np.testing.assert_array_equal(np.array([m[0] for m in got[topic]]), log_ns[::every])
        np.testing.assert_array_equal(_stamps(got[topic]), header_ns[::every])
    assert (header_ns != log_ns).any()  # header stamps and log times differ, so this tells them apart
    # Windows: header stamps at their grid times too (between messages, interpolated).
    at = np.searchsorted(d.signals.time_s, d.features.time_s)
    exact = d.signals.time_s[np.minimum(at, len(log_ns) - 1)] == d.features.time_s
    np.testing.assert_array_equal(_stamps(got["/suspscan/indicators"])[exact], header_ns[at[exact]])
    verdict = [m[0] for m in got["/suspscan/verdict"]]
    # The verdict at grid time 0 (the log's first message, on the header clock) and at the last sample.
    assert verdict[1] == log_ns[-1] and log_ns[0] <= verdict[0] < log_ns[0] + 20_000_000


def test_the_bytes_are_what_rosbags_serialises(stamped, unstamped):
    for _, _, path, _ in (stamped, unstamped):
        got, ts = _read(path)
        for topic in BINARY:
            for *_, value, raw in got[topic][:: max(1, len(got[topic]) // 200)]:
                assert bytes(ts.serialize_cdr(value, BINARY[topic][0])) == raw


def test_the_summary_indexes_every_chunk_and_the_stream_reads_the_same(stamped):
    d, _, path, _ = stamped
    indexed, _ = _read(path)  # read once: the mcap library decodes a message a call
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        by_topic = {c.topic: c.id for c in summary.channels.values()}
        counts = {t: len(v) for t, v in indexed.items()}
        assert set(by_topic) == set(TOPICS)
        assert {t: summary.statistics.channel_message_counts[i] for t, i in by_topic.items()} == counts
        assert summary.statistics.message_count == sum(counts.values())
        assert summary.statistics.chunk_count == len(summary.chunk_indexes) >= len(d.signals.time_s) // SMALL_CHUNKS
        assert len(summary.schemas) == len(summary.channels) == 6
        data_chunks = summary.chunk_indexes[:-1]  # the last holds the JSON topics, over the whole log
        for a, b in zip(data_chunks, data_chunks[1:], strict=False):
            assert a.message_end_time < b.message_start_time  # chunks by time span, not overlapping
        for ci in data_chunks:
            assert set(ci.message_index_offsets) == {by_topic[t] for t in BINARY} or ci is data_chunks[-1]
        # An indexed time-range read returns exactly the messages in the range.
        lo, hi = data_chunks[1].message_start_time, data_chunks[2].message_end_time
        ranged = [m.log_time for _, c, m in reader.iter_messages(topics=["/suspscan/residuals"], start_time=lo,
                                                                  end_time=hi + 1)]  # fmt: skip
    times = np.array([m[0] for m in indexed["/suspscan/residuals"]])
    assert ranged == times[(times >= lo) & (times <= hi)].tolist() and len(ranged) > SMALL_CHUNKS // _every(path)[0]
    streamed, _ = _read(path, indexed=False, decode=False)  # the same bytes: no need to decode them again
    assert {t: [m[4] for m in v] for t, v in streamed.items()} == {
        t: [m[4] for m in sorted(v, key=lambda m: m[0])] for t, v in indexed.items()
    }


@pytest.mark.parametrize("which", ["stamped", "unstamped"])
def test_every_record_reads_back_with_its_crcs(which, request):
    """The mcap library's stream reader, record by record with every CRC checked: one
    metadata record (the one the summary indexes), a message index entry per message of
    each chunk, and the summary's statistics."""
    from mcap.records import Chunk, Message, MessageIndex, Metadata, MetadataIndex, Statistics
    from mcap.stream_reader import StreamReader

    _, _, path, _ = request.getfixturevalue(which)
    with open(path, "rb") as f:
        records = list(StreamReader(f, emit_chunks=True, validate_crcs=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    with open(path, "rb") as f:
        inside = [r for r in StreamReader(f, validate_crcs=True).records if isinstance(r, Message)]
    indexed = sum(len(r.records) for r in records if isinstance(r, MessageIndex))
    (stats,) = [r for r in records if isinstance(r, Statistics)]
    assert len(inside) == indexed == stats.message_count and len(chunks) == stats.chunk_count
    (meta,) = [r for r in records if isinstance(r, Metadata)]
    (meta_index,) = [r for r in records if isinstance(r, MetadataIndex)]
    assert meta.name == meta_index.name == "suspscan.export" and stats.metadata_count == 1
    assert meta.metadata == _layout(path)
    with open(path, "rb") as f:
        f.seek(meta_index.offset)
        raw = f.read(meta_index.length)
    assert raw[0] == 0x0C and int.from_bytes(raw[1:9], "little") == meta_index.length - 9  # the whole record


def test_analyze_exports_through_the_cli(tmp_path, corner_of):
    out = tmp_path / "results.mcap"
    result = runner.invoke(
        app,
        ["analyze", str(FIXTURES / "fig07_sine_bias.mcap"), "--out", str(tmp_path / "r"), "--format", "json",
         "--export", str(out), "--quiet"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    s = corner_of(json.loads((tmp_path / "r" / "summary.json").read_text()))
    got, _ = _read(out)
    samples = round(s["log"]["duration_s"] * s["log"]["sample_rate_hz"])
    n_raw, n_low = _every(out)
    assert len(got["/suspscan/residuals"]) == -(-samples // n_raw) and len(got["/suspscan/lowpassed"]) == -(
        -samples // n_low
    )
    assert len(got["/suspscan/features"]) == len(got["/suspscan/indicators"]) > 100
    assert len(got["/suspscan/intervals"]) == len(s["intervals"]) and len(got["/suspscan/verdict"]) == 2
    assert all(hasattr(v, "header") for t in ("/suspscan/residuals", "/suspscan/lowpassed") for *_, v, _ in got[t][:10])
