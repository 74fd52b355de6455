"""Log formats: one registry, one module per format.

Each format module has ``write`` (a :class:`~suspscan.datatypes.SensorLog` to a new
log), ``read_targets`` (the accelerometer fields of an existing log) and ``rewrite``
(copy a log with new values in those fields, everything else byte for byte). The
functions here pick the format, write atomically and keep the labels sidecar.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np

from suspscan.datatypes import OUTPUTS, Recording, SensorLog
from suspscan.errors import SuspscanError
from suspscan.files import produce_atomic
from suspscan.formats import canlog, csvlog, mcaplog, mdflog, ros1, ros2
from suspscan.formats.base import Targets
from suspscan.formats.extras import EXTRAS, require

SelectorKind = Literal["topic", "column", "mdf-channel", "can-signal"]
"""What a selector names in a format: ``TOPIC.FIELD`` of a message log, a CSV column,
an MDF channel (``NAME`` or ``NAME@GROUP``) or a DBC signal (``[BUS:]MESSAGE.SIGNAL``)."""

SELECTOR_NOUNS: dict[SelectorKind, str] = {
    "topic": "Topic",
    "column": "Column",
    "mdf-channel": "Channel",
    "can-signal": "Signal",
}
"""The heading of a format's sources in a listing (``suspscan channels``)."""


@dataclass(frozen=True)
class LogFormat:
    """One log format and its facts: how to write it, read its targets, rewrite it and
    read it; the suffixes that name it; what its selectors name; its optional extra.

    ``input_suffixes`` are the file suffixes of the format (lower case, with the dot)
    and ``output_suffixes`` those it writes; where several entries list a suffix, the
    first in the registry is the one a file of that suffix is read and written as
    without ``--format``. A
    folder format (``is_folder``) is a folder holding ``folder_marker``, told apart from
    the other folder formats by a file matching ``folder_glob``. ``extra`` is the
    ``pip install 'suspscan[EXTRA]'`` group its library comes from (None: a core
    dependency); ``dbc`` says that its reader decodes CAN frames with ``--dbc``.
    ``label_columns`` are the sprung and unsprung fault-label sources the writer puts in
    the log itself (empty: the labels are a topic, or only in the sidecar);
    ``times_from_start`` says that the log's times count from its first sample, not
    from the Unix epoch, so that the sidecar's times need no shift.
    """

    name: str
    label: str
    write: Callable[..., None]
    read_targets: Callable[..., Any]
    rewrite: Callable[..., None]
    read: Callable[..., Recording]
    selector_kind: SelectorKind = "topic"
    input_suffixes: tuple[str, ...] = ()
    output_suffixes: tuple[str, ...] = ()
    extra: str | None = None
    is_folder: bool = False
    folder_marker: str = ""
    folder_glob: str = ""  # empty: the folder format taken when no other's glob matches
    dbc: bool = False
    label_columns: tuple[str, ...] = ()
    times_from_start: bool = False

    @property
    def columns(self) -> bool:
        """Selectors are names (a CSV column, an MDF channel, a CAN signal), not
        ``TOPIC.FIELD``; such readers take the ``time_column`` and ``time_unit`` options."""
        return self.selector_kind != "topic"

    @property
    def signals(self) -> bool:
        """Selectors are DBC signals, so that reading targets and rewriting need the DBC."""
        return self.selector_kind == "can-signal"

    @property
    def selector_noun(self) -> str:
        """What one source of the format is called in a listing: Topic, Column, ..."""
        return SELECTOR_NOUNS[self.selector_kind]

    def require(self) -> None:
        """Raise one :class:`SuspscanError` naming ``pip install 'suspscan[EXTRA]'``
        when the format's optional library is missing."""
        require(self.extra)


