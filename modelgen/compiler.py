"""The one compile-and-load path: C source -> cc -> atomic replace -> load, content-hashed.

Every compiled library of the project goes through :func:`compile_library`: the model
library of a generated package (:mod:`modelgen.runtime`, :mod:`modelgen.build`) and the
CasADi functions synth generates beside it (:func:`casadi_library`: closed loops,
observers, variational fields). Libraries live in the package's build folder
(:func:`modelgen.locations.build_dir`) under a name that carries the content hash of what
determines them and of the flags, so a stale library is never loaded and a changed one
never overwritten in place.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from modelgen.errors import BuildError
from modelgen.files import normal_mode, remove_stale, temporary_file
from modelgen.locations import build_dir

__all__ = [
    "C_FLAGS",
    "LARGE_FUNCTION_FLAGS",
    "HOST_FLAGS",
    "PORTABLE_ENV",
    "compiler",
    "host_flags",
    "build_flags",
    "library_path",
    "compile_library",
    "LibrarySource",
    "cached_library",
    "cached_libraries",
    "casadi_library",
    "casadi_libraries",
    "casadi_source",
    "ctypes_library",
]

#: Flags for the model library. No -ffast-math and no contraction into fused multiply-adds
#: (-ffp-contract=off; gcc contracts by default wherever the target has FMA): results must
#: match IEEE evaluation order on every CPU. -fno-semantic-interposition lets gcc inline
#: CasADi's helpers (casadi_sq, ...), which the generated code defines with external
#: linkage: in a shared library they could otherwise be interposed, so each x^2 was a
#: call (272 in biped3d's observer field; the stride 40.8 -> 37.5 ms, the same bits).
C_FLAGS = (
    "-O3",
    "-fPIC",
    "-shared",
    "-fno-semantic-interposition",
    "-fno-math-errno",
    "-ffp-contract=off",
)
#: Flags for very large generated functions (the variational fields of the reference
#: route): -O3 takes minutes on them for little gain; same IEEE semantics as ``C_FLAGS``.
LARGE_FUNCTION_FLAGS = (
    "-O1",
    "-fPIC",
    "-shared",
    "-fno-semantic-interposition",
    "-fno-math-errno",
    "-ffp-contract=off",
)
#: Tuning for the CPU that compiles (its vector instructions, AVX2 and wider where it has
#: them), added to every library by :func:`compile_library`. It changes no rounding (no
#: contraction, no reassociation) and makes biped3d's observer field 1.17x and the
#: augmented kernel 1.2-1.3x faster (bench/field.py, bench/poincare.py).
HOST_FLAGS = ("-march=native",)
#: Set to a non-empty value to build without :data:`HOST_FLAGS`: for build folders that
#: must run on other CPUs than the one that compiled them.
PORTABLE_ENV = "HZDSYNTH_PORTABLE"

#: Libraries loaded in this process, by path (a path names its content) and load options.
_LOADED: dict[tuple[Path, tuple[tuple[str, Any], ...]], Any] = {}
#: Plain C libraries loaded in this process, by path (ctypes keeps one handle per path).
_CTYPES: dict[Path, ctypes.CDLL] = {}
_CTYPES_LOCK = threading.Lock()


def compiler() -> str:
    """The system C compiler: ``$CC``, else ``cc``, ``gcc`` or ``clang``."""
    for candidate in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if candidate and shutil.which(candidate):
            return candidate
    raise BuildError("no C compiler found (set CC, or install gcc: apt-get install gcc)")


@functools.cache
def _host_target() -> tuple[tuple[str, ...], str]:
    """The host flags the compiler accepts, and a name of the target they resolve to.

    The name hashes the compiler's predefined macros under those flags (its CPU feature
    macros among them), so a build folder copied to a machine with another CPU
    compiles its own libraries instead of loading instructions that CPU may lack.
    """
    if os.environ.get(PORTABLE_ENV):
        return (), "portable"
    probe = subprocess.run(
        [compiler(), *HOST_FLAGS, "-dM", "-E", "-x", "c", os.devnull],
        capture_output=True,
        text=True,
        check=False,
    )
    if probe.returncode != 0:  # e.g. a compiler without -march=native for this target
        return (), "portable"
    return HOST_FLAGS, hashlib.sha256(probe.stdout.encode()).hexdigest()[:12]


def host_flags() -> tuple[str, ...]:
    """:data:`HOST_FLAGS` if the compiler accepts them and :data:`PORTABLE_ENV` is unset."""
    return _host_target()[0]


def build_flags(flags: tuple[str, ...]) -> tuple[str, ...]:
    """The command-line flags :func:`compile_library` uses for ``flags``."""
    return (*flags, *host_flags())


def _flags_tag(flags: tuple[str, ...]) -> str:
    """Names the flags and the host target in a library's file name (part of its key)."""
    text = " ".join(build_flags(flags)) + " " + _host_target()[1]
    return hashlib.sha256(text.encode()).hexdigest()[:8]


