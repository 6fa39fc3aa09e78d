r"""Theorem 1's blocks A11(xi), A12, A22(eta) from one tabulation of the orbit.

**What is tabulated once.** The orbit is the same for every output matrix H (hybrid
invariance, Assumption 4) and the observer error is zero on it, so everything except H
and L is evaluated once per orbit (:meth:`OrbitLinearization.prepare`), at the stage
times of a Gauss-Legendre grid (:mod:`synth.analysis.collocation`) along the nominal orbit
(integrated once by CVODES at ``NOMINAL_TOL``). With ``y = q - q*(tau)`` (the outputs for
``H = I``), ``Y = dy/dx``, ``Yd = dy'/dx`` ``(n_q, n_x)``, ``G = dy''/du = N M^-1 B``
``(n_q, n_u)`` and

    W = d/dx [ y''(x, u*) + k1 y' + k0 y ]      (n_q, n_x), u* frozen,

the feedback of eq. (7), ``u = -(H G)^-1 H (y''_0 + k1 y' + k0 y)``, has on the orbit
(where ``y = y' = 0`` and ``y''(x*, u*) = 0`` for every H) the exact Jacobian

    du/dx = K(H) = -(H G)^-1 H W,      J11 = F_x + F_u K,      J12 = -F_u K,
    J22 = F_x - L C,                   F_x, F_u = d(f + g u)/d(x, u) at u = u*,

``C = dh/dx`` the measurement Jacobian. ``Pi_v`` and ``D_v`` do not depend on (H, L).

**Why output coordinates for Phi11.** ``J11`` is stiff and far from normal: the output
dynamics ``z'' + k1 z' + k0 z = 0`` (double pole near -292 rad/s, ``k0 ~ 8.5e4``) ride
on a slowly turning subspace. Gauss collocation of ``Phi11' = J11 Phi11`` in the original
coordinates needs ~1000 steps per domain for 1e-8 (measured on fivelink). In the
coordinates ``w = T x``, ``T = [O; Q]``, ``O = [H Y; H Yd]`` (the output variations
``(dz, dz')``) and ``Q`` the unactuated coordinates and their rates, the linearized
closed loop is exactly block lower triangular,

    w1' = A_out w1,                   A_out = [[0, I], [-k0 I, -k1 I]]   (constant),
    w2' = C21 w1 + C22 w2,            [C21, C22] = Q J11 T^-1,

because ``d/dt (O dx) = A_out O dx`` holds identically. So ``w1`` is propagated by the
exact ``exp(A_out t)``, and only the non-stiff zero-dynamics block ``w2``
``(2 (n_q - n_u))`` is collocated, driven by the exact fast solution; the steps are graded
towards each domain start, where that drive decays. ``Phi11 = T(T)^-1 Phi_w T(0)``.
``Phi22`` (observer error, not stiff for the gains used) and the coupling ``Phi12`` are
collocated directly (block-triangular stage equations in ``(w, e)``).

Per domain ``v`` (post-impact section, later domains on the left, as in
:mod:`synth.analysis.reference`): ``M_v = D_v Pi_v Phi11_v(T_v)``, ``P = prod M_v``, ``A11`` is
``P`` in the chart of :class:`synth.cycle.Section`; ``A22 = prod D_v Phi22_v``;
``A = prod diag(D_v, D_v) diag(Pi_v, I) Phi_a,v`` ``(2 n_x, 2 n_x)``. ``A11`` never
touches the observer tables, ``A22`` never the controller's.

**Derivatives.** :meth:`OrbitLinearization.state_factors` also returns ``dPhi11/dH`` of
the computed ``Phi11`` in rank-structured form ``sum_r alpha_r[:, a] beta_r[b, :]``
(exact derivative of the discrete scheme; :mod:`synth.analysis.sensitivity` assembles eqs.
35-36 from it), likewise ``dPhi22/dL``.

**Accuracy.** Every table has a coarse twin on every other edge (order 6 each): the
difference of one fine pair of steps and its coarse step, carried to the whole product
by the factors before and after it, estimates that pair's share of the error
(:meth:`OrbitLinearization.local_errors`; for ``P(xi)``, ``A22(L)`` and the augmented
``A``). :meth:`OrbitLinearization.prepare` splits the pairs whose share is too large
(:func:`synth.analysis.collocation.refine_pairs`) until the shares sum to ``tol``; the mesh ends
up dense near each domain start (the decaying fast drive) and before the impacts.
The estimate is conservative: on biped3d against CVODES at 1e-12 (bench/poincare.py,
observer bandwidth 20 rad/s) ``tol`` 1e-6 gives 156 + 110 steps and ``A`` to 2.6e-7,
1e-10 920 + 540 steps and 1.3e-10. The nominal orbit enters through ``NOMINAL_TOL``
and its invariance error (~1e-9 relative for biped3d).

**Kernels.** The methods default to batched kernels: the charts ``Q_k`` from QR factors
(another basis of the same kernels) so that ``T^-1`` needs only ``2 n_u`` inverses, one
LU of the slow stage matrix for all its right-hand sides (coupling included), the
observer's stage equations and the adjoint weights of its derivative on ``s n_q``
unknowns (:func:`synth.analysis.collocation.second_order_propagators`,
:func:`~synth.analysis.collocation.second_order_adjoint_weights`, one reduced matrix),
pairwise products, and BLAS pinned to one thread (:func:`one_blas_thread`). The full
``A`` (:meth:`OrbitLinearization.augmented_jacobian`) runs all of one domain's steps in
one call of a compiled C kernel (:mod:`synth.analysis.compiled`: the same formulas fused
per step) where the observer's ``J22`` is of second-order form, and so do the observer's
stage solve and adjoint weights (:meth:`~OrbitLinearization.error_factors`,
:meth:`~OrbitLinearization.error_derivative`); else the numpy kernels;
the sensitivities fold the outer factors into all pieces with one product each and fit
the parameters by Cholesky normal equations where well conditioned. ``reference=True``
(on :meth:`OrbitLinearization.augmented_jacobian`, ``state_jacobian``,
``error_jacobian``, ``state_factors``, ``error_factors``, ``local_errors`` and the two
sensitivities of :mod:`synth.analysis.sensitivity`) runs the previous kernel (SVD charts,
full ``n_x`` inverses and stage matrices, sequential products, per-piece folding, SVD
least squares): the same discrete scheme, equal to round-off
(tests/test_linearization.py), kept as bench/poincare.py's reference.

Units: rad, rad/s, s, N m.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from threadpoolctl import ThreadpoolController

from synth.analysis import collocation, compiled
from synth.analysis.jacobians import AugmentedJacobian, ErrorJacobian, StateJacobian
from synth.analysis.orbit_terms import closed_loop_field
from synth.analysis.output_coordinates import fast_exponentials, fast_response, slow_rows
from synth.analysis.tables import (
    NOMINAL_TOL,
    DomainTable,
    domain_common,
    domain_table,
    nominal_solution,
)
from synth.control.observer import ObserverGains
from synth.cycle import Section, domain_cycle
from synth.errors import IntegrationFailed, InvalidInput

__all__ = [
    "COLLOCATION_TOL",
    "INITIAL_STEPS",
    "GRADING_RATIO",
    "MAX_STEPS",
    "CHART_MAX_COND",
    "DomainState",
    "DomainError",
    "OrbitLinearization",
    "domain_product",
    "one_blas_thread",
]

Array = np.ndarray
_F = TypeVar("_F", bound=Callable[..., Any])
_blas: list[ThreadpoolController] = []


def one_blas_thread(fn: _F) -> _F:
    """Run ``fn`` with BLAS limited to one thread (scoped: restored on return).

    The kernels here multiply and factor stacks of matrices of order 6 to 54, where
    BLAS threads cost more than they give (on 2 cores the full A took 1.7x longer).
    The controller is built once (``threadpool_limits`` would rescan the libraries on
    every call).
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if not _blas:
            _blas.append(ThreadpoolController())
        with _blas[0].limit(limits=1, user_api="blas"):
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


