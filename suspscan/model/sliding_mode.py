"""A sliding-mode observer (SMO) residual generator for a corner with a ride-height sensor.

The setting is that of the paper's reference [17] (Chamseddine and Noura, 2008): a
quarter car measured by a suspension-deflection sensor, the road an unknown bounded
input, the damping a bounded uncertainty. The observer follows the textbook
sliding-mode observer for unknown inputs (Utkin; Edwards and Spurgeon, "Sliding Mode
Control", 1998, ch. 6), in its step-by-step form for an unknown input of relative degree
two (Barbot, Djemai and Boukhobza, 1996).

The model. With d = z_s - z_u (the first state of (4)) and v = dd/dt = x_2 - x_4, the
body equation (1) at the damping midpoint c0 reads

    dd/dt = v,    dv/dt = -a0 d - a1 v + w,    a0 = k_s / m_s,  a1 = c0 / m_s,      (S1)

with the unknown input w = eta - a_u: the wheel acceleration, which carries the road
(the road velocity enters (4) through E_r, three integrations away from d), and the
damping remainder eta = -(c - c0) v / m_s, |eta| <= c_d |v| / m_s. The body sensor reads
a_s = -a0 d - a1 v + eta, the wheel sensor a_u = a_s - d''.

Matching condition. The unknown input of (S1) reaches d through two integrators (C E = 0
for C = [1, 0], E = [0, 1]), so a single injection on d cannot reject it. The
step-by-step observer injects twice, each time into a channel the unknown reaches
directly (rank C E = rank E for each stage):

    dd^/dt = v^ + nu1,                        nu1 = rho1 sat((d - d^) / delta1)
    dv^/dt = -a0 d - a1 (v^ + nu1_eq) + nu2,  nu2 = rho2 sat(nu1_eq / delta2)       (S2)

where sat(s) = s for |s| <= 1 and sign(s) beyond (the boundary layer: a pure sign
chatters on sampled data), and nu_eq is nu through a first-order low pass of time
constant tau (the equivalent output injection). Stage 1 slides on e_d = d - d^ = 0, so
v~ = v^ + nu1_eq reconstructs v; stage 2 slides on v~ - v^ = nu1_eq = 0, so nu2_eq
reconstructs the unknown input w. The invariant zeros of each stage are none, so the
sliding motion has no residual dynamics of its own. Reaching and invariance of each layer
need (Edwards-Spurgeon, the reachability condition)

    rho1 > sup |v - v^|,      rho2 > sup |w| <= sup |a_u| + c_d sup |v| / m_s,

and the sups come from the bound on the road velocity: sup |v| and sup |a_u| are at most
the peak-to-peak (L1) gains of the quarter car (4) from dz_r to v and to a_u, taken over
the damping range, times that bound. Both gains get a margin of ``GAIN_MARGIN``. The
boundary widths are delta = rho / k, with k the observer's slope inside the layer,
``LAYER_HZ`` (at most ``LAYER_FRACTION`` of the sample rate, so that the sampled loop
is stable and does not chatter). With the conservative bound the observer runs inside
both layers after its reaching phase, where it is the linear filter of (S2) with nu =
k e. On a simulated ISO C drive at 60 km/h (Table I, skyhook, 500 Hz) the errors stayed
below 0.08 delta1 and 0.06 delta2: the switching acts only while reaching (a start-up
mismatch, or a jump of the deflection of more than delta1, 71 mm at 500 Hz).

Residuals (dedicated observer scheme: each accelerometer's residual uses that
accelerometer and the deflection, never the other accelerometer):

    r_s = F_s[a_s] - a_s^,   a_s^ = -a0 d - a1 v~          (row 2 of A x^)
    r_u = F_u[a_u] - a_u^,   a_u^ = a_s^ - d''^ = -nu2_eq   (row 4: the wheel)

F_s and F_u are the observer's own transfer inside the layer (from the sampled d to
a_s^ and a_u^) divided by the plant's (a0 + a1 s and s^2 + a1 s + a0, by Tustin), so that
measurement and prediction are delayed alike; F(1) = 1. In a healthy corner both
residuals are F[eta], the damping remainder, whatever the road.

Constant biases b_s, b_u [m/s^2] and b_d [m] move them in steady state by (measured in
the tests, and exact from (S1)-(S2)):

    r_s = b_s + a0 b_d,     r_u = b_u + a0 b_d.

What is isolated and what is only detected:

- with both accelerometers and the deflection, the two accelerometer faults are
  isolated from each other (r_s does not see b_u, r_u does not see b_s); a ride-height
  bias moves both by a0 b_d (59 m/s^2 per m on Table I: 0.30 m/s^2 for 5 mm). The
  ride-height residual r_d = (r_s + r_u) / (2 a0) [m] answers b_d with 1 and each
  accelerometer bias with 1 / (2 a0) (8.5 mm per m/s^2 on Table I): a ride-height fault
  is detected by r_d and told from an accelerometer fault only by the direction of
  (r_s, r_u), (1, 1) against (1, 0) or (0, 1), under a single fault;
- with the deflection and one accelerometer there is one analytical redundancy
  relation: the accelerometer's residual and r_d = r / a0 answer both faults, which are
  detected but not isolated.

No model covers a layout without a deflection: :func:`design_sliding_mode` refuses it.
The deflection is measured from static equilibrium: a static offset is a ride-height
bias.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.signal

from suspscan.config.vehicle import Vehicle
from suspscan.datatypes import OUTPUTS
from suspscan.errors import DesignError
from suspscan.model.quarter_car import lti_model

ROAD_VELOCITY_BOUND = 2.0
"""The bound on the road velocity |dz_r| the gains are designed for [m/s]: four standard
deviations of an ISO 8608 class C road at 100 km/h over its band 0.011-2.83 cycle/m,
sigma = v 2 pi n0 sqrt(Gd(n0) (n_max - n_min)) = 0.47 m/s, rounded up."""

GAIN_MARGIN = 1.2
"""rho = this x the bound of the reachability condition. [-]"""

LAYER_HZ = 25.0
"""The observer's bandwidth inside the boundary layer, k1 = 2 pi x this. [Hz]"""

