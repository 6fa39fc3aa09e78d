"""Benchmark: walk animations, their HTML size and build time, and their cost in ``synth run``.

For each model, the paper's 90 % velocity-error walk of ``--steps`` steps (default 100)
on the loop ``synth run`` walks (:func:`synth.experiments.pipeline.run_loop`) is
animated (:func:`synth.experiments.animation.animate_walk`, display rate 30 frames/s)
and its page built: the walk's, the frames' and the page's wall seconds, the number of
frames, and the page's size beside the viewer bundle's (the fixed part). Then, unless
``--no-run``, ``synth run`` of the first model runs once warm into a temporary folder
and its ``animations`` stage is set beside the run's total, so that the run's time with
and without the animations comes from one run.

Usage: ``python -m bench.animation [--models biped3d fivelink] [--steps N] [--mu MU]
[--no-run]``; one JSON object on stdout, progress on stderr.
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
from typing import Any

from bench import run
from modelgen.build import resolve_spec
from synth.experiments.animation import DISPLAY_FPS, animate_walk
from synth.experiments.paper import velocity_error_walk
from synth.experiments.pipeline import RunSettings, run_loop, run_paper
from synth.experiments.stages import Stages
from synth.experiments.walks import WalkSettings
from synth.gaits.orbit import load_orbit


def _viewer_bytes() -> int:
    import meshcat

    return (Path(meshcat.viewer_assets_path()) / "dist" / "main.min.js").stat().st_size


def _page(name: str, steps: int, mu: float) -> dict[str, Any]:
    model = importlib.import_module(f"generated.{name}").model
    orbit = load_orbit(model)
    loop = run_loop(model, orbit)
    t0 = time.perf_counter()
    settings = WalkSettings(mu=mu, modulo_yaw=loop.update is None or loop.update.modulo_yaw)
    res = velocity_error_walk(
        model, loop.observer, orbit, steps=steps, settings=settings, update=loop.update
    )
    t1 = time.perf_counter()
    anim = animate_walk(model, resolve_spec(name), res, friction=mu)
    t2 = time.perf_counter()
    page = anim.html()
    t3 = time.perf_counter()
    size = len(page.encode())
    return {
        "steps_walked": res.steps,
        "survived": res.survived,
        "simulated_seconds": anim.duration,
        "frames": anim.frames,
        "fps": DISPLAY_FPS,
        "walk_s": t1 - t0,
        "frames_s": t2 - t1,
        "page_s": t3 - t2,
        "build_s": t3 - t1,
        "html_bytes": size,
        "html_mb": size / 1e6,
        "scene_bytes": size - _viewer_bytes(),
    }


def _run_times(name: str) -> dict[str, Any]:
    model = importlib.import_module(f"generated.{name}").model
    stages = Stages(lambda line: print(line, file=sys.stderr, flush=True))
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        record = run_paper(model, None, RunSettings(out=Path(tmp) / name), stages=stages)
        pages = {k: (Path(tmp) / name / v).stat().st_size for k, v in record.animations.items()}
    total = time.perf_counter() - start
    animations = record.stages["animations"].seconds
    return {
        "model": name,
        "total_s": total,
        "animations_s": animations,
        "total_without_animations_s": total - animations,
        "stages_s": {k: v.seconds for k, v in record.stages.items()},
        "page_bytes": pages,
    }


def main(argv: list[str] | None = None) -> int:
    """Measure; print one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["biped3d", "fivelink"])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument(
        "--mu", type=float, default=2.0, help="friction (fivelink's xi0 slips at 0.6)"
    )
    parser.add_argument("--no-run", action="store_true", help="skip the synth run timing")
    args = parser.parse_args(argv)
    out: dict[str, Any] = {"steps": args.steps, "mu": args.mu, "viewer_bytes": _viewer_bytes()}
    out["pages"] = {}
    for name in args.models:
        print(f"animation: {name}, {args.steps} steps", file=sys.stderr, flush=True)
        out["pages"][name] = _page(name, args.steps, args.mu)
    if not args.no_run:
        out["synth_run"] = _run_times(args.models[0])
    out["machine"] = {"python": sys.version.split()[0], "platform": platform.platform()}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(run(main, "bench.animation"))
