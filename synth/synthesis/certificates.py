"""Stability certificates for the end of the BMI iteration: Theorem 2 and direct Lyapunov.

Theorem 2 of the paper says the iteration may stop when the true Jacobian ``A(theta_M)``
lies in ``conv{Abar^l}``, the hull of the linear models of the accepted steps (each
Schur, with its own Lyapunov weight ``W^l``). Membership is an LP over the simplex.
When ``A`` is outside, the LP also gives the distance
``min_lambda max_ij |A - sum_l lambda_l Abar^l|_ij`` (entrywise infinity norm).

The proof averages the Lyapunov functions ``V^l = x^T (W^l)^-1 x``. That is valid only
when the vertices the combination uses share a common Lyapunov function. Different
Schur vertices can span a hull that contains unstable matrices: ``[[0, 2], [0, 0]]``
and ``[[0, 0], [2, 0]]`` are nilpotent, yet their midpoint has ``rho = 1``. So
:func:`certify` reports hull membership as the paper states it, and two sound facts:

* the direct Lyapunov rate of the true ``A`` with the last ``W``:
  ``rate = min{b : [[W, A W], [*, b^2 W]] >= 0} = ||L^-1 A L||_2`` (``W = L L^T``),
  and ``rate < 1`` proves ``rho(A) < 1``;
* the same rate, for that ``W``, of every hull vertex with positive weight. If all are
  ``< 1``, the LMI is convex in ``A``, so membership plus a common ``W`` proves
  stability.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from numpy.typing import ArrayLike, NDArray

from synth.errors import BMIInfeasible, SynthesisError
from synth.synthesis.bmi import spectral_radius, whiten

__all__ = [
    "Certificate",
    "hull_distance",
    "lyapunov_rate",
    "certify",
    "HULL_ATOL",
    "ACTIVE_WEIGHT",
]

FloatArray = NDArray[np.float64]

#: ``A`` counts as in the hull when the LP distance is below this (times
#: ``max(1, max|A|)``): Clarabel's LP accuracy is ~1e-8 relative.
HULL_ATOL = 1e-7
#: Hull weights above this count as "active" vertices.
ACTIVE_WEIGHT = 1e-7


@dataclass(frozen=True)
class Certificate:
    """Certificate of the final Jacobian (see the module docstring).

    Attributes:
        in_hull: ``A`` in ``conv(vertices)`` (Theorem 2's condition).
        hull_distance: ``min_lambda max_ij |A - sum lambda_l V_l|_ij`` (0 if inside).
        hull_weights: Minimising simplex weights ``(M,)``.
        lyapunov_rate: ``||L^-1 A L||_2`` for ``W = L L^T``, a bound on ``rho(A)``.
        vertex_rates: Same rate, with the same ``W``, for each vertex ``(M,)``.
        common_certificate: ``in_hull`` and every active vertex has rate ``< 1``.
        spectral_radius: ``rho(A)`` (numpy eigenvalues), for reference.
        W_min_eigenvalue: ``lambda_min(W / lambda_max(W))`` (``W > 0`` margin).
        W_condition: ``cond(W)``.
        stable: ``lyapunov_rate < 1`` and ``W > 0``: a proof that ``rho(A) < 1``.
    """

    in_hull: bool
    hull_distance: float
    hull_weights: FloatArray
    lyapunov_rate: float
    vertex_rates: FloatArray
    common_certificate: bool
    spectral_radius: float
    W_min_eigenvalue: float
    W_condition: float
    stable: bool


def hull_distance(A: ArrayLike, vertices: Sequence[ArrayLike]) -> tuple[float, FloatArray]:
    """Distance from ``A`` to ``conv(vertices)`` in the entrywise infinity norm (an LP).

    Args:
        A: Matrix ``(n, n)``.
        vertices: ``M >= 1`` matrices ``(n, n)``.

    Returns:
        ``(distance, weights)``, ``weights`` ``(M,)`` on the simplex.
    """
    A = np.asarray(A, dtype=float)
    if len(vertices) == 0:
        raise SynthesisError("hull_distance needs at least one vertex")
    V = np.stack([np.asarray(v, dtype=float) for v in vertices])
    if V.shape[1:] != A.shape:
        raise SynthesisError(f"vertices must be {A.shape}, got {V.shape[1:]}")
    lam = cp.Variable(V.shape[0], nonneg=True)
    t = cp.Variable()
    # residual = vec(A) - V_flat^T lambda; |residual| <= t entrywise.
    residual = A.reshape(-1) - V.reshape(V.shape[0], -1).T @ lam
    problem = cp.Problem(cp.Minimize(t), [cp.sum(lam) == 1, residual <= t, -residual <= t])
    problem.solve(solver=cp.CLARABEL)
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or lam.value is None:
        raise BMIInfeasible(f"convex-hull LP {problem.status}")
    weights = np.clip(np.array(lam.value, dtype=float), 0.0, None)
    weights /= weights.sum()
    # Recompute the distance in numpy from the weights: the LP value is not trusted.
    distance = float(np.max(np.abs(A - np.tensordot(weights, V, axes=1))))
    return distance, weights


def lyapunov_rate(A: ArrayLike, W: ArrayLike) -> float:
    """Smallest ``b`` with ``[[W, A W], [*, b^2 W]] >= 0``: ``||L^-1 A L||_2``, ``W = L L^T``.

    Args:
        A: Matrix ``(n, n)``.
        W: Symmetric positive definite ``(n, n)``.
    """
    try:
        return float(np.linalg.norm(whiten(A, W), 2))
    except np.linalg.LinAlgError:
        raise SynthesisError("lyapunov_rate: W is not positive definite") from None


def certify(A: ArrayLike, vertices: Sequence[ArrayLike], W: ArrayLike) -> Certificate:
    """Theorem 2's hull LP plus a direct Lyapunov check of the true ``A`` with ``W``.

    Args:
        A: True final Jacobian ``(n, n)``.
        vertices: Linear models ``Abar^l`` of the accepted steps.
        W: Last Lyapunov weight ``(n, n)``.
    """
    A = np.asarray(A, dtype=float)
    W = np.asarray(W, dtype=float)
    eig_W = np.linalg.eigvalsh(0.5 * (W + W.T))
    if eig_W[0] <= 0.0 or float(np.max(np.abs(W - W.T))) > 1e-12 * float(np.max(np.abs(W))):
        raise SynthesisError(f"certify: W is not positive definite (lambda_min {eig_W[0]:.3g})")
    distance, weights = hull_distance(A, vertices)
    in_hull = distance <= HULL_ATOL * max(1.0, float(np.max(np.abs(A))))
    rate = lyapunov_rate(A, W)
    vertex_rates = np.array([lyapunov_rate(v, W) for v in vertices])
    active = weights > ACTIVE_WEIGHT
    return Certificate(
        in_hull=bool(in_hull),
        hull_distance=distance,
        hull_weights=weights,
        lyapunov_rate=rate,
        vertex_rates=vertex_rates,
        common_certificate=bool(in_hull and np.all(vertex_rates[active] < 1.0)),
        spectral_radius=spectral_radius(A),
        W_min_eigenvalue=float(eig_W[0] / eig_W[-1]),
        W_condition=float(eig_W[-1] / eig_W[0]),
        stable=bool(rate < 1.0),
    )
