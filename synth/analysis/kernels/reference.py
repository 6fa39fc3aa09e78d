r"""The reference kernel: the scheme of :mod:`synth.analysis.linearization` as written.

The direct transcription of the formulas, kept to check and time the other kernels
against (tests/test_linearization.py, bench/poincare.py): SVD charts
(:func:`synth.analysis.output_coordinates.slow_rows`), full ``n_x`` inverses of ``T`` and
full stage matrices, sequential products (:func:`synth.analysis.collocation.transition`),
the coupling as its own collocation, each derivative piece folded on its own and the
parameters fitted by SVD least squares. Select it with
``lin.with_kernel(ReferenceKernel())``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from modelgen.runtime import GeneratedModel
from synth.analysis import collocation
from synth.analysis.kernels.base import (
    DomainError,
    DomainState,
    Kernel,
    block_steps,
    check_chart,
    derivative_pieces,
    feedback_terms,
)
from synth.analysis.output_coordinates import slow_rows
from synth.analysis.tables import DomainTable

__all__ = ["ReferenceKernel"]

Array = np.ndarray


def _contract(alpha: Array, beta: Array) -> Array:
    """``D[b * a_dim + a] = sum_c alpha[c][:, a] beta[c][b, :]`` ``(a_dim b_dim, r, s)``."""
    c, r, a_dim = alpha.shape
    _, b_dim, s = beta.shape
    X = alpha.reshape(c, r * a_dim).T @ beta.reshape(c, b_dim * s)
    return X.reshape(r, a_dim, b_dim, s).transpose(2, 1, 0, 3).reshape(b_dim * a_dim, r, s)


@dataclass(frozen=True)
class ReferenceKernel(Kernel):
    """The reference kernel (module docstring); serves every table."""

    def state_factors(
        self,
        model: GeneratedModel,
        table: DomainTable,
        H: Array | None,
        charts: Array | None = None,
    ) -> DomainState:
        """``Phi11(T)`` with SVD charts and ``n_x`` inverses of ``T``."""
        n, m = model.n_x, model.n_u
        if H is None:  # passive: no outputs, plain collocation of F_x
            prop = collocation.propagators(table.F_x, table.edges)
            Phi, prefix = collocation.transition(prop.R)
            K = np.zeros((*table.F_x.shape[:2], 0, n))
            return DomainState(Phi, table.F_x, K, prop.R, prop, {"prefix": prefix})
        assert table.fast is not None  # a controlled table has its fast terms
        E, K, J, Oy, O_edges = feedback_terms(table, H)
        f2, N, s = 2 * m, table.steps, collocation.GAUSS_STAGES
        Q, cond = slow_rows(Oy[:, s // 2], charts)  # one chart per step: (N, n - 2m, n)
        T_st = np.concatenate([Oy, np.broadcast_to(Q[:, None], (N, s, *Q.shape[1:]))], axis=-2)
        T_left = np.concatenate([O_edges[:-1], Q], axis=-2)
        T_right = np.concatenate([O_edges[1:], Q], axis=-2)
        check_chart(model, table.domain, cond)
        T_inv = np.linalg.inv(T_st)
        C = Q[:, None] @ J @ T_inv  # the w2 rows of the w-system: [C21, C22]
        C21, C22 = C[..., :f2], C[..., f2:]
        fast_stage = table.fast.stage
        slow = collocation.propagators(C22, table.edges)
        R21, Z21 = collocation.driven_propagators(slow, C22, C21 @ fast_stage)
        R_w = np.zeros((N, n, n))
        R_w[:, :f2, :f2] = table.fast.step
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

    def state_derivative(
        self, model: GeneratedModel, table: DomainTable, st: DomainState
    ) -> tuple[Array, Array]:
        """The pieces with ``T_l^-1`` by a full inverse and ``Zw`` assembled whole."""
        x = st.extra
        f2 = 2 * model.n_u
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
        return derivative_pieces(
            model, table, st, prefix, T_r_inv[..., :f2], T_r_inv[..., f2:], T_l_inv[..., :f2],
            b_parts, Rt,
        )  # fmt: skip

    def error_factors(self, model: GeneratedModel, table: DomainTable, L: Array) -> DomainError:
        """``Phi22(T)`` from full stage matrices and a sequential product."""
        assert table.C is not None
        J = table.F_x - np.asarray(L, dtype=float) @ table.C
        prop = collocation.propagators(J, table.edges)
        return DomainError(collocation.transition(prop.R)[0], prop, J)

    def error_adjoint_weights(
        self, model: GeneratedModel, table: DomainTable, er: DomainError
    ) -> Array:
        """From the full stage matrices of :meth:`error_factors`."""
        return er.prop.adjoint_weights(er.J)

    def augmented_steps(
        self, model: GeneratedModel, table: DomainTable, H: Array | None, L: Array
    ) -> tuple[DomainState, DomainError, Array]:
        """Both blocks on their own, then the coupling collocated in the ``w`` charts."""
        st = self.state_factors(model, table, H)
        er = self.error_factors(model, table, L)
        return st, er, self._coupling(model, table, st, er)

    def _coupling(
        self, model: GeneratedModel, table: DomainTable, st: DomainState, er: DomainError
    ) -> Array:
        """Upper-right step propagators ``R12`` in ``(x, e)`` ``(N, n_x, n_x)``."""
        n, m = model.n_x, model.n_u
        if table.fast is None:  # passive: no feedback, no coupling
            return np.zeros((table.steps, n, n))
        x = st.extra
        f2 = 2 * m
        drive = (x["T_st"] @ (-table.F_u @ st.K)) @ er.prop.Z  # T J12 Z22 at the stages
        N, s = drive.shape[:2]
        w1 = table.fast.weights @ drive[:, :, :f2].reshape(N, s * 2, m * n)  # (pos, vel) x m
        w1 = w1.reshape(N, 1 + s, f2, n)
        C = x["C"]
        F = C[..., :f2] @ w1[:, 1:] + drive[:, :, f2:]
        R12_w = np.empty((table.steps, n, n))
        R12_w[:, :f2] = w1[:, 0]
        assert st.slow is not None  # controlled loops always have a slow block
        R12_w[:, f2:] = collocation.driven_propagators(st.slow, C[..., f2:], F)[0]
        return x["T_right_inv"] @ R12_w

    def augmented_factor(
        self, model: GeneratedModel, table: DomainTable, H: Array | None, L: Array
    ) -> Array:
        """The sequential product of the full block steps."""
        st, er, R12 = self.augmented_steps(model, table, H, L)
        return collocation.transition(block_steps(st.R, R12, er.prop.R))[0]

    def contract(self, alpha: Array, beta: Array, left: Array, right: Array) -> Array:
        """Each piece folded on its own: ``left @ alpha_c`` and ``beta_c @ right``."""
        return _contract(left @ alpha, beta @ right)

    def least_squares(self, Pi: Array, p: Array) -> Array:
        """``numpy.linalg.lstsq`` (SVD)."""
        return np.asarray(np.linalg.lstsq(Pi, p, rcond=None)[0])
