"""Simulated logs and fault injection: a simulated drive, or an existing log, with faults
added, written by the formats' writers with one labels document beside it.

simulate (a rig or a car) -> faults -> latency -> log writers (:func:`simulate_log`);
log -> faults -> log (:func:`inject`).

The ``latency`` effect (:mod:`suspscan.simulation.effects`) acts here, where the log is
written: a message log (MCAP, ROS bags) gets each channel's receive times as its log
times, the header stamps keeping the sample times, and loses the lost messages; a log
of rows or frames (CSV, MDF, CAN) is written at the rows' log times without the lost
rows. The labels file keeps the true times.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.config.car import Car, rig_car
from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import DAMPER_COMMAND, DEFLECTION, OUTPUTS, SensorLog
from suspscan.diagnosis.conditioning import gravity_reading
from suspscan.errors import SuspscanError
from suspscan.formats import LogFormat, labels_path, output_format, read_labels, read_targets, rewrite_log, write_log
from suspscan.formats.ingest import command_channel, default_channels, vehicle_dbc
from suspscan.simulation.effects import Effect, Effects, effect_rng, latency_meta, parse_effects, receive_times
from suspscan.simulation.effects import sensor_models as effect_sensors
from suspscan.simulation.faults import (
    DEFLECTION_ZERO,
    GRAVITY_FREE_ZERO,
    SENSORS,
    Fault,
    check_fault_times,
    fault_intervals,
    fault_signal,
    label_events,
    parse_corner_fault,
    parse_fault,
)
from suspscan.simulation.full_car import simulate_car
from suspscan.simulation.quarter_car import Simulation, simulate
from suspscan.simulation.roads import Road
from suspscan.simulation.sensors import RideHeightSensor, SensorModel, default_height_sensor, default_sensors


def _labels_doc(
    channels: dict[str, str],
    start_ns: int,
    duration: float,
    faults: list[Fault],
    meta: dict,
    sensors: Sequence[str] = SENSORS,
) -> dict:
    # The intervals of each sensor logged: a ride-height sensor's too where one is. The
    # label topic and columns in the log itself stay the two accelerometers' (their
    # layout is [sprung, unsprung]); a ride height's ground truth is here only.
    intervals = fault_intervals(faults, sensors)
    return {
        "schema": "suspscan.labels/1",
        "channels": channels,
        "start_ns": int(start_ns),
        "duration_s": float(duration),
        "faults": [f.to_dict() for f in faults],
        "intervals": {s: [[a, b] for a, b in spans] for s, spans in intervals.items()},
        "meta": meta,
    }


def faulty_measurements(
    sim: Simulation, sensors: tuple[SensorModel, SensorModel], faults: list[Fault], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The sensor outputs of a simulated run with faults, and the ground truth (N, 2).

    Faults act on the sensing element, before the converter saturates and quantises.
    """
    accel = np.empty_like(sim.analog)
    truth = np.empty(sim.analog.shape, dtype=bool)
    for col, (sensor, model) in enumerate(zip(SENSORS, sensors, strict=True)):
        mine = [f for f in faults if f.sensor == sensor]
        zero = 0.0 if model.gravity else GRAVITY_FREE_ZERO
        faulty, truth[:, col] = fault_signal(sim.analog[:, col], sim.time_s, mine, rng, zero=zero)
        accel[:, col] = model.digitize(faulty)
    return accel, truth


