"""``synth run``: the paper end to end on one model, stage by stage, with a report.

Stages, in order, each timed and reported by one progress line (cached stages say so):

1. ``gait``: :func:`synth.experiments.stages.ensure_gait` with the model's options;
2. ``orbit``: :func:`synth.experiments.stages.ensure_orbit` of that gait;
3. ``spectra``: rho(A11) at xi0, the start of any synthesis;
4. ``design``: the stored design (re-verified: the controller's final rho by the CVODES
   reference route, and its stored ``W`` certifies the recomputed A11), or the
   syntheses with ``redesign`` (:func:`synth.experiments.stages.ensure_design`);
   without any, xi0 with a high-gain observer (said so);
5. ``experiments``: the paper's section 6 walks with the friction cone enforced and the
   torques recorded (:mod:`synth.experiments.paper`): the 90 % velocity-error walk
   (fig. 2), the same with the 70 N push (fig. 3), on 3D models the walk without the IMU
   yaw angles (figs. 4-5), and the same start with xi0 and the seed observer;
6. ``robustness``: the stored ``synth robustness`` measurement of this design, if any;
   with ``robustness`` it is measured now and stored as ``synth robustness`` stores it
   (:func:`synth.experiments.stages.store_robustness`, on a dask ``LocalCluster`` or
   the running ``scheduler``), its figures copied into the output folder;
7. ``figures``, ``animations`` and ``report``: PNG figures, one self-contained HTML
   animation ``walk_<experiment>.html`` of every walk (:mod:`synth.experiments.animation`),
   ``result.json`` and ``report.md``
   (:mod:`synth.experiments.run_record`).

The output folder is written as a sibling temporary folder and renamed into place at the
end, so a failing stage leaves no half-written output (the model's files a stage
already saved stay: they are valid caches).
"""

from __future__ import annotations

import math
import os
import shutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.control.event import EventUpdate
from synth.control.observer import MeasurementModel, Observer, high_gain_observer
from synth.experiments.paper import (
    PAPER_STEPS,
    compare_yaw_measurements,
    push_walk,
    velocity_error_walk,
)
from synth.experiments.run_record import (
    GaitSummary,
    InitialSpectra,
    OrbitSummary,
    RecordedSettings,
    RunRecord,
    StageTime,
    save_run,
)
from synth.experiments.stages import Progress, Stages, ensure_design, ensure_gait, ensure_orbit
from synth.experiments.walks import WalkResult, WalkSettings, yaw_coordinate
from synth.gaits.closed_loop import FRICTION

__all__ = [
    "PAPER",
    "SEED_OBSERVER_BANDWIDTH",
    "RunLoop",
    "RunSettings",
    "animation_file",
    "experiment_plans",
    "observers_without_yaw",
    "run_loop",
    "run_paper",
]

#: The paper's figures (Akbari Hamed & Gregg, sec. 6) beside which the report shows ours.
#: One-step maps (with the left/right mirror); per stride rho_step^2 on a symmetric gait.
PAPER: Mapping[str, Any] = {
    "controller_rho_per_step": {"initial": 4.0307, "final": 0.7621, "iterations": 4},
    "observer_rho_per_step": {"initial": 26.8856, "final": 0.0053, "iterations": 19},
    "velocity_error": 0.9,
    "push": {"force_N": 70.0, "step": 5, "fraction_of_step": 0.2, "survived": True},
    "steps": 100,
}
#: Bandwidth (rad/s) of the observer used when the design holds none: a high-gain
#: observer fast enough to reject the paper's 90 % velocity error within the first step.
SEED_OBSERVER_BANDWIDTH = 40.0


@dataclass(frozen=True)
class RunSettings:
    """Settings of :func:`run_paper`.

    Attributes:
        out: Output folder (``result.json``, ``report.md``, figures).
        steps: Steps of every walk (the paper: 100).
        mu: Friction coefficient enforced in the walks (a slip is a fall).
        redesign: Run the syntheses instead of using the stored design.
        modulo_yaw: With ``redesign``: the controller modulo yaw (Remark 9); ``None``:
            as the model's design settings (as ``synth design``).
        yaw_measurements: With ``redesign``: the observer with the IMU yaw angles;
            ``None``: as the model's design settings.
        figures: Draw the figures and write the walks' animations.
        robustness: Measure robustness now and store it
            (:func:`synth.experiments.stages.store_robustness`, default settings with
            ``mu``) instead of reading the stored measurement.
        scheduler: With ``robustness``: the address of a running dask scheduler.
    """

    out: Path
    steps: int = PAPER_STEPS
    mu: float = FRICTION
    redesign: bool = False
    modulo_yaw: bool | None = None
    yaw_measurements: bool | None = None
    figures: bool = True
    robustness: bool = False
    scheduler: str | None = None


