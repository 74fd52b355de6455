"""`suspscan batch`: local workers, a real Dask cluster on loopback, resuming."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from suspscan.batch import expand, run_batch
from suspscan.cli import app

FIXTURES = Path(__file__).parents[1] / "fixtures"
LOGS = [FIXTURES / n for n in ("fig08_sweep_bias.bag", "fig09_rect_bias.csv", "healthy_sine", "fig12_sweep_eval")]
runner = CliRunner()


def verdicts(out: Path) -> list[tuple]:
    doc = json.loads((out / "summary.json").read_text())
    keys = (
        "log",
        "status",
        "rig.sprung_status",
        "rig.sprung_first_s",
        "rig.unsprung_status",
        "rig.unsprung_first_s",
        "svm_intervals",
        "limit_check_intervals",
        "residual_threshold_intervals",
        "svm_vs_limit_check",
    )
    return [tuple(r[k] for k in keys) for r in doc["rows"]]


@pytest.mark.slow
def test_local_batch_writes_every_report_and_the_index(tmp_path):
    bad = tmp_path / "broken.mcap"
    bad.write_bytes(b"not an mcap file")
    result = runner.invoke(
        app, ["batch", *map(str, LOGS), str(bad), "--out", str(tmp_path / "out"), "--format", "html,json"]
    )
    assert result.exit_code == 2, result.output  # one log failed
    out = tmp_path / "out"
    doc = json.loads((out / "summary.json").read_text())
    assert doc["logs"] == 5 and doc["failed"] == 1
    failed = next(r for r in doc["rows"] if r["status"] == "failed")
    assert "broken.mcap: not an MCAP file" in failed["error"]
    ok = [r for r in doc["rows"] if r["status"] == "ok"]
    assert all((out / r["report"]).is_file() for r in ok)
    assert doc["metrics_pooled"]["svm"]["sprung"]["detected"] == 3  # fig08, fig09, fig12
    csv_text = (out / "summary.csv").read_text().splitlines()
    assert len(csv_text) == 6
    assert csv_text[0].startswith("log,status,error,rig.sprung_status,rig.sprung_first_s,rig.sprung_kind,rig.unsprung")
    html = (out / "index.html").read_text()
    assert "<script>" in html and 'href="' in html and "http" not in html
    assert "disagree" in html  # the SVM sees the biases, limit checking does not


def test_rerun_skips_current_reports_unless_forced(tmp_path):
    out = tmp_path / "out"
    first = run_batch(LOGS[:2], "genesis_coupe", out, workers=2, formats=("json",))
    again = run_batch(LOGS[:2], "genesis_coupe", out, workers=2, formats=("json",))
    assert all(r.get("skipped") for r in again) and not any(r.get("skipped") for r in first)
    forced = run_batch(LOGS[:2], "genesis_coupe", out, workers=2, force=True, formats=("json",))
    assert not any(r.get("skipped") for r in forced)
    assert verdicts(out)[0][0] == str(LOGS[0])


def test_batch_takes_the_channel_time_gravity_and_unit_options_of_analyze(tmp_path):
    # A CSV with its own column names, time in ms, the body channel in g with gravity:
    # batch needs the same options as analyze, and a change of options re-analyses.
    rows = (FIXTURES / "fig09_rect_bias.csv").read_text().splitlines()
    header = rows[0].split(",")
    t, s, u = header.index("time_s"), header.index("sprung_accel"), header.index("unsprung_accel")
    lines = ["stamp_ms,body_g,wheel"]
    for row in rows[1:]:
        cells = row.split(",")
        lines.append(f"{float(cells[t]) * 1e3:.3f},{float(cells[s]) / 9.80665 + 1:.9f},{cells[u]}")
    log = tmp_path / "renamed.csv"
    log.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    options = ["--sprung", "body_g", "--unsprung", "wheel", "--time", "stamp_ms", "--time-unit", "ms"]
    args = ["batch", str(log), "--out", str(out), "--format", "json", "--quiet", *options]
    result = runner.invoke(app, [*args, "--unit", "sprung=g,unsprung=m/s^2"])
    assert result.exit_code == 0, result.output
    row = json.loads((out / "summary.json").read_text())["rows"][0]
    assert (row["rig.sprung_status"], row["rig.unsprung_status"]) == ("fault", "fault")
    assert (row["rig.sprung_kind"], row["rig.unsprung_kind"]) == ("bias", "bias")
    assert row["rig.sprung_first_s"] == pytest.approx(verdicts_of_fixture("fig09_rect_bias.csv"), abs=0.02)
    # Other options: analysed again, not skipped as current.
    result = runner.invoke(app, [*args, "--unit", "sprung=g,unsprung=m/s^2", "--gravity", "none"])
    assert result.exit_code == 0, result.output
    doc = json.loads((out / "summary.json").read_text())
    recorded = json.loads((out / doc["rows"][0]["report"].split("/")[0] / "row.json").read_text())
    assert recorded["options"]["gravity"] == "none" and not recorded.get("skipped")
    assert doc["rows"][0]["rig.sprung_status"] == "fault"  # 1 g left in: far beyond any bias


def verdicts_of_fixture(name: str) -> float:
    from suspscan.config.vehicle import load_vehicle
    from suspscan.diagnosis.corner import diagnose

    return diagnose(FIXTURES / name, load_vehicle("genesis_coupe")).verdicts["sprung"].first_detection_s


def test_an_interrupted_batch_resumes_without_duplicates_or_gaps(tmp_path):
    out = tmp_path / "out"
    logs = LOGS * 1 + [FIXTURES / "healthy_rect", FIXTURES / "fig13_sine_eval_json.mcap"]
    cmd = [
        sys.executable,
        "-m",
        "suspscan",
        "batch",
        *map(str, logs),
        "--out",
        str(out),
        "--workers",
        "1",
        "--format",
        "json",
        "--quiet",
    ]
    proc = subprocess.Popen(cmd, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(out.glob("*/row.json"))) < 2:
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done_before = len(list(out.glob("*/row.json")))
    assert 2 <= done_before < len(logs)
    rows = run_batch(logs, "genesis_coupe", out, workers=2, formats=("json",))
    assert sum(bool(r.get("skipped")) for r in rows) >= done_before
    logged = [r[0] for r in verdicts(out)]
    assert logged == [str(p) for p in logs]  # every log once, in order
    assert not list(out.rglob("*.part"))


@pytest.mark.slow
def test_dask_cluster_on_loopback_gives_the_same_summary(tmp_path):
    distributed = pytest.importorskip("distributed")
    local = tmp_path / "local"
    run_batch(LOGS, "genesis_coupe", local, workers=2, formats=("json",))
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        result = runner.invoke(
            app,
            [
                "batch",
                *map(str, LOGS),
                "--out",
                str(tmp_path / "dask"),
                "--scheduler",
                cluster.scheduler_address,
                "--format",
                "html,json",
                "--quiet",
            ],
        )
    assert result.exit_code == 0, result.output
    assert verdicts(tmp_path / "dask") == verdicts(local)
    # The Dask workers' pages link the one copy the driver wrote.
    (asset,) = (tmp_path / "dask" / "assets").iterdir()
    pages = list((tmp_path / "dask").glob("*/report.html"))
    assert len(pages) == len(LOGS)
    assert all(f'src="../assets/{asset.name}"' in p.read_text() for p in pages)


def test_globs_and_bad_inputs(tmp_path):
    # Written out: the logs in fixtures/ whose names start "fig0", sorted; their
    # .labels.json sidecars match the glob too but are not logs.
    expected = [
        FIXTURES / n
        for n in (
            "fig07_sine_bias.blf",
            "fig07_sine_bias.mcap",
            "fig08_sweep_bias.bag",
            "fig09_rect_bias.csv",
            "fig09_rect_bias.mf4",
        )
    ]
    assert expand([str(FIXTURES / "fig0*")]) == expected

    result = runner.invoke(app, ["batch", str(tmp_path / "none*.mcap"), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "matches no log" in result.stderr
    result = runner.invoke(
        app,
        ["batch", str(LOGS[0]), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9", "--format", "json"],
    )
    assert result.exit_code == 2 and "cannot reach the Dask scheduler" in result.stderr


def test_the_rows_equal_those_of_single_analyses_and_read_each_log_as_analyze_does(tmp_path, monkeypatch):
    """A batch row is made from the log's one diagnosis in memory: the same verdicts,
    first detections, kinds and interval counts as ``analyze`` of that log alone, with
    the log read no more often than ``analyze`` reads it."""
    import suspscan.diagnosis.corner as corner
    from suspscan.api import analyze
    from suspscan.batch import analyze_one
    from suspscan.report.write import write_reports

    reads: list[str] = []
    real = corner.read_log
    monkeypatch.setattr(corner, "read_log", lambda path, *a, **k: reads.append(str(path)) or real(path, *a, **k))
    logs = LOGS[1:3]
    for log in logs:
        reads.clear()
        s, _ = write_reports(analyze(log, "genesis_coupe"), tmp_path / "single" / log.name, ["json"])
        alone = len(reads)
        reads.clear()
        row = analyze_one(str(log), "genesis_coupe", None, str(tmp_path / "one" / log.name), ["json", "html"])
        assert len(reads) == alone, reads
        assert row["status"] == "ok"
        assert {k: (v["status"], v["first_detection_s"], v["kind"]) for k, v in row["sensors"].items()} == {
            k: (v["status"], v["first_detection_s"], v["kind"]) for k, v in s["sensors"].items()
        }
        for det, n in row["intervals"].items():
            assert n == sum(1 for c in s["corners"].values() for i in c["intervals"] if i["detector"] == det)
    # ... and the index has each row as it came.
    run_batch(logs, "genesis_coupe", tmp_path / "batch", workers=1, formats=("json",))
    doc = json.loads((tmp_path / "batch" / "summary.json").read_text())
    for log, flat in zip(logs, doc["rows"], strict=True):
        single = json.loads((tmp_path / "single" / log.name / "summary.json").read_text())
        for key, v in single["sensors"].items():
            assert (flat[f"{key}_status"], flat[f"{key}_first_s"], flat[f"{key}_kind"]) == (
                v["status"],
                v["first_detection_s"],
                v["kind"],
            )


@pytest.mark.browser
def test_a_batch_folder_holds_one_bokeh_copy_that_every_page_loads_offline(tmp_path, need):
    chromium = need("chromium")
    playwright = pytest.importorskip("playwright.sync_api")
    out = tmp_path / "out"
    logs = LOGS[1:3]
    rows = run_batch(logs, "genesis_coupe", out, workers=2, formats=("html", "json"))
    assert all(r["status"] == "ok" for r in rows)
    (asset,) = (out / "assets").iterdir()  # one copy for the batch
    assert (
        asset.name.startswith("bokeh-") and asset.name.endswith(".min.js") and "BEGIN bokeh.min.js" in asset.read_text()
    )
    pages = [out / r["report"] / "report.html" for r in rows]
    for page in pages:
        html = page.read_text()
        assert f'<script src="../assets/{asset.name}"></script>' in html
        assert "BEGIN bokeh.min.js" not in html  # linked, not embedded
    requests, errors = [], []
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--disable-gpu"])
        for path in pages:
            page = browser.new_page(viewport={"width": 1300, "height": 1000})
            page.on("request", lambda r: requests.append(r.url))
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(path.as_uri())
            page.wait_for_function("document.body.dataset.plotReadyMs !== undefined", timeout=30_000)
            assert page.evaluate("Bokeh.documents[0].get_model_by_name('samples-0').data.t.length") > 0
            assert page.locator("#no-plot").is_hidden()
            page.close()
        # A page taken out of its batch folder says where its plot's script should be.
        alone = tmp_path / "alone" / "report.html"
        alone.parent.mkdir()
        alone.write_bytes(pages[0].read_bytes())
        page = browser.new_page()
        page.goto(alone.as_uri())
        assert page.locator("#no-plot").is_visible()
        browser.close()
    assert not errors, errors
    assert all(u.startswith(("file:", "data:")) for u in requests), requests
    assert requests.count(asset.as_uri()) == len(pages)  # each page loads the one copy

    # Current pages are skipped; embedding asks for them again, and then they stand alone.
    assert all(r.get("skipped") for r in run_batch(logs, "genesis_coupe", out, workers=2, formats=("html", "json")))
    again = run_batch(logs, "genesis_coupe", out, workers=2, formats=("html", "json"), embed_js=True)
    assert not any(r.get("skipped") for r in again)
    for r in again:
        html = (out / r["report"] / "report.html").read_text()
        assert "BEGIN bokeh.min.js" in html and "<script src=" not in html


def test_the_shared_bokeh_copy_is_written_whole_once_and_left_alone(tmp_path):
    from suspscan.report.html import bokeh_js, write_bokeh_asset

    rel = write_bokeh_asset(tmp_path)
    path = tmp_path / rel
    assert path.read_text() == bokeh_js()
    before = path.stat().st_mtime_ns
    assert write_bokeh_asset(tmp_path) == rel and path.stat().st_mtime_ns == before  # already there: not rewritten
    path.write_text("truncated")  # a damaged copy is replaced
    write_bokeh_asset(tmp_path)
    assert path.read_text() == bokeh_js()
    assert [p.name for p in path.parent.iterdir()] == [path.name]  # no staging left


def test_concurrent_writers_of_the_shared_bokeh_copy_leave_one_whole_file(tmp_path):
    """Two batches started on one folder at once: each writes the copy atomically, so
    whichever rename lands last, the file is whole and nothing staged is left."""
    from concurrent.futures import ThreadPoolExecutor

    from suspscan.report.html import bokeh_js, write_bokeh_asset

    with ThreadPoolExecutor(4) as pool:
        names = set(pool.map(lambda _: write_bokeh_asset(tmp_path), range(8)))
    (rel,) = names
    assert (tmp_path / rel).read_text() == bokeh_js()
    assert [p.name for p in (tmp_path / "assets").iterdir()] == [rel.split("/")[1]]


ALLOCATOR_CHILD = """
import json, resource, sys
from concurrent.futures import ProcessPoolExecutor
import numpy as np
import suspscan.batch as batch
from suspscan.memory import keep_freed_memory

