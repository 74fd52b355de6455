"""The two traditional detectors the SVM is compared with.

Limit checking, as automotive practice does it, on the conditioned signals:

- range: the sample sits at the sensor's full scale (marked by conditioning); beyond it
  (``beyond``, conditioning's ``over_range``) is what a healthy sensor cannot output,
  which the headline verdict counts as a fault;
- flat line: the signal moves less than ``flatline_tolerance`` over ``flatline_s``
  (a stuck or lost sensor; real accelerometers always show some noise);
- rate of change: consecutive samples differ by more than ``rate_limit`` x dt, a
  physically impossible jerk. The default limit is 100 full scales per second
  (1961 m/s^3 for a +-2 g sensor, 49033 m/s^3 for +-50 g).

The fixed residual threshold is the traditional residual evaluator the paper replaces:
the low-passed scaled residual beyond ``RESIDUAL_THRESHOLD`` (0.25 m/s^2 of equivalent
sensor bias, half the paper's 0.5 m/s^2 test fault).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.ndimage

from suspscan.diagnosis.conditioning import Signals

RESIDUAL_THRESHOLD = 0.25  # [m/s^2] of equivalent sensor bias
FLATLINE_S = 0.2  # [s]
FLATLINE_TOLERANCE = 1e-4  # peak-to-peak [m/s^2]
RATE_FULL_SCALES_PER_S = 100.0


@dataclass(frozen=True)
class LimitCheck:
    """Per-sample results of limit checking for one sensor: at full scale (``range``),
    beyond it (``beyond``), a flat line and a rate of change beyond the limit."""

    range: np.ndarray
    flatline: np.ndarray
    rate: np.ndarray
    beyond: np.ndarray

    @property
    def any(self) -> np.ndarray:
        return self.range | self.flatline | self.rate


def limit_check(signals: Signals, ranges: tuple[float, float]) -> tuple[LimitCheck, LimitCheck]:
    """Limit checking of both sensors; ``ranges`` are the full scales [m/s^2]."""
    out = []
    fs = signals.sample_rate
    n_flat = max(2, int(round(FLATLINE_S * fs)))
    for k in range(2):
        x = signals.accel[:, k]
        valid = signals.valid
        # Flat line: peak-to-peak over a sliding window (computed on valid samples only).
        flat = np.zeros(len(x), dtype=bool)
        for start, stop in signals.segments:
            seg = x[start:stop]
            if len(seg) < n_flat:
                continue
            # A still window has every step in it below the tolerance (a step is at most the
            # peak-to-peak): without a run of n_flat - 1 such steps nothing is still, and the
            # running extremes are not needed. A NaN step does not break a run here.
            if not _has_run(~(np.abs(np.diff(seg)) >= FLATLINE_TOLERANCE), n_flat - 1):
                continue
            # Peak-to-peak over the window ending at each sample, by O(n) running extremes.
            hi = scipy.ndimage.maximum_filter1d(seg, n_flat, origin=(n_flat - 1) // 2)
            lo = scipy.ndimage.minimum_filter1d(seg, n_flat, origin=(n_flat - 1) // 2)
            still = (hi - lo) < FLATLINE_TOLERANCE
            still[: n_flat - 1] = False
            if not still.any():  # the usual case: nothing to mark
                continue
            # Mark the whole window behind each still window end.
            c = np.concatenate([[0], np.cumsum(still)])
            i = np.arange(len(seg))
            flat[start:stop] = (c[np.minimum(i + n_flat, len(seg))] - c[i]) > 0
        rate = np.zeros(len(x), dtype=bool)
        jump = np.abs(np.diff(x)) * fs > RATE_FULL_SCALES_PER_S * ranges[k]
        rate[1:] = jump & valid[1:] & valid[:-1]
        beyond = np.zeros(len(x), dtype=bool) if signals.over_range is None else signals.over_range[:, k].copy()
        out.append(LimitCheck(signals.clipped[:, k].copy(), flat & valid, rate, beyond))
    return out[0], out[1]


def _has_run(flags: np.ndarray, n: int) -> bool:
    """Whether ``flags`` (m,) holds n True in a row."""
    if n <= 0:
        return True
    if len(flags) < n or not flags.any():
        return False
    # Run lengths from the indices of the False: the longest gap between two of them.
    breaks = np.flatnonzero(~flags)
    edges = np.concatenate([[-1], breaks, [len(flags)]])
    return bool(np.max(np.diff(edges)) - 1 >= n)


def residual_threshold(scaled_lowpassed: np.ndarray, threshold: float = RESIDUAL_THRESHOLD) -> np.ndarray:
    """Per-sample flags of the fixed-threshold evaluator, shape (N, 2)."""
    return np.abs(scaled_lowpassed) > threshold
