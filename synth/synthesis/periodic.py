r"""State feedback for a periodic discrete-time system: periodic LQR and a certified LMI design.

The system has ``N`` phases, ``d = 0 .. N-1`` cyclically (phase ``N`` is phase 0):

    x_{d+1} = A_d x_d + B_d u_d,    u_d = K_d x_d,    A_cl,d = A_d + B_d K_d,

with ``A_d`` ``(n_{d+1}, n_d)`` and ``B_d`` ``(n_{d+1}, m_d)``: the state and input sizes
may differ between phases (``n_N = n_0``). For a biped's stride ``N = 2`` (two steps),
``x_d`` is the state at the start of step ``d`` relative to the orbit and ``u_d`` the
update applied in that step. The transition over ``k`` steps from phase ``d`` is
``Phi(d+k, d) = A_cl,d+k-1 ... A_cl,d``; the monodromy ``M_d = Phi(d+N, d)``
``(n_d, n_d)`` is the stride map started at phase ``d``. Its nonzero eigenvalues do not
depend on ``d``, so the spectral radius per stride ``rho`` does not either.

**Periodic LQR** (:func:`periodic_lqr`). It minimises
``sum_k x_k^T Q_k x_k + u_k^T R_k u_k`` (indices mod ``N``, ``Q_d >= 0``, ``R_d > 0``).
The cost-to-go ``x^T P_d x`` solves the periodic Riccati equation

    K_d = -(R_d + B_d^T P_{d+1} B_d)^-1 B_d^T P_{d+1} A_d,
    P_d = A_cl,d^T P_{d+1} A_cl,d + Q_d + K_d^T R_d K_d,

found by running the backward recursion around the cycle from ``P = 0`` until ``P_0``
stops changing. It converges to the stabilizing solution when the system is
stabilizable and ``(A, Q)`` detectable. The ``P_0`` it finds is the DARE solution of the
system lifted to one stride (state ``x_0``, input ``(u_0, ..., u_{N-1})``).

**Certified LMI** (:func:`periodic_lmi`, :func:`smallest_rate`). With ``W_d = W_d^T`` and
``Y_d = K_d W_d`` the constraints, linear in ``(W, Y)`` for a fixed rate ``r``,

    [[r^2 W_d, (A_d W_d + B_d Y_d)^T], [A_d W_d + B_d Y_d, W_{d+1}]] >= 0,    I <= W_d <= kappa I,

say (Schur complement, then ``P_d = W_d^-1``) ``A_cl,d^T P_{d+1} A_cl,d <= r^2 P_d``: the
periodic Lyapunov function ``V_d(x) = x^T W_d^-1 x`` falls by ``r^2`` every step. The
bound on the transient follows from it. ``V_{d+k}(x_{d+k}) <= r^{2k} V_d(x_d)``, with
``|x|^2 / lambda_max(W_{d+k}) <= V_{d+k}(x)`` and ``V_d(x) <= |x|^2 / lambda_min(W_d)``,
gives, for every start phase ``d`` and step count ``k >= 0``,

    ||Phi(d+k, d)||_2 <= sqrt(lambda_max(W_{d+k}) / lambda_min(W_d)) r^k <= sqrt(kappa) r^k,

so ``||M_d^j||_2 <= sqrt(kappa) (r^N)^j``: the certified rate per stride is ``r^N``,
``rho <= r^N``, and ``max_j ||M_d^j||_2 <= sqrt(kappa)`` when ``r <= 1``. The reported
``W_condition`` is ``max_d lambda_max(W_d) / min_d lambda_min(W_d) <= kappa``, the
certificate's own constant.

*Input bound* (Boyd, El Ghaoui, Feron & Balakrishnan, "Linear Matrix Inequalities in
System and Control Theory", SIAM 1994, sec. 7.2.3). Since ``V`` never grows, the
ellipsoids ``E_d = {x : x^T W_d^-1 x <= level}`` are invariant: ``x_d`` in ``E_d`` gives
``x_{d+1}`` in ``E_{d+1}``. On ``E_d`` the largest ``|u_i| = |k_i x|`` (``k_i`` the row
``i`` of ``K_d``) is ``sqrt(level k_i W_d k_i^T)``, so ``|u_i| <= beta_max`` on the whole
region iff ``[[beta_max^2, y_i], [y_i^T, W_d / level]] >= 0`` (``y_i`` the row of
``Y_d``). The LMIs are homogeneous in ``(W, Y)`` except this one. So ``W`` stays normalised
(``I <= W <= kappa I``) and the design minimises the peak-input gain ``sigma`` in

    [[Z_d, Y_d], [Y_d^T, W_d]] >= 0,    (Z_d)_ii <= sigma,

which bounds ``k_i W_d k_i^T <= sigma`` (the book's multi-input form). Then
``level = beta_max^2 / sigma``: the largest region for that rate and ``kappa``. It is
measured by the radius of the largest ball inside every ``E_d``, ``sqrt(level)`` (since
``W_d >= I``). That radius is the guarantee against a push of unknown direction, the
question the region answers; a ``log det`` objective would maximise the volume instead
and can buy it with thin directions. Every state with ``|x_d| <= radius`` at any phase
keeps ``|u_i| <= beta_max`` for ever and converges at rate ``r``. ``beta_max`` only scales
``level``, so one solve serves every bound. Without ``beta_max`` the design minimises
``kappa`` instead (``I <= W_d <= s I``, ``s`` minimised below the cap).

*Smallest rate.* :func:`smallest_rate` bisects on ``r``. Feasibility of the rate LMI does
not need ``Y``: by the elimination lemma (Gahinet & Apkarian, "A linear matrix inequality
approach to H-infinity control", IJRNC 4, 1994) a ``Y_d`` exists iff
``B_d,perp^T (r^2 W_{d+1} - A_d W_d A_d^T) B_d,perp > 0``, ``B_d,perp`` an orthonormal
basis of the left null space of ``B_d``. The bisection therefore solves that smaller
SDP in ``W`` alone, then the full SDP once at the rate found.

*Modulo a neutral subspace* (``basis``). A caller that does not need some directions
to converge (a biped's heading: yaw) passes, per phase, an orthonormal basis ``V_d``
``(n_d, r_d)`` of the subspace to stabilise. The neutral directions
(``range(V_d)^perp``) must be carried into the next phase's neutral directions:
``V_{d+1}^T A_d (I - V_d V_d^T) = 0``. Then ``z_d = V_d^T x_d`` evolves by itself,
``z_{d+1} = (V_{d+1}^T A_d V_d + V_{d+1}^T B_d K'_d) z_d``, and the gain in the full
coordinates is ``K_d = K'_d V_d^T`` (blind to the neutral directions). ``W``, ``P`` and
every certificate live in the ``z`` coordinates; the full closed loop keeps the
neutral eigenvalues (yaw's 1), reported as ``spectral_radius_full``. Selecting
coordinates (``V_d`` = columns of the identity) is deleting the neutral rows and
columns.

*Impulses* (:func:`impulse_bounds`). A push during step ``d`` adds ``E_d w`` to the
next state. The certificate alone bounds the impulse that lands inside the region, the
persistent impulses that never drive a state out of it, and the ISS gain from impulses
at every phase to the state; no SDP is solved.

Every solution is rechecked in numpy (:func:`check_periodic`): the LMI in its
Schur-complement form, ``I <= W <= kappa I``, ``rho(M) <= r^N`` and the transient bound
against directly computed ``||Phi(d+k, d)||_2``. An SDP whose solution fails the
recheck beyond ``CHECK_RTOL`` raises :class:`~synth.errors.SynthesisError`, whatever the
solver's status said; an infeasible SDP raises :class:`~synth.errors.BMIInfeasible`.
"""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Self

