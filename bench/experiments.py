"""The paper's sec. 6 experiments (figs. 2-6) on biped3d; prints JSON to stdout.

Runs, with a given controller and observer:

* ``velocity_error`` (fig. 2): 90 % error in every velocity estimate, N steps;
* ``push`` (fig. 3): the same plus 70 N on the COM along world x during 20 % of step 5;
* ``no_yaw`` (figs. 4-5): the walk of fig. 2 with an observer without the IMU yaw angles,
  and ``yaw_comparison`` of the two;
* ``initial_controller``: the walk of fig. 2 with the initial controller xi0 (with the
  default controller, the same walk as ``velocity_error``: reported once, not rerun);

and writes the figures (fig. 6: COM top view of both walks and a stick-figure strip) to
``--figures DIR`` if given. Each experiment reports its wall time.

Default controller and observers (without ``--design``): xi0 (the
orbit's controller) with a 40 rad/s high-gain observer on the 15 IMU angles, and for the
walk without yaw the same construction on the 10 roll and pitch angles,
L0 = [2 w C+; w^2 C+] with C+ the pseudo-inverse of the rank-deficient dh/dq: it injects
nothing into the yaw angle and rate, a stand-in only, not a designed observer.
``--design FILE`` takes the controller and observer of a ``synth design`` result file;
``--no-yaw-design FILE`` the observer without yaw.

Run: python -m bench.experiments [--steps 100] [--figures DIR] [--design FILE] > out.json
"""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from bench import run
from modelgen.build import resolve_spec
from synth.control.observer import (
    IMU_BODIES,
    MeasurementModel,
    high_gain_observer,
)
from synth.experiments import (
    PAPER_STEPS,
    Push,
    WalkResult,
    compare_yaw_measurements,
    push_walk,
    velocity_error_walk,
)
from synth.experiments import figures as fig
from synth.gaits.orbit import load_orbit

MODEL = "biped3d"
#: Bandwidth of the default observers (rad/s), as in the fivelink observer test.
BANDWIDTH = 40.0


def _design(path: str, orbit: Any) -> tuple[Any, Any]:
    from synth.design.results import stored_design

    controller, observer, _source = stored_design(orbit, path)
    return controller, observer


