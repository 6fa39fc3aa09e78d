r"""One local step of the paper's BMI (41)-(44), in ``(Delta, W)`` jointly, with a transient bound.

The paper's LMI (42), ``[[W, Abar W], [*, (1 - gamma) W]] > 0``, says
``Abar W Abar^T < c W`` with ``c = 1 - gamma``: the Lyapunov function
``V(x) = x^T W^-1 x`` of the linear model ``Abar(Delta) = A0 + sum Delta_k dA_k``
(eq. 35-36) decays by ``c`` per step. It is bilinear in ``(Delta, W)``.

Method: the convex-concave inner approximation of Tran Dinh, Gumussoy, Michiels & Diehl
("Combining convex-concave decompositions and linearization approaches for solving
BMIs", IEEE TAC 57(6), 2012). With ``P = W^-1`` the condition reads
``Abar P^-1 Abar^T < c P^-1``. The left side is jointly matrix-convex in ``(Abar, P)``;
the right side is convex in ``P`` and lies above its tangent at the current ``P0``,
``P^-1 >= 2 W0 - W0 P W0`` (``W0 = P0^-1``). So the LMI, linear in ``(Delta, P)``,

    [[c (2 W0 - W0 P W0), Abar(Delta)], [Abar(Delta)^T, P]] >= 0,

implies the BMI at ``(Delta, P^-1)`` (Schur complement), and it holds at
``(Delta, P) = (0, P0)`` whenever ``W0`` certifies ``A0`` at the rate ``sqrt(c)``. Every
step therefore moves ``Delta`` and ``W`` together, keeps a certificate, and never makes
the certified rate worse: the monotone descent the alternation of a ``Delta``-step with a
``W``-step lacked (Fares, Noll & Apkarian 2002).

The rate ``sqrt(c)`` enters bilinearly with ``P``; ``c`` is found by bisection on this
DPP problem (``c`` a parameter), the smallest feasible ``c`` to ``RATE_RTOL``.

*Transient bound.* ``W`` is normalised to ``I <= W <= kappa I`` (in ``P``:
``I / kappa <= P <= I``, linear). Then ``||Abar^k||_2 <= sqrt(kappa) sqrt(c)^k`` for every
``k``, and ``kappa`` is a setting with a meaning: the largest transient growth the
certificate allows. The same ``W`` certifies the TRUE Jacobian ``A`` at the rate
``||L^-1 A L||_2`` (``W = L L^T``), and the iteration accepts a step only on that rate.

All of it is computed in the coordinates whitened by ``W0 = L0 L0^T``: ``M = L0^-1 Abar
L0`` and ``Q = L0^T P L0`` (``Q = I`` at the start), so the LMI is
``[[c (2 I - Q), M], [M^T, Q]] >= 0`` with ``S0 / kappa <= Q <= S0``, ``S0 = L0^T L0``.

The trust region ``||Delta||^2 <= delta <= r^2`` is a second-order cone (LMI 43 by its
Schur complement), and ``G Delta <= h`` an optional linear constraint.

Every solution is rechecked in numpy (:func:`check_step`): ``W`` positive
definite in ``[I, kappa I]`` and ``||L^-1 Abar L||_2 <= sqrt(c)``, the trust region and
the linear constraint. Inside the bisection a solution the recheck refuses counts as
infeasible, whatever the solver's status said, so the step returned is always certified.
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from synth.errors import SynthesisError
from synth.spectra import spectral_radius  # the project's one definition, re-exported
from synth.synthesis.settings import DEFAULT_SOLVER_OPTIONS, KAPPA

__all__ = [
    "BMIStep",
    "bmi_step",
    "check_step",
    "certified_weight",
    "certified_rate",
    "transient_bound",
    "step_problem",
    "fit_lyapunov_W",
    "whiten",
    "lmi_matrix",
    "sensitivity_basis",
    "spectral_radius",
    "SENSITIVITY_RTOL",
    "RATE_RTOL",
    "BISECTIONS",
    "JOINT_MARGIN",
    "CHECK_RTOL",
]

FloatArray = NDArray[np.float64]

#: Bisection on ``c = rate^2`` stops when the feasible and infeasible ends are this close
#: (relative): one percent of the rate is far below the step-to-step change.
RATE_RTOL = 5e-3
#: Most bisection solves per step (the bracket shrinks at least 2x per solve).
BISECTIONS = 12
#: Margin of the whitened LMI (``>= JOINT_MARGIN * I``), standing in for strict ``> 0``
#: and above Clarabel's 1e-8 feasibility tolerance.
JOINT_MARGIN = 1e-7
#: Relative tolerance of the numpy recheck of the rate and of ``I <= W <= kappa I``: the
#: imposed margin covers solver round-off of ~1e-9, so 1e-6 is a clear pass or fail.
CHECK_RTOL = 1e-6
#: ``||Delta||^2 <= delta`` and ``||Delta|| <= r`` recheck tolerance (times ``max(1, r^2)``).
DELTA_ATOL = 1e-6
#: Tolerance of the recheck of ``G Delta <= h`` (times ``max(1, |h|)``).
LINEAR_ATOL = 1e-6

#: Sensitivities whose largest singular value is below this fraction of
#: ``max(1, ||A0||_2)`` count as zero (and as gauge directions in
#: :func:`sensitivity_basis`).
SENSITIVITY_RTOL = 1e-10
_ACCEPTED = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


@dataclass(frozen=True)
class BMIStep:
    """A checked joint step.

    Attributes:
        delta: Increment ``Delta`` ``(p,)`` in the caller's coordinates.
        W: Lyapunov weight ``(n, n)`` with ``I <= W <= kappa I``.
        rate: Certified rate of the linear model: ``||L^-1 Abar L||_2 <= rate``
            (``W = L L^T``); the paper's ``gamma = 1 - rate^2``.
        rate_start: Certified rate of ``A0`` with ``W0`` (the bisection's feasible end).
        kappa: The transient cap in force.
        predicted_radius: ``rho(Abar(Delta))`` (numpy eigenvalues).
        A_bar: The linear model ``(n, n)`` (Theorem 2's ``A^l``).
        delta_norm: ``||Delta||_2``. trust_radius: ``r``.
        W_condition: ``cond(W)``.
        lmi_margin: ``rate^2 - ||L^-1 Abar L||_2^2`` computed in numpy: the slack of
            ``Abar W Abar^T <= rate^2 W`` in the coordinates whitened by ``W``.
        solves: SDPs solved (bisection). seconds: Wall time of the step, s.
    """

    delta: FloatArray
    W: FloatArray
    rate: float
    rate_start: float
    kappa: float
    predicted_radius: float
    A_bar: FloatArray
    delta_norm: float
    trust_radius: float
    W_condition: float
    lmi_margin: float
    solves: int
    seconds: float

    @property
    def gamma(self) -> float:
        """The paper's decay rate ``gamma = 1 - rate^2`` of LMI (42) (negative if > 1)."""
        return 1.0 - self.rate**2


def fit_lyapunov_W(A: ArrayLike, bound: float) -> FloatArray:
    """Lyapunov weight ``W`` with ``A W A^T < bound^2 W``, normalised to ``lambda_min = 1``.

    Solves the Stein equation ``(A/b) W (A/b)^T - W + I = 0`` (needs ``b > rho(A)``),
    so ``A W A^T = b^2 (W - I) < b^2 W`` and ``||L^-1 A L||_2 < b`` for ``W = L L^T``.

    Args:
        A: Matrix ``(n, n)``.
        bound: ``b > rho(A)``.

    Returns:
        ``W`` ``(n, n)``, symmetric positive definite.
    """
    A = np.asarray(A, dtype=float)
    rho = spectral_radius(A)
    if not bound > rho:
        raise SynthesisError(f"fit_lyapunov_W: bound {bound:.6g} <= rho(A) = {rho:.6g}")
    W = scipy.linalg.solve_discrete_lyapunov(A / bound, np.eye(A.shape[0]))
    W = 0.5 * (W + W.T)
    return W / float(np.linalg.eigvalsh(W)[0])


def whiten(A: ArrayLike, W: ArrayLike) -> FloatArray:
    """``L^-1 A L`` for ``W = L L^T`` (Cholesky). ``A`` may be ``(n, n)`` or ``(p, n, n)``."""
    A = np.asarray(A, dtype=float)
    L = np.linalg.cholesky(np.asarray(W, dtype=float))
    AL = A @ L
    # One triangular solve for all p matrices: stack them side by side as (n, p*n).
    stacked = np.moveaxis(AL.reshape(-1, *A.shape[-2:]), 0, 1).reshape(A.shape[-2], -1)
    solved = scipy.linalg.solve_triangular(L, stacked, lower=True)
    out = np.moveaxis(solved.reshape(A.shape[-2], -1, A.shape[-1]), 1, 0)
    return out.reshape(A.shape)


def lmi_matrix(A_bar: ArrayLike, W: ArrayLike, rate: float) -> FloatArray:
    """The paper-form LMI left side ``[[W, Abar W], [W Abar^T, c W]]``, ``(2n, 2n)``.

    ``c = rate^2 = 1 - gamma`` (eq. 42); it is positive semidefinite iff
    ``Abar W Abar^T <= c W``, i.e. ``W`` certifies ``Abar`` at ``rate``.
    """
    A_bar = np.asarray(A_bar, dtype=float)
    W = np.asarray(W, dtype=float)
    AW = A_bar @ W
    return np.block([[W, AW], [AW.T, rate**2 * W]])


def sensitivity_basis(dA: ArrayLike, rtol: float = SENSITIVITY_RTOL) -> FloatArray:
    """Orthonormal basis ``N`` ``(p, r)`` of the directions that change ``sum Delta_k dA_k``.

    The complement (``dA`` contracted with it vanishes) is the gauge.

    Args:
        dA: Sensitivities ``(p, n, n)``.
        rtol: Singular values below ``rtol * sigma_max`` count as zero.
    """
    dA = np.asarray(dA, dtype=float)
    F = dA.reshape(dA.shape[0], -1)
    _, s, Vt = np.linalg.svd(F.T, full_matrices=False)
    if s.size == 0 or s[0] == 0.0:
        return np.zeros((dA.shape[0], 0))
    rank = int(np.sum(s > rtol * s[0]))
    return np.ascontiguousarray(Vt[:rank].T)


def certified_rate(A: ArrayLike, W: ArrayLike) -> float:
    """``||L^-1 A L||_2`` for ``W = L L^T``: the smallest ``b`` with ``A W A^T <= b^2 W``."""
    A = np.asarray(A, dtype=float)
    L = np.linalg.cholesky(np.asarray(W, dtype=float))
    return float(np.linalg.norm(scipy.linalg.solve_triangular(L, A @ L, lower=True), 2))


def certified_weight(A: ArrayLike, kappa: float = KAPPA) -> tuple[FloatArray, float]:
    """A weight ``W`` with ``I <= W <= kappa I`` certifying ``A`` at a rate near the best.

    Stein solutions ``(A/b) W (A/b)^T - W + I = 0`` (``b > rho(A)``) certify ``A`` at a
    rate just below ``b``; ``cond(W)`` falls as ``b`` grows (``W -> I``). The smallest
    ``b`` (bisection, 30 solves) whose ``W`` meets the cap is taken, normalised to
    ``lambda_min(W) = 1``; ``W = I`` when even that is not better than ``||A||_2``.

    Returns:
        ``(W, certified_rate(A, W))``.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    best = (np.eye(n), float(np.linalg.norm(A, 2)))
    rho = spectral_radius(A)
    lo, hi = rho * (1 + 1e-9) + 1e-12, max(2.0 * best[1], rho * 2 + 1e-12)
    for _ in range(30):
        b = 0.5 * (lo + hi)
        W = scipy.linalg.solve_discrete_lyapunov(A / b, np.eye(n))
        W = 0.5 * (W + W.T)
        eig = np.linalg.eigvalsh(W)
        if eig[0] > 0 and eig[-1] / eig[0] <= kappa:
            hi = b
            W = W / eig[0]
            rate = certified_rate(A, W)
            if rate < best[1]:
                best = (W, rate)
        else:
            lo = b
    return best


def transient_bound(A: ArrayLike, max_power: int = 400, rtol: float = 1e-12) -> tuple[float, int]:
    """``max_k ||A^k||_2`` over ``k >= 1``, computed directly, and the maximising ``k``.

    Powers are taken until ``||A^k||`` falls below ``rtol`` times the maximum so far and
    below 1 (then it only decays by less than the spectral radius), or ``max_power``.
    """
    A = np.asarray(A, dtype=float)
    P = A.copy()
    best, arg = float(np.linalg.norm(P, 2)), 1
    for k in range(2, max_power + 1):
        P = P @ A
        norm = float(np.linalg.norm(P, 2))
        if norm > best:
            best, arg = norm, k
        if not math.isfinite(norm) or (norm < 1.0 and norm < rtol * best) or norm == 0.0:
            break
    return best, arg


@dataclass(frozen=True)
class _StepProblem:
    problem: cp.Problem
    M0: cp.Parameter
    F: cp.Parameter
    S0: cp.Parameter
    S0_over_kappa: cp.Parameter
    c: cp.Parameter
    r2: cp.Parameter
    G: cp.Parameter | None
    h: cp.Parameter | None
    theta: cp.Variable
    Q: cp.Variable
    delta: cp.Variable


@functools.lru_cache(maxsize=16)
def step_problem(n: int, p: int, m: int) -> _StepProblem:
    """The feasibility SDP of one bisection point (cached per ``(n, p, m)``; DPP).

    Variables ``theta`` ``(p,)``, ``Q`` symmetric ``(n, n)``, ``delta``; parameters
    ``M0``, ``F`` ``(n*n, p)`` (whitened sensitivities, C order), ``S0``, ``S0/kappa``,
    ``c``, ``r2`` and optionally ``G`` ``(m, p)``, ``h`` ``(m,)``. Minimises ``delta``
    (the smallest step reaching the rate) subject to the inner LMI (module docstring).
    """
    M0 = cp.Parameter((n, n), name="M0")
    F = cp.Parameter((n * n, p), name="F")
    S0 = cp.Parameter((n, n), symmetric=True, name="S0")
    S0k = cp.Parameter((n, n), symmetric=True, name="S0_over_kappa")
    c = cp.Parameter(nonneg=True, name="c")
    r2 = cp.Parameter(nonneg=True, name="r2")
    theta = cp.Variable(p, name="theta")
    Q = cp.Variable((n, n), symmetric=True, name="Q")
    delta = cp.Variable(nonneg=True, name="delta")
    M = M0 + cp.reshape(F @ theta, (n, n), order="C")
    eye = np.eye(n)
    lmi = cp.bmat([[c * (2 * eye - Q), M], [M.T, Q]])
    constraints = [
        lmi >> JOINT_MARGIN * np.eye(2 * n),
        S0 - Q >> 0,
        Q - S0k >> 0,
        cp.sum_squares(theta) <= delta,
        delta <= r2,
    ]
    G = h = None
    if m > 0:
        G = cp.Parameter((m, p), name="G_lin")
        h = cp.Parameter(m, name="h_lin")
        constraints.append(G @ theta <= h)
    problem = cp.Problem(cp.Minimize(delta), constraints)
    assert problem.is_dpp(), "the joint step SDP must be DPP"
    return _StepProblem(problem, M0, F, S0, S0k, c, r2, G, h, theta, Q, delta)


def check_step(
    A0: ArrayLike,
    dA: ArrayLike,
    delta: ArrayLike,
    W: ArrayLike,
    rate: float,
    kappa: float,
    trust_radius: float,
    linear_constraint: tuple[ArrayLike, ArrayLike] | None = None,
) -> tuple[float, float]:
    """Recheck a joint step in numpy; raise :class:`SynthesisError` if a check fails.

    ``W`` symmetric with ``I <= W <= kappa I`` (to ``CHECK_RTOL``), the linear model's
    ``||L^-1 Abar L||_2 <= rate`` (to ``CHECK_RTOL``), ``||Delta|| <= r`` and
    ``G Delta <= h``.

    Returns:
        ``(cond(W), rate^2 - ||L^-1 Abar L||_2^2)``.
    """
    A0 = np.asarray(A0, dtype=float)
    d = np.asarray(delta, dtype=float)
    W = np.asarray(W, dtype=float)
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(W))):
        raise SynthesisError("joint step check: non-finite Delta or W")
    if float(np.max(np.abs(W - W.T))) > 1e-12 * max(1.0, float(np.max(np.abs(W)))):
        raise SynthesisError("joint step check: W is not symmetric")
    eig = np.linalg.eigvalsh(W)
    if eig[0] < 1.0 - CHECK_RTOL or eig[-1] > kappa * (1.0 + CHECK_RTOL):
        raise SynthesisError(
            f"joint step check: eigenvalues of W in [{eig[0]:.6g}, {eig[-1]:.6g}], "
            f"not in [1, kappa = {kappa:g}]"
        )
    A_bar = A0 + np.tensordot(d, np.asarray(dA, dtype=float), axes=1)
    achieved = certified_rate(A_bar, W)
    if achieved > rate * (1.0 + CHECK_RTOL):
        raise SynthesisError(
            f"joint step check: ||L^-1 Abar L|| = {achieved:.9g} exceeds the rate {rate:.9g}"
        )
    norm2 = float(d @ d)
    if norm2 > trust_radius**2 + DELTA_ATOL * max(1.0, trust_radius**2):
        raise SynthesisError(
            f"joint step check: ||Delta|| = {math.sqrt(norm2):.6g} exceeds the trust "
            f"radius {trust_radius:.6g}"
        )
    if linear_constraint is not None:
        G = np.asarray(linear_constraint[0], dtype=float)
        h = np.asarray(linear_constraint[1], dtype=float)
        excess = G @ d - h - LINEAR_ATOL * np.maximum(1.0, np.abs(h))
        if excess.size and float(np.max(excess)) > 0.0:
            i = int(np.argmax(excess))
            raise SynthesisError(
                f"joint step check: linear constraint {i} violated by {float(G[i] @ d - h[i]):.3g}"
            )
    return float(eig[-1] / eig[0]), rate**2 - achieved**2


def _orthonormal(basis: ArrayLike | None, p: int) -> FloatArray:
    if basis is None:
        return np.eye(p)
    N = np.asarray(basis, dtype=float)
    if N.ndim != 2 or N.shape[0] != p:
        raise SynthesisError(f"basis must be (p, r) = ({p}, r), got {N.shape}")
    U, s, _ = np.linalg.svd(N, full_matrices=False)
    rank = int(np.sum(s > SENSITIVITY_RTOL * (s[0] if s.size else 0.0)))
    if rank == 0:
        raise SynthesisError("basis has rank 0")
    return np.ascontiguousarray(U[:, :rank])


def bmi_step(
    A0: ArrayLike,
    dA: ArrayLike,
    W0: ArrayLike,
    *,
    trust_radius: float,
    kappa: float = KAPPA,
    basis: ArrayLike | None = None,
    linear_constraint: tuple[ArrayLike, ArrayLike] | None = None,
    solver_options: Mapping[str, Any] | None = None,
) -> BMIStep:
    """The joint step of least certified rate within the trust region (module docstring).

    Args:
        A0: Jacobian at the current parameters ``(n, n)``.
        dA: Sensitivities ``(p, n, n)``.
        W0: Current weight ``(n, n)`` with ``I <= W0 <= kappa I`` (e.g. from
            :func:`certified_weight`, or the previous step's ``W``).
        trust_radius: ``r``, ``||Delta||_2 <= r``.
        kappa: Transient cap of ``W``.
        basis: Optional ``N`` ``(p, r)``: ``Delta = N theta`` (orthonormalised).
        linear_constraint: Optional ``(G (m, p), h (m,))``: ``G Delta <= h``.
        solver_options: Clarabel options (default
            :data:`~synth.synthesis.settings.DEFAULT_SOLVER_OPTIONS`).

    Returns:
        The checked :class:`BMIStep`. With no better rate reachable it is the zero
        step with ``W0`` and the start's rate.

    Raises:
        SynthesisError: Bad shapes, or ``W0`` outside ``[I, kappa I]``. (A solver failure
            or a solution the numpy recheck refuses counts as an infeasible bisection
            point, so the step returned is always certified.)
    """
    start = time.perf_counter()
    A0 = np.asarray(A0, dtype=float)
    dA = np.asarray(dA, dtype=float)
    W0 = np.asarray(W0, dtype=float)
    n = A0.shape[0]
    if A0.shape != (n, n) or dA.ndim != 3 or dA.shape[1:] != (n, n) or W0.shape != (n, n):
        raise SynthesisError(f"joint step: shapes A0 {A0.shape}, dA {dA.shape}, W0 {W0.shape}")
    if not (trust_radius > 0 and math.isfinite(trust_radius)):
        raise SynthesisError(f"trust radius must be positive and finite, got {trust_radius}")
    eig0 = np.linalg.eigvalsh(W0)
    if eig0[0] < 1.0 - CHECK_RTOL or eig0[-1] > kappa * (1.0 + CHECK_RTOL):
        raise SynthesisError(f"joint step: W0 eigenvalues [{eig0[0]:.3g}, {eig0[-1]:.3g}] "
                             f"not in [1, kappa = {kappa:g}]")  # fmt: skip
    p = dA.shape[0]
    N = _orthonormal(basis, p)
    dA_eff = np.tensordot(N.T, dA, axes=1)
    lin = None
    if linear_constraint is not None:
        G = np.atleast_2d(np.asarray(linear_constraint[0], dtype=float))
        h = np.atleast_1d(np.asarray(linear_constraint[1], dtype=float))
        if G.shape != (h.shape[0], p):
            raise SynthesisError(f"G must be (m, {p}) with h (m,), got {G.shape}, {h.shape}")
        lin = (G @ N, h)
    m = 0 if lin is None else lin[1].shape[0]
    L0 = np.linalg.cholesky(W0)
    sp = step_problem(n, N.shape[1], m)
    sp.M0.value = whiten(A0, W0)
    sp.F.value = whiten(dA_eff, W0).reshape(dA_eff.shape[0], n * n).T
    S0 = L0.T @ L0
    sp.S0.value = 0.5 * (S0 + S0.T)
    sp.S0_over_kappa.value = sp.S0.value / kappa
    sp.r2.value = trust_radius**2
    if lin is not None and sp.G is not None and sp.h is not None:
        sp.G.value, sp.h.value = lin
    options = dict(DEFAULT_SOLVER_OPTIONS if solver_options is None else solver_options)
    rate_start = certified_rate(A0, W0)

    def solve(c: float) -> tuple[FloatArray, FloatArray] | None:
        sp.c.value = c
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                sp.problem.solve(solver=cp.CLARABEL, warm_start=True, **options)
        except cp.SolverError:
            return None
        if sp.problem.status not in _ACCEPTED or sp.theta.value is None:
            return None
        theta = np.array(sp.theta.value, dtype=float)
        norm = float(np.linalg.norm(theta))
        if norm > trust_radius:  # met to solver accuracy: scale onto the bound
            theta *= trust_radius / norm
        Qv = np.asarray(sp.Q.value, dtype=float)
        Wt = np.linalg.inv(0.5 * (Qv + Qv.T))
        W = L0 @ (0.5 * (Wt + Wt.T)) @ L0.T
        return theta, 0.5 * (W + W.T)

    # bisection on c = rate^2: the start is feasible at rate_start (with the LMI margin)
    hi, lo = rate_start**2, 0.0
    best: tuple[FloatArray, FloatArray, float] | None = None
    solves = 0
    while solves < BISECTIONS and hi - lo > RATE_RTOL * hi:
        c = 0.5 * (lo + hi)
        found = solve(c)
        solves += 1
        ok = False
        if found is not None:
            theta, W = found
            try:
                check_step(A0, dA, N @ theta, W, math.sqrt(c), kappa, trust_radius,
                                 None if lin is None else (linear_constraint[0], lin[1]))  # type: ignore[index]  # fmt: skip
                ok = True
            except SynthesisError:
                ok = False  # a solution the recheck refuses counts as infeasible
        if ok:
            hi, best = c, (theta, W, math.sqrt(c))
        else:
            lo = c
    if best is None:
        theta, W, rate = np.zeros(N.shape[1]), W0, rate_start
    else:
        theta, W, rate = best
    delta = N @ theta
    cond, margin = check_step(A0, dA, delta, W, rate, kappa, trust_radius, linear_constraint)
    A_bar = A0 + np.tensordot(delta, dA, axes=1)
    return BMIStep(
        delta=delta,
        W=W,
        rate=rate,
        rate_start=rate_start,
        kappa=float(kappa),
        predicted_radius=spectral_radius(A_bar),
        A_bar=A_bar,
        delta_norm=float(np.linalg.norm(delta)),
        trust_radius=float(trust_radius),
        W_condition=cond,
        lmi_margin=margin,
        solves=solves,
        seconds=time.perf_counter() - start,
    )
