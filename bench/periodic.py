"""Benchmark: periodic state-feedback synthesis on random systems, JSON on stdout.

For each input count and seed, a random periodic system with ``N`` phases (``A_d``
``(n, n)`` scaled so that the open loop is unstable, ``B_d`` ``(n, m)`` Gaussian, so
generically controllable) goes through :func:`synth.synthesis.periodic_lqr` (``Q = I``,
``R = I``), :func:`synth.synthesis.smallest_rate` (least certified rate per step with
the ``kappa`` cap, then the least ``W_condition`` there) and
:func:`synth.synthesis.periodic_lmi` at ``rate_factor`` times that rate with the input
bound ``beta_max`` (the largest region). Per case: seconds, SDP solves, certified rate
per step and per stride, ``rho`` per stride, ``max_j ||M^j||_2`` (the stride map from
phase 0, computed directly) against the certificate's ``sqrt(W_condition)``, and the
region's radius. ``synthesis_seconds`` is the bisection plus the region design: the
layer's synthesis on top of the Jacobians.

Usage: ``python -m bench.periodic [--n 18] [--inputs 12 6] [--seeds 2] [--phases 2]
[--kappa 900] [--beta-max 0.05] [--rate-factor 1.1] [--scale 1.3]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from bench import run
from synth.synthesis import periodic_lmi, periodic_lqr, smallest_rate

SEED = 35


def _system(n: int, m: int, phases: int, scale: float, seed: int) -> tuple[list, list]:
    rng = np.random.default_rng(seed)
    A = [rng.standard_normal((n, n)) * scale / np.sqrt(n) for _ in range(phases)]
    B = [rng.standard_normal((n, m)) for _ in range(phases)]
    return A, B


def _case(args: argparse.Namespace, m: int, seed: int) -> dict[str, Any]:
    A, B = _system(args.n, m, args.phases, args.scale, seed)
    open_loop = np.eye(args.n)
    for a in A:
        open_loop = a @ open_loop
    lqr = periodic_lqr(A, B, [np.eye(args.n)] * args.phases, [np.eye(m)] * args.phases)
    best = smallest_rate(A, B, kappa=args.kappa)
    rate = min(1.0, args.rate_factor * best.rate)
    region = periodic_lmi(A, B, rate, kappa=args.kappa, beta_max=args.beta_max)
    return {
        "inputs": m,
        "seed": seed,
        "open_loop_rho": float(np.max(np.abs(np.linalg.eigvals(open_loop)))),
        "lqr": {
            "seconds": lqr.seconds,
            "sweeps": lqr.sweeps,
            "rho": lqr.spectral_radius,
            "transient_bound": lqr.transient_bounds[0],
        },
        "smallest_rate": {
            "seconds": best.seconds,
            "solves": best.solves,
            "rate_per_step": best.rate,
            "rate_per_stride": best.stride_rate,
            "rho": best.spectral_radius,
            "W_condition": best.W_condition,
            "transient_bound": best.transient_bounds[0],
            "transient_certified": best.transient_certified,
            "lmi_margin": best.lmi_margin,
        },
        "region": {
            "seconds": region.seconds,
            "rate_per_step": region.rate,
            "rho": region.spectral_radius,
            "W_condition": region.W_condition,
            "transient_bound": region.transient_bounds[0],
            "transient_certified": region.transient_certified,
            "beta_max": region.beta_max,
            "input_gain": region.input_gain,
            "radius": region.radius,
        },
        "synthesis_seconds": best.seconds + region.seconds,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=18, help="state size per phase")
    parser.add_argument("--inputs", type=int, nargs="+", default=[12, 6], help="inputs per phase")
    parser.add_argument("--seeds", type=int, default=2, help="random systems per input count")
    parser.add_argument("--phases", type=int, default=2, help="phases N (2: a biped's stride)")
    parser.add_argument("--kappa", type=float, default=900.0, help="cap of I <= W <= kappa I")
    parser.add_argument("--beta-max", type=float, default=0.05, help="input bound (rad)")
    parser.add_argument("--rate-factor", type=float, default=1.1, help="region rate / least rate")
    parser.add_argument("--scale", type=float, default=1.3, help="spectral scale of each A_d")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    cases = []
    for m in args.inputs:
        for k in range(args.seeds):
            cases.append(_case(args, m, SEED + k))
            print(f"bench.periodic: m = {m}, seed {SEED + k} done", file=sys.stderr)
    out = {
        "n": args.n,
        "phases": args.phases,
        "kappa": args.kappa,
        "cases": cases,
        "max_synthesis_seconds": max(c["synthesis_seconds"] for c in cases),
        "total_seconds": time.perf_counter() - start,
    }
    print(json.dumps(out, indent=1, allow_nan=True))
    return 0


if __name__ == "__main__":
    sys.exit(run(main, "bench.periodic"))
