"""Signal conditioning: two recorded channels into :class:`Signals` on one uniform grid.

Per channel: pick the time source, read an Imu's vertical along gravity where its other
axes show a mount tilt, drop NaNs, sort and de-duplicate stamps, convert the unit, mark
clipping at the sensor range, and remove standard gravity where the channel carries it.
Gravity is removed as the exact constant g, never as the mean, which would hide a bias
fault. Each channel's quantum (its converter's step) is read from its samples before
they are resampled, where they still lie on the converter's lattice
(:func:`quantum`). Both channels are then resampled onto one grid at the faster native
rate. Gaps (a step over 3x the median step) are not bridged: grid samples inside a gap
are invalid, and the analysis runs on the valid segments. Every such event becomes a
warning.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from suspscan.config.vehicle import STANDARD_GRAVITY
from suspscan.datatypes import SENSORS, Channel
from suspscan.errors import SuspscanError

UNITS = {"m/s^2": 1.0, "g": STANDARD_GRAVITY, "mg": STANDARD_GRAVITY / 1000}
LOG_UNITS = {
    **dict.fromkeys(("m/s^2", "m/s²", "m/s/s", "m/s2", "m s-2", "m/(s^2)", "m/sec^2", "m/s**2"), "m/s^2"),
    **dict.fromkeys(("g", "gn", "g0"), "g"),
    "mg": "mg",
}
"""Acceleration units as logs spell them (MDF unit metadata), to suspscan's."""
GAP_FACTOR = 3.0  # a step over this many median steps is a gap
CLIP_FRACTION = 0.999  # a sample at or beyond this fraction of the range is clipped
BEYOND_FULL_SCALE = 1.01
"""A reading over this share of the full scale is beyond what the sensor can output
(1 % for a range stated in rounded units, 2 g as 19.6 m/s^2). [-]"""
GRAVITY_WINDOW = 0.35 * STANDARD_GRAVITY  # auto gravity: the median within this of +-g [m/s^2]
GRAVITY_MODES = ("auto", "remove", "+g", "-g", "none")


@dataclass(frozen=True)
class Signals:
    """The two accelerations on one uniform grid.

    Attributes
    ----------
    time_s : array (N,)
        Grid times from the log's first message. [s]
    accel : array (N, 2)
        a_s and a_u, gravity removed, in m/s^2; NaN where invalid. [m/s^2]
    valid : array (N,) of bool
        True where both channels have data (outside gaps).
    clipped : array (N, 2) of bool
        True where a channel sat at its sensor range.
    over_range : array (N, 2) of bool, optional
        True where a channel read beyond ``BEYOND_FULL_SCALE`` times its range, before
        gravity was taken off: what no healthy sensor outputs.
    sample_rate : float
        Grid rate. [Hz]
    segments : list of (start, stop)
        Index ranges [start, stop) of contiguous valid samples.
    channels : dict
        Selector of each sensor.
    warnings : list of str
        Everything conditioning changed or worked around.
    quanta : (float or None, float or None)
        Each channel's quantum, the step of its converter read from its recorded
        samples (:func:`quantum`); None for a channel with no common step. [m/s^2]
    """

    time_s: np.ndarray
    accel: np.ndarray
    valid: np.ndarray
    clipped: np.ndarray
    sample_rate: float
    segments: list[tuple[int, int]]
    channels: dict[str, str]
    warnings: list[str] = field(default_factory=list)
    time_source: str = "log"
    gravity_removed: dict[str, str] = field(default_factory=dict)
    over_range: np.ndarray | None = None
    quanta: tuple[float | None, float | None] = (None, None)

    @property
    def duration_s(self) -> float:
        return len(self.time_s) / self.sample_rate if self.sample_rate else 0.0


@dataclass(frozen=True)
class _Clean:
    t: np.ndarray  # [s] from the log's first message, sorted, unique
    x: np.ndarray  # [m/s^2]
    clipped: np.ndarray
    step: float  # median step [s]
    over_range: np.ndarray
    quantum: float | None  # [m/s^2]


def message_times(ch: Channel, source: str, first_ns: int) -> np.ndarray:
    """The times of a channel's messages on the grid's time base (``source`` log or
    header, as :class:`Signals` ``time_source`` says) [s from the log's first message]."""
    return _times(ch, source, first_ns, ch.selector, [])[0]


