"""The parity-space residual generator: window equation, decoupling, isolation, a drive."""

from __future__ import annotations

import numpy as np
import pytest

from suspscan import load_vehicle
from suspscan.errors import DesignError
from suspscan.model.parity_space import (
    _null_rows,
    design_parity_space,
    discretise,
    parity_space_residuals,
    road_decoupling,
    window_matrices,
)
from suspscan.model.quarter_car import lti_model
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road

RATE = 500.0
LAYOUTS = [("sprung", "unsprung"), ("sprung", "deflection"), ("sprung", "unsprung", "deflection")]


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("genesis_coupe")


def discrete_run(vehicle, outputs, n, seed, damping_remainder=True):
    """The ZOH-discretised model (4) at c0, noise-free: random initial state x0, random
    road velocity and a random damping remainder d (or none). Returns y (n, p), x0, dz_r, d."""
    model = lti_model(vehicle, outputs=outputs)
    Ad, Br, Bd = discretise(model, RATE)
    rng = np.random.default_rng(seed)
    x = x0 = rng.normal(size=4) * np.array([0.02, 0.2, 0.005, 0.3])
    dzr = rng.normal(scale=0.1, size=n)
    d = rng.normal(scale=0.1, size=n) if damping_remainder else np.zeros(n)
    y = np.empty((n, len(outputs)))
    for k in range(n):
        y[k] = model.C @ x + model.F_u[:, 0] * d[k]
        x = Ad @ x + Br[:, 0] * dzr[k] + Bd[:, 0] * d[k]
    return y, x0, dzr, d


@pytest.mark.parametrize("outputs", LAYOUTS)
def test_window_equation_holds_on_the_discretised_model(vehicle, outputs):
    y, x0, dzr, d = discrete_run(vehicle, outputs, 40, seed=3)
    s = 6
    mats = window_matrices(lti_model(vehicle, outputs=outputs), RATE, s)
    # Y_k = O x_{k-s} + T_r R_k + T_d D_k on the first window, from the run's x0.
    Y = y[: s + 1].reshape(-1)
    predicted = mats["O"] @ x0 + mats["T_r"] @ dzr[: s + 1] + mats["T_d"] @ d[: s + 1]
    np.testing.assert_allclose(Y, predicted, rtol=0, atol=1e-12 * np.abs(Y).max())


@pytest.mark.parametrize("outputs", LAYOUTS)
def test_road_decoupled_parity_vectors_annihilate_state_and_road(vehicle, outputs):
    """The exact decoupling: w [O, T_r] = 0 gives a residual that is zero to rounding for
    any state and road (d = 0) on the discretised model, and its bias signatures have rank
    p - 1: isolation by exact road decoupling is impossible (the module's finding)."""
    s = 8
    model = lti_model(vehicle, outputs=outputs)
    mats = window_matrices(model, RATE, s)
    N = _null_rows(np.hstack([mats["O"], mats["T_r"]]))
    assert N.shape[0] > 0
    y, _, _, _ = discrete_run(vehicle, outputs, 600, seed=5, damping_remainder=False)
    windows = np.lib.stride_tricks.sliding_window_view(y, (s + 1, len(outputs)))[:, 0].reshape(
        -1, (s + 1) * len(outputs)
    )
    r = windows @ N.T
    assert np.abs(r).max() < 1e-9 * np.abs(y).max()
    dim, rank = road_decoupling(model, RATE, s)
    assert (dim, rank) == (N.shape[0], len(outputs) - 1)


