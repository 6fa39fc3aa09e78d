"""CasADi functions of synth compiled beside their model, through modelgen's one compile path."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca

from modelgen.compiler import C_FLAGS, casadi_library
from modelgen.runtime import GeneratedModel

__all__ = ["compiled_function"]


def compiled_function(
    model: GeneratedModel,
    name: str,
    key: str,
    build: Callable[[], ca.Function],
    source: Path,
    options: dict[str, Any] | None = None,
    flags: tuple[str, ...] = C_FLAGS,
) -> ca.Function:
    """Load the compiled ``name`` for ``model``, generating and compiling it if needed.

    Args:
        model: The generated model (its content hash enters the cache key).
        name: Function name, a C identifier.
        key: Anything else the function depends on (domain, sizes, parameters).
        build: Builds the CasADi function when no compiled library is cached.
        source: The Python file defining ``build`` (its text enters the cache key).
        options: Options of ``casadi.external`` (e.g. ``{"enable_fd": True}`` where an
            integrator asks for derivatives it will not use).
        flags: Compiler flags (:data:`modelgen.compiler.C_FLAGS` or ``LARGE_FUNCTION_FLAGS``).

    Returns:
        A ``casadi.external`` loaded by explicit path from ``<package>/_build``
        (:func:`modelgen.compiler.casadi_library`).
    """
    full_key = model.meta["hash"] + source.read_text() + key
    return casadi_library(model.package_dir, name, build, full_key, flags, options)
