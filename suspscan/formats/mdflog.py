"""ASAM MDF logs (MDF 4 ``.mf4`` and MDF 3 ``.mdf``), read and written with asammdf.

A measurement tool writes each ECU or device cycle as a channel group with its own time
base (the group's master channel, in seconds from the file's start time). A channel is
named by its name alone, or ``NAME@GROUP`` where several groups hold that name. Values
come through the file's conversion (linear, rational, table), in the unit the file
states; conversions to text (value tables) are not numbers and are not listed. Opening
a file reads its metadata only; asammdf then reads the data blocks of the groups that
hold the selected channels, not the whole file.

A logger's CAN bus logging (channel groups of bus events with a ``CAN_DataFrame``
structure) is read as frames and decoded through ``--dbc``, as a BLF file is
(:mod:`~suspscan.formats.canlog`): its signals are ``MESSAGE.SIGNAL``.
"""

from __future__ import annotations

import gc
import sys
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.datatypes import DEFLECTION, SENSORS, Channel, Recording, SensorLog, Topic
from suspscan.errors import SuspscanError
from suspscan.formats import canlog
from suspscan.formats.base import Fields, LogError, Targets, library_call, reason
from suspscan.formats.canframes import Frames, dbc_signals, load_dbcs
from suspscan.formats.extras import need
from suspscan.selectors import parse_selector

BUS_EVENT = 0x0002  # channel group flag: the group logs bus events (ASAM MDF 4.1, CG flags bit 1)
CAN_FRAME = "CAN_DataFrame"  # the structure channel of CAN bus logging (ASAM MDF bus logging)
TEXT_CONVERSIONS = (7, 8, 10, 11)  # value to text, value range to text, text to value, text to text
MASTER_TYPES = (2, 3)  # master, virtual master
LAST_NUMERIC_TYPE = 5  # data types 0-5 are integers and floats of either byte order


def _asammdf() -> Any:
    return need("mdf", "asammdf")


def _open(path: Path) -> Any:
    mdf_class = _asammdf().MDF
    # On a damaged file asammdf raises from inside its constructor, and the half-built
    # object then fails again in __del__, which Python would print as a traceback; that
    # second failure says nothing the first did not, so it is silenced while the first
    # one's traceback (which holds the object) is dropped.
    hook = sys.unraisablehook
    sys.unraisablehook = lambda _: None
    try:
        try:
            return mdf_class(path)
        except Exception as err:  # noqa: BLE001 - asammdf raises many types on bad bytes
            failure = reason(err)
        gc.collect()  # the half-built object sits in a reference cycle
    finally:
        sys.unraisablehook = hook
    raise LogError(f"{path}: not a readable MDF file ({failure})")


def _start_ns(path: Path, mdf: Any) -> int:
    """The measurement's start [ns since the epoch], from the file header."""
    with library_call(path, "damaged MDF file header (its start time)"):
        return int(round(mdf.header.start_time.timestamp() * 1e9))


def _bus_groups(mdf: Any) -> list[int]:
    """The channel groups that log CAN frames."""
    return [
        g
        for g, group in enumerate(mdf.groups)
        if getattr(group.channel_group, "flags", 0) & BUS_EVENT and any(c.name == CAN_FRAME for c in group.channels)
    ]


def _numeric(mdf: Any) -> dict[tuple[int, int], str]:
    """(group, index) -> name of every numeric channel (the CAN frames' fields are not)."""
    out = {}
    bus = set(_bus_groups(mdf))
    for g, group in enumerate(mdf.groups):
        if g in bus:
            continue
        for i, ch in enumerate(group.channels):
            conversion = getattr(ch.conversion, "conversion_type", None)
            if ch.channel_type in MASTER_TYPES or ch.data_type > LAST_NUMERIC_TYPE or conversion in TEXT_CONVERSIONS:
                continue
            out[(g, i)] = ch.name
    return out


def _listed_names(numeric: dict[tuple[int, int], str]) -> dict[tuple[int, int], str]:
    """The name ``channels`` lists: NAME, or NAME@GROUP where the name is in several groups."""
    groups: dict[str, set[int]] = {}
    for (g, _), name in numeric.items():
        groups.setdefault(name, set()).add(g)
    return {(g, i): (name if len(groups[name]) == 1 else f"{name}@{g}") for (g, i), name in numeric.items()}


