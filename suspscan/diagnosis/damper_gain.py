"""The gain test of a corner whose log carries the damper command.

The body's equation of motion (1) of the quarter car has no road term:

    m_s a_s = -k_s (z_s - z_u) - F_d,   F_d = c(t) (dz_s - dz_u),

with c(t) = c_n + c_u(t) the damping the damper command sets (through the actuator lag
and the force map of the config's ``[damper]`` section). A body sensor reading g_s a_s
and a wheel sensor reading g_u a_u give, with V_i and D_i the band-passed first and
second integrals of sensor i's reading y_i:

    m_s y_s + k_s D_s + c V_s = rho (k_s D_u + c V_u),   rho = g_s / g_u.

Both sides are known from the log and the command, so a window's fit of the right side
Q on the left side P estimates rho as sum(P^2) / sum(P Q). Q is the regressand because
it carries the larger errors: the wheel sensor's noise (ten times the body's) and, at
low rates, road texture aliased past the anti-alias filter, both integrated twice; a
slope of P on Q would be biased towards 0 by them (measured: 0.70-0.95 against
0.83-1.08 on a healthy 100 Hz drive). The relation is homogeneous in
(1 / g_s, 1 / g_u): it gives the ratio, never which sensor. A healthy pair has rho = 1;
a body sensor reading 1.5x gives 1.5, a wheel sensor reading 0.6x gives 1 / 0.6.

The test flags a window when the body moved enough to judge (``EXCITATION_MIN``), the
fit explains most of P (``EXPLAINED_MIN``) and |ln rho| exceeds the calibrated limit
(``models/damper_gain.json``, written by ``benchmarks/calibrate_damper_gain.py`` on
healthy drives and refused for another design, :func:`damper_gain_calibration`).

Which sensor (:func:`named_sensors`): a channel that carries gravity reads g_i times
it at rest, so its static level after gravity removal, (g_i - 1) 9.81 m/s^2, pins its
own gain. Where one channel's level clears it (its gain within ``GRAVITY_GAIN_TOLERANCE``
of 1), the other is named; where a level matches the factor the ratio implies for it,
that one is named; otherwise both are: the pair is at fault, with the factor each
would have (rho on the body, 1 / rho on the wheel).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import Any

import numpy as np
import scipy.integrate
import scipy.signal

from suspscan.config.vehicle import DIGRESSIVE_VELOCITY, STANDARD_GRAVITY, Vehicle
from suspscan.datatypes import SENSORS
from suspscan.diagnosis.conditioning import Signals
from suspscan.errors import SuspscanError

PRE_BAND_HZ = (0.3, 20.0)
"""Band of the accelerations before they are integrated: above it the wheel hop's
texture, which the logged command (sampled, and switching with the relative velocity)
cannot follow in c(t) V; below it offsets and drifts, which integrate to ramps. [Hz]"""
HIGHPASS_HZ = 0.2
"""High-pass of each integral, which keeps them from wandering. [Hz]"""
BAND_HZ = (0.5, 5.0)
"""Band of P and Q: the body mode and the travel above it. [Hz]"""
WINDOW_S = 8.0
"""A window of the fit: several periods of the body mode (1-1.5 Hz). [s]"""
STEP_S = 1.0
"""The windows' spacing. [s]"""
EDGE_S = 5.0
"""Time at either end of a run of valid samples that no window judges: the two-way
filters' and the integrals' start-up. [s]"""
COMMAND_HOLD_S = 0.5
"""The longest a damper command is held on the grid; later samples have none. [s]"""
EXCITATION_MIN = 0.2
"""The band RMS of the body reading a window needs to be judged: below it the forces the
equation leaves out (the powertrain's on the body, the mounts) weigh against the
suspension's, and the healthy ratio strays. Set at 0.2 on a first calibration run with
the slope of P on Q (healthy |ln rho| up to 0.307 at 0.10-0.15 m/s^2, 0.223 at
0.15-0.20, 0.157 above); with the fit of Q on P the committed calibration's windows
(``benchmarks/results/damper_gain_calibration.json`` holds every fitted window, whatever
its excitation) stray up to 0.176 at 0.10-0.15, 0.099 at 0.15-0.20 and 0.146 from 0.20
up. [m/s^2]"""
EXPLAINED_MIN = 0.8
"""The share of P's band variance the fit must explain for a window to count. [-]"""
GRAVITY_GAIN_TOLERANCE = 0.1
"""A gravity channel's gain read from its static level counts as 1 (or as the factor
the ratio implies for it) within this. [-]"""
ESTIMATOR = "Q regressed on P, trapezoidal integrals"
"""How a window's ratio is fitted, part of the design a calibration holds for."""
SCHEMA = "suspscan.damper_gain/1"


