"""The reports' figures drawn lighter show the same things: the vectorised envelope keeps
each column's extremes as a plain loop finds them, a step through its corners is the
step through every point, and a PNG drawn without savefig has savefig's pixels."""

from __future__ import annotations

import io

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from suspscan.diagnosis import series
from suspscan.diagnosis.series import column_extremes, column_starts, envelope_indices
from suspscan.report import common
from suspscan.report.common import figure_bytes, step_corners


def _loop_envelope(t: np.ndarray, x: np.ndarray, columns: int) -> np.ndarray:
    """The definition, one column at a time: the first minimum and the first maximum of
    the finite values of each non-empty column, or its first index when it has none."""
    edges = np.linspace(t[0], t[-1], columns + 1)
    column = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, columns - 1)
    out = []
    for c in np.unique(column):
        idx = np.flatnonzero(column == c)
        v = x[idx]
        finite = np.isfinite(v)
        if not finite.any():
            out += [idx[0], idx[0]]
            continue
        out += [idx[np.argmin(np.where(finite, v, np.inf))], idx[np.argmax(np.where(finite, v, -np.inf))]]
    return np.sort(np.array(out))


@pytest.mark.parametrize("block", [1 << 18, 500])  # the whole series at once, and in blocks
@pytest.mark.parametrize("seed", range(4))
def test_the_envelope_keeps_what_a_loop_over_the_columns_keeps(seed, block, monkeypatch):
    monkeypatch.setattr(series, "BLOCK_SAMPLES", block)
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 20_000))
    t[8000:] += 3.0  # a gap: columns with no sample
    x = np.round(rng.normal(0, 1, len(t)), 1)  # ties within a column
    x[rng.integers(0, len(t), 300)] = np.nan
    x[rng.integers(0, len(t), 20)] = np.inf
    x[rng.integers(0, len(t), 20)] = -np.inf
    x[100:400] = np.nan  # whole columns of no finite value
    clean = np.round(rng.normal(0, 1, len(t)), 1)  # every value finite: the direct path
    # Long spells of exact zeros, as a judged residual has: many ties a column.
    spells = np.where(rng.uniform(size=len(t)) < 0.7, 0.0, np.abs(clean))
    spells[5000:9000] = 0.0
    for values in (x, clean, spells):
        for columns in (1, 7, 100, 1600):
            expected = _loop_envelope(t, values, columns)
            np.testing.assert_array_equal(envelope_indices(t, values, columns), expected)
            np.testing.assert_array_equal(column_extremes(values, column_starts(t, columns)), expected)


def test_the_envelope_of_nothing_and_of_one_instant():
    assert len(envelope_indices(np.empty(0), np.empty(0), 10)) == 0
    np.testing.assert_array_equal(envelope_indices(np.zeros(3), np.array([2.0, 1.0, 3.0]), 10), [1, 2])


def test_a_step_through_its_corners_is_the_step_through_every_point():
    rng = np.random.default_rng(0)
    y = rng.choice([0.0, 1.0, np.nan], size=5000, p=[0.6, 0.35, 0.05])
    y[1000:3000] = 1.0
    x = np.cumsum(rng.uniform(0.1, 1.0, len(y)))
    keep = step_corners(y)
    assert keep[0] == 0 and keep[-1] == len(y) - 1 and len(keep) < len(y)
    # A post step's value at each original point, looked up on the corners alone.
    at = keep[np.searchsorted(x[keep], x, side="right") - 1]
    np.testing.assert_array_equal(y[at], y)
    assert step_corners(np.array([1.0, 1.0])).tolist() == [0, 1]


def _figure(face: str) -> Figure:
    fig = Figure(figsize=(3, 2), facecolor=face)
    ax = fig.add_subplot()
    ax.plot(np.arange(50), np.sin(np.arange(50) / 5))
    ax.set_title("m/s²")
    return fig


def test_a_png_has_the_pixels_savefig_draws_and_no_alpha_when_opaque():
    fig = _figure("white")
    png = figure_bytes(fig, "png")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    ours, theirs = Image.open(io.BytesIO(png)), Image.open(buf)
    assert ours.mode == "RGB" and theirs.mode == "RGBA" and ours.size == theirs.size
    assert np.array_equal(np.asarray(ours), np.asarray(theirs)[..., :3])
    assert ours.info["dpi"] == theirs.info["dpi"]
    assert fig.dpi == 100  # the figure's own resolution is left as it was
    clear = Image.open(io.BytesIO(figure_bytes(_figure("none"), "png")))
    assert clear.mode == "RGBA"  # a transparent face keeps its alpha


