"""Time and memory of each stage of ``analyze`` on one hour, against another checkout in the
same run.

One hour of genesis_coupe at 1 kHz (ISO C at 60 km/h, a +0.5 m/s^2 body-sensor bias from
1800 s: ``bench_analyze``'s drive) as a two-Imu zstd MCAP file (228 MB, 7.2 million
messages). Each analysis runs in a fresh process, as the library's ``analyze`` runs it
(one BLAS thread), for this checkout and for ``--against`` (a checkout of an earlier
commit, imported through PYTHONPATH), in turn, ``--repeats`` times: so the two see the same
machine load, and their ratio means more than either's seconds on a shared machine.

Per stage (read, condition, residuals, judge, verdict, baselines, reports): wall and CPU
time, and the peak resident memory while it ran (sampled every 10 ms), beside the memory
the process held after importing suspscan. Then the process's peak (VmHWM).

    python benchmarks/bench_stages.py [--log hour.mcap] [--against DIR] [--repeats 2]

DIR is a checkout of the other commit with its templates where the package finds them
without an install: ``ln -s ../templates DIR/suspscan/templates`` in a plain clone.

Writes ``benchmarks/results/stages.json`` and ``stages.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

RESULTS = Path(__file__).parent / "results"
ROOT = Path(__file__).resolve().parent.parent
STAGES = ("_read", "_condition", "_residuals", "_judge", "_verdict", "_baselines")


def _rss_mb(key: str = "VmRSS") -> float:
    line = next(x for x in Path("/proc/self/status").read_text().splitlines() if x.startswith(key + ":"))
    return int(line.split()[1]) / 1024


def child(log: str) -> None:
    """In a fresh process: the stages of one analysis, timed, with their memory peaks."""
    if os.environ.get("SUSPSCAN_AGAINST"):
        # The other checkout whole: an editable install's finder would still map
        # suspscan.templates to this checkout's templates/.
        sys.meta_path = [f for f in sys.meta_path if "editable" not in getattr(f, "__module__", "")]
    from bench_analyze import as_the_cli
    from threadpoolctl import threadpool_limits

    import suspscan.diagnosis.corner as corner
    from suspscan import load_vehicle
    from suspscan.config.car import load_car
    from suspscan.diagnosis.car import one_corner
    from suspscan.diagnosis.evaluator import load_model
    from suspscan.report.write import write_reports

    as_the_cli()
    vehicle, evaluator = load_vehicle("genesis_coupe"), load_model()
    stage = ["imports"]
    peaks: dict[str, float] = {}
    rows: dict[str, dict[str, float]] = {}

    def sample() -> None:
        while True:
            peaks[stage[0]] = max(peaks.get(stage[0], 0.0), _rss_mb())
            time.sleep(0.01)

    def timed(name: str, f):  # noqa: ANN001, ANN202 - wraps any stage function
        def run(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
            stage[0] = name
            wall, cpu = time.perf_counter(), time.process_time()
            try:
                return f(*args, **kwargs)
            finally:
                rows[name] = {"wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu}
                stage[0] = "between"

        return run

    for name in STAGES:
        setattr(corner, name, timed(name.lstrip("_"), getattr(corner, name)))
    base = _rss_mb()
    threading.Thread(target=sample, daemon=True).start()
    start, cpu = time.perf_counter(), time.process_time()
    with threadpool_limits(limits=1, user_api="blas"):
        d = corner.diagnose(log, vehicle, evaluator)
        with tempfile.TemporaryDirectory() as out:
            car = one_corner(load_car("genesis_coupe"), "rig", d)
            timed("reports", write_reports)(car, Path(out), ["html", "pdf", "json"])
    total = {"wall_s": time.perf_counter() - start, "cpu_s": time.process_time() - cpu}
    time.sleep(0.05)
    for name, row in rows.items():
        row["peak_rss_mb"] = peaks.get(name, float("nan"))
    print(json.dumps({"after_imports_mb": base, "stages": rows, "total": total, "peak_rss_mb": _rss_mb("VmHWM")}))


def run_one(log: Path, pythonpath: str | None) -> dict:
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
        env["SUSPSCAN_AGAINST"] = "1"
    out = subprocess.run(
        [sys.executable, __file__, "--child", str(log)], check=True, capture_output=True, text=True, env=env
    )
    doc = json.loads(out.stdout.strip().splitlines()[-1])
    doc["load_average"] = os.getloadavg()[0]
    return doc


def commit(path: Path) -> str:
    return subprocess.run(["git", "-C", str(path), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()  # fmt: skip


def best(runs: list[dict], key: str, stage: str | None = None) -> float:
    """The least of the runs' ``key`` (of ``stage``, else of the whole run)."""
    if stage:
        return min(r["stages"][stage][key] for r in runs)
    return min((r if key == "peak_rss_mb" else r["total"])[key] for r in runs)


def table(doc: dict) -> str:
    names = list(doc["this"]["runs"][0]["stages"])
    sides = [s for s in ("this", "against") if s in doc]
    head = " | ".join(f"{doc[s]['commit']} wall / CPU [s], peak RSS [MB]" for s in sides)
    lines = [f"| stage | {head} |", "|---|" + "---|" * len(sides)]
    for name in [*names, None]:
        cells = []
        for s in sides:
            runs = doc[s]["runs"]
            rss = best(runs, "peak_rss_mb", name)
            cells.append(f"{best(runs, 'wall_s', name):.2f} / {best(runs, 'cpu_s', name):.2f}, {rss:.0f}")
        lines.append(f"| {name or '**total**'} | " + " | ".join(cells) + " |")
    loads = ", ".join(f"{r['load_average']:.1f}" for s in sides for r in doc[s]["runs"])
    return (
        "\n".join(lines)
        + f"\n\nBest of {len(doc['this']['runs'])} runs a side, in turn (load averages {loads}); "
        + f"after imports the process held {doc['this']['runs'][0]['after_imports_mb']:.0f} MB. `{doc['command']}`\n"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log", type=Path, default=None, help="a one-hour log (else simulated into a temp folder)")
    parser.add_argument(
        "--against",
        type=Path,
        default=None,
        help="a checkout of another commit, with suspscan/templates linked to its templates/ (as a wheel has it)",
    )
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child)
        return
    log = args.log
    if log is None:
        from bench_analyze import mcap_log, simulate

        log = Path(tempfile.mkdtemp(prefix="suspscan-stages-")) / "hour.mcap"
        t, y = simulate(3600.0, 1000.0, 1800.0, seed=1)
        mcap_log(log, t, y)
    command = "python benchmarks/bench_stages.py" + (f" --against {args.against}" if args.against else "")
    doc: dict = {"command": command, "log_mb": log.stat().st_size / 1e6, "this": {"commit": commit(ROOT), "runs": []}}
    if args.against:
        doc["against"] = {"commit": commit(args.against), "runs": []}
    for _ in range(args.repeats):
        doc["this"]["runs"].append(run_one(log, None))
        if args.against:
            doc["against"]["runs"].append(run_one(log, str(args.against)))
    md = table(doc)
    (RESULTS / "stages.json").write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    (RESULTS / "stages.md").write_text("# analyze of one hour, stage by stage\n\n" + md, encoding="utf-8")
    print(md)


if __name__ == "__main__":
    main()
