"""A parity-space residual generator (Chow-Willsky, Gertler) on the LTI quarter car (4).

The comparison method of the paper's references [19] and [20]: a finite window of
measurements is checked against the model by parity vectors, one FIR residual per sensor.

Window equation
---------------
The model (4) at damping c0 is discretised at the log's rate (zero-order hold on the
road velocity dz_r and on the damping remainder d = Delta G x). A window of s + 1 samples,
stacked oldest first, Y_k = [y_{k-s}; ...; y_k] (p (s + 1) rows), obeys

    Y_k = O x_{k-s} + T_r R_k + T_d D_k + T_f F_k,

with O = [C; C A_d; ...; C A_d^s] the observability matrix, T_r and T_d the lower block
Toeplitz matrices of the road and of the damping remainder (Markov parameters
C A_d^(i-j-1) B_d, and F_u on the diagonal for d), and T_f = [t_1, ..., t_p] where
t_j = 1_(s+1) (x) e_j is a bias on sensor j held constant over the window. A parity
vector w (1 x p (s + 1)) with w O = 0 gives the residual r_k = w Y_k, free of the unknown
state.

Why the road is attenuated, not decoupled
-----------------------------------------
Decoupling the road exactly as well (w [O, T_r] = 0) leaves, for every layout of the
quarter car, bias signatures w T_f of rank p - 1, not p: a steady vertical acceleration
of the road (a vertical curve) moves the whole corner uniformly, and every sensor reads
it like a bias (b, b for the two accelerometers, b and -m_s b / k_s for a body
accelerometer and a ride-height sensor). So no road-decoupled parity vector answers one
sensor's bias and not the others': a dedicated (structured) residual per sensor does not
exist. :func:`road_decoupling` computes this check and :func:`design_parity_space`
reports it (``road_decoupled_rank``); ``decouple_road=True`` asks for exact road
decoupling and raises :class:`~suspscan.errors.DesignError` with that reason.

The isolating design therefore decouples exactly what it can, the unknown initial state
(w O = 0) and the other sensors' biases (w t_j = 0, j != i: isolation), scales the own
bias to one (w t_i = 1: the residual reads in the sensor's units, m/s^2 or m, of
equivalent bias), and among those w minimises the disturbance energy over the band,

    min w (Q_d + Q_n) w^T  subject to  w [O, T_f] = [0, e_i],

the Rayleigh-quotient form of the H-/H-inf criterion of the FIO (14)-(15): with the
fault gain fixed, maximise (w t_i)^2 / (w (Q_d + Q_n) w^T). Q_d is the frequency-domain
form: the mean over ``band_frequencies(band_hz)`` of g(w) g(w)^H, where g stacks the
continuous responses G(jw) of (4) from road velocity and damping remainder (the two
disturbances of the FIO's G_rd, with unit weights as there) at the window's sample
delays, exp(-jw (s - k) T) G(jw). The frequency form is exact for sampled sinusoids
whatever the signal does between samples, where a windowed time-domain T_d T_d^T carries
the zero-order-hold assumption into the weighting. Q_n = diag(sigma_j^2) (x) I is the
white sensor noise per sample, which keeps the weights bounded. The solution is one KKT
linear solve per residual.

Strided windows
---------------
A window of s + 1 consecutive samples at 500 Hz spans a few tens of ms: over that span a
road input and a bias look alike: the raw residual's road leak is hundreds of times a
0.5 m/s^2 bias, and low-passed at 0.5 Hz still of the order of the bias. The window's
samples may instead lie ``stride`` samples apart (the model discretised at stride /
rate), so that the window spans the body's motion; the
residual is still computed at every sample (a dilated FIR). Striding is exact for the
window equation (every sample is one of the log's), it averages nothing, and it keeps the
sensor noise white per window sample.

The design chooses (stride, s) among :data:`STRIDES` x :data:`ORDERS` by the criterion
the KKT solve minimises, the disturbance and noise energy per unit of the own bias,
J_i = w_i (Q_d + Q_n) w_i^T (the H2 form of the FIO's H-/H-inf index for a bias: the own
fault's gain is fixed to one), taking the design with the least worst J_i. The
``ratio`` reported is the FIO's index for the chosen FIR residual: the least gain over the
band from sensor i's fault to residual i (H-) over the largest gain from (dz_r, d) to it
(H-inf).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import scipy.signal

from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import SENSORS
from suspscan.errors import DesignError
from suspscan.model.observer import band_frequencies, transfer
from suspscan.model.quarter_car import LTIModel, lti_model

ORDERS = (2, 3, 4, 6, 8, 12, 16, 24)
"""Candidate orders s searched when none is given (windows of 3-25 samples)."""
STRIDES = (1, 2, 5, 10, 25, 50)
"""Candidate spacings of the window's samples searched when none is given. [samples]"""
DECISION_LOWPASS_HZ = 0.5
"""The low-pass the residuals are judged through by default: the FIO's feature pipeline's. [Hz]"""
MAX_SPAN_S = 2.5
"""Longest window searched, s x stride / rate: the residual answers a bias this late. [s]"""
NOISE_DENSITY = {"sprung": 0.01, "unsprung": 0.06, "deflection": 1e-4}
"""Sensor noise density used for Q_n when the vehicle gives none: the accelerometers'
noise limits [m/s^2/sqrt(Hz)], a ride-height sensor [m/sqrt(Hz)]."""
BAND_POINTS = 200
"""Frequencies of the band in Q_d and in the reported ratio."""