LAYER_FRACTION = 0.05
"""The layer bandwidth is at most this fraction of the sample rate. [-]"""

STAGE_RATIO = 4.0
"""Stage 2 is this many times slower than stage 1 (k2 = k1 / this). [-]"""

SETTLE_S = 1.5
"""The warm-up after which the residuals are meaningful [s]: the slowest pole of F_s,
F_u and the loop (the body mode, about 0.2 s on Table I) decays 7 time constants."""

BOUND_HORIZON_S = 10.0  # the L1 gains integrate the impulse responses this long [s]
BOUND_STEP_S = 1e-4  # ... at this step [s]


@dataclass(frozen=True)
class SlidingModeObserver:
    """A designed step-by-step sliding-mode observer (S2) and its residuals.

    Attributes
    ----------
    outputs : tuple[str, ...]
        The corner's sensors, in the order of the columns of y; includes "deflection".
    sample_rate : float
        The sample rate the observer is discretised for. [Hz]
    gain : float
        rho1, the injection on the deflection (stage 1). [m/s]
    boundary : float
        delta1, the boundary layer on the deflection error. [m]
    covers : tuple[str, ...]
        The sensors with a residual that answers their bias (all of ``outputs``).
    gain_2, boundary_2 : float
        rho2 [m/s^2] and delta2 [m/s] of stage 2.
    filter_time : float
        tau of the equivalent injection's low pass. [s]
    spring_rate, damper_rate : float
        a0 = k_s / m_s [1/s^2] and a1 = c0 / m_s [1/s] of (S1).
    road_velocity_bound, peak_velocity, peak_wheel_acceleration : float
        The bound on |dz_r| [m/s] and the sups of |v| [m/s] and |a_u| [m/s^2] it gives.
    damping_remainder : float
        c_d / m_s, the bound of |eta| per unit |v|. [1/s]
    """

    outputs: tuple[str, ...]
    sample_rate: float
    gain: float
    boundary: float
    covers: tuple[str, ...]
    gain_2: float = 0.0
    boundary_2: float = 0.0
    filter_time: float = 0.0
    spring_rate: float = 0.0
    damper_rate: float = 0.0
    road_velocity_bound: float = ROAD_VELOCITY_BOUND
    peak_velocity: float = 0.0
    peak_wheel_acceleration: float = 0.0
    damping_remainder: float = 0.0

    def discrete(self) -> tuple[np.ndarray, np.ndarray]:
        """(Phi, Gamma) of the loop: the linear part of (S2) in the state
        z = [d^, v^, nu1_eq, nu2_eq], exactly discretised with d, nu1, nu2 held over a
        sample: z[k+1] = Phi z[k] + Gamma [d[k], nu1[k], nu2[k]]."""
        a0, a1, tau = self.spring_rate, self.damper_rate, self.filter_time
        A = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, -a1, -a1, 0.0], [0.0, 0.0, -1 / tau, 0.0], [0.0, 0.0, 0.0, -1 / tau]])
        B = np.array([[0.0, 1.0, 0.0], [-a0, 0.0, 1.0], [0.0, 1 / tau, 0.0], [0.0, 0.0, 1 / tau]])
        n, m = B.shape
        block = np.zeros((n + m, n + m))
        block[:n, :n], block[:n, n:] = A, B
        e = scipy.linalg.expm(block / self.sample_rate)
        return e[:n, :n], e[:n, n:]

    def layer_system(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Phi_l, Gamma_l, C_l): the loop inside both boundary layers (nu1 = k1 (d - d^),
        nu2 = k2 nu1_eq), from d to [v~, nu2_eq]."""
        phi, gam = self.discrete()
        k1, k2 = self.gain / self.boundary, self.gain_2 / self.boundary_2
        K = np.zeros((3, 4))
        K[1, 0], K[2, 2] = -k1, k2  # nu1 = k1 (d - d^), nu2 = k2 nu1_eq
        phi_l = phi + gam @ K
        gam_l = gam[:, [0]] + k1 * gam[:, [1]]
        C_l = np.array([[0.0, 1.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        return phi_l, gam_l, C_l

    def matched_filters(self) -> tuple[np.ndarray, np.ndarray]:
        """Second-order sections of F_s and F_u (module docstring): the layer's transfer
        from d to a_s^ and a_u^, over the plant's (Tustin) transfer from d to a_s and a_u."""
        phi_l, gam_l, C_l = self.layer_system()
        a0, a1 = self.spring_rate, self.damper_rate
        c = 2.0 * self.sample_rate  # Tustin: s = c (1 - q) / (1 + q), q = 1/z
        one_minus, one_plus = np.array([1.0, -1.0]), np.array([1.0, 1.0])
        num, den = scipy.signal.ss2tf(phi_l, gam_l, C_l, np.zeros((2, 1)))  # in powers of q
        # The loop's delays are exact zeros that ss2tf returns as round-off.
        num[np.abs(num) < 1e-12 * np.abs(num).max(axis=1, keepdims=True)] = 0.0
        # a_s^ = -(a0 + a1 H1) d against a_s = -(a0 + a1 s) d:
        # F_s = (a0 den + a1 n1) (1 + q) / (den (a0 (1 + q) + a1 c (1 - q))).
        n_s = np.polymul(a0 * den + a1 * num[0], one_plus)
        d_s = np.polymul(den, a0 * one_plus + a1 * c * one_minus)
        # a_u^ = -H2 d against a_u = -(s^2 + a1 s + a0) d: F_u = H2 / P.
        n_u = np.polymul(num[1], np.polymul(one_plus, one_plus))
        p = c * c * np.polymul(one_minus, one_minus) + a1 * c * np.polymul(one_minus, one_plus)
        p = p + a0 * np.polymul(one_plus, one_plus)
        d_u = np.polymul(den, p)
        return scipy.signal.tf2sos(n_s, d_s), scipy.signal.tf2sos(n_u, d_u)

    def dc_gain(self) -> np.ndarray:
        """Steady-state gain from constant biases [b_sensor for each output] to the
        residuals [equivalent bias per output], rows and columns in ``outputs`` order,
        from the filters and the layer loop. [-, m/s^2 per m, m per m/s^2]"""
        f_s, f_u = (_sos_dc(s) for s in self.matched_filters())
        phi_l, gam_l, C_l = self.layer_system()
        loop = C_l @ np.linalg.solve(np.eye(4) - phi_l, gam_l)[:, 0]  # [v~, nu2_eq] per m of d
        # A bias b_d moves a_s^ by -(a0 b_d + a1 v~) and a_u^ by -nu2_eq.
        on_d = {"sprung": self.spring_rate + self.damper_rate * loop[0], "unsprung": loop[1]}
        rows = {"sprung": {"sprung": f_s, "deflection": on_d["sprung"]}}
        rows["unsprung"] = {"unsprung": f_u, "deflection": on_d["unsprung"]}
        accels = [o for o in self.outputs if o != "deflection"]
        rows["deflection"] = {
            o: sum(rows[a].get(o, 0.0) for a in accels) / (len(accels) * self.spring_rate)
            for o in (*accels, "deflection")
        }
        return np.array([[rows[r].get(c, 0.0) for c in self.outputs] for r in self.outputs])

    def to_dict(self) -> dict:
        """A JSON-able description: the method, its assumptions, the gains and the DC gains."""
        k1, k2 = self.gain / self.boundary, self.gain_2 / self.boundary_2
        accels = [o for o in self.outputs if o != "deflection"]
        return {
            "method": "step-by-step sliding-mode observer on the deflection (Utkin; Edwards-Spurgeon)",
            "outputs": list(self.outputs),
            "covers": list(self.covers),
            "isolated": accels if len(accels) == 2 else [],
            "detected_only": ["deflection"] if len(accels) == 2 else list(self.outputs),
            "sample_rate_hz": self.sample_rate,
            "gain_m_per_s": self.gain,
            "boundary_m": self.boundary,
            "gain_2_m_per_s2": self.gain_2,
            "boundary_2_m_per_s": self.boundary_2,
            "layer_bandwidth_rad_per_s": [k1, k2],
            "filter_time_s": self.filter_time,
            "settle_s": SETTLE_S,
            "dc_gain": self.dc_gain().tolist(),
            "assumptions": {
                "model": "body equation (1) at the damping midpoint c0: d'' = -a0 d - a1 d' + w",
                "unknown_input": "w = damping remainder - wheel acceleration (carries the road)",
                "matching": "each stage injects into the channel the unknown reaches directly (rank CE = rank E)",
                "road_velocity_bound_m_per_s": self.road_velocity_bound,
                "peak_relative_velocity_m_per_s": self.peak_velocity,
                "peak_wheel_acceleration_m_per_s2": self.peak_wheel_acceleration,
                "damping_remainder_per_s": self.damping_remainder,
                "gain_margin": GAIN_MARGIN,
                "deflection_zero": "the deflection is measured from static equilibrium",
                "faults": "single constant biases; a ride-height bias is told from an accelerometer's "
                "only by the direction of (r_s, r_u)",
            },
        }


