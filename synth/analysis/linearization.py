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
coordinates has to resolve that fast time scale over the whole domain. In the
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

**Derivatives.** :meth:`OrbitLinearization.state_derivative` gives ``dPhi11/dH`` of
the computed ``Phi11`` in rank-structured form ``sum_r alpha_r[:, a] beta_r[b, :]``
(exact derivative of the discrete scheme; :mod:`synth.analysis.sensitivity` assembles eqs.
35-36 from it), likewise ``dPhi22/dL`` (:meth:`OrbitLinearization.error_derivative`).

**Accuracy.** Every table has a coarse twin on every other edge (order 6 each): the
difference of one fine pair of steps and its coarse step, carried to the whole product
by the factors before and after it, estimates that pair's share of the error
(:meth:`OrbitLinearization.local_errors`; for ``P(xi)``, ``A22(L)`` and the augmented
``A``). :meth:`OrbitLinearization.prepare` splits the pairs whose share is too large
(:func:`synth.analysis.collocation.refine_pairs`) until the shares sum to ``tol``; the mesh ends
up dense near each domain start (the decaying fast drive) and before the impacts.
The estimate is conservative (bench/poincare.py measures the steps and the error of
``A`` against CVODES at each ``tol``). The nominal orbit enters through ``NOMINAL_TOL``
and its invariance error (~1e-9 relative for biped3d).

**Kernels.** How each domain's matrices are computed is a strategy,
:class:`synth.analysis.kernels.Kernel`, chosen once by :meth:`OrbitLinearization.prepare`
(:func:`synth.analysis.kernels.default_kernel`): the compiled kernel where
:mod:`synth.analysis.compiled` applies (a configuration measurement), else the batched
numpy kernel. :meth:`OrbitLinearization.with_kernel` returns the same tables with another
kernel, e.g. :class:`~synth.analysis.kernels.ReferenceKernel` (the formulas as written),
which the tests and bench/poincare.py compare against: the same discrete scheme, equal
to round-off. The kernels multiply and factor stacks of small matrices, with BLAS
pinned to one thread (:func:`one_blas_thread`).

Units: rad, rad/s, s, N m.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.analysis import collocation
from synth.analysis.jacobians import AugmentedJacobian, ErrorJacobian, StateJacobian
from synth.analysis.kernels import (
    CHART_MAX_COND,
    BatchedKernel,
    DomainError,
    DomainState,
    Kernel,
    default_kernel,
)
from synth.analysis.kernels.base import block_steps
from synth.analysis.orbit_terms import closed_loop_field
from synth.analysis.tables import (
    NOMINAL_TOL,
    DomainTable,
    domain_common,
    domain_table,
    nominal_solution,
)
from synth.control.observer import MeasurementModel, ObserverGains
from synth.cycle import Section, domain_cycle
from synth.errors import IntegrationFailed, InvalidInput
from synth.threads import one_blas_thread

if TYPE_CHECKING:
    from synth.gaits.orbit import ClosedLoopOrbit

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
]

Array = np.ndarray


#: Default bound on the Richardson estimate of the collocation error (relative, max norm).
COLLOCATION_TOL = 1e-10
#: Gauss steps per domain of the first mesh of ``prepare`` (then refined where needed).
INITIAL_STEPS = 16
#: Default grading: the first step is this many times shorter than the last ones.
GRADING_RATIO = 30.0
#: Most Gauss steps per domain (on average) ``prepare`` refines to before giving up.
MAX_STEPS = 1024


def _augmented_outer(tab: DomainTable) -> Array:
    """``diag(D, D) diag(Pi, I)`` ``(2 n_x, 2 n_x)`` of a domain (eq. 30)."""
    n = tab.D.shape[0]
    out = np.zeros((2 * n, 2 * n))
    out[:n, :n] = tab.D @ tab.Pi
    out[n:, n:] = tab.D
    return out


def domain_product(factors: list[Array], size: int | None = None) -> Array:
    """``M_N ... M_1`` of the per-domain factors (later domains on the left).

    The identity of ``size`` for no factors.
    """
    out = np.eye(factors[0].shape[0] if size is None else size)
    for M in factors:
        out = M @ out
    return out


