"""One local step of the paper's BMI (41)-(44), solved by alternating convex SDPs.

Why one long module: it is one algorithm. The SDP of a round (whitened LMI), the numpy
fit of ``W`` between rounds and :func:`check_step`, which re-checks every SDP solution
on the paper-form LMI, state the same conditions and must agree term for term, so they
are kept side by side.

The paper (Akbari Hamed & Gregg, section 5.1, Step 2) asks for an increment ``Delta``
of the parameters such that the first-order model of the Poincare Jacobian,

    Abar(Delta) = A0 + sum_k Delta_k dA_k                       (eq. 35-36),

is Schur stable, through the BMI

    min  -w gamma + delta
    s.t. [[W, Abar W], [*, (1 - gamma) W]] > 0,   [[I, Delta], [*, delta]] > 0,
         gamma > 0                                               (eq. 41-44).

It is bilinear in ``(Delta, W)`` (and in ``(gamma, W)``).

Method: alternating convex steps, the "V-K iteration" of fixed-structure synthesis
(El Ghaoui & Balakrishnan, "Synthesis of fixed-structure controllers via numerical
optimization", IEEE CDC 1994). With ``W`` fixed, the BMI is an SDP jointly in
``(Delta, gamma, delta)`` (one Clarabel solve). With ``Delta`` fixed, we don't solve a
second SDP for ``W``: the Stein equation ``(Abar/b) W (Abar/b)^T - W + I = 0`` is solved
in numpy for a ``b`` just above ``rho(Abar)``. This gives ``Abar W Abar^T < b^2 W``, i.e.
a ``W`` whose bound ``||L^-1 Abar L||_2 < b`` (``W = L L^T``) is within a few percent of
the spectral radius, at the cost of one ``n x n`` Lyapunov solve. Each round keeps the
previous ``Delta`` feasible for the next SDP, so the bound does not get worse (up to the
slack ``b/rho``).

Why this method and not the others the literature offers:

* The dilated condition of de Oliveira, Bernussou & Geromel (Systems & Control Letters
  37, 1999) with a fixed slack ``G`` is jointly convex in ``(W, Delta)``, but the
  ``(1 - gamma) W`` or ``beta^2 W`` term stays bilinear. ``gamma`` would need bisection
  (a dozen SDPs per step), or ``gamma I`` in place of ``gamma W``, which changes the
  paper's meaning of ``gamma``.
* The convex-concave linearization of Tran Dinh, Gumussoy, Michiels & Diehl (IEEE TAC
  57(6), 2012) converges better, but each subproblem carries ``W`` as an ``n(n+1)/2``
  variable block. The Clarabel KKT system then gets larger still. The PSD cone of the
  ``2n x 2n`` LMI already dominates the cost: it is a dense ``n(2n+1)``-square block in
  the KKT system, 666 at n = 18.

With ``W`` a parameter, the SDP has only ``p + 2`` scalar variables. The LMI is written
in the whitened coordinates ``M = L^-1 Abar L``: the congruence ``diag(L^-1, L^-1)``
turns the paper's LMI into ``[[I, M], [M^T, (1 - gamma) I]]``. This is the same
constraint, but it stays well conditioned when ``cond(W)`` is large.

Two modes, reported per step:

* ``"gamma"``: the paper's form, maximising the decay rate ``gamma``
  (``V(Abar x) < (1 - gamma) V(x)`` for ``V = x^T W^-1 x``).
* ``"beta"``: from strongly unstable starts the linear model may not become Schur
  within the trust region, and then no ``gamma > 0`` exists. Instead we minimise a
  bound ``beta >= ||L^-1 Abar L||_2 >= rho(Abar)``. This is the LMI with
  ``(1 - gamma)`` replaced by ``beta^2``; with ``W`` fixed it is an SDP in
  ``(Delta, beta)``.

By default a step runs ``"beta"`` first. Once the model can be made Schur
(``beta < 1``) it switches to ``"gamma"``, starting from the ``W`` fitted to the beta
solution, for which that solution is feasible. The caller may force either mode.

The trust region ``||Delta||^2 <= delta <= r^2`` is LMI (43) by its Schur complement.
It is imposed as a second-order cone: the ``(p+1)``-square PSD form would cost a
272-square dense block at p = 271.

The solver status is never trusted: every SDP solution is rechecked in numpy
(:func:`check_step`), and a failed check raises :class:`~synth.errors.SynthesisError`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import cvxpy as cp
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from synth.errors import BMIInfeasible, SynthesisError
from synth.spectra import spectral_radius  # the project's one definition, re-exported

__all__ = [
    "Mode",
    "BMIStep",
    "bmi_step",
    "check_step",
    "fit_lyapunov_W",
    "whiten",
    "lmi_matrix",
    "sensitivity_basis",
    "spectral_radius",
    "step_problem",
    "LMI_MARGIN",
    "LMI_CHECK_MARGIN",
    "DELTA_ATOL",
    "LINEAR_ATOL",
    "W_MAX_CONDITION",
    "SENSITIVITY_RTOL",
    "SCHUR_MARGIN",
    "GAMMA_MIN",
    "DEFAULT_SOLVER_OPTIONS",
]

Mode = Literal["gamma", "beta"]
FloatArray = NDArray[np.float64]

#: Margin imposed by every SDP on its whitened LMI (``>= LMI_MARGIN * I``). It stands in
#: for the strict ``> 0`` and stays well above Clarabel's 1e-8 feasibility tolerance.
LMI_MARGIN = 1e-5
#: The numpy recheck of the paper-form LMI must show at least this minimum eigenvalue.
#: The imposed margin shrinks by up to ~0.2x when mapped to the paper's form (large
#: beta), so a 1e-9 floor is a clear "positive" that solver round-off cannot fake.
LMI_CHECK_MARGIN = 1e-9
#: ``delta >= ||Delta||^2`` and ``||Delta|| <= r`` are checked to this absolute
#: tolerance (times ``max(1, r^2)``): the SOC constraint is met to solver accuracy, 1e-8.
DELTA_ATOL = 1e-6
#: Tolerance of the recheck of ``G_lin @ Delta <= h_lin`` (times ``max(1, |h|)``).
LINEAR_ATOL = 1e-6
#: A Lyapunov weight conditioned worse than this is refused: the whitened LMI would lose
#: about log10(cond) of its 16 digits.
W_MAX_CONDITION = 1e10
#: ``W`` fits are retried with a larger slack above ``rho`` until ``cond(W)`` is below
#: this (a Jordan-like ``Abar`` makes the Stein solution ill conditioned as b -> rho).
W_FIT_CONDITION = 1e7
#: Relative slacks ``b = rho (1 + s) + s`` tried, in order, when fitting ``W``.
W_SLACKS = (0.02, 0.1, 0.3, 1.0)
#: Sensitivities whose largest singular value is below this fraction of
#: ``max(1, ||A0||_2)`` count as zero (and as gauge directions in
#: :func:`sensitivity_basis`).
SENSITIVITY_RTOL = 1e-10
#: The model "can be made Schur" when the beta step reaches ``beta <= 1 - SCHUR_MARGIN``.
SCHUR_MARGIN = 1e-3
#: ``gamma >= GAMMA_MIN`` stands in for the strict ``gamma > 0`` of (44).
GAMMA_MIN = 1e-6
#: Alternation stops when a round improves the objective by less than this fraction.
INNER_RTOL = 1e-3
#: Clarabel options. One thread measured faster on the shared 2-core machine (n = 18,
#: p = 271: 1.06 s vs 1.2-2.6 s with 2 threads). Gap and feasibility tolerances of 1e-7
#: (default 1e-8) save one of ~11 interior-point iterations; they stay far below
#: LMI_MARGIN, and the numpy recheck decides anyway.
DEFAULT_SOLVER_OPTIONS: Mapping[str, Any] = {
    "max_threads": 1,
    "tol_gap_abs": 1e-7,
    "tol_gap_rel": 1e-7,
    "tol_feas": 1e-7,
}

_ACCEPTED_STATUS = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


@dataclass(frozen=True)
class BMIStep:
    """A checked solution of one local BMI step.

    Attributes:
        delta: Increment ``Delta`` ``(p,)`` in the caller's parameter coordinates.
        theta: Increment in the (orthonormalised) basis coordinates, ``(r,)``; equals
            ``delta`` when no basis was given.
        W: Lyapunov weight ``(n, n)``, normalised to ``lambda_min(W) = 1``.
        gamma: Decay rate of the paper's LMI (42) (mode ``"gamma"``), else ``None``.
        beta: Bound ``beta >= ||L^-1 Abar L||_2 >= rho(Abar)`` (mode ``"beta"``), else
            ``None``.
        mode: ``"gamma"`` or ``"beta"``.
        lmi_margin: Minimum eigenvalue, computed in numpy, of the paper-form LMI
            ``[[W, Abar W], [*, c W]]`` with ``c = 1 - gamma`` or ``beta**2``.
        W_condition: ``cond(W)`` (2-norm).
        delta_bound: ``delta`` of LMI (43), an upper bound on ``||Delta||^2``.
        delta_norm: ``||Delta||_2``.
        trust_radius: ``r`` used, ``||Delta|| <= r``.
        predicted_radius: ``rho(Abar(Delta))`` of the linear model (numpy eigenvalues).
        A_bar: The linear model ``Abar(Delta)`` ``(n, n)`` (Theorem 2's ``A^l``).
        effective_parameters: Rank of the parameterization (``p`` or ``rank(N)``).
        status: Solver status of the last SDP.
        sdp_solves: Number of SDPs solved in this step.
        sdp_seconds: Wall time of the slowest SDP solve, s.
        seconds: Wall time of the whole step, s.
    """

    delta: FloatArray
    theta: FloatArray
    W: FloatArray
    gamma: float | None
    beta: float | None
    mode: Mode
    lmi_margin: float
    W_condition: float
    delta_bound: float
    delta_norm: float
    trust_radius: float
    predicted_radius: float
    A_bar: FloatArray
    effective_parameters: int
    status: str
    sdp_solves: int
    sdp_seconds: float
    seconds: float

    @property
    def level(self) -> float:
        """``gamma`` in mode ``"gamma"``, ``beta`` in mode ``"beta"``."""
        value = self.gamma if self.mode == "gamma" else self.beta
        assert value is not None
        return value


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


def _fit_W(A: FloatArray, *, below_one: bool) -> FloatArray:
    # Smallest slack above rho that keeps W usable; below_one (for a Schur A): keep the
    # bound < 1, so that the gamma LMI is feasible at the current Delta.
    rho = spectral_radius(A)
    W = np.eye(A.shape[0])
    for slack in W_SLACKS:
        bound = rho * (1.0 + slack) + slack
        if below_one and rho < 1.0:
            bound = min(bound, rho + slack * (1.0 - rho))
        W = fit_lyapunov_W(A, bound)
        if np.linalg.cond(W) <= W_FIT_CONDITION:
            break
    return W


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


def lmi_matrix(A_bar: ArrayLike, W: ArrayLike, mode: Mode, level: float) -> FloatArray:
    """The paper-form LMI left side ``[[W, Abar W], [W Abar^T, c W]]``, ``(2n, 2n)``.

    ``c = 1 - gamma`` (mode ``"gamma"``, eq. 42) or ``c = beta**2`` (mode ``"beta"``).
    """
    A_bar = np.asarray(A_bar, dtype=float)
    W = np.asarray(W, dtype=float)
    c = 1.0 - level if mode == "gamma" else level**2
    AW = A_bar @ W
    return np.block([[W, AW], [AW.T, c * W]])


def sensitivity_basis(dA: ArrayLike, rtol: float = SENSITIVITY_RTOL) -> FloatArray:
    """Orthonormal basis ``N`` ``(p, r)`` of the directions that change ``sum Delta_k dA_k``.

    The complement (``dA`` contracted with it vanishes) is the gauge. For biped3d's
    ``A11``, 36 of the 54 directions of ``xi`` are gauge directions.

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


@dataclass(frozen=True)
class _StepProblem:
    """A DPP cvxpy problem of one mode, built once per ``(n, p, m, mode)``."""

    problem: cp.Problem
    M0: cp.Parameter
    F: cp.Parameter
    r2: cp.Parameter
    weight: cp.Parameter
    G: cp.Parameter | None
    h: cp.Parameter | None
    theta: cp.Variable
    delta: cp.Variable
    level: cp.Variable


@functools.lru_cache(maxsize=32)
def step_problem(n: int, p: int, m: int, mode: Mode) -> _StepProblem:
    """The SDP of one alternation round with ``W`` fixed (cached; DPP asserted).

    In whitened coordinates ``M(theta) = M0 + reshape(F theta)`` (``F`` is
    ``(n*n, p)``, C order, ``M0 = L^-1 A0 L``, ``F[:, k] = vec(L^-1 dA_k L)``):

    * gamma: ``min -w gamma + delta``, ``[[I, M], [M^T, (1-gamma) I]] >= LMI_MARGIN I``,
      ``gamma >= GAMMA_MIN``;
    * beta: ``min w beta + delta``, ``[[beta I, M], [M^T, beta I]] >= LMI_MARGIN I``.
      This is ``||M||_2 <= beta``, the beta**2 form after dividing by ``beta``, and it
      stays linear in beta.

    Both add ``||theta||^2 <= delta <= r^2`` and, if ``m > 0``, ``G theta <= h``.

    Args:
        n: State dimension.
        p: Number of (effective) parameters.
        m: Number of caller-supplied linear constraints (0 for none).
        mode: ``"gamma"`` or ``"beta"``.
    """
    M0 = cp.Parameter((n, n), name="M0")
    F = cp.Parameter((n * n, p), name="F")
    r2 = cp.Parameter(nonneg=True, name="r2")
    weight = cp.Parameter(nonneg=True, name="weight")
    theta = cp.Variable(p, name="theta")
    delta = cp.Variable(nonneg=True, name="delta")
    level = cp.Variable(name=mode)
    # dA enters only through sum_k theta_k dA_k: one (n^2, p) product, not p terms.
    M = M0 + cp.reshape(F @ theta, (n, n), order="C")
    eye = np.eye(n)
    if mode == "gamma":
        lmi = cp.bmat([[eye, M], [M.T, (1 - level) * eye]])
        objective = cp.Minimize(-weight * level + delta)
        constraints = [level >= GAMMA_MIN]
    else:
        lmi = cp.bmat([[level * eye, M], [M.T, level * eye]])
        objective = cp.Minimize(weight * level + delta)
        constraints = [level >= 0]
    constraints += [
        lmi >> LMI_MARGIN * np.eye(2 * n),
        cp.sum_squares(theta) <= delta,
        delta <= r2,
    ]
    G = h = None
    if m > 0:
        G = cp.Parameter((m, p), name="G_lin")
        h = cp.Parameter(m, name="h_lin")
        constraints.append(G @ theta <= h)
    problem = cp.Problem(objective, constraints)
    assert problem.is_dpp(), "BMI step SDP must be DPP to be re-solved from its parameters"
    return _StepProblem(problem, M0, F, r2, weight, G, h, theta, delta, level)


def check_step(
    A0: ArrayLike,
    dA: ArrayLike,
    delta: ArrayLike,
    W: ArrayLike,
    mode: Mode,
    level: float,
    delta_bound: float,
    trust_radius: float,
    linear_constraint: tuple[ArrayLike, ArrayLike] | None = None,
) -> tuple[float, float]:
    """Recheck a BMI step in numpy; raise :class:`SynthesisError` if any check fails.

    Checks ``W > 0`` and ``cond(W) <= W_MAX_CONDITION``. Checks that the paper-form LMI
    (:func:`lmi_matrix`) has minimum eigenvalue ``>= LMI_CHECK_MARGIN``. Checks
    ``gamma >= GAMMA_MIN`` (mode gamma), ``delta >= ||Delta||^2``, ``||Delta|| <= r``,
    and ``G Delta <= h``.

    Args:
        A0: Jacobian ``(n, n)`` at the linearization point.
        dA: Sensitivities ``(p, n, n)``.
        delta: Increment ``(p,)``.
        W: Lyapunov weight ``(n, n)`` (normalised to ``lambda_min(W) = 1``).
        mode: ``"gamma"`` or ``"beta"``.
        level: ``gamma`` or ``beta``.
        delta_bound: ``delta`` of LMI (43).
        trust_radius: ``r``.
        linear_constraint: Optional ``(G_lin (m, p), h_lin (m,))``.

    Returns:
        ``(lmi_margin, W_condition)``.
    """
    A0 = np.asarray(A0, dtype=float)
    dA = np.asarray(dA, dtype=float)
    d = np.asarray(delta, dtype=float)
    W = np.asarray(W, dtype=float)
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(W)) and math.isfinite(level)):
        raise SynthesisError("BMI step check: non-finite Delta, W or level")
    asym = float(np.max(np.abs(W - W.T)))
    eig_W = np.linalg.eigvalsh(0.5 * (W + W.T))
    if asym > 1e-12 * max(1.0, float(np.max(np.abs(W)))) or eig_W[0] <= 0.0:
        raise SynthesisError(
            f"BMI step check: W is not positive definite (lambda_min(W) = {eig_W[0]:.3g}, "
            f"asymmetry {asym:.3g})"
        )
    W_condition = float(eig_W[-1] / eig_W[0])
    if W_condition > W_MAX_CONDITION:
        raise SynthesisError(
            f"BMI step check: cond(W) = {W_condition:.3g} exceeds {W_MAX_CONDITION:.0e}"
        )
    A_bar = A0 + np.tensordot(d, dA, axes=1)
    lmi_margin = float(np.linalg.eigvalsh(lmi_matrix(A_bar, W / eig_W[0], mode, level))[0])
    if lmi_margin < LMI_CHECK_MARGIN:
        raise SynthesisError(
            f"BMI step check: LMI minimum eigenvalue {lmi_margin:.3g} < {LMI_CHECK_MARGIN:.0e}"
            f" (mode {mode}, level {level:.6g})"
        )
    if mode == "gamma" and level < GAMMA_MIN * (1 - 1e-6):
        raise SynthesisError(f"BMI step check: gamma = {level:.3g} is not positive")
    tol = DELTA_ATOL * max(1.0, trust_radius**2)
    norm2 = float(d @ d)
    if delta_bound < norm2 - tol:
        raise SynthesisError(
            f"BMI step check: delta = {delta_bound:.6g} < ||Delta||^2 = {norm2:.6g} "
            f"by {norm2 - delta_bound:.3g}"
        )
    if norm2 > trust_radius**2 + tol:
        raise SynthesisError(
            f"BMI step check: ||Delta|| = {math.sqrt(norm2):.6g} exceeds the trust radius "
            f"{trust_radius:.6g}"
        )
    if linear_constraint is not None:
        G = np.asarray(linear_constraint[0], dtype=float)
        h = np.asarray(linear_constraint[1], dtype=float)
        excess = G @ d - h - LINEAR_ATOL * np.maximum(1.0, np.abs(h))
        if excess.size and float(np.max(excess)) > 0.0:
            i = int(np.argmax(excess))
            raise SynthesisError(
                f"BMI step check: linear constraint {i} violated by {float(G[i] @ d - h[i]):.3g}"
            )
    return lmi_margin, W_condition


