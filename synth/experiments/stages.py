"""The pipeline's stages, one definition for the ``synth`` commands and ``synth run``.

Each ``ensure_*`` stage returns ``(value, cached)``: ``cached`` when a stored file that
is up to date was used instead of computing the value again. A stage reads a model's
files through their path helpers (:func:`~synth.gaits.gait.gait_path`,
:func:`~synth.gaits.orbit.orbit_path`, :func:`~synth.design.results.design_path`,
:func:`~synth.experiments.robustness.robustness_path`: the file synth wrote, else the
one the package ships) and writes them into the model's data folder (the package itself
in a source tree, the user data folder for an installed package;
:mod:`modelgen.locations`), so an installed package is never written.

- :func:`ensure_gait`: the stored gait if it was optimized for this build with these
  options, else IPOPT's (:func:`synth.gaits.optimization.optimize_gait`), saved;
- :func:`ensure_orbit`: the stored exact closed-loop orbit of that gait, else Newton's
  (:func:`synth.gaits.closed_loop.closed_loop_orbit`), saved;
- :func:`ensure_design`: the stored design, or the syntheses (:func:`new_design`) with
  the model's settings (:func:`design_options`), saved;
- :func:`ensure_modulo_yaw_observer`: the stored observer without the IMU yaw angles of
  one measurement set, or its synthesis on the stored controller, saved as its own part;
- :func:`store_robustness`: the robustness measurement now, saved with its figures.

:class:`Stages` times the stages of a command and reports one progress line each.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from modelgen.runtime import GeneratedModel
from synth.errors import InvalidInput

if TYPE_CHECKING:
    from synth.design.options import ControllerOptions, EventOptions, ObserverOptions
    from synth.design.results import DesignResult, SynthesisResult
    from synth.experiments.robustness import RobustnessResult, RobustnessSettings
    from synth.gaits.gait import Gait
    from synth.gaits.options import GaitOptions
    from synth.gaits.orbit import ClosedLoopOrbit

__all__ = [
    "Progress",
    "Stages",
    "StoredRobustness",
    "design_options",
    "ensure_design",
    "ensure_modulo_yaw_observer",
    "ensure_gait",
    "ensure_orbit",
    "new_design",
    "progress_line",
    "store_robustness",
]

#: A receiver of progress lines (e.g. printing to stderr).
Progress = Callable[[str], None]
T = TypeVar("T")


def progress_line(name: str, seconds: float, cached: bool = False) -> str:
    """One progress line: the stage, its wall time in s, and whether it was cached."""
    return f"  {name:<12s} {seconds:8.2f} s" + ("  (cached)" if cached else "")


class Stages:
    """Times the stages of a command and reports one progress line per stage.

    Attributes:
        progress: Receiver of the lines (``None``: silent).
        record: ``{stage: {"seconds": s, "cached": bool}}``, in the order run.
    """

    def __init__(self, progress: Progress | None = None) -> None:
        self.progress = progress
        self.record: dict[str, dict[str, Any]] = {}
        self._start = time.perf_counter()

    def run(self, name: str, work: Callable[[], tuple[T, bool]]) -> T:
        """Run a stage that returns ``(value, cached)``; return the value."""
        t0 = time.perf_counter()
        value, cached = work()
        self.add(name, time.perf_counter() - t0, cached)
        return value

    def timed(self, name: str, work: Callable[[], T]) -> T:
        """Run a stage that computes its value every time; return it."""
        return self.run(name, lambda: (work(), False))

    def add(self, name: str, seconds: float, cached: bool = False) -> None:
        """Record (and report) a stage timed by the caller."""
        self.record[name] = {"seconds": seconds, "cached": cached}
        if self.progress is not None:
            self.progress(progress_line(name, seconds, cached))

    def cached(self, name: str) -> bool:
        """Whether the stage ``name`` used a stored value."""
        return bool(self.record[name]["cached"])

    @property
    def seconds(self) -> dict[str, float]:
        """``{stage: wall time, s}``."""
        return {name: entry["seconds"] for name, entry in self.record.items()}

    @property
    def total(self) -> float:
        """Wall time since the stages began, s."""
        return time.perf_counter() - self._start


# ---------------------------------------------------------------------- gait and orbit
def ensure_gait(
    model: GeneratedModel, options: GaitOptions, *, force: bool = False, print_every: int = 10
) -> tuple[Gait, bool]:
    """The stored gait if it was optimized for this build with ``options``, else a new one.

    Args:
        model: The generated model.
        options: The gait options (:func:`synth.gaits.options.options_for`).
        force: Optimize even if the stored gait is up to date.
        print_every: IPOPT's progress interval, iterations.

    Raises:
        SynthError: IPOPT did not converge (one line naming the binding option).
    """
    from synth.gaits.gait import gait_path, stored_gait
    from synth.gaits.optimization import optimize_gait

    gait = None if force else stored_gait(model, options)
    if gait is not None:
        return gait, True
    gait = optimize_gait(model, options, print_every=print_every)
    gait.save(gait_path(model, write=True))
    return gait, False


def ensure_orbit(
    model: GeneratedModel, gait: Gait, *, degree: int | None = None, force: bool = False
) -> tuple[ClosedLoopOrbit, bool]:
    """The stored closed-loop orbit if it is up to date with the stored gait, else a new one.

    Args:
        model: The generated model.
        gait: The gait the orbit follows.
        degree: Degree of ``q*(tau)``; given, the orbit is recomputed at that degree
            (default :data:`synth.gaits.orbit.DEFAULT_DEGREE`).
        force: Recompute even if the stored orbit is up to date.
    """
    from synth.gaits.closed_loop import FRICTION, closed_loop_orbit
    from synth.gaits.orbit import DEFAULT_DEGREE, orbit_path, save_orbit, stored_orbit

    orbit = None if force or degree is not None else stored_orbit(model)
    if orbit is not None:
        return orbit, True
    degree = DEFAULT_DEGREE if degree is None else degree
    orbit = closed_loop_orbit(model, gait, degree=degree, mu=FRICTION)
    save_orbit(orbit, orbit_path(model, write=True))
    return orbit, False


# ---------------------------------------------------------------------- design
def design_options(
    model: GeneratedModel,
    spec: str | Path | None = None,
    path: str | Path | None = None,
    *,
    modulo_yaw: bool | None = None,
    yaw_measurements: bool | None = None,
) -> tuple[ControllerOptions, ObserverOptions]:
    """The model's design settings (:func:`synth.design.settings.settings_for`), with choices.

    ``modulo_yaw`` and ``yaw_measurements`` replace the settings' values when given; by
    default (``None``) the settings decide, for ``synth design`` and ``synth run
    --redesign`` alike.
    """
    from synth.design.settings import settings_for

    controller, observer = settings_for(model, path, spec)
    if modulo_yaw is not None:
        controller = replace(controller, modulo_yaw=modulo_yaw)
    if yaw_measurements is not None:
        observer = replace(observer, yaw_measurements=yaw_measurements)
    return controller, observer


def new_design(
    model: GeneratedModel,
    orbit: ClosedLoopOrbit,
    controller: ControllerOptions | None,
    observer: ObserverOptions | None,
    *,
    event: EventOptions | None = None,
    progress: Progress | None = None,
) -> tuple[DesignResult, dict[str, float]]:
    """The syntheses of :func:`synth.design.run.design`, saved as the model's design.

    A part given ``None`` is not synthesized: the stored one stays if it was made for
    ``orbit``, and an observer designed alone is tested in the stored controller's loop.
    The stride-level layer (``event``) rides on the controller: it is designed on the
    new or kept controller, and a kept layer stays only with a kept controller. The
    observers designed without the IMU yaw angles stay if they were made for the
    controller written.

    Returns:
        ``(result, seconds)`` of :func:`synth.design.run.design`, the result as written.
    """
    from synth.design.results import (
        DesignResult,
        controller_from_result,
        design_path,
        load_result,
        save_result,
    )
    from synth.design.run import design

    kept = _kept_parts(design_path(model), orbit, controller is None, observer is None)
    loop = controller_from_result(kept["controller"], orbit) if "controller" in kept else None
    result, seconds = design(
        model, orbit, controller, observer, progress=progress, loop=loop, event_options=event
    )
    if kept:  # a part not run this time stays as stored, with the options it was made by
        layer = result.event
        if layer is None and controller is None:
            layer = _kept_event(design_path(model), orbit)
        stored_options = load_result(design_path(model)).options
        options = {
            k: v if v is not None or k not in kept else stored_options.get(k)
            for k, v in result.options.items()
        }
        result = DesignResult(
            result.controller or kept.get("controller"),
            result.observer or kept.get("observer"),
            options,
            layer,
        )
    parts = _kept_modulo_yaw_observers(design_path(model), orbit, result)
    result = replace(result, modulo_yaw_observers=parts)
    save_result(result, design_path(model, write=True))
    return result, seconds


def _kept_modulo_yaw_observers(
    path: Path, orbit: ClosedLoopOrbit, result: DesignResult
) -> dict[str, SynthesisResult]:
    """The stored observers without yaw angles still valid for ``result``'s controller."""
    from synth.design.results import (
        DesignFileError,
        controller_from_result,
        load_result,
        modulo_yaw_observer_from_result,
    )

    if not path.is_file():
        return {}
    try:
        stored = load_result(path).modulo_yaw_observers
    except DesignFileError:
        return {}
    part = result.controller
    controller = orbit.controller if part is None else controller_from_result(part, orbit)
    kept = {}
    for name, observer in stored.items():
        try:
            modulo_yaw_observer_from_result(observer, orbit, controller)
        except DesignFileError:
            continue  # made for another controller or orbit: designed again when asked for
        kept[name] = observer
    return kept


