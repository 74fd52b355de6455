"""The SVM residual evaluator: one classifier per residual, frozen as plain JSON.

Kernels, as in Tables III-IV: linear, quadratic (polynomial of degree 2,
K = (1 + x.z)^2) and Gaussian RBF with kernel scale s. MATLAB's kernel scale divides
the inputs, K = exp(-||(x - z) / s||^2), so scikit-learn's ``gamma`` is 1 / s^2. Inputs
are standardised first.

The frozen model is a JSON document holding, per residual, the scaler, the support
vectors, the dual coefficients, the intercept and the kernel parameters; the decision
function is evaluated from those arrays with numpy, so loading runs no code from the
file. A sha256 over the canonical content detects tampering.

Features saturate at a ceiling (``upper``), in training and in use: |mean| at
``MEAN_CEILING``, std at its training maximum. Far from every support vector an RBF
decision decays to its intercept, so without the ceiling a 5 m/s^2 bias would be judged
less faulty than a 0.5 m/s^2 one; and without it the large training biases would squeeze
the region near the 0.3 m/s^2 detection limit in the standardised features.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.config.vehicle import Vehicle, builtin_vehicles, load_vehicle
from suspscan.diagnosis.features import FeaturePipeline, WindowFeatures
from suspscan.errors import SuspscanError

SCHEMA = "suspscan.model/1"
KERNELS: dict[str, dict[str, Any]] = {
    "linear": {"kernel": "linear"},
    "quadratic": {"kernel": "poly", "degree": 2, "gamma": 1.0, "coef0": 1.0},
    "rbf-0.5": {"kernel": "rbf", "gamma": 1 / 0.5**2},
    "rbf-2": {"kernel": "rbf", "gamma": 1 / 2.0**2},
}
"""Kernel name -> scikit-learn SVC parameters (Tables III-IV)."""
DEFAULT_KERNEL = "rbf-2"
MEAN_CEILING = 2.0  # |mean| feature ceiling: a bias this large is plainly a fault [m/s^2]
DECISION_ROWS = 2048
"""Windows per block of the decision function (a multiple of 256, see there). [-]"""


class ModelError(SuspscanError, ValueError):
    """A model file that cannot be used: foreign, tampered or mismatched."""


def read_model_document(path: Path, what: str) -> Any:
    """The JSON document of a committed model file (``what`` names it in the error).
    Raises :class:`ModelError` when it cannot be read or is not JSON."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ModelError(f"{path}: cannot read {what} ({err})") from None


@dataclass(frozen=True)
class FrozenClassifier:
    """One residual's SVM as arrays: f(x) = sum_i a_i K(sv_i, z) + b, z the standardised
    x, clipped to ``upper`` (the training maxima) first."""

    kernel: str
    gamma: float
    degree: int
    coef0: float
    mean: np.ndarray
    scale: np.ndarray
    support_vectors: np.ndarray
    dual_coef: np.ndarray
    intercept: float
    upper: np.ndarray

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        """Signed distance to the boundary; positive means faulty."""
        if self.kernel not in ("linear", "poly", "rbf"):
            raise ModelError(f"unknown kernel {self.kernel!r} in the model")
        z = (np.minimum(np.asarray(X, dtype=float), self.upper) - self.mean) / self.scale
        out = np.empty(len(z))
        # In blocks of rows: an hour's kernel matrix is 100 MB a temporary, a block's stays
        # in cache. Blocks a multiple of 256 rows long keep every row at its place in the
        # BLAS kernels' row groups, and the last block takes the remainder (a lone row
        # would go to another kernel), so the result equals one product's bit for bit on
        # one BLAS thread (as analyze runs it); with several threads some OpenBLAS kernels
        # split the product's sums by thread, and differ in the last bits (1e-13), as one
        # whole product differs between thread counts there.
        starts = list(range(0, len(z) - DECISION_ROWS + 1, DECISION_ROWS))[:-1] or [0]
        for i, j in zip(starts, [*starts[1:], len(z)], strict=True):
            out[i:j] = self._decision(z[i:j])
        return out

    def _decision(self, z: np.ndarray) -> np.ndarray:
        """The decision of standardised inputs ``z`` (n, 2)."""
        sv = self.support_vectors
        if self.kernel == "linear":
            K = z @ sv.T
        elif self.kernel == "poly":
            K = (self.gamma * (z @ sv.T) + self.coef0) ** self.degree
        else:
            d2 = (z**2).sum(1)[:, None] + (sv**2).sum(1)[None, :] - 2 * z @ sv.T
            K = np.exp(-self.gamma * np.maximum(d2, 0))
        return K @ self.dual_coef + self.intercept

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.decision_function(X) > 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "kernel": self.kernel,
            "gamma": self.gamma,
            "degree": self.degree,
            "coef0": self.coef0,
            "mean": self.mean.tolist(),
            "scale": self.scale.tolist(),
            "support_vectors": self.support_vectors.tolist(),
            "dual_coef": self.dual_coef.tolist(),
            "intercept": self.intercept,
            "upper": self.upper.tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FrozenClassifier:
        return cls(
            kernel=str(d["kernel"]),
            gamma=float(d["gamma"]),
            degree=int(d["degree"]),
            coef0=float(d["coef0"]),
            mean=np.array(d["mean"], dtype=float),
            scale=np.array(d["scale"], dtype=float),
            support_vectors=np.array(d["support_vectors"], dtype=float).reshape(-1, 2),
            dual_coef=np.array(d["dual_coef"], dtype=float),
            intercept=float(d["intercept"]),
            upper=np.array(d["upper"], dtype=float).reshape(2),
        )