def _times(ch: Channel, source: str, first_ns: int, name: str, warnings: list[str]) -> tuple[np.ndarray, str]:
    use_header = source == "header" or (source == "auto" and ch.header_ns is not None)
    if use_header:
        if ch.header_ns is None:
            raise SuspscanError(f"--time header: {ch.selector} ({ch.msgtype}) has no header stamp; use --time log")
        if np.count_nonzero(ch.header_ns) < len(ch.header_ns) // 2:
            warnings.append(f"{name}: header stamps are mostly zero; the log times are used instead")
            return (ch.log_ns - first_ns) / 1e9, "log"
        offset = float(np.median(ch.header_ns - ch.log_ns)) / 1e9
        if abs(offset) > 60:
            # Another clock (time since boot, say): keep the header's spacing, start at the log time.
            warnings.append(f"{name}: header stamps are {offset:.0f} s off the log clock; aligned to the log time")
            return (ch.header_ns - ch.header_ns[0]) / 1e9 + (ch.log_ns[0] - first_ns) / 1e9, "header"
        return (ch.header_ns - first_ns) / 1e9, "header"
    return (ch.log_ns - first_ns) / 1e9, "log"


MAX_TILT_DEG = 20.0
"""A mount tilt beyond this is taken for a wrong axis or a vehicle not at rest, and not
compensated. [deg]"""
MIN_TILT_DEG = 0.05
"""Below this the tilt's leak (under 0.01 m/s^2 at 1 g) is left alone. [deg]"""


def signal_axes(selector: str) -> list[str]:
    """The other two axes beside a CAN signal named for its axis, ``MESSAGE.NameX``
    (``gnss_imu.AccelerationX``: ``...Y`` and ``...Z``); empty for any other selector.
    Whether they exist is for the log (its DBC) to say."""
    message, dot, name = selector.rpartition(".")
    axis = name[-1:]
    if not dot or len(name) < 2 or axis.upper() not in "XYZ" or not (name[-2].isalpha() or name[-2] == "_"):
        return []
    letters = "xyz" if axis.islower() else "XYZ"
    return [f"{message}.{name[:-1]}{other}" for other in letters if other != axis]


def sibling_axes(ch: Channel) -> list[str]:
    """The other axes of the IMU a channel comes from: an Imu message's x and y beside its
    z (:func:`imu_axes`), or a CAN signal's siblings (:func:`signal_axes`)."""
    return imu_axes(ch.selector) if ch.msgtype in IMU_TYPES else signal_axes(ch.selector)


def imu_axes(selector: str) -> list[str]:
    """The x and y selectors beside an Imu z-axis selector (``...linear_acceleration.z``
    or ``.../linear_acceleration/z``); empty for any other selector."""
    for sep in (".", "/"):
        end = f"linear_acceleration{sep}z"
        if selector.endswith(end):
            return [f"{selector[: -len(end)]}linear_acceleration{sep}{axis}" for axis in ("x", "y")]
    return []


def vertical_along_gravity(
    t: np.ndarray, z: np.ndarray, x: np.ndarray, y: np.ndarray, name: str, warnings: list[str]
) -> np.ndarray:
    """An Imu's vertical acceleration read along gravity instead of along its z axis
    [m/s^2, in z's unit and sign].

    A sensor pitched or rolled on its mount by theta reads on z the vertical
    acceleration times cos(theta) plus a share sin(theta) of the longitudinal or lateral
    one: braking at 0.8 g through 2 deg leaks 0.27 m/s^2, which reads as a bias. At rest
    the three axes measure gravity alone, so their mean over the first
    ``GRAVITY_HEAD_S`` is the vertical in the sensor's frame, and the projection on it
    takes the leak out. Causal: only the head is used. Limits: the vehicle must stand or
    roll on level ground in the head (a 5 % grade reads as a 2.9 deg tilt), and the
    channel must carry gravity; on a gravity-free channel the tilt is not known, and a
    leak up to 0.1 m/s^2 stays healthy.
    """
    u = mount_tilt(t, z, x, y, name, warnings)
    return z if u is None else x * u[0] + y * u[1] + z * u[2]