@dataclass(frozen=True)
class _Round:
    theta: FloatArray
    delta_bound: float
    level: float
    objective: float
    status: str


def _inside_bounds(rnd: _Round, r: float) -> _Round:
    """The round's step scaled into ``||theta||^2 <= min(delta, r^2)`` when it is outside.

    An interior-point solution meets LMI (43) and the trust region only to the solver's
    tolerance (``||theta||^2`` may exceed ``delta`` by ~1e-6). The step actually taken is
    scaled onto the bound instead, a point that meets both exactly; :func:`check_step`
    then verifies the Lyapunov LMI at that point, so no tolerance is loosened. Scaling
    towards ``theta = 0`` keeps ``G theta <= h`` whenever ``theta = 0`` satisfies it.
    """
    norm2 = float(rnd.theta @ rnd.theta)
    bound = min(rnd.delta_bound, r * r)
    if norm2 <= bound or norm2 == 0.0:
        return rnd
    return dataclasses.replace(rnd, theta=rnd.theta * math.sqrt(max(bound, 0.0) / norm2))


def _solve_round(
    sp: _StepProblem,
    A0: FloatArray,
    dA_eff: FloatArray,
    W: FloatArray,
    r: float,
    weight: float,
    lin: tuple[FloatArray, FloatArray] | None,
    mode: Mode,
    solver_options: Mapping[str, Any],
) -> _Round:
    n = A0.shape[0]
    sp.M0.value = whiten(A0, W)
    sp.F.value = whiten(dA_eff, W).reshape(dA_eff.shape[0], n * n).T
    sp.r2.value = r * r
    sp.weight.value = weight
    if sp.G is not None and sp.h is not None and lin is not None:
        sp.G.value, sp.h.value = lin
    try:
        with warnings.catch_warnings():
            # "Solution may be inaccurate": the numpy recheck decides, not the status.
            warnings.simplefilter("ignore", UserWarning)
            sp.problem.solve(solver=cp.CLARABEL, warm_start=True, **dict(solver_options))
    except cp.SolverError as exc:
        raise BMIInfeasible(f"BMI {mode} SDP: solver failed ({str(exc).splitlines()[0]})") from None
    status = str(sp.problem.status)
    if status not in _ACCEPTED_STATUS or sp.theta.value is None:
        raise BMIInfeasible(
            f"BMI {mode} SDP {status} (n = {n}, p = {dA_eff.shape[0]}, trust radius {r:.3g})"
        )
    assert sp.delta.value is not None and sp.level.value is not None
    return _Round(
        theta=np.array(sp.theta.value, dtype=float),
        delta_bound=float(sp.delta.value),
        level=float(sp.level.value),
        objective=float(sp.problem.value),
        status=status,
    )


