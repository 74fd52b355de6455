"""The sensor sets real corners carry: the FIO of a corner's own outputs, and what each
layout of a car can decide.

The paper's observer takes a corner's two accelerometers, and the frozen SVM judges its
two residuals. A production corner may carry one accelerometer, a ride-height sensor
(suspension deflection z_s - z_u, in m) beside one or both, or a ride-height sensor
alone. Theorem 1 applies to each of these sets (:func:`~suspscan.model.observer.design_for_outputs`),
so each set with a ride-height sensor gets an FIO of its own outputs, one residual per
sensor, diagonal in the faults (13). A lone accelerometer does not
(:data:`LONE_ACCELEROMETER`). No SVM was trained on those residuals, so they are judged
by a level test: the residual in units of its sensor's bias (divided by its DC gain
m_k / lambda_k), low-passed as the SVM's features are, taken relative to its own mean
over the :data:`BASELINE_S` after its warm-up, and averaged over each window W of
:data:`WINDOWS_S` (1 s for a large bias, found within seconds; 3 s and 10 s, whose
healthy peaks are smaller, for a small one). Each window's mean has a limit that follows
the road's excitation, the adaptive threshold of the paper's reference [21] fitted from
data: limit_W,k(t) = m_W,k (a_W,k + b_W,k e_k(t)), with e_k the running rms over
:data:`EXCITATION_S` of sensor k's own signal above :data:`EXCITATION_HIGHPASS_HZ` (a bias
does not move it), at least its floor, and a, b per layout, sensor and window the least
affine envelope of every healthy calibration drive's (e_k, |mean|) points, m_W,k the
margin by which a road left out of that fit passes it (at least :data:`MARGIN_MIN`)
(``benchmarks/calibrate_layouts.py`` writes ``models/layout_limits.json``, with its
provenance; refused for other test settings, and a corner of other observer settings
gets no level test). A sensor is flagged where any window passes its limit.

The judged residual is taken relative to its baseline: a static offset within the
sensor's spec (a body sensor's zero-g offset, gravity read through a mount tilt) is no
fault, and so a bias present from the start of the log, or from within that span, is not
seen by this test. A sensor so judged is a fault when its test or an integrity check
flags it, and otherwise undecided: a limit calibrated in simulation alone does not make
it ok. What the test finds held out (``benchmarks/layouts_heldout.py``: the smallest bias
found in >= 95 % of runs per layout, sensor and road) is stored beside the limits it was
measured with and read by the layout table (:func:`table_note`, :func:`decisions`).

A ride-height reading is its static ride height plus the deflection; the static part
is the median of its first :data:`STATIC_S` and is taken off before anything else, so
a ride-height bias present from the start is not seen (the load sets the static
height, and the config does not state it).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace
from functools import cache
from importlib import resources
from typing import Any

import numpy as np
import scipy.signal

from suspscan.config.car import Car
from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import DEFLECTION, OUTPUTS, SENSORS, Channel
from suspscan.diagnosis.evaluator import IntervalRule, intervals_from_indicator
from suspscan.diagnosis.types import ObserverCheck
from suspscan.diagnosis.verdict import VERDICT_DETECTORS
from suspscan.errors import DesignError, SuspscanError
from suspscan.model.observer import design_for_outputs, performance_index, residuals, start_from_data

STATIC_S = 2.0
"""A ride-height channel's static reading is its median over this first span. [s]"""

DEFLECTION_DETECTORS = ("flat_line", "full_scale", "dropout")
"""The integrity checks that apply to a ride-height channel; the rate-of-change, noise
and spike limits are set in accelerations."""

LOWPASS_HZ = 0.5
"""The judged residual's low-pass, causal 2nd-order Butterworth: the SVM features' own
(:class:`~suspscan.diagnosis.features.FeaturePipeline`). [Hz]"""

WINDOWS_S = (1.0, 3.0, 10.0)
"""The level test's means, each judged against its own limit: 1 s (long enough to average
the road's body bounce out, 1.2-1.5 Hz, and to date a large bias within seconds) and
3 s and 10 s, whose healthy peaks are smaller (the road's slow wander averages out), for
small biases, found later. [s]"""

