"""Figures and files for people: plots of a design, written atomically.

Figures are built on :class:`matplotlib.figure.Figure` directly, with no pyplot state
and no GUI backend, so they render the same headless, in CI and in a worker.
"""

from __future__ import annotations

import base64
import datetime
import functools
import io
from typing import Any

import jinja2
import matplotlib.lines
import matplotlib.patches
import numpy as np
from matplotlib.figure import Figure

from suspscan.config.vehicle import Vehicle
from suspscan.diagnosis.series import (
    ENVELOPE_COLUMNS,
    MAX_ZOOM_S,
    ZOOM_PAD_S,
    ReportSeries,
    Zoom,
    envelope_indices,
)
from suspscan.diagnosis.types import Diagnosis
from suspscan.diagnosis.verdict import SENSOR_NAMES, VERDICT_DETECTORS, SensorVerdict, advice, verdict_text
from suspscan.model.check import VehicleCheck
from suspscan.model.observer import EigenvalueSearch
from suspscan.version import __version__

DPI = 120
"""Pixels per inch of every rendered figure."""


def figure_bytes(fig: Figure, fmt: str) -> bytes:
    """Render a figure to PNG or SVG bytes. Every figure here has a constrained layout
    or fixed margins, so it is rendered once, with no tight-box pass."""
    if fmt == "png":
        return _png(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=DPI, metadata=_reproducible_metadata(fmt))
    return buf.getvalue()


