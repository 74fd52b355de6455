"""End-to-end performance: ``analyze`` on a one-hour log, and ``batch`` throughput.

1. Simulates one hour of genesis_coupe on an ISO 8608 class C road at 60 km/h, 1 kHz,
   with a +0.5 m/s^2 body-sensor bias from 1800 s, and writes it as an MCAP file of two
   ``sensor_msgs/msg/Imu`` topics (zstd chunks). In a fresh process, it times the
   stages of the analysis (ingest, residuals, evaluator, baselines, report) and records
   the peak resident memory.
2. Simulates another hour at 1 kHz with 50 one-second stuck spells, analyses it, and
   opens its HTML report 3 times in Debian's headless Chromium: the file size, and the
   median time to the load event and to the plot holding its samples.
3. Writes 20 ten-minute logs (500 Hz; one simulated drive, each log with its own sensor
   noise and half of them with a fault) and times ``batch`` with 1 and 2 local workers,
   then on a local Dask cluster (scheduler and 2 workers on loopback) and checks that
   its summary equals the local one. In a fresh process, it also times the single
   analyses of the same logs (``analyze``'s path, HTML and JSON, after one warm-up log so
   that the imports are not counted), so that 1 worker can be set against their sum in
   the same run; each figure has the machine's load average beside it (the machine is
   shared).

Writes ``benchmarks/results/analyze.json``.

    python benchmarks/bench_analyze.py [--workdir DIR] [--skip-batch] [--html-only]
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_ingest import imu_block

RESULTS = Path(__file__).parent / "results" / "analyze.json"
TOPICS = ("/suspension/sprung_imu", "/suspension/unsprung_imu")


def mcap_log(
    path: Path, t: np.ndarray, y: np.ndarray, labels: dict | None = None, topics: tuple[str, ...] = TOPICS
) -> None:
    """``y``'s columns as Imu topics (``topics``, in order) of one zstd MCAP file."""
    from mcap.writer import CompressionType, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    t0 = 1_700_000_000_000_000_000
    rate = 1.0 / float(t[1] - t[0])
    # The same template patching as the ingest benchmark: one serialised Imu, numbers
    # written into its bytes.
    blocks = [imu_block(ts, 2, len(t), t0, rate, y[:, k]) for k in range(len(topics))]
    rows = [b for b, _ in blocks]
    stamps = blocks[0][1]
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="bench")
        text, _ = ts.generate_msgdef("sensor_msgs/msg/Imu", ros_version=2)
        sid = w.register_schema("sensor_msgs/msg/Imu", "ros2msg", text.encode())
        ids = [w.register_channel(topic, "cdr", sid) for topic in topics]
        for i, ns in enumerate(stamps.tolist()):
            for k, cid in enumerate(ids):
                w.add_message(cid, ns, rows[k][i].tobytes(), ns)
        w.finish()
    if labels is not None:
        path.with_name(path.name + ".labels.json").write_text(json.dumps(labels))


def simulate(
    duration: float, rate: float, bias_at: float | None, seed: int, faults: list | None = None
) -> tuple[np.ndarray, np.ndarray]:
    from suspscan import load_vehicle
    from suspscan.simulation.faults import Fault, fault_signal
    from suspscan.simulation.quarter_car import simulate
    from suspscan.simulation.roads import parse_road
    from suspscan.simulation.sensors import default_sensors

    v = load_vehicle("genesis_coupe")
    sensors = default_sensors(v)
    sim = simulate(v, parse_road("iso:C@60"), duration, rate, "skyhook", sensors=sensors, seed=seed)
    faults = list(faults or []) + ([Fault("sprung", "bias", 0.5, bias_at)] if bias_at is not None else [])
    y = np.empty_like(sim.analog)
    rng = np.random.default_rng(seed)
    for k, sensor in enumerate(("sprung", "unsprung")):
        x, _ = fault_signal(sim.analog[:, k], sim.time_s, [f for f in faults if f.sensor == sensor], rng)
        y[:, k] = sensors[k].digitize(x)
    return sim.time_s, y


