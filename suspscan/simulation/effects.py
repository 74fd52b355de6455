"""What a real car adds, as named effects of the road and sensor model.

A simulated run is clean by default: an ISO 8608 road that ends at 2.83 cycles/m, a
rigid body, sensors with a factory bias and white noise, a logger that stamps every
message at its sample time. An effect adds one thing a real car has, by name, with a
size in its unit (``--effect NAME[:SIZE]``, repeatable; ``all`` for every effect at its
default):

========== ================================================================== =========
name       what                                                               default
========== ================================================================== =========
texture    road megatexture to SIZE cycles/m, seen through the tyre's patch  20 1/m
offsets    a static offset on every accelerometer, uniform in +-SIZE         0.1 m/s^2
powertrain a 4-cylinder's 2nd engine order through the mounts, per body mass 0.2 m/s^2
imbalance  a wheel's once-per-revolution force: SIZE grams at the rim        50 g
mount      the body sensor's bracket mode at SIZE Hz (zeta 0.05)             40 Hz
quantum    a CAN signal's quantum of SIZE on both accelerometers             0.125 m/s^2
latency    receive latency of mean SIZE, 50 ppm logger skew, 0.5 % loss      5 ms
drift      thermal warm-up drift reaching +-SIZE (time constant 3 min)       0.05 m/s^2
========== ================================================================== =========

Each effect draws its random values (offsets, signs, phases, latencies) from its own
generator of the run's seed (:func:`effect_rng`), so that adding one effect leaves the
road, the noise, the faults and every other effect's draws as they were; without
effects a run is bit for bit the run it was before effects existed. What each effect
drew is recorded in the run's meta under ``effects`` (and so in the labels file).

The physics of each, in SI units:

**texture.** ISO 8608 classifies roads by their displacement PSD from 0.011 to 2.83
cycles/m; shorter waves (35 cm down to 5 cm) are the road's megatexture (ISO 13473-1:
50-500 mm), which a wheel meets at v n: 2.83-20 cycles/m at 60 km/h is 47-333 Hz, well
above the wheel hop. The effect continues the class PSD Gd(n0) (n / n0)^-2 up to SIZE
[cycles/m] (an assumption: measured megatexture is often flatter, not steeper) and
passes the whole profile through the tyre's enveloping, a moving average over the
contact patch length L = :data:`~suspscan.simulation.roads.CONTACT_LENGTH_M` (0.15 m, a passenger tyre at its rated
load): |H(n)| = |sinc(n L)|, nulls at 1/L = 6.7, 13.3, ... cycles/m and -13 dB side
lobes. The moving average is the enveloping model of the International Roughness
Index (Sayers 1995, ASTM E1926: 250 mm for the IRI's standard tyre); it also takes 7 %
of the power at 1 cycle/m and 26 % at 2 cycles/m, which a point-contact road keeps.
Iso roads only (both the quarter car's and the full car's two tracks, whose rear wheels
still meet the front's road one wheelbase later); a bump road is smooth between bumps.

**offsets.** Every accelerometer reads a static offset within its specification at once
(each up to +-0.1 m/s^2, the in-spec limit the detectors are calibrated against), which
a parity relation of four body sensors sums. Each sensor draws its own, uniform in
+-SIZE [m/s^2], in place of the sensor model's factory bias.

**powertrain.** An inline 4-cylinder's free secondary force, 4 m_rec r lambda omega^2
cos(2 omega t), shakes the body at the 2nd engine order f = 2 rpm / 60 [Hz] (27-167 Hz
for 800-5000 rpm). Above the engine mounts' own mode (about 10 Hz) their transmissibility
falls as (f_mount / f)^2, so the force the body receives hardly grows with rpm; the
2nd-order gas torque adds with load. The transmitted force is
F = SIZE m_s (0.5 + throttle) / 0.8 cos(phi), = SIZE m_s at a cruise throttle of 0.3
(m_s: a quarter car's body mass; on the full car, the front axle's sprung mass, the
force acting at the front axle, so that the front body sensors read about SIZE and the
rear ones less). At 30-170 Hz the body is a free mass, so the body sensor reads about
SIZE [m/s^2]; a share :data:`WHEEL_SHARE` of it reaches the (front) wheels through the
subframe and the driveshafts as a force WHEEL_SHARE SIZE m_u. The rpm follows the drive
(:func:`rpm_profile`): speed v(t) from the road's speed and its accelerate and brake
events, a six-speed gearbox whose shift points rise with throttle, 800 rpm idle at a
standstill, 5000 rpm at most. Both forces enter the equations of motion as inputs (force
per mass), so that the suspension and the tyre respond to them as they do on a car.
Driven roads (iso, bumps) only: a rig's engine does not run.

**imbalance.** A wheel and tyre whose mass centre lies off the axle: m_e e omega^2, with
omega = v / r, r = :data:`WHEEL_RADIUS_M` (0.32 m, a 225/45 R17 tyre's rolling radius),
at the wheel's rotation frequency v / (2 pi r) (13.8 Hz at 100 km/h). SIZE is m_e in
grams at e = :data:`RIM_RADIUS_M` (0.2 m, where clip-on weights sit on a 16-17 inch rim).
The default, 50 g (75 N at 100 km/h), lumps a modest imbalance (a lost 20-30 g weight:
30-45 N) with the tyre's first-harmonic radial force variation, which acts at the same
frequency (some 30-50 N on a new tyre), into one rotating imbalance; it gives about
2.5 m/s^2 on the wheel at 100 km/h, near the wheel hop. The vertical component
m_e e omega^2 cos(theta) acts on each unsprung mass (its own phase per wheel). Driven
roads only.

**mount.** The body sensor sits on a bracket whose first mode is lightly damped: it
reads the body's acceleration through the base-excited transmissibility
(2 zeta w s + w^2) / (s^2 + 2 zeta w s + w^2), w = 2 pi SIZE, zeta = :data:`MOUNT_ZETA`
(0.05, a gain of about 10 at resonance). The wheel sensor, bolted to the knuckle, has
none. SIZE [Hz] must lie below 0.4 times the output rate.

**quantum.** A CAN accelerometer sends an integer of a few bits times a factor: 10 bits
over +-64 m/s^2 is 0.125 m/s^2. Each accelerometer's converter gets a step of SIZE
[m/s^2] and saturates on that grid within its configured range (:func:`quantised`), so
that no healthy output reads beyond the full scale the config states.

**latency.** A logger stamps a message when it receives it: the log time is the sample
time plus a transmission and queueing latency (a fixed 3/4 of SIZE plus an exponential
jitter of mean SIZE / 4, so SIZE [ms] on average before the first-in-first-out queue
adds its wait where the jitter exceeds the sample period), read
on the logger's clock, which runs :data:`LOGGER_SKEW_PPM` (50 ppm) fast; a share
:data:`LOSS_FRACTION` (0.5 %) of messages never arrives. Header stamps keep the true
sample times. Each channel of a message log (MCAP, ROS bags) has its own latencies and
losses; a format that holds the channels in one row (CSV, MDF) or one CAN frame
carries no header stamp, so its rows are written at their log times and a lost row
loses every channel. The labels file keeps the true times. Applied when a log is written
(:mod:`suspscan.simulation.logs`).

**drift.** A MEMS accelerometer's offset moves while it warms up: a first-order approach
to its warm offset, +-SIZE (1 - exp(-t / tau)), tau = :data:`DRIFT_TIME_CONSTANT_S`
(180 s), from a cold start at the log's first sample; each sensor draws its sign. On
top of in-spec offsets at their default it can reach 0.15 m/s^2, beyond the +-0.1
specification: ``offsets:0.05`` with the drift's default stays within it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from suspscan.errors import SuspscanError, did_you_mean
from suspscan.simulation import roads
from suspscan.simulation.roads import Road
from suspscan.simulation.sensors import SensorModel, measure


@dataclass(frozen=True)
class EffectKind:
    """One registered effect: a one-line description (SIZE in ``unit``), its default size,
    the sizes it accepts (``low`` < SIZE <= ``high``), and where it acts: ``road``,
    ``plant`` (forces in the equations of motion), ``sensor`` or ``log``."""

    description: str
    default: float
    unit: str
    low: float
    high: float
    acts_on: str


EFFECTS: dict[str, EffectKind] = {
    "texture": EffectKind(
        "road texture beyond ISO 8608's 2.83 cycles/m up to SIZE, through the tyre's 0.15 m contact patch",
        20.0, "cycles/m", 2.83, 50.0, "road",
    ),
    "offsets": EffectKind(
        "a static offset on every accelerometer at once, each uniform in +-SIZE", 0.1, "m/s^2", 0.0, 1.0, "sensor"
    ),
    "powertrain": EffectKind(
        "a 4-cylinder's 2nd engine order (2 rpm / 60) through the mounts: SIZE per body mass at cruise",
        0.2, "m/s^2", 0.0, 2.0, "plant",
    ),
    "imbalance": EffectKind(
        "a once-per-revolution wheel force from SIZE grams at 0.2 m (75 N at 100 km/h for 50 g)",
        50.0, "g", 0.0, 500.0, "plant",
    ),
    "mount": EffectKind(
        "the body sensor's bracket mode at SIZE (damping ratio 0.05)", 40.0, "Hz", 5.0, 2000.0, "sensor"
    ),
    "quantum": EffectKind(
        "a CAN signal's quantum of SIZE on both accelerometers (10 bits over +-64 m/s^2: 0.125)",
        0.125, "m/s^2", 0.0, 1.0, "sensor",
    ),
    "latency": EffectKind(
        "receive latency of mean SIZE with jitter, a 50 ppm logger clock skew, 0.5 % of messages lost",
        5.0, "ms", 0.0, 1000.0, "log",
    ),
    "drift": EffectKind(
        "thermal warm-up drift of every accelerometer to +-SIZE (time constant 180 s)",
        0.05, "m/s^2", 0.0, 1.0, "sensor",
    ),
}  # fmt: skip
"""Effect registry: name -> :class:`EffectKind`, in the order effects are applied and recorded."""

ALL = "all"
"""The shorthand for every effect at its default (an effect given besides sets its size)."""

WHEEL_RADIUS_M = 0.32
"""Rolling radius of the wheels (a 225/45 R17 tyre). [m]"""
RIM_RADIUS_M = 0.2
"""Radius at which an imbalance of SIZE grams sits (a clip-on weight on a 16-17 inch rim). [m]"""
WHEEL_SHARE = 0.3
"""The powertrain force per unsprung mass that reaches a wheel, as a share of the body's. [-]"""
GEAR_RATIOS = (14.35, 8.61, 5.74, 4.10, 3.28, 2.67)
"""Overall ratios, engine to wheel, of a six-speed gearbox (3.5, 2.1, 1.4, 1.0, 0.8, 0.65)
with a 4.1 final drive. [-]"""
IDLE_RPM, MAX_RPM = 800.0, 5000.0
CRUISE_THROTTLE = 0.3
"""Throttle that holds a steady speed against drag. [-]"""
MOUNT_ZETA = 0.05
"""Damping ratio of the body sensor's bracket mode. [-]"""
LOGGER_SKEW_PPM = 50.0
"""How fast the logger's clock runs against the sensors' (true) time. [ppm]"""
LOSS_FRACTION = 0.005
"""Share of messages lost between a sensor and the logger. [-]"""
FRAME_NS = 100_000
"""The bus time of one message, the least spacing of two log times (a CAN frame at 1 Mbit/s). [ns]"""
DRIFT_TIME_CONSTANT_S = 180.0
"""Time constant of a sensor's warm-up from a cold start. [s]"""