def _sos_dc(sos: np.ndarray) -> float:
    """The gain at z = 1 of second-order sections."""
    return float(np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1)))


def _peak_gains(vehicle: Vehicle) -> tuple[float, float]:
    """Peak-to-peak (L1) gains of the quarter car (4) from the road velocity to the relative
    velocity v [-] and to the wheel acceleration a_u [1/s], the larger over the damping's
    least, midpoint and greatest value."""
    t = np.arange(0.0, BOUND_HORIZON_S, BOUND_STEP_S)
    best = np.zeros(2)
    for c in (vehicle.damping_min, vehicle.c0, vehicle.damping_max):
        model = lti_model(vehicle, damping=c, outputs=("unsprung",))
        C = np.vstack([[0.0, 1.0, 0.0, -1.0], model.C])
        # h(t) = C exp(A t) E_r by the modal form; the wheel's rows are distinct modes.
        lam, V = np.linalg.eig(model.A)
        coef = np.linalg.solve(V, model.E_r[:, 0])
        h = ((C @ V) * coef) @ np.exp(np.outer(lam, t))
        best = np.maximum(best, np.abs(h.real).sum(axis=1) * BOUND_STEP_S)
    return float(best[0]), float(best[1])


def design_sliding_mode(
    vehicle: Vehicle,
    sample_rate: float,
    outputs: tuple[str, ...] = ("sprung", "unsprung", "deflection"),
    road_velocity_bound: float = ROAD_VELOCITY_BOUND,
) -> SlidingModeObserver:
    """Design the sliding-mode observer (S2) of a corner measured by ``outputs``.

    Parameters
    ----------
    vehicle : Vehicle
        The corner's parameters; the model is (4) at c0 with the remainder c_d.
    sample_rate : float
        The log's sample rate. [Hz]
    outputs : tuple of str
        The corner's sensors, of :data:`~suspscan.datatypes.OUTPUTS`, with "deflection"
        and at least one accelerometer.
    road_velocity_bound : float
        The bound on |dz_r| the gains rho1, rho2 are chosen for. [m/s]

    Raises
    ------
    DesignError
        The outputs lack a ride-height sensor or an accelerometer, or are not valid.
    """
    outputs = tuple(outputs)
    unknown = [o for o in outputs if o not in OUTPUTS]
    if unknown or len(set(outputs)) != len(outputs):
        raise DesignError(f"sliding-mode observer: outputs must be distinct names of {OUTPUTS}, found {outputs}")
    if "deflection" not in outputs:
        raise DesignError(
            f"sliding-mode observer: it injects on the measured suspension deflection, and the sensors "
            f"{', '.join(outputs) or 'given'} include no ride-height sensor; add a 'deflection' output or "
            "use the fault isolation observer"
        )
    if len(outputs) < 2:
        raise DesignError(
            "sliding-mode observer: a ride-height sensor alone has no redundancy; add an accelerometer "
            "('sprung' or 'unsprung')"
        )
    if not np.isfinite(sample_rate) or sample_rate <= 0:
        raise DesignError(f"sliding-mode observer: the sample rate must be positive, found {sample_rate} Hz")
    if not np.isfinite(road_velocity_bound) or road_velocity_bound <= 0:
        raise DesignError(
            f"sliding-mode observer: the road velocity bound must be positive, found {road_velocity_bound}"
        )
    a0 = vehicle.spring_stiffness / vehicle.sprung_mass
    a1 = vehicle.c0 / vehicle.sprung_mass
    remainder = vehicle.c_d / vehicle.sprung_mass
    gain_v, gain_a = _peak_gains(vehicle)
    v_max, a_max = gain_v * road_velocity_bound, gain_a * road_velocity_bound
    rho1 = GAIN_MARGIN * v_max  # rho1 > sup |v - v^|, v^ starting at 0
    rho2 = GAIN_MARGIN * (a_max + remainder * v_max)  # rho2 > sup |w|
    k1 = 2 * np.pi * min(LAYER_HZ, LAYER_FRACTION * sample_rate)
    k2 = k1 / STAGE_RATIO
    return SlidingModeObserver(
        outputs=outputs,
        sample_rate=float(sample_rate),
        gain=float(rho1),
        boundary=float(rho1 / k1),
        covers=outputs,
        gain_2=float(rho2),
        boundary_2=float(rho2 / k2),
        filter_time=float(1.0 / k1),
        spring_rate=float(a0),
        damper_rate=float(a1),
        road_velocity_bound=float(road_velocity_bound),
        peak_velocity=float(v_max),
        peak_wheel_acceleration=float(a_max),
        damping_remainder=float(remainder),
    )


