r"""Robustness as measured quantities: the basin, the push tolerance and a push map.

A linear certificate (``rho(A) < 1``) says that *small enough* perturbations die out;
it says nothing of how small. This module measures it on the nonlinear hybrid model,
with the friction cone enforced (``mu``; a slip is a fall, as the paper's domain of
admissibility requires) and the torques recorded.

**Runs.** Every run starts at the beginning of the cycle's first domain and walks whole
strides with :func:`synth.sim.hybrid.simulate_steps` (compiled route), under state feedback
(the plant driven by the designed controller) or with the observer in the loop (the
controller fed the estimate). It ends at a fall (the simulator's error class is the
failure), at convergence, or after ``strides`` strides.

- *Distance* to the orbit after each stride: ``||x - x*||_2 / ||x*||_2`` at the start of
  the first domain, without the yaw angle when the design is modulo yaw (the heading then
  settles to a new constant, Remark 9). *Converged*: distance ``<= converged``.
- *Basin* (for each relative size ``eps``): ``n`` seeded perturbations per mode, in the
  chart of the post-impact section (:class:`synth.cycle.Section`, so the swing foot
  starts on the ground): ``z = z* + eps ||z*||_2 u`` with ``u`` uniform on the unit
  sphere of the velocity coordinates (``"velocities"``) or of all of them (``"all"``).
  With the observer the estimate starts at the unperturbed ``x*``.
- *Push tolerance*: the paper's start (every velocity estimate 90 % off,
  :func:`synth.control.observer.velocity_error_start`) with the observer, and a force
  at the centre of mass in one world direction (``+x``, ``-x`` frontal; ``+y``, ``-y``
  sagittal) during the first ``push_duration`` of step ``push_step``. Survived: no fall
  within ``push_strides`` strides. The largest survived force is found to
  ``push_resolution`` N by doubling from ``push_start`` N, then bisection (survival is
  taken as monotone in the force; the push map's falls below it are listed,
  :func:`falls_below_tolerance`).
- *Paper push* (Fig. 3): 70 N along ``+x``, the same start and window; its final
  distance, peak torque and friction ratio.
- *Push map*: survival over ``push_map_forces`` x ``push_map_onsets`` (fraction of the
  step at which the window opens), frontal and sagittal, both signs.

Every survived run records its peak torque (``max |u|`` sampled along each step, N m),
peak friction ratio ``|F_t| / F_n``, smallest normal force (N) and smallest mid-swing
clearance (m).

**Execution.** The runs are independent: they go to a dask.distributed cluster (a
``LocalCluster`` with one single-threaded worker process per core by default, or an
existing scheduler), and results are gathered as they finish. Each run's random draw
is seeded by its own index, and results are ordered by run, so the same seed gives the
same numbers on any number of workers. A worker builds its loop (:func:`loop_context`)
once per content of the orbit and design files (:class:`LoopFiles`), so workers that
stay up between measurements follow a new design.

One module because the measurement is one definition: the settings, the run a worker
executes and the searches built on it state the same quantities, and
:class:`RobustnessResult` writes and reads them as ``robustness.json``
(:func:`load_robustness`).
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import os
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.control.event import EventUpdate
from synth.control.observer import (
    PAPER_VELOCITY_ERROR,
    Observer,
    high_gain_observer,
    velocity_error_start,
)
from synth.control.virtual_constraints import output_gains
from synth.cycle import Section, domain_cycle
from synth.design.options import ObserverOptions
from synth.design.results import (
    design_path,
    load_result,
    orbit_hash,
    stored_design,
    stored_event,
)
from synth.errors import HybridSimulationError, InvalidInput
from synth.experiments.walks import PAPER_FORCE, PAPER_PUSH_STEP
from synth.gaits.orbit import ClosedLoopOrbit, load_orbit, orbit_path
from synth.persistence import (
    DataFileError,
    file_fields,
    finite_or_none,
    model_file,
    plain,
    read_json,
    read_record,
    read_value,
    record_hash,
)
from synth.sim.disturbance import Disturbance
from synth.sim.hybrid import simulate_steps
from synth.sim.records import StepRecord

__all__ = [
    "DIRECTIONS",
    "DistanceMetric",
    "RobustnessSettings",
    "RunSpec",
    "RunOutcome",
    "ROBUSTNESS_FORMAT",
    "RobustnessFileError",
    "RobustnessResult",
    "LoopContext",
    "LoopFiles",
    "loop_context",
    "basin_start",
    "execute",
    "replay",
    "RunSteps",
    "falls_below_tolerance",
    "load_robustness",
    "file_hash",
    "lineage",
    "stored_lineage",
    "measure_robustness",
    "robustness_path",
]

#: What a measurement's distances to the orbit measure.
DistanceMetric = Literal["full_state", "modulo_yaw"]

#: Push directions: name -> unit world vector (x frontal, y sagittal / walking).
DIRECTIONS: dict[str, tuple[float, float, float]] = {
    "+x": (1.0, 0.0, 0.0),
    "-x": (-1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
}


@dataclass(frozen=True)
class RobustnessSettings:
    """What to measure and how (every field is in the result's ``settings``).

    Attributes:
        epsilons: Relative perturbation sizes of the basin.
        n: Perturbations per size, mode and feedback.
        seed: Seed of the perturbations.
        modes: ``"velocities"`` and/or ``"all"`` (see the module docstring).
        feedbacks: ``"state_feedback"`` and/or ``"observer"``.
        strides: Longest basin run, strides.
        converged: Relative distance that counts as converged.
        mu: Friction coefficient enforced by the simulator.
        modulo_yaw: Distances without the yaw angle; ``None``: as the design.
        velocity_error: The paper's start of the push runs (``x_hat`` velocities
            ``(1 + velocity_error) v``).
        push_step: The pushed step (1-based).
        push_duration: Window length, fraction of the orbit's step time.
        push_strides: Length of the push runs, strides.
        push_start: First force of the doubling search, N.
        push_max: Largest force tried, N.
        push_resolution: Bisection stops when the bracket is this narrow, N.
        push_map_forces: Magnitudes of the push map, N.
        push_map_onsets: Window openings of the push map, fractions of the step.
        push_map_strides: Length of the push-map runs, strides.
        observer_bandwidth: High-gain observer (rad/s) used when the design holds none.
        rtol: DOP853 tolerance of every run (relative and absolute).
        max_step_ratio: A step longer than this many orbit step times is a fall
            (``GuardNotReached``: the swing foot hovers instead of touching down).
        settling_time: Output dynamics of the controller (s, 2 % settling of
            ``ddz + k1 dz + k0 z = 0``); ``None``: the design's gains (the orbit's,
            the paper's 20 ms, unless the design chose its own).
        stride_layer: Run the design's stride-level layer (event-based updates of the
            virtual constraints, :mod:`synth.design.event`) when it has one; it was made
            for the design's output gains, so another ``settling_time`` runs without it.
    """

    epsilons: tuple[float, ...] = (1e-3, 1e-2, 3e-2, 1e-1)
    n: int = 20
    seed: int = 0
    modes: tuple[str, ...] = ("velocities", "all")
    feedbacks: tuple[str, ...] = ("state_feedback", "observer")
    strides: int = 30
    converged: float = 1e-6
    mu: float = 0.6
    modulo_yaw: bool | None = None
    velocity_error: float = PAPER_VELOCITY_ERROR
    push_step: int = PAPER_PUSH_STEP
    push_duration: float = 0.2
    push_strides: int = 15
    push_start: float = 8.0
    push_max: float = 512.0
    push_resolution: float = 1.0
    push_map_forces: tuple[float, ...] = (25.0, 50.0, 75.0, 100.0, 150.0)
    push_map_onsets: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75)
    push_map_strides: int = 8
    observer_bandwidth: float = 40.0
    rtol: float = 1e-8
    max_step_ratio: float = 3.0
    settling_time: float | None = None
    stride_layer: bool = True

    def __post_init__(self) -> None:
        def bad(name: str, problem: str) -> InvalidInput:
            return InvalidInput(f"robustness settings: {name}: {problem}")

        if not self.epsilons or not all(math.isfinite(e) and e > 0 for e in self.epsilons):
            raise bad("epsilons", f"need finite sizes > 0, got {self.epsilons}")
        if self.n < 1:
            raise bad("n", f"need at least one run per size, got {self.n}")
        if self.seed < 0:
            raise bad("seed", f"must be >= 0, got {self.seed}")
        if not set(self.modes) <= {"velocities", "all"} or not self.modes:
            raise bad("modes", f"'velocities' and/or 'all', got {self.modes}")
        if not set(self.feedbacks) <= {"state_feedback", "observer"} or not self.feedbacks:
            raise bad("feedbacks", f"'state_feedback' and/or 'observer', got {self.feedbacks}")
        for name in ("strides", "push_step", "push_strides", "push_map_strides"):
            if getattr(self, name) < 1:
                raise bad(name, f"must be >= 1, got {getattr(self, name)}")
        positive = ("converged", "mu", "push_duration", "push_start", "push_max",
                    "push_resolution", "observer_bandwidth", "rtol", "max_step_ratio")  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise bad(name, f"must be a finite number > 0, got {value}")
        if self.settling_time is not None and not (
            math.isfinite(self.settling_time) and self.settling_time > 0
        ):
            raise bad("settling_time", f"must be a finite number > 0, got {self.settling_time}")
        if self.push_step > 2 * self.push_strides:
            raise bad("push_step", f"step {self.push_step} is after the push runs end")


@dataclass(frozen=True)
class RunSpec:
    """One run (see the module docstring).

    Attributes:
        kind: ``"basin"``, ``"push"`` (tolerance and paper push) or ``"map"``.
        feedback: ``"state_feedback"`` or ``"observer"``.
        strides: Longest run, strides.
        eps: Basin: relative size. mode: Basin: ``"velocities"`` or ``"all"``.
        index: Basin: the draw's index (seeds its perturbation).
        force: Push: world force, N ``(3,)``. onset: Push: window opening, fraction of T.
    """

    kind: str
    feedback: str
    strides: int
    eps: float = 0.0
    mode: str = ""
    index: int = 0
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    onset: float = 0.0


@dataclass(frozen=True)
class RunOutcome:
    """What one run did.

    Attributes:
        spec: The run.
        survived: No fall.
        converged: Distance reached ``converged``.
        strides: Strides completed.
        distances: Relative distance after each completed stride.
        failure: ``None``, or ``{"error", "message", "step", "t"}`` of the fall.
        peak_torque: Largest sampled ``|u|`` of the completed steps
            (``StepRecord.max_torque``), N m (``None``: no step completed).
        peak_friction_ratio: Largest ``|F_t| / F_n`` of the stance foot.
        min_normal_force: Smallest stance-foot normal force, N.
        min_clearance: Smallest mid-swing swing-foot height, m.
        seconds: Wall time of the run, s.
    """

    spec: RunSpec
    survived: bool
    converged: bool
    strides: int
    distances: tuple[float, ...]
    failure: dict[str, Any] | None
    peak_torque: float | None
    peak_friction_ratio: float | None
    min_normal_force: float | None
    min_clearance: float | None
    seconds: float

    def record(self) -> dict[str, Any]:
        """The physical record (plain JSON)."""
        return {
            "peak_torque": self.peak_torque,
            "peak_friction_ratio": self.peak_friction_ratio,
            "min_normal_force": self.min_normal_force,
            "min_clearance": self.min_clearance,
        }


@dataclass(frozen=True, eq=False)
class LoopContext:
    """What a worker needs to run: the model, orbit, feedbacks, reference values.

    Attributes:
        model: The generated model. orbit: Its stored orbit.
        controller: The designed controller (state feedback).
        observer: The designed observer, or a high-gain one on the designed controller.
        source: Where the controller and observer came from (one line).
        update: The stride-level layer's law, or ``None`` (the continuous loop only).
        modulo_yaw: Distances without the yaw angle.
        yaw: Index of the yaw angle in the state, or ``None``.
        section: The post-impact section of the first domain.
        stride_steps: Steps per stride.
        lineage: :func:`lineage` of the files the context was built from.
    """

    model: GeneratedModel
    orbit: ClosedLoopOrbit
    controller: Any
    observer: Observer
    source: str
    update: EventUpdate | None
    modulo_yaw: bool
    yaw: int | None
    section: Section
    stride_steps: int
    lineage: dict[str, str]


def file_hash(path: str | Path | None) -> str:
    """SHA-256 of a file's text (:func:`synth.persistence.record_hash`); ``""`` if absent."""
    if path is None or not Path(path).is_file():
        return ""
    return record_hash(Path(path).read_text())