def _find(path: Path, sel: str, numeric: dict[tuple[int, int], str]) -> tuple[int, int] | None:
    """The (group, index) a selector names, or None when no numeric channel has its name."""
    parsed = parse_selector(sel)
    name = parsed.source if parsed.source is not None else parsed.rest
    if parsed.source is not None and parsed.rest:
        raise SuspscanError(f"selector {sel!r}: an MDF channel has no fields; drop {parsed.rest!r}")
    hits = [(g, i) for (g, i), n in numeric.items() if n == name and parsed.group in (None, g)]
    if len(hits) > 1:
        groups = ", ".join(str(g) for g, _ in hits)
        raise SuspscanError(f"{path}: channel {name!r} is in groups {groups}; add @GROUP, e.g. {name}@{hits[0][0]}")
    return hits[0] if hits else None


CHUNK_RECORDS = 100_000
"""Records read per select: the whole group at once held asammdf's copy of the group's
records and float64 time stamps beside suspscan's arrays (4.1x the two arrays in RSS on
an hour at 1 kHz, against 2.3x in chunks of this size, which also read faster)."""


def _read_groups(
    path: Path, mdf: Any, numeric: dict[tuple[int, int], str], places: list[tuple[int, int]], start: int, progress: Any
) -> tuple[dict[tuple[int, int], np.ndarray], dict[int, np.ndarray], dict[tuple[int, int], str | None]]:
    """The samples of the channels at ``places``, the log times of their groups [ns]
    and their units, read group by group in chunks of records into arrays of their own;
    the channels of a group share one pass and one time base."""
    samples: dict[tuple[int, int], np.ndarray] = {}
    times: dict[int, np.ndarray] = {}
    units: dict[tuple[int, int], str | None] = {}
    groups = sorted({g for g, _ in places})
    for done, g in enumerate(groups):
        members = [w for w in places if w[0] == g]
        total = int(mdf.groups[g].channel_group.cycles_nr)
        size = path.stat().st_size
        if total > size:  # a record takes a byte at least: the count is damaged
            raise LogError(
                f"{path}: damaged MDF channel group {g}: it counts {total} records in a file of {size} bytes"
            )
        ns = np.empty(total, dtype=np.int64)
        at = 0
        for offset in range(0, max(total, 1), CHUNK_RECORDS):
            with library_call(path, "the selected channels do not read"):
                chunk = mdf.select(
                    [(numeric[w], *w) for w in members],
                    copy_master=False,
                    record_offset=offset,
                    record_count=min(CHUNK_RECORDS, total - offset) or None,
                )
            size = min(len(chunk[0].timestamps), total - at)
            ns[at : at + size] = start + np.rint(np.asarray(chunk[0].timestamps[:size], dtype=float) * 1e9)
            for w, signal in zip(members, chunk, strict=True):
                part = np.asarray(signal.samples)[:size]
                if w not in samples:
                    samples[w] = np.empty((total, *part.shape[1:]), dtype=part.dtype)
                    units[w] = str(signal.unit or "").strip() or None
                samples[w][at : at + size] = part
            at += size
            if size == 0:
                break
        times[g] = ns[:at]
        for w in members:
            samples[w] = samples[w][:at]
        if progress is not None:
            progress((done + 1) / len(groups))
    return samples, times, units


def _can_frames(path: Path, mdf: Any, groups: list[int], start: int) -> Frames:
    """The CAN frames of the bus-logging groups, in time order. A frame's bus is its
    ``BusChannel`` (``CAN1`` for 1)."""
    parts = []
    with library_call(path, "the CAN bus logging does not read"):
        for g in groups:
            signal = mdf.get(CAN_FRAME, group=g)
            frame = signal.samples
            names = frame.dtype.names or ()
            if f"{CAN_FRAME}.ID" not in names or f"{CAN_FRAME}.DataBytes" not in names:
                continue
            ns = np.asarray(signal.timestamps, dtype=float) * 1e9
            data = np.asarray(frame[f"{CAN_FRAME}.DataBytes"], dtype=np.uint8).reshape(len(frame), -1)
            count = frame[f"{CAN_FRAME}.DataLength"] if f"{CAN_FRAME}.DataLength" in names else np.full(len(frame), 8)
            ide = frame[f"{CAN_FRAME}.IDE"] if f"{CAN_FRAME}.IDE" in names else np.zeros(len(frame))
            bus = frame[f"{CAN_FRAME}.BusChannel"] if f"{CAN_FRAME}.BusChannel" in names else np.ones(len(frame))
            ids = np.asarray(frame[f"{CAN_FRAME}.ID"], dtype=np.uint32)
            # Some loggers set bit 31 of the identifier for a 29-bit one instead of IDE.
            extended = (np.asarray(ide) != 0) | (ids >> 31 == 1)
            parts.append((start + np.rint(ns).astype(np.int64), ids & 0x1FFFFFFF, extended, bus, count, data))
    if not parts:
        raise SuspscanError(f"{path}: the CAN bus logging holds no {CAN_FRAME}.ID and .DataBytes")
    t = np.concatenate([p[0] for p in parts])
    order = np.argsort(t, kind="stable")
    width = max(p[5].shape[1] for p in parts)
    data = np.concatenate([np.pad(p[5], ((0, 0), (0, width - p[5].shape[1]))) for p in parts])
    bus_numbers = np.concatenate([np.asarray(p[3], dtype=np.int64) for p in parts])
    buses = tuple(f"CAN{int(b)}" for b in np.unique(bus_numbers))
    return Frames(
        t_ns=t[order],
        can_id=np.concatenate([p[1] for p in parts])[order],
        extended=np.concatenate([p[2] for p in parts])[order],
        bus=np.searchsorted(np.unique(bus_numbers), bus_numbers).astype(np.int16)[order],
        length=np.minimum(np.concatenate([np.asarray(p[4], dtype=np.int16) for p in parts]), width)[order],
        data=data[order],
        buses=buses,
    )


