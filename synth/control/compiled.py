"""CasADi functions of synth compiled beside their model, through modelgen's one compile path."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import casadi as ca

from modelgen.compiler import C_FLAGS, casadi_libraries
from modelgen.runtime import GeneratedModel

__all__ = ["EXPRESSION_SOURCES", "compiled_function", "compiled_functions"]

#: The modules whose CasADi expressions a compiled synth function may contain (the
#: virtual constraints and their phase curves, the observer): their text is part of
#: every cache key, so a change to a shared expression rebuilds every library using it.
EXPRESSION_SOURCES: tuple[Path, ...] = tuple(
    Path(__file__).with_name(name) for name in ("virtual_constraints.py", "observer.py")
)


def compiled_functions(
    model: GeneratedModel,
    functions: Sequence[tuple[str, str, Callable[[], ca.Function]]],
    source: Path,
    options: dict[str, Any] | None = None,
    flags: tuple[str, ...] = C_FLAGS,
) -> list[ca.Function]:
    """Load compiled functions for ``model``, generating and compiling the missing ones.

    The missing ones compile at once, one compiler per core (e.g. every domain of a model:
    a walk or a linearization needs them all).

    Args:
        model: The generated model (its content hash enters the cache key).
        functions: ``(name, key, build)`` each: the function name (a C identifier),
            anything else it depends on (domain, sizes, parameters), and a callable that
            builds the CasADi function when no compiled library is cached.
        source: The Python file defining the builds (its text enters the cache key, with
            :data:`EXPRESSION_SOURCES`).
        options: Options of ``casadi.external`` (e.g. ``{"enable_fd": True}`` where an
            integrator asks for derivatives it will not use).
        flags: Compiler flags (:data:`modelgen.compiler.C_FLAGS` or ``LARGE_FUNCTION_FLAGS``).

    Returns:
        One ``casadi.external`` per entry, loaded by explicit path from
        the package's build folder (:func:`modelgen.locations.build_dir`;
        :func:`modelgen.compiler.casadi_libraries`).
    """
    texts = [p.read_text() for p in dict.fromkeys((*EXPRESSION_SOURCES, source))]
    common = model.meta["hash"] + "".join(texts)
    entries = [(name, build, common + key) for name, key, build in functions]
    return casadi_libraries(model.package_dir, entries, flags, options)


def compiled_function(
    model: GeneratedModel,
    name: str,
    key: str,
    build: Callable[[], ca.Function],
    source: Path,
    options: dict[str, Any] | None = None,
    flags: tuple[str, ...] = C_FLAGS,
) -> ca.Function:
    """:func:`compiled_functions` of one function."""
    return compiled_functions(model, [(name, key, build)], source, options, flags)[0]
