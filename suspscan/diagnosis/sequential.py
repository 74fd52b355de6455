"""A sequential test for a step (bias) or a ramp (drift) in each judged residual.

The judged residual (:meth:`suspscan.diagnosis.features.FeaturePipeline.judged`, in m/s^2
of equivalent sensor bias) answers a bias b on its own sensor from time tau with
b g(t - tau), g the residual's unit step response (the observer (8) settling at its
eigenvalue (9), then the 0.5 Hz low-pass; g -> 1, the DC gain of the scaling), and a
drift of rate a [m/s^2/s] with a h(t - tau), h(t) = int_0^t g (the response to a unit
ramp). Both templates come from the observer itself (:func:`fault_templates`).

The test is a window-limited GLR (Lai 1998). At each time t and for each candidate onset
tau = t - L on a grid of window lengths L (``WINDOWS_S``), the least-squares size of
the change in the window is

    b_L(t) = sum_j g_j (x_{t-L+j} - m(t)) / sum_j g_j^2   (and a_L(t) likewise with h),

where m(t) is the log's own baseline: the mean of the residual over ``BASELINE_S``
ending ``max(WINDOWS_S)`` before t, so a wheel residual's static offset (in spec) and
its slow healthy level are not read as a change. The healthy residual is coloured (low-
passed at 0.5 Hz, and driven by the road): rather than whiten it, each window's estimate
is normalised by its own healthy spread sigma_L (its rms on calibration
drives, which carries the correlation time: the effective sample count of a window),
and the statistic is the Gaussian log-likelihood ratio max_L z_L^2 / 2, z_L = b_L /
sigma_L. The spreads sigma_L come from healthy calibration drives
(``models/sequential_thresholds.json``, written by ``benchmarks/calibrate_sequential.py``,
with thresholds of its own that the paper's comparison freezes on); the verdict alarms
beyond the thresholds h of the false-alarm budget (:func:`verdict_calibration`,
``models/budget.json``, ``benchmarks/calibrate_budget.py``). The maximising window dates the change (its
onset) and gives its size (and a drift's rate).

Once a sensor alarms its baseline is frozen at its value at the alarm's onset, so the
fault does not become the new baseline and the alarm lasts as long as the change does.

It runs at ``RATE_HZ`` (the judged residual holds nothing above its 0.5 Hz low-pass),
each window's sum is one FFT correlation over the whole segment: an hour at 50 Hz takes
about 1.5 s of CPU per sensor and pass.

Limits: a change is tested only from ``max(WINDOWS_S) + MIN_BASELINE_S`` after the
warm-up (a fault present from the start is the level test's); a drift slower than its
noise over ``max(WINDOWS_S)`` is partly taken into the moving baseline.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import scipy.fft
import scipy.signal
import scipy.special

from suspscan.datatypes import SENSORS
from suspscan.diagnosis.budget import committed_budget, fitted_threshold
from suspscan.diagnosis.features import FeaturePipeline
from suspscan.model.observer import FaultIsolationObserver, residuals

SCHEMA = "suspscan.sequential/1"
RATE_HZ = 50.0
"""The test's rate: the judged residual is low-passed at 0.5 Hz, so 50 Hz keeps it whole. [Hz]"""
WINDOWS_S = tuple(float(w) for w in np.concatenate([np.arange(0.25, 4.0, 0.25), np.arange(4.0, 12.01, 0.5)]))
"""Candidate onsets: the change began this long before the decision. [s]"""
BASELINE_S = 20.0
"""The baseline is the residual's mean over this long, ending max(WINDOWS_S) back. [s]"""
MIN_BASELINE_S = 5.0
"""The test starts once this much baseline lies behind the longest window. [s]"""
SIZE_S = 3.0
"""The size (and rate) is fitted on the data from the onset to this long after the alarm:
at the alarm itself the evidence has only just sufficed, so its estimate is rough. [s]"""
HOLD_S = 1.0
"""Alarm runs at most this far apart are one alarm (the interval rule's hold). [s]"""
KINDS = ("step", "ramp")