def _png(fig: Figure) -> bytes:
    """A figure as a PNG, drawn by Agg at :data:`DPI`: RGB when every pixel is opaque (as
    on the figures' white face), so that the file carries no alpha plane and the PDF no
    soft mask; RGBA otherwise. No metadata but the resolution."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    dpi = fig.dpi
    canvas = FigureCanvasAgg(fig)
    try:
        fig.dpi = DPI
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
    finally:
        fig.dpi = dpi
    opaque = bool((rgba[..., 3] == 255).all())
    image = Image.fromarray(np.ascontiguousarray(rgba[..., :3]) if opaque else np.array(rgba))
    buf = io.BytesIO()
    image.save(buf, format="png", dpi=(DPI, DPI))
    return buf.getvalue()


def _reproducible_metadata(fmt: str) -> dict[str, str | None]:
    # No creation date or tool version in the file, so that the same input gives the
    # same bytes.
    if fmt == "svg":
        return {"Date": None, "Creator": None}
    return {}


def plot_eigenvalue_search(
    search: EigenvalueSearch,
    marks: dict[str, tuple[float, float]],
    title: str = "",
) -> Figure:
    """Figs. 3-4 style: the H-, H-infinity and their ratio of each residual.

    Residual k is drawn against lambda_k, with the other eigenvalue at the first entry
    of ``marks``; a third panel maps the worse of the two ratios over the whole grid.
    ``marks`` maps a label to a (lambda_1, lambda_2) point to mark.
    """
    fig = Figure(figsize=(12, 4.2), layout="constrained")
    axes = fig.subplots(1, 3)
    grid = search.grid
    base = next(iter(marks.values()))
    styles = ["o", "s", "^", "D"]
    for k, ax in enumerate(axes[:2]):
        other = int(np.argmin(np.abs(grid - base[1 - k])))
        sel = (slice(None), other) if k == 0 else (other, slice(None))
        x = -grid
        ax.loglog(x, search.h_minus[k][sel], label="H- of g (14)")
        ax.loglog(x, search.h_inf[k][sel], label="H-inf of G_rd row (15)")
        ratio = search.ratio[k][sel]
        ax.loglog(x, ratio, "k", lw=2, label="H- / H-inf")
        for (label, point), style in zip(marks.items(), styles, strict=False):
            ax.loglog(-point[k], np.interp(-point[k], x[::-1], ratio[::-1]), style, ms=8, label=label)
        ax.set_xlabel(f"-lambda_{k + 1} [1/s]")
        ax.set_title(f"Residual {k + 1} (lambda_{2 - k} = {grid[other]:.3g})")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    worst = np.nanmin(search.ratio, axis=0)
    ax = axes[2]
    mesh = ax.pcolormesh(-grid, -grid, worst.T, shading="nearest")
    ax.set_xscale("log")
    ax.set_yscale("log")
    for (label, point), style in zip(marks.items(), styles, strict=False):
        ax.plot(-point[0], -point[1], style, ms=8, mfc="none", mec="w", mew=2, label=label)
    ax.set_xlabel("-lambda_1 [1/s]")
    ax.set_ylabel("-lambda_2 [1/s]")
    ax.set_title("Worse residual's H- / H-inf")
    fig.colorbar(mesh, ax=ax)
    ax.legend(fontsize=7)
    band = f"{search.band_hz[0]:g}-{search.band_hz[1]:g} Hz"
    fig.suptitle(f"{title} performance index over {band}; G_rd: {', '.join(search.disturbances)}")
    return fig


@functools.cache
def environment() -> jinja2.Environment:
    # Autoescape everything: names and sources come from user configs and logs. One
    # environment a process, so that each template is compiled once, not once a page
    # (compiling the report's two took longer than rendering them).
    return jinja2.Environment(
        loader=jinja2.PackageLoader("suspscan.templates", "."),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
    )


def render_design_html(
    vehicle: Vehicle,
    search: EigenvalueSearch,
    rows: list[dict[str, object]],
    figure_png: bytes,
    rule: str,
) -> str:
    """A self-contained HTML page of an eigenvalue search, the figure embedded."""
    return (
        environment()
        .get_template("design.html.j2")
        .render(
            vehicle=vehicle,
            search=search,
            rows=rows,
            rule=rule,
            figure_png=base64.b64encode(figure_png).decode("ascii"),
            version=__version__,
        )
    )


def plot_confusion(results: dict[str, dict[str, dict]], sensor: str, title: str) -> Figure:
    """Figs. 10-11 style: the confusion matrix of every kernel, cross-validated by run."""
    kernels = list(results)
    fig = Figure(figsize=(3.2 * len(kernels), 3.4), layout="constrained")
    axes = fig.subplots(1, len(kernels))
    for ax, kernel in zip(np.atleast_1d(axes), kernels, strict=True):
        cm = np.array(results[kernel][sensor]["grouped"]["confusion"])
        ax.imshow(cm, cmap="Blues")
        for (i, j), v in np.ndenumerate(cm):
            ax.text(j, i, str(v), ha="center", va="center", color="white" if v > cm.max() / 2 else "black")
        ax.set_xticks([0, 1], ["healthy", "faulty"])
        ax.set_yticks([0, 1], ["healthy", "faulty"])
        ax.set_xlabel("predicted")
        ax.set_ylabel("true")
        ax.set_title(f"{kernel}\nF0.5 = {results[kernel][sensor]['grouped']['f0_5']:.4f} (by run)", fontsize=9)
    fig.suptitle(title)
    return fig


# ---------------------------------------------------------------- the analysis report

BASELINE_STYLES = {
    "limit_check": ("limit checking", "#1f77b4"),
    "residual_threshold": ("residual threshold", "#2ca02c"),
}
"""The baselines the verdict is compared with: (label, colour) for the figures."""
BASELINE_LABELS = {
    "limit_check": "limit checking (baseline)",
    "residual_threshold": "residual threshold (baseline)",
}


def detector_styles() -> dict[str, tuple[str, str]]:
    """The detectors shaded in the figures, from the bottom band up, as (label, colour):
    the verdict detectors with a style (the registry's), then the baselines."""
    styled = {name: (d.label, d.style) for name, d in VERDICT_DETECTORS.items() if d.style}
    return styled | BASELINE_STYLES


def detector_labels() -> dict[str, str]:
    """Every detector name of the summary as people read it: the union ``verdict``, the
    verdict detectors (the registry's labels) and the baselines."""
    return {
        "verdict": "headline verdict",
        **{name: d.label for name, d in VERDICT_DETECTORS.items()},
        **BASELINE_LABELS,
    }


SHORT_NAMES = {"sprung": "body (sprung)", "unsprung": "wheel (unsprung)"}
"""The sensors in table cells."""
SENSOR_WORDS = {"sprung": "body", "unsprung": "wheel", "deflection": "ride height"}
"""The sensors in one word, beside a corner's name."""


def envelope(t: np.ndarray, x: np.ndarray, columns: int = ENVELOPE_COLUMNS) -> tuple[np.ndarray, np.ndarray]:
    """A min/max envelope of a long series for plotting: every time column keeps its
    extremes, so spikes and clipping stay visible while a one-hour log stays light."""
    if len(t) <= 2 * columns:
        return t, x
    keep = envelope_indices(t, x, columns)
    return t[keep], x[keep]


def plot_diagnosis(d: Diagnosis, rs: ReportSeries) -> Figure:
    """Figs. 12-17 style, on one time axis: raw a_s and a_u, |r1| and |r2| (scaled,
    low-passed; in colour, with the common motion out, as the SVM judges them), the
    fault indicators F_s and F_u, with flagged intervals shaded. The series are ``rs``'s
    envelopes at :data:`ENVELOPE_COLUMNS` (every sample of a short log); of ``d``, only
    the intervals, labels and per-window indicators are read."""
    # Fixed margins, not a constrained layout: its two tight-box passes over the five
    # axes took longer than drawing them, and this figure's layout never changes.
    fig = Figure(figsize=(11, 9))
    grid = fig.add_gridspec(
        5, 1, height_ratios=[1, 1, 1, 1, 0.6], left=0.075, right=0.985, top=0.965, bottom=0.06, hspace=0.12
    )
    axes = grid.subplots(sharex=True)
    env = rs.envelopes[ENVELOPE_COLUMNS]
    short = rs.n_samples <= 2 * ENVELOPE_COLUMNS  # every sample, as envelope() does (rs keeps them all)

    def drawn(name: str) -> tuple[np.ndarray, np.ndarray]:
        keep = slice(None) if short else env[name]
        return rs.time_s[keep], rs.values[name][keep]

    # The detectors that ran: the damper-command gain test only on a log with the command.
    styles = {det: style for det, style in detector_styles().items() if det in d.intervals}
    panels = [
        (axes[0], "a_s", "a_s [m/s²]", "sprung"),
        (axes[1], "a_u", "a_u [m/s²]", "unsprung"),
        (axes[2], "r1_low", "|r1| [m/s²]", "sprung"),
        (axes[3], "r2_low", "|r2| [m/s²]", "unsprung"),
    ]
    for ax, name, label, sensor in panels:
        tt, xx = drawn(name)
        ax.plot(tt, xx, lw=0.6, color="0.2")
        ax.set_ylabel(label)
        for k, (det, (_, color)) in enumerate(styles.items()):
            for a, b in d.intervals[det][sensor]:
                ax.axvspan(a, b, ymin=k / len(styles), ymax=(k + 1) / len(styles), color=color, alpha=0.25, lw=0)
        if d.truth:
            for a, _ in d.truth.get(sensor, []):
                ax.axvline(a, color="k", ls="--", lw=0.8)
        ax.grid(alpha=0.3)
    for name, ax in zip(("r1", "r2"), axes[2:4], strict=True):
        tt, xx = drawn(name)
        ax.plot(tt, xx, lw=0.9, color="#1f77b4")
    ax = axes[4]
    ft = d.features.time_s
    if len(ft):
        # No line while a residual warms up: it is not decided there, not healthy.
        shown = np.where(d.features.valid, d.indicators, np.nan)
        for k, (shift, color, label) in enumerate(((1.5, styles["svm"][1], "F_s"), (0.0, "#9467bd", "F_u"))):
            step_through_corners(ax, ft, shown[:, k] + shift, color=color, label=label)
    ax.set_yticks([0, 1, 1.5, 2.5], ["F_u=0", "F_u=1", "F_s=0", "F_s=1"], fontsize=7)
    ax.set_xlabel("time from the first message [s]")
    handles = [matplotlib.patches.Patch(color=c, alpha=0.4, label=f"{n} interval") for n, c in styles.values()]
    handles.append(matplotlib.lines.Line2D([], [], color="#1f77b4", label="|r| as judged, common motion out"))
    if d.truth:
        handles.append(matplotlib.lines.Line2D([], [], color="k", ls="--", label="labelled fault onset"))
    # Above the axes, so that it covers no interval.
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 1.0), fontsize=7, ncol=len(handles))
    return fig


