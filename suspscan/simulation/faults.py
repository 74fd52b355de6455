"""Sensor faults: one registry, usable on simulated and on recorded signals.

A fault spec reads ``SENSOR:KIND[:MAGNITUDE]@START[-END]``, e.g. ``sprung:bias:0.5@5``,
``unsprung:loss@7-15`` or ``unsprung:noise:2.0@12``; times are seconds from the first
sample. A noise level is a standard deviation at the log's rate, or with ``/rtHz`` a
density that does not depend on the rate: ``unsprung:noise:0.13/rtHz@12`` is 2 m/s^2 at
500 Hz (0.13 x sqrt(500 / 2)). Each fault marks the samples from its start to its end
(or the end of the log) as faulty: that is the per-sample ground truth.

Every kind also applies to a ride-height sensor, ``deflection:bias:0.005@5``, with its
magnitudes in metres (:meth:`FaultKind.unit_for`): a bias of 5 mm, noise in m (or
m/sqrt(Hz)), a drift in m/s. A lost ride-height signal reads 0, what a logger records
when the sensor outputs nothing (as for an accelerometer including gravity): with a
sensor that reports the deflection about static that is a flat line at the static
ride height, not at an end of travel, so it shows by its flatness, not its level.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from suspscan.config.vehicle import STANDARD_GRAVITY
from suspscan.datatypes import DEFLECTION, OUTPUTS, SENSORS
from suspscan.errors import SuspscanError

DENSITY_SUFFIX = "/rtHz"
"""Marks a noise level as a density [m/s^2/sqrt(Hz)], on a ride-height sensor
[m/sqrt(Hz)], in a fault spec."""
GRAVITY_FREE_ZERO = -STANDARD_GRAVITY
"""What a gravity-free channel reads when its sensor outputs nothing: the logger took g
off a zero reading. [m/s^2]"""
DEFLECTION_ZERO = 0.0
"""What a ride-height channel reads when its sensor outputs nothing: no gravity is taken
off it. [m]"""


@dataclass(frozen=True)
class FaultKind:
    """One kind of sensor fault.

    ``apply(signal, t, active, magnitude, rng, zero)`` returns the faulty signal;
    ``active`` is the boolean mask of the fault interval, ``t`` the sample times [s] and
    ``zero`` what the channel reads when the sensor outputs nothing [m/s^2, or m].
    ``unit`` and ``default`` are the magnitude's on an accelerometer, ``height_unit``
    and ``height_default`` on a ride-height sensor.
    """

    name: str
    unit: str
    default: float | None
    doc: str
    apply: Callable[[np.ndarray, np.ndarray, np.ndarray, float, np.random.Generator, float], np.ndarray]
    in_paper: bool = False
    height_unit: str = "-"
    height_default: float | None = None

    def unit_for(self, sensor: str) -> str:
        """The magnitude's unit on ``sensor``: metres on a ride-height sensor."""
        return self.height_unit if sensor == DEFLECTION else self.unit

    def default_for(self, sensor: str) -> float | None:
        """The magnitude when a spec gives none, on ``sensor``. [unit_for(sensor)]"""
        return self.height_default if sensor == DEFLECTION else self.default


def _bias(x, t, active, m, rng, zero):
    return np.where(active, x + m, x)


def _loss(x, t, active, m, rng, zero):
    # Signal loss (Figs. 14-15): the sensor outputs nothing. An accelerometer at rest
    # reads +g, so on a gravity-free channel a lost signal reads -g, not 0.
    return np.where(active, zero, x)


def _noise(x, t, active, m, rng, zero):
    return np.where(active, x + m * rng.standard_normal(len(x)), x)


def _drift(x, t, active, m, rng, zero):
    start = t[active][0] if active.any() else 0.0
    return np.where(active, x + m * (t - start), x)


def _gain(x, t, active, m, rng, zero):
    return np.where(active, x * m, x)


def _inversion(x, t, active, m, rng, zero):
    # A swapped connector or a sensor mounted upside down: the sign flips, gravity too.
    return np.where(active, -x, x)


def _stuck(x, t, active, m, rng, zero):
    if not active.any():
        return x
    first = int(np.argmax(active))
    held = x[first - 1] if first > 0 else x[0]
    return np.where(active, held, x)


def _spikes(x, t, active, m, rng, zero):
    # Isolated one-sample spikes of +-m at 2 per second on average.
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    hit = active & (rng.random(len(x)) < 2.0 * dt)
    return np.where(hit, x + m * rng.choice([-1.0, 1.0], len(x)), x)


def _dropout(x, t, active, m, rng, zero):
    # Intermittent dropouts: no output for 50-200 ms at a time, a fraction m of the interval.
    out = x.copy()
    idx = np.flatnonzero(active)
    if idx.size == 0:
        return out
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    k = idx[0]
    while k <= idx[-1]:
        length = max(1, int(rng.uniform(0.05, 0.2) / dt))
        if rng.random() < m:
            out[k : min(k + length, idx[-1] + 1)] = zero
        k += length
    return out


