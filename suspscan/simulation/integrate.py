"""The run grid and the one integrator of the quarter car and the full car.

A run is integrated with fixed RK4 steps at an internal rate several times the output
rate. The road inputs of a step are taken at its start, middle (the mean of both ends)
and end; what the step holds constant (the damper actuators, the drive's
accelerations) is set before it by a hook.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from suspscan.errors import SuspscanError
from suspscan.simulation.dampers import CONTROLLERS, DAMPER_MAPS

BLOCK = 8192
"""Steps whose inputs and records convert between numpy and plain floats at once. [-]"""

Derivative = Callable[[Sequence[float], list[float]], Sequence[float]]
"""f(x, u): the state derivative at state x with the road inputs u."""
Step = Callable[[Derivative, Sequence[float], list[float], list[float], list[float], float], tuple[tuple, Sequence]]
"""step(f, x, u0, um, u1, h) -> (x after the step of h [s], f(x, u0))."""


def check_run(
    rate: float, duration: float, controller: str, damper: str, seed: int
) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    """Refuse run settings out of range (``rate`` [Hz], ``duration`` [s]); the road, control
    and noise generators of a seed."""
    if not 100.0 <= rate <= 5000.0:
        raise SuspscanError(f"--rate: expected 100 to 5000 Hz, found {rate:g}")
    if not 0 < duration <= 7200:
        raise SuspscanError(f"--duration: expected 0 to 7200 s, found {duration:g}")
    if controller not in CONTROLLERS:
        raise SuspscanError(f"--controller: expected one of {', '.join(CONTROLLERS)}, found {controller!r}")
    if damper not in DAMPER_MAPS:
        raise SuspscanError(f"--damper: expected one of {', '.join(DAMPER_MAPS)}, found {damper!r}")
    rng = np.random.default_rng(seed)
    road, control, noise = (np.random.default_rng(s) for s in rng.integers(0, 2**63, 3))
    return road, control, noise


def internal_rate(output_rate: float) -> float:
    """Integration rate: an integer multiple of the output rate, at least 4x and at
    least 4 kHz (the wheel mode and the stiffest damping stay well resolved). [Hz]"""
    return output_rate * max(4, math.ceil(4000.0 / output_rate))


@dataclass(frozen=True)
class RunGrid:
    """The two time grids of a run: ``n_out`` output samples at ``rate`` [Hz] and ``n``
    integration steps of ``h`` [s] at ``internal_rate`` [Hz], ``factor`` steps a sample."""

    rate: float
    internal_rate: float
    factor: int
    n_out: int
    n: int
    h: float

    @classmethod
    def of(cls, rate: float, duration: float) -> RunGrid:
        """The grid of a run of ``duration`` [s] sampled at ``rate`` [Hz]."""
        fs = internal_rate(rate)
        factor = int(round(fs / rate))
        n_out = int(round(duration * rate))
        return cls(rate, fs, factor, n_out, n_out * factor, 1.0 / fs)

    def step_times(self) -> np.ndarray:
        """Start time of every integration step, from 0. [s]"""
        return np.arange(self.n) * self.h

    def output_times(self) -> np.ndarray:
        """Time of every output sample, from 0. [s]"""
        return np.arange(self.n_out) / self.rate


@functools.cache
def rk4_step(dim: int) -> Step:
    """The classic RK4 step for a state of ``dim`` numbers, with the inputs u0, um, u1 at
    the start, middle and end of the step: x + h/6 (k1 + 2 k2 + 2 k3 + k4).

    The step is written out for each state number (generated once per ``dim``) rather than
    looped over: in a loop of millions of steps, CPython 3.11 spends more on a
    comprehension over the state than on the arithmetic in it.
    """

    def each(template: str) -> str:
        return ", ".join(template.format(i=i) for i in range(dim)) + ","

    source = "\n    ".join(
        [
            "def step(f, x, u0, um, u1, h):",
            "half, sixth = 0.5 * h, h / 6",
            f"{each('x{i}')} = x",
            "k1 = f(x, u0)",
            f"{each('a{i}')} = k1",
            f"k2 = f(({each('x{i} + half * a{i}')}), um)",
            f"{each('b{i}')} = k2",
            f"k3 = f(({each('x{i} + half * b{i}')}), um)",
            f"{each('c{i}')} = k3",
            f"{each('d{i}')} = f(({each('x{i} + h * c{i}')}), u1)",
            f"return ({each('x{i} + sixth * (a{i} + 2 * b{i} + 2 * c{i} + d{i})')}), k1",
        ]
    )
    namespace: dict[str, Step] = {}
    exec(compile(source, f"<rk4_step {dim}>", "exec"), namespace)  # the source is built above from dim alone
    return namespace["step"]


def integrate(
    f: Derivative,
    x0: Sequence[float],
    inputs: np.ndarray,
    h: float,
    hold: Callable[[int, Sequence[float]], None],
    record: Literal["state", "derivative", "both"] = "state",
    progress: Callable[[float], None] | None = None,
) -> np.ndarray:
    """Integrate x' = f(x, u) from ``x0`` with one classic RK4 step of ``h`` [s] per row of
    ``inputs`` (n, m), the road inputs at the step starts (the last step holds its own).

    ``hold(k, x)`` runs before step k from state x and sets what f holds over the step.
    Returns, for every step, the state at its start or (``record="derivative"``) f there,
    after ``hold``: (n, len(x0)); with ``record="both"`` the state then f: (n, 2 len(x0)).
    ``progress`` is called with the fraction done, about every 1 % of the steps.
    """
    n = len(inputs)
    out = np.empty((n, 2 * len(x0) if record == "both" else len(x0)))
    step = rk4_step(len(x0))
    x: Sequence[float] = tuple(x0)
    every = max(1, n // 100)
    # Plain floats, converted a block at a time: numpy calls per step on a handful of
    # numbers cost more than the arithmetic.
    for start in range(0, n, BLOCK):
        stop = min(start + BLOCK, n)
        # The block's inputs and the next step's (the last step holds its own).
        ends = inputs[start : stop + 1]
        if stop == n:
            ends = np.concatenate([ends, ends[-1:]])
        u, mid = ends.tolist(), (0.5 * (ends[:-1] + ends[1:])).tolist()
        rows = []
        for j, k in enumerate(range(start, stop)):
            if progress is not None and k % every == 0:
                progress(k / n)
            hold(k, x)
            after, k1 = step(f, x, u[j], mid[j], u[j + 1], h)
            rows.append(x if record == "state" else k1 if record == "derivative" else (*x, *k1))
            x = after
        out[start:stop] = rows
    return out