def _gait(model: GeneratedModel, spec: Path | None) -> tuple[Any, bool]:
    from synth.gaits.options import options_for

    return ensure_gait(model, options_for(model, None, spec))


def _spectra(orbit: Any) -> tuple[tuple[dict[str, Any], Any], bool]:
    """rho(A11) at xi0, and the orbit's linearization (the design stage reuses it)."""
    from synth.analysis.linearization import OrbitLinearization

    lin = OrbitLinearization.from_orbit(orbit)
    rho = float(lin.state_jacobian().spectral_radius)
    return ({"A11_xi0_per_stride": rho, "A11_xi0_per_step": math.sqrt(rho)}, lin), False


def _design(
    model: GeneratedModel, orbit: Any, lin: Any, spec: Path | None, settings: RunSettings,
    progress: Progress | None,
) -> tuple[dict[str, Any], bool]:  # fmt: skip
    """The controller and observer of the run, and their record (re-verified)."""
    result, cached = ensure_design(
        model, orbit, spec, force=settings.redesign, modulo_yaw=settings.modulo_yaw,
        yaw_measurements=settings.yaw_measurements, progress=progress,
    )  # fmt: skip
    run = run_loop(model, orbit)
    layer = run.layer
    record: dict[str, Any] = {
        "source": run.source,
        "controller": None,
        "observer": None,
        "event": None if layer is None else layer.summary(),
    }
    if result is not None:
        for kind in ("controller", "observer"):
            part = getattr(result, kind)
            if part is None:
                continue
            summary = part.summary()
            if cached and kind == "controller":  # re-verify the stored numbers
                summary["reverified"] = _reverify(part, orbit, lin)
            summary["modulo_yaw"] = part.modulo_yaw
            method = part.method.upper()
            summary["made_by"] = f"screening + {method}" if "screening" in part.notes else method
            record[kind] = summary
    if run.observer_source is not None:
        record["observer_source"] = run.observer_source
    record["modulo_yaw_observers"], without_yaw = observers_without_yaw(
        model, orbit, run.controller, spec, redesign=settings.redesign, progress=progress
    )
    used: dict[str, bool | None] = {"modulo_yaw": None, "yaw_measurements": None}
    if settings.redesign and result is not None:
        used["modulo_yaw"] = result.options["controller"]["modulo_yaw"]
        used["yaw_measurements"] = result.options["observer"]["yaw_measurements"]
    loop = {
        "record": record,
        "controller": run.controller,
        "observer": run.observer,
        "update": run.update,
        "used": used,
        "without_yaw": without_yaw,
    }
    return loop, cached


@dataclass(frozen=True, eq=False)
class RunLoop:
    """The closed loop ``synth run`` walks: the stored design on the orbit.

    Attributes:
        controller: The design's controller (xi0 without a design).
        observer: The design's observer, else a high-gain seed on the controller.
        layer: The design's stride-level layer, or ``None``.
        source: Where the controller and observer came from (one line).
        observer_source: The seed observer used when the design holds none, or ``None``.
    """

    controller: Any
    observer: Observer
    layer: Any
    source: str
    observer_source: str | None

    @property
    def update(self) -> EventUpdate | None:
        """The stride-level layer's law, or ``None``."""
        return None if self.layer is None else self.layer.update


def run_loop(model: GeneratedModel, orbit: Any) -> RunLoop:
    """The stored design's loop on ``orbit``, as the ``experiments`` stage walks it.

    Raises:
        DesignFileError: The stored design is stale or malformed.
    """
    from synth.design.results import design_path, stored_design, stored_event

    path = design_path(model)
    controller, observer, source = stored_design(orbit, path if path.is_file() else None)
    layer = stored_event(orbit, path) if path.is_file() else None
    seeded = None
    if observer is None:
        measurement = _seed_measurement(model, orbit)
        observer = high_gain_observer(
            controller, measurement, orbit.x0[: model.n_q], SEED_OBSERVER_BANDWIDTH
        )
        seeded = (
            f"{SEED_OBSERVER_BANDWIDTH:g} rad/s high-gain seed on "
            f"{','.join(measurement.bodies)} (the design holds no observer)"
        )
    return RunLoop(controller, observer, layer, source, seeded)


