"""Cross-corner redundancy of four body accelerometers: one parity equation, beyond the
paper's quarter car.

At low frequency the body is close to a rigid plate: its heave, pitch and roll
accelerations fix the vertical acceleration at every body point, a_i = z'' - x_i theta''
+ y_i phi'' (the axes of :mod:`suspscan.config.car`). Four body sensors measure four points of
a three-dimensional motion, so a = G m with G = [1, -x_i, y_i] (4 x 3) leaves one
direction w with w^T G = 0: the parity residual p = w^T a is zero for any motion, any
road and any suspension, and a bias b on sensor i makes it w_i b. One equation cannot say
which sensor it is: :func:`isolate` combines it with the corners' FIO body residuals,
which settle at -b on the faulty corner and at 0 elsewhere.

In-spec offsets: every body sensor may carry a static offset of up to ``OFFSET_SPEC``
from the start, and p sums them, w^T o, up to ``OFFSET_SPEC * sum |w_i|`` (0.1 m/s^2
each and sum |w_i| near 4 on a rectangular layout give 0.4, four times the limit); a
thermal drift within spec moves them slowly. So p is judged in two ways
(:func:`parity_flags`): its change from its own baseline beyond ``PARITY_LIMIT``, and
its level beyond :func:`offset_limit`, more than four in-spec offsets can sum to. The
baseline (:func:`parity_baseline`) is the median level over the last ``BASELINE_TRAIL_S``
(over the first ``BASELINE_S`` at the log's start): a step of offset (a bias from some
moment on) is flagged until the baseline has taken it in, half that window later; a
warm-up drift of up to 0.05 m/s^2 per sensor (time constant 180 s) moves p by at most
0.06 m/s^2 in it. An offset present from the start, or one the baseline has taken in,
is found by the offset limit only. A common offset or a common drift of all four
sensors cancels exactly (w is orthogonal to the column of ones in G).

Limits: body bending and torsion, sensors mounted off the plate (on a subframe, say) and
gross tilts break the rigid-body premise and leave road motion in p; three body sensors
give no parity; the full-car simulator's body is exactly rigid, so simulated parity is
an upper bound on what a real car gives.
"""

from __future__ import annotations

import warnings

import numpy as np

PARITY_MEAN_S = 0.5
"""Averaging of the parity residual: it removes the sensors' white noise, which a bias
does not have. [s]"""
PARITY_LIMIT = 0.1
"""Change of the parity level from its baseline flagged: half the 0.2 m/s^2 body bias it
is meant to find on the largest weight. [m/s^2]"""
BASELINE_S = 4.0
"""At the log's start the baseline is the median over its first seconds, from one
averaging window on (over what there is in a shorter log). [s]"""
BASELINE_TRAIL_S = 60.0
"""Afterwards it is the median over the trailing seconds, read in 1 s blocks. [s]"""
OFFSET_SPEC = 0.1
"""The static offset a healthy body sensor may carry from the start, the +-0.1 m/s^2 of
the in-spec offsets the level test allows too. [m/s^2]"""


def parity_weights(geometry: np.ndarray) -> np.ndarray:
    """The parity vector w (4,) of four body sensors with rows [1, -x_i, y_i]: w^T G = 0,
    scaled to a largest entry of 1, so that a bias on that sensor reads as itself. [-]"""
    geometry = np.asarray(geometry, dtype=float)
    if geometry.shape != (4, 3):
        raise ValueError(f"parity needs four body sensors (a 4 x 3 geometry), found {geometry.shape}")
    _, singular, vt = np.linalg.svd(geometry.T)
    if singular[-1] < 1e-9 * singular[0]:
        raise ValueError("the body sensors lie on one line: their geometry fixes no plane")
    w = vt[-1]
    return w / w[np.argmax(np.abs(w))]


def parity_residual(body: np.ndarray, weights: np.ndarray, sample_rate: float) -> np.ndarray:
    """p = w^T a, averaged over the last ``PARITY_MEAN_S`` (the first samples over what
    there is), for body accelerations ``body`` (N, 4) on one grid; a gap (NaN in any
    sensor) is left out of the mean, and a window of nothing but gap is NaN. [m/s^2]"""
    p = np.asarray(body, dtype=float) @ weights
    valid = np.isfinite(p)
    n = max(1, int(round(PARITY_MEAN_S * sample_rate)))
    c = np.concatenate([[0.0], np.cumsum(np.where(valid, p, 0.0))])
    m = np.concatenate([[0], np.cumsum(valid)])
    k = np.arange(1, len(p) + 1)
    lo = np.maximum(k - n, 0)
    count = m[k] - m[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, (c[k] - c[lo]) / count, np.nan)


