"""CAN bus logs: Vector BLF (read by :mod:`~suspscan.formats.blf` with numpy), ASC and
candump ``-L`` files (read by :mod:`~suspscan.formats.cantext` with numpy, or by
python-can where that reader leaves a line to it, with a warning saying why); their
signals through a DBC (cantools) and :mod:`~suspscan.formats.canframes`.

A signal is selected as ``MESSAGE.SIGNAL``, with ``BUS:`` in front where the message is
on several buses (``CAN2:SUSP_ACCEL.BodyAccelZ``). Buses are named ``CAN1``, ``CAN2``, ...
as Vector tools count channels, and by their interface (``can0``) in candump files.
Without a DBC the log is listed by frame identifier. python-can writes every container
and is the reference the numpy readers are tested against; the signals are decoded with
numpy, all frames of a message at once.
"""

from __future__ import annotations

import dataclasses
import io
from array import array
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.datatypes import DEFLECTION, Channel, Recording, SensorLog, Topic
from suspscan.errors import SuspscanError
from suspscan.formats import blf, cantext
from suspscan.formats.base import Fields, LogError, Targets, guarded, library_call, reason
from suspscan.formats.canframes import (
    DbcSignal,
    Frames,
    dbc_signals,
    decode,
    frame_key,
    id_text,
    keys,
    layout,
    load_dbcs,
    looks_byte_swapped,
    pack,
)
from suspscan.formats.extras import need
from suspscan.selectors import parse_selector

EXTENDED = 1 << 31  # the identifier key's flag for a 29-bit identifier (see canframes.frame_key)
DEFAULT_DBC = Path(__file__).resolve().parent.parent / "config" / "vehicles" / "suspscan_accel.dbc"
"""The DBC of the frames suspscan writes: the two accelerations in one 1 ms message."""


def _can() -> Any:
    return need("can", "can")


def _reader(path: Path, container: str) -> Any:
    can = _can()
    with library_call(path, f"not a readable {container.upper()} file"):
        if container == "blf":
            return can.BLFReader(str(path))
        if container == "asc":
            return can.ASCReader(str(path))
        return can.CanutilsLogReader(str(path))


def bus_name(channel: Any) -> str:
    """``CAN1`` for python-can's channel 0 of a BLF or ASC file; an interface name as is."""
    if channel is None:
        return "CAN1"
    if isinstance(channel, (int, np.integer)):
        return f"CAN{int(channel) + 1}"
    text = str(channel)
    return f"CAN{int(text) + 1}" if text.isdigit() else text


@dataclass
class _Scan:
    """What one pass over a container found."""

    frames: Frames
    counts: dict[tuple[str, int], list[int]]  # (bus, key) -> [frames, first ns, last ns, max length]
    errors: int
    remote: int
    warnings: list[str]


def scan(path: Path, container: str, wanted: set[int] | None) -> _Scan:
    """Read every frame of a CAN log; keep the payloads of the identifiers in
    ``wanted`` (all when None). A damaged tail ends the read with a warning."""
    if not path.is_file() or path.stat().st_size == 0:
        raise SuspscanError(f"{path}: the file is empty" if path.is_file() else f"{path}: no such log file")
    if container == "blf":
        return _scan_blf(path, wanted)
    try:
        got = cantext.read_asc(path) if container == "asc" else cantext.read_candump(path)
    except cantext.UnhandledError as why:
        found = scan_python_can(path, container, wanted)
        found.warnings.insert(0, f"{container.upper()} file read by python-can, frame by frame: {why}")
        return found
    return _scan_text(path, container, got, wanted)


