"""Benchmark: ``synth run`` on a built-in model (default biped3d), stage timings as JSON.

Runs :func:`synth.experiments.pipeline.run_paper` with the stored gait, orbit and design
into a temporary folder (or ``--out``) and prints the stage timings (cached or not),
the experiments' outcomes and the figures. Progress lines go to stderr.

Usage: ``python -m bench.run_paper [MODEL] [--steps N] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

from bench import run
from synth.experiments.pipeline import RunSettings, run_paper
from synth.experiments.stages import Stages


def main(argv: list[str] | None = None) -> int:
    """Run the pipeline once; print one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", nargs="?", default="biped3d")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    start = time.perf_counter()
    model = importlib.import_module(f"generated.{args.model}").model
    loaded = time.perf_counter() - start
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / args.model
        stages = Stages(lambda line: print(line, file=sys.stderr, flush=True))
        stages.add("model", loaded, cached=True)
        record = run_paper(
            model, None, RunSettings(out=out.absolute(), steps=args.steps),
            progress=stages.progress, stages=stages,
        )  # fmt: skip
    summary = {
        "model": args.model,
        "steps": args.steps,
        "stages": record.to_json()["stages"],
        "total_seconds": time.perf_counter() - start,
        "source": record.source,
        "experiments": {
            name: {k: exp[k] for k in ("survived", "steps", "final_distance", "failure")}
            for name, exp in record.experiments.items()
        },
        "figures": sorted(record.figures),
        "machine": {"python": sys.version.split()[0], "platform": platform.platform()},
    }
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main, "bench.run_paper"))
