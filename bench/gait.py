"""Timings of gait optimization and closed-loop orbits; prints JSON to stdout.

Measures (wall seconds, best of ``--repeats``): the 20-interval fivelink optimization of
the test suite (its timing moved here from tests/test_gait_optimization.py), and the
three-link walker of examples/threelink.toml end to end through the ``synth`` command
(build, ``synth gait``, ``synth orbit`` with its A11 spectrum) in a temporary folder.
Progress goes to stderr. Run: python -m bench.gait > gait.json
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

from synth.cli import main as synth_main
from synth.gaits.optimization import optimize_gait

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "examples" / "threelink.toml"
SMALL_INTERVALS = 20


def _small_fivelink(repeats: int) -> dict:
    model = importlib.import_module("generated.fivelink").model
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        gait = optimize_gait(model, n_intervals=SMALL_INTERVALS, print_every=10**6)
        runs.append(time.perf_counter() - start)
    return {
        "model": "fivelink",
        "n_intervals": SMALL_INTERVALS,
        "seconds_best": min(runs),
        "seconds_all": runs,
        "ipopt_seconds": gait.solver["seconds"],
        "iterations": gait.solver["iterations"],
        "status": gait.solver["status"],
        "cmt": gait.cmt,
    }


def _cli(argv: list[str]) -> tuple[dict, float]:
    out = io.StringIO()
    start = time.perf_counter()
    with contextlib.redirect_stdout(out):
        code = synth_main(argv)
    seconds = time.perf_counter() - start
    if code != 0:
        raise SystemExit(f"bench.gait: synth {' '.join(argv)} failed (exit {code})")
    return json.loads(out.getvalue()), seconds


def _walker(repeats: int) -> dict:
    runs = []
    for _ in range(repeats):
        root = Path(tempfile.mkdtemp(prefix="bench-walker-"))
        try:
            spec = root / SPEC.name
            shutil.copy(SPEC, spec)
            shutil.copy(SPEC.with_name("threelink.gait.toml"), root / "threelink.gait.toml")
            out = ["--out", str(root / "build"), "--json"]
            gait, t_gait = _cli(["gait", str(spec), *out])
            orbit, t_orbit = _cli(["orbit", str(spec), *out])
            runs.append(
                {"gait_seconds": t_gait, "orbit_seconds": t_orbit, "gait": gait, "orbit": orbit}
            )
        finally:
            shutil.rmtree(root, ignore_errors=True)
    best = min(runs, key=lambda r: r["gait_seconds"] + r["orbit_seconds"])
    return {
        "spec": str(SPEC.relative_to(ROOT)),
        "gait_seconds_all": [r["gait_seconds"] for r in runs],
        "orbit_seconds_all": [r["orbit_seconds"] for r in runs],
        "gait": best["gait"],
        "orbit": best["orbit"],
    }


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.gait", description=__doc__)
    parser.add_argument("--repeats", type=int, default=1, help="runs of each (best kept)")
    args = parser.parse_args()
    report = {
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "cpus": os.cpu_count(),
        "small_fivelink_optimization": _small_fivelink(args.repeats),
        "threelink_walker": _walker(args.repeats),
    }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
