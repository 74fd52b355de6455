"""The vehicle check: parameters, findings, Theorem 1 and what the design does.

:func:`check_vehicle` gathers everything ``suspscan check`` shows of one corner into one
:class:`VehicleCheck`; :func:`check_car` checks every corner of a car (a rig is a car of
one corner) and its body, into a :class:`CarCheck`, whose :meth:`~CarCheck.to_dict` is
the ``--json`` output. :func:`design_eigenvalues` is the eigenvalue search of
``suspscan design`` as an :class:`EigenvalueDesign` (``design.json``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import scipy.optimize

from suspscan.config.car import Car, body_findings
from suspscan.config.vehicle import PublishedDesign, Vehicle, plausibility_findings
from suspscan.datatypes import SENSORS, Finding
from suspscan.errors import DesignError, SuspscanError
from suspscan.model.observer import (
    Assumption,
    EigenvalueSearch,
    FaultIsolationObserver,
    PerformanceIndex,
    band_frequencies,
    check_assumptions,
    design_for_outputs,
    design_observer,
    index_at,
    performance_index,
    search_eigenvalues,
    transfer,
)
from suspscan.model.parity_space import ParitySpace, design_parity_space
from suspscan.model.quarter_car import LTIModel, fault_model, lti_model

ISOLATION_TOLERANCE = 0.01
"""Largest off-diagonal sensor-bias gain, relative to the diagonal, that counts as isolating."""
PAPER_EIGENVALUES = (-1.0, -0.35)
"""The paper's Lambda = diag(-1, -0.35) [1/s]."""
DESIGN_RULE = "maximise the worse residual's H-/H-inf ratio over the grid"
PARITY_SAMPLE_RATE = 500.0
"""Rate at which ``check`` designs the parity-space comparison (the simulated logs'). [Hz]"""


@dataclass(frozen=True)
class PublishedComparison:
    """The computed observer against one printed in a publication.

    ``column_error_*`` is the relative difference of each column, |computed - printed| /
    |printed| (2-norms). ``J_fit`` is a right inverse of C, pinv(C) + N K with N spanning
    the null space of C, fitted to the printed L and V; ``fit_error`` is the largest
    element-wise difference it leaves. A small fit error shows that the printed design
    is the same Theorem 1 design with another choice of J.
    """

    source: str
    column_error_L: list[float]
    column_error_V: list[float]
    J_fit: np.ndarray
    fit_error: float


@dataclass(frozen=True)
class Comparison:
    """The reference design run on another parameter set (``check --against``).

    Sensor faults add to the measurements, so the sensor-bias gain of the observer does
    not depend on the plant (``sensor_bias_dc_gain_other`` is computed on the other
    plant's closed loop and shows it); what a parameter change alters is how much the
    healthy residuals answer the road. ``road_gain_*`` are H-infinity gains from road velocity
    to each residual over the band [(m/s^2)/(m/s)], at the least, middle and greatest
    total damping of each parameter set.
    """

    other: str
    deviations: list[dict[str, Any]]
    road_gain_reference: np.ndarray  # (3, 2): damping min, c0, max x residual
    road_gain_other: np.ndarray  # (3, 2)
    sensor_bias_dc_gain_other: np.ndarray  # (2, 2)
    isolating: bool