@pytest.mark.parametrize("block", [1 << 18, 500])
def test_a_gap_longer_than_a_block_of_columns_keeps_its_first_index(block, monkeypatch):
    """A logger's dropout is NaN on the grid; a block of columns all NaN has no extreme."""
    monkeypatch.setattr(series, "BLOCK_SAMPLES", block)
    t = np.arange(20_000) * 1e-3
    x = np.sin(t)
    x[2000:15_000] = np.nan
    for values in (x, np.full(len(t), np.nan)):
        np.testing.assert_array_equal(envelope_indices(t, values, 1600), _loop_envelope(t, values, 1600))
    np.testing.assert_array_equal(
        envelope_indices(np.arange(50.0), np.full(50, np.nan), 1600), np.repeat(np.arange(50), 2)
    )


@pytest.mark.parametrize("points", [30, 511, 513, 3000])  # Agg snaps a step of up to 1024 vertices
def test_the_indicator_drawn_through_its_corners_has_the_pixels_of_every_point(points):
    rng = np.random.default_rng(points)
    t = np.arange(points) * 0.1  # the windows' hop
    y = np.repeat(rng.choice([0.0, 1.0], size=points // 10 + 1), 10)[:points]

    def drawn(step) -> np.ndarray:
        fig = Figure(figsize=(11, 2))
        ax = fig.add_subplot()
        step(ax, t, y)
        ax.set_xlim(t[0], t[-1])
        ax.set_ylim(-0.5, 1.5)
        return np.asarray(Image.open(io.BytesIO(figure_bytes(fig, "png"))))

    def through_corners(ax, x, v):
        common.step_through_corners(ax, x, v)

    assert np.array_equal(drawn(through_corners), drawn(lambda ax, x, v: ax.step(x, v, where="post")))


def _parity_with_axvspans(p) -> Figure:
    """plot_parity as it was, one axvspan per interval: the reference for its pixels."""
    from suspscan.diagnosis.parity import PARITY_LIMIT

    fig = Figure(figsize=(9.0, 2.6), layout="constrained")
    ax = fig.subplots()
    ax.plot(p.time_s, p.level, lw=0.8, color="#1565c0", label="parity residual w^T a, 0.5 s mean")
    ax.plot(p.time_s, p.baseline, lw=0.8, color="#616161", label="baseline: trailing median (in-spec offsets)")
    for sign in (1, -1):
        ax.plot(p.time_s, p.baseline + sign * PARITY_LIMIT, color="#c62828", lw=0.8, ls="--")
        ax.axhline(sign * p.offset_limit, color="#c62828", lw=0.8, ls=":")
    for a, b in p.intervals:
        ax.axvspan(a, b, color="#c62828", alpha=0.15)
    ax.set_xlabel("time from the log's first message [s]")
    ax.set_ylabel("[m/s^2]")
    ax.legend(loc="upper right", fontsize=8)
    return fig


@pytest.mark.parametrize("case", ["many", "beyond the data", "none"])
def test_the_parity_figures_spans_have_the_pixels_of_one_axvspan_each(case):
    from types import SimpleNamespace

    from suspscan.report.write import plot_parity

    rng = np.random.default_rng(3)
    t = np.arange(0.0, 600.0, 0.05)
    level = np.cumsum(rng.normal(0, 0.02, len(t)))
    starts = np.sort(rng.uniform(0, 590, 300))
    intervals = {
        "many": [(float(a), float(a + rng.uniform(0.1, 3.0))) for a in starts],  # overlapping ones too
        "beyond the data": [(-40.0, 10.0), (300.0, 320.0), (590.0, 700.0)],  # the x limits follow the spans
        "none": [],
    }[case]
    p = SimpleNamespace(time_s=t, level=level, baseline=0.5 * level, offset_limit=0.6, intervals=intervals)
    ours = np.asarray(Image.open(io.BytesIO(figure_bytes(plot_parity(SimpleNamespace(parity=p)), "png"))))
    theirs = np.asarray(Image.open(io.BytesIO(figure_bytes(_parity_with_axvspans(p), "png"))))
    assert ours.shape == theirs.shape and np.array_equal(ours, theirs)