def lineage(model: GeneratedModel, orbit: ClosedLoopOrbit, design_hash: str) -> dict[str, str]:
    """What a result was derived from, as ``robustness.json`` and ``result.json`` record it.

    Args:
        model: The model; its content hash.
        orbit: The orbit; :func:`synth.design.results.orbit_hash`.
        design_hash: :func:`file_hash` of the design file (``""``: no design file).
    """
    return {
        "model_hash": model.meta["hash"],
        "orbit_hash": orbit_hash(orbit),
        "design_hash": design_hash,
    }


def stored_lineage(model: GeneratedModel, orbit: ClosedLoopOrbit) -> dict[str, str]:
    """:func:`lineage` with the model's stored design file (:func:`file_hash`; ``""``: none)."""
    return lineage(model, orbit, file_hash(design_path(model)))


def robustness_path(
    model: GeneratedModel, *, write: bool = False, continuous: bool = False
) -> Path:
    """The robustness file ``robustness.json`` of a generated model, to read or to ``write``.

    ``continuous``: ``robustness_continuous.json``, the measurement without the
    stride-level layer that ``synth robustness --compare-continuous`` keeps beside it.
    :func:`synth.persistence.model_file`: the package's own folder in a source tree, the
    user data folder for an installed package.
    """
    name = "robustness_continuous.json" if continuous else "robustness.json"
    return model_file(model.package_dir, name, write=write)