def _mcap(name: str, label: str, encoding: str, extra: str | None = None) -> LogFormat:
    # Every MCAP encoding is a .mcap file read as one format ("mcap", the first entry
    # with the suffix): the reader takes each channel's encoding from the file, so only
    # the writer's encoding differs.
    return LogFormat(
        name,
        label,
        partial(mcaplog.write, encoding=encoding),
        mcaplog.read_targets,
        mcaplog.rewrite,
        mcaplog.read,
        input_suffixes=(".mcap",),
        output_suffixes=(".mcap",),
        extra=extra,
    )


def _ros2(name: str, label: str, storage: str, glob: str, suffixes: tuple[str, ...] = ()) -> LogFormat:
    return LogFormat(
        name,
        label,
        partial(ros2.write, storage=storage),
        ros2.read_targets,
        ros2.rewrite,
        ros2.read,
        input_suffixes=suffixes,
        is_folder=True,
        folder_marker="metadata.yaml",
        folder_glob=glob,
    )


def _mdf(name: str, label: str, version: str, suffix: str) -> LogFormat:
    return LogFormat(
        name,
        label,
        partial(mdflog.write, version=version),
        mdflog.read_targets,
        mdflog.rewrite,
        mdflog.read,
        selector_kind="mdf-channel",
        input_suffixes=(suffix,),
        output_suffixes=(suffix,),
        extra="mdf",
        dbc=True,
    )


def _can(name: str, label: str, suffix: str, times_from_start: bool = False) -> LogFormat:
    return LogFormat(
        name,
        label,
        partial(canlog.write, container=name),
        partial(canlog.read_targets, container=name),
        partial(canlog.rewrite, container=name),
        partial(canlog.read, container=name),
        selector_kind="can-signal",
        input_suffixes=(suffix,),
        output_suffixes=(suffix,),
        extra="can",
        dbc=True,
        times_from_start=times_from_start,
    )


FORMATS: dict[str, LogFormat] = {
    f.name: f
    for f in (
        LogFormat(
            "csv",
            "CSV",
            csvlog.write,
            csvlog.read_targets,
            csvlog.rewrite,
            csvlog.read,
            selector_kind="column",
            input_suffixes=(".csv",),
            output_suffixes=(".csv",),
            label_columns=csvlog.LABEL_COLUMNS,
            times_from_start=True,
        ),
        _mcap("mcap", "MCAP (ROS 2 CDR)", "cdr"),
        _mcap("mcap-json", "MCAP (JSON)", "json"),
        _mcap("mcap-ros1", "MCAP (ROS 1)", "ros1"),
        _mcap("mcap-protobuf", "MCAP (protobuf)", "protobuf", extra="protobuf"),
        LogFormat(
            "ros1",
            "ROS 1 bag",
            ros1.write,
            ros1.read_targets,
            ros1.rewrite,
            ros1.read,
            input_suffixes=(".bag",),
            output_suffixes=(".bag",),
        ),
        # A lone .db3 is read as a ROS 2 bag's storage file. A bag folder without an
        # .mcap file is taken as SQLite 3: its reader says what is missing.
        _ros2("ros2-sqlite3", "ROS 2 bag (SQLite 3)", "sqlite3", "", suffixes=(".db3",)),
        _ros2("ros2-mcap", "ROS 2 bag (MCAP)", "mcap", "*.mcap"),
        _mdf("mdf4", "ASAM MDF 4", "4.10", ".mf4"),
        _mdf("mdf3", "ASAM MDF 3", "3.30", ".mdf"),
        _can("blf", "Vector BLF (CAN)", ".blf"),
        # python-can reads an ASC file's times from its first frame (relative_timestamp).
        _can("asc", "Vector ASC (CAN)", ".asc", times_from_start=True),
        _can("candump", "candump log (CAN)", ".log"),
    )
}
"""Format registry: name -> :class:`LogFormat`. Adding a format: its module, one entry
here, and (with an optional library) its extra in :data:`~suspscan.formats.extras.EXTRAS`
and pyproject.toml."""


def input_suffixes() -> list[str]:
    """Every file suffix suspscan reads, once each, in registry order (lower case, with the dot)."""
    return list(dict.fromkeys(s for f in FORMATS.values() for s in f.input_suffixes))