@dataclass(frozen=True)
class Templates:
    """The judged residual's response to a unit bias (``step``, [-]) and to a unit drift
    (``ramp``, [s]: m/s^2 of residual per m/s^2/s of drift) on its own sensor, (n, 2) at
    ``rate_hz``, the first sample at the onset."""

    step: np.ndarray
    ramp: np.ndarray
    rate_hz: float
    lowpass_hz: float = 0.5


@dataclass(frozen=True)
class Calibration:
    """Each window's healthy spread (per sensor and kind, [m/s^2] for a step,
    [m/s^2/s] for a ramp) and the alarm threshold h on max_L z_L^2/2 [-]."""

    windows_s: tuple[float, ...]
    scale: dict[str, dict[str, np.ndarray]]
    threshold: dict[str, dict[str, float]]
    target_per_h: float = float("nan")
    doc: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Alarm:
    """One alarm of one sensor: its kind, when it was raised and when it ended [s], the
    change's onset [s], its size [m/s^2] and, for a drift, its rate [m/s^2/s], fitted
    on the data from the onset to ``sized_s`` (``SIZE_S`` after the alarm), the GLR
    statistic at the alarm [-], and half the 95 % interval of the onset [s]. Kind and
    onset are read at ``sized_s`` too."""

    kind: str
    alarm_s: float
    end_s: float
    onset_s: float
    size: float
    rate: float | None
    statistic: float
    sized_s: float
    onset_uncertainty_s: float = float("nan")


@dataclass(frozen=True)
class SequentialResult:
    """The test on one sensor: its statistic per kind at ``time_s`` (NaN where not
    tested), the alarm flags (either kind) and the alarms in time order."""

    sensor: str
    time_s: np.ndarray
    statistic: dict[str, np.ndarray]
    flags: np.ndarray
    alarms: list[Alarm]

    @property
    def first(self) -> Alarm | None:
        return self.alarms[0] if self.alarms else None


def fault_templates(
    fio: FaultIsolationObserver, pipeline: FeaturePipeline, sample_rate: float, rate_hz: float = RATE_HZ
) -> Templates:
    """The responses of the scaled low-passed residual k to a unit bias and a unit drift
    on sensor k, from rest, computed at the log's ``sample_rate`` [Hz] and taken at
    ``rate_hz``. The FIO isolates (its DC gain is diagonal), so the common-motion step of
    :meth:`FeaturePipeline.common_mode_free` leaves the faulty residual as it is."""
    q = max(1, int(round(sample_rate / rate_hz)))
    n = int(round(max(WINDOWS_S) * sample_rate)) + q
    t = np.arange(n) / sample_rate
    step, ramp = np.empty((n, 2)), np.empty((n, 2))
    sos = scipy.signal.butter(2, pipeline.lowpass_hz, fs=sample_rate, output="sos")  # as FeaturePipeline.lowpassed
    for k in range(2):
        for out, shape in ((step, np.ones(n)), (ramp, t)):
            y = np.zeros((n, 2))
            y[:, k] = shape
            r = pipeline.scaled(residuals(fio, y, sample_rate, "zero"))
            out[:, k] = scipy.signal.sosfilt(sos, r[:, k])  # from rest, not from the first 0.5 s's mean
    return Templates(step[::q], ramp[::q], sample_rate / q, pipeline.lowpass_hz)


