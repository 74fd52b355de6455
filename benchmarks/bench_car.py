"""One hour of a whole car at 1 kHz: the eight-sensor analysis against the two-sensor one
(issue 29's target: end to end, reports written, at most 2.5 times the two-sensor time;
and issue 16's: everything after ingest at most 30 % of the ingest, and the ingest at
most 4.5 times the two-sensor ingest, for four times the messages).

The signals are four quarter-car runs of ``genesis_coupe_car``'s corners (one seed each,
ISO C at 60 km/h, 1 kHz): the full-car simulator integrates at 4 kHz in a Python loop
(120 s took 26.4 s here), so the hour would take about 13 min. The corners' stages do not
depend on the coupling; the parity check does: four independent corners are no rigid
body, so it flags most of the hour and isolates every interval, more work than a real
car's log gives it. They are written as eight ``sensor_msgs/Imu``
topics in one zstd MCAP file, and the front-left pair alone as a two-topic file. Each
analysis runs in a fresh process, as ``analyze --vehicle genesis_coupe_car`` reads it:
one read of all eight channels, every corner's :func:`~suspscan.diagnosis.corner.diagnose` on it
(with its stage timings), then the parity check; no reports are written.

End to end (issue 29), each analysis is also run as ``suspscan analyze LOG --vehicle V``
runs it, in a fresh process with the command line's process settings
(:func:`bench_analyze.as_the_cli`, one BLAS thread as :func:`suspscan.api.analyze` sets
it): ``genesis_coupe_car`` on the eight-topic file (the read, every corner, parity) and
``genesis_coupe`` on the two-topic one, each writing its HTML, PDF and JSON reports. The
process's wall time, from its start (imports and the model's load counted) to its exit,
is the figure set against the target; the analysis and the reports are timed inside it
too, and the summary's SHA-256 (its time and version left out) is kept so that runs,
and commits, can be checked equal.

    python benchmarks/bench_car.py [--seconds 3600] [--workdir DIR] [--reuse] [--repeat 3] [--against DIR]

The analyses are measured ``--repeat`` times, interleaved (two, eight, two end to end,
eight end to end): on this 2-core machine one run's two-sensor ingest varies by a tenth
or more, and the ratios with it. Each figure has the 1-minute load average beside it.
With ``--against DIR`` (a checkout of an earlier commit, its templates linked as
``DIR/suspscan/templates``) the end-to-end pair is run with it too, after this
checkout's in each round, so that before and after see the same load.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from bench_analyze import as_the_cli, load_average, mcap_log

RESULTS = Path(__file__).parent / "results" / "car.json"
CORNERS = ("FL", "FR", "RL", "RR")


def corner_run(job: tuple[str, float, int]) -> np.ndarray:
    """(N, 2) measured accelerations of one corner's quarter car. [m/s^2]"""
    from suspscan.config.car import load_car
    from suspscan.simulation.quarter_car import simulate
    from suspscan.simulation.roads import parse_road

    corner, seconds, seed = job
    vehicle = load_car("genesis_coupe_car").corners[corner].vehicle
    return simulate(vehicle, parse_road("iso:C@60"), seconds, 1000.0, "skyhook", seed=seed).measured


def write_mcap(path: Path, topics: list[str], y: np.ndarray) -> None:
    """Eight (or two) Imu topics at 1 kHz, as the analyze benchmark writes its two."""
    mcap_log(path, np.arange(len(y)) / 1000.0, y, topics=tuple(topics))


def child(path: str, corners: str) -> None:
    """In a fresh process, as :func:`~suspscan.diagnosis.car.diagnose_car` does it: one read
    of every named corner's channels, then each corner's diagnosis (its conditioning
    counted as ingest, as ``diagnose`` counts it), then parity."""
    from suspscan.config.car import load_car
    from suspscan.diagnosis.car import _parity
    from suspscan.diagnosis.corner import DEFAULT_RULE, diagnose, read_options, read_with_axes
    from suspscan.diagnosis.evaluator import load_model
    from suspscan.formats import input_format
    from suspscan.formats.ingest import default_channels

    car = load_car("genesis_coupe_car")
    evaluator = load_model()
    names = corners.split(",")
    stages, diagnoses = {}, {}
    start = time.perf_counter()
    recording, read_s = None, 0.0
    if len(names) > 1:
        fmt = input_format(Path(path))
        selectors = [s for n in names for s in default_channels(car.corners[n].vehicle, fmt).values()]
        recording = read_with_axes(Path(path), selectors, None, read_options(Path(path), car.corners[names[0]].vehicle))
        read_s = time.perf_counter() - start
    for name in names:
        timings: dict[str, float] = {}
        diagnoses[name] = diagnose(path, car.corners[name].vehicle, evaluator, timings=timings, recording=recording)
        stages[name] = timings
    parity_s = None
    if len(diagnoses) == 4:
        t0 = time.perf_counter()
        _parity(car, diagnoses, {}, CORNERS, DEFAULT_RULE)
        parity_s = time.perf_counter() - t0
    out = {"read_s": read_s, "stages_s": stages, "parity_s": parity_s, "total_s": time.perf_counter() - start}
    print(json.dumps(out))


