"""Robustness levers side by side on one model and design; prints JSON to stdout.

For each output settling time (``--settling-times``, s: the 2 % settling time of the
critically damped output dynamics ``y'' + k1 y' + k0 y = 0`` that replaces the orbit's
gains, the paper's 20 ms first) it runs :func:`synth.experiments.robustness.measure_robustness`
on the stored orbit with the package's design (or ``--design FILE``): the basin and
survival fractions per perturbation size, the push tolerance and the paper's 70 N push,
with the friction cone enforced (``--mu``). Same seed and settings for every row, one
run, so the rows compare like for like. Progress lines go to stderr.

Usage: ``python -m bench.robustness [MODEL] [--settling-times 0.02 0.05 0.1]
[--eps 0.01 0.03] [--n 10] [--workers W] [--design FILE]``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from typing import Any

from bench import run
from synth.experiments.robustness import RobustnessSettings, measure_robustness, with_changes


def _row(result: Any) -> dict[str, Any]:
    """The summary of ``result`` (its JSON without the individual runs)."""
    record = result.to_json()
    keep = ("survival", "basin", "basin_failures", "push_tolerance", "paper_push", "seconds")
    return {key: record[key] for key in keep}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", nargs="?", default="biped3d")
    parser.add_argument("--settling-times", type=float, nargs="+", default=[0.02, 0.05, 0.1])
    parser.add_argument("--eps", type=float, nargs="+", default=[0.01, 0.03])
    parser.add_argument("--n", type=int, default=10)
    parser.add_argument("--mu", type=float, default=None)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--design", default=None)
    args = parser.parse_args(argv)
    model = importlib.import_module(f"generated.{args.model}").model

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    base = with_changes(RobustnessSettings(), epsilons=tuple(args.eps), n=args.n, mu=args.mu)
    start = time.perf_counter()
    rows = {}
    for settling in args.settling_times:
        log(f"bench.robustness: settling time {settling} s ...")
        settings = with_changes(base, settling_time=settling)
        result = measure_robustness(
            model, settings, design=args.design, workers=args.workers, progress=log
        )
        rows[f"{settling:g}"] = _row(result)
    out = {
        "model": model.name,
        "design": args.design or "package design.json",
        "settings": {"epsilons": args.eps, "n": args.n, "mu": base.mu, "seed": base.seed},
        "by_settling_time": rows,
        "total_seconds": time.perf_counter() - start,
    }
    print(json.dumps(out, indent=1, allow_nan=True, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(run(main, "bench.robustness"))
