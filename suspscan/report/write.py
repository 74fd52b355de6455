"""The report of an analysis over a list of corners, one (a rig, ``--corner``) or four:
its JSON summary ``suspscan.summary/3``, and one HTML page and one PDF with a top view of
the car and each sensor's status, the parity check, then a section per corner (the
figures and tables of :mod:`suspscan.report.common`). One corner is the case n = 1.

Also the files of the other jobs that write a folder: an eigenvalue design
(:func:`write_design`) and a training run (:func:`write_training`)."""

from __future__ import annotations

import base64
import datetime
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from threadpoolctl import threadpool_limits

from suspscan.datatypes import DEFLECTION, SENSORS
from suspscan.diagnosis.evaluator import Evaluator
from suspscan.diagnosis.layout import TABLE_NOTE, decisions
from suspscan.diagnosis.parity import PARITY_LIMIT
from suspscan.diagnosis.series import DETAIL_PAD_S, ReportSeries, report_series
from suspscan.diagnosis.types import CarDiagnosis, SensorCheck
from suspscan.diagnosis.verdict import VERDICT_DETECTORS
from suspscan.errors import SuspscanError
from suspscan.evaluation.training import results_json, results_markdown
from suspscan.files import write_files
from suspscan.model.check import DESIGN_RULE, EigenvalueDesign, check_vehicle
from suspscan.report.common import (
    SENSOR_WORDS,
    SHORT_NAMES,
    corner_summary,
    decisions_start,
    detector_labels,
    environment,
    figure_bytes,
    plot_confusion,
    plot_diagnosis,
    plot_eigenvalue_search,
    render_design_html,
    time_reference,
    wall_clock,
    zoom_figures,
)
from suspscan.simulation.faults import FAULTS
from suspscan.version import __version__

STATUS_COLOURS = {"ok": "#2e7d32", "fault": "#c62828", "undecided": "#9e9e9e"}


def summary(cd: CarDiagnosis, corners: dict[str, dict[str, Any]], generated_at: str) -> dict[str, Any]:
    """The JSON summary ``suspscan.summary/3`` (documented in the README): every sensor's
    status and verdict keyed ``corner.sensor``, the parity check, the sensors checked
    alone, and each corner's own part (:func:`suspscan.report.common.corner_summary`) under
    ``corners``."""
    sensors = {}
    for name, corner in cd.car.corners.items():
        for sensor in corner.sensors:
            key = f"{name}.{sensor}"
            status = cd.status(name, sensor)
            if key in cd.alone:
                check = cd.alone[key]
                judged_by = "integrity checks" if check.observer is None else "integrity checks and the corner's FIO"
                entry = {"verdict": alone_verdict(cd, check), "judged_by": judged_by}
                entry |= {"channel": check.channel, "first_detection_s": None, "kind": None}
            else:
                own = corners[name]["sensors"][sensor]
                verdict, kind = own["verdict"], own["kind"]
                if status == "fault" and own["status"] != "fault":
                    verdict, kind = parity_fault(cd, name), cd.parity.kind_of(name)[0]
                entry = {
                    "verdict": verdict,
                    "judged_by": "FIO + SVM",
                    "channel": corners[name]["log"]["channels"][sensor],
                }
                entry |= {"first_detection_s": own["first_detection_s"], "kind": kind}
            sensors[key] = {"corner": name, "sensor": sensor, "status": status, **entry}
    p = cd.parity
    parity = None
    if p is not None:
        parity = {
            "corners": list(p.corners),
            "weights": [float(w) for w in p.weights],
            "limit": PARITY_LIMIT,
            "baseline": float(p.baseline[0]) if len(p.baseline) else 0.0,
            "offset_limit": p.offset_limit,
            "peak_level": float(np.nanmax(np.abs(p.level))) if np.isfinite(p.level).any() else 0.0,
            "intervals": [
                {"start_s": a, "end_s": b, "isolated_corner": c, "kind": kind, "factor": factor}
                for (a, b), c, kind, factor in zip(p.intervals, p.isolated, p.kinds, p.factors, strict=True)
            ],
        }
    # A car of sensors checked alone has no corner summary: its log is the one read for them.
    log = next(iter(corners.values()))["log"] if corners else {"path": str(cd.log.path), "format": cd.log.format}
    return {
        "schema": "suspscan.summary/3",
        "suspscan_version": __version__,
        "generated_at": generated_at,
        "log": {"path": log["path"], "format": log["format"]},
        "vehicle": {"name": cd.car.name, "corners": list(cd.car.corners)},
        "sensors": sensors,
        "parity": parity,
        "checked_alone": {
            key: {
                "channel": a.channel,
                "intervals": {det: [[x, y] for x, y in spans] for det, spans in a.intervals.items()},
                "warnings": a.warnings,
                "observer": observer_summary(a),
            }
            for key, a in cd.alone.items()
        },
        "layout": [d.to_dict() for d in decisions(cd.car, tuple(FAULTS))],
        "corners": corners,
    }


