"""The reports: the HTML, the PDF text and the JSON agree on every fixture; the HTML plot
zooms to an interval in a real Chromium; the Foxglove layout names exported fields (the
export itself: test_export.py)."""

from __future__ import annotations

import json
import re
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from suspscan.diagnosis.series import (
    DETAIL_PAD_S,
    MAX_DETAIL,
    detail_mask,
    detail_spans,
    detail_windows,
    envelope_indices,
)
from suspscan.report.export import FIELDS, TOPICS
from suspscan.report.html import LEVELS, pack, pack_flags, resolution

ROOT = Path(__file__).parents[1]
FIXTURES = ROOT / "fixtures"
BIAS_VERDICT = (
    r"FAULT\. An offset of about \+0\.[45]\d* m/s² began at about [\d.]+ s \(± [\d.]+ s\) "
    r"\(detected at [\d.]+ s, by sequential test, FIO \+ SVM, level test\)"
)
# Each one-corner fixture's true fault onsets [s from the log's first message], as
# fixtures/make_fixtures.py injected them (and the .labels.json sidecars say), written out
# here so the reports are checked against a fact, not against the text they were built from.
ONSETS: dict[str, dict[str, float]] = {
    "fig07_sine_bias.blf": {"sprung": 4.0, "unsprung": 17.0},
    "fig07_sine_bias.mcap": {"sprung": 4.0, "unsprung": 17.0},
    "fig08_sweep_bias.bag": {"sprung": 2.0, "unsprung": 7.0},
    "fig09_rect_bias.csv": {"sprung": 3.0, "unsprung": 9.0},
    "fig09_rect_bias.mf4": {"sprung": 3.0, "unsprung": 9.0},
    "fig12_sweep_eval": {"sprung": 5.0, "unsprung": 10.0},
    "fig13_sine_eval_json.mcap": {"sprung": 5.0, "unsprung": 10.0},
    "fig14_sweep_sprung_loss": {"sprung": 7.0},
    "fig15_sine_unsprung_loss.bag": {"unsprung": 7.0},
    "fig16_sweep_sprung_noise.csv": {"sprung": 12.0},
    "fig17_sine_unsprung_noise.mcap": {"unsprung": 12.0},
    "healthy_rect": {},
    "healthy_sine": {},
    "healthy_sweep_json.mcap": {},
}
ONSET_WORDS = re.compile(r"began at about (\d+\.\d) s \(± (\d+\.\d+) s\)")


class _Text(HTMLParser):
    """The text a reader sees (no script or style), and the zoomable interval rows."""

    def __init__(self) -> None:
        super().__init__()
        self.parts: list[str] = []
        self.rows = 0
        self._skip = 0

    def handle_starttag(self, tag, attrs):
        if tag in ("script", "style"):
            self._skip += 1
        if tag == "tr" and ("class", "zoom") in attrs:
            self.rows += 1

    def handle_endtag(self, tag):
        if tag in ("script", "style"):
            self._skip -= 1

    def handle_data(self, data):
        if not self._skip:
            self.parts.append(data)


def _words(text: str) -> str:
    return " ".join(text.split())


@pytest.fixture(scope="module")
def reports(tmp_path_factory, analyze):
    """Each fixture analysed once, into HTML, PDF and JSON."""
    done: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name not in done:
            result, done[name] = analyze(tmp_path_factory.mktemp("reports"), FIXTURES / name)
            assert result.exit_code == 0, result.output
        return done[name]

    return get


def test_the_onset_table_covers_every_one_corner_fixture():
    labelled = {
        p.name.removesuffix(".labels.json")
        for p in FIXTURES.glob("*.labels.json")
        if "corners" not in json.loads(p.read_text())  # the whole cars: tests/test_car.py
        # ... and the layouts' fixtures, on their own configs: tests/test_layouts.py
        and not any(p.name.startswith(f"{c.stem}_") for c in FIXTURES.glob("*.toml"))
    }
    assert set(ONSETS) == labelled