@pytest.mark.parametrize("outputs", LAYOUTS)
def test_design_decouples_the_state_and_isolates_every_bias(vehicle, outputs):
    design = design_parity_space(vehicle, RATE, outputs)
    p = len(outputs)
    assert design.weights.shape == (p, p * (design.order + 1))
    np.testing.assert_allclose(design.bias_gain, np.eye(p), atol=1e-9)
    assert design.state_decoupling < 1e-12
    # Zero road and damping remainder: the residual of any initial state is zero to rounding.
    model = lti_model(vehicle, outputs=outputs)
    Ad, _, _ = discretise(model, RATE)
    x = np.array([0.01, -0.1, 0.002, 0.2])
    n = design.order * design.stride + 500
    y = np.empty((n, p))
    for k in range(n):
        y[k] = model.C @ x
        x = Ad @ x
    r = parity_space_residuals(design, y)
    first = design.order * design.stride
    assert np.isnan(r[:first]).all() and not np.isnan(r[first:]).any()
    assert np.abs(r[first:]).max() < 1e-9 * np.abs(y).max() * np.abs(design.weights).sum(axis=1).max()


def test_order_and_ratio_are_reported(vehicle):
    design = design_parity_space(vehicle, RATE)
    assert 2 <= design.order <= 24
    assert design.ratio.shape == (2,) and np.all(design.ratio > 0)
    np.testing.assert_allclose(design.ratio, design.fault_gain / design.disturbance_gain)
    assert design.road_decoupled_rank == 1
    data = design.to_dict()
    assert data["order"] == design.order and data["decoupling"]["road_decoupled_isolates"] is False
    assert data["stride"] == design.stride and design.span_s <= 2.5
    # The chosen (stride, s) has the least worst energy J of the candidates.
    for stride, order in ((1, 6), (10, 24)):
        fixed = design_parity_space(vehicle, RATE, order=order, stride=stride)
        assert (fixed.order, fixed.stride) == (order, stride) and fixed.energy.max() >= design.energy.max()


def test_design_refuses_one_output_and_exact_road_decoupling(vehicle):
    with pytest.raises(DesignError, match="at least two outputs"):
        design_parity_space(vehicle, RATE, ("sprung",))
    with pytest.raises(DesignError, match="bias signatures have rank 1 of 2"):
        design_parity_space(vehicle, RATE, decouple_road=True)


@pytest.fixture(scope="module")
def drive(vehicle):
    return simulate(vehicle, parse_road("iso:C@60"), 30.0, rate=RATE, controller="skyhook", seed=1)


def running_mean(x, n):
    return np.convolve(x, np.ones(n) / n, mode="valid")


@pytest.mark.parametrize("sensor", [0, 1])
def test_a_bias_moves_its_own_residual_only(vehicle, drive, sensor):
    design = design_parity_space(vehicle, RATE)
    healthy = parity_space_residuals(design, drive.measured)
    y = drive.measured.copy()
    y[drive.time_s >= 15.0, sensor] += 0.5
    faulty = parity_space_residuals(design, y)
    settled = drive.time_s >= 15.0 + design.order * design.stride / RATE
    shift = (faulty - healthy)[settled].mean(axis=0)
    assert shift[sensor] == pytest.approx(0.5, abs=1e-6)
    assert abs(shift[1 - sensor]) < 1e-6


def lowpassed(x):
    """The decision's view: the FIO pipeline's 0.5 Hz 2nd-order Butterworth."""
    import scipy.signal

    return scipy.signal.sosfilt(scipy.signal.butter(2, 0.5, fs=RATE, output="sos"), x)


def test_healthy_drive_keeps_the_judged_residual_below_half_the_bias(vehicle, drive):
    """The level a 0.5 m/s^2 bias needs to be seen: the healthy residual, low-passed as
    the decision sees it, below 0.25 m/s^2 on both residuals after the window fills and
    the low-pass settles (5 s). A window of consecutive samples (stride 1) does not get
    there: its road leak, low-passed, is of the order of the bias itself."""
    design = design_parity_space(vehicle, RATE)
    settled = drive.time_s >= 5.0
    r = np.nan_to_num(parity_space_residuals(design, drive.measured))
    peaks = [np.abs(lowpassed(r[:, i])[settled]).max() for i in range(2)]
    assert max(peaks) < 0.25
    short = design_parity_space(vehicle, RATE, order=24, stride=1)
    r = np.nan_to_num(parity_space_residuals(short, drive.measured))
    assert min(np.abs(lowpassed(r[:, i])[settled]).max() for i in range(2)) > 0.25