@dataclass(frozen=True)
class LoopFiles:
    """The files a measurement's loop is built from, with the content they had when chosen.

    Chosen once by the caller (:meth:`of`) and sent to every worker, so that all runs read
    the same files; the content hashes key the workers' contexts (:func:`loop_context`).

    Attributes:
        package_dir: The model's package folder.
        orbit_file: The orbit file. orbit_file_hash: :func:`file_hash` of its text.
        design_file: The design file, or ``None`` for none (xi0).
        design_file_hash: :func:`file_hash` of its text (``""`` without one).
    """

    package_dir: str
    orbit_file: str
    orbit_file_hash: str
    design_file: str | None
    design_file_hash: str

    @classmethod
    def of(cls, model: GeneratedModel, design: str | Path | None = None) -> LoopFiles:
        """The files of ``model``: its orbit, and ``design`` or its stored design, if any."""
        orbit = orbit_path(model)
        file = Path(design) if design is not None else design_path(model)
        chosen = str(file.absolute()) if design is not None or file.is_file() else None
        return cls(
            package_dir=str(Path(model.package_dir).absolute()),
            orbit_file=str(orbit.absolute()),
            orbit_file_hash=file_hash(orbit),
            design_file=chosen,
            design_file_hash=file_hash(chosen),
        )

    def check(self) -> None:
        """Refuse files whose content changed since they were chosen (one line).

        Raises:
            InvalidInput: The orbit or design file changed during the measurement.
        """
        for path, digest in ((self.orbit_file, self.orbit_file_hash),
                             (self.design_file, self.design_file_hash)):  # fmt: skip
            if file_hash(path) != digest:
                raise InvalidInput(f"{path}: changed during the robustness measurement")


def loop_context(
    files: LoopFiles,
    bandwidth: float,
    modulo_yaw: bool | None,
    settling_time: float | None = None,
    stride_layer: bool = True,
) -> LoopContext:
    """The context of the loop built from ``files`` (once per process and file content).

    Args:
        files: The model's package, orbit and design files (:meth:`LoopFiles.of`).
        bandwidth: High-gain observer (rad/s) when the design holds no observer.
        modulo_yaw: As :class:`RobustnessSettings`.
        settling_time: As :class:`RobustnessSettings`.
        stride_layer: As :class:`RobustnessSettings`.

    Raises:
        InvalidInput: A file's content is no longer what ``files`` recorded.
    """
    files.check()
    return _built_context(files, bandwidth, modulo_yaw, settling_time, stride_layer)


