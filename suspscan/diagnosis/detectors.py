"""Signal detectors beside the FIO + SVM, each isolated by construction: it looks at one
raw channel only, so a fault on one sensor cannot raise it on the other.

- **Noise.** Above the suspension's dynamics the two channels are independent: noise on
  the body sensor is on the body sensor. In the band from ``NOISE_BAND_FACTOR`` times the
  wheel-hop frequency to 0.45 times the sample rate (at most ``NOISE_TOP_HZ``), what the
  road drives falls with frequency (a road of waviness 2 gives a wheel acceleration
  density falling as 1/f above the wheel hop, and the body sees that through the
  suspension, falling faster), while white sensor noise is flat. The power in the band's
  upper half, less what the lower half's power predicts for a 1/f fall, reads the white
  part: a noise density [m/s^2/sqrt(Hz)] that does not depend on the sample rate. Each
  bin's power is the median over the frames of a window, which keeps impacts (a bump, a
  pothole: a few frames) and a tone sweeping with rpm out of it; a bin far above its
  neighbours in frequency (a steady tone: an engine order at constant rpm, a wheel's
  once-per-revolution line, a mount mode) is cut to them. A window is flagged when that
  density exceeds the sensor's limit (``[sensors] sprung_noise_limit`` /
  ``unsprung_noise_limit``) raised with the road's own density in the band
  (:meth:`NoiseReading.limit`): road texture at speed fills the band with motion, and
  the reading, a difference of two estimated powers, spreads with it.
  Below ``min_noise_rate_hz`` the band is too narrow to split (100 Hz on Table I leaves
  34-45 Hz): the test then reads the band's whole density, road included, against the
  higher ``WHOLE_BAND_LIMITS``, so it finds only heavy noise there. Those limits rise
  with the road's excitation read on the wheel in the wheel-hop band (less the band's
  own power, which white noise on the wheel lifts as much): there the body's limit
  depends on the wheel's channel, the one exception to the isolation above. A body
  sensor checked alone reads that excitation on its own channel (``ALONE_ROAD_RATIO``).
- **Spikes.** A sample far off the straight line through its neighbours, by more than
  ``SPIKE_SIGMAS`` robust standard deviations of that prediction error over its second
  and by at least ``SPIKE_MIN`` and ``SPIKE_JERK`` times the sample interval, with its
  neighbours on one level and the signal around them moving in steps well below the
  spike (``SPIKE_STEPS``).
- **Dropouts.** The channel held at exactly one value for ``HOLD_MIN_S`` (at least
  ``HOLD_MIN_SAMPLES`` samples) but shorter than the flat-line check's window, away from
  the sensor's full scale (a saturated sensor holds its limit), where the signal around
  the run makes the repeat unlikely at the channel's quantum (:func:`unlikely_runs`).
  A float channel (no quantum) never repeats a value while it moves: every such run is
  a dropout there. A coarse converter (a 10-bit IMU on CAN, 0.125 m/s^2) repeats
  values as a matter of course: a signal that moves less than a quantum over the run
  stays on one level.
- **Flat line on a quantised channel.** The same judgement on the flat-line check's
  runs (at least ``FLATLINE_S``): a still vehicle and a stuck sensor both hold one level
  when the signal around moves less than a quantum, and no test on the one channel can
  tell them apart. Such a run is not flagged; a note says so (:func:`flat_line_notes`).

- **Level.** The FIO + SVM judges the low-passed residual, which approaches a bias at
  the observer's eigenvalue (9): on Table I the wheel residual at lambda_2 = -0.35 /s
  takes 2 s to reach half of it. The level test retimes each judged residual to at
  least ``LEVEL_EIGENVALUE`` (:func:`suspscan.diagnosis.features.retimed`, DC gain 1, so a bias
  still reads at its size), averages it over ``LEVEL_MEAN_S`` and flags it beyond
  ``LEVEL_LIMIT`` (or the false-alarm budget's limit per sensor where it calibrates one,
  :mod:`suspscan.diagnosis.budget`), above the +-0.1 m/s^2 in-spec offsets and the common motion that
  stays after the common-motion step. Faster retiming lifts the road's share of the
  residual faster than it shortens the delay (``benchmarks/level_test.py``).

- **Rate of change.** A jump |a[n] - a[n-1]| against a limit that follows the channel's
  own movement (:func:`rate_of_change`): the limit-checking baseline's fixed rate limit
  is a jerk no healthy car reaches on a smooth road but one a body sensor on a bracket
  mode passes on a rough one, where every step grows with the excitation. The
  excitation is the median step over ``RATE_BLOCK_S`` blocks (the largest of a block
  and its two neighbours, so that a rough patch starting mid-block is covered): a
  median is moved by the few steps of an isolated jump no more than by any other two,
  so a fault does not raise its own limit. A floor, ``RATE_FLOOR_JERK`` times the sample
  interval plus one quantum, keeps the statistic finite on a still or coarse channel.

Spikes, holds and jumps are per sample and count as recurring: the interval rule merges them
first, so that a single one never makes an interval.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import scipy.ndimage
import scipy.signal
import scipy.special

from suspscan.datatypes import SENSORS
from suspscan.diagnosis.baselines import FLATLINE_S, FLATLINE_TOLERANCE, LimitCheck
from suspscan.diagnosis.conditioning import Signals, runs_mask
from suspscan.diagnosis.features import retimed

NOISE_BAND_FACTOR = 3.0
"""The noise band starts at this multiple of the wheel-hop frequency. [-]"""
NOISE_TOP_HZ = 250.0
"""The noise band ends at ``NYQUIST_SHARE`` times the sample rate, at most here. [Hz]"""
NYQUIST_SHARE = 0.45  # below the Nyquist frequency, clear of the anti-alias filter's edge
NOISE_FRAME_S = 0.128
"""Length of one spectral frame of the noise test (at least 32 samples). [s]"""
NOISE_WINDOW_S = 1.0
"""The noise test decides once per ``NOISE_HOP_S`` on the frames of the last second. [s]"""
NOISE_HOP_S = 0.5
TONE_BINS = 9
"""Bins of the running median a bin's power is compared with (70 Hz at the 7.8 Hz bins of
128 ms frames). [-]"""
TONE_CAP = 2.0
"""A bin above this times its running median is a tone's, and is cut to it. [-]"""
NOISE_ROAD_RATIO = 1.1
"""How far above the motion's own density in the band (:attr:`NoiseEstimate.road`) a
healthy white reading may go, as a factor on it: the limit follows the excitation. Set
at 1.1 times what healthy calibration drives with texture needed, rounded up to 0.05
(``benchmarks/calibrate_noise.py``, ``benchmarks/results/noise_road.json``). [-]"""
WHOLE_BAND_ROAD_RATIO = (0.1, 1.5)
"""Where the whole band is read (below ``min_noise_rate_hz``), the body's and the wheel's
limits rise with the wheel's road density in the wheel-hop band by these factors: a body
mount mode in the band and ISO D and E at speed lift healthy readings beyond the
whole-band limits. Set as ``NOISE_ROAD_RATIO`` is. [-]"""
ALONE_ROAD_RATIO = 1.2
"""A body sensor checked alone (no wheel sensor beside it) reads the road's excitation on
its own channel's wheel-hop band instead, and its whole-band limit rises with that by
this factor: its bracket mode in the band (40 Hz at 100 Hz sampling) lifts its readings
far above :data:`WHOLE_BAND_LIMITS` on rough roads (0.5 m/s^2/sqrt(Hz) on ISO E). Set
as ``NOISE_ROAD_RATIO`` is (1.07 needed). [-]"""
MIN_NOISE_BAND_RATIO = 2.5
"""The band must span this ratio of frequencies for the two halves to tell a 1/f fall
from a flat floor: about 190 Hz of sample rate on Table I. [-]"""
WHOLE_BAND_LIMITS = (0.15, 2.5)
"""Body and wheel limits of the whole-band reading below ``min_noise_rate_hz``, about
2.3 times the largest healthy band density of the built-in vehicles at 100 Hz (0.066 and
1.10 m/s^2/sqrt(Hz) over 8 roads and 3 controllers, ``benchmarks/noise_low_rate.py``).
[m/s^2/sqrt(Hz)]"""
SPIKE_SIGMAS = 8.0
SPIKE_MIN = 3.0  # [m/s^2]
SPIKE_JERK = 1000.0
"""Real motion bends a sampled acceleration by about its jerk times the sample interval:
a rig profile's corners reach 6 m/s^2 at 100 Hz in simulation (600 m/s^3). A spike
stands further off than this jerk times the interval. [m/s^3]"""
SPIKE_STEPS = 2.0
"""A spike stands off by more than this many times the larger sample-to-sample step just
before and just after it: real motion bends a sampled acceleration by at most its own
steps (a cusp where a tyre lifts off or lands, a rig profile's corner). [-]"""
SPIKE_SYMMETRY = 0.5  # the neighbours differ by at most this share of the spike [-]
LEVEL_EIGENVALUE = -0.5
"""The level test retimes a residual that settles slower than this to it. [1/s]"""
LEVEL_MEAN_S = 0.5
"""The level test averages the retimed residual over this long. [s]"""
LEVEL_LIMIT = 0.3
"""The level test's least limit, the fault bound of 0.25 m/s^2 with room for the healthy
residual's own excursions. [m/s^2]"""
RATE_BLOCK_S = 1.0
"""The rate-of-change test reads the channel's excitation as the median step over blocks
of this long (at least ``RATE_BLOCK_MIN`` samples). [s]"""
RATE_BLOCK_MIN = 16
RATE_LOCAL_STEPS = 7
RATE_LOCAL_RANK = 3
"""The excitation is at least the ``RATE_LOCAL_RANK``-th largest of the
``RATE_LOCAL_STEPS`` steps centred on each step: a jump (one step) or a spike (two)
cannot raise it, a transient that moves three or more of them does. [-]"""
RATE_FLOOR_JERK = 20.0
"""The floor of the rate-of-change limit, as a jerk: the limit's excitation part is at
least this times the sample interval (0.2 m/s^2 a step at 100 Hz, 0.02 at 1 kHz, about
the median step of the body sensor's own 0.02 m/s^2 noise), so that a channel that
hardly moves (a still car, a stuck sensor) does not divide by zero. [m/s^3]"""
RATE_OF_CHANGE_THRESHOLD = 10.0
"""A jump is flagged where :func:`rate_of_change` exceeds this: its step is more than
this many times the channel's excitation plus the floor. Set at 1.25 times the largest
healthy statistic of the calibration drives, rounded up to 0.5: 7.80 on the body (a
semi-active damper switching at 1 kHz on ISO E), 5.18 on the wheel, over 1.2 h of
drives with and without every effect (``benchmarks/calibrate_rate.py``,
``benchmarks/results/rate_of_change.json``); no verdict interval formed there above
3.82. On the held-out drives (1.2 h) two healthy wheel samples passed it (11.1, a speed
bump at 100 Hz) without making an interval: a single sample never does. The caller may
pass its own. [-]"""
HOLD_MIN_S = 0.02  # [s]
HOLD_MIN_SAMPLES = 5
HOLD_FALSE_ALARM = 1e-4
"""Each of the two rules of :func:`unlikely_runs` calls a healthy run a dropout with at
most this probability. A coarse channel holds some hundreds of runs an hour (the
CANedge IMU logs: 103 runs of 5 samples or more in 10 min at 100 Hz), so a healthy log
gets well under one false flag, and a recurring detector needs several for an interval.
[-]"""
HOLD_SIGMAS = float(-scipy.special.ndtri(HOLD_FALSE_ALARM / 2))
"""Two-sided Gaussian tail of :data:`HOLD_FALSE_ALARM`: 3.89. [-]"""
HOLD_NEIGHBOURS_S = 0.5
"""The signal within this of a run, on each side (at least ``HOLD_MIN_SAMPLES``
samples), tells how fast it moves there: a whole period of the body mode (about 1 Hz)
around the run, so that its fastest phase is in view. At 0.1 s a healthy run at 100 Hz
on an ISO A road left with a step of 5 quanta after neighbours of at most 2 (1 of 209
runs over 10 seeds); at 0.5 s none of 209 did. [s]"""