@dataclass(frozen=True)
class Effect:
    """One effect of :data:`EFFECTS` at a size in its unit."""

    name: str
    size: float

    @property
    def kind(self) -> EffectKind:
        return EFFECTS[self.name]

    @property
    def spec(self) -> str:
        return f"{self.name}:{self.size:g}"


@dataclass(frozen=True)
class Effects:
    """The effects of a run, in registry order; falsy when there are none.

    ``every`` marks the ``all`` shorthand: an effect that does not apply to a run (a
    rig's powertrain) is then left out and recorded as skipped, where a named one is
    refused (:meth:`for_road`).
    """

    items: tuple[Effect, ...] = ()
    every: bool = False

    def __bool__(self) -> bool:
        return bool(self.items)

    def __contains__(self, name: object) -> bool:
        return any(e.name == name for e in self.items)

    def size(self, name: str) -> float:
        """The size of an effect of the run [its unit]; KeyError if it has none."""
        for e in self.items:
            if e.name == name:
                return e.size
        raise KeyError(name)

    @property
    def specs(self) -> list[str]:
        return [e.spec for e in self.items]

    def without(self, names: Iterable[str]) -> Effects:
        drop = set(names)
        return Effects(tuple(e for e in self.items if e.name not in drop), self.every)

    def for_road(self, road: Road) -> tuple[Effects, dict[str, str]]:
        """The effects that apply on ``road``, and the reasons of those ``all`` left out;
        a named effect that cannot apply is refused."""
        skipped: dict[str, str] = {}
        for e in self.items:
            reason = not_applicable(e.name, road)
            if reason is None:
                continue
            if not self.every:
                raise SuspscanError(f"--effect {e.name}: {reason}")
            skipped[e.name] = reason
        return self.without(skipped), skipped

    def meta(self, *drawn: dict[str, dict[str, Any]], skipped: dict[str, str] | None = None) -> dict[str, Any]:
        """The run's ``effects`` meta: each effect's size and unit with what it ``drawn``
        (each a dict by effect name: its fixed parameters and its draws)."""
        out: dict[str, Any] = {e.name: {"size": float(e.size), "unit": e.kind.unit} for e in self.items}
        for part in drawn:
            for name, values in part.items():
                out[name].update(values)
        if skipped:
            out["skipped"] = dict(skipped)
        return out


