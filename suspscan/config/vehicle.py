"""Vehicle and rig parameter sets (Table I style), loaded from TOML.

A config names one suspension corner: the quarter-car parameters of Table I, the
accelerometer ranges, the observer settings of Section III-A and, optionally, the log
channels that carry the two accelerations. The format is documented in the README and
in :data:`SCHEMA`; the built-in configs live in ``suspscan/config/vehicles/``, one file each.

Loading raises :class:`~suspscan.errors.ConfigError` for anything that makes the file
unusable (syntax, missing or unknown keys, wrong types, values that look like a unit
mistake). :func:`plausibility_findings` returns warnings for values that load but look
odd for a road vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.config.schema import BUILTIN_FOLDER, Key, builtin_names, config_text, parse_toml, typed
from suspscan.datatypes import OUTPUTS, SENSORS, Finding
from suspscan.errors import ConfigError, did_you_mean
from suspscan.selectors import SelectorError, parse_selector

STANDARD_GRAVITY = 9.80665  # [m/s^2]
GRAVITY_READINGS = ("auto", "+g", "-g", "none")
"""What a vertical accelerometer channel reads at rest, as a config states it."""
FORMAT_VERSION = 1

DAMPER_MAPS = ("linear", "asymmetric", "digressive")
"""Damper force maps: linear F = c v; asymmetric halves the damping in compression;
digressive divides it by 1 + |v| / 0.3 m/s. Every map is clipped to the config's
total damping bounds."""
DIGRESSIVE_VELOCITY = 0.3
"""Relative velocity at which the digressive map halves the damping. [m/s]"""
COMMAND_UNITS = ("N s/m", "A")
"""Units of a damper command channel: the control damping c_u itself, or a valve
current, mapped linearly onto c_u by ``damper.command_range``."""


# The whole config format in one table: section -> key -> Key. "" is the top level.
SCHEMA: dict[str, dict[str, Key]] = {
    "": {
        "format": Key("number", True, "-", "config format version, 1"),
        "name": Key("string", True, "-", "short identifier, used in reports"),
        "description": Key("string", False, "-", "one line for people"),
        "source": Key("string", False, "-", "where the numbers come from"),
    },
    "quarter_car": {
        "sprung_mass": Key("number", True, "kg", "m_s, body mass of one corner"),
        "unsprung_mass": Key("number", True, "kg", "m_u, wheel, hub and brake"),
        "spring_stiffness": Key("number", True, "N/m", "k_s, suspension spring"),
        "tire_stiffness": Key("number", True, "N/m", "k_t, tire vertical stiffness"),
        "nominal_damping": Key("number", True, "N s/m", "c_n, passive damping"),
        "control_damping": Key("pair", True, "N s/m", "[min, max] of the control input c_u"),
    },
    "sensors": {
        "sprung_range": Key("number", True, "m/s^2", "full-scale range of the body accelerometer"),
        "unsprung_range": Key("number", True, "m/s^2", "full-scale range of the wheel accelerometer"),
        "sprung_gravity": Key("string", False, "-", 'body channel at rest: "+g", "-g", "none" or "auto" (default)'),
        "unsprung_gravity": Key("string", False, "-", 'wheel channel at rest: "+g", "-g", "none" or "auto" (default)'),
        "sprung_noise_limit": Key("number", False, "m/s^2/sqrt(Hz)", "body noise density flagged; default 0.01"),
        "unsprung_noise_limit": Key("number", False, "m/s^2/sqrt(Hz)", "wheel noise density flagged; default 0.06"),
        "fitted": Key("sensors", False, "-", 'of "sprung", "unsprung", "deflection"; default the first two'),
        "deflection_range": Key("number", False, "m", "ride-height travel either side of static; default 0.1"),
    },
    "observer": {
        "eigenvalues": Key("pair", False, "1/s", "Lambda = diag(l1, l2), both < 0; default [-1, -0.35]"),
        "post_gain": Key("pair", False, "-", "diagonal of M; default [1, 1]"),
        "band_hz": Key("pair", False, "Hz", "band of the H-/Hinf index; default [0.2, 20]"),
        "deflection_eigenvalue": Key("number", False, "1/s", "eigenvalue of the ride-height residual, < 0; default -1"),
    },
    "channels": {
        "sprung": Key("string", False, "-", "ROS/MCAP selector of the body acceleration"),
        "unsprung": Key("string", False, "-", "ROS/MCAP selector of the wheel acceleration"),
        "sprung_column": Key("string", False, "-", "CSV column or MDF channel of the body acceleration"),
        "unsprung_column": Key("string", False, "-", "CSV column or MDF channel of the wheel acceleration"),
        "deflection": Key("string", False, "-", "ROS/MCAP selector of the ride height (suspension deflection)"),
        "deflection_column": Key("string", False, "-", "CSV column or MDF channel of the ride height"),
        "deflection_signal": Key("string", False, "-", "CAN signal MESSAGE.SIGNAL of the ride height"),
        "damper_command": Key("string", False, "-", "ROS/MCAP selector of the damper command (see [damper])"),
        "damper_command_column": Key("string", False, "-", "CSV column or MDF channel of the damper command"),
        "sprung_signal": Key("string", False, "-", "CAN signal MESSAGE.SIGNAL of the body acceleration"),
        "unsprung_signal": Key("string", False, "-", "CAN signal MESSAGE.SIGNAL of the wheel acceleration"),
        "dbc": Key("string", False, "-", "DBC file of the CAN signals, relative to this config"),
    },
    "damper": {
        "command_unit": Key("string", False, "-", 'unit of the damper command channel: "N s/m" (c_u, default) or "A"'),
        "command_range": Key(
            "pair", False, "unit", "command at the least and greatest c_u; default control_damping (N s/m only)"
        ),
        "map": Key("string", False, "-", 'force map: "linear" (default), "asymmetric" or "digressive"'),
        "bandwidth_hz": Key("number", False, "Hz", "actuator corner frequency from command to damping; default 30"),
    },
    "published_design": {
        "source": Key("string", False, "-", "where the printed observer comes from"),
        "L": Key("matrix", True, "-", "printed observer gain L, 4x2", (4, 2)),
        "V": Key("matrix", True, "-", "printed post filter V, 2x2", (2, 2)),
    },
}
REQUIRED_SECTIONS = ("quarter_car", "sensors")


@dataclass(frozen=True)
class Channels:
    """Default log channels of a vehicle; ``None`` where the config names none."""

    sprung: str | None = None
    unsprung: str | None = None
    sprung_column: str | None = None
    unsprung_column: str | None = None
    sprung_signal: str | None = None
    unsprung_signal: str | None = None
    deflection: str | None = None
    deflection_column: str | None = None
    deflection_signal: str | None = None
    damper_command: str | None = None
    damper_command_column: str | None = None
    dbc: str | None = None
    """The DBC's path, resolved against the config's folder when it is relative."""


@dataclass(frozen=True)
class DamperCommand:
    """How a log's damper command channel sets the damping (the ``[damper]`` section).

    ``unit`` is one of :data:`COMMAND_UNITS`; ``command_range`` the command at the least
    and at the greatest control damping c_u (a valve current may fall as the damping
    rises), in ``unit``, None for the control damping range itself; ``map`` the force
    map of :data:`DAMPER_MAPS`; ``bandwidth_hz`` the corner frequency of the first-order
    actuator lag from command to damping [Hz].
    """

    unit: str = "N s/m"
    command_range: tuple[float, float] | None = None
    map: str = "linear"
    bandwidth_hz: float = 30.0

    def control_damping(self, command: np.ndarray, control_range: tuple[float, float]) -> np.ndarray:
        """The control damping c_u a ``command`` (in ``unit``) asks for, linear between
        the ends of ``command_range`` and clipped to ``control_range`` [N s/m]."""
        lo, hi = control_range
        if self.command_range is None:
            return np.clip(np.asarray(command, dtype=float), lo, hi)
        a, b = self.command_range
        share = (np.asarray(command, dtype=float) - a) / (b - a)
        return np.clip(lo + share * (hi - lo), lo, hi)

    def command_of(self, control: np.ndarray, control_range: tuple[float, float]) -> np.ndarray:
        """The command in ``unit`` that asks for the control damping ``control`` [N s/m]:
        the inverse of :meth:`control_damping` within the range."""
        if self.command_range is None:
            return np.asarray(control, dtype=float)
        lo, hi = control_range
        a, b = self.command_range
        share = (np.asarray(control, dtype=float) - lo) / (hi - lo) if hi > lo else np.zeros_like(control)
        return a + share * (b - a)


@dataclass(frozen=True)
class PublishedDesign:
    """An observer printed in a publication, for comparison with the computed one."""

    L: np.ndarray
    V: np.ndarray
    source: str = ""


@dataclass(frozen=True)
class Vehicle:
    """One suspension corner: the quarter-car model of Table I and its sensors.

    Attributes
    ----------
    name : str
        Short identifier.
    sprung_mass, unsprung_mass : float
        m_s and m_u. [kg]
    spring_stiffness, tire_stiffness : float
        k_s and k_t. [N/m]
    nominal_damping : float
        c_n. [N s/m]
    control_damping : tuple[float, float]
        Range of the control input c_u. [N s/m]
    sprung_range, unsprung_range : float
        Accelerometer full-scale ranges, symmetric about zero. [m/s^2]
    sprung_gravity, unsprung_gravity : str
        What each channel reads at rest (:data:`GRAVITY_READINGS`): ``+g`` (axis up,
        gravity included), ``-g`` (axis down, gravity included), ``none``
        (gravity-free), or ``auto`` to decide from the log's first seconds.
    fitted : tuple[str, ...]
        The sensors this corner carries, of :data:`~suspscan.datatypes.OUTPUTS`: both
        accelerometers (the FIO + SVM judges them), or another set (an FIO of those
        outputs and the integrity checks; see :mod:`suspscan.diagnosis.layout`).
    deflection_range : float
        Travel of the ride-height sensor either side of its static reading. [m]
    deflection_eigenvalue : float
        Observer eigenvalue of the ride-height residual. [1/s]
    sprung_noise_limit, unsprung_noise_limit : float
        White-noise density above which the noise test flags a channel
        (:mod:`suspscan.diagnosis.detectors`). The defaults sit 8x and 5x above the simulated
        sensors' floors (0.02 and 0.2 m/s^2 at 500 Hz) and 3x and 2x below the noise the
        test is meant to find (0.032 on the body, 0.13 on the wheel). [m/s^2/sqrt(Hz)]
    eigenvalues : tuple[float, float]
        Observer eigenvalues Lambda. [1/s]
    post_gain : tuple[float, float]
        Diagonal of the post gain M. [-]
    band_hz : tuple[float, float]
        Band of the performance index (14)-(15). [Hz]
    """

    name: str
    sprung_mass: float
    unsprung_mass: float
    spring_stiffness: float
    tire_stiffness: float
    nominal_damping: float
    control_damping: tuple[float, float]
    sprung_range: float
    unsprung_range: float
    sprung_gravity: str = "auto"
    unsprung_gravity: str = "auto"
    fitted: tuple[str, ...] = SENSORS
    deflection_range: float = 0.1
    deflection_eigenvalue: float = -1.0
    sprung_noise_limit: float = 0.01
    unsprung_noise_limit: float = 0.06
    eigenvalues: tuple[float, float] = (-1.0, -0.35)
    post_gain: tuple[float, float] = (1.0, 1.0)
    band_hz: tuple[float, float] = (0.2, 20.0)
    channels: Channels = field(default_factory=Channels)
    damper: DamperCommand = field(default_factory=DamperCommand)
    published_design: PublishedDesign | None = None
    description: str = ""
    source: str = ""
    path: str | None = None  # file it was loaded from, or "builtin:<name>"

    @property
    def damping_min(self) -> float:
        """Least total damping c_n + min(c_u). [N s/m]"""
        return self.nominal_damping + self.control_damping[0]

    @property
    def damping_max(self) -> float:
        """Greatest total damping c_n + max(c_u). [N s/m]"""
        return self.nominal_damping + self.control_damping[1]

    @property
    def c0(self) -> float:
        """Midpoint of the total damping, c0 of (4). [N s/m]"""
        return 0.5 * (self.damping_min + self.damping_max)

    @property
    def c_d(self) -> float:
        """Half-range of the total damping, |c_d| of (4). [N s/m]"""
        return 0.5 * (self.damping_max - self.damping_min)

    def natural_frequencies_hz(self) -> tuple[float, float]:
        """Undamped body (bounce) and wheel-hop natural frequencies. [Hz]"""
        m = np.diag([self.sprung_mass, self.unsprung_mass])
        k = np.array(
            [
                [self.spring_stiffness, -self.spring_stiffness],
                [-self.spring_stiffness, self.spring_stiffness + self.tire_stiffness],
            ]
        )
        omega2 = np.sort(np.linalg.eigvals(np.linalg.solve(m, k)).real)
        body, wheel = np.sqrt(np.maximum(omega2, 0.0)) / (2 * math.pi)
        return float(body), float(wheel)

    @property
    def mass_ratio(self) -> float:
        """Sprung to unsprung mass ratio m_s / m_u. [-]"""
        return self.sprung_mass / self.unsprung_mass

    def parameters(self) -> list[tuple[str, str, float, str]]:
        """Table I style rows: (symbol, quantity, value, unit)."""
        return [
            ("m_s", "Sprung mass", self.sprung_mass, "kg"),
            ("m_u", "Unsprung mass", self.unsprung_mass, "kg"),
            ("k_s", "Spring coefficient", self.spring_stiffness, "N/m"),
            ("k_t", "Tire vertical stiffness", self.tire_stiffness, "N/m"),
            ("c_n", "Damper nominal damping coefficient", self.nominal_damping, "N s/m"),
            ("c_u,min", "Control input, least", self.control_damping[0], "N s/m"),
            ("c_u,max", "Control input, greatest", self.control_damping[1], "N s/m"),
            ("c0", "Damping midpoint (4)", self.c0, "N s/m"),
            ("c_d", "Damping half-range (4)", self.c_d, "N s/m"),
            ("range_s", "Sprung accelerometer range", self.sprung_range, "m/s^2"),
            ("range_u", "Unsprung accelerometer range", self.unsprung_range, "m/s^2"),
        ]


def builtin_vehicles(corners: int = 1) -> list[str]:
    """Names of the built-in configs, one TOML file each: the one-corner ones (format 1,
    what ``--vehicle`` takes for one corner), or with ``corners=4`` the whole cars (format 2)."""
    return builtin_names(2 if corners == 4 else 1)


def load_vehicle(spec: str | Path) -> Vehicle:
    """Load a one-corner vehicle by built-in name or by the path of a TOML file
    (format 1). A corner of a four-corner config is ``load_car(spec).corner(name).vehicle``.

    Parameters
    ----------
    spec : str or Path
        A built-in name such as ``"genesis_coupe"`` (see :func:`builtin_vehicles`),
        or the path of a config file.

    Raises
    ------
    ConfigError
        The name is unknown, the file cannot be read or parsed, or a value is invalid.
    """
    text, origin = config_text(spec)
    return parse_vehicle(text, origin=origin)


def parse_vehicle(text: str, origin: str = "<config>") -> Vehicle:
    """Parse and validate the TOML text of a vehicle config.

    ``origin`` names the file in error messages.
    """
    data = parse_toml(text, origin)
    if data.get("format") == 2:
        raise ConfigError(
            f"{origin}: a four-corner config (format 2); pick one corner with --corner "
            f"({', '.join(data.get('corners', {}))}), or use suspscan.config.car.load_car"
        )
    vehicle = vehicle_from_data(data, origin)
    if not vehicle.fitted:
        raise ConfigError(f'{origin}: sensors.fitted: a one-corner config needs a sensor, e.g. ["sprung"]')
    return vehicle


def vehicle_from_data(data: dict[str, Any], origin: str) -> Vehicle:
    """A validated :class:`Vehicle` from the tables of a format 1 config."""
    _check_keys(data, origin)
    values = {
        (section, key): typed(data[section][key] if section else data[key], SCHEMA[section][key], origin, section, key)
        for section, keys in SCHEMA.items()
        for key, spec in keys.items()
        if spec.kind != "sensors" and (key in data.get(section, {}) if section else key in data)
    }
    if values[("", "format")] != FORMAT_VERSION:
        raise ConfigError(
            f"{origin}: format: expected {FORMAT_VERSION}, found {values[('', 'format')]!r}; "
            "this suspscan reads config format 1 (one corner) and 2 (a car of four corners)"
        )

    def get(section: str, key: str, default: Any = None) -> Any:
        return values.get((section, key), default)

    published = None
    if "published_design" in data:
        published = PublishedDesign(
            L=np.array(get("published_design", "L")),
            V=np.array(get("published_design", "V")),
            source=get("published_design", "source", ""),
        )
    vehicle = Vehicle(
        name=get("", "name"),
        description=get("", "description", ""),
        source=get("", "source", ""),
        sprung_mass=get("quarter_car", "sprung_mass"),
        unsprung_mass=get("quarter_car", "unsprung_mass"),
        spring_stiffness=get("quarter_car", "spring_stiffness"),
        tire_stiffness=get("quarter_car", "tire_stiffness"),
        nominal_damping=get("quarter_car", "nominal_damping"),
        control_damping=get("quarter_car", "control_damping"),
        sprung_range=get("sensors", "sprung_range"),
        unsprung_range=get("sensors", "unsprung_range"),
        sprung_gravity=get("sensors", "sprung_gravity", "auto"),
        unsprung_gravity=get("sensors", "unsprung_gravity", "auto"),
        fitted=fitted_sensors(data.get("sensors", {}).get("fitted", list(SENSORS)), f"{origin}: sensors.fitted"),
        deflection_range=get("sensors", "deflection_range", 0.1),
        deflection_eigenvalue=get("observer", "deflection_eigenvalue", -1.0),
        sprung_noise_limit=get("sensors", "sprung_noise_limit", 0.01),
        unsprung_noise_limit=get("sensors", "unsprung_noise_limit", 0.06),
        eigenvalues=get("observer", "eigenvalues", (-1.0, -0.35)),
        post_gain=get("observer", "post_gain", (1.0, 1.0)),
        band_hz=get("observer", "band_hz", (0.2, 20.0)),
        channels=Channels(
            **{k: get("channels", k) for k in SCHEMA["channels"]} | {"dbc": _dbc_path(get("channels", "dbc"), origin)}
        ),
        damper=DamperCommand(
            unit=get("damper", "command_unit", "N s/m"),
            command_range=get("damper", "command_range"),
            map=get("damper", "map", "linear"),
            bandwidth_hz=get("damper", "bandwidth_hz", 30.0),
        ),
        published_design=published,
        path=origin,
    )
    _check_values(vehicle, origin)
    return vehicle


def fitted_sensors(value: Any, where: str) -> tuple[str, ...]:
    """A config's list of fitted sensors, in the order of :data:`~suspscan.datatypes.OUTPUTS`;
    empty for a car's corner without sensors (a one-corner config refuses that)."""
    if not isinstance(value, list) or set(value) - set(OUTPUTS) or len(set(value)) != len(value):
        raise ConfigError(f'{where}: expected a list of "sprung", "unsprung" and "deflection", found {value!r}')
    return tuple(s for s in OUTPUTS if s in value)


