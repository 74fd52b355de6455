"""CSV logs: the canonical columns ``time_s``, ``sprung_accel``, ``unsprung_accel``, a
ride height's ``deflection`` [m] where one is fitted, and, with labels, ``sprung_fault`` and
``unsprung_fault`` (0/1; a ride-height sensor's ground truth is in the labels sidecar)."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.datatypes import MAX_NS, Channel, Recording, SensorLog, Topic
from suspscan.errors import SuspscanError, did_you_mean
from suspscan.formats.base import Fields, Targets, library_call
from suspscan.selectors import resolve

TIME = "time_s"
LABEL_COLUMNS = ("sprung_fault", "unsprung_fault")


def _label_state(labels: list, ns: int) -> tuple[bool, bool]:
    state = (False, False)
    for lns, s in labels:
        if lns > ns:
            break
        state = s
    return state


def write(path: Path, log: SensorLog, channels: dict[str, str], labels: list) -> None:
    """Write a :class:`SensorLog` as CSV; floats in shortest round-trip form."""
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        # One column per channel, in the order of channels; the label columns belong to a
        # two-accelerometer log.
        labelled = log.truth is not None and log.truth.shape[1] == 2
        w.writerow([TIME, *channels.values(), *(LABEL_COLUMNS if labelled else ())])
        columns = [values.tolist() for values in log.channel_values(channels).values()]
        for k, t in enumerate(log.time_s.tolist()):
            row = [f"{t:.6f}", *(repr(c[k]) for c in columns)]
            if labelled:
                row += [str(int(log.truth[k, 0])), str(int(log.truth[k, 1]))]
            w.writerow(row)


def _text(path: Path) -> tuple[str, csv.Dialect]:
    """A CSV file's text and its sniffed dialect."""
    with library_call(path, "cannot read the CSV file"):
        text = path.read_text(encoding="utf-8-sig")
    if not text.strip():
        raise SuspscanError(f"{path}: the CSV file is empty")
    try:
        dialect = csv.Sniffer().sniff(text[:4096], delimiters=",;\t ")
    except csv.Error:
        dialect = csv.excel
    return text, dialect


def _rows(path: Path, lines: list[str], dialect: csv.Dialect) -> list[list[str]]:
    with library_call(path, "the CSV file does not parse"):
        return list(csv.reader(lines, dialect))


def _header(path: Path, lines: list[str], dialect: csv.Dialect) -> list[str]:
    """The column names, checked: names not numbers, and none twice."""
    header = [h.strip() for h in (_rows(path, lines[:1], dialect) or [[]])[0]]
    if all(_is_number(h) for h in header):
        raise SuspscanError(f"{path}: the first row holds numbers, not column names; add a header row")
    seen: dict[str, int] = {}
    for k, name in enumerate(header, 1):
        if name in seen:
            raise SuspscanError(
                f"{path}: column {name!r} appears twice (columns {seen[name]} and {k}); rename one so that "
                "the selector names a single column"
            )
        seen[name] = k
    return header


def _table(path: Path) -> tuple[list[str], np.ndarray, csv.Dialect, list[str], list[str]]:
    """Header, the cells as floats (NaN where empty or not a number), the dialect, the
    data lines and warnings.

    A regular file of numbers is parsed by ``numpy.loadtxt`` in one call; a file with
    empty, non-numeric or missing cells falls back to Python's csv module, cell by cell.
    """
    text, dialect = _text(path)
    lines = [line for line in text.splitlines() if line.strip()]
    header = _header(path, lines, dialect)
    body = lines[1:]
    if not body:
        raise SuspscanError(f"{path}: the CSV file has a header but no rows")
    width = len(header)
    delimiter = None if dialect.delimiter == " " else dialect.delimiter
    try:
        data = np.loadtxt(body, delimiter=delimiter, comments=None, ndmin=2, quotechar=dialect.quotechar or None)
        if data.shape[1] == width:
            return header, data, dialect, body, []
    except ValueError:
        pass
    warnings = []
    rows = _rows(path, body, dialect)
    short = sum(1 for r in rows if len(r) < width)
    if short:
        warnings.append(f"{short} rows have fewer than {width} cells; the missing cells are NaN")
    data = np.full((len(rows), width), np.nan)
    bad = 0
    for i, r in enumerate(rows):
        for j, cell in enumerate(r[:width]):
            try:
                data[i, j] = float(cell)
            except ValueError:
                bad += bool(cell.strip())
    if bad:
        warnings.append(f"{bad} cells are not numbers; they are read as NaN")
    return header, data, dialect, body, warnings


def _column(path: Path, header: list[str], selector: str, sensor: str = "") -> int:
    found = resolve(selector, header, columns=True)
    if found is None:
        what = f" for the {sensor} sensor" if sensor else ""
        raise SuspscanError(
            f"{path}: no column {selector!r}{what}{did_you_mean(selector, header)}; columns are {', '.join(header)}"
        )
    return header.index(found[0])


