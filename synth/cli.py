"""The ``synth`` command: gaits, exact orbits, designs and robustness of any robot model.

Usage::

    synth gait   MODEL|SPEC [--speed V] [--options FILE] [--intervals N] [--out DIR]
                 [--force] [--json]
    synth orbit  MODEL|SPEC [--degree N] [--out DIR] [--force] [--json]
    synth design MODEL|SPEC [--options FILE] [--[no-]modulo-yaw] [--[no-]yaw-measurements]
                 [--no-controller] [--no-observer] [--no-stride-layer] [--out DIR]
                 [--json]
    synth design MODEL|SPEC --observer-without-yaw {no_yaw,no_yaw_gyro} [--options FILE]
                 [--out DIR] [--json]
    synth robustness MODEL|SPEC [--design FILE] [--eps E ...] [--n N] [--seed S]
                 [--strides N] [--mu MU] [--settling-time S] [--no-stride-layer]
                 [--compare-continuous] [--workers W] [--scheduler ADDRESS] [--out DIR]
                 [--json]
    synth run    MODEL|SPEC [--out DIR] [--steps N] [--mu MU] [--redesign]
                 [--[no-]modulo-yaw] [--[no-]yaw-measurements] [--no-figures]
                 [--robustness [--scheduler ADDRESS]] [--json]
    synth animate MODEL|SPEC [-o FILE] [--steps N] [--mu MU] [--fps F] [--no-cone]
                 [--contact] [--out DIR] [--json]
                 [--experiment NAME [--results DIR]
                  | --robustness-run RUN [--robustness-file FILE]
                  | [--velocity-error E] [--push FX,FY,FZ [--step K] [--onset F]
                    [--duration F]] [--no-stride-layer]]

``MODEL`` is a built-in name (``compass``, ``fivelink``, ``biped3d``: the installed
package ``generated.<name>``); ``SPEC`` is the path of a robot TOML, built with
:func:`modelgen.build.build` into ``--out DIR`` (default ``./build``, as ``modelgen
build``: ``robots/walker.toml`` becomes the package ``build/walker/``), cached by content
hash, and loaded by path with :class:`modelgen.runtime.GeneratedModel`. With ``--out
DIR`` a built-in model is built into ``DIR`` too, leaving the installed package alone.

The commands are the stages of :mod:`synth.experiments.stages` (``synth run`` runs
them all, :mod:`synth.experiments.pipeline`). Each stage's file records what it was
derived from: the gait its model's hash and options, the orbit the gait's fingerprint,
the design the orbit's hash. A stage whose file is up to date is not recomputed
(``--force`` recomputes it); a consumer refuses a stale file with one line naming the
command that refreshes it. Options are looked up in one order for models and specs
(:func:`synth.gaits.options.options_for`, :func:`synth.design.settings.settings_for`);
``--modulo-yaw`` and ``--yaw-measurements`` replace the design settings' values only
when given. The files go where :mod:`modelgen.locations` says: beside the model's
sources in a source tree, into the user data folder for an installed package.

``synth animate`` writes one self-contained HTML page (:mod:`synth.experiments.animation`)
of a walk of the stored design: an experiment of ``synth run`` (default
``velocity_error``), a fresh walk from a perturbation, or a run of the stored robustness
measurement, falls included (:mod:`synth.experiments.replays`).

Progress lines (one per stage, with seconds) go to stderr; ``--json`` prints one JSON
object on stdout. Bad input (unknown model, malformed spec or options, a gait that does
not converge, a guard never reached, a folder that cannot be written, ...) prints one
line ``synth: error: ...`` on stderr and exits with code 2; outputs are written
atomically and only after success, and folders a failing command created are removed,
so nothing is half-written. Subcommands are rows of :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import shutil
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from modelgen.errors import HzdsynthError

if TYPE_CHECKING:  # the stage layer loads with the first command that runs
    from synth.experiments.stages import Stages

__all__ = ["COMMANDS", "EXIT_USAGE", "Command", "CliError", "Target", "main", "resolve_target"]

#: Exit code of every bad-input error (as ``modelgen``).
EXIT_USAGE = 2


class CliError(HzdsynthError):
    """A command-line input is at fault (one line naming it)."""


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _stages() -> Stages:
    """The stages of a command, one progress line each on stderr."""
    from synth.experiments.stages import Stages

    return Stages(_stderr)


# ---------------------------------------------------------------------- models
@dataclass(frozen=True)
class Target:
    """The model a command works on.

    Attributes:
        model: The loaded ``GeneratedModel``.
        spec: The spec path for a user robot, ``None`` for a built-in name.
        cached: Whether the build was reused (content hash unchanged).
        created: The folders this call created, deepest first (the package, then
            ``--out`` folders that did not exist): a failing command removes them again,
            so nothing is left behind.
    """

    model: Any
    spec: Path | None
    cached: bool
    created: tuple[Path, ...] = ()


def resolve_target(target: str, out: Path | None) -> Target:
    """Load a built-in model by name, or build a spec TOML (cached) and load it by path.

    Without ``out``, a spec is built into ``build/<name>/`` under the current folder
    (:func:`modelgen.build.output_dir_for`, the convention of ``modelgen build`` too).

    Raises:
        CliError: Neither a built-in name nor an existing ``.toml`` file.
        modelgen.errors.SpecError: The spec is malformed (one line naming file and field).
        modelgen.errors.OutputError: The output folder is a file or not writable.
    """
    from modelgen.build import build, builtin_models, output_dir_for, resolve_spec
    from modelgen.runtime import GeneratedModel

    names = builtin_models()
    if target in names and out is None:
        module = importlib.import_module(f"generated.{target}")
        return Target(module.model, None, True)
    path = Path(target)
    if target not in names:
        if path.suffix != ".toml" and not path.exists():
            raise CliError(
                f"{target}: unknown model (built-in: {', '.join(names)}; or a .toml spec path)"
            )
        if not path.is_file():
            raise CliError(f"{path.absolute()}: spec file does not exist")
    out_dir = output_dir_for(target, out).absolute()
    package = out_dir / resolve_spec(target).name
    new = [d for d in (package, *package.parents) if not d.exists()]
    from synth.experiments.stages import progress_line

    def progress(stage: str, seconds: float) -> None:
        _stderr(progress_line(f"build:{stage}", seconds))

    result = build(target, out_dir, progress=progress)
    spec = None if target in names else path
    return Target(GeneratedModel(result.package_dir), spec, result.cached, tuple(new))


def _resolve(args: argparse.Namespace, out: Path | None) -> tuple[Target, bool]:
    """:func:`resolve_target` of the command's model, its data folder checked writable.

    ``out`` is the build folder (``_out(args)``; ``synth run``'s ``--out`` is its results
    folder instead). A package this call creates is removed again if the command fails
    (``args.created``). Returns ``(target, cached)`` for :meth:`Stages.run`.
    """
    from modelgen.build import check_output_dir
    from modelgen.locations import data_dir

    target = resolve_target(args.model, out)
    args.created.extend(target.created)
    check_output_dir(data_dir(target.model.package_dir))
    return target, target.cached


def _actuated_with(args: argparse.Namespace, stages: Stages, needs: str, what: str) -> Target:
    """The command's target, refused without actuators or without the file it ``needs``.

    ``needs`` is ``"gait"`` or ``"orbit"``: the stage whose file must exist first (the
    line names the command that makes it); ``what`` says what the command would do.
    """
    from synth.gaits.gait import gait_path
    from synth.gaits.orbit import orbit_path

    target = stages.run("model", lambda: _resolve(args, _out(args)))
    model = target.model
    if model.n_u == 0:
        raise CliError(f"{model.name}: has no actuators: {what}")
    path = gait_path(model) if needs == "gait" else orbit_path(model)
    if not path.is_file():
        raise CliError(f"{path}: no {needs} yet (run {_refresh(args, needs)} first)")
    return target


def _refresh(args: argparse.Namespace, command: str) -> str:
    """The command line that (re)computes what ``command`` writes for this model."""
    out = f" --out {args.out}" if args.out else ""
    return f"synth {command} {args.model}{out}"


def _out(args: argparse.Namespace) -> Path | None:
    return Path(args.out) if args.out else None


def _emit(args: argparse.Namespace, summary: dict[str, Any], lines: list[str]) -> None:
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print("\n".join(lines))


# ---------------------------------------------------------------------- gait
def _positive(kind: type) -> Callable[[str], Any]:
    """An argparse type: a finite number > 0 of ``kind`` (int or float)."""

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not math.isfinite(value) or value <= 0:
            raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
        return value

    return parse


def _configure_gait(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="built-in model name or path to a robot .toml")
    p.add_argument(
        "--speed", type=_positive(float), help="average speed, m/s (default: the options)"
    )
    p.add_argument("--options", help="gait-options TOML (default: <spec>.gait.toml / built-in)")
    p.add_argument(
        "--intervals", type=_positive(int), help="Hermite-Simpson intervals (default: options)"
    )
    p.add_argument("--out", help="folder receiving <name>/ (default: ./build for a spec)")
    p.add_argument(
        "--force", action="store_true", help="re-optimize even if the stored gait is up to date"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _cmd_gait(args: argparse.Namespace) -> int:
    from synth.experiments.stages import ensure_gait
    from synth.gaits.gait import gait_path
    from synth.gaits.options import options_for

    stages = _stages()
    target = stages.run("model", lambda: _resolve(args, _out(args)))
    model = target.model
    options = stages.timed("options", lambda: options_for(model, args.options, target.spec))
    options = options.replace(speed=args.speed, n_intervals=args.intervals)
    gait = stages.run("gait", lambda: ensure_gait(model, options, force=args.force, print_every=50))
    cached = stages.cached("gait")
    path = gait_path(model)
    v = gait.verification
    summary = {
        "command": "gait",
        "model": model.name,
        "cached": cached,
        "speed": gait.speed,
        "step_time": gait.step_time,
        "step_length": gait.step_length,
        "cmt": gait.cmt,
        "ipopt_status": gait.solver["status"],
        "iterations": gait.solver["iterations"],
        "constraint_violation": gait.solver["constraint_violation"],
        "open_loop_periodicity_error": v.get("periodicity_error"),
        "options": options.source,
        "file": str(path.absolute()),
        "seconds": {**stages.seconds, "total": stages.total},
    }
    _emit(
        args,
        summary,
        [
            f"{model.name}: gait "
            + ("up to date (cached; --force re-optimizes)" if cached else "written")
            + f" at {path}",
            f"  speed {gait.speed:.4f} m/s, step time {gait.step_time:.4f} s, "
            f"step length {gait.step_length:.4f} m, CMT {gait.cmt:.4f}",
            f"  IPOPT {gait.solver['status']}: {gait.solver['iterations']} iterations, "
            f"{gait.solver['seconds']:.1f} s",
        ],
    )
    return 0


# ---------------------------------------------------------------------- orbit
def _configure_orbit(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="built-in model name or path to a robot .toml")
    p.add_argument(
        "--degree",
        type=int,
        help="degree of q*(tau) (default 60; given: the orbit is recomputed)",
    )
    p.add_argument("--out", help="folder holding <name>/ (default: ./build for a spec)")
    p.add_argument(
        "--force", action="store_true", help="recompute even if the stored orbit is up to date"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _a11(orbit: Any) -> Any:
    from synth.analysis.linearization import OrbitLinearization

    return OrbitLinearization.from_orbit(orbit).state_jacobian(estimate_error=True)


def _cmd_orbit(args: argparse.Namespace) -> int:
    from synth.experiments.stages import ensure_orbit
    from synth.gaits.gait import load_gait
    from synth.gaits.orbit import orbit_path

    if args.degree is not None and args.degree < 4:
        raise CliError(f"--degree: must be >= 4, got {args.degree}")
    stages = _stages()
    model = _actuated_with(args, stages, "gait", "no virtual-constraint orbit").model
    gait = stages.timed("gait", lambda: load_gait(model))
    orbit = stages.run(
        "orbit", lambda: ensure_orbit(model, gait, degree=args.degree, force=args.force)
    )
    cached = stages.cached("orbit")
    path = orbit_path(model)
    jac = stages.timed("A11", lambda: _a11(orbit))
    eig = [[float(z.real), float(z.imag)] for z in jac.eigenvalues]
    summary = {
        "command": "orbit",
        "model": model.name,
        "cached": cached,
        "step_time": orbit.step_time,
        "periodicity_error": orbit.periodicity_error,
        "invariance_error": orbit.invariance_error,
        "decoupling_rcond": orbit.decoupling_rcond,
        "A11_eigenvalues": eig,
        "A11_spectral_radius": jac.spectral_radius,
        "A11_error_estimate": jac.error_estimate,
        "file": str(path.absolute()),
        "seconds": {**stages.seconds, "total": stages.total},
    }
    spectrum = ", ".join(f"{z:.6g}" for z in jac.eigenvalues)
    _emit(
        args,
        summary,
        [
            f"{model.name}: orbit "
            + ("up to date (cached; --force recomputes)" if cached else "written")
            + f" at {path}",
            f"  step time {orbit.step_time:.6f} s, periodicity error "
            f"{orbit.periodicity_error:.2e}, invariance error {orbit.invariance_error:.2e}",
            f"  A11 spectral radius {jac.spectral_radius:.6g}; eigenvalues {spectrum}",
        ],
    )
    return 0


# ---------------------------------------------------------------------- design
def _configure_design(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="built-in model name or path to a robot .toml")
    p.add_argument("--options", help="design settings TOML (default: built-in / defaults)")
    _yaw_choices(
        p,
        modulo_yaw="controller: H's yaw column held at zero, BMI on A11 without yaw (Remark 9)",
        yaw_measurements="observer: the IMU yaw angles (without: roll and pitch, BMI on A22 "
        "without yaw)",
    )
    p.add_argument("--no-controller", action="store_true", help="skip the controller BMI")
    p.add_argument("--no-observer", action="store_true", help="skip the observer BMI")
    p.add_argument(
        "--no-stride-layer",
        action="store_true",
        help="skip the stride-level layer (event-based updates) the settings ask for",
    )
    p.add_argument(
        "--observer-without-yaw",
        choices=("no_yaw", "no_yaw_gyro"),
        help="design only the observer without the IMU yaw angles (Remark 9) for the stored "
        "controller, on roll and pitch (no_yaw) or plus each body's gyro z (no_yaw_gyro); "
        "stored as its own part, the other parts kept",
    )
    p.add_argument("--out", help="folder holding <name>/ (default: ./build for a spec)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _yaw_choices(p: argparse.ArgumentParser, modulo_yaw: str, yaw_measurements: str) -> None:
    """``--[no-]modulo-yaw`` and ``--[no-]yaw-measurements``: unset, the design settings'."""
    for flag, text in (("--modulo-yaw", modulo_yaw), ("--yaw-measurements", yaw_measurements)):
        p.add_argument(
            flag, action=argparse.BooleanOptionalAction, help=f"{text} (default: the settings)"
        )


