"""The explorable HTML report: one self-contained file with a zoomable, pannable Bokeh
plot of the signals, the judged residuals and the fault indicators, the intervals
shaded, and a table of intervals that zooms the plot to each.

What the plot holds, so that a one-hour log stays light:

- every sample within :data:`~suspscan.diagnosis.series.DETAIL_PAD_S` of a flagged
  interval of the verdict; of a long interval, its first and last
  :data:`~suspscan.diagnosis.series.DETAIL_EDGE_S` (a 30-minute bias keeps its onset and
  its end, not 30 minutes of samples); the longest
  :data:`~suspscan.diagnosis.series.MAX_DETAIL` intervals, as long as they hold
  :data:`~suspscan.diagnosis.series.MAX_DETAIL_POINTS` samples in all (intervals whose
  windows overlap, of either sensor, count as one, and their seconds once);
- elsewhere, the minimum and the maximum sample of each of
  :data:`~suspscan.diagnosis.series.PLOT_COLUMNS` equal time columns, in their order, so
  that spikes and clipping stay visible.

Both are chosen in :mod:`suspscan.diagnosis.series` and drawn from the corner's
:class:`~suspscan.diagnosis.series.ReportSeries`, as the static figure and the PDF's zooms
are.

Every point drawn is a real sample. The samples travel compressed: times as microsecond
steps and values as 16-bit steps (their low bytes, then their high bytes), deflated and
base64-encoded. A series whose values lie on a grid (a converter's step: :func:`resolution`)
is coded in that step, exactly; any other, each block of :data:`CHUNK` points in
:data:`LEVELS` levels of its own range. The page inflates them with the
browser's own ``DecompressionStream``. Bokeh's JavaScript (:func:`bokeh_js`) is embedded
in the page (no network), or, in a batch, written once to the batch folder
(:func:`write_bokeh_asset`) and loaded by each page from there. No string from the log or
the config reaches the plot, and the template escapes the rest.
"""

from __future__ import annotations

import base64
import functools
import hashlib
import json
import re
import uuid
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.diagnosis.series import DETAIL_EDGE_S, DETAIL_PAD_S, PLOT_COLUMNS, PLOT_SERIES, ReportSeries
from suspscan.diagnosis.types import Diagnosis
from suspscan.report.common import BASELINE_STYLES, detector_labels, detector_styles

SERIES = PLOT_SERIES
"""The sample-rate series of the plot: raw accelerations and the judged residuals' |r|."""
CHUNK = 4096
"""Points per quantisation block."""
NAN_CODE = -32768
"""The 16-bit code of a missing value (a gap, a warm-up)."""
LEVELS = 65534
"""Codes of a block's range (-32767 to 32767): NAN_CODE is the 65 536th."""
GRID_TOLERANCE = 1e-3
"""A series is on a grid when every value is within this fraction of a step of it: the
page then draws each sample to within a thousandth of the log's own resolution."""
MAX_GRID_STEPS = 2**24
"""At most this many steps of a grid over a series' range: float64 then places a value
on it to 2^-28 of a step, far within GRID_TOLERANCE (a series of continuous values, whose
smallest difference is far finer, has none)."""
COLOURS = {
    "verdict": detector_styles()["svm"][1],
    **{name: colour for name, (_, colour) in BASELINE_STYLES.items()},
}
"""The shaded detectors, from the bottom third up, in the static figure's colours."""
BOKEH_COMPONENTS = ("bokeh",)
"""The parts of BokehJS the plot needs: its core (no widgets, tables, WebGL or MathJax).
The tests check it against Bokeh's own bundle for a real plot."""
ASSETS = "assets"
"""The batch folder's subfolder of shared files."""


@functools.cache
def bokeh_js() -> str:
    """BokehJS for the plot as one script's text; built once a process (the same for
    every page)."""
    from bokeh.resources import Resources

    return "\n;\n".join(Resources(mode="inline", components=list(BOKEH_COMPONENTS)).js_raw) + "\n"


def inline_js() -> str:
    """:func:`bokeh_js` as a ``<script>`` element of a self-contained page."""
    return "<script>" + bokeh_js().replace("</script", "<\\/script") + "</script>\n"


