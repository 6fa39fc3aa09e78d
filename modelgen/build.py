"""Build a generated package: parse, derive, CSE, emit, compile; cached by build key.

A package is derived again only when its build key (:func:`modelgen.hashing.build_key`:
description, generator sources, templates, pinned versions) differs from the one stored
in ``build.json`` of the package's build folder (:func:`modelgen.locations.build_dir`).
The content hash stamped into the files depends on the emitted text only
(:func:`modelgen.hashing.content_hash`).

A build renders into a temporary folder beside the target and moves it into place only
when everything, compilation included, has succeeded, so a failed build leaves the
previous package untouched.

An installed package (:func:`modelgen.locations.is_installed`, e.g. a built-in model of
a wheel) is never written: it is the build that was installed, so building it again
only compiles its library into the user cache when missing; a forced build, or a new
package in an installed folder, is refused (build into another folder with ``out_dir``).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from modelgen import locations
from modelgen.compiler import compile_library, library_path
from modelgen.errors import OutputError, SpecError
from modelgen.files import normal_mode, remove_stale, temporary_dir
from modelgen.hashing import build_key
from modelgen.loader import load_spec
from modelgen.spec import RobotSpec

__all__ = [
    "BuildResult",
    "DATA_FILES",
    "GENERATED_FILES",
    "builtin_models",
    "resolve_spec",
    "build",
    "check_output_dir",
    "default_output_dir",
    "output_dir_for",
    "SPEC_OUTPUT_DIR",
    "render_package",
]

Progress = Callable[[str, float], None]

#: Files of a generated package written by the generator (and checked by the drift test).
GENERATED_FILES = ("__init__.py", "_casadi.py", "model.c", "model.json")
#: Files stored beside the generated sources by other tools; a rebuild keeps them.
DATA_FILES = (
    "gait.json",
    "orbit.json",
    "design.json",
    "robustness.json",
    "robustness_push_map.png",
    "robustness_convergence.png",
)


@dataclass
class BuildResult:
    """What a build did: package folder, content hash, whether cached, stage timings (s)."""

    name: str
    package_dir: Path
    digest: str
    cached: bool
    stages: dict[str, float] = field(default_factory=dict)

    @property
    def seconds(self) -> float:
        """Total seconds over all stages."""
        return sum(self.stages.values())


def builtin_models() -> dict[str, Path]:
    """Built-in robot descriptions: name -> TOML path."""
    root = Path(str(resources.files("modelgen.models")))
    return {p.stem: p for p in sorted(root.glob("*.toml"))}


def resolve_spec(name_or_path: str) -> RobotSpec:
    """Load a built-in model by name, or a description (TOML or URDF sidecar) by path."""
    models = builtin_models()
    if name_or_path in models:
        return load_spec(models[name_or_path])
    path = Path(name_or_path)
    if path.suffix in (".toml",) or path.exists():
        if not path.exists():
            raise SpecError(str(path.absolute()), "file", "does not exist")
        return load_spec(path)
    raise SpecError(
        name_or_path,
        "model",
        f"unknown model (built-in: {', '.join(models)}; or give a .toml path)",
    )


def default_output_dir() -> Path:
    """The ``generated/`` package folder of this installation."""
    return Path(str(resources.files("generated")))


#: Where a robot description's package goes without ``--out``: ``build/<name>/`` under
#: the current folder, for ``modelgen`` and ``synth`` alike.
SPEC_OUTPUT_DIR = Path("build")


def output_dir_for(name_or_path: str, out: str | Path | None = None) -> Path:
    """The folder that receives ``<name>/``: ``out``, else the convention.

    Built-in names go to the installed ``generated/`` (:func:`default_output_dir`);
    description files to ``build/`` under the current folder (:data:`SPEC_OUTPUT_DIR`),
    never beside the description, so a repository of robot files stays clean.
    """
    if out is not None:
        return Path(out)
    return default_output_dir() if name_or_path in builtin_models() else SPEC_OUTPUT_DIR


def render_package(
    spec: RobotSpec, target: Path, progress: Progress
) -> tuple[str, dict[str, float]]:
    """Derive and render the sources of ``spec`` into the empty folder ``target``.

    Returns:
        The content hash and the seconds of each stage.
    """
    from modelgen.derive import derive
    from modelgen.emit import render_sources
    from modelgen.program import finalize

    stages: dict[str, float] = {}
    clock = time.perf_counter()

    def stage(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        stages[name] = stages.get(name, 0.0) + now - clock
        progress(name, stages[name])
        clock = now

    derivation = derive(spec, stage)
    final = finalize(derivation.program, {k: v[1] for k, v in derivation.functions.items()})
    stage("cse")
    sources = render_sources(spec, derivation, final)
    for name, text in sources.files.items():
        (target / name).write_text(text)
    stage("emit")
    return sources.digest, stages


def build(
    name_or_path: str,
    out_dir: Path | None = None,
    force: bool = False,
    progress: Progress | None = None,
) -> BuildResult:
    """Build (or reuse) the generated package of a model.

    Args:
        name_or_path: Built-in model name or path to a description.
        out_dir: Folder that receives ``<name>/``; default :func:`output_dir_for`.
        force: Rebuild even when the build key is unchanged.
        progress: Called as ``progress(stage, seconds)`` after each stage.

    Returns:
        The build result; ``cached`` is true when nothing had to be derived.
    """
    report: Progress = progress or (lambda _s, _t: None)
    start = time.perf_counter()
    spec = resolve_spec(name_or_path)
    report("parse", time.perf_counter() - start)
    out_dir = output_dir_for(name_or_path, out_dir)
    package = out_dir / spec.name
    key = build_key(spec)
    stages = {"parse": time.perf_counter() - start}

    installed = locations.is_installed(package)
    if installed and force:
        raise OutputError(
            f"{package.absolute()}: an installed package is not rebuilt "
            "(build a copy into another folder: --out DIR)"
        )
    digest = _stamped_hash(package) if installed else _current_hash(package, key)
    if not force and digest is not None:
        lib = library_path(package, spec.name, digest)
        if not lib.exists():
            stages["compile"] = compile_library(package / "model.c", lib)
            report("compile", stages["compile"])
        return BuildResult(spec.name, package, digest, True, stages)

    _prepare_output(out_dir, package)
    for what in (f"{spec.name}-build", f"{spec.name}-old"):  # leftovers of killed builds
        remove_stale(out_dir, what)
    tmp = temporary_dir(out_dir, f"{spec.name}-build")
    normal_mode(tmp)
    try:
        digest, more = render_package(spec, tmp, report)
        stages.update(more)
        stages["compile"] = compile_library(tmp / "model.c", library_path(tmp, spec.name, digest))
        report("compile", stages["compile"])
        (locations.build_dir(tmp) / "build.json").write_text(
            json.dumps({"build_key": key, "hash": digest, "stages": stages}, indent=2) + "\n"
        )
        _replace_dir(tmp, package)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return BuildResult(spec.name, package, digest, False, stages)


def check_output_dir(folder: Path) -> None:
    """Refuse, before any work, an output folder that cannot receive a package.

    ``folder`` may not exist yet (it is created, with its parents); it must not be a
    file, and it (or its nearest existing parent) must be writable.

    Raises:
        OutputError: One line naming the folder and the problem.
    """
    folder = Path(folder).absolute()
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"{existing}: is a file, not a folder (choose another --out)")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputError(f"{existing}: folder is not writable (choose another --out)")


def _prepare_output(out_dir: Path, package: Path) -> None:
    if locations.is_installed(out_dir):
        raise OutputError(
            f"{out_dir.absolute()}: an installed package folder is not written "
            "(choose another --out)"
        )
    check_output_dir(package if package.exists() else out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(
            f"{out_dir.absolute()}: cannot create the folder ({exc.strerror})"
        ) from None


def _current_hash(package: Path, key: str) -> str | None:
    """The content hash of the package at ``package`` if it was built with ``key``."""
    value = _stamped_hash(package)
    try:
        info = json.loads((locations.build_dir(package) / "build.json").read_text())
    except (OSError, ValueError):
        return None
    if info.get("build_key") != key or info.get("hash") != value:
        return None
    return value


def _stamped_hash(package: Path) -> str | None:
    """The content hash in the package's ``model.json`` (``None``: not a built package)."""
    try:
        value = json.loads((package / "model.json").read_text()).get("hash")
    except (OSError, ValueError, AttributeError):
        return None
    return value if isinstance(value, str) else None


def _replace_dir(new: Path, target: Path) -> None:
    """Move ``new`` to ``target``, replacing any old folder (old one removed last).

    Data files kept beside the sources (``DATA_FILES``, e.g. a stored gait) move over.
    """
    old = None
    for name in DATA_FILES:
        if (target / name).is_file() and not (new / name).exists():
            shutil.copy2(target / name, new / name)
    if target.exists():
        old = target.with_name(f".{target.name}-old-{os.getpid()}-{time.time_ns()}")
        os.replace(target, old)
    os.replace(new, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
