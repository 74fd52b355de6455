"""The sliding-mode observer on the deflection (issue 30, item 3): a healthy corner's
residuals are the damping remainder, whatever the road; a bias on a sensor moves its own
residual by the bias; an accelerometer's bias does not reach the other accelerometer's
residual; a ride-height bias moves both by k_s / m_s per metre."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from suspscan.config.vehicle import load_vehicle
from suspscan.errors import DesignError
from suspscan.model.sliding_mode import (
    SETTLE_S,
    SlidingModeObserver,
    design_sliding_mode,
    run_observer,
    sliding_mode_residuals,
)
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road

RATE, DURATION, ONSET = 500.0, 40.0, 20.0  # [Hz, s, s]: faults from mid-drive
SIM_SEED, NOISE_SEED = 1, 7
HEIGHT_NOISE = 2e-4  # ride-height sensor noise [m rms]
LAYOUTS = (("sprung", "unsprung", "deflection"), ("deflection", "sprung"), ("deflection", "unsprung"))
BIASES = (("sprung", 0.5), ("unsprung", 0.5), ("deflection", 0.005), ("deflection", 0.010))  # [m/s^2, m]


def running_mean(x: np.ndarray, seconds: float) -> np.ndarray:
    n = int(round(seconds * RATE))
    return np.convolve(x, np.ones(n) / n, mode="valid")


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("genesis_coupe")


@pytest.fixture(scope="module")
def drive(vehicle):
    """A healthy skyhook drive on ISO C at 60 km/h: the accelerometers as simulated, the
    deflection with 0.2 mm of white noise."""
    sim = simulate(vehicle, parse_road("iso:C@60"), DURATION, rate=RATE, controller="skyhook", seed=SIM_SEED)
    noise = HEIGHT_NOISE * np.random.default_rng(NOISE_SEED).standard_normal(len(sim.deflection))
    channels = {"sprung": sim.measured[:, 0], "unsprung": sim.measured[:, 1], "deflection": sim.deflection + noise}
    return sim, channels


def measured(channels: dict, outputs: tuple[str, ...]) -> np.ndarray:
    return np.column_stack([channels[o] for o in outputs])


def test_design_needs_a_deflection(vehicle):
    with pytest.raises(DesignError, match="no ride-height sensor"):
        design_sliding_mode(vehicle, RATE, ("sprung", "unsprung"))
    with pytest.raises(DesignError, match="alone has no redundancy"):
        design_sliding_mode(vehicle, RATE, ("deflection",))


@pytest.mark.parametrize("outputs", LAYOUTS)
def test_design_gains_meet_the_reachability_condition(vehicle, outputs):
    design = design_sliding_mode(vehicle, RATE, outputs)
    assert isinstance(design, SlidingModeObserver)
    assert design.outputs == outputs and design.covers == outputs
    # rho1 > sup |v|, rho2 > sup |a_u| + c_d sup |v| / m_s, from the road velocity bound.
    assert design.gain > design.peak_velocity
    assert design.gain_2 > design.peak_wheel_acceleration + design.damping_remainder * design.peak_velocity
    assert design.boundary > 0 and design.boundary_2 > 0
    # The sampled loop inside the layer is stable.
    phi_l, _, _ = design.layer_system()
    assert np.abs(np.linalg.eigvals(phi_l)).max() < 1.0
    description = design.to_dict()
    assert description["gain_m_per_s"] == design.gain and description["boundary_m"] == design.boundary


def test_dc_gain_is_the_documented_signature(vehicle):
    """r_s = b_s + a0 b_d, r_u = b_u + a0 b_d, r_d = (r_s + r_u) / (2 a0)."""
    design = design_sliding_mode(vehicle, RATE)
    a0 = vehicle.spring_stiffness / vehicle.sprung_mass
    expected = np.array([[1.0, 0.0, a0], [0.0, 1.0, a0], [0.5 / a0, 0.5 / a0, 1.0]])
    np.testing.assert_allclose(design.dc_gain(), expected, rtol=1e-6, atol=1e-9)


def test_the_true_road_would_exceed_no_bound(vehicle, drive):
    """The simulated drive stays inside the bounds the gains were designed for."""
    sim, channels = drive
    design = design_sliding_mode(vehicle, RATE)
    relative_velocity = sim.state[:, 1] - sim.state[:, 3]
    assert np.abs(relative_velocity).max() < design.peak_velocity
    assert np.abs(channels["unsprung"]).max() < design.peak_wheel_acceleration


@pytest.mark.parametrize("outputs", LAYOUTS)
def test_healthy_residuals_stay_within_the_damping_remainder(vehicle, drive, outputs):
    """A healthy residual is the damping remainder eta = -(c - c0) v / m_s filtered, whatever
    the road: its 0.5 s running mean stays within the design's bound c_d <|v|> / m_s
    (per a0 for the ride height), everywhere after the warm-up."""
    sim, channels = drive
    design = design_sliding_mode(vehicle, RATE, outputs)
    r = sliding_mode_residuals(design, measured(channels, outputs))
    start = int(SETTLE_S * RATE)
    bound = design.damping_remainder * running_mean(np.abs(sim.state[:, 1] - sim.state[:, 3]), 0.5)[start:]
    for i, o in enumerate(outputs):
        scale = design.spring_rate if o == "deflection" else 1.0
        level = np.abs(running_mean(r[:, i], 0.5)[start:]) * scale
        assert np.all(level <= bound), f"{o}: {np.max(level / bound):.2f} of the bound"


def test_residuals_are_nan_where_not_covered(vehicle, drive):
    _, channels = drive
    design = design_sliding_mode(vehicle, RATE, ("deflection", "sprung"))
    narrowed = SlidingModeObserver(**{**design.__dict__, "covers": ("sprung",)})
    r = sliding_mode_residuals(narrowed, measured(channels, design.outputs))
    assert np.all(np.isnan(r[:, 0])) and np.all(np.isfinite(r[:, 1]))


@pytest.mark.parametrize(("sensor", "size"), BIASES)
def test_a_bias_moves_its_own_residual_by_the_bias(vehicle, drive, sensor, size):
    """A bias from mid-drive on one sensor of the full layout: its residual moves by the
    bias (exactly, against the healthy run: the observer stays in its boundary layer, where
    it is linear); the other accelerometer's residual does not move; a ride-height bias
    moves both accelerometer residuals by a0 b_d. Found: the faulted span's mean of the own
    residual is beyond half the bias, and its 5 s running mean stays beyond half the bias
    while the healthy run's stays within it."""
    _, channels = drive
    outputs = ("sprung", "unsprung", "deflection")
    design = design_sliding_mode(vehicle, RATE, outputs)
    y = measured(channels, outputs)
    healthy = sliding_mode_residuals(design, y)
    onset = int(ONSET * RATE)
    faulty = y.copy()
    faulty[onset:, outputs.index(sensor)] += size
    r = sliding_mode_residuals(design, faulty)
    after = slice(onset + int(SETTLE_S * RATE), None)
    shift = (r - healthy)[after].mean(axis=0)
    a0 = design.spring_rate
    expected = {
        "sprung": (size, 0.0, size / (2 * a0)),
        "unsprung": (0.0, size, size / (2 * a0)),
        "deflection": (a0 * size, a0 * size, size),
    }[sensor]
    np.testing.assert_allclose(shift, expected, rtol=1e-3, atol=1e-9)
    np.testing.assert_array_equal(r[:onset], healthy[:onset])  # causal: nothing before the onset
    own = outputs.index(sensor)
    assert r[after, own].mean() > size / 2
    assert np.all(running_mean(r[after, own], 5.0) > size / 2)
    assert np.all(np.abs(running_mean(healthy[int(SETTLE_S * RATE) :, own], 5.0)) < size / 2)
    if sensor != "deflection":
        other = outputs.index("unsprung" if sensor == "sprung" else "sprung")
        assert abs(r[after, other].mean()) < size / 2


