"""The sequential test (:mod:`suspscan.diagnosis.sequential`) on judged residuals that
arrive in pieces (:class:`~suspscan.diagnosis.streaming.JudgedPiece`), in memory
bounded by its look-backs, not by the log: :class:`SequentialStream`.

Its result is **bit for bit** that of :func:`~suspscan.diagnosis.sequential.sequential_tests`
on the whole arrays (every ``time_s``, statistic and flag array equal, every
:class:`~suspscan.diagnosis.sequential.Alarm` equal, field for field), for any cut of the
segments into pieces; ``tests/test_streamed_sequential.py`` checks exactly that. No
tolerance is needed, and the batch function is not changed, because its window sums are
already length-independent wherever a stream could differ:

- On a segment of at least :attr:`SequentialStream.long_n` decimated samples (6251 at
  50 Hz, 125 s), every window's sum is the overlap-add of
  :class:`~suspscan.diagnosis.sequential._Padded`, whose FFT block and step depend on the
  window alone, with rows of ``step`` inputs counted from the segment's first decided
  sample. The stream computes the same rows as they fill (the last one zero-padded at
  the segment's end) and adds each row's tail onto the next row's head, as the batch
  does. That a row transformed alone or among other rows gives the same bits is not
  promised by scipy.fft (pocketfft may take several rows together): the tests check it,
  on the platform they run on.
- A shorter segment, where ``oaconvolve`` takes one FFT of a length set by the segment's
  length, is held whole (at most 6250 samples a sensor) and tested by the batch's own
  ``segment_test`` at its end.

The rest is causal and carried as state: the decimation phase from each segment's first
decided sample (segment start + warm-up), the baseline's cumulative sum (continued as
``cumsum([c_last, x...])``, which is the whole-segment ``cumsum`` bit for bit), the
baseline frozen at the first alarm of each calibration (the batch's second pass differs
from its first only from that sample on), the alarm runs with their 1 s hold, and each
alarm's fit on the samples from 12 s before it to 3 s after it.

Memory, bounded by constants and the results, not by the log: the templates' spectra
(64 window sums a sensor, 2.6 MB for both at 50 Hz); per sensor, the decimated samples back
to the oldest of the next FFT row's start, the baseline's look-back (32 s) and a pending
alarm fit's 12 s; each window's sums not yet combined with the others' (less than its
own step: at most 1.2 MB a sensor); a short segment's head (at most 6250 samples a
sensor); and blocks of ``PROCESS_BLOCK`` samples' temporaries. The results' 50 Hz
``time_s``, statistics and flags are kept whole, in float64 as the batch returns them
(blocks shared by calibrations while unfrozen; concatenated per calibration by
:meth:`SequentialStream.results`). Traced by tracemalloc on made logs at 1 kHz in pieces
of 997 samples, the stream's peak was 8.6 MB on 10 min and 19.1 MB on 60 min, of which
2.7 MB its start and 1.7 MB and 12.2 MB the results it held at the end; the judged
residuals are 9.6 MB and 57.6 MB.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.fft

from suspscan.datatypes import SENSORS
from suspscan.diagnosis.sequential import (
    BASELINE_S,
    HOLD_S,
    KINDS,
    MIN_BASELINE_S,
    SIZE_S,
    Alarm,
    Calibration,
    SequentialResult,
    Templates,
    fit_change,
    overlap_add_lengths,
    segment_test,
    statistic_of,
    window_lengths,
)
from suspscan.diagnosis.streaming import JudgedPiece

PROCESS_BLOCK = 1 << 10
"""Decimated samples gathered before the window sums are brought up to date, and tested
together: fewer, larger FFT calls, small temporaries; it does not change the result. [-]"""


class _Sums:
    """One window's sums sum_j g_j x_{t-m+1+j} / sum_j g_j^2 of one kind on a long
    segment, row by row as :meth:`sequential._Padded.correlate` computes them: rows of
    ``step`` inputs from the segment's first decided sample, FFTs of ``block`` points,
    each row's tail (m - 1 values) added onto the next row's head."""

    def __init__(self, g: np.ndarray, block: int, step: int, spectrum: np.ndarray) -> None:
        self.m, self.block, self.step, self.spectrum = len(g), block, step, spectrum
        self.gg = float(g @ g)  # as window_estimates divides, on the same (strided) template view
        self.tail: np.ndarray | None = None
        self.rows = 0  # rows done: the sums of samples [0, rows * step) are out
        self.values = np.zeros(0)  # sums of samples [done, rows * step), not yet combined

    def advance(self, x: np.ndarray, xb: int, n: int, until: int) -> None:
        """The rows that cover the samples up to ``until`` (<= n), from x (samples [xb, n)
        of the segment); a last row past n zero-padded, as the batch's buffer is."""
        rows = -(-until // self.step)
        if rows <= self.rows:
            return
        a, b = self.rows * self.step, rows * self.step
        inputs = np.zeros(b - a)
        inputs[: min(b, n) - a] = x[a - xb : min(b, n) - xb]
        blocks = inputs.reshape(rows - self.rows, self.step)
        spectrum = scipy.fft.rfftn(blocks, [self.block], axes=[1]) * self.spectrum
        full = scipy.fft.irfftn(spectrum, [self.block], axes=[1])
        if self.tail is not None:
            full[0, : self.m - 1] += self.tail
        full[1:, : self.m - 1] += full[:-1, self.step :]
        self.tail = full[-1, self.step :].copy()
        sums = np.divide(full[:, : self.step].reshape(-1), self.gg)
        if a == 0:
            sums[: self.m - 1] = np.nan  # the window does not fit yet (window_estimates' NaN)
        self.values = np.concatenate([self.values, sums])
        self.rows = rows

    def take(self, count: int) -> np.ndarray:
        out, self.values = self.values[:count], self.values[count:]
        return out


@dataclass
class _Run:
    """One alarm of one calibration as it is found: its first flagged sample ``a``, the
    end of its last run ``b`` (None while flagged), the statistics and time at ``a``,
    and once ``x`` reaches ``SIZE_S`` past ``a``, its fitted change."""

    a: int
    t_a: float
    stat_a: dict[str, float]
    b: int | None = None
    t_end: float = float("nan")
    fit: tuple[str, float, float, float | None, float, float] | None = None  # kind, onset, size, rate, sized, spread


@dataclass
class _CalState:
    """One calibration on one sensor's segment: the frozen baseline (index, value), the
    last flag, the runs, and the outputs so far."""

    frozen: tuple[int, float] | None = None
    last_flag: bool = False
    runs: list[_Run] = field(default_factory=list)
    stats: dict[str, list[np.ndarray]] = field(default_factory=lambda: {c: [] for c in KINDS})
    flags: list[np.ndarray] = field(default_factory=list)


@dataclass(frozen=True)
class _Part:
    """One calibration's results on one sensor's segment, in blocks: the decimated times
    [s] (one list for every calibration), the statistics per kind, the flags, the alarms."""

    times: list[np.ndarray]
    stats: dict[str, list[np.ndarray]]
    flags: list[np.ndarray]
    alarms: list[Alarm]


class _LongSegment:
    """One sensor's segment once it is long enough that every window sum is the batch's
    length-independent overlap-add (:attr:`SequentialStream.long_n`): the test in blocks."""

    def __init__(self, stream: SequentialStream, k: int, x: np.ndarray, t: np.ndarray) -> None:
        self.s, self.k = stream, k
        shapes = {"step": stream.templates.step[:, k], "ramp": stream.templates.ramp[:, k]}
        self.shapes = shapes
        self.sums = {c: [_Sums(shapes[c][:m], *stream.lengths[i], stream.spectra[k][c][i])
                         for i, m in enumerate(stream.windows)] for c in KINDS}  # fmt: skip
        self.xb, self.n, self.done = 0, len(x), 0  # buffers from xb; samples seen; samples tested
        self.x, self.t = x, t
        self.c = np.concatenate([[0.0], np.cumsum(x)])  # c[j - xb] = sum of x[0:j], as _moving_baseline's
        self.cals = [_CalState() for _ in stream.calibrations]
        self.times: list[np.ndarray] = []
        self.process(False)

    def extend(self, x: np.ndarray, t: np.ndarray, final: bool) -> None:
        keep = self._keep() - self.xb
        self.c = np.concatenate([self.c[keep:], np.cumsum(np.concatenate([self.c[-1:], x]))[1:]])
        self.x = np.concatenate([self.x[keep:], x])
        self.t = np.concatenate([self.t[keep:], t])
        self.xb += keep
        self.n += len(x)
        self.process(final)

    def _keep(self) -> int:
        """The first sample still needed: by the next FFT rows, the baseline's look-back,
        a pending alarm fit, and the time of a run that ends at the next sample."""
        s = self.s
        keep = min(w.rows * w.step for c in KINDS for w in self.sums[c])
        keep = min(keep, self.done - s.lag - s.span, self.done - 1)
        for cal in self.cals:
            for run in cal.runs:
                if run.fit is None:
                    keep = min(keep, run.a - s.lag)
        return max(self.xb, keep)

    def process(self, final: bool) -> None:
        s = self.s
        # Up to the last sample every window's complete rows cover, and only the rows
        # that takes: a window's sums wait less for the slowest window's.
        avail = self.n if final else min(self.n // w.step * w.step for w in self.sums["step"])
        while self.done < avail:  # in blocks: the FFT rows and the statistics' temporaries stay small
            until = min(avail, self.done + PROCESS_BLOCK)
            for c in KINDS:
                for w in self.sums[c]:
                    w.advance(self.x, self.xb, self.n, until)
            self._test(self.done, until)
            self.done = until
        for cal in self.cals:
            for run in cal.runs:
                if run.fit is None and (final or self.n >= run.a + s.size_n + 1):
                    self._fit(cal, run)
            if final and cal.last_flag:
                cal.runs[-1].b, cal.runs[-1].t_end = self.n, float(self.t[self.n - 1 - self.xb])

    def _test(self, a: int, b: int) -> None:
        """Samples [a, b): the statistics, flags and runs of every calibration."""
        s = self.s
        raw = {c: np.stack([w.take(b - a) for w in self.sums[c]]) for c in KINDS}
        i = np.arange(a, b)
        hi, lo = np.clip(i - s.lag, 0, None), np.clip(i - s.lag - s.span, 0, None)
        with np.errstate(invalid="ignore", divide="ignore"):
            base = (self.c[hi - self.xb] - self.c[lo - self.xb]) / (hi - lo)
        baseline = np.where(i < s.lag + s.min_n, np.nan, base)
        t = self.t[a - self.xb : b - self.xb]
        if s.series:
            self.times.append(t.copy())
        unfrozen: list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]] = []  # (scales, statistics)
        for cal, state in zip(s.calibrations, self.cals, strict=True):
            scale = cal.scale[SENSORS[self.k]]
            if state.frozen is None:
                stats = next((st for sc, st in unfrozen if all(np.array_equal(sc[c], scale[c]) for c in KINDS)), None)
                if stats is None:
                    stats = {c: self._statistic(raw[c], baseline, c, scale[c]) for c in KINDS}
                    unfrozen.append((scale, stats))
                flags = self._flags(stats, cal)
                if flags.any():  # the first alarm: the baseline frozen at its value from here on
                    j = int(np.argmax(flags))
                    state.frozen = (a + j, float(base[j]))
                    stats = {c: np.concatenate([stats[c][:j], self._frozen(raw[c][:, j:], state, c, scale[c])])
                             for c in KINDS}  # fmt: skip
                    flags = self._flags(stats, cal)
            else:
                stats = {c: self._frozen(raw[c], state, c, scale[c]) for c in KINDS}
                flags = self._flags(stats, cal)
            if s.series:
                for c in KINDS:
                    state.stats[c].append(stats[c])
                state.flags.append(flags)
            self._runs(state, flags, stats, t, a)

    def _statistic(self, raw: np.ndarray, baseline: np.ndarray, kind: str, scale: np.ndarray) -> np.ndarray:
        return statistic_of(raw, baseline, self.shapes[kind], self.s.windows, scale)[0]

    def _frozen(self, raw: np.ndarray, state: _CalState, kind: str, scale: np.ndarray) -> np.ndarray:
        assert state.frozen is not None
        return self._statistic(raw, np.full(raw.shape[1], state.frozen[1]), kind, scale)

    def _flags(self, stats: dict[str, np.ndarray], cal: Calibration) -> np.ndarray:
        sensor = SENSORS[self.k]
        over = {c: np.nan_to_num(stats[c]) > cal.threshold[sensor][c] for c in KINDS}
        return over["step"] | over["ramp"]

    def _runs(self, state: _CalState, flags: np.ndarray, stats: dict[str, np.ndarray], t: np.ndarray, a: int) -> None:
        """The flags' runs, those at most ``HOLD_S`` apart one alarm (``sequential._runs``)."""
        edges = np.diff(np.concatenate([[state.last_flag], flags]).astype(np.int8))
        for j in np.flatnonzero(edges):
            j = int(j)
            if edges[j] == 1:
                last = state.runs[-1] if state.runs else None
                if last is not None and last.b is not None and a + j - last.b <= self.s.hold:
                    last.b = None  # within the hold: the same alarm goes on
                else:
                    state.runs.append(_Run(a + j, float(t[j]), {c: float(stats[c][j]) for c in KINDS}))
            else:
                run = state.runs[-1]
                run.b = a + j
                run.t_end = float(self.t[a + j - 1 - self.xb])
        state.last_flag = bool(flags[-1])

    def _fit(self, state: _CalState, run: _Run) -> None:
        """The change fitted on x from ``lag`` before the alarm to ``SIZE_S`` after it
        (``sequential._alarms``), against the frozen baseline."""
        s = self.s
        assert state.frozen is not None
        lo, end = max(0, run.a - s.lag), min(self.n, run.a + s.size_n + 1)
        y = self.x[lo - self.xb : end - self.xb] - state.frozen[1]
        kind, onset, value, size, spread = fit_change(y, s.templates, self.k)
        rate = value if kind == "ramp" else None
        run.fit = (kind, float(self.t[onset + lo - self.xb]), size, rate, float(self.t[end - 1 - self.xb]), spread)

    def results(self) -> list[_Part]:
        out = []
        for state in self.cals:
            alarms = []
            for run in state.runs:
                assert run.fit is not None and run.b is not None
                kind, onset, size, rate, sized, spread = run.fit
                alarms.append(Alarm(kind, run.t_a, run.t_end, onset, size, rate, run.stat_a[kind], sized, spread))
            out.append(_Part(self.times, state.stats, state.flags, alarms))
        return out


