"""The trace-form certified rate: a smooth decay rate that carries its transient bound.

For ``gamma > rho(A)`` the Stein equation

    (A / gamma) W (A / gamma)^T - W + I = 0,   W = sum_k (A/gamma)^k (A/gamma)^T^k,

has a solution ``W_gamma >= I``, and ``A W Aᵀ = gamma² (W - I) <= gamma² W``. Its trace
``T(gamma) = sum_k ||(A/gamma)^k||_F²`` falls from ``+inf`` at ``rho(A)`` to ``n`` as
``gamma -> inf``. The trace-certified rate is

    gamma_kappa(A) = min { gamma : tr W_gamma <= kappa }     (kappa > n),

the root of ``T(gamma) = kappa``. There ``I <= W <= kappa I``, so ``W`` certifies
``||A^k||_2 <= sqrt(kappa) gamma_kappa^k`` for every ``k`` -- the same meaning of
``kappa`` as the BMI's ``I <= W <= kappa I`` -- and ``gamma_kappa`` is a smooth function
of ``A`` (unlike ``rho``), so BFGS minimises it well. Its gradient along sensitivities
``dA_i`` is two Stein solves: with ``P`` the solution of the transposed equation
(``(A/g)^T P (A/g) - P + I = 0``), ``dT/dA_i = 2 tr(P A W dA_i^T) / g²`` at fixed
``g`` and ``dT/dg = -2 tr(P A W A^T) / g³``; the implicit function theorem gives
``d gamma / dA_i = -(dT/dA_i) / (dT/dg)``.

In particular ``max_k ||A^k|| gamma^-k <= sqrt(tr W_gamma)`` for every ``gamma > rho``.
Nothing here knows about robots.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize
from numpy.typing import ArrayLike, NDArray

from synth.errors import SynthesisError
from synth.spectra import spectral_radius

__all__ = ["TraceRate", "trace_weight", "trace_rate"]

FloatArray = NDArray[np.float64]

#: Relative tolerance of the root ``tr W_gamma = kappa`` in ``gamma``.
RATE_RTOL = 1e-12


@dataclass(frozen=True)
class TraceRate:
    """:func:`trace_rate` of one matrix.

    Attributes:
        rate: ``gamma_kappa(A)``.
        gradient: ``d gamma_kappa / d theta_i`` along the given sensitivities ``(p,)``
            (empty without them).
        W: The certificate ``(n, n)``: ``A W A^T <= rate² W``, ``I <= W``,
            ``tr W = kappa``.
    """

    rate: float
    gradient: FloatArray
    W: FloatArray


def trace_weight(A: ArrayLike, gamma: float) -> FloatArray:
    """``W_gamma`` ``(n, n)``: the solution of ``(A/gamma) W (A/gamma)^T - W + I = 0``.

    Raises:
        SynthesisError: ``gamma <= rho(A)`` (no solution with ``W >= I``).
    """
    A = np.asarray(A, dtype=float)
    if not gamma > spectral_radius(A):
        raise SynthesisError(
            f"trace_weight: gamma {gamma:.6g} <= rho(A) = {spectral_radius(A):.6g}"
        )
    return _stein(A, gamma)


def _stein(A: FloatArray, gamma: float) -> FloatArray:
    """:func:`trace_weight` without its check (the caller keeps ``gamma > rho(A)``)."""
    W = scipy.linalg.solve_discrete_lyapunov(A / gamma, np.eye(A.shape[0]))
    return 0.5 * (W + W.T)


def trace_rate(A: ArrayLike, kappa: float, dA: ArrayLike | None = None) -> TraceRate:
    """``gamma_kappa(A)`` (module docstring), its certificate and gradient along ``dA``.

    Args:
        A: Matrix ``(n, n)``.
        kappa: Trace cap, ``> n``: the transient bound is ``sqrt(kappa)``.
        dA: Sensitivities ``(p, n, n)``, or ``None`` for no gradient.

    Raises:
        SynthesisError: ``kappa <= n``.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    if not kappa > n:
        raise SynthesisError(f"trace_rate: kappa {kappa:g} must exceed the dimension {n}")
    log_kappa = math.log(kappa)

    if not np.any(A):
        return TraceRate(0.0, np.zeros(0 if dA is None else np.shape(dA)[0]), np.eye(n))
    rho = spectral_radius(A)

    def excess(gamma: float) -> float:  # every gamma tried is above rho
        return math.log(float(np.trace(_stein(A, gamma)))) - log_kappa

    hi = 2.0 * max(float(np.linalg.norm(A, 2)), rho)
    while excess(hi) > 0.0:
        hi *= 2.0
    # T(gamma) grows without bound as gamma falls to rho (to 0 for a nilpotent A):
    # halve the distance to rho until the root is bracketed
    lo = hi
    for _ in range(200):
        lo = rho + 0.5 * (lo - rho)
        if excess(lo) > 0.0:
            break
    else:
        raise SynthesisError(
            f"trace_rate: no gamma above rho(A) = {rho:.6g} reaches tr W = {kappa:g}"
        )
    gamma = scipy.optimize.brentq(excess, lo, hi, xtol=1e-300, rtol=RATE_RTOL)
    W = _stein(A, gamma)
    if dA is None:
        return TraceRate(gamma, np.zeros(0), W)
    dA = np.asarray(dA, dtype=float)
    P = scipy.linalg.solve_discrete_lyapunov((A / gamma).T, np.eye(n))
    PAW = P @ A @ W
    dT = 2.0 * np.einsum("ij,kij->k", PAW, dA) / gamma**2
    dT_dgamma = -2.0 * float(np.trace(PAW @ A.T)) / gamma**3
    return TraceRate(gamma, -dT / dT_dgamma, W)
