"""Does the level test's healthy statistic grow with the road's excitation? (issue 27, item 3)

The level test (:func:`suspscan.diagnosis.detectors.level_flags`) flags a judged residual
whose retimed 0.5 s mean passes the fixed ``LEVEL_LIMIT``. An adaptive threshold (the
paper's reference [21], fitted from data) pays only where the healthy statistic grows
with a measured excitation: then the limit can sit lower on smooth roads, where a small
bias would otherwise hide under the limit that the roughest road sets.

On the budget's own calibration drives (:func:`calibrate_budget.jobs`, seeds 76000+,
three in four with every real-car effect), each drive is diagnosed from its MCAP log as
``analyze`` does. Per sensor and 0.5 s block: the largest |level| the test judged (its
flags' statistic, outside the 2 s after saturation, as the verdict does) and the
excitation at that sample, e_k(t) of :func:`suspscan.diagnosis.layout.excitation` (the
rms of the high-passed acceleration over the last 5 s, the layouts' measure). Then:

- the healthy peak per excitation quintile;
- the least line a + b e over every healthy block (a linear programme, as the layouts'
  limits are fitted), and the share of judged time where that line lies below 0.2 and
  0.3 m/s^2 (where a limit that follows the excitation could see a 0.2 m/s^2 bias that
  the fixed 0.3 cannot);
- a figure of the statistic against the excitation with both limits.

Analysis only: the verdict is not changed by this script. Writes
``results/level_excitation.{json,md,png}``.

    python benchmarks/level_excitation.py [--workers 1] [--drives 60]
"""

from __future__ import annotations

import argparse
import json
import subprocess
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import scipy.optimize
from calibrate_budget import DRIVE_S, healthy_diagnosis, jobs

from suspscan.datatypes import SENSORS
from suspscan.diagnosis.conditioning import saturated
from suspscan.diagnosis.detectors import LEVEL_EIGENVALUE, LEVEL_LIMIT, LEVEL_MEAN_S
from suspscan.diagnosis.features import recently, retimed
from suspscan.diagnosis.layout import excitation

RESULTS = Path(__file__).parent / "results"
BLOCK_S = 0.5
QUINTILES = 5


def one(job: dict[str, Any]) -> dict[str, Any]:
    """One healthy drive: per sensor and 0.5 s block, the level statistic's largest
    |value| [m/s^2] and the excitation at that sample [m/s^2]."""
    d = healthy_diagnosis(job)
    s = d.signals
    fs = s.sample_rate
    e = excitation(SENSORS, np.nan_to_num(s.accel), fs)
    excluded = recently(saturated(s), int(round(d.feature_pipeline.settle_s * fs)))
    n = max(1, int(round(LEVEL_MEAN_S * fs)))
    block = int(round(BLOCK_S * fs))
    out: dict[str, Any] = {"job": job, "judged_s": 0.0, "blocks": {k: [] for k in SENSORS}}
    lam = d.feature_pipeline.eigenvalues
    for (start, stop), warmup in zip(s.segments, d.warmups_s, strict=True):
        for k, sensor in enumerate(SENSORS):
            # The level test's statistic exactly as level_flags forms it, kept as a value.
            x = d.judged[start:stop, k]
            first = max(n, int(round(warmup[k] * fs)))
            if len(x) <= first:
                continue
            c = np.concatenate([[0.0], np.cumsum(retimed(x, fs, lam[k], min(lam[k], LEVEL_EIGENVALUE)))])
            level = np.abs((c[first:] - c[first - n : len(x) + 1 - n]) / n)  # samples first-1 .. len(x)-1
            index = np.arange(start + first - 1, stop)
            level[excluded[index]] = np.nan
            for a in range(0, len(level) - block + 1, block):
                piece = level[a : a + block]
                if np.isnan(piece).all():
                    continue
                i = int(np.nanargmax(piece))
                out["blocks"][sensor].append((float(e[index[a + i], k]), float(piece[i])))
            if k == 0:
                out["judged_s"] += len(level) / fs
    return out


