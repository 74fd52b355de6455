"""The typeset PDF report: a title block, the verdicts in colour, the figures, a zoom on
each flagged interval, the tables, page numbers; A4 or Letter.

Built with reportlab's page layout (platypus). The text is real text in an embedded
DejaVu Sans (shipped with matplotlib), so it is selectable and searchable and carries
m/s², √Hz and ±. Everything from a log or a config is escaped before it reaches
reportlab's paragraph markup.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from typing import Any
from xml.sax.saxutils import escape

import matplotlib
from reportlab import rl_config
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4, LETTER
from reportlab.lib.styles import ParagraphStyle
from reportlab.lib.units import mm
from reportlab.lib.utils import ImageReader
from reportlab.pdfbase import pdfmetrics
from reportlab.pdfbase.ttfonts import TTFont
from reportlab.pdfgen.canvas import Canvas
from reportlab.platypus import Image, KeepTogether, PageBreak, Paragraph, SimpleDocTemplate, Spacer, Table, TableStyle

from suspscan.diagnosis.layout import TABLE_NOTE
from suspscan.report.common import SENSOR_WORDS, SHORT_NAMES, detector_labels, wall_clock

PAGES = {"a4": A4, "letter": LETTER}
STATUS_COLOURS = {
    "ok": ("#e3f4e3", "#2e7d32"),
    "fault": ("#fde4e4", "#c62828"),
    "undecided": ("#fff4d6", "#b7791f"),
}
MARGIN = 16 * mm


def _fonts() -> tuple[str, str]:
    """DejaVu Sans, regular and bold, registered once from matplotlib's own copy."""
    if "DejaVuSans" not in pdfmetrics.getRegisteredFontNames():
        folder = os.path.join(matplotlib.get_data_path(), "fonts", "ttf")
        pdfmetrics.registerFont(TTFont("DejaVuSans", os.path.join(folder, "DejaVuSans.ttf")))
        pdfmetrics.registerFont(TTFont("DejaVuSans-Bold", os.path.join(folder, "DejaVuSans-Bold.ttf")))
    return "DejaVuSans", "DejaVuSans-Bold"


def _styles() -> dict[str, ParagraphStyle]:
    regular, bold = _fonts()
    body = ParagraphStyle("body", fontName=regular, fontSize=9, leading=11.5)
    return {
        "title": ParagraphStyle("title", parent=body, fontName=bold, fontSize=16, leading=20, spaceAfter=4),
        "h2": ParagraphStyle("h2", parent=body, fontName=bold, fontSize=11.5, leading=14, spaceBefore=8, spaceAfter=4),
        "body": body,
        "small": ParagraphStyle("small", parent=body, fontSize=7.5, leading=9.5, textColor=colors.HexColor("#555555")),
        "cell": ParagraphStyle("cell", parent=body, fontSize=7.5, leading=9),
        "verdict": ParagraphStyle("verdict", parent=body, fontSize=10.5, leading=13.5),
    }


def _p(text: object, style: ParagraphStyle) -> Paragraph:
    return Paragraph(escape(str(text)), style)


MAX_CELL = 400
"""A table cell shows at most this many characters (a row must fit on a page); the JSON
summary has the whole text."""


def _cell(text: object) -> str:
    text = str(text)
    return text if len(text) <= MAX_CELL else text[: MAX_CELL - 1] + "…"


def _table(rows: list[list[object]], style: ParagraphStyle, widths: list[float] | None = None) -> Table:
    """A grid with a grey header row; every cell an escaped paragraph, so long text wraps."""
    cells = [[c if isinstance(c, Paragraph) else _p(_cell(c), style) for c in row] for row in rows]
    table = Table(cells, colWidths=widths, repeatRows=1, hAlign="LEFT")
    table.setStyle(
        TableStyle(
            [
                ("GRID", (0, 0), (-1, -1), 0.4, colors.HexColor("#bbbbbb")),
                ("BACKGROUND", (0, 0), (-1, 0), colors.HexColor("#eeeeee")),
                ("VALIGN", (0, 0), (-1, -1), "TOP"),
                ("TOPPADDING", (0, 0), (-1, -1), 1.5),
                ("BOTTOMPADDING", (0, 0), (-1, -1), 1.5),
            ]
        )
    )
    return table