@functools.lru_cache(maxsize=4)
def _built_context(
    files: LoopFiles,
    bandwidth: float,
    modulo_yaw: bool | None,
    settling_time: float | None,
    stride_layer: bool,
) -> LoopContext:
    """:func:`loop_context`, cached by its arguments: the files' content hashes among them."""
    model = GeneratedModel(Path(files.package_dir))
    orbit = load_orbit(model, Path(files.orbit_file))
    controller, observer, source = stored_design(orbit, files.design_file)
    if settling_time is not None:
        controller = controller.with_parameters(gains=output_gains(settling_time))
        observer = None if observer is None else observer.with_controller(controller)
        source += f"; output gains for {settling_time * 1e3:g} ms settling"
    if observer is None:  # the design's measurements, a high-gain seed's gains
        measurement = ObserverOptions().measurement(model)
        observer = high_gain_observer(controller, measurement, orbit.x0[: model.n_q], bandwidth)
        source += f"; observer: {bandwidth:g} rad/s high-gain seed on {measurement.key()}"
    design_modulo_yaw = False
    update = None
    if files.design_file is not None:
        stored = load_result(files.design_file).controller
        design_modulo_yaw = bool(stored is not None and stored.modulo_yaw)
        layer = stored_event(orbit, files.design_file) if stride_layer else None
        if layer is not None and settling_time is None:
            update = layer.update
            design_modulo_yaw = update.modulo_yaw  # the layer steers the heading unless
            kind = "modulo yaw" if update.modulo_yaw else "full state"
            source += f"; stride-level layer ({kind}, beta_max {update.beta_max:g} rad)"
        elif layer is not None:
            source += "; stride-level layer off (made for the design's output gains)"
    yaw = model.coordinates.index("qz") if "qz" in model.coordinates else None
    files.check()  # what was read is what the hashes name
    return LoopContext(
        model=model,
        orbit=orbit,
        controller=controller,
        observer=observer,
        source=source,
        update=update,
        modulo_yaw=design_modulo_yaw if modulo_yaw is None else modulo_yaw,
        yaw=yaw,
        section=Section.at(model, orbit.domain, orbit.x0),
        stride_steps=len(domain_cycle(model, orbit.domain)),
        lineage=lineage(model, orbit, files.design_file_hash),
    )


def _distance(ctx: LoopContext, x: np.ndarray) -> float:
    keep = np.ones(ctx.model.n_x, dtype=bool)
    if ctx.modulo_yaw and ctx.yaw is not None:
        keep[ctx.yaw] = False
    ref = ctx.orbit.x0[keep]
    return float(np.linalg.norm(x[: ctx.model.n_x][keep] - ref) / np.linalg.norm(ref))


def basin_start(ctx: LoopContext, spec: RunSpec, seed: int) -> np.ndarray:
    """The perturbed start of basin run ``spec``: on the section, ``eps`` relative away.

    ``(n_x,)``; drawn from a generator seeded by ``(seed, eps, mode, index)`` only.
    """
    draw = zlib.crc32(f"{spec.eps!r}/{spec.mode}".encode())  # the same on every worker
    rng = np.random.default_rng([seed, draw, spec.index])
    z = ctx.section.coords(ctx.orbit.x0)
    n_q = ctx.model.n_q
    subspace = np.arange(n_q - 1, z.size) if spec.mode == "velocities" else np.arange(z.size)
    u = rng.standard_normal(subspace.size)
    z[subspace] += spec.eps * float(np.linalg.norm(z)) * u / np.linalg.norm(u)
    return ctx.section.state(z)


@dataclass(frozen=True, eq=False)
class RunSteps:
    """What one run simulated, step by step (:func:`replay`).

    Attributes:
        records: The completed steps (an observer run's records hold plant and estimate).
        distances: Relative distance after each completed stride.
        converged: The run stopped because the distance reached ``converged``.
        failure: ``None``, or ``{"error", "message", "step", "t"}`` of the fall.
        window: The push's ``(t_on, t_off)`` window, s, or ``None`` (no push opened).
        domain: The domain of the step after the last record (the failing one).
        x_fall: The plant's state at the fall ``(n_x,)``, if the simulator knew it.
    """

    records: tuple[StepRecord, ...]
    distances: tuple[float, ...]
    converged: bool
    failure: dict[str, Any] | None
    window: tuple[float, float] | None
    domain: str
    x_fall: np.ndarray | None = None


def _follow(ctx: LoopContext, settings: RobustnessSettings, spec: RunSpec) -> RunSteps:
    """Simulate run ``spec`` on ``ctx`` until it falls, converges or ends."""
    model, orbit = ctx.model, ctx.orbit
    observed = spec.feedback == "observer"
    if spec.kind == "basin":
        x_plant = basin_start(ctx, spec, settings.seed)
        x_hat = orbit.x0.copy()
    else:
        x_plant = orbit.x0.copy()
        x_hat = velocity_error_start(orbit.x0, settings.velocity_error)
    loop = ctx.observer if observed else ctx.controller
    x = np.concatenate([x_plant, x_hat]) if observed else x_plant
    window: list[tuple[float, float]] = []

    def pushes(step: int, t_start: float) -> list[Disturbance]:
        if spec.kind == "basin" or step != settings.push_step:
            return []
        on = t_start + spec.onset * orbit.step_time
        window.append((on, on + settings.push_duration * orbit.step_time))
        return [Disturbance(spec.force, *window[-1])]

    walk = simulate_steps(
        model, loop, orbit.domain, x, steps=spec.strides * ctx.stride_steps, pushes=pushes,
        rtol=settings.rtol, atol=settings.rtol, mu=settings.mu,
        max_step_time=settings.max_step_ratio * orbit.step_time, update=ctx.update,
    )  # fmt: skip
    records: list[StepRecord] = []
    distances: list[float] = []
    failure: dict[str, Any] | None = None
    x_fall = None
    converged = False
    try:
        for rec in walk:
            records.append(rec)
            step = len(records)
            if step % ctx.stride_steps:
                continue
            distances.append(_distance(ctx, rec.x_plus))
            pushed = spec.kind == "basin" or step >= settings.push_step
            if pushed and distances[-1] <= settings.converged:
                converged = True
                break
    except HybridSimulationError as exc:
        step = len(records) + 1
        failure = {"error": type(exc).__name__, "message": str(exc), "step": step, "t": exc.t}
        x_fall = None if exc.x is None else exc.x[: model.n_x]
    opened = None
    if window:  # the push stops at its step's impact or at the fall
        on, off = window[0]
        if len(records) >= settings.push_step:
            off = min(off, records[settings.push_step - 1].t_impact)
        elif failure is not None:
            off = min(off, float(failure["t"]))
        opened = (on, off)
    return RunSteps(
        records=tuple(records), distances=tuple(distances), converged=converged,
        failure=failure, window=opened,
        domain=records[-1].next_domain if records else orbit.domain, x_fall=x_fall,
    )  # fmt: skip


