"""The sensors of a simulated run: the anti-alias filter in front of the sampler; for the
accelerometers the sensing element (tilt, bias, gravity, noise) and the converter
(saturation, quantisation); for a ride-height sensor its static offset, noise and
converter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from suspscan.config.vehicle import STANDARD_GRAVITY, Vehicle


@dataclass(frozen=True)
class SensorModel:
    """One accelerometer: range, noise, quantisation, initial bias, gravity.

    Attributes
    ----------
    range : float
        Full scale; the output saturates at +-range. [m/s^2]
    noise_std : float
        White noise standard deviation at the output rate. [m/s^2]
    bits : int
        Resolution over the full span (2 * range); 0 for no quantisation. [-]
    bias : float
        Initial (factory) bias, present from the start. [m/s^2]
    gravity : bool
        Add standard gravity to the output, as an IMU with z up at rest reports it.
    tilt_deg : float
        Pitch misalignment of the sensitive axis: it reads a_z cos(tilt) + a_x sin(tilt),
        so braking and accelerating leak into it. [deg]
    """

    range: float
    noise_std: float = 0.02
    bits: int = 16
    bias: float = 0.0
    gravity: bool = False
    tilt_deg: float = 0.0

    def analog(
        self, true_accel: np.ndarray, rng: np.random.Generator, longitudinal: np.ndarray | None = None
    ) -> np.ndarray:
        """The sensing element's signal before the converter: acceleration (with the
        tilted share of the ``longitudinal`` one), initial bias, gravity and noise. [m/s^2]"""
        tilt = math.radians(self.tilt_deg)
        out = true_accel * math.cos(tilt) + self.bias + (STANDARD_GRAVITY if self.gravity else 0.0)
        if longitudinal is not None and tilt:
            out = out + longitudinal * math.sin(tilt)
        return out + self.noise_std * rng.standard_normal(len(out))

    def digitize(self, analog: np.ndarray) -> np.ndarray:
        """The converter: saturation at +-range, then quantisation. [m/s^2]"""
        out = np.clip(analog, -self.range, self.range)
        if self.bits:
            lsb = 2 * self.range / 2**self.bits
            out = np.round(out / lsb) * lsb
        return out


def default_sensors(vehicle: Vehicle, gravity: bool = False) -> tuple[SensorModel, SensorModel]:
    """MEMS-like sensors on the config's ranges: 0.02 m/s^2 noise on the body, 0.2 on the
    wheel, 16 bits; the wheel sensor carries a small initial bias of 0.05 m/s^2, as the
    paper reports one on its unsprung sensor."""
    return (
        SensorModel(vehicle.sprung_range, noise_std=0.02, bias=0.0, gravity=gravity),
        SensorModel(vehicle.unsprung_range, noise_std=0.2, bias=0.05, gravity=gravity),
    )


def anti_alias(accel: np.ndarray, internal_rate: float, rate: float) -> np.ndarray:
    """Low-pass the accelerations of the integration steps (rows) and keep every
    ``internal_rate / rate``-th sample: a 4th-order Butterworth at 0.4 x the output
    ``rate``, causal like a sensor's own filter. [m/s^2, Hz]"""
    import scipy.signal  # here: see effects.mount_filter

    sos = scipy.signal.butter(4, 0.4 * rate, fs=internal_rate, output="sos")
    return scipy.signal.sosfilt(sos, accel, axis=0)[:: int(round(internal_rate / rate))]


def measure(
    sensors: tuple[SensorModel, SensorModel],
    accel: np.ndarray,
    rng: np.random.Generator,
    longitudinal: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The (N, 2) analog signals and digitised outputs of a body and a wheel sensor on
    the true body and wheel accelerations ``accel`` (N, 2) and the vehicle's
    ``longitudinal`` acceleration (N,). The body sensor draws its noise first. [m/s^2]"""
    body, wheel = sensors
    body_analog = body.analog(accel[:, 0], rng, longitudinal)
    analog = np.column_stack([body_analog, wheel.analog(accel[:, 1], rng, longitudinal)])
    return analog, np.column_stack([body.digitize(analog[:, 0]), wheel.digitize(analog[:, 1])])


@dataclass(frozen=True)
class RideHeightSensor:
    """A ride-height (suspension deflection) sensor: a contactless angle or linear
    sensor on the suspension's travel, reporting its static reading plus the
    deflection z_s - z_u from static equilibrium.

    Attributes
    ----------
    range : float
        Travel either side of static; the output saturates at ``static_m`` +- range,
        the ends of travel. [m]
    noise_std : float
        White noise standard deviation at the output rate. [m]
    bits : int
        Resolution over the full travel (2 * range); 0 for no quantisation. [-]
    static_m : float
        The reading at static ride height: 0 (the default) for a channel that is the
        deflection about static, else the sensor's static ride height. [m]
    """

    range: float
    noise_std: float = 2e-4
    bits: int = 12
    static_m: float = 0.0

    def analog(self, deflection: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The sensing element's signal before the converter: static reading, the
        deflection ``deflection`` and noise. [m]"""
        return self.static_m + deflection + self.noise_std * rng.standard_normal(len(deflection))

    def digitize(self, analog: np.ndarray) -> np.ndarray:
        """The converter: saturation at the ends of travel, then quantisation. [m]"""
        out = np.clip(analog, self.static_m - self.range, self.static_m + self.range)
        if self.bits:
            lsb = 2 * self.range / 2**self.bits
            out = np.round(out / lsb) * lsb
        return out


def default_height_sensor(vehicle: Vehicle) -> RideHeightSensor:
    """A ride-height sensor on the config's travel (``deflection_range``): 12 bits over
    the travel (49 um steps on +-0.1 m) and 0.2 mm rms noise. The noise is the
    reasoning of a typical automotive sensor, not a datasheet: Hall-effect angle
    sensors on a linkage and potentiometers state a repeatability of about 0.1 % of
    their span, 0.2 mm on 0.2 m of travel, about four of the 12-bit steps."""
    return RideHeightSensor(vehicle.deflection_range)


def true_deflection(deflection: np.ndarray, internal_rate: float, rate: float) -> np.ndarray:
    """The deflection of the integration steps (N_steps,) as the sensor samples it: through
    the accelerometers' anti-alias filter (:func:`anti_alias`), so that all three channels
    share one delay. [m, Hz]"""
    return anti_alias(deflection[:, None], internal_rate, rate)[:, 0]