def library_path(package_dir: Path, name: str, digest: str) -> Path:
    """Where the compiled model library of a package with content hash ``digest`` lives."""
    return build_dir(package_dir) / f"lib{name}-{digest[:16]}-{_flags_tag(C_FLAGS)}.so"


def compile_library(c_file: Path, target: Path, flags: tuple[str, ...] = C_FLAGS) -> float:
    """Compile ``c_file`` into the shared library ``target`` atomically.

    Raises:
        BuildError: One line naming the compiler, the file and its first error line.

    Returns:
        Seconds spent compiling.
    """
    target.parent.mkdir(parents=True, exist_ok=True)
    cc = compiler()
    remove_stale(target.parent, target.name)
    tmp_name = str(temporary_file(target.parent, target.name, ".so"))
    start = time.perf_counter()
    try:
        proc = subprocess.run(
            [cc, *build_flags(flags), str(c_file), "-o", tmp_name, "-lm"],
            capture_output=True,
            text=True,
            check=False,
        )
        if proc.returncode != 0:
            first = (proc.stderr.strip().splitlines() or ["(no output)"])[0]
            raise BuildError(f"{cc} failed on {c_file}: {first}")
        normal_mode(Path(tmp_name), executable=True)
        os.replace(tmp_name, target)
    finally:
        if os.path.exists(tmp_name):
            os.unlink(tmp_name)
    return time.perf_counter() - start


@dataclass(frozen=True)
class LibrarySource:
    """One library for :func:`cached_libraries`.

    Attributes:
        directory: Package folder; the library goes to its build folder
            (:func:`modelgen.locations.build_dir`).
        name: Library name (a C identifier).
        generate: Returns the complete C text.
        key: Everything the C text depends on (model hash, source text, parameters).
            ``None``: the text itself is hashed, which needs ``generate`` on every first
            load in a process but can never be stale.
        flags: Compiler flags (``C_FLAGS`` or ``LARGE_FUNCTION_FLAGS``); part of the key.
    """

    directory: Path
    name: str
    generate: Callable[[], str]
    key: str | None = None
    flags: tuple[str, ...] = C_FLAGS


def cached_libraries(sources: Sequence[LibrarySource]) -> list[Path]:
    """Paths of the compiled libraries of ``sources``, compiling the missing ones at once.

    The C texts are generated one after the other (CasADi's code generation holds the
    GIL); the compiler runs one process per core, so the libraries of a model's domains
    build in the time of the largest.

    Returns:
        ``<build folder of directory>/<name>-<hash>.so`` per source, in order.

    Raises:
        BuildError: A compile failed (the first failure's line, after the others ended);
            no C file of a failed library stays behind.
    """
    paths: list[Path] = []
    pending: dict[Path, tuple[LibrarySource, str | None]] = {}
    for source in sources:
        text = None
        key = source.key
        if key is None:
            text = source.generate()
            key = text
        digest = hashlib.sha256((key + _flags_tag(source.flags)).encode()).hexdigest()[:16]
        lib = build_dir(source.directory) / f"{source.name}-{digest}.so"
        paths.append(lib)
        if not lib.exists() and lib not in pending:
            pending[lib] = (source, text)
    jobs = []
    for lib, (source, text) in pending.items():
        text = source.generate() if text is None else text
        lib.parent.mkdir(parents=True, exist_ok=True)
        c_file = lib.with_suffix(".c")
        c_file.write_text(text)
        jobs.append((c_file, lib, source.flags))
    if jobs:
        with ThreadPoolExecutor(max_workers=min(len(jobs), os.cpu_count() or 1)) as pool:
            futures = [pool.submit(compile_library, *job) for job in jobs]
        failures = [(job, f.exception()) for job, f in zip(jobs, futures, strict=True)]
        failed = [(job, error) for job, error in failures if error is not None]
        for (c_file, _, _), _ in failed:
            c_file.unlink()  # nothing half-built stays behind
        if failed:
            raise failed[0][1]
    return paths