def observers_without_yaw(
    model: GeneratedModel, orbit: Any, controller: Any, spec: Path | None, *,
    redesign: bool = False, progress: Progress | None = None,
) -> tuple[dict[str, Any], dict[str, Observer]]:  # fmt: skip
    """The design's observers without the IMU yaw angles, for figs. 4-5 (3D models only).

    Each measurement set's stored part, or its synthesis on the run's controller when
    it is missing, stale or ``redesign`` asks (:func:`ensure_modulo_yaw_observer`).
    Returns their summaries (with the measurement set) and the observers, by set.
    """
    from synth.design.options import MODULO_YAW_SETS
    from synth.design.results import modulo_yaw_observer_from_result
    from synth.experiments.stages import ensure_modulo_yaw_observer

    if yaw_coordinate(model, orbit.x0[: model.n_q]) is None:
        return {}, {}
    records: dict[str, Any] = {}
    observers: dict[str, Observer] = {}
    for name in MODULO_YAW_SETS:
        part, cached = ensure_modulo_yaw_observer(
            model, orbit, name, spec, force=redesign, progress=progress
        )
        observers[name] = modulo_yaw_observer_from_result(part, orbit, controller)
        records[name] = {**part.summary(), "measurement": part.measurement, "cached": cached}
    return records, observers


def _seed_measurement(model: GeneratedModel, orbit: Any) -> MeasurementModel:
    """The design's measurements (the paper's 15 IMU angles on biped3d), pitch if planar."""
    from synth.design.options import ObserverOptions

    planar = yaw_coordinate(model, orbit.x0[: model.n_q]) is None
    return ObserverOptions(components=("pitch",) if planar else None).measurement(model)


def _reverify(part: Any, orbit: Any, lin: Any) -> dict[str, Any]:
    """The stored controller's rho and its W's certificate on the CVODES reference route.

    Both on the design's own loop (its xi and output gains), by a route independent of
    the collocation tables the design was computed on.
    """
    from synth.design.run import reference_jacobian
    from synth.spectra import spectral_radius
    from synth.synthesis.bmi import certified_rate

    A11 = reference_jacobian(part, orbit, lin)
    reference = spectral_radius(A11)
    out: dict[str, Any] = {
        "spectral_radius_reference": reference,
        "reference_relative_difference": abs(reference - part.spectral_radius_final)
        / part.spectral_radius_final,
    }
    if part.W is not None:
        W = np.asarray(part.W, dtype=float)
        rate = certified_rate(A11, W)
        eig = np.linalg.eigvalsh(W)
        out["certified_rate_recomputed"] = rate
        out["lyapunov_check"] = bool(
            rate < 1.0 and eig[0] > 0 and eig[-1] / eig[0] <= part.kappa * (1 + 1e-6)
        )
    return out


