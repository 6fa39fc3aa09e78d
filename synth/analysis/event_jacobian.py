r"""Linearization of the step-to-step map with event-based curve updates: A_d and B_d.

The step of domain ``d`` starts at a post-impact state ``x`` with its phase curve
corrected by ``beta`` (:class:`synth.control.event.EventBasis`: ``C_d + G_d beta``, ``G_d =
dC/dbeta``) and ends at the next domain's post-impact state ``P_d(x, beta)``. At the
orbit's post-impact state ``x*_d`` and ``beta = 0``,

    P_d(x*_d + dx, beta) = x*_{d+1} + A_d dx + B_d beta + O(|dx|^2 + |beta|^2),

    A_d = D_d Pi_d Phi_d(T_d),    B_d = D_d Pi_d Phi_beta,d(T_d),

with ``Phi_beta,d`` the variational equation's parameter columns, ``Phi_beta' = J
Phi_beta + (df_cl/dC) G_d``, ``Phi_beta(0) = 0``, integrated with ``x`` and ``Phi`` by the
CVODES route (:func:`synth.analysis.reference.curve_parameter_jacobians`). The saltation
``Pi_d`` and the impact Jacobian ``D_d`` are those of ``A_d``: the guard depends on ``x``
only, so ``beta`` moves the impact time exactly as a state perturbation that reaches the
same pre-impact state would. The correction vanishes at the step's start, so ``x*_d`` is
a start state for every ``beta``.

Over a stride ``d = 0 .. N-1`` (:meth:`EventJacobian.stride_matrices`)

    x_{k+N} - x*_0 = A (x_k - x*_0) + B (beta_0, ..., beta_{N-1}),
    A = A_{N-1} ... A_0,    B = [A_{N-1} ... A_1 B_0, ..., A_{N-1} B_{N-2}, B_{N-1}].

States are full coordinates ``(n_x,)`` (rad, rad/s), each in its own domain's labelling;
``beta`` in rad.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.analysis.jacobians import StateJacobian
from synth.analysis.reference import VARIATIONAL_TOL, curve_parameter_jacobians
from synth.control.event import EventBasis
from synth.control.virtual_constraints import VirtualConstraintController
from synth.cycle import domain_cycle
from synth.errors import InvalidInput
from synth.spectra import eigenvalues

__all__ = ["EventJacobian", "event_jacobian", "pbh_singular_values"]

Array = np.ndarray


@dataclass(frozen=True, eq=False)
class EventJacobian:
    """Per-step ``A_d`` and ``B_d`` of the event-updated loop at its orbit.

    Attributes:
        domains: The cycle, in order.
        A: ``A_d = D_d Pi_d Phi_d(T_d)`` ``(n_x, n_x)`` of each step.
        B: ``B_d = dP_d/dbeta`` ``(n_x, m_beta)`` of each step.
        starts: ``x*_d``, the post-impact state at the start of each step ``(n_x,)``.
        step_times: ``T_d`` of each step, s.
        state: The state-feedback Jacobian of the same integration (``factors`` are
            ``A``; its ``P`` is the stride map ``A``; ``end_error`` its accuracy check).
    """

    domains: tuple[str, ...]
    A: tuple[Array, ...]
    B: tuple[Array, ...]
    starts: tuple[Array, ...]
    step_times: tuple[float, ...]
    state: StateJacobian

    @property
    def start_states(self) -> dict[str, Array]:
        """``{domain: x*_d}`` (as :class:`synth.control.event.EventUpdate` takes them)."""
        return dict(zip(self.domains, self.starts, strict=True))

    def stride_matrices(self) -> tuple[Array, Array]:
        """The lifted stride map ``(A, B)``: ``(n_x, n_x)`` and ``(n_x, N m_beta)``.

        ``B``'s column blocks are the steps' ``beta_d`` in cycle order (module docstring).
        """
        A = np.eye(self.A[0].shape[0])
        blocks: list[Array] = []
        for A_d, B_d in zip(self.A, self.B, strict=True):
            blocks = [A_d @ b for b in blocks] + [B_d]
            A = A_d @ A
        return A, np.hstack(blocks)

    @cached_property
    def eigenvalues(self) -> Array:
        """Eigenvalues of the stride map ``A`` (full state) by decreasing modulus."""
        return eigenvalues(self.stride_matrices()[0])


def event_jacobian(
    model: GeneratedModel,
    controller: VirtualConstraintController,
    domain: str,
    x0: Any,
    basis: EventBasis,
    tol: float = VARIATIONAL_TOL,
    compiled: bool = False,
    step_times: Any = None,
) -> EventJacobian:
    """``A_d`` and ``B_d`` of every step of the cycle from the fixed point ``x0``.

    Args:
        model: A ``GeneratedModel``.
        controller: The nominal controller (the orbit's curves; any xi and gains).
        domain: First domain of the cycle.
        x0: Post-impact fixed point of ``domain`` ``(n_x,)`` (rad, rad/s).
        basis: The curve corrections; its cycle must be the cycle from ``domain``.
        tol: ``reltol = abstol`` of CVODES on the variational equations.
        compiled: Compiled fields (:func:`synth.analysis.reference.compiled_field`).
        step_times: ``T_d`` of each step (s), e.g. ``orbit.step_times``; default: an
            event-located nominal simulation.

    Raises:
        InvalidInput: The basis is for another cycle or model (one line).
    """
    cycle = tuple(domain_cycle(model, domain))
    if basis.cycle != cycle or basis.model.meta["hash"] != model.meta["hash"]:
        raise InvalidInput(
            f"{model.name}: the event basis is for the cycle {basis.cycle} of "
            f"{basis.model.name}, not {cycle}"
        )
    directions = {d: basis.directions(d, controller.curves[d].coefficients.shape[1]) for d in cycle}
    state, B, starts = curve_parameter_jacobians(
        model, controller, domain, x0, directions, tol, compiled, step_times
    )
    return EventJacobian(
        domains=cycle,
        A=state.factors,
        B=B,
        starts=starts,
        step_times=state.step_times,
        state=state,
    )


def pbh_singular_values(A: Array, B: Array, floor: float = 1e-6) -> list[tuple[complex, float]]:
    """PBH test of ``(A, B)``: ``sigma_min([A - lam I, B])`` for each eigenvalue ``lam``.

    A mode ``lam`` is controllable iff the value is positive; its size says how much
    input the mode needs (relative to ``B``'s scale). Eigenvalues with ``|lam| <= floor``
    (the flow direction, modes the zero dynamics remove) are left out.

    Returns:
        ``(lam, sigma_min)`` pairs by decreasing ``|lam|``.
    """
    n = A.shape[0]
    out = []
    for lam in eigenvalues(A):
        if abs(lam) > floor:
            M = np.hstack([A - lam * np.eye(n), B])
            out.append((complex(lam), float(np.linalg.svd(M, compute_uv=False)[-1])))
    return out