import cvxpy as cp
import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from synth.errors import BMIInfeasible, SynthesisError
from synth.persistence import finite_or_none
from synth.spectra import spectral_radius
from synth.synthesis.bmi import CHECK_RTOL, DEFAULT_SOLVER_OPTIONS, KAPPA, transient_bound

__all__ = [
    "PeriodicLQR",
    "PeriodicLMI",
    "PeriodicCheck",
    "ImpulseBounds",
    "periodic_lqr",
    "periodic_lmi",
    "smallest_rate",
    "check_periodic",
    "impulse_bounds",
    "closed_loop",
    "monodromy",
    "RICCATI_RTOL",
    "MAX_SWEEPS",
    "LMI_MARGIN",
    "RATE_ATOL",
    "INVARIANCE_RTOL",
    "MAX_RATE_RAISES",
    "EIGENVALUE_ATOL",
    "MAX_CHECK_STEPS",
    "SYMMETRY_RTOL",
]

FloatArray = NDArray[np.float64]

#: The Riccati recursion has converged when one sweep changes ``P_0`` by less than this
#: (relative, spectral norm): far below any gain's meaning, above round-off.
RICCATI_RTOL = 1e-12
#: Most sweeps of the Riccati recursion; each sweep shrinks the error by about
#: ``rho^2`` of the closed loop, so this covers ``rho`` up to ~0.998 per stride.
MAX_SWEEPS = 10_000
#: Margin of the rate, input and eliminated LMIs (``>= LMI_MARGIN * I``), standing in
#: for strict ``> 0`` above Clarabel's 1e-8 feasibility tolerance, so that a solution
#: within the solver's accuracy is still exactly feasible.
LMI_MARGIN = 1e-7
#: The SDPs are solved at a rate and a cap this much (relative) tighter than the ones
#: certified: Clarabel's tolerances are relative to the data's scale (``W`` up to
#: ``kappa``), so a solution at the very edge can miss the nominal inequality by ~1e-5
#: relative; solving tighter leaves the numpy recheck at the nominal values room to pass.
SOLVE_TIGHTENING = 1e-4
#: Bisection on the rate per step stops when the feasible and infeasible ends are this
#: close: rates live in ``(0, 1]`` and a step-to-step factor 1e-3 apart is the same design.
RATE_ATOL = 1e-3
#: A neutral subspace counts as carried into the next phase's when
#: ``||V_{d+1}^T A_d (I - V_d V_d^T)||_2 <= INVARIANCE_RTOL * max(1, ||A_d||_2)``: Jacobians
#: of an integrated map carry ~1e-9 of integration error, a real coupling is far larger.
INVARIANCE_RTOL = 1e-6
#: After the bisection, the full SDP is tried at the feasible end raised by
#: ``rate_atol (2^j - 1)``, ``j < MAX_RATE_RAISES``, in case the margin of the full LMI makes
#: the very edge of the eliminated one infeasible.
MAX_RATE_RAISES = 4
#: Eigenvalues of a defective monodromy (a deadbeat design's is nilpotent) are computed
#: only to about ``(eps ||M||)^(1/p)`` for a Jordan block of size ``p``; ``rho(M) <= r^N``
#: is checked to this absolute tolerance times ``max(1, ||M||_2)`` on top of ``CHECK_RTOL``.
EIGENVALUE_ATOL = 1e-6
#: Weights (``Q``, ``R``, ``W``) count as symmetric to this (relative to their largest
#: entry): products such as ``M D M^T`` are symmetric only to round-off.
SYMMETRY_RTOL = 1e-12
#: Most transition steps checked against the transient bound (per start phase).
MAX_CHECK_STEPS = 400

_ACCEPTED = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


# --------------------------------------------------------------------------- results


class _ListRecord:
    """``to_dict``/``from_dict`` of a frozen dataclass of floats, strings and matrices.

    Matrix fields (tuples of arrays, one per phase) become nested lists; infinite
    floats become ``None`` (JSON ``null``) and come back as ``inf``.
    """

    #: Fields holding one matrix per phase (``None`` allowed).
    MATRICES: ClassVar[tuple[str, ...]]
    #: Fields holding one float per phase.
    VECTORS: ClassVar[tuple[str, ...]] = ()

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready dictionary (inverse of :meth:`from_dict`)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            if value is None or isinstance(value, str | int | bool):
                out[f.name] = value
            elif f.name in self.MATRICES:
                out[f.name] = [np.asarray(m, dtype=float).tolist() for m in value]
            elif f.name in self.VECTORS:
                out[f.name] = [finite_or_none(float(v)) for v in value]
            else:
                out[f.name] = finite_or_none(float(value))
        return out

    @classmethod
    def from_dict(cls, record: Mapping[str, Any]) -> Self:
        """Rebuild from :meth:`to_dict`'s dictionary; one-line ``SynthesisError`` if malformed."""
        kwargs: dict[str, Any] = {}
        for f in dataclasses.fields(cls):  # type: ignore[arg-type]
            if f.name not in record:
                raise SynthesisError(f"{cls.__name__} record: missing field {f.name!r}")
            kwargs[f.name] = cls._field(f.name, str(f.type), record[f.name])
        return cls(**kwargs)

    @classmethod
    def _field(cls, name: str, annotation: str, value: Any) -> Any:
        """One field from its JSON value, by the field's kind (the annotation's text)."""
        try:
            if value is None:
                return math.inf if annotation == "float" else None
            if name in cls.MATRICES:
                return tuple(np.array(m, dtype=float) for m in value)
            if name in cls.VECTORS:
                return tuple(math.inf if v is None else float(v) for v in value)
            if annotation == "str":
                return str(value)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise TypeError(f"expected a number, got {type(value).__name__}")
            return int(value) if annotation == "int" else float(value)
        except (TypeError, ValueError) as exc:
            raise SynthesisError(f"{cls.__name__} record: field {name!r}: {exc}") from None