@dataclass(frozen=True)
class ParitySpace:
    """A designed parity-space residual generator.

    Attributes
    ----------
    outputs : tuple[str, ...]
        The sensor of each measurement and residual, of :data:`~suspscan.datatypes.OUTPUTS`.
    sample_rate : float
        Rate the window is designed for. [Hz]
    order : int
        s: each residual uses the last s + 1 samples of every output.
    weights : array (p, p (s + 1))
        Row i is residual i's parity vector on the window [y_{k-s}; ...; y_k] (oldest
        first, p outputs per sample), scaled so that a constant bias on sensor i reads 1
        on residual i and 0 on the others. [-, or the ratio of the units]
    ratio : array (p,)
        Fault-to-disturbance ratio per residual over ``band_hz``: H- of the own fault
        over H-inf of (road velocity, damping remainder). [-, (m/s^2)/(m/s) per m/s^2]
    band_hz : tuple[float, float]
        Band of the ratio. [Hz]
    fault_gain, disturbance_gain : arrays (p,)
        H- and H-inf of ``ratio``.
    noise_gain : array (p,)
        Residual noise rms per unit of white sensor noise in Q_n. [-]
    state_decoupling : float
        max |W O| relative to max |W| |O|: the unknown state's reach, ~1e-12. [-]
    road_decoupled_rank : int
        Rank of the bias signatures left when the road is decoupled exactly as well;
        p - 1 for the quarter car, so exact road decoupling cannot isolate.
    """

    outputs: tuple[str, ...]
    sample_rate: float
    order: int
    weights: np.ndarray
    ratio: np.ndarray
    band_hz: tuple[float, float]
    fault_gain: np.ndarray = field(default_factory=lambda: np.zeros(0))
    disturbance_gain: np.ndarray = field(default_factory=lambda: np.zeros(0))
    noise_gain: np.ndarray = field(default_factory=lambda: np.zeros(0))
    state_decoupling: float = 0.0
    road_decoupled_rank: int = 0
    stride: int = 1
    """Spacing of the window's samples: the window spans s x stride samples. [samples]"""
    energy: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """J_i = w_i (Q_d + Q_n) w_i^T per residual, the design criterion. [units^2 per unit bias^2]"""

    @property
    def span_s(self) -> float:
        """The window's length, s x stride / rate. [s]"""
        return self.order * self.stride / self.sample_rate

    @property
    def bias_gain(self) -> np.ndarray:
        """Steady-state gain from a constant sensor bias to the residuals, W T_f (p, p). [-]"""
        p = len(self.outputs)
        return self.weights @ bias_matrix(p, self.order)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict for ``check --json`` [SI units]."""
        p = len(self.outputs)
        return {
            "outputs": list(self.outputs),
            "sample_rate_hz": self.sample_rate,
            "order": self.order,
            "stride": self.stride,
            "span_s": self.span_s,
            "energy": self.energy.tolist(),
            "band_hz": list(self.band_hz),
            "ratio": self.ratio.tolist(),
            "fault_gain": self.fault_gain.tolist(),
            "disturbance_gain": self.disturbance_gain.tolist(),
            "noise_gain": self.noise_gain.tolist(),
            "bias_gain": self.bias_gain.tolist(),
            "decoupling": {
                "state": self.state_decoupling,
                "road": "attenuated",
                "road_decoupled_bias_rank": self.road_decoupled_rank,
                "road_decoupled_isolates": self.road_decoupled_rank == p,
            },
            "weights": self.weights.tolist(),
        }


# ---------------------------------------------------------------- window equation


def discretise(model: LTIModel, sample_rate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A_d, B_r and B_d of (4) by zero-order hold at ``sample_rate`` [Hz]: x_{k+1} = A_d x_k
    + B_r dz_r[k] + B_d d[k]."""
    if not np.isfinite(sample_rate) or sample_rate <= 0:
        raise ValueError(f"sample_rate must be positive, found {sample_rate}")
    p = model.C.shape[0]
    B = np.hstack([model.E_r, model.E_u])
    Ad, Bd, *_ = scipy.signal.cont2discrete((model.A, B, model.C, np.zeros((p, 2))), 1.0 / sample_rate, "zoh")
    return Ad, Bd[:, :1], Bd[:, 1:]


