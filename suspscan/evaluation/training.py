"""Training and held-out evaluation of the SVM evaluator, from simulated drives.

Training data (:func:`training_scenarios`): every vehicle of :data:`TRAINING_VEHICLES` on rig roads (a 1.3 Hz
sine, the sweep, a 0.4 Hz rect) and ISO 8608 classes A-D at several speeds; passive,
skyhook, groundhook and random damper control; sprung-mass load 0.9-1.1; sensor noise
0.5-2x the defaults; in-spec initial offsets up to 0.1 m/s^2; on the driven roads, sags
and crests of 0.15-0.3 m/s^2 and braking at 0.8 g seen through a 0.7 deg mount tilt;
healthy runs and sensor biases of both signs from 0.3 to 10 m/s^2. Signal loss and
random noise stay out of training, so that the held-out runs test untrained fault types.

Held-out data (:func:`heldout_scenarios`) shares no profile, seed or vehicle-road-
controller-load combination with training.

Window labels, per residual k: 1 for windows ending at least ``settle_k`` after the
onset of a fault on sensor k, with settle_k = c_k / |lambda_k| + the window length; 0
for every window of a healthy run, before an onset, or while the other sensor is faulty;
windows in the first settle_k after an onset are left out of training (they are neither
clearly healthy nor clearly faulty). c = (0.5, 3.0) time constants. For r1 the whole
window lies where the residual has reached 39 % of its final value and still rises:
labelling the rising part as faulty teaches the SVM that a growing residual, whose
window std is large, is a fault too, which catches signal loss within 0.4 s and body
sensor noise. For the slow r2 the same rule (c_2 = 1) put rough-road windows on the
faulty side (11.6 false alarms per hour held out), so r2 keeps the settled rule: 95 %.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from suspscan.config.vehicle import Vehicle, load_vehicle
from suspscan.datatypes import SensorLog
from suspscan.diagnosis.evaluator import DEFAULT_KERNEL, KERNELS, Evaluator, fit_classifier
from suspscan.diagnosis.features import FeaturePipeline
from suspscan.formats import write_log
from suspscan.model.observer import design_for_vehicle, residuals
from suspscan.simulation.faults import SENSORS, Fault, fault_intervals, label_events, parse_fault
from suspscan.simulation.logs import faulty_measurements
from suspscan.simulation.quarter_car import simulate
from suspscan.simulation.roads import parse_road
from suspscan.simulation.sensors import default_sensors
from suspscan.version import __version__

TRAINING_VEHICLES = ("ctms_bus", "genesis_coupe", "mathworks_qcar")
"""The built-in vehicles of the training and held-out data, named here: a built-in config
added later does not change the frozen model's data (nor its hash) until it is listed."""
RATE = 500.0  # simulated output rate [Hz]
TRAIN_HOP_S = 0.5  # spacing of training windows [s]


@dataclass(frozen=True)
class Scenario:
    """One simulated run."""

    vehicle: str
    road: str
    controller: str
    load: float
    noise: float
    faults: tuple[Fault, ...]
    seed: int
    duration_s: float = 30.0
    offsets: tuple[float, float] = (0.0, 0.05)  # in-spec initial sensor biases [m/s^2]
    tilt_deg: tuple[float, float] = (0.0, 0.0)  # sensor mount pitch misalignment [deg]
    rate_hz: float = RATE
    start_s: float = 0.0  # the log starts this far into the simulated run [s]
    case: str = ""  # the held-out case the run belongs to
    gravity: bool = False  # the sensors report +g at rest

    def to_dict(self) -> dict[str, Any]:
        return {
            "vehicle": self.vehicle,
            "road": self.road,
            "controller": self.controller,
            "load": self.load,
            "noise": self.noise,
            "faults": [f.spec for f in self.faults],
            "seed": self.seed,
            "duration_s": self.duration_s,
            "offsets": list(self.offsets),
            "tilt_deg": list(self.tilt_deg),
            "rate_hz": self.rate_hz,
            "start_s": self.start_s,
            "case": self.case,
        } | ({"gravity": True} if self.gravity else {})


