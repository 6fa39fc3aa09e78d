"""The ``synth`` command: gaits and exact closed-loop orbits of any robot model.

Usage::

    synth gait  MODEL|SPEC [--speed V] [--options FILE] [--intervals N] [--out DIR] [--json]
    synth orbit MODEL|SPEC [--degree N] [--out DIR] [--json]

``MODEL`` is a built-in name (``compass``, ``fivelink``, ``biped3d``: the installed
package ``generated.<name>``); ``SPEC`` is the path of a robot TOML, built with
:func:`modelgen.build.build` into ``--out DIR`` (default: the spec's own folder, so
``robots/walker.toml`` becomes the package ``robots/walker/``), cached by content hash,
and loaded by path with :class:`modelgen.runtime.GeneratedModel`. With ``--out DIR`` a
built-in model is built into ``DIR`` too, leaving the installed package alone.

``gait`` reads the options (:mod:`synth.gaits.options`) from ``--options FILE``, else
``<spec>.gait.toml`` beside a spec (``walker.gait.toml``), else the built-in file of a
built-in model, else defaults derived from the model; it writes ``gait.json`` into the
package folder. ``orbit`` reads that gait, computes the exact closed-loop orbit
(:func:`synth.gaits.orbit.closed_loop_orbit`) and its Poincare Jacobian ``A11``
(:class:`synth.analysis.linearization.OrbitLinearization`), and writes ``orbit.json``.

Progress lines (one per stage, with seconds) go to stderr; ``--json`` prints one JSON
object on stdout. Bad input (unknown model, malformed spec or options, a gait that does
not converge, a guard never reached, ...) prints one line ``synth: error: ...`` on stderr
and exits with code 2; outputs are written atomically and only after success, so nothing
is half-written. Subcommands are rows of :data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from modelgen.errors import HzdsynthError

__all__ = ["COMMANDS", "EXIT_USAGE", "Command", "CliError", "Target", "main", "resolve_target"]

#: Exit code of every bad-input error (as ``modelgen``).
EXIT_USAGE = 2


class CliError(HzdsynthError):
    """A command-line input is at fault (one line naming it)."""


def _progress(stage: str, seconds: float) -> None:
    print(f"  {stage:<12s} {seconds:8.2f} s", file=sys.stderr, flush=True)


class _Stages:
    """Times the stages of a command and prints one progress line per stage."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.start = time.perf_counter()

    def run(self, name: str, work: Callable[[], Any]) -> Any:
        t0 = time.perf_counter()
        result = work()
        self.seconds[name] = time.perf_counter() - t0
        _progress(name, self.seconds[name])
        return result

    @property
    def total(self) -> float:
        return time.perf_counter() - self.start


# ---------------------------------------------------------------------- models
@dataclass(frozen=True)
class Target:
    """The model a command works on.

    Attributes:
        model: The loaded ``GeneratedModel``.
        spec: The spec path for a user robot, ``None`` for a built-in name.
        cached: Whether the build was reused (content hash unchanged).
    """

    model: Any
    spec: Path | None
    cached: bool


def resolve_target(target: str, out: Path | None) -> Target:
    """Load a built-in model by name, or build a spec TOML (cached) and load it by path.

    Raises:
        CliError: Neither a built-in name nor an existing ``.toml`` file.
        modelgen.errors.SpecError: The spec is malformed (one line naming file and field).
    """
    from modelgen.build import build, builtin_models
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
    out_dir = out if out is not None else path.absolute().parent
    result = build(target, out_dir, progress=lambda stage, s: _progress(f"build:{stage}", s))
    spec = None if target in names else path
    return Target(GeneratedModel(result.package_dir), spec, result.cached)


def _out(args: argparse.Namespace) -> Path | None:
    return Path(args.out) if args.out else None


def _emit(args: argparse.Namespace, summary: dict[str, Any], lines: list[str]) -> None:
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print("\n".join(lines))