def _kept_event(path: Path, orbit: ClosedLoopOrbit) -> dict[str, Any] | None:
    """The stored layer's record, if it is still valid for ``orbit`` and its controller."""
    from synth.design.results import DesignFileError, stored_event

    try:
        layer = stored_event(orbit, path)
    except DesignFileError:
        return None
    return None if layer is None else layer.to_json()


def _kept_parts(
    path: Path, orbit: ClosedLoopOrbit, keep_controller: bool, keep_observer: bool
) -> dict[str, SynthesisResult]:
    """The stored parts a partial design keeps: those still valid for ``orbit``."""
    from synth.design.results import DesignFileError, load_result, orbit_hash

    if not path.is_file() or not (keep_controller or keep_observer):
        return {}
    try:
        stored = load_result(path)
    except DesignFileError:
        return {}
    parts = {"controller": stored.controller if keep_controller else None,
             "observer": stored.observer if keep_observer else None}  # fmt: skip
    valid = orbit_hash(orbit)
    return {k: v for k, v in parts.items() if v is not None and v.orbit_hash == valid}


def ensure_design(
    model: GeneratedModel,
    orbit: ClosedLoopOrbit,
    spec: str | Path | None = None,
    *,
    force: bool = False,
    modulo_yaw: bool | None = None,
    yaw_measurements: bool | None = None,
    progress: Progress | None = None,
) -> tuple[DesignResult | None, bool]:
    """The stored design (``None`` without one), or with ``force`` both syntheses.

    The syntheses use :func:`design_options` (the model's settings, ``modulo_yaw`` and
    ``yaw_measurements`` when given) and the settings' stride-level layer
    (:func:`synth.design.settings.event_settings_for`), and are saved (:func:`new_design`).

    Raises:
        DesignFileError: The stored design is malformed.
    """
    from synth.design.results import design_path, load_result

    if not force:
        path = design_path(model)
        return (load_result(path), True) if path.is_file() else (None, False)
    from synth.design.settings import event_settings_for

    controller, observer = design_options(
        model, spec, modulo_yaw=modulo_yaw, yaw_measurements=yaw_measurements
    )
    event = event_settings_for(model, spec=spec)
    return new_design(model, orbit, controller, observer, event=event, progress=progress)[0], False


