"""The fault isolation observer (FIO) of Section III-A: design, performance, running.

The observer (8) is ``dxhat = A xhat - L (y - C xhat)``, ``r = V (y - C xhat)``, so the
error dynamics (9) are ``A + L C``. Theorem 1 gives L (11) and V (12) for chosen
eigenvalues Lambda and post gain M; the fault transfer (10) is then diagonal (13).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize
import scipy.signal

from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import SENSORS
from suspscan.errors import DesignError
from suspscan.model.quarter_car import FaultModel, LTIModel, fault_model, lti_model

STEADY_START_S = 0.5
"""The observer starts in the equilibrium of the mean input over this first span. [s]"""

DEFAULT_DISTURBANCES = ("damping", "road_velocity")

"""Channels of d_aug counted in G_rd by default: the damping uncertainty d and the road
velocity dz_r. The fault-rate channels df_s, df_u are part of the fault, not of the
road or the damper, so they are left out unless asked for."""


@dataclass(frozen=True)
class Assumption:
    """One assumption of Theorem 1 and whether the design model meets it."""

    number: int
    name: str
    holds: bool
    detail: str


@dataclass(frozen=True)
class FaultIsolationObserver:
    """A designed FIO (8) for one quarter-car model.

    Attributes
    ----------
    A, C : arrays (4, 4), (p, 4)
        The design model (4), with p sensors (the paper's two accelerometers, p = 2).
    L : array (4, p)
        Observer gain (11).
    V : array (p, p)
        Post filter (12).
    E_f : array (4, p)
        Pseudo-actuator fault matrix (7).
    J : array (4, p)
        The right inverse of C used in E_f = A J.
    eigenvalues : tuple[float, ...]
        Lambda, the assigned eigenvalues, one per sensor. [1/s]
    post_gain : tuple[float, ...]
        Diagonal of M. [-]
    outputs : tuple[str, ...]
        The sensor of each measurement and residual, of :data:`~suspscan.datatypes.OUTPUTS`.
    """

    A: np.ndarray
    C: np.ndarray
    L: np.ndarray
    V: np.ndarray
    E_f: np.ndarray
    J: np.ndarray
    eigenvalues: tuple[float, ...]
    post_gain: tuple[float, ...]
    outputs: tuple[str, ...] = SENSORS

    @property
    def error_dynamics(self) -> np.ndarray:
        """A + L C, the error dynamics of (9)."""
        return self.A + self.L @ self.C

    @property
    def poles(self) -> np.ndarray:
        """Eigenvalues of A + L C, sorted by real part, most negative first. [1/s]"""
        p = np.linalg.eigvals(self.error_dynamics)
        return p[np.argsort(p.real)]

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A_o, B_o, C_o, D_o) of the observer as a filter from y to r.

        From (8): dxhat = (A + L C) xhat - L y and r = V y - V C xhat.
        """
        return self.error_dynamics, -self.L, -self.V @ self.C, self.V.copy()

    def sensor_bias_dc_gain(self) -> np.ndarray:
        """Steady-state gain from a constant sensor bias to the residuals. [-]

        A bias b on y gives r = V (C (-(A + L C))^-1 L + I) b; with Theorem 1 this is
        M Lambda^-1, diagonal with entries m_i / lambda_i.
        """
        Ao, Bo, Co, Do = self.state_space()
        return Co @ np.linalg.solve(-Ao, Bo) + Do

    def fault_transfer(self, s: np.ndarray) -> np.ndarray:
        """G_rf(s) = V C (sI - (A + L C))^-1 E_f of (10) at complex frequencies ``s``.

        Returns an array (len(s), p, p).
        """
        p = self.C.shape[0]
        return transfer(self.error_dynamics, self.E_f, self.V @ self.C, np.zeros((p, p)), s)

    def residuals(self, y: np.ndarray, sample_rate: float, initial: str = "steady") -> np.ndarray:
        """Run the observer on sampled accelerations; see :func:`residuals`."""
        return residuals(self, y, sample_rate, initial)


def transfer(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, s: np.ndarray) -> np.ndarray:
    """C (sI - A)^-1 B + D at every entry of ``s``, batched: (len(s), p, m)."""
    s = np.atleast_1d(s)
    n = A.shape[0]
    pencil = s[:, None, None] * np.eye(n) - A
    return C @ np.linalg.solve(pencil, np.broadcast_to(B, (len(s), *B.shape))) + D


def invariant_zeros(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Finite invariant zeros of a square (A, B, C, D): the finite s where the Rosenbrock
    system matrix [[A - sI, B], [C, D]] loses rank."""
    n, m = B.shape
    p = C.shape[0]
    if p != m:
        raise ValueError("invariant zeros are computed for square systems only")
    system = np.block([[A, B], [C, D]])
    pencil = np.block([[np.eye(n), np.zeros((n, m))], [np.zeros((p, n)), np.zeros((p, m))]])
    # Generalised eigenvalues alpha/beta of the pencil; beta ~ 0 marks an infinite zero.
    alpha, beta = scipy.linalg.eig(system, pencil, right=False, homogeneous_eigvals=True)
    finite = np.abs(beta) > 1e-8 * np.abs(alpha)
    return np.sort_complex(alpha[finite] / beta[finite])


def _rank(M: np.ndarray, scale: float | None = None) -> int:
    """Numerical rank, with singular values below a tolerance relative to ``scale``
    (by default the largest singular value) counted as zero."""
    sv = np.linalg.svd(M, compute_uv=False)
    ref = sv[0] if scale is None else scale
    return int(np.sum(sv > max(M.shape) * np.finfo(float).eps * 1e3 * max(ref, 1e-300)))


MIN_PHASE_TOLERANCE = 1e-9
"""Invariant zeros with real part above -this x max(1, |z|) count as on the axis. [-]"""


def check_assumptions(A: np.ndarray, C: np.ndarray, E_f: np.ndarray) -> list[Assumption]:
    """Assumptions 1-4 of Theorem 1 for the system (A, E_f, C, 0)."""
    n = A.shape[0]
    p = C.shape[0]
    q = E_f.shape[1]
    # 1: PBH test, rank [A - lambda I; C] = n at every eigenvalue of A; it is better
    # conditioned than the observability matrix for a stiff wheel mode.
    unobservable = [lam for lam in np.linalg.eigvals(A) if _rank(np.vstack([A - lam * np.eye(n), C])) < n]
    a1 = Assumption(
        1,
        "(A, C) is observable",
        not unobservable,
        "PBH rank test passes at every eigenvalue of A"
        if not unobservable
        else f"modes at {_fmt_complex(unobservable)} 1/s are not seen by the sensors",
    )
    rank_c = _rank(C)
    a2 = Assumption(
        2,
        "rank C equals the number of measurements",
        rank_c == p,
        f"rank C = {rank_c}, measurements = {p}",
    )
    P = C @ E_f
    rank_p = _rank(P, scale=np.linalg.norm(C, 2) * np.linalg.norm(E_f, 2))
    a3 = Assumption(
        3,
        "rank C E_f equals the number of faults",
        rank_p == q,
        f"rank C E_f = {rank_p}, faults = {q}",
    )
    if rank_p == q and p == q:
        zeros = invariant_zeros(A, E_f, C, np.zeros((p, q)))
        # A zero on the imaginary axis computes as +-1e-16 off it: count it as not in the
        # open left half-plane (the observer's error would not decay through it).
        unstable = zeros[zeros.real >= -MIN_PHASE_TOLERANCE * np.maximum(1.0, np.abs(zeros))]
        a4 = Assumption(
            4,
            "(A, E_f, C, 0) is minimum phase",
            unstable.size == 0,
            f"invariant zeros {_fmt_complex(zeros)} 1/s"
            + ("" if unstable.size == 0 else f"; {_fmt_complex(unstable)} not in the open left half-plane"),
        )
    else:
        a4 = Assumption(4, "(A, E_f, C, 0) is minimum phase", False, "undefined: assumption 3 fails")
    return [a1, a2, a3, a4]


def _fmt_complex(values: np.ndarray | list[complex]) -> str:
    out = []
    for v in values:
        v = complex(v)
        out.append(f"{v.real:.4g}" if abs(v.imag) < 1e-9 * max(1.0, abs(v)) else f"{v.real:.4g}{v.imag:+.4g}j")
    return "[" + ", ".join(out) + "]"


def design_observer(
    model: LTIModel,
    fault: FaultModel,
    eigenvalues: tuple[float, ...] = (-1.0, -0.35),
    post_gain: tuple[float, ...] = (1.0, 1.0),
) -> FaultIsolationObserver:
    """Design the FIO by Theorem 1.

    Parameters
    ----------
    model : LTIModel
        The design model (4), with p sensors.
    fault : FaultModel
        The pseudo-actuator fault model (7), which fixes J.
    eigenvalues : tuple of p floats
        Lambda = diag(lambda_1, ..., lambda_p), all negative. [1/s]
    post_gain : tuple of p floats
        M = diag(m_1, ..., m_p), all non-zero. [-]

    Raises
    ------
    DesignError
        A condition of Theorem 1 fails; the message gives the reason.
    """
    p = model.C.shape[0]
    lam = np.asarray(eigenvalues, dtype=float)
    if lam.shape != (p,) or not np.all(lam < 0):
        count = {1: "one", 2: "two", 3: "three"}.get(p, str(p))
        raise DesignError(f"observer.eigenvalues: Theorem 1 needs {count} negative eigenvalues, found {list(lam)}")
    m = np.asarray(post_gain, dtype=float)
    if m.shape != (p,) or np.any(m == 0):
        raise DesignError(f"observer.post_gain: M must be diagonal with non-zero entries, found {list(m)}")
    failed = [a for a in check_assumptions(model.A, model.C, fault.E_f) if not a.holds]
    if failed:
        reasons = "; ".join(f"assumption {a.number} ({a.name}) fails: {a.detail}" for a in failed)
        raise DesignError(f"Theorem 1 does not apply: {reasons}")
    P = model.C @ fault.E_f
    # P is square and invertible (assumption 3 with as many faults as measurements), so
    # P^dagger = P^-1 and the free terms R, S of (11)-(12) vanish.
    P_inv = np.linalg.inv(P)
    Lam = np.diag(lam)
    L = (fault.E_f @ Lam - model.A @ fault.E_f) @ P_inv  # (11)
    V = np.diag(m) @ P_inv  # (12)
    return FaultIsolationObserver(
        A=model.A,
        C=model.C,
        L=L,
        V=V,
        E_f=fault.E_f,
        J=fault.J,
        eigenvalues=tuple(float(x) for x in lam),
        post_gain=tuple(float(x) for x in m),
        outputs=model.outputs,
    )


def design_for_vehicle(
    vehicle: Vehicle, eigenvalues: tuple[float, float] | None = None
) -> tuple[FaultIsolationObserver, LTIModel, FaultModel]:
    """Design the FIO of a vehicle's two accelerometers at its configured (or the given)
    eigenvalues: the paper's observer."""
    model = lti_model(vehicle)
    fault = fault_model(model)
    fio = design_observer(model, fault, eigenvalues or vehicle.eigenvalues, vehicle.post_gain)
    return fio, model, fault


def output_settings(vehicle: Vehicle, outputs: tuple[str, ...]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Each output's eigenvalue [1/s] and post gain [-]: the config's lambda_1, m_1 for the
    body accelerometer, lambda_2, m_2 for the wheel's, and ``deflection_eigenvalue`` with
    a unit gain for a ride-height sensor."""
    eigenvalue = {"sprung": vehicle.eigenvalues[0], "unsprung": vehicle.eigenvalues[1]}
    gain = {"sprung": vehicle.post_gain[0], "unsprung": vehicle.post_gain[1]}
    eigenvalue["deflection"], gain["deflection"] = vehicle.deflection_eigenvalue, 1.0
    return tuple(eigenvalue[o] for o in outputs), tuple(gain[o] for o in outputs)


_DESIGNS: dict[tuple, tuple[FaultIsolationObserver, LTIModel, FaultModel]] = {}


def design_for_outputs(
    vehicle: Vehicle, outputs: tuple[str, ...]
) -> tuple[FaultIsolationObserver, LTIModel, FaultModel]:
    """Design the FIO of a corner measured by ``outputs`` (any of
    :data:`~suspscan.datatypes.OUTPUTS`), at each output's configured eigenvalue.

    The two accelerometers give the paper's observer (J = pinv(C)). Another set may need
    another right inverse J of C for Theorem 1 to apply: a ride-height sensor reads a
    position, so with J = pinv(C) its pseudo-actuator fault reaches it through two
    integrations and C E_f loses rank (assumption 3); with both accelerometers and a
    ride-height sensor the same happens. :func:`theorem_1_inverse` then picks one.

    Raises
    ------
    DesignError
        No right inverse meets Theorem 1, or the settings are invalid.
    """
    eigenvalues, post_gain = output_settings(vehicle, outputs)
    plant = (vehicle.sprung_mass, vehicle.unsprung_mass, vehicle.spring_stiffness, vehicle.tire_stiffness)
    key = (plant, vehicle.nominal_damping, vehicle.control_damping, tuple(outputs), eigenvalues, post_gain)
    key += (vehicle.band_hz,)
    if key not in _DESIGNS:
        model = lti_model(vehicle, outputs=tuple(outputs))
        J = theorem_1_inverse(model, eigenvalues, post_gain, vehicle.band_hz)
        fault = fault_model(model, J)
        _DESIGNS[key] = (design_observer(model, fault, eigenvalues, post_gain), model, fault)
    return _DESIGNS[key]


J_STARTS = 24
"""Seeded random starts per scale of the search for J in :func:`theorem_1_inverse`."""


def theorem_1_inverse(
    model: LTIModel, eigenvalues: tuple[float, ...], post_gain: tuple[float, ...], band_hz: tuple[float, float]
) -> np.ndarray:
    """A right inverse J of C (C J = I) for which Theorem 1 applies, the best by the index.

    J = pinv(C) where Theorem 1 applies with it (the paper's two accelerometers). Else J
    = pinv(C) + N W, with N a basis of the null space of C, so that C J = I for every W;
    W is chosen to maximise the worst residual's H-/H-infinity ratio (14)-(15) among
    those for which assumptions 3 and 4 hold: seeded random starts at four scales, the
    best polished by Nelder-Mead. G_rf (13) is M (sI - Lambda)^-1 whatever J is, so
    this minimises the road's and the damper's reach into the residuals.
    """
    p = model.C.shape[0]
    J0 = np.linalg.pinv(model.C)
    if all(a.holds for a in check_assumptions(model.A, model.C, model.A @ J0)):
        return J0
    N = scipy.linalg.null_space(model.C)
    if N.shape[1] == 0:
        raise DesignError(f"Theorem 1 does not apply to the sensors {', '.join(model.outputs)}, whatever J")

    def cost(w: np.ndarray) -> float:
        J = J0 + N @ w.reshape(N.shape[1], p)
        if not all(a.holds for a in check_assumptions(model.A, model.C, model.A @ J)):
            return np.inf
        fault = fault_model(model, J)
        fio = design_observer(model, fault, eigenvalues, post_gain)
        # The invariant zeros are poles of the error dynamics too (Theorem 1): none may be
        # slower than the slowest assigned eigenvalue, or the residual's start-up and its
        # response to the road would outlast the design's warm-up.
        if np.max(fio.poles.real) > max(eigenvalues) + 1e-9:
            return np.inf
        return -float(performance_index(fio, fault, band_hz, points=40).ratio_residual.min())

    rng = np.random.default_rng(0)
    starts = [rng.normal(scale=scale, size=N.shape[1] * p) for scale in (0.01, 0.1, 1.0, 10.0) for _ in range(J_STARTS)]
    scored = sorted((c, i) for i, w in enumerate(starts) if np.isfinite(c := cost(w)))
    if not scored:
        raise DesignError(
            f"Theorem 1 does not apply to the sensors {', '.join(model.outputs)}: no right inverse J of C found "
            "for which C E_f has full rank and (A, E_f, C, 0) is minimum phase"
        )
    best = scipy.optimize.minimize(cost, starts[scored[0][1]], method="Nelder-Mead", options={"maxiter": 300})
    w = best.x if best.fun <= scored[0][0] else starts[scored[0][1]]
    return J0 + N @ w.reshape(N.shape[1], p)


# ---------------------------------------------------------------- performance index


def index_at(vehicle: Vehicle, eigenvalues: tuple[float, float]) -> PerformanceIndex:
    """The performance index of a vehicle's observer designed at ``eigenvalues``."""
    fio, _, fault = design_for_vehicle(vehicle, eigenvalues)
    return performance_index(fio, fault, vehicle.band_hz)


@dataclass(frozen=True)
class PerformanceIndex:
    """The H- (14) and H-infinity (15) indexes of a design over a band.

    ``h_minus`` and ``h_inf`` are of the whole transfer matrices (smallest singular
    value of G_rf, largest of G_rd); the ``*_residual`` arrays are per residual i (row i
    of G_rf and G_rd), as plotted in Figs. 3-4. ``ratio = h_minus / h_inf``.
    """

    band_hz: tuple[float, float]
    disturbances: tuple[str, ...]
    h_minus: float
    h_inf: float
    ratio: float
    h_minus_residual: np.ndarray  # (p,)
    h_inf_residual: np.ndarray  # (p,)
    ratio_residual: np.ndarray  # (p,)


def disturbance_transfer(
    fio: FaultIsolationObserver, fault: FaultModel, s: np.ndarray, disturbances: tuple[str, ...] = DEFAULT_DISTURBANCES
) -> np.ndarray:
    """G_rd(s) from the chosen entries of d_aug to r, from (9):
    V C (sI - (A + L C))^-1 (E_aug + L F_aug) + V F_aug. Returns (len(s), p, k)."""
    unknown = [d for d in disturbances if d not in fault.disturbances]
    if unknown:
        raise ValueError(f"unknown disturbance channels {unknown}; choose from {fault.disturbances}")
    cols = [fault.disturbances.index(d) for d in disturbances]
    B = (fault.E_aug + fio.L @ fault.F_aug)[:, cols]
    D = (fio.V @ fault.F_aug)[:, cols]
    return transfer(fio.error_dynamics, B, fio.V @ fio.C, D, s)


def band_frequencies(band_hz: tuple[float, float], points: int = 200) -> np.ndarray:
    """Logarithmically spaced angular frequencies over a band. [rad/s]"""
    return 2 * np.pi * np.logspace(np.log10(band_hz[0]), np.log10(band_hz[1]), points)


def performance_index(
    fio: FaultIsolationObserver,
    fault: FaultModel,
    band_hz: tuple[float, float] = (0.2, 20.0),
    disturbances: tuple[str, ...] = DEFAULT_DISTURBANCES,
    points: int = 200,
) -> PerformanceIndex:
    """H- of G_rf (14), H-infinity of G_rd (15) and their ratio over ``band_hz`` [Hz]."""
    s = 1j * band_frequencies(band_hz, points)
    grf = fio.fault_transfer(s)
    grd = disturbance_transfer(fio, fault, s, disturbances)
    sv_f = np.linalg.svd(grf, compute_uv=False)
    sv_d = np.linalg.svd(grd, compute_uv=False)
    h_minus = float(sv_f[:, -1].min())
    h_inf = float(sv_d[:, 0].max())
    diagonal = np.arange(grf.shape[1])
    hm_i = np.abs(grf[:, diagonal, diagonal]).min(axis=0)
    hi_i = np.linalg.norm(grd, axis=2).max(axis=0)
    return PerformanceIndex(
        band_hz=(float(band_hz[0]), float(band_hz[1])),
        disturbances=tuple(disturbances),
        h_minus=h_minus,
        h_inf=h_inf,
        ratio=h_minus / h_inf,
        h_minus_residual=hm_i,
        h_inf_residual=hi_i,
        ratio_residual=hm_i / hi_i,
    )


@dataclass(frozen=True)
class EigenvalueSearch:
    """The H-/H-infinity ratio of each residual over a grid of (lambda_1, lambda_2).

    ``ratio[k, i, j]`` is the ratio of residual k at lambda_1 = grid[i], lambda_2 =
    grid[j]; NaN where Theorem 1 does not apply. ``best`` maximises the worse of the two
    residuals' ratios.
    """

    grid: np.ndarray  # (n,) candidate eigenvalues [1/s], negative
    ratio: np.ndarray  # (2, n, n)
    h_minus: np.ndarray  # (2, n, n)
    h_inf: np.ndarray  # (2, n, n)
    best: tuple[float, float]
    band_hz: tuple[float, float]
    disturbances: tuple[str, ...]


def search_eigenvalues(
    vehicle: Vehicle,
    grid: np.ndarray | None = None,
    disturbances: tuple[str, ...] = DEFAULT_DISTURBANCES,
    points: int = 120,
) -> EigenvalueSearch:
    """Evaluate the index of each residual on a grid of eigenvalues (Figs. 3-4).

    ``grid`` holds the candidate eigenvalues [1/s], by default 31 points from -0.1 to
    -10 (residual time constants of 0.1-10 s). On the quarter car the band index of
    residual k depends almost only on lambda_k and rises slowly with |lambda_k|, so the
    best point of a grid tends to its fast edge: bound the grid by the fastest
    response the sensor noise allows.
    """
    grid = -np.logspace(-1, 1, 31) if grid is None else np.asarray(grid, dtype=float)
    model = lti_model(vehicle)
    fault = fault_model(model)
    n = len(grid)
    shape = (2, n, n)
    h_minus, h_inf = np.full(shape, np.nan), np.full(shape, np.nan)
    for i, l1 in enumerate(grid):
        for j, l2 in enumerate(grid):
            try:
                fio = design_observer(model, fault, (l1, l2), vehicle.post_gain)
            except DesignError:
                continue
            idx = performance_index(fio, fault, vehicle.band_hz, disturbances, points)
            h_minus[:, i, j] = idx.h_minus_residual
            h_inf[:, i, j] = idx.h_inf_residual
    ratio = h_minus / h_inf
    worst = np.nanmin(ratio, axis=0)
    i, j = np.unravel_index(np.nanargmax(worst), worst.shape)
    return EigenvalueSearch(
        grid=grid,
        ratio=ratio,
        h_minus=h_minus,
        h_inf=h_inf,
        best=(float(grid[i]), float(grid[j])),
        band_hz=vehicle.band_hz,
        disturbances=tuple(disturbances),
    )


# ---------------------------------------------------------------- residual generation


@dataclass(frozen=True)
class DiscreteObserver:
    """The observer discretised exactly for inputs linear between samples (first-order
    hold), in complex Schur coordinates so that it runs as a cascade of first-order
    recursions, each one call of :func:`scipy.signal.lfilter`.

    In the shifted state xi[k] = x[k] - Gamma_2 u[k] it reads
    xi[k+1] = Phi xi[k] + B u[k], r[k] = C xi[k] + D u[k], and with the unitary Schur
    basis Z (Phi = Z T Z^H, T upper triangular) w = Z^H xi.
    """

    T: np.ndarray  # (n, n) upper triangular, real or complex
    Z: np.ndarray  # (n, n) orthogonal or unitary
    B: np.ndarray  # (n, m) in the shifted state
    C: np.ndarray  # (p, n)
    D: np.ndarray  # (p, m)
    Gamma_2: np.ndarray  # (n, m)
    sample_rate: float


def discretize(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray, sample_rate: float) -> DiscreteObserver:
    """Exact first-order-hold discretisation of (A, B, C, D) at ``sample_rate`` [Hz]."""
    if not np.isfinite(sample_rate) or sample_rate <= 0:
        raise ValueError(f"sample_rate must be positive, found {sample_rate}")
    n, m = B.shape
    dt = 1.0 / sample_rate
    # expm of [[A dt, B dt, 0], [0, 0, I], [0, 0, 0]] gives Phi, Gamma_1 and Gamma_2:
    # x[k+1] = Phi x[k] + Gamma_1 u[k] + Gamma_2 (u[k+1] - u[k]).
    block = np.zeros((n + 2 * m, n + 2 * m))
    block[:n, :n] = A * dt
    block[:n, n : n + m] = B * dt
    block[n : n + m, n + m :] = np.eye(m)
    e = scipy.linalg.expm(block)
    phi, gamma_1, gamma_2 = e[:n, :n], e[:n, n : n + m], e[:n, n + m :]
    B_xi = gamma_1 - gamma_2 + phi @ gamma_2
    # Real Schur form when every eigenvalue is real (no 2x2 blocks), so the cascade runs
    # in real arithmetic; otherwise the complex Schur form.
    T, Z = scipy.linalg.schur(phi, output="real")
    if np.any(np.abs(np.diag(T, -1)) > 0):
        T, Z = scipy.linalg.rsf2csf(T, Z)
    return DiscreteObserver(
        T=T,
        Z=Z,
        B=B_xi,
        C=C,
        D=D + C @ gamma_2,
        Gamma_2=gamma_2,
        sample_rate=float(sample_rate),
    )


RUN_BLOCK = 1 << 18
"""Samples the observer runs over at a time, its state carried from block to block: the
Schur states of an hour at 1 kHz held 115 MB at once. [-]"""


def run_discrete(sys: DiscreteObserver, u: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
    """Run a :class:`DiscreteObserver` over inputs ``u`` (N, m) from state ``x0``.

    Returns the outputs (N, p). Each Schur state is a first-order recursion driven by
    the input and the states below it, so each block of the run is n lfilter calls,
    each started from where the last block left its state (:class:`DiscreteRun`).
    """
    u = np.asarray(u, dtype=float)
    run = DiscreteRun(sys, u[0] if len(u) else np.zeros(sys.B.shape[1]), x0)
    out = np.empty((len(u), sys.C.shape[0]))
    for a in range(0, len(u), RUN_BLOCK):
        ub = u[a : a + RUN_BLOCK]
        # The feedthrough a block at a time, as a streamed run adds it (a one-row product
        # takes numpy's vector path, whose last bit can differ from a whole product's).
        out[a : a + RUN_BLOCK] = run.block(ub) + ub @ sys.D.T
    return out


class DiscreteRun:
    """:func:`run_discrete` a block at a time, with the Schur states carried between
    blocks: the same outputs bit for bit when the blocks are those of ``run_discrete``
    (``RUN_BLOCK`` samples from the first; the block partition changes the rounding).
    ``block`` returns the outputs without the feedthrough ``u @ D.T``."""

    def __init__(self, sys: DiscreteObserver, u0: np.ndarray, x0: np.ndarray | None = None) -> None:
        self.sys = sys
        n = sys.T.shape[0]
        x0 = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float)
        self.Zh = sys.Z.conj().T
        self.drive = (self.Zh @ sys.B).T
        self.readout = (sys.C @ sys.Z).T
        self.state = self.Zh @ (x0 - sys.Gamma_2 @ u0)  # the Schur states at the block's first sample

    def block(self, ub: np.ndarray) -> np.ndarray:
        sys, state = self.sys, self.state
        n = sys.T.shape[0]
        # (n, L): the input drive of each Schur state. (L, m) @ (m, n) and one transposed
        # copy: a product with ub.T reads it across its rows, several times slower.
        w = np.ascontiguousarray((ub @ self.drive).T)
        following = state.copy()
        for k in range(n - 1, -1, -1):
            forcing = w[k] + sys.T[k, k + 1 :] @ w[k + 1 :] if k < n - 1 else w[k]
            t_kk = sys.T[k, k]
            # w_k[i+1] = t_kk w_k[i] + forcing[i]; lfilter yields w_k[1:], w_k[0] is the state.
            shifted, _ = scipy.signal.lfilter([1.0], [1.0, -t_kk], forcing, zi=[t_kk * state[k]])
            w[k, 0] = state[k]
            w[k, 1:] = shifted[:-1]
            following[k] = shifted[-1]
        self.state = following
        y = w.T @ self.readout  # (L, p), in row order for what follows
        return y.real if np.iscomplexobj(y) else y


START_FIT_STEP_S = 0.25  # the start fit is tried every this long [s]
START_FIT_MIN_S = 1.0  # ... from this long, past the fast modes and one window [s]
START_SETTLED = 0.05  # the fit has settled when two fits 0.5 s apart differ by less [m/s^2 of bias]


def start_from_data(
    fio: FaultIsolationObserver, y: np.ndarray, sample_rate: float, max_s: float
) -> tuple[np.ndarray, float | None]:
    """A data-driven initial state for the observer, and when it can be trusted.

    Started in the equilibrium of its first input, the observer still carries the
    unknown start-up error e0 = x - xhat: on a rough road r2 begins 0.4-2 m/s^2 off and
    decays as exp(lambda_2 t) (9). The residuals are linear in the initial state, so
    r(t) = r_steady(t) - V C Phi(t) delta, and delta is fitted by least squares over the
    first T seconds, jointly for all residuals, with one constant per residual besides
    (a bias present from the start is a constant, not a decaying mode, and survives the
    fit). The fit is tried every ``START_FIT_STEP_S`` from ``START_FIT_MIN_S``, with only
    the data up to T; it has settled at the first T at which it predicts the residuals,
    in m/s^2 of bias, within ``START_SETTLED`` of the fit 0.5 s earlier. Returns the
    initial state and that T [s], or the equilibrium start and None when no fit settles
    within ``max_s`` [s].
    """
    y = np.asarray(y, dtype=float)
    Ao, Bo, Co, Do = fio.state_space()
    x_steady = _steady_state(Ao, Bo, y, sample_rate)
    n = min(len(y), int(round(max_s * sample_rate)) + 1)
    if n < START_FIT_MIN_S * sample_rate:
        return x_steady, None
    sys = discretize(Ao, Bo, Co, Do, sample_rate)
    r = run_discrete(sys, y[:n], x_steady) / np.diag(fio.sensor_bias_dc_gain())
    # Psi[i] = V C Phi^i in m/s^2 of bias: how each initial-state entry shows in r.
    phi = scipy.linalg.expm(Ao / sample_rate)
    p = Co.shape[0]
    psi = np.empty((n, p, Ao.shape[0]))
    psi[0] = (fio.V @ fio.C) / np.diag(fio.sensor_bias_dc_gain())[:, None]
    done, power = 1, phi  # power = Phi^done: each pass doubles the rows filled
    while done < n:
        k = min(done, n - done)
        psi[done : done + k] = psi[:k] @ power
        done, power = done + k, power @ power
    fits: dict[int, np.ndarray] = {}
    lag = int(round(0.5 / START_FIT_STEP_S))
    for j, T in enumerate(np.arange(0.5, n / sample_rate + 1e-9, START_FIT_STEP_S)):
        m = int(round(T * sample_rate))
        X = np.zeros((p * m, Ao.shape[0] + p))
        for k in range(p):
            X[k * m : (k + 1) * m, : Ao.shape[0]] = psi[:m, k]
            X[k * m : (k + 1) * m, Ao.shape[0] + k] = 1.0
        coef = np.linalg.lstsq(X, r[:m].T.reshape(-1), rcond=None)[0]
        fits[j] = coef[: Ao.shape[0]]
        if T >= START_FIT_MIN_S - 1e-9 and j - lag in fits:
            change = psi[m - 1] @ (fits[j] - fits[j - lag])
            if np.all(np.abs(change) < START_SETTLED):
                # r = -V C xhat + V y (8): starting at x_steady + delta moves r by
                # -V C Phi delta, so delta = the fitted coefficients cancels the fit.
                return x_steady + fits[j], float(T)
    return x_steady, None


def _steady_state(Ao: np.ndarray, Bo: np.ndarray, y: np.ndarray, sample_rate: float) -> np.ndarray:
    """The observer's equilibrium for the mean of the first ``STEADY_START_S`` of y."""
    head = y[: max(1, int(round(STEADY_START_S * sample_rate)))]
    return np.linalg.solve(-Ao, Bo @ head.mean(axis=0))


def residuals(
    fio: FaultIsolationObserver, y: np.ndarray, sample_rate: float, initial: str | np.ndarray = "steady"
) -> np.ndarray:
    """The residuals r = [r1, r2] of the FIO (8) for sampled accelerations.

    Parameters
    ----------
    fio : FaultIsolationObserver
        The designed observer.
    y : array (N, p)
        The observer's measurements on a uniform grid, in the order of ``fio.outputs``:
        gravity-free accelerations [a_s, a_u] [m/s^2] (and a deflection [m]).
    sample_rate : float
        Sampling rate of ``y``. [Hz]
    initial : "steady", "zero" or array (4,)
        Initial observer state: the equilibrium for the mean of the first 0.5 s held
        constant (no start-up transient for a vehicle at rest), zero (as
        :func:`scipy.signal.lsim` starts), or a given state (see
        :func:`start_from_data`).

    Returns
    -------
    array (N, p)
        One residual per output, in the order of ``fio.outputs``: r1 (sprung sensor) and
        r2 (unsprung sensor) for the pair. [m/s^2, m for a ride-height sensor]
    """
    y = np.asarray(y, dtype=float)
    p = fio.C.shape[0]
    if y.ndim != 2 or y.shape[1] != p:
        raise ValueError(f"y must have shape (N, {p}), found {y.shape}")
    if len(y) == 0:
        return np.zeros((0, p))
    Ao, Bo, Co, Do = fio.state_space()
    sys = discretize(Ao, Bo, Co, Do, sample_rate)
    if not isinstance(initial, str):
        x0 = np.asarray(initial, dtype=float)
    elif initial == "steady":
        # The equilibrium for the mean of the first 0.5 s: one noisy sample would start
        # the slow residual with a false offset that takes seconds to decay.
        x0 = _steady_state(Ao, Bo, y, sample_rate)
    elif initial == "zero":
        x0 = None
    else:
        raise ValueError(f"initial must be 'steady' or 'zero', found {initial!r}")
    return run_discrete(sys, y, x0)
