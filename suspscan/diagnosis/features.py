"""Residual features for the evaluator (Section III-B): one pipeline object that training
and analysis share, so the two cannot drift apart.

For each residual k:

1. scale it by its designed sensor-bias DC gain, so it reads in m/s^2 of equivalent
   sensor bias (a +0.5 m/s^2 bias settles at +0.5 on either residual);
2. low-pass it (causal 2nd-order Butterworth, ``lowpass_hz``, default 0.5 Hz): the road
   reaches the residuals with a gain of about 1 across 0.2-20 Hz, while a bias is DC;
3. take out the motion common to both masses (:meth:`FeaturePipeline.common_mode_free`):
   a sag or a crest lifts both residuals alike and is no fault;
4. over sliding windows (``window_s`` long, every ``hop_s``): the mean and the standard
   deviation of the result. Both come after the low-pass because the observer isolates
   the two sensors at low frequency only: sensor noise on one sensor reaches the other
   residual's unfiltered part through V (see the README).

Residual k gets no decision in the first ``warmup_s[k]`` of a segment, three time
constants of its eigenvalue lambda_k (Theorem 1), 3 s for r1 and 8.6 s for r2 with
Lambda = diag(-1, -0.35), unless the segment gives its own (``transform``'s
``warmups_s``: ``analyze`` starts the observer from a fitted initial state and decides
once that fit settles). Before that, r2 still carries the observer's start-up error.

The classifier sees [|mean|, std]: the sign of a bias does not matter for detection.
Windows are computed in O(n) from cumulative sums, and never across a gap.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np
import scipy.signal

COMMON_MODE_BOUND = 0.35
"""Vertical curves give up to 0.3 m/s^2 common to both masses; 0.05 more for the road. [m/s^2]"""
WARMUP_TIME_CONSTANTS = 3.0
"""No decision while the observer's start-up error exceeds exp(-3) = 5 % of its start. [-]"""


@dataclass(frozen=True)
class WindowFeatures:
    """Features of every window of a run.

    Attributes
    ----------
    time_s : array (n,)
        Decision time of each window: its last sample. [s]
    mean : array (n, 2)
        Mean of the low-passed scaled residuals r1, r2. [m/s^2]
    std : array (n, 2)
        Standard deviation of the low-passed scaled residuals. [m/s^2]
    valid : array (n, 2) of bool
        The window ends after the residual's warm-up; only valid windows are decided.

    """

    time_s: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    valid: np.ndarray

    def X(self, k: int) -> np.ndarray:
        """Classifier input for residual k: [|mean_k|, std_k], shape (n, 2)."""
        return np.column_stack([np.abs(self.mean[:, k]), self.std[:, k]])