@dataclass(frozen=True)
class PeriodicLQR(_ListRecord):
    """Periodic LQR gains with their Riccati solution (module docstring).

    Attributes:
        K: Gains ``K_d`` ``(m_d, n_d)``, full coordinates (``u_d = K_d x_d``).
        P: Cost-to-go ``P_d`` ``(r_d, r_d)`` in the stabilised coordinates.
        basis: The ``V_d`` ``(n_d, r_d)`` of the stabilised subspace, or ``None`` (full
            state, ``r_d = n_d``).
        spectral_radius: ``rho`` of the closed-loop monodromy per stride, stabilised
            coordinates (numpy eigenvalues).
        spectral_radius_full: The same in full coordinates (with the neutral modes).
        transient_bounds: ``max_j ||M_d^j||_2`` per start phase ``d``, computed
            directly, stabilised coordinates.
        riccati_residual: ``max_d ||P_d - A_cl^T P_{d+1} A_cl - Q_d - K^T R K|| / ||P_d||``.
        sweeps: Sweeps of the recursion around the cycle.
        seconds: Wall time, s.
    """

    MATRICES: ClassVar[tuple[str, ...]] = ("K", "P", "basis")
    VECTORS: ClassVar[tuple[str, ...]] = ("transient_bounds",)

    K: tuple[FloatArray, ...]
    P: tuple[FloatArray, ...]
    basis: tuple[FloatArray, ...] | None
    spectral_radius: float
    spectral_radius_full: float
    transient_bounds: tuple[float, ...]
    riccati_residual: float
    sweeps: int
    seconds: float


@dataclass(frozen=True)
class PeriodicCheck:
    """What :func:`check_periodic` computed in numpy from ``(K, W)``.

    Attributes:
        achieved_rate: ``max_d ||L_{d+1}^-1 A_cl,d L_d||_2`` (``W_d = L_d L_d^T``), the
            least rate the ``W`` certifies; ``<= rate``.
        lmi_margin: ``min_d lambda_min(r^2 W_d - W_d A_cl,d^T W_{d+1}^-1 A_cl,d W_d)``,
            the rate LMI's slack in ``W``'s units (``>= 0`` up to round-off).
        W_condition: ``max_d lambda_max(W_d) / min_d lambda_min(W_d)``: the certificate
            bounds ``||Phi(d+k, d)||_2 <= sqrt(W_condition) r^k``.
        input_gain: ``max_{d,i} sqrt(k_i W_d k_i^T)``: the largest ``|u_i|`` on the
            normalised ellipsoids ``x^T W_d^-1 x <= 1``.
        spectral_radius: ``rho(M)`` per stride, stabilised coordinates.
        spectral_radius_full: ``rho(M)`` per stride, full coordinates.
        transient_bounds: ``max_j ||M_d^j||_2`` per start phase, stabilised coordinates.
    """

    achieved_rate: float
    lmi_margin: float
    W_condition: float
    input_gain: float
    spectral_radius: float
    spectral_radius_full: float
    transient_bounds: tuple[float, ...]


@dataclass(frozen=True)
class PeriodicLMI(PeriodicCheck, _ListRecord):
    """A certified periodic design: gains, Lyapunov weights and the region (module docstring).

    The certificate is ``(K, W, rate)`` with ``I <= W_d <= kappa I``. The fields of
    :class:`PeriodicCheck` (``achieved_rate``, ``lmi_margin``, ``W_condition``,
    ``input_gain``, ``spectral_radius``, ``spectral_radius_full``,
    ``transient_bounds``) are :func:`check_periodic`'s numpy recheck of it.

    Attributes:
        K: Gains ``K_d`` ``(m_d, n_d)``, full coordinates.
        W: Lyapunov weights ``W_d`` ``(r_d, r_d)``, stabilised coordinates, normalised
            to ``min_d lambda_min(W_d) = 1``.
        basis: ``V_d`` ``(n_d, r_d)`` or ``None`` (full state).
        rate: Certified rate per step ``r`` (per stride ``r^N``).
        kappa: The cap ``kappa`` of ``I <= W_d <= kappa I`` in force.
        beta_max: Input bound ``|u_i| <= beta_max`` on the region, or ``None`` (the design
            then minimised ``W_condition``).
        sigma: The solver's bound on ``input_gain^2`` (``None`` without ``beta_max``).
        status: The solver's status of the final SDP.
        solves: SDPs solved (bisection included).
        seconds: Wall time, s.
    """

    MATRICES: ClassVar[tuple[str, ...]] = ("K", "W", "basis")
    VECTORS: ClassVar[tuple[str, ...]] = ("transient_bounds",)

    K: tuple[FloatArray, ...]
    W: tuple[FloatArray, ...]
    basis: tuple[FloatArray, ...] | None
    rate: float
    kappa: float
    beta_max: float | None
    sigma: float | None
    status: str
    solves: int
    seconds: float

    @property
    def stride_rate(self) -> float:
        """Certified rate per stride ``r^N``."""
        return float(self.rate ** len(self.W))

    @property
    def transient_certified(self) -> float:
        """``sqrt(W_condition)``: the certificate's bound on ``||Phi(d+k, d)||_2 / r^k``."""
        return math.sqrt(self.W_condition)

    @property
    def level(self) -> float:
        """``level`` of the region ``E_d = {z : z^T W_d^-1 z <= level}`` (``inf``: no input)."""
        if self.beta_max is None:
            raise SynthesisError("periodic LMI: no region without beta_max")
        if self.input_gain == 0.0:
            return math.inf
        return (self.beta_max / self.input_gain) ** 2

    @property
    def semi_axes(self) -> tuple[float, ...]:
        """Smallest semi-axis of each ``E_d``, ``sqrt(level lambda_min(W_d))`` (state units)."""
        level = self.level
        return tuple(math.sqrt(level * float(np.linalg.eigvalsh(W)[0])) for W in self.W)

    @property
    def radius(self) -> float:
        """Radius of the largest ball inside every ``E_d``: the guaranteed region."""
        return min(self.semi_axes)


# --------------------------------------------------------------------------- system


def _as_phases(name: str, mats: Sequence[ArrayLike], N: int | None = None) -> list[FloatArray]:
    out = [np.asarray(m, dtype=float) for m in mats]
    if N is not None and len(out) != N:
        raise SynthesisError(f"periodic system: {name} has {len(out)} phases, A has {N}")
    for d, m in enumerate(out):
        if m.ndim != 2 or not np.all(np.isfinite(m)):
            raise SynthesisError(f"periodic system: {name}[{d}] is not a finite matrix")
    return out


def _symmetric(name: str, M: FloatArray, n: int) -> FloatArray:
    """``M`` ``(n, n)`` symmetric to ``SYMMETRY_RTOL``, returned exactly symmetric."""
    if M.shape != (n, n):
        raise SynthesisError(f"{name} is {M.shape}, needs ({n}, {n})")
    if float(np.max(np.abs(M - M.T), initial=0.0)) > SYMMETRY_RTOL * max(
        1.0, float(np.max(np.abs(M), initial=0.0))
    ):
        raise SynthesisError(f"{name} is not symmetric")
    return 0.5 * (M + M.T)


def _system(A: Sequence[ArrayLike], B: Sequence[ArrayLike]) -> tuple[list[FloatArray], ...]:
    """Validated ``(A, B)``: ``A_d`` ``(n_{d+1}, n_d)``, ``B_d`` ``(n_{d+1}, m_d)``."""
    if len(A) == 0:
        raise SynthesisError("periodic system: A has no phases")
    As = _as_phases("A", A)
    Bs = _as_phases("B", B, len(As))
    N = len(As)
    for d in range(N):
        if As[d].shape[0] != As[(d + 1) % N].shape[1]:
            raise SynthesisError(
                f"periodic system: A[{d}] is {As[d].shape} but A[{(d + 1) % N}] is "
                f"{As[(d + 1) % N].shape}: rows of A[d] must match the columns of A[d+1]"
            )
        if Bs[d].shape[0] != As[d].shape[0]:
            raise SynthesisError(
                f"periodic system: B[{d}] has {Bs[d].shape[0]} rows, A[{d}] has {As[d].shape[0]}"
            )
    return As, Bs