def replay(files: LoopFiles, settings: RobustnessSettings, spec: RunSpec) -> RunSteps:
    """Simulate run ``spec`` again, as :func:`execute` did, keeping its steps.

    The runs are deterministic (a basin draw is seeded by ``(seed, eps, mode, index)``),
    so a recorded run is replayed from its :class:`RunSpec` and the measurement's settings
    on the same files.
    """
    return _follow(_settings_context(files, settings), settings, spec)


def execute(files: LoopFiles, settings: RobustnessSettings, spec: RunSpec) -> RunOutcome:
    """Run ``spec`` (module docstring); module-level so that cluster workers can run it."""
    start = time.perf_counter()
    steps = replay(files, settings, spec)
    records, distances, failure = list(steps.records), steps.distances, steps.failure
    converged = steps.converged
    survived = failure is None
    peak = max((r.max_torque for r in records), default=None)
    return RunOutcome(
        spec=spec,
        survived=survived,
        converged=converged,
        strides=len(distances),
        distances=tuple(distances),
        failure=failure,
        peak_torque=peak,
        peak_friction_ratio=max((r.max_friction_ratio for r in records), default=None),
        min_normal_force=min((r.min_normal_force for r in records), default=None),
        min_clearance=min((r.min_clearance for r in records), default=None),
        seconds=time.perf_counter() - start,
    )


# ---------------------------------------------------------------------- the measurement
#: Version of the JSON layout of :meth:`RobustnessResult.to_json` (``robustness.json``).
ROBUSTNESS_FORMAT = 1


class RobustnessFileError(DataFileError):
    """A robustness file is unreadable or has an invalid field (one line)."""


@dataclass(frozen=True, eq=False)
class RobustnessResult:
    """The measurement; :meth:`to_json` is the object of ``robustness.json``.

    Attributes:
        model: Model name. source: Where the controller and observer came from.
        settings: The settings. lineage: Hashes of the model, orbit and design used.
        basin: ``{eps: {feedback: fraction converged}}`` over all modes
            (:attr:`survival`: the fraction that did not fall).
        basin_runs: Every basin run.
        push_tolerance: ``{direction: largest survived force, N}`` (``None``: the walk
            falls without a push).
        push_tolerance_contradicted: :func:`falls_below_tolerance` of the push map.
        push_runs: Every run of the tolerance searches.
        paper_push: The paper's push run.
        push_map: Every push-map run.
        orbit_peak_torque: ``max |u*|`` on the orbit, N m.
        seconds: Wall time, s (NaN: not recorded); workers: How many ran the runs.
        failures: ``{"<eps>/<feedback>": {error class: basin runs that fell by it}}``.
        stride_steps: Steps per stride (the distances are recorded once a stride).
        modulo_yaw: Whether the distances leave out the yaw angle.
        stride_layer: Whether the runs used the design's stride-level layer.
        figures: The figures drawn from the result, ``{name: path}`` (``synth
            robustness`` draws them beside its file).
    """

    model: str
    source: str
    settings: RobustnessSettings
    lineage: dict[str, str]
    basin: dict[str, dict[str, float]]
    basin_runs: tuple[RunOutcome, ...]
    push_tolerance: dict[str, float | None]
    push_runs: tuple[RunOutcome, ...]
    paper_push: RunOutcome
    push_map: tuple[RunOutcome, ...]
    orbit_peak_torque: float
    seconds: float = 0.0
    workers: int = 1
    failures: dict[str, dict[str, int]] = field(default_factory=dict)
    stride_steps: int = 1
    modulo_yaw: bool = False
    push_tolerance_contradicted: dict[str, list[float]] = field(default_factory=dict)
    figures: dict[str, str] = field(default_factory=dict)
    stride_layer: bool = False

    @property
    def distance_metric(self) -> DistanceMetric:
        """``"modulo_yaw"`` or ``"full_state"``: what the distances measure."""
        return "modulo_yaw" if self.modulo_yaw else "full_state"

    @property
    def survival(self) -> dict[str, dict[str, float]]:
        """``{eps: {feedback: fraction of basin runs that did not fall}}``.

        Beside :attr:`basin`: a design whose rate is slower than the convergence test
        asks (``converged`` within ``strides``) shows 0 there even when it never falls.
        """
        return _per_size(self.basin_runs, lambda o: o.survived)

    def runs(self) -> dict[str, tuple[RunOutcome, ...]]:
        """Every run by group, in the order of ``robustness.json``'s ``runs``."""
        return {
            "basin": self.basin_runs,
            "push_tolerance": self.push_runs,
            "push_map": self.push_map,
            "paper_push": (self.paper_push,),
        }

    def run(self, ref: str) -> RunOutcome:
        """One run: ``GROUP:INDEX`` (``basin:12``; ``paper_push`` alone) or ``INDEX``.

        A bare ``INDEX`` counts every run in the order of :meth:`runs`, 0-based.

        Raises:
            InvalidInput: An unknown group or an index out of range (one line listing
                the valid ones).
        """
        groups = self.runs()
        sizes = ", ".join(f"{g}:0-{len(r) - 1}" for g, r in groups.items())
        group, _, index = ref.partition(":")
        if not index and group.lstrip("-").isdigit():
            flat = [run for runs in groups.values() for run in runs]
            group, index, chosen = "", group, flat
        elif group in groups:
            chosen = list(groups[group])
            index = index or ("0" if len(chosen) == 1 else "")
        else:
            raise InvalidInput(f"robustness run {ref!r}: unknown group (runs: {sizes})")
        if not index.isdigit() or int(index) >= len(chosen):
            where = f"{len(chosen)} runs" + (f" in {group}" if group else "")
            raise InvalidInput(
                f"robustness run {ref!r}: index out of range ({where}; runs: {sizes})"
            )
        return chosen[int(index)]

    def to_json(self, *, timings: bool = True) -> dict[str, Any]:
        """The object of ``robustness.json``: ``format`` and :class:`_StoredResult`'s fields.

        ``survival``, the ``paper_push`` summary, ``distance_metric`` and each run's
        ``final_distance`` are derived, written for readers. ``timings=False`` leaves out the
        wall times (to compare two measurements).
        """
        out: dict[str, Any] = {"format": ROBUSTNESS_FORMAT, **plain(_StoredResult.of(self))}
        if not timings:
            del out["seconds"]
            runs = out["runs"]
            for run in (*runs["basin"], *runs["push_tolerance"], *runs["push_map"]):
                del run["seconds"]
            del runs["paper_push"]["seconds"]
        return out

    @classmethod
    def from_json(cls, record: Any, source: str = "<robustness>") -> RobustnessResult:
        """Rebuild from :meth:`to_json`'s object (with or without timings).

        Raises:
            RobustnessFileError: One line ``<source>: <field>: <problem>``: a missing,
                unknown or mistyped field, a file of another format, or a derived
                field that disagrees with the runs.
        """
        error = RobustnessFileError
        fields = file_fields(record, source, (ROBUSTNESS_FORMAT,), error, "robustness")
        stored = read_record(_StoredResult, fields, source, error=error)
        result = stored.result(source)
        again = _StoredResult.of(result)
        for key in ("survival", "paper_push", "distance_metric"):
            if plain(getattr(again, key)) != getattr(stored, key):
                raise error(source, key, "disagrees with the runs")
        return result


