"""Roads and rig inputs: the road spec syntax, the rig roads of Table II (sine, sweep,
rect), ISO 8608 random roads, speed bumps, the drive events (vertical curves,
longitudinal and lateral accelerations) and the two tracks a full car drives on.

A rig road (sine, sweep, rect) drives all four wheels of a full car in phase, as a
four-poster rig in heave. A driven road (ISO 8608, bumps) has a left and a right track;
the rear wheels follow the front ones with the wheelbase delay L / v. The two ISO tracks
have the class PSD each and the coherence exp(-TRACK_COHERENCE_DECAY n B) at spatial
frequency n and track B (an assumption of this module, not ISO 8608, which defines one
track).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from suspscan.config.car import FRONT, LEFT, Car
from suspscan.errors import SuspscanError

ISO_8608_GD_N0 = {c: 16e-6 * 4**i for i, c in enumerate("ABCDEFGH")}
"""ISO 8608 class mean displacement PSD Gd(n0) at n0 = 0.1 cycle/m [m^3]: A 16e-6,
each class four times the previous one."""
ISO_N0 = 0.1  # reference spatial frequency [cycle/m]
ISO_WAVINESS = 2.0  # exponent w of Gd(n) = Gd(n0) (n / n0)^-w


DRIVE_EVENTS = {
    "sag": "a sag vertical curve: the road lifts both masses at SIZE m/s^2",
    "crest": "a crest vertical curve: the road drops both masses at SIZE m/s^2",
    "brake": "braking at SIZE m/s^2 (longitudinal), seen by a tilted sensor",
    "accelerate": "accelerating at SIZE m/s^2 (longitudinal), seen by a tilted sensor",
    "left": "a left turn at SIZE m/s^2 (lateral): the full car rolls; the quarter car does not",
    "right": "a right turn at SIZE m/s^2 (lateral): the full car rolls; the quarter car does not",
}
"""Events a drive adds to its road, ``KIND:SIZE@START-END`` in a road spec."""


@dataclass(frozen=True)
class DriveEvent:
    """A vertical curve or a longitudinal acceleration from ``start_s`` to ``end_s``.

    A vertical curve of radius R driven at speed v holds both masses at a common
    vertical acceleration v^2 / R (0.3 m/s^2 is the comfort limit road design uses for
    sag curves); a longitudinal acceleration reaches a vertical sensor only through its
    mount tilt. [m/s^2, s]
    """

    kind: str
    size: float
    start_s: float
    end_s: float

    @property
    def spec(self) -> str:
        return f"{self.kind}:{self.size:g}@{self.start_s:g}-{self.end_s:g}"


@dataclass(frozen=True)
class Road:
    """A road or rig input: a name and the vertical profile z_r over time.

    ``kind`` is one of the keys of :data:`ROADS`; ``speed_kmh`` applies to the driven
    roads (ISO 8608 and bumps); ``events`` add vertical curves and longitudinal
    accelerations; ``texture_per_m`` (0: none) continues an ISO 8608 road's PSD up to
    that spatial frequency and envelopes it by the tyre's contact patch, the ``texture``
    effect (:func:`texture_amplitude`) [cycles/m]. Use
    :func:`parse_road` for the spec syntax.
    """

    kind: str
    iso_class: str = ""
    speed_kmh: float = 0.0
    frequency_hz: float | None = None  # of the sine (default 1 Hz) or rect (0.5 Hz) road
    events: tuple[DriveEvent, ...] = ()
    texture_per_m: float = 0.0

    @property
    def spec(self) -> str:
        if self.kind in ("sine", "rect") and self.frequency_hz is not None:
            base = f"{self.kind}:{self.frequency_hz:g}"
        elif self.kind == "iso":
            base = f"iso:{self.iso_class}@{self.speed_kmh:g}"
        elif self.kind == "bumps":
            base = f"bumps@{self.speed_kmh:g}"
        else:
            base = self.kind
        return "+".join([base, *(e.spec for e in self.events)])

    def profile(self, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Road displacement z_r at times ``t`` [s] (uniform, from 0). [m]"""
        return ROADS[self.kind](self, t, rng) + self.curves(t)

    def curves(self, t: np.ndarray) -> np.ndarray:
        """The displacement of the vertical curves alone (sag and crest events). [m]"""
        return _double_integral(self._acceleration(t, ("sag", "crest")), t)

    def longitudinal(self, t: np.ndarray) -> np.ndarray:
        """Longitudinal acceleration of the vehicle, forward positive. [m/s^2]"""
        return self._acceleration(t, ("accelerate", "brake"))

    def lateral(self, t: np.ndarray) -> np.ndarray:
        """Lateral acceleration of the vehicle, to the left positive (a left turn). [m/s^2]"""
        return self._acceleration(t, ("left", "right"))

    def _acceleration(self, t: np.ndarray, kinds: tuple[str, str]) -> np.ndarray:
        a = np.zeros_like(t)
        for e in self.events:
            if e.kind in kinds:
                a[(t >= e.start_s) & (t < e.end_s)] += e.size if e.kind == kinds[0] else -e.size
        return a