@functools.cache
def bokeh_asset_name() -> str:
    """The shared file's name: Bokeh's version and a hash of the text, so that a page
    always loads the script it was written with, and a new one never replaces it."""
    import bokeh

    digest = hashlib.sha256(bokeh_js().encode()).hexdigest()[:12]
    return f"bokeh-{bokeh.__version__}-{digest}.min.js"


def write_bokeh_asset(folder: Path) -> str:
    """Write :func:`bokeh_js` once into ``folder/assets/`` (atomically; left alone when
    it is already there, whole) and return its path relative to ``folder``."""
    from suspscan.files import write_atomic

    rel = f"{ASSETS}/{bokeh_asset_name()}"
    path = Path(folder) / rel
    data = bokeh_js().encode()
    try:
        current = path.stat().st_size == len(data) and path.read_bytes() == data
    except OSError:
        current = False
    if not current:
        # Another batch writing the same folder writes the same bytes: the last rename wins.
        write_atomic(path, data)
    return rel


def plot_series(rs: ReportSeries) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The points to draw, of ``rs``: times [s] and each of :data:`SERIES` [m/s^2] at the
    plot's detail and its envelopes at :data:`PLOT_COLUMNS`, a NaN row between segments
    so that no line bridges a gap."""
    keep = np.zeros(len(rs.index), dtype=bool)
    for lo, hi in rs.detail:
        keep[rs.rows(lo, hi)] = True
    env = rs.envelopes[PLOT_COLUMNS]
    for name in SERIES:
        keep[env[name]] = True
    rows = np.flatnonzero(keep)
    t = rs.time_s[rows]
    breaks = np.flatnonzero(np.diff(rs.segment[rows]) != 0) + 1  # the first row of a new segment
    times = np.insert(t, breaks, 0.5 * (t[breaks - 1] + t[breaks]) if breaks.size else [])
    values = {name: np.insert(rs.values[name][rows].astype(float), breaks, np.nan) for name in SERIES}
    return times, values


def resolution(x: np.ndarray) -> float | None:
    """The step of the grid that every finite value of ``x`` lies on (a converter's least
    significant bit, a DBC signal's factor, a CSV's last decimal) [units of ``x``]; None
    when they are not on one (within :data:`GRID_TOLERANCE` of a step), or not on one of
    at most :data:`MAX_GRID_STEPS` steps over their range."""
    u = np.unique(x[np.isfinite(x)])
    if len(u) < 2:
        return None
    span = float(u[-1] - u[0])
    step = float(np.diff(u).min())
    if span / step > MAX_GRID_STEPS:
        return None
    # The span over its whole number of steps: one difference carries its two values' rounding.
    step = span / round(span / step)
    k = (u - u[0]) / step
    return step if float(np.abs(k - np.round(k)).max()) <= GRID_TOLERANCE else None


def pack(time_s: np.ndarray, values: dict[str, np.ndarray]) -> tuple[dict[str, Any], str]:
    """The compressed form the page decodes: a description and a base64 blob of the
    deflated int64 microsecond steps of ``time_s``, then each series' int16 steps, as
    two planes (their low bytes, then their high bytes). A series on a grid
    (:func:`resolution`) is coded in its own steps, exactly, in each block whose range
    holds at most :data:`LEVELS` of them; any other block in :data:`LEVELS` levels of its
    range."""
    micro = np.round(time_s * 1e6).astype(np.int64)
    parts = [np.diff(micro, prepend=0).astype("<i8").tobytes()]
    scales = {}
    for name, x in values.items():
        grid = resolution(x)
        codes = np.full(len(x), NAN_CODE, dtype=np.int32)
        blocks = []
        for start in range(0, len(x), CHUNK):
            block = x[start : start + CHUNK]
            finite = np.isfinite(block)
            lo = float(block[finite].min()) if finite.any() else 0.0
            quantum = (float(block[finite].max()) - lo) / LEVELS if finite.any() else 0.0
            # The log's own step where the block's range holds at most LEVELS of them: no
            # finer than the samples, and exact.
            step = (grid if grid is not None and grid >= quantum else quantum) or 1.0
            codes[start : start + CHUNK][finite] = np.round((block[finite] - lo) / step).astype(np.int32) - 32767
            blocks.append([lo, step])
        scales[name] = blocks
        # Steps modulo 2^16: the page adds them up with the same wrap-around.
        steps = np.diff(codes, prepend=0).astype(np.int64)
        wrapped = ((steps + 32768) % 65536 - 32768).astype("<i2")
        # The low bytes of all steps, then their high bytes (mostly 0x00 or 0xff: small steps
        # either way): deflate packs these planes 18 % smaller than the bytes interleaved.
        parts.append(wrapped.view(np.uint8).reshape(-1, 2).T.tobytes())
    # zlib's default level: on the byte planes of an hour's detail, level 9 took 1.7 s of
    # CPU against 0.25 s for 1 % fewer bytes.
    blob = base64.b64encode(zlib.compress(b"".join(parts), 6)).decode("ascii")
    return {"n": int(len(time_s)), "chunk": CHUNK, "series": list(values), "scales": scales}, blob


def pack_flags(time_s: np.ndarray, valid: np.ndarray, indicators: np.ndarray) -> tuple[int, str]:
    """The SVM's fault indicators as the page decodes them: how many windows, and a
    base64 blob of their deflated int64 microsecond time steps, then F_s and F_u as
    int8 (-1 where a window is not decided)."""
    micro = np.round(np.asarray(time_s, dtype=float) * 1e6).astype(np.int64)
    valid = np.asarray(valid, dtype=bool)
    decided = valid if valid.ndim == 2 else valid[:, None]  # per sensor, or one for both
    codes = np.where(decided, np.asarray(indicators), -1).astype(np.int8)
    raw = np.diff(micro, prepend=0).astype("<i8").tobytes() + codes[:, 0].tobytes() + codes[:, 1].tobytes()
    return int(len(micro)), base64.b64encode(zlib.compress(raw, 9)).decode("ascii")


DECODE_JS = """
// Fill corner K's plot once Bokeh has built its document: its time range, each panel's
// intervals and onset, and the samples and fault indicators, inflated; when every plot
// of the page has its data, say so on the body. The plot itself is the same for every
// log (built once a process), so all that is the log's comes from here.
(async (k) => {
  const find = (name) => window.Bokeh && Bokeh.documents.map((doc) => doc.get_model_by_name(name)).find(Boolean);
  while (!find("samples-" + k)) {
    await new Promise((done) => setTimeout(done, 20));
  }
  const inflate = async (id) => {
    const text = atob(document.getElementById(id).textContent.trim());
    const bytes = new Uint8Array(text.length);
    for (let i = 0; i < text.length; i++) bytes[i] = text.charCodeAt(i);
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("deflate"));
    return await new Response(stream).arrayBuffer();
  };
  const times = (buffer, n) => {
    const steps = new BigInt64Array(buffer, 0, n);
    const t = new Float64Array(n);
    let micro = 0n;
    for (let i = 0; i < n; i++) { micro += steps[i]; t[i] = Number(micro) / 1e6; }
    return t;
  };
  const meta = JSON.parse(document.getElementById("suspscan-meta-" + k).textContent);
  find("time-" + k).setv({bounds: [0, meta.end], start: 0, end: meta.end, reset_start: 0, reset_end: meta.end});
  meta.panels.forEach((panel, i) => {
    Object.entries(panel.strips).forEach(([det, spans]) => {
      find(`strips-${k}-${i}-${det}`).data = {left: spans.map((s) => s[0]), right: spans.map((s) => s[1])};
    });
    if (panel.onset !== null) {
      const [onset, spread] = panel.onset;
      find(`band-${k}-${i}`).data = {x0: [onset - spread], x1: [onset + spread]};
      find(`onset-${k}-${i}`).location = onset;
    }
  });
  const m = meta.flags_n;
  const fb = await inflate("suspscan-flags-" + k);
  const ft = times(fb, m);
  const decided = (code, shift) => code < 0 ? NaN : code + shift;
  const fs = new Int8Array(fb, 8 * m, m), fu = new Int8Array(fb, 9 * m, m);
  find("flags-" + k).data = {
    t: ft, fs: Float64Array.from(fs, (c) => decided(c, 1.5)), fu: Float64Array.from(fu, (c) => decided(c, 0)),
  };
  const buffer = await inflate("suspscan-blob-" + k);
  const n = meta.n;
  const data = {t: times(buffer, n)};
  meta.series.forEach((name, k) => {
    const low = new Uint8Array(buffer, 8 * n + 2 * n * k, n), high = new Uint8Array(buffer, 8 * n + 2 * n * k + n, n);
    const x = new Float64Array(n);
    let code = 0;
    for (let i = 0; i < n; i++) {
      code = ((code + (high[i] << 8 | low[i])) << 16) >> 16;
      const [lo, step] = meta.scales[name][Math.floor(i / meta.chunk)];
      x[i] = code === -32768 ? NaN : lo + (code + 32767) * step;
    }
    data[name] = x;
  });
  find("samples-" + k).data = data;
  window.suspscanPlotsReady = (window.suspscanPlotsReady || 0) + 1;
  if (window.suspscanPlotsReady === Number(document.body.dataset.plots)) {
    document.body.dataset.plotReadyMs = performance.now().toFixed(0);
  }
})(%d);
"""


PANELS = (
    ("a_s", "sprung", "body a_s [m/s²]"),
    ("a_u", "unsprung", "wheel a_u [m/s²]"),
    ("r1", "sprung", "|r1| judged [m/s²]"),
    ("r2", "unsprung", "|r2| judged [m/s²]"),
)
"""The plot's signal panels: series name, sensor, axis label."""