MARGIN_MIN = 1.5
"""Each limit is a margin times the affine envelope of the calibration's healthy peaks:
the largest ratio by which one calibration road's peaks pass the envelope fitted without
that road (leave one road out: how far the fit misses a road it has not seen), at least
this. [-]"""

EXCITATION_S = 5.0
"""The excitation e_k is the rms of sensor k's signal over this last span. [s]"""
EXCITATION_HIGHPASS_HZ = 0.5
"""... high-passed (causal 2nd-order Butterworth) here, so that a bias leaves it alone. [Hz]"""
EXCITATION_FLOOR = {"sprung": 0.1, "unsprung": 0.5, "deflection": 0.001}
"""e_min,k: the least excitation a limit is set from, about five times each default
sensor's noise. [m/s^2, m/s^2, m]"""

BASELINE_S = 5.0
"""Each judged residual is taken relative to its mean over this span after its warm-up. [s]"""

WARMUP_TIME_CONSTANTS = 3.0
"""Residual k is judged from 3 / |lambda_k| into the run, the features' warm-up rule. [-]"""


def about_static(channel: Channel) -> Channel:
    """A ride-height channel's readings about its static ride height: the median of its
    first :data:`STATIC_S` by log time taken off. [m]"""
    values = np.asarray(channel.values, dtype=float)
    head = channel.log_ns <= channel.log_ns.min() + STATIC_S * 1e9 if len(values) else np.zeros(0, dtype=bool)
    finite = head & np.isfinite(values)
    static = float(np.median(values[finite])) if finite.any() else 0.0
    return replace(channel, values=values - static)


LONE_ACCELEROMETER = (
    "one accelerometer alone: Theorem 1 holds for its one output, but its residual cannot tell a bias from the "
    "body's own slow motion on real logs (on the CANedge car IMU logs it flagged every healthy log), so only the "
    "integrity checks judge it"
)
"""Why a corner with one accelerometer and nothing else gets no FIO of its own."""


def layout_key(outputs: tuple[str, ...]) -> str:
    """The name of a corner's sensor set, e.g. ``sprung+deflection``."""
    return "+".join(outputs)


@cache
def layout_limits() -> dict[str, Any]:
    """The committed calibration of the level test per layout (``models/layout_limits.json``),
    refused when it was made for another test."""
    text = (resources.files("suspscan.diagnosis") / "models" / "layout_limits.json").read_text(encoding="utf-8")
    doc = json.loads(text)
    if doc.get("test") != test_settings():
        raise SuspscanError(
            "suspscan/diagnosis/models/layout_limits.json was calibrated for another level test; "
            "rerun benchmarks/calibrate_layouts.py"
        )
    return doc


def observer_settings(vehicle: Vehicle) -> dict[str, Any]:
    """The observer settings a calibration holds for: Lambda, M and the ride height's lambda."""
    return {
        "eigenvalues": list(vehicle.eigenvalues),
        "post_gain": list(vehicle.post_gain),
        "deflection_eigenvalue": vehicle.deflection_eigenvalue,
    }


def test_settings() -> dict[str, Any]:
    """The settings a calibration of the level test holds for: it is refused for others."""
    return {
        "windows_s": list(WINDOWS_S),
        "margin": f"max({MARGIN_MIN:g}, the leave-one-road-out ratio) per layout, sensor and window",
        "baseline_s": BASELINE_S,
        "lowpass_hz": LOWPASS_HZ,
        "excitation_s": EXCITATION_S,
        "excitation_highpass_hz": EXCITATION_HIGHPASS_HZ,
        "excitation_floor": EXCITATION_FLOOR,
        "limit": "margin * (a + b * excitation)",
    }