def fit_classifier(X: np.ndarray, y: np.ndarray, kernel: str = DEFAULT_KERNEL, C: float = 1.0) -> FrozenClassifier:
    """Fit a standardised SVC with a Tables III-IV kernel and freeze it to arrays."""
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    upper = np.array([min(X[:, 0].max(), MEAN_CEILING), X[:, 1].max()], dtype=float)
    X = np.minimum(X, upper)
    scaler = StandardScaler().fit(X)
    params = KERNELS[kernel]
    svc = SVC(C=C, **params).fit(scaler.transform(X), y.astype(int))
    # scikit-learn orders classes [0, 1]; its dual coefficients give f > 0 for class 1.
    return FrozenClassifier(
        kernel=params["kernel"],
        gamma=float(params.get("gamma", 0.0)),
        degree=int(params.get("degree", 3)),
        coef0=float(params.get("coef0", 0.0)),
        mean=scaler.mean_.copy(),
        scale=scaler.scale_.copy(),
        support_vectors=svc.support_vectors_.copy(),
        dual_coef=svc.dual_coef_[0].copy(),
        intercept=float(svc.intercept_[0]),
        upper=upper,
    )


@dataclass(frozen=True)
class Evaluator:
    """The frozen evaluator: the feature pipeline and one classifier per residual."""

    pipeline: FeaturePipeline
    classifiers: tuple[FrozenClassifier, FrozenClassifier]
    kernel: str
    vehicles: tuple[str, ...]
    provenance: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    model_id: str = ""
    sha256: str = ""

    def decisions(self, features: WindowFeatures) -> np.ndarray:
        """Each classifier's decision value per window, shape (n, 2), warm-ups included
        (positive means faulty)."""
        if len(features.time_s) == 0:
            return np.zeros((0, 2))
        return np.column_stack([self.classifiers[k].decision_function(features.X(k)) for k in range(2)])

    def indicators(
        self,
        features: WindowFeatures,
        decisions: np.ndarray | None = None,
        thresholds: tuple[float, float] = (0.0, 0.0),
    ) -> np.ndarray:
        """Fault indicators F_s, F_u per window, shape (n, 2) of bool: the decision beyond
        ``thresholds`` (0, the paper's classifier; the verdict takes the false-alarm
        budget's); False while a residual warms up. ``decisions``: :meth:`decisions` of
        ``features``, else computed."""
        if len(features.time_s) == 0:
            return np.zeros((0, 2), dtype=bool)
        d = self.decisions(features) if decisions is None else decisions
        return (d > np.asarray(thresholds)) & features.valid

    def to_json(self) -> str:
        """Canonical JSON, with the sha256 of everything else in it."""
        body = self._body()
        digest = hashlib.sha256(_canonical(body).encode()).hexdigest()
        return json.dumps({**body, "sha256": digest}, indent=1, sort_keys=True) + "\n"

    def _body(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "model_id": self.model_id,
            "kernel": self.kernel,
            "vehicles": list(self.vehicles),
            "feature_pipeline": self.pipeline.to_dict(),
            "classifiers": {"sprung": self.classifiers[0].to_dict(), "unsprung": self.classifiers[1].to_dict()},
            "provenance": self.provenance,
            "metrics": self.metrics,
        }