def _signal_panel(
    index: int, i: int, source: Any, shared: dict[str, Any], name: str, label: str, legend_items: dict[str, list]
) -> Any:
    """Signal panel ``i`` of plot ``index``: the series, each detector's intervals on a
    strip of its own (sources ``strips-<index>-<i>-<detector>``) and the estimated onset
    (``onset-<index>-<i>``, its band ``band-<index>-<i>``), all empty until the page fills
    them. Appends the strips to ``legend_items`` by detector."""
    from bokeh.models import ColumnDataSource, Range1d, Span
    from bokeh.plotting import figure

    p = figure(height=150, y_axis_label=label, **shared)
    # Each detector's intervals fill their own third of the panel's height (as in the
    # static figure), on a range of their own, so that they neither overlap nor move
    # the data's autoscale.
    p.extra_y_ranges = {"strips": Range1d(0, len(COLOURS))}
    for k, (det, colour) in enumerate(COLOURS.items()):
        spans = ColumnDataSource({"left": [], "right": []}, name=f"strips-{index}-{i}-{det}")
        strips = p.quad(
            left="left",
            right="right",
            bottom=k,
            top=k + 1,
            source=spans,
            y_range_name="strips",
            fill_color=colour,
            fill_alpha=0.25,
            line_width=0,
        )
        legend_items.setdefault(det, []).append(strips)
    # The estimated onset, dashed, with its 95 % interval in grey; none until the page
    # sets them.
    band = ColumnDataSource({"x0": [], "x1": []}, name=f"band-{index}-{i}")
    p.vstrip(x0="x0", x1="x1", source=band, fill_color="#777777", fill_alpha=0.2, line_color=None)
    onset = Span(location=None, dimension="height", line_dash="dashed", line_color="black", name=f"onset-{index}-{i}")
    p.add_layout(onset)
    line = p.line("t", name, source=source, line_width=0.8, color="#333333")
    p.y_range.renderers = [line]  # the data's autoscale: not the strips
    return p


