"""Many logs at once: local worker processes or a Dask distributed cluster.

Every log is analysed as ``analyze`` does it, into ``OUT/<name>/``. Each finished log
leaves a ``row.json`` there, written atomically, so an interrupted batch loses nothing
already done; a re-run skips logs whose row records the same input hash, model and
suspscan version (unless ``force``). The index (``index.html``, ``summary.csv``,
``summary.json``) is rebuilt from the rows at the end.

Each log is read and analysed once, in its worker, and its row is made there from the
summary in memory. The pages share one copy of BokehJS, ``OUT/assets/bokeh-*.min.js``,
written once by the driver before any worker starts (or each page embeds its own, with
``embed_js``).
"""

from __future__ import annotations

import csv
import glob
import hashlib
import io
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from suspscan.errors import SuspscanError
from suspscan.memory import freed_memory_kept, give_back_freed_memory, keep_freed_memory
from suspscan.version import __version__

SCHEMA = "suspscan.batch/3"
COLUMNS = (
    "log", "status", "error", "svm_intervals", "limit_check_intervals", "residual_threshold_intervals",
    "svm_vs_limit_check", "report",
)  # fmt: skip


def expand(patterns: list[str]) -> list[Path]:
    """Log paths from paths and glob patterns, in a stable order, without repeats."""
    out: list[Path] = []
    for pattern in patterns:
        matches = sorted(glob.glob(pattern)) if any(c in pattern for c in "*?[") else [pattern]
        if not matches:
            raise SuspscanError(f"{pattern}: matches no log")
        for m in matches:
            path = Path(m)
            if not path.exists():
                raise SuspscanError(f"{path}: no such log file or folder")
            if path not in out and not path.name.endswith(".labels.json"):
                out.append(path)
    return out


def input_hash(path: Path) -> str:
    """sha256 over a log's bytes (every file of a bag folder, in name order)."""
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for f in files:
        h.update(f.name.encode())
        with open(f, "rb") as stream:
            while block := stream.read(1 << 20):
                h.update(block)
    return h.hexdigest()


def report_name(path: Path) -> str:
    """A folder name for a log's reports: its name and a short hash of its full path."""
    stem = path.name.replace(".", "_")
    return f"{stem}-{hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:8]}"


DEFAULT_OPTIONS: dict[str, Any] = {
    "sprung": None,
    "unsprung": None,
    "time": "auto",
    "time_unit": None,
    "gravity": "auto",
    "units": ["auto", "auto"],
    "force_channel": False,
}
"""The diagnosis options of a batch, as ``analyze`` defaults them."""


def analyze_one(
    path: str,
    vehicle: str,
    model: str | None,
    out: str,
    formats: list[str],
    options: dict[str, Any] | None = None,
    js_src: str | None = None,
) -> dict[str, Any]:
    """Analyse one log into ``out``; a picklable task for a process pool or Dask.

    ``options`` go to :func:`~suspscan.api.analyze` (channels, time, gravity, units, ...),
    which diagnoses a rig or every corner of a car. ``js_src``: where the page loads
    BokehJS from (relative to ``out``), else it embeds it. Returns the log's row, made
    from the summary in memory; a log that fails gives a row with its one-line error.
    """
    from suspscan.api import analyze
    from suspscan.diagnosis.evaluator import load_model
    from suspscan.report.write import write_reports

    log = Path(path)
    folder = Path(out)
    options = {**DEFAULT_OPTIONS, **(options or {})}
    row: dict[str, Any] = {
        "log": str(log),
        "report": folder.name,
        "schema": SCHEMA,
        "suspscan_version": __version__,
        "options": options,
        "html_js": _html_js(formats, js_src),
    }
    try:
        row["input_hash"] = input_hash(log)
        ev = load_model(model)
        row["model_sha256"] = ev.sha256
        reading = {k: v for k, v in options.items() if k not in ("sprung", "unsprung")}
        channels = {"sprung": options["sprung"], "unsprung": options["unsprung"]}
        cd = analyze(log, vehicle, channels=channels, model=ev, **reading)
        s, _ = write_reports(cd, folder, formats, js_src=js_src)
    except SuspscanError as err:
        return {**row, "status": "failed", "error": str(err)}
    except Exception as err:  # noqa: BLE001 - one broken log must not stop the batch
        return {**row, "status": "failed", "error": f"internal error: {type(err).__name__}: {err}"}
    corners = s["corners"].values()
    counts = {
        det: sum(1 for c in corners for i in c["intervals"] if i["detector"] == det)
        for det in next(iter(cd.corners.values())).intervals
    }
    disagree = any(
        bool(d.intervals["svm"][k]) != bool(d.intervals["limit_check"][k])
        for d in cd.corners.values()
        for k in ("sprung", "unsprung")
    )
    return {
        **row,
        "status": "ok",
        "error": "",
        "sensors": s["sensors"],
        "intervals": counts,
        "svm_vs_limit_check": "disagree" if disagree else "agree",
        "metrics": {name: c["metrics"] for name, c in s["corners"].items() if c["metrics"]},
        "warnings": sum(len(c["warnings"]) for c in corners),
    }


