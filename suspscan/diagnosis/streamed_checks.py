"""The detectors that read only the conditioned signals, in pieces: each a class with
explicit state that takes :class:`~suspscan.diagnosis.streaming.SignalsPiece` blocks in
grid order (``None`` ends the log) and returns the flags that are final so far, as
:class:`FlagBlock` runs in grid order. Over a log, the blocks' flags concatenated equal
the whole-log function's result on the whole :class:`~suspscan.diagnosis.conditioning.Signals`
exactly (``np.array_equal``), whatever the pieces' sizes:

- :class:`LimitCheckStream`: :func:`~suspscan.diagnosis.baselines.limit_check`;
- :class:`SpikeStream`: :func:`~suspscan.diagnosis.detectors.spike_flags`;
- :class:`RateOfChangeStatisticStream` and :class:`RateOfChangeStream`:
  :func:`~suspscan.diagnosis.detectors.rate_of_change` and its flags;
- :class:`HoldStream`: :func:`~suspscan.diagnosis.detectors.hold_flags` (dropouts);
- :class:`FlatLineStream`: :func:`~suspscan.diagnosis.detectors.flat_line_flags`;
- :class:`NoiseStream`: :func:`~suspscan.diagnosis.detectors.noise_density` and
  :func:`~suspscan.diagnosis.detectors.noise_reading` (window estimates, not flags).

Every one works segment by segment (the runs of valid samples), anchored at each
segment's first sample as the whole-log functions are, and holds only its look-back and
look-ahead (``docs/site/streaming.md`` §2.5, §2.7, §4): the flat-line window (0.2 s)
either side, one spike block (1 s) and 2 samples, two rate blocks (2 s), 0.5 s and a
few samples either side of a run of one value, and for the noise test a block of
spectrogram frames and the windows of a frame count's group. A run of one value is held
as its start and value however long it lasts. The values are selections (medians,
maxima) and the same elementwise arithmetic as the whole-log code on the same operands,
in the same partitions where the result depends on them (the noise test's), so they are
bit-identical rather than close.

One difference of principle: :func:`~suspscan.diagnosis.detectors.spike_flags` takes
``np.nanmedian`` for a whole segment when any prediction error in it is not finite, which
a stream cannot know ahead; the stream takes ``np.median``, the same on finite samples,
which a valid segment holds (conditioning drops NaN and infinities, and interpolates
between finite samples).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.ndimage

from suspscan.diagnosis import detectors
from suspscan.diagnosis.baselines import (
    FLATLINE_S,
    FLATLINE_TOLERANCE,
    RATE_FULL_SCALES_PER_S,
    LimitCheck,
)
from suspscan.diagnosis.detectors import (
    HOLD_MIN_S,
    HOLD_MIN_SAMPLES,
    RATE_BLOCK_MIN,
    RATE_BLOCK_S,
    RATE_FLOOR_JERK,
    RATE_LOCAL_RANK,
    RATE_LOCAL_STEPS,
    RATE_OF_CHANGE_THRESHOLD,
    SPIKE_JERK,
    SPIKE_MIN,
    SPIKE_SIGMAS,
    SPIKE_STEPS,
    SPIKE_SYMMETRY,
    NoiseEstimate,
    NoiseReading,
    hold_neighbours,
    largest_around,
    run_context,
    run_evidence,
)
from suspscan.diagnosis.streaming import SignalsPiece

LIMIT_FIELDS = ("range", "flatline", "rate", "beyond")
"""The order of :class:`LimitCheckStream`'s flags along their second axis."""


@dataclass(frozen=True)
class FlagBlock:
    """A detector's per-sample output from grid index ``start``: flags (L, 2) bool (one
    column per sensor), or what the whole-log function gives per sample (the
    rate-of-change statistic (L, 2) float, the limit checks (L, 4, 2) bool). A long span
    of one value in both columns may come as a read-only broadcast array (no memory)."""

    start: int
    flags: np.ndarray


def _slice(piece: SignalsPiece, a: int, b: int) -> SignalsPiece:
    return SignalsPiece(piece.start + a, piece.time_s[a:b], piece.accel[a:b], piece.valid[a:b],
                        piece.clipped[a:b], piece.over_range[a:b])  # fmt: skip


class _Segmented:
    """The common part: a piece split into its runs of valid samples (the segments,
    which may span pieces), each fed to the subclass's segment hooks, and the invalid
    samples between them given their (final) output at once, after the segment before
    them has closed, so the output stays in grid order."""

    def __init__(self) -> None:
        self._open = False

    def add(self, piece: SignalsPiece | None) -> list[FlagBlock]:
        """Flags now final, in grid order; ``None`` ends the log."""
        if piece is None:
            return self._close()
        out: list[FlagBlock] = []
        edges = np.diff(np.concatenate([[0], piece.valid.astype(np.int8), [0]]))
        starts, stops = np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()
        cursor, n = 0, len(piece.valid)
        for a, b in zip(starts, stops, strict=True):
            if a > cursor:  # invalid samples end the open segment
                out += self._close()
                out.append(self._invalid(_slice(piece, cursor, a)))
            if not self._open:
                self._open = True
                self._begin(piece.start + a)
            out += self._feed(_slice(piece, a, b))
            if b < n:
                out += self._close()
            cursor = b
        if cursor < n:
            out += self._close()
            out.append(self._invalid(_slice(piece, cursor, n)))
        return [block for block in out if len(block.flags)]

    def _close(self) -> list[FlagBlock]:
        if not self._open:
            return []
        self._open = False
        return self._end()

    def _begin(self, start: int) -> None:
        """A segment opens at grid index ``start``."""
        raise NotImplementedError

    def _feed(self, piece: SignalsPiece) -> list[FlagBlock]:
        """More valid samples of the open segment."""
        raise NotImplementedError

    def _end(self) -> list[FlagBlock]:
        """The open segment ended after its last fed sample: everything left."""
        raise NotImplementedError

    def _invalid(self, piece: SignalsPiece) -> FlagBlock:
        """The output on invalid samples."""
        raise NotImplementedError


