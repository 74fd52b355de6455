"""The results of a diagnosis, as the report stage reads them: one corner's
:class:`Diagnosis` and the whole car's :class:`CarDiagnosis` (a rig is the car of one
corner). Plain frozen records; the stages that fill them live beside this module."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # annotations only: this module imports no stage, so any stage may read it
    from suspscan.config.car import Car
    from suspscan.config.vehicle import Vehicle
    from suspscan.datatypes import Recording
    from suspscan.diagnosis.baselines import LimitCheck
    from suspscan.diagnosis.conditioning import Signals
    from suspscan.diagnosis.evaluator import Evaluator
    from suspscan.diagnosis.features import FeaturePipeline, WindowFeatures
    from suspscan.diagnosis.verdict import Intervals, SensorVerdict, VerdictInput


@dataclass(frozen=True)
class Zoom:
    """One zoomed figure of the PDF: the verdict's interval ``start_s`` to ``end_s`` [s]
    of ``sensor``, drawn to ``shown_end_s`` (its first :data:`MAX_ZOOM_S`), over the
    grid indices ``lo`` to ``hi`` (half-open: :data:`ZOOM_PAD_S` either side)."""

    sensor: str
    start_s: float
    end_s: float
    shown_end_s: float
    lo: int
    hi: int


@dataclass(frozen=True)
class ReportSeries:
    """What the reports draw of one corner's series (:mod:`suspscan.diagnosis.series`'s docstring
    says which samples are kept, in grid terms).

    ``index`` holds the kept samples' grid indices (ascending, unique), ``time_s`` their
    times [s], ``values`` each of :data:`SERIES_NAMES` at them [m/s^2] and ``segment``
    their segment numbers (the k of the last ``d.signals.segments[k]`` that starts at or
    before the sample; 0 before the first). ``envelopes[columns][name]`` are the positions
    in ``index`` (sorted, repeats kept) of series ``name``'s envelope extremes at
    ``columns`` (:data:`ENVELOPES`). ``detail`` holds the grid index ranges [lo, hi) of the
    plot's full resolution, around ``detail_spans`` (:func:`detail_spans`) of the
    ``flagged`` verdict intervals in all; ``zooms`` the PDF's zoomed figures
    (:class:`Zoom`). ``peaks[detector][sensor][i]`` is the peak |scaled, low-passed
    residual| [m/s^2] over the samples of ``d.intervals[detector][sensor][i]`` (from
    ``searchsorted(t, a, "left")`` to ``searchsorted(t, b, "right")``; NaN ignored, NaN
    when every one is; 0.0 for no sample), of each sensor of
    :data:`~suspscan.datatypes.SENSORS`. ``n_samples`` is the grid's length, ``first_s`` and ``last_s`` its first
    and last times [s] (0.0 for an empty grid), ``sample_rate`` its rate [Hz].
    """

    index: np.ndarray
    time_s: np.ndarray
    values: dict[str, np.ndarray]
    segment: np.ndarray
    envelopes: dict[int, dict[str, np.ndarray]]
    detail: tuple[tuple[int, int], ...]
    detail_spans: tuple[tuple[float, float], ...]
    flagged: int
    zooms: tuple[Zoom, ...]
    peaks: dict[str, dict[str, tuple[float, ...]]]
    n_samples: int
    first_s: float
    last_s: float
    sample_rate: float

    def rows(self, lo: int, hi: int) -> slice:
        """The kept rows of the grid indices ``lo`` to ``hi`` (half-open)."""
        return slice(int(np.searchsorted(self.index, lo)), int(np.searchsorted(self.index, hi)))


@dataclass(frozen=True)
class Diagnosis:
    """Everything one analysis produced, for the reports and the JSON summary.

    Times are seconds from the log's first message. ``intervals`` maps a detector (the
    verdict detectors of :data:`~suspscan.diagnosis.verdict.VERDICT_DETECTORS`, their union
    ``verdict``, and the baselines ``limit_check`` and ``residual_threshold``) to each
    sensor's flagged intervals [(start, end)]; ``verdicts`` holds each sensor's headline
    verdict; ``truth`` holds the labelled fault intervals when the log has labels, else
    None.
    """

    log: Recording
    signals: Signals
    vehicle: Vehicle
    evaluator: Evaluator
    feature_pipeline: FeaturePipeline  # the evaluator's, set for this vehicle's observer
    residuals: np.ndarray  # (N, 2) raw residuals r1, r2 [m/s^2]
    scaled_lowpassed: np.ndarray  # (N, 2) [m/s^2 of equivalent bias]
    judged: np.ndarray  # (N, 2) the same with the common motion out, as the SVM sees it [m/s^2]
    features: WindowFeatures
    indicators: np.ndarray  # (n_windows, 2) F_s, F_u
    intervals: dict[str, dict[str, list[tuple[float, float]]]]
    limit_checks: tuple[LimitCheck, LimitCheck]
    truth: dict[str, list[tuple[float, float | None]]] | None
    verdicts: dict[str, SensorVerdict] = field(default_factory=dict)
    warmups_s: list[tuple[float, float]] = field(default_factory=list)  # per segment, from its start [s]
    metrics: dict[str, Any] | None = None  # every detector scored against the labels, if any
    warnings: list[str] = field(default_factory=list)
    model_warnings: list[str] = field(default_factory=list)  # why the SVM extrapolates, if it does
    verdict_input: VerdictInput | None = None  # what the verdict detectors looked at
    decisions: np.ndarray | None = None  # (n_windows, 2) the SVM's decision values, warm-ups included
    # Set where the log was analysed in pieces (streamed_corner.diagnose_streamed): what the
    # reports draw; the per-sample arrays above (signals', residuals, judged, limit_checks)
    # are then empty.
    series: ReportSeries | None = None

    @property
    def streamed(self) -> bool:
        """True where the log was analysed in pieces: the per-sample arrays are empty."""
        return self.series is not None and len(self.signals.time_s) == 0

    @property
    def duration_s(self) -> float:
        """The grid's last time [s]."""
        if self.streamed:
            return self.series.last_s  # type: ignore[union-attr]
        return float(self.signals.time_s[-1]) if len(self.signals.time_s) else 0.0

    def first_detection(self, sensor: str, detector: str = "svm") -> float | None:
        spans = self.intervals[detector][sensor]
        return spans[0][0] if spans else None

    def faulty(self, sensor: str) -> bool:
        """True when the headline verdict is ``fault``."""
        return self.verdicts[sensor].status == "fault"