@dataclass(frozen=True)
class FeaturePipeline:
    """Residuals to window features; see the module docstring.

    Attributes
    ----------
    dc_gain : (float, float)
        Designed sensor-bias DC gain of r1 and r2 (the diagonal of
        :meth:`FaultIsolationObserver.sensor_bias_dc_gain`). [-]
    lowpass_hz : float
        Low-pass corner. [Hz]
    window_s, hop_s : float
        Window length and spacing. [s]
    warmup_s : (float, float)
        Per residual, no window ending in the first ``warmup_s[k]`` of a segment is
        valid, while the observer and the low-pass settle from their start. [s]
    eigenvalues : (float, float)
        The observer's Lambda, at which each residual settles. [1/s]
    common_mode_bound : float
        Largest vertical acceleration common to both masses that is taken for motion,
        not a fault (see :meth:`common_mode_free`). [m/s^2]
    """

    dc_gain: tuple[float, float]
    lowpass_hz: float = 0.5
    window_s: float = 1.0
    hop_s: float = 0.1
    warmup_s: tuple[float, float] = (3.0, 3.0 / 0.35)
    eigenvalues: tuple[float, float] = (-1.0, -0.35)
    common_mode_bound: float = COMMON_MODE_BOUND

    def for_design(self, dc_gain: tuple[float, float], eigenvalues: tuple[float, float]) -> FeaturePipeline:
        """This pipeline set for one vehicle's observer: its sensor-bias DC gains scale
        the residuals, and the warm-up is ``WARMUP_TIME_CONSTANTS`` time constants
        1/|lambda_k| of its eigenvalues (Theorem 1) [s]."""
        warmup = tuple(WARMUP_TIME_CONSTANTS / abs(lam) for lam in eigenvalues)
        lam = (float(eigenvalues[0]), float(eigenvalues[1]))
        return replace(self, dc_gain=(float(dc_gain[0]), float(dc_gain[1])), warmup_s=warmup, eigenvalues=lam)

    def to_dict(self) -> dict[str, object]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @property
    def settle_s(self) -> float:
        """How long a disturbance stays in the low-passed residual: one period of the
        low-pass corner (2 s at 0.5 Hz). [s]"""
        return 1.0 / self.lowpass_hz

    def scaled(self, r: np.ndarray) -> np.ndarray:
        """Residuals in m/s^2 of equivalent sensor bias."""
        return r / np.asarray(self.dc_gain)

    def lowpassed(self, scaled: np.ndarray, sample_rate: float) -> np.ndarray:
        """Causal low-pass, started in steady state at the mean of the first 0.5 s."""
        sos = scipy.signal.butter(2, self.lowpass_hz, fs=sample_rate, output="sos")
        head = scaled[: max(1, int(round(0.5 * sample_rate)))].mean(axis=0)
        zi = scipy.signal.sosfilt_zi(sos)[:, :, None] * head[None, None, :]
        return scipy.signal.sosfilt(sos, scaled, axis=0, zi=zi)[0]

    def common_mode_free(
        self,
        low: np.ndarray,
        sample_rate: float,
        faulty_since: tuple[int | None, int | None] = (None, None),
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Low-passed scaled residuals (N, 2) with the motion common to both masses
        taken out (into ``out`` when given). [m/s^2]

        Below 0.5 Hz both residuals follow a vertical acceleration that lifts the
        whole corner (a sag or a crest, v^2 / R): each alone would read it as a sensor
        bias. With one faulty sensor at a time, the healthy sensor's residual carries
        the common part alone, and a vertical curve's common part stays within
        ``common_mode_bound``. So for each residual the common part is the smaller in
        magnitude of it and the other one, clipped to the bound, and is subtracted.
        Each residual settles at its own eigenvalue, so the other one is first
        retimed to it by (s - lambda_j) / (s - lambda_k) * lambda_k / lambda_j (DC
        gain 1).

        Once a sensor is found faulty (from the sample ``faulty_since[j]``, an index
        into ``low``), the roles are known. Its own residual is then judged as it is,
        so that a curve cannot hide its bias. For the other residual, the faulty one is
        a reference once its bias is taken off: their difference (in which the common
        motion cancels), in the faulty residual's own time, followed while it settles
        and then held, before the retiming. So a
        second bias on the other sensor later is still seen, and a curve after a first
        fault is still taken for motion, as long as the first fault stays a constant
        bias.

        Limits: equal biases appearing on both sensors at once look common and are not
        seen; during a curve, a first bias of the opposite sign and less than twice the
        curve's acceleration is put on the other sensor first, and stays there until
        its own sensor is found too.
        """
        out = np.empty_like(low) if out is None else out
        bound = self.common_mode_bound
        lam = self.eigenvalues
        for k, j in ((0, 1), (1, 0)):
            reference = low[:, j].copy()
            if faulty_since[j] is not None and faulty_since[j] < len(low):
                # Residual j's bias, in j's own time: the difference from residual k
                # (retimed to j), in which common motion cancels, followed while j
                # settles (three time constants) and then held; causal. It comes off
                # before the retiming, so that none of j's approach to its bias is left
                # to reach k at k's slower rate.
                i0 = int(faulty_since[j])
                n = max(1, min(len(low) - i0, int(round(WARMUP_TIME_CONSTANTS / abs(lam[j]) * sample_rate))))
                level = reference[i0:] - retimed(low[:, k], sample_rate, lam[k], lam[j])[i0:]
                level[n:] = level[n - 1]
                reference[i0:] -= level
            other = retimed(reference, sample_rate, lam[j], lam[k])
            del reference
            # A block of samples at a time, in cache: an hour at 1 kHz is 29 MB a column.
            judged_from = len(low) if faulty_since[k] is None else int(faulty_since[k])
            for a in range(0, len(low), COMMON_BLOCK):
                b = min(len(low), a + COMMON_BLOCK)
                own, theirs = low[a:b, k], other[a:b]
                common = np.where(np.abs(own) <= np.abs(theirs), own, theirs)
                np.clip(common, -bound, bound, out=common)
                common[max(0, judged_from - a) :] = 0.0  # k is faulty: judged as it is from then on
                np.subtract(own, common, out=out[a:b, k])
        return out

    def judged(
        self,
        r: np.ndarray,
        sample_rate: float,
        time_s: np.ndarray,
        segments: list[tuple[int, int]],
        faulty_since_s: tuple[float | None, float | None] = (None, None),
        lowpassed: np.ndarray | None = None,
    ) -> np.ndarray:
        """The series the windows are taken from, (N, 2), NaN outside ``segments``:
        steps 1-3 of the module docstring, restarted in each segment. [m/s^2]
        ``lowpassed``: steps 1-2 already taken in each segment (as :meth:`lowpassed` of
        :meth:`scaled` gives them), else they are."""
        out = np.full(r.shape, np.nan)
        for start, stop in segments:
            if lowpassed is not None:
                low = lowpassed[start:stop]
            else:
                low = self.lowpassed(self.scaled(r[start:stop]), sample_rate)
            since = tuple(None if t is None else int(np.searchsorted(time_s[start:stop], t)) for t in faulty_since_s)
            self.common_mode_free(low, sample_rate, since, out=out[start:stop])
            del low
        return out

    def transform(
        self,
        r: np.ndarray,
        sample_rate: float,
        time_s: np.ndarray,
        segments: list[tuple[int, int]] | None = None,
        faulty_since_s: tuple[float | None, float | None] = (None, None),
        warmups_s: list[tuple[float, float]] | None = None,
    ) -> WindowFeatures:
        """Window features of residuals ``r`` (N, 2) sampled at ``time_s`` [s].

        ``segments`` are the [start, stop) index ranges of valid data; the low-pass
        restarts in each one and no window crosses a boundary. ``faulty_since_s`` is
        when each sensor was first found faulty, if it was [s]: from then on the roles
        are known (:meth:`common_mode_free`). ``warmups_s`` gives each
        segment's own warm-up (the observer's fitted start), else ``warmup_s`` applies.
        """
        segments = segments if segments is not None else [(0, len(r))]
        series = self.judged(r, sample_rate, time_s, segments, faulty_since_s)
        return self.windows(series, sample_rate, time_s, segments, warmups_s)

    def windows(
        self,
        series: np.ndarray,
        sample_rate: float,
        time_s: np.ndarray,
        segments: list[tuple[int, int]],
        warmups_s: list[tuple[float, float]] | None = None,
        excluded: np.ndarray | None = None,
    ) -> WindowFeatures:
        """Window features of a :meth:`judged` series (step 4 of the module docstring).
        A window is not valid where an ``excluded`` sample (N,) of bool (a clipped one)
        lies in it or within :meth:`settle_s` before it."""
        w = max(2, int(round(self.window_s * sample_rate)))
        touched = None if excluded is None else recently(excluded, w + int(round(self.settle_s * sample_rate)))
        hop = max(1, int(round(self.hop_s * sample_rate)))
        times, means, stds, valid = [], [], [], []
        for i, (start, stop) in enumerate(segments):
            warmup = np.round(np.asarray(warmups_s[i] if warmups_s else self.warmup_s) * sample_rate)
            if stop - start < w:
                continue
            low = series[start:stop]
            first = max(w, int(warmup.min()))
            ends = np.arange(first, stop - start + 1, hop)  # exclusive window ends
            if len(ends) == 0:
                continue
            mean, mean_square = _window_means(low, ends, w)
            means.append(mean)
            stds.append(np.sqrt(np.maximum(mean_square - mean**2, 0)))
            times.append(time_s[start + ends - 1])
            ok = ends[:, None] >= warmup[None, :]
            if touched is not None:
                ok &= ~touched[start + ends - 1, None]
            valid.append(ok)
        if not times:
            return WindowFeatures(np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2), dtype=bool))
        return WindowFeatures(np.concatenate(times), np.concatenate(means), np.concatenate(stds), np.concatenate(valid))


LATCH_PASSES = 4
"""At most this many passes to settle which sensors are found faulty, and from when
(the roles of :meth:`FeaturePipeline.common_mode_free`)."""

COMMON_BLOCK = 1 << 15
"""Samples of :meth:`FeaturePipeline.common_mode_free` taken together. [-]"""


def retimed(x: np.ndarray, sample_rate: float, lam_from: float, lam_to: float) -> np.ndarray:
    """x filtered by (s - lam_from) / (s - lam_to) * lam_to / lam_from (bilinear), from
    steady state: a first-order response at lam_from becomes one at lam_to."""
    if lam_from == lam_to:
        return x.copy()
    b, a = scipy.signal.bilinear([1.0, -lam_from], [1.0, -lam_to], fs=sample_rate)
    b = b * lam_to / lam_from
    zi = scipy.signal.lfilter_zi(b, a) * x[0]
    return scipy.signal.lfilter(b, a, x, zi=zi)[0]


def recently(mask: np.ndarray, n: int) -> np.ndarray:
    """True where ``mask`` (N,) holds at this sample or any of the n - 1 before it."""
    mask = np.asarray(mask, dtype=bool)
    if n < 1 or not mask.any():  # the usual case: nothing saturates
        return np.zeros(len(mask), dtype=bool)
    # How many hold in [i - n + 1, i], by a cumulative count: 4x faster than a running maximum.
    count = np.cumsum(mask, dtype=np.int64)
    count[n:] -= count[:-n]  # numpy copies an overlapping operand first
    return count > 0


def _window_means(x: np.ndarray, ends: np.ndarray, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Means of x and of x**2 over x[end - w : end] for every end, by cumulative sums:
    O(n), in one array of sums (an hour's is 58 MB, and x**2 as many): the squares' sums
    taken a block at a time, each block's first square added to the sum before it, so
    that every sum is the one a single cumulative sum gives."""
    c = np.empty((len(x) + 1, x.shape[1]))
    c[0] = 0.0
    np.cumsum(x, axis=0, out=c[1:])
    mean = (c[ends] - c[ends - w]) / w
    for a in range(0, len(x), WINDOW_BLOCK):
        b = min(len(x), a + WINDOW_BLOCK)
        squares = x[a:b] ** 2
        squares[0] += c[a]  # c[a]: the sum of the squares before this block
        np.cumsum(squares, axis=0, out=c[a + 1 : b + 1])
    return mean, (c[ends] - c[ends - w]) / w


WINDOW_BLOCK = 1 << 15
"""Samples of :func:`_window_means` squared together. [-]"""