def _orthonormal_basis(basis: Sequence[ArrayLike], As: list[FloatArray]) -> list[FloatArray]:
    Vs = _as_phases("basis", basis, len(As))
    for d, V in enumerate(Vs):
        n = As[d].shape[1]
        if V.shape[0] != n or V.shape[1] == 0:
            raise SynthesisError(f"periodic system: basis[{d}] is {V.shape}, needs ({n}, r >= 1)")
        gram = V.T @ V
        if float(np.max(np.abs(gram - np.eye(V.shape[1])))) > CHECK_RTOL:
            raise SynthesisError(f"periodic system: basis[{d}] has no orthonormal columns")
    return Vs


def _reduce(
    As: list[FloatArray], Bs: list[FloatArray], basis: Sequence[ArrayLike] | None
) -> tuple[list[FloatArray], list[FloatArray], list[FloatArray] | None]:
    """``(V_{d+1}^T A_d V_d, V_{d+1}^T B_d, V)`` after checking the neutral invariance."""
    if basis is None:
        return As, Bs, None
    Vs = _orthonormal_basis(basis, As)
    N = len(As)
    Ar, Br = [], []
    for d in range(N):
        V, Vn = Vs[d], Vs[(d + 1) % N]
        leak = float(np.linalg.norm(Vn.T @ As[d] - (Vn.T @ As[d] @ V) @ V.T, 2))
        if leak > INVARIANCE_RTOL * max(1.0, float(np.linalg.norm(As[d], 2))):
            raise SynthesisError(
                f"periodic system: A[{d}] couples the neutral directions into the stabilised "
                f"ones (||V[{(d + 1) % N}]^T A[{d}] (I - V V^T)|| = {leak:.3g})"
            )
        Ar.append(Vn.T @ As[d] @ V)
        Br.append(Vn.T @ Bs[d])
    return Ar, Br, Vs


def closed_loop(
    A: Sequence[ArrayLike], B: Sequence[ArrayLike], K: Sequence[ArrayLike]
) -> list[FloatArray]:
    """``A_cl,d = A_d + B_d K_d`` for every phase (shapes as in the module docstring)."""
    As, Bs = _system(A, B)
    Ks = _as_phases("K", K, len(As))
    for d, (Bd, Kd) in enumerate(zip(Bs, Ks, strict=True)):
        if Kd.shape != (Bd.shape[1], As[d].shape[1]):
            raise SynthesisError(
                f"periodic system: K[{d}] is {Kd.shape}, needs {(Bd.shape[1], As[d].shape[1])}"
            )
    return [Ad + Bd @ Kd for Ad, Bd, Kd in zip(As, Bs, Ks, strict=True)]


def monodromy(A_cl: Sequence[ArrayLike], phase: int = 0) -> FloatArray:
    """``M_phase = A_cl,phase+N-1 ... A_cl,phase`` ``(n_phase, n_phase)``: the stride map."""
    mats = [np.asarray(m, dtype=float) for m in A_cl]
    N = len(mats)
    M = np.eye(mats[phase % N].shape[1])
    for k in range(N):
        M = mats[(phase + k) % N] @ M
    return M


def _closed_loop_numbers(
    Acl_red: list[FloatArray], Acl_full: list[FloatArray]
) -> tuple[float, float, tuple[float, ...]]:
    """``(rho, rho_full, transient per phase)`` of the closed loop (module docstring)."""
    N = len(Acl_red)
    rho = spectral_radius(monodromy(Acl_red))
    rho_full = spectral_radius(monodromy(Acl_full))
    transients = tuple(transient_bound(monodromy(Acl_red, d))[0] for d in range(N))
    return rho, rho_full, transients


def _lift(Ks: list[FloatArray], Vs: list[FloatArray] | None) -> tuple[FloatArray, ...]:
    return tuple(Ks if Vs is None else [K @ V.T for K, V in zip(Ks, Vs, strict=True)])


# --------------------------------------------------------------------------- LQR


def _riccati_sweep(
    A: list[FloatArray],
    B: list[FloatArray],
    Q: list[FloatArray],
    R: list[FloatArray],
    P: list[FloatArray],
    K: list[FloatArray],
) -> None:
    """One backward sweep around the cycle, from ``P_N = P_0``; updates ``P`` and ``K``."""
    nxt = P[0]
    for d in range(len(A) - 1, -1, -1):
        PB = nxt @ B[d]
        K[d] = -np.asarray(np.linalg.solve(R[d] + B[d].T @ PB, PB.T @ A[d]), dtype=float)
        Acl = A[d] + B[d] @ K[d]
        Pd = Acl.T @ nxt @ Acl + Q[d] + K[d].T @ R[d] @ K[d]  # Joseph form: stays >= 0
        P[d] = nxt = 0.5 * (Pd + Pd.T)