def observability(C: np.ndarray, Ad: np.ndarray, order: int) -> np.ndarray:
    """O = [C; C A_d; ...; C A_d^s], (p (s + 1), n)."""
    blocks = [C]
    for _ in range(order):
        blocks.append(blocks[-1] @ Ad)
    return np.vstack(blocks)


def toeplitz(C: np.ndarray, Ad: np.ndarray, B: np.ndarray, D: np.ndarray, order: int) -> np.ndarray:
    """Lower block Toeplitz matrix of an input over the window: block (i, j) is D for i = j
    and C A_d^(i-j-1) B for i > j; (p (s + 1), m (s + 1))."""
    p, m = D.shape
    markov = [D, *(C @ np.linalg.matrix_power(Ad, k) @ B for k in range(order))]
    T = np.zeros((p * (order + 1), m * (order + 1)))
    for i in range(order + 1):
        for j in range(i + 1):
            T[i * p : (i + 1) * p, j * m : (j + 1) * m] = markov[i - j]
    return T


def bias_matrix(p: int, order: int) -> np.ndarray:
    """T_f = [t_1, ..., t_p], t_j = 1_(s+1) (x) e_j: a bias per sensor held over the window."""
    return np.tile(np.eye(p), (order + 1, 1))


def window_matrices(model: LTIModel, sample_rate: float, order: int) -> dict[str, np.ndarray]:
    """O, T_r, T_d and T_f of the window equation Y_k = O x + T_r R + T_d D + T_f F."""
    Ad, Br, Bd = discretise(model, sample_rate)
    p = model.C.shape[0]
    return {
        "O": observability(model.C, Ad, order),
        "T_r": toeplitz(model.C, Ad, Br, np.zeros((p, 1)), order),
        "T_d": toeplitz(model.C, Ad, Bd, model.F_u, order),
        "T_f": bias_matrix(p, order),
    }


def _null_rows(M: np.ndarray) -> np.ndarray:
    """Rows w spanning {w : w M = 0}, orthonormal, with a rank tolerance relative to |M|."""
    return scipy.linalg.null_space(M.T, rcond=1e-10).T


def road_decoupling(model: LTIModel, sample_rate: float, order: int) -> tuple[int, int]:
    """The exact road decoupling check: (dimension of {w : w [O, T_r] = 0}, rank of the
    bias signatures w T_f over that space). Dedicated isolation needs the rank to be p."""
    mats = window_matrices(model, sample_rate, order)
    N = _null_rows(np.hstack([mats["O"], mats["T_r"]]))
    if N.shape[0] == 0:
        return 0, 0
    S = N @ mats["T_f"]
    sv = np.linalg.svd(S, compute_uv=False)
    return N.shape[0], int(np.sum(sv > 1e-8 * np.sqrt(order + 1)))


# ---------------------------------------------------------------- design


def _band_responses(
    model: LTIModel, sample_rate: float, order: int, band_hz: tuple[float, float], lowpass_hz: float | None = None
) -> tuple:
    """g(w) (n_w, p (s+1), 2) of (dz_r, d) over the window, and the delay phases (n_w, s+1).
    With ``lowpass_hz``, g is weighted by the gain of the decision's 2nd-order Butterworth
    low-pass at that corner [Hz]."""
    p = model.C.shape[0]
    w = band_frequencies(band_hz, BAND_POINTS)
    B = np.hstack([model.E_r, model.E_u])
    D = np.hstack([np.zeros((p, 1)), model.F_u])
    G = transfer(model.A, B, model.C, D, 1j * w)  # (n_w, p, 2), continuous (4)
    k = np.arange(order + 1)
    phase = np.exp(-1j * np.outer(w, (order - k) / sample_rate))  # sample k of the window
    g = (phase[:, :, None, None] * G[:, None]).reshape(len(w), p * (order + 1), 2)
    if lowpass_hz is not None:
        g = g / np.sqrt(1.0 + (w / (2 * np.pi * lowpass_hz)) ** 4)[:, None, None]
    return g, phase