def _orthonormal_basis(basis: ArrayLike, p: int) -> FloatArray:
    N = np.asarray(basis, dtype=float)
    if N.ndim != 2 or N.shape[0] != p:
        raise SynthesisError(f"basis must be (p, r) = ({p}, r), got {N.shape}")
    U, s, _ = np.linalg.svd(N, full_matrices=False)
    rank = int(np.sum(s > SENSITIVITY_RTOL * (s[0] if s.size else 0.0)))
    if rank == 0:
        raise SynthesisError("basis has rank 0")
    # Orthonormal columns make ||Delta|| = ||theta||, so the trust region is unchanged.
    return np.ascontiguousarray(U[:, :rank])


def bmi_step(
    A0: ArrayLike,
    dA: ArrayLike,
    *,
    trust_radius: float,
    weight: float = 10.0,
    mode: Mode | None = None,
    W0: ArrayLike | None = None,
    basis: ArrayLike | None = None,
    linear_constraint: tuple[ArrayLike, ArrayLike] | None = None,
    rounds: int = 4,
    solver_options: Mapping[str, Any] | None = None,
) -> BMIStep:
    """Solve one local BMI step (41)-(44) for ``Abar(Delta) = A0 + sum Delta_k dA_k``.

    Args:
        A0: Jacobian at the current parameters, ``(n, n)``.
        dA: Sensitivities ``dA_k = dA/dtheta_k``, ``(p, n, n)``.
        trust_radius: ``r``: ``||Delta||_2 <= r`` (through ``delta <= r^2``).
        weight: ``w`` of the cost ``-w gamma + delta`` (``w beta + delta`` in beta mode).
        mode: ``None`` (auto: beta until the model can be made Schur, then gamma),
            ``"beta"`` or ``"gamma"`` (forced; raises :class:`BMIInfeasible` if the
            gamma LMI has no solution in the trust region).
        W0: Initial Lyapunov weight ``(n, n)``; default: fitted to ``A0`` by
            :func:`fit_lyapunov_W`.
        basis: Optional ``N`` ``(p, r)``: ``Delta = N theta`` (e.g. gauge-fixed, from
            :func:`sensitivity_basis`). It is orthonormalised first, and
            ``effective_parameters`` reports its rank.
        linear_constraint: Optional ``(G_lin (m, p), h_lin (m,))``:
            ``G_lin @ Delta <= h_lin``.
        rounds: Maximum alternation rounds (W fit, SDP) per mode.
        solver_options: Clarabel options; default :data:`DEFAULT_SOLVER_OPTIONS`.

    Returns:
        The checked :class:`BMIStep`.

    Raises:
        SynthesisError: Bad shapes, or a solution reported optimal fails the numpy checks.
        BMIInfeasible: All sensitivities vanish while ``rho(A0) >= 1``, or an SDP is
            infeasible or fails.
    """
    start = time.perf_counter()
    A0 = np.asarray(A0, dtype=float)
    dA = np.asarray(dA, dtype=float)
    if A0.ndim != 2 or A0.shape[0] != A0.shape[1]:
        raise SynthesisError(f"A0 must be square (n, n), got {A0.shape}")
    n = A0.shape[0]
    if dA.ndim != 3 or dA.shape[1:] != (n, n):
        raise SynthesisError(f"dA must be (p, {n}, {n}), got {dA.shape}")
    if not (np.all(np.isfinite(A0)) and np.all(np.isfinite(dA))):
        raise SynthesisError("A0 or dA has non-finite entries")
    if trust_radius <= 0 or not math.isfinite(trust_radius):
        raise SynthesisError(f"trust radius must be positive and finite, got {trust_radius}")
    p = dA.shape[0]
    N = np.eye(p) if basis is None else _orthonormal_basis(basis, p)
    dA_eff = np.tensordot(N.T, dA, axes=1)
    rho0 = spectral_radius(A0)
    scale = max(1.0, float(np.linalg.norm(A0, 2)))
    sens = float(np.linalg.norm(dA_eff.reshape(dA_eff.shape[0], -1), 2)) if p else 0.0
    if sens <= SENSITIVITY_RTOL * scale and rho0 >= 1.0:
        raise BMIInfeasible(
            f"BMI: the sensitivities vanish (||dA|| = {sens:.3g}) and rho(A0) = {rho0:.6g} >= 1"
        )
    lin: tuple[FloatArray, FloatArray] | None = None
    lin_full: tuple[FloatArray, FloatArray] | None = None
    if linear_constraint is not None:
        G = np.atleast_2d(np.asarray(linear_constraint[0], dtype=float))
        h = np.atleast_1d(np.asarray(linear_constraint[1], dtype=float))
        if G.shape != (h.shape[0], p):
            raise SynthesisError(
                f"G_lin must be (m, {p}) with h_lin (m,), got {G.shape}, {h.shape}"
            )
        lin_full = (G, h)
        lin = (G @ N, h)
    m = 0 if lin is None else lin[1].shape[0]
    options = DEFAULT_SOLVER_OPTIONS if solver_options is None else solver_options

    W = _fit_W(A0, below_one=mode == "gamma") if W0 is None else np.asarray(W0, dtype=float)
    solves = 0
    slowest = 0.0

    def run(run_mode: Mode, W_start: FloatArray) -> tuple[_Round, FloatArray, float, float]:
        nonlocal solves, slowest
        sp = step_problem(n, N.shape[1], m, run_mode)
        best: tuple[_Round, FloatArray, float, float] | None = None
        W_round = W_start
        for _ in range(rounds):
            t0 = time.perf_counter()
            rnd = _inside_bounds(
                _solve_round(sp, A0, dA_eff, W_round, trust_radius, weight, lin, run_mode, options),
                trust_radius,
            )
            slowest = max(slowest, time.perf_counter() - t0)
            solves += 1
            margin, cond = check_step(
                A0, dA, N @ rnd.theta, W_round, run_mode, rnd.level, rnd.delta_bound,
                trust_radius, lin_full,
            )  # fmt: skip
            improved = best is None or rnd.objective < best[0].objective - INNER_RTOL * abs(
                best[0].objective
            )
            if best is None or rnd.objective < best[0].objective:
                best = (rnd, W_round, margin, cond)
            if not improved:
                break
            # W-step: refit W to the model at the new Delta (numpy Stein solve).
            A_bar = A0 + np.tensordot(rnd.theta, dA_eff, axes=1)
            W_round = _fit_W(A_bar, below_one=run_mode == "gamma")
        assert best is not None
        return best

    if mode == "gamma":
        result, W_used, margin, cond = run("gamma", W)
        used: Mode = "gamma"
    else:
        result, W_used, margin, cond = run("beta", W)
        used = "beta"
        if mode is None and result.level <= 1.0 - SCHUR_MARGIN:
            # The model can be made Schur: restart in the paper's form from a W fitted
            # (with bound < 1) to the beta solution, for which that solution is feasible.
            A_bar = A0 + np.tensordot(result.theta, dA_eff, axes=1)
            try:
                result, W_used, margin, cond = run("gamma", _fit_W(A_bar, below_one=True))
                used = "gamma"
            except BMIInfeasible:
                pass  # keep the checked beta solution
    delta = N @ result.theta
    A_bar = A0 + np.tensordot(delta, dA, axes=1)
    return BMIStep(
        delta=delta,
        theta=result.theta,
        W=W_used / float(np.linalg.eigvalsh(W_used)[0]),
        gamma=result.level if used == "gamma" else None,
        beta=result.level if used == "beta" else None,
        mode=used,
        lmi_margin=margin,
        W_condition=cond,
        delta_bound=result.delta_bound,
        delta_norm=float(np.linalg.norm(delta)),
        trust_radius=float(trust_radius),
        predicted_radius=spectral_radius(A_bar),
        A_bar=A_bar,
        effective_parameters=int(N.shape[1]),
        status=result.status,
        sdp_solves=solves,
        sdp_seconds=slowest,
        seconds=time.perf_counter() - start,
    )
