"""What the reports draw of a corner's series (:class:`suspscan.diagnosis.series.ReportSeries`):
exactly the envelope extremes, the plot's detail and the PDF's zooms of the whole arrays,
computed here directly from them, and the figures drawn from it draw those samples."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from suspscan.diagnosis import series
from suspscan.diagnosis.series import (
    ENVELOPE_COLUMNS,
    ENVELOPES,
    MAX_ZOOM_S,
    MAX_ZOOMS,
    PLOT_COLUMNS,
    PLOT_SERIES,
    SERIES_NAMES,
    ZOOM_PAD_S,
    detail_spans,
    detail_windows,
    envelope_indices,
    report_series,
)

FIXTURES = Path(__file__).parents[1] / "fixtures"


def _whole(d) -> dict[str, np.ndarray]:
    a, j, low = d.signals.accel, d.judged, d.scaled_lowpassed
    return {"a_s": a[:, 0], "a_u": a[:, 1], "r1": np.abs(j[:, 0]), "r2": np.abs(j[:, 1]),
            "r1_low": np.abs(low[:, 0]), "r2_low": np.abs(low[:, 1])}  # fmt: skip


def _zooms(d) -> list[tuple[str, float, float, np.ndarray]]:
    """The longest MAX_ZOOMS verdict intervals in time order, each with its samples."""
    t = d.signals.time_s
    spans = [(s, a, b) for s, per in d.intervals["verdict"].items() for a, b in per]
    longest = sorted(sorted(spans, key=lambda x: x[2] - x[1], reverse=True)[:MAX_ZOOMS], key=lambda x: x[1])
    return [(s, a, b, (t >= a - ZOOM_PAD_S) & (t <= min(b, a + MAX_ZOOM_S) + ZOOM_PAD_S)) for s, a, b in longest]


def _detail(d) -> np.ndarray:
    t = d.signals.time_s
    near = np.zeros(len(t), dtype=bool)
    for a, b in detail_windows(detail_spans(d)[0]):
        near |= (t >= a) & (t < b)
    return near


def _check(d, rs) -> None:
    """``rs`` holds exactly what the reports draw of ``d``'s whole arrays."""
    t, whole = d.signals.time_s, _whole(d)
    env: dict[int, dict[str, np.ndarray]] = {}
    for c, names in ENVELOPES:  # the static figure's and the plot's, one set when their columns agree
        env.setdefault(c, {}).update({name: envelope_indices(t, whole[name], c) for name in names})
    keep = np.full(len(t), len(t) <= 2 * ENVELOPE_COLUMNS) | _detail(d)
    for per in env.values():
        for idx in per.values():
            keep[idx] = True
    for *_, samples in _zooms(d):
        keep |= samples
    np.testing.assert_array_equal(rs.index, np.flatnonzero(keep))
    np.testing.assert_array_equal(rs.time_s, t[keep])
    assert set(rs.values) == set(SERIES_NAMES)
    for name, x in whole.items():
        np.testing.assert_array_equal(rs.values[name], x[keep])
    assert {c: set(per) for c, per in rs.envelopes.items()} == {c: set(per) for c, per in env.items()}
    for c, per in env.items():
        for name, idx in per.items():
            np.testing.assert_array_equal(rs.index[rs.envelopes[c][name]], idx)  # repeats kept
    detail = np.zeros(len(rs.index), dtype=bool)
    for lo, hi in rs.detail:
        detail[rs.rows(lo, hi)] = True
    np.testing.assert_array_equal(rs.index[detail], np.flatnonzero(_detail(d)))
    assert [(z.sensor, z.start_s, z.end_s) for z in rs.zooms] == [(s, a, b) for s, a, b, _ in _zooms(d)]
    for z, (*_, samples) in zip(rs.zooms, _zooms(d), strict=True):
        np.testing.assert_array_equal(rs.index[rs.rows(z.lo, z.hi)], np.flatnonzero(samples))
    segment = np.zeros(len(t), dtype=int)
    for k, (start, _) in enumerate(d.signals.segments):
        segment[start:] = k
    np.testing.assert_array_equal(rs.segment, segment[keep])
    for det, per in d.intervals.items():
        for sensor, spans in per.items():
            x = whole["r1_low" if sensor == "sprung" else "r2_low"]
            peaks = [float(np.nanmax(x[(t >= a) & (t <= b)])) if ((t >= a) & (t <= b)).any() else 0.0 for a, b in spans]
            assert list(rs.peaks[det][sensor]) == peaks
    assert (rs.n_samples, rs.first_s, rs.last_s) == (len(t), t[0], t[-1])


def _plotted(d) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The interactive plot's points from the whole arrays, a NaN row between segments."""
    t, whole = d.signals.time_s, _whole(d)
    keep = _detail(d)
    for name in PLOT_SERIES:
        keep[envelope_indices(t, whole[name], PLOT_COLUMNS)] = True
    rows = np.flatnonzero(keep)
    segment = np.zeros(len(t), dtype=int)
    for k, (start, _) in enumerate(d.signals.segments):
        segment[start:] = k
    out_t, out = [], {name: [] for name in PLOT_SERIES}
    for i, row in enumerate(rows):
        if i and segment[row] != segment[rows[i - 1]]:
            out_t.append(0.5 * (t[rows[i - 1]] + t[row]))
            for name in PLOT_SERIES:
                out[name].append(np.nan)
        out_t.append(t[row])
        for name in PLOT_SERIES:
            out[name].append(whole[name][row])
    return np.array(out_t), {name: np.array(v) for name, v in out.items()}


