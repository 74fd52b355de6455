"""Plain data types shared between pipeline stages."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

SENSORS = ("sprung", "unsprung")
"""A corner's two accelerometers: the body (sprung mass) and the wheel (unsprung mass)."""

DEFLECTION = "deflection"
"""A corner's ride-height sensor: the suspension deflection z_s - z_u. [m]"""

DAMPER_COMMAND = "damper_command"
"""A corner's damper command channel: the command of its semi-active damper, in the
unit of the config's ``[damper]`` section (the control damping c_u [N s/m], or a valve
current [A]). Not a sensor: the gain test of :mod:`suspscan.diagnosis.damper_gain`
reads it."""

OUTPUTS = (*SENSORS, DEFLECTION)
"""Every sensor a corner may carry, in the order of the observer's outputs: the body and
wheel accelerations [m/s^2] and the suspension deflection [m]."""

OUTPUT_SYMBOLS = {"sprung": "a_s", "unsprung": "a_u", "deflection": "d"}
"""Each sensor's measurement as the tables print it: ddz_s, ddz_u and d = z_s - z_u."""


@dataclass(frozen=True)
class Finding:
    """A remark on a vehicle config or its observer design.

    ``level`` is ``"error"`` (the design is refused or unusable), ``"warning"`` or
    ``"info"``; ``field`` names the config key it is about, where there is one.
    """

    level: str
    code: str
    message: str
    field: str = ""


LOG_START_NS = 1_700_000_000_000_000_000
"""Log time of the first sample of simulated logs: 2023-11-14T22:13:20Z. [ns]"""


@dataclass(frozen=True)
class SensorLog:
    """Two accelerometer channels on one time base, an optional ride-height channel,
    with optional ground truth; what the log writers take.

    Attributes
    ----------
    time_s : array (N,)
        Sample times from the first sample. [s]
    accel : array (N, 2)
        Sprung and unsprung accelerations as the sensors report them. [m/s^2]
    truth : array (N, 2) of bool, optional
        Ground truth: True where the sprung / unsprung sensor is faulty.
    deflection : array (N,), optional
        The ride-height sensor's reading (the suspension deflection z_s - z_u about
        static, plus the sensor's static offset), where one is fitted; a car's log holds
        one column per corner that fits one, (N, K), in its channels' order. [m]
    deflection_truth : array (N,) of bool, optional
        Ground truth of the ride-height sensor: True where it is faulty.
    command : array (N,), optional
        The damper command channel (:data:`DAMPER_COMMAND`), where one is written, in
        the unit of the config's ``[damper]`` section. [N s/m or A]
    meta : dict
        Provenance (vehicle, road, seed, faults, ...), written to the labels sidecar.
    start_ns : int
        Log time of the first sample. [ns since the Unix epoch]
    receive_ns : dict, optional
        A message log's log (receive) times by writer channel key, where they differ from
        the sample times (the ``latency`` effect): one per sample, -1 where the message
        was lost; the header stamps stay :attr:`stamps_ns`. None: log times are the
        stamps. [ns]
    """

    time_s: np.ndarray
    accel: np.ndarray
    truth: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    start_ns: int = LOG_START_NS
    deflection: np.ndarray | None = None
    deflection_truth: np.ndarray | None = None
    receive_ns: dict[str, np.ndarray] | None = None
    command: np.ndarray | None = None

    @staticmethod
    def is_deflection(key: str) -> bool:
        """True for a writer's channel key that names a ride-height channel:
        ``deflection``, or ``CORNER.deflection`` in a car's log."""
        return key.rpartition(".")[2] == DEFLECTION

    @staticmethod
    def is_scalar(key: str) -> bool:
        """True for a writer's channel key of a plain number per sample (a ride height,
        a damper command), which message logs carry as ``std_msgs/Float64``; False for
        an accelerometer's (an Imu's axis)."""
        return key.rpartition(".")[2] in (DEFLECTION, DAMPER_COMMAND)

    def channel_values(self, keys: Iterable[str]) -> dict[str, np.ndarray]:
        """Each writer channel's samples, by key: the ride-height keys take the columns
        of ``deflection`` in order [m], ``damper_command`` takes ``command``, the others
        the columns of ``accel`` [m/s^2]."""
        # Both kept as columns so that a rig's (N,) and a car's (N, K) read alike.
        heights = (
            np.empty((len(self.time_s), 0))
            if self.deflection is None
            else self.deflection.reshape(len(self.time_s), -1)
        )
        counts = {True: 0, False: 0}
        out = {}
        for key in keys:
            if key == DAMPER_COMMAND:
                if self.command is None:
                    raise ValueError(f"channel {key!r}: the log holds no damper command for it")
                out[key] = self.command
                continue
            height = self.is_deflection(key)
            source = heights if height else self.accel
            if counts[height] >= source.shape[1]:
                what = "ride-height" if height else "acceleration"
                raise ValueError(f"channel {key!r}: the log holds no {what} column for it")
            out[key] = source[:, counts[height]]
            counts[height] += 1
        return out

    @property
    def stamps_ns(self) -> np.ndarray:
        """Log time of every sample. [ns]"""
        return self.start_ns + np.round(self.time_s * 1e9).astype(np.int64)


