"""The whole car in one analysis: every corner's diagnosis, and the parity check of four
body sensors as a verdict detector of the car's own.

Each corner with both sensors is diagnosed as a quarter car of its axle
(:func:`suspscan.diagnosis.corner.diagnose`, one corner's observer, residuals, SVM and
integrity checks). A sensor whose corner lacks the other one has no observer: it gets
the integrity checks alone (:func:`check_alone`), which can find it faulty but never
call it ok. With four body sensors, the parity residual of :mod:`suspscan.diagnosis.parity` is
computed on their conditioned signals (on the first corner's grid); each flagged
interval is put on one sensor by the corners' FIO bias estimates 2 s into it (or at its
end, if shorter). The parity residual regressed on each body sensor's own signal
(:func:`~suspscan.diagnosis.parity.gain_fits`) finds a gain or an inversion and names
its sensor by itself: each such finding is one more parity interval, put on that sensor,
with its kind and estimated factor (:class:`~suspscan.diagnosis.types.ParityCheck`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.config.car import Car, Corner
from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import DEFLECTION, SENSORS, Recording
from suspscan.diagnosis.conditioning import condition, sibling_axes
from suspscan.diagnosis.corner import DEFAULT_RULE, bridge_s, diagnose, read_options, read_with_axes
from suspscan.diagnosis.evaluator import Evaluator, IntervalRule, intervals_from_indicator, load_model
from suspscan.diagnosis.layout import DEFLECTION_DETECTORS, about_static, observable, observe
from suspscan.diagnosis.parity import (
    GAIN_CONFIRM_S,
    GAIN_WINDOW_S,
    PARITY_LIMIT,
    GainFits,
    gain_fits,
    isolate,
    offset_limit,
    parity_baseline,
    parity_flags,
    parity_residual,
    parity_weights,
)
from suspscan.diagnosis.types import CarDiagnosis, Diagnosis, ParityCheck, SensorCheck
from suspscan.diagnosis.verdict import VERDICT_DETECTORS, prepare_verdict, verdict_context
from suspscan.errors import SuspscanError
from suspscan.formats import input_format
from suspscan.formats.ingest import default_channels

PARITY_BIAS = "bias"
"""The kind of a parity interval of the level test (:func:`~suspscan.diagnosis.parity.parity_flags`)."""
GAIN = "gain"
"""The kind of a gain finding: the sensor reads its acceleration times a factor other than 1."""
INVERSION = "inversion"
"""The kind of a gain finding whose factor is negative: the sensor's sign flipped."""

ISOLATION_AFTER_S = 2.0
"""How long into a parity interval the FIO estimates are read: the body residual settles
with lambda_1 = -1 /s, to 86 % in 2 s. [s]"""


def gain_findings(fits: GainFits, rule: IntervalRule) -> list[tuple[tuple[float, float], int, str, float]]:
    """The gain test's findings: ((start, end) [s], sensor index, kind, factor [-]) of each
    run of flagged windows lasting ``GAIN_CONFIRM_S``, merged by ``rule``'s hold. The
    sensor is the one most windows of the run name; its factor is fitted over those
    windows as one (the sums of p a_i and a_i^2 added up)."""
    runs = intervals_from_indicator(fits.time_s, fits.flagged, replace(rule, min_duration_s=GAIN_CONFIRM_S))
    out = []
    for a, b in runs:
        inside = fits.flagged & (fits.time_s >= a) & (fits.time_s <= b)
        sensor = int(np.bincount(fits.best[inside], minlength=4).argmax())
        mine = inside & (fits.best == sensor)
        c = fits.sxy[mine, sensor].sum() / fits.sxx[mine, sensor].sum()
        factor = float(1.0 / (1.0 - c / fits.weights[sensor]))
        out.append(((a, b), sensor, INVERSION if factor < 0 else GAIN, factor))
    return out


def one_corner(car: Car, name: str, d: Diagnosis) -> CarDiagnosis:
    """The analysis of one corner of ``car`` (a rig's only corner, or ``--corner``) as a
    car of that corner: the reports' case n = 1."""
    return CarDiagnosis(replace(car, corners={name: car.corners[name]}), {name: d}, None, {})