class LimitCheckStream(_Segmented):
    """:func:`~suspscan.diagnosis.baselines.limit_check` in pieces: flags (L, 4, 2),
    :data:`LIMIT_FIELDS` along the second axis (:func:`limit_checks` makes the two
    :class:`LimitCheck` of them). The range and beyond flags are the piece's own, the
    rate flag needs the sample before; the flat line holds the 0.2 s window behind each
    sample (the running extremes) and the one ahead of it (a still window marks the
    samples behind its end). ``ranges``: the full scales [m/s^2]."""

    def __init__(self, sample_rate: float, quanta: tuple[float | None, float | None], ranges: tuple[float, float]):
        super().__init__()
        self.sample_rate = sample_rate
        self.n_flat = max(2, int(round(FLATLINE_S * sample_rate)))
        self.jump = np.array([RATE_FULL_SCALES_PER_S * ranges[0], RATE_FULL_SCALES_PER_S * ranges[1]])

    def _begin(self, start: int) -> None:
        self.next = start  # grid index of the first sample not yet given out
        self.seen = 0  # the segment's samples so far
        self.tail = np.empty((0, 2))  # its last n_flat - 1 samples, for the running extremes
        self.still = np.empty((0, 2), dtype=bool)  # per sample not given out: a still window ends there
        self.other = np.empty((0, 4, 2), dtype=bool)  # and its range, rate and beyond flags

    def _feed(self, piece: SignalsPiece) -> list[FlagBlock]:
        x, m = piece.accel, len(piece.accel)
        flags = np.zeros((m, 4, 2), dtype=bool)
        flags[:, 0] = piece.clipped
        flags[:, 3] = piece.over_range
        # A step into each sample beyond the limit; none into the segment's first.
        z = np.concatenate([self.tail, x])
        behind = len(self.tail)
        if behind:
            flags[:, 2] = np.abs(np.diff(z[behind - 1 :], axis=0)) * self.sample_rate > self.jump
        elif m > 1:
            flags[1:, 2] = np.abs(np.diff(x, axis=0)) * self.sample_rate > self.jump
        # Peak-to-peak over the window ending at each sample: a selection, so the same
        # values over any span that holds the window.
        n = self.n_flat
        still = np.zeros((len(z), 2), dtype=bool)
        if len(z) >= n:
            hi = scipy.ndimage.maximum_filter1d(z, n, axis=0, origin=(n - 1) // 2)
            lo = scipy.ndimage.minimum_filter1d(z, n, axis=0, origin=(n - 1) // 2)
            still[n - 1 :] = (hi[n - 1 :] - lo[n - 1 :]) < FLATLINE_TOLERANCE
        self.seen += m
        self.tail = z[-(n - 1) :] if n > 1 else z[:0]
        self.still = np.concatenate([self.still, still[behind:]])
        self.other = np.concatenate([self.other, flags])
        # A sample is marked when a still window ends within n samples from it: final
        # once n - 1 more samples have come.
        return self._give(len(self.still) - (n - 1))

    def _end(self) -> list[FlagBlock]:
        return self._give(len(self.still))

    def _give(self, count: int) -> list[FlagBlock]:
        if count <= 0:
            return []
        n, still = self.n_flat, self.still
        c = np.concatenate([np.zeros((1, 2), dtype=np.int64), np.cumsum(still, axis=0)])
        i = np.arange(count)
        flags = self.other[:count].copy()
        flags[:, 1] = (c[np.minimum(i + n, len(still))] - c[i]) > 0
        block = FlagBlock(self.next, flags)
        self.next += count
        self.still, self.other = still[count:], self.other[count:]
        return [block]

    def _invalid(self, piece: SignalsPiece) -> FlagBlock:
        flags = np.zeros((len(piece.valid), 4, 2), dtype=bool)
        flags[:, 0] = piece.clipped
        flags[:, 3] = piece.over_range
        return FlagBlock(piece.start, flags)


def limit_checks(flags: np.ndarray) -> tuple[LimitCheck, LimitCheck]:
    """The two sensors' :class:`LimitCheck` of :class:`LimitCheckStream`'s flags
    (N, 4, 2) gathered over a log."""
    checks = [LimitCheck(*(np.ascontiguousarray(flags[:, j, k]) for j in range(4))) for k in range(2)]
    return checks[0], checks[1]


class _Blocked(_Segmented):
    """A segment's samples held from the first one not yet given out (less a look-back),
    for detectors that judge blocks of samples anchored at the segment's first sample."""

    lookback = 0

    def _begin(self, start: int) -> None:
        self.start = start  # the segment's first grid index
        self.seen = 0  # its samples so far
        self.base = 0  # segment index of x[0]
        self.x = np.empty((0, 2))
        self.done = 0  # segment samples given out

    def _hold(self, piece: SignalsPiece) -> None:
        self.x = np.concatenate([self.x, piece.accel])
        self.seen += len(piece.accel)

    def _drop(self) -> None:
        """Forget the samples before the look-back of the first one not given out."""
        keep = max(0, self.done - self.lookback)
        self.x = self.x[keep - self.base :]
        self.base = keep


class SpikeStream(_Blocked):
    """:func:`~suspscan.diagnosis.detectors.spike_flags` in pieces, flags (L, 2): a 1 s
    block of the segment is judged against its own spread once the block and the two
    samples after it are in (each candidate reads its neighbours at +-1 and +-2)."""

    lookback = 2

    def __init__(self, sample_rate: float, quanta: tuple[float | None, float | None] = (None, None)):
        super().__init__()
        self.n_block = max(8, int(round(sample_rate)))
        self.floor = max(SPIKE_MIN, SPIKE_JERK / sample_rate)

    def _feed(self, piece: SignalsPiece) -> list[FlagBlock]:
        self._hold(piece)
        ready = (self.seen - 2) // self.n_block * self.n_block  # blocks with 2 samples after them
        return self._judge(ready, None) if ready > self.done else []

    def _end(self) -> list[FlagBlock]:
        return self._judge(self.seen, self.seen)

    def _judge(self, upto: int, length: int | None) -> list[FlagBlock]:
        """Flags of the segment samples done..upto (whole blocks, or to the end);
        ``length``: the segment's length once it has ended."""
        a, b, base = self.done, upto, self.base
        flags = np.zeros((b - a, 2), dtype=bool)
        if length is None or length >= 3:
            x = self.x
            # The prediction error of samples a..b-1, as spike_flags forms it; 0 at the
            # segment's first and last samples.
            lo, hi = max(a, 1), b if length is None else min(b, length - 1)
            error = np.zeros((b - a, 2))
            inner = error[lo - a : hi - a]
            np.add(x[lo - 1 - base : hi - 1 - base], x[lo + 1 - base : hi + 1 - base], out=inner)
            inner *= 0.5
            np.subtract(x[lo - base : hi - base], inner, out=inner)
            np.abs(error, out=error)
            n_block = self.n_block
            full = (b - a) // n_block * n_block
            mad = np.empty((-(-(b - a) // n_block), 2))
            mad[: full // n_block] = np.median(error[:full].reshape(-1, n_block, 2), axis=1)
            if full < b - a:  # the segment's last block is short
                mad[-1] = np.median(error[full:], axis=0)
            limit = np.maximum(SPIKE_SIGMAS * (1.4826 * mad), self.floor)
            over = np.repeat(limit, n_block, axis=0)[: b - a] < error
            rows, cols = np.nonzero(over)
            rows = rows + a  # segment indices
            last = (length if length is not None else self.seen) - 3
            inside = (rows >= 2) & (rows <= last)
            rows, cols = rows[inside], cols[inside]
            e = error[rows - a, cols]
            xr = rows - base
            across = np.abs(x[xr + 1, cols] - x[xr - 1, cols])
            steps = np.maximum(np.abs(x[xr - 1, cols] - x[xr - 2, cols]), np.abs(x[xr + 2, cols] - x[xr + 1, cols]))
            keep = (across < SPIKE_SYMMETRY * e) & (e > SPIKE_STEPS * steps)
            flags[rows[keep] - a, cols[keep]] = True
        block = FlagBlock(self.start + a, flags)
        self.done = b
        self._drop()
        return [block]

    def _invalid(self, piece: SignalsPiece) -> FlagBlock:
        return FlagBlock(piece.start, np.zeros((len(piece.valid), 2), dtype=bool))


class RateOfChangeStatisticStream(_Blocked):
    """:func:`~suspscan.diagnosis.detectors.rate_of_change` in pieces, the statistic
    (L, 2) [-]: each step over its excitation plus the floor. The excitation takes the
    median step of the step's 1 s block and of the blocks either side, so a block is
    final once the block after it is complete (or the segment has ended); the third
    largest of the 7 steps around reads 3 steps either side."""

    lookback = 4  # samples: the 3 steps before the first step not given out

    def __init__(self, sample_rate: float, quanta: tuple[float | None, float | None]):
        super().__init__()
        self.n_block = max(RATE_BLOCK_MIN, int(round(RATE_BLOCK_S * sample_rate)))
        self.floor = np.array([RATE_FLOOR_JERK / sample_rate + (q or 0.0) for q in quanta])

    def _begin(self, start: int) -> None:
        super()._begin(start)
        self.medians = np.empty((0, 2))  # block medians from block done // n_block - 1 on
        self.first_block = 0  # the block of medians[0]

    def _feed(self, piece: SignalsPiece) -> list[FlagBlock]:
        self._hold(piece)
        complete = (self.seen - 1) // self.n_block  # blocks of steps wholly in
        return self._give((complete - 1) * self.n_block, False)

    def _end(self) -> list[FlagBlock]:
        return self._give(max(self.seen - 1, 0), True)

    def _give(self, upto: int, ended: bool) -> list[FlagBlock]:
        """The statistic at the samples after steps done..upto-1 (the segment's first
        sample, 0, with its first step)."""
        if upto <= self.done and not (ended and self.done == 0):
            return []
        n_block, n_steps = self.n_block, self.seen - 1
        a, b = self.done, max(upto, self.done)
        x = self.x
        # The steps held: step j (into sample j + 1) for j >= base.
        step = np.abs(np.diff(x, axis=0))  # step[i]: segment step base + i
        # Medians of every block known and not yet taken.
        have = self.first_block + len(self.medians)
        whole = n_steps // n_block
        new = []
        for blk in range(have, whole):
            part = step[blk * n_block - self.base : (blk + 1) * n_block - self.base]
            new.append([np.median(part[:, k]) for k in range(2)])
        if ended and whole * n_block < n_steps:
            part = step[whole * n_block - self.base : n_steps - self.base]
            new.append([np.nanmedian(part[:, k]) for k in range(2)])
        if new:
            self.medians = np.concatenate([self.medians, np.array(new)])
        out = np.zeros((b - a + (1 if a == 0 else 0), 2))
        if b > a:
            blocks = np.arange(a // n_block, -(-b // n_block))
            m = self.medians
            mid = m[blocks - self.first_block]
            wide = mid.copy()
            prev = blocks - 1 - self.first_block
            np.maximum(wide, m[np.maximum(prev, 0)], out=wide, where=(prev >= 0)[:, None])
            nxt = blocks + 1 - self.first_block
            np.maximum(wide, m[np.minimum(nxt, len(m) - 1)], out=wide, where=(nxt < len(m))[:, None])
            per_step = np.repeat(wide, n_block, axis=0)[a - blocks[0] * n_block : b - blocks[0] * n_block]
            lo, hi = max(0, a - 3), min(n_steps, b + 3)
            for k in range(2):
                local = largest_around(step[lo - self.base : hi - self.base, k], RATE_LOCAL_RANK, RATE_LOCAL_STEPS)
                np.maximum(per_step[:, k], local[a - lo : b - lo], out=per_step[:, k])
            per_step += self.floor
            out[len(out) - (b - a) :] = step[a - self.base : b - self.base] / per_step
        block = FlagBlock(self.start + (a + 1 if a > 0 else 0), out)
        self.done = b
        # Keep the median of the block before the first step not given out, and on.
        first = max(0, b // n_block - 1)
        self.medians = self.medians[first - self.first_block :]
        self.first_block = first
        self._drop()
        return [block]

    def _invalid(self, piece: SignalsPiece) -> FlagBlock:
        return FlagBlock(piece.start, np.zeros((len(piece.valid), 2)))


class RateOfChangeStream:
    """:func:`~suspscan.diagnosis.detectors.rate_of_change_flags` of the streamed
    statistic, flags (L, 2)."""

    def __init__(
        self,
        sample_rate: float,
        quanta: tuple[float | None, float | None],
        threshold: float = RATE_OF_CHANGE_THRESHOLD,
    ):
        self.statistic = RateOfChangeStatisticStream(sample_rate, quanta)
        self.threshold = threshold

    def add(self, piece: SignalsPiece | None) -> list[FlagBlock]:
        """Flags now final, in grid order; ``None`` ends the log."""
        return [FlagBlock(b.start, b.flags > self.threshold) for b in self.statistic.add(piece)]


# -- runs of one value: the dropout and flat-line tests ----------------------------------

BROADCAST_MIN = 4096
"""A span of this many samples or more on which both columns hold one value is given out
as a broadcast (zero-stride) array, so that a run of one value hours long costs no
memory in the output either. [-]"""


class _Lane:
    """One column's output, pushed in order as runs of one value (start, value) and
    taken out up to a position: the state of a column whose other column still waits."""

    def __init__(self) -> None:
        self.starts = np.empty(0, dtype=np.int64)
        self.values = np.empty(0, dtype=bool)
        self.end = 0  # the next grid index to push

    def push(self, a: int, b: int, value: bool | np.ndarray) -> None:
        """Samples [a, b) hold ``value`` (one, or an array of b - a)."""
        assert a == self.end, (a, self.end)
        if b <= a:
            return
        if isinstance(value, np.ndarray):
            cut = np.flatnonzero(value[1:] != value[:-1]) + 1
            starts, values = np.concatenate([[0], cut]) + a, value[np.concatenate([[0], cut])]
        else:
            starts, values = np.array([a]), np.array([bool(value)])
        if len(self.values) and self.values[-1] == values[0]:
            starts, values = starts[1:], values[1:]  # the last run goes on
        self.starts = np.concatenate([self.starts, starts])
        self.values = np.concatenate([self.values, values])
        self.end = b

    def at(self, points: np.ndarray) -> np.ndarray:
        """The values at grid indices ``points`` (all before ``end``)."""
        return self.values[np.searchsorted(self.starts, points, side="right") - 1]

    def drop(self, upto: int) -> None:
        """Forget the runs wholly before ``upto``."""
        keep = max(0, int(np.searchsorted(self.starts, upto, side="right")) - 1)
        self.starts, self.values = self.starts[keep:], self.values[keep:]


def _emit(lanes: list[_Lane], start: int, stop: int, combine) -> list[FlagBlock]:
    """The two columns' output over [start, stop) from their lanes (``combine`` of the
    lanes' values (spans, lanes) to (spans, 2)), as blocks: long spans of one value in
    both columns as broadcast arrays, the rest dense."""
    if stop <= start:
        return []
    inner = [lane.starts[(lane.starts > start) & (lane.starts < stop)] for lane in lanes]
    edges = np.unique(np.concatenate([[start], *inner]))
    values = combine(np.column_stack([lane.at(edges) for lane in lanes]))
    lengths = np.diff(np.concatenate([edges, [stop]]))
    out: list[FlagBlock] = []
    long = np.flatnonzero(lengths >= BROADCAST_MIN)
    done = 0  # spans given out
    for j in [*long.tolist(), len(edges)]:
        if j > done:  # the short spans before: dense
            dense = np.repeat(values[done:j], lengths[done:j], axis=0)
            out.append(FlagBlock(int(edges[done]), dense))
        if j < len(edges):
            out.append(FlagBlock(int(edges[j]), np.broadcast_to(values[j], (int(lengths[j]), 2))))
        done = j + 1
    for lane in lanes:
        lane.drop(stop)
    return out


@dataclass
class _Run:
    """A run of one value of at least ``HOLD_MIN_S`` in a segment (segment indices)."""

    a: int
    value: float
    before: tuple[np.ndarray, np.ndarray]  # x and in-run over [max(0, a - m - 2), a)
    touch_prev: bool  # the run before ends at a - 1
    n: int = 0  # its samples so far
    b: int | None = None  # the last sample, once the run has ended
    given: bool = False  # passed in the output (decided, or of no matter to it)
    evidence: tuple[bool, bool, bool] | None = None  # run_evidence: big in, big out, noisy
    unlikely: bool | None = None
    clipped: np.ndarray | None = None  # of its samples, for a short run


class _ChannelRuns:
    """One channel's runs of equal samples in the open segment, judged by
    :func:`~suspscan.diagnosis.detectors.unlikely_runs`'s rules as their neighbours come in.

    The samples are held as runs of one value (start, length, value): a float channel's
    last m + 2 samples an entry each, a run of one value hours long a single entry. A run's
    evidence (:func:`~suspscan.diagnosis.detectors.run_evidence`) reads m + 2 samples
    before it, m + 2 after it (and whether those lie in runs), and min(b - a, m) of its
    own: it is computed on exactly those, with the run cut to m + 1 samples, so with the
    same operands as the whole-log loop. A run sharing a step with the next or previous
    run waits for that run's evidence too."""

    def __init__(self, sample_rate: float, quantum: float | None, clipped_tail: int) -> None:
        self.q = quantum
        self.shortest = max(HOLD_MIN_SAMPLES, int(math.ceil(HOLD_MIN_S * sample_rate)))
        self.m = hold_neighbours(sample_rate)
        self.clipped_tail = clipped_tail  # clipped flags kept for a run's samples

    def begin(self) -> None:
        self.seen = 0
        self.e_start = np.empty(0, dtype=np.int64)  # entries: runs of one value, the last one open
        self.e_len = np.empty(0, dtype=np.int64)
        self.e_val = np.empty(0)
        self.registered = -1  # start of the last entry registered as a run
        self.runs: list[_Run] = []  # not yet given out or decided, and the one before them
        self.ended = False
        self.clip = np.empty(0, dtype=bool)  # the last clipped flags
        self.clip_at = 0

    def feed(self, x: np.ndarray, clipped: np.ndarray) -> None:
        cut = np.flatnonzero(x[1:] != x[:-1]) + 1
        starts = np.concatenate([[0], cut])
        lengths = np.diff(np.concatenate([starts, [len(x)]]))
        values = x[starts]
        starts = starts + self.seen
        if len(self.e_len) and self.e_val[-1] == values[0]:  # the open entry goes on
            self.e_len[-1] += lengths[0]
            starts, lengths, values = starts[1:], lengths[1:], values[1:]
        self.e_start = np.concatenate([self.e_start, starts])
        self.e_len = np.concatenate([self.e_len, lengths])
        self.e_val = np.concatenate([self.e_val, values])
        self.clip = np.concatenate([self.clip, clipped])[-(self.clipped_tail + len(x)) :]
        self.seen += len(x)
        self.clip_at = self.seen - len(self.clip)
        self._advance()

    def end(self) -> None:
        self.ended = True
        self._advance()

    def _resolved_len(self, j: int) -> bool:
        """Whether entry j is known to be a run or not."""
        return self.ended or j < len(self.e_len) - 1 or self.e_len[j] >= self.shortest

    def _expand(self, p0: int, p1: int) -> tuple[np.ndarray, np.ndarray]:
        """The samples [p0, p1) and whether each lies in a run, from the entries."""
        if p1 <= p0:
            return np.empty(0), np.empty(0, dtype=bool)
        j0 = int(np.searchsorted(self.e_start, p0, side="right")) - 1
        j1 = int(np.searchsorted(self.e_start, p1 - 1, side="right"))
        s, n = self.e_start[j0:j1], self.e_len[j0:j1]
        lo, hi = np.maximum(s, p0), np.minimum(s + n, p1)
        x = np.repeat(self.e_val[j0:j1], hi - lo)
        in_run = np.repeat(n >= self.shortest, hi - lo)
        return x, in_run

    def _advance(self) -> None:
        m = self.m
        # New runs: entries that reached the shortest length, in order.
        new = np.flatnonzero((self.e_len >= self.shortest) & (self.e_start > self.registered))
        for j in new.tolist():
            a = int(self.e_start[j])
            before = self._expand(max(0, a - m - 2), a)
            prev = self.runs[-1] if self.runs else None
            touch = prev is not None and prev.b is not None and prev.b + 1 == a
            self.runs.append(_Run(a, float(self.e_val[j]), before, touch))
            self.registered = a
        # Lengths, and ends: a run's entry closed (or the segment ended).
        for r in self.runs:
            if r.b is None:
                j = int(np.searchsorted(self.e_start, r.a))
                r.n = int(self.e_len[j])
                if j < len(self.e_len) - 1 or self.ended:
                    r.b = r.a + r.n - 1
                    if r.n < self.clipped_tail:  # within the clipped flags kept, by their length
                        assert r.a >= self.clip_at
                        r.clipped = self.clip[r.a - self.clip_at : r.b + 1 - self.clip_at]
        # Evidence, once the samples after a run (and whether they lie in runs) are in.
        for r in self.runs:
            if r.evidence is not None or r.b is None:
                continue
            if self.q is None:  # a float channel: every run is a dropout
                r.evidence = (False, False, True)
                continue
            last = r.b + m + 1  # the last sample read
            if not self.ended:
                if self.seen <= last:
                    continue
                if not self._resolved_len(int(np.searchsorted(self.e_start, last, side="right")) - 1):
                    continue
            after = self._expand(r.b + 1, min(last + 1, self.seen))
            own = min(r.n, m + 1)  # of the run itself only min(b - a, m) is read
            x = np.concatenate([r.before[0], np.full(own, r.value), after[0]])
            in_run = np.concatenate([r.before[1], np.ones(own, dtype=bool), after[1]])
            ordinary, curve = run_context(x, in_run)
            a = len(r.before[0])
            r.evidence = run_evidence(x, ordinary, curve, a, a + own - 1, self.q, m)
        # Decisions: the rules of unlikely_runs, with the neighbours' steps.
        for i, r in enumerate(self.runs):
            if r.unlikely is not None or r.evidence is None:
                continue
            big_in, big_out, noisy = r.evidence
            before = big_in
            if big_in and r.touch_prev and i > 0:
                prev = self.runs[i - 1].evidence
                if prev is None:
                    continue
                before = not prev[0]
            after = big_out
            if big_out and i + 1 < len(self.runs) and self.runs[i + 1].touch_prev:
                nxt = self.runs[i + 1].evidence
                if nxt is None:
                    continue
                after = not nxt[1]
            # (Without a run registered after it, none touches it: the samples after it
            # that its evidence read are resolved, so such a run would be registered.)
            r.unlikely = noisy or before or after
        # Forget the entries no longer read: before the last m + 2 samples and the
        # samples after the runs still waiting for them.
        need = min(self.seen, int(self.e_start[-1])) - (m + 2)  # the open entry may become a run
        for r in self.runs:
            if r.evidence is None:
                need = min(need, r.a if r.b is None else r.b + 1)
        keep = max(0, int(np.searchsorted(self.e_start, need, side="right")) - 1)
        keep = min(keep, len(self.e_start) - 1)
        self.e_start, self.e_len, self.e_val = self.e_start[keep:], self.e_len[keep:], self.e_val[keep:]

    def decided(self, matters) -> tuple[list[_Run], int]:
        """The runs given out now (decided, those for which ``matters(run)`` in order)
        and the segment index up to which the output is final: the start of the first
        run that matters and is not decided, or of the open entry that may yet become one."""
        out: list[_Run] = []
        final = self.seen
        for r in self.runs:
            if r.given:
                continue
            if matters(r):
                if r.unlikely is None:
                    final = r.a
                    break
                out.append(r)
            r.given = True
        if not self.ended and len(self.e_len) and int(self.e_start[-1]) > self.registered:
            final = min(final, int(self.e_start[-1]))
        # Forget the runs given out and decided, once the next one (which may read its
        # evidence) is decided too.
        while (
            len(self.runs) >= 2
            and self.runs[0].given
            and self.runs[0].unlikely is not None
            and self.runs[1].unlikely is not None
        ):
            self.runs.pop(0)
        return out, final


class HoldStream(_Segmented):
    """:func:`~suspscan.diagnosis.detectors.hold_flags` in pieces, flags (L, 2): a run of
    one value from ``HOLD_MIN_S`` up to the flat-line window, judged once m + 2 samples
    after it are in (m those of ``HOLD_NEIGHBOURS_S``), later where it shares a step with
    a run still open. A run that has reached the flat-line window is no dropout, so its
    samples are final at once however long it lasts."""

    def __init__(self, sample_rate: float, quanta: tuple[float | None, float | None]):
        super().__init__()
        self.longest = int(round(FLATLINE_S * sample_rate))
        self.columns = [_ChannelRuns(sample_rate, q, self.longest) for q in quanta]
        self.lanes = [_Lane(), _Lane()]
        self.emitted = 0

    def add(self, piece: SignalsPiece | None) -> list[FlagBlock]:
        """Flags now final, in grid order; ``None`` ends the log."""
        super().add(piece)
        stop = min(lane.end for lane in self.lanes)
        out = _emit(self.lanes, self.emitted, stop, lambda v: v)
        self.emitted = stop
        return out

    def _begin(self, start: int) -> None:
        self.start = start
        for c in self.columns:
            c.begin()

    def _feed(self, piece: SignalsPiece) -> list[FlagBlock]:
        for k, c in enumerate(self.columns):
            c.feed(piece.accel[:, k], piece.clipped[:, k])
        self._push()
        return []

    def _end(self) -> list[FlagBlock]:
        for c in self.columns:
            c.end()
        self._push()
        return []

    def _push(self) -> None:
        for c, lane in zip(self.columns, self.lanes, strict=True):
            runs, final = c.decided(lambda r: r.n < self.longest)
            for r in runs:
                assert r.b is not None
                a, b = self.start + r.a, self.start + r.b + 1
                lane.push(lane.end, a, False)
                assert r.clipped is not None
                lane.push(a, b, ~r.clipped if r.unlikely else False)
            lane.push(lane.end, self.start + final, False)

    def _invalid(self, piece: SignalsPiece) -> FlagBlock:
        for lane in self.lanes:
            lane.push(piece.start, piece.start + len(piece.valid), False)
        return FlagBlock(piece.start, np.empty((0, 2), dtype=bool))


class FlatLineStream(_Segmented):
    """:func:`~suspscan.diagnosis.detectors.flat_line_flags` in pieces, flags (L, 2): the
    limit check's flat line (:class:`LimitCheckStream`) less the runs of one value of at
    least ``FLATLINE_S`` that a coarse quantum explains. Such a run is judged at its end
    (m + 2 samples after it): until then it is pending state, its start and value, and
    so are the other column's flags (as runs of one value)."""

    def __init__(self, sample_rate: float, quanta: tuple[float | None, float | None]):
        super().__init__()
        self.longest = int(round(FLATLINE_S * sample_rate))
        self.limits = LimitCheckStream(sample_rate, quanta, (math.inf, math.inf))
        self.columns = [
            _ChannelRuns(sample_rate, q, 0) if q is not None and q >= FLATLINE_TOLERANCE else None for q in quanta
        ]
        self.flat = [_Lane(), _Lane()]  # the limit check's flat line
        self.natural = [_Lane(), _Lane()]  # the runs the quantum explains
        self.emitted = 0
        self.sample_rate, self.quanta = sample_rate, quanta
        self.counts, self.longest_run = [0, 0], [0, 0]  # of the runs left to the quantum [-], [samples]

    def notes(self) -> list[str]:
        """:func:`~suspscan.diagnosis.detectors.flat_line_notes`, once the log has ended."""
        return detectors.natural_run_notes(self.counts, self.longest_run, self.sample_rate, self.quanta)

    def add(self, piece: SignalsPiece | None) -> list[FlagBlock]:
        """Flags now final, in grid order; ``None`` ends the log."""
        for block in self.limits.add(piece):
            for k, lane in enumerate(self.flat):
                lane.push(block.start, block.start + len(block.flags), block.flags[:, 1, k])
        super().add(piece)
        lanes = self.flat + self.natural
        stop = min(lane.end for lane in lanes)
        out = _emit(lanes, self.emitted, stop, lambda v: v[:, :2] & ~v[:, 2:])
        self.emitted = stop
        return out

    def _begin(self, start: int) -> None:
        self.start, self.seen = start, 0
        for c in self.columns:
            if c is not None:
                c.begin()

    def _feed(self, piece: SignalsPiece) -> list[FlagBlock]:
        self.seen += len(piece.valid)
        for k, c in enumerate(self.columns):
            if c is not None:
                c.feed(piece.accel[:, k], piece.clipped[:, k])
        self._push()
        return []

    def _end(self) -> list[FlagBlock]:
        for c in self.columns:
            if c is not None:
                c.end()
        self._push()
        return []

    def _push(self) -> None:
        for k, (c, lane) in enumerate(zip(self.columns, self.natural, strict=True)):
            if c is None:  # no quantum, or one finer than the tolerance: nothing natural
                lane.push(lane.end, self.start + self.seen, False)
                continue
            runs, final = c.decided(lambda r: r.b is None or r.n >= self.longest)
            for r in runs:
                assert r.b is not None
                a, b = self.start + r.a, self.start + r.b + 1
                lane.push(lane.end, a, False)
                lane.push(a, b, not r.unlikely)
                if not r.unlikely:
                    self.counts[k] += 1
                    self.longest_run[k] = max(self.longest_run[k], r.n)
            lane.push(lane.end, self.start + final, False)

    def _invalid(self, piece: SignalsPiece) -> FlagBlock:
        for lane in self.natural:
            lane.push(piece.start, piece.start + len(piece.valid), False)
        return FlagBlock(piece.start, np.empty((0, 2), dtype=bool))


# -- the noise test: window estimates ----------------------------------------------------


class _WindowResults:
    """The noise windows of a segment computed and not yet given out, by window index:
    window-rate arrays (40 B a window), since a window of a rare frame count waits for
    its group to the segment's end and holds back those after it."""

    def __init__(self) -> None:
        self.base = 0  # the window index of row 0: the first not given out
        self.state = np.zeros(0, dtype=np.int8)  # 0 waiting, 1 computed, 2 without frames
        self.end = np.empty(0)
        self.white = np.empty((0, 2))
        self.road = np.empty((0, 2))

    def put(self, index: np.ndarray, end: np.ndarray, white: np.ndarray, road: np.ndarray, framed: bool) -> None:
        rows = index - self.base
        need = int(rows.max()) + 1
        if need > len(self.state):  # grow by doubling
            size = max(need, 2 * len(self.state), 64)
            grow = size - len(self.state)
            self.state = np.concatenate([self.state, np.zeros(grow, dtype=np.int8)])
            self.end = np.concatenate([self.end, np.empty(grow)])
            self.white = np.concatenate([self.white, np.empty((grow, 2))])
            self.road = np.concatenate([self.road, np.empty((grow, 2))])
        self.state[rows] = 1 if framed else 2
        self.end[rows], self.white[rows], self.road[rows] = end, white, road

    def take(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The windows with frames from the first not given out up to the first still
        waiting: their ends [s], white and road powers; they are given out."""
        waiting = np.flatnonzero(self.state == 0)
        count = int(waiting[0]) if len(waiting) else len(self.state)
        framed = self.state[:count] == 1
        out = (self.end[:count][framed], self.white[:count][framed], self.road[:count][framed])
        self.base += count
        self.state, self.end = self.state[count:], self.end[count:]
        self.white, self.road = self.white[count:], self.road[count:]
        return out


def arange_values(start: float, step: float, i: np.ndarray) -> np.ndarray:
    """Elements ``i`` of ``np.arange(start, stop, step)`` (any stop beyond them), as
    numpy fills a float range: start, start + step, then start + i * (its second value
    less the first). So a stream computes a range's elements from any index on."""
    delta = (start + step) - start
    out = start + i * delta
    out[i == 1] = start + step
    return out


@dataclass(frozen=True)
class NoiseWindows:
    """The noise test's windows now final, in order: decision times [s], the white
    density (n, 2) and the road's (n, 2) [m/s^2/sqrt(Hz)], as
    :class:`~suspscan.diagnosis.detectors.NoiseEstimate` holds them."""

    time_s: np.ndarray
    density: np.ndarray
    road: np.ndarray


class NoiseStream(_Segmented):
    """:func:`~suspscan.diagnosis.detectors.noise_density` (and, with :meth:`reading`,
    :func:`~suspscan.diagnosis.detectors.noise_reading`) in pieces; :meth:`add` returns
    :class:`NoiseWindows`.

    Bit-identity needs the whole-log code's partitions, which are not per window: the
    spectrogram's frames are computed ``NOISE_FRAME_BLOCK`` at a time from each
    segment's first sample, and the windows of one frame count are taken
    ``NOISE_WINDOW_BLOCK`` at a time in order. Both change bits when changed (measured:
    frame blocks of 1 at 1 kHz change the densities, window groups of 1 at 100 Hz the
    road's; blocks of 3 and 333 frames and groups of 2, 7 and 100 windows did not on
    the fixtures, but that is no proof). So a segment's samples are held until their
    block of frames is complete (4096 frames: 262 144 samples at 1 kHz, 4.2 MB), the
    frames' powers until the windows that read them are in, and a window's own frames
    (17 KB at 1 kHz) until its group is complete: up to ``NOISE_WINDOW_BLOCK - 1``
    windows per frame count (8.5 MB a count at 1 kHz). The window estimates come out in
    order, later than their time by up to a block of frames and a group; a window of a
    rare frame count (the segment's first, say) waits for the segment's end, and the
    results after it wait as window-rate arrays. Traced peak: 44.9 and 47.4 MB at 1 kHz
    over 10 and 60 min, 12.5 to 15.0 MB at 200 Hz over 20 min to 4 h (pieces of 65 536
    samples; the whole-log test took 77.7 MB over 1 h at 1 kHz)."""

    def __init__(self, sample_rate: float, quanta: tuple[float | None, float | None], wheel_hop_hz: float):
        super().__init__()
        self.fs, self.wheel_hop_hz = sample_rate, wheel_hop_hz
        self.setup = detectors.noise_setup(sample_rate, wheel_hop_hz)
        if self.setup is not None:
            band, self.whole, self.frame = self.setup
            self.hop = self.frame // 2
            f = np.fft.rfftfreq(self.frame, 1.0 / sample_rate)
            self.bins = detectors.noise_bins(f, band, self.whole, wheel_hop_hz)
        self.ready: list[NoiseWindows] = []
        self.gathered: list[NoiseWindows] = []

    def add(self, piece: SignalsPiece | None) -> list[NoiseWindows]:  # type: ignore[override]
        """Windows now final, in order; ``None`` ends the log."""
        if self.setup is not None:
            super().add(piece)
        out, self.ready = self.ready, []
        self.gathered += out
        return out

    def estimate(self) -> NoiseEstimate:
        """:func:`~suspscan.diagnosis.detectors.noise_density` of the log, once it has
        ended (the windows are kept: 2 a second)."""
        if self.setup is None:
            return NoiseEstimate(np.empty(0), np.empty((0, 2)), (math.nan, math.nan))
        band, whole, _ = self.setup
        if not self.gathered:
            return NoiseEstimate(np.empty(0), np.empty((0, 2)), band, whole_band=whole, road=np.empty((0, 2)))
        cat = [np.concatenate([getattr(w, name) for w in self.gathered]) for name in ("time_s", "density", "road")]
        return NoiseEstimate(cat[0], cat[1], band, whole_band=whole, road=cat[2])

    def reading(
        self, limits: tuple[float, float], alone: bool = False, scales: dict[str, tuple[float, float]] | None = None
    ) -> NoiseReading:
        """:func:`~suspscan.diagnosis.detectors.noise_reading` of the log, once it has ended."""
        return detectors.noise_reading_of(self.estimate(), limits, alone, scales)

    def _begin(self, start: int) -> None:
        self.t0: float | None = None  # the segment's first grid time [s]
        self.seen = 0
        self.x = np.empty((0, 2))  # samples from segment index x_base on
        self.x_base = 0
        self.power = np.empty((2, len(self.bins[0]), 0))  # frames' power from frame p_base on
        self.p_base = 0
        self.frames = 0  # frames computed
        self.placed = 0  # windows whose frames are taken (or that have none)
        # Per frame count, the windows waiting for their group: (index, end [s], its frames).
        self.pending: dict[int, list[tuple[int, float, np.ndarray]]] = {}
        self.results = _WindowResults()

    def _feed(self, piece: SignalsPiece) -> list[FlagBlock]:
        if self.t0 is None:
            self.t0 = float(piece.time_s[0])
        self.x = np.concatenate([self.x, piece.accel])
        self.seen += len(piece.accel)
        block = detectors.NOISE_FRAME_BLOCK
        while self.seen >= (self.frames + block - 1) * self.hop + self.frame:
            self._frames(block)
        self._windows(ended=False)
        return []

    def _end(self) -> list[FlagBlock]:
        if self.seen < self.fs * detectors.NOISE_WINDOW_S:  # the whole-log test skips such a segment
            return []
        total = (self.seen - self.frame) // self.hop + 1 if self.seen >= self.frame else 0
        if total > self.frames:
            self._frames(total - self.frames)
        self._windows(ended=True)
        return []

    def _frames(self, count: int) -> None:
        """The next ``count`` frames' power, as one of the whole-log spectrogram's blocks."""
        a = self.frames * self.hop - self.x_base
        b = (self.frames + count - 1) * self.hop + self.frame - self.x_base
        _, _, p = detectors.spectrogram(self.x[a:b].T, self.fs, self.frame)
        self.power = np.concatenate([self.power, p], axis=2)
        self.frames += count
        keep = self.frames * self.hop  # the next block's first sample
        self.x, self.x_base = self.x[keep - self.x_base :], keep

    def _windows(self, ended: bool) -> None:
        fs, frame, hop = self.fs, self.frame, self.hop
        window_s, hop_s = detectors.NOISE_WINDOW_S, detectors.NOISE_HOP_S
        # The windows not yet placed that exist so far, and the ends of the frames from
        # p_base that exist: the whole segment's np.arange values from there.
        stop = self.seen / fs + 1e-9  # the whole-log arange's stop, for this many samples
        more = max(0, int((stop - window_s) / hop_s) + 2 - self.placed)
        ends = arange_values(window_s, hop_s, np.arange(self.placed, self.placed + more))
        ends = ends[ends < stop]
        avail = (self.seen - frame) // hop + 1 if self.seen >= frame else 0
        tau = arange_values(frame / 2, float(frame - hop), np.arange(self.p_base, avail)) / float(fs)
        frame_end = tau + frame / (2 * fs)
        # Frames before p_base end before every window here begins: the counts add on.
        lo = self.p_base + np.searchsorted(frame_end, ends - window_s, side="right")
        hi = self.p_base + np.searchsorted(frame_end, ends + 1e-9, side="right")
        lower, upper, hop_band, fall = self.bins
        j = 0
        while j < len(ends) and hi[j] <= self.frames:
            w, count = self.placed + j, int(hi[j] - lo[j])
            if count > 0:
                part = self.power[:, :, lo[j] - self.p_base : hi[j] - self.p_base].copy()
                self.pending.setdefault(count, []).append((w, float(ends[j]), part))
            else:
                self.results.put(np.array([w]), np.array([np.nan]), np.full((1, 2), np.nan), np.zeros((1, 2)), False)
            j += 1
        self.placed += j
        # Each frame count's windows in groups of NOISE_WINDOW_BLOCK in order, the last
        # one shorter at the segment's end: the whole-log test's groups.
        size = detectors.NOISE_WINDOW_BLOCK
        for count, waiting in list(self.pending.items()):
            while len(waiting) >= size or (ended and waiting):
                group, waiting = waiting[:size], waiting[size:]
                p = np.stack([part for _, _, part in group], axis=2)  # (2, bins, windows, frames)
                white, road = detectors.noise_windows(p, lower, upper, hop_band, fall, self.whole)
                road = np.broadcast_to(road, white.shape)  # one column for both where the whole band is read
                index = np.array([w for w, _, _ in group])
                self.results.put(index, np.array([end for _, end, _ in group]), white, road, True)
            self.pending[count] = waiting
        # Forget the frames no window still to come reads.
        if j < len(ends):
            first = int(lo[j])
        else:
            next_end = window_s + self.placed * hop_s
            first = self.p_base + int(np.searchsorted(frame_end, next_end - window_s, side="right"))
        first = max(self.p_base, min(first - 1, self.frames))
        self.power = self.power[:, :, first - self.p_base :]
        self.p_base = first
        # The windows decided, in order.
        ends_s, white, road = self.results.take()
        if len(ends_s):
            assert self.t0 is not None
            density = np.sqrt(np.clip(white, 0.0, None))
            self.ready.append(NoiseWindows(self.t0 + ends_s - 1.0 / fs, density, np.sqrt(road)))

    def _invalid(self, piece: SignalsPiece) -> FlagBlock:
        return FlagBlock(piece.start, np.empty((0, 2), dtype=bool))
