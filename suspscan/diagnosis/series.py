"""What the reports draw of a corner's series: :class:`ReportSeries`, the samples the
figures and the plot keep, and the rules that choose them.

The reports (:mod:`suspscan.report`) draw only from a :class:`ReportSeries`, never from
the whole-log arrays of a :class:`~suspscan.diagnosis.types.Diagnosis`: so that an
analysis that never holds those arrays (the streamed one) can give the reports the same
thing. :func:`report_series` builds it from a whole-log diagnosis; a streamed builder
must give the same arrays, bit for bit.

What is kept, on the corner's grid ``t = d.signals.time_s`` (N samples, ascending) and its
six series (:func:`full_series`: ``a_s``, ``a_u`` the raw accelerations; ``r1``, ``r2``
the judged residuals' magnitudes; ``r1_low``, ``r2_low`` the scaled, low-passed ones'):

1. the envelope extremes: for each column count of :data:`ENVELOPES` and each of its
   series ``x``, ``column_extremes(x, column_starts(t, columns))``: the first index of
   the minimum and of the maximum of each non-empty one of ``columns`` equal time columns
   from ``t[0]`` to ``t[-1]`` (NaN ignored; a column of no finite value gives its first
   index);
2. the plot's detail: for each window ``(wa, wb)`` of ``detail_windows(detail_spans(d))``,
   the indices ``searchsorted(t, wa, "left")`` to ``searchsorted(t, wb, "left")``
   (half-open);
3. the zooms: for each zoom (:func:`zoom_spans`) of interval ``(a, b)``, the indices
   ``searchsorted(t, a - ZOOM_PAD_S, "left")`` to
   ``searchsorted(t, min(b, a + MAX_ZOOM_S) + ZOOM_PAD_S, "right")`` (half-open);
4. every index, when N <= 2 * :data:`ENVELOPE_COLUMNS` (the static figure then draws every
   sample).

``index`` is the sorted union of these; every array of the record is at these rows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from suspscan.datatypes import SENSORS
from suspscan.diagnosis.types import ReportSeries, Zoom

if TYPE_CHECKING:  # annotations only
    from suspscan.diagnosis.types import Diagnosis

SERIES_NAMES = ("a_s", "a_u", "r1", "r2", "r1_low", "r2_low")
"""The sample-rate series of a corner's figures (:func:`full_series`)."""
PLOT_SERIES = ("a_s", "a_u", "r1", "r2")
"""The series of the interactive plot: raw accelerations and the judged residuals' |r|."""
ENVELOPE_COLUMNS = 1600
"""Time columns of a whole-log envelope: more than the pixel columns of a screen or of
the static figure (11 in at 120 dpi)."""
PLOT_COLUMNS = ENVELOPE_COLUMNS
"""Time columns of the interactive plot's whole-log envelope; more than a screen's pixel
columns (the static figure's too: the two share their envelopes)."""
ENVELOPES = ((ENVELOPE_COLUMNS, SERIES_NAMES), (PLOT_COLUMNS, PLOT_SERIES))
"""The envelopes kept, as (columns, series): the static figure's, then the plot's."""
MAX_DETAIL = 50
"""At most this many groups of flagged intervals get full resolution in the plot, the
longest: the intervals whose detail windows overlap are one group (:func:`detail_groups`)."""
DETAIL_PAD_S = 5.0
"""Full resolution this far either side of a flagged interval. [s]"""
DETAIL_EDGE_S = 10.0
"""Of a longer interval, full resolution over its first and last this long. [s]"""
MAX_DETAIL_POINTS = 1_000_000
"""At most this many samples at full resolution (1000 s at 1 kHz), each counted once:
the HTML's size."""
MAX_ZOOMS = 20
"""At most this many flagged intervals get a zoomed figure in the PDF: the longest."""
ZOOM_PAD_S = 5.0
"""A zoomed figure shows this much either side of its interval. [s]"""
MAX_ZOOM_S = 20.0
"""Of a longer interval, a zoomed figure shows the first this long: the onset. [s]"""
BLOCK_SAMPLES = 1 << 18
"""About this many samples of a series are searched at a time for their columns' extremes:
their temporaries then stay in the cache, not a whole hour's 29 MB apiece."""


def column_starts(time_s: np.ndarray, columns: int) -> np.ndarray:
    """The first index of each non-empty one of ``columns`` equal time columns over
    ``time_s`` [s] (ascending), the last column closed at its end."""
    if len(time_s) == 0:
        return np.empty(0, dtype=np.intp)
    edges = np.linspace(time_s[0], time_s[-1], columns + 1)
    # A binary search per column edge, not one per sample: sample i is in the column of
    # the last edge at or below it.
    starts = np.searchsorted(time_s, edges[:-1], side="left")
    return np.unique(starts[starts < len(time_s)])