@dataclass(frozen=True)
class VehicleCheck:
    """Everything ``suspscan check`` reports for one vehicle config."""

    vehicle: Vehicle
    findings: list[Finding]
    assumptions: list[Assumption]
    observer: FaultIsolationObserver | None
    index: PerformanceIndex | None
    fault_dc_gain: np.ndarray | None
    published: PublishedComparison | None = None
    against: Comparison | None = None
    natural_frequencies_hz: tuple[float, float] = field(default=(0.0, 0.0))
    parity: ParitySpace | None = None
    """The parity-space comparison design at :data:`PARITY_SAMPLE_RATE`, if it exists."""
    parity_error: str | None = None
    """Why there is no parity-space design, when there is none."""

    @property
    def ok(self) -> bool:
        """True when no finding is an error."""
        return not any(f.level == "error" for f in self.findings)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict; matrices are lists of rows, poles {"real", "imag"}."""
        v = self.vehicle
        fio = self.observer
        out: dict[str, Any] = {
            "schema": "suspscan.check/1",
            "vehicle": {"name": v.name, "description": v.description, "source": v.source, "path": v.path},
            "params": [{"symbol": s, "quantity": q, "value": val, "unit": u} for s, q, val, u in v.parameters()],
            "natural_frequencies_hz": {
                "body": self.natural_frequencies_hz[0],
                "wheel_hop": self.natural_frequencies_hz[1],
            },
            "findings": [f.__dict__ for f in self.findings],
            "assumptions": [a.__dict__ for a in self.assumptions],
            "outputs": list(fio.outputs) if fio else list(v.fitted),
            "eigenvalues": list(fio.eigenvalues) if fio else list(v.eigenvalues),
            "post_gain": list(fio.post_gain) if fio else list(v.post_gain),
            "J": fio.J.tolist() if fio else None,
            "L": fio.L.tolist() if fio else None,
            "V": fio.V.tolist() if fio else None,
            "poles": [{"real": float(p.real), "imag": float(p.imag)} for p in fio.poles] if fio else None,
            "fault_dc_gain": self.fault_dc_gain.tolist() if self.fault_dc_gain is not None else None,
            "index": _index_dict(self.index) if self.index else None,
            "published_design": None,
            "against": None,
            "parity_space": self.parity.to_dict() if self.parity else {"error": self.parity_error},
        }
        if self.published:
            p = self.published
            out["published_design"] = {
                "source": p.source,
                "column_error_L": p.column_error_L,
                "column_error_V": p.column_error_V,
                "J_fit": p.J_fit.tolist(),
                "fit_error": p.fit_error,
            }
        if self.against:
            a = self.against
            out["against"] = {
                "other": a.other,
                "deviations": a.deviations,
                "damping_points": ["min", "c0", "max"],
                "road_gain_reference": a.road_gain_reference.tolist(),
                "road_gain_other": a.road_gain_other.tolist(),
                "sensor_bias_dc_gain_other": a.sensor_bias_dc_gain_other.tolist(),
                "isolating": a.isolating,
            }
        return out


def _index_dict(idx: PerformanceIndex) -> dict[str, Any]:
    return {
        "band_hz": list(idx.band_hz),
        "disturbances": list(idx.disturbances),
        "h_minus": idx.h_minus,
        "h_inf": idx.h_inf,
        "ratio": idx.ratio,
        "h_minus_residual": idx.h_minus_residual.tolist(),
        "h_inf_residual": idx.h_inf_residual.tolist(),
        "ratio_residual": idx.ratio_residual.tolist(),
    }


def check_vehicle(vehicle: Vehicle, against: Vehicle | None = None) -> VehicleCheck:
    """Check a vehicle config and its observer design; optionally compare with another."""
    findings = plausibility_findings(vehicle)
    if not vehicle.fitted:
        findings.append(Finding("info", "no_sensors", "this corner carries no sensor: nothing is observed", "sensors"))
        return VehicleCheck(
            vehicle, findings, [], None, None, None, natural_frequencies_hz=vehicle.natural_frequencies_hz()
        )
    model = lti_model(vehicle, outputs=vehicle.fitted)
    fault = fault_model(model)
    assumptions = check_assumptions(model.A, model.C, fault.E_f)
    fio = index = dc = published = comparison = None
    try:
        if vehicle.fitted == SENSORS:
            fio = design_observer(model, fault, vehicle.eigenvalues, vehicle.post_gain)
        else:
            # Another sensor set: the right inverse J that Theorem 1 needs (design_for_outputs).
            fio, model, fault = design_for_outputs(vehicle, vehicle.fitted)
            assumptions = check_assumptions(model.A, model.C, fault.E_f)
    except DesignError as err:
        findings.append(Finding("error", "design_refused", str(err), "observer"))
    if fio is not None:
        index = performance_index(fio, fault, vehicle.band_hz)
        dc = fio.sensor_bias_dc_gain()
        diagonal = np.abs(np.diag(dc))
        off = np.max(np.abs(dc - np.diag(np.diag(dc))), initial=0.0) / diagonal.min()
        if off > ISOLATION_TOLERANCE:
            findings.append(
                Finding(
                    "error",
                    "not_isolating",
                    f"sensor-bias gain is not diagonal: off-diagonal {off:.1%} of the diagonal",
                    "observer",
                )
            )
        slow = [p for p in fio.poles if p.real > -0.05]
        if slow:
            findings.append(
                Finding(
                    "warning",
                    "slow_pole",
                    f"A + L C has a pole at {slow[0].real:.3g} 1/s; residuals will take over "
                    f"{3 / max(-slow[0].real, 1e-9):.0f} s to settle",
                    "observer.eigenvalues",
                )
            )
        if vehicle.published_design is not None and vehicle.fitted == SENSORS:
            published = compare_published(fio, model, vehicle.published_design)
            worst = max(published.column_error_L[0], published.column_error_V[0])
            findings.append(
                Finding(
                    "info",
                    "published_design",
                    f"first columns of L and V match the published design within {worst:.2%}; second columns "
                    f"differ by {max(published.column_error_L[1], published.column_error_V[1]):.0%} because J is "
                    f"not unique: J = pinv(C) + N K fitted to the printed matrices reproduces them to "
                    f"{published.fit_error:.1e}",
                    "published_design",
                )
            )
        if against is not None and vehicle.fitted != SENSORS:
            findings.append(
                Finding("warning", "against_pair_only", "--against compares the paper's pair of accelerometers only")
            )
        elif against is not None:
            comparison = compare_against(fio, vehicle, against)
            if not comparison.isolating:
                findings.append(
                    Finding("error", "against_not_isolating", f"the design does not isolate on {against.name}")
                )
    parity, parity_error = None, None
    try:
        parity = design_parity_space(vehicle, PARITY_SAMPLE_RATE, vehicle.fitted)
    except DesignError as err:
        parity_error = str(err)
    return VehicleCheck(
        vehicle=vehicle,
        findings=findings,
        assumptions=assumptions,
        observer=fio,
        index=index,
        fault_dc_gain=dc,
        published=published,
        against=comparison,
        natural_frequencies_hz=vehicle.natural_frequencies_hz(),
        parity=parity,
        parity_error=parity_error,
    )


def compare_published(fio: FaultIsolationObserver, model: LTIModel, printed: PublishedDesign) -> PublishedComparison:
    """Compare the design with a printed L and V, and fit the J that explains them."""

    def column_errors(computed: np.ndarray, ref: np.ndarray) -> list[float]:
        return [float(np.linalg.norm(computed[:, k] - ref[:, k]) / np.linalg.norm(ref[:, k])) for k in range(2)]

    null = scipy.linalg.null_space(model.C)  # (4, 2)
    J0 = np.linalg.pinv(model.C)

    def design_with(K: np.ndarray) -> FaultIsolationObserver:
        J = J0 + null @ K.reshape(2, 2)
        return design_observer(model, fault_model(model, J), fio.eigenvalues, fio.post_gain)

    def misfit(K: np.ndarray) -> np.ndarray:
        d = design_with(K)
        return np.concatenate([(d.L - printed.L).ravel(), (d.V - printed.V).ravel()])

    fit = scipy.optimize.least_squares(misfit, np.zeros(4))
    return PublishedComparison(
        source=printed.source,
        column_error_L=column_errors(fio.L, printed.L),
        column_error_V=column_errors(fio.V, printed.V),
        J_fit=J0 + null @ fit.x.reshape(2, 2),
        fit_error=float(np.abs(fit.fun).max()),
    )


def closed_loop(fio: FaultIsolationObserver, plant: LTIModel) -> tuple[np.ndarray, ...]:
    """The observer (8) on a plant that may differ from its design model.

    States [x, xhat]; inputs [dz_r, b_s, b_u] (road velocity [m/s] and sensor biases
    [m/s^2], y = C_plant x + b); outputs r. Returns (A, B, C, D).
    """
    A_p, C_p, E_r = plant.A, plant.C, plant.E_r
    A = np.block([[A_p, np.zeros((4, 4))], [-fio.L @ C_p, fio.error_dynamics]])
    B = np.block([[E_r, np.zeros((4, 2))], [np.zeros((4, 1)), -fio.L]])
    C = np.hstack([fio.V @ C_p, -fio.V @ fio.C])
    D = np.hstack([np.zeros((2, 1)), fio.V])
    return A, B, C, D


def road_and_bias_gains(
    fio: FaultIsolationObserver, vehicle: Vehicle, band_hz: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """The observer ``fio`` on the true plant of ``vehicle`` at its least, middle and
    greatest total damping.

    Returns the H-infinity gain from road velocity to each residual over the band,
    (3, 2) [(m/s^2)/(m/s)], and the steady-state sensor-bias gain at c0, (2, 2) [-].
    """
    s = 1j * band_frequencies(band_hz)
    road = np.empty((3, 2))
    bias = np.zeros((2, 2))
    for row, c in enumerate((vehicle.damping_min, vehicle.c0, vehicle.damping_max)):
        A, B, C, D = closed_loop(fio, lti_model(vehicle, damping=c))
        road[row] = np.abs(transfer(A, B[:, :1], C, D[:, :1], s))[:, :, 0].max(axis=0)
        if row == 1:
            bias = C @ np.linalg.solve(-A, B[:, 1:]) + D[:, 1:]
    return road, bias


def compare_against(fio: FaultIsolationObserver, reference: Vehicle, other: Vehicle) -> Comparison:
    """Run the reference design on another parameter set and say what changes."""
    deviations = []
    for (sym, quantity, ref, unit), (_, _, val, _) in zip(reference.parameters(), other.parameters(), strict=True):
        rel = (val - ref) / ref if ref else (0.0 if val == ref else float("inf"))
        deviations.append(
            {"symbol": sym, "quantity": quantity, "unit": unit, "reference": ref, "other": val, "relative": rel}
        )
    road_ref, _ = road_and_bias_gains(fio, reference, reference.band_hz)
    road_other, bias_other = road_and_bias_gains(fio, other, reference.band_hz)
    off = max(abs(bias_other[0, 1]), abs(bias_other[1, 0])) / min(abs(bias_other[0, 0]), abs(bias_other[1, 1]))
    return Comparison(
        other=other.name,
        deviations=deviations,
        road_gain_reference=road_ref,
        road_gain_other=road_other,
        sensor_bias_dc_gain_other=bias_other,
        isolating=bool(off <= ISOLATION_TOLERANCE),
    )


@dataclass(frozen=True)
class BodyCheck:
    """The rigid-body part of a car's check: ride frequencies [Hz], the sprung-mass share
    on the front axle [-] and the plausibility findings of the body."""

    frequencies_hz: dict[str, float]
    front_share: float
    findings: list[Finding]


@dataclass(frozen=True)
class CarCheck:
    """Everything ``suspscan check`` reports for a config: each corner's
    :class:`VehicleCheck` and, for a car of several corners, its :class:`BodyCheck`
    (None for a rig, the car of one corner)."""

    car: Car
    corners: dict[str, VehicleCheck]
    body: BodyCheck | None
    layout: list[dict[str, Any]] = field(default_factory=list)
    """What the layout can decide: one row per sensor and fault kind (corner, sensor,
    kind, detectors, isolated), from :func:`suspscan.diagnosis.layout.decisions`."""

    @property
    def ok(self) -> bool:
        """True when no corner has an error-level finding (the body gives warnings only)."""
        return all(c.ok for c in self.corners.values())

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` document: ``suspscan.check/1`` of a rig's one corner, or
        ``suspscan.check_car/1`` of a car (the body, then every corner's check), each with
        the layout table [SI units]."""
        if self.body is None:
            return next(iter(self.corners.values())).to_dict() | {"layout": self.layout}
        car = self.car
        return {
            "schema": "suspscan.check_car/1",
            "car": car.name,
            "body": {
                "sprung_mass_kg": car.sprung_mass,
                "center_of_mass_to_front_m": car.com_to_front,
                "front_share": self.body.front_share,
                "frequencies_hz": self.body.frequencies_hz,
                "findings": [x.__dict__ for x in self.body.findings],
            },
            "corners": {
                name: {"sensors": list(c.sensors), "x_m": c.x, "y_m": c.y, "check": self.corners[name].to_dict()}
                for name, c in car.corners.items()
            },
            "layout": self.layout,
        }


