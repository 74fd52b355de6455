"""An adaptive threshold on the body-sensor residuals, in the style of Kim and Lee [21].

[21] diagnoses the sprung-mass accelerometers only, with a threshold that grows with the
road's excitation; its form was set by hand. Here the form is stated and its two
coefficients are fitted from healthy calibration drives:

    T(t) = theta_0 + theta_1 E(t),

with E(t) the road excitation measured by the wheel accelerometer: the running rms, over
``EXCITATION_S``, of a_u high-passed at ``EXCITATION_HIGHPASS_HZ`` (the wheel moves with
the road above the body mode; its static offset and slow drift are left out) [m/s^2].
The residual judged is the body residual of the FIO, scaled to equivalent bias and
low-passed as the fixed threshold sees it [m/s^2]. The coefficients are the least
threshold, on average over the calibration samples, that lies above every healthy
sample (a linear programme): the envelope of |r| against E. Sensors other than the body
accelerometer are not covered, as in [21].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.ndimage
import scipy.optimize
import scipy.signal

EXCITATION_S = 2.0
"""Window of the running rms of the wheel acceleration. [s]"""
EXCITATION_HIGHPASS_HZ = 2.0
"""High-pass of the wheel acceleration before its rms: above the body mode. [Hz]"""
FIT_POINTS = 20000
"""The fit uses at most this many calibration samples, evenly spread. [-]"""


@dataclass(frozen=True)
class AdaptiveThreshold:
    """T(t) = theta_0 + theta_1 E(t): theta_0 [m/s^2] and theta_1 [-]."""

    theta_0: float
    theta_1: float

    def __call__(self, excitation: np.ndarray) -> np.ndarray:
        """The threshold at each sample of the excitation E [m/s^2]. [m/s^2]"""
        return self.theta_0 + self.theta_1 * np.asarray(excitation)

    @property
    def form(self) -> str:
        return f"T(t) = {self.theta_0:.4g} m/s^2 + {self.theta_1:.4g} E(t)"

    def to_dict(self) -> dict[str, float | str]:
        excitation = f"rms over {EXCITATION_S:g} s of a_u high-passed at {EXCITATION_HIGHPASS_HZ:g} Hz"
        return {"theta_0": self.theta_0, "theta_1": self.theta_1, "form": self.form, "excitation": excitation}


def road_excitation(unsprung: np.ndarray, sample_rate: float) -> np.ndarray:
    """E(t): the running rms of the wheel acceleration a_u [m/s^2] over ``EXCITATION_S``
    ending at each sample, after a high-pass at ``EXCITATION_HIGHPASS_HZ``. NaN samples
    (gaps) count as zero motion. [m/s^2]"""
    x = np.nan_to_num(np.asarray(unsprung, dtype=float))
    sos = scipy.signal.butter(2, EXCITATION_HIGHPASS_HZ, "highpass", fs=sample_rate, output="sos")
    hp = scipy.signal.sosfilt(sos, x - x[: max(1, int(sample_rate))].mean())
    n = max(1, int(round(EXCITATION_S * sample_rate)))
    # A causal running mean: the window ends at the sample (origin at its right edge).
    mean_sq = scipy.ndimage.uniform_filter1d(hp**2, n, origin=(n - 1) // 2, mode="nearest")
    return np.sqrt(np.maximum(mean_sq, 0.0))


def fit_adaptive_threshold(residual: np.ndarray, excitation: np.ndarray) -> AdaptiveThreshold:
    """The least T = theta_0 + theta_1 E (on average over the samples) with T >= |r| at
    every healthy sample, theta_0, theta_1 >= 0: a linear programme over the pooled
    calibration samples ``residual`` |r| [m/s^2] and ``excitation`` E [m/s^2]."""
    r, e = np.abs(np.asarray(residual, dtype=float)), np.asarray(excitation, dtype=float)
    keep = np.isfinite(r) & np.isfinite(e)
    r, e = r[keep], e[keep]
    if len(r) == 0:
        raise ValueError("no finite calibration samples to fit the adaptive threshold on")
    if len(r) > FIT_POINTS:
        # The envelope is set by the largest |r| at each excitation: keep every sample
        # that is the largest in its excitation bin, and an even spread of the rest.
        bins = np.digitize(e, np.quantile(e, np.linspace(0, 1, 201)[1:-1]))
        top = np.zeros(len(r), dtype=bool)
        for b in np.unique(bins):
            idx = np.flatnonzero(bins == b)
            top[idx[np.argsort(r[idx])[-20:]]] = True
        spread = np.zeros(len(r), dtype=bool)
        spread[np.linspace(0, len(r) - 1, FIT_POINTS).astype(int)] = True
        r, e = r[top | spread], e[top | spread]
    # minimise theta_0 + theta_1 mean(E)  s.t.  -theta_0 - theta_1 E_i <= -|r_i|
    res = scipy.optimize.linprog(
        c=[1.0, float(e.mean())],
        A_ub=-np.column_stack([np.ones_like(e), e]),
        b_ub=-r,
        bounds=[(0, None), (0, None)],
        method="highs",
    )
    if not res.success:
        raise ValueError(f"the adaptive threshold's fit failed: {res.message}")
    return AdaptiveThreshold(float(res.x[0]), float(res.x[1]))
