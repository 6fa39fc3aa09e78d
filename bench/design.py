"""Benchmark: controller and observer synthesis on biped3d's stored orbit, JSON on stdout.

Runs :func:`synth.design.run.design` (full-state and, with ``--modulo-yaw``, modulo
yaw), then the nonlinear checks: the state feedback with the final xi from 1e-3
off the orbit over 30 strides (per-stride contraction ratio vs the computed rho) and
the synthesized observer's 90 % velocity-error test. Progress lines go to stderr.

With ``--compare`` it runs instead the five controller syntheses side by side, from the
same start (the model's design settings) and on the same orbit: (a) the derivative-free
screening on the true rho (``--screen-starts`` x ``--screen-evaluations``), (b) BFGS on
the true rho with analytic eigenvalue gradients (``--bfgs-evaluations``), (c) BFGS on the
trace-certified rate with the settings' kappa (same budget), (d) BFGS on the true rho
with ``max_k ||A11^k|| <= sqrt(kappa)`` (same budget), (e) the joint BMI. Per
method: final rho per stride and per step, ``max_k ||A11^k||`` computed directly,
iterations, evaluations of A11 and seconds after the shared preparation.

Usage: ``python -m bench.design [MODEL] [--modulo-yaw] [--no-yaw-measurements]
[--strides N] [--out FILE] [--compare [--screen-starts S] [--screen-evaluations E]
[--bfgs-evaluations B]]``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from dataclasses import replace
from typing import Any

from bench import run
from synth.design.observer import estimation_error_test
from synth.design.results import (
    SynthesisResult,
    controller_from_result,
    observer_from_result,
    save_result,
)
from synth.design.run import design
from synth.design.settings import settings_for
from synth.experiments.contraction import stride_contraction
from synth.gaits.orbit import load_orbit


def _evidence(res: SynthesisResult) -> dict[str, Any]:
    return {
        **res.summary(),
        "per_iteration": [
            {
                "iteration": it.iteration,
                "accepted": it.accepted,
                "rho": it.radius,
                "rho_before": it.radius_before,
                "predicted": it.predicted_radius,
                "rate_before": it.rate_before,
                "rate": it.rate,
                "certified_rate": it.predicted_rate,
                "gamma": it.gamma,
                "transient_bound": it.transient_bound,
                "W_condition": it.W_condition,
                "lmi_margin": it.lmi_margin,
                "solves": it.solves,
                "delta_norm": it.delta_norm,
                "trust_radius": it.trust_radius,
                "step_scale": it.step_scale,
                "evaluations": it.evaluations,
                "feedback_ratio": it.feedback,
                "error_estimate": it.error_estimate,
                "eigenvalues": it.eigenvalues,
                "why": it.why,
                "seconds": it.seconds,
            }
            for it in res.iterations
        ],
        "eigenvalues_final": res.eigenvalues_final,
        "feedback_initial": res.feedback_initial,
        "feedback_final": res.feedback_final,
        "effective_parameters": res.effective_parameters,
        "sensitivity_rank": res.sensitivity_rank,
        "reprepares": res.reprepares,
        "seconds_all": res.seconds,
        "notes": {k: v for k, v in res.notes.items() if k != "nonlinear_attempts"},
        "nonlinear_attempts": res.notes.get("nonlinear_attempts"),
    }


def _method_row(res: SynthesisResult) -> dict[str, Any]:
    """One row of the ``--compare`` table."""
    notes = res.notes
    if "bfgs" in notes:
        iterations, evaluations = notes["bfgs"]["iterations"], notes["bfgs"]["evaluations"]
    elif "screening" in notes:
        iterations = len(notes["screening"]["runs"])
        evaluations = sum(run[2] for run in notes["screening"]["runs"])
    else:
        # the start, then each iteration's trials (extrapolated steps try several)
        iterations = len(res.iterations)
        evaluations = 1 + sum(it.evaluations for it in res.iterations)
    return {
        "rho_per_stride": res.spectral_radius_final,
        "rho_per_step": res.spectral_radius_final**0.5,
        "max_k_norm_A11_power_k": res.transient_bound,
        "iterations": iterations,
        "evaluations_of_A11": evaluations,
        "seconds": res.seconds.get("synthesis"),
        "reason": res.reason,
    }


def _compare(model: Any, orbit: Any, args: argparse.Namespace, log: Any) -> dict[str, Any]:
    ctl, _ = settings_for(model)
    base = replace(ctl, modulo_yaw=args.modulo_yaw, screen_starts=0, method="bmi")
    methods = {
        "screening": replace(
            base, screen_starts=args.screen_starts,
            screen_evaluations=args.screen_evaluations, max_iterations=0,
        ),
        "bfgs": replace(base, method="bfgs", bfgs_evaluations=args.bfgs_evaluations),
        "trace": replace(base, method="trace", bfgs_evaluations=args.bfgs_evaluations),
        "bounded": replace(base, method="bounded", bfgs_evaluations=args.bfgs_evaluations),
        "bmi": base,
    }  # fmt: skip
    rows = {}
    for name, options in methods.items():
        log(f"compare: {name} ...")
        result, seconds = design(model, orbit, options, None, progress=log, reference=False)
        assert result.controller is not None
        rows[name] = {**_method_row(result.controller), "prepare_seconds": seconds["prepare"]}
        log(f"compare: {name}: {rows[name]}")
    return {"model": model.name, "modulo_yaw": args.modulo_yaw, "compare": rows}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", nargs="?", default="biped3d")
    parser.add_argument("--modulo-yaw", action="store_true")
    parser.add_argument("--no-yaw-measurements", action="store_true")
    parser.add_argument("--strides", type=int, default=30)
    parser.add_argument("--out", help="also write the design result file here")
    parser.add_argument("--compare", action="store_true", help="the five controller syntheses")
    parser.add_argument("--screen-starts", type=int, default=6)
    parser.add_argument("--screen-evaluations", type=int, default=2000)
    parser.add_argument("--bfgs-evaluations", type=int, default=300)
    args = parser.parse_args(argv)
    model = importlib.import_module(f"generated.{args.model}").model
    orbit = load_orbit(model)

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    if args.compare:
        print(json.dumps(_compare(model, orbit, args, log), indent=1, allow_nan=True))
        return 0
    start = time.perf_counter()
    ctl_options, obs_options = settings_for(model)  # the model's design settings file
    result, seconds = design(
        model,
        orbit,
        replace(ctl_options, modulo_yaw=args.modulo_yaw),
        replace(obs_options, yaw_measurements=not args.no_yaw_measurements),
        progress=log,
    )
    if args.out:
        save_result(result, args.out)
    out: dict[str, Any] = {"model": model.name, "prepare_seconds": seconds["prepare"]}
    ctl = result.controller
    obs = result.observer
    assert ctl is not None and obs is not None
    out["controller"] = _evidence(ctl)
    out["observer"] = _evidence(obs)
    out["synthesis_seconds_after_prepare"] = ctl.seconds["synthesis"] + obs.seconds["synthesis"]
    t0 = time.perf_counter()
    controller = controller_from_result(ctl, orbit)
    # modulo yaw the heading settles to a new constant: leave the yaw out of the deviation
    yaw = (model.coordinates.index("qz"),) if args.modulo_yaw else ()
    contraction = stride_contraction(
        model, controller, orbit.domain, orbit.x0, strides=args.strides, exclude=yaw
    )
    contraction["computed_rho"] = ctl.spectral_radius_final
    contraction["seconds"] = time.perf_counter() - t0
    out["state_feedback_strides"] = contraction
    t0 = time.perf_counter()
    observer = observer_from_result(obs, orbit, controller)
    check = estimation_error_test(model, observer, orbit.domain, orbit.x0)
    check["seconds"] = time.perf_counter() - t0
    out["observer_velocity_error_test"] = check
    out["total_seconds"] = time.perf_counter() - start
    print(json.dumps(out, indent=1, allow_nan=True))
    return 0


if __name__ == "__main__":
    sys.exit(run(main, "bench.design"))
