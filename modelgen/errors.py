"""Errors that modelgen reports to users as one line (the CLI exits with code 2)."""

from __future__ import annotations

__all__ = [
    "HzdsynthError",
    "ModelgenError",
    "SpecError",
    "BuildError",
    "OutputError",
    "UnknownName",
    "UnknownDomain",
    "UnknownPoint",
    "ShapeError",
]


class HzdsynthError(Exception):
    """Base class of every user-facing error of the project (modelgen and synth).

    Its message is one line naming the model, domain, file or field at fault; the CLIs
    print it and exit with code 2.
    """


class ModelgenError(HzdsynthError):
    """Base class of the user-facing errors of modelgen."""


class SpecError(ModelgenError):
    """A robot description is malformed or inconsistent.

    The message always names the file (its full path), the field and the problem, e.g.
    ``/home/me/robots/biped3d.toml: bodies[2].mass: must be >= 0, got -1.0``.
    """

    def __init__(self, source: str, field: str, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        super().__init__(f"{source}: {field}: {problem}")


class BuildError(ModelgenError):
    """Emission or compilation of a generated package failed."""


class OutputError(ModelgenError):
    """An output folder cannot receive results: a file, not writable (one line naming it)."""


class UnknownName(ModelgenError, KeyError):
    """A generated model was asked for a name it does not have (domain, contact point).

    Also a ``KeyError``, so code that caught the bare lookup error keeps working; the
    message is one line naming the model, the name and the valid names.
    """

    kind = "name"

    def __init__(self, model: str, name: str, valid: tuple[str, ...] | list[str]) -> None:
        self.model = model
        self.name = name
        self.valid = tuple(valid)
        super().__init__(f"{model}: unknown {self.kind} {name!r} (valid: {', '.join(valid)})")

    def __str__(self) -> str:
        return str(self.args[0])  # not KeyError's repr of the message


class UnknownDomain(UnknownName):
    """A per-domain runtime function was given a domain the model does not have."""

    kind = "domain"


class UnknownPoint(UnknownName):
    """A contact-point function was given a point that is no stance or swing foot."""

    kind = "contact point"


class ShapeError(ModelgenError, ValueError):
    """An argument of a generated function has the wrong number of elements.

    Also a ``ValueError`` (what numpy raised before). The message names the function,
    the argument and the expected shape.
    """
