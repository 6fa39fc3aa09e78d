"""The paper's iterative BMI algorithm (section 5.1, Steps 1-3), generic over callables.

Each iteration ``l`` computes the sensitivities at ``theta_l`` (Step 1) and solves one
local BMI step (Step 2, :func:`synth.synthesis.bmi.bmi_step`). It then sets
``theta_l+1 = theta_l + Delta`` (Step 3) and recomputes the TRUE Jacobian there: the
linear model only proposes steps, it never judges them.

A trust-region rule accepts or rejects each step, since the first-order model (35) is
only local. It compares the true decrease of the spectral radius with the decrease the
linear model predicted:

* ``ratio = (rho_l - rho_true) / (rho_l - rho_pred)``;
* accept if the true radius decreased, ``ratio >= ACCEPT_RATIO`` and the caller's
  ``accept`` callback agrees;
* shrink the radius if ``ratio < SHRINK_RATIO`` or the step was rejected;
* enlarge it if ``ratio > GROW_RATIO`` and the step reached the boundary.

A rejected step reuses the sensitivities at ``theta_l``: the point has not moved.

The algorithm stops when the true ``rho <= target_radius``. It also stops, unconverged,
when the iteration budget is spent, when the trust radius falls below
``min_trust_radius``, or when the model predicts no decrease. A step that is infeasible
(:class:`~synth.errors.BMIInfeasible`) propagates: the paper stops there ("not
successful").
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from synth.errors import SynthesisError
from synth.synthesis.bmi import BMIStep, Mode, bmi_step, spectral_radius

__all__ = [
    "IterationRecord",
    "IterationResult",
    "iterate",
    "ACCEPT_RATIO",
    "SHRINK_RATIO",
    "GROW_RATIO",
]

FloatArray = NDArray[np.float64]

#: Minimum (true decrease) / (predicted decrease) to accept a step (Conn, Gould & Toint,
#: "Trust-region methods", 2000: eta_1 in 0.01-0.1; larger is more cautious).
ACCEPT_RATIO = 0.1
#: Below this ratio the trust radius is halved.
SHRINK_RATIO = 0.25
#: Above this ratio, with the step at the boundary, the trust radius is doubled.
GROW_RATIO = 0.75
#: A predicted decrease below this fraction of rho counts as "no predicted decrease".
NO_DECREASE_RTOL = 1e-9


@dataclass(frozen=True)
class IterationRecord:
    """One BMI iteration (accepted or rejected).

    Attributes:
        iteration: Index ``l`` (counts rejected steps too).
        radius_before: True ``rho(A(theta_l))``.
        radius: True ``rho`` at the trial point ``theta_l + Delta``.
        predicted_radius: ``rho`` of the linear model ``Abar(Delta)``.
        mode: ``"gamma"`` or ``"beta"``.
        gamma: Decay rate (mode gamma) or ``None``.
        beta: Spectral-radius bound (mode beta) or ``None``.
        delta_bound: ``delta`` of LMI (43).
        delta_norm: ``||Delta||``.
        trust_radius: Radius used for this step.
        lmi_margin: Numpy-checked LMI minimum eigenvalue.
        W_condition: ``cond(W)``.
        ratio: True over predicted decrease (``nan`` if no decrease was predicted).
        accepted: Whether ``theta`` moved.
        why: Reason for a rejection (empty if accepted).
        seconds: Wall time of the iteration (sensitivities, SDPs, true Jacobian), s.
    """

    iteration: int
    radius_before: float
    radius: float
    predicted_radius: float
    mode: Mode
    gamma: float | None
    beta: float | None
    delta_bound: float
    delta_norm: float
    trust_radius: float
    lmi_margin: float
    W_condition: float
    ratio: float
    accepted: bool
    why: str
    seconds: float

    def line(self) -> str:
        """One line for a progress log."""
        level = f"gamma={self.gamma:.4g}" if self.gamma is not None else f"beta={self.beta:.4g}"
        verdict = "accepted" if self.accepted else f"rejected ({self.why})"
        return (
            f"iter {self.iteration}: rho {self.radius_before:.6g} -> {self.radius:.6g} "
            f"(predicted {self.predicted_radius:.6g}), {self.mode} {level}, "
            f"|Delta|={self.delta_norm:.3g} (r={self.trust_radius:.3g}), "
            f"margin={self.lmi_margin:.2g}, cond(W)={self.W_condition:.2g}, "
            f"{verdict}, {self.seconds:.2f} s"
        )


@dataclass(frozen=True)
class IterationResult:
    """Outcome of :func:`iterate`.

    Attributes:
        theta: Final parameters ``(p,)``.
        radius: True ``rho(A(theta))`` at ``theta``.
        converged: ``radius <= target_radius``.
        reason: Why the iteration stopped (one line).
        history: One :class:`IterationRecord` per BMI step.
        jacobians: True ``A(theta_l)`` at every accepted iterate, ``theta_0`` first.
        approximations: The linear models ``Abar^l = A(theta_l) + sum Delta^l dA``
            of the accepted steps: the vertices of Theorem 2's convex hull.
        weights: The Lyapunov weights ``W^l`` certifying each ``Abar^l``.
        W: The last accepted step's ``W`` (``None`` if no step was accepted).
        steps: The accepted :class:`~synth.synthesis.bmi.BMIStep` objects.
    """

    theta: FloatArray
    radius: float
    converged: bool
    reason: str
    history: tuple[IterationRecord, ...]
    jacobians: tuple[FloatArray, ...]
    approximations: tuple[FloatArray, ...]
    weights: tuple[FloatArray, ...]
    W: FloatArray | None
    steps: tuple[BMIStep, ...]


def iterate(
    theta0: ArrayLike,
    jacobian: Callable[[FloatArray], ArrayLike],
    sensitivities: Callable[[FloatArray], ArrayLike],
    target_radius: float,
    max_iterations: int,
    *,
    trust_radius: float = 1.0,
    min_trust_radius: float = 1e-6,
    max_trust_radius: float = math.inf,
    weight: float = 10.0,
    mode: Mode | None = None,
    basis: ArrayLike | Callable[[FloatArray], ArrayLike] | None = None,
    linear_constraint: Callable[[FloatArray], tuple[ArrayLike, ArrayLike]] | None = None,
    accept: Callable[[FloatArray, FloatArray], tuple[bool, str]] | None = None,
    progress: Callable[[IterationRecord], None] | None = None,
    rounds: int = 4,
    solver_options: Mapping[str, Any] | None = None,
) -> IterationResult:
    """Run the iterative BMI algorithm until the true spectral radius is ``<= target``.

    Args:
        theta0: Initial parameters ``(p,)``.
        jacobian: ``theta -> A(theta)`` ``(n, n)``, the true Jacobian.
        sensitivities: ``theta -> dA/dtheta`` ``(p, n, n)``.
        target_radius: Stop when ``rho(A(theta)) <= target_radius`` (e.g. 0.95).
        max_iterations: Maximum number of BMI steps (accepted or rejected).
        trust_radius: Initial ``r`` (``||Delta|| <= r``).
        min_trust_radius: Stop (unconverged) when ``r`` falls below this.
        max_trust_radius: Cap on ``r`` when it grows.
        weight: ``w`` of the cost (41).
        mode: ``None`` (auto), ``"beta"`` or ``"gamma"``, passed to every step.
        basis: ``N`` ``(p, r)`` or ``theta -> N``: ``Delta = N theta_N`` (gauge fixing).
        linear_constraint: ``theta -> (G_lin, h_lin)``, constraining
            ``G_lin @ Delta <= h_lin`` (e.g. a linearized gain measure at ``theta``).
        accept: ``(theta_trial, A_trial) -> (ok, why)``, a caller veto on each step.
        progress: Called with each :class:`IterationRecord`
            (:meth:`IterationRecord.line` gives one log line).
        rounds: Alternation rounds per step (see :func:`~synth.synthesis.bmi.bmi_step`).
        solver_options: Clarabel options.

    Returns:
        The :class:`IterationResult`.

    Raises:
        BMIInfeasible: A BMI step was infeasible (the paper's "not successful").
        SynthesisError: Bad input, or a step failed its numpy checks.
    """
    if max_iterations < 0 or trust_radius <= 0:
        raise SynthesisError(
            f"need max_iterations >= 0 and trust_radius > 0, got {max_iterations}, {trust_radius}"
        )
    theta = np.array(theta0, dtype=float)
    A = np.asarray(jacobian(theta), dtype=float)
    rho = spectral_radius(A)
    r = float(trust_radius)
    history: list[IterationRecord] = []
    jacobians = [A]
    approximations: list[FloatArray] = []
    weights: list[FloatArray] = []
    steps: list[BMIStep] = []
    dA: FloatArray | None = None
    reason = f"iteration budget {max_iterations} spent"
    for it in range(max_iterations):
        if rho <= target_radius:
            break
        t0 = time.perf_counter()
        if dA is None:  # Step 1, only when theta moved
            dA = np.asarray(sensitivities(theta), dtype=float)
        N = basis(theta) if callable(basis) else basis
        lin = None if linear_constraint is None else linear_constraint(theta)
        step = bmi_step(
            A, dA, trust_radius=r, weight=weight, mode=mode, basis=N,
            linear_constraint=lin, rounds=rounds, solver_options=solver_options,
        )  # fmt: skip
        predicted_decrease = rho - step.predicted_radius
        if predicted_decrease <= NO_DECREASE_RTOL * max(rho, 1.0):
            reason = (
                f"the linear model predicts no decrease of rho = {rho:.6g} "
                f"(predicted {step.predicted_radius:.6g}, r = {r:.3g})"
            )
            history.append(_record(it, rho, math.nan, step, math.nan, False, reason, t0))
            if progress is not None:
                progress(history[-1])
            break
        theta_trial = theta + step.delta
        A_trial = np.asarray(jacobian(theta_trial), dtype=float)  # the TRUE Jacobian
        rho_trial = spectral_radius(A_trial)
        ratio = (rho - rho_trial) / predicted_decrease
        ok, why = True, ""
        if not np.all(np.isfinite(A_trial)):
            ok, why = False, "non-finite true Jacobian"
        elif rho_trial >= rho or ratio < ACCEPT_RATIO:
            ok, why = False, f"true/predicted decrease {ratio:.3g} < {ACCEPT_RATIO}"
        elif accept is not None:
            ok, why = accept(theta_trial, A_trial)
        history.append(_record(it, rho, rho_trial, step, ratio, ok, why, t0))
        if progress is not None:
            progress(history[-1])
        if ok:
            theta, A, rho, dA = theta_trial, A_trial, rho_trial, None
            jacobians.append(A)
            approximations.append(step.A_bar)
            weights.append(step.W)
            steps.append(step)
            if ratio > GROW_RATIO and step.delta_norm >= 0.9 * r:
                r = min(2.0 * r, max_trust_radius)
            elif ratio < SHRINK_RATIO:
                r *= 0.5
        else:
            r *= 0.5
            if r < min_trust_radius:
                reason = f"trust radius {r:.3g} fell below {min_trust_radius:.3g} ({why})"
                break
    if rho <= target_radius:
        reason = f"rho = {rho:.6g} <= target {target_radius:.6g}"
    return IterationResult(
        theta=theta,
        radius=rho,
        converged=rho <= target_radius,
        reason=reason,
        history=tuple(history),
        jacobians=tuple(jacobians),
        approximations=tuple(approximations),
        weights=tuple(weights),
        W=weights[-1] if weights else None,
        steps=tuple(steps),
    )


def _record(
    it: int,
    rho: float,
    rho_trial: float,
    step: BMIStep,
    ratio: float,
    accepted: bool,
    why: str,
    t0: float,
) -> IterationRecord:
    return IterationRecord(
        iteration=it,
        radius_before=rho,
        radius=rho_trial,
        predicted_radius=step.predicted_radius,
        mode=step.mode,
        gamma=step.gamma,
        beta=step.beta,
        delta_bound=step.delta_bound,
        delta_norm=step.delta_norm,
        trust_radius=step.trust_radius,
        lmi_margin=step.lmi_margin,
        W_condition=step.W_condition,
        ratio=ratio,
        accepted=accepted,
        why=why,
        seconds=time.perf_counter() - t0,
    )