@dataclass(frozen=True)
class NoiseEstimate:
    """The noise test's readings.

    Attributes
    ----------
    time_s : array (n,)
        Decision time of each window: its last frame's end. [s]
    density : array (n, 2)
        White-noise density read on each channel; NaN where not judged. [m/s^2/sqrt(Hz)]
    band_hz : (float, float)
        The band the test looks at; (nan, nan) when the sample rate leaves none. [Hz]
    whole_band : bool
        True when the band was too narrow to split and its whole density was read. [-]
    road : array (n, 2)
        The motion's density in the upper half of the band, as the lower half less the
        white floor predicts it: what the white reading is the difference from, so what
        its spread grows with. Where the whole band is read, for both channels the
        wheel's road density in the wheel-hop band below, less the band's own power.
        [m/s^2/sqrt(Hz)]
    """

    time_s: np.ndarray
    density: np.ndarray
    band_hz: tuple[float, float]
    window_s: float = NOISE_WINDOW_S
    whole_band: bool = False
    road: np.ndarray | None = None

    @property
    def judged(self) -> bool:
        return bool(np.isfinite(self.band_hz[0]))


def noise_band(sample_rate: float, wheel_hop_hz: float) -> tuple[float, float] | None:
    """The noise test's band [Hz], or None when the sample rate leaves too little room."""
    low, high = NOISE_BAND_FACTOR * wheel_hop_hz, min(NYQUIST_SHARE * sample_rate, NOISE_TOP_HZ)
    return (low, high) if high >= MIN_NOISE_BAND_RATIO * low else None