def mount_tilt(
    t: np.ndarray, z: np.ndarray, x: np.ndarray, y: np.ndarray, name: str, warnings: list[str]
) -> np.ndarray | None:
    """The unit vector along gravity in an Imu's frame from its first
    ``GRAVITY_HEAD_S`` (:func:`vertical_along_gravity`), with z's sign; None where the
    vertical is z as it is (no gravity to go by, or a tilt too small or too large)."""
    if len(t) == 0:
        return None
    head = t <= t[0] + GRAVITY_HEAD_S
    m = np.array([np.mean(x[head]), np.mean(y[head]), np.mean(z[head])])
    norm = float(np.linalg.norm(m))
    if not np.all(np.isfinite(m)) or abs(norm - STANDARD_GRAVITY) > GRAVITY_WINDOW:
        return None  # no gravity to go by: the channel is gravity-free or not at rest
    tilt = float(np.degrees(np.arccos(min(1.0, abs(m[2]) / norm))))
    if tilt < MIN_TILT_DEG:
        return None
    if tilt > MAX_TILT_DEG:
        warnings.append(
            f"{name}: the IMU's axes read gravity {tilt:.1f} deg off the selected axis "
            f"in the first {GRAVITY_HEAD_S:g} s; "
            "not compensated (check the selected axis)"
        )
        return None
    warnings.append(
        f"{name}: the IMU's other two axes show a mount tilt of {tilt:.2f} deg in the first {GRAVITY_HEAD_S:g} s; "
        "the vertical is read along gravity"
    )
    return m / norm * np.sign(m[2])  # keep the z axis's sign: +g stays +g, a down axis stays down


def log_unit(ch: Channel, name: str, warnings: list[str]) -> str:
    """The unit the log states for a channel, else m/s^2."""
    if ch.unit is None:
        return "m/s^2"
    stated = ch.unit.strip()
    unit = LOG_UNITS.get(stated) or LOG_UNITS.get(stated.lower())
    if unit is None:
        warnings.append(
            f"{name}: the log gives the unit {stated!r}, not an acceleration unit; read as m/s^2 "
            "(give --unit m/s^2, g or mg to say so)"
        )
        return "m/s^2"
    if unit != "m/s^2":
        warnings.append(f"{name}: read in {unit}, the unit the log gives")
    return unit


def _clean(
    ch: Channel,
    name: str,
    t: np.ndarray,
    unit: str,
    gravity: str,
    full_scale: float | None,
    warnings: list[str],
    removed: dict[str, str],
    axes: tuple[Channel, Channel] | None = None,
) -> _Clean:
    if unit == "auto":
        unit = log_unit(ch, name, warnings)
    x = np.asarray(ch.values, dtype=float) * UNITS[unit]
    if axes is not None and len(x):
        gravity_axis_warning(t, x, ch.selector, {a.selector: np.asarray(a.values, float) * UNITS[unit] for a in axes},
                             name, warnings)  # fmt: skip
    if axes is not None and all(len(a.values) == len(x) for a in axes):
        # The same messages carry all three axes: one sample of each per stamp.
        horizontal = (np.asarray(a.values, dtype=float) * UNITS[unit] for a in axes)
        x = vertical_along_gravity(t, x, *horizontal, name, warnings)
    ok = np.isfinite(x) & np.isfinite(t)
    if not ok.all():
        warnings.append(f"{name}: {int((~ok).sum())} samples are NaN or infinite and are dropped")
        t, x = t[ok], x[ok]
    if len(t) < 2:
        raise SuspscanError(f"{ch.selector}: fewer than two usable samples for the {name} sensor")
    dt = np.diff(t)  # the steps of t, taken again only where t changes
    backwards = int(np.count_nonzero(dt < 0))
    if backwards:
        order = np.argsort(t, kind="stable")
        t, x = t[order], x[order]
        warnings.append(f"{name}: {backwards} time stamps go backwards; the samples are sorted")
        dt = np.diff(t)
    keep = np.concatenate([[True], dt > 0])
    if not keep.all():
        warnings.append(f"{name}: {int((~keep).sum())} duplicate time stamps; the later samples are dropped")
        t, x = t[keep], x[keep]
        dt = np.diff(t)
    if len(t) < 2:
        raise SuspscanError(f"{ch.selector}: fewer than two distinct time stamps for the {name} sensor")
    clipped = np.zeros(len(x), dtype=bool)
    over_range = clipped
    if full_scale is not None:
        magnitude = np.abs(x)
        clipped = magnitude >= clip_level(full_scale, quantum(x))
        over_range = magnitude > BEYOND_FULL_SCALE * full_scale
        del magnitude
        if clipped.any():
            warnings.append(
                f"{name}: {int(clipped.sum())} samples ({clipped.mean():.1%}) at the sensor range "
                f"+-{full_scale:g} m/s^2 (clipped)"
            )
    reading = gravity_decision(t, x, name, gravity, warnings, expected_reading(ch))
    if reading == "-g":
        # The axis points down: flip it, then take off g like an upward axis.
        x = -x - STANDARD_GRAVITY
        removed[name] = "flipped"
    elif reading == "+g":
        x = x - STANDARD_GRAVITY
        removed[name] = "removed"
    return _Clean(t, x, clipped, float(np.median(dt)), over_range, quantum(x))


