"""Benchmark of the closed-loop simulation of biped3d; prints JSON to stdout.

``stride_with_observer``: one stride (R step + L step, event location and
contact checks) of plant + observer (36 states) at rtol = atol = 1e-8, the scipy route
(``solve_ivp`` calling the compiled field from Python: the reference) against the
compiled route (:mod:`synth.sim.stepper`), timed alternately in one run (median of
ROUNDS); accuracy of each: the periodicity error ``max |P(z*) - z*|`` of one stride from
the orbit with an exact estimate, and the field evaluations of one stride (its two steps
integrated again from their starts, no events; the integration's own, not the dense
output's, which the stepper makes only for the steps evaluated inside). These use the
orbit's controller (20 ms output settling); ``stride_with_observer_design`` is the same
with the stored design's controller, whose output gains (biped3d: 200 ms) set the
evaluations per stride far more than the phase curves do. The same for the plant alone
(``stride_plant``); ``walk_100_strides``: 100 strides of the walk experiment itself
(:func:`synth.experiments.walks.walk` with the friction cone, records, trace and metrics)
on both routes (``WalkSettings.integrator``; the compiled one WALK_ROUNDS times, median);
``batch``: 100 independent strides from perturbed states by ``simulate_batch`` on 1 and
on 2 threads; ``first_compile``:
generating and compiling the four loop libraries (plant and observer, both domains)
into an empty folder.

``evaluations_vs_output_gains``: what sets the evaluations per step (the plant loop's
first step from the orbit's start, no events): the output gains scaled by GAIN_FACTORS
(k_p by f², k_d by f, so the output poles by f) at three tolerances, and the orbit's
gains with the phase curves cut to TRUNCATED_DEGREES (the same rtol 1e-8).

Also: seconds per stride of both loops at several tolerances on the compiled route,
the gait-optimization statistics from gait.json and the orbit's exactness.
Run: python -m bench.simulate > simulate.json
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from bench import run
from synth.control.observer import (
    IMU_BODIES,
    MeasurementModel,
    high_gain_observer,
    velocity_error_start,
)
from synth.experiments.walks import WalkSettings, walk
from synth.gaits.closed_loop import measure_exactness
from synth.gaits.gait import load_gait
from synth.gaits.orbit import load_orbit
from synth.sim.batch import simulate_batch
from synth.sim.hybrid import simulate
from synth.sim.loops import loop_definition
from synth.sim.stepper import compiled_loop, loop_library

MODEL = "biped3d"
REPEATS = 5
#: Alternating rounds of the side-by-side comparisons (median reported).
ROUNDS = 7
#: Runs of the compiled route's 100-stride walk (median reported; the scipy route's
#: ~20 s walk runs once).
WALK_ROUNDS = 3
#: Tolerance of the side-by-side comparisons (rtol = atol = 1e-8).
COMPARISON_TOL = 1e-8
#: Independent strides of the batch comparison and their velocity perturbation (rad/s).
BATCH = 100
BATCH_PERTURBATION = 1e-4
TOLERANCES = (1e-6, 1e-7, 1e-8, 1e-10, 1e-12)
#: Observer bandwidth for the benchmark's gains (rad/s), as in the fivelink test.
BANDWIDTH = 40.0
#: Friction coefficient of the timed walk (the paper experiments' mu).
WALK_MU = 0.6
#: Scalings of the output poles and degrees of the cut phase curves of
#: ``evaluations_vs_output_gains``.
GAIN_FACTORS = (0.25, 0.5, 1.0, 2.0, 4.0)
GAIN_TOLERANCES = (1e-6, 1e-8, 1e-10)
TRUNCATED_DEGREES = (40, 20, 12)


def _best(fn, repeats: int = REPEATS) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def _side_by_side(run_reference, run_new, accuracy, rounds=ROUNDS):  # type: ignore[no-untyped-def]
    """Alternate the two routes ``rounds`` times; medians, ratio and each route's accuracy."""
    reference, new = [], []
    for _ in range(rounds):
        for fn, out in ((run_reference, reference), (run_new, new)):
            start = time.perf_counter()
            fn()
            out.append(time.perf_counter() - start)
    ref_s, new_s = statistics.median(reference), statistics.median(new)
    return {
        "reference_s": ref_s,
        "new_s": new_s,
        "speedup": ref_s / new_s,
        "reference_rounds_s": reference,
        "new_rounds_s": new,
        **accuracy,
    }


