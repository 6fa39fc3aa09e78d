"""Benchmark: controller and observer synthesis on biped3d's stored orbit, JSON on stdout.

Runs :func:`synth.design.run.design` (full-state and, with ``--modulo-yaw``, modulo
yaw), then the nonlinear checks: the state feedback with the final xi from 1e-3
off the orbit over 30 strides (per-stride contraction ratio vs the computed rho) and
the synthesized observer's 90 % velocity-error test. Progress lines go to stderr.

Usage: ``python -m bench.design [MODEL] [--modulo-yaw] [--no-yaw-measurements]
[--strides N] [--out FILE]``.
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


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", nargs="?", default="biped3d")
    parser.add_argument("--modulo-yaw", action="store_true")
    parser.add_argument("--no-yaw-measurements", action="store_true")
    parser.add_argument("--strides", type=int, default=30)
    parser.add_argument("--out", help="also write the design result file here")
    args = parser.parse_args(argv)
    model = importlib.import_module(f"generated.{args.model}").model
    orbit = load_orbit(model)

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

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
