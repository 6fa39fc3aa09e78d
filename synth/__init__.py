"""synth: from a generated hybrid model to a stabilizing controller and observer.

The package follows the pipeline of Akbari Hamed & Gregg; each subpackage is one stage:

- :mod:`synth.sim`: event-driven hybrid simulation with rigid impacts, disturbances, the
  Poincaré map, its finite-difference Jacobian and fixed points.
- :mod:`synth.control`: virtual-constraint controllers (eq. 7) and observers (eq. 5),
  immutable values whose parameters change only through ``with_parameters`` /
  ``with_gains``; their closed loops are compiled beside the model.
- :mod:`synth.gaits`: gait optimization (IPOPT), gait files and the exact closed-loop
  orbit that holds for every output matrix (Assumption 4).
- :mod:`synth.analysis`: Theorem 1's Poincaré-map Jacobian (fast collocation route and
  CVODES reference route), sensitivities (eqs. 35-36) and structure checks.
- :mod:`synth.synthesis`: the robot-free iterative BMI engine (§5) with numpy-checked
  certificates.
- :mod:`synth.design`: the robot design on that engine: controller (output matrices) and
  observer (gains) synthesis on a stored orbit, result and settings files.
- :mod:`synth.experiments`: the paper's sec. 6 walks, their metrics and figures, and the
  per-stride contraction of a state feedback.

Conventions: functions take ``(model, controller, domain, x0, ...)`` in that order; units
are rad, rad/s, s, N, N m; every user-facing error is a :class:`synth.errors.SynthError`
(a :class:`modelgen.errors.HzdsynthError`) with a one-line message naming the model,
domain, file or field at fault.

Everything a user needs is importable from here (``from synth import simulate,
load_orbit, OrbitLinearization``); the names are loaded lazily, so ``import synth`` costs
nothing until one is used.
"""

from __future__ import annotations

import importlib
from typing import Any

#: Public name -> the module that defines it.
_EXPORTS: dict[str, str] = {
    # hybrid cycle and simulation
    "domain_cycle": "synth.cycle",
    "stride_mirror": "synth.cycle",
    "Section": "synth.cycle",
    "simulate": "synth.sim.hybrid",
    "simulate_batch": "synth.sim.batch",
    "Disturbance": "synth.sim.disturbance",
    "poincare_map": "synth.sim.poincare_map",
    "fd_jacobian": "synth.sim.poincare_map",
    "fixed_point": "synth.sim.poincare_map",
    # controllers and observers
    "Controller": "synth.control.feedback",
    "VirtualConstraintController": "synth.control.virtual_constraints",
    "PhaseCurve": "synth.control.virtual_constraints",
    "IMU_BODIES": "synth.control.observer",
    "MeasurementModel": "synth.control.observer",
    "Observer": "synth.control.observer",
    "ObserverGains": "synth.control.observer",
    "high_gain_observer": "synth.control.observer",
    # gaits and orbits
    "optimize_gait": "synth.gaits.optimization",
    "Gait": "synth.gaits.gait",
    "load_gait": "synth.gaits.gait",
    "GaitOptions": "synth.gaits.options",
    "ClosedLoopOrbit": "synth.gaits.orbit",
    "closed_loop_orbit": "synth.gaits.closed_loop",
    "load_orbit": "synth.gaits.orbit",
    "save_orbit": "synth.gaits.orbit",
    # Theorem 1 and the sensitivities
    "OrbitLinearization": "synth.analysis.linearization",
    "controller_sensitivity": "synth.analysis.sensitivity",
    "observer_sensitivity": "synth.analysis.sensitivity",
    "observer_gains": "synth.analysis.sensitivity",
    "observer_parameter_maps": "synth.analysis.sensitivity",
    "controller_parameter_maps": "synth.analysis.sensitivity",
    # experiments
    "walk": "synth.experiments.walks",
    "velocity_error_walk": "synth.experiments.paper",
    "push_walk": "synth.experiments.paper",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Load a public name from its module on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'synth' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