def _cmd_design(args: argparse.Namespace) -> int:
    # cvxpy and the BMI engine load only for this command
    from synth.design.event import EventDesign
    from synth.design.results import design_path
    from synth.design.settings import event_settings_for
    from synth.experiments.stages import design_options, new_design
    from synth.gaits.orbit import load_orbit

    if args.observer_without_yaw is not None:
        return _design_observer_without_yaw(args)
    if args.no_controller and args.no_observer and args.no_stride_layer:
        raise CliError("--no-controller, --no-observer and --no-stride-layer: nothing to design")
    stages = _stages()
    target = _actuated_with(args, stages, "orbit", "nothing to design")
    model = target.model
    orbit = stages.timed("orbit", lambda: load_orbit(model))
    ctl_options, obs_options = design_options(
        model, target.spec, args.options, modulo_yaw=args.modulo_yaw,
        yaw_measurements=args.yaw_measurements,
    )  # fmt: skip
    controller = None if args.no_controller else ctl_options
    observer = None if args.no_observer else obs_options
    event = None if args.no_stride_layer else event_settings_for(model, args.options, target.spec)
    if controller is None and observer is None and event is None:
        raise CliError(
            f"--no-controller and --no-observer: nothing to design ({model.name}'s design "
            "settings have no [event] table for a stride-level layer)"
        )
    result, seconds = stages.timed(
        "design",
        lambda: new_design(model, orbit, controller, observer, event=event, progress=_stderr),
    )
    path = design_path(model)
    layer = None if result.event is None else EventDesign.from_json(model, result.event)
    summary = {
        "command": "design",
        "model": model.name,
        **result.summary(),
        "event": None if layer is None else layer.summary(),
        "file": str(path.absolute()),
        "seconds": {**seconds, **stages.seconds, "total": stages.total},
    }
    lines = []
    for kind in ("controller", "observer"):
        part = summary.get(kind)
        if part:
            lines.append(
                f"{model.name} {kind}: rho {part['spectral_radius_initial']:.6g} -> "
                f"{part['spectral_radius_final']:.6g} (reference "
                f"{part['spectral_radius_reference']}) in {part['iterations']} "
                f"iterations, {part['seconds']:.1f} s; {part['reason']}"
            )
    if layer is not None:
        part = layer.summary()
        lines.append(
            f"{model.name} stride-level layer: rho {part['spectral_radius']:.4g} per stride "
            f"({part['spectral_radius_per_step']:.4g} per step, "
            f"{'modulo yaw' if part['modulo_yaw'] else 'full state'}), certified "
            f"{part['certified_rate']:.4g}, max ||M^k|| {part['transient_bound']:.3g}, "
            f"|beta| <= {part['beta_max']:g} rad, {part['seconds']:.1f} s"
        )
    lines.append(f"  written to {path}")
    _emit(args, summary, lines)
    return 0


