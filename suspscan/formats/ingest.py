"""Log ingest: open any supported log through the format registry, and pick the two
accelerometer channels.

Selectors: ``TOPIC.FIELD.PATH`` (``/imu/body.linear_acceleration.z``), the slash form
(``/imu/body/linear_acceleration/z``), ``[i]`` indexes (``.orientation_covariance[0]``),
or a CSV column name. Without selectors, the vehicle config's ``[channels]`` apply, and
failing those the well-known names (``sprung``/``body``/``chassis`` and
``unsprung``/``wheel``/``hub``/``knuckle``/``axle`` in a topic or column name).
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import OUTPUTS, SENSORS, Recording
from suspscan.errors import SuspscanError
from suspscan.formats import LogFormat, canlog, format_of, input_format
from suspscan.formats.decode import FieldError
from suspscan.selectors import FieldPath, format_field_path, parse_selector, resolve

_KEYWORDS = {
    "sprung": re.compile(r"(?<!un)sprung|body|chassis", re.IGNORECASE),
    "unsprung": re.compile(r"unsprung|wheel|hub|knuckle|axle", re.IGNORECASE),
}
_ACCEL_FIELDS = ("linear_acceleration.z", "accel.linear.z", "accel.accel.linear.z", "vector.z", "z")


def read_log(
    path: str | Path,
    selectors: list[str] | None = None,
    fast: bool = True,
    progress: Callable[[float], None] | None = None,
    time_column: str | None = None,
    time_unit: str | None = None,
    dbc: list[Path] | None = None,
) -> Recording:
    """Open a log of any supported format; read the ``selectors`` fields if given
    (a CAN log's signals through the ``dbc`` files).

    Raises :class:`SuspscanError` for a missing, empty, damaged beyond use or
    unsupported log, and for selectors that name nothing in it (with a did-you-mean).
    """
    path = Path(path)
    fmt, options = reader_of(path, time_column, time_unit, dbc)
    with read_errors(path, fmt, selectors, fast, options):
        rec = fmt.read(path, selectors, fast, progress, **options)
    check_selected(path, selectors, rec)
    return rec


def reader_of(
    path: Path, time_column: str | None, time_unit: str | None, dbc: list[Path] | None
) -> tuple[LogFormat, dict]:
    """The format of a log (its optional library checked) and its reader's options."""
    fmt = input_format(path)
    fmt.require()
    options: dict = {"time_column": time_column, "time_unit": time_unit} if fmt.columns else {}
    if fmt.dbc:
        options["dbc"] = dbc
    return fmt, options


@contextmanager
def read_errors(path: Path, fmt: LogFormat, selectors: list[str] | None, fast: bool, options: dict) -> Iterator[None]:
    """Raise a reader's errors as :func:`read_log` does: each a :class:`SuspscanError`
    naming the log, a field its topic lacks with the near names."""
    try:
        yield
    except FieldError as err:
        # A selector names a field its topic lacks: list the near names.
        listing = fmt.read(path, None, fast, None, **options)
        bad = next((s for s in selectors or [] if s in str(err)), str(err))
        raise SuspscanError(f"{path}: {_unknown(bad, listing)}") from err
    except SuspscanError as err:
        message = str(err)
        raise SuspscanError(message if message.startswith(str(path)) else f"{path}: {message}") from err
    except (OSError, MemoryError) as err:
        raise SuspscanError(f"{path}: cannot read the log: {err}") from err


def check_selected(path: Path, selectors: list[str] | None, rec: Recording) -> None:
    """Raise for the first selector that names no channel of ``rec`` (with a did-you-mean)."""
    missing = [s for s in selectors or [] if s not in rec.channels]
    if missing:
        raise SuspscanError(f"{path}: {_unknown(missing[0], rec)}")


def flat(rec: Recording) -> bool:
    """True when a recording's sources are channels without fields (CSV columns, MDF
    channels, CAN signals), so that a selector is a name, not ``TOPIC.FIELD``."""
    return format_of(rec).columns


def candidates(rec: Recording) -> list[str]:
    """Every numeric selector of a recording: ``TOPIC.FIELD`` or a CSV column."""
    if flat(rec):
        return [t.name for t in rec.topics]
    return [f"{t.name}.{f}" for t in rec.topics for f in t.fields]


def _source(selector: str, rec: Recording) -> tuple[str, FieldPath] | None:
    """The source (and field path) a selector names in a recording's listing."""
    names = [t.name for t in rec.topics]
    kind = format_of(rec).selector_kind
    if kind == "can-signal":
        # A CAN signal: MESSAGE.SIGNAL, with BUS: where the message is on several buses.
        sel = parse_selector(selector)
        found = next((n for n in (selector, sel.rest) if n in names), None)
        return None if found is None else (found, ())
    if kind != "mdf-channel":
        return resolve(selector, names, kind == "column")
    # An MDF channel: its name, quoted or not, with @GROUP where the name repeats.
    sel = parse_selector(selector)
    base = sel.source if sel.source is not None else sel.rest
    found = next((n for n in (selector, base, f"{base}@{sel.group}") if n in names), None)
    return None if found is None else (found, ())


def _unknown(selector: str, rec: Recording) -> str:
    names = candidates(rec)
    close = difflib.get_close_matches(selector, names, n=3, cutoff=0.5)
    found = _source(selector, rec)
    topic = next((t for t in rec.topics if found is not None and t.name == found[0]), None)
    if topic is not None and not topic.fields and not flat(rec):
        return f"selector {selector!r}: topic {topic.name} ({topic.msgtype}) has no numeric fields suspscan can read"
    hint = f"did you mean {', '.join(repr(c) for c in close)}?" if close else "run `suspscan channels` to list them"
    return f"no channel {selector!r} in the log; {hint}"


def select_channels(
    rec: Recording, vehicle: Vehicle | None = None, sprung: str | None = None, unsprung: str | None = None
) -> tuple[dict[str, str], list[str]]:
    """The sprung and unsprung selectors: given, from the vehicle config, or detected.

    Returns the selectors and notes on how they were chosen. Raises
    :class:`SuspscanError` listing the candidates when a channel is absent or ambiguous.
    """
    names = candidates(rec)
    given = {"sprung": sprung, "unsprung": unsprung}
    config = config_channels(vehicle, format_of(rec)) if vehicle is not None else {}
    chosen: dict[str, str] = {}
    notes: list[str] = []
    for sensor in SENSORS:
        if given[sensor]:
            chosen[sensor] = given[sensor]  # checked when read
            continue
        named = config.get(sensor, ())
        from_config = next((sel for sel in named if resolves(sel, rec)), None)
        if from_config:
            chosen[sensor] = from_config
            continue
        found = _detect(sensor, rec, names)
        if len(found) == 1:
            chosen[sensor] = found[0]
            notes.append(
                f"{sensor} channel {found[0]!r} detected by name"
                + (f" (the config's {' or '.join(repr(n) for n in named)} is not in the log)" if named else "")
            )
        elif not found:
            # A logger's empty groups (LIN, error frames) first in the listing would hide the signals.
            held = candidates(replace(rec, topics=tuple(t for t in rec.topics if t.count)))
            listed = ", ".join(held[:12]) + (" ..." if len(held) > 12 else "") if held else "none"
            listed += f"; {len(names) - len(held)} empty" if len(names) > len(held) else ""
            raise SuspscanError(
                f"{rec.path}: no {sensor}-mass accelerometer channel found; give --{sensor} SELECTOR "
                f"(numeric channels: {listed})"
            )
        else:
            raise SuspscanError(
                f"{rec.path}: several candidates for the {sensor}-mass accelerometer: {', '.join(found)}; "
                f"choose one with --{sensor}"
            )
    if chosen["sprung"] == chosen["unsprung"]:
        raise SuspscanError(f"{rec.path}: the same channel {chosen['sprung']!r} was chosen for both sensors")
    return chosen, notes


def resolves(selector: str, rec: Recording) -> bool:
    """True when a selector names a numeric field of a recording's listing."""
    found = _source(selector, rec)
    if found is None:
        return False
    topic = next(t for t in rec.topics if t.name == found[0])
    return flat(rec) or format_field_path(found[1]) in topic.fields


_NOT_ACCELERATION = re.compile(
    r"veloc|twist|pose|position|orientation|quaternion|angular|odom|speed|heading|angle|theta|"
    r"stamp|covariance|temperature|pressure|latitude|longitude|altitude|gps|navsat",
    re.IGNORECASE,
)


def acceleration_problem(selector: str, msgtype: str) -> str | None:
    """Why a selected field does not look like an acceleration, or None.

    An Imu's accelerations are its ``linear_acceleration``; in other types and in CSV
    columns, a name with ``acc`` is taken as one, and a name or type that says velocity,
    position, orientation and the like is refused. Names that say neither are accepted.
    """
    if msgtype.endswith("/Imu"):
        if "linear_acceleration" in selector:
            return None
        return f"{selector!r} is a field of {msgtype} but not its linear_acceleration"
    if "acc" in selector.lower():
        return None
    hit = _NOT_ACCELERATION.search(selector) or _NOT_ACCELERATION.search(msgtype)
    if hit is None:
        return None
    what = {"csv": "a CSV column"}.get(
        msgtype, "an MDF channel" if msgtype.startswith("MDF") else f"a field of {msgtype}"
    )
    return f"{selector!r} is {what} whose name says {hit.group(0).lower()!r}, not an acceleration"


def _detect(sensor: str, rec: Recording, names: list[str]) -> list[str]:
    other = _KEYWORDS["unsprung" if sensor == "sprung" else "sprung"]
    mine = _KEYWORDS[sensor]
    if flat(rec):
        hits = [n for n in names if mine.search(n) and not (sensor == "sprung" and other.search(n))]
        preferred = [n for n in hits if "acc" in n.lower()]
        return preferred or hits
    found = []
    for t in rec.topics:
        if not mine.search(t.name) or (sensor == "sprung" and other.search(t.name)):
            continue
        for field in _ACCEL_FIELDS:
            if field in t.fields:
                found.append(f"{t.name}.{field}")
                break
    return found


def config_channels(vehicle: Vehicle, fmt: LogFormat) -> dict[str, tuple[str, ...]]:
    """The selectors a vehicle config names for each sensor in a format, in the order
    they are tried: the ``*_signal`` keys for a CAN log; the ``*_column`` keys for a CSV
    or MDF file, and for an MDF file (which may hold CAN bus logging, read with a DBC)
    the ``*_signal`` keys after them; the ROS/MCAP keys otherwise. Empty where it names none."""
    ch = vehicle.channels
    if fmt.signals:
        keys = ("{}_signal",)
    elif fmt.columns:
        keys = ("{}_column", "{}_signal") if fmt.dbc else ("{}_column",)
    else:
        keys = ("{}",)
    return {sensor: tuple(name for key in keys if (name := getattr(ch, key.format(sensor)))) for sensor in OUTPUTS}


DEFAULT_CHANNELS = {
    "signal": {
        "sprung": "SUSP_ACCEL.BodyAccelZ",
        "unsprung": "SUSP_ACCEL.WheelAccelZ",
        "deflection": "SUSP_HEIGHT.RideHeight",
    },
    "column": {"sprung": "sprung_accel", "unsprung": "unsprung_accel", "deflection": "deflection"},
    "topic": {
        "sprung": "/suspension/sprung_imu.linear_acceleration.z",
        "unsprung": "/suspension/unsprung_imu.linear_acceleration.z",
        "deflection": "/suspension/ride_height.data",
    },
}
"""suspscan's own channel names (those ``simulate`` writes), where a config names none; a
ride height is a ``std_msgs/msg/Float64`` topic in ROS and MCAP logs."""


DEFAULT_COMMAND_CHANNELS = {"column": "damper_command", "topic": "/suspension/damper_command.data"}
"""suspscan's own names of a damper command channel, in the formats that carry one, where
the config names a command channel (``channels.damper_command`` or
``channels.damper_command_column``) but not in this format's family; a ROS or MCAP
command is a ``std_msgs/msg/Float64`` topic."""

COMMAND_FORMATS = ("csv", "mcap", "mcap-json", "mcap-ros1", "ros1", "ros2-sqlite3", "ros2-mcap")
"""The formats whose writers and readers carry a damper command channel."""


def command_channel(vehicle: Vehicle, fmt: LogFormat) -> str | None:
    """The selector of the vehicle's damper command channel in a log of ``fmt``: the
    config's (``damper_command`` for ROS and MCAP, ``damper_command_column`` for CSV),
    else :data:`DEFAULT_COMMAND_CHANNELS`'; None where the config names no command
    channel or the format carries none (:data:`COMMAND_FORMATS`)."""
    ch = vehicle.channels
    if not (ch.damper_command or ch.damper_command_column) or fmt.name not in COMMAND_FORMATS:
        return None
    family = "column" if fmt.selector_kind == "column" else "topic"
    named = ch.damper_command_column if family == "column" else ch.damper_command
    return named or DEFAULT_COMMAND_CHANNELS[family]


def default_channels(vehicle: Vehicle, fmt: LogFormat) -> dict[str, str]:
    """The vehicle's log channels in a format: the first selector of
    :func:`config_channels` (a CAN signal, a CSV column or MDF channel, an MDF file's
    bus-logging signal, a ROS selector), with suspscan's defaults where the config names none."""
    family = "signal" if fmt.signals else "column" if fmt.columns else "topic"
    named = config_channels(vehicle, fmt)
    return {sensor: (named[sensor] or (DEFAULT_CHANNELS[family][sensor],))[0] for sensor in logged_sensors(vehicle)}


def logged_sensors(vehicle: Vehicle) -> tuple[str, ...]:
    """The sensors whose channels a vehicle's logs are read and written with: the two
    accelerometers (a one-sensor rig's simulated log holds both), and a ride-height
    sensor where one is fitted."""
    return tuple(o for o in OUTPUTS if o in SENSORS or o in vehicle.fitted)


def vehicle_channels(vehicle: Vehicle, rec: Recording) -> dict[str, str]:
    """The vehicle's channels in a recording: per sensor the first selector of
    :func:`config_channels` that the log holds, else :func:`default_channels`'."""
    defaults = default_channels(vehicle, format_of(rec))
    named = config_channels(vehicle, format_of(rec))
    return {sensor: next((sel for sel in named[sensor] if resolves(sel, rec)), defaults[sensor]) for sensor in defaults}


def vehicle_dbc(vehicle: Vehicle) -> list[Path]:
    """The DBC a vehicle config names, else the one of suspscan's own CAN frames."""
    return [Path(vehicle.channels.dbc)] if vehicle.channels.dbc else [canlog.DEFAULT_DBC]