def _dbc_path(dbc: str | None, origin: str) -> str | None:
    """A config's DBC path, relative to the config's folder (a built-in's: the package's)."""
    if dbc is None or Path(dbc).is_absolute():
        return dbc
    if origin.startswith("builtin:"):
        return str(Path(str(BUILTIN_FOLDER)) / dbc)
    return str(Path(origin).parent / dbc)


def _check_keys(data: dict[str, Any], origin: str) -> None:
    sections = [s for s in SCHEMA if s]
    for key, value in data.items():
        if isinstance(value, dict):
            if key not in SCHEMA or not key:
                raise ConfigError(
                    f"{origin}: unknown section [{key}]{did_you_mean(key, sections)}; "
                    f"sections are {', '.join(f'[{s}]' for s in sections)}"
                )
            for sub in value:
                if sub not in SCHEMA[key]:
                    raise ConfigError(
                        f"{origin}: unknown key {key}.{sub}{did_you_mean(sub, tuple(SCHEMA[key]))}; "
                        f"keys of [{key}] are {', '.join(SCHEMA[key])}"
                    )
        elif key not in SCHEMA[""]:
            raise ConfigError(
                f"{origin}: unknown top-level key {key!r}{did_you_mean(key, tuple(SCHEMA['']))}; "
                f"top-level keys are {', '.join(SCHEMA[''])}"
            )
    for section in REQUIRED_SECTIONS:
        if section not in data:
            raise ConfigError(f"{origin}: missing section [{section}]; see the config format in the README")
    for section, keys in SCHEMA.items():
        table = data if not section else data.get(section)
        if table is None:
            continue
        for key, spec in keys.items():
            if spec.required and key not in table:
                where = f"{section}.{key}" if section else key
                raise ConfigError(f"{origin}: missing key {where} ({spec.doc}, [{spec.unit}])")