class _SensorSegment:
    """One sensor over one segment: its decimated samples held until the segment is
    known to be long (then tested in blocks by :class:`_LongSegment`) or ends short
    (then tested whole by the batch's ``segment_test``)."""

    def __init__(self, stream: SequentialStream, k: int, first: int) -> None:
        self.s, self.k, self.first = stream, k, first
        self.held_x: list[np.ndarray] = []
        self.held_t: list[np.ndarray] = []
        self.held = 0
        self.long: _LongSegment | None = None

    def add(self, piece: JudgedPiece) -> None:
        q = self.s.q
        offset = self.first - piece.start
        j0 = offset if offset >= 0 else offset % q  # the decimation phase of the segment's first decided sample
        if j0 >= len(piece.time_s):
            return
        self.held_x.append(np.array(piece.judged[j0::q, self.k], dtype=float))
        self.held_t.append(np.array(piece.time_s[j0::q], dtype=float))
        self.held += len(self.held_x[-1])
        if self.held >= (self.s.long_n if self.long is None else PROCESS_BLOCK):
            self._flush(False)

    def _flush(self, final: bool) -> None:
        x = np.concatenate(self.held_x) if self.held_x else np.zeros(0)
        t = np.concatenate(self.held_t) if self.held_t else np.zeros(0)
        self.held_x, self.held_t, self.held = [], [], 0
        if self.long is None:
            self.long = _LongSegment(self.s, self.k, x, t)
            if final:
                self.long.extend(np.zeros(0), np.zeros(0), True)
        else:
            self.long.extend(x, t, final)

    def end(self) -> list[_Part]:
        """Each calibration's results on the segment; none when no sample of it was decided."""
        if self.long is None and self.held < self.s.long_n:
            if self.held == 0:
                return []
            x, t = np.concatenate(self.held_x), np.concatenate(self.held_t)
            tested = segment_test(x, t, self.s.templates, self.k, self.s.calibrations)
            if not self.s.series:
                return [_Part([], {c: [] for c in KINDS}, [], alarms) for _, _, alarms in tested]
            return [_Part([t], {c: [stats[c]] for c in KINDS}, [flags], alarms) for stats, flags, alarms in tested]
        self._flush(True)
        assert self.long is not None
        return self.long.results()