def clip_level(full_scale: float, q: float | None) -> float:
    """The magnitude from which a sample sits at the sensor's range ``full_scale``
    [m/s^2]: ``CLIP_FRACTION`` of it, or less on a channel of quantum ``q`` [m/s^2],
    whose converter saturates on its grid, at the last step within the range (a 0.125
    m/s^2 quantum tops out at 19.5 on a 2 g range, 0.5 % below it): a sample within one
    quantum of the full scale is at the range. [m/s^2]"""
    level = CLIP_FRACTION * full_scale
    if q is None:
        return level
    # The top step lies less than one quantum below the range (strictly: a range on the
    # grid is its own top step, and the step below it is not at the range); float
    # rounding on a scaled integer is a share QUANTUM_ROUNDING of the magnitude.
    return min(level, full_scale - q * (1.0 - 1e-6) + QUANTUM_ROUNDING * full_scale)


QUANTUM_MIN_STEPS = 20
"""A quantum is read from at least this many non-zero steps between samples. [-]"""
QUANTUM_ROUNDING = 1e-9
"""Float rounding allowed on a step, as a share of the channel's largest magnitude: a
scaled integer (a DBC factor, g to m/s^2, g taken off) is off its lattice by about
1e-16 of it; a float channel's steps are off by a share of the step itself. [-]"""
QUANTUM_SHARE = 0.999
"""This share of the non-zero steps must be whole multiples of the quantum (a rare
odd sample, a value the logger filled in, is allowed). [-]"""
QUANTUM_DIVISORS = 4
"""The quantum is the smallest step or a fraction of it, down to 1/4: a channel that
never steps by a single quantum (it moves fast) still has a common step. [-]"""


QUANTUM_BLOCK = 1 << 16
"""Steps checked together for whole multiples of a quantum. [-]"""


def quantum(x: np.ndarray) -> float | None:
    """The step of the converter behind the samples ``x`` [m/s^2]: the largest q, the
    smallest non-zero step between samples divided by 1 to :data:`QUANTUM_DIVISORS`,
    of which all but a ``1 - QUANTUM_SHARE`` share of the non-zero steps are whole
    multiples, to within float rounding (:data:`QUANTUM_ROUNDING` of the channel's
    largest magnitude). None for a float channel (no common step) or one with fewer than
    :data:`QUANTUM_MIN_STEPS` non-zero steps."""
    x = np.asarray(x, dtype=float)
    if not np.isfinite(x).all():
        x = x[np.isfinite(x)]
    if len(x) < 2:
        return None
    # A block of samples at a time, every temporary in cache (an hour's steps and their
    # remainders are 29 MB an array): 4x faster than whole arrays, the same values.
    tolerance = QUANTUM_ROUNDING * max(float(np.max(x)), -float(np.min(x)))  # the largest magnitude
    smallest, count = math.inf, 0
    for steps in _steps(x, tolerance):
        if len(steps):
            smallest, count = min(smallest, float(steps.min())), count + len(steps)
    if count < QUANTUM_MIN_STEPS:
        return None
    for divisor in range(1, QUANTUM_DIVISORS + 1):
        q = smallest / divisor
        if q <= 1e3 * tolerance:  # every step would be near a multiple of so fine a step
            return None
        # Once the blocks so far miss more than the whole may, q is not the quantum
        # whatever the rest holds (a float channel's usual case: one block decides).
        misses = 0
        for steps in _steps(x, tolerance):
            whole = np.abs(steps - np.round(steps / q) * q) <= tolerance * (1 + steps / q)
            misses += len(steps) - int(np.count_nonzero(whole))
            if (count - misses) / count < QUANTUM_SHARE - 1e-9:
                break
        if (count - misses) / count >= QUANTUM_SHARE:  # the share of whole multiples
            return q
    return None


