"""Analyse every committed fixture and write its summary.json into one folder, so that
two checkouts' summaries can be diffed (a refactor must leave them as they were).

    python benchmarks/fixture_summaries.py OUT_DIR
    python benchmarks/fixture_summaries.py --diff BEFORE_DIR AFTER_DIR
    python benchmarks/fixture_summaries.py --against GIT_REF

``--against`` checks the commit out into a temporary worktree, analyses every fixture
with that code and with this checkout's, and diffs the two (exit 1 when any differs).
Both run in this Python environment, so the dependencies are the same.

The car fixtures are analysed with genesis_coupe_car, the others with genesis_coupe.
The diff ignores the fields that name the run rather than its result: the generation
time, the suspscan version and the output paths.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"
IGNORED = {"generated_at", "suspscan_version", "version", "out", "report", "files"}


def fixtures() -> list[Path]:
    """Every log in fixtures/: a file or a ROS 2 bag folder with a labels sidecar."""
    return sorted(p.with_name(p.name.removesuffix(".labels.json")) for p in FIXTURES.glob("*.labels.json"))


def fixture_vehicle(log: Path) -> str:
    """The config a fixture was written for: a layout's example config in fixtures/
    (its name is the log's prefix), else the built-in car or corner."""
    for config in sorted(FIXTURES.glob("*.toml")):
        if log.name.startswith(config.stem + "_"):
            return f"fixtures/{config.name}"
    return "genesis_coupe_car" if log.name.startswith("car_") else "genesis_coupe"


def analyse(out: Path, code: Path | None = None) -> None:
    """Every fixture's summary.json into ``out``, analysed by the package under
    ``code`` (a checkout) or, by default, the one this Python imports."""
    env = dict(os.environ, PYTHONPATH=str(code)) if code else None
    out = out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    for log in fixtures():
        vehicle = fixture_vehicle(log)
        folder = out / log.name
        # A path relative to the checkout, so that summaries of two checkouts compare.
        cmd = [sys.executable, "-m", "suspscan", "analyze", f"fixtures/{log.name}", "--vehicle", vehicle,
               "--format", "json", "--out", str(folder), "--quiet"]
        run = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=code or FIXTURES.parent)
        print(f"{log.name}: exit {run.returncode}", run.stderr.strip()[-300:])


def _clean(doc):
    if isinstance(doc, dict):
        return {k: _clean(v) for k, v in doc.items() if k not in IGNORED}
    if isinstance(doc, list):
        return [_clean(v) for v in doc]
    return doc


def diff(before: Path, after: Path) -> int:
    changed = 0
    for a in sorted(before.glob("*/summary.json")):
        b = after / a.parent.name / "summary.json"
        if not b.exists():
            print(f"{a.parent.name}: missing after")
            changed += 1
            continue
        if _clean(json.loads(a.read_text())) != _clean(json.loads(b.read_text())):
            print(f"{a.parent.name}: differs")
            changed += 1
        else:
            print(f"{a.parent.name}: same")
    return 1 if changed else 0


def against(ref: str) -> int:
    """Diff this checkout's fixture summaries against those of the commit ``ref``."""
    root = FIXTURES.parent
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "old"
        subprocess.run(["git", "-C", str(root), "worktree", "add", "-q", "--detach", str(old), ref], check=True)
        try:
            analyse(Path(tmp) / "before", code=old)
            analyse(Path(tmp) / "after", code=root)
            return diff(Path(tmp) / "before", Path(tmp) / "after")
        finally:
            subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(old)], check=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="*", type=Path)
    parser.add_argument("--diff", action="store_true")
    parser.add_argument("--against", metavar="GIT_REF")
    args = parser.parse_args()
    if args.against:
        return against(args.against)
    if args.diff:
        return diff(*args.dirs)
    analyse(args.dirs[0])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