def read_targets(path: Path, channels: dict[str, str]) -> Targets:
    """The target columns of a CSV file, with its first time as the log's zero."""
    header, data, _, _, _ = _table(path)
    times = _times(path, header, data, None, None)[0]
    cols = {sensor: _column(path, header, sel, sensor) for sensor, sel in channels.items()}
    log_ns = np.round(np.nan_to_num(times) * 1e9).astype(np.int64)
    series = {sensor: (log_ns, data[:, ci].copy()) for sensor, ci in cols.items()}
    fields = {sensor: (header[ci], ()) for sensor, ci in cols.items()}
    return Targets(int(log_ns[np.isfinite(times)][0]), series, fields, "csv")


def rewrite(
    path: Path, out: Path, fields: Fields, replacements: dict[str, np.ndarray], labels: list, label_encoding: str
) -> None:
    """Copy a CSV file with new values in the target columns and the label columns set;
    every other cell, and every sample the faults leave unchanged, keeps its text."""
    header, data, dialect, body, _ = _table(path)
    times = _times(path, header, data, None, None)[0]
    rows = _rows(path, body, dialect)
    cols = {sensor: header.index(column) for sensor, (column, _) in fields.items()}
    header = list(header)
    for name in LABEL_COLUMNS:
        if name not in header:
            header.append(name)
    li = [header.index(name) for name in LABEL_COLUMNS]
    with open(out, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, dialect, lineterminator="\n")
        w.writerow(header)
        for k, row in enumerate(rows):
            row = list(row) + [""] * (len(header) - len(row))
            for sensor, ci in cols.items():
                value = float(replacements[sensor][k])
                if not value == data[k, ci]:  # untouched samples keep their text
                    row[ci] = repr(value)
            state = _label_state(labels, round(float(np.nan_to_num(times[k])) * 1e9))
            row[li[0]], row[li[1]] = str(int(state[0])), str(int(state[1]))
            w.writerow(row)


# ---------------------------------------------------------------- reading

TIME_NAMES = ("time_s", "time", "timestamp", "t", "stamp", "seconds", "time_ms", "time_us", "time_ns", "timestamp_ns")
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}


def _time_unit(name: str, times: np.ndarray, unit: str | None) -> str:
    """The unit of a time column: given, from a _s/_ms/_us/_ns suffix, or the one that
    puts the median step between 50 us and 20 ms (50 Hz to 20 kHz)."""
    if unit is not None:
        return unit
    for suffix in ("ns", "us", "ms", "s"):
        if name.lower().endswith(f"_{suffix}"):
            return suffix
    steps = np.diff(times[np.isfinite(times)])
    step = float(np.median(steps[steps > 0])) if np.any(steps > 0) else 0.0
    for candidate, scale in TIME_UNITS.items():
        if 5e-5 <= step * scale <= 0.02:
            return candidate
    return "s"


def _times(
    path: Path, header: list[str], data: np.ndarray, time_column: str | None, time_unit: str | None
) -> tuple[np.ndarray, str]:
    """Every row's time [s] (NaN where it has none) and the time column's name."""
    if time_unit is not None and time_unit not in TIME_UNITS:
        raise SuspscanError(f"time unit: expected one of {', '.join(TIME_UNITS)}, found {time_unit!r}")
    if time_column is not None:
        if time_column not in header:
            raise SuspscanError(
                f"{path}: no time column {time_column!r}{did_you_mean(time_column, header)}; "
                f"columns are {', '.join(header)}"
            )
        tname = time_column
    else:
        names = {h.lower(): h for h in header}
        found = [names[n] for n in TIME_NAMES if n in names]
        if not found:
            raise SuspscanError(
                f"{path}: no time column; name one {', '.join(TIME_NAMES[:5])} (or time_ms, time_us, time_ns), "
                f"or give --time COLUMN; columns are {', '.join(header)}"
            )
        tname = found[0]
    raw = data[:, header.index(tname)]
    times = raw * TIME_UNITS[_time_unit(tname, raw, time_unit)]
    times[np.abs(times) > MAX_NS / 1e9] = np.nan  # beyond the year 2262: not a time
    if not np.isfinite(times).any():
        raise SuspscanError(f"{path}: column {tname!r} holds no valid times")
    return times, tname


def read(
    path: Path,
    selectors: list[str] | None = None,
    fast: bool = True,
    progress: Any = None,
    time_column: str | None = None,
    time_unit: str | None = None,
) -> Recording:
    """Read a CSV log: sniffed delimiter and header, a time column picked by name (or
    ``time_column``) in s, ms, us or ns (detected, or ``time_unit``), and every other
    numeric column as a channel."""
    header, data, _, _, warnings = _table(path)
    times, tname = _times(path, header, data, time_column, time_unit)
    keep = np.isfinite(times)
    if not keep.all():
        warnings.append(f"{int((~keep).sum())} rows have no valid time and are dropped")
    log_ns = np.round(times[keep] * 1e9).astype(np.int64)
    start, end = int(log_ns.min()), int(log_ns.max())
    columns = [h for h in header if h != tname]
    topics = tuple(Topic(h, "csv", int(np.isfinite(data[keep, header.index(h)]).sum()), start, end) for h in columns)
    channels = {}
    for sel in selectors or []:
        found = resolve(sel, columns, columns=True)
        if found is not None:
            channels[sel] = Channel(sel, "csv", log_ns, data[keep, header.index(found[0])].copy())
    return Recording(str(path), "csv", topics, channels, int(log_ns[0]), tuple(warnings))


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