def not_applicable(name: str, road: Road) -> str | None:
    """Why effect ``name`` does not apply on ``road``, or None where it does."""
    if name == "texture" and road.kind != "iso":
        return f"road texture continues an ISO 8608 road; use an iso:CLASS@KMH road, not {road.spec!r}"
    if name in ("powertrain", "imbalance") and road.kind not in ("iso", "bumps"):
        return f"needs a driven road with a speed (iso:CLASS@KMH or bumps@KMH), not the rig input {road.spec!r}"
    return None


def parse_effect(text: str) -> Effect:
    """``NAME`` or ``NAME:SIZE`` (SIZE in the effect's unit) -> :class:`Effect`."""
    name, colon, size_text = text.strip().lower().partition(":")
    if name not in EFFECTS:
        raise SuspscanError(
            f"--effect {text!r}: unknown effect{did_you_mean(name, [*EFFECTS, ALL])}; "
            f"use one of {', '.join(EFFECTS)} or {ALL}, as NAME or NAME:SIZE"
        )
    kind = EFFECTS[name]
    if not colon:
        return Effect(name, kind.default)
    try:
        size = float(size_text)
    except ValueError:
        size = math.nan
    if not (math.isfinite(size) and kind.low < size <= kind.high):
        raise SuspscanError(
            f"--effect {text!r}: SIZE of {name} is in {kind.unit}, above {kind.low:g} and at most {kind.high:g}; "
            f"e.g. {name}:{kind.default:g}"
        )
    return Effect(name, size)