@pytest.mark.parametrize("name", sorted(ONSETS))
def test_html_pdf_and_json_give_the_same_verdicts_onsets_and_interval_counts(reports, name, corner_of, need):
    need("pdftotext")
    out = reports(name)
    s = corner_of(json.loads((out / "summary.json").read_text()))
    page = _Text()
    page.feed((out / "report.html").read_text())
    html = _words(" ".join(page.parts))
    pdf = _words(subprocess.run(["pdftotext", str(out / "report.pdf"), "-"], capture_output=True, text=True).stdout)
    for key, sensor in s["sensors"].items():
        # The three reports print the same words (the JSON's verdict, whole).
        assert _words(f"{sensor['name']} {sensor['verdict']}") in html
        assert _words(f"{sensor['name']}: {sensor['verdict']}") in pdf
        printed = ONSET_WORDS.findall(sensor["verdict"])
        if key in ONSETS[name]:
            # The printed onset lies within its printed ± of the true onset (0.05 s for the
            # one-decimal rounding of the onset), and so does the JSON's unrounded one.
            ((onset, plus_minus),) = printed
            assert abs(float(onset) - ONSETS[name][key]) <= float(plus_minus) + 0.05, (key, sensor["verdict"])
            assert abs(sensor["onset_s"] - ONSETS[name][key]) <= sensor["onset_uncertainty_s"], (key, sensor)
            assert sensor["verdict"].startswith("FAULT."), (key, sensor["verdict"])
        else:
            assert not printed and sensor["onset_s"] is None, (key, sensor["verdict"])
            assert sensor["verdict"].startswith("OK"), (key, sensor["verdict"])
        if sensor["advice"]:
            assert _words(sensor["advice"]) in html and _words(sensor["advice"]) in pdf
    count = len(s["intervals"])
    assert f"Flagged intervals ({count})" in html and f"Flagged intervals ({count})" in pdf
    assert page.rows == count
    # The methods compared: each row, and each method's first flag, in all three.
    compared = s["methods_compared"]
    assert compared["not_run"] is None and compared["methods"]
    for m in compared["methods"]:
        first = [e["first_s"] for e in m["sensors"].values()]
        words = " ".join(["-" if f is None else f"{f:.2f}" for f in first])
        row = _words(f"{m['label']} {m['reference']}")
        assert row in html
        assert html.split(row, 1)[1].startswith(f" {words}"), (m["method"], words)
        assert m["label"] in pdf


def test_the_pdf_is_typeset_with_a_page_per_part_and_searchable_text(reports, need):
    need("pdfinfo")
    out = reports("fig07_sine_bias.mcap")
    info = subprocess.run(["pdfinfo", str(out / "report.pdf")], capture_output=True, text=True, check=True).stdout
    # Page 1: title block, verdicts, figure; 2-3: the tables (the methods compared among
    # them); 4: a zoom on each of the two intervals; 5: what the layout can decide.
    assert re.search(r"Pages:\s+5\b", info) and "A4" in info
    text = subprocess.run(["pdftotext", str(out / "report.pdf"), "-"], capture_output=True, text=True).stdout
    assert "Methods compared at one false-alarm budget" in text and "Kim and Lee [21]" in text
    assert "fig07_sine_bias.mcap" in text and "genesis_coupe" in text and "suspscan 0.1.0" in text
    assert "Times are seconds from the log's first message, at 2023-11-14 22:13:20.000 UTC." in _words(text)
    assert "page 5 of 5" in text and "Vehicle parameters (Table I)" in text and "Flagged intervals, zoomed" in text
    assert "What this layout can decide" in text
    for name in ("Body sensor (sprung mass)", "Wheel sensor (unsprung mass)"):
        assert re.search(re.escape(name) + ": " + BIAS_VERDICT, _words(text))
    fonts = subprocess.run(["pdffonts", str(out / "report.pdf")], capture_output=True, text=True).stdout
    assert "DejaVuSans" in fonts and "Type 3" not in fonts  # real, embedded text fonts