FAULTS: dict[str, FaultKind] = {
    f.name: f
    for f in (
        FaultKind("bias", "m/s^2", 0.5, "constant offset added to the signal", _bias, True, "m", 0.005),
        FaultKind("loss", "-", None, "signal lost: the sensor outputs 0 (-g on a gravity-free channel)", _loss, True),
        FaultKind("noise", "m/s^2", 2.0, "white noise of this standard deviation added", _noise, True, "m", 0.002),
        FaultKind("drift", "m/s^2/s", 0.05, "offset growing at this rate from the start", _drift, False, "m/s", 0.001),
        FaultKind("gain", "-", 1.5, "signal multiplied by this factor", _gain, False, "-", 1.5),
        FaultKind("stuck", "-", None, "output frozen at the last value before the start", _stuck),
        FaultKind("spikes", "m/s^2", 20.0, "one-sample spikes of this size, 2 per second", _spikes, False, "m", 0.02),
        FaultKind(
            "dropout",
            "-",
            0.3,
            "intermittent 50-200 ms losses over this fraction of the time",
            _dropout,
            False,
            "-",
            0.3,
        ),
        FaultKind("inversion", "-", None, "sign flipped (a swapped connector, a sensor upside down)", _inversion),
    )
}
"""Fault registry: kind -> :class:`FaultKind`. A new fault is one new entry."""


@dataclass(frozen=True)
class Fault:
    """One fault on one sensor (``sprung``, ``unsprung`` or ``deflection``): kind,
    magnitude [FaultKind.unit_for(sensor)], start and optional end [s]; with ``density``
    a noise magnitude is a density [m/s^2/sqrt(Hz), m/sqrt(Hz)], not a standard
    deviation at the log's rate."""

    sensor: str
    kind: str
    magnitude: float | None
    start_s: float
    end_s: float | None = None
    density: bool = False

    @property
    def spec(self) -> str:
        mag = "" if self.magnitude is None else f":{self.magnitude:g}{DENSITY_SUFFIX if self.density else ''}"
        end = "" if self.end_s is None else f"-{self.end_s:g}"
        return f"{self.sensor}:{self.kind}{mag}@{self.start_s:g}{end}"

    def mask(self, t: np.ndarray) -> np.ndarray:
        """Ground truth: True where the fault is active."""
        active = t >= self.start_s
        if self.end_s is not None:
            active &= t < self.end_s
        return active

    def to_dict(self) -> dict[str, object]:
        # "density" appears only when set, so that labels files stay as they were.
        return {
            "sensor": self.sensor,
            "kind": self.kind,
            "magnitude": self.magnitude,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "spec": self.spec,
        } | ({"density": True} if self.density else {})


def parse_corner_fault(spec: str, corners: tuple[str, ...]) -> tuple[str, Fault]:
    """Parse a fault on one corner of a car, ``CORNER.SENSOR:KIND...``, e.g.
    ``FL.sprung:bias:0.5@5``: (corner, fault)."""
    corner, dot, rest = spec.strip().partition(".")
    if not dot or corner.upper() not in corners:
        raise SuspscanError(
            f"fault {spec!r}: on a car, name the corner first: CORNER.SENSOR:KIND..., e.g. FL.sprung:bias:0.5@5 "
            f"(corners {', '.join(corners)})"
        )
    return corner.upper(), parse_fault(rest)


def parse_fault(spec: str) -> Fault:
    """Parse a fault spec such as ``sprung:bias:0.5@5``, ``unsprung:loss@7-15`` or
    ``deflection:bias:0.005@5`` (5 mm on the ride-height sensor)."""
    usage = "expected SENSOR:KIND[:MAGNITUDE]@START[-END], e.g. sprung:bias:0.5@5 or unsprung:loss@7-15"
    head, at, when = spec.strip().partition("@")
    if not at:
        raise SuspscanError(f"fault {spec!r}: missing @START; {usage}")
    parts = head.split(":")
    if len(parts) not in (2, 3):
        raise SuspscanError(f"fault {spec!r}: {usage}")
    sensor, kind = parts[0].lower(), parts[1].lower()
    if sensor not in OUTPUTS:
        raise SuspscanError(
            f"fault {spec!r}: sensor must be sprung or unsprung (or deflection, a ride-height sensor), found {sensor!r}"
        )
    if kind not in FAULTS:
        raise SuspscanError(f"fault {spec!r}: unknown fault kind {kind!r}; kinds: {', '.join(FAULTS)}")
    fk = FAULTS[kind]
    magnitude: float | None = fk.default_for(sensor)
    density = False
    if len(parts) == 3:
        if magnitude is None:
            raise SuspscanError(f"fault {spec!r}: a {kind} fault takes no magnitude")
        text = parts[2]
        if text.lower().endswith(DENSITY_SUFFIX.lower()):
            if kind != "noise":
                raise SuspscanError(f"fault {spec!r}: only a noise level can be a density ({DENSITY_SUFFIX})")
            text, density = text[: -len(DENSITY_SUFFIX)], True
        try:
            magnitude = float(text)
        except ValueError:
            raise SuspscanError(f"fault {spec!r}: magnitude must be a number [{fk.unit_for(sensor)}]") from None
    start_text, dash, end_text = when.partition("-")
    try:
        start = float(start_text)
        end = float(end_text) if dash else None
    except ValueError:
        raise SuspscanError(f"fault {spec!r}: START and END must be seconds, e.g. @7-15") from None
    if start < 0 or (end is not None and end <= start):
        raise SuspscanError(f"fault {spec!r}: need 0 <= START < END")
    return Fault(sensor=sensor, kind=kind, magnitude=magnitude, start_s=start, end_s=end, density=density)