def _indicator_panel(index: int, shared: dict[str, Any]) -> Any:
    """The SVM's fault indicators F_s and F_u over the windows, stacked on one panel
    (source ``flags-<index>``, empty until the page fills it)."""
    from bokeh.models import ColumnDataSource
    from bokeh.plotting import figure

    flags = ColumnDataSource({"t": [], "fs": [], "fu": []}, name=f"flags-{index}")
    p = figure(height=110, **shared)
    p.step("t", "fs", source=flags, mode="after", color=COLOURS["verdict"], legend_label="F_s (body)")
    p.step("t", "fu", source=flags, mode="after", color="#9467bd", legend_label="F_u (wheel)")
    p.yaxis.ticker = [0, 1, 1.5, 2.5]
    p.yaxis.major_label_overrides = {0: "F_u=0", 1: "F_u=1", 1.5: "F_s=0", 2.5: "F_s=1"}
    p.xaxis.axis_label = "time from the log's first message [s]"
    p.legend.location = "top_left"
    return p


def plot_layout(index: int = 0) -> Any:
    """The Bokeh layout of the ``index``-th plot of a page, with no data: the same for
    every log, so that it is built and serialised once a process (:func:`plot_components`).
    The page fills its sources, spans and time range (``time-<index>``) from the log's
    description and blobs (:data:`DECODE_JS`)."""
    from bokeh.layouts import gridplot
    from bokeh.models import ColumnDataSource, Legend, LegendItem, Range1d

    source = ColumnDataSource({"t": [], **{name: [] for name in SERIES}}, name=f"samples-{index}")
    x_range = Range1d(0.0, 1.0, bounds=(0.0, 1.0), name=f"time-{index}")
    # The panels share the time axis and the tools: pan and wheel-zoom in time.
    shared = {
        "sizing_mode": "stretch_width",
        "x_range": x_range,
        "tools": "xpan,xwheel_zoom,box_zoom,reset,save",
        "active_scroll": "xwheel_zoom",
    }
    legend_items: dict[str, list[Any]] = {}
    plots = [
        _signal_panel(index, i, source, shared, name, label, legend_items) for i, (name, _, label) in enumerate(PANELS)
    ]
    plots.append(_indicator_panel(index, shared))
    legend = Legend(
        items=[LegendItem(label=detector_labels()[det], renderers=r) for det, r in legend_items.items()],
        orientation="horizontal",
        click_policy="hide",
    )
    plots[0].add_layout(legend, "above")
    # One toolbar for the five panels, which share the time axis.
    layout = gridplot([[p] for p in plots], sizing_mode="stretch_width", merge_tools=True, toolbar_location="right")
    layout.toolbar.logo = None
    return layout