def _bus_signals(
    path: Path, mdf: Any, start: int, selectors: list[str], dbc: Any
) -> tuple[list[Topic], dict[str, Channel], list[str]]:
    """The CAN signals in the file's bus logging: through the DBC, else listed by identifier."""
    groups = _bus_groups(mdf)
    if not groups:
        return [], {}, []
    frames = _can_frames(path, mdf, groups, start)
    counts = canlog.frame_counts(frames)
    if not dbc:
        if selectors:
            raise SuspscanError(
                f"{path}: no channel {selectors[0]!r}; the file logs CAN frames, whose signals need --dbc FILE"
            )
        return canlog.listing_by_id(counts), {}, [canlog.NO_DBC]
    signals = dbc_signals(load_dbcs(dbc))
    return canlog.decode_signals(path, frames, counts, signals, selectors)


def read(
    path: Path,
    selectors: list[str] | None = None,
    fast: bool = True,
    progress: Any = None,
    dbc: Any = None,
    **_: Any,
) -> Recording:
    """Read an MDF file: every numeric channel as a topic, the ``selectors`` as channels;
    CAN bus logging through the ``dbc`` files, its signals as ``MESSAGE.SIGNAL``."""
    mdf = _open(path)
    start = _start_ns(path, mdf)
    numeric = _numeric(mdf)
    listed = _listed_names(numeric)
    on_bus = [sel for sel in selectors or [] if _find(path, sel, numeric) is None]
    bus_topics, bus_channels, warnings = _bus_signals(path, mdf, start, on_bus, dbc)
    found = {sel: where for sel in selectors or [] if (where := _find(path, sel, numeric)) is not None}
    samples, times, units = _read_groups(path, mdf, numeric, sorted(set(found.values())), start, progress)
    channels = {}
    for sel, where in found.items():
        values = samples[where]
        if values.ndim != 1 or values.dtype.kind not in "iufb":
            raise SuspscanError(f"{path}: channel {sel!r} holds {values.dtype} samples, not one number per cycle")
        channels[sel] = Channel(sel, f"MDF {mdf.version}", times[where[0]], values, unit=units[where])
    # A listing reads every group's time base for its span; a read of selected channels
    # leaves the other groups' data unread (their spans stay unknown).
    spans = {g: (int(t[0]), int(t[-1])) for g, t in times.items() if len(t)}
    if not selectors:
        with library_call(path, "damaged MDF channel group"):
            for g in sorted({g for g, _ in numeric}):
                t = mdf.get_master(g)
                if len(t):
                    spans[g] = (start + int(round(float(t[0]) * 1e9)), start + int(round(float(t[-1]) * 1e9)))
    topics = []
    for (g, i), name in listed.items():
        a, b = spans.get(g, (start, start))
        count = int(mdf.groups[g].channel_group.cycles_nr)
        with library_call(path, "damaged MDF channel"):
            unit = mdf.get_channel_unit(numeric[(g, i)], g, i) or "no unit"
        topics.append(Topic(name, f"MDF {mdf.version} channel ({unit})", count, a, b))
    if progress is not None:
        progress(1.0)
    # Times count from the measurement's start, the zero of every group's time base.
    return Recording(
        str(path),
        f"mdf{mdf.version[0]}",
        tuple(sorted(topics, key=lambda t: t.name)) + tuple(bus_topics),
        channels | bus_channels,
        start,
        tuple(warnings),
    )


