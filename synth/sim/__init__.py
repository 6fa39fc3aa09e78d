"""Hybrid simulation: event-driven integration with impacts, disturbances, the Poincaré map.

- :mod:`synth.sim.hybrid`: ``simulate`` over the domains of a generated model, and the
  one-line errors of :mod:`synth.errors` when the walk fails.
- :mod:`synth.sim.routes`: the two routes that integrate a continuous phase for it
  (``solve_ivp``, the reference, and the compiled stepper), chosen once per call.
- :mod:`synth.sim.contact`: the stance-foot contact checks and statistics of a step.
- :mod:`synth.sim.records`: what a run returns: the ``Simulation`` and its per-step
  records (impact time, clearance, normal force, friction ratio, dense trajectory).
- :mod:`synth.sim.batch`: ``simulate_batch``, many simulations on threads.
- :mod:`synth.sim.stepper`: the compiled route: scipy's DOP853 and the closed-loop field
  in one C library, one call per continuous phase; :mod:`synth.sim.loops` packs each
  closed loop (field, guard, contact probe) for it.
- :mod:`synth.sim.disturbance`: forces on a point or the centre of mass over a window.
- :mod:`synth.sim.poincare_map`: the stride map on a section, its finite-difference
  Jacobian and Newton fixed points.
"""