def parse_effects(specs: Effects | Sequence[str | Effect] | None) -> Effects:
    """Effect specs (``NAME[:SIZE]``, ``all``) or parsed effects -> :class:`Effects`.

    ``all`` gives every effect at its default; an effect named besides sets its size.
    """
    if isinstance(specs, Effects):
        return specs
    every = False
    given: dict[str, Effect] = {}
    for spec in specs or ():
        if isinstance(spec, str) and spec.strip().lower() == ALL:
            every = True
            continue
        if isinstance(spec, str) and spec.strip().lower().startswith(ALL + ":"):
            raise SuspscanError(f"--effect {spec!r}: {ALL} takes no size; give NAME:SIZE to change one effect")
        effect = parse_effect(spec) if isinstance(spec, str) else spec
        if effect.name not in EFFECTS:
            raise SuspscanError(f"--effect {effect.name!r}: unknown effect; use one of {', '.join(EFFECTS)}")
        if effect.name in given:
            raise SuspscanError(f"--effect {effect.name}: given twice; give each effect once")
        given[effect.name] = effect
    names = list(EFFECTS) if every else [n for n in EFFECTS if n in given]
    return Effects(tuple(given.get(n, Effect(n, EFFECTS[n].default)) for n in names), every)


def effect_rng(seed: int, name: str, *more: int) -> np.random.Generator:
    """The generator of effect ``name`` in a run of ``seed`` (``more``: a corner's index),
    apart from the road's, the controller's, the noise's and the faults'."""
    return np.random.default_rng([seed, 3, list(EFFECTS).index(name), *more])


