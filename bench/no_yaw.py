"""Bench: the observers designed without the IMU yaw angles (Remark 9), as JSON.

For each measurement set (roll and pitch of the IMU bodies; the same plus each body's
gyro rate about the world vertical) the observer is synthesized by the BMI on A22
without its yaw row and column, feeding the stored controller, then walked
``PAPER_STEPS`` steps from the fig. 2 start (every velocity estimate 90 % high,
``--velocity-error``). Printed per set: the synthesis (iterations beside the paper's
19, seconds, rates per stride and per step, the nonlinear test and the largest passing
start if the 90 % one fails) and the walk's targets: survived, the yaw estimation error
e1 at steps 50 and 100 and their difference (rad), and the largest other estimation
error at the start of step 10 (rad, rad/s).

Run from the repository root: ``python -m bench.no_yaw [--sets no_yaw,no_yaw_gyro]`` (the
names of :data:`synth.design.options.MODULO_YAW_SETS`). Progress goes to stderr, the JSON
document to stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

#: The paper's observer iterations (sec. 6.4).
PAPER_ITERATIONS = 19


def _walk_targets(walk: Any, yaw: int) -> dict[str, Any]:
    """e1 (qz - qz_hat) at step starts 50 and 100, and the other errors at step 10."""
    e = walk.x_starts - walk.x_hat_starts
    e1 = e[:, yaw]
    keep = np.ones(e.shape[1], dtype=bool)
    keep[yaw] = False
    other = np.max(np.abs(e[:, keep]), axis=1)
    out: dict[str, Any] = {"survived": walk.survived, "steps": walk.steps}
    if walk.steps >= 100:
        out["e1_step50"] = float(e1[50])
        out["e1_step100"] = float(e1[100])
        out["e1_drift_50_100"] = float(abs(e1[100] - e1[50]))
    if walk.steps >= 10:
        out["other_error_step10"] = float(other[10])
        out["other_error_step5"] = float(other[5])
    out["other_error_final"] = float(other[-1])
    out["heading_final"] = float(walk.heading[-1])
    return out


def run(names: list[str], velocity_error: float) -> dict[str, Any]:
    """Synthesize and walk each named measurement set; the JSON document."""
    from generated.biped3d import model
    from synth.design.options import MODULO_YAW_SETS, ObserverOptions
    from synth.design.results import (
        controller_from_result,
        design_path,
        load_result,
        observer_from_result,
    )
    from synth.design.run import design
    from synth.design.tracking import yaw_index
    from synth.experiments.paper import velocity_error_walk
    from synth.gaits.orbit import load_orbit

    orbit = load_orbit(model)
    stored = load_result(design_path(model))
    assert stored.controller is not None
    controller = controller_from_result(stored.controller, orbit)
    yaw = yaw_index(model, "qz")
    out: dict[str, Any] = {"model": model.name, "paper_iterations": PAPER_ITERATIONS}
    for name in names:
        options = ObserverOptions(yaw_measurements=False, yaw_rate=MODULO_YAW_SETS[name])
        t0 = time.perf_counter()
        result, seconds = design(
            model, orbit, None, options, progress=lambda s: print(s, file=sys.stderr),
            loop=controller, reference=False,
        )  # fmt: skip
        wall = time.perf_counter() - t0
        obs = result.observer
        assert obs is not None
        observer = observer_from_result(obs, orbit, controller)
        walk = velocity_error_walk(model, observer, orbit, velocity_error=velocity_error)
        nonlinear = dict(obs.nonlinear or {})
        nonlinear.pop("starts", None)
        largest = nonlinear.pop("largest_passing_start", None)
        out[name] = {
            "measurement": obs.measurement,
            "iterations": len(obs.iterations),
            "seconds": {**obs.seconds, "prepare": seconds.get("prepare"), "wall": wall},
            "rate_per_stride": {
                "initial": obs.spectral_radius_initial,
                "final": obs.spectral_radius_final,
            },
            "rate_per_step": {
                "initial": obs.spectral_radius_initial**0.5,
                "final": obs.spectral_radius_final**0.5,
            },
            "certified_rate": obs.certified_rate,
            "converged": obs.converged,
            "reason": obs.reason,
            "nonlinear": nonlinear,
            "largest_passing_start": None
            if largest is None
            else {k: v for k, v in largest.items() if k != "check"},
            "walk": _walk_targets(walk, yaw),
        }
        print(json.dumps(out[name]["walk"]), file=sys.stderr)
    return out


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, run, print the JSON document."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    from synth.design.options import MODULO_YAW_SETS

    sets = ",".join(MODULO_YAW_SETS)
    parser.add_argument("--sets", default=sets, help=f"comma-separated, of {sets}")
    parser.add_argument("--velocity-error", type=float, default=0.9)
    args = parser.parse_args(argv)
    names = [s for s in args.sets.split(",") if s]
    unknown = [s for s in names if s not in MODULO_YAW_SETS]
    if unknown:
        print(f"bench.no_yaw: unknown set(s) {', '.join(unknown)}", file=sys.stderr)
        return 2
    print(json.dumps(run(names, args.velocity_error), indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