def _design_observer_without_yaw(args: argparse.Namespace) -> int:
    """``synth design --observer-without-yaw SET``: that part alone, the others kept."""
    from synth.design.results import design_path
    from synth.experiments.stages import ensure_modulo_yaw_observer
    from synth.experiments.walks import yaw_coordinate
    from synth.gaits.orbit import load_orbit

    given = [f"--{n.replace('_', '-')}" for n in ("no_controller", "no_observer",
             "no_stride_layer") if getattr(args, n)]  # fmt: skip
    given += [f"--[no-]{n.replace('_', '-')}" for n in ("modulo_yaw", "yaw_measurements")
              if getattr(args, n) is not None]  # fmt: skip
    if given:
        raise CliError(f"--observer-without-yaw designs one part alone: drop {', '.join(given)}")
    stages = _stages()
    target = _actuated_with(args, stages, "orbit", "nothing to design")
    model = target.model
    orbit = stages.timed("orbit", lambda: load_orbit(model))
    if yaw_coordinate(model, orbit.x0[: model.n_q]) is None:
        raise CliError(f"{model.name}: has no yaw coordinate: no observer without yaw angles")
    name = args.observer_without_yaw
    part = stages.run(
        "design",
        lambda: ensure_modulo_yaw_observer(
            model, orbit, name, target.spec, path=args.options, force=True, progress=_stderr
        ),
    )
    path = design_path(model)
    summary = {
        "command": "design",
        "model": model.name,
        "modulo_yaw_observers": {name: {**part.summary(), "measurement": part.measurement}},
        "file": str(path.absolute()),
        "seconds": {**stages.seconds, "total": stages.total},
    }
    s = part.summary()
    test = part.nonlinear or {}
    measured = part.measurement or {"bodies": [], "components": []}
    lines = [
        f"{model.name} observer {name} ({'+'.join(measured['components'])}"
        f" of {len(measured['bodies'])} bodies): rho {s['spectral_radius_initial']:.6g}"
        f" -> {s['spectral_radius_final']:.6g} per stride (A22 modulo yaw) in "
        f"{s['iterations']} iterations, {s['seconds']:.1f} s; nonlinear test "
        f"{'passed' if test.get('passed') else 'failed'}",
        f"  written to {path}",
    ]
    _emit(args, summary, lines)
    return 0