def load_robustness(path: str | Path) -> RobustnessResult:
    """Read a ``robustness.json`` (:meth:`RobustnessResult.to_json`).

    Raises:
        RobustnessFileError: One line naming the file and the field at fault.
    """
    return RobustnessResult.from_json(read_json(path, RobustnessFileError), str(path))


@dataclass(frozen=True)
class _StoredRun:
    """One run as ``robustness.json`` holds it: the spec's fields, then the outcome's.

    ``max_strides`` is the spec's ``strides`` (the run's length), ``strides`` those
    completed; ``final_distance`` is the last of ``distances`` (``None``: none).
    """

    kind: str
    feedback: str
    max_strides: int
    eps: float
    mode: str
    index: int
    force: tuple[float, float, float]
    onset: float
    survived: bool
    converged: bool
    strides: int
    final_distance: float | None
    distances: tuple[float, ...]
    failure: dict[str, Any] | None
    peak_torque: float | None
    peak_friction_ratio: float | None
    min_normal_force: float | None
    min_clearance: float | None
    seconds: float | None = None

    @classmethod
    def of(cls, o: RunOutcome) -> _StoredRun:
        """The stored form of ``o``."""
        s = o.spec
        return cls(
            kind=s.kind, feedback=s.feedback, max_strides=s.strides, eps=s.eps, mode=s.mode,
            index=s.index, force=s.force, onset=s.onset, survived=o.survived,
            converged=o.converged, strides=o.strides,
            final_distance=o.distances[-1] if o.distances else None,
            distances=o.distances, failure=o.failure, seconds=finite_or_none(o.seconds),
            **o.record(),
        )  # fmt: skip

    def outcome(self, source: str, where: str) -> RunOutcome:
        """The run (inverse of :meth:`of`); a wrong ``final_distance`` is one line."""
        if self.final_distance != (self.distances[-1] if self.distances else None):
            raise RobustnessFileError(source, f"{where}.final_distance", "is not the last distance")
        spec = RunSpec(
            self.kind, self.feedback, self.max_strides, eps=self.eps, mode=self.mode,
            index=self.index, force=self.force, onset=self.onset,
        )  # fmt: skip
        return RunOutcome(
            spec=spec, survived=self.survived, converged=self.converged, strides=self.strides,
            distances=self.distances, failure=self.failure, peak_torque=self.peak_torque,
            peak_friction_ratio=self.peak_friction_ratio,
            min_normal_force=self.min_normal_force, min_clearance=self.min_clearance,
            seconds=math.nan if self.seconds is None else self.seconds,
        )  # fmt: skip


@dataclass(frozen=True)
class _StoredRuns:
    """Every run of a measurement, by search."""

    basin: tuple[_StoredRun, ...]
    push_tolerance: tuple[_StoredRun, ...]
    push_map: tuple[_StoredRun, ...]
    paper_push: _StoredRun


