"""The paper's iterative BMI algorithm (section 5.1, Steps 1-3), generic over callables.

Each iteration ``l`` computes the sensitivities at ``theta_l`` (Step 1) and solves one
local BMI step (Step 2, :func:`synth.synthesis.bmi.bmi_step`, jointly in ``Delta`` and
the Lyapunov weight ``W``). It then sets ``theta_l+1 = theta_l + Delta`` (Step 3) and
recomputes the TRUE Jacobian there: the linear model only proposes steps, it never
judges them.

The merit is the *certified rate*: ``rate_l = ||L^-1 A(theta_l) L||_2`` of the true
Jacobian with the accepted weight ``W_l = L L^T`` (``I <= W_l <= kappa I``). It bounds
the spectral radius and the transient, ``||A^k||_2 <= sqrt(kappa) rate_l^k``. A
trust-region rule compares its true decrease with the one the step certified for the
linear model:

* ``ratio = (rate_l - rate_true) / (rate_l - rate_step)``, ``rate_true`` the trial's
  true Jacobian with the step's ``W``;
* accept if ``ratio >= ACCEPT_RATIO`` and the caller's ``accept`` callback agrees;
* shrink the radius below the step's length if ``ratio < SHRINK_RATIO`` or the step was
  rejected; enlarge it if ``ratio > GROW_RATIO`` and the step reached the boundary.

A rejected step reuses the sensitivities at ``theta_l``: the point has not moved.

Optionally (``max_step_scale > 1``) an accepted step is extrapolated along its own
direction: the true Jacobians at ``theta_l + s Delta``, ``s = 2, 4, ...`` up to
``max_step_scale``, are each given their fitted weight
(:func:`~synth.synthesis.bmi.certified_weight`), and ``theta`` moves to the scale of
least certified rate (doubling stops at the first scale that does not improve it).
The trust region is a model of where the LINEAR model is good; far from a solution the
true map often keeps improving well beyond it, and each trial costs one Jacobian, not
one bisection of SDPs. Theorem 2's vertex of such a step is the linear model at the
scaled step.

The algorithm stops when the certified rate is ``<= target_radius`` (so the true
``rho`` is too). It also stops, unconverged, when the iteration budget is spent, when
the trust radius falls below ``min_trust_radius``, or when no step within the trust
region certifies a lower rate for the linear model.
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
from synth.synthesis.bmi import (
    RATE_RTOL,
    BMIStep,
    bmi_step,
    certified_rate,
    certified_weight,
    spectral_radius,
)
from synth.synthesis.settings import KAPPA

__all__ = [
    "IterationRecord",
    "IterationResult",
    "iterate",
    "ACCEPT_RATIO",
    "SHRINK_RATIO",
    "GROW_RATIO",
]

FloatArray = NDArray[np.float64]

#: Minimum (true decrease) / (certified decrease of the model) to accept a step (Conn,
#: Gould & Toint, "Trust-region methods", 2000: eta_1 in 0.01-0.1).
ACCEPT_RATIO = 0.1
#: Below this ratio the trust radius is halved.
SHRINK_RATIO = 0.25
#: Above this ratio, with the step at the boundary, the trust radius is doubled.
GROW_RATIO = 0.75


@dataclass(frozen=True)
class IterationRecord:
    """One BMI iteration (accepted or rejected).

    Attributes:
        iteration: Index ``l`` (counts rejected steps too).
        radius_before: True ``rho(A(theta_l))``.
        radius: True ``rho`` at the trial point ``theta_l + Delta`` (``nan``: no trial).
        predicted_radius: ``rho`` of the linear model ``Abar(Delta)``.
        rate_before: Certified rate of ``A(theta_l)`` with ``W_l``.
        rate: Certified rate of the trial's true Jacobian with the step's ``W``.
        predicted_rate: Rate the step certified for the linear model.
        gamma: The paper's decay rate of LMI (42), ``1 - predicted_rate^2``.
        kappa: Transient cap ``I <= W <= kappa I``.
        transient_bound: ``sqrt(cond W)`` when ``rate < 1``, the certified bound on
            ``max_k ||A^k||_2`` of the trial; ``inf`` otherwise.
        delta_norm: ``||Delta||``. trust_radius: Radius used for this step.
        W_condition: ``cond(W)`` of the step.
        lmi_margin: The step's LMI slack checked in numpy,
            ``predicted_rate^2 - ||L^-1 Abar L||_2^2`` (:func:`~synth.synthesis.bmi.check_step`).
        ratio: True over certified decrease (``nan`` if no trial).
        accepted: Whether ``theta`` moved.
        why: Reason for a rejection (empty if accepted).
        solves: SDPs of the step's bisection.
        seconds: Wall time of the iteration (sensitivities, SDPs, true Jacobian), s.
        step_scale: ``theta`` moved by ``step_scale * Delta`` (1 without extrapolation);
            ``radius`` and ``rate`` are then those of the point it moved to, ``rate``
            with that point's fitted weight.
        evaluations: True Jacobians evaluated in this iteration.
    """

    iteration: int
    radius_before: float
    radius: float
    predicted_radius: float
    rate_before: float
    rate: float
    predicted_rate: float
    gamma: float
    kappa: float
    transient_bound: float
    delta_norm: float
    trust_radius: float
    W_condition: float
    lmi_margin: float
    ratio: float
    accepted: bool
    why: str
    solves: int
    seconds: float
    step_scale: float = 1.0
    evaluations: int = 1

    def line(self) -> str:
        """One line for a progress log."""
        verdict = "accepted" if self.accepted else f"rejected ({self.why})"
        return (
            f"iter {self.iteration}: rate {self.rate_before:.6g} -> {self.rate:.6g} "
            f"(certified {self.predicted_rate:.6g}), rho {self.radius_before:.6g} -> "
            f"{self.radius:.6g}, |Delta|={self.delta_norm:.3g} (r={self.trust_radius:.3g})"
            + (f" x{self.step_scale:g}" if self.step_scale != 1.0 else "")
            + f", cond(W)={self.W_condition:.3g}, {verdict}, {self.seconds:.2f} s"
        )


@dataclass(frozen=True)
class IterationResult:
    """Outcome of :func:`iterate`.

    Attributes:
        theta: Final parameters ``(p,)``.
        radius: True ``rho(A(theta))`` at ``theta``.
        rate: Certified rate of the final true Jacobian with :attr:`W`.
        converged: ``rate <= target_radius``.
        reason: Why the iteration stopped (one line).
        history: One :class:`IterationRecord` per BMI step.
        jacobians: True ``A(theta_l)`` at every accepted iterate, ``theta_0`` first.
        approximations: The linear models ``Abar^l = A(theta_l) + sum Delta^l dA``
            of the accepted steps: the vertices of Theorem 2's convex hull.
        weights: The Lyapunov weights ``W^l`` of the accepted points, each certifying
            its true Jacobian at the recorded ``rate`` (and, for a plain step, ``Abar^l``
            at the step's certified rate).
        W: The weight certifying the final true Jacobian (the start's fitted weight when
            no step was accepted).
        steps: The accepted :class:`~synth.synthesis.bmi.BMIStep` objects.
    """

    theta: FloatArray
    radius: float
    rate: float
    converged: bool
    reason: str
    history: tuple[IterationRecord, ...]
    jacobians: tuple[FloatArray, ...]
    approximations: tuple[FloatArray, ...]
    weights: tuple[FloatArray, ...]
    W: FloatArray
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
    kappa: float = KAPPA,
    basis: ArrayLike | Callable[[FloatArray], ArrayLike] | None = None,
    linear_constraint: Callable[[FloatArray], tuple[ArrayLike, ArrayLike]] | None = None,
    accept: Callable[[FloatArray, FloatArray], tuple[bool, str]] | None = None,
    progress: Callable[[IterationRecord], None] | None = None,
    solver_options: Mapping[str, Any] | None = None,
    max_step_scale: float = 1.0,
) -> IterationResult:
    """Run the iterative BMI algorithm until the certified rate is ``<= target``.

    Args:
        theta0: Initial parameters ``(p,)``.
        jacobian: ``theta -> A(theta)`` ``(n, n)``, the true Jacobian.
        sensitivities: ``theta -> dA/dtheta`` ``(p, n, n)``.
        target_radius: Stop when the certified rate (``>= rho``) is ``<= target_radius``.
        max_iterations: Maximum number of BMI steps (accepted or rejected).
        trust_radius: Initial ``r`` (``||Delta|| <= r``).
        min_trust_radius: Stop (unconverged) when ``r`` falls below this.
        max_trust_radius: Cap on ``r`` when it grows.
        kappa: Transient cap ``I <= W <= kappa I`` of every certificate.
        basis: ``N`` ``(p, r)`` or ``theta -> N``: ``Delta = N theta_N`` (gauge fixing).
        linear_constraint: ``theta -> (G_lin, h_lin)``, constraining
            ``G_lin @ Delta <= h_lin`` (e.g. a linearized gain measure at ``theta``).
        accept: ``(theta_trial, A_trial) -> (ok, why)``, a caller veto on each step.
        progress: Called with each :class:`IterationRecord`, after ``jacobian`` was last
            called on the point the record reports.
        solver_options: Clarabel options.
        max_step_scale: Largest extrapolation ``s`` of an accepted step (module
            docstring); 1 keeps the plain trust-region step. Scaled steps stay within
            ``max_trust_radius`` and ``linear_constraint``.

    Returns:
        The :class:`IterationResult`.

    Raises:
        BMIInfeasible: The solver failed on a step.
        SynthesisError: Bad input, or a step failed its numpy checks.
    """
    if max_iterations < 0 or trust_radius <= 0 or not kappa >= 1.0 or not max_step_scale >= 1:
        raise SynthesisError(
            f"need max_iterations >= 0, trust_radius > 0, kappa >= 1 and max_step_scale "
            f">= 1, got {max_iterations}, {trust_radius}, {kappa}, {max_step_scale}"
        )
    theta = np.array(theta0, dtype=float)
    A = np.asarray(jacobian(theta), dtype=float)
    rho = spectral_radius(A)
    W, rate = certified_weight(A, kappa)
    r = float(trust_radius)
    history: list[IterationRecord] = []
    jacobians = [A]
    approximations: list[FloatArray] = []
    weights: list[FloatArray] = []
    steps: list[BMIStep] = []
    dA: FloatArray | None = None
    reason = f"iteration budget {max_iterations} spent"
    for it in range(max_iterations):
        if rate <= target_radius:
            break
        t0 = time.perf_counter()
        if dA is None:  # Step 1, only when theta moved
            dA = np.asarray(sensitivities(theta), dtype=float)
        N = basis(theta) if callable(basis) else basis
        lin = None if linear_constraint is None else linear_constraint(theta)
        step = bmi_step(
            A, dA, W, trust_radius=r, kappa=kappa, basis=N, linear_constraint=lin,
            solver_options=solver_options,
        )  # fmt: skip
        certified_decrease = rate - step.rate
        if certified_decrease <= RATE_RTOL * rate:
            reason = (
                f"no step within r = {r:.3g} certifies a lower rate than {rate:.6g} "
                f"for the linear model (kappa {kappa:g})"
            )
            history.append(_record(it, rho, rate, step, math.nan, False, reason, t0, None))
            if progress is not None:
                progress(history[-1])
            break
        theta_trial = theta + step.delta
        A_trial = np.asarray(jacobian(theta_trial), dtype=float)  # the TRUE Jacobian
        finite = bool(np.all(np.isfinite(A_trial)))
        rho_trial = spectral_radius(A_trial) if finite else math.inf
        rate_trial = certified_rate(A_trial, step.W) if finite else math.inf
        ratio = (rate - rate_trial) / certified_decrease
        ok, why = True, ""
        if not finite:
            ok, why = False, "non-finite true Jacobian"
        elif ratio < ACCEPT_RATIO:
            ok, why = False, f"true/certified decrease {ratio:.3g} < {ACCEPT_RATIO}"
        elif accept is not None:
            ok, why = accept(theta_trial, A_trial)
        moved = _Move(1.0, theta_trial, A_trial, rho_trial, step.W, rate_trial, step.A_bar, 1)
        if ok and max_step_scale > 1.0:
            cap = min(max_step_scale, max_trust_radius / max(step.delta_norm, 1e-300))
            moved = _extrapolate(moved, theta, A, step, jacobian, kappa, lin, cap, accept)
        history.append(_record(it, rho, rate, step, ratio, ok, why, t0, moved))
        if progress is not None:
            progress(history[-1])
        if ok:
            theta, A, rho, W, rate, dA = moved.theta, moved.A, moved.rho, moved.W, moved.rate, None
            jacobians.append(A)
            approximations.append(moved.A_bar)
            weights.append(moved.W)
            steps.append(step)
            if moved.scale > 1.0:
                r = min(max(r, moved.scale * step.delta_norm), max_trust_radius)
            elif ratio > GROW_RATIO and step.delta_norm >= 0.9 * r:
                r = min(2.0 * r, max_trust_radius)
            elif ratio < SHRINK_RATIO:
                r = 0.5 * min(r, step.delta_norm)
        else:
            r = 0.5 * min(r, step.delta_norm)  # below the rejected step: a new step
            if r < min_trust_radius:
                reason = f"trust radius {r:.3g} fell below {min_trust_radius:.3g} ({why})"
                break
    if rate <= target_radius:
        reason = f"certified rate {rate:.6g} <= target {target_radius:.6g} (rho {rho:.6g})"
    return IterationResult(
        theta=theta,
        radius=rho,
        rate=rate,
        converged=rate <= target_radius,
        reason=reason,
        history=tuple(history),
        jacobians=tuple(jacobians),
        approximations=tuple(approximations),
        weights=tuple(weights),
        W=W,
        steps=tuple(steps),
    )


@dataclass(frozen=True)
class _Move:
    """Where an accepted step takes ``theta``: scale, point, true A, rho, weight, rate."""

    scale: float
    theta: FloatArray
    A: FloatArray
    rho: float
    W: FloatArray
    rate: float
    A_bar: FloatArray  # the linear model at the scaled step (Theorem 2's vertex)
    evaluations: int


def _extrapolate(
    base: _Move,
    theta: FloatArray,
    A: FloatArray,
    step: BMIStep,
    jacobian: Callable[[FloatArray], ArrayLike],
    kappa: float,
    lin: tuple[ArrayLike, ArrayLike] | None,
    max_scale: float,
    accept: Callable[[FloatArray, FloatArray], tuple[bool, str]] | None,
) -> _Move:
    """The best of ``theta + s Delta``, ``s = 1, 2, 4, ... <= max_scale``, by fitted rate.

    Doubling stops at the first scale whose certified rate (with its own fitted weight)
    is not lower. Scales leaving ``G Delta <= h`` are not tried; the chosen point must
    pass ``accept`` (else the step stays at ``s = 1``). ``jacobian`` is called last on
    the returned point.
    """
    best = base
    W_fit, rate_fit = certified_weight(base.A, kappa)
    if rate_fit < base.rate:
        best = _Move(**{**base.__dict__, "W": W_fit, "rate": rate_fit})
    if lin is not None:  # largest s with s (G Delta) <= h
        growth = np.asarray(lin[0], dtype=float) @ step.delta
        room = np.asarray(lin[1], dtype=float)
        pushing = growth > 0
        if np.any(pushing):
            max_scale = min(max_scale, float(np.min(room[pushing] / growth[pushing])))
    evaluations, scale, last = 1, 2.0, base.theta
    while scale <= max_scale:
        trial = theta + scale * step.delta
        A_s = np.asarray(jacobian(trial), dtype=float)
        evaluations, last = evaluations + 1, trial
        if not np.all(np.isfinite(A_s)):
            break
        W_s, rate_s = certified_weight(A_s, kappa)
        if rate_s >= best.rate:
            break
        A_bar = A + scale * (step.A_bar - A)  # the model is affine in Delta
        best = _Move(scale, trial, A_s, spectral_radius(A_s), W_s, rate_s, A_bar, 0)
        scale *= 2.0
    if best.scale > 1.0 and accept is not None and not accept(best.theta, best.A)[0]:
        best = base
    if best.scale > 1.0 or last is not best.theta:
        # re-read the chosen point: accept may have refined the Jacobian behind it
        A_best = np.asarray(jacobian(best.theta), dtype=float)
        if best.scale > 1.0 and not np.array_equal(A_best, best.A):
            W_b, rate_b = certified_weight(A_best, kappa)
            best = _Move(best.scale, best.theta, A_best, spectral_radius(A_best), W_b, rate_b,
                         best.A_bar, 0)  # fmt: skip
    return _Move(**{**best.__dict__, "evaluations": evaluations})


def _record(
    it: int,
    rho: float,
    rate: float,
    step: BMIStep,
    ratio: float,
    accepted: bool,
    why: str,
    t0: float,
    moved: _Move | None,
) -> IterationRecord:
    rho_trial = math.nan if moved is None else moved.rho
    rate_trial = math.nan if moved is None else moved.rate
    W_condition = step.W_condition
    if moved is not None and moved.W is not step.W:  # the point's own fitted weight
        W_condition = float(np.linalg.cond(moved.W))
    return IterationRecord(
        iteration=it,
        radius_before=rho,
        radius=rho_trial,
        predicted_radius=step.predicted_radius,
        rate_before=rate,
        rate=rate_trial,
        predicted_rate=step.rate,
        gamma=step.gamma,
        kappa=step.kappa,
        transient_bound=math.sqrt(W_condition) if rate_trial < 1.0 else math.inf,
        delta_norm=step.delta_norm,
        trust_radius=step.trust_radius,
        W_condition=W_condition,
        lmi_margin=step.lmi_margin,
        ratio=ratio,
        accepted=accepted,
        why=why,
        solves=step.solves,
        seconds=time.perf_counter() - t0,
        step_scale=1.0 if moved is None else moved.scale,
        evaluations=0 if moved is None else moved.evaluations,
    )
