"""The ``suspscan`` command line.

Each command parses its arguments, makes one library call and prints the result. A
:class:`~suspscan.errors.SuspscanError` becomes one ``error: ...`` line and exit 2.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeRemainingColumn
from rich.table import Table

from suspscan.config.vehicle import builtin_vehicles
from suspscan.datatypes import OUTPUT_SYMBOLS
from suspscan.errors import SuspscanError
from suspscan.formats import FORMATS, format_of, input_suffix_text, output_suffixes
from suspscan.memory import keep_freed_memory
from suspscan.simulation.dampers import CONTROLLERS, DAMPER_MAPS
from suspscan.simulation.effects import EFFECTS
from suspscan.simulation.faults import FAULTS
from suspscan.version import __version__

# The jobs' modules (suspscan.api and what it imports: scipy, scikit-learn, the readers,
# the report libraries; about 2 s) are imported by the command that runs, so that
# --help, --version and a usage error answer at once.
if TYPE_CHECKING:
    from suspscan.model.check import CarCheck, VehicleCheck
    from suspscan.model.observer import PerformanceIndex

app = typer.Typer(
    name="suspscan",
    help="Diagnose suspension accelerometers with a fault isolation observer and an SVM.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
# Tables stay readable when piped: 160 columns unless a terminal says otherwise.
out = Console(highlight=False, width=None if sys.stdout.isatty() else 160)
err = Console(stderr=True, highlight=False)

VehicleArg = Annotated[
    str,
    typer.Argument(
        help=f"Built-in vehicle ({', '.join(builtin_vehicles() + builtin_vehicles(corners=4))}) or a .toml path."
    ),
]


@contextlib.contextmanager
def _user_errors() -> Iterator[None]:
    """Turn a library error into one line on stderr and exit code 2."""
    try:
        yield
    except SuspscanError as e:
        err.print(f"error: {e}", markup=False, soft_wrap=True)
        raise typer.Exit(2) from None


def _version(value: bool) -> None:
    if value:
        out.print(f"suspscan {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
) -> None:
    """Diagnose suspension accelerometers with a fault isolation observer and an SVM."""


def _json(data: Any) -> None:
    sys.stdout.write(json.dumps(data, indent=2, allow_nan=False) + "\n")


def _matrix(title: str, M: np.ndarray, rows: list[str], cols: list[str]) -> Table:
    t = Table(title=title, title_justify="left")
    t.add_column("")
    for c in cols:
        t.add_column(c, justify="right")
    for name, row in zip(rows, M, strict=True):
        t.add_row(name, *(f"{v:.4f}" for v in row))
    return t


def _index_table(idx: PerformanceIndex) -> Table:
    """The H- (14), H-infinity (15) and their ratio, per residual and for the matrices."""
    table = Table(
        title=f"Performance index over {idx.band_hz[0]:g}-{idx.band_hz[1]:g} Hz (G_rd: {', '.join(idx.disturbances)})",
        title_justify="left",
    )
    for col in ("", "H- (14)", "H-inf (15)", "H-/H-inf"):
        table.add_column(col, justify="right")
    rows = zip(idx.h_minus_residual, idx.h_inf_residual, idx.ratio_residual, strict=True)
    for k, (h_minus, h_inf, ratio) in enumerate(rows):
        table.add_row(f"residual {k + 1}", f"{h_minus:.4g}", f"{h_inf:.4g}", f"{ratio:.4g}")
    table.add_row("matrix", f"{idx.h_minus:.4g}", f"{idx.h_inf:.4g}", f"{idx.ratio:.4g}")
    return table


def _print_check(result: VehicleCheck) -> None:
    v = result.vehicle
    out.print(f"[bold]{escape(v.name)}[/bold]  {escape(v.description)}", markup=True)
    if v.source:
        out.print(f"source: {v.source}", markup=False)
    params = Table(title="Quarter-car parameters (Table I)", title_justify="left")
    for col in ("Symbol", "Quantity", "Value", "Unit"):
        params.add_column(col, justify="right" if col == "Value" else "left")
    for sym, quantity, value, unit in v.parameters():
        params.add_row(sym, quantity, f"{value:g}", unit)
    body, wheel = result.natural_frequencies_hz
    params.add_row("f_body", "Body natural frequency", f"{body:.3f}", "Hz")
    params.add_row("f_wheel", "Wheel-hop frequency", f"{wheel:.3f}", "Hz")
    out.print(params)

    assumptions = Table(title="Theorem 1 assumptions", title_justify="left")
    for col in ("#", "Assumption", "Holds", "Detail"):
        assumptions.add_column(col)
    for a in result.assumptions:
        assumptions.add_row(str(a.number), a.name, "yes" if a.holds else "NO", a.detail)
    out.print(assumptions)

    fio = result.observer
    if fio is not None:
        measured = [OUTPUT_SYMBOLS[o] for o in fio.outputs]
        residual_names = [f"r{k + 1}" for k in range(len(fio.outputs))]
        j = "pinv(C)" if np.allclose(fio.J, np.linalg.pinv(fio.C)) else "pinv(C) + N W, chosen for Theorem 1"
        out.print(f"Outputs: {', '.join(measured)}")
        out.print(f"Lambda = diag{tuple(fio.eigenvalues)}, M = diag{tuple(fio.post_gain)}, J = {j}")
        out.print(_matrix("Observer gain L (11)", fio.L, ["x1", "x2", "x3", "x4"], measured))
        out.print(_matrix("Post filter V (12)", fio.V, residual_names, measured))
        poles = ", ".join(f"{p.real:.4g}" + (f"{p.imag:+.4g}j" if abs(p.imag) > 1e-9 else "") for p in fio.poles)
        out.print(f"Poles of A + L C [1/s]: {poles}")
        biases = [f"b_{m}" for m in measured]
        out.print(_matrix("Steady-state gain, sensor bias -> residual", result.fault_dc_gain, residual_names, biases))
        out.print(_index_table(result.index))
    _print_parity(result)
    if result.against is not None:
        a = result.against
        dev = Table(title=f"{v.name} against {a.other}", title_justify="left")
        for col in ("Symbol", v.name, a.other, "Deviation"):
            dev.add_column(col, justify="left" if col == "Symbol" else "right")
        for d in a.deviations:
            dev.add_row(d["symbol"], f"{d['reference']:g}", f"{d['other']:g}", f"{d['relative']:+.1%}")
        out.print(dev)
        gains = Table(
            title=f"{v.name} design: road velocity -> residual H-inf gain [(m/s^2)/(m/s)]", title_justify="left"
        )
        for col in ("Total damping", f"r1 on {v.name}", f"r1 on {a.other}", f"r2 on {v.name}", f"r2 on {a.other}"):
            gains.add_column(col, justify="right")
        for label, ref, other in zip(
            ("least", "c0", "greatest"), a.road_gain_reference, a.road_gain_other, strict=True
        ):
            gains.add_row(label, f"{ref[0]:.3f}", f"{other[0]:.3f}", f"{ref[1]:.3f}", f"{other[1]:.3f}")
        out.print(gains)
        g = a.sensor_bias_dc_gain_other
        out.print(
            f"Sensor-bias gain on {a.other}: diag({g[0, 0]:.4f}, {g[1, 1]:.4f}), off-diagonal "
            f"{max(abs(g[0, 1]), abs(g[1, 0])):.1e}: {'still isolating' if a.isolating else 'NOT isolating'}"
        )
    findings = Table(title="Findings", title_justify="left")
    for col in ("Level", "Code", "Message"):
        findings.add_column(col)
    for f in result.findings:
        findings.add_row(f.level, f.code, escape(f.message))
    if not result.findings:
        findings.add_row("-", "-", "none")
    out.print(findings)


def _print_parity(result: VehicleCheck) -> None:
    """The parity-space comparison design beside the FIO: order, ratio per residual, decoupling."""
    ps = result.parity
    if ps is None:
        if result.parity_error:
            out.print(f"Parity space: not designed: {result.parity_error}", markup=False)
        return
    table = Table(
        title=f"Parity space at {ps.sample_rate:g} Hz, order s = {ps.order}, stride {ps.stride} "
        f"(a {ps.span_s:g} s window), over {ps.band_hz[0]:g}-{ps.band_hz[1]:g} Hz (G_rd: road_velocity, damping)",
        title_justify="left",
    )
    for col in ("", "sensor", "H-", "H-inf", "H-/H-inf"):
        table.add_column(col, justify="right")
    for k, o in enumerate(ps.outputs):
        table.add_row(
            f"residual {k + 1}", o, f"{ps.fault_gain[k]:.4g}", f"{ps.disturbance_gain[k]:.4g}", f"{ps.ratio[k]:.4g}"
        )
    out.print(table)
    off = np.abs(ps.bias_gain - np.eye(len(ps.outputs))).max()
    p = len(ps.outputs)
    out.print(
        f"Parity decoupling: state |W O| {ps.state_decoupling:.1e} (relative), bias gain W T_f = I within {off:.1e}; "
        f"road attenuated, not decoupled: decoupling it exactly leaves bias signatures of rank "
        f"{ps.road_decoupled_rank} of {p} ({'isolating' if ps.road_decoupled_rank == p else 'cannot isolate'})",
        markup=False,
    )


@app.command()
def check(
    vehicle: VehicleArg,
    against: Annotated[
        str | None, typer.Option(help="Compare with another vehicle or config: deviations and their effect.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the check as JSON on stdout.")] = False,
) -> None:
    """Check a vehicle config: parameters, findings, Theorem 1, L, V, poles, gains, index.

    Exit 0 when the design is usable, 1 on error-level findings, 2 when the config
    cannot be loaded.
    """
    from suspscan import api

    with _user_errors():
        result = api.check(vehicle, against=against)
    if as_json:
        _json(result.to_dict())
    else:
        if result.body is not None:
            _print_body(result)
        for name, corner in result.corners.items():
            if result.body is not None:
                out.rule(f"corner {name}")
            _print_check(corner)
        _print_layout(result.layout)
    if not result.ok:
        raise typer.Exit(1)


def _print_layout(rows: list[dict[str, Any]]) -> None:
    """The layout table: per sensor, each fault kind, what finds it and whether it names the sensor."""
    from suspscan.diagnosis.layout import TABLE_NOTE

    table = Table(title="What this layout can decide", title_justify="left")
    for col in ("Sensor", "Fault kind", "Found by", "Isolated"):
        table.add_column(col)
    previous = None
    for r in rows:
        sensor = f"{r['corner']}.{r['sensor']}"
        found = ", ".join(r["detectors"]) or "not detected"
        isolated = ("yes" if r["isolated"] else "no: one of several") if r["detectors"] else "-"
        table.add_row(sensor if sensor != previous else "", r["kind"], found, isolated)
        previous = sensor
    out.print(table)
    out.print(TABLE_NOTE, markup=False)


def _print_body(result: CarCheck) -> None:
    """The body and corners tables of a car's check, and the body's findings."""
    car, f = result.car, result.body.frequencies_hz
    out.print(f"[bold]{escape(car.name)}[/bold]  {escape(car.description)}", markup=True)
    if car.source:
        out.print(f"source: {car.source}", markup=False)
    body = Table(title="Body", title_justify="left")
    for col in ("Quantity", "Value", "Unit"):
        body.add_column(col, justify="right" if col == "Value" else "left")
    rows = [
        ("Sprung mass (the corners')", car.sprung_mass, "kg"),
        ("Wheelbase", car.wheelbase, "m"),
        ("Track front / rear", f"{car.track_front:g} / {car.track_rear:g}", "m"),
        ("Centre of mass behind the front axle", car.com_to_front, "m"),
        ("Sprung mass on the front axle", f"{result.body.front_share:.1%}", "-"),
        ("Pitch / roll inertia", f"{car.pitch_inertia:g} / {car.roll_inertia:g}", "kg m^2"),
        ("Bounce / pitch / roll frequency", f"{f['bounce']:.2f} / {f['pitch']:.2f} / {f['roll']:.2f}", "Hz"),
    ]
    for quantity, value, unit in rows:
        body.add_row(quantity, value if isinstance(value, str) else f"{value:.4g}", unit)
    out.print(body)
    corners = Table(title="Corners", title_justify="left")
    for col in ("Corner", "Sensors", "x [m]", "y [m]", "f_body [Hz]", "f_wheel [Hz]", "Observer"):
        corners.add_column(col)
    for name, c in car.corners.items():
        fb, fw = result.corners[name].natural_frequencies_hz
        usable = "usable" if result.corners[name].ok else "REFUSED"
        corners.add_row(name, ", ".join(c.sensors), f"{c.x:+.3f}", f"{c.y:+.3f}", f"{fb:.3f}", f"{fw:.3f}", usable)
    out.print(corners)
    for x in result.body.findings:
        out.print(f"{x.level}: {x.code}: {x.message}", markup=False)


@app.command()
def design(
    vehicle: VehicleArg,
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="Folder for the plots and design.json [default: ./design-NAME].")
    ] = None,
    fastest: Annotated[float, typer.Option(help="Fastest eigenvalue magnitude searched [1/s].")] = 10.0,
    slowest: Annotated[float, typer.Option(help="Slowest eigenvalue magnitude searched [1/s].")] = 0.1,
    points: Annotated[int, typer.Option(help="Grid points per eigenvalue.", min=3, max=200)] = 31,
) -> None:
    """Search the observer eigenvalues with the H-/H-inf index and plot it (Figs. 3-4)."""
    from suspscan import api

    with _user_errors():
        result, folder, files = api.design(vehicle, out_dir, fastest=fastest, slowest=slowest, points=points)
    name = result.vehicle.name
    out.print(f"{name}: searched lambda in [-{fastest:g}, -{slowest:g}] 1/s on a {points} x {points} grid")
    for row in result.rows:
        lam, ratio = row["eigenvalues"], row["ratio"]
        out.print(
            f"{row['label']:>13}: Lambda = diag({lam[0]:.4g}, {lam[1]:.4g}), "
            f"H-/H-inf = {ratio[0]:.4g} (r1), {ratio[1]:.4g} (r2)"
        )
    out.print(f"wrote {', '.join(files)} to {folder}", markup=False)


@contextlib.contextmanager
def _progress(label: str, quiet: bool) -> Iterator[Callable[[float], None] | None]:
    """A progress bar on stderr for long work; none with --quiet or when not a terminal."""
    if quiet or not err.is_terminal:
        yield None
        return
    with Progress(TextColumn(label), BarColumn(), TaskProgressColumn(), TimeRemainingColumn(), console=err) as bar:
        task = bar.add_task(label, total=1.0)
        yield lambda fraction: bar.update(task, completed=fraction)
        bar.update(task, completed=1.0)


@contextlib.contextmanager
def _stages(quiet: bool) -> Iterator[Callable[[str, float], None] | None]:
    """One progress bar per stage (reading, exporting) on stderr, each added when its
    stage first reports; none with --quiet or when not a terminal."""
    if quiet or not err.is_terminal:
        yield None
        return
    with Progress(TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(), TimeRemainingColumn(),
                  console=err) as bar:  # fmt: skip
        tasks: dict[str, Any] = {}

        def update(stage: str, fraction: float) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=1.0)
            bar.update(tasks[stage], completed=fraction)

        yield update


CornerOption = Annotated[
    str | None, typer.Option("--corner", help="The corner of a four-corner vehicle config: FL, FR, RL or RR.")
]
DbcOption = Annotated[
    list[Path] | None,
    typer.Option(
        "--dbc",
        help="DBC file that decodes a CAN log's frames, repeatable [default: the vehicle config's dbc].",
    ),
]
FaultOption = Annotated[
    list[str] | None,
    typer.Option(
        "--fault",
        help="SENSOR:KIND[:MAGNITUDE]@START[-END], repeatable; SENSOR sprung, unsprung or deflection (a fitted "
        "ride-height sensor, magnitudes in m: deflection:bias:0.005@5 is 5 mm); e.g. sprung:bias:0.5@5, "
        f"unsprung:loss@7-15. Kinds (each on every sensor): {', '.join(FAULTS)}.",
    ),
]


@app.command()
def simulate(
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            help=f"Log to write: {', '.join(output_suffixes())}, or a folder with --format.",
        ),
    ],
    vehicle: Annotated[str, typer.Option(help="Built-in vehicle or .toml path.")] = "genesis_coupe",
    road: Annotated[
        str,
        typer.Option(
            help="sine, sweep, rect (Table II), iso:CLASS@KMH (ISO 8608), bumps@KMH; then +KIND:SIZE@START-END "
            "drive events: sag, crest (m/s^2 common to both masses), brake, accelerate (m/s^2 longitudinal)."
        ),
    ] = "sine",
    duration: Annotated[float, typer.Option(help="Length of the run [s].")] = 20.0,
    rate: Annotated[float, typer.Option(help="Output sampling rate, 100-5000 [Hz].")] = 1000.0,
    controller: Annotated[str, typer.Option(help=f"Damper controller: {', '.join(CONTROLLERS)}.")] = "skyhook",
    damper: Annotated[str, typer.Option(help=f"Damper force map: {', '.join(DAMPER_MAPS)}.")] = "linear",
    fault: FaultOption = None,
    seed: Annotated[int, typer.Option(help="Seed of every random draw.")] = 0,
    fmt: Annotated[
        str | None, typer.Option("--format", help=f"Log format: {', '.join(FORMATS)} [default: from the suffix].")
    ] = None,
    gravity: Annotated[bool, typer.Option(help="Sensors report gravity, as an IMU at rest reads +g.")] = False,
    load: Annotated[float, typer.Option(help="Sprung-mass scale for load variation, e.g. 1.1 [-].")] = 1.0,
    actuator_hz: Annotated[float, typer.Option(help="Damper actuator bandwidth [Hz].")] = 30.0,
    tilt: Annotated[
        str, typer.Option(help="Mount pitch tilt of the body and wheel sensors, BODY,WHEEL [deg].")
    ] = "0,0",
    dbc: DbcOption = None,
    quiet: Annotated[bool, typer.Option(help="No progress bar.")] = False,
    tire_scale: Annotated[float, typer.Option(help="Tyre-stiffness scale of the simulated rig, e.g. 0.85 [-].")] = 1.0,
    damper_relaxation: Annotated[
        float, typer.Option(help="Damper force hysteresis of the rig: its relaxation time, e.g. 0.005 [s].")
    ] = 0.0,
    effect: Annotated[
        list[str] | None,
        typer.Option(
            "--effect",
            help="What a real car adds, NAME[:SIZE] (SIZE in the effect's unit), repeatable; all for every effect at "
            "its default. "
            + "; ".join(f"{name}: {kind.description} [{kind.default:g} {kind.unit}]" for name, kind in EFFECTS.items())
            + ".",
        ),
    ] = None,
) -> None:
    """Simulate a test drive or rig run (the quarter car; the full car for a car config) and
    write the log with labels."""
    from suspscan import api
    from suspscan.simulation.logs import written

    with _user_errors(), _progress("simulating", quiet) as progress:
        doc = api.simulate(
            vehicle, road, out, duration=duration, rate=rate, faults=fault or [], controller=controller,
            damper=damper, seed=seed, fmt=fmt, gravity=gravity, load=load, actuator_hz=actuator_hz, tilt=tilt,
            dbc=dbc, progress=progress, tire_scale=tire_scale, damper_relaxation_s=damper_relaxation,
            effects=effect or [],
        )  # fmt: skip
    if not quiet:
        for line in written(doc, out, rate):
            err.print(line, markup=False, soft_wrap=True)


@app.command()
def inject(
    log: Annotated[Path, typer.Argument(help="Log to add faults to; it is never modified.")],
    out: Annotated[Path, typer.Option("--out", help="New log, same format as the input.")],
    fault: FaultOption = None,
    vehicle: Annotated[str, typer.Option(help="Vehicle for default channels and sensor ranges.")] = "genesis_coupe",
    corner: CornerOption = None,
    sprung: Annotated[
        str | None, typer.Option(help="Selector of the body acceleration (TOPIC.FIELD or column).")
    ] = None,
    unsprung: Annotated[str | None, typer.Option(help="Selector of the wheel acceleration.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the random faults (noise, spikes, dropouts).")] = 0,
    dbc: DbcOption = None,
    quiet: Annotated[bool, typer.Option(help="Print nothing on success.")] = False,
) -> None:
    """Add sensor faults to an existing log; every other topic and message is kept byte for byte."""
    from suspscan import api

    with _user_errors():
        doc = api.inject(
            log, out, fault or [], vehicle=vehicle, corner=corner, channels={"sprung": sprung, "unsprung": unsprung},
            seed=seed, dbc=dbc,
        )  # fmt: skip
    if not quiet:
        err.print(f"wrote {out} ({doc['format']}, faults: {', '.join(f['spec'] for f in doc['faults'])})", markup=False)


def _field_summary(topic: Any) -> str:
    """The fields worth showing: all of a few, else the accelerations and a count."""
    fields = list(topic.fields)
    if len(fields) <= 4:
        return ", ".join(fields)
    accel = [f for f in fields if "acc" in f.lower()][:3] or fields[:3]
    return f"{', '.join(accel)} (+{len(fields) - len(accel)} more)"


@app.command()
def channels(
    log: Annotated[
        Path,
        typer.Argument(help=f"Log: {input_suffix_text()}."),
    ],
    as_json: Annotated[bool, typer.Option("--json", help="Print the listing as JSON on stdout.")] = False,
    dbc: Annotated[
        list[Path] | None, typer.Option("--dbc", help="DBC file that decodes a CAN log's frames, repeatable.")
    ] = None,
    vehicle: Annotated[
        str | None, typer.Option(help="Also show which log channel each sensor of this vehicle or car reads.")
    ] = None,
    show_all: Annotated[bool, typer.Option("--all", help="Also list the empty topics or channels (count 0).")] = False,
) -> None:
    """List the topics or columns of a log: type, count, rate, duration and numeric fields
    (the empty ones only with --all)."""
    from suspscan import api

    with _user_errors():
        listing = api.channels(log, vehicle=vehicle, dbc=dbc, show_empty=show_all)
    rec, mapping = listing.recording, listing.mapping
    if as_json:
        _json(listing.to_dict())
        return
    # Names and types come from the log: escaped, so that "[15]" is text, not markup.
    table = Table(title=escape(f"{log} ({rec.format})"), title_justify="left")
    source = format_of(rec).selector_noun
    for col in (source, "Type", "Count", "Rate [Hz]", "Duration [s]", "Fields"):
        table.add_column(col, justify="right" if col in ("Count", "Rate [Hz]", "Duration [s]") else "left")
    for t in listing.topics:
        rate = "-" if t.rate_hz is None else f"{t.rate_hz:.1f}"
        table.add_row(
            escape(t.name), escape(t.msgtype), str(t.count), rate, f"{t.duration_s:.2f}", escape(_field_summary(t))
        )
    out.print(table)
    if listing.hidden:
        # A logger's empty groups (LIN, error frames) would bury the signals: say they exist.
        noun = source.lower() + ("" if listing.hidden == 1 else "s")
        out.print(f"{listing.hidden} empty {noun} hidden; --all lists them", markup=False)
    if mapping:
        sensors = Table(title="Sensors of the vehicle config", title_justify="left")
        for col in ("Corner", "Sensor", "Channel", "In the log"):
            sensors.add_column(col)
        for m in mapping:
            sensors.add_row(m["corner"], m["sensor"], escape(m["selector"]), "yes" if m["found"] else "MISSING")
        out.print(sensors)
    for w in listing.warnings:
        err.print(f"warning: {w}", markup=False, soft_wrap=True)


def _fails(sensors: dict[str, Any], on_fault: bool, on_undecided: bool) -> bool:
    """Whether --fail-on-fault or --fail-on-undecided asks for exit 1."""
    states = {x["status"] for x in sensors.values()}
    return ((on_fault or on_undecided) and "fault" in states) or (on_undecided and "undecided" in states)


# The channel, time, gravity and unit options, shared by analyze and batch.
SprungOption = Annotated[str | None, typer.Option(help="Selector of the body acceleration.")]
UnsprungOption = Annotated[str | None, typer.Option(help="Selector of the wheel acceleration.")]
TimeOption = Annotated[str, typer.Option("--time", help="header, log, or a CSV time column [default: auto].")]
TimeUnitOption = Annotated[
    str | None, typer.Option(help="Unit of a CSV time column: s, ms, us or ns [default: detected].")
]
GravityOption = Annotated[str, typer.Option(help="auto, remove or none.")]
UnitOption = Annotated[
    str,
    typer.Option("--unit", help="auto (the unit the log gives, else m/s^2), m/s^2, g or mg; or sprung=g,unsprung=mg."),
]
ForceChannelOption = Annotated[
    bool, typer.Option(help="Use a channel even when its name or type says it is not an acceleration.")
]


@app.command()
def analyze(
    log: Annotated[
        Path,
        typer.Argument(help=f"Log: {input_suffix_text()}."),
    ],
    vehicle: Annotated[str, typer.Option(help="Built-in vehicle or .toml path.")] = "genesis_coupe",
    corner: CornerOption = None,
    sprung: SprungOption = None,
    unsprung: UnsprungOption = None,
    time: TimeOption = "auto",
    time_unit: TimeUnitOption = None,
    gravity: GravityOption = "auto",
    unit: UnitOption = "auto",
    model: Annotated[Path | None, typer.Option(help="A model.json from suspscan train [default: built-in].")] = None,
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="Report folder [default: ./suspscan-report-LOGNAME].")
    ] = None,
    fmt: Annotated[str, typer.Option("--format", help="Comma-separated: html, pdf, json.")] = "html,pdf,json",
    paper: Annotated[str, typer.Option(help="PDF page size: a4 or letter.")] = "a4",
    fail_on_fault: Annotated[bool, typer.Option(help="Exit 1 when a sensor is faulty.")] = False,
    fail_on_undecided: Annotated[bool, typer.Option(help="Exit 1 when a sensor is faulty or undecided.")] = False,
    force_channel: ForceChannelOption = False,
    dbc: DbcOption = None,
    quiet: Annotated[bool, typer.Option(help="No progress and no messages.")] = False,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary JSON on stdout.")] = False,
    export: Annotated[
        Path | None,
        typer.Option(
            help="Also write the residuals, features, indicators, intervals and verdict to this MCAP file, on the "
            "log's own log times, to open beside the log in Foxglove or PlotJuggler."
        ),
    ] = None,
    stream: Annotated[
        bool | None,
        typer.Option(
            "--stream/--no-stream",
            help="Read the log in pieces, in bounded memory (the same verdicts and reports, no methods compared), "
            "or whole [default: in pieces for an MCAP log of a rig or one corner of half an hour or more].",
        ),
    ] = None,
) -> None:
    """Diagnose the two accelerometers in a log and write HTML, PDF and JSON reports.

    Exit 0 when the analysis ran, 1 with --fail-on-fault and a fault found (or
    --fail-on-undecided and a sensor faulty or undecided), 2 on a usage or input error.
    """
    from suspscan import api
    from suspscan.report.common import SENSOR_WORDS

    with _user_errors(), _stages(quiet) as progress:
        formats = [f.strip() for f in fmt.split(",") if f.strip()]
        if not formats or not set(formats) <= {"html", "pdf", "json"}:
            raise SuspscanError(f"--format {fmt!r}: expected a comma-separated list of html, pdf and json")
        done = api.analyze_and_report(
            log, vehicle, out_dir, formats=formats, paper=paper, export=export, progress=progress, corner=corner,
            channels={"sprung": sprung, "unsprung": unsprung}, model=model, time=time, time_unit=time_unit,
            gravity=gravity, units=api.parse_units(unit), dbc=dbc, force_channel=force_channel,
            stream={None: "auto", True: "always", False: "never"}[stream],
        )  # fmt: skip
    s = done.summary
    if as_json:
        _json(s)
    elif not quiet:
        for key, sensor in s["sensors"].items():
            err.print(f"{key} ({SENSOR_WORDS[sensor['sensor']]}): {sensor['verdict']}", markup=False, soft_wrap=True)
        err.print(f"wrote {', '.join(done.files)} to {done.folder}", markup=False)
    if _fails(s["sensors"], fail_on_fault, fail_on_undecided):
        raise typer.Exit(1)


@app.command()
def train(
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for the model, the tables and the plots.")] = Path(
        "suspscan-train"
    ),
    quiet: Annotated[bool, typer.Option(help="No progress bar.")] = False,
) -> None:
    """Regenerate the simulated training data, cross-validate the kernels, freeze a model.

    Writes model.json (the frozen evaluator), table.md and results.json (Tables III-IV
    style) and confusion_r1.png, confusion_r2.png (Figs. 10-11 style). Deterministic.
    """
    from suspscan import api
    from suspscan.evaluation.training import results_markdown

    with _user_errors(), _progress("training", quiet) as progress:
        results, files = api.train(out_dir, (lambda stage, f: progress(f)) if progress else None)
    out.print(results_markdown(results), markup=False)
    out.print(f"wrote {', '.join(files)} to {out_dir}", markup=False)


def _metrics_table(title: str, pooled: dict[str, Any]) -> Table:
    table = Table(title=title, title_justify="left")
    for col in (
        "Detector",
        "Sensor",
        "Precision",
        "Recall",
        "F0.5",
        "False alarms/h",
        "Delay median [s]",
        "Delay max [s]",
        "Missed",
        "Isolation errors",
    ):
        table.add_column(col, justify="left" if col in ("Detector", "Sensor") else "right")
    for det, per in pooled.items():
        for sensor, m in per.items():

            def f(v: Any) -> str:
                return "-" if v is None else f"{v:.2f}"

            table.add_row(
                det,
                sensor,
                f"{m['precision']:.3f}",
                f"{m['recall']:.3f}",
                f"{m['f0_5']:.3f}",
                f"{m['false_alarms_per_hour']:.2f}",
                f(m["delay_median_s"]),
                f(m["delay_max_s"]),
                f"{m['missed']}/{m['faults']}",
                str(m["isolation_errors"]),
            )
    return table


@app.command()
def evaluate(
    logs: Annotated[list[Path], typer.Argument(help="Labelled logs (label topic or columns, or a .labels.json).")],
    vehicle: Annotated[str, typer.Option(help="Built-in vehicle or .toml path.")] = "genesis_coupe",
    model: Annotated[Path | None, typer.Option(help="A model.json from suspscan train [default: built-in].")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the metrics as JSON on stdout.")] = False,
) -> None:
    """Score the detectors, and the methods of the paper's comparison at one false-alarm
    budget, against the logs' labels."""
    from suspscan import api
    from suspscan.diagnosis.comparison import METHODS

    with _user_errors():
        result = api.evaluate(logs, vehicle, model)
    if as_json:
        _json(result.to_dict())
        return
    out.print(_metrics_table(f"{len(logs)} log(s), model {result.model_id}", result.pooled))
    labelled = {METHODS[name].label: per for name, per in result.comparison.items()}
    if labelled:
        out.print(_metrics_table(f"Methods compared at {result.budget_per_h:g} false alarms/h per sensor", labelled))
    for note in result.notes:
        err.print(f"warning: comparison: {note}", markup=False)