def test_the_pdf_lays_out_any_log_string(reports, corner_of):
    """Control characters, markup and a 5000-character name with no space to break at
    (the PDF's title block shortens it; the JSON keeps it whole)."""
    from suspscan.report.common import decisions_start, time_reference
    from suspscan.report.pdf import CornerPages, render_pdf

    s = json.loads((reports("fig07_sine_bias.mcap") / "summary.json").read_text())
    c = corner_of(s)
    png = (ROOT / "docs" / "example_report_zoom.png").read_bytes()
    for weird in ["a\x00b\x1bc", "<b>unclosed &amp; ]]>", "x" * 5000]:
        s["log"]["path"] = s["vehicle"]["name"] = c["log"]["path"] = c["log"]["channels"]["sprung"] = weird
        c["warnings"] = [weird]
        pages = {"rig": CornerPages(png, [], time_reference(c), decisions_start(c["model"]))}
        assert render_pdf(s, pages).startswith(b"%PDF")


@pytest.mark.browser
def test_the_html_plot_zooms_to_a_clicked_interval_without_network(reports, corner_of, need):
    chromium = need("chromium")
    playwright = pytest.importorskip("playwright.sync_api")
    out = reports("fig07_sine_bias.mcap")
    s = corner_of(json.loads((out / "summary.json").read_text()))
    html = (out / "report.html").read_text()
    # One analyze: a page that stands alone, BokehJS embedded (a batch shares one copy).
    assert "BEGIN bokeh.min.js" in html and "<script src=" not in html and 'id="no-plot"' not in html
    requests, errors = [], []
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 1300, "height": 1200})
        page.on("request", lambda r: requests.append(r.url))
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto((out / "report.html").as_uri())
        page.wait_for_function("document.body.dataset.plotReadyMs !== undefined", timeout=30_000)
        x_range = "(r => [r.start, r.end])(Bokeh.documents[0].get_model_by_name('time-0'))"
        before = page.evaluate(x_range)
        n = page.evaluate("Bokeh.documents[0].get_model_by_name('samples-0').data.t.length")
        # The plot is the same for every log; the page set this log's part of it.
        find = "(n => Bokeh.documents.map(d => d.get_model_by_name(n)).find(Boolean))"
        strips = page.evaluate(
            f"(s => [Array.from(s.data.left), Array.from(s.data.right)])({find}('strips-0-0-residual_threshold'))"
        )
        onset = page.evaluate(f"{find}('onset-0-0').location")
        flags = page.evaluate(f"(s => Array.from(s.data.fs))({find}('flags-0'))")
        drawn = page.evaluate(
            f"(s => Object.fromEntries(['t', 'a_s', 'a_u', 'r1', 'r2'].map(k => [k, Array.from(s.data[k])])))"
            f"({find}('samples-0'))"
        )
        # One static figure: hidden under its closed details, shown open, and in print.
        shown = "getComputedStyle(document.getElementById('figure-0')).display"
        figure = [page.evaluate(shown)]
        page.locator("details.figure > summary").click()
        figure.append(page.evaluate(shown))
        page.locator("details.figure > summary").click()
        page.emulate_media(media="print")
        figure.append(page.evaluate(shown))
        page.emulate_media(media="screen")
        row = page.locator("tr.zoom").nth(1)
        start, end = float(row.get_attribute("data-start")), float(row.get_attribute("data-end"))
        row.click()
        after = page.evaluate(x_range)
        page.evaluate(f"{find}('time-0').reset()")  # the reset tool's
        reset = page.evaluate(x_range)
        browser.close()
    assert not errors, errors
    assert all(u.startswith(("file:", "data:")) for u in requests), requests
    assert before == pytest.approx([0.0, s["log"]["duration_s"]], abs=0.01)
    assert after == pytest.approx([max(0.0, start - DETAIL_PAD_S), min(before[1], end + DETAIL_PAD_S)])
    assert n > 0.9 * s["log"]["duration_s"] * s["log"]["sample_rate_hz"]  # full resolution near the intervals
    assert reset == before
    assert figure == ["none", "block", "block"]
    # The page's decoder gives what the Python half does (which the tests above check).
    meta = json.loads(re.search(r'id="suspscan-meta-0">(.*?)</script>', html, re.S).group(1))
    t, values = _unpack(meta, re.search(r'id="suspscan-blob-0">(.*?)</script>', html, re.S).group(1).strip())
    np.testing.assert_array_equal(np.array(drawn["t"], dtype=float), t)
    for name, x in values.items():
        np.testing.assert_array_equal(np.array(drawn[name], dtype=float), x)
    baseline = [
        (i["start_s"], i["end_s"])
        for i in s["intervals"]
        if i["detector"] == "residual_threshold" and i["sensor"] == "sprung"
    ]
    assert baseline and np.allclose(np.transpose(strips), baseline)
    assert onset == pytest.approx(s["sensors"]["sprung"]["onset_s"])
    decided = [f for f in flags if f is not None and f == f]  # not the warm-up (NaN)
    assert set(decided) == {1.5, 2.5}  # F_s = 0 and 1, stacked above F_u