@dataclass(frozen=True)
class ParityCheck:
    """The parity check of four body sensors.

    ``time_s`` and ``level`` are the averaged parity residual on the first corner's
    grid [s, m/s^2]; ``weights`` the parity vector over ``corners``; ``intervals`` the
    flagged ones [(start, end)] and ``isolated`` the corner each is put on; ``baseline``
    the level's trailing median at each sample, which its change is judged from, and
    ``offset_limit`` the level beyond what in-spec offsets sum to [m/s^2]
    (:func:`~suspscan.diagnosis.parity.parity_flags`); ``kinds`` each interval's fault
    kind (``bias`` for the level test's, ``gain`` or ``inversion`` for the gain test's
    and for a level interval that meets one of them) and ``factors`` its estimated gain
    [-] (None for a bias); ``gain`` the gain test's windows
    (:class:`~suspscan.diagnosis.parity.GainFits`).
    """

    corners: tuple[str, ...]
    weights: np.ndarray
    time_s: np.ndarray
    level: np.ndarray
    intervals: list[tuple[float, float]]
    isolated: list[str]
    baseline: np.ndarray
    offset_limit: float
    kinds: list[str]
    factors: list[float | None]
    gain: Any = None

    def kind_of(self, corner: str) -> tuple[str, float | None] | None:
        """The kind and factor of the first interval put on ``corner``, or None."""
        i = next((i for i, c in enumerate(self.isolated) if c == corner), None)
        return None if i is None else (self.kinds[i], self.factors[i])