def _stride_comparison(model, feedback, domain, z_start, z_star):  # type: ignore[no-untyped-def]
    tol = COMPARISON_TOL

    def stride(z, integrator):  # type: ignore[no-untyped-def]
        return simulate(
            model, feedback, domain, z, steps=2, rtol=tol, atol=tol, integrator=integrator
        )

    accuracy = {}
    for route, integrator in (("reference", "scipy"), ("new", "compiled")):
        sim = stride(z_star, integrator)
        accuracy[f"{route}_periodicity_error_abs"] = float(np.max(np.abs(sim.x - z_star)))
    accuracy["field_evaluations_per_stride"] = _evaluations_per_stride(
        model, feedback, domain, z_start
    )
    accuracy["rtol"] = accuracy["atol"] = tol
    return _side_by_side(
        lambda: stride(z_start, "scipy"), lambda: stride(z_start, "compiled"), accuracy
    )


def _batch_comparison(model, ctl, domain, x0):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    starts = np.tile(x0, (BATCH, 1))
    starts[:, model.n_q :] += BATCH_PERTURBATION * rng.standard_normal((BATCH, model.n_q))
    kw = {"steps": 2, "rtol": COMPARISON_TOL, "atol": COMPARISON_TOL, "errors": "return"}
    one = simulate_batch(model, ctl, domain, starts, workers=1, **kw)
    two = simulate_batch(model, ctl, domain, starts, workers=2, **kw)
    same = all(
        type(a) is type(b) and (not hasattr(a, "x") or np.array_equal(a.x, b.x))
        for a, b in zip(one, two, strict=True)
    )
    out = _side_by_side(
        lambda: simulate_batch(model, ctl, domain, starts, workers=1, **kw),
        lambda: simulate_batch(model, ctl, domain, starts, workers=2, **kw),
        {"strides": BATCH, "two_threads_equal_one_thread_bitwise": same},
        rounds=3,
    )
    out["reference"] = "1 thread"
    out["new"] = "2 threads"
    return out


def _walk_100(model, observer, orbit, z0):  # type: ignore[no-untyped-def]
    """100 strides of the walk experiment itself (synth.experiments.walks.walk: friction
    cone, records, trace and metrics), on both routes."""

    def run(integrator):  # type: ignore[no-untyped-def]
        settings = WalkSettings(mu=WALK_MU, integrator=integrator)
        start = time.perf_counter()
        result = walk(
            model, observer, orbit, z0[: model.n_x], z0[model.n_x :], steps=200,
            settings=settings,
        )  # fmt: skip
        return time.perf_counter() - start, result

    ref_s, reference = run("scipy")  # ~20 s: once
    rounds = [run("compiled") for _ in range(WALK_ROUNDS)]
    new_s, new = statistics.median(t for t, _ in rounds), rounds[-1][1]
    return {
        "strides": 100,
        "rtol": WalkSettings().rtol,
        "mu": WALK_MU,
        "reference_s": ref_s,
        "new_s": new_s,
        "new_rounds_s": [t for t, _ in rounds],
        "speedup": ref_s / new_s,
        "reference_steps_walked": reference.steps,
        "new_steps_walked": new.steps,
        "fell": [r.failure.error if r.failure else None for r in (reference, new)],
        "final_distance": [reference.final_distance, new.final_distance],
    }


def _event_free_segment(model, feedback, domain, z, duration, tol):  # type: ignore[no-untyped-def]
    """The compiled loop's integration from ``z`` over ``duration`` s at rtol = atol =
    ``tol`` with no events (lift = inf), as a step's own segments are integrated."""
    return compiled_loop(model, feedback, domain).integrate(
        0.0, z, duration, rtol=tol, atol=tol, max_step=0.01, mode=1, lift=np.inf
    )


def _evaluations_per_stride(model, feedback, domain, z_start):  # type: ignore[no-untyped-def]
    """Field evaluations of DOP853 over the two steps of one stride from ``z_start`` at
    COMPARISON_TOL: each step integrated again from its own start over its own duration
    (no events), as the stride's segments are."""
    stride = simulate(
        model, feedback, domain, z_start, steps=2, rtol=COMPARISON_TOL, atol=COMPARISON_TOL
    )
    return sum(
        _event_free_segment(
            model, feedback, rec.domain, rec.trajectory(rec.t_start), rec.duration,
            COMPARISON_TOL,
        ).evaluations
        for rec in stride.steps
    )  # fmt: skip