def experiment_plans(
    model: GeneratedModel, orbit: Any, observer: Observer, settings: RunSettings,
    update: EventUpdate | None = None, without_yaw: Mapping[str, Observer] | None = None,
) -> dict[str, Callable[[], WalkResult]]:  # fmt: skip
    """The walks of the run, by name, each to be walked when called.

    With the stride-level layer (``update``) the fig. 2 and 3 walks run with it and
    again without it (``*_continuous``), their distances in the layer's metric (full
    state unless it is modulo yaw). Each observer designed without the IMU yaw angles
    (``without_yaw``, by measurement set: ``no_yaw``, ``no_yaw_gyro``) walks the fig. 2
    start in the continuous loop, its record naming its measurement set. ``synth
    animate --experiment`` walks one of them.
    """
    modulo_yaw = True if update is None else update.modulo_yaw
    layered = WalkSettings(mu=settings.mu, modulo_yaw=modulo_yaw)
    plain = WalkSettings(mu=settings.mu)
    n = settings.steps
    out: dict[str, Callable[[], WalkResult]] = {
        "velocity_error": lambda: velocity_error_walk(
            model, observer, orbit, steps=n, settings=layered, update=update
        ),
        "push": lambda: push_walk(model, observer, orbit, steps=n, settings=layered, update=update),
    }
    if update is not None:
        out["velocity_error_continuous"] = lambda: velocity_error_walk(
            model, observer, orbit, steps=n, settings=layered,
            name="velocity_error_continuous",
        )  # fmt: skip
        out["push_continuous"] = lambda: push_walk(
            model, observer, orbit, steps=n, settings=layered, name="push_continuous"
        )

    def measured_without_yaw(name: str, designed: Observer) -> Callable[[], WalkResult]:
        def walk() -> WalkResult:  # figs. 4-5: one measurement set
            res = velocity_error_walk(model, designed, orbit, steps=n, name=name, settings=plain)
            m = designed.measurement
            measurement = {"bodies": list(m.bodies), "components": list(m.components)}
            return replace(res, metrics={**res.metrics, "measurement": measurement})

        return walk

    for name, designed in (without_yaw or {}).items():
        out[name] = measured_without_yaw(name, designed)

    def initial_controller() -> WalkResult:
        initial = high_gain_observer(
            orbit.controller, observer.measurement, orbit.x0[: model.n_q],
            SEED_OBSERVER_BANDWIDTH,
        )  # fmt: skip
        return velocity_error_walk(
            model, initial, orbit, steps=n, name="initial_controller", settings=plain
        )

    out["initial_controller"] = initial_controller
    return out


def _experiments(
    model: GeneratedModel, orbit: Any, observer: Observer, settings: RunSettings,
    update: EventUpdate | None = None, without_yaw: Mapping[str, Observer] | None = None,
) -> tuple[dict[str, WalkResult], bool]:  # fmt: skip
    """The walks of the run (:func:`experiment_plans`), by name."""
    plans = experiment_plans(model, orbit, observer, settings, update, without_yaw)
    return {name: walk() for name, walk in plans.items()}, False


_ROBUSTNESS_KEYS = ("basin", "survival", "push_tolerance", "paper_push", "settings", "source")


def _measure_robustness(
    model: GeneratedModel, settings: RunSettings, out: Path, progress: Progress | None
) -> tuple[dict[str, Any], bool]:
    """``synth robustness`` now, on the cluster of the settings; its figures into ``out``."""
    from synth.experiments.robustness import RobustnessSettings, with_changes
    from synth.experiments.stages import store_robustness

    stored, cached = store_robustness(
        model, with_changes(RobustnessSettings(), mu=settings.mu),
        scheduler=settings.scheduler, progress=progress,
    )  # fmt: skip
    summary = {k: stored.record[k] for k in _ROBUSTNESS_KEYS}
    summary["of_stored_design"] = True
    for name, path in stored.figures.items():  # push_map, convergence
        shutil.copy2(path, out / path.name)
        summary[name] = path.name
    return summary, cached


def _robustness(
    model: GeneratedModel, lineage: Mapping[str, str]
) -> tuple[dict[str, Any] | None, bool]:
    """The stored robustness measurement's summary, and whether it is of this design."""
    from synth.experiments.robustness import (
        RobustnessFileError,
        load_robustness,
        robustness_path,
    )

    path = robustness_path(model)
    if not path.is_file():
        return None, False
    try:
        stored = load_robustness(path)
    except RobustnessFileError:
        return None, False
    record = stored.to_json()
    summary = {k: record[k] for k in _ROBUSTNESS_KEYS}
    summary["of_stored_design"] = stored.lineage == dict(lineage)
    return summary, True