def _design_order(
    model: LTIModel,
    sample_rate: float,
    order: int,
    band_hz: tuple[float, float],
    sigma: np.ndarray,
    lowpass_hz: float | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Weights (p, p (s+1)), ratio, H-, H-inf, noise gain and energy J of one order s."""  # fmt: skip
    p = model.C.shape[0]
    n = p * (order + 1)
    obs = observability(model.C, scipy.linalg.expm(model.A / sample_rate), order)
    Tf = bias_matrix(p, order)
    g, phase = _band_responses(model, sample_rate, order, band_hz, lowpass_hz)
    Qd = np.einsum("kai,kbi->ab", g, g.conj()).real / len(g)
    noise = np.tile(sigma**2, order + 1)
    if lowpass_hz is not None:
        # White noise reaches the decision through the low-pass's noise bandwidth
        # (1.11 f_c for the 2nd-order Butterworth) of the window's Nyquist band.
        noise = noise * min(1.0, 2.22 * lowpass_hz / sample_rate)
    Q = Qd + np.diag(noise)
    constraints = np.hstack([obs, Tf])  # w [O, T_f] = [0, e_i]
    c = constraints.shape[1]
    kkt = np.block([[2 * Q, constraints], [constraints.T, np.zeros((c, c))]])
    rhs = np.zeros((n + c, p))
    rhs[n + obs.shape[1] :, :] = np.eye(p)
    try:
        sol = np.linalg.solve(kkt, rhs)
    except np.linalg.LinAlgError as err:
        raise DesignError(f"parity space of order {order}: the constraints w [O, T_f] = [0, e_i] are singular") from err
    W = sol[:n].T
    if not np.allclose(W @ constraints, np.hstack([np.zeros((p, obs.shape[1])), np.eye(p)]), atol=1e-6):
        raise DesignError(f"parity space of order {order}: no parity vector isolates every sensor")
    hinf = np.linalg.norm(np.einsum("ia,kab->kib", W, g), axis=2).max(axis=0)
    own = np.stack([W[i, i::p] for i in range(p)])  # (p, s+1): residual i on sensor i
    hminus = np.abs(phase @ own.T).min(axis=0)
    energy = np.einsum("ia,ab,ib->i", W, Q, W)
    return W, hminus / hinf, hminus, hinf, np.sqrt((W**2) @ noise) / np.sqrt(noise.max()), energy


def _noise_sigma(vehicle: Vehicle, outputs: tuple[str, ...], sample_rate: float) -> np.ndarray:
    """White sensor noise per sample [SI]: density x sqrt(rate / 2)."""
    density = dict(NOISE_DENSITY)
    density["sprung"], density["unsprung"] = vehicle.sprung_noise_limit, vehicle.unsprung_noise_limit
    return np.array([density[o] for o in outputs]) * np.sqrt(sample_rate / 2)


def design_parity_space(
    vehicle: Vehicle,
    sample_rate: float,
    outputs: tuple[str, ...] = SENSORS,
    order: int | None = None,
    decouple_road: bool = False,
    stride: int | None = None,
    lowpass_hz: float | None = DECISION_LOWPASS_HZ,
) -> ParitySpace:
    """Design one isolating parity residual per sensor for ``vehicle`` measured by
    ``outputs`` at ``sample_rate`` [Hz]; see the module docstring for the method.

    Parameters
    ----------
    order : int, optional
        s; by default chosen with the stride by the least worst energy J_i.
    decouple_road : bool
        Ask for exact road decoupling (w T_r = 0) as well; the quarter car never allows it
        with isolation, and the DesignError says why.
    stride : int, optional
        Spacing of the window's samples; by default chosen among :data:`STRIDES`.
    lowpass_hz : float or None
        The low-pass the residual is judged through [Hz]: the band's disturbances and the
        noise are weighted by its gain in Q_d and Q_n (None: unweighted).

    Raises
    ------
    DesignError
        Fewer than two outputs, no isolating parity vector at the order, or
        ``decouple_road`` (isolation impossible).
    """
    outputs = tuple(outputs)
    if len(outputs) < 2:
        raise DesignError(
            f"parity space needs at least two outputs to isolate a sensor, found {list(outputs)}: with one sensor "
            "the unknown road input explains any measurement"
        )
    if order is not None and order < 1:
        raise DesignError(f"parity space order s must be at least 1, found {order}")
    if stride is not None and stride < 1:
        raise DesignError(f"parity space stride must be at least 1 sample, found {stride}")
    key = (
        (vehicle.sprung_mass, vehicle.unsprung_mass, vehicle.spring_stiffness, vehicle.tire_stiffness),
        (vehicle.c0, vehicle.c_d, vehicle.sprung_noise_limit, vehicle.unsprung_noise_limit),
        tuple(vehicle.band_hz),
        float(sample_rate),
        outputs,
        order,
        stride,
        lowpass_hz,
    )
    if decouple_road or key not in _DESIGNS:
        _DESIGNS[key] = _design(vehicle, float(sample_rate), outputs, order, decouple_road, stride, lowpass_hz)
    return _DESIGNS[key]


_DESIGNS: dict[tuple, ParitySpace] = {}
"""Designs by plant, damping, noise, band, rate, outputs, order, stride and low-pass."""


def _design(
    vehicle: Vehicle, sample_rate: float, outputs: tuple[str, ...], order: int | None, decouple: bool,
    stride: int | None, lowpass_hz: float | None,
) -> ParitySpace:  # fmt: skip
    band = tuple(vehicle.band_hz)
    model = lti_model(vehicle, outputs=outputs)
    p = len(outputs)
    orders = ORDERS if order is None else (order,)
    strides = STRIDES if stride is None else (stride,)
    check_order = orders[-1]
    dim, rank = road_decoupling(model, sample_rate, check_order)
    if decouple:
        raise DesignError(
            f"parity space of {', '.join(outputs)}: with the road decoupled exactly (w [O, T_r] = 0, s = "
            f"{check_order}: {dim} parity vectors) the bias signatures have rank {rank} of {p}: a steady road "
            "acceleration (a vertical curve) reads like a common bias on every sensor, so no road-decoupled "
            "residual answers one sensor only"
        )
    best = None
    for q in strides:
        rate = sample_rate / q  # the window's own sample rate
        sigma = _noise_sigma(vehicle, outputs, sample_rate)  # per sample of the log: striding averages nothing
        for s in orders:
            if (order is None or stride is None) and s * q / sample_rate > MAX_SPAN_S:
                continue
            try:
                result = _design_order(model, rate, s, band, sigma, lowpass_hz)
            except DesignError:
                if order is not None and stride is not None:
                    raise
                continue
            if best is None or result[5].max() < best[2][5].max():
                best = (q, s, result)
    if best is None:
        raise DesignError(f"parity space of {', '.join(outputs)}: no order in {orders} isolates every sensor")
    q, s, (W, ratio, hminus, hinf, noise, energy) = best
    obs = observability(model.C, scipy.linalg.expm(model.A * q / sample_rate), s)
    decoupling = float(np.abs(W @ obs).max() / (np.abs(W).max() * np.abs(obs).max()))
    return ParitySpace(
        outputs=outputs,
        sample_rate=sample_rate,
        order=s,
        weights=W,
        ratio=ratio,
        band_hz=(float(band[0]), float(band[1])),
        fault_gain=hminus,
        disturbance_gain=hinf,
        noise_gain=noise,
        state_decoupling=decoupling,
        road_decoupled_rank=rank,
        stride=q,
        energy=energy,
    )


# ---------------------------------------------------------------- residuals


def parity_space_residuals(design: ParitySpace, y: np.ndarray) -> np.ndarray:
    """The parity residuals r_k = W Y_k along a log, one FIR filter per output.

    Parameters
    ----------
    design : ParitySpace
        The designed generator.
    y : array (N, p)
        The measurements on a uniform grid at ``design.sample_rate``, in the order of
        ``design.outputs``: gravity-free accelerations [m/s^2], a deflection [m].

    Returns
    -------
    array (N, p)
        Residual i in sensor i's units of equivalent bias [m/s^2 or m]; NaN for the first
        s x stride samples, before the window is full.
    """
    y = np.asarray(y, dtype=float)
    p, s, q = len(design.outputs), design.order, design.stride
    if y.ndim != 2 or y.shape[1] != p:
        raise ValueError(f"y must have shape (N, {p}), found {y.shape}")
    r = np.zeros((len(y), p))
    for i in range(p):
        for j in range(p):
            # Window sample k (oldest first) is lag (s - k) x stride: a dilated FIR.
            taps = np.zeros(s * q + 1)
            taps[::q] = design.weights[i, j::p][::-1]
            r[:, i] += scipy.signal.oaconvolve(y[:, j], taps)[: len(y)]
    r[: min(s * q, len(y))] = np.nan
    return r