def periodic_lqr(
    A: Sequence[ArrayLike],
    B: Sequence[ArrayLike],
    Q: Sequence[ArrayLike],
    R: Sequence[ArrayLike],
    *,
    basis: Sequence[ArrayLike] | None = None,
) -> PeriodicLQR:
    """Periodic discrete LQR by the Riccati recursion run around the cycle (module docstring).

    Args:
        A: ``A_d`` ``(n_{d+1}, n_d)``, ``N`` phases.
        B: ``B_d`` ``(n_{d+1}, m_d)``.
        Q: State weights ``Q_d`` ``(n_d, n_d)``, symmetric ``>= 0``, full coordinates
            (reduced to ``V_d^T Q_d V_d`` with a ``basis``).
        R: Input weights ``R_d`` ``(m_d, m_d)``, symmetric ``> 0``.
        basis: Optional orthonormal ``V_d`` ``(n_d, r_d)`` of the subspace to stabilise.

    Returns:
        The :class:`PeriodicLQR`.

    Raises:
        SynthesisError: Bad shapes or weights, a recursion that does not converge in
            ``MAX_SWEEPS`` sweeps (not stabilizable, or not detectable through ``Q``), or
            a closed loop that is not stable.
    """
    start = time.perf_counter()
    As, Bs = _system(A, B)
    N = len(As)
    Qs = _as_phases("Q", Q, N)
    Rs = _as_phases("R", R, N)
    for d in range(N):
        n, m = As[d].shape[1], Bs[d].shape[1]
        Qs[d] = _symmetric(f"periodic LQR: Q[{d}]", Qs[d], n)
        Rs[d] = _symmetric(f"periodic LQR: R[{d}]", Rs[d], m)
        if m and float(np.linalg.eigvalsh(Rs[d])[0]) <= 0.0:
            raise SynthesisError(f"periodic LQR: R[{d}] is not positive definite")
        if n and float(np.linalg.eigvalsh(Qs[d])[0]) < -CHECK_RTOL * max(1.0, np.abs(Qs[d]).max()):
            raise SynthesisError(f"periodic LQR: Q[{d}] is not positive semidefinite")
    Ar, Br, Vs = _reduce(As, Bs, basis)
    if Vs is not None:
        Qs = [V.T @ Qd @ V for V, Qd in zip(Vs, Qs, strict=True)]
    P = [np.zeros((a.shape[1], a.shape[1])) for a in Ar]
    K = [np.zeros((b.shape[1], a.shape[1])) for a, b in zip(Ar, Br, strict=True)]
    change = math.inf
    sweeps = 0
    while sweeps < MAX_SWEEPS:
        sweeps += 1
        P0_old = P[0]
        with np.errstate(over="ignore", invalid="ignore"):  # divergence is caught below
            _riccati_sweep(Ar, Br, Qs, Rs, P, K)
        if not np.all(np.isfinite(P[0])):
            break
        change = float(np.linalg.norm(P[0] - P0_old, 2))
        if change <= RICCATI_RTOL * max(float(np.linalg.norm(P[0], 2)), 1e-300):
            break
    scale = max(float(np.linalg.norm(P[0], 2)), 1e-300)
    if not (np.all(np.isfinite(P[0])) and change <= RICCATI_RTOL * scale):
        raise SynthesisError(
            f"periodic LQR: the Riccati recursion did not converge in {sweeps} sweeps "
            f"(relative change {change / scale:.3g}): not stabilizable, or not detectable "
            "through Q"
        )
    residual = 0.0
    for d in range(N):
        Acl = Ar[d] + Br[d] @ K[d]
        nxt = P[(d + 1) % N]
        res = P[d] - Acl.T @ nxt @ Acl - Qs[d] - K[d].T @ Rs[d] @ K[d]
        residual = max(
            residual, float(np.linalg.norm(res, 2)) / max(float(np.linalg.norm(P[d], 2)), 1e-300)
        )
    Kfull = _lift(K, Vs)
    rho, rho_full, transients = _closed_loop_numbers(
        [a + b @ k for a, b, k in zip(Ar, Br, K, strict=True)], closed_loop(As, Bs, Kfull)
    )
    if not rho < 1.0:
        raise SynthesisError(f"periodic LQR: closed-loop spectral radius {rho:.6g} >= 1")
    return PeriodicLQR(
        K=Kfull,
        P=tuple(P),
        basis=None if Vs is None else tuple(Vs),
        spectral_radius=rho,
        spectral_radius_full=rho_full,
        transient_bounds=transients,
        riccati_residual=residual,
        sweeps=sweeps,
        seconds=time.perf_counter() - start,
    )


# --------------------------------------------------------------------------- checks


def _weights(Ws: Sequence[ArrayLike], dims: list[int], kappa: float) -> list[FloatArray]:
    out = _as_phases("W", Ws, len(dims))
    for d, n in enumerate(dims):
        _symmetric(f"periodic certificate: W[{d}]", out[d], n)
    eig = [np.linalg.eigvalsh(W) for W in out]
    low, high = min(float(e[0]) for e in eig), max(float(e[-1]) for e in eig)
    if low < 1.0 - CHECK_RTOL or high > kappa * (1.0 + CHECK_RTOL):
        raise SynthesisError(
            f"periodic certificate: eigenvalues of W in [{low:.6g}, {high:.6g}], "
            f"not in [1, kappa = {kappa:g}]"
        )
    return out


def _transient_check(Acl: list[FloatArray], Ws: list[FloatArray], rate: float) -> None:
    """``||Phi(d+k, d)||_2 <= sqrt(lambda_max(W_{d+k}) / lambda_min(W_d)) r^k`` for all d, k.

    Each product is compared with the bound up to ``CHECK_RTOL`` plus its own rounding
    error, ``k n eps prod_i ||A_cl,i||_2``; the loop stops once the bound is below 1e-14.
    """
    N = len(Acl)
    lam = [np.linalg.eigvalsh(W)[[0, -1]] for W in Ws]
    norms = [float(np.linalg.norm(a, 2)) for a in Acl]
    eps = float(np.finfo(float).eps)
    for d in range(N):
        Phi = np.eye(Acl[d].shape[1])
        product = 1.0
        for k in range(1, MAX_CHECK_STEPS + 1):
            e = (d + k - 1) % N
            Phi = Acl[e] @ Phi
            product *= norms[e]
            bound = math.sqrt(lam[(d + k) % N][1] / lam[d][0]) * rate**k
            actual = float(np.linalg.norm(Phi, 2))
            rounding = k * max(Phi.shape) * eps * product
            if actual > bound * (1.0 + CHECK_RTOL) + rounding:
                raise SynthesisError(
                    f"periodic certificate: ||Phi({d}+{k}, {d})|| = {actual:.9g} exceeds the "
                    f"certified bound {bound:.9g}"
                )
            if bound < 1e-14:
                break


