r"""Robot design: controller and observer synthesis on a generated model (paper 5, 6.3-6.5).

This package connects the robot-free BMI engine (:mod:`synth.synthesis`) to a real
orbit. The true Jacobians and sensitivities come from one
:class:`~synth.analysis.linearization.OrbitLinearization` (``A11(xi)``, ``A22(eta)``,
:mod:`synth.analysis.sensitivity`); every iteration recomputes the true Jacobian at the
new parameters together with its collocation error estimate, and when that estimate
exceeds the tolerance the mesh is prepared again at the new parameters.

One module per job:

* :mod:`~synth.design.options`: :class:`ControllerOptions`, :class:`ObserverOptions`
  and the design's constants (targets, caps, tolerances, solver options).
* :mod:`~synth.design.feedback`: the gauge-invariant feedback measure
  ``max ||du/dx||_2`` over the orbit and its linearized cap.
* :mod:`~synth.design.controller`: the output matrices ``H`` (``xi``): structured
  starting outputs, screening, the gauge-fixed basis, :func:`synthesize_controller`.
* :mod:`~synth.design.observer`: the observer gains (``eta``): the high-gain seed, the
  nonlinear :func:`estimation_error_test` and :func:`largest_passing_start`,
  :func:`synthesize_observer`.
* :mod:`~synth.design.tracking`: what both syntheses share: the true Jacobian of each
  point once, the iteration records, re-preparation, the final certificate.
* :mod:`~synth.design.run`: :func:`design` (both syntheses on one linearization) and
  the CVODES re-check :func:`reference_radius`.
* :mod:`~synth.design.results` and :mod:`~synth.design.settings`: the result files and
  the settings files (``synth/design/builtin/<model>.toml``) of ``synth design``.

**Certificates** (:func:`synth.synthesis.certificates.certify`): Theorem 2's hull LP
over the linear models of the accepted steps, and the direct Lyapunov rate of the final
true Jacobian with the last ``W``. An infeasible BMI step stops a synthesis with one
line (:class:`~synth.errors.BMIInfeasible`) naming the model, the synthesis, the
iteration and why.

The names are loaded on first use: reading a design file
(:mod:`~synth.design.results`) or its options loads no solver, so a process that only
simulates a stored design (a Dask worker of the robustness study) never imports cvxpy.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Module -> the public names it defines (loaded on first use, PEP 562).
_MODULES: dict[str, tuple[str, ...]] = {
    "synth.design.options": (
        "CONTINUATION_FACTOR",
        "CONTROLLER_TARGET",
        "DESIGN_COLLOCATION_TOL",
        "DESIGN_SOLVER_OPTIONS",
        "FEEDBACK_GAIN_FACTOR",
        "FEEDBACK_LINEAR_MARGIN",
        "FEEDBACK_ROWS",
        "OBSERVER_REDUCTION",
        "OBSERVER_START_TOL",
        "OBSERVER_STRUCTURES",
        "OBSERVER_TEST_STEPS",
        "OBSERVER_TARGET",
        "OBSERVER_TARGET_NO_YAW",
        "MODULO_YAW_SETS",
        "REFERENCE_RTOL",
        "SEED_BANDWIDTH",
        "ControllerOptions",
        "ObserverOptions",
    ),
    "synth.design.feedback": ("feedback_gains", "feedback_measure", "feedback_constraint"),
    "synth.design.controller": (
        "structured_outputs",
        "Screening",
        "screen_outputs",
        "gauge_fixed_basis",
        "synthesize_controller",
    ),
    "synth.design.observer": (
        "seed_observer_gains",
        "estimation_error_test",
        "largest_passing_start",
        "synthesize_observer",
    ),
    "synth.design.tracking": ("Point", "Tracker"),
    "synth.design.run": ("design", "reference_radius"),
    "synth.design.results": (
        "DesignResult",
        "SynthesisResult",
        "save_result",
        "load_result",
        "controller_from_result",
        "observer_from_result",
        "modulo_yaw_observer_from_result",
    ),
    "synth.design.settings": ("DesignSettingsError", "load_settings", "settings_for"),
}
_EXPORTS = {name: module for module, names in _MODULES.items() for name in names}

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Load a public name from its module on first use."""
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = globals()[name] = getattr(importlib.import_module(_EXPORTS[name]), name)
    return value