def _steps(x: np.ndarray, tolerance: float) -> Iterator[np.ndarray]:
    """The magnitudes of the steps between samples of x beyond ``tolerance``, a block
    of ``QUANTUM_BLOCK`` steps at a time."""
    for a in range(0, len(x) - 1, QUANTUM_BLOCK):
        steps = np.abs(np.diff(x[a : a + QUANTUM_BLOCK + 1]))
        yield steps[steps > tolerance]


GRAVITY_HEAD_S = 2.0
"""Gravity is judged from a channel's first seconds, where the vehicle stands or rolls
gently, and checked against its last seconds. [s]"""


def gravity_reading(t: np.ndarray, x: np.ndarray, tail: bool = False) -> tuple[str, float]:
    """What a channel reads at rest over its first (or, with ``tail``, last)
    ``GRAVITY_HEAD_S``: ``+g`` or ``-g`` when the median there lies within
    ``GRAVITY_WINDOW`` of it, else ``none``; and that median [m/s^2].

    Only the head decides, so a fault that starts later (a sensor stuck near -g for most
    of the log) cannot move the decision, and nothing after the head changes the
    conditioned signal before it.
    """
    part = t >= t[-1] - GRAVITY_HEAD_S if tail else t <= t[0] + GRAVITY_HEAD_S
    median = float(np.median(x[part]))
    for reading, level in (("+g", STANDARD_GRAVITY), ("-g", -STANDARD_GRAVITY)):
        if abs(median - level) < GRAVITY_WINDOW:
            return reading, median
    return "none", median


def gravity_axis_warning(
    t: np.ndarray, z: np.ndarray, selector: str, siblings: dict[str, np.ndarray], name: str, warnings: list[str]
) -> None:
    """Warn when the selected vertical axis does not carry gravity at rest but another
    axis of the same IMU does (values [m/s^2] by selector, on the same stamps): the IMU
    is mounted on its side, or the wrong axis is selected. Only the head decides
    (:func:`gravity_reading`); an axis reading -g (upside down) is no warning here, it
    stays a fault from t = 0."""
    if len(t) == 0 or gravity_reading(t, z)[0] != "none":
        return
    for other, values in siblings.items():
        if len(values) == len(t) and gravity_reading(t, values)[0] != "none":
            warnings.append(
                f"{name}: gravity is on {other}, not on the selected {selector}; is the IMU mounted on its side? "
                "Select the vertical axis"
            )
            return


IMU_TYPES = ("sensor_msgs/msg/Imu", "sensor_msgs/Imu")


def expected_reading(ch: Channel) -> str | None:
    """What a channel reads at rest by its message type and frame, or None where they
    do not say: an Imu's ``linear_acceleration`` includes gravity (REP 145), so its z
    axis reads +g in the usual z-up frame and -g in a frame named ``*_ned`` (z down,
    REP 103); its x and y axes read none."""
    if ch.msgtype not in IMU_TYPES:
        return None
    path = ch.selector.replace("/", ".")
    if path.endswith(("linear_acceleration.x", "linear_acceleration.y")):
        return "none"
    if not path.endswith("linear_acceleration.z"):
        return None
    return "-g" if (ch.frame_id or "").lower().endswith("_ned") else "+g"