# --- texture -------------------------------------------------------------------------


# texture_amplitude and envelope live with the roads (:mod:`suspscan.simulation.roads`).


# --- powertrain and imbalance ---------------------------------------------------------


def drive_speed(road: Road, t: np.ndarray) -> np.ndarray:
    """The vehicle's speed at times ``t`` [s]: the road's speed changed by its accelerate
    and brake events, never below 0. [m/s]

    The road profile itself is laid at the road's constant speed (as the drive events
    leave it); the rotating parts follow this speed."""
    v0 = road.speed_kmh / 3.6
    a = road.longitudinal(t)
    if not a.any():
        return np.full_like(t, v0, dtype=float)
    dt = np.diff(t, prepend=t[0])
    return np.maximum(v0 + np.cumsum(a * dt), 0.0)


def rpm_profile(speed: np.ndarray, longitudinal: np.ndarray, dt: float) -> dict[str, np.ndarray]:
    """Engine speed, gear and throttle of a drive sampled every ``dt`` [s] at ``speed``
    [m/s] and ``longitudinal`` acceleration [m/s^2].

    Throttle: :data:`CRUISE_THROTTLE` at a steady speed, up to 1 accelerating (at
    3 m/s^2 more), 0 braking. The gearbox starts in the highest gear that turns at least
    1500 rpm, shifts up at 2000 + 3000 throttle rpm and down below 1200 rpm; below idle
    in first the clutch slips and the engine idles at 800 rpm. The engine follows a shift
    in 0.25 s (first order). Returns ``rpm`` [1/min], ``gear`` [1-6] and ``throttle`` [-].
    """
    import scipy.signal  # here: see mount_filter

    throttle = np.where(
        longitudinal > 0,
        np.clip(CRUISE_THROTTLE + (1 - CRUISE_THROTTLE) * longitudinal / 3.0, 0, 1),
        np.where(longitudinal < 0, 0.0, CRUISE_THROTTLE),
    )
    per_gear = speed[:, None] / WHEEL_RADIUS_M * np.asarray(GEAR_RATIOS)[None, :] * 60 / (2 * math.pi)
    gear = np.empty(len(speed), dtype=int)
    g = int(np.nonzero(per_gear[0] >= 1500)[0].max()) if (per_gear[0] >= 1500).any() else 0
    for k in range(len(speed)):
        up = 2000.0 + 3000.0 * throttle[k]
        while g < len(GEAR_RATIOS) - 1 and per_gear[k, g] > up:
            g += 1
        while g > 0 and per_gear[k, g] < 1200.0:
            g -= 1
        gear[k] = g
    target = np.clip(per_gear[np.arange(len(speed)), gear], IDLE_RPM, MAX_RPM)
    alpha = 1 - math.exp(-dt / 0.25)
    rpm = scipy.signal.lfilter([alpha], [1, alpha - 1], target, zi=[target[0] * (1 - alpha)])[0]
    return {"rpm": rpm, "gear": gear + 1, "throttle": throttle}