def excitation(outputs: tuple[str, ...], y: np.ndarray, sample_rate: float) -> np.ndarray:
    """e_k(t) of each sensor: the running rms of its high-passed signal over the last
    :data:`EXCITATION_S`, at least its floor. [m/s^2 or m]"""
    sos = scipy.signal.butter(2, EXCITATION_HIGHPASS_HZ, btype="highpass", fs=sample_rate, output="sos")
    high = scipy.signal.sosfilt(sos, y - y[:1], axis=0)
    n = max(1, int(round(EXCITATION_S * sample_rate)))
    c = np.concatenate([np.zeros((1, y.shape[1])), np.cumsum(high**2, axis=0)])
    count = np.minimum(np.arange(1, len(y) + 1), n)[:, None]
    start = np.maximum(np.arange(len(y)) + 1 - n, 0)
    rms = np.sqrt((c[1:] - c[start]) / count)
    return np.maximum(rms, np.array([EXCITATION_FLOOR[o] for o in outputs]))


def judged_residuals(vehicle: Vehicle, outputs: tuple[str, ...], y: np.ndarray, sample_rate: float) -> np.ndarray:
    """The FIO of ``outputs`` run over ``y`` (N, p) [m/s^2 and m, static ride height off],
    each residual in units of its sensor's bias, low-passed, taken relative to its
    baseline and averaged over each of :data:`WINDOWS_S`: (windows, N, p); NaN until a
    window lies wholly after its residual's warm-up. [m/s^2 or m]"""
    fio, _, _ = design_for_outputs(vehicle, outputs)
    warmup = WARMUP_TIME_CONSTANTS / np.abs(np.array(fio.eigenvalues))
    x0, _ = start_from_data(fio, y, sample_rate, float(warmup.max()))
    r = residuals(fio, y, sample_rate, x0) / np.diag(fio.sensor_bias_dc_gain())
    sos = scipy.signal.butter(2, LOWPASS_HZ, fs=sample_rate, output="sos")
    low = scipy.signal.sosfilt(sos, r, axis=0)
    for k, w in enumerate(warmup):
        # Judged against the log's own baseline: in-spec static offsets (a MEMS body
        # sensor's zero-g offset, gravity read through a mount tilt) are no fault.
        first = int(round(w * sample_rate))
        low[:first, k] = np.nan
        baseline = low[first : first + int(round(BASELINE_S * sample_rate)), k]
        low[:, k] -= np.nanmean(baseline) if np.isfinite(baseline).any() else 0.0
    valid = np.isfinite(low)
    c = np.concatenate([np.zeros((1, len(outputs))), np.cumsum(np.where(valid, low, 0.0), axis=0)])
    v = np.concatenate([np.zeros((1, len(outputs)), dtype=int), np.cumsum(valid, axis=0)])
    out = np.full((len(WINDOWS_S), *low.shape), np.nan)
    for j, seconds in enumerate(WINDOWS_S):
        n = max(1, int(round(seconds * sample_rate)))
        if n > len(low):
            continue
        whole = (v[n:] - v[:-n]) == n  # no sample of the window within the warm-up
        out[j, n - 1 :] = np.where(whole, (c[n:] - c[:-n]) / n, np.nan)
    return out


def window_limits(key: str, outputs: tuple[str, ...], e: np.ndarray) -> np.ndarray:
    """Each window's limit (windows, N, p) from the excitation ``e`` (N, p):
    margin_W,k (a_W,k + b_W,k e_k(t)) with the calibrated margin [-], a [m/s^2 or m] and
    b [-]. [m/s^2 or m]"""
    cal = layout_limits()["limits"][key]
    m, a, b = (np.array([[cal[o][f"{w:g}"][x] for o in outputs] for w in WINDOWS_S]) for x in ("margin", "a", "b"))
    return (m * a)[:, None, :] + (m * b)[:, None, :] * e[None]