# ---------------------------------------------------------------------- gait
def _configure_gait(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="built-in model name or path to a robot .toml")
    p.add_argument("--speed", type=float, help="average speed, m/s (default: the options)")
    p.add_argument("--options", help="gait-options TOML (default: <spec>.gait.toml / built-in)")
    p.add_argument("--intervals", type=int, help="Hermite-Simpson intervals (default: options)")
    p.add_argument("--out", help="folder receiving <name>/ (default: beside the spec)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _gait_options(target: Target, path: str | None) -> Any:
    from synth.gaits.options import (
        builtin_options_path,
        default_options,
        load_options,
        spec_options_path,
    )

    model = target.model
    if path is not None:
        return load_options(path, model)
    if target.spec is not None:
        beside = spec_options_path(target.spec)
        return load_options(beside, model) if beside.is_file() else default_options(model)
    builtin = builtin_options_path(model.name)
    return load_options(builtin, model) if builtin.is_file() else default_options(model)


def _cmd_gait(args: argparse.Namespace) -> int:
    from synth.gaits.gait import gait_path
    from synth.gaits.optimization import optimize_gait

    stages = _Stages()
    target = stages.run("model", lambda: resolve_target(args.model, _out(args)))
    model = target.model
    options = stages.run("options", lambda: _gait_options(target, args.options))
    options = options.replace(speed=args.speed, n_intervals=args.intervals)
    gait = stages.run("optimize", lambda: optimize_gait(model, options, print_every=50))
    path = stages.run("write", lambda: gait.save(gait_path(model)))
    v = gait.verification
    summary = {
        "command": "gait",
        "model": model.name,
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
            f"{model.name}: gait written to {path}",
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
    p.add_argument("--degree", type=int, default=60, help="degree of q*(tau) (default 60)")
    p.add_argument("--out", help="folder holding <name>/ (default: beside the spec)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _a11(orbit: Any) -> Any:
    from synth.analysis.linearization import OrbitLinearization

    return OrbitLinearization.from_orbit(orbit).state_jacobian(estimate_error=True)


def _cmd_orbit(args: argparse.Namespace) -> int:
    from synth.gaits.gait import load_gait
    from synth.gaits.orbit import FRICTION, closed_loop_orbit, orbit_path, save_orbit

    if args.degree < 4:
        raise CliError(f"--degree: must be >= 4, got {args.degree}")
    stages = _Stages()
    target = stages.run("model", lambda: resolve_target(args.model, _out(args)))
    model = target.model
    if model.n_u == 0:
        raise CliError(f"{model.name}: has no actuators: no virtual-constraint orbit")
    gait = stages.run("gait", lambda: load_gait(model))
    orbit = stages.run(
        "orbit", lambda: closed_loop_orbit(model, gait, degree=args.degree, mu=FRICTION)
    )
    jac = stages.run("A11", lambda: _a11(orbit))
    path = stages.run("write", lambda: save_orbit(orbit, orbit_path(model)))
    eig = [[float(z.real), float(z.imag)] for z in jac.eigenvalues]
    summary = {
        "command": "orbit",
        "model": model.name,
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
            f"{model.name}: orbit written to {path}",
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
    p.add_argument(
        "--modulo-yaw",
        action="store_true",
        help="controller: H's yaw column held at zero, BMI on A11 without yaw (Remark 9)",
    )
    p.add_argument(
        "--no-yaw-measurements",
        action="store_true",
        help="observer: roll and pitch only; BMI on A22 without yaw",
    )
    p.add_argument("--no-controller", action="store_true", help="skip the controller BMI")
    p.add_argument("--no-observer", action="store_true", help="skip the observer BMI")
    p.add_argument("--out", help="folder receiving <name>/ (default: beside the spec)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def _cmd_design(args: argparse.Namespace) -> int:
    # cvxpy and the BMI engine load only for this command
    from dataclasses import replace

    from synth.gaits.orbit import load_orbit
    from synth.synthesis.design import design
    from synth.synthesis.results import save_result
    from synth.synthesis.settings import settings_for

    stages = _Stages()
    target = stages.run("model", lambda: resolve_target(args.model, _out(args)))
    model = target.model
    if model.n_u == 0:
        raise CliError(f"{model.name}: has no actuators: nothing to design")
    orbit = stages.run("orbit", lambda: load_orbit(model))
    ctl_options, obs_options = settings_for(model, args.options)
    controller = None if args.no_controller else replace(ctl_options, modulo_yaw=args.modulo_yaw)
    observer = (
        None
        if args.no_observer
        else replace(obs_options, yaw_measurements=not args.no_yaw_measurements)
    )
    result, seconds = stages.run(
        "design",
        lambda: design(
            model, orbit, controller, observer, progress=lambda line: print(line, file=sys.stderr)
        ),
    )
    path = Path(model.package_dir) / "design.json"
    stages.run("write", lambda: save_result(result, path))
    summary = {
        "command": "design",
        "model": model.name,
        **result.summary(),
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
    lines.append(f"  written to {path}")
    _emit(args, summary, lines)
    return 0


# ---------------------------------------------------------------------- table
@dataclass(frozen=True)
class Command:
    """One subcommand: its name, help line, argument setup and implementation."""

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]


#: The subcommands, in help order (``design``, ``run`` ... slot in here).
COMMANDS: tuple[Command, ...] = (
    Command("gait", "optimize a periodic gait (IPOPT collocation)", _configure_gait, _cmd_gait),
    Command(
        "orbit",
        "exact closed-loop orbit of the stored gait, its A11 spectrum",
        _configure_orbit,
        _cmd_orbit,
    ),
    Command("design", "BMI synthesis: controller, observer", _configure_design, _cmd_design),
)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="synth", description="Gaits and closed loops of generated robot models."
    )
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
    try:
        return int(args.run(args))
    except HzdsynthError as exc:
        message = " ".join(str(exc).split())  # one line, whatever the source
        print(f"synth: error: {message}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("synth: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
