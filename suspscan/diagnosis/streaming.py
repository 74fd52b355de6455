"""Conditioning in pieces: a log's two channels onto the grid of
:func:`~suspscan.diagnosis.conditioning.condition`, a block of the grid at a time, in
memory bounded by the pieces, not by the log.

The whole-log conditioning reads every sample before it decides anything: the time base
(how many header stamps are zero, the median offset of the header clock), each channel's
median step (the grid rate and the gap threshold), its quantum (the clip level and
``Signals.quanta``), gravity from its first and last 2 s. These are all statistics that
can be gathered exactly in one pass over the pieces (counts, first and last values,
tables of distinct values with their counts, the head and the tail), so the streamed
conditioning reads the log twice:

- **the survey**, which gathers them, for each candidate time base of each channel;
- **the pass**, which conditions each piece with them: every step after the survey is
  pointwise (units, the mount tilt, gravity, clipping) or needs one sample either side
  (``np.interp`` and the gap and clip masks), so a block of the grid is exactly the same
  block of the whole-log result.

A third read happens only where a quantum cannot be decided from the survey's tables
(a channel with very many distinct steps whose smallest step is still coarse).

A log that cannot be conditioned exactly this way raises :class:`NotStreamableError`, with
the reason; the caller reads it whole. So far that is a channel whose stamps go
backwards (the whole-log conditioning sorts it), a header clock more than 60 s off the
log clock on a channel the survey did not prepare for, pieces in which an Imu's axes
differ in length, and a table of distinct steps beyond :data:`TABLE_CAP` entries.

Design and the state each later stage will carry: ``docs/site/streaming.md``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from itertools import chain
from typing import Protocol

import numpy as np
import scipy.signal

from suspscan.config.vehicle import STANDARD_GRAVITY
from suspscan.datatypes import SENSORS, Channel
from suspscan.diagnosis.conditioning import (
    BEYOND_FULL_SCALE,
    GAP_FACTOR,
    GRAVITY_HEAD_S,
    QUANTUM_DIVISORS,
    QUANTUM_MIN_STEPS,
    QUANTUM_ROUNDING,
    QUANTUM_SHARE,
    UNITS,
    Signals,
    _check_options,
    _gravity_decision,
    _log_unit,
    clip_level,
    expected_reading,
    gravity_axis_warning,
    grid_size,
    mount_tilt,
)
from suspscan.diagnosis.features import FeaturePipeline
from suspscan.errors import SuspscanError
from suspscan.model.observer import RUN_BLOCK, DiscreteRun, FaultIsolationObserver, discretize, start_from_data

TABLE_CAP = 1 << 20
"""Distinct values a survey table may hold (16 MB): the steps between stamps, the header
clock's offsets. Beyond it the log is not streamed. [-]"""
SMALLEST_KEPT = 1 << 16
"""Distinct step magnitudes kept, the smallest, once a channel's table of steps is full:
enough to find its smallest step above the float rounding at the end. [-]"""
GRID_BLOCK = 1 << 16
"""Grid samples conditioned together. [-]"""


class NotStreamableError(SuspscanError):
    """The log cannot be conditioned exactly in pieces; the message says why."""


class PieceSource(Protocol):
    """A log read piece by piece: each channel's metadata (``Channel`` with empty
    arrays) and, on every call of ``pieces``, the channels' arrays in slices, in file
    order, whose concatenation is the whole read."""

    channels: dict[str, Channel]

    def pieces(self) -> Iterator[dict[str, Channel]]: ...


@dataclass(frozen=True)
class SignalsPiece:
    """A block of the grid of :class:`~suspscan.diagnosis.conditioning.Signals`:
    ``start`` is its first grid index; the arrays are those of ``Signals`` from there."""

    start: int
    time_s: np.ndarray
    accel: np.ndarray
    valid: np.ndarray
    clipped: np.ndarray
    over_range: np.ndarray


