"""Semi-active dampers: the force maps, the controllers and the actuator lag.

The total damping of a corner is c_n + c_u(t): a controller commands c_u within the
config's control range, a first-order actuator lag follows the command, and a force map
(linear, asymmetric or digressive) shapes the damping with the relative velocity,
clipped to the config's total damping bounds.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from suspscan.config.vehicle import DAMPER_MAPS as DAMPER_MAPS  # re-exported: the simulator's damper maps
from suspscan.config.vehicle import DIGRESSIVE_VELOCITY, Vehicle

CONTROLLERS = ("passive", "skyhook", "groundhook", "random")
"""Damper controllers: passive holds c_u at the middle of its range (total damping c0);
skyhook and groundhook are the clipped continuous laws of Karnopp; random switches c_u
to a random level every 0.05-0.5 s."""


def controller_commands(
    controller: str, n: int, h: float, cu_min: float, cu_max: float, rng: np.random.Generator
) -> np.ndarray | None:
    """Precomputed commands c_u of the open-loop controllers at ``n`` steps of ``h`` [s],
    within [cu_min, cu_max]; None for feedback laws. [N s/m]"""
    if controller == "random":
        out = np.empty(n)
        k = 0
        while k < n:
            hold = int(rng.uniform(0.05, 0.5) / h)
            out[k : k + hold] = rng.uniform(cu_min, cu_max)
            k += max(hold, 1)
        return out
    if controller == "passive":
        return np.full(n, 0.5 * (cu_min + cu_max))
    return None


def actuator_lag(bandwidth_hz: float, h: float) -> float:
    """Share of the gap to the command that a first-order actuator of corner frequency
    ``bandwidth_hz`` [Hz] closes in a step of ``h`` [s]. [-]"""
    return 1.0 - math.exp(-2 * math.pi * bandwidth_hz * h)


def damper_map(damper: str, c_lo: float, c_hi: float) -> Callable[[float, float], float]:
    """The force map ``damper`` (one of :data:`DAMPER_MAPS`) as a function of the total
    damping c [N s/m] and the relative velocity v = dz_s - dz_u [m/s] giving the effective
    damping, clipped to [c_lo, c_hi] [N s/m]."""
    if damper == "asymmetric":

        def asymmetric(c: float, v: float) -> float:
            if v < 0:
                c *= 0.5
            return c_lo if c < c_lo else (c_hi if c > c_hi else c)

        return asymmetric
    if damper == "digressive":
        v_half = DIGRESSIVE_VELOCITY  # a closure cell: a global lookup per call costs more

        def digressive(c: float, v: float) -> float:
            c /= 1.0 + abs(v) / v_half
            return c_lo if c < c_lo else (c_hi if c > c_hi else c)

        return digressive

    def linear(c: float, v: float) -> float:
        return c_lo if c < c_lo else (c_hi if c > c_hi else c)

    return linear


class SemiActiveDamper:
    """One corner's semi-active damper: its controller, actuator lag and force map.

    ``total`` is the damping c_n + c_u held over the current step [N s/m]; ``law(total, v)``
    the effective damping at relative velocity v [m/s] (see :func:`damper_map`); ``update``
    moves c_u one step of the actuator lag towards the controller's command.
    """

    __slots__ = (
        "cn", "cu_min", "cu_max", "c_max", "lag", "command", "skyhook", "groundhook", "law", "c_u", "total", "target",
    )  # fmt: skip

    def __init__(self, vehicle: Vehicle, controller: str, damper: str, lag: float, command: np.ndarray | None) -> None:
        """``lag`` from :func:`actuator_lag`; ``command`` from :func:`controller_commands`
        (None for the feedback laws skyhook and groundhook)."""
        self.cn = vehicle.nominal_damping
        self.cu_min, self.cu_max = vehicle.control_damping
        self.c_max = vehicle.damping_max
        self.lag = lag
        self.command = command
        self.skyhook, self.groundhook = controller == "skyhook", controller == "groundhook"
        self.law = damper_map(damper, vehicle.damping_min, vehicle.damping_max)
        # Plain floats: a numpy scalar would turn every float of the integration into one (slow).
        self.c_u = command.item(0) if command is not None else 0.5 * (self.cu_min + self.cu_max)
        self.total = self.cn + self.c_u
        # The controller's last command c_u within the control range, before the lag:
        # what a damper's electronics log (a log's damper command channel). [N s/m]
        self.target = self.c_u

    def update(self, k: int, body_v: float, wheel_v: float) -> None:
        """Step ``k``: the command from the body point and wheel velocities [m/s], then the lag."""
        v = body_v - wheel_v
        if self.skyhook:
            target = (self.c_max * body_v / v - self.cn) if body_v * v > 0 and abs(v) > 1e-9 else self.cu_min
        elif self.groundhook:
            target = (-self.c_max * wheel_v / v - self.cn) if -wheel_v * v > 0 and abs(v) > 1e-9 else self.cu_min
        elif self.command is not None:
            target = self.command.item(k)
        else:
            target = self.c_u
        target = self.cu_min if target < self.cu_min else (self.cu_max if target > self.cu_max else target)
        self.target = target
        self.c_u += self.lag * (target - self.c_u)
        self.total = self.cn + self.c_u