@dataclass(frozen=True)
class Forces:
    """Forces a run adds to its masses at the integration steps: ``body`` on the sprung
    mass (N,) and ``wheel`` on each unsprung mass (N, W) [N] (a full car's ``body`` acts
    at the front axle), and what they drew, for the run's meta."""

    body: np.ndarray
    wheel: np.ndarray
    drawn: dict[str, dict[str, Any]]


RPM_STEP_S = 0.05
"""Step of the rpm profile before it is interpolated to the integration steps. [s]"""


def plant_forces(
    effects: Effects,
    road: Road,
    t: np.ndarray,
    seed: int,
    body_mass: float,
    wheel_masses: Sequence[float],
    driven: Sequence[bool] | None = None,
) -> Forces | None:
    """The powertrain and imbalance forces of a run at the integration step times ``t``
    [s], or None without either effect. ``body_mass`` is the sprung mass the engine's
    force is sized on (a quarter car's; a full car's front axle) and ``wheel_masses`` the
    unsprung masses [kg]; ``driven`` the wheels the powertrain's share reaches (default
    all)."""
    if "powertrain" not in effects and "imbalance" not in effects:
        return None
    wheels = len(wheel_masses)
    m_u = np.asarray(wheel_masses, dtype=float)
    body = np.zeros(len(t))
    wheel = np.zeros((len(t), wheels))
    drawn: dict[str, dict[str, Any]] = {}
    coarse = np.arange(0.0, float(t[-1]) + RPM_STEP_S, RPM_STEP_S)
    speed = drive_speed(road, coarse)
    h = float(t[1] - t[0])
    if "powertrain" in effects:
        size = effects.size("powertrain")
        profile = rpm_profile(speed, road.longitudinal(coarse), RPM_STEP_S)
        rpm = np.interp(t, coarse, profile["rpm"])
        # [m/s^2]: the transmitted force per mass, SIZE at a cruise throttle.
        amplitude = size * (0.5 + np.interp(t, coarse, profile["throttle"])) / (0.5 + CRUISE_THROTTLE)
        phase0 = float(effect_rng(seed, "powertrain").uniform(0, 2 * math.pi))
        # The 2nd order turns twice per crank revolution: 2 rpm / 60 [Hz].
        shake = amplitude * np.cos(phase0 + 2 * math.pi * np.cumsum(2 * rpm / 60) * h)
        body += body_mass * shake
        reached = np.ones(wheels, dtype=bool) if driven is None else np.asarray(driven, dtype=bool)
        wheel[:, reached] += WHEEL_SHARE * shake[:, None] * m_u[None, reached]
        shifts = np.nonzero(np.diff(profile["gear"]))[0] + 1
        every = max(1, int(round(0.5 / RPM_STEP_S)))
        drawn["powertrain"] = {
            "order": 2,
            "phase_rad": phase0,
            "force_n": float(size * body_mass),
            "wheel_share": WHEEL_SHARE,
            "wheel_radius_m": WHEEL_RADIUS_M,
            "gear_ratios": list(GEAR_RATIOS),
            "rpm_min": float(profile["rpm"].min()),
            "rpm_max": float(profile["rpm"].max()),
            "start_gear": int(profile["gear"][0]),
            "shifts": [[round(float(coarse[k]), 3), int(profile["gear"][k])] for k in shifts],
            "rpm_every_s": every * RPM_STEP_S,
            "rpm": [round(float(r), 1) for r in profile["rpm"][::every]],
        }
    if "imbalance" in effects:
        grams = effects.size("imbalance")
        omega = np.interp(t, coarse, speed) / WHEEL_RADIUS_M  # [rad/s]
        phases = effect_rng(seed, "imbalance").uniform(0, 2 * math.pi, wheels)
        theta = np.cumsum(omega) * h
        force = grams * 1e-3 * RIM_RADIUS_M * omega**2  # m_e e omega^2 [N]
        wheel += force[:, None] * np.cos(theta[:, None] + phases[None, :])
        drawn["imbalance"] = {
            "rim_radius_m": RIM_RADIUS_M,
            "wheel_radius_m": WHEEL_RADIUS_M,
            "force_at_100kmh_n": grams * 1e-3 * RIM_RADIUS_M * (100 / 3.6 / WHEEL_RADIUS_M) ** 2,
            "phases_rad": [float(p) for p in phases],
        }
    return Forces(body, wheel, drawn)