@dataclass(frozen=True)
class ObserverCheck:
    """The FIO of a corner's own outputs and its level test
    (:mod:`suspscan.diagnosis.layout`).

    ``judged`` is each residual (N, p) in units of its sensor's bias [m/s^2, or m for a
    ride-height sensor], low-passed and averaged over ``window_s`` [s], on ``time_s``
    [s]; ``limit`` (N, p) the level test's limit at each sample in the same units (of
    the window nearest its limit), and ``slopes`` the shortest window's calibrated factors
    m b on the excitation, of its limit m (a + b e_k(t)) [-]; ``intervals`` each
    sensor's flagged intervals [(start, end), s]; ``ratio`` each residual's H-/H-infinity
    index (14)-(15) over the config's band.
    """

    outputs: tuple[str, ...]
    time_s: np.ndarray
    judged: np.ndarray
    limit: np.ndarray
    slopes: tuple[float, ...]
    window_s: float
    intervals: dict[str, Intervals]
    ratio: tuple[float, ...]


@dataclass(frozen=True)
class SensorCheck:
    """A sensor outside its corner's accelerometer pair (a lone accelerometer, a ride
    height), judged by the integrity checks and, where its corner's sensors allow one, the
    FIO of those sensors (``observer``).

    ``time_s``, ``accel`` and ``sample_rate`` are its conditioned signal [s, m/s^2 (m for
    a ride height), Hz]; ``intervals`` the flagged intervals of each of
    :func:`~suspscan.diagnosis.verdict.alone_detectors` [(start, end), s].
    """

    corner: str
    sensor: str
    channel: str
    time_s: np.ndarray
    accel: np.ndarray
    sample_rate: float
    intervals: dict[str, Intervals]
    warnings: list[str]
    observer: ObserverCheck | None = None

    @property
    def observed(self) -> Intervals:
        """The intervals the FIO of the corner's own outputs flags on this sensor."""
        return self.observer.intervals[self.sensor] if self.observer is not None else []

    @property
    def flagged(self) -> Intervals:
        from suspscan.diagnosis.verdict import union  # at call time: this module stays a leaf

        return union([*self.intervals.values(), self.observed])


@dataclass(frozen=True)
class CarDiagnosis:
    """Every corner's :class:`Diagnosis`, the checks of sensors whose
    corner has only one (``alone``, keyed ``corner.sensor``), the parity check (None
    without four body sensors) and the log as read for them (None where every corner
    read its own)."""

    car: Car
    corners: dict[str, Diagnosis]
    parity: ParityCheck | None
    alone: dict[str, SensorCheck]
    log: Recording | None = None

    def ride_height(self, corner: str) -> np.ndarray | None:
        """The corner's ride height about static [m] on its accelerometers' grid (linear
        interpolation, held at the ends), where the corner has both accelerometers and a
        ride-height sensor; else None."""
        check = self.alone.get(f"{corner}.deflection")
        if check is None or corner not in self.corners:
            return None
        ok = np.isfinite(check.accel)  # across a gap, the straight line
        if ok.sum() < 2:
            return None
        return np.interp(self.corners[corner].signals.time_s, check.time_s[ok], check.accel[ok])

    def status(self, corner: str, sensor: str) -> str:
        """ok, fault or undecided: the corner's verdict, with the parity intervals put on
        this body sensor counting as a fault. A sensor checked alone is a fault when an
        integrity check or the parity check flags it, else undecided: without its
        corner's other sensor there is no FIO + SVM to call it ok."""
        if sensor == "sprung" and self.parity is not None and corner in self.parity.isolated:
            return "fault"
        check = self.alone.get(f"{corner}.{sensor}")
        if check is not None:
            return "fault" if check.flagged else "undecided"
        return self.corners[corner].verdicts[sensor].status