def _check_values(v: Vehicle, origin: str) -> None:
    """Refuse values no quarter car can have, and the usual unit mistakes."""

    def fail(where: str, message: str) -> None:
        raise ConfigError(f"{origin}: {where}: {message}")

    selectors = [f"{o}{suffix}" for o in OUTPUTS for suffix in ("", "_column", "_signal")]
    for key in (*selectors, "damper_command", "damper_command_column"):
        text = getattr(v.channels, key)
        if text:
            try:
                parse_selector(text)
            except SelectorError as err:
                fail(f"channels.{key}", str(err))
    _check_damper(v, fail)

    for key in ("sprung_gravity", "unsprung_gravity"):
        if getattr(v, key) not in GRAVITY_READINGS:
            fail(f"sensors.{key}", f"expected one of {', '.join(GRAVITY_READINGS)}, found {getattr(v, key)!r}")

    for where, value in (
        ("quarter_car.sprung_mass", v.sprung_mass),
        ("quarter_car.unsprung_mass", v.unsprung_mass),
        ("quarter_car.spring_stiffness", v.spring_stiffness),
        ("quarter_car.tire_stiffness", v.tire_stiffness),
        ("sensors.sprung_range", v.sprung_range),
        ("sensors.unsprung_range", v.unsprung_range),
        ("sensors.sprung_noise_limit", v.sprung_noise_limit),
        ("sensors.unsprung_noise_limit", v.unsprung_noise_limit),
        ("sensors.deflection_range", v.deflection_range),
    ):
        if value <= 0:
            fail(where, f"must be positive, found {value:g}")
    # Unit mistakes: a quarter car's masses are tens to thousands of kg, springs and
    # tires tens of kN/m, accelerometer ranges at least 1 g.
    if v.sprung_mass > 20000:
        fail("quarter_car.sprung_mass", f"{v.sprung_mass:g} kg is implausible; it looks like grams: give kg")
    if v.unsprung_mass > 5000:
        fail("quarter_car.unsprung_mass", f"{v.unsprung_mass:g} kg is implausible; it looks like grams: give kg")
    if v.spring_stiffness < 500:
        fail(
            "quarter_car.spring_stiffness",
            f"{v.spring_stiffness:g} N/m is implausible; it looks like N/mm: multiply by 1000",
        )
    if v.tire_stiffness < 5000:
        fail(
            "quarter_car.tire_stiffness",
            f"{v.tire_stiffness:g} N/m is implausible; it looks like N/mm: multiply by 1000",
        )
    for where, value in (("sensors.sprung_range", v.sprung_range), ("sensors.unsprung_range", v.unsprung_range)):
        if value < 5.0:
            fail(
                where,
                f"{value:g} m/s^2 is under 0.5 g; it looks like g: give m/s^2 (2 g = {2 * STANDARD_GRAVITY:.4f} m/s^2)",
            )
    if v.nominal_damping < 0:
        fail("quarter_car.nominal_damping", f"must be zero or positive, found {v.nominal_damping:g}")
    c_min, c_max = v.control_damping
    if c_min < 0:
        fail("quarter_car.control_damping", f"the least control damping must be >= 0, found {c_min:g}")
    if c_min > c_max:
        fail("quarter_car.control_damping", f"expected [min, max] with min <= max, found [{c_min:g}, {c_max:g}]")
    critical = 2 * math.sqrt(v.spring_stiffness * v.sprung_mass)  # body critical damping [N s/m]
    for where, value in (
        ("quarter_car.nominal_damping", v.nominal_damping),
        ("quarter_car.control_damping", c_max),
    ):
        if 0 < value < 0.002 * critical:
            fail(
                where,
                f"{value:g} N s/m is a body damping ratio of {value / critical:.1e}; "
                "it looks like N s/mm: multiply by 1000",
            )
    if v.deflection_range > 2.0:
        fail("sensors.deflection_range", f"{v.deflection_range:g} m is implausible; it looks like mm: give m")
    if v.deflection_eigenvalue >= 0:
        fail("observer.deflection_eigenvalue", f"must be negative, found {v.deflection_eigenvalue:g}")
    f1, f2 = v.band_hz
    if not 0 < f1 < f2:
        fail("observer.band_hz", f"expected [low, high] with 0 < low < high, found [{f1:g}, {f2:g}]")