def _html_js(formats: list[str] | tuple[str, ...], js_src: str | None) -> str | None:
    """How a row's page has BokehJS: ``embedded``, the shared copy's path, or None
    (no page)."""
    if "html" not in formats:
        return None
    return js_src or "embedded"


def _analyze_one_alone(*task: Any) -> dict[str, Any]:
    """:func:`analyze_one` on one core, with suspscan's malloc settings for the task
    (:func:`~suspscan.memory.freed_memory_kept`): a Dask worker has no initialiser, and
    two workers on two cores must not each run several threads."""
    from threadpoolctl import threadpool_limits

    with freed_memory_kept(), threadpool_limits(1):
        return analyze_one(*task)


def _analyze_one_here(*task: Any) -> dict[str, Any]:
    """:func:`analyze_one` in a local worker, its free memory given back after each log."""
    try:
        return analyze_one(*task)
    finally:
        give_back_freed_memory()


def _current(
    row_file: Path, log: Path, model_sha: str, options: dict[str, Any], html_js: str | None = None
) -> dict[str, Any] | None:
    """The recorded row of a log if its reports are current (same row layout, log,
    model, version, options and way to BokehJS), else None."""
    try:
        row = json.loads(row_file.read_text())
    except (OSError, ValueError):
        return None
    if (
        row.get("status") == "ok"
        and row.get("schema") == SCHEMA  # a row of another layout is analysed again
        and row.get("suspscan_version") == __version__
        and row.get("model_sha256") == model_sha
        and row.get("options", {}) == options
        # When a page is asked for, it must have BokehJS the way asked (a row from before
        # the shared copy embedded it); a run without pages takes any.
        and (html_js is None or row.get("html_js", "embedded") == html_js)
        and row.get("input_hash") == input_hash(log)
    ):
        return row
    return None


def _one_thread() -> None:
    """Worker initialiser: one core per worker, so N workers do not oversubscribe N cores
    with numpy's thread pools, and suspscan's malloc settings."""
    from threadpoolctl import threadpool_limits

    keep_freed_memory()
    threadpool_limits(1)


def _local(tasks: list[tuple], workers: int) -> Iterator[dict[str, Any]]:
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=workers, initializer=_one_thread) as pool:
        # No list of the futures kept: as_completed lets go of each one it yields, so
        # the rows of a long batch are not held twice.
        for future in as_completed([pool.submit(_analyze_one_here, *t) for t in tasks]):
            yield future.result()


def _dask(tasks: list[tuple], address: str) -> Iterator[dict[str, Any]]:
    try:
        from distributed import Client, as_completed
    except ImportError as err:
        raise SuspscanError("--scheduler needs Dask: pip install 'suspscan[dask]'") from err
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as err:
        raise SuspscanError(f"--scheduler {address}: cannot reach the Dask scheduler: {err}") from err
    with client:
        # pure=False: a re-run must analyse again, not reuse a cached result.
        for future in as_completed([client.submit(_analyze_one_alone, *t, pure=False) for t in tasks]):
            row = future.result()
            future.release()  # the cluster may forget the row once it is here
            yield row


