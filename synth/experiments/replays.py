"""The walks ``synth animate`` shows: a run's experiment, a fresh perturbation, a robustness run.

No walk is stored with its trajectory (a 100-step trace is megabytes; ``result.json``
and ``robustness.json`` keep what a walk did, not every state). The walks are
deterministic, so each one is walked again from what its record says, on the model's
stored orbit and design (the loop ``synth run`` walks, :func:`~synth.experiments.
pipeline.run_loop`), and refused with one line when the record was made from other
files than the current ones (its ``lineage``):

- :func:`experiment_animation`: an experiment of ``synth run`` by name
  (:func:`~synth.experiments.pipeline.experiment_plans`), with the steps and friction of
  a stored run's ``result.json`` when one is given;
- :func:`perturbed_animation`: a fresh walk from the orbit's start with the velocity
  estimates off by a fraction and an optional push;
- :func:`robustness_animation`: a run of a robustness measurement by its reference
  (:meth:`~synth.experiments.robustness.RobustnessResult.run`), re-simulated from its
  recorded perturbation (:func:`~synth.experiments.robustness.replay`), falls included.

Each returns a :class:`~synth.experiments.animation.WalkAnimation`, by default with the
friction cone of the walk's ``mu`` drawn at the stance foot.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from modelgen.runtime import GeneratedModel
from modelgen.spec import RobotSpec
from synth.errors import InvalidInput
from synth.experiments.animation import DISPLAY_FPS, WalkAnimation, animate_steps, animate_walk
from synth.experiments.paper import PAPER_STEPS, push_walk, velocity_error_walk
from synth.experiments.walks import Failure, Push, WalkResult, WalkSettings, yaw_coordinate
from synth.gaits.closed_loop import FRICTION
from synth.gaits.orbit import ClosedLoopOrbit

__all__ = ["experiment_animation", "perturbed_animation", "robustness_animation"]


def experiment_animation(
    model: GeneratedModel,
    spec: RobotSpec,
    orbit: ClosedLoopOrbit,
    name: str,
    *,
    results: Path | None = None,
    spec_path: Path | None = None,
    steps: int | None = None,
    mu: float | None = None,
    fps: float = DISPLAY_FPS,
    cone: bool = True,
    contact: bool = False,
) -> WalkAnimation:
    """``synth run``'s experiment ``name`` walked again.

    Args:
        model: The generated model.
        spec: Its description (the drawn bodies).
        orbit: Its stored orbit (the loop's reference and start).
        name: The experiment (``velocity_error``, ``push``, ...).
        results: A ``synth run`` output folder (or its ``result.json``): its steps and
            friction coefficient, and it must have run this experiment on the current
            model, orbit and design.
        spec_path: The robot spec's path for a user robot (its design settings for an
            observer without the IMU yaw angles that has to be designed first).
        steps: Steps of the walk (default: the run's, else the paper's 100).
        mu: Friction coefficient (default: the run's, else 0.6).
        fps: Display frames per second.
        cone: Draw the stance foot's friction cone of the walk's ``mu``.
        contact: Draw a marker at the stance foot (with ``cone``: always).

    Raises:
        InvalidInput: An unknown experiment, or a run of other files (one line).
        RunFileError: A malformed ``result.json``.
    """
    from synth.design.options import MODULO_YAW_SETS
    from synth.experiments.pipeline import (
        RunSettings,
        experiment_plans,
        observers_without_yaw,
        run_loop,
    )
    from synth.experiments.run_record import RESULT_FILE, load_run

    if results is not None:
        from synth.experiments.robustness import stored_lineage

        record = load_run(results)
        where = results / RESULT_FILE if results.is_dir() else results
        if record.model != model.name:
            raise InvalidInput(f"{where}: a run of {record.model}, not of {model.name}")
        if record.lineage != stored_lineage(model, orbit):
            raise InvalidInput(
                f"{where}: made from another build, orbit or design than the current one "
                f"(run synth run {model.name} again)"
            )
        if name not in record.experiments:
            raise InvalidInput(
                f"{where}: no experiment {name!r} (experiments: {', '.join(record.experiments)})"
            )
        steps = record.settings.steps if steps is None else steps
        mu = record.settings.mu if mu is None else mu
    mu = FRICTION if mu is None else mu
    loop = run_loop(model, orbit)
    settings = RunSettings(out=Path(), steps=PAPER_STEPS if steps is None else steps, mu=mu)
    without_yaw: dict[str, Any] = {}
    if name in MODULO_YAW_SETS:  # its observer: stored, else designed as synth run does
        _, without_yaw = observers_without_yaw(model, orbit, loop.controller, spec_path)
    plans = experiment_plans(model, orbit, loop.observer, settings, loop.update, without_yaw)
    if name not in plans:
        names = [*plans]
        if yaw_coordinate(model, orbit.x0[: model.n_q]) is not None:
            names[-1:-1] = [n for n in MODULO_YAW_SETS if n not in plans]
        raise InvalidInput(
            f"{model.name}: no experiment {name!r} (experiments: {', '.join(names)})"
        )
    return animate_walk(
        model, spec, plans[name](), fps=fps, friction=mu if cone else None, contact=contact
    )


def perturbed_animation(
    model: GeneratedModel,
    spec: RobotSpec,
    orbit: ClosedLoopOrbit,
    *,
    steps: int,
    velocity_error: float = 0.0,
    push: Push | None = None,
    mu: float = FRICTION,
    stride_layer: bool = True,
    fps: float = DISPLAY_FPS,
    cone: bool = True,
    contact: bool = False,
) -> WalkAnimation:
    """A fresh walk of the stored design from the orbit's start, perturbed.

    Args:
        model: The generated model.
        spec: Its description (the drawn bodies).
        orbit: Its stored orbit (the loop's reference and start).
        steps: Steps of the walk.
        velocity_error: Every velocity estimate off by this fraction at the start
            (:func:`~synth.control.observer.velocity_error_start`; the paper: 0.9).
        push: A push during one step (:class:`~synth.experiments.walks.Push`).
        mu: Friction coefficient enforced (a slip is a fall).
        stride_layer: Walk with the design's stride-level layer, if it has one.
        fps: Display frames per second.
        cone: Draw the stance foot's friction cone of the walk's ``mu``.
        contact: Draw a marker at the stance foot (with ``cone``: always).
    """
    from synth.experiments.pipeline import run_loop

    loop = run_loop(model, orbit)
    update = loop.update if stride_layer else None
    modulo_yaw = True if update is None else update.modulo_yaw
    settings = WalkSettings(mu=mu, modulo_yaw=modulo_yaw)
    if push is None:
        res = velocity_error_walk(
            model, loop.observer, orbit, steps=steps, velocity_error=velocity_error,
            name="walk", settings=settings, update=update,
        )  # fmt: skip
    else:
        res = push_walk(
            model, loop.observer, orbit, steps=steps, velocity_error=velocity_error, push=push,
            name="push", settings=settings, update=update,
        )  # fmt: skip
    if velocity_error:
        res = _named(res, f"{res.name}, velocity estimates {velocity_error:+.0%} off")
    return animate_walk(model, spec, res, fps=fps, friction=mu if cone else None, contact=contact)


def _named(res: WalkResult, name: str) -> WalkResult:
    return replace(res, name=name)


def robustness_animation(
    model: GeneratedModel,
    spec: RobotSpec,
    orbit: ClosedLoopOrbit,
    ref: str,
    *,
    path: Path | None = None,
    fps: float = DISPLAY_FPS,
    cone: bool = True,
    contact: bool = False,
) -> WalkAnimation:
    """Run ``ref`` of the stored robustness measurement, simulated again from its record.

    Args:
        model: The generated model.
        spec: Its description (the drawn bodies).
        orbit: Its stored orbit (the loop's reference and start).
        ref: ``GROUP:INDEX`` (``basin:12``, ``push_map:3``, ``paper_push``) or the index
            over all runs (:meth:`~synth.experiments.robustness.RobustnessResult.run`).
        path: The ``robustness.json`` (default: the model's stored one).
        fps: Display frames per second.
        cone: Draw the stance foot's friction cone of the walk's ``mu``.
        contact: Draw a marker at the stance foot (with ``cone``: always).

    Raises:
        InvalidInput: No measurement, an unknown run, a measurement of other files, or
            a replay that does not do what the record says (one line).
        RobustnessFileError: A malformed ``robustness.json``.
    """
    from synth.experiments.robustness import (
        LoopFiles,
        lineage,
        load_robustness,
        replay,
        robustness_path,
    )

    file = robustness_path(model) if path is None else path
    if not file.is_file():
        raise InvalidInput(f"{file}: no robustness measurement (run synth robustness first)")
    stored = load_robustness(file)
    outcome = stored.run(ref)
    files = LoopFiles.of(model)
    current = lineage(model, orbit, files.design_file_hash)
    if stored.lineage != current:
        raise InvalidInput(
            f"{file}: measured on another build, orbit or design than the current one "
            f"(run synth robustness {model.name} again)"
        )
    run = replay(files, stored.settings, outcome.spec)
    if (run.failure is None) != (outcome.failure is None) or len(run.distances) != outcome.strides:
        raise InvalidInput(
            f"{file}: run {ref} did not replay as recorded ({outcome.strides} strides, "
            f"{'fell' if outcome.failure else 'no fall'} recorded; {len(run.distances)} "
            f"strides, {'fell' if run.failure else 'no fall'} now)"
        )
    s = outcome.spec
    push = None
    if s.kind != "basin":
        push = Push(
            force=s.force, step=stored.settings.push_step, onset=s.onset,
            duration=stored.settings.push_duration,
        )  # fmt: skip
    failure = None
    if run.failure is not None:
        f = run.failure
        failure = Failure(int(f["step"]), str(f["error"]), str(f["message"]), float(f["t"]),
                          run.domain, x=run.x_fall)  # fmt: skip
    what = (
        f"basin run, eps {s.eps:g} ({s.mode}), draw {s.index}"
        if s.kind == "basin"
        else f"push run, onset {s.onset:g} of the step"
    )
    fate = "converged" if outcome.converged else ("fell" if outcome.failure else "survived")
    name = f"robustness {ref} ({what}; {s.feedback}; {fate})"
    return animate_steps(
        model, spec, run.records, name=name, fps=fps, contact=contact,
        friction=stored.settings.mu if cone else None,
        push=push, window=run.window, failure=failure,
    )  # fmt: skip
