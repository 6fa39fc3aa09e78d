"""Model-independent BMI synthesis (paper section 5: eqs. 35-44, Theorem 2).

Nothing here knows about robots: the robot design that drives this engine with true
Jacobians of an orbit is :mod:`synth.design`. The subpackage offers:

* :func:`bmi_step`: one local BMI step (41)-(44) in ``(Delta, W)`` jointly. Given
  ``A0`` ``(n, n)``, sensitivities ``dA`` ``(p, n, n)`` and the current weight ``W0``, it
  finds the ``Delta`` and ``W`` (``I <= W <= kappa I``) of least certified rate of
  ``A0 + sum Delta_k dA_k`` by convex-concave SDPs (cvxpy + Clarabel, one DPP problem
  per shape, bisection on the rate), with a trust region, an optional linear constraint
  and an optional gauge basis. Every solution is rechecked in numpy and the result is a
  :class:`BMIStep`.
* :func:`iterate`: Steps 1-3 over caller-supplied ``jacobian(theta)`` and
  ``sensitivities(theta)`` callables. It recomputes the true Jacobian after every step,
  accepts or rejects steps in a trust region on the certified rate of the true Jacobian
  (a bound on ``rho`` and on the transient, ``||A^k|| <= sqrt(kappa) rate^k``), and
  returns an :class:`IterationResult`.
* :func:`trace_rate`: the trace-certified rate ``gamma_kappa(A) = min {gamma : tr W_gamma
  <= kappa}`` (Stein ``W_gamma``), smooth in ``A``, with its gradient along ``dA`` and a
  certificate ``I <= W <= kappa I`` (:mod:`synth.synthesis.trace`); the design minimises
  it by BFGS (:mod:`synth.synthesis.nonsmooth`).
* :func:`certify`: Theorem 2's convex-hull LP and a direct Lyapunov check of the true
  final Jacobian. It returns a :class:`Certificate`.
* :func:`periodic_lqr`, :func:`periodic_lmi`, :func:`smallest_rate`: state feedback for a
  periodic discrete-time system (a biped's step-to-step updates): the periodic Riccati
  baseline and an LMI design certifying a rate, a transient bound and an input-bound
  region, rechecked in numpy (:mod:`synth.synthesis.periodic`).
* :mod:`synth.synthesis.settings`: the transient cap ``KAPPA`` and the default solver
  options, importable without a solver.

The names are loaded on first use, so importing :mod:`synth.synthesis.settings` (as the
option and file-format modules do) loads neither cvxpy nor Clarabel.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Module -> the public names it defines (loaded on first use, PEP 562).
_MODULES: dict[str, tuple[str, ...]] = {
    "synth.synthesis.bmi": (
        "BMIStep",
        "bmi_step",
        "certified_rate",
        "certified_weight",
        "transient_bound",
        "check_step",
        "fit_lyapunov_W",
        "sensitivity_basis",
        "spectral_radius",
    ),
    "synth.synthesis.iteration": ("IterationRecord", "IterationResult", "iterate"),
    "synth.synthesis.certificates": ("Certificate", "certify", "hull_distance", "lyapunov_rate"),
    "synth.synthesis.trace": ("TraceRate", "trace_rate", "trace_weight"),
    "synth.synthesis.periodic": (
        "ImpulseBounds",
        "PeriodicCheck",
        "PeriodicLMI",
        "PeriodicLQR",
        "check_periodic",
        "closed_loop",
        "impulse_bounds",
        "monodromy",
        "periodic_lmi",
        "periodic_lqr",
        "smallest_rate",
    ),
}
_EXPORTS = {name: module for module, names in _MODULES.items() for name in names}

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Load a public name from its module on first use."""
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = globals()[name] = getattr(importlib.import_module(_EXPORTS[name]), name)
    return value