def _scan_text(path: Path, container: str, got: cantext.TextFrames, wanted: set[int] | None) -> _Scan:
    """:func:`scan` of an ASC or candump file read by :mod:`~suspscan.formats.cantext`:
    the same frames as python-can's reader gives, as arrays."""
    count = len(got.t_s)
    if not count:
        raise SuspscanError(f"{path}: the {container.upper()} file holds no data frames ({got.errors} error frames)")
    bus, buses = _buses(got.channel, got.names)
    every = Frames(
        t_ns=np.rint(got.t_s * 1e9).astype(np.int64),
        can_id=got.can_id,
        extended=got.extended,
        bus=bus,
        length=got.length,
        data=np.zeros((0, 0), dtype=np.uint8),
        buses=buses,
    )
    rows = np.arange(count) if wanted is None else np.flatnonzero(np.isin(keys(every), sorted(wanted)))
    return _Scan(every.subset(rows, got.rows(rows)), frame_counts(every), got.errors, got.remote, [])


def _scan_blf(path: Path, wanted: set[int] | None) -> _Scan:
    """:func:`scan` of a BLF file with :mod:`~suspscan.formats.blf`: the same frames and
    warnings as python-can's reader gives, as arrays."""
    got = blf.read(path)
    remote = int(np.count_nonzero(got.remote))
    # The data frames' indexes, where remote frames are to be left out (else all: no copies).
    data = np.flatnonzero(~got.remote) if remote else None
    count, errors = len(got.t_s) - remote, got.errors

    def kept(values: np.ndarray) -> np.ndarray:
        return values if data is None else values[data]

    warnings = list(got.notes)
    if got.damage is not None:
        if not count:
            raise LogError(f"{path}: damaged BLF file ({got.damage})")
        t = kept(got.t_s)
        warnings.append(
            f"damaged BLF file: read {count + errors + remote} frames, {t[-1] - t[0]:.3f} s, "
            f"before the damage ({got.damage}); the rest is lost"
        )
    if not count:
        raise SuspscanError(f"{path}: the BLF file holds no data frames ({errors} error frames)")
    bus, buses = _buses(kept(got.channel))
    # In place where the times are got's own (no remote frames): each fresh array costs a pass.
    t_ns = np.multiply(got.t_s, 1e9, out=got.t_s) if data is None else got.t_s[data] * 1e9
    np.rint(t_ns, out=t_ns)
    every = Frames(
        t_ns=t_ns.astype(np.int64),
        can_id=kept(got.can_id),
        extended=kept(got.extended),
        bus=bus,
        length=kept(got.length),
        data=np.zeros((0, 0), dtype=np.uint8),
        buses=buses,
    )
    del t_ns
    every_key = keys(every)
    chosen = None if wanted is None else _member(every_key, wanted)
    if chosen is None or chosen.all():  # every frame kept: no copies of the frames
        frames = dataclasses.replace(every, data=got.rows(data))
    else:
        rows = np.flatnonzero(chosen)
        frames = every.subset(rows, got.rows(rows if data is None else data[rows]))
    del got, chosen  # the inflated stream: freed before the counts need memory
    return _Scan(frames, frame_counts(every, every_key), errors, remote, warnings)


def _member(values: np.ndarray, wanted: set[int]) -> np.ndarray:
    """Whether each value is in ``wanted``: one comparison per key for the few keys a
    selection names (np.isin's lookup table costs a subtraction and a gather per value)."""
    if len(wanted) > 8:
        return np.isin(values, sorted(wanted))
    out = np.zeros(len(values), dtype=bool)
    for key in wanted:
        out |= values == key
    return out