def _double_integral(a: np.ndarray, t: np.ndarray) -> np.ndarray:
    """z with z'' = a, z(0) = z'(0) = 0, by the trapezoidal rule twice. [m]"""
    if not a.any():
        return np.zeros_like(t)
    dt = np.diff(t)
    v = np.concatenate([[0.0], np.cumsum(0.5 * (a[1:] + a[:-1]) * dt)])
    return np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])


def fade_in(t: np.ndarray) -> np.ndarray:
    """Gain rising as half a cosine from 0 at t = 0 to 1 at t >= 1 s, at times ``t`` [s]. [-]"""
    # A rig ramps its actuator up over the first second instead of starting at speed.
    return 0.5 * (1 - np.cos(np.pi * np.clip(t, 0.0, 1.0)))


def _sine(road: Road, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    # Table II case 1: +-0.02 m, low frequency (1 Hz by default, near the body mode).
    return 0.02 * np.sin(2 * np.pi * (road.frequency_hz or 1.0) * t) * fade_in(t)


def _sweep(road: Road, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    # Table II case 2: +-0.018 m, a linear sweep from 0.5 to 6 Hz over the run.
    import scipy.signal  # here: the command line's help reads this module, and scipy.signal takes 0.7 s

    duration = max(float(t[-1]), 1e-9)
    return 0.018 * scipy.signal.chirp(t, f0=0.5, t1=duration, f1=6.0, method="linear", phi=-90) * fade_in(t)


def _rect(road: Road, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    # Table II case 3: +-0.02 m rectangular wave, 0.5 Hz by default, edges limited to
    # 0.4 m/s as a hydraulic rig actuator would (0.1 s per edge).
    period, amplitude, slope = 1.0 / (road.frequency_hz or 0.5), 0.02, 0.4
    phase = np.mod(t, period)
    ramp = 2 * amplitude / slope
    up = np.clip(phase / ramp, 0, 1)
    down = np.clip((phase - period / 2) / ramp, 0, 1)
    return amplitude * (2 * (up - down) - 1)


def _iso(road: Road, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """ISO 8608 random road by inverse FFT: exact class PSD amplitudes, random phases."""
    speed = road.speed_kmh / 3.6
    dt = float(t[1] - t[0])
    n = len(t)
    dx = speed * dt
    freqs = np.fft.rfftfreq(n, d=dx)  # spatial frequency [cycle/m]
    dn = freqs[1]
    psd = np.zeros_like(freqs)
    band = (freqs >= 0.011) & (freqs <= 2.83)  # ISO 8608 range of spatial frequency
    psd[band] = ISO_8608_GD_N0[road.iso_class] * (freqs[band] / ISO_N0) ** -ISO_WAVINESS
    if road.texture_per_m:
        psd = texture_amplitude(freqs, psd, ISO_8608_GD_N0[road.iso_class], ISO_N0, road.texture_per_m, ISO_WAVINESS)
    amplitude = np.sqrt(2 * psd * dn)  # one-sided PSD -> sinusoid amplitude
    spectrum = amplitude * np.exp(2j * np.pi * rng.random(len(freqs))) * n / 2
    # Faded in like the rig roads: the simulated car starts at rest.
    return np.fft.irfft(spectrum, n=n) * fade_in(t)


def _bumps(road: Road, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A smooth road with a speed hump (0.07 m high, 3 m long) every 10 s, starting at
    2 s, and a pothole (0.04 m deep, 0.6 m long) 5 s after each hump."""
    speed = road.speed_kmh / 3.6
    z = np.zeros_like(t)
    for start in np.arange(2.0, float(t[-1]) + 1e-9, 10.0):
        for offset, height, length in ((0.0, 0.07, 3.0), (5.0, -0.04, 0.6)):
            x = (t - start - offset) * speed
            inside = (x >= 0) & (x <= length)
            z[inside] += height * 0.5 * (1 - np.cos(2 * np.pi * x[inside] / length))
    return z


ROADS = {"sine": _sine, "sweep": _sweep, "rect": _rect, "iso": _iso, "bumps": _bumps}
"""Road registry: kind -> profile function(road, t, rng) [m]."""


def parse_road(spec: str) -> Road:
    """Parse ``sine`` (or ``sine:F``, F in Hz), ``sweep``, ``rect`` (or ``rect:F``), ``iso:C@60`` (class,
    speed in km/h) or ``bumps`` / ``bumps@30``, then any ``+KIND:SIZE@START-END`` drive
    events (:data:`DRIVE_EVENTS`), e.g. ``iso:B@90+sag:0.3@10-16+brake:7.8@20-22``."""
    text, *event_specs = spec.strip().lower().split("+")
    events = tuple(_parse_event(spec, e) for e in event_specs)
    kind, _, speed_text = text.partition("@")
    iso_class = ""
    frequency = None
    if kind.startswith(("sine:", "rect:")):
        kind, _, value = kind.partition(":")
        try:
            frequency = float(value)
        except ValueError:
            raise SuspscanError(f"road {spec!r}: {kind}:F needs a frequency in Hz, e.g. {kind}:2.5") from None
        if not 0.05 <= frequency <= 50:
            raise SuspscanError(f"road {spec!r}: {kind} frequency must be 0.05-50 Hz")
    if kind.startswith("iso:"):
        kind, iso_class = "iso", kind[4:].upper()
        if iso_class not in ISO_8608_GD_N0:
            raise SuspscanError(f"road {spec!r}: ISO 8608 class must be one of A-H, found {iso_class!r}")
        speed_text = speed_text or "60"
    if kind not in ROADS:
        raise SuspscanError(
            f"road {spec!r}: unknown road; use sine, sine:HZ, sweep, rect, rect:HZ, iso:CLASS@KMH (e.g. iso:C@60) "
            "or bumps@KMH"
        )
    speed = 0.0
    if kind in ("iso", "bumps"):
        try:
            speed = float(speed_text or "30")
        except ValueError:
            raise SuspscanError(f"road {spec!r}: speed after @ must be a number in km/h") from None
        if not 1.0 <= speed <= 250.0:
            raise SuspscanError(f"road {spec!r}: speed must be 1-250 km/h, found {speed:g}")
    elif speed_text:
        raise SuspscanError(f"road {spec!r}: a {kind} road takes no speed")
    return Road(kind=kind, iso_class=iso_class, speed_kmh=speed, frequency_hz=frequency, events=events)


def _parse_event(spec: str, text: str) -> DriveEvent:
    usage = f"road {spec!r}: a drive event is KIND:SIZE@START-END with KIND one of {', '.join(DRIVE_EVENTS)}"
    head, _, when = text.partition("@")
    kind, _, size_text = head.partition(":")
    start_text, _, end_text = when.partition("-")
    try:
        event = DriveEvent(kind, float(size_text), float(start_text), float(end_text))
    except ValueError:
        raise SuspscanError(f"{usage}, e.g. sag:0.3@10-16") from None
    if kind not in DRIVE_EVENTS or not math.isfinite(event.size) or event.size < 0:
        raise SuspscanError(f"{usage} and SIZE >= 0 [m/s^2], found {text!r}")
    if not 0 <= event.start_s < event.end_s:
        raise SuspscanError(f"road {spec!r}: event {text!r} needs 0 <= START < END [s]")
    return event


CONTACT_LENGTH_M = 0.15
"""Length of a passenger tyre's contact patch at its rated load: the moving average that
envelopes the road. [m]"""


def texture_amplitude(
    freqs: np.ndarray, psd: np.ndarray, gd_n0: float, n0: float, end: float, waviness: float = 2.0
) -> np.ndarray:
    """Texture on an ISO 8608 road's one-sided PSD ``psd`` at spatial frequencies ``freqs``
    [cycles/m]: the class slope Gd(n0) (n / n0)^-2 continued above 2.83 cycles/m up to
    ``end``, then the tyre's enveloping :func:`envelope` on all of it [m^3]."""
    out = psd.copy()
    band = (freqs > 2.83) & (freqs <= end)
    out[band] = gd_n0 * (freqs[band] / n0) ** -waviness
    return out * envelope(freqs) ** 2


def envelope(freqs: np.ndarray) -> np.ndarray:
    """Gain of the tyre's enveloping at spatial frequencies ``freqs`` [cycles/m]: a moving
    average over the contact length, sinc(n L) (negative in the odd side lobes). [-]"""
    return np.sinc(freqs * CONTACT_LENGTH_M)


TRACK_COHERENCE_DECAY = 1.0
"""gamma(n) = exp(-decay n B) between the left and right tracks: near 1 for waves much
longer than the track, vanishing for short ones (an assumed form). [-]"""


def road_tracks(car: Car, road: Road, t: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Road height under each wheel at times ``t`` (uniform, from 0). [m]"""
    if road.kind not in ("iso", "bumps"):
        # A four-poster rig in heave: every wheel gets the rig road.
        z = ROADS[road.kind](road, t, rng) + road.curves(t)
        return {c: z for c in car.corners}
    speed = road.speed_kmh / 3.6
    dt = float(t[1] - t[0])
    delay = int(round(car.wheelbase / speed / dt))
    # The road under the rear wheels now is the road the front wheels met `delay` ago.
    n = len(t) + delay
    grid = np.arange(n) * dt
    if road.kind == "iso":
        left, right = _iso_tracks(road, n, speed * dt, 0.5 * (car.track_front + car.track_rear), rng)
    else:
        # The humps span the lane; the potholes lie under the left wheels only.
        left = ROADS["bumps"](road, grid, rng)
        right = np.maximum(left, 0.0)
    curves = road.curves(grid)
    tracks = {}
    for c in car.corners:
        z = (left if c in LEFT else right) + curves
        tracks[c] = z[delay:] if c in FRONT else z[: len(t)]
    return tracks


def _iso_tracks(road: Road, n: int, dx: float, track: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Two ISO 8608 tracks of the road's class, ``track`` apart, by inverse FFT. [m]"""
    freqs = np.fft.rfftfreq(n, d=dx)
    psd = np.zeros_like(freqs)
    band = (freqs >= 0.011) & (freqs <= 2.83)
    psd[band] = ISO_8608_GD_N0[road.iso_class] * (freqs[band] / ISO_N0) ** -ISO_WAVINESS
    if road.texture_per_m:
        psd = texture_amplitude(freqs, psd, ISO_8608_GD_N0[road.iso_class], ISO_N0, road.texture_per_m, ISO_WAVINESS)
    amplitude = np.sqrt(2 * psd * freqs[1]) * n / 2
    left_phase, other_phase = (np.exp(2j * np.pi * rng.random(len(freqs))) for _ in range(2))
    gamma = np.exp(-TRACK_COHERENCE_DECAY * freqs * track)
    left = amplitude * left_phase
    right = amplitude * (gamma * left_phase + np.sqrt(1 - gamma**2) * other_phase)
    fade = fade_in(np.arange(n) * dx / max(road.speed_kmh / 3.6, 1e-9))
    return np.fft.irfft(left, n=n) * fade, np.fft.irfft(right, n=n) * fade
