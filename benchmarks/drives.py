"""What the verdict's calibration and held-out benchmarks draw their simulated drives from:
the roads, rates and damper controllers, the built-in rigs, and one drive's draw.

    from drives import CONTROLLERS, RATES, ROADS, drawn_drive, rigs
"""

from __future__ import annotations

from typing import Any

import numpy as np

from suspscan.config.vehicle import builtin_vehicles, load_vehicle
from suspscan.errors import SuspscanError

ROADS = ("iso:A", "iso:B", "iso:C", "iso:D", "iso:E", "bumps")
RATES = (100.0, 500.0, 1000.0)
CONTROLLERS = ("passive", "skyhook", "groundhook", "random")
BUMPS_MAX_KMH = 60
"""Bumps are driven at this speed at most. [km/h]"""


def rigs() -> list[str]:
    """The built-in vehicles of one corner (the cars' configs are not rigs)."""
    out = []
    for name in builtin_vehicles():
        try:
            load_vehicle(name)
        except SuspscanError:  # a car config
            continue
        out.append(name)
    return out


def drawn_drive(
    rng: np.random.Generator, road: str, kmh: float, rate: float, vehicles: list[str], manoeuvres: str
) -> dict[str, Any]:
    """One drive of ``road`` at ``kmh`` sampled at ``rate``: its manoeuvres (half the
    drives), vehicle and controller drawn from ``rng``, in that order."""
    spec = f"{road}@{min(kmh, BUMPS_MAX_KMH) if road == 'bumps' else kmh}" + (manoeuvres if rng.random() < 0.5 else "")
    return {
        "vehicle": vehicles[rng.integers(len(vehicles))],
        "road": spec,
        "rate": rate,
        "controller": CONTROLLERS[rng.integers(len(CONTROLLERS))],
    }