#: Default bound on the Richardson estimate of the collocation error (relative, max norm).
COLLOCATION_TOL = 1e-10
#: Gauss steps per domain of the first mesh of ``prepare`` (then refined where needed).
INITIAL_STEPS = 16
#: Default grading: the first step is this many times shorter than the last ones.
GRADING_RATIO = 30.0
#: Most Gauss steps per domain (on average) ``prepare`` refines to before giving up.
MAX_STEPS = 1024
#: Output coordinates ``T = [O; Q]`` worse conditioned than this are refused (the chosen
#: H makes the outputs nearly dependent on the unactuated coordinates).
CHART_MAX_COND = 1e10


@dataclass(frozen=True, eq=False)
class DomainState:
    """``Phi11`` of one domain at one H, with what its derivatives and A12 reuse.

    Attributes:
        Phi: ``Phi11(T)`` ``(n_x, n_x)``.
        J: ``J11`` ``(N, s, n_x, n_x)``. K: ``du/dx`` ``(N, s, n_u, n_x)``.
        R: Step propagators in x ``(N, n_x, n_x)``.
        slow: :class:`synth.analysis.collocation.Propagators` of the slow blocks ``C22``.
        extra: Intermediate arrays (charts, ``w``-propagators) for derivatives and A12.
    """

    Phi: Array
    J: Array
    K: Array
    R: Array
    slow: collocation.Propagators | None
    extra: dict[str, Array]


@dataclass(frozen=True, eq=False)
class DomainError:
    """``Phi22`` of one domain at one L: ``Phi`` ``(n_x, n_x)``, its propagators, ``J22``."""

    Phi: Array
    prop: collocation.Propagators
    J: Array


def _augmented_outer(tab: DomainTable) -> Array:
    """``diag(D, D) diag(Pi, I)`` ``(2 n_x, 2 n_x)`` of a domain (eq. 30)."""
    n = tab.D.shape[0]
    out = np.zeros((2 * n, 2 * n))
    out[:n, :n] = tab.D @ tab.Pi
    out[n:, n:] = tab.D
    return out


def _block_steps(R11: Array, R12: Array, R22: Array) -> Array:
    """Steps ``[[R11, R12], [0, R22]]`` ``(N, a + b, a + b)``."""
    N, a, b = R12.shape
    out = np.zeros((N, a + b, a + b))
    out[:, :a, :a], out[:, :a, a:], out[:, a:, a:] = R11, R12, R22
    return out


def domain_product(factors: list[Array], size: int | None = None) -> Array:
    """``M_N ... M_1`` of the per-domain factors (later domains on the left).

    The identity of ``size`` for no factors.
    """
    out = np.eye(factors[0].shape[0] if size is None else size)
    for M in factors:
        out = M @ out
    return out