def check_periodic(
    A: Sequence[ArrayLike],
    B: Sequence[ArrayLike],
    K: Sequence[ArrayLike],
    W: Sequence[ArrayLike],
    rate: float,
    kappa: float,
    *,
    basis: Sequence[ArrayLike] | None = None,
) -> PeriodicCheck:
    """Recheck a periodic certificate ``(K, W, rate)`` in numpy; raise if any check fails.

    Checks, each to ``CHECK_RTOL``: ``W_d`` symmetric with ``I <= W_d <= kappa I``; the
    rate LMI in its Schur form, ``||L_{d+1}^-1 A_cl,d L_d||_2 <= rate`` (``W_d = L_d
    L_d^T``); ``rho(M) <= rate^N`` (plus ``EIGENVALUE_ATOL``); and the transient bound of
    the module docstring against the products ``Phi(d+k, d)`` computed directly. With a
    ``basis`` it also checks that ``K_d`` vanishes on the neutral directions, and works
    in the stabilised coordinates (``W_d`` ``(r_d, r_d)``).

    Args:
        A: ``A_d`` ``(n_{d+1}, n_d)``, full coordinates.
        B: ``B_d`` ``(n_{d+1}, m_d)``.
        K: Gains ``K_d`` ``(m_d, n_d)``, full coordinates.
        W: Weights ``W_d`` ``(r_d, r_d)``.
        rate: Claimed rate per step, ``> 0``.
        kappa: Claimed cap of ``I <= W_d <= kappa I``.
        basis: Optional orthonormal ``V_d`` ``(n_d, r_d)``.

    Returns:
        The :class:`PeriodicCheck` of the numbers computed.

    Raises:
        SynthesisError: One line naming the check that failed.
    """
    As, Bs = _system(A, B)
    Acl_full = closed_loop(As, Bs, K)
    if not (rate > 0 and math.isfinite(rate)):
        raise SynthesisError(f"periodic certificate: rate must be positive and finite, got {rate}")
    Ar, Br, Vs = _reduce(As, Bs, basis)
    Ks = [np.asarray(k, dtype=float) for k in K]
    if Vs is not None:
        for d, (Kd, V) in enumerate(zip(Ks, Vs, strict=True)):
            blind = float(np.linalg.norm(Kd - (Kd @ V) @ V.T, 2))
            if blind > CHECK_RTOL * max(1.0, float(np.linalg.norm(Kd, 2))):
                raise SynthesisError(
                    f"periodic certificate: K[{d}] acts on the neutral directions ({blind:.3g})"
                )
        Ks = [Kd @ V for Kd, V in zip(Ks, Vs, strict=True)]
    N = len(Ar)
    Ws = _weights(W, [a.shape[1] for a in Ar], kappa)
    Acl = [a + b @ k for a, b, k in zip(Ar, Br, Ks, strict=True)]
    Ls = [np.linalg.cholesky(Wd) for Wd in Ws]
    achieved, margin = 0.0, math.inf
    for d in range(N):
        nxt = (d + 1) % N
        whitened = scipy.linalg.solve_triangular(Ls[nxt], Acl[d] @ Ls[d], lower=True)
        achieved = max(achieved, float(np.linalg.norm(whitened, 2)))
        GW = Acl[d] @ Ws[d]
        slack = rate**2 * Ws[d] - GW.T @ scipy.linalg.cho_solve((Ls[nxt], True), GW)
        margin = min(margin, float(np.linalg.eigvalsh(0.5 * (slack + slack.T))[0]))
    if achieved > rate * (1.0 + CHECK_RTOL):
        raise SynthesisError(
            f"periodic certificate: ||L_(d+1)^-1 A_cl L_d|| = {achieved:.9g} exceeds the "
            f"rate {rate:.9g}"
        )
    rho, rho_full, transients = _closed_loop_numbers(Acl, Acl_full)
    M = monodromy(Acl)
    if rho > rate**N * (1.0 + CHECK_RTOL) + EIGENVALUE_ATOL * max(1.0, float(np.linalg.norm(M, 2))):
        raise SynthesisError(
            f"periodic certificate: spectral radius {rho:.9g} per stride exceeds rate^N = "
            f"{rate**N:.9g}"
        )
    _transient_check(Acl, Ws, max(rate, achieved))  # W's own rate, within CHECK_RTOL of rate
    eig = [np.linalg.eigvalsh(Wd) for Wd in Ws]
    gains = [
        float(np.max(np.einsum("ij,jk,ik->i", k, Wd, k)))
        for k, Wd in zip(Ks, Ws, strict=True)
        if k.size
    ]
    return PeriodicCheck(
        achieved_rate=achieved,
        lmi_margin=margin,
        W_condition=max(float(e[-1]) for e in eig) / min(float(e[0]) for e in eig),
        input_gain=math.sqrt(max(gains, default=0.0)),
        spectral_radius=rho,
        spectral_radius_full=rho_full,
        transient_bounds=transients,
    )


# --------------------------------------------------------------------------- SDPs


@dataclass(frozen=True)
class _Design:
    """The full SDP of a rate (``c = rate^2`` a parameter; DPP)."""

    problem: cp.Problem
    c: cp.Parameter
    W: list[cp.Variable]
    Y: list[cp.Variable | None]
    sigma: cp.Variable | None


def _sym(M: Any) -> Any:
    return 0.5 * (M + M.T)


def _design_problem(
    Ar: list[FloatArray], Br: list[FloatArray], kappa: float, region: bool
) -> _Design:
    """Rate LMI, ``I <= W <= kappa I`` and the objective (module docstring)."""
    N = len(Ar)
    kappa = kappa * (1.0 - SOLVE_TIGHTENING)
    c = cp.Parameter(nonneg=True, name="rate_squared")
    W = [
        cp.Variable((a.shape[1], a.shape[1]), symmetric=True, name=f"W{d}")
        for d, a in enumerate(Ar)
    ]
    Y = [
        cp.Variable((b.shape[1], a.shape[1]), name=f"Y{d}") if b.shape[1] else None
        for d, (a, b) in enumerate(zip(Ar, Br, strict=True))
    ]
    sigma = cp.Variable(nonneg=True, name="sigma") if region else None
    s = None if region else cp.Variable(name="kappa")
    constraints = []
    for d in range(N):
        n = Ar[d].shape[1]
        Yd = Y[d]
        G = Ar[d] @ W[d] if Yd is None else Ar[d] @ W[d] + Br[d] @ Yd
        lmi = cp.bmat([[c * W[d], G.T], [G, W[(d + 1) % N]]])
        constraints += [_sym(lmi) >> LMI_MARGIN * np.eye(lmi.shape[0]), W[d] >> np.eye(n)]
        if s is not None:
            constraints.append(s * np.eye(n) - W[d] >> 0)
        else:
            constraints.append(kappa * np.eye(n) - W[d] >> 0)
        if sigma is not None and Yd is not None:
            m = Br[d].shape[1]
            Z = cp.Variable((m, m), symmetric=True, name=f"Z{d}")
            box = cp.bmat([[Z, Yd], [Yd.T, W[d]]])
            constraints += [_sym(box) >> LMI_MARGIN * np.eye(m + n), cp.diag(Z) <= sigma]
    if s is not None:
        constraints.append(s <= kappa)
    problem = cp.Problem(cp.Minimize(sigma if sigma is not None else s), constraints)
    assert problem.is_dpp(), "the periodic design SDP must be DPP"
    return _Design(problem, c, W, Y, sigma)


@dataclass(frozen=True)
class _RateProblem:
    """The rate LMI with ``Y`` eliminated (``c = rate^2`` a parameter; DPP).

    ``projections`` holds ``(d, B_d,perp, B_d,perp^T A_d)`` for the phases with an
    unactuated direction; the others constrain nothing.
    """

    problem: cp.Problem
    c: cp.Parameter
    W: list[cp.Variable]
    projections: list[tuple[int, FloatArray, FloatArray]]
    kappa: float


def _rate_problem(Ar: list[FloatArray], Br: list[FloatArray], kappa: float) -> _RateProblem:
    """``B_perp^T (c W_{d+1} - A_d W_d A_d^T) B_perp >= 0``, ``I <= W <= kappa I``."""
    N = len(Ar)
    c = cp.Parameter(nonneg=True, name="rate_squared")
    W = [
        cp.Variable((a.shape[1], a.shape[1]), symmetric=True, name=f"W{d}")
        for d, a in enumerate(Ar)
    ]
    constraints = []
    projections = []
    cap = kappa * (1.0 - SOLVE_TIGHTENING)
    for d in range(N):
        n = Ar[d].shape[1]
        constraints += [W[d] >> np.eye(n), cap * np.eye(n) - W[d] >> 0]
        Bp = scipy.linalg.null_space(Br[d].T) if Br[d].shape[1] else np.eye(Ar[d].shape[0])
        if Bp.shape[1] == 0:
            continue  # every direction is actuated: a Y_d exists at any rate
        G = Bp.T @ Ar[d]
        projections.append((d, Bp, G))
        M = c * (Bp.T @ W[(d + 1) % N] @ Bp) - G @ W[d] @ G.T
        constraints.append(_sym(M) >> LMI_MARGIN * np.eye(Bp.shape[1]))
    problem = cp.Problem(cp.Minimize(0), constraints)
    assert problem.is_dpp(), "the eliminated rate SDP must be DPP"
    return _RateProblem(problem, c, W, projections, kappa)