def summary_digest(summary: dict) -> str:
    """SHA-256 of a summary without the fields that name the run (its time, the version):
    equal for equal results."""
    kept = {k: v for k, v in summary.items() if k not in ("generated_at", "suspscan_version")}
    return hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()


def child_end_to_end(path: str, vehicle: str, out: str) -> None:
    """In a fresh process, as ``suspscan analyze PATH --vehicle VEHICLE --out OUT`` runs it:
    the CLI's process settings, :func:`suspscan.api.analyze` and the reports (HTML, PDF,
    JSON), as :func:`suspscan.api.analyze_and_report` writes them."""
    if os.environ.get("SUSPSCAN_AGAINST"):
        # The other checkout whole: an editable install's finder would still map
        # suspscan.templates to this checkout's templates/.
        sys.meta_path = [f for f in sys.meta_path if "editable" not in getattr(f, "__module__", "")]
    as_the_cli()
    from suspscan import api
    from suspscan.report.write import write_reports

    start = time.perf_counter()
    cd = api.analyze(path, vehicle)
    analyzed = time.perf_counter()
    s, _ = write_reports(cd, Path(out), ["html", "pdf", "json"], "a4")
    done = time.perf_counter()
    statuses = {k: v["verdict"] for k, v in s["sensors"].items()}
    print(
        json.dumps(
            {
                "analyze_s": analyzed - start,
                "report_s": done - analyzed,
                "in_process_s": done - start,
                "verdicts": statuses,
                "summary_sha256": summary_digest(s),
            }
        )
    )


def end_to_end(path: Path, vehicle: str, out: Path, against: Path | None = None) -> dict:
    """One ``analyze`` in a fresh process (of the checkout ``against``, imported through
    PYTHONPATH, where given): its wall time from start to exit [s] and what it printed."""
    env = dict(os.environ)
    if against is not None:
        env["PYTHONPATH"] = str(against)
        env["SUSPSCAN_AGAINST"] = "1"
    load = load_average()
    start = time.perf_counter()
    result = subprocess.run(
        [sys.executable, __file__, "--end-to-end", str(path), vehicle, str(out)],
        check=True,
        capture_output=True,
        text=True,
        env=env,
    )
    wall = time.perf_counter() - start
    return {"process_s": wall, "load_average": load, **json.loads(result.stdout.strip().splitlines()[-1])}


