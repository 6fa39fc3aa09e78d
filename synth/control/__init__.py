"""Feedback laws: virtual constraints (eq. 7), observers (eq. 5) and their compiled loops.

- :mod:`synth.control.virtual_constraints`: z = H (q - q*(tau)), the input-output
  linearizing controller with its settling gains, compiled closed loops.
- :mod:`synth.control.observer`: IMU measurement models, the high-gain observer and the
  augmented plant + observer loop with estimate resets at impacts.
- :mod:`synth.control.loops`: the loops packed for the compiled stepper (field, guard, probe).
- :mod:`synth.control.compiled`: CasADi functions compiled and cached beside the model.
"""
