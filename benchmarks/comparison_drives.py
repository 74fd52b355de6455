"""The drives of the methods' comparison (issue 30): calibration, held-out, fault and
robustness sets, simulated once into a cache of ``.npz`` arrays (no pickles).

Every set is disjoint from the others and from training (training seeds are 100+,
20000+ and 30000+; these are 50000+ to 80000+), and the calibration and held-out sets
use other speeds, loads and seeds. Each drive is 60 s at 500 Hz of one training vehicle
with the default sensor models and a ride-height channel (0.2 mm white noise).

    python benchmarks/comparison_drives.py --cache /tmp/suspscan-comparison [--workers 2]
"""

from __future__ import annotations

import argparse
import itertools
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from suspscan.config.vehicle import load_vehicle
from suspscan.evaluation.training import TRAINING_VEHICLES
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road

RATE_HZ = 500.0
DURATION_S = 60.0
DEFLECTION_NOISE_M = 2e-4
CONTROLLERS = ("passive", "skyhook", "groundhook", "random")
CALIBRATION_ROADS = ("iso:A@100", "iso:B@80", "iso:B@110", "iso:C@60", "iso:C@90", "iso:D@50", "iso:E@25", "bumps@30")
HELDOUT_ROADS = ("iso:A@90", "iso:B@70", "iso:B@120", "iso:C@50", "iso:C@100", "iso:D@40", "iso:D@60", "iso:E@20",
                 "bumps@20")  # fmt: skip
FAULT_ROADS = ("iso:B@90", "iso:C@70", "iso:D@45")
ROBUSTNESS = {
    "nominal": {},
    "sprung mass -20 %": {"sprung_mass_scale": 0.8},
    "sprung mass +20 %": {"sprung_mass_scale": 1.2},
    "digressive damper, 5 ms hysteresis": {"damper": "digressive", "damper_relaxation_s": 0.005},
    "asymmetric damper": {"damper": "asymmetric"},
    "actuator 5 Hz": {"actuator_bandwidth_hz": 5.0},
    "actuator 50 Hz": {"actuator_bandwidth_hz": 50.0},
    "tyre stiffness -15 %": {"tire_stiffness_scale": 0.85},
    "tyre stiffness +15 %": {"tire_stiffness_scale": 1.15},
}
"""The plant against the config: each variant changes the simulated plant only; the
config, and so every method's design, keeps the nominal values."""


@dataclass(frozen=True)
class Drive:
    """One simulated drive: its set, the plant's settings and its seed."""

    set: str
    vehicle: str
    road: str
    controller: str
    seed: int
    sprung_mass_scale: float = 1.0
    damper: str = "linear"
    damper_relaxation_s: float = 0.0
    actuator_bandwidth_hz: float = 30.0
    tire_stiffness_scale: float = 1.0
    variant: str = "nominal"

    @property
    def name(self) -> str:
        return f"{self.set}-{self.seed}"


def _healthy(
    set_name: str, roads: tuple[str, ...], loads: tuple[float, ...], hours: float, first_seed: int
) -> list[Drive]:
    n = int(round(hours * 3600 / DURATION_S))
    grid = itertools.cycle(itertools.product(TRAINING_VEHICLES, roads, loads, CONTROLLERS))
    return [
        Drive(set_name, v, r, c, first_seed + i, sprung_mass_scale=m)
        for i, (v, r, m, c) in zip(range(n), grid, strict=False)
    ]


def drives(
    calibration_h: float = 10.0, heldout_h: float = 20.0, fault_seeds: int = 20, robust_h: float = 1.0
) -> list[Drive]:
    """Every drive of the comparison, in the order they are simulated."""
    out = _healthy("calibration", CALIBRATION_ROADS, (0.85, 1.0, 1.15), calibration_h, 50000)
    out += _healthy("heldout", HELDOUT_ROADS, (0.9, 1.1), heldout_h, 60000)
    grid = itertools.cycle(itertools.product(TRAINING_VEHICLES, FAULT_ROADS, CONTROLLERS))
    out += [Drive("faults", v, r, c, 70000 + i) for i, (v, r, c) in zip(range(fault_seeds), grid, strict=False)]
    seed = 80000
    for variant, settings in ROBUSTNESS.items():
        if variant == "nominal":
            continue
        for d in _healthy("robust", HELDOUT_ROADS, (1.0,), robust_h, seed)[: int(robust_h * 60)]:
            out.append(replace(d, **settings, variant=variant))
        grid = itertools.cycle(itertools.product(TRAINING_VEHICLES, FAULT_ROADS, CONTROLLERS))
        base = seed + 5000
        for i, (v, r, c) in zip(range(fault_seeds), grid, strict=False):
            out.append(Drive("robust-faults", v, r, c, base + i, variant=variant, **settings))
        seed += 10000
    return out


def simulate_drive(d: Drive) -> dict[str, np.ndarray]:
    """The drive's measured a_s, a_u [m/s^2] and ride height [m] at 500 Hz."""
    sim = simulate(
        load_vehicle(d.vehicle),
        parse_road(d.road),
        DURATION_S,
        RATE_HZ,
        d.controller,
        damper=d.damper,
        actuator_bandwidth_hz=d.actuator_bandwidth_hz,
        sprung_mass_scale=d.sprung_mass_scale,
        tire_stiffness_scale=d.tire_stiffness_scale,
        damper_relaxation_s=d.damper_relaxation_s,
        seed=d.seed,
    )
    noise = DEFLECTION_NOISE_M * np.random.default_rng([d.seed, 7]).standard_normal(len(sim.time_s))
    return {"sprung": sim.measured[:, 0], "unsprung": sim.measured[:, 1], "deflection": sim.state[:, 0] + noise}


def load(cache: Path, d: Drive) -> dict[str, np.ndarray]:
    """A drive from the cache, simulated (and cached) when it is not there."""
    path = cache / f"{d.name}.npz"
    if path.exists():
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k].astype(float) for k in z.files}
    arrays = simulate_drive(d)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **{k: v.astype(np.float32) for k, v in arrays.items()})
    tmp.replace(path)
    return arrays


def _fill(args: tuple[Path, Drive]) -> str:
    load(*args)
    return args[1].name


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, required=True)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    todo = [d for d in drives() if not (args.cache / f"{d.name}.npz").exists()]
    t0 = time.time()
    with ProcessPoolExecutor(args.workers) as pool:
        for i, _ in enumerate(pool.map(_fill, [(args.cache, d) for d in todo], chunksize=4)):
            if i % 50 == 0:
                print(f"{i}/{len(todo)} drives, {time.time() - t0:.0f} s", flush=True)
    print(f"{len(todo)} drives simulated in {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
