"""The long fuzz campaign of the log readers: 10,000 mutated inputs per format.

    python benchmarks/fuzz_readers.py [--inputs 10000] [--workers 2] [--formats blf blf-raw ...]

Each input is read and analysed in-process as ``analyze`` does, with a 10 s watchdog
(``tests/fuzzing.py`` has the seeds, the mutations and the runner). Writes
``benchmarks/results/fuzz.json`` and ``fuzz.md``: per format the inputs, how many ended
in exit 0 and exit 2, the internal errors and hangs (each with its input number, which
rebuilds it: ``fuzzing.mutate(seed, k)``), and the slowest input.

``blf-raw`` is the BLF seed rewritten without compression, so that the object mutations
reach the inner CAN objects (in the zlib seed they reach only the containers); its inputs
are the ``blf`` mutations drawn for the same numbers. ``mcap-streamed`` runs the ``mcap``
inputs through the streamed analysis (read chunk by chunk, issue 29) and, where that gives
a verdict, the whole-log one: a verdict that differs counts as an internal error.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from fuzzing import FORMATS, Seed, analyse_streamed, campaign  # noqa: E402

BLOCK = 500
EXTRA = ("blf-raw", "mcap-streamed")


def _raw_blf(seed: Seed, folder: Path) -> Seed:
    """The BLF seed's frames written again by python-can without compression."""
    import can

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "zlib.blf").write_bytes(seed.data)
    writer = can.BLFWriter(str(folder / "raw.blf"), compression_level=0)
    for msg in can.BLFReader(str(folder / "zlib.blf")):
        writer.on_message_received(msg)
    writer.stop()
    return Seed("blf", (folder / "raw.blf").read_bytes(), seed.name)


def _block(args: tuple[str, int, int]) -> dict:
    warnings.simplefilter("ignore")  # numpy overflow warnings on absurd values are expected here
    if args[0] == "blf-raw":  # the BLF seed rewritten uncompressed, so that mutations reach its CAN objects
        return campaign("blf", *args[1:], prepare=_raw_blf, name="blf-raw")
    if args[0] == "mcap-streamed":
        return campaign("mcap", *args[1:], name="mcap-streamed", run=analyse_streamed)
    return campaign(*args)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--inputs", type=int, default=10_000, help="mutated inputs per format")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    parser.add_argument("--formats", nargs="*", choices=FORMATS + EXTRA, default=list(FORMATS + EXTRA))
    args = parser.parse_args()
    jobs = [
        (fmt, start, min(BLOCK, args.inputs - start)) for fmt in args.formats for start in range(0, args.inputs, BLOCK)
    ]
    started = time.perf_counter()
    per: dict[str, dict] = {}
    with ProcessPoolExecutor(args.workers) as pool:
        for done, part in enumerate(pool.map(_block, jobs), 1):
            row = per.setdefault(
                part["format"],
                {"format": part["format"], "inputs": 0, "ok": 0, "error": 0, "internal": 0, "hang": 0,
                 "slowest_s": 0.0, "slowest_input": -1, "failures": []},
            )  # fmt: skip
            for key in ("inputs", "ok", "error", "internal", "hang"):
                row[key] += part[key]
            row["failures"] += part["failures"]
            if part["slowest_s"] > row["slowest_s"]:
                row["slowest_s"], row["slowest_input"] = part["slowest_s"], part["slowest_input"]
            print(f"{done}/{len(jobs)} blocks ({part['format']})", flush=True)
    seconds = time.perf_counter() - started
    rows = [per[f] for f in args.formats]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    doc = {
        "schema": "suspscan.bench.fuzz/1",
        "command": "python benchmarks/fuzz_readers.py " + " ".join(sys.argv[1:]),
        "commit": commit.stdout.strip() or "unknown",
        "machine": {"cpus": 2, "python": platform.python_version()},
        "watchdog_s": 10.0,
        "wall_s": round(seconds, 1),
        "formats": rows,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "fuzz.json").write_text(json.dumps(doc, indent=2) + "\n")
    lines = [
        f"Fuzz campaign: `{doc['command']}` at commit {doc['commit']}, {seconds / 60:.1f} min on {args.workers}",
        "workers; each input read and analysed in-process as `analyze` does, 10 s watchdog. The slowest",
        "input's time was taken with both cores busy.",
        "",
        "| format | inputs | exit 0 | exit 2 | internal errors | hangs | slowest input |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['format']} | {r['inputs']} | {r['ok']} | {r['error']} | {r['internal']} | {r['hang']} | "
            f"{r['slowest_s']:.2f} s (#{r['slowest_input']}) |"
        )
    (args.out / "fuzz.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