def test_the_plot_keeps_every_sample_near_an_interval_and_the_column_extremes_elsewhere():
    t = np.arange(0, 100, 0.001)
    x = np.sin(t)
    x[70_000] = 50.0  # a spike far from the interval
    near = detail_mask(t, detail_windows([(10.0, 12.0)]))
    assert near.sum() == pytest.approx(12_000, abs=2)
    long = detail_mask(t, detail_windows([(20.0, 80.0)]))  # its first and last 10 s, 5 s either side
    assert long.sum() == pytest.approx(30_000, abs=4) and not long[(t > 31) & (t < 69)].any()
    columns = envelope_indices(t, x, 100)
    assert 70_000 in columns and len(columns) == 200


def _unpack(meta: dict, blob: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The Python half of the page's decoder: times [s] and each series, from the
    microsecond steps and each series' 16-bit steps in two byte planes (low, high)."""
    import base64
    import zlib

    raw = zlib.decompress(base64.b64decode(blob))
    n = meta["n"]
    assert len(raw) == 8 * n + 2 * n * len(meta["series"])
    t = np.cumsum(np.frombuffer(raw[: 8 * n], "<i8")) / 1e6
    out = {}
    for k, name in enumerate(meta["series"]):
        planes = np.frombuffer(raw[8 * n + 2 * n * k : 8 * n + 2 * n * (k + 1)], np.uint8).reshape(2, n)
        steps = (planes[0].astype(np.int64) | planes[1].astype(np.int64) << 8).astype(np.uint16).view(np.int16)
        codes = (np.cumsum(steps.astype(np.int64)) + 32768) % 65536 - 32768
        lo, step = np.repeat(np.array(meta["scales"][name]), meta["chunk"], axis=0)[:n].T
        out[name] = np.where(codes == -32768, np.nan, lo + (codes + 32767) * step)
    return t, out


def test_the_packed_samples_decode_to_within_a_quantum():
    t = np.r_[np.arange(0, 5, 0.002), 6.0]
    x = np.r_[np.random.default_rng(0).normal(0, 3, len(t) - 1), np.nan]
    meta, blob = pack(t, {"x": x})
    back_t, back = _unpack(meta, blob)
    np.testing.assert_allclose(back_t, t, atol=1e-6)
    step = np.array(meta["scales"]["x"])[:, 1]
    np.testing.assert_allclose(back["x"][:-1], x[:-1], atol=step.max())
    assert np.isnan(back["x"][-1])
    assert resolution(x) is None and step.tolist() == [(np.nanmax(x) - np.nanmin(x)) / LEVELS]  # no grid


def test_a_series_on_a_converter_grid_travels_exactly():
    """A converter's samples (here 16 bits over +-490 m/s^2, the wheel sensor's) are coded
    in its own step: the page draws them exactly, in fewer bytes than 65 534 levels of each
    block's range would take."""
    lsb = 2 * 490.3325 / 2**16
    rng = np.random.default_rng(2)
    t = np.arange(0, 20, 0.001)
    x = np.round((3.0 * np.sin(2 * np.pi * 1.3 * t) + rng.normal(0, 0.2, len(t))) / lsb) * lsb + 0.05
    x[7000:8000] = np.nan  # a gap
    # Clipped at both ends of the converter's range, 65 535 steps apart: more than the
    # 16-bit codes of one block, not than any block's own range.
    x[100:200], x[19000:19100] = -(2**15) * lsb + 0.05, (2**15 - 1) * lsb + 0.05
    assert resolution(x) == pytest.approx(lsb, rel=1e-9) and (np.nanmax(x) - np.nanmin(x)) / lsb > LEVELS
    meta, blob = pack(t, {"a_u": x})
    assert {step for _, step in meta["scales"]["a_u"]} == {resolution(x)}
    _, back = _unpack(meta, blob)
    np.testing.assert_allclose(back["a_u"], x, rtol=0, atol=1e-9 * lsb * 2**15)
    assert np.isnan(back["a_u"][7000:8000]).all()
    # One sample off the grid (by no fraction of a step that makes a grid of its own): the
    # blocks' own quanta again, and more bytes.
    y = x.copy()
    y[123] += lsb / np.pi
    assert resolution(y) is None
    meta, blob_y = pack(t, {"a_u": y})
    assert len(blob_y) > len(blob)
    np.testing.assert_allclose(_unpack(meta, blob_y)[1]["a_u"], y, atol=max(s for _, s in meta["scales"]["a_u"]))


def test_intervals_whose_detail_overlaps_count_once():
    """Intervals of both sensors over the same seconds (the rows of the plot are shared)
    are one group of detail: 60 intervals in 30 places all get their detail, and their
    samples count once against the cap."""
    from types import SimpleNamespace

    from suspscan.diagnosis.series import MAX_DETAIL_POINTS

    body = [(100.0 * k, 100.0 * k + 1.0) for k in range(30)]
    wheel = [(100.0 * k + 0.5, 100.0 * k + 2.0) for k in range(30)]
    d = SimpleNamespace(intervals={"verdict": {"sprung": body, "unsprung": wheel}}, signals=SimpleNamespace())
    # Each place's windows merge into 12 s (its two intervals' windows add up to 22.5 s):
    # 720 000 samples at 2 kHz, 1 350 000 if counted twice.
    d.signals.sample_rate = 2000.0
    assert 30 * 12 * 2000 <= MAX_DETAIL_POINTS < 30 * 22.5 * 2000 and 60 > MAX_DETAIL
    kept, total = detail_spans(d)
    assert total == 60 and kept == sorted(body + wheel)
    # At 3 kHz the places come to 1 080 000 samples: 27 of them (36 000 each) fit, whole.
    d.signals.sample_rate = 3000.0
    kept, _ = detail_spans(d)
    assert len(kept) == 54 and all(((a, a + 1.0) in kept) == ((a + 0.5, a + 2.0) in kept) for a, _ in body)


def test_the_page_stores_each_sample_near_overlapping_intervals_once_and_exactly(tmp_path, genesis):
    """The written page, read back: stuck spells of both sensors over the same seconds
    (flagged by several detectors each) leave every sample within DETAIL_PAD_S of each
    flagged interval in the plot once, the converter's samples exact, and one copy of the
    static figure."""
    from suspscan.api import analyze
    from suspscan.diagnosis.series import full_series
    from suspscan.report.write import write_reports
    from suspscan.simulation.faults import parse_fault
    from suspscan.simulation.logs import simulate_log
    from suspscan.simulation.roads import parse_road

    log = tmp_path / "spells.csv"
    faults = [parse_fault(f) for f in ("sprung:stuck@22-23", "unsprung:stuck@22.5-23.5", "sprung:stuck@31-32")]
    simulate_log(genesis, parse_road("iso:C@60"), log, 45.0, 500.0, faults=faults, seed=4)
    cd = analyze(log, genesis)
    (d,) = cd.corners.values()
    write_reports(cd, tmp_path / "report", ["html"])
    html = (tmp_path / "report" / "report.html").read_text()
    meta = json.loads(re.search(r'id="suspscan-meta-0">(.*?)</script>', html, re.S).group(1))
    blob = re.search(r'id="suspscan-blob-0">(.*?)</script>', html, re.S).group(1).strip()
    t, values = _unpack(meta, blob)
    spans = [span for per in d.intervals["verdict"].values() for span in per]
    assert d.intervals["verdict"]["sprung"] and d.intervals["verdict"]["unsprung"]
    assert "every flagged interval" in html
    assert np.all(np.diff(t) > 0)  # each sample once (one segment: no break rows)
    every = {name: full_series(d, name) for name in ("a_s", "a_u")}
    time_s = d.signals.time_s
    near = detail_mask(time_s, detail_windows(spans))
    rows = np.searchsorted(t, time_s[near])
    np.testing.assert_allclose(t[rows], time_s[near], rtol=0, atol=1e-6)  # every sample near an interval
    for name in ("a_s", "a_u"):
        assert resolution(every[name]) is not None  # the converter's grid
        np.testing.assert_allclose(values[name][rows], every[name][near], rtol=0, atol=1e-9)
    (figure,) = re.findall(r'alt="Raw accelerations, residuals[^"]*" src="data:image/png;base64,([^"]+)"', html)
    assert html.count(figure) == 1


def test_the_foxglove_layout_shows_exported_topics():
    layout = json.loads((ROOT / "docs" / "foxglove_layout.json").read_text())
    paths = [p["value"] for c in layout["configById"].values() for p in c.get("paths", [])]
    paths += [c["topicPath"] for c in layout["configById"].values() if "topicPath" in c]
    ours = [p for p in paths if p.startswith("/suspscan/")]
    assert ours and all(p.split(".")[0] in TOPICS for p in ours)
    fields = {f for c in layout["configById"].values() for p in c.get("paths", []) for f in [p["value"]]}
    for path in fields:
        topic, _, field = path.partition(".")
        if topic in TOPICS:
            assert field in FIELDS[topic], path


def test_export_refuses_to_overwrite_the_log(tmp_path, analyze):
    log = tmp_path / "drive.csv"
    log.write_bytes((FIXTURES / "fig09_rect_bias.csv").read_bytes())
    before = log.read_bytes()
    result, _ = analyze(tmp_path, log, "--format", "json", "--export", str(log))
    assert result.exit_code == 2 and "would overwrite the input log" in result.stderr
    assert log.read_bytes() == before


def test_a_long_interval_is_zoomed_on_its_first_seconds(tmp_path, genesis):
    from suspscan.diagnosis.corner import diagnose
    from suspscan.diagnosis.series import MAX_ZOOM_S, report_series
    from suspscan.report.common import zoom_figures
    from suspscan.simulation.faults import parse_fault
    from suspscan.simulation.logs import simulate_log
    from suspscan.simulation.roads import parse_road

    log = tmp_path / "long.csv"
    simulate_log(genesis, parse_road("sine"), log, 40.0, 200.0, faults=[parse_fault("sprung:bias:1@5")], seed=1)
    d = diagnose(log, genesis)
    (a, b), *_ = d.intervals["verdict"]["sprung"]
    assert b - a > MAX_ZOOM_S
    (caption, png), *_ = zoom_figures(d, report_series(d))
    assert caption.endswith(f"(its first {MAX_ZOOM_S:g} s)") and png.startswith(b"\x89PNG")


def test_the_page_embeds_what_bokeh_would_bundle_for_the_plot():
    """BOKEH_COMPONENTS is the part of BokehJS that Bokeh itself bundles for the plot: a
    plot that came to need widgets or WebGL would fail this, not a reader's page."""
    from bokeh.embed.bundle import bundle_for_objs_and_resources
    from bokeh.resources import INLINE

    from suspscan.report.html import bokeh_js, plot_layout

    bundle = bundle_for_objs_and_resources([plot_layout(0)], INLINE)
    assert not bundle.js_files and not bundle.css_raw
    assert bokeh_js() == "\n;\n".join(bundle.js_raw) + "\n"


def test_the_plot_template_is_the_plot_bokeh_embeds():
    """The committed template is what Bokeh writes for the installed version (else rerun
    `python -m suspscan.report.html`), and each plot of a page from it is Bokeh's own
    but for the names of its models and documents."""
    import bokeh

    from suspscan.report.html import (
        DECODE_JS,
        PLOT_TEMPLATE,
        TEMPLATE_HEAD,
        bokeh_components,
        plot_components,
        plot_template_text,
    )

    committed = (ROOT / "templates" / PLOT_TEMPLATE).read_text(encoding="utf-8")
    if not committed.startswith(TEMPLATE_HEAD % bokeh.__version__ + "\n"):
        pytest.skip(f"templates/{PLOT_TEMPLATE} is for another Bokeh than {bokeh.__version__}: the plot is built live")
    text = plot_template_text()
    assert (ROOT / "templates" / PLOT_TEMPLATE).read_text(encoding="utf-8") == text, (
        "templates/plot.html.j2 is not Bokeh's plot: rerun `python -m suspscan.report.html`"
    )

    def named_in_order(html: str) -> str:
        names: dict[str, str] = {}
        uuid = r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}"
        return re.sub(rf"{uuid}|\bp\d+n\d+\b|\bp\d+\b", lambda m: names.setdefault(m[0], f"<{len(names)}>"), html)

    pages = [plot_components(k) for k in (0, 2)]
    for k, (script, div) in zip((0, 2), pages, strict=True):
        bokeh_script, bokeh_div = bokeh_components(k)
        assert named_in_order(script + div) == named_in_order(
            bokeh_script + f"<script>{DECODE_JS % k}</script>" + bokeh_div
        )
    ids = [set(re.findall(r'"(p\d+n\d+)"', script)) for script, _ in pages]
    assert ids[0] and not ids[0] & ids[1]  # two plots of a page share no model id