def _check_damper(v: Vehicle, fail: Any) -> None:
    """Refuse a ``[damper]`` section that cannot map a command to damping."""
    d = v.damper
    if d.unit not in COMMAND_UNITS:
        fail("damper.command_unit", f'expected "N s/m" or "A", found {d.unit!r}')
    if d.map not in DAMPER_MAPS:
        fail(
            "damper.map", f"expected one of {', '.join(DAMPER_MAPS)}, found {d.map!r}{did_you_mean(d.map, DAMPER_MAPS)}"
        )
    if not d.bandwidth_hz > 0:
        fail("damper.bandwidth_hz", f"must be positive, found {d.bandwidth_hz:g}")
    if d.command_range is None and d.unit != "N s/m":
        fail("damper.command_range", f"a command in {d.unit} needs its range: the command at the least and greatest "
             "c_u, e.g. [1.6, 0.3] for a valve that is softest at 1.6 A")  # fmt: skip
    if d.command_range is not None and d.command_range[0] == d.command_range[1]:
        fail("damper.command_range", f"the two ends must differ, found {list(d.command_range)}")


def plausibility_findings(v: Vehicle) -> list[Finding]:
    """Warnings for values that load but are unusual for a road vehicle corner."""
    findings = []
    body, wheel = v.natural_frequencies_hz()
    if not 0.7 <= body <= 3.0:
        findings.append(
            Finding(
                "warning",
                "body_frequency",
                f"body natural frequency {body:.2f} Hz is outside the usual 0.7-3 Hz; check k_s and m_s",
                "quarter_car.spring_stiffness",
            )
        )
    if not 6.0 <= wheel <= 20.0:
        findings.append(
            Finding(
                "warning",
                "wheel_hop_frequency",
                f"wheel-hop frequency {wheel:.2f} Hz is outside the usual 6-20 Hz; check k_t and m_u",
                "quarter_car.tire_stiffness",
            )
        )
    if not 3.0 <= v.mass_ratio <= 20.0:
        findings.append(
            Finding(
                "warning",
                "mass_ratio",
                f"mass ratio m_s/m_u = {v.mass_ratio:.1f} is outside the usual 3-20; check both masses",
                "quarter_car.unsprung_mass",
            )
        )
    if v.sprung_range > 30 * STANDARD_GRAVITY:
        findings.append(
            Finding(
                "warning",
                "sprung_range",
                f"sprung accelerometer range {v.sprung_range / STANDARD_GRAVITY:.0f} g is unusually wide "
                "for a body sensor; limit checking will see little",
                "sensors.sprung_range",
            )
        )
    return findings
