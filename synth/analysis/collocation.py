r"""Gauss-Legendre collocation for linear time-varying systems, with exact derivatives.

For ``Phi' = J(t) Phi``, ``Phi(0) = I`` on ``[0, T]`` split into ``N`` steps ``h_k``
(equal, graded by :func:`graded_edges` or refined by :func:`refine_pairs`), the ``s =
3`` stage Gauss-Legendre method with ``J_ki = J(t_k + c_i h)`` tabulated at the stage
times gives per step the propagator

    R_k = I + h sum_i b_i J_ki Z_ki,     Z_k = S_k^-1 (1 (x) I),
    S_k = I - h (A (x) I) blockdiag(J_k1, ..., J_ks)             ((s n) x (s n)),

``Z_ki`` the stage values (``n x n``), and ``Phi(T) ~ R_{N-1} ... R_0``. The method is
A-stable and of order ``2 s = 6`` at the step ends for smooth ``J``, so it handles the
stiff output dynamics of a virtual-constraint loop (double pole near -292 rad/s) with
steps far longer than an explicit method could take. Halving ``h`` shrinks the error by
``2^6 = 64``, which :func:`richardson_error` uses as the error estimate.

**Exact derivatives.** A perturbation ``dJ_ki`` of the tabulated Jacobians changes the
propagator by ``dR_k = sum_i Lam_ki dJ_ki Z_ki`` with ``Lam_k = h (b^T (x) I)
(I - h blockdiag(J_k) (A (x) I))^-1`` (push-through identity), so

    d Phi(T) = sum_{k,i} P_k Lam_ki dJ_ki Z_ki Phi_k,

``Phi_k = R_{k-1} ... R_0`` and ``P_k = R_{N-1} ... R_{k+1}``. These are the derivatives
of the computed ``Phi(T)`` itself (forward sensitivity of the discrete scheme), not a
separate approximation: they agree with central differences of this module's ``Phi(T)``
up to the differencing error.

**Block upper-triangular systems** ``[[J11, J12], [0, J22]]`` (Theorem 1's augmented
loop): the propagator is ``[[R11, R12], [0, R22]]`` with ``R11`` and ``R22`` the
propagators of ``J11`` and ``J22`` alone and ``R12`` from :func:`coupling_propagators`,
so neither diagonal block costs the other's solves.

Shapes: ``J`` is ``(N, s, n, n)``; every per-step result has a leading ``N``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "GAUSS_STAGES",
    "GAUSS_A",
    "GAUSS_B",
    "GAUSS_C",
    "GAUSS_ALPHA",
    "GAUSS_ALPHA2",
    "ORDER",
    "Propagators",
    "stage_times",
    "stage_matrix",
    "stage_rhs",
    "weighted_sum",
    "graded_edges",
    "propagators",
    "coupling_propagators",
    "driven_propagators",
    "second_order",
    "second_order_propagators",
    "second_order_adjoint_weights",
    "transition",
    "product",
    "block_triangular_product",
    "suffix_products",
    "richardson_error",
    "pair_errors",
    "refine_pairs",
]

Array = np.ndarray

_r15 = np.sqrt(15.0)
#: Number of stages.
GAUSS_STAGES = 3
#: Stage abscissae ``c`` in ``[0, 1]``.
GAUSS_C = np.array([0.5 - _r15 / 10.0, 0.5, 0.5 + _r15 / 10.0])
#: Weights ``b``.
GAUSS_B = np.array([5.0 / 18.0, 4.0 / 9.0, 5.0 / 18.0])
#: Butcher matrix ``A``.
GAUSS_A = np.array(
    [
        [5.0 / 36.0, 2.0 / 9.0 - _r15 / 15.0, 5.0 / 36.0 - _r15 / 30.0],
        [5.0 / 36.0 + _r15 / 24.0, 2.0 / 9.0, 5.0 / 36.0 - _r15 / 24.0],
        [5.0 / 36.0 + _r15 / 30.0, 2.0 / 9.0 + _r15 / 15.0, 5.0 / 36.0],
    ]
)
#: Order of the method at the step ends.
ORDER = 2 * GAUSS_STAGES
#: ``alpha = A^-1``, ``alpha 1`` and ``alpha^T b`` (the stage equations divided by ``A``).
GAUSS_ALPHA = np.linalg.inv(GAUSS_A)
#: ``alpha^2`` (the second-order stage equations divided by ``A^2``).
GAUSS_ALPHA2 = GAUSS_ALPHA @ GAUSS_ALPHA


def stage_times(edges: Array) -> Array:
    """Stage times ``t_k + c_i h_k`` of the steps between ``edges`` ``(N + 1,)``: ``(N, s)`` s."""
    edges = np.asarray(edges, dtype=float)
    h = np.diff(edges)
    return edges[:-1, None] + GAUSS_C[None, :] * h[:, None]


def graded_edges(T: float, steps: int, rate: float = 0.0, ratio: float = 1.0) -> Array:
    """Step edges on ``[0, T]`` with density ``1 + (ratio - 1) exp(-rate t)`` (relative).

    A fast decaying mode ``exp(-lam t)`` excited at ``t = 0`` gives local errors
    ``~ (h lam)^(2s+1) exp(-lam t)``; density ``~ exp(-lam t / (2s + 1))`` spreads them
    evenly, so ``rate = lam / (ORDER + 1)``. The first step is ``ratio`` times shorter
    than the last ones; ``ratio = 1`` gives equal steps. The edges of ``steps / 2`` are
    every other edge of ``steps`` (Richardson pairs share them).
    """
    sigma = np.linspace(0.0, 1.0, steps + 1)
    if ratio == 1.0 or rate <= 0.0:
        return sigma * T

    def cumulative(t: Array) -> Array:
        return t + (ratio - 1.0) * (1.0 - np.exp(-rate * t)) / rate

    target = sigma * cumulative(np.array(T))
    t = sigma * T
    for _ in range(60):  # Newton on the monotone, convex-concave cumulative density
        g = cumulative(t) - target
        t = np.clip(t - g / (1.0 + (ratio - 1.0) * np.exp(-rate * t)), 0.0, T)
    t[0], t[-1] = 0.0, T
    return t


@dataclass(frozen=True, eq=False)
class Propagators:
    """Per-step results of :func:`propagators` for one ``J`` table.

    Attributes:
        h: Step lengths ``(N,)``, s.
        R: Step propagators ``(N, n, n)``.
        Z: Stage values ``(N, s, n, n)`` (for ``Phi_k = I``).
        stage_matrix: ``S_k`` ``(N, s n, s n)`` (kept for the coupling block); None from
            :func:`second_order_propagators`.
        reduced_matrix: The ``M`` ``(N, s n_q, s n_q)`` of
            :func:`second_order_propagators` (for :func:`second_order_adjoint_weights`),
            else None.
    """

    h: Array
    R: Array
    Z: Array
    stage_matrix: Array | None
    reduced_matrix: Array | None = None

    def adjoint_weights(self, J: Array) -> Array:
        """``Lam_ki`` ``(N, s, n, n)`` of the exact derivative (module docstring)."""
        N, s, n, _ = J.shape
        h = self.h[:, None, None]
        # S~ = I - h blockdiag(J) (A (x) I): block (i, j) is -h a_ij J_i
        St = _identity_minus(self.h, J[:, :, :, None, :])
        # Lam^T = h S~^-T (b (x) I)
        rhs = (h[:, :, :, None] * (GAUSS_B[:, None, None] * np.eye(n))[None]).reshape(N, s * n, n)
        X = np.linalg.solve(np.swapaxes(St, 1, 2), rhs)  # (N, s n, n)
        return np.swapaxes(X.reshape(N, s, n, n), 2, 3)


def stage_matrix(J: Array, h: Array) -> Array:
    """``S_k = I - h (A (x) I) blockdiag(J_k)`` ``(N, s n, s n)``: blocks ``-h a_ij J_j``."""
    return _identity_minus(h, np.swapaxes(J, 1, 2)[:, None])


def _identity_minus(h: Array, blocks: Array) -> Array:
    """``I - h_k a_ij X[k, i, :, j, :]`` ``(N, s n, s n)``.

    ``X`` is ``blocks`` broadcast to ``(N, s, n, s, n)``. Written in place: these are the
    largest arrays of a step sweep.
    """
    N, n = h.size, blocks.shape[-1]
    s = GAUSS_STAGES
    stages = np.empty((N, s, n, s, n))
    np.multiply(
        -(h[:, None, None, None, None] * GAUSS_A[None, :, None, :, None]), blocks, out=stages
    )
    out = stages.reshape(N, s * n, s * n)
    diagonal = np.arange(s * n)
    out[:, diagonal, diagonal] += 1.0
    return out


def propagators(J: Array, edges: Array) -> Propagators:
    """Gauss-Legendre step propagators of ``Phi' = J Phi`` from ``J`` at :func:`stage_times`.

    Args:
        J: ``(N, s, n, n)`` Jacobians at the stage times of the steps.
        edges: Step edges ``(N + 1,)``, s.
    """
    N, s, n, _ = J.shape
    if s != GAUSS_STAGES:
        raise ValueError(f"need {GAUSS_STAGES} stages per step, got {s}")
    h = np.diff(np.asarray(edges, dtype=float))
    if h.size != N:
        raise ValueError(f"{N} steps of J but {h.size} between the edges")
    S = stage_matrix(J, h)
    ones = np.broadcast_to(np.tile(np.eye(n), (s, 1)), (N, s * n, n))
    Z = np.linalg.solve(S, ones).reshape(N, s, n, n)
    R = np.eye(n) + weighted_sum(h, J @ Z)
    return Propagators(h=h, R=R, Z=Z, stage_matrix=S)


def coupling_propagators(first: Propagators, J11: Array, J12: Array, Z2: Array) -> Array:
    """Off-diagonal blocks ``R12`` ``(N, n1, n2)`` of a block-triangular system.

    For ``[[J11, J12], [0, J22]]`` (or, transposed in roles, the lower block of a
    lower-triangular one): ``first`` are the :func:`propagators` of ``J11``, ``J12`` is
    ``(N, s, n1, n2)`` at the stage times and ``Z2`` ``(N, s, n2, n2)`` the stage values
    of the driving block (its :class:`Propagators` ``Z``, or exact values when that block
    is solved exactly). Stage equations of the coupled block: ``Z12 = S11^-1 h (A (x) I)
    [J12_j Z2_j]``, ``R12 = h sum_i b_i (J11_i Z12_i + J12_i Z2_i)``.
    """
    return driven_propagators(first, J11, J12 @ Z2)[0]


def driven_propagators(first: Propagators, J11: Array, F: Array) -> tuple[Array, Array]:
    """``(R12, Z12)`` of ``X' = J11 X + F(t)``, ``X(t_k) = 0``, per step.

    ``F`` ``(N, s, n1, n2)`` is the drive at the stage times (for a coupled block
    ``J12 Z2``); ``first`` the :func:`propagators` of ``J11``. ``R12`` ``(N, n1, n2)`` is
    ``X`` at the step ends, ``Z12`` ``(N, s, n1, n2)`` the stage values.
    """
    N, s, n1, n2 = F.shape
    if first.stage_matrix is None:
        raise ValueError("driven blocks need the full stage matrix (propagators, not second_order)")
    Z12 = np.linalg.solve(first.stage_matrix, stage_rhs(first.h, F)).reshape(N, s, n1, n2)
    return weighted_sum(first.h, J11 @ Z12 + F), Z12


def weighted_sum(h: Array, X: Array) -> Array:
    """``h_k sum_i b_i X_ki`` ``(N, a, b)`` of stage arrays ``X`` ``(N, s, a, b)``."""
    return np.tensordot(GAUSS_B, X, axes=(0, 1)) * h[:, None, None]


def stage_rhs(h: Array, F: Array) -> Array:
    """``h_k sum_j a_ij F_kj`` stacked over ``i``: ``(N, s a, b)`` from ``F`` ``(N, s, a, b)``."""
    N, s, a, b = F.shape
    out = np.tensordot(GAUSS_A, F, axes=(1, 1))  # (s, N, a, b)
    return (np.moveaxis(out, 0, 1) * h[:, None, None, None]).reshape(N, s * a, b)


def second_order(J: Array, n_q: int) -> bool:
    """Whether ``J`` ``(N, s, n, n)`` has the rows ``[J_qq, I]`` of a second-order system.

    ``x = (q, v)`` with ``q' = v + J_qq q`` to first order (``J_qv = I`` exactly, e.g. a
    mechanical ``F_x`` minus an observer gain times a configuration measurement ``C =
    [C_q, 0]``): the case :func:`second_order_propagators` reduces.
    """
    n = J.shape[-1]
    return 0 < n_q < n and 2 * n_q == n and np.array_equal(J[..., :n_q, n_q:], _eye_like(J, n_q))


def _eye_like(J: Array, n_q: int) -> Array:
    return np.broadcast_to(np.eye(n_q), (*J.shape[:-2], n_q, n_q))


def second_order_propagators(J: Array, edges: Array, n_q: int) -> Propagators:
    r""":func:`propagators` of a :func:`second_order` ``J``, from ``s n_q`` stage unknowns.

    The same discrete scheme (equal to :func:`propagators` to round-off), solved
    differently: with ``alpha = A^-1`` the stage equations read ``(alpha (x) I) Delta =
    h blockdiag(J) (1 (x) I + Delta)``, ``Delta_i = Z_i - I``; their ``q`` rows give the
    ``v`` rows explicitly, ``Z^v_i = (alpha Delta^q)_i / h - J_qq,i Z^q_i`` (``J_qv = I``),
    which leaves ``M Delta^q = r`` ``(s n_q x s n_q)``,

        M_ij = (alpha^2)_ij I - h alpha_ij (J_qq,j + J_vv,i) - delta_ij h^2 K_i,
        r_i = [h sum_j alpha_ij J_qq,j + h^2 K_i,  h (alpha 1)_i I],
        K_i = J_vq,i - J_vv,i J_qq,i.

    Eliminating ``Z^v`` needs no pivot (``J_qv = I``), so ``M`` is invertible exactly when
    the full stage matrix is; an LU of ``s n_q`` unknowns costs an eighth of ``s n``'s.
    ``stage_matrix`` is None (the coupling blocks need a full stage matrix).
    """
    N, s, n, _ = J.shape
    if not second_order(J, n_q):
        raise ValueError("J is not of second-order form [J_qq, I] in its first n_q rows")
    h = np.diff(np.asarray(edges, dtype=float))
    if h.size != N:
        raise ValueError(f"{N} steps of J but {h.size} between the edges")
    p = n_q
    Jqq = J[..., :p, :p]
    out, Kq = _second_order_matrix(J, h, p)
    ha = h[:, None, None] * GAUSS_ALPHA[None]  # (N, s, s): h alpha_ij
    hh = (h * h)[:, None, None]
    rhs = np.empty((N, s, p, n))
    rhs[..., :p] = np.einsum("kij,kjab->kiab", ha, Jqq) + hh[:, None] * Kq
    rhs[..., p:] = 0.0
    rho = GAUSS_ALPHA @ np.ones(s)
    for i in range(s):
        rhs[:, i, :, p:] += (h[:, None, None] * rho[i]) * np.eye(p)
    Dq = np.linalg.solve(out, rhs.reshape(N, s * p, n)).reshape(N, s, p, n)
    Z = np.empty((N, s, n, n))
    Zq = Z[:, :, :p]
    np.copyto(Zq, Dq)
    Zq[..., :p] += np.eye(p)
    aDq = np.einsum("ij,kjab->kiab", GAUSS_ALPHA, Dq) / h[:, None, None, None]
    Z[:, :, p:] = aDq - Jqq @ Zq
    # R - I = h sum_i b_i J_i Z_i; its q rows are h sum_i b_i (J_qq Z^q + Z^v)_i =
    # sum_j (alpha^T b)_j Delta^q_j, its v rows one product [h b_i J_v,i]_i [Z_i]_i
    R = np.empty((N, n, n))
    R[:, :p] = np.tensordot(GAUSS_ALPHA.T @ GAUSS_B, Dq, axes=(0, 1))
    Jv = (h[:, None, None, None] * GAUSS_B[None, :, None, None]) * J[:, :, p:]
    R[:, p:] = np.swapaxes(Jv, 1, 2).reshape(N, p, s * n) @ Z.reshape(N, s * n, n)
    R += np.eye(n)
    return Propagators(h=h, R=R, Z=Z, stage_matrix=None, reduced_matrix=out)


def _second_order_matrix(J: Array, h: Array, p: int) -> tuple[Array, Array]:
    """``M`` ``(N, s p, s p)`` of :func:`second_order_propagators` and ``K_i`` ``(N, s, p, p)``."""
    N, s = J.shape[:2]
    Jqq, Jvq, Jvv = J[..., :p, :p], J[..., p:, :p], J[..., p:, p:]
    Kq = Jvq - Jvv @ Jqq  # (N, s, p, p)
    ha = h[:, None, None] * GAUSS_ALPHA[None]  # (N, s, s): h alpha_ij
    M = np.empty((N, s, p, s, p))
    np.add(Jqq.transpose(0, 2, 1, 3)[:, None], Jvv[:, :, :, None, :], out=M)
    M *= -ha[:, :, None, :, None]
    out = M.reshape(N, s * p, s * p)
    out += np.kron(GAUSS_ALPHA2, np.eye(p))
    hh = (h * h)[:, None, None]
    for i in range(s):
        M[:, i, :, i, :] -= hh * Kq[:, i]
    return out, Kq


def second_order_adjoint_weights(prop: Propagators, J: Array, n_q: int) -> Array:
    r""":meth:`Propagators.adjoint_weights` of a :func:`second_order` ``J``, on ``s n_q`` unknowns.

    ``Lam = h (b^T (x) I) S~^-1`` solves ``Lam_i = h b_i I + h sum_j a_ji Lam_j J_j``;
    with columns ``Lam_i = [Lq_i, Lv_i]`` (``q`` and ``v`` parts) its ``v`` columns give
    the ``q`` columns explicitly (``J_qv = I``), ``Lq_i = (Lv alpha)_i / h - beta_i E_v -
    Lv_i J_vv,i`` with ``beta = alpha^T b``, ``E_v = [0; I]``, and ``Lv`` solves ``Lv M =
    r`` with the same ``M`` as :func:`second_order_propagators`' stage equations and

        r_i = h^2 beta_i (E_q - E_v J_qq,i) + h (alpha^T beta)_i E_v.

    Equal to :meth:`Propagators.adjoint_weights` to round-off, from ``M^T`` ``(s n_q x
    s n_q)`` instead of the full ``s n`` stage matrix (``prop.reduced_matrix`` if kept).
    """
    N, s, n, _ = J.shape
    if not second_order(J, n_q):
        raise ValueError("J is not of second-order form [J_qq, I] in its first n_q rows")
    p, h = n_q, prop.h
    M = prop.reduced_matrix if prop.reduced_matrix is not None else _second_order_matrix(J, h, p)[0]
    beta = GAUSS_ALPHA.T @ GAUSS_B
    gamma = GAUSS_ALPHA.T @ beta
    hh = (h * h)[:, None, None]
    # r^T_i (p, n): [h^2 beta_i I, h gamma_i I - h^2 beta_i J_qq,i^T]
    rhs = np.zeros((N, s, p, n))
    rhs[..., p:] = -(hh[:, None] * beta[None, :, None, None]) * np.swapaxes(J[..., :p, :p], -1, -2)
    for i in range(s):
        rhs[:, i, :, :p] += (hh * beta[i]) * np.eye(p)
        rhs[:, i, :, p:] += (h[:, None, None] * gamma[i]) * np.eye(p)
    LvT = np.linalg.solve(np.swapaxes(M, -1, -2), rhs.reshape(N, s * p, n)).reshape(N, s, p, n)
    Lam = np.empty((N, s, n, n))
    Lam[..., p:] = np.swapaxes(LvT, -1, -2)
    # Lq_i^T = sum_j alpha_ji Lv_j^T / h - beta_i E_v^T - J_vv,i^T Lv_i^T
    LqT = np.einsum("ji,kjab->kiab", GAUSS_ALPHA, LvT) / h[:, None, None, None]
    LqT -= np.swapaxes(J[..., p:, p:], -1, -2) @ LvT
    LqT[..., p:] -= beta[None, :, None, None] * np.eye(p)
    Lam[..., :p] = np.swapaxes(LqT, -1, -2)
    return Lam


def transition(R: Array) -> tuple[Array, Array]:
    """``(Phi(T), Phi_k)``: the product ``R_{N-1} ... R_0`` and the prefix products.

    ``Phi_k = R_{k-1} ... R_0`` ``(N, n, n)`` (``Phi_0 = I``) is the transition matrix at the
    start of step ``k``.
    """
    N, n, _ = R.shape
    prefix = np.empty_like(R)
    Phi = np.eye(n)
    for k in range(N):
        prefix[k] = Phi
        Phi = R[k] @ Phi
    return Phi, prefix


def product(R: Array) -> Array:
    """``R_{N-1} ... R_0`` of ``R`` ``(N, n, n)`` by pairwise products on stacks.

    The value of :func:`transition` (to round-off: another association) in ``log2 N``
    stacked matrix products instead of ``N`` single ones.
    """
    X = np.asarray(R)
    if X.shape[0] == 0:
        return np.eye(X.shape[-1])
    while X.shape[0] > 1:
        k = X.shape[0] - X.shape[0] % 2
        P = X[1:k:2] @ X[0:k:2]
        X = np.concatenate([P, X[k:]]) if k < X.shape[0] else P
    return X[0]


def block_triangular_product(R11: Array, R12: Array, R22: Array) -> Array:
    """:func:`product` of the steps ``[[R11, R12], [0, R22]]`` ``(N, a + b, a + b)``.

    Pairs combine as ``[[B11 A11, B11 A12 + B12 A22], [0, B22 A22]]``: the zero block is
    never multiplied.
    """
    X11, X12, X22 = R11, R12, R22
    while X11.shape[0] > 1:
        k = X11.shape[0] - X11.shape[0] % 2
        a11, a12, a22 = X11[0:k:2], X12[0:k:2], X22[0:k:2]
        b11, b12, b22 = X11[1:k:2], X12[1:k:2], X22[1:k:2]
        P11, P12, P22 = b11 @ a11, b11 @ a12 + b12 @ a22, b22 @ a22
        if k < X11.shape[0]:
            P11 = np.concatenate([P11, X11[k:]])
            P12 = np.concatenate([P12, X12[k:]])
            P22 = np.concatenate([P22, X22[k:]])
        X11, X12, X22 = P11, P12, P22
    a, b = R11.shape[-1], R22.shape[-1]
    out = np.zeros((a + b, a + b))
    out[:a, :a], out[:a, a:], out[a:, a:] = X11[0], X12[0], X22[0]
    return out


def suffix_products(R: Array, left: Array | None = None) -> Array:
    """``left @ R_{N-1} ... R_{k+1}`` for every step ``k``, ``(N, m, n)``.

    ``left`` ``(m, n)`` (default ``I``) folds an outer factor in (e.g. the rest of a
    multi-domain product), which is cheaper than multiplying afterwards.
    """
    N, n, _ = R.shape
    acc = np.eye(n) if left is None else np.asarray(left, dtype=float)
    out = np.empty((N, acc.shape[0], n))
    for k in range(N - 1, -1, -1):
        out[k] = acc
        acc = acc @ R[k]
    return out


def pair_errors(
    fine: Array, coarse: Array, left: Array | None = None, right: Array | None = None
) -> Array:
    """Share of each pair of fine steps in the error of ``left Phi(T) right`` (relative).

    ``fine`` ``(2 M, n, n)`` and ``coarse`` ``(M, n, n)`` are the step propagators on edges
    ``e`` and ``e[::2]``. The local error of a pair is ``(R^c_p - R_2p+1 R_2p) / (2^p - 1)``
    (order ``p`` = ``ORDER``); it reaches ``Phi(T)`` through the fine products after and
    before the pair, and the result through the outer factors ``left`` and ``right``
    (e.g. the rest of a multi-domain product). Max norm relative to ``max |left Phi
    right|``; returns ``(M,)``.
    """
    n = fine.shape[-1]
    left = np.eye(n) if left is None else left
    right = np.eye(n) if right is None else right
    Phi, prefix = transition(fine)
    suffix = suffix_products(fine, left)
    pair = fine[1::2] @ fine[0::2]
    delta = suffix[1::2] @ (coarse - pair) @ (prefix[0::2] @ right)
    scale = float(np.max(np.abs(left @ Phi @ right))) or 1.0
    return np.max(np.abs(delta), axis=(1, 2)) / (2**ORDER - 1) / scale


def refine_pairs(edges: Array, errors: Array, tol: float) -> Array:
    """Halve both steps of every pair whose error share exceeds its part of ``tol``.

    ``edges`` ``(2 M + 1,)``, ``errors`` ``(M,)`` from :func:`pair_errors`. Shares above
    ``tol / M`` (an even split) are refined, and always the largest, so each call makes
    progress; pairs stay aligned with ``edges[::2]``.
    """
    M = errors.size
    marked = errors > tol / M
    marked[int(np.argmax(errors))] = True
    out = [edges[0]]
    for p in range(M):
        e0, e1, e2 = edges[2 * p], edges[2 * p + 1], edges[2 * p + 2]
        if marked[p]:
            out += [0.5 * (e0 + e1), e1, 0.5 * (e1 + e2), e2]
        else:
            out += [e1, e2]
    return np.array(out)


def richardson_error(fine: Array, coarse: Array) -> float:
    """Estimated max-norm error of ``fine`` (step ``h``) from ``coarse`` (step ``2 h``).

    For a method of order ``p``, ``fine - exact ~ (coarse - fine) / (2^p - 1)``; returned
    relative to ``max |fine|``.
    """
    scale = float(np.max(np.abs(fine))) or 1.0
    return float(np.max(np.abs(coarse - fine))) / (2**ORDER - 1) / scale