@functools.cache
def plot_components(index: int) -> tuple[str, str]:
    """The ``script`` and ``div`` of :func:`plot_layout`, and the page's decoder: from
    the plot's template (:data:`PLOT_TEMPLATE`) where it was written for the installed
    Bokeh, else built by Bokeh (:func:`bokeh_components`). Once a process."""
    module = _plot_template()
    if module is None:
        script, div = bokeh_components(index)
    else:
        doc, root = str(uuid.uuid4()), str(uuid.uuid4())  # as Bokeh names a document and its root's element
        script, div = str(module.script(index, doc, root)), str(module.div(index, root))
    return script + f"<script>{DECODE_JS % index}</script>", div


def bokeh_components(index: int) -> tuple[str, str]:
    """The ``script`` and ``div`` of :func:`plot_layout` as Bokeh embeds it."""
    from bokeh.embed import components

    return components(plot_layout(index))


PLOT_TEMPLATE = "plot.html.j2"
"""The plot's script and div as Bokeh embeds them (:func:`bokeh_components`), with the
plot's index, its models' ids and its document's ids as parameters: the same for every
log, so that a report neither imports Bokeh's model classes nor builds and serialises
about 330 models (1.5 s and more, against 0.1 s to read BokehJS). Written by
``python -m suspscan.report.html`` (:func:`plot_template_text`) for the Bokeh version on
its first line, and used while that version is installed."""
TEMPLATE_HEAD = "{#- suspscan's Bokeh plot, written by `python -m suspscan.report.html` for bokeh %s: do not edit -#}"
_SENTINEL = 987_654_321
"""The index the template is written from: a number found nowhere else in the plot."""
_UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")
_MODEL_ID = re.compile(r'"(p\d+)"')


@functools.cache
def _plot_template() -> Any:
    """The macros ``script(k, doc, root)`` and ``div(k, root)`` of :data:`PLOT_TEMPLATE`
    when it was written for the installed Bokeh; else None."""
    import bokeh
    import jinja2

    from suspscan.report.common import environment

    env = environment()
    try:
        source, _, _ = env.loader.get_source(env, PLOT_TEMPLATE)
    except jinja2.TemplateNotFound:
        return None
    if not source.startswith(TEMPLATE_HEAD % bokeh.__version__ + "\n"):
        return None
    return env.get_template(PLOT_TEMPLATE).module


