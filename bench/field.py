"""Native cost of the compiled stepper's closed-loop field (biped3d); prints JSON to stdout.

The field is what DOP853 evaluates thousands of times per stride: here the
observer loop ``(x, x_hat)`` (36 states) and the plant loop (18 states) of the built-in
model's first domain, at the orbit's post-impact state with a 10 % velocity-estimate
error, under the 40 rad/s high-gain seed observer. Each loop's C text is the stepper
library's own (:func:`synth.sim.stepper.loop_source`: the phase, the C series of the
outputs' phase curve and the CasADi field), compiled with
``modelgen.compiler.build_flags(C_FLAGS)`` (the host tuning included) together with
``bench/timing_field.c`` (a C loop calling the library's field evaluation, no Python),
and timed as the best of REPETITIONS × EVALUATIONS calls.

Reported per loop: ``ns_per_evaluation``, the SX ``instructions`` of the CasADi field (by
operation; the series runs in C outside them) and of the phase, the number of inputs and
outputs.

``--against DIR`` builds the same fields from another checkout of the project (e.g. a
``git worktree`` of an earlier commit; its ``generated/`` package is used) and times the
two executables alternately over ROUNDS rounds, so the ratio is side by side in one run.
A checkout without ``loop_source`` (its field held the series) is timed as its bare
CasADi field. The outputs of both must agree to ``AGREEMENT`` relative, else the bench
exits 1.

Run: python -m bench.field [--against DIR] > field.json
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HARNESS = ROOT / "bench" / "timing_field.c"
MODEL = "biped3d"
LOOPS = ("observer", "plant")
#: Seed observer bandwidth (rad/s) and velocity-estimate error of the timed state.
BANDWIDTH = 40.0
VELOCITY_ERROR = 0.1
EVALUATIONS = 20_000
REPETITIONS = 5
ROUNDS = 7
#: Relative agreement of the outputs of the two checkouts' fields.
AGREEMENT = 1e-9


def emit(out: Path) -> None:
    """Write ``<loop>.c``, ``<loop>.bin`` (z then P) and ``emit.json`` into ``out``.

    Runs against whatever ``synth`` and ``generated`` are importable (``--against``
    puts another checkout first on the path).
    """
    import importlib

    import casadi as ca
    import numpy as np

    from modelgen.compiler import casadi_source
    from synth.control.observer import (
        IMU_BODIES,
        MeasurementModel,
        high_gain_observer,
        velocity_error_start,
    )
    from synth.gaits.orbit import load_orbit
    from synth.sim.loops import loop_definition

    model = importlib.import_module(f"generated.{MODEL}").model
    orbit = load_orbit(model)
    observer = high_gain_observer(
        orbit.controller, MeasurementModel(IMU_BODIES), orbit.x0[: model.n_q], BANDWIDTH
    )
    x0 = orbit.x0
    states = {
        "observer": (observer, np.concatenate([x0, velocity_error_start(x0, VELOCITY_ERROR)])),
        "plant": (orbit.controller, x0),
    }
    names = {getattr(ca, k): k[3:].lower() for k in dir(ca) if k.startswith("OP_")}
    import synth

    info: dict = {"synth": str(Path(synth.__file__).resolve().parent.parent), "loops": {}}
    from synth.sim import stepper

    for loop in LOOPS:
        feedback, z = states[loop]
        definition = loop_definition(model, feedback, orbit.domain)
        functions = definition.build()
        field = functions[0]
        if hasattr(stepper, "loop_source"):
            (out / f"{loop}.c").write_text(stepper.loop_source(model, definition))
            form = "loop"
        else:  # an older checkout: the bare CasADi field (z, P)
            (out / f"{loop}.c").write_text(casadi_source([field]))
            form = "field"
        np.concatenate([z, definition.parameters]).astype("<f8").tofile(out / f"{loop}.bin")
        ops = collections.Counter(
            names.get(field.instruction_id(k), "?") for k in range(field.n_instructions())
        )
        phase = functions[3] if len(functions) > 3 else None
        info["loops"][loop] = {
            "form": form,
            "instructions": field.n_instructions(),
            "phase_instructions": phase.n_instructions() if phase is not None else 0,
            "by_operation": dict(ops.most_common()),
            "n_state": definition.n_state,
            "n_parameters": int(definition.parameters.size),
        }
    (out / "emit.json").write_text(json.dumps(info))


def build(tree: Path | None, out: Path) -> dict:
    """Emit the fields from ``tree`` (None: this checkout) and compile their timers."""
    from modelgen.compiler import C_FLAGS, build_flags, compiler

    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    # -P: not bench/ first on the path (bench/modelgen.py would shadow the package)
    env["PYTHONPATH"] = str(tree or ROOT)
    subprocess.run(
        [sys.executable, "-P", str(Path(__file__).resolve()), "--emit", str(out)],
        env=env, cwd=str(tree or ROOT), check=True,
    )  # fmt: skip
    info = json.loads((out / "emit.json").read_text())
    flags = [f for f in build_flags(C_FLAGS) if f not in ("-shared", "-fPIC")]
    for loop in LOOPS:
        source = out / f"{loop}.c"
        if info["loops"][loop]["form"] == "loop":  # the harness includes the library's text
            sources = [f'-DHZ_LOOP_SOURCE="{source}"', str(HARNESS)]
        else:
            sources = [str(source), str(HARNESS)]
        subprocess.run(
            [compiler(), *flags, *sources, "-o", str(out / f"{loop}.timer"), "-lm"],
            check=True,
        )  # fmt: skip
    return info


def time_once(out: Path, loop: str) -> dict:
    result = subprocess.run(
        [str(out / f"{loop}.timer"), str(out / f"{loop}.bin"), str(EVALUATIONS),
         str(REPETITIONS)],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    return json.loads(result.stdout)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", type=Path, help="another checkout to compare with")
    parser.add_argument("--emit", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.emit is not None:
        emit(args.emit)
        return 0
    import numpy as np

    problems = []
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"current": None}
        if args.against is not None:
            trees["against"] = args.against.resolve()
        infos = {}
        for label, tree in trees.items():
            print(f"building the fields of {label} ({tree or ROOT})", file=sys.stderr, flush=True)
            infos[label] = build(tree, Path(tmp) / label)
        timings: dict = {label: {loop: [] for loop in LOOPS} for label in trees}
        outputs: dict = {}
        for r in range(ROUNDS):
            print(f"round {r + 1}/{ROUNDS}", file=sys.stderr, flush=True)
            for loop in LOOPS:
                for label in trees:
                    t = time_once(Path(tmp) / label, loop)
                    timings[label][loop].append(t["ns_per_evaluation"])
                    outputs[label, loop] = np.array(t["output"])
    result: dict = {
        "machine": {"nproc": os.cpu_count(), "python": platform.python_version()},
        "model": MODEL,
        "settings": {"evaluations": EVALUATIONS, "repetitions": REPETITIONS, "rounds": ROUNDS},
    }
    for label in trees:
        result[label] = {
            "tree": infos[label]["synth"],
            "loops": {
                loop: {
                    "us_per_evaluation": min(timings[label][loop]) / 1e3,
                    "us_per_evaluation_median": float(np.median(timings[label][loop])) / 1e3,
                    **infos[label]["loops"][loop],
                }
                for loop in LOOPS
            },
        }
    if "against" in trees:
        comparison = {}
        for loop in LOOPS:
            a, b = outputs["current", loop], outputs["against", loop]
            difference = float(np.max(np.abs(a - b)) / np.max(np.abs(b)))
            if not difference <= AGREEMENT:
                problems.append(f"{loop}: outputs differ by {difference:.2e} relative")
            comparison[loop] = {
                "speedup_best": min(timings["against"][loop]) / min(timings["current"][loop]),
                "instructions_ratio": infos["against"]["loops"][loop]["instructions"]
                / infos["current"]["loops"][loop]["instructions"],
                "output_difference_rel": difference,
            }
        result["comparison"] = comparison
    result["problems"] = problems
    print(json.dumps(result, indent=2))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