def diagnose_car(
    path: str | Path,
    car: Car,
    evaluator: Evaluator | None = None,
    progress: Callable[[float], None] | None = None,
    rule: IntervalRule = DEFAULT_RULE,
    channels: dict[str, str] | None = None,
    **options: Any,
) -> CarDiagnosis:
    """Diagnose every corner of ``car`` in one log, then run the parity check.

    A rig, or one corner of a car, is the car of that one corner: the same path.
    ``channels`` (``{"sprung": selector, ...}``) name a one-corner car's channels over its
    config's. ``options`` go to :func:`~suspscan.diagnosis.corner.diagnose` for every
    corner (time, gravity, units, dbc, ...). The log is read once, with every corner's
    channels. A sensor whose corner lacks the other one gets :func:`check_alone`, and a
    body sensor among them takes part in the parity check.
    """
    evaluator = evaluator or load_model()
    if channels and len(car.corners) > 1:
        raise SuspscanError(f"{car.path}: channels name one corner's; this car has {len(car.corners)}")
    named = channels or {}
    both = [n for n, c in car.corners.items() if set(SENSORS) <= set(c.sensors)]
    # One pass over the log for every corner's channels; a corner whose channels it
    # lacks reads (and detects) its own, and says what is missing.
    first = next(iter(car.corners.values())).vehicle
    reading = read_options(Path(path), first, options.get("time", "auto"), options.get("time_unit"), options.get("dbc"))
    fmt = input_format(Path(path))

    def selector(corner: Corner, sensor: str) -> str:
        return named.get(sensor) or default_channels(corner.vehicle, fmt)[sensor]

    selectors = [selector(c, sensor) for c in car.corners.values() for sensor in c.sensors]
    started = time.perf_counter()
    try:
        recording = read_with_axes(Path(path), selectors, progress, reading)
    except SuspscanError:
        recording = None
    read_s, shared = time.perf_counter() - started, recording is not None
    corners = {}
    for name in both:
        # A corner read alone (the one of a rig) reports its own read's progress when
        # the pass above could not read its channels.
        own = progress if recording is None and len(car.corners) == 1 else None
        with _named_errors(car, name):
            corners[name] = diagnose(
                path, car.corners[name].vehicle, evaluator, named.get("sprung"), named.get("unsprung"),
                rule=rule, progress=own, recording=recording, **options,
            )  # fmt: skip
    alone = {}
    for name, corner in car.corners.items():
        # The sensors outside a corner's accelerometer pair: a lone accelerometer, a ride height.
        others = [s for s in corner.sensors if name not in both or s not in SENSORS]
        if not others:
            continue
        if recording is None:
            recording = read_with_axes(Path(path), selectors, None, reading)  # says which channel is missing
        with _named_errors(car, name):
            checks = {s: check_alone(recording, selector(corner, s), name, s, corner.vehicle, rule) for s in others}
            alone |= {f"{name}.{s}": c for s, c in _observed(corner, checks, corners.get(name), rule).items()}
    if shared and both and options.get("timings") is not None:
        options["timings"]["ingest"] += read_s  # the corners' one read of the log is part of the ingest
    parity = None
    body = tuple(n for n, c in car.corners.items() if "sprung" in c.sensors)
    if len(body) == 4:
        parity = _parity(car, corners, alone, body, rule)
    if recording is not None:
        # What the car's diagnosis keeps of the log: the sensors' channels, not an Imu's
        # other axes (read for its mount tilt).
        kept = {s: recording.channels[s] for s in selectors if s in recording.channels}
        recording = replace(recording, channels=kept)
    return CarDiagnosis(car, corners, parity, alone, recording)


@contextmanager
def _named_errors(car: Car, name: str) -> Iterator[None]:
    """A corner's errors, named by the corner where the car has several."""
    try:
        yield
    except SuspscanError as err:
        if len(car.corners) == 1:
            raise
        raise SuspscanError(f"corner {name}: {err}") from err


def check_alone(
    recording: Recording, selector: str, corner: str, sensor: str, vehicle: Vehicle, rule: IntervalRule = DEFAULT_RULE
) -> SensorCheck:
    """The integrity checks of one sensor on its own channel: the verdict detectors that
    work alone (:func:`~suspscan.diagnosis.verdict.alone_detectors`: flat line, beyond
    full scale, rate of change, noise, spikes and dropouts), with the corner's settings
    of this sensor (range, gravity, noise limit). A ride-height channel gets those of
    :data:`~suspscan.diagnosis.layout.DEFLECTION_DETECTORS`, on its reading about the
    static ride height (:func:`~suspscan.diagnosis.layout.about_static`)."""
    ride_height = sensor == DEFLECTION
    k = 0 if ride_height else SENSORS.index(sensor)
    channel = recording.channels[selector]
    if ride_height:
        channel = about_static(channel)
    full_scale = getattr(vehicle, f"{sensor}_range")
    gravity = "none" if ride_height else getattr(vehicle, f"{sensor}_gravity")
    # condition() and the detectors take a corner's two channels: the one channel goes
    # in as both, read with this sensor's own settings, and its own column k is kept.
    # An Imu's x and y, read beside its z, check the axis against gravity as a corner's do.
    xy = sibling_axes(recording.channels[selector])
    axes = None
    if xy and all(a in recording.channels for a in xy):
        pair = (recording.channels[xy[0]], recording.channels[xy[1]])
        axes = {s: pair for s in SENSORS}
    signals = condition(
        channel,
        channel,
        recording.first_ns,
        gravity=(gravity, gravity),
        # A ride height is in m already; no acceleration unit applies to it.
        units=("m/s^2", "m/s^2") if ride_height else ("auto", "auto"),
        ranges=(full_scale, full_scale),
        bridge_s=bridge_s(vehicle),
        axes=axes,
    )
    limit = np.inf if ride_height else getattr(vehicle, f"{sensor}_noise_limit")
    context = verdict_context(
        signals, (full_scale, full_scale), (limit, limit), vehicle.natural_frequencies_hz()[1], rule, alone=True
    )
    checks = prepare_verdict(context)  # no residuals: the detectors that work alone
    names = [n for n in checks.prepared if not ride_height or n in DEFLECTION_DETECTORS]
    intervals = {name: VERDICT_DETECTORS[name].detect(checks, k) for name in names}
    other = SENSORS[1 - k]
    notes = [w for n in names if (note := VERDICT_DETECTORS[n].notes) for w in note(checks.prepared[n], context)]
    warnings = [w for w in [*signals.warnings, *notes] if not w.startswith(f"{other}:")]
    if ride_height:
        warnings = [f"{DEFLECTION}:{w.removeprefix('sprung:')}".replace("m/s^2", "m") for w in warnings]
    return SensorCheck(
        corner, sensor, selector, signals.time_s, signals.accel[:, k], signals.sample_rate, intervals, warnings
    )