def step_corners(y: np.ndarray) -> np.ndarray:
    """The indices of ``y`` that a post-step line of it turns at: the first, each
    change of value (NaN, a gap, counts as a value) and the last. The step through only
    these is the same line: each other point only continues the level before it."""
    if len(y) <= 2:
        return np.arange(len(y))
    same = (y[1:] == y[:-1]) | (np.isnan(y[1:]) & np.isnan(y[:-1]))
    keep = np.r_[True, ~same[:-1], True]
    return np.flatnonzero(keep)


def step_through_corners(ax: Any, x: np.ndarray, y: np.ndarray, **style: Any) -> None:
    """``ax.step(x, y, where="post")`` drawn through the step's corners only
    (:func:`step_corners`): the same pixels from far fewer vertices, snapped as the
    step through every point would be (Agg snaps a rectilinear path of at most 1024
    vertices to the pixel grid; a step through n points has 2n - 1)."""
    keep = step_corners(y)
    ax.step(x[keep], y[keep], where="post", snap=2 * len(x) - 1 <= 1024, **style)


def _summary_intervals(d: Diagnosis, rs: ReportSeries) -> list[dict[str, Any]]:
    """Every detector's flagged intervals of a corner, in time order, with the peak
    scaled residual in each [m/s^2] (``rs.peaks``)."""
    from suspscan.datatypes import SENSORS

    intervals = []
    for det in [name for name in [*VERDICT_DETECTORS, *BASELINE_STYLES] if name in d.intervals]:
        for sensor in SENSORS:
            for (a, b), peak in zip(d.intervals[det][sensor], rs.peaks[det][sensor], strict=True):
                intervals.append(
                    {
                        "sensor": sensor,
                        "detector": det,
                        "in_verdict": det in VERDICT_DETECTORS,
                        "start_s": a,
                        "end_s": b,
                        "duration_s": b - a,
                        "peak_scaled_residual": peak,
                    }
                )
    intervals.sort(key=lambda i: (i["start_s"], i["sensor"], i["detector"]))
    return intervals