def child_analyze(path: str, out: str) -> None:
    """Run in a fresh process: the stages of analyze, timed, and the peak memory; through
    the library's entry point, as the CLI runs it (one BLAS thread, its malloc settings)."""
    as_the_cli()
    from suspscan.api import analyze
    from suspscan.diagnosis.evaluator import load_model
    from suspscan.report.write import write_reports

    ev = load_model()
    timings: dict[str, float] = {}
    start = time.perf_counter()
    # Read whole, whose stages the timings are of (a streamed analysis is
    # bench_streaming.py's).
    cd = analyze(path, "genesis_coupe", model=ev, timings=timings, stream="never")
    d = cd.corners["rig"]
    t0 = time.perf_counter()
    write_reports(cd, Path(out), ["html", "pdf", "json"])
    timings["report"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - start
    hwm = next(
        int(line.split()[1]) for line in Path("/proc/self/status").read_text().splitlines() if line.startswith("VmHWM:")
    )
    html_mb = (Path(out) / "report.html").stat().st_size / 1e6
    print(
        json.dumps(
            {
                "timings_s": timings,
                "peak_rss_mb": hwm / 1024,
                "html_mb": html_mb,
                "verdict": {s: d.faulty(s) for s in ("sprung", "unsprung")},
                "first_detection_s": d.first_detection("sprung"),
            }
        )
    )


def as_the_cli() -> None:
    """The process settings the command line makes (:mod:`suspscan.memory`), where the
    checkout measured has them."""
    try:
        from suspscan.memory import keep_freed_memory
    except ImportError:  # a checkout from before them
        return
    keep_freed_memory()


def cpu_seconds() -> float:
    """User and system CPU time of this process and of its reaped children [s]: a figure
    that the other jobs of a shared machine disturb far less than wall time."""
    import resource

    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


LAST_CPU: dict[str, float] = {}


def batch_time(logs: list[Path], out: Path, workers: int, scheduler: str | None = None) -> float:
    """The wall time of a batch; its CPU time (driver and local workers, whose processes
    end with the batch) goes to ``LAST_CPU["s"]``."""
    from suspscan.batch import run_batch

    cpu, start = cpu_seconds(), time.perf_counter()
    rows = run_batch(logs, "genesis_coupe", out, workers=workers, scheduler=scheduler, formats=("html", "json"))
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows if r["status"] != "ok"]
    LAST_CPU["s"] = cpu_seconds() - cpu
    return time.perf_counter() - start


def child_singles(out: str, logs: list[str]) -> None:
    """Run in a fresh process: each log analysed alone as ``analyze`` does it (HTML with
    BokehJS embedded, and JSON), timed; one warm-up log first, not counted."""
    start = time.perf_counter()
    from threadpoolctl import threadpool_limits

    from suspscan.api import analyze_and_report

    threadpool_limits(1)  # as a batch worker: one core, the CLI's malloc settings
    as_the_cli()
    analyze_and_report(logs[0], "genesis_coupe", Path(out) / "warm-up", formats=("html", "json"))
    warm_up = time.perf_counter() - start  # the imports and what is built once a process
    per_log, cpu = [], time.process_time()
    for k, log in enumerate(logs):
        start = time.perf_counter()
        analyze_and_report(log, "genesis_coupe", Path(out) / f"single{k:02d}", formats=("html", "json"))
        per_log.append(time.perf_counter() - start)
    doc = {"per_log_s": per_log, "sum_s": sum(per_log), "warm_up_s": warm_up}
    print(json.dumps(doc | {"sum_cpu_s": time.process_time() - cpu}))


def load_average() -> float:
    """The 1-minute load average: the machine is shared, so each figure carries it."""
    import os

    return round(os.getloadavg()[0], 2)


def summary_rows(out: Path) -> list:
    return [
        {k: v for k, v in r.items() if k != "report"} for r in json.loads((out / "summary.json").read_text())["rows"]
    ]


