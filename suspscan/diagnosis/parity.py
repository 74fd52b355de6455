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

Gains and inversions (:func:`gain_fits`): a sensor i that reads g a_i makes p = w_i (g - 1)
a_i, the sensor's own signal scaled, which the level test sees only where a_i has a
mean over 0.5 s, and an inversion (g = -1) on a gravity-free channel leaves no static
-2 g to see. In the band of the body modes p is regressed on each sensor's own signal
over sliding windows: the sensor whose signal explains p (and clearly better than the
others, which share the body's heave) is named, and the fit's slope gives g. The test
judges only while the body moves; a still car gives no decision, and neither does a
motion that two sensors share (pure heave; bumps met by both wheels of an axle at once,
which leave those two sensors alike).

Limits: body bending and torsion, sensors mounted off the plate (on a subframe, say) and
gross tilts break the rigid-body premise and leave road motion in p; three body sensors
give no parity; the full-car simulator's body is exactly rigid, so simulated parity is
an upper bound on what a real car gives.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.signal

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


GAIN_BAND_HZ = (0.5, 5.0)
"""The band of the gain test: the body's heave, pitch and roll modes (1-2 Hz), where the
body is a plate; above it the wheel hop and the body's own modes, below it offsets and
drifts, which a gain does not scale. [Hz]"""
GAIN_WINDOW_S = 4.0
"""A window of the gain test: a few periods of the body modes. [s]"""
GAIN_STEP_S = 0.5
"""The windows' spacing. [s]"""
GAIN_MOTION_MIN = 0.03
"""The band RMS every body sensor must reach for a window to be judged: below it the
body barely moves and p holds the sensors' noise, which any a_i "explains" in part
(a still car: no decision, not an alarm). Three times the band RMS of a 0.125 m/s^2 CAN
quantum at 100 Hz (0.011); the calibration drives' least was 0.033, between two bumps
(``benchmarks/results/car_gain_calibration.json``). [m/s^2]"""
GAIN_EXPLAINED_MIN = 0.8
"""The share of p's band variance the best sensor must explain. Set before the
calibration drives (0.4 h healthy, 24 faults, every effect on half): their healthy
windows' largest share was 0.49, a margin of 0.31; a fault's own sensor explained at
least 0.77 (between bumps, where the others explain as much and none is named). [-]"""
GAIN_SEPARATION = 0.5
"""The best sensor's unexplained share of p's band variance may be at most this share of
the next best one's: the four signals all carry the body's heave, and in pure heave
every sensor explains p alike and none is named. [-]"""
GAIN_STEADY = 0.25
"""The slopes of p on the named sensor's signal in the two halves of a window may differ
by at most this share of the larger: a gain scales the whole window alike. [-]"""
GAIN_LIMIT = 0.2
"""|g - 1| beyond which a gain is a fault: 1.2 and 0.8 pass. [-]"""
GAIN_CONFIRM_S = 2.0
"""A run of flagged windows counts once it lasts this long. [s]"""


@dataclass(frozen=True)
class GainFits:
    """The parity residual regressed on each body sensor's own signal, window by window.

    ``time_s`` is each window's end [s]; ``explained`` (M, 4) the share of p's band
    variance each sensor's signal explains, ``factor`` (M, 4) the gain it implies
    (1 / (1 - c_i / w_i), see :func:`gain_fits`) [-], ``motion`` (M, 4) each sensor's band
    RMS [m/s^2]; ``decided`` where the body moved enough to judge, ``best`` the sensor
    that explains most, and ``flagged`` the windows whose best fit is a gain fault.
    ``sxy`` and ``sxx`` (M, 4) keep each window's sums p a_i and a_i^2 [m^2/s^4] so that
    a run of windows can be fitted as one; ``weights`` the parity vector they were
    fitted with.
    """

    time_s: np.ndarray
    explained: np.ndarray
    factor: np.ndarray
    motion: np.ndarray
    decided: np.ndarray
    best: np.ndarray
    flagged: np.ndarray
    sxy: np.ndarray
    sxx: np.ndarray
    weights: np.ndarray


def gain_fits(time_s: np.ndarray, body: np.ndarray, weights: np.ndarray, sample_rate: float) -> GainFits:
    """The gain test of four body sensors ``body`` (N, 4) [m/s^2] on one grid ``time_s`` [s].

    A gain g on sensor i (it reads g a_i) leaves p = w^T a = w_i (g - 1) a_i = c_i m_i, with
    m_i = g a_i what the sensor reads: p is the sensor's own signal, scaled by
    c_i = w_i (g - 1) / g, so g = 1 / (1 - c_i / w_i) (an inversion, g = -1: c_i = 2 w_i).
    In each window of ``GAIN_WINDOW_S`` the band-passed p is regressed on each sensor's
    band-passed signal. The four signals are correlated (they all carry the body's
    heave), so one fit is not enough: the sensor whose fit explains most of p is the
    one named; a window counts only where it explains ``GAIN_EXPLAINED_MIN``, every
    sensor moves by ``GAIN_MOTION_MIN``, and only where it explains clearly more than the
    next best (``GAIN_SEPARATION``). Gaps (NaN) are bridged by a straight line for
    the filter, and a window with any gap in it is not judged.
    """
    body = np.asarray(body, dtype=float)
    n = int(round(GAIN_WINDOW_S * sample_rate))
    step = max(1, int(round(GAIN_STEP_S * sample_rate)))
    empty = np.zeros((0, 4))
    if len(body) < max(n, 16):
        z = np.zeros(0)
        return GainFits(z, empty, empty, empty, z.astype(bool), z.astype(int), z.astype(bool), empty, empty, weights)
    ok = np.isfinite(body).all(axis=1)
    k = np.arange(len(body))
    filled = np.column_stack([np.interp(k, k[ok], body[ok, j]) if ok.any() else np.zeros(len(k)) for j in range(4)])
    high = min(GAIN_BAND_HZ[1], 0.45 * sample_rate)
    sos = scipy.signal.butter(2, (GAIN_BAND_HZ[0], high), "bandpass", fs=sample_rate, output="sos")
    x = scipy.signal.sosfiltfilt(sos, filled - filled.mean(axis=0), axis=0)
    p = x @ weights

    ends = np.arange(n, len(body) + 1, step)

    def running(y: np.ndarray) -> np.ndarray:
        return np.concatenate([np.zeros((1, *y.shape[1:])), np.cumsum(y, axis=0)])

    def sums(c: np.ndarray, first: int = 0, last: int = n) -> np.ndarray:
        # Sums over samples first .. last - 1 of each window (n samples, ``step`` apart).
        return c[ends - n + last] - c[ends - n + first]

    cxy, cxx = running(x * p[:, None]), running(x**2)
    sxy, sxx, spp = sums(cxy), sums(cxx), sums(running(p**2))
    # The slope in either half of each window: a gain holds all through, the transient
    # of a step (a bias, a lost signal) through the band-pass sits mostly in one half.
    half = n // 2
    with np.errstate(invalid="ignore", divide="ignore"):
        slopes = [sums(cxy, a, b) / sums(cxx, a, b) for a, b in ((0, half), (half, n))]
    gaps = sums(running((~ok).astype(float)))
    with np.errstate(invalid="ignore", divide="ignore"):
        explained = np.where(sxx * spp[:, None] > 0, sxy**2 / (sxx * spp[:, None]), 0.0)
        factor = 1.0 / (1.0 - sxy / sxx / weights)
    motion = np.sqrt(sxx / n)
    decided = (gaps == 0) & (motion >= GAIN_MOTION_MIN).all(axis=1)
    ranked = np.sort(explained, axis=1)
    best = np.argmax(explained, axis=1)
    rows = np.arange(len(best))
    named = (1 - ranked[:, -1]) <= GAIN_SEPARATION * (1 - ranked[:, -2])
    c1, c2 = slopes[0][rows, best], slopes[1][rows, best]
    with np.errstate(invalid="ignore"):
        steady = np.abs(c1 - c2) <= GAIN_STEADY * np.maximum(np.abs(c1), np.abs(c2))
    flagged = (
        decided
        & named
        & steady
        & (explained[rows, best] >= GAIN_EXPLAINED_MIN)
        & (np.abs(factor[rows, best] - 1) > GAIN_LIMIT)
    )
    return GainFits(time_s[ends - 1], explained, factor, motion, decided, best, flagged, sxy, sxx, weights)