def faulty_deflection(
    sim: Simulation, sensor: RideHeightSensor, faults: list[Fault], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """The ride-height channel of a simulated run with the ``deflection`` faults among
    ``faults`` [m], and its ground truth (N,).

    The sensor's noise and the faults act on its analog signal (static reading plus the
    run's deflection), before the converter saturates and quantises; a lost signal reads
    :data:`~suspscan.simulation.faults.DEFLECTION_ZERO`.
    """
    if sim.deflection is None:
        raise SuspscanError("simulate: the run keeps no suspension deflection for a ride-height channel")
    mine = [f for f in faults if f.sensor == DEFLECTION]
    analog = sensor.analog(sim.deflection, rng)
    faulty, truth = fault_signal(analog, sim.time_s, mine, rng, zero=DEFLECTION_ZERO)
    return sensor.digitize(faulty), truth


def check_fitted(faults: list[Fault], logged: Sequence[str], where: str) -> None:
    """Refuse a fault on a sensor that the vehicle (``where``: its name) does not fit."""
    for f in faults:
        if f.sensor not in logged:
            raise SuspscanError(
                f"fault {f.spec!r}: {where} fits no {f.sensor} sensor; add it to [sensors] fitted in the config"
            )


def parse_faults(specs: Sequence[str | Fault | tuple[str, Fault]], car: Car) -> list[Any]:
    """Fault specs of a simulation, parsed: ``SENSOR:KIND...`` on a rig (a car of one
    corner), ``CORNER.SENSOR:KIND...`` on a car of several; parsed ones are kept."""
    several = len(car.corners) > 1
    return [
        (parse_corner_fault(f, tuple(car.corners)) if several else parse_fault(f)) if isinstance(f, str) else f
        for f in specs
    ]


def parse_tilt(text: str) -> tuple[float, float]:
    """``BODY,WHEEL``: the mount pitch tilts of the body and wheel sensors, each within
    +-10 [deg], e.g. ``0.7,0``."""
    try:
        tilt = tuple(float(x) for x in text.split(","))
    except ValueError:
        tilt = ()
    if len(tilt) != 2 or not all(abs(x) <= 10 for x in tilt):
        raise SuspscanError(f"--tilt: expected BODY,WHEEL in degrees within +-10, e.g. 0.7,0; found {text!r}")
    return tilt[0], tilt[1]


def simulate_log(
    vehicle: Vehicle | Car,
    road: Road,
    out: Path,
    duration: float,
    rate: float,
    controller: str = "skyhook",
    faults: list[Fault] | list[tuple[str, Fault]] | None = None,
    seed: int = 0,
    fmt: str | None = None,
    gravity: bool = False,
    progress: Callable[[float], None] | None = None,
    writer_options: dict[str, Any] | None = None,
    tilt_deg: tuple[float, float] = (0.0, 0.0),
    dbc: list[Path] | None = None,
    effects: Effects | Sequence[str | Effect] = (),
    **options: Any,
) -> dict[str, Any]:
    """Simulate a drive of a rig or a car, add faults, and write the log with its labels.

    A rig (a :class:`Vehicle`, or a car of one corner) runs on the bilinear quarter car; a
    car of several corners on the full car, its log holding every corner's two channels
    named by each corner's config channels. A corner that fits a ride-height sensor
    (``[sensors] fitted``) gets its deflection channel too [m]
    (:func:`~suspscan.simulation.sensors.default_height_sensor`), in every format but
    protobuf MCAP (a CAN log's in a message of its own, ``SUSP_HEIGHT.RideHeight`` of
    suspscan's DBC). A rig whose config names a damper command channel gets it too, in
    the formats of :data:`~suspscan.formats.ingest.COMMAND_FORMATS`: the controller's
    command c_u before the actuator lag, in the unit of the config's ``[damper]``
    section (:meth:`~suspscan.config.vehicle.DamperCommand.command_of`).

    Parameters
    ----------
    vehicle : Vehicle or Car
        What is simulated.
    road : Road
        The road profile and drive events.
    out : Path
        The log to write; its format from ``fmt`` or the suffix.
    duration, rate : float
        Length of the run [s] and output sampling rate [Hz].
    controller : str
        Damper controller (skyhook, groundhook, passive, random).
    faults : list
        Sensor faults: :class:`Fault` (on a rig) or (corner, fault) pairs; times in [s].
    gravity : bool
        The sensors report gravity (+g at rest); a rig only.
    tilt_deg : (float, float)
        Mount pitch tilt of the body and wheel sensors [deg]; a rig only.
    dbc : list of Path
        DBC that packs a CAN log (default: the vehicle's, else suspscan's own); a rig only.
    effects : Effects or sequence of str
        Named effects of a real car, ``NAME[:SIZE]`` or ``all``
        (:mod:`suspscan.simulation.effects`); recorded with what they drew under the
        labels' ``meta.effects``.
    options
        To :func:`~suspscan.simulation.quarter_car.simulate` or
        :func:`~suspscan.simulation.full_car.simulate_car` (damper, actuator_bandwidth_hz;
        sprung_mass_scale for a rig); ``writer_options`` go to the log writer.

    Returns
    -------
    dict
        The labels document (``suspscan.labels/1``) with the log's name and format; a
        car's has the channels, faults and intervals of each corner under ``corners``.
    """
    car = rig_car(vehicle) if isinstance(vehicle, Vehicle) else vehicle
    options["effects"] = parse_effects(effects)
    pairs = [f if isinstance(f, tuple) else (next(iter(car.corners)), f) for f in faults or []]
    if len(car.corners) == 1:
        rig = next(iter(car.corners.values())).vehicle
        mine = [f for _, f in pairs]
        return _simulate_rig(
            rig, road, Path(out), duration, rate, controller, mine, seed, fmt, gravity, progress,
            writer_options, tilt_deg, dbc, options,
        )  # fmt: skip
    rig_only = options.get("tire_stiffness_scale", 1.0) != 1.0 or options.get("damper_relaxation_s", 0.0) != 0.0
    if gravity or options.get("sprung_mass_scale", 1.0) != 1.0 or tuple(tilt_deg) != (0.0, 0.0) or dbc or rig_only:
        raise SuspscanError(
            "simulate: --gravity, --load, --tire-scale, --damper-relaxation, --tilt and --dbc apply to one corner, "
            "not a car"
        )
    if any(not isinstance(f, tuple) for f in faults or []) or any(c not in car.corners for c, _ in pairs):
        raise SuspscanError(f"simulate: on a car, each fault names its corner ({', '.join(car.corners)})")
    # At their defaults: the full car's own masses, tyres and dampers.
    options = {
        k: v
        for k, v in options.items()
        if k not in ("sprung_mass_scale", "tire_stiffness_scale", "damper_relaxation_s")
    }
    return _simulate_car(
        car, road, Path(out), duration, rate, controller, pairs, seed, fmt, progress, writer_options, options
    )


def _simulate_rig(
    vehicle: Vehicle,
    road: Road,
    out: Path,
    duration: float,
    rate: float,
    controller: str,
    faults: list[Fault],
    seed: int,
    fmt: str | None,
    gravity: bool,
    progress: Callable[[float], None] | None,
    writer_options: dict[str, Any] | None,
    tilt_deg: tuple[float, float],
    dbc: list[Path] | None,
    options: dict[str, Any],
) -> dict[str, Any]:
    """:func:`simulate_log` of one corner on the quarter car."""
    check_fault_times(faults, duration)
    spec = output_format(out, fmt)
    channels = default_channels(vehicle, spec)
    check_fitted(faults, tuple(channels), vehicle.name)
    body, wheel = default_sensors(vehicle, gravity)
    sensors = effect_sensors(
        options["effects"], (replace(body, tilt_deg=tilt_deg[0]), replace(wheel, tilt_deg=tilt_deg[1]))
    )
    sim = simulate(vehicle, road, duration, rate, controller, sensors=sensors, seed=seed, progress=progress, **options)
    accel, truth = faulty_measurements(sim, sensors, faults, np.random.default_rng([seed, 1]))
    log = SensorLog(sim.time_s, accel, truth, sim.meta)
    if DEFLECTION in channels:
        # Its own generator, so that the accelerometers' noise and faults stay those of a run without one.
        height = default_height_sensor(vehicle)
        deflection, deflection_truth = faulty_deflection(sim, height, faults, np.random.default_rng([seed, 2]))
        meta = {**sim.meta, "sensors": {**sim.meta["sensors"], DEFLECTION: height.__dict__}}
        log = replace(log, meta=meta, deflection=deflection, deflection_truth=deflection_truth)
    sensors_logged = tuple(channels)
    command = command_channel(vehicle, spec)
    if command is not None and sim.command is not None:
        # The controller's command before the actuator lag, in the config's unit: what
        # a damper's electronics log. Last of the channels, so that the others' latency
        # draws stay those of a log without it.
        channels[DAMPER_COMMAND] = command
        log = replace(log, command=vehicle.damper.command_of(sim.command, vehicle.control_damping))
    log = _latency(log, channels, spec, options["effects"], seed)
    doc = _labels_doc(channels, log.start_ns, len(sim.time_s) / rate, faults, log.meta, sensors_logged)
    events = label_events(log.start_ns, fault_intervals(faults))
    if spec.signals:
        writer_options = {"dbc": dbc or vehicle_dbc(vehicle), **(writer_options or {})}
    write_log(out, log, channels, events, doc, spec.name, **(writer_options or {}))
    return {**doc, "log": out.name, "format": spec.name}


def _simulate_car(
    car: Car,
    road: Road,
    out: Path,
    duration: float,
    rate: float,
    controller: str,
    faults: list[tuple[str, Fault]],
    seed: int,
    fmt: str | None,
    progress: Callable[[float], None] | None,
    writer_options: dict[str, Any] | None,
    options: dict[str, Any],
) -> dict[str, Any]:
    """:func:`simulate_log` of a car of several corners on the full car."""
    spec = output_format(out, fmt)
    # The CAN writers pack one DBC message set and the MDF writer one channel group of
    # a corner's two channels: neither holds several corners' channels.
    if spec.selector_kind not in ("topic", "column"):
        raise SuspscanError(f"--out {out}: a four-corner log is written as csv, mcap or a ROS bag, not {spec.name}")
    sim = simulate_car(car, road, duration, rate, controller, seed=seed, progress=progress, **options)
    columns, heights, channels, corners = [], [], {}, {}
    for k, (name, corner) in enumerate(car.corners.items()):
        mine = [f for c, f in faults if c == name]
        check_fault_times(mine, duration)
        chosen = default_channels(corner.vehicle, spec)
        check_fitted(mine, tuple(chosen), f"corner {name}")
        models = effect_sensors(options["effects"], default_sensors(corner.vehicle))
        accel, _ = faulty_measurements(sim.corner(name), models, mine, np.random.default_rng([seed, 1, k]))
        for col, sensor in enumerate(SENSORS):
            channels[f"{name}.{sensor}"] = chosen[sensor]
            columns.append(accel[:, col])
        if DEFLECTION in chosen:  # the corner's ride height, after its accelerometers
            channels[f"{name}.{DEFLECTION}"] = chosen[DEFLECTION]
            height = default_height_sensor(corner.vehicle)
            heights.append(faulty_deflection(sim.corner(name), height, mine, np.random.default_rng([seed, 2, k]))[0])
        intervals = fault_intervals(mine, tuple(chosen))
        corners[name] = {
            "channels": chosen,
            "faults": [f.to_dict() for f in mine],
            "intervals": {s: [[a, b] for a, b in spans] for s, spans in intervals.items()},
        }
    if len(set(channels.values())) < len(channels):
        raise SuspscanError(f"{car.path}: two corners name the same channel; give [channels] a {{corner}} pattern")
    log = SensorLog(
        sim.time_s, np.column_stack(columns), None, sim.meta, deflection=np.column_stack(heights) if heights else None
    )
    log = _latency(log, channels, spec, options["effects"], seed)
    doc = _labels_doc({}, log.start_ns, duration, [], log.meta) | {"corners": corners}
    write_log(out, log, channels, [], doc, spec.name, **(writer_options or {}))
    return {**doc, "log": out.name, "format": spec.name}


def _latency(log: SensorLog, channels: dict[str, str], spec: LogFormat, effects: Effects, seed: int) -> SensorLog:
    """``log`` as the logger receives it with the latency effect: a message log's
    channels each with their receive times (:attr:`SensorLog.receive_ns`); a log of rows
    or frames (CSV, MDF, CAN: no header stamp) at its rows' receive times, the lost rows
    left out. Unchanged without the effect."""
    if "latency" not in effects:
        return log
    mean_ms = effects.size("latency")
    stamps = log.stamps_ns
    if spec.selector_kind == "topic":
        times = {
            key: receive_times(stamps, mean_ms, effect_rng(seed, "latency", k), log.start_ns)
            for k, key in enumerate(channels)
        }
        changed = replace(log, receive_ns=times)
    else:
        row = receive_times(stamps, mean_ms, effect_rng(seed, "latency", 0), log.start_ns)
        kept = row >= 0
        times = dict.fromkeys(channels, row)

        def rows(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[kept]

        changed = replace(
            log,
            time_s=(row[kept] - log.start_ns) / 1e9,
            accel=log.accel[kept],
            truth=rows(log.truth),
            deflection=rows(log.deflection),
            deflection_truth=rows(log.deflection_truth),
            command=rows(log.command),
        )
    meta = dict(log.meta)
    effects_meta = dict(meta.get("effects", {}))
    effects_meta["latency"] = {**effects_meta.get("latency", {}), **latency_meta(mean_ms, times)}
    return replace(changed, meta={**meta, "effects": effects_meta})


def written(doc: dict[str, Any], out: Path, rate: float) -> list[str]:
    """What a simulation wrote, in one line (and where its labels are), from its labels
    document ``doc`` and its output rate [Hz]."""
    if "corners" in doc:  # a car: every corner's faults, named by corner
        specs = ", ".join(f"{c}.{f['spec']}" for c, d in doc["corners"].items() for f in d["faults"])
        return [
            f"wrote {out} ({doc['format']}, {len(doc['corners'])} corners, {doc['duration_s']:g} s at {rate:g} Hz, "
            f"{specs or 'no faults'}{_effect_words(doc)})"
        ]
    specs = ", ".join(f["spec"] for f in doc["faults"]) or "no faults"
    return [
        f"wrote {out} ({doc['format']}, {doc['duration_s']:.1f} s at {rate:g} Hz, {specs}{_effect_words(doc)})",
        f"labels in {labels_path(out)}",
    ]


def _effect_words(doc: dict[str, Any]) -> str:
    """``; effects: texture:20, ...`` from a labels document, with those left out; or nothing."""
    effects = doc.get("meta", {}).get("effects")
    if not effects:
        return ""
    used = [f"{name}:{values['size']:g}" for name, values in effects.items() if name != "skipped"]
    skipped = list(effects.get("skipped", {}))
    return (
        "; effects: " + (", ".join(used) or "none") + (f" (not on this road: {', '.join(skipped)})" if skipped else "")
    )


def inject(
    src: Path,
    dest: Path,
    faults: list[Fault],
    channels: dict[str, str],
    ranges: tuple[float, float] | None = None,
    seed: int = 0,
    dbc: list[Path] | None = None,
) -> dict[str, Any]:
    """Add faults to an existing log, writing a new log in the same format (a CAN
    log's signals through ``dbc``).

    The fields named by ``channels`` get the faults (the ride-height one, read only when
    a ``deflection`` fault is given, with no gravity reading: it reads 0 when lost); the
    fault-label topic (or columns) carries old and new labels; every other message is
    kept byte for byte. Fault times are seconds from the log's first message. Returns
    the labels document.
    """
    # A ride-height channel is read (and must be in the log) only when a fault is on it.
    targets = [*SENSORS, *([DEFLECTION] if any(f.sensor == DEFLECTION for f in faults) else [])]
    if DEFLECTION in targets and DEFLECTION not in channels:
        raise SuspscanError(f"{src}: a deflection fault needs the log's ride-height channel; name it in the config")
    fmt, found = read_targets(Path(src), {s: channels[s] for s in targets}, dbc)
    ends = [t[-1] for t, _ in found.series.values() if len(t)]
    check_fault_times(faults, (max(ends) - found.first_ns) / 1e9 if ends else 0.0)
    rng = np.random.default_rng(seed)
    replacements = {}
    for col, sensor in enumerate(targets):
        times, values = found.series[sensor]
        if len(times) == 0:
            raise SuspscanError(f"{src}: no messages on {channels[sensor]} for the {sensor} sensor; check --{sensor}")
        mine = [f for f in faults if f.sensor == sensor]
        t = (times - found.first_ns) / 1e9
        if sensor == DEFLECTION:  # a ride height has no gravity reading; its range is not an accelerometer's
            zero, full_scale = DEFLECTION_ZERO, None
        else:
            zero = 0.0 if gravity_reading(t, values)[0] != "none" else GRAVITY_FREE_ZERO
            full_scale = None if ranges is None else ranges[col]
        replacements[sensor], _ = fault_signal(values, t, mine, rng, full_scale, zero)
    previous = read_labels(Path(src))
    old = [Fault(**{k: v for k, v in f.items() if k != "spec"}) for f in previous["faults"]] if previous else []
    all_faults = old + list(faults)
    duration = max(float((t[-1] - found.first_ns) / 1e9) for t, _ in found.series.values())
    meta = {"injected_from": Path(src).name, "seed": seed, "source": previous["meta"] if previous else None}
    doc = _labels_doc(channels, found.first_ns, duration, all_faults, meta, [s for s in OUTPUTS if s in channels])
    events = label_events(found.first_ns, fault_intervals(all_faults))
    rewrite_log(Path(src), Path(dest), fmt, found, replacements, events, doc, dbc)
    return {**doc, "log": Path(dest).name, "format": fmt.name}