def cached_library(
    directory: Path,
    name: str,
    generate: Callable[[], str],
    key: str | None = None,
    flags: tuple[str, ...] = C_FLAGS,
) -> Path:
    """Path of the compiled library ``name`` (:func:`cached_libraries` of one source)."""
    return cached_libraries([LibrarySource(directory, name, generate, key, flags)])[0]


def casadi_libraries(
    directory: Path,
    functions: Sequence[tuple[str, Callable[[], Any], str | None]],
    flags: tuple[str, ...] = C_FLAGS,
    options: dict[str, Any] | None = None,
) -> list[Any]:
    """Load compiled CasADi functions, compiling the missing ones at once.

    Args:
        directory: Package folder; the libraries go to its build folder
            (:func:`modelgen.locations.build_dir`).
        functions: ``(name, build, key)`` each: the function name (a C identifier), a
            callable returning the ``casadi.Function`` to generate, and the cache key (as
            in :class:`LibrarySource`).
        flags: Compiler flags (``C_FLAGS`` or ``LARGE_FUNCTION_FLAGS``); part of the key.
        options: Options of ``casadi.external`` (e.g. ``{"enable_fd": True}``).

    Returns:
        One ``casadi.external`` per entry, loaded by explicit path.
    """
    import casadi as ca

    def source(build: Callable[[], Any]) -> Callable[[], str]:
        return lambda: casadi_source([build()])

    libs = cached_libraries(
        [
            LibrarySource(directory, name, source(build), key, flags)
            for name, build, key in functions
        ]
    )
    loaded = []
    for (name, _, _), lib in zip(functions, libs, strict=True):
        memo = (lib, tuple(sorted((options or {}).items())))
        if memo not in _LOADED:
            _LOADED[memo] = ca.external(name, str(lib), options or {})
        loaded.append(_LOADED[memo])
    return loaded


def casadi_library(
    directory: Path,
    name: str,
    build: Callable[[], Any],
    key: str | None = None,
    flags: tuple[str, ...] = C_FLAGS,
    options: dict[str, Any] | None = None,
) -> Any:
    """Load the compiled CasADi function ``name`` (:func:`casadi_libraries` of one)."""
    return casadi_libraries(directory, [(name, build, key)], flags, options)[0]


def ctypes_library(path: Path, signatures: Mapping[str, tuple[Any, list[Any]]]) -> ctypes.CDLL:
    """The library at ``path`` (from :func:`cached_library`), loaded once per process.

    Args:
        path: The compiled library.
        signatures: ``{function: (restype, argtypes)}`` set on first load.

    Returns:
        A ``ctypes.CDLL`` (the GIL is released during its calls).
    """
    with _CTYPES_LOCK:
        lib = _CTYPES.get(path)
        if lib is None:
            lib = ctypes.CDLL(str(path))
            for name, (restype, argtypes) in signatures.items():
                function = getattr(lib, name)
                function.restype = restype
                function.argtypes = argtypes
            _CTYPES[path] = lib
        return lib


def casadi_source(functions: list[Any]) -> str:
    """C text of CasADi ``functions`` (CasADi code generation, no header)."""
    import casadi as ca

    generator = ca.CodeGenerator("functions.c", {"with_header": False})
    for function in functions:
        generator.add(function)
    return str(generator.dump())