def _timed(label: str, fn: Any) -> tuple[Any, float]:
    print(f"experiment {label} ...", file=sys.stderr, flush=True)
    start = time.perf_counter()
    out = fn()
    seconds = time.perf_counter() - start
    status = (
        "survived" if out.survived else f"fell in step {out.failure.step} ({out.failure.error})"
    )
    print(f"  {label}: {out.steps} steps, {status}, {seconds:.1f} s", file=sys.stderr, flush=True)
    return out, seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=PAPER_STEPS)
    parser.add_argument("--figures", type=Path, default=None, help="folder for the PNGs")
    parser.add_argument("--design", default=None, help="synth design result (full IMU)")
    parser.add_argument("--no-yaw-design", default=None, help="observer design without yaw")
    parser.add_argument("--bandwidth", type=float, default=BANDWIDTH)
    args = parser.parse_args(argv)

    model = importlib.import_module(f"generated.{MODEL}").model
    orbit = load_orbit(model)
    q0 = orbit.x0[: model.n_q]
    full, no_yaw = MeasurementModel(IMU_BODIES), MeasurementModel(IMU_BODIES, ("roll", "pitch"))
    controller, observer = orbit.controller, None
    source = f"xi0 + {args.bandwidth:g} rad/s high-gain observer"
    if args.design:
        controller, observer = _design(args.design, orbit)
        source = f"design {args.design}"
    if observer is None:
        observer = high_gain_observer(controller, full, q0, args.bandwidth)
    observer_no_yaw = None
    if args.no_yaw_design:
        observer_no_yaw = _design(args.no_yaw_design, orbit)[1]
        if observer_no_yaw is not None:
            observer_no_yaw = observer_no_yaw.with_controller(controller)
    if observer_no_yaw is None:
        observer_no_yaw = high_gain_observer(
            controller, no_yaw, q0, args.bandwidth, require_rank=False
        )

    # Warm up: compile (cached on disk) and load the augmented fields.
    start = time.perf_counter()
    for obs in (observer, observer_no_yaw):
        velocity_error_walk(model, obs, orbit, steps=1, velocity_error=0.0)
    warmup = time.perf_counter() - start

    results: dict[str, WalkResult] = {}
    timings: dict[str, float] = {}
    n = args.steps
    results["velocity_error"], timings["velocity_error"] = _timed(
        "velocity_error", lambda: velocity_error_walk(model, observer, orbit, steps=n)
    )
    results["push"], timings["push"] = _timed(
        "push", lambda: push_walk(model, observer, orbit, steps=n, push=Push())
    )
    results["no_yaw"], timings["no_yaw"] = _timed(
        "no_yaw",
        lambda: velocity_error_walk(model, observer_no_yaw, orbit, steps=n, name="no_yaw"),
    )
    same_controller = all(
        np.array_equal(controller.xi[d], orbit.controller.xi[d]) for d in model.domains
    )
    if same_controller:
        results["initial_controller"] = results["velocity_error"]
        timings["initial_controller"] = 0.0
    else:
        initial = observer.with_controller(orbit.controller)
        results["initial_controller"], timings["initial_controller"] = _timed(
            "initial_controller",
            lambda: velocity_error_walk(model, initial, orbit, steps=n, name="initial_controller"),
        )
    comparison = compare_yaw_measurements(results["velocity_error"], results["no_yaw"])

    figures: dict[str, str] = {}
    if args.figures is not None:
        start = time.perf_counter()
        out, spec = args.figures, resolve_spec(MODEL)
        figures["fig2_phase"] = str(
            fig.phase_portraits(results["velocity_error"], out / "fig2_phase.png")
        )
        figures["fig2_velocity_errors"] = str(
            fig.velocity_estimation_errors(
                results["velocity_error"], out / "fig2_velocity_errors.png", model=model
            )
        )
        figures["fig2_convergence"] = str(
            fig.convergence(
                {
                    "this controller": results["velocity_error"],
                    "xi0": results["initial_controller"],
                }
                if not same_controller
                else {"xi0": results["velocity_error"]},
                out / "fig2_convergence.png",
            )
        )
        figures["fig3_phase"] = str(fig.phase_portraits(results["push"], out / "fig3_phase.png"))
        figures["fig3_convergence"] = str(
            fig.convergence(
                {"pushed": results["push"], "not pushed": results["velocity_error"]},
                out / "fig3_convergence.png",
                threshold=results["push"].metrics["recovery_distance"],
            )
        )
        figures["fig4_5_yaw"] = str(fig.yaw_comparison(comparison, out / "fig4_5_yaw.png"))
        figures["fig6_com"] = str(
            fig.com_top_view(
                {"with IMU yaw": results["velocity_error"], "without IMU yaw": results["no_yaw"]},
                out / "fig6_com.png",
            )
        )
        figures["fig6_sticks"] = str(
            fig.stick_strip(model, spec, results["velocity_error"], out / "fig6_sticks.png")
        )
        timings["figures"] = time.perf_counter() - start

    record = {
        "model": MODEL,
        "controller_and_observer": source,
        "steps": n,
        "warmup_seconds": warmup,
        "seconds": timings,
        "experiments": {k: v.to_json() for k, v in results.items()},
        "yaw_comparison": {
            k: {
                "settled_yaw_estimation_error": v["settled_yaw_estimation_error"],
                "settled_heading": v["settled_heading"],
                "full_state_final_estimation_error": v["full_state_final_estimation_error"],
            }
            for k, v in comparison.to_json().items()
            if isinstance(v, dict)
        },
        "figures": figures,
        "machine": {"python": sys.version.split()[0], "platform": platform.platform()},
    }
    print(json.dumps(record, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main, "bench.experiments", MODEL))
