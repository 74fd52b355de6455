"""A corner's :class:`~suspscan.diagnosis.series.ReportSeries` from a log read in pieces
(issue 29): what the reports draw, equal to :func:`~suspscan.diagnosis.series.report_series`
of the whole-log diagnosis, bit for bit, in memory bounded by the pieces' lag and the
kept samples, not by the log.

:class:`SeriesCapture` watches one pass of the streamed stages
(:func:`~suspscan.diagnosis.streaming.read_pass`, a
:class:`~suspscan.diagnosis.streaming.PassObserver`) once the intervals are known. The
three streams it sees lag one another (the judge stage holds blocks the residual stage
has given), so it lines them up by grid index and takes the six series a block at a time
in grid order:

- each envelope column's running minimum and maximum, of the finite values, the first
  index of equal extremes (``series.column_extremes``), with the six series' values at
  that index, so that the kept rows need no second read;
- every sample of the plot's detail windows and of the PDF's zooms, whose grid ranges
  follow from the intervals before the pass;
- each interval's running peak |scaled, low-passed residual| (``series.interval_peaks``).
"""

from __future__ import annotations

import warnings

import numpy as np

from suspscan.datatypes import SENSORS
from suspscan.diagnosis.series import (
    ENVELOPE_COLUMNS,
    ENVELOPES,
    MAX_ZOOM_S,
    SERIES_NAMES,
    ZOOM_PAD_S,
    ReportSeries,
    Zoom,
    detail_spans_of,
    detail_windows,
    zoom_spans,
)
from suspscan.diagnosis.streaming import JudgeBlock, ResidualPiece, SignalsPiece, StreamedConditioning, grid_index
from suspscan.diagnosis.verdict import Intervals

COLUMN = {"a_s": ("accel", 0), "a_u": ("accel", 1), "r1": ("judged", 0), "r2": ("judged", 1),
          "r1_low": ("lowpassed", 0), "r2_low": ("lowpassed", 1)}  # fmt: skip
"""Each series of :data:`~suspscan.diagnosis.series.SERIES_NAMES`: the stream and column
it comes from (its magnitude for the residuals)."""


class _Source:
    """One stream's blocks by grid index, until the lined-up blocks take them."""

    def __init__(self, width: int) -> None:
        self.blocks: list[tuple[int, np.ndarray]] = []
        self.width = width
        self.end = 0  # every grid index below is given (or known to be NaN)

    def add(self, start: int, x: np.ndarray) -> None:
        if len(x):
            self.blocks.append((start, x))
            self.end = max(self.end, start + len(x))

    def take(self, lo: int, hi: int) -> np.ndarray:
        """Grid indices [lo, hi) (NaN where no block gave them), the blocks below ``hi`` let go."""
        out = np.full((hi - lo, self.width), np.nan)
        kept = []
        for start, x in self.blocks:
            a, b = max(lo, start), min(hi, start + len(x))
            if a < b:
                out[a - lo : b - lo] = x[a - start : b - start].reshape(b - a, self.width)
            if start + len(x) > hi:
                kept.append((start, x))
        self.blocks = kept
        return out


