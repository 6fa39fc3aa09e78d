"""Errors of the hybrid simulator (one line naming the domain and time) and of Newton.

Every error is a :class:`HybridSimulationError` (a ``RuntimeError``) carrying the model
name, the domain, the time ``t`` (s) at which the problem was found and, when known,
the state ``x`` there, so that callers can react programmatically as well as print::

    compass: domain 'stance', t = 0.512 s: stance-foot normal force -3.2 N < 0 ...
"""

from __future__ import annotations

from typing import Any

import numpy as np

from modelgen.errors import HzdsynthError

__all__ = [
    "SynthError",
    "InvalidInput",
    "SynthesisError",
    "BMIInfeasible",
    "HybridSimulationError",
    "GuardNotReached",
    "FootScuff",
    "ContactInfeasible",
    "IntegrationFailed",
    "FixedPointNotConverged",
]


class SynthError(HzdsynthError):
    """Base class of synth's user-facing errors: one line naming model, domain or file."""


class InvalidInput(SynthError, ValueError):
    """An argument of a synth function is malformed (names the model, domain or field)."""


class HybridSimulationError(SynthError, RuntimeError):
    """Base class of the simulator's errors.

    Args:
        model: Model name (e.g. ``"compass"``).
        domain: Domain in which the problem occurred.
        t: Time of the problem, s (absolute simulation time).
        problem: What went wrong, one line, no trailing period.
        x: State ``(n_x,)`` at ``t`` if known.
    """

    def __init__(
        self, model: str, domain: str, t: float, problem: str, x: Any | None = None
    ) -> None:
        self.model = model
        self.domain = domain
        self.t = float(t)
        self.problem = problem
        self.x = None if x is None else np.array(x, dtype=float)
        super().__init__(f"{model}: domain {domain!r}, t = {self.t:.9g} s: {problem}")


class GuardNotReached(HybridSimulationError):
    """No impact occurred within ``max_step_time`` of the start of the step."""


class FootScuff(HybridSimulationError):
    """The swing foot reached the ground (s = 0) without a transversal descent (sigma >= 0).

    Raised for a tangential touch (a local minimum of the swing-foot height at the
    ground) or a touchdown slower than the simulator's ``min_impact_speed``: the rigid
    impact model and the Poincare map both need a transversal crossing of the guard.
    """


class ContactInfeasible(HybridSimulationError):
    """The stance-foot contact would break: negative normal force or friction exceeded.

    Also raised for an impact whose normal impulse is not positive (the ground would
    have to pull the foot) or violates the friction cone.
    """


class IntegrationFailed(HybridSimulationError):
    """``scipy.integrate.solve_ivp`` failed (e.g. the step size became too small)."""


class FixedPointNotConverged(SynthError, RuntimeError):
    """Newton's method on the Poincare map (or its section chart) did not converge."""


class SynthesisError(SynthError):
    """The BMI synthesis cannot proceed (bad input, a failed certificate check)."""


class BMIInfeasible(SynthesisError):
    """A BMI step found no feasible point (e.g. all sensitivities vanish)."""