def least_line(e: np.ndarray, level: np.ndarray) -> tuple[float, float]:
    """The line a + b e [m/s^2] with a, b >= 0 above every point whose mean over the points
    is least: the layouts' way of fitting a limit to healthy data."""
    res = scipy.optimize.linprog(
        c=[1.0, float(e.mean())],
        A_ub=-np.column_stack([np.ones_like(e), e]),
        b_ub=-level,
        bounds=[(0, None), (0, None)],
        method="highs",
    )
    return float(res.x[0]), float(res.x[1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--drives", type=int, default=60)
    args = parser.parse_args()
    todo = jobs(args.drives)
    with ProcessPoolExecutor(args.workers) as pool:
        runs = list(pool.map(one, todo))
    hours = sum(r["judged_s"] for r in runs) / 3600
    here = str(Path(__file__).resolve().parent)
    commit = subprocess.run(
        ["git", "-C", here, "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    command = f"python benchmarks/level_excitation.py --workers {args.workers} --drives {args.drives}"
    doc: dict[str, Any] = {"command": command, "commit": commit, "drives": len(runs), "judged_hours": hours}
    lines = [
        "# The level test's healthy statistic against the excitation",
        "",
        f"`{command}`, commit {commit}: {len(runs)} healthy calibration drives of {DRIVE_S:g} s "
        f"({hours:.2f} h judged per sensor; seeds {todo[0]['seed']}-{todo[-1]['seed']}, three in four with every "
        "real-car effect). Per 0.5 s block the largest |level| (the retimed 0.5 s mean of the judged residual) "
        "and the excitation e (the rms of the high-passed acceleration over the last 5 s) at that sample.",
        "",
        "| sensor | excitation quintile [m/s^2] | blocks | healthy peak [m/s^2] | p99 [m/s^2] |",
        "|---|---|---|---|---|",
    ]
    figure = {}
    for sensor in SENSORS:
        pts = np.array([p for r in runs for p in r["blocks"][sensor]])
        e, level = pts[:, 0], pts[:, 1]
        edges = np.quantile(e, np.linspace(0, 1, QUINTILES + 1))
        rows = []
        for q in range(QUINTILES):
            inside = (e >= edges[q]) & ((e < edges[q + 1]) if q < QUINTILES - 1 else (e <= edges[q + 1]))
            rows.append({
                "excitation": [float(edges[q]), float(edges[q + 1])],
                "blocks": int(inside.sum()),
                "peak": float(level[inside].max()),
                "p99": float(np.quantile(level[inside], 0.99)),
            })  # fmt: skip
            r = rows[-1]
            lines.append(
                f"| {sensor} | {r['excitation'][0]:.3g}-{r['excitation'][1]:.3g} | {r['blocks']} | "
                f"{r['peak']:.3f} | {r['p99']:.3f} |"
            )
        a, b = least_line(e, level)
        line = a + b * e
        rho = float(np.corrcoef(np.argsort(np.argsort(e)), np.argsort(np.argsort(level)))[0, 1])
        doc[sensor] = {
            "quintiles": rows,
            "spearman": rho,
            "least_line": {"a": a, "b": b},
            "share_line_below_0.2": float(np.mean(line < 0.2)),
            "share_line_below_fixed": float(np.mean(line < LEVEL_LIMIT)),
            "healthy_peak": float(level.max()),
        }
        figure[sensor] = (e, level, a, b)
    lines += [
        "",
        "| sensor | Spearman rank correlation | least line a + b e | its share of time below 0.2 / 0.3 m/s^2 |",
        "|---|---|---|---|",
    ]
    for sensor in SENSORS:
        f = doc[sensor]
        lines.append(
            f"| {sensor} | {f['spearman']:.2f} | {f['least_line']['a']:.3f} + {f['least_line']['b']:.4f} e | "
            f"{100 * f['share_line_below_0.2']:.0f} % / {100 * f['share_line_below_fixed']:.0f} % |"
        )
    lines += [
        "",
        "The least line has no margin: a limit built from it needs one (the layouts' is measured by leaving each "
        "road out), and held-out drives to show its false alarms. This file measures only whether the statistic "
        "follows the excitation.",
    ]
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "level_excitation.json").write_text(json.dumps(doc, indent=2) + "\n")
    (RESULTS / "level_excitation.md").write_text("\n".join(lines) + "\n")
    _figure(figure, RESULTS / "level_excitation.png")
    print("\n".join(lines))


def _figure(figure: dict[str, tuple[np.ndarray, np.ndarray, float, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for ax, (sensor, (e, level, a, b)) in zip(axes, figure.items(), strict=True):
        ax.scatter(e, level, s=2, alpha=0.3, color="tab:blue", label="healthy 0.5 s blocks")
        grid = np.linspace(0, e.max(), 50)
        ax.plot(grid, a + b * grid, color="tab:orange", label=f"least line {a:.3f} + {b:.4f} e")
        ax.axhline(LEVEL_LIMIT, color="tab:red", linestyle="--", label=f"fixed limit {LEVEL_LIMIT:g}")
        ax.set_xlabel("excitation e (rms of high-passed acceleration, last 5 s) [m/s^2]")
        ax.set_ylabel("|level| [m/s^2]")
        ax.set_title(f"{sensor} sensor")
        ax.legend(loc="upper left", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