def _image(png: bytes, width: float, max_height: float | None = None) -> Image:
    """A PNG at ``width``, or smaller to stay within ``max_height``, its aspect kept."""
    w, h = ImageReader(io.BytesIO(png)).getSize()
    scale = min(width / w, (max_height or float("inf")) / h)
    return Image(io.BytesIO(png), width=w * scale, height=h * scale)


def _verdict_box(sensor: dict[str, Any], st: dict[str, ParagraphStyle], width: float) -> Table:
    fill, edge = STATUS_COLOURS[sensor["status"]]
    lines = [Paragraph(f"<b>{escape(sensor['name'])}: {escape(sensor['verdict'])}</b>", st["verdict"])]
    if when := wall_clock(sensor):
        lines.append(_p(when, st["small"]))
    if sensor["advice"]:
        lines.append(_p(f"What to check next (guidance, not a finding): {sensor['advice']}.", st["body"]))
    box = Table([[lines]], colWidths=[width])
    box.setStyle(
        TableStyle(
            [
                ("BACKGROUND", (0, 0), (-1, -1), colors.HexColor(fill)),
                ("BOX", (0, 0), (-1, -1), 1.5, colors.HexColor(edge)),
                ("LEFTPADDING", (0, 0), (-1, -1), 8),
                ("TOPPADDING", (0, 0), (-1, -1), 6),
                ("BOTTOMPADDING", (0, 0), (-1, -1), 6),
            ]
        )
    )
    return box


