"""Benchmark of the closed-loop simulation of biped3d; prints JSON to stdout.

Measures seconds per stride (R step + L step, with event location) of the compiled
closed loop, plant only (18 states) and plant + observer (36 states), at several
integrator tolerances, each best of REPEATS; reads the gait-optimization statistics
from gait.json and the orbit's exactness from orbit.json, and re-measures the latter.
Run: python -m bench.simulate > simulate.json
"""

from __future__ import annotations

import importlib
import json
import os
import platform
import sys
import time

import casadi as ca
import numpy as np

from synth.control.observer import (
    IMU_BODIES,
    MeasurementModel,
    high_gain_observer,
)
from synth.gaits.gait import load_gait
from synth.gaits.orbit import load_orbit, measure_exactness
from synth.sim.hybrid import simulate

MODEL = "biped3d"
REPEATS = 5
TOLERANCES = (1e-6, 1e-7, 1e-8, 1e-10, 1e-12)
#: Observer bandwidth for the benchmark's gains (rad/s), as in the fivelink test.
BANDWIDTH = 40.0


def _best(fn, repeats: int = REPEATS) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> int:
    model = importlib.import_module(f"generated.{MODEL}").model
    gait = load_gait(model)
    orbit = load_orbit(model)
    ctl = orbit.controller
    observer = high_gain_observer(
        orbit.controller, MeasurementModel(IMU_BODIES), orbit.x0[: model.n_q], BANDWIDTH
    )
    x0 = orbit.x0
    x_hat0 = x0.copy()
    x_hat0[model.n_q :] *= 1.1  # 10 % velocity-estimate error
    # Warm up: compile (cached) and load every function once.
    xa0 = np.concatenate([x0, x_hat0])
    simulate(model, ctl, orbit.domain, x0, steps=2, rtol=1e-8, atol=1e-8)
    simulate(model, observer, orbit.domain, xa0, steps=2, rtol=1e-8, atol=1e-8)
    plant, augmented, accuracy = {}, {}, {}
    for tol in TOLERANCES:
        print(f"timing strides at rtol = atol = {tol:g}", file=sys.stderr, flush=True)
        plant[f"{tol:g}"] = _best(
            lambda tol=tol: simulate(model, ctl, orbit.domain, x0, steps=2, rtol=tol, atol=tol)
        )
        augmented[f"{tol:g}"] = _best(
            lambda tol=tol: simulate(
                model, observer, orbit.domain, xa0, steps=2, rtol=tol, atol=tol
            )
        )
        # What the tolerance costs in accuracy: one stride from x* should return to x*.
        stride = simulate(model, ctl, orbit.domain, x0, steps=2, rtol=tol, atol=tol)
        accuracy[f"{tol:g}"] = float(np.max(np.abs(stride.x - x0)))
    t, x, u = orbit.samples(200)
    periodicity, invariance = measure_exactness(
        model, ctl, orbit.domain, x0, x, u, trials=10, seed=0
    )
    result = {
        "machine": {
            "nproc": os.cpu_count(),
            "python": platform.python_version(),
            "casadi": ca.__version__,
        },
        "model": MODEL,
        "stride_seconds_plant": plant,
        "stride_seconds_plant_observer": augmented,
        "stride_periodicity_error_abs": accuracy,
        "stride_target_s": 0.2,
        "observer": {
            "measurements": observer.measurement.size,
            "eta_per_domain": int(observer.gains.eta(orbit.domain).size),
            "bandwidth_rad_s": BANDWIDTH,
        },
        "gait_optimization": {
            k: gait.solver.get(k)
            for k in ("seconds", "iterations", "constraint_violation", "status")
        },
        "gait": {
            "speed_m_s": gait.speed,
            "step_length_m": gait.step_length,
            "step_time_s": gait.step_time,
            "cmt": gait.cmt,
        },
        "orbit": {
            "step_time_s": orbit.step_time,
            "degree": orbit.record["degree"],
            "periodicity_error_rel": periodicity,
            "invariance_error_rel": invariance,
            "stored_periodicity_error_rel": orbit.record["periodicity_error"],
            "stored_invariance_error_rel": orbit.record["invariance_error"],
            "fit_max_error_rad": orbit.record["fit_max_error"],
            "fit_max_velocity_error_rad_s": orbit.record["fit_max_velocity_error"],
        },
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