def output_suffixes() -> list[str]:
    """Every file suffix that names a format to write, once each, in registry order."""
    return list(dict.fromkeys(s for f in FORMATS.values() for s in f.output_suffixes))


def _folder_formats() -> list[LogFormat]:
    return [f for f in FORMATS.values() if f.is_folder]


def _joined(items: list[str], last: str) -> str:
    return items[0] if len(items) < 2 else f"{', '.join(items[:-1])} {last} {items[-1]}"


def input_suffix_text() -> str:
    """The readable logs in words, for help and error texts:
    ``.csv, .mcap, ... or a ROS 2 bag folder``."""
    folders = sorted({f.label.split(" (")[0] for f in _folder_formats()})
    return _joined([*input_suffixes(), *(f"a {name} folder" for name in folders)], "or")


def format_table() -> list[dict[str, str]]:
    """One row per format for the docs and ``--help``: name, label, suffixes read and
    written, what a selector names, and the extra to install."""
    return [
        {
            "name": f.name,
            "label": f.label,
            "reads": ", ".join([*f.input_suffixes, *(["folder"] if f.is_folder else [])]),
            "writes": _writes(f),
            "selector": f.selector_kind,
            "extra": EXTRAS[f.extra].install if f.extra else "",
        }
        for f in FORMATS.values()
    ]


def _writes(f: LogFormat) -> str:
    """How to write a format: its suffix, or the ``--format`` it needs besides."""
    by_suffix = [s for s in f.output_suffixes if output_format(Path(f"x{s}"), None) is f]
    if by_suffix:
        return ", ".join(by_suffix)
    where = ", ".join(f.output_suffixes) or ("a folder" if f.is_folder else "")
    return f"{where} with --format {f.name}".strip()


def format_of(rec: Recording) -> LogFormat:
    """The registry entry of a recording (its ``format`` is the name of the format read)."""
    try:
        return FORMATS[rec.format]
    except KeyError:
        raise ValueError(f"recording of an unregistered format {rec.format!r}") from None  # a reader's bug


def output_format(path: Path, fmt: str | None) -> LogFormat:
    """The format to write ``path`` in: ``fmt`` if given, else from the suffix."""
    if fmt is not None:
        if fmt not in FORMATS:
            raise SuspscanError(f"--format: expected one of {', '.join(FORMATS)}, found {fmt!r}")
        return FORMATS[fmt]
    suffix = path.suffix.lower()
    found = next((f for f in FORMATS.values() if suffix in f.output_suffixes), None)
    if found is not None:
        return found
    folders = [f.name for f in _folder_formats()]
    raise SuspscanError(
        f"{path}: cannot tell the log format from the name; use a {_joined(output_suffixes(), 'or')} suffix, "
        f"or --format (a ROS 2 bag is a folder: --format {_joined(folders, 'or')})"
    )


def _folder_format(path: Path) -> LogFormat:
    folders = _folder_formats()
    markers = sorted({f.folder_marker for f in folders})
    candidates = [f for f in folders if (path / f.folder_marker).is_file()]
    if not candidates:
        raise SuspscanError(f"{path}: a folder but not a ROS 2 bag (no {_joined(markers, 'or')})")
    globbed = (f for f in candidates if f.folder_glob and any(path.glob(f.folder_glob)))
    return next(globbed, next((f for f in candidates if not f.folder_glob), candidates[0]))


def input_format(path: Path) -> LogFormat:
    """The format of an existing log."""
    if not path.exists():
        raise SuspscanError(f"{path}: no such log file or folder")
    if path.is_dir():
        return _folder_format(path)
    suffix = path.suffix.lower()
    found = next((f for f in FORMATS.values() if suffix in f.input_suffixes), None)
    if found is not None:
        return found
    raise SuspscanError(f"{path}: unsupported log {suffix or '(no suffix)'!r}; expected {input_suffix_text()}")