def _first_s(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


@dataclass(frozen=True)
class CornerPages:
    """What a corner's pages show besides its summary: the whole-log figure, a (caption,
    PNG) per zoomed interval, and the sentences on what the times count from and when
    decisions start."""

    figure_png: bytes
    zooms: list[tuple[str, bytes]]
    time_reference: str
    decisions_start: str


def _detector_tables(s: dict[str, Any], st: dict[str, Any]) -> list[Any]:
    """The flagged intervals, the comparison of the detectors and, for a labelled log, each
    detector scored against the labels."""
    story: list[Any] = []
    story.append(_p(f"Flagged intervals ({len(s['intervals'])})", st["h2"]))
    rows: list[list[object]] = [["Sensor", "Detector", "Start [s]", "End [s]", "Duration [s]", "Peak residual [m/s²]"]]
    rows += [
        [
            SHORT_NAMES[i["sensor"]],
            detector_labels()[i["detector"]],
            f"{i['start_s']:.2f}",
            f"{i['end_s']:.2f}",
            f"{i['duration_s']:.2f}",
            f"{i['peak_scaled_residual']:.3f}",
        ]
        for i in s["intervals"]
    ]
    story.append(_table(rows, st["cell"]) if s["intervals"] else _p("No detector flagged anything.", st["body"]))

    story.append(_p("Comparison of the detectors", st["h2"]))
    rows = [["Detector", "Body: flagged", "Body: first [s]", "Wheel: flagged", "Wheel: first [s]"]]
    rows += [
        [
            detector_labels()[c["detector"]],
            "yes" if c["sprung"]["flagged"] else "no",
            _first_s(c["sprung"]["first_s"]),
            "yes" if c["unsprung"]["flagged"] else "no",
            _first_s(c["unsprung"]["first_s"]),
        ]
        for c in s["comparison"]
    ]
    story.append(_table(rows, st["cell"]))
    story += _methods_table(s["methods_compared"], st)
    if s["metrics"]:
        story.append(_p("Against the log's labels", st["h2"]))
        rows = [["Detector", "Sensor", "F0.5", "False alarms", "Delays [s]", "Missed"]]
        rows += [
            [
                detector_labels()[det],
                SHORT_NAMES[sensor],
                f"{m['f0_5']:.3f}",
                m["false_alarms"],
                ", ".join(f"{x:.2f}" for x in m["delays_s"]) or "-",
                f"{m['missed']}/{m['faults']}",
            ]
            for det, per in s["metrics"].items()
            for sensor, m in per.items()
        ]
        story.append(_table(rows, st["cell"]))

    return story


def _methods_table(mc: dict[str, Any], st: dict[str, Any]) -> list[Any]:
    """The methods of the paper's comparison at one false-alarm budget."""
    story: list[Any] = [_p("Methods compared at one false-alarm budget", st["h2"])]
    if mc["not_run"]:
        return [*story, _p(f"Not run: {mc['not_run']}", st["body"])]
    budget = f"Each threshold is calibrated for {mc['budget_per_h']:g} false alarms per hour per sensor"
    story.append(_p(f"{budget} on the same healthy drives; n/a where a method does not cover the sensor.", st["body"]))
    story += [_p(f"Note: {note}", st["body"]) for note in mc.get("notes", [])]
    sensors = ("sprung", "unsprung", "deflection")
    rows: list[list[object]] = [
        ["Method", "Reference", *(f"{SENSOR_WORDS[x].capitalize()}: first [s]" for x in sensors)]
    ]
    for m in mc["methods"]:
        cells = []
        for x in sensors:
            e = m["sensors"].get(x)
            cells.append("n/a" if e is None else (_first_s(e["first_s"]) if e["flagged"] else "-"))
        rows.append([m["label"], m["reference"], *cells])
    return [*story, _table(rows, st["cell"])]


def corner_story(s: dict[str, Any], parts: CornerPages, page: tuple[float, float]) -> list[Any]:
    """The pages of one corner, from its entry ``s`` in the summary's ``corners``."""
    st = _styles()
    width = page[0] - 2 * MARGIN
    log, vehicle, model = s["log"], s["vehicle"], s["model"]
    story: list[Any] = []
    story.append(
        _table(
            [
                ["Log", f"{log['path']} ({log['format']}, {log['duration_s']:.1f} s, {log['sample_rate_hz']:.6g} Hz)"],
                ["Body channel", log["channels"]["sprung"]],
                ["Wheel channel", log["channels"]["unsprung"]],
                ["Vehicle", f"{vehicle['name']}: {vehicle['description']}"],
                [
                    "Model",
                    f"{model['id']} (sha256 {model['sha256'][:16]}...)"
                    + ("; extrapolating to this vehicle" if model["extrapolating"] else ""),
                ],
            ],
            st["cell"],
            [26 * mm, width - 26 * mm],
        )
    )
    story += [Spacer(1, 4), _p(parts.time_reference, st["small"]), Spacer(1, 6)]
    for sensor in s["sensors"].values():
        story += [_verdict_box(sensor, st, width), Spacer(1, 5)]
    story += [_p(parts.decisions_start, st["small"]), _p("Signals, residuals and fault indicators", st["h2"])]
    story.append(_image(parts.figure_png, width, 0.47 * page[1]))

    story.append(PageBreak())
    story += _detector_tables(s, st)
    story.append(_p("Vehicle parameters (Table I) and findings", st["h2"]))
    rows = [["Symbol", "Quantity", "Value", "Unit"]]
    rows += [[p["symbol"], p["quantity"], f"{p['value']:g}", p["unit"]] for p in vehicle["params"]]
    story.append(_table(rows, st["cell"], [22 * mm, 80 * mm, 28 * mm, 25 * mm]))
    findings = [f"{f['level']}: {f['message']}" for f in vehicle["findings"]]
    story += [_p(x, st["body"]) for x in findings] or [_p("The vehicle check found nothing to report.", st["body"])]
    story.append(_p("Warnings", st["h2"]))
    story += [_p(w, st["body"]) for w in s["warnings"]] or [_p("None.", st["body"])]

    if parts.zooms:
        story += [PageBreak(), _p("Flagged intervals, zoomed (±5 s around each)", st["h2"])]
        story += [
            KeepTogether([_p(caption, st["body"]), _image(png, width), Spacer(1, 6)]) for caption, png in parts.zooms
        ]
    return story


def _document(story: list[Any], page: tuple[float, float], version: str, log_path: str) -> bytes:
    """The PDF of a story, with "page k of n" footers."""
    buf = io.BytesIO()
    footer = f"suspscan {version} · {log_path}"
    doc = SimpleDocTemplate(
        buf,
        pagesize=page,
        leftMargin=MARGIN,
        rightMargin=MARGIN,
        topMargin=MARGIN,
        bottomMargin=MARGIN,
        title=f"suspscan: {log_path}",
        author="suspscan",
        invariant=True,  # no creation date or random id: the same summary gives the same bytes
    )
    # Binary streams, not ASCII85 text: reportlab encodes that in pure Python (without its
    # optional C accelerator), which took longer than the rest of the PDF on an hour's
    # figures; a PDF is a binary file either way, and 25 % smaller so.
    a85 = rl_config.useA85
    try:
        rl_config.useA85 = 0
        doc.build(story, canvasmaker=_numbered(footer[:110], page[0]))
    finally:
        rl_config.useA85 = a85
    return buf.getvalue()


def render_pdf(
    s: dict[str, Any],
    corners: dict[str, CornerPages],
    overview_png: bytes | None = None,
    parity_png: bytes | None = None,
    paper: str = "a4",
) -> bytes:
    """The PDF report of a summary ``s`` (``suspscan.summary/3``): the log and the top
    view; with more than one corner every sensor's verdict and the parity check; then
    each corner's pages (:func:`corner_story`)."""
    st = _styles()
    page = PAGES[paper]
    width = page[0] - 2 * MARGIN
    many = len(s["corners"]) > 1
    story: list[Any] = [_p(f"Suspension accelerometer diagnosis: {s['vehicle']['name']}", st["title"])]
    story.append(
        _table(
            [
                ["Log", f"{s['log']['path']} ({s['log']['format']})"],
                ["Analysed", f"{s['generated_at']} by suspscan {s['suspscan_version']}"],
            ],
            st["cell"],
            [26 * mm, width - 26 * mm],
        )
    )
    if overview_png is not None:
        story += [Spacer(1, 6), _image(overview_png, 0.5 * width, 0.45 * page[1])]
    if many or s["checked_alone"]:  # a sensor checked alone has no corner pages: the table says its status
        rows: list[list[object]] = [["Corner", "Sensor", "Status", "Verdict", "Judged by"]]
        rows += [
            [v["corner"], SENSOR_WORDS[v["sensor"]], v["status"].upper(), v["verdict"], v["judged_by"]]
            for v in s["sensors"].values()
        ]
        story += [Spacer(1, 6), _table(rows, st["cell"], [14 * mm, 14 * mm, 20 * mm, width - 78 * mm, 30 * mm])]
        story.append(_p("Cross-corner parity check", st["h2"]))
        p = s["parity"]
        if p is None:
            story.append(_p("Not run: it needs four body sensors.", st["body"]))
        else:
            flagged = "; ".join(
                f"{i['start_s']:.2f}-{i['end_s']:.2f} s on the {i['isolated_corner']} body sensor"
                for i in p["intervals"]
            )
            story.append(
                _p(
                    f"Limit {p['limit']} m/s², peak {p['peak_level']:.3f} m/s². Flagged: {flagged or 'none'}.",
                    st["body"],
                )
            )
            if parity_png is not None:
                story.append(_image(parity_png, width))
    for name, parts in corners.items():
        if many:
            story += [PageBreak(), _p(f"Corner {name}", st["title"])]
        story += corner_story(s["corners"][name], parts, page)
    story += layout_story(s["layout"], st, width)
    return _document(story, page, s["suspscan_version"], s["log"]["path"])


def layout_story(layout: list[dict[str, Any]], st: dict[str, Any], width: float) -> list[Any]:
    """The layout table: every sensor against every fault kind, what finds it and
    whether it names the sensor (the summary's ``layout``)."""
    rows: list[list[object]] = [["Sensor", "Fault kind", "Found by", "Isolated"]]
    for r in layout:
        found = ", ".join(r["detectors"]) or "not detected"
        isolated = ("yes" if r["isolated"] else "no: one of several") if r["detectors"] else "-"
        rows.append([f"{r['corner']}.{r['sensor']}", r["kind"], found, isolated])
    return [
        PageBreak(),
        _p("What this layout can decide", st["h2"]),
        _p(TABLE_NOTE, st["body"]),
        _table(rows, st["cell"], [30 * mm, 22 * mm, width - 82 * mm, 30 * mm]),
    ]


def _numbered(footer: str, page_width: float) -> type[Canvas]:
    """A canvas that holds its pages until the end, so that each footer can say
    "page k of n"."""

    class NumberedCanvas(Canvas):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self._held: list[dict[str, Any]] = []

        def showPage(self) -> None:
            self._held.append(dict(self.__dict__))
            self._startPage()

        def save(self) -> None:
            for k, state in enumerate(self._held, 1):
                self.__dict__.update(state)
                self.saveState()
                self.setFont(_fonts()[0], 7.5)
                self.drawString(MARGIN, 9 * mm, footer)
                self.drawRightString(page_width - MARGIN, 9 * mm, f"page {k} of {len(self._held)}")
                self.restoreState()
                super().showPage()
            super().save()

    return NumberedCanvas