PARITY_WORDS = {
    "bias": "a bias",
    "gain": "a gain error (the reading scaled by a wrong factor)",
    "inversion": "a polarity inversion (the reading's sign flipped)",
}


def parity_fault(cd: CarDiagnosis, corner: str) -> str:
    """The verdict of a body sensor only the parity check put at fault: the kind it
    named, with a gain's factor."""
    kind, factor = cd.parity.kind_of(corner) or ("bias", None)
    by = f" of about ×{factor:.2g}" if kind == "gain" and factor is not None else ""
    return f"FAULT. The parity check of the four body sensors puts {PARITY_WORDS[kind]}{by} on this sensor."


def observer_summary(check: SensorCheck) -> dict[str, Any] | None:
    """The FIO of a sensor's corner and its level test on this sensor, for the JSON."""
    o = check.observer
    if o is None:
        return None
    k = o.outputs.index(check.sensor)
    peak = np.nanmax(np.abs(o.judged[:, k])) if np.isfinite(o.judged[:, k]).any() else 0.0
    return {
        "outputs": list(o.outputs),
        "slope": o.slopes[k],
        "limit_range": [float(o.limit[:, k].min()), float(o.limit[:, k].max())] if len(o.limit) else [0.0, 0.0],
        "unit": "m" if check.sensor == DEFLECTION else "m/s^2",
        "window_s": o.window_s,
        "peak": float(peak),
        "intervals": [[a, b] for a, b in o.intervals[check.sensor]],
    }


def alone_verdict(cd: CarDiagnosis, check: SensorCheck) -> str:
    """The verdict of a sensor checked alone, in words: what flagged it, or why it is
    not ok."""
    if cd.status(check.corner, check.sensor) == "fault":
        found = [VERDICT_DETECTORS[n].label for n, spans in check.intervals.items() if spans]
        found += ["the level test of the corner's FIO"] if check.observed else []
        first = min((a for spans in [*check.intervals.values(), check.observed] for a, _ in spans), default=None)
        words = f"FAULT: {', '.join(found)} from {first:.2f} s." if found else parity_fault(cd, check.corner)
        if found and cd.parity is not None and check.corner in cd.parity.isolated and check.sensor == "sprung":
            words += f" The parity check puts {PARITY_WORDS[cd.parity.kind_of(check.corner)[0]]} on it too."
        return words
    also = " and the parity check" if cd.parity is not None and check.sensor == "sprung" else ""
    if check.observer is not None:
        return (
            f"UNDECIDED: no SVM was trained on this corner's sensors ({', '.join(check.observer.outputs)}); the "
            f"level test of their FIO, calibrated in simulation, and the integrity checks{also} found nothing, "
            "which does not make it ok."
        )
    if check.sensor == DEFLECTION:
        return f"UNDECIDED: no FIO applies to this corner's sensors; the integrity checks{also} found nothing."
    other = SENSOR_WORDS[SENSORS[1 - SENSORS.index(check.sensor)]]
    return (
        f"UNDECIDED: this corner has no {other} sensor, so no FIO + SVM; the integrity checks{also} "
        "found nothing, which does not make it ok."
    )


def plot_overview(cd: CarDiagnosis, sensors: dict[str, dict[str, Any]]) -> Figure:
    """A top view of the car, front up: each corner's body sensor (square) and wheel
    sensor (circle) in the colour of its status."""
    car = cd.car
    fig = Figure(figsize=(5.0, 6.5), layout="constrained")
    ax = fig.subplots()
    half = max(car.track_front, car.track_rear) / 2
    front, rear = car.com_to_front, car.com_to_front - car.wheelbase
    # Plot x is the car's -y (right to the right), plot y its x (forward up).
    ax.add_patch(Rectangle((-half - 0.1, rear - 0.8), 2 * half + 0.2, car.wheelbase + 1.7, fill=False, lw=1.5))
    for name, corner in car.corners.items():
        px, py = -corner.wheel_y, corner.wheel_x
        ax.add_patch(Rectangle((px - 0.1, py - 0.33), 0.2, 0.66, color="#424242"))
        for sensor in corner.sensors:
            s = sensors[f"{name}.{sensor}"]
            colour = STATUS_COLOURS[s["status"]]
            if sensor == "sprung":
                x, y, marker = -corner.y * 0.45, corner.x, "s"  # inboard of the wheel: its own label room
            else:
                x, y, marker = px + (0.35 if px > 0 else -0.35), py, "o"
            ax.plot([x], [y], marker=marker, ms=16, color=colour, mec="black")
            ax.annotate(
                f"{name} {SENSOR_WORDS[sensor]}\n{s['status']}",
                (x, y),
                xytext=(0, -22),
                textcoords="offset points",
                ha="center",
                va="top",
                fontsize=8,
            )
    ax.annotate("front", (0, front + 0.75), ha="center", fontsize=9)
    ax.set_aspect("equal")
    ax.set_xlim(-half - 0.9, half + 0.9)
    ax.set_ylim(rear - 1.1, front + 1.1)
    ax.axis("off")
    ax.set_title(f"{car.name}: every sensor's verdict")
    return fig