def run_observer(design: SlidingModeObserver, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Run the loop (S2) over the sampled deflection ``d`` (N,) [m].

    Returns v~ (N,) [m/s], the reconstructed relative velocity, and nu2_eq (N,) [m/s^2],
    the reconstructed unknown input w. The loop starts in its equilibrium for d[0] held.
    A compact loop over plain floats: numpy scalars would be about ten times slower.
    """
    phi, gam = design.discrete()
    phi_l, gam_l, _ = design.layer_system()
    z = np.linalg.solve(np.eye(4) - phi_l, gam_l[:, 0] * d[0]) if len(d) else np.zeros(4)
    (p00, p01, p02, p03), (p10, p11, p12, p13), (p20, p21, p22, p23), (p30, p31, p32, p33) = phi.tolist()
    (g00, g01, g02), (g10, g11, g12), (g20, g21, g22), (g30, g31, g32) = gam.tolist()
    rho1, rho2 = design.gain, design.gain_2
    s1, s2 = rho1 / design.boundary, rho2 / design.boundary_2
    z0, z1, z2, z3 = (float(x) for x in z)
    v_tilde, w_hat = [0.0] * len(d), [0.0] * len(d)
    for k, dk in enumerate(d.tolist()):
        # nu = rho sat(e / delta): linear inside the layer, rho sign(e) outside.
        nu1 = s1 * (dk - z0)
        nu1 = rho1 if nu1 > rho1 else -rho1 if nu1 < -rho1 else nu1
        nu2 = s2 * z2  # the stage-2 error v~ - v^ = nu1_eq
        nu2 = rho2 if nu2 > rho2 else -rho2 if nu2 < -rho2 else nu2
        v_tilde[k] = z1 + z2
        w_hat[k] = z3
        z0, z1, z2, z3 = (
            p00 * z0 + p01 * z1 + p02 * z2 + p03 * z3 + g00 * dk + g01 * nu1 + g02 * nu2,
            p10 * z0 + p11 * z1 + p12 * z2 + p13 * z3 + g10 * dk + g11 * nu1 + g12 * nu2,
            p20 * z0 + p21 * z1 + p22 * z2 + p23 * z3 + g20 * dk + g21 * nu1 + g22 * nu2,
            p30 * z0 + p31 * z1 + p32 * z2 + p33 * z3 + g30 * dk + g31 * nu1 + g32 * nu2,
        )
    return np.array(v_tilde), np.array(w_hat)


def _filtered(sos: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` through ``sos``, started in the steady state of its first sample."""
    zi = scipy.signal.sosfilt_zi(sos) * x[0]
    return scipy.signal.sosfilt(sos, x, zi=zi)[0]


def sliding_mode_residuals(design: SlidingModeObserver, y: np.ndarray) -> np.ndarray:
    """The residuals of the sliding-mode observer, in equivalent bias per sensor.

    Parameters
    ----------
    design : SlidingModeObserver
        From :func:`design_sliding_mode`.
    y : array (N, p)
        The measured outputs on a uniform grid at ``design.sample_rate``, in the order of
        ``design.outputs``: gravity-free accelerations [m/s^2] and the deflection z_s - z_u
        from static equilibrium [m].

    Returns
    -------
    array (N, p)
        Per output: r_s, r_u [m/s^2] and r_d [m] (module docstring), each moved by b in
        steady state by a constant bias b on its own sensor; NaN for a sensor not in
        ``design.covers``. Meaningful after ``SETTLE_S``.
    """
    y = np.asarray(y, dtype=float)
    p = len(design.outputs)
    if y.ndim != 2 or y.shape[1] != p:
        raise ValueError(f"y must have shape (N, {p}) for the outputs {design.outputs}, found {y.shape}")
    out = np.full(y.shape, np.nan)
    if len(y) == 0:
        return out
    col = {o: i for i, o in enumerate(design.outputs)}
    d = y[:, col["deflection"]]
    v_tilde, w_hat = run_observer(design, d)
    f_s, f_u = design.matched_filters()
    predicted = {
        "sprung": -design.spring_rate * d - design.damper_rate * v_tilde,  # row 2 of A x^
        "unsprung": -w_hat,  # a_s^ - d''^
    }
    sos = {"sprung": f_s, "unsprung": f_u}
    accels = [o for o in design.outputs if o != "deflection"]
    for o in accels:
        out[:, col[o]] = _filtered(sos[o], y[:, col[o]]) - predicted[o]
    # A ride-height bias b_d moves every accelerometer residual by a0 b_d.
    out[:, col["deflection"]] = np.mean([out[:, col[o]] for o in accels], axis=0) / design.spring_rate
    for o in design.outputs:
        if o not in design.covers:
            out[:, col[o]] = np.nan
    return out
