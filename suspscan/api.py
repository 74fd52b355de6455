"""The library entry points, one per job: what each ``suspscan`` command does, callable
from Python and used by the CLI and by :mod:`suspscan.batch` alike.

A vehicle is a built-in name, the path of a config, a :class:`~suspscan.config.vehicle.Vehicle`
or a :class:`~suspscan.config.car.Car`; a one-corner vehicle is the car of its one corner
``rig``, so that every job has one path for a rig and a car. Each entry point raises
:class:`~suspscan.errors.SuspscanError` for what the user can correct.

>>> import suspscan
>>> cd = suspscan.analyze("fixtures/fig07_sine_bias.mcap", "genesis_coupe")  # doctest: +SKIP
>>> cd.status("rig", "sprung")  # doctest: +SKIP
'fault'
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from threadpoolctl import threadpool_limits

from suspscan.config.car import Car, load_car, rig_car
from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import Recording, Topic
from suspscan.diagnosis.car import diagnose_car, one_corner
from suspscan.diagnosis.evaluator import Evaluator, load_model
from suspscan.diagnosis.layout import decisions
from suspscan.diagnosis.streamed_corner import diagnose_streamed
from suspscan.diagnosis.streaming import NotStreamableError
from suspscan.diagnosis.types import CarDiagnosis
from suspscan.errors import SuspscanError
from suspscan.evaluation.scores import Evaluation, evaluate_logs
from suspscan.evaluation.training import train as run_training
from suspscan.formats import input_format, mcaplog, read_labels
from suspscan.formats.ingest import default_channels, read_log, resolves, vehicle_channels, vehicle_dbc
from suspscan.model.check import CarCheck, EigenvalueDesign, check_car, design_eigenvalues
from suspscan.report.common import PAPER
from suspscan.report.export import export_mcap
from suspscan.report.write import write_design, write_reports, write_training
from suspscan.simulation.effects import Effect, Effects, parse_effects
from suspscan.simulation.faults import FAULTS, Fault, parse_fault
from suspscan.simulation.logs import inject as inject_faults
from suspscan.simulation.logs import parse_faults, parse_tilt, simulate_log
from suspscan.simulation.roads import Road, parse_road

VehicleSpec = str | Path | Vehicle | Car
"""A built-in name, a config path, a one-corner vehicle or a car."""
Progress = Callable[[float], None]
"""Called with the fraction done, 0 to 1."""
ONE_CORNER_CHANNELS = (
    "--sprung, --unsprung and --export name one corner's channels; add --corner, or let the "
    "car config's [channels] name every corner's"
)


def as_car(vehicle: VehicleSpec) -> Car:
    """The car a vehicle spec names: a format 1 config or a :class:`Vehicle` as the car of
    its one corner ``rig``, a format 2 config as its corners."""
    if isinstance(vehicle, Car):
        return vehicle
    if isinstance(vehicle, Vehicle):
        return rig_car(vehicle)
    return load_car(vehicle)


def corner_vehicle(vehicle: VehicleSpec, corner: str | None = None) -> Vehicle:
    """The quarter-car parameter set of one corner: ``corner`` of a car, or the only
    corner of a rig. A job that works on one corner (``design``, ``evaluate``, ``inject``,
    ``check --against``) refuses a car without a corner named, in one line."""
    if isinstance(vehicle, Vehicle) and corner is None:
        return vehicle
    car = as_car(vehicle)
    if corner is not None:
        return car.corner(corner).vehicle
    if len(car.corners) > 1:
        raise SuspscanError(
            f"{car.name}: a car of {len(car.corners)} corners; this works on one corner: "
            f"name one of {', '.join(car.corners)}"
        )
    return next(iter(car.corners.values())).vehicle


def parse_units(text: str) -> tuple[str, str]:
    """The units of the body and wheel channels: ``g`` for both, or
    ``sprung=g,unsprung=m/s^2`` (auto where not named). Units: auto, m/s^2, g, mg."""
    if "=" not in text:
        return text, text
    units = {"sprung": "auto", "unsprung": "auto"}
    for part in text.split(","):
        name, _, unit = part.partition("=")
        if name.strip() not in units:
            raise SuspscanError(f"--unit {text!r}: expected UNIT or sprung=UNIT,unsprung=UNIT")
        units[name.strip()] = unit.strip()
    return units["sprung"], units["unsprung"]


def _one_corner(car: Car, corner: str | None, named: bool) -> str | None:
    """The corner an analysis reads alone (``corner``, or a rig's only one), or None for
    every corner of a car; a car's analysis cannot take one corner's channels (``named``)."""
    if corner is not None:
        if not car.corner(corner).sensors:
            fitted = ", ".join(n for n, c in car.corners.items() if c.sensors)
            raise SuspscanError(f"{car.path}: corner {corner} carries no sensor; pick one of {fitted} with --corner")
        return car.corner(corner).name
    if len(car.corners) == 1:
        return next(iter(car.corners))
    if named:
        raise SuspscanError(ONE_CORNER_CHANNELS)
    return None


STREAM_FROM_S = 1800.0
"""``stream="auto"`` analyses an MCAP log of a rig or one corner (a body and a wheel
sensor) in pieces from this long: its memory then stays bounded (with the reports, 389 MB
for an hour and 434 MB for 8 h of two 1 kHz Imus, where a whole read takes 1.0 and 6.8
GB: ``benchmarks/results/streaming_analyze.json``); a shorter log is read whole, which
takes about a third of the CPU time. [s]"""
STREAMS = ("auto", "always", "never")


def _streamed(log: Path, car: Car, stream: str) -> bool:
    """Whether :func:`analyze` reads ``log`` in pieces (``stream``: auto, always or never)."""
    if stream not in STREAMS:
        raise SuspscanError(f"stream: expected auto, always or never, found {stream!r}")
    if stream == "never":
        return False
    corners = list(car.corners.values())
    why = None
    if len(corners) != 1 or set(corners[0].sensors) != {"sprung", "unsprung"}:
        why = "only a rig or one corner with a body and a wheel sensor (and no ride height) is analysed in pieces"
    elif input_format(log).name != "mcap":
        why = "only an MCAP log is read in pieces"
    if why is not None:
        if stream == "always":
            raise SuspscanError(f"--stream: {why}; give --no-stream or leave it out")
        return False
    if stream == "always":
        return True
    span = mcaplog.span_s(log)
    return span is not None and span >= STREAM_FROM_S


def analyze(
    log: str | Path,
    vehicle: VehicleSpec = "genesis_coupe",
    *,
    corner: str | None = None,
    channels: dict[str, str | None] | None = None,
    model: str | Path | Evaluator | None = None,
    time: str = "auto",
    time_unit: str | None = None,
    gravity: str = "auto",
    units: str | Sequence[str] = "auto",
    dbc: list[Path] | None = None,
    force_channel: bool = False,
    progress: Progress | None = None,
    timings: dict[str, float] | None = None,
    stream: str = "auto",
) -> CarDiagnosis:
    """Diagnose the accelerometers of a rig or a car in one log.

    Parameters
    ----------
    log : str or Path
        The log: CSV, MCAP, ROS 1/2 bag, MDF, BLF, ASC or candump.
    vehicle : str, Path, Vehicle or Car
        What the log was recorded on; a one-corner vehicle is the car of one corner.
    corner : str, optional
        Diagnose only this corner of a car (FL, FR, RL, RR), whatever sensors it carries.
    channels : dict, optional
        ``{"sprung": selector, "unsprung": selector}`` of one corner [default: the
        config's channels, else detected].
    model : str, Path or Evaluator, optional
        A model from ``suspscan train`` [default: the built-in one].
    time, time_unit : str
        auto, header, log or a CSV time column; its unit s, ms, us or ns [default: detected].
    gravity : str
        auto, remove or none.
    units : str or (str, str)
        Channel units, auto, m/s^2, g or mg: one for both, a pair, or ``sprung=g,unsprung=mg``.
    dbc : list of Path, optional
        DBC files that decode a CAN log [default: the vehicle config's].
    force_channel : bool
        Use a channel even when its name or type says it is not an acceleration.
    progress : callable, optional
        Called with the fraction of the log read.
    timings : dict, optional
        Receives the wall time of each stage [s] (of a log read whole).
    stream : str
        auto, always or never: read the log in pieces, in bounded memory, with the same
        verdicts and reports, but no methods compared (auto: an MCAP log of a rig or one
        corner from :data:`STREAM_FROM_S` on; a log the pieces cannot take exactly is
        then read whole, with a warning).

    Returns
    -------
    CarDiagnosis
        Every corner's diagnosis (one for a rig or ``corner``) and the parity check.
    """
    named = {k: v for k, v in (channels or {}).items() if v}
    if set(named) - {"sprung", "unsprung"}:
        raise SuspscanError(f"channels: expected sprung and unsprung, found {', '.join(named)}")
    reading: dict[str, Any] = {
        "time": time,
        "gravity": gravity,
        "units": parse_units(units) if isinstance(units, str) else (units[0], units[1]),
        "time_unit": time_unit,
        "force_channel": force_channel,
        "dbc": dbc,
        "timings": timings,
    }
    car = as_car(vehicle)
    name = _one_corner(car, corner, bool(named))
    evaluator = model if isinstance(model, Evaluator) else load_model(model)
    # A rig or --corner is the car of that one corner: one path, whatever its sensors.
    chosen = car if name is None else replace(car, corners={name: car.corners[name]})
    # One BLAS thread: the analysis's products are skinny (an hour by two or four), which
    # BLAS threads do not speed up; on a busy machine they spin, and took the residual
    # stage of an hour from 0.6 s to 5 s when other jobs ran on this 2-core machine.
    with threadpool_limits(limits=1, user_api="blas"):
        note = None
        if _streamed(Path(log), chosen, stream):
            progress = _rising(progress)  # a read whole after the pieces refused the log goes on from there
            try:
                return _analyze_streamed(Path(log), chosen, evaluator, named, reading, progress)
            except NotStreamableError as err:
                if stream == "always":
                    raise
                note = f"read whole, not in pieces: {err}"
        cd = diagnose_car(log, chosen, evaluator, progress, channels=named, **reading)
    if note is not None:
        cd = replace(cd, corners={n: replace(d, warnings=[*d.warnings, note]) for n, d in cd.corners.items()})
    return cd


def _rising(progress: Progress | None) -> Progress | None:
    """``progress`` that never goes back: the highest fraction reported so far."""
    if progress is None:
        return None
    highest = 0.0

    def report(fraction: float) -> None:
        nonlocal highest
        highest = max(highest, fraction)
        progress(highest)

    return report


def _analyze_streamed(
    log: Path, car: Car, evaluator: Evaluator, named: dict[str, str], reading: dict[str, Any], progress: Progress | None
) -> CarDiagnosis:
    """:func:`analyze` of a one-corner car, its log read in pieces
    (:func:`~suspscan.diagnosis.streamed_corner.diagnose_streamed`)."""
    ((name, c),) = car.corners.items()
    sv = diagnose_streamed(
        log, c.vehicle, evaluator, named.get("sprung"), named.get("unsprung"), reading["time"], reading["gravity"],
        reading["units"], series=True, force_channel=reading["force_channel"], progress=progress,
    )  # fmt: skip
    assert sv.diagnosis is not None
    return one_corner(car, name, sv.diagnosis)


@dataclass(frozen=True)
class Report:
    """An analysis and the reports written of it: its ``suspscan.summary/3`` document,
    the folder and the names of the files written (and the export's path)."""

    diagnosis: CarDiagnosis
    summary: dict[str, Any]
    folder: Path
    files: list[str]


def analyze_and_report(
    log: str | Path,
    vehicle: VehicleSpec = "genesis_coupe",
    out: Path | None = None,
    *,
    formats: Sequence[str] = ("html", "pdf", "json"),
    paper: str = "a4",
    export: Path | None = None,
    progress: Callable[[str, float], None] | None = None,
    **analysis: Any,
) -> Report:
    """``suspscan analyze``: :func:`analyze` a log, write its reports, optionally export.

    Parameters
    ----------
    out : Path, optional
        Report folder [default: ``./suspscan-report-LOGNAME``].
    formats : sequence of str
        Of html, pdf and json.
    paper : str
        PDF page size, a4 or letter.
    export : Path, optional
        Also write one corner's residuals, features, indicators, intervals and verdict
        to this MCAP file, on the log's own log times.
    progress : callable, optional
        Called with a stage (reading, exporting) and its fraction done.
    analysis
        The options of :func:`analyze`.
    """
    if paper not in PAPER:
        raise SuspscanError(f"--paper: expected a4 or letter, found {paper!r}")
    folder = out or Path(f"suspscan-report-{Path(log).name.split('.')[0] or 'log'}")
    car = as_car(vehicle)
    if export is not None:
        name = _one_corner(car, analysis.get("corner"), True)
        if name is not None and len(car.corners[name].sensors) < 2:
            raise SuspscanError(f"--export writes the residuals of a corner's FIO: corner {name} has one sensor")
    stage = (lambda name: lambda f: progress(name, f)) if progress else (lambda name: None)
    if export is not None:
        # The export writes every sample's residuals: the log is read whole.
        if analysis.get("stream") == "always":
            raise SuspscanError("--export reads the log whole: give --stream or --export, not both")
        analysis = {**analysis, "stream": "never"}
    cd = analyze(log, car, progress=stage("reading"), **analysis)
    s, files = write_reports(cd, folder, list(formats), paper)
    if export is not None:
        if export.resolve() == Path(log).resolve():
            raise SuspscanError(f"--export {export}: would overwrite the input log; choose another file")
        ((name, d),) = cd.corners.items()
        try:
            export_mcap(d, s["corners"][name], export, stage("exporting"))
        except OSError as e:
            raise SuspscanError(f"--export {export}: cannot write it: {e.strerror or e}") from e
        files.append(str(export))
    return Report(cd, s, folder, files)


def simulate(
    vehicle: VehicleSpec,
    road: str | Road,
    out: str | Path,
    *,
    duration: float = 20.0,
    rate: float = 1000.0,
    faults: Sequence[str | Fault | tuple[str, Fault]] = (),
    controller: str = "skyhook",
    damper: str = "linear",
    seed: int = 0,
    fmt: str | None = None,
    gravity: bool = False,
    load: float = 1.0,
    actuator_hz: float = 30.0,
    tilt: str | tuple[float, float] = (0.0, 0.0),
    dbc: list[Path] | None = None,
    progress: Progress | None = None,
    tire_scale: float = 1.0,
    damper_relaxation_s: float = 0.0,
    effects: Sequence[str | Effect] | Effects = (),
) -> dict[str, Any]:
    """Simulate a rig run or a drive of a car, add sensor faults, write the log and its labels.

    Parameters
    ----------
    vehicle : str, Path, Vehicle or Car
        A rig runs on the bilinear quarter car, a car of several corners on the full car.
    road : str or Road
        sine, sweep, rect, iso:CLASS@KMH, bumps@KMH, with +KIND:SIZE@START-END events.
    out : str or Path
        The log; its format from ``fmt`` or the suffix (a car's: csv, mcap or a ROS bag).
    duration, rate : float
        Length of the run [s] and output sampling rate [Hz].
    faults : sequence
        ``SENSOR:KIND[:MAGNITUDE]@START[-END]`` specs (``CORNER.SENSOR:...`` on a car),
        or parsed :class:`Fault` (on a rig) and (corner, fault) pairs; times in [s].
    gravity, load, tilt, dbc
        A rig only: sensors report +g at rest; sprung-mass scale [-]; mount pitch tilt
        of the body and wheel sensors, ``"BODY,WHEEL"`` or a pair [deg]; the DBC of a CAN log.
    actuator_hz : float
        Damper actuator bandwidth [Hz].
    tire_scale, damper_relaxation_s : float
        A rig only, the plant against its config: the simulated tyre stiffness is this
        times k_t [-]; the damper force relaxes towards c v with this time constant,
        a force-velocity hysteresis loop (0: none) [s].
    effects : sequence
        What a real car adds: ``NAME[:SIZE]`` specs of
        :data:`~suspscan.simulation.effects.EFFECTS` (texture, offsets, powertrain,
        imbalance, mount, quantum, latency, drift) or ``all``, each SIZE in its unit;
        recorded with what they drew under ``meta.effects`` of the labels.

    Returns
    -------
    dict
        The labels document written beside the log (``suspscan.labels/1``).
    """
    car = as_car(vehicle)
    tilt_deg = parse_tilt(tilt) if isinstance(tilt, str) else (float(tilt[0]), float(tilt[1]))
    parsed = parse_faults(faults, car)
    chosen = parse_effects(effects)
    return simulate_log(
        car, parse_road(road) if isinstance(road, str) else road, Path(out), duration, rate, controller,
        parsed, seed=seed, fmt=fmt, gravity=gravity, progress=progress, tilt_deg=tilt_deg, dbc=dbc,
        damper=damper, sprung_mass_scale=load, actuator_bandwidth_hz=actuator_hz, tire_stiffness_scale=tire_scale,
        damper_relaxation_s=damper_relaxation_s, effects=chosen,
    )  # fmt: skip


def inject(
    log: Path,
    out: Path,
    faults: Sequence[str | Fault],
    *,
    vehicle: VehicleSpec = "genesis_coupe",
    corner: str | None = None,
    channels: dict[str, str | None] | None = None,
    seed: int = 0,
    dbc: list[Path] | None = None,
) -> dict[str, Any]:
    """Add sensor faults to an existing log, written to ``out`` in the same format; every
    other message is kept byte for byte. The faulted channels are the log's labels', else
    the vehicle's (of ``corner`` of a car), with ``channels`` overriding. Returns the
    labels document."""
    parsed = [parse_fault(f) if isinstance(f, str) else f for f in faults]
    if not parsed:
        raise SuspscanError("inject: give at least one --fault, e.g. --fault sprung:bias:0.5@5")
    v = corner_vehicle(vehicle, corner)
    previous = read_labels(log) if log.exists() else None
    fmt = input_format(log)
    chosen = dict(previous["channels"]) if previous else default_channels(v, fmt)
    chosen.update({k: val for k, val in (channels or {}).items() if val})
    dbcs = (dbc or vehicle_dbc(v)) if fmt.signals else None
    return inject_faults(log, out, parsed, chosen, (v.sprung_range, v.unsprung_range), seed, dbcs)


def check(vehicle: VehicleSpec, *, against: VehicleSpec | None = None) -> CarCheck:
    """``suspscan check``: each corner's parameters, findings, Theorem 1, L, V, poles,
    gains and index, and a car's body; ``against`` compares a rig with another one-corner
    parameter set. :meth:`CarCheck.to_dict` is the ``--json`` document."""
    other = corner_vehicle(against) if against else None
    car = as_car(vehicle)
    return replace(check_car(car, other), layout=layout_table(car))


def layout_table(car: Car) -> list[dict[str, Any]]:
    """What a car's (or a rig's) sensors can decide: every sensor against every fault
    kind of the fault library, with the detectors that find it and whether they isolate
    it (:func:`suspscan.diagnosis.layout.decisions`)."""
    return [d.to_dict() for d in decisions(car, tuple(FAULTS))]


def design(
    vehicle: VehicleSpec,
    out: Path | None = None,
    *,
    fastest: float = 10.0,
    slowest: float = 0.1,
    points: int = 31,
) -> tuple[EigenvalueDesign, Path, list[str]]:
    """``suspscan design``: search the observer eigenvalues of a one-corner vehicle over
    magnitudes from ``slowest`` to ``fastest`` [1/s] and write the plots, ``design.json``
    and ``design.html`` to ``out`` [default: ``./design-NAME``]. Returns the design, the
    folder and the names written."""
    v = corner_vehicle(vehicle)
    result = design_eigenvalues(v, fastest, slowest, points)
    folder = out or Path(f"design-{v.name}")
    return result, folder, write_design(result, folder)


def evaluate(
    logs: Sequence[str | Path], vehicle: VehicleSpec = "genesis_coupe", model: str | Path | None = None
) -> Evaluation:
    """``suspscan evaluate``: score the detectors, and the methods of the paper's
    comparison at one false-alarm budget, against labelled logs of a one-corner vehicle.
    ``to_dict()`` is ``suspscan.evaluate/1``."""
    corner_vehicle(vehicle)  # one corner, or a one-line refusal
    return evaluate_logs([Path(p) for p in logs], as_car(vehicle), load_model(model))


def train(out: Path, progress: Callable[[str, float], None] | None = None) -> tuple[dict[str, Any], list[str]]:
    """``suspscan train``: regenerate the simulated data, cross-validate the kernels,
    freeze a model and write it with its tables and plots into ``out``. Deterministic.
    Returns the results (Tables III-IV style) and the names written."""
    evaluator, results = run_training(progress)
    return results, write_training(evaluator, results, out)


@dataclass(frozen=True)
class ChannelListing:
    """The topics or columns of a log, and where each sensor of a vehicle is found in it
    (``mapping``: corner, sensor, selector, found). Topics without a message (count 0:
    a logger's empty LIN and error-frame groups) are left out of ``topics`` unless
    ``show_empty``; ``hidden`` counts them."""

    log: Path
    recording: Recording
    mapping: list[dict[str, Any]]
    show_empty: bool = False

    @property
    def topics(self) -> list[Topic]:
        """The topics listed: every one with ``show_empty``, else those with a message."""
        return [t for t in self.recording.topics if self.show_empty or t.count > 0]

    @property
    def hidden(self) -> int:
        """How many empty topics the listing leaves out."""
        return len(self.recording.topics) - len(self.topics)

    @property
    def warnings(self) -> list[str]:
        """The reader's warnings, and one for each topic whose log times give no rate."""
        rec = self.recording
        return list(rec.warnings) + [
            f"topic {t.name}: {t.count} messages within {t.duration_s * 1e6:.3f} us; its log times give no rate"
            for t in rec.topics
            if t.rate_hz is None and t.count > 1
        ]

    def to_dict(self) -> dict[str, Any]:
        """The ``suspscan.channels/1`` document: per topic listed its type, count, rate
        [Hz], duration and start from the log's first message [s] and numeric fields;
        ``hidden_empty``, the number of empty topics left out."""
        rec = self.recording
        topics = [
            {
                "name": t.name,
                "type": t.msgtype,
                "count": t.count,
                "rate_hz": t.rate_hz,
                "duration_s": t.duration_s,
                "start_s": (t.start_ns - rec.first_ns) / 1e9,
                "fields": list(t.fields),
            }
            for t in self.topics
        ]
        return {
            "schema": "suspscan.channels/1",
            "mapping": self.mapping,
            "log": str(self.log),
            "format": rec.format,
            "topics": topics,
            "hidden_empty": self.hidden,
            "warnings": self.warnings,
        }


def channels(
    log: Path, *, vehicle: VehicleSpec | None = None, dbc: list[Path] | None = None, show_empty: bool = False
) -> ChannelListing:
    """``suspscan channels``: list a log's topics or columns (the empty ones too with
    ``show_empty``) and, with a vehicle, which channel each of its sensors reads (a CAN
    log decoded by ``dbc``, else the vehicle's)."""
    car = as_car(vehicle) if vehicle else None
    if car is not None and dbc is None and input_format(log).dbc:
        dbc = vehicle_dbc(next(iter(car.corners.values())).vehicle)
    rec = read_log(log, dbc=dbc)
    mapping = []
    for name, corner in (car.corners if car is not None else {}).items():
        chosen = vehicle_channels(corner.vehicle, rec)
        for sensor in corner.sensors:
            mapping.append(
                {"corner": name, "sensor": sensor, "selector": chosen[sensor], "found": resolves(chosen[sensor], rec)}
            )
    return ChannelListing(log, rec, mapping, show_empty)
