"""The detectors that read only the conditioned signals, in pieces: each a class with
explicit state that takes :class:`~suspscan.diagnosis.streaming.SignalsPiece` blocks in
grid order (``None`` ends the log) and returns the flags that are final so far, as
:class:`FlagBlock` runs in grid order. Over a log, the blocks' flags concatenated equal
the whole-log function's result on the whole :class:`~suspscan.diagnosis.conditioning.Signals`
exactly (``np.array_equal``), whatever the pieces' sizes:

- :class:`LimitCheckStream`: :func:`~suspscan.diagnosis.baselines.limit_check`;
- :class:`SpikeStream`: :func:`~suspscan.diagnosis.detectors.spike_flags`;
- :class:`RateOfChangeStatisticStream` and :class:`RateOfChangeStream`:
  :func:`~suspscan.diagnosis.detectors.rate_of_change` and its flags.

Every one works segment by segment (the runs of valid samples), anchored at each
segment's first sample as the whole-log functions are, and holds only its look-back and
look-ahead (``docs/site/streaming.md`` §2.5, §2.7, §4): the flat-line window (0.2 s)
either side, one spike block (1 s) and 2 samples, two rate blocks (2 s). The values are
selections (medians, maxima) and the same elementwise arithmetic as the whole-log code,
on the same operands, so they are bit-identical rather than close.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.ndimage

from suspscan.diagnosis.baselines import (
    FLATLINE_S,
    FLATLINE_TOLERANCE,
    RATE_FULL_SCALES_PER_S,
    LimitCheck,
)
from suspscan.diagnosis.detectors import (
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
    _largest_around,
)
from suspscan.diagnosis.streaming import SignalsPiece

LIMIT_FIELDS = ("range", "flatline", "rate", "beyond")
"""The order of :class:`LimitCheckStream`'s flags along their second axis."""


@dataclass(frozen=True)
class FlagBlock:
    """A detector's per-sample output from grid index ``start``: flags (L, 2) bool (one
    column per sensor), or what the whole-log function gives per sample (the
    rate-of-change statistic (L, 2) float, the limit checks (L, 4, 2) bool)."""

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
                local = _largest_around(step[lo - self.base : hi - self.base, k], RATE_LOCAL_RANK, RATE_LOCAL_STEPS)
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