class SequentialStream:
    """:func:`~suspscan.diagnosis.sequential.sequential_tests` on
    :class:`~suspscan.diagnosis.streaming.JudgedPiece` pieces: ``add`` each piece in grid
    order and ``None`` at the log's end, then ``results()`` is, bit for bit, what
    ``sequential_tests(judged, time_s, segments, warmups_s, templates, calibrations,
    sample_rate)`` returns on the whole arrays: a list per calibration of the two sensors'
    :class:`~suspscan.diagnosis.sequential.SequentialResult`. ``sample_rate`` is the
    grid's [Hz]."""

    def __init__(
        self, templates: Templates, calibrations: Sequence[Calibration], sample_rate: float, series: bool = True
    ) -> None:
        self.templates, self.calibrations, self.sample_rate = templates, tuple(calibrations), float(sample_rate)
        # series False: keep the alarms only, not the 50 Hz times, statistics and flags
        # (what grows with the log; the verdict reads the alarms).
        self.series = series
        fs = templates.rate_hz
        self.q = max(1, int(round(self.sample_rate / fs)))
        self.windows = window_lengths(templates)
        self.lag = int(self.windows.max())
        self.span = int(round(BASELINE_S * fs))
        self.min_n = int(round(MIN_BASELINE_S * fs))
        self.size_n = int(round(SIZE_S * fs))
        self.hold = int(round(HOLD_S * fs))
        # Each window's overlap-add block and step: the same for every segment long enough
        # (overlap_add_lengths takes one FFT of the whole below max(block, 2 m) + 1).
        lengths = [overlap_add_lengths(1 << 62, int(m)) for m in self.windows]
        if any(x is None for x in lengths):
            raise ValueError(f"a window of one sample at {fs:g} Hz has no overlap-add form to stream")
        self.lengths: list[tuple[int, int]] = [x for x in lengths if x is not None]
        # The templates' spectra, once for every segment (sequential._Padded.correlate's).
        self.spectra = [
            {c: [scipy.fft.rfftn(tpl[:m][None, ::-1], [block], axes=[1])
                 for m, (block, _) in zip(self.windows, self.lengths, strict=True)]
             for c, tpl in (("step", templates.step[:, k]), ("ramp", templates.ramp[:, k]))}
            for k in range(len(SENSORS))
        ]  # fmt: skip
        self.long_n = max(max(block, 2 * int(m)) + 1 for (block, _), m in zip(self.lengths, self.windows, strict=True))
        assert all(
            overlap_add_lengths(self.long_n, int(m)) == x for m, x in zip(self.windows, self.lengths, strict=True)
        )
        self.parts: list[list[list[_Part]]] = [[[] for _ in SENSORS] for _ in self.calibrations]
        self.segment: list[_SensorSegment] | None = None
        self.segment_start = -1
        self.next = 0  # the grid index the open segment's next piece starts at
        self.ended = False

    def add(self, piece: JudgedPiece | None) -> None:
        """One piece of judged residuals; ``None`` ends the log."""
        if self.ended:
            raise ValueError("the log has ended")
        if piece is None:
            if self.segment is not None:
                self._end_segment()
            self.ended = True
            return
        if self.segment is not None and piece.segment_start != self.segment_start:
            raise ValueError(f"a piece of the segment at {piece.segment_start} before the one at "
                             f"{self.segment_start} ended")  # fmt: skip
        if self.segment is None:
            if piece.start != piece.segment_start:
                raise ValueError(f"the segment at {piece.segment_start} starts with a piece at {piece.start}")
            fs = self.sample_rate
            self.segment = [_SensorSegment(self, k, piece.segment_start + int(round(piece.warmups_s[k] * fs)))
                            for k in range(len(SENSORS))]  # fmt: skip
            self.segment_start, self.next = piece.segment_start, piece.start
        if piece.start != self.next:
            raise ValueError(f"a piece at grid index {piece.start}, expected {self.next}")
        self.next = piece.start + len(piece.time_s)
        for part in self.segment:
            part.add(piece)
        if piece.ends_segment:
            self._end_segment()

    def _end_segment(self) -> None:
        assert self.segment is not None
        for k, part in enumerate(self.segment):
            for parts, result in zip(self.parts, part.end(), strict=False):
                parts[k].append(result)
        self.segment = None

    def results(self) -> list[list[SequentialResult]]:
        """Per calibration, the two sensors' results, once the log has ended."""
        if not self.ended:
            raise ValueError("the log has not ended: add(None) first")
        cat = lambda v: np.concatenate(v) if v else np.zeros(0)  # noqa: E731
        out = []
        for parts in self.parts:
            results = []
            for sensor, part in zip(SENSORS, parts, strict=True):
                stats = {c: cat([s for p in part for s in p.stats[c]]) for c in KINDS}
                flags = cat([f for p in part for f in p.flags]).astype(bool)
                alarms = [a for p in part for a in p.alarms]
                results.append(SequentialResult(sensor, cat([t for p in part for t in p.times]), stats, flags, alarms))
            out.append(results)
        return out