def labels_path(log_path: Path) -> Path:
    """The labels sidecar of a log: ``<log>.labels.json`` (for a bag folder, beside it)."""
    return log_path.with_name(log_path.name + ".labels.json")


def _write_labels(path: Path, doc: dict[str, Any]) -> None:
    data = (json.dumps(doc, indent=2, sort_keys=True) + "\n").encode()
    produce_atomic(labels_path(path), lambda tmp: tmp.write_bytes(data))


def _guard_output(dest: Path, inputs: list[Path]) -> None:
    for src in inputs:
        if dest.resolve() == src.resolve():
            raise SuspscanError(f"--out {dest}: would overwrite the input log; choose another path")


Events = list[tuple[int, tuple[bool, bool]]]


def write_log(
    path: Path,
    log: SensorLog,
    channels: dict[str, str],
    events: Events,
    labels: dict[str, Any],
    fmt: str | None = None,
    **writer_options: Any,
) -> str:
    """Write a log and its ``.labels.json`` sidecar atomically; returns the format name.

    ``channels`` maps ``sprung``/``unsprung`` to a ``TOPIC.FIELD`` selector (a column
    name for CSV); ``events`` are the fault-label states for the label topic;
    ``writer_options`` go to the format's writer (``compression="bz2"`` for ROS 1).
    """
    path = Path(path)
    spec = output_format(path, fmt)
    spec.require()
    if spec.is_folder and path.suffix:
        raise SuspscanError(f"--out {path}: a ROS 2 bag is written as a folder; give a name without a suffix")
    produce_atomic(path, lambda tmp: spec.write(tmp, log, channels, events, **writer_options))
    _write_labels(path, {**labels, "log": path.name, "format": spec.name})
    return spec.name


def read_targets(src: Path, channels: dict[str, str], dbc: list[Path] | None = None) -> tuple[LogFormat, Targets]:
    """The format of a log and the values of the fields its selectors name: the two
    accelerometers', and a ride-height sensor's where ``channels`` name one (a CAN log's
    through the ``dbc`` files)."""
    fmt = input_format(src)
    fmt.require()
    options = {"dbc": dbc} if fmt.signals else {}  # the MDF writer and rewrite take no DBC
    try:
        return fmt, fmt.read_targets(src, {s: channels[s] for s in OUTPUTS if s in channels}, **options)
    except SuspscanError as err:
        if str(err).startswith(str(src)):
            raise
        raise SuspscanError(f"{src}: {err}") from err


def rewrite_log(
    src: Path,
    dest: Path,
    fmt: LogFormat,
    targets: Targets,
    replacements: dict[str, np.ndarray],
    events: Events,
    labels: dict[str, Any],
    dbc: list[Path] | None = None,
) -> None:
    """Copy a log with new values in the two fields and a new label topic, atomically,
    with its sidecar; the input is never touched."""
    src, dest = Path(src), Path(dest)
    _guard_output(dest, [src])
    if fmt.is_folder and dest.suffix:
        raise SuspscanError(f"--out {dest}: a ROS 2 bag is written as a folder; give a name without a suffix")
    fmt.require()
    options = {"dbc": dbc} if fmt.signals else {}
    produce_atomic(
        dest, lambda tmp: fmt.rewrite(src, tmp, targets.fields, replacements, events, targets.encoding, **options)
    )
    _write_labels(dest, {**labels, "log": dest.name, "format": fmt.name})


def read_labels(log_path: Path) -> dict[str, Any] | None:
    """The labels sidecar of a log, or None when there is none."""
    side = labels_path(Path(log_path))
    if not side.is_file():
        return None
    try:
        doc = json.loads(side.read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        raise SuspscanError(f"{side}: unreadable labels sidecar: {err}") from err
    if not isinstance(doc, dict) or doc.get("schema") != "suspscan.labels/1":
        schema = doc.get("schema") if isinstance(doc, dict) else None
        raise SuspscanError(f"{side}: not a suspscan labels file (schema {schema!r})")
    return doc
