"""Errors that modelgen reports to users as one line (the CLI exits with code 2)."""

from __future__ import annotations

__all__ = ["HzdsynthError", "ModelgenError", "SpecError", "BuildError"]


class HzdsynthError(Exception):
    """Base class of every user-facing error of the project (modelgen and synth).

    Its message is one line naming the model, domain, file or field at fault; the CLIs
    print it and exit with code 2.
    """


class ModelgenError(HzdsynthError):
    """Base class of the user-facing errors of modelgen."""


class SpecError(ModelgenError):
    """A robot description is malformed or inconsistent.

    The message always names the file, the field and the problem, e.g.
    ``biped3d.toml: bodies[2].mass: must be >= 0, got -1.0``.
    """

    def __init__(self, source: str, field: str, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        super().__init__(f"{source}: {field}: {problem}")


class BuildError(ModelgenError):
    """Emission or compilation of a generated package failed."""
