r"""Poincare map on the post-impact surface, its fixed points and finite-difference Jacobian.

For a cyclic domain sequence ``v_0 -> v_1 -> ... -> v_0`` (the compass has the single
domain ``stance``), the Poincare map takes a post-impact state ``x+`` of ``v_0`` (in
``v_0``'s coordinates), simulates one full cycle with :func:`synth.sim.hybrid.simulate` and
returns the post-impact state at which the cycle closes:

    P(x) = Delta(phi(T(x), x)),    T(x) = time to the impact.

The section is the post-impact surface ``Sigma = {x : s_v0(q) = 0}`` (the new swing foot
is the old stance foot, on the ground); ``P`` is evaluated on a neighbourhood of it in
the full state space as well (the time to impact is smooth there).

Jacobians are **central finite differences** of ``P`` (:func:`fd_jacobian`), step
``eps`` (default ``FD_EPS = 1e-5`` in rad, rad/s): with DOP853 at ``rtol = atol = 1e-12``
the integration error of ``P`` is ~1e-12, giving a round-off part ~1e-12 / eps ~ 1e-7
and a truncation part ~eps^2 |P'''| ~ 1e-9 in the Jacobian. The analytic Jacobian from
the variational equations is :mod:`synth.analysis`; this map is its independent check.

Eigenvalues of the full ``(n_x, n_x)`` Jacobian at a fixed point ``x*``: ``DP`` maps onto
the tangent space of ``Sigma`` (rank <= n_x - 1) and vanishes on the flow direction,
``DP f(x*) = 0`` (starting later on the same orbit reaches the same impact), so one
eigenvalue is 0 (to finite-difference accuracy) with eigenvector ``f(x*)``; the other
``n_x - 1`` are the eigenvalues of the Poincare map restricted to ``Sigma``.

Fixed points (:func:`fixed_point`) are found by Newton's method on ``P`` restricted to
``Sigma``: one position coordinate ``q_j`` (``dependent``) is eliminated by solving
``s(q) = 0`` for it (scalar Newton with ``ds/dq_j`` from ``model.J_swing``); the remaining
``n_x - 1`` coordinates ``z`` parameterise the section. For the compass (``s = cos th1 -
cos(th1 + th2)``) the default choice is ``th1`` (largest ``|ds/dq_j|``), so ``z = (th2,
dth1, dth2)`` and ``th1 = -th2 / 2`` on the branch of heel-strike states; Newton solves
``z - pi(P(psi(z))) = 0`` with a central-difference Jacobian (``2 (n_x - 1)`` simulations
per iteration), stopping when ``||P(x) - x||_inf <= tol``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.control.feedback import Controller
from synth.cycle import Section, domain_cycle
from synth.errors import FixedPointNotConverged
from synth.sim.hybrid import simulate
from synth.sim.records import Simulation, StepRecord
from synth.spectra import eigenvalues

__all__ = [
    "FD_EPS",
    "FixedPoint",
    "poincare_simulation",
    "poincare_map",
    "fd_jacobian",
    "fixed_point",
]

Array = np.ndarray

#: Default central-difference step for Poincare-map Jacobians (rad, rad/s); see the
#: module docstring for the error balance.
FD_EPS = 1e-5


def poincare_simulation(
    model: GeneratedModel,
    controller: Controller | None,
    domain: str,
    x: Any,
    p: Any = None,
    **sim: Any,
) -> Simulation:
    """Simulate one full domain cycle from the post-impact state ``x``.

    Args:
        model: A ``GeneratedModel``.
        controller: The feedback (see :func:`synth.sim.hybrid.simulate`), or ``None``.
        domain: First domain of the cycle.
        x: Post-impact state ``(n_x,)`` of ``domain`` (or ``(2 n_x,)`` with an observer).
        p: Parameters ``(slope,)`` rad, ``None`` = model default.
        **sim: Further options of :func:`synth.sim.hybrid.simulate`.

    Returns:
        The :class:`~synth.sim.records.Simulation`; its ``x`` is ``P(x)``.
    """
    n = len(domain_cycle(model, domain))
    return simulate(model, controller, domain, x, p=p, steps=n, **sim)


def poincare_map(
    model: GeneratedModel,
    controller: Controller | None,
    domain: str,
    x: Any,
    p: Any = None,
    **sim: Any,
) -> Array:
    """``P(x)``: post-impact state after one domain cycle from post-impact ``x``.

    Arguments as :func:`poincare_simulation`.
    """
    return poincare_simulation(model, controller, domain, x, p, **sim).x


def fd_jacobian(
    model: GeneratedModel,
    controller: Controller | None,
    domain: str,
    x: Any,
    eps: float = FD_EPS,
    p: Any = None,
    **sim: Any,
) -> Array:
    """Central-difference Jacobian ``dP/dx`` at ``x`` in the full state, ``(n, n)``.

    Column ``j`` is ``(P(x + eps e_j) - P(x - eps e_j)) / (2 eps)``; perturbations of
    positions leave the section slightly (``P`` is smooth there). ``2 n`` cycles, with
    ``n = x.size`` (``n_x``, or ``2 n_x`` for a plant with an observer).

    Args:
        model: A ``GeneratedModel``.
        controller: The feedback, or ``None`` (passive, or ``sim``'s own callables).
        domain: First domain of the cycle.
        x: Post-impact state ``(n,)``.
        eps: Difference step (rad, rad/s).
        p: Parameters ``(slope,)`` rad, ``None`` = model default.
        **sim: Further options of :func:`synth.sim.hybrid.simulate`.
    """
    x = np.asarray(x, dtype=float)
    J = np.empty((x.size, x.size))
    for j in range(x.size):
        e = np.zeros(x.size)
        e[j] = eps
        plus = poincare_map(model, controller, domain, x + e, p, **sim)
        minus = poincare_map(model, controller, domain, x - e, p, **sim)
        J[:, j] = (plus - minus) / (2.0 * eps)
    return J


@dataclass(frozen=True, eq=False)
class FixedPoint:
    """A period-one orbit found by :func:`fixed_point`.

    Attributes:
        x: Post-impact state on the orbit ``(n_x,)`` (rad, rad/s).
        residual: ``||P(x) - x||_inf`` at ``x``.
        iterations: Newton iterations taken.
        residuals: Residual before each iteration and at the end.
        period: Duration of the cycle, s.
        section: The chart used for Newton.
        jacobian: Full FD Jacobian ``dP/dx`` at ``x`` ``(n_x, n_x)``.
        eigenvalues: Its eigenvalues, by decreasing modulus (the last ~0, see module).
        reduced_jacobian: Jacobian of the section map ``z -> pi(P(psi(z)))``,
            ``(n_x - 1, n_x - 1)`` (= ``pi DP dpsi/dz``, no extra simulations).
        reduced_eigenvalues: Its eigenvalues, by decreasing modulus.
        steps: The step records of the cycle from ``x``.
    """

    x: Array
    residual: float
    iterations: int
    residuals: tuple[float, ...]
    period: float
    section: Section
    jacobian: Array
    eigenvalues: Array
    reduced_jacobian: Array
    reduced_eigenvalues: Array
    steps: tuple[StepRecord, ...]

    @property
    def stable(self) -> bool:
        """All eigenvalues of the section map inside the unit circle."""
        return bool(np.max(np.abs(self.reduced_eigenvalues)) < 1.0)


def fixed_point(
    model: GeneratedModel,
    controller: Controller | None,
    domain: str,
    x_guess: Any,
    p: Any = None,
    *,
    dependent: int | None = None,
    tol: float = 1e-10,
    max_iter: int = 20,
    eps: float = FD_EPS,
    **sim: Any,
) -> FixedPoint:
    """Period-one fixed point of the Poincare map by Newton's method on the section.

    Args:
        model: A ``GeneratedModel``.
        controller: The feedback, or ``None`` for the passive model.
        domain: First domain of the cycle.
        x_guess: Approximate post-impact state ``(n_x,)``; projected onto the section.
        p: Parameters ``(slope,)`` rad, ``None`` = model default.
        dependent: Position coordinate eliminated by the section (default: largest
            ``|ds/dq_j|`` at the guess; ``th1`` for the compass).
        tol: Required ``||P(x) - x||_inf`` (rad, rad/s).
        max_iter: Newton iterations allowed.
        eps: Central-difference step of the Jacobians (rad, rad/s).
        **sim: Further options of :func:`synth.sim.hybrid.simulate`.

    Returns:
        The :class:`FixedPoint` with the full and reduced FD Jacobians and eigenvalues.

    Raises:
        FixedPointNotConverged: ``tol`` not reached within ``max_iter`` iterations.
        HybridSimulationError: A simulation failed (e.g. the guess falls).
    """
    sec = Section.at(model, domain, x_guess, dependent)
    z = sec.coords(x_guess)
    x = sec.state(z)
    residuals: list[float] = []
    for it in range(max_iter + 1):
        run = poincare_simulation(model, controller, domain, x, p, **sim)
        res = float(np.max(np.abs(run.x - x)))
        residuals.append(res)
        if res <= tol:
            break
        if it == max_iter:
            raise FixedPointNotConverged(
                f"{model.name}: Newton on the Poincare map did not reach ||P(x) - x|| <= "
                f"{tol:g} in {max_iter} iterations (residuals {residuals[-3:]})"
            )
        G = np.empty((z.size, z.size))
        for i in range(z.size):
            e = np.zeros(z.size)
            e[i] = eps
            gp = sec.coords(poincare_map(model, controller, domain, sec.state(z + e), p, **sim))
            gm = sec.coords(poincare_map(model, controller, domain, sec.state(z - e), p, **sim))
            G[:, i] = (gp - gm) / (2.0 * eps)
        z = z - np.linalg.solve(G - np.eye(z.size), sec.coords(run.x) - z)
        x = sec.state(z)
    J = fd_jacobian(model, controller, domain, x, eps, p, **sim)
    R = np.delete(J, sec.dependent, axis=0) @ sec.tangent(x)
    return FixedPoint(
        x=x,
        residual=residuals[-1],
        iterations=len(residuals) - 1,
        residuals=tuple(residuals),
        period=run.t - run.steps[0].t_start,
        section=sec,
        jacobian=J,
        eigenvalues=eigenvalues(J),
        reduced_jacobian=R,
        reduced_eigenvalues=eigenvalues(R),
        steps=run.steps,
    )
