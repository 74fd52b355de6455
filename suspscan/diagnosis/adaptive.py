"""An adaptive threshold on the body-sensor residuals, in the style of Kim and Lee [21].

[21] diagnoses the sprung-mass accelerometers only, with a threshold that grows with the
road's excitation; its form was set by hand. Here the form is stated and its two
coefficients are fitted from healthy calibration drives:

    T(t) = theta_0 + theta_1 E(t),

with E(t) the road excitation measured by the wheel accelerometer: the running rms, over
``EXCITATION_S``, of a_u high-passed at ``EXCITATION_HIGHPASS_HZ`` (the wheel moves with
the road above the body mode; its static offset and slow drift are left out) [m/s^2].
The residual judged is the body residual of the FIO, scaled to equivalent bias and
low-passed as the fixed threshold sees it [m/s^2]. The form's coefficients are fitted to
the upper tail of the healthy |r| against E: the calibration samples are cut into
``FIT_BINS`` bins of equal count by E, and the line is the non-negative least-squares
fit through each bin's ``FIT_QUANTILE`` quantile of |r| at the bin's median E. A tail
quantile, not the maximum: one transient at a low excitation would otherwise flatten
the line (the least line above every sample of 10 h of drives had theta_1 = 0). The
level is then set by the false-alarm budget (:mod:`suspscan.diagnosis.comparison`), which
scales T. Sensors other than the body accelerometer are not covered, as in [21].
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
FIT_BINS = 20
"""Bins of equal count along E in the fit. [-]"""
FIT_QUANTILE = 0.999
"""The quantile of |r| in each bin that the line is fitted to. [-]"""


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
    """The form T = theta_0 + theta_1 E, theta_0, theta_1 >= 0, through the upper tail of
    the pooled healthy calibration samples ``residual`` |r| [m/s^2] against
    ``excitation`` E [m/s^2] (see the module docstring)."""
    r, e = np.abs(np.asarray(residual, dtype=float)), np.asarray(excitation, dtype=float)
    keep = np.isfinite(r) & np.isfinite(e)
    r, e = r[keep], e[keep]
    if len(r) < 10 * FIT_BINS:
        raise ValueError(f"the adaptive threshold needs at least {10 * FIT_BINS} calibration samples, found {len(r)}")
    order = np.argsort(e)
    bins = np.array_split(order, FIT_BINS)
    centre = np.array([np.median(e[b]) for b in bins])
    tail = np.array([np.quantile(r[b], FIT_QUANTILE) for b in bins])
    (theta_0, theta_1), _ = scipy.optimize.nnls(np.column_stack([np.ones(FIT_BINS), centre]), tail)
    if theta_0 <= 0:
        raise ValueError("the adaptive threshold's fit has no level at zero excitation (theta_0 = 0)")
    return AdaptiveThreshold(float(theta_0), float(theta_1))