def ensure_modulo_yaw_observer(
    model: GeneratedModel,
    orbit: ClosedLoopOrbit,
    name: str,
    spec: str | Path | None = None,
    *,
    path: str | Path | None = None,
    force: bool = False,
    progress: Progress | None = None,
) -> tuple[SynthesisResult, bool]:
    """The stored observer without the IMU yaw angles of the set ``name``, or a new one.

    The observer feeds the stored design's controller (xi0 without a design file): the
    BMI runs on A22 without its yaw row and column (Remark 9), with the settings'
    observer options, no yaw angles and the set's gyro choice
    (:data:`~synth.design.options.MODULO_YAW_SETS`); its nonlinear test walks that
    controller's loop. A stored part is up to date when it was made for this model
    build, orbit and controller. A new one is saved as the design's part ``name``; the
    file's other parts are written back as they were read.

    Args:
        model: The generated model.
        orbit: The orbit.
        name: A key of ``MODULO_YAW_SETS``.
        spec: The robot spec of a user model (its design settings).
        path: Settings file (as ``synth design --options``).
        force: Synthesize even if the stored part is up to date.
        progress: Receiver of the synthesis' lines.

    Raises:
        InvalidInput: ``name`` is not a measurement set, or the model has no yaw.
        DesignFileError: The stored design is malformed.
    """
    from synth.design.event import controller_hash
    from synth.design.options import MODULO_YAW_SETS
    from synth.design.results import (
        DesignFileError,
        DesignResult,
        controller_from_result,
        design_path,
        load_result,
        modulo_yaw_observer_from_result,
        save_result,
    )
    from synth.design.run import design
    from synth.errors import InvalidInput

    if name not in MODULO_YAW_SETS:
        raise InvalidInput(
            f"{model.name}: unknown measurement set {name!r} (have {', '.join(MODULO_YAW_SETS)})"
        )
    file = design_path(model)
    stored = load_result(file) if file.is_file() else DesignResult(None, None)
    controller = (
        orbit.controller
        if stored.controller is None
        else controller_from_result(stored.controller, orbit)
    )
    part = stored.modulo_yaw_observers.get(name)
    if part is not None and not force:
        try:
            modulo_yaw_observer_from_result(part, orbit, controller, str(file))
            return part, True
        except DesignFileError:
            pass  # stale: designed again below
    observer = design_options(model, spec, path, yaw_measurements=False)[1]
    observer = replace(observer, yaw_rate=MODULO_YAW_SETS[name], target_radius=None)
    result, _ = design(model, orbit, None, observer, progress=progress, loop=controller)
    assert result.observer is not None  # an observer was asked for
    notes = {**result.observer.notes, "controller_hash": controller_hash(controller)}
    notes["measurement_set"] = name
    notes["options"] = result.options["observer"]
    part = replace(result.observer, notes=notes)
    parts = {**stored.modulo_yaw_observers, name: part}
    save_result(replace(stored, modulo_yaw_observers=parts), design_path(model, write=True))
    return part, False