def _check_figures(d, rs) -> None:
    """The plot's points and each zoom's lines are the whole arrays' samples."""
    from suspscan.report.common import plot_zoom
    from suspscan.report.html import plot_series

    times, values = plot_series(rs)
    want_t, want = _plotted(d)
    np.testing.assert_array_equal(times, want_t)
    for name in PLOT_SERIES:
        np.testing.assert_array_equal(values[name], want[name])
    t, whole = d.signals.time_s, _whole(d)
    for z, (sensor, *_, samples) in zip(rs.zooms, _zooms(d), strict=True):
        fig = plot_zoom(rs, z, SimpleNamespace(onset_s=None))
        drawn = [ax.get_lines()[0].get_xydata() for ax in fig.axes]
        for xy, name in zip(drawn, ("a_s", "a_u", "r1" if sensor == "sprung" else "r2"), strict=True):
            np.testing.assert_array_equal(xy, np.c_[t[samples], whole[name][samples]])


def _made(n: int, rate: float, seed: int) -> SimpleNamespace:
    """A corner's arrays on a grid of ``n`` samples at ``rate`` [Hz] with two gaps (NaN,
    three segments), an exactly-zero spell of judged residual (ties), and many flagged
    intervals of both sensors: short ones, overlapping ones, more than MAX_ZOOMS, and
    ones longer than the zooms' and the detail's edges, and one whose windows end on
    grid times (the rules' sides)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    accel, judged, low = (rng.normal(0.0, 1.0, (n, 2)) for _ in range(3))
    cuts = [(int(0.295 * n), int(0.315 * n)), (int(0.64 * n), int(0.66 * n))]  # no interval wholly within
    for a, b in cuts:
        accel[a:b] = judged[a:b] = low[a:b] = np.nan
    judged[int(0.1 * n) : int(0.2 * n), 0] = 0.0
    segments = [(0, cuts[0][0]), (cuts[0][1], cuts[1][0]), (cuts[1][1], n)]
    end = t[-1]
    sprung = [
        (end * f, end * f + w) for f, w in zip(np.linspace(0.02, 0.9, 24), rng.uniform(0.05, 1.0, 24), strict=True)
    ]
    sprung.append((0.4 * end, 0.4 * end + max(3 * MAX_ZOOM_S, 0.2 * end)))
    a = float(round(0.95 * end))  # alone, its zoom's and its detail's ends on grid times
    sprung.append((a, a + 2.0))
    wheel = [(a + 0.1, b + 0.5) for a, b in sprung[::3]]
    verdict = {"sprung": sorted(sprung), "unsprung": sorted(wheel)}
    return SimpleNamespace(
        signals=SimpleNamespace(time_s=t, accel=accel, segments=segments, sample_rate=rate),
        judged=judged,
        scaled_lowpassed=low,
        intervals={"verdict": verdict, "svm": {"sprung": sprung[:5], "unsprung": []}, "limit_check": verdict},
    )


@pytest.mark.parametrize(("n", "rate", "max_detail"), [(60_000, 200.0, 50), (60_000, 200.0, 4), (3000, 50.0, 50)])
def test_the_report_series_holds_exactly_what_the_reports_draw_of_the_whole_arrays(n, rate, max_detail, monkeypatch):
    """Several segments and intervals, a detail cap that leaves some out, and a short
    grid (every sample kept)."""
    monkeypatch.setattr(series, "MAX_DETAIL", max_detail)
    d = _made(n, rate, seed=n)
    rs = report_series(d)
    assert len(d.signals.segments) == 3 and len(rs.zooms) == MAX_ZOOMS
    assert (len(rs.detail_spans) < rs.flagged) == (max_detail < 50)
    assert len(rs.index) < n if n > 2 * ENVELOPE_COLUMNS else len(rs.index) == n
    _check(d, rs)
    _check_figures(d, rs)


def test_a_fixtures_report_series_and_its_figures(genesis):
    from suspscan.diagnosis.corner import diagnose
    from suspscan.report.common import plot_diagnosis

    d = diagnose(FIXTURES / "fig07_sine_bias.mcap", genesis)
    rs = report_series(d)
    assert rs.n_samples > 2 * ENVELOPE_COLUMNS and rs.zooms and rs.detail
    _check(d, rs)
    _check_figures(d, rs)
    # The static figure draws each series' envelope of the whole arrays (the labelled
    # onsets' lines have 2 points).
    t, whole = d.signals.time_s, _whole(d)
    fig = plot_diagnosis(d, rs)
    lines = [line.get_xydata() for ax in fig.axes[:4] for line in ax.get_lines() if len(line.get_xdata()) > 2]
    for xy, name in zip(lines, ("a_s", "a_u", "r1_low", "r1", "r2_low", "r2"), strict=True):
        idx = envelope_indices(t, whole[name], ENVELOPE_COLUMNS)
        np.testing.assert_array_equal(xy, np.c_[t[idx], whole[name][idx]])
