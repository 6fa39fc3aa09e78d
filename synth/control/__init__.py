"""Feedback laws: virtual constraints (eq. 7) and observers (eq. 5), as immutable values.

- :mod:`synth.control.virtual_constraints`: z = H (q - q*(tau)), the input-output
  linearizing controller with its settling gains, compiled closed loops.
- :mod:`synth.control.observer`: IMU measurement models, the high-gain observer and the
  augmented plant + observer loop with estimate resets at impacts.
- :mod:`synth.control.event`: event-based updates of the phase curves at each step's
  start (a basis of corrections, the bounded law beta = c K (x - x*)).
- :mod:`synth.control.feedback`: the :class:`Controller` protocol the simulator and the
  analysis take.
- :mod:`synth.control.compiled`: CasADi functions compiled and cached beside the model.
"""