class _Counts:
    """A table of distinct values with their counts, merged piece by piece."""

    def __init__(self, what: str) -> None:
        self.what = what
        self.values: np.ndarray | None = None  # of the values' own dtype (int64 ns stay exact)
        self.counts = np.empty(0, dtype=np.int64)

    def add(self, x: np.ndarray) -> None:
        if not len(x):
            return
        values, counts = np.unique(x, return_counts=True)
        if self.values is not None:
            values, inverse = np.unique(np.concatenate([self.values, values]), return_inverse=True)
            counts = np.bincount(inverse, np.concatenate([self.counts, counts])).astype(np.int64)
        if len(values) > TABLE_CAP:
            raise NotStreamableError(f"more than {TABLE_CAP} distinct {self.what}")
        self.values, self.counts = values, counts

    @property
    def total(self) -> int:
        return int(self.counts.sum())

    def median(self) -> float:
        """``np.median`` of every value added, from the same one or two middle values."""
        n = self.total
        assert self.values is not None and n
        ends = np.cumsum(self.counts)
        middle = [(n - 1) // 2, n // 2]  # the middle element, or the two of an even count
        picked = self.values[np.searchsorted(ends, middle, side="right")]
        return float(np.median(picked[:1] if n % 2 else picked))


class _Steps:
    """What :func:`~suspscan.diagnosis.conditioning.quantum` reads of a channel's
    samples, gathered piece by piece: the largest magnitude, and the magnitudes of the
    steps between samples with their counts, above the float rounding of the largest
    magnitude so far (it only grows, so a step at or below it stays out)."""

    def __init__(self) -> None:
        self.high = -np.inf  # max(x) and -min(x)
        self.last: float | None = None
        self.values = np.empty(0)
        self.counts = np.empty(0, dtype=np.int64)
        self.full = False  # the table overflowed: values holds the smallest only
        self.above = 0  # steps beyond the rounding at their arrival, not counted out since
        self.lost = False  # values ran empty while full: the smallest step is unknown
        self.n = 0
        self.misses: np.ndarray | None = None  # per divisor, from a third read

    def tolerance(self) -> float:
        return QUANTUM_ROUNDING * self.high

    def add(self, x: np.ndarray) -> None:
        if not len(x):
            return
        self.n += len(x)
        self.high = max(self.high, float(np.max(x)), -float(np.min(x)))
        steps = np.abs(np.diff(x if self.last is None else np.concatenate([[self.last], x])))
        self.last = float(x[-1])
        tol = self.tolerance()
        steps = steps[steps > tol]
        self.above += len(steps)
        values, counts = np.unique(steps, return_counts=True)
        merged, inverse = np.unique(np.concatenate([self.values, values]), return_inverse=True)
        counts = np.bincount(inverse, np.concatenate([self.counts, counts])).astype(np.int64)
        out = merged <= tol  # a rounding that grew since: those steps no longer count
        self.above -= int(counts[out].sum())
        merged, counts = merged[~out], counts[~out]
        if len(merged) > SMALLEST_KEPT:
            self.full = True
        if self.full:
            merged, counts = merged[:SMALLEST_KEPT], counts[:SMALLEST_KEPT]
            if not len(merged) and self.above:
                self.lost = True
        self.values, self.counts = merged, counts

    def decided(self) -> tuple[bool, float | None, float]:
        """Whether the tables decide the quantum, the quantum if so, and the smallest
        step beyond the rounding (for the third read otherwise)."""
        if self.n < 2 or self.above < QUANTUM_MIN_STEPS:
            return True, None, np.inf
        if self.lost:
            raise NotStreamableError("a channel's smallest step was not kept")
        smallest, tol = float(self.values[0]), self.tolerance()
        if not self.full:
            return True, _quantum_of(self.values, self.counts, smallest, tol), smallest
        if smallest <= 1e3 * tol:  # quantum() gives up at its first divisor
            return True, None, smallest
        return False, None, smallest


def _misses(steps: np.ndarray, counts: np.ndarray, q: float, tol: float) -> int:
    whole = np.abs(steps - np.round(steps / q) * q) <= tol * (1 + steps / q)
    return int(counts[~whole].sum())


def _quantum_of(steps: np.ndarray, counts: np.ndarray, smallest: float, tol: float) -> float | None:
    """:func:`~suspscan.diagnosis.conditioning.quantum`'s decision on a table of steps."""
    total = int(counts.sum())
    for divisor in range(1, QUANTUM_DIVISORS + 1):
        q = smallest / divisor
        if q <= 1e3 * tol:
            return None
        if (total - _misses(steps, counts, q, tol)) / total >= QUANTUM_SHARE:
            return q
    return None


@dataclass(frozen=True)
class _Spec:
    """One sensor's channel and how the whole-log conditioning would treat it."""

    name: str  # sprung or unsprung
    channel: Channel  # metadata
    xy: tuple[str, str] | None  # an Imu's x and y selectors, for the mount tilt
    scale: float  # to m/s^2
    mode: str  # gravity mode
    full_scale: float | None
    unit_warnings: tuple[str, ...]
    use_header: bool

    def arrays(self, piece: dict[str, Channel]) -> tuple[Channel, np.ndarray, list[np.ndarray]]:
        ch = piece[self.channel.selector]
        z = np.asarray(ch.values, dtype=float) * self.scale
        xy = [np.asarray(piece[a].values, dtype=float) * self.scale for a in self.xy or ()]
        if any(len(a) != len(z) for a in xy):
            raise NotStreamableError(f"{self.channel.selector}: its Imu's axes come in pieces of different lengths")
        return ch, z, xy


def _times(base: str, ch: Channel, first_ns: int, origin: tuple[int, int]) -> np.ndarray:
    """A piece's times on ``base`` [s], as :func:`conditioning._times` computes them."""
    if base == "log":
        return (ch.log_ns - first_ns) / 1e9
    if base == "header":
        return (ch.header_ns - first_ns) / 1e9
    log0, header0 = origin  # aligned: the header's spacing from the log time of the first message
    return (ch.header_ns - header0) / 1e9 + (log0 - first_ns) / 1e9


class _Head:
    """The samples of a channel within ``GRAVITY_HEAD_S`` of its first one, gathered
    piece by piece (the stamps never go backwards here)."""

    def __init__(self) -> None:
        self.parts: list[tuple[np.ndarray, ...]] = []
        self.done = False

    def add(self, t: np.ndarray, *arrays: np.ndarray) -> None:
        if self.done or not len(t):
            return
        t0 = self.parts[0][0][0] if self.parts else t[0]
        inside = t <= t0 + GRAVITY_HEAD_S
        self.parts.append((t[inside], *(a[inside] for a in arrays)))
        self.done = not inside.all()

    def arrays(self) -> tuple[np.ndarray, ...]:
        return tuple(np.concatenate(column) for column in zip(*self.parts, strict=True))


class _Tail:
    """The samples within ``GRAVITY_HEAD_S`` of the last one so far."""

    def __init__(self) -> None:
        self.parts: list[tuple[np.ndarray, np.ndarray]] = []

    def add(self, t: np.ndarray, x: np.ndarray) -> None:
        if not len(t):
            return
        self.parts.append((t, x))
        while len(self.parts) > 1 and self.parts[1][0][0] < t[-1] - GRAVITY_HEAD_S:
            self.parts.pop(0)  # a later piece starts before the tail: this one is out

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        t = np.concatenate([p[0] for p in self.parts])
        x = np.concatenate([p[1] for p in self.parts])
        inside = t >= t[-1] - GRAVITY_HEAD_S
        return t[inside], x[inside]


class _Clean:
    """A channel's samples cleaned as :func:`conditioning._clean` cleans them, piece
    by piece: the vertical along gravity, non-finite samples dropped, repeated stamps
    dropped (the first kept). Refuses stamps that go backwards."""

    def __init__(self) -> None:
        self.last_raw: float | None = None
        self.last: float | None = None
        self.dropped = 0
        self.duplicates = 0

    def add(self, t: np.ndarray, x: np.ndarray, selector: str) -> tuple[np.ndarray, np.ndarray]:
        if not len(t):
            return t, x
        raw = t if self.last_raw is None else np.concatenate([[self.last_raw], t])
        if (np.diff(raw) < 0).any():
            raise NotStreamableError(f"{selector}: time stamps go backwards (the whole-log conditioning sorts them)")
        self.last_raw = float(t[-1])
        ok = np.isfinite(x)
        self.dropped += len(x) - int(np.count_nonzero(ok))
        t, x = t[ok], x[ok]
        if not len(t):
            return t, x
        if self.last is None:
            keep = np.concatenate([[True], np.diff(t) > 0])
        else:
            keep = np.diff(np.concatenate([[self.last], t])) > 0
        self.duplicates += len(t) - int(np.count_nonzero(keep))
        self.last = float(t[-1])
        return t[keep], x[keep]


def _gravity_transform(reading: str, x: np.ndarray) -> np.ndarray:
    if reading == "-g":
        return -x - STANDARD_GRAVITY
    if reading == "+g":
        return x - STANDARD_GRAVITY
    return x


class _Vertical:
    """The raw pieces of a channel on one time base to its vertical acceleration: the
    raw head is held until the mount tilt is known, then every piece goes through."""

    def __init__(self, spec: _Spec, base: str, first_ns: int) -> None:
        self.spec, self.base, self.first_ns = spec, base, first_ns
        self.origin: tuple[int, int] | None = None
        self.head = _Head()
        self.held: list[tuple[np.ndarray, np.ndarray, list[np.ndarray]]] = []
        self.tilt: np.ndarray | None = None
        self.warnings: list[str] = []  # the axis and the tilt warnings
        self.count = 0

    def add(self, piece: dict[str, Channel]) -> list[tuple[np.ndarray, np.ndarray]]:
        ch, z, xy = self.spec.arrays(piece)
        if not len(z):
            return []
        if self.origin is None:
            self.origin = (int(ch.log_ns[0]), int(ch.header_ns[0]) if ch.header_ns is not None else 0)
        t = _times(self.base, ch, self.first_ns, self.origin)
        self.count += len(t)
        if self.spec.xy is None:
            return [(t, z)]
        if self.head.done:
            return [(t, self._project(z, xy))]
        self.head.add(t, z, *xy)
        self.held.append((t, z, xy))
        return self._release() if self.head.done else []

    def finish(self) -> list[tuple[np.ndarray, np.ndarray]]:
        return self._release() if self.held else []

    def _release(self) -> list[tuple[np.ndarray, np.ndarray]]:
        t, z, x, y = self.head.arrays()
        if len(t):
            gravity_axis_warning(t, z, self.spec.channel.selector, dict(zip(self.spec.xy, (x, y), strict=True)),
                                 self.spec.name, self.warnings)  # fmt: skip
            self.tilt = mount_tilt(t, z, x, y, self.spec.name, self.warnings)
        self.head.done = True
        released = [(t, self._project(z, xy)) for t, z, xy in self.held]
        self.held = []
        return released

    def _project(self, z: np.ndarray, xy: list[np.ndarray]) -> np.ndarray:
        u = self.tilt
        return z if u is None else xy[0] * u[0] + xy[1] * u[1] + z * u[2]


class _Survey:
    """What the whole-log conditioning reads of one channel on one time base."""

    def __init__(self, spec: _Spec, base: str, first_ns: int) -> None:
        self.spec, self.base = spec, base
        self.vertical = _Vertical(spec, base, first_ns)
        self.clean = _Clean()
        self.count = 0
        self.first_t: float | None = None
        self.last_t: float | None = None
        self.last_clean: float | None = None
        self.steps_t = _Counts("steps between time stamps")
        self.raw = _Steps()  # the quantum before gravity (the clip level)
        self.removed = _Steps()  # after gravity (Signals.quanta)
        self.head = _Head()
        self.tail = _Tail()
        self.reading: str | None = None
        self.waiting: list[np.ndarray] = []  # cleaned x before the reading is known

    def add(self, piece: dict[str, Channel]) -> None:
        for t, x in self.vertical.add(piece):
            self._cleaned(*self.clean.add(t, x, self.spec.channel.selector))

    def finish(self) -> None:
        for t, x in self.vertical.finish():
            self._cleaned(*self.clean.add(t, x, self.spec.channel.selector))
        if self.reading is None and self.head.parts:
            self._decide()

    def _cleaned(self, t: np.ndarray, x: np.ndarray) -> None:
        if not len(t):
            return
        if self.first_t is None:
            self.first_t = float(t[0])
        self.steps_t.add(np.diff(t if self.last_clean is None else np.concatenate([[self.last_clean], t])))
        self.last_clean = self.last_t = float(t[-1])
        self.count += len(t)
        self.raw.add(x)
        self.tail.add(t, x)
        if self.reading is not None:
            self.removed.add(_gravity_transform(self.reading, x))
            return
        self.head.add(t, x)
        self.waiting.append(x)
        if self.head.done:
            self._decide()

    def _decide(self) -> None:
        t, x = self.head.arrays()
        self.reading = _gravity_decision(t, x, self.spec.name, self.spec.mode, [], expected_reading(self.spec.channel))
        for x in self.waiting:
            self.removed.add(_gravity_transform(self.reading, x))
        self.waiting = []


def _run_surveys(source: PieceSource, surveys: list[_Survey], offsets: dict[str, _Counts]) -> dict[str, int]:
    """One read of the source through the surveys; the header stamps' offset tables
    filled on the way; the count of nonzero header stamps per selector."""
    nonzero = dict.fromkeys(offsets, 0)
    for piece in source.pieces():
        for sel, table in offsets.items():
            ch = piece[sel]
            if ch.header_ns is not None and len(ch.header_ns):
                nonzero[sel] += int(np.count_nonzero(ch.header_ns))
                table.add(ch.header_ns - ch.log_ns)
        for s in surveys:
            s.add(piece)
    for s in surveys:
        s.finish()
    return nonzero


@dataclass
class _Plan:
    """A channel's constants from the survey, for the pass."""

    spec: _Spec
    base: str
    reading: str
    clip: float | None  # the clip level [m/s^2], None without a range
    step: float  # median step [s]
    quantum: float | None
    first_t: float
    last_t: float
    count: int
    warnings: list[str]  # up to and including the gravity decision, but for the clip count
    clip_at: int  # where in ``warnings`` the clip warning goes


class _Pass:
    """One channel through the pass: cleaned pieces with their clip and range masks,
    and the steps that make gaps."""

    def __init__(self, plan: _Plan, first_ns: int, bridge_s: float) -> None:
        self.plan = plan
        self.vertical = _Vertical(plan.spec, plan.base, first_ns)
        self.clean = _Clean()
        self.long_gap = max(GAP_FACTOR * plan.step, bridge_s)
        self.last: float | None = None
        self.clipped = 0
        self.bridged: list[float] = []  # the first bridged gap's start [s], and how many
        self.bridged_count = 0
        self.gaps: list[float] = []  # the gaps' lengths [s]
        self.first_gap: float | None = None
        self.done = False
        self.t = np.empty(0)  # the cleaned samples not yet behind the grid
        self.x = np.empty(0)
        self.c = np.empty(0, dtype=bool)
        self.o = np.empty(0, dtype=bool)

    def add(self, piece: dict[str, Channel] | None) -> None:
        released = self.vertical.add(piece) if piece is not None else self.vertical.finish()
        for t, x in released:
            t, x = self.clean.add(t, x, self.plan.spec.channel.selector)
            if len(t):
                self._cleaned(t, x)
        self.done = piece is None

    def _cleaned(self, t: np.ndarray, x: np.ndarray) -> None:
        plan = self.plan
        steps = np.diff(t if self.last is None else np.concatenate([[self.last], t]))
        starts = t[:-1] if self.last is None else np.concatenate([[self.last], t[:-1]])
        self.last = float(t[-1])
        gap = steps > self.long_gap
        if gap.any():
            if self.first_gap is None:
                self.first_gap = float(starts[gap][0])
            self.gaps.extend(steps[gap].tolist())
        bridged = (steps > GAP_FACTOR * plan.step) & ~gap
        if bridged.any():
            if not self.bridged:
                self.bridged.append(float(starts[bridged][0]))
            self.bridged_count += int(np.count_nonzero(bridged))
        clipped = np.zeros(len(x), dtype=bool)
        over = clipped
        if plan.spec.full_scale is not None:
            magnitude = np.abs(x)
            clipped = magnitude >= plan.clip
            over = magnitude > BEYOND_FULL_SCALE * plan.spec.full_scale
            self.clipped += int(np.count_nonzero(clipped))
        x = _gravity_transform(plan.reading, x)
        self.t, self.x = np.concatenate([self.t, t]), np.concatenate([self.x, x])
        self.c, self.o = np.concatenate([self.c, clipped]), np.concatenate([self.o, over])

    def reach(self) -> float:
        """The latest grid time this channel can serve now [s]."""
        return np.inf if self.done else (float(self.t[-1]) if len(self.t) else -np.inf)

    def resample(self, g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``g`` [s] (within what this channel reached): the values, and the valid, clipped and
        beyond-range masks, as :func:`conditioning._resample` gives them; the samples
        before the last one under g's end are let go."""
        t = self.t
        x = np.interp(g, t, self.x)
        right = np.clip(np.searchsorted(t, g, side="left"), 1, len(t) - 1)
        span = t[right] - t[right - 1]
        exact = np.isclose(t[right], g, rtol=0, atol=1e-9) | np.isclose(t[right - 1], g, rtol=0, atol=1e-9)
        valid = ~((span > self.long_gap) & ~exact)
        clipped = self.c[right] | self.c[right - 1]
        over = self.o[right] | self.o[right - 1]
        keep = max(int(np.searchsorted(t, g[-1], side="left")) - 1, 0)  # the next grid point's left neighbour
        self.t, self.x, self.c, self.o = t[keep:], self.x[keep:], self.c[keep:], self.o[keep:]
        return x, valid, clipped, over

    def warnings(self) -> list[str]:
        plan, name = self.plan, self.plan.spec.name
        head = list(plan.warnings)
        if self.clipped:
            head.insert(
                plan.clip_at,
                f"{name}: {self.clipped} samples ({self.clipped / plan.count:.1%}) at the sensor range "
                f"+-{plan.spec.full_scale:g} m/s^2 (clipped)",
            )
        return head

    def gap_warnings(self, bridge_s: float) -> list[str]:
        name, out = self.plan.spec.name, []
        if self.bridged:
            out.append(
                f"{name}: {self.bridged_count} short gaps (up to {bridge_s * 1e3:.0f} ms, the first at "
                f"{self.bridged[0]:.3f} s) bridged by a straight line; the observer carries on across them"
            )
        if self.gaps:
            lost = float(np.sum(np.array(self.gaps)))
            out.append(
                f"{name}: {len(self.gaps)} gaps in the data ({lost:.3f} s in all, the first at "
                f"{self.first_gap:.3f} s); the analysis splits at them"
            )
        return out


class StreamedConditioning:
    """:func:`~suspscan.diagnosis.conditioning.condition` of ``source``'s channels
    ``sprung`` and ``unsprung``, a block of the grid at a time.

    The constructor runs the survey (one read of the source, two where a channel's
    header clock is more than 60 s off, three where a quantum needs it) and raises what
    ``condition`` raises for the same channels (:class:`SuspscanError`), or
    :class:`NotStreamableError`. Then the grid is known (``sample_rate``, ``start_s``,
    ``n``, ``quanta``...), and :meth:`pieces` conditions the log in blocks; once it is
    exhausted, ``segments`` and ``warnings`` are those of ``condition``.

    ``axes`` gives, per sensor, the selectors of an Imu's x and y axes (in the source),
    for the mount tilt. The other arguments are ``condition``'s.
    """

    def __init__(
        self,
        source: PieceSource,
        sprung: str,
        unsprung: str,
        first_ns: int,
        time: str = "auto",
        units: tuple[str, str] = ("auto", "auto"),
        gravity: str | tuple[str, str] = "auto",
        ranges: tuple[float, float] | None = None,
        axes: dict[str, tuple[str, str]] | None = None,
        bridge_s: float = 0.0,
    ) -> None:
        modes = _check_options(time, units, gravity)
        self.source, self.first_ns, self.bridge_s = source, first_ns, bridge_s
        specs = []
        for k, (name, sel) in enumerate(zip(SENSORS, (sprung, unsprung), strict=True)):
            ch = source.channels[sel]
            unit_warnings: list[str] = []
            unit = _log_unit(ch, name, unit_warnings) if units[k] == "auto" else units[k]
            use_header = time == "header" or (time == "auto" and ch.header_ns is not None)
            if use_header and ch.header_ns is None:
                raise SuspscanError(f"--time header: {ch.selector} ({ch.msgtype}) has no header stamp; use --time log")
            specs.append(_Spec(name, ch, (axes or {}).get(name), UNITS[unit], modes[k],
                               None if ranges is None else ranges[k], tuple(unit_warnings), use_header))  # fmt: skip
        self.plans = self._survey(specs)
        s, u = self.plans
        self.start_s, stop = max(s.first_t, u.first_t), min(s.last_t, u.last_t)
        if stop <= self.start_s:
            raise SuspscanError(
                f"{sprung} ({s.first_t:.3f}-{s.last_t:.3f} s) and {unsprung} "
                f"({u.first_t:.3f}-{u.last_t:.3f} s) do not overlap in time; check the channels and --time"
            )
        self.grid_warnings: list[str] = []
        steps, counts = (s.step, u.step), (s.count, u.count)
        self.sample_rate, self.n = grid_size(steps, counts, self.start_s, stop, self.grid_warnings)
        self.channels = {"sprung": sprung, "unsprung": unsprung}
        self.time_source = "/".join(sorted({"log" if p.base == "log" else "header" for p in self.plans}))
        self.gravity_removed = {p.spec.name: {"-g": "flipped", "+g": "removed"}[p.reading]
                                for p in self.plans if p.reading in ("+g", "-g")}  # fmt: skip
        self.quanta = (s.quantum, u.quantum)
        self.segments: list[tuple[int, int]] | None = None
        self.warnings: list[str] | None = None

    def _survey(self, specs: list[_Spec]) -> list[_Plan]:
        offsets = {sp.channel.selector: _Counts("offsets of the header clock") for sp in specs if sp.use_header}
        surveys = {(sp.name, base): _Survey(sp, base, self.first_ns)
                   for sp in specs for base in (("header", "log") if sp.use_header else ("log",))}  # fmt: skip
        nonzero = _run_surveys(self.source, list(surveys.values()), offsets)
        chosen, time_warnings = {}, {}
        for sp in specs:
            warnings: list[str] = []
            base = "log"
            if sp.use_header:
                sel = sp.channel.selector
                total = surveys[(sp.name, "log")].vertical.count
                if nonzero[sel] < total // 2:
                    warnings.append(f"{sp.name}: header stamps are mostly zero; the log times are used instead")
                else:
                    offset = offsets[sel].median() / 1e9
                    base = "header"
                    if abs(offset) > 60:
                        # Another clock (time since boot, say): keep the header's spacing, start at the log time.
                        warnings.append(
                            f"{sp.name}: header stamps are {offset:.0f} s off the log clock; aligned to the log time"
                        )
                        base = "aligned"
            chosen[sp.name], time_warnings[sp.name] = base, warnings
        aligned = [_Survey(sp, "aligned", self.first_ns) for sp in specs if chosen[sp.name] == "aligned"]
        if aligned:
            _run_surveys(self.source, aligned, {})
            surveys |= {(a.spec.name, "aligned"): a for a in aligned}
        picked = [surveys[(sp.name, chosen[sp.name])] for sp in specs]
        undecided = [s for s in picked for steps in (s.raw, s.removed) if not steps.decided()[0]]
        if undecided:
            self._third_read(picked)
        return [self._plan(s, time_warnings[s.spec.name]) for s in picked]

    def _third_read(self, surveys: list[_Survey]) -> None:
        """The quanta the tables did not decide: every step counted against each candidate."""
        todo = [(s, steps) for s in surveys for steps in (s.raw, s.removed) if not steps.decided()[0]]
        misses = {id(steps): np.zeros(QUANTUM_DIVISORS, dtype=np.int64) for _, steps in todo}
        runs = {id(steps): (_Vertical(s.spec, s.base, self.first_ns), _Clean(), [None]) for s, steps in todo}
        for piece in chain(self.source.pieces(), [None]):
            for s, steps in todo:
                vertical, clean, last = runs[id(steps)]
                for t, x in vertical.add(piece) if piece is not None else vertical.finish():
                    _, x = clean.add(t, x, s.spec.channel.selector)
                    if steps is s.removed:
                        x = _gravity_transform(s.reading or "none", x)
                    if not len(x):
                        continue
                    d = np.abs(np.diff(x if last[0] is None else np.concatenate([[last[0]], x])))
                    last[0] = float(x[-1])
                    tol = steps.tolerance()
                    d = d[d > tol]
                    smallest = float(steps.values[0])
                    for j in range(QUANTUM_DIVISORS):
                        misses[id(steps)][j] += _misses(d, np.ones(len(d), dtype=np.int64), smallest / (j + 1), tol)
        for _, steps in todo:
            steps.misses = misses[id(steps)]

    def _plan(self, s: _Survey, time_warnings: list[str]) -> _Plan:
        sp, clean = s.spec, s.clean
        finite = s.vertical.count - clean.dropped
        if finite < 2:
            raise SuspscanError(f"{sp.channel.selector}: fewer than two usable samples for the {sp.name} sensor")
        if s.count < 2:
            raise SuspscanError(f"{sp.channel.selector}: fewer than two distinct time stamps for the {sp.name} sensor")
        warnings = [*time_warnings, *sp.unit_warnings, *s.vertical.warnings]
        if clean.dropped:
            warnings.append(f"{sp.name}: {clean.dropped} samples are NaN or infinite and are dropped")
        if clean.duplicates:
            warnings.append(f"{sp.name}: {clean.duplicates} duplicate time stamps; the later samples are dropped")
        clip_at = len(warnings)
        head_t, head_x = s.head.arrays()
        tail_t, tail_x = s.tail.arrays()
        later = tail_t > head_t[-1]
        t, x = np.concatenate([head_t, tail_t[later]]), np.concatenate([head_x, tail_x[later]])
        reading = _gravity_decision(t, x, sp.name, sp.mode, warnings, expected_reading(sp.channel))
        assert reading == s.reading
        clip = None if sp.full_scale is None else clip_level(sp.full_scale, _quantum(s.raw))
        return _Plan(sp, s.vertical.base, reading, clip, s.steps_t.median(), _quantum(s.removed), float(s.first_t),
                     float(s.last_t), s.count, warnings, clip_at)  # fmt: skip

    def pieces(self) -> Iterator[SignalsPiece]:
        """The conditioned grid, a block at a time (the second read of the source)."""
        passes = [_Pass(p, self.first_ns, self.bridge_s) for p in self.plans]
        segments: list[tuple[int, int]] = []
        open_at: int | None = None
        i = 0
        for piece in chain(self.source.pieces(), [None]):
            for p in passes:
                p.add(piece)
            reach = min(p.reach() for p in passes)
            if reach == -np.inf:
                continue  # a channel has no sample yet
            # The grid points every channel can serve: g_i = start + i / rate <= reach.
            last = self.n - 1
            if reach < np.inf:
                last = min(last, int(np.floor((reach - self.start_s) * self.sample_rate)))
            while i <= last:
                j = min(i + GRID_BLOCK, last + 1)
                g = self.start_s + np.arange(i, j) / self.sample_rate
                while j > i and g[-1] > reach:  # floor rounding: the last point may lie beyond
                    j, g = j - 1, g[:-1]
                if j == i:
                    break
                block = self._block(i, g, passes)
                segments, open_at = _extend_segments(segments, open_at, i, block.valid)
                yield block
                i = j
        if open_at is not None:
            segments.append((open_at, self.n))
        self.segments = segments
        self.warnings = [w for p in passes for w in p.warnings()] + self.grid_warnings
        self.warnings += [w for p in passes for w in p.gap_warnings(self.bridge_s)]

    def _block(self, i: int, g: np.ndarray, passes: list[_Pass]) -> SignalsPiece:
        accel = np.empty((len(g), 2))
        valid = np.ones(len(g), dtype=bool)
        clipped = np.zeros((len(g), 2), dtype=bool)
        over = np.zeros((len(g), 2), dtype=bool)
        for k, p in enumerate(passes):
            accel[:, k], ok, clipped[:, k], over[:, k] = p.resample(g)
            valid &= ok
        accel[~valid] = np.nan
        return SignalsPiece(i, g, accel, valid, clipped & valid[:, None], over & valid[:, None])

    def header(self) -> Signals:
        """The :class:`Signals` of the whole log without its arrays (empty), once
        :meth:`pieces` has run to its end."""
        if self.segments is None or self.warnings is None:
            raise RuntimeError("StreamedConditioning.header() before pieces() ran to its end")
        empty = np.empty(0)
        return Signals(empty, np.empty((0, 2)), empty.astype(bool), np.empty((0, 2), dtype=bool), self.sample_rate,
                       self.segments, self.channels, self.warnings, self.time_source, self.gravity_removed,
                       np.empty((0, 2), dtype=bool), self.quanta)  # fmt: skip


def _quantum(steps: _Steps) -> float | None:
    done, q, smallest = steps.decided()
    if done:
        return q
    misses = steps.misses
    total = steps.above
    tol = steps.tolerance()
    for divisor in range(1, QUANTUM_DIVISORS + 1):
        q = smallest / divisor
        if q <= 1e3 * tol:
            return None
        if (total - int(misses[divisor - 1])) / total >= QUANTUM_SHARE:
            return q
    return None


def _extend_segments(
    segments: list[tuple[int, int]], open_at: int | None, i: int, valid: np.ndarray
) -> tuple[list[tuple[int, int]], int | None]:
    """The runs of valid samples [start, stop) closed so far, with the block of
    ``valid`` from grid index ``i``; and the start of the run still open at its end."""
    edges = np.diff(np.concatenate([[0], valid.astype(np.int8), [0]]))
    starts = (np.flatnonzero(edges == 1) + i).tolist()
    stops = (np.flatnonzero(edges == -1) + i).tolist()
    if open_at is not None:
        if valid[0]:
            starts[0] = open_at  # the open run goes on
        else:
            segments.append((open_at, i))
    open_at = None
    if valid[-1]:
        open_at = starts.pop()
        stops.pop()
    segments.extend(zip(starts, stops, strict=True))
    return segments, open_at


def condition_streamed(source: PieceSource, sprung: str, unsprung: str, first_ns: int, **options: object) -> Signals:
    """:class:`StreamedConditioning` gathered into one :class:`Signals`: equal to
    :func:`~suspscan.diagnosis.conditioning.condition` of the whole channels (for tests,
    and the reference of the streamed analysis)."""
    stream = StreamedConditioning(source, sprung, unsprung, first_ns, **options)  # type: ignore[arg-type]
    blocks = list(stream.pieces())
    h = stream.header()
    cat = (lambda name: np.concatenate([getattr(b, name) for b in blocks])) if blocks else None
    if cat is None:
        raise SuspscanError("no grid samples")
    return Signals(cat("time_s"), cat("accel"), cat("valid"), cat("clipped"), h.sample_rate, h.segments, h.channels,
                   h.warnings, h.time_source, h.gravity_removed, cat("over_range"), h.quanta)  # fmt: skip


@dataclass(frozen=True)
class ResidualPiece:
    """A block of the residual stage's output from grid index ``start``: the raw
    residuals r1, r2 and the scaled low-passed ones (N, 2) [m/s^2], NaN off the segments."""

    start: int
    residuals: np.ndarray
    lowpassed: np.ndarray


class _SegmentRun:
    """One segment through the observer and the low-pass, as ``corner._residuals``
    runs it: its head held until the start fit has what it reads, then blocks of
    ``RUN_BLOCK`` from the segment's first sample (the partition of :func:`run_discrete`)."""

    def __init__(self, start: int, stream: ResidualStream) -> None:
        self.start, self.stream = start, stream
        self.held: list[np.ndarray] = []  # samples not yet run
        self.held_n = 0
        self.emitted = 0  # samples of the segment run so far
        self.run: DiscreteRun | None = None
        self.zi: np.ndarray | None = None

    def add(self, y: np.ndarray, ended: bool) -> list[ResidualPiece]:
        if len(y):
            self.held.append(y)
            self.held_n += len(y)
        out = []
        while True:
            need = RUN_BLOCK if self.run is not None else max(RUN_BLOCK, self.stream.head_n)
            if self.held_n < need and not (ended and self.held_n):
                break
            held = np.concatenate(self.held)
            if self.run is None:
                self._begin(held)
            block, rest = held[:RUN_BLOCK], held[RUN_BLOCK:]
            self.held, self.held_n = ([rest] if len(rest) else []), len(rest)
            out.append(self._block(block))
        return out

    def _begin(self, head: np.ndarray) -> None:
        s = self.stream
        x0, settled = start_from_data(s.fio, head[: s.head_n], s.sample_rate, s.max_s)
        s.warmups.append(s.pipeline.warmup_s if settled is None else (settled, settled))
        self.run = DiscreteRun(s.sys, head[0], x0)

    def _block(self, y: np.ndarray) -> ResidualPiece:
        s = self.stream
        assert self.run is not None
        r = self.run.block(y) + y @ s.sys.D.T
        scaled = s.pipeline.scaled(r)
        if self.zi is None:
            head = scaled[: max(1, int(round(0.5 * s.sample_rate)))].mean(axis=0)
            self.zi = scipy.signal.sosfilt_zi(s.sos)[:, :, None] * head[None, None, :]
        low, self.zi = scipy.signal.sosfilt(s.sos, scaled, axis=0, zi=self.zi)
        piece = ResidualPiece(self.start + self.emitted, r, low)
        self.emitted += len(y)
        return piece


class ResidualStream:
    """``corner._residuals`` over :class:`SignalsPiece` blocks: each valid segment
    runs the observer from its own start fit, with the Schur states and the low-pass
    state carried across blocks. ``warmups`` holds each segment's warm-ups [s] once
    its start fit is done. The output blocks come in grid order, NaN off the segments."""

    def __init__(self, fio: FaultIsolationObserver, pipeline: FeaturePipeline, sample_rate: float) -> None:
        self.fio, self.pipeline, self.sample_rate = fio, pipeline, sample_rate
        Ao, Bo, Co, Do = fio.state_space()
        self.sys = discretize(Ao, Bo, Co, Do, sample_rate)
        self.max_s = max(pipeline.warmup_s)
        self.head_n = int(round(self.max_s * sample_rate)) + 1  # what the start fit reads
        self.sos = scipy.signal.butter(2, pipeline.lowpass_hz, fs=sample_rate, output="sos")
        self.segment: _SegmentRun | None = None
        self.warmups: list[tuple[float, float]] = []
        self.n = 0  # grid samples seen

    def add(self, piece: SignalsPiece | None) -> list[ResidualPiece]:
        """The blocks now final; ``None`` ends the log."""
        if piece is None:
            return self._close(self.n)
        out: list[ResidualPiece] = []
        edges = np.diff(np.concatenate([[0], piece.valid.astype(np.int8), [0]]))
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        cursor = 0
        for a, b in zip(starts.tolist(), stops.tolist(), strict=True):
            if a > cursor:  # invalid samples end the open segment
                out += self._close(piece.start + cursor)
                out += self._invalid(piece.start + cursor, piece.start + a)
            if self.segment is None:
                self.segment = _SegmentRun(piece.start + a, self)
            ended = b < len(piece.valid)
            out += self.segment.add(piece.accel[a:b], ended)
            if ended:
                self.segment = None
            cursor = b
        if cursor < len(piece.valid):
            out += self._close(piece.start + cursor)
            out += self._invalid(piece.start + cursor, piece.start + len(piece.valid))
        self.n = piece.start + len(piece.valid)
        return out

    def _close(self, at: int) -> list[ResidualPiece]:
        """The open segment run to its end at grid index ``at``."""
        out = [] if self.segment is None else self.segment.add(np.empty((0, 2)), True)
        self.segment = None
        return out

    def _invalid(self, a: int, b: int) -> list[ResidualPiece]:
        nan = np.full((b - a, 2), np.nan)
        return [ResidualPiece(a, nan, nan.copy())] if b > a else []


@dataclass(frozen=True)
class JudgedPiece:
    """A block of the judge stage's output within one segment, in grid order: the judged
    residuals (L, 2) [m/s^2 of equivalent bias] (:meth:`FeaturePipeline.judged`) at the
    grid times ``time_s`` (L,) [s] from grid index ``start``, with the segment it lies in
    (its first grid index and its warm-ups [s], ``corner._residuals``' ``warmups`` entry)
    and whether it is the segment's last piece."""

    start: int
    time_s: np.ndarray
    judged: np.ndarray
    segment_start: int
    warmups_s: tuple[float, float]
    ends_segment: bool