def gravity_decision(
    t: np.ndarray, x: np.ndarray, name: str, mode: str, warnings: list[str], expected: str | None = None
) -> str:
    """The reading to undo: ``mode`` when it states one (config, ``--gravity none``);
    else the message type's ``expected`` reading, unless the head reads about 0 (a
    publisher that took gravity out already); else the head's. A tail that disagrees is
    a warning, never a change."""
    head, head_median = gravity_reading(t, x)
    if mode == "auto" and expected in ("+g", "-g"):
        if head == "none" and abs(head_median) < GRAVITY_WINDOW:
            # The type's direction cannot be wrong, but the publisher may have taken
            # gravity out (a filter's output in an Imu message): only that is read
            # from the data, never the sign, so an inverted sensor stays a fault.
            reading = "none"
            source = f"its first {GRAVITY_HEAD_S:g} s (median {head_median:.2f} m/s^2)"
            warnings.append(
                f"{name}: an Imu's acceleration reads {expected} at rest (REP 145), but the first "
                f"{GRAVITY_HEAD_S:g} s read {head_median:.2f} m/s^2: taken as gravity-free; set "
                f"sensors.{name}_gravity to say so"
            )
        else:
            reading, source = expected, "the message type (an Imu reports gravity, REP 145) and its frame"
            if head != expected:
                warnings.append(
                    f"{name}: the message type says the axis reads {expected} at rest, but its first "
                    f"{GRAVITY_HEAD_S:g} s have a median of {head_median:.2f} m/s^2 (an inverted or faulty "
                    f"sensor); the type's reading is kept; set sensors.{name}_gravity if the mounting differs"
                )
    elif mode == "auto":
        reading, source = head, f"its first {GRAVITY_HEAD_S:g} s (median {head_median:.2f} m/s^2)"
    elif mode == "remove":
        reading, source = ("-g" if head_median < 0 else "+g"), "--gravity remove"
    else:
        reading, source = mode, f"the setting {mode}"
        if head != reading:
            warnings.append(
                f"{name}: the channel should read {reading} at rest, but its first {GRAVITY_HEAD_S:g} s have a "
                f"median of {head_median:.2f} m/s^2; check sensors.{name}_gravity or --gravity"
            )
    if reading == "+g":
        warnings.append(f"{name}: standard gravity removed, as {source} says")
    elif reading == "-g":
        warnings.append(f"{name}: the axis reads -g at rest (points down), as {source} says; sign flipped, g removed")
    tail, tail_median = gravity_reading(t, x, tail=True)
    if t[-1] - t[0] > 2 * GRAVITY_HEAD_S and tail != reading:
        warnings.append(
            f"{name}: the last {GRAVITY_HEAD_S:g} s read a median of {tail_median:.2f} m/s^2, which does not fit "
            f"{reading} at rest (a fault, or a wrong gravity setting); the decision from {source} is kept"
        )
    return reading


def _nice_rate(step: float) -> float:
    rate = 1.0 / step
    nearest = round(rate)
    return float(nearest) if nearest and abs(rate - nearest) / rate < 1e-3 else rate


MAX_GRID_FACTOR = 20
"""A uniform grid may hold at most this many times the samples (the rest are gaps)."""


def check_options(time: str, units: tuple[str, str], gravity: str | tuple[str, str]) -> tuple[str, str]:
    """Refuse an unknown time source, unit or gravity mode; the gravity mode of each channel."""
    if time not in ("auto", "header", "log"):
        raise SuspscanError(f"--time: expected header, log or a CSV column, found {time!r}")
    modes = (gravity, gravity) if isinstance(gravity, str) else (gravity[0], gravity[1])
    for mode in modes:
        if mode not in GRAVITY_MODES:
            raise SuspscanError(f"--gravity: expected auto, remove or none, found {mode!r}")
    for unit in units:
        if unit not in UNITS and unit != "auto":
            raise SuspscanError(f"--unit: expected auto, m/s^2, g or mg, found {unit!r}")
    return modes


MIN_RATE_HZ = 20.0
"""The lowest grid rate analysed: twice the wheel hop of a car (about 10 Hz), below which
no filter of the chain has a band to work in. [Hz]"""


def _grid(s: _Clean, u: _Clean, start: float, stop: float, warnings: list[str]) -> tuple[float, np.ndarray]:
    """The common grid's rate [Hz] and times [s] over the channels' overlap, at the
    faster channel's rate."""
    rate, n = grid_size((s.step, u.step), (len(s.t), len(u.t)), start, stop, warnings)
    return rate, start + np.arange(n) / rate