@dataclass(frozen=True)
class _StoredResult:
    """The layout of ``robustness.json`` (after ``format``), key by key.

    ``settings`` holds :class:`RobustnessSettings`' fields and ``workers``;
    ``survival`` and ``paper_push`` (the paper push's summary, with its peak torque
    relative to the orbit's) are derived from the runs.
    """

    model: str
    source: str
    lineage: dict[str, str]
    settings: dict[str, Any]
    basin: dict[str, dict[str, float]]
    survival: dict[str, dict[str, float]]
    basin_failures: dict[str, dict[str, int]]
    push_tolerance: dict[str, float | None]
    push_tolerance_contradicted: dict[str, list[float]]
    paper_push: dict[str, Any]
    orbit_peak_torque: float
    stride_steps: int
    modulo_yaw: bool
    runs: _StoredRuns
    seconds: float | None = None
    figures: dict[str, str] = field(default_factory=dict)
    distance_metric: DistanceMetric = "full_state"
    stride_layer: bool = False

    @classmethod
    def of(cls, r: RobustnessResult) -> _StoredResult:
        """The stored form of ``r``."""
        paper = r.paper_push
        runs = _StoredRuns(
            basin=tuple(_StoredRun.of(o) for o in r.basin_runs),
            push_tolerance=tuple(_StoredRun.of(o) for o in r.push_runs),
            push_map=tuple(_StoredRun.of(o) for o in r.push_map),
            paper_push=_StoredRun.of(paper),
        )
        summary = {
            "force": list(paper.spec.force),
            "survived": paper.survived,
            "converged": paper.converged,
            "final_distance": runs.paper_push.final_distance,
            "distances": list(paper.distances),
            "failure": paper.failure,
            "peak_torque": paper.peak_torque,
            "peak_torque_ratio": None
            if paper.peak_torque is None
            else paper.peak_torque / r.orbit_peak_torque,
            **{k: v for k, v in paper.record().items() if k != "peak_torque"},
        }
        return cls(
            model=r.model, source=r.source, lineage=r.lineage,
            settings={**asdict(r.settings), "workers": r.workers}, basin=r.basin,
            survival=r.survival, basin_failures=r.failures, push_tolerance=r.push_tolerance,
            push_tolerance_contradicted=r.push_tolerance_contradicted,
            paper_push=plain(summary), orbit_peak_torque=r.orbit_peak_torque,
            stride_steps=r.stride_steps, modulo_yaw=r.modulo_yaw, runs=runs,
            seconds=finite_or_none(r.seconds), figures=r.figures,
            distance_metric=r.distance_metric, stride_layer=r.stride_layer,
        )  # fmt: skip

    def result(self, source: str) -> RobustnessResult:
        """The measurement (inverse of :meth:`of`)."""
        error = RobustnessFileError
        settings = dict(self.settings)
        workers = read_value(settings.pop("workers", 1), int, source, "settings.workers", error)

        def outcomes(name: str, runs: tuple[_StoredRun, ...]) -> tuple[RunOutcome, ...]:
            return tuple(run.outcome(source, f"runs.{name}[{i}]") for i, run in enumerate(runs))

        return RobustnessResult(
            model=self.model, source=self.source,
            settings=read_record(RobustnessSettings, settings, source, "settings", error),
            lineage=self.lineage, basin=self.basin,
            basin_runs=outcomes("basin", self.runs.basin),
            push_tolerance=self.push_tolerance,
            push_runs=outcomes("push_tolerance", self.runs.push_tolerance),
            paper_push=self.runs.paper_push.outcome(source, "runs.paper_push"),
            push_map=outcomes("push_map", self.runs.push_map),
            orbit_peak_torque=self.orbit_peak_torque,
            seconds=math.nan if self.seconds is None else self.seconds, workers=workers,
            failures=self.basin_failures, stride_steps=self.stride_steps,
            modulo_yaw=self.modulo_yaw,
            push_tolerance_contradicted=self.push_tolerance_contradicted,
            figures=self.figures, stride_layer=self.stride_layer,
        )  # fmt: skip


Submit = Callable[[list[RunSpec]], list[RunOutcome]]