# --- sensors --------------------------------------------------------------------------


@dataclass(frozen=True)
class QuantisedSensor(SensorModel):
    """An accelerometer whose converter steps by ``quantum`` [m/s^2] (a CAN signal's
    factor) and saturates at its configured ``range``, on the grid: the largest output
    is the step nearest the range, so a healthy output never reads beyond the full
    scale the config states."""

    quantum: float = 0.125

    def digitize(self, analog: np.ndarray) -> np.ndarray:
        top = math.floor(self.range / self.quantum + 1e-9) * self.quantum
        return np.round(np.clip(analog, -top, top) / self.quantum) * self.quantum


def quantised(sensor: SensorModel, quantum: float) -> SensorModel:
    """``sensor`` with a converter step of ``quantum`` [m/s^2], saturating within its
    range (:class:`QuantisedSensor`). Idempotent."""
    fields = {k: v for k, v in sensor.__dict__.items() if k != "quantum"}
    return QuantisedSensor(**(fields | {"bits": 0}), quantum=quantum)


def sensor_models(effects: Effects, sensors: tuple[SensorModel, SensorModel]) -> tuple[SensorModel, SensorModel]:
    """A body and a wheel sensor model with the effects on their converters (quantum)."""
    if "quantum" not in effects:
        return sensors
    q = effects.size("quantum")
    return quantised(sensors[0], q), quantised(sensors[1], q)


def mount_filter(x: np.ndarray, rate: float, freq: float, zeta: float = MOUNT_ZETA) -> np.ndarray:
    """A base-excited mode at ``freq`` [Hz] with damping ratio ``zeta`` on the
    acceleration ``x`` sampled at ``rate`` [Hz]: (2 zeta w s + w^2) / (s^2 + 2 zeta w s + w^2)
    by the bilinear transform prewarped at ``freq`` (exact there). [m/s^2]"""
    import scipy.signal  # here: the command line's help lists EFFECTS, and scipy.signal takes 0.7 s

    # Prewarp: scale the analog frequency so that the digital mode lies at freq.
    warped = 2 * rate * math.tan(math.pi * freq / rate)
    b, a = scipy.signal.bilinear([2 * zeta * warped, warped**2], [1, 2 * zeta * warped, warped**2], fs=rate)
    return scipy.signal.lfilter(b, a, x)


def check_rate(effects: Effects, rate: float) -> None:
    """Refuse a mount mode the output ``rate`` [Hz] cannot hold."""
    if "mount" in effects and effects.size("mount") > 0.4 * rate:
        raise SuspscanError(
            f"--effect mount:{effects.size('mount'):g}: the mount mode must lie below 0.4 x --rate "
            f"({0.4 * rate:g} Hz); lower SIZE or raise --rate"
        )


def drift_offset(t: np.ndarray, size: float) -> np.ndarray:
    """A warm-up drift reaching ``size`` [m/s^2] at times ``t`` [s] from a cold start. [m/s^2]"""
    return size * (1 - np.exp(-np.asarray(t) / DRIFT_TIME_CONSTANT_S))