def _summary_sensor(d: Diagnosis, rs: ReportSeries, sensor: str) -> dict[str, Any]:
    """One sensor's entry in a corner's summary: its verdict, kind, onset and coverage."""
    v = d.verdicts[sensor]
    return {
        "name": SENSOR_NAMES[sensor],
        "status": v.status,
        "verdict": verdict_text(v, rs.last_s),  # the grid's last time: d.duration_s
        "advice": advice(v.kind) if v.status == "fault" else None,
        "undecided_reason": v.undecided_reason,
        "faulty": d.faulty(sensor),
        "detected_by": list(v.detected_by),
        "onset_s": v.onset_s,
        "onset_uncertainty_s": v.onset_uncertainty_s,
        "onset_utc": _utc(d.log.first_ns, v.onset_s),
        "first_detection_s": v.first_detection_s,
        "first_detection_utc": _utc(d.log.first_ns, v.first_detection_s),
        "kind": v.kind,
        "size": v.size,
        "size_unit": v.size_unit,
        "coverage": {
            "decided": [[a, b] for a, b in v.decided],
            "decided_s": v.decided_s,
            "fraction": v.decided_fraction,
        },
        "svm_intervals": len(d.intervals["svm"][sensor]),
        "limit_check_flagged": bool(d.intervals["limit_check"][sensor]),
        "residual_threshold_flagged": bool(d.intervals["residual_threshold"][sensor]),
    }


def corner_summary(
    d: Diagnosis, check: VehicleCheck, ride_height: np.ndarray | None = None, rs: ReportSeries | None = None
) -> dict[str, Any]:
    """One corner's part of the JSON summary (its entry in ``corners`` of
    ``suspscan.summary/3``, documented in the README): the diagnosis ``d``, the
    vehicle ``check`` of its quarter car, and the corner's ride height on ``d``'s grid
    [m] where it has one (for the sliding-mode observer of the methods compared). ``rs``:
    ``d``'s :func:`~suspscan.diagnosis.series.report_series`, when already built. Of the
    whole-log arrays only the methods compared read any (they run on them)."""
    from suspscan.datatypes import SENSORS
    from suspscan.diagnosis.series import report_series

    if rs is None:
        rs = d.series or report_series(d)
    intervals = _summary_intervals(d, rs)
    sensors = {sensor: _summary_sensor(d, rs, sensor) for sensor in SENSORS}
    v = d.vehicle
    return {
        "log": {
            "path": d.log.path,
            "format": d.log.format,
            "duration_s": rs.n_samples / rs.sample_rate if rs.sample_rate else 0.0,
            "sample_rate_hz": d.signals.sample_rate,
            "channels": dict(d.signals.channels),
            "time_source": d.signals.time_source,
            "start_utc": _utc(d.log.first_ns, 0.0),
        },
        "vehicle": {
            "name": v.name,
            "description": v.description,
            "source": v.source,
            "params": [{"symbol": s, "quantity": q, "value": val, "unit": u} for s, q, val, u in v.parameters()],
            "findings": [f.__dict__ for f in check.findings],
        },
        "model": {
            "id": d.evaluator.model_id,
            "sha256": d.evaluator.sha256,
            "vehicles": list(d.evaluator.vehicles),
            "extrapolating": bool(d.model_warnings),
            "warmup_s": dict(zip(SENSORS, d.feature_pipeline.warmup_s, strict=True)),
            "segment_warmups_s": [list(w) for w in d.warmups_s],
        },
        "sensors": sensors,
        "intervals": intervals,
        "comparison": [
            {
                "detector": det,
                **{s: {"flagged": bool(d.intervals[det][s]), "first_s": d.first_detection(s, det)} for s in SENSORS},
            }
            for det in ("verdict", *detector_styles())
            if det in d.intervals
        ],
        "metrics": d.metrics,
        "methods_compared": methods_compared(d, ride_height),
        "warnings": list(d.warnings),
        **_damper_gain_part(d),
    }