def window_estimates(x: np.ndarray, template: np.ndarray, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares sizes of a change with ``template`` (m,) starting L samples back,
    for each window length L in ``windows``, in ``x`` (n,) with its baseline already
    taken off: (len(windows), n), NaN where the window does not fit; and the first
    index at which the longest window fits."""
    out = np.empty((len(windows), len(x)))
    padded = _Padded(x, windows)
    for i, L in enumerate(windows):
        g = template[:L]
        out[i, : L - 1] = np.nan
        if len(x) >= L:
            # sum_j g_j x_{t-L+1+j} for every t >= L-1: one correlation, by overlap-add
            # FFTs of a few template lengths (twice as fast as one FFT of the whole log).
            np.divide(padded.correlate(g), float(g @ g), out=out[i, L - 1 :])
        else:
            out[i] = np.nan
    return out, int(windows.max()) - 1


def overlap_add_lengths(n: int, m: int) -> tuple[int, int] | None:
    """The FFT block length and input step with which ``scipy.signal.oaconvolve`` convolves
    n samples with m taps (m < n), or None where it takes one FFT of the whole instead."""
    if m == 1 or m >= n / 2:
        return None
    overlap = m - 1
    # The block length minimising the work per output sample, N = K ln(2 N e) for an
    # overlap K (a Lambert W solution), rounded up to a fast FFT length.
    best = -overlap * scipy.special.lambertw(-1 / (2 * math.e * overlap), k=-1).real
    block = scipy.fft.next_fast_len(math.ceil(best))
    return None if block >= n else (block, block - overlap)


class _Padded:
    """``x`` (n,) once, zero-padded for the overlap-add of every window length in
    ``windows``: ``scipy.signal.oaconvolve(x, g[::-1], mode="valid")`` bit for bit (the same
    blocks, FFT lengths and sums), without padding a copy of x for each length."""

    def __init__(self, x: np.ndarray, windows: np.ndarray) -> None:
        self.x, n = np.asarray(x, dtype=float), len(x)
        need = n
        for m in windows:
            lengths = overlap_add_lengths(n, int(m)) if n > m else None
            if lengths is not None:
                need = max(need, self._steps(n, m, *lengths) * lengths[1])
        self.buffer = np.zeros(need)
        self.buffer[:n] = self.x

    @staticmethod
    def _steps(n: int, m: int, block: int, step: int) -> int:
        """How many blocks of ``step`` input samples the n + m - 1 outputs take."""
        steps = math.ceil((n + 1) / step)
        return steps + 1 if step * steps < n + m - 1 else steps

    def correlate(self, g: np.ndarray) -> np.ndarray:
        """sum_j g_j x_{t-m+1+j} for t = m-1 .. n-1 (len(g) = m <= n)."""
        n, m = len(self.x), len(g)
        lengths = overlap_add_lengths(n, m) if n > m else None
        if lengths is None:
            return scipy.signal.oaconvolve(self.x, g[::-1], mode="valid")
        block, step = lengths
        steps = self._steps(n, m, block, step)
        blocks = self.buffer[: steps * step].reshape(steps, step)
        spectrum = scipy.fft.rfftn(blocks, [block], axes=[1]) * scipy.fft.rfftn(g[None, ::-1], [block], axes=[1])
        full = scipy.fft.irfftn(spectrum, [block], axes=[1])
        # Overlap-add: each block's tail onto the next block's head.
        full[1:, : m - 1] += full[:-1, step:]
        return full[:, :step].reshape(-1)[m - 1 : n]


def _moving_baseline(x: np.ndarray, lag: int, span: int) -> np.ndarray:
    """Mean of x over [t - lag - span, t - lag) (shorter at the start; NaN before it holds
    ``MIN_BASELINE_S``, enforced by the caller), by cumulative sums."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    t = np.arange(len(x))
    hi = np.clip(t - lag, 0, len(x))
    lo = np.clip(t - lag - span, 0, len(x))
    with np.errstate(invalid="ignore", divide="ignore"):
        return (c[hi] - c[lo]) / (hi - lo)


def _estimates(x: np.ndarray, baseline: np.ndarray, template: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """Window estimates of x less a per-sample ``baseline`` (the baseline of the window's
    end): sum g (x - m_t) = sum g x - m_t sum g."""
    raw, _ = window_estimates(x, template, windows)
    for i, L in enumerate(windows):  # a row at a time, in place
        raw[i] -= template[:L].sum() / float(template[:L] @ template[:L]) * baseline
    return raw


def segment_estimates(
    x: np.ndarray,
    templates: Templates,
    k: int,
    frozen: tuple[int, float] | None = None,
    kinds: tuple[str, ...] = KINDS,
) -> dict[str, np.ndarray]:
    """Window estimates (len(WINDOWS_S), n) per kind (of ``kinds``) of a decimated
    residual x (n,) of sensor k from its warm-up on, against its moving baseline, NaN
    where not tested; with ``frozen`` = (i, m), the baseline is m from sample i on."""
    windows = window_lengths(templates)
    baseline = _baseline(x, templates, frozen)
    out = {}
    for kind, template in (("step", templates.step[:, k]), ("ramp", templates.ramp[:, k])):
        if kind in kinds:
            out[kind] = _estimates(x, baseline, template, windows)
    return out


def window_lengths(templates: Templates) -> np.ndarray:
    """The window lengths ``WINDOWS_S`` in samples at the test's rate."""
    return np.maximum(1, np.round(np.asarray(WINDOWS_S) * templates.rate_hz).astype(int))


def _baseline(x: np.ndarray, templates: Templates, frozen: tuple[int, float] | None) -> np.ndarray:
    """Each sample's baseline (:func:`_moving_baseline`), NaN until ``MIN_BASELINE_S`` of it
    lies behind the longest window; with ``frozen`` = (i, m), m from sample i on."""
    fs, lag = templates.rate_hz, int(window_lengths(templates).max())
    baseline = _moving_baseline(x, lag, int(round(BASELINE_S * fs)))
    baseline[: lag + int(round(MIN_BASELINE_S * fs))] = np.nan
    if frozen is not None:
        baseline[frozen[0] :] = frozen[1]
    return baseline


def statistic_of(
    raw: np.ndarray, baseline: np.ndarray, template: np.ndarray, windows: np.ndarray, scale: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """max_L z_L^2 / 2 (the GLR of a Gaussian change of unknown size), z_L the
    :func:`_estimates` over ``scale``, and its window, from the raw window estimates
    (:func:`window_estimates`, kept for another baseline): a block of samples at a time,
    every window in cache, and no (len(windows), n) copy (an hour's estimates are 46 MB
    a kind)."""
    n = raw.shape[1]
    stat, best = np.empty(n), np.zeros(n, dtype=np.intp)
    offsets = [template[:L].sum() / float(template[:L] @ template[:L]) for L in windows]
    for a in range(0, n, STATISTIC_BLOCK):
        b = min(n, a + STATISTIC_BLOCK)
        top, at = stat[a:b], best[a:b]
        for i in range(len(windows)):
            z2 = raw[i, a:b] - offsets[i] * baseline[a:b]
            z2 /= scale[i]
            np.square(z2, out=z2)
            z2 /= 2
            z2[~np.isfinite(z2)] = -1.0
            if i == 0:
                top[:] = z2
                continue
            larger = z2 > top  # strictly: the first of equal windows, as argmax takes it
            top[larger] = z2[larger]
            at[larger] = i
    return np.where(stat < 0, np.nan, stat), best


STATISTIC_BLOCK = 1 << 14
"""Samples of the statistic computed together. [-]"""


def _extended(templates: Templates, k: int, kind: str, n: int) -> np.ndarray:
    """The template of ``kind`` over n samples: past its end a step's response stays at its
    settled value and a drift's grows at its rate (both DC gain 1)."""
    tpl = templates.step[:, k] if kind == "step" else templates.ramp[:, k]
    if n <= len(tpl):
        return tpl[:n]
    tail = np.arange(1, n - len(tpl) + 1) / templates.rate_hz if kind == "ramp" else np.zeros(n - len(tpl))
    return np.concatenate([tpl, tpl[-1] + tail])


CHI2_95 = 3.841
"""95 % point of chi-squared with one degree of freedom: the likelihood-ratio interval
of the onset."""


def fit_change(y: np.ndarray, templates: Templates, k: int) -> tuple[str, int, float, float, float]:
    """The least-squares change in y (the baseline taken off, zero before the change):
    kind, onset index, value (a bias [m/s^2] or a rate [m/s^2/s]), the fault's size at
    y's end [m/s^2] and half the onset's 95 % interval [s], over every onset in y and
    both kinds, by their sum of squared errors on the same span (the GLR's decision
    between two templates, each with its onset). The interval holds the onsets of the
    chosen kind within the likelihood-ratio bound, with the 2 f_c T independent samples
    that a residual low-passed at f_c carries over T seconds."""
    n = len(y)
    sse = {kind: np.full(max(n - 1, 0), np.inf) for kind in KINDS}
    values = {kind: np.zeros(max(n - 1, 0)) for kind in KINDS}
    for kind in KINDS:
        g = _extended(templates, k, kind, n)
        for o in range(n - 1):
            h = g[: n - o]
            values[kind][o] = float(h @ y[o:]) / float(h @ h)
            sse[kind][o] = float(y[:o] @ y[:o]) + float(np.sum((y[o:] - values[kind][o] * h) ** 2))
    if n < 2:
        return "step", 0, 0.0, 0.0, float("nan")
    kind = min(KINDS, key=lambda c: float(sse[c].min()))
    onset = int(np.argmin(sse[kind]))
    value = float(values[kind][onset])
    # The size is the fault's own at y's end, not the residual's: a bias is its value, a
    # drift its rate times the time since its onset.
    size = value if kind == "step" else value * (n - onset) / templates.rate_hz
    n_eff = max(2.0, 2.0 * templates.lowpass_hz * n / templates.rate_hz)
    best = max(float(sse[kind][onset]), 1e-300)
    near = np.flatnonzero(n_eff * np.log(np.maximum(sse[kind], 1e-300) / best) <= CHI2_95)
    # A 2nd-order Butterworth low-pass delays a change by sqrt(2) / (2 pi f_c): the fit
    # dates it no more finely than that.
    spread = max(float(np.max(np.abs(near - onset))) / templates.rate_hz,
                 np.sqrt(2.0) / (2.0 * np.pi * templates.lowpass_hz))  # fmt: skip
    return kind, onset, value, size, spread


def _runs(flags: np.ndarray, hold: int = 0) -> list[tuple[int, int]]:
    """[start, stop) of the runs of flags, those at most ``hold`` samples apart merged."""
    edges = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    runs: list[tuple[int, int]] = []
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        if runs and a - runs[-1][1] <= hold:
            runs[-1] = (runs[-1][0], int(b))
        else:
            runs.append((int(a), int(b)))
    return runs


def segment_test(
    x: np.ndarray, t: np.ndarray, templates: Templates, k: int, cals: Sequence[Calibration]
) -> list[tuple[dict[str, np.ndarray], np.ndarray, list[Alarm]]]:
    """Both kinds on one decimated segment of sensor k under each of ``cals``: the baseline
    frozen at the first alarm's onset and the test run again from there (see the module).
    The window sums (the FFTs, most of the work) are computed once for all: they depend on
    neither the scales nor the thresholds; so is the unfrozen pass, for the same scales."""
    sensor, fs = SENSORS[k], templates.rate_hz
    windows = window_lengths(templates)
    shapes = {"step": templates.step[:, k], "ramp": templates.ramp[:, k]}
    raw = {kind: window_estimates(x, shapes[kind], windows)[0] for kind in KINDS}
    unfrozen: list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]] = []  # (scales, statistics)

    def statistics(cal: Calibration, frozen: tuple[int, float] | None) -> dict[str, np.ndarray]:
        if frozen is None:  # the first pass: the same for every calibration of these scales
            for scale, stats in unfrozen:
                if all(np.array_equal(scale[kind], cal.scale[sensor][kind]) for kind in KINDS):
                    return stats
        baseline = _baseline(x, templates, frozen)
        stats = {kind: statistic_of(raw[kind], baseline, shapes[kind], windows, cal.scale[sensor][kind])[0]
                 for kind in KINDS}  # fmt: skip
        if frozen is None:
            unfrozen.append((cal.scale[sensor], stats))
        return stats

    out = []
    for cal in cals:
        frozen: tuple[int, float] | None = None
        for _ in range(2):
            stats = statistics(cal, frozen)
            over = {kind: np.nan_to_num(stats[kind]) > cal.threshold[sensor][kind] for kind in KINDS}
            flags = over["step"] | over["ramp"]
            if frozen is not None or not flags.any():
                break
            i = int(np.argmax(flags))
            base = _moving_baseline(x, int(windows.max()), int(round(BASELINE_S * fs)))
            frozen = (i, float(base[i]))  # the baseline the alarm was raised against, kept from then on
        out.append((stats, flags, _alarms(x, t, templates, k, stats, flags, frozen)))
    return out


def _alarms(
    x: np.ndarray,
    t: np.ndarray,
    templates: Templates,
    k: int,
    stats: dict[str, np.ndarray],
    flags: np.ndarray,
    frozen: tuple[int, float] | None,
) -> list[Alarm]:
    """The alarms of one segment's flags: each run's change fitted (kind, onset, size)."""
    fs = templates.rate_hz
    alarms = []
    lag = int(window_lengths(templates).max())
    for a, b in _runs(flags, int(round(HOLD_S * fs))):
        end = min(len(x), a + int(round(SIZE_S * fs)) + 1)
        y = x[max(0, a - lag) : end] - (frozen[1] if frozen else 0.0)
        kind, onset, value, size, spread = fit_change(y, templates, k)
        onset += max(0, a - lag)
        rate = value if kind == "ramp" else None
        alarms.append(
            Alarm(
                kind,
                float(t[a]),
                float(t[b - 1]),
                float(t[onset]),
                size,
                rate,
                float(stats[kind][a]),
                float(t[end - 1]),
                spread,
            )
        )
    return alarms


def sequential_test(
    judged: np.ndarray,
    time_s: np.ndarray,
    segments: list[tuple[int, int]],
    warmups_s: list[tuple[float, float]],
    templates: Templates,
    calibration: Calibration | None = None,
    sample_rate: float | None = None,
) -> list[SequentialResult]:
    """The test on each sensor's judged residual (N, 2) [m/s^2] at ``time_s`` [s], each
    segment [start, stop) from its warm-up ``warmups_s`` [s] on; at ``templates.rate_hz``."""
    cal = calibration or load_calibration()
    return sequential_tests(judged, time_s, segments, warmups_s, templates, (cal,), sample_rate)[0]


def sequential_tests(
    judged: np.ndarray,
    time_s: np.ndarray,
    segments: list[tuple[int, int]],
    warmups_s: list[tuple[float, float]],
    templates: Templates,
    calibrations: Sequence[Calibration],
    sample_rate: float | None = None,
) -> list[list[SequentialResult]]:
    """:func:`sequential_test` under each of ``calibrations``, in order, each result the
    same as its own run's: the window sums of each segment are computed once for all."""
    fs = sample_rate or 1.0 / float(np.median(np.diff(time_s)))
    q = max(1, int(round(fs / templates.rate_hz)))
    out: list[list[SequentialResult]] = [[] for _ in calibrations]
    for k, sensor in enumerate(SENSORS):
        parts: list[list[tuple[np.ndarray, dict[str, np.ndarray], np.ndarray, list[Alarm]]]] = [
            [] for _ in calibrations
        ]
        for (start, stop), warmup in zip(segments, warmups_s, strict=True):
            first = start + int(round(warmup[k] * fs))
            x, t = judged[first:stop:q, k], time_s[first:stop:q]
            if len(x) == 0:
                continue
            for part, (s, f, a) in zip(parts, segment_test(x, t, templates, k, calibrations), strict=True):
                part.append((t, s, f, a))
        cat = lambda v: np.concatenate(v) if v else np.zeros(0)  # noqa: E731
        for results, part in zip(out, parts, strict=True):
            stats = {c: cat([s[c] for _, s, _, _ in part]) for c in KINDS}
            alarms = [a for *_, seg in part for a in seg]
            results.append(SequentialResult(sensor, cat([t for t, *_ in part]), stats,
                                            cat([f for _, _, f, _ in part]).astype(bool), alarms))  # fmt: skip
    return out


def calibration_path() -> Path:
    return Path(str(resources.files("suspscan.diagnosis") / "models" / "sequential_thresholds.json"))


def calibration_from_dict(doc: dict[str, Any]) -> Calibration:
    """A :class:`Calibration` from the thresholds file's document; checks its schema,
    its window grid against ``WINDOWS_S`` and that every scale and threshold is positive."""
    if doc.get("schema") != SCHEMA:
        raise ValueError(f"sequential thresholds: schema {doc.get('schema')!r}, expected {SCHEMA!r}")
    windows = tuple(float(w) for w in doc["windows_s"])
    if len(windows) != len(WINDOWS_S) or not np.allclose(windows, WINDOWS_S):
        raise ValueError("sequential thresholds: the window grid differs from WINDOWS_S; rerun the calibration")
    scale, threshold = {}, {}
    for sensor in SENSORS:
        entry = doc["sensors"][sensor]
        scale[sensor] = {c: np.asarray(entry[c]["scale"], dtype=float) for c in KINDS}
        threshold[sensor] = {c: float(entry[c]["threshold"]) for c in KINDS}
        for c in KINDS:
            if scale[sensor][c].shape != (len(windows),) or not np.all(scale[sensor][c] > 0):
                raise ValueError(f"sequential thresholds: bad {sensor} {c} scales")
            if not threshold[sensor][c] > 0:
                raise ValueError(f"sequential thresholds: bad {sensor} {c} threshold")
    return Calibration(windows, scale, threshold, float(doc.get("target_per_h", float("nan"))), doc)


def load_calibration(path: Path | None = None) -> Calibration:
    """The committed thresholds (``models/sequential_thresholds.json``) or those at ``path``."""
    return calibration_from_dict(json.loads((path or calibration_path()).read_text(encoding="utf-8")))


@cache
def verdict_calibration() -> Calibration:
    """The calibration the verdict's sequential test uses: the committed healthy spreads
    (``models/sequential_thresholds.json``, which normalise the statistic) with the
    alarm thresholds of the false-alarm budget (:mod:`suspscan.diagnosis.budget`), read once."""
    cal, budget = load_calibration(), committed_budget()
    threshold = {s: {c: budget.sequential_threshold(s, c) for c in KINDS} for s in SENSORS}
    return replace(cal, threshold=threshold, target_per_h=budget.shares["sequential"].per_h / len(KINDS))


def healthy_scales(estimates: list[np.ndarray], every: int = 5) -> np.ndarray:
    """Each window's healthy spread, the root mean square of window estimates
    (len(WINDOWS_S), n) pooled over healthy runs (every ``every``-th sample: neighbours
    are nearly equal). Not a median: the common-motion step zeroes the smaller of the two
    healthy residuals much of the time (:meth:`FeaturePipeline.common_mode_free`), so
    the median of a body window is often 0; bumps and curves are what the threshold then
    has to clear."""
    pooled = np.concatenate([e[:, ::every] for e in estimates], axis=1)
    return np.sqrt(np.nanmean(pooled**2, axis=1))


def episodes(stat: np.ndarray, level: float, merge: int) -> int:
    """How many alarm episodes the statistic (n,) makes beyond ``level``: runs above it,
    those at most ``merge`` samples apart counted once (one excursion, one alarm)."""
    runs = _runs(np.nan_to_num(stat) > level)
    if not runs:
        return 0
    gaps = np.array([b2 - a1 for (_, a1), (b2, _) in zip(runs[:-1], runs[1:], strict=True)])
    return 1 + int(np.sum(gaps > merge))


def threshold_for_rate(
    stats: list[np.ndarray], hours: float, target_per_h: float, rate_hz: float = RATE_HZ
) -> dict[str, Any]:
    """The threshold h at which healthy runs' statistics make ``target_per_h`` alarm
    episodes per hour. For a Gaussian z the rate of excursions of z^2/2 beyond u falls as
    exp(-u) (Rice), so :func:`~suspscan.diagnosis.budget.fitted_threshold` fits log(rate)
    as a line in u, on 59 levels up to the healthy peak. Returns h, the fit and the counts."""
    peak = max(float(np.nanmax(s)) for s in stats if s.size and np.isfinite(s).any())
    merge = int(round(max(WINDOWS_S) * rate_hz))
    levels = np.linspace(0.0, peak, 60)[1:]
    counts = np.array([sum(episodes(s, u, merge) for s in stats) for u in levels])
    return fitted_threshold(levels, counts, hours, target_per_h) | {"healthy_peak": peak}