# ---------------------------------------------------------------------- robustness
def _configure_robustness(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="built-in model name or path to a robot .toml")
    p.add_argument("--design", help="design file (default: the model's stored design)")
    p.add_argument("--eps", type=_positive(float), nargs="+", help="basin sizes (relative)")
    p.add_argument("--n", type=_positive(int), help="perturbations per size, mode, feedback")
    p.add_argument("--seed", type=_at_least_zero, help="seed of the perturbations (default 0)")
    p.add_argument("--strides", type=_positive(int), help="longest basin run (default 30)")
    p.add_argument("--mu", type=_positive(float), help="friction coefficient (default 0.6)")
    p.add_argument(
        "--settling-time",
        type=_positive(float),
        help="output dynamics' 2 %% settling time, s (default: the design's gains)",
    )
    p.add_argument(
        "--no-stride-layer",
        dest="stride_layer",
        action="store_false",
        default=None,
        help="run the continuous loop only, without the design's stride-level layer",
    )
    p.add_argument(
        "--compare-continuous",
        action="store_true",
        help="measure again without the stride-level layer; draw both side by side",
    )
    p.add_argument("--workers", type=_positive(int), help="local worker processes (default: cores)")
    p.add_argument("--scheduler", help="address of a running dask scheduler (tcp://host:port)")
    p.add_argument("--out", help="folder holding <name>/ (default: ./build for a spec)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _at_least_zero(text: str) -> int:
    """An argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text}")
    return value


def _cmd_robustness(args: argparse.Namespace) -> int:
    from synth.experiments.robustness import RobustnessSettings, with_changes
    from synth.experiments.stages import store_robustness

    settings = with_changes(
        RobustnessSettings(),
        epsilons=None if args.eps is None else tuple(args.eps),
        n=args.n,
        seed=args.seed,
        strides=args.strides,
        mu=args.mu,
        settling_time=args.settling_time,
        stride_layer=args.stride_layer,
    )
    stages = _stages()
    model = _actuated_with(args, stages, "orbit", "no closed loop to perturb").model
    if args.design is not None and not Path(args.design).is_file():
        raise CliError(f"{Path(args.design).absolute()}: design file does not exist")
    stored = stages.run(
        "robustness",
        lambda: store_robustness(
            model, settings, design=args.design, scheduler=args.scheduler,
            workers=args.workers, progress=_stderr, compare_continuous=args.compare_continuous,
        ),
    )  # fmt: skip
    result, record, path, figures = stored.result, stored.record, stored.path, stored.figures
    summary = {
        "command": "robustness",
        "model": model.name,
        **{
            k: record[k]
            for k in (
                "basin",
                "survival",
                "push_tolerance",
                "paper_push",
                "settings",
                "source",
                "distance_metric",
                "stride_layer",
            )
        },  # fmt: skip
        "file": str(path.absolute()),
        "figures": record["figures"],
        "seconds": {**stages.seconds, "total": stages.total},
    }
    continuous = stored.continuous
    if continuous is not None:
        record_c = continuous.to_json()
        summary["continuous"] = {
            k: record_c[k] for k in ("basin", "survival", "push_tolerance", "paper_push")
        }

    def per_size(fractions: dict[str, dict[str, float]]) -> str:
        return "; ".join(
            f"eps {eps}: " + ", ".join(f"{k} {v:.0%}" for k, v in parts.items())
            for eps, parts in fractions.items()
        )

    tolerance = _tolerance_text(result.push_tolerance)
    below = result.push_tolerance_contradicted
    if below:  # the search assumes monotone survival; the map saw smaller forces fall
        tolerance += (
            " (but the push map fell at "
            + "; ".join(
                f"{d} {', '.join(f'{f:g}' for f in forces)} N" for d, forces in below.items()
            )
            + ")"
        )
    fate = _fate(result.paper_push.failure)
    _emit(
        args,
        summary,
        [
            f"{model.name} robustness ({result.source}; mu = {settings.mu:g}):",
            f"  basin (converged within {settings.strides} strides): {per_size(result.basin)}",
            f"  survived (no fall): {per_size(result.survival)}",
            f"  push tolerance (first {settings.push_duration:.0%} of step "
            f"{settings.push_step}): {tolerance}",
            f"  paper push ({result.paper_push.spec.force[0]:.0f} N frontal): {fate}",
            f"  written to {path}; figures {figures['push_map']}, {figures['convergence'].name}",
            *_continuous_lines(stored.continuous, per_size, figures.get("stride_layer")),
        ],
    )
    return 0


def _fate(failure: dict[str, Any] | None) -> str:
    """``survived`` or ``fell in step K (Error)``: a robustness run's ending in a line."""
    return "survived" if failure is None else f"fell in step {failure['step']} ({failure['error']})"


def _tolerance_text(push_tolerance: dict[str, float | None]) -> str:
    """``+x 306 N, -x 336 N, ...``: the push tolerances in a line."""
    return ", ".join(
        f"{d} {'falls unpushed' if v is None else f'{v:.0f} N'}" for d, v in push_tolerance.items()
    )


def _continuous_lines(
    continuous: Any, per_size: Callable[[dict[str, dict[str, float]]], str], figure: Any
) -> list[str]:
    """The text lines of ``--compare-continuous``'s second measurement (none without it)."""
    if continuous is None:
        return []
    tolerance = _tolerance_text(continuous.push_tolerance)
    fate = _fate(continuous.paper_push.failure)
    return [
        "  without the stride-level layer (robustness_continuous.json):",
        f"    basin: {per_size(continuous.basin)}",
        f"    survived: {per_size(continuous.survival)}",
        f"    push tolerance: {tolerance}; paper push: {fate}",
        f"    side by side: {figure}",
    ]


# ---------------------------------------------------------------------- run
def _configure_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="built-in model name or path to a robot .toml")
    p.add_argument("--out", help="results folder (default: ./results/<name>)")
    p.add_argument("--steps", type=_positive(int), help="steps of every walk (default 100)")
    p.add_argument("--mu", type=_positive(float), help="friction coefficient (default 0.6)")
    p.add_argument("--redesign", action="store_true", help="run the syntheses (else stored)")
    _yaw_choices(
        p,
        modulo_yaw="with --redesign: the controller modulo yaw",
        yaw_measurements="with --redesign: the observer with the IMU yaw angles",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument(
        "--robustness", action="store_true", help="measure robustness now and store it (dask)"
    )
    p.add_argument("--scheduler", help="with --robustness: a running dask scheduler's address")
    p.add_argument("--json", action="store_true", help="print result.json on stdout")


def _cmd_run(args: argparse.Namespace) -> int:
    from synth.experiments.pipeline import RunSettings, run_paper

    if args.scheduler is not None and not args.robustness:
        raise CliError("--scheduler: only with --robustness (the runs it distributes)")
    stages = _stages()
    target = stages.run("model", lambda: _resolve(args, None))  # --out: the results folder
    model = target.model
    if model.n_u == 0:
        raise CliError(f"{model.name}: has no actuators: no closed loop to run")
    out = Path(args.out) if args.out else Path("results") / model.name
    settings = RunSettings(
        out=out.absolute(),
        redesign=args.redesign,
        modulo_yaw=args.modulo_yaw,
        yaw_measurements=args.yaw_measurements,
        figures=not args.no_figures,
        robustness=args.robustness,
        scheduler=args.scheduler,
        **{k: v for k, v in (("steps", args.steps), ("mu", args.mu)) if v is not None},
    )
    record = run_paper(model, target.spec, settings, progress=_stderr, stages=stages)
    lines = [f"{model.name}: {record.source}"]
    for name, exp in record.experiments.items():
        fate = "survived" if exp["survived"] else (
            f"fell in step {exp['failure']['step']} ({exp['failure']['error']})")  # fmt: skip
        lines.append(
            f"  {name}: {exp['steps']} steps, {fate}, final distance "
            f"{exp['final_distance']}, estimation error {exp['final_estimation_error']}"
        )
    lines.append(f"  written to {settings.out} (result.json, report.md, figures, animations)")
    _emit(args, {"command": "run", **record.to_json(), "folder": str(settings.out)}, lines)
    return 0


# ---------------------------------------------------------------------- animate
def _force(text: str) -> tuple[float, float, float]:
    """An argparse type: ``FX,FY,FZ``, three finite numbers (N, world frame)."""
    parts = text.split(",")
    try:
        values = tuple(float(v) for v in parts)
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"need FX,FY,FZ (three numbers, N), got {text!r}")
    return values