@contextlib.contextmanager
def _batch_progress(quiet: bool, total: int) -> Iterator[Callable[[int, int, int], None]]:
    """A bar of the logs done and failed on stderr; none with --quiet or when not a terminal."""
    if quiet or not err.is_terminal:
        yield lambda done, failed, total: None
        return
    with Progress(TextColumn("logs"), BarColumn(), TextColumn("{task.description}"), console=err) as bar:
        task = bar.add_task("", total=total)

        def show(done: int, failed: int, total: int) -> None:
            bar.update(task, completed=done, description=f"{done} done, {failed} failed, {total - done} remaining")

        yield show


@app.command()
def batch(
    logs: Annotated[list[str], typer.Argument(help="Logs, folders or glob patterns (quote them).")],
    out_dir: Annotated[Path, typer.Option("--out", help="Folder for every report and the index.")],
    vehicle: Annotated[str, typer.Option(help="Built-in vehicle or .toml path.")] = "genesis_coupe",
    model: Annotated[Path | None, typer.Option(help="A model.json from suspscan train [default: built-in].")] = None,
    workers: Annotated[int, typer.Option(help="Local worker processes.", min=1)] = 2,
    scheduler: Annotated[
        str | None, typer.Option(help="Dask scheduler address, e.g. tcp://host:8786 (needs suspscan[dask]).")
    ] = None,
    force: Annotated[bool, typer.Option(help="Analyse again logs whose reports are current.")] = False,
    fail_on_fault: Annotated[bool, typer.Option(help="Exit 1 when a log has a faulty sensor.")] = False,
    fail_on_undecided: Annotated[
        bool, typer.Option(help="Exit 1 when a log has a faulty or an undecided sensor.")
    ] = False,
    fmt: Annotated[str, typer.Option("--format", help="Comma-separated: html, pdf, json.")] = "html,pdf,json",
    sprung: SprungOption = None,
    unsprung: UnsprungOption = None,
    time: TimeOption = "auto",
    time_unit: TimeUnitOption = None,
    gravity: GravityOption = "auto",
    unit: UnitOption = "auto",
    force_channel: ForceChannelOption = False,
    quiet: Annotated[bool, typer.Option(help="No progress bar.")] = False,
    embed_js: Annotated[
        bool, typer.Option(help="Each report.html embeds Bokeh's JavaScript, not the batch's one copy in assets/.")
    ] = False,
) -> None:
    """Analyse many logs, locally or on a Dask cluster, with an index of all verdicts.

    The channel, time, gravity and unit options apply to every log, as in analyze.

    Exit 0 when every log was analysed, 2 when any failed (each failure listed on stderr),
    else 1 with --fail-on-fault or --fail-on-undecided and such a sensor in any log.
    """
    from suspscan import api
    from suspscan.batch import expand, run_batch

    with _user_errors():
        paths = expand(logs)
        formats = tuple(f.strip() for f in fmt.split(",") if f.strip())
        if not set(formats) <= {"html", "pdf", "json"} or "json" not in formats:
            raise SuspscanError(f"--format {fmt!r}: expected html, pdf and json, with json always among them")
        options = {
            "sprung": sprung,
            "unsprung": unsprung,
            "time": time,
            "time_unit": time_unit,
            "gravity": gravity,
            "units": list(api.parse_units(unit)),
            "force_channel": force_channel,
        }
        with _batch_progress(quiet, len(paths)) as show:
            rows = run_batch(
                paths, vehicle, out_dir, str(model) if model else None, workers, scheduler, force, formats, show,
                options, embed_js,
            )  # fmt: skip
    failed = [r for r in rows if r["status"] == "failed"]
    faulty = [r for r in rows if r["status"] == "ok" and any(s["status"] == "fault" for s in r["sensors"].values())]
    undecided = [
        r for r in rows if r["status"] == "ok" and any(s["status"] == "undecided" for s in r["sensors"].values())
    ]
    if not quiet:
        err.print(
            f"{len(rows)} logs: {len(faulty)} with a faulty sensor, {len(undecided)} with an undecided one, "
            f"{len(failed)} failed, "
            f"{sum(bool(r.get('skipped')) for r in rows)} already current; index in {out_dir / 'index.html'}",
            markup=False,
        )
    for r in failed:
        err.print(f"failed: {r['error']}", markup=False, soft_wrap=True)
    if failed:
        raise typer.Exit(2)
    if any(_fails(r["sensors"], fail_on_fault, fail_on_undecided) for r in rows):
        raise typer.Exit(1)