# ---------------------------------------------------------------------- robustness
@dataclass(frozen=True, eq=False)
class StoredRobustness:
    """A robustness measurement as written by :func:`store_robustness`.

    Attributes:
        result: The measurement.
        record: What the file holds: ``result.to_json()`` and the figures' paths.
        path: The file written.
        figures: ``{"push_map": path, "convergence": path}`` written beside it, and
            ``"stride_layer": path`` with ``continuous``.
        continuous: The same measurement without the stride-level layer (written to
            ``robustness_continuous.json``), or ``None`` when it was not asked for.
    """

    result: RobustnessResult
    record: dict[str, Any]
    path: Path
    figures: dict[str, Path]
    continuous: RobustnessResult | None = None


def store_robustness(
    model: GeneratedModel,
    settings: RobustnessSettings,
    *,
    design: str | Path | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
    compare_continuous: bool = False,
) -> tuple[StoredRobustness, bool]:
    """Measure robustness now, and save it with its figures into the model's data folder.

    Arguments as :func:`synth.experiments.robustness.measure_robustness`; never cached.
    ``compare_continuous`` (with ``settings.stride_layer``) measures the same loop again
    without the stride-level layer, writes it to ``robustness_continuous.json`` and draws
    :func:`~synth.experiments.figures.stride_layer_robustness`
    (``robustness_stride_layer.png``).

    Raises:
        InvalidInput: ``compare_continuous`` without the layer in ``settings`` or in the
            design.
    """
    from synth.experiments.figures import robustness_figures, stride_layer_robustness
    from synth.experiments.robustness import measure_robustness, robustness_path, with_changes
    from synth.persistence import write_json

    if compare_continuous:  # refused before any run is spent on it
        if not settings.stride_layer:
            raise InvalidInput("--compare-continuous: the runs are continuous already")
        from synth.design.results import design_path, load_result

        file = Path(design) if design is not None else design_path(model)
        if not file.is_file() or load_result(file).event is None:
            raise InvalidInput(
                f"{model.name}: --compare-continuous: the design has no stride layer"
            )

    def measure(s: RobustnessSettings) -> RobustnessResult:
        return measure_robustness(
            model, s, design=design, scheduler=scheduler, workers=workers, progress=progress
        )

    result = measure(settings)
    continuous = measure(with_changes(settings, stride_layer=False)) if compare_continuous else None
    path = robustness_path(model, write=True)
    figures = robustness_figures(result, path.parent)
    if continuous is not None:
        figures["stride_layer"] = stride_layer_robustness(
            result, continuous, path.parent / "robustness_stride_layer.png"
        )
        write_json(robustness_path(model, write=True, continuous=True), continuous.to_json())
    record = {**result.to_json(), "figures": {k: str(p.absolute()) for k, p in figures.items()}}
    write_json(path, record)
    return StoredRobustness(result, record, path, figures, continuous), False