def write(path: Path, log: SensorLog, channels: dict[str, str], labels: list, version: str = "4.10") -> None:
    """Write a :class:`SensorLog` as an MDF file: one channel group of the two
    accelerations in m/s^2 (and a ride height in m, where the channels name one) as
    float32, named by the selectors, as a measurement tool's float channels are stored.
    The labels stay in the sidecar."""
    asammdf = _asammdf()
    mdf = asammdf.MDF(version=version)
    mdf.header.start_time = _utc(log.start_ns)
    wanted = [*SENSORS, *([DEFLECTION] if DEFLECTION in channels else [])]
    signals = [
        asammdf.Signal(
            values.astype(np.float32),
            log.time_s,
            name=_plain_name(channels[sensor]),
            unit="m" if SensorLog.is_deflection(sensor) else "m/s^2",
        )
        for sensor, values in log.channel_values(wanted).items()
    ]
    with library_call(path, "asammdf could not write the file"):
        mdf.append(signals, comment="suspscan simulate")
        if version >= "4":
            # One history entry dated at the log's start, not at the time of writing:
            # the same run gives the same bytes.
            from asammdf.blocks.v4_blocks import FileHistory

            history = FileHistory()
            history.abs_time = int(log.start_ns)
            history.comment = "<FHcomment><TX>written by suspscan</TX><tool_id>suspscan</tool_id></FHcomment>"
            mdf.file_history.append(history)
        mdf.save(path, overwrite=True, compression=2, add_history_block=False)


def _plain_name(selector: str) -> str:
    parsed = parse_selector(selector)
    if parsed.group is not None or parsed.bus is not None:
        raise SuspscanError(f"selector {selector!r}: name an MDF channel to write without @GROUP or BUS:")
    return parsed.source if parsed.source is not None else parsed.rest


def _utc(ns: int) -> Any:
    from datetime import datetime, timezone

    return datetime.fromtimestamp(ns / 1e9, tz=timezone.utc)


def read_targets(path: Path, channels: dict[str, str]) -> Targets:
    """The two accelerometer channels of an MDF file, for ``inject``; each target is
    named ``NAME@GROUP`` in ``fields``, with its channel index as the field path."""
    mdf = _open(path)
    numeric = _numeric(mdf)
    start = _start_ns(path, mdf)
    series, fields = {}, {}
    for sensor, sel in channels.items():
        where = _find(path, sel, numeric)
        if where is None:
            raise SuspscanError(f"{path}: no numeric channel {sel!r}; `suspscan channels` lists them")
        with library_call(path, f"channel {sel!r} does not read"):
            signal = mdf.get(numeric[where], group=where[0], index=where[1])
        log_ns = start + np.round(np.asarray(signal.timestamps, dtype=float) * 1e9).astype(np.int64)
        series[sensor] = (log_ns, np.asarray(signal.samples, dtype=float))
        fields[sensor] = (f"{numeric[where]}@{where[0]}", (where[1],))
    return Targets(start, series, fields, "mdf")


def rewrite(
    path: Path, out: Path, fields: Fields, replacements: dict[str, np.ndarray], labels: list, label_encoding: str
) -> None:
    """Copy an MDF file with new values in the target channels. Every other channel
    keeps its raw samples, conversion, unit and comment, group by group on its own time
    base; the targets are stored as physical float64 values. The labels stay in the
    sidecar."""
    asammdf = _asammdf()
    mdf = _open(path)
    targets = {(int(name.rsplit("@", 1)[1]), int(index[0])): sensor for sensor, (name, index) in fields.items()}
    copy = asammdf.MDF(version=mdf.version)
    copy.header.start_time = mdf.header.start_time
    with library_call(path, "asammdf could not copy the file"):
        for g, group in enumerate(mdf.groups):
            signals = []
            for i, ch in enumerate(group.channels):
                if ch.channel_type in MASTER_TYPES:
                    continue
                if (g, i) in targets:
                    signal = mdf.get(ch.name, group=g, index=i)
                    signals.append(_replaced(signal, replacements[targets[(g, i)]]))
                else:
                    signals.append(mdf.get(ch.name, group=g, index=i, raw=True))
            if signals:
                copy.append(signals, comment=group.channel_group.comment or "")
        copy.save(out, overwrite=True, compression=2)


def _replaced(signal: Any, values: np.ndarray) -> Any:
    """The signal with new physical samples and no conversion."""
    return type(signal)(
        np.asarray(values, dtype=float),
        signal.timestamps,
        name=signal.name,
        unit=signal.unit,
        comment=signal.comment,
    )