def _rate_feasible(rp: _RateProblem, rate: float, options: Mapping[str, Any]) -> bool:
    """Whether the eliminated SDP has a solution at ``rate`` that passes its numpy check.

    The check: ``I <= W <= kappa I`` (to ``CHECK_RTOL``) and each projected matrix
    exactly positive semidefinite (the imposed margin covers solver round-off).
    """
    rp.c.value = (rate * (1.0 - SOLVE_TIGHTENING)) ** 2
    if not _solve(rp.problem, options):
        return False
    Ws = [_sym(np.asarray(w.value, dtype=float)) for w in rp.W]
    try:
        _weights(Ws, [w.shape[0] for w in Ws], rp.kappa)
    except SynthesisError:
        return False
    N = len(Ws)
    for d, Bp, G in rp.projections:
        M = rate**2 * (Bp.T @ Ws[(d + 1) % N] @ Bp) - G @ Ws[d] @ G.T
        if float(np.linalg.eigvalsh(_sym(M))[0]) < 0.0:
            return False
    return True


def _solve(problem: cp.Problem, options: Mapping[str, Any]) -> bool:
    """Solve; ``True`` if the solver reports a solution (not yet a certificate)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            problem.solve(solver=cp.CLARABEL, **options)
    except cp.SolverError:
        return False
    return problem.status in _ACCEPTED and all(v.value is not None for v in problem.variables())


def _options(solver_options: Mapping[str, Any] | None) -> dict[str, Any]:
    return dict(DEFAULT_SOLVER_OPTIONS if solver_options is None else solver_options)


def _check_kappa(kappa: float) -> None:
    if not (kappa >= 1.0 and math.isfinite(kappa)):
        raise SynthesisError(f"periodic LMI: kappa must be finite and >= 1, got {kappa}")


def _certify(
    system: tuple[list[FloatArray], list[FloatArray]],
    reduced: tuple[list[FloatArray], list[FloatArray], list[FloatArray] | None],
    design: _Design,
    rate: float,
    kappa: float,
    beta_max: float | None,
    options: Mapping[str, Any],
) -> PeriodicLMI:
    """Solve the full SDP at ``rate`` and recheck it, or raise.

    Raises:
        BMIInfeasible: The solver found no solution.
        SynthesisError: The solution failed the numpy recheck.
    """
    start = time.perf_counter()
    Ar, Br, Vs = reduced
    design.c.value = (rate * (1.0 - SOLVE_TIGHTENING)) ** 2
    if not _solve(design.problem, options):
        raise BMIInfeasible(
            f"periodic LMI infeasible at rate {rate:.6g} with kappa = {kappa:g} "
            f"(solver status {design.problem.status})"
        )
    Ws = [_sym(np.asarray(w.value, dtype=float)) for w in design.W]
    Ks = [
        np.zeros((b.shape[1], a.shape[1]))
        if y is None
        else np.linalg.solve(Wd, np.asarray(y.value, dtype=float).T).T
        for a, b, y, Wd in zip(Ar, Br, design.Y, Ws, strict=True)
    ]
    low = min(float(np.linalg.eigvalsh(Wd)[0]) for Wd in Ws)
    if not low > 0.0:
        raise SynthesisError(f"periodic LMI: the solver's W is not positive definite ({low:.3g})")
    Ws = [Wd / low for Wd in Ws]  # K = Y W^-1 is unchanged; min_d lambda_min(W_d) = 1
    sigma = None
    if design.sigma is not None:
        sigma = float(np.asarray(design.sigma.value)) / low
    Kfull = _lift(Ks, Vs)
    check = check_periodic(system[0], system[1], Kfull, Ws, rate, kappa, basis=Vs)
    if sigma is not None and check.input_gain**2 > sigma * (1.0 + CHECK_RTOL) + LMI_MARGIN:
        raise SynthesisError(
            f"periodic certificate: input gain^2 {check.input_gain**2:.9g} exceeds the "
            f"saturation LMI's bound {sigma:.9g}"
        )
    return PeriodicLMI(
        **{f.name: getattr(check, f.name) for f in dataclasses.fields(check)},
        K=Kfull,
        W=tuple(Ws),
        basis=None if Vs is None else tuple(Vs),
        rate=float(rate),
        kappa=float(kappa),
        beta_max=beta_max,
        sigma=sigma,
        status=str(design.problem.status),
        solves=1,
        seconds=time.perf_counter() - start,
    )


def _prepare(
    A: Sequence[ArrayLike],
    B: Sequence[ArrayLike],
    kappa: float,
    beta_max: float | None,
    basis: Sequence[ArrayLike] | None,
) -> tuple[
    tuple[list[FloatArray], list[FloatArray]],
    tuple[list[FloatArray], list[FloatArray], list[FloatArray] | None],
]:
    _check_kappa(kappa)
    if beta_max is not None and not (beta_max > 0 and math.isfinite(beta_max)):
        raise SynthesisError(f"periodic LMI: beta_max must be positive and finite, got {beta_max}")
    As, Bs = _system(A, B)
    return (As, Bs), _reduce(As, Bs, basis)


def periodic_lmi(
    A: Sequence[ArrayLike],
    B: Sequence[ArrayLike],
    rate: float,
    *,
    kappa: float = KAPPA,
    beta_max: float | None = None,
    basis: Sequence[ArrayLike] | None = None,
    solver_options: Mapping[str, Any] | None = None,
) -> PeriodicLMI:
    """The certified design at a given rate per step (module docstring).

    With ``beta_max`` it maximises the region (minimises the peak-input gain ``sigma``)
    under the cap ``kappa``; without, it minimises ``W_condition`` up to ``kappa``.

    Args:
        A: ``A_d`` ``(n_{d+1}, n_d)``, ``N`` phases.
        B: ``B_d`` ``(n_{d+1}, m_d)``.
        rate: Rate per step ``r``, ``0 < r <= 1``.
        kappa: Cap of ``I <= W_d <= kappa I`` (``>= 1``).
        beta_max: Bound on every ``|u_i|`` in the region (input units, e.g. rad).
        basis: Optional orthonormal ``V_d`` ``(n_d, r_d)`` of the subspace to stabilise.
        solver_options: Clarabel options (default the engine's).

    Returns:
        The checked :class:`PeriodicLMI`.

    Raises:
        BMIInfeasible: No certificate at this rate and ``kappa`` (one line).
        SynthesisError: Bad input, or a solution that fails the numpy recheck.
    """
    start = time.perf_counter()
    if not (0.0 < rate <= 1.0):
        raise SynthesisError(f"periodic LMI: rate must be in (0, 1], got {rate}")
    system, reduced = _prepare(A, B, kappa, beta_max, basis)
    design = _design_problem(reduced[0], reduced[1], kappa, beta_max is not None)
    result = _certify(system, reduced, design, rate, kappa, beta_max, _options(solver_options))
    return dataclasses.replace(result, seconds=time.perf_counter() - start)


def smallest_rate(
    A: Sequence[ArrayLike],
    B: Sequence[ArrayLike],
    *,
    kappa: float = KAPPA,
    beta_max: float | None = None,
    basis: Sequence[ArrayLike] | None = None,
    rate_atol: float = RATE_ATOL,
    solver_options: Mapping[str, Any] | None = None,
) -> PeriodicLMI:
    """The certified design at the smallest rate per step that ``kappa`` allows.

    Bisection on ``r`` in ``(0, 1]`` with the eliminated SDP in ``W`` alone (module
    docstring; a solution whose numpy check fails counts as infeasible), then the full
    SDP of :func:`periodic_lmi` at the feasible end (raised by ``rate_atol (2^j - 1)``,
    ``j < MAX_RATE_RAISES``, while the edge itself fails). The returned rate is within
    ``rate_atol`` of the least feasible one, up to those raises.

    Args:
        A: ``A_d`` ``(n_{d+1}, n_d)``, ``N`` phases.
        B: ``B_d`` ``(n_{d+1}, m_d)``.
        kappa: Cap of ``I <= W_d <= kappa I`` (``>= 1``).
        beta_max: Bound on every ``|u_i|`` in the region, or ``None`` (minimise kappa).
        basis: Optional orthonormal ``V_d`` ``(n_d, r_d)`` of the subspace to stabilise.
        rate_atol: Bisection tolerance on the rate per step.
        solver_options: Clarabel options (default the engine's).

    Returns:
        The checked :class:`PeriodicLMI`; ``solves`` counts every SDP.

    Raises:
        BMIInfeasible: No certificate at rate 1 with this ``kappa`` (the system is not
            stabilizable within the cap), or none near the bisection's end.
        SynthesisError: Bad input, or a solution that fails the numpy recheck.
    """
    start = time.perf_counter()
    if not (0.0 < rate_atol < 1.0):
        raise SynthesisError(f"periodic LMI: rate_atol must be in (0, 1), got {rate_atol}")
    system, reduced = _prepare(A, B, kappa, beta_max, basis)
    Ar, Br, _ = reduced
    options = _options(solver_options)
    rp = _rate_problem(Ar, Br, kappa)
    solves = 1
    if not _rate_feasible(rp, 1.0, options):
        raise BMIInfeasible(
            f"periodic LMI: no certificate at rate 1 with kappa = {kappa:g}: the system is not "
            "stabilizable within this transient cap"
        )
    lo, hi = 0.0, 1.0
    while hi - lo > rate_atol:
        mid = 0.5 * (lo + hi)
        solves += 1
        if _rate_feasible(rp, mid, options):
            hi = mid
        else:
            lo = mid
    design = _design_problem(Ar, Br, kappa, beta_max is not None)
    failure = ""
    for j in range(MAX_RATE_RAISES):
        rate = min(1.0, hi + (rate_atol * (2**j - 1)))
        solves += 1
        try:
            result = _certify(system, reduced, design, rate, kappa, beta_max, options)
        except SynthesisError as exc:
            failure = str(exc)
            continue
        return dataclasses.replace(result, solves=solves, seconds=time.perf_counter() - start)
    raise BMIInfeasible(
        f"periodic LMI: the eliminated SDP is feasible at rate {hi:.6g} but the full one "
        f"failed up to rate {rate:.6g}: {failure}"
    )


# --------------------------------------------------------------------------- impulses


@dataclass(frozen=True)
class ImpulseBounds:
    """What a certificate guarantees against impulses (pushes) entering at each phase.

    An impulse ``w_d`` ``(p_d,)`` during step ``d`` moves the next state by ``E_d w_d``:
    ``x_{d+1} = A_cl,d x_d + E_d w_d``. In the norm of the certificate,
    ``nu_d(x) = (x^T W_d^-1 x)^(1/2)``, one step gives
    ``nu_{d+1}(x_{d+1}) <= r nu_d(x_d) + e_d |w_d|`` with ``e_d = ||L_{d+1}^-1 E_d||_2``
    (``W_d = L_d L_d^T``), from which every bound below follows.

    Attributes:
        single: Per phase ``d``, the largest ``|w|`` of one impulse in step ``d`` from the
            orbit whose jump ``E_d w`` lands in the region ``E_{d+1}``: the state then
            converges at the rate with ``|u_i| <= beta_max``. ``sqrt(level) / e_d``
            (``None`` without ``beta_max``, ``inf`` for ``e_d = 0``).
        persistent: The largest ``sup_k |w_k|`` of impulses at every step under which a
            state in the region never leaves it: ``e_d |w| <= (1 - r) sqrt(level)``
            keeps ``nu <= sqrt(level)`` (``None`` without ``beta_max``).
        iss_gain: From ``x = 0`` (and asymptotically from any state),
            ``|x_k| <= iss_gain sup_j |w_j|``: ``max_d sqrt(lambda_max(W_d)) S_d`` with
            ``S_d = sum_{j<N} r^j e_{d-1-j} / (1 - r^N)``, the periodic sum of the
            one-step bound (``inf`` for ``r = 1``).
    """

    single: tuple[float, ...] | None
    persistent: float | None
    iss_gain: float


def impulse_bounds(
    A: Sequence[ArrayLike], result: PeriodicLMI, E: Sequence[ArrayLike]
) -> ImpulseBounds:
    """Impulse tolerances and the ISS gain that ``result``'s certificate implies.

    Args:
        A: The ``A_d`` the result was designed for (full coordinates; for the shapes).
        result: A checked :class:`PeriodicLMI`.
        E: Impulse maps ``E_d`` ``(n_{d+1}, p_d)``, full coordinates (with a basis only
            the stabilised part ``V_{d+1}^T E_d`` matters: the neutral directions are
            not held). ``p_d = 0`` or zeros: no impulse in step ``d``.

    Returns:
        The :class:`ImpulseBounds` (norms in the stabilised coordinates).
    """
    As = _as_phases("A", A)
    N = len(As)
    Es = _as_phases("E", E, N)
    if len(result.W) != N:
        raise SynthesisError(f"impulse bounds: the result has {len(result.W)} phases, A has {N}")
    e = []
    for d in range(N):
        nxt = (d + 1) % N
        if Es[d].shape[0] != As[d].shape[0]:
            raise SynthesisError(
                f"impulse bounds: E[{d}] has {Es[d].shape[0]} rows, A[{d}] has {As[d].shape[0]}"
            )
        Ed = Es[d] if result.basis is None else result.basis[nxt].T @ Es[d]
        L = np.linalg.cholesky(result.W[nxt])
        whitened = scipy.linalg.solve_triangular(L, Ed, lower=True)
        e.append(float(np.linalg.norm(whitened, 2)) if whitened.size else 0.0)
    r = result.rate
    if r < 1.0:
        sums = [sum(r**j * e[(d - 1 - j) % N] for j in range(N)) / (1.0 - r**N) for d in range(N)]
        iss = max(math.sqrt(float(np.linalg.eigvalsh(result.W[d])[-1])) * sums[d] for d in range(N))
    else:
        iss = math.inf if max(e) > 0.0 else 0.0
    if result.beta_max is None:
        return ImpulseBounds(single=None, persistent=None, iss_gain=iss)
    root = math.sqrt(result.level)
    single = tuple(root / ed if ed > 0.0 else math.inf for ed in e)
    persistent = (1.0 - r) * root / max(e) if max(e) > 0.0 else math.inf
    return ImpulseBounds(single=single, persistent=persistent, iss_gain=iss)