def drive_events(i: int, road: str) -> str:
    """The vertical curves and braking of driven run i, as road-spec events: every
    third run a sag or a crest of 0.15-0.3 m/s^2 for 6 s (before, across or after a
    fault onset at 8 s), every fifth run braking at 0.8 g for 2 s."""
    if not road.startswith(("iso", "bumps")):
        return ""  # a rig has no vertical curves and does not brake
    events = ""
    if i % 3 == 1:
        kind = ("sag", "crest")[(i // 3) % 2]
        events += f"+{kind}:{(0.15, 0.3)[(i // 6) % 2]:g}@{(3.0, 6.0, 12.0)[(i // 12) % 3]:g}-"
        events += f"{(3.0, 6.0, 12.0)[(i // 12) % 3] + 6:g}"
    if i % 5 == 2:
        events += "+brake:7.8@15-17"
    return events


IN_SPEC_OFFSETS = ((-0.1, 0.05), (0.0, 0.05), (0.1, 0.05), (0.0, -0.1), (0.0, 0.1), (0.0, 0.05))
"""Initial (factory) biases of the two sensors in training, within the +-0.1 m/s^2 that
must stay healthy, one sensor at a time off the default. Opposite offsets of 0.1 on both
would differ by 0.2 m/s^2, the smallest bias that must be found. [m/s^2]"""
TILT_DEG = 0.7
"""Mount tilt of the training runs that brake: 0.7 deg under 0.8 g leaks 0.096 m/s^2,
inside the 0.1 m/s^2 that must stay healthy. [deg]"""


def training_scenarios() -> list[Scenario]:
    # The rig profiles differ from the fixtures' (a 1 Hz sine, a 0.5 Hz rect), so that
    # the held-out fixture scenarios share no profile with training.
    roads = ["sine:1.3", "sweep", "rect:0.4", "iso:A@50", "iso:B@70", "iso:C@40", "iso:D@30", "iso:D@65", "iso:B@100"]
    controllers = ["passive", "skyhook", "groundhook", "random"]
    loads = [0.9, 1.0, 1.1]
    noises = [0.5, 1.0, 2.0]
    # Small biases near the detection limit, and large ones up to half the body sensor's
    # range, so that the boundary holds beyond the paper's 0.5 m/s^2.
    magnitudes = [-10.0, -4.0, -1.2, -0.8, -0.5, -0.3, 0.3, 0.5, 0.8, 1.2, 2.0, 4.0, 10.0, -2.0]

    out = []
    i = 0
    for vehicle in TRAINING_VEHICLES:
        for road in roads:
            for variant in range(4):
                faults: tuple[Fault, ...] = ()
                if variant:
                    # Variants 1 and 2 put the bias on each sensor, variant 3 alternates.
                    sensor = ("sprung", "unsprung")[(variant - 1) % 2 if variant < 3 else (i // 4) % 2]

                    faults = (Fault(sensor, "bias", magnitudes[i % len(magnitudes)], 8.0),)
                events = drive_events(i, road)
                tilt = (TILT_DEG, 0.0) if (i // 5) % 2 else (0.0, TILT_DEG)
                out.append(
                    Scenario(
                        vehicle,
                        road + events,
                        controllers[i % 4],
                        loads[i % 3],
                        noises[(i // 3) % 3],
                        faults,
                        seed=100 + i,
                        # Each healthy disturbance alone, not stacked: no offset off
                        # the default while braking through a tilt.
                        offsets=(0.0, 0.05) if "brake" in events else IN_SPEC_OFFSETS[i % len(IN_SPEC_OFFSETS)],
                        tilt_deg=tilt if "brake" in events else (0.0, 0.0),
                    )
                )
                i += 1
    return out


# name, format, road, duration [s], rate [Hz], controller, faults, gravity, writer options
PAPER_SCENARIOS = [
    (
        "fig07_sine_bias.mcap",
        "mcap",
        "sine",
        25,
        1000,
        "skyhook",
        ["sprung:bias:0.5@4", "unsprung:bias:0.5@17"],
        False,
        {},
    ),
    (
        "fig08_sweep_bias.bag",
        "ros1",
        "sweep",
        12,
        1000,
        "skyhook",
        ["sprung:bias:0.5@2", "unsprung:bias:0.5@7"],
        False,
        {},
    ),
    ("fig09_rect_bias.csv", "csv", "rect", 14, 500, "skyhook", ["sprung:bias:0.5@3", "unsprung:bias:0.5@9"], False, {}),
    (
        "fig12_sweep_eval",
        "ros2-sqlite3",
        "sweep",
        15,
        100,
        "skyhook",
        ["sprung:bias:0.5@5", "unsprung:bias:0.5@10"],
        False,
        {},
    ),
    (
        "fig13_sine_eval_json.mcap",
        "mcap-json",
        "sine",
        15,
        500,
        "passive",
        ["sprung:bias:0.5@5", "unsprung:bias:0.5@10"],
        False,
        {},
    ),
    ("fig14_sweep_sprung_loss", "ros2-mcap", "sweep", 20, 100, "skyhook", ["sprung:loss@7-15"], False, {}),
    (
        "fig15_sine_unsprung_loss.bag",
        "ros1",
        "sine",
        20,
        500,
        "random",
        ["unsprung:loss@7-15"],
        False,
        {"compression": "bz2"},
    ),
    ("fig16_sweep_sprung_noise.csv", "csv", "sweep", 20, 500, "skyhook", ["sprung:noise:0.5@12"], False, {}),
    ("fig17_sine_unsprung_noise.mcap", "mcap", "sine", 20, 500, "skyhook", ["unsprung:noise:2@12"], True, {}),
    ("healthy_sine", "ros2-sqlite3", "sine", 20, 100, "skyhook", [], False, {}),
    ("healthy_sweep_json.mcap", "mcap-json", "sweep", 20, 500, "skyhook", [], True, {}),
    ("healthy_rect", "ros2-mcap", "rect", 20, 100, "skyhook", [], False, {}),
]
"""The paper's scenarios (Figs. 7-17) and a healthy run of each rig road, as the fixtures
write them (``fixtures/make_fixtures.py``)."""

HELDOUT_NOISE = (2.0, 5.0, 10.0, 20.0, 40.0)  # held-out noise levels, a detection-limit sweep [m/s^2]
HELDOUT_DRIVE_S = 340.0  # length of a held-out healthy drive: 216 of them make 20.4 h [s]
MID_DRIVE_S = 20.0  # held-out drives start this far into the simulated run, at speed [s]
DELAY_SEEDS = 20  # seeds per fixture scenario for the delay percentiles


def random_drive_events(rng: np.random.Generator, duration_s: float) -> str:
    """Sags and crests (0.1-0.3 m/s^2, 3-8 s) about every 40 s and braking (0.3-0.8 g,
    1-3 s) about every 60 s, at random times."""
    events = ""
    curves = np.arange(5.0, duration_s - 10, 40.0)
    for start in curves + rng.uniform(0, 20, len(curves)):
        kind = ("sag", "crest")[int(rng.integers(2))]
        events += f"+{kind}:{rng.uniform(0.1, 0.3):.3f}@{start:.1f}-{start + rng.uniform(3, 8):.1f}"
    brakes = np.arange(10.0, duration_s - 10, 60.0)
    for start in brakes + rng.uniform(0, 30, len(brakes)):
        events += f"+brake:{rng.uniform(0.3, 0.8) * 9.80665:.3f}@{start:.1f}-{start + rng.uniform(1, 3):.1f}"
    return events


def heldout_scenarios() -> list[Scenario]:
    """The held-out set; each run's ``case`` names what it tests.

    - Healthy drives, 20.4 h: every vehicle on ISO A-E and bumps at speeds training
      does not use, every controller, load 0.8-1.2, random vertical curves and braking
      through a tilt of up to 0.7 deg (at most 0.1 m/s^2), in-spec offsets, each
      starting mid-drive (``MID_DRIVE_S`` into the simulation).
    - Every fixture scenario (the paper's Figs. 7-17) over ``DELAY_SEEDS`` seeds.
    - 0.2 m/s^2 biases on each sensor (the smallest that must be found), static offsets
      of 0.1 (healthy) and 0.25 m/s^2 (faults) from the start, 10 s rig runs with a
      1 m/s^2 bias at 3 s, and the noise-level sweep.

    Seeds count up from 20000 (drives) and 30000 (the rest), apart from training's.
    """
    vehicles = list(TRAINING_VEHICLES)
    controllers = ["passive", "skyhook", "groundhook", "random"]
    out: list[Scenario] = []

    def add(vehicle: str, road: str, faults: tuple[Fault, ...], case: str, **options: Any) -> None:
        options = {"controller": controllers[len(out) % 4], "seed": 30000 + len(out), **options}
        out.append(Scenario(vehicle, road, options.pop("controller"), 1.0, 1.0, faults, case=case, **options))

    roads = ["iso:A@110", "iso:B@90", "iso:C@60", "iso:D@45", "iso:E@25", "bumps@40"]
    for vehicle, road, controller, load in itertools.product(vehicles, roads, controllers, (0.8, 1.0, 1.2)):
        i = len(out)
        rng = np.random.default_rng([20000, i])
        tilt = float(rng.uniform(0, 0.7))
        offsets = (float(rng.uniform(-0.1, 0.1)), 0.05) if i % 2 else (0.0, float(rng.uniform(-0.1, 0.1)))
        out.append(
            Scenario(
                vehicle,
                road + random_drive_events(rng, HELDOUT_DRIVE_S),
                controller,
                load,
                1.0 + (i % 3) * 0.5,
                (),
                seed=20000 + i,
                duration_s=HELDOUT_DRIVE_S,
                offsets=offsets,
                tilt_deg=(tilt, 0.0) if i % 2 else (0.0, tilt),
                start_s=MID_DRIVE_S,
                case="healthy drive",
            )
        )
    for name, _, road, duration, rate, controller, faults, _, _ in PAPER_SCENARIOS:
        for _ in range(DELAY_SEEDS):
            specs = tuple(parse_fault(f) for f in faults)
            add(
                "genesis_coupe",
                road,
                specs,
                name.split(".")[0],
                controller=controller,
                duration_s=float(duration),
                rate_hz=float(rate),
            )
    for vehicle, road, sensor, sign in itertools.product(
        vehicles, ["sine:1.6", "rect:0.7", "iso:B@80", "iso:C@55"], SENSORS, (1.0, -1.0)
    ):
        add(vehicle, road, (Fault(sensor, "bias", 0.2 * sign, 10.0),), f"{sensor} bias 0.2")
    for vehicle, road, size, sensor, sign in itertools.product(
        vehicles, ("iso:B@80", "sine:0.9"), (0.1, 0.25), SENSORS, (1.0, -1.0)
    ):
        if size < 0.2:  # an in-spec factory offset: healthy
            offsets = (size * sign, 0.0) if sensor == "sprung" else (0.0, size * sign)
            add(vehicle, road, (), f"{sensor} offset 0.1 (healthy)", offsets=offsets)
        else:  # the same from the start, out of spec: a fault
            add(vehicle, road, (Fault(sensor, "bias", size * sign, 0.0),), f"{sensor} offset 0.25", offsets=(0.0, 0.0))
    for seed, sensor in itertools.product(range(DELAY_SEEDS), SENSORS):
        add(
            "genesis_coupe",
            ("sine:1.6", "sweep", "rect:0.7")[seed % 3],
            (Fault(sensor, "bias", 1.0, 3.0),),
            f"10 s rig, {sensor} bias 1 at 3 s",
            controller="skyhook",
            duration_s=10.0,
        )
    for vehicle, road, level, sensor in itertools.product(vehicles, ("sine:1.6", "iso:C@70"), HELDOUT_NOISE, SENSORS):
        add(vehicle, road, (Fault(sensor, "noise", level, 12.0),), f"{sensor} noise {level:04.1f}")
    return out


def run_scenario(s: Scenario, vehicles: dict[str, Vehicle]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Simulate a scenario: (time [s], measured a_s and a_u [m/s^2], truth (N, 2))."""
    v = vehicles[s.vehicle]
    sensors = tuple(
        replace(m, noise_std=m.noise_std * s.noise, bias=bias, tilt_deg=tilt)
        for m, bias, tilt in zip(default_sensors(v, s.gravity), s.offsets, s.tilt_deg, strict=True)
    )
    sim = simulate(
        v,
        parse_road(s.road),
        s.duration_s + s.start_s,
        s.rate_hz,
        s.controller,
        sensors=sensors,
        sprung_mass_scale=s.load,
        seed=s.seed,
    )
    # A log that starts mid-drive: the first start_s of the run are not logged, and the
    # faults count from the log's start.
    keep = sim.time_s >= s.start_s - 1e-9
    faults = [
        replace(f, start_s=f.start_s + s.start_s, end_s=None if f.end_s is None else f.end_s + s.start_s)
        for f in s.faults
    ]
    y, truth = faulty_measurements(sim, sensors, faults, np.random.default_rng([s.seed, 7]))
    return sim.time_s[keep] - s.start_s, y[keep], truth[keep]


def write_scenario_log(s: Scenario, vehicle: Vehicle, path: Path) -> None:
    """Simulate a scenario and write it as a CSV log with its labels (columns and
    sidecar), as the held-out benchmarks analyse it."""
    t, y, truth = run_scenario(s, {s.vehicle: vehicle})
    intervals = fault_intervals(list(s.faults))
    log = SensorLog(t, y, truth, s.to_dict())
    doc = {
        "schema": "suspscan.labels/1",
        "start_ns": log.start_ns,
        "intervals": {k: [[a, b] for a, b in v] for k, v in intervals.items()},
        "faults": [f.to_dict() for f in s.faults],
        "meta": s.to_dict(),
    }
    channels = {"sprung": "sprung_accel", "unsprung": "unsprung_accel"}
    write_log(path, log, channels, label_events(log.start_ns, intervals), doc, "csv")


SETTLE_TIME_CONSTANTS = (0.5, 3.0)  # c_k of the module doc [-]


def settle_s(vehicle: Vehicle, pipeline: FeaturePipeline) -> tuple[float, float]:
    """Per residual: c_k time constants of its eigenvalue plus one window. [s]"""
    c, lam = SETTLE_TIME_CONSTANTS, vehicle.eigenvalues
    return (c[0] / abs(lam[0]) + pipeline.window_s, c[1] / abs(lam[1]) + pipeline.window_s)


def window_labels(t_win: np.ndarray, faults: tuple[Fault, ...], settle: tuple[float, float]) -> np.ndarray:
    """Per window and residual: 1 faulty, 0 healthy, -1 left out (see the module doc)."""
    labels = np.zeros((len(t_win), 2), dtype=int)
    for f in faults:
        k = 0 if f.sensor == "sprung" else 1
        end = np.inf if f.end_s is None else f.end_s
        labels[(t_win >= f.start_s) & (t_win < f.start_s + settle[k]) & (t_win < end), k] = -1
        labels[(t_win >= f.start_s + settle[k]) & (t_win < end), k] = 1
    return labels


def build_dataset(
    scenarios: list[Scenario], pipeline: FeaturePipeline, progress: Callable[[float], None] | None = None
) -> dict[str, np.ndarray]:
    """Window features and labels of every scenario, and the raw-sensor features of the
    ablation (the same statistics of a_s and a_u instead of r1 and r2)."""
    vehicles = {name: load_vehicle(name) for name in {s.vehicle for s in scenarios}}
    observers = {name: design_for_vehicle(v)[0] for name, v in vehicles.items()}
    X = {0: [], 1: []}
    Xs = {0: [], 1: []}
    y = {0: [], 1: []}
    run = {0: [], 1: []}
    raw = replace(pipeline, dc_gain=(1.0, 1.0), hop_s=TRAIN_HOP_S)
    for i, s in enumerate(scenarios):
        t, meas, _ = run_scenario(s, vehicles)
        fio = observers[s.vehicle]
        dc = np.diag(fio.sensor_bias_dc_gain())
        hop = replace(pipeline.for_design((dc[0], dc[1]), fio.eigenvalues), hop_s=TRAIN_HOP_S)
        r = residuals(fio, meas, RATE)
        feats = hop.transform(r, RATE, t)
        sensor_feats = raw.transform(meas, RATE, t)
        labels = window_labels(feats.time_s, s.faults, settle_s(vehicles[s.vehicle], pipeline))
        for k in range(2):
            keep = (labels[:, k] >= 0) & feats.valid[:, k]
            X[k].append(feats.X(k)[keep])
            Xs[k].append(sensor_feats.X(k)[keep])
            y[k].append(labels[keep, k])
            run[k].append(np.full(int(keep.sum()), i))
        if progress is not None:
            progress((i + 1) / len(scenarios))
    return {
        **{f"X{k}": np.concatenate(X[k]) for k in range(2)},
        **{f"S{k}": np.concatenate(Xs[k]) for k in range(2)},
        **{f"y{k}": np.concatenate(y[k]) for k in range(2)},
        **{f"run{k}": np.concatenate(run[k]) for k in range(2)},
    }


CV_SCHEMES = ("grouped", "leave_one_vehicle_out", "shuffled")
"""How the windows are split: by run (StratifiedGroupKFold, 5 folds), by vehicle (one
fold per vehicle), or shuffled (StratifiedKFold, the optimistic figure: overlapping
windows of one run fall on both sides)."""


def cross_validate(
    X: np.ndarray, y: np.ndarray, kernel: str, groups: np.ndarray, scheme: str = "grouped", seed: int = 0
) -> dict[str, Any]:
    """F0.5 per fold, their mean, and the summed confusion matrix of one kernel;
    ``groups`` is the run (for ``grouped``) or the vehicle (``leave_one_vehicle_out``)
    of each window."""
    from sklearn.model_selection import LeaveOneGroupOut, StratifiedGroupKFold, StratifiedKFold

    from suspscan.diagnosis.metrics import f_beta

    if scheme == "grouped":
        splits = StratifiedGroupKFold(5, shuffle=True, random_state=seed).split(X, y, groups)
    elif scheme == "leave_one_vehicle_out":
        splits = LeaveOneGroupOut().split(X, y, groups)
    else:
        splits = StratifiedKFold(5, shuffle=True, random_state=seed).split(X, y)
    scores, cm = [], np.zeros((2, 2), dtype=int)
    for train, test in splits:
        pred = fit_classifier(X[train], y[train], kernel).predict(X[test]).astype(int)
        tp = int(np.sum((pred == 1) & (y[test] == 1)))
        fp = int(np.sum((pred == 1) & (y[test] == 0)))
        fn = int(np.sum((pred == 0) & (y[test] == 1)))
        tn = int(np.sum((pred == 0) & (y[test] == 0)))
        scores.append(f_beta(tp, fp, fn))
        cm += np.array([[tn, fp], [fn, tp]])
    return {"f0_5": float(np.mean(scores)), "f0_5_folds": scores, "confusion": cm.tolist()}


def train(
    progress: Callable[[str, float], None] | None = None, scenarios: list[Scenario] | None = None
) -> tuple[Evaluator, dict[str, Any]]:
    """Regenerate the training data, cross-validate every kernel, fit the default one.

    Returns the frozen evaluator and the Table III/IV results.
    """
    scenarios = scenarios or training_scenarios()
    reference = load_vehicle("genesis_coupe")
    fio, _, _ = design_for_vehicle(reference)
    dc = np.diag(fio.sensor_bias_dc_gain())
    pipeline = FeaturePipeline(dc_gain=(1.0, 1.0)).for_design((float(dc[0]), float(dc[1])), reference.eigenvalues)
    data = build_dataset(scenarios, pipeline, (lambda f: progress("simulating", f)) if progress else None)
    results: dict[str, Any] = {"kernels": {}, "ablation": {}, "windows": {}, "runs": len(scenarios)}
    vehicle_of_run = np.array([s.vehicle for s in scenarios])
    steps = 2 * (len(KERNELS) * len(CV_SCHEMES) + 1)  # an upper bound, for the progress bar
    done = 0
    for k, sensor in enumerate(("sprung", "unsprung")):
        X, y, run = data[f"X{k}"], data[f"y{k}"], data[f"run{k}"]
        groups = {"grouped": run, "leave_one_vehicle_out": vehicle_of_run[run], "shuffled": run}
        results["windows"][sensor] = {"healthy": int(np.sum(y == 0)), "faulty": int(np.sum(y == 1))}
        # Leaving one vehicle out needs two of them.
        schemes = [c for c in CV_SCHEMES if c != "leave_one_vehicle_out" or len(set(vehicle_of_run)) > 1]
        for kernel in KERNELS:
            for scheme in schemes:
                per = results["kernels"].setdefault(kernel, {}).setdefault(sensor, {})
                per[scheme] = cross_validate(X, y, kernel, groups[scheme], scheme)
                done += 1
                if progress:
                    progress("cross-validating", done / steps)
        results["ablation"][sensor] = cross_validate(data[f"S{k}"], y, DEFAULT_KERNEL, run)
        done += 1
        if progress:
            progress("cross-validating", done / steps)
    import sklearn

    classifiers = tuple(fit_classifier(data[f"X{k}"], data[f"y{k}"], DEFAULT_KERNEL) for k in range(2))
    provenance = {
        "suspscan_version": __version__,
        "scikit_learn_version": sklearn.__version__,
        "scenarios": [s.to_dict() for s in scenarios],
        "sample_rate_hz": RATE,
        "train_hop_s": TRAIN_HOP_S,
        "labels": (
            "see suspscan.evaluation.training: settle_k = c_k/|lambda_k| + window_s after onset left out, "
            "c = (0.5, 3)"
        ),
    }
    evaluator = Evaluator(
        pipeline=pipeline,
        classifiers=classifiers,  # type: ignore[arg-type]
        kernel=DEFAULT_KERNEL,
        vehicles=tuple(sorted({s.vehicle for s in scenarios})),
        provenance=provenance,
        metrics={
            "cv": {
                kern: {s: {scheme: cv["f0_5"] for scheme, cv in per.items()} for s, per in v.items()}
                for kern, v in results["kernels"].items()
            },
            "ablation": {s: v["f0_5"] for s, v in results["ablation"].items()},
        },
        model_id=f"suspscan-svm-{DEFAULT_KERNEL}-{__version__}",
    )
    return evaluator, results


def results_markdown(results: dict[str, Any]) -> str:
    """Tables III-IV style: F0.5 of every kernel per residual under each split, and
    the ablation."""
    lines = [
        "| Kernel | Kernel scale | Residual | Grouped by run | Leave one vehicle out | Shuffled windows |",
        "|---|---|---|---|---|---|",
    ]
    names = {
        "linear": ("Linear", "-"),
        "quadratic": ("Quadratic", "-"),
        "rbf-0.5": ("Gaussian RBF", "0.5"),
        "rbf-2": ("Gaussian RBF", "2"),
    }
    for kernel, per in results["kernels"].items():
        name, scale = names[kernel]
        for k, sensor in enumerate(("sprung", "unsprung")):
            cells = " | ".join(
                f"{per[sensor][scheme]['f0_5']:.4f}" if scheme in per[sensor] else "-" for scheme in CV_SCHEMES
            )
            lines.append(f"| {name} | {scale} | r{k + 1} | {cells} |")
    ab = results["ablation"]
    lines.append(
        f"| Gaussian RBF on sensor signals, no residuals (ablation) | 2 | r1 / r2 | "
        f"{ab['sprung']['f0_5']:.4f} / {ab['unsprung']['f0_5']:.4f} | | |"
    )
    w = results["windows"]
    lines.append("")
    lines.append(
        f"F0.5 on {w['sprung']['healthy'] + w['sprung']['faulty']} windows of residual 1 "
        f"({w['sprung']['faulty']} faulty) and {w['unsprung']['healthy'] + w['unsprung']['faulty']} of residual 2 "
        f"({w['unsprung']['faulty']} faulty) from {results['runs']} runs. Grouped: 5-fold StratifiedGroupKFold "
        "with every window of a run in one fold. Leave one vehicle out: one fold per vehicle. Shuffled: 5-fold "
        "StratifiedKFold over windows, which overlap by half, so a test window's neighbour is in training; it is "
        "the optimistic figure, shown for comparison. The ablation is grouped by run."
    )
    return "\n".join(lines) + "\n"


def results_json(results: dict[str, Any]) -> str:
    return json.dumps(results, indent=2, sort_keys=True) + "\n"
