"""Model-independent BMI synthesis (paper section 5: eqs. 35-44, Theorem 2).

Nothing here knows about robots: the robot design that drives this engine with true
Jacobians of an orbit is :mod:`synth.design`. The subpackage offers:

* :func:`bmi_step`: one local BMI step (41)-(44). Given ``A0`` ``(n, n)`` and
  sensitivities ``dA`` ``(p, n, n)``, it finds ``Delta`` such that
  ``A0 + sum Delta_k dA_k`` is Schur, using alternating convex SDPs (cvxpy + Clarabel,
  DPP problems built once) with a trust region, an optional linear constraint and an
  optional gauge basis. It runs in mode ``"beta"`` (spectral-radius bound) or
  ``"gamma"`` (the paper's decay rate). Every solution is rechecked in numpy and the
  result is a :class:`BMIStep`.
* :func:`iterate`: Steps 1-3 over caller-supplied ``jacobian(theta)`` and
  ``sensitivities(theta)`` callables. It recomputes the true Jacobian after every step,
  accepts or rejects steps in a trust region, and returns an :class:`IterationResult`.
* :func:`certify`: Theorem 2's convex-hull LP and a direct Lyapunov check of the true
  final Jacobian. It returns a :class:`Certificate`.
"""

from synth.synthesis.bmi import (
    BMIStep,
    Mode,
    bmi_step,
    check_step,
    fit_lyapunov_W,
    sensitivity_basis,
    spectral_radius,
)
from synth.synthesis.certificates import Certificate, certify, hull_distance, lyapunov_rate
from synth.synthesis.iteration import IterationRecord, IterationResult, iterate

__all__ = [
    "BMIStep",
    "Mode",
    "bmi_step",
    "check_step",
    "fit_lyapunov_W",
    "sensitivity_basis",
    "spectral_radius",
    "IterationRecord",
    "IterationResult",
    "iterate",
    "Certificate",
    "certify",
    "hull_distance",
    "lyapunov_rate",
]
