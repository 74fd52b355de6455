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

from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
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
    SATURATION_MIN_S,
    UNITS,
    Signals,
    check_options,
    clip_level,
    expected_reading,
    gravity_axis_warning,
    gravity_decision,
    grid_size,
    log_unit,
    mount_tilt,
)
from suspscan.diagnosis.detectors import LEVEL_EIGENVALUE, LEVEL_LIMIT, LEVEL_MEAN_S
from suspscan.diagnosis.evaluator import Evaluator, IntervalRule, intervals_from_indicator, intervals_from_runs
from suspscan.diagnosis.features import LATCH_PASSES, WARMUP_TIME_CONSTANTS, FeaturePipeline, WindowFeatures
from suspscan.errors import SuspscanError
from suspscan.model.observer import RUN_BLOCK, DiscreteRun, FaultIsolationObserver, discretize, start_from_data

TABLE_CAP = 1 << 20
"""Distinct values a survey table may hold (16 MB): the steps between stamps, the header
clock's offsets. Beyond it the log is not streamed. [-]"""
SMALLEST_KEPT = 1 << 12
"""Distinct step magnitudes a channel's table holds; beyond, only the smallest are
kept, enough to find its smallest step above the float rounding at the end (a float
channel's case; a quantised one has a few hundred). [-]"""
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


STEP_BUCKET_S = 1e-6
"""Once the distinct steps between stamps pass ``TABLE_CAP`` (jittered receive stamps at
ns resolution), they are counted by microsecond, and one more read takes the exact
steps of the middle microsecond. [s]"""