def grid_size(
    steps: tuple[float, float], counts: tuple[int, int], start: float, stop: float, warnings: list[str]
) -> tuple[float, int]:
    """The common grid's rate [Hz] and length over ``start``-``stop`` [s], from each
    channel's median step [s] and sample count; its times are ``start + i / rate``."""
    s_step, u_step = steps
    step = min(s_step, u_step)
    rate = _nice_rate(step)
    if rate < MIN_RATE_HZ:
        raise SuspscanError(
            f"the samples come at {rate:.3g} Hz; suspscan needs at least {MIN_RATE_HZ:g} Hz (the observer follows the "
            "wheel hop, about 10 Hz): check the time stamps, --time and --time-unit"
        )
    if abs(s_step - u_step) / step > 0.01:
        warnings.append(
            f"the channels run at {1 / s_step:.4g} Hz and {1 / u_step:.4g} Hz; both are resampled to {rate:.4g} Hz"
        )
    n = int(np.floor((stop - start) * rate + 1e-9)) + 1
    if n > max(MAX_GRID_FACTOR * max(counts), 10_000_000):
        raise SuspscanError(
            f"the time stamps span {stop - start:.6g} s at {rate:.4g} Hz but hold only {max(counts)} "
            "samples: the grid would be almost all gaps; check the time column or --time, and --time-unit"
        )
    return rate, n


RESAMPLE_BLOCK = 1 << 18
"""Grid points resampled together. [-]"""