def plot_parity(cd: CarDiagnosis) -> Figure:
    """The averaged parity residual against its limit, flagged intervals shaded."""
    p = cd.parity
    fig = Figure(figsize=(9.0, 2.6), layout="constrained")
    ax = fig.subplots()
    ax.plot(p.time_s, p.level, lw=0.8, color="#1565c0", label="parity residual w^T a, 0.5 s mean")
    baseline = p.baseline
    ax.plot(p.time_s, baseline, lw=0.8, color="#616161", label="baseline: trailing median (in-spec offsets)")
    for sign in (1, -1):
        ax.plot(p.time_s, baseline + sign * PARITY_LIMIT, color="#c62828", lw=0.8, ls="--")
        ax.axhline(sign * p.offset_limit, color="#c62828", lw=0.8, ls=":")
    if len(p.intervals):
        # One collection of the axvspans' rectangles (the same pixels): a car of independent
        # corners flags hundreds of intervals, and a patch each took seconds to add and draw.
        spans = PolyCollection(
            [[(a, 0.0), (a, 1.0), (b, 1.0), (b, 0.0)] for a, b in p.intervals],
            facecolors="#c62828",
            edgecolors="#c62828",
            alpha=0.15,
            transform=ax.get_xaxis_transform(),
        )
        ax.add_collection(spans, autolim=False)
        # The x limits take the spans in, as axvspan's do.
        ax.update_datalim([(x, 0.0) for span in p.intervals for x in span], updatey=False)
        ax.autoscale_view(scaley=False)
    ax.set_xlabel("time from the log's first message [s]")
    ax.set_ylabel("[m/s^2]")
    ax.legend(loc="upper right", fontsize=8)
    return fig


# One BLAS thread, as the analysis runs (suspscan.api.analyze): the summary's vehicle checks
# and compared methods design small observers (4 x 4 matrix exponentials, a few hundred of
# them), which BLAS threads slow down; on this busy 2-core machine, a four-corner car's
# reports of a one-minute log took 9.1-10.1 s with two threads, 7.2-7.4 s with one.
@threadpool_limits.wrap(limits=1, user_api="blas")
def write_reports(
    cd: CarDiagnosis,
    folder: str | Path,
    formats: Sequence[str] = ("json", "html", "pdf"),
    paper: str = "a4",
    js_src: str | None = None,
) -> tuple[dict[str, Any], list[str]]:
    """Render an analysis as ``summary.json``, ``report.html`` and ``report.pdf`` (those
    in ``formats``), each written whole into ``folder``. Returns the summary and the
    names written. The log itself is never a target.

    The page embeds BokehJS, or, with ``js_src`` (a batch's shared copy, relative to
    ``folder``: :func:`suspscan.report.html.write_bokeh_asset`), loads it from there."""
    folder = Path(folder)
    # What the reports draw of each corner's series, built once: after this only the
    # methods compared (in corner_summary, with the ride height on the corner's grid) read
    # a corner's whole-log arrays.
    kept = {name: d.series or report_series(d) for name, d in cd.corners.items()}
    corners = {
        name: corner_summary(d, check_vehicle(d.vehicle), cd.ride_height(name), kept[name])
        for name, d in cd.corners.items()
    }
    generated = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    s = summary(cd, corners, generated)
    files: dict[str, bytes] = {}
    if "json" in formats:
        files["summary.json"] = (json.dumps(s, indent=2, allow_nan=False) + "\n").encode()
    if "html" in formats or "pdf" in formats:
        # The top view needs the car's geometry: not for a rig.
        overview = figure_bytes(plot_overview(cd, s["sensors"]), "png") if cd.car.wheelbase > 0 else None
        parity = figure_bytes(plot_parity(cd), "png") if cd.parity is not None else None
        # Each corner's static figure, rendered once for the HTML and the PDF.
        figures = {name: figure_bytes(plot_diagnosis(d, kept[name]), "png") for name, d in cd.corners.items()}
        if "html" in formats:
            files["report.html"] = render_html(cd, s, figures, overview, parity, kept, js_src).encode()
        if "pdf" in formats:
            from suspscan.report.pdf import CornerPages, render_pdf

            pages = {
                name: CornerPages(
                    figures[name],
                    zoom_figures(d, kept[name]),
                    time_reference(corners[name]),
                    decisions_start(corners[name]["model"]),
                )
                for name, d in cd.corners.items()
            }
            files["report.pdf"] = render_pdf(s, pages, overview, parity, paper)
    if any((folder / n).resolve() == Path(s["log"]["path"]).resolve() for n in files):
        raise SuspscanError(f"--out {folder}: would overwrite the input log; choose another folder")
    write_files(folder, files, "report")
    return s, list(files)