def check_car(car: Car, against: Vehicle | None = None) -> CarCheck:
    """Check every corner of ``car`` and, with several corners, its body.

    Parameters
    ----------
    car : Car
        The config; a one-corner (format 1) config is the car of its corner ``rig``.
    against : Vehicle, optional
        Another one-corner parameter set to compare the rig's design with; refused for
        a car of several corners.
    """
    several = len(car.corners) > 1
    if several and against is not None:
        raise SuspscanError("--against compares one corner with another; give a one-corner config")
    corners = {name: check_vehicle(c.vehicle, against) for name, c in car.corners.items()}
    body = None
    if several:
        body = BodyCheck(car.natural_frequencies_hz(), 1 - car.com_to_front / car.wheelbase, body_findings(car))
    return CarCheck(car, corners, body)


@dataclass(frozen=True)
class EigenvalueDesign:
    """The eigenvalue search of ``suspscan design`` for one vehicle: the grid's index
    (:class:`~suspscan.model.observer.EigenvalueSearch`) and its points of interest
    (label -> (lambda_1, lambda_2) [1/s], their H-/H-inf ratio per residual [-])."""

    vehicle: Vehicle
    search: EigenvalueSearch
    points: dict[str, tuple[tuple[float, float], PerformanceIndex]]

    @property
    def rows(self) -> list[dict[str, Any]]:
        """One row per point of interest: label, eigenvalues [1/s] and ratio per residual."""
        return [
            {"label": label, "eigenvalues": list(lam), "ratio": idx.ratio_residual.tolist()}
            for label, (lam, idx) in self.points.items()
        ]

    def to_dict(self) -> dict[str, Any]:
        """``design.json``: the ``suspscan.design/1`` document (NaN ratios as null)."""
        v, search = self.vehicle, self.search
        return {
            "schema": "suspscan.design/1",
            "vehicle": v.name,
            "band_hz": list(v.band_hz),
            "disturbances": list(search.disturbances),
            "rule": DESIGN_RULE,
            "grid": search.grid.tolist(),
            "ratio": np.where(np.isnan(search.ratio), None, search.ratio).tolist(),
            "best": list(search.best),
            "points": self.rows,
        }


def design_eigenvalues(
    vehicle: Vehicle, fastest: float = 10.0, slowest: float = 0.1, points: int = 31
) -> EigenvalueDesign:
    """Search the observer eigenvalues of ``vehicle`` on a ``points`` x ``points`` grid of
    magnitudes from ``slowest`` to ``fastest`` [1/s], geometrically spaced; the points of
    interest are the paper's, the grid's best and, when it differs, the configured one."""
    if not 0 < slowest < fastest:
        raise SuspscanError(f"--slowest and --fastest: need 0 < slowest < fastest, found {slowest:g}, {fastest:g}")
    search = search_eigenvalues(vehicle, -np.geomspace(slowest, fastest, points))
    chosen = {
        "paper": (PAPER_EIGENVALUES, index_at(vehicle, PAPER_EIGENVALUES)),
        "best on grid": (search.best, index_at(vehicle, search.best)),
    }
    configured = tuple(vehicle.eigenvalues)
    if configured not in (PAPER_EIGENVALUES, search.best):
        chosen["configured"] = (configured, index_at(vehicle, configured))
    return EigenvalueDesign(vehicle, search, chosen)