def test_residuals_have_the_input_shape_and_are_finite(vehicle, drive):
    """One residual per output and sample, finite where covered (speed is measured by a
    script, not asserted here)."""
    _, channels = drive
    design = design_sliding_mode(vehicle, RATE)
    r = sliding_mode_residuals(design, measured(channels, design.outputs))
    assert r.shape == (int(DURATION * RATE), 3)
    assert np.all(np.isfinite(r))


def test_a_step_beyond_the_layer_is_reached_again(vehicle, drive):
    """A 0.2 m jump of the ride-height reading, about three boundary widths delta1: the
    injection saturates at rho1 (the reaching phase), the observer returns into its layer
    and the residuals settle to the same steady shift a0 b_d as a small bias."""
    _, channels = drive
    design = design_sliding_mode(vehicle, RATE)
    size = 0.2
    assert size > 2 * design.boundary
    y = measured(channels, design.outputs)
    onset = int(ONSET * RATE)
    faulty = y.copy()
    faulty[onset:, 2] += size
    v_tilde, _ = run_observer(design, faulty[:, 2])
    phi_l, gam_l, C_l = design.layer_system()
    x0 = np.linalg.solve(np.eye(4) - phi_l, gam_l[:, 0] * faulty[0, 2])
    _, linear, _ = scipy.signal.dlsim((phi_l, gam_l, C_l, np.zeros((2, 1)), 1 / RATE), faulty[:, 2], x0=x0)
    assert np.abs(v_tilde - linear[:, 0]).max() > 1e-3  # the saturated loop is not the linear one
    shift = (sliding_mode_residuals(design, faulty) - sliding_mode_residuals(design, y))[onset + int(SETTLE_S * RATE) :]
    a0 = design.spring_rate
    np.testing.assert_allclose(shift.mean(axis=0), (a0 * size, a0 * size, size), rtol=1e-3)