def _damper_gain_part(d: Diagnosis) -> dict[str, Any]:
    """``damper_gain`` of a corner whose log carries the damper command (added within
    ``suspscan.summary/3``); nothing for a log without, whose summary stays as it was."""
    from suspscan.diagnosis.damper_gain import damper_gain_summary

    test = d.verdict_input.prepared.get("damper_gain") if d.verdict_input else None
    damper = d.verdict_input.context.damper if d.verdict_input else None
    if test is None or damper is None:
        return {}
    return {"damper_gain": damper_gain_summary(test, damper.channel, d.intervals.get("damper_gain", {}))}


STREAMED_NOT_COMPARED = (
    "the log was analysed in pieces (a long MCAP log), and the methods compared read it whole; "
    "give --no-stream to compare them"
)
"""Why a streamed analysis has no methods compared."""


def methods_compared(d: Diagnosis, ride_height: np.ndarray | None = None) -> dict[str, Any]:
    """The methods of the paper's comparison on this corner, each at the calibrated
    false-alarm budget: per method and covered sensor, flagged or not and the first
    flag [s], and the metrics against the log's labels; ``notes`` on methods not run;
    or, in ``not_run``, why none was."""
    from suspscan.diagnosis.comparison import METHODS, compare
    from suspscan.diagnosis.evaluator import ModelError

    if d.streamed:
        return {"budget_per_h": None, "not_run": STREAMED_NOT_COMPARED, "notes": [], "methods": []}
    try:
        c = compare(d, ride_height)
    except ModelError as err:
        return {"budget_per_h": None, "not_run": str(err), "notes": [], "methods": []}
    rows = []
    for name, spans in c.intervals.items():
        m = METHODS[name]
        rows.append({
            "method": name,
            "label": m.label,
            "reference": m.reference,
            "sensors": {s: {"flagged": bool(v), "first_s": c.first_detection(name, s),
                            "metrics": (c.metrics or {}).get(name, {}).get(s)} for s, v in spans.items()},
        })  # fmt: skip
    return {"budget_per_h": c.thresholds.budget_per_h, "not_run": None, "notes": c.notes, "methods": rows}


EARLIEST_ABSOLUTE_NS = 946_684_800 * 10**9
"""2000-01-01T00:00:00Z: earlier log times count from a boot or a run start, not from
the epoch, and get no wall-clock time. [ns]"""