def test_a_plot_template_for_another_bokeh_is_not_used(monkeypatch):
    """With the installed Bokeh not the template's, the plot is Bokeh's own, built live."""
    import bokeh

    from suspscan.report import html

    monkeypatch.setattr(bokeh, "__version__", "0.0.0")
    html._plot_template.cache_clear()
    html.plot_components.cache_clear()
    try:
        assert html._plot_template() is None
        script, div = html.plot_components(0)
        assert re.search(r'"p\d+"', script) and not re.search(r'"p\d+n\d+"', script)  # Bokeh's own ids
    finally:
        html._plot_template.cache_clear()
        html.plot_components.cache_clear()


def test_the_packed_indicators_decode_to_the_decided_windows():
    """The Python half of the page's indicator decoder."""
    import base64
    import zlib

    t = np.arange(0, 3, 0.25)
    indicators = np.random.default_rng(1).uniform(size=(len(t), 2)) > 0.5
    valid = np.ones((len(t), 2), dtype=bool)
    valid[:3, 1] = False  # the wheel residual still warming up
    n, blob = pack_flags(t, valid, indicators)
    raw = zlib.decompress(base64.b64decode(blob))
    np.testing.assert_allclose(np.cumsum(np.frombuffer(raw[: 8 * n], "<i8")) / 1e6, t)
    codes = np.frombuffer(raw[8 * n :], np.int8).reshape(2, n).T
    assert (codes[~valid] == -1).all() and (codes[valid] == indicators[valid]).all()