def _fraction(text: str) -> float:
    """An argparse type: a finite number >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def _configure_animate(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="built-in model name or path to a robot .toml")
    p.add_argument(
        "-o", "--output", help="HTML file to write (default: ./walk_<model>_<walk>.html)"
    )
    p.add_argument("--steps", type=_positive(int), help="steps of the walk (default 100)")
    p.add_argument("--mu", type=_positive(float), help="friction coefficient (default 0.6)")
    p.add_argument(
        "--fps", type=_positive(float), help="frames per second of simulated time (default 30)"
    )
    p.add_argument(
        "--no-cone", action="store_true", help="leave out the stance foot's friction cone"
    )
    p.add_argument("--contact", action="store_true", help="mark the stance foot's contact")
    source = p.add_argument_group("the walk (default: --experiment velocity_error)")
    source.add_argument("--experiment", help="an experiment of synth run, walked again")
    source.add_argument(
        "--results", help="with --experiment: a synth run folder (its steps, mu and files)"
    )
    source.add_argument(
        "--robustness-run",
        metavar="RUN",
        help="a run of the robustness measurement: GROUP:INDEX (basin:12, push_map:3, "
        "paper_push) or its index over all runs",
    )
    source.add_argument(
        "--robustness-file", help="with --robustness-run: robustness.json (default: stored)"
    )
    source.add_argument(
        "--velocity-error",
        type=_fraction,
        help="fresh walk: every velocity estimate off by this fraction (paper: 0.9)",
    )
    source.add_argument(
        "--push", type=_force, metavar="FX,FY,FZ", help="fresh walk: a push on the COM, N"
    )
    source.add_argument("--step", type=_positive(int), help="with --push: the pushed step (5)")
    source.add_argument(
        "--onset", type=_fraction, help="with --push: window start, fraction of the step (0.4)"
    )
    source.add_argument(
        "--duration", type=_positive(float), help="with --push: window, fraction of the step (0.2)"
    )
    source.add_argument(
        "--no-stride-layer",
        action="store_true",
        help="fresh walk: without the design's stride-level layer",
    )
    p.add_argument("--out", help="folder holding <name>/ (default: ./build for a spec)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _animate_source(args: argparse.Namespace) -> str:
    """Which walk the options ask for: ``experiment``, ``robustness`` or ``fresh``."""
    fresh = [f"--{k.replace('_', '-')}" for k in ("velocity_error", "push", "step", "onset",
             "duration") if getattr(args, k) is not None]  # fmt: skip
    fresh += ["--no-stride-layer"] if args.no_stride_layer else []
    chosen = [
        name
        for name, given in (
            ("--experiment", args.experiment is not None or args.results is not None),
            ("--robustness-run", args.robustness_run is not None),
            (" ".join(fresh), bool(fresh)),
        )
        if given
    ]
    if len(chosen) > 1:
        raise CliError(f"{' and '.join(chosen)}: choose one walk to animate")
    if args.results is not None and args.experiment is None:
        args.experiment = "velocity_error"
    if args.robustness_file is not None and args.robustness_run is None:
        raise CliError("--robustness-file: only with --robustness-run")
    if not args.push and any(getattr(args, k) is not None for k in ("step", "onset", "duration")):
        raise CliError("--step, --onset, --duration: only with --push")
    if args.robustness_run is not None:
        if args.steps is not None or args.mu is not None:
            raise CliError("--steps, --mu: a robustness run walks with its measurement's")
        return "robustness"
    return "fresh" if fresh else "experiment"


def _cmd_animate(args: argparse.Namespace) -> int:
    from modelgen.build import resolve_spec
    from synth.experiments import replays
    from synth.experiments.animation import DISPLAY_FPS, write_html
    from synth.experiments.paper import PAPER_STEPS
    from synth.experiments.walks import Push
    from synth.gaits.closed_loop import FRICTION
    from synth.gaits.orbit import load_orbit

    kind = _animate_source(args)
    for flag in ("results", "robustness_file"):
        given = getattr(args, flag)
        if given is not None and not Path(given).exists():
            raise CliError(f"{Path(given).absolute()}: does not exist")
    stages = _stages()
    target = _actuated_with(args, stages, "orbit", "no closed loop to animate")
    model = target.model
    spec = resolve_spec(str(target.spec) if target.spec is not None else model.name)
    orbit = stages.timed("orbit", lambda: load_orbit(model))
    fps = args.fps or DISPLAY_FPS
    steps = args.steps
    overlays = {"cone": not args.no_cone, "contact": args.contact}
    if kind == "experiment":
        label = args.experiment or "velocity_error"
        results = None if args.results is None else Path(args.results)

        def animate() -> Any:
            return replays.experiment_animation(
                model, spec, orbit, label, results=results, spec_path=target.spec,
                steps=steps, mu=args.mu, fps=fps, **overlays,
            )  # fmt: skip
    elif kind == "robustness":
        label = "robustness_" + args.robustness_run.replace(":", "_")
        file = None if args.robustness_file is None else Path(args.robustness_file)

        def animate() -> Any:
            return replays.robustness_animation(
                model, spec, orbit, args.robustness_run, path=file, fps=fps, **overlays
            )
    else:
        push = None
        if args.push is not None:
            window = {k: getattr(args, k) for k in ("step", "onset", "duration")}
            push = Push(force=args.push, **{k: v for k, v in window.items() if v is not None})
        label = "push" if push is not None else "walk"

        def animate() -> Any:
            return replays.perturbed_animation(
                model, spec, orbit, steps=steps or PAPER_STEPS,
                velocity_error=args.velocity_error or 0.0, push=push, mu=args.mu or FRICTION,
                stride_layer=not args.no_stride_layer, fps=fps, **overlays,
            )  # fmt: skip

    anim = stages.timed("walk", animate)
    out = Path(args.output) if args.output else Path(f"walk_{model.name}_{label}.html")
    path = stages.timed("page", lambda: write_html(anim, out))
    size = path.stat().st_size
    summary = {
        "command": "animate",
        "model": model.name,
        "walk": anim.caption[0],
        "caption": list(anim.caption),
        "failure": None if anim.failure is None else anim.failure.to_json(),
        "frames": anim.frames,
        "duration": anim.duration,
        "fps": anim.fps,
        "bytes": size,
        "file": str(path.absolute()),
        "seconds": {**stages.seconds, "total": stages.total},
    }
    fate = "" if anim.failure is None else (
        f"; fell in step {anim.failure.step} ({anim.failure.error})")  # fmt: skip
    _emit(
        args,
        summary,
        [
            f"{model.name}: {anim.caption[0]}{fate}",
            f"  {anim.frames} frames over {anim.duration:.2f} s at {anim.fps:g} frames/s, "
            f"{size / 1e6:.2f} MB",
            f"  written to {path} (open it in a browser)",
        ],
    )
    return 0


# ---------------------------------------------------------------------- table
@dataclass(frozen=True)
class Command:
    """One subcommand: its name, help line, argument setup and implementation."""

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


#: The subcommands, in help order.
COMMANDS: tuple[Command, ...] = (
    Command("gait", "optimize a periodic gait (IPOPT collocation)", _configure_gait, _cmd_gait),
    Command(
        "orbit",
        "exact closed-loop orbit of the stored gait, its A11 spectrum",
        _configure_orbit,
        _cmd_orbit,
    ),
    Command("design", "BMI synthesis: controller, observer", _configure_design, _cmd_design),
    Command(
        "robustness",
        "basin, push tolerance and push map of the designed walker (dask)",
        _configure_robustness,
        _cmd_robustness,
    ),
    Command(
        "run",
        "the paper end to end: gait, orbit, design, sec. 6 experiments, figures, report",
        _configure_run,
        _cmd_run,
    ),
    Command(
        "animate",
        "a walk as a self-contained 3D HTML page: an experiment, a push, a robustness run",
        _configure_animate,
        _cmd_animate,
    ),
)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``synth: error: synth gait: argument --speed: ...``."""

    def error(self, message: str) -> NoReturn:
        print(f"synth: error: {self.prog}: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="synth", description="Gaits and closed loops of generated robot models.")
    sub = parser.add_subparsers(dest="command", required=True)
    for cmd in COMMANDS:
        p = sub.add_parser(cmd.name, help=cmd.help, description=cmd.help)
        cmd.configure(p)
        p.set_defaults(run=cmd.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``synth`` console script; returns the exit code."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:  # argparse printed its one-line usage error
        return int(exc.code or 0)
    args.created = []
    try:
        return int(args.run(args))
    except (HzdsynthError, OSError) as exc:
        _remove(args.created)
        if isinstance(exc, OSError):  # a file or folder that cannot be read or written
            where = exc.filename if exc.filename is not None else "file system"
            message = f"{where}: {exc.strerror or exc}"
        else:
            message = " ".join(str(exc).split())  # one line, whatever the source
        refresh = getattr(exc, "refresh", None)
        if refresh:
            message += f" (refresh: {_refresh(args, refresh)})"
        print(f"synth: error: {message}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        _remove(args.created)
        print("synth: interrupted", file=sys.stderr)
        return 130


def _remove(paths: list[Path]) -> None:
    """Remove the folders a failed command created, deepest first (nothing is left behind)."""
    for path in paths:
        shutil.rmtree(path, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