class _Extremes:
    """The running envelope of one series at one column count: per column, the minimum
    and the maximum finite value and the first index of each, with every series' value
    and the time there."""

    def __init__(self, columns: int) -> None:
        self.value = np.full((2, columns), np.nan)  # [minimum, maximum] by column
        self.index = np.full((2, columns), -1, dtype=np.int64)
        self.rows = np.full((2, columns, len(SERIES_NAMES) + 1), np.nan)  # the series and the time

    def add(self, x: np.ndarray, column: np.ndarray, first: np.ndarray, block: np.ndarray, lo: int) -> None:
        """Block values ``x`` at grid indices ``lo + arange(len(x))`` in ``column``; ``first``
        the block's first row of each of its columns; ``block`` (L, 7) every series and the time."""
        x = np.where(np.isfinite(x), x, np.nan)
        cols = column[first]
        counts = np.diff(np.append(first, len(x)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a column of NaN only
            extremes = (np.fmin.reduceat(x, first), np.fmax.reduceat(x, first))
        for side, best in enumerate(extremes):
            at = x == np.repeat(best, counts)  # False at NaN
            row = np.minimum.reduceat(np.where(at, np.arange(len(x)), len(x)), first)
            old = self.value[side, cols]
            better = np.isfinite(best) & (np.isnan(old) | ((best < old) if side == 0 else (best > old)))
            c, r = cols[better], row[better]
            self.value[side, c] = best[better]
            self.index[side, c] = lo + r
            self.rows[side, c] = block[r]


class SeriesCapture:
    """The observer of one streamed pass that gathers a corner's
    :class:`~suspscan.diagnosis.series.ReportSeries`, given the whole log's ``intervals``
    (every detector's, by sensor, as in ``Diagnosis.intervals``)."""

    def __init__(self, stream: StreamedConditioning, intervals: dict[str, dict[str, Intervals]]) -> None:
        self.stream, self.intervals = stream, intervals
        n, fs = stream.n, stream.sample_rate
        segments = stream.segments or []
        self.segment_starts = np.array([a for a, _ in segments], dtype=np.int64)
        self.first_s = float(stream.start_s + 0 / fs) if n else 0.0
        self.last_s = float((stream.start_s + np.arange(n - 1, n) / fs)[0]) if n else 0.0
        # The columns' edges, as series.column_starts draws them over the grid's times.
        self.edges = {columns: np.linspace(self.first_s, self.last_s, columns + 1)[:-1] for columns, _ in ENVELOPES}
        self.names: dict[int, list[str]] = {}
        for columns, names in ENVELOPES:  # one envelope per column count and series
            self.names.setdefault(columns, [])
            self.names[columns] += [x for x in names if x not in self.names[columns]]
        self.extremes = {(c, name): _Extremes(c) for c, names in self.names.items() for name in names}
        # Each column's first index and the rows there: the extreme of a column of no
        # finite value (series.column_extremes).
        self.column_start = {c: np.full(c, -1, dtype=np.int64) for c in self.names}
        self.start_rows = {c: np.full((c, len(SERIES_NAMES) + 1), np.nan) for c in self.names}
        spans, self.flagged = detail_spans_of(intervals["verdict"], fs)
        self.spans = spans
        self.detail = [(lo, hi) for lo, hi in (self._range(a, b, "left") for a, b in detail_windows(spans)) if hi > lo]
        self.zooms = []
        for sensor, a, b in zoom_spans(intervals["verdict"]):
            shown = min(b, a + MAX_ZOOM_S)
            lo, hi = self._range(a - ZOOM_PAD_S, shown + ZOOM_PAD_S, "right")
            self.zooms.append(Zoom(sensor, a, b, shown, lo, hi))
        self.every = n <= 2 * ENVELOPE_COLUMNS  # the static figure draws every sample
        self.windows = [(0, n)] if self.every else [*self.detail, *((z.lo, z.hi) for z in self.zooms)]
        self.kept: list[tuple[np.ndarray, np.ndarray]] = []  # (grid indices, (L, 7) rows) of the windows
        # Each interval's peak: its grid range and running maximum.
        self.peak_keys = [(det, s, i) for det, per in intervals.items() for s in SENSORS if s in per
                          for i in range(len(per[s]))]  # fmt: skip
        ranges = [self._range(*intervals[det][s][i], "right") for det, s, i in self.peak_keys]
        self.peak_lo = np.array([a for a, _ in ranges], dtype=np.int64)
        self.peak_hi = np.array([b for _, b in ranges], dtype=np.int64)
        self.peak = np.full(len(ranges), np.nan)
        self.sources = {"accel": _Source(2), "lowpassed": _Source(2), "judged": _Source(2), "time_s": _Source(1)}
        self.done = 0  # grid indices below are taken
        self.ended = False

    def _range(self, a: float, b: float, side: str) -> tuple[int, int]:
        """``searchsorted(t, a, "left")`` and ``searchsorted(t, b, side)`` on the grid's times."""
        lo = grid_index(self.stream, a)
        hi = grid_index(self.stream, b)
        if side == "right" and hi < self.stream.n and self.stream.start_s + hi / self.stream.sample_rate == b:
            hi += 1
        return lo, hi

    def signals(self, piece: SignalsPiece | None) -> None:
        if piece is None:  # the residual and judged blocks of the log's end follow
            self.ended = True
            return
        self.sources["accel"].add(piece.start, piece.accel)
        self.sources["time_s"].add(piece.start, piece.time_s)
        self._advance()

    def residuals(self, pieces: list[ResidualPiece]) -> None:
        for r in pieces:
            self.sources["lowpassed"].add(r.start, r.lowpassed)
        self._advance()

    def judged(self, blocks: list[JudgeBlock]) -> None:
        for b in blocks:
            self.sources["judged"].add(b.judged.start, b.judged.judged)
        self._advance(self.ended)

    def _judged_end(self) -> int:
        """Every grid index below is judged or off the segments (NaN)."""
        end = self.sources["judged"].end
        for a, b in self.stream.segments or []:
            if a <= end < b:
                return end
            if a > end:
                return a
        return self.stream.n

    def _advance(self, last: bool = False) -> None:
        """Take the grid indices every stream has given (``last``: all of them, the log's
        last judged blocks come)."""
        hi = self.stream.n if last else min(self.sources["accel"].end, self.sources["lowpassed"].end,
                                            self._judged_end(), self.stream.n)  # fmt: skip
        if hi > self.done:
            self._block(self.done, hi)
            self.done = hi

    def _block(self, lo: int, hi: int) -> None:
        src = self.sources
        t = src["time_s"].take(lo, hi)[:, 0]
        low = src["lowpassed"].take(lo, hi)
        arrays = {
            "accel": src["accel"].take(lo, hi),
            "lowpassed": np.abs(low),
            "judged": np.abs(src["judged"].take(lo, hi)),
        }
        values = np.column_stack([arrays[COLUMN[name][0]][:, COLUMN[name][1]] for name in SERIES_NAMES] + [t])
        for columns, names in self.names.items():
            column = np.searchsorted(self.edges[columns], t, side="right") - 1
            first = np.flatnonzero(np.r_[True, column[1:] != column[:-1]])
            starts = self.column_start[columns]
            new = first[starts[column[first]] < 0]
            starts[column[new]] = lo + new
            self.start_rows[columns][column[new]] = values[new]
            for name in names:
                self.extremes[(columns, name)].add(values[:, SERIES_NAMES.index(name)], column, first, values, lo)
        for a, b in self.windows:
            a, b = max(a, lo), min(b, hi)
            if a < b:
                self.kept.append((np.arange(a, b), values[a - lo : b - lo]))
        live = np.flatnonzero((self.peak_lo < hi) & (self.peak_hi > lo))
        for j in live:
            det, sensor, _ = self.peak_keys[j]
            k = SENSORS.index(sensor)
            a, b = max(self.peak_lo[j], lo), min(self.peak_hi[j], hi)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all NaN
                m = np.nanmax(np.abs(low[a - lo : b - lo, k]))
            if not np.isnan(m) and (np.isnan(self.peak[j]) or m > self.peak[j]):
                self.peak[j] = m

    def result(self) -> ReportSeries:
        """The :class:`ReportSeries`, once the pass has ended."""
        n = self.stream.n
        if self.done < n:
            raise RuntimeError("SeriesCapture.result() before the pass ended")
        rows: list[tuple[np.ndarray, np.ndarray]] = list(self.kept)  # (grid indices, their rows)
        extremes: dict[int, dict[str, np.ndarray]] = {}
        for columns, starts in self.column_start.items():
            used = starts >= 0
            rows.append((starts[used], self.start_rows[columns][used]))
            for name in self.names[columns]:
                e = self.extremes[(columns, name)]
                # A column of no finite value gives its first index (series.column_extremes).
                extremes.setdefault(columns, {})[name] = np.sort(
                    np.where(e.index < 0, starts, e.index)[:, used].ravel()
                )
                found = (e.index >= 0)[:, used]
                rows.append((e.index[:, used][found], e.rows[:, used][found]))
        if self.every:
            index = np.arange(n, dtype=np.intp)
        else:
            picked = [x for per in extremes.values() for x in per.values()] + [i for i, _ in self.kept]
            index = np.unique(np.concatenate(picked)) if picked else np.empty(0, dtype=np.intp)
        table = np.full((len(index), len(SERIES_NAMES) + 1), np.nan)
        for i, v in rows:
            at = np.minimum(np.searchsorted(index, i), max(len(index) - 1, 0))
            hit = index[at] == i if len(index) else np.zeros(len(i), dtype=bool)
            table[at[hit]] = v[hit]
        segment = np.maximum(np.searchsorted(self.segment_starts, index, side="right") - 1, 0)
        peaks: dict[str, dict[str, tuple[float, ...]]] = {}
        for det, per in self.intervals.items():
            peaks[det] = {}
            for sensor in SENSORS:
                if sensor in per:
                    peaks[det][sensor] = ()
        for j, (det, sensor, _) in enumerate(self.peak_keys):
            value = 0.0 if self.peak_hi[j] <= self.peak_lo[j] else float(self.peak[j])
            peaks[det][sensor] += (value,)
        return ReportSeries(
            index=index.astype(np.intp),
            time_s=table[:, -1],
            values={name: table[:, k] for k, name in enumerate(SERIES_NAMES)},
            segment=segment.astype(int),
            envelopes={c: {x: np.searchsorted(index, r) for x, r in per.items()} for c, per in extremes.items()},
            detail=tuple(self.detail),
            detail_spans=tuple(self.spans),
            flagged=self.flagged,
            zooms=tuple(self.zooms),
            peaks=peaks,
            n_samples=n,
            first_s=self.first_s,
            last_s=self.last_s,
            sample_rate=float(self.stream.sample_rate),
        )
