"""Benchmark: what the stride-level layer's certificate guarantees against pushes, JSON.

A push impulse ``w`` (N s, world axes, at the COM) during step ``d`` from the orbit moves
the next post-impact state by ``E_d w``. ``E_d`` ``(n_x, 3)`` is measured here by
central differences of one step of the continuous loop (state feedback, the stored
controller; the layer's correction of that step is zero from the orbit), the impulse
applied as a constant force over ``--window`` of the step time at the phases
``--phases`` (fractions of the step). With the stored layer's certificate (re-solved at
its rate and cap: the same gains, checked) :func:`synth.synthesis.periodic.impulse_bounds`
gives, per phase, the largest single impulse whose jump lands in the certified region,
the largest persistent impulse at every step that never drives the state out of it,
and the ISS gain from impulses to the state. Beside them: the paper's push (70 N for
20 % of the step) as an impulse.

Usage: ``python -m bench.impulses [--phases 0.1 0.4 0.7] [--window 0.01] [--h 0.01]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from synth.design.results import design_path, stored_design, stored_event
from synth.gaits.orbit import load_orbit
from synth.sim.disturbance import Disturbance
from synth.sim.hybrid import simulate_steps
from synth.synthesis.periodic import impulse_bounds, periodic_lmi

#: DOP853 tolerances of the one-step differences (the impulse step ``--h`` moves the
#: state by ~1e-4: truncation and round-off both far below the differences).
SIM_TOL = 1e-12


def _impulse_map(
    model: Any, controller: Any, domain: str, x0: np.ndarray, step_time: float,
    phase: float, window: float, h: float,
) -> np.ndarray:  # fmt: skip
    """``E`` ``(n_x, 3)``: d x_plus / d w for an impulse at ``phase`` of the step."""
    columns = []
    for axis in range(3):
        ends = []
        for sign in (1.0, -1.0):
            force = np.zeros(3)
            force[axis] = sign * h / (window * step_time)  # impulse h over the window
            t_on = phase * step_time

            def pushes(
                k: int, t_start: float, f: np.ndarray = force, t_on: float = t_on
            ) -> list[Disturbance]:
                on = t_start + t_on
                vector = (float(f[0]), float(f[1]), float(f[2]))
                return [Disturbance(vector, on, on + window * step_time)]

            (record,) = simulate_steps(
                model, controller, domain, x0, steps=1, pushes=pushes, rtol=SIM_TOL,
                atol=SIM_TOL,
            )  # fmt: skip
            ends.append(record.x_plus)
        columns.append((ends[0] - ends[1]) / (2.0 * h))
    return np.column_stack(columns)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.impulses", description=__doc__)
    parser.add_argument("--phases", type=float, nargs="+", default=[0.1, 0.4, 0.7])
    parser.add_argument("--window", type=float, default=0.01)
    parser.add_argument("--h", type=float, default=0.01, help="impulse step, N s")
    args = parser.parse_args(argv)

    from generated.biped3d import model

    orbit = load_orbit(model)
    controller, _, source = stored_design(orbit)
    layer = stored_event(orbit, design_path(model))
    if layer is None:
        print("bench.impulses: the stored design holds no stride-level layer", file=sys.stderr)
        return 1
    t0 = time.perf_counter()
    lmi = periodic_lmi(layer.A, layer.B, layer.rate, kappa=layer.kappa,
                       beta_max=layer.update.beta_max)  # fmt: skip
    cycle = layer.update.basis.cycle
    gains_match = max(
        float(np.max(np.abs(np.asarray(k) - layer.update.gains[d])))
        for d, k in zip(cycle, lmi.K, strict=True)
    )
    print(f"  certificate re-solved in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    T = orbit.step_time
    rows = {}
    for phase in args.phases:
        E = [
            _impulse_map(model, controller, d, layer.update.starts[d], T, phase, args.window,
                         args.h)
            for d in cycle
        ]  # fmt: skip
        bounds = impulse_bounds(layer.A, lmi, E)
        rows[f"{phase:g}"] = {
            "single_N_s": dict(zip(cycle, bounds.single or (), strict=False)),
            "persistent_N_s": bounds.persistent,
            "iss_gain": bounds.iss_gain,
            "E_norm": {d: float(np.linalg.norm(e, 2)) for d, e in zip(cycle, E, strict=True)},
        }
        print(f"  phase {phase:g}: {rows[f'{phase:g}']['single_N_s']}", file=sys.stderr)
    out = {
        "design": source,
        "step_time_s": T,
        "region_radius": layer.radius,
        "rate_per_step": layer.rate,
        "gains_max_abs_difference": gains_match,
        "paper_push_impulse_N_s": 70.0 * 0.2 * T,
        "window_fraction": args.window,
        "phases": rows,
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
