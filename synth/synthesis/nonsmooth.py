"""BFGS on the spectral radius itself: the nonsmooth baseline of the BMI (HIFOO-style).

The spectral radius ``rho(A(theta))`` is not differentiable where two eigenvalues share
the largest modulus, yet BFGS with an inexact weak-Wolfe line search is an effective
local method for such functions (Lewis & Overton, "Nonsmooth optimization via
quasi-Newton methods", Math. Programming 141, 2013; the engine of HIFOO, Burke, Henrion,
Lewis & Overton 2006). Where the largest-modulus eigenvalue ``lambda`` is simple, with
right and left eigenvectors ``x`` and ``y``,

    d lambda / d theta_k = y^H dA_k x / (y^H x),
    d rho / d theta_k = Re(conj(lambda) d lambda / d theta_k) / |lambda|,

so one set of sensitivities ``dA/dtheta`` gives the whole gradient.

``rho`` alone bounds the decay, not the transient: a descent on it drives ``A`` toward a
defective matrix whose powers first grow (Burke, Lewis & Overton). The bounded objective
``rho(A) + w max(0, log(T(A) / cap))``, ``T(A) = max_{1 <= k <= K} ||A^k||_2``, holds
the transient to ``cap`` as an exact penalty. The horizon ``K`` keeps ``T`` finite at an
unstable start (there the penalty is about ``K log rho``, a steep pull towards
stability). ``T`` is as nonsmooth as ``rho`` and as cheap to differentiate: at the
maximising power ``k``, with ``(u, v)`` the top singular pair of ``A^k``,

    d ||A^k||_2 / d theta_i = sum_{j<k} (A^j^T u)^T dA_i (A^(k-1-j) v).

Nothing here knows about robots: :mod:`synth.design.controller` drives it with true
Jacobians.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from synth.errors import SynthesisError
from synth.synthesis.bmi import transient_bound

__all__ = [
    "BFGSResult",
    "radius_gradient",
    "transient_gradient",
    "bounded_radius_gradient",
    "TRANSIENT_PENALTY_WEIGHT",
    "TRANSIENT_PENALTY_GROWTH",
    "TRANSIENT_PENALTY_RAISES",
    "TRANSIENT_CAP_RTOL",
    "TRANSIENT_HORIZON",
    "bfgs_minimize",
    "bounded_minimize",
    "ARMIJO",
    "WOLFE",
]

FloatArray = NDArray[np.float64]

#: Sufficient-decrease constant of the line search (Lewis & Overton: 1e-4).
ARMIJO = 1e-4
#: Weak Wolfe curvature constant (Lewis & Overton: 0.5).
WOLFE = 0.5
#: Weight ``w`` of the transient penalty ``w log(T / cap)`` against ``rho``: exact once
#: it exceeds the constraint's multiplier.
TRANSIENT_PENALTY_WEIGHT = 1.0
#: Where it is not (a gait whose multiplier is larger, so that the minimum ends over the
#: cap), the design restarts from the minimum found with the weight times
#: ``TRANSIENT_PENALTY_GROWTH``, at most ``TRANSIENT_PENALTY_RAISES`` times.
TRANSIENT_PENALTY_GROWTH = 10.0
TRANSIENT_PENALTY_RAISES = 2
#: A bounded minimum ends on the cap's kink or just past it (the line search brackets
#: it): ``T <= cap (1 + TRANSIENT_CAP_RTOL)`` counts as held.
TRANSIENT_CAP_RTOL = 1e-3
#: Horizon ``K`` of the penalised transient, in steps of the map: ``rho^K`` stays finite
#: in floating point for ``rho < 1e6``, and a stable design with ``rho <= 0.9`` reaches
#: its largest power norm well before.
TRANSIENT_HORIZON = 50
#: Bracketing steps of one line search before it gives up.
LINE_SEARCH_STEPS = 30


def radius_gradient(A: ArrayLike, dA: ArrayLike) -> tuple[float, FloatArray]:
    """``rho(A)`` and its gradient ``(p,)`` along the sensitivities ``dA`` ``(p, n, n)``.

    Uses the largest-modulus eigenvalue (module docstring); at a tie the gradient is the
    one of the eigenvalue numpy lists first, an element of the Clarke subdifferential's
    hull, which is what BFGS needs.
    """
    A = np.asarray(A, dtype=float)
    dA = np.asarray(dA, dtype=float)
    values, left, right = scipy.linalg.eig(A, left=True, right=True)
    k = int(np.argmax(np.abs(values)))
    lam, x, y = values[k], right[:, k], left[:, k]
    rho = float(abs(lam))
    if rho == 0.0:
        return 0.0, np.zeros(dA.shape[0])
    dlam = np.einsum("i,kij,j->k", y.conj(), dA, x) / (y.conj() @ x)
    return rho, np.real(np.conj(lam) * dlam) / rho


def transient_gradient(A: ArrayLike, dA: ArrayLike) -> tuple[float, FloatArray]:
    """The transient ``T(A)`` and its gradient ``(p,)`` along ``dA`` ``(p, n, n)``.

    ``T(A) = max_{1 <= k <= TRANSIENT_HORIZON} ||A^k||_2``, the maximum of
    :func:`~synth.synthesis.bmi.transient_bound` over the horizon; the gradient is the
    module docstring's sum. At a tie of powers or of singular values it is one element
    of the Clarke subdifferential, as in :func:`radius_gradient`.
    """
    A = np.asarray(A, dtype=float)
    dA = np.asarray(dA, dtype=float)
    T, k = transient_bound(A, max_power=TRANSIENT_HORIZON)
    if not math.isfinite(T):  # rho >= 1e6: no gradient (and no SVD of inf)
        return T, np.zeros(dA.shape[0])
    powers = [np.eye(A.shape[0])]
    for _ in range(k):
        powers.append(powers[-1] @ A)
    U, _, Vt = np.linalg.svd(powers[k])
    u, v = U[:, 0], Vt[0]
    G = sum(np.outer(powers[j].T @ u, powers[k - 1 - j] @ v) for j in range(k))
    return T, np.einsum("ab,iab->i", G, dA)


def bounded_radius_gradient(
    A: ArrayLike, dA: ArrayLike, cap: float, weight: float = TRANSIENT_PENALTY_WEIGHT
) -> tuple[float, FloatArray]:
    """``rho(A) + weight max(0, log(T(A) / cap))`` and its gradient ``(p,)`` along ``dA``.

    ``T(A) = max_{1 <= k <= TRANSIENT_HORIZON} ||A^k||_2`` (module docstring); ``dA`` is
    ``(p, n, n)``.

    Raises:
        SynthesisError: ``cap`` is not a number > 0.
    """
    if not cap > 0.0:
        raise SynthesisError(f"bounded_radius_gradient: transient cap {cap:g} must be > 0")
    rho, grad = radius_gradient(A, dA)
    T, dT = transient_gradient(A, dA)
    if not math.isfinite(T):  # rho >= 1e6: the line search shortens the step
        return math.inf, np.zeros_like(grad)
    if T <= cap:
        return rho, grad
    return rho + weight * math.log(T / cap), grad + weight * dT / T


@dataclass(frozen=True)
class BFGSResult:
    """Outcome of :func:`bfgs_minimize`.

    Attributes:
        x: Best point ``(p,)``. value: ``f`` there.
        evaluations: Calls of ``f``. iterations: BFGS steps taken.
        history: ``f`` after every iteration (the start first).
        reason: Why it stopped (one line). seconds: Wall time, s.
    """

    x: FloatArray
    value: float
    evaluations: int
    iterations: int
    history: tuple[float, ...]
    reason: str
    seconds: float


def bfgs_minimize(
    f: Callable[[FloatArray], tuple[float, FloatArray]],
    x0: ArrayLike,
    *,
    max_evaluations: int,
    target: float = -math.inf,
    initial_step: float = 1.0,
    min_step: float = 1e-10,
) -> BFGSResult:
    """BFGS with the weak-Wolfe bracketing line search of Lewis & Overton (2013).

    Args:
        f: ``x -> (value, gradient (p,))``; ``value`` may be ``inf`` where undefined.
        x0: Start ``(p,)``; ``f(x0)`` must be finite.
        max_evaluations: Budget of calls of ``f``.
        target: Stop once ``value <= target``.
        initial_step: Length of the first trial step (then 1 on the BFGS direction).
        min_step: Stop when a line search's bracket is shorter than this.

    Raises:
        SynthesisError: ``f(x0)`` is not finite.
    """
    start = time.perf_counter()
    x = np.array(x0, dtype=float)
    value, grad = f(x)
    evaluations = 1
    if not math.isfinite(value):
        raise SynthesisError("bfgs_minimize: the start is not a finite point of f")
    p = x.size
    H = np.eye(p) * initial_step / max(float(np.linalg.norm(grad)), 1e-300)
    history = [value]
    reason = f"evaluation budget {max_evaluations} spent"
    iterations = 0
    while evaluations < max_evaluations:
        if value <= target:
            reason = f"value {value:.6g} <= target {target:.6g}"
            break
        d = -H @ grad
        slope = float(grad @ d)
        if not slope < 0.0:
            H, d = np.eye(p), -grad  # restart on a non-descent direction
            slope = float(grad @ d)
            if not slope < 0.0:
                reason = "zero gradient"
                break
        lo, hi, t = 0.0, math.inf, 1.0
        accepted = None
        for _ in range(LINE_SEARCH_STEPS):
            if evaluations >= max_evaluations:
                break
            trial_value, trial_grad = f(x + t * d)
            evaluations += 1
            if not math.isfinite(trial_value) or trial_value > value + ARMIJO * t * slope:
                hi = t  # too long
            elif float(trial_grad @ d) < WOLFE * slope:
                lo = t  # too short
                accepted = (t, trial_value, trial_grad)  # a decrease all the same
            else:
                accepted = (t, trial_value, trial_grad)
                break
            t = 0.5 * (lo + hi) if math.isfinite(hi) else 2.0 * lo
            if hi - lo < min_step:
                break
        if accepted is None:
            reason = "line search found no decrease (a nonsmooth local minimum)"
            break
        t, new_value, new_grad = accepted
        s, y = t * d, new_grad - grad
        x, value, grad = x + s, new_value, new_grad
        iterations += 1
        history.append(value)
        sy = float(s @ y)
        if sy > 0.0:  # BFGS update of the inverse Hessian, skipped without curvature
            r = 1.0 / sy
            V = np.eye(p) - r * np.outer(s, y)
            H = V @ H @ V.T + r * np.outer(s, s)
    return BFGSResult(
        x=x,
        value=value,
        evaluations=evaluations,
        iterations=iterations,
        history=tuple(history),
        reason=reason,
        seconds=time.perf_counter() - start,
    )


def bounded_minimize(
    objective: Callable[[float], Callable[[FloatArray], tuple[float, FloatArray]]],
    transient: Callable[[FloatArray], float],
    cap: float,
    x0: ArrayLike,
    *,
    max_evaluations: int,
    target: float = -math.inf,
) -> tuple[BFGSResult, list[float]]:
    """:func:`bfgs_minimize` of a penalised objective, the weight raised until the cap holds.

    The penalty ``w max(0, log(T / cap))`` is exact only above the constraint's
    multiplier, which depends on the problem: while the minimum found has
    ``transient(x) > cap (1 + TRANSIENT_CAP_RTOL)``, BFGS restarts there with ``w`` times
    ``TRANSIENT_PENALTY_GROWTH``, at most ``TRANSIENT_PENALTY_RAISES`` times, all runs
    within one evaluation budget.

    Args:
        objective: ``w -> f`` with ``f(x) -> (value, gradient)`` the objective penalised
            with weight ``w`` (e.g. :func:`bounded_radius_gradient` with ``weight=w``).
        transient: ``x -> T`` the penalised quantity.
        cap: The cap on ``T`` (> 0).
        x0: Start ``(p,)``.
        max_evaluations: Budget of all runs together.
        target: As :func:`bfgs_minimize`.

    Returns:
        The merged result (the last run's point, value and reason; evaluations,
        iterations, history and seconds of all runs) and the weights used, in order.
    """
    weight, weights, runs = TRANSIENT_PENALTY_WEIGHT, [], []
    x, budget = np.array(x0, dtype=float), max_evaluations
    while True:
        weights.append(weight)
        found = bfgs_minimize(objective(weight), x, max_evaluations=budget, target=target)
        runs.append(found)
        x, budget = found.x, budget - found.evaluations
        held = transient(x) <= cap * (1 + TRANSIENT_CAP_RTOL)
        if held or len(weights) > TRANSIENT_PENALTY_RAISES or budget < 2:
            break
        weight *= TRANSIENT_PENALTY_GROWTH
    merged = replace(
        runs[-1],
        evaluations=sum(r.evaluations for r in runs),
        iterations=sum(r.iterations for r in runs),
        history=tuple(v for r in runs for v in r.history),
        seconds=sum(r.seconds for r in runs),
    )
    return merged, weights
