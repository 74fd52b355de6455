"""The full car: seven degrees of freedom (heave, pitch, roll and four wheels) with a
semi-active damper at each corner, on two road tracks.

The body is a rigid plate on four suspensions, each the quarter car of its axle (3): a
spring k_s and a damper c_n + c_u(t) between the body point above the wheel and the
wheel, and the tire k_t under the wheel. In the gravity-free coordinates of (3) and with
the axes of :mod:`suspscan.config.car` (pitch positive nose down, roll positive left side up):

    M z''       = sum F_i
    I_y theta'' = -sum x_i F_i - M a_x h
    I_x phi''   =  sum y_i F_i + M a_y h
    m_u,i z_u,i'' = -F_i + k_t,i (z_r,i - z_u,i)

with F_i = k_s,i (z_u,i - z_s,i) + c_i (z_u,i' - z_s,i'), z_s,i = z - x_i theta + y_i phi,
and a_x, a_y the drive's longitudinal and lateral accelerations acting at the height h
of the centre of mass above the roll and pitch axes. There are no anti-roll bars.

Roads: :func:`suspscan.simulation.roads.road_tracks` (a road under each wheel). Named
effects of a real car (:mod:`suspscan.simulation.effects`) add road texture, the
engine's force at the front axle (heave and pitch) and the wheels' forces as inputs to
these equations, and act on every corner's sensors.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from suspscan.config.car import CORNERS, FRONT, Car
from suspscan.errors import SuspscanError
from suspscan.simulation.dampers import SemiActiveDamper, actuator_lag, controller_commands
from suspscan.simulation.effects import Effect, Effects, check_rate, fixed_meta, parse_effects, plant_forces, sense
from suspscan.simulation.effects import sensor_models as effect_sensors
from suspscan.simulation.integrate import Derivative, RunGrid, check_run, integrate
from suspscan.simulation.quarter_car import Simulation, run_meta
from suspscan.simulation.roads import Road, road_tracks
from suspscan.simulation.sensors import SensorModel, anti_alias, default_sensors, true_deflection


@dataclass(frozen=True)
class CarSimulation:
    """A simulated run of the full car on a uniform output grid.

    ``true_accel``, ``analog`` and ``measured`` map a corner to its (N, 2) body and wheel
    accelerations (the body sensor's at its position) [m/s^2]; ``road`` maps a corner to
    its road height z_r [m]; ``motion`` holds the body's heave, pitch and roll
    accelerations (N, 3) [m/s^2, rad/s^2, rad/s^2]; ``deflection`` maps a corner to its
    suspension deflection z_s,i - z_u,i from static equilibrium at the wheel, after the
    anti-alias filter [m].
    """

    time_s: np.ndarray
    true_accel: dict[str, np.ndarray]
    analog: dict[str, np.ndarray]
    measured: dict[str, np.ndarray]
    road: dict[str, np.ndarray]
    motion: np.ndarray
    sample_rate: float
    meta: dict[str, object] = field(default_factory=dict)
    deflection: dict[str, np.ndarray] = field(default_factory=dict)

    def corner(self, name: str) -> Simulation:
        """One corner's run as a quarter-car :class:`~suspscan.simulation.quarter_car.Simulation`
        (its damping and state are not kept: NaN), for the fault library and writers."""
        n = len(self.time_s)
        return Simulation(
            self.time_s,
            self.true_accel[name],
            self.analog[name],
            self.measured[name],
            self.road[name],
            np.full(n, np.nan),
            np.full((n, 4), np.nan),
            self.sample_rate,
            {**self.meta, "corner": name},
            self.deflection.get(name),
        )


BODY_AND_WHEELS = [1, 3, 5, 10, 11, 12, 13]
"""State indices of dz, dtheta, dphi and the four wheel velocities dz_u,i: their
derivatives are the accelerations a run keeps."""


def car_dynamics(car: Car, dampers: list[SemiActiveDamper], drive: list[float]) -> Derivative:
    """The equations of motion above as f(s, z_r): the state s = [z, dz, theta, dtheta, phi,
    dphi, z_u (4), dz_u (4)] [m, m/s, rad, rad/s, rad, rad/s, m, m/s] with the road heights
    z_r under the wheels [m] -> ds/dt, the corners in :data:`~suspscan.config.car.CORNERS`
    order. ``dampers`` are the corners' dampers and ``drive`` the longitudinal and lateral
    accelerations [m/s^2], both as held over the current step."""
    corners = [car.corners[c] for c in CORNERS]
    xs, ys = [c.wheel_x for c in corners], [c.wheel_y for c in corners]
    q = [c.vehicle for c in corners]
    ks, kt, mu = [v.spring_stiffness for v in q], [v.tire_stiffness for v in q], [v.unsprung_mass for v in q]
    laws = [d.law for d in dampers]
    M, Iy, Ix, hcg = car.sprung_mass, car.pitch_inertia, car.roll_inertia, car.cg_height

    def deriv(s: Sequence[float], road_z: list[float]) -> list[float]:
        z, zd, th, thd, ph, phd = s[:6]
        force_sum = pitch = roll = 0.0
        out = [zd, 0.0, thd, 0.0, phd, 0.0] + [0.0] * 8
        for i in range(4):
            zu, zud = s[6 + i], s[10 + i]
            zs = z - xs[i] * th + ys[i] * ph
            vs = zd - xs[i] * thd + ys[i] * phd
            v = vs - zud
            f = -ks[i] * (zs - zu) - laws[i](dampers[i].total, v) * v  # on the body, upwards
            force_sum += f
            pitch -= xs[i] * f
            roll += ys[i] * f
            out[6 + i] = zud
            out[10 + i] = (-f + kt[i] * (road_z[i] - zu)) / mu[i]
        out[1] = force_sum / M
        out[3] = (pitch - M * drive[0] * hcg) / Iy
        out[5] = (roll + M * drive[1] * hcg) / Ix
        return out

    return deriv


def simulate_car(
    car: Car,
    road: Road,
    duration: float,
    rate: float = 1000.0,
    controller: str = "skyhook",
    damper: str = "linear",
    sensors: dict[str, tuple[SensorModel, SensorModel]] | None = None,
    actuator_bandwidth_hz: float = 30.0,
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
    effects: Effects | Sequence[str | Effect] = (),
) -> CarSimulation:
    """Simulate the full car on a road and measure every corner's two accelerometers.

    Parameters as :func:`suspscan.simulation.quarter_car.simulate`; ``sensors`` maps a corner to its
    body and wheel sensor models (default: :func:`~suspscan.simulation.sensors.default_sensors`
    of the corner's quarter car). With ``effects``, the engine's force acts at the front
    axle, sized on the front axle's sprung mass, and its wheel share on the front wheels;
    each wheel has its own imbalance phase, each sensor its own offset and drift.
    """
    if set(car.corners) != set(CORNERS):
        raise SuspscanError(f"{car.name}: the full-car simulator needs the four corners FL, FR, RL, RR")
    road_rng, control_rng, noise_rng = check_run(rate, duration, controller, damper, seed)
    grid = RunGrid.of(rate, duration)
    effects, skipped = parse_effects(effects).for_road(road)
    check_rate(effects, rate)
    if "texture" in effects:
        road = replace(road, texture_per_m=effects.size("texture"))
    t = grid.step_times()
    # Start at rest on the road: in the gravity-free coordinates each track counts from
    # its height under the wheel at t = 0, as (3)'s tire deflection does.
    tracks = {c: z - z[0] for c, z in road_tracks(car, road, t, road_rng).items()}
    a_x, a_y = road.longitudinal(t), road.lateral(t)

    corners = [car.corners[c] for c in CORNERS]
    q = [c.vehicle for c in corners]
    xs, ys = [c.wheel_x for c in corners], [c.wheel_y for c in corners]
    lag = actuator_lag(actuator_bandwidth_hz, grid.h)
    commands = [controller_commands(controller, grid.n, grid.h, *v.control_damping, control_rng) for v in q]
    dampers = [SemiActiveDamper(v, controller, damper, lag, cmd) for v, cmd in zip(q, commands, strict=True)]
    drive = [0.0, 0.0]  # longitudinal and lateral acceleration held over a step [m/s^2]

    def hold(k: int, s: Sequence[float]) -> None:
        # Controller commands from the body point and wheel velocities, then the lag.
        for i, d in enumerate(dampers):
            d.update(k, s[1] - xs[i] * s[3] + ys[i] * s[5], s[10 + i])
        drive[0], drive[1] = a_x.item(k), a_y.item(k)

    deriv = car_dynamics(car, dampers, drive)
    inputs = np.column_stack([tracks[c] for c in CORNERS])
    front = [c in FRONT for c in CORNERS]
    engine_x = float(np.mean([x for x, f in zip(xs, front, strict=True) if f]))
    mu = [v.unsprung_mass for v in q]
    forces = plant_forces(
        effects, road, t, seed, sum(v.sprung_mass for v, f in zip(q, front, strict=True) if f), mu, driven=front
    )
    if forces is not None:
        # u = [z_r (4), heave and pitch accelerations of the engine's force at the front
        # axle, F_u,i / m_u,i (4)], added to the derivatives by forced_car.
        inputs = np.column_stack(
            [inputs, forces.body / car.sprung_mass, -engine_x * forces.body / car.pitch_inertia, forces.wheel / mu]
        )
        deriv = forced_car(deriv)
    both = integrate(deriv, [0.0] * 14, inputs, grid.h, hold, "both", progress)
    states, rates = both[:, :14], both[:, 14:]
    # Heave, pitch, roll and four wheels: accelerations at each step, then sampled.
    accel = anti_alias(rates[:, BODY_AND_WHEELS], grid.internal_rate, rate)
    motion = accel[:, :3]
    longitudinal = road.longitudinal(grid.output_times())
    true, analog, measured, roads, heights = {}, {}, {}, {}, {}
    drawn: dict[str, dict] = {}
    for i, name in enumerate(CORNERS):
        corner = car.corners[name]
        # A body sensor reads the rigid body's vertical acceleration at its own position.
        body_accel = motion[:, 0] - corner.x * motion[:, 1] + corner.y * motion[:, 2]
        true[name] = np.column_stack([body_accel, accel[:, 3 + i]])
        own = effect_sensors(effects, (sensors or {}).get(name) or default_sensors(corner.vehicle))
        analog[name], measured[name], mine = sense(
            effects, own, true[name], grid.output_times(), rate, noise_rng, longitudinal, seed, i
        )
        for effect, values in mine.items():
            drawn.setdefault(effect, {}).update({f"{name}.{sensor}": v for sensor, v in values.items()})
        roads[name] = tracks[name][:: grid.factor]
        # The suspension's deflection at the wheel, where the car's springs act.
        at_wheel = states[:, 0] - xs[i] * states[:, 2] + ys[i] * states[:, 4] - states[:, 6 + i]
        heights[name] = true_deflection(at_wheel, grid.internal_rate, rate)
    meta = run_meta(car.name, road, controller, damper, duration, grid, actuator_bandwidth_hz)
    return CarSimulation(
        time_s=grid.output_times(),
        true_accel=true,
        analog=analog,
        measured=measured,
        road=roads,
        motion=motion,
        sample_rate=float(rate),
        meta={
            **meta,
            "seed": int(seed),
            "model": "full car, 7 degrees of freedom",
            **(
                {"effects": effects.meta(fixed_meta(effects), drawn, forces.drawn if forces else {}, skipped=skipped)}
                if effects or skipped
                else {}
            ),
        },
        deflection=heights,
    )


def forced_car(f: Derivative) -> Derivative:
    """The full car's derivative ``f`` with added accelerations from the input columns
    after the four road heights: heave (4), pitch (5) and the four wheels (6-9)."""

    def with_forces(s: Sequence[float], u: list[float]) -> Sequence[float]:
        out = list(f(s, u))
        out[1] += u[4]
        out[3] += u[5]
        for i in range(4):
            out[10 + i] += u[6 + i]
        return out

    return with_forces