def _buses(channel: np.ndarray, names: list[str] | None = None) -> tuple[np.ndarray, tuple[str, ...]]:
    """Each frame's bus index and the bus names, numbered in the order their first frame
    comes, as the frame-by-frame read numbers them. ``channel`` is python-can's channel
    number, or (with ``names``) an index into the names."""
    name = bus_name if names is None else names.__getitem__
    if not (channel != channel[0]).any():  # one bus, the usual log: no sort
        return np.zeros(len(channel), dtype=np.int16), (name(int(channel[0])),)
    seen, first, index = np.unique(channel, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty(len(order), dtype=np.int16)
    rank[order] = np.arange(len(order), dtype=np.int16)
    return rank[index.ravel()], tuple(name(int(c)) for c in seen[order])


def scan_python_can(path: Path, container: str, wanted: set[int] | None) -> _Scan:
    """:func:`scan` through python-can's reader, one message at a time."""
    reader = _reader(path, container)
    # Plain arrays, a few bytes a frame: every frame's time, identifier, bus and length,
    # and the payloads of the wanted ones only.
    t, key_of, bus_of, size_of = array("d"), array("q"), array("h"), array("h")
    kept, payload = array("q"), bytearray()
    bus_index: dict[Any, int] = {}
    errors = remote = 0
    warnings: list[str] = []
    frames_in = iter(reader)
    try:
        while True:
            try:
                msg = next(frames_in)
            except StopIteration:
                break
            except Exception as err:  # noqa: BLE001 - python-can raises many types on bad bytes
                if not t:
                    raise LogError(f"{path}: damaged {container.upper()} file ({reason(err)})") from err
                warnings.append(
                    f"damaged {container.upper()} file: read {len(t) + errors + remote} frames, "
                    f"{t[-1] - t[0]:.3f} s, before the damage ({reason(err)}); the rest is lost"
                )
                break
            if msg.is_error_frame:
                errors += 1
                continue
            if msg.is_remote_frame:
                remote += 1
                continue
            bus = bus_index.get(msg.channel)
            if bus is None:
                bus = bus_index[msg.channel] = len(bus_index)
            key = msg.arbitration_id | EXTENDED if msg.is_extended_id else msg.arbitration_id
            data = msg.data
            if wanted is None or key in wanted:
                kept.append(len(t))
                payload += data
            t.append(msg.timestamp)
            key_of.append(key)
            bus_of.append(bus)
            size_of.append(len(data))
    finally:
        stop = getattr(reader, "stop", None)
        if stop is not None:
            stop()
    if not t:
        raise SuspscanError(f"{path}: the {container.upper()} file holds no data frames ({errors} error frames)")
    every = Frames(
        t_ns=np.rint(np.frombuffer(t, dtype=float) * 1e9).astype(np.int64),
        can_id=(np.frombuffer(key_of, dtype=np.int64) & 0x1FFFFFFF).astype(np.uint32),
        extended=np.frombuffer(key_of, dtype=np.int64) >= EXTENDED,
        bus=np.frombuffer(bus_of, dtype=np.int16).copy(),
        length=np.frombuffer(size_of, dtype=np.int16).copy(),
        data=np.zeros((0, 0), dtype=np.uint8),
        buses=tuple(bus_name(c) for c in bus_index),
    )
    rows = np.frombuffer(kept, dtype=np.int64)
    frames = every.subset(rows, _rows(payload, every.length[rows]))
    return _Scan(frames, frame_counts(every), errors, remote, warnings)


def _rows(payload: bytearray, lengths: np.ndarray) -> np.ndarray:
    """Concatenated payloads of these lengths as zero-padded rows."""
    width = int(lengths.max(initial=0))
    flat = np.frombuffer(bytes(payload), dtype=np.uint8)
    if width and np.all(lengths == width):
        return flat.reshape(-1, width)
    data = np.zeros((len(lengths), max(width, 1)), dtype=np.uint8)
    starts = np.concatenate([[0], np.cumsum(lengths[:-1], dtype=np.int64)]).astype(np.int64)
    row, col = np.nonzero(np.arange(data.shape[1]) < lengths[:, None])
    data[row, col] = flat[starts[row] + col]
    return data


def frame_counts(frames: Frames, frame_keys: np.ndarray | None = None) -> dict[tuple[str, int], list[int]]:
    """(bus, identifier key) -> [frames, first ns, last ns, longest payload], from arrays;
    ``frame_keys`` the frames' :func:`keys` where they are at hand."""
    if not len(frames.t_ns):
        return {}
    code = frames.bus.astype(np.int64)
    code <<= 33
    code |= keys(frames) if frame_keys is None else frame_keys
    if not (code != code[0]).any():  # one identifier on one bus: no sort
        t, size = frames.t_ns, frames.length
        row = [len(code), int(t.min()), int(t.max()), int(size.max())]
        return {(frames.buses[int(code[0] >> 33)], int(code[0] & ((1 << 33) - 1))): row}
    order = np.argsort(code, kind="stable")
    code = code[order]
    starts = np.flatnonzero(np.concatenate([[True], code[1:] != code[:-1]]))
    t, size = frames.t_ns[order], frames.length[order]
    n = np.diff(np.append(starts, len(code)))
    first, last = np.minimum.reduceat(t, starts), np.maximum.reduceat(t, starts)
    longest = np.maximum.reduceat(size, starts)
    return {
        (frames.buses[int(c >> 33)], int(c & ((1 << 33) - 1))): [int(k), int(a), int(b), int(w)]
        for c, k, a, b, w in zip(code[starts], n, first, last, longest, strict=True)
    }


def listing_by_id(counts: dict[tuple[str, int], list[int]]) -> list[Topic]:
    """The topics of a CAN log read without a DBC: one per identifier (and bus)."""
    buses = {b for b, _ in counts}
    return [
        Topic(id_text(key) if len(buses) == 1 else f"{bus}:{id_text(key)}", f"CAN frame, {size} bytes", n, a, b)
        for (bus, key), (n, a, b, size) in sorted(counts.items())
    ]


NO_DBC = "no DBC given (--dbc FILE): the frames are listed by identifier, their signals need the DBC"


def _by_key(signals: dict[str, DbcSignal]) -> dict[int, list[DbcSignal]]:
    """The DBC's signals by identifier key."""
    out: dict[int, list[DbcSignal]] = {}
    for sig in signals.values():
        out.setdefault(frame_key(sig.message.frame_id, sig.message.is_extended_frame), []).append(sig)
    return out


def _buses_of(counts: dict[tuple[str, int], list[int]], by_key: dict[int, list[DbcSignal]]) -> dict[str, list[str]]:
    """``MESSAGE.SIGNAL`` -> the buses the log carries its message on."""
    out: dict[str, list[str]] = {}
    for bus, key in sorted(counts):
        for sig in by_key.get(key, []):
            out.setdefault(sig.name, []).append(bus)
    return out


def _signal_name(sel: str) -> str:
    """``MESSAGE.SIGNAL`` of a ``[BUS:]MESSAGE.SIGNAL`` selector."""
    parsed = parse_selector(sel)
    return parsed.rest if parsed.source is None else f"{parsed.source}.{parsed.rest}"


def _bus_selector(name: str, bus: str, buses_of: dict[str, list[str]]) -> str:
    return name if len(buses_of[name]) == 1 else f"{bus}:{name}"


def decode_signals(
    path: Path,
    frames: Frames,
    counts: dict[tuple[str, int], list[int]],
    signals: dict[str, DbcSignal],
    selectors: Sequence[str] | None,
) -> tuple[list[Topic], dict[str, Channel], list[str]]:
    """The DBC signals of a log's frames: every signal of a message in the log as a
    topic, the ``selectors`` as channels, and the warnings (unknown identifiers, frames
    too short, a byte order that does not fit)."""
    by_key = _by_key(signals)
    buses_of = _buses_of(counts, by_key)
    topics = []
    for (bus, key), (count, start, end, _) in sorted(counts.items()):
        for sig in by_key.get(key, []):
            unit = sig.layout.unit or "no unit"
            kind = f"CAN {id_text(key)} on {bus}, {sig.layout.length} bit ({unit})"
            topics.append(Topic(_bus_selector(sig.name, bus, buses_of), kind, count, start, end))
    unknown = {k for (_, k) in counts if k not in by_key}
    warnings = []
    if unknown:
        frames_unknown = sum(c[0] for (_, k), c in counts.items() if k in unknown)
        shown = ", ".join(id_text(k) for k in sorted(unknown)[:8]) + (" ..." if len(unknown) > 8 else "")
        warnings.append(f"{frames_unknown} frames of {len(unknown)} identifiers are not in the DBC: {shown}")
    channels: dict[str, Channel] = {}
    all_keys = keys(frames) if len(frames.t_ns) else np.zeros(0, dtype=np.int64)
    for sel in selectors or []:
        sig, bus = _find(path, sel, signals, buses_of, counts)
        key = frame_key(sig.message.frame_id, sig.message.is_extended_frame)
        rows = (all_keys == key) & (frames.bus == frames.buses.index(bus))
        every = bool(rows.all())  # one message on one bus: no copies
        data, length, t_ns = (
            (frames.data, frames.length, frames.t_ns)
            if every
            else (frames.data[rows], frames.length[rows], frames.t_ns[rows])
        )
        carried, values = decode(data, length, sig.layout, sig.message)
        short = int(np.count_nonzero(length < sig.layout.end_byte))
        if short == len(length):
            raise SuspscanError(
                f"{path}: the DBC does not match the log: {sig.name} needs {sig.layout.end_byte} bytes, the frames "
                f"of {id_text(key)} on {bus} carry {int(length.max())}; give the log's own DBC"
            )
        if short:
            warnings.append(f"{sel}: {short} frames of {id_text(key)} are too short for the signal and are skipped")
        if not carried.all():
            t_ns, values, data = t_ns[carried], values[carried], data[carried]
        if looks_byte_swapped(values, data, sig.layout):
            order = "little-endian (@1)" if sig.layout.little_endian else "big-endian (@0)"
            warnings.append(
                f"{sel}: its values jump as if read in the wrong byte order; the DBC says {order}: "
                "check the DBC against the ECU"
            )
        channels[sel] = Channel(sel, f"CAN {id_text(key)}", t_ns, values, unit=sig.layout.unit or None)
    return topics, channels, warnings


def _find(
    path: Path,
    sel: str,
    signals: dict[str, DbcSignal],
    buses_of: dict[str, list[str]],
    counts: dict[tuple[str, int], list[int]],
) -> tuple[DbcSignal, str]:
    """The DBC signal and the bus a ``[BUS:]MESSAGE.SIGNAL`` selector names."""
    parsed = parse_selector(sel)
    if parsed.group is not None:
        raise SuspscanError(f"selector {sel!r}: a CAN signal has no @GROUP; use BUS: to pick a bus")
    name = _signal_name(sel)
    sig = signals.get(name)
    if sig is None:
        message = name.partition(".")[0]
        names = sorted(s.layout.name for s in signals.values() if s.message.name == message)
        if names:
            raise SuspscanError(
                f"selector {sel!r}: message {message} of the DBC has no signal {name.partition('.')[2]!r}; "
                f"its signals are {', '.join(names)}"
            )
        raise SuspscanError(f"selector {sel!r}: no message {message!r} in the DBC; `suspscan channels` lists them")
    on = buses_of.get(sig.name, [])
    if not on:
        key = frame_key(sig.message.frame_id, sig.message.is_extended_frame)
        present = ", ".join(sorted({id_text(k) for _, k in counts})[:8])
        raise SuspscanError(
            f"{path}: no frames of {sig.message.name} ({id_text(key)}) in the log, which holds {present}; "
            "is the DBC the log's own?"
        )
    if parsed.bus is not None:
        if parsed.bus not in on:
            raise SuspscanError(f"selector {sel!r}: {sig.message.name} is on {', '.join(on)}, not {parsed.bus}")
        return sig, parsed.bus
    if len(on) > 1:
        raise SuspscanError(f"selector {sel!r}: {sig.message.name} is on {', '.join(on)}; add BUS:, e.g. {on[0]}:{sel}")
    return sig, on[0]


def wanted_ids(signals: dict[str, DbcSignal], selectors: Sequence[str] | None) -> set[int]:
    """The identifiers whose payloads a read keeps: the selected messages' (none for a
    listing, whose counts need no payloads)."""
    chosen = [signals[name] for sel in selectors or [] if (name := _signal_name(sel)) in signals]
    return {frame_key(sig.message.frame_id, sig.message.is_extended_frame) for sig in chosen}


def read(
    path: Path,
    selectors: list[str] | None = None,
    fast: bool = True,
    progress: Any = None,
    container: str = "blf",
    dbc: Sequence[Path | str] | None = None,
    **_: Any,
) -> Recording:
    """Read a CAN log: its DBC signals (or, without a DBC, its frame identifiers) as
    topics, the ``selectors`` as channels."""
    if selectors and not dbc:
        raise SuspscanError(
            f"{path}: a CAN log needs the DBC that decodes its frames; give --dbc FILE "
            "(or name it as dbc in the vehicle config's [channels])"
        )
    signals = dbc_signals(load_dbcs(dbc or []))
    found = scan(path, container, wanted_ids(signals, selectors))
    warnings = list(found.warnings)
    if found.errors:
        warnings.append(f"{found.errors} error frames")
    if found.remote:
        warnings.append(f"{found.remote} remote frames (no data) are skipped")
    if dbc:
        topics, channels, more = decode_signals(path, found.frames, found.counts, signals, selectors)
        warnings += more
    else:
        topics, channels = listing_by_id(found.counts), {}
        warnings.append(NO_DBC)
    if progress is not None:
        progress(1.0)
    first = min(c[1] for c in found.counts.values())
    return Recording(str(path), container, tuple(topics), channels, first, tuple(warnings))


# ---------------------------------------------------------------- writing


def _message_frames(
    log: SensorLog, channels: dict[str, str], dbc: Sequence[Path | str] | None
) -> list[tuple[Any, np.ndarray]]:
    """The frames of the messages that carry the log's channels: (message, payloads) for
    each, the two accelerations in one message, a ride height (where the log has one) in
    its own or the same, with a rolling counter in every signal whose name says counter."""
    signals = dbc_signals(load_dbcs(dbc or [DEFAULT_DBC]))
    values = {"sprung": log.accel[:, 0], "unsprung": log.accel[:, 1]}
    if DEFLECTION in channels:
        if log.deflection is None:
            raise SuspscanError(f"channel {channels[DEFLECTION]!r}: the log to write holds no ride-height samples")
        values[DEFLECTION] = log.deflection
    chosen = []
    for sensor, x in values.items():
        sel = channels[sensor]
        sig = signals.get(sel)
        if sig is None:
            raise SuspscanError(f"selector {sel!r}: not a MESSAGE.SIGNAL of the DBC the CAN log is written with")
        chosen.append((sig, x))
    if chosen[1][0].message is not chosen[0][0].message:
        raise SuspscanError("the CAN writer packs both accelerations into one message; choose two of its signals")
    out = []
    for message in dict.fromkeys(sig.message for sig, _ in chosen):
        data = np.zeros((len(log.stamps_ns), message.length), dtype=np.uint8)
        for sig, x in chosen:
            if sig.message is message:
                pack(data, sig.layout, x)
        for signal in message.signals:
            if "counter" in signal.name.lower() or signal.name.upper().endswith(("_CNT", "_ALIVE")):
                lay = layout(signal)
                pack(data, lay, (np.arange(len(data)) % (1 << lay.length)) * lay.scale + lay.offset)
        out.append((message, data))
    return out


def _frames_to_messages(messages: list[tuple[Any, np.ndarray]], stamps_ns: np.ndarray) -> Iterator[Any]:
    """python-can messages of each sample's frames, in time order: per sample, one frame
    of each message."""
    can = _can()
    for i, ns in enumerate(stamps_ns.tolist()):
        for message, data in messages:
            yield can.Message(
                timestamp=ns / 1e9,
                arbitration_id=message.frame_id,
                is_extended_id=message.is_extended_frame,
                data=data[i].tobytes(),
                channel=0,
                is_rx=False,
            )


def write(
    path: Path,
    log: SensorLog,
    channels: dict[str, str],
    labels: list,
    container: str = "blf",
    dbc: Sequence[Path | str] | None = None,
) -> None:
    """Write a :class:`SensorLog` as a CAN log: one frame of each message per sample on
    CAN1 (a 1 ms cycle at 1 kHz), the accelerations and a ride height packed by the DBC's
    factor and offset. The labels stay in the sidecar."""
    messages = _message_frames(log, channels, dbc)
    _write_messages(path, container, _frames_to_messages(messages, log.stamps_ns), _asc_date(log.start_ns))


def _write_messages(path: Path, container: str, messages: Iterator[Any], date: str) -> None:
    """Write python-can messages to a BLF, ASC or candump file; ``date`` is an ASC
    file's date line, without the word ``date``."""
    can = _can()
    if container == "blf":
        writer = can.BLFWriter(str(path), channel=1)
        for msg in messages:
            writer.on_message_received(msg)
        writer.stop()
        return
    # The text writers write into memory: their stop() would close the buffer.
    text = io.StringIO()
    writer = (can.ASCWriter if container == "asc" else can.CanutilsLogWriter)(text, channel=1)
    for msg in messages:
        writer.on_message_received(msg)
    lines = text.getvalue().splitlines(keepends=True)
    if container == "asc":
        # python-can dates the file when it is written; the log's start is its date, so
        # that the same run gives the same bytes.
        lines[0] = f"date {date}\n"
        lines.append("End TriggerBlock\n")
    path.write_text("".join(lines), encoding="ascii")


def _asc_date(ns: int) -> str:
    dt = datetime.fromtimestamp(ns / 1e9, tz=timezone.utc)
    return dt.strftime(f"%a %b %d %H:%M:%S.{dt.microsecond // 1000:03d} %Y")


def _source_date(path: Path) -> str:
    """The date of an ASC file's header, to keep in a copy."""
    with open(path, encoding="ascii", errors="replace") as f:
        first = f.readline()
    return first[5:].strip() if first.startswith("date ") else _asc_date(0)


# ---------------------------------------------------------------- inject


def read_targets(path: Path, channels: dict[str, str], container: str = "blf", dbc: Any = None) -> Targets:
    """The two accelerometer signals of a CAN log, for ``inject``."""
    rec = read(path, list(channels.values()), container=container, dbc=dbc)
    series = {s: (rec.channels[sel].log_ns, rec.channels[sel].values) for s, sel in channels.items()}
    fields: Fields = {s: (sel, ()) for s, sel in channels.items()}
    return Targets(rec.first_ns, series, fields, f"can:{container}")


def rewrite(
    path: Path,
    out: Path,
    fields: Fields,
    replacements: dict[str, np.ndarray],
    labels: list,
    label_encoding: str,
    container: str = "blf",
    dbc: Any = None,
) -> None:
    """Copy a CAN log with new values in the target signals' bits. Every other frame
    (error and remote frames too), and every other bit and flag of the target frames,
    is kept as it was."""
    signals = dbc_signals(load_dbcs(dbc or []))
    targets = wanted_ids(signals, [sel for sel, _ in fields.values()])
    found = scan(path, container, targets)
    frames = found.frames
    data = frames.data.copy()
    buses_of = _buses_of(found.counts, _by_key(signals))
    row_keys = keys(frames)
    for sensor, (sel, _) in fields.items():
        sig, bus = _find(path, sel, signals, buses_of, found.counts)
        key = frame_key(sig.message.frame_id, sig.message.is_extended_frame)
        rows = np.flatnonzero((row_keys == key) & (frames.bus == frames.buses.index(bus)))
        carried, _ = decode(data[rows], frames.length[rows], sig.layout, sig.message)
        block = data[rows[carried]]
        pack(block, sig.layout, replacements[sensor])
        data[rows[carried]] = block

    def copied() -> Iterator[Any]:
        # The second pass meets the kept frames in the order the first one stored them.
        row = 0
        reader = _reader(path, container)
        try:
            for msg in guarded(reader, path, f"damaged {container.upper()} file"):
                data_frame = not (msg.is_error_frame or msg.is_remote_frame)
                if data_frame and frame_key(msg.arbitration_id, msg.is_extended_id) in targets:
                    if row >= len(data):
                        return  # the first pass stopped at a damage here
                    msg.data = bytearray(data[row, : frames.length[row]].tobytes())
                    row += 1
                yield msg
        finally:
            reader.stop()

    _write_messages(out, container, copied(), _source_date(path) if container == "asc" else "")