def faults():  # page faults of 200 numpy temporaries of 1 MiB, each freed at once
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(200):
        np.ones(1 << 17)
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

def rss_mb():
    return int(open("/proc/self/statm").read().split()[1]) * 4096 / 1e6

def dask_task(*task):  # stands in for analyze_one in the Dask task
    big = [np.ones(1 << 22) for _ in range(50)]  # 1.7 GB, freed on return
    del big
    return {"faults": faults()}

if __name__ == "__main__":
    out = {"pinned": faults()}
    with ProcessPoolExecutor(1, initializer=batch._one_thread) as pool:
        out["local_worker"] = pool.submit(faults).result()
    batch.analyze_one = dask_task
    out["dask_task"] = batch._analyze_one_alone()["faults"]
    out["after_dask_task"] = faults()
    out["rss_after_dask_task_mb"] = rss_mb()
    out["cli"] = keep_freed_memory()
    out["after_cli"] = faults()
    print(json.dumps(out))
"""


def test_suspscan_processes_reuse_freed_memory_even_under_dasks_malloc_setting(tmp_path):
    """Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_ set, which pins glibc's
    mmap threshold at 128 KiB: every 1 MiB numpy temporary is then mapped afresh and its
    256 pages faulted in. A local batch worker and the command line reuse freed blocks
    from the heap; a Dask task does for its duration, and leaves the worker as Dask set
    it, its free memory given back."""
    import platform

    if platform.libc_ver()[0] != "glibc":
        pytest.skip("glibc's malloc only")
    script = tmp_path / "child.py"
    script.write_text(ALLOCATOR_CHILD)
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}
    run = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, check=True)
    got = json.loads(run.stdout)
    mapped_afresh = 200 * 200  # each array faulted in anew: about 256 pages each
    assert got["pinned"] > mapped_afresh and got["after_dask_task"] > mapped_afresh
    assert got["local_worker"] < 2000 and got["dask_task"] < 2000 and got["after_cli"] < 2000
    assert got["cli"] is True
    assert got["rss_after_dask_task_mb"] < 500  # the task's 1.7 GB given back