def one_hour(big: Path, work: Path, doc: dict) -> None:
    result = subprocess.run(
        [sys.executable, __file__, "--child", str(big), str(work / "hour-report")],
        check=True,
        capture_output=True,
        text=True,
    )
    one = json.loads(result.stdout.strip().splitlines()[-1])
    tm = one["timings_s"]
    after = tm["residuals"] + tm["evaluator"] + tm["baselines"] + tm["report"]
    one["after_ingest_fraction"] = after / tm["ingest"]
    one["after_ingest_without_report_fraction"] = (after - tm["report"]) / tm["ingest"]
    doc["analyze_one_hour"] = {"log_mb": big.stat().st_size / 1e6, "messages": 7_200_000, **one}
    print(json.dumps(doc["analyze_one_hour"], indent=1), flush=True)


BROWSER_RUNS = 3


def browser_load(html: Path) -> dict:
    """Chromium (Debian's, headless) opens the report BROWSER_RUNS times: the load event
    and the moment the plot holds its samples, in ms from navigation start; medians."""
    import shutil as sh

    from playwright.sync_api import sync_playwright

    load, ready, requests = [], [], []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=sh.which("chromium"), args=["--no-sandbox", "--disable-gpu"])
        for _ in range(BROWSER_RUNS):
            page = browser.new_page(viewport={"width": 1300, "height": 1000})
            page.on("request", lambda r: requests.append(r.url))
            page.goto(html.as_uri(), wait_until="load")
            page.wait_for_function("document.body.dataset.plotReadyMs !== undefined", timeout=60_000)
            load.append(page.evaluate("performance.getEntriesByType('navigation')[0].loadEventStart"))
            ready.append(float(page.evaluate("document.body.dataset.plotReadyMs")))
            page.close()
        browser.close()
    return {
        "load_event_ms": load,
        "load_event_median_ms": float(np.median(load)),
        "plot_ready_ms": ready,
        "plot_ready_median_ms": float(np.median(ready)),
        "external_requests": [u for u in requests if not u.startswith(("file:", "data:"))],
    }