def render_html(
    cd: CarDiagnosis,
    s: dict[str, Any],
    figures: dict[str, bytes],
    overview: bytes | None,
    parity: bytes | None,
    kept: dict[str, ReportSeries],
    js_src: str | None = None,
) -> str:
    """The HTML page: every string escaped, each corner's static figure and interactive
    plot (:func:`suspscan.report.html.interactive_plot`, of the corner's report series
    ``kept``) embedded. Self-contained, or with ``js_src`` loading BokehJS from there."""
    from suspscan.report.html import inline_js, interactive_plot

    def b64(png: bytes | None) -> str | None:
        return base64.b64encode(png).decode("ascii") if png is not None else None

    corners = []
    for k, (name, d) in enumerate(cd.corners.items()):
        plot = interactive_plot(d, kept[name], k)
        corners.append(
            {
                "name": name,
                "figure": b64(figures[name]),
                "plot": plot,
                "decisions_start": decisions_start(s["corners"][name]["model"]),
            }
        )
    first = s["corners"][next(iter(cd.corners))] if cd.corners else {"log": {"start_utc": None}}
    return (
        environment()
        .get_template("report.html.j2")
        .render(
            s=s,
            corners=corners,
            many=len(s["corners"]) > 1,
            plot_js="" if js_src or not corners else inline_js(),
            plot_src=js_src if corners else None,
            overview=b64(overview),
            parity_png=b64(parity),
            time_reference=time_reference(first),
            words=SENSOR_WORDS,
            wall_clock=wall_clock,
            short_names=SHORT_NAMES,
            detector_labels=detector_labels(),
            pad_s=DETAIL_PAD_S,
            layout_note=TABLE_NOTE,
        )
    )


def write_design(design: EigenvalueDesign, folder: Path) -> list[str]:
    """Write an eigenvalue search into ``folder``: ``design_index.png`` and ``.svg`` (the
    index over the grid with its points of interest), ``design.json`` (the
    ``suspscan.design/1`` document) and ``design.html``. Returns the names written."""
    v = design.vehicle
    fig = plot_eigenvalue_search(design.search, {label: lam for label, (lam, _) in design.points.items()}, v.name)
    png = figure_bytes(fig, "png")
    files = {
        "design_index.png": png,
        "design_index.svg": figure_bytes(fig, "svg"),
        "design.json": (json.dumps(design.to_dict(), indent=2) + "\n").encode(),
        "design.html": render_design_html(v, design.search, design.rows, png, DESIGN_RULE).encode(),
    }
    write_files(folder, files, "design files")
    return list(files)


def write_training(evaluator: Evaluator, results: dict[str, Any], folder: Path) -> list[str]:
    """Write a training run into ``folder``: ``model.json`` (the frozen evaluator),
    ``table.md`` and ``results.json`` (Tables III-IV style) and ``confusion_r1.png``,
    ``confusion_r2.png`` (Figs. 10-11 style). Returns the names written."""
    files = {
        "model.json": evaluator.to_json().encode(),
        "table.md": results_markdown(results).encode(),
        "results.json": results_json(results).encode(),
        "confusion_r1.png": figure_bytes(
            plot_confusion(results["kernels"], "sprung", "Residual 1 (sprung sensor)"), "png"
        ),
        "confusion_r2.png": figure_bytes(
            plot_confusion(results["kernels"], "unsprung", "Residual 2 (unsprung sensor)"), "png"
        ),
    }
    write_files(folder, files, "training results")
    return list(files)