@contextlib.contextmanager
def _cluster(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A dask client: on ``scheduler``, else on a new local cluster closed on exit."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="5s")
        except (OSError, TimeoutError, ValueError) as exc:
            problem = " ".join(str(exc).split()) or type(exc).__name__
            raise InvalidInput(
                f"{scheduler}: cannot reach the dask scheduler ({problem})"
            ) from None
        with client:
            yield client
        return
    count = workers or os.cpu_count() or 1
    with LocalCluster(n_workers=count, threads_per_worker=1, processes=True,
                      dashboard_address=":0", silence_logs=logging.ERROR) as cluster:  # fmt: skip
        with Client(cluster) as client:
            yield client


def _basin_specs(settings: RobustnessSettings) -> list[RunSpec]:
    return [
        RunSpec("basin", feedback, settings.strides, eps=eps, mode=mode, index=i)
        for eps in settings.epsilons
        for feedback in settings.feedbacks
        for mode in settings.modes
        for i in range(settings.n)
    ]


def _push(direction: str, force: float, strides: int, onset: float = 0.0) -> RunSpec:
    vector = tuple(force * c for c in DIRECTIONS[direction])
    return RunSpec("push", "observer", strides, force=vector, onset=onset)  # type: ignore[arg-type]


def _tolerances(
    settings: RobustnessSettings, submit: Submit
) -> tuple[dict[str, float | None], list[RunOutcome]]:
    """Doubling then bisection per direction, the directions' runs in parallel rounds.

    ``None`` for every direction when the walk falls without any push.
    """
    runs = submit([_push("+x", 0.0, settings.push_strides)])
    if not runs[0].survived:
        return {d: None for d in DIRECTIONS}, runs
    low = {d: 0.0 for d in DIRECTIONS}  # survived
    high: dict[str, float | None] = {d: None for d in DIRECTIONS}  # fell
    trial = {d: settings.push_start for d in DIRECTIONS}
    while True:
        active = [
            d for d in DIRECTIONS
            if (high[d] is None and low[d] < settings.push_max)
            or (high[d] is not None and high[d] - low[d] > settings.push_resolution)  # type: ignore[operator]
        ]  # fmt: skip
        if not active:
            break
        outcomes = submit([_push(d, trial[d], settings.push_strides) for d in active])
        runs.extend(outcomes)
        for d, outcome in zip(active, outcomes, strict=True):
            if outcome.survived:
                low[d] = trial[d]
            else:
                high[d] = trial[d]
            upper = high[d]
            if upper is None:
                trial[d] = min(2.0 * trial[d], settings.push_max)
            else:
                trial[d] = 0.5 * (low[d] + upper)
    return dict(low), runs


def falls_below_tolerance(
    tolerance: dict[str, float | None], map_runs: Iterable[RunOutcome]
) -> dict[str, list[float]]:
    """The push-map forces below a direction's push tolerance that fell, ``{dir: [N]}``.

    Only the map's runs opening with the step count; forces sorted, directions without
    any left out.

    The doubling and bisection assume that survival is monotone in the force; a walker
    can slip at a force below the tolerance that the search never tried. Such a
    tolerance is an upper figure, and the map is the picture.
    """
    out: dict[str, list[float]] = {}
    for run in map_runs:
        if run.survived or run.spec.onset != 0.0:
            continue
        for name, unit in DIRECTIONS.items():
            force = float(np.dot(run.spec.force, unit))
            limit = tolerance.get(name)
            if force > 0.0 and limit is not None and force < limit:
                out.setdefault(name, []).append(force)
    return {name: sorted(forces) for name, forces in out.items()}


def _per_size(
    runs: Iterable[RunOutcome], outcome: Callable[[RunOutcome], bool]
) -> dict[str, dict[str, float]]:
    """``{eps: {feedback: fraction of the runs with outcome}}``."""
    groups: dict[str, dict[str, list[bool]]] = {}
    for o in runs:
        groups.setdefault(f"{o.spec.eps:g}", {}).setdefault(o.spec.feedback, []).append(outcome(o))
    return {k: {f: float(np.mean(v)) for f, v in fb.items()} for k, fb in groups.items()}


def _fractions(runs: Sequence[RunOutcome]) -> tuple[dict[str, dict[str, float]], dict]:
    failures: dict[str, dict[str, int]] = {}
    for o in runs:
        if o.failure is not None:
            errors = failures.setdefault(f"{o.spec.eps:g}/{o.spec.feedback}", {})
            errors[o.failure["error"]] = errors.get(o.failure["error"], 0) + 1
    return _per_size(runs, lambda o: o.converged), failures


def measure_robustness(
    model: GeneratedModel,
    settings: RobustnessSettings = RobustnessSettings(),
    *,
    design: str | Path | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> RobustnessResult:
    """Measure the basin, push tolerance, paper push and push map (module docstring).

    Args:
        model: The model; its stored orbit and design (or ``design``) are used.
        settings: What to measure.
        design: A design file instead of the package's ``design.json``.
        scheduler: Address of a running dask scheduler; ``None`` starts a
            ``LocalCluster`` of ``workers`` processes (default: the machine's cores).
        workers: Worker processes of the local cluster.
        progress: Called with a progress line now and then.

    Raises:
        InvalidInput: The scheduler cannot be reached (one line naming it).
        DesignFileError, OrbitFileError: Stale or malformed stored files.
    """
    start = time.perf_counter()
    report = progress or (lambda _line: None)
    files = LoopFiles.of(model, design)
    ctx = _settings_context(files, settings)
    with _cluster(scheduler, workers) as client:
        n_workers = len(client.scheduler_info()["workers"])
        done = [0]
        total = [0]

        def submit(specs: list[RunSpec]) -> list[RunOutcome]:
            futures = [client.submit(execute, files, settings, s, pure=False) for s in specs]
            index = {f.key: i for i, f in enumerate(futures)}
            out: list[RunOutcome | None] = [None] * len(specs)
            from distributed import as_completed

            total[0] += len(specs)
            for future in as_completed(futures):
                out[index[future.key]] = future.result()
                done[0] += 1
                if done[0] % 10 == 0 or done[0] == total[0]:
                    report(f"  runs {done[0]}/{total[0]}, {time.perf_counter() - start:.0f} s")
            return [o for o in out if o is not None]

        report(f"robustness of {model.name}: {ctx.source}; {n_workers} worker(s)")
        basin_runs = submit(_basin_specs(settings))
        basin, failures = _fractions(basin_runs)
        report(f"  basin: {basin}")
        paper_run = RunSpec("push", "observer", settings.push_strides, force=PAPER_FORCE)
        paper = submit([paper_run])[0]
        map_specs = [
            _push(d, f, settings.push_map_strides, onset)
            for d in DIRECTIONS for f in settings.push_map_forces
            for onset in settings.push_map_onsets
        ]  # fmt: skip
        push_map = submit(map_specs)
        tolerance, push_runs = _tolerances(settings, submit)
        report(f"  push tolerance: {tolerance}")
    return RobustnessResult(
        model=model.name,
        source=ctx.source,
        settings=settings,
        lineage=ctx.lineage,
        basin=basin,
        basin_runs=tuple(basin_runs),
        push_tolerance=tolerance,
        push_runs=tuple(push_runs),
        paper_push=paper,
        push_map=tuple(push_map),
        orbit_peak_torque=ctx.orbit.peak_torque,
        seconds=time.perf_counter() - start,
        workers=n_workers,
        failures=failures,
        stride_steps=ctx.stride_steps,
        modulo_yaw=ctx.modulo_yaw,
        push_tolerance_contradicted=falls_below_tolerance(tolerance, push_map),
        stride_layer=ctx.update is not None,
    )


def _settings_context(files: LoopFiles, settings: RobustnessSettings) -> LoopContext:
    """:func:`loop_context` with the settings' observer, yaw and output-gain choices."""
    return loop_context(
        files, settings.observer_bandwidth, settings.modulo_yaw, settings.settling_time,
        settings.stride_layer,
    )  # fmt: skip


def with_changes(settings: RobustnessSettings, **changes: Any) -> RobustnessSettings:
    """``settings`` with the non-``None`` ``changes`` (validated)."""
    return replace(settings, **{k: v for k, v in changes.items() if v is not None})