def parity_baseline(level: np.ndarray, sample_rate: float) -> np.ndarray:
    """The parity level's baseline at each sample: the median of its 1 s block medians
    over the last ``BASELINE_TRAIL_S``, or over the first ``BASELINE_S`` while the log is
    younger, from one averaging window on (what the in-spec offsets sum to, w^T o,
    with the road's share averaged out); 0 for a log shorter than one window. [m/s^2]"""
    first = max(1, int(round(PARITY_MEAN_S * sample_rate))) - 1
    block = max(1, int(round(sample_rate)))
    judged = level[first:]
    if not len(judged):
        return np.zeros_like(level)
    count = -(-len(judged) // block)
    padded = np.full(count * block, np.nan)
    padded[: len(judged)] = judged
    with warnings.catch_warnings():  # a block of nothing but gap has no median: NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        medians = np.nanmedian(padded.reshape(count, block), axis=1)  # (blocks,)
    start = max(1, min(count, int(round(BASELINE_S))))
    trail = max(start, int(round(BASELINE_TRAIL_S)))
    # Block k is judged against blocks k - trail .. k - 1 (NaN before the first), and
    # the first ``start`` blocks against blocks 0 .. start - 1.
    trailing = np.lib.stride_tricks.sliding_window_view(np.concatenate([np.full(trail, np.nan), medians]), trail)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        baseline = np.nanmedian(trailing[:count], axis=1)
        baseline[:start] = np.nanmedian(medians[:start])
    baseline = np.nan_to_num(baseline)  # no level at all yet: no offsets known
    out = np.repeat(baseline, block)[: len(judged)]
    return np.concatenate([np.full(first, out[0]), out])


def offset_limit(weights: np.ndarray) -> float:
    """The parity level no four in-spec offsets reach: ``OFFSET_SPEC * sum |w_i|``, plus
    ``PARITY_LIMIT`` for the road and noise left in the averaged level. [m/s^2]"""
    return OFFSET_SPEC * float(np.abs(weights).sum()) + PARITY_LIMIT


def parity_flags(
    level: np.ndarray, sample_rate: float, weights: np.ndarray, baseline: np.ndarray | None = None
) -> np.ndarray:
    """True where the averaged parity residual has changed from its ``baseline``
    (:func:`parity_baseline` when not given) by more than ``PARITY_LIMIT``, or lies
    beyond :func:`offset_limit`, from one averaging window on; never in a gap (NaN)."""
    if baseline is None:
        baseline = parity_baseline(level, sample_rate)
    with np.errstate(invalid="ignore"):
        out = (np.abs(level - baseline) > PARITY_LIMIT) | (np.abs(level) > offset_limit(weights))
    out[: max(1, int(round(PARITY_MEAN_S * sample_rate))) - 1] = False
    return out


def isolate(level: float, bias_estimates: np.ndarray, weights: np.ndarray) -> tuple[int, np.ndarray]:
    """Which body sensor a parity level points at, with the corners' FIO estimates of
    their body-sensor bias (each corner's low-passed body residual scaled to m/s^2 of
    bias, in the four sensors' order) [m/s^2].

    A bias b on sensor i gives the parity level w_i b and the bias estimate b on corner
    i, 0 on the others. "A bias on j" thus predicts the estimates level / w_j on j and 0
    elsewhere; the sensor whose prediction fits best is returned, with every sensor's
    misfit (the squared distance of the estimates from its prediction). A corner with no
    estimate (NaN) is left out of the distance: a bias there predicts 0 on all the
    others. [m/s^2, m^2/s^4]
    """
    estimates = np.asarray(bias_estimates, dtype=float)
    known = ~np.isnan(estimates)  # NaN: a corner without an FIO (no wheel sensor)
    misfit = np.empty(len(weights))
    for j, w in enumerate(weights):
        predicted = np.zeros(len(weights))
        predicted[j] = level / w if abs(w) > 1e-9 else np.inf
        misfit[j] = float(np.sum((estimates[known] - predicted[known]) ** 2))
    return int(np.argmin(misfit)), misfit