EIGENVALUE_TOLERANCE = 0.05
"""Relative difference in an eigenvalue beyond which the SVM sees another design. [-]"""


def design_warnings(evaluator: Evaluator, vehicle: Vehicle) -> list[str]:
    """Why the SVM would extrapolate on ``vehicle``, in numbers; empty when it does not.

    The features are scaled by the vehicle's own DC gain, so a bias reads in m/s^2 on
    any design; but the eigenvalues set how fast the residuals settle and how much road
    they let through, and the natural frequencies set the road's share. Both are
    compared with the built-in vehicles the model was trained on.
    """
    trained = [load_vehicle(name) for name in evaluator.vehicles if name in builtin_vehicles()]
    if not trained:
        return [f"the evaluator's training vehicles ({', '.join(evaluator.vehicles)}) are not built in: unchecked"]
    out = []
    lam = np.asarray(vehicle.eigenvalues)
    if not any(np.all(np.abs(lam - t.eigenvalues) <= EIGENVALUE_TOLERANCE * np.abs(t.eigenvalues)) for t in trained):
        seen = sorted({tuple(t.eigenvalues) for t in trained})
        out.append(
            f"the evaluator was trained for observer eigenvalues {' or '.join(_pair(e) for e in seen)} 1/s, and "
            f"{vehicle.name} uses {_pair(vehicle.eigenvalues)}: its residuals settle and pass the road differently, "
            "so the SVM is extrapolating"
        )
    for k, mode in enumerate(("body", "wheel-hop")):
        freqs = [t.natural_frequencies_hz()[k] for t in trained]
        f = vehicle.natural_frequencies_hz()[k]
        if not min(freqs) * (1 - EIGENVALUE_TOLERANCE) <= f <= max(freqs) * (1 + EIGENVALUE_TOLERANCE):
            out.append(
                f"{vehicle.name}'s {mode} frequency {f:.2f} Hz is outside the {min(freqs):.2f}-{max(freqs):.2f} Hz "
                "of the vehicles the evaluator was trained on, so the SVM is extrapolating"
            )
    return out


def _pair(values: tuple[float, float] | np.ndarray) -> str:
    return f"({values[0]:g}, {values[1]:g})"


def _canonical(doc: dict[str, Any]) -> str:
    return json.dumps(doc, sort_keys=True, separators=(",", ":"))


def load_model(path: str | Path | None = None) -> Evaluator:
    """Load a frozen model: the one shipped inside suspscan, or a user-trained file.

    Raises :class:`ModelError` for a file that is not a suspscan model, has been
    changed since it was written, or does not fit this version's feature pipeline.
    """
    if path is None:
        text = (resources.files("suspscan.diagnosis") / "models" / "default.json").read_text(encoding="utf-8")
        origin = "the built-in model"
    else:
        origin = str(path)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as err:
            raise ModelError(f"{origin}: cannot read the model file: {err.strerror or err}") from err
        except UnicodeDecodeError as err:
            raise ModelError(f"{origin}: not a suspscan model (binary, not JSON text)") from err

    try:
        doc = json.loads(text)
    except ValueError as err:
        raise ModelError(f"{origin}: not a suspscan model (not JSON: {err})") from err
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        found = doc.get("schema") if isinstance(doc, dict) else type(doc).__name__
        raise ModelError(f"{origin}: not a suspscan model (schema {found!r}, expected {SCHEMA!r})")
    digest = doc.pop("sha256", None)
    if digest != hashlib.sha256(_canonical(doc).encode()).hexdigest():
        raise ModelError(f"{origin}: the model's sha256 does not match its content; it was changed after training")
    try:
        fp = doc["feature_pipeline"]
        pipeline = FeaturePipeline(
            dc_gain=(float(fp["dc_gain"][0]), float(fp["dc_gain"][1])),
            lowpass_hz=float(fp["lowpass_hz"]),
            window_s=float(fp["window_s"]),
            hop_s=float(fp["hop_s"]),
            warmup_s=(float(fp["warmup_s"][0]), float(fp["warmup_s"][1])),
            eigenvalues=(float(fp["eigenvalues"][0]), float(fp["eigenvalues"][1])),
            common_mode_bound=float(fp["common_mode_bound"]),
        )
        classifiers = (
            FrozenClassifier.from_dict(doc["classifiers"]["sprung"]),
            FrozenClassifier.from_dict(doc["classifiers"]["unsprung"]),
        )
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise ModelError(f"{origin}: the model lacks a field or has a wrong one ({err})") from err
    return Evaluator(
        pipeline=pipeline,
        classifiers=classifiers,
        kernel=str(doc.get("kernel", "")),
        vehicles=tuple(doc.get("vehicles", [])),
        provenance=doc.get("provenance", {}),
        metrics=doc.get("metrics", {}),
        model_id=str(doc.get("model_id", "")),
        sha256=str(digest),
    )


