"""The quarter-car model of Section II, one function per equation.

State x = [z_s - z_u, dz_s, z_u - z_r, dz_u] ([m, m/s, m, m/s]); measurements
y = [ddz_s, ddz_u] ([m/s^2]) as in the paper, or any subset of the corner's sensors
[ddz_s, ddz_u, z_s - z_u] (:data:`~suspscan.datatypes.OUTPUTS`; a ride-height sensor
reads the first state); road input dz_r ([m/s]).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import OUTPUTS, SENSORS


@dataclass(frozen=True)
class BilinearModel:
    """The bilinear model (3): dx = A~ x + A_u x c_u + E_r dz_r, y = C~ x + C_u x c_u."""

    A_tilde: np.ndarray  # (4, 4)
    A_u: np.ndarray  # (4, 4), per unit of c_u [1/(N s/m)] scaled into the state units
    C_tilde: np.ndarray  # (2, 4)
    C_u: np.ndarray  # (2, 4)
    E_r: np.ndarray  # (4, 1)


@dataclass(frozen=True)
class LTIModel:
    """The LTI model with bounded uncertainty (4).

    dx = A x + E_u d + E_r dz_r, y = C x + F_u d, with d = Delta G x and |Delta| <= 1.
    ``c0`` and ``c_d`` are the damping midpoint and half-range [N s/m].
    """

    A: np.ndarray  # (4, 4)
    C: np.ndarray  # (p, 4)
    E_u: np.ndarray  # (4, 1)
    F_u: np.ndarray  # (p, 1)
    G: np.ndarray  # (1, 4)
    E_r: np.ndarray  # (4, 1)
    c0: float
    c_d: float
    outputs: tuple[str, ...] = SENSORS
    """The sensors the rows of C and F_u measure, of :data:`~suspscan.datatypes.OUTPUTS`."""


@dataclass(frozen=True)
class FaultModel:
    """The pseudo-actuator sensor-fault model (5)-(7).

    dx = A x + E_aug d_aug + E_f f, y = C x + F_aug d_aug, with
    d_aug = [d, dz_r, df_s, df_u] and f = [-f_s, -f_u] (with p sensors, one fault and one
    fault rate per sensor).
    """

    J: np.ndarray  # (4, p), C J = I; one column per sensor (j_s, j_u for the pair)
    E_f: np.ndarray  # (4, p) = A J
    E_aug: np.ndarray  # (4, 2 + p) = [E_u, E_r, j_s, j_u]
    F_aug: np.ndarray  # (p, 2 + p) = [F_u, 0, 0, 0]
    disturbances: tuple[str, ...] = ("damping", "road_velocity", "fault_rate_sprung", "fault_rate_unsprung")
    """Names of the columns of E_aug and F_aug, the entries of d_aug in (7)."""


DISTURBANCES = ("damping", "road_velocity", "fault_rate_sprung", "fault_rate_unsprung")
"""Names of the columns of E_aug and F_aug of the paper's two accelerometers, the entries
of d_aug in (7)."""


def _acceleration_rows(vehicle: Vehicle, damping: float) -> np.ndarray:
    """Rows 2 and 4 of the state matrix: the body and wheel accelerations (1)-(2)."""
    ms, mu = vehicle.sprung_mass, vehicle.unsprung_mass
    ks, kt = vehicle.spring_stiffness, vehicle.tire_stiffness
    return np.array(
        [
            [-ks / ms, -damping / ms, 0.0, damping / ms],
            [ks / mu, damping / mu, -kt / mu, -damping / mu],
        ]
    )


def _state_matrix(vehicle: Vehicle, damping: float) -> np.ndarray:
    rows = _acceleration_rows(vehicle, damping)
    return np.array([[0.0, 1.0, 0.0, -1.0], rows[0], [0.0, 0.0, 0.0, 1.0], rows[1]])


ROAD_INPUT = np.array([[0.0], [0.0], [-1.0], [0.0]])
"""E_r of (3)-(4): road velocity enters the tire deflection z_u - z_r."""


def bilinear_model(vehicle: Vehicle) -> BilinearModel:
    """The bilinear quarter car (3), with the passive damping c_n in A~ and C~."""
    ms, mu = vehicle.sprung_mass, vehicle.unsprung_mass
    A_tilde = _state_matrix(vehicle, vehicle.nominal_damping)
    # (3): c_u multiplies the relative velocity dz_s - dz_u = G x.
    A_u = np.array(
        [
            [0.0, 0.0, 0.0, 0.0],
            [0.0, -1.0 / ms, 0.0, 1.0 / ms],
            [0.0, 0.0, 0.0, 0.0],
            [0.0, 1.0 / mu, 0.0, -1.0 / mu],
        ]
    )
    return BilinearModel(
        A_tilde=A_tilde,
        A_u=A_u,
        C_tilde=A_tilde[[1, 3], :].copy(),
        C_u=A_u[[1, 3], :].copy(),
        E_r=ROAD_INPUT.copy(),
    )


def bilinear_derivative(model: BilinearModel, x: np.ndarray, c_u: float, road_velocity: float) -> np.ndarray:
    """dx of (3) for one state ``x`` [4], control damping ``c_u`` [N s/m], road velocity [m/s]."""
    return model.A_tilde @ x + (model.A_u @ x) * c_u + model.E_r[:, 0] * road_velocity


def lti_model(vehicle: Vehicle, damping: float | None = None, outputs: tuple[str, ...] = SENSORS) -> LTIModel:
    """The LTI model (4) at total damping ``damping`` [N s/m], by default c0, measured by
    the sensors ``outputs`` (by default the paper's two accelerometers).

    E_u and F_u carry the bounded remainder c_d (the damping half-range), with
    d = Delta G x and G x the relative velocity. An accelerometer's row of C is its row
    of A and its row of F_u the damping remainder's force on its mass; a ride-height
    sensor's row of C picks the deflection state, and the damper does not feed through
    to it (F_u = 0).
    """
    unknown = [o for o in outputs if o not in OUTPUTS]
    if unknown or not outputs or len(set(outputs)) != len(outputs):
        raise ValueError(f"outputs must be distinct names of {OUTPUTS}, found {outputs}")
    c = vehicle.c0 if damping is None else damping
    ms, mu, cd = vehicle.sprung_mass, vehicle.unsprung_mass, vehicle.c_d
    A = _state_matrix(vehicle, c)
    rows = {"sprung": A[1], "unsprung": A[3], "deflection": np.array([1.0, 0.0, 0.0, 0.0])}
    feedthrough = {"sprung": -cd / ms, "unsprung": cd / mu, "deflection": 0.0}
    return LTIModel(
        A=A,
        C=np.array([rows[o] for o in outputs]),
        E_u=np.array([[0.0], [-cd / ms], [0.0], [cd / mu]]),
        F_u=np.array([[feedthrough[o]] for o in outputs]),
        G=np.array([[0.0, 1.0, 0.0, -1.0]]),
        E_r=ROAD_INPUT.copy(),
        c0=c,
        c_d=cd,
        outputs=tuple(outputs),
    )


def fault_model(model: LTIModel, J: np.ndarray | None = None) -> FaultModel:
    """The pseudo-actuator fault model (6)-(7).

    Parameters
    ----------
    model : LTIModel
        The model (4).
    J : array (4, p), optional
        A right inverse of C (C J = I), one column per sensor (j_s and j_u of (6) for the
        pair). C is p x 4 with p < 4, so J is not unique; the default is the Moore-Penrose
        pseudoinverse pinv(C), the least-norm choice (the paper does not say which J it
        used).
    """
    p = model.C.shape[0]
    J = np.linalg.pinv(model.C) if J is None else np.asarray(J, dtype=float)
    if J.shape != (4, p):
        raise ValueError(f"J must be 4x{p}, found {J.shape}")
    E_f = model.A @ J  # (7)
    E_aug = np.hstack([model.E_u, model.E_r, J])  # (7): [E_u, E_r, j_s, j_u]
    F_aug = np.hstack([model.F_u, np.zeros((p, 1 + p))])
    names = ("damping", "road_velocity", *(f"fault_rate_{o}" for o in model.outputs))
    return FaultModel(J=J, E_f=E_f, E_aug=E_aug, F_aug=F_aug, disturbances=names)
