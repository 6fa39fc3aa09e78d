"""Periodic gaits: trajectory optimization, gait files and exact closed-loop orbits.

- :mod:`synth.gaits.optimization`: gait optimization with IPOPT: initial guess, the
  effort and CMT phases, re-integration of the result.
- :mod:`synth.gaits.transcription`: the Hermite-Simpson NLP (contact, friction,
  clearance, transversal guard, cost of mechanical transport) and its failure diagnosis.
- :mod:`synth.gaits.gait`: the stored gait file format.
- :mod:`synth.gaits.closed_loop`: multiple-shooting Newton for the closed-loop orbit,
  q*(tau) re-interpolated from it so that it holds for every xi (Assumption 4), and the
  orbit's two exactness measures.
- :mod:`synth.gaits.orbit`: the orbit value type and its file.
- :mod:`synth.gaits.phase`: the phasing variable along a trajectory and q*(tau).
"""
