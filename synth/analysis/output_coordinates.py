"""Numerics of the output coordinates ``w = [O; Q] x`` of the linearized closed loop.

The slow charts ``Q_k`` (:func:`slow_rows`), the closed-form exponential of the constant
fast block ``A_out`` (:func:`expm2`, :func:`fast_exponentials`) and the exact weights of
its forced response (:func:`fast_response`), which :class:`FastTerms` holds per table of
steps; see :mod:`synth.analysis.linearization`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from synth.analysis import collocation

__all__ = [
    "FAST_QUADRATURE",
    "FastTerms",
    "slow_rows",
    "expm2",
    "fast_exponentials",
    "fast_response",
]

Array = np.ndarray


def slow_rows(Oy: Array, charts: Array | None = None) -> tuple[Array, Array]:
    """``(Q_k, cond)``: the slow chart of each step and its conditioning.

    ``Q_k`` ``(N, n_x - 2 n_u, n_x)``: orthonormal rows spanning ``ker O`` of the step;
    ``cond [O; Q_k]`` ``(N,)`` at the step's middle stage.

    ``ker O(t)`` (the zero-dynamics tangent, where ``w2`` lives) turns along the step, so
    no fixed chart serves a whole domain (the unactuated coordinates become singular where
    they stop moving along the gait; one averaged chart still met cond ~1e5 on fivelink).
    Within a step it barely turns, so the kernel at the step's middle stage (``Oy``
    ``(N, 2 n_u, n_x)``) keeps ``[O; Q_k]`` near orthogonal: there its singular values are
    those of ``O`` and 1. The charts are held fixed in the derivatives (the exact
    ``Phi11`` does not depend on them).
    """
    f2 = Oy.shape[-2]
    if charts is not None:
        T = np.concatenate([np.real(Oy), charts], axis=-2)
        return charts, np.linalg.cond(T)
    _, sv, Vt = np.linalg.svd(np.real(Oy))
    big = np.maximum(sv[:, 0], 1.0)
    small = np.minimum(sv[:, -1], 1.0)
    return np.ascontiguousarray(Vt[:, f2:, :]), big / small


def expm2(A2: Array, times: Array) -> Array:
    """``exp(A2 t)`` ``(..., 2, 2)`` for a real 2 x 2 ``A2`` at ``times`` ``(...)``.

    ``exp(A t) = exp(mu t) (c(t) I + s(t) (A - mu I))`` with ``mu = tr A / 2``, ``d2 = mu^2 -
    det A``: ``c = cosh, s = sinh(w t) / w`` for ``d2 = w^2 > 0``, ``cos`` and ``sin(w t) /
    w`` for ``d2 = -w^2 < 0``; ``s -> t`` as ``w -> 0`` (the critically damped gains sit
    at ``w ~ 0.6 rad/s``, far from both cases' round-off).
    """
    mu = 0.5 * np.trace(A2)
    d2 = mu * mu - np.linalg.det(A2)
    w = np.sqrt(abs(d2))
    t = np.asarray(times, dtype=float)
    if w * float(np.max(t, initial=0.0)) < 1e-8:
        c, sn = np.ones_like(t), t
    elif d2 > 0:
        c, sn = np.cosh(w * t), np.sinh(w * t) / w
    else:
        c, sn = np.cos(w * t), np.sin(w * t) / w
    B = A2 - mu * np.eye(2)
    return np.exp(mu * t)[..., None, None] * (
        c[..., None, None] * np.eye(2) + sn[..., None, None] * B
    )


def fast_exponentials(gains: Any, m: int, h: Array) -> tuple[Array, Array]:
    """``exp(A_out h_k)`` ``(N, 2m, 2m)`` and ``exp(A_out c_i h_k)`` ``(N, s, 2m, 2m)``.

    ``A_out = A2 (x) I_m``, ``A2 = [[0, 1], [-k0, -k1]]`` (:func:`expm2`).
    """
    k0, k1 = (float(g) for g in gains)
    A2 = np.array([[0.0, 1.0], [-k0, -k1]])
    times = np.concatenate([h[:, None], h[:, None] * collocation.GAUSS_C[None, :]], axis=1)
    e2 = expm2(A2, times)  # (N, 1 + s, 2, 2)
    full = np.einsum("kcij,ab->kciajb", e2, np.eye(m)).reshape(*times.shape, 2 * m, 2 * m)
    return full[:, 0], full[:, 1:]


#: Gauss-Legendre points of the quadrature in :func:`fast_response` (exact to round-off
#: for the exponential-times-quadratic integrands at ``|A_out| h`` of a few units).
FAST_QUADRATURE = 16


def fast_response(gains: Any, h: Array) -> Array:
    """Weights ``Psi`` of the forced fast response, ``(N, (1 + s) 2, s 2)``.

    For ``w1' = A_out w1 + g(t)`` on step ``k`` from ``w1 = 0``, with ``g`` the quadratic
    through its stage values ``g_j``: ``w1(t_k + c h) = sum_j (Psi2[k, c, j] (x) I_m) g_j``
    at ``c = 1`` (index 0) and the stage abscissae (indices 1..s); ``Psi2 = int_0^{c h}
    exp(A2 (c h - tau)) l_j(tau / h) dtau`` ``(2, 2)`` with ``l_j`` the Lagrange basis on
    the abscissae. Returned with rows ``(c, a)`` and columns ``(j, b)`` of ``Psi2[k, c, j,
    a, b]``, so that one matrix product with the drive stacked as ``(j, b)`` rows and
    ``(m, columns)`` columns applies every stage's 2 x 2 block (the ``I_m`` factor).
    """
    k0, k1 = (float(g) for g in gains)
    A2 = np.array([[0.0, 1.0], [-k0, -k1]])
    sig, wq = np.polynomial.legendre.leggauss(FAST_QUADRATURE)
    sig, wq = 0.5 * (sig + 1.0), 0.5 * wq
    ends = np.concatenate([[1.0], collocation.GAUSS_C])  # (1 + s,)
    c = collocation.GAUSS_C
    # Lagrange basis l_j at c_end * sigma_q: (1 + s, Q, s)
    pts = ends[:, None] * sig[None, :]
    basis = np.ones((*pts.shape, c.size))
    for j in range(c.size):
        for i in range(c.size):
            if i != j:
                basis[..., j] *= (pts - c[i]) / (c[j] - c[i])
    times = h[:, None, None] * ends[None, :, None] * (1.0 - sig)[None, None, :]  # (N, 1+s, Q)
    e2 = expm2(A2, times)  # (N, 1 + s, Q, 2, 2)
    scale = h[:, None, None] * ends[None, :, None] * wq[None, None, :]  # (N, 1+s, Q)
    psi2 = np.einsum("kcq,cqj,kcqab->kcjab", scale, basis, e2)
    N, ends_, s = psi2.shape[:3]
    return np.ascontiguousarray(psi2.transpose(0, 1, 3, 2, 4)).reshape(N, ends_ * 2, s * 2)


@dataclass(frozen=True, eq=False)
class FastTerms:
    """The H-independent terms of the fast block ``A_out`` on the steps of a mesh.

    They depend only on the controller's gains ``(k0, k1)`` and the step lengths, so they
    are computed once per table (:func:`synth.analysis.tables.domain_table`). Contiguous.

    Attributes:
        step: ``exp(A_out h_k)`` ``(N, 2 n_u, 2 n_u)``.
        stage: ``exp(A_out c_i h_k)`` ``(N, s, 2 n_u, 2 n_u)``.
        weights: :func:`fast_response` ``(N, (1 + s) 2, s 2)``.
    """

    step: Array
    stage: Array
    weights: Array

    @classmethod
    def of(cls, gains: Any, n_u: int, h: Array) -> FastTerms:
        """The terms for the gains ``(k0, k1)``, ``n_u`` outputs and step lengths ``h`` (s)."""
        step, stage = fast_exponentials(gains, n_u, h)
        c = np.ascontiguousarray
        return cls(c(step), c(stage), c(fast_response(gains, h)))
