"""A whole car: front and rear axles, body geometry and four corners (config format 2).

A format 2 config holds the quarter-car parameters of each axle (Table I style, per
corner: the sprung mass one corner carries), the body geometry the full-car simulator
and the rigid-body check need, and per corner (FL, FR, RL, RR) which sensors it has and
where their channels are. Each corner becomes a one-corner :class:`~suspscan.config.vehicle.Vehicle`
of its axle, so that its observer, residuals and checks are the paper's. A format 1
config loads as a car of one corner named ``rig``, with the sensors its ``[sensors]
fitted`` list names (default both). A corner may carry any set of its sensors (both
accelerometers, one, a ride-height sensor), or none.

Axes follow ISO 8855: x forward, y left, z up, from the centre of mass; pitch is
positive nose down and roll positive left side up, so the vertical displacement of a
body point (x, y) is z - x theta + y phi for small angles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.config.schema import Key, config_text, parse_toml, typed
from suspscan.config.vehicle import SCHEMA, Vehicle, fitted_sensors, vehicle_from_data
from suspscan.datatypes import SENSORS, Finding
from suspscan.errors import ConfigError, did_you_mean

CORNERS = ("FL", "FR", "RL", "RR")
FRONT = ("FL", "FR")
LEFT = ("FL", "RL")
COM_TOLERANCE_M = 0.02
"""A stated centre of mass may differ from the one the corner masses give by this. [m]"""

BODY_SCHEMA: dict[str, Key] = {
    "wheelbase": Key("number", True, "m", "front to rear axle"),
    "track_front": Key("number", True, "m", "left to right wheel centre, front axle"),
    "track_rear": Key("number", True, "m", "left to right wheel centre, rear axle"),
    "pitch_inertia": Key("number", True, "kg m^2", "I_y of the sprung mass about its centre of mass"),
    "roll_inertia": Key("number", True, "kg m^2", "I_x of the sprung mass about its centre of mass"),
    "cg_height": Key("number", True, "m", "centre of mass above the roll and pitch axes (load transfer arm)"),
    "center_of_mass_to_front": Key("number", False, "m", "stated; checked against the corner sprung masses"),
}
CORNER_KEYS = {"sensors", "position"}
"""Keys of a [corners.XX] table besides overrides of [quarter_car], [sensors] and [channels] keys."""


@dataclass(frozen=True)
class Corner:
    """One corner of a car.

    ``vehicle`` is its quarter car (its axle's parameters, its sensors' ranges and
    channels); ``sensors`` the sensors it carries (of :data:`~suspscan.datatypes.OUTPUTS`,
    possibly none); ``x``, ``y`` where its body
    sensor sits, from the centre of mass [m]; ``wheel_x``, ``wheel_y`` its wheel station [m].
    """

    name: str
    vehicle: Vehicle
    sensors: tuple[str, ...]
    x: float
    y: float
    wheel_x: float
    wheel_y: float


@dataclass(frozen=True)
class Car:
    """A car of one to four corners and, for four, its body geometry [m, kg m^2]."""

    name: str
    corners: dict[str, Corner]
    wheelbase: float = 0.0
    track_front: float = 0.0
    track_rear: float = 0.0
    pitch_inertia: float = 0.0
    roll_inertia: float = 0.0
    cg_height: float = 0.0
    description: str = ""
    source: str = ""
    path: str | None = None

    @property
    def sprung_mass(self) -> float:
        """The body's mass: the corners' sprung masses together. [kg]"""
        return sum(c.vehicle.sprung_mass for c in self.corners.values())

    @property
    def com_to_front(self) -> float:
        """Centre of mass behind the front axle, from the corner masses. [m]"""
        rear = sum(self.corners[c].vehicle.sprung_mass for c in ("RL", "RR") if c in self.corners)
        return self.wheelbase * rear / self.sprung_mass

    def corner(self, name: str) -> Corner:
        """The corner ``name`` (FL, FR, RL, RR, or rig), with a clear error otherwise."""
        key = name.upper() if name.upper() in CORNERS else name
        if key not in self.corners:
            raise ConfigError(
                f"{self.path}: no corner {name!r}{did_you_mean(name, tuple(self.corners))}; "
                f"corners are {', '.join(self.corners)}"
            )
        return self.corners[key]

    def natural_frequencies_hz(self) -> dict[str, float]:
        """Undamped bounce, pitch and roll frequencies of the body on its suspension
        springs in series with the tires (wheels held), as a ride engineer checks them. [Hz]"""
        k = {n: _series(c.vehicle.spring_stiffness, c.vehicle.tire_stiffness) for n, c in self.corners.items()}
        x = {n: c.wheel_x for n, c in self.corners.items()}
        y = {n: c.wheel_y for n, c in self.corners.items()}
        bounce = math.sqrt(sum(k.values()) / self.sprung_mass) / (2 * math.pi)
        pitch = math.sqrt(sum(k[n] * x[n] ** 2 for n in k) / self.pitch_inertia) / (2 * math.pi)
        roll = math.sqrt(sum(k[n] * y[n] ** 2 for n in k) / self.roll_inertia) / (2 * math.pi)
        return {"bounce": bounce, "pitch": pitch, "roll": roll}

    def body_geometry(self) -> np.ndarray:
        """Rows [1, -x, y] of the body sensors: their vertical accelerations are this
        times [heave, pitch, roll] accelerations of a rigid body. [-, m, m]"""
        rows = [[1.0, -c.x, c.y] for c in self.corners.values() if "sprung" in c.sensors]
        return np.array(rows)


def _series(a: float, b: float) -> float:
    return a * b / (a + b)


def load_car(spec: str | Path) -> Car:
    """Load a car by built-in name or path: format 2 as its corners, format 1 as the
    one corner ``rig``."""
    text, origin = config_text(spec)
    data = parse_toml(text, origin)
    if data.get("format") != 2:
        return rig_car(vehicle_from_data(data, origin))
    return car_from_data(data, origin)


def rig_car(vehicle: Vehicle) -> Car:
    """A one-corner vehicle as the car of its one corner, ``rig``, with its fitted sensors."""
    rig = Corner("rig", vehicle, vehicle.fitted, 0.0, 0.0, 0.0, 0.0)
    return Car(vehicle.name, {"rig": rig}, description=vehicle.description, source=vehicle.source, path=vehicle.path)


def car_from_data(data: dict[str, Any], origin: str) -> Car:
    """A validated :class:`Car` from the tables of a format 2 config."""
    known = {"format", "name", "description", "source", "axles", "body", "sensors", "observer", "channels", "corners"}
    for key in data:
        if key not in known:
            raise ConfigError(f"{origin}: unknown top-level key or section {key!r}{did_you_mean(key, tuple(known))}")
    for section in ("axles", "body", "sensors", "corners"):
        if not isinstance(data.get(section), dict):
            raise ConfigError(f"{origin}: missing section [{section}]; see the four-corner config in the README")
    axles = data["axles"]
    for axle in axles:
        if axle not in ("front", "rear"):
            raise ConfigError(f"{origin}: unknown axle [axles.{axle}]; axles are front and rear")
    body = _body(data["body"], origin)
    corners_data = data["corners"]
    for name in corners_data:
        if name not in CORNERS:
            raise ConfigError(
                f"{origin}: unknown corner [corners.{name}]{did_you_mean(name, CORNERS)}; corners are FL, FR, RL, RR"
            )
    if not corners_data:
        raise ConfigError(f"{origin}: [corners] names no corner; give [corners.FL] and the others")
    patterns = dict(data.get("channels", {}))
    corner_names = patterns.pop("corner_names", {c: c.lower() for c in CORNERS})
    if not isinstance(corner_names, dict) or set(corner_names) - set(CORNERS):
        raise ConfigError(f'{origin}: channels.corner_names: expected a table like {{FL = "fl", FR = "fr", ...}}')
    corners = {
        name: _corner_vehicle(name, dict(corners_data[name]), data, corner_names, patterns, origin)
        for name in CORNERS
        if name in corners_data
    }
    masses = {name: vehicle.sprung_mass for name, (vehicle, _, _) in corners.items()}
    front = sum(masses[c] for c in FRONT if c in masses)
    total = sum(masses.values())
    a = body["wheelbase"] * (total - front) / total
    stated = body.get("center_of_mass_to_front")
    if stated is not None and abs(stated - a) > COM_TOLERANCE_M:
        raise ConfigError(
            f"{origin}: body.center_of_mass_to_front: {stated:g} m, but the corner sprung masses put it at "
            f"{a:.3f} m ({front:g} kg front of {total:g} kg); correct one or the other"
        )
    # The centre of mass sideways, from the corner masses too: left-right unequal
    # masses put it off the centre line. [m]
    half_track = {
        n: (1 if n in LEFT else -1) * body["track_front" if n in FRONT else "track_rear"] / 2 for n in corners
    }
    lateral = sum(masses[n] * half_track[n] for n in corners) / total
    out = {}
    for name, (vehicle, sensors, position) in corners.items():
        wheel_x = a if name in FRONT else a - body["wheelbase"]
        wheel_y = half_track[name] - lateral
        x, y = wheel_x, wheel_y
        if position is not None:
            if not (
                isinstance(position, list) and len(position) == 2 and all(isinstance(v, (int, float)) for v in position)
            ):
                raise ConfigError(f"{origin}: corners.{name}.position: expected [x, y] in m from the centre of mass")
            x, y = float(position[0]), float(position[1])
        out[name] = Corner(name, vehicle, sensors, x, y, wheel_x, wheel_y)
    name = data.get("name")
    if not isinstance(name, str):
        raise ConfigError(f"{origin}: missing key name (short identifier, used in reports)")
    return Car(
        name,
        out,
        body["wheelbase"],
        body["track_front"],
        body["track_rear"],
        body["pitch_inertia"],
        body["roll_inertia"],
        body["cg_height"],
        str(data.get("description", "")),
        str(data.get("source", "")),
        origin,
    )


def _corner_vehicle(
    name: str,
    table: dict[str, Any],
    data: dict[str, Any],
    corner_names: dict[str, str],
    patterns: dict[str, str],
    origin: str,
) -> tuple[Vehicle, tuple[str, ...], Any]:
    """One corner of a format 2 config: its quarter car (its axle's parameters with the
    corner's overrides, its channels from the patterns), its sensors and stated position."""
    axles = data["axles"]
    axle = "front" if name in FRONT else "rear"
    if axle not in axles:
        raise ConfigError(f"{origin}: corner {name} needs [axles.{axle}]")
    # A corner's sensors: its own list, else the [sensors] fitted of every corner.
    default = data["sensors"].get("fitted", list(SENSORS))
    sensors = fitted_sensors(table.pop("sensors", default), f"{origin}: corners.{name}.sensors")
    position = table.pop("position", None)
    sections: dict[str, dict[str, Any]] = {
        "quarter_car": dict(axles[axle]),
        "sensors": dict(data["sensors"]),
        "observer": dict(data.get("observer", {})),
        "channels": {k: v.replace("{corner}", str(corner_names.get(name, name.lower()))) for k, v in patterns.items()},
    }
    for key, value in table.items():
        section = next((s for s in ("quarter_car", "sensors", "channels") if key in SCHEMA[s]), None)
        if section is None:
            choices = tuple(CORNER_KEYS) + tuple(k for s in ("quarter_car", "sensors", "channels") for k in SCHEMA[s])
            raise ConfigError(f"{origin}: unknown key corners.{name}.{key}{did_you_mean(key, choices)}")
        sections[section][key] = (
            value.replace("{corner}", corner_names.get(name, name.lower())) if isinstance(value, str) else value
        )
    sections["sensors"]["fitted"] = list(sensors)  # the corner's own vehicle carries what the corner does
    for key in ("damper_command", "damper_command_column"):
        if key in sections["channels"]:
            # The gain test's equation (1) is the quarter car's; a rigid body's pitch, roll
            # and anti-roll bars add forces it leaves out, and no car drive calibrates it.
            raise ConfigError(
                f"{origin}: corners.{name}: channels.{key}: the damper-command gain test is for one-corner "
                "(format 1) configs only; remove the key from this car config"
            )
    one = {"format": 1, "name": f"{data.get('name', '')}_{name.lower()}", **{k: v for k, v in sections.items() if v}}
    vehicle = vehicle_from_data(one, f"{origin} [corners.{name}]")
    return vehicle, sensors, position


def _body(table: dict[str, Any], origin: str) -> dict[str, float]:
    out = {}
    for key in table:
        if key not in BODY_SCHEMA:
            raise ConfigError(f"{origin}: unknown key body.{key}{did_you_mean(key, tuple(BODY_SCHEMA))}")
    for key, spec in BODY_SCHEMA.items():
        if key not in table:
            if spec.required:
                raise ConfigError(f"{origin}: missing key body.{key} ({spec.doc}, [{spec.unit}])")
            continue
        value = typed(table[key], spec, origin, "body", key)
        if value <= 0:
            raise ConfigError(f"{origin}: body.{key}: expected a positive value in [{spec.unit}], found {value:g}")
        out[key] = value
    return out


def body_findings(car: Car) -> list[Finding]:
    """Plausibility of a four-corner body: ride frequencies, mass distribution, inertia."""
    if len(car.corners) < 4:
        return []
    out = []
    f = car.natural_frequencies_hz()
    for mode, (lo, hi) in {"bounce": (0.8, 2.0), "pitch": (0.8, 2.5), "roll": (0.8, 3.5)}.items():
        if not lo <= f[mode] <= hi:
            out.append(
                Finding(
                    "warning",
                    f"{mode}_frequency",
                    f"{mode} frequency {f[mode]:.2f} Hz lies outside {lo}-{hi} Hz, usual for a passenger car",
                    "body",
                )
            )
    share = 1 - car.com_to_front / car.wheelbase
    if not 0.35 <= share <= 0.65:
        out.append(Finding("warning", "mass_distribution", f"{share:.0%} of the sprung mass on the front axle", "body"))
    # A rigid box of the car's wheelbase and track has k = I / (m L^2) near 1/12 to 1/3.
    k_pitch = car.pitch_inertia / (car.sprung_mass * car.wheelbase**2)
    if not 0.05 <= k_pitch <= 0.5:
        out.append(
            Finding(
                "warning",
                "pitch_inertia",
                f"pitch inertia is {k_pitch:.2f} m L^2; a car body lies near 0.1-0.3 (check the unit: kg m^2)",
                "body",
            )
        )
    return out
