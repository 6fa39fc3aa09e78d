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
"""
