"""Compile CasADi functions of synth into shared libraries, cached by content hash."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca

from modelgen.compiler import compile_library
from modelgen.runtime import GeneratedModel

__all__ = ["compiled_function"]


def compiled_function(
    model: GeneratedModel,
    name: str,
    key: str,
    build: Callable[[], ca.Function],
    source: Path,
    options: dict[str, Any] | None = None,
) -> ca.Function:
    """Load the compiled ``name`` for ``model``, generating and compiling it if needed.

    Args:
        model: The generated model (its content hash enters the cache key).
        name: Function name, a C identifier.
        key: Anything else the function depends on (domain, sizes, options).
        build: Builds the CasADi function when no compiled library is cached.
        source: The Python file defining ``build`` (its text enters the cache key).
        options: Options of ``casadi.external`` (e.g. ``{"enable_fd": True}`` where an
            integrator asks for derivatives it will not use).

    Returns:
        A ``casadi.external`` loaded by explicit path from ``<package>/_build``.
    """
    digest = hashlib.sha256(
        model.meta["hash"].encode() + source.read_bytes() + key.encode()
    ).hexdigest()[:16]
    lib = model.package_dir / "_build" / f"{name}-{digest}.so"
    if not lib.exists():
        function = build()
        lib.parent.mkdir(parents=True, exist_ok=True)
        c_file = lib.with_suffix(".c")
        generator = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        generator.add(function)
        c_file.write_text(generator.dump())
        compile_library(c_file, lib)
    return ca.external(name, str(lib), options or {})