def min_noise_rate_hz(wheel_hop_hz: float) -> float:
    """The lowest sample rate at which the noise test runs. [Hz]"""
    return MIN_NOISE_BAND_RATIO * NOISE_BAND_FACTOR * wheel_hop_hz / NYQUIST_SHARE


def _detrend_linear(frames: np.ndarray) -> np.ndarray:
    """Each frame less its least-squares line, along the last axis: scipy's "linear"
    detrend in closed form (the mean, and the slope on the centred ramp), 3x faster."""
    n = frames.shape[-1]
    ramp = np.arange(n) - (n - 1) / 2
    slope = (frames @ ramp) / (ramp @ ramp)
    out = frames - frames.mean(axis=-1, keepdims=True)  # a new array: frames overlap in memory
    out -= slope[..., None] * ramp
    return out


NOISE_FRAME_BLOCK = 4096
"""Spectrogram frames computed together: the frames' detrended, windowed copies and
their spectra of an hour at 1 kHz held about 250 MB at once. [-]"""
NOISE_WINDOW_BLOCK = 512
"""Noise windows whose frames are taken out of the spectrogram together. [-]"""


def spectrogram(x: np.ndarray, fs: float, frame: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """scipy's spectrogram of the rows of x (Hann frames of ``frame`` samples, half
    overlapping, each less its line): frequencies [Hz], frame centres [s] and the power
    densities (rows, bins, frames), computed NOISE_FRAME_BLOCK frames at a time; each
    frame sees only its own samples, so the blocks give the whole's values."""
    hop = frame // 2
    count = (x.shape[-1] - frame) // hop + 1 if x.shape[-1] >= frame else 0
    f = np.fft.rfftfreq(frame, 1.0 / fs)
    p = np.empty((x.shape[0], len(f), count))
    for a in range(0, count, NOISE_FRAME_BLOCK):
        b = min(count, a + NOISE_FRAME_BLOCK)
        _, _, p[:, :, a:b] = scipy.signal.spectrogram(
            x[:, a * hop : (b - 1) * hop + frame], fs, window="hann", nperseg=frame, noverlap=frame - hop,
            detrend=_detrend_linear,
        )  # fmt: skip
    # The frame centres as scipy states them.
    tau = np.arange(frame / 2, x.shape[-1] - frame / 2 + 1, frame - hop) / float(fs)
    return f, tau, p


def _median_last(a: np.ndarray) -> np.ndarray:
    """``np.median(a, axis=-1)``, the same values, by one sort of the short last axis
    (3x faster than a selection per row); NaN rows are left to np.median. For
    non-negative ``a`` (a -0.0 may come out as 0.0)."""
    if a.shape[-1] == 0 or np.isnan(a).any():
        return np.median(a, axis=-1)
    s, h = np.sort(a, axis=-1), a.shape[-1] // 2
    return s[..., h] if a.shape[-1] % 2 else (s[..., h - 1] + s[..., h]) / 2


def noise_setup(sample_rate: float, wheel_hop_hz: float) -> tuple[tuple[float, float], bool, int] | None:
    """The noise test's band [Hz], whether its whole density is read, and the frame
    length [samples] at this sample rate [Hz]; None where the rate leaves no band."""
    band = noise_band(sample_rate, wheel_hop_hz)
    whole = band is None
    if band is None:
        band = (NOISE_BAND_FACTOR * wheel_hop_hz, min(NYQUIST_SHARE * sample_rate, NOISE_TOP_HZ))
        if band[1] <= band[0]:
            return None
    return band, whole, max(32, 2 ** round(math.log2(NOISE_FRAME_S * sample_rate)))


def noise_bins(
    f: np.ndarray, band: tuple[float, float], whole: bool, wheel_hop_hz: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The spectrogram's bins (frequencies ``f`` [Hz]) of the band's lower and upper
    halves, of the wheel-hop band below it, and the 1/f fall from the lower half's power
    to the upper's [-]."""
    split = math.sqrt(band[0] * band[1])
    lower, upper = (f >= band[0]) & (f < split), (f >= split) & (f <= band[1])
    if whole or not lower.any() or not upper.any():
        lower = upper = (f >= band[0]) & (f <= band[1])
    hop_band = (f >= wheel_hop_hz) & (f < band[0])  # the road's own band on the wheel
    # A 1/f density fall (power as f^-2) from the lower half's bins to the upper
    # half's; none for the whole band (up - fall * low below then reads its power).
    fall = 0.0 if whole else float(np.mean(f[upper] ** -2.0) / np.mean(f[lower] ** -2.0))
    return lower, upper, hop_band, fall


def noise_windows(
    p: np.ndarray, lower: np.ndarray, upper: np.ndarray, hop_band: np.ndarray, fall: float, whole: bool
) -> tuple[np.ndarray, np.ndarray]:
    """The white power and the road's power [(m/s^2)^2/Hz] of windows that hold as many
    frames each, from their frames' power densities ``p`` (2, bins, windows, frames):
    (windows, 2) each."""
    # The median over frames of each bin, then the mean over a half's bins: every
    # bin's frame power is exponential (a chi-square of 2 degrees), whose median is
    # ln 2 times its mean, so both halves read their power alike. A median of the
    # halves' means would not: 3 bins are spread more than 9, and the lower half
    # then reads low by ~10 %, which a 1/f road's upper half turns into white noise.
    bins = _median_last(p) / math.log(2.0)  # (2, bins, windows)
    # A tone (an engine order, a wheel's once-per-revolution line, a mount mode)
    # stands out of its neighbours in frequency, where the road's f^-2 and white
    # noise barely change: each bin is capped at TONE_CAP times the median of
    # the TONE_BINS around it.
    local = scipy.ndimage.median_filter(bins, size=(1, TONE_BINS, 1), mode="nearest")
    bins = np.minimum(bins, TONE_CAP * local)
    up, low = bins[:, upper].mean(axis=1), bins[:, lower].mean(axis=1)  # (2, windows)
    floor = (up - fall * low) / (1 - fall)
    if whole:
        # No band to split: the road's excitation is read on the wheel, in the
        # wheel-hop band below, less the band's own power (at least the white
        # noise there, which is flat: a noisy wheel lifts both alike). The
        # body's motion in the band comes from it through the suspension.
        hop = bins[1, hop_band].mean(axis=0) if hop_band.any() else np.zeros(p.shape[2])
        road = np.clip(hop - up[1], 0.0, None)[:, None]
    else:
        # The road's share of the upper half: the lower half less the floor.
        road = (fall * np.clip(low - np.clip(floor, 0.0, None), 0.0, None) / (1 - fall)).T
    return floor.T, road


def noise_density(signals: Signals, wheel_hop_hz: float) -> NoiseEstimate:
    """The white-noise density of each channel, window by window (see the module)."""
    fs = signals.sample_rate
    setup = noise_setup(fs, wheel_hop_hz)
    if setup is None:
        return NoiseEstimate(np.empty(0), np.empty((0, 2)), (math.nan, math.nan))
    band, whole, frame = setup
    times: list[np.ndarray] = []
    rows: list[np.ndarray] = []
    roads: list[np.ndarray] = []
    for start, stop in signals.segments:
        if stop - start < fs * NOISE_WINDOW_S:
            continue
        f, tau, p = spectrogram(signals.accel[start:stop].T, fs, frame)
        lower, upper, hop_band, fall = noise_bins(f, band, whole, wheel_hop_hz)
        frame_end = tau + frame / (2 * fs)
        ends = np.arange(NOISE_WINDOW_S, (stop - start) / fs + 1e-9, NOISE_HOP_S)
        # Window w holds frames lo[w]..hi[w]-1; windows with as many frames take their
        # medians together.
        lo = np.searchsorted(frame_end, ends - NOISE_WINDOW_S, side="right")
        hi = np.searchsorted(frame_end, ends + 1e-9, side="right")
        white = np.full((len(ends), 2), np.nan)
        road = np.zeros((len(ends), 2))
        counts = hi - lo
        # Windows of one frame count at a time, and at most NOISE_WINDOW_BLOCK of them:
        # each window's frames are copied out of the spectrogram.
        for count in np.unique(counts[counts > 0]):
            same = np.flatnonzero(counts == count)
            for at in range(0, len(same), NOISE_WINDOW_BLOCK):
                w = same[at : at + NOISE_WINDOW_BLOCK]
                frames = lo[w, None] + np.arange(count)
                white[w], road[w] = noise_windows(p[:, :, frames], lower, upper, hop_band, fall, whole)
        keep = hi > lo
        times.append(float(signals.time_s[start]) + ends[keep] - 1.0 / fs)
        rows.append(np.sqrt(np.clip(white[keep], 0.0, None)))
        roads.append(np.sqrt(road[keep]))
    if not times:
        return NoiseEstimate(np.empty(0), np.empty((0, 2)), band, whole_band=whole, road=np.empty((0, 2)))
    return NoiseEstimate(
        np.concatenate(times), np.concatenate(rows), band, whole_band=whole, road=np.concatenate(roads)
    )


@dataclass(frozen=True)
class NoiseReading:
    """The noise test's readings and the limits they are judged against, the configured
    ones or, where the whole band was read, at least :data:`WHOLE_BAND_LIMITS`.
    [m/s^2/sqrt(Hz)]"""

    estimate: NoiseEstimate
    limits: tuple[float, float]
    alone: bool = False
    """Both columns are one sensor's channel (checked alone): the road is read on it."""
    scale: tuple[float, float] = (1.0, 1.0)
    """The false-alarm budget's scale on each channel's limit, for this reading's band. [-]"""

    def limit(self, k: int) -> np.ndarray:
        """Channel ``k``'s limit in each window: the configured one, raised with the
        motion the reading is the difference from, hypot(limit, ratio road) with
        ``NOISE_ROAD_RATIO`` (``WHOLE_BAND_ROAD_RATIO[k]`` where the whole band is read,
        ``ALONE_ROAD_RATIO`` for a body sensor read alone there), since the spread of a
        difference of two estimated powers grows with them (texture that no tyre
        envelopes lifts a healthy wheel's reading to about 0.8 of it at 105 km/h),
        times the budget's ``scale``. [m/s^2/sqrt(Hz)]"""
        road = self.estimate.road
        if road is None or not len(road):
            return np.full(len(self.estimate.time_s), self.scale[k] * self.limits[k])
        ratio = NOISE_ROAD_RATIO
        if self.estimate.whole_band:
            ratio = ALONE_ROAD_RATIO if self.alone and k == 0 else WHOLE_BAND_ROAD_RATIO[k]
        return self.scale[k] * np.hypot(self.limits[k], ratio * road[:, k])


def noise_reading(
    signals: Signals,
    wheel_hop_hz: float,
    limits: tuple[float, float],
    alone: bool = False,
    scales: dict[str, tuple[float, float]] | None = None,
) -> NoiseReading:
    """The noise test of both channels against the configured ``limits``
    [m/s^2/sqrt(Hz)]; the wheel-hop frequency [Hz] places its band. ``alone``: both
    columns hold one sensor's channel, as :func:`suspscan.diagnosis.car.check_alone`
    passes it, so the road's excitation is read on that sensor itself. ``scales``: the
    false-alarm budget's scales (body, wheel) on the limits per band, ``band`` and
    ``whole_band`` (:meth:`~suspscan.diagnosis.budget.Budget.noise_scales`); 1 without."""
    return noise_reading_of(noise_density(signals, wheel_hop_hz), limits, alone, scales)


def noise_reading_of(
    estimate: NoiseEstimate,
    limits: tuple[float, float],
    alone: bool = False,
    scales: dict[str, tuple[float, float]] | None = None,
) -> NoiseReading:
    """:func:`noise_reading` of the readings ``estimate`` (:func:`noise_density`)."""
    if estimate.whole_band:  # the band's whole density, road included: the higher limits
        limits = (max(limits[0], WHOLE_BAND_LIMITS[0]), max(limits[1], WHOLE_BAND_LIMITS[1]))
    scale = (scales or {}).get("whole_band" if estimate.whole_band else "band", (1.0, 1.0))
    return NoiseReading(estimate, limits, alone, scale)


def noise_warnings(reading: NoiseReading, sample_rate: float, wheel_hop_hz: float) -> list[str]:
    """What a diagnosis says about the noise test at this sample rate [Hz]: that it did
    not run, or ran on the whole band at reduced sensitivity; nothing when it ran fully."""
    noise, limits = reading.estimate, reading.limits
    needed = f"{min_noise_rate_hz(wheel_hop_hz):.0f} Hz"
    if not noise.judged:
        return [
            f"the noise test did not run: at {sample_rate:g} Hz there is no band above the wheel hop; "
            f"it needs {needed} or more on this vehicle"
        ]
    if noise.whole_band:
        return [
            f"the noise test ran at reduced sensitivity: at {sample_rate:g} Hz the band above the wheel hop "
            f"({noise.band_hz[0]:.0f}-{noise.band_hz[1]:.0f} Hz) is too narrow to tell road from noise, so only noise "
            f"above {reading.scale[0] * limits[0]:.3g} (body) and {reading.scale[1] * limits[1]:.3g} (wheel) "
            f"m/s^2/sqrt(Hz), more on rough roads, is found; log at {needed} or more for the full test"
        ]
    return []


def spike_flags(signals: Signals) -> np.ndarray:
    """True at samples off the line through their neighbours (see the module), (N, 2)."""
    out = np.zeros(signals.accel.shape, dtype=bool)
    n_block = max(8, int(round(signals.sample_rate)))
    floor = max(SPIKE_MIN, SPIKE_JERK / signals.sample_rate)
    for start, stop in signals.segments:
        x = signals.accel[start:stop]
        n = len(x)
        if n < 3:
            continue
        # In place, in one array: each temporary of an hour is 58 MB of new memory.
        error = np.zeros_like(x)
        inner = error[1:-1]
        np.add(x[:-2], x[2:], out=inner)
        inner *= 0.5
        np.subtract(x[1:-1], inner, out=inner)
        np.abs(error, out=error)
        # Robust spread of the prediction error per second of data, by the median
        # absolute deviation (the last second may be short).
        full = n // n_block * n_block
        median = np.nanmedian if not np.isfinite(error).all() else np.median
        mad = np.empty((-(-n // n_block), 2))
        mad[: full // n_block] = median(error[:full].reshape(-1, n_block, 2), axis=1)
        if full < n:
            mad[-1] = median(error[full:], axis=0)
        limit = np.maximum(SPIKE_SIGMAS * (1.4826 * mad), floor)
        over = np.empty(error.shape, dtype=bool)  # each block against its own limit
        np.greater(error[:full].reshape(-1, n_block, 2), limit[: full // n_block, None, :],
                   out=over[:full].reshape(-1, n_block, 2))  # fmt: skip
        np.greater(error[full:], limit[-1], out=over[full:])
        big = np.flatnonzero(over)
        # Only those candidates are tested further. A one-sample spike leaves its
        # neighbours on one level (|x[n+1] - x[n-1]| small beside e[n]); a step in
        # acceleration, as at a rig profile's corner, does not. And the steps into and
        # out of the pair of neighbours: a cusp (a tyre leaving or meeting the road, a
        # bump stop) bends the signal by at most these.
        rows, cols = np.divmod(big, 2)
        inside = (rows >= 2) & (rows <= n - 3)
        rows, cols = rows[inside], cols[inside]
        e = error[rows, cols]
        across = np.abs(x[rows + 1, cols] - x[rows - 1, cols])
        steps = np.maximum(np.abs(x[rows - 1, cols] - x[rows - 2, cols]), np.abs(x[rows + 2, cols] - x[rows + 1, cols]))
        keep = (across < SPIKE_SYMMETRY * e) & (e > SPIKE_STEPS * steps)
        out[start + rows[keep], cols[keep]] = True
    return out


def repeat_runs(x: np.ndarray, shortest: int) -> tuple[np.ndarray, np.ndarray]:
    """The runs of at least ``shortest`` exactly equal samples of ``x``: their first and
    last indices (inclusive)."""
    same = np.concatenate([[False], x[1:] == x[:-1], [False]])  # same[m]: x[m] == x[m - 1]
    edges = np.diff(same.astype(np.int8))
    # Edges at a and b: x[a] == x[a + 1] == ... == x[b], b - a + 1 samples.
    a, b = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    keep = b - a + 1 >= shortest
    return a[keep], b[keep]


def _side_scale(
    x: np.ndarray, ordinary: np.ndarray, curve: np.ndarray, window: np.ndarray, q: float
) -> tuple[float, float | None]:
    """The largest step [m/s^2] and a lower bound on the noise sigma [m/s^2] over the
    steps and second differences at ``window`` (indices) that touch no run; the bound is
    None with fewer than 3 such second differences. For white noise of sigma a second
    difference has the deviation sqrt(6) sigma, so its median magnitude is 0.6745
    sqrt(6) sigma; the quantisation errors (within a width of q each) move a second
    difference by under 2 q, so the signal's median is at least the samples' less 2 q. A
    quantised channel cannot tell noise much below its quantum: the bound is 0 there (a
    signal that flickers between two levels)."""
    steps = window[window < len(x) - 1]
    step = np.abs(x[steps + 1] - x[steps])[ordinary[steps]]
    inner = window[(window >= 1) & (window <= len(x) - 2)]
    second = curve[inner - 1][ordinary[inner - 1] & ordinary[inner]]
    largest = float(step.max()) if step.size else 0.0
    if second.size < 3:
        return largest, None
    return largest, max(float(np.median(np.abs(second))) - 2 * q, 0.0) / (0.6745 * math.sqrt(6.0))


def _neighbour_scale(
    x: np.ndarray, ordinary: np.ndarray, curve: np.ndarray, sides: tuple[np.ndarray, np.ndarray], q: float, full: int
) -> tuple[float, float, float]:
    """The largest step [m/s^2] around a run and two lower bounds on the noise sigma
    [m/s^2], the smaller and the larger of its two ``sides`` (before and after it, each
    up to ``full`` samples). Noise is the sensor's, the same on both sides, but a bump on
    one side bends the signal there by far more than its noise: a healthy run just before
    a speed bump read as a dropout. So each side bounds the noise alone, where it holds at
    least a quarter of ``full`` samples (one cut short by the segment's edge says too
    little; a side wholly in runs bounds it at 0, a signal moving less than its quantum);
    where neither does, both sides together give one bound, as both rules need one."""
    largest, bounds = 0.0, []
    for window in sides:
        step, sigma = _side_scale(x, ordinary, curve, window, q)
        largest = max(largest, step)
        if len(window) >= max(HOLD_MIN_SAMPLES, full // 4):
            bounds.append(0.0 if sigma is None else sigma)
    if not bounds:
        sigma = _side_scale(x, ordinary, curve, np.concatenate(sides), q)[1]
        bounds = [0.0 if sigma is None else sigma]
    return largest, min(bounds), max(bounds)


def unlikely_runs(x: np.ndarray, starts: np.ndarray, ends: np.ndarray, q: float | None, fs: float) -> np.ndarray:
    """For each run of equal samples ``x[starts[i]..ends[i]]`` of a channel with quantum
    ``q`` [m/s^2] at ``fs`` [Hz]: True where the signal around it makes it unlikely,
    each rule below wrong on a healthy run with at most :data:`HOLD_FALSE_ALARM`.
    Every run is unlikely on a float channel (``q`` None).

    Around the run (``HOLD_NEIGHBOURS_S`` each side, on samples outside every run) the
    largest step D and a lower bound on the noise sigma, from the median of the second
    differences less what quantisation can add to them, on each side of the run
    (:func:`_neighbour_scale`: the noise rule takes the smaller side's, the movement rule
    the larger's),
    describe the signal; the model is a smooth signal s plus white Gaussian noise of
    sigma, quantised with an error within a width of q per sample (rounding or
    truncation). A lower bound on sigma makes the noise rule err towards "healthy", and
    the movement rule's margin takes the larger side's for the same reason.

    - **Noise.** A sample of noise sigma falls in one quantum bin with a probability of
      at most q / (sigma sqrt(2 pi)) (the density's peak times the bin), whatever the
      smooth part: n equal samples then come with at most (q / (sigma sqrt(2 pi)))^(n-1).
      The noise seen within m samples of the run (m those of ``HOLD_NEIGHBOURS_S``)
      speaks for no more of it (a car may come to rest), so n - 1 is taken at most m.
      The run is a dropout when that bound is under :data:`HOLD_FALSE_ALARM`. For
      sigma well below q (a still car, a coarse converter) the bound is 1: repeats are
      the norm.
    - **Movement.** A healthy run ends as the signal leaves the level: the step into it
      and the step out of it are steps of the signal like those around it. A quantised
      step differs from the signal's own by under q, so, when the signal moves no faster
      at the run's edges than within ``HOLD_NEIGHBOURS_S`` of them, an edge step exceeds
      D by under 2 q plus the two samples' noise increments (deviation 2 sigma in all).
      A step shared with a neighbouring run is that run's alone when its other step is
      big too (a loss, off the signal on both sides); else both runs are flagged, since
      which of them held cannot be told.
      The run is a dropout when an edge step exceeds D + 2 q + ``HOLD_SIGMAS`` 2 sigma
      (D, the largest of the neighbours' steps, carries their noise at its largest too):
      the signal moved while the channel held (a logger repeating its last value while
      the signal goes on, or a reading that drops to another level, -g on a loss).
    """
    out = np.ones(len(starts), dtype=bool)
    if q is None:
        return out
    ordinary, curve = run_context(x, runs_mask(len(x), starts, ends + 1))
    m = hold_neighbours(fs)
    big = np.zeros((len(starts), 2), dtype=bool)  # the step into the run, the step out of it
    for i, (a, b) in enumerate(zip(starts.tolist(), ends.tolist(), strict=True)):
        big[i, 0], big[i, 1], out[i] = run_evidence(x, ordinary, curve, a, b, q, m)
    # A step shared with the next run (no sample between) is the next run's alone when
    # its other step is big too (a loss: off the signal on both sides); else both runs'.
    # The same backwards.
    touch = np.zeros(len(starts), dtype=bool)
    touch[:-1] = ends[:-1] + 1 == starts[1:]
    after = big[:, 1].copy()
    after[:-1] &= ~touch[:-1] | ~big[1:, 1]
    before = big[:, 0].copy()
    before[1:] &= ~touch[:-1] | ~big[:-1, 0]
    return out | before | after


def hold_neighbours(fs: float) -> int:
    """The samples either side of a run that :func:`unlikely_runs` reads (``HOLD_NEIGHBOURS_S``
    at ``fs`` [Hz], at least ``HOLD_MIN_SAMPLES``). [-]"""
    return max(HOLD_MIN_SAMPLES, int(round(HOLD_NEIGHBOURS_S * fs)))


def run_context(x: np.ndarray, in_run: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What :func:`run_evidence` reads beside the samples x (n,) [m/s^2], given which lie in
    a run (``in_run`` (n,)): the steps that touch no run (n - 1,) and the second
    differences (n - 2,) [m/s^2]."""
    ordinary = ~in_run[:-1] & ~in_run[1:]  # step x[i] -> x[i + 1] touches no run
    curve = x[2:] - 2 * x[1:-1] + x[:-2]  # centred at 1 .. n - 2
    return ordinary, curve


def run_evidence(
    x: np.ndarray, ordinary: np.ndarray, curve: np.ndarray, a: int, b: int, q: float, m: int
) -> tuple[bool, bool, bool]:
    """The rules of :func:`unlikely_runs` for the one run x[a..b], from ``m`` samples either
    side (:func:`hold_neighbours`): whether the step into it and the step out of it are
    big, and whether the noise around makes it unlikely. Reads x[a - m - 2 .. b + m + 1]
    only (and ``ordinary`` and ``curve`` there), and of the run itself only min(b - a, m)."""
    sides = (np.arange(max(0, a - m - 1), a - 1), np.arange(b + 1, min(len(x), b + 1 + m)))
    # Each rule takes the bound that makes it err towards "healthy": the noise rule the
    # smaller sigma, the movement rule's margin the larger.
    largest, sigma, margin_sigma = _neighbour_scale(x, ordinary, curve, sides, q, m)
    limit = largest + 2 * q + HOLD_SIGMAS * 2 * margin_sigma
    big_in = bool(a > 0 and abs(x[a] - x[a - 1]) > limit)
    big_out = bool(b + 1 < len(x) and abs(x[b + 1] - x[b]) > limit)
    # The noise seen within m samples of the run speaks for as many of its samples:
    # beyond, the signal may have calmed (a car that comes to rest).
    repeats = min(b - a, m)
    noisy = bool(sigma > 0 and repeats * math.log(q / (sigma * math.sqrt(2 * math.pi))) < math.log(HOLD_FALSE_ALARM))
    return big_in, big_out, noisy


def _judged_runs(signals: Signals, k: int, start: int, stop: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Channel k's runs of equal samples in one segment (at least ``HOLD_MIN_S``), as
    first and last indices in the segment, and whether each is unlikely."""
    fs = signals.sample_rate
    shortest = max(HOLD_MIN_SAMPLES, int(math.ceil(HOLD_MIN_S * fs)))
    x = signals.accel[start:stop, k]
    a, b = repeat_runs(x, shortest)
    return a, b, unlikely_runs(x, a, b, signals.quanta[k], fs)


JudgedRuns = dict[tuple[int, int, int], tuple[np.ndarray, np.ndarray, np.ndarray]]
"""Per (channel k, segment start, segment stop): :func:`_judged_runs` of it."""


def judged_runs(signals: Signals) -> JudgedRuns:
    """Every channel's runs of equal samples in every segment and whether each is
    unlikely, for :func:`hold_flags`, :func:`flat_line_flags` and :func:`flat_line_notes`
    to share (each found them again: 0.3 s an hour)."""
    segments = signals.segments
    return {(k, start, stop): _judged_runs(signals, k, start, stop) for start, stop in segments for k in range(2)}


def _runs_of(
    signals: Signals, k: int, start: int, stop: int, runs: JudgedRuns | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_judged_runs` from ``runs`` where given, else found."""
    return runs[(k, start, stop)] if runs is not None else _judged_runs(signals, k, start, stop)


def hold_flags(signals: Signals, runs: JudgedRuns | None = None) -> np.ndarray:
    """True on runs of exactly repeated values from ``HOLD_MIN_S`` up to the flat-line
    window that the signal around them makes unlikely at the channel's quantum (see the
    module), (N, 2). ``runs``: :func:`judged_runs` of ``signals``, else found."""
    longest = int(round(FLATLINE_S * signals.sample_rate))
    out = np.zeros(signals.accel.shape, dtype=bool)
    for start, stop in signals.segments:
        for k in range(2):
            a, b, unlikely = _runs_of(signals, k, start, stop, runs)
            keep = (b - a + 1 < longest) & unlikely
            out[start:stop, k] = runs_mask(stop - start, a[keep], b[keep] + 1)
    return out & ~signals.clipped


def _natural_flat_runs(signals: Signals, k: int, runs: JudgedRuns | None = None) -> list[tuple[int, int]]:
    """Channel k's runs of one value at least ``FLATLINE_S`` long that its quantum
    explains (:func:`unlikely_runs` says no), as [start, stop) on the grid; none on a
    channel without a quantum or one finer than the flat-line tolerance."""
    q = signals.quanta[k]
    if q is None or q < FLATLINE_TOLERANCE:
        return []
    longest = int(round(FLATLINE_S * signals.sample_rate))
    out = []
    for start, stop in signals.segments:
        a, b, unlikely = _runs_of(signals, k, start, stop, runs)
        keep = (b - a + 1 >= longest) & ~unlikely
        out += [(start + int(i), start + int(j) + 1) for i, j in zip(a[keep], b[keep], strict=True)]
    return out


def flat_line_flags(
    signals: Signals, checks: tuple[LimitCheck, LimitCheck], runs: JudgedRuns | None = None
) -> np.ndarray:
    """The flat-line check's flags (N, 2), less the runs of one value that a channel's
    quantum explains (see the module). ``runs``: :func:`judged_runs`, else found."""
    out = np.column_stack([check.flatline for check in checks])
    for k in range(2):
        for start, stop in _natural_flat_runs(signals, k, runs):
            out[start:stop, k] = False
    return out


def flat_line_notes(signals: Signals, runs: JudgedRuns | None = None) -> list[str]:
    """What the flat-line test says of the runs it left to the quantum: per channel, how
    many, the longest [s] and the quantum [m/s^2]. ``runs``: :func:`judged_runs`, else found."""
    lengths = [[stop - start for start, stop in _natural_flat_runs(signals, k, runs)] for k in range(2)]
    return natural_run_notes(
        [len(n) for n in lengths], [max(n, default=0) for n in lengths], signals.sample_rate, signals.quanta
    )


def natural_run_notes(
    counts: list[int], longest: list[int], sample_rate: float, quanta: tuple[float | None, float | None]
) -> list[str]:
    """:func:`flat_line_notes` of each channel's number of runs left to the quantum and
    the longest of them [samples]."""
    notes = []
    for k, name in enumerate(SENSORS):
        if counts[k]:
            notes.append(
                f"{name}: held one value {counts[k]} times for {FLATLINE_S:g} s or more "
                f"(up to {longest[k] / sample_rate:.1f} s) "
                f"while the signal around moved less than its quantum of {quanta[k]:.4g} m/s^2; "
                "a still vehicle and a stuck sensor look alike at this resolution, so the flat-line test "
                "did not judge these"
            )
    return notes


LEVEL_BLOCK = 1 << 15
"""Samples of the level test's running mean taken together. [-]"""


def _level_blocks(
    judged: np.ndarray,
    sample_rate: float,
    segments: list[tuple[int, int]],
    eigenvalues: tuple[float, float],
    warmups_s: list[tuple[float, float]],
) -> Iterator[tuple[int, int, np.ndarray]]:
    """The level test's statistic a block at a time: (sensor k, first sample index, the
    retimed 0.5 s mean [m/s^2] from there); each segment from its warm-up on."""
    n = max(1, int(round(LEVEL_MEAN_S * sample_rate)))
    for (start, stop), warmup in zip(segments, warmups_s, strict=True):
        for k in range(2):
            x = judged[start:stop, k]
            first = max(n, int(round(warmup[k] * sample_rate)))
            if len(x) <= first:
                continue
            c = np.empty(len(x) + 1)
            c[0] = 0.0
            np.cumsum(retimed(x, sample_rate, eigenvalues[k], min(eigenvalues[k], LEVEL_EIGENVALUE)), out=c[1:])
            # The mean of y[i - n + 1 .. i] for i >= first - 1, a block at a time (in cache).
            for a in range(first, len(x) + 1, LEVEL_BLOCK):
                b = min(len(x) + 1, a + LEVEL_BLOCK)
                yield k, start + a - 1, (c[a:b] - c[a - n : b - n]) / n


def level_flags(
    judged: np.ndarray,
    sample_rate: float,
    segments: list[tuple[int, int]],
    eigenvalues: tuple[float, float],
    warmups_s: list[tuple[float, float]],
    limits: tuple[float, float] = (LEVEL_LIMIT, LEVEL_LIMIT),
) -> np.ndarray:
    """True where a judged residual (N, 2) [m/s^2], retimed and averaged, lies beyond its
    sensor's limit [m/s^2] (the false-alarm budget's, else ``LEVEL_LIMIT``); each segment
    from its warm-up ``warmups_s`` [s] on (see the module)."""
    out = np.zeros(judged.shape, dtype=bool)
    for k, i, mean in _level_blocks(judged, sample_rate, segments, eigenvalues, warmups_s):
        out[i : i + len(mean), k] = np.abs(mean) > limits[k]
    return out


def level_statistic(
    judged: np.ndarray,
    sample_rate: float,
    segments: list[tuple[int, int]],
    eigenvalues: tuple[float, float],
    warmups_s: list[tuple[float, float]],
) -> np.ndarray:
    """The level test's statistic (N, 2): the |retimed 0.5 s mean| that
    :func:`level_flags` compares with its limits, NaN where it does not judge. [m/s^2]"""
    out = np.full(judged.shape, np.nan)
    for k, i, mean in _level_blocks(judged, sample_rate, segments, eigenvalues, warmups_s):
        out[i : i + len(mean), k] = np.abs(mean)
    return out


LOCAL_BLOCK = 1 << 15
"""Samples of :func:`largest_around` computed together (in cache). [-]"""


def largest_around(x: np.ndarray, rank: int, size: int) -> np.ndarray:
    """The ``rank``-th largest of the ``size`` (odd) samples centred on each sample of
    x, the edge samples repeated beyond the ends: ``scipy.ndimage.rank_filter(x, -rank,
    size, mode="nearest")``, the same values (a selection, no arithmetic), by running
    maxima and minima over the shifted samples, a block at a time (2.5x faster). NaN
    is left to rank_filter."""
    if len(x) == 0 or np.isnan(x).any():
        return scipy.ndimage.rank_filter(x, -rank, size=size, mode="nearest")
    half = size // 2
    padded = np.concatenate([np.full(half, x[0]), x, np.full(half, x[-1])])
    out = np.empty(len(x))
    for a in range(0, len(x), LOCAL_BLOCK):
        b = min(len(x), a + LOCAL_BLOCK)
        # The rank largest so far, top[0] the largest; each shifted sample is inserted.
        top = [padded[a:b].copy()] + [np.full(b - a, -np.inf) for _ in range(rank - 1)]
        for shift in range(1, size):
            w = padded[a + shift : b + shift]
            for j in range(rank - 1, 0, -1):  # from the bottom: top[j - 1] is still the old one
                np.maximum(top[j], np.minimum(top[j - 1], w), out=top[j])
            np.maximum(top[0], w, out=top[0])
        out[a:b] = top[rank - 1]
    return out


def rate_excitation(signals: Signals) -> np.ndarray:
    """Each channel's excitation at each sample (N, 2): the median of |a[n] - a[n-1]|
    over the ``RATE_BLOCK_S`` block holding the sample, or over either neighbouring
    block of the segment where that is larger. NaN outside the segments. [m/s^2 a step]"""
    return _excitation(signals)


def _excitation(signals: Signals, floor: np.ndarray | None = None) -> np.ndarray:
    """:func:`rate_excitation`; with the channels' ``floor`` (2,) [m/s^2 a step], each
    step over its excitation plus the floor instead (:func:`rate_of_change` but at each
    segment's first sample), from the steps already at hand."""
    out = np.full(signals.accel.shape, np.nan)
    n_block = max(RATE_BLOCK_MIN, int(round(RATE_BLOCK_S * signals.sample_rate)))
    for start, stop in signals.segments:
        if stop - start < 2:
            continue
        # One channel at a time, into the output's own column: an hour at 1 kHz is 29 MB
        # a column, and every temporary here is one.
        for k in range(signals.accel.shape[1]):
            step = np.abs(np.diff(signals.accel[start:stop, k]))  # step[i]: into sample i + 1
            full = len(step) // n_block
            median = np.empty(-(-len(step) // n_block))
            median[:full] = np.median(step[: full * n_block].reshape(full, n_block), axis=1)
            if full < len(median):  # the last block is short
                median[full] = np.nanmedian(step[full * n_block :])
            wide = median.copy()
            wide[1:] = np.maximum(wide[1:], median[:-1])
            wide[:-1] = np.maximum(wide[:-1], median[1:])
            per_step = out[start + 1 : stop, k]
            per_step[: full * n_block].reshape(full, n_block)[:] = wide[:full, None]
            per_step[full * n_block :] = wide[-1]
            # A transient (a bump, a pothole) moves many steps in a row, a jump one or two
            # (a spike's way out and back): the third largest of the steps around follows
            # the one and not the other.
            local = largest_around(step, RATE_LOCAL_RANK, RATE_LOCAL_STEPS)
            np.maximum(per_step, local, out=per_step)
            if floor is None:
                out[start, k] = per_step[0]
            else:
                per_step += floor[k]
                np.divide(step, per_step, out=per_step)
    return out


def rate_floor(signals: Signals) -> np.ndarray:
    """The floor of each channel's rate-of-change limit (2,): ``RATE_FLOOR_JERK`` over
    the sample rate, plus one quantum where the channel has one, by which quantisation
    can lengthen any step. [m/s^2 a step]"""
    return np.array([RATE_FLOOR_JERK / signals.sample_rate + (q or 0.0) for q in signals.quanta])


def rate_of_change(signals: Signals) -> np.ndarray:
    """The rate-of-change statistic (N, 2): each step |a[n] - a[n-1]| over the channel's
    excitation plus its floor (:func:`rate_excitation`, :func:`rate_floor`); 0 at each
    segment's first sample and outside the segments. A jump is a sample where it exceeds
    the threshold (``RATE_OF_CHANGE_THRESHOLD``, :func:`rate_of_change_flags`). [-]"""
    out = _excitation(signals, rate_floor(signals))
    inside = np.zeros(len(out), dtype=bool)
    for start, stop in signals.segments:
        out[start] = 0.0
        inside[start:stop] = True
    out[~inside] = 0.0
    return out


def rate_of_change_flags(statistic: np.ndarray, threshold: float = RATE_OF_CHANGE_THRESHOLD) -> np.ndarray:
    """True (N, 2) where the rate-of-change statistic (:func:`rate_of_change`) exceeds
    ``threshold`` [-]."""
    return statistic > threshold