def run_batch(
    logs: list[Path],
    vehicle: str,
    out: Path,
    model: str | None = None,
    workers: int = 2,
    scheduler: str | None = None,
    force: bool = False,
    formats: tuple[str, ...] = ("html", "pdf", "json"),
    progress: Callable[[int, int, int], None] | None = None,
    options: dict[str, Any] | None = None,
    embed_js: bool = False,
) -> list[dict[str, Any]]:
    """Analyse every log and write the index; returns one row per log, in input order.

    ``options`` go to every log's diagnosis (see :func:`analyze_one`); a log analysed
    with other options is analysed again. ``progress(done, failed, total)`` is called
    as results arrive. The pages load BokehJS from one shared copy in ``out/assets/``
    (written here, once, before any log), or each embeds its own with ``embed_js``.
    """
    from suspscan.diagnosis.evaluator import load_model
    from suspscan.files import write_atomic
    from suspscan.report.html import write_bokeh_asset

    model_sha = load_model(model).sha256
    options = {**DEFAULT_OPTIONS, **(options or {})}
    # Written by the driver before any task, so no two workers race for it; the pages
    # are one folder down.
    js_src = None if embed_js or "html" not in formats else f"../{write_bokeh_asset(out)}"
    html_js = _html_js(formats, js_src)
    rows: dict[str, dict[str, Any]] = {}
    tasks = []
    for log in logs:
        folder = out / report_name(log)
        row = None if force else _current(folder / "row.json", log, model_sha, options, html_js)
        if row is not None:
            rows[str(log)] = {**row, "skipped": True}
        else:
            tasks.append((str(log), vehicle, model, str(folder), list(formats), options, js_src))
    done, failed, total = len(rows), 0, len(logs)
    if progress:
        progress(done, failed, total)
    results = _dask(tasks, scheduler) if scheduler else _local(tasks, workers)
    for row in results:
        rows[row["log"]] = row
        write_atomic(out / row["report"] / "row.json", (json.dumps(row, indent=1, sort_keys=True) + "\n").encode())
        done += 1
        failed += row["status"] == "failed"
        if progress:
            progress(done, failed, total)
    ordered = [rows[str(log)] for log in logs]
    write_index(ordered, out)
    return ordered


def _flat(row: dict[str, Any]) -> dict[str, Any]:
    sensors = row.get("sensors") or {}
    intervals = row.get("intervals") or {}
    per_sensor = {
        f"{key}_{column}": v.get(field)
        for key, v in sensors.items()
        for column, field in (("status", "status"), ("first_s", "first_detection_s"), ("kind", "kind"))
    }
    return per_sensor | {
        "log": row["log"],
        "status": row["status"],
        "error": row.get("error", ""),
        "svm_intervals": intervals.get("svm"),
        "limit_check_intervals": intervals.get("limit_check"),
        "residual_threshold_intervals": intervals.get("residual_threshold"),
        "svm_vs_limit_check": row.get("svm_vs_limit_check", ""),
        "report": f"{row['report']}/report.html" if row["status"] == "ok" else "",
    }


def write_index(rows: list[dict[str, Any]], out: Path) -> None:
    """``summary.json``, ``summary.csv`` and ``index.html`` for the rows."""
    from suspscan.diagnosis.metrics import pool
    from suspscan.files import write_atomic
    from suspscan.report.common import environment

    flat = [_flat(r) for r in rows]
    labelled = [m for r in rows if r["status"] == "ok" for m in (r.get("metrics") or {}).values()]
    pooled = {det: pool([m[det] for m in labelled]) for det in labelled[0]} if labelled else None
    doc = {
        "schema": SCHEMA,
        "suspscan_version": __version__,
        "logs": len(rows),
        "failed": sum(r["status"] == "failed" for r in rows),
        "rows": flat,
        "metrics_per_log": {r["log"]: r.get("metrics") for r in rows if r.get("metrics")},
        "metrics_pooled": pooled,
    }
    # Each sensor (rig.sprung, FL.unsprung, ...) has its status, first detection and kind
    # columns after the error.
    extra = list(dict.fromkeys(k for f in flat for k in f if k not in COLUMNS))
    columns = (*COLUMNS[:3], *extra, *COLUMNS[3:])
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", restval="")
    writer.writeheader()
    writer.writerows(flat)
    html = environment().get_template("index.html.j2").render(rows=flat, doc=doc, columns=columns)
    write_atomic(out / "summary.json", (json.dumps(doc, indent=1, sort_keys=True) + "\n").encode())
    write_atomic(out / "summary.csv", buf.getvalue().encode())
    write_atomic(out / "index.html", html.encode())