def _figures(
    model: GeneratedModel, spec: Path | None, walks: Mapping[str, WalkResult], out: Path
) -> tuple[dict[str, Any], bool]:
    """The figures of the walks that have a trace; the others are listed as skipped."""
    from modelgen.build import resolve_spec
    from synth.experiments import figures as fig

    def drawn(*names: str) -> bool:
        traces = [walks[n].trace for n in names]
        return all(t is not None and t.t.size > 0 for t in traces)

    ve, push = walks["velocity_error"], walks["push"]
    spec_path = spec if spec is not None else resolve_spec(model.name)
    plans: list[tuple[str, tuple[str, ...], Callable[[Path], Path]]] = [
        ("fig2_phase", ("velocity_error",),
         lambda p: fig.phase_portraits(ve, p, paper_figure="2")),
        ("fig2_velocity_errors", ("velocity_error",),
         lambda p: fig.velocity_estimation_errors(ve, p, model=model, paper_figure="2")),
        ("fig2_convergence", ("velocity_error", "initial_controller"),
         lambda p: fig.convergence({"designed": ve, "xi0 + seed observer":
                                    walks["initial_controller"]}, p, paper_figure="2")),
        ("fig3_phase", ("push",), lambda p: fig.phase_portraits(push, p, paper_figure="3")),
        ("fig3_convergence", ("push", "velocity_error"),
         lambda p: fig.convergence({"pushed": push, "not pushed": ve}, p, paper_figure="3",
                                   threshold=push.metrics["recovery_distance"])),
    ]  # fmt: skip
    if "push_continuous" in walks:  # the stride-level layer: fig. 3 with the heading
        plans.append(
            ("fig3_stride_layer", ("push", "push_continuous"),
             lambda p: fig.stride_layer_walks(push, walks["push_continuous"], p,
                                              paper_figure="3")),
        )  # fmt: skip
    if "no_yaw" in walks:
        rows = {"with IMU yaw": "velocity_error", "without IMU yaw": "no_yaw",
                "without IMU yaw, gyro z": "no_yaw_gyro"}  # fmt: skip
        rows = {label: name for label, name in rows.items() if name in walks}
        by_row = {label: walks[name] for label, name in rows.items()}
        plans += [
            ("fig4_5_yaw", ("velocity_error", "no_yaw"),
             lambda p: fig.yaw_comparison(compare_yaw_measurements(ve, walks["no_yaw"]), p,
                                          paper_figure="4-5")),
            ("fig4_phase", tuple(rows.values()),
             lambda p: fig.yaw_roll_portraits(by_row, p, paper_figure="4")),
            ("fig5_estimation_errors", tuple(rows.values()),
             lambda p: fig.estimation_errors(by_row, p, model=model, paper_figure="5")),
        ]  # fmt: skip
    # fig. 6: full state (the stride-level layer) beside modulo yaw (the continuous loop)
    modulo = "velocity_error_continuous" if "velocity_error_continuous" in walks else "no_yaw"
    if modulo in walks:
        layer = modulo == "velocity_error_continuous"
        first = "full state (stride-level layer)" if layer and not ve.modulo_yaw else "with IMU yaw"
        second = "modulo yaw (continuous loop)" if layer else "without IMU yaw"
        pair = {first: ve, second: walks[modulo]}
        plans += [
            ("fig6_com", ("velocity_error", modulo),
             lambda p: fig.com_top_view(pair, p, paper_figure="6")),
            ("fig6_walks", ("velocity_error", modulo),
             lambda p: fig.full_state_and_modulo_yaw(model, spec_path, pair, p,
                                                     paper_figure="6")),
        ]  # fmt: skip
    sticks = lambda p: fig.stick_strip(model, spec_path, ve, p, paper_figure="6")  # noqa: E731
    plans.append(("fig6_sticks", ("velocity_error",), sticks))
    paths: dict[str, str] = {}
    skipped: dict[str, str] = {}
    for name, needs, draw in plans:
        if drawn(*needs):
            paths[name] = draw(out / f"{name}.png").name
        else:
            fell = [n for n in needs if not drawn(n)]
            skipped[name] = f"walk {', '.join(fell)} fell before completing a step"
    return {"paths": paths, "skipped": skipped}, False


def _animations(
    model: GeneratedModel, spec: Path | None, walks: Mapping[str, WalkResult], out: Path,
    mu: float,
) -> tuple[dict[str, Any], bool]:  # fmt: skip
    """``walk_<experiment>.html`` of every walk (friction cone ``mu``).

    A walk that fell ends on the state of its fall and names the failure; one whose fall
    left no state (and no completed step) has nothing to show and is listed as skipped.
    """
    from modelgen.build import resolve_spec
    from synth.experiments.animation import animatable, animate_walk, write_html

    robot = resolve_spec(str(spec) if spec is not None else model.name)
    paths: dict[str, str] = {}
    skipped: dict[str, str] = {}
    for name, res in walks.items():
        if not animatable(res):
            skipped[name] = f"walk {name} fell before completing a step, at an unknown state"
            continue
        anim = animate_walk(model, robot, res, friction=mu)
        paths[name] = write_html(anim, out / animation_file(name)).name
    return {"paths": paths, "skipped": skipped}, False