@dataclass(frozen=True, eq=False)
class OrbitLinearization:
    """Tabulated orbit of a (controller, fixed point): ``A11(xi)``, ``A22(L)``, ``A``.

    Build with :meth:`prepare` or :meth:`from_orbit`; a value (every per-table term is
    computed there, nothing is cached beside it). ``xi`` arguments map each domain to
    ``vec(H_v)`` ``(n_u n_q,)`` (column-major, as ``controller.xi``; default the
    controller's); ``gains`` arguments are :class:`synth.control.observer.ObserverGains`
    (``L_v = L0_v / eps_v``).

    Attributes:
        model: The model. controller: The reference controller (or None: passive).
        domains: The cycle. tables: One :class:`DomainTable` per domain.
        coarse: The same on half the steps (Richardson estimates).
        section: Chart of the post-impact surface at ``x0``. x0: The fixed point.
        step_times: ``T_v`` of each domain, s.
        measurement: Measurement model of the C tables (or None).
        kernel: The :class:`~synth.analysis.kernels.Kernel` computing each domain.
        collocation_error: Richardson estimates at the reference parameters.
    """

    model: GeneratedModel
    controller: Any
    domains: tuple[str, ...]
    tables: tuple[DomainTable, ...]
    coarse: tuple[DomainTable, ...]
    section: Section
    x0: Array
    step_times: tuple[float, ...]
    measurement: MeasurementModel | None = None
    kernel: Kernel = field(default_factory=BatchedKernel)
    collocation_error: Mapping[str, float] = field(default_factory=dict)

    # ------------------------------------------------------------ construction
    @classmethod
    def prepare(
        cls,
        model: GeneratedModel,
        controller: Any,
        domain: str,
        x0: Array,
        step_times: Sequence[float],
        *,
        measurement: MeasurementModel | None = None,
        gains: ObserverGains | None = None,
        steps: int | None = None,
        grading: float = GRADING_RATIO,
        tol: float = COLLOCATION_TOL,
        nominal_tol: float = NOMINAL_TOL,
    ) -> OrbitLinearization:
        """Tabulate the orbit from its fixed point ``x0`` and step times.

        Args:
            model: The model.
            controller: Its ``VirtualConstraintController`` (reference xi for the nominal
                orbit and u*), or ``None`` for a passive model.
            domain: First domain of the cycle.
            x0: Post-impact fixed point of ``domain`` ``(n_x,)``.
            step_times: ``T_v`` of each domain of the cycle, s (e.g. ``orbit.step_times``);
                each domain starts at ``Delta`` of the previous end state.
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
            for d, T in zip(cycle, times, strict=True):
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
                common = domain_common(model, controller, d, T, x_edges)
                fine.append(
                    domain_table(model, controller, d, measurement, edges, xs[:nf], common, 1)
                )
                coarse.append(
                    domain_table(
                        model, controller, d, measurement, edges[::2], xs[nf : nf + nc], common, 2
                    )
                )
                x_start = model.impact(d, x_edges[-1])[0]
            return tuple(fine), tuple(coarse)

        n0 = INITIAL_STEPS if steps is None else 2 * ((int(steps) + 1) // 2)
        meshes = {
            d: collocation.graded_edges(T, n0, rate, grading)
            for d, T in zip(cycle, times, strict=True)
        }
        while True:
            fine, coarse = build(meshes)
            kernel = default_kernel(model, controller, fine + coarse)
            lin = cls(
                model, controller, cycle, fine, coarse, section, x0, times, measurement, kernel
            )
            lin = replace(lin, collocation_error=lin.estimate_errors(None, gains))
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
                    float(sum(times)),
                    f"collocation error {worst:.1e} > {tol:.0e} with {total} steps",
                )

    @classmethod
    def from_orbit(
        cls,
        orbit: ClosedLoopOrbit,
        *,
        controller: Any = None,
        measurement: MeasurementModel | None = None,
        gains: ObserverGains | None = None,
        steps: int | None = None,
        grading: float = GRADING_RATIO,
        tol: float = COLLOCATION_TOL,
        nominal_tol: float = NOMINAL_TOL,
    ) -> OrbitLinearization:
        """:meth:`prepare` on a closed-loop orbit (one stride of its cycle).

        ``orbit.model``, ``orbit.controller``, ``orbit.domain``, ``orbit.x0`` and
        ``orbit.step_times`` (a ``synth.gaits.orbit.ClosedLoopOrbit``). ``controller``
        replaces ``orbit.controller`` (e.g. a design's, with its own output gains: the
        orbit is invariant under any gains, its Jacobians are not); the other arguments
        as in :meth:`prepare`.
        """
        return cls.prepare(
            orbit.model,
            orbit.controller if controller is None else controller,
            orbit.domain,
            orbit.x0,
            orbit.step_times,
            measurement=measurement,
            gains=gains,
            steps=steps,
            grading=grading,
            tol=tol,
            nominal_tol=nominal_tol,
        )

    def with_kernel(self, kernel: Kernel) -> OrbitLinearization:
        """The same tables computed by another :class:`~synth.analysis.kernels.Kernel`.

        Raises:
            ValueError: The kernel does not serve these tables (the compiled kernel on a
                passive loop or a measurement with velocity columns).
        """
        if not kernel.serves(self.model, self.controller, self.tables + self.coarse):
            raise InvalidInput(f"{self.model.name}: {kernel!r} does not serve these tables")
        return replace(self, kernel=kernel)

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

    # ------------------------------------------------------------ per domain
    def state_factors(
        self, table: DomainTable, H: Array | None, charts: Array | None = None
    ) -> DomainState:
        """``Phi11(T)`` of one domain by the output-coordinate scheme (module docstring).

        ``charts``: slow rows ``Q_k`` to hold fixed (``DomainState.extra["Q"]``).
        """
        return self.kernel.state_factors(self.model, table, H, charts)

    def state_derivative(self, table: DomainTable, st: DomainState) -> tuple[Array, Array]:
        """``dPhi11(T)/dH`` of :meth:`state_factors` (charts held) in rank-structured form.

        Returns ``(alpha, beta)``, ``(c, n_x, n_u)`` and ``(c, n_q, n_x)``, with
        ``dPhi11/dH[a, b] = sum_c alpha[c][:, a] beta[c][b, :]``
        (:func:`synth.analysis.kernels.base.derivative_pieces`).
        """
        return self.kernel.state_derivative(self.model, table, st)

    def error_factors(self, table: DomainTable, L: Array) -> DomainError:
        """``Phi22(T)`` of one domain, ``J22 = F_x - L C``, by plain collocation."""
        self._require_measurement(table)
        return self.kernel.error_factors(self.model, table, L)

    def error_derivative(self, table: DomainTable, er: DomainError) -> tuple[Array, Array]:
        """``dPhi22(T)/dL`` of :meth:`error_factors` in rank-structured form.

        Returns ``(alpha, beta)``, ``(c, n_x, n_x)`` and ``(c, zeta, n_x)``, with
        ``dPhi22/dL[a, b] = sum_c alpha[c][:, a] beta[c][b, :]``, from ``dJ22 = -dL C`` and
        ``dPhi = sum_kj P_k Lam_kj dJ_kj Z_kj Phi_k``.
        """
        return self.kernel.error_derivative(self.model, table, er)

    def _require_measurement(self, table: DomainTable) -> None:
        if table.C is None:
            raise InvalidInput(f"{self.model.name}: prepared without a measurement model")

    # ------------------------------------------------------------ A11
    def charts(self, xi: Mapping[str, Array] | None = None) -> dict[str, Array]:
        """The slow charts ``Q_k`` of each domain at ``xi`` (to hold them fixed)."""
        return {
            tab.domain: self.state_factors(tab, self.H(xi, tab.domain)).extra["Q"]
            for tab in self.tables
        }

    @one_blas_thread
    def state_jacobian(
        self,
        xi: Mapping[str, Array] | None = None,
        estimate_error: bool = False,
        charts: Mapping[str, Array] | None = None,
    ) -> StateJacobian:
        """``A11(xi)``; no observer table is used. Optionally with a Richardson estimate.

        ``charts`` (:meth:`charts`) holds the slow charts fixed, which makes the computed
        A11 a smooth function of xi (the chart of a step is a kernel basis and may jump;
        A11 changes then by its ~1e-9 discretization error).
        """
        factors = [
            tab.D
            @ tab.Pi
            @ self.state_factors(
                tab, self.H(xi, tab.domain), None if charts is None else charts[tab.domain]
            ).Phi
            for tab in self.tables
        ]
        P = domain_product(factors)
        err = float("nan")
        if estimate_error:
            coarse = [
                tab.D @ tab.Pi @ self.state_factors(tab, self.H(xi, tab.domain)).Phi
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

    # ------------------------------------------------------------ A22
    @one_blas_thread
    def error_jacobian(self, gains: ObserverGains, estimate_error: bool = False) -> ErrorJacobian:
        """``A22(gains) = prod D_v Phi22_v`` ``(n_x, n_x)``; no controller table is used.

        The Richardson estimate of its error is NaN unless asked for.
        """
        factors = tuple(
            tab.D @ self.error_factors(tab, gains.L(tab.domain)).Phi for tab in self.tables
        )
        A22 = domain_product(list(factors))
        err = float("nan")
        if estimate_error:
            coarse = domain_product(
                [t.D @ self.error_factors(t, gains.L(t.domain)).Phi for t in self.coarse]
            )
            err = collocation.richardson_error(A22, coarse)
        return ErrorJacobian(A22, factors, err)

    # ------------------------------------------------------------ full A
    @one_blas_thread
    def augmented_jacobian(
        self, gains: ObserverGains, xi: Mapping[str, Array] | None = None
    ) -> AugmentedJacobian:
        """Theorem 1's ``A(xi, gains)`` ``(2 n_x, 2 n_x)``.

        ``Phi12`` solves ``Phi12' = J11 Phi12 + J12 Phi22``; in ``w`` coordinates its fast
        rows are driven by ``O J12 Phi22`` and its slow rows by ``C21 w1 + Q J12 Phi22``;
        it is collocated with the block-triangular stage equations of ``[[J_w, T J12],
        [0, J22]]`` (``J_w = [[A_out, 0], [C21, C22]]``), while the diagonal blocks keep
        their own schemes (:meth:`synth.analysis.kernels.Kernel.augmented_steps`).
        """
        n = self.model.n_x
        factors = []
        for tab in self.tables:
            self._require_measurement(tab)
            Phi_a = self.kernel.augmented_factor(
                self.model, tab, self.H(xi, tab.domain), gains.L(tab.domain)
            )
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

    # ------------------------------------------------------------ accuracy
    @one_blas_thread
    def local_errors(
        self, xi: Mapping[str, Array] | None, gains: ObserverGains | None
    ) -> dict[str, Array]:
        """Per pair of steps of each domain, its estimated share of the error of ``Phi(T)``.

        For pair ``p`` (fine steps ``2p, 2p + 1`` = coarse step ``p``): its local error
        carried to the whole product ``P`` (or ``A22``) by everything after and before it
        (:func:`synth.analysis.collocation.pair_errors`), relative to ``max |P|``; the larger
        of the ``P(xi)`` and (with ``L``) ``A22(L)`` and augmented ``A(xi, L)`` indicators
        (the last for the coupling ``A12``). The sum over the pairs of all domains
        estimates the relative error of each.
        """
        observed = gains is not None and self.measurement is not None
        coupled = observed and self.controller is not None

        def step_factors(
            tables: tuple[DomainTable, ...],
        ) -> list[tuple[DomainState, DomainError | None, Array | None]]:
            out: list[tuple[DomainState, DomainError | None, Array | None]] = []
            for t in tables:
                H = self.H(xi, t.domain)
                if coupled:
                    assert gains is not None
                    out.append(self.kernel.augmented_steps(self.model, t, H, gains.L(t.domain)))
                elif observed:
                    assert gains is not None
                    er = self.error_factors(t, gains.L(t.domain))
                    out.append((self.state_factors(t, H), er, None))
                else:
                    out.append((self.state_factors(t, H), None, None))
            return out

        fine, coarse = step_factors(self.tables), step_factors(self.coarse)
        blocks = [
            (
                [st.R for st, _, _ in fine],
                [st.R for st, _, _ in coarse],
                [t.D @ t.Pi for t in self.tables],
            )
        ]
        if observed:

            def error_steps(factors: list) -> list[Array]:
                return [er.prop.R for _, er, _ in factors]

            def augmented_steps(factors: list) -> list[Array]:
                return [block_steps(st.R, r12, er.prop.R) for st, er, r12 in factors]

            blocks.append((error_steps(fine), error_steps(coarse), [t.D for t in self.tables]))
            if coupled:  # the coupling A12, relative to all of A
                outer = [_augmented_outer(t) for t in self.tables]
                blocks.append((augmented_steps(fine), augmented_steps(coarse), outer))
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