def _resample(
    cleaned: list[_Clean], grid: np.ndarray, bridge_s: float, warnings: list[str]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Both channels interpolated onto ``grid`` [s]: the accelerations (N, 2) [m/s^2],
    the valid mask (N,) (outside gaps longer than ``bridge_s`` [s]), and the clipped and
    beyond-full-scale masks (N, 2)."""
    n = len(grid)
    accel = np.empty((n, 2))
    valid = np.ones(n, dtype=bool)
    clipped = np.zeros((n, 2), dtype=bool)
    over_range = np.zeros((n, 2), dtype=bool)
    for k, (name, c) in enumerate(zip(SENSORS, cleaned, strict=True)):
        # On the samples' own times (a log at its grid's rate, the usual case) np.interp
        # gives each sample back exactly (it returns fp where x equals xp): a copy does.
        same = len(c.t) == n and np.array_equal(c.t, grid)
        accel[:, k] = c.x if same else np.interp(grid, c.t, c.x)
        long_gap = max(GAP_FACTOR * c.step, bridge_s)
        steps = np.diff(c.t)
        # Without a long gap or a clipped or beyond-range sample in the channel, no grid
        # point needs its source samples (the usual case: 3x faster).
        gapless = not (steps > long_gap).any() and not c.clipped.any() and not c.over_range.any()
        # A block of the grid at a time: the masks' temporaries of an hour at 1 kHz
        # held 230 MB at once.
        for a in range(0 if not gapless else n, n, RESAMPLE_BLOCK):
            g = grid[a : a + RESAMPLE_BLOCK]
            # Grid points between two source samples further apart than a gap are invalid.
            right = np.clip(np.searchsorted(c.t, g, side="left"), 1, len(c.t) - 1)
            span = c.t[right] - c.t[right - 1]
            exact = np.isclose(c.t[right], g, rtol=0, atol=1e-9) | np.isclose(c.t[right - 1], g, rtol=0, atol=1e-9)
            valid[a : a + RESAMPLE_BLOCK] &= ~((span > long_gap) & ~exact)
            clipped[a : a + RESAMPLE_BLOCK, k] = c.clipped[right] | c.clipped[right - 1]
            over_range[a : a + RESAMPLE_BLOCK, k] = c.over_range[right] | c.over_range[right - 1]
        bridged = np.flatnonzero((steps > GAP_FACTOR * c.step) & (steps <= long_gap))
        if bridged.size:
            warnings.append(
                f"{name}: {bridged.size} short gaps (up to {bridge_s * 1e3:.0f} ms, the first at "
                f"{c.t[bridged[0]]:.3f} s) bridged by a straight line; the observer carries on across them"
            )
        gaps = np.flatnonzero(steps > long_gap)
        if gaps.size:
            lost = float(np.sum(steps[gaps]))
            warnings.append(
                f"{name}: {gaps.size} gaps in the data ({lost:.3f} s in all, the first at {c.t[gaps[0]]:.3f} s); "
                "the analysis splits at them"
            )
    return accel, valid, clipped, over_range


def condition(
    sprung: Channel,
    unsprung: Channel,
    first_ns: int,
    time: str = "auto",
    units: tuple[str, str] = ("auto", "auto"),
    gravity: str | tuple[str, str] = "auto",
    ranges: tuple[float, float] | None = None,
    axes: dict[str, tuple[Channel, Channel]] | None = None,
    bridge_s: float = 0.0,
) -> Signals:
    """Condition two channels into :class:`Signals`.

    Parameters
    ----------
    sprung, unsprung : Channel
        The recorded channels.
    first_ns : int
        Log time of the log's first message, the zero of the grid. [ns]
    time : "auto", "header" or "log"
        Time source; auto takes header stamps where the messages have them.
    units : (str, str)
        Unit of each channel: ``m/s^2``, ``g`` or ``mg``, or ``auto``, the unit the log
        gives (MDF), else m/s^2.
    gravity : str or (str, str)
        Per channel (or one for both): ``auto`` removes g where the median of the
        channel's first 2 s lies within 0.35 g (3.4 m/s^2) of +-g; ``remove`` removes
        it anyway; ``+g``, ``-g`` and ``none`` state the reading (from a config).
    ranges : (float, float), optional
        Sensor full-scale ranges, for clipping. [m/s^2]
    axes : dict, optional
        Per sensor, the x and y channels of an Imu whose z axis is the sensor: its
        vertical is then read along gravity (:func:`vertical_along_gravity`).
    bridge_s : float
        Gaps up to this long are bridged by the straight line between their ends, so
        that the observer carries on across them; longer ones split the analysis. [s]
    """
    modes = check_options(time, units, gravity)
    warnings: list[str] = []
    removed: dict[str, str] = {}
    cleaned = []
    sources = set()
    for k, (name, ch) in enumerate(zip(SENSORS, (sprung, unsprung), strict=True)):
        t, source = _times(ch, time, first_ns, name, warnings)
        sources.add(source)
        scale = None if ranges is None else ranges[k]
        cleaned.append(_clean(ch, name, t, units[k], modes[k], scale, warnings, removed, (axes or {}).get(name)))
    s, u = cleaned
    start, stop = max(s.t[0], u.t[0]), min(s.t[-1], u.t[-1])
    if stop <= start:
        raise SuspscanError(
            f"{sprung.selector} ({s.t[0]:.3f}-{s.t[-1]:.3f} s) and {unsprung.selector} "
            f"({u.t[0]:.3f}-{u.t[-1]:.3f} s) do not overlap in time; check the channels and --time"
        )
    rate, grid = _grid(s, u, start, stop, warnings)
    accel, valid, clipped, over_range = _resample(cleaned, grid, bridge_s, warnings)
    accel[~valid] = np.nan
    return Signals(
        time_s=grid,
        accel=accel,
        valid=valid,
        clipped=clipped & valid[:, None],
        over_range=over_range & valid[:, None],
        sample_rate=rate,
        segments=_segments(valid),
        channels={"sprung": sprung.selector, "unsprung": unsprung.selector},
        warnings=warnings,
        time_source="/".join(sorted(sources)),
        gravity_removed=removed,
        quanta=(s.quantum, u.quantum),
    )


SATURATION_MIN_S = 0.005
"""A clipped run this long or longer (at least 2 samples) is motion beyond the sensor's
range; a single clipped sample is an impulse (a spike) the low-pass takes out. [s]"""


def saturated(signals: Signals) -> np.ndarray:
    """True (N,) in every run of clipped samples, on either channel, of at least
    ``SATURATION_MIN_S``: there the residuals, which use both channels, are not judged."""
    if not signals.clipped.any():  # the usual case
        return np.zeros(len(signals.clipped), dtype=bool)
    clipped = signals.clipped.any(axis=1)
    edges = np.diff(np.concatenate([[0], clipped.astype(np.int8), [0]]))
    a, b = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    shortest = max(2, int(np.ceil(SATURATION_MIN_S * signals.sample_rate - 1e-9)))
    keep = b - a >= shortest
    return runs_mask(len(clipped), a[keep], b[keep])


def runs_mask(n: int, starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
    """True (n,) on every run [starts[i], stops[i]), without a loop over the runs (a
    coarsely quantised log has many short ones): +1 at each start, -1 at each stop, summed."""
    marks = np.zeros(n + 1, dtype=np.int64)
    np.add.at(marks, starts, 1)
    np.add.at(marks, stops, -1)
    return np.cumsum(marks[:-1]) > 0


def _segments(valid: np.ndarray) -> list[tuple[int, int]]:
    edges = np.diff(np.concatenate([[0], valid.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True))