def design() -> dict[str, Any]:
    """The settings a calibration of the test holds for."""
    return {
        "estimator": ESTIMATOR,
        "pre_band_hz": list(PRE_BAND_HZ),
        "highpass_hz": HIGHPASS_HZ,
        "band_hz": list(BAND_HZ),
        "window_s": WINDOW_S,
        "step_s": STEP_S,
        "edge_s": EDGE_S,
        "excitation_min": EXCITATION_MIN,
        "explained_min": EXPLAINED_MIN,
    }


@cache
def damper_gain_calibration() -> dict[str, Any]:
    """The committed calibration (``models/damper_gain.json``), refused when it was made
    for another design of the test."""
    text = (resources.files("suspscan.diagnosis") / "models" / "damper_gain.json").read_text(encoding="utf-8")
    return check_calibration(json.loads(text))


def check_calibration(doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` when it is a calibration of this design, else a one-line error."""
    value = doc.get("limit") if isinstance(doc, dict) else None
    if not isinstance(value, (int, float)) or not value > 0:
        raise SuspscanError(
            f"suspscan/diagnosis/models/damper_gain.json: limit: expected a positive number, found {value!r}; "
            "rerun benchmarks/calibrate_damper_gain.py"
        )
    if doc.get("schema") != SCHEMA or doc.get("design") != design():
        raise SuspscanError(
            "suspscan/diagnosis/models/damper_gain.json was calibrated for another design of the damper-command "
            "gain test; rerun benchmarks/calibrate_damper_gain.py"
        )
    return doc


def limit() -> float:
    """|ln rho| beyond which a window is a gain fault (the calibration's). [-]"""
    return float(damper_gain_calibration()["limit"])


@dataclass(frozen=True)
class DamperGainFits:
    """The body equation fitted window by window.

    ``time_s`` is each window's end [s]; ``ratio`` the fitted rho = g_s / g_u [-];
    ``explained`` the share of P's band variance the fit explains [-]; ``excitation``
    the band RMS of the body reading, what the detection is reported against [m/s^2];
    ``levels`` (M, 2) each channel's median conditioned reading [m/s^2] (a gravity
    channel's static level); ``decided`` where the window could be judged, ``flagged``
    where it judged a gain; ``spq`` and ``spp`` the sums P Q and P^2 of each window, so
    that a run of windows is fitted as one [N^2].
    """

    time_s: np.ndarray
    ratio: np.ndarray
    explained: np.ndarray
    excitation: np.ndarray
    levels: np.ndarray
    decided: np.ndarray
    flagged: np.ndarray
    spq: np.ndarray
    spp: np.ndarray


def command_on_grid(signals: Signals, command_time_s: np.ndarray, command: np.ndarray, vehicle: Vehicle) -> np.ndarray:
    """The control damping c_u on the signals' grid [N s/m]: each logged command (in the
    unit of ``vehicle.damper``, at ``command_time_s`` [s]) held until the next, mapped
    to c_u, through the actuator lag; NaN before the first and where a command is
    older than ``COMMAND_HOLD_S``."""
    t = signals.time_s
    order = np.argsort(command_time_s, kind="stable")
    ct, cv = np.asarray(command_time_s, float)[order], np.asarray(command, float)[order]
    keep = np.isfinite(ct) & np.isfinite(cv)
    ct, cv = ct[keep], cv[keep]
    out = np.full(len(t), np.nan)
    if len(ct) == 0 or len(t) == 0:
        return out
    k = np.searchsorted(ct, t, side="right") - 1
    held = (k >= 0) & (t - ct[np.maximum(k, 0)] <= COMMAND_HOLD_S)
    cu = vehicle.damper.control_damping(cv, vehicle.control_damping)[np.maximum(k, 0)]
    # The first-order actuator lag of the config's bandwidth, at the grid's rate.
    lag = 1.0 - np.exp(-2 * np.pi * vehicle.damper.bandwidth_hz / signals.sample_rate)
    for a, b in _runs(held):
        x = cu[a:b]
        out[a:b] = scipy.signal.lfilter([lag], [1.0, lag - 1.0], x, zi=[x[0] * (1.0 - lag)])[0]
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [start, stop) of the runs of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


def effective_damping(vehicle: Vehicle, control: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The total damping c = c_n + c_u through the config's force map at relative
    velocity ``v`` [m/s], clipped to the total damping bounds (as the simulator's
    :func:`~suspscan.simulation.dampers.damper_map`) [N s/m]."""
    c = vehicle.nominal_damping + control
    if vehicle.damper.map == "asymmetric":
        c = np.where(v < 0, 0.5 * c, c)
    elif vehicle.damper.map == "digressive":
        c = c / (1.0 + np.abs(v) / DIGRESSIVE_VELOCITY)
    return np.clip(c, vehicle.damping_min, vehicle.damping_max)


def body_terms(
    accel: np.ndarray, control: np.ndarray, vehicle: Vehicle, rate: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P = m_s y_s + k_s D_s + c V_s and Q = k_s D_u + c V_u of one run of valid samples
    (``accel`` (n, 2) [m/s^2], ``control`` c_u (n,) [N s/m]) in ``BAND_HZ`` [N], and the
    band-passed body reading [m/s^2]."""
    high = min(PRE_BAND_HZ[1], 0.4 * rate)
    pre = scipy.signal.butter(2, (PRE_BAND_HZ[0], high), "bandpass", fs=rate, output="sos")
    hp = scipy.signal.butter(2, HIGHPASS_HZ, "highpass", fs=rate, output="sos")
    y = scipy.signal.sosfiltfilt(pre, accel - accel.mean(axis=0), axis=0)
    # Trapezoidal sums: a running sum would lag each integral by half a sample, which at
    # 100 Hz is a phase error of 0.16 rad at 5 Hz between the terms of P.
    velocity = scipy.signal.sosfiltfilt(hp, _integral(y, rate), axis=0)
    travel = scipy.signal.sosfiltfilt(hp, _integral(velocity, rate), axis=0)
    c = effective_damping(vehicle, control, velocity[:, 0] - velocity[:, 1])
    ms, ks = vehicle.sprung_mass, vehicle.spring_stiffness
    p = ms * y[:, 0] + ks * travel[:, 0] + c * velocity[:, 0]
    q = ks * travel[:, 1] + c * velocity[:, 1]
    band = scipy.signal.butter(2, BAND_HZ, "bandpass", fs=rate, output="sos")
    p, q, body = (scipy.signal.sosfiltfilt(band, x) for x in (p, q, y[:, 0]))
    return p, q, body


def _integral(x: np.ndarray, rate: float) -> np.ndarray:
    """The running trapezoidal integral of ``x`` (n, ...) sampled at ``rate`` [Hz], from 0."""
    return scipy.integrate.cumulative_trapezoid(x, dx=1.0 / rate, axis=0, initial=0.0)


def damper_gain_fits(signals: Signals, control: np.ndarray, vehicle: Vehicle, limit_ln: float) -> DamperGainFits:
    """The gain test on ``signals`` with the control damping ``control`` on their grid
    (:func:`command_on_grid`) [N s/m]; windows flagged beyond |ln rho| > ``limit_ln``."""
    rate = signals.sample_rate
    n, step, edge = (int(round(x * rate)) for x in (WINDOW_S, STEP_S, EDGE_S))
    # A clipped reading is no reading of g_i a_i: no window holds one (the residuals'
    # saturated spans are left out for the same reason).
    usable = signals.valid & ~signals.clipped.any(axis=1) & np.isfinite(signals.accel).all(axis=1)
    usable &= np.isfinite(control)
    rows: list[tuple[float, ...]] = []
    for a, b in _runs(usable):
        if b - a < n + 2 * edge:
            continue
        p, q, body = body_terms(signals.accel[a:b], control[a:b], vehicle, rate)

        def running(x: np.ndarray) -> np.ndarray:
            return np.concatenate([[0.0], np.cumsum(x)])

        cpq, cqq, cpp, cbb = running(p * q), running(q * q), running(p * p), running(body * body)
        for end in range(edge + n, b - a - edge + 1, step):
            start = end - n
            spq, sqq, spp = cpq[end] - cpq[start], cqq[end] - cqq[start], cpp[end] - cpp[start]
            ratio = spp / spq if spq != 0 else np.nan  # Q regressed on P: Q = P / rho
            explained = spq**2 / (sqq * spp) if sqq * spp > 0 else 0.0
            excitation = float(np.sqrt((cbb[end] - cbb[start]) / n))
            levels = np.median(signals.accel[a + start : a + end], axis=0)
            rows.append((signals.time_s[a + end - 1], ratio, explained, excitation, *levels, spq, spp))
    table = np.array(rows, dtype=float).reshape(-1, 8)
    ratio, explained, excitation = table[:, 1], table[:, 2], table[:, 3]
    decided = (excitation >= EXCITATION_MIN) & (explained >= EXPLAINED_MIN) & (ratio > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        flagged = decided & (np.abs(np.log(np.where(ratio > 0, ratio, 1.0))) > limit_ln)
    return DamperGainFits(
        table[:, 0], ratio, explained, excitation, table[:, 4:6], decided, flagged, table[:, 6], table[:, 7]
    )


def sensor_factors(ratio: float) -> tuple[float, float]:
    """The gain each sensor would have if it alone were at fault: rho on the body, 1 / rho
    on the wheel. [-]"""
    return ratio, 1.0 / ratio


def named_sensors(ratio: float, levels: np.ndarray, gravity: dict[str, str]) -> tuple[str, ...]:
    """The sensors a gain of ratio ``ratio`` is put on: by the static ``levels`` [m/s^2]
    of the channels that carried gravity (``gravity``: the sensors whose reading had
    standard gravity taken off, :attr:`Signals.gravity_removed`), else both (the pair);
    none when both readings clear their sensors.

    A gravity channel of gain g reads (g - 1) 9.81 m/s^2 after gravity removal: within
    ``GRAVITY_GAIN_TOLERANCE`` of gain 1 it is cleared, within it of the factor the
    ratio implies for it (:func:`sensor_factors`) it is implicated."""
    factors = dict(zip(SENSORS, sensor_factors(ratio), strict=True))
    cleared, implicated = set(), set()
    for k, sensor in enumerate(SENSORS):
        if sensor not in gravity:  # "removed" (+g) or "flipped" (-g, sign flipped): g was taken off
            continue
        own = 1.0 + float(levels[k]) / STANDARD_GRAVITY
        if abs(own - 1.0) <= GRAVITY_GAIN_TOLERANCE:
            cleared.add(sensor)
        elif abs(own - factors[sensor]) <= GRAVITY_GAIN_TOLERANCE * factors[sensor]:
            implicated.add(sensor)
    if len(implicated) == 1:
        return tuple(implicated)
    # Both readings clear their sensors: the ratio is off, but not by a sensor's gain (a
    # wrong [damper] section or mass, the command's timing), so no sensor is named.
    return tuple(s for s in SENSORS if s not in cleared)


@dataclass(frozen=True)
class DamperInput:
    """What the gain test needs besides the signals: the corner's config (its quarter car
    and ``[damper]`` section) and the control damping c_u on the signals' grid
    (:func:`command_on_grid`) [N s/m], read from the log's ``channel``."""

    vehicle: Vehicle
    control: np.ndarray
    channel: str = ""


@dataclass(frozen=True)
class DamperGainTest:
    """The gain test's statistic for the verdict: the fits and, per window, the sensors a
    flagged window names (M, 2) (:func:`named_sensors`)."""

    fits: DamperGainFits
    named: np.ndarray

    def run_ratio(self, span: tuple[float, float]) -> float:
        """rho fitted over the flagged windows of ``span`` [s] as one (their sums added):
        those that start after the first flagged window ended, where there are any (the
        first windows straddle the onset and hold healthy samples). [-]"""
        f = self.fits
        inside = f.flagged & (f.time_s >= span[0]) & (f.time_s <= span[1])
        within = inside & (f.time_s >= span[0] + WINDOW_S)
        chosen = within if within.any() else inside
        if not chosen.any():
            return float("nan")
        return float(f.spp[chosen].sum() / f.spq[chosen].sum())

    def unexplained(self) -> list[str]:
        """Warnings for flagged windows that name no sensor: both gravity readings cleared
        their sensors, so the model, not a sensor, is in question."""
        f = self.fits
        lone = f.flagged & ~self.named.any(axis=1)
        if not lone.any():
            return []
        ratio = float(f.spp[lone].sum() / f.spq[lone].sum())
        return [
            f"damper-command gain test: a body/wheel ratio of {ratio:.2f} in {int(lone.sum())} windows, which "
            "both sensors' gravity readings contradict: no sensor is put at fault; check the [damper] section "
            "(unit, range, map, bandwidth), the sprung mass and the command's timing"
        ]

    def pair(self, span: tuple[float, float]) -> bool:
        """True when the windows of ``span`` name both sensors: the gain is not isolated."""
        f = self.fits
        inside = f.flagged & (f.time_s >= span[0]) & (f.time_s <= span[1])
        return bool(inside.any() and self.named[inside].all(axis=1).any())


def damper_gain_test(signals: Signals, damper: DamperInput) -> DamperGainTest:
    """The gain test on ``signals`` at the calibrated limit, with each flagged window's
    named sensors."""
    fits = damper_gain_fits(signals, damper.control, damper.vehicle, limit())
    named = np.zeros((len(fits.time_s), 2), dtype=bool)
    for i in np.flatnonzero(fits.flagged):
        for sensor in named_sensors(float(fits.ratio[i]), fits.levels[i], signals.gravity_removed):
            named[i, SENSORS.index(sensor)] = True
    return DamperGainTest(fits, named)


def damper_gain_summary(
    test: DamperGainTest, channel: str, spans: dict[str, list[tuple[float, float]]]
) -> dict[str, Any]:
    """The gain test's part of a corner's summary: the command channel, the limit as a
    ratio, the windows judged, what they were judged against (the excitation, the band
    RMS of the body reading [m/s^2]), and each finding (``spans``: the sensors' flagged
    intervals [s]) with its ratio, the sensors named and the factor each would have."""
    f = test.fits
    findings = []
    merged: list[list[float]] = []
    for a, b in sorted(x for per in spans.values() for x in per):
        if merged and a <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    for a, b in merged:
        ratio = test.run_ratio((a, b))
        inside = f.flagged & (f.time_s >= a) & (f.time_s <= b)
        body, wheel = sensor_factors(ratio)
        findings.append(
            {
                "start_s": a,
                "end_s": b,
                "ratio": ratio,
                "sensors": [s for s in SENSORS if any(x <= b and y >= a for x, y in spans.get(s, []))],
                "factors": {"sprung": body, "unsprung": wheel},
                "excitation_median": float(np.median(f.excitation[inside])) if inside.any() else None,
            }
        )
    decided = f.excitation[f.decided]
    return {
        "channel": channel,
        "limit_ratio": float(np.exp(limit())),
        "window_s": WINDOW_S,
        "windows": int(len(f.time_s)),
        "decided_windows": int(f.decided.sum()),
        "excitation_min": EXCITATION_MIN,
        "excitation_median": float(np.median(decided)) if decided.size else None,
        "ratio_median": float(np.median(f.ratio[f.decided])) if f.decided.any() else None,
        "findings": findings,
    }
