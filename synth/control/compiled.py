"""CasADi functions of synth compiled beside their model, through modelgen's one compile path."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import casadi as ca

from modelgen.compiler import C_FLAGS, casadi_library
from modelgen.runtime import GeneratedModel

__all__ = ["EXPRESSION_SOURCES", "compiled_function"]

#: The modules whose CasADi expressions a compiled synth function may contain (the
#: virtual constraints and their phase curves, the observer): their text is part of
#: every cache key, so a change to a shared expression rebuilds every library using it.
EXPRESSION_SOURCES: tuple[Path, ...] = tuple(
    Path(__file__).with_name(name) for name in ("virtual_constraints.py", "observer.py")
)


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
        source: The Python file defining ``build`` (its text enters the cache key, with
            :data:`EXPRESSION_SOURCES`).
        options: Options of ``casadi.external`` (e.g. ``{"enable_fd": True}`` where an
            integrator asks for derivatives it will not use).
        flags: Compiler flags (:data:`modelgen.compiler.C_FLAGS` or ``LARGE_FUNCTION_FLAGS``).

    Returns:
        A ``casadi.external`` loaded by explicit path from ``<package>/_build``
        (:func:`modelgen.compiler.casadi_library`).
    """
    texts = [p.read_text() for p in dict.fromkeys((*EXPRESSION_SOURCES, source))]
    full_key = model.meta["hash"] + "".join(texts) + key
    return casadi_library(model.package_dir, name, build, full_key, flags, options)