class _StepMedian:
    """The median step between a channel's stamps, as ``np.median`` of all of them gives it."""

    def __init__(self) -> None:
        self.exact = _Counts("steps between time stamps")
        self.buckets: _Counts | None = None
        self.middle: _Counts | None = None  # the exact steps of the middle buckets, from one more read

    def add(self, steps: np.ndarray) -> None:
        if self.buckets is None:
            try:
                self.exact.add(steps)
                return
            except NotStreamableError:  # too many distinct steps: count them by microsecond from here on
                self.buckets = _Counts("microseconds of steps between time stamps")
                if self.exact.values is not None:
                    self.buckets.add(np.repeat(np.floor(self.exact.values / STEP_BUCKET_S), self.exact.counts))
        self.buckets.add(np.floor(steps / STEP_BUCKET_S))

    def middle_buckets(self) -> tuple[float, float] | None:
        """The first and last bucket of the middle steps where the one more read is needed."""
        if self.buckets is None or self.middle is not None:
            return None
        b = _middle(self.buckets)
        return float(b[0]), float(b[-1])

    def median(self) -> float:
        if self.buckets is None:
            return self.exact.median()
        assert self.middle is not None and self.middle.values is not None and self.buckets.values is not None
        first = _middle(self.buckets)[0]
        below = int(self.buckets.counts[self.buckets.values < first].sum())
        n = self.buckets.total
        ranks = np.array([(n - 1) // 2, n // 2][: 1 if n % 2 else 2]) - below
        ends = np.cumsum(self.middle.counts)
        return float(np.median(self.middle.values[np.searchsorted(ends, ranks, side="right")]))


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
        self.sample: tuple[np.ndarray, np.ndarray] | None = None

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
        if self.full:  # only a step below the largest kept one can enter the table
            steps = steps[steps < self.values[-1]] if len(self.values) else steps[:0]
            if not len(steps) and not (self.values <= tol).any():
                return
        values, counts = np.unique(steps, return_counts=True)
        merged, inverse = np.unique(np.concatenate([self.values, values]), return_inverse=True)
        counts = np.bincount(inverse, np.concatenate([self.counts, counts])).astype(np.int64)
        out = merged <= tol  # a rounding that grew since: those steps no longer count
        self.above -= int(counts[out].sum())
        merged, counts = merged[~out], counts[~out]
        if len(merged) > SMALLEST_KEPT and not self.full:
            self.full = True
            self.sample = (merged, counts)  # what the table held when it filled: a lower bound of the counts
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
        if self._misses_enough(smallest, tol):
            return True, None, smallest
        return False, None, smallest

    def _misses_enough(self, smallest: float, tol: float) -> bool:
        """Whether the steps the table held when it filled already miss every
        candidate quantum by more than its share (a float channel's case): they are a
        part of all the steps, so the whole misses at least as many."""
        assert self.sample is not None
        values, counts = self.sample
        counts = counts[values > tol]
        values = values[values > tol]
        for divisor in range(1, QUANTUM_DIVISORS + 1):
            q = smallest / divisor
            if q <= 1e3 * tol:
                return True
            if (self.above - _misses(values, counts, q, tol)) / self.above >= QUANTUM_SHARE:
                return False
        return True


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
    by piece: non-finite samples dropped, repeated stamps dropped (the first kept).
    Stamps that go backwards are counted (``backwards``): on the time base the log is
    conditioned on, the stream refuses them (the whole-log conditioning sorts them)."""

    def __init__(self) -> None:
        self.last: float | None = None
        self.dropped = 0
        self.duplicates = 0
        self.backwards = 0

    def add(self, t: np.ndarray, x: np.ndarray, selector: str) -> tuple[np.ndarray, np.ndarray]:
        ok = np.isfinite(x)
        self.dropped += len(x) - int(np.count_nonzero(ok))
        t, x = t[ok], x[ok]
        if not len(t):
            return t, x
        steps = np.diff(t) if self.last is None else np.diff(np.concatenate([[self.last], t]))
        self.backwards += int(np.count_nonzero(steps < 0))
        keep = steps > 0 if self.last is not None else np.concatenate([[True], steps > 0])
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
        self.last: float | None = None
        self.backwards = 0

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
        # The tilt reads the head on the raw stamps, NaN samples' too: they must not go back.
        steps = np.diff(t) if self.last is None else np.diff(np.concatenate([[self.last], t]))
        self.backwards += int(np.count_nonzero(steps < 0))
        self.last = float(t[-1])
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
        self.steps_t = _StepMedian()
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
        self.steps_t.add(np.diff(t if self.last_t is None else np.concatenate([[self.last_t], t])))
        self.last_t = float(t[-1])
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
        self.reading = gravity_decision(t, x, self.spec.name, self.spec.mode, [], expected_reading(self.spec.channel))
        for x in self.waiting:
            self.removed.add(_gravity_transform(self.reading, x))
        self.waiting = []


def _middle(table: _Counts) -> np.ndarray:
    """The middle value, or the two middle values of an even count, of a table."""
    assert table.values is not None
    n, ends = table.total, np.cumsum(table.counts)
    picked = table.values[np.searchsorted(ends, [(n - 1) // 2, n // 2], side="right")]
    return picked[:1] if n % 2 else picked


def _offset_s(buckets: _Counts, exact: _Counts | None = None) -> str | None:
    """Whether the median offset of a channel's header clock from the log clock is
    beyond 60 s, as ``conditioning._times`` decides from ``np.median``, and that median
    as its warning prints it (whole seconds): from the offsets' counts by millisecond,
    or, where the median's millisecond straddles the decision, from ``exact``, the
    counts of the exact offsets [ns] in the middle milliseconds (whose ranks the
    buckets give). None within 60 s (or no stamps: the whole path's median of nothing
    is NaN). Raises :class:`_Refine` with the middle buckets where ``exact`` is needed."""
    if not buckets.total or buckets.values is None:
        return None
    b = _middle(buckets)
    if exact is not None:
        below = int(buckets.counts[buckets.values < b[0]].sum())
        n = buckets.total
        ranks = np.array([(n - 1) // 2, n // 2][: 1 if n % 2 else 2]) - below
        ends = np.cumsum(exact.counts)
        assert exact.values is not None
        median = float(np.median(exact.values[np.searchsorted(ends, ranks, side="right")]))
        return f"{median / 1e9:.0f}" if abs(median / 1e9) > 60 else None
    # The median lies in [lo, hi] [ns]: the mean of the middle values' buckets' ends.
    lo, hi = float(np.mean(b * 1_000_000)), float(np.mean(b * 1_000_000 + 999_999))
    beyond = [abs(x / 1e9) > 60 for x in (lo, hi)]
    shown = [f"{x / 1e9:.0f}" for x in (lo, hi)]
    if beyond[0] != beyond[1] or (beyond[0] and shown[0] != shown[1]):
        raise _Refine(int(b[0]), int(b[-1]))
    return shown[0] if beyond[0] else None


class _Refine(Exception):  # noqa: N818 - a signal inside the survey, never raised to a caller
    """The median header offset needs the exact offsets within these millisecond buckets."""

    def __init__(self, first: int, last: int) -> None:
        super().__init__(first, last)
        self.first, self.last = first, last


def _run_surveys(source: PieceSource, surveys: list[_Survey], offsets: dict[str, _Counts]) -> dict[str, int]:
    """One read of the source through the surveys; the header stamps' offset tables
    filled on the way; the count of nonzero header stamps per selector."""
    nonzero = dict.fromkeys(offsets, 0)
    for piece in source.pieces():
        for sel, table in offsets.items():
            ch = piece[sel]
            if ch.header_ns is not None and len(ch.header_ns):
                nonzero[sel] += int(np.count_nonzero(ch.header_ns))
                table.add((ch.header_ns - ch.log_ns) // 1_000_000)  # ms buckets: a drifting clock has few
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

    def __init__(self, plan: _Plan, first_ns: int, bridge_s: float, grid: tuple[float, float]) -> None:
        self.plan = plan
        self.grid = grid  # the grid's first and last time [s]
        self.vertical = _Vertical(plan.spec, plan.base, first_ns)
        self.clean = _Clean()
        self.long_gap = max(GAP_FACTOR * plan.step, bridge_s)
        self.last: float | None = None
        self.clipped = 0
        self.first_bridged: float | None = None  # the first bridged gap's start [s]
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
            if self.first_bridged is None:
                self.first_bridged = float(starts[bridged][0])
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
        # What the grid never needs: before its start but the last sample there, and
        # after its end but the first sample there (the other channel may start later
        # or end earlier, and the grid waits for it).
        first, last = self.grid
        a = max(int(np.searchsorted(self.t, first, side="left")) - 1, 0)
        b = int(np.searchsorted(self.t, last, side="left")) + 1
        if a > 0 or b < len(self.t):
            self.t, self.x, self.c, self.o = self.t[a:b], self.x[a:b], self.c[a:b], self.o[a:b]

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
        if self.first_bridged is not None:
            out.append(
                f"{name}: {self.bridged_count} short gaps (up to {bridge_s * 1e3:.0f} ms, the first at "
                f"{self.first_bridged:.3f} s) bridged by a straight line; the observer carries on across them"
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
        modes = check_options(time, units, gravity)
        self.source, self.first_ns, self.bridge_s = source, first_ns, bridge_s
        specs = []
        for k, (name, sel) in enumerate(zip(SENSORS, (sprung, unsprung), strict=True)):
            ch = source.channels[sel]
            unit_warnings: list[str] = []
            unit = log_unit(ch, name, unit_warnings) if units[k] == "auto" else units[k]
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
        offsets = {sp.channel.selector: _Counts("ms of offset of the header clock") for sp in specs if sp.use_header}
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
                    base = "header"
                    try:
                        offset = _offset_s(offsets[sel])
                    except _Refine as edge:  # one more read: the exact offsets in the middle milliseconds
                        offset = _offset_s(offsets[sel], self._exact_offsets(sel, edge))
                    if offset is not None:
                        # Another clock (time since boot, say): keep the header's spacing, start at the log time.
                        warnings.append(
                            f"{sp.name}: header stamps are {offset} s off the log clock; aligned to the log time"
                        )
                        base = "aligned"
            chosen[sp.name], time_warnings[sp.name] = base, warnings
        aligned = [_Survey(sp, "aligned", self.first_ns) for sp in specs if chosen[sp.name] == "aligned"]
        if aligned:
            _run_surveys(self.source, aligned, {})
            surveys |= {(a.spec.name, "aligned"): a for a in aligned}
        picked = [surveys[(sp.name, chosen[sp.name])] for sp in specs]
        for s in picked:
            edge = s.steps_t.middle_buckets()
            if edge is not None:
                s.steps_t.middle = self._middle_steps(s, edge)
        undecided = [s for s in picked for steps in (s.raw, s.removed) if not steps.decided()[0]]
        if undecided:
            self._third_read(picked)
        return [self._plan(s, time_warnings[s.spec.name]) for s in picked]

    def _exact_offsets(self, selector: str, edge: _Refine) -> _Counts:
        exact = _Counts("offsets of the header clock in its middle milliseconds")
        for piece in self.source.pieces():
            ch = piece[selector]
            if ch.header_ns is not None and len(ch.header_ns):
                offset = ch.header_ns - ch.log_ns
                bucket = offset // 1_000_000
                exact.add(offset[(bucket >= edge.first) & (bucket <= edge.last)])
        return exact

    def _middle_steps(self, s: _Survey, edge: tuple[float, float]) -> _Counts:
        """One more read: the exact steps between a channel's cleaned stamps within the
        microsecond buckets ``edge`` (:class:`_StepMedian`)."""
        vertical, clean, last = _Vertical(s.spec, s.base, self.first_ns), _Clean(), None
        exact = _Counts("steps between time stamps in the middle microseconds")
        for piece in chain(self.source.pieces(), [None]):
            for t, x in vertical.add(piece) if piece is not None else vertical.finish():
                t, _ = clean.add(t, x, s.spec.channel.selector)
                if not len(t):
                    continue
                steps = np.diff(t if last is None else np.concatenate([[last], t]))
                last = float(t[-1])
                bucket = np.floor(steps / STEP_BUCKET_S)
                exact.add(steps[(bucket >= edge[0]) & (bucket <= edge[1])])
        return exact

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
        if clean.backwards or s.vertical.backwards:
            raise NotStreamableError(
                f"{sp.channel.selector}: time stamps go backwards (the whole-log conditioning sorts them)"
            )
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
        reading = gravity_decision(t, x, sp.name, sp.mode, warnings, expected_reading(sp.channel))
        assert reading == s.reading
        clip = None if sp.full_scale is None else clip_level(sp.full_scale, _quantum(s.raw))
        return _Plan(sp, s.vertical.base, reading, clip, s.steps_t.median(), _quantum(s.removed), float(s.first_t),
                     float(s.last_t), s.count, warnings, clip_at)  # fmt: skip

    def pieces(self) -> Iterator[SignalsPiece]:
        """The conditioned grid, a block at a time (the second read of the source)."""
        last_s = float((self.start_s + np.arange(self.n - 1, self.n) / self.sample_rate)[0])
        passes = [_Pass(p, self.first_ns, self.bridge_s, (self.start_s, last_s)) for p in self.plans]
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

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(b, name) for b in blocks])

    return Signals(cat("time_s"), cat("accel"), cat("valid"), cat("clipped"), h.sample_rate, h.segments, h.channels,
                   h.warnings, h.time_source, h.gravity_removed, cat("over_range"), h.quanta)  # fmt: skip


@dataclass(frozen=True)
class ResidualPiece:
    """A block of the residual stage's output from grid index ``start``: the raw
    residuals r1, r2 and the scaled low-passed ones (N, 2) [m/s^2], NaN off the segments."""

    start: int
    residuals: np.ndarray
    lowpassed: np.ndarray
    segment_start: int | None = None  # None: off the segments (NaN)
    warmups_s: tuple[float, float] = (0.0, 0.0)
    ends_segment: bool = False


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
        self.warmups = (0.0, 0.0)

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
            out.append(self._block(block, ended and not len(rest)))
        if ended and not self.held_n and (not out or not out[-1].ends_segment):
            # The last block went out before the end was known: an empty one says it.
            empty = np.empty((0, 2))
            out.append(ResidualPiece(self.start + self.emitted, empty, empty, self.start, self.warmups, True))
        return out

    def _begin(self, head: np.ndarray) -> None:
        s = self.stream
        x0, settled = start_from_data(s.fio, head[: s.head_n], s.sample_rate, s.max_s)
        self.warmups = s.pipeline.warmup_s if settled is None else (settled, settled)
        s.warmups.append(self.warmups)
        self.run = DiscreteRun(s.sys, head[0], x0)

    def _block(self, y: np.ndarray, last: bool) -> ResidualPiece:
        s = self.stream
        assert self.run is not None
        r = self.run.block(y) + y @ s.sys.D.T
        scaled = s.pipeline.scaled(r)
        if self.zi is None:
            head = scaled[: max(1, int(round(0.5 * s.sample_rate)))].mean(axis=0)
            self.zi = scipy.signal.sosfilt_zi(s.sos)[:, :, None] * head[None, None, :]
        low, self.zi = scipy.signal.sosfilt(s.sos, scaled, axis=0, zi=self.zi)
        piece = ResidualPiece(self.start + self.emitted, r, low, self.start, self.warmups, last)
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
    """A block of the judged residuals (:meth:`FeaturePipeline.judged`) within one
    segment: ``start`` its first grid index, ``time_s`` (L,) [s], ``judged`` (L, 2)
    [m/s^2 of equivalent bias]; the segment's first grid index and warm-ups [s], and
    whether this is the segment's last block."""

    start: int
    time_s: np.ndarray
    judged: np.ndarray
    segment_start: int
    warmups_s: tuple[float, float]
    ends_segment: bool


@dataclass(frozen=True)
class JudgeBlock:
    """What one judge pass hands on for a block: the judged residuals, the level test's
    flags (L, 2) over the same samples (saturation taken off), and whether each sample
    lies outside a saturation's reach within its segment (L,) (where the sequential test
    runs: ``corner.unsaturated_segments``)."""

    judged: JudgedPiece
    levels: np.ndarray
    unsaturated: np.ndarray


class _Filter:
    """``features.retimed`` carried across blocks: the bilinear first-order filter from
    lam_from to lam_to, started in steady state at the first sample."""

    def __init__(self, sample_rate: float, lam_from: float, lam_to: float) -> None:
        self.same = lam_from == lam_to
        if not self.same:
            b, a = scipy.signal.bilinear([1.0, -lam_from], [1.0, -lam_to], fs=sample_rate)
            self.b, self.a = b * lam_to / lam_from, a
        self.zi: np.ndarray | None = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.same:
            return x.copy()
        if self.zi is None:
            self.zi = scipy.signal.lfilter_zi(self.b, self.a) * x[0]
        y, self.zi = scipy.signal.lfilter(self.b, self.a, x, zi=self.zi)
        return y


class _CumSum:
    """A cumulative sum from a segment's first sample, as ``np.cumsum`` gives it, with
    the last ``keep`` sums held for the windows that reach back over them."""

    def __init__(self, keep: int, columns: int, prefix: bool) -> None:
        self.keep, self.prefix = keep, prefix  # prefix: the first sum is 0.0 + x[0] (the squares' form)
        self.sums = np.zeros((1, columns))  # c[base:], c[0] = 0
        self.base = 0

    def add(self, x: np.ndarray) -> None:
        if self.base == 0 and len(self.sums) == 1 and not self.prefix:
            new = np.cumsum(x, axis=0)
        else:
            new = np.cumsum(np.concatenate([self.sums[-1:], x]), axis=0)[1:]
        self.sums = np.concatenate([self.sums, new])

    @property
    def end(self) -> int:
        """The index one past the last sum held: the samples added so far."""
        return self.base + len(self.sums) - 1

    def at(self, i: np.ndarray) -> np.ndarray:
        return self.sums[i - self.base]

    def trim(self) -> None:
        drop = max(0, len(self.sums) - self.keep - 1)
        self.sums, self.base = self.sums[drop:], self.base + drop


class _SegmentJudge:
    """One segment through :meth:`FeaturePipeline.common_mode_free` (with the sensors
    found faulty from ``since`` on), the windows and the level test."""

    def __init__(self, judge: JudgeStream, start: int, warmups_s: tuple[float, float]) -> None:
        self.j, self.start, self.warmups_s = judge, start, warmups_s
        p, fs = judge.pipeline, judge.sample_rate
        lam = p.eigenvalues
        self.n = 0  # samples of the segment seen
        self.other_retimed = {k: _Filter(fs, lam[k], lam[1 - k]) for k in (0, 1)}  # low_k to j's time
        self.reference_retimed = {k: _Filter(fs, lam[1 - k], lam[k]) for k in (0, 1)}  # reference_j to k's time
        self.follow = {j: max(1, int(round(WARMUP_TIME_CONSTANTS / abs(lam[j]) * fs))) for j in (0, 1)}
        self.held: dict[int, float] = {}
        self.w = max(2, int(round(p.window_s * fs)))
        self.hop = max(1, int(round(p.hop_s * fs)))
        self.warmup = np.round(np.asarray(warmups_s) * fs)
        self.first_end = max(self.w, int(self.warmup.min()))
        self.next_end = self.first_end
        self.sums = _CumSum(self.w, 2, prefix=False)
        self.squares = _CumSum(self.w, 2, prefix=True)
        self.level_n = max(1, int(round(LEVEL_MEAN_S * fs)))
        self.level_first = [max(self.level_n, int(round(w * fs))) for w in warmups_s]
        self.level_retimed = [_Filter(fs, lam[k], min(lam[k], LEVEL_EIGENVALUE)) for k in (0, 1)]
        self.level_sums = [_CumSum(self.level_n, 1, prefix=False) for _ in (0, 1)]
        self.pending_level: list[np.ndarray] = [np.zeros(0, dtype=bool), np.zeros(0, dtype=bool)]

    def add(self, time_s: np.ndarray, low: np.ndarray, touched_end: np.ndarray) -> tuple[np.ndarray, ...]:
        """The judged block, its level flags and the previous block's last one
        (:meth:`_levels`); the windows ending in it go to the judge."""
        a = self.start + self.n  # the block's first grid index
        judged = self._common_mode_free(low, a)
        self._windows(judged, time_s, touched_end)
        levels, before = self._levels(judged)
        self.n += len(low)
        return judged, levels, before

    def _since(self, k: int, a: int, length: int) -> int | None:
        """Sensor k's faulty-from sample within this block (0..length), or None."""
        i0 = self.j.since_index[k]
        if i0 is None:
            return None
        return int(min(max(i0 - a, 0), length))

    def _common_mode_free(self, low: np.ndarray, a: int) -> np.ndarray:
        """:meth:`FeaturePipeline.common_mode_free` of this block, its filters carried."""
        bound = self.j.pipeline.common_mode_bound
        out = np.empty_like(low)
        for k, j in ((0, 1), (1, 0)):
            reference = low[:, j].copy()
            if self.j.since_index[j] is not None:
                moved = self.other_retimed[k](low[:, k])  # from the segment's first sample on
                r0 = max(self.j.since_index[j] - self.start, 0)  # j's faulty-from, in the segment
                lo = max(r0 - self.n, 0)
                if lo < len(low):
                    # j's bias: followed for ``follow`` samples from r0, then held at the last one.
                    since_r0 = self.n + np.arange(lo, len(low)) - r0
                    level = reference[lo:] - moved[lo:]
                    n = self.follow[j]
                    at = np.flatnonzero(since_r0 == n - 1)
                    if at.size:
                        self.held[j] = float(level[at[0]])
                    if j in self.held:
                        level[since_r0 >= n] = self.held[j]
                    reference[lo:] -= level
            other = self.reference_retimed[k](reference)
            own = low[:, k]
            common = np.where(np.abs(own) <= np.abs(other), own, other)
            np.clip(common, -bound, bound, out=common)
            since_k = self._since(k, a, len(low))
            if since_k is not None:
                common[since_k:] = 0.0  # k is faulty: judged as it is from then on
            np.subtract(own, common, out=out[:, k])
        return out

    def _windows(self, judged: np.ndarray, time_s: np.ndarray, touched_end: np.ndarray) -> None:
        self.sums.add(judged)
        self.squares.add(judged**2)
        end = self.sums.end
        if self.next_end <= end:
            ends = np.arange(self.next_end, end + 1, self.hop)
            self.next_end = int(ends[-1]) + self.hop
            mean = (self.sums.at(ends) - self.sums.at(ends - self.w)) / self.w
            mean_square = (self.squares.at(ends) - self.squares.at(ends - self.w)) / self.w
            local = ends - 1 - self.n  # within this block
            ok = ends[:, None] >= self.warmup[None, :]
            ok &= ~touched_end[local, None]
            self.j.window_parts.append((time_s[local], mean, np.sqrt(np.maximum(mean_square - mean**2, 0)), ok))
        self.sums.trim()
        self.squares.trim()

    def _levels(self, judged: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The level flags of this block's samples, and of the previous block's last
        sample where only this block tells (the batch skips a segment no longer than
        the test's start, so its first judged sample waits for one more)."""
        flags = np.zeros(judged.shape, dtype=bool)
        before = np.zeros(2, dtype=bool)
        for k in (0, 1):
            c = self.level_sums[k]
            c.add(self.level_retimed[k](judged[:, k])[:, None])
            first, n = self.level_first[k], self.level_n
            # Sample i (segment index) is judged on (c[i + 1] - c[i + 1 - n]) / n from
            # i = first - 1 on, once the segment holds more than ``first`` samples.
            hi = self.n + len(judged)
            if hi > first:
                lo = max(first - 1, self.n - 1 if self.n == first else self.n)
                i = np.arange(lo, hi)
                over = np.abs((c.at(i + 1)[:, 0] - c.at(i + 1 - n)[:, 0]) / n) > self.j.level_limits[k]
                if lo < self.n:
                    before[k], over = over[0], over[1:]
                flags[len(judged) - len(over) :, k] = over
            c.trim()
        return flags, before


class _SignalBuffer:
    """The conditioned blocks not yet behind the residual stage: their times and
    whether either channel was clipped, by grid index."""

    def __init__(self) -> None:
        self.start = 0
        self.time_s = np.empty(0)
        self.clipped = np.empty(0, dtype=bool)

    def add(self, piece: SignalsPiece) -> None:
        self.time_s = np.concatenate([self.time_s, piece.time_s])
        self.clipped = np.concatenate([self.clipped, piece.clipped.any(axis=1)])

    @property
    def end(self) -> int:
        return self.start + len(self.time_s)

    def window(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray, int]:
        """Times and clipped flags of [a, b) clipped to what is held, and the first index."""
        a, b = max(a, self.start), min(b, self.end)
        return self.time_s[a - self.start : b - self.start], self.clipped[a - self.start : b - self.start], a

    def trim(self, before: int) -> None:
        drop = max(0, min(before, self.end) - self.start)
        self.time_s, self.clipped, self.start = self.time_s[drop:], self.clipped[drop:], self.start + drop


class JudgeStream:
    """One pass of ``corner._judge_residuals``' loop in pieces: the judged residuals,
    the windows (kept whole: 10 a second) and the level test's flags, with the sensors
    found faulty from the grid indices ``since_index`` (None: not found). Fed the
    conditioned blocks and the residual blocks of the same log, in grid order."""

    def __init__(self, pipeline: FeaturePipeline, sample_rate: float, since_index: tuple[int | None, int | None],
                 level_limits: tuple[float, float], n: int) -> None:  # fmt: skip
        self.pipeline, self.sample_rate, self.since_index, self.level_limits, self.n = (
            pipeline, sample_rate, since_index, level_limits, n)  # fmt: skip
        self.shortest = max(2, int(np.ceil(SATURATION_MIN_S * sample_rate - 1e-9)))
        self.settle = int(round(pipeline.settle_s * sample_rate))
        self.window_n = max(2, int(round(pipeline.window_s * sample_rate)))
        self.last_excluded = -(1 << 62)  # grid index of the last saturated sample
        self.segment_last_excluded = self.last_excluded  # ... in the open segment
        self.signals = _SignalBuffer()
        self.waiting: list[ResidualPiece] = []
        self.segment: _SegmentJudge | None = None
        self.window_parts: list[tuple[np.ndarray, ...]] = []
        self.pending: JudgeBlock | None = None  # one block late: its last level flag may come with the next
        self.pending_near = False  # whether the pending block's last sample is near a saturation

    def add(self, signals: SignalsPiece | None, residual: list[ResidualPiece]) -> list[JudgeBlock]:
        """Blocks now final. ``signals`` None: the log has ended (and ``residual`` holds its last blocks)."""
        if signals is not None:
            self.signals.add(signals)
        self.waiting += residual
        out: list[JudgeBlock] = []
        ended = signals is None
        while self.waiting:
            r = self.waiting[0]
            b = r.start + len(r.residuals)
            if not ended and self.signals.end < min(self.n, b + self.shortest - 1):
                break  # saturation looks ahead a clipped run's shortest length
            self.waiting.pop(0)
            out += self._residual(r)
            self.signals.trim(b - self.shortest + 1)
        if ended and self.pending is not None:
            out.append(self.pending)
            self.pending = None
        return out

    def _residual(self, r: ResidualPiece) -> list[JudgeBlock]:
        if r.segment_start is None:
            return []
        if not len(r.residuals):  # the segment ended with the last block
            out = []
            if self.pending is not None:
                out = [replace(self.pending, judged=replace(self.pending.judged, ends_segment=True))]
            self.pending, self.segment = None, None
            return out
        a, b = r.start, r.start + len(r.residuals)
        if self.segment is None or self.segment.start != r.segment_start:
            self.segment = _SegmentJudge(self, r.segment_start, r.warmups_s)
            self.segment_last_excluded = -(1 << 62)  # a saturation's reach ends at a gap
        time_s, excluded = self._excluded(a, b)
        near = self._recently(excluded, a, self.settle, self.last_excluded)
        touched = self._recently(excluded, a, self.window_n + self.settle, self.last_excluded)
        unsaturated = ~self._recently(excluded, a, self.settle, self.segment_last_excluded)
        hits = np.flatnonzero(excluded)
        if hits.size:
            self.last_excluded = self.segment_last_excluded = a + int(hits[-1])
        judged, levels, before = self.segment.add(time_s, r.lowpassed, touched)
        levels &= ~near[:, None]
        out = []
        if self.pending is not None:
            if before.any() and self.pending.judged.segment_start == r.segment_start:
                self.pending.levels[-1] |= before & ~self.pending_near
            out.append(self.pending)
        piece = JudgedPiece(a, time_s, judged, r.segment_start, r.warmups_s, r.ends_segment)
        block = JudgeBlock(piece, levels, unsaturated)
        self.pending, self.pending_near = block, (near[-1] if len(near) else False)
        if r.ends_segment:
            out.append(block)
            self.pending, self.segment = None, None
        return out

    def _excluded(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        """The grid times of [a, b) and ``conditioning.saturated`` there: clipped runs of
        at least ``shortest`` samples, judged on the samples up to ``shortest - 1`` either side."""
        s = self.shortest
        t, clipped, first = self.signals.window(a - s + 1, b + s - 1)
        edges = np.diff(np.concatenate([[0], clipped.astype(np.int8), [0]]))
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        keep = stops - starts >= s
        mask = np.zeros(len(clipped), dtype=bool)
        for i, j in zip(starts[keep], stops[keep], strict=True):
            mask[i:j] = True
        return t[a - first : b - first], mask[a - first : b - first]

    @staticmethod
    def _recently(excluded: np.ndarray, a: int, n: int, last_before: int) -> np.ndarray:
        """``features.recently(excluded, n)`` on [a, a + len): an excluded sample within
        n - 1 before, the last one before ``a`` at ``last_before``."""
        if n < 1:
            return np.zeros(len(excluded), dtype=bool)
        idx = np.where(excluded, np.arange(a, a + len(excluded)), -(1 << 62))
        last = np.maximum.accumulate(np.concatenate([[last_before], idx]))[1:]
        return np.arange(a, a + len(excluded)) - last < n

    def features(self) -> WindowFeatures:
        """Every window of the pass, once the log has ended."""
        if not self.window_parts:
            return WindowFeatures(np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2), dtype=bool))
        return WindowFeatures(*(np.concatenate(column) for column in zip(*self.window_parts, strict=True)))


class FlagRuns:
    """The runs of True of a per-sample flag series (L, 2) given block by block in grid
    order, as (first, last) grid times [s] per sensor (the grid's own values,
    ``start_s + i / rate``)."""

    def __init__(self, start_s: float, sample_rate: float) -> None:
        self.start_s, self.rate = start_s, sample_rate
        self.runs: list[list[tuple[int, int]]] = [[], []]  # [first, stop) grid indices
        self.open: list[int | None] = [None, None]
        self.end = 0

    def add(self, start: int, flags: np.ndarray) -> None:
        if not len(flags):
            return
        for k in (0, 1):
            f = flags[:, k]
            if self.open[k] is not None and (start != self.end or not f[0]):
                self.runs[k].append((self.open[k], self.end))  # type: ignore[arg-type]
                self.open[k] = None
            edges = np.diff(np.concatenate([[0], f.astype(np.int8), [0]]))
            for a, b in zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(), strict=True):
                first = self.open[k] if (a == 0 and self.open[k] is not None) else start + a
                self.open[k] = None
                if b == len(f):
                    self.open[k] = first
                else:
                    self.runs[k].append((first, start + b))
        self.end = start + len(flags)

    def times(self, k: int) -> list[tuple[float, float]]:
        """Sensor k's runs as (first, last) grid times [s]."""
        runs = self.runs[k] + ([(self.open[k], self.end)] if self.open[k] is not None else [])
        return [(self._time(a), self._time(b - 1)) for a, b in runs]

    def _time(self, i: int) -> float:
        return float((self.start_s + np.arange(i, i + 1) / self.rate)[0])


@dataclass(frozen=True)
class JudgedStream:
    """What the streamed judge stage gives: the last pass's windows, SVM decisions and
    indicators, the level test's runs per sensor ((first, last) flagged times [s]), each
    segment's warm-ups [s], and the faulty-from times of that pass [s]."""

    features: WindowFeatures
    decisions: np.ndarray
    indicators: np.ndarray
    level_runs: list[list[tuple[float, float]]]
    warmups: list[tuple[float, float]]
    since_s: tuple[float | None, float | None]


def grid_index(stream: StreamedConditioning, t: float) -> int:
    """The first grid index whose time is at or after ``t`` [s] (``n`` if none), as
    ``np.searchsorted`` finds it on the grid's times."""
    guess = int(np.clip(np.ceil((t - stream.start_s) * stream.sample_rate), 0, stream.n))
    near = np.arange(max(0, guess - 2), min(stream.n, guess + 3))
    times = stream.start_s + near / stream.sample_rate
    return int(near[0] + np.searchsorted(times, t)) if len(near) else stream.n


class PassObserver(Protocol):
    """What a later stage sees of one pass of :func:`judge_streamed`: every conditioned
    block (None at the end), the residual blocks and the judged blocks, as they come."""

    def signals(self, piece: SignalsPiece | None) -> None: ...

    def residuals(self, pieces: list[ResidualPiece]) -> None: ...

    def judged(self, blocks: list[JudgeBlock]) -> None: ...


def read_pass(
    stream: StreamedConditioning,
    fio: FaultIsolationObserver,
    pipeline: FeaturePipeline,
    since: tuple[float | None, float | None],
    level_limits: tuple[float, float] = (LEVEL_LIMIT, LEVEL_LIMIT),
    watch: PassObserver | None = None,
) -> tuple[JudgeStream, ResidualStream, FlagRuns]:
    """One read of the log through the conditioning, the residuals and the judge stage,
    with the sensors faulty from ``since`` [s] (None: not found), shown to ``watch`` as
    it goes: one pass of :func:`judge_streamed`'s loop, and the capture pass of the
    streamed verdict (with the loop's converged ``since``). Gives the judge stage (its
    windows), the residual stage (its warm-ups) and the level test's runs."""
    index = tuple(None if t is None else grid_index(stream, t) for t in since)
    residual = ResidualStream(fio, pipeline, stream.sample_rate)
    judge = JudgeStream(pipeline, stream.sample_rate, index, level_limits, stream.n)  # type: ignore[arg-type]
    runs = FlagRuns(stream.start_s, stream.sample_rate)
    for piece in chain(stream.pieces(), [None]):
        residuals = residual.add(piece)
        out = judge.add(piece, residuals)
        for b in out:
            runs.add(b.judged.start, b.levels)
        if watch is not None:
            watch.signals(piece)
            watch.residuals(residuals)
            watch.judged(out)
    return judge, residual, runs


def judge_streamed(
    stream: StreamedConditioning,
    fio: FaultIsolationObserver,
    pipeline: FeaturePipeline,
    evaluator: Evaluator,
    rule: IntervalRule,
    svm_thresholds: tuple[float, float] = (0.0, 0.0),
    level_limits: tuple[float, float] = (LEVEL_LIMIT, LEVEL_LIMIT),
    observe: Callable[[int], PassObserver] | None = None,
) -> JudgedStream:
    """``corner._judge_residuals`` on a streamed log: each pass of its loop reads the
    log again (conditioning, residuals, the judge stage) with the faulty-from times the
    last pass found, until they settle (at most ``LATCH_PASSES``); ``observe(pass)``
    gives what watches that pass (the last pass is the one whose result is returned)."""
    since: tuple[float | None, float | None] = (None, None)
    for number in range(LATCH_PASSES):
        watch = observe(number) if observe is not None else None
        judge, residual, runs = read_pass(stream, fio, pipeline, since, level_limits, watch)
        features = judge.features()
        decisions = evaluator.decisions(features)
        indicators = evaluator.indicators(features, decisions, svm_thresholds)
        level_runs = [runs.times(k) for k in (0, 1)]
        first = tuple(
            min([spans[0][0] for spans in (intervals_from_indicator(features.time_s, indicators[:, k], rule),
                                           intervals_from_runs(level_runs[k], rule)) if spans], default=None)
            for k in (0, 1)
        )  # fmt: skip
        result = JudgedStream(features, decisions, indicators, level_runs, residual.warmups, since)
        if first == since:
            break
        since = first  # type: ignore[assignment]
    return result