def _observed(
    corner: Corner, checks: dict[str, SensorCheck], d: Diagnosis | None, rule: IntervalRule
) -> dict[str, SensorCheck]:
    """The sensors checked alone of one corner, with the FIO of the corner's own outputs
    (:func:`~suspscan.diagnosis.layout.observe`) where one applies; with both
    accelerometers (``d``, their diagnosis) it confirms them through the third sensor."""
    if observable(corner.vehicle, corner.sensors) is not None:
        return checks
    series = {s: (c.time_s, c.accel) for s, c in checks.items()}
    if d is not None:
        series |= {s: (d.signals.time_s, d.signals.accel[:, k]) for k, s in enumerate(SENSORS)}
    found = observe(series, corner.vehicle, rule)
    return {s: replace(c, observer=found) for s, c in checks.items()}


def _parity(
    car: Car,
    corners: dict[str, Diagnosis],
    alone: dict[str, SensorCheck],
    names: tuple[str, ...],
    rule: IntervalRule,
) -> ParityCheck:
    grid = corners[names[0]].signals if names[0] in corners else alone[f"{names[0]}.sprung"]
    t, rate = grid.time_s, grid.sample_rate

    def on_grid(time_s: np.ndarray, x: np.ndarray) -> np.ndarray:
        # The corners of one log usually share the grid: no interpolation then.
        return x if len(time_s) == len(t) and np.array_equal(time_s, t) else np.interp(t, time_s, x)

    body, estimates = [], []  # estimates: each corner's FIO body bias estimate, None without an FIO
    for n in names:
        if n in corners:
            s = corners[n].signals
            body.append(on_grid(s.time_s, s.accel[:, 0]))
            estimates.append(on_grid(s.time_s, corners[n].scaled_lowpassed[:, 0]))
        else:
            check = alone[f"{n}.sprung"]
            body.append(on_grid(check.time_s, check.accel))
            estimates.append(None)
    weights = parity_weights(car.body_geometry())
    level = parity_residual(np.column_stack(body), weights, rate)
    fits = gain_fits(t, np.column_stack(body), weights, rate)
    baseline = parity_baseline(level, rate)
    spans = intervals_from_indicator(t, parity_flags(level, rate, weights, baseline), rule)
    # The FIO estimates carry the in-spec offsets as the level does: a change of the
    # level is put on a sensor by the changes of the estimates from their own baselines.
    bases = [None if e is None else parity_baseline(np.nan_to_num(e), rate) for e in estimates]
    isolated = []
    for a, b in spans:
        k = min(int(np.searchsorted(t, min(a + ISOLATION_AFTER_S, b))), len(t) - 1)
        change = bool(abs(level[k] - baseline[k]) > PARITY_LIMIT)
        at = [
            np.nan if e is None else np.nan_to_num(e[k]) - (base[k] if change else 0.0)  # NaN: see isolate
            for e, base in zip(estimates, bases, strict=True)
        ]
        found = np.nan_to_num(level[k] - (baseline[k] if change else 0.0))  # k in a gap: no level
        isolated.append(names[isolate(float(found), np.array(at), weights)[0]])
    # Every interval in the order of its start. A gain leaves p = c_i a_i, whose 0.5 s
    # mean the level test flags too, and the FIO estimates, which a gain does not
    # settle, may put that on any sensor: a level interval that meets a gain finding
    # (or the window before it, which the finding's first fit looked at) is that finding's.
    gains = [(span, names[i], kind, factor) for span, i, kind, factor in gain_findings(fits, rule)]
    rows = []
    for (a, b), c in zip(spans, isolated, strict=True):
        same = next((g for g in gains if a <= g[0][1] and b >= g[0][0] - GAIN_WINDOW_S), None)
        rows.append(((a, b), c, PARITY_BIAS, None) if same is None else ((a, b), *same[1:]))
    rows += gains
    rows.sort(key=lambda r: r[0])
    return ParityCheck(
        names, weights, t, level, [r[0] for r in rows], [r[1] for r in rows], baseline, offset_limit(weights),
        [r[2] for r in rows], [r[3] for r in rows], fits,
    )  # fmt: skip
