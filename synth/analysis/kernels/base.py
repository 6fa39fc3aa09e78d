r"""The kernel interface: one domain's transition matrices of the discrete scheme.

A :class:`Kernel` turns one :class:`~synth.analysis.tables.DomainTable` and the
parameters ``(H, L)`` into ``Phi11(T)``, ``Phi22(T)``, the augmented ``Phi_a(T)``, their
step propagators and their exact derivatives (the scheme of
:mod:`synth.analysis.linearization`), and folds the derivative pieces into the
sensitivities of :mod:`synth.analysis.sensitivity`. The implementations solve the same
discrete equations by other factorizations and associations, so they agree to
round-off; a kernel holds no state (a table carries everything it reads).

This module also holds what they share: the result types :class:`DomainState` and
:class:`DomainError`, the one chart check :func:`check_chart`, the block steps of the
augmented system, the feedback on the orbit (:func:`feedback_terms`) and the assembly of
``dPhi11/dH`` (:func:`derivative_pieces`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.analysis import collocation
from synth.analysis.tables import DomainTable
from synth.errors import InvalidInput

__all__ = [
    "CHART_MAX_COND",
    "DomainState",
    "DomainError",
    "Kernel",
    "check_chart",
    "feedback_terms",
    "edge_outputs",
    "block_steps",
    "derivative_pieces",
]

Array = np.ndarray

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
        extra: Intermediate arrays of the kernel that computed it (charts ``"Q"`` in
            every kernel; the others for its derivatives and A12).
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


def check_chart(model: GeneratedModel, domain: str, cond: Array) -> None:
    """Refuse output coordinates ``[O; Q]`` with a condition number past ``CHART_MAX_COND``.

    ``cond`` ``(N,)``: the condition number (or an upper bound) of each step's chart.

    Raises:
        ValueError: Some step's chart is too ill conditioned (names the domain).
    """
    if not np.all(cond < CHART_MAX_COND):
        raise InvalidInput(
            f"{model.name}: domain {domain}: outputs H (q - q*) nearly singular "
            f"on the orbit (cond [O; Q] = {np.max(cond):.1e})"
        )


def feedback_terms(table: DomainTable, H: Array) -> tuple[Array, Array, Array, Array, Array]:
    """``(E, K, J11, O, O_edges)`` of the outputs ``H (q - q*)`` on a table.

    ``E = (H G)^-1``, ``K = du/dx = -E H W`` ``(N, s, n_u, n_x)``, ``J11 = F_x + F_u K``,
    the output rows ``O = [H Y; H Yd]`` at the stages ``(N, s, 2 n_u, n_x)`` and at the
    edges ``(N + 1, 2 n_u, n_x)``.
    """
    E = np.linalg.inv(H @ table.G)
    K = -E @ (H @ table.W)
    J = table.F_x + table.F_u @ K
    O_stages = np.concatenate([H @ table.Y, H @ table.Yd], axis=-2)
    return E, K, J, O_stages, edge_outputs(table, H)


def edge_outputs(table: DomainTable, H: Array) -> Array:
    """The output rows ``[H Y; H Yd]`` at the edges ``(N + 1, 2 n_u, n_x)``."""
    return np.concatenate([H @ table.Y_edges, H @ table.Yd_edges], axis=-2)


def block_steps(R11: Array, R12: Array, R22: Array) -> Array:
    """Steps ``[[R11, R12], [0, R22]]`` ``(N, a + b, a + b)``."""
    N, a, b = R12.shape
    out = np.zeros((N, a + b, a + b))
    out[:, :a, :a], out[:, :a, a:], out[:, a:, a:] = R11, R12, R22
    return out


def derivative_pieces(
    model: GeneratedModel,
    table: DomainTable,
    st: DomainState,
    prefix: Array,
    T_r_fast: Array,
    T_r_slow: Array,
    T_l_fast: Array,
    b_parts: tuple[Array, Array, Array],
    Rt: Array,
) -> tuple[Array, Array]:
    """The pieces ``(alpha, beta)`` of ``dPhi11(T)/dH`` from one kernel's arrays.

    Returns ``(alpha, beta)``, ``(c, n_x, n_u)`` and ``(c, n_q, n_x)``, with
    ``dPhi11/dH[a, b] = sum_c alpha[c][:, a] beta[c][b, :]``: per step ``k``, with
    ``R_k = T_r^-1 R_w T_l`` (``T = [O; Q_k]`` at the step's right and left edges),
    ``dR_k = -T_r^-1 dT_r R_k + T_r^-1 dR_w T_l + R_k T_l^-1 dT_l``, ``dT = [dO; 0]``,
    ``dO = [dH Y; dH Yd]``; the slow rows of ``dR_w = sum_j Lam_j dC_j Zw_j``
    (:mod:`synth.analysis.collocation`) with ``dC = Q dJ T^-1 - C21 dO T^-1`` and ``dJ =
    F_u dK = -F_u (H G)^-1 dH (W + G K)``; and ``dPhi = sum_k P_k dR_k Phi_k``.

    Args:
        model: The model of the table.
        table: The domain's table.
        st: The kernel's :class:`DomainState` of the domain.
        prefix: ``Phi_k`` ``(N, n_x, n_x)``, the transition matrix at each step's start.
        T_r_fast: The output columns of ``T_r^-1`` ``(N, n_x, 2 n_u)``.
        T_r_slow: Its slow columns ``(N, n_x, n_x - 2 n_u)``.
        T_l_fast: The output columns of ``T_l^-1`` ``(N, n_x, 2 n_u)``.
        b_parts: ``(W + G K, Y, Yd) T^-1`` at the stages.
        Rt: ``Zw T_l Phi_k`` ``(N, s, n_x, n_x)``, ``Zw = [[exp(A_out c h), 0], [Z21,
            Z_slow]]``.
    """
    x = st.extra
    m = model.n_u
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
    n, nq = model.n_x, model.n_q
    alpha = np.concatenate([a.reshape(-1, n, m) for a in alphas])
    beta = np.concatenate([b.reshape(-1, nq, n) for b in betas])
    return alpha, beta


class Kernel(ABC):
    """One way to compute a domain's transition matrices and derivatives (module docstring).

    ``H`` is an output matrix ``(n_u, n_q)`` (``None``: a passive loop) and ``L`` an
    observer gain ``(n_x, zeta)``; the tables are those of the linearization.
    """

    def serves(self, model: GeneratedModel, controller: Any, tables: Sequence[DomainTable]) -> bool:
        """Whether this kernel can compute on these tables (every kernel but the compiled)."""
        return True

    @abstractmethod
    def state_factors(
        self,
        model: GeneratedModel,
        table: DomainTable,
        H: Array | None,
        charts: Array | None = None,
    ) -> DomainState:
        """``Phi11(T)`` of one domain by the output-coordinate scheme.

        ``charts``: the slow rows ``Q_k`` ``(N, n_x - 2 n_u, n_x)`` to use instead of
        those of ``H`` (``DomainState.extra["Q"]`` of another call): the computed
        ``Phi11`` is then a smooth function of H alone, as its derivatives assume.
        """

    @abstractmethod
    def state_derivative(
        self, model: GeneratedModel, table: DomainTable, st: DomainState
    ) -> tuple[Array, Array]:
        """``dPhi11(T)/dH`` of :meth:`state_factors` (charts held), :func:`derivative_pieces`.

        ``st`` must come from this kernel's :meth:`state_factors`.
        """

    @abstractmethod
    def error_factors(self, model: GeneratedModel, table: DomainTable, L: Array) -> DomainError:
        """``Phi22(T)`` of one domain, ``J22 = F_x - L C``, by plain collocation."""

    @abstractmethod
    def error_adjoint_weights(
        self, model: GeneratedModel, table: DomainTable, er: DomainError
    ) -> Array:
        """The adjoint weights ``Lam`` ``(N, s, n_x, n_x)`` of :meth:`error_factors`' stages."""

    def measured_stages(self, model: GeneratedModel, table: DomainTable, Z: Array) -> Array:
        """``C Z`` ``(N, s, zeta, n_x)`` of the stage values ``Z`` ``(N, s, n_x, n_x)``."""
        assert table.C is not None
        return table.C @ Z

    def error_derivative(
        self, model: GeneratedModel, table: DomainTable, er: DomainError
    ) -> tuple[Array, Array]:
        """``dPhi22(T)/dL`` of :meth:`error_factors` in rank-structured form.

        Returns ``(alpha, beta)``, ``(c, n_x, n_x)`` and ``(c, zeta, n_x)``, with
        ``dPhi22/dL[a, b] = sum_c alpha[c][:, a] beta[c][b, :]``, from ``dJ22 = -dL C`` and
        ``dPhi = sum_kj P_k Lam_kj dJ_kj Z_kj Phi_k`` (:meth:`error_adjoint_weights`).
        """
        _, prefix = collocation.transition(er.prop.R)
        suffix = collocation.suffix_products(er.prop.R)
        alpha = -(suffix[:, None] @ self.error_adjoint_weights(model, table, er))
        beta = self.measured_stages(model, table, er.prop.Z) @ prefix[:, None]
        n = model.n_x
        return alpha.reshape(-1, n, n), beta.reshape(-1, beta.shape[-2], n)

    @abstractmethod
    def augmented_steps(
        self, model: GeneratedModel, table: DomainTable, H: Array | None, L: Array
    ) -> tuple[DomainState, DomainError, Array]:
        """``(state, error, R12)``: both blocks and the coupling steps ``(N, n_x, n_x)``.

        ``Phi12`` solves ``Phi12' = J11 Phi12 + J12 Phi22``, ``J12 = -F_u K``; per step, in
        that step's ``w`` chart with ``e(t_k) = I``, ``w(t_k) = 0``, its fast rows ``w1' =
        A_out w1 + O J12 e`` are integrated exactly against the quadratic through the stage
        values of the drive (:func:`synth.analysis.output_coordinates.fast_response`) and
        its slow rows ``w2' = C21 w1 + C22 w2 + Q J12 e`` by collocation with that ``w1``;
        then ``x = T(t_k+1)^-1 w``. Zero for a passive loop.
        """

    @abstractmethod
    def augmented_factor(
        self, model: GeneratedModel, table: DomainTable, H: Array | None, L: Array
    ) -> Array:
        """``Phi_a(T)`` ``(2 n_x, 2 n_x)`` in ``(x, e)``: the product of the block steps."""

    @abstractmethod
    def contract(self, alpha: Array, beta: Array, left: Array, right: Array) -> Array:
        """``D[b a_dim + a] = sum_c (left alpha_c)[:, a] (beta_c right)[b, :]``.

        ``alpha`` ``(c, n, a_dim)``, ``beta`` ``(c, b_dim, n)``, ``left`` ``(r, n)``,
        ``right`` ``(n, s)``; returns ``(a_dim b_dim, r, s)`` (column-major vec of the
        parameter matrix).
        """

    @abstractmethod
    def least_squares(self, Pi: Array, p: Array) -> Array:
        """``theta`` minimizing ``|Pi theta - p|`` (the minimum-norm one if not unique)."""