# ---------------------------------------------------------------- decisions


@dataclass(frozen=True)
class IntervalRule:
    """How per-window (or per-sample) indicators become flagged intervals.

    First, a run of positive flags counts only once it lasts ``min_duration_s`` (from
    its first to its last flag); shorter runs are dropped. Then the runs that count and
    lie at most ``hold_s`` apart merge into one interval. So two blips shorter than the
    minimum never make an interval, however close they are. [s]

    With ``recurring``, for per-sample limit checks whose exceedances are single
    samples (a noisy sensor crosses the rate-of-change limit now and then, never for
    0.3 s on end), the order is the other one: exceedances at most ``hold_s`` apart
    merge first, and the merged interval counts once it lasts ``min_duration_s``.
    """

    min_duration_s: float = 0.3
    hold_s: float = 1.0
    recurring: bool = False


def segment_cuts(time_s: np.ndarray) -> np.ndarray:
    """The indices at which a run of flags at ``time_s`` [s] breaks: after each jump of
    over 1.5 times the median step (a gap between two segments)."""
    step = np.diff(time_s)
    return np.flatnonzero(step > 1.5 * np.median(step)) + 1 if len(step) else np.zeros(0, dtype=int)


def intervals_from_indicator(
    time_s: np.ndarray, flags: np.ndarray, rule: IntervalRule | None = None, cuts: np.ndarray | None = None
) -> list[tuple[float, float]]:
    """(start, end) [s] of flagged intervals from a boolean series at ``time_s``, by
    :class:`IntervalRule`: minimum duration per run, then merging.

    A run never spans a jump in ``time_s`` of over 1.5 times its median step: the
    windows of two segments sit side by side in the arrays, with a gap between them.
    ``cuts``: :func:`segment_cuts` of ``time_s`` where the caller has them (an hour's
    median step takes 20 ms), else found.
    """
    rule = rule or IntervalRule()
    if len(time_s) == 0 or not np.any(flags):
        return []
    f = np.asarray(flags, dtype=np.int8)
    cuts = segment_cuts(time_s) if cuts is None else cuts
    runs = []
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(f)], strict=True):
        edges = np.diff(np.concatenate([[0], f[a:b], [0]]))
        for i, j in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True):
            runs.append((float(time_s[a + i]), float(time_s[a + j])))
    return intervals_from_runs(runs, rule)


def intervals_from_runs(runs: list[tuple[float, float]], rule: IntervalRule) -> list[tuple[float, float]]:
    """:func:`intervals_from_indicator` of the runs of flags (first, last flagged time
    [s]) in time order: minimum duration per run, then merging."""
    merged: list[list[float]] = []
    for start, end in runs:
        if not rule.recurring and end - start < rule.min_duration_s - 1e-9:
            continue
        if merged and start - merged[-1][1] <= rule.hold_s:
            merged[-1][1] = end
        else:
            merged.append([start, end])
    return [(a, b) for a, b in merged if b - a >= rule.min_duration_s - 1e-9]