def check_fault_times(faults: list[Fault], duration_s: float) -> None:
    """Refuse a fault that starts at or after the end of the log [s]: it would change
    nothing and label nothing."""
    for f in faults:
        if f.start_s >= duration_s:
            raise SuspscanError(
                f"fault {f.spec!r}: starts at {f.start_s:g} s, after the end of the log ({duration_s:.2f} s); "
                "give a start time within the log"
            )


def fault_signal(
    x: np.ndarray,
    t: np.ndarray,
    faults: list[Fault],
    rng: np.random.Generator,
    full_scale: float | None = None,
    zero: float = GRAVITY_FREE_ZERO,
) -> tuple[np.ndarray, np.ndarray]:
    """Apply the faults of one sensor to its signal ``x`` [m/s^2; m on a ride-height
    sensor] at times ``t`` [s].

    Returns the faulty signal and the ground truth (True where a fault is active). A
    faulty sensor still saturates at ``full_scale`` [m/s^2] when given. ``zero`` is what
    the channel reads when the sensor outputs nothing: -g on a gravity-free channel
    (the default), 0 on one that includes gravity [m/s^2], :data:`DEFLECTION_ZERO` on a
    ride-height channel [m].
    """
    out = np.array(x, dtype=float, copy=True)
    truth = np.zeros(len(out), dtype=bool)
    for fault in faults:
        active = fault.mask(t)
        magnitude = fault.magnitude or 0.0
        if fault.density and len(t) > 1:
            # White noise of density D has the standard deviation D sqrt(fs / 2) at rate fs.
            magnitude *= float(np.sqrt(0.5 / np.median(np.diff(t))))
        out = FAULTS[fault.kind].apply(out, t, active, magnitude, rng, zero)

        truth |= active
    if full_scale is not None:
        out = np.clip(out, -full_scale, full_scale)
    return out, truth


def apply_faults(
    signals: np.ndarray, t: np.ndarray, faults: list[Fault], seed: int = 0, ranges: tuple[float, float] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Apply faults to accelerations ``signals`` (N, 2) = [a_s, a_u] on one time base ``t``
    [s]; returns the faulty signals and the ground truth (N, 2)."""
    rng = np.random.default_rng(seed)
    out = np.empty((len(t), 2))
    truth = np.empty((len(t), 2), dtype=bool)
    for col, sensor in enumerate(SENSORS):
        mine = [f for f in faults if f.sensor == sensor]
        out[:, col], truth[:, col] = fault_signal(
            signals[:, col], t, mine, rng, None if ranges is None else ranges[col]
        )
    return out, truth


Intervals = dict[str, list[tuple[float, float | None]]]


def fault_intervals(faults: list[Fault], sensors: Sequence[str] = SENSORS) -> Intervals:
    """Merged fault intervals per sensor of ``sensors`` (the two accelerometers unless a
    ride-height sensor is logged too), (start [s], end [s] or None for open)."""
    out: Intervals = {}
    for sensor in sensors:
        # An open-ended fault sorts after a closed one with the same start.
        spans = sorted(
            ((f.start_s, f.end_s) for f in faults if f.sensor == sensor),
            key=lambda span: (span[0], np.inf if span[1] is None else span[1]),
        )
        merged: list[tuple[float, float | None]] = []
        for start, end in spans:
            if merged and (merged[-1][1] is None or start <= merged[-1][1]):
                last_end = merged[-1][1]
                new_end = None if last_end is None or end is None else max(last_end, end)
                merged[-1] = (merged[-1][0], new_end)
            else:
                merged.append((start, end))
        out[sensor] = merged
    return out


def label_events(start_ns: int, intervals: Intervals) -> list[tuple[int, tuple[bool, bool]]]:
    """Fault-label states (log time [ns], (sprung, unsprung)) at 0 and at every interval
    boundary, for a label topic that holds its value until the next message."""
    bounds = {0.0}
    for spans in intervals.values():
        for start, end in spans:
            bounds.add(start)
            if end is not None:
                bounds.add(end)

    def active(sensor: str, t: float) -> bool:
        return any(s <= t and (e is None or t < e) for s, e in intervals.get(sensor, []))

    return [(start_ns + round(t * 1e9), (active("sprung", t), active("unsprung", t))) for t in sorted(bounds)]