def test_the_reports_run_on_one_blas_thread_and_give_what_two_gave(tmp_path, genesis, monkeypatch):
    """write_reports limits BLAS to one thread while it runs (its vehicle checks and the
    compared methods are small products that threads slow down), restores the caller's
    setting after, and its summary is the one the reports gave on two threads."""
    from threadpoolctl import threadpool_info, threadpool_limits

    import suspscan.report.write as write
    from suspscan.api import analyze

    def blas_threads() -> set[int]:
        return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}

    cd = analyze(FIXTURES / "fig07_sine_bias.mcap", genesis)
    seen, corner_summary = [], write.corner_summary

    def spy(*args, **kwargs):
        seen.append(blas_threads())
        return corner_summary(*args, **kwargs)

    with threadpool_limits(limits=2, user_api="blas"):
        before = blas_threads()
        monkeypatch.setattr(write, "corner_summary", spy)
        limited, _ = write.write_reports(cd, tmp_path / "one", ["json"])
        assert seen == [{1}] and blas_threads() == before
        monkeypatch.setattr(write, "corner_summary", corner_summary)
        unlimited, _ = write.write_reports.__wrapped__(cd, tmp_path / "two", ["json"])  # as before the limit
    assert before == {2}
    for s in (limited, unlimited):
        s.pop("generated_at")
    assert limited == unlimited