def column_extremes(x: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """The indices, sorted, of the minimum and of the maximum of ``x`` in each column
    that begins at ``starts`` (:func:`column_starts`): NaN and infinities ignored; a
    column with no finite value gives its first index; of equal extremes, the first."""
    if len(starts) == 0:
        return np.empty(0, dtype=np.intp)
    bounds = np.append(starts, len(x))
    counts = np.diff(bounds)
    lows, highs = np.minimum.reduceat(x, starts), np.maximum.reduceat(x, starts)
    if not (np.isfinite(lows).all() and np.isfinite(highs).all()):
        # A NaN or an infinity somewhere: the extremes of the finite values (fmin and
        # fmax skip NaN; NaN only for a column of no finite value, which finds no hit).
        x = np.where(np.isfinite(x), x, np.nan)
        lows, highs = np.fmin.reduceat(x, starts), np.fmax.reduceat(x, starts)
    step = max(1, BLOCK_SAMPLES * len(starts) // len(x))  # columns a block
    first = []
    for extreme in (lows, highs):
        index = starts.copy()
        for a in range(0, len(starts), step):
            b = min(a + step, len(starts))
            lo, hi = bounds[a], bounds[b]
            at = x[lo:hi] == np.repeat(extreme[a:b], counts[a:b])
            hits = np.count_nonzero(at)
            if hits == 0:  # a block of columns with no finite value (a long gap)
                continue
            if hits > 4 * (b - a):
                # Many ties (a judged residual is exactly 0 for long spells): each column's
                # least hit index, no hit counting as hi, not a search per hit.
                head = np.minimum.reduceat(np.where(at, np.arange(lo, hi), hi), starts[a:b] - lo)
                index[a:b] = np.where(head < hi, head, starts[a:b])
                continue
            hit = lo + np.flatnonzero(at)
            column = np.searchsorted(starts, hit, side="right") - 1
            head = np.r_[True, column[1:] != column[:-1]]  # the first hit of each column
            index[column[head]] = hit[head]
        first.append(index)
    return np.sort(np.concatenate(first))


def envelope_indices(time_s: np.ndarray, x: np.ndarray, columns: int) -> np.ndarray:
    """The indices, sorted, of the minimum and of the maximum of ``x`` in each of
    ``columns`` equal time columns of ``time_s`` [s] (ascending; NaN ignored; a column
    with no finite value gives its first index; of equal extremes, the first)."""
    return column_extremes(x, column_starts(time_s, columns))


def detail_windows(spans: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The time windows of full resolution for flagged intervals ``spans`` [s]."""
    out = []
    for a, b in spans:
        if b - a <= 2 * DETAIL_EDGE_S:
            out.append((a - DETAIL_PAD_S, b + DETAIL_PAD_S))
        else:
            out += [(a - DETAIL_PAD_S, a + DETAIL_EDGE_S), (b - DETAIL_EDGE_S, b + DETAIL_PAD_S)]
    return out


def detail_mask(time_s: np.ndarray, windows: list[tuple[float, float]]) -> np.ndarray:
    """True for the samples within any of ``windows``."""
    keep = np.zeros(len(time_s), dtype=bool)
    for a, b in windows:
        lo, hi = np.searchsorted(time_s, [a, b])
        keep[lo:hi] = True
    return keep


def merged(windows: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """``windows`` [s] sorted, those that overlap or touch joined into one."""
    out: list[list[float]] = []
    for a, b in sorted(windows):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def detail_groups(spans: list[tuple[float, float]]) -> list[list[tuple[float, float]]]:
    """``spans`` [s] grouped where their detail windows (:func:`detail_windows`) overlap or
    touch, directly or through other spans of the group: the plot stores those seconds
    once, whichever detector or sensor flagged them."""
    parent = list(range(len(spans)))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    windows = sorted((w, i) for i, span in enumerate(spans) for w in detail_windows([span]))
    end, first = -np.inf, 0
    for (a, b), i in windows:
        if a <= end:
            parent[root(i)] = root(first)  # in the current run of overlapping windows
        else:
            first = i
        end = max(end, b)
    groups: dict[int, list[tuple[float, float]]] = {}
    for i, span in enumerate(spans):
        groups.setdefault(root(i), []).append(span)
    return list(groups.values())


def detail_spans(d: Diagnosis) -> tuple[list[tuple[float, float]], int]:
    """:func:`detail_spans_of` the verdict's intervals of a diagnosis."""
    return detail_spans_of(d.intervals["verdict"], d.signals.sample_rate)


def detail_spans_of(
    verdict: dict[str, list[tuple[float, float]]], sample_rate: float
) -> tuple[list[tuple[float, float]], int]:
    """The verdict's flagged intervals of both sensors (``verdict``: by sensor [s]) that
    get full resolution, and how many there are in all. Intervals whose detail windows
    overlap (:func:`detail_groups`) come together and count once: the groups of the
    longest intervals, at most :data:`MAX_DETAIL`, as long as their merged windows hold
    :data:`MAX_DETAIL_POINTS` samples in all at ``sample_rate`` [Hz]."""
    spans = [span for per in verdict.values() for span in per]
    groups = sorted(detail_groups(spans), key=lambda g: max(b - a for a, b in g), reverse=True)
    kept: list[tuple[float, float]] = []
    points = 0.0
    for group in groups[:MAX_DETAIL]:
        points += sum(b - a for a, b in merged(detail_windows(group))) * sample_rate
        if points > MAX_DETAIL_POINTS:
            break
        kept += group
    return sorted(kept), len(spans)


def zoom_spans(intervals: dict[str, list[tuple[float, float]]]) -> list[tuple[str, float, float]]:
    """The verdict's intervals (``intervals``: by sensor) that get a zoomed figure, as
    (sensor, start, end) [s] in time order: the longest :data:`MAX_ZOOMS`."""
    spans = [(sensor, a, b) for sensor, per in intervals.items() for a, b in per]
    return sorted(sorted(spans, key=lambda x: x[2] - x[1], reverse=True)[:MAX_ZOOMS], key=lambda x: x[1])


def full_series(d: Diagnosis, name: str, index: np.ndarray | None = None) -> np.ndarray:
    """One of :data:`SERIES_NAMES` over the whole grid, or at its indices ``index``: raw
    a_s and a_u, the judged |r1| and |r2| (the SVM's view, common motion out) and the
    scaled, low-passed ones [m/s^2]."""
    rows = slice(None) if index is None else index
    if name in ("a_s", "a_u"):
        return d.signals.accel[rows, ("a_s", "a_u").index(name)]
    k = 0 if name[1] == "1" else 1
    return np.abs((d.scaled_lowpassed if name.endswith("_low") else d.judged)[rows, k])


def interval_peaks(d: Diagnosis) -> dict[str, dict[str, tuple[float, ...]]]:
    """:attr:`ReportSeries.peaks` of every detector in ``d.intervals``."""
    low = d.scaled_lowpassed
    t = d.signals.time_s
    out: dict[str, dict[str, tuple[float, ...]]] = {}
    for det, per in d.intervals.items():
        out[det] = {}
        for k, sensor in enumerate(SENSORS):
            if sensor not in per:
                continue
            peaks = []
            for a, b in per[sensor]:
                # The samples at a to b, by bisection of the ascending times.
                lo, hi = np.searchsorted(t, a, side="left"), np.searchsorted(t, b, side="right")
                peaks.append(float(np.nanmax(np.abs(low[lo:hi, k]))) if hi > lo else 0.0)
            out[det][sensor] = tuple(peaks)
    return out


def report_series(d: Diagnosis) -> ReportSeries:
    """The :class:`ReportSeries` of a whole-log diagnosis: one series over the whole grid
    at a time, so that at most one |.| copy of it is held."""
    t = d.signals.time_s
    n = len(t)
    starts = {columns: column_starts(t, columns) for columns, _ in ENVELOPES}
    extremes: dict[int, dict[str, np.ndarray]] = {}
    for name in SERIES_NAMES:
        x = None
        for columns, names in ENVELOPES:
            if name in names and name not in extremes.get(columns, {}):
                x = full_series(d, name) if x is None else x
                extremes.setdefault(columns, {})[name] = column_extremes(x, starts[columns])
        del x
    spans, flagged = detail_spans(d)
    detail = tuple(
        (int(lo), int(hi)) for lo, hi in (np.searchsorted(t, [a, b]) for a, b in detail_windows(spans)) if hi > lo
    )
    zooms = []
    for sensor, a, b in zoom_spans(d.intervals["verdict"]):
        shown = min(b, a + MAX_ZOOM_S)
        lo = int(np.searchsorted(t, a - ZOOM_PAD_S, side="left"))
        hi = int(np.searchsorted(t, shown + ZOOM_PAD_S, side="right"))
        zooms.append(Zoom(sensor, a, b, shown, lo, hi))
    if n <= 2 * ENVELOPE_COLUMNS:
        index = np.arange(n, dtype=np.intp)
    else:
        keep = np.zeros(n, dtype=bool)
        for per in extremes.values():
            for rows in per.values():
                keep[rows] = True
        for lo, hi in [*detail, *((z.lo, z.hi) for z in zooms)]:
            keep[lo:hi] = True
        index = np.flatnonzero(keep)
    segment = np.zeros(len(index), dtype=int)
    for k, (start, _) in enumerate(d.signals.segments):
        segment[index >= start] = k
    values = {name: full_series(d, name, index) for name in SERIES_NAMES}
    return ReportSeries(
        index=index,
        time_s=t[index],
        values=values,
        segment=segment,
        envelopes={c: {x: np.searchsorted(index, rows) for x, rows in per.items()} for c, per in extremes.items()},
        detail=detail,
        detail_spans=tuple(spans),
        flagged=flagged,
        zooms=tuple(zooms),
        peaks=interval_peaks(d),
        n_samples=n,
        first_s=float(t[0]) if n else 0.0,
        last_s=float(t[-1]) if n else 0.0,
        sample_rate=float(d.signals.sample_rate),
    )