def level_test(
    vehicle: Vehicle, outputs: tuple[str, ...], y: np.ndarray, sample_rate: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The level test of a layout's own FIO on ``y`` (N, p): per sample and sensor the
    window nearest its limit (or furthest past it), as (judged, limit, flagged), each
    (N, p); flagged where any window's |mean| passes its limit. [m/s^2 or m, -]"""
    judged = judged_residuals(vehicle, outputs, y, sample_rate)
    return nearest_window(judged, window_limits(layout_key(outputs), outputs, excitation(outputs, y, sample_rate)))


def nearest_window(judged: np.ndarray, limit: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of each window's judged residual and limit (windows, N, p), per sample and sensor
    the window nearest its limit, as (judged, limit, flagged) (N, p). [m/s^2 or m, -]"""
    ratio = np.nan_to_num(np.abs(judged) / limit, nan=-1.0)
    pick = np.argmax(ratio, axis=0)[None]
    nearest = np.take_along_axis(judged, pick, axis=0)[0]
    return nearest, np.take_along_axis(limit, pick, axis=0)[0], np.take_along_axis(ratio, pick, axis=0)[0] > 1.0


def observe(series: dict[str, tuple[np.ndarray, np.ndarray]], vehicle: Vehicle, rule: IntervalRule) -> ObserverCheck:
    """The FIO of a corner's sensors and its level test.

    ``series`` maps each sensor to its conditioned (times [s], values [m/s^2 or m]); they
    are put on the grid of the first (in the order of :data:`~suspscan.datatypes.OUTPUTS`).
    The check's ``judged`` and ``limit`` are, at each sample, those of the window nearest
    its limit; its ``slopes`` and ``window_s`` are the shortest window's (margin x b, and 1 s).

    Raises
    ------
    DesignError
        Theorem 1 does not apply to this set of sensors.
    SuspscanError
        No level-test limit was calibrated for this set.
    """
    outputs = tuple(o for o in OUTPUTS if o in series)
    key = layout_key(outputs)
    calibrated = layout_limits()["limits"]
    if key not in calibrated:
        raise SuspscanError(f"no level-test limits were calibrated for a corner of {key}; see docs/site/layouts.md")
    t = series[outputs[0]][0]
    sample_rate = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    y = np.column_stack([_on_grid(t, *series[o]) for o in outputs])
    fio, _, fault = design_for_outputs(vehicle, outputs)
    ratio = performance_index(fio, fault, vehicle.band_hz).ratio_residual
    judged, limit, flagged = level_test(vehicle, outputs, y, sample_rate)
    shortest = f"{WINDOWS_S[0]:g}"
    slopes = tuple(float(calibrated[key][o][shortest]["margin"] * calibrated[key][o][shortest]["b"]) for o in outputs)
    intervals = {o: intervals_from_indicator(t, flagged[:, k], rule) for k, o in enumerate(outputs)}
    return ObserverCheck(outputs, t, judged, limit, slopes, WINDOWS_S[0], intervals, tuple(float(x) for x in ratio))


def _on_grid(t: np.ndarray, time_s: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` at ``t``, across its gaps (NaN) by a straight line; the same grid as is."""
    if len(time_s) == len(t) and np.array_equal(time_s, t) and np.all(np.isfinite(x)):
        return x
    ok = np.isfinite(x)
    if not ok.any():
        raise SuspscanError("a sensor's channel has no finite sample")
    return np.interp(t, time_s[ok], x[ok])


def observable(vehicle: Vehicle, outputs: tuple[str, ...]) -> str | None:
    """Why no FIO of ``outputs`` is run (None: it is): the paper's pair has its own FIO +
    SVM, and a set Theorem 1 does not apply to, or without calibrated limits, has none."""
    if set(outputs) == set(SENSORS):
        return "the two accelerometers have the paper's FIO + SVM"
    if len(outputs) == 1 and outputs[0] in SENSORS:
        return LONE_ACCELEROMETER
    if layout_key(outputs) not in layout_limits()["limits"]:
        return f"no level-test limits were calibrated for {layout_key(outputs)}"
    settings = observer_settings(vehicle)
    if settings != layout_limits()["observer"]:
        return f"the level test was calibrated for the observer settings {layout_limits()['observer']}, not {settings}"
    try:
        design_for_outputs(vehicle, outputs)
    except DesignError as err:
        return str(err)
    return None


FOUND_SHARE = 0.95
"""A bias counts as detected by the level test at the sizes the held-out benchmark found
it in at least this share of runs (issue 28's target). [-]"""


def limits_digest(limits: dict[str, Any]) -> str:
    """The sha256 of calibrated limits: ties a held-out measurement to the limits it measured."""
    return hashlib.sha256(json.dumps(limits, sort_keys=True).encode()).hexdigest()


def heldout() -> dict[str, Any] | None:
    """What ``benchmarks/layouts_heldout.py`` measured with the committed limits (the
    calibration file's ``heldout``), or None when it was measured with other limits or not at all."""
    doc = layout_limits()
    measured = doc.get("heldout")
    if not measured or measured.get("limits_sha256") != limits_digest(doc["limits"]):
        return None
    return measured


def smallest_found(key: str, sensor: str, within: str = "within_10_s") -> float | None:
    """The smallest held-out bias on ``sensor`` of layout ``key`` found in >= :data:`FOUND_SHARE`
    of runs over every held-out road (None: none tried, or not measured). [m/s^2 or m]"""
    measured = heldout()
    if measured is None:
        return None
    return measured["smallest_found_95"].get(key, {}).get(sensor, {}).get(within)


def _size(sensor: str, size: float | None) -> str:
    if size is None:
        return "none of the sizes tried"
    return f"{size * 1000:g} mm" if sensor == DEFLECTION else f"{size:g} m/s^2"


def table_note() -> str:
    """The words under the layout table, read from the held-out measurement of the
    committed limits (:func:`heldout`), not typed by hand."""
    head = (
        "Derived from each corner's sensors, Theorem 1 and the detectors' registry: a fault kind no detector names is "
        "not detected. 'observer' is the level test of a corner's own FIO, calibrated on simulated drives only and "
        "experimental; it is listed for a bias where a held-out bias was found in >= 95 % of runs within 30 s."
    )
    try:
        measured = heldout()
    except SuspscanError as err:  # a calibration for another test: refused when a layout is judged
        return f"{head} {err}."
    if measured is None:
        return head + " Its held-out detection was not measured with the committed limits."
    parts = []
    for key in measured["smallest_found_95"]:
        for sensor, within in measured["smallest_found_95"][key].items():
            if sensor in SENSORS and set(SENSORS) <= set(key.split("+")):
                continue  # the pair's accelerometers have the paper's FIO + SVM, not this test
            by_road = measured["smallest_found_95_by_road"][key][sensor]
            roads = ", ".join(f"{r} {_size(sensor, v)}" for r, v in by_road.items())
            # The roads are listed where they differ from the size found over all of them.
            same = all(v == within["within_10_s"] for v in by_road.values())
            alarms = measured["false_alarms"][key][sensor]
            parts.append(
                f"{key}: {sensor} from {_size(sensor, within['within_10_s'])} within 10 s "
                f"({_size(sensor, within['within_30_s'])} within 30 s"
                + ("" if same else f"; by road within 10 s: {roads}")
                + f"), {alarms} false alarm{'s' if alarms != 1 else ''}"
            )
    return (
        head
        + f" Held out ({measured['healthy_hours']:g} h healthy per layout; {measured['results']}), the smallest bias "
        + "of the sizes tried found in >= 95 % of runs over every road, and the false alarms in those hours: "
        + "; ".join(parts)
        + "."
    )


TABLE_NOTE = table_note()
"""The words under the layout table, in ``check``, the HTML and the PDF report."""

OBSERVER_KINDS = ("bias",)
"""What the level test of a corner's own FIO names: a step. A drift is flagged once it
passes a limit, but its detection was not measured, so the table does not claim it."""
PARITY_KINDS = ("bias", "gain", "inversion")
"""What the parity check of four body sensors finds: a bias by its level, a gain or an
inversion by its gain test (:mod:`suspscan.diagnosis.parity`)."""


@dataclass(frozen=True)
class Decision:
    """What a layout can decide about one fault kind on one sensor: the detectors that
    can find it (the verdict detectors by registry name, ``observer`` for the FIO of the
    corner's own outputs, ``parity`` for the parity check), and whether the finding names
    this sensor (isolated) or only says that one of several is faulty."""

    corner: str
    sensor: str
    kind: str
    detectors: tuple[str, ...]
    isolated: bool

    @property
    def detected(self) -> bool:
        return bool(self.detectors)

    def to_dict(self) -> dict[str, Any]:
        """The JSON row of the layout table."""
        return {
            "corner": self.corner,
            "sensor": self.sensor,
            "kind": self.kind,
            "detectors": list(self.detectors),
            "isolated": self.isolated,
        }


def sensor_detectors(car: Car, corner: str, sensor: str) -> dict[str, tuple[str, ...]]:
    """Each detector that judges ``sensor`` of ``corner`` in this layout, with the fault
    kinds it names: derived from the corner's sensors, Theorem 1 and the registries."""
    c = car.corners[corner]
    out: dict[str, tuple[str, ...]] = {}
    pair = set(SENSORS) <= set(c.sensors) and sensor in SENSORS
    commanded = bool(c.vehicle.channels.damper_command or c.vehicle.channels.damper_command_column)
    for name, d in VERDICT_DETECTORS.items():
        if d.needs_damper and not commanded:
            continue  # the damper-command gain test needs the command channel named in the config
        usable = pair if not d.alone else sensor != DEFLECTION or name in DEFLECTION_DETECTORS
        if usable:
            out[name] = tuple(k.name for k in d.kinds)
    if (not pair or sensor == DEFLECTION) and observable(c.vehicle, c.sensors) is None:
        # Listed only where the held-out benchmark found a bias of some size tried in
        # >= 95 % of runs: what the table calls detectable was measured so.
        key = layout_key(tuple(o for o in OUTPUTS if o in c.sensors))
        if smallest_found(key, sensor, "within_30_s") is not None:
            out["observer"] = OBSERVER_KINDS
    if sensor == "sprung" and len(body_corners(car)) == 4:
        out["parity"] = PARITY_KINDS
    return out


def body_corners(car: Car) -> tuple[str, ...]:
    """The corners with a body accelerometer, in the car's order."""
    return tuple(n for n, c in car.corners.items() if "sprung" in c.sensors)


def has_bias_estimate(car: Car, corner: str) -> bool:
    """Whether a corner's body sensor has an FIO bias estimate for the parity check's
    isolation: the paper's FIO of the pair (the level test of a corner's own FIO judges
    change from a baseline, not the absolute bias parity sees)."""
    return set(SENSORS) <= set(car.corners[corner].sensors)


def decisions(car: Car, kinds: tuple[str, ...]) -> list[Decision]:
    """The layout table: every sensor of ``car`` against every fault kind of ``kinds``
    (the fault library's).

    A detector on the sensor's own signal or residual isolates by construction (the
    FIO's fault transfer is diagonal, (13)); the damper-command gain test only where the
    config states that a channel carries gravity
    (:func:`~suspscan.diagnosis.damper_gain.named_sensors`). The parity check alone isolates a body
    sensor through the corners' FIO bias estimates (:func:`~suspscan.diagnosis.parity.isolate`):
    it names the sensor when its corner has an estimate, or when it is the only body
    corner without one.
    """
    without = [n for n in body_corners(car) if not has_bias_estimate(car, n)]
    rows = []
    for name, c in car.corners.items():
        for sensor in c.sensors:
            available = sensor_detectors(car, name, sensor)
            for kind in kinds:
                found = tuple(d for d, named in available.items() if kind in named)
                # The damper-command gain test gives the pair's ratio: it names one sensor only
                # by a gravity reading, which the config must state (auto may find none).
                pinned = any(g in ("+g", "-g") for g in (c.vehicle.sprung_gravity, c.vehicle.unsprung_gravity))
                own = [d for d in found if d != "parity" and (d != "damper_gain" or pinned)]
                isolated = bool(own) or ("parity" in found and (name not in without or len(without) == 1))
                rows.append(Decision(name, sensor, kind, found, isolated))
    return rows