MAX_NS = 2**63 - 1
"""The latest log time suspscan reads (year 2262); a later one is a damaged stamp. [ns]"""

MAX_RATE_HZ = 1e6
"""Above this mean message rate, a topic's log times are taken as synthetic. [Hz]"""


@dataclass(frozen=True)
class Topic:
    """One topic of a log (or one column of a CSV file), as ``suspscan channels`` lists it.

    Attributes
    ----------
    name : str
        Topic name, or CSV column name.
    msgtype : str
        Message type, e.g. ``sensor_msgs/msg/Imu``; ``csv`` for a column.
    count : int
        Number of messages (rows).
    start_ns, end_ns : int
        Log time of the first and last message. [ns]
    fields : tuple[str, ...]
        Numeric field paths, e.g. ``linear_acceleration.z``; empty for a CSV column
        (the column itself is the field) and for types without a definition.
    """

    name: str
    msgtype: str
    count: int
    start_ns: int
    end_ns: int
    fields: tuple[str, ...] = ()

    @property
    def rate_hz(self) -> float | None:
        """Mean message rate [Hz]; None when the log times cannot give one: a single
        message, or messages closer than 1 us on average (no logger publishes at 1 MHz;
        such stamps are synthetic)."""
        span = (self.end_ns - self.start_ns) / 1e9
        if self.count < 2 or span <= 0 or (self.count - 1) / span > MAX_RATE_HZ:
            return None
        return (self.count - 1) / span

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message. [s]"""
        return (self.end_ns - self.start_ns) / 1e9


@dataclass(frozen=True)
class Channel:
    """One numeric field read from a log, in file order.

    ``log_ns`` are the log (receive) times and ``header_ns`` the message header stamps
    where the type has a header [ns]; ``values`` are as recorded, in the log's unit.
    ``frame_id`` is the first message's header frame, where it has one; ``unit`` the
    unit the log states for the values (MDF), where it states one.
    """

    selector: str
    msgtype: str
    log_ns: np.ndarray
    values: np.ndarray
    header_ns: np.ndarray | None = None
    frame_id: str | None = None
    unit: str | None = None


@dataclass(frozen=True)
class Recording:
    """What a log reader returns: the log's topics and the channels asked for.

    ``format`` is the name of the registry entry that read it
    (``suspscan.formats.FORMATS``), whose facts say what a selector names.

    ``first_ns`` is the log time of the log's first message, the zero of every time
    suspscan reports. ``warnings`` say what the reader had to work around (a damaged
    tail, a count that does not match the metadata).
    """

    path: str
    format: str
    topics: tuple[Topic, ...]
    channels: dict[str, Channel]
    first_ns: int
    warnings: tuple[str, ...] = ()