def measure(path: Path, corners: str) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--child", str(path), corners], check=True, capture_output=True, text=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3600.0)
    parser.add_argument("--workdir", type=Path, default=None)
    parser.add_argument("--reuse", action="store_true", help="reuse the logs already in --workdir")
    parser.add_argument("--repeat", type=int, default=3, help="measure both analyses this many times")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    parser.add_argument(
        "--against",
        type=Path,
        default=None,
        help="also run the end-to-end analyses with this checkout of another commit (imported through "
        "PYTHONPATH, its templates linked as suspscan/templates), in turn with this one's",
    )
    parser.add_argument("--end-to-end", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(*args.child)
        return
    if args.end_to_end:
        child_end_to_end(*args.end_to_end)
        return
    from suspscan.config.car import load_car

    car = load_car("genesis_coupe_car")
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="suspscan-car-"))
    workdir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    if not (args.reuse and (workdir / "car.mcap").is_file() and (workdir / "fl.mcap").is_file()):
        jobs = [(c, args.seconds, k) for k, c in enumerate(CORNERS)]
        with ProcessPoolExecutor(2) as pool:
            runs = dict(zip(CORNERS, pool.map(corner_run, jobs), strict=True))
        topics = [car.corners[c].vehicle.channels.sprung.rsplit(".linear", 1)[0] for c in CORNERS]
        wheels = [car.corners[c].vehicle.channels.unsprung.rsplit(".linear", 1)[0] for c in CORNERS]
        eight = [t for pair in zip(topics, wheels, strict=True) for t in pair]
        write_mcap(workdir / "car.mcap", eight, np.column_stack([runs[c] for c in CORNERS]))
        write_mcap(workdir / "fl.mcap", eight[:2], runs["FL"])
    made = time.perf_counter() - start

    def split(m: dict) -> tuple[float, float]:
        ingest = m["read_s"] + sum(s["ingest"] for s in m["stages_s"].values())
        after = sum(sum(v for k, v in s.items() if k != "ingest") for s in m["stages_s"].values())
        return ingest, after + (m["parity_s"] or 0.0)

    runs, e2e, against = [], [], []
    for _ in range(args.repeat):
        load = load_average()
        two = measure(workdir / "fl.mcap", "FL")
        whole = measure(workdir / "car.mcap", ",".join(CORNERS))
        (ingest2, after2), (ingest8, after8) = split(two), split(whole)
        runs.append(
            {
                "load_average": load,
                "two_sensor": {**two, "ingest_s": ingest2, "after_ingest_s": after2},
                "eight_sensor": {**whole, "ingest_s": ingest8, "after_ingest_s": after8},
                "ingest_ratio": ingest8 / ingest2,
                "after_ingest_share": after8 / ingest8,
            }
        )
        two = end_to_end(workdir / "fl.mcap", "genesis_coupe", workdir / "report-fl")
        whole = end_to_end(workdir / "car.mcap", "genesis_coupe_car", workdir / "report-car")
        e2e.append(
            {
                "two_sensor": two,
                "eight_sensor": whole,
                "ratio": whole["process_s"] / two["process_s"],
                "in_process_ratio": whole["in_process_s"] / two["in_process_s"],
            }
        )
        if args.against is not None:
            two = end_to_end(workdir / "fl.mcap", "genesis_coupe", workdir / "report-fl-against", args.against)
            whole = end_to_end(workdir / "car.mcap", "genesis_coupe_car", workdir / "report-car-against", args.against)
            against.append(
                {
                    "two_sensor": two,
                    "eight_sensor": whole,
                    "ratio": whole["process_s"] / two["process_s"],
                    "in_process_ratio": whole["in_process_s"] / two["in_process_s"],
                }
            )

    def spread(key: str, rows: list[dict] = runs) -> dict:
        x = [r[key] for r in rows]
        return {"min": min(x), "median": float(np.median(x)), "max": max(x)}

    def best(kind: str, key: str, rows: list[dict] = e2e) -> float:
        return min(r[kind][key] for r in rows)

    def digests(rows: list[dict]) -> dict:
        return {k: sorted({r[k]["summary_sha256"] for r in rows}) for k in ("two_sensor", "eight_sensor")}

    def summary_of(rows: list[dict]) -> dict:
        return {
            "ratio": spread("ratio", rows),
            "in_process_ratio": spread("in_process_ratio", rows),
            "best_process_s": {k: best(k, "process_s", rows) for k in ("two_sensor", "eight_sensor")},
            "best_ratio": best("eight_sensor", "process_s", rows) / best("two_sensor", "process_s", rows),
            "summary_sha256": digests(rows),
            "runs": rows,
        }

    doc = {
        "benchmark": "one hour of eight accelerometers at 1 kHz in one MCAP, analysed corner by corner, and parity",
        "command": " ".join(["python", "benchmarks/bench_car.py", *sys.argv[1:]]),
        "commit": _commit(),
        "seconds": args.seconds,
        "files_mb": {n: (workdir / n).stat().st_size / 1e6 for n in ("car.mcap", "fl.mcap")},
        "end_to_end": {
            "what": "suspscan analyze LOG --vehicle genesis_coupe_car (eight topics) against --vehicle genesis_coupe "
            "(the front-left pair's two topics), HTML+PDF+JSON reports, each in a fresh process; process_s is the "
            "process's wall time from start to exit",
            **summary_of(e2e),
        },
        "end_to_end_against": None
        if args.against is None
        else {"checkout": str(args.against), "commit": _commit(args.against), **summary_of(against)},
        "ingest_ratio": spread("ingest_ratio"),
        "after_ingest_share": spread("after_ingest_share"),
        "targets": {"end_to_end_ratio_max": 2.5, "ingest_ratio_max": 4.5, "after_ingest_share_max": 0.30},
        "load_average_end": [round(x, 2) for x in os.getloadavg()],
        "runs": runs,
        "logs_written_s": made,
    }
    RESULTS.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc, indent=2))


def _commit(checkout: Path | None = None) -> str:
    """The checkout measured (this one by default): its commit, with ``+dirty`` when it
    has uncommitted changes; "unknown" outside git (an exported tree)."""
    here = checkout or Path(__file__).parent
    try:
        git = {"cwd": here, "capture_output": True, "text": True}
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], **git)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", ":/suspscan"], **git)
    except OSError:
        return "unknown"
    if head.returncode != 0:
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


if __name__ == "__main__":
    main()