def main() -> None:
    """Console-script entry point.

    Usage errors (an unknown option, a missing argument) become one ``error:`` line and
    exit 2, as library errors do in each command; anything else reaching here is a bug,
    reported in one line (the traceback with SUSPSCAN_DEBUG=1).
    """
    keep_freed_memory()  # this process is suspscan's own: see suspscan.memory
    try:
        code = app(standalone_mode=False)
    except Exception as e:  # noqa: BLE001 - the last line of defence against tracebacks
        # Typer raises Click's usage errors (from its own copy of Click in recent
        # versions), so they are told apart by what they carry, not by their class.
        name = type(e).__name__
        if name == "NoArgsIsHelpError":  # the help has been printed
            sys.exit(0)
        if name == "Abort":
            err.print("error: interrupted", markup=False)
            sys.exit(130)
        if hasattr(e, "format_message") and hasattr(e, "exit_code"):
            ctx = getattr(e, "ctx", None)
            hint = f" (see {ctx.command_path} --help)" if ctx is not None else ""
            err.print(f"error: {e.format_message()}{hint}", markup=False, soft_wrap=True)
            sys.exit(2)
        if os.environ.get("SUSPSCAN_DEBUG"):
            raise
        err.print(
            f"error: internal error: {type(e).__name__}: {e} (a bug in suspscan {__version__}; "
            "rerun with SUSPSCAN_DEBUG=1 for the traceback and report it)",
            markup=False,
            soft_wrap=True,
        )
        sys.exit(3)
    sys.exit(code if isinstance(code, int) else 0)