def _evaluations_vs_output_gains(model, controller, domain, x0, duration):  # type: ignore[no-untyped-def]
    """Field evaluations of the plant loop's step from ``x0`` over ``duration`` s (no
    events, as :func:`_evaluations_per_stride`) under scaled output gains and under cut
    phase curves; each with its accepted steps."""

    def count(ctl, tol):  # type: ignore[no-untyped-def]
        segment = _event_free_segment(model, ctl, domain, x0, duration, tol)
        return {"evaluations": segment.evaluations, "steps": len(segment.steps.starts)}

    kp, kd = controller.gains
    by_gain = {}
    for f in GAIN_FACTORS:
        scaled = controller.with_parameters(gains=(kp * f * f, kd * f))
        by_gain[f"{f:g}"] = {
            "gains": [kp * f * f, kd * f],
            **{f"{tol:g}": count(scaled, tol) for tol in GAIN_TOLERANCES},
        }
    by_degree = {}
    for degree in TRUNCATED_DEGREES:
        curves = {}
        for d, curve in controller.curves.items():
            coefficients = curve.coefficients.copy()
            coefficients[:, degree + 1 :] = 0.0
            curves[d] = dataclasses.replace(curve, coefficients=coefficients)
        by_degree[str(degree)] = count(controller.with_parameters(curves=curves), COMPARISON_TOL)
    return {
        "step_s": duration,
        "by_gain_factor": by_gain,
        "by_curve_degree": {
            "full": count(controller, COMPARISON_TOL),
            **by_degree,
            "rtol": COMPARISON_TOL,
        },
    }


def _first_compile(model, controller, observer):  # type: ignore[no-untyped-def]
    """Seconds to generate and compile every loop library of the model into an empty folder."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for feedback in (controller, observer):
            for domain in model.domains:
                definition = loop_definition(model, feedback, domain)
                start = time.perf_counter()
                loop_library(model, definition, Path(tmp))
                out[definition.name] = time.perf_counter() - start
    return {"seconds": sum(out.values()), "libraries_s": out, "target_s": 60.0}


def _designed(model, orbit):  # type: ignore[no-untyped-def]
    """The stored design's controller (generated/<model>/design.json), else xi0."""
    from synth.design.results import stored_design

    controller, _observer, source = stored_design(orbit)
    return controller, source


def main() -> int:
    model = importlib.import_module(f"generated.{MODEL}").model
    gait = load_gait(model)
    orbit = load_orbit(model)
    ctl = orbit.controller
    observer = high_gain_observer(
        orbit.controller, MeasurementModel(IMU_BODIES), orbit.x0[: model.n_q], BANDWIDTH
    )
    x0 = orbit.x0
    x_hat0 = velocity_error_start(x0, 0.1)  # 10 % velocity-estimate error
    # Warm up: compile (cached) and load every function once.
    xa0 = np.concatenate([x0, x_hat0])
    simulate(model, ctl, orbit.domain, x0, steps=2, rtol=1e-8, atol=1e-8)
    simulate(model, observer, orbit.domain, xa0, steps=2, rtol=1e-8, atol=1e-8)
    z_star = np.concatenate([x0, x0])
    print("first compile of the loop libraries", file=sys.stderr, flush=True)
    first_compile = _first_compile(model, ctl, observer)
    print("side by side: stride with observer", file=sys.stderr, flush=True)
    with_observer = _stride_comparison(model, observer, orbit.domain, xa0, z_star)
    print("side by side: plant stride", file=sys.stderr, flush=True)
    plant_only = _stride_comparison(model, ctl, orbit.domain, x0, x0)
    print("batch of 100 strides, 1 vs 2 threads", file=sys.stderr, flush=True)
    batch = _batch_comparison(model, ctl, orbit.domain, x0)
    designed, source = _designed(model, orbit)
    walk_observer = observer.with_controller(designed)
    print("side by side: stride with observer, the design's controller", file=sys.stderr)
    with_observer_design = _stride_comparison(model, walk_observer, orbit.domain, xa0, z_star)
    with_observer_design["controller"] = source
    with_observer_design["output_gains"] = list(map(float, designed.gains))
    print("100 strides with observer, both routes", file=sys.stderr, flush=True)
    walk_100 = _walk_100(model, walk_observer, orbit, xa0)
    walk_100["controller"] = source
    print("evaluations against the output gains and the curves' degree", file=sys.stderr)
    by_gains = _evaluations_vs_output_gains(model, ctl, orbit.domain, x0, orbit.step_time)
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
        "stride_with_observer": with_observer,
        "stride_with_observer_design": with_observer_design,
        "stride_plant": plant_only,
        "batch": batch,
        "walk_100_strides": walk_100,
        "first_compile": first_compile,
        "evaluations_vs_output_gains": by_gains,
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
    sys.exit(run(main, "bench.simulate", MODEL))