def _utc(first_ns: int, t_s: float | None) -> str | None:
    """The wall-clock time (ISO 8601, UTC, ms) of a time from the log's first message,
    when the log's times are absolute; else None."""
    if t_s is None or first_ns < EARLIEST_ABSOLUTE_NS:
        return None
    ns = first_ns + int(round(t_s * 1e9))
    stamp = datetime.datetime.fromtimestamp(ns // 10**9, datetime.timezone.utc)
    return stamp.strftime("%Y-%m-%dT%H:%M:%S") + f".{(ns % 10**9) // 10**6:03d}Z"


def decisions_start(model: dict[str, Any]) -> str:
    """When decisions start in a segment, in words, for the HTML and the PDF."""
    design = model["warmup_s"]
    bound = f"at most {design['sprung']:.1f} s (body) and {design['unsprung']:.1f} s (wheel)"
    starts = [max(w) for w in model["segment_warmups_s"]]
    if not starts:
        return f"Decisions start {bound} into a segment."
    span = f"{starts[0]:.2f} s" if len(starts) == 1 else f"{min(starts):.2f}-{max(starts):.2f} s"
    segments = "the log" if len(starts) == 1 else f"each of {len(starts)} segments"
    return f"Decisions start {span} into {segments}, once the observer's fitted start settles ({bound})."


def time_reference(s: dict[str, Any]) -> str:
    """The one sentence that says what every time in a report counts from."""
    start = s["log"]["start_utc"]
    if start is None:
        return "Times are seconds from the log's first message; the log's stamps are not wall-clock times."
    return f"Times are seconds from the log's first message, at {utc_words(start)}."


def wall_clock(sensor: dict[str, Any]) -> str | None:
    """A summary sensor's onset and first detection as wall-clock times, in words; None
    when the log's stamps are not wall-clock times."""
    when = [
        f"{label} {utc_words(sensor[key])}"
        for label, key in (("onset", "onset_utc"), ("first detection", "first_detection_utc"))
        if sensor[key]
    ]
    return f"Wall clock: {'; '.join(when)}." if when else None


def utc_words(stamp: str) -> str:
    """An ISO 8601 UTC stamp as people read it: ``2023-11-14 22:13:20.000 UTC``."""
    return stamp.replace("T", " ").removesuffix("Z") + " UTC"


def zoom_figures(d: Diagnosis, rs: ReportSeries) -> list[tuple[str, bytes]]:
    """A (caption, PNG) per zoom of ``rs`` (the verdict intervals, in time order: the
    longest :data:`~suspscan.diagnosis.series.MAX_ZOOMS`), the first caption saying so
    when there are more."""
    total = sum(len(per) for per in d.intervals["verdict"].values())
    out = []
    for z in rs.zooms:
        sensor, a, b = z.sensor, z.start_s, z.end_s
        names = [
            VERDICT_DETECTORS[name].label
            for name in VERDICT_DETECTORS
            if any(x <= b and y >= a for x, y in d.intervals.get(name, {}).get(sensor, []))
        ]
        caption = f"{SENSOR_NAMES[sensor]}: {a:.2f}-{b:.2f} s, flagged by {', '.join(names)}"
        if b - a > MAX_ZOOM_S:
            caption += f" (its first {MAX_ZOOM_S:g} s)"
        out.append((caption, figure_bytes(plot_zoom(rs, z, d.verdicts[sensor]), "png")))
    if total > len(rs.zooms):
        out[0] = (f"The longest {len(rs.zooms)} of {total} flagged intervals are shown. " + out[0][0], out[0][1])
    return out


def plot_zoom(rs: ReportSeries, zoom: Zoom, v: SensorVerdict) -> Figure:
    """One flagged interval at full resolution, ``ZOOM_PAD_S`` either side: both raw
    accelerations and the flagged sensor's judged residual, the interval (its shown
    part) shaded, and the sensor's verdict ``v``'s estimated onset."""
    start_s, end_s = zoom.start_s, zoom.shown_end_s
    sel = rs.rows(zoom.lo, zoom.hi)  # every sample of the padded span
    k = 0 if zoom.sensor == "sprung" else 1
    # Fixed margins, as plot_diagnosis: up to MAX_ZOOMS of these a PDF, and a constrained
    # layout's passes cost more than drawing one.
    fig = Figure(figsize=(10, 3.6))
    axes = fig.add_gridspec(3, 1, left=0.085, right=0.985, top=0.955, bottom=0.135, hspace=0.12).subplots(sharex=True)
    series = [
        (rs.values["a_s"][sel], "a_s [m/s²]"),
        (rs.values["a_u"][sel], "a_u [m/s²]"),
        (rs.values[f"r{k + 1}"][sel], f"|r{k + 1}| judged [m/s²]"),
    ]
    t = rs.time_s[sel]
    for ax, (x, label) in zip(axes, series, strict=True):
        ax.plot(t, x, lw=0.6, color="0.2")
        ax.axvspan(start_s, end_s, color=VERDICT_DETECTORS["svm"].style, alpha=0.2, lw=0)
        if v.onset_s is not None and start_s - ZOOM_PAD_S <= v.onset_s <= end_s:
            ax.axvline(v.onset_s, color="k", ls="--", lw=0.8)
            ax.axvspan(v.onset_s - v.onset_uncertainty_s, v.onset_s + v.onset_uncertainty_s, color="0.5", alpha=0.2)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time from the first message [s]; dashed: estimated onset, grey: its 95 % interval")
    return fig


PAPER = ("a4", "letter")
"""The PDF's paper sizes (:mod:`suspscan.report.pdf`)."""