def plot_template_text() -> str:
    """The text of :data:`PLOT_TEMPLATE` for the installed Bokeh: the plot of an
    unmistakable index embedded by Bokeh, then its index, model ids (``p<k>n<j>``: the
    page's plots must not share one), document id and root element id made
    parameters."""
    import bokeh

    script, div = bokeh_components(_SENTINEL)
    text = script + div
    for syntax in ("{{", "{%", "{#"):  # Jinja's, which the plot's own text must not hold
        if syntax in text:
            raise ValueError(f"Bokeh's plot holds {syntax!r}: it cannot be a template as it is")
    ids: dict[str, int] = {}
    for found in _MODEL_ID.findall(text):
        ids.setdefault(found, len(ids))
    element = re.search(r'<div id="([^"]+)"', div)[1]
    (doc,) = set(_UUID.findall(script)) - {element}

    def parametrise(part: str) -> str:
        part = part.replace(element, "{{ root }}").replace(doc, "{{ doc }}").replace(str(_SENTINEL), "{{ k }}")
        return _MODEL_ID.sub(lambda m: f'"p{{{{ k }}}}n{ids[m[1]]}"', part)  # data-root-id's too

    return (
        TEMPLATE_HEAD % bokeh.__version__
        + "\n{% macro script(k, doc, root) %}"
        + parametrise(script)
        + "{% endmacro %}\n{% macro div(k, root) %}"
        + parametrise(div)
        + "{% endmacro %}\n"
    )


def interactive_plot(d: Diagnosis, rs: ReportSeries, index: int = 0) -> dict[str, str]:
    """The Bokeh plot of a diagnosis, the ``index``-th of its page, as the pieces the
    template places: ``script`` and ``div`` (the plot, :func:`plot_components`), ``meta``
    (the log's time range, intervals and onsets, and the blobs' description), ``blob``
    (the samples, :func:`plot_series` of ``d``'s report series ``rs``), ``flags`` (the
    fault indicators, :func:`pack_flags`) and ``note`` (what the plot leaves at the
    envelope, if anything). BokehJS is the page's part (:func:`bokeh_js`)."""
    times, values = plot_series(rs)
    meta, blob = pack(times, values)
    end = rs.last_s if rs.n_samples else 1.0
    panels = []
    for _, sensor, _ in PANELS:
        v = d.verdicts[sensor]
        onset = None if v.onset_s is None else [float(v.onset_s), float(v.onset_uncertainty_s or 0.0)]
        strips = {det: [[float(a), float(b)] for a, b in d.intervals[det][sensor]] for det in COLOURS}
        panels.append({"strips": strips, "onset": onset})
    meta |= {"end": max(end, 1e-3), "panels": panels}
    meta["flags_n"], flags = pack_flags(d.features.time_s, d.features.valid, d.indicators)
    script, div = plot_components(index)
    which = (
        "every flagged interval"
        if rs.flagged == len(rs.detail_spans)
        else f"{len(rs.detail_spans)} of the {rs.flagged} flagged intervals (the longest)"
    )
    note = (
        f"Every sample within {DETAIL_PAD_S:g} s of {which} (of a longer one, over its first and last "
        f"{DETAIL_EDGE_S:g} s); elsewhere each of {PLOT_COLUMNS} time columns' minimum and maximum sample."
    )
    # Only numbers and fixed names in the description; "<" is escaped all the same.
    return {
        "script": script,
        "div": div,
        "meta": json.dumps(meta, allow_nan=False).replace("<", "\\u003c"),
        "blob": blob,
        "flags": flags,
        "note": note,
    }


if __name__ == "__main__":
    # Rewrite the plot's template in a source checkout (templates/ beside suspscan/),
    # for the installed Bokeh.
    target = Path(__file__).resolve().parents[2] / "templates" / PLOT_TEMPLATE
    target.write_text(plot_template_text(), encoding="utf-8")
    print(f"wrote {target}")
