"""Benchmark: the stride-level layer on biped3d's stored design, JSON on stdout.

Designs the layer (:func:`synth.design.event.design_event_layer`) on the stored orbit and
the stored continuous controller, then walks the design's own observer with and without
the layer, side by side, with the friction cone enforced (``--mu``):

* the paper's start (90 % velocity-estimate error) for ``--steps`` steps;
* pushes at the COM for 20 % of step 5 (the paper's window), ``--forces`` N in +x, -x,
  +y and -y, from the same start;
* the basin: ``--n`` starts per size ``--eps`` on the section (relative size, random
  direction, seeded), the estimate equal to the state.

Every walk reports survival, the full-state distance to the orbit after the last stride
(relative, as ``synth robustness``), peak torque over the orbit's, peak friction ratio
and the largest correction ``|beta_i|``. Progress lines go to stderr.

Usage: ``python -m bench.event [--steps N] [--forces F ...] [--eps E ...] [--n N]
[--mu MU] [--beta-max B] [--modulo-yaw] [--no-region] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from synth.control.event import EventUpdate
from synth.control.observer import PAPER_VELOCITY_ERROR, velocity_error_start
from synth.cycle import Section
from synth.design.event import design_event_layer
from synth.design.options import EventOptions
from synth.design.results import orbit_hash, stored_design
from synth.errors import FixedPointNotConverged
from synth.experiments.walks import Push, WalkResult, WalkSettings, walk
from synth.gaits.orbit import load_orbit

DIRECTIONS = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0)}
#: Converged: the full-state relative distance after the last stride (synth robustness's).
CONVERGED = 1e-6


def _record(res: WalkResult, orbit_x0: np.ndarray) -> dict[str, Any]:
    d = res.distance / np.linalg.norm(orbit_x0)  # full state, relative to |x*|
    p = res.physical
    return {
        "survived": res.survived,
        "steps": res.steps,
        "final_distance": float(d[-1]),
        "converged": bool(res.survived and d[-1] <= CONVERGED),
        "peak_torque_ratio": p["peak_torque_ratio"],
        "peak_friction_ratio": p["peak_friction_ratio"],
        "peak_beta": p["peak_beta"],
        "failure": None
        if res.failure is None
        else f"{res.failure.error} in step {res.failure.step}",
    }


def _basin_start(section: Section, x0: np.ndarray, eps: float, draw: int) -> np.ndarray | None:
    """A start ``eps`` (relative) off the orbit on the section, or ``None`` if that point
    of the chart has no state on the section (large ``eps``: the draw is skipped)."""
    rng = np.random.default_rng([20261224, int(round(eps * 1e6)), draw])
    z = section.coords(x0)
    u = rng.standard_normal(z.size)
    z += eps * float(np.linalg.norm(z)) * u / np.linalg.norm(u)
    try:
        return section.state(z)
    except FixedPointNotConverged:
        return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.event", description=__doc__)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--forces", type=float, nargs="+", default=[70.0, 150.0])
    parser.add_argument("--eps", type=float, nargs="+", default=[1e-2, 3e-2, 1e-1])
    parser.add_argument("--n", type=int, default=20)
    parser.add_argument("--mu", type=float, default=0.6)
    parser.add_argument("--beta-max", type=float, default=EventOptions().beta_max)
    parser.add_argument("--modulo-yaw", action="store_true")
    parser.add_argument(
        "--no-region", dest="region", action="store_false",
        help="the least cond W and the peak bound only (EventOptions.region = False)",
    )  # fmt: skip
    parser.add_argument("--out", help="also write the JSON here")
    args = parser.parse_args(argv)

    from generated.biped3d import model

    orbit = load_orbit(model)
    controller, observer, source = stored_design(orbit)
    if observer is None:
        print("bench.event: the stored design holds no observer", file=sys.stderr)
        return 1
    t0 = time.perf_counter()
    options = EventOptions(beta_max=args.beta_max, modulo_yaw=args.modulo_yaw, region=args.region)
    layer = design_event_layer(orbit, controller, options, orbit_hash=orbit_hash(orbit))
    print(f"  layer designed in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    settings = WalkSettings(mu=args.mu, modulo_yaw=False)
    x0 = np.array(orbit.x0, dtype=float)
    start = velocity_error_start(x0, PAPER_VELOCITY_ERROR)
    section = Section.at(model, orbit.domain, x0)
    variants: dict[str, EventUpdate | None] = {"continuous": None, "with_layer": layer.update}
    out: dict[str, Any] = {
        "design": source,
        "layer": layer.summary() | {"seconds_parts": dict(layer.seconds)},
        "mu": args.mu,
        "steps": args.steps,
        "converged_below": CONVERGED,
    }
    for name, update in variants.items():
        t = time.perf_counter()
        runs: dict[str, Any] = {}
        runs["paper_start"] = _record(
            walk(model, observer, orbit, x0, start, steps=args.steps, settings=settings,
                 update=update),
            x0,
        )  # fmt: skip
        pushes = {}
        for force in args.forces:
            for label, direction in DIRECTIONS.items():
                push = Push(force=tuple(force * c for c in direction))
                res = walk(
                    model, observer, orbit, x0, start, steps=args.steps, settings=settings,
                    push=push, update=update,
                )  # fmt: skip
                pushes[f"{force:g}N {label}"] = _record(res, x0)
        runs["pushes"] = pushes
        basin = {}
        for eps in args.eps:
            rows = []
            draws = 0
            while len(rows) < args.n:
                xs = _basin_start(section, x0, eps, draws)
                draws += 1
                if xs is None:
                    continue
                res = walk(
                    model, observer, orbit, xs, xs, steps=args.steps, settings=settings,
                    update=update,
                )  # fmt: skip
                rows.append(_record(res, x0))
            basin[f"{eps:g}"] = {
                "survived": sum(r["survived"] for r in rows),
                "converged": sum(r["converged"] for r in rows),
                "n": args.n,
                "draws": draws,
                "peak_torque_ratio": max((r["peak_torque_ratio"] or 0.0) for r in rows),
                "peak_friction_ratio": max((r["peak_friction_ratio"] or 0.0) for r in rows),
                "peak_beta": max((r["peak_beta"] or 0.0) for r in rows),
            }
        runs["basin"] = basin
        runs["seconds"] = time.perf_counter() - t
        out[name] = runs
        print(f"  {name}: {runs['seconds']:.1f} s", file=sys.stderr, flush=True)
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