@dataclass(eq=False)
class OrbitLinearization:
    """Tabulated orbit of a (controller, fixed point): ``A11(xi)``, ``A22(L)``, ``A``.

    Build with :meth:`prepare`. ``xi`` arguments map each domain to ``vec(H_v)`` ``(n_u
    n_q,)`` (column-major, as ``controller.xi``; default the controller's); ``gains``
    arguments are :class:`synth.control.observer.ObserverGains` (``L_v = L0_v / eps_v``).

    Attributes:
        model: The ``GeneratedModel``. controller: The reference controller (or None).
        domains: The cycle. tables: One :class:`DomainTable` per domain.
        coarse: The same on half the steps (Richardson estimates).
        section: Chart of the post-impact surface at ``x0``. x0: The fixed point.
        step_times: ``T_v`` of each domain, s.
        measurement: Measurement model of the C tables (or None).
        collocation_error: Richardson estimates at the reference parameters.
    """

    model: Any
    controller: Any
    domains: tuple[str, ...]
    tables: tuple[DomainTable, ...]
    coarse: tuple[DomainTable, ...]
    section: Section
    x0: Array
    step_times: tuple[float, ...]
    measurement: Any = None
    collocation_error: dict[str, float] = field(default_factory=dict)
    _fast: dict[int, tuple[Array, Array, Array]] = field(default_factory=dict, repr=False)
    _compiled: dict[int, tuple[Array, ...] | None] = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------ construction
    @classmethod
    def prepare(
        cls,
        model: Any,
        controller: Any,
        domain: str,
        x0: Array,
        step_times: Any,
        measurement: Any = None,
        gains: ObserverGains | None = None,
        steps: int | None = None,
        grading: float = GRADING_RATIO,
        tol: float = COLLOCATION_TOL,
        nominal_tol: float = NOMINAL_TOL,
    ) -> OrbitLinearization:
        """Tabulate the orbit from its fixed point ``x0`` and step times.

        Args:
            model: A ``GeneratedModel``.
            controller: Its ``VirtualConstraintController`` (reference xi for the nominal
                orbit and u*), or ``None`` for a passive model.
            domain: First domain of the cycle.
            x0: Post-impact fixed point of ``domain`` ``(n_x,)``.
            step_times: ``T_v`` of each domain of the cycle, s (e.g. ``(orbit.step_time,)
                * 2``); each domain starts at ``Delta`` of the previous end state.
            measurement: Measurement model for the observer tables (``C``), or ``None``.
            gains: Reference observer gains for the step selection.
            steps: Gauss steps per domain on the graded mesh, no refinement; default:
                from ``INITIAL_STEPS``, pairs refined until the error shares sum to ``tol``.
            grading: First step this many times shorter than the last ones
                (:func:`synth.analysis.collocation.graded_edges`; 1 for a passive model).
            tol: Bound on the estimated collocation error (relative to max |X|, for X =
                P, A22 and A at the reference xi and gain) of the step selection.
            nominal_tol: ``reltol = abstol`` of CVODES on the nominal orbit.

        Raises:
            IntegrationFailed: The nominal integration failed, or ``MAX_STEPS`` steps do
                not reach ``tol``.
        """
        cycle = tuple(domain_cycle(model, domain))
        if len(step_times) != len(cycle):
            raise InvalidInput(f"{model.name}: need {len(cycle)} step times for {cycle}")
        x0 = np.asarray(x0, dtype=float)
        section = Section.at(model, domain, x0)
        fields = {d: closed_loop_field(model, controller, d) for d in cycle}
        times = tuple(float(T) for T in step_times)
        # the drive of the slow block decays like exp(-k1 t / 2) from each domain start
        rate = 0.0 if controller is None else controller.gains[1] / 2 / (collocation.ORDER + 1)

        def build(meshes: dict[str, Array]) -> tuple[tuple[DomainTable, ...], ...]:
            fine, coarse = [], []
            x_start = x0
            for d, T in zip(cycle, step_times, strict=True):
                edges = meshes[d]
                tf, tc = collocation.stage_times(edges), collocation.stage_times(edges[::2])
                grid = np.concatenate([tf.ravel(), tc.ravel(), edges[1:]])
                order = np.argsort(grid, kind="stable")
                try:
                    xs = np.empty((grid.size, model.n_x))
                    xs[order] = nominal_solution(fields[d], x_start, grid[order], nominal_tol)
                except RuntimeError as exc:
                    raise IntegrationFailed(model.name, d, T, f"nominal orbit: {exc}") from None
                nf, nc = tf.size, tc.size
                x_edges = np.vstack([x_start, xs[nf + nc :]])
                common = domain_common(model, controller, measurement, d, float(T), x_edges)
                fine.append(
                    domain_table(model, controller, measurement, d, edges, xs[:nf], common, 1)
                )
                coarse.append(
                    domain_table(
                        model, controller, measurement, d, edges[::2], xs[nf : nf + nc], common, 2
                    )
                )
                x_start = model.impact(d, x_edges[-1])[0]
            return tuple(fine), tuple(coarse)

        n0 = INITIAL_STEPS if steps is None else 2 * ((int(steps) + 1) // 2)
        meshes = {
            d: collocation.graded_edges(float(T), n0, rate, grading)
            for d, T in zip(cycle, step_times, strict=True)
        }
        while True:
            fine, coarse = build(meshes)
            lin = cls(model, controller, cycle, fine, coarse, section, x0, times, measurement)
            lin.collocation_error = lin.estimate_errors(None, gains)
            if steps is not None:
                return lin
            local = lin.local_errors(None, gains)
            if sum(float(np.sum(e)) for e in local.values()) <= tol:
                return lin
            for d in cycle:
                meshes[d] = collocation.refine_pairs(meshes[d], local[d], tol / len(cycle))
            total = sum(m.size - 1 for m in meshes.values())
            if total > MAX_STEPS * len(cycle):
                worst = sum(float(np.sum(e)) for e in local.values())
                raise IntegrationFailed(
                    model.name,
                    domain,
                    float(sum(step_times)),
                    f"collocation error {worst:.1e} > {tol:.0e} with {total} steps",
                )

    @property
    def steps(self) -> int:
        """Gauss steps of the first domain (the others may differ: ``tables[i].steps``)."""
        return self.tables[0].steps

    def H(self, xi: Mapping[str, Array] | None, domain: str) -> Array | None:
        """``H_v`` ``(n_u, n_q)`` from ``xi`` (default the controller's); None if passive."""
        if self.controller is None:
            return None
        source = self.controller.xi if xi is None else xi
        return np.asarray(source[domain], dtype=float).reshape(
            self.model.n_u, self.model.n_q, order="F"
        )

    # ------------------------------------------------------------ Phi11
    def state_factors(
        self,
        table: DomainTable,
        H: Array | None,
        charts: Array | None = None,
        reference: bool = False,
    ) -> DomainState:
        """``Phi11(T)`` of one domain by the output-coordinate scheme (module docstring).

        ``reference``: the previous kernel (module docstring, *Kernels*); both give the
        same ``Phi`` to round-off, with their own intermediate arrays in ``extra``.
        """
        if reference:
            return self._state_factors_reference(table, H, charts)
        return self._state_kernel(table, H, charts)

    def _state_factors_reference(
        self, table: DomainTable, H: Array | None, charts: Array | None = None
    ) -> DomainState:
        """Reference kernel of :meth:`state_factors`: SVD charts, 18 x 18 inverses.

        ``charts``: the slow rows ``Q_k`` ``(N, n_x - 2 n_u, n_x)`` to use instead of those
        of ``H`` (``DomainState.extra["Q"]`` of another call): the computed ``Phi11`` is
        then a smooth function of H alone, as its derivatives assume.
        """
        model = self.model
        n, m = model.n_x, model.n_u
        if H is None:  # passive: no outputs, plain collocation of F_x
            prop = collocation.propagators(table.F_x, table.edges)
            Phi, prefix = collocation.transition(prop.R)
            K = np.zeros((*table.F_x.shape[:2], 0, n))
            return DomainState(Phi, table.F_x, K, prop.R, prop, {"prefix": prefix})
        HG = H @ table.G
        E = np.linalg.inv(HG)  # (H G)^-1
        K = -E @ (H @ table.W)
        J = table.F_x + table.F_u @ K
        f2, N, s = 2 * m, table.steps, collocation.GAUSS_STAGES
        Oy = np.concatenate([H @ table.Y, H @ table.Yd], axis=-2)  # (N, s, 2m, n)
        O_edges = np.concatenate([H @ table.Y_edges, H @ table.Yd_edges], axis=-2)
        Q, cond = slow_rows(Oy[:, s // 2], charts)  # one chart per step: (N, n - 2m, n)
        T_st = np.concatenate([Oy, np.broadcast_to(Q[:, None], (N, s, *Q.shape[1:]))], axis=-2)
        T_left = np.concatenate([O_edges[:-1], Q], axis=-2)
        T_right = np.concatenate([O_edges[1:], Q], axis=-2)
        if not np.all(cond < CHART_MAX_COND):
            raise InvalidInput(
                f"{model.name}: domain {table.domain}: outputs H (q - q*) nearly singular "
                f"on the orbit (cond [O; Q] = {np.max(cond):.1e})"
            )
        T_inv = np.linalg.inv(T_st)
        C = Q[:, None] @ J @ T_inv  # the w2 rows of the w-system: [C21, C22]
        C21, C22 = C[..., :f2], C[..., f2:]
        fast_step, fast_stage, _ = self._fast_terms(table)
        slow = collocation.propagators(C22, table.edges)
        R21, Z21 = collocation.driven_propagators(slow, C22, C21 @ fast_stage)
        R_w = np.zeros((N, n, n))
        R_w[:, :f2, :f2] = fast_step
        R_w[:, f2:, :f2] = R21
        R_w[:, f2:, f2:] = slow.R
        T_right_inv = np.linalg.inv(T_right)
        R = T_right_inv @ R_w @ T_left  # the step propagators in x
        Phi, prefix = collocation.transition(R)
        extra = {
            "E": E,
            "V": table.W + table.G @ K,
            "Q": Q,
            "T_st": T_st,
            "T_inv": T_inv,
            "T_left": T_left,
            "T_right_inv": T_right_inv,
            "C": C,
            "fast_stage": fast_stage,
            "Z21": Z21,
            "R_w": R_w,
            "prefix": prefix,
        }
        return DomainState(Phi, J, K, R, slow, extra)

    def _chart_basis(self, table: DomainTable, O_mid: Array, charts: Array | None) -> Array:
        """Orthonormal ``V_k = [V1, Q_k^T]`` ``(N, n_x, n_x)`` of each step's chart.

        Without ``charts``: from the QR factors of ``O^T`` at the step's middle stage, so
        ``Q_k`` spans ``ker O`` as :func:`slow_rows`' (another basis of the same kernel:
        ``Phi11`` does not depend on it, up to round-off) and ``V1`` spans ``O^T``. With
        ``charts``: ``V1`` completes the given rows. Then ``T V = [[O V1, O Q^T], [0, I]]``
        for every ``O`` of the step, so ``T^-1`` needs only the ``2 n_u`` inverse of ``O V1``.
        """
        if charts is None:
            V, _ = np.linalg.qr(np.swapaxes(O_mid, -1, -2), mode="complete")
            return V
        Q = np.asarray(charts, dtype=float)
        W, _ = np.linalg.qr(np.swapaxes(Q, -1, -2), mode="complete")
        ns = Q.shape[-2]
        cond = np.linalg.cond(np.concatenate([O_mid, Q], axis=-2))
        self._check_chart(table, cond)
        return np.concatenate([W[..., ns:], np.swapaxes(Q, -1, -2)], axis=-1)

    def _check_chart(self, table: DomainTable, cond: Array) -> None:
        if not np.all(cond < CHART_MAX_COND):
            raise InvalidInput(
                f"{self.model.name}: domain {table.domain}: outputs H (q - q*) nearly singular "
                f"on the orbit (cond [O; Q] = {np.max(cond):.1e})"
            )

    def _state_kernel(
        self,
        table: DomainTable,
        H: Array | None,
        charts: Array | None = None,
        Z22: Array | None = None,
    ) -> DomainState:
        """:meth:`state_factors`, batched: the same scheme with fewer and cheaper solves.

        ``T^-1`` from the ``2 n_u`` blocks ``X = O V1`` (:meth:`_chart_basis`), one LU of
        the slow stage matrix for all right-hand sides (its own, the fast drive ``C21 w1``
        and, given the observer's stage values ``Z22`` ``(N, s, n_x, n_x)``, the drive
        ``J12 Z22`` of the coupling), ``R = T_r^-1 R_w T_l`` from the block rows of
        ``R_w``, a pairwise product for ``Phi``. With ``Z22``, ``extra["R12"]`` ``(N, n_x,
        n_x)`` are the coupling steps of :meth:`_coupling`.
        """
        model = self.model
        n, m = model.n_x, model.n_u
        if H is None:  # passive: no outputs, plain collocation of F_x
            prop = collocation.propagators(table.F_x, table.edges)
            K = np.zeros((*table.F_x.shape[:2], 0, n))
            return DomainState(collocation.product(prop.R), table.F_x, K, prop.R, prop, {})
        HG = H @ table.G
        E = np.linalg.inv(HG)  # (H G)^-1
        K = -E @ (H @ table.W)
        J = table.F_x + table.F_u @ K
        f2, N, s = 2 * m, table.steps, collocation.GAUSS_STAGES
        ns = n - f2
        Oy = np.concatenate([H @ table.Y, H @ table.Yd], axis=-2)  # (N, s, 2m, n)
        O_edges = np.concatenate([H @ table.Y_edges, H @ table.Yd_edges], axis=-2)
        V = self._chart_basis(table, Oy[:, s // 2], charts)
        V1, V2 = V[..., :f2], V[..., f2:]
        Q = np.ascontiguousarray(np.swapaxes(V2, -1, -2))
        X = Oy @ V1[:, None]  # (N, s, 2m, 2m)
        Oq = Oy @ V2[:, None]  # (N, s, 2m, ns)
        O_l, O_r = O_edges[:-1], O_edges[1:]
        # one batch of 2m x 2m inverses: the stages' and the right edges' X = O V1
        inverses = np.linalg.inv(np.concatenate([X, (O_r @ V1)[:, None]], axis=1))
        X_inv, Xr_inv = inverses[:, :s], inverses[:, s]
        if charts is None:  # cond [O; Q] = cond O <= max(|X|_F, 1) max(|X^-1|_F, 1)
            bound = np.maximum(np.linalg.norm(X[:, s // 2], axis=(-2, -1)), 1.0) * np.maximum(
                np.linalg.norm(X_inv[:, s // 2], axis=(-2, -1)), 1.0
            )
            if not np.all(bound < CHART_MAX_COND):
                sv = np.linalg.svd(X[:, s // 2], compute_uv=False)
                self._check_chart(table, np.maximum(sv[:, 0], 1.0) / np.minimum(sv[:, -1], 1.0))
        P = (Q[:, None] @ J) @ V[:, None]  # Q J V (N, s, ns, n)
        C21 = P[..., :f2] @ X_inv
        C22 = P[..., f2:] - C21 @ Oq
        fast_step, fast_stage, weights = self._fast_terms(table)
        h = np.diff(table.edges)
        S = collocation.stage_matrix(C22, h)
        F21 = C21 @ fast_stage  # (N, s, ns, 2m)
        parts = [np.broadcast_to(np.tile(np.eye(ns), (s, 1)), (N, s * ns, ns))]
        parts.append(collocation.stage_rhs(h, F21))
        drive = None if Z22 is None else -(table.F_u @ (K @ Z22))  # J12 Z22 = -F_u K Z22
        if drive is not None:
            c = drive.shape[-1]
            fast_drive = Oy @ drive  # O J12 Z22 (N, s, 2m, c)
            w1 = weights @ fast_drive.reshape(N, s * 2, m * c)  # rows (pos, vel) x m
            w1 = w1.reshape(N, 1 + s, f2, c)
            F12 = C21 @ w1[:, 1:] + Q[:, None] @ drive
            parts.append(collocation.stage_rhs(h, F12))
        sol = np.linalg.solve(S, np.concatenate(parts, axis=-1)).reshape(N, s, ns, -1)
        Z_slow = sol[..., :ns]
        Z21 = sol[..., ns : ns + f2]
        R_slow = np.eye(ns) + collocation.weighted_sum(h, C22 @ Z_slow)
        R21 = collocation.weighted_sum(h, C22 @ Z21 + F21)
        slow = collocation.Propagators(h=h, R=R_slow, Z=Z_slow, stage_matrix=S)
        # R_w T_l, T_l = [O_l; Q]: rows [fast_step O_l; R21 O_l + R_slow Q]
        top = [fast_step @ O_l]
        bottom = [R21 @ O_l + R_slow @ Q]
        if drive is not None:
            R12_slow = collocation.weighted_sum(h, C22 @ sol[..., ns + f2 :] + F12)
            top.append(w1[:, 0])
            bottom.append(R12_slow)
        Y1 = np.concatenate(top, axis=-1)
        Y2 = np.concatenate(bottom, axis=-1)
        # T_r^-1 Y = V [X_r^-1 (Y1 - O_r V2 Y2); Y2]
        top_x = Xr_inv @ (Y1 - (O_r @ V2) @ Y2)
        RX = V1 @ top_x + V2 @ Y2
        R = np.ascontiguousarray(RX[..., :n])
        extra = {
            "basis": V,
            "E": E,
            "Q": Q,
            "O_edges": O_edges,
            "X_inv": X_inv,
            "Xr_inv": Xr_inv,
            "Oq": Oq,
            "C": np.concatenate([C21, C22], axis=-1),
            "fast_stage": fast_stage,
            "Z21": Z21,
        }
        if drive is not None:
            extra["R12"] = RX[..., n:]
        Phi = collocation.product(R)
        return DomainState(Phi, J, K, R, slow, extra)

    def state_derivative(self, table: DomainTable, st: DomainState) -> tuple[Array, Array]:
        """``dPhi11(T)/dH`` of :meth:`state_factors` (charts held) in rank-structured form.

        Of either kernel (it reads which one from ``st``); see
        :meth:`_state_derivative_reference` for the formulas.
        """
        if "basis" in st.extra:
            return self._state_derivative_kernel(table, st)
        return self._state_derivative_reference(table, st)

    def _state_derivative_kernel(self, table: DomainTable, st: DomainState) -> tuple[Array, Array]:
        """:meth:`_state_derivative_reference` from the arrays of :meth:`_state_kernel`.

        With the chart basis ``V = [V1, V2]`` (:meth:`_chart_basis`): ``T^-1 = [V1 X^-1,
        V2 - V1 X^-1 O V2]`` at the stages and the right edges, the output columns of
        ``T_l^-1`` are ``V1 (O_l V1)^-1`` (``2 n_u`` inverses), the rows ``(W + G K, Y,
        Yd) T^-1`` come from one stacked product, and ``Zw T_l Phi_k`` from the blocks of
        ``Zw = [[exp(A_out c h), 0], [Z21, Z_slow]]``.
        """
        x = st.extra
        f2, nq = 2 * self.model.n_u, self.model.n_q
        V = x["basis"]
        V1, V2 = V[..., :f2], V[..., f2:]
        O_l, O_r = x["O_edges"][:-1], x["O_edges"][1:]
        A_r = V1 @ x["Xr_inv"]
        T_r_slow = V2 - A_r @ (O_r @ V2)
        T_l_fast = V1 @ np.linalg.inv(O_l @ V1)
        B = np.concatenate([table.W + table.G @ st.K, table.Y, table.Yd], axis=-2)
        B1 = (B @ V1[:, None]) @ x["X_inv"]
        BT = np.concatenate([B1, B @ V2[:, None] - B1 @ x["Oq"]], axis=-1)
        prefix = collocation.transition(st.R)[1]
        TP = np.concatenate([O_l, x["Q"]], axis=-2) @ prefix
        assert st.slow is not None  # controlled loops always have a slow block
        Rt = np.empty_like(st.J)
        Rt[..., :f2, :] = x["fast_stage"] @ TP[:, None, :f2]
        Rt[..., f2:, :] = x["Z21"] @ TP[:, None, :f2] + st.slow.Z @ TP[:, None, f2:]
        b_parts = (BT[..., :nq, :], BT[..., nq : 2 * nq, :], BT[..., 2 * nq :, :])
        return self._derivative_pieces(table, st, prefix, A_r, T_r_slow, T_l_fast, b_parts, Rt)

    def _state_derivative_reference(
        self, table: DomainTable, st: DomainState
    ) -> tuple[Array, Array]:
        """``dPhi11(T)/dH`` of the reference :meth:`state_factors`.

        Returns ``(alpha, beta)``, ``(c, n_x, n_u)`` and ``(c, n_q, n_x)``, with
        ``dPhi11/dH[a, b] = sum_c alpha[c][:, a] beta[c][b, :]``: per step ``k``, with
        ``R_k = T_r^-1 R_w T_l`` (``T = [O; Q_k]`` at the step's right and left edges),
        ``dR_k = -T_r^-1 dT_r R_k + T_r^-1 dR_w T_l + R_k T_l^-1 dT_l``, ``dT = [dO; 0]``,
        ``dO = [dH Y; dH Yd]``; the slow rows of ``dR_w = sum_j Lam_j dC_j Zw_j``
        (:mod:`synth.analysis.collocation`) with ``dC = Q dJ T^-1 - C21 dO T^-1`` and ``dJ = F_u dK
        = -F_u (H G)^-1 dH (W + G K)``; and ``dPhi = sum_k P_k dR_k Phi_k``.
        """
        x = st.extra
        f2 = 2 * self.model.n_u
        prefix = x["prefix"]
        T_r_inv = x["T_right_inv"]
        T_l_inv = np.linalg.inv(x["T_left"])
        assert st.slow is not None  # controlled loops always have a slow block
        Zw = np.zeros_like(st.J)
        Zw[..., :f2, :f2] = x["fast_stage"]
        Zw[..., f2:, :f2] = x["Z21"]
        Zw[..., f2:, f2:] = st.slow.Z
        Rt = Zw @ (x["T_left"] @ prefix)[:, None]  # (N, s, n, n)
        T_inv = x["T_inv"]
        b_parts = (x["V"] @ T_inv, table.Y @ T_inv, table.Yd @ T_inv)
        return self._derivative_pieces(
            table, st, prefix, T_r_inv[..., :f2], T_r_inv[..., f2:], T_l_inv[..., :f2], b_parts, Rt
        )

    def _derivative_pieces(
        self,
        table: DomainTable,
        st: DomainState,
        prefix: Array,
        T_r_fast: Array,
        T_r_slow: Array,
        T_l_fast: Array,
        b_parts: tuple[Array, Array, Array],
        Rt: Array,
    ) -> tuple[Array, Array]:
        """The pieces ``(alpha, beta)`` of :meth:`_state_derivative_reference`.

        ``T_r_fast``, ``T_r_slow`` ``(N, n_x, 2 n_u | n_x - 2 n_u)``: the columns of
        ``T_r^-1``; ``T_l_fast`` the output columns of ``T_l^-1``; ``b_parts`` ``(W + G K,
        Y, Yd) T^-1`` at the stages; ``Rt`` ``Zw T_l Phi_k`` ``(N, s, n_x, n_x)``.
        """
        x = st.extra
        m = self.model.n_u
        R = st.R
        suffix = collocation.suffix_products(R)
        after = suffix[:, None]  # (N, 1, n, n)
        Y_l, Yd_l = table.Y_edges[:-1], table.Yd_edges[:-1]
        Y_r, Yd_r = table.Y_edges[1:], table.Yd_edges[1:]
        Phi_next = R @ prefix
        left_R = suffix @ R  # P_k R_k
        alphas = [
            -suffix @ T_r_fast[..., :m],
            -suffix @ T_r_fast[..., m:],
            left_R @ T_l_fast[..., :m],
            left_R @ T_l_fast[..., m:],
        ]
        betas = [Y_r @ Phi_next, Yd_r @ Phi_next, Y_l @ prefix, Yd_l @ prefix]
        assert st.slow is not None  # controlled loops always have a slow block
        f2 = 2 * m
        Lam = st.slow.adjoint_weights(x["C"][..., f2:])  # (N, s, ns, ns)
        Lj = (after @ T_r_slow[:, None]) @ Lam  # (N, s, n, ns)
        C21 = x["C"][..., :f2]
        QFuE = x["Q"][:, None] @ table.F_u @ x["E"]
        for a_part, b_part in zip((QFuE, C21[..., :m], C21[..., m:]), b_parts, strict=True):
            alphas.append(-(Lj @ a_part))
            betas.append(b_part @ Rt)
        n, nq = self.model.n_x, self.model.n_q
        alpha = np.concatenate([a.reshape(-1, n, m) for a in alphas])
        beta = np.concatenate([b.reshape(-1, nq, n) for b in betas])
        return alpha, beta

    def error_derivative(self, table: DomainTable, er: DomainError) -> tuple[Array, Array]:
        """``dPhi22(T)/dL`` of :meth:`error_factors` in rank-structured form.

        Returns ``(alpha, beta)``, ``(c, n_x, n_x)`` and ``(c, zeta, n_x)``, with
        ``dPhi22/dL[a, b] = sum_c alpha[c][:, a] beta[c][b, :]``, from ``dJ22 = -dL C`` and
        ``dPhi = sum_kj P_k Lam_kj dJ_kj Z_kj Phi_k``; ``Lam`` on ``s n_q`` unknowns when
        :meth:`error_factors` solved the stages so
        (:func:`synth.analysis.collocation.second_order_adjoint_weights`, in C where
        :mod:`synth.analysis.compiled` applies; then ``C`` has no velocity columns and
        ``C Z`` reads only the configuration rows of ``Z``).
        """
        _, prefix = collocation.transition(er.prop.R)
        suffix = collocation.suffix_products(er.prop.R)
        inputs = self._compiled_inputs(table)
        if er.prop.stage_matrix is None and inputs is not None:  # C of observer_propagators
            Lam = compiled.observer_adjoint_weights(self.model, er.prop, er.J, inputs[9].shape[-2])
        elif er.prop.stage_matrix is None:  # second_order_propagators
            Lam = collocation.second_order_adjoint_weights(er.prop, er.J, self.model.n_q)
        else:
            Lam = er.prop.adjoint_weights(er.J)
        alpha = -(suffix[:, None] @ Lam)
        if inputs is not None:
            p = self.model.n_q
            beta = inputs[9][..., :p] @ er.prop.Z[..., :p, :] @ prefix[:, None]
        else:
            beta = table.C @ er.prop.Z @ prefix[:, None]
        n = self.model.n_x
        return alpha.reshape(-1, n, n), beta.reshape(-1, beta.shape[-2], n)

    def _fast_terms(self, table: DomainTable) -> tuple[Array, Array, Array]:
        """H-independent fast-block terms of a table, cached.

        ``exp(A_out h)``, ``exp(A_out c_i h)`` and the forced-response weights of
        :func:`fast_response`.
        """
        key = id(table)
        if key not in self._fast:
            h = np.diff(table.edges)
            step, stage = fast_exponentials(self.controller.gains, self.model.n_u, h)
            self._fast[key] = (
                step,
                stage,
                fast_response(self.controller.gains, h),
            )
        return self._fast[key]

    def charts(
        self, xi: Mapping[str, Array] | None = None, reference: bool = False
    ) -> dict[str, Array]:
        """The slow charts ``Q_k`` of each domain at ``xi`` (to hold them fixed)."""
        return {
            tab.domain: self.state_factors(tab, self.H(xi, tab.domain), None, reference).extra["Q"]
            for tab in self.tables
        }

    @one_blas_thread
    def state_jacobian(
        self,
        xi: Mapping[str, Array] | None = None,
        estimate_error: bool = False,
        charts: Mapping[str, Array] | None = None,
        reference: bool = False,
    ) -> StateJacobian:
        """``A11(xi)``; no observer table is used. Optionally with a Richardson estimate.

        ``charts`` (:meth:`charts`) holds the slow charts fixed, which makes the computed
        A11 a smooth function of xi (the chart of :func:`slow_rows` is a kernel basis
        and may jump; A11 changes then by its ~1e-9 discretization error).
        """
        factors = [
            tab.D
            @ tab.Pi
            @ self.state_factors(
                tab,
                self.H(xi, tab.domain),
                None if charts is None else charts[tab.domain],
                reference,
            ).Phi
            for tab in self.tables
        ]
        P = domain_product(factors)
        err = float("nan")
        if estimate_error:
            coarse = [
                tab.D
                @ tab.Pi
                @ self.state_factors(tab, self.H(xi, tab.domain), None, reference).Phi
                for tab in self.coarse
            ]
            err = collocation.richardson_error(P, domain_product(coarse))
        return self._state_result(P, tuple(factors), err)

    def _state_result(
        self, P: Array, factors: tuple[Array, ...], err: float = float("nan")
    ) -> StateJacobian:
        return StateJacobian(
            P, self.reduce(P), self.section, self.x0, self.domains, self.step_times, factors, err
        )

    def reduce(self, P: Array) -> Array:
        """Full-state ``(n_x, n_x)`` Jacobian to the section chart ``(n_x - 1, n_x - 1)``."""
        return np.delete(P, self.section.dependent, axis=0) @ self.section.tangent(self.x0)

    # ------------------------------------------------------------ Phi22
    def error_factors(self, table: DomainTable, L: Array, reference: bool = False) -> DomainError:
        """``Phi22(T)`` of one domain, ``J22 = F_x - L C``, by plain collocation.

        The stage equations are solved on ``s n_q`` unknowns when ``J22`` has the
        second-order rows ``[J_qq, I]`` (a configuration measurement,
        :func:`synth.analysis.collocation.second_order_propagators`), and ``Phi`` is a
        pairwise product (all steps in one C call of :mod:`synth.analysis.compiled`
        where it applies); ``reference``: full stage matrices and a sequential product.
        """
        if table.C is None:
            raise InvalidInput(f"{self.model.name}: prepared without a measurement model")
        inputs = None if reference else self._compiled_inputs(table)
        if inputs is not None:  # one C call (synth.analysis.compiled), the same values
            J, prop = compiled.observer_propagators(self.model, inputs, L)
            return DomainError(collocation.product(prop.R), prop, J)
        J = table.F_x - np.asarray(L, dtype=float) @ table.C
        n_q = self.model.n_q
        if reference or not collocation.second_order(J, n_q):
            prop = collocation.propagators(J, table.edges)
        else:
            prop = collocation.second_order_propagators(J, table.edges, n_q)
        Phi = collocation.transition(prop.R)[0] if reference else collocation.product(prop.R)
        return DomainError(Phi, prop, J)

    @one_blas_thread
    def error_jacobian(
        self, gains: ObserverGains, estimate_error: bool = False, reference: bool = False
    ) -> ErrorJacobian:
        """``A22(gains) = prod D_v Phi22_v`` ``(n_x, n_x)``; no controller table is used.

        The Richardson estimate of its error is NaN unless asked for.
        """
        factors = tuple(
            tab.D @ self.error_factors(tab, gains.L(tab.domain), reference).Phi
            for tab in self.tables
        )
        A22 = domain_product(list(factors))
        err = float("nan")
        if estimate_error:
            coarse = domain_product(
                [t.D @ self.error_factors(t, gains.L(t.domain), reference).Phi for t in self.coarse]
            )
            err = collocation.richardson_error(A22, coarse)
        return ErrorJacobian(A22, factors, err)

    # ------------------------------------------------------------ full A
    @one_blas_thread
    def augmented_jacobian(
        self,
        gains: ObserverGains,
        xi: Mapping[str, Array] | None = None,
        reference: bool = False,
    ) -> AugmentedJacobian:
        """Theorem 1's ``A(xi, gains)`` ``(2 n_x, 2 n_x)``.

        ``Phi12`` solves ``Phi12' = J11 Phi12 + J12 Phi22``; in ``w`` coordinates its fast
        rows are driven by ``O J12 Phi22`` and its slow rows by ``C21 w1 + Q J12 Phi22``;
        it is collocated with the block-triangular stage equations of ``[[J_w, T J12],
        [0, J22]]`` (``J_w = [[A_out, 0], [C21, C22]]``), while the diagonal blocks keep
        their own schemes.

        ``reference``: the previous kernel (module docstring, *Kernels*).
        """
        n = self.model.n_x
        factors = []
        for tab in self.tables:
            if reference:
                st = self._state_factors_reference(tab, self.H(xi, tab.domain))
                er = self.error_factors(tab, gains.L(tab.domain), reference=True)
                Phi_a, _ = collocation.transition(self._augmented_steps(tab, st, er))
            else:
                compiled_Phi = self._compiled_factor(tab, xi, gains)
                if compiled_Phi is not None:
                    Phi_a = compiled_Phi
                else:
                    st, er, R12 = self._augmented_kernel(tab, xi, gains)
                    Phi_a = collocation.block_triangular_product(st.R, R12, er.prop.R)
            factors.append(_augmented_outer(tab) @ Phi_a)
        A = domain_product(factors)
        state = self._state_result(A[:n, :n], tuple(f[:n, :n] for f in factors))
        error = ErrorJacobian(A[n:, n:], tuple(f[n:, n:] for f in factors))
        A12 = A[:n, n:]
        j = self.section.dependent
        A_red = np.block(
            [[state.A11, np.delete(A12, j, axis=0)], [np.zeros((n, n - 1)), error.A22]]
        )
        return AugmentedJacobian(A, A_red, A12, state, error)

    def _compiled_inputs(self, tab: DomainTable) -> tuple[Array, ...] | None:
        """:func:`synth.analysis.compiled.table_inputs` of a table, cached, or None.

        None where the compiled kernels do not apply (passive, or ``J22`` not of
        second-order form).
        """
        key = id(tab)
        if key not in self._compiled:
            applies = self.controller is not None and compiled.applies(self.model, tab)
            self._compiled[key] = (
                compiled.table_inputs(tab, self._fast_terms(tab)) if applies else None
            )
        return self._compiled[key]

    def _compiled_factor(
        self, tab: DomainTable, xi: Mapping[str, Array] | None, gains: ObserverGains
    ) -> Array | None:
        """``Phi_a(T)`` of one domain by :mod:`synth.analysis.compiled`, or None.

        None where that kernel does not apply (passive, or an observer ``J22`` not of
        second-order form) or a chart fails the cheap bound (the batched kernel then
        checks it and raises); the inputs are cached per table.
        """
        H = self.H(xi, tab.domain)
        inputs = self._compiled_inputs(tab)
        if H is None or inputs is None:
            return None
        Phi, bound = compiled.augmented_factor(self.model, inputs, H, gains.L(tab.domain))
        return Phi if bound < CHART_MAX_COND else None

    def _augmented_kernel(
        self, tab: DomainTable, xi: Mapping[str, Array] | None, gains: ObserverGains
    ) -> tuple[DomainState, DomainError, Array]:
        """``(state, error, R12)`` of one domain by the batched kernels (coupling included)."""
        er = self.error_factors(tab, gains.L(tab.domain))
        H = self.H(xi, tab.domain)
        if H is None:
            n = self.model.n_x
            return self._state_kernel(tab, None), er, np.zeros((tab.steps, n, n))
        st = self._state_kernel(tab, H, Z22=er.prop.Z)
        return st, er, st.extra["R12"]

    def _augmented_steps(self, tab: DomainTable, st: DomainState, er: DomainError) -> Array:
        """Step propagators ``[[R11, R12], [0, R22]]`` of ``(x, e)`` ``(N, 2 n_x, 2 n_x)``."""
        return _block_steps(st.R, self._coupling(tab, st, er), er.prop.R)

    def _coupling(self, tab: DomainTable, st: DomainState, er: DomainError) -> Array:
        """Upper-right step propagators ``R12`` in ``(x, e)`` ``(N, n_x, n_x)``.

        Per step, in that step's ``w`` chart with ``e(t_k) = I``, ``w(t_k) = 0``: the fast
        rows ``w1' = A_out w1 + O J12 e`` are integrated exactly against the quadratic
        through the stage values of the drive (:func:`fast_response`); the slow rows
        ``w2' = C21 w1 + C22 w2 + Q J12 e`` by collocation with that ``w1``; then ``x =
        T(t_k+1)^-1 w``. ``J12 = -F_u K``.
        """
        n, m = self.model.n_x, self.model.n_u
        if self.controller is None:
            return np.zeros((tab.steps, n, n))
        x = st.extra
        f2 = 2 * m
        drive = (x["T_st"] @ (-tab.F_u @ st.K)) @ er.prop.Z  # T J12 Z22 at the stages
        _, _, weights = self._fast_terms(tab)  # (N, (1 + s) 2, s 2)
        N, s = drive.shape[:2]
        w1 = weights @ drive[:, :, :f2].reshape(N, s * 2, m * n)  # rows (pos, vel) x m
        w1 = w1.reshape(N, 1 + s, f2, n)
        C = x["C"]
        F = C[..., :f2] @ w1[:, 1:] + drive[:, :, f2:]
        R12_w = np.empty((tab.steps, n, n))
        R12_w[:, :f2] = w1[:, 0]
        assert st.slow is not None  # controlled loops always have a slow block
        R12_w[:, f2:] = collocation.driven_propagators(st.slow, C[..., f2:], F)[0]
        return x["T_right_inv"] @ R12_w

    # ------------------------------------------------------------ accuracy
    @one_blas_thread
    def local_errors(
        self,
        xi: Mapping[str, Array] | None,
        gains: ObserverGains | None,
        reference: bool = False,
    ) -> dict[str, Array]:
        """Per pair of steps of each domain, its estimated share of the error of ``Phi(T)``.

        For pair ``p`` (fine steps ``2p, 2p + 1`` = coarse step ``p``): its local error
        carried to the whole product ``P`` (or ``A22``) by everything after and before it
        (:func:`synth.analysis.collocation.pair_errors`), relative to ``max |P|``; the larger of the
        ``P(xi)`` and (with ``L``) ``A22(L)`` and augmented ``A(xi, L)`` indicators (the
        last for the coupling ``A12``). The sum over the pairs of all domains estimates the
        relative error of each.
        """
        observed = gains is not None and self.measurement is not None
        coupled = observed and self.controller is not None and not reference

        def step_factors(tables: tuple[DomainTable, ...]) -> tuple[list, list, list]:
            states: list[DomainState] = []
            errors: list[DomainError | None] = []
            R12: list[Array] = []
            for t in tables:
                er: DomainError | None = None
                if coupled:
                    assert gains is not None
                    st, er, r12 = self._augmented_kernel(t, xi, gains)
                    R12.append(r12)
                else:
                    st = self.state_factors(t, self.H(xi, t.domain), None, reference)
                    if gains is not None and observed:
                        er = self.error_factors(t, gains.L(t.domain), reference)
                states.append(st)
                errors.append(er)
            return states, errors, R12

        fine_s, fine_e, fine_12 = step_factors(self.tables)
        coarse_s, coarse_e, coarse_12 = step_factors(self.coarse)
        blocks = [
            (
                [st.R for st in fine_s],
                [st.R for st in coarse_s],
                [t.D @ t.Pi for t in self.tables],
            )
        ]
        if observed:
            blocks.append(
                (
                    [er.prop.R for er in fine_e],
                    [er.prop.R for er in coarse_e],
                    [t.D for t in self.tables],
                )
            )
            if self.controller is not None:  # the coupling A12, relative to all of A
                if reference:
                    fine_a = [
                        self._augmented_steps(*args)
                        for args in zip(self.tables, fine_s, fine_e, strict=True)
                    ]
                    coarse_a = [
                        self._augmented_steps(*args)
                        for args in zip(self.coarse, coarse_s, coarse_e, strict=True)
                    ]
                else:
                    fine_a = [
                        _block_steps(st.R, r12, er.prop.R)
                        for st, er, r12 in zip(fine_s, fine_e, fine_12, strict=True)
                    ]
                    coarse_a = [
                        _block_steps(st.R, r12, er.prop.R)
                        for st, er, r12 in zip(coarse_s, coarse_e, coarse_12, strict=True)
                    ]
                blocks.append((fine_a, coarse_a, [_augmented_outer(t) for t in self.tables]))
        out = {t.domain: np.zeros(c.steps) for t, c in zip(self.tables, self.coarse, strict=True)}
        for fine_R, coarse_R, outer in blocks:
            factors = [o @ collocation.transition(R)[0] for o, R in zip(outer, fine_R, strict=True)]
            size = factors[0].shape[0]
            for v, tab in enumerate(self.tables):
                left = domain_product(factors[v + 1 :], size) @ outer[v]
                right = domain_product(factors[:v], size)
                share = collocation.pair_errors(fine_R[v], coarse_R[v], left, right)
                out[tab.domain] = np.maximum(out[tab.domain], share)
        return out

    def estimate_errors(
        self, xi: Mapping[str, Array] | None, gains: ObserverGains | None
    ) -> dict[str, float]:
        """Richardson estimates of the collocation error of P(xi) (and of A22(gains))."""
        errors = {"A11": self.state_jacobian(xi, estimate_error=True).error_estimate}
        if gains is not None and self.measurement is not None:
            errors["A22"] = self.error_jacobian(gains, estimate_error=True).error_estimate
        return errors