def html_one_hour(work: Path, doc: dict) -> None:
    """One hour at 1 kHz with 50 flagged intervals: 50 one-second stuck spells, every
    70 s from 60 s, on the body and the wheel sensor in turn."""
    from suspscan.simulation.faults import Fault

    log = work / "hour-50.mcap"
    if not log.exists():
        faults = [Fault(("sprung", "unsprung")[i % 2], "stuck", None, 60.0 + 70 * i, 61.0 + 70 * i) for i in range(50)]
        t, y = simulate(3600.0, 1000.0, None, seed=3, faults=faults)
        mcap_log(log, t, y)
    out = work / "hour-50-report"
    result = subprocess.run(
        [sys.executable, __file__, "--child", str(log), str(out)], check=True, capture_output=True, text=True
    )
    one = json.loads(result.stdout.strip().splitlines()[-1])
    summary = json.loads((out / "summary.json").read_text())
    flagged = [i for i in summary["corners"]["rig"]["intervals"] if i["detector"] in ("flat_line",)]
    # The same analysis with the results exported to MCAP (layout 2: 1.1 million messages).
    export = work / "hour-50.results.mcap"
    start = time.perf_counter()
    subprocess.run(
        [
            sys.executable,
            "-m",
            "suspscan",
            "analyze",
            str(log),
            "--out",
            str(work / "hour-50-json"),
            "--format",
            "json",
            "--export",
            str(export),
            "--quiet",
        ],
        check=True,
    )
    doc["export_one_hour"] = {
        "analyze_json_and_export_s": time.perf_counter() - start,
        "export_mb": export.stat().st_size / 1e6,
    }
    doc["html_one_hour_50_intervals"] = {
        "flat_line_intervals": len(flagged),
        "html_mb": one["html_mb"],
        "pdf_mb": (out / "report.pdf").stat().st_size / 1e6,
        "report_s": one["timings_s"]["report"],
        **browser_load(out / "report.html"),
    }
    print(json.dumps({k: doc[k] for k in ("html_one_hour_50_intervals", "export_one_hour")}, indent=1), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workdir", type=Path, default=None)
    parser.add_argument("--skip-batch", action="store_true")
    parser.add_argument("--html-only", action="store_true", help="only the one-hour, 50-interval HTML report")
    parser.add_argument("--batch-only", action="store_true", help="only the batch part, reusing --workdir logs")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    parser.add_argument("--singles", nargs="+", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child_analyze(*args.child)
        return
    if args.singles:
        child_singles(args.singles[0], args.singles[1:])
        return
    work = args.workdir or Path(tempfile.mkdtemp(prefix="suspscan-e2e-"))
    work.mkdir(parents=True, exist_ok=True)
    doc = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    big = work / "hour.mcap"
    if not args.batch_only and not args.html_only:
        if not big.exists():
            start = time.perf_counter()
            t, y = simulate(3600.0, 1000.0, 1800.0, seed=1)
            mcap_log(big, t, y)
            print(f"one hour simulated and written in {time.perf_counter() - start:.0f} s", flush=True)
        one_hour(big, work, doc)
    if not args.batch_only:
        html_one_hour(work, doc)
    if not args.skip_batch and not args.html_only:
        logs = []
        t, base = simulate(600.0, 500.0, None, seed=2) if not (work / "drive19.mcap").exists() else (None, None)
        for i in range(20):
            path = work / f"drive{i:02d}.mcap"
            logs.append(path)
            if base is None:
                continue
            y = base + np.random.default_rng(100 + i).normal(0, [0.02, 0.2], base.shape)
            if i % 2:
                y[t >= 300, i % 4 // 2] += 0.5  # a bias on one of the sensors in every other log
            mcap_log(path, t, y)
        for old in ("b1", "b2", "bd", "singles", "singles-after"):
            shutil.rmtree(work / old, ignore_errors=True)
        load = {"before_singles": load_average()}

        def singles(name: str) -> dict:
            """The single analyses, in a process of their own."""
            run = subprocess.run(
                [sys.executable, __file__, "--singles", str(work / name), *map(str, logs)],
                check=True,
                capture_output=True,
                text=True,
            )
            return json.loads(run.stdout.strip().splitlines()[-1])

        # Single analyses before and after the 1-worker batch, so that a change in the
        # other jobs' load shows as a difference between the two.
        single = singles("singles")
        load["before_one_worker"] = load_average()
        one_worker = batch_time(logs, work / "b1", 1)
        one_worker_cpu = LAST_CPU["s"]
        load["after_one_worker"] = load_average()
        single_after = singles("singles-after")
        load["before_two_workers"] = load_average()
        two_workers = batch_time(logs, work / "b2", 2)
        from distributed import LocalCluster

        with LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
        ) as cluster:
            load["before_dask"] = load_average()
            dask_s = batch_time(logs, work / "bd", 2, cluster.scheduler_address)
        load["after_dask"] = load_average()
        pages = list((work / "b2").glob("*/report.html"))
        doc["batch_20_logs_10_min"] = {
            "one_worker_s": one_worker,
            "two_workers_s": two_workers,
            "throughput_ratio": one_worker / two_workers,
            "dask_2_workers_s": dask_s,
            "dask_summary_equals_local": summary_rows(work / "bd") == summary_rows(work / "b2"),
            "sum_single_analyses_s": [single["sum_s"], single_after["sum_s"]],
            "single_warm_up_s": single["warm_up_s"],
            "one_worker_over_sum_single": one_worker / np.mean([single["sum_s"], single_after["sum_s"]]),
            "one_worker_cpu_s": one_worker_cpu,
            "sum_single_analyses_cpu_s": [single["sum_cpu_s"], single_after["sum_cpu_s"]],
            "one_worker_cpu_over_sum_single_cpu": one_worker_cpu
            / np.mean([single["sum_cpu_s"], single_after["sum_cpu_s"]]),
            "dask_over_local_2_workers": dask_s / two_workers,
            "bokeh_js_copies": len(list((work / "b2" / "assets").glob("*.js"))),
            "html_mb_per_log": sum(p.stat().st_size for p in pages) / len(pages) / 1e6,
            "single_html_mb": (work / "singles" / "single00" / "report.html").stat().st_size / 1e6,
            "load_average_1min": load,
        }
        print(json.dumps(doc["batch_20_logs_10_min"], indent=1), flush=True)
    doc["machine"] = {"python": platform.python_version(), "machine": platform.machine()}
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
