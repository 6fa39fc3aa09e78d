"""Linear analysis of the closed-loop orbit: Theorem 1's Jacobian and its sensitivities.

- :mod:`synth.analysis.reference`: the reference route, variational equations by CVODES
  with saltation matrices (slow, independent; used to check the fast route).
- :mod:`synth.analysis.collocation`: Gauss-Legendre propagators of Phi' = J(t) Phi with
  exact derivatives and mesh refinement.
- :mod:`synth.analysis.linearization`: the orbit tabulated once, then A11(xi), A22(L) and
  the augmented A in milliseconds.
- :mod:`synth.analysis.kernels`: how each domain's matrices are computed (compiled,
  batched numpy and reference kernels of the same scheme).
- :mod:`synth.analysis.compiled`: the augmented A's per-step work in one C call per
  domain (templates/c/augmented_steps.c.jinja).
- :mod:`synth.analysis.sensitivity`: dA11/dxi and dA22/deta (eqs. 35-36).
- :mod:`synth.analysis.event_jacobian`: per-step A_d and B_d = dP_d/dbeta of the
  event-based curve updates (parameter columns of the CVODES route).
- :mod:`synth.analysis.structure`: Theorem 1 and Proposition 1 checks.
"""