def sense(
    effects: Effects,
    sensors: tuple[SensorModel, SensorModel],
    accel: np.ndarray,
    time_s: np.ndarray,
    rate: float,
    noise_rng: np.random.Generator,
    longitudinal: np.ndarray,
    seed: int,
    corner: int = 0,
) -> tuple[np.ndarray, np.ndarray, dict[str, dict[str, float]]]:
    """The analog signals and outputs (N, 2) of a body and a wheel sensor on the true
    accelerations ``accel`` (N, 2), as :func:`~suspscan.simulation.sensors.measure`, with
    the sensor effects: the body sensor's mount mode before its sensing element, the
    offsets and the drift in it, the quantum in the converter (``sensors`` are already
    :func:`sensor_models`). Returns what the effects drew too, by effect then sensor."""
    if "mount" in effects:
        accel = accel.copy()
        accel[:, 0] = mount_filter(accel[:, 0], rate, effects.size("mount"))
    analog, measured = measure(sensors, accel, noise_rng, longitudinal)
    drawn: dict[str, dict[str, float]] = {}
    if "offsets" in effects:
        offsets = effect_rng(seed, "offsets", corner).uniform(-1, 1, 2) * effects.size("offsets")
        # The drawn offset is the sensor's static offset: it replaces the factory bias
        # of the sensor model (the wheel's 0.05 m/s^2 by default), so that the total
        # stays within +-SIZE.
        analog = analog + (offsets - np.array([sensors[0].bias, sensors[1].bias]))[None, :]
        drawn["offsets"] = {"sprung": float(offsets[0]), "unsprung": float(offsets[1])}
    if "drift" in effects:
        signs = np.where(effect_rng(seed, "drift", corner).random(2) < 0.5, -1.0, 1.0)
        analog = analog + drift_offset(time_s, effects.size("drift"))[:, None] * signs[None, :]
        drawn["drift"] = {
            "sprung": float(signs[0] * effects.size("drift")),
            "unsprung": float(signs[1] * effects.size("drift")),
        }
    if "offsets" in drawn or "drift" in drawn:
        measured = np.column_stack([sensors[0].digitize(analog[:, 0]), sensors[1].digitize(analog[:, 1])])
    return analog, measured, drawn


def fixed_meta(effects: Effects) -> dict[str, dict[str, Any]]:
    """The fixed parameters of the road and sensor effects, for the run's meta."""
    out: dict[str, dict[str, Any]] = {}
    if "mount" in effects:
        out["mount"] = {"zeta": MOUNT_ZETA, "sensor": "sprung"}
    if "drift" in effects:
        out["drift"] = {"time_constant_s": DRIFT_TIME_CONSTANT_S}
    if "texture" in effects:
        out["texture"] = {"contact_length_m": roads.CONTACT_LENGTH_M, "envelope": "moving average (sinc)"}
    return out


# --- latency --------------------------------------------------------------------------


def receive_times(stamps_ns: np.ndarray, mean_ms: float, rng: np.random.Generator, start_ns: int) -> np.ndarray:
    """The logger's log times of messages sampled at ``stamps_ns`` [ns]: the sample time
    plus a latency of mean ``mean_ms`` [ms] (3/4 of it fixed, transmission and gateway,
    plus an exponential jitter of mean 1/4 of it, queued first in first out) on a clock
    :data:`LOGGER_SKEW_PPM` fast from ``start_ns``; -1 where a message was lost
    (:data:`LOSS_FRACTION`). [ns]"""
    n = len(stamps_ns)
    latency = mean_ms * 1e6 * (0.75 + rng.exponential(0.25, n))
    # First in first out, one message per FRAME_NS at most: a_k = max(raw_k, a_(k-1) + frame).
    gap = FRAME_NS * np.arange(n)
    arrival = np.maximum.accumulate((stamps_ns - start_ns) + latency - gap) + gap
    logged = start_ns + np.round(arrival * (1 + LOGGER_SKEW_PPM * 1e-6)).astype(np.int64)
    lost = rng.random(n) < LOSS_FRACTION
    return np.where(lost, -1, logged)


def latency_meta(mean_ms: float, received: dict[str, np.ndarray]) -> dict[str, Any]:
    """The latency effect's parameters and what it drew, per channel, for the meta."""
    return {
        "skew_ppm": LOGGER_SKEW_PPM,
        "loss_fraction": LOSS_FRACTION,
        "jitter": "exponential, mean SIZE / 4, above a fixed 3 SIZE / 4; first in first out",
        "lost": {k: int((v < 0).sum()) for k, v in received.items()},
        "header_stamps": "true sample times",
    }
