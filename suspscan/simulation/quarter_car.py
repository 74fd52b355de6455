"""Test-drive and test-rig simulation of the bilinear quarter car, measured by two
accelerometers.

The plant is the bilinear model (3), not the LTI design model (4): the total damping is
c_n + c_u(t), with c_u from a controller through an actuator lag, optionally shaped by a
nonlinear or asymmetric damper map within the config's bounds
(:mod:`suspscan.simulation.dampers`). It is integrated with fixed RK4 steps at an
internal rate several times the output rate (:mod:`suspscan.simulation.integrate`),
low-pass filtered (anti-alias), then sampled, and passed through the sensor model
(:mod:`suspscan.simulation.sensors`). Named effects of what a real car adds (road
texture, powertrain and wheel forces, sensor offsets, mounts, quanta and drift) are in
:mod:`suspscan.simulation.effects`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from suspscan.config.vehicle import Vehicle
from suspscan.errors import SuspscanError
from suspscan.simulation.dampers import SemiActiveDamper, actuator_lag, controller_commands
from suspscan.simulation.effects import Effect, Effects, check_rate, fixed_meta, parse_effects, plant_forces, sense
from suspscan.simulation.effects import sensor_models as effect_sensors
from suspscan.simulation.integrate import Derivative, RunGrid, check_run, integrate
from suspscan.simulation.roads import Road
from suspscan.simulation.sensors import SensorModel, anti_alias, default_sensors, true_deflection


@dataclass(frozen=True)
class Simulation:
    """A simulated run on a uniform output grid.

    Attributes
    ----------
    time_s : array (N,)
        Sample times from 0. [s]
    true_accel : array (N, 2)
        Sprung and unsprung accelerations after the anti-alias filter. [m/s^2]
    analog : array (N, 2)
        The sensing elements' signals before their converters; faults act here. [m/s^2]
    measured : array (N, 2)
        Sensor outputs a_s, a_u of a healthy run (``analog`` digitised). [m/s^2]
    road : array (N,)
        Road displacement z_r. [m]
    damping : array (N,)
        Total effective damping c_n + c_u. [N s/m]
    state : array (N, 4)
        x = [z_s - z_u, dz_s, z_u - z_r, dz_u]. [m, m/s, m, m/s]
    deflection : array (N,), optional
        The suspension deflection z_s - z_u from static equilibrium (state x[0]) after
        the anti-alias filter, as a ride-height sensor samples it; None where a run
        keeps none. [m]
    command : array (N,), optional
        The damper controller's command c_u at each sample, within the control range and
        before the actuator lag: what a damper command channel logs; None where a run
        keeps none. [N s/m]
    """

    time_s: np.ndarray
    true_accel: np.ndarray
    analog: np.ndarray
    measured: np.ndarray
    road: np.ndarray
    damping: np.ndarray
    state: np.ndarray
    sample_rate: float
    meta: dict[str, object] = field(default_factory=dict)
    deflection: np.ndarray | None = None
    command: np.ndarray | None = None


def run_meta(
    name: str, road: Road, controller: str, damper: str, duration: float, grid: RunGrid, bandwidth_hz: float
) -> dict[str, object]:
    """The settings every simulated run records: vehicle name, road spec, controller,
    damper map, duration [s], output and internal rates [Hz], actuator bandwidth [Hz]."""
    return {
        "vehicle": name,
        "road": road.spec,
        "controller": controller,
        "damper": damper,
        "duration_s": float(duration),
        "sample_rate_hz": float(grid.rate),
        "internal_rate_hz": float(grid.internal_rate),
        "actuator_bandwidth_hz": float(bandwidth_hz),
    }


def simulate(
    vehicle: Vehicle,
    road: Road,
    duration: float,
    rate: float = 1000.0,
    controller: str = "skyhook",
    damper: str = "linear",
    sensors: tuple[SensorModel, SensorModel] | None = None,
    actuator_bandwidth_hz: float = 30.0,
    sprung_mass_scale: float = 1.0,
    tire_stiffness_scale: float = 1.0,
    damper_relaxation_s: float = 0.0,
    seed: int = 0,
    progress: Callable[[float], None] | None = None,
    effects: Effects | Sequence[str | Effect] = (),
) -> Simulation:
    """Simulate the bilinear quarter car (3) of ``vehicle`` on ``road`` for ``duration`` [s]
    and measure it at ``rate`` [Hz] (100 Hz to 5 kHz).

    ``controller`` is one of :data:`~suspscan.simulation.dampers.CONTROLLERS`, ``damper``
    one of :data:`~suspscan.simulation.dampers.DAMPER_MAPS`; ``sensors`` are the body and
    wheel sensors (default :func:`~suspscan.simulation.sensors.default_sensors`);
    ``actuator_bandwidth_hz`` is the corner frequency of the first-order lag between the
    damping command and the damping [Hz]; ``sprung_mass_scale`` is a load variation: the
    simulated body mass is this times m_s, while the config (and so the observer) keeps the
    nominal mass [-]; ``tire_stiffness_scale`` likewise scales the simulated k_t [-].
    ``damper_relaxation_s`` gives the damper force hysteresis: the force relaxes towards
    c v with this time constant (a Maxwell element, the damper in series with the
    stiffness c / tau of its oil and mounts), so the force-velocity plot is a loop; 0 is
    the memoryless damper [s]. ``seed`` seeds every random draw (road phases, random controller,
    noise); ``progress`` is called with the fraction done, about every 1 % of the run.
    ``effects`` are named effects of a real car (:mod:`suspscan.simulation.effects`,
    ``NAME[:SIZE]`` specs or parsed); ``latency`` acts only where a log is written. What
    they drew is in ``meta["effects"]``.
    """
    road_rng, control_rng, noise_rng = check_run(rate, duration, controller, damper, seed)
    grid = RunGrid.of(rate, duration)
    effects, skipped = parse_effects(effects).for_road(road)
    check_rate(effects, rate)
    if "texture" in effects:
        road = replace(road, texture_per_m=effects.size("texture"))
    z_r = road.profile(grid.step_times(), road_rng)
    dz_r = np.gradient(z_r, grid.h)

    ms = vehicle.sprung_mass * sprung_mass_scale
    mu, ks = vehicle.unsprung_mass, vehicle.spring_stiffness
    kt = vehicle.tire_stiffness * tire_stiffness_scale
    if not damper_relaxation_s >= 0 or (0 < damper_relaxation_s < 4.0 / grid.internal_rate):
        raise SuspscanError(
            f"damper relaxation time: 0 (none) or at least {4e3 / grid.internal_rate:g} ms (four integration steps), "
            f"found {damper_relaxation_s:g} s"
        )
    if not tire_stiffness_scale > 0:
        raise SuspscanError(f"tyre stiffness scale must be > 0, found {tire_stiffness_scale:g}")
    command = controller_commands(controller, grid.n, grid.h, *vehicle.control_damping, control_rng)
    corner = SemiActiveDamper(vehicle, controller, damper, actuator_lag(actuator_bandwidth_hz, grid.h), command)
    law = corner.law
    damping = np.empty(grid.n)
    commanded = np.empty(grid.n)

    def hold(k: int, x: Sequence[float]) -> None:
        damping[k] = law(corner.total, x[1] - x[3])
        corner.update(k, x[1], x[3])
        commanded[k] = corner.target

    def deriv(x: Sequence[float], u: list[float]) -> tuple[float, float, float, float]:
        a, b, c, d = x
        v = b - d
        force = ks * a + law(corner.total, v) * v  # suspension force on the body, downwards
        return v, -force / ms, d - u[0], (force - kt * c) / mu

    tau = float(damper_relaxation_s)

    def deriv_relaxed(x: Sequence[float], u: list[float]) -> tuple[float, float, float, float, float]:
        # The fifth state is the damper force F: dF/dt = (c v - F) / tau.
        a, b, c, d, f = x
        v = b - d
        force = ks * a + f
        return v, -force / ms, d - u[0], (force - kt * c) / mu, (law(corner.total, v) * v - f) / tau

    # The powertrain's and the wheel's forces, as force per mass, are input columns
    # besides the road velocity: u = [dz_r, F_s / m_s, F_u / m_u].
    forces = plant_forces(effects, road, grid.step_times(), seed, vehicle.sprung_mass, [mu])
    inputs = dz_r[:, None]
    if forces is not None:
        inputs = np.column_stack([dz_r, forces.body / ms, forces.wheel[:, 0] / mu])
    # Start at rest on the initial road height: the static deflections are taken out
    # by the gravity-free coordinates of (3), so x0 = 0.
    if tau > 0:
        f = deriv_relaxed if forces is None else forced(deriv_relaxed)
        states = integrate(f, [0.0] * 5, inputs, grid.h, hold, "state", progress)
        damper_force, states = states[:, 4], states[:, :4]
    else:
        states = integrate(
            deriv if forces is None else forced(deriv), [0.0] * 4, inputs, grid.h, hold, "state", progress
        )
        damper_force = damping * (states[:, 1] - states[:, 3])
    # Accelerations (1)-(2) from the stored states, the damper force and the added forces.
    force = ks * states[:, 0] + damper_force
    masses = np.column_stack([-force / ms, (force - kt * states[:, 2]) / mu])
    if forces is not None:
        masses = masses + inputs[:, 1:]
    accel = anti_alias(masses, grid.internal_rate, rate)
    body, wheel = effect_sensors(effects, sensors or default_sensors(vehicle))
    analog, measured, drawn = sense(
        effects,
        (body, wheel),
        accel,
        grid.output_times(),
        rate,
        noise_rng,
        road.longitudinal(grid.output_times()),
        seed,
    )
    meta = run_meta(vehicle.name, road, controller, damper, duration, grid, actuator_bandwidth_hz)
    return Simulation(
        time_s=grid.output_times(),
        true_accel=accel,
        analog=analog,
        measured=measured,
        road=z_r[:: grid.factor],
        damping=damping[:: grid.factor],
        state=states[:: grid.factor],
        sample_rate=float(rate),
        meta={
            **meta,
            "sprung_mass_scale": float(sprung_mass_scale),
            # The robustness variations, recorded where they are used.
            **({"tire_stiffness_scale": float(tire_stiffness_scale)} if tire_stiffness_scale != 1.0 else {}),
            **({"damper_relaxation_s": tau} if tau > 0 else {}),
            "seed": int(seed),
            "sensors": {"sprung": body.__dict__, "unsprung": wheel.__dict__},
            **(
                {"effects": effects.meta(fixed_meta(effects), drawn, forces.drawn if forces else {}, skipped=skipped)}
                if effects or skipped
                else {}
            ),
        },
        deflection=true_deflection(states[:, 0], grid.internal_rate, rate),
        command=commanded[:: grid.factor],
    )


def forced(f: Derivative) -> Derivative:
    """A quarter car's derivative ``f`` with the added forces per mass of the input
    columns 1 and 2 on the body and the wheel accelerations (states 1 and 3)."""

    def with_forces(x: Sequence[float], u: list[float]) -> Sequence[float]:
        out = list(f(x, u))
        out[1] += u[1]
        out[3] += u[2]
        return out

    return with_forces