def animation_file(experiment: str) -> str:
    """File name of an experiment's animation in the run's folder."""
    return f"walk_{experiment}.html"


def _experiment_record(res: WalkResult) -> dict[str, Any]:
    record = res.to_json()
    for key in ("distance_per_step", "estimation_error_per_step"):
        record[key] = record[key][:10]  # the first ten: the full series is in the figures
    record.pop("yaw_estimation_error_per_step", None)
    record.pop("heading_per_step", None)
    return record


def run_paper(
    model: GeneratedModel,
    spec: Path | None,
    settings: RunSettings,
    progress: Progress | None = None,
    stages: Stages | None = None,
) -> RunRecord:
    """Run the pipeline (module docstring); return ``result.json``'s record.

    Args:
        model: The built model.
        spec: Its spec path for a user robot, ``None`` for a built-in model.
        settings: :class:`RunSettings`.
        progress: Called with the syntheses' and the measurement's lines.
        stages: The caller's stages (e.g. its model build), continued here; default new
            ones reporting to ``progress``.

    Raises:
        HzdsynthError: A stage failed (one line naming it); no output folder is left.
    """
    from synth.experiments.robustness import stored_lineage

    stages = Stages(progress) if stages is None else stages
    out = settings.out
    partial = out.with_name(f".{out.name}.partial-{os.getpid()}")
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    try:
        gait = stages.run("gait", lambda: _gait(model, spec))
        orbit = stages.run("orbit", lambda: ensure_orbit(model, gait))
        spectra, lin = stages.run("spectra", lambda: _spectra(orbit))
        loop = stages.run("design", lambda: _design(model, orbit, lin, spec, settings, progress))
        walks = stages.run(
            "experiments",
            lambda: _experiments(
                model, orbit, loop["observer"], settings, loop["update"], loop["without_yaw"]
            ),
        )
        lineage = stored_lineage(model, orbit)  # after the design stage: --redesign rewrites it
        robustness: dict[str, Any] | None
        if settings.robustness:
            robustness = stages.run(
                "robustness", lambda: _measure_robustness(model, settings, partial, progress)
            )
        else:
            robustness = stages.run("robustness", lambda: _robustness(model, lineage))
        figures: dict[str, Any] = {"paths": {}, "skipped": {}}
        animations: dict[str, Any] = {"paths": {}, "skipped": {}}
        if settings.figures:
            figures = stages.run("figures", lambda: _figures(model, spec, walks, partial))
            animations = stages.run(
                "animations", lambda: _animations(model, spec, walks, partial, settings.mu)
            )
        record = RunRecord(
            model=model.name,
            lineage=lineage,
            spec=None if spec is None else str(spec),
            settings=RecordedSettings(
                settings.steps, settings.mu, settings.redesign, **loop["used"]
            ),
            gait=GaitSummary(gait.speed, gait.step_time, gait.cmt),
            orbit=OrbitSummary(orbit.periodicity_error, orbit.invariance_error),
            spectra=InitialSpectra(**spectra),
            **_strict(loop["record"]),
            experiments={name: _experiment_record(w) for name, w in walks.items()},
            robustness=robustness,
            figures=figures["paths"],
            figures_skipped=figures["skipped"],
            animations=animations["paths"],
            animations_skipped=animations["skipped"],
            paper=dict(PAPER),
            stages=_stage_times(stages),
        )
        stages.run("report", lambda: (save_run(record, partial), False))
        if out.exists():
            shutil.rmtree(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        partial.rename(out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return replace(record, stages=_stage_times(stages))


def _stage_times(stages: Stages) -> dict[str, StageTime]:
    return {name: StageTime(**time) for name, time in stages.record.items()}


def _strict(value: Any) -> Any:
    """``value`` with every NaN and infinity as ``None``: ``result.json`` is strict JSON.

    A design's summary holds NaN where nothing was computed (e.g. the hull distance of a
    design without BMI steps); the design file keeps those values.
    """
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_strict(v) for v in value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
